use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NAN: f32 = f32::NAN;

#[test]
fn gaps_up_to_the_maximum_are_filled_on_the_line_and_longer_ones_stay_missing() {
    let mut s = [NAN, 1.0, NAN, NAN, 4.0, NAN, NAN, NAN, NAN, 9.0, 10.0, NAN];
    let filled = interpolate_gaps(&mut s, 3);
    assert_eq!(filled, 2);
    assert_eq!(&s[1..5], &[1.0, 2.0, 3.0, 4.0]);
    assert!(s[0].is_nan() && s[11].is_nan(), "ends have no evidence on one side");
    assert!(s[5..9].iter().all(|v| v.is_nan()), "a gap of 4 > 3 stays missing: {s:?}");
    let mut s = [0.0, NAN, NAN, NAN, NAN, 5.0];
    assert_eq!(interpolate_gaps(&mut s, 4), 4);
    assert_eq!(s, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
}

#[test]
fn a_spike_is_rejected_against_the_temporal_median_and_the_rest_is_kept() {
    let mut s: Vec<f32> = (0..20).map(|i| 0.01 * i as f32).collect();
    s[7] = 3.0;
    s[8] = 2.5;
    let rejected = reject_temporal_outliers(&mut s, 3, 0.2);
    assert_eq!(rejected, 2);
    assert!(s[7].is_nan() && s[8].is_nan());
    assert!(s.iter().enumerate().filter(|(i, _)| *i != 7 && *i != 8).all(|(i, v)| *v == 0.01 * i as f32));
    assert_eq!(window_median(&[NAN, 1.0, 5.0, 2.0], 1, 1), Some(3.0));
    assert_eq!(window_median(&[NAN, NAN], 0, 1), None);
}

#[test]
fn savitzky_golay_reproduces_polynomials_of_its_order_everywhere() {
    let sg = SavitzkyGolay::new(9, 3).unwrap();
    let cubic: Vec<f32> = (0..40)
        .map(|i| {
            let t = i as f32 * 0.1 - 2.0;
            0.3 * t * t * t - t * t + 0.5 * t + 2.0
        })
        .collect();
    let out = sg.smooth(&cubic);
    for (a, b) in cubic.iter().zip(&out) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
    // a quartic is not reproduced by a cubic fit: the check above can fail
    let quartic: Vec<f32> = (0..40).map(|i| (i as f32 * 0.3 - 6.0).powi(4)).collect();
    let err = sg.smooth(&quartic).iter().zip(&quartic).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(err > 1e-3, "{err}");
    assert!(SavitzkyGolay::new(8, 3).is_err() && SavitzkyGolay::new(5, 5).is_err());
}

#[test]
fn savitzky_golay_reduces_noise_and_does_not_read_across_gaps() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let truth: Vec<f32> = (0..200).map(|i| (i as f32 * 0.05).sin()).collect();
    let noisy: Vec<f32> = truth.iter().map(|t| t + rng.random_range(-0.1..0.1)).collect();
    let sg = SavitzkyGolay::new(11, 2).unwrap();
    let rms = |s: &[f32]| (s.iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum::<f32>() / s.len() as f32).sqrt();
    let (before, after) = (rms(&noisy), rms(&sg.smooth(&noisy)));
    assert!(after < 0.55 * before, "rms {before} → {after}");
    // a level change hidden behind a gap: each run is fitted on its own, so both stay exact
    let mut s = vec![1.0f32; 15];
    s.extend([NAN; 3]);
    s.extend([5.0f32; 15]);
    let out = sg.smooth(&s);
    assert!(out[..15].iter().all(|v| (v - 1.0).abs() < 1e-5) && out[18..].iter().all(|v| (v - 5.0).abs() < 1e-5), "{out:?}");
    assert!(out[15..18].iter().all(|v| v.is_nan()));
    // a run shorter than the window is left unchanged
    assert_eq!(sg.smooth(&[1.0, 3.0, 2.0]), vec![1.0, 3.0, 2.0]);
}

#[test]
fn one_euro_holds_a_constant_follows_a_ramp_and_smooths_jitter() {
    let f = OneEuro::default();
    assert!(f.filter(&[2.0; 50], 0.01).iter().all(|v| (v - 2.0).abs() < 1e-6));
    // a ramp at 1 unit/s: the lag settles well under the input's change per 0.2 s
    let ramp: Vec<f32> = (0..500).map(|i| i as f32 * 0.01).collect();
    let out = f.filter(&ramp, 0.01);
    let lag = ramp[499] - out[499];
    assert!(lag > 0.0 && lag < 0.2, "lag {lag}");
    // jitter at rest is damped
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let jitter: Vec<f32> = (0..500).map(|_| rng.random_range(-0.05..0.05)).collect();
    let out = f.filter(&jitter, 0.01);
    let spread = |s: &[f32]| s[100..].iter().map(|v| v.abs()).fold(0.0, f32::max);
    assert!(spread(&out) < 0.5 * spread(&jitter), "{} vs {}", spread(&out), spread(&jitter));
    // a missing sample stays missing and the filter restarts on the next value
    let out = f.filter(&[0.0, 0.0, NAN, 7.0], 0.01);
    assert!(out[2].is_nan() && out[3] == 7.0);
}

#[test]
fn the_ground_plane_is_found_under_stance_points_despite_swing_points() {
    let truth = Plane { a: 0.05, b: -0.02, c: 0.1 };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut pts = Vec::new();
    for i in 0..400 {
        let (x, y) = (rng.random_range(-2.0..2.0f32), rng.random_range(-1.0..1.0f32));
        // 60 % stance points on the plane, 40 % swing points up to 8 cm above it
        let lift = if i % 5 < 3 { 0.0 } else { rng.random_range(0.01..0.08) };
        pts.push([x, y, truth.height(x, y) + lift]);
    }
    pts.push([NAN, 0.0, 0.0]);
    let p = fit_ground_plane(&pts, 0.5).unwrap();
    assert!((p.a - truth.a).abs() < 1e-4 && (p.b - truth.b).abs() < 1e-4 && (p.c - truth.c).abs() < 1e-4, "{p:?}");
    // a plain least-squares fit through all points is biased upward by the swing points
    let ls = least_squares_plane(&pts).unwrap();
    assert!(ls.c - truth.c > 0.005, "{ls:?}");
    assert!(fit_ground_plane(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 0.5).is_none());
}

#[test]
fn clearance_amplification_scales_swing_height_and_leaves_stance_alone() {
    let ground = Plane { a: 0.0, b: 0.0, c: 0.05 };
    let mut pts = [[0.0, 0.0, 0.05], [1.0, 2.0, 0.09], [0.0, 0.0, 0.04], [NAN, 0.0, 0.0]];
    amplify_foot_clearance(&mut pts, &ground, 1.5);
    assert_eq!(pts[0], [0.0, 0.0, 0.05]);
    assert!((pts[1][2] - 0.11).abs() < 1e-6 && pts[1][0] == 1.0 && pts[1][1] == 2.0, "{:?}", pts[1]);
    assert_eq!(pts[2], [0.0, 0.0, 0.04], "below the plane: untouched");
    // on a tilted plane the point moves along the normal and its distance scales exactly
    let tilted = Plane { a: 0.3, b: 0.0, c: 0.0 };
    let mut p = [[0.5, 0.0, 0.3]];
    let d0 = tilted.distance(p[0]);
    amplify_foot_clearance(&mut p, &tilted, 2.0);
    assert!((tilted.distance(p[0]) - 2.0 * d0).abs() < 1e-6);
}

#[test]
fn planted_feet_are_held_at_their_stance_mean_and_the_swing_is_untouched() {
    // a foot that stands at x = 0 (frames 0..8), swings to x = 0.2 (8..14, 5 cm up), stands
    // again (14..22); stance frames carry ±4 mm noise; frame 8 is a low lift-off frame 3 cm
    // along (a candidate, but outside the radius), frame 17 is missing
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut track: Vec<[f32; 3]> = Vec::new();
    for t in 0..22 {
        let n = |rng: &mut ChaCha8Rng| rng.random_range(-0.004..0.004f32);
        track.push(match t {
            0..8 => [n(&mut rng), 0.1 + n(&mut rng), 0.02 + n(&mut rng)],
            8 => [0.03, 0.1, 0.025],
            9..14 => [0.03 * (t - 8) as f32 + 0.03, 0.1, 0.07],
            _ => [0.2 + n(&mut rng), 0.1 + n(&mut rng), 0.02 + n(&mut rng)],
        });
    }
    track[17] = [NAN; 3];
    let before = track.clone();
    let locked = lock_planted_feet(&mut track, 0.02, 0.02, 0.02, 3);
    // 8 frames of the first stance; the second is split by the gap into 3 and 4 frames
    assert_eq!(locked, 8 + 3 + 4);
    let mean = |r: std::ops::Range<usize>, k: usize| r.clone().map(|i| before[i][k]).sum::<f32>() / r.len() as f32;
    for t in 0..8 {
        for k in 0..3 {
            assert!((track[t][k] - mean(0..8, k)).abs() < 1e-6, "frame {t}");
        }
    }
    assert!((track[14][0] - mean(14..17, 0)).abs() < 1e-6 && (track[20][0] - mean(18..22, 0)).abs() < 1e-6);
    assert_eq!(&track[8..14], &before[8..14], "lift-off and swing untouched");
    assert!(track[17][0].is_nan(), "a missing frame stays missing");
    // the locked stance is within the noise of the truth, closer than the raw frames on average
    let raw: f32 = (0..8).map(|t| before[t][0].hypot(before[t][1] - 0.1)).sum::<f32>() / 8.0;
    assert!(track[0][0].hypot(track[0][1] - 0.1) < raw);
    // runs shorter than min_frames are left alone
    let mut short = before[..3].to_vec();
    assert_eq!(lock_planted_feet(&mut short, 0.02, 0.02, 0.02, 4), 0);
    assert_eq!(short, before[..3].to_vec());
}
