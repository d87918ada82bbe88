//! A legged robot loaded from URDF: the joint table (order, limits, gains, torque limits,
//! default pose), the kinematic tree, forward kinematics and analytic leg IK.
//!
//! Frames: the base link frame, x forward, y left, z up. Joint order is the order of
//! [`RobotConfig::joints`]; for the Go2 that is FR, FL, RR, RL × hip, thigh, calf.

use std::path::{Path, PathBuf};

use rapier3d::glamx::DVec3;
use rapier3d_urdf::urdf_rs;
use serde::{Deserialize, Serialize};

use super::kinematics::{Frame, JointKind, KinematicTree, LegGeometry};
use super::urdf::{PhysicsModel, resolve_mesh, sanitize};
use crate::error::{Error, Result};

/// Which URDF elements make up the robot and how its joints are driven.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct RobotConfig {
    /// URDF file. Relative paths are resolved against the crate root (`CARGO_MANIFEST_DIR`)
    /// when they do not exist relative to the working directory.
    pub urdf: PathBuf,
    /// Actuated joints, in the order used by every array of the sim (targets, torques, q, q̇).
    pub joints: Vec<String>,
    /// Foot frames (URDF links), one per leg, in leg order.
    pub feet: Vec<String>,
    /// Default (standing) joint positions, rad, in joint order.
    pub default_pose: Vec<f32>,
    /// Proportional gain per joint, N·m/rad (one value → all joints).
    pub kp: Vec<f32>,
    /// Derivative gain per joint, N·m·s/rad (one value → all joints).
    pub kd: Vec<f32>,
    /// Torque limit per joint, N·m; empty → the URDF `limit.effort` of each joint.
    pub torque_limits: Vec<f32>,
    /// Where `package://NAME/...` mesh paths are looked up (as `ROOT/NAME/...`, then
    /// `ROOT/...`); unset → the directories above the URDF file. Relative mesh paths are read
    /// against the URDF's directory.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub package_root: Option<PathBuf>,
}

/// Go2 leg names, in leg order.
pub const GO2_LEGS: [&str; 4] = ["FR", "FL", "RR", "RL"];

impl Default for RobotConfig {
    fn default() -> Self {
        let mut joints = Vec::new();
        let mut pose = Vec::new();
        for leg in GO2_LEGS {
            for part in ["hip", "thigh", "calf"] {
                joints.push(format!("{leg}_{part}_joint"));
            }
            let left = leg.ends_with('L');
            let front = leg.starts_with('F');
            pose.extend([if left { 0.1 } else { -0.1 }, if front { 0.8 } else { 1.0 }, -1.5]);
        }
        RobotConfig {
            urdf: PathBuf::from("assets/robots/go2/go2.urdf"),
            joints,
            feet: GO2_LEGS.iter().map(|l| format!("{l}_foot")).collect(),
            default_pose: pose,
            kp: vec![25.0],
            kd: vec![0.5],
            torque_limits: Vec::new(),
            package_root: None,
        }
    }
}

impl RobotConfig {
    /// The configuration for a URDF file alone: joints and feet detected from the
    /// FR/FL/RR/RL naming (see [`Robot::from_urdf_str`]), the Go2 default pose and gains,
    /// torque limits from the URDF.
    pub fn for_urdf(urdf: impl Into<PathBuf>) -> RobotConfig {
        RobotConfig { urdf: urdf.into(), joints: Vec::new(), feet: Vec::new(), ..RobotConfig::default() }
    }

    /// Reads a robot TOML (the fields of [`RobotConfig`]; missing ones keep the defaults), or
    /// with a `.urdf` path, [`RobotConfig::for_urdf`]. The TOML's `urdf` and `package_root`
    /// are read relative to the TOML's directory when they exist there.
    pub fn from_file(path: &Path) -> Result<RobotConfig> {
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("urdf")) {
            return Ok(RobotConfig::for_urdf(resolve_path(path)));
        }
        let p = resolve_path(path);
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        let mut cfg: RobotConfig =
            toml::from_str(&text).map_err(|e| Error::Format { path: p.clone(), location: "TOML".into(), msg: e.to_string() })?;
        let dir = p.parent().unwrap_or(Path::new("."));
        if cfg.urdf.is_relative() && dir.join(&cfg.urdf).exists() {
            cfg.urdf = dir.join(&cfg.urdf);
        }
        if let Some(root) = &cfg.package_root
            && root.is_relative()
            && dir.join(root).exists()
        {
            cfg.package_root = Some(dir.join(root));
        }
        Ok(cfg)
    }
}

/// One actuated joint of the joint table.
#[derive(Clone, Debug)]
pub struct JointInfo {
    /// URDF name.
    pub name: String,
    /// Index in [`KinematicTree::joints`].
    pub tree_index: usize,
    /// Position limits `[lower, upper]`, rad.
    pub limits: [f32; 2],
    /// Velocity limit from the URDF, rad/s.
    pub velocity_limit: f32,
    /// Torque limit, N·m.
    pub torque_limit: f32,
    /// Proportional gain, N·m/rad.
    pub kp: f32,
    /// Derivative gain, N·m·s/rad.
    pub kd: f32,
    /// Default (standing) position, rad.
    pub default: f32,
}

/// A URDF-loaded robot: the parsed URDF, its kinematic tree, the joint table and the legs.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The file it came from (resolved).
    pub path: PathBuf,
    /// The parsed URDF, every link and joint (after [`super::urdf::sanitize`]).
    pub urdf: urdf_rs::Robot,
    /// What the physics simulates: fixed-joint chains merged into one body per group, mesh
    /// paths resolved.
    pub physics: PhysicsModel,
    /// What the loader tolerated (extra XML elements, missing visual meshes), one line each.
    pub warnings: Vec<String>,
    /// The link/joint tree used for kinematics.
    pub tree: KinematicTree,
    /// Actuated joints, in sim order.
    pub joints: Vec<JointInfo>,
    /// Foot link indices in the tree, in leg order.
    pub feet: Vec<usize>,
    /// Analytic IK geometry per leg (present when the robot has three joints per foot
    /// arranged hip(x)–thigh(y)–calf(y)); `None` otherwise.
    pub legs: Option<Vec<LegGeometry>>,
    /// Total mass from the URDF inertials, kg.
    pub total_mass: f64,
}

/// Resolves `path` against the working directory, then against the crate root.
pub fn resolve_path(path: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_path_buf();
    }
    let alt = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    if alt.exists() { alt } else { path.to_path_buf() }
}

impl Robot {
    /// Loads the URDF named by `cfg.urdf` and builds the joint table.
    pub fn load(cfg: &RobotConfig) -> Result<Robot> {
        let path = resolve_path(&cfg.urdf);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        Robot::from_urdf_str(&text, &path, cfg)
    }

    /// Parses URDF `text` (reported as coming from `path`) and builds the joint table.
    ///
    /// What exported files add beyond the spec is tolerated and listed in
    /// [`Robot::warnings`] (see [`super::urdf::sanitize`]); a missing *visual* mesh is a
    /// warning too. Fixed-joint chains are merged into their parent body ([`PhysicsModel`]).
    /// Empty [`RobotConfig::joints`] / [`RobotConfig::feet`] are detected from the
    /// FR/FL/RR/RL naming: per leg the moving joints named `<LEG>_…hip…`, `<LEG>_…thigh…`,
    /// `<LEG>_…calf…` (or `…knee…`), and the link `<LEG>_foot`.
    ///
    /// Errors name the file and the element at fault: XML that does not parse, missing or
    /// duplicate links and joints, a collision mesh that is missing or of an unsupported
    /// format, a massless body on a moving joint, unsupported joint types, a configured (or
    /// undetectable) joint or foot, gain vectors of the wrong length.
    pub fn from_urdf_str(text: &str, path: &Path, cfg: &RobotConfig) -> Result<Robot> {
        let fmt = |location: String, msg: String| Error::Format { path: path.to_path_buf(), location, msg };
        let (clean, mut warnings) = sanitize(text);
        let urdf = urdf_rs::read_from_string(&clean).map_err(|e| fmt("XML".into(), format!("not a valid URDF: {e}")))?;
        for link in &urdf.links {
            let i = &link.inertial;
            let m = i.mass.value;
            if !(m.is_finite() && m >= 0.0) {
                return Err(fmt(format!("link `{}`, inertial", link.name), format!("invalid mass {m}")));
            }
        }
        let tree = KinematicTree::from_urdf(&urdf, path)?;
        let mut physics = PhysicsModel::merge(&urdf, &tree);
        let urdf_dir = path.parent().unwrap_or(Path::new("."));
        let root = cfg.package_root.as_deref();
        for link in &mut physics.robot.links {
            for (k, c) in link.collision.iter_mut().enumerate() {
                if let urdf_rs::Geometry::Mesh { filename, .. } = &mut c.geometry {
                    let at = || format!("link `{}`, collision {k}", link.name);
                    let ext = Path::new(filename.as_str()).extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
                    if !matches!(ext.as_str(), "stl" | "obj" | "dae") {
                        return Err(fmt(at(), format!("collision mesh `{filename}`: unsupported format (use .stl, .obj or .dae)")));
                    }
                    let found = resolve_mesh(filename, urdf_dir, root).ok_or_else(|| {
                        fmt(
                            at(),
                            format!("collision mesh `{filename}` not found (package root: {root:?}, URDF dir {})", urdf_dir.display()),
                        )
                    })?;
                    *filename = found.to_string_lossy().into_owned();
                }
            }
            for v in &mut link.visual {
                if let urdf_rs::Geometry::Mesh { filename, .. } = &mut v.geometry {
                    match resolve_mesh(filename, urdf_dir, root) {
                        Some(found) => *filename = found.to_string_lossy().into_owned(),
                        None => warnings.push(format!("link `{}`: visual mesh `{filename}` not found (drawn without it)", link.name)),
                    }
                }
            }
        }
        for (k, &ji) in physics.body_joints.iter().enumerate() {
            let body = &physics.robot.links[physics.link_body[tree.joints[ji].child]];
            if !(body.inertial.mass.value > 0.0) {
                return Err(fmt(
                    format!("link `{}`", body.name),
                    format!("massless link moved by joint `{}`: give it an <inertial> mass", physics.robot.joints[k].name),
                ));
            }
        }
        let detected;
        let cfg = if cfg.joints.is_empty() || cfg.feet.is_empty() {
            let mut c = cfg.clone();
            if c.joints.is_empty() {
                c.joints = detect_joints(&tree).map_err(|m| fmt("joints".into(), m))?;
            }
            if c.feet.is_empty() {
                c.feet = detect_feet(&tree).map_err(|m| fmt("feet".into(), m))?;
            }
            detected = c;
            &detected
        } else {
            cfg
        };
        let n = cfg.joints.len();
        let per_joint = |v: &[f32], field: &str| -> Result<Vec<f32>> {
            match v.len() {
                1 => Ok(vec![v[0]; n]),
                l if l == n => Ok(v.to_vec()),
                0 if field == "torque_limits" => Ok(Vec::new()),
                l => Err(Error::Config { field: format!("robot.{field}"), msg: format!("{l} values for {n} joints") }),
            }
        };
        let kp = per_joint(&cfg.kp, "kp")?;
        let kd = per_joint(&cfg.kd, "kd")?;
        let tl = per_joint(&cfg.torque_limits, "torque_limits")?;
        if cfg.default_pose.len() != n {
            return Err(Error::Config {
                field: "robot.default_pose".into(),
                msg: format!("{} values for {n} joints", cfg.default_pose.len()),
            });
        }
        let mut joints = Vec::with_capacity(n);
        for (k, name) in cfg.joints.iter().enumerate() {
            let ti = tree.joint(name).ok_or_else(|| fmt(format!("joint `{name}`"), "no such joint in the URDF".into()))?;
            let tj = &tree.joints[ti];
            if !matches!(tj.kind, JointKind::Revolute | JointKind::Continuous) {
                return Err(fmt(format!("joint `{name}`"), format!("actuated joints must be revolute, found {:?}", tj.kind)));
            }
            let torque_limit = if tl.is_empty() { tj.effort as f32 } else { tl[k] };
            if !(torque_limit > 0.0) {
                return Err(fmt(format!("joint `{name}`"), format!("torque limit {torque_limit} must be > 0 (set limit effort)")));
            }
            joints.push(JointInfo {
                name: name.clone(),
                tree_index: ti,
                limits: [tj.limits[0] as f32, tj.limits[1] as f32],
                velocity_limit: tj.velocity as f32,
                torque_limit,
                kp: kp[k],
                kd: kd[k],
                default: cfg.default_pose[k],
            });
        }
        let mut feet = Vec::new();
        for f in &cfg.feet {
            feet.push(tree.link(f).ok_or_else(|| fmt(format!("link `{f}`"), "foot link not found in the URDF".into()))?);
        }
        let legs = if n == 3 * feet.len() && !feet.is_empty() {
            let mut legs = Vec::new();
            for (l, &foot) in feet.iter().enumerate() {
                let js = [joints[3 * l].tree_index, joints[3 * l + 1].tree_index, joints[3 * l + 2].tree_index];
                match LegGeometry::from_tree(&tree, js, foot, path) {
                    Ok(g) => legs.push(g),
                    Err(_) => return Ok(Robot::finish(path, urdf, physics, warnings, tree, joints, feet, None)),
                }
            }
            Some(legs)
        } else {
            None
        };
        Ok(Robot::finish(path, urdf, physics, warnings, tree, joints, feet, legs))
    }

    #[allow(clippy::too_many_arguments)]
    fn finish(
        path: &Path,
        urdf: urdf_rs::Robot,
        physics: PhysicsModel,
        warnings: Vec<String>,
        tree: KinematicTree,
        joints: Vec<JointInfo>,
        feet: Vec<usize>,
        legs: Option<Vec<LegGeometry>>,
    ) -> Robot {
        let total_mass = urdf.links.iter().map(|l| l.inertial.mass.value).sum();
        Robot { path: path.to_path_buf(), urdf, physics, warnings, tree, joints, feet, legs, total_mass }
    }

    /// Number of actuated joints.
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Default joint positions, rad, in joint order.
    pub fn default_pose(&self) -> Vec<f32> {
        self.joints.iter().map(|j| j.default).collect()
    }

    /// Expands actuated joint positions (joint order, rad) to one displacement per tree joint.
    pub fn tree_positions(&self, q: &[f32]) -> Vec<f64> {
        let mut full = vec![0.0; self.tree.joints.len()];
        for (j, &v) in self.joints.iter().zip(q) {
            full[j.tree_index] = v as f64;
        }
        full
    }

    /// Pose of every URDF link in the base frame for actuated positions `q` (rad).
    pub fn link_frames(&self, q: &[f32]) -> Vec<Frame> {
        self.tree.link_frames(&self.tree_positions(q))
    }

    /// Foot positions in the base frame, m, for joint positions `q` (rad, joint order), computed
    /// from the URDF joint tree. Shape: one `[x, y, z]` per foot.
    pub fn feet_positions(&self, q: &[f32]) -> Vec<[f32; 3]> {
        let frames = self.link_frames(q);
        self.feet.iter().map(|&f| frames[f].pos.as_vec3().to_array()).collect()
    }

    /// Joint angles `[hip, thigh, calf]` (rad) that put foot `leg` at `target` (base frame, m).
    /// Needs the hip(x)–thigh(y)–calf(y) structure; errors when it is missing, when the target
    /// is out of reach, or when no solution fits the joint limits.
    pub fn leg_ik(&self, leg: usize, target: [f32; 3]) -> Result<[f32; 3]> {
        let legs = self.legs.as_ref().ok_or_else(|| {
            Error::Unsupported(format!("{}: leg IK needs three joints per foot (hip x, thigh y, calf y)", self.path.display()))
        })?;
        let g = legs.get(leg).ok_or_else(|| Error::invalid("leg IK", format!("leg {leg} of {}", legs.len())))?;
        let name = self.tree.links[self.feet[leg]].clone();
        let q = g.ik(DVec3::new(target[0] as f64, target[1] as f64, target[2] as f64), &name)?;
        Ok([q[0] as f32, q[1] as f32, q[2] as f32])
    }

    /// IK for all legs at once: foot targets in the base frame (one per leg) → joint positions.
    pub fn ik(&self, targets: &[[f32; 3]]) -> Result<Vec<f32>> {
        let mut q = Vec::with_capacity(3 * targets.len());
        for (l, t) in targets.iter().enumerate() {
            q.extend(self.leg_ik(l, *t)?);
        }
        Ok(q)
    }
}

/// The robot's left–right mirror image in its sagittal plane (base frame `y → −y`), found from
/// the geometry at the default pose: joint `i`'s image is joint `joint_partner[i]`, and a
/// displacement `q` of joint `i` reflects to `joint_sign[i] · q` of its partner; foot `f`'s
/// image is foot `foot_partner[f]`. Joints and feet on the plane are their own partners.
/// Every partner map is an involution.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotMirror {
    pub joint_partner: Vec<usize>,
    pub joint_sign: Vec<f32>,
    pub foot_partner: Vec<usize>,
}

/// How far (m) a joint or foot may sit from the reflection of its partner.
const MIRROR_POSITION_TOL: f64 = 5e-3;

impl Robot {
    /// The left–right mirror of the robot (see [`RobotMirror`]). The partner of a joint is
    /// the joint whose position at the default pose is the reflection of its own (within
    /// 5 mm); its sign is +1 when the partner's axis is the reflected axis (a reflection maps
    /// an axis `(x, y, z)` to `(−x, y, −z)`), −1 when it is the opposite one. Errors, naming
    /// the joint or foot, when the robot or its default pose is not mirror-symmetric.
    pub fn mirror(&self) -> Result<RobotMirror> {
        let frames = self.link_frames(&self.default_pose());
        let reflect = |v: DVec3| DVec3::new(v.x, -v.y, v.z);
        let not_sym = |what: String| Error::Unsupported(format!("{}: not left–right symmetric: {what}", self.path.display()));
        let partner = |points: &[DVec3], i: usize, name: &str| -> Result<usize> {
            let target = reflect(points[i]);
            points
                .iter()
                .position(|p| (*p - target).length() <= MIRROR_POSITION_TOL)
                .ok_or_else(|| not_sym(format!("no joint or foot at the mirror image of `{name}` ({:.4?})", target.to_array())))
        };
        let (mut pos, mut axes) = (Vec::new(), Vec::new());
        for j in &self.joints {
            let f = frames[self.tree.joints[j.tree_index].child];
            pos.push(f.pos);
            axes.push(f.rot * self.tree.joints[j.tree_index].axis);
        }
        let (mut joint_partner, mut joint_sign) = (Vec::new(), Vec::new());
        for (i, j) in self.joints.iter().enumerate() {
            let k = partner(&pos, i, &j.name)?;
            let image = DVec3::new(-axes[i].x, axes[i].y, -axes[i].z);
            let d = image.dot(axes[k]);
            let sign = if d > 0.999 {
                1.0
            } else if d < -0.999 {
                -1.0
            } else {
                return Err(not_sym(format!("the axis of `{}` is not the mirror image of the axis of `{}`", self.joints[k].name, j.name)));
            };
            if (self.joints[k].default - sign * j.default).abs() > 1e-3 {
                return Err(not_sym(format!(
                    "default pose: `{}` = {} rad but the mirror of `{}` = {} rad is {} rad",
                    self.joints[k].name,
                    self.joints[k].default,
                    j.name,
                    j.default,
                    sign * j.default
                )));
            }
            joint_partner.push(k);
            joint_sign.push(sign);
        }
        let feet: Vec<DVec3> = self.feet.iter().map(|&f| frames[f].pos).collect();
        let foot_partner = (0..feet.len()).map(|f| partner(&feet, f, &self.tree.links[self.feet[f]])).collect::<Result<Vec<_>>>()?;
        for (i, &k) in joint_partner.iter().enumerate() {
            if joint_partner[k] != i {
                return Err(not_sym(format!("`{}` and `{}` do not mirror each other", self.joints[i].name, self.joints[k].name)));
            }
        }
        Ok(RobotMirror { joint_partner, joint_sign, foot_partner })
    }
}

/// The leg prefixes of the common quadruped naming, in leg order.
const LEG_PREFIXES: [&str; 4] = ["FR", "FL", "RR", "RL"];

/// The moving joints `<LEG>_…{hip,thigh,calf|knee}…` per leg, in leg order.
fn detect_joints(tree: &KinematicTree) -> std::result::Result<Vec<String>, String> {
    let mut out = Vec::new();
    for leg in LEG_PREFIXES {
        for parts in [&["hip"][..], &["thigh"], &["calf", "knee"]] {
            let hits: Vec<&str> = tree
                .joints
                .iter()
                .filter(|j| j.kind != JointKind::Fixed)
                .map(|j| j.name.as_str())
                .filter(|n| {
                    let l = n.to_lowercase();
                    l.starts_with(&leg.to_lowercase()) && parts.iter().any(|p| l.contains(p))
                })
                .collect();
            match hits.as_slice() {
                [one] => out.push(one.to_string()),
                [] => return Err(format!("no moving joint named like `{leg}_{}_joint`; list `joints` in the robot TOML", parts[0])),
                many => return Err(format!("several joints match `{leg}` {}: {many:?}; list `joints` in the robot TOML", parts[0])),
            }
        }
    }
    Ok(out)
}

/// The links `<LEG>_foot` (any case), in leg order.
fn detect_feet(tree: &KinematicTree) -> std::result::Result<Vec<String>, String> {
    LEG_PREFIXES
        .iter()
        .map(|leg| {
            let want = format!("{leg}_foot").to_lowercase();
            tree.links
                .iter()
                .find(|l| l.to_lowercase() == want)
                .cloned()
                .ok_or_else(|| format!("no link named `{leg}_foot`; list `feet` in the robot TOML"))
        })
        .collect()
}
