//! Frames → animated GIF, and [`record_rollout`]: a policy driving a [`LeggedEnv`] (any
//! task), rendered to a GIF as it runs.
//!
//! Colours go through one fixed palette, a 6 × 7 × 6 RGB cube (252 colours; green gets the
//! extra level because the eye resolves it best), optionally with 4 × 4 ordered dithering.
//! No per-frame quantization, so the same frames always give the same bytes.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::image::Image;
use super::render::{Overlay, RenderConfig, Renderer};
use crate::envs::legged::{LeggedEnv, Task};
use crate::envs::{Env, derive_seed};
use crate::error::{Error, Result};

const LEVELS: [usize; 3] = [6, 7, 6];

/// The fixed palette: 252 RGB triples, index `r·42 + g·6 + b` for levels `r, b < 6, g < 7`.
pub fn palette() -> Vec<u8> {
    let mut p = Vec::with_capacity(252 * 3);
    for r in 0..LEVELS[0] {
        for g in 0..LEVELS[1] {
            for b in 0..LEVELS[2] {
                for (v, n) in [(r, LEVELS[0]), (g, LEVELS[1]), (b, LEVELS[2])] {
                    p.push((v * 255 / (n - 1)) as u8);
                }
            }
        }
    }
    p
}

/// 4 × 4 Bayer matrix (thresholds 0..16).
const BAYER: [[u8; 4]; 4] = [[0, 8, 2, 10], [12, 4, 14, 6], [3, 11, 1, 9], [15, 7, 13, 5]];

/// Palette indices of `im` (row-major) into `out`, with ordered dithering when `dither`.
pub fn quantize(im: &Image, dither: bool, out: &mut Vec<u8>) {
    out.clear();
    out.reserve(im.width * im.height);
    for y in 0..im.height {
        for x in 0..im.width {
            let i = 3 * (y * im.width + x);
            let d = if dither { (BAYER[y & 3][x & 3] as f32 + 0.5) / 16.0 } else { 0.5 };
            let mut idx = 0usize;
            for c in 0..3 {
                let n = LEVELS[c];
                let v = im.rgb[i + c] as f32 * (n - 1) as f32 / 255.0;
                let q = ((v + d).floor() as usize).min(n - 1);
                idx = idx * n + q;
            }
            out.push(idx as u8);
        }
    }
}

fn gif_err(path: &Path, e: gif::EncodingError) -> Error {
    match e {
        gif::EncodingError::Io(io) => Error::io(path, io),
        other => Error::Format { path: path.to_path_buf(), location: "gif".into(), msg: other.to_string() },
    }
}

/// Streams frames into an animated GIF (loops forever).
pub struct GifWriter<W: Write> {
    enc: gif::Encoder<W>,
    path: PathBuf,
    width: usize,
    height: usize,
    delay_cs: u16,
    dither: bool,
    frames: usize,
    indices: Vec<u8>,
}

impl GifWriter<BufWriter<File>> {
    /// Creates `path` for `width × height` frames shown `delay_cs` hundredths of a second each.
    pub fn create(path: impl AsRef<Path>, width: usize, height: usize, delay_cs: u16, dither: bool) -> Result<Self> {
        let path = path.as_ref();
        let f = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut w = GifWriter::new(BufWriter::new(f), width, height, delay_cs, dither)?;
        w.path = path.to_path_buf();
        Ok(w)
    }
}

impl<W: Write> GifWriter<W> {
    /// A GIF of `width × height` frames (each ≤ 65535) written to `w`.
    pub fn new(w: W, width: usize, height: usize, delay_cs: u16, dither: bool) -> Result<Self> {
        let path = PathBuf::from("<gif>");
        if width == 0 || height == 0 || width > u16::MAX as usize || height > u16::MAX as usize {
            return Err(Error::invalid("GifWriter::new", format!("frame size {width}×{height} must be within 1..=65535")));
        }
        let mut enc = gif::Encoder::new(w, width as u16, height as u16, &palette()).map_err(|e| gif_err(&path, e))?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(|e| gif_err(&path, e))?;
        Ok(GifWriter { enc, path, width, height, delay_cs, dither, frames: 0, indices: Vec::new() })
    }

    /// Appends one frame; it must have the GIF's size.
    pub fn push(&mut self, im: &Image) -> Result<()> {
        if im.width != self.width || im.height != self.height {
            return Err(Error::shape("GifWriter::push", &[im.height, im.width], &[self.height, self.width]));
        }
        quantize(im, self.dither, &mut self.indices);
        let frame = gif::Frame {
            width: self.width as u16,
            height: self.height as u16,
            delay: self.delay_cs,
            buffer: std::borrow::Cow::Borrowed(&self.indices),
            ..gif::Frame::default()
        };
        self.enc.write_frame(&frame).map_err(|e| gif_err(&self.path, e))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Writes the trailer and returns the writer (flushed).
    pub fn finish(self) -> Result<W> {
        let path = self.path.clone();
        let mut w = self.enc.into_inner().map_err(|e| gif_err(&path, e))?;
        w.flush().map_err(|e| Error::io(&path, e))?;
        Ok(w)
    }
}

/// GIF frame delay in hundredths of a second for `fps` (25 fps → 4).
pub fn delay_for_fps(fps: f32) -> u16 {
    (100.0 / fps.max(0.01)).round().clamp(1.0, u16::MAX as f32) as u16
}

/// Writes `frames` (all the same size, at least one) to `path` at `fps`, without dithering.
pub fn write_gif(path: impl AsRef<Path>, frames: &[Image], fps: f32) -> Result<()> {
    let first = frames.first().ok_or_else(|| Error::invalid("write_gif", "no frames"))?;
    let mut w = GifWriter::create(path, first.width, first.height, delay_for_fps(fps), false)?;
    for f in frames {
        w.push(f)?;
    }
    w.finish().map(|_| ())
}

/// What [`record_rollout`] records.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutVideo {
    /// Length of the rollout, simulated seconds (default 10).
    pub seconds: f32,
    /// Target frame rate; every `round(policy_rate / fps)`-th policy step is rendered and the
    /// GIF delay follows from that stride (default 25: every 2nd step of a 50 Hz policy).
    pub fps: f32,
    /// Reset seed; later episodes (after a fall or time-out) use `derive_seed(seed, k)`.
    pub seed: u64,
    /// Command held fixed for the whole rollout; `None` keeps the env's resampling.
    pub command: Option<[f32; 3]>,
    /// Ordered dithering (smoother gradients, larger files; default false).
    pub dither: bool,
    /// How frames look (default 320 × 240, follow camera).
    pub render: RenderConfig,
    /// Also save the first frame at or after this time (s) as a PNG at this path (default
    /// none).
    pub still: Option<(f32, PathBuf)>,
}

impl Default for RolloutVideo {
    fn default() -> Self {
        RolloutVideo {
            seconds: 10.0,
            fps: 25.0,
            seed: 0,
            command: Some([0.5, 0.0, 0.0]),
            dither: false,
            render: RenderConfig::default(),
            still: None,
        }
    }
}

/// What a recorded rollout did.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutReport {
    /// Frames in the GIF.
    pub frames: usize,
    /// Policy steps taken.
    pub steps: usize,
    /// Episodes that ended by termination (falls) during the rollout.
    pub terminations: usize,
    /// Episodes that ended by time-out during the rollout.
    pub truncations: usize,
    /// Frame delay, s.
    pub frame_seconds: f32,
    /// Wall-clock seconds spent (simulation, policy, rendering and encoding).
    pub wall_seconds: f64,
}

/// Steps `env` for `video.seconds` under `policy(obs [obs_dim], action [act_dim])` from a reset at
/// `video.seed`, rendering every k-th policy step into the GIF at `path`. An episode that
/// ends is reset (at the next derived seed) and the recording goes on, so falls stay visible.
pub fn record_rollout<T: Task>(
    env: &mut LeggedEnv<T>,
    video: &RolloutVideo,
    path: impl AsRef<Path>,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<RolloutReport> {
    let start = Instant::now();
    let cfg = &env.config().sim;
    let policy_dt = cfg.dt * cfg.decimation as f32;
    let stride = ((1.0 / (policy_dt * video.fps.max(1e-3))).round() as usize).max(1);
    let frame_seconds = policy_dt * stride as f32;
    let delay = (frame_seconds * 100.0).round().clamp(1.0, u16::MAX as f32) as u16;
    let steps = (video.seconds / policy_dt).round().max(0.0) as usize;
    let r = &video.render;
    let mut gif = GifWriter::create(path, r.width, r.height, delay, video.dither)?;
    let mut renderer = Renderer::new(r.clone());
    if video.command.is_some() {
        env.set_fixed_command(video.command);
    }
    let mut obs = vec![0.0f32; env.observation_space().dim()];
    let mut act = vec![0.0f32; env.action_space().dim()];
    let mut terms = vec![0.0f32; env.reward_terms().len()];
    env.reset_into(Some(video.seed), &mut obs);
    let (mut terminations, mut truncations) = (0, 0);
    for i in 0..steps {
        if i % stride == 0 {
            let cmd = env.command();
            let v = env.sim().base_lin_vel();
            let overlay = Overlay {
                command: Some(cmd),
                caption: Some(format!(
                    "t {:.2}s cmd {:.2} {:.2} {:.2} v {:.2} {:.2}",
                    i as f32 * policy_dt,
                    cmd[0],
                    cmd[1],
                    cmd[2],
                    v.x,
                    v.y
                )),
            };
            let frame = renderer.render(env.sim(), &overlay);
            gif.push(&frame)?;
            if let Some((t, p)) = &video.still {
                let k = (t / policy_dt).ceil().max(0.0) as usize;
                if i >= k && i < k + stride {
                    frame.save_png(p)?;
                }
            }
        }
        policy(&obs, &mut act)?;
        let st = env.step_into(&act, &mut obs, &mut terms);
        if st.terminated || st.truncated {
            if st.terminated {
                terminations += 1
            } else {
                truncations += 1
            }
            env.reset_into(Some(derive_seed(video.seed, (terminations + truncations) as u64)), &mut obs);
            renderer.reset_view();
        }
    }
    let frames = gif.frames();
    gif.finish()?;
    Ok(RolloutReport { frames, steps, terminations, truncations, frame_seconds, wall_seconds: start.elapsed().as_secs_f64() })
}
