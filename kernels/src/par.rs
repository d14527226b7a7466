//! Splitting a kernel's outer loop over candle's persistent CPU worker pool.
//!
//! candle 0.11 keeps a spinning "barrier pool" of `CANDLE_NUM_THREADS` (else `RAYON_NUM_THREADS`,
//! else the physical core count) minus one workers, plus the calling thread; it is public as
//! `candle_core::utils::barrier_pool`. Using it needs no new dependency and costs a few
//! microseconds per call, against tens of microseconds for spawning threads.

use std::ops::Range;

/// Threads the kernels may use (the pool's workers plus the caller).
pub fn threads() -> usize {
    candle_core::utils::barrier_pool().n_workers() + 1
}

/// Runs `f` over `0..n` split into contiguous ranges, one per thread, in parallel when there is
/// more than one thread and at least `min_items_per_thread * 2` items. `f(part, range)` gets the
/// part index (0..parts, `parts` = the returned value) so it can write per-part partial results.
pub fn for_parts<F: Fn(usize, Range<usize>) + Sync>(n: usize, min_items_per_thread: usize, f: F) -> usize {
    let t = threads();
    let parts = if t <= 1 || n < 2 * min_items_per_thread.max(1) { 1 } else { t.min(n / min_items_per_thread.max(1)).max(1) };
    if parts == 1 {
        f(0, 0..n);
        return 1;
    }
    let chunk = n.div_ceil(parts);
    candle_core::utils::barrier_pool().execute(|tid| {
        if tid < parts {
            let start = tid * chunk;
            if start < n {
                f(tid, start..n.min(start + chunk));
            }
        }
    });
    parts
}

/// The number of parts `for_parts` will use for `n` items (to size per-part buffers).
pub fn parts_for(n: usize, min_items_per_thread: usize) -> usize {
    let t = threads();
    if t <= 1 || n < 2 * min_items_per_thread.max(1) {
        1
    } else {
        t.min(n / min_items_per_thread.max(1)).max(1)
    }
}

/// A raw view of an output buffer that parallel parts write disjoint ranges of.
#[derive(Clone, Copy)]
pub struct OutPtr {
    ptr: *mut f32,
    len: usize,
}

// SAFETY: parts only ever touch disjoint ranges (see `range`).
unsafe impl Send for OutPtr {}
unsafe impl Sync for OutPtr {}

impl OutPtr {
    pub fn new(v: &mut [f32]) -> Self {
        OutPtr { ptr: v.as_mut_ptr(), len: v.len() }
    }

    /// # Safety
    /// No two live slices obtained from the same `OutPtr` may overlap, and the buffer must
    /// outlive them.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range(&self, r: Range<usize>) -> &mut [f32] {
        assert!(r.start <= r.end && r.end <= self.len);
        std::slice::from_raw_parts_mut(self.ptr.add(r.start), r.end - r.start)
    }
}
