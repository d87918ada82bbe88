//! `cargo bench --features mpi --bench mpi`: data-parallel figures on this machine, one JSON
//! object per line. Run by cargo, the binary launches itself under `mpirun --oversubscribe`
//! (1 and 2 ranks); `cargo bench --features mpi --bench mpi -- NAME` runs only the figures
//! whose name contains NAME.
//!
//! - `allreduce_s`: median seconds of one f32 sum all-reduce of `bytes` over 2 ranks
//!   (loopback, shared memory), for sizes from 1 KB to 16 MB and for each task's policy
//!   gradient (the buffer PPO reduces after every minibatch);
//! - `allreduce_bytes_per_iteration`: what one PPO iteration of each task's recipe reduces;
//! - `dp_steps_per_s`: policy steps per second of the walk recipe (256 envs per rank × 24
//!   steps, one thread per rank) with 1 and 2 ranks, and their ratio `dp_speedup`.

use legged_rl::algos::{Comm, MpiComm, PpoConfig, Runner, TrainConfig};
use legged_rl::envs::Env;
use legged_rl::envs::legged::{LeggedEnv, Task};
use legged_rl::envs::tasks::{box_climb::BoxClimb, stairs::Stairs, stand_up::StandUp, walk::Walk};
use legged_rl::nets::{Activation, Module};
use std::process::Command;
use std::sync::Arc;
use std::time::Instant;

fn line(bench: &str, value: f64, unit: &str, extra: &str) {
    println!("{{\"bench\": \"{bench}\", \"value\": {value:.6e}, \"unit\": \"{unit}\"{extra}}}");
}

/// The examples' recipe (`examples/common/legged.rs`): Isaac Lab's rough/flat PPO sizes.
fn recipe(num_envs: usize) -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.progress = false;
    c.runner.num_envs = num_envs;
    c.runner.threads = 1;
    c.runner.save_interval = 1000;
    c.ppo = PpoConfig {
        num_steps_per_env: 24,
        actor_hidden_dims: vec![128, 128, 128],
        critic_hidden_dims: vec![128, 128, 128],
        activation: Activation::Elu,
        update_threads: 1,
        ..PpoConfig::default()
    };
    c
}

/// (parameters, f32 gradient bytes, bytes all-reduced per iteration) of a task's policy.
fn task_bytes<T: Task>() -> (usize, usize, usize) {
    let env = LeggedEnv::<T>::new(T::default_config()).expect("task env");
    let c = recipe(1);
    let p = legged_rl::algos::Ppo::new(
        c.ppo.clone(),
        env.observation_space().dim(),
        env.privileged_space().map(|s| s.dim()),
        legged_rl::algos::ActionKind::from_space(&env.action_space()).expect("action"),
        4,
        0,
    )
    .expect("ppo");
    let params: usize = p.policy.named_tensors().iter().map(|(_, t)| t.len()).sum();
    let grad = 4 * params;
    let updates = c.ppo.num_learning_epochs * c.ppo.num_mini_batches;
    // per minibatch: the gradient and 6 f64 statistics; per iteration: advantage mean/var
    // (3 f64), the normalizers are off in the recipe, the parameter hash (8 bytes a rank),
    // the episode means (3 + terms + metrics f64, under 1 KB)
    let per_iteration = updates * (grad + 6 * 8) + 3 * 8 + 8 + 1024;
    (params, grad, per_iteration)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn allreduce_s(comm: &dyn Comm, bytes: usize) -> f64 {
    let mut buf = vec![1.0f32; bytes / 4];
    let reps = (64 << 20) / bytes.max(1024);
    let reps = reps.clamp(5, 200);
    for _ in 0..3 {
        comm.all_reduce_sum_f32(&mut buf).unwrap();
    }
    let times: Vec<f64> = (0..reps)
        .map(|_| {
            comm.all_gather_u64(0).unwrap(); // line the ranks up
            let t = Instant::now();
            comm.all_reduce_sum_f32(&mut buf).unwrap();
            t.elapsed().as_secs_f64()
        })
        .collect();
    median(times)
}

/// One rank: the figures of `part` ("allreduce" or "throughput").
fn rank(part: &str) {
    let (_universe, comm) = MpiComm::init().expect("MPI init");
    let ranks = comm.size();
    let comm: Arc<dyn Comm> = Arc::new(comm);
    let root = comm.rank() == 0;
    if part == "allreduce" {
        let mut sizes: Vec<(String, usize)> =
            [1usize << 10, 16 << 10, 256 << 10, 1 << 20, 4 << 20, 16 << 20].iter().map(|&b| (String::new(), b)).collect();
        for (task, b) in [
            ("walk", task_bytes::<Walk>()),
            ("stairs", task_bytes::<Stairs>()),
            ("box_climb", task_bytes::<BoxClimb>()),
            ("stand_up", task_bytes::<StandUp>()),
        ] {
            if root {
                let extra = format!(", \"task\": \"{task}\", \"params\": {}, \"gradient_bytes\": {}", b.0, b.1);
                line("allreduce_bytes_per_iteration", b.2 as f64, "bytes", &extra);
            }
            sizes.push((task.to_string(), b.1));
        }
        for (task, bytes) in sizes {
            let s = allreduce_s(comm.as_ref(), bytes);
            if root {
                let t = if task.is_empty() { String::new() } else { format!(", \"task\": \"{task}\"") };
                line("allreduce_s", s, "s", &format!(", \"bytes\": {bytes}, \"ranks\": {ranks}{t}"));
            }
        }
    } else {
        let mut r = Runner::new_distributed(recipe(256), comm.clone(), |i| {
            LeggedEnv::<Walk>::with_index(Walk::default_config(), i).expect("walk env")
        })
        .expect("runner");
        let t0 = Instant::now();
        r.iterate(t0).unwrap(); // warm-up (first env reset, allocations)
        let iters = 6;
        let t = Instant::now();
        for _ in 0..iters {
            r.iterate(t0).unwrap();
        }
        let s = t.elapsed().as_secs_f64();
        if root {
            let steps = (iters * 256 * ranks * 24) as f64;
            line("dp_steps_per_s", steps / s, "steps/s", &format!(", \"ranks\": {ranks}, \"envs_per_rank\": 256, \"threads_per_rank\": 1"));
        }
    }
}

fn launch(np: usize, part: &str) -> Vec<String> {
    let out = Command::new("mpirun")
        .args(["--oversubscribe", "-np", &np.to_string()])
        .arg(std::env::current_exe().expect("own path"))
        .arg(part)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
        .output()
        .expect("mpirun not found: install OpenMPI (Debian: openmpi-bin libopenmpi-dev)");
    if !out.status.success() {
        eprintln!("{}", String::from_utf8_lossy(&out.stderr));
        panic!("mpirun -np {np} {part} failed");
    }
    String::from_utf8_lossy(&out.stdout).lines().filter(|l| l.starts_with('{')).map(String::from).collect()
}

fn main() {
    if std::env::var_os("OMPI_COMM_WORLD_RANK").is_some() {
        rank(&std::env::args().nth(1).unwrap_or_default());
        return;
    }
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let wanted = |name: &str| args.is_empty() || args.iter().any(|a| name.contains(a.as_str()));
    if wanted("allreduce_s") || wanted("allreduce_bytes_per_iteration") {
        launch(2, "allreduce").iter().for_each(|l| println!("{l}"));
    }
    if wanted("dp_steps_per_s") || wanted("dp_speedup") {
        let value = |l: &str| l.split("\"value\": ").nth(1).and_then(|v| v.split(',').next()).and_then(|v| v.trim().parse::<f64>().ok());
        let one = launch(1, "throughput");
        let two = launch(2, "throughput");
        one.iter().chain(&two).for_each(|l| println!("{l}"));
        if let (Some(a), Some(b)) = (one.first().and_then(|l| value(l)), two.first().and_then(|l| value(l))) {
            line("dp_speedup", b / a, "x", ", \"ranks\": 2, \"against\": \"1 rank × 1 thread\"");
        }
    }
}
