//! The equivalence suite: candle, tract and onnxruntime on the same weights and inputs, each
//! as an engine behind the runtime's one trait (`Model::run`, as every lift runs them), and
//! checked besides against two references that share no code with the engines: candle's
//! reference forward (no fused kernels) and an onnxruntime session of the test's own.
//!
//! For each config (tiny, default, N_max = 1), random weights and random inputs (random
//! low-confidence keypoints and empty person slots), every B in {1, 3}, N in {1, 2, N_max} and
//! T in {T_max, a shorter T}: the largest absolute differences of the raw head output and of
//! `joints_cam` between each pair of runtimes, printed as a table. Bounds: 1e-4 on raw, 0.5 mm
//! on joints. Every exported file also passes the `onnx` checker and strict shape inference.
//! Negative controls: a perturbed weight in the file and an exporter whose attention runs over
//! the wrong axis must both fail the same comparison.

mod common;

use candle_core::Device;
use common::{max_abs_diff, onnx_check, scratch, OrtModel};
use potr3d_core::batch::InputBatch;
use potr3d_export::{export_to_file, export_to_file_with_fault, ExportOptions, Sabotage};
use potr3d_model::engine::CandleEngine;
use potr3d_model::{Config, Lifter};
use potr3d_runtime::{EngineKind, LoadOptions, Model};
use prost::Message;
use std::path::{Path, PathBuf};

const RAW_BOUND: f32 = 1e-4;
const JOINTS_BOUND_M: f32 = 0.5e-3;

fn configs() -> Vec<Config> {
    vec![
        Config { name: "tiny".into(), dim: 16, heads: 2, layers: 1, t_max: 9, n_max: 3, mlp_ratio: 2.0, ..Config::default() },
        Config::default(),
        Config { name: "single".into(), dim: 32, heads: 4, layers: 2, t_max: 16, n_max: 1, ..Config::default() },
        // The screen-coordinate input of the models made before person_norm.
        Config {
            name: "screen".into(),
            dim: 16,
            heads: 2,
            layers: 1,
            t_max: 9,
            n_max: 2,
            person_norm: false,
            root_from_hips: false,
            ..Config::default()
        },
        // The root anchored at the keypoints' mean, as the models before root_from_hips.
        Config { name: "mean-anchor".into(), dim: 16, heads: 2, layers: 1, t_max: 9, n_max: 3, root_from_hips: false, ..Config::default() },
    ]
}

/// The shapes a config is tested at.
fn cases(cfg: &Config) -> Vec<(usize, usize, usize)> {
    let mut ns = vec![1, 2, cfg.n_max];
    ns.retain(|&n| n <= cfg.n_max);
    ns.sort_unstable();
    ns.dedup();
    let mut out = vec![];
    for b in [1, 3] {
        for &n in &ns {
            for t in [cfg.t_max, (cfg.t_max * 2 / 3).max(1)] {
                out.push((b, n, t));
            }
        }
    }
    out
}

#[derive(Debug, Default, Clone, Copy)]
struct Diffs {
    raw: [f32; 3],    // candle-tract, candle-ort, tract-ort
    joints: [f32; 3], // metres
}

impl Diffs {
    fn within_bounds(&self) -> bool {
        self.raw.iter().all(|&d| d <= RAW_BOUND) && self.joints.iter().all(|&d| d <= JOINTS_BOUND_M)
    }
    fn max(self, o: Diffs) -> Diffs {
        let m = |a: [f32; 3], b: [f32; 3]| [a[0].max(b[0]), a[1].max(b[1]), a[2].max(b[2])];
        Diffs { raw: m(self.raw, o.raw), joints: m(self.joints, o.joints) }
    }
}

/// The three engines on one exported file, each behind `potr3d_core::engine::Engine` and run
/// through the runtime's `Model::run` (the path every lift takes): candle on the original
/// weights (its fused executor), tract, and onnxruntime (`ort`).
struct Engines {
    candle: Model,
    tract: Model,
    ort: Model,
}

impl Engines {
    fn load(lifter: &Lifter, path: &Path) -> Self {
        let candle =
            Model::with_engine(path, |_| Ok(Box::new(CandleEngine::new(lifter.clone())) as Box<dyn potr3d_runtime::Engine>)).unwrap();
        let ort = Model::load_with(path, LoadOptions { engine: EngineKind::Ort, ..LoadOptions::default() }).unwrap();
        Engines { candle, tract: Model::load(path).unwrap(), ort }
    }
}

/// Runs one batch through the three engines and measures their disagreement; the reference
/// candle forward (`Lifter::infer`, no fused kernels) and an onnxruntime session of the test's
/// own (`common::OrtModel`) are checked against them too, so that no engine is only compared
/// with code it shares.
fn compare(lifter: &Lifter, e: &Engines, reference_ort: &mut OrtModel, batch: &InputBatch) -> Diffs {
    let run = |m: &Model| {
        let o = m.run(batch).unwrap();
        (o.joints_cam, o.raw)
    };
    let ((cj, cr), (tj, tr), (oj, or)) = (run(&e.candle), run(&e.tract), run(&e.ort));
    for v in [&cj, &tj, &oj] {
        assert!(v.iter().all(|x| x.is_finite()), "non-finite output");
    }
    let (rj, rr) = lifter.infer(batch, &Device::Cpu).unwrap();
    let (qj, qr) = reference_ort.run(batch);
    let reference = max_abs_diff(&rr, &cr).max(max_abs_diff(&qr, &or));
    let reference_m = max_abs_diff(&rj, &cj).max(max_abs_diff(&qj, &oj));
    Diffs {
        raw: [max_abs_diff(&cr, &tr).max(reference), max_abs_diff(&cr, &or).max(reference), max_abs_diff(&tr, &or)],
        joints: [max_abs_diff(&cj, &tj).max(reference_m), max_abs_diff(&cj, &oj).max(reference_m), max_abs_diff(&tj, &oj)],
    }
}

/// Exports through the production path, or with `fault` through the fault-injection one.
fn export(lifter: &Lifter, dir: &Path, file: &str, fault: Option<Sabotage>) -> PathBuf {
    let path = dir.join(file);
    match fault {
        None => export_to_file(lifter, &path, &ExportOptions::default()),
        Some(sabotage) => export_to_file_with_fault(lifter, &path, &ExportOptions::default(), &sabotage),
    }
    .unwrap();
    path
}

#[test]
fn candle_tract_and_onnxruntime_agree() {
    let dir = scratch("equivalence");
    let mut table = vec![
        "| config | B | N | T | raw candle-tract | raw candle-ort | raw tract-ort | joints candle-tract (mm) | joints candle-ort (mm) | joints tract-ort (mm) |".to_string(),
        "|---|---|---|---|---|---|---|---|---|---|".to_string(),
    ];
    let mut worst = Diffs::default();
    let mut failures = vec![];
    let mut exported = vec![];
    for (ci, cfg) in configs().iter().enumerate() {
        let lifter = Lifter::random(cfg, 100 + ci as u64, &Device::Cpu).unwrap();
        let path = export(&lifter, &dir, &format!("{}.onnx", cfg.name), None);
        let engines = Engines::load(&lifter, &path);
        assert_eq!(engines.tract.info().t_max, cfg.t_max);
        let mut ort = OrtModel::load(&path, 1);
        for (i, (b, n, t)) in cases(cfg).into_iter().enumerate() {
            let batch = InputBatch::random(b, t, n, cfg.joints(), 1000 * ci as u64 + i as u64);
            let d = compare(&lifter, &engines, &mut ort, &batch);
            table.push(format!(
                "| {} | {b} | {n} | {t} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} |",
                cfg.name,
                d.raw[0],
                d.raw[1],
                d.raw[2],
                d.joints[0] * 1e3,
                d.joints[1] * 1e3,
                d.joints[2] * 1e3
            ));
            if !d.within_bounds() {
                failures.push(format!("{} B={b} N={n} T={t}: {d:?}", cfg.name));
            }
            worst = worst.max(d);
        }
        exported.push(path);
    }
    table.push(format!(
        "| **max** | | | | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} |",
        worst.raw[0],
        worst.raw[1],
        worst.raw[2],
        worst.joints[0] * 1e3,
        worst.joints[1] * 1e3,
        worst.joints[2] * 1e3
    ));
    eprintln!("\nequivalence (bounds: raw {RAW_BOUND:.0e}, joints {} mm)\n{}\n", JOINTS_BOUND_M * 1e3, table.join("\n"));
    assert!(failures.is_empty(), "outside the bounds:\n{}", failures.join("\n"));

    let refs: Vec<&Path> = exported.iter().map(|p| p.as_path()).collect();
    match onnx_check(&refs) {
        Ok(report) => eprintln!("onnx checker:\n{report}"),
        Err(report) => panic!("the onnx checker refused an exported model:\n{report}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The largest disagreement over a few cases of the default config between candle (the
/// original weights) and both ONNX runtimes running `path`.
fn disagreement(lifter: &Lifter, path: &Path) -> Diffs {
    let engines = Engines::load(lifter, path);
    let mut ort = OrtModel::load(path, 1);
    let cfg = &lifter.cfg;
    let mut worst = Diffs::default();
    for (i, (b, n, t)) in [(1, cfg.n_max, cfg.t_max), (3, 2, cfg.t_max / 2)].into_iter().enumerate() {
        let batch = InputBatch::random(b, t, n, cfg.joints(), 77 + i as u64);
        worst = worst.max(compare(lifter, &engines, &mut ort, &batch));
    }
    worst
}

#[test]
fn negative_control_perturbed_weight_is_caught() {
    let dir = scratch("perturbed");
    let lifter = Lifter::random(&Config::default(), 5, &Device::Cpu).unwrap();
    let good = export(&lifter, &dir, "good.onnx", None);
    assert!(disagreement(&lifter, &good).within_bounds(), "the unperturbed control must pass");

    // Change one number of one weight in the file: the first entry of a middle layer's MLP.
    let mut model = tract_onnx::pb::ModelProto::decode(std::fs::read(&good).unwrap().as_slice()).unwrap();
    let graph = model.graph.as_mut().unwrap();
    let init = graph.initializer.iter_mut().find(|t| t.name == "layers.1.ipst.mlp.fc1.weight.T").expect("the weight exists");
    let mut first = [0u8; 4];
    first.copy_from_slice(&init.raw_data[0..4]);
    let perturbed_value = f32::from_le_bytes(first) + 0.05;
    init.raw_data[0..4].copy_from_slice(&perturbed_value.to_le_bytes());
    let bad = dir.join("perturbed.onnx");
    std::fs::write(&bad, model.encode_to_vec()).unwrap();
    let d = disagreement(&lifter, &bad);
    eprintln!("perturbed weight: {d:?}");
    assert!(!d.within_bounds(), "a perturbed weight went unnoticed: {d:?}");
    // Both runtimes are caught, each against candle.
    assert!(d.raw[0] > RAW_BOUND && d.raw[1] > RAW_BOUND, "{d:?}");
    // While tract and onnxruntime still agree with each other on the perturbed file.
    assert!(d.raw[2] <= RAW_BOUND, "{d:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn negative_control_attention_on_the_wrong_axis_is_caught() {
    let dir = scratch("wrong-axis");
    let lifter = Lifter::random(&Config::default(), 6, &Device::Cpu).unwrap();
    let bad = export(&lifter, &dir, "wrong_axis.onnx", Some(Sabotage { attention_wrong_axis: true }));
    let d = disagreement(&lifter, &bad);
    eprintln!("attention over the wrong axis: {d:?}");
    assert!(d.raw[0] > RAW_BOUND && d.raw[1] > RAW_BOUND, "a wrong attention axis went unnoticed: {d:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn negative_control_the_checker_refuses_a_broken_model() {
    let dir = scratch("checker");
    let lifter =
        Lifter::random(&Config { name: "tiny".into(), dim: 16, heads: 2, layers: 1, t_max: 9, ..Config::default() }, 7, &Device::Cpu)
            .unwrap();
    let good = export(&lifter, &dir, "good.onnx", None);
    onnx_check(&[&good]).expect("the good model passes");
    // Drop one initializer: a node now reads an undefined value.
    let mut model = tract_onnx::pb::ModelProto::decode(std::fs::read(&good).unwrap().as_slice()).unwrap();
    model.graph.as_mut().unwrap().initializer.retain(|t| t.name != "head.bias");
    let bad = dir.join("broken.onnx");
    std::fs::write(&bad, model.encode_to_vec()).unwrap();
    let report = onnx_check(&[&bad]).expect_err("the checker must refuse a graph with an undefined input");
    assert!(report.contains("head.bias"), "{report}");
    std::fs::remove_dir_all(&dir).ok();
}
