//! A process-wide pool of f32 buffers, keyed by length, for the fused block's activations and
//! backward temporaries. A training step asks for the same few dozen sizes every time; taking
//! them from here instead of the allocator saves the page faults and zero-filling that fresh
//! multi-megabyte allocations cost (about 8 % of a step before the pool).
//!
//! Buffers come back with stale contents: every user overwrites what it takes (`take`), or
//! asks for zeros (`take_zeroed`).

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

/// A buffer of `len` zeros.
pub fn take_zeroed(len: usize) -> Vec<f32> {
    let mut v = take(len);
    v.fill(0.0);
    v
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
