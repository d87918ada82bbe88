//! Terrain: the ground geometry and an exact height query `height(x, y)` (world frame, m)
//! that sensors and tasks use instead of ray casts.
//!
//! [`Terrain`] is the serializable description (part of [`super::SimConfig`]);
//! [`Terrain::build`] turns it into a [`TerrainMap`], the generated geometry that a
//! [`super::QuadrupedSim`] holds: its colliders, its height query and, for a tile grid, the
//! resolved parameters of every tile ([`Tile`]).
//!
//! # Tile grids
//! [`Terrain::Grid`] lays out `rows × cols` tiles (legged_gym / Isaac Lab style): row `r` is a
//! difficulty level `d = r / (rows − 1)` (`d = 0` when `rows == 1`), column `c` a tile type
//! chosen by cumulative proportion of [`TerrainGrid::tiles`] (legged_gym's rule: column `c`
//! takes the first type whose cumulative normalized proportion exceeds `c / cols + 0.001`).
//! A range `(lo, hi)` of a [`TileKind`] resolves to `lo + d·(hi − lo)`.
//!
//! Placement: tile `(r, c)` occupies `x ∈ [r·tile_length, (r+1)·tile_length)`,
//! `y ∈ [c·tile_width, (c+1)·tile_width)`; the grid's corner is the world origin. With
//! `column = Some(c)` only column `c` (all its rows) is built, plus a flat border of width
//! `border` around the built tiles, so one world can host every difficulty level of a column.
//! Every tile meets its neighbours at height 0 along its edges (except obstacles that touch
//! the edge), the border is at 0, and [`TerrainMap::height`] reads 0 outside the built tiles
//! (also beyond the border, where only a deep safety floor remains).
//!
//! Geometry: stairs, boxes, gaps, obstacles and flat tiles are built from cuboids (exact
//! vertical faces); slopes and rough tiles are one heightfield each (cells of about
//! [`HF_CELL`] m); a half-space safety floor lies 2 m below the lowest surface.
//!
//! # TOML
//! Inside a [`super::SimConfig`] (`[env.sim]` in a training config) a grid reads:
//! ```toml
//! [env.sim.terrain.Grid]
//! rows = 10
//! cols = 4
//! column = 2          # omit to build every column
//! seed = 7
//! tiles = [
//!   { kind = { StairsUp = { riser = [0.05, 0.23], tread = 0.3, platform = 3.0 } }, proportion = 0.5 },
//!   { kind = { Gap = { width = [0.1, 0.8], platform = 3.0 } }, proportion = 0.25 },
//!   { kind = "Flat", proportion = 0.25 },
//! ]
//! ```
//! Omitted grid fields take [`TerrainGrid::default`]'s values.

use crate::error::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::parry::shape::HeightFieldFlags;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

mod parkour;
pub use parkour::{Block, Course, Skill};

/// Target cell size of heightfields and obstacle rasters, m (a tile has `round(extent / HF_CELL)` cells).
pub const HF_CELL: f32 = 0.1;
/// Depth of a gap tile's pit below the ground, m.
pub const GAP_DEPTH: f32 = 1.0;
/// Thickness of ground cuboids below the lowest surface of their tile, m.
const SLAB: f32 = 1.0;
/// The safety floor lies this far below the lowest surface, m.
const FLOOR_DEPTH: f32 = 2.0;
/// Largest tile extent accepted, m.
const MAX_TILE: f32 = 100.0;
/// Largest number of tiles accepted (rows × cols).
const MAX_TILES: usize = 10_000;

/// The ground the robot stands on (a description; [`Terrain::build`] generates it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Terrain {
    /// An infinite plane at height `z`, m (a half-space collider in the simulator).
    Flat {
        /// Ground height, m.
        z: f32,
    },
    /// A grid of tiles: difficulty levels (rows) × tile types (columns).
    Grid(TerrainGrid),
}

impl Default for Terrain {
    fn default() -> Self {
        Terrain::Flat { z: 0.0 }
    }
}

/// A tile grid (see the module documentation for layout and TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TerrainGrid {
    /// Difficulty levels; row `r` has difficulty `r / (rows − 1)` (default 10).
    pub rows: usize,
    /// Columns; their types follow the cumulative proportions of `tiles` (default 6).
    pub cols: usize,
    /// x extent of a tile, m (default 8).
    pub tile_length: f32,
    /// y extent of a tile, m (default 8).
    pub tile_width: f32,
    /// The column types with their proportions (default: slope up, slope down, rough, stairs
    /// up, stairs down, obstacles, equal shares).
    pub tiles: Vec<TileSpec>,
    /// Build only this column (all its rows); `None` builds every column (default).
    pub column: Option<usize>,
    /// Width of the flat border around the built tiles, m (default 5).
    pub border: f32,
    /// Seed of rough and obstacle tiles; tile `(r, c)` draws from its own stream (default 0).
    pub seed: u64,
}

impl Default for TerrainGrid {
    fn default() -> Self {
        let spec = |kind| TileSpec { kind, proportion: 1.0 };
        TerrainGrid {
            rows: 10,
            cols: 6,
            tile_length: 8.0,
            tile_width: 8.0,
            tiles: vec![
                spec(TileKind::Slope { grade: (0.0, 0.4), platform: 2.0, down: false }),
                spec(TileKind::Slope { grade: (0.0, 0.4), platform: 2.0, down: true }),
                spec(TileKind::Rough { noise: (0.01, 0.06), step: 0.01 }),
                spec(TileKind::StairsUp { riser: (0.05, 0.23), tread: 0.3, platform: 3.0 }),
                spec(TileKind::StairsDown { riser: (0.05, 0.23), tread: 0.3, platform: 3.0 }),
                spec(TileKind::Obstacles { height: (0.05, 0.2), count: 20, size: (1.0, 2.0), platform: 3.0 }),
            ],
            column: None,
            border: 5.0,
            seed: 0,
        }
    }
}

/// One column type and its share of the columns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TileSpec {
    /// The tile type.
    pub kind: TileKind,
    /// Relative share of the columns (≥ 0; normalized over all specs; default 1).
    pub proportion: f32,
}

impl Default for TileSpec {
    fn default() -> Self {
        TileSpec { kind: TileKind::Flat, proportion: 1.0 }
    }
}

/// A tile type. Ranges `(lo, hi)` resolve per tile to `lo + d·(hi − lo)` at difficulty `d`
/// unless noted; `platform` is the side of a central flat square, m; `s` below is the
/// Chebyshev distance `max(|dx|, |dy|)` from the tile centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub enum TileKind {
    /// Flat ground at 0.
    #[default]
    Flat,
    /// Pyramid slope (heightfield): height `grade·(h − max(s, platform/2))` for `s < h`
    /// (`h` = half the shorter tile side), 0 at the edges; `down` inverts it (a bowl).
    Slope {
        /// Rise over run.
        grade: (f32, f32),
        /// Side of the flat top (bottom when `down`), m.
        platform: f32,
        /// Inverted pyramid (centre lowest).
        down: bool,
    },
    /// Random heights (heightfield): each vertex uniform in `[0, noise]`, rounded to a
    /// multiple of `step` (when > 0); the edge vertices stay at 0.
    Rough {
        /// Peak-to-valley height, m.
        noise: (f32, f32),
        /// Height quantum, m (0 = continuous).
        step: f32,
    },
    /// Inverted stair pyramid: the centre platform is lowest and rings of width `tread` rise
    /// by `riser` outward up to the ground (0) at the tile's edge.
    StairsUp {
        /// Step height, m.
        riser: (f32, f32),
        /// Step depth, m.
        tread: f32,
        /// Side of the centre platform, m.
        platform: f32,
    },
    /// Stair pyramid: the centre platform is highest and steps go down outward to 0.
    StairsDown {
        /// Step height, m.
        riser: (f32, f32),
        /// Step depth, m.
        tread: f32,
        /// Side of the centre platform, m.
        platform: f32,
    },
    /// One square box of side `size` at the tile centre (box climb).
    Box {
        /// Box height, m.
        height: (f32, f32),
        /// Side, m.
        size: f32,
    },
    /// `count` random rectangles (legged_gym discrete obstacles) with sides uniform in `size`
    /// (a random range, not a difficulty range) snapped to [`HF_CELL`] cells, heights uniform in
    /// `[height/2, height]`; the central platform is kept clear.
    Obstacles {
        /// Largest obstacle height, m.
        height: (f32, f32),
        /// Number of rectangles.
        count: usize,
        /// Range of rectangle sides, m (random per rectangle).
        size: (f32, f32),
        /// Side of the clear central platform, m.
        platform: f32,
    },
    /// A central platform surrounded by a ring pit of width `width` ([`GAP_DEPTH`] deep, with a
    /// floor), then the ground.
    Gap {
        /// Gap width, m.
        width: (f32, f32),
        /// Side of the central platform, m.
        platform: f32,
    },
    /// A beam course along +x through the tile centre line: a start platform from the tile's
    /// low-x edge, a beam, and an end platform to the high-x edge, all with their top at 0.
    /// On tiles of difficulty at least `elevated_from` everything else is a pit `depth` deep
    /// (with a floor), so stepping off is a fall; on easier tiles the ground is flat and the
    /// course is only marked in the tile geometry (the virtual beam of the soft-constraint
    /// phases of beam-walking-rl.md). The tile centre lies on the beam when the beam spans it.
    Beam {
        /// Beam width (y), m.
        width: f32,
        /// Beam length (x), m.
        length: f32,
        /// Start platform length (x), m; the end platform takes the rest of the tile.
        platform_length: f32,
        /// Width (y) of both platforms, m.
        platform_width: f32,
        /// Pit depth below the course top, m.
        depth: f32,
        /// Smallest difficulty with the pit.
        elevated_from: f32,
    },
    /// A parkour course along +x: start platform, one skill's obstacle, goal platform
    /// ([`Course`]; the module `parkour` has the layout). TOML:
    /// `kind = { Parkour = { Jump = { gap = [0.05, 0.5], depth = 1.0 } } }`.
    Parkour(Course),
}

/// A built tile and its resolved parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Tile {
    /// Difficulty level.
    pub row: usize,
    /// Column.
    pub col: usize,
    /// Difficulty in [0, 1].
    pub difficulty: f32,
    /// Tile centre; `z` is the surface height there (spawn point).
    pub origin: Vector,
    /// The resolved geometry.
    pub geometry: TileGeometry,
}

/// A tile's resolved parameters.
#[derive(Clone, Debug, PartialEq)]
pub enum TileGeometry {
    /// Flat at 0.
    Flat,
    /// Pyramid slope; `top` is the platform height (negative when `down`).
    Slope { grade: f32, platform: f32, down: bool, top: f32 },
    /// Random heights in `[0, noise]`.
    Rough { noise: f32, step: f32 },
    /// Stair pyramid with `steps` risers of `riser`; `up`: centre lowest (at `top − steps·riser`,
    /// `top` = 0 = the outer landing); otherwise centre highest (at `top = steps·riser`).
    Stairs { riser: f32, tread: f32, platform: f32, steps: usize, up: bool, top: f32 },
    /// A box of side `size` and height `height` at the centre.
    Box { height: f32, size: f32 },
    /// Obstacles up to `height`; `count` rectangles placed.
    Obstacles { height: f32, count: usize, platform: f32 },
    /// A ring pit of `width` around a platform of side `platform`, `depth` deep.
    Gap { width: f32, platform: f32, depth: f32 },
    /// A beam course along world +x on the line `y = centre_y` (world x, m): the start
    /// platform spans `[start, tip)`, the beam `[tip, end)` (`width` wide), the end platform
    /// `[end, stop)`; platforms are `platform_width` wide. `depth` is 0 on a flat (virtual)
    /// course.
    Beam { centre_y: f32, start: f32, tip: f32, end: f32, stop: f32, width: f32, platform_width: f32, depth: f32 },
    /// A parkour course: its skill, the parameter its difficulty set (height, gap, beam
    /// width or stone gap, m; the line's effective difficulty), the start and goal points
    /// (world x, y, m; surface z) and the pit depth below the ground (0 without a pit).
    Course { skill: Skill, value: f32, start: Vector, goal: Vector, depth: f32 },
}

impl Terrain {
    /// Generates the geometry; a description that cannot be built is an error naming the field.
    pub fn build(&self) -> Result<TerrainMap> {
        match self {
            Terrain::Flat { z } => {
                if !z.is_finite() {
                    return Err(cfg_err("terrain.z", "must be finite"));
                }
                Ok(TerrainMap { desc: self.clone(), grid: None })
            }
            Terrain::Grid(g) => Ok(TerrainMap { desc: self.clone(), grid: Some(GridMap::build(g)?) }),
        }
    }
}

fn cfg_err(field: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Config { field: field.into(), msg: msg.into() }
}

/// Generated terrain: colliders, the exact surface height and tile metadata.
#[derive(Clone, Debug)]
pub struct TerrainMap {
    desc: Terrain,
    grid: Option<GridMap>,
}

impl TerrainMap {
    /// The description this map was built from.
    pub fn description(&self) -> &Terrain {
        &self.desc
    }

    /// Top surface height under world point `(x, y)`, m: exactly the top of the colliders
    /// (a gap reads its pit floor). O(1). Outside the built tiles: 0.
    #[inline]
    pub fn height(&self, x: f32, y: f32) -> f32 {
        match &self.grid {
            None => match self.desc {
                Terrain::Flat { z } => z,
                Terrain::Grid(_) => 0.0,
            },
            Some(g) => g.height(x, y),
        }
    }

    /// Colliders (no parent body: fixed in the world) that realise this terrain. The top
    /// surface of the colliders is the surface that [`TerrainMap::height`] describes.
    pub fn colliders(&self) -> Vec<ColliderBuilder> {
        match (&self.grid, &self.desc) {
            // a half-space: contacts against it are analytic (no polygonal feature maps)
            (None, Terrain::Flat { z }) => {
                vec![ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z)).translation(Vector::new(0.0, 0.0, *z))]
            }
            (Some(g), _) => g.colliders(),
            (None, Terrain::Grid(_)) => Vec::new(),
        }
    }

    /// Rows (difficulty levels) of the grid; 0 for flat ground.
    pub fn rows(&self) -> usize {
        self.grid.as_ref().map_or(0, |g| g.rows)
    }

    /// Columns of the grid (built or not); 0 for flat ground.
    pub fn cols(&self) -> usize {
        self.grid.as_ref().map_or(0, |g| g.cols)
    }

    /// The columns that were built.
    pub fn built_columns(&self) -> std::ops::Range<usize> {
        self.grid.as_ref().map_or(0..0, |g| g.c0..g.c1)
    }

    /// `(row, col)` of the built tile under `(x, y)`, `None` outside the built tiles.
    pub fn tile_at(&self, x: f32, y: f32) -> Option<(usize, usize)> {
        let g = self.grid.as_ref()?;
        g.index_at(x, y).map(|k| (g.tiles[k].tile.row, g.tiles[k].tile.col))
    }

    /// The built tile `(row, col)`.
    pub fn tile(&self, row: usize, col: usize) -> Option<&Tile> {
        let g = self.grid.as_ref()?;
        (row < g.rows && (g.c0..g.c1).contains(&col)).then(|| &g.tiles[row * (g.c1 - g.c0) + col - g.c0].tile)
    }

    /// The tile type of column `col` (built or not).
    pub fn column_kind(&self, col: usize) -> Option<&TileKind> {
        self.grid.as_ref()?.col_kinds.get(col)
    }
}

/// How a tile's height is computed (local coordinates: `dx, dy` from the tile centre,
/// `fx, fy` from its lower corner).
#[derive(Clone, Debug)]
enum Surface {
    Flat,
    Stairs {
        half_platform: f32,
        tread: f32,
        steps: usize,
        riser: f32,
        up: bool,
    },
    Box {
        half: f32,
        height: f32,
    },
    Gap {
        inner: f32,
        outer: f32,
        depth: f32,
    },
    /// A beam course over a pit (local x from the tile centre: beam on `[tip, end]`).
    Beam {
        tip: f32,
        end: f32,
        half_beam: f32,
        half_platform: f32,
        depth: f32,
    },
    /// Vertex heights `h[i + j·(nx+1)]` (x index i, y index j), interpolated on parry's
    /// triangles; a heightfield collider.
    Field {
        nx: usize,
        ny: usize,
        cx: f32,
        cy: f32,
        h: Vec<f32>,
    },
    /// A parkour course: blocks (tile-local) on a base surface.
    Course {
        base: f32,
        blocks: Vec<Block>,
    },
    /// Cell heights `h[i + j·nx]` on top of the ground; cuboids by greedy merging.
    Raster {
        nx: usize,
        ny: usize,
        cx: f32,
        cy: f32,
        h: Vec<f32>,
    },
}

#[derive(Clone, Debug)]
struct BuiltTile {
    tile: Tile,
    surface: Surface,
    /// Lowest surface of the tile (≤ 0).
    lowest: f32,
}

#[derive(Clone, Debug)]
struct GridMap {
    rows: usize,
    cols: usize,
    c0: usize,
    c1: usize,
    length: f32,
    width: f32,
    border: f32,
    col_kinds: Vec<TileKind>,
    /// Row-major over (row, col − c0).
    tiles: Vec<BuiltTile>,
    floor: f32,
}

impl BuiltTile {
    /// Surface height at world `(x, y)` inside this tile.
    #[inline]
    fn height(&self, x: f32, y: f32, length: f32, width: f32) -> f32 {
        let t = self;
        let (ox, oy) = (t.tile.origin.x, t.tile.origin.y);
        match t.surface {
            Surface::Flat => 0.0,
            Surface::Stairs { half_platform, tread, steps, riser, up } => {
                let s = (x - ox).abs().max((y - oy).abs());
                stair_height(stair_ring(s, half_platform, tread, steps), steps, riser, up)
            }
            Surface::Box { half, height } => {
                if (x - ox).abs().max((y - oy).abs()) < half {
                    height
                } else {
                    0.0
                }
            }
            Surface::Gap { inner, outer, depth } => {
                let s = (x - ox).abs().max((y - oy).abs());
                if s >= inner && s < outer { -depth } else { 0.0 }
            }
            Surface::Beam { tip, end, half_beam, half_platform, depth } => {
                let (dx, dy) = ((x - ox), (y - oy).abs());
                let half = if dx >= tip && dx < end { half_beam } else { half_platform };
                if dy < half { 0.0 } else { -depth }
            }
            Surface::Field { nx, ny, cx, cy, ref h } => {
                let fx = (x - (ox - 0.5 * length)) / cx;
                let fy = (y - (oy - 0.5 * width)) / cy;
                let i = (fx.floor().max(0.0) as usize).min(nx - 1);
                let j = (fy.floor().max(0.0) as usize).min(ny - 1);
                let (u, v) = (fx - i as f32, fy - j as f32);
                let w = nx + 1;
                let h00 = h[i + j * w];
                let h10 = h[i + 1 + j * w];
                let h01 = h[i + (j + 1) * w];
                let h11 = h[i + 1 + (j + 1) * w];
                // parry splits a cell along the diagonal from (x0, y1) to (x1, y0)
                if u + v <= 1.0 { h00 + u * (h10 - h00) + v * (h01 - h00) } else { h11 + (1.0 - u) * (h01 - h11) + (1.0 - v) * (h10 - h11) }
            }
            Surface::Course { base, ref blocks } => parkour::course_height(base, blocks, x - ox, y - oy),
            Surface::Raster { nx, ny, cx, cy, ref h } => {
                let fx = (x - (ox - 0.5 * length)) / cx;
                let fy = (y - (oy - 0.5 * width)) / cy;
                let i = (fx.floor().max(0.0) as usize).min(nx - 1);
                let j = (fy.floor().max(0.0) as usize).min(ny - 1);
                h[i + j * nx]
            }
        }
    }
}

fn lerp(r: (f32, f32), d: f32) -> f32 {
    r.0 + d * (r.1 - r.0)
}

fn check_range(field: &str, r: (f32, f32), min: f32) -> Result<()> {
    if !(r.0.is_finite() && r.1.is_finite()) {
        return Err(cfg_err(field, format!("range {r:?} must be finite")));
    }
    if r.0 > r.1 {
        return Err(cfg_err(field, format!("range {r:?} has lo > hi")));
    }
    if r.0 < min {
        return Err(cfg_err(field, format!("range {r:?} must not go below {min}")));
    }
    Ok(())
}

fn check_len(field: &str, v: f32, positive: bool, max: f32) -> Result<()> {
    if !v.is_finite() || v < 0.0 || (positive && v == 0.0) {
        return Err(cfg_err(field, format!("{v} must be finite and {}", if positive { "> 0" } else { "≥ 0" })));
    }
    if v > max {
        return Err(cfg_err(field, format!("{v} does not fit in the tile (at most {max})")));
    }
    Ok(())
}

/// Number of stair steps that fit: rings of `tread` between the platform and the tile's half side.
fn stair_steps(half: f32, tread: f32, platform: f32) -> usize {
    ((half - 0.5 * platform) / tread + 1e-4).floor().max(0.0) as usize
}

fn validate_kind(p: &str, kind: &TileKind, length: f32, width: f32) -> Result<()> {
    let side = length.min(width);
    let half = 0.5 * side;
    match *kind {
        TileKind::Flat => {}
        TileKind::Slope { grade, platform, .. } => {
            check_range(&format!("{p}.grade"), grade, 0.0)?;
            check_len(&format!("{p}.platform"), platform, false, side)?;
        }
        TileKind::Rough { noise, step } => {
            check_range(&format!("{p}.noise"), noise, 0.0)?;
            check_len(&format!("{p}.step"), step, false, f32::MAX)?;
        }
        TileKind::StairsUp { riser, tread, platform } | TileKind::StairsDown { riser, tread, platform } => {
            check_range(&format!("{p}.riser"), riser, 0.0)?;
            if riser.1 > 10.0 {
                return Err(cfg_err(format!("{p}.riser"), "risers above 10 m"));
            }
            check_len(&format!("{p}.tread"), tread, true, half)?;
            check_len(&format!("{p}.platform"), platform, false, side)?;
            if stair_steps(half, tread, platform) == 0 {
                return Err(cfg_err(
                    format!("{p}.tread"),
                    format!("no step fits: platform/2 + tread = {} exceeds half the tile side {half}", 0.5 * platform + tread),
                ));
            }
        }
        TileKind::Box { height, size } => {
            check_range(&format!("{p}.height"), height, 0.0)?;
            check_len(&format!("{p}.size"), size, true, side)?;
        }
        TileKind::Obstacles { height, count, size, platform } => {
            check_range(&format!("{p}.height"), height, 0.0)?;
            if count > 10_000 {
                return Err(cfg_err(format!("{p}.count"), format!("{count} obstacles (at most 10000)")));
            }
            check_range(&format!("{p}.size"), size, 0.0)?;
            if size.0 <= 0.0 || size.1 > side {
                return Err(cfg_err(format!("{p}.size"), format!("sides {size:?} must lie in (0, {side}]")));
            }
            check_len(&format!("{p}.platform"), platform, false, side)?;
        }
        TileKind::Beam { width: bw, length: bl, platform_length, platform_width, depth, elevated_from } => {
            check_len(&format!("{p}.width"), bw, true, width)?;
            check_len(&format!("{p}.platform_width"), platform_width, true, width)?;
            check_len(&format!("{p}.platform_length"), platform_length, true, length)?;
            check_len(&format!("{p}.length"), bl, true, length)?;
            if platform_length + bl >= length {
                return Err(cfg_err(
                    format!("{p}.length"),
                    format!("platform_length + length = {} leaves no end platform in a tile {length} m long", platform_length + bl),
                ));
            }
            check_len(&format!("{p}.depth"), depth, false, 10.0)?;
            if !(elevated_from.is_finite()) {
                return Err(cfg_err(format!("{p}.elevated_from"), "must be finite"));
            }
        }
        TileKind::Parkour(ref course) => course.validate(p, length, width)?,
        TileKind::Gap { width: w, platform } => {
            check_range(&format!("{p}.width"), w, 0.0)?;
            check_len(&format!("{p}.platform"), platform, true, side)?;
            if 0.5 * platform + w.1 > half {
                return Err(cfg_err(
                    format!("{p}.width"),
                    format!("platform/2 + width {} exceeds half the tile side {half}", 0.5 * platform + w.1),
                ));
            }
        }
    }
    Ok(())
}

/// A seed for tile `(r, c)` (splitmix64 over the three numbers).
fn tile_seed(seed: u64, r: usize, c: usize) -> u64 {
    let mut z = seed;
    for v in [r as u64, c as u64] {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15).wrapping_add(v.wrapping_mul(0xD1B5_4A32_D192_ED03));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

fn cells(extent: f32) -> usize {
    ((extent / HF_CELL).round() as usize).max(1)
}

impl GridMap {
    fn build(g: &TerrainGrid) -> Result<Self> {
        if g.rows == 0 {
            return Err(cfg_err("terrain.rows", "must be ≥ 1"));
        }
        if g.cols == 0 {
            return Err(cfg_err("terrain.cols", "must be ≥ 1"));
        }
        if g.rows.saturating_mul(g.cols) > MAX_TILES {
            return Err(cfg_err("terrain.rows", format!("{} × {} tiles (at most {MAX_TILES})", g.rows, g.cols)));
        }
        check_len("terrain.tile_length", g.tile_length, true, MAX_TILE)?;
        check_len("terrain.tile_width", g.tile_width, true, MAX_TILE)?;
        check_len("terrain.border", g.border, false, 1.0e4)?;
        if g.tiles.is_empty() {
            return Err(cfg_err("terrain.tiles", "needs at least one tile type"));
        }
        for (i, t) in g.tiles.iter().enumerate() {
            if !(t.proportion.is_finite() && t.proportion >= 0.0) {
                return Err(cfg_err(format!("terrain.tiles[{i}].proportion"), format!("{} must be finite and ≥ 0", t.proportion)));
            }
            validate_kind(&format!("terrain.tiles[{i}].kind"), &t.kind, g.tile_length, g.tile_width)?;
        }
        let total: f32 = g.tiles.iter().map(|t| t.proportion).sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(cfg_err("terrain.tiles", "proportions must sum to > 0"));
        }
        if let Some(c) = g.column
            && c >= g.cols
        {
            return Err(cfg_err("terrain.column", format!("column {c} is not below cols = {}", g.cols)));
        }
        // legged_gym: column c takes the first type whose cumulative share exceeds c/cols + 0.001
        let last = g.tiles.iter().rposition(|t| t.proportion > 0.0).unwrap_or(0);
        let col_kinds: Vec<TileKind> = (0..g.cols)
            .map(|c| {
                let choice = c as f32 / g.cols as f32 + 0.001;
                let mut cum = 0.0;
                let i = g
                    .tiles
                    .iter()
                    .position(|t| {
                        cum += t.proportion / total;
                        t.proportion > 0.0 && choice < cum
                    })
                    .unwrap_or(last);
                g.tiles[i].kind.clone()
            })
            .collect();
        let (c0, c1) = g.column.map_or((0, g.cols), |c| (c, c + 1));
        let mut tiles = Vec::with_capacity(g.rows * (c1 - c0));
        for r in 0..g.rows {
            let d = if g.rows == 1 { 0.0 } else { r as f32 / (g.rows - 1) as f32 };
            for (c, kind) in col_kinds.iter().enumerate().take(c1).skip(c0) {
                tiles.push(build_tile(g, r, c, d, kind));
            }
        }
        let lowest = tiles.iter().map(|t| t.lowest).fold(0.0f32, f32::min);
        Ok(GridMap {
            rows: g.rows,
            cols: g.cols,
            c0,
            c1,
            length: g.tile_length,
            width: g.tile_width,
            border: g.border,
            col_kinds,
            tiles,
            floor: lowest - FLOOR_DEPTH,
        })
    }

    #[inline]
    fn index_at(&self, x: f32, y: f32) -> Option<usize> {
        let r = (x / self.length).floor();
        let c = (y / self.width).floor();
        if !(r >= 0.0 && r < self.rows as f32 && c >= self.c0 as f32 && c < self.c1 as f32) {
            return None;
        }
        Some(r as usize * (self.c1 - self.c0) + (c as usize - self.c0))
    }

    #[inline]
    fn height(&self, x: f32, y: f32) -> f32 {
        match self.index_at(x, y) {
            Some(k) => self.tiles[k].height(x, y, self.length, self.width),
            None => 0.0,
        }
    }

    fn colliders(&self) -> Vec<ColliderBuilder> {
        let mut out = Vec::new();
        let (l, w) = (self.length, self.width);
        for t in &self.tiles {
            tile_colliders(&mut out, t, l, w);
        }
        // border: two long strips along x (with the corners) and two short ones along y
        let b = self.border;
        let (x0, x1) = (0.0, self.rows as f32 * l);
        let (y0, y1) = (self.c0 as f32 * w, self.c1 as f32 * w);
        block_minmax(&mut out, [x0 - b, y0 - b], [x1 + b, y0], -SLAB, 0.0);
        block_minmax(&mut out, [x0 - b, y1], [x1 + b, y1 + b], -SLAB, 0.0);
        block_minmax(&mut out, [x0 - b, y0], [x0, y1], -SLAB, 0.0);
        block_minmax(&mut out, [x1, y0], [x1 + b, y1], -SLAB, 0.0);
        out.push(ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z)).translation(Vector::new(0.0, 0.0, self.floor)));
        out
    }
}

/// Ring index at Chebyshev distance `s`: 0 = centre platform, `steps` = the outer ground.
#[inline]
fn stair_ring(s: f32, half_platform: f32, tread: f32, steps: usize) -> usize {
    if s < half_platform { 0 } else { (((s - half_platform) / tread).floor() as usize + 1).min(steps) }
}

/// Surface height of ring `k`.
#[inline]
fn stair_height(k: usize, steps: usize, riser: f32, up: bool) -> f32 {
    if up { -((steps - k) as f32) * riser } else { (steps - k) as f32 * riser }
}

fn build_tile(g: &TerrainGrid, r: usize, c: usize, d: f32, kind: &TileKind) -> BuiltTile {
    let (l, w) = (g.tile_length, g.tile_width);
    let half = 0.5 * l.min(w);
    let centre = Vector::new((r as f32 + 0.5) * l, (c as f32 + 0.5) * w, 0.0);
    let mut rng = ChaCha8Rng::seed_from_u64(tile_seed(g.seed, r, c));
    let (geometry, surface, lowest) = match *kind {
        TileKind::Flat => (TileGeometry::Flat, Surface::Flat, 0.0),
        TileKind::Slope { grade, platform, down } => {
            let grade = lerp(grade, d);
            let hp = 0.5 * platform;
            let top = grade * (half - hp).max(0.0) * if down { -1.0 } else { 1.0 };
            let f = |dx: f32, dy: f32| {
                let s = dx.abs().max(dy.abs());
                let z = grade * (half - s.max(hp)).max(0.0);
                if down { -z } else { z }
            };
            let (nx, ny) = (cells(l), cells(w));
            let (cx, cy) = (l / nx as f32, w / ny as f32);
            let mut h = Vec::with_capacity((nx + 1) * (ny + 1));
            for j in 0..=ny {
                for i in 0..=nx {
                    h.push(f(i as f32 * cx - 0.5 * l, j as f32 * cy - 0.5 * w));
                }
            }
            (TileGeometry::Slope { grade, platform, down, top }, Surface::Field { nx, ny, cx, cy, h }, top.min(0.0))
        }
        TileKind::Rough { noise, step } => {
            let noise = lerp(noise, d);
            let (nx, ny) = (cells(l), cells(w));
            let (cx, cy) = (l / nx as f32, w / ny as f32);
            let mut h = Vec::with_capacity((nx + 1) * (ny + 1));
            for j in 0..=ny {
                for i in 0..=nx {
                    let u: f32 = rng.random();
                    let mut z = u * noise;
                    if step > 0.0 {
                        z = ((z / step).round() * step).min(noise);
                    }
                    let edge = i == 0 || j == 0 || i == nx || j == ny;
                    h.push(if edge { 0.0 } else { z });
                }
            }
            (TileGeometry::Rough { noise, step }, Surface::Field { nx, ny, cx, cy, h }, 0.0)
        }
        TileKind::StairsUp { riser, tread, platform } | TileKind::StairsDown { riser, tread, platform } => {
            let up = matches!(kind, TileKind::StairsUp { .. });
            let riser = lerp(riser, d);
            let steps = stair_steps(half, tread, platform);
            let top = if up { 0.0 } else { steps as f32 * riser };
            let lowest = if up { -(steps as f32) * riser } else { 0.0 };
            (
                TileGeometry::Stairs { riser, tread, platform, steps, up, top },
                Surface::Stairs { half_platform: 0.5 * platform, tread, steps, riser, up },
                lowest,
            )
        }
        TileKind::Box { height, size } => {
            let height = lerp(height, d);
            (TileGeometry::Box { height, size }, Surface::Box { half: 0.5 * size, height }, 0.0)
        }
        TileKind::Gap { width, platform } => {
            let width = lerp(width, d);
            let inner = 0.5 * platform;
            (
                TileGeometry::Gap { width, platform, depth: GAP_DEPTH },
                Surface::Gap { inner, outer: inner + width, depth: GAP_DEPTH },
                -GAP_DEPTH,
            )
        }
        TileKind::Beam { width, length, platform_length, platform_width, depth, elevated_from } => {
            let depth = if d >= elevated_from { depth } else { 0.0 };
            let tip = platform_length - 0.5 * l;
            let end = tip + length;
            let geometry = TileGeometry::Beam {
                centre_y: centre.y,
                start: centre.x - 0.5 * l,
                tip: centre.x + tip,
                end: centre.x + end,
                stop: centre.x + 0.5 * l,
                width,
                platform_width,
                depth,
            };
            let surface = Surface::Beam { tip, end, half_beam: 0.5 * width, half_platform: 0.5 * platform_width, depth };
            (geometry, surface, -depth)
        }
        TileKind::Parkour(ref course) => {
            let (base, blocks, value) = course.build(d, l, w, &mut rng);
            let at = |dx: f32| {
                let z = parkour::course_height(base, &blocks, dx, 0.0);
                Vector::new(centre.x + dx, centre.y, z)
            };
            let (start, goal) = (at(-0.5 * l + 1.0), at(0.5 * l - 1.0));
            let geometry = TileGeometry::Course { skill: course.skill(), value, start, goal, depth: -base.min(0.0) };
            (geometry, Surface::Course { base, blocks }, base.min(0.0))
        }
        TileKind::Obstacles { height, count, size, platform } => {
            let height = lerp(height, d);
            let (nx, ny) = (cells(l), cells(w));
            let (cx, cy) = (l / nx as f32, w / ny as f32);
            let mut h = vec![0.0f32; nx * ny];
            for _ in 0..count {
                let sx: f32 = size.0 + (size.1 - size.0) * rng.random::<f32>();
                let sy: f32 = size.0 + (size.1 - size.0) * rng.random::<f32>();
                let z = height * (0.5 + 0.5 * rng.random::<f32>());
                let wx = ((sx / cx).round() as usize).clamp(1, nx);
                let wy = ((sy / cy).round() as usize).clamp(1, ny);
                let i0 = rng.random_range(0..=nx - wx);
                let j0 = rng.random_range(0..=ny - wy);
                for j in j0..j0 + wy {
                    for i in i0..i0 + wx {
                        h[i + j * nx] = h[i + j * nx].max(z);
                    }
                }
            }
            // clear every cell that overlaps the central platform
            let hp = 0.5 * platform;
            for j in 0..ny {
                for i in 0..nx {
                    let (xa, xb) = (i as f32 * cx - 0.5 * l, (i + 1) as f32 * cx - 0.5 * l);
                    let (ya, yb) = (j as f32 * cy - 0.5 * w, (j + 1) as f32 * cy - 0.5 * w);
                    if xb > -hp && xa < hp && yb > -hp && ya < hp {
                        h[i + j * nx] = 0.0;
                    }
                }
            }
            (TileGeometry::Obstacles { height, count, platform }, Surface::Raster { nx, ny, cx, cy, h }, 0.0)
        }
    };
    let mut bt = BuiltTile { tile: Tile { row: r, col: c, difficulty: d, origin: centre, geometry }, surface, lowest };
    bt.tile.origin.z = bt.height(centre.x, centre.y, l, w);
    bt
}

/// A cuboid spanning `[min, max]` in x, y and `[z0, z1]` in z; empty boxes are skipped.
fn block_minmax(out: &mut Vec<ColliderBuilder>, min: [f32; 2], max: [f32; 2], z0: f32, z1: f32) {
    let (hx, hy, hz) = (0.5 * (max[0] - min[0]), 0.5 * (max[1] - min[1]), 0.5 * (z1 - z0));
    if hx > 1e-6 && hy > 1e-6 && hz > 1e-6 {
        out.push(ColliderBuilder::cuboid(hx, hy, hz).translation(Vector::new(
            0.5 * (min[0] + max[0]),
            0.5 * (min[1] + max[1]),
            0.5 * (z0 + z1),
        )));
    }
}

/// A cuboid centred at `(cx, cy)` (half sides `hx`, `hy`) spanning `[z0, z1]`.
fn block(out: &mut Vec<ColliderBuilder>, cx: f32, cy: f32, hx: f32, hy: f32, z0: f32, z1: f32) {
    block_minmax(out, [cx - hx, cy - hy], [cx + hx, cy + hy], z0, z1);
}

/// Four cuboids filling the annulus between the square of half side `inner` and the rectangle
/// of half sides `(ox, oy)`, all centred at `(cx, cy)`.
#[allow(clippy::too_many_arguments)]
fn ring(out: &mut Vec<ColliderBuilder>, cx: f32, cy: f32, inner: f32, ox: f32, oy: f32, z0: f32, z1: f32) {
    block_minmax(out, [cx - ox, cy + inner], [cx + ox, cy + oy], z0, z1);
    block_minmax(out, [cx - ox, cy - oy], [cx + ox, cy - inner], z0, z1);
    block_minmax(out, [cx + inner, cy - inner], [cx + ox, cy + inner], z0, z1);
    block_minmax(out, [cx - ox, cy - inner], [cx - inner, cy + inner], z0, z1);
}

fn tile_colliders(out: &mut Vec<ColliderBuilder>, t: &BuiltTile, l: f32, w: f32) {
    let (cx, cy) = (t.tile.origin.x, t.tile.origin.y);
    let (hx, hy) = (0.5 * l, 0.5 * w);
    let bottom = t.lowest - SLAB;
    match t.surface {
        Surface::Flat => block(out, cx, cy, hx, hy, bottom, 0.0),
        Surface::Stairs { half_platform: hp, tread, steps, riser, up } => {
            if up {
                // centre platform, then rings of 4 cuboids per level; the last ring reaches the edge
                block(out, cx, cy, hp, hp, bottom, stair_height(0, steps, riser, true));
                for k in 1..=steps {
                    let inner = hp + (k - 1) as f32 * tread;
                    let (ox, oy) = if k == steps { (hx, hy) } else { (hp + k as f32 * tread, hp + k as f32 * tread) };
                    ring(out, cx, cy, inner, ox, oy, bottom, stair_height(k, steps, riser, true));
                }
            } else {
                // the ground, then stacked slabs: level j (top j·riser) covers rings 0..steps−j
                block(out, cx, cy, hx, hy, bottom, 0.0);
                for j in 1..=steps {
                    let a = hp + (steps - j) as f32 * tread;
                    block(
                        out,
                        cx,
                        cy,
                        a,
                        a,
                        stair_height(steps - j + 1, steps, riser, false),
                        stair_height(steps - j, steps, riser, false),
                    );
                }
            }
        }
        Surface::Box { half, height } => {
            block(out, cx, cy, hx, hy, bottom, 0.0);
            block(out, cx, cy, half, half, 0.0, height);
        }
        Surface::Gap { inner, outer, depth } => {
            block(out, cx, cy, hx, hy, bottom, -depth);
            block(out, cx, cy, inner, inner, -depth, 0.0);
            ring(out, cx, cy, outer, hx, hy, -depth, 0.0);
        }
        Surface::Beam { tip, end, half_beam, half_platform, depth } => {
            // the pit floor over the whole tile, then the platforms and the beam up to 0
            block(out, cx, cy, hx, hy, bottom, -depth);
            block_minmax(out, [cx - hx, cy - half_platform], [cx + tip, cy + half_platform], -depth, 0.0);
            block_minmax(out, [cx + tip, cy - half_beam], [cx + end, cy + half_beam], -depth, 0.0);
            block_minmax(out, [cx + end, cy - half_platform], [cx + hx, cy + half_platform], -depth, 0.0);
        }
        Surface::Field { nx, ny, h: ref heights, .. } => {
            // parry's heightfield is Y-up with rows along local z and columns along local x; the
            // cyclic rotation local (x, y, z) → world (y, z, x) puts rows along world x, columns
            // along world y and heights along world z
            let data = heights.clone(); // h[i + j·(nx+1)]: column-major with nrows = nx + 1
            let field = Array2::new(nx + 1, ny + 1, data);
            let rot = Rotation::from_axis_angle(Vector::ONE.normalize(), std::f32::consts::TAU / 3.0);
            out.push(
                ColliderBuilder::heightfield_with_flags(field, Vector::new(w, 1.0, l), HeightFieldFlags::FIX_INTERNAL_EDGES)
                    .position(Pose::from_parts(Vector::new(cx, cy, 0.0), rot)),
            );
        }
        Surface::Course { base, ref blocks } => {
            block(out, cx, cy, hx, hy, bottom, base);
            for b in blocks {
                if b.top > base {
                    block_minmax(out, [cx + b.x0, cy + b.y0], [cx + b.x1, cy + b.y1], base, b.top);
                }
            }
        }
        Surface::Raster { nx, ny, cx: sx, cy: sy, ref h } => {
            block(out, cx, cy, hx, hy, bottom, 0.0);
            let (x0, y0) = (cx - hx, cy - hy);
            let mut done = vec![false; nx * ny];
            for j in 0..ny {
                for i in 0..nx {
                    let z = h[i + j * nx];
                    if done[i + j * nx] || z <= 0.0 {
                        continue;
                    }
                    // greedy: extend along x, then along y while the whole run matches
                    let mut i1 = i + 1;
                    while i1 < nx && !done[i1 + j * nx] && h[i1 + j * nx] == z {
                        i1 += 1;
                    }
                    let mut j1 = j + 1;
                    while j1 < ny && (i..i1).all(|a| !done[a + j1 * nx] && h[a + j1 * nx] == z) {
                        j1 += 1;
                    }
                    for b in j..j1 {
                        for a in i..i1 {
                            done[a + b * nx] = true;
                        }
                    }
                    let min = [x0 + i as f32 * sx, y0 + j as f32 * sy];
                    let max = [x0 + i1 as f32 * sx, y0 + j1 as f32 * sy];
                    block_minmax(out, min, max, 0.0, z);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
