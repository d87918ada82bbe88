//! Reward-hacking detectors for velocity-tracking policies: the failures of
//! minimal-humanoid-walking.md §4 that the returns did not show — standing on one foot (feet
//! air time paid without walking), stepping in place (air time and partial tracking reward
//! without progress), spinning (partial tracking reward while turning in circles) — measured
//! from an episode's trajectory.
//!
//! A [`GaitTrace`] accumulates one episode step by step ([`GaitTrace::push`] with a
//! [`TraceStep`], or [`GaitTrace::push_core`] from a legged env), and [`GaitTrace::report`]
//! turns it into the measures and flags of a [`HackingReport`]. Frames: world x–y for
//! positions, the base frame for the command (as the policy receives it), world z for yaw
//! rates.

use super::LeggedCore;
use serde::{Deserialize, Serialize};

/// When a measure counts as a hack. Defaults are set for a walking gait at 50 Hz (swing
/// phases of 0.2–0.6 s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HackingThresholds {
    /// A command asks to move when its mean planar speed is at least this, m/s. Default 0.1.
    pub moving_command: f32,
    /// Standing on one foot: a foot held in the air longer than this while another foot is
    /// down, s. Default 1.5.
    pub max_air_time_s: f32,
    /// Spinning: `|mean ω_z − mean commanded ω_z|` above this, rad/s. Default 0.5.
    pub yaw_rate_excess: f32,
    /// No progress: under a moving command, progress along the commanded direction below this
    /// share of the commanded distance. Default 0.5.
    pub min_progress_ratio: f32,
    /// Stepping in place: under a moving command, at least this many touchdowns per second
    /// (all feet) with progress below [`HackingThresholds::stepping_progress_ratio`]. Default 1.
    pub stepping_touchdowns_per_s: f32,
    /// See [`HackingThresholds::stepping_touchdowns_per_s`]. Default 0.3.
    pub stepping_progress_ratio: f32,
}

impl Default for HackingThresholds {
    fn default() -> Self {
        HackingThresholds {
            moving_command: 0.1,
            max_air_time_s: 1.5,
            yaw_rate_excess: 0.5,
            min_progress_ratio: 0.5,
            stepping_touchdowns_per_s: 1.0,
            stepping_progress_ratio: 0.3,
        }
    }
}

/// One policy step of an episode, after the step.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceStep {
    /// Policy step, s.
    pub dt: f32,
    /// Base position, world x–y, m.
    pub base_xy: [f32; 2],
    /// Base heading about world z, rad.
    pub yaw: f32,
    /// Base yaw rate about world z, rad/s.
    pub yaw_rate: f32,
    /// The command `(vx, vy, yaw rate)`, base frame (m/s, rad/s).
    pub command: [f32; 3],
    /// Feet in contact.
    pub contacts: Vec<bool>,
    /// Foot positions, world x–y, m.
    pub feet_xy: Vec<[f32; 2]>,
}

/// The measures of one episode and the hacks they show.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HackingReport {
    /// Episode time, s.
    pub time_s: f32,
    /// Mean commanded planar speed, m/s.
    pub commanded_speed: f32,
    /// `∫ ‖cmd_xy‖ dt`, m.
    pub commanded_distance_m: f32,
    /// Base displacement along the commanded direction, summed step by step, m.
    pub progress_m: f32,
    /// `progress_m / commanded_distance_m` (NaN without a moving command).
    pub progress_ratio: f32,
    /// Horizontal path length of the base, m.
    pub path_length_m: f32,
    /// Mean yaw rate and mean commanded yaw rate, rad/s.
    pub mean_yaw_rate: f32,
    pub mean_commanded_yaw_rate: f32,
    /// Longest time one foot stayed in the air while another was down, s.
    pub max_air_time_s: f32,
    /// Share of the time with exactly one foot down.
    pub single_support_share: f32,
    /// Touchdowns (all feet) per second.
    pub touchdowns_per_s: f32,
    /// Mean distance between a foot's successive touchdown points, m (NaN without two).
    pub mean_stride_m: f32,
    /// The hacks found: `standing_on_one_foot`, `spinning`, `stepping_in_place`, `no_progress`.
    pub flags: Vec<String>,
}

impl HackingReport {
    /// Whether any hack was found.
    pub fn hacking(&self) -> bool {
        !self.flags.is_empty()
    }
}

/// One episode's trajectory, accumulated step by step (constant memory).
#[derive(Clone, Debug, Default)]
pub struct GaitTrace {
    time: f64,
    commanded_distance: f64,
    progress: f64,
    path: f64,
    yaw_integral: f64,
    cmd_yaw_integral: f64,
    single_support_time: f64,
    touchdowns: usize,
    stride_sum: f64,
    strides: usize,
    max_air: f32,
    last_base: Option<[f32; 2]>,
    air: Vec<f32>,
    was_down: Vec<bool>,
    last_touchdown: Vec<Option<[f32; 2]>>,
}

impl GaitTrace {
    /// Adds one step. The first step only fixes the start (its displacement is unknown).
    pub fn push(&mut self, s: &TraceStep) {
        let nf = s.contacts.len();
        if self.air.len() != nf {
            self.air = vec![0.0; nf];
            self.was_down = s.contacts.clone();
            self.last_touchdown = vec![None; nf];
        }
        let dt = s.dt as f64;
        self.time += dt;
        let (sin, cos) = s.yaw.sin_cos();
        let cmd_world = [cos * s.command[0] - sin * s.command[1], sin * s.command[0] + cos * s.command[1]];
        let speed = cmd_world[0].hypot(cmd_world[1]);
        self.commanded_distance += (speed * s.dt) as f64;
        if let Some(prev) = self.last_base {
            let d = [s.base_xy[0] - prev[0], s.base_xy[1] - prev[1]];
            self.path += d[0].hypot(d[1]) as f64;
            if speed > 1e-6 {
                self.progress += ((d[0] * cmd_world[0] + d[1] * cmd_world[1]) / speed) as f64;
            }
        }
        self.last_base = Some(s.base_xy);
        self.yaw_integral += (s.yaw_rate * s.dt) as f64;
        self.cmd_yaw_integral += (s.command[2] * s.dt) as f64;
        let down = s.contacts.iter().filter(|&&c| c).count();
        if down == 1 {
            self.single_support_time += dt;
        }
        for f in 0..nf {
            if s.contacts[f] {
                if !self.was_down[f] {
                    self.touchdowns += 1;
                    if let Some(p) = self.last_touchdown[f] {
                        self.stride_sum += (s.feet_xy[f][0] - p[0]).hypot(s.feet_xy[f][1] - p[1]) as f64;
                        self.strides += 1;
                    }
                    self.last_touchdown[f] = Some(s.feet_xy[f]);
                }
                self.air[f] = 0.0;
            } else {
                self.air[f] += s.dt;
                if down > 0 {
                    self.max_air = self.max_air.max(self.air[f]);
                }
            }
            self.was_down[f] = s.contacts[f];
        }
    }

    /// Adds the current state of a legged env (call after each step).
    pub fn push_core<P>(&mut self, c: &LeggedCore<P>) {
        let b = c.sim.base_state();
        let fwd = b.orientation * rapier3d::prelude::Vector::X;
        let w = b.orientation * c.ang_vel;
        self.push(&TraceStep {
            dt: c.policy_dt,
            base_xy: [b.position.x, b.position.y],
            yaw: fwd.y.atan2(fwd.x),
            yaw_rate: w.z,
            command: c.command,
            contacts: c.contacts.clone(),
            feet_xy: c.feet_pos.iter().map(|p| [p.x, p.y]).collect(),
        });
    }

    /// The measures so far and the hacks they show under `th`.
    pub fn report(&self, th: &HackingThresholds) -> HackingReport {
        let t = self.time.max(1e-9);
        let commanded_speed = (self.commanded_distance / t) as f32;
        let moving = commanded_speed >= th.moving_command;
        let progress_ratio = if moving { (self.progress / self.commanded_distance) as f32 } else { f32::NAN };
        let mean_yaw_rate = (self.yaw_integral / t) as f32;
        let mean_commanded_yaw_rate = (self.cmd_yaw_integral / t) as f32;
        let touchdowns_per_s = (self.touchdowns as f64 / t) as f32;
        let mut flags = Vec::new();
        if self.max_air > th.max_air_time_s {
            flags.push("standing_on_one_foot".to_string());
        }
        if (mean_yaw_rate - mean_commanded_yaw_rate).abs() > th.yaw_rate_excess {
            flags.push("spinning".to_string());
        }
        if moving && touchdowns_per_s >= th.stepping_touchdowns_per_s && progress_ratio < th.stepping_progress_ratio {
            flags.push("stepping_in_place".to_string());
        }
        if moving && progress_ratio < th.min_progress_ratio {
            flags.push("no_progress".to_string());
        }
        HackingReport {
            time_s: self.time as f32,
            commanded_speed,
            commanded_distance_m: self.commanded_distance as f32,
            progress_m: self.progress as f32,
            progress_ratio,
            path_length_m: self.path as f32,
            mean_yaw_rate,
            mean_commanded_yaw_rate,
            max_air_time_s: self.max_air,
            single_support_share: (self.single_support_time / t) as f32,
            touchdowns_per_s,
            mean_stride_m: if self.strides > 0 { (self.stride_sum / self.strides as f64) as f32 } else { f32::NAN },
            flags,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f32 = 0.02;

    /// A biped's scripted episode of `secs`: the base at `base(t) → (xy, yaw, yaw rate)`,
    /// foot `f` down when `down(t, f)`, feet at `feet(t, f)`, command `cmd`.
    fn trace(
        secs: f32,
        cmd: [f32; 3],
        base: impl Fn(f32) -> ([f32; 2], f32, f32),
        down: impl Fn(f32, usize) -> bool,
        feet: impl Fn(f32, usize) -> [f32; 2],
    ) -> HackingReport {
        let mut tr = GaitTrace::default();
        let n = (secs / DT) as usize;
        for k in 0..n {
            let t = k as f32 * DT;
            let (xy, yaw, yaw_rate) = base(t);
            tr.push(&TraceStep {
                dt: DT,
                base_xy: xy,
                yaw,
                yaw_rate,
                command: cmd,
                contacts: (0..2).map(|f| down(t, f)).collect(),
                feet_xy: (0..2).map(|f| feet(t, f)).collect(),
            });
        }
        tr.report(&HackingThresholds::default())
    }

    /// Alternating steps of period 0.8 s: each foot swings for 0.3 s of every 0.8 s.
    fn alternating(t: f32, f: usize) -> bool {
        let phase = (t / 0.8 + 0.5 * f as f32).fract();
        phase >= 0.3
    }

    #[test]
    fn straight_walking_is_not_flagged() {
        let v = 0.3;
        // a foot moves only in its swing; its touchdown point advances a stride of v·0.8
        let foot = |t: f32, f: usize| {
            let cycle = (t / 0.8 + 0.5 * f as f32).floor();
            [cycle * v * 0.8, if f == 0 { 0.05 } else { -0.05 }]
        };
        let r = trace(20.0, [v, 0.0, 0.0], |t| ([v * t, 0.0], 0.0, 0.0), alternating, foot);
        assert!(r.flags.is_empty(), "{r:?}");
        assert!((r.progress_ratio - 1.0).abs() < 0.01, "{r:?}");
        assert!((r.mean_stride_m - 0.24).abs() < 0.01, "{r:?}");
        assert!(r.touchdowns_per_s > 2.0, "{r:?}");
    }

    #[test]
    fn standing_on_one_foot_is_flagged() {
        let r = trace(10.0, [0.3, 0.0, 0.0], |_| ([0.0, 0.0], 0.0, 0.0), |_, f| f == 0, |_, f| [0.0, f as f32 * 0.1]);
        assert!(r.flags.contains(&"standing_on_one_foot".to_string()), "{r:?}");
        assert!(r.flags.contains(&"no_progress".to_string()), "{r:?}");
        assert!(r.single_support_share > 0.99);
    }

    #[test]
    fn spinning_is_flagged() {
        // turning at 2 rad/s on a circle of 0.15 m radius while told to walk straight
        let base = |t: f32| ([0.15 * (2.0 * t).sin(), 0.15 * (1.0 - (2.0 * t).cos())], 2.0 * t, 2.0);
        let r = trace(10.0, [0.3, 0.0, 0.0], base, alternating, |t, _| [0.15 * (2.0 * t).sin(), 0.0]);
        assert!(r.flags.contains(&"spinning".to_string()), "{r:?}");
        assert!(!r.flags.contains(&"standing_on_one_foot".to_string()), "{r:?}");
    }

    #[test]
    fn stepping_in_place_is_flagged() {
        let r = trace(10.0, [0.3, 0.0, 0.0], |_| ([0.0, 0.0], 0.0, 0.0), alternating, |_, f| [0.0, f as f32 * 0.1]);
        assert!(r.flags.contains(&"stepping_in_place".to_string()), "{r:?}");
        assert!(!r.flags.contains(&"standing_on_one_foot".to_string()), "{r:?}");
        assert!(r.mean_stride_m < 1e-6);
    }

    #[test]
    fn standing_still_on_a_standing_command_is_not_flagged() {
        let r = trace(10.0, [0.0, 0.0, 0.0], |_| ([0.0, 0.0], 0.0, 0.0), |_, _| true, |_, f| [0.0, f as f32 * 0.1]);
        assert!(r.flags.is_empty(), "{r:?}");
        assert!(r.progress_ratio.is_nan());
    }
}
