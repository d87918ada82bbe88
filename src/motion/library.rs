//! A weighted set of clips ([`MotionLibrary`]): sampling of times, frames and AMP expert
//! transitions, and a nearest-pose distance for imitation scores.

use std::path::Path;

use rand::Rng;

use super::clip::{MotionClip, amp_obs_dim};
use crate::error::{Error, Result};

/// Clips with sampling weights (`MotionWeight`), all with the same joint and foot counts.
/// Sampling draws only from the caller's RNG, so a seeded RNG gives the same samples.
#[derive(Clone, Debug)]
pub struct MotionLibrary {
    clips: Vec<MotionClip>,
    /// Cumulative normalized weights, `cum[i] = Σ_{k ≤ i} w_k / Σ w`.
    cum: Vec<f64>,
    /// Times are drawn in `[0, duration − dt_guard]`.
    dt_guard: f64,
}

impl MotionLibrary {
    /// A library of `clips`. Errors when there are none, when a clip is invalid
    /// ([`MotionClip::validate`]: fewer than 2 frames, weight ≤ 0, non-finite values…), or when
    /// clips differ in joint or foot count.
    pub fn new(clips: Vec<MotionClip>) -> Result<Self> {
        let first = clips.first().ok_or_else(|| Error::invalid("MotionLibrary::new", "no clips"))?;
        let (j, f) = (first.num_joints(), first.num_feet());
        for c in &clips {
            c.validate()?;
            if (c.num_joints(), c.num_feet()) != (j, f) {
                return Err(Error::invalid(
                    "MotionLibrary::new",
                    format!(
                        "clip `{}` has {} joints and {} feet, clip `{}` has {j} and {f}",
                        c.name,
                        c.num_joints(),
                        c.num_feet(),
                        first.name
                    ),
                ));
            }
        }
        let total: f64 = clips.iter().map(|c| c.weight).sum();
        let mut acc = 0.0;
        let cum = clips
            .iter()
            .map(|c| {
                acc += c.weight / total;
                acc
            })
            .collect();
        Ok(MotionLibrary { clips, cum, dt_guard: 0.0 })
    }

    /// Every `*.txt` and `*.json` file of `dir` read as an AMP motion file, in name order
    /// (files whose names start with `LICENSE` or `README` are skipped).
    pub fn load_dir(dir: &Path) -> Result<Self> {
        let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut paths = Vec::new();
        for e in rd {
            let p = e.map_err(|e| Error::io(dir, e))?.path();
            let stem = p.file_name().and_then(|x| x.to_str()).unwrap_or("").to_ascii_uppercase();
            let skip = stem.starts_with("LICENSE") || stem.starts_with("README");
            if p.is_file() && !skip && matches!(p.extension().and_then(|x| x.to_str()), Some("txt" | "json")) {
                paths.push(p);
            }
        }
        paths.sort();
        if paths.is_empty() {
            return Err(Error::invalid("MotionLibrary::load_dir", format!("{}: no *.txt or *.json motion files", dir.display())));
        }
        let clips = paths.iter().map(|p| MotionClip::read_amp_json(p)).collect::<Result<Vec<_>>>()?;
        MotionLibrary::new(clips)
    }

    /// The clips, in library order.
    pub fn clips(&self) -> &[MotionClip] {
        &self.clips
    }

    /// Adds the left–right mirror of every clip (same weight), after the originals.
    pub fn with_mirrored(self) -> Self {
        let mut clips = self.clips.clone();
        clips.extend(self.clips.iter().map(MotionClip::mirrored));
        let guard = self.dt_guard;
        let mut lib = MotionLibrary::new(clips).expect("mirrors of valid clips are valid");
        lib.dt_guard = guard;
        lib
    }

    /// Times from [`Self::sample_time`] stay `guard` seconds (≥ 0) before a clip's end.
    pub fn with_dt_guard(mut self, guard: f64) -> Self {
        self.dt_guard = if guard.is_finite() { guard.max(0.0) } else { 0.0 };
        self
    }

    /// AMP observation width of one frame, `J + 3F + 3 + 3 + J + 1` (43 for the Go2).
    pub fn amp_obs_dim(&self) -> usize {
        amp_obs_dim(self.clips[0].num_joints(), self.clips[0].num_feet())
    }

    fn sample_clip(&self, rng: &mut impl Rng) -> usize {
        let u: f64 = rng.random::<f64>();
        self.cum.iter().position(|&c| u < c).unwrap_or(self.clips.len() - 1)
    }

    fn sample_time_guarded(&self, rng: &mut impl Rng, guard: f64) -> (usize, f64) {
        let c = self.sample_clip(rng);
        let span = (self.clips[c].duration() - guard).max(0.0);
        (c, rng.random::<f64>() * span)
    }

    /// A clip drawn with probability proportional to its weight, and a time uniform in
    /// `[0, duration − dt_guard]` (0 when the clip is shorter than the guard).
    pub fn sample_time(&self, rng: &mut impl Rng) -> (usize, f64) {
        self.sample_time_guarded(rng, self.dt_guard)
    }

    /// The frame at a [`Self::sample_time`] draw (reference state initialization).
    pub fn sample_frame(&self, rng: &mut impl Rng) -> super::clip::Frame {
        let (c, t) = self.sample_time(rng);
        self.clips[c].frame_at(t)
    }

    /// `n` expert transitions `dt` seconds apart (the env's policy period): `out` is resized
    /// to `[n × 2·amp_obs_dim]`, row `i` = `s | s'` with `s` the AMP observation at a time
    /// drawn in `[0, duration − max(dt, dt_guard)]` and `s'` the one at `t + dt`.
    pub fn sample_amp_pairs(&self, n: usize, dt: f64, rng: &mut impl Rng, out: &mut Vec<f32>) {
        let d = self.amp_obs_dim();
        out.clear();
        out.resize(n * 2 * d, 0.0);
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        for row in out.chunks_exact_mut(2 * d) {
            let (c, t) = self.sample_time_guarded(rng, self.dt_guard.max(dt));
            let clip = &self.clips[c];
            clip.frame_at(t).amp_obs_into(&mut row[..d]);
            clip.frame_at(t + dt).amp_obs_into(&mut row[d..]);
        }
    }

    /// Imitation score helper: the smallest RMS joint-angle difference (rad) between
    /// `joint_pos` (`[J]`) and any frame of any clip. Extra or missing entries are ignored
    /// (the comparison runs over `min(len, J)` joints).
    pub fn nearest_pose_distance(&self, joint_pos: &[f32]) -> f32 {
        let mut best = f32::INFINITY;
        for c in &self.clips {
            for f in &c.frames {
                let n = f.joint_pos.len().min(joint_pos.len()).max(1);
                let s: f32 = f.joint_pos.iter().zip(joint_pos).map(|(a, b)| (a - b) * (a - b)).sum();
                best = best.min((s / n as f32).sqrt());
            }
        }
        best
    }
}
