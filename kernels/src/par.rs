//! Splitting a kernel's outer loop over candle's persistent CPU worker pool.
//!
//! candle 0.11 keeps a spinning "barrier pool" of `CANDLE_NUM_THREADS` (else `RAYON_NUM_THREADS`,
//! else the physical core count) minus one workers, plus the calling thread; it is public as
//! `candle_core::utils::barrier_pool`. Using it needs no new dependency and costs a few
//! microseconds per call, against tens of microseconds for spawning threads. Without the
//! `candle` feature, and inside [`serial`], everything runs on the calling thread.

use std::cell::Cell;
use std::ops::Range;

thread_local! {
    static SERIAL: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with every kernel it calls on this thread alone (the inference forward: the engine
/// that calls it owns the threading).
pub fn serial<R>(f: impl FnOnce() -> R) -> R {
    let was = SERIAL.with(|s| s.replace(true));
    let r = f();
    SERIAL.with(|s| s.set(was));
    r
}

/// Threads the kernels may use (the pool's workers plus the caller).
pub fn threads() -> usize {
    if SERIAL.with(|s| s.get()) {
        return 1;
    }
    #[cfg(feature = "candle")]
    return candle_core::utils::barrier_pool().n_workers() + 1;
    #[cfg(not(feature = "candle"))]
    1
}

/// Runs `f` over `0..n` split into contiguous ranges, one per thread, in parallel when there is
/// more than one thread and at least `min_items_per_thread * 2` items. `f(part, range)` gets the
/// part index (0..parts, `parts` = the returned value) so it can write per-part partial results.
pub fn for_parts<F: Fn(usize, Range<usize>) + Sync>(n: usize, min_items_per_thread: usize, f: F) -> usize {
    let parts = parts_for(n, min_items_per_thread);
    if parts == 1 {
        f(0, 0..n);
        return 1;
    }
    let chunk = n.div_ceil(parts);
    let part = |tid: usize| {
        if tid < parts {
            let start = tid * chunk;
            if start < n {
                f(tid, start..n.min(start + chunk));
            }
        }
    };
    #[cfg(feature = "candle")]
    candle_core::utils::barrier_pool().execute(part);
    // Without candle `parts_for` says 1; this only keeps the split well defined.
    #[cfg(not(feature = "candle"))]
    (0..parts).for_each(part);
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
