//! [`EpisodeLog`]: rolling statistics of finished episodes, kept by [`VecEnv`](super::VecEnv).

/// Rolling statistics of the most recent finished episodes (window 100 by default).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct EpisodeLog {
    window: usize,
    n_terms: usize,
    returns: Vec<f64>,
    lengths: Vec<usize>,
    failed: Vec<bool>,
    /// `[len × n_terms]`, same ring order as `returns`.
    term_sums: Vec<f64>,
    next: usize,
    total: u64,
}

impl EpisodeLog {
    pub(crate) fn new(window: usize, n_terms: usize) -> Self {
        EpisodeLog {
            window: window.max(1),
            n_terms,
            returns: Vec::new(),
            lengths: Vec::new(),
            failed: Vec::new(),
            term_sums: Vec::new(),
            next: 0,
            total: 0,
        }
    }

    /// Whether a deserialized log is consistent and has `n_terms` terms per episode.
    pub(crate) fn fits(&self, n_terms: usize) -> bool {
        let n = self.returns.len();
        self.n_terms == n_terms
            && self.window >= 1
            && n <= self.window
            && self.lengths.len() == n
            && self.failed.len() == n
            && self.term_sums.len() == n * n_terms
            && self.next < self.window
    }

    pub(crate) fn push(&mut self, ret: f64, len: usize, failed: bool, terms: &[f64]) {
        if self.returns.len() < self.window {
            self.returns.push(ret);
            self.lengths.push(len);
            self.failed.push(failed);
            self.term_sums.extend_from_slice(terms);
        } else {
            let k = self.next;
            self.returns[k] = ret;
            self.lengths[k] = len;
            self.failed[k] = failed;
            self.term_sums[k * self.n_terms..(k + 1) * self.n_terms].copy_from_slice(terms);
        }
        self.next = (self.next + 1) % self.window;
        self.total += 1;
    }

    /// Number of episodes currently in the window.
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    /// Whether no episode has finished yet.
    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }

    /// Episodes finished since the vector env was built.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Mean undiscounted return over the window.
    pub fn mean_return(&self) -> Option<f64> {
        (!self.is_empty()).then(|| self.returns.iter().sum::<f64>() / self.len() as f64)
    }

    /// Mean episode length (steps) over the window.
    pub fn mean_length(&self) -> Option<f64> {
        (!self.is_empty()).then(|| self.lengths.iter().sum::<usize>() as f64 / self.len() as f64)
    }

    /// Fraction of the window's episodes that ended by failure (non-finite values or
    /// `Step::failed`).
    pub fn failed_fraction(&self) -> Option<f64> {
        (!self.is_empty()).then(|| self.failed.iter().filter(|&&f| f).count() as f64 / self.len() as f64)
    }

    /// Per-term episode sums averaged over the window, `[n_terms]`, in the order of
    /// [`VecEnv::reward_terms`](super::VecEnv::reward_terms).
    pub fn mean_terms(&self) -> Option<Vec<f64>> {
        if self.is_empty() {
            return None;
        }
        let mut m = vec![0.0; self.n_terms];
        for row in self.term_sums.chunks_exact(self.n_terms.max(1)).take(self.len()) {
            for (a, v) in m.iter_mut().zip(row) {
                *a += v;
            }
        }
        m.iter_mut().for_each(|a| *a /= self.len() as f64);
        Some(m)
    }

    /// `(return, length, failed)` of the window's episodes, oldest first.
    pub fn episodes(&self) -> impl Iterator<Item = (f64, usize, bool)> + '_ {
        let n = self.len();
        let start = if n < self.window { 0 } else { self.next };
        (0..n).map(move |j| {
            let k = (start + j) % n;
            (self.returns[k], self.lengths[k], self.failed[k])
        })
    }
}
