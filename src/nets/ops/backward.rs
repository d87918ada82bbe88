//! The backward of every op, twice: `numeric` computes gradients as plain tensors with fused
//! kernels (the training path); `symbolic` records them as new differentiable nodes (for
//! losses on gradients). Both follow the same math, stated once per op in `numeric`.

use super::conv::{avg_pool_backward, conv2d_backward};
use super::elementwise::{BinaryKind, UnaryKind, binary_values, broadcast_to, sum_to};
use crate::nets::real::{Real, map2, map3};
use crate::nets::tape::{Op, Tape, Var, accumulate};
use crate::nets::tensor::{Tensor, gemm_into};
use crate::{Error, Result};

/// The inputs of an op, in a fixed order.
pub(crate) fn inputs<T>(op: &Op<T>) -> Vec<Var> {
    use Op::*;
    match op {
        Leaf => vec![],
        MatMul { a, b, .. } | Binary { a, b, .. } | Select { a, b, .. } => vec![*a, *b],
        Linear { x, w, b } | Conv2d { x, w, b, .. } => {
            let mut v = vec![*x, *w];
            v.extend(*b);
            v
        }
        LayerNorm { x, gamma, beta, .. } => vec![*x, *gamma, *beta],
        LstmCell { gi, gh, c, .. } => vec![*gi, *gh, *c],
        Concat { parts, .. } => parts.clone(),
        Unary { a, .. }
        | Clamp { a, .. }
        | SumAll { a }
        | SumAxis { a, .. }
        | SumTo { a }
        | BroadcastTo { a }
        | Softmax { a }
        | LogSoftmax { a }
        | Reshape { a }
        | Transpose { a }
        | Slice { a, .. }
        | IndexRows { a, .. }
        | GatherCols { a, .. } => vec![*a],
        MaxPool2d { x, .. } | AvgPool2d { x, .. } => vec![*x],
    }
}

/// `op(a)·op(b)` on raw storage: `a` stored `[ar, ac]`, `b` stored `[br, bc]`.
#[allow(clippy::too_many_arguments)]
fn mm<T: Real>(a: &[T], ar: usize, ac: usize, ta: bool, b: &[T], br: usize, bc: usize, tb: bool) -> Vec<T> {
    let (m, k) = if ta { (ac, ar) } else { (ar, ac) };
    let n = if tb { br } else { bc };
    let mut out = crate::nets::pool::zeros(m * n);
    gemm_into(m, k, n, T::ONE, a, ta, b, tb, T::ZERO, &mut out);
    out
}

fn zip_map<T: Real>(a: &Tensor<T>, b: &Tensor<T>, f: impl Fn(T, T) -> T) -> Tensor<T> {
    Tensor::from_parts(a.shape().to_vec(), map2(a.data(), b.data(), f))
}

/// The kinds whose derivative can be computed from the output alone (`y > 0 ⇔ x > 0` for
/// ELU with α > 0 and LeakyReLU with a positive slope).
fn y_only<T: Real>(k: UnaryKind<T>) -> Option<UnaryKind<T>> {
    match k {
        UnaryKind::Elu(a) if a > T::ZERO => Some(k),
        UnaryKind::LeakyRelu(s) if s > T::ZERO => Some(k),
        UnaryKind::Relu | UnaryKind::Tanh | UnaryKind::Sigmoid | UnaryKind::Exp => Some(k),
        _ => None,
    }
}

/// `g[i] *= f(y[i])`, vectorized.
#[inline(always)]
fn simd_scale<T: Real>(g: &mut [T], y: &[T], f: impl Fn(T) -> T) {
    crate::nets::real::simd(
        #[inline(always)]
        || {
            let y = &y[..g.len()];
            for i in 0..g.len() {
                g[i] *= f(y[i]);
            }
        },
    )
}

/// Accumulates the input gradients of node `out` (whose output gradient is `g`).
pub(crate) fn numeric<T: Real>(tape: &Tape<T>, out: Var, g_owned: Tensor<T>, grads: &mut [Option<Tensor<T>>]) -> Result<()> {
    let g = &g_owned;
    let node = &tape.nodes[out.0];
    let val = |v: Var| tape.value(v);
    let need = |v: Var| tape.needs(v);
    match &node.op {
        Op::Leaf => {}
        Op::MatMul { a, b, ta, tb } => {
            // C = op(A)·op(B):  d op(A) = G·op(B)ᵀ,  d op(B) = op(A)ᵀ·G
            let (av, bv) = (val(*a), val(*b));
            let (ar, ac) = (av.rows(), av.cols());
            let (br, bc) = (bv.shape()[0], bv.shape()[1]);
            let (gr, gc) = (g.rows(), g.cols());
            if need(*a) {
                let d = if *ta {
                    mm(bv.data(), br, bc, *tb, g.data(), gr, gc, true)
                } else {
                    mm(g.data(), gr, gc, false, bv.data(), br, bc, !tb)
                };
                accumulate(grads, *a, Tensor::from_parts(av.shape().to_vec(), d));
            }
            if need(*b) {
                let d = if *tb {
                    mm(g.data(), gr, gc, true, av.data(), ar, ac, *ta)
                } else {
                    mm(av.data(), ar, ac, !ta, g.data(), gr, gc, false)
                };
                accumulate(grads, *b, Tensor::from_parts(bv.shape().to_vec(), d));
            }
        }
        Op::Linear { x, w, b } => {
            // y = x·Wᵀ + b:  dx = G·W,  dW = Gᵀ·x,  db = Σ_rows G
            let (xv, wv) = (val(*x), val(*w));
            let (rows, k, n) = (xv.rows(), xv.cols(), wv.shape()[0]);
            if need(*x) {
                let d = mm(g.data(), rows, n, false, wv.data(), n, k, false);
                accumulate(grads, *x, Tensor::from_parts(xv.shape().to_vec(), d));
            }
            if need(*w) {
                let d = mm(g.data(), rows, n, true, xv.data(), rows, k, false);
                accumulate(grads, *w, Tensor::from_parts(wv.shape().to_vec(), d));
            }
            if let Some(b) = b
                && need(*b)
            {
                accumulate(grads, *b, sum_to(g, val(*b).shape()));
            }
        }
        Op::Binary { kind, a, b } => {
            let (av, bv) = (val(*a), val(*b));
            let (ga, gb): (Option<Tensor<T>>, Option<Tensor<T>>) = match kind {
                BinaryKind::Add => (Some(g.pooled_copy()), Some(g.pooled_copy())),
                BinaryKind::Sub => (Some(g.pooled_copy()), Some(g.map(|v| -v))),
                // d(ab) = b·da + a·db
                BinaryKind::Mul => (
                    need(*a).then(|| binary_values(g, bv, |x, y| x * y)).transpose()?,
                    need(*b).then(|| binary_values(g, av, |x, y| x * y)).transpose()?,
                ),
                // d(a/b) = da/b − (a/b)·db/b
                BinaryKind::Div => (
                    need(*a).then(|| binary_values(g, bv, |x, y| x / y)).transpose()?,
                    need(*b).then(|| binary_values(&zip_map(g, &node.value, |x, y| -x * y), bv, |x, y| x / y)).transpose()?,
                ),
                BinaryKind::Min | BinaryKind::Max => {
                    let (sa, sb) = (broadcast_to(av, g.shape())?, broadcast_to(bv, g.shape())?);
                    let first = |x: T, y: T| if *kind == BinaryKind::Min { x <= y } else { x >= y };
                    let pick = |to_a: bool| {
                        let d = g
                            .data()
                            .iter()
                            .zip(sa.data().iter().zip(sb.data()))
                            .map(|(&gv, (&x, &y))| if first(x, y) == to_a { gv } else { T::ZERO });
                        Tensor::from_parts(g.shape().to_vec(), d.collect())
                    };
                    (Some(pick(true)), Some(pick(false)))
                }
            };
            if let (true, Some(ga)) = (need(*a), ga) {
                accumulate(grads, *a, sum_to(&ga, av.shape()));
            }
            if let (true, Some(gb)) = (need(*b), gb) {
                accumulate(grads, *b, sum_to(&gb, bv.shape()));
            }
        }
        Op::Unary { kind, a } => {
            let yv = node.value.data();
            if let Some(k) = y_only(*kind) {
                // the derivative is a function of the output alone: scale g in place
                let mut g = g_owned;
                super::elementwise::with_kind!(k, K, p => simd_scale(g.data_mut(), yv, move |y| super::elementwise::dfy_k::<T, K>(p, y)));
                accumulate(grads, *a, g);
                return Ok(());
            }
            let xv = val(*a).data();
            let d = super::elementwise::with_kind!(*kind, K, p => map3(g.data(), xv, yv, #[inline(always)] move |gv, x, y| gv * super::elementwise::df_k::<T, K>(p, x, y)));
            accumulate(grads, *a, Tensor::from_parts(g.shape().to_vec(), d));
        }
        Op::Clamp { a, lo, hi } => {
            let d = zip_map(g, val(*a), |gv, x| if x >= *lo && x <= *hi { gv } else { T::ZERO });
            accumulate(grads, *a, d);
        }
        Op::Select { mask, a, b } => {
            let part = |keep: bool| {
                let d = g.data().iter().zip(mask).map(|(&gv, &m)| if m == keep { gv } else { T::ZERO }).collect();
                Tensor::from_parts(g.shape().to_vec(), d)
            };
            if need(*a) {
                accumulate(grads, *a, part(true));
            }
            if need(*b) {
                accumulate(grads, *b, part(false));
            }
        }
        Op::SumAll { a } => accumulate(grads, *a, Tensor::full(val(*a).shape(), g.data()[0])),
        Op::SumAxis { a, axis, .. } => {
            let mut kshape = val(*a).shape().to_vec();
            kshape[*axis] = 1;
            let gk = g.clone().reshape(&kshape)?;
            accumulate(grads, *a, broadcast_to(&gk, val(*a).shape())?);
        }
        Op::SumTo { a } => accumulate(grads, *a, broadcast_to(g, val(*a).shape())?),
        Op::BroadcastTo { a } => accumulate(grads, *a, sum_to(g, val(*a).shape())),
        Op::Softmax { a } => {
            // dx = y ⊙ (g − Σ_row g⊙y)
            let (y, c) = (node.value.data(), g.cols());
            let mut d = crate::nets::pool::zeros(g.len());
            for ((dr, gr), yr) in d.chunks_exact_mut(c).zip(g.data().chunks_exact(c)).zip(y.chunks_exact(c)) {
                let s: T = gr.iter().zip(yr).map(|(&a, &b)| a * b).sum();
                dr.iter_mut().zip(gr.iter().zip(yr)).for_each(|(o, (&gv, &yv))| *o = yv * (gv - s));
            }
            accumulate(grads, *a, Tensor::from_parts(g.shape().to_vec(), d));
        }
        Op::LogSoftmax { a } => {
            // dx = g − softmax(x)·Σ_row g,  softmax(x) = exp(y)
            let (y, c) = (node.value.data(), g.cols());
            let mut d = crate::nets::pool::zeros(g.len());
            for ((dr, gr), yr) in d.chunks_exact_mut(c).zip(g.data().chunks_exact(c)).zip(y.chunks_exact(c)) {
                let s: T = gr.iter().copied().sum();
                dr.iter_mut().zip(gr.iter().zip(yr)).for_each(|(o, (&gv, &yv))| *o = gv - yv.exp() * s);
            }
            accumulate(grads, *a, Tensor::from_parts(g.shape().to_vec(), d));
        }
        Op::Reshape { a } => accumulate(grads, *a, g.pooled_copy().reshape(val(*a).shape())?),
        Op::Transpose { a } => accumulate(grads, *a, g.t()?),
        Op::Concat { parts, axis } => {
            let mut off = 0;
            for &p in parts {
                let len = val(p).shape()[*axis];
                if need(p) {
                    accumulate(grads, p, super::shape::slice_values(g, *axis, off, off + len)?);
                }
                off += len;
            }
        }
        Op::LstmCell { gi, gh, c, saved } => {
            let cv = val(*c);
            let (rows, n) = (cv.rows(), cv.cols());
            let (dpre, dc) = super::lstm::backward(g.data(), cv.data(), saved, rows, n);
            // gi and gh enter as a sum: both get d(gi + gh)
            let dpre = Tensor::from_parts(vec![rows, 4 * n], dpre);
            match (need(*gi), need(*gh)) {
                (true, true) => {
                    accumulate(grads, *gi, dpre.pooled_copy());
                    accumulate(grads, *gh, dpre);
                }
                (true, false) => accumulate(grads, *gi, dpre),
                (false, true) => accumulate(grads, *gh, dpre),
                (false, false) => crate::nets::pool::give(dpre.into_data()),
            }
            if need(*c) {
                accumulate(grads, *c, Tensor::from_parts(vec![rows, n], dc));
            } else {
                crate::nets::pool::give(dc);
            }
        }
        Op::Slice { a, axis, start } => {
            let av = val(*a);
            let (outer, len, inner) = super::shape::split_at_axis(av.shape(), *axis);
            let sl = g.shape()[*axis];
            let mut d = crate::nets::pool::zeros(av.len());
            for o in 0..outer {
                let dst = o * len * inner + start * inner;
                d[dst..dst + sl * inner].copy_from_slice(&g.data()[o * sl * inner..(o + 1) * sl * inner]);
            }
            accumulate(grads, *a, Tensor::from_parts(av.shape().to_vec(), d));
        }
        Op::IndexRows { a, idx } => {
            let av = val(*a);
            let c = av.cols();
            let mut d = crate::nets::pool::zeros(av.len());
            for (r, &i) in idx.iter().enumerate() {
                d[i * c..(i + 1) * c].iter_mut().zip(g.row(r)).for_each(|(o, &v)| *o += v);
            }
            accumulate(grads, *a, Tensor::from_parts(av.shape().to_vec(), d));
        }
        Op::GatherCols { a, idx } => {
            let av = val(*a);
            let c = av.cols();
            let mut d = crate::nets::pool::zeros(av.len());
            for (r, &i) in idx.iter().enumerate() {
                d[r * c + i] += g.data()[r];
            }
            accumulate(grads, *a, Tensor::from_parts(av.shape().to_vec(), d));
        }
        Op::LayerNorm { x, gamma, beta, mean, rstd } => {
            // x̂ = (x − μ)·r;  dγ = Σ g·x̂;  dβ = Σ g;  dx = r·(ĝ − mean(ĝ) − x̂·mean(ĝ·x̂)), ĝ = g·γ
            let (xv, gv) = (val(*x), val(*gamma).data());
            let c = xv.cols();
            let inv_c = T::ONE / T::from_f64(c as f64);
            let mut dx = crate::nets::pool::zeros(xv.len());
            let mut dg = crate::nets::pool::zeros(c);
            let mut db = crate::nets::pool::zeros(c);
            let mut xhat = crate::nets::pool::zeros(c);
            let mut gh = crate::nets::pool::zeros(c);
            for r in 0..xv.rows() {
                let (xr, gr) = (xv.row(r), g.row(r));
                for j in 0..c {
                    xhat[j] = (xr[j] - mean[r]) * rstd[r];
                    gh[j] = gr[j] * gv[j];
                    dg[j] += gr[j] * xhat[j];
                    db[j] += gr[j];
                }
                let m1 = gh.iter().copied().sum::<T>() * inv_c;
                let m2 = gh.iter().zip(&xhat).map(|(&a, &b)| a * b).sum::<T>() * inv_c;
                for j in 0..c {
                    dx[r * c + j] = rstd[r] * (gh[j] - m1 - xhat[j] * m2);
                }
            }
            if need(*x) {
                accumulate(grads, *x, Tensor::from_parts(xv.shape().to_vec(), dx));
            }
            if need(*gamma) {
                accumulate(grads, *gamma, Tensor::from_parts(val(*gamma).shape().to_vec(), dg));
            }
            if need(*beta) {
                accumulate(grads, *beta, Tensor::from_parts(val(*beta).shape().to_vec(), db));
            }
        }
        Op::Conv2d { x, w, b, g: geom } => {
            let want_b = b.is_some_and(need);
            let (dx, dw, db) = conv2d_backward(geom, val(*x).data(), val(*w).data(), g.data(), need(*x), need(*w), want_b);
            if let Some(d) = dx {
                accumulate(grads, *x, Tensor::from_parts(val(*x).shape().to_vec(), d));
            }
            if let Some(d) = dw {
                accumulate(grads, *w, Tensor::from_parts(val(*w).shape().to_vec(), d));
            }
            if let (Some(b), Some(d)) = (b, db) {
                accumulate(grads, *b, Tensor::from_parts(val(*b).shape().to_vec(), d));
            }
        }
        Op::MaxPool2d { x, argmax } => {
            let mut d = crate::nets::pool::zeros(val(*x).len());
            for (&i, &gv) in argmax.iter().zip(g.data()) {
                d[i] += gv;
            }
            accumulate(grads, *x, Tensor::from_parts(val(*x).shape().to_vec(), d));
        }
        Op::AvgPool2d { x, k, s } => {
            let d = avg_pool_backward(val(*x).shape(), *k, *s, g.data());
            accumulate(grads, *x, Tensor::from_parts(val(*x).shape().to_vec(), d));
        }
    }
    crate::nets::pool::give(g_owned.into_data());
    Ok(())
}

fn add_sym<T: Real>(tape: &mut Tape<T>, grads: &mut [Option<Var>], reach: &[bool], v: Var, g: Var) -> Result<()> {
    if !reach[v.0] {
        return Ok(());
    }
    grads[v.0] = Some(match grads[v.0] {
        Some(e) => tape.add(e, g)?,
        None => g,
    });
    Ok(())
}

/// Records the input gradients of node `out` given its recorded output gradient `g`.
pub(crate) fn symbolic<T: Real>(tape: &mut Tape<T>, out: Var, g: Var, reach: &[bool], grads: &mut [Option<Var>]) -> Result<()> {
    let op = tape.nodes[out.0].op.clone();
    let shape_of = |t: &Tape<T>, v: Var| t.shape(v).to_vec();
    let r = |v: Var| reach[v.0];
    macro_rules! give {
        ($v:expr, $g:expr) => {
            add_sym(tape, grads, reach, $v, $g)?
        };
    }
    match op {
        Op::Leaf => {}
        Op::MatMul { a, b, ta, tb } => {
            let (a2, a_shape) = (a, shape_of(tape, a));
            let a2 = if a_shape.len() > 2 {
                let rows = tape.value(a).rows();
                tape.reshape(a2, &[rows, *a_shape.last().unwrap()])?
            } else {
                a2
            };
            let g2 = {
                let gs = shape_of(tape, g);
                if gs.len() > 2 { tape.reshape(g, &[tape.value(g).rows(), *gs.last().unwrap()])? } else { g }
            };
            if r(a) {
                let d = if ta { tape.matmul_t(b, tb, g2, true)? } else { tape.matmul_t(g2, false, b, !tb)? };
                let d = tape.reshape(d, &a_shape)?;
                give!(a, d);
            }
            if r(b) {
                let d = if tb { tape.matmul_t(g2, true, a2, ta)? } else { tape.matmul_t(a2, !ta, g2, false)? };
                give!(b, d);
            }
        }
        Op::Linear { x, w, b } => {
            if r(x) {
                let d = tape.matmul_t(g, false, w, false)?;
                give!(x, d);
            }
            if r(w) || b.is_some_and(r) {
                let gs = shape_of(tape, g);
                let rows = tape.value(g).rows();
                let g2 = tape.reshape(g, &[rows, *gs.last().unwrap()])?;
                if r(w) {
                    let xr = tape.value(x).rows();
                    let xc = tape.value(x).cols();
                    let x2 = tape.reshape(x, &[xr, xc])?;
                    let d = tape.matmul_t(g2, true, x2, false)?;
                    give!(w, d);
                }
                if let Some(b) = b
                    && r(b)
                {
                    let bs = shape_of(tape, b);
                    let d = tape.sum_to(g2, &bs)?;
                    give!(b, d);
                }
            }
        }
        Op::Binary { kind, a, b } => {
            let (ash, bsh) = (shape_of(tape, a), shape_of(tape, b));
            let (ga, gb) = match kind {
                BinaryKind::Add => (g, g),
                BinaryKind::Sub => (g, tape.neg(g)),
                BinaryKind::Mul => (tape.mul(g, b)?, tape.mul(g, a)?),
                BinaryKind::Div => {
                    let ga = tape.div(g, b)?;
                    let gy = tape.mul(g, out)?;
                    let q = tape.div(gy, b)?;
                    (ga, tape.neg(q))
                }
                BinaryKind::Min | BinaryKind::Max => {
                    let os = shape_of(tape, out);
                    let sa = broadcast_to(tape.value(a), &os)?;
                    let sb = broadcast_to(tape.value(b), &os)?;
                    let m: Vec<bool> =
                        sa.data().iter().zip(sb.data()).map(|(&x, &y)| if kind == BinaryKind::Min { x <= y } else { x >= y }).collect();
                    let z = tape.constant(Tensor::zeros(&os));
                    (tape.select(&m, g, z)?, tape.select(&m, z, g)?)
                }
            };
            if r(a) {
                let d = tape.sum_to(ga, &ash)?;
                give!(a, d);
            }
            if r(b) {
                let d = tape.sum_to(gb, &bsh)?;
                give!(b, d);
            }
        }
        Op::Unary { kind, a } => {
            use UnaryKind::*;
            let const_of = |t: &mut Tape<T>, f: &dyn Fn(T) -> T| {
                let c = t.value(a).map(f);
                t.constant(c)
            };
            // dy/dx as a recorded value, so that it can be differentiated again.
            let d = match kind {
                Neg => Some(tape.neg(g)),
                AddScalar(_) => Some(g),
                MulScalar(s) => Some(tape.mul_scalar(g, s)),
                _ => None,
            };
            let d = match d {
                Some(d) => d,
                None => {
                    let dydx = match kind {
                        Exp => out,
                        Log => tape.recip(a),
                        Sqrt => {
                            let t = tape.recip(out);
                            tape.mul_scalar(t, T::from_f64(0.5))
                        }
                        Recip => {
                            let t = tape.square(out);
                            tape.neg(t)
                        }
                        Abs | Relu | LeakyRelu(_) => const_of(tape, &|x| kind.df(x, T::ZERO)),
                        Square => tape.mul_scalar(a, T::from_f64(2.0)),
                        Tanh => {
                            let t = tape.square(out);
                            let t = tape.neg(t);
                            tape.add_scalar(t, T::ONE)
                        }
                        Sigmoid => {
                            let t = tape.neg(out);
                            let t = tape.add_scalar(t, T::ONE);
                            tape.mul(out, t)?
                        }
                        Elu(al) => {
                            // 1 where x > 0, y + α elsewhere
                            let pos = const_of(tape, &|x| if x > T::ZERO { T::ONE } else { T::ZERO });
                            let neg = const_of(tape, &|x| if x > T::ZERO { T::ZERO } else { T::ONE });
                            let ya = tape.add_scalar(out, al);
                            let t = tape.mul(neg, ya)?;
                            tape.add(pos, t)?
                        }
                        Softplus => tape.sigmoid(a),
                        Mish => {
                            // tanh(sp) + x·σ(x)·(1 − tanh²(sp))
                            let sp = tape.softplus(a);
                            let t = tape.tanh(sp);
                            let t2 = tape.square(t);
                            let t2 = tape.neg(t2);
                            let one_m = tape.add_scalar(t2, T::ONE);
                            let s = tape.sigmoid(a);
                            let xs = tape.mul(a, s)?;
                            let rhs = tape.mul(xs, one_m)?;
                            tape.add(t, rhs)?
                        }
                        Pow(p) => {
                            let t = tape.pow(a, p - T::ONE);
                            tape.mul_scalar(t, p)
                        }
                        Huber(dl) => tape.clamp(a, -dl, dl),
                        Neg | AddScalar(_) | MulScalar(_) => unreachable!("handled above"),
                    };
                    tape.mul(g, dydx)?
                }
            };
            give!(a, d);
        }
        Op::Clamp { a, lo, hi } => {
            let m: Vec<bool> = tape.value(a).data().iter().map(|&x| x >= lo && x <= hi).collect();
            let z = tape.constant(Tensor::zeros(&shape_of(tape, g)));
            let d = tape.select(&m, g, z)?;
            give!(a, d);
        }
        Op::Select { mask, a, b } => {
            let z = tape.constant(Tensor::zeros(&shape_of(tape, g)));
            if r(a) {
                let d = tape.select(&mask, g, z)?;
                give!(a, d);
            }
            if r(b) {
                let d = tape.select(&mask, z, g)?;
                give!(b, d);
            }
        }
        Op::SumAll { a } | Op::SumTo { a } => {
            let s = shape_of(tape, a);
            let d = tape.broadcast_to(g, &s)?;
            give!(a, d);
        }
        Op::SumAxis { a, axis, .. } => {
            let s = shape_of(tape, a);
            let mut ks = s.clone();
            ks[axis] = 1;
            let gk = tape.reshape(g, &ks)?;
            let d = tape.broadcast_to(gk, &s)?;
            give!(a, d);
        }
        Op::BroadcastTo { a } => {
            let s = shape_of(tape, a);
            let d = tape.sum_to(g, &s)?;
            give!(a, d);
        }
        Op::Softmax { a } => {
            let last = tape.shape(out).len() - 1;
            let gy = tape.mul(g, out)?;
            let s = tape.sum_axis(gy, last, true)?;
            let diff = tape.sub(g, s)?;
            let d = tape.mul(out, diff)?;
            give!(a, d);
        }
        Op::LogSoftmax { a } => {
            let last = tape.shape(out).len() - 1;
            let sm = tape.exp(out);
            let s = tape.sum_axis(g, last, true)?;
            let t = tape.mul(sm, s)?;
            let d = tape.sub(g, t)?;
            give!(a, d);
        }
        Op::Reshape { a } => {
            let s = shape_of(tape, a);
            let d = tape.reshape(g, &s)?;
            give!(a, d);
        }
        Op::Transpose { a } => {
            let d = tape.transpose(g)?;
            give!(a, d);
        }
        Op::Concat { parts, axis } => {
            let mut off = 0;
            for p in parts {
                let len = tape.shape(p)[axis];
                if r(p) {
                    let d = tape.slice(g, axis, off, off + len)?;
                    give!(p, d);
                }
                off += len;
            }
        }
        Op::Slice { a, axis, start } => {
            let s = shape_of(tape, a);
            let sl = tape.shape(g)[axis];
            let mut pieces = Vec::new();
            if start > 0 {
                let mut zs = s.clone();
                zs[axis] = start;
                pieces.push(tape.constant(Tensor::zeros(&zs)));
            }
            pieces.push(g);
            if start + sl < s[axis] {
                let mut zs = s.clone();
                zs[axis] = s[axis] - start - sl;
                pieces.push(tape.constant(Tensor::zeros(&zs)));
            }
            let d = tape.concat(&pieces, axis)?;
            give!(a, d);
        }
        Op::IndexRows { a, idx } => {
            // dA = Pᵀ·G with P the one-hot [len(idx), rows] selection matrix.
            let s = shape_of(tape, a);
            let rows = tape.value(a).rows();
            let mut p = Tensor::zeros(&[idx.len(), rows]);
            for (r_, &i) in idx.iter().enumerate() {
                p.data_mut()[r_ * rows + i] = T::ONE;
            }
            let p = tape.constant(p);
            let d = tape.matmul_t(p, true, g, false)?;
            let d = tape.reshape(d, &s)?;
            give!(a, d);
        }
        Op::GatherCols { a, idx } => {
            let s = shape_of(tape, a);
            let c = s[1];
            let mut oh = Tensor::zeros(&s);
            for (r_, &i) in idx.iter().enumerate() {
                oh.data_mut()[r_ * c + i] = T::ONE;
            }
            let oh = tape.constant(oh);
            let d = tape.mul(oh, g)?;
            give!(a, d);
        }
        Op::LayerNorm { .. } | Op::LstmCell { .. } | Op::Conv2d { .. } | Op::MaxPool2d { .. } | Op::AvgPool2d { .. } => {
            return Err(Error::Unsupported(format!(
                "second-order gradient through {} (no differentiable backward; keep it off the path from the inputs of grad_graph)",
                match op {
                    Op::LayerNorm { .. } => "layer_norm",
                    Op::LstmCell { .. } => "lstm_cell",
                    Op::Conv2d { .. } => "conv2d",
                    _ => "pooling",
                }
            )));
        }
    }
    Ok(())
}
