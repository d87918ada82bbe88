//! Kinematics computed from the URDF joint tree (not from the simulator): generic forward
//! kinematics for any tree of revolute, continuous, prismatic and fixed joints, and an analytic
//! inverse kinematics for a hip (abduction, axis x) – thigh (axis y) – calf (axis y) leg.
//!
//! All poses here are `f64` and expressed in the frame of the tree's root link (the base).

use std::path::Path;

use rapier3d::glamx::{DQuat, DVec3};
use rapier3d_urdf::urdf_rs;

use crate::error::{Error, Result};

/// A rigid transform: `p_parent = rot * p_child + pos`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Rotation from the child frame to the parent frame.
    pub rot: DQuat,
    /// Origin of the child frame in the parent frame, m.
    pub pos: DVec3,
}

impl Frame {
    /// The identity transform.
    pub const IDENTITY: Frame = Frame { rot: DQuat::IDENTITY, pos: DVec3::ZERO };

    /// `self ∘ other` (apply `other` first).
    pub fn mul(&self, other: &Frame) -> Frame {
        Frame { rot: self.rot * other.rot, pos: self.pos + self.rot * other.pos }
    }

    /// Maps a point of the child frame into the parent frame.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.pos + self.rot * p
    }

    /// URDF `<origin xyz rpy>`: `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
    pub fn from_urdf(o: &urdf_rs::Pose) -> Frame {
        let [r, p, y] = o.rpy.0;
        let rot = DQuat::from_rotation_z(y) * DQuat::from_rotation_y(p) * DQuat::from_rotation_x(r);
        Frame { rot, pos: DVec3::from_array(o.xyz.0) }
    }
}

/// The motion a tree joint allows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis`, bounded by the limits.
    Revolute,
    /// Rotation about `axis`, unbounded.
    Continuous,
    /// Translation along `axis`, bounded.
    Prismatic,
    /// No motion.
    Fixed,
}

/// One joint of the kinematic tree.
#[derive(Clone, Debug)]
pub struct TreeJoint {
    /// URDF joint name.
    pub name: String,
    /// Motion type.
    pub kind: JointKind,
    /// Joint frame in the parent link frame at zero displacement.
    pub origin: Frame,
    /// Unit axis in the joint frame (zero for fixed joints).
    pub axis: DVec3,
    /// Index of the parent link in [`KinematicTree::links`].
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Position limits `[lower, upper]`, rad or m (±∞ for continuous and fixed joints).
    pub limits: [f64; 2],
    /// `limit.effort` from the URDF, N·m or N.
    pub effort: f64,
    /// `limit.velocity` from the URDF, rad/s or m/s.
    pub velocity: f64,
}

/// The URDF link tree: links, the joint that carries each link, and a root-first order.
#[derive(Clone, Debug)]
pub struct KinematicTree {
    /// Link names.
    pub links: Vec<String>,
    /// Joints, in URDF order.
    pub joints: Vec<TreeJoint>,
    /// `parent_joint[link]`: index of the joint whose child is `link` (`None` for the root).
    pub parent_joint: Vec<Option<usize>>,
    /// Link indices ordered so that every parent precedes its children; `order[0]` is the root.
    pub order: Vec<usize>,
}

impl KinematicTree {
    /// Builds the tree from parsed URDF data. Errors name `path` and the offending element:
    /// duplicate names, a joint whose parent or child link does not exist, a link with two
    /// parents, several roots, cycles, floating/planar/spherical joints, zero axes.
    pub fn from_urdf(robot: &urdf_rs::Robot, path: &Path) -> Result<Self> {
        let err = |location: String, msg: String| Error::Format { path: path.to_path_buf(), location, msg };
        let links: Vec<String> = robot.links.iter().map(|l| l.name.clone()).collect();
        if links.is_empty() {
            return Err(err("robot".into(), "the URDF has no <link>".into()));
        }
        let index = |name: &str| links.iter().position(|l| l == name);
        for (i, l) in links.iter().enumerate() {
            if links[..i].contains(l) {
                return Err(err(format!("link `{l}`"), "duplicate link name".into()));
            }
        }
        let mut parent_joint = vec![None; links.len()];
        let mut joints = Vec::with_capacity(robot.joints.len());
        for (ji, j) in robot.joints.iter().enumerate() {
            let loc = format!("joint `{}`", j.name);
            if robot.joints[..ji].iter().any(|o| o.name == j.name) {
                return Err(err(loc, "duplicate joint name".into()));
            }
            let parent =
                index(&j.parent.link).ok_or_else(|| err(loc.clone(), format!("parent link `{}` does not exist", j.parent.link)))?;
            let child = index(&j.child.link).ok_or_else(|| err(loc.clone(), format!("child link `{}` does not exist", j.child.link)))?;
            if parent_joint[child].is_some() {
                return Err(err(loc, format!("link `{}` has two parent joints", j.child.link)));
            }
            parent_joint[child] = Some(ji);
            let kind = match &j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                other => return Err(err(loc, format!("unsupported joint type {other:?}"))),
            };
            let axis = DVec3::from_array(j.axis.xyz.0);
            let axis = if kind == JointKind::Fixed {
                DVec3::ZERO
            } else if axis.length() < 1e-9 || !axis.is_finite() {
                return Err(err(loc, "joint axis is zero or not finite".into()));
            } else {
                axis.normalize()
            };
            let limits = match kind {
                JointKind::Revolute | JointKind::Prismatic => {
                    if !(j.limit.lower <= j.limit.upper) {
                        return Err(err(loc, format!("limit lower {} > upper {}", j.limit.lower, j.limit.upper)));
                    }
                    [j.limit.lower, j.limit.upper]
                }
                _ => [f64::NEG_INFINITY, f64::INFINITY],
            };
            let origin = Frame::from_urdf(&j.origin);
            if !origin.pos.is_finite() || !origin.rot.is_finite() {
                return Err(err(loc, "origin is not finite".into()));
            }
            joints.push(TreeJoint {
                name: j.name.clone(),
                kind,
                origin,
                axis,
                parent,
                child,
                limits,
                effort: j.limit.effort,
                velocity: j.limit.velocity,
            });
        }
        let roots: Vec<usize> = (0..links.len()).filter(|&l| parent_joint[l].is_none()).collect();
        if roots.len() != 1 {
            let names: Vec<&str> = roots.iter().map(|&r| links[r].as_str()).collect();
            return Err(err("robot".into(), format!("expected one root link, found {names:?}")));
        }
        // Breadth-first from the root; links never reached sit on a cycle.
        let mut order = vec![roots[0]];
        let mut k = 0;
        while k < order.len() {
            let l = order[k];
            for j in &joints {
                if j.parent == l {
                    order.push(j.child);
                }
            }
            k += 1;
        }
        if order.len() != links.len() {
            return Err(err("robot".into(), "the joint graph has a cycle".into()));
        }
        Ok(KinematicTree { links, joints, parent_joint, order })
    }

    /// Index of the link called `name`.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l == name)
    }

    /// Index of the joint called `name`.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The motion of joint `j` at displacement `q` (rad or m), as a transform of the child
    /// link frame in the parent link frame.
    pub fn joint_transform(&self, j: usize, q: f64) -> Frame {
        let jt = &self.joints[j];
        let motion = match jt.kind {
            JointKind::Revolute | JointKind::Continuous => Frame { rot: DQuat::from_axis_angle(jt.axis, q), pos: DVec3::ZERO },
            JointKind::Prismatic => Frame { rot: DQuat::IDENTITY, pos: jt.axis * q },
            JointKind::Fixed => Frame::IDENTITY,
        };
        jt.origin.mul(&motion)
    }

    /// Pose of every link in the root frame. `q[j]` is the displacement of joint `j`
    /// (URDF order, ignored for fixed joints). Shape: `q.len() == joints.len()`;
    /// result indexed like [`Self::links`].
    pub fn link_frames(&self, q: &[f64]) -> Vec<Frame> {
        let mut out = vec![Frame::IDENTITY; self.links.len()];
        for &l in &self.order[1..] {
            let j = self.parent_joint[l].expect("non-root link has a parent joint");
            let parent = out[self.joints[j].parent];
            out[l] = parent.mul(&self.joint_transform(j, q[j]));
        }
        out
    }

    /// The chain of joints from the root to `link`, root side first.
    pub fn chain(&self, link: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut l = link;
        while let Some(j) = self.parent_joint[l] {
            out.push(j);
            l = self.joints[j].parent;
        }
        out.reverse();
        out
    }
}

/// The geometry of one hip–thigh–calf leg, extracted from the tree, for analytic IK.
///
/// Assumes (and [`LegGeometry::from_tree`] checks): the hip joint rotates about +x, thigh and
/// calf about +y, every joint origin on the chain (and the fixed foot joint) has no rotation.
#[derive(Clone, Copy, Debug)]
pub struct LegGeometry {
    /// Hip joint origin in the base frame, m.
    pub hip: DVec3,
    /// Thigh joint origin in the hip frame, m.
    pub thigh: DVec3,
    /// Knee (calf joint) origin in the thigh frame, m.
    pub knee: DVec3,
    /// Foot point in the calf frame, m.
    pub foot: DVec3,
    /// Joint limits `[lower, upper]` of hip, thigh, calf, rad.
    pub limits: [[f64; 2]; 3],
}

impl LegGeometry {
    /// Reads the leg whose joints are `joints = [hip, thigh, calf]` (tree indices) and whose foot
    /// frame is link `foot`. Errors if the chain does not have the assumed structure.
    pub fn from_tree(tree: &KinematicTree, joints: [usize; 3], foot: usize, path: &Path) -> Result<Self> {
        let unsupported = |msg: String| Error::Format {
            path: path.to_path_buf(),
            location: format!("joint `{}`", tree.joints[joints[0]].name),
            msg: format!("analytic leg IK needs a hip(x)–thigh(y)–calf(y) chain: {msg}"),
        };
        let chain = tree.chain(foot);
        let moving: Vec<usize> = chain.iter().copied().filter(|&j| tree.joints[j].kind != JointKind::Fixed).collect();
        if moving.len() < 3 || moving[moving.len() - 3..] != joints {
            return Err(unsupported("the foot is not carried by these three joints".into()));
        }
        let axes = [DVec3::X, DVec3::Y, DVec3::Y];
        for (k, &j) in joints.iter().enumerate() {
            if (tree.joints[j].axis - axes[k]).length() > 1e-9 {
                return Err(unsupported(format!("`{}` axis is {:?}", tree.joints[j].name, tree.joints[j].axis)));
            }
        }
        // Fixed frames after the calf joint fold into the foot point; before the hip into `hip`.
        let calf_pos = chain.iter().position(|&j| j == joints[2]).unwrap_or(0);
        let mut foot_frame = Frame::IDENTITY;
        for &j in &chain[calf_pos + 1..] {
            foot_frame = foot_frame.mul(&tree.joints[j].origin);
        }
        let hip_pos = chain.iter().position(|&j| j == joints[0]).unwrap_or(0);
        let mut hip_frame = Frame::IDENTITY;
        for &j in &chain[..hip_pos] {
            hip_frame = hip_frame.mul(&tree.joint_transform(j, 0.0));
        }
        hip_frame = hip_frame.mul(&tree.joints[joints[0]].origin);
        for (f, what) in [(&hip_frame, "hip"), (&tree.joints[joints[1]].origin, "thigh"), (&tree.joints[joints[2]].origin, "calf")] {
            if f.rot.angle_between(DQuat::IDENTITY) > 1e-9 {
                return Err(unsupported(format!("the {what} joint origin is rotated")));
            }
        }
        let lim = |k: usize| tree.joints[joints[k]].limits;
        Ok(LegGeometry {
            hip: hip_frame.pos,
            thigh: tree.joints[joints[1]].origin.pos,
            knee: tree.joints[joints[2]].origin.pos,
            foot: foot_frame.pos,
            limits: [lim(0), lim(1), lim(2)],
        })
    }

    /// Foot position in the base frame for joint angles `q = [hip, thigh, calf]`, rad.
    pub fn fk(&self, q: [f64; 3]) -> DVec3 {
        let calf = DQuat::from_rotation_y(q[2]) * self.foot + self.knee;
        let thigh = DQuat::from_rotation_y(q[1]) * calf + self.thigh;
        self.hip + DQuat::from_rotation_x(q[0]) * thigh
    }

    /// Joint angles `[hip, thigh, calf]` (rad) that put the foot at `target` (base frame, m).
    /// Picks the knee-bent solution that lies within the joint limits. Errors (naming
    /// `leg`) when the target is out of reach or no solution fits the limits.
    pub fn ik(&self, target: DVec3, leg: &str) -> Result<[f64; 3]> {
        let fail = |msg: String| {
            Error::invalid("leg IK", format!("leg {leg}: foot target ({:.4}, {:.4}, {:.4}) m: {msg}", target.x, target.y, target.z))
        };
        if !target.is_finite() {
            return Err(fail("target is not finite".into()));
        }
        let p = target - self.hip;
        // Lateral offset that the abduction rotation carries: constant in the thigh plane.
        let d = self.thigh.y + self.knee.y + self.foot.y;
        let r2 = p.y * p.y + p.z * p.z - d * d;
        if r2 < 0.0 {
            return Err(fail(format!("closer than {:.4} m to the abduction axis", d.abs())));
        }
        let (k, f) = ((self.knee.z, self.knee.x), (self.foot.z, self.foot.x));
        let (lk, lf) = (k.0.hypot(k.1), f.0.hypot(f.1));
        let (ak, af) = (k.1.atan2(k.0), f.1.atan2(f.0));
        let mut best: Option<[f64; 3]> = None;
        let mut reach_err = None;
        // Foot below the abduction axis first (the usual stance), then above it.
        'search: for wz in [-r2.sqrt(), r2.sqrt()] {
            let q0 = p.z.atan2(p.y) - wz.atan2(d);
            // Sagittal plane, coordinates (z, x): Ry(θ) is a standard rotation by θ there.
            let v = (wz - self.thigh.z, p.x - self.thigh.x);
            let lv2 = v.0 * v.0 + v.1 * v.1;
            let c = (lv2 - lk * lk - lf * lf) / (2.0 * lk * lf);
            if !(-1.0..=1.0).contains(&c) {
                reach_err.get_or_insert(format!(
                    "thigh-to-foot distance {:.4} m outside [{:.4}, {:.4}] m",
                    lv2.sqrt(),
                    (lk - lf).abs(),
                    lk + lf
                ));
                continue;
            }
            for s in [-1.0, 1.0] {
                let q2 = wrap(s * c.acos() - af + ak);
                let rf = rot2(f, q2);
                let w = (k.0 + rf.0, k.1 + rf.1);
                let q1 = v.1.atan2(v.0) - w.1.atan2(w.0);
                let q = [fit(wrap(q0), self.limits[0]), fit(wrap(q1), self.limits[1]), fit(q2, self.limits[2])];
                if (0..3).all(|i| q[i] >= self.limits[i][0] - 1e-9 && q[i] <= self.limits[i][1] + 1e-9) {
                    best = Some(q);
                    break 'search;
                }
            }
            reach_err = Some("reachable, but no solution within the joint limits".into());
        }
        if let (None, Some(e)) = (&best, &reach_err)
            && e.starts_with("thigh")
        {
            return Err(fail(e.clone()));
        }
        best.ok_or_else(|| fail("reachable, but no solution within the joint limits".into()))
    }
}

fn rot2(u: (f64, f64), t: f64) -> (f64, f64) {
    let (s, c) = t.sin_cos();
    (u.0 * c - u.1 * s, u.0 * s + u.1 * c)
}

fn wrap(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = a % two_pi;
    if a > std::f64::consts::PI {
        a -= two_pi;
    } else if a <= -std::f64::consts::PI {
        a += two_pi;
    }
    a
}

/// Shifts `a` by ±2π into `limits` when that makes it fit (limits may span more than π).
fn fit(a: f64, limits: [f64; 2]) -> f64 {
    for cand in [a, a + std::f64::consts::TAU, a - std::f64::consts::TAU] {
        if cand >= limits[0] - 1e-9 && cand <= limits[1] + 1e-9 {
            return cand;
        }
    }
    a
}
