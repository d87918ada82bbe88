//! Hand-designed reference motions ("Manual Trajectory" baseline): periodic gaits from foot
//! trajectories through the leg IK ([`generate`]), a start–stop clip ([`start_stop`]), keyframe
//! clips for the stairs, box and stand-up tasks ([`keyframe_clip`]), and a walking set
//! ([`manual_library`]).
//!
//! Every clip is consistent: `joint_pos` from the robot's IK, `foot_pos` from its FK of
//! `joint_pos`, joint, foot and base velocities by central finite differences of the
//! positions (base velocities in the base frame). Stance feet are fixed in the world frame;
//! the ground is at z = 0 and a foot frame touches it at the foot sphere's radius.

use rapier3d::glamx::{Quat, Vec3};
use rapier3d_urdf::urdf_rs;

use super::clip::{Frame, LoopMode, MotionClip, normalize_quat};
use super::library::MotionLibrary;
use super::retarget::{fill_kinematics, finite_diff};
use crate::error::{Error, Result};
use crate::sim::Robot;

/// Footfall pattern (phase offsets of FR, FL, RR, RL).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gait {
    /// Diagonal pairs together: FR+RL, then FL+RR.
    Trot,
    /// Lateral pairs together: FR+RR, then FL+RL.
    Pace,
    /// Front pair, then rear pair.
    Bound,
    /// All feet planted (speed, lateral and yaw rate are ignored).
    Stand,
}

impl Gait {
    fn offsets(self) -> [f32; 4] {
        match self {
            Gait::Trot => [0.0, 0.5, 0.5, 0.0],
            Gait::Pace => [0.0, 0.5, 0.0, 0.5],
            Gait::Bound => [0.0, 0.0, 0.5, 0.5],
            Gait::Stand => [0.0; 4],
        }
    }
}

/// Parameters of a generated gait.
#[derive(Clone, Debug, PartialEq)]
pub struct GaitParams {
    /// Footfall pattern (default trot).
    pub gait: Gait,
    /// Forward speed, base frame, m/s (default 0.5).
    pub speed: f32,
    /// Lateral speed, base frame, m/s (default 0).
    pub lateral: f32,
    /// Turning rate, rad/s, positive = left (default 0).
    pub yaw_rate: f32,
    /// Swing-foot apex above the ground, m (default 0.08).
    pub step_height: f32,
    /// Gait cycle, s (default 0.5).
    pub period: f32,
    /// Fraction of the cycle a foot is in stance, in (0, 1) (default 0.6).
    pub duty_factor: f32,
    /// Base height above the ground, m (default 0.30, the Go2's standing height).
    pub base_height: f32,
    /// Clip length, s (default 2).
    pub duration: f32,
    /// Frames per second (default 50, the policy rate).
    pub fps: f32,
}

impl Default for GaitParams {
    fn default() -> Self {
        GaitParams {
            gait: Gait::Trot,
            speed: 0.5,
            lateral: 0.0,
            yaw_rate: 0.0,
            step_height: 0.08,
            period: 0.5,
            duty_factor: 0.6,
            base_height: 0.30,
            duration: 2.0,
            fps: 50.0,
        }
    }
}

/// Task scenarios with a keyframe clip.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scenario {
    /// Crawl (15 cm strides) up three 10 cm risers (30 cm treads, first edge 0.45 m ahead of
    /// the base) onto the landing.
    Stairs,
    /// Crawl (15 cm strides) onto a 20 cm box whose edge is 0.45 m ahead of the base.
    Box,
    /// Rear up on the hind legs, front feet ≈ 0.5 m high for 2 s, and come back down.
    StandUp,
}

fn smooth(s: f32) -> f32 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

/// Radius of the sphere at each foot (the largest sphere collider of the link carrying the
/// foot frame), m; 0 when there is none.
pub fn foot_radius(robot: &Robot) -> f32 {
    let Some(&foot) = robot.feet.first() else { return 0.0 };
    let mut link = foot;
    loop {
        let name = &robot.tree.links[link];
        let r = robot
            .urdf
            .links
            .iter()
            .filter(|l| &l.name == name)
            .flat_map(|l| l.collision.iter())
            .filter_map(|c| if let urdf_rs::Geometry::Sphere { radius } = c.geometry { Some(radius as f32) } else { None })
            .fold(0.0, f32::max);
        if r > 0.0 {
            return r;
        }
        match robot.tree.parent_joint[link] {
            Some(j) if robot.tree.joints[j].kind == crate::sim::kinematics::JointKind::Fixed => link = robot.tree.joints[j].parent,
            _ => return 0.0,
        }
    }
}

fn check(p: &GaitParams) -> Result<()> {
    let bad = |field: &str, msg: String| Err(Error::Config { field: format!("gait.{field}"), msg });
    for (v, f) in [(p.speed, "speed"), (p.lateral, "lateral"), (p.yaw_rate, "yaw_rate"), (p.step_height, "step_height")] {
        if !v.is_finite() {
            return bad(f, format!("{v} is not finite"));
        }
    }
    for (v, f) in [(p.period, "period"), (p.base_height, "base_height"), (p.duration, "duration"), (p.fps, "fps")] {
        if !(v > 0.0 && v.is_finite()) {
            return bad(f, format!("{v} must be > 0"));
        }
    }
    if !(p.duty_factor > 0.0 && p.duty_factor < 1.0) {
        return bad("duty_factor", format!("{} must be in (0, 1)", p.duty_factor));
    }
    Ok(())
}

/// Base pose on a path whose speed is scaled by a profile: with σ(t) = ∫₀ᵗ s, the heading is
/// ψ = ω·σ and the position integrates the base-frame velocity rotated by ψ (closed form).
struct BasePath<'a> {
    v: [f32; 2],
    w: f32,
    z: f32,
    profile: &'a dyn Fn(f32) -> f32,
}

impl BasePath<'_> {
    fn sigma(&self, t: f32) -> f32 {
        if t <= 0.0 {
            return (self.profile)(0.0) * t;
        }
        let n = 200;
        let h = t / n as f32;
        // Simpson's rule
        let mut s = (self.profile)(0.0) + (self.profile)(t);
        for k in 1..n {
            s += (if k % 2 == 1 { 4.0 } else { 2.0 }) * (self.profile)(k as f32 * h);
        }
        s * h / 3.0
    }
    fn at(&self, t: f32) -> (Vec3, f32) {
        let sg = self.sigma(t);
        let psi = self.w * sg;
        let (si, co) = if self.w.abs() < 1e-6 { (sg, 0.0) } else { (psi.sin() / self.w, (1.0 - psi.cos()) / self.w) };
        let [vx, vy] = self.v;
        (Vec3::new(vx * si - vy * co, vx * co + vy * si, self.z), psi)
    }
}

fn yaw_pitch_quat(yaw: f32, pitch: f32) -> Quat {
    Quat::from_rotation_z(yaw) * Quat::from_rotation_y(pitch)
}

/// Builds a clip from base poses and world foot targets per frame: IK for the joints, then
/// FK and finite differences for the rest.
fn clip_from_world(robot: &Robot, name: &str, fps: f32, loop_mode: LoopMode, poses: &[(Vec3, Quat, Vec<Vec3>)]) -> Result<MotionClip> {
    let mut frames = Vec::with_capacity(poses.len());
    for (i, (b, q, feet)) in poses.iter().enumerate() {
        let inv = q.inverse();
        let targets: Vec<[f32; 3]> = feet.iter().map(|p| (inv * (*p - *b)).to_array()).collect();
        let joint_pos = robot
            .ik(&targets)
            .map_err(|e| Error::invalid("motion::gaits", format!("clip `{name}`, frame {i} (t = {:.3} s): {e}", i as f32 / fps)))?;
        let quat = normalize_quat(q.to_array()).unwrap_or([0.0, 0.0, 0.0, 1.0]);
        let nj = joint_pos.len();
        frames.push(Frame {
            base_pos: b.to_array(),
            base_quat: quat,
            joint_pos,
            foot_pos: Vec::new(),
            base_lin_vel: [0.0; 3],
            base_ang_vel: [0.0; 3],
            joint_vel: vec![0.0; nj],
            foot_vel: Vec::new(),
        });
    }
    let mut clip = MotionClip { name: name.into(), frame_duration: 1.0 / fps as f64, weight: 1.0, loop_mode, frames };
    fill_kinematics(&mut clip, robot, true);
    fill_base_velocities(&mut clip);
    Ok(clip)
}

/// Sets `base_lin_vel` and `base_ang_vel` (base frame) of every frame by central differences
/// of `base_pos` and `base_quat` (one-sided at the ends).
pub fn fill_base_velocities(clip: &mut MotionClip) {
    let dt = clip.frame_duration;
    let pos: Vec<Vec<f32>> = clip.frames.iter().map(|f| f.base_pos.to_vec()).collect();
    let vw = finite_diff(&pos, dt);
    let n = clip.frames.len();
    let quat = |f: &Frame| Quat::from_array(f.base_quat);
    let mut ang = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        let h = ((b - a) as f64 * dt) as f32;
        let mut d = quat(&clip.frames[b]) * quat(&clip.frames[a]).inverse();
        if d.w < 0.0 {
            d = -d;
        }
        let (axis, angle) = d.to_axis_angle();
        let w_world = if h > 0.0 && angle.is_finite() { axis * (angle / h) } else { Vec3::ZERO };
        ang.push(w_world);
    }
    for (i, f) in clip.frames.iter_mut().enumerate() {
        let inv = quat(f).inverse();
        f.base_lin_vel = (inv * Vec3::new(vw[i][0], vw[i][1], vw[i][2])).to_array();
        f.base_ang_vel = (inv * ang[i]).to_array();
    }
}

fn nominal_feet(robot: &Robot, base_height: f32) -> Vec<Vec3> {
    let r = foot_radius(robot);
    robot.feet_positions(&robot.default_pose()).iter().map(|p| Vec3::new(p[0], p[1], r - base_height)).collect()
}

fn generate_profile(robot: &Robot, p: &GaitParams, name: &str, profile: &dyn Fn(f32) -> f32) -> Result<MotionClip> {
    check(p)?;
    let nominal = nominal_feet(robot, p.base_height);
    if nominal.len() != 4 {
        return Err(Error::Unsupported(format!("{}: gaits need four feet", robot.path.display())));
    }
    let stand = p.gait == Gait::Stand;
    let path = BasePath {
        v: if stand { [0.0; 2] } else { [p.speed, p.lateral] },
        w: if stand { 0.0 } else { p.yaw_rate },
        z: p.base_height,
        profile,
    };
    let (tp, d) = (p.period, p.duty_factor);
    let offsets = p.gait.offsets();
    let r = foot_radius(robot);
    // World position of leg `l`'s footprint during its stance number k (fixed, taken at
    // mid-stance from the nominal foot under the base).
    let footprint = |l: usize, k: f32| {
        let t_mid = (k - offsets[l] + d / 2.0) * tp;
        let (b, psi) = path.at(t_mid);
        let w = b + Quat::from_rotation_z(psi) * nominal[l];
        Vec3::new(w.x, w.y, r)
    };
    let n = (p.duration * p.fps).round().max(1.0) as usize + 1;
    let mut poses = Vec::with_capacity(n);
    for i in 0..n {
        let t = i as f32 / p.fps;
        let (b, psi) = path.at(t);
        let q = yaw_pitch_quat(psi, 0.0);
        let mut feet = Vec::with_capacity(4);
        for l in 0..4 {
            if stand {
                feet.push(b + nominal[l]);
                continue;
            }
            let c = t / tp + offsets[l];
            let k = c.floor();
            let phase = c - k;
            if phase < d {
                feet.push(footprint(l, k));
            } else {
                let s = (phase - d) / (1.0 - d);
                let (a, e) = (footprint(l, k), footprint(l, k + 1.0));
                let lift = p.step_height * (profile(t) * 3.0).clamp(0.0, 1.0);
                let mut w = a + (e - a) * smooth(s);
                w.z += lift * 0.5 * (1.0 - (std::f32::consts::TAU * s).cos());
                feet.push(w);
            }
        }
        poses.push((b, q, feet));
    }
    clip_from_world(robot, name, p.fps, if stand { LoopMode::Wrap } else { LoopMode::Clamp }, &poses)
}

/// A gait clip for `p`: the base moves at the commanded velocity (base frame) and yaw rate at
/// constant height; each stance foot stays on its world footprint (so in the base frame it
/// moves backwards at the base speed); each swing foot travels to the next footprint on a
/// smooth arc (smoothstep along the ground, `step_height·(1 − cos 2πs)/2` up). Errors when a
/// parameter is out of range or a foot target is out of the leg's reach.
pub fn generate(robot: &Robot, p: &GaitParams) -> Result<MotionClip> {
    let name = format!("{:?}_{:.2}", p.gait, p.speed).to_lowercase();
    generate_profile(robot, p, &name, &|_| 1.0)
}

/// Start–stop: 0.5 s standing, a 1 s smooth ramp up to `p.speed` (and yaw rate, lateral),
/// cruising, a 1 s ramp down and 0.5 s standing; `p.duration` is raised to at least 4 s. The
/// feet step in place only while the base moves (the step height follows the speed).
pub fn start_stop(robot: &Robot, p: &GaitParams) -> Result<MotionClip> {
    let dur = p.duration.max(4.0);
    let p = GaitParams { duration: dur, ..p.clone() };
    let profile = move |t: f32| smooth(t - 0.5) * smooth(dur - 0.5 - t);
    generate_profile(robot, &p, "start_stop", &profile)
}

/// The manual walking set: trot at 0.3, 0.6 and 1.0 m/s, pace 0.5 m/s, bound 0.8 m/s, turns
/// left and right (0.3 m/s, ±0.6 rad/s), start–stop (0.6 m/s) and standing; weight 1 each.
pub fn manual_library(robot: &Robot) -> Result<MotionLibrary> {
    let d = GaitParams::default();
    let mut clips = Vec::new();
    for (gait, speed) in [(Gait::Trot, 0.3), (Gait::Trot, 0.6), (Gait::Trot, 1.0), (Gait::Pace, 0.5), (Gait::Bound, 0.8)] {
        let mut p = GaitParams { gait, speed, ..d.clone() };
        if gait == Gait::Bound {
            p.duty_factor = 0.5;
            p.period = 0.4;
        }
        clips.push(generate(robot, &p)?);
    }
    for (name, w) in [("turn_left", 0.6), ("turn_right", -0.6)] {
        let mut c = generate(robot, &GaitParams { speed: 0.3, yaw_rate: w, ..d.clone() })?;
        c.name = name.into();
        clips.push(c);
    }
    clips.push(start_stop(robot, &GaitParams { speed: 0.6, duration: 5.0, ..d.clone() })?);
    let mut stand = generate(robot, &GaitParams { gait: Gait::Stand, speed: 0.0, ..d })?;
    stand.name = "stand".into();
    clips.push(stand);
    MotionLibrary::new(clips)
}

/// One keyframe: base position, pitch (rad, negative = nose up) and world foot positions.
#[derive(Clone)]
struct Key {
    t: f32,
    base: Vec3,
    pitch: f32,
    feet: Vec<Vec3>,
}

/// Interpolates keyframes at `fps`: smoothstep in time between neighbours for the base and
/// the feet; a foot that moves more than 1 cm along the ground reaches a higher target height
/// in the first half of the segment (a lower one only at its end) and carries a
/// `clearance` arc.
fn interpolate(keys: &[Key], fps: f32, clearance: f32) -> Vec<(Vec3, Quat, Vec<Vec3>)> {
    let end = keys.last().map_or(0.0, |k| k.t);
    let n = (end * fps).round() as usize + 1;
    (0..n)
        .map(|i| {
            let t = i as f32 / fps;
            let j = keys.iter().rposition(|k| k.t <= t).unwrap_or(0).min(keys.len() - 2);
            let (a, b) = (&keys[j], &keys[j + 1]);
            let u = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
            let s = smooth(u);
            let base = a.base + (b.base - a.base) * s;
            let pitch = a.pitch + (b.pitch - a.pitch) * s;
            let feet = a
                .feet
                .iter()
                .zip(&b.feet)
                .map(|(p, q)| {
                    let mut w = *p + (*q - *p) * s;
                    if (q.truncate() - p.truncate()).length() > 0.01 {
                        // up: rise in the first half; down: along the straight line, so
                        // the foot touches down only at the end (no sliding on the ground)
                        let lift = if q.z >= p.z { smooth(2.0 * u) } else { s };
                        w.z = p.z + (q.z - p.z) * lift + clearance * (std::f32::consts::PI * u).sin();
                    }
                    w
                })
                .collect();
            (base, yaw_pitch_quat(0.0, pitch), feet)
        })
        .collect()
}

/// A crawl (one foot at a time: RL, FL, RR, FR) over ground of height `h(x)`; every step
/// moves a foot one `stride` forward; the base follows the feet (x the mean of the feet, z the
/// mean foot height + `base_height` (m), pitch from the front and rear feet).
fn crawl(robot: &Robot, name: &str, h: &dyn Fn(f32) -> f32, stride: f32, cycles: usize, base_height: f32) -> Result<MotionClip> {
    let (step_time, fps) = (0.25, 50.0);
    let nominal = nominal_feet(robot, base_height);
    let r = foot_radius(robot);
    let mut feet: Vec<Vec3> = nominal.iter().map(|p| Vec3::new(p.x, p.y, h(p.x) + r)).collect();
    let key = |t: f32, feet: &[Vec3]| {
        let mean = feet.iter().fold(Vec3::ZERO, |a, p| a + *p) / feet.len() as f32;
        let front = (feet[0] + feet[1]) / 2.0;
        let rear = (feet[2] + feet[3]) / 2.0;
        let pitch = -(front.z - rear.z).atan2(front.x - rear.x);
        Key { t, base: Vec3::new(mean.x, 0.0, mean.z - r + base_height), pitch, feet: feet.to_vec() }
    };
    let mut keys = vec![key(0.0, &feet)];
    let mut t = 0.3;
    keys.push(Key { t, ..key(0.0, &feet) });
    for _ in 0..cycles {
        for l in [3, 1, 2, 0] {
            let x = feet[l].x + stride;
            feet[l] = Vec3::new(x, feet[l].y, h(x) + r);
            t += step_time;
            keys.push(key(t, &feet));
        }
    }
    t += 0.3;
    keys.push(Key { t, ..key(0.0, &feet) });
    let poses = interpolate(&keys, fps, 0.06);
    clip_from_world(robot, name, fps, LoopMode::Clamp, &poses)
}

/// A hand-designed clip for `scenario` (see [`Scenario`]), 50 fps, Clamp. Errors when the
/// robot's legs cannot reach the keyframed feet.
pub fn keyframe_clip(robot: &Robot, scenario: Scenario) -> Result<MotionClip> {
    match scenario {
        Scenario::Stairs => {
            let h = |x: f32| if x < 0.45 { 0.0 } else { (((x - 0.45) / 0.30).floor() + 1.0).min(3.0) * 0.10 };
            crawl(robot, "stairs", &h, 0.15, 9, 0.29)
        }
        Scenario::Box => {
            let h = |x: f32| if x < 0.45 { 0.0 } else { 0.20 };
            crawl(robot, "box", &h, 0.15, 6, 0.26)
        }
        Scenario::StandUp => {
            let hb = 0.30;
            let r = foot_radius(robot);
            let ground: Vec<Vec3> = nominal_feet(robot, hb).iter().map(|p| Vec3::new(p.x, p.y, r)).collect();
            let stand = Key { t: 0.0, base: Vec3::new(0.0, 0.0, hb), pitch: 0.0, feet: ground.clone() };
            let crouch = Key { t: 0.6, base: Vec3::new(-0.06, 0.0, hb - 0.04), pitch: 0.0, feet: ground.clone() };
            let (base, pitch) = (Vec3::new(-0.12, 0.0, 0.40), -0.9);
            let q = yaw_pitch_quat(0.0, pitch);
            let mut up = ground.clone();
            for (l, f) in up.iter_mut().enumerate().take(2) {
                let side = if l == 0 { -1.0 } else { 1.0 };
                *f = base + q * Vec3::new(0.30, side * 0.14, -0.12);
            }
            let rear_up = Key { t: 1.6, base, pitch, feet: up.clone() };
            let hold = Key { t: 3.6, ..rear_up.clone() };
            // coming down, the front feet reach forward under the hips before touching down
            let (mid_base, mid_pitch) = (Vec3::new(-0.09, 0.0, 0.34), -0.4);
            let qm = yaw_pitch_quat(0.0, mid_pitch);
            let mut mid_feet = ground.clone();
            for (l, f) in mid_feet.iter_mut().enumerate().take(2) {
                let side = if l == 0 { -1.0 } else { 1.0 };
                *f = mid_base + qm * Vec3::new(0.22, side * 0.14, -0.24);
            }
            let mid = Key { t: 4.3, base: mid_base, pitch: mid_pitch, feet: mid_feet };
            let down = Key { t: 4.9, ..crouch.clone() };
            let end = Key { t: 5.5, ..stand.clone() };
            let poses = interpolate(&[stand, crouch, rear_up, hold, mid, down, end], 50.0, 0.0);
            clip_from_world(robot, "stand_up", 50.0, LoopMode::Clamp, &poses)
        }
    }
}
