//! A pinhole camera that casts one ray per pixel against a [`QuadrupedSim`]'s scene: the
//! terrain colliders and every robot collider at its current pose. Each pixel yields the hit
//! distance, the surface normal and what was hit ([`Hit`]); [`depth_image`] keeps only the
//! distances, for policies that see depth (beam, parkour).
//!
//! Speed: a robot has ~15 primitive colliders, so a BVH buys nothing. Every ray is tested
//! against each collider's world bounding sphere first (a few multiply-adds) and only the
//! survivors go to parry's exact `cast_ray_and_get_normal`; half-spaces (flat ground) are
//! intersected analytically. Rows are split over rayon's pool; each pixel is computed alone,
//! so the image is the same whatever the thread count.
//!
//! Pixel convention: pixel `(u, v)` with `u` to the right and `v` downwards, row-major
//! (`index = v·width + u`); the ray goes through the pixel's centre `(u + ½, v + ½)`.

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
    HalfSpace { normal: Vector, offset: f32 },
    Shape { shape: &'a dyn Shape, pose: Pose, center: Vector, radius: f32 },
}

struct Object<'a> {
    geometry: Geometry<'a>,
    kind: HitKind,
}

/// A frozen view of a simulation's geometry (borrowed; build one per frame). Ray queries on
/// it are read-only and thread-safe.
pub struct Scene<'a> {
    objects: Vec<Object<'a>>,
}

impl<'a> Scene<'a> {
    /// The terrain and every robot collider of `sim` at their current poses.
    pub fn new(sim: &'a QuadrupedSim) -> Self {
        let mut scene = Scene { objects: Vec::new() };
        for c in sim.ground_colliders() {
            scene.push(c.shape(), *c.position(), HitKind::Ground);
        }
        for (c, link, leg) in sim.robot_colliders() {
            scene.push(c.shape(), *c.position(), HitKind::Robot { link, leg });
        }
        scene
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
            if let Some((t, n)) = intersect(&o.geometry, ray, limit) {
                if t < limit {
                    limit = t;
                    best = Hit { distance: t, normal: n, kind: o.kind };
                }
            }
        }
        best
    }

    /// Whether anything lies on `ray` closer than `max_dist` (shadow rays).
    pub fn occluded(&self, ray: &Ray, max_dist: f32) -> bool {
        self.objects.iter().any(|o| intersect(&o.geometry, ray, max_dist).is_some())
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
