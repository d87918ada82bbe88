//! Loader tests: the lenient XML pass, each fixed-joint merge case on small hand-written URDFs,
//! mesh paths, a never-panics property test, and the robot files from the field (copies shipped
//! in `assets/robots/`): mass, merged inertia, foot FK against a second implementation, and the
//! 30 s stand test with each robot's own pose and gains.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d_urdf::urdf_rs;

use super::urdf::sanitize;
use super::*;

const INERTIA: &str = r#"<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>"#;

fn link(name: &str, mass: f64, xyz: &str, extra: &str) -> String {
    format!(r#"<link name="{name}"><inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{mass}"/>{INERTIA}</inertial>{extra}</link>"#)
}

fn joint(name: &str, kind: &str, parent: &str, child: &str, xyz: &str, rpy: &str) -> String {
    let moving = if kind == "fixed" { "" } else { r#"<axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="10"/>"# };
    format!(
        r#"<joint name="{name}" type="{kind}"><origin xyz="{xyz}" rpy="{rpy}"/><parent link="{parent}"/><child link="{child}"/>{moving}</joint>"#
    )
}

/// A one-joint robot: `base` —revolute `j`→ `leg`, plus `extra` links and joints.
fn robot(base: &str, extra: &str) -> String {
    format!(
        r#"<robot name="t">{base}{}{}{extra}</robot>"#,
        link("leg", 0.5, "0 0 -0.1", ""),
        joint("j", "revolute", "base", "leg", "0 0 0", "0 0 0")
    )
}

fn cfg1() -> RobotConfig {
    RobotConfig { joints: vec!["j".into()], feet: vec!["leg".into()], default_pose: vec![0.0], ..RobotConfig::default() }
}

fn load(text: &str, cfg: &RobotConfig) -> Result<Robot, crate::Error> {
    Robot::from_urdf_str(text, Path::new("/nonexistent/dir/t.urdf"), cfg)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn several_materials_per_visual_load_and_the_first_is_kept() {
    let vis = r#"<visual><geometry><box size="0.1 0.1 0.1"/></geometry><material name="red"><color rgba="1 0 0 1"/></material><material name="blue"/><unknown_tag foo="1"/></visual>"#;
    let text = robot(&link("base", 2.0, "0 0 0", vis), "");
    let r = load(&text, &cfg1()).expect("several <material> tolerated");
    assert_eq!(r.urdf.links[0].visual[0].material.as_ref().map(|m| m.name.as_str()), Some("red"));
    assert!(r.warnings.iter().any(|w| w.contains("material")), "{:?}", r.warnings);
    // A material without a name, an empty geometry, a visual without geometry.
    let odd = r#"<visual><geometry/><material><color rgba="1 1 1 1"/></material></visual><visual><origin xyz="0 0 0"/></visual>"#;
    let r = load(&robot(&link("base", 2.0, "0 0 0", odd), ""), &cfg1()).expect("odd visuals tolerated");
    assert_eq!(r.urdf.links[0].visual.len(), 1);
}

#[test]
fn massless_root_fixed_to_massive_child_becomes_one_body() {
    // legged_gym layout: massless `base` —fixed→ `trunk` (mass) —revolute→ `leg`.
    let text = format!(
        r#"<robot name="t"><link name="base"/>{}{}{}{}</robot>"#,
        link("trunk", 4.0, "0.01 0 0", r#"<collision><geometry><box size="0.3 0.2 0.1"/></geometry></collision>"#),
        joint("floating_base", "fixed", "base", "trunk", "0 0 0", "0 0 0"),
        link("leg", 0.5, "0 0 -0.1", ""),
        joint("j", "revolute", "trunk", "leg", "0.2 0 0", "0 0 0"),
    );
    let r = load(&text, &cfg1()).expect("massless root merges with its child");
    let p = &r.physics;
    assert_eq!(p.robot.links.len(), 2);
    assert_eq!(p.robot.links[0].name, "base");
    assert_eq!(p.robot.links[0].inertial.mass.value, 4.0);
    assert_eq!(p.robot.links[0].collision.len(), 1);
    assert_eq!(p.robot.joints[0].parent.link, "base");
    assert_eq!(r.tree.links[p.body_links[0]], "base");
    assert_eq!(p.link_body[r.tree.link("trunk").unwrap()], 0);
    assert!((r.total_mass - 4.5).abs() < 1e-12);
}

#[test]
fn fixed_chain_of_three_links_sums_mass_and_combines_inertia() {
    // base —revolute→ a —fixed→ b —fixed→ c, with rotated origins.
    let extra = [
        link("b", 0.2, "0 0.01 0", r#"<collision><origin xyz="0 0 -0.02"/><geometry><sphere radius="0.02"/></geometry></collision>"#),
        joint("ab", "fixed", "leg", "b", "0.1 0 -0.2", "0 0.3 0"),
        link("c", 0.3, "0.02 0 0", ""),
        joint("bc", "fixed", "b", "c", "0 0.05 -0.05", "0.2 0 0.4"),
    ]
    .concat();
    let r = load(&robot(&link("base", 2.0, "0 0 0", ""), &extra), &cfg1()).expect("loads");
    let p = &r.physics;
    assert_eq!(p.robot.links.len(), 2, "leg, b and c merge");
    let body = p.body_mass(1);
    assert!((body.mass - 1.0).abs() < 1e-12, "0.5 + 0.2 + 0.3 = {}", body.mass);
    // Direct computation: every link's inertial placed by the FK frames of the full tree.
    let frames = r.link_frames(&[0.0]);
    let leg = r.tree.link("leg").unwrap();
    let inv = frames[leg].rot.inverse();
    let parts: Vec<MassProps> = ["leg", "b", "c"]
        .iter()
        .map(|n| {
            let l = r.tree.link(n).unwrap();
            let rel = kinematics::Frame { rot: inv * frames[l].rot, pos: inv * (frames[l].pos - frames[leg].pos) };
            let link = r.urdf.links.iter().find(|x| x.name == *n).unwrap();
            MassProps::of_inertial(&link.inertial, &rel)
        })
        .collect();
    let com = parts.iter().map(|x| x.com * x.mass).sum::<rapier3d::glamx::DVec3>() / 1.0;
    assert!((body.com - com).length() < 1e-12);
    // I = Σ Rᵢ Iᵢ Rᵢᵀ + mᵢ (|dᵢ|² E − dᵢ dᵢᵀ), written out here independently of `combine`.
    for a in 0..3 {
        for b in 0..3 {
            let mut want = 0.0;
            for x in &parts {
                let d = (x.com - com).to_array();
                let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                want += x.inertia[a][b] + x.mass * (if a == b { dd } else { 0.0 } - d[a] * d[b]);
            }
            assert!(close(body.inertia[a][b], want, 1e-9), "I[{a}][{b}] {} vs {want}", body.inertia[a][b]);
        }
    }
    // The sphere of `b` sits where the tree puts it.
    let c = &p.robot.links[1].collision[0];
    let want = frames[r.tree.link("b").unwrap()].apply(rapier3d::glamx::DVec3::new(0.0, 0.0, -0.02));
    let got = frames[leg].apply(kinematics::Frame::from_urdf(&c.origin).pos);
    assert!((want - got).length() < 1e-12, "{want:?} vs {got:?}");
    // Frames stay addressable after the merge.
    assert!(r.tree.link("c").is_some());
}

#[test]
fn collision_only_link_is_carried_into_its_parent() {
    let extra = [
        r#"<link name="shoulder"><collision><origin rpy="1.5708 0 0"/><geometry><cylinder length="0.03" radius="0.04"/></geometry></collision></link>"#.to_string(),
        joint("hip_fixed", "fixed", "leg", "shoulder", "0 0.08 0", "0 0 0"),
    ]
    .concat();
    let r = load(&robot(&link("base", 2.0, "0 0 0", ""), &extra), &cfg1()).expect("loads");
    let legb = &r.physics.robot.links[1];
    assert_eq!(legb.name, "leg");
    assert_eq!(legb.collision.len(), 1);
    assert!((legb.collision[0].origin.xyz.0[1] - 0.08).abs() < 1e-12);
    assert_eq!(legb.inertial.mass.value, 0.5, "a massless link leaves the inertial untouched");
}

#[test]
fn dont_collapse_frames_stay_addressable_as_feet() {
    // The foot link (with mass and a sphere) on a dont_collapse fixed joint: physically merged
    // into the calf, still the named foot frame for FK and the foot collider for contacts.
    let foot = link("FR_foot", 0.04, "0 0 0", r#"<collision><geometry><sphere radius="0.02"/></geometry></collision>"#);
    let j = joint("FR_foot_joint", "fixed", "leg", "FR_foot", "0 0 -0.2", "0 0 0")
        .replace("type=\"fixed\"", "type=\"fixed\" dont_collapse=\"true\"");
    let cfg = RobotConfig { feet: vec!["FR_foot".into()], ..cfg1() };
    let r = load(&robot(&link("base", 2.0, "0 0 0", ""), &(foot + &j)), &cfg).expect("loads");
    assert_eq!(r.feet_positions(&[0.0])[0], [0.0, 0.0, -0.2]);
    assert!((r.physics.body_mass(1).mass - 0.54).abs() < 1e-12);
}

#[test]
fn missing_visual_mesh_warns_missing_collision_mesh_errors_naming_the_file() {
    let vis = r#"<visual><geometry><mesh filename="package://pkg/meshes/trunk.dae"/></geometry></visual>"#;
    let r = load(&robot(&link("base", 2.0, "0 0 0", vis), ""), &cfg1()).expect("a missing visual mesh is not an error");
    assert!(r.warnings.iter().any(|w| w.contains("trunk.dae") && w.contains("not found")), "{:?}", r.warnings);
    let col = r#"<collision><geometry><mesh filename="../meshes/trunk_collision.stl"/></geometry></collision>"#;
    let e = load(&robot(&link("base", 2.0, "0 0 0", col), ""), &cfg1()).expect_err("a missing collision mesh is").to_string();
    assert!(e.contains("t.urdf") && e.contains("link `base`") && e.contains("trunk_collision.stl") && e.contains("not found"), "{e}");
}

/// A unit cube as ASCII STL.
fn cube_stl() -> String {
    let v = |i: u32| [(i & 1) as f32 - 0.5, ((i >> 1) & 1) as f32 - 0.5, ((i >> 2) & 1) as f32 - 0.5];
    let tris = [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    let mut s = String::from("solid cube\n");
    for t in tris {
        s += "facet normal 0 0 0\nouter loop\n";
        for i in t {
            let p = v(i);
            s += &format!("vertex {} {} {}\n", p[0], p[1], p[2]);
        }
        s += "endloop\nendfacet\n";
    }
    s + "endsolid cube\n"
}

#[test]
fn package_paths_resolve_and_collision_meshes_become_convex_hulls() {
    let dir = std::env::temp_dir().join(format!("legged-rl-urdf-{}", std::process::id()));
    let meshes = dir.join("my_pkg").join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    std::fs::write(meshes.join("box.stl"), cube_stl()).unwrap();
    let col = r#"<collision><geometry><mesh filename="package://my_pkg/meshes/box.stl" scale="0.2 0.2 0.2"/></geometry></collision>"#;
    let text = robot(&link("base", 2.0, "0 0 0", col), "");
    let cfg = RobotConfig { package_root: Some(dir.clone()), ..cfg1() };
    let r = Robot::from_urdf_str(&text, &dir.join("urdf").join("t.urdf"), &cfg).expect("mesh found through the package root");
    let urdf_rs::Geometry::Mesh { filename, .. } = &r.physics.robot.links[0].collision[0].geometry else { panic!("mesh") };
    assert!(Path::new(filename).is_file(), "{filename}");
    // Without a package root, the ROS layout `<pkg>/urdf/robot.urdf` finds it too.
    let r2 = Robot::from_urdf_str(&text, &dir.join("my_pkg").join("urdf").join("t.urdf"), &cfg1()).expect("found beside the package");
    assert!(r2.warnings.is_empty());
    // rapier's loader turns it into a convex hull.
    let opts = rapier3d_urdf::UrdfLoaderOptions {
        mesh_converter: Some(rapier3d::prelude::MeshConverter::ConvexHull),
        squeeze_empty_fixed_links: false,
        ..Default::default()
    };
    let ur = rapier3d_urdf::UrdfRobot::from_robot(&r.physics.robot, opts, Path::new("/"));
    let shape = ur.links[0].colliders[0].collider.shape();
    let hull = shape.as_convex_polyhedron().expect("a convex hull");
    assert_eq!(hull.points().len(), 8);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Random URDF-shaped XML: element soup from the URDF vocabulary with random attributes,
/// nesting, duplicates, truncation and byte noise. Loading must return `Ok` or `Err`, never
/// panic.
#[test]
fn random_urdf_shaped_xml_never_panics() {
    const TAGS: [&str; 18] = [
        "link",
        "joint",
        "visual",
        "collision",
        "inertial",
        "origin",
        "mass",
        "inertia",
        "geometry",
        "box",
        "sphere",
        "cylinder",
        "mesh",
        "material",
        "color",
        "parent",
        "child",
        "limit",
    ];
    const ATTRS: [&str; 12] = ["name", "type", "xyz", "rpy", "value", "size", "radius", "length", "filename", "link", "lower", "effort"];
    const VALUES: [&str; 14] = [
        "",
        "base",
        "FR_hip_joint",
        "FR_foot",
        "fixed",
        "revolute",
        "continuous",
        "0 0 0",
        "1 nan 2",
        "-1",
        "1e308",
        "package://x/y.stl",
        "a b",
        "0.1 0.2 0.3",
    ];
    fn elem(rng: &mut ChaCha8Rng, depth: usize, out: &mut String) {
        let tag = TAGS[rng.random_range(0..TAGS.len())];
        out.push('<');
        out.push_str(tag);
        for _ in 0..rng.random_range(0..4) {
            let a = ATTRS[rng.random_range(0..ATTRS.len())];
            let v = VALUES[rng.random_range(0..VALUES.len())];
            out.push_str(&format!(" {a}=\"{v}\""));
        }
        if depth > 3 || rng.random_bool(0.3) {
            out.push_str("/>");
            return;
        }
        out.push('>');
        for _ in 0..rng.random_range(0..4) {
            elem(rng, depth + 1, out);
        }
        out.push_str(&format!("</{tag}>"));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let valid = robot(&link("base", 2.0, "0 0 0", ""), "");
    for case in 0..600 {
        let mut s = String::from("<robot name=\"r\">");
        if rng.random_bool(0.5) {
            s.push_str(&valid[16..valid.len() - 8]);
        }
        for _ in 0..rng.random_range(0..6) {
            elem(&mut rng, 0, &mut s);
        }
        s.push_str("</robot>");
        match rng.random_range(0..4) {
            0 => s.truncate(rng.random_range(0..s.len())),
            1 => {
                let mut b = s.into_bytes();
                for _ in 0..3 {
                    let i = rng.random_range(0..b.len());
                    b[i] = b"<>/\"= x"[rng.random_range(0..7)];
                }
                s = String::from_utf8_lossy(&b).into_owned();
            }
            _ => {}
        }
        while !s.is_char_boundary(s.len()) {
            s.pop();
        }
        let _ = sanitize(&s);
        for cfg in [RobotConfig::default(), RobotConfig::for_urdf("r.urdf"), cfg1()] {
            let _ = Robot::from_urdf_str(&s, Path::new("r.urdf"), &cfg);
        }
        let _ = case;
    }
}

// ---------------------------------------------------------------- robot files from the field

/// The shipped copies of the files in `../shared/data/robots/`, by their TOMLs.
const FIELD_ROBOTS: [&str; 2] = ["assets/robots/unitree_go2_description.toml", "assets/robots/legged_gym_a1.toml"];

fn field_robot(toml: &str) -> (RobotConfig, Robot) {
    let cfg = RobotConfig::from_file(Path::new(toml)).unwrap_or_else(|e| panic!("{toml}: {e}"));
    let robot = Robot::load(&cfg).unwrap_or_else(|e| panic!("{toml}: {e}"));
    (cfg, robot)
}

/// The `<mass value>` of every `<link>` (comments skipped), read from the text without urdf-rs.
fn masses_in_text(text: &str) -> f64 {
    let mut s = String::new();
    let mut rest = text;
    while let Some(i) = rest.find("<!--") {
        s.push_str(&rest[..i]);
        rest = rest[i..].find("-->").map_or("", |j| &rest[i + j + 3..]);
    }
    s.push_str(rest);
    s.split("<mass").skip(1).map(|m| m.split('"').nth(1).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN)).sum()
}

type M4 = [[f64; 4]; 4];

fn mat_mul(a: &M4, b: &M4) -> M4 {
    let mut o = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            o[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    o
}

/// The URDF origin as a homogeneous matrix, `R = Rz(y)·Ry(p)·Rx(r)` written out.
fn origin_matrix(xyz: [f64; 3], rpy: [f64; 3]) -> M4 {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, xyz[0]],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, xyz[1]],
        [-sp, cp * sr, cp * cr, xyz[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Rotation by `q` about unit `axis` (Rodrigues).
fn axis_matrix(axis: [f64; 3], q: f64) -> M4 {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let [x, y, z] = axis.map(|a| a / n);
    let (s, c) = q.sin_cos();
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y, 0.0],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x, 0.0],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Foot position in the root frame by walking from the foot up to the root through the URDF
/// joints, composing `origin · motion(q)` by hand.
fn foot_by_hand(urdf: &urdf_rs::Robot, foot: &str, q: &std::collections::HashMap<String, f64>) -> [f64; 3] {
    let mut chain = Vec::new();
    let mut l = foot.to_string();
    while let Some(j) = urdf.joints.iter().find(|j| j.child.link == l) {
        chain.push(j);
        l = j.parent.link.clone();
    }
    let mut m = origin_matrix([0.0; 3], [0.0; 3]);
    for j in chain.iter().rev() {
        m = mat_mul(&m, &origin_matrix(j.origin.xyz.0, j.origin.rpy.0));
        if j.joint_type != urdf_rs::JointType::Fixed {
            m = mat_mul(&m, &axis_matrix(j.axis.xyz.0, q.get(&j.name).copied().unwrap_or(0.0)));
        }
    }
    [m[0][3], m[1][3], m[2][3]]
}

#[test]
fn field_robots_load_with_their_mass() {
    for toml in FIELD_ROBOTS {
        let (cfg, r) = field_robot(toml);
        let text = std::fs::read_to_string(super::robot::resolve_path(&cfg.urdf)).unwrap();
        let want = masses_in_text(&text);
        let merged: f64 = (0..r.physics.robot.links.len()).map(|b| r.physics.body_mass(b).mass).sum();
        println!(
            "{toml}: {} links → {} bodies, {} joints, mass {:.4} kg (text {want:.4} kg), {} warnings",
            r.tree.links.len(),
            r.physics.robot.links.len(),
            r.num_joints(),
            r.total_mass,
            r.warnings.len()
        );
        assert!((r.total_mass - want).abs() < 1e-9, "{toml}: {} vs {want}", r.total_mass);
        assert!((merged - want).abs() < 1e-9, "{toml}: merged bodies {merged} vs {want}");
        assert_eq!(r.num_joints(), 12);
        assert_eq!(r.feet.len(), 4);
        assert!(r.legs.is_some(), "{toml}: analytic leg IK available");
        // Auto-detection from the URDF alone gives the same joint table and feet.
        let auto = Robot::load(&RobotConfig::for_urdf(&cfg.urdf)).unwrap();
        let names = |r: &Robot| r.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&auto), names(&r));
        assert_eq!(auto.feet, r.feet);
    }
}

#[test]
fn field_robots_merged_inertia_equals_direct_computation() {
    for toml in FIELD_ROBOTS {
        let (_, r) = field_robot(toml);
        let frames = r.link_frames(&vec![0.0; r.num_joints()]);
        for (b, &head) in r.physics.body_links.iter().enumerate() {
            let got = r.physics.body_mass(b);
            let inv = frames[head].rot.inverse();
            // Every member link's inertia, rotated by the FK frame (as a matrix) and shifted.
            let members: Vec<usize> = (0..r.tree.links.len()).filter(|&l| r.physics.link_body[l] == b).collect();
            let mut m = 0.0;
            let mut c = [0.0; 3];
            let mut items = Vec::new();
            for &l in &members {
                let li = &r.urdf.links[l].inertial;
                let rel_rot = inv * frames[l].rot;
                let rel_pos = inv * (frames[l].pos - frames[head].pos);
                let o = li.origin.xyz.0;
                let rr = origin_matrix([0.0; 3], li.origin.rpy.0);
                let rm = {
                    let q = rel_rot;
                    let cols = [q * rapier3d::glamx::DVec3::X, q * rapier3d::glamx::DVec3::Y, q * rapier3d::glamx::DVec3::Z];
                    let mut mm = [[0.0; 4]; 4];
                    for i in 0..3 {
                        for j in 0..3 {
                            mm[i][j] = cols[j].to_array()[i];
                        }
                    }
                    mm[3][3] = 1.0;
                    mat_mul(&mm, &rr)
                };
                let com = rel_pos + rel_rot * rapier3d::glamx::DVec3::from_array(o);
                let t = &li.inertia;
                let il = [[t.ixx, t.ixy, t.ixz], [t.ixy, t.iyy, t.iyz], [t.ixz, t.iyz, t.izz]];
                let mut ib = [[0.0; 3]; 3];
                for i in 0..3 {
                    for j in 0..3 {
                        ib[i][j] = (0..3).flat_map(|k| (0..3).map(move |n| (k, n))).map(|(k, n)| rm[i][k] * il[k][n] * rm[j][n]).sum();
                    }
                }
                m += li.mass.value;
                for k in 0..3 {
                    c[k] += li.mass.value * com.to_array()[k];
                }
                items.push((li.mass.value, com.to_array(), ib));
            }
            if m > 0.0 {
                c = c.map(|v| v / m);
            }
            assert!(close(got.mass, m, 1e-12), "{toml} body {b}: mass {} vs {m}", got.mass);
            if m == 0.0 {
                continue;
            }
            for k in 0..3 {
                assert!((got.com.to_array()[k] - c[k]).abs() < 1e-9, "{toml} body {b}: com {:?} vs {c:?}", got.com);
            }
            for i in 0..3 {
                for j in 0..3 {
                    let want: f64 = items
                        .iter()
                        .map(|(mi, ci, ib)| {
                            let d = [ci[0] - c[0], ci[1] - c[1], ci[2] - c[2]];
                            let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                            ib[i][j] + mi * (if i == j { dd } else { 0.0 } - d[i] * d[j])
                        })
                        .sum();
                    assert!((got.inertia[i][j] - want).abs() < 1e-9, "{toml} body {b} I[{i}][{j}] {} vs {want}", got.inertia[i][j]);
                }
            }
        }
    }
}

#[test]
fn field_robots_foot_fk_matches_hand_composition_at_random_poses() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for toml in FIELD_ROBOTS {
        let (_, r) = field_robot(toml);
        for _ in 0..50 {
            let q: Vec<f32> = r.joints.iter().map(|j| rng.random_range(j.limits[0]..=j.limits[1])).collect();
            let by_name = r.joints.iter().zip(&q).map(|(j, &v)| (j.name.clone(), v as f64)).collect();
            for (k, p) in r.feet_positions(&q).iter().enumerate() {
                let want = foot_by_hand(&r.urdf, &r.tree.links[r.feet[k]], &by_name);
                for a in 0..3 {
                    assert!((p[a] as f64 - want[a]).abs() < 1e-5, "{toml} foot {k} at {q:?}: {p:?} vs {want:?}");
                }
            }
        }
    }
}

#[test]
fn field_robots_foot_colliders_sit_on_the_foot_frames() {
    for toml in FIELD_ROBOTS {
        let (cfg, _) = field_robot(toml);
        let sim = QuadrupedSim::new(SimConfig { robot: cfg, ..SimConfig::default() }, 0).unwrap_or_else(|e| panic!("{toml}: {e}"));
        let feet = sim.robot().feet_positions(&sim.default_pose());
        let b = sim.base_state();
        for (k, &h) in sim.foot_colliders.iter().enumerate() {
            let c = &sim.state.colliders[h];
            let body = &sim.state.bodies[c.parent().unwrap()];
            let pos = (*body.position() * *c.position_wrt_parent().unwrap()).translation;
            let want = b.position + b.orientation * Vec3::from_array(feet[k]);
            assert!((pos - want).length() < 0.003, "{toml} foot {k}: collider {pos:?} vs frame {want:?}");
        }
    }
}

#[test]
#[cfg_attr(debug_assertions, ignore = "30 s of physics: run with --release")]
fn field_robots_stand_30s_with_their_own_pose_and_gains() {
    for toml in FIELD_ROBOTS {
        let (cfg, _) = field_robot(toml);
        super::tests::stand_30s(SimConfig { robot: cfg, ..SimConfig::default() }, toml);
    }
}

/// The originals in `../shared/data/robots/` load like the shipped copies (skipped on a clean
/// checkout without them).
#[test]
fn shared_originals_load_when_present() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/robots");
    for f in ["unitree_go2_description.urdf", "legged_gym_a1.urdf"] {
        let p = dir.join(f);
        if !p.exists() {
            eprintln!("skipping {}: not present (the shipped copies in assets/robots are tested instead)", p.display());
            continue;
        }
        let r = Robot::load(&RobotConfig::for_urdf(&p)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(r.num_joints(), 12);
    }
}
