use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::parry::query::Ray;

fn spec(kind: TileKind) -> TileSpec {
    TileSpec { kind, proportion: 1.0 }
}

fn stairs_up() -> TileKind {
    TileKind::StairsUp { riser: (0.05, 0.25), tread: 0.3, platform: 3.0 }
}

/// One column per kind, equal proportions.
fn every_kind() -> Vec<TileKind> {
    vec![
        TileKind::Flat,
        TileKind::Slope { grade: (0.1, 0.4), platform: 2.0, down: false },
        TileKind::Slope { grade: (0.1, 0.4), platform: 2.0, down: true },
        TileKind::Rough { noise: (0.02, 0.1), step: 0.01 },
        stairs_up(),
        TileKind::StairsDown { riser: (0.05, 0.25), tread: 0.3, platform: 3.0 },
        TileKind::Box { height: (0.1, 0.5), size: 2.0 },
        TileKind::Obstacles { height: (0.05, 0.2), count: 20, size: (1.0, 2.0), platform: 3.0 },
        TileKind::Gap { width: (0.1, 0.8), platform: 3.0 },
        beam(),
    ]
}

/// The beam course with its pit from difficulty 0.5 on (rows 1 and 2 of 3).
fn beam() -> TileKind {
    TileKind::Beam { width: 0.1, length: 2.0, platform_length: 2.0, platform_width: 1.5, depth: 0.5, elevated_from: 0.5 }
}

fn grid(kinds: Vec<TileKind>, rows: usize) -> TerrainGrid {
    let cols = kinds.len();
    TerrainGrid { rows, cols, tiles: kinds.into_iter().map(spec).collect(), seed: 11, ..TerrainGrid::default() }
}

fn built(kinds: Vec<TileKind>, rows: usize) -> TerrainMap {
    Terrain::Grid(grid(kinds, rows)).build().unwrap()
}

#[test]
fn flat_height_is_constant() {
    let t = Terrain::Flat { z: 0.1 }.build().unwrap();
    assert_eq!(t.height(3.0, -7.0), 0.1);
    let c = t.colliders();
    assert_eq!(c.len(), 1);
    assert!(c[0].shape.as_halfspace().is_some());
    assert_eq!(t.rows(), 0);
    assert_eq!(t.tile_at(1.0, 1.0), None);
}

#[test]
fn toml_example_parses() {
    let text = r#"
[terrain.Grid]
rows = 10
cols = 4
column = 2
seed = 7
tiles = [
  { kind = { StairsUp = { riser = [0.05, 0.23], tread = 0.3, platform = 3.0 } }, proportion = 0.5 },
  { kind = { Gap = { width = [0.1, 0.8], platform = 3.0 } }, proportion = 0.25 },
  { kind = "Flat", proportion = 0.25 },
]
"#;
    let cfg: crate::sim::SimConfig = toml::from_str(text).unwrap();
    let Terrain::Grid(g) = &cfg.terrain else { panic!("not a grid: {:?}", cfg.terrain) };
    assert_eq!((g.rows, g.cols, g.column, g.seed), (10, 4, Some(2), 7));
    assert_eq!(g.tile_length, 8.0); // default
    assert_eq!(g.tiles[0].kind, TileKind::StairsUp { riser: (0.05, 0.23), tread: 0.3, platform: 3.0 });
    assert_eq!(g.tiles[2].kind, TileKind::Flat);
    let map = cfg.terrain.build().unwrap();
    assert_eq!(map.column_kind(0), Some(&g.tiles[0].kind));
    assert_eq!(map.column_kind(2), Some(&g.tiles[1].kind));
    assert_eq!(map.column_kind(3), Some(&TileKind::Flat));
    assert!(matches!(map.tile(9, 2).unwrap().geometry, TileGeometry::Gap { .. }));
    // a serialized grid reads back
    let back: Terrain = toml::from_str(&toml::to_string(&cfg.terrain).unwrap()).unwrap();
    assert_eq!(back, cfg.terrain);
    // the flat default still reads as before
    let cfg: crate::sim::SimConfig = toml::from_str("[terrain.Flat]\nz = 0.0\n").unwrap();
    assert_eq!(cfg.terrain, Terrain::Flat { z: 0.0 });
}

#[test]
fn difficulty_and_column_types() {
    let g = TerrainGrid {
        rows: 5,
        cols: 4,
        tiles: vec![TileSpec { kind: TileKind::Flat, proportion: 1.0 }, TileSpec { kind: stairs_up(), proportion: 1.0 }],
        ..TerrainGrid::default()
    };
    let m = Terrain::Grid(g).build().unwrap();
    assert_eq!((m.rows(), m.cols()), (5, 4));
    let kinds: Vec<_> = (0..4).map(|c| matches!(m.column_kind(c), Some(TileKind::Flat))).collect();
    assert_eq!(kinds, [true, true, false, false]);
    for r in 0..5 {
        assert_eq!(m.tile(r, 0).unwrap().difficulty, r as f32 / 4.0);
    }
    let one = TerrainGrid { rows: 1, cols: 1, ..TerrainGrid::default() };
    assert_eq!(Terrain::Grid(one).build().unwrap().tile(0, 0).unwrap().difficulty, 0.0);
}

#[test]
fn stairs_have_the_resolved_risers() {
    // 5 rows: row 2 has d = 0.5 → riser 0.05 + 0.5·0.2 = 0.15
    for up in [true, false] {
        let kind = if up { stairs_up() } else { TileKind::StairsDown { riser: (0.05, 0.25), tread: 0.3, platform: 3.0 } };
        let m = built(vec![kind], 5);
        let t = m.tile(2, 0).unwrap();
        let TileGeometry::Stairs { riser, tread, platform, steps, up: u, top } = t.geometry else { panic!() };
        assert!((riser - 0.15).abs() < 1e-6);
        assert_eq!((tread, platform, u), (0.3, 3.0, up));
        assert_eq!(steps, 8); // (4 − 1.5) / 0.3 = 8.3
        let o = t.origin;
        let centre = if up { top - steps as f32 * riser } else { top };
        assert!((o.z - centre).abs() < 1e-6 && (m.height(o.x, o.y) - centre).abs() < 1e-6);
        // walk outward along +x, −y and a diagonal: one riser per tread
        for dir in [(1.0f32, 0.0f32), (0.0, -1.0), (1.0, 1.0)] {
            let mut prev = m.height(o.x, o.y);
            for k in 1..=steps {
                let s = 1.5 + (k as f32 - 0.5) * 0.3; // mid-tread of ring k
                let z = m.height(o.x + dir.0 * s, o.y + dir.1 * s);
                let dz = if up { z - prev } else { prev - z };
                assert!((dz - riser).abs() < 1e-5, "ring {k}: step {dz}");
                prev = z;
            }
            assert!(m.height(o.x + dir.0 * 3.99, o.y + dir.1 * 3.99).abs() < 1e-6, "edge at 0");
        }
        assert_eq!(m.height(o.x + 1.49, o.y), centre);
    }
}

#[test]
fn box_gap_and_obstacle_parameters() {
    let m = built(every_kind(), 3);
    let cols: Vec<_> = (0..m.cols()).collect();
    let col = |f: &dyn Fn(&TileKind) -> bool| *cols.iter().find(|&&c| f(m.column_kind(c).unwrap())).unwrap();
    let cb = col(&|k| matches!(k, TileKind::Box { .. }));
    let cg = col(&|k| matches!(k, TileKind::Gap { .. }));
    let co = col(&|k| matches!(k, TileKind::Obstacles { .. }));
    for r in 0..3 {
        let d = r as f32 / 2.0;
        let t = m.tile(r, cb).unwrap();
        let TileGeometry::Box { height, size } = t.geometry else { panic!() };
        assert!((height - (0.1 + 0.4 * d)).abs() < 1e-6 && size == 2.0);
        assert!((t.origin.z - height).abs() < 1e-6);
        assert_eq!(m.height(t.origin.x + 0.99, t.origin.y - 0.99), height);
        assert_eq!(m.height(t.origin.x + 1.01, t.origin.y), 0.0);

        let t = m.tile(r, cg).unwrap();
        let TileGeometry::Gap { width, platform, depth } = t.geometry else { panic!() };
        assert!((width - (0.1 + 0.7 * d)).abs() < 1e-6 && platform == 3.0 && depth == GAP_DEPTH);
        // measure the pit along −y with 1 mm samples
        let pit = (0..4000).filter(|&i| m.height(t.origin.x, t.origin.y - (i as f32 + 0.5) * 1e-3) < -0.5).count();
        assert!((pit as f32 * 1e-3 - width).abs() < 1.5e-3, "gap {} vs {width}", pit as f32 * 1e-3);
        assert_eq!(m.height(t.origin.x + 1.49, t.origin.y), 0.0);
        assert_eq!(m.height(t.origin.x + 1.5 + 0.5 * width, t.origin.y), -GAP_DEPTH);

        let t = m.tile(r, co).unwrap();
        let TileGeometry::Obstacles { height, count, platform } = t.geometry else { panic!() };
        assert!((height - (0.05 + 0.15 * d)).abs() < 1e-6 && count == 20 && platform == 3.0);
        let (x0, y0) = (t.origin.x - 4.0, t.origin.y - 4.0);
        let mut raised = 0;
        for i in 0..160 {
            for j in 0..160 {
                let (x, y) = (x0 + (i as f32 + 0.5) * 0.05, y0 + (j as f32 + 0.5) * 0.05);
                let z = m.height(x, y);
                if z != 0.0 {
                    raised += 1;
                    assert!(z >= 0.5 * height - 1e-6 && z <= height + 1e-6, "obstacle {z} outside [{}, {height}]", 0.5 * height);
                    assert!((x - t.origin.x).abs().max((y - t.origin.y).abs()) >= 1.5, "platform not clear");
                }
            }
        }
        assert!(raised > 1000, "{raised} raised samples");
    }
}

/// Nearest hit of a ray cast straight down from z = 10 on the built colliders.
fn cast_down(colliders: &[Collider], x: f32, y: f32) -> Option<f32> {
    let ray = Ray::new(Vector::new(x, y, 10.0), -Vector::Z);
    colliders.iter().filter_map(|c| c.shape().cast_ray(c.position(), &ray, 100.0, true)).min_by(f32::total_cmp).map(|t| 10.0 - t)
}

#[test]
fn collider_surface_equals_height_everywhere() {
    let m = built(every_kind(), 3);
    let colliders: Vec<Collider> = m.colliders().into_iter().map(|b| b.build()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (lx, ly) = (3.0 * 8.0, m.cols() as f32 * 8.0);
    let mut per_kind = vec![0usize; m.cols()];
    for _ in 0..20_000 {
        let x = rng.random_range(-4.0..lx + 4.0);
        let y = rng.random_range(-4.0..ly + 4.0);
        let h = m.height(x, y);
        // skip points within 2 mm of a vertical face
        let e = 2e-3;
        if [(e, 0.0), (-e, 0.0), (0.0, e), (0.0, -e)].iter().any(|&(dx, dy)| (m.height(x + dx, y + dy) - h).abs() > 0.01) {
            continue;
        }
        let top = cast_down(&colliders, x, y).expect("a ray down hits the terrain");
        assert!((top - h).abs() < 1e-3, "({x}, {y}) tile {:?}: collider {top} vs height {h}", m.tile_at(x, y));
        if let Some((_, c)) = m.tile_at(x, y) {
            per_kind[c] += 1;
        }
    }
    assert!(per_kind.iter().all(|&n| n > 500), "{per_kind:?}");
    // beyond the border only the safety floor remains, below every surface
    let floor = cast_down(&colliders, -50.0, -50.0).unwrap();
    assert!(floor < -GAP_DEPTH - 1.0);
}

#[test]
fn heightfield_orientation() {
    // the slope is highest at the centre, and rises by grade per metre toward it along x and y
    let m = built(vec![TileKind::Slope { grade: (0.3, 0.3), platform: 2.0, down: false }], 1);
    let t = m.tile(0, 0).unwrap();
    let TileGeometry::Slope { top, .. } = t.geometry else { panic!() };
    assert!((top - 0.9).abs() < 1e-6 && (t.origin.z - 0.9).abs() < 1e-5);
    assert!((m.height(t.origin.x + 2.0, t.origin.y + 0.2) - 0.6).abs() < 1e-5);
    assert!((m.height(t.origin.x - 0.3, t.origin.y - 3.0) - 0.3).abs() < 1e-5);
    // a single-bump rough tile checks the triangle split: one interior vertex raised
    let mut m = built(vec![TileKind::Rough { noise: (0.0, 0.0), step: 0.0 }], 1);
    if let Some(g) = &mut m.grid
        && let Surface::Field { nx, ref mut h, .. } = g.tiles[0].surface
    {
        h[3 + 5 * (nx + 1)] = 1.0; // vertex x = 0.3, y = 0.5
    }
    let colliders: Vec<Collider> = m.colliders().into_iter().map(|b| b.build()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..2000 {
        let (x, y) = (rng.random_range(0.15..0.45), rng.random_range(0.35..0.65));
        let top = cast_down(&colliders, x, y).unwrap();
        assert!((top - m.height(x, y)).abs() < 1e-4, "({x}, {y}): {top} vs {}", m.height(x, y));
    }
    assert!((m.height(0.3, 0.5) - 1.0).abs() < 1e-5);
}

#[test]
fn column_builds_only_that_column() {
    let full = built(every_kind(), 4);
    let mut g = grid(every_kind(), 4);
    g.column = Some(4);
    let one = Terrain::Grid(g).build().unwrap();
    assert_eq!(one.built_columns(), 4..5);
    assert_eq!(one.cols(), every_kind().len());
    for r in 0..4 {
        assert!(one.tile(r, 3).is_none() && one.tile(r, 5).is_none());
        assert_eq!(one.tile(r, 4), full.tile(r, 4));
    }
    assert!(one.tile(4, 4).is_none());
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..5000 {
        let (x, y) = (rng.random_range(0.0..32.0), rng.random_range(0.0..72.0));
        if (32.0..40.0).contains(&y) {
            assert_eq!(one.height(x, y), full.height(x, y));
        } else {
            assert_eq!(one.height(x, y), 0.0);
            assert_eq!(one.tile_at(x, y), None);
        }
    }
    // 4 stairs-up tiles (1 + 4·8 cuboids each), 4 border strips, 1 safety floor
    assert_eq!(one.colliders().len(), 4 * 33 + 5);
}

#[test]
fn tile_at_and_tile_round_trip() {
    let m = built(every_kind(), 3);
    for r in 0..3 {
        for c in 0..m.cols() {
            let t = m.tile(r, c).unwrap();
            assert_eq!((t.row, t.col), (r, c));
            assert_eq!(m.tile_at(t.origin.x, t.origin.y), Some((r, c)));
            assert_eq!(m.tile_at(t.origin.x + 3.99, t.origin.y - 3.99), Some((r, c)));
            assert!((m.height(t.origin.x, t.origin.y) - t.origin.z).abs() < 1e-6);
        }
    }
    assert_eq!(m.tile_at(8.0, 0.0), Some((1, 0))); // tiles are half-open [lo, hi)
    assert_eq!(m.tile_at(-0.01, 1.0), None);
    assert_eq!(m.tile_at(24.0, 1.0), None);
    assert!(m.tile(3, 0).is_none() && m.tile(0, m.cols()).is_none());
}

#[test]
fn generation_is_deterministic() {
    let a = built(every_kind(), 3);
    let b = built(every_kind(), 3);
    let mut g = grid(every_kind(), 3);
    g.seed = 12;
    let c = Terrain::Grid(g).build().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut differ = 0;
    for _ in 0..5000 {
        let (x, y) = (rng.random_range(0.0..24.0), rng.random_range(0.0..72.0));
        assert_eq!(a.height(x, y).to_bits(), b.height(x, y).to_bits());
        differ += (a.height(x, y) != c.height(x, y)) as usize;
    }
    assert!(differ > 100, "another seed changes rough and obstacle tiles ({differ})");
    assert_eq!(format!("{:?}", a.colliders()), format!("{:?}", b.colliders()));
}

#[test]
fn malformed_configs_name_the_field() {
    let base = || grid(every_kind(), 3);
    type Edit = Box<dyn Fn(&mut TerrainGrid)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|g| g.rows = 0), "terrain.rows"),
        (Box::new(|g| g.cols = 0), "terrain.cols"),
        (Box::new(|g| g.tile_length = -1.0), "terrain.tile_length"),
        (Box::new(|g| g.tile_width = f32::NAN), "terrain.tile_width"),
        (Box::new(|g| g.border = f32::INFINITY), "terrain.border"),
        (Box::new(|g| g.column = Some(10)), "terrain.column"),
        (Box::new(|g| g.tiles.clear()), "terrain.tiles"),
        (Box::new(|g| g.tiles.iter_mut().for_each(|t| t.proportion = 0.0)), "terrain.tiles"),
        (Box::new(|g| g.tiles[2].proportion = -1.0), "terrain.tiles[2].proportion"),
        (Box::new(|g| g.tiles[1].kind = TileKind::Slope { grade: (0.4, 0.1), platform: 2.0, down: false }), "terrain.tiles[1].kind.grade"),
        (Box::new(|g| g.tiles[3].kind = TileKind::Rough { noise: (0.0, f32::NAN), step: 0.0 }), "terrain.tiles[3].kind.noise"),
        (
            Box::new(|g| g.tiles[4].kind = TileKind::StairsUp { riser: (-0.1, 0.2), tread: 0.3, platform: 3.0 }),
            "terrain.tiles[4].kind.riser",
        ),
        (
            Box::new(|g| g.tiles[4].kind = TileKind::StairsUp { riser: (0.1, 0.2), tread: 0.0, platform: 3.0 }),
            "terrain.tiles[4].kind.tread",
        ),
        (
            Box::new(|g| g.tiles[5].kind = TileKind::StairsDown { riser: (0.1, 0.2), tread: 0.3, platform: 7.8 }),
            "terrain.tiles[5].kind.tread",
        ),
        (Box::new(|g| g.tiles[6].kind = TileKind::Box { height: (0.1, 0.2), size: 9.0 }), "terrain.tiles[6].kind.size"),
        (
            Box::new(|g| g.tiles[7].kind = TileKind::Obstacles { height: (0.1, 0.2), count: 5, size: (0.0, 1.0), platform: 3.0 }),
            "terrain.tiles[7].kind.size",
        ),
        (Box::new(|g| g.tiles[8].kind = TileKind::Gap { width: (0.1, 3.0), platform: 3.0 }), "terrain.tiles[8].kind.width"),
        (Box::new(|g| g.tiles[8].kind = TileKind::Gap { width: (0.1, 0.5), platform: -3.0 }), "terrain.tiles[8].kind.platform"),
        (
            Box::new(|g| {
                g.tiles[9].kind =
                    TileKind::Beam { width: 0.1, length: 6.0, platform_length: 2.0, platform_width: 1.5, depth: 0.5, elevated_from: 1.0 }
            }),
            "terrain.tiles[9].kind.length",
        ),
        (
            Box::new(|g| {
                g.tiles[9].kind =
                    TileKind::Beam { width: 0.0, length: 2.0, platform_length: 2.0, platform_width: 1.5, depth: 0.5, elevated_from: 1.0 }
            }),
            "terrain.tiles[9].kind.width",
        ),
        (
            Box::new(|g| {
                g.tiles[9].kind =
                    TileKind::Beam { width: 0.1, length: 2.0, platform_length: 2.0, platform_width: 1.5, depth: -0.5, elevated_from: 1.0 }
            }),
            "terrain.tiles[9].kind.depth",
        ),
    ];
    for (i, (edit, field)) in cases.iter().enumerate() {
        let mut g = base();
        edit(&mut g);
        match Terrain::Grid(g).build() {
            Err(Error::Config { field: f, msg }) => assert_eq!(f, *field, "case {i}: {msg}"),
            other => panic!("case {i} ({field}): {:?}", other.map(|_| ())),
        }
    }
    assert!(matches!(Terrain::Flat { z: f32::NAN }.build(), Err(Error::Config { .. })));
}

#[test]
fn collider_counts_and_height_cost() {
    for kind in every_kind() {
        let m = built(vec![kind.clone()], 10);
        let n = m.colliders().len() - 5;
        eprintln!("{kind:?}: {} colliders per tile (10 rows: {n})", n as f32 / 10.0);
    }
    let m = built(every_kind(), 10);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let pts: Vec<(f32, f32)> = (0..100_000).map(|_| (rng.random_range(0.0..80.0), rng.random_range(0.0..72.0))).collect();
    let t0 = std::time::Instant::now();
    let mut s = 0.0;
    for _ in 0..10 {
        for &(x, y) in &pts {
            s += m.height(x, y);
        }
    }
    eprintln!("height(): {:.1} ns per call (checksum {s})", t0.elapsed().as_nanos() as f64 / 1e6);
}

#[test]
fn beam_course_geometry_and_heights() {
    let m = built(vec![beam()], 3);
    // row 0 (difficulty 0) is flat with the course only marked; rows 1 and 2 have the pit
    for (row, depth) in [(0, 0.0), (1, 0.5), (2, 0.5)] {
        let t = m.tile(row, 0).unwrap();
        let TileGeometry::Beam { centre_y, start, tip, end, stop, width, platform_width, depth: d } = t.geometry else { panic!() };
        let x0 = row as f32 * 8.0;
        assert_eq!((centre_y, start, tip, end, stop), (4.0, x0, x0 + 2.0, x0 + 4.0, x0 + 8.0));
        assert_eq!((width, platform_width, d), (0.1, 1.5, depth));
        // start platform, beam, end platform at 0; beside the beam and the platforms the pit
        for (x, y, h) in [
            (x0 + 1.0, 4.7, 0.0),
            (x0 + 3.0, 4.04, 0.0),
            (x0 + 3.0, 3.96, 0.0),
            (x0 + 3.0, 4.06, -depth),
            (x0 + 3.0, 3.0, -depth),
            (x0 + 6.0, 3.3, 0.0),
            (x0 + 6.0, 4.8, -depth),
            (x0 + 1.0, 0.5, -depth),
        ] {
            assert_eq!(m.height(x, y), h, "row {row} ({x}, {y})");
        }
    }
}
