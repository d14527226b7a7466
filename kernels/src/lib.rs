//! Hand-written CPU kernels for the lifter's training and inference, as candle custom ops with
//! their own backward passes: each transformer block as one op ([`block`]), built from fused
//! LayerNorm, exact GELU, short-sequence attention and linear-layer kernels (plain Rust loops
//! and AVX2+FMA intrinsics over contiguous f32 slices, chosen at run time, split over candle's
//! CPU worker pool), which are also ops of their own; dropout masks from a counter-based hash
//! ([`mask`]); and row-broadcast add and select ([`rows`]).
//!
//! The crate knows nothing of the model: `potr3d_model::FastCandleGraph` is what swaps these
//! ops into the lifter's graph (and falls back to the reference composition where they do not
//! apply). Only f32 tensors on the CPU are supported; anything else is a candle error.

// Without candle only the inference forward uses the slice kernels; the backward kernels stay
// compiled (they are shared with the training ops) but unused.
#![cfg_attr(not(feature = "candle"), allow(dead_code, unused_imports))]

pub mod attention;
#[cfg(feature = "candle")]
pub mod block;
mod fault;
pub mod gelu;
#[cfg(target_arch = "x86_64")]
mod gemm_avx2;
pub mod infer;
pub mod layer_norm;
pub mod linear;
pub mod mask;
pub mod par;
pub mod pool;
pub mod prof;
#[cfg(feature = "candle")]
pub mod rows;
pub(crate) mod simd;
#[cfg(feature = "candle")]
mod storage;

#[cfg(feature = "candle")]
pub use attention::{attention, attention_packed};
#[cfg(feature = "candle")]
pub use gelu::gelu_erf;
#[cfg(feature = "candle")]
pub use layer_norm::layer_norm;
#[cfg(feature = "candle")]
pub use linear::linear;
