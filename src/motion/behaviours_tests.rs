use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FPS: f32 = 24.0;
const M_PER_PX: f32 = 0.004;

/// A unicycle driven by `(behaviour, seconds, speed m/s, yaw rate rad/s)` pieces at `FPS`, its
/// head and tail 0.2 m ahead of and behind the base, as pixels of an overhead camera
/// (`M_PER_PX`, image y down, centre at (320, 240)). Returns head, tail, the behaviour of
/// every frame, and the `[x, y, heading]` path.
type Scripted = (Vec<[f32; 2]>, Vec<[f32; 2]>, Vec<Behaviour>, Vec<[f32; 3]>);

fn scripted(pieces: &[(Behaviour, f32, f32, f32)]) -> Scripted {
    let (mut x, mut y, mut th) = (0.0f32, 0.0f32, 0.3f32);
    let (mut head, mut tail, mut truth, mut path) = (vec![], vec![], vec![], vec![]);
    let px = |x: f32, y: f32| [320.0 + x / M_PER_PX, 240.0 - y / M_PER_PX];
    for &(b, secs, v, w) in pieces {
        for _ in 0..(secs * FPS).round() as usize {
            head.push(px(x + 0.2 * th.cos(), y + 0.2 * th.sin()));
            tail.push(px(x - 0.2 * th.cos(), y - 0.2 * th.sin()));
            truth.push(b);
            path.push([x, y, th]);
            x += v * th.cos() / FPS;
            y += v * th.sin() / FPS;
            th += w / FPS;
        }
    }
    (head, tail, truth, path)
}

const PIECES: [(Behaviour, f32, f32, f32); 5] = [
    (Behaviour::Forward, 3.0, 0.5, 0.0),
    (Behaviour::TurnLeft, 2.0, 0.0, 0.8),
    (Behaviour::Stop, 1.5, 0.0, 0.0),
    (Behaviour::TurnRight, 2.0, 0.0, -0.6),
    (Behaviour::Forward, 2.5, 0.4, 0.0),
];

#[test]
fn heading_covers_the_full_circle_with_left_turns_positive() {
    // image y points down: a head straight "up" the image is +90° on the map
    assert!((heading([0.0, -1.0], [0.0, 0.0]) - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    assert!((heading([-1.0, 0.0], [0.0, 0.0]) - std::f32::consts::PI).abs() < 1e-6);
    assert!(heading([1.0, 1.0], [1.0, 1.0]).is_nan() && heading([f32::NAN, 0.0], [0.0, 0.0]).is_nan());
    assert!((angle_diff(3.1, -3.1) - (6.2 - std::f32::consts::TAU)).abs() < 1e-5);
}

#[test]
fn scripted_behaviours_are_recovered_frame_by_frame_with_their_speeds() {
    let (head, tail, truth, _) = scripted(&PIECES);
    let p = SegmentParams::default();
    let s = segment(&head, &tail, FPS, &p, Some(M_PER_PX)).unwrap();
    let right = (0..truth.len()).filter(|&f| s.behaviour_at_frame(f, p.step) == Some(truth[f])).count();
    // only the steps that straddle a change can be wrong: at most 4 × 6 frames of 264
    assert!(right as f32 / truth.len() as f32 >= 0.9, "{right} of {}", truth.len());
    let kinds: Vec<Behaviour> = s.segments.iter().map(|g| g.behaviour).collect();
    assert_eq!(kinds, PIECES.iter().map(|p| p.0).collect::<Vec<_>>(), "{:?}", s.segments);
    for (g, want) in s.segments.iter().zip(&PIECES) {
        assert!((g.duration - want.1).abs() <= 0.26, "{g:?} vs {want:?}");
        assert!((g.vx - want.2).abs() < 0.05 && (g.yaw_rate - want.3).abs() < 0.1, "{g:?} vs {want:?}");
    }
    assert!((s.duration() - 11.0).abs() < 0.3);
    // headings: +1.6 rad after the left turn, +0.4 after the right one, linear in between
    assert!((s.segments[1].heading_end - 1.6).abs() < 0.02 && (s.segments[4].heading_end - 0.4).abs() < 0.02, "{:?}", s.segments);
    assert!(s.heading_at(1.0).abs() < 0.02 && (s.heading_at(4.0) - 0.8).abs() < 0.05 && (s.heading_at(20.0) - 0.4).abs() < 0.02);
    assert_eq!(s.command_at(0.1), [s.segments[0].vx, 0.0, 0.0]);
    // without a pixel scale the commands are the configured ones
    let s = segment(&head, &tail, FPS, &p, None).unwrap();
    assert_eq!((s.segments[0].vx, s.segments[1].yaw_rate, s.segments[3].yaw_rate), (0.5, 0.8, -0.8));
}

#[test]
fn jitter_and_dropouts_do_not_change_the_segments() {
    let (mut head, mut tail, truth, _) = scripted(&PIECES);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for (h, t) in head.iter_mut().zip(&mut tail) {
        for v in h.iter_mut().chain(t.iter_mut()) {
            *v += rng.random_range(-0.3..0.3);
        }
        if rng.random::<f32>() < 0.1 {
            *h = [f32::NAN; 2];
        }
    }
    let p = SegmentParams::default();
    let s = segment(&head, &tail, FPS, &p, Some(M_PER_PX)).unwrap();
    let right = (0..truth.len()).filter(|&f| s.behaviour_at_frame(f, p.step) == Some(truth[f])).count();
    assert!(right as f32 / truth.len() as f32 >= 0.85, "{right} of {}", truth.len());
    assert_eq!(s.segments.len(), 5, "{:?}", s.per_step);
}

#[test]
fn bad_tracks_are_errors_naming_the_problem() {
    let p = SegmentParams::default();
    let e = segment(&[[0.0; 2]; 10], &[[0.0; 2]; 9], FPS, &p, None).unwrap_err().to_string();
    assert!(e.contains("head has 10 frames, tail 9"), "{e}");
    let e = segment(&[[0.0; 2]; 4], &[[0.0; 2]; 4], FPS, &p, None).unwrap_err().to_string();
    assert!(e.contains("one step"), "{e}");
    assert!(segment(&[[0.0; 2]; 10], &[[0.0; 2]; 10], 0.0, &p, None).is_err());
}

#[test]
fn path_comparison_measures_offsets_and_headings() {
    let (_, _, _, path) = scripted(&PIECES);
    let c = compare_paths(&path, &path).unwrap();
    assert!(c.final_position_error == 0.0 && c.mean_distance < 1e-9 && c.mean_heading_error < 1e-9);
    assert!((c.reference_length - (3.0 * 0.5 + 2.5 * 0.4)).abs() < 0.03, "{}", c.reference_length);
    let shifted: Vec<[f32; 3]> = path.iter().map(|p| [p[0] + 0.3, p[1] - 0.4, p[2] + 0.1]).collect();
    let c = compare_paths(&path, &shifted).unwrap();
    assert!((c.final_position_error - 0.5).abs() < 1e-5 && (c.mean_distance - 0.5).abs() < 1e-5);
    assert!((c.mean_heading_error - 0.1).abs() < 1e-5, "{c:?}");
    assert!((c.final_error_fraction - 0.5 / c.reference_length).abs() < 1e-6, "{c:?}");
    // a path sampled at a different rate aligns by normalised time
    let coarse: Vec<[f32; 3]> = path.iter().step_by(2).copied().collect();
    assert!(compare_paths(&path[..path.len() - (path.len() + 1) % 2], &coarse).unwrap().mean_distance < 0.01);
    assert!(compare_paths(&path[..1], &path).is_err());
}
