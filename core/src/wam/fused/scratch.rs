//! Recycled activation-sized buffers for the fused block.
//!
//! A training step of the fused block allocates about ten activation-sized buffers per block in
//! the forward pass (the activations the backward pass reads) and as many again in the backward
//! pass (the gradients it walks back), and frees them all by the end of the step. Fresh from the
//! allocator, each one is either zero-filled (`vec![0.0; n]`: a `memset` of the whole buffer) or,
//! where the allocator hands back memory the kernel has to map, zeroed page by page on first
//! touch. Every one of these buffers is overwritten whole by the kernel that fills it, so neither
//! zeroing is needed. [`take`] hands out a buffer left by an earlier [`give`] instead, with its old
//! contents; safe Rust, since the old contents are initialised floats.
//!
//! The contract: a buffer from [`take`] holds unspecified values, and its user writes every
//! element before reading it. Debug builds (the tests) fill it with NaN, so a kernel that reads an
//! element it did not write poisons its result and fails its test.
//!
//! The pool is process-wide and bounded ([`MAX_BYTES`]); buffers past the bound, and small ones,
//! go back to the allocator.

use std::sync::Mutex;

/// The most the pool keeps, in bytes (a `small` model's training step at batch 32 recycles about
/// 160 MB per step).
pub(super) const MAX_BYTES: usize = 1 << 30;

/// Buffers shorter than this (in floats) are not pooled: the allocator serves them well.
const MIN_LEN: usize = 1 << 12;

/// A bounded set of recycled buffers.
pub(super) struct Pool {
    bufs: Mutex<Vec<Vec<f32>>>,
    max_bytes: usize,
}

static POOL: Pool = Pool::new(MAX_BYTES);

impl Pool {
    /// An empty pool that keeps at most `max_bytes`.
    pub(super) const fn new(max_bytes: usize) -> Pool {
        Pool { bufs: Mutex::new(Vec::new()), max_bytes }
    }

    /// A buffer of `n` floats with unspecified contents (NaN in debug builds): the smallest
    /// pooled buffer that can hold `n`, else a new one.
    pub(super) fn take(&self, n: usize) -> Vec<f32> {
        let pooled = if n < MIN_LEN {
            None
        } else {
            let mut bufs = self.bufs.lock().unwrap_or_else(|e| e.into_inner());
            let best = bufs
                .iter()
                .enumerate()
                .filter(|(_, v)| v.capacity() >= n)
                .min_by_key(|(_, v)| v.capacity())
                .map(|(i, _)| i);
            best.map(|i| bufs.swap_remove(i))
        };
        let mut v = match pooled {
            Some(mut v) => {
                if v.len() >= n {
                    v.truncate(n);
                } else {
                    v.resize(n, 0.0);
                }
                v
            }
            None => vec![0.0; n],
        };
        if cfg!(debug_assertions) {
            v.fill(f32::NAN);
        }
        v
    }

    /// Keeps `v` for a later [`Pool::take`] (or frees it, when it is small or the pool is full).
    pub(super) fn give(&self, v: Vec<f32>) {
        if v.capacity() < MIN_LEN {
            return;
        }
        let mut bufs = self.bufs.lock().unwrap_or_else(|e| e.into_inner());
        let held: usize = bufs.iter().map(|v| v.capacity() * 4).sum();
        if held + v.capacity() * 4 <= self.max_bytes {
            bufs.push(v);
        }
    }

    /// Buffers held.
    #[cfg(test)]
    fn len(&self) -> usize {
        self.bufs.lock().unwrap_or_else(|e| e.into_inner()).len()
    }
}

/// [`Pool::take`] from the process-wide pool.
pub(super) fn take(n: usize) -> Vec<f32> {
    POOL.take(n)
}

/// [`Pool::give`] to the process-wide pool.
pub(super) fn give(v: Vec<f32>) {
    POOL.give(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_given_buffer_is_taken_again_without_reallocating() {
        let pool = Pool::new(1 << 24);
        let n = MIN_LEN * 3 + 17;
        let v = vec![1.0f32; n];
        let ptr = v.as_ptr();
        pool.give(v);
        let t = pool.take(n - 5);
        assert_eq!((t.len(), t.as_ptr()), (n - 5, ptr));
        // Debug builds poison recycled buffers.
        assert!(!cfg!(debug_assertions) || t.iter().all(|x| x.is_nan()));
        // Grown back within its capacity, still the same allocation.
        pool.give(t);
        let again = pool.take(n);
        assert_eq!(again.as_ptr(), ptr);
    }

    #[test]
    fn the_smallest_fitting_buffer_is_chosen_and_the_bound_holds() {
        let pool = Pool::new(MIN_LEN * 4 * 10);
        let (big, small) = (vec![0.0f32; MIN_LEN * 6], vec![0.0f32; MIN_LEN * 2]);
        let small_ptr = small.as_ptr();
        pool.give(big);
        pool.give(small);
        assert_eq!(pool.len(), 2);
        let taken = pool.take(MIN_LEN);
        assert_eq!(taken.as_ptr(), small_ptr);
        // 6 + 6 floats-blocks would pass the 10-block bound: the second one is freed.
        pool.give(vec![0.0f32; MIN_LEN * 6]);
        assert_eq!(pool.len(), 1);
        // Small buffers bypass the pool; lengths are exact.
        pool.give(vec![0.0f32; 10]);
        assert_eq!(pool.len(), 1);
        assert_eq!(pool.take(10).len(), 10);
    }
}
