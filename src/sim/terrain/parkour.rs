//! Parkour courses: one tile per skill of parkour-multi-expert-distillation.md, each a course
//! along world +x from a start platform over one obstacle to a goal platform, plus the
//! parkour line that chains several obstacles.
//!
//! Layout in tile-local coordinates (`x` from the tile centre along +x, `y` across): the robot
//! starts at `x = −L/2 + 1` (`L` = tile length) on the tile's centre line and its goal is at
//! `x = L/2 − 1`; the obstacle sits in the middle of the tile. Every course is a list of
//! axis-aligned blocks standing on a base surface (the ground at 0, or the floor of a pit
//! `depth` below it): the surface height is the highest block top over the point, else the
//! base. Unlike the other tile kinds a course need not meet its neighbours at height 0 (a
//! climb ends on a raised platform, a climb down starts on one); a robot crosses one tile per
//! episode, so the step between rows is never in its way.
//!
//! Difficulty `d ∈ [0, 1]` (the tile's row) sets each course's parameter by linear
//! interpolation between its `(at d = 0, at d = 1)` pair — note that for beam width and stone
//! size the first value is the larger one.

use super::{cfg_err, lerp};
use crate::error::Result;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The nine skills of the paper's table 4, and two parkour lines (held out of expert training
/// and distillation: the paper's protocol has the first; the second is one more unseen
/// arrangement).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Skill {
    /// Walking over low random blocks.
    Walk,
    /// Climbing up onto a ledge.
    Climb,
    /// Climbing down from a ledge.
    ClimbDown,
    /// Jumping over a gap.
    Jump,
    /// Climbing onto a table-like block and down its far side.
    Tables,
    /// Crossing a pile of random boxes.
    RockPile,
    /// Getting over a thin wall.
    LowWall,
    /// Crossing a narrow beam over a pit.
    Beams,
    /// Crossing stepping stones over a pit.
    SteppingStones,
    /// Several obstacles in a row: wall, gap, table, stones.
    Line,
    /// Another arrangement: rocks, a platform up and down, a narrow beam.
    Line2,
}

impl Skill {
    /// The nine expert skills, in table 4's order.
    pub const EXPERTS: [Skill; 9] = [
        Skill::Walk,
        Skill::Climb,
        Skill::ClimbDown,
        Skill::Jump,
        Skill::Tables,
        Skill::RockPile,
        Skill::LowWall,
        Skill::Beams,
        Skill::SteppingStones,
    ];

    /// The courses held out of expert training and distillation.
    pub const HELD_OUT: [Skill; 2] = [Skill::Line, Skill::Line2];

    /// Snake-case name (file names, metrics, tables).
    pub fn name(self) -> &'static str {
        match self {
            Skill::Walk => "walk",
            Skill::Climb => "climb",
            Skill::ClimbDown => "climb_down",
            Skill::Jump => "jump",
            Skill::Tables => "tables",
            Skill::RockPile => "rock_pile",
            Skill::LowWall => "low_wall",
            Skill::Beams => "beams",
            Skill::SteppingStones => "stepping_stones",
            Skill::Line => "parkour_line",
            Skill::Line2 => "parkour_line_2",
        }
    }

    /// The skill of a snake-case name.
    pub fn from_name(name: &str) -> Option<Skill> {
        Skill::EXPERTS.into_iter().chain(Skill::HELD_OUT).find(|s| s.name() == name)
    }

    /// The course of this skill with the default difficulty ranges.
    pub fn default_course(self) -> Course {
        match self {
            Skill::Walk => Course::Walk { roughness: (0.0, 0.06) },
            Skill::Climb => Course::Climb { height: (0.05, 0.35) },
            Skill::ClimbDown => Course::ClimbDown { height: (0.05, 0.45) },
            Skill::Jump => Course::Jump { gap: (0.05, 0.5), depth: 1.0 },
            Skill::Tables => Course::Tables { height: (0.05, 0.3), length: 1.2 },
            Skill::RockPile => Course::RockPile { height: (0.05, 0.25), count: 40 },
            Skill::LowWall => Course::LowWall { height: (0.05, 0.3), thickness: 0.2 },
            Skill::Beams => Course::Beams { width: (0.6, 0.15), length: 3.0, depth: 1.0 },
            Skill::SteppingStones => Course::SteppingStones { size: (0.8, 0.35), gap: (0.05, 0.25), depth: 1.0 },
            Skill::Line => Course::Line { scale: 1.0 },
            Skill::Line2 => Course::Line2 { scale: 1.0 },
        }
    }
}

/// A parkour course and its difficulty ranges (`(at d = 0, at d = 1)`, m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Course {
    /// Square 0.5 m cells over the middle 4 m with random heights in `[0, roughness]`
    /// (rounded to 1 cm).
    Walk { roughness: (f32, f32) },
    /// Ground, then from `x = 0` a platform `height` high to the tile's end.
    Climb { height: (f32, f32) },
    /// A platform `height` high from the tile's start to `x = 0`, then the ground.
    ClimbDown { height: (f32, f32) },
    /// A pit `gap` long (x) across the tile at its middle, `depth` deep.
    Jump { gap: (f32, f32), depth: f32 },
    /// A block `length` long across the tile at its middle, `height` high.
    Tables { height: (f32, f32), length: f32 },
    /// `count` boxes with sides in [0.2, 0.6] m and heights in `[0.3, 1]·height` over the
    /// middle 4 m (overlaps take the higher top).
    RockPile { height: (f32, f32), count: usize },
    /// A wall `thickness` long across the tile at its middle, `height` high.
    LowWall { height: (f32, f32), thickness: f32 },
    /// A pit over the middle `length` of the tile with a beam `width` wide on the centre line;
    /// the pit is `depth` deep from `d = 0.3` on, shallower below (10 % of it at `d = 0`).
    Beams { width: (f32, f32), length: f32, depth: f32 },
    /// A pit over the middle 4 m filled with square stones of side `size`, `gap` apart, in a
    /// 2.4 m wide band; stone tops jitter by up to ±3 cm·d and their centres by ±gap/4; the
    /// pit deepens like the beams'.
    SteppingStones { size: (f32, f32), gap: (f32, f32), depth: f32 },
    /// A low wall, a gap, a table and stepping stones in a row over the middle of the tile
    /// (which must be at least 12 m long), each at `scale·d` of its skill's default range.
    Line { scale: f32 },
    /// Rocks, a platform to climb up onto and down from, then a narrow beam over a pit, in a
    /// row over the middle of the tile (at least 12 m long), each at `scale·d` of its skill's
    /// default range (the platform at the climb's heights).
    Line2 { scale: f32 },
}

impl Course {
    /// The skill this course trains.
    pub fn skill(&self) -> Skill {
        match self {
            Course::Walk { .. } => Skill::Walk,
            Course::Climb { .. } => Skill::Climb,
            Course::ClimbDown { .. } => Skill::ClimbDown,
            Course::Jump { .. } => Skill::Jump,
            Course::Tables { .. } => Skill::Tables,
            Course::RockPile { .. } => Skill::RockPile,
            Course::LowWall { .. } => Skill::LowWall,
            Course::Beams { .. } => Skill::Beams,
            Course::SteppingStones { .. } => Skill::SteppingStones,
            Course::Line { .. } => Skill::Line,
            Course::Line2 { .. } => Skill::Line2,
        }
    }

    /// Shortest tile length (x) the course fits in, m.
    pub fn min_length(&self) -> f32 {
        match self {
            Course::Line { .. } | Course::Line2 { .. } => 12.0,
            Course::Beams { length, .. } => length + 4.0,
            _ => 6.0,
        }
    }

    /// Checks the parameters against a tile of `length × width` m; errors name the field
    /// under `p` (e.g. `terrain.tiles[2].kind`).
    pub(super) fn validate(&self, p: &str, length: f32, width: f32) -> Result<()> {
        let pair = |field: &str, r: (f32, f32), max: f32| -> Result<()> {
            if !(r.0.is_finite() && r.1.is_finite() && r.0 >= 0.0 && r.1 >= 0.0) {
                return Err(cfg_err(format!("{p}.{field}"), format!("{r:?} must be finite and ≥ 0")));
            }
            if r.0.max(r.1) > max {
                return Err(cfg_err(format!("{p}.{field}"), format!("{r:?} exceeds {max}")));
            }
            Ok(())
        };
        let len = |field: &str, v: f32, max: f32| -> Result<()> {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(cfg_err(format!("{p}.{field}"), format!("{v} must lie in (0, {max}]")));
            }
            Ok(())
        };
        if length < self.min_length() {
            return Err(cfg_err(
                "terrain.tile_length",
                format!("{} needs tiles at least {} m long, got {length}", self.skill().name(), self.min_length()),
            ));
        }
        if width < 1.0 {
            return Err(cfg_err("terrain.tile_width", format!("parkour courses need tiles at least 1 m wide, got {width}")));
        }
        match *self {
            Course::Walk { roughness } => pair("roughness", roughness, 0.5),
            Course::Climb { height } | Course::ClimbDown { height } => pair("height", height, 3.0),
            Course::Jump { gap, depth } => {
                pair("gap", gap, 2.0)?;
                len("depth", depth, 10.0)
            }
            Course::Tables { height, length: l } => {
                pair("height", height, 3.0)?;
                len("length", l, 0.5 * length - 1.0)
            }
            Course::RockPile { height, count } => {
                pair("height", height, 2.0)?;
                if count > 1000 {
                    return Err(cfg_err(format!("{p}.count"), format!("{count} boxes (at most 1000)")));
                }
                Ok(())
            }
            Course::LowWall { height, thickness } => {
                pair("height", height, 3.0)?;
                len("thickness", thickness, 1.0)
            }
            Course::Beams { width: w, length: l, depth } => {
                pair("width", w, width)?;
                if w.0.min(w.1) <= 0.0 {
                    return Err(cfg_err(format!("{p}.width"), format!("{w:?} must be > 0")));
                }
                len("length", l, length - 4.0)?;
                len("depth", depth, 10.0)
            }
            Course::SteppingStones { size, gap, depth } => {
                pair("size", size, 2.0)?;
                pair("gap", gap, 1.0)?;
                if size.0.min(size.1) < 0.1 {
                    return Err(cfg_err(format!("{p}.size"), format!("{size:?}: stones below 0.1 m")));
                }
                len("depth", depth, 10.0)
            }
            Course::Line { scale } | Course::Line2 { scale } => {
                if !(scale.is_finite() && (0.0..=1.0).contains(&scale)) {
                    return Err(cfg_err(format!("{p}.scale"), format!("{scale} must lie in [0, 1]")));
                }
                Ok(())
            }
        }
    }

    /// Builds the course for difficulty `d` on a `length × width` tile: the base height, the
    /// blocks (tile-local) and the course's main parameter (the one its difficulty sets).
    pub(super) fn build(&self, d: f32, length: f32, width: f32, rng: &mut impl Rng) -> (f32, Vec<Block>, f32) {
        let (hl, hw) = (0.5 * length, 0.5 * width);
        let across = |x0: f32, x1: f32, top: f32| Block { x0, x1, y0: -hw, y1: hw, top };
        let mut blocks = Vec::new();
        match *self {
            Course::Walk { roughness } => {
                let r = lerp(roughness, d);
                let cell = 0.5;
                let (nx, ny) = (8, ((width / cell).floor() as usize).max(1));
                let y0 = -0.5 * ny as f32 * cell;
                for i in 0..nx {
                    for j in 0..ny {
                        let top = (rng.random::<f32>() * r * 100.0).round() / 100.0;
                        let (x, y) = (-2.0 + i as f32 * cell, y0 + j as f32 * cell);
                        if top > 0.0 {
                            blocks.push(Block { x0: x, x1: x + cell, y0: y, y1: y + cell, top });
                        }
                    }
                }
                (0.0, blocks, r)
            }
            Course::Climb { height } => {
                let h = lerp(height, d);
                blocks.push(across(0.0, hl, h));
                (0.0, blocks, h)
            }
            Course::ClimbDown { height } => {
                let h = lerp(height, d);
                blocks.push(across(-hl, 0.0, h));
                (0.0, blocks, h)
            }
            Course::Jump { gap, depth } => {
                let g = lerp(gap, d);
                blocks.push(across(-hl, -0.5 * g, 0.0));
                blocks.push(across(0.5 * g, hl, 0.0));
                (-depth, blocks, g)
            }
            Course::Tables { height, length: l } => {
                let h = lerp(height, d);
                blocks.push(across(-0.5 * l, 0.5 * l, h));
                (0.0, blocks, h)
            }
            Course::RockPile { height, count } => {
                let h = lerp(height, d);
                rocks(&mut blocks, count, -2.0, 2.0, (hw - 0.3).max(0.0), h, rng);
                (0.0, blocks, h)
            }
            Course::LowWall { height, thickness } => {
                let h = lerp(height, d);
                blocks.push(across(-0.5 * thickness, 0.5 * thickness, h));
                (0.0, blocks, h)
            }
            Course::Beams { width: w, length: l, depth } => {
                let bw = lerp(w, d);
                blocks.push(across(-hl, -0.5 * l, 0.0));
                blocks.push(Block { x0: -0.5 * l, x1: 0.5 * l, y0: -0.5 * bw, y1: 0.5 * bw, top: 0.0 });
                blocks.push(across(0.5 * l, hl, 0.0));
                (-pit_depth(depth, d), blocks, bw)
            }
            Course::SteppingStones { size, gap, depth } => {
                let (s, g) = (lerp(size, d), lerp(gap, d));
                let (a, b) = stones(&mut blocks, -2.0, 2.0, s, g, d, hw, rng);
                blocks.push(across(-hl, a, 0.0));
                blocks.push(across(b, hl, 0.0));
                (-pit_depth(depth, d), blocks, g)
            }
            Course::Line { scale } => {
                // wall, gap, table, stones, each at its skill's default range
                let e = scale * d;
                let def = |s: Skill| s.default_course();
                let (Course::LowWall { height: wh, thickness }, Course::Jump { gap, .. }, Course::Tables { height: th, .. }) =
                    (def(Skill::LowWall), def(Skill::Jump), def(Skill::Tables))
                else {
                    unreachable!("default courses of the line's skills")
                };
                let Course::SteppingStones { size, gap: sg, .. } = def(Skill::SteppingStones) else { unreachable!() };
                let x = -hl + 2.5; // the obstacles start 2.5 m into the tile
                blocks.push(across(-hl, x + 2.0, 0.0));
                blocks.push(across(x + 0.5, x + 0.5 + thickness, lerp(wh, e)));
                let g = lerp(gap, e);
                let (a, b) = stones(&mut blocks, x + 5.0, x + 8.0, lerp(size, e), lerp(sg, e), e, hw, rng);
                blocks.push(across(x + 2.0 + g, a, 0.0));
                blocks.push(across(x + 3.5, x + 4.7, lerp(th, e)));
                blocks.push(across(b, hl, 0.0));
                (-1.0, blocks, e)
            }
            Course::Line2 { scale } => {
                // rocks, platform, beam, each at its skill's default range
                let e = scale * d;
                let def = |s: Skill| s.default_course();
                let (Course::RockPile { height: rh, .. }, Course::Climb { height: ch }, Course::Beams { width: bw, .. }) =
                    (def(Skill::RockPile), def(Skill::Climb), def(Skill::Beams))
                else {
                    unreachable!("default courses of the line's skills")
                };
                let x = -hl + 2.5; // the obstacles start 2.5 m into the tile
                blocks.push(across(-hl, x + 5.8, 0.0));
                rocks(&mut blocks, 12, x, x + 2.0, (hw - 0.3).clamp(0.0, 1.0), lerp(rh, e), rng);
                blocks.push(across(x + 2.5, x + 5.0, lerp(ch, e)));
                let w = lerp(bw, e);
                blocks.push(Block { x0: x + 5.8, x1: x + 7.8, y0: -0.5 * w, y1: 0.5 * w, top: 0.0 });
                blocks.push(across(x + 7.8, hl, 0.0));
                (-1.0, blocks, e)
            }
        }
    }
}

/// The pit depth of the beams and the stones at difficulty `d`: `depth` from `d = 0.3` on,
/// shallower below (10 % at `d = 0`), so that the easiest rows teach staying on the beam or
/// the stones by a stumble rather than end every misstep — a walk policy's first steps
/// there mostly go off the edge.
fn pit_depth(depth: f32, d: f32) -> f32 {
    depth * (d / 0.3).clamp(0.1, 1.0)
}

/// `count` boxes with sides in [0.2, 0.6) m, centres in `[xa, xb) × [−band, band]` and tops in
/// `[0.3, 1]·h` (the rock pile's, and the second line's rocks).
fn rocks(blocks: &mut Vec<Block>, count: usize, xa: f32, xb: f32, band: f32, h: f32, rng: &mut impl Rng) {
    for _ in 0..count {
        let (sx, sy) = (rng.random_range(0.2..0.6f32), rng.random_range(0.2..0.6f32));
        let (cx, cy) = (rng.random_range(xa..xb), rng.random_range(-band..=band));
        let top = h * rng.random_range(0.3..=1.0f32);
        blocks.push(Block { x0: cx - 0.5 * sx, x1: cx + 0.5 * sx, y0: cy - 0.5 * sy, y1: cy + 0.5 * sy, top });
    }
}

/// Stones of side `s`, `g` apart, centred in `[xa, xb]` × a band of ±1.2 m (or the tile);
/// returns `(a, b)`: where the ground before and after them should end and begin (`g` from
/// the first and last row of stones, before their jitter), so every gap is the stones' own.
#[allow(clippy::too_many_arguments)]
fn stones(blocks: &mut Vec<Block>, xa: f32, xb: f32, s: f32, g: f32, d: f32, hw: f32, rng: &mut impl Rng) -> (f32, f32) {
    let pitch = s + g;
    let band = hw.min(1.2);
    let nx = (((xb - xa) - g) / pitch).floor().max(1.0) as usize;
    // an odd count across, so that a column of stones runs along the centre line the robot
    // walks (an even one put a lengthwise gap under it)
    let ny = ((2.0 * band - g) / pitch).floor().max(1.0) as usize;
    let ny = if ny.is_multiple_of(2) { ny - 1 } else { ny };
    let x0 = xa + 0.5 * ((xb - xa) - nx as f32 * pitch + g);
    let y0 = -0.5 * (ny as f32 * pitch - g);
    for i in 0..nx {
        for j in 0..ny {
            let jx = rng.random_range(-0.25..=0.25f32) * g;
            let jy = rng.random_range(-0.25..=0.25f32) * g;
            let top = rng.random_range(-0.03..=0.03f32) * d;
            let (x, y) = (x0 + i as f32 * pitch + jx, y0 + j as f32 * pitch + jy);
            blocks.push(Block { x0: x, x1: x + s, y0: y, y1: y + s, top });
        }
    }
    (x0 - g, x0 + nx as f32 * pitch)
}

/// An axis-aligned block of a course, tile-local, m: `[x0, x1) × [y0, y1)` from the base
/// surface up to `top`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Block {
    pub x0: f32,
    pub x1: f32,
    pub y0: f32,
    pub y1: f32,
    pub top: f32,
}

impl Block {
    #[inline]
    pub(super) fn contains(&self, x: f32, y: f32) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }
}

/// Surface height of a course at tile-local `(x, y)`: the highest block top over the point,
/// else `base`.
#[inline]
pub(super) fn course_height(base: f32, blocks: &[Block], x: f32, y: f32) -> f32 {
    let mut h = f32::NEG_INFINITY;
    for b in blocks {
        if b.top > h && b.contains(x, y) {
            h = b.top;
        }
    }
    if h.is_finite() { h } else { base }
}
