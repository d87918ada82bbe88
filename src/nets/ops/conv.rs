//! Convolutions (by im2col + GEMM) and pooling, on `[N, C, H, W]` images (NCHW, as PyTorch).

use crate::nets::real::Real;
use crate::nets::tape::{Op, Tape, Var};
use crate::nets::tensor::{Tensor, gemm_into};
use crate::{Error, Result};

/// Geometry of one 2-D convolution: batch `n`, channels `c → o`, input `h×w`, kernel `kh×kw`,
/// stride `sh, sw`, zero padding `ph, pw`, output `oh×ow`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeom {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    pub ph: usize,
    pub pw: usize,
    pub oh: usize,
    pub ow: usize,
}

impl ConvGeom {
    fn new(x: &[usize], wt: &[usize], stride: (usize, usize), pad: (usize, usize)) -> Result<Self> {
        if x.len() != 4 || wt.len() != 4 || x[1] != wt[1] {
            return Err(Error::shape("conv2d (input [N,C,H,W] vs weight [O,C,kh,kw])", x, wt));
        }
        let (sh, sw) = stride;
        let (ph, pw) = pad;
        if sh == 0 || sw == 0 || x[2] + 2 * ph < wt[2] || x[3] + 2 * pw < wt[3] {
            return Err(Error::invalid(
                "conv2d",
                format!("kernel {:?} with stride {stride:?}, padding {pad:?} does not fit input {x:?}", &wt[2..]),
            ));
        }
        let oh = (x[2] + 2 * ph - wt[2]) / sh + 1;
        let ow = (x[3] + 2 * pw - wt[3]) / sw + 1;
        Ok(ConvGeom { n: x[0], c: x[1], h: x[2], w: x[3], o: wt[0], kh: wt[2], kw: wt[3], sh, sw, ph, pw, oh, ow })
    }
    fn ck(&self) -> usize {
        self.c * self.kh * self.kw
    }
    fn spatial(&self) -> usize {
        self.oh * self.ow
    }
}

/// The output columns `ox` whose input column `ox·sw + j − pw` lies inside `0..w`.
fn valid_cols(g: &ConvGeom, j: usize) -> std::ops::Range<usize> {
    let lo = if g.pw > j { (g.pw - j).div_ceil(g.sw) } else { 0 };
    let hi = if g.w + g.pw > j { ((g.w + g.pw - j - 1) / g.sw + 1).min(g.ow) } else { 0 };
    lo.min(hi)..hi
}

/// Unfolds the batch `x` (`[N, C, H, W]`) into `cols [C·kh·kw, N·oh·ow]`: column
/// `n·oh·ow + oy·ow + ox` holds image n's patch at output pixel (oy, ox), zero where the
/// patch covers padding.
fn im2col<T: Real>(g: &ConvGeom, x: &[T], cols: &mut [T]) {
    let (sp, img) = (g.spatial(), g.c * g.h * g.w);
    let width = g.n * sp;
    for c in 0..g.c {
        for i in 0..g.kh {
            for j in 0..g.kw {
                let row = (c * g.kh + i) * g.kw + j;
                let inside = valid_cols(g, j);
                let dst = &mut cols[row * width..(row + 1) * width];
                for n in 0..g.n {
                    for oy in 0..g.oh {
                        let d = &mut dst[n * sp + oy * g.ow..n * sp + (oy + 1) * g.ow];
                        let y = (oy * g.sh + i) as isize - g.ph as isize;
                        if y < 0 || y as usize >= g.h {
                            d.fill(T::ZERO);
                            continue;
                        }
                        let src = &x[n * img + (c * g.h + y as usize) * g.w..][..g.w];
                        d[..inside.start].fill(T::ZERO);
                        d[inside.end..].fill(T::ZERO);
                        for ox in inside.clone() {
                            d[ox] = src[ox * g.sw + j - g.pw];
                        }
                    }
                }
            }
        }
    }
}

/// Adds `cols [C·kh·kw, N·oh·ow]` back into the batch gradient `dx` (`[N, C, H, W]`): the
/// adjoint of [`im2col`].
fn col2im<T: Real>(g: &ConvGeom, cols: &[T], dx: &mut [T]) {
    let (sp, img) = (g.spatial(), g.c * g.h * g.w);
    let width = g.n * sp;
    for c in 0..g.c {
        for i in 0..g.kh {
            for j in 0..g.kw {
                let row = (c * g.kh + i) * g.kw + j;
                let inside = valid_cols(g, j);
                let src = &cols[row * width..(row + 1) * width];
                for n in 0..g.n {
                    for oy in 0..g.oh {
                        let y = (oy * g.sh + i) as isize - g.ph as isize;
                        if y < 0 || y as usize >= g.h {
                            continue;
                        }
                        let s = &src[n * sp + oy * g.ow..n * sp + (oy + 1) * g.ow];
                        let d = &mut dx[n * img + (c * g.h + y as usize) * g.w..][..g.w];
                        for ox in inside.clone() {
                            d[ox * g.sw + j - g.pw] += s[ox];
                        }
                    }
                }
            }
        }
    }
}

/// `[N, A, B]` ↔ `[A, N, B]`: swaps the two leading axes of `src` into `dst`.
fn swap_leading<T: Real>(src: &[T], n: usize, a: usize, b: usize, dst: &mut [T]) {
    for i in 0..n {
        for k in 0..a {
            dst[(k * n + i) * b..(k * n + i + 1) * b].copy_from_slice(&src[(i * a + k) * b..(i * a + k + 1) * b]);
        }
    }
}

/// Images per im2col block: the unfolded block (`ck × block·sp` values) stays near 256 KiB,
/// inside L2 with the GEMM's packing buffers, yet wide enough for the GEMM to be efficient.
fn block_images(g: &ConvGeom) -> usize {
    (65_536 / (g.ck() * g.spatial()).max(1)).clamp(1, g.n.max(1))
}

/// Forward of a conv2d: per block of images, one GEMM `W [O, ck] · cols [ck, block·sp]`,
/// its `[O, block, sp]` result laid out as `[block, O, sp]`.
pub(crate) fn conv2d_values<T: Real>(g: &ConvGeom, x: &[T], w: &[T], b: Option<&[T]>) -> Vec<T> {
    let (ck, sp, img) = (g.ck(), g.spatial(), g.c * g.h * g.w);
    let nb = block_images(g);
    let mut cols = crate::nets::pool::zeros(ck * nb * sp);
    let mut y = crate::nets::pool::zeros(g.o * nb * sp);
    let mut out = crate::nets::pool::zeros(g.n * g.o * sp);
    for n0 in (0..g.n).step_by(nb) {
        let bg = ConvGeom { n: nb.min(g.n - n0), ..*g };
        let width = bg.n * sp;
        im2col(&bg, &x[n0 * img..(n0 + bg.n) * img], &mut cols[..ck * width]);
        let y = &mut y[..g.o * width];
        let beta = match b {
            Some(b) => {
                for (o, row) in y.chunks_exact_mut(width).enumerate() {
                    row.fill(b[o]);
                }
                T::ONE
            }
            None => T::ZERO,
        };
        gemm_into(g.o, ck, width, T::ONE, w, false, &cols[..ck * width], false, beta, y);
        swap_leading(y, g.o, bg.n, sp, &mut out[n0 * g.o * sp..(n0 + bg.n) * g.o * sp]);
    }
    out
}

/// Gradients of a convolution: input, weight and bias, each when asked for.
type ConvGrads<T> = (Option<Vec<T>>, Option<Vec<T>>, Option<Vec<T>>);

/// Gradients of a conv2d with respect to `x`, `w`, `b` (each only when asked), per block of
/// images: `dW += gy [O, block·sp] · colsᵀ`, `dcols = Wᵀ · gy`.
pub(crate) fn conv2d_backward<T: Real>(g: &ConvGeom, x: &[T], w: &[T], gy: &[T], want_x: bool, want_w: bool, want_b: bool) -> ConvGrads<T> {
    let (ck, sp, img) = (g.ck(), g.spatial(), g.c * g.h * g.w);
    let nb = block_images(g);
    let mut dx = want_x.then(|| crate::nets::pool::zeros(g.n * img));
    let mut dw = want_w.then(|| crate::nets::pool::zeros(g.o * ck));
    let mut db = want_b.then(|| crate::nets::pool::zeros(g.o));
    let mut gyt = crate::nets::pool::zeros(g.o * nb * sp);
    let mut cols = crate::nets::pool::zeros(ck * nb * sp);
    for n0 in (0..g.n).step_by(nb) {
        let bg = ConvGeom { n: nb.min(g.n - n0), ..*g };
        let width = bg.n * sp;
        // gy [block, O, sp] → [O, block·sp]
        let gyt = &mut gyt[..g.o * width];
        swap_leading(&gy[n0 * g.o * sp..(n0 + bg.n) * g.o * sp], bg.n, g.o, sp, gyt);
        let cols = &mut cols[..ck * width];
        if let Some(dw) = dw.as_mut() {
            im2col(&bg, &x[n0 * img..(n0 + bg.n) * img], cols);
            gemm_into(g.o, width, ck, T::ONE, gyt, false, cols, true, T::ONE, dw);
        }
        if let Some(db) = db.as_mut() {
            for (o, row) in gyt.chunks_exact(width).enumerate() {
                db[o] += row.iter().copied().sum::<T>();
            }
        }
        if let Some(dx) = dx.as_mut() {
            gemm_into(ck, g.o, width, T::ONE, w, true, gyt, false, T::ZERO, cols);
            col2im(&bg, cols, &mut dx[n0 * img..(n0 + bg.n) * img]);
        }
    }
    (dx, dw, db)
}

fn pool_geom(shape: &[usize], k: usize, s: usize, op: &'static str) -> Result<(usize, usize, usize, usize, usize, usize)> {
    if shape.len() != 4 || k == 0 || s == 0 || shape[2] < k || shape[3] < k {
        return Err(Error::invalid(op, format!("window {k}, stride {s} does not fit input {shape:?} (needs [N, C, H, W])")));
    }
    let (oh, ow) = ((shape[2] - k) / s + 1, (shape[3] - k) / s + 1);
    Ok((shape[0] * shape[1], shape[2], shape[3], oh, ow, k))
}

impl<T: Real> Tape<T> {
    /// 2-D convolution: `x [N, C, H, W]`, `w [O, C, kh, kw]`, optional `b [O]`, stride and
    /// zero padding per axis `(rows, cols)`; output `[N, O, oh, ow]` with
    /// `oh = (H + 2·ph − kh)/sh + 1`.
    pub fn conv2d(&mut self, x: Var, w: Var, b: Option<Var>, stride: (usize, usize), pad: (usize, usize)) -> Result<Var> {
        let g = ConvGeom::new(self.shape(x), self.shape(w), stride, pad)?;
        if let Some(b) = b
            && self.value(b).len() != g.o
        {
            return Err(Error::shape("conv2d (bias vs weight)", self.shape(b), self.shape(w)));
        }
        let out = conv2d_values(&g, self.value(x).data(), self.value(w).data(), b.map(|b| self.value(b).data()));
        let t = Tensor::from_parts(vec![g.n, g.o, g.oh, g.ow], out);
        let mut inputs = vec![x, w];
        inputs.extend(b);
        Ok(self.push(t, Op::Conv2d { x, w, b, g }, &inputs))
    }
    /// 1-D convolution: `x [N, C, L]`, `w [O, C, k]`, optional `b [O]`; output `[N, O, L']`
    /// with `L' = (L + 2·pad − k)/stride + 1`. Recorded as a conv2d over a height of 1.
    pub fn conv1d(&mut self, x: Var, w: Var, b: Option<Var>, stride: usize, pad: usize) -> Result<Var> {
        let (xs, ws) = (self.shape(x).to_vec(), self.shape(w).to_vec());
        if xs.len() != 3 || ws.len() != 3 {
            return Err(Error::shape("conv1d (input [N,C,L] vs weight [O,C,k])", &xs, &ws));
        }
        let x4 = self.reshape(x, &[xs[0], xs[1], 1, xs[2]])?;
        let w4 = self.reshape(w, &[ws[0], ws[1], 1, ws[2]])?;
        let y = self.conv2d(x4, w4, b, (1, stride), (0, pad))?;
        let ys = self.shape(y).to_vec();
        self.reshape(y, &[ys[0], ys[1], ys[3]])
    }
    /// Max pooling over `k×k` windows with stride `s`, no padding, on `[N, C, H, W]`.
    pub fn max_pool2d(&mut self, x: Var, k: usize, s: usize) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        let (planes, h, w, oh, ow, k) = pool_geom(&shape, k, s, "max_pool2d")?;
        let xv = self.value(x).data();
        let mut out = Vec::with_capacity(planes * oh * ow);
        let mut argmax = Vec::with_capacity(planes * oh * ow);
        for p in 0..planes {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut best = p * h * w + oy * s * w + ox * s;
                    for i in 0..k {
                        for j in 0..k {
                            let idx = p * h * w + (oy * s + i) * w + ox * s + j;
                            if xv[idx] > xv[best] {
                                best = idx;
                            }
                        }
                    }
                    out.push(xv[best]);
                    argmax.push(best);
                }
            }
        }
        let t = Tensor::from_parts(vec![shape[0], shape[1], oh, ow], out);
        Ok(self.push(t, Op::MaxPool2d { x, argmax }, &[x]))
    }
    /// Average pooling over `k×k` windows with stride `s`, no padding, on `[N, C, H, W]`.
    pub fn avg_pool2d(&mut self, x: Var, k: usize, s: usize) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        let (planes, h, w, oh, ow, k) = pool_geom(&shape, k, s, "avg_pool2d")?;
        let xv = self.value(x).data();
        let inv = T::ONE / T::from_f64((k * k) as f64);
        let mut out = Vec::with_capacity(planes * oh * ow);
        for p in 0..planes {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = T::ZERO;
                    for i in 0..k {
                        for j in 0..k {
                            acc += xv[p * h * w + (oy * s + i) * w + ox * s + j];
                        }
                    }
                    out.push(acc * inv);
                }
            }
        }
        let t = Tensor::from_parts(vec![shape[0], shape[1], oh, ow], out);
        Ok(self.push(t, Op::AvgPool2d { x, k, s }, &[x]))
    }
}

/// Gradient of average pooling: each output's gradient spread evenly over its window.
pub(crate) fn avg_pool_backward<T: Real>(xshape: &[usize], k: usize, s: usize, gy: &[T]) -> Vec<T> {
    let (planes, h, w) = (xshape[0] * xshape[1], xshape[2], xshape[3]);
    let (oh, ow) = ((h - k) / s + 1, (w - k) / s + 1);
    let inv = T::ONE / T::from_f64((k * k) as f64);
    let mut dx = crate::nets::pool::zeros(planes * h * w);
    for p in 0..planes {
        for oy in 0..oh {
            for ox in 0..ow {
                let gv = gy[(p * oh + oy) * ow + ox] * inv;
                for i in 0..k {
                    for j in 0..k {
                        dx[p * h * w + (oy * s + i) * w + ox * s + j] += gv;
                    }
                }
            }
        }
    }
    dx
}
