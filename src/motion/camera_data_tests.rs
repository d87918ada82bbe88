//! Tests of the camera-data readers and writers: depth PNG / `.npy`, intrinsics JSON / TOML,
//! TUM trajectories, with fixtures written here.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::Error;

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("legged_rl_camera_data_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `(location, msg)` of a format error, asserting it names `path`.
fn format_error<T: std::fmt::Debug>(r: Result<T, Error>, path: &Path) -> (String, String) {
    match r {
        Err(Error::Format { path: p, location, msg }) => {
            assert_eq!(p, path);
            (location, msg)
        }
        other => panic!("expected a format error, got {other:?}"),
    }
}

/// A PNG written by the `png` crate directly (not by the code under test).
fn png_image(w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(color);
        enc.set_depth(depth);
        let mut wr = enc.write_header().unwrap();
        wr.write_image_data(raw).unwrap();
        wr.finish().unwrap();
    }
    out
}

fn npy_image<T: npyz::AutoSerialize + Copy>(shape: &[u64], values: &[T]) -> Vec<u8> {
    use npyz::WriterBuilder;
    let mut out = Vec::new();
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut out).begin_nd().unwrap();
    w.extend(values.iter().copied()).unwrap();
    w.finish().unwrap();
    out
}

fn same_depth(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y || (x.is_nan() && y.is_nan()))
}

#[test]
fn depth_png_16_bit_millimetres() {
    let dir = temp_dir("depth_png");
    // 3 × 2, big-endian samples: 0 (none), 1000, 1500 / 65535, 1, 250
    let values: [u16; 6] = [0, 1000, 1500, 65535, 1, 250];
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    let path = dir.join("depth.png");
    std::fs::write(&path, png_image(3, 2, png::ColorType::Grayscale, png::BitDepth::Sixteen, &raw)).unwrap();
    let d = DepthMap::read(&path).unwrap();
    assert_eq!((d.width, d.height), (3, 2));
    assert!(same_depth(&d.data, &[f32::NAN, 1.0, 1.5, 65535.0 / 1000.0, 0.001, 0.25]), "{:?}", d.data);
    assert_eq!(d.at(2, 0), 1.5);
    assert_eq!(d.at(0, 1), 65.535);
    // another scale: the TUM benchmark's 5000 units per metre
    let tum = DepthMap::read_png(&path, 5000.0).unwrap();
    assert_eq!(tum.at(1, 0), 0.2);
    // other colour types and bit depths are refused, naming the header
    for (color, depth, raw) in
        [(png::ColorType::Grayscale, png::BitDepth::Eight, vec![0u8; 6]), (png::ColorType::Rgb, png::BitDepth::Sixteen, vec![0u8; 36])]
    {
        let bytes = png_image(3, 2, color, depth, &raw);
        let (loc, msg) = format_error(DepthMap::from_png_bytes(&bytes, &path, 1000.0), &path);
        assert_eq!(loc, "PNG header");
        assert!(msg.contains("expected a 16-bit grayscale depth image"), "{msg}");
    }
    let (loc, _) = format_error(DepthMap::from_png_bytes(b"\x89PNG\r\n\x1a\nbroken", &path, 1000.0), &path);
    assert_eq!(loc, "PNG");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn depth_npy_float_metres_and_uint16_millimetres() {
    let p = Path::new("depth.npy");
    // float32 [2, 3]: NaN, 0 and ∞ are no depth
    let f32s = [1.25f32, f32::NAN, 0.0, f32::INFINITY, 2.5, 0.001];
    let d = DepthMap::from_npy_bytes(&npy_image(&[2, 3], &f32s), p).unwrap();
    assert_eq!((d.width, d.height), (3, 2));
    assert!(same_depth(&d.data, &[1.25, f32::NAN, f32::NAN, f32::NAN, 2.5, 0.001]), "{:?}", d.data);
    // float64 [1, H, W] and [H, W, 1]
    let d = DepthMap::from_npy_bytes(&npy_image(&[1, 1, 2], &[0.5f64, 3.0]), p).unwrap();
    assert_eq!((d.width, d.height, d.data.clone()), (2, 1, vec![0.5, 3.0]));
    let d = DepthMap::from_npy_bytes(&npy_image(&[2, 1, 1], &[0.5f64, 3.0]), p).unwrap();
    assert_eq!((d.width, d.height), (1, 2));
    // uint16 millimetres
    let d = DepthMap::from_npy_bytes(&npy_image(&[1, 3], &[0u16, 1500, 42]), p).unwrap();
    assert!(same_depth(&d.data, &[f32::NAN, 1.5, 0.042]), "{:?}", d.data);
    // errors name the array, element and shape
    let (loc, msg) = format_error(DepthMap::from_npy_bytes(&npy_image(&[2, 3], &[1f32, 1.0, 1.0, 1.0, 1.0, -0.5]), p), p);
    assert_eq!(loc, "array `depth`");
    assert!(msg.contains("element [1, 2]: negative depth -0.5"), "{msg}");
    let (_, msg) = format_error(DepthMap::from_npy_bytes(&npy_image(&[2, 3, 4], &[1f32; 24]), p), p);
    assert!(msg.contains("shape [2, 3, 4]: expected [H, W]"), "{msg}");
    let (_, msg) = format_error(DepthMap::from_npy_bytes(&npy_image(&[2], &[true, false]), p), p);
    assert!(msg.contains("shape [2]"), "{msg}");
    let (_, msg) = format_error(DepthMap::from_npy_bytes(&npy_image(&[1, 2], &[true, false]), p), p);
    assert!(msg.contains("dtype bool: expected float32, float64 or uint16"), "{msg}");
    let (loc, _) = format_error(DepthMap::read(Path::new("depth.exr")), Path::new("depth.exr"));
    assert_eq!(loc, "file name");
}

#[test]
fn depth_lookup_nearest_and_bilinear() {
    // 2 × 2 plus a column without depth: row 0 = [1, 2, NaN], row 1 = [3, 4, 5]
    let d = DepthMap { width: 3, height: 2, data: vec![1.0, 2.0, f32::NAN, 3.0, 4.0, 5.0] };
    assert_eq!((d.at(1, 1), d.at(0, 0)), (4.0, 1.0));
    assert!(d.at(3, 0).is_nan() && d.at(0, 2).is_nan() && d.at(2, 0).is_nan());
    // nearest: pixel (u, v) covers [u − ½, u + ½) × [v − ½, v + ½)
    assert_eq!(d.nearest(0.49, 0.5), 3.0);
    assert!(d.nearest(1.5, -0.5).is_nan(), "(1.5, −0.5) is in pixel (2, 0), which has no depth");
    assert_eq!(d.nearest(1.49, -0.5), 2.0);
    assert!(d.nearest(-0.51, 0.0).is_nan() && d.nearest(0.0, 1.5).is_nan(), "off the image");
    // bilinear: centre of the 2 × 2 block, along an edge, at pixel centres, at the border
    assert_eq!(d.bilinear(0.5, 0.5), 2.5);
    assert_eq!(d.bilinear(0.25, 0.0), 1.25);
    assert_eq!(d.bilinear(0.0, 0.75), 2.5);
    assert_eq!(d.bilinear(1.0, 0.0), 2.0, "a pixel centre beside a hole keeps its value");
    assert_eq!(d.bilinear(-0.4, -0.3), 1.0, "within half a pixel of the border: the edge pixel");
    assert_eq!(d.bilinear(2.0, 1.2), 5.0);
    assert!(d.bilinear(1.5, 0.5).is_nan(), "a hole with non-zero weight gives no depth");
    assert!(d.bilinear(3.0, 0.0).is_nan() && d.bilinear(0.0, f32::NAN).is_nan());
}

#[test]
fn depth_writers_round_trip() {
    let dir = temp_dir("depth_write");
    let d = DepthMap { width: 4, height: 2, data: vec![0.3333, f32::NAN, 1.0, 70.0, 0.0004, 2.0, 65.535, 0.001] };
    let png = dir.join("d.png");
    d.write_png(&png, DepthMap::MILLIMETRES).unwrap();
    let back = DepthMap::read(&png).unwrap();
    assert_eq!((back.width, back.height), (4, 2));
    // within half a millimetre; 70 m is past the 16-bit range and reads as no depth; a
    // positive depth under half a unit is written as 1 unit
    let want = [0.333, f32::NAN, 1.0, f32::NAN, 0.001, 2.0, 65.535, 0.001];
    assert!(same_depth(&back.data, &want), "{:?}", back.data);
    let npy = dir.join("d.npy");
    d.write_npy(&npy).unwrap();
    let back = DepthMap::read(&npy).unwrap();
    assert_eq!((back.width, back.height), (4, 2));
    // .npy keeps metres exactly; the 0.0 → no depth rule applies only to stored zeros
    assert!(same_depth(&back.data, &d.data), "{:?}", back.data);
    assert!(matches!(DepthMap::new(0, 3).npy_bytes(), Err(Error::Invalid { .. })));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn intrinsics_json_and_toml_read_write_and_errors() {
    let dir = temp_dir("intrinsics");
    let want = Intrinsics { fx: 525.0, fy: 525.5, cx: 319.5, cy: 239.25, width: 640, height: 480 };
    let json = "{\"fx\": 525, \"fy\": 525.5, \"cx\": 319.5, \"cy\": 239.25, \"width\": 640, \"height\": 480}";
    assert_eq!(Intrinsics::from_json_str(json, Path::new("k.json")).unwrap(), want);
    let toml = "# camera\nfx = 525.0\nfy = 525.5\ncx = 319.5\ncy = 239.25\nwidth = 640\nheight = 480\n";
    assert_eq!(Intrinsics::from_toml_str(toml, Path::new("k.toml")).unwrap(), want);
    for name in ["k.json", "k.toml"] {
        let p = dir.join(name);
        let odd = Intrinsics { fx: 600.123_4, cx: -0.1, ..want };
        odd.write(&p).unwrap();
        assert_eq!(Intrinsics::read(&p).unwrap(), odd, "{name}");
    }
    let p = Path::new("k.json");
    let cases = [
        ("{\"fx\": 525, \"fy\": 525, \"cx\": 319.5, \"width\": 640, \"height\": 480}", "field `cy`", "missing (principal point y"),
        (
            "{\"fx\": -1, \"fy\": 525, \"cx\": 1, \"cy\": 1, \"width\": 640, \"height\": 480}",
            "field `fx`",
            "expected a finite number > 0, found -1",
        ),
        ("{\"fx\": 1, \"fy\": 525, \"cx\": 1, \"cy\": 1, \"width\": 640.5, \"height\": 480}", "field `width`", "whole number"),
        ("{\"fx\": 1, \"fy\": 525, \"cx\": 1, \"cy\": \"a\", \"width\": 640, \"height\": 480}", "field `cy`", "finite number"),
        ("{\"fx\": 1, \"fy\": 1, \"cx\": 1, \"cy\": 1, \"width\": 6, \"height\": 0}", "field `height`", "≥ 1"),
        ("{\"fx\": 1, \"fy\": 1, \"cx\": 1, \"cy\": 1, \"width\": 6, \"height\": 4, \"k1\": 0}", "field `k1`", "unknown field"),
        ("{\"fx\": 1,\n \"fy\" 1}", "line 2, column 7", "not valid JSON"),
        ("[1, 2]", "top level", "expected a table"),
    ];
    for (text, want_loc, want_msg) in cases {
        let (loc, msg) = format_error(Intrinsics::from_json_str(text, p), p);
        assert_eq!(loc, want_loc, "{text}");
        assert!(msg.contains(want_msg), "{text}: {msg}");
    }
    let t = Path::new("k.toml");
    let (loc, msg) = format_error(Intrinsics::from_toml_str("fx = 1\nfy = 2\ncx = = 3\n", t), t);
    assert!(loc.starts_with("line 3, column"), "{loc}");
    assert!(msg.contains("not valid TOML"), "{msg}");
    let (loc, _) = format_error(Intrinsics::from_toml_str("fx = 1\nfy = 2\ncx = 3\ncy = 4\nwidth = 5\n", t), t);
    assert_eq!(loc, "field `height`");
    // projection and back
    let q = [0.3f32, -0.2, 2.0];
    let px = want.project(q).unwrap();
    assert_eq!(px, [525.0 * 0.15 + 319.5, 525.5 * -0.1 + 239.25]);
    let back = want.unproject(px, 2.0);
    assert!((0..3).all(|i| (back[i] - q[i]).abs() < 1e-6), "{back:?}");
    assert_eq!(want.project([1.0, 1.0, 0.0]), None);
    std::fs::remove_dir_all(&dir).ok();
}

const TUM: &str = "# ground truth trajectory
# timestamp tx ty tz qx qy qz qw

1.0 0 0 0 0 0 0 1
2.0 2 4 -2 0 0 0.7071067811865476 0.7071067811865476
  3.5   2 4 -2   0 0 0 -2
";

#[test]
fn tum_trajectory_reads_and_interpolates() {
    let t = CameraTrajectory::from_tum_str(TUM, Path::new("traj.txt")).unwrap();
    assert_eq!(t.stamps, [1.0, 2.0, 3.5]);
    assert_eq!(t.poses[0], Pose { translation: [0.0; 3], rotation: [0.0, 0.0, 0.0, 1.0] });
    assert_eq!(t.poses[1].translation, [2.0, 4.0, -2.0]);
    assert_eq!(t.poses[2].rotation, [0.0, 0.0, 0.0, 1.0], "normalized and flipped to w ≥ 0");
    // midpoint of identity → 90° about z: translation halfway, rotation 45° about z
    let m = t.pose_at(1.5, PoseLookup::Interpolate).unwrap();
    assert_eq!(m.translation, [1.0, 2.0, -1.0]);
    let want = [0.0, 0.0, (std::f32::consts::PI / 8.0).sin(), (std::f32::consts::PI / 8.0).cos()];
    assert!((0..4).all(|i| (m.rotation[i] - want[i]).abs() < 1e-6), "{:?} vs {want:?}", m.rotation);
    // a quarter of the way: 22.5° about z, translation a quarter
    let q = t.pose_at(1.25, PoseLookup::Interpolate).unwrap();
    assert_eq!(q.translation, [0.5, 1.0, -0.5]);
    assert!((q.rotation[2] - (std::f32::consts::PI / 16.0).sin()).abs() < 1e-6);
    // at the samples, past the ends
    assert_eq!(t.pose_at(2.0, PoseLookup::Interpolate).unwrap().translation, [2.0, 4.0, -2.0]);
    assert_eq!(t.pose_at(3.5, PoseLookup::Interpolate), Some(t.poses[2]));
    assert_eq!(t.pose_at(0.9, PoseLookup::Interpolate), None);
    assert_eq!(t.pose_at(3.6, PoseLookup::Interpolate), None);
    // nearest: ties go to the earlier sample; any time has one
    assert_eq!(t.pose_at(1.4, PoseLookup::Nearest), Some(t.poses[0]));
    assert_eq!(t.pose_at(1.5, PoseLookup::Nearest), Some(t.poses[0]));
    assert_eq!(t.pose_at(1.6, PoseLookup::Nearest), Some(t.poses[1]));
    assert_eq!(t.pose_at(-100.0, PoseLookup::Nearest), Some(t.poses[0]));
    assert_eq!(t.pose_at(100.0, PoseLookup::Nearest), Some(t.poses[2]));
    assert_eq!(t.pose_at(f64::NAN, PoseLookup::Nearest), None);
    // camera → world: 90° about z maps the camera x axis to the world y axis, plus t
    let p = t.poses[1].transform_point([1.0, 0.0, 0.0]);
    assert!((p[0] - 2.0).abs() < 1e-6 && (p[1] - 5.0).abs() < 1e-6 && (p[2] + 2.0).abs() < 1e-6, "{p:?}");
}

#[test]
fn tum_errors_name_file_line_and_field() {
    let p = Path::new("poses.txt");
    let cases = [
        ("1 0 0 0 0 0 0 1\n# c\n2 0 0 0 0 0 1\n", "line 3", "7 fields, expected 8"),
        ("1.0 0 x 0 0 0 0 1\n", "line 1, field 3 (ty)", "expected a number, found `x`"),
        ("1.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n", "line 2, field 1 (timestamp)", "not after the previous one"),
        ("1.0 0 0 0 0 0 0 0\n", "line 1, fields 5-8 (qx qy qz qw)", "zero quaternion"),
        ("1.0 0 0 1e39 0 0 0 1\n", "line 1, field 4 (tz)", "not a finite number"),
        ("nan 0 0 0 0 0 0 1\n", "line 1, field 1 (timestamp)", "not a finite number"),
        ("# only comments\n\n", "end of file", "no poses"),
    ];
    for (text, want_loc, want_msg) in cases {
        let (loc, msg) = format_error(CameraTrajectory::from_tum_str(text, p), p);
        assert_eq!(loc, want_loc, "{text}");
        assert!(msg.contains(want_msg), "{text}: {msg}");
    }
    let gone = Path::new("/nonexistent/legged_rl/traj.txt");
    assert!(matches!(CameraTrajectory::read_tum(gone), Err(Error::Io { path, .. }) if path == gone));
}

#[test]
fn tum_writer_reader_round_trip() {
    let dir = temp_dir("tum");
    let mut t = CameraTrajectory::from_tum_str(TUM, Path::new("t.txt")).unwrap();
    t.stamps = vec![1305031102.175304, 1305031102.2, 1305031103.0];
    t.poses[2].translation = [0.1, -1e-7, 12345.678];
    let p = dir.join("traj.txt");
    t.write_tum(&p).unwrap();
    let back = CameraTrajectory::read_tum(&p).unwrap();
    assert_eq!(back, t);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn random_input_never_panics_camera_readers() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let p = Path::new("fuzz");
    let mutate = |good: &[u8], k: usize, alphabet: &[u8], rng: &mut ChaCha8Rng| {
        let mut m = good.to_vec();
        for _ in 0..k {
            let i = rng.random_range(0..m.len());
            m[i] = if alphabet.is_empty() { rng.random() } else { alphabet[rng.random_range(0..alphabet.len())] };
        }
        m
    };
    let depth = DepthMap { width: 5, height: 3, data: (0..15).map(|i| if i % 4 == 0 { f32::NAN } else { 0.1 * i as f32 }).collect() };
    let png = depth.png_bytes(DepthMap::MILLIMETRES).unwrap();
    let npy = depth.npy_bytes().unwrap();
    let intr = Intrinsics { fx: 500.0, fy: 501.0, cx: 320.0, cy: 240.0, width: 640, height: 480 };
    let traj = CameraTrajectory::from_tum_str(TUM, p).unwrap().to_tum();
    let (json, toml) = (intr.to_json(), intr.to_toml());
    let text_chars = b"0123456789-.e +#\n{}[],:\"=xyfcwidth";
    let mut counts = [0usize; 2];
    for i in 0..400 {
        let bytes: Vec<u8> = (0..rng.random_range(0..300)).map(|_| rng.random()).collect();
        for good in [&png, &npy] {
            let cut = &good[..rng.random_range(0..=good.len())];
            let m = mutate(good, 1 + i % 4, &[], &mut rng);
            for b in [&bytes[..], cut, &m] {
                for d in [DepthMap::from_png_bytes(b, p, 1000.0), DepthMap::from_npy_bytes(b, p)].into_iter().flatten() {
                    assert_eq!(d.data.len(), d.width * d.height);
                    assert!(d.data.iter().all(|z| z.is_nan() || (z.is_finite() && *z > 0.0)));
                    let _ = d.bilinear(rng.random::<f32>() * 8.0 - 1.0, rng.random::<f32>() * 5.0 - 1.0);
                }
            }
        }
        for (k, good) in [json.as_bytes(), toml.as_bytes(), traj.as_bytes()].into_iter().enumerate() {
            let cut = &good[..rng.random_range(0..=good.len())];
            let m = mutate(good, 1 + i % 3, text_chars, &mut rng);
            for b in [&bytes[..], cut, &m] {
                let s = String::from_utf8_lossy(b);
                match k {
                    0 | 1 => {
                        let r = if k == 0 { Intrinsics::from_json_str(&s, p) } else { Intrinsics::from_toml_str(&s, p) };
                        if let Ok(c) = r {
                            assert!(c.fx > 0.0 && c.fy > 0.0 && c.width >= 1 && c.height >= 1);
                        }
                    }
                    _ => {
                        if let Ok(t) = CameraTrajectory::from_tum_str(&s, p) {
                            counts[1] += 1;
                            assert!(t.stamps.windows(2).all(|w| w[0] < w[1]));
                            let _ = t.pose_at(rng.random::<f64>() * 4.0, PoseLookup::Interpolate);
                        }
                    }
                }
                counts[0] += 1;
            }
        }
    }
    assert!(counts[1] > 50, "mutated trajectories should often stay valid: {counts:?}");
}
