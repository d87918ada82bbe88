//! Tests of the sim layer that need a whole world or the Go2 model (unit tests of single
//! functions live beside the code).

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

fn go2() -> Robot {
    Robot::load(&RobotConfig::default()).expect("Go2 URDF loads")
}

fn standing_sim(cfg: SimConfig) -> QuadrupedSim {
    QuadrupedSim::new(cfg, 0).expect("sim builds")
}

/// 30 s simulated standing: height within 2 cm of its 2 s value, no flip, no joint creep
/// (|q(t) − q(5 s)| < 0.05 rad over 5–30 s, after the PD's settling oscillation), and the feet
/// carry the robot's weight.
#[test]
#[cfg_attr(debug_assertions, ignore = "30 s of physics: run with --release")]
fn stand_test_holds_default_pose_30s() {
    stand_30s(SimConfig::default(), "go2.urdf");
}

/// The 30 s stand test of [`stand_test_holds_default_pose_30s`] on any robot, `label` naming
/// it in the printed figures.
pub(super) fn stand_30s(cfg: SimConfig, label: &str) {
    let mut sim = standing_sim(cfg);
    let q0 = sim.default_pose();
    let (mut z2, mut q5) = (0.0, q0.clone());
    let (mut dz, mut creep, mut min_up): (f32, f32, f32) = (0.0, 0.0, 1.0);
    for k in 1..=1500 {
        assert_eq!(sim.step(&q0), &SimStatus::Ok, "step {k}");
        let b = sim.base_state();
        if k == 100 {
            z2 = b.position.z;
        }
        if k == 250 {
            q5 = sim.joint_pos().to_vec();
        }
        if k >= 100 {
            dz = dz.max((b.position.z - z2).abs());
            min_up = min_up.min((b.orientation * Vec3::Z).z);
        }
        if k >= 250 {
            for i in 0..sim.num_joints() {
                creep = creep.max((sim.joint_pos()[i] - q5[i]).abs());
            }
        }
    }
    println!(
        "stand {label}: mass {:.3} kg, z(2 s) {z2:.4} m, max |Δz| {:.2} mm, min up_z {min_up:.5}, joint creep {creep:.4} rad",
        sim.total_mass(),
        dz * 1e3
    );
    assert!(dz < 0.02, "height drift {dz} m");
    assert!(min_up > 0.95, "tilted/flipped: up_z {min_up}");
    assert!(creep < 0.05, "joint creep {creep} rad");
    assert!(z2 > 0.2, "collapsed: z {z2}");
    let weight = sim.total_mass() * 9.81;
    let f: f32 = sim.foot_forces().iter().sum();
    println!("stand {label}: feet carry {f:.1} N of {weight:.1} N weight");
    assert!((f - weight).abs() < 0.05 * weight, "foot forces {f} N vs weight {weight} N");
    assert_eq!(sim.foot_contacts(), vec![true; sim.num_feet()]);
    assert!(!sim.base_contact() && !sim.leg_contact());
}

#[test]
fn fk_matches_hand_computation() {
    let robot = go2();
    // All-zero pose: legs straight down; foot = hip + thigh offset + 2 × 0.213 down.
    let feet = robot.feet_positions(&[0.0; 12]);
    let expect = [[0.1934, -0.142, -0.426], [0.1934, 0.142, -0.426], [-0.1934, -0.142, -0.426], [-0.1934, 0.142, -0.426]];
    for (f, e) in feet.iter().zip(expect) {
        for k in 0..3 {
            assert!((f[k] - e[k]).abs() < 1e-5, "zero pose: {f:?} vs {e:?}");
        }
    }
    // Default pose, FR = (−0.1, 0.8, −1.5), worked by hand:
    //  calf:  Ry(−1.5)·(0,0,−0.213) = (0.212466, 0, −0.015067); + knee (0,0,−0.213)
    //  thigh: Ry(0.8)·(0.212466, 0, −0.228067) = (−0.015579, 0, −0.311311); + (0, −0.0955, 0)
    //  hip:   Rx(−0.1)·(−0.015579, −0.0955, −0.311311) = (−0.015579, −0.126102, −0.300222)
    //  base:  + (0.1934, −0.0465, 0) = (0.177821, −0.172602, −0.300222)
    let q = robot.default_pose();
    let feet = robot.feet_positions(&q);
    let fr = [0.177821, -0.172602, -0.300222];
    for k in 0..3 {
        assert!((feet[0][k] - fr[k]).abs() < 1e-5, "FR default: {:?} vs {fr:?}", feet[0]);
    }
    // FL mirrors FR in y.
    assert!((feet[1][0] - fr[0]).abs() < 1e-5 && (feet[1][1] + fr[1]).abs() < 1e-5 && (feet[1][2] - fr[2]).abs() < 1e-5);
    // Rear legs (thigh 1.0): x mirrored around the rear hip.
    assert!(feet[2][0] < -0.19 && feet[2][2] > -0.32);
}

#[test]
fn ik_round_trip_over_workspace_grid() {
    let robot = go2();
    let mut n = 0;
    for leg in 0..4 {
        let q0 = &robot.default_pose()[3 * leg..3 * leg + 3];
        let p0 = robot.feet_positions(&robot.default_pose())[leg];
        for dx in [-0.05f32, -0.025, 0.0, 0.025, 0.05] {
            for dy in [-0.05f32, 0.0, 0.05] {
                for dz in [-0.03f32, -0.015, 0.0, 0.04, 0.08] {
                    let target = [p0[0] + dx, p0[1] + dy, p0[2] + dz];
                    let q = robot.leg_ik(leg, target).unwrap_or_else(|e| panic!("leg {leg} {target:?}: {e}"));
                    let mut full = robot.default_pose();
                    full[3 * leg..3 * leg + 3].copy_from_slice(&q);
                    let p = robot.feet_positions(&full)[leg];
                    let err = ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2)).sqrt();
                    assert!(err < 1e-3, "leg {leg}: FK(IK({target:?})) = {p:?}, error {err}");
                    n += 1;
                }
            }
        }
        // The default pose itself comes back.
        let q = robot.leg_ik(leg, p0).expect("default foot reachable");
        for k in 0..3 {
            assert!((q[k] - q0[k]).abs() < 1e-4, "leg {leg}: {q:?} vs {q0:?}");
        }
    }
    assert_eq!(n, 4 * 75);
    // Workspace grid generated in joint space (so every target is reachable within the limits):
    // 3 hip × 5 thigh × 4 calf angles per leg.
    for leg in 0..4 {
        for hip in [-0.6f32, 0.0, 0.6] {
            for thigh in [-0.4f32, 0.3, 1.0, 1.8, 2.5] {
                for calf in [-2.6f32, -2.0, -1.4, -0.9] {
                    let mut full = robot.default_pose();
                    full[3 * leg..3 * leg + 3].copy_from_slice(&[hip, thigh, calf]);
                    let target = robot.feet_positions(&full)[leg];
                    let q = robot.leg_ik(leg, target).unwrap_or_else(|e| panic!("{e}"));
                    full[3 * leg..3 * leg + 3].copy_from_slice(&q);
                    let p = robot.feet_positions(&full)[leg];
                    let err = ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2)).sqrt();
                    assert!(err < 1e-3, "leg {leg} q ({hip}, {thigh}, {calf}): error {err} m");
                    for k in 0..3 {
                        let lim = robot.joints[3 * leg + k].limits;
                        assert!(q[k] >= lim[0] - 1e-5 && q[k] <= lim[1] + 1e-5, "IK left the limits: {q:?}");
                    }
                }
            }
        }
    }
    // Reachable by length but past the knee limit (calf ≤ −0.838 rad): refused, not bent backwards.
    let e = robot.leg_ik(0, [0.0778, -0.2226, -0.3502]).unwrap_err().to_string();
    assert!(e.contains("joint limits"), "{e}");
    // Out of reach: a clear error naming the leg.
    let e = robot.leg_ik(0, [0.19, -0.14, -0.6]).unwrap_err().to_string();
    assert!(e.contains("FR_foot") && e.contains("outside"), "{e}");
}

#[test]
fn applied_torques_respect_limits_under_random_targets() {
    let mut sim = standing_sim(SimConfig::default());
    let limits: Vec<f32> = sim.robot().joints.iter().map(|j| j.torque_limit).collect();
    assert_eq!(&limits[..3], &[23.7, 23.7, 45.4]);
    let q0 = sim.default_pose();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut saturated = 0;
    for _ in 0..200 {
        let mut t = q0.clone();
        for v in t.iter_mut() {
            *v += rng.random_range(-1.5f32..1.5);
        }
        assert_eq!(sim.step(&t), &SimStatus::Ok);
        assert_eq!(sim.substep_torques().len(), 4);
        for tau in sim.substep_torques() {
            for i in 0..12 {
                assert!(tau[i].abs() <= limits[i] + 1e-4, "joint {i}: {} > {}", tau[i], limits[i]);
                saturated += (tau[i].abs() > limits[i] - 1e-3) as usize;
            }
        }
    }
    assert!(saturated > 0, "random ±1.5 rad targets should saturate some motor");
}

#[test]
fn base_velocity_equals_finite_difference_of_position() {
    let cfg = SimConfig { decimation: 1, ..SimConfig::default() };
    let mut sim = standing_sim(cfg);
    let q0 = sim.default_pose();
    for _ in 0..50 {
        sim.step(&q0);
    }
    sim.set_base_velocity(Vec3::new(0.6, -0.3, 0.2), Vec3::new(0.3, -0.2, 0.5));
    // rapier integrates positions with the end-of-substep velocities, so Δp/Δt over one physics
    // step lies between the velocities before and after it: compare with their midpoint,
    // within half their difference (+1 cm/s).
    let mut checked = 0;
    for k in 0..40 {
        let s0 = sim.base_state();
        sim.step(&q0);
        let s = sim.base_state();
        let inv = s.orientation.inverse();
        let fd = inv * ((s.position - s0.position) / 0.005);
        let mid = inv * ((s.lin_vel + s0.lin_vel) * 0.5);
        let tol = 0.5 * (s.lin_vel - s0.lin_vel).length() + 0.01;
        assert!((fd - mid).length() < tol, "step {k}: finite difference {fd:?} vs sensor {mid:?}");
        assert!((sim.base_lin_vel() - inv * s.lin_vel).length() < 1e-6);
        checked += (s.lin_vel.length() > 0.05) as usize;
    }
    assert!(checked > 10, "the base should have been moving");
}

#[test]
fn blow_up_is_reported_and_reset_recovers() {
    let mut sim = standing_sim(SimConfig::default());
    let q0 = sim.default_pose();
    let z = sim.standing_height(&q0);
    for (lin, what) in [(Vec3::new(f32::NAN, 0.0, 0.0), "NaN"), (Vec3::new(5000.0, 0.0, 0.0), "huge")] {
        sim.step(&q0);
        sim.base_body_mut().set_linvel(lin, true);
        let st = sim.step(&q0).clone();
        assert!(matches!(st, SimStatus::Failed(_)), "{what}: {st:?}");
        // Stepping a failed sim is a no-op, not a panic.
        assert!(matches!(sim.step(&q0), SimStatus::Failed(_)));
        sim.reset(BaseState::at(Vec3::new(0.0, 0.0, z)), &q0, &[0.0; 12]);
        assert_eq!(sim.status(), &SimStatus::Ok);
        for _ in 0..25 {
            assert_eq!(sim.step(&q0), &SimStatus::Ok, "{what}: after reset");
        }
        assert!(sim.base_state().position.is_finite() && sim.base_state().position.z > 0.2);
    }
}

#[test]
fn reset_restores_exactly() {
    let mut sim = standing_sim(SimConfig::default());
    let q0 = sim.default_pose();
    let z = sim.standing_height(&q0);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let targets: Vec<Vec<f32>> = (0..60).map(|_| q0.iter().map(|q| q + rng.random_range(-0.3f32..0.3)).collect()).collect();
    let start = BaseState { lin_vel: Vec3::new(0.3, 0.0, 0.0), ..BaseState::at(Vec3::new(0.1, 0.0, z + 0.02)) };
    let mut qd = [0.0; 12];
    qd[1] = 1.0;
    let run = |sim: &mut QuadrupedSim| {
        sim.reset(start, &q0, &qd);
        let mut trace = Vec::new();
        for t in &targets {
            sim.step(t);
            let b = sim.base_state();
            trace.extend(b.position.to_array().map(f32::to_bits));
            trace.extend(sim.joint_pos().iter().map(|x| x.to_bits()));
            trace.extend(sim.substep_torques().nth(3).unwrap().iter().map(|x| x.to_bits()));
        }
        trace
    };
    let a = run(&mut sim);
    // Disturb the sim in between: a different trajectory and DR-free push.
    for _ in 0..30 {
        sim.step(&targets[5]);
    }
    let b = run(&mut sim);
    assert!(a == b, "trajectory after reset differs");
    // The reset state is the requested one.
    sim.reset(start, &q0, &qd);
    let s = sim.base_state();
    assert!((s.position - start.position).length() < 1e-6 && (s.lin_vel - start.lin_vel).length() < 1e-5);
}

#[test]
fn domain_randomisation_hooks() {
    let mut sim = standing_sim(SimConfig::default());
    let q0 = sim.default_pose();
    sim.set_friction(0.4);
    sim.set_base_mass_offset(1.0);
    let z = sim.standing_height(&q0);
    sim.reset(BaseState::at(Vec3::new(0.0, 0.0, z)), &q0, &[0.0; 12]);
    for _ in 0..100 {
        assert_eq!(sim.step(&q0), &SimStatus::Ok);
    }
    let m = sim.total_mass();
    assert!((m - (sim.robot().total_mass as f32 + 1.0)).abs() < 1e-3, "mass {m}");
    let f: f32 = sim.foot_forces().iter().sum();
    assert!((f - m * 9.81).abs() < 0.08 * m * 9.81, "forces {f} vs weight {}", m * 9.81);
    let g = sim.projected_gravity();
    assert!((g.z + 1.0).abs() < 0.01);
    let scan = sim.height_scan(3, 2, 0.1);
    assert_eq!(scan, vec![0.0; 6]);
}

#[test]
fn noise_is_seeded_and_bounded() {
    let cfg = SimConfig { noise: SensorNoise { joint_pos: 0.01, ang_vel: 0.2, ..SensorNoise::default() }, ..SimConfig::default() };
    let mut a = standing_sim(cfg.clone());
    let mut b = standing_sim(cfg);
    let (ra, rb) = (a.read_sensors(), b.read_sensors());
    assert_eq!(ra, rb);
    let exact = a.joint_pos().to_vec();
    assert!(ra.joint_pos.iter().zip(&exact).all(|(n, q)| (n - q).abs() <= 0.01));
    assert!(ra.joint_pos != exact);
}

fn bad(urdf: &str) -> String {
    let cfg = RobotConfig::default();
    Robot::from_urdf_str(urdf, Path::new("robots/bad.urdf"), &cfg).expect_err("must fail").to_string()
}

const LINK: &str =
    r#"<link name="base"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>"#;

#[test]
fn malformed_urdf_errors_name_file_and_problem() {
    let e = bad("<robot name=\"r\"><link name=\"base\"></robot>");
    assert!(e.contains("bad.urdf") && e.contains("XML"), "{e}");
    let e = bad(&format!(
        r#"<robot name="r">{LINK}<joint name="j" type="revolute"><parent link="base"/><child link="ghost"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#
    ));
    assert!(e.contains("bad.urdf") && e.contains("joint `j`") && e.contains("child link `ghost`"), "{e}");
    let e = bad(&format!(
        r#"<robot name="r">{LINK}<link name="a"/><joint name="j" type="revolute"><parent link="nolink"/><child link="a"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#
    ));
    assert!(e.contains("bad.urdf") && e.contains("parent link `nolink`"), "{e}");
    let e =
        bad(r#"<robot name="r"><link name="base"><collision><geometry><mesh filename="trunk.stl"/></geometry></collision></link></robot>"#);
    assert!(e.contains("bad.urdf") && e.contains("link `base`") && e.contains("trunk.stl") && e.contains("not found"), "{e}");
    // A well-formed URDF that lacks a configured joint.
    let e = bad(&format!(r#"<robot name="r">{LINK}</robot>"#));
    assert!(e.contains("bad.urdf") && e.contains("FR_hip_joint"), "{e}");
    // Floating joints are not supported in the tree.
    let e = bad(&format!(
        r#"<robot name="r">{LINK}<link name="a"/><joint name="f" type="floating"><parent link="base"/><child link="a"/></joint></robot>"#
    ));
    assert!(e.contains("joint `f`") && e.contains("unsupported joint type"), "{e}");
    // A missing file is an Io error naming the path.
    let cfg = RobotConfig { urdf: "no/such/robot.urdf".into(), ..RobotConfig::default() };
    let e = Robot::load(&cfg).unwrap_err().to_string();
    assert!(e.contains("no/such/robot.urdf"), "{e}");
}

#[test]
fn multibody_model_builds_and_stands() {
    let cfg = SimConfig { joint_model: JointModel::Multibody, solver_iterations: 1, ..SimConfig::default() };
    let mut sim = standing_sim(cfg);
    let q0 = sim.default_pose();
    for _ in 0..50 {
        assert_eq!(sim.step(&q0), &SimStatus::Ok);
    }
    assert!(sim.base_state().position.z > 0.25);
    assert!((sim.joint_pos()[2] - q0[2]).abs() < 0.4);
}

#[test]
fn the_mirror_pairs_left_and_right_legs_on_every_shipped_robot() {
    // FR ↔ FL, RR ↔ RL; the hip abduction flips sign, thigh and calf keep it.
    let pairs = [3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8];
    let signs = [-1.0, 1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0];
    for file in ["", "assets/robots/unitree_go2_description.toml", "assets/robots/legged_gym_a1.toml"] {
        let cfg = if file.is_empty() { RobotConfig::default() } else { RobotConfig::from_file(Path::new(file)).unwrap() };
        let m = Robot::load(&cfg).unwrap().mirror().unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(m.joint_partner, pairs, "{file}");
        assert_eq!(m.joint_sign, signs, "{file}");
        assert_eq!(m.foot_partner, [1, 0, 3, 2], "{file}");
    }
    // an asymmetric standing pose is refused, naming the joints
    let mut cfg = RobotConfig { default_pose: go2().default_pose(), ..RobotConfig::default() };
    cfg.default_pose[4] = 0.9; // FL thigh
    let e = Robot::load(&cfg).unwrap().mirror().unwrap_err().to_string();
    assert!(e.contains("FL_thigh_joint") && e.contains("FR_thigh_joint"), "{e}");
}

/// The humanoid of the humanoid issue: 20 actuated joints from the URDF, the servo limits of
/// the STS3250 (legs) and STS3215 (arms), two sole feet, and mirror symmetry.
#[test]
fn zbot_like_loads_with_20_joints_and_servo_limits() {
    let cfg = SimConfig::zbot_like();
    let robot = Robot::load(&cfg.robot).expect("zbot_like loads");
    assert_eq!(robot.num_joints(), 20);
    assert_eq!(robot.feet.len(), 2);
    assert!(robot.warnings.is_empty(), "{:?}", robot.warnings);
    for j in &robot.joints {
        let arm = j.name.contains("shoulder") || j.name.contains("elbow");
        let (tau, vel) = if arm { (5.47, 4.86) } else { (8.72, 8.94) };
        assert_eq!((j.torque_limit, j.velocity_limit), (tau, vel), "{}", j.name);
        assert!(j.limits[0] < j.default && j.default < j.limits[1], "{}: default {} outside {:?}", j.name, j.default, j.limits);
    }
    assert!((2.0..3.0).contains(&robot.total_mass), "mass {}", robot.total_mass);
    let m = robot.mirror().expect("symmetric");
    assert_eq!(m.foot_partner, vec![1, 0]);
    assert_eq!(m.joint_partner[3], 9, "left knee ↔ right knee");
    assert_eq!((m.joint_sign[1], m.joint_sign[2]), (-1.0, 1.0), "roll flips, pitch keeps its sign");
    let sim = standing_sim(cfg);
    assert_eq!((sim.num_joints(), sim.num_feet()), (20, 2));
    let h = sim.standing_height(&sim.default_pose());
    assert!((0.3..0.45).contains(&h), "standing height {h}");
}

/// The 30 s stand test on the humanoid, in its physics configuration.
#[test]
#[cfg_attr(debug_assertions, ignore = "30 s of physics: run with --release")]
fn stand_test_zbot_like_30s() {
    stand_30s(SimConfig::zbot_like(), "zbot_like.urdf");
}
