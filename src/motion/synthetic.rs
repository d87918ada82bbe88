//! A synthetic casual video of a known clip, to measure the video → motion pipeline: a
//! hand-held camera walks along with the robot, the six keypoints are projected and tracked
//! with pixel noise, dropouts, occlusions and low-likelihood outliers, depth maps carry
//! ToF-like noise, holes and flying pixels, and the written camera trajectory drifts.
//!
//! What the code guarantees:
//! - Everything is drawn from `cfg.seed`: the same clip and config give the same files.
//! - The scene rendered into the depth maps is the ground (z = 0), a sphere at the front and
//!   at the back keypoint joined by a thinner body capsule, and a sphere at each toe (the
//!   robot's foot radius); keypoints sit at the sphere centres, so the visible surface lies
//!   [`SyntheticVideo::surface_offsets`] in front of each along the viewing ray.
//! - The tracks are those a tracker would give on the **true** camera; the written trajectory
//!   ([`SyntheticOutput::trajectory`]) is the true one plus drift and noise, as SLAM gives it.
//! - Frame `t` of the video is at time `t / fps` s of the clip; stamps start at 0.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::glamx::{Quat, Vec3};

use super::camera_data::{CameraTrajectory, DepthMap, Intrinsics, Pose};
use super::clip::{MotionClip, normalize_quat};
use super::keypoints::KeypointTracks;
use super::retarget::{BodyKeypoints, KeypointRetarget, keypoints_of_frame};
use crate::error::{Error, Result};
use crate::nets::init::normal;
use crate::sim::Robot;

/// The camera, the tracker and the depth sensor of a synthetic video.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SyntheticVideo {
    /// Frames per second. Default 30.
    pub fps: f32,
    /// Image size, pixels. Default 320 × 240.
    pub width: usize,
    pub height: usize,
    /// Focal length, pixels (≈ 60° horizontal field of view at the default size). Default 280.
    pub focal: f32,
    /// Camera distance from the robot, horizontal, m. Default 1.6.
    pub distance: f32,
    /// Camera height above the ground, m. Default 0.7.
    pub camera_height: f32,
    /// Hand shake: standard deviation of a per-frame position offset, m. Default 0.01.
    pub shake_pos: f32,
    /// Hand shake: standard deviation of a per-frame rotation about each axis, degrees.
    /// Default 0.5.
    pub shake_rot_deg: f32,
    /// Tracker pixel noise, standard deviation, pixels. Default 1.
    pub pixel_noise: f32,
    /// Fraction of keypoint detections dropped at random. Default 0.1.
    pub dropout: f32,
    /// Fraction of detections replaced by a wrong position 10–30 px away with a likelihood
    /// under 0.5 (what a p-cutoff removes). Default 0.02.
    pub outliers: f32,
    /// Relative depth noise, standard deviation (ToF sensors: ~1–2 %). Default 0.02.
    pub depth_noise: f32,
    /// Fraction of depth pixels with no depth. Default 0.01.
    pub depth_holes: f32,
    /// Probability that a pixel on a depth edge (a > 10 % jump to a neighbour) is a flying
    /// pixel, with a depth between the two surfaces. Default 0.5.
    pub flying_pixels: f32,
    /// SLAM drift of the written camera position, m per s (along world x). Default 0.005.
    pub drift: f32,
    /// Noise of the written camera position, standard deviation per frame, m. Default 0.002.
    pub pose_noise: f32,
    /// Seed of every random draw. Default 0.
    pub seed: u64,
}

impl Default for SyntheticVideo {
    fn default() -> Self {
        SyntheticVideo {
            fps: 30.0,
            width: 320,
            height: 240,
            focal: 280.0,
            distance: 1.6,
            camera_height: 0.7,
            shake_pos: 0.01,
            shake_rot_deg: 0.5,
            pixel_noise: 1.0,
            dropout: 0.1,
            outliers: 0.02,
            depth_noise: 0.02,
            depth_holes: 0.01,
            flying_pixels: 0.5,
            drift: 0.005,
            pose_noise: 0.002,
            seed: 0,
        }
    }
}

/// Radius of the spheres at the front and back keypoints (the head and the rump), m.
pub const TRUNK_RADIUS: f32 = 0.05;

/// Radius of the body capsule between the two, m: thinner than the end spheres, so that a ray
/// to an end point meets that point's sphere first unless it runs within 44° of the body
/// axis (a body as thick as the ends would be entered first whenever the camera is not
/// square to it, and the lifted point would come out too near).
pub const BODY_RADIUS: f32 = 0.035;

/// The names of the six keypoints in the written tracks (the defaults of
/// [`super::lift::KeypointNames`]).
pub const KEYPOINT_NAMES: [&str; 6] = ["front", "back", "FR_foot", "FL_foot", "RR_foot", "RL_foot"];

/// A synthetic video's files in memory, and the truth behind them.
#[derive(Clone, Debug)]
pub struct SyntheticOutput {
    /// The six tracked keypoints ([`KEYPOINT_NAMES`]), `fps` set.
    pub tracks: KeypointTracks,
    /// One depth map per frame.
    pub depth: Vec<DepthMap>,
    pub intrinsics: Intrinsics,
    /// The camera trajectory as written (drift and noise included), one pose per frame.
    pub trajectory: CameraTrajectory,
    /// The true camera poses, one per frame.
    pub true_poses: Vec<Pose>,
    /// The true keypoints per frame, world frame.
    pub truth: Vec<BodyKeypoints>,
}

impl SyntheticVideo {
    /// The intrinsics of this camera (principal point at the image centre).
    pub fn intrinsics(&self) -> Intrinsics {
        let (w, h) = (self.width as f32, self.height as f32);
        Intrinsics { fx: self.focal, fy: self.focal, cx: 0.5 * (w - 1.0), cy: 0.5 * (h - 1.0), width: self.width, height: self.height }
    }

    /// The pipeline settings that match this generator's keypoints for `robot`: the surface
    /// offsets below, and toe centres at the foot radius when planted.
    pub fn pipeline(robot: &Robot) -> super::video::VideoPipeline {
        let mut p = super::video::VideoPipeline { surface_offsets: Self::surface_offsets(robot).to_vec(), ..Default::default() };
        p.clean.stance_height = super::gaits::foot_radius(robot);
        p
    }

    /// How far behind the visible surface each keypoint lies, m, in [`KEYPOINT_NAMES`] order.
    pub fn surface_offsets(robot: &Robot) -> [f32; 6] {
        let r = super::gaits::foot_radius(robot);
        [TRUNK_RADIUS, TRUNK_RADIUS, r, r, r, r]
    }

    /// Films `clip` (played on `robot`, keypoints placed by `kp`). Errors on a clip without
    /// frames, a non-positive rate or image size, or a robot without four feet.
    pub fn film(&self, clip: &MotionClip, robot: &Robot, kp: &KeypointRetarget) -> Result<SyntheticOutput> {
        if clip.frames.is_empty() || !(self.fps > 0.0) || self.width < 8 || self.height < 8 || !(self.focal > 0.0) {
            return Err(Error::invalid(
                "SyntheticVideo::film",
                "needs a clip with frames, fps > 0, an image of at least 8 × 8 and a positive focal length",
            ));
        }
        if robot.feet.len() != 4 {
            return Err(Error::invalid("SyntheticVideo::film", format!("the keypoint set has four feet, the robot {}", robot.feet.len())));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let intr = self.intrinsics();
        let n_frames = (clip.duration() * self.fps as f64).floor() as usize + 1;
        let foot_r = super::gaits::foot_radius(robot);
        let names = KEYPOINT_NAMES.iter().map(|s| s.to_string()).collect();
        let mut tracks = KeypointTracks::new(names, n_frames);
        tracks.fps = Some(self.fps);
        let (mut depth, mut truth, mut true_poses, mut written) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        // the camera walks beside the robot: it keeps a horizontally smoothed copy of the base
        // position, offset to the robot's right at the start, and looks at it
        let first = clip.frame_at(0.0);
        let yaw0 = {
            let q = Quat::from_array(first.base_quat);
            let f = q * Vec3::X;
            f.y.atan2(f.x)
        };
        let side = Vec3::new(yaw0.sin(), -yaw0.cos(), 0.0) * self.distance;
        let mut follow = Vec3::from_array(first.base_pos);
        for t in 0..n_frames {
            let time = t as f64 / self.fps as f64;
            let f = clip.frame_at(time);
            let k = keypoints_of_frame(&f, kp);
            let base = Vec3::from_array(f.base_pos);
            follow += 0.2 * (base - follow);
            let g = |rng: &mut ChaCha8Rng, s: f32| s * normal(rng) as f32;
            let eye = Vec3::new(follow.x, follow.y, 0.0)
                + side
                + Vec3::new(0.0, 0.0, self.camera_height)
                + Vec3::new(g(&mut rng, self.shake_pos), g(&mut rng, self.shake_pos), g(&mut rng, self.shake_pos));
            let target = Vec3::new(follow.x, follow.y, 0.25);
            let shake = {
                let s = self.shake_rot_deg.to_radians();
                Quat::from_euler(rapier3d::glamx::EulerRot::XYZ, g(&mut rng, s), g(&mut rng, s), g(&mut rng, s))
            };
            let rot = look_at(eye, target) * shake;
            let pose = Pose { translation: eye.to_array(), rotation: normalize_quat(rot.to_array()).unwrap_or([0.0, 0.0, 0.0, 1.0]) };
            let mut map = render(&intr, &pose, &k, foot_r);
            // the tracker sees the true image: project, then noise, dropouts, occlusions
            let pts = [k.front, k.back, k.feet[0], k.feet[1], k.feet[2], k.feet[3]];
            let offsets = Self::surface_offsets(robot);
            for (n, p) in pts.iter().enumerate() {
                let c = super::lift::world_to_camera(&pose, *p);
                let Some(px) = intr.project(c) else { continue };
                // occluded when the rendered surface at the pixel is well in front of the point's own
                let seen = map.nearest(px[0], px[1]);
                let own = c[2] * (1.0 - offsets[n] / (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt());
                let occluded = seen.is_finite() && seen < own - 0.05;
                let on_image = px[0] >= 0.0 && px[1] >= 0.0 && px[0] <= intr.width as f32 - 1.0 && px[1] <= intr.height as f32 - 1.0;
                let u: f32 = rng.random();
                if occluded || !on_image || u < self.dropout {
                    continue;
                }
                let noisy = [px[0] + g(&mut rng, self.pixel_noise), px[1] + g(&mut rng, self.pixel_noise)];
                if u < self.dropout + self.outliers {
                    let (a, d) = (rng.random_range(0.0..std::f32::consts::TAU), rng.random_range(10.0..30.0));
                    tracks.set(t, n, [noisy[0] + d * a.cos(), noisy[1] + d * a.sin()], rng.random_range(0.05..0.5));
                } else {
                    tracks.set(t, n, noisy, rng.random_range(0.85..1.0));
                }
            }
            self.corrupt_depth(&mut map, &mut rng);
            let drift = Vec3::new(self.drift * time as f32, 0.0, 0.0);
            let noise = Vec3::new(g(&mut rng, self.pose_noise), g(&mut rng, self.pose_noise), g(&mut rng, self.pose_noise));
            written.push(Pose { translation: (eye + drift + noise).to_array(), rotation: pose.rotation });
            depth.push(map);
            truth.push(k);
            true_poses.push(pose);
        }
        let stamps = (0..n_frames).map(|t| t as f64 / self.fps as f64).collect();
        Ok(SyntheticOutput { tracks, depth, intrinsics: intr, trajectory: CameraTrajectory { stamps, poses: written }, true_poses, truth })
    }

    /// ToF-like depth errors: multiplicative noise, holes, and flying pixels on depth edges.
    fn corrupt_depth(&self, map: &mut DepthMap, rng: &mut ChaCha8Rng) {
        let (w, h) = (map.width, map.height);
        let clean = map.data.clone();
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let d = clean[i];
                if !d.is_finite() {
                    continue;
                }
                // the farthest 4-neighbour across an edge, if any
                let mut far = d;
                for (du, dv) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                    let (uu, vv) = (u as i64 + du, v as i64 + dv);
                    if uu >= 0 && vv >= 0 && (uu as usize) < w && (vv as usize) < h {
                        let e = clean[vv as usize * w + uu as usize];
                        if e.is_finite() && e > far {
                            far = e;
                        }
                    }
                }
                let mut z = d;
                if far > 1.1 * d && rng.random::<f32>() < self.flying_pixels {
                    z = d + rng.random::<f32>() * (far - d);
                }
                z *= 1.0 + self.depth_noise * normal(rng) as f32;
                map.data[i] = if rng.random::<f32>() < self.depth_holes || !(z > 0.0) { f32::NAN } else { z };
            }
        }
    }
}

/// The camera → world rotation of an OpenCV camera at `eye` looking at `target` (x right, y
/// down, z forward; the image's up is world +z).
fn look_at(eye: Vec3, target: Vec3) -> Quat {
    let z = (target - eye).normalize();
    let x = z.cross(Vec3::Z).normalize();
    let y = z.cross(x);
    Quat::from_mat3(&rapier3d::glamx::Mat3::from_cols(x, y, z))
}

/// The depth map (camera-frame z, m) of the scene in the module doc, seen from `pose`.
fn render(intr: &Intrinsics, pose: &Pose, k: &BodyKeypoints, foot_r: f32) -> DepthMap {
    let rot = Quat::from_array(pose.rotation);
    let eye = Vec3::from_array(pose.translation);
    let (a, b) = (Vec3::from_array(k.front), Vec3::from_array(k.back));
    let feet: Vec<Vec3> = k.feet.iter().map(|p| Vec3::from_array(*p)).collect();
    let mut map = DepthMap::new(intr.width, intr.height);
    for v in 0..intr.height {
        for u in 0..intr.width {
            let dc = Vec3::new((u as f32 - intr.cx) / intr.fx, (v as f32 - intr.cy) / intr.fy, 1.0);
            let dir = rot * dc; // a step of 1 along dir is 1 m of camera-frame z
            let mut t = f32::INFINITY;
            if dir.z < 0.0 {
                t = -eye.z / dir.z;
            }
            t = t.min(ray_capsule(eye, dir, a, b, BODY_RADIUS)).min(ray_sphere(eye, dir, a, TRUNK_RADIUS)).min(ray_sphere(
                eye,
                dir,
                b,
                TRUNK_RADIUS,
            ));
            for f in &feet {
                t = t.min(ray_sphere(eye, dir, *f, foot_r));
            }
            if t.is_finite() && t > 0.0 {
                map.data[v * intr.width + u] = t;
            }
        }
    }
    map
}

/// The first `t > 0` with `‖o + t·d − c‖ = r`, `∞` for a miss.
fn ray_sphere(o: Vec3, d: Vec3, c: Vec3, r: f32) -> f32 {
    let oc = o - c;
    let (qa, qb, qc) = (d.dot(d), 2.0 * oc.dot(d), oc.dot(oc) - r * r);
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return f32::INFINITY;
    }
    let t = (-qb - disc.sqrt()) / (2.0 * qa);
    if t > 0.0 { t } else { f32::INFINITY }
}

/// The first hit of the ray on the capsule of radius `r` around segment `a`–`b`.
fn ray_capsule(o: Vec3, d: Vec3, a: Vec3, b: Vec3, r: f32) -> f32 {
    let axis = b - a;
    let len2 = axis.dot(axis);
    let mut best = ray_sphere(o, d, a, r).min(ray_sphere(o, d, b, r));
    if len2 > 0.0 {
        // the infinite cylinder, then keep hits between the end caps
        let (ao, n) = (o - a, axis / len2.sqrt());
        let (dp, aop) = (d - n * d.dot(n), ao - n * ao.dot(n));
        let (qa, qb, qc) = (dp.dot(dp), 2.0 * dp.dot(aop), aop.dot(aop) - r * r);
        let disc = qb * qb - 4.0 * qa * qc;
        if qa > 0.0 && disc >= 0.0 {
            let t = (-qb - disc.sqrt()) / (2.0 * qa);
            let s = (ao + d * t).dot(axis) / len2;
            if t > 0.0 && (0.0..=1.0).contains(&s) {
                best = best.min(t);
            }
        }
    }
    best
}

#[cfg(test)]
#[path = "synthetic_tests.rs"]
mod tests;
