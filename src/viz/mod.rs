//! Pictures of what the robot does and of how training went, without a GPU, window system
//! or browser: ray-cast frames of a simulation ([`render`]), animated GIFs of policy rollouts
//! ([`gif`]), training curves from `metrics.csv` as PNG charts ([`plot`]), and feature
//! importance bars and phase heatmaps ([`importance`]).
//!
//! Everything is drawn by this crate (text with a built-in bitmap font, [`font`]) and encoded
//! by the pure-Rust `gif` and `png` crates: no system libraries or fonts. The same scene gives
//! the same bytes.
//!
//! Layering: `viz` reads `sim` (geometry through [`crate::sim::camera`]) and `envs` (the walk
//! env for rollouts); it knows nothing of `algos`, which calls [`plot::plot_run`] at the end
//! of training.

pub mod font;
pub mod gif;
pub mod image;
pub mod importance;
pub mod plot;
pub mod render;

#[cfg(test)]
mod tests;

pub use gif::{GifWriter, RolloutReport, RolloutVideo, record_rollout, write_gif};
pub use image::{Image, Rgb};
pub use importance::{FeatureScores, ImportanceTable, draw_importance_bars, draw_phase_heatmap};
pub use plot::{Metrics, SweepCell, draw_start_poses, draw_success_matrix, draw_sweep_heatmap, plot_run};
pub use render::{FollowCamera, Overlay, RenderConfig, Renderer, View, render_frame};
