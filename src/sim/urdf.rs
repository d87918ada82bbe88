//! URDF files as they are exported in the field: a lenient pass over the XML before urdf-rs
//! reads it ([`sanitize`]), mesh paths (`package://`, relative) resolved against a package root
//! ([`resolve_mesh`]), and the merge of fixed-joint chains into the rigid bodies the physics
//! simulates ([`PhysicsModel::merge`]).
//!
//! The merge is what Isaac Gym calls `collapse_fixed_joints` and MuJoCo `fusestatic`: every link
//! hanging on a fixed joint joins its parent's body; masses add up, inertias are combined about
//! the merged centre of mass (parallel-axis theorem), collision and visual shapes move to the
//! body with their poses composed. The full link tree stays in [`KinematicTree`], so every
//! named frame (feet, IMU, `dont_collapse` frames) remains addressable for kinematics and
//! sensors; only the physics sees one body per group.

use std::path::{Path, PathBuf};

use rapier3d::glamx::{DQuat, DVec3, EulerRot};
use rapier3d_urdf::urdf_rs;

use super::kinematics::{Frame, JointKind, KinematicTree};

// ---------------------------------------------------------------- lenient XML

/// One node of the small XML tree [`sanitize`] works on; text is kept verbatim.
enum Node {
    /// Text, comments, processing instructions, CDATA, DOCTYPE: copied as they are.
    Raw(String),
    /// An element: its start tag verbatim, its children, its end tag (empty if self-closing).
    Elem { name: String, start: String, children: Vec<Node>, end: String },
}

/// Children that urdf-rs reads at most once, per parent element.
fn single_children(parent: &str) -> &'static [&'static str] {
    match parent {
        "visual" => &["origin", "geometry", "material"],
        "collision" => &["origin", "geometry"],
        "link" => &["inertial"],
        "inertial" => &["origin", "mass", "inertia"],
        "joint" => &["origin", "parent", "child", "axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"],
        _ => &[],
    }
}

/// Parses `s` into nodes; `None` when the XML is not well-formed enough for this reader (the
/// caller then hands the original text to urdf-rs, whose error names the problem).
fn parse_nodes(s: &str) -> Option<Vec<Node>> {
    let mut stack: Vec<(String, String, Vec<Node>)> = Vec::new();
    let mut top: Vec<Node> = Vec::new();
    let mut rest = s;
    fn push(stack: &mut [(String, String, Vec<Node>)], top: &mut Vec<Node>, n: Node) {
        match stack.last_mut() {
            Some(p) => p.2.push(n),
            None => top.push(n),
        }
    }
    while !rest.is_empty() {
        let Some(lt) = rest.find('<') else {
            push(&mut stack, &mut top, Node::Raw(rest.to_string()));
            break;
        };
        if lt > 0 {
            push(&mut stack, &mut top, Node::Raw(rest[..lt].to_string()));
            rest = &rest[lt..];
        }
        let raw_until = |pat: &str| rest.find(pat).map(|i| i + pat.len());
        let special = if rest.starts_with("<!--") {
            Some(raw_until("-->")?)
        } else if rest.starts_with("<![CDATA[") {
            Some(raw_until("]]>")?)
        } else if rest.starts_with("<?") {
            Some(raw_until("?>")?)
        } else if rest.starts_with("<!") {
            Some(raw_until(">")?)
        } else {
            None
        };
        if let Some(n) = special {
            push(&mut stack, &mut top, Node::Raw(rest[..n].to_string()));
            rest = &rest[n..];
            continue;
        }
        // A tag: find its end outside quoted attribute values.
        let mut quote: Option<char> = None;
        let mut end = None;
        for (i, c) in rest.char_indices().skip(1) {
            match (quote, c) {
                (Some(q), c) if c == q => quote = None,
                (Some(_), _) => {}
                (None, '"' | '\'') => quote = Some(c),
                (None, '>') => {
                    end = Some(i + 1);
                    break;
                }
                _ => {}
            }
        }
        let end = end?;
        let tag = &rest[..end];
        rest = &rest[end..];
        if let Some(body) = tag.strip_prefix("</") {
            let name = body.trim_end_matches('>').trim();
            let (open, start, children) = stack.pop()?;
            if open != name {
                return None;
            }
            push(&mut stack, &mut top, Node::Elem { name: open, start, children, end: tag.to_string() });
        } else {
            let inner = &tag[1..tag.len() - 1];
            let name: String = inner.chars().take_while(|c| !c.is_whitespace() && *c != '/').collect();
            if name.is_empty() {
                return None;
            }
            if inner.ends_with('/') {
                push(&mut stack, &mut top, Node::Elem { name, start: tag.to_string(), children: Vec::new(), end: String::new() });
            } else {
                stack.push((name, tag.to_string(), Vec::new()));
            }
        }
    }
    if stack.is_empty() { Some(top) } else { None }
}

fn write_nodes(nodes: &[Node], out: &mut String) {
    for n in nodes {
        match n {
            Node::Raw(s) => out.push_str(s),
            Node::Elem { start, children, end, .. } => {
                out.push_str(start);
                write_nodes(children, out);
                out.push_str(end);
            }
        }
    }
}

fn has_attr(tag: &str, attr: &str) -> bool {
    tag.split(|c: char| c.is_whitespace()).any(|w| w.starts_with(attr) && w[attr.len()..].trim_start().starts_with('='))
}

fn clean(parent: Option<&str>, nodes: &mut Vec<Node>, notes: &mut Vec<String>) {
    let singles = parent.map_or(&[][..], single_children);
    let mut seen: Vec<String> = Vec::new();
    let mut k = 0;
    while k < nodes.len() {
        let mut drop = false;
        if let Node::Elem { name, start, children, end } = &mut nodes[k] {
            let p = parent.unwrap_or("");
            if singles.contains(&name.as_str()) {
                if seen.contains(name) {
                    notes.push(format!("<{p}> has several <{name}>: kept the first"));
                    drop = true;
                } else {
                    seen.push(name.clone());
                }
            }
            // urdf-rs needs a name on every <material>; exported files sometimes leave it out.
            if !drop && name == "material" && !has_attr(start, "name") {
                let at = name.len() + 1;
                start.insert_str(at, " name=\"\"");
            }
            if !drop && (name == "visual" || name == "collision") {
                let has_geometry = children.iter().any(|c| matches!(c, Node::Elem { name, .. } if name == "geometry"));
                if !has_geometry {
                    notes.push(format!("<{name}> without <geometry> in <{p}>: ignored"));
                    drop = true;
                }
            }
            if !drop && name == "geometry" && !children.iter().any(|c| matches!(c, Node::Elem { .. })) {
                // An empty <geometry/>: a zero box, which no collider is built from.
                if end.is_empty() {
                    *start = format!("{}>", start.trim_end_matches('>').trim_end_matches('/'));
                    *end = "</geometry>".into();
                }
                children.push(Node::Raw("<box size=\"0 0 0\"/>".into()));
            }
            if !drop {
                let me = name.clone();
                clean(Some(&me), children, notes);
            }
        }
        if drop {
            nodes.remove(k);
        } else {
            k += 1;
        }
    }
}

/// Rewrites URDF text so that urdf-rs accepts what exported files contain beyond the spec:
/// repeated single elements (several `<material>` in one `<visual>`, two `<origin>`, …: the
/// first is kept), `<material>` without a name, empty `<geometry/>`, `<visual>`/`<collision>`
/// without geometry (dropped). Unknown elements are left alone (urdf-rs ignores them). Returns
/// the text and one note per change. XML this reader cannot follow comes back unchanged.
pub fn sanitize(text: &str) -> (String, Vec<String>) {
    let Some(mut nodes) = parse_nodes(text) else { return (text.to_string(), Vec::new()) };
    let mut notes = Vec::new();
    for n in &mut nodes {
        if let Node::Elem { name, children, .. } = n
            && name == "robot"
        {
            clean(Some("robot"), children, &mut notes);
        }
    }
    notes.sort();
    notes.dedup();
    let mut out = String::with_capacity(text.len());
    write_nodes(&nodes, &mut out);
    (out, notes)
}

// ---------------------------------------------------------------- mesh paths

/// Where the file named by a URDF `<mesh filename>` is: `package://pkg/rest` is looked up as
/// `ROOT/pkg/rest`, `ROOT/rest` for the package root `ROOT` (when given), then in every
/// ancestor directory of the URDF file that is called `pkg` (the ROS layout
/// `pkg/urdf/robot.urdf`); `file://` and absolute paths as they are; relative paths against the
/// URDF's directory. `None` when no candidate exists.
pub fn resolve_mesh(filename: &str, urdf_dir: &Path, package_root: Option<&Path>) -> Option<PathBuf> {
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(rest) = filename.strip_prefix("package://") {
        let (pkg, inner) = rest.split_once('/').unwrap_or((rest, ""));
        if let Some(root) = package_root {
            candidates.push(root.join(pkg).join(inner));
            candidates.push(root.join(inner));
        }
        for dir in urdf_dir.ancestors() {
            if dir.file_name().is_some_and(|n| n == pkg) {
                candidates.push(dir.join(inner));
            }
            candidates.push(dir.join(pkg).join(inner));
        }
    } else if let Some(abs) = filename.strip_prefix("file://") {
        candidates.push(PathBuf::from(abs));
    } else {
        let p = Path::new(filename);
        if p.is_absolute() {
            candidates.push(p.to_path_buf());
        } else {
            if let Some(root) = package_root {
                candidates.push(root.join(p));
            }
            candidates.push(urdf_dir.join(p));
        }
    }
    candidates.into_iter().find(|c| c.is_file())
}

// ---------------------------------------------------------------- fixed-joint merge

/// The robot as the physics simulates it: one URDF link per rigid body (fixed-joint chains
/// merged into their parent), only moving joints, and the maps back to the full link tree.
#[derive(Clone, Debug)]
pub struct PhysicsModel {
    /// The merged robot handed to rapier's URDF loader: each link is a body named after the
    /// top link of its group; joints are the moving joints, re-expressed in the body frames.
    pub robot: urdf_rs::Robot,
    /// For each body (index into `robot.links`): the tree link whose frame is the body frame.
    pub body_links: Vec<usize>,
    /// For each joint of `robot.joints`: its index in [`KinematicTree::joints`].
    pub body_joints: Vec<usize>,
    /// For each tree link: the body it belongs to.
    pub link_body: Vec<usize>,
    /// For each tree link: its pose in its body's frame (identity for the body's own link).
    pub link_in_body: Vec<Frame>,
}

/// Mass, centre of mass and inertia about it, all in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProps {
    /// kg.
    pub mass: f64,
    /// Centre of mass, m.
    pub com: DVec3,
    /// Inertia tensor about `com`, kg·m², row-major.
    pub inertia: [[f64; 3]; 3],
}

impl MassProps {
    /// The URDF `<inertial>` of a link, expressed in a frame where the link sits at `pose`.
    pub fn of_inertial(i: &urdf_rs::Inertial, pose: &Frame) -> MassProps {
        let local = Frame::from_urdf(&i.origin);
        let f = pose.mul(&local);
        let t = &i.inertia;
        let m = [[t.ixx, t.ixy, t.ixz], [t.ixy, t.iyy, t.iyz], [t.ixz, t.iyz, t.izz]];
        MassProps { mass: i.mass.value, com: f.pos, inertia: rotate(&m, f.rot) }
    }

    /// The combined body: masses summed, centre of mass weighted, inertias moved to the common
    /// centre of mass with the parallel-axis theorem `I += m·(|d|²·E − d·dᵀ)`.
    pub fn combine(parts: &[MassProps]) -> MassProps {
        let mass: f64 = parts.iter().map(|p| p.mass).sum();
        let com = if mass > 0.0 {
            parts.iter().map(|p| p.com * p.mass).sum::<DVec3>() / mass
        } else {
            parts.first().map_or(DVec3::ZERO, |p| p.com)
        };
        let mut inertia = [[0.0; 3]; 3];
        for p in parts {
            let d = (p.com - com).to_array();
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            for r in 0..3 {
                for c in 0..3 {
                    let e = if r == c { d2 } else { 0.0 };
                    inertia[r][c] += p.inertia[r][c] + p.mass * (e - d[r] * d[c]);
                }
            }
        }
        MassProps { mass, com, inertia }
    }

    fn to_inertial(self) -> urdf_rs::Inertial {
        let i = self.inertia;
        urdf_rs::Inertial {
            origin: urdf_rs::Pose { xyz: urdf_rs::Vec3(self.com.to_array()), rpy: urdf_rs::Vec3([0.0; 3]) },
            mass: urdf_rs::Mass { value: self.mass },
            inertia: urdf_rs::Inertia { ixx: i[0][0], ixy: i[0][1], ixz: i[0][2], iyy: i[1][1], iyz: i[1][2], izz: i[2][2] },
        }
    }
}

/// `R · M · Rᵀ` for a symmetric 3×3 `M`.
fn rotate(m: &[[f64; 3]; 3], rot: DQuat) -> [[f64; 3]; 3] {
    let cols = [rot * DVec3::X, rot * DVec3::Y, rot * DVec3::Z];
    let r = |a: usize, b: usize| cols[b].to_array()[a];
    let mut out = [[0.0; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            let mut s = 0.0;
            for k in 0..3 {
                for l in 0..3 {
                    s += r(a, k) * m[k][l] * r(b, l);
                }
            }
            out[a][b] = s;
        }
    }
    out
}

fn is_massless(i: &urdf_rs::Inertial) -> bool {
    let t = &i.inertia;
    i.mass.value == 0.0 && [t.ixx, t.ixy, t.ixz, t.iyy, t.iyz, t.izz].iter().all(|&v| v == 0.0)
}

/// A URDF `<origin>` for `f` (`rpy` with `R = Rz(yaw)·Ry(pitch)·Rx(roll)`).
pub fn to_urdf_pose(f: &Frame) -> urdf_rs::Pose {
    let (yaw, pitch, roll) = f.rot.to_euler(EulerRot::ZYX);
    urdf_rs::Pose { xyz: urdf_rs::Vec3(f.pos.to_array()), rpy: urdf_rs::Vec3([roll, pitch, yaw]) }
}

impl PhysicsModel {
    /// Merges every fixed joint of `urdf` (whose tree is `tree`) into its parent body. Links that
    /// receive nothing with mass keep their `<inertial>` untouched, and joints whose parent link
    /// heads its body keep their `<origin>` untouched, so a file without fixed joints (or with
    /// only empty frame links on them) gives the physics exactly what it gave before the merge.
    pub fn merge(urdf: &urdf_rs::Robot, tree: &KinematicTree) -> PhysicsModel {
        let n = tree.links.len();
        let mut head = vec![usize::MAX; n];
        let mut link_in_body = vec![Frame::IDENTITY; n];
        for &l in &tree.order {
            match tree.parent_joint[l] {
                Some(j) if tree.joints[j].kind == JointKind::Fixed => {
                    let p = tree.joints[j].parent;
                    head[l] = head[p];
                    link_in_body[l] = link_in_body[p].mul(&tree.joints[j].origin);
                }
                _ => head[l] = l,
            }
        }
        let body_links: Vec<usize> = (0..n).filter(|&l| head[l] == l).collect();
        let link_body: Vec<usize> = (0..n).map(|l| body_links.iter().position(|&b| b == head[l]).unwrap_or(0)).collect();
        let mut links = Vec::with_capacity(body_links.len());
        for (b, &hl) in body_links.iter().enumerate() {
            let mut link = urdf.links[hl].clone();
            let mut parts = vec![MassProps::of_inertial(&link.inertial, &Frame::IDENTITY)];
            for l in 0..n {
                if l == hl || link_body[l] != b {
                    continue;
                }
                let src = &urdf.links[l];
                let pose = &link_in_body[l];
                for c in &src.collision {
                    let mut c = c.clone();
                    c.origin = to_urdf_pose(&pose.mul(&Frame::from_urdf(&c.origin)));
                    link.collision.push(c);
                }
                for v in &src.visual {
                    let mut v = v.clone();
                    v.origin = to_urdf_pose(&pose.mul(&Frame::from_urdf(&v.origin)));
                    link.visual.push(v);
                }
                if !is_massless(&src.inertial) {
                    parts.push(MassProps::of_inertial(&src.inertial, pose));
                }
            }
            if parts.len() > 1 {
                link.inertial = MassProps::combine(&parts).to_inertial();
            }
            links.push(link);
        }
        let mut joints = Vec::new();
        let mut body_joints = Vec::new();
        for (ji, tj) in tree.joints.iter().enumerate() {
            if tj.kind == JointKind::Fixed {
                continue;
            }
            let mut j = urdf.joints[ji].clone();
            let p = tj.parent;
            if head[p] != p {
                j.origin = to_urdf_pose(&link_in_body[p].mul(&tj.origin));
                j.parent.link = tree.links[head[p]].clone();
            }
            joints.push(j);
            body_joints.push(ji);
        }
        let robot = urdf_rs::Robot { name: urdf.name.clone(), links, joints, materials: urdf.materials.clone() };
        PhysicsModel { robot, body_links, body_joints, link_body, link_in_body }
    }

    /// Mass properties of body `b` in its own frame.
    pub fn body_mass(&self, b: usize) -> MassProps {
        MassProps::of_inertial(&self.robot.links[b].inertial, &Frame::IDENTITY)
    }
}
