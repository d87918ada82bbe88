//! Retargeting clips onto a robot model, and the shipped Go1 motion capture as Go2 clips.
//!
//! Two methods ([`RetargetMethod`]): copy the joint angles and recompute the toes by the
//! robot's forward kinematics, or solve the robot's leg IK for the clip's toe positions.
//! [`load_mocap_go2`] uses **[`RetargetMethod::FootIk`]** by default, chosen by measurement
//! (`cargo run --release --example motion_retarget`, figures in `docs/results.md`, "Motion
//! data"): on the 13 shipped clips (1274 frames) the IK reproduces the reference toe positions
//! to < 0.0001 mm with no IK failure and no joint within 0.01 rad of a limit, while copying the
//! joint angles puts the Go2's toes 16.15 mm (max 16.19 mm) away — its hips sit 5 mm further
//! forward and its thigh offset is 15.5 mm wider than the Go1's. The IK angles differ from the
//! files' by 0.037 rad on average (max 0.171 rad). Thigh and calf are 0.213 m on both robots,
//! so the targets are not scaled.
//!
//! The shipped files carry a defect: their toe positions are the Go1 forward kinematics of
//! their joint angles with each leg's lateral hip offsets on the wrong side (fit to 0.01 mm).
//! [`repair_go1_toes`] detects it and replaces the toes by the correct Go1 kinematics.

use std::path::Path;

use rapier3d::glamx::DVec3;

use super::clip::{Frame, MotionClip};
use super::library::MotionLibrary;
use crate::error::{Error, Result};
use crate::sim::Robot;
use crate::sim::kinematics::LegGeometry;
use crate::sim::robot::resolve_path;

/// How a clip's motion becomes the robot's joint angles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RetargetMethod {
    /// Copy `joint_pos` and `joint_vel`; `foot_pos` from the robot's FK, `foot_vel` by finite
    /// differences.
    JointAngles,
    /// Joint angles from the robot's leg IK with the clip's toes as targets (an unreachable
    /// target keeps the previous frame's solution for that leg and counts as a failure);
    /// `foot_pos` from FK of the solution, `joint_vel` and `foot_vel` by finite differences.
    FootIk,
}

/// How well a retargeted clip matches the source's toe positions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RetargetReport {
    /// Frames of the clip.
    pub frames: usize,
    /// Mean over frames and feet of ‖toe − source toe‖ (base frame), mm.
    pub foot_err_mean_mm: f64,
    /// Largest such distance, mm.
    pub foot_err_max_mm: f64,
    /// Leg solves where the IK found no solution (FootIk only).
    pub ik_failures: usize,
    /// Joint values within 0.01 rad of a limit, counted over all frames and joints.
    pub at_limit: usize,
}

/// Central differences of a per-frame series (one-sided at the ends), per second.
pub(crate) fn finite_diff(series: &[Vec<f32>], dt: f64) -> Vec<Vec<f32>> {
    let n = series.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            let h = ((b - a) as f64 * dt) as f32;
            series[a].iter().zip(&series[b]).map(|(x, y)| if h > 0.0 { (y - x) / h } else { 0.0 }).collect()
        })
        .collect()
}

/// Sets `foot_pos` of every frame to the robot's FK of `joint_pos`, and `foot_vel` (and
/// `joint_vel` when `joint_vel` is true) by finite differences.
pub(crate) fn fill_kinematics(clip: &mut MotionClip, robot: &Robot, joint_vel: bool) {
    for f in clip.frames.iter_mut() {
        f.foot_pos = robot.feet_positions(&f.joint_pos).concat();
    }
    let dt = clip.frame_duration;
    let fv = finite_diff(&clip.frames.iter().map(|f| f.foot_pos.clone()).collect::<Vec<_>>(), dt);
    let jv = finite_diff(&clip.frames.iter().map(|f| f.joint_pos.clone()).collect::<Vec<_>>(), dt);
    for ((f, fv), jv) in clip.frames.iter_mut().zip(fv).zip(jv) {
        f.foot_vel = fv;
        if joint_vel {
            f.joint_vel = jv;
        }
    }
}

/// Retargets `clip` onto `robot` by `method` and measures the toe error against the clip's
/// own `foot_pos`. The base trajectory and base velocities are kept. Errors when joint or foot
/// counts differ from the robot's, or (FootIk) when the robot has no analytic leg IK.
pub fn retarget_to_robot(clip: &MotionClip, robot: &Robot, method: RetargetMethod) -> Result<(MotionClip, RetargetReport)> {
    let (nj, nf) = (robot.num_joints(), robot.feet.len());
    if clip.num_joints() != nj || clip.num_feet() != nf {
        return Err(Error::invalid(
            "retarget_to_robot",
            format!("clip `{}` has {} joints / {} feet, robot has {nj} / {nf}", clip.name, clip.num_joints(), clip.num_feet()),
        ));
    }
    let mut out = clip.clone();
    let mut report = RetargetReport { frames: clip.frames.len(), ..Default::default() };
    match method {
        RetargetMethod::JointAngles => fill_kinematics(&mut out, robot, false),
        RetargetMethod::FootIk => {
            let mut prev = robot.default_pose();
            for f in out.frames.iter_mut() {
                let mut q = prev.clone();
                for l in 0..nf {
                    let t = [f.foot_pos[3 * l], f.foot_pos[3 * l + 1], f.foot_pos[3 * l + 2]];
                    match robot.leg_ik(l, t) {
                        Ok(s) => q[3 * l..3 * l + 3].copy_from_slice(&s),
                        Err(Error::Unsupported(m)) => return Err(Error::Unsupported(m)),
                        Err(_) => report.ik_failures += 1,
                    }
                }
                f.joint_pos = q.clone();
                prev = q;
            }
            fill_kinematics(&mut out, robot, true);
        }
    }
    let (mut sum, mut max, mut n) = (0.0f64, 0.0f64, 0usize);
    for (a, b) in out.frames.iter().zip(&clip.frames) {
        for l in 0..nf {
            let d: f64 = (0..3).map(|k| ((a.foot_pos[3 * l + k] - b.foot_pos[3 * l + k]) as f64).powi(2)).sum::<f64>().sqrt();
            sum += d;
            max = max.max(d);
            n += 1;
        }
        for (q, j) in a.joint_pos.iter().zip(&robot.joints) {
            if *q <= j.limits[0] + 0.01 || *q >= j.limits[1] - 0.01 {
                report.at_limit += 1;
            }
        }
    }
    report.foot_err_mean_mm = 1000.0 * sum / n.max(1) as f64;
    report.foot_err_max_mm = 1000.0 * max;
    Ok((out, report))
}

/// The Go1 leg geometry (published dimensions: hips at (±0.1881, ±0.04675) m, thigh offset
/// 0.08 m, thigh and calf 0.213 m) for leg `l` in FR, FL, RR, RL order; `swap_sides` puts
/// the lateral offsets on the other side (the defect of the shipped files).
fn go1_leg(l: usize, swap_sides: bool) -> LegGeometry {
    let sx = if l < 2 { 1.0 } else { -1.0 };
    let mut sy = if l.is_multiple_of(2) { -1.0 } else { 1.0 };
    if swap_sides {
        sy = -sy;
    }
    LegGeometry {
        hip: DVec3::new(sx * 0.1881, sy * 0.04675, 0.0),
        thigh: DVec3::new(0.0, sy * 0.08, 0.0),
        knee: DVec3::new(0.0, 0.0, -0.213),
        foot: DVec3::new(0.0, 0.0, -0.213),
        limits: [[-1.047, 1.047], [-0.663, 2.966], [-2.721, -0.837]],
    }
}

fn go1_toes(q: &[f32], swap_sides: bool) -> Vec<f32> {
    (0..4)
        .flat_map(|l| {
            let p = go1_leg(l, swap_sides).fk([q[3 * l] as f64, q[3 * l + 1] as f64, q[3 * l + 2] as f64]);
            [p.x as f32, p.y as f32, p.z as f32]
        })
        .collect()
}

/// If `clip` (12 joints, 4 feet) has the shipped files' toe defect — every toe within 1 mm of
/// the Go1 FK with the lateral offsets swapped — replaces `foot_pos` by the correct Go1 FK of
/// `joint_pos` and `foot_vel` by finite differences, and returns true; otherwise leaves the
/// clip unchanged and returns false.
pub fn repair_go1_toes(clip: &mut MotionClip) -> bool {
    if clip.num_joints() != 12 || clip.num_feet() != 4 {
        return false;
    }
    let defect = clip.frames.iter().all(|f| go1_toes(&f.joint_pos, true).iter().zip(&f.foot_pos).all(|(a, b)| (a - b).abs() < 1e-3));
    if !defect {
        return false;
    }
    for f in clip.frames.iter_mut() {
        f.foot_pos = go1_toes(&f.joint_pos, false);
    }
    let fv = finite_diff(&clip.frames.iter().map(|f| f.foot_pos.clone()).collect::<Vec<_>>(), clip.frame_duration);
    for (f, v) in clip.frames.iter_mut().zip(fv) {
        f.foot_vel = v;
    }
    true
}

/// Where the shipped mocap clips live (relative to the crate root).
pub const MOCAP_GO1_DIR: &str = "assets/motions/mocap_go1";

/// The shipped Go1 mocap clips, toe defect repaired, each with its retarget report.
pub fn mocap_go2_clips(robot: &Robot, method: RetargetMethod) -> Result<Vec<(MotionClip, RetargetReport)>> {
    let lib = MotionLibrary::load_dir(&resolve_path(Path::new(MOCAP_GO1_DIR)))?;
    lib.clips()
        .iter()
        .map(|c| {
            let mut c = c.clone();
            repair_go1_toes(&mut c);
            retarget_to_robot(&c, robot, method)
        })
        .collect()
}

/// The shipped mocap clips (`assets/motions/mocap_go1`, CC BY-NC 4.0) retargeted to `robot`
/// by the default method, [`RetargetMethod::FootIk`].
pub fn load_mocap_go2(robot: &Robot) -> Result<MotionLibrary> {
    MotionLibrary::new(mocap_go2_clips(robot, RetargetMethod::FootIk)?.into_iter().map(|(c, _)| c).collect())
}

/// A frame's toes as `[x, y, z]` per foot.
pub fn toes(f: &Frame) -> Vec<[f32; 3]> {
    f.foot_pos.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// The six sparse keypoints of paper video-to-locomotion-amp.md in one frame: a front and a
/// back point on the trunk and one point per foot (the toe, in robot foot order), world frame
/// with the ground at z = 0 and z up, m. `NaN` = missing.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyKeypoints {
    pub front: [f32; 3],
    pub back: [f32; 3],
    pub feet: Vec<[f32; 3]>,
}

impl BodyKeypoints {
    /// Whether every coordinate is finite.
    pub fn is_complete(&self) -> bool {
        self.front.iter().chain(&self.back).chain(self.feet.iter().flatten()).all(|v| v.is_finite())
    }

    /// `a + t·(b − a)`, point by point.
    pub fn lerp(&self, b: &BodyKeypoints, t: f32) -> BodyKeypoints {
        let l = |x: [f32; 3], y: [f32; 3]| [x[0] + t * (y[0] - x[0]), x[1] + t * (y[1] - x[1]), x[2] + t * (y[2] - x[2])];
        BodyKeypoints {
            front: l(self.front, b.front),
            back: l(self.back, b.back),
            feet: self.feet.iter().zip(&b.feet).map(|(x, y)| l(*x, *y)).collect(),
        }
    }
}

/// How keypoints become a robot clip ([`retarget_keypoints`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeypointRetarget {
    /// Where the tracked front point sits on the robot's trunk, base frame, m. The front and
    /// back points must differ along x only (the body axis). Default (0.19, 0, 0).
    pub front_in_base: [f32; 3],
    /// Where the tracked back point sits, base frame, m. Default (−0.19, 0, 0).
    pub back_in_base: [f32; 3],
    /// Scale from the source's size to the robot's; `None`: the robot's standing height of the
    /// front/back midpoint over the source's median midpoint height (the leg-length ratio).
    pub scale: Option<f32>,
    /// Frame rate of the clip written, frames/s (the keypoints are resampled). Default 50.
    pub fps: f32,
}

impl Default for KeypointRetarget {
    fn default() -> Self {
        KeypointRetarget { front_in_base: [0.19, 0.0, 0.0], back_in_base: [-0.19, 0.0, 0.0], scale: None, fps: 50.0 }
    }
}

/// What [`retarget_keypoints`] had to change.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KeypointRetargetReport {
    /// Frames of the clip.
    pub frames: usize,
    /// The scale applied (given or estimated).
    pub scale: f32,
    /// Foot-frames whose toe lay more than 0.1 mm lower than the foot radius above the ground
    /// and were lifted to it (the paper's stand-up clip pushed the knees into the ground).
    pub ground_clamped: usize,
    /// The deepest such penetration, m.
    pub max_penetration: f32,
    /// Leg solves with no solution within reach and joint limits; the leg keeps the previous
    /// frame's angles.
    pub ik_failures: usize,
}

/// The robot's base pose `(position, yaw–pitch rotation)` from a frame's front and back points
/// (roll 0).
fn base_from_keypoints(k: &BodyKeypoints, cfg: &KeypointRetarget) -> (rapier3d::glamx::Vec3, rapier3d::glamx::Quat) {
    use rapier3d::glamx::{Quat, Vec3};
    let (f, b) = (Vec3::from_array(k.front), Vec3::from_array(k.back));
    let d = f - b;
    let yaw = d.y.atan2(d.x);
    let pitch = (-d.z).atan2(d.x.hypot(d.y));
    let q = Quat::from_rotation_z(yaw) * Quat::from_rotation_y(pitch);
    let mid_in_base = 0.5 * (Vec3::from_array(cfg.front_in_base) + Vec3::from_array(cfg.back_in_base));
    (0.5 * (f + b) - q * mid_in_base, q)
}

/// Retargets keypoint frames sampled at `fps` onto `robot`: scale (given or the leg-length
/// ratio), base position from the front/back midpoint, yaw and pitch from the back → front
/// vector (roll 0), toes by the leg IK, toes below the foot radius lifted to it, then
/// `foot_pos` by FK and all velocities by finite differences, resampled to `cfg.fps`. The first
/// frame's planar base position stays where the keypoints put it. Errors on fewer than two
/// frames, a missing coordinate (naming the frame and point: fill gaps first), a foot count
/// other than the robot's, or a robot without leg IK.
pub fn retarget_keypoints(
    frames: &[BodyKeypoints],
    fps: f32,
    robot: &Robot,
    cfg: &KeypointRetarget,
) -> Result<(MotionClip, KeypointRetargetReport)> {
    use rapier3d::glamx::Vec3;
    let op = "retarget_keypoints";
    let nf = robot.feet.len();
    if frames.len() < 2 || !(fps > 0.0) || !(cfg.fps > 0.0) {
        return Err(Error::invalid(
            op,
            format!("needs two frames and positive rates, got {} frames at {fps} → {} fps", frames.len(), cfg.fps),
        ));
    }
    for (i, k) in frames.iter().enumerate() {
        if k.feet.len() != nf {
            return Err(Error::invalid(op, format!("frame {i} has {} feet, the robot {nf}", k.feet.len())));
        }
        if !k.is_complete() {
            let names = ["front", "back"].into_iter().map(String::from).chain((0..nf).map(|l| format!("foot {l}")));
            let pts = [k.front, k.back].into_iter().chain(k.feet.iter().copied());
            let bad = names.zip(pts).find(|(_, p)| !p.iter().all(|v| v.is_finite())).map(|x| x.0).unwrap_or_default();
            return Err(Error::invalid(op, format!("frame {i}: {bad} is missing (fill the gaps before retargeting)")));
        }
    }
    let radius = super::gaits::foot_radius(robot);
    let q0 = robot.default_pose();
    let stand = radius - robot.feet_positions(&q0).iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    let mid_z = stand + 0.5 * (cfg.front_in_base[2] + cfg.back_in_base[2]);
    let scale = match cfg.scale {
        Some(s) => s,
        None => {
            let mut h: Vec<f32> = frames.iter().map(|k| 0.5 * (k.front[2] + k.back[2])).collect();
            let m = super::filter::median(&mut h).unwrap_or(0.0);
            if !(m > 0.0) {
                return Err(Error::invalid(op, format!("the keypoints' median trunk height {m} m is not above the ground")));
            }
            mid_z / m
        }
    };
    let mut report = KeypointRetargetReport { scale, ..Default::default() };
    let duration = (frames.len() - 1) as f64 / fps as f64;
    let n_out = (duration * cfg.fps as f64).floor() as usize + 1;
    let mut prev = q0.clone();
    let mut out = Vec::with_capacity(n_out);
    for i in 0..n_out {
        let x = (i as f64 / cfg.fps as f64 * fps as f64).min((frames.len() - 1) as f64);
        let j = (x.floor() as usize).min(frames.len() - 2);
        let k = frames[j].lerp(&frames[j + 1], (x - j as f64) as f32);
        let s3 = |p: [f32; 3]| Vec3::from_array(p) * scale;
        let scaled = BodyKeypoints {
            front: s3(k.front).to_array(),
            back: s3(k.back).to_array(),
            feet: k.feet.iter().map(|p| s3(*p).to_array()).collect(),
        };
        let (base, rot) = base_from_keypoints(&scaled, cfg);
        let inv = rot.inverse();
        let mut q = prev.clone();
        for (l, toe) in scaled.feet.iter().enumerate() {
            let mut t = Vec3::from_array(*toe);
            if t.z < radius {
                // counted when deeper than 0.1 mm (a planted toe sits at the radius up to rounding)
                if radius - t.z > 1e-4 {
                    report.ground_clamped += 1;
                    report.max_penetration = report.max_penetration.max(radius - t.z);
                }
                t.z = radius;
            }
            match robot.leg_ik(l, (inv * (t - base)).to_array()) {
                Ok(a) => q[3 * l..3 * l + 3].copy_from_slice(&a),
                Err(Error::Unsupported(m)) => return Err(Error::Unsupported(m)),
                Err(_) => report.ik_failures += 1,
            }
        }
        prev = q.clone();
        let nj = q.len();
        out.push(Frame {
            base_pos: base.to_array(),
            base_quat: super::clip::normalize_quat(rot.to_array()).unwrap_or([0.0, 0.0, 0.0, 1.0]),
            joint_pos: q,
            foot_pos: Vec::new(),
            base_lin_vel: [0.0; 3],
            base_ang_vel: [0.0; 3],
            joint_vel: vec![0.0; nj],
            foot_vel: Vec::new(),
        });
    }
    report.frames = out.len();
    let mut clip = MotionClip {
        name: "keypoints".into(),
        frame_duration: 1.0 / cfg.fps as f64,
        weight: 1.0,
        loop_mode: super::clip::LoopMode::Clamp,
        frames: out,
    };
    fill_kinematics(&mut clip, robot, true);
    super::gaits::fill_base_velocities(&mut clip);
    Ok((clip, report))
}

/// The keypoints a clip frame shows (the inverse of [`retarget_keypoints`] at scale 1): the
/// front and back points at `cfg`'s trunk positions and the toes of `foot_pos`, world frame.
pub fn keypoints_of_frame(f: &Frame, cfg: &KeypointRetarget) -> BodyKeypoints {
    use rapier3d::glamx::{Quat, Vec3};
    let (b, q) = (Vec3::from_array(f.base_pos), Quat::from_array(f.base_quat));
    let w = |p: [f32; 3]| (b + q * Vec3::from_array(p)).to_array();
    BodyKeypoints { front: w(cfg.front_in_base), back: w(cfg.back_in_base), feet: f.world_toes() }
}
