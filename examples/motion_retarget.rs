//! Measures the two ways of retargeting the shipped Go1 mocap clips onto the Go2: toe error
//! against the clips' (repaired) toe positions, IK failures, joints at a limit.
//!
//! `cargo run --release --example motion_retarget`

use legged_rl::Result;
use legged_rl::motion::retarget::{self, RetargetMethod, mocap_go2_clips};
use legged_rl::motion::{MotionLibrary, retarget_to_robot};
use legged_rl::sim::robot::resolve_path;
use legged_rl::sim::{Robot, RobotConfig};

fn main() -> Result<()> {
    let robot = Robot::load(&RobotConfig::default())?;
    let raw = MotionLibrary::load_dir(&resolve_path(std::path::Path::new(retarget::MOCAP_GO1_DIR)))?;
    let mut repaired = 0;
    let (mut raw_sum, mut raw_max, mut raw_n) = (0.0, 0.0f64, 0);
    for c in raw.clips() {
        let (_, rep) = retarget_to_robot(c, &robot, RetargetMethod::JointAngles)?;
        raw_sum += rep.foot_err_mean_mm * rep.frames as f64;
        raw_max = raw_max.max(rep.foot_err_max_mm);
        raw_n += rep.frames;
        repaired += retarget::repair_go1_toes(&mut c.clone()) as usize;
    }
    println!("{} clips, {raw_n} frames; toe defect detected and repaired in {repaired}", raw.clips().len());
    println!("joint angles vs the files' unrepaired toes: mean {:.1} mm, max {:.1} mm", raw_sum / raw_n as f64, raw_max);
    println!("{:<12} {:>6} | {:>22} | {:>34}", "clip", "frames", "JointAngles mean/max mm", "FootIk mean/max mm, fails, at limit");
    let ja = mocap_go2_clips(&robot, RetargetMethod::JointAngles)?;
    let ik = mocap_go2_clips(&robot, RetargetMethod::FootIk)?;
    let mut tot = [[0.0f64; 2]; 2];
    let (mut fails, mut limits, mut n) = (0, 0, 0);
    for ((c, a), (_, b)) in ja.iter().zip(&ik) {
        println!(
            "{:<12} {:>6} | {:>10.2} / {:>9.2} | {:>10.4} / {:>7.4}, {:>4}, {:>4}",
            c.name, a.frames, a.foot_err_mean_mm, a.foot_err_max_mm, b.foot_err_mean_mm, b.foot_err_max_mm, b.ik_failures, b.at_limit
        );
        for (k, r) in [a, b].iter().enumerate() {
            tot[k][0] += r.foot_err_mean_mm * r.frames as f64;
            tot[k][1] = tot[k][1].max(r.foot_err_max_mm);
        }
        fails += b.ik_failures;
        limits += b.at_limit;
        n += a.frames;
    }
    let (mut dq_sum, mut dq_max, mut dq_n) = (0.0f64, 0.0f64, 0usize);
    for ((a, _), (b, _)) in ja.iter().zip(&ik) {
        for (fa, fb) in a.frames.iter().zip(&b.frames) {
            for (x, y) in fa.joint_pos.iter().zip(&fb.joint_pos) {
                let d = (x - y).abs() as f64;
                dq_sum += d;
                dq_max = dq_max.max(d);
                dq_n += 1;
            }
        }
    }
    println!("FootIk joint angles vs the files' joint angles: mean |dq| {:.4} rad, max {:.4} rad", dq_sum / dq_n as f64, dq_max);
    let jl: usize = ja.iter().map(|(_, r)| r.at_limit).sum();
    println!(
        "all          {n:>6} | {:>10.2} / {:>9.2} | {:>10.4} / {:>7.4}, {fails:>4}, {limits:>4}   (JointAngles at limit: {jl})",
        tot[0][0] / n as f64,
        tot[0][1],
        tot[1][0] / n as f64,
        tot[1][1]
    );
    Ok(())
}
