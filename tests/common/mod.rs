//! Helpers shared by the cross-crate tests: the reference runtime (onnxruntime through `ort`),
//! the reference checker (the `onnx` Python package) and scratch folders.
//!
//! Both references come from the PyPI wheels that `scripts/test.sh` installs into `.venv`; it
//! exports `ORT_DYLIB_PATH` and `POTR3D_PYTHON`. A test that needs them fails (it does not skip)
//! when they are missing, so a green run always means the references ran.
#![allow(dead_code)]

use potr3d_core::batch::InputBatch;
use potr3d_core::contract::{INPUT_CONFIDENCE, INPUT_IMAGE_SIZE, INPUT_INTRINSICS, INPUT_KEYPOINTS, OUTPUT_JOINTS, OUTPUT_RAW};
use std::path::{Path, PathBuf};

/// Runs the potr3d binary of this build.
pub fn potr3d(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_potr3d")).args(args).output().expect("runs potr3d")
}

/// The output of a run that must succeed (stdout and stderr together).
pub fn ok(out: &std::process::Output) -> String {
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "potr3d failed: {text}");
    text
}

pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("potr3d-tests-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// onnxruntime's environment: the runtime's (onnxruntime allows one per process), loaded from
/// `ORT_DYLIB_PATH`.
pub fn ort_env() -> &'static ort::environment::Environment {
    assert!(
        std::env::var_os("ORT_DYLIB_PATH").is_some(),
        "ORT_DYLIB_PATH is not set: run the tests through scripts/test.sh, which installs the onnxruntime wheel and points this at its library"
    );
    potr3d_runtime::engine::ort::environment().unwrap_or_else(|e| panic!("cannot start onnxruntime: {e}"))
}

/// An onnxruntime session with `threads` intra-op threads.
pub struct OrtModel {
    session: ort::session::Session,
}

impl OrtModel {
    pub fn load(path: &Path, threads: usize) -> Self {
        let session = ort::session::Session::builder(ort_env())
            .unwrap()
            .with_intra_threads(threads)
            .unwrap()
            .commit_from_file(path)
            .unwrap_or_else(|e| panic!("onnxruntime refused {}: {e}", path.display()));
        OrtModel { session }
    }

    /// (joints_cam, raw), each [B, T, N, K, 3] row-major.
    pub fn run(&mut self, b: &InputBatch) -> (Vec<f32>, Vec<f32>) {
        use ndarray::{ArrayD, IxDyn};
        use ort::value::TensorRef;
        let kp = ArrayD::from_shape_vec(IxDyn(&b.keypoints_shape()), b.keypoints.clone()).unwrap();
        let cf = ArrayD::from_shape_vec(IxDyn(&b.confidence_shape()), b.confidence.clone()).unwrap();
        let it = ArrayD::from_shape_vec(IxDyn(&[b.b, 4]), b.intrinsics.clone()).unwrap();
        let im = ArrayD::from_shape_vec(IxDyn(&[b.b, 2]), b.image_size.clone()).unwrap();
        let out = self
            .session
            .run(ort::inputs![
                INPUT_KEYPOINTS => TensorRef::from_array_view(&kp).unwrap(),
                INPUT_CONFIDENCE => TensorRef::from_array_view(&cf).unwrap(),
                INPUT_INTRINSICS => TensorRef::from_array_view(&it).unwrap(),
                INPUT_IMAGE_SIZE => TensorRef::from_array_view(&im).unwrap(),
            ])
            .expect("onnxruntime run");
        let want = [b.b, b.t, b.n, b.k, 3];
        let take = |name: &str| -> Vec<f32> {
            let a = out[name].try_extract_array::<f32>().unwrap();
            assert_eq!(a.shape(), want, "onnxruntime output {name}");
            a.iter().copied().collect()
        };
        (take(OUTPUT_JOINTS), take(OUTPUT_RAW))
    }
}

/// An onnxruntime session of the one-node MatMul model of the runtimes benchmark.
pub struct OrtMatmul {
    session: ort::session::Session,
}

impl OrtMatmul {
    pub fn load(path: &Path, threads: usize) -> Self {
        OrtMatmul { session: OrtModel::load(path, threads).session }
    }

    /// C = A x A for a square A of side `n`; returns C's element count.
    pub fn run(&mut self, a: &[f32], n: usize) -> usize {
        use ndarray::ArrayView2;
        use ort::value::TensorRef;
        let view = ArrayView2::from_shape((n, n), a).unwrap();
        let out = self
            .session
            .run(ort::inputs!["A" => TensorRef::from_array_view(view).unwrap(), "B" => TensorRef::from_array_view(view).unwrap()])
            .expect("onnxruntime run");
        out["C"].try_extract_array::<f32>().unwrap().len()
    }
}

/// Runs the `onnx` package's full checker and strict shape inference (scripts/check_onnx.py)
/// on `paths`. Returns the checker's report; Err when it failed.
pub fn onnx_check(paths: &[&Path]) -> Result<String, String> {
    let python = std::env::var("POTR3D_PYTHON")
        .expect("POTR3D_PYTHON is not set: run the tests through scripts/test.sh, which installs the onnx checker");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check_onnx.py");
    let out = std::process::Command::new(&python).arg(&script).args(paths).output().unwrap_or_else(|e| panic!("cannot run {python}: {e}"));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if out.status.success() {
        Ok(text)
    } else {
        Err(text)
    }
}

pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}
