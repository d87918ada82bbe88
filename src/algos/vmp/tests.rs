use super::*;
use crate::motion::feature_dim;
use crate::motion::load_mocap_go2;
use crate::sim::{Robot, RobotConfig};
use rapier3d::prelude::Rotation;

const DT: f64 = 0.02;

/// The shipped MoCap clips on the Go2: all but `trot2` and their mirrors for training,
/// `trot2` held out.
fn mocap_split() -> (Vec<MotionClip>, Vec<MotionClip>) {
    let robot = Robot::load(&RobotConfig::default()).unwrap();
    let lib = load_mocap_go2(&robot).unwrap();
    let (val, train): (Vec<_>, Vec<_>) = lib.clips().iter().cloned().partition(|c| c.name == "trot2");
    assert_eq!(val.len(), 1);
    // the left–right mirrors double the training set (+40 % on the held-out error)
    let train = train.iter().flat_map(|c| [c.clone(), c.mirrored()]).collect();
    (train, val)
}

fn small(beta: f64, epochs: usize) -> VaeConfig {
    VaeConfig { window: 7, latent_dim: 16, channels: 32, res_blocks: 2, beta, epochs, batch_size: 64, ..VaeConfig::default() }
}

fn sets(cfg: &VaeConfig) -> (FeatureNorm, WindowSet, WindowSet) {
    let (train, val) = mocap_split();
    let frames: Vec<Frame> = train.iter().flat_map(|c| c.resample(DT).unwrap()).collect();
    let norm = FeatureNorm::of_frames(&frames).unwrap();
    assert_eq!(norm.mean.len(), feature_dim(12, 4));
    let t = WindowSet::new(&train, DT, cfg.window, &norm).unwrap();
    let v = WindowSet::new(&val, DT, cfg.window, &norm).unwrap();
    (norm, t, v)
}

#[test]
fn features_are_heading_invariant_and_sized() {
    let robot = Robot::load(&RobotConfig::default()).unwrap();
    let clip = crate::motion::manual_library(&robot).unwrap().clips()[1].clone();
    let f = clip.frames[5].clone();
    let mut a = Vec::new();
    f.features_into(&mut a);
    assert_eq!(a.len(), feature_dim(12, 4));
    assert_eq!(a.len(), 49);
    // the same frame turned by 1 rad about the vertical: same features
    let [x, y, z, w] = f.base_quat;
    let q = Rotation::from_rotation_z(1.0) * Rotation::from_xyzw(x, y, z, w);
    let turned = Frame { base_quat: [q.x, q.y, q.z, q.w], ..f.clone() };
    let mut b = Vec::new();
    turned.features_into(&mut b);
    for (u, v) in a.iter().zip(&b) {
        assert!((u - v).abs() < 1e-5, "{a:?} vs {b:?}");
    }
    // a pitched frame does change the tilt part
    let p = Rotation::from_rotation_y(0.3) * Rotation::from_xyzw(x, y, z, w);
    let mut c = Vec::new();
    Frame { base_quat: [p.x, p.y, p.z, p.w], ..f }.features_into(&mut c);
    assert!(a[1..7].iter().zip(&c[1..7]).any(|(u, v)| (u - v).abs() > 0.1));
}

#[test]
fn windows_wrap_looping_clips_and_clamp_the_others() {
    let norm = FeatureNorm { mean: vec![0.0; 49], std: vec![1.0; 49] };
    let robot = Robot::load(&RobotConfig::default()).unwrap();
    let clip = crate::motion::manual_library(&robot).unwrap().clips()[0].clone();
    let frames = clip.resample(DT).unwrap();
    let n = frames.len();
    let set = WindowSet::from_frames(vec![("a".into(), true, frames.clone()), ("b".into(), false, frames)], 3, &norm).unwrap();
    assert_eq!(set.len(), 2 * n);
    let (l, d) = (set.length(), set.dim);
    let feat = |c: usize, i: usize, j: usize| set.clips[c][i * d + j];
    let mut w = Vec::new();
    set.window_into(0, 1, &mut w); // frames n−2, n−1, 0, 1, 2, 3, 4
    set.window_into(1, 1, &mut w); // frames 0, 0, 0, 1, 2, 3, 4
    for j in 0..d {
        assert_eq!(w[j * l], feat(0, n - 2, j));
        assert_eq!(w[j * l + 3], feat(0, 1, j));
        assert_eq!(w[d * l + j * l], feat(1, 0, j));
        assert_eq!(w[d * l + j * l + 1], feat(1, 0, j));
        assert_eq!(w[d * l + j * l + 6], feat(1, 4, j));
    }
}

/// Held-out windows (the `trot2` clip) reconstruct at least 2.3× better than by the mean
/// training window (measured: 2.72× after 60 epochs on seed 0; the training windows reach
/// ≈ 10×: 23 s of motion do not cover trot2's variations).
#[test]
fn vae_reconstructs_held_out_mocap_windows_better_than_the_mean_window() {
    let cfg = small(0.002, 60);
    let (norm, train, val) = sets(&cfg);
    let baseline = mean_window_error(&train, &val);
    let (vae, hist) = train_vae(&cfg, &norm, &train, &val, DT, 0, |_| {}).unwrap();
    let (rec, _) = reconstruction_error(&vae.vae, &val).unwrap();
    let first = hist[0].val_recon;
    eprintln!("mean-window {baseline:.4}, first epoch {first:.4}, trained {rec:.4} (train {:.4})", hist.last().unwrap().train_recon);
    assert!(rec * 2.3 < baseline, "held-out reconstruction {rec} vs mean window {baseline}");
    assert!(rec < first, "the validation error did not fall: {first} → {rec}");
    // save → load gives the same latents
    let dir = std::env::temp_dir().join(format!("vmp_vae_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("vae.safetensors");
    vae.save(&path).unwrap();
    let back = TrainedVae::load(&path).unwrap();
    let x = val.batch(&[0, 7, 30]);
    assert_eq!(vae.vae.encode_mean(&x).unwrap(), back.vae.encode_mean(&x).unwrap());
    assert_eq!(back.norm, norm);
    std::fs::write(&path, b"not a checkpoint").unwrap();
    let err = TrainedVae::load(&path).unwrap_err().to_string();
    assert!(err.contains("vae.safetensors"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// β = 0 leaves the posterior free (a large KL); a larger β pulls it toward the prior
/// (measured after 12 epochs: KL 53.0 / 22.4 / 0.00 at β 0 / 0.002 / 0.05).
#[test]
fn kl_term_shrinks_as_beta_grows() {
    let kl_after = |beta: f64| {
        let cfg = small(beta, 12);
        let (norm, train, val) = sets(&cfg);
        let (_, hist) = train_vae(&cfg, &norm, &train, &val, DT, 1, |_| {}).unwrap();
        let h = hist.last().unwrap();
        (h.val_kl, h.val_recon)
    };
    let (k0, r0) = kl_after(0.0);
    let (k1, r1) = kl_after(0.002);
    let (k2, r2) = kl_after(0.05);
    eprintln!("β 0: KL {k0:.2} recon {r0:.4}; β 0.002: KL {k1:.2} recon {r1:.4}; β 0.05: KL {k2:.2} recon {r2:.4}");
    assert!(k0 > 1.5 * k1 && k1 > 100.0 * k2, "KL {k0} / {k1} / {k2}");
    assert!(r2 > r0, "more KL pressure should cost reconstruction: {r0} vs {r2}");
}

#[test]
fn config_errors_name_the_field() {
    let e = VaeConfig { beta: -1.0, ..VaeConfig::default() }.validate().unwrap_err().to_string();
    assert!(e.contains("vmp.beta"), "{e}");
    let e = VaeConfig { channels: 0, ..VaeConfig::default() }.validate().unwrap_err().to_string();
    assert!(e.contains("vmp.channels"), "{e}");
    let cfg = small(0.0, 1);
    let (norm, train, _) = sets(&cfg);
    let e = train_vae(&VaeConfig { window: 5, ..cfg }, &norm, &train, &train, DT, 0, |_| {}).err().unwrap().to_string();
    assert!(e.contains("vmp.window"), "{e}");
}
