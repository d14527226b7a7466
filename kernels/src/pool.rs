//! A process-wide pool of f32 buffers, keyed by length, for the fused block's activations and
//! backward temporaries. A training step asks for the same few dozen sizes every time; taking
//! them from here instead of the allocator saves the page faults and zero-filling that fresh
//! multi-megabyte allocations cost (page clearing was 7.8 % of a `perf record` profile of the
//! per-op fused step at two threads, `potr3d bench train --threads 2 --only fused-ops`).
//!
//! Buffers come back with stale contents: every user overwrites all of what it takes.

use std::collections::HashMap;
use std::sync::Mutex;

/// At most this many f32 values stay pooled (4 GiB); beyond it returned buffers are freed.
const MAX_POOLED: usize = 1 << 30;

struct Pool {
    free: HashMap<usize, Vec<Vec<f32>>>,
    pooled: usize,
}

static POOL: Mutex<Option<Pool>> = Mutex::new(None);

fn with<R>(f: impl FnOnce(&mut Pool) -> R) -> R {
    let mut g = POOL.lock().unwrap_or_else(|e| e.into_inner());
    f(g.get_or_insert_with(|| Pool { free: HashMap::new(), pooled: 0 }))
}

/// A buffer of `len` values with unspecified (but initialised) contents.
pub fn take(len: usize) -> Vec<f32> {
    let reused = with(|p| {
        let v = p.free.get_mut(&len).and_then(|list| list.pop());
        if v.is_some() {
            p.pooled -= len;
        }
        v
    });
    reused.unwrap_or_else(|| vec![0f32; len])
}

/// Returns a buffer to the pool.
pub fn give(v: Vec<f32>) {
    let len = v.len();
    if len == 0 {
        return;
    }
    with(|p| {
        if p.pooled + len <= MAX_POOLED {
            p.pooled += len;
            p.free.entry(len).or_default().push(v);
        }
    });
}
