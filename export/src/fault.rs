//! Deliberate faults that the equivalence suite must catch (its negative controls). Compiled
//! only with the `fault-injection` feature, so no production export can carry one.

use crate::emit::OnnxGraph;
use crate::{build, write, ExportError, ExportOptions};
use potr3d_model::graph::{scaled_dot_product_attention, GResult, Graph};
use potr3d_model::Lifter;
use std::path::Path;
use tract_onnx::pb;

/// Which faults to emit; the default emits none (the same graph as [`crate::export`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sabotage {
    /// Emit attention over the wrong axis: the sequence axis is swapped with the one before it
    /// (SPST then attends over persons instead of joints, SJTT over joints instead of frames).
    pub attention_wrong_axis: bool,
}

/// [`crate::export`] with the faults of `sabotage`.
pub fn export_with_fault(lifter: &Lifter, opts: &ExportOptions, sabotage: &Sabotage) -> Result<pb::ModelProto, ExportError> {
    build(lifter, opts, OnnxGraph::with_fault(sabotage.clone()))
}

/// [`crate::export_to_file`] with the faults of `sabotage`.
pub fn export_to_file_with_fault(
    lifter: &Lifter,
    path: &Path,
    opts: &ExportOptions,
    sabotage: &Sabotage,
) -> Result<pb::ModelProto, ExportError> {
    write(export_with_fault(lifter, opts, sabotage)?, path)
}

/// Attention with the sequence axis swapped with the one before it (`Sabotage::attention_wrong_axis`).
pub(crate) fn attention_wrong_axis(
    g: &mut OnnxGraph,
    q: &crate::Value,
    k: &crate::Value,
    v: &crate::Value,
    heads: usize,
    dim: usize,
) -> GResult<crate::Value> {
    let r = q.rank;
    let mut perm: Vec<usize> = (0..r).collect();
    perm.swap(r - 3, r - 2);
    let (q, k, v) = (g.transpose(q, &perm)?, g.transpose(k, &perm)?, g.transpose(v, &perm)?);
    let out = scaled_dot_product_attention(g, &q, &k, &v, None, heads, dim)?;
    g.transpose(&out, &perm)
}
