//! 2-D keypoint tracks from a video ([`KeypointTracks`]) and the DeepLabCut CSV layouts that
//! hold them (`reference/environments.md` §11). The point-tracker arrays (CoTracker, TAPIR)
//! are read into the same type by [`super::point_tracks`].
//!
//! DeepLabCut CSV layouts read by [`KeypointTracks::read_dlc_csv`] (header rows are named
//! by their first cell; lines and columns in messages are counted from 1, as an editor does):
//! - analysis output, one animal: `scorer,…` / `bodyparts,…` / `coords,x,y,likelihood,…`,
//!   then one row per frame: frame index, then `x, y, likelihood` per body part;
//! - analysis output, several animals (maDLC): the same with an `individuals,…` row between
//!   `scorer` and `bodyparts`;
//! - labelled data (`CollectedData_<scorer>.csv`): `coords` holds only `x, y`, and a frame
//!   is named by an image path, either in one cell or split over several leading cells
//!   (`labeled-data,video,img001.png`); the number of leading cells is where `coords` starts.
//!
//! A body part may carry `x, y` or `x, y, likelihood`; 3-D triangulation files (`x, y, z`)
//! are rejected with an error that says so. An empty cell or `NaN` is a missing value.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};

/// `T` frames × `N` named points of one video, in image pixels.
///
/// What holds for a value that passed [`KeypointTracks::validate`] (every reader ensures it):
/// - `xy` and `confidence` are `[T × N]`, row-major by frame: point `n` of frame `t` is at
///   index `t·N + n`.
/// - Pixel coordinates: origin at the top-left corner of the image, `x` to the right, `y`
///   down, pixel centres at whole numbers (OpenCV's convention, the one the camera
///   intrinsics' `cx, cy` use).
/// - A missing point (not detected, occluded, or below a likelihood cutoff) has `x` and `y`
///   both `NaN` and confidence `0`; a present point has finite `x`, `y` and confidence in
///   `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct KeypointTracks {
    /// Point names `[N]`: DeepLabCut body parts, or `p0, p1, …` for unnamed tracker points.
    pub names: Vec<String>,
    /// The individual (animal) each point belongs to `[N]`, for multi-animal data; `None`
    /// for one animal. Points are identified by `(individual, name)`.
    pub individuals: Option<Vec<String>>,
    /// Label of each frame `[T]`: the frame index as written (`"0"`, `"1"`, …) or the image
    /// path of a labelled frame (`labeled-data/video/img001.png`, leading cells joined by `/`).
    pub frame_labels: Vec<String>,
    /// Video frame rate, frames per second, where the source gives it (DeepLabCut CSVs do not).
    pub fps: Option<f32>,
    /// The DeepLabCut scorer (network or labeller) name, `None` for other sources.
    pub scorer: Option<String>,
    /// Pixel position `[x, y]` of every point in every frame `[T × N]`; `NaN` when missing.
    pub xy: Vec<[f32; 2]>,
    /// Detection likelihood or visibility probability `[T × N]`, `[0, 1]`; 1 where the source
    /// has none (labelled data, boolean visibility); 0 for missing points.
    pub confidence: Vec<f32>,
}

/// Which coordinate columns [`KeypointTracks::to_dlc_csv`] writes per point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DlcCoords {
    /// `x, y, likelihood` (analysis output).
    XyLikelihood,
    /// `x, y` (labelled data); confidences are not written.
    Xy,
}

impl KeypointTracks {
    /// `num_frames` frames of the points `names`, every point missing; frame labels `"0"`,
    /// `"1"`, …; no individuals, fps or scorer.
    pub fn new(names: Vec<String>, num_frames: usize) -> Self {
        let n = names.len() * num_frames;
        KeypointTracks {
            names,
            individuals: None,
            frame_labels: (0..num_frames).map(|t| t.to_string()).collect(),
            fps: None,
            scorer: None,
            xy: vec![[f32::NAN; 2]; n],
            confidence: vec![0.0; n],
        }
    }

    /// Number of frames `T`.
    pub fn num_frames(&self) -> usize {
        self.frame_labels.len()
    }

    /// Number of points `N`.
    pub fn num_points(&self) -> usize {
        self.names.len()
    }

    /// Position and confidence of point `n` in frame `t`; `None` when the point is missing
    /// or `t`, `n` are out of range.
    pub fn get(&self, t: usize, n: usize) -> Option<([f32; 2], f32)> {
        if n >= self.num_points() {
            return None;
        }
        let i = t.checked_mul(self.num_points())?.checked_add(n)?;
        let xy = *self.xy.get(i)?;
        (!xy[0].is_nan()).then(|| (xy, self.confidence.get(i).copied().unwrap_or(0.0)))
    }

    /// Sets point `n` of frame `t`. A non-finite `x` or `y` makes the point missing
    /// (`NaN`, confidence 0); `confidence` is clamped into `[0, 1]` (`NaN` → 0). Panics if
    /// `t` or `n` is out of range (a caller's bug, not user input).
    pub fn set(&mut self, t: usize, n: usize, xy: [f32; 2], confidence: f32) {
        assert!(t < self.num_frames() && n < self.num_points(), "point ({t}, {n}) out of range");
        let i = t * self.num_points() + n;
        if xy[0].is_finite() && xy[1].is_finite() {
            self.xy[i] = xy;
            self.confidence[i] = if confidence.is_nan() { 0.0 } else { confidence.clamp(0.0, 1.0) };
        } else {
            self.xy[i] = [f32::NAN; 2];
            self.confidence[i] = 0.0;
        }
    }

    /// Index of the point `name` of `individual` (`None` for single-animal data, where it
    /// matches any point named `name`).
    pub fn point_index(&self, individual: Option<&str>, name: &str) -> Option<usize> {
        (0..self.num_points()).find(|&n| {
            self.names[n] == name
                && match (individual, &self.individuals) {
                    (None, _) => true,
                    (Some(want), Some(ind)) => ind.get(n).is_some_and(|i| i == want),
                    (Some(_), None) => false,
                }
        })
    }

    /// `individual name` (or `name`) of point `n`, for messages.
    pub fn point_label(&self, n: usize) -> String {
        let name = self.names.get(n).map_or("?", String::as_str);
        match self.individuals.as_ref().and_then(|i| i.get(n)) {
            Some(ind) => format!("{ind} {name}"),
            None => name.to_string(),
        }
    }

    /// Number of missing points over all frames.
    pub fn missing_count(&self) -> usize {
        self.xy.iter().filter(|p| p[0].is_nan()).count()
    }

    /// DeepLabCut's p-cutoff: every present point whose confidence is below `p_cutoff`
    /// becomes missing. Returns how many points it removed. A cutoff of 0 removes nothing;
    /// applying the same cutoff twice removes nothing the second time.
    pub fn apply_p_cutoff(&mut self, p_cutoff: f32) -> usize {
        let mut removed = 0;
        for (p, c) in self.xy.iter_mut().zip(&mut self.confidence) {
            if !p[0].is_nan() && *c < p_cutoff {
                *p = [f32::NAN; 2];
                *c = 0.0;
                removed += 1;
            }
        }
        removed
    }

    /// Checks the guarantees stated on the type: array lengths `T·N`, `individuals` of
    /// length `N`, `(individual, name)` unique and non-empty without line breaks, missing
    /// points `NaN` in both coordinates with confidence 0, present points finite with
    /// confidence in `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Error::invalid("KeypointTracks", msg);
        let (t, n) = (self.num_frames(), self.num_points());
        if self.xy.len() != t * n || self.confidence.len() != t * n {
            return Err(bad(format!("{} positions and {} confidences for {t} frames × {n} points", self.xy.len(), self.confidence.len())));
        }
        if let Some(ind) = &self.individuals
            && ind.len() != n
        {
            return Err(bad(format!("{} individuals for {n} points", ind.len())));
        }
        let bad_text = |s: &str| s.contains(['\n', '\r']);
        for k in 0..n {
            if self.names[k].is_empty() || bad_text(&self.names[k]) || self.individuals.as_ref().is_some_and(|i| bad_text(&i[k])) {
                return Err(bad(format!("point {k}: a name must be non-empty, without line breaks")));
            }
            if (0..k).any(|j| self.point_label(j) == self.point_label(k)) {
                return Err(bad(format!("point {k} (`{}`) appears twice", self.point_label(k))));
            }
        }
        if self.frame_labels.iter().chain(&self.scorer).any(|s| bad_text(s)) {
            return Err(bad("a frame label or the scorer contains a line break".into()));
        }
        for (i, (p, c)) in self.xy.iter().zip(&self.confidence).enumerate() {
            let ok = if p[0].is_nan() || p[1].is_nan() {
                p[0].is_nan() && p[1].is_nan() && *c == 0.0
            } else {
                p[0].is_finite() && p[1].is_finite() && (0.0..=1.0).contains(c)
            };
            if !ok {
                return Err(bad(format!("frame {}, point {}: position {p:?}, confidence {c}", i / n.max(1), i % n.max(1))));
            }
        }
        Ok(())
    }

    /// Reads a DeepLabCut CSV file in any of the layouts in the module doc.
    pub fn read_dlc_csv(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_dlc_csv_str(&text, path)
    }

    /// Parses DeepLabCut CSV `text` (reported as coming from `path`). Header rows `scorer`,
    /// optionally `individuals`, `bodyparts`, `coords`, all of the same width; every data
    /// row of that width. A point is missing when any of its cells is empty or `NaN`;
    /// likelihoods must lie in `[0, 1]`; other values must be finite numbers. Every error
    /// is [`Error::Format`] naming the line and, where one is at fault, the column.
    pub fn from_dlc_csv_str(text: &str, path: &Path) -> Result<Self> {
        let err = |line: usize, col: Option<usize>, msg: String| Error::Format {
            path: path.to_path_buf(),
            location: match col {
                Some(c) => format!("line {line}, column {c}"),
                None => format!("line {line}"),
            },
            msg,
        };
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut rows: Vec<(usize, Vec<String>)> = Vec::new();
        for (i, raw) in text.split('\n').enumerate() {
            let raw = raw.strip_suffix('\r').unwrap_or(raw);
            if !raw.trim().is_empty() {
                rows.push((i + 1, split_csv_line(raw).map_err(|(c, m)| err(i + 1, Some(c), m))?));
            }
        }
        let last_line = rows.last().map_or(1, |r| r.0);
        let header = |k: usize, want: &str, role: &str| -> Result<&(usize, Vec<String>)> {
            match rows.get(k) {
                Some(r) if first_cell_is(r, want) => Ok(r),
                Some(r) => Err(err(
                    r.0,
                    Some(1),
                    format!("expected the `{want}` header row ({role}), found `{}`", r.1.first().map_or("", String::as_str)),
                )),
                None => Err(err(last_line, None, format!("file ends before the `{want}` header row ({role})"))),
            }
        };
        let scorer = header(0, "scorer", "DeepLabCut CSV: scorer, [individuals,] bodyparts, coords")?;
        let multi = rows.get(1).is_some_and(|r| first_cell_is(r, "individuals"));
        let individuals = if multi { Some(&rows[1]) } else { None };
        let k = 1 + multi as usize;
        let bodyparts = header(k, "bodyparts", "the body part of each column")?;
        let coords = header(k + 1, "coords", "x, y or likelihood for each column")?;
        let width = scorer.1.len();
        for r in [Some(scorer), individuals, Some(bodyparts), Some(coords)].into_iter().flatten() {
            if r.1.len() != width {
                return Err(err(r.0, None, format!("{} cells, but the scorer row (line {}) has {width}", r.1.len(), scorer.0)));
            }
        }
        let lead = (1..width)
            .find(|&c| !coords.1[c].is_empty())
            .ok_or_else(|| err(coords.0, None, "no coordinate columns (x, y[, likelihood] per body part)".into()))?;
        let columns = group_columns(&coords.1, &bodyparts.1, individuals.map(|r| &r.1[..]), lead).map_err(|(row, c, m)| {
            let line = match row {
                Row::Coords => coords.0,
                Row::Bodyparts => bodyparts.0,
                Row::Individuals => individuals.map_or(coords.0, |r| r.0),
            };
            err(line, Some(c + 1), m)
        })?;
        let names: Vec<String> = columns.iter().map(|p| bodyparts.1[p.x].clone()).collect();
        let inds: Option<Vec<String>> = individuals.map(|r| columns.iter().map(|p| r.1[p.x].clone()).collect());
        let n = columns.len();
        let mut out = KeypointTracks {
            names,
            individuals: inds,
            frame_labels: Vec::new(),
            fps: None,
            scorer: Some(scorer.1[lead].clone()),
            xy: Vec::new(),
            confidence: Vec::new(),
        };
        for (line, cells) in &rows[k + 2..] {
            if cells.len() != width {
                return Err(err(*line, None, format!("{} cells, but the header rows have {width}", cells.len())));
            }
            let label: Vec<&str> = cells[..lead].iter().map(String::as_str).filter(|s| !s.is_empty()).collect();
            out.frame_labels.push(label.join("/"));
            for (j, p) in columns.iter().enumerate() {
                let value = |c: usize, what: &str| -> Result<f32> {
                    parse_cell(&cells[c]).map_err(|m| err(*line, Some(c + 1), format!("{} {what}: {m}", out.point_label(j))))
                };
                let (x, y) = (value(p.x, "x")?, value(p.x + 1, "y")?);
                let c = match p.likelihood {
                    Some(c) => {
                        let v = value(c, "likelihood")?;
                        if !v.is_nan() && !(0.0..=1.0).contains(&v) {
                            return Err(err(*line, Some(c + 1), format!("{} likelihood {v} is outside [0, 1]", out.point_label(j))));
                        }
                        v
                    }
                    None => 1.0,
                };
                if x.is_nan() || y.is_nan() || c.is_nan() {
                    out.xy.push([f32::NAN; 2]);
                    out.confidence.push(0.0);
                } else {
                    out.xy.push([x, y]);
                    out.confidence.push(c);
                }
            }
        }
        debug_assert_eq!(out.xy.len(), out.num_frames() * n);
        if let Err(Error::Invalid { msg, .. }) = out.validate() {
            return Err(err(coords.0, None, msg));
        }
        Ok(out)
    }

    /// The tracks as a DeepLabCut CSV: the multi-animal layout (4 header rows) when
    /// `individuals` is set, else the single-animal one (3 rows); `coords` chooses the
    /// columns per point. Frame labels are split at `/` into as many leading cells as the
    /// longest label has parts, so labelled-data paths come out as DeepLabCut ≥ 2.2 writes
    /// them. Missing values are empty cells; numbers are written in the shortest form that
    /// reads back to the same `f32`, so [`Self::from_dlc_csv_str`] gives back these tracks
    /// exactly (with confidences 1 after [`DlcCoords::Xy`]). The scorer is `legged-rl` when
    /// unset. Errors if [`Self::validate`] fails or there are no points.
    pub fn to_dlc_csv(&self, coords: DlcCoords) -> Result<String> {
        self.validate()?;
        if self.num_points() == 0 {
            return Err(Error::invalid("KeypointTracks::to_dlc_csv", "a DeepLabCut CSV needs at least one point"));
        }
        let lead = self.frame_labels.iter().map(|l| l.split('/').count()).max().unwrap_or(1);
        let per_point: &[&str] = match coords {
            DlcCoords::XyLikelihood => &["x", "y", "likelihood"],
            DlcCoords::Xy => &["x", "y"],
        };
        let mut s = String::new();
        let mut row = |first: &str, cell: &dyn Fn(usize, usize) -> String| {
            s.push_str(first);
            s.push_str(&",".repeat(lead - 1));
            for n in 0..self.num_points() {
                for k in 0..per_point.len() {
                    s.push(',');
                    s.push_str(&quote(&cell(n, k)));
                }
            }
            s.push('\n');
        };
        let scorer = self.scorer.clone().unwrap_or_else(|| "legged-rl".into());
        row("scorer", &|_, _| scorer.clone());
        if let Some(ind) = &self.individuals {
            row("individuals", &|n, _| ind[n].clone());
        }
        row("bodyparts", &|n, _| self.names[n].clone());
        row("coords", &|_, k| per_point[k].to_string());
        for t in 0..self.num_frames() {
            let parts: Vec<&str> = self.frame_labels[t].split('/').collect();
            for c in 0..lead {
                if c > 0 {
                    s.push(',');
                }
                s.push_str(&quote(parts.get(c).copied().unwrap_or("")));
            }
            for n in 0..self.num_points() {
                let i = t * self.num_points() + n;
                let [x, y] = self.xy[i];
                for k in 0..per_point.len() {
                    s.push(',');
                    if !x.is_nan() {
                        let _ = write!(s, "{}", [x, y, self.confidence[i]][k]);
                    }
                }
            }
            s.push('\n');
        }
        Ok(s)
    }

    /// Writes [`Self::to_dlc_csv`] to `path`.
    pub fn write_dlc_csv(&self, path: &Path, coords: DlcCoords) -> Result<()> {
        std::fs::write(path, self.to_dlc_csv(coords)?).map_err(|e| Error::io(path, e))
    }
}

fn first_cell_is(row: &(usize, Vec<String>), want: &str) -> bool {
    row.1.first().is_some_and(|c| c.eq_ignore_ascii_case(want))
}

/// The columns of one point: `x` at `x`, `y` at `x + 1`, the likelihood if present.
struct PointColumns {
    x: usize,
    likelihood: Option<usize>,
}

/// The header row at fault in a column-grouping error.
enum Row {
    Individuals,
    Bodyparts,
    Coords,
}

/// Groups the data columns (from `lead`) into points: `x, y[, likelihood]` runs with one
/// `(individual, body part)`. Errors carry the row, the column (from 0) and the message.
fn group_columns(
    coords: &[String],
    parts: &[String],
    individuals: Option<&[String]>,
    lead: usize,
) -> std::result::Result<Vec<PointColumns>, (Row, usize, String)> {
    let width = coords.len();
    let coord = |c: usize| coords.get(c).map_or(String::new(), |s| s.to_ascii_lowercase());
    let key = |c: usize| (individuals.and_then(|i| i.get(c)).cloned(), parts.get(c).cloned().unwrap_or_default());
    let name = |c: usize| {
        let (i, p) = key(c);
        i.map_or(p.clone(), |i| format!("{i} {p}"))
    };
    let mut out: Vec<PointColumns> = Vec::new();
    let mut c = lead;
    while c < width {
        match coord(c).as_str() {
            "x" => {}
            "z" => return Err((Row::Coords, c, "3-D triangulation file (coords x, y, z): only 2-D keypoints are read".into())),
            "" => return Err((Row::Coords, c, "empty coordinate name (expected x, y or likelihood)".into())),
            "y" | "likelihood" => return Err((Row::Coords, c, format!("`{}` without an `x` before it", coords[c]))),
            _ => return Err((Row::Coords, c, format!("unknown coordinate `{}` (expected x, y or likelihood)", coords[c]))),
        }
        if parts[c].is_empty() {
            return Err((Row::Bodyparts, c, "empty body-part name".into()));
        }
        if individuals.is_some_and(|i| i[c].is_empty()) {
            return Err((Row::Individuals, c, "empty individual name".into()));
        }
        if coord(c + 1) != "y" {
            return Err((Row::Coords, c + 1, format!("expected `y` after `x` of {}, found `{}`", name(c), coord(c + 1))));
        }
        for d in [c + 1, c + 2] {
            if d == c + 1 || coord(d) == "likelihood" || coord(d) == "z" {
                if individuals.is_some_and(|i| i[d] != i[c]) {
                    return Err((
                        Row::Individuals,
                        d,
                        format!("individual `{}` inside the columns of {}", individuals.map_or("", |i| &i[d]), name(c)),
                    ));
                }
                if parts[d] != parts[c] {
                    return Err((Row::Bodyparts, d, format!("body part `{}` inside the columns of {}", parts[d], name(c))));
                }
            }
        }
        if coord(c + 2) == "z" {
            return Err((Row::Coords, c + 2, "3-D triangulation file (coords x, y, z): only 2-D keypoints are read".into()));
        }
        let likelihood = (coord(c + 2) == "likelihood").then_some(c + 2);
        if out.iter().any(|p| key(p.x) == key(c)) {
            return Err((Row::Bodyparts, c, format!("{} appears twice", name(c))));
        }
        out.push(PointColumns { x: c, likelihood });
        c += if likelihood.is_some() { 3 } else { 2 };
    }
    Ok(out)
}

/// One cell as a value: empty or `NaN` (any case) → `NaN`; otherwise a finite `f32`.
fn parse_cell(cell: &str) -> std::result::Result<f32, String> {
    if cell.is_empty() || cell.eq_ignore_ascii_case("nan") {
        return Ok(f32::NAN);
    }
    match cell.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("value `{cell}` is not a finite f32")),
        Err(_) => Err(format!("expected a number, found `{cell}`")),
    }
}

/// Splits one CSV line into trimmed cells. A cell may be quoted (`"a,b"`, `""` inside quotes
/// is one `"`); a quoted cell cannot span lines. Errors carry the column (from 1).
fn split_csv_line(line: &str) -> std::result::Result<Vec<String>, (usize, String)> {
    let mut cells = Vec::new();
    let mut chars = line.chars().peekable();
    loop {
        let col = cells.len() + 1;
        while chars.peek().is_some_and(|c| *c == ' ' || *c == '\t') {
            chars.next();
        }
        let mut cell = String::new();
        if chars.peek() == Some(&'"') {
            chars.next();
            loop {
                match chars.next() {
                    None => return Err((col, "unterminated quoted cell".into())),
                    Some('"') if chars.peek() == Some(&'"') => {
                        chars.next();
                        cell.push('"');
                    }
                    Some('"') => break,
                    Some(c) => cell.push(c),
                }
            }
            while chars.peek().is_some_and(|c| *c == ' ' || *c == '\t') {
                chars.next();
            }
            match chars.next() {
                None => {
                    cells.push(cell);
                    return Ok(cells);
                }
                Some(',') => cells.push(cell),
                Some(c) => return Err((col, format!("`{c}` after a closing quote (expected a comma)"))),
            }
        } else {
            loop {
                match chars.next() {
                    None => {
                        cells.push(cell.trim().to_string());
                        return Ok(cells);
                    }
                    Some(',') => break,
                    Some(c) => cell.push(c),
                }
            }
            cells.push(cell.trim().to_string());
        }
    }
}

/// `cell` quoted for CSV when it holds a comma, a quote or outer white space.
fn quote(cell: &str) -> String {
    if cell.contains([',', '"']) || cell.trim() != cell { format!("\"{}\"", cell.replace('"', "\"\"")) } else { cell.to_string() }
}
