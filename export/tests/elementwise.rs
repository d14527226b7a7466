//! Every op of `potr3d_model::graph::Elementwise` (the one place element-wise ops are defined)
//! computes the same thing in the candle executor, in the fused executor and, emitted as ONNX by
//! the exporter, in tract; with a negative control showing the comparison catches an op emitted
//! as another.

use candle_core::{Device, Tensor};
use potr3d_core::contract;
use potr3d_export::{OnnxGraph, SymDim};
use potr3d_model::graph::Elementwise;
use potr3d_model::{CandleGraph, FastCandleGraph, Graph};
use tract_onnx::pb;
use tract_onnx::prelude::*;

/// Positive operands (Sqrt and Div stay finite), `a` [2, 3] and `b` [3] broadcast against it.
fn operands() -> (Vec<f32>, Vec<f32>) {
    (vec![0.5, 1.0, 2.0, 3.5, 4.0, 9.0], vec![0.25, 2.0, 3.0])
}

fn candle_inputs() -> (Tensor, Tensor) {
    let (a, b) = operands();
    (Tensor::from_vec(a, (2, 3), &Device::Cpu).unwrap(), Tensor::from_vec(b, 3, &Device::Cpu).unwrap())
}

fn on_candle<G: Graph<T = Tensor>>(g: &mut G, op: Elementwise) -> Vec<f32> {
    let (a, b) = candle_inputs();
    let xs: Vec<&Tensor> = [&a, &b][..op.arity()].to_vec();
    g.elementwise(op, &xs).unwrap().flatten_all().unwrap().to_vec1().unwrap()
}

/// `op` exported through the exporter's emitter (its ONNX node renamed to `as_op` when given, to
/// make a wrong emission), run in tract.
fn on_tract(op: Elementwise, as_op: Option<&str>) -> Vec<f32> {
    let mut g = OnnxGraph::new();
    let a = g.input_f32("a", &[SymDim::Value(2), SymDim::Value(3)]);
    // Only the operands the op takes are graph inputs (tract feeds inputs by position).
    let b = (op.arity() == 2).then(|| g.input_f32("b", &[SymDim::Value(3)]));
    let xs: Vec<&potr3d_export::Value> = std::iter::once(&a).chain(b.as_ref()).collect();
    let y = g.elementwise(op, &xs).unwrap();
    g.output_f32(&y, "y", &[SymDim::Value(2), SymDim::Value(3)]);
    let mut graph = g.finish("elementwise");
    if let Some(other) = as_op {
        graph.node[0].op_type = other.into();
    }
    for n in &graph.node {
        assert!(contract::OPS.contains(&n.op_type.as_str()), "{} is not on the runtime's op list", n.op_type);
    }
    let model = pb::ModelProto {
        ir_version: contract::IR_VERSION,
        opset_import: vec![pb::OperatorSetIdProto { domain: String::new(), version: contract::OPSET }],
        graph: Some(graph),
        ..Default::default()
    };
    let plan = tract_onnx::onnx().model_for_proto_model(&model).unwrap().into_optimized().unwrap().into_runnable().unwrap();
    let (a, b) = operands();
    let mut inputs: TVec<TValue> = tvec![tract_ndarray::Array2::from_shape_vec((2, 3), a).unwrap().into_tensor().into()];
    if op.arity() == 2 {
        inputs.push(tract_ndarray::Array1::from_vec(b).into_tensor().into());
    }
    let out = plan.run(inputs).unwrap();
    out[0].to_plain_array_view::<f32>().unwrap().iter().copied().collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn every_elementwise_op_agrees_in_candle_fused_and_tract() {
    for &op in Elementwise::ALL {
        let reference = on_candle(&mut CandleGraph::inference(&Device::Cpu), op);
        let fused = on_candle(&mut FastCandleGraph::inference(&Device::Cpu), op);
        let tract = on_tract(op, None);
        assert!(max_diff(&reference, &fused) == 0.0, "{op:?}: fused executor {fused:?} against candle {reference:?}");
        assert!(max_diff(&reference, &tract) < 1e-6, "{op:?}: tract {tract:?} against candle {reference:?}");
    }
}

#[test]
fn an_op_emitted_as_another_is_caught() {
    // Negative control: each binary op emitted under the next one's ONNX name differs from candle.
    let binary: Vec<Elementwise> = Elementwise::ALL.iter().copied().filter(|o| o.arity() == 2).collect();
    for (i, &op) in binary.iter().enumerate() {
        let wrong = binary[(i + 1) % binary.len()].onnx_op();
        let reference = on_candle(&mut CandleGraph::inference(&Device::Cpu), op);
        let d = max_diff(&reference, &on_tract(op, Some(wrong)));
        assert!(d > 0.1, "{op:?} emitted as {wrong} went unnoticed (max diff {d})");
    }
}

#[test]
fn every_op_takes_its_arity_and_no_other() {
    let (a, _) = candle_inputs();
    for &op in Elementwise::ALL {
        let wrong: Vec<&Tensor> = vec![&a; op.arity() + 1];
        assert!(CandleGraph::inference(&Device::Cpu).elementwise(op, &wrong).is_err(), "{op:?}");
    }
}
