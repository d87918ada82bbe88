//! Pictures of a feature importance analysis: ranked bars with min–max whiskers
//! ([`draw_importance_bars`]) and a gait phase × feature heatmap ([`draw_phase_heatmap`]).
//!
//! They draw an [`ImportanceTable`], plain data that `algos::importance` builds from its report
//! (`ImportanceReport::table`), so that `viz` stays below `algos`. Labels go through the
//! 5×7 ASCII font: any other character is drawn as `?`.

use super::font::{self, ADVANCE, LINE_H};
use super::image::{Image, Rgb};
use super::plot::format_tick;

const INK: Rgb = [30, 30, 30];
const AXIS: Rgb = [120, 120, 120];
const GRID: Rgb = [228, 228, 228];
const BAR: Rgb = [31, 100, 180];
const EMPTY: Rgb = [200, 200, 200];

/// One feature's importance figures (action units).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureScores {
    pub name: String,
    /// Mean, min and max over the representative states.
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// Mean per phase, in [`ImportanceTable::phases`] order; `None` without samples.
    pub per_phase: Vec<Option<f64>>,
}

/// What the importance pictures show.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportanceTable {
    /// Picture title.
    pub title: String,
    /// Features, best first (the pictures show the first `top_n`).
    pub features: Vec<FeatureScores>,
    /// Phase names and their recorded row counts.
    pub phases: Vec<(String, usize)>,
    /// One line under the title (what the unit is, how many states).
    pub note: String,
}

/// `s` with every character outside printable ASCII replaced by `?`.
fn ascii(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_graphic() || c == ' ' { c } else { '?' }).collect()
}

/// Pixel width of `s` at scale 1.
fn width(s: &str) -> i64 {
    font::text_width(s, 1) as i64
}

/// A round tick spacing giving about `n` ticks over `span`.
fn tick_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(1e-300);
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    p * match m {
        m if m < 1.5 => 1.0,
        m if m < 3.5 => 2.0,
        m if m < 7.5 => 5.0,
        _ => 10.0,
    }
}

/// Row height of the bar chart, px.
pub const BAR_ROW_H: usize = 14;
/// Width of the bar chart's plot area, px.
pub const BAR_PLOT_W: usize = 420;

/// Horizontal bars of the first `top_n` features of `table` (best on top): the bar is the mean
/// importance over the representative states, the whisker spans their min–max, the mean is
/// printed right of the plot, names on the left. The x axis starts at 0.
///
/// Size: `L + BAR_PLOT_W + 70` × `80 + BAR_ROW_H · n` pixels, with `n = min(top_n,
/// features)` and `L = 12 + 6 · (longest of the n names, in characters)` (at least 60), but
/// at least wide enough for the title and note lines.
pub fn draw_importance_bars(table: &ImportanceTable, top_n: usize) -> Image {
    let feats = &table.features[..top_n.min(table.features.len())];
    let names: Vec<String> = feats.iter().map(|f| ascii(&f.name)).collect();
    let (title, note) = (ascii(&table.title), ascii(&table.note));
    let caption = "bar: mean over the states; whisker: min-max";
    let label_w = (12 + names.iter().map(|n| width(n) + 1).max().unwrap_or(0)).max(60);
    let (plot_w, row_h) = (BAR_PLOT_W as i64, BAR_ROW_H as i64);
    let w = (label_w + plot_w + 70).max(20 + width(&title).max(width(&note)).max(width(caption)));
    let h = 80 + row_h * feats.len() as i64;
    let mut im = Image::new(w as usize, h as usize, [255, 255, 255]);
    im.text(10, 6, &title, 1, INK);
    im.text(10, 6 + LINE_H as i64, &note, 1, AXIS);
    let (left, top) = (label_w, 44i64);
    let bottom = top + row_h * feats.len() as i64;
    let finite = |v: f64| if v.is_finite() { Some(v) } else { None };
    let hi = feats.iter().flat_map(|f| [finite(f.max), finite(f.mean)]).flatten().fold(0.0f64, f64::max);
    let hi = if hi > 0.0 { hi * 1.05 } else { 1.0 };
    let sx = |v: f64| left as f32 + (v.clamp(0.0, hi) / hi) as f32 * plot_w as f32;
    let step = tick_step(hi, 5.0);
    let mut t = 0.0;
    while t <= hi + 1e-9 * step {
        let x = sx(t);
        im.line(x, top as f32, x, bottom as f32, 1.0, GRID);
        let l = format_tick(t, step);
        im.text(x.round() as i64 - width(&l) / 2, top - 11, &l, 1, AXIS);
        t += step;
    }
    for (k, (f, name)) in feats.iter().zip(&names).enumerate() {
        let y = top + row_h * k as i64;
        im.text(left - 6 - width(name), y + (row_h - 7) / 2, name, 1, INK);
        let Some(mean) = finite(f.mean) else {
            im.text(left + 4, y + (row_h - 7) / 2, "n/a", 1, AXIS);
            continue;
        };
        let x1 = sx(mean).round() as i64;
        im.fill_rect(left, y + 2, (x1 - left).max(1), row_h - 4, BAR);
        if let (Some(lo), Some(up)) = (finite(f.min), finite(f.max))
            && up > lo
        {
            let (a, b, cy) = (sx(lo), sx(up), (y + row_h / 2) as f32);
            im.line(a, cy, b, cy, 1.0, INK);
            im.line(a, cy - 3.0, a, cy + 3.0, 1.0, INK);
            im.line(b, cy - 3.0, b, cy + 3.0, 1.0, INK);
        }
        let v = format_tick(mean, step / 100.0);
        im.text(left + plot_w + 8, y + (row_h - 7) / 2, &v, 1, INK);
    }
    im.line(left as f32, top as f32, left as f32, bottom as f32, 1.0, AXIS);
    im.line(left as f32, bottom as f32, (left + plot_w) as f32, bottom as f32, 1.0, AXIS);
    im.text(left, bottom + 8, "importance (action units per std of the feature)", 1, INK);
    im.text(left, bottom + 8 + LINE_H as i64, caption, 1, AXIS);
    im
}

/// Heatmap cell size, px (width, height).
pub const HEAT_CELL: (usize, usize) = (16, 18);

/// Colour of `t` in `[0, 1]`: pale yellow → orange → dark red.
fn heat(t: f64) -> Rgb {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let stops: [Rgb; 3] = [[255, 250, 215], [245, 150, 50], [130, 20, 30]];
    let (a, b, u) = if t <= 0.5 { (stops[0], stops[1], t * 2.0) } else { (stops[1], stops[2], t * 2.0 - 1.0) };
    [0, 1, 2].map(|k| (a[k] as f64 + (b[k] as f64 - a[k] as f64) * u).round() as u8)
}

/// Gait phases (rows, labelled with their row counts) × the first `top_n` features of `table`
/// (columns, best left, names written upwards). The colour of a cell is the phase's mean
/// importance divided by the largest phase mean of that feature (per-feature normalization: a
/// column shows in which phases the feature matters most, not how it compares with other
/// columns); grey cells are phases without samples.
///
/// Size: `R + HEAT_CELL.0 · n + 20` × `T + HEAT_CELL.1 · phases + 60` pixels, with `n =
/// min(top_n, features)`, `R = 12 + 6 · (longest row label)` and `T = 40 + 6 · (longest
/// of the n names)`, but at least wide enough for the title, note and caption lines.
pub fn draw_phase_heatmap(table: &ImportanceTable, top_n: usize) -> Image {
    let feats = &table.features[..top_n.min(table.features.len())];
    let names: Vec<String> = feats.iter().map(|f| ascii(&f.name)).collect();
    let rows: Vec<String> = table.phases.iter().map(|(p, n)| format!("{} (n={n})", ascii(p))).collect();
    let (title, note) = (ascii(&table.title), ascii(&table.note));
    let caption = "colour: phase mean / the feature's largest phase mean (per feature); grey: no samples";
    let (cw, ch) = (HEAT_CELL.0 as i64, HEAT_CELL.1 as i64);
    let row_w = 12 + rows.iter().map(|r| width(r) + 1).max().unwrap_or(0);
    let top = 40 + names.iter().map(|n| (n.chars().count() * ADVANCE) as i64).max().unwrap_or(0);
    let w = (row_w + cw * feats.len() as i64 + 20).max(20 + width(&title).max(width(&note)).max(width(caption)));
    let h = top + ch * rows.len() as i64 + 60;
    let mut im = Image::new(w as usize, h as usize, [255, 255, 255]);
    im.text(10, 6, &title, 1, INK);
    im.text(10, 6 + LINE_H as i64, &note, 1, AXIS);
    let left = row_w;
    for (j, name) in names.iter().enumerate() {
        let x = left + cw * j as i64 + (cw - 8) / 2;
        im.text_vertical(x, top - 5, name, INK);
    }
    for (r, label) in rows.iter().enumerate() {
        let y = top + ch * r as i64;
        im.text(left - 6 - width(label), y + (ch - 7) / 2, label, 1, INK);
    }
    for (j, f) in feats.iter().enumerate() {
        let peak = f.per_phase.iter().flatten().copied().filter(|v| v.is_finite()).fold(0.0f64, f64::max);
        for r in 0..rows.len() {
            let (x, y) = (left + cw * j as i64, top + ch * r as i64);
            let c = match f.per_phase.get(r).copied().flatten() {
                Some(v) if v.is_finite() => heat(if peak > 0.0 { v / peak } else { 0.0 }),
                _ => EMPTY,
            };
            im.fill_rect(x + 1, y + 1, cw - 2, ch - 2, c);
        }
    }
    // legend: the colour scale from 0 to 1
    let ly = top + ch * rows.len() as i64 + 12;
    let lw = 120i64;
    for k in 0..lw {
        im.fill_rect(left + k, ly, 1, 8, heat(k as f64 / (lw - 1) as f64));
    }
    im.text(left - 6 - width("0"), ly, "0", 1, AXIS);
    im.text(left + lw + 6, ly, "1", 1, AXIS);
    im.text(10, ly + 16, caption, 1, AXIS);
    im
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> ImportanceTable {
        let f = |name: &str, mean: f64, per_phase: Vec<Option<f64>>| FeatureScores {
            name: name.into(),
            mean,
            min: mean * 0.5,
            max: mean * 1.5,
            per_phase,
        };
        ImportanceTable {
            title: "feature importance, walk".into(),
            features: vec![
                f("joint_vel.FR_calf_joint", 0.9, vec![Some(1.0), Some(0.2), None]),
                f("base_ang_vel.z", 0.5, vec![Some(0.1), Some(0.6), None]),
                f("velocity_commands.vx", 0.2, vec![Some(0.2), Some(0.2), None]),
                f("ignored", 0.0, vec![Some(0.0), Some(0.0), None]),
            ],
            phases: vec![("stance".into(), 10), ("swing:FR_foot+RL_foot".into(), 5), ("flight".into(), 0)],
            note: "test".into(),
        }
    }

    fn non_white(im: &Image) -> usize {
        im.rgb.chunks(3).filter(|c| c != &[255, 255, 255]).count()
    }

    #[test]
    fn importance_bars_size_and_determinism() {
        let t = table();
        let im = draw_importance_bars(&t, 3);
        let label_w = (12 + 6 * "joint_vel.FR_calf_joint".len() as i64).max(60);
        assert_eq!((im.width as i64, im.height as i64), (label_w + BAR_PLOT_W as i64 + 70, 80 + 3 * BAR_ROW_H as i64));
        assert!(non_white(&im) > 1000);
        // the bar of the best feature is drawn in the bar colour
        assert!(im.rgb.chunks(3).any(|c| c == BAR));
        assert_eq!(im, draw_importance_bars(&t, 3));
        let all = draw_importance_bars(&t, 100);
        assert_eq!(all.height, 80 + 4 * BAR_ROW_H);
        assert!(draw_importance_bars(&ImportanceTable { features: vec![], ..t }, 5).height == 80);
    }

    #[test]
    fn importance_heatmap_size_and_determinism() {
        let t = table();
        let im = draw_phase_heatmap(&t, 4);
        let caption = "colour: phase mean / the feature's largest phase mean (per feature); grey: no samples";
        let row_w = 12 + 6 * "swing:FR_foot+RL_foot (n=5)".len() as i64;
        let top = 40 + 6 * "joint_vel.FR_calf_joint".len() as i64;
        let w = (row_w + 4 * HEAT_CELL.0 as i64 + 20).max(20 + font::text_width(caption, 1) as i64);
        assert_eq!((im.width as i64, im.height as i64), (w, top + 3 * HEAT_CELL.1 as i64 + 60));
        assert!(non_white(&im) > 1000);
        // the empty phase is grey, the peak cell of the first feature the darkest colour
        assert!(im.rgb.chunks(3).any(|c| c == EMPTY));
        assert!(im.rgb.chunks(3).any(|c| c == heat(1.0)));
        assert_eq!(im, draw_phase_heatmap(&t, 4));
    }

    #[test]
    fn importance_labels_are_ascii() {
        assert_eq!(ascii("knee\u{b0}"), "knee?");
        assert_eq!(heat(0.0), [255, 250, 215]);
        assert_eq!(heat(f64::NAN), heat(0.0));
    }
}
