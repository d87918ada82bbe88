//! Data-parallel training across processes: the [`Comm`] collectives the learners need, the
//! single-process [`Local`] (every collective is the identity), [`Shard`] (which of all the
//! ranks' envs this process steps) and, with the `mpi` cargo feature, `MpiComm` on
//! `MPI_COMM_WORLD` (rsmpi over the system's MPI, e.g. Debian's OpenMPI).
//!
//! # How a data-parallel PPO iteration stays one PPO iteration
//! All ranks hold the same parameters, optimizer moments, normalizers and sampling RNG
//! position. Rank `r` of `R` steps the envs `r·E .. (r+1)·E` of the `R·E` envs of the job;
//! env `g` is reset from `derive_seed(seed, g)`, exactly as env `g` of one process with `R·E`
//! envs would be. Then:
//! - **Actions**: every rank's RNG stands at the same position; rank `r` skips the words of
//!   the envs before its own, draws its own, and moves to the end of the whole step's draws.
//!   So env `g` gets the noise it would get in one process.
//! - **Minibatches**: every rank draws the same permutation of all `T·R·E` rows and keeps
//!   its own rows of each minibatch, in permutation order.
//! - **Gradients**: a minibatch's gradient is computed in chunks of whole env blocks
//!   ([`super::ppo::GRAD_CHUNKS`] blocks of the job's envs, never wider than a rank), summed
//!   on each rank and then over ranks with [`Comm::all_reduce_sum_f32`]; the losses and the
//!   KL of the adaptive learning rate are summed the same way (f64).
//! - **Statistics**: the advantage normalization and the empirical normalizers merge sums
//!   over all ranks' rows.
//!
//! With 2 ranks the gradient sum is `c₀ + c₁` in both set-ups, so 2 ranks × E envs and one
//! process × 2E envs take bit-identical optimizer steps (the test `two_ranks_match_one_process`
//! checks it); the f64 sums of the advantage and normalizer statistics are added in another
//! order and agree to f64 rounding. With more ranks MPI's reduction order decides the bits;
//! every rank gets the same result, which the runner checks by hashing the parameters each
//! iteration ([`params_hash`]): a mismatch is an error, never a silent drift.
//!
//! Recurrent policies keep whole-env minibatches: minibatch `k` is every rank's `k`-th block
//! of local envs (one process would take a contiguous block of all envs instead; same sizes,
//! another partition).

use crate::nets::{Grads, Module};
use crate::{Error, Result};
use std::sync::Arc;

/// The collectives of data-parallel training. Every method except `rank`, `size` and
/// `abort` is collective: all ranks call it, in the same order, with buffers of the same
/// length; each rank then holds the same result.
pub trait Comm: Send + Sync {
    /// This process's rank, `0 .. size`.
    fn rank(&self) -> usize;
    /// Number of ranks.
    fn size(&self) -> usize;
    /// `buf ← Σ_ranks buf`, element-wise.
    fn all_reduce_sum_f32(&self, buf: &mut [f32]) -> Result<()>;
    /// `buf ← Σ_ranks buf`, element-wise.
    fn all_reduce_sum_f64(&self, buf: &mut [f64]) -> Result<()>;
    /// Every rank's `value`, in rank order.
    fn all_gather_u64(&self, value: u64) -> Result<Vec<u64>>;
    /// Every rank's bytes (any lengths), in rank order.
    fn all_gather_bytes(&self, bytes: &[u8]) -> Result<Vec<Vec<u8>>>;
    /// Ends the whole job with `code` (MPI_Abort): the way out of an error on one rank while
    /// the others wait in a collective.
    fn abort(&self, code: i32) -> !;
}

/// One process: every collective returns its input.
#[derive(Clone, Copy, Debug, Default)]
pub struct Local;

impl Comm for Local {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn all_reduce_sum_f32(&self, _: &mut [f32]) -> Result<()> {
        Ok(())
    }
    fn all_reduce_sum_f64(&self, _: &mut [f64]) -> Result<()> {
        Ok(())
    }
    fn all_gather_u64(&self, value: u64) -> Result<Vec<u64>> {
        Ok(vec![value])
    }
    fn all_gather_bytes(&self, bytes: &[u8]) -> Result<Vec<Vec<u8>>> {
        Ok(vec![bytes.to_vec()])
    }
    fn abort(&self, code: i32) -> ! {
        std::process::exit(code)
    }
}

/// This process's part of the job's envs: global env indices `first_env .. first_env + n`
/// of `total_envs`, with `n` the local env count.
#[derive(Clone)]
pub struct Shard {
    pub comm: Arc<dyn Comm>,
    pub first_env: usize,
    pub total_envs: usize,
}

impl Shard {
    /// All `num_envs` envs in this process.
    pub fn single(num_envs: usize) -> Self {
        Shard { comm: Arc::new(Local), first_env: 0, total_envs: num_envs }
    }

    /// `envs_per_rank` envs on every rank of `comm`: rank `r` holds `r·E .. (r+1)·E`.
    pub fn even(comm: Arc<dyn Comm>, envs_per_rank: usize) -> Self {
        let (r, s) = (comm.rank(), comm.size());
        Shard { comm, first_env: r * envs_per_rank, total_envs: s * envs_per_rank }
    }

    pub fn is_distributed(&self) -> bool {
        self.comm.size() > 1
    }

    pub fn rank(&self) -> usize {
        self.comm.rank()
    }

    /// Errors unless `num_envs` local envs fit inside the job's envs.
    pub(crate) fn check(&self, num_envs: usize) -> Result<()> {
        if num_envs == 0 || self.first_env + num_envs > self.total_envs {
            return Err(Error::Config {
                field: "runner.num_envs".into(),
                msg: format!(
                    "envs {}..{} of this rank do not fit in the job's {} envs",
                    self.first_env,
                    self.first_env + num_envs,
                    self.total_envs
                ),
            });
        }
        Ok(())
    }
}

impl std::fmt::Debug for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Shard(rank {} of {}, envs from {} of {})", self.comm.rank(), self.comm.size(), self.first_env, self.total_envs)
    }
}

/// Sums `grads` over all ranks. The gradients are laid out in `model`'s visit order (a
/// parameter this rank has no gradient for counts as zeros), reduced in one call, and every
/// parameter of `model` then has an entry.
pub(crate) fn all_reduce_grads(comm: &dyn Comm, model: &dyn Module<f32>, grads: &mut Grads<f32>, buf: &mut Vec<f32>) -> Result<()> {
    buf.clear();
    model.visit("", &mut |_, p| match grads.param(p) {
        Some(g) => buf.extend_from_slice(g.data()),
        None => buf.extend(std::iter::repeat_n(0.0, p.value.len())),
    });
    comm.all_reduce_sum_f32(buf)?;
    let mut at = 0;
    model.visit("", &mut |_, p| {
        let len = p.value.len();
        let t = crate::nets::Tensor::from_parts(p.value.shape().to_vec(), buf[at..at + len].to_vec());
        grads.set_param(p, t);
        at += len;
    });
    Ok(())
}

/// FNV-1a over the bits of every parameter of `model`, in visit order: equal on all ranks
/// exactly when the parameters are.
pub fn params_hash(model: &dyn Module<f32>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    model.visit("", &mut |_, p| {
        for v in p.value.data() {
            for b in v.to_bits().to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    });
    h
}

/// Errors naming the ranks whose `hash` differs from rank 0's (`what` names the state).
pub(crate) fn check_same(comm: &dyn Comm, hash: u64, what: &str) -> Result<()> {
    let all = comm.all_gather_u64(hash)?;
    let bad: Vec<usize> = (1..all.len()).filter(|&r| all[r] != all[0]).collect();
    if bad.is_empty() {
        Ok(())
    } else {
        Err(Error::invalid("data-parallel check", format!("{what} of ranks {bad:?} differ from rank 0's (hashes {all:x?})")))
    }
}

#[cfg(feature = "mpi")]
pub use self::mpi_comm::MpiComm;

#[cfg(feature = "mpi")]
mod mpi_comm {
    use super::Comm;
    use crate::{Error, Result};
    use mpi::collective::SystemOperation;
    use mpi::datatype::PartitionMut;
    use mpi::topology::SimpleCommunicator;
    use mpi::traits::*;

    /// [`Comm`] on `MPI_COMM_WORLD`. Hold the `mpi::environment::Universe` of
    /// [`MpiComm::init`] for as long as MPI is used; dropping it finalizes MPI.
    #[derive(Clone, Copy, Debug)]
    pub struct MpiComm {
        rank: usize,
        size: usize,
    }

    impl MpiComm {
        /// Initializes MPI (funneled: only the calling thread talks to MPI) and returns the
        /// universe with the world communicator. Errors if MPI was initialized already.
        pub fn init() -> Result<(mpi::environment::Universe, MpiComm)> {
            let (universe, _) = mpi::initialize_with_threading(mpi::Threading::Funneled)
                .ok_or_else(|| Error::invalid("MpiComm::init", "MPI is already initialized"))?;
            let w = universe.world();
            let c = MpiComm { rank: w.rank() as usize, size: w.size() as usize };
            Ok((universe, c))
        }
        fn world(&self) -> SimpleCommunicator {
            SimpleCommunicator::world()
        }
    }

    fn count(len: usize, what: &str) -> Result<i32> {
        i32::try_from(len).map_err(|_| Error::invalid("MpiComm", format!("{what}: {len} elements exceed MPI's count type")))
    }

    impl Comm for MpiComm {
        fn rank(&self) -> usize {
            self.rank
        }
        fn size(&self) -> usize {
            self.size
        }
        fn all_reduce_sum_f32(&self, buf: &mut [f32]) -> Result<()> {
            count(buf.len(), "all-reduce")?;
            let send = buf.to_vec();
            self.world().all_reduce_into(&send[..], buf, SystemOperation::sum());
            Ok(())
        }
        fn all_reduce_sum_f64(&self, buf: &mut [f64]) -> Result<()> {
            count(buf.len(), "all-reduce")?;
            let send = buf.to_vec();
            self.world().all_reduce_into(&send[..], buf, SystemOperation::sum());
            Ok(())
        }
        fn all_gather_u64(&self, value: u64) -> Result<Vec<u64>> {
            let mut out = vec![0u64; self.size];
            self.world().all_gather_into(&value, &mut out[..]);
            Ok(out)
        }
        fn all_gather_bytes(&self, bytes: &[u8]) -> Result<Vec<Vec<u8>>> {
            let lens = self.all_gather_u64(bytes.len() as u64)?;
            let counts = lens.iter().map(|&l| count(l as usize, "gather")).collect::<Result<Vec<i32>>>()?;
            let displs: Vec<i32> = counts.iter().scan(0i32, |a, &c| Some(std::mem::replace(a, *a + c))).collect();
            count(lens.iter().sum::<u64>() as usize, "gather")?;
            let mut all = vec![0u8; lens.iter().sum::<u64>() as usize];
            {
                let mut part = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
                self.world().all_gather_varcount_into(bytes, &mut part);
            }
            Ok(counts.iter().zip(&displs).map(|(&c, &d)| all[d as usize..(d + c) as usize].to_vec()).collect())
        }
        fn abort(&self, code: i32) -> ! {
            self.world().abort(code)
        }
    }
}

/// In-process ranks on threads, for the tests of the data-parallel code without MPI: each
/// collective writes every rank's buffer into a shared slot, waits, and reduces in rank
/// order (for two ranks `a + b`, as MPI_SUM).
#[cfg(test)]
pub(crate) mod threads {
    use super::Comm;
    use crate::Result;
    use std::sync::{Arc, Barrier, Mutex};

    pub(crate) struct ThreadComm {
        rank: usize,
        shared: Arc<(Mutex<Vec<Vec<u8>>>, Barrier)>,
    }

    /// `size` communicators, one per thread.
    pub(crate) fn group(size: usize) -> Vec<ThreadComm> {
        let shared = Arc::new((Mutex::new(vec![Vec::new(); size]), Barrier::new(size)));
        (0..size).map(|rank| ThreadComm { rank, shared: shared.clone() }).collect()
    }

    impl ThreadComm {
        fn exchange(&self, mine: Vec<u8>) -> Vec<Vec<u8>> {
            let (slots, barrier) = &*self.shared;
            slots.lock().unwrap()[self.rank] = mine;
            barrier.wait();
            let all = slots.lock().unwrap().clone();
            barrier.wait();
            all
        }
    }

    impl Comm for ThreadComm {
        fn rank(&self) -> usize {
            self.rank
        }
        fn size(&self) -> usize {
            self.shared.0.lock().unwrap().len()
        }
        fn all_reduce_sum_f32(&self, buf: &mut [f32]) -> Result<()> {
            let all = self.exchange(buf.iter().flat_map(|v| v.to_le_bytes()).collect());
            for (j, v) in buf.iter_mut().enumerate() {
                let at = |r: &Vec<u8>| f32::from_le_bytes(r[4 * j..4 * j + 4].try_into().unwrap());
                *v = all[1..].iter().fold(at(&all[0]), |s, r| s + at(r));
            }
            Ok(())
        }
        fn all_reduce_sum_f64(&self, buf: &mut [f64]) -> Result<()> {
            let all = self.exchange(buf.iter().flat_map(|v| v.to_le_bytes()).collect());
            for (j, v) in buf.iter_mut().enumerate() {
                let at = |r: &Vec<u8>| f64::from_le_bytes(r[8 * j..8 * j + 8].try_into().unwrap());
                *v = all[1..].iter().fold(at(&all[0]), |s, r| s + at(r));
            }
            Ok(())
        }
        fn all_gather_u64(&self, value: u64) -> Result<Vec<u64>> {
            Ok(self.exchange(value.to_le_bytes().to_vec()).iter().map(|b| u64::from_le_bytes(b[..8].try_into().unwrap())).collect())
        }
        fn all_gather_bytes(&self, bytes: &[u8]) -> Result<Vec<Vec<u8>>> {
            Ok(self.exchange(bytes.to_vec()))
        }
        fn abort(&self, code: i32) -> ! {
            panic!("rank {} aborted with code {code}", self.rank)
        }
    }
}

#[cfg(test)]
#[path = "comm_tests.rs"]
mod tests;
