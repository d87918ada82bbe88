//! The scalar pieces of TD-MPC2 (algorithms.md §6.2, §6.3, §6.4): symlog, the two-hot
//! encoding of rewards and values over `num_bins` bins in symlog space, the running scale of
//! the policy objective and the discount heuristic.

/// `sign(x)·ln(1 + |x|)`.
pub fn symlog(x: f32) -> f32 {
    x.signum() * x.abs().ln_1p()
}

/// The inverse of [`symlog`]: `sign(x)·(e^|x| − 1)`.
pub fn symexp(x: f32) -> f32 {
    x.signum() * x.abs().exp_m1()
}

/// The bins of the two-hot encoding: `num_bins` evenly spaced values from `vmin` to `vmax`
/// (symlog space). `num_bins ≥ 2`.
#[derive(Clone, Debug, PartialEq)]
pub struct Bins {
    pub num_bins: usize,
    pub vmin: f32,
    pub vmax: f32,
}

impl Bins {
    /// Distance between two neighbouring bins.
    pub fn size(&self) -> f32 {
        (self.vmax - self.vmin) / (self.num_bins - 1) as f32
    }

    /// Writes the two-hot encoding of `x` into `out [num_bins]`: `symlog(x)` clamped to
    /// `[vmin, vmax]` splits a unit weight between the bin below it and the next one, in
    /// proportion to closeness, so that `Σ out[i]·bin_i = clamp(symlog(x))`.
    pub fn two_hot_into(&self, x: f32, out: &mut [f32]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        let s = symlog(x).clamp(self.vmin, self.vmax);
        let pos = (s - self.vmin) / self.size();
        let lo = (pos.floor() as usize).min(self.num_bins - 1);
        let w_hi = (pos - lo as f32).clamp(0.0, 1.0);
        out[lo] += 1.0 - w_hi;
        if lo + 1 < self.num_bins {
            out[lo + 1] += w_hi;
        }
    }

    /// The value that `logits [num_bins]` encode: `symexp(Σ softmax(logits)_i·bin_i)`.
    pub fn decode(&self, logits: &[f32]) -> f32 {
        let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let (mut z, mut acc) = (0.0f64, 0.0f64);
        for (i, &l) in logits.iter().enumerate() {
            let e = ((l - m) as f64).exp();
            z += e;
            acc += e * (self.vmin + i as f32 * self.size()) as f64;
        }
        symexp((acc / z) as f32)
    }
}

/// The discount for episodes of `len` steps (TD-MPC2's heuristic): `(len/5 − 1)/(len/5)`
/// clipped to `[0.95, 0.995]`.
pub fn discount_heuristic(len: usize) -> f64 {
    let f = len as f64 / 5.0;
    ((f - 1.0) / f).clamp(0.95, 0.995)
}

/// The `q`-th percentile (0…100) of `x` by linear interpolation between order statistics
/// (`torch.quantile`'s "linear" rule). `x` must not be empty.
pub fn percentile(x: &[f32], q: f64) -> f32 {
    let mut s: Vec<f32> = x.to_vec();
    s.sort_by(f32::total_cmp);
    let pos = (s.len() - 1) as f64 * q / 100.0;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    let w = (pos - lo as f64) as f32;
    s[lo] + (s[hi] - s[lo]) * w
}

/// A running estimate of the spread of the policy's Q values, which the policy objective is
/// divided by: each update moves it by `tau` towards `max(P95 − P5, 1)` of the batch. Starts
/// at 1.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunningScale {
    pub value: f32,
    pub tau: f32,
}

impl RunningScale {
    pub fn new(tau: f32) -> Self {
        RunningScale { value: 1.0, tau }
    }

    /// Moves the scale towards the 5–95 percentile range of `q` (at least 1).
    pub fn update(&mut self, q: &[f32]) {
        let range = (percentile(q, 95.0) - percentile(q, 5.0)).max(1.0);
        self.value += self.tau * (range - self.value);
    }
}
