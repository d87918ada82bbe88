//! Cleaning of keypoint trajectories: gap filling, outlier rejection, smoothing, the ground
//! plane under the feet and foot-clearance amplification.
//!
//! What the code guarantees:
//! - A series is one coordinate of one keypoint over frames, `f32`, with **`NaN` = missing**.
//!   No function here invents a value where the input gives no evidence for it: gaps longer
//!   than the allowed maximum, and missing values at either end, stay `NaN`.
//! - Filters never read across a gap: smoothing runs on each finite run separately, so a
//!   missing stretch cannot bleed into its neighbours.
//! - Savitzky–Golay reproduces any polynomial of degree ≤ `order` exactly (inside a run and
//!   at its ends, which are fitted, not padded).
//! - Points are `[x, y, z]` in metres in one frame (the world frame of the lifted keypoints,
//!   z up); a [`Plane`] is `z = a·x + b·y + c` in that frame.

use crate::error::{Error, Result};

/// Fills each run of at most `max_gap` missing values that has a finite value on both sides
/// by linear interpolation between those two values; longer gaps and missing values at the
/// ends stay missing. Returns the number of values filled.
pub fn interpolate_gaps(series: &mut [f32], max_gap: usize) -> usize {
    let mut filled = 0;
    let mut last: Option<usize> = None;
    for i in 0..series.len() {
        if !series[i].is_finite() {
            continue;
        }
        if let Some(j) = last {
            let gap = i - j - 1;
            if gap > 0 && gap <= max_gap {
                let (a, b) = (series[j], series[i]);
                for k in j + 1..i {
                    let t = (k - j) as f32 / (i - j) as f32;
                    series[k] = a + t * (b - a);
                }
                filled += gap;
            }
        }
        last = Some(i);
    }
    filled
}

/// The median of the finite values of `series[i − half ..= i + half]` (clipped to the
/// series), `None` when there are none.
pub fn window_median(series: &[f32], i: usize, half: usize) -> Option<f32> {
    let lo = i.saturating_sub(half);
    let hi = (i + half + 1).min(series.len());
    let mut w: Vec<f32> = series.get(lo..hi)?.iter().copied().filter(|v| v.is_finite()).collect();
    median(&mut w)
}

/// The median of `v` (reordered), the mean of the two middle values for an even length;
/// `None` for an empty slice. `v` must hold no `NaN`.
pub fn median(v: &mut [f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// Marks as missing every value farther than `threshold` from the median of its temporal
/// window of `2·half + 1` frames (the value itself included; spikes shorter than `half + 1`
/// frames are caught). Returns the number of values rejected.
pub fn reject_temporal_outliers(series: &mut [f32], half: usize, threshold: f32) -> usize {
    let medians: Vec<Option<f32>> = (0..series.len()).map(|i| window_median(series, i, half)).collect();
    let mut rejected = 0;
    for (v, m) in series.iter_mut().zip(medians) {
        if let Some(m) = m
            && v.is_finite()
            && (*v - m).abs() > threshold
        {
            *v = f32::NAN;
            rejected += 1;
        }
    }
    rejected
}

/// A Savitzky–Golay smoother: the value of a least-squares polynomial of degree `order` fitted
/// to a window of `window` (odd) samples.
#[derive(Clone, Debug)]
pub struct SavitzkyGolay {
    window: usize,
    order: usize,
    /// `rows[p][k]`: weight of window sample `k` for the fitted value at window position `p`
    /// (`p = window / 2` is the centre; the others serve the first and last samples of a run).
    rows: Vec<Vec<f64>>,
}

impl SavitzkyGolay {
    /// Errors unless `window` is odd and `order < window`.
    pub fn new(window: usize, order: usize) -> Result<Self> {
        if window.is_multiple_of(2) || order >= window {
            return Err(Error::invalid("SavitzkyGolay::new", format!("needs an odd window > order, got window {window}, order {order}")));
        }
        // least squares over the window positions x = 0 … window−1: the fitted values are
        // H·y with the hat matrix H = V (VᵀV)⁻¹ Vᵀ, V the Vandermonde matrix (centred and
        // scaled for conditioning)
        let c = (window / 2) as f64;
        let scale = c.max(1.0);
        let v: Vec<Vec<f64>> = (0..window).map(|k| (0..=order).map(|p| ((k as f64 - c) / scale).powi(p as i32)).collect()).collect();
        let m = order + 1;
        let mut vtv = vec![vec![0.0; m]; m];
        for row in &v {
            for a in 0..m {
                for b in 0..m {
                    vtv[a][b] += row[a] * row[b];
                }
            }
        }
        let inv = invert(vtv).ok_or_else(|| Error::invalid("SavitzkyGolay::new", "singular normal matrix"))?;
        let rows = (0..window)
            .map(|p| {
                let w: Vec<f64> = (0..m).map(|b| (0..m).map(|a| v[p][a] * inv[a][b]).sum()).collect();
                (0..window).map(|k| (0..m).map(|b| w[b] * v[k][b]).sum()).collect()
            })
            .collect();
        Ok(SavitzkyGolay { window, order, rows })
    }

    /// The polynomial degree.
    pub fn order(&self) -> usize {
        self.order
    }

    /// Smooths every finite run of `series` that is at least `window` long (shorter runs are
    /// left as they are); missing values stay missing.
    pub fn smooth(&self, series: &[f32]) -> Vec<f32> {
        let mut out = series.to_vec();
        let n = series.len();
        let mut i = 0;
        while i < n {
            if !series[i].is_finite() {
                i += 1;
                continue;
            }
            let start = i;
            while i < n && series[i].is_finite() {
                i += 1;
            }
            self.smooth_run(&series[start..i], &mut out[start..i]);
        }
        out
    }

    fn smooth_run(&self, run: &[f32], out: &mut [f32]) {
        let (w, half, n) = (self.window, self.window / 2, run.len());
        if n < w {
            return;
        }
        for (i, o) in out.iter_mut().enumerate() {
            // the window starts where it fits; near the ends the fit is evaluated off-centre
            let s = i.saturating_sub(half).min(n - w);
            let p = i - s;
            *o = self.rows[p].iter().zip(&run[s..s + w]).map(|(c, &y)| c * y as f64).sum::<f64>() as f32;
        }
    }
}

/// The inverse of a small square matrix by Gauss–Jordan elimination with partial pivoting;
/// `None` when it is singular.
fn invert(mut a: Vec<Vec<f64>>) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut inv: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect()).collect();
    for col in 0..n {
        let piv = (col..n).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))?;
        if a[piv][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, piv);
        inv.swap(col, piv);
        let d = a[col][col];
        for j in 0..n {
            a[col][j] /= d;
            inv[col][j] /= d;
        }
        for r in 0..n {
            if r != col {
                let f = a[r][col];
                for j in 0..n {
                    a[r][j] -= f * a[col][j];
                    inv[r][j] -= f * inv[col][j];
                }
            }
        }
    }
    Some(inv)
}

/// The one-euro filter (Casiez et al., CHI 2012): a first-order low-pass whose cutoff rises
/// with the signal's speed, `f_c = min_cutoff + beta·|ẋ|`, so slow motion is smoothed hard
/// and fast motion lags little. Frequencies in Hz, the rate from `dt` in seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OneEuro {
    /// Cutoff at rest, Hz.
    pub min_cutoff: f32,
    /// Cutoff increase per unit of speed, Hz per (unit/s).
    pub beta: f32,
    /// Cutoff of the speed estimate, Hz.
    pub d_cutoff: f32,
}

impl Default for OneEuro {
    fn default() -> Self {
        OneEuro { min_cutoff: 1.0, beta: 0.5, d_cutoff: 1.0 }
    }
}

impl OneEuro {
    /// Filters `series` sampled every `dt` seconds; a missing value stays missing and
    /// restarts the filter after it.
    pub fn filter(&self, series: &[f32], dt: f32) -> Vec<f32> {
        let alpha = |cutoff: f32| {
            let tau = 1.0 / (2.0 * std::f32::consts::PI * cutoff.max(1e-6));
            1.0 / (1.0 + tau / dt)
        };
        let mut out = Vec::with_capacity(series.len());
        let mut state: Option<(f32, f32)> = None; // (filtered value, filtered speed)
        for &x in series {
            if !x.is_finite() {
                state = None;
                out.push(f32::NAN);
                continue;
            }
            let y = match state {
                None => {
                    state = Some((x, 0.0));
                    x
                }
                Some((prev, dprev)) => {
                    let a_d = alpha(self.d_cutoff);
                    let d = dprev + a_d * ((x - prev) / dt - dprev);
                    let a = alpha(self.min_cutoff + self.beta * d.abs());
                    let y = prev + a * (x - prev);
                    state = Some((y, d));
                    y
                }
            };
            out.push(y);
        }
        out
    }
}

/// The plane `z = a·x + b·y + c` (metres, z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub a: f32,
    pub b: f32,
    pub c: f32,
}

impl Plane {
    /// The plane's height under `(x, y)`.
    pub fn height(&self, x: f32, y: f32) -> f32 {
        self.a * x + self.b * y + self.c
    }

    /// The plane's unit normal, pointing up.
    pub fn normal(&self) -> [f32; 3] {
        let n = (self.a * self.a + self.b * self.b + 1.0).sqrt();
        [-self.a / n, -self.b / n, 1.0 / n]
    }

    /// The signed distance of `p` from the plane along its normal (positive above).
    pub fn distance(&self, p: [f32; 3]) -> f32 {
        let n = self.normal();
        (p[2] - self.height(p[0], p[1])) * n[2]
    }
}

/// Least-squares `z = a·x + b·y + c` through the finite points; `None` with fewer than three
/// or when they are collinear in x–y.
fn least_squares_plane(points: &[[f32; 3]]) -> Option<Plane> {
    let mut ata = vec![vec![0.0f64; 3]; 3];
    let mut atz = [0.0f64; 3];
    let mut n = 0;
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        let row = [p[0] as f64, p[1] as f64, 1.0];
        for i in 0..3 {
            for j in 0..3 {
                ata[i][j] += row[i] * row[j];
            }
            atz[i] += row[i] * p[2] as f64;
        }
        n += 1;
    }
    if n < 3 {
        return None;
    }
    let inv = invert(ata)?;
    let s: Vec<f64> = (0..3).map(|i| (0..3).map(|j| inv[i][j] * atz[j]).sum()).collect();
    Some(Plane { a: s[0] as f32, b: s[1] as f32, c: s[2] as f32 })
}

/// The ground plane under the foot points: a least-squares fit, then refits on the points
/// whose height above the current plane is in the lowest `stance_fraction` (the feet on the
/// ground; swing points lie above it). Missing points are skipped. `None` with fewer than
/// three usable points.
pub fn fit_ground_plane(foot_points: &[[f32; 3]], stance_fraction: f32) -> Option<Plane> {
    let pts: Vec<[f32; 3]> = foot_points.iter().copied().filter(|p| p.iter().all(|v| v.is_finite())).collect();
    let mut plane = least_squares_plane(&pts)?;
    let keep = ((pts.len() as f32 * stance_fraction.clamp(0.0, 1.0)).ceil() as usize).max(3).min(pts.len());
    for _ in 0..3 {
        let mut by_height: Vec<(f32, [f32; 3])> = pts.iter().map(|p| (plane.distance(*p), *p)).collect();
        by_height.sort_by(|x, y| x.0.total_cmp(&y.0));
        let low: Vec<[f32; 3]> = by_height[..keep].iter().map(|x| x.1).collect();
        plane = least_squares_plane(&low).unwrap_or(plane);
    }
    Some(plane)
}

/// Scales every foot point's height above `ground` by `factor` (the point moves along the
/// plane's normal; points on or below the plane are left alone): swing clearance × factor,
/// stance untouched.
pub fn amplify_foot_clearance(points: &mut [[f32; 3]], ground: &Plane, factor: f32) {
    let n = ground.normal();
    for p in points.iter_mut().filter(|p| p.iter().all(|v| v.is_finite())) {
        let h = ground.distance(*p);
        if h > 0.0 {
            let dh = (factor - 1.0) * h;
            for k in 0..3 {
                p[k] += dh * n[k];
            }
        }
    }
}

/// Foot locking (planted feet held still), in the ground frame (`z` = height above the
/// ground). A run of at least `min_frames` consecutive frames whose height is below
/// `level + height` is a stance candidate; the frames of the run within `radius`
/// (horizontally) of the run's median position are the planted ones, and when there are at
/// least `min_frames` of them each is replaced by their mean: the foot does not move while
/// it carries weight, so averaging over the stance removes the per-frame noise there
/// without blurring the swing. Frames outside the runs (swing, and lift-off / touch-down
/// frames farther than `radius`) are untouched, as are missing (`NaN`) frames, which break
/// a run. Returns the number of frames locked.
pub fn lock_planted_feet(track: &mut [[f32; 3]], level: f32, height: f32, radius: f32, min_frames: usize) -> usize {
    let min_frames = min_frames.max(2);
    let low = |p: &[f32; 3]| p.iter().all(|v| v.is_finite()) && p[2] < level + height;
    let mut locked = 0;
    let mut t = 0;
    while t < track.len() {
        if !low(&track[t]) {
            t += 1;
            continue;
        }
        let start = t;
        while t < track.len() && low(&track[t]) {
            t += 1;
        }
        let run = start..t;
        if run.len() < min_frames {
            continue;
        }
        let mid = |k: usize| median(&mut track[run.clone()].iter().map(|p| p[k]).collect::<Vec<_>>()).unwrap_or(f32::NAN);
        let (mx, my) = (mid(0), mid(1));
        let planted: Vec<usize> = run.filter(|&i| (track[i][0] - mx).hypot(track[i][1] - my) <= radius).collect();
        if planted.len() < min_frames {
            continue;
        }
        let mut mean = [0.0f64; 3];
        for &i in &planted {
            for k in 0..3 {
                mean[k] += track[i][k] as f64 / planted.len() as f64;
            }
        }
        for &i in &planted {
            track[i] = mean.map(|v| v as f32);
        }
        locked += planted.len();
    }
    locked
}

#[cfg(test)]
#[path = "filter_tests.rs"]
mod tests;
