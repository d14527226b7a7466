//! The onnxruntime engine, through the `ort` crate with `load-dynamic`: onnxruntime's shared
//! library is found at run time (`ORT_DYLIB_PATH`, or the wheel that the README's set-up,
//! `scripts/setup-python.sh`, installs into `.venv`), so nothing of it is linked in and a user
//! without it still has the tract engine.

use ort::session::Session;
use ort::value::TensorRef;
use potr3d_core::batch::InputBatch;
use potr3d_core::contract::{INPUT_CONFIDENCE, INPUT_IMAGE_SIZE, INPUT_INTRINSICS, INPUT_KEYPOINTS, OUTPUT_JOINTS, OUTPUT_RAW};
use potr3d_core::engine::{Engine, EngineError, RunOutput};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

/// The environment variable that names onnxruntime's shared library.
pub const ORT_DYLIB_VAR: &str = "ORT_DYLIB_PATH";

/// onnxruntime's sessions, one per concurrent caller: `ort`'s `Session::run` takes `&mut self`,
/// and a session per thread keeps each run on one intra-op thread.
pub struct OrtEngine {
    sessions: Vec<Mutex<Session>>,
    next: AtomicUsize,
}

fn setup(m: String) -> EngineError {
    EngineError::Setup(m)
}

/// onnxruntime's library: `ORT_DYLIB_PATH` when set, else the wheel in a `.venv` of the
/// current folder, of the executable's folder or of any folder above them.
pub fn find_library() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os(ORT_DYLIB_VAR) {
        let p = PathBuf::from(p);
        return if p.is_file() { Ok(p) } else { Err(format!("{ORT_DYLIB_VAR} is {}, which is not a file", p.display())) };
    }
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    if let Some(exe) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        roots.extend(exe.ancestors().map(Path::to_path_buf));
    }
    roots.iter().find_map(|r| in_venv(&r.join(".venv"))).ok_or_else(|| {
        format!(
            "the ort engine needs onnxruntime's shared library: set {ORT_DYLIB_VAR} to it, or run ./scripts/setup-python.sh \
             (it installs the onnxruntime wheel into .venv, where potr3d finds it); the tract engine (the default) needs nothing"
        )
    })
}

/// `onnxruntime/capi/libonnxruntime.*` of the onnxruntime wheel inside the virtual env `venv`.
fn in_venv(venv: &Path) -> Option<PathBuf> {
    let site_packages: Vec<PathBuf> = match std::fs::read_dir(venv.join("lib")) {
        Ok(dir) => dir.flatten().map(|e| e.path().join("site-packages")).collect(),
        Err(_) => vec![venv.join("Lib").join("site-packages")], // Windows
    };
    site_packages.iter().find_map(|sp| {
        let capi = sp.join("onnxruntime").join("capi");
        let mut libs: Vec<PathBuf> = std::fs::read_dir(&capi)
            .ok()?
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                (name.starts_with("libonnxruntime.so.") || name.starts_with("libonnxruntime.") && name.ends_with(".dylib"))
                    || name == "onnxruntime.dll"
            })
            .collect();
        libs.sort();
        libs.pop()
    })
}

/// The process's onnxruntime environment (the library is loaded once; onnxruntime allows one
/// environment per process, so anything else in the process that runs onnxruntime, such as
/// the tests' reference sessions, takes this one).
pub fn environment() -> Result<&'static ort::environment::Environment, EngineError> {
    static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let lib = find_library()?;
        ort::init_from(&lib)
            .map_err(|e| format!("cannot load onnxruntime from {}: {e}", lib.display()))?
            .build()
            .map_err(|e| format!("cannot start onnxruntime ({}): {e}", lib.display()))
    })
    .as_ref()
    .map_err(|e| setup(e.clone()))
}

impl OrtEngine {
    /// `sessions` sessions of the model `bytes` (already checked by `Model::check_bytes`), each
    /// with one intra-op thread; `file` is read instead when the model keeps external data.
    pub fn new(bytes: &[u8], file: Option<&Path>, sessions: usize) -> Result<Self, EngineError> {
        let env = environment()?;
        let one = || -> Result<Session, EngineError> {
            let options = |e: ort::Error<_>| setup(format!("onnxruntime session options: {e}"));
            let mut b = Session::builder(env)
                .map_err(|e| setup(format!("onnxruntime session: {e}")))?
                .with_intra_threads(1)
                .map_err(options)?
                .with_inter_threads(1)
                .map_err(options)?;
            match file {
                Some(f) => b.commit_from_file(f),
                None => b.commit_from_memory(bytes),
            }
            .map_err(|e| setup(format!("onnxruntime refused the model: {e}")))
        };
        let sessions = (0..sessions.max(1)).map(|_| one().map(Mutex::new)).collect::<Result<Vec<_>, _>>()?;
        Ok(OrtEngine { sessions, next: AtomicUsize::new(0) })
    }

    /// A free session, else the next one in turn (waiting for it).
    fn session(&self) -> Result<std::sync::MutexGuard<'_, Session>, EngineError> {
        let n = self.sessions.len();
        let start = self.next.fetch_add(1, Ordering::Relaxed) % n;
        for i in 0..n {
            if let Ok(s) = self.sessions[(start + i) % n].try_lock() {
                return Ok(s);
            }
        }
        self.sessions[start].lock().map_err(|_| EngineError::Run("an onnxruntime session is poisoned".into()))
    }
}

impl Engine for OrtEngine {
    fn name(&self) -> &'static str {
        "ort"
    }

    fn run(&self, batch: &InputBatch) -> Result<RunOutput, EngineError> {
        let run = |e: ort::Error| EngineError::Run(format!("onnxruntime: {e}"));
        let mut session = self.session()?;
        let out = session
            .run(ort::inputs![
                INPUT_KEYPOINTS => TensorRef::from_array_view((batch.keypoints_shape(), batch.keypoints.as_slice())).map_err(run)?,
                INPUT_CONFIDENCE => TensorRef::from_array_view((batch.confidence_shape(), batch.confidence.as_slice())).map_err(run)?,
                INPUT_INTRINSICS => TensorRef::from_array_view(([batch.b, 4], batch.intrinsics.as_slice())).map_err(run)?,
                INPUT_IMAGE_SIZE => TensorRef::from_array_view(([batch.b, 2], batch.image_size.as_slice())).map_err(run)?,
            ])
            .map_err(run)?;
        let want = [batch.b, batch.t, batch.n, batch.k, 3];
        let take = |name: &str| -> Result<Vec<f32>, EngineError> {
            let value = out.get(name).ok_or_else(|| EngineError::Run(format!("onnxruntime returned no output {name}")))?;
            let (shape, data) = value.try_extract_tensor::<f32>().map_err(run)?;
            if shape.iter().map(|&d| d as usize).ne(want.iter().copied()) {
                return Err(EngineError::Run(format!("output {name} has shape {shape:?}, expected {want:?}")));
            }
            Ok(data.to_vec())
        };
        Ok(RunOutput { joints_cam: take(OUTPUT_JOINTS)?, raw: take(OUTPUT_RAW)? })
    }
}
