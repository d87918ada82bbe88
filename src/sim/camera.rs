//! A pinhole camera that casts one ray per pixel against a [`QuadrupedSim`]'s scene: the
//! terrain colliders and every robot collider at its current pose. Each pixel yields the hit
//! distance, the surface normal and what was hit ([`Hit`]); [`depth_image`] keeps only the
//! distances, for policies that see depth (beam, parkour).
//!
//! Speed: a robot has ~15 primitive colliders, so those are tested one by one: each ray
//! against each collider's world bounding sphere first (a few multiply-adds), and only the
//! survivors go to parry's exact `cast_ray_and_get_normal`; half-spaces (flat ground, the
//! safety floor) are intersected analytically. Terrain tiles bring hundreds of cuboids and
//! heightfields: [`Scene::new`] puts the terrain's non-half-space colliders in a parry
//! [`Bvh`] (built once per scene, best-first ray traversal). Rows are split over rayon's pool;
//! each pixel is computed alone, so the image is the same whatever the thread count.
//!
//! Pixel convention: pixel `(u, v)` with `u` to the right and `v` downwards, row-major
//! (`index = v·width + u`); the ray goes through the pixel's centre `(u + ½, v + ½)`.

use rapier3d::parry::bounding_volume::Aabb;
use rapier3d::parry::partitioning::{Bvh, BvhBuildStrategy, TraversalAction};
use rapier3d::parry::query::Ray;
use rapier3d::parry::shape::Shape;
use rapier3d::prelude::{Pose, Vector};
use rayon::prelude::*;

use super::world::QuadrupedSim;

/// A pinhole camera. The image's vertical axis is the projection of world `+z` (no roll).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Optical centre, world frame, m.
    pub position: Vector,
    /// Unit viewing direction.
    pub forward: Vector,
    /// Vertical field of view, rad.
    pub fov_y: f32,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
}

impl Camera {
    /// A camera at `position` looking at `target` with a vertical field of view of `fov_y_deg`.
    pub fn look_at(position: Vector, target: Vector, fov_y_deg: f32, width: usize, height: usize) -> Self {
        let d = target - position;
        let forward = if d.length_squared() > 1e-12 { d.normalize() } else { Vector::X };
        Camera { position, forward, fov_y: fov_y_deg.to_radians(), width, height }
    }

    /// A camera at `position` looking along yaw (about `+z`, from `+x`) and pitch (positive
    /// looks down), both rad.
    pub fn from_yaw_pitch(position: Vector, yaw: f32, pitch: f32, fov_y_deg: f32, width: usize, height: usize) -> Self {
        let forward = Vector::new(yaw.cos() * pitch.cos(), yaw.sin() * pitch.cos(), -pitch.sin());
        Camera { position, forward, fov_y: fov_y_deg.to_radians(), width, height }
    }

    /// `(right, up)` unit vectors of the image plane. A camera looking straight up or down
    /// takes world `+y` as its up.
    pub fn basis(&self) -> (Vector, Vector) {
        let f = self.forward;
        let mut right = f.cross(Vector::Z);
        if right.length_squared() < 1e-10 {
            right = f.cross(Vector::Y);
        }
        let right = right.normalize();
        (right, right.cross(f))
    }

    /// Focal length in pixels.
    pub fn focal_px(&self) -> f32 {
        0.5 * self.height as f32 / (0.5 * self.fov_y).tan()
    }

    /// Unit ray through image point `(x, y)` (pixel units, `(0, 0)` = top-left corner).
    pub fn ray_through(&self, x: f32, y: f32) -> Ray {
        let (right, up) = self.basis();
        self.ray_with(right, up, self.focal_px(), x, y)
    }

    fn ray_with(&self, right: Vector, up: Vector, focal: f32, x: f32, y: f32) -> Ray {
        let dx = x - 0.5 * self.width as f32;
        let dy = 0.5 * self.height as f32 - y;
        let dir = (self.forward * focal + right * dx + up * dy).normalize();
        Ray::new(self.position, dir)
    }

    /// Image point `(x, y)` (pixel units) of world point `p`, `None` behind the camera.
    pub fn project(&self, p: Vector) -> Option<(f32, f32)> {
        let (right, up) = self.basis();
        let d = p - self.position;
        let z = d.dot(self.forward);
        if z <= 1e-6 {
            return None;
        }
        let f = self.focal_px();
        Some((0.5 * self.width as f32 + f * d.dot(right) / z, 0.5 * self.height as f32 - f * d.dot(up) / z))
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HitKind {
    /// Nothing within range (sky).
    Nothing,
    /// The terrain.
    Ground,
    /// A robot collider: the URDF link (tree index) of its body and its leg (`None` = trunk).
    Robot {
        /// Link index in [`crate::sim::Robot::tree`].
        link: usize,
        /// Leg 0..4 in leg order (FR, FL, RR, RL), `None` for the trunk.
        leg: Option<usize>,
    },
}

/// One pixel's ray result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the unit ray, m (`f32::INFINITY` when nothing was hit).
    pub distance: f32,
    /// Unit outward surface normal at the hit, world frame (zero when nothing was hit).
    pub normal: Vector,
    /// What was hit.
    pub kind: HitKind,
}

impl Hit {
    /// No hit.
    pub const NONE: Hit = Hit { distance: f32::INFINITY, normal: Vector::ZERO, kind: HitKind::Nothing };
}

enum Geometry<'a> {
    /// Points `x` with `normal·x ≤ offset` are inside.
    HalfSpace {
        normal: Vector,
        offset: f32,
    },
    Shape {
        shape: &'a dyn Shape,
        pose: Pose,
        center: Vector,
        radius: f32,
    },
}

struct Object<'a> {
    geometry: Geometry<'a>,
    kind: HitKind,
}

/// A frozen view of a simulation's geometry (borrowed; build one per frame). Ray queries on
/// it are read-only and thread-safe. `Scene::default()` is empty; [`Scene::push`] adds shapes
/// (tested one by one), [`Scene::push_static`] many static shapes behind a BVH.
#[derive(Default)]
pub struct Scene<'a> {
    objects: Vec<Object<'a>>,
    /// Shapes behind `bvh` (leaf `i` = `indexed[i]`).
    indexed: Vec<Object<'a>>,
    indexed_aabbs: Vec<Aabb>,
    bvh: Option<Bvh>,
}

impl<'a> Scene<'a> {
    /// The terrain and every robot collider of `sim` at their current poses.
    pub fn new(sim: &'a QuadrupedSim) -> Self {
        let mut scene = Scene::default();
        scene.push_static(sim.ground_colliders().map(|c| (c.shape(), *c.position(), HitKind::Ground)));
        for (c, pose, link, leg) in sim.robot_colliders() {
            scene.push(c.shape(), pose, HitKind::Robot { link, leg });
        }
        scene
    }

    /// Adds many static shapes (terrain): half-spaces are tested directly, the others go into a
    /// BVH, rebuilt over all static shapes by this call (so add them in one call).
    pub fn push_static(&mut self, shapes: impl IntoIterator<Item = (&'a dyn Shape, Pose, HitKind)>) {
        for (shape, pose, kind) in shapes {
            if shape.as_halfspace().is_some() {
                self.push(shape, pose, kind);
            } else {
                let bs = shape.compute_bounding_sphere(&pose);
                self.indexed_aabbs.push(shape.compute_aabb(&pose));
                self.indexed.push(Object { geometry: Geometry::Shape { shape, pose, center: bs.center, radius: bs.radius }, kind });
            }
        }
        self.bvh = (!self.indexed.is_empty()).then(|| Bvh::from_leaves(BvhBuildStrategy::Binned, &self.indexed_aabbs));
    }

    /// Whether any of the BVH's shapes lies on `ray` before `max_dist` (stops at the first).
    fn any_indexed(&self, ray: &Ray, max_dist: f32) -> bool {
        let Some(bvh) = self.bvh.as_ref() else { return false };
        let mut hit = false;
        bvh.traverse(|node| {
            if node.cast_ray(ray, max_dist) >= max_dist {
                return TraversalAction::Prune;
            }
            if let Some(i) = node.leaf_data()
                && intersect(&self.indexed[i as usize].geometry, ray, max_dist).is_some()
            {
                hit = true;
                return TraversalAction::EarlyExit;
            }
            TraversalAction::Continue
        });
        hit
    }

    /// The nearest hit among the BVH's shapes: `(leaf, distance)`.
    fn cast_indexed(&self, ray: &Ray, max_dist: f32) -> Option<(usize, f32)> {
        let bvh = self.bvh.as_ref()?;
        bvh.cast_ray(ray, max_dist, |i, best| intersect(&self.indexed[i as usize].geometry, ray, best).map(|(t, _)| t))
            .map(|(i, t)| (i as usize, t))
    }

    /// Adds a shape at `pose` (world frame) that reports `kind` when hit.
    pub fn push(&mut self, shape: &'a dyn Shape, pose: Pose, kind: HitKind) {
        let geometry = match shape.as_halfspace() {
            Some(h) => {
                let normal = pose.rotation * h.normal;
                Geometry::HalfSpace { normal, offset: normal.dot(pose.translation) }
            }
            None => {
                let bs = shape.compute_bounding_sphere(&pose);
                Geometry::Shape { shape, pose, center: bs.center, radius: bs.radius }
            }
        };
        self.objects.push(Object { geometry, kind });
    }

    /// The nearest hit of `ray` (unit direction) within `max_dist`, or [`Hit::NONE`].
    pub fn cast(&self, ray: &Ray, max_dist: f32) -> Hit {
        let mut best = Hit::NONE;
        let mut limit = max_dist;
        for o in &self.objects {
            if let Some((t, n)) = intersect(&o.geometry, ray, limit)
                && t < limit
            {
                limit = t;
                best = Hit { distance: t, normal: n, kind: o.kind };
            }
        }
        if let Some((i, t)) = self.cast_indexed(ray, limit) {
            let o = &self.indexed[i];
            // the same query again, for the normal (same shape and ray: the same distance)
            if let Some((t2, n)) = intersect(&o.geometry, ray, max_dist) {
                best = Hit { distance: t2.min(t), normal: n, kind: o.kind };
            }
        }
        best
    }

    /// Whether anything lies on `ray` closer than `max_dist` (shadow rays).
    pub fn occluded(&self, ray: &Ray, max_dist: f32) -> bool {
        self.objects.iter().any(|o| intersect(&o.geometry, ray, max_dist).is_some()) || self.any_indexed(ray, max_dist)
    }

    /// One [`Hit`] per pixel of `camera` within `max_dist`, row-major.
    pub fn hits(&self, camera: &Camera, max_dist: f32) -> Vec<Hit> {
        let mut out = vec![Hit::NONE; camera.width * camera.height];
        self.shade_rows(camera, max_dist, &mut out, |_, _, _, h| *h);
        out
    }

    /// Calls `f(u, v, ray, hit)` for every pixel of `camera`, in parallel over rows, writing the
    /// result into `out` (`[height·width]`, row-major). `f` sees the pixel's unit ray and its
    /// [`Hit`] within `max_dist`.
    pub fn shade_rows<T: Send>(&self, camera: &Camera, max_dist: f32, out: &mut [T], f: impl Fn(usize, usize, &Ray, &Hit) -> T + Sync) {
        let (right, up) = camera.basis();
        let focal = camera.focal_px();
        out.par_chunks_mut(camera.width.max(1)).enumerate().for_each(|(v, row)| {
            for (u, px) in row.iter_mut().enumerate() {
                let ray = camera.ray_with(right, up, focal, u as f32 + 0.5, v as f32 + 0.5);
                let hit = self.cast(&ray, max_dist);
                *px = f(u, v, &ray, &hit);
            }
        });
    }
}

/// `(distance, normal)` of the first hit of `ray` on `g` before `max_dist`.
fn intersect(g: &Geometry<'_>, ray: &Ray, max_dist: f32) -> Option<(f32, Vector)> {
    match *g {
        Geometry::HalfSpace { normal, offset } => {
            let denom = normal.dot(ray.dir);
            let h = normal.dot(ray.origin) - offset; // height of the origin above the plane
            if h <= 0.0 {
                return Some((0.0, normal)); // the origin is inside the ground
            }
            if denom >= 0.0 {
                return None;
            }
            let t = -h / denom;
            (t < max_dist).then_some((t, normal))
        }
        Geometry::Shape { shape, ref pose, center, radius } => {
            // bounding-sphere reject: the ray's closest approach to the centre
            let oc = center - ray.origin;
            let b = oc.dot(ray.dir);
            let c = oc.length_squared() - radius * radius;
            if c > 0.0 && (b < 0.0 || oc.length_squared() - b * b > radius * radius || b - radius > max_dist) {
                return None;
            }
            shape.cast_ray_and_get_normal(pose, ray, max_dist, true).map(|i| (i.time_of_impact, i.normal))
        }
    }
}

/// Depth image of `sim` seen by `camera`: per pixel (row-major) the distance along the ray to
/// the first surface, m; rays that hit nothing within `far` read `far`.
pub fn depth_image(sim: &QuadrupedSim, camera: &Camera, far: f32) -> Vec<f32> {
    let scene = Scene::new(sim);
    let mut out = vec![far; camera.width * camera.height];
    scene.shade_rows(camera, far, &mut out, |_, _, _, h| h.distance.min(far));
    out
}

/// The depth-image degradation of parkour-multi-expert-distillation.md (its fig. 4), applied
/// to a simulated range image so that a policy trained on it meets real sensor artefacts:
/// 1. **edges**: pixels next to a depth discontinuity (a neighbour differs by more than
///    `edge_threshold` m) are dropped (set to 0, "no return") with probability `edge_drop`,
///    else with probability `edge_shuffle` replaced by a random 4-neighbour's value;
/// 2. **holes**: pixels where a slowly evolving gradient noise `n(u·s, v·s, t·speed)` (in
///    [−1, 1], `s` = `hole_scale` per pixel, `t` s) exceeds `hole_threshold` read 0;
/// 3. **blur**: a Gaussian filter of std `blur_sigma` pixels (3σ kernel, clamped edges) over
///    the valid pixels only (0 stays 0 and is not averaged in), then multiplicative noise
///    `1 + noise_std·N(0, 1)`.
///
/// One `seed` and `t` fix every draw: the same image, seed and time give the same result.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthDegradation {
    pub edge_threshold: f32,
    pub edge_drop: f32,
    pub edge_shuffle: f32,
    pub hole_threshold: f32,
    pub hole_scale: f32,
    pub hole_speed: f32,
    pub blur_sigma: f32,
    pub noise_std: f32,
}

impl Default for DepthDegradation {
    fn default() -> Self {
        DepthDegradation {
            edge_threshold: 0.1,
            edge_drop: 0.3,
            edge_shuffle: 0.3,
            hole_threshold: 0.55,
            hole_scale: 0.15,
            hole_speed: 0.5,
            blur_sigma: 0.6,
            noise_std: 0.01,
        }
    }
}

impl DepthDegradation {
    /// No degradation at all (every probability and width 0).
    pub fn none() -> Self {
        DepthDegradation {
            edge_threshold: 0.1,
            edge_drop: 0.0,
            edge_shuffle: 0.0,
            hole_threshold: 1.0,
            hole_scale: 0.15,
            hole_speed: 0.0,
            blur_sigma: 0.0,
            noise_std: 0.0,
        }
    }

    /// Degrades `img` (`[h × w]` row-major, m; 0 = no return) in place.
    pub fn apply(&self, img: &mut [f32], w: usize, h: usize, t: f32, seed: u64) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let src = img.to_vec();
        let at = |u: isize, v: isize| src[(v.clamp(0, h as isize - 1) as usize) * w + u.clamp(0, w as isize - 1) as usize];
        for v in 0..h as isize {
            for u in 0..w as isize {
                let d = at(u, v);
                let nb = [at(u - 1, v), at(u + 1, v), at(u, v - 1), at(u, v + 1)];
                let r: f32 = rng.random();
                let k = rng.random_range(0..4usize);
                if nb.iter().any(|n| (n - d).abs() > self.edge_threshold) {
                    let i = v as usize * w + u as usize;
                    if r < self.edge_drop {
                        img[i] = 0.0;
                    } else if r < self.edge_drop + self.edge_shuffle {
                        img[i] = nb[k];
                    }
                }
            }
        }
        if self.hole_threshold < 1.0 {
            let tz = t * self.hole_speed + (seed % 1024) as f32 * 7.31;
            for v in 0..h {
                for u in 0..w {
                    if gradient_noise(u as f32 * self.hole_scale, v as f32 * self.hole_scale, tz) > self.hole_threshold {
                        img[v * w + u] = 0.0;
                    }
                }
            }
        }
        if self.blur_sigma > 0.0 {
            let r = (3.0 * self.blur_sigma).ceil() as isize;
            let k: Vec<f32> = (-r..=r).map(|x| (-(x * x) as f32 / (2.0 * self.blur_sigma * self.blur_sigma)).exp()).collect();
            let pass = |img: &[f32], du: isize, dv: isize| -> Vec<f32> {
                let mut out = vec![0.0; img.len()];
                for v in 0..h as isize {
                    for u in 0..w as isize {
                        let c = img[v as usize * w + u as usize];
                        if c <= 0.0 {
                            continue;
                        }
                        let (mut s, mut n) = (0.0f32, 0.0f32);
                        for (j, kw) in k.iter().enumerate() {
                            let o = j as isize - r;
                            let (uu, vv) = ((u + o * du).clamp(0, w as isize - 1), (v + o * dv).clamp(0, h as isize - 1));
                            let x = img[vv as usize * w + uu as usize];
                            if x > 0.0 {
                                s += kw * x;
                                n += kw;
                            }
                        }
                        out[v as usize * w + u as usize] = s / n;
                    }
                }
                out
            };
            let horizontal = pass(img, 1, 0);
            let both = pass(&horizontal, 0, 1);
            img.copy_from_slice(&both);
        }
        if self.noise_std > 0.0 {
            for x in img.iter_mut().filter(|x| **x > 0.0) {
                *x *= 1.0 + self.noise_std * normal_f32(&mut rng);
            }
        }
    }
}

/// One standard-normal draw in f32 (Box–Muller from two uniforms, the first kept ≥ 1e-12 so
/// that its log is finite): the multiplicative noise of a depth pixel.
pub fn normal_f32(rng: &mut impl rand::Rng) -> f32 {
    let (a, b): (f32, f32) = (rng.random::<f32>().max(1e-12), rng.random());
    (-2.0 * a.ln()).sqrt() * (std::f32::consts::TAU * b).cos()
}

/// Smooth gradient noise in 3-D (Perlin's improved noise with a fixed permutation), roughly
/// in [−1, 1], 0 at integer lattice points.
pub fn gradient_noise(x: f32, y: f32, z: f32) -> f32 {
    fn hash(i: i32, j: i32, k: i32) -> u32 {
        let mut h = (i as u32).wrapping_mul(0x8da6_b343) ^ (j as u32).wrapping_mul(0xd816_3841) ^ (k as u32).wrapping_mul(0xcb1a_b31f);
        h ^= h >> 15;
        h = h.wrapping_mul(0x2c1b_3c6d);
        h ^ (h >> 12)
    }
    fn grad(h: u32, x: f32, y: f32, z: f32) -> f32 {
        // the 12 edge directions of a cube (and 4 repeats)
        match h & 15 {
            0 | 12 => x + y,
            1 | 13 => -x + y,
            2 => x - y,
            3 => -x - y,
            4 => x + z,
            5 => -x + z,
            6 => x - z,
            7 => -x - z,
            8 => y + z,
            9 | 14 => -y + z,
            10 => y - z,
            _ => -y - z,
        }
    }
    let fade = |t: f32| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (xi, yi, zi) = (x.floor() as i32, y.floor() as i32, z.floor() as i32);
    let (xf, yf, zf) = (x - x.floor(), y - y.floor(), z - z.floor());
    let (u, v, w) = (fade(xf), fade(yf), fade(zf));
    let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
    let g = |di: i32, dj: i32, dk: i32| grad(hash(xi + di, yi + dj, zi + dk), xf - di as f32, yf - dj as f32, zf - dk as f32);
    let x00 = lerp(g(0, 0, 0), g(1, 0, 0), u);
    let x10 = lerp(g(0, 1, 0), g(1, 1, 0), u);
    let x01 = lerp(g(0, 0, 1), g(1, 0, 1), u);
    let x11 = lerp(g(0, 1, 1), g(1, 1, 1), u);
    lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::sim::SimConfig;
    use rapier3d::parry::shape::{Ball, Cuboid};
    use rapier3d::prelude::Rotation;

    pub(crate) fn standing() -> QuadrupedSim {
        let mut sim = QuadrupedSim::new(SimConfig::default(), 0).unwrap();
        let q0 = sim.default_pose();
        let h = sim.standing_height(&q0);
        sim.reset(crate::sim::BaseState::at(Vector::new(0.0, 0.0, h)), &q0, &[]);
        sim
    }

    #[test]
    fn sphere_covers_its_analytic_projection() {
        let ball = Ball::new(0.5);
        let c = Vector::new(5.0, 0.3, 0.2);
        let mut scene = Scene::default();
        scene.push(&ball, Pose::from_translation(c), HitKind::Robot { link: 7, leg: Some(2) });
        let cam = Camera::look_at(Vector::ZERO, Vector::X, 60.0, 64, 48);
        let hits = scene.hits(&cam, 100.0);
        let (mut inside, mut checked) = (0, 0);
        for v in 0..cam.height {
            for u in 0..cam.width {
                let ray = cam.ray_through(u as f32 + 0.5, v as f32 + 0.5);
                // distance of the centre from the ray's line (the centre is in front)
                let oc = c - ray.origin;
                let miss = (oc - ray.dir * oc.dot(ray.dir)).length() - 0.5;
                if miss.abs() < 1e-3 {
                    continue; // grazing: either answer is right
                }
                checked += 1;
                let h = hits[v * cam.width + u];
                assert_eq!(h.kind != HitKind::Nothing, miss < 0.0, "pixel ({u}, {v})");
                if miss < 0.0 {
                    inside += 1;
                    assert_eq!(h.kind, HitKind::Robot { link: 7, leg: Some(2) });
                    let p = ray.origin + ray.dir * h.distance;
                    assert!(((p - c).length() - 0.5).abs() < 1e-4);
                    assert!((h.normal - (p - c) / 0.5).length() < 1e-3);
                }
            }
        }
        assert!(inside > 20 && checked > 3000, "{inside} of {checked}");
        // the projected centre lands on the sphere's pixels
        let (x, y) = cam.project(c).unwrap();
        assert!(hits[y as usize * cam.width + x as usize].kind != HitKind::Nothing);
    }

    #[test]
    fn box_depth_at_centre_is_the_analytic_distance() {
        let cube = Cuboid::new(Vector::new(0.2, 0.5, 0.5));
        let pose = Pose::from_parts(Vector::new(3.0, 1.0, 0.5), Rotation::from_rotation_z(0.3));
        let mut scene = Scene::default();
        scene.push(&cube, pose, HitKind::Ground);
        let eye = Vector::new(0.0, 1.0, 0.5);
        let cam = Camera::look_at(eye, pose.translation, 50.0, 65, 49);
        let h = scene.hits(&cam, 100.0)[24 * 65 + 32];
        // the ray along +x meets the rotated face x' = −0.2 at t·cos(0.3) = 3·cos(0.3) − 0.2
        let expected = 3.0 - 0.2 / 0.3f32.cos();
        assert!((h.distance - expected).abs() < 1e-4, "{} vs {expected}", h.distance);
        let n = Rotation::from_rotation_z(0.3) * Vector::new(-1.0, 0.0, 0.0);
        assert!((h.normal - n).length() < 1e-4);
    }

    #[test]
    fn depth_image_of_flat_ground_and_robot_links() {
        let sim = standing();
        // straight down from 2 m, far from the robot: every pixel near the centre reads 2 m
        let cam = Camera::from_yaw_pitch(Vector::new(10.0, 10.0, 2.0), 0.0, std::f32::consts::FRAC_PI_2, 30.0, 33, 25);
        let d = depth_image(&sim, &cam, 8.0);
        assert!((d[12 * 33 + 16] - 2.0).abs() < 1e-5, "{}", d[12 * 33 + 16]);
        // looking at the horizon: the upper half is sky → far
        let cam = Camera::look_at(Vector::new(10.0, 10.0, 1.0), Vector::new(20.0, 10.0, 1.0), 40.0, 16, 12);
        assert_eq!(depth_image(&sim, &cam, 8.0)[0], 8.0);
        // the robot from behind-left: trunk and all four legs are visible
        let base = sim.base_state().position;
        let cam = Camera::look_at(base + Vector::new(-1.2, 0.8, 0.5), base, 60.0, 160, 120);
        let hits = Scene::new(&sim).hits(&cam, 50.0);
        let mut legs = [0usize; 5];
        for h in &hits {
            if let HitKind::Robot { leg, .. } = h.kind {
                legs[leg.unwrap_or(4)] += 1;
            }
        }
        assert!(legs.iter().all(|&n| n > 0), "pixels per leg FR FL RR RL trunk: {legs:?}");
        assert_eq!(hits[119 * 160 + 80].kind, HitKind::Ground);
    }
}
