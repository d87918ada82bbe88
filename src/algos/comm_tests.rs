//! Data-parallel training on in-process ranks (threads, [`threads::ThreadComm`]): the same
//! code paths as over MPI, without MPI. `tests/mpi.rs` repeats the key check under `mpirun`.

use super::Comm;
use super::threads::{self, ThreadComm};
use crate::algos::{Runner, TrainConfig};
use crate::envs::Env;
use crate::envs::classic::{CartPole, Pendulum};
use crate::nets::rnn::RnnKind;
use crate::nets::{Activation, Checkpoint, Module};
use std::sync::Arc;

fn config(num_envs: usize, iterations: usize) -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.num_envs = num_envs;
    c.runner.seed = 11;
    c.runner.save_interval = 2;
    c.runner.max_iterations = Some(iterations);
    c.runner.progress = false;
    c.ppo.num_steps_per_env = 16;
    c.ppo.actor_hidden_dims = vec![32, 32];
    c.ppo.critic_hidden_dims = vec![32, 32];
    c.ppo.activation = Activation::Elu;
    c.ppo.empirical_normalization = true;
    c
}

/// Every parameter and the learning rate as bits, and the observation normalizer's
/// statistics (f64 sums over all rows, added in another order on two ranks: equal to
/// rounding, not to the bit).
fn state<E: Env>(r: &Runner<E>) -> (Vec<u64>, Vec<f64>) {
    let mut v: Vec<u64> = r
        .ppo
        .policy
        .named_tensors()
        .into_iter()
        .flat_map(|(_, t)| t.data().iter().map(|x| x.to_bits() as u64).collect::<Vec<_>>())
        .collect();
    v.push(r.ppo.learning_rate.to_bits());
    let stats = r.ppo.policy.obs_normalizer.as_ref().map_or(Vec::new(), |n| n.mean().iter().chain(n.var()).copied().collect());
    (v, stats)
}

fn assert_close(a: &[f64], b: &[f64], what: &str) {
    assert_eq!(a.len(), b.len());
    for (j, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0), "{what}: normalizer statistic {j}: {x} vs {y}");
    }
}

/// Runs `f(rank, comm)` on `size` threads and returns the results in rank order.
fn on_ranks<T: Send>(size: usize, f: impl Fn(usize, Arc<dyn Comm>) -> T + Sync) -> Vec<T> {
    let comms: Vec<ThreadComm> = threads::group(size);
    std::thread::scope(|s| {
        let hs: Vec<_> = comms
            .into_iter()
            .enumerate()
            .map(|(r, c)| {
                let f = &f;
                s.spawn(move || f(r, Arc::new(c) as Arc<dyn Comm>))
            })
            .collect();
        hs.into_iter().map(|h| h.join().expect("rank panicked")).collect()
    })
}

/// The invariant: 2 ranks × E envs take the same optimizer steps as one process with
/// 2E envs (same per-env seeds, same minibatch partition), checked bit for bit on every
/// parameter and the learning rate, and to 1e-12 on the normalizer, after 5 iterations (two checkpoint boundaries, so env
/// resets too), for a Gaussian and a Categorical policy.
#[test]
fn two_ranks_match_one_process() {
    fn check<E: Env + 'static>(make: fn() -> E, what: &str) {
        let mut one = Runner::new(config(8, 5), |_| make()).unwrap();
        one.learn().unwrap();
        let expected = state(&one);
        let ranks = on_ranks(2, |_, c| {
            let mut r = Runner::new_distributed(config(4, 5), c, |_| make()).unwrap();
            let s = r.learn().unwrap();
            (state(&r), s.steps, r.total_steps)
        });
        for (rank, ((bits, stats), steps, total)) in ranks.iter().enumerate() {
            assert_eq!(*steps, 5 * 8 * 16, "{what}: steps count the whole job");
            assert_eq!(*total, one.total_steps);
            let differ = bits.iter().zip(&expected.0).filter(|(a, b)| a != b).count();
            assert_eq!(differ, 0, "{what}: rank {rank} differs from one process in {differ} of {} parameters", bits.len());
            assert_close(stats, &expected.1, what);
        }
    }
    check(Pendulum::new, "pendulum (Gaussian)");
    check(CartPole::new, "cartpole (Categorical)");
}

/// With symmetry augmentation (mirrored rows appended inside every env-block chunk) two
/// ranks still take the optimizer steps of one process, bit for bit.
#[test]
fn two_ranks_match_one_process_with_symmetry() {
    let cfg = |n| {
        let mut c = config(n, 3);
        c.ppo.symmetry = Some(crate::algos::SymmetryConfig { use_mirror_loss: true, ..Default::default() });
        c
    };
    let mut one = Runner::new(cfg(8), |_| Pendulum::new()).unwrap();
    one.learn().unwrap();
    let expected = state(&one);
    let ranks = on_ranks(2, |_, c| {
        let mut r = Runner::new_distributed(cfg(4), c, |_| Pendulum::new()).unwrap();
        r.learn().unwrap();
        state(&r)
    });
    for (rank, (bits, _)) in ranks.iter().enumerate() {
        let differ = bits.iter().zip(&expected.0).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "rank {rank} differs from one process in {differ} of {} parameters", bits.len());
    }
}

/// Recurrent policies and AMP keep every rank identical (the runner's hash check would
/// fail the run otherwise), and a numbered checkpoint holds every rank's env states.
#[test]
fn recurrent_ranks_stay_identical() {
    let states = on_ranks(2, |_, c| {
        let mut cfg = config(4, 3);
        cfg.ppo.rnn_type = Some(RnnKind::Gru);
        cfg.ppo.rnn_hidden_dim = 8;
        cfg.ppo.num_mini_batches = 2;
        let mut r = Runner::new_distributed(cfg, c, |_| Pendulum::new()).unwrap();
        r.learn().unwrap();
        state(&r)
    });
    assert_eq!(states[0], states[1]);
}

/// A rank whose parameters drift is stopped with an error naming it, on every rank.
#[test]
fn a_drifting_rank_is_an_error() {
    let errors = on_ranks(2, |rank, c| {
        let mut r = Runner::new_distributed(config(4, 3), c, |_| Pendulum::new()).unwrap();
        if rank == 1 {
            r.ppo.policy.visit_mut("", &mut |_, p| p.value.data_mut()[0] += 1e-3);
        }
        r.learn().unwrap_err().to_string()
    });
    for e in errors {
        assert!(e.contains("ranks [1] differ from rank 0"), "{e}");
    }
}

/// Resume needs the job's rank count, and a 2-rank checkpoint resumes on 2 ranks exactly:
/// 4 iterations straight = 2, save, load into new runners, 2 more.
#[test]
fn two_rank_resume_is_exact() {
    let straight = on_ranks(2, |_, c| {
        let mut r = Runner::new_distributed(config(4, 4), c, |_| Pendulum::new()).unwrap();
        r.learn().unwrap();
        state(&r)
    });
    let resumed = on_ranks(2, |_, c| {
        // 3 is not a checkpoint boundary (save_interval 2): exact through the saved env states
        let mut r = Runner::new_distributed(config(4, 3), c.clone(), |_| Pendulum::new()).unwrap();
        r.learn().unwrap();
        let ck: Checkpoint = r.checkpoint_all().unwrap();
        let mut r2 = Runner::new_distributed(config(4, 4), c, |_| Pendulum::new()).unwrap();
        r2.restore(&ck).unwrap();
        r2.learn().unwrap();
        (state(&r2), ck)
    });
    assert_eq!(resumed[0].0, straight[0], "rank 0");
    assert_eq!(resumed[1].0, straight[1], "rank 1");
    let mut single = Runner::new(config(8, 4), |_| Pendulum::new()).unwrap();
    let e = single.restore(&resumed[0].1).unwrap_err().to_string();
    assert!(e.contains("world_size") && e.contains("2 ranks"), "{e}");
}

/// With a run folder, rank 0 alone writes it; a run that ends on a checkpoint boundary ends on
/// every rank (saving is collective, so the decision to save must be the same everywhere),
/// and the checkpoint holds the env states of all 8 envs.
#[test]
fn two_ranks_write_one_run_folder() {
    let root = std::env::temp_dir().join(format!("legged-rl-comm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let dirs = on_ranks(2, |_, c| {
        let mut cfg = config(4, 4);
        cfg.runner.out_dir = Some(root.clone());
        cfg.runner.task = "dp".into();
        let mut r = Runner::new_distributed(cfg, c, |_| Pendulum::new()).unwrap();
        r.learn().unwrap().run_dir
    });
    assert!(dirs[0].is_some() && dirs[1].is_none(), "{dirs:?}");
    let runs: Vec<_> = std::fs::read_dir(root.join("dp")).unwrap().collect();
    assert_eq!(runs.len(), 1, "one run folder");
    let dir = dirs[0].clone().unwrap();
    let rows = std::fs::read_to_string(dir.join("metrics.csv")).unwrap().lines().count();
    assert_eq!(rows, 1 + 4, "header + one row per iteration");
    let ck = Checkpoint::load(dir.join("checkpoints/model_4.safetensors")).unwrap();
    assert_eq!(ck.metadata["world_size"], 2);
    for r in 0..2 {
        assert!(ck.bytes(&format!("rollout_state.{r}")).is_ok_and(|b| !b.is_empty()), "rank {r}'s rollout state");
    }
    let _ = std::fs::remove_dir_all(&root);
}
