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
