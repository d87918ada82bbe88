use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::Error;
use crate::sim::{Robot, RobotConfig};

fn go2() -> Robot {
    Robot::load(&RobotConfig::default()).unwrap()
}

fn toy_frame(k: f32) -> Frame {
    Frame {
        base_pos: [0.1 * k, 0.02 * k, 0.3],
        base_quat: normalize(&[0.0, 0.05 * k, 0.1 * k, 1.0]),
        joint_pos: (0..12).map(|j| 0.1 * j as f32 + 0.01 * k).collect(),
        foot_pos: (0..12).map(|j| -0.2 + 0.03 * j as f32 + 0.001 * k).collect(),
        base_lin_vel: [0.5, 0.1 * k, 0.0],
        base_ang_vel: [0.1, -0.2, 0.3 * k],
        joint_vel: (0..12).map(|j| j as f32 - k).collect(),
        foot_vel: (0..12).map(|j| 0.5 * j as f32 * k).collect(),
    }
}

fn normalize(q: &[f32; 4]) -> [f32; 4] {
    clip::normalize_quat(*q).unwrap()
}

fn toy_clip(n: usize) -> MotionClip {
    MotionClip {
        name: "toy".into(),
        frame_duration: 0.02,
        weight: 1.5,
        loop_mode: LoopMode::Wrap,
        frames: (0..n).map(|i| toy_frame(i as f32)).collect(),
    }
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn amp_obs_layout() {
    assert_eq!(amp_obs_dim(12, 4), 43);
    let f = toy_frame(2.0);
    let o = f.amp_obs();
    assert_eq!(o.len(), 43);
    assert_eq!(&o[..12], &f.joint_pos[..]);
    assert_eq!(&o[12..24], &f.foot_pos[..]);
    assert_eq!(&o[24..27], &f.base_lin_vel);
    assert_eq!(&o[27..30], &f.base_ang_vel);
    assert_eq!(&o[30..42], &f.joint_vel[..]);
    assert_eq!(o[42], f.base_pos[2]);
}

#[test]
fn json_round_trip() {
    let c = toy_clip(5);
    let text = c.to_amp_json();
    let back = MotionClip::from_amp_json_str(&text, Path::new("toy.txt")).unwrap();
    assert_eq!(back.frames.len(), 5);
    assert_eq!(back.loop_mode, LoopMode::Wrap);
    assert!((back.frame_duration - 0.02).abs() < 1e-12 && (back.weight - 1.5).abs() < 1e-12);
    for (a, b) in c.frames.iter().zip(&back.frames) {
        assert!(max_diff(&a.to_row(), &b.to_row()) < 1e-5);
    }
    let dir = std::env::temp_dir().join(format!("legged_rl_motion_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("toy.json");
    c.write_amp_json(&p).unwrap();
    let again = MotionClip::read_amp_json(&p).unwrap();
    assert_eq!(again.name, "toy");
    assert!(max_diff(&again.frames[4].to_row(), &c.frames[4].to_row()) < 1e-5);
    std::fs::remove_dir_all(&dir).ok();
}

fn format_err(text: &str) -> (String, String) {
    match MotionClip::from_amp_json_str(text, Path::new("bad/clip.txt")) {
        Err(e @ Error::Format { .. }) => {
            let Error::Format { ref location, .. } = e else { unreachable!() };
            let msg = e.to_string();
            assert!(msg.contains("bad/clip.txt"), "{msg}");
            (location.clone(), msg)
        }
        other => panic!("expected a format error, got {other:?}"),
    }
}

fn file_with(frames: &str) -> String {
    file_fd(frames, "0.02")
}

fn file_fd(frames: &str, fd: &str) -> String {
    format!("{{\"LoopMode\": \"Wrap\", \"FrameDuration\": {fd}, \"MotionWeight\": 1, \"Frames\": {frames}}}")
}

fn row(f: &Frame) -> String {
    format!("{:?}", f.to_row())
}

#[test]
fn malformed_files_name_file_frame_and_column() {
    let good = |i: f32| row(&toy_frame(i));
    // not JSON
    let (loc, _) = format_err("{\"Frames\": [1, 2");
    assert!(loc.starts_with("line 1"), "{loc}");
    // wrong frame width
    let short = format!("{:?}", &toy_frame(1.0).to_row()[..60]);
    let (loc, msg) = format_err(&file_with(&format!("[{}, {short}]", good(0.0))));
    assert_eq!(loc, "frame 1");
    assert!(msg.contains("60 values"), "{msg}");
    let (loc, _) = format_err(&file_with("[[1, 2, 3], [1, 2, 3]]"));
    assert_eq!(loc, "frame 0");
    // non-finite (overflows f32) and non-number values
    let mut r = toy_frame(1.0).to_row().iter().map(|v| v.to_string()).collect::<Vec<_>>();
    r[7] = "1e300".into();
    let (loc, _) = format_err(&file_with(&format!("[{}, [{}]]", good(0.0), r.join(","))));
    assert_eq!(loc, "frame 1, column 7 (joint position, FR hip)");
    r[7] = "\"x\"".into();
    let (loc, _) = format_err(&file_with(&format!("[{}, [{}]]", good(0.0), r.join(","))));
    assert_eq!(loc, "frame 1, column 7 (joint position, FR hip)");
    // zero quaternion
    let mut z = toy_frame(2.0);
    z.base_quat = [0.0; 4];
    let (loc, _) = format_err(&file_with(&format!("[{}, {}, {}]", good(0.0), good(1.0), row(&z))));
    assert!(loc.starts_with("frame 2, columns 3-6 (root quaternion x"), "{loc}");
    // missing keys
    let (loc, _) = format_err(&format!("{{\"FrameDuration\": 0.02, \"Frames2\": [{}, {}]}}", good(0.0), good(1.0)));
    assert_eq!(loc, "key `Frames`");
    let (loc, _) = format_err(&format!("{{\"Frames\": [{}, {}]}}", good(0.0), good(1.0)));
    assert_eq!(loc, "key `FrameDuration`");
    // fewer than two frames
    let (loc, msg) = format_err(&file_with(&format!("[{}]", good(0.0))));
    assert_eq!(loc, "key `Frames`");
    assert!(msg.contains("at least two"), "{msg}");
    // FrameDuration ≤ 0, weight ≤ 0, bad loop mode
    let two = format!("[{}, {}]", good(0.0), good(1.0));
    let (loc, _) = format_err(&file_fd(&two, "-0.5"));
    assert_eq!(loc, "key `FrameDuration`");
    let (loc, _) = format_err(&file_with(&two).replace("\"MotionWeight\": 1", "\"MotionWeight\": 0"));
    assert_eq!(loc, "key `MotionWeight`");
    let (loc, _) = format_err(&file_with(&two).replace("Wrap", "Loop"));
    assert_eq!(loc, "key `LoopMode`");
    // not an object
    let (loc, _) = format_err("[1, 2]");
    assert_eq!(loc, "top level");
}

/// A random JSON value: objects with the file's keys, arrays, numbers (incl. huge), strings.
fn random_json(rng: &mut ChaCha8Rng, depth: usize) -> String {
    let pick = rng.random_range(0..if depth > 3 { 4 } else { 7 });
    match pick {
        0 => format!("{}", rng.random::<f64>() * 10f64.powi(rng.random_range(-3..310))),
        1 => ["true", "null", "\"Wrap\"", "\"Clamp\"", "-0", "1e-400"][rng.random_range(0..6)].into(),
        2 => format!("{}", rng.random_range(-3i64..100)),
        3 => "\"s\"".into(),
        4 | 5 => {
            // top-level object → `Frames` list (few rows) → rows (up to 70 values, 61 is valid)
            let n = rng.random_range(0..[8, 6, 70][depth.min(2)]);
            let items: Vec<String> = (0..n).map(|_| random_json(rng, depth + 1)).collect();
            format!("[{}]", items.join(","))
        }
        _ => {
            let keys = ["LoopMode", "FrameDuration", "MotionWeight", "Frames", "Other"];
            let n = rng.random_range(0..6);
            let items: Vec<String> =
                (0..n).map(|_| format!("\"{}\": {}", keys[rng.random_range(0..5)], random_json(rng, depth + 1))).collect();
            format!("{{{}}}", items.join(","))
        }
    }
}

#[test]
fn random_input_never_panics() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let p = Path::new("fuzz.txt");
    let good = toy_clip(3).to_amp_json();
    for i in 0..1000 {
        // random bytes, random JSON, and a valid file with bytes mutated
        let bytes: Vec<u8> = (0..rng.random_range(0..200)).map(|_| rng.random()).collect();
        let _ = MotionClip::from_amp_json_str(&String::from_utf8_lossy(&bytes), p);
        let _ = MotionClip::from_amp_json_str(&random_json(&mut rng, 0), p);
        let mut m = good.clone().into_bytes();
        for _ in 0..1 + i % 4 {
            let k = rng.random_range(0..m.len());
            m[k] = b"0123456789-.e,[]{}\" "[rng.random_range(0..20)];
        }
        if let Ok(c) = MotionClip::from_amp_json_str(&String::from_utf8_lossy(&m), p) {
            c.validate().unwrap();
            let _ = c.frame_at(rng.random::<f64>() * 10.0 - 5.0);
        }
    }
}

#[test]
fn interpolation_at_boundaries_and_midpoint_slerp() {
    let mut c = toy_clip(4);
    for (i, f) in c.frames.iter().enumerate() {
        assert!(max_diff(&c.frame_at(i as f64 * c.frame_duration).to_row(), &f.to_row()) < 1e-5);
    }
    let m = c.frame_at(0.5 * c.frame_duration);
    let q = m.base_quat;
    assert!((q.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-5);
    let dot = |a: [f32; 4], b: [f32; 4]| (0..4).map(|i| a[i] * b[i]).sum::<f32>().abs().min(1.0).acos();
    let (a0, a1) = (dot(q, c.frames[0].base_quat), dot(q, c.frames[1].base_quat));
    assert!((a0 - a1).abs() < 1e-4 && a0 > 1e-3, "{a0} {a1}");
    assert!((m.joint_pos[3] - 0.5 * (c.frames[0].joint_pos[3] + c.frames[1].joint_pos[3])).abs() < 1e-6);
    // wrap and clamp past the end
    let d = c.duration();
    assert!((d - 0.06).abs() < 1e-12);
    assert!(max_diff(&c.frame_at(d + 0.5 * c.frame_duration).to_row(), &m.to_row()) < 1e-5);
    c.loop_mode = LoopMode::Clamp;
    assert!(max_diff(&c.frame_at(d + 1.0).to_row(), &c.frames[3].to_row()) < 1e-6);
    assert!(max_diff(&c.frame_at(-1.0).to_row(), &c.frames[0].to_row()) < 1e-6);
}

#[test]
fn mirror_twice_is_identity_and_trot_swaps_sides() {
    let c = toy_clip(3);
    let mm = c.mirrored().mirrored();
    assert_eq!(mm.name, c.name);
    for (a, b) in c.frames.iter().zip(&mm.frames) {
        assert!(max_diff(&a.to_row(), &b.to_row()) < 1e-7);
    }
    let robot = go2();
    let trot = generate(&robot, &GaitParams::default()).unwrap();
    let m = trot.mirrored();
    for (a, b) in trot.frames.iter().zip(&m.frames) {
        // FR ↔ FL: hip negated, thigh and calf equal
        assert!((b.joint_pos[0] + a.joint_pos[3]).abs() < 1e-6 && (b.joint_pos[1] - a.joint_pos[4]).abs() < 1e-6);
        assert!((b.joint_pos[5] - a.joint_pos[2]).abs() < 1e-6 && (b.joint_pos[10] - a.joint_pos[7]).abs() < 1e-6);
        // the mirrored toes are the FK of the mirrored joints (Go2 is left–right symmetric)
        assert!(max_diff(&robot.feet_positions(&b.joint_pos).concat(), &b.foot_pos) < 1e-3);
    }
}

fn world_feet(f: &Frame) -> Vec<[f32; 3]> {
    f.world_toes()
}

/// FK of the joints equals the toes within 1 mm; feet on the ground do not slip; base
/// velocity matches the base motion.
fn check_consistent(robot: &Robot, c: &MotionClip, slip_mm: f32) {
    c.validate().unwrap();
    let r = gaits::foot_radius(robot);
    let mut worst = 0.0f32;
    for (i, f) in c.frames.iter().enumerate() {
        let fk = robot.feet_positions(&f.joint_pos).concat();
        assert!(max_diff(&fk, &f.foot_pos) < 1e-3, "{} frame {i}", c.name);
        if i + 1 < c.frames.len() {
            let (a, b) = (world_feet(f), world_feet(&c.frames[i + 1]));
            for l in 0..a.len() {
                if a[l][2] < r + 1e-5 && b[l][2] < r + 1e-5 {
                    worst = worst.max((a[l][0] - b[l][0]).hypot(a[l][1] - b[l][1]));
                }
            }
        }
    }
    assert!(worst * 1000.0 < slip_mm, "{}: stance slip {} mm", c.name, worst * 1000.0);
    println!("{:<12} {:>4} frames, stance slip max {:.4} mm/frame", c.name, c.frames.len(), worst * 1000.0);
}

#[test]
fn generated_gaits_are_consistent() {
    let robot = go2();
    let lib = manual_library(&robot).unwrap();
    assert_eq!(lib.clips().len(), 9);
    for c in lib.clips() {
        check_consistent(&robot, c, 1.0);
    }
    // base velocity: forward speed, yaw rate
    let t = &lib.clips()[1];
    let mid = &t.frames[t.frames.len() / 2];
    assert!((mid.base_lin_vel[0] - 0.6).abs() < 1e-3 && mid.base_lin_vel[1].abs() < 1e-3);
    let turn = lib.clips().iter().find(|c| c.name == "turn_left").unwrap();
    let mid = &turn.frames[turn.frames.len() / 2];
    assert!((mid.base_ang_vel[2] - 0.6).abs() < 1e-3 && (mid.base_lin_vel[0] - 0.3).abs() < 2e-3, "{mid:?}");
    // the trot swings diagonal pairs: FR with RL
    let swing = |f: &Frame, l: usize| world_feet(f)[l][2] > gaits::foot_radius(&robot) + 0.02;
    for f in &lib.clips()[0].frames {
        assert_eq!(swing(f, 0), swing(f, 3));
        assert!(!(swing(f, 0) && swing(f, 1)));
    }
    // the written file reads back
    let back = MotionClip::from_amp_json_str(&lib.clips()[0].to_amp_json(), Path::new("trot.json")).unwrap();
    assert!(max_diff(&back.frames[7].to_row(), &lib.clips()[0].frames[7].to_row()) < 1e-5);
}

#[test]
fn keyframe_clips_reach_their_goals() {
    let robot = go2();
    for (s, top) in [(Scenario::Stairs, 0.30), (Scenario::Box, 0.20)] {
        let c = keyframe_clip(&robot, s).unwrap();
        check_consistent(&robot, &c, 1.0);
        let last = world_feet(c.frames.last().unwrap());
        let r = gaits::foot_radius(&robot);
        assert!(last.iter().all(|p| (p[2] - r - top).abs() < 1e-4), "{s:?}: {last:?}");
    }
    let c = keyframe_clip(&robot, Scenario::StandUp).unwrap();
    check_consistent(&robot, &c, 1.0);
    let held = c.frames.iter().filter(|f| world_feet(f)[..2].iter().all(|p| p[2] >= 0.3)).count();
    assert!(held as f64 * c.frame_duration >= 2.0, "front feet up for {held} frames");
}

#[test]
fn shipped_mocap_loads_and_retargets() {
    let robot = go2();
    let lib = MotionLibrary::load_dir(&crate::sim::robot::resolve_path(Path::new(retarget::MOCAP_GO1_DIR))).unwrap();
    assert_eq!(lib.clips().len(), 13);
    let mut repaired = lib.clips()[0].clone();
    assert!(retarget::repair_go1_toes(&mut repaired));
    assert!(!retarget::repair_go1_toes(&mut repaired.clone()), "repair is applied once");
    for m in [RetargetMethod::JointAngles, RetargetMethod::FootIk] {
        for (c, rep) in retarget::mocap_go2_clips(&robot, m).unwrap() {
            c.validate().unwrap();
            assert!(rep.foot_err_mean_mm.is_finite() && rep.foot_err_max_mm < 60.0, "{m:?} {}: {rep:?}", c.name);
            for f in &c.frames {
                assert!(max_diff(&robot.feet_positions(&f.joint_pos).concat(), &f.foot_pos) < 1e-3);
            }
        }
    }
    let go2lib = load_mocap_go2(&robot).unwrap();
    assert_eq!(go2lib.amp_obs_dim(), 43);
}

#[test]
fn amp_pairs_are_consistent_and_deterministic() {
    let robot = go2();
    let mut a = toy_clip(20);
    a.weight = 1.0;
    let mut b = generate(&robot, &GaitParams { duration: 1.0, ..GaitParams::default() }).unwrap();
    b.weight = 3.0;
    let lib = MotionLibrary::new(vec![a, b]).unwrap();
    let d = lib.amp_obs_dim();
    let dt = 0.02;
    let mut out = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    lib.sample_amp_pairs(64, dt, &mut rng, &mut out);
    assert_eq!(out.len(), 64 * 2 * d);
    // replay the same draws: s and s' are the frames at t and t + dt
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for r in out.chunks_exact(2 * d) {
        let u: f64 = rng.random();
        let c = if u < 0.25 { 0 } else { 1 };
        let clip = &lib.clips()[c];
        let t = rng.random::<f64>() * (clip.duration() - dt);
        assert!(max_diff(&r[..d], &clip.frame_at(t).amp_obs()) < 1e-6);
        assert!(max_diff(&r[d..], &clip.frame_at(t + dt).amp_obs()) < 1e-6);
        assert!(t + dt <= clip.duration() + 1e-9);
    }
    let mut again = Vec::new();
    lib.sample_amp_pairs(64, dt, &mut ChaCha8Rng::seed_from_u64(3), &mut again);
    assert_eq!(out, again);
    // weights: clip 1 drawn ≈ 3/4 of the time
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n1 = (0..4000).filter(|_| lib.sample_time(&mut rng).0 == 1).count();
    assert!((n1 as f64 / 4000.0 - 0.75).abs() < 0.03, "{n1}");
    let f = lib.sample_frame(&mut rng);
    assert_eq!(f.joint_pos.len(), 12);
    // nearest pose of a frame of the library is 0
    assert!(lib.nearest_pose_distance(&lib.clips()[1].frames[5].joint_pos) < 1e-7);
    assert!(lib.nearest_pose_distance(&[9.0; 12]) > 1.0);
}

#[test]
fn library_rejects_bad_clips() {
    fn shareable<T: Clone + Send + Sync>() {}
    shareable::<MotionLibrary>();
    assert!(MotionLibrary::new(vec![]).is_err());
    let mut z = toy_clip(3);
    z.weight = 0.0;
    assert!(MotionLibrary::new(vec![toy_clip(3), z]).is_err());
    let mut short = toy_clip(3);
    for f in short.frames.iter_mut() {
        f.joint_pos.pop();
        f.joint_vel.pop();
    }
    assert!(MotionLibrary::new(vec![toy_clip(3), short]).is_err());
    assert!(MotionLibrary::new(vec![toy_clip(1)]).is_err());
    let lib = MotionLibrary::new(vec![toy_clip(3)]).unwrap().with_mirrored();
    assert_eq!(lib.clips().len(), 2);
    assert_eq!(lib.clips()[1].name, "toy_mirror");
}

#[test]
fn keypoints_of_a_clip_retarget_back_to_the_clip() {
    // a turning trot → its six keypoints → the retargeted clip: toes, base and joints come back
    // (the goal at zero noise: ≤ 5 mm); once at the clip's 50 fps, once from 30 fps
    // keypoints (a camera's rate) resampled to 50 fps
    let robot = go2();
    // the clip stands at the robot's default-pose height, so the estimated scale must be 1
    let stand = gaits::foot_radius(&robot) - robot.feet_positions(&robot.default_pose()).iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    let p = GaitParams { yaw_rate: 0.5, duration: 2.0, base_height: stand, ..GaitParams::default() };
    let clip = generate(&robot, &p).unwrap();
    let cfg = retarget::KeypointRetarget::default();
    for (fps, scale, tol_m) in [(50.0, Some(1.0), 0.001), (50.0, None, 0.005), (30.0, Some(1.0), 0.01)] {
        let n = (2.0 * fps) as usize;
        let kps: Vec<retarget::BodyKeypoints> =
            (0..n).map(|i| retarget::keypoints_of_frame(&clip.frame_at(i as f64 / fps as f64), &cfg)).collect();
        let (out, rep) = retarget::retarget_keypoints(&kps, fps, &robot, &retarget::KeypointRetarget { scale, ..cfg.clone() }).unwrap();
        assert!((rep.scale - 1.0).abs() < 0.01, "{rep:?}");
        assert_eq!((rep.ik_failures, rep.ground_clamped), (0, 0), "{rep:?}");
        assert_eq!(out.frames.len(), ((n - 1) as f64 / fps as f64 * 50.0).floor() as usize + 1);
        let (mut foot_err, mut joint_se, mut count) = (0.0f32, 0.0f32, 0);
        for (i, f) in out.frames.iter().enumerate() {
            let want = clip.frame_at(i as f64 / 50.0);
            for (x, y) in world_feet(f).iter().zip(&world_feet(&want)) {
                foot_err = foot_err.max((0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f32>().sqrt());
            }
            joint_se += f.joint_pos.iter().zip(&want.joint_pos).map(|(x, y)| (x - y).powi(2)).sum::<f32>();
            count += f.joint_pos.len();
        }
        let rmse = (joint_se / count as f32).sqrt();
        assert!(foot_err <= tol_m, "{fps} fps, scale {scale:?}: worst toe error {foot_err} m");
        assert!(rmse < 10.0 * tol_m, "{fps} fps, scale {scale:?}: joint RMSE {rmse} rad");
        out.validate().unwrap();
    }
}

#[test]
fn keypoint_retargeting_clamps_toes_under_the_ground_and_names_missing_points() {
    let robot = go2();
    let clip = generate(&robot, &GaitParams::default()).unwrap();
    let cfg = retarget::KeypointRetarget { scale: Some(1.0), ..Default::default() };
    let mut kps: Vec<retarget::BodyKeypoints> = clip.frames.iter().map(|f| retarget::keypoints_of_frame(f, &cfg)).collect();
    kps[10].feet[2][2] = -0.03;
    let (out, rep) = retarget::retarget_keypoints(&kps, 50.0, &robot, &cfg).unwrap();
    assert_eq!(rep.ground_clamped, 1, "{rep:?}");
    let r = gaits::foot_radius(&robot);
    assert!((rep.max_penetration - (r + 0.03)).abs() < 1e-4, "{rep:?}");
    assert!(world_feet(&out.frames[10])[2][2] >= r - 1e-4);
    kps[4].feet[1][0] = f32::NAN;
    let e = retarget::retarget_keypoints(&kps, 50.0, &robot, &cfg).unwrap_err().to_string();
    assert!(e.contains("frame 4: foot 1 is missing"), "{e}");
}
