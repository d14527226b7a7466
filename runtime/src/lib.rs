//! Portable CPU inference of potr3d `.onnx` files: tract by default, onnxruntime on request
//! ([`engine`]). No candle anywhere below this crate: it reads only the ONNX file, whose
//! metadata says everything needed.
//!
//! The API is three calls: [`Model::load`] (or [`Model::load_with`] an engine), [`Model::info`]
//! (describe) and [`Model::lift`] (tracked 2D keypoints in, metric 3D poses out);
//! [`Model::lift_stream`] is the same lift a frame at a time in constant memory, and
//! [`Model::run`] runs one raw batch.
//!
//! What it accepts (metadata keys, format version, opsets, ops, input and output names) is
//! [`potr3d_core::contract`], which the exporter writes.

pub mod engine;
pub mod fused;
mod lift;
mod lift_file;

pub use engine::{EngineKind, LoadOptions};
pub use lift::{BoneFitUse, BonePasses, LensUse, LiftOptions, LiftStream, TooManyPersons, BONE_LOOKAHEAD};
pub use lift_file::{lift_tracks2d_file, FileLift, FileLiftError, FileLiftSummary, Streamed};

use potr3d_core::batch::InputBatch;
pub use potr3d_core::engine::{Engine, EngineError, RunOutput};

use engine::{OrtEngine, TractEngine};
use potr3d_core::contract::{
    self, ACCEPTED_OPSETS, FORMAT_VERSION, KEY_CONFIG, KEY_FORMAT_VERSION, KEY_JOINTS, KEY_JOINT_SET, KEY_MASK_THRESHOLD, KEY_NAME,
    KEY_N_MAX, KEY_PARAMETERS, KEY_PARENTS, KEY_T_MAX, OPS, OPSET, OUTPUTS,
};
use prost::Message;
use sha2::{Digest, Sha256};
use std::path::{Component, Path};
use tract_onnx::pb;

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("{path}: {problem}")]
    Model { path: String, problem: String },
    #[error("{0}")]
    Input(String),
    #[error("inference failed: {0}")]
    Inference(String),
}

type Result<T> = std::result::Result<T, RuntimeError>;

/// What a model file says about itself.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ModelInfo {
    pub name: String,
    pub format_version: String,
    pub joint_set: String,
    pub joints: Vec<String>,
    pub parents: Vec<i32>,
    pub mask_threshold: f32,
    pub t_max: usize,
    pub n_max: usize,
    pub parameters: u64,
    /// The exporter's config, as stored.
    pub config: serde_json::Value,
    /// The focal lengths, over the image width, the model was trained on (the config's
    /// `focal_over_width`); `None` for models that do not say.
    pub focal_over_width: Option<[f32; 2]>,
    pub opset: i64,
    pub sha256: String,
    pub file_bytes: u64,
}

/// A loaded model: what its file says about itself and the engine that runs it.
pub struct Model {
    info: ModelInfo,
    engine: Box<dyn Engine>,
    path: String,
    fused_blocks: usize,
}

/// The largest model file this runtime reads (checked before reading it).
pub const MAX_MODEL_BYTES: u64 = 2 << 30;

/// No tensor in a potr3d graph has more dimensions than this; axis attributes must lie within.
const MAX_RANK: usize = 8;

/// The most elements one initializer may declare (1 GiB of f32).
const MAX_TENSOR_ELEMENTS: u64 = 1 << 28;

fn meta<'a>(props: &'a [pb::StringStringEntryProto], key: &str) -> Option<&'a str> {
    props.iter().find(|p| p.key == key).map(|p| p.value.as_str())
}

impl Model {
    /// Loads and optimizes a potr3d ONNX model, refusing files that are truncated, corrupted, not
    /// potr3d models, use ops or opsets the exporter does not emit, or point their external data
    /// outside the model's folder.
    pub fn load(path: &Path) -> Result<Model> {
        Self::load_with(path, LoadOptions::default())
    }

    /// [`Model::load`] with the engine and the number of concurrent runs chosen.
    pub fn load_with(path: &Path, opts: LoadOptions) -> Result<Model> {
        let name = path.display().to_string();
        let bad = |problem: String| RuntimeError::Model { path: name.clone(), problem };
        let len = std::fs::metadata(path).map_err(|e| bad(format!("cannot read: {e}")))?.len();
        if len > MAX_MODEL_BYTES {
            return Err(bad(format!("{len} bytes, more than the {MAX_MODEL_BYTES} this runtime accepts")));
        }
        let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let folder = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        };
        Self::from_bytes_with(&bytes, &name, Some(&folder), opts)
    }

    /// [`Model::load`] from the bytes of a model file; `name` names it in errors. External data
    /// is read from `folder` (and must stay inside it); with `folder` `None` a model with
    /// external data is refused.
    pub fn from_bytes(bytes: &[u8], name: &str, folder: Option<&Path>) -> Result<Model> {
        Self::from_bytes_with(bytes, name, folder, LoadOptions::default())
    }

    /// [`Model::from_bytes`] with the engine and the number of concurrent runs chosen.
    pub fn from_bytes_with(bytes: &[u8], name: &str, folder: Option<&Path>, opts: LoadOptions) -> Result<Model> {
        let bad = |problem: String| RuntimeError::Model { path: name.to_string(), problem };
        let (proto, info) = Self::check_bytes(bytes, name, folder.is_some())?;
        let mut fused_blocks = 0;
        let engine: Box<dyn Engine> = match opts.engine {
            EngineKind::Tract => {
                let folder = folder.map(|p| p.display().to_string());
                // The shape every full clip of a crowded video has; its plan is built here.
                let e = TractEngine::new(&proto, folder.as_deref(), [1, info.t_max, info.n_max], &opts).map_err(&bad)?;
                fused_blocks = e.fused_blocks();
                Box::new(e)
            }
            EngineKind::Ort => {
                let has_external = proto.graph.as_ref().is_some_and(|g| g.initializer.iter().any(|i| !i.external_data.is_empty()));
                let file = match (has_external, folder) {
                    (true, Some(f)) => Some(f.join(Path::new(name).file_name().unwrap_or_default())),
                    _ => None,
                };
                Box::new(OrtEngine::new(bytes, file.as_deref(), opts.threads).map_err(|e| bad(e.to_string()))?)
            }
        };
        Ok(Model { info, engine, path: name.to_string(), fused_blocks })
    }

    /// A model whose runs go to an engine made elsewhere (candle, from the same weights, in
    /// `potr3d-model`): the file at `path` is read and checked as [`Model::load`] does, and its
    /// metadata drives everything around the engine. `make` gets that metadata (to check that
    /// its weights are the file's).
    pub fn with_engine(path: &Path, make: impl FnOnce(&ModelInfo) -> std::result::Result<Box<dyn Engine>, EngineError>) -> Result<Model> {
        let name = path.display().to_string();
        let bad = |problem: String| RuntimeError::Model { path: name.clone(), problem };
        let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let (_, info) = Self::check_bytes(&bytes, &name, true)?;
        let engine = make(&info).map_err(|e| bad(e.to_string()))?;
        Ok(Model { info, engine, path: name, fused_blocks: 0 })
    }

    /// How many transformer blocks the tract engine runs as one fused node each (0: the plain
    /// graph, or another engine).
    pub fn fused_blocks(&self) -> usize {
        self.fused_blocks
    }

    /// The engine's name ("tract", "ort", "candle").
    pub fn engine_name(&self) -> &'static str {
        self.engine.name()
    }

    /// Every check [`Model::from_bytes`] makes before handing the graph to tract: the protobuf
    /// parses, the metadata is a potr3d model's, every op and the opset are ones the exporter
    /// emits, initializer shapes agree with their data, and external data (refused unless
    /// `allow_external`) stays inside the model's folder.
    pub fn check_bytes(bytes: &[u8], name: &str, allow_external: bool) -> Result<(pb::ModelProto, ModelInfo)> {
        let bad = |problem: String| RuntimeError::Model { path: name.to_string(), problem };
        if bytes.is_empty() {
            return Err(bad("the file is empty".into()));
        }
        if bytes.len() as u64 > MAX_MODEL_BYTES {
            return Err(bad(format!("{} bytes, more than the {MAX_MODEL_BYTES} this runtime accepts", bytes.len())));
        }
        let proto = pb::ModelProto::decode(bytes).map_err(|e| bad(format!("not a valid ONNX file (truncated or corrupted?): {e}")))?;
        let info = Self::describe_proto(&proto, bytes).map_err(&bad)?;
        let graph = proto.graph.as_ref().ok_or_else(|| bad("the file has no graph".into()))?;
        for init in &graph.initializer {
            check_initializer(init, allow_external).map_err(&bad)?;
        }
        Ok((proto, info))
    }

    fn describe_proto(proto: &pb::ModelProto, bytes: &[u8]) -> std::result::Result<ModelInfo, String> {
        let props = &proto.metadata_props;
        let get = |k: &str| meta(props, k).ok_or_else(|| format!("metadata key {k} is missing: this is not a potr3d model"));
        let version = get(KEY_FORMAT_VERSION)?;
        if version != FORMAT_VERSION {
            return Err(format!("model format version {version}; this runtime reads version {FORMAT_VERSION}"));
        }
        let opset = proto.opset_import.iter().find(|o| contract::is_default_domain(&o.domain)).map(|o| o.version).unwrap_or(0);
        if !ACCEPTED_OPSETS.contains(&opset) {
            return Err(format!("opset {opset}; potr3d exports opset {OPSET}"));
        }
        let graph = proto.graph.as_ref().ok_or("the file has no graph")?;
        for n in &graph.node {
            if !contract::is_default_domain(&n.domain) {
                return Err(format!("node {} uses op {}::{} which potr3d does not export", n.name, n.domain, n.op_type));
            }
            if !OPS.contains(&n.op_type.as_str()) {
                return Err(format!("node {} uses op {} which potr3d does not export", n.name, n.op_type));
            }
            for a in &n.attribute {
                if matches!(a.name.as_str(), "axis" | "axes" | "perm") {
                    if let Some(v) =
                        std::iter::once(a.i).chain(a.ints.iter().copied()).find(|v| !(-(MAX_RANK as i64)..MAX_RANK as i64).contains(v))
                    {
                        return Err(format!(
                            "node {} ({}) has attribute {} = {v}, outside the ranks potr3d exports",
                            n.name, n.op_type, a.name
                        ));
                    }
                }
                // A repeated axis (fuzzing found `perm` [0, 0, 3, 2, 4]) sends tract into a
                // minute of allocation before it fails.
                let mut sorted = a.ints.clone();
                sorted.sort_unstable();
                let repeated = sorted.windows(2).any(|w| w[0] == w[1]);
                let not_permutation = a.name == "perm" && sorted.iter().enumerate().any(|(i, &v)| v != i as i64);
                if matches!(a.name.as_str(), "axes" | "perm") && (repeated || not_permutation) {
                    return Err(format!(
                        "node {} ({}) has attribute {} = {:?}, {}",
                        n.name,
                        n.op_type,
                        a.name,
                        a.ints,
                        if a.name == "perm" { "not a permutation" } else { "with a repeated axis" }
                    ));
                }
            }
        }
        let json = |k: &str| -> std::result::Result<serde_json::Value, String> {
            serde_json::from_str(get(k)?).map_err(|e| format!("metadata {k}: {e}"))
        };
        let number = |k: &str| -> std::result::Result<f64, String> { get(k)?.parse::<f64>().map_err(|e| format!("metadata {k}: {e}")) };
        let joints: Vec<String> = serde_json::from_value(json(KEY_JOINTS)?).map_err(|e| format!("metadata {KEY_JOINTS}: {e}"))?;
        let parents: Vec<i32> = serde_json::from_value(json(KEY_PARENTS)?).map_err(|e| format!("metadata {KEY_PARENTS}: {e}"))?;
        if joints.len() != parents.len() || joints.is_empty() {
            return Err(format!("metadata lists {} joints but {} parents", joints.len(), parents.len()));
        }
        let joint_set = get(KEY_JOINT_SET)?.to_string();
        let expected = potr3d_core::JointSet::by_name(&joint_set).ok_or_else(|| format!("unknown joint set {joint_set}"))?;
        if joints.iter().map(|s| s.as_str()).ne(expected.joints.iter().copied()) || parents != expected.parents {
            return Err(format!("the joints in the metadata disagree with the {joint_set} joint set"));
        }
        let (t_max, n_max) = (number(KEY_T_MAX)?, number(KEY_N_MAX)?);
        if !((1.0..=4096.0).contains(&t_max) && (1.0..=64.0).contains(&n_max)) {
            return Err(format!("metadata t_max {t_max} / n_max {n_max} out of range"));
        }
        let mask_threshold = number(KEY_MASK_THRESHOLD)? as f32;
        if !(0.0..=1.0).contains(&mask_threshold) {
            return Err(format!("metadata mask_threshold {mask_threshold} outside [0, 1]"));
        }
        let config = json(KEY_CONFIG)?;
        let focal_over_width = match config.get("focal_over_width") {
            None | Some(serde_json::Value::Null) => None,
            Some(v) => {
                let r: [f32; 2] = serde_json::from_value(v.clone()).map_err(|e| format!("metadata config focal_over_width: {e}"))?;
                if !(r[0].is_finite() && r[1].is_finite() && 0.0 < r[0] && r[0] <= r[1]) {
                    return Err(format!("metadata config focal_over_width {r:?} is not a range of positive focal lengths"));
                }
                Some(r)
            }
        };
        Ok(ModelInfo {
            name: get(KEY_NAME)?.to_string(),
            format_version: version.to_string(),
            joint_set,
            joints,
            parents,
            mask_threshold,
            t_max: t_max as usize,
            n_max: n_max as usize,
            parameters: number(KEY_PARAMETERS)? as u64,
            config,
            focal_over_width,
            opset,
            sha256: Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect(),
            file_bytes: bytes.len() as u64,
        })
    }

    /// What the model file says about itself (the `describe` of the API).
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    /// Runs one batch through the graph.
    pub fn run(&self, batch: &InputBatch) -> Result<RunOutput> {
        let k = self.info.joints.len();
        if batch.k != k {
            return Err(RuntimeError::Input(format!("the batch has {} joints per person, the model {k}", batch.k)));
        }
        if batch.t == 0 || batch.t > self.info.t_max {
            return Err(RuntimeError::Input(format!("a clip of {} frames; the model takes 1 to {}", batch.t, self.info.t_max)));
        }
        if batch.b == 0 || batch.n == 0 {
            return Err(RuntimeError::Input("a batch with no items or no persons".into()));
        }
        let out = self.engine.run(batch).map_err(|e| RuntimeError::Inference(e.to_string()))?;
        let want = batch.b * batch.t * batch.n * k * 3;
        for (name, v) in [(OUTPUTS[0], &out.joints_cam), (OUTPUTS[1], &out.raw)] {
            if v.len() != want {
                return Err(RuntimeError::Inference(format!(
                    "the {} engine returned {} values for {name}, expected {want}",
                    self.engine.name(),
                    v.len()
                )));
            }
        }
        Ok(out)
    }
}

/// An initializer's dims must be non-negative, not absurd, and agree with the data it carries, so
/// that nothing is allocated from a size the file merely claims.
fn check_initializer(init: &pb::TensorProto, allow_external: bool) -> std::result::Result<(), String> {
    let mut count: u64 = 1;
    for &d in &init.dims {
        let d = u64::try_from(d).map_err(|_| format!("initializer {} has a negative dimension {d}", init.name))?;
        count = count.checked_mul(d).filter(|&c| c <= MAX_TENSOR_ELEMENTS).ok_or_else(|| {
            format!(
                "initializer {} declares dims {:?}, more than the {MAX_TENSOR_ELEMENTS} elements this runtime accepts",
                init.name, init.dims
            )
        })?;
    }
    if !init.external_data.is_empty() || init.data_location == Some(pb::tensor_proto::DataLocation::External as i32) {
        if !allow_external {
            return Err(format!("initializer {} keeps its data outside the file, and no folder was given to read it from", init.name));
        }
        let location = init.external_data.iter().find(|e| e.key == "location").map(|e| e.value.as_str()).unwrap_or("");
        if !is_inside_folder(location) {
            return Err(format!("initializer {} points its external data at {location:?}, outside the model's folder", init.name));
        }
        return Ok(());
    }
    let elem_bytes: u64 = match pb::tensor_proto::DataType::try_from(init.data_type) {
        Ok(pb::tensor_proto::DataType::Float | pb::tensor_proto::DataType::Int32) => 4,
        Ok(pb::tensor_proto::DataType::Int64 | pb::tensor_proto::DataType::Double) => 8,
        Ok(pb::tensor_proto::DataType::Bool | pb::tensor_proto::DataType::Int8 | pb::tensor_proto::DataType::Uint8) => 1,
        _ => return Err(format!("initializer {} has data type {}, which potr3d does not export", init.name, init.data_type)),
    };
    let held = if !init.raw_data.is_empty() {
        if init.raw_data.len() as u64 != count * elem_bytes {
            return Err(format!(
                "initializer {} declares dims {:?} ({count} values) but holds {} bytes of data (truncated or corrupted?)",
                init.name,
                init.dims,
                init.raw_data.len()
            ));
        }
        return Ok(());
    } else {
        (init.float_data.len() + init.int32_data.len() + init.int64_data.len() + init.double_data.len() + init.uint64_data.len()) as u64
    };
    if held != count {
        return Err(format!(
            "initializer {} declares dims {:?} ({count} values) but holds {held} (truncated or corrupted?)",
            init.name, init.dims
        ));
    }
    Ok(())
}

thread_local! {
    static QUIET_PANICS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f`, turning a panic into `Err(payload)` without printing it: the panic hook in place
/// (the default one, a test harness's or a fuzzer's) is skipped on this thread only, and only
/// while `f` runs.
pub(crate) fn quietly<T>(f: impl FnOnce() -> T) -> std::thread::Result<T> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET_PANICS.with(|q| q.get()) {
                previous(info)
            }
        }));
    });
    let was = QUIET_PANICS.with(|q| q.replace(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET_PANICS.with(|q| q.set(was));
    r
}

/// The message of a caught panic.
pub(crate) fn panic_text(payload: &Box<dyn std::any::Any + Send>) -> &str {
    let text = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("a panic without a message");
    text.lines().next().unwrap_or(text)
}

/// A relative path with no `..`, no root and no prefix: it cannot leave the model's folder.
fn is_inside_folder(location: &str) -> bool {
    let p = Path::new(location);
    !location.is_empty() && p.components().all(|c| matches!(c, Component::Normal(_) | Component::CurDir))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn external_data_paths_must_stay_inside() {
        assert!(is_inside_folder("weights.bin"));
        assert!(is_inside_folder("data/weights.bin"));
        assert!(!is_inside_folder("../secret"));
        assert!(!is_inside_folder("data/../../secret"));
        assert!(!is_inside_folder("/etc/passwd"));
        assert!(!is_inside_folder(""));
    }
}
