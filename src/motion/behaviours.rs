//! Behaviours read off a two-point track of a robot or animal seen from above (the "head" and
//! "tail" of paper deeplabcut-trajectory-imitation.md), the velocity-command schedule that
//! replays them, and the comparison of two paths.
//!
//! What the code guarantees:
//! - Track points are image pixels `[x, y]`, origin top-left, y down, from a camera looking
//!   straight down; `NaN` = missing (below the p-cutoff). The top view is read as a map with
//!   x right and y **up** (`y_map = −y_image`), so a positive heading change is a left turn
//!   (counter-clockwise seen from above), as in the robot's base frame.
//! - The heading is `atan2` of the tail → head vector, over the full circle (the paper's
//!   `tan⁻¹` of the slope loses the direction and jumps by π at vertical; this does not).
//! - A behaviour is decided every `step` frames from the change between frame `i` and
//!   `i + step`: a turn when the heading changed by more than `turn_buffer` (degrees), else
//!   forward when the midpoint moved more than `walk_buffer` (pixels), else stop.
//! - Speeds in a [`Schedule`] are in m/s and rad/s for the robot's base frame; durations in s.

use crate::error::{Error, Result};
use crate::motion::filter::interpolate_gaps;

/// What the tracked robot does over one comparison step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Behaviour {
    Forward,
    TurnLeft,
    TurnRight,
    Stop,
}

/// How behaviours are read and turned into commands.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentParams {
    /// Frames between the two compared frames (the paper: 6 at 23.98 fps ≈ 0.25 s).
    pub step: usize,
    /// Heading change over one step above which the robot is turning, degrees.
    pub turn_buffer: f32,
    /// Midpoint displacement over one step above which the robot is walking, pixels.
    pub walk_buffer: f32,
    /// Gaps in the tracks up to this many frames are interpolated before segmenting; a
    /// step whose frames are still missing repeats the previous step's behaviour (the first
    /// decided one's at the start).
    pub max_gap: usize,
    /// Forward speed of a forward segment when the speeds are not measured, m/s.
    pub forward_speed: f32,
    /// Yaw rate of a turn segment when the speeds are not measured, rad/s (left positive,
    /// right is its negative).
    pub turn_rate: f32,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams { step: 6, turn_buffer: 2.2, walk_buffer: 1.0, max_gap: 12, forward_speed: 0.5, turn_rate: 0.8 }
    }
}

/// One stretch of a single behaviour and the command that replays it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Segment {
    pub behaviour: Behaviour,
    /// First frame of the stretch.
    pub start_frame: usize,
    /// Length, s.
    pub duration: f32,
    /// Forward velocity command, m/s (base frame).
    pub vx: f32,
    /// Yaw-rate command, rad/s.
    pub yaw_rate: f32,
    /// Heading of the track at the end of the stretch minus its heading at the start of the
    /// track, rad (unwrapped: two left turns of 90° end at π), for closed-loop replay.
    pub heading_end: f32,
}

/// The behaviours of a track, merged into segments, as a command schedule.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Schedule {
    /// Frame rate of the source track, frames/s.
    pub fps: f32,
    /// The behaviour of every step, in order (one per `step` frames).
    pub per_step: Vec<Behaviour>,
    pub segments: Vec<Segment>,
}

impl Schedule {
    /// Total length, s.
    pub fn duration(&self) -> f32 {
        self.segments.iter().map(|s| s.duration).sum()
    }

    /// The behaviour assigned to frame `f` of the source track (that of the step covering it;
    /// the last step's for the frames after it).
    pub fn behaviour_at_frame(&self, f: usize, step: usize) -> Option<Behaviour> {
        let k = (f / step.max(1)).min(self.per_step.len().checked_sub(1)?);
        self.per_step.get(k).copied()
    }

    /// The heading the replay should have at time `t` s, relative to its start, rad: linear
    /// over each turn from the previous segment's end heading to this one's, constant
    /// elsewhere (the last segment's after the end).
    pub fn heading_at(&self, t: f32) -> f32 {
        let (mut start, mut h0) = (0.0, 0.0);
        for s in &self.segments {
            if t < start + s.duration {
                let a = ((t - start) / s.duration.max(1e-6)).clamp(0.0, 1.0);
                return h0 + a * (s.heading_end - h0);
            }
            start += s.duration;
            h0 = s.heading_end;
        }
        h0
    }

    /// The command `(vx, 0, yaw rate)` at time `t` seconds from the start (the last segment's
    /// after the end, standing before anything).
    pub fn command_at(&self, t: f32) -> [f32; 3] {
        let mut end = 0.0;
        for s in &self.segments {
            end += s.duration;
            if t < end {
                return [s.vx, 0.0, s.yaw_rate];
            }
        }
        self.segments.last().map_or([0.0; 3], |s| [s.vx, 0.0, s.yaw_rate])
    }
}

/// Heading of the tail → head vector in the map frame (y up), radians in (−π, π]; `NaN` when
/// either point is missing or they coincide.
pub fn heading(head: [f32; 2], tail: [f32; 2]) -> f32 {
    let (dx, dy) = (head[0] - tail[0], tail[1] - head[1]);
    if !(dx.is_finite() && dy.is_finite()) || dx.hypot(dy) == 0.0 { f32::NAN } else { dy.atan2(dx) }
}

/// `a − b` wrapped to (−π, π].
pub fn angle_diff(a: f32, b: f32) -> f32 {
    let mut d = (a - b) % std::f32::consts::TAU;
    if d > std::f32::consts::PI {
        d -= std::f32::consts::TAU;
    } else if d <= -std::f32::consts::PI {
        d += std::f32::consts::TAU;
    }
    d
}

/// Reads behaviours off a head/tail track (`head[i]`, `tail[i]` of frame `i`, pixels) at
/// `fps` frames/s and builds the schedule. With `metres_per_pixel` the commands are the speeds
/// measured on the track (mean midpoint speed of each forward segment, mean heading rate of
/// each turn); without it, [`SegmentParams::forward_speed`] and `turn_rate`. Errors when the
/// tracks differ in length, are shorter than one step, or `fps`/`step` are not positive.
pub fn segment(head: &[[f32; 2]], tail: &[[f32; 2]], fps: f32, p: &SegmentParams, metres_per_pixel: Option<f32>) -> Result<Schedule> {
    let op = "behaviours::segment";
    if head.len() != tail.len() {
        return Err(Error::invalid(op, format!("head has {} frames, tail {}", head.len(), tail.len())));
    }
    if p.step == 0 || !(fps > 0.0) {
        return Err(Error::invalid(op, format!("step ({}) and fps ({fps}) must be positive", p.step)));
    }
    if head.len() <= p.step {
        return Err(Error::invalid(op, format!("{} frames are not more than one step of {}", head.len(), p.step)));
    }
    // gap-filled coordinates, one series per coordinate
    let mut cols: Vec<Vec<f32>> =
        (0..4).map(|k| head.iter().zip(tail).map(|(h, t)| if k < 2 { h[k] } else { t[k - 2] }).collect()).collect();
    for c in &mut cols {
        interpolate_gaps(c, p.max_gap);
    }
    let at = |i: usize| ([cols[0][i], cols[1][i]], [cols[2][i], cols[3][i]]);
    let mid = |i: usize| {
        let (h, t) = at(i);
        [0.5 * (h[0] + t[0]), -0.5 * (h[1] + t[1])]
    };
    let dt = p.step as f32 / fps;
    let mut decided: Vec<Option<Behaviour>> = Vec::new();
    // (behaviour, start frame, steps, summed distance px, summed heading change rad); the
    // unwrapped heading relative to the first step accumulates over all steps
    let mut runs: Vec<(Behaviour, usize, usize, f32, f32)> = Vec::new();
    let mut steps: Vec<(usize, f32, f32)> = Vec::new(); // (first frame, distance px, heading change rad)
    let mut i = 0;
    while i + p.step < head.len() {
        let j = i + p.step;
        let (h0, t0) = at(i);
        let (h1, t1) = at(j);
        let dth = angle_diff(heading(h1, t1), heading(h0, t0));
        let (m0, m1) = (mid(i), mid(j));
        let dist = (m1[0] - m0[0]).hypot(m1[1] - m0[1]);
        decided.push(if !dth.is_finite() || !dist.is_finite() {
            None
        } else if dth.to_degrees() > p.turn_buffer {
            Some(Behaviour::TurnLeft)
        } else if dth.to_degrees() < -p.turn_buffer {
            Some(Behaviour::TurnRight)
        } else if dist > p.walk_buffer {
            Some(Behaviour::Forward)
        } else {
            Some(Behaviour::Stop)
        });
        steps.push((i, if dist.is_finite() { dist } else { 0.0 }, if dth.is_finite() { dth } else { 0.0 }));
        i = j;
    }
    // a step with a frame still missing takes the previous step's behaviour (the next one's
    // at the start; stop when no step is decided)
    let first = decided.iter().flatten().next().copied().unwrap_or(Behaviour::Stop);
    let mut prev = first;
    let per_step: Vec<Behaviour> = decided
        .iter()
        .map(|d| {
            prev = d.unwrap_or(prev);
            prev
        })
        .collect();
    for (&b, &(start, d, a)) in per_step.iter().zip(&steps) {
        match runs.last_mut() {
            Some(r) if r.0 == b => {
                r.2 += 1;
                r.3 += d;
                r.4 += a;
            }
            _ => runs.push((b, start, 1, d, a)),
        }
    }
    let mut heading_so_far = 0.0;
    let segments = runs
        .into_iter()
        .map(|(b, start, n, dist, dth)| {
            heading_so_far += dth;
            let duration = n as f32 * dt;
            let (vx, yaw_rate) = match (b, metres_per_pixel) {
                (Behaviour::Forward, Some(s)) => (dist * s / duration, 0.0),
                (Behaviour::Forward, None) => (p.forward_speed, 0.0),
                (Behaviour::TurnLeft | Behaviour::TurnRight, Some(_)) => (0.0, dth / duration),
                (Behaviour::TurnLeft, None) => (0.0, p.turn_rate),
                (Behaviour::TurnRight, None) => (0.0, -p.turn_rate),
                (Behaviour::Stop, _) => (0.0, 0.0),
            };
            Segment { behaviour: b, start_frame: start, duration, vx, yaw_rate, heading_end: heading_so_far }
        })
        .collect();
    Ok(Schedule { fps, per_step, segments })
}

/// How closely one planar path follows another.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PathComparison {
    /// Length of the reference path, m.
    pub reference_length: f64,
    /// Distance between the two end points, m.
    pub final_position_error: f64,
    /// `final_position_error / reference_length`.
    pub final_error_fraction: f64,
    /// Mean distance between the paths at equal fractions of their durations (both resampled
    /// to the same number of points: time alignment by normalised time), m.
    pub mean_distance: f64,
    /// Mean |heading difference| at the aligned points, rad.
    pub mean_heading_error: f64,
}

/// Compares `path` with `reference`, both `[x, y, heading]` samples equally spaced in time
/// over their own durations (missing samples not allowed). Errors on fewer than two samples.
pub fn compare_paths(reference: &[[f32; 3]], path: &[[f32; 3]]) -> Result<PathComparison> {
    if reference.len() < 2 || path.len() < 2 {
        return Err(Error::invalid("compare_paths", format!("needs two samples each, got {} and {}", reference.len(), path.len())));
    }
    let length: f64 = reference.windows(2).map(|w| ((w[1][0] - w[0][0]) as f64).hypot((w[1][1] - w[0][1]) as f64)).sum();
    let (re, pe) = (reference[reference.len() - 1], path[path.len() - 1]);
    let final_err = ((re[0] - pe[0]) as f64).hypot((re[1] - pe[1]) as f64);
    let n = 200;
    let sample = |s: &[[f32; 3]], u: f64| -> [f64; 3] {
        let x = u * (s.len() - 1) as f64;
        let i = (x.floor() as usize).min(s.len() - 2);
        let t = x - i as f64;
        let (a, b) = (s[i], s[i + 1]);
        let h = a[2] as f64 + t * angle_diff(b[2], a[2]) as f64;
        [a[0] as f64 + t * (b[0] - a[0]) as f64, a[1] as f64 + t * (b[1] - a[1]) as f64, h]
    };
    let (mut dist, mut head) = (0.0, 0.0);
    for k in 0..n {
        let u = k as f64 / (n - 1) as f64;
        let (a, b) = (sample(reference, u), sample(path, u));
        dist += (a[0] - b[0]).hypot(a[1] - b[1]);
        head += angle_diff(a[2] as f32, b[2] as f32).abs() as f64;
    }
    Ok(PathComparison {
        reference_length: length,
        final_position_error: final_err,
        final_error_fraction: if length > 0.0 { final_err / length } else { f64::INFINITY },
        mean_distance: dist / n as f64,
        mean_heading_error: head / n as f64,
    })
}

#[cfg(test)]
#[path = "behaviours_tests.rs"]
mod tests;
