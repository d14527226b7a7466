//! A fast candle training path: each transformer block as one candle custom op with a
//! hand-written backward ([`block`]), built from fused LayerNorm, exact GELU, short-sequence
//! attention and linear-layer kernels (plain Rust loops and AVX2+FMA intrinsics over contiguous
//! f32 slices, chosen at run time, split over candle's CPU worker pool), which are also custom
//! ops of their own; dropout masks from a counter-based hash ([`mask`]); row-broadcast add and
//! select ([`rows`]); and [`FastCandleGraph`], the reference executor with all of these swapped
//! in.
//!
//! Only f32 tensors on the CPU are supported; anything else is a candle error from the ops (the
//! graph falls back to the reference composition instead).

pub mod attention;
#[cfg(target_arch = "x86_64")]
mod attention_avx2;
pub mod block;
pub mod gelu;
#[cfg(target_arch = "x86_64")]
mod gemm_avx2;
mod graph;
pub mod layer_norm;
pub mod linear;
pub mod mask;
pub mod par;
pub mod pool;
pub mod prof;
pub mod rows;
pub(crate) mod simd;
mod storage;

pub use attention::{attention, attention_packed};
pub use gelu::gelu_erf;
pub use graph::FastCandleGraph;
pub use layer_norm::layer_norm;
pub use linear::linear;
