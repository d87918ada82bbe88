//! The video → motion pipeline end to end: keypoint tracks, depth maps, intrinsics and camera
//! poses in; a robot [`MotionClip`] (AMP JSON ready) out. Also the folder layout it reads and
//! the synthetic generator writes, and the recovery error against a known clip.
//!
//! Folder layout ([`VideoInputs::read_dir`], [`write_dir`]):
//! - `tracks.csv` (DeepLabCut CSV, any layout) **or** `tracks.npz` (point-track arrays, with
//!   the `tracks.npz.json` sidecar naming the layout and the point names);
//! - `depth/` — one depth map per video frame, `*.png` (16-bit, millimetres) or `*.npy`
//!   (float, metres), in file-name order;
//! - `intrinsics.json` (or `.toml`): `fx, fy, cx, cy, width, height`;
//! - `trajectory.txt` — camera → world poses, TUM format; frame `t` is looked up at
//!   `first stamp + t / fps` (interpolated).
//!
//! What the code guarantees: the stages run in the paper's order (p-cutoff → lifting with a
//! robust depth → outlier rejection, gap filling, smoothing → ground plane and clearance →
//! retargeting) and each one's changes are counted in the [`VideoReport`].

use std::path::{Path, PathBuf};

use super::camera_data::{CameraTrajectory, DepthMap, Intrinsics, PoseLookup};
use super::clip::MotionClip;
use super::keypoints::{DlcCoords, KeypointTracks};
use super::lift::{CleanConfig, CleanReport, DepthFilter, KeypointNames, body_keypoints, clean, lift};
use super::point_tracks::TrackMeta;
use super::retarget::{BodyKeypoints, KeypointRetarget, KeypointRetargetReport, retarget_keypoints, toes};
use super::synthetic::SyntheticOutput;
use crate::error::{Error, Result};
use crate::sim::Robot;

/// Every setting of the pipeline.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VideoPipeline {
    /// Detections with a likelihood below this are dropped (DeepLabCut's default 0.6; the
    /// DLC paper used 0.8). Default 0.6.
    pub p_cutoff: f32,
    /// Video frame rate when the tracks do not carry one, frames/s. Default 30.
    pub fps: f32,
    pub names: KeypointNames,
    /// Distance from the visible surface to each keypoint along the ray, m, in the order
    /// front, back, feet; empty = all 0.
    pub surface_offsets: Vec<f32>,
    pub depth: DepthFilter,
    pub clean: CleanConfig,
    pub retarget: KeypointRetarget,
}

impl Default for VideoPipeline {
    fn default() -> Self {
        VideoPipeline {
            p_cutoff: 0.6,
            fps: 30.0,
            names: KeypointNames::default(),
            surface_offsets: Vec::new(),
            depth: DepthFilter::default(),
            clean: CleanConfig::default(),
            retarget: KeypointRetarget::default(),
        }
    }
}

/// Where the depth maps come from.
#[derive(Clone, Debug)]
pub enum DepthSource {
    /// In memory, one per frame.
    Maps(Vec<DepthMap>),
    /// Files read one at a time, one per frame.
    Files(Vec<PathBuf>),
}

/// The inputs of one video.
#[derive(Clone, Debug)]
pub struct VideoInputs {
    pub tracks: KeypointTracks,
    pub depth: DepthSource,
    pub intrinsics: Intrinsics,
    pub trajectory: CameraTrajectory,
}

/// What each stage did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VideoReport {
    /// Frames of the video.
    pub frames: usize,
    /// The first video frame of the clip (frames before it, and after the last, lacked a
    /// keypoint with nothing on one side to fill it from); the clip starts at
    /// `first_frame / fps` s of the video.
    pub first_frame: usize,
    /// Detections removed by the p-cutoff.
    pub below_p_cutoff: usize,
    /// Detections present after the cutoff whose depth could not be found.
    pub no_depth: usize,
    pub clean: CleanReport,
    pub retarget: KeypointRetargetReport,
}

impl VideoInputs {
    /// Reads the folder layout of the module doc; errors name the missing or broken file.
    pub fn read_dir(dir: &Path) -> Result<Self> {
        let csv = dir.join("tracks.csv");
        let npz = dir.join("tracks.npz");
        let tracks = if csv.exists() {
            KeypointTracks::read_dlc_csv(&csv)?
        } else if npz.exists() {
            KeypointTracks::read_npz_tracks(&npz, &TrackMeta::read_sidecar(&npz)?)?
        } else {
            return Err(Error::invalid("video inputs", format!("{}: neither tracks.csv nor tracks.npz", dir.display())));
        };
        let ddir = dir.join("depth");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&ddir)
            .map_err(|e| Error::io(&ddir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "png" || x == "npy"))
            .collect();
        files.sort();
        let intr_path = if dir.join("intrinsics.json").exists() { dir.join("intrinsics.json") } else { dir.join("intrinsics.toml") };
        Ok(VideoInputs {
            tracks,
            depth: DepthSource::Files(files),
            intrinsics: Intrinsics::read(&intr_path)?,
            trajectory: CameraTrajectory::read_tum(&dir.join("trajectory.txt"))?,
        })
    }
}

/// Writes a synthetic video in the folder layout of the module doc (`tracks.csv` as a
/// DeepLabCut analysis file, depth as 16-bit millimetre PNGs; numbered maps left from an
/// earlier, longer video are removed) and returns the folder.
pub fn write_dir(video: &SyntheticOutput, dir: &Path) -> Result<PathBuf> {
    let ddir = dir.join("depth");
    std::fs::create_dir_all(&ddir).map_err(|e| Error::io(&ddir, e))?;
    video.tracks.write_dlc_csv(&dir.join("tracks.csv"), DlcCoords::XyLikelihood)?;
    for (t, m) in video.depth.iter().enumerate() {
        m.write_png(&ddir.join(format!("{t:06}.png")), DepthMap::MILLIMETRES)?;
    }
    // maps of an earlier, longer video in the same folder would be read as this one's
    for t in video.depth.len().. {
        let stale = ddir.join(format!("{t:06}.png"));
        if !stale.exists() {
            break;
        }
        std::fs::remove_file(&stale).map_err(|e| Error::io(&stale, e))?;
    }
    video.intrinsics.write(&dir.join("intrinsics.json"))?;
    video.trajectory.write_tum(&dir.join("trajectory.txt"))?;
    Ok(dir.to_path_buf())
}

/// Runs the pipeline on `inp` for `robot`. Errors name the stage and what is wrong (a depth
/// file, a missing keypoint name, a frame count that differs between tracks and depth maps).
pub fn video_to_clip(inp: &VideoInputs, robot: &Robot, cfg: &VideoPipeline) -> Result<(MotionClip, VideoReport)> {
    let (kps, mut rep) = video_to_keypoints(inp, cfg)?;
    let fps = inp.tracks.fps.unwrap_or(cfg.fps);
    let (mut clip, r) = retarget_keypoints(&kps, fps, robot, &cfg.retarget)?;
    clip.name = "video".into();
    rep.retarget = r;
    Ok((clip, rep))
}

/// The pipeline up to the cleaned 3-D keypoints: one [`BodyKeypoints`] per video frame from
/// `report.first_frame` on, complete, in the ground frame ([`super::lift`]).
pub fn video_to_keypoints(inp: &VideoInputs, cfg: &VideoPipeline) -> Result<(Vec<BodyKeypoints>, VideoReport)> {
    let mut tracks = inp.tracks.clone();
    let t_n = tracks.num_frames();
    let n_depth = match &inp.depth {
        DepthSource::Maps(m) => m.len(),
        DepthSource::Files(f) => f.len(),
    };
    if n_depth != t_n {
        return Err(Error::invalid("video_to_clip", format!("{t_n} tracked frames but {n_depth} depth maps")));
    }
    let mut rep = VideoReport { frames: t_n, ..Default::default() };
    rep.below_p_cutoff = tracks.apply_p_cutoff(cfg.p_cutoff);
    let idx = cfg.names.indices(&tracks)?;
    let fps = tracks.fps.unwrap_or(cfg.fps);
    let t0 = inp.trajectory.stamps.first().copied().unwrap_or(0.0);
    let poses = (0..t_n)
        .map(|t| {
            let time = t0 + t as f64 / fps as f64;
            inp.trajectory.pose_at(time, PoseLookup::Interpolate).or_else(|| inp.trajectory.pose_at(time, PoseLookup::Nearest))
        })
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| Error::invalid("video_to_clip", "the camera trajectory has no poses"))?;
    let mut offsets = vec![0.0; tracks.num_points()];
    for (k, &i) in idx.iter().enumerate() {
        offsets[i] = cfg.surface_offsets.get(k).copied().unwrap_or(0.0);
    }
    let mut load = |t: usize| -> Result<DepthMap> {
        match &inp.depth {
            DepthSource::Maps(m) => Ok(m[t].clone()),
            DepthSource::Files(f) => DepthMap::read(&f[t]),
        }
    };
    let lifted = lift(&tracks, &mut load, &inp.intrinsics, &poses, &offsets, &cfg.depth)?;
    let present = (0..t_n).flat_map(|t| idx.iter().map(move |&n| (t, n))).filter(|&(t, n)| tracks.get(t, n).is_some()).count();
    let lifted_ok = lifted.iter().flat_map(|r| idx.iter().map(move |&n| r[n])).filter(|p| p[0].is_finite()).count();
    rep.no_depth = present - lifted_ok;
    let mut six: Vec<Vec<[f32; 3]>> = lifted.iter().map(|r| idx.iter().map(|&n| r[n]).collect()).collect();
    let feet: Vec<usize> = (2..idx.len()).collect();
    rep.clean = clean(&mut six, &feet, &cfg.clean)?;
    let kps = body_keypoints(&six, &(0..idx.len()).collect::<Vec<_>>());
    // frames still incomplete at either end (no evidence to fill them) are trimmed
    let first = kps.iter().position(|k| k.is_complete());
    let last = kps.iter().rposition(|k| k.is_complete());
    let (Some(a), Some(b)) = (first, last) else {
        return Err(Error::invalid("video_to_clip", "no frame has all six keypoints after cleaning"));
    };
    if let Some(bad) = (a..=b).find(|&t| !kps[t].is_complete()) {
        return Err(Error::invalid(
            "video_to_clip",
            format!("frame {bad}: a keypoint is missing for longer than clean.max_gap ({} frames)", cfg.clean.max_gap),
        ));
    }
    rep.first_frame = a;
    Ok((kps[a..=b].to_vec(), rep))
}

/// How far a recovered clip is from the clip that was filmed.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RecoveryError {
    /// RMS joint-angle difference over frames and joints, rad.
    pub joint_rmse: f64,
    /// Mean toe position difference in the base frame (what the AMP observation sees), cm.
    pub foot_error_cm: f64,
    /// Mean base position difference in the world, cm (camera drift shows here).
    pub base_error_cm: f64,
    /// Frames compared.
    pub frames: usize,
}

/// Compares `got` with `truth` at `got`'s frame times (from `start` s into `truth`).
pub fn recovery_error(truth: &MotionClip, got: &MotionClip, start: f64) -> RecoveryError {
    let (mut se, mut nj, mut foot, mut nf, mut base) = (0.0f64, 0usize, 0.0f64, 0usize, 0.0f64);
    for (i, g) in got.frames.iter().enumerate() {
        let w = truth.frame_at(start + i as f64 * got.frame_duration);
        for (a, b) in g.joint_pos.iter().zip(&w.joint_pos) {
            se += ((a - b) as f64).powi(2);
            nj += 1;
        }
        for (a, b) in toes(g).iter().zip(&toes(&w)) {
            foot += (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>().sqrt();
            nf += 1;
        }
        base += (0..3).map(|k| ((g.base_pos[k] - w.base_pos[k]) as f64).powi(2)).sum::<f64>().sqrt();
    }
    let n = got.frames.len().max(1) as f64;
    RecoveryError {
        joint_rmse: (se / nj.max(1) as f64).sqrt(),
        foot_error_cm: 100.0 * foot / nf.max(1) as f64,
        base_error_cm: 100.0 * base / n,
        frames: got.frames.len(),
    }
}

/// The synthetic video as pipeline inputs in memory (what [`VideoInputs::read_dir`] gives
/// for the folder [`write_dir`] writes, without the files).
pub fn synthetic_inputs(video: &SyntheticOutput) -> VideoInputs {
    VideoInputs {
        tracks: video.tracks.clone(),
        depth: DepthSource::Maps(video.depth.clone()),
        intrinsics: video.intrinsics,
        trajectory: video.trajectory.clone(),
    }
}

/// Films each clip with `video` (seed `video.seed + i` for clip `i`) and recovers it through
/// the pipeline: the expert data of the "Video" AMP variant, made from clips whose truth is
/// known, with each clip's recovery error. Recovered clips keep their source's name (with
/// `_video` appended) and weight. The synthetic scene is flat ground: clips that step onto
/// terrain (stairs, box) are not supported and are an error.
pub fn film_and_recover(
    clips: &[MotionClip],
    robot: &Robot,
    video: &super::synthetic::SyntheticVideo,
    cfg: &VideoPipeline,
) -> Result<(super::MotionLibrary, Vec<RecoveryError>)> {
    let mut out = Vec::with_capacity(clips.len());
    let mut errs = Vec::with_capacity(clips.len());
    let radius = super::gaits::foot_radius(robot);
    for (i, c) in clips.iter().enumerate() {
        // on flat ground some toe touches z = radius in every frame; on stairs or a box the
        // lowest toe climbs with the robot
        let lowest = |f: &super::Frame| f.world_toes().iter().map(|p| p[2]).fold(f32::MAX, f32::min);
        if let Some((k, f)) = c.frames.iter().enumerate().find(|(_, f)| lowest(f) > radius + 0.05) {
            return Err(Error::invalid(
                "film_and_recover",
                format!(
                    "clip `{}` leaves the flat ground at frame {k} (lowest toe {:.3} m): the synthetic scene has no terrain",
                    c.name,
                    lowest(f)
                ),
            ));
        }
        let v = super::synthetic::SyntheticVideo { seed: video.seed + i as u64, ..video.clone() };
        let filmed = v.film(c, robot, &cfg.retarget)?;
        let (mut r, rep) = video_to_clip(&synthetic_inputs(&filmed), robot, cfg)?;
        errs.push(recovery_error(c, &r, rep.first_frame as f64 / v.fps as f64));
        r.name = format!("{}_video", c.name);
        r.weight = c.weight;
        out.push(r);
    }
    Ok((super::MotionLibrary::new(out)?, errs))
}
