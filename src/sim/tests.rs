//! Tests of the sim layer that need a whole world (unit tests live beside the code).

use super::*;

#[test]
fn debug_print() {
    let mut cfg = SimConfig::default();
    cfg.solver_iterations = std::env::var("IT").map(|s| s.parse().unwrap()).unwrap_or(4);
    if std::env::var("IMP").is_ok() { cfg.motor_model = MotorModel::ImplicitMotor; }
    let mut sim = QuadrupedSim::new(cfg, 0).unwrap();
    let q0 = sim.default_pose();
    for k in 0..1500 {
        sim.step(&q0);
        if k % 100 == 99 || k < 10 {
            let b = sim.base_state();
            let f = sim.foot_forces();
            println!("t {:.1} z {:.4} xy {:.4} {:.4} q {:?} fsum {:.1} fp {:?}", (k + 1) as f32 * 0.02, b.position.z, b.position.x, b.position.y,
                sim.joint_pos().iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>(), f.iter().sum::<f32>(), sim.feet_pos_world()[0]);
        }
    }
}
