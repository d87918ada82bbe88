//! One reference motion ([`MotionClip`]): frames of base pose, joint and foot positions and
//! their velocities, read from and written to the AMP motion-file JSON layout
//! (`reference/algorithms.md` §4.3).
//!
//! Layout of one file frame for `J` joints and `F` feet (`J = 3F`; Go2: 61 values), columns
//! counted from 0 as in the reference table:
//! `root position (3) | root quaternion x y z w (4) | joint positions (J) | toe positions, base
//! frame (3F) | base linear velocity, base frame (3) | base angular velocity, base frame (3) |
//! joint velocities (J) | toe velocities, base frame (3F)`.

use std::path::Path;

use rapier3d::prelude::{Rotation, Vector};

use serde_json::Value;

use crate::error::{Error, Result};

/// What happens past the end of a clip.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopMode {
    /// The clip repeats: time is taken modulo the duration.
    Wrap,
    /// Time is clamped to `[0, duration]`.
    Clamp,
}

/// One frame of a reference motion. All `f32`, SI units, radians. `J` joints in robot joint
/// order (Go2: FR, FL, RR, RL × hip, thigh, calf), `F` feet in leg order.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Base position, world frame, m.
    pub base_pos: [f32; 3],
    /// Base orientation `x, y, z, w` (unit, `w ≥ 0`), base → world.
    pub base_quat: [f32; 4],
    /// Joint positions `[J]`, rad.
    pub joint_pos: Vec<f32>,
    /// Toe positions `[3F]` in the base frame, m.
    pub foot_pos: Vec<f32>,
    /// Base linear velocity, base frame, m/s.
    pub base_lin_vel: [f32; 3],
    /// Base angular velocity, base frame, rad/s.
    pub base_ang_vel: [f32; 3],
    /// Joint velocities `[J]`, rad/s.
    pub joint_vel: Vec<f32>,
    /// Toe velocities `[3F]` in the base frame, m/s.
    pub foot_vel: Vec<f32>,
}

/// Width of the AMP observation of one frame: `J + 3F + 3 + 3 + J + 1` (43 for the Go2).
pub fn amp_obs_dim(joints: usize, feet: usize) -> usize {
    2 * joints + 3 * feet + 7
}

/// Width of [`Frame::features_into`]: `13 + 2J + 3F`.
pub fn feature_dim(joints: usize, feet: usize) -> usize {
    13 + 2 * joints + 3 * feet
}

/// Values per file frame: `7 + 2J + 6F + 6` (61 for the Go2).
pub fn file_frame_width(joints: usize, feet: usize) -> usize {
    13 + 2 * joints + 6 * feet
}

impl Frame {
    /// The frame's heading-invariant features, `13 + 2J + 3F` values appended to `out` (49 on
    /// the Go2): base height (1, m), the base orientation with its yaw removed as a 6-D
    /// rotation (the first two columns of its matrix, 6), base linear and angular velocity in
    /// the base frame (6), joint positions and velocities (2J) and toe positions in the base
    /// frame (3F). What VMP's windows are made of, and the tracking task's frame conditioning.
    pub fn features_into(&self, out: &mut Vec<f32>) {
        let [x, y, z, w] = self.base_quat;
        let q = Rotation::from_xyzw(x, y, z, w).normalize();
        let fwd = q * Vector::X;
        let tilt = Rotation::from_rotation_z(-fwd.y.atan2(fwd.x)) * q;
        let (c0, c1) = (tilt * Vector::X, tilt * Vector::Y);
        out.push(self.base_pos[2]);
        out.extend_from_slice(&[c0.x, c0.y, c0.z, c1.x, c1.y, c1.z]);
        out.extend_from_slice(&self.base_lin_vel);
        out.extend_from_slice(&self.base_ang_vel);
        out.extend_from_slice(&self.joint_pos);
        out.extend_from_slice(&self.joint_vel);
        out.extend_from_slice(&self.foot_pos);
    }

    /// Number of joints `J`.
    pub fn num_joints(&self) -> usize {
        self.joint_pos.len()
    }

    /// Number of feet `F`.
    pub fn num_feet(&self) -> usize {
        self.foot_pos.len() / 3
    }

    /// Writes the AMP observation (algorithms.md §4.2) into `out[..amp_obs_dim(J, F)]`:
    /// `joint_pos | foot_pos (base frame) | base_lin_vel | base_ang_vel | joint_vel | base z`.
    /// Panics if `out` is shorter than [`amp_obs_dim`] (a caller's bug, not user input).
    pub fn amp_obs_into(&self, out: &mut [f32]) {
        let mut k = 0;
        for part in [&self.joint_pos[..], &self.foot_pos, &self.base_lin_vel, &self.base_ang_vel, &self.joint_vel] {
            out[k..k + part.len()].copy_from_slice(part);
            k += part.len();
        }
        out[k] = self.base_pos[2];
    }

    /// The AMP observation as a new vector.
    pub fn amp_obs(&self) -> Vec<f32> {
        let mut v = vec![0.0; amp_obs_dim(self.num_joints(), self.num_feet())];
        self.amp_obs_into(&mut v);
        v
    }

    /// `(1 − a)·self + a·other`, with a shortest-path slerp for the orientation.
    pub fn lerp(&self, other: &Frame, a: f32) -> Frame {
        let l3 = |x: &[f32; 3], y: &[f32; 3]| [0, 1, 2].map(|i| x[i] + a * (y[i] - x[i]));
        let lv = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(u, v)| u + a * (v - u)).collect();
        Frame {
            base_pos: l3(&self.base_pos, &other.base_pos),
            base_quat: slerp(self.base_quat, other.base_quat, a),
            joint_pos: lv(&self.joint_pos, &other.joint_pos),
            foot_pos: lv(&self.foot_pos, &other.foot_pos),
            base_lin_vel: l3(&self.base_lin_vel, &other.base_lin_vel),
            base_ang_vel: l3(&self.base_ang_vel, &other.base_ang_vel),
            joint_vel: lv(&self.joint_vel, &other.joint_vel),
            foot_vel: lv(&self.foot_vel, &other.foot_vel),
        }
    }

    /// The file row of this frame (width [`file_frame_width`]).
    pub fn to_row(&self) -> Vec<f32> {
        let mut r = Vec::with_capacity(file_frame_width(self.num_joints(), self.num_feet()));
        r.extend(self.base_pos);
        r.extend(self.base_quat);
        for part in [&self.joint_pos[..], &self.foot_pos, &self.base_lin_vel, &self.base_ang_vel, &self.joint_vel, &self.foot_vel] {
            r.extend_from_slice(part);
        }
        r
    }

    /// The frame's base as a sim state: pose, and velocities rotated into the world frame.
    pub fn base_state(&self) -> crate::sim::BaseState {
        use crate::sim::{Quat, Vec3};
        let [x, y, z, w] = self.base_quat;
        let rot = Quat::from_xyzw(x, y, z, w);
        crate::sim::BaseState {
            position: Vec3::from_array(self.base_pos),
            orientation: rot,
            lin_vel: rot * Vec3::from_array(self.base_lin_vel),
            ang_vel: rot * Vec3::from_array(self.base_ang_vel),
        }
    }

    /// The toes in the world frame, `[x, y, z]` per foot, m.
    pub fn world_toes(&self) -> Vec<[f32; 3]> {
        use crate::sim::{Quat, Vec3};
        let [x, y, z, w] = self.base_quat;
        let (b, q) = (Vec3::from_array(self.base_pos), Quat::from_xyzw(x, y, z, w));
        self.foot_pos.chunks_exact(3).map(|p| (b + q * Vec3::new(p[0], p[1], p[2])).to_array()).collect()
    }

    /// The left–right mirror image (reflection through the base x–z plane). Legs come in
    /// (right, left) pairs (FR↔FL, RR↔RL) with 3 joints each, hip abduction first: pairs swap,
    /// hip angles and rates change sign, `y` of every position and linear velocity changes
    /// sign, the quaternion `(x, y, z, w)` becomes `(−x, y, −z, w)`, and the roll and yaw
    /// rates change sign (angular velocity is a pseudo-vector).
    pub fn mirrored(&self) -> Frame {
        let f = self.num_feet();
        let per_leg = self.num_joints().checked_div(f).unwrap_or(0);
        let swap = |l: usize| if f.is_multiple_of(2) { l ^ 1 } else { l };
        let mut jp = self.joint_pos.clone();
        let mut jv = self.joint_vel.clone();
        if per_leg * f == self.num_joints() && per_leg > 0 {
            for l in 0..f {
                for k in 0..per_leg {
                    let sign = if k == 0 { -1.0 } else { 1.0 };
                    jp[l * per_leg + k] = sign * self.joint_pos[swap(l) * per_leg + k];
                    jv[l * per_leg + k] = sign * self.joint_vel[swap(l) * per_leg + k];
                }
            }
        }
        let feet = |v: &[f32]| {
            let mut o = v.to_vec();
            for l in 0..f {
                let s = swap(l);
                o[3 * l..3 * l + 3].copy_from_slice(&[v[3 * s], -v[3 * s + 1], v[3 * s + 2]]);
            }
            o
        };
        let [x, y, z, w] = self.base_quat;
        let [p, q, r] = self.base_ang_vel;
        Frame {
            base_pos: [self.base_pos[0], -self.base_pos[1], self.base_pos[2]],
            base_quat: [-x, y, -z, w],
            joint_pos: jp,
            foot_pos: feet(&self.foot_pos),
            base_lin_vel: [self.base_lin_vel[0], -self.base_lin_vel[1], self.base_lin_vel[2]],
            base_ang_vel: [-p, q, -r],
            joint_vel: jv,
            foot_vel: feet(&self.foot_vel),
        }
    }

    fn all_finite(&self) -> bool {
        self.to_row().iter().all(|v| v.is_finite())
    }
}

/// Normalized shortest-path spherical interpolation of two `x, y, z, w` quaternions; the
/// result is standardized to `w ≥ 0`.
pub fn slerp(a: [f32; 4], b: [f32; 4], t: f32) -> [f32; 4] {
    let mut dot: f32 = (0..4).map(|i| a[i] * b[i]).sum();
    let mut b = b;
    if dot < 0.0 {
        b = b.map(|v| -v);
        dot = -dot;
    }
    let (wa, wb) = if dot > 0.9995 {
        (1.0 - t, t)
    } else {
        let th = dot.min(1.0).acos();
        let s = th.sin();
        (((1.0 - t) * th).sin() / s, (t * th).sin() / s)
    };
    standardize([0, 1, 2, 3].map(|i| wa * a[i] + wb * b[i]))
}

/// Normalizes `q` and flips it to `w ≥ 0`; `None` for a zero or non-finite quaternion.
pub fn normalize_quat(q: [f32; 4]) -> Option<[f32; 4]> {
    let n = q.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
    if !(n > 1e-8) || !n.is_finite() {
        return None;
    }
    Some(standardize(q.map(|v| (v as f64 / n) as f32)))
}

fn standardize(q: [f32; 4]) -> [f32; 4] {
    let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
    let s = if q[3] < 0.0 { -1.0 / n } else { 1.0 / n };
    q.map(|v| v * s)
}

/// A reference motion: frames at a fixed spacing, a sampling weight and a loop mode.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionClip {
    /// Name (the file stem when read from a file).
    pub name: String,
    /// Time between frames, s (> 0).
    pub frame_duration: f64,
    /// Sampling weight in a library (`MotionWeight`, > 0).
    pub weight: f64,
    /// Behaviour past the end.
    pub loop_mode: LoopMode,
    /// The frames (≥ 2 for a valid clip), all with the same `J` and `F`.
    pub frames: Vec<Frame>,
}

impl MotionClip {
    /// `(n − 1)·frame_duration`, s.
    pub fn duration(&self) -> f64 {
        self.frames.len().saturating_sub(1) as f64 * self.frame_duration
    }

    /// Joint count `J` (0 for an empty clip).
    pub fn num_joints(&self) -> usize {
        self.frames.first().map_or(0, Frame::num_joints)
    }

    /// Foot count `F` (0 for an empty clip).
    pub fn num_feet(&self) -> usize {
        self.frames.first().map_or(0, Frame::num_feet)
    }

    /// Index of the frame at or before `t` and the interpolation fraction toward the next one,
    /// after wrapping (Wrap) or clamping (Clamp) `t` into `[0, duration]`.
    pub fn locate(&self, t: f64) -> (usize, f32) {
        let n = self.frames.len();
        let d = self.duration();
        if n < 2 || !(d > 0.0) {
            return (0, 0.0);
        }
        let t = if !t.is_finite() {
            0.0
        } else {
            match self.loop_mode {
                LoopMode::Clamp => t.clamp(0.0, d),
                LoopMode::Wrap if t >= 0.0 && t <= d => t,
                LoopMode::Wrap => t.rem_euclid(d),
            }
        };
        let x = t / self.frame_duration;
        let i = (x.floor() as usize).min(n - 2);
        (i, (x - i as f64).clamp(0.0, 1.0) as f32)
    }

    /// The frame at time `t` (s): linear interpolation of every field between the two
    /// neighbouring frames, slerp for `base_quat`. `t` is clamped (Clamp) or wrapped (Wrap)
    /// into `[0, duration]`. Panics on a clip without frames.
    pub fn frame_at(&self, t: f64) -> Frame {
        let (i, a) = self.locate(t);
        if self.frames.len() < 2 {
            return self.frames[0].clone();
        }
        self.frames[i].lerp(&self.frames[i + 1], a)
    }

    /// Frames at `t = k·dt` for `k = 0 ..= ⌊duration / dt⌋` ([`MotionClip::frame_at`]): the
    /// clip on a policy's time grid. Errors on a clip with fewer than two frames or a `dt`
    /// that is not positive.
    pub fn resample(&self, dt: f64) -> Result<Vec<Frame>> {
        if self.frames.len() < 2 || !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::invalid(
                "MotionClip::resample",
                format!("clip `{}` has {} frames, dt {dt} (needs ≥ 2 frames and dt > 0)", self.name, self.frames.len()),
            ));
        }
        let n = (self.duration() / dt + 1e-9).floor() as usize + 1;
        Ok((0..n).map(|k| self.frame_at(k as f64 * dt)).collect())
    }

    /// The left–right mirror of every frame ([`Frame::mirrored`]); the name gains `_mirror`.
    /// Mirroring twice gives back the clip (up to the name).
    pub fn mirrored(&self) -> MotionClip {
        let name = match self.name.strip_suffix("_mirror") {
            Some(n) => n.to_string(),
            None => format!("{}_mirror", self.name),
        };
        MotionClip { name, frames: self.frames.iter().map(Frame::mirrored).collect(), ..self.clone() }
    }

    /// Reads an AMP motion file (§4.3). The clip is named after the file stem.
    pub fn read_amp_json(path: &Path) -> Result<MotionClip> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        MotionClip::from_amp_json_str(&text, path)
    }

    /// Parses AMP motion-file JSON `text` (reported as coming from `path`). Keys
    /// `FrameDuration` (> 0) and `Frames` (≥ 2 rows of `13 + 12F` numbers, `F ≥ 1`, all rows
    /// the same width) are required; `LoopMode` (`"Wrap"` | `"Clamp"`, default Wrap) and
    /// `MotionWeight` (> 0, default 1) are optional. Quaternions are normalized and flipped to
    /// `w ≥ 0`. Every error is [`Error::Format`] naming the file, the key or the frame and
    /// column (both counted from 0).
    pub fn from_amp_json_str(text: &str, path: &Path) -> Result<MotionClip> {
        let err = |location: String, msg: String| Error::Format { path: path.to_path_buf(), location, msg };
        let v: Value = serde_json::from_str(text)
            .map_err(|e| err(format!("line {}, column {}", e.line(), e.column()), format!("not valid JSON: {e}")))?;
        let obj = v.as_object().ok_or_else(|| err("top level".into(), "expected a JSON object".into()))?;
        let loop_mode = match obj.get("LoopMode") {
            None => LoopMode::Wrap,
            Some(Value::String(s)) if s == "Wrap" => LoopMode::Wrap,
            Some(Value::String(s)) if s == "Clamp" => LoopMode::Clamp,
            Some(other) => return Err(err("key `LoopMode`".into(), format!("expected \"Wrap\" or \"Clamp\", found {other}"))),
        };
        let number = |key: &str| -> Result<Option<f64>> {
            match obj.get(key) {
                None => Ok(None),
                Some(x) => x.as_f64().map(Some).ok_or_else(|| err(format!("key `{key}`"), format!("expected a number, found {x}"))),
            }
        };
        let frame_duration =
            number("FrameDuration")?.ok_or_else(|| err("key `FrameDuration`".into(), "missing (time between frames, s)".into()))?;
        if !(frame_duration > 0.0 && frame_duration.is_finite()) {
            return Err(err("key `FrameDuration`".into(), format!("must be finite and > 0, found {frame_duration}")));
        }
        let weight = number("MotionWeight")?.unwrap_or(1.0);
        if !(weight > 0.0 && weight.is_finite()) {
            return Err(err("key `MotionWeight`".into(), format!("must be finite and > 0, found {weight}")));
        }
        let rows = match obj.get("Frames") {
            None => return Err(err("key `Frames`".into(), "missing (the list of frames)".into())),
            Some(Value::Array(a)) => a,
            Some(_) => return Err(err("key `Frames`".into(), "expected a list of frames".into())),
        };
        if rows.len() < 2 {
            return Err(err("key `Frames`".into(), format!("a clip needs at least two frames, found {}", rows.len())));
        }
        let mut frames = Vec::with_capacity(rows.len());
        let mut width = None;
        let mut buf = Vec::new();
        for (i, row) in rows.iter().enumerate() {
            let row = row.as_array().ok_or_else(|| err(format!("frame {i}"), "expected a list of numbers".into()))?;
            let w = *width.get_or_insert(row.len());
            if row.len() != w || w < 25 || !(w - 13).is_multiple_of(12) {
                return Err(err(
                    format!("frame {i}"),
                    if row.len() != w {
                        format!("{} values, but frame 0 has {w}", row.len())
                    } else {
                        format!("{w} values; a frame has 13 + 12·F (61 for four feet)")
                    },
                ));
            }
            let feet = (w - 13) / 12;
            buf.clear();
            for (c, x) in row.iter().enumerate() {
                let at = || format!("frame {i}, column {c} ({})", column_name(c, feet));
                let x = x.as_f64().ok_or_else(|| err(at(), format!("expected a number, found {x}")))?;
                let y = x as f32;
                if !y.is_finite() {
                    return Err(err(at(), format!("value {x} is not a finite f32")));
                }
                buf.push(y);
            }
            let frame = frame_from_row(&buf, feet);
            let q = normalize_quat(frame.base_quat).ok_or_else(|| {
                err(format!("frame {i}, columns 3-6 ({}..{})", column_name(3, feet), column_name(6, feet)), "zero quaternion".into())
            })?;
            frames.push(Frame { base_quat: q, ..frame });
        }
        let name = path.file_stem().map_or_else(|| "clip".to_string(), |s| s.to_string_lossy().into_owned());
        Ok(MotionClip { name, frame_duration, weight, loop_mode, frames })
    }

    /// The clip in the AMP motion-file JSON layout (one frame per line, shortest decimal form
    /// that reads back to the same `f32`).
    pub fn to_amp_json(&self) -> String {
        use std::fmt::Write;
        let mode = match self.loop_mode {
            LoopMode::Wrap => "Wrap",
            LoopMode::Clamp => "Clamp",
        };
        let mut s = String::new();
        let _ = write!(
            s,
            "{{\n\"LoopMode\": \"{mode}\",\n\"FrameDuration\": {},\n\"EnableCycleOffsetPosition\": true,\n\
             \"EnableCycleOffsetRotation\": true,\n\"MotionWeight\": {},\n\n\"Frames\":\n[",
            self.frame_duration, self.weight
        );
        for (i, f) in self.frames.iter().enumerate() {
            s.push_str(if i == 0 { "\n  [" } else { ",\n  [" });
            for (k, v) in f.to_row().iter().enumerate() {
                if k > 0 {
                    s.push_str(", ");
                }
                let v = if v.is_finite() { *v } else { 0.0 };
                let _ = write!(s, "{v}");
            }
            s.push(']');
        }
        s.push_str("\n]\n}\n");
        s
    }

    /// Writes [`Self::to_amp_json`] to `path`.
    pub fn write_amp_json(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_amp_json()).map_err(|e| Error::io(path, e))
    }

    /// Checks what the readers guarantee: ≥ 2 frames, frame duration and weight finite and
    /// > 0, every frame the same `J`, `F` (`J = 3F`), finite values, unit quaternions.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Error::invalid("MotionClip", format!("clip `{}`: {msg}", self.name));
        if self.frames.len() < 2 {
            return Err(bad(format!("{} frames, need at least 2", self.frames.len())));
        }
        if !(self.frame_duration > 0.0 && self.frame_duration.is_finite()) {
            return Err(bad(format!("frame duration {} must be > 0", self.frame_duration)));
        }
        if !(self.weight > 0.0 && self.weight.is_finite()) {
            return Err(bad(format!("weight {} must be > 0", self.weight)));
        }
        let (j, f) = (self.num_joints(), self.num_feet());
        for (i, fr) in self.frames.iter().enumerate() {
            if fr.joint_pos.len() != j || fr.joint_vel.len() != j || fr.foot_pos.len() != 3 * f || fr.foot_vel.len() != 3 * f {
                return Err(bad(format!("frame {i} has a different joint or foot count than frame 0")));
            }
            if !fr.all_finite() {
                return Err(bad(format!("frame {i} has a non-finite value")));
            }
            let n: f32 = fr.base_quat.iter().map(|v| v * v).sum();
            if (n - 1.0).abs() > 1e-3 {
                return Err(bad(format!("frame {i}: quaternion norm² {n}")));
            }
        }
        Ok(())
    }
}

fn frame_from_row(r: &[f32], feet: usize) -> Frame {
    let j = 3 * feet;
    let mut k = 7;
    let mut take = |n: usize| {
        let s = r[k..k + n].to_vec();
        k += n;
        s
    };
    let joint_pos = take(j);
    let foot_pos = take(3 * feet);
    let lin = take(3);
    let ang = take(3);
    let joint_vel = take(j);
    let foot_vel = take(3 * feet);
    Frame {
        base_pos: [r[0], r[1], r[2]],
        base_quat: [r[3], r[4], r[5], r[6]],
        joint_pos,
        foot_pos,
        base_lin_vel: [lin[0], lin[1], lin[2]],
        base_ang_vel: [ang[0], ang[1], ang[2]],
        joint_vel,
        foot_vel,
    }
}

/// Human name of file column `c` (from 0) for `feet` feet with 3 joints each.
pub fn column_name(c: usize, feet: usize) -> String {
    const XYZ: [&str; 3] = ["x", "y", "z"];
    const PART: [&str; 3] = ["hip", "thigh", "calf"];
    let leg = |l: usize| if feet == 4 { ["FR", "FL", "RR", "RL"][l].to_string() } else { format!("leg {l}") };
    let j = 3 * feet;
    let blocks: [(&str, usize); 8] = [
        ("root position", 3),
        ("root quaternion", 4),
        ("joint position", j),
        ("toe position", 3 * feet),
        ("base linear velocity", 3),
        ("base angular velocity", 3),
        ("joint velocity", j),
        ("toe velocity", 3 * feet),
    ];
    let mut start = 0;
    for (b, (name, n)) in blocks.iter().enumerate() {
        if c < start + n {
            let k = c - start;
            return match b {
                0 | 4 | 5 => format!("{name} {}", XYZ[k]),
                1 => format!("{name} {}", ["x", "y", "z", "w"][k]),
                2 | 6 => format!("{name}, {} {}", leg(k / 3), PART[k % 3]),
                _ => format!("{name}, {} {}", leg(k / 3), XYZ[k % 3]),
            };
        }
        start += n;
    }
    "extra".into()
}
