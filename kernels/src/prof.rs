//! Cumulative wall time spent inside each fused kernel (forward and backward), for profiling a
//! training step: [`snapshot`] before and after, and subtract. Costs two clock reads per call.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    LinearFwd,
    LinearBwd,
    LayerNormFwd,
    LayerNormBwd,
    GeluFwd,
    GeluBwd,
    AttentionFwd,
    AttentionBwd,
    BlockFwd,
    BlockBwd,
}

pub const SLOTS: [Slot; 10] = [
    Slot::LinearFwd,
    Slot::LinearBwd,
    Slot::LayerNormFwd,
    Slot::LayerNormBwd,
    Slot::GeluFwd,
    Slot::GeluBwd,
    Slot::AttentionFwd,
    Slot::AttentionBwd,
    Slot::BlockFwd,
    Slot::BlockBwd,
];

static NANOS: [AtomicU64; SLOTS.len()] = [const { AtomicU64::new(0) }; SLOTS.len()];
static CALLS: [AtomicU64; SLOTS.len()] = [const { AtomicU64::new(0) }; SLOTS.len()];

pub(crate) struct Timer {
    slot: Slot,
    start: Instant,
}

impl Drop for Timer {
    fn drop(&mut self) {
        let ns = self.start.elapsed().as_nanos() as u64;
        NANOS[self.slot as usize].fetch_add(ns, Ordering::Relaxed);
        CALLS[self.slot as usize].fetch_add(1, Ordering::Relaxed);
    }
}

pub(crate) fn timer(slot: Slot) -> Timer {
    Timer { slot, start: Instant::now() }
}

/// (slot, seconds, calls) so far, summed over all threads that ran the ops.
pub fn snapshot() -> Vec<(Slot, f64, u64)> {
    SLOTS.iter().map(|&s| (s, NANOS[s as usize].load(Ordering::Relaxed) as f64 * 1e-9, CALLS[s as usize].load(Ordering::Relaxed))).collect()
}
