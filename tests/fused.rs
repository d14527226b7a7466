//! The fused transformer blocks of the tract runtime (`potr3d_runtime::fused`) on the shipped
//! model: all 9 blocks fuse, and the fused plan agrees with the unfused tract plan and with
//! onnxruntime within 1e-4 on full clips, clips with empty person slots (the IPST key-padding
//! bias), shorter clips, fewer persons and B > 1.
//! Negative controls: a fusion with the wrong LayerNorm epsilon and one that drops the
//! key-padding bias fail the same comparison; a graph with one block's residual Add written the
//! other way round (the same function) leaves that block unfused and still agrees.

mod common;

use common::{max_abs_diff, OrtModel};
use potr3d_core::batch::InputBatch;
use potr3d_runtime::fused::Fault;
use potr3d_runtime::{LoadOptions, Model};
use prost::Message;
use std::path::{Path, PathBuf};

const BOUND: f32 = 1e-4;

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx")
}

fn options(fuse_blocks: bool, fault: Fault) -> LoadOptions {
    LoadOptions { fuse_blocks, fault, ..LoadOptions::default() }
}

/// `n` synthetic walkers over `t` frames (a 1280x720 camera), as the benchmark feeds them.
fn walkers(t: usize, n: usize, seed: u64) -> InputBatch {
    use potr3d_core::clip::{ClipWindow, DenseClip, Timeline};
    let (file, _) = potr3d_core::synthetic::pacing_scene(t, n, 1.5, seed);
    let tracks = potr3d_core::formats::Tracks2d::validate(file, "walkers", 0.3).unwrap();
    let timeline = Timeline::new(&tracks.frames).unwrap();
    let clip = DenseClip::pack(&tracks.frames, &timeline, ClipWindow { start: 0, len: t }, 15, 0.3);
    assert_eq!((clip.t, clip.n), (t, n), "the walking scene's clip shape");
    InputBatch::from_clip(&clip, &tracks.camera, tracks.image)
}

/// `b` with `empty` more person slots, all keypoints zero and confidence 0 (what the runtime
/// packs when a clip has fewer persons than the batch): the IPST attention masks them.
fn with_empty_slots(b: &InputBatch, empty: usize) -> InputBatch {
    let (n2, k) = (b.n + empty, b.k);
    let mut out =
        InputBatch { n: n2, keypoints: vec![0.0; b.b * b.t * n2 * k * 2], confidence: vec![0.0; b.b * b.t * n2 * k], ..b.clone() };
    for bt in 0..b.b * b.t {
        for p in 0..b.n {
            let (src, dst) = (bt * b.n + p, bt * n2 + p);
            out.keypoints[dst * k * 2..(dst + 1) * k * 2].copy_from_slice(&b.keypoints[src * k * 2..(src + 1) * k * 2]);
            out.confidence[dst * k..(dst + 1) * k].copy_from_slice(&b.confidence[src * k..(src + 1) * k]);
        }
    }
    out
}

/// The batches concatenated along B.
fn stack(parts: &[InputBatch]) -> InputBatch {
    let mut out = InputBatch { b: 0, keypoints: vec![], confidence: vec![], intrinsics: vec![], image_size: vec![], ..parts[0].clone() };
    for p in parts {
        assert_eq!((p.t, p.n, p.k), (out.t, out.n, out.k));
        out.b += p.b;
        out.keypoints.extend(&p.keypoints);
        out.confidence.extend(&p.confidence);
        out.intrinsics.extend(&p.intrinsics);
        out.image_size.extend(&p.image_size);
    }
    out
}

/// (name, batch) at the shipped model's shapes: T_max = 27, N_max = 3.
fn cases() -> Vec<(&'static str, InputBatch)> {
    let full = walkers(27, 3, 1);
    let mut low = walkers(27, 3, 2);
    // Some joints below the mask threshold (the mask-token path).
    for (i, c) in low.confidence.iter_mut().enumerate() {
        if i % 7 == 3 {
            *c = 0.1;
        }
    }
    let padded = with_empty_slots(&walkers(27, 2, 3), 1);
    vec![
        ("B1 T27 N3", full.clone()),
        ("B1 T27 N3, low confidence joints", low),
        ("B1 T27 N3, 1 empty slot", padded.clone()),
        ("B1 T27 N3, 2 empty slots", with_empty_slots(&walkers(27, 1, 4), 2)),
        ("B1 T13 N2", walkers(13, 2, 5)),
        ("B1 T5 N1", walkers(5, 1, 6)),
        ("B3 T27 N3, mixed padding", stack(&[full, padded, with_empty_slots(&walkers(27, 1, 7), 2)])),
    ]
}

/// Largest |a - b| over both outputs.
fn diff(a: &potr3d_runtime::RunOutput, b: (&[f32], &[f32])) -> f32 {
    max_abs_diff(&a.joints_cam, b.0).max(max_abs_diff(&a.raw, b.1))
}

/// The largest disagreement of `model` with the unfused plan and with onnxruntime over the
/// cases, printed per case.
fn worst(label: &str, model: &Model, plain: &Model, ort: &mut OrtModel) -> (f32, f32) {
    let (mut vs_plain, mut vs_ort) = (0f32, 0f32);
    println!("| {label} | case | vs tract unfused | vs onnxruntime |");
    for (name, batch) in cases() {
        let f = model.run(&batch).unwrap();
        let p = plain.run(&batch).unwrap();
        let (oj, or) = ort.run(&batch);
        assert!(f.joints_cam.iter().chain(&f.raw).all(|v| v.is_finite()), "{label} {name}: non-finite output");
        let (a, b) = (diff(&f, (&p.joints_cam, &p.raw)), diff(&f, (&oj, &or)));
        println!("| {label} | {name} | {a:.2e} | {b:.2e} |");
        vs_plain = vs_plain.max(a);
        vs_ort = vs_ort.max(b);
    }
    (vs_plain, vs_ort)
}

#[test]
fn the_fused_blocks_match_the_plain_graph_and_onnxruntime() {
    if !potr3d_kernels_available() {
        return;
    }
    let path = shipped();
    let plain = Model::load_with(&path, options(false, Fault::None)).unwrap();
    assert_eq!(plain.fused_blocks(), 0);
    let fused = Model::load_with(&path, options(true, Fault::None)).unwrap();
    assert_eq!(fused.fused_blocks(), 9, "3 layers x (SPST, IPST, SJTT)");
    let mut ort = OrtModel::load(&path, 1);
    let (a, b) = worst("fused", &fused, &plain, &mut ort);
    assert!(a <= BOUND && b <= BOUND, "fused vs unfused {a:e}, vs onnxruntime {b:e} (bound {BOUND:e})");

    // Negative controls: the same comparison catches a wrong fusion.
    for fault in [Fault::WrongEps, Fault::SkipKeyPaddingBias] {
        let bad = Model::load_with(&path, options(true, fault)).unwrap();
        assert_eq!(bad.fused_blocks(), 9);
        let (a, b) = worst(&format!("{fault:?}"), &bad, &plain, &mut ort);
        assert!(a > BOUND && b > BOUND, "{fault:?} passed the comparison: {a:e} / {b:e}");
    }
}

#[test]
fn a_block_that_differs_from_the_pattern_stays_unfused_and_runs() {
    if !potr3d_kernels_available() {
        return;
    }
    let path = shipped();
    let bytes = std::fs::read(&path).unwrap();
    let mut proto = tract_onnx::pb::ModelProto::decode(bytes.as_slice()).unwrap();
    let graph = proto.graph.as_mut().unwrap();
    // Layer 1 IPST's first residual, Add(x, attention) written Add(attention, x): the same
    // function, not the exporter's node.
    let ln = graph.node.iter().find(|n| n.op_type == "LayerNormalization" && n.input[1] == "layers.1.ipst.norm2.weight").unwrap();
    let x1 = ln.input[0].clone();
    let res = graph.node.iter_mut().find(|n| n.output[0] == x1).unwrap();
    assert_eq!(res.op_type, "Add");
    res.input.swap(0, 1);
    let changed = proto.encode_to_vec();

    let model = Model::from_bytes_with(&changed, "changed", None, options(true, Fault::None)).unwrap();
    assert_eq!(model.fused_blocks(), 8, "the changed block must be left alone");
    let plain = Model::load_with(&path, options(false, Fault::None)).unwrap();
    let mut ort = OrtModel::load(&path, 1);
    let (a, b) = worst("8 of 9 fused", &model, &plain, &mut ort);
    assert!(a <= BOUND && b <= BOUND, "partly fused vs unfused {a:e}, vs onnxruntime {b:e}");
    // Negative control of the count: the unchanged bytes fuse all nine.
    assert_eq!(Model::from_bytes_with(&bytes, "shipped", None, options(true, Fault::None)).unwrap().fused_blocks(), 9);
}

/// The fused kernels need AVX2 + FMA; elsewhere the runtime never fuses (said, not silently
/// passed).
fn potr3d_kernels_available() -> bool {
    let ok = potr3d_runtime::fused::cpu_supported();
    if !ok {
        eprintln!("this CPU lacks AVX2+FMA: the runtime does not fuse here, nothing to compare");
    }
    ok
}
