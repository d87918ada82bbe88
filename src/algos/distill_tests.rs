//! Tests of the distillation: expert labelling, the aggregate buffer, β schedules, the
//! student's paths and hidden-state resets, config errors, checkpoints, reproducibility, and
//! learning a toy two-expert problem whose answer is known.

use super::*;
use crate::algos::{ActionKind, PpoConfig};
use crate::envs::{Space, Step};
use crate::nets::ConvEncoderConfig;
use std::cell::RefCell;

/// The toy terrain: the observation is `[flag, x1, x2]`, the flag (the terrain's skill, 0 or 1)
/// is drawn at each reset and held for the episode, `x` is redrawn every step in `[-1, 1]²`;
/// the teacher observation is `x` alone (the expert is chosen by the index, not by the flag);
/// episodes last 8 steps. Also the hierarchical baseline's test env (`last_action`: the
/// action of the last step).
pub(crate) struct Terrain {
    rng: ChaCha8Rng,
    flag: usize,
    pub(crate) x: [f32; 2],
    pub(crate) last_action: f32,
}

impl Terrain {
    pub(crate) fn new() -> Self {
        Terrain { rng: ChaCha8Rng::seed_from_u64(0), flag: 0, x: [0.0; 2], last_action: f32::NAN }
    }
    fn write(&mut self, obs: &mut [f32]) {
        self.x = [self.rng.random_range(-1.0..1.0), self.rng.random_range(-1.0..1.0)];
        obs.copy_from_slice(&[self.flag as f32, self.x[0], self.x[1]]);
    }
}

impl Env for Terrain {
    fn observation_space(&self) -> Space {
        Space::uniform(3, -1.0, 1.0)
    }
    fn action_space(&self) -> Space {
        Space::uniform(1, -5.0, 5.0)
    }
    fn teacher_space(&self) -> Option<Space> {
        Some(Space::uniform(2, -1.0, 1.0))
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(8)
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        self.flag = self.rng.random_range(0..2);
        self.write(obs);
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], _terms: &mut [f32]) -> Step {
        let target = expert_answer(self.flag, self.x);
        self.last_action = action[0];
        self.write(obs);
        Step { reward: -(action[0] - target).abs(), ..Step::default() }
    }
    fn teacher_obs_into(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.x);
    }
    fn expert_index(&self) -> Option<usize> {
        Some(self.flag)
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        crate::envs::state::encode(&(&self.rng, self.flag, self.x, self.last_action)).map(Some)
    }
    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        (self.rng, self.flag, self.x, self.last_action) = crate::envs::state::decode(state, "toy terrain")?;
        Ok(())
    }
}

/// The two experts' answers: two different linear functions of `x`.
fn expert_answer(expert: usize, x: [f32; 2]) -> f32 {
    match expert {
        0 => 0.8 * x[0] - 0.5 * x[1] + 0.2,
        _ => -0.6 * x[0] + 0.9 * x[1] - 0.3,
    }
}

struct LinearExperts;

impl Teacher for LinearExperts {
    fn num_experts(&self) -> usize {
        2
    }
    fn obs_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn act(&mut self, expert: usize, _envs: &[usize], obs: &[f32], out: &mut [f32]) -> Result<()> {
        for (o, x) in out.iter_mut().zip(obs.chunks_exact(2)) {
            *o = expert_answer(expert, [x[0], x[1]]);
        }
        Ok(())
    }
}

/// Experts that answer constants `10·(k + 1)` and record their calls `(expert, envs)`.
struct ConstExperts {
    calls: RefCell<Vec<(usize, Vec<usize>)>>,
}

impl Teacher for ConstExperts {
    fn num_experts(&self) -> usize {
        3
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        2
    }
    fn act(&mut self, expert: usize, envs: &[usize], obs: &[f32], out: &mut [f32]) -> Result<()> {
        assert_eq!(obs.len(), envs.len());
        for (i, o) in out.chunks_exact_mut(2).enumerate() {
            o.copy_from_slice(&[10.0 * (expert + 1) as f32, obs[i]]);
        }
        self.calls.borrow_mut().push((expert, envs.to_vec()));
        Ok(())
    }
}

fn terrain_env(n: usize, threads: usize) -> VecEnv<Terrain> {
    VecEnv::new((0..n).map(|_| Terrain::new()).collect(), 3, threads).unwrap()
}

fn small_config() -> DistillConfig {
    DistillConfig {
        num_steps_per_env: 8,
        num_mini_batches: 4,
        learning_rate: 3e-3,
        action_noise_std: 0.1,
        buffer_capacity: 8192,
        seed: 5,
        student: StudentConfig { student_hidden_dims: vec![64, 64], ..StudentConfig::default() },
        ..DistillConfig::default()
    }
}

/// Mean |student − expert| per expert on 256 fixed states of each terrain.
fn student_error(s: &Student) -> [f64; 2] {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut out = [0.0; 2];
    for (e, o) in out.iter_mut().enumerate() {
        let xs: Vec<[f32; 2]> = (0..256).map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]).collect();
        let obs: Vec<f32> = xs.iter().flat_map(|x| [e as f32, x[0], x[1]]).collect();
        let mut scratch = StudentScratch::default();
        let y = s.infer(&obs, 256, &mut [], &mut scratch).unwrap();
        *o = xs.iter().zip(y).map(|(x, &y)| (y - expert_answer(e, *x)).abs() as f64).sum::<f64>() / 256.0;
    }
    out
}

fn quiet(iterations: usize) -> RunnerConfig {
    RunnerConfig { max_iterations: Some(iterations), progress: false, save_interval: 1000, ..RunnerConfig::default() }
}

fn bits(s: &Student) -> Vec<(String, Vec<u32>)> {
    let mut v = Vec::new();
    s.visit("", &mut |n, p| v.push((n.to_string(), p.value.data().iter().map(|x| x.to_bits()).collect())));
    v
}

#[test]
fn labelling_runs_each_expert_once_on_its_envs() {
    let mut t = ConstExperts { calls: RefCell::new(Vec::new()) };
    let experts = [0, 2, 1, 2, 0];
    let obs = [0.5, 1.5, 2.5, 3.5, 4.5];
    let mut out = [0.0; 10];
    label_by_expert(&mut t, &obs, &experts, &mut out).unwrap();
    assert_eq!(out, [10.0, 0.5, 30.0, 1.5, 20.0, 2.5, 30.0, 3.5, 10.0, 4.5]);
    assert_eq!(*t.calls.borrow(), vec![(0, vec![0, 4]), (1, vec![2]), (2, vec![1, 3])]);
    let e = label_by_expert(&mut t, &obs, &[0, 1, 3, 0, 0], &mut out).unwrap_err().to_string();
    assert!(e.contains("env 2") && e.contains("expert 3"), "{e}");
}

#[test]
fn dagger_labels_come_from_each_envs_expert_and_beta_drives_whole_episodes() {
    // every state is labelled by the expert its terrain names, whoever acts
    let mut env = terrain_env(6, 1);
    let cfg = DistillConfig { teacher_act_prob: TeacherActProb::Constant { value: 0.5 }, ..small_config() };
    let mut d = Distillation::new(cfg, 3, 1, 6, 2).unwrap();
    let mut t = LinearExperts;
    d.reset_episodes(&mut t);
    let mut drove = [0usize; 2];
    for _ in 0..8 {
        let before = d.teacher_drives.clone();
        let obs = env.obs().to_vec();
        let actions = d.act(env.obs(), env.teacher_obs(), env.expert_indices().unwrap(), &mut t).unwrap().to_vec();
        for i in 0..6 {
            let o = &obs[i * 3..(i + 1) * 3];
            let label = expert_answer(o[0] as usize, [o[1], o[2]]);
            assert_eq!(d.roll_labels[d.step * 6 + i], label, "label of env {i}");
            if before[i] {
                assert_eq!(actions[i], label, "teacher-driven env {i} acts with the label");
            }
            drove[before[i] as usize] += 1;
        }
        env.step(&actions).unwrap();
        let dones: Vec<bool> = env.has_final().to_vec();
        d.process_env_step(&dones, &mut t).unwrap();
        for i in 0..6 {
            if !dones[i] {
                assert_eq!(d.teacher_drives[i], before[i], "the driver changes only at an episode reset");
            }
        }
    }
    assert!(drove[0] > 0 && drove[1] > 0, "p = 0.5 gave both drivers: {drove:?}");
    let stats = d.update().unwrap();
    assert_eq!(stats.beta, 0.5);
    assert!((stats.teacher_fraction - drove[1] as f64 / 48.0).abs() < 1e-12);
}

#[test]
fn beta_schedules_have_their_values() {
    let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    let lin = TeacherActProb::Linear { scale: 100.0 };
    close(lin.at(0), 1.0);
    close(lin.at(50), 0.5);
    close(lin.at(150), 0.0);
    let exp = TeacherActProb::Exp { scale: 2.0 };
    close(exp.at(0), 1.0);
    close(exp.at(3), 0.125);
    let tanh = TeacherActProb::Tanh { scale: 10.0 };
    close(tanh.at(0), 0.5 * (1.0 + 1f64.tanh()));
    close(tanh.at(10), 0.5);
    close(tanh.at(20), 0.5 * (1.0 - 1f64.tanh()));
    close(TeacherActProb::Constant { value: 0.3 }.at(7), 0.3);
    // p = 1: the teacher drives every episode; p = 0: never
    for (p, want) in [(1.0, true), (0.0, false)] {
        let cfg = DistillConfig { teacher_act_prob: TeacherActProb::Constant { value: p }, ..small_config() };
        let d = Distillation::new(cfg, 3, 1, 5, 2).unwrap();
        assert!(d.teacher_drives.iter().all(|&x| x == want));
    }
}

#[test]
fn aggregate_buffer_is_bounded_and_drops_the_oldest() {
    let mut b = AggregateBuffer::new(10, 3);
    assert_eq!(b.capacity_chunks(), 3);
    for k in 0..7 {
        b.push(Chunk { iteration: k, env: 0, obs: vec![], labels: vec![], dones: vec![], experts: vec![], state0: vec![] });
        assert!(b.len() <= 3 && b.transitions() <= 10);
    }
    assert_eq!(b.chunks().map(|c| c.iteration).collect::<Vec<_>>(), [4, 5, 6]);
    assert_eq!(b.dropped(), 4);

    // in the learner: 3 envs × 4 steps, room for 29 transitions = 7 chunks
    let cfg = DistillConfig { num_steps_per_env: 4, buffer_capacity: 29, ..small_config() };
    let mut d = Distillation::new(cfg, 3, 1, 3, 2).unwrap();
    let mut env = terrain_env(3, 1);
    for it in 1..=5 {
        learn(&mut d, &mut env, &mut LinearExperts, &quiet(it)).unwrap();
        assert!(d.buffer.len() <= 7 && d.buffer.transitions() <= 29, "iteration {it}: {}", d.buffer.len());
        assert_eq!(d.buffer.len(), (3 * it).min(7));
    }
    let kept: Vec<(usize, usize)> = d.buffer.chunks().map(|c| (c.iteration, c.env)).collect();
    assert_eq!(kept, [(2, 2), (3, 0), (3, 1), (3, 2), (4, 0), (4, 1), (4, 2)]);
    // a chunk holds its env's steps in order: rows of a later step are later draws
    let c = d.buffer.chunks().last().unwrap();
    assert_eq!((c.obs.len(), c.labels.len(), c.dones.len()), (12, 4, 4));
    for k in 0..4 {
        let o = &c.obs[k * 3..(k + 1) * 3];
        assert_eq!(c.labels[k], expert_answer(c.experts[k], [o[1], o[2]]));
    }
    let small = DistillConfig { buffer_capacity: 10, ..small_config() };
    match Distillation::new(small, 3, 1, 3, 2) {
        Err(Error::Config { field, .. }) => assert_eq!(field, "distill.buffer_capacity"),
        other => panic!("{:?}", other.err()),
    }
}

fn image_student(rnn: Option<RnnKind>) -> Student {
    let images = ImageInput {
        count: 2,
        encoder: ConvEncoderConfig {
            in_channels: 1,
            height: 8,
            width: 8,
            channels: vec![4],
            kernels: vec![3],
            strides: vec![2],
            hidden: vec![16],
            latent: 6,
            ..ConvEncoderConfig::default()
        },
    };
    let cfg = StudentConfig {
        student_hidden_dims: vec![16, 16],
        rnn_type: rnn,
        rnn_hidden_dim: 12,
        images: Some(images),
        student_obs_normalization: true,
        ..StudentConfig::default()
    };
    let mut s = Student::new(cfg, 3 + 2 * 64, 2, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let batch: Vec<f32> = (0..20 * 3).map(|_| rng.random_range(-2.0..3.0)).collect();
    s.obs_normalizer.as_mut().unwrap().update(&batch, 20).unwrap();
    s
}

fn random_obs(rows: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..rows * dim).map(|_| rng.random_range(-1.0..1.0)).collect()
}

#[test]
fn infer_and_tape_agree_with_images_and_recurrence() {
    for rnn in [None, Some(RnnKind::Lstm), Some(RnnKind::Gru)] {
        let s = image_student(rnn);
        assert_eq!(s.proprio_dim, 3);
        let (steps, b) = (4, 3);
        let obs = random_obs(steps * b, s.obs_dim, 7);
        let ss = s.state_size();
        let mut state = random_obs(b, ss, 8);
        let state0 = state.clone();
        // a done of env 1 after step 1: its state is zeroed before step 2
        let resets: Vec<bool> = (0..steps * b).map(|r| r == 2 * b + 1).collect();
        let mut scratch = StudentScratch::default();
        let mut want = Vec::new();
        for t in 0..steps {
            if t == 2 && ss > 0 {
                state[ss..2 * ss].iter_mut().for_each(|v| *v = 0.0);
            }
            want.extend_from_slice(s.infer(&obs[t * b * s.obs_dim..(t + 1) * b * s.obs_dim], b, &mut state, &mut scratch).unwrap());
        }
        let mut tape = Tape::new();
        let seq = Seq { steps, batch: b, state0: &state0, resets: &resets };
        let (mean, fin) = s.forward_tape(&mut tape, &obs, Some(&seq)).unwrap();
        let got = tape.value(mean).data();
        assert_eq!(got.len(), want.len());
        let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "{rnn:?}: tape vs infer differ by {worst}");
        if let Some(f) = fin {
            let worst = tape.value(f).data().iter().zip(&state).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "{rnn:?}: final states differ by {worst}");
        }
    }
}

#[test]
fn recurrent_state_is_reset_at_episode_ends() {
    // a done in the middle makes the following outputs exactly those of a fresh start
    let cfg = DistillConfig {
        student: StudentConfig {
            student_hidden_dims: vec![16],
            rnn_type: Some(RnnKind::Lstm),
            rnn_hidden_dim: 8,
            ..StudentConfig::default()
        },
        action_noise_std: 0.0,
        ..small_config()
    };
    let mut t = LinearExperts;
    let obs = random_obs(6 * 2, 3, 11);
    let teacher_obs: Vec<f32> = obs.chunks_exact(3).flat_map(|o| [o[1], o[2]]).collect();
    let run = |dones_at: Option<usize>, from: usize, t: &mut LinearExperts| -> Vec<f32> {
        let mut d = Distillation::new(cfg.clone(), 3, 1, 2, 2).unwrap();
        let mut out = Vec::new();
        for k in from..6 {
            let a = d.act(&obs[k * 6..(k + 1) * 6], &teacher_obs[k * 4..(k + 1) * 4], &[0, 1], t).unwrap();
            out.push(a.to_vec());
            d.process_env_step(&[dones_at == Some(k), false], t).unwrap();
        }
        out.concat()
    };
    let with_done = run(Some(2), 0, &mut t);
    let without = run(None, 0, &mut t);
    let fresh = run(None, 3, &mut t);
    // env 0 (even entries) after the done = env 0 of a run started fresh at step 3
    for k in 3..6 {
        assert_eq!(with_done[2 * k].to_bits(), fresh[2 * (k - 3)].to_bits(), "step {k}");
        assert_ne!(with_done[2 * k], without[2 * k], "the memory mattered at step {k}");
        // env 1 never ended: unchanged by env 0's done
        assert_eq!(with_done[2 * k + 1].to_bits(), without[2 * k + 1].to_bits());
    }
    assert_eq!(with_done[..6], without[..6]);
}

#[test]
fn distillation_learns_a_toy_two_expert_problem() {
    let n = 32;
    let mut env = terrain_env(n, 1);
    let mut d = Distillation::new(small_config(), 3, 1, n, 2).unwrap();
    let before = student_error(&d.student);
    let dir = std::env::temp_dir().join(format!("legged-rl-distill-{}", std::process::id()));
    let rc = RunnerConfig { out_dir: Some(dir.clone()), task: "toy".into(), save_interval: 20, ..quiet(60) };
    let summary = learn(&mut d, &mut env, &mut LinearExperts, &rc).unwrap();
    let after = student_error(&d.student);
    eprintln!("toy per-expert |error| before {before:?}, after {after:?}");
    for e in 0..2 {
        assert!(after[e] < 0.05, "expert {e}: error {} after distillation", after[e]);
        assert!(after[e] < 0.1 * before[e], "expert {e}: {} → {}", before[e], after[e]);
    }
    // metrics.csv: one row per iteration, the loss falls
    let run = summary.run_dir.unwrap();
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 61);
    let col = lines[0].split(',').position(|c| c == "loss").unwrap();
    let loss = |l: &str| l.split(',').nth(col).unwrap().parse::<f64>().unwrap();
    let (first, last) = (loss(lines[1]), loss(lines[60]));
    eprintln!("toy loss {first} → {last}");
    assert!(last < 0.01 * first, "loss {first} → {last}");
    assert!(lines[0].ends_with("Expert/0/action_error,Expert/1/action_error"));
    for it in [20, 40, 60] {
        assert!(run.join("checkpoints").join(format!("model_{it}.safetensors")).exists());
    }
    let loaded = Student::load(run.join("checkpoints/model_60.safetensors")).unwrap();
    assert_eq!(bits(&loaded), bits(&d.student));
    std::fs::remove_dir_all(&dir).ok();
}

/// The toy terrain without the flag in the student's observation: the student cannot tell the
/// experts apart, so the best it can answer is the loss-weighted mean of their labels.
struct Blind(Terrain);

impl Env for Blind {
    fn observation_space(&self) -> Space {
        Space::uniform(2, -1.0, 1.0)
    }
    fn action_space(&self) -> Space {
        self.0.action_space()
    }
    fn teacher_space(&self) -> Option<Space> {
        self.0.teacher_space()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.0.max_episode_steps()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let mut full = [0.0; 3];
        self.0.reset_into(seed, &mut full);
        obs.copy_from_slice(&full[1..]);
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        let mut full = [0.0; 3];
        let s = self.0.step_into(action, &mut full, terms);
        obs.copy_from_slice(&full[1..]);
        s
    }
    fn teacher_obs_into(&self, out: &mut [f32]) {
        self.0.teacher_obs_into(out)
    }
    fn expert_index(&self) -> Option<usize> {
        self.0.expert_index()
    }
}

#[test]
fn expert_weights_pull_an_ambiguous_answer_toward_the_heavier_expert() {
    // both experts label the same states; the MSE optimum is (3·f₀ + 1·f₁)/4 with the weights
    // and (f₀ + f₁)/2 without them
    let n = 32;
    let train = |weights: Vec<f64>| {
        let mut env = VecEnv::new((0..n).map(|_| Blind(Terrain::new())).collect(), 3, 1).unwrap();
        let cfg = DistillConfig { expert_weights: weights, ..small_config() };
        let mut d = Distillation::new(cfg, 2, 1, n, 2).unwrap();
        learn(&mut d, &mut env, &mut LinearExperts, &quiet(60)).unwrap();
        d.student
    };
    let error_to = |s: &Student, w0: f32| {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let xs: Vec<[f32; 2]> = (0..256).map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]).collect();
        let obs: Vec<f32> = xs.iter().flatten().copied().collect();
        let y = s.infer(&obs, 256, &mut [], &mut StudentScratch::default()).unwrap().to_vec();
        let mix = |x: [f32; 2]| w0 * expert_answer(0, x) + (1.0 - w0) * expert_answer(1, x);
        xs.iter().zip(&y).map(|(x, &y)| (y - mix(*x)).abs() as f64).sum::<f64>() / 256.0
    };
    let weighted = train(vec![3.0, 1.0]);
    let plain = train(Vec::new());
    let (w_to_w, w_to_p) = (error_to(&weighted, 0.75), error_to(&weighted, 0.5));
    let (p_to_w, p_to_p) = (error_to(&plain, 0.75), error_to(&plain, 0.5));
    eprintln!("weighted student: |error| {w_to_w:.4} to the 3:1 mix, {w_to_p:.4} to 1:1; plain: {p_to_w:.4} / {p_to_p:.4}");
    // the two mixes differ by |f₀ − f₁|/4 ≈ 0.2 on average, so 0.06 separates them
    assert!(w_to_w < 0.06 && w_to_p > 0.1, "weighted: {w_to_w} to 3:1, {w_to_p} to 1:1");
    assert!(p_to_p < 0.06 && p_to_w > 0.1, "plain: {p_to_p} to 1:1, {p_to_w} to 3:1");
    // a weight list of the wrong length or a negative weight is named
    let e = Distillation::new(DistillConfig { expert_weights: vec![1.0; 3], ..small_config() }, 2, 1, n, 2).err().unwrap();
    assert!(matches!(&e, Error::Config { field, .. } if field == "distill.expert_weights"), "{e}");
    match DistillConfig::from_toml_str("expert_weights = [1.0, -2.0]") {
        Err(Error::Config { field, .. }) => assert_eq!(field, "distill.expert_weights[1]"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_recurrent_student_learns_the_toy_problem_through_bptt() {
    let n = 16;
    let mut env = terrain_env(n, 1);
    let cfg = DistillConfig {
        gradient_length: 3,
        num_mini_batches: 2,
        student: StudentConfig {
            student_hidden_dims: vec![32],
            rnn_type: Some(RnnKind::Gru),
            rnn_hidden_dim: 32,
            ..StudentConfig::default()
        },
        ..small_config()
    };
    let mut d = Distillation::new(cfg, 3, 1, n, 2).unwrap();
    learn(&mut d, &mut env, &mut LinearExperts, &quiet(1)).unwrap();
    // the collection error of iteration 0 is the initial student's, on the states it visited
    let first = d.last_stats.clone().unwrap();
    learn(&mut d, &mut env, &mut LinearExperts, &quiet(40)).unwrap();
    let last = d.last_stats.clone().unwrap();
    eprintln!(
        "recurrent toy: action error on visited states {} → {}, loss {} → {}",
        first.action_error, last.action_error, first.loss, last.loss
    );
    assert_eq!(d.iteration, 40);
    assert!(last.action_error < 0.1 && last.action_error < 0.2 * first.action_error, "{} → {}", first.action_error, last.action_error);
    assert!(last.loss < 0.05 * first.loss, "{} → {}", first.loss, last.loss);
}

#[test]
fn learn_resumes_exactly_from_its_checkpoint() {
    // a recurrent student, β draws, a buffer that drops chunks: everything a resume must carry
    let cfg = DistillConfig {
        gradient_length: 3,
        buffer_capacity: 8 * 8 * 2,
        teacher_act_prob: TeacherActProb::Exp { scale: 3.0 },
        student: StudentConfig {
            student_hidden_dims: vec![16],
            rnn_type: Some(RnnKind::Gru),
            rnn_hidden_dim: 8,
            ..StudentConfig::default()
        },
        ..small_config()
    };
    let dir = std::env::temp_dir().join(format!("legged-rl-distill-resume-{}", std::process::id()));
    let rc = |it: usize, task: &str| RunnerConfig { out_dir: Some(dir.clone()), task: task.into(), save_interval: 3, ..quiet(it) };
    let new = || (Distillation::new(cfg.clone(), 3, 1, 8, 2).unwrap(), terrain_env(8, 1));
    let (mut whole, mut env) = new();
    learn(&mut whole, &mut env, &mut LinearExperts, &rc(6, "whole")).unwrap();
    let (mut first, mut env) = new();
    let run = learn(&mut first, &mut env, &mut LinearExperts, &rc(3, "first")).unwrap().run_dir.unwrap();
    let ck = Checkpoint::load(run.join("checkpoints/model_3.safetensors")).unwrap();
    assert!(ck.contains("rollout_state"));
    let (mut resumed, mut env) = new();
    resume(&mut resumed, &mut env, &mut LinearExperts, &ck).unwrap();
    assert_eq!(resumed.iteration, 3);
    assert_eq!(resumed.buffer.len(), first.buffer.len());
    learn(&mut resumed, &mut env, &mut LinearExperts, &rc(6, "resumed")).unwrap();
    assert_eq!(bits(&resumed.student), bits(&whole.student));
    assert_eq!(resumed.student_state, whole.student_state);
    assert_eq!(resumed.last_stats.unwrap().loss.to_bits(), whole.last_stats.unwrap().loss.to_bits());
    // a checkpoint without the rollout state resumes the learner only, envs reset
    let mut bare = ck.clone();
    bare.remove("rollout_state");
    let (mut d, mut env) = new();
    resume(&mut d, &mut env, &mut LinearExperts, &bare).unwrap();
    assert_eq!((d.iteration, d.buffer.len()), (3, 0));
    learn(&mut d, &mut env, &mut LinearExperts, &rc(6, "bare")).unwrap();
    assert_ne!(bits(&d.student), bits(&whole.student), "without the rollout state the run diverges");
    // a rollout state of another learner is refused, naming the tensor
    let (mut other, mut env) = (Distillation::new(cfg.clone(), 3, 1, 4, 2).unwrap(), terrain_env(4, 1));
    let e = resume(&mut other, &mut env, &mut LinearExperts, &ck).unwrap_err().to_string();
    assert!(e.contains("rollout_state"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn same_seed_same_student_for_any_thread_count() {
    // env and update threads both vary; a feed-forward student, and a recurrent one with
    // expert weights (its update in BPTT windows, each split in gradient parts)
    let recurrent = DistillConfig {
        gradient_length: 3,
        expert_weights: vec![2.0, 0.5],
        student: StudentConfig { rnn_type: Some(RnnKind::Lstm), rnn_hidden_dim: 16, ..small_config().student },
        ..small_config()
    };
    // 40 envs: enough rows for the student's inference to be split in two parts on 2 threads
    assert_eq!(crate::algos::policy::split_rows(40), Some(16));
    for base in [small_config(), recurrent] {
        let run = |threads: usize| {
            let mut env = terrain_env(40, threads);
            let cfg = DistillConfig { teacher_act_prob: TeacherActProb::Exp { scale: 2.0 }, update_threads: threads, ..base.clone() };
            let mut d = Distillation::new(cfg, 3, 1, 40, 2).unwrap();
            learn(&mut d, &mut env, &mut LinearExperts, &quiet(3)).unwrap();
            bits(&d.student)
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
    }
}

#[test]
fn bad_config_fields_are_named() {
    let e = DistillConfig::from_toml_str("gradient_lenght = 3").unwrap_err().to_string();
    assert!(e.contains("gradient_lenght"), "{e}");
    let e = DistillConfig::from_toml_str("[student]\nrnn_typ = \"lstm\"").unwrap_err().to_string();
    assert!(e.contains("rnn_typ"), "{e}");
    for (text, field) in [
        ("gradient_length = 0", "distill.gradient_length"),
        ("learning_rate = -1.0", "distill.learning_rate"),
        ("action_noise_std = -0.1", "distill.action_noise_std"),
        ("teacher_act_prob = { type = \"exp\", scale = 0.5 }", "distill.teacher_act_prob"),
        ("teacher_act_prob = { type = \"constant\", value = 1.5 }", "distill.teacher_act_prob"),
        ("[student.images]\ncount = 0", "distill.student.images.count"),
    ] {
        match DistillConfig::from_toml_str(text) {
            Err(Error::Config { field: f, .. }) => assert_eq!(f, field, "{text}"),
            other => panic!("{text}: {other:?}"),
        }
    }
    let e = DistillConfig::from_toml_str("teacher_act_prob = { type = \"exp\", scael = 3.0 }").unwrap_err().to_string();
    assert!(e.contains("scael"), "{e}");
    let ok = DistillConfig::from_toml_str(
        "loss_type = \"huber\"\nmax_grad_norm = 1.0\nteacher_act_prob = { type = \"tanh\", scale = 2000.0 }\n[student]\nrnn_type = \"lstm\"\n",
    )
    .unwrap();
    assert_eq!(ok.teacher_act_prob, TeacherActProb::Tanh { scale: 2000.0 });
    assert_eq!((ok.loss_type, ok.student.rnn_type), (LossType::Huber, Some(RnnKind::Lstm)));
    // round trip through TOML
    let back = DistillConfig::from_toml_str(&toml::to_string(&ok).unwrap()).unwrap();
    assert_eq!(back, ok);
}

#[test]
fn student_save_load_round_trip_is_bit_exact() {
    let s = image_student(Some(RnnKind::Lstm));
    let path = std::env::temp_dir().join(format!("legged-rl-student-{}.safetensors", std::process::id()));
    s.save(&path).unwrap();
    let l = Student::load(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(bits(&l), bits(&s));
    let (a, b) = (s.obs_normalizer.as_ref().unwrap(), l.obs_normalizer.as_ref().unwrap());
    assert_eq!((a.mean(), a.var(), a.count()), (b.mean(), b.var(), b.count()));
    let obs = random_obs(3, s.obs_dim, 4);
    let (mut s1, mut s2) = (vec![0.0; 3 * s.state_size()], vec![0.0; 3 * s.state_size()]);
    let y1 = s.infer(&obs, 3, &mut s1, &mut StudentScratch::default()).unwrap().to_vec();
    let y2 = l.infer(&obs, 3, &mut s2, &mut StudentScratch::default()).unwrap().to_vec();
    assert_eq!(y1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), y2.iter().map(|v| v.to_bits()).collect::<Vec<_>>());

    // the learner's checkpoint restores student, optimizer and iteration
    let mut d = Distillation::new(small_config(), 3, 1, 4, 2).unwrap();
    learn(&mut d, &mut terrain_env(4, 1), &mut LinearExperts, &quiet(2)).unwrap();
    let ck = Checkpoint::from_bytes(&d.checkpoint().to_bytes().unwrap()).unwrap();
    let mut e = Distillation::new(small_config(), 3, 1, 4, 2).unwrap();
    e.restore(&ck).unwrap();
    assert_eq!((e.iteration, bits(&e.student)), (2, bits(&d.student)));
    assert_eq!(bits(&Student::from_checkpoint(&ck).unwrap()), bits(&d.student));
}

#[test]
fn student_becomes_the_actor_of_a_ppo_fine_tune() {
    for rnn in [None, Some(RnnKind::Lstm)] {
        let scfg = StudentConfig { student_hidden_dims: vec![32, 16], rnn_type: rnn, rnn_hidden_dim: 8, ..StudentConfig::default() };
        let s = Student::new(scfg, 3, 2, &mut ChaCha8Rng::seed_from_u64(4)).unwrap();
        let pcfg = PpoConfig { actor_hidden_dims: vec![32, 16], rnn_type: rnn, rnn_hidden_dim: 8, ..PpoConfig::default() };
        let mut ac = ActorCritic::new(3, None, ActionKind::Continuous(2), &pcfg, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        s.copy_into_actor(&mut ac).unwrap();
        let obs = random_obs(5, 3, 1);
        let ss = s.state_size();
        let (mut st1, mut st2) = (vec![0.0; 5 * ss], vec![0.0; 5 * ss]);
        for _ in 0..3 {
            let y1 = s.infer(&obs, 5, &mut st1, &mut StudentScratch::default()).unwrap().to_vec();
            let y2 = ac.actor_infer(&obs, 5, &mut st2, &mut InferScratch::default()).unwrap().to_vec();
            assert_eq!(y1, y2, "{rnn:?}");
        }
    }
    let mut ac = ActorCritic::new(3, None, ActionKind::Continuous(2), &PpoConfig::default(), &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
    let s =
        Student::new(StudentConfig { student_hidden_dims: vec![8], ..StudentConfig::default() }, 3, 2, &mut ChaCha8Rng::seed_from_u64(4))
            .unwrap();
    let e = s.copy_into_actor(&mut ac).unwrap_err().to_string();
    assert!(e.contains("actor.layers"), "{e}");
}

#[test]
fn an_image_student_becomes_a_ppo_actor_with_actor_images() {
    use crate::algos::policy::Seq;
    let mut student = image_student(Some(RnnKind::Lstm));
    student.obs_normalizer = None; // an actor with images reads raw proprio values
    let pcfg = PpoConfig {
        actor_hidden_dims: vec![16, 16],
        critic_hidden_dims: vec![8],
        rnn_type: Some(RnnKind::Lstm),
        rnn_hidden_dim: 12,
        actor_images: student.config.images.clone(),
        ..PpoConfig::default()
    };
    pcfg.validate(4).unwrap();
    // the critic reads a 5-value privileged observation (no images)
    let mut ac = ActorCritic::new(student.obs_dim, Some(5), ActionKind::Continuous(2), &pcfg, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
    assert_eq!(ac.critic_dim, 5);
    student.copy_into_actor(&mut ac).unwrap();
    let (steps, b) = (3, 4);
    let obs = random_obs(steps * b, student.obs_dim, 5);
    let ss = student.state_size();
    let (mut s1, mut s2) = (vec![0.0; b * ss], vec![0.0; b * ss]);
    let mut by_step = Vec::new();
    for t in 0..steps {
        let o = &obs[t * b * student.obs_dim..(t + 1) * b * student.obs_dim];
        let y1 = student.infer(o, b, &mut s1, &mut StudentScratch::default()).unwrap().to_vec();
        let y2 = ac.actor_infer(o, b, &mut s2, &mut InferScratch::default()).unwrap().to_vec();
        assert_eq!(y1, y2, "step {t}");
        by_step.extend(y2);
    }
    // the PPO update's tape path computes the same sequence
    let resets = vec![false; steps * b];
    let state0 = vec![0.0; b * ss];
    let seq = Seq { steps, batch: b, state0: &state0, resets: &resets };
    let mut tape = Tape::new();
    let y = ac.actor_tape(&mut tape, obs.clone(), Some(&seq)).unwrap();
    for (a, t) in tape.value(y).data().iter().zip(&by_step) {
        assert!((a - t).abs() < 1e-5, "{a} vs {t}");
    }
    // the encoder's parameters are named as the student's and train with the actor
    let mut names = Vec::new();
    ac.visit("", &mut |n, _| names.push(n.to_string()));
    assert!(names.iter().any(|n| n.starts_with("encoder.convs.0")), "{names:?}");
    // images with a normalizer are refused, naming the field
    let bad = PpoConfig { empirical_normalization: true, ..pcfg };
    match bad.validate(4) {
        Err(Error::Config { field, .. }) => assert_eq!(field, "ppo.actor_images"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn expert_set_labels_with_each_checkpoints_actor() {
    use crate::algos::{Runner, TrainConfig};
    use crate::envs::classic::Pendulum;
    let dir = std::env::temp_dir().join(format!("legged-rl-experts-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut paths = Vec::new();
    let mut actors = Vec::new();
    for k in 0..2u64 {
        let mut cfg = TrainConfig::default();
        cfg.runner.num_envs = 2;
        cfg.runner.seed = k;
        cfg.ppo.actor_hidden_dims = vec![8];
        cfg.ppo.critic_hidden_dims = vec![8];
        cfg.ppo.empirical_normalization = true;
        cfg.ppo.num_mini_batches = 1;
        if k == 1 {
            cfg.ppo.rnn_type = Some(RnnKind::Gru);
            cfg.ppo.rnn_hidden_dim = 4;
        }
        let mut r = Runner::new(cfg, |_| Pendulum::new()).unwrap();
        r.iterate(Instant::now()).unwrap(); // the normalizer moves away from the identity
        let p = dir.join(format!("expert_{k}.safetensors"));
        r.save(&p).unwrap();
        paths.push(p);
        actors.push(r.ppo.policy.clone());
    }
    let mut set = ExpertSet::from_checkpoints(&paths, 4).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!((set.num_experts(), Teacher::obs_dim(&set), Teacher::action_dim(&set)), (2, 3, 1));
    let obs = random_obs(4, 3, 5);
    let experts = [1, 0, 1, 0];
    let mut labels = [0.0; 4];
    let mut states = [vec![0.0f32; 0], vec![0.0f32; 2 * 4]];
    for step in 0..3 {
        label_by_expert(&mut set, &obs, &experts, &mut labels).unwrap();
        for (k, rows) in [(0usize, [1usize, 3]), (1, [0, 2])] {
            let x: Vec<f32> = rows.iter().flat_map(|&i| obs[i * 3..(i + 1) * 3].to_vec()).collect();
            let mut y = [0.0; 2];
            actors[k].act_deterministic(&x, 2, &mut states[k], &mut InferScratch::default(), &mut y).unwrap();
            assert_eq!([labels[rows[0]], labels[rows[1]]], y, "expert {k}, step {step}");
        }
    }
}

#[test]
fn a_saved_student_warm_starts_a_new_distillation() {
    let n = 32;
    let mut d = Distillation::new(small_config(), 3, 1, n, 2).unwrap();
    learn(&mut d, &mut terrain_env(n, 1), &mut LinearExperts, &quiet(40)).unwrap();
    let trained = student_error(&d.student);
    let path = std::env::temp_dir().join(format!("legged-rl-warm-student-{}.safetensors", std::process::id()));
    d.student.save(&path).unwrap();
    // the same learner from scratch, three iterations
    let mut g = Distillation::new(DistillConfig { seed: 6, ..small_config() }, 3, 1, n, 2).unwrap();
    learn(&mut g, &mut terrain_env(n, 1), &mut LinearExperts, &quiet(3)).unwrap();
    let fresh = student_error(&g.student);
    let mut e = Distillation::new(DistillConfig { seed: 6, ..small_config() }, 3, 1, n, 2).unwrap();
    e.init_student(Student::load(&path).unwrap()).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(bits(&e.student), bits(&d.student));
    assert_eq!(e.iteration, 0);
    // the warm-started learner goes on from the trained student, not from scratch
    learn(&mut e, &mut terrain_env(n, 1), &mut LinearExperts, &quiet(3)).unwrap();
    let warm = student_error(&e.student);
    eprintln!("toy error after 3 iterations: from scratch {fresh:?}, warm-started {warm:?} (the warm start: {trained:?})");
    for k in 0..2 {
        assert!(trained[k] < 0.1 && warm[k] < 0.5 * fresh[k], "expert {k}: scratch {fresh:?} trained {trained:?} warm {warm:?}");
    }
    // refused: after an update, another architecture, another observation width
    let err = e.init_student(d.student.clone()).unwrap_err().to_string();
    assert!(err.contains("3 updates"), "{err}");
    let mut f = Distillation::new(small_config(), 3, 1, n, 2).unwrap();
    let other = StudentConfig { student_hidden_dims: vec![32], ..StudentConfig::default() };
    let err = f.init_student(Student::new(other, 3, 1, &mut ChaCha8Rng::seed_from_u64(1)).unwrap()).unwrap_err().to_string();
    assert!(err.contains("student_hidden_dims: [32]") && err.contains("distill.student"), "{err}");
    let wide = Student::new(small_config().student, 4, 1, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    let err = f.init_student(wide).unwrap_err().to_string();
    assert!(err.contains("reads 4 values"), "{err}");
}
