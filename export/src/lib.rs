//! Compiles a candle [`Lifter`] to one self-describing ONNX file.
//!
//! The back end is [`OnnxGraph`], an implementation of the model's `Graph` trait whose every
//! operation emits ONNX nodes instead of computing: the lifter's single `forward` is both
//! executed (by `CandleGraph`) and emitted (here). [`export`] is the one place that builds the
//! graph: it declares the inputs with symbolic B, T, N, runs the forward through the emitter,
//! declares the outputs and writes the metadata. Every name, key and version it writes is
//! [`potr3d_core::contract`]'s, which the runtime reads.
//!
//! With the `fault-injection` feature (for the equivalence suite's negative controls only),
//! `export_with_fault` and `export_to_file_with_fault` emit a deliberately wrong graph.

mod emit;
#[cfg(feature = "fault-injection")]
mod fault;
pub mod metadata;

pub use emit::{OnnxGraph, SymDim, Value};
#[cfg(feature = "fault-injection")]
pub use fault::{export_to_file_with_fault, export_with_fault, Sabotage};
pub use metadata::ModelMetadata;
/// Re-exported for callers that report the opset of what they wrote.
pub use potr3d_core::contract::OPSET;

use potr3d_core::contract::{
    DIM_BATCH, DIM_FRAMES, DIM_PERSONS, INPUT_CONFIDENCE, INPUT_IMAGE_SIZE, INPUT_INTRINSICS, INPUT_KEYPOINTS, IR_VERSION, OUTPUT_JOINTS,
    OUTPUT_RAW,
};
use potr3d_model::{Lifter, LifterInputs};
use prost::Message;
use std::path::Path;
use tract_onnx::pb;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Graph(#[from] potr3d_model::GraphError),
    #[error(transparent)]
    Model(#[from] potr3d_model::ModelError),
    #[error("{path}: cannot write: {source}")]
    Write { path: String, source: std::io::Error },
}

/// Options of [`export`]. None exists yet: the struct keeps the signature stable for the first
/// one. (The negative-control faults are not options; see the `fault-injection` feature.)
#[derive(Debug, Clone, Default)]
#[non_exhaustive]
pub struct ExportOptions {}

/// Builds the ONNX model of `lifter`.
pub fn export(lifter: &Lifter, opts: &ExportOptions) -> Result<pb::ModelProto, ExportError> {
    build(lifter, opts, OnnxGraph::new())
}

/// Exports `lifter` and writes it to `path` atomically.
pub fn export_to_file(lifter: &Lifter, path: &Path, opts: &ExportOptions) -> Result<pb::ModelProto, ExportError> {
    write(export(lifter, opts)?, path)
}

/// The whole model of `lifter`, emitted through `g`.
fn build(lifter: &Lifter, _opts: &ExportOptions, mut g: OnnxGraph) -> Result<pb::ModelProto, ExportError> {
    let cfg = &lifter.cfg;
    let k = cfg.joints() as i64;
    // Inputs; B, T and N stay symbolic.
    let b = || emit::SymDim::Param(DIM_BATCH);
    let t = || emit::SymDim::Param(DIM_FRAMES);
    let n = || emit::SymDim::Param(DIM_PERSONS);
    let fixed = emit::SymDim::Value;
    // Declared in `contract::INPUTS` order: the runtime feeds the inputs by position.
    let inputs = LifterInputs {
        keypoints: g.input_f32(INPUT_KEYPOINTS, &[b(), t(), n(), fixed(k), fixed(2)]),
        confidence: g.input_f32(INPUT_CONFIDENCE, &[b(), t(), n(), fixed(k)]),
        intrinsics: g.input_f32(INPUT_INTRINSICS, &[b(), fixed(4)]),
        image_size: g.input_f32(INPUT_IMAGE_SIZE, &[b(), fixed(2)]),
    };
    let out = lifter.forward(&mut g, &inputs)?;
    g.output_f32(&out.joints_cam, OUTPUT_JOINTS, &[b(), t(), n(), fixed(k), fixed(3)]);
    g.output_f32(&out.raw, OUTPUT_RAW, &[b(), t(), n(), fixed(k), fixed(3)]);
    let graph = g.finish(&format!("potr3d_{}", cfg.name));
    let meta = ModelMetadata::for_lifter(lifter)?;
    Ok(pb::ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![pb::OperatorSetIdProto { domain: String::new(), version: OPSET }],
        producer_name: "potr3d-export".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "POTR-3D multi-person 2D-to-3D lifter: pixels and confidences in, metric camera-space joints out".into(),
        graph: Some(graph),
        metadata_props: meta.to_props(),
        ..Default::default()
    })
}

/// Writes `model` to `path` atomically and hands it back.
fn write(model: pb::ModelProto, path: &Path) -> Result<pb::ModelProto, ExportError> {
    potr3d_core::formats::write_atomic(path, &model.encode_to_vec())
        .map_err(|source| ExportError::Write { path: path.display().to_string(), source })?;
    Ok(model)
}
