//! Online TD-MPC2 training over a vector of envs: seed phase of random actions, then one
//! batched MPPI plan per step for all envs and `utd_ratio` updates per transition;
//! `metrics.csv`, checkpoints with exact resume, and evaluation.

use super::{ReplayBuffer, TdMpc2, TdMpc2Config, UpdateStats};
use crate::envs::{Env, Space, VecEnv};
use crate::nets::{AnyTensor, Checkpoint};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The result of [`Trainer::train`].
#[derive(Clone, Debug, PartialEq)]
pub struct TdMpc2Summary {
    pub steps: u64,
    pub updates: u64,
    pub episodes: u64,
    /// Mean return of the last (up to 100) finished training episodes.
    pub mean_return: f64,
    pub wall_seconds: f64,
    pub steps_per_s: f64,
}

/// TD-MPC2 with its vector env, replay buffer and counters.
pub struct Trainer<E: Env> {
    pub agent: TdMpc2,
    pub venv: VecEnv<E>,
    pub buffer: ReplayBuffer,
    /// Transitions collected so far, over all envs.
    pub steps: u64,
    /// Random-action transitions before learning starts.
    pub seed_steps: u64,
    pretrained: bool,
    /// Fractional updates owed (`utd_ratio` × transitions not yet served).
    owed: f64,
    /// Per env: its episode began with the current observation.
    first: Vec<bool>,
    /// Per action value: `(offset, half range)` of the env's bounds, `(0, 1)` when unbounded.
    act_map: Vec<(f32, f32)>,
    /// Mean of the update figures since the last metrics row, and their count.
    acc: ([f64; 10], u64),
    /// Seconds trained before this process (from a resumed checkpoint).
    wall_before: f64,
}

/// Per action value `(offset, half range)` mapping `[−1, 1]` onto the env's box, intersected
/// with `[−bound, bound]` when a bound is given (an infinite side without a bound: ±1).
fn action_map(space: &Space, bound: Option<f32>) -> Result<Vec<(f32, f32)>> {
    let b = bound.unwrap_or(f32::INFINITY);
    match space {
        Space::Box { low, high } => Ok(low
            .iter()
            .zip(high)
            .map(|(&l, &h)| {
                let (l, h) = (l.max(-b), h.min(b));
                if l.is_finite() && h.is_finite() { (0.5 * (l + h), 0.5 * (h - l)) } else { (0.0, 1.0) }
            })
            .collect()),
        Space::Discrete(_) => Err(Error::Unsupported("TD-MPC2 needs a continuous (Box) action space".into())),
    }
}

/// The env's actions `[N, A]` for the agent's `a ∈ [−1, 1]` under `map` ([`action_map`]).
fn to_env(map: &[(f32, f32)], a: &[f32]) -> Vec<f32> {
    a.iter().enumerate().map(|(i, &v)| map[i % map.len()].0 + map[i % map.len()].1 * v).collect()
}

impl<E: Env> Trainer<E> {
    /// Builds the agent for `envs` (seeded `seed`; `threads` step the envs).
    pub fn new(cfg: TdMpc2Config, envs: Vec<E>, seed: u64, threads: usize) -> Result<Self> {
        let venv = VecEnv::new(envs, seed, threads)?;
        let (od, ad) = (venv.obs_dim(), venv.act_dim());
        let act_map = action_map(venv.action_space(), cfg.action_bound)?;
        let limit = venv.max_episode_steps();
        let seed_steps = cfg.seed_steps.unwrap_or_else(|| 1000.max(5 * limit.unwrap_or(200))) as u64;
        let buffer = ReplayBuffer::new(venv.num_envs(), cfg.buffer_size, od, ad);
        let agent = TdMpc2::new(cfg, od, ad, limit, seed)?;
        let n = venv.num_envs();
        Ok(Trainer {
            agent,
            venv,
            buffer,
            steps: 0,
            seed_steps,
            pretrained: false,
            owed: 0.0,
            first: vec![true; n],
            act_map,
            acc: ([0.0; 10], 0),
            wall_before: 0.0,
        })
    }

    /// One step of every env (random actions in the seed phase, else MPPI with exploration
    /// noise), its transitions stored, then the updates due: `seed_steps` at once when the seed
    /// phase ends, `utd_ratio` per transition after it. Returns the mean update figures of
    /// this step, if any update ran.
    pub fn step(&mut self) -> Result<Option<UpdateStats>> {
        let (n, od, ad) = (self.venv.num_envs(), self.venv.obs_dim(), self.venv.act_dim());
        let obs = self.venv.obs().to_vec();
        let actions: Vec<f32> = if self.steps < self.seed_steps {
            (0..n * ad).map(|_| self.agent.rng.random_range(-1.0f32..=1.0)).collect()
        } else {
            self.agent.plan(&obs, &self.first, true)
        };
        let env_actions = to_env(&self.act_map, &actions);
        self.venv.step(&env_actions)?;
        for e in 0..n {
            let done = self.venv.has_final()[e];
            self.first[e] = done;
            if self.venv.failed()[e] {
                // a blown-up simulation leaves no next observation: end the stored episode
                self.buffer.mark_done(e);
                continue;
            }
            let next = if done { &self.venv.final_obs()[e * od..(e + 1) * od] } else { &self.venv.obs()[e * od..(e + 1) * od] };
            let o = &obs[e * od..(e + 1) * od];
            self.buffer.push(e, o, &actions[e * ad..(e + 1) * ad], self.venv.rewards()[e], self.venv.terminated()[e], done, next);
        }
        self.steps += n as u64;
        if self.steps < self.seed_steps {
            return Ok(None);
        }
        let updates = if self.pretrained {
            self.owed += n as f64 * self.agent.cfg.utd_ratio;
            let k = self.owed.floor();
            self.owed -= k;
            k as u64
        } else {
            self.pretrained = true;
            self.seed_steps
        };
        let mut sum = [0.0f64; 10];
        for _ in 0..updates {
            let batch = self.buffer.sample(self.agent.cfg.batch_size, self.agent.cfg.horizon, &mut self.agent.rng)?;
            let st = self.agent.update(&batch)?;
            sum.iter_mut().zip(st.values()).for_each(|(s, v)| *s += v);
        }
        if updates == 0 {
            return Ok(None);
        }
        self.acc.0.iter_mut().zip(sum).for_each(|(a, s)| *a += s);
        self.acc.1 += updates;
        Ok(Some(UpdateStats::from_values(sum.map(|s| s / updates as f64))))
    }

    /// Trains until `total_steps` transitions (counting those before a resume). With `out`,
    /// writes `metrics.csv` there (a row every `log_every` transitions: step, wall time,
    /// updates, episodes, mean return and length of the last 100 episodes, steps/s and the
    /// mean update figures since the previous row) and `checkpoints/model_<step>.safetensors`
    /// every `save_every` transitions and at the end.
    pub fn train(&mut self, total_steps: u64, out: Option<&Path>, log_every: u64, save_every: u64) -> Result<TdMpc2Summary> {
        let t0 = std::time::Instant::now();
        let start_steps = self.steps;
        let mut csv = match out {
            Some(dir) => {
                std::fs::create_dir_all(dir.join("checkpoints")).map_err(|e| Error::io(dir, e))?;
                let path = dir.join("metrics.csv");
                let fresh = !path.exists() || self.steps == 0;
                let f = std::fs::OpenOptions::new()
                    .create(true)
                    .append(!fresh)
                    .write(true)
                    .truncate(fresh)
                    .open(&path)
                    .map_err(|e| Error::io(&path, e))?;
                let mut w = std::io::BufWriter::new(f);
                if fresh {
                    let cols = ["step", "wall_s", "updates", "episodes", "mean_return", "mean_episode_length", "steps_per_s"];
                    writeln!(w, "{},{}", cols.join(","), UpdateStats::COLUMNS.join(",")).map_err(|e| Error::io("metrics.csv", e))?;
                }
                Some((w, dir.to_path_buf()))
            }
            None => None,
        };
        let (mut next_log, mut next_save) = (self.steps + log_every.max(1), self.steps + save_every.max(1));
        while self.steps < total_steps {
            self.step()?;
            let wall = self.wall_before + t0.elapsed().as_secs_f64();
            if let Some((w, dir)) = csv.as_mut() {
                if self.steps >= next_log || self.steps >= total_steps {
                    next_log = self.steps + log_every.max(1);
                    let log = self.venv.episodes();
                    let k = self.acc.1.max(1) as f64;
                    let sps = (self.steps - start_steps) as f64 / t0.elapsed().as_secs_f64().max(1e-9);
                    let figs: Vec<String> = self.acc.0.iter().map(|v| format!("{}", v / k)).collect();
                    writeln!(
                        w,
                        "{},{wall:.3},{},{},{},{},{sps:.1},{}",
                        self.steps,
                        self.agent.updates,
                        log.total(),
                        log.mean_return().map_or(String::new(), |v| v.to_string()),
                        log.mean_length().map_or(String::new(), |v| v.to_string()),
                        figs.join(",")
                    )
                    .and_then(|_| w.flush())
                    .map_err(|e| Error::io("metrics.csv", e))?;
                    self.acc = ([0.0; 10], 0);
                }
                if self.steps >= next_save || self.steps >= total_steps {
                    next_save = self.steps + save_every.max(1);
                    self.checkpoint(wall)?.save(dir.join("checkpoints").join(format!("model_{}.safetensors", self.steps)))?;
                }
            }
        }
        let wall = t0.elapsed().as_secs_f64();
        let log = self.venv.episodes();
        Ok(TdMpc2Summary {
            steps: self.steps,
            updates: self.agent.updates,
            episodes: log.total(),
            mean_return: log.mean_return().unwrap_or(f64::NAN),
            wall_seconds: self.wall_before + wall,
            steps_per_s: (self.steps - start_steps) as f64 / wall.max(1e-9),
        })
    }

    /// Everything a resume needs: the agent, the replay buffer, the envs' state and the
    /// counters, plus the config (JSON) so that an evaluation can rebuild the agent.
    pub fn checkpoint(&self, wall_s: f64) -> Result<Checkpoint> {
        let mut ck = Checkpoint::new();
        self.agent.save(&mut ck)?;
        self.buffer.save(&mut ck, "tdmpc2.buffer");
        let env_state =
            self.venv.save_state()?.ok_or_else(|| Error::Unsupported("TD-MPC2 checkpoints need envs that save their state".into()))?;
        ck.insert("tdmpc2.env_state", AnyTensor::u8_vec(env_state));
        let counters = (self.steps, self.seed_steps, self.pretrained, self.owed, &self.first, wall_s);
        ck.insert("tdmpc2.trainer", AnyTensor::u8_vec(crate::envs::state::encode(&counters)?));
        let meta = serde_json::json!({ "config": self.agent.cfg, "obs_dim": self.agent.obs_dim, "act_dim": self.agent.act_dim, "discount": self.agent.discount });
        ck.insert("tdmpc2.meta", AnyTensor::u8_vec(meta.to_string().into_bytes()));
        Ok(ck)
    }

    /// Restores [`Trainer::checkpoint`] into a trainer built with the same config, env count
    /// and seed: training then continues bit for bit as if never stopped.
    pub fn restore(&mut self, ck: &Checkpoint) -> Result<()> {
        let meta = checkpoint_meta(ck)?;
        if meta.0 != self.agent.cfg || meta.1 != self.agent.obs_dim || meta.2 != self.agent.act_dim {
            return Err(Error::invalid("Trainer::restore", "the checkpoint was written with another config or env layout".to_string()));
        }
        self.agent.load(ck)?;
        self.buffer.load(ck, "tdmpc2.buffer")?;
        self.venv.load_state(ck.bytes("tdmpc2.env_state")?)?;
        let (steps, seed_steps, pretrained, owed, first, wall): (u64, u64, bool, f64, Vec<bool>, f64) =
            crate::envs::state::decode(ck.bytes("tdmpc2.trainer")?, "tdmpc2.trainer")?;
        if first.len() != self.venv.num_envs() {
            return Err(Error::invalid(
                "Trainer::restore",
                format!("the checkpoint holds {} envs, this trainer {}", first.len(), self.venv.num_envs()),
            ));
        }
        (self.steps, self.seed_steps, self.pretrained, self.owed, self.first, self.wall_before) =
            (steps, seed_steps, pretrained, owed, first, wall);
        self.acc = ([0.0; 10], 0);
        Ok(())
    }

    /// Loads a checkpoint file into this trainer (see [`Trainer::restore`]).
    pub fn load(&mut self, path: &Path) -> Result<()> {
        self.restore(&Checkpoint::load(path)?)
    }
}

/// The config, observation and action sizes stored in a TD-MPC2 checkpoint.
pub fn checkpoint_meta(ck: &Checkpoint) -> Result<(TdMpc2Config, usize, usize)> {
    let bytes = ck.bytes("tdmpc2.meta")?;
    let bad = |msg: String| Error::Format {
        path: ck.source().map_or_else(|| PathBuf::from("<checkpoint>"), Path::to_path_buf),
        location: "tdmpc2.meta".into(),
        msg,
    };
    let v: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| bad(e.to_string()))?;
    let cfg: TdMpc2Config = serde_json::from_value(v["config"].clone()).map_err(|e| bad(format!("config: {e}")))?;
    let dim = |k: &str| v[k].as_u64().map(|d| d as usize).ok_or_else(|| bad(format!("no `{k}`")));
    Ok((cfg, dim("obs_dim")?, dim("act_dim")?))
}

/// A batched deterministic acting closure for evaluations that call `policy(obs [n × obs_dim],
/// actions [n × act_dim])` on a shrinking set of envs (e.g. `walk::evaluate_sweep`): MPPI
/// without exploration noise, env actions through the same map as training; the warm start
/// restarts whenever `n` changes (the remaining envs move up in the batch). The caller saves
/// and restores the agent's RNG if training continues afterwards.
pub fn batch_policy<'a>(agent: &'a mut TdMpc2, space: &Space) -> Result<impl FnMut(&[f32], &mut [f32]) -> Result<()> + 'a> {
    let map = action_map(space, agent.cfg.action_bound)?;
    let mut last_n = usize::MAX;
    Ok(move |obs: &[f32], out: &mut [f32]| {
        let n = obs.len() / agent.obs_dim;
        let first = vec![n != last_n; n];
        last_n = n;
        let a = agent.plan(obs, &first, false);
        out.copy_from_slice(&to_env(&map, &a));
        Ok(())
    })
}

/// Returns of one episode in each of `envs` (env `i` seeded `derive_seed(seed, i)`), acting
/// by MPPI without exploration noise (or the policy prior when `mpc` is off). The agent's RNG
/// and warm start are put back afterwards, so evaluating does not change training.
pub fn evaluate_tdmpc2<E: Env>(agent: &mut TdMpc2, envs: Vec<E>, seed: u64) -> Result<Vec<f64>> {
    let saved = (agent.rng.clone(), std::mem::take(&mut agent.prev_mean));
    agent.rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x7d_3c2);
    let r = (|| {
        let mut venv = VecEnv::new(envs, seed, 1)?;
        let map = action_map(venv.action_space(), agent.cfg.action_bound)?;
        let n = venv.num_envs();
        let (mut ret, mut done, mut first) = (vec![0.0f64; n], vec![false; n], vec![true; n]);
        while done.iter().any(|d| !d) {
            let a = agent.plan(venv.obs(), &first, false);
            venv.step(&to_env(&map, &a))?;
            for e in 0..n {
                if !done[e] {
                    ret[e] += venv.rewards()[e] as f64;
                    done[e] = venv.has_final()[e];
                }
                first[e] = venv.has_final()[e];
            }
        }
        Ok(ret)
    })();
    (agent.rng, agent.prev_mean) = saved;
    r
}
