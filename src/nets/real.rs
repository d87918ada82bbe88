//! The scalar types a tensor can hold: `f32` for training, `f64` for gradient checks.

use std::fmt::{Debug, Display};
use std::iter::Sum;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// A floating-point scalar with the math the ops need and a GEMM kernel.
pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + PartialOrd
    + Debug
    + Display
    + Sum
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    /// The dtype name used in safetensors headers (`"F32"`, `"F64"`).
    const DTYPE: &'static str;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sqrt(self) -> Self;
    /// Runs `f` on this thread's buffer pool for this type ([`super::pool`]); `None` when
    /// the pool is unavailable (thread teardown).
    #[doc(hidden)]
    fn with_pool<R>(f: impl FnOnce(&mut super::pool::Pool<Self>) -> R) -> Option<R>;
    fn tanh(self) -> Self;
    fn powf(self, p: Self) -> Self;
    fn abs(self) -> Self;
    fn ln_1p(self) -> Self;
    fn is_finite(self) -> bool;
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        if self >= o { self } else { o }
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        if self <= o { self } else { o }
    }
    /// `exp` fast enough for activations in the training loop. For `f32` a polynomial
    /// (relative error below 2e-7 on the clamped range, auto-vectorizes); for `f64` the
    /// exact `exp` so that gradient checks see exact math.
    fn fast_exp(self) -> Self;
    /// `tanh` that vectorizes, for the fused LSTM cell. For `f32` within 3 ulp of the exact
    /// value (tested), where libm's scalar `tanhf` was a fifth of an LSTM step; for `f64`
    /// the exact `tanh`.
    fn fast_tanh(self) -> Self;
    /// `Σ a[i]·b[i]` over the common length. `f32` uses AVX-512 or AVX2+FMA kernels when the
    /// CPU has them (the batch-1 inference path); the order of summation depends only on
    /// the length and the CPU's kernel, so repeated calls agree bit for bit.
    fn dot(a: &[Self], b: &[Self]) -> Self {
        let mut s = Self::ZERO;
        for (x, y) in a.iter().zip(b) {
            s += *x * *y;
        }
        s
    }
    /// `out[j] = Σ_i x[i]·w[j·k + i]` for `j < n`: a matrix–vector product with `w` stored
    /// `[n, k]` (a Linear weight). `f32` has an AVX-512 kernel working on 8 rows at once.
    fn gemv_rows(x: &[Self], w: &[Self], n: usize, k: usize, out: &mut [Self]) {
        for j in 0..n {
            out[j] = Self::dot(&x[..k], &w[j * k..(j + 1) * k]);
        }
    }
    /// `C ← α·op(A)·op(B) + β·C` on raw strided row-major storage.
    ///
    /// # Safety
    /// Pointers and strides must describe valid `m×k`, `k×n`, `m×n` matrices.
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: *const Self,
        rsa: isize,
        csa: isize,
        b: *const Self,
        rsb: isize,
        csb: isize,
        beta: Self,
        c: *mut Self,
        rsc: isize,
        csc: isize,
    );
}

macro_rules! impl_real {
    ($t:ty, $dt:expr, $gemm:path, $dot:path) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const DTYPE: &'static str = $dt;
            #[inline(always)]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline(always)]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn tanh(self) -> Self {
                <$t>::tanh(self)
            }
            fn with_pool<R>(f: impl FnOnce(&mut super::pool::Pool<Self>) -> R) -> Option<R> {
                thread_local! {
                    static POOL: std::cell::RefCell<super::pool::Pool<$t>> = std::cell::RefCell::new(super::pool::Pool::default());
                }
                POOL.try_with(|p| p.try_borrow_mut().ok().map(|mut p| f(&mut p))).ok().flatten()
            }
            #[inline(always)]
            fn powf(self, p: Self) -> Self {
                <$t>::powf(self, p)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn ln_1p(self) -> Self {
                <$t>::ln_1p(self)
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline(always)]
            fn fast_exp(self) -> Self {
                fast_exp_impl(self)
            }
            #[inline(always)]
            fn fast_tanh(self) -> Self {
                self.fast_tanh_impl()
            }
            #[inline]
            fn dot(a: &[Self], b: &[Self]) -> Self {
                $dot(a, b)
            }
            fn gemv_rows(x: &[Self], w: &[Self], n: usize, k: usize, out: &mut [Self]) {
                gemv_rows_impl(x, w, n, k, out)
            }
            unsafe fn gemm(
                m: usize,
                k: usize,
                n: usize,
                alpha: Self,
                a: *const Self,
                rsa: isize,
                csa: isize,
                b: *const Self,
                rsb: isize,
                csb: isize,
                beta: Self,
                c: *mut Self,
                rsc: isize,
                csc: isize,
            ) {
                unsafe { $gemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) }
            }
        }
    };
}

trait GemvRows: Sized {
    fn run(x: &[Self], w: &[Self], n: usize, k: usize, out: &mut [Self]);
}
impl GemvRows for f64 {
    fn run(x: &[f64], w: &[f64], n: usize, k: usize, out: &mut [f64]) {
        for j in 0..n {
            out[j] = dot_generic(&x[..k], &w[j * k..(j + 1) * k]);
        }
    }
}
impl GemvRows for f32 {
    fn run(x: &[f32], w: &[f32], n: usize, k: usize, out: &mut [f32]) {
        assert!(x.len() >= k && w.len() >= n * k && out.len() >= n, "gemv_rows: operand sizes");
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: feature detected; sizes checked above.
            unsafe { gemv_rows_f32_avx512(x, w, n, k, out) };
            return;
        }
        for j in 0..n {
            out[j] = dot_f32(&x[..k], &w[j * k..(j + 1) * k]);
        }
    }
}
fn gemv_rows_impl<T: GemvRows>(x: &[T], w: &[T], n: usize, k: usize, out: &mut [T]) {
    T::run(x, w, n, k, out)
}

/// Eight output rows at a time, so that eight independent FMA chains hide the latency and
/// each chunk of `x` is loaded once for eight rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gemv_rows_f32_avx512(x: &[f32], w: &[f32], n: usize, k: usize, out: &mut [f32]) {
    use std::arch::x86_64::*;
    let full = k / 16 * 16;
    let tail_mask: __mmask16 = ((1u32 << (k - full)) - 1) as __mmask16;
    let (px, pw) = (x.as_ptr(), w.as_ptr());
    let mut j = 0;
    // SAFETY (all loads): rows j..j+8 < n, columns < k; masked loads stay inside the row.
    unsafe {
        while j + 8 <= n {
            let mut acc = [_mm512_setzero_ps(); 8];
            let mut i = 0;
            while i < full {
                let xv = _mm512_loadu_ps(px.add(i));
                for (r, a) in acc.iter_mut().enumerate() {
                    *a = _mm512_fmadd_ps(xv, _mm512_loadu_ps(pw.add((j + r) * k + i)), *a);
                }
                i += 16;
            }
            if tail_mask != 0 {
                let xv = _mm512_maskz_loadu_ps(tail_mask, px.add(full));
                for (r, a) in acc.iter_mut().enumerate() {
                    *a = _mm512_fmadd_ps(xv, _mm512_maskz_loadu_ps(tail_mask, pw.add((j + r) * k + full)), *a);
                }
            }
            for (r, a) in acc.iter().enumerate() {
                out[j + r] = _mm512_reduce_add_ps(*a);
            }
            j += 8;
        }
        while j < n {
            let mut a = _mm512_setzero_ps();
            let mut i = 0;
            while i < full {
                a = _mm512_fmadd_ps(_mm512_loadu_ps(px.add(i)), _mm512_loadu_ps(pw.add(j * k + i)), a);
                i += 16;
            }
            if tail_mask != 0 {
                a = _mm512_fmadd_ps(
                    _mm512_maskz_loadu_ps(tail_mask, px.add(full)),
                    _mm512_maskz_loadu_ps(tail_mask, pw.add(j * k + full)),
                    a,
                );
            }
            out[j] = _mm512_reduce_add_ps(a);
            j += 1;
        }
    }
}

fn dot_generic(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the feature was detected; both slices hold at least n values.
            return unsafe { dot_f32_avx512(&a[..n], &b[..n]) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { dot_f32_avx2(&a[..n], &b[..n]) };
        }
    }
    let mut acc = [0.0f32; 8];
    let ca = a[..n].chunks_exact(8);
    let cb = b[..n].chunks_exact(8);
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dot_f32_avx512(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    let n = a.len();
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    let mut acc = [_mm512_setzero_ps(); 4];
    let mut i = 0;
    // SAFETY (all loads): i + width ≤ n.
    unsafe {
        while i + 64 <= n {
            for (j, accj) in acc.iter_mut().enumerate() {
                *accj = _mm512_fmadd_ps(_mm512_loadu_ps(pa.add(i + 16 * j)), _mm512_loadu_ps(pb.add(i + 16 * j)), *accj);
            }
            i += 64;
        }
        while i + 16 <= n {
            acc[0] = _mm512_fmadd_ps(_mm512_loadu_ps(pa.add(i)), _mm512_loadu_ps(pb.add(i)), acc[0]);
            i += 16;
        }
    }
    let v = _mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3]));
    let mut s = _mm512_reduce_add_ps(v);
    while i < n {
        s += a[i] * b[i];
        i += 1;
    }
    s
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_f32_avx2(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    let n = a.len();
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    let mut acc = [_mm256_setzero_ps(); 4];
    let mut i = 0;
    // SAFETY (all loads): i + width ≤ n.
    unsafe {
        while i + 32 <= n {
            for (j, accj) in acc.iter_mut().enumerate() {
                *accj = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i + 8 * j)), _mm256_loadu_ps(pb.add(i + 8 * j)), *accj);
            }
            i += 32;
        }
        while i + 8 <= n {
            acc[0] = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc[0]);
            i += 8;
        }
    }
    let v = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
    let mut lanes = [0.0f32; 8];
    // SAFETY: lanes holds 8 floats.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
    let mut s = lanes.iter().sum::<f32>();
    while i < n {
        s += a[i] * b[i];
        i += 1;
    }
    s
}

#[inline(always)]
fn fast_exp_f32(x: f32) -> f32 {
    // exp(x) = 2^n · exp(r), n = round(x / ln 2), r = x − n ln 2 ∈ [−ln2/2, ln2/2];
    // exp(r) by a degree-6 polynomial (Cephes expf coefficients); 2^n built in the exponent bits.
    let x = x.clamp(-87.3, 88.7);
    // round to nearest by the 1.5·2²³ trick: plain arithmetic, so the loop vectorizes
    const SHIFT: f32 = 12_582_912.0;
    let n = (x * std::f32::consts::LOG2_E + SHIFT) - SHIFT;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let p = 1.987_569_1e-4_f32;
    let p = p * r + 1.398_2e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    let bits = ((n as i32 + 127) as u32) << 23;
    e * f32::from_bits(bits)
}

/// `tanh(x)` in f32 without branches, so that loops over it vectorize: for |x| < 0.625 an
/// odd polynomial (Cephes tanhf's coefficients), above it `1 − 2/(e^{2|x|} + 1)` with the sign
/// of x, by [`fast_exp_f32`] (clamped, so ±1 for large |x|); NaN stays NaN.
#[inline(always)]
fn fast_tanh_f32(x: f32) -> f32 {
    let a = x.abs();
    let z = x * x;
    let p = -5.704_988_7e-3_f32;
    let p = p * z + 2.063_909e-2;
    let p = p * z - 5.373_971_6e-2;
    let p = p * z + 1.333_144_2e-1;
    let p = p * z - 3.333_328e-1;
    let small = p * z * x + x;
    let large = (1.0 - 2.0 / (fast_exp_f32(2.0 * a) + 1.0)).copysign(x);
    if a < 0.625 { small } else { large }
}

trait FastExp {
    fn fast(self) -> Self;
    fn fast_tanh_impl(self) -> Self;
}
impl FastExp for f32 {
    #[inline(always)]
    fn fast(self) -> Self {
        fast_exp_f32(self)
    }
    #[inline(always)]
    fn fast_tanh_impl(self) -> Self {
        fast_tanh_f32(self)
    }
}
impl FastExp for f64 {
    #[inline(always)]
    fn fast(self) -> Self {
        self.exp()
    }
    #[inline(always)]
    fn fast_tanh_impl(self) -> Self {
        self.tanh()
    }
}
#[inline(always)]
fn fast_exp_impl<T: FastExp>(x: T) -> T {
    x.fast()
}

impl_real!(f32, "F32", matrixmultiply::sgemm, dot_f32);
impl_real!(f64, "F64", matrixmultiply::dgemm, dot_generic);

/// Runs `f` compiled for AVX-512/AVX2+FMA when the CPU has them, so that the loops inlined
/// into it vectorize wider than the x86-64 baseline. The result is bit-identical either way
/// for element-wise maps (no reassociation); reductions must not rely on it.
#[inline(always)]
pub fn simd<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
        unsafe fn run512<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn run256<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        if std::is_x86_feature_detected!("avx512f") {
            return unsafe { run512(f) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return unsafe { run256(f) };
        }
    }
    f()
}

/// `out[i] = f(x[i])`, vectorized where the CPU allows. `f` must be a closure whose body is
/// known at compile time (dispatch on a runtime kind *outside* the call, not inside `f`).
#[inline(always)]
pub fn map1<T: Real>(x: &[T], f: impl Fn(T) -> T) -> Vec<T> {
    let mut out = super::pool::with_capacity(x.len());
    simd(
        #[inline(always)]
        || {
            let o = &mut out.spare_capacity_mut()[..x.len()];
            for i in 0..o.len() {
                o[i].write(f(x[i]));
            }
        },
    );
    // SAFETY: the loop above initialised all x.len() elements.
    unsafe { out.set_len(x.len()) };
    out
}

/// `out[i] = f(a[i], b[i])` over equally long slices (see [`map1`]).
#[inline(always)]
pub fn map2<T: Real>(a: &[T], b: &[T], f: impl Fn(T, T) -> T) -> Vec<T> {
    let n = a.len();
    let mut out = super::pool::with_capacity(n);
    simd(
        #[inline(always)]
        || {
            let o = &mut out.spare_capacity_mut()[..n];
            let b = &b[..n];
            for i in 0..n {
                o[i].write(f(a[i], b[i]));
            }
        },
    );
    // SAFETY: the loop above initialised all n elements.
    unsafe { out.set_len(n) };
    out
}

/// `out[i] = f(a[i], b[i], c[i])` over equally long slices (see [`map1`]).
#[inline(always)]
pub fn map3<T: Real>(a: &[T], b: &[T], c: &[T], f: impl Fn(T, T, T) -> T) -> Vec<T> {
    let n = a.len();
    let mut out = super::pool::with_capacity(n);
    simd(
        #[inline(always)]
        || {
            let o = &mut out.spare_capacity_mut()[..n];
            let (b, c) = (&b[..n], &c[..n]);
            for i in 0..n {
                o[i].write(f(a[i], b[i], c[i]));
            }
        },
    );
    // SAFETY: the loop above initialised all n elements.
    unsafe { out.set_len(n) };
    out
}

/// `a[i] += b[i]` over equally long slices, vectorized.
#[inline(always)]
pub fn add_assign<T: Real>(a: &mut [T], b: &[T]) {
    simd(
        #[inline(always)]
        || {
            let b = &b[..a.len()];
            for i in 0..a.len() {
                a[i] += b[i];
            }
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -80.0f32;
        while x < 80.0 {
            let rel = ((fast_exp_f32(x) as f64) - (x as f64).exp()).abs() / (x as f64).exp();
            worst = worst.max(rel);
            x += 0.0137;
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
    }

    /// Distance in representable f32 values between two finite floats.
    fn ulps(a: f32, b: f32) -> u32 {
        let key = |x: f32| if x.is_sign_negative() { -(x.abs().to_bits() as i64) } else { x.to_bits() as i64 };
        (key(a) - key(b)).unsigned_abs() as u32
    }

    #[test]
    fn fast_tanh_is_within_three_ulp() {
        // every 61st f32 on (0, 12) (past 9.1 tanh rounds to 1), every f32 on [0.5, 0.75]
        // (around the switch of formula), and their negations; then the edges
        let mut worst = (0, 0.0f32);
        let mut check = |x: f32| {
            for x in [x, -x] {
                let d = ulps(fast_tanh_f32(x), (x as f64).tanh() as f32);
                if d > worst.0 {
                    worst = (d, x);
                }
            }
        };
        (1..12.0f32.to_bits()).step_by(61).for_each(|b| check(f32::from_bits(b)));
        (0.5f32.to_bits()..=0.75f32.to_bits()).for_each(|b| check(f32::from_bits(b)));
        assert!(worst.0 <= 3, "{} ulp at x = {}", worst.0, worst.1);
        assert_eq!(fast_tanh_f32(0.0), 0.0);
        assert_eq!(fast_tanh_f32(1e4), 1.0);
        assert_eq!(fast_tanh_f32(-1e4), -1.0);
        assert_eq!(fast_tanh_f32(f32::INFINITY), 1.0);
        assert!(fast_tanh_f32(f32::NAN).is_nan());
    }
}
