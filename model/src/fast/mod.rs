//! A fast candle training path: fused LayerNorm, exact GELU, short-sequence attention and linear
//! layers, each a
//! candle custom op with its own backward pass (plain Rust loops over contiguous f32 slices,
//! compiled for AVX2+FMA when the CPU has it, split over candle's CPU worker pool), and
//! [`FastCandleGraph`], the reference executor with those layers swapped in.
//!
//! Only f32 tensors on the CPU are supported; anything else is a candle error from the ops (the
//! graph falls back to the reference composition instead).

pub mod attention;
pub mod block;
#[cfg(target_arch = "x86_64")]
mod attention_avx2;
pub mod gelu;
#[cfg(target_arch = "x86_64")]
mod gemm_avx2;
mod graph;
pub mod layer_norm;
pub mod linear;
pub mod mask;
pub mod par;
pub mod pool;
pub mod rows;
pub mod prof;
pub(crate) mod simd;
mod storage;

pub use attention::{attention, attention_packed};
pub use gelu::gelu_erf;
pub use graph::FastCandleGraph;
pub use layer_norm::layer_norm;
pub use linear::linear;
