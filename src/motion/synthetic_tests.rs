use super::*;
use crate::motion::gaits::{GaitParams, generate};
use crate::motion::video::{VideoInputs, VideoPipeline, recovery_error, synthetic_inputs, video_to_clip, write_dir};
use crate::sim::RobotConfig;

fn go2() -> Robot {
    Robot::load(&RobotConfig::default()).unwrap()
}

/// A 3 s turning trot standing at the Go2's default-pose height.
fn trot(robot: &Robot) -> MotionClip {
    let stand = super::super::gaits::foot_radius(robot)
        - robot.feet_positions(&robot.default_pose()).iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    generate(robot, &GaitParams { yaw_rate: 0.4, duration: 3.0, base_height: stand, ..GaitParams::default() }).unwrap()
}

fn pipeline(robot: &Robot) -> VideoPipeline {
    SyntheticVideo::pipeline(robot)
}

#[test]
fn the_camera_sees_the_robot_and_the_depth_is_the_scene() {
    let robot = go2();
    let clip = trot(&robot);
    let quiet = SyntheticVideo {
        shake_pos: 0.0,
        shake_rot_deg: 0.0,
        depth_noise: 0.0,
        depth_holes: 0.0,
        flying_pixels: 0.0,
        ..SyntheticVideo::default()
    };
    let v = quiet.film(&clip, &robot, &KeypointRetarget::default()).unwrap();
    assert_eq!(v.tracks.num_frames(), 91);
    assert_eq!((v.depth.len(), v.trajectory.poses.len(), v.truth.len()), (91, 91, 91));
    // every keypoint projects inside the image in every frame, near the image centre column
    for (t, (k, pose)) in v.truth.iter().zip(&v.true_poses).enumerate() {
        for p in [k.front, k.back] {
            let px = v.intrinsics.project(super::super::lift::world_to_camera(pose, p)).unwrap();
            assert!(px[0] > 40.0 && px[0] < 280.0 && px[1] > 20.0 && px[1] < 220.0, "frame {t}: {px:?}");
        }
    }
    // a pixel on the trunk's front cap sees the cap's surface: depth = point depth − radius
    let pose = v.true_poses[0];
    let c = super::super::lift::world_to_camera(&pose, v.truth[0].front);
    let px = v.intrinsics.project(c).unwrap();
    let d = v.depth[0].nearest(px[0].round(), px[1].round());
    let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    assert!((d - c[2] * (1.0 - TRUNK_RADIUS / len)).abs() < 0.01, "{d} vs {}", c[2]);
    // the top-left corner sees the ground far away or nothing; the bottom centre the ground
    let g = v.depth[0].at(160, 239);
    assert!(g.is_finite() && g > 0.5 && g < 3.0, "{g}");
    // the same seed gives the same video
    let again = quiet.film(&clip, &robot, &KeypointRetarget::default()).unwrap();
    // (compared as text: missing values are NaN, which never equal themselves)
    assert_eq!(format!("{:?}", again.tracks), format!("{:?}", v.tracks));
    assert_eq!(format!("{:?}", again.depth), format!("{:?}", v.depth));
}

#[test]
fn a_noise_free_video_gives_the_clip_back_within_1_cm() {
    let robot = go2();
    let clip = trot(&robot);
    let clean = SyntheticVideo {
        shake_pos: 0.0,
        shake_rot_deg: 0.0,
        pixel_noise: 0.0,
        dropout: 0.0,
        outliers: 0.0,
        depth_noise: 0.0,
        depth_holes: 0.0,
        flying_pixels: 0.0,
        drift: 0.0,
        pose_noise: 0.0,
        ..SyntheticVideo::default()
    };
    let v = clean.film(&clip, &robot, &KeypointRetarget::default()).unwrap();
    let (out, rep) = video_to_clip(&synthetic_inputs(&v), &robot, &pipeline(&robot)).unwrap();
    let err = recovery_error(&clip, &out, rep.first_frame as f64 / 30.0);
    println!("noise-free recovery: {err:?}, report {rep:?}");
    assert_eq!((rep.below_p_cutoff, rep.retarget.ik_failures), (0, 0), "{rep:?}");
    // measured 0.75 cm / 0.028 rad (the keypoint → clip retargeting alone is within 1 mm,
    // see motion::tests; the rest is the depth of a 5 × 5 window on the spheres, smoothing
    // and the 30 → 50 fps resampling)
    assert!(err.foot_error_cm <= 1.0, "{err:?}");
    assert!(err.joint_rmse <= 0.04 && err.base_error_cm <= 1.0, "{err:?}");
}

#[test]
fn the_goal_noise_level_is_recovered_within_2_cm_and_0_08_rad() {
    // the noise level: 1 px track noise, 10 % dropouts, 2 % depth noise (with hand
    // shake, flying pixels, outliers and drift at their defaults), through the files on disk;
    // the goal's bounds. Measured 1.75 cm and 0.057 rad on this clip with foot locking and
    // the wider trunk window (2.00 cm and 0.062 rad without them; docs/results.md)
    let robot = go2();
    let clip = trot(&robot);
    let v = SyntheticVideo::default().film(&clip, &robot, &KeypointRetarget::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("legged_rl_synthetic_{}", std::process::id()));
    write_dir(&v, &dir).unwrap();
    let inputs = VideoInputs::read_dir(&dir).unwrap();
    let (out, rep) = video_to_clip(&inputs, &robot, &pipeline(&robot)).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = recovery_error(&clip, &out, rep.first_frame as f64 / 30.0);
    println!("goal-noise recovery: {err:?}, report {rep:?}");
    assert!(rep.below_p_cutoff > 0 && rep.clean.filled > 0, "the noise must exercise the cutoff and the gap filling: {rep:?}");
    assert!(err.foot_error_cm <= 2.0, "{err:?}");
    assert!(err.joint_rmse <= 0.08, "{err:?}");
    // frames at either end that lack a keypoint (dropped, or occluded by the body) have
    // nothing to fill them from and are trimmed
    assert!(out.frames.len() as f64 >= 0.75 * clip.frames.len() as f64, "{} of {} frames", out.frames.len(), clip.frames.len());
}
