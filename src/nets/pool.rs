//! Per-thread recycling of large tensor buffers.
//!
//! A training step allocates the same large buffers every iteration (layer outputs,
//! gradients, unfolded images) and frees them when the tape is cleared. Freshly allocated
//! large blocks come from the OS page by page: on this machine that page-fault and unmap
//! traffic was about a fifth of an MLP train step. The tape returns its buffers here when it
//! is cleared or consumes a gradient, and the ops take them back for the next iteration.
//!
//! Guarantees: a buffer from `zeros` is zero-filled and one from `with_capacity` is empty,
//! exactly like `vec![0; n]` and `Vec::with_capacity(n)`, so results never depend on what
//! the pool held. Only buffers of at least [`MIN_LEN`] elements are kept, at most
//! [`MAX_BYTES`] per thread and per element type; a thread's pool is freed with the thread.

use super::real::Real;

/// Smallest buffer worth keeping, elements (smaller ones are cheap for the allocator).
pub const MIN_LEN: usize = 8192;
/// Most bytes one thread keeps per element type.
pub const MAX_BYTES: usize = 512 << 20;
/// Most buffers one thread keeps per element type (bounds the best-fit scan).
const MAX_BUFFERS: usize = 256;

/// The buffers one thread holds for one element type.
#[doc(hidden)]
#[derive(Default)]
pub struct Pool<T> {
    bufs: Vec<Vec<T>>,
    bytes: usize,
}

impl<T> Pool<T> {
    /// The smallest kept buffer with room for `n` elements and at most twice that, emptied.
    fn take(&mut self, n: usize) -> Option<Vec<T>> {
        let best = self
            .bufs
            .iter()
            .enumerate()
            .filter(|(_, b)| b.capacity() >= n && b.capacity() <= 2 * n)
            .min_by_key(|(_, b)| b.capacity())
            .map(|(i, _)| i)?;
        let v = self.bufs.swap_remove(best);
        self.bytes -= v.capacity() * size_of::<T>();
        Some(v)
    }
    fn give(&mut self, mut v: Vec<T>) {
        let bytes = v.capacity() * size_of::<T>();
        if v.capacity() < MIN_LEN || self.bytes + bytes > MAX_BYTES || self.bufs.len() >= MAX_BUFFERS {
            return;
        }
        v.clear();
        self.bytes += bytes;
        self.bufs.push(v);
    }
}

/// An empty vector with room for `n` elements.
pub(crate) fn with_capacity<T: Real>(n: usize) -> Vec<T> {
    if n < MIN_LEN {
        return Vec::with_capacity(n);
    }
    T::with_pool(|p| p.take(n)).flatten().unwrap_or_else(|| Vec::with_capacity(n))
}

/// `n` zeros.
pub(crate) fn zeros<T: Real>(n: usize) -> Vec<T> {
    let mut v = with_capacity(n);
    v.resize(n, T::ZERO);
    v
}

/// Hands a buffer back for reuse (dropped when it is small or the pool is full).
pub(crate) fn give<T: Real>(v: Vec<T>) {
    if v.capacity() >= MIN_LEN {
        // during thread teardown the pool may be gone: the buffer is then simply freed
        let _ = T::with_pool(move |p| p.give(v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recycled_buffers_are_zeroed_or_empty_and_the_pool_is_bounded() {
        let mut v: Vec<f32> = zeros(MIN_LEN * 2);
        v.iter_mut().for_each(|x| *x = 7.0);
        let ptr = v.as_ptr();
        give(v);
        // the same block comes back, zero-filled
        let w: Vec<f32> = zeros(MIN_LEN * 2 - 5);
        assert_eq!(w.as_ptr(), ptr);
        assert!(w.iter().all(|&x| x == 0.0) && w.len() == MIN_LEN * 2 - 5);
        give(w);
        let e: Vec<f32> = with_capacity(MIN_LEN + 1);
        assert!(e.is_empty() && e.capacity() > MIN_LEN);
        // a buffer over twice the request is not handed out for it
        let big = vec![0.0f32; MIN_LEN * 5];
        let big_ptr = big.as_ptr();
        give(big);
        let fresh: Vec<f32> = with_capacity(MIN_LEN * 2);
        assert_ne!(fresh.as_ptr(), big_ptr);
        let fits: Vec<f32> = with_capacity(MIN_LEN * 3);
        assert_eq!(fits.as_ptr(), big_ptr);
        // never more than MAX_BYTES kept
        for _ in 0..(MAX_BYTES / (4 * MIN_LEN * 64) + 8) {
            give(vec![0.0f32; MIN_LEN * 64]);
        }
        let kept = f32::with_pool(|p| p.bytes).unwrap();
        assert!(kept <= MAX_BYTES, "{kept}");
    }
}
