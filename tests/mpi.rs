//! Data-parallel training under real MPI on loopback (`cargo test --release --features mpi
//! --test mpi`; needs `mpirun`, e.g. Debian's openmpi-bin). This binary has its own `main`:
//! run by cargo it launches itself under `mpirun --oversubscribe -np 2` once per scenario and
//! checks what the ranks report; under `mpirun` it is one rank of that scenario.
//!
//! - `equivalence`: 2 ranks × 4 envs train 5 iterations; rank 0 also trains one process with
//!   8 envs and checks every parameter and the learning rate bit for bit, the normalizer to
//!   1e-12.
//! - `abort`: rank 1 fails after one iteration and calls `Comm::abort`; the job must end
//!   with an error, not hang with rank 0 waiting in a collective.
//! - `exit`: rank 1 exits without finalizing MPI; same expectation.

use legged_rl::algos::{Comm, MpiComm, Runner, TrainConfig};
use legged_rl::envs::classic::Pendulum;
use legged_rl::nets::{Activation, Module};
use std::process::{Command, ExitCode, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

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

/// Parameters and learning rate as bits; the normalizer's f64 statistics (added in another
/// order over two ranks: compared to 1e-12).
fn state(r: &Runner<Pendulum>) -> (Vec<u64>, Vec<f64>) {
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

/// One rank of `scenario`; the exit code is the verdict.
fn rank(scenario: &str) -> ExitCode {
    let (_universe, comm) = MpiComm::init().expect("MPI init");
    let comm: Arc<dyn Comm> = Arc::new(comm);
    let r = comm.rank();
    match scenario {
        "equivalence" => {
            let mut dp = Runner::new_distributed(config(4, 5), comm.clone(), |_| Pendulum::new()).expect("runner");
            dp.learn().expect("data-parallel training");
            if r != 0 {
                return ExitCode::SUCCESS;
            }
            let mut one = Runner::new(config(8, 5), |_| Pendulum::new()).expect("runner");
            one.learn().expect("one-process training");
            let ((a, sa), (b, sb)) = (state(&dp), state(&one));
            let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
            let stat_err = sa.iter().zip(&sb).map(|(x, y)| (x - y).abs() / x.abs().max(1.0)).fold(0.0, f64::max);
            println!(
                "equivalence: {} parameters compared, {differ} differ; normalizer max relative difference {stat_err:.1e}; steps {} vs {}",
                a.len(),
                dp.total_steps,
                one.total_steps
            );
            let same = differ == 0 && a.len() == b.len() && sa.len() == sb.len() && stat_err <= 1e-12 && dp.total_steps == one.total_steps;
            if same { ExitCode::SUCCESS } else { ExitCode::FAILURE }
        }
        "abort" | "exit" => {
            let mut cfg = config(4, 1000);
            cfg.runner.max_iterations = Some(1000);
            let mut dp = Runner::new_distributed(cfg, comm.clone(), |_| Pendulum::new()).expect("runner");
            dp.iterate(Instant::now()).expect("first iteration");
            if r == 1 {
                eprintln!("rank 1: failing on purpose ({scenario})");
                if scenario == "abort" {
                    comm.abort(3);
                }
                std::process::exit(3);
            }
            // rank 0 goes on and would wait forever for rank 1 in the next collective
            let _ = dp.learn();
            println!("rank 0 finished training: the failure of rank 1 was not noticed");
            ExitCode::SUCCESS
        }
        other => {
            eprintln!("unknown scenario {other}");
            ExitCode::FAILURE
        }
    }
}

/// Runs `mpirun -np 2 <this binary> scenario`, killed after `limit`; (exit success, output).
fn launch(scenario: &str, limit: Duration) -> (Option<bool>, String) {
    let exe = std::env::current_exe().expect("own path");
    let mut child = Command::new("mpirun")
        .args(["--oversubscribe", "-np", "2"])
        .arg(&exe)
        .arg(scenario)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mpirun not found: install OpenMPI (Debian: openmpi-bin libopenmpi-dev)");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break Some(s.success());
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let out = child.wait_with_output().expect("output");
    (status, format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

fn main() -> ExitCode {
    if std::env::var_os("OMPI_COMM_WORLD_RANK").is_some() {
        let scenario = std::env::args().nth(1).unwrap_or_default();
        return rank(&scenario);
    }
    if std::env::args().any(|a| a == "--list") {
        // `cargo test -- --list` asks test binaries for their tests
        println!("mpi_two_ranks: test");
        return ExitCode::SUCCESS;
    }
    let mut ok = true;
    let (status, out) = launch("equivalence", Duration::from_secs(300));
    println!("--- equivalence (2 ranks × 4 envs vs 1 process × 8 envs)\n{out}");
    if status != Some(true) || !out.contains("0 differ") {
        println!("FAILED: equivalence (status {status:?})");
        ok = false;
    }
    for scenario in ["abort", "exit"] {
        let (status, out) = launch(scenario, Duration::from_secs(120));
        println!("--- {scenario}: rank 1 fails after one iteration\n{out}");
        match status {
            Some(false) if !out.contains("rank 0 finished training") => println!("ok: the job ended with an error"),
            Some(_) => {
                println!("FAILED: {scenario}: the job did not end with an error");
                ok = false;
            }
            None => {
                println!("FAILED: {scenario}: the job hung (killed after 120 s)");
                ok = false;
            }
        }
    }
    if ok {
        println!("test mpi_two_ranks ... ok");
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
