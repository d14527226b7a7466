//! The exporter keeps to `potr3d_core::contract`, which the runtime reads: every op it emits is
//! on the contract's op list (the runtime refuses any other), and the inputs, outputs, symbolic
//! dimensions, opset and metadata keys are the contract's, in its order.
//!
//! Exported for several configs, so that ops behind a config switch (the person-normalised
//! input, the ablation switches) are emitted at least once.

use candle_core::Device;
use potr3d_core::contract;
use potr3d_export::{export, ExportOptions};
use potr3d_model::{Config, Lifter};
use std::collections::BTreeSet;
use tract_onnx::pb;

fn configs() -> Vec<Config> {
    let tiny = Config { name: "tiny".into(), dim: 16, heads: 2, layers: 1, t_max: 9, n_max: 3, mlp_ratio: 2.0, ..Config::default() };
    vec![
        tiny.clone(),
        Config::default(),
        Config { name: "single".into(), dim: 32, heads: 4, layers: 2, t_max: 16, n_max: 1, ..Config::default() },
        Config { name: "screen".into(), person_norm: false, root_from_hips: false, ..tiny.clone() },
        Config { name: "mean-anchor".into(), root_from_hips: false, ..tiny.clone() },
        Config { name: "no-ipst".into(), ipst: false, ..tiny.clone() },
        Config { name: "no-sjtt".into(), sjtt: false, ..tiny },
    ]
}

fn exported(cfg: &Config) -> pb::ModelProto {
    let lifter = Lifter::random(cfg, 1, &Device::Cpu).unwrap();
    export(&lifter, &ExportOptions::default()).unwrap()
}

/// The ops of `model` that `list` lacks, named as the runtime names them (`domain::op` outside
/// the default domain).
fn ops_outside(model: &pb::ModelProto, list: &[&str]) -> BTreeSet<String> {
    let nodes = &model.graph.as_ref().expect("a graph").node;
    nodes
        .iter()
        .filter(|n| !contract::is_default_domain(&n.domain) || !list.contains(&n.op_type.as_str()))
        .map(|n| if contract::is_default_domain(&n.domain) { n.op_type.clone() } else { format!("{}::{}", n.domain, n.op_type) })
        .collect()
}

#[test]
fn every_emitted_op_is_on_the_contract_list() {
    let models: Vec<(String, pb::ModelProto)> = configs().into_iter().map(|c| (c.name.clone(), exported(&c))).collect();
    let mut emitted = BTreeSet::new();
    for (name, model) in &models {
        let outside = ops_outside(model, contract::OPS);
        assert!(outside.is_empty(), "{name}: the exporter emits {outside:?}, which the contract (and so the runtime) does not accept");
        emitted.extend(model.graph.as_ref().unwrap().node.iter().map(|n| n.op_type.clone()));
    }
    // Negative control: a list missing any one emitted op makes the check fail, naming that op.
    for op in &emitted {
        let short: Vec<&str> = contract::OPS.iter().copied().filter(|o| o != op).collect();
        let outside: BTreeSet<String> = models.iter().flat_map(|(_, m)| ops_outside(m, &short)).collect();
        assert_eq!(outside, BTreeSet::from([op.clone()]), "the check missed {op} missing from the list");
    }
    // And the list has no op that the exporter no longer emits.
    let listed: BTreeSet<String> = contract::OPS.iter().map(|s| s.to_string()).collect();
    assert_eq!(listed, emitted, "the contract's op list and the emitted ops differ");
}

#[test]
fn names_dimensions_opset_and_metadata_are_the_contracts() {
    let model = exported(&configs()[0]);
    assert_eq!(model.ir_version, contract::IR_VERSION);
    let opsets: Vec<(&str, i64)> = model.opset_import.iter().map(|o| (o.domain.as_str(), o.version)).collect();
    assert_eq!(opsets, [("", contract::OPSET)]);
    assert!(contract::ACCEPTED_OPSETS.contains(&contract::OPSET));
    let graph = model.graph.as_ref().unwrap();
    let names = |v: &[pb::ValueInfoProto]| v.iter().map(|i| i.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&graph.input), contract::INPUTS);
    assert_eq!(names(&graph.output), contract::OUTPUTS);
    // Every symbolic dimension is one of the contract's, and each input starts with the batch.
    use pb::tensor_shape_proto::dimension::Value as D;
    for v in graph.input.iter().chain(&graph.output) {
        let Some(pb::type_proto::Value::TensorType(t)) = v.r#type.as_ref().and_then(|t| t.value.as_ref()) else { panic!("{}", v.name) };
        let dims = &t.shape.as_ref().unwrap().dim;
        assert_eq!(dims[0].value, Some(D::DimParam(contract::DIM_BATCH.into())), "{}", v.name);
        for d in dims {
            if let Some(D::DimParam(p)) = &d.value {
                assert!([contract::DIM_BATCH, contract::DIM_FRAMES, contract::DIM_PERSONS].contains(&p.as_str()), "{}: {p}", v.name);
            }
        }
    }
    let keys: Vec<&str> = model.metadata_props.iter().map(|p| p.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            contract::KEY_FORMAT_VERSION,
            contract::KEY_NAME,
            contract::KEY_CONFIG,
            contract::KEY_JOINT_SET,
            contract::KEY_JOINTS,
            contract::KEY_PARENTS,
            contract::KEY_MASK_THRESHOLD,
            contract::KEY_T_MAX,
            contract::KEY_N_MAX,
            contract::KEY_PARAMETERS,
            contract::KEY_IO,
        ]
    );
    assert_eq!(model.metadata_props[0].value, contract::FORMAT_VERSION);
    assert_eq!(model.metadata_props.last().unwrap().value, contract::io_description());
}
