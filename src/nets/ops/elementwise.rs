//! Element-wise ops: unary maps (activations, scalar arithmetic), binary ops with numpy
//! broadcasting, clamp and select, and the broadcast/reduce pair that is their adjoint.

use crate::nets::real::{Real, map1, map2};
use crate::nets::tape::{Op, Tape, Var};
use crate::nets::tensor::Tensor;
use crate::{Error, Result};

/// Element-wise maps `y = f(x)`. Scalar parameters are stored in the variant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnaryKind<T> {
    Neg,
    Exp,
    Log,
    Sqrt,
    Abs,
    Square,
    Recip,
    Tanh,
    Sigmoid,
    Relu,
    /// ELU with the given α: `x` for x > 0, `α(eˣ − 1)` otherwise.
    Elu(T),
    /// `x` for x > 0, `slope·x` otherwise.
    LeakyRelu(T),
    /// `ln(1 + eˣ)`, computed stably.
    Softplus,
    /// `x·tanh(softplus(x))`.
    Mish,
    /// `x^p` (for x > 0 unless p is an integer).
    Pow(T),
    AddScalar(T),
    MulScalar(T),
    /// Huber loss of the residual `x`: `½x²` for |x| ≤ δ, `δ(|x| − ½δ)` otherwise.
    Huber(T),
}

#[inline(always)]
fn sigmoid<T: Real>(x: T) -> T {
    // Split by sign so exp never overflows: 1/(1 + e^{−x}) for x ≥ 0, e^x/(1 + e^x) below.
    // Both sides are computed from e^{−|x|} and one is selected, so loops vectorize.
    let e = (-x.abs()).fast_exp();
    let (pos, neg) = (T::ONE / (T::ONE + e), e / (T::ONE + e));
    if x >= T::ZERO { pos } else { neg }
}
#[inline(always)]
fn softplus<T: Real>(x: T) -> T {
    // ln(1 + eˣ) = max(x, 0) + ln(1 + e^{−|x|})
    x.max(T::ZERO) + (-x.abs()).fast_exp().ln_1p()
}

/// Kind codes, so that a kernel can be specialised per kind with a const generic.
pub(crate) mod code {
    pub const NEG: u8 = 0;
    pub const EXP: u8 = 1;
    pub const LOG: u8 = 2;
    pub const SQRT: u8 = 3;
    pub const ABS: u8 = 4;
    pub const SQUARE: u8 = 5;
    pub const RECIP: u8 = 6;
    pub const TANH: u8 = 7;
    pub const SIGMOID: u8 = 8;
    pub const RELU: u8 = 9;
    pub const ELU: u8 = 10;
    pub const LEAKY: u8 = 11;
    pub const SOFTPLUS: u8 = 12;
    pub const MISH: u8 = 13;
    pub const POW: u8 = 14;
    pub const ADDS: u8 = 15;
    pub const MULS: u8 = 16;
    pub const HUBER: u8 = 17;
}

/// Expands `$body` once per kind with `$K` bound to the kind's code (a `const`) and `$p` to
/// its scalar parameter (zero when it has none). Kernels written as `f_k::<T, $K>($p, x)`
/// are thereby specialised per kind and vectorize instead of branching per element.
macro_rules! with_kind {
    ($kind:expr, $K:ident, $p:ident => $body:expr) => {{
        use $crate::nets::ops::elementwise::UnaryKind as U;
        use $crate::nets::ops::elementwise::code_consts as c;
        match $kind {
            U::Neg => {
                const $K: u8 = c::NEG;
                let $p = T::ZERO;
                $body
            }
            U::Exp => {
                const $K: u8 = c::EXP;
                let $p = T::ZERO;
                $body
            }
            U::Log => {
                const $K: u8 = c::LOG;
                let $p = T::ZERO;
                $body
            }
            U::Sqrt => {
                const $K: u8 = c::SQRT;
                let $p = T::ZERO;
                $body
            }
            U::Abs => {
                const $K: u8 = c::ABS;
                let $p = T::ZERO;
                $body
            }
            U::Square => {
                const $K: u8 = c::SQUARE;
                let $p = T::ZERO;
                $body
            }
            U::Recip => {
                const $K: u8 = c::RECIP;
                let $p = T::ZERO;
                $body
            }
            U::Tanh => {
                const $K: u8 = c::TANH;
                let $p = T::ZERO;
                $body
            }
            U::Sigmoid => {
                const $K: u8 = c::SIGMOID;
                let $p = T::ZERO;
                $body
            }
            U::Relu => {
                const $K: u8 = c::RELU;
                let $p = T::ZERO;
                $body
            }
            U::Elu(a) => {
                const $K: u8 = c::ELU;
                let $p = a;
                $body
            }
            U::LeakyRelu(a) => {
                const $K: u8 = c::LEAKY;
                let $p = a;
                $body
            }
            U::Softplus => {
                const $K: u8 = c::SOFTPLUS;
                let $p = T::ZERO;
                $body
            }
            U::Mish => {
                const $K: u8 = c::MISH;
                let $p = T::ZERO;
                $body
            }
            U::Pow(a) => {
                const $K: u8 = c::POW;
                let $p = a;
                $body
            }
            U::AddScalar(a) => {
                const $K: u8 = c::ADDS;
                let $p = a;
                $body
            }
            U::MulScalar(a) => {
                const $K: u8 = c::MULS;
                let $p = a;
                $body
            }
            U::Huber(a) => {
                const $K: u8 = c::HUBER;
                let $p = a;
                $body
            }
        }
    }};
}
pub(crate) use code as code_consts;
pub(crate) use with_kind;

/// `tanh(softplus(x))` with one exponential: with `e = eˣ` and `n = e·(e + 2)`, it is
/// `n / (n + 2)` (exact algebra; `eˣ` is [`Real::fast_exp`], clamped at x = 20 where the
/// value is 1 to f32 precision).
#[inline(always)]
fn mish_tanh<T: Real>(x: T) -> T {
    let e = x.min(T::from_f64(20.0)).fast_exp();
    let n = e * (e + T::from_f64(2.0));
    n / (n + T::from_f64(2.0))
}

/// `y = f(x)` for kind code `K` with parameter `p` (α, slope, exponent, scalar, δ).
#[inline(always)]
pub(crate) fn f_k<T: Real, const K: u8>(p: T, x: T) -> T {
    use code::*;
    let half = T::from_f64(0.5);
    match K {
        NEG => -x,
        EXP => x.exp(),
        LOG => x.ln(),
        SQRT => x.sqrt(),
        ABS => x.abs(),
        SQUARE => x * x,
        RECIP => T::ONE / x,
        TANH => x.tanh(),
        SIGMOID => sigmoid(x),
        RELU => x.max(T::ZERO),
        ELU => {
            // exp of min(x, 0) keeps the unused branch finite for large x
            let e = p * (x.min(T::ZERO).fast_exp() - T::ONE);
            if x > T::ZERO { x } else { e }
        }
        LEAKY => {
            if x > T::ZERO {
                x
            } else {
                p * x
            }
        }
        SOFTPLUS => softplus(x),
        MISH => x * mish_tanh(x),
        POW => x.powf(p),
        ADDS => x + p,
        MULS => x * p,
        HUBER => {
            let ax = x.abs();
            if ax <= p { half * x * x } else { p * (ax - half * p) }
        }
        _ => unreachable!("unknown unary kind code"),
    }
}

/// dy/dx for kind code `K`, given input `x` and output `y`.
#[inline(always)]
pub(crate) fn df_k<T: Real, const K: u8>(p: T, x: T, y: T) -> T {
    use code::*;
    match K {
        NEG => -T::ONE,
        EXP => y,
        LOG => T::ONE / x,
        SQRT => T::from_f64(0.5) / y,
        ABS => {
            if x > T::ZERO {
                T::ONE
            } else if x < T::ZERO {
                -T::ONE
            } else {
                T::ZERO
            }
        }
        SQUARE => x + x,
        RECIP => -y * y,
        TANH => T::ONE - y * y,
        SIGMOID => y * (T::ONE - y),
        RELU => {
            if x > T::ZERO {
                T::ONE
            } else {
                T::ZERO
            }
        }
        ELU => {
            if x > T::ZERO {
                T::ONE
            } else {
                y + p
            }
        }
        LEAKY => {
            if x > T::ZERO {
                T::ONE
            } else {
                p
            }
        }
        SOFTPLUS => sigmoid(x),
        MISH => {
            let t = mish_tanh(x);
            t + x * sigmoid(x) * (T::ONE - t * t)
        }
        POW => p * x.powf(p - T::ONE),
        ADDS => T::ONE,
        MULS => p,
        HUBER => x.max(-p).min(p),
        _ => unreachable!("unknown unary kind code"),
    }
}

/// dy/dx from the output alone, for the kinds where that is possible (see `backward::y_only`).
#[inline(always)]
pub(crate) fn dfy_k<T: Real, const K: u8>(p: T, y: T) -> T {
    use code::*;
    match K {
        EXP => y,
        TANH => T::ONE - y * y,
        SIGMOID => y * (T::ONE - y),
        RELU => {
            if y > T::ZERO {
                T::ONE
            } else {
                T::ZERO
            }
        }
        ELU => {
            if y > T::ZERO {
                T::ONE
            } else {
                y + p
            }
        }
        LEAKY => {
            if y > T::ZERO {
                T::ONE
            } else {
                p
            }
        }
        _ => T::ZERO,
    }
}

impl<T: Real> UnaryKind<T> {
    /// `y = f(x)` for one value.
    #[inline(always)]
    pub(crate) fn f(self, x: T) -> T {
        with_kind!(self, K, p => f_k::<T, K>(p, x))
    }
    /// dy/dx for one value, given the input `x` and the output `y`.
    #[inline(always)]
    pub(crate) fn df(self, x: T, y: T) -> T {
        with_kind!(self, K, p => df_k::<T, K>(p, x, y))
    }
}

/// Element-wise binary ops; operands broadcast as in numpy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinaryKind {
    Add,
    Sub,
    Mul,
    Div,
    /// Element-wise minimum; on ties the gradient goes to the first operand.
    Min,
    /// Element-wise maximum; on ties the gradient goes to the first operand.
    Max,
}

impl BinaryKind {
    #[inline(always)]
    pub(crate) fn f<T: Real>(self, a: T, b: T) -> T {
        match self {
            BinaryKind::Add => a + b,
            BinaryKind::Sub => a - b,
            BinaryKind::Mul => a * b,
            BinaryKind::Div => a / b,
            BinaryKind::Min => {
                if a <= b {
                    a
                } else {
                    b
                }
            }
            BinaryKind::Max => {
                if a >= b {
                    a
                } else {
                    b
                }
            }
        }
    }
}

/// The numpy broadcast of two shapes (right-aligned; a 1 stretches).
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let n = a.len().max(b.len());
    let mut out = vec![0; n];
    for i in 0..n {
        let da = if i + a.len() >= n { a[i + a.len() - n] } else { 1 };
        let db = if i + b.len() >= n { b[i + b.len() - n] } else { 1 };
        out[i] = if da == db || db == 1 {
            da
        } else if da == 1 {
            db
        } else {
            return Err(Error::shape("broadcast", a, b));
        };
    }
    Ok(out)
}

/// Strides of `shape` laid against `out` (right-aligned), 0 where `shape` broadcasts.
fn bcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let n = out.len();
    let mut strides = vec![0; n];
    let mut s = 1;
    for i in (0..shape.len()).rev() {
        let oi = i + n - shape.len();
        strides[oi] = if shape[i] == 1 && out[oi] != 1 { 0 } else { s };
        s *= shape[i];
    }
    strides
}

/// Calls `f(out_index, a_offset)` for every element of `out`, with `a` broadcast onto it.
fn for_each_bcast(out: &[usize], a: &[usize], mut f: impl FnMut(usize, usize)) {
    let st = bcast_strides(a, out);
    let total: usize = out.iter().product();
    let n = out.len();
    let mut idx = vec![0usize; n];
    let mut off = 0usize;
    for i in 0..total {
        f(i, off);
        for d in (0..n).rev() {
            idx[d] += 1;
            off += st[d];
            if idx[d] < out[d] {
                break;
            }
            off -= st[d] * idx[d];
            idx[d] = 0;
        }
    }
}

/// True when `small` equals the trailing axes of `big` (ignoring leading 1s of `small`), so
/// broadcasting `small` onto `big` repeats it in whole blocks.
fn is_suffix(small: &[usize], big: &[usize]) -> bool {
    let s: Vec<usize> = small.iter().copied().skip_while(|&d| d == 1).collect();
    s.len() <= big.len() && big[big.len() - s.len()..] == s[..]
}

/// `a` repeated to `shape` (which must be a broadcast of `a`'s shape).
pub(crate) fn broadcast_to<T: Real>(a: &Tensor<T>, shape: &[usize]) -> Result<Tensor<T>> {
    if broadcast_shape(a.shape(), shape)? != shape {
        return Err(Error::shape("broadcast_to", a.shape(), shape));
    }
    if a.shape() == shape {
        return Ok(a.pooled_copy());
    }
    let total: usize = shape.iter().product();
    let mut out = crate::nets::pool::with_capacity(total);
    if is_suffix(a.shape(), shape) {
        while out.len() < total {
            out.extend_from_slice(a.data());
        }
    } else {
        out.resize(total, T::ZERO);
        let ad = a.data();
        for_each_bcast(shape, a.shape(), |i, o| out[i] = ad[o]);
    }
    Ok(Tensor::from_parts(shape.to_vec(), out))
}

/// Sums `g` over the axes along which `shape` was broadcast to `g`'s shape: the adjoint of
/// [`broadcast_to`].
pub(crate) fn sum_to<T: Real>(g: &Tensor<T>, shape: &[usize]) -> Tensor<T> {
    if g.shape() == shape {
        return g.pooled_copy();
    }
    let n: usize = shape.iter().product();
    let mut out = crate::nets::pool::zeros(n);
    if n == 1 {
        out[0] = g.sum();
    } else if is_suffix(shape, g.shape()) {
        for chunk in g.data().chunks_exact(n) {
            out.iter_mut().zip(chunk).for_each(|(o, &v)| *o += v);
        }
    } else {
        let gd = g.data();
        for_each_bcast(g.shape(), shape, |i, o| out[o] += gd[i]);
    }
    Tensor::from_parts(shape.to_vec(), out)
}

/// `f(a, b)` element-wise with broadcasting.
pub(crate) fn binary_values<T: Real>(a: &Tensor<T>, b: &Tensor<T>, f: impl Fn(T, T) -> T) -> Result<Tensor<T>> {
    if a.shape() == b.shape() {
        return Ok(Tensor::from_parts(a.shape().to_vec(), map2(a.data(), b.data(), f)));
    }
    let out = broadcast_shape(a.shape(), b.shape())?;
    let total: usize = out.iter().product();
    let (ad, bd) = (a.data(), b.data());
    let mut data = crate::nets::pool::with_capacity(total);
    if a.shape() == &out[..] && is_suffix(b.shape(), &out) {
        for chunk in ad.chunks_exact(bd.len().max(1)) {
            data.extend(chunk.iter().zip(bd).map(|(&x, &y)| f(x, y)));
        }
    } else if b.shape() == &out[..] && is_suffix(a.shape(), &out) {
        for chunk in bd.chunks_exact(ad.len().max(1)) {
            data.extend(ad.iter().zip(chunk).map(|(&x, &y)| f(x, y)));
        }
    } else {
        let sa = broadcast_to(a, &out)?;
        let sb = broadcast_to(b, &out)?;
        data.extend(sa.data().iter().zip(sb.data()).map(|(&x, &y)| f(x, y)));
    }
    Ok(Tensor::from_parts(out, data))
}

impl<T: Real> Tape<T> {
    /// `y = kind(a)` element-wise.
    pub fn unary(&mut self, kind: UnaryKind<T>, a: Var) -> Var {
        let x = self.value(a);
        let data = with_kind!(kind, K, p => map1(x.data(), #[inline(always)] move |v| f_k::<T, K>(p, v)));
        let t = Tensor::from_parts(x.shape().to_vec(), data);
        self.push(t, Op::Unary { kind, a }, &[a])
    }
    /// `a ⊕ b` with numpy broadcasting; errors naming both shapes when they don't broadcast.
    pub fn binary(&mut self, kind: BinaryKind, a: Var, b: Var) -> Result<Var> {
        let (va, vb) = (self.value(a), self.value(b));
        let t = match kind {
            BinaryKind::Add => binary_values(va, vb, |x, y| x + y),
            BinaryKind::Sub => binary_values(va, vb, |x, y| x - y),
            BinaryKind::Mul => binary_values(va, vb, |x, y| x * y),
            BinaryKind::Div => binary_values(va, vb, |x, y| x / y),
            BinaryKind::Min => binary_values(va, vb, |x, y| BinaryKind::Min.f(x, y)),
            BinaryKind::Max => binary_values(va, vb, |x, y| BinaryKind::Max.f(x, y)),
        }?;
        Ok(self.push(t, Op::Binary { kind, a, b }, &[a, b]))
    }
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Add, a, b)
    }
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Sub, a, b)
    }
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Mul, a, b)
    }
    pub fn div(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Div, a, b)
    }
    pub fn minimum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Min, a, b)
    }
    pub fn maximum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Max, a, b)
    }
    pub fn add_scalar(&mut self, a: Var, s: T) -> Var {
        self.unary(UnaryKind::AddScalar(s), a)
    }
    pub fn mul_scalar(&mut self, a: Var, s: T) -> Var {
        self.unary(UnaryKind::MulScalar(s), a)
    }
    pub fn neg(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Neg, a)
    }
    pub fn exp(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Exp, a)
    }
    pub fn log(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Log, a)
    }
    pub fn sqrt(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Sqrt, a)
    }
    pub fn abs(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Abs, a)
    }
    pub fn square(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Square, a)
    }
    pub fn recip(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Recip, a)
    }
    pub fn pow(&mut self, a: Var, p: T) -> Var {
        self.unary(UnaryKind::Pow(p), a)
    }
    pub fn tanh(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Tanh, a)
    }
    pub fn sigmoid(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Sigmoid, a)
    }
    pub fn relu(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Relu, a)
    }
    /// ELU with α = 1 (PyTorch's default).
    pub fn elu(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Elu(T::ONE), a)
    }
    pub fn leaky_relu(&mut self, a: Var, slope: T) -> Var {
        self.unary(UnaryKind::LeakyRelu(slope), a)
    }
    pub fn softplus(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Softplus, a)
    }
    pub fn mish(&mut self, a: Var) -> Var {
        self.unary(UnaryKind::Mish, a)
    }
    /// `clamp(a, lo, hi)`; the gradient passes where `lo ≤ a ≤ hi`.
    pub fn clamp(&mut self, a: Var, lo: T, hi: T) -> Var {
        let t = self.value(a).map(|v| v.max(lo).min(hi));
        self.push(t, Op::Clamp { a, lo, hi }, &[a])
    }
    /// `mask ? a : b` element-wise; `a`, `b` and `mask` must have the same number of elements.
    pub fn select(&mut self, mask: &[bool], a: Var, b: Var) -> Result<Var> {
        let (va, vb) = (self.value(a), self.value(b));
        if va.shape() != vb.shape() || mask.len() != va.len() {
            return Err(Error::shape("select (a vs b; mask must match)", va.shape(), vb.shape()));
        }
        let data = mask.iter().zip(va.data().iter().zip(vb.data())).map(|(&m, (&x, &y))| if m { x } else { y }).collect();
        let t = Tensor::from_parts(va.shape().to_vec(), data);
        Ok(self.push(t, Op::Select { mask: mask.to_vec(), a, b }, &[a, b]))
    }
    /// `a` repeated to a broadcast-compatible `shape`.
    pub fn broadcast_to(&mut self, a: Var, shape: &[usize]) -> Result<Var> {
        let t = broadcast_to(self.value(a), shape)?;
        Ok(self.push(t, Op::BroadcastTo { a }, &[a]))
    }
    /// Sums `a` down to `shape` over broadcast axes (the adjoint of [`Tape::broadcast_to`]).
    pub fn sum_to(&mut self, a: Var, shape: &[usize]) -> Result<Var> {
        if broadcast_shape(shape, self.shape(a))? != self.shape(a) {
            return Err(Error::shape("sum_to", self.shape(a), shape));
        }
        let t = sum_to(self.value(a), shape);
        Ok(self.push(t, Op::SumTo { a }, &[a]))
    }
    /// Inverted dropout: zeroes each element with probability `p` and scales the rest by
    /// `1/(1−p)`. The mask is drawn from `rng`; with `p = 0` this is the identity.
    pub fn dropout(&mut self, a: Var, p: f64, rng: &mut impl rand::Rng) -> Result<Var> {
        if !(0.0..1.0).contains(&p) {
            return Err(Error::invalid("dropout", format!("p must be in [0, 1), got {p}")));
        }
        let shape = self.shape(a).to_vec();
        let keep = T::from_f64(1.0 / (1.0 - p));
        let mask = Tensor::from_fn(&shape, |_| if rng.random::<f64>() < p { T::ZERO } else { keep });
        let m = self.constant(mask);
        self.mul(a, m)
    }
}
