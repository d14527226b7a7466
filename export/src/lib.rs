//! Compiles a candle [`Lifter`] to one self-describing ONNX file.
//!
//! The back end is [`OnnxGraph`], an implementation of the model's `Graph` trait whose every
//! operation emits ONNX nodes instead of computing: the lifter's single `forward` is both
//! executed (by `CandleGraph`) and emitted (here). [`export`] is the one place that builds the
//! graph: it declares the inputs with symbolic B, T, N, runs the forward through the emitter,
//! declares the outputs and writes the metadata.

mod emit;
pub mod metadata;

pub use emit::{OnnxGraph, Sabotage, Value};
pub use metadata::ModelMetadata;

use potr3d_model::{Lifter, LifterInputs};
use prost::Message;
use std::path::Path;
use tract_onnx::pb;

/// The opset the exporter targets: LayerNormalization exists (17) and Reduce* still take
/// `axes` as an attribute (they take an input from 18; see STACK.md).
pub const OPSET: i64 = 17;
/// The IR version matching opset 17.
pub const IR_VERSION: i64 = 8;

pub const INPUT_KEYPOINTS: &str = "keypoints";
pub const INPUT_CONFIDENCE: &str = "confidence";
pub const INPUT_INTRINSICS: &str = "intrinsics";
pub const INPUT_IMAGE_SIZE: &str = "image_size";
pub const OUTPUT_JOINTS: &str = "joints_cam";
pub const OUTPUT_RAW: &str = "raw";

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Graph(#[from] potr3d_model::GraphError),
    #[error(transparent)]
    Model(#[from] potr3d_model::ModelError),
    #[error("{path}: cannot write: {source}")]
    Write { path: String, source: std::io::Error },
}

#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// Deliberate faults, for the negative controls of the equivalence suite only.
    pub sabotage: Sabotage,
}

/// Builds the ONNX model of `lifter`.
pub fn export(lifter: &Lifter, opts: &ExportOptions) -> Result<pb::ModelProto, ExportError> {
    let cfg = &lifter.cfg;
    let k = cfg.joints() as i64;
    let mut g = OnnxGraph::new(opts.sabotage.clone());
    // Inputs; B, T and N stay symbolic.
    let b = || emit::SymDim::Param("B");
    let t = || emit::SymDim::Param("T");
    let n = || emit::SymDim::Param("N");
    let fixed = emit::SymDim::Value;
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

/// Exports `lifter` and writes it to `path` atomically.
pub fn export_to_file(lifter: &Lifter, path: &Path, opts: &ExportOptions) -> Result<pb::ModelProto, ExportError> {
    let model = export(lifter, opts)?;
    potr3d_core::formats::write_atomic(path, &model.encode_to_vec())
        .map_err(|source| ExportError::Write { path: path.display().to_string(), source })?;
    Ok(model)
}
