//! Tests of the beam perception module.

use super::*;
use crate::envs::legged::Task;
use crate::envs::tasks::Beam;

fn cfg() -> BeamConfig {
    let mut c = Beam::default_config();
    c.randomization.enabled = false;
    c.observation_noise = false;
    c
}

#[test]
fn depth_renders_of_the_elevated_beam_match_the_analytic_distance() {
    let env = course_env(&cfg()).unwrap();
    let c = *env.task().course();
    let sim = &env.core().sim;
    // straight down from 1 m above the middle of the beam (the robot stands on the start platform)
    let eye = Vector::new(0.5 * (c.tip + c.end), c.centre_y, 1.0);
    let cam = Camera::from_yaw_pitch(eye, 0.0, std::f32::consts::FRAC_PI_2, 30.0, 41, 41);
    let depth = depth_image(sim, &cam, 5.0);
    let (mut on_beam, mut in_pit) = (0, 0);
    for v in 0..cam.height {
        for u in 0..cam.width {
            let ray = cam.ray_through(u as f32 + 0.5, v as f32 + 0.5);
            let to_top = 1.0 / -ray.dir.z;
            let lateral = (eye + ray.dir * to_top - Vector::new(0.0, c.centre_y, 0.0)).y.abs();
            let got = depth[v * cam.width + u];
            if lateral < 0.5 * c.width - 1e-3 {
                on_beam += 1;
                assert!((got - to_top).abs() < 1e-4, "pixel ({u}, {v}) on the beam top: {got} vs {to_top}");
            } else if lateral > 0.5 * c.width + 1e-3 {
                // diverging from the beam below its top edge: the ray meets the pit floor
                in_pit += 1;
                let want = (1.0 + c.depth) / -ray.dir.z;
                assert!((got - want).abs() < 1e-4, "pixel ({u}, {v}) over the pit: {got} vs {want}");
            }
        }
    }
    assert!(on_beam > 40 && in_pit > 800, "{on_beam} beam pixels, {in_pit} pit pixels");
}

#[test]
fn datasets_are_labelled_exactly_and_the_same_whatever_the_thread_count() {
    let c = cfg();
    let p = PerceptionConfig::default();
    let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    // 300 samples: two chunks, so both threads work
    let a = pool(1).install(|| dataset(&c, &p, 300, 9, true)).unwrap();
    let b = pool(2).install(|| dataset(&c, &p, 300, 9, true)).unwrap();
    assert_eq!(a.images, b.images);
    assert_eq!(a.states, b.states);
    assert_eq!((a.len(), a.images.len(), a.targets.len()), (300, 300 * p.image_len(), 300 * OUTPUTS));
    let d = c.task.d_camera;
    assert!(a.images.iter().all(|v| (0.0..=1.0).contains(v)));
    // every image sees something within range and something beyond it or the pit
    for img in a.images.chunks_exact(p.image_len()) {
        let near = img.iter().filter(|&&v| v < 0.5).count();
        assert!(near > 0 && near < img.len(), "{near} of {} pixels near", img.len());
    }
    let mut seen = [0usize; 2];
    for (s, t) in a.states.iter().zip(a.targets.chunks_exact(OUTPUTS)) {
        assert!(s.iter().skip(1).all(|v| v.abs() <= d + 1e-6) && s[0].abs() <= p.range_yaw);
        // the targets decode back into the state (the paper's rule for ends out of range)
        let decoded = [t[0] * p.heading_scale, t[1] * d, if t[2] > 0.5 { t[3] * d } else { -d }, if t[4] > 0.5 { t[5] * d } else { -d }];
        for k in 0..4 {
            assert!((decoded[k] - s[k]).abs() < 1e-5, "{decoded:?} vs {s:?}");
        }
        seen[0] += (t[2] > 0.5) as usize;
        seen[1] += (t[4] > 0.5) as usize;
    }
    // x is uniform over the course: both ends are in range for a good share of the samples
    assert!(seen.iter().all(|&n| n > 40 && n < 260), "{seen:?}");
    // noise changes the images, not the labels
    let clean = dataset(&c, &p, 300, 9, false).unwrap();
    assert_eq!(clean.states, a.states);
    assert_ne!(clean.images, a.images);
}

#[test]
fn outputs_decode_with_the_papers_clipping_rule() {
    let m = BeamPerception::new(PerceptionConfig::default(), 0.7, 0).unwrap();
    let s = m.decode(&[0.2, 0.5, 0.9, 0.5, 0.1, 0.3]);
    assert!((s[0] - 0.1).abs() < 1e-6 && (s[1] - 0.35).abs() < 1e-6 && (s[2] - 0.35).abs() < 1e-6);
    assert_eq!(s[3], -0.7, "an end judged out of range reads −d");
    let s = m.decode(&[0.0, 3.0, 0.9, -2.0, 0.9, 1.5]);
    assert_eq!((s[1], s[2], s[3]), (0.7, -0.7, 0.7), "clipped to ±d");
    assert!(m.predict(&[0.0; 7]).is_err(), "a buffer that is not whole images");
}

#[test]
fn bad_configs_name_their_field() {
    let check = |f: fn(&mut PerceptionConfig), field: &str| {
        let mut p = PerceptionConfig::default();
        f(&mut p);
        match p.validate() {
            Err(Error::Config { field: got, .. }) => assert!(got.contains(field), "{got} vs {field}"),
            other => panic!("{field}: {other:?}"),
        }
    };
    check(|p| p.mounts.clear(), "perception.mounts");
    check(|p| p.mounts[1].pitch = 1.6, "perception.mounts[1]");
    check(|p| p.width = 4, "perception.width");
    check(|p| p.far = 0.0, "perception.far");
    check(|p| p.dropout = 1.0, "perception.dropout");
    check(|p| p.batch = 0, "perception.train_samples");
    check(|p| p.channels = vec![8, 8, 8, 8, 8], "conv_encoder");
}

#[test]
fn a_short_training_learns_the_state_and_round_trips_through_a_file() {
    let c = cfg();
    let p = PerceptionConfig { train_samples: 1024, test_samples: 512, epochs: 4, ..PerceptionConfig::default() };
    let mut losses = Vec::new();
    let (m, r) = train(&c, &p, 3, |_, l| losses.push(l)).unwrap();
    assert_eq!(losses.len(), 4);
    assert!(losses[3] < 0.6 * losses[0], "training loss {losses:?}");
    // the labels are (nearly) uniform in ±range_y·u² and ±range_yaw·u²: std = range/√5
    let (std_yaw, std_y) = (p.range_yaw / 5f32.sqrt(), p.range_y / 5f32.sqrt());
    assert!(r.all.rmse[0] < 0.8 * std_yaw && r.all.rmse[1] < 0.8 * std_y, "{r:?}");
    assert!(r.range_accuracy.iter().all(|&a| a > 0.85), "{r:?}");
    assert_eq!(r.all.samples, 512);
    let dir = std::env::temp_dir().join(format!("legged_rl_perception_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("p.safetensors");
    m.save(&path).unwrap();
    let back = BeamPerception::load(&path).unwrap();
    assert_eq!(back.report.as_ref(), Some(&r));
    let probe = dataset(&c, &p, 8, 99, false).unwrap();
    assert_eq!(back.predict(&probe.images).unwrap(), m.predict(&probe.images).unwrap());
    // a file that is not a perception model is an error naming it
    let other = dir.join("other.safetensors");
    Checkpoint::new().save(&other).unwrap();
    let err = BeamPerception::load(&other).unwrap_err().to_string();
    assert!(err.contains("other.safetensors"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_shipped_model_meets_its_recorded_error_and_drives_the_observation() {
    let m = BeamPerception::shipped().unwrap();
    let recorded = m.report.clone().expect("the shipped model carries its report");
    let c = cfg();
    // fresh held-out renders (another seed than its training and test sets)
    let test = dataset(&c, &m.config, 512, 4242, false).unwrap();
    let r = m.error_on(&test).unwrap();
    for k in 0..4 {
        assert!(r.near_centre.rmse[k] < 1.5 * recorded.near_centre.rmse[k] + 1e-3, "{k}: {r:?} vs {recorded:?}");
    }
    // the default state noise is matched to it
    assert_eq!(c.task.state_noise, recorded.matched_uniform_noise);
    // in the loop: the observation is the CNN's estimate, close to the exact state at the start
    let mut env = course_env(&c).unwrap();
    env.task_mut().set_perception(Some(std::sync::Arc::new(m)));
    let obs = env.reset(Some(1));
    let t = env.observation_terms().into_iter().find(|t| t.name == "beam_state").unwrap();
    let exact = env.task().beam_state(env.core());
    let seen = &obs[t.start..t.start + 4];
    assert_ne!(seen, exact, "the observation comes from the CNN");
    for k in 0..4 {
        assert!((seen[k] - exact[k]).abs() < 4.0 * recorded.all.rmse[k] + 0.02, "{k}: {seen:?} vs {exact:?}");
    }
}
