//! From 2-D keypoint tracks to cleaned 3-D keypoints (paper video-to-locomotion-amp.md §II):
//! depth at each keypoint (robust to noise and to ToF flying pixels), lifting through the
//! intrinsics and the camera pose, temporal outlier rejection, gap filling, smoothing, the
//! ground plane from the feet, and foot-clearance amplification.
//!
//! What the code guarantees:
//! - Conventions are those of [`super::camera_data`]: OpenCV pixels and camera frame, depth is
//!   the camera-frame `z`, poses map camera → world.
//! - Lifted points are `[x, y, z]` in metres; after [`clean`] they are in the **ground frame**:
//!   the fitted ground plane is `z = 0`, z up, x and y the world's projected onto the plane
//!   (a pure rotation about the plane's tilt axis plus a vertical shift).
//! - `NaN` marks a missing coordinate at every stage; nothing is extrapolated past the ends
//!   of a track or across a gap longer than `max_gap`.

use super::camera_data::{DepthMap, Intrinsics, Pose};
use super::filter::{
    Plane, SavitzkyGolay, amplify_foot_clearance, fit_ground_plane, interpolate_gaps, lock_planted_feet, median, reject_temporal_outliers,
};
use super::keypoints::KeypointTracks;
use super::retarget::BodyKeypoints;
use crate::error::{Error, Result};

/// Depth at a keypoint from the pixels around it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthFilter {
    /// Half-width of the square neighbourhood, pixels. Default 2 (5 × 5).
    pub radius: usize,
    /// Two depths belong to the same surface when they differ by at most this fraction.
    /// Default 0.04.
    pub rel_tol: f32,
    /// A surface must hold at least this fraction of the neighbourhood's valid pixels (a
    /// one-pixel line of flying pixels through a 5 × 5 window holds 20 %). Default 0.3.
    pub min_support: f32,
}

impl Default for DepthFilter {
    fn default() -> Self {
        DepthFilter { radius: 2, rel_tol: 0.04, min_support: 0.3 }
    }
}

/// The depth of the surface under pixel `px`: the valid depths of the neighbourhood are
/// grouped into surfaces (runs of sorted depths whose neighbours differ by less than
/// `rel_tol`); the answer is the median of the centre pixel's surface when that surface has
/// enough support, else of the **nearest** surface that has (a keypoint lies on the animal,
/// in front of the background; a flying pixel between the two has no support). `None` when
/// no surface has enough support.
pub fn robust_depth(map: &DepthMap, px: [f32; 2], f: &DepthFilter) -> Option<f32> {
    if !(px[0].is_finite() && px[1].is_finite()) {
        return None;
    }
    let (cu, cv) = ((px[0] + 0.5).floor() as i64, (px[1] + 0.5).floor() as i64);
    let r = f.radius as i64;
    let mut vals = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
    for v in cv - r..=cv + r {
        for u in cu - r..=cu + r {
            if u >= 0 && v >= 0 {
                let d = map.at(u as usize, v as usize);
                if d.is_finite() {
                    vals.push(d);
                }
            }
        }
    }
    if vals.is_empty() {
        return None;
    }
    vals.sort_by(f32::total_cmp);
    // surfaces: split the sorted depths where consecutive values jump by more than rel_tol
    let mut groups: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    for i in 1..=vals.len() {
        if i == vals.len() || vals[i] - vals[i - 1] > f.rel_tol * vals[i - 1] {
            groups.push((start, i));
            start = i;
        }
    }
    let need = ((f.min_support * vals.len() as f32).ceil() as usize).max(1);
    let centre = if cu >= 0 && cv >= 0 { map.at(cu as usize, cv as usize) } else { f32::NAN };
    let supported = |g: &(usize, usize)| g.1 - g.0 >= need;
    let pick = groups
        .iter()
        .find(|g| centre.is_finite() && supported(g) && vals[g.0] <= centre && centre <= vals[g.1 - 1])
        .or_else(|| groups.iter().find(|g| supported(g)))?;
    median(&mut vals[pick.0..pick.1].to_vec())
}

/// The camera-frame point of world point `p` (the inverse of [`Pose::transform_point`]).
pub fn world_to_camera(pose: &Pose, p: [f32; 3]) -> [f32; 3] {
    use rapier3d::glamx::{Quat, Vec3};
    let q = Quat::from_array(pose.rotation);
    (q.inverse() * (Vec3::from_array(p) - Vec3::from_array(pose.translation))).to_array()
}

/// Lifts every tracked point of every frame to the world: `robust_depth` at its pixel, plus
/// `surface_offset[n]` metres along the viewing ray (a tracked point sits on the surface; the
/// skeleton point, such as a toe centre, lies that far behind it), through `intr` and the
/// frame's camera pose. `depth(t)` gives frame `t`'s depth map (read lazily: a video's maps
/// need not fit in memory). Output `[T][N]`, `NaN` where the point or its depth is missing.
/// Errors on a pose count other than the frame count, an offset count other than the point
/// count, or a depth map of another size than the intrinsics'.
pub fn lift(
    tracks: &KeypointTracks,
    depth: &mut dyn FnMut(usize) -> Result<DepthMap>,
    intr: &Intrinsics,
    poses: &[Pose],
    surface_offset: &[f32],
    f: &DepthFilter,
) -> Result<Vec<Vec<[f32; 3]>>> {
    let (t_n, n_n) = (tracks.num_frames(), tracks.num_points());
    if poses.len() != t_n || surface_offset.len() != n_n {
        return Err(Error::invalid(
            "lift",
            format!("{t_n} frames and {n_n} points, but {} poses and {} offsets", poses.len(), surface_offset.len()),
        ));
    }
    let mut out = vec![vec![[f32::NAN; 3]; n_n]; t_n];
    for (t, row) in out.iter_mut().enumerate() {
        let map = depth(t)?;
        if (map.width, map.height) != (intr.width, intr.height) {
            return Err(Error::invalid(
                "lift",
                format!("frame {t}: depth map {}×{}, intrinsics {}×{}", map.width, map.height, intr.width, intr.height),
            ));
        }
        for (n, p) in row.iter_mut().enumerate() {
            let Some((xy, _)) = tracks.get(t, n) else { continue };
            let Some(z) = robust_depth(&map, xy, f) else { continue };
            let c = intr.unproject(xy, z);
            let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
            let s = 1.0 + surface_offset[n] / len;
            *p = poses[t].transform_point([c[0] * s, c[1] * s, c[2] * s]);
        }
    }
    Ok(out)
}

/// How lifted keypoints are cleaned ([`clean`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CleanConfig {
    /// Temporal outlier window half-width, frames. Default 3.
    pub outlier_half_window: usize,
    /// A coordinate farther than this from its temporal median is rejected, m. Default 0.08.
    pub outlier_threshold: f32,
    /// Longest gap filled by interpolation, frames. Default 10.
    pub max_gap: usize,
    /// Savitzky–Golay window (odd), frames; 0 or 1 = no smoothing. Default 5 (a trot's swing
    /// lasts about 6 frames at 30 fps: wider windows flatten it; measured in docs/results.md).
    pub smooth_window: usize,
    /// Savitzky–Golay polynomial degree. Default 2.
    pub smooth_order: usize,
    /// Savitzky–Golay window (odd) for the points that are not feet (front, back), frames;
    /// 0 = `smooth_window`; unused when `smooth_window` turns smoothing off. The trunk
    /// moves smoothly, and its two points set the base pitch and yaw that every foot is
    /// seen through, so it takes a wider window than a swinging foot. Default 15 (0.5 s at
    /// 30 fps; measured in docs/results.md).
    pub body_smooth_window: usize,
    /// Fraction of the foot points taken as stance when fitting the ground. Default 0.4.
    pub stance_fraction: f32,
    /// Swing-foot height above the ground is multiplied by this. Default 1 (off).
    pub clearance_factor: f32,
    /// Foot locking ([`lock_planted_feet`]): a foot keypoint lower than this above its
    /// stance level (`stance_height`) for at least `foot_lock_min_frames` frames is a
    /// stance candidate, m; 0 = no locking. Default 0.02.
    pub foot_lock_height: f32,
    /// Candidate frames farther than this from the run's median position (lift-off,
    /// touch-down) are not locked, m. Default 0.03.
    pub foot_lock_radius: f32,
    /// Shortest stance that is locked, frames. Default 3.
    pub foot_lock_min_frames: usize,
    /// Height of a planted foot's keypoint above the ground, m: the fitted plane runs
    /// through the stance keypoints, and the ground lies this far below it. A toe centre
    /// (what the retargeting takes, and what the synthetic video tracks) is the foot
    /// radius up; a point on the sole is 0. Default 0.
    pub stance_height: f32,
}

impl Default for CleanConfig {
    fn default() -> Self {
        CleanConfig {
            outlier_half_window: 3,
            outlier_threshold: 0.08,
            max_gap: 10,
            smooth_window: 5,
            smooth_order: 2,
            body_smooth_window: 15,
            stance_fraction: 0.4,
            clearance_factor: 1.0,
            foot_lock_height: 0.02,
            foot_lock_radius: 0.03,
            foot_lock_min_frames: 3,
            stance_height: 0.0,
        }
    }
}

/// What [`clean`] did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CleanReport {
    /// Coordinates missing after lifting (of `3·T·N`).
    pub missing_in: usize,
    /// Coordinates rejected as temporal outliers.
    pub outliers: usize,
    /// Coordinates filled by interpolation.
    pub filled: usize,
    /// Coordinates still missing at the end.
    pub missing_out: usize,
    /// Foot frames held at their stance position by foot locking.
    pub locked: usize,
    /// The ground plane `[a, b, c]` (`z = a·x + b·y + c`) in the input frame.
    pub ground: [f32; 3],
}

/// Cleans lifted points `[T][N]` in place: temporal outlier rejection, gap filling and
/// smoothing per coordinate; the ground plane from the points `feet` (indices into N); the
/// points moved into the ground frame (module doc); planted feet locked; swing clearance
/// amplified. Errors when a foot index is out of range, the smoothing window is invalid, or
/// no ground can be fitted.
pub fn clean(points: &mut [Vec<[f32; 3]>], feet: &[usize], cfg: &CleanConfig) -> Result<CleanReport> {
    let n_n = points.first().map_or(0, |r| r.len());
    if let Some(&bad) = feet.iter().find(|&&f| f >= n_n) {
        return Err(Error::invalid("lift::clean", format!("foot index {bad} of {n_n} points")));
    }
    let filter = |w: usize| if w > 1 { SavitzkyGolay::new(w, cfg.smooth_order).map(Some) } else { Ok(None) };
    let sg_feet = filter(cfg.smooth_window)?;
    let sg_body = if sg_feet.is_none() || cfg.body_smooth_window == 0 { sg_feet.clone() } else { filter(cfg.body_smooth_window)? };
    let mut rep = CleanReport::default();
    for n in 0..n_n {
        for k in 0..3 {
            let mut s: Vec<f32> = points.iter().map(|r| r.get(n).map_or(f32::NAN, |p| p[k])).collect();
            rep.missing_in += s.iter().filter(|v| !v.is_finite()).count();
            rep.outliers += reject_temporal_outliers(&mut s, cfg.outlier_half_window, cfg.outlier_threshold);
            rep.filled += interpolate_gaps(&mut s, cfg.max_gap);
            if let Some(sg) = if feet.contains(&n) { &sg_feet } else { &sg_body } {
                s = sg.smooth(&s);
            }
            rep.missing_out += s.iter().filter(|v| !v.is_finite()).count();
            for (r, v) in points.iter_mut().zip(s) {
                if let Some(p) = r.get_mut(n) {
                    p[k] = v;
                }
            }
        }
    }
    let foot_pts: Vec<[f32; 3]> = points.iter().flat_map(|r| feet.iter().map(|&f| r[f])).collect();
    let stance = fit_ground_plane(&foot_pts, cfg.stance_fraction)
        .ok_or_else(|| Error::invalid("lift::clean", "too few foot points to fit the ground plane"))?;
    // the ground: the stance plane moved down by stance_height along its normal
    let n_z = stance.normal()[2];
    let plane = Plane { c: stance.c - cfg.stance_height / n_z, ..stance };
    rep.ground = [plane.a, plane.b, plane.c];
    for r in points.iter_mut() {
        for p in r.iter_mut() {
            *p = to_ground_frame(&plane, *p);
        }
    }
    if cfg.foot_lock_height > 0.0 {
        for &f in feet {
            let mut track: Vec<[f32; 3]> = points.iter().map(|r| r[f]).collect();
            rep.locked +=
                lock_planted_feet(&mut track, cfg.stance_height, cfg.foot_lock_height, cfg.foot_lock_radius, cfg.foot_lock_min_frames);
            for (r, p) in points.iter_mut().zip(track) {
                r[f] = p;
            }
        }
    }
    // swing clearance is measured from the stance level
    let flat = Plane { a: 0.0, b: 0.0, c: cfg.stance_height };
    for r in points.iter_mut() {
        let mut fp: Vec<[f32; 3]> = feet.iter().map(|&f| r[f]).collect();
        amplify_foot_clearance(&mut fp, &flat, cfg.clearance_factor);
        for (&f, p) in feet.iter().zip(fp) {
            r[f] = p;
        }
    }
    Ok(rep)
}

/// `p` in the frame where `plane` is `z = 0`: rotated by the smallest rotation taking the
/// plane's normal to +z, about the point of the plane under the origin.
fn to_ground_frame(plane: &Plane, p: [f32; 3]) -> [f32; 3] {
    use rapier3d::glamx::{Quat, Vec3};
    let n = Vec3::from_array(plane.normal());
    let q = Quat::from_rotation_arc(n, Vec3::Z);
    (q * (Vec3::from_array(p) - Vec3::new(0.0, 0.0, plane.c))).to_array()
}

/// The names of the six keypoints in a track set, in the order [`BodyKeypoints`] needs.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeypointNames {
    pub front: String,
    pub back: String,
    /// One per robot foot, in robot foot order (Go2: FR, FL, RR, RL).
    pub feet: Vec<String>,
}

impl Default for KeypointNames {
    fn default() -> Self {
        KeypointNames {
            front: "front".into(),
            back: "back".into(),
            feet: ["FR_foot", "FL_foot", "RR_foot", "RL_foot"].map(String::from).to_vec(),
        }
    }
}

impl KeypointNames {
    /// The point indices `[front, back, feet…]` in `tracks`; errors naming a missing point.
    pub fn indices(&self, tracks: &KeypointTracks) -> Result<Vec<usize>> {
        std::iter::once(&self.front)
            .chain(std::iter::once(&self.back))
            .chain(&self.feet)
            .map(|name| {
                tracks
                    .point_index(None, name)
                    .ok_or_else(|| Error::invalid("keypoint names", format!("no point `{name}` among {:?}", tracks.names)))
            })
            .collect()
    }
}

/// The frames as [`BodyKeypoints`], given the indices from [`KeypointNames::indices`].
pub fn body_keypoints(points: &[Vec<[f32; 3]>], idx: &[usize]) -> Vec<BodyKeypoints> {
    let at = |r: &Vec<[f32; 3]>, i: usize| r.get(i).copied().unwrap_or([f32::NAN; 3]);
    points
        .iter()
        .map(|r| BodyKeypoints {
            front: idx.first().map_or([f32::NAN; 3], |&i| at(r, i)),
            back: idx.get(1).map_or([f32::NAN; 3], |&i| at(r, i)),
            feet: idx.iter().skip(2).map(|&i| at(r, i)).collect(),
        })
        .collect()
}

#[cfg(test)]
#[path = "lift_tests.rs"]
mod tests;
