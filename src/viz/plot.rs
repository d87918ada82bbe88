//! Training curves: a run's `metrics.csv` → PNG line charts in the run folder.
//!
//! [`plot_run`] writes `curves.png` (mean return, mean episode length, learning rate, KL,
//! policy std, throughput against iteration) and, when the run logs reward terms,
//! `episode_terms.png` (one small chart per `Episode/<term>` column). Axes carry tick labels,
//! every chart a title and, with more than one series, a legend; text uses the built-in
//! [`super::font`]. NaN cells (iterations before the first finished episode) are gaps.

use std::path::{Path, PathBuf};

use super::font::{self, LINE_H};
use super::image::{Image, Rgb};
use crate::error::{Error, Result};

/// A parsed `metrics.csv`: named columns of numbers (NaN where a cell is NaN or empty).
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    /// Column names from the header line.
    pub columns: Vec<String>,
    /// `rows[i][j]`: line `i + 2`, column `j`.
    pub rows: Vec<Vec<f64>>,
}

impl Metrics {
    /// Parses CSV `text`; `path` only names the file in errors. A missing header, a row whose
    /// cell count differs from the header's, or a cell that is not a number is
    /// [`Error::Format`] naming the line.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let err = |line: usize, msg: String| Error::Format { path: path.to_path_buf(), location: format!("line {line}"), msg };
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
        let (n0, header) = lines
            .by_ref()
            .find(|(_, l)| !l.trim().is_empty())
            .ok_or_else(|| err(1, "empty file: a header line naming the columns is missing".into()))?;
        let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        if let Some(c) = columns.iter().find(|c| c.is_empty() || c.parse::<f64>().is_ok()) {
            return Err(err(n0, format!("the first line must name the columns (a header), found `{c}`")));
        }
        let mut rows = Vec::new();
        for (n, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != columns.len() {
                return Err(err(n, format!("{} cells, the header has {}", cells.len(), columns.len())));
            }
            let mut row = Vec::with_capacity(cells.len());
            for (j, c) in cells.iter().enumerate() {
                let c = c.trim();
                let v = if c.is_empty() {
                    f64::NAN
                } else {
                    c.parse::<f64>().map_err(|_| err(n, format!("column `{}`: `{c}` is not a number", columns[j])))?
                };
                row.push(v);
            }
            rows.push(row);
        }
        Ok(Metrics { columns, rows })
    }

    /// Reads and parses a CSV file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Metrics::parse(&text, path)
    }

    /// The values of column `name`, if present.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[j]).collect())
    }

    /// The `iteration` column, or the row numbers 1, 2, … when there is none.
    pub fn iterations(&self) -> Vec<f64> {
        self.column("iteration").unwrap_or_else(|| (1..=self.rows.len()).map(|i| i as f64).collect())
    }
}

/// One line of a chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// `(x, y)` points; a non-finite `y` breaks the line.
    pub points: Vec<(f64, f64)>,
}

/// A line chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Title above the plot area.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Logarithmic y axis when every value is positive and they span more than 50×.
    pub auto_log_y: bool,
}

/// Colours of successive series.
pub const SERIES_COLORS: [Rgb; 6] = [[31, 100, 180], [220, 90, 20], [40, 150, 60], [200, 40, 50], [130, 80, 180], [120, 120, 120]];
const INK: Rgb = [30, 30, 30];
const GRID: Rgb = [228, 228, 228];
const AXIS: Rgb = [120, 120, 120];

/// Step between ticks: 1, 2 or 5 × 10^k, giving about `n` intervals over `span`.
fn nice_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(1e-300);
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    p * if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    }
}

/// A tick label: plain decimals with as many places as `step` needs, or `1.5e4` notation for
/// very large or small magnitudes.
pub fn format_tick(v: f64, step: f64) -> String {
    if v == 0.0 || (step > 0.0 && v.abs() < step * 1e-6) {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{:.1e}", v);
        return s.replace(".0e", "e");
    }
    let places = if step > 0.0 { (-step.log10().floor()).clamp(0.0, 4.0) as usize } else { 2 };
    format!("{:.*}", places, v)
}

/// Draws `chart` into the `w × h` rectangle of `im` at `(x0, y0)`.
pub fn draw_chart(im: &mut Image, x0: i64, y0: i64, w: i64, h: i64, chart: &Chart) {
    im.fill_rect(x0, y0, w, h, [255, 255, 255]);
    let tw = font::text_width(&chart.title, 1) as i64;
    im.text(x0 + (w - tw).max(0) / 2, y0 + 4, &chart.title, 1, INK);
    let (left, right, top, bottom) = (x0 + 50, x0 + w - 16, y0 + 16, y0 + h - 28);
    if right - left < 10 || bottom - top < 10 {
        return;
    }
    let finite: Vec<(f64, f64)> =
        chart.series.iter().flat_map(|s| s.points.iter().copied()).filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
    if finite.is_empty() {
        im.text(left + 8, (top + bottom) / 2, "no data", 1, AXIS);
        im.line(left as f32, bottom as f32, right as f32, bottom as f32, 1.0, AXIS);
        im.line(left as f32, top as f32, left as f32, bottom as f32, 1.0, AXIS);
        return;
    }
    let (mut xlo, mut xhi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (ylo0, yhi0) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let log = chart.auto_log_y && ylo0 > 0.0 && yhi0 / ylo0 > 50.0;
    let fy = |y: f64| if log { y.log10() } else { y };
    let (mut ylo, mut yhi) = (fy(ylo0), fy(yhi0));
    if xhi <= xlo {
        xlo -= 0.5;
        xhi += 0.5;
    }
    if yhi <= ylo {
        let d = if ylo.abs() > 0.0 { ylo.abs() * 0.1 } else { 1.0 };
        ylo -= d;
        yhi += d;
    } else {
        let pad = 0.05 * (yhi - ylo);
        ylo -= pad;
        yhi += pad;
    }
    let sx = |x: f64| left as f64 + (x - xlo) / (xhi - xlo) * (right - left) as f64;
    let sy = |y: f64| bottom as f64 - (y - ylo) / (yhi - ylo) * (bottom - top) as f64;
    // y grid and ticks
    let ystep = if log { 1.0 } else { nice_step(yhi - ylo, 4.0) };
    let mut t = (ylo / ystep).ceil() * ystep;
    while t <= yhi + 1e-9 * ystep {
        let py = sy(t).round() as i64;
        im.line(left as f32, py as f32, right as f32, py as f32, 1.0, GRID);
        im.line((left - 3) as f32, py as f32, left as f32, py as f32, 1.0, AXIS);
        let label = if log { format!("1e{}", t.round() as i64) } else { format_tick(t, ystep) };
        let lw = font::text_width(&label, 1) as i64;
        im.text(left - 5 - lw, py - 3, &label, 1, INK); // glyph centre on the grid line
        t += ystep;
    }
    // x grid and ticks
    let xstep = nice_step(xhi - xlo, 5.0).max(if xhi - xlo >= 5.0 { 1.0 } else { 0.0 });
    let mut t = (xlo / xstep).ceil() * xstep;
    while t <= xhi + 1e-9 * xstep {
        let px = sx(t).round() as i64;
        im.line(px as f32, top as f32, px as f32, bottom as f32, 1.0, GRID);
        im.line(px as f32, bottom as f32, px as f32, (bottom + 3) as f32, 1.0, AXIS);
        let label = format_tick(t, xstep);
        let lw = font::text_width(&label, 1) as i64;
        im.text(px - lw / 2, bottom + 5, &label, 1, INK);
        t += xstep;
    }
    im.line(left as f32, bottom as f32, right as f32, bottom as f32, 1.0, AXIS);
    im.line(left as f32, top as f32, left as f32, bottom as f32, 1.0, AXIS);
    let xw = font::text_width(&chart.x_label, 1) as i64;
    im.text((left + right - xw) / 2, bottom + 5 + LINE_H as i64 + 1, &chart.x_label, 1, AXIS);
    // the lines
    for (k, s) in chart.series.iter().enumerate() {
        let c = SERIES_COLORS[k % SERIES_COLORS.len()];
        let mut prev: Option<(f32, f32)> = None;
        let mut lone = true;
        for &(x, y) in &s.points {
            if !(x.is_finite() && y.is_finite() && (!log || y > 0.0)) {
                if let (Some(p), true) = (prev, lone) {
                    im.disc(p.0, p.1, 1.5, c);
                }
                prev = None;
                continue;
            }
            let p = (sx(x) as f32, sy(fy(y)) as f32);
            match prev {
                Some(q) => {
                    im.line(q.0, q.1, p.0, p.1, 1.5, c);
                    lone = false;
                }
                None => lone = true,
            }
            prev = Some(p);
        }
        if let (Some(p), true) = (prev, lone) {
            im.disc(p.0, p.1, 1.5, c);
        }
    }
    // legend
    if chart.series.len() > 1 {
        let lw = chart.series.iter().map(|s| font::text_width(&s.name, 1)).max().unwrap_or(0) as i64 + 18;
        let lh = chart.series.len() as i64 * LINE_H as i64 + 4;
        let (lx, ly) = (right - lw - 4, top + 4);
        im.fill_rect(lx, ly, lw, lh, [255, 255, 255]);
        for (k, s) in chart.series.iter().enumerate() {
            let c = SERIES_COLORS[k % SERIES_COLORS.len()];
            let yy = ly + 3 + k as i64 * LINE_H as i64;
            im.fill_rect(lx + 3, yy + 2, 10, 3, c);
            im.text(lx + 16, yy, &s.name, 1, INK);
        }
    }
}

/// A bar chart: one bar per group at its mean, with a whisker over its range (the figure-4
/// layout of a comparison: one panel per metric, one bar per variant, the range over seeds).
#[derive(Clone, Debug, PartialEq)]
pub struct BarChart {
    /// Title above the plot area (the metric and its unit).
    pub title: String,
    /// One bar per entry: `(label, values)`; the bar is the mean of the finite values, the
    /// whisker spans their min–max; a group without finite values is drawn as "n/a".
    pub bars: Vec<(String, Vec<f64>)>,
}

/// Draws `chart` into the `w × h` rectangle of `im` at `(x0, y0)`. The y axis starts at 0
/// (or at the lowest value when one is negative).
pub fn draw_bars(im: &mut Image, x0: i64, y0: i64, w: i64, h: i64, chart: &BarChart) {
    im.fill_rect(x0, y0, w, h, [255, 255, 255]);
    let tw = font::text_width(&chart.title, 1) as i64;
    im.text(x0 + (w - tw).max(0) / 2, y0 + 4, &chart.title, 1, INK);
    let (left, right, top, bottom) = (x0 + 50, x0 + w - 10, y0 + 18, y0 + h - 30);
    if right - left < 10 || bottom - top < 10 || chart.bars.is_empty() {
        return;
    }
    let finite = |v: &[f64]| v.iter().copied().filter(|x| x.is_finite()).collect::<Vec<f64>>();
    let all: Vec<f64> = chart.bars.iter().flat_map(|(_, v)| finite(v)).collect();
    let ylo = all.iter().copied().fold(0.0f64, f64::min);
    let mut yhi = all.iter().copied().fold(0.0f64, f64::max);
    if yhi <= ylo {
        yhi = ylo + 1.0;
    }
    let yhi = yhi + 0.08 * (yhi - ylo);
    let sy = |y: f64| bottom as f64 - (y - ylo) / (yhi - ylo) * (bottom - top) as f64;
    let ystep = nice_step(yhi - ylo, 4.0);
    let mut t = (ylo / ystep).ceil() * ystep;
    while t <= yhi + 1e-9 * ystep {
        let py = sy(t).round() as i64;
        im.line(left as f32, py as f32, right as f32, py as f32, 1.0, GRID);
        let label = format_tick(t, ystep);
        let lw = font::text_width(&label, 1) as i64;
        im.text(left - 5 - lw, py - 3, &label, 1, INK);
        t += ystep;
    }
    let n = chart.bars.len() as i64;
    let slot = (right - left) / n;
    for (k, (label, values)) in chart.bars.iter().enumerate() {
        let c = SERIES_COLORS[k % SERIES_COLORS.len()];
        let cx = left + slot * k as i64 + slot / 2;
        let v = finite(values);
        let lw = font::text_width(label, 1) as i64;
        im.text(cx - lw / 2, bottom + 5, label, 1, INK);
        if v.is_empty() {
            let nw = font::text_width("n/a", 1) as i64;
            im.text(cx - nw / 2, bottom - 12, "n/a", 1, AXIS);
            continue;
        }
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        let bw = (slot * 3 / 5).max(2);
        let (ya, yb) = (sy(mean.max(0.0).max(ylo)).round() as i64, sy(mean.min(0.0).max(ylo)).round() as i64);
        im.fill_rect(cx - bw / 2, ya, bw, (yb - ya).max(1), c);
        if hi > lo {
            let (py0, py1) = (sy(lo) as f32, sy(hi) as f32);
            im.line(cx as f32, py0, cx as f32, py1, 1.5, INK);
            im.line((cx - bw / 4) as f32, py0, (cx + bw / 4) as f32, py0, 1.5, INK);
            im.line((cx - bw / 4) as f32, py1, (cx + bw / 4) as f32, py1, 1.5, INK);
        }
        let txt = format_tick(mean, ystep / 10.0);
        let vw = font::text_width(&txt, 1) as i64;
        im.text(cx - vw / 2, sy(hi.max(mean)).round() as i64 - 10, &txt, 1, INK);
    }
    im.line(left as f32, bottom as f32, right as f32, bottom as f32, 1.0, AXIS);
    im.line(left as f32, top as f32, left as f32, bottom as f32, 1.0, AXIS);
}

/// Bar charts in a grid of `cols` columns, each `cell_w × cell_h`, on one image.
pub fn draw_bar_grid(charts: &[BarChart], cols: usize, cell_w: usize, cell_h: usize) -> Image {
    let cols = cols.max(1).min(charts.len().max(1));
    let rows = charts.len().div_ceil(cols).max(1);
    let mut im = Image::new(cols * cell_w, rows * cell_h, [245, 245, 245]);
    for (i, c) in charts.iter().enumerate() {
        let (x, y) = ((i % cols * cell_w) as i64, (i / cols * cell_h) as i64);
        draw_bars(&mut im, x + 2, y + 2, cell_w as i64 - 4, cell_h as i64 - 4, c);
    }
    im
}

/// Charts in a grid of `cols` columns, each `cell_w × cell_h`, on one image.
pub fn draw_grid(charts: &[Chart], cols: usize, cell_w: usize, cell_h: usize) -> Image {
    let cols = cols.max(1).min(charts.len().max(1));
    let rows = charts.len().div_ceil(cols).max(1);
    let mut im = Image::new(cols * cell_w, rows * cell_h, [245, 245, 245]);
    for (i, c) in charts.iter().enumerate() {
        let (x, y) = ((i % cols * cell_w) as i64, (i / cols * cell_h) as i64);
        draw_chart(&mut im, x + 2, y + 2, cell_w as i64 - 4, cell_h as i64 - 4, c);
    }
    im
}

fn chart(m: &Metrics, title: &str, columns: &[&str], log: bool) -> Option<Chart> {
    let x = m.iterations();
    let series: Vec<Series> = columns
        .iter()
        .filter_map(|c| m.column(c).map(|ys| Series { name: c.to_string(), points: x.iter().copied().zip(ys).collect() }))
        .collect();
    (!series.is_empty()).then(|| Chart { title: title.into(), x_label: "iteration".into(), series, auto_log_y: log })
}

/// The charts of `curves.png`: those of the health columns present in `m` (`symmetry_loss`
/// only when it is ever positive), then one per
/// `Env/<name>` column (env-level scalars such as the mean terrain level).
pub fn health_charts(m: &Metrics) -> Vec<Chart> {
    [
        chart(m, "mean_return", &["mean_return"], false),
        chart(m, "mean_episode_length", &["mean_episode_length"], false),
        chart(m, "learning_rate", &["learning_rate"], true),
        chart(m, "KL divergence", &["approx_kl", "kl"], true),
        chart(m, "mean_std", &["mean_std"], false),
        chart(m, "steps_per_s", &["steps_per_s"], false),
        // only for runs with symmetry (the column is 0 otherwise)
        m.column("symmetry_loss")
            .filter(|ys| ys.iter().any(|&y| y > 0.0))
            .and_then(|_| chart(m, "symmetry_loss", &["symmetry_loss"], true)),
    ]
    .into_iter()
    .flatten()
    .chain(m.columns.iter().filter(|c| c.starts_with("Env/")).filter_map(|c| chart(m, c, &[c.as_str()], false)))
    .collect()
}

/// One chart per `Episode/<term>` column of `m`.
pub fn episode_charts(m: &Metrics) -> Vec<Chart> {
    m.columns.iter().filter(|c| c.starts_with("Episode/")).filter_map(|c| chart(m, c, &[c.as_str()], false)).collect()
}

/// Reads `run_dir/metrics.csv` and writes `curves.png` and (when the run logs reward terms)
/// `episode_terms.png` beside it; returns the paths written.
pub fn plot_run(run_dir: impl AsRef<Path>) -> Result<Vec<PathBuf>> {
    let dir = run_dir.as_ref();
    let m = Metrics::load(dir.join("metrics.csv"))?;
    let mut out = Vec::new();
    let health = health_charts(&m);
    if !health.is_empty() {
        let p = dir.join("curves.png");
        draw_grid(&health, 3, 340, 210).save_png(&p)?;
        out.push(p);
    }
    let terms = episode_charts(&m);
    if !terms.is_empty() {
        let p = dir.join("episode_terms.png");
        draw_grid(&terms, 4, 300, 180).save_png(&p)?;
        out.push(p);
    }
    Ok(out)
}

/// One evaluated command of a sweep: `(command (vx, vy, yaw), lin error m/s, yaw error rad/s,
/// fell)`.
pub type SweepCell = ([f32; 3], f64, f64, bool);

/// A heatmap of a command sweep: one panel per yaw command (columns) for the linear error
/// (top row) and the yaw-rate error (bottom row); inside a panel vx runs left → right and vy
/// bottom → top. A cell is green at 0, yellow at its threshold, red at twice it and beyond; a
/// command that fell is crossed out in black; every cell shows its error. Commands need not
/// fill the grid (missing cells stay grey).
pub fn draw_sweep_heatmap(title: &str, cells: &[SweepCell], lin_threshold: f64, yaw_threshold: f64) -> Image {
    let uniq = |k: usize| {
        let mut v: Vec<f32> = cells.iter().map(|c| c.0[k]).collect();
        v.sort_by(f32::total_cmp);
        v.dedup();
        v
    };
    let (vxs, vys, yaws) = (uniq(0), uniq(1), uniq(2));
    let (cw, ch) = (44i64, 26i64);
    let (pw, ph) = (vxs.len().max(1) as i64 * cw, vys.len().max(1) as i64 * ch);
    let (left, top, gap) = (56i64, 40i64, 24i64);
    let width = left + yaws.len().max(1) as i64 * (pw + gap) + 10;
    let height = top + 2 * (ph + 44) + 10;
    let mut im = Image::new(width as usize, height as usize, [255, 255, 255]);
    im.text(left, 8, title, 1, INK);
    let color = |e: f64, thr: f64| -> Rgb {
        let t = (e / thr).clamp(0.0, 2.0);
        let (a, b, u): (Rgb, Rgb, f64) =
            if t <= 1.0 { ([60, 170, 80], [240, 210, 60], t) } else { ([240, 210, 60], [210, 50, 40], t - 1.0) };
        [0, 1, 2].map(|k| (a[k] as f64 + (b[k] as f64 - a[k] as f64) * u).round() as u8)
    };
    for (row, (name, thr)) in [("lin_vel_error m/s", lin_threshold), ("yaw_rate_error rad/s", yaw_threshold)].iter().enumerate() {
        let y0 = top + row as i64 * (ph + 44);
        im.text(left, y0 - 12, &format!("{name} (yellow = {thr})"), 1, INK);
        for (p, &yaw) in yaws.iter().enumerate() {
            let x0 = left + p as i64 * (pw + gap);
            im.fill_rect(x0, y0, pw, ph, [225, 225, 225]);
            for (i, &vx) in vxs.iter().enumerate() {
                for (j, &vy) in vys.iter().enumerate() {
                    let Some(c) = cells.iter().find(|c| c.0 == [vx, vy, yaw]) else { continue };
                    let e = if row == 0 { c.1 } else { c.2 };
                    let (x, y) = (x0 + i as i64 * cw, y0 + (vys.len() - 1 - j) as i64 * ch);
                    im.fill_rect(x + 1, y + 1, cw - 2, ch - 2, color(e, *thr));
                    let label = format!("{e:.2}");
                    im.text(x + (cw - font::text_width(&label, 1) as i64) / 2, y + ch / 2 - 3, &label, 1, INK);
                    if c.3 {
                        im.line(x as f32 + 2.0, y as f32 + 2.0, (x + cw) as f32 - 2.0, (y + ch) as f32 - 2.0, 2.0, INK);
                        im.line(x as f32 + 2.0, (y + ch) as f32 - 2.0, (x + cw) as f32 - 2.0, y as f32 + 2.0, 2.0, INK);
                    }
                }
            }
            for (i, &vx) in vxs.iter().enumerate() {
                let l = format!("{vx}");
                im.text(x0 + i as i64 * cw + (cw - font::text_width(&l, 1) as i64) / 2, y0 + ph + 3, &l, 1, AXIS);
            }
            im.text(x0, y0 + ph + 14, &format!("vx (m/s), yaw cmd {yaw}"), 1, INK);
            if p == 0 {
                for (j, &vy) in vys.iter().enumerate() {
                    let l = format!("vy {vy}");
                    let y = y0 + (vys.len() - 1 - j) as i64 * ch + ch / 2 - 3;
                    im.text(x0 - 6 - font::text_width(&l, 1) as i64, y, &l, 1, AXIS);
                }
            }
        }
    }
    im
}

/// A success matrix like the parkour paper's table 4: one row per policy (`rows`, labels on
/// the left), one column per terrain (`cols`, names written upwards), `values[r][c]` a rate in
/// [0, 1] (`None`: not evaluated, grey). A cell runs from red (0) through yellow (0.5) to green
/// (1) and shows its percentage. Labels are drawn in ASCII (other characters become `?`).
///
/// Size: `L + 40·cols + 10` × `T + 20·rows + 10` pixels, `L = 16 + w(longest row label)`,
/// `T = 30 + w(longest column name)` with `w(s) = 6·chars − 1`, at least as wide as the title.
pub fn draw_success_matrix(title: &str, rows: &[String], cols: &[String], values: &[Vec<Option<f64>>]) -> Image {
    let ascii = |s: &str| -> String { s.chars().map(|c| if c.is_ascii() { c } else { '?' }).collect() };
    let (cw, ch) = (40i64, 20i64);
    let tw = |s: &str| font::text_width(&ascii(s), 1) as i64;
    let left = 16 + rows.iter().map(|r| tw(r)).max().unwrap_or(0);
    let top = 30 + cols.iter().map(|c| tw(c)).max().unwrap_or(0);
    let width = (left + cw * cols.len() as i64 + 10).max(20 + tw(title));
    let height = top + ch * rows.len() as i64 + 10;
    let mut im = Image::new(width as usize, height as usize, [255, 255, 255]);
    im.text(10, 6, &ascii(title), 1, INK);
    let color = |v: f64| -> Rgb {
        let t = v.clamp(0.0, 1.0) * 2.0;
        let (a, b, u): (Rgb, Rgb, f64) =
            if t <= 1.0 { ([210, 50, 40], [240, 210, 60], t) } else { ([240, 210, 60], [60, 170, 80], t - 1.0) };
        [0, 1, 2].map(|k| (a[k] as f64 + (b[k] as f64 - a[k] as f64) * u).round() as u8)
    };
    for (j, c) in cols.iter().enumerate() {
        im.text_vertical(left + cw * j as i64 + (cw - 8) / 2, top - 5, &ascii(c), INK);
    }
    for (i, r) in rows.iter().enumerate() {
        let y = top + ch * i as i64;
        im.text(left - 6 - tw(r), y + (ch - 7) / 2, &ascii(r), 1, INK);
        for j in 0..cols.len() {
            let x = left + cw * j as i64;
            match values.get(i).and_then(|row| row.get(j)).copied().flatten() {
                Some(v) if v.is_finite() => {
                    im.fill_rect(x + 1, y + 1, cw - 2, ch - 2, color(v));
                    let label = format!("{:.0}", 100.0 * v);
                    im.text(x + (cw - font::text_width(&label, 1) as i64) / 2, y + (ch - 7) / 2, &label, 1, INK);
                }
                _ => im.fill_rect(x + 1, y + 1, cw - 2, ch - 2, [210, 210, 210]),
            }
        }
    }
    im
}

/// Start poses of evaluation episodes as arrows (the beam task's out-of-distribution test,
/// beam-walking-rl.md fig. 6): each `([dx, dy, yaw], success)` is an arrow from `(dx, dy)` (m,
/// relative to the nominal start; +x, the direction of travel, points right, +y up) along the
/// heading `yaw` (rad), green on success and red otherwise, over a square of half side `range`
/// m with the in-distribution square (±0.1 m) outlined.
pub fn draw_start_poses(title: &str, poses: &[([f32; 3], bool)], range: f32) -> Image {
    let (size, margin, top) = (420i64, 40i64, 30i64);
    let mut im = Image::new((size + 2 * margin) as usize, (size + top + margin) as usize, [255, 255, 255]);
    im.text(margin, 8, title, 1, INK);
    let px = |v: f32| (v + range) / (2.0 * range) * size as f32;
    let (ox, oy) = (margin as f32, top as f32);
    im.fill_rect(margin, top, size, size, [246, 246, 246]);
    // the training range ±0.1 m, when it fits
    if range > 0.1 {
        let (a, b) = (px(-0.1), px(0.1));
        for (x0, y0, x1, y1) in [(a, a, b, a), (b, a, b, b), (b, b, a, b), (a, b, a, a)] {
            im.line(ox + x0, oy + size as f32 - y0, ox + x1, oy + size as f32 - y1, 1.0, AXIS);
        }
    }
    let len = 0.12 * size as f32;
    for &([dx, dy, yaw], ok) in poses {
        let (x, y) = (ox + px(dx), oy + size as f32 - px(dy));
        let c: Rgb = if ok { [40, 150, 60] } else { [210, 50, 40] };
        im.arrow(x, y, x + len * yaw.cos(), y - len * yaw.sin(), 1.0, 5.0, c);
    }
    let lab = format!("x, y in +/-{range} m; arrows: heading; grey square: training starts +/-0.1 m");
    im.text(margin, top + size + 10, &lab, 1, INK);
    im
}
