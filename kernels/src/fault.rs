//! Deliberately wrong backward passes, for the tests' negative controls: a gradient check that
//! passes the real kernels must fail these, or it checks nothing.
//!
//! Every kernel family has its fault enum here. Without the `fault-injection` feature (off by
//! default; the kernel tests enable it through a dev-dependency of the crate on itself) each
//! enum has only its `None` variant and is not exported, the `*_with_fault` entry points do not
//! exist, and every [`fault_is`] check is the constant `false`: production kernels carry no
//! fault branch. With the feature the enums are exported next to their kernels
//! (`attention::AttnFault`, ...).

/// Whether the fault value `$fault` is `$kind::$variant`; the constant `false` without the
/// feature, where the variant does not exist (the value is still checked to be a `$kind`).
macro_rules! fault_is {
    ($fault:expr, $kind:ident :: $variant:ident) => {{
        #[cfg(feature = "fault-injection")]
        let hit = $fault == $kind::$variant;
        #[cfg(not(feature = "fault-injection"))]
        let hit = {
            let _: $kind = $fault;
            false
        };
        hit
    }};
}
pub(crate) use fault_is;

/// Faults of the attention backward (both the portable and the AVX2 kernels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttnFault {
    None,
    /// dK from dS instead of dS^T (`dK_i += dS_ij q_j`).
    #[cfg(feature = "fault-injection")]
    TransposedDk,
    /// The softmax backward without the `- D_i` term.
    #[cfg(feature = "fault-injection")]
    MissingSoftmaxCorrection,
}

/// Faults of the fused block's backward.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlockFault {
    None,
    /// dx without the skip connection's share (`dX1` not added back).
    #[cfg(feature = "fault-injection")]
    DropSkipGradient,
    /// The branch gradients not multiplied by the dropout masks.
    #[cfg(feature = "fault-injection")]
    IgnoreMasks,
}

/// Faults of the GELU backward.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeluFault {
    None,
    /// dx = dy * Phi(x): the `x phi(x)` term forgotten.
    #[cfg(feature = "fault-injection")]
    MissingDensityTerm,
}

/// Faults of the LayerNorm backward.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LnFault {
    None,
    /// The `xhat * mean(g * xhat)` term of dx with the wrong sign.
    #[cfg(feature = "fault-injection")]
    SignOfVarianceTerm,
    /// dgamma without the normalisation (dy * (x - mean) instead of dy * xhat).
    #[cfg(feature = "fault-injection")]
    GammaUnnormalised,
}

/// Faults of the linear layer's backward.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinearFault {
    None,
    /// dW = x^T dy laid out [in, out] and reinterpreted as [out, in] (a transposed gradient).
    #[cfg(feature = "fault-injection")]
    TransposedDw,
}
