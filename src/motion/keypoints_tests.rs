//! Tests of the keypoint readers and writers: DeepLabCut CSVs (every layout) and point-track
//! arrays (CoTracker / TAPIR layouts, `.npz` and `.npy`), with fixtures written here.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::npy;
use super::point_tracks::from_npy_images;
use super::*;
use crate::Error;

/// A fresh directory under the system temp dir, unique to this test and process.
fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("legged_rl_keypoints_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `(location, msg)` of a format error, asserting it names `path`.
fn format_error(r: Result<KeypointTracks, Error>, path: &Path) -> (String, String) {
    match r {
        Err(Error::Format { path: p, location, msg }) => {
            assert_eq!(p, path);
            (location, msg)
        }
        other => panic!("expected a format error, got {other:?}"),
    }
}

/// Equality with `NaN == NaN` for the positions.
fn assert_same(a: &KeypointTracks, b: &KeypointTracks) {
    assert_eq!(a.names, b.names);
    assert_eq!(a.individuals, b.individuals);
    assert_eq!(a.frame_labels, b.frame_labels);
    assert_eq!(a.fps, b.fps);
    assert_eq!(a.scorer, b.scorer);
    assert_eq!(a.confidence, b.confidence);
    assert_eq!(a.xy.len(), b.xy.len());
    for (i, (p, q)) in a.xy.iter().zip(&b.xy).enumerate() {
        assert!(p == q || (p[0].is_nan() && q[0].is_nan() && p[1].is_nan() && q[1].is_nan()), "point {i}: {p:?} vs {q:?}");
    }
}

const SINGLE: &str = "scorer,DLC_resnet50_demo,DLC_resnet50_demo,DLC_resnet50_demo,DLC_resnet50_demo,DLC_resnet50_demo,DLC_resnet50_demo
bodyparts,head,head,head,tail,tail,tail
coords,x,y,likelihood,x,y,likelihood
0,101.5,200.25,0.99,50,60,0.5
1,102,201,0.98,,,
2,NaN,NaN,NaN,52.5,61.5,0.0
";

const MULTI: &str = "scorer,net,net,net,net,net,net,net,net,net,net,net,net
individuals,mouse1,mouse1,mouse1,mouse1,mouse1,mouse1,mouse2,mouse2,mouse2,mouse2,mouse2,mouse2
bodyparts,snout,snout,snout,tail,tail,tail,snout,snout,snout,tail,tail,tail
coords,x,y,likelihood,x,y,likelihood,x,y,likelihood,x,y,likelihood
0,1,2,0.9,3,4,0.8,5,6,0.7,7,8,0.6
1,11,12,0.95,,,,15,16,0.75,17,18,0.65
";

const LABELLED: &str = "scorer,,,John,John,John,John
bodyparts,,,nose,nose,paw,paw
coords,,,x,y,x,y
labeled-data,video1,img000.png,10.5,20.5,,
labeled-data,video1,img001.png,11,21,30,40
";

#[test]
fn dlc_single_animal_analysis_csv_reads_exact_values() {
    let dir = temp_dir("single");
    let path = dir.join("videoDLC_resnet50.csv");
    std::fs::write(&path, SINGLE).unwrap();
    let k = KeypointTracks::read_dlc_csv(&path).unwrap();
    assert_eq!(k.names, ["head", "tail"]);
    assert_eq!(k.individuals, None);
    assert_eq!(k.scorer.as_deref(), Some("DLC_resnet50_demo"));
    assert_eq!(k.frame_labels, ["0", "1", "2"]);
    assert_eq!((k.num_frames(), k.num_points(), k.fps), (3, 2, None));
    assert_eq!(k.get(0, 0), Some(([101.5, 200.25], 0.99)));
    assert_eq!(k.get(0, 1), Some(([50.0, 60.0], 0.5)));
    assert_eq!(k.get(1, 0), Some(([102.0, 201.0], 0.98)));
    assert_eq!(k.get(1, 1), None, "empty cells are missing");
    assert_eq!(k.get(2, 0), None, "NaN cells are missing");
    assert_eq!(k.get(2, 1), Some(([52.5, 61.5], 0.0)), "likelihood 0 is present");
    assert!(k.xy[3][0].is_nan() && k.xy[3][1].is_nan() && k.confidence[3] == 0.0);
    assert_eq!(k.missing_count(), 2);
    // CRLF line endings and a byte-order mark give the same tracks.
    let crlf = format!("\u{feff}{}", SINGLE.replace('\n', "\r\n"));
    assert_same(&KeypointTracks::from_dlc_csv_str(&crlf, &path).unwrap(), &k);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn dlc_multi_animal_csv_reads_individuals() {
    let k = KeypointTracks::from_dlc_csv_str(MULTI, Path::new("ma.csv")).unwrap();
    assert_eq!(k.names, ["snout", "tail", "snout", "tail"]);
    assert_eq!(k.individuals.as_deref(), Some(&["mouse1", "mouse1", "mouse2", "mouse2"].map(String::from)[..]));
    assert_eq!(k.point_index(Some("mouse2"), "snout"), Some(2));
    assert_eq!(k.point_index(Some("mouse1"), "tail"), Some(1));
    assert_eq!(k.point_index(Some("mouse3"), "tail"), None);
    assert_eq!(k.point_label(3), "mouse2 tail");
    assert_eq!(k.get(0, 3), Some(([7.0, 8.0], 0.6)));
    assert_eq!(k.get(1, 2), Some(([15.0, 16.0], 0.75)));
    assert_eq!(k.get(1, 1), None);
    // multi-animal labelled data: 4 header rows, 3 leading path cells, x and y only
    let text = "scorer,,,me,me,me,me\nindividuals,,,a,a,b,b\nbodyparts,,,nose,nose,nose,nose\ncoords,,,x,y,x,y\n\
                labeled-data,v,img7.png,1.5,2.5,3.5,\n";
    let k = KeypointTracks::from_dlc_csv_str(text, Path::new("CollectedData_me.csv")).unwrap();
    assert_eq!(k.frame_labels, ["labeled-data/v/img7.png"]);
    assert_eq!(k.get(0, 0), Some(([1.5, 2.5], 1.0)));
    assert_eq!(k.get(0, 1), None, "x without y is missing");
    assert_eq!(k.point_index(Some("b"), "nose"), Some(1));
}

#[test]
fn dlc_labelled_data_without_likelihood_and_path_columns() {
    let k = KeypointTracks::from_dlc_csv_str(LABELLED, Path::new("CollectedData_John.csv")).unwrap();
    assert_eq!(k.names, ["nose", "paw"]);
    assert_eq!(k.scorer.as_deref(), Some("John"));
    assert_eq!(k.frame_labels, ["labeled-data/video1/img000.png", "labeled-data/video1/img001.png"]);
    assert_eq!(k.get(0, 0), Some(([10.5, 20.5], 1.0)), "labelled points have confidence 1");
    assert_eq!(k.get(0, 1), None);
    assert_eq!(k.get(1, 1), Some(([30.0, 40.0], 1.0)));
    // the older layout: the whole path in one cell
    let one = "scorer,John,John\nbodyparts,nose,nose\ncoords,x,y\nlabeled-data/video1/img000.png,10.5,20.5\n";
    let k1 = KeypointTracks::from_dlc_csv_str(one, Path::new("c.csv")).unwrap();
    assert_eq!(k1.frame_labels, ["labeled-data/video1/img000.png"]);
    assert_eq!(k1.get(0, 0), Some(([10.5, 20.5], 1.0)));
}

#[test]
fn dlc_3d_triangulation_is_rejected() {
    let text = "scorer,s,s,s\nbodyparts,nose,nose,nose\ncoords,x,y,z\n0,1,2,3\n";
    let (loc, msg) = format_error(KeypointTracks::from_dlc_csv_str(text, Path::new("3d.csv")), Path::new("3d.csv"));
    assert_eq!(loc, "line 3, column 4");
    assert!(msg.contains("3-D triangulation"), "{msg}");
}

#[test]
fn dlc_broken_files_name_line_and_column() {
    let head = "scorer,s,s,s\nbodyparts,head,head,head\ncoords,x,y,likelihood\n";
    let cases: Vec<(String, &str, &str)> = vec![
        (format!("{head}0,1,2,0.5\n1,1.0,abc,0.9\n"), "line 5, column 3", "head y: expected a number, found `abc`"),
        (format!("{head}0,1,2\n"), "line 4", "3 cells, but the header rows have 4"),
        (format!("{head}0,1,2,1.5\n"), "line 4, column 4", "head likelihood 1.5 is outside [0, 1]"),
        (format!("{head}0,inf,2,0.5\n"), "line 4, column 2", "not a finite f32"),
        (format!("{head}0,\"1,2,0.5\n"), "line 4, column 2", "unterminated quoted cell"),
        ("scorer,a,a\ncoords,x,y\n".into(), "line 2, column 1", "`bodyparts`"),
        ("bodyparts,a,a\ncoords,x,y\n".into(), "line 1, column 1", "`scorer`"),
        ("".into(), "line 1", "file ends before the `scorer` header row"),
        ("scorer,s,s\nbodyparts,a,a\n".into(), "line 2", "file ends before the `coords` header row"),
        ("scorer,s,s\nbodyparts,a,a\ncoords,x,w\n".into(), "line 3, column 3", "expected `y` after `x` of a, found `w`"),
        ("scorer,s,s\nbodyparts,a,a\ncoords,y,x\n".into(), "line 3, column 2", "`y` without an `x`"),
        ("scorer,s,s\nbodyparts,a,b\ncoords,x,y\n".into(), "line 2, column 3", "body part `b` inside the columns of a"),
        ("scorer,s,s,s,s\nbodyparts,a,a,a,a\ncoords,x,y,x,y\n".into(), "line 2, column 4", "a appears twice"),
        ("scorer,s,s\nbodyparts,a,a\ncoords,x,y,likelihood\n".into(), "line 3", "4 cells, but the scorer row (line 1) has 3"),
        ("scorer,s\nbodyparts,a\ncoords,\n".into(), "line 3", "no coordinate columns"),
    ];
    let p = Path::new("broken.csv");
    for (text, want_loc, want_msg) in cases {
        let (loc, msg) = format_error(KeypointTracks::from_dlc_csv_str(&text, p), p);
        assert_eq!(loc, want_loc, "{text}");
        assert!(msg.contains(want_msg), "{text}: {msg}");
    }
    // a missing file is an I/O error naming it
    let gone = Path::new("/nonexistent/legged_rl/none.csv");
    assert!(matches!(KeypointTracks::read_dlc_csv(gone), Err(Error::Io { path, .. }) if path == gone));
}

/// Tracks exercising every value kind: awkward floats, missing points, names to quote.
fn sample_tracks(multi: bool) -> KeypointTracks {
    let names: Vec<String> = ["left, paw", "tail\"tip", "nose"].map(String::from).to_vec();
    let mut k = KeypointTracks::new(names, 4);
    for t in 0..4 {
        for n in 0..3 {
            let v = 0.1 + t as f32 * 13.37 + n as f32 / 3.0;
            k.set(t, n, [v, 480.0 - v * 1.7], 0.123_456_79 * (1 + n) as f32);
        }
    }
    k.set(1, 2, [f32::NAN, 0.0], 0.9);
    k.set(3, 0, [f32::NAN; 2], 0.0);
    if multi {
        k.individuals = Some(["a", "a", "b"].map(String::from).to_vec());
    }
    k.scorer = Some("DLC_net".into());
    k
}

#[test]
fn dlc_writer_reader_round_trip_every_layout() {
    let dir = temp_dir("dlc_round_trip");
    for multi in [false, true] {
        let k = sample_tracks(multi);
        k.validate().unwrap();
        let text = k.to_dlc_csv(DlcCoords::XyLikelihood).unwrap();
        assert_eq!(text.lines().filter(|l| !l.starts_with(|c: char| c.is_ascii_digit())).count(), 3 + multi as usize);
        assert!(text.contains("\"left, paw\"") && text.contains("\"tail\"\"tip\""), "{text}");
        let back = KeypointTracks::from_dlc_csv_str(&text, Path::new("rt.csv")).unwrap();
        assert_same(&back, &k);
        // x, y only: positions and missing points survive, confidences become 1
        let p = dir.join(format!("xy_{multi}.csv"));
        k.write_dlc_csv(&p, DlcCoords::Xy).unwrap();
        let xy = KeypointTracks::read_dlc_csv(&p).unwrap();
        let mut want = k.clone();
        for (c, q) in want.confidence.iter_mut().zip(&want.xy) {
            *c = if q[0].is_nan() { 0.0 } else { 1.0 };
        }
        assert_same(&xy, &want);
    }
    // labelled-data paths come out split over leading columns and read back whole
    let mut k = sample_tracks(false);
    k.frame_labels = (0..4).map(|i| format!("labeled-data/vid/img{i:03}.png")).collect();
    let text = k.to_dlc_csv(DlcCoords::Xy).unwrap();
    assert!(text.starts_with("scorer,,,DLC_net,") && text.contains("\nlabeled-data,vid,img002.png,"), "{text}");
    assert_eq!(KeypointTracks::from_dlc_csv_str(&text, Path::new("l.csv")).unwrap().frame_labels, k.frame_labels);
    // an invalid value is refused by the writer
    let mut bad = sample_tracks(false);
    bad.confidence[0] = 2.0;
    assert!(matches!(bad.to_dlc_csv(DlcCoords::XyLikelihood), Err(Error::Invalid { .. })));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn p_cutoff_masks_points_below_the_likelihood() {
    let mut k = KeypointTracks::from_dlc_csv_str(SINGLE, Path::new("s.csv")).unwrap();
    // present confidences: 0.99, 0.5, 0.98, 0.0 (frames 0, 0, 1, 2)
    assert_eq!(k.apply_p_cutoff(0.0), 0);
    assert_eq!(k.apply_p_cutoff(0.5), 1, "only the 0.0 point is below 0.5; 0.5 itself stays");
    assert_eq!(k.get(2, 1), None);
    assert!(k.xy[5][0].is_nan() && k.confidence[5] == 0.0);
    assert_eq!(k.get(0, 1), Some(([50.0, 60.0], 0.5)));
    assert_eq!(k.apply_p_cutoff(0.5), 0, "idempotent");
    assert_eq!(k.apply_p_cutoff(0.985), 2);
    assert_eq!(k.get(0, 0), Some(([101.5, 200.25], 0.99)));
    assert_eq!(k.missing_count(), 5);
    k.validate().unwrap();
}

/// A `.npy` image of any numpy-serializable values, in C or Fortran order (test fixtures).
fn npy_image<T: npyz::AutoSerialize + Copy>(shape: &[u64], values: &[T], order: npyz::Order) -> Vec<u8> {
    use npyz::WriterBuilder;
    let mut out = Vec::new();
    let mut w = npyz::WriteOptions::new().default_dtype().order(order).shape(shape).writer(&mut out).begin_nd().unwrap();
    w.extend(values.iter().copied()).unwrap();
    w.finish().unwrap();
    out
}

/// A version 1.0 `.npy` image of little-endian float32 with `shape` written verbatim.
fn raw_npy(shape: &str, data: &[u8]) -> Vec<u8> {
    let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}\n");
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(data);
    out
}

fn names(n: &[&str]) -> Option<Vec<String>> {
    Some(n.iter().map(|s| s.to_string()).collect())
}

#[test]
fn cotracker_npz_time_first_with_batch_axis_and_bool_visibility() {
    let dir = temp_dir("cotracker");
    // [1, T=3, N=2, 2]: x = 10t + n, y = 100 + 10t + n
    let pos: Vec<f32> =
        (0..3).flat_map(|t| (0..2).flat_map(move |n| [10.0 * t as f32 + n as f32, 100.0 + 10.0 * t as f32 + n as f32])).collect();
    let vis = [true, true, false, true, true, true];
    let npz = npy::npz_bytes(&[
        ("pred_tracks", npy_image(&[1, 3, 2, 2], &pos, npyz::Order::C)),
        ("pred_visibility", npy_image(&[1, 3, 2], &vis, npyz::Order::C)),
    ])
    .unwrap();
    let path = dir.join("tracks.npz");
    std::fs::write(&path, npz).unwrap();
    let meta = TrackMeta { layout: TrackLayout::TimeFirst, names: names(&["nose", "tail"]), fps: Some(30.0) };
    let k = KeypointTracks::read_npz_tracks(&path, &meta).unwrap();
    assert_eq!((k.num_frames(), k.num_points(), k.fps), (3, 2, Some(30.0)));
    assert_eq!(k.names, ["nose", "tail"]);
    assert_eq!(k.frame_labels, ["0", "1", "2"]);
    assert_eq!(k.get(0, 1), Some(([1.0, 101.0], 1.0)));
    assert_eq!(k.get(1, 0), None, "invisible is missing");
    assert_eq!(k.get(2, 1), Some(([21.0, 121.0], 1.0)));
    // without visibility every point is visible; unnamed points are p0, p1
    let bare = npy::npz_bytes(&[("tracks", npy_image(&[3, 2, 2], &pos, npyz::Order::C))]).unwrap();
    let k = KeypointTracks::from_npz_bytes(&bare, &path, &TrackMeta::new(TrackLayout::TimeFirst)).unwrap();
    assert_eq!(k.names, ["p0", "p1"]);
    assert_eq!(k.missing_count(), 0);
    assert_eq!(k.get(1, 0), Some(([10.0, 110.0], 1.0)));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn tapir_point_first_occlusion_logits_and_expected_dist() {
    // [N=2, T=2, 2] float64: x = 1000n + t, y = -t
    let pos: Vec<f64> = (0..2).flat_map(|n| (0..2).flat_map(move |t| [1000.0 * n as f64 + t as f64, -(t as f64)])).collect();
    let l3 = 3f32.ln();
    let l9 = 9f32.ln();
    // point 0: frame 0 σ(ln 3)·σ(ln 9) = 0.75·0.9 = 0.675 (visible); frame 1 0.75·0.5 = 0.375 (missing)
    // point 1: frame 0 σ(−2)·… < 0.5 (missing); frame 1 0.75·0.9 (visible)
    let occ = [-l3, -l3, 2.0, -l3];
    let dist = [-l9, 0.0, -l9, -l9];
    let meta = TrackMeta::new(TrackLayout::PointFirst);
    let p = Path::new("tapir.npz");
    let images = [
        ("tracks", npy_image(&[1, 2, 2, 2], &pos, npyz::Order::C)),
        ("occlusion", npy_image(&[1, 2, 2], &occ, npyz::Order::C)),
        ("expected_dist", npy_image(&[1, 2, 2], &dist, npyz::Order::C)),
    ];
    let k = KeypointTracks::from_npz_bytes(&npy::npz_bytes(&images).unwrap(), p, &meta).unwrap();
    let (xy, c) = k.get(0, 0).unwrap();
    assert_eq!(xy, [0.0, 0.0]);
    assert!((c - 0.675).abs() < 1e-6, "{c}");
    assert_eq!(k.get(1, 0), None);
    assert_eq!(k.get(0, 1), None);
    let (xy, c) = k.get(1, 1).unwrap();
    assert_eq!(xy, [1001.0, -1.0]);
    assert!((c - 0.675).abs() < 1e-6);
    // occlusion alone: p = σ(−occlusion) = 0.75 where occlusion = −ln 3
    let k = KeypointTracks::from_npz_bytes(&npy::npz_bytes(&images[..2]).unwrap(), p, &meta).unwrap();
    assert!((k.get(1, 0).unwrap().1 - 0.75).abs() < 1e-6);
    assert_eq!(k.get(0, 1), None, "σ(−2) = 0.12 is occluded");
    // boolean `occluded` flags (TAP-Vid): visible where false
    let flags =
        npy::npz_bytes(&[images[0].clone(), ("occluded", npy_image(&[2, 2], &[false, true, true, false], npyz::Order::C))]).unwrap();
    let k = KeypointTracks::from_npz_bytes(&flags, p, &meta).unwrap();
    assert_eq!((k.get(0, 0).map(|g| g.1), k.get(1, 0), k.get(0, 1), k.get(1, 1).map(|g| g.1)), (Some(1.0), None, None, Some(1.0)));
}

#[test]
fn npy_files_are_named_by_stem_and_fortran_order_is_transposed() {
    let dir = temp_dir("npy_files");
    // [N=2, T=3, 2] positions stored in Fortran order (first axis fastest: element
    // [p, f, k] at p + N·(f + T·k)); element [p, f, k] = 100p + 10f + k
    let (n, t) = (2usize, 3usize);
    let mut fortran = vec![0f32; 12];
    for k in 0..2 {
        for f in 0..t {
            for p in 0..n {
                fortran[p + n * (f + t * k)] = (100 * p + 10 * f + k) as f32;
            }
        }
    }
    let tracks = dir.join("tracks.npy");
    std::fs::write(&tracks, npy_image(&[2, 3, 2], &fortran, npyz::Order::Fortran)).unwrap();
    // float visibility probabilities [N, T, 1]
    let vis = dir.join("visibles.npy");
    std::fs::write(&vis, npy_image(&[2, 3, 1], &[0.9f32, 0.2, 0.6, 1.0, 0.5, 0.51], npyz::Order::C)).unwrap();
    let meta = TrackMeta { layout: TrackLayout::PointFirst, names: names(&["a", "b"]), fps: None };
    let k = KeypointTracks::read_npy_tracks(&[&tracks, &vis], &meta).unwrap();
    assert_eq!(k.get(0, 0), Some(([0.0, 1.0], 0.9)));
    assert_eq!(k.get(1, 0), None, "0.2 is not visible");
    assert_eq!(k.get(2, 0), Some(([20.0, 21.0], 0.6)));
    assert_eq!(k.get(0, 1), Some(([100.0, 101.0], 1.0)));
    assert_eq!(k.get(1, 1), None, "0.5 is not above 0.5");
    assert_eq!(k.get(2, 1), Some(([120.0, 121.0], 0.51)));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn track_writers_round_trip_through_npz_npy_and_sidecar() {
    let dir = temp_dir("track_writers");
    let mut k = sample_tracks(false);
    k.scorer = None;
    k.fps = Some(29.97);
    // confidences 0.52…0.77, and one at 0.3 that TAPIR's threshold drops
    for (c, q) in k.confidence.iter_mut().zip(&k.xy) {
        if !q[0].is_nan() {
            *c += 0.4;
        }
    }
    k.confidence[1] = 0.3;
    // CoTracker: positions and missing points exact, confidences 1
    let path = dir.join("cotracker.npz");
    k.write_npz_tracks(&path, TrackStyle::CoTracker).unwrap();
    let meta = k.track_meta(TrackStyle::CoTracker);
    meta.write_sidecar(&path).unwrap();
    assert_eq!(TrackMeta::sidecar_path(&path), dir.join("cotracker.npz.json"));
    let read_meta = TrackMeta::read_sidecar(&path).unwrap();
    assert_eq!(read_meta, meta);
    let back = KeypointTracks::read_npz_tracks(&path, &read_meta).unwrap();
    let mut want = k.clone();
    for (c, q) in want.confidence.iter_mut().zip(&want.xy) {
        *c = if q[0].is_nan() { 0.0 } else { 1.0 };
    }
    assert_same(&back, &want);
    // TAPIR: confidences within 1e-6; the one at 0.123 (≤ 0.5) reads back missing
    let files = k.write_npy_tracks(&dir, TrackStyle::Tapir).unwrap();
    assert_eq!(files, ["tracks", "occlusion", "expected_dist"].map(|s| dir.join(format!("{s}.npy"))));
    let refs: Vec<&Path> = files.iter().map(PathBuf::as_path).collect();
    let back = KeypointTracks::read_npy_tracks(&refs, &k.track_meta(TrackStyle::Tapir)).unwrap();
    assert_eq!(back.missing_count(), k.missing_count() + 1, "only the 0.3 point is lost");
    for t in 0..k.num_frames() {
        for n in 0..k.num_points() {
            match (k.get(t, n), back.get(t, n)) {
                (Some((p, c)), Some((q, d))) => {
                    assert!(c > 0.5 && p == q && (c - d).abs() < 1e-6, "({t}, {n}): {c} vs {d}");
                }
                (Some((_, c)), None) => assert!(c <= 0.5, "({t}, {n}) lost at confidence {c}"),
                (None, None) => {}
                (None, Some(_)) => panic!("({t}, {n}) appeared"),
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn track_array_errors_name_the_array_and_shape() {
    let p = Path::new("bad.npz");
    let tm = TrackMeta::new(TrackLayout::TimeFirst);
    let pos = |shape: &[u64]| npy_image(shape, &vec![1f32; shape.iter().product::<u64>() as usize], npyz::Order::C);
    let err = |images: Vec<(&str, Vec<u8>)>, meta: &TrackMeta| {
        let refs: Vec<(&str, &[u8])> = images.iter().map(|(n, b)| (*n, &b[..])).collect();
        format_error(from_npy_images(&refs, p, meta), p)
    };
    // (arrays, metadata, expected location, expected message part)
    type Case<'a> = (Vec<(&'a str, Vec<u8>)>, TrackMeta, &'a str, &'a str);
    let cases: Vec<Case> = vec![
        (vec![("tracks", pos(&[3, 2, 3]))], tm.clone(), "array `tracks`", "shape [3, 2, 3]: expected [T, N, 2]"),
        (vec![("tracks", pos(&[2, 3, 2, 2]))], tm.clone(), "array `tracks`", "a batch of 2 videos"),
        (
            vec![("pred_tracks", pos(&[3, 2, 2])), ("pred_visibility", npy_image(&[2, 3], &[true; 6], npyz::Order::C))],
            tm.clone(),
            "array `pred_visibility`",
            "shape [2, 3] does not match",
        ),
        (vec![("points", pos(&[3, 2, 2]))], tm.clone(), "arrays", "no position array `tracks` or `pred_tracks` (found: points)"),
        (vec![("tracks", npy_image(&[3, 2, 2], &[true; 12], npyz::Order::C))], tm.clone(), "array `tracks`", "dtype bool"),
        (vec![("tracks", npy_image(&[3, 2, 2], &[1i64; 12], npyz::Order::C))], tm.clone(), "array `tracks`", "dtype <i8: expected float32"),
        (
            vec![("tracks", pos(&[3, 2, 2])), ("visibility", npy_image(&[3, 2], &[0.5f32, 0.5, 0.5, 1.5, 0.5, 0.5], npyz::Order::C))],
            tm.clone(),
            "array `visibility`",
            "element [1, 1]: probability 1.5 outside [0, 1]",
        ),
        (
            vec![("tracks", pos(&[3, 2, 2])), ("expected_dist", npy_image(&[3, 2], &[0f32; 6], npyz::Order::C))],
            tm.clone(),
            "array `expected_dist`",
            "without an `occlusion`",
        ),
        (
            vec![("tracks", pos(&[3, 2, 2])), ("occlusion", npy_image(&[3, 2], &[0f32, 0.0, f32::NAN, 0.0, 0.0, 0.0], npyz::Order::C))],
            tm.clone(),
            "array `occlusion`",
            "element [1, 0]: NaN",
        ),
        (
            vec![("tracks", pos(&[3, 2, 2]))],
            TrackMeta { names: names(&["a"]), ..tm.clone() },
            "names (TrackMeta or sidecar)",
            "1 names for 2 points",
        ),
        (
            vec![("tracks", npy_image(&[1, 1, 2], &[f32::INFINITY, 0.0], npyz::Order::C))],
            tm.clone(),
            "array `tracks`",
            "element [0, 0]: position (inf, 0) is not finite",
        ),
        (vec![("tracks", b"\x93NUMPY\x01\x00\x10\x00{'descr'".to_vec())], tm.clone(), "array `tracks`", "runs past the end"),
        (vec![("tracks", b"PK not npy".to_vec())], tm.clone(), "array `tracks`", "magic"),
        // headers that would make npyz overflow, nest deeply or read past the data
        (vec![("tracks", raw_npy("(4294967296, 4294967296, 4294967296)", &[]))], tm.clone(), "array `tracks`", "the shape is too large"),
        (vec![("tracks", raw_npy("(0x10, 2, 2)", &[]))], tm.clone(), "array `tracks`", "only plain decimal integers"),
        (vec![("tracks", raw_npy("((((((3,),),),),), 2)", &[]))], tm.clone(), "array `tracks`", "deeper than 4 levels"),
        (
            vec![("tracks", raw_npy("(3, 2, 2)", &[0; 8]))],
            tm.clone(),
            "array `tracks`",
            "needs 12 elements of 4 bytes, the file holds 8 bytes",
        ),
    ];
    for (images, meta, want_loc, want_msg) in cases {
        let (loc, msg) = err(images, &meta);
        assert_eq!(loc, want_loc, "{msg}");
        assert!(msg.contains(want_msg), "{want_msg} not in: {msg}");
    }
    // an archive that is not a zip names the archive
    let (loc, msg) = format_error(KeypointTracks::from_npz_bytes(b"not a zip", p, &tm), p);
    assert_eq!(loc, "zip archive");
    assert!(msg.contains("not a readable .npz"), "{msg}");
    // sidecar errors name the key or the JSON position
    let s = Path::new("t.npz.json");
    let sidecar_err = |text: &str| match TrackMeta::from_sidecar_str(text, s) {
        Err(Error::Format { location, msg, .. }) => (location, msg),
        other => panic!("{other:?}"),
    };
    assert_eq!(sidecar_err("{\"names\": []}").0, "key `layout`");
    assert_eq!(sidecar_err("{\"layout\": \"t_n_3\"}").0, "key `layout`");
    assert_eq!(sidecar_err("{\"layout\": \"t_n_2\", \"fps\": -1}").0, "key `fps`");
    assert_eq!(sidecar_err("{\"layout\": \"t_n_2\", \"names\": [\"a\", 3]}").0, "key `names`, item 1");
    assert_eq!(sidecar_err("{\"layout\": \"n_t_2\", \"fsp\": 30}").0, "key `fsp`");
    assert_eq!(sidecar_err("{\n\"layout\" \"n_t_2\"}").0, "line 2, column 10");
    let ok = TrackMeta::from_sidecar_str("{\"layout\": \"n_t_2\", \"names\": [\"a\", \"b\"], \"fps\": 25}", s).unwrap();
    assert_eq!(ok, TrackMeta { layout: TrackLayout::PointFirst, names: names(&["a", "b"]), fps: Some(25.0) });
}

/// `good` with `k` random bytes replaced by ones drawn from `alphabet`.
fn mutate(rng: &mut ChaCha8Rng, good: &[u8], k: usize, alphabet: &[u8]) -> Vec<u8> {
    let mut m = good.to_vec();
    for _ in 0..k {
        if m.is_empty() {
            break;
        }
        let i = rng.random_range(0..m.len());
        m[i] = if alphabet.is_empty() { rng.random() } else { alphabet[rng.random_range(0..alphabet.len())] };
    }
    m
}

#[test]
fn random_input_never_panics_keypoint_readers() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let p = Path::new("fuzz.csv");
    let csvs = [SINGLE.to_string(), MULTI.to_string(), LABELLED.to_string()];
    let mut accepted = 0;
    for i in 0..600 {
        let good = csvs[i % 3].as_bytes();
        let bytes: Vec<u8> = (0..rng.random_range(0..300)).map(|_| rng.random()).collect();
        let cut = &good[..rng.random_range(0..=good.len())];
        let mutated = mutate(&mut rng, good, 1 + i % 5, b"0123456789-.e,\"\n xyzNaN");
        for b in [&bytes[..], cut, &mutated] {
            if let Ok(k) = KeypointTracks::from_dlc_csv_str(&String::from_utf8_lossy(b), p) {
                k.validate().unwrap();
                accepted += 1;
            }
        }
    }
    assert!(accepted > 100, "mutations of valid files should often stay valid: {accepted}");

    // track arrays: .npz archives and .npy images (headers mutated with numpy-ish characters)
    let k = sample_tracks(false);
    let arrays = k.track_arrays(TrackStyle::Tapir).unwrap();
    let npz = npy::npz_bytes(&arrays.iter().map(|(n, b)| (*n, b.clone())).collect::<Vec<_>>()).unwrap();
    let meta = k.track_meta(TrackStyle::Tapir);
    let header_chars = b"0123456789(),'<>fbuiU{}[]: _xTrueFals";
    for i in 0..400 {
        let bytes: Vec<u8> = (0..rng.random_range(0..400)).map(|_| rng.random()).collect();
        let cut = &npz[..rng.random_range(0..=npz.len())];
        let mutated = mutate(&mut rng, &npz, 1 + i % 3, &[]);
        for b in [&bytes[..], cut, &mutated] {
            if let Ok(t) = KeypointTracks::from_npz_bytes(b, p, &meta) {
                t.validate().unwrap();
            }
        }
        let (name, img) = &arrays[i % arrays.len()];
        let header_end = 10 + u16::from_le_bytes([img[8], img[9]]) as usize;
        let mut m = img.clone();
        for _ in 0..1 + i % 4 {
            let j = rng.random_range(0..header_end);
            m[j] = header_chars[rng.random_range(0..header_chars.len())];
        }
        let cut = &img[..rng.random_range(0..=img.len())];
        for b in [&m[..], cut, &bytes[..]] {
            let images: Vec<(&str, &[u8])> = arrays.iter().map(|(n, x)| if n == name { (*n, b) } else { (*n, &x[..]) }).collect();
            if let Ok(t) = from_npy_images(&images, p, &meta) {
                t.validate().unwrap();
            }
        }
        let text = mutate(&mut rng, meta.to_sidecar_json().as_bytes(), 1 + i % 3, b"{}[],:\"0123456789-.e ");
        let _ = TrackMeta::from_sidecar_str(&String::from_utf8_lossy(&text), p);
    }
}
