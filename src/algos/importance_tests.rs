//! Tests of the feature importance analysis against policies whose sensitivities are known.

use super::*;
use crate::envs::SignedPerm;
use rand::Rng;

/// `n` rows of `d` features, feature `i` spread over about `±(0.3 + 0.3 i)` around `0.1 i`, all
/// in phase `phase`.
fn random_samples(n: usize, d: usize, seed: u64) -> Samples {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = Samples::new(d);
    for r in 0..n {
        let row: Vec<f32> = (0..d).map(|i| 0.1 * i as f32 + (0.3 + 0.3 * i as f32) * rng.random_range(-1.0f32..1.0)).collect();
        s.push(&row, if r % 3 == 0 { "swing" } else { "stance" });
    }
    s
}

fn names(d: usize) -> Vec<String> {
    (0..d).map(|i| format!("f{i}")).collect()
}

/// Population std of feature `i`, in f64.
fn std_of(s: &Samples, i: usize) -> f64 {
    let n = s.rows() as f64;
    let m = (0..s.rows()).map(|r| s.row(r)[i] as f64).sum::<f64>() / n;
    ((0..s.rows()).map(|r| (s.row(r)[i] as f64 - m).powi(2)).sum::<f64>() / n).sqrt()
}

/// `a = W x` (`W [m × d]`, computed in f64).
fn linear(w: &[Vec<f64>]) -> impl FnMut(&[f32], &mut [f32]) -> Result<()> + '_ {
    let (m, d) = (w.len(), w[0].len());
    move |obs, act| {
        for (x, a) in obs.chunks(d).zip(act.chunks_mut(m)) {
            for (j, aj) in a.iter_mut().enumerate() {
                *aj = w[j].iter().zip(x).map(|(wj, &xi)| wj * xi as f64).sum::<f64>() as f32;
            }
        }
        Ok(())
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-12)
}

fn random_w(m: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..m).map(|_| (0..d).map(|_| rng.random_range(-1.0f64..1.0)).collect()).collect()
}

#[test]
fn importance_linear_policy_is_mean_abs_weight_times_std() {
    let (m, d) = (4, 10);
    let s = random_samples(400, d, 1);
    let w = random_w(m, d, 2);
    // 300 points × 10 features = 3000 perturbations: more than one policy batch
    let cfg = ImportanceConfig { points: 300, ..ImportanceConfig::default() };
    let r = analyze(linear(&w), &s, &names(d), m, &cfg).unwrap();
    assert_eq!((r.samples, r.points, r.act_dim), (400, 300, m));
    assert_eq!(
        r.phases.iter().map(|p| (p.name.as_str(), p.count, p.points)).collect::<Vec<_>>(),
        [("swing", 134, 134), ("stance", 266, 266)]
    );
    for (i, f) in r.features.iter().enumerate() {
        let sd = std_of(&s, i);
        let want = (0..m).map(|j| w[j][i].abs()).sum::<f64>() / m as f64 * sd;
        assert_eq!((f.index, f.name.as_str()), (i, format!("f{i}").as_str()));
        assert!(close(f.std, sd, 1e-9), "std of f{i}: {} vs {sd}", f.std);
        for (what, v) in [("at_mean", f.at_mean), ("mean", f.mean), ("min", f.min), ("max", f.max)] {
            assert!(close(v, want, 1e-4), "f{i} {what}: {v} vs {want}");
        }
        for v in &f.per_phase {
            assert!(close(v.unwrap(), want, 1e-4), "f{i} per phase: {v:?} vs {want}");
        }
    }
}

#[test]
fn importance_ignored_feature_is_zero_and_last() {
    let (m, d) = (3, 6);
    let s = random_samples(200, d, 3);
    let mut w = random_w(m, d, 4);
    for row in &mut w {
        row[2] = 0.0;
    }
    let r = analyze(linear(&w), &s, &names(d), m, &ImportanceConfig::default()).unwrap();
    let f = &r.features[2];
    assert_eq!((f.at_mean, f.mean, f.min, f.max), (0.0, 0.0, 0.0, 0.0));
    assert_eq!(r.ranking.last().map(String::as_str), Some("f2"));
    assert_eq!(r.ranking.len(), d);
    // the ranking is by decreasing mean importance
    let means: Vec<f64> = r.ranking.iter().map(|n| r.feature(n).unwrap().mean).collect();
    assert!(means.windows(2).all(|p| p[0] >= p[1]), "{means:?}");
}

#[test]
fn importance_ties_rank_by_index() {
    // every feature equally important: the ranking is observation order
    let d = 4;
    let mut s = Samples::new(d);
    for r in 0..8 {
        let v = if r % 2 == 0 { 1.0 } else { -1.0 };
        s.push(&[v; 4], "stance");
    }
    let w = vec![vec![0.5; d]];
    let r = analyze(linear(&w), &s, &names(d), 1, &ImportanceConfig::default()).unwrap();
    assert_eq!(r.ranking, names(d));
}

/// `a_j = tanh(Σ_k W_jk x_k + b_j)` in f64.
fn tanh_policy(w: &[Vec<f64>], b: &[f64], x: &[f32]) -> Vec<f64> {
    w.iter().zip(b).map(|(row, bj)| (row.iter().zip(x).map(|(wk, &xk)| wk * xk as f64).sum::<f64>() + bj).tanh()).collect()
}

#[test]
fn importance_tanh_policy_matches_hand_central_differences() {
    let (m, d) = (3, 5);
    let s = random_samples(150, d, 5);
    let w: Vec<Vec<f64>> = random_w(m, d, 6).into_iter().map(|r| r.into_iter().map(|v| 2.0 * v).collect()).collect();
    let b = [0.3, -0.2, 0.5];
    let mut policy = |obs: &[f32], act: &mut [f32]| {
        for (x, a) in obs.chunks(d).zip(act.chunks_mut(m)) {
            for (aj, v) in a.iter_mut().zip(tanh_policy(&w, &b, x)) {
                *aj = v as f32;
            }
        }
        Ok(())
    };
    let cfg = ImportanceConfig { delta: 0.2, ..ImportanceConfig::default() };
    // by hand at the mean observation: the same mean, std and step, the difference in f64
    let n = s.rows() as f64;
    let mean: Vec<f32> = (0..d).map(|i| ((0..s.rows()).map(|r| s.row(r)[i] as f64).sum::<f64>() / n) as f32).collect();
    let hand = |x: &[f32], i: usize| -> f64 {
        let sd = std_of(&s, i).max(cfg.min_std as f64);
        let h = (cfg.delta as f64 * sd) as f32;
        let (mut up, mut down) = (x.to_vec(), x.to_vec());
        up[i] += h;
        down[i] -= h;
        let (au, ad) = (tanh_policy(&w, &b, &up), tanh_policy(&w, &b, &down));
        let span = up[i] as f64 - down[i] as f64;
        au.iter().zip(&ad).map(|(u, v)| (u - v).abs()).sum::<f64>() / m as f64 / span * sd
    };
    let r = analyze(&mut policy, &s, &names(d), m, &cfg).unwrap();
    for i in 0..d {
        let want = hand(&mean, i);
        assert!(close(r.features[i].at_mean, want, 1e-4), "f{i}: {} vs {want}", r.features[i].at_mean);
    }
    // and the core function at chosen points
    let pts: Vec<f32> = [s.row(0), s.row(7), s.row(42)].concat();
    let steps: Vec<f32> = (0..d).map(|i| (cfg.delta as f64 * std_of(&s, i).max(cfg.min_std as f64)) as f32).collect();
    let sens = sensitivities(&mut policy, &pts, &steps, m, &names(d)).unwrap();
    assert_eq!(sens.len(), 3 * d);
    for (p, x) in pts.chunks(d).enumerate() {
        for i in 0..d {
            let want = hand(x, i) / std_of(&s, i).max(cfg.min_std as f64);
            assert!(close(sens[p * d + i], want, 1e-4), "point {p}, f{i}: {} vs {want}", sens[p * d + i]);
        }
    }
    // a nonlinear policy's importance varies over the states
    assert!(r.features.iter().any(|f| f.max > f.min * 1.01));
}

#[test]
fn importance_phase_switch_shows_in_phase_means() {
    // a = x0 · p, where p (feature 1) is 1 in phase "on" and 0 in phase "off"
    let mut s = Samples::new(2);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    s.phase_names.push("never".into()); // a phase without rows
    for r in 0..120 {
        let on = r % 4 == 0;
        s.push(&[rng.random_range(-1.0f32..1.0), on as u8 as f32], if on { "on" } else { "off" });
    }
    let policy = |obs: &[f32], act: &mut [f32]| {
        for (x, a) in obs.chunks(2).zip(act.iter_mut()) {
            *a = x[0] * x[1];
        }
        Ok(())
    };
    let cfg = ImportanceConfig { points: 16, ..ImportanceConfig::default() };
    let r = analyze(policy, &s, &names(2), 1, &cfg).unwrap();
    let phase = |name: &str| r.phases.iter().position(|p| p.name == name).unwrap();
    let (never, on, off) = (phase("never"), phase("on"), phase("off"));
    assert_eq!((r.phases[never].count, r.phases[never].points), (0, 0));
    assert_eq!((r.phases[on].count, r.phases[on].points), (30, 16));
    assert_eq!((r.phases[off].count, r.phases[off].points), (90, 16));
    let f0 = &r.features[0];
    assert_eq!(f0.per_phase[never], None);
    assert!(close(f0.per_phase[on].unwrap(), f0.std, 1e-4), "{:?} vs std {}", f0.per_phase, f0.std);
    assert_eq!(f0.per_phase[off], Some(0.0));
    // the JSON has null for the empty phase
    let json = serde_json::to_value(&r).unwrap();
    assert!(json["features"][0]["per_phase"][never].is_null());
    // the pictures' table lists the phases by row count, their values moved along
    let t = r.table("phases");
    assert_eq!(t.phases, [("off".to_string(), 90), ("on".to_string(), 30), ("never".to_string(), 0)]);
    let t0 = t.features.iter().find(|f| f.name == "f0").unwrap();
    assert_eq!(t0.per_phase, [f0.per_phase[off], f0.per_phase[on], None]);
}

#[test]
fn importance_same_seed_same_report() {
    let (m, d) = (2, 4);
    let s = random_samples(300, d, 11);
    let w = random_w(m, d, 12);
    let policy = |obs: &[f32], act: &mut [f32]| {
        for (x, a) in obs.chunks(d).zip(act.chunks_mut(m)) {
            for (j, aj) in a.iter_mut().enumerate() {
                *aj = (w[j].iter().zip(x).map(|(wk, &xk)| wk * xk as f64).sum::<f64>()).sin() as f32;
            }
        }
        Ok(())
    };
    let cfg = ImportanceConfig { points: 20, seed: 3, ..ImportanceConfig::default() };
    let a = analyze(policy, &s, &names(d), m, &cfg).unwrap();
    let b = analyze(policy, &s, &names(d), m, &cfg).unwrap();
    assert_eq!(a, b);
    assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
    let c = analyze(policy, &s, &names(d), m, &ImportanceConfig { seed: 4, ..cfg }).unwrap();
    assert_ne!(a.features, c.features, "another seed draws other states");
    assert_eq!(a.features.iter().map(|f| f.at_mean).collect::<Vec<_>>(), c.features.iter().map(|f| f.at_mean).collect::<Vec<_>>());
}

#[test]
fn importance_top_k_in_observation_order() {
    // weights growing with the index: the ranking is reversed observation order
    let d = 6;
    let mut s = Samples::new(d);
    for r in 0..10 {
        let v = r as f32 * 0.1;
        s.push(&[v; 6], "stance");
    }
    let w = vec![(0..d).map(|i| (i + 1) as f64).collect::<Vec<f64>>()];
    let r = analyze(linear(&w), &s, &names(d), 1, &ImportanceConfig::default()).unwrap();
    assert_eq!(r.ranking, ["f5", "f4", "f3", "f2", "f1", "f0"]);
    assert_eq!(top_k(&r, 3), ["f3", "f4", "f5"]);
    assert_eq!(top_k(&r, 0), Vec::<String>::new());
    assert_eq!(top_k(&r, 99), names(d));
    // mirror pairs (f0 f1), (f2 f5); f3 and f4 map onto themselves
    assert!(top_k_mirrored(&r, 2).is_err(), "no mirror recorded yet");
    let mut m = r.clone();
    assert!(m.set_mirror(&SignedPerm { src: vec![1, 0], sign: vec![1.0; 2] }).is_err(), "wrong length");
    m.set_mirror(&SignedPerm { src: vec![1, 0, 5, 3, 4, 2], sign: vec![1.0, 1.0, -1.0, 1.0, 1.0, -1.0] }).unwrap();
    assert_eq!(m.feature("f5").unwrap().mirror.as_deref(), Some("f2"));
    assert_eq!(top_k_mirrored(&m, 1).unwrap(), ["f4"], "the best pair does not fit in 1; the next single does");
    assert_eq!(top_k_mirrored(&m, 2).unwrap(), ["f2", "f5"]);
    assert_eq!(top_k_mirrored(&m, 3).unwrap(), ["f2", "f4", "f5"]);
    assert_eq!(top_k_mirrored(&m, 5).unwrap(), ["f2", "f3", "f4", "f5"], "only the pair (f0 f1) is left: k − 1");
    assert_eq!(top_k_mirrored(&m, 99).unwrap(), names(d));
    let back: ImportanceReport = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
    // (serde_json's float formatting may move the last bit of an f64, so compare the names)
    let mirrors = |r: &ImportanceReport| r.features.iter().map(|f| f.mirror.clone()).collect::<Vec<_>>();
    assert_eq!(mirrors(&back), mirrors(&m), "the mirror names survive importance.json");
    assert_eq!(top_k_mirrored(&back, 3).unwrap(), ["f2", "f4", "f5"]);
    // the table for the pictures is in ranking order
    let t = r.table("t");
    assert_eq!(t.features.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["f5", "f4", "f3", "f2", "f1", "f0"]);
    assert_eq!(t.phases, [("stance".to_string(), 10)]);
}

#[test]
fn importance_errors_say_what_is_wrong() {
    let d = 3;
    let s = random_samples(20, d, 13);
    let zero = |_: &[f32], a: &mut [f32]| {
        a.fill(0.0);
        Ok(())
    };
    let cfg = ImportanceConfig::default();
    let msg = |r: Result<ImportanceReport>| r.unwrap_err().to_string();

    let e = msg(analyze(zero, &s, &names(2), 1, &cfg));
    assert!(e.contains("2 feature names for 3 observation values"), "{e}");

    let e = msg(analyze(zero, &Samples::new(d), &names(d), 1, &cfg));
    assert!(e.contains("no samples"), "{e}");

    let mut empty = Samples::new(0);
    empty.push(&[], "stance");
    let e = msg(analyze(zero, &empty, &[], 1, &cfg));
    assert!(e.contains("d = 0"), "{e}");

    // NaN whenever feature 2 is pushed past 0.41 (samples hold 0 and 0.4: only x + h does)
    let mut s2 = Samples::new(d);
    for r in 0..10 {
        s2.push(&[r as f32, 1.0, if r % 2 == 0 { 0.0 } else { 0.4 }], "stance");
    }
    let nan = |obs: &[f32], a: &mut [f32]| {
        for (x, y) in obs.chunks(3).zip(a.iter_mut()) {
            *y = if x[2] > 0.41 { f32::NAN } else { x[0] };
        }
        Ok(())
    };
    let e = msg(analyze(nan, &s2, &names(d), 1, &cfg));
    assert!(e.contains("non-finite") && e.contains("`f2`"), "{e}");

    for bad in [
        ImportanceConfig { delta: 0.0, ..cfg.clone() },
        ImportanceConfig { min_std: f32::NAN, ..cfg.clone() },
        ImportanceConfig { points: 0, ..cfg.clone() },
    ] {
        let e = msg(analyze(zero, &s, &names(d), 1, &bad));
        assert!(e.contains("importance."), "{e}");
    }

    let mut inf = s.clone();
    inf.obs[4] = f32::INFINITY;
    let e = msg(analyze(zero, &inf, &names(d), 1, &cfg));
    assert!(e.contains("row 1") && e.contains("`f1`"), "{e}");

    let e = msg(analyze(|_: &[f32], _: &mut [f32]| Err(Error::invalid("policy", "broken")), &s, &names(d), 1, &cfg));
    assert!(e.contains("broken"), "{e}");
}

#[test]
fn importance_config_serde_defaults() {
    let c: ImportanceConfig = serde_json::from_str(r#"{"points": 8}"#).unwrap();
    assert_eq!(c, ImportanceConfig { points: 8, ..ImportanceConfig::default() });
    assert_eq!((c.delta, c.min_std, c.seed), (0.1, 1e-3, 0));
    assert!(serde_json::from_str::<ImportanceConfig>(r#"{"pionts": 8}"#).is_err());
}
