//! The contract between the exporter (`potr3d-export`) and the runtime (`potr3d-runtime`):
//! every name, key and version that one side writes into an ONNX file and the other reads back.
//!
//! It lives here, in the crate both depend on, so that each string is spelled once: the
//! exporter writes these names, the runtime and the tests look them up, and a rename on one
//! side cannot leave the other reading a name that no longer exists.

use std::ops::RangeInclusive;

/// The opset the exporter targets: LayerNormalization exists (17) and Reduce* still take
/// `axes` as an attribute (from 18 they take an input, and tract given the attribute form
/// silently reduces over every axis; ARCHITECTURE.md, "Facts the code relies on").
pub const OPSET: i64 = 17;
/// The IR version matching opset 17.
pub const IR_VERSION: i64 = 8;
/// The default-domain opsets the runtime loads.
pub const ACCEPTED_OPSETS: RangeInclusive<i64> = OPSET..=18;

/// The ops (default domain) that the exporter emits. The runtime refuses a file with any other
/// op (it was not made by the exporter), naming the op; the exporter's tests fail if it emits
/// one that is missing here.
pub const OPS: &[&str] = &[
    "Add",
    "Sub",
    "Mul",
    "Div",
    "MatMul",
    "Reshape",
    "Transpose",
    "Slice",
    "Shape",
    "Concat",
    "Expand",
    "Softmax",
    "ReduceMax",
    "ReduceSum",
    "GreaterOrEqual",
    "Cast",
    "Where",
    "LayerNormalization",
    "Erf",
    "Sqrt",
    "Identity",
];

/// True for the ONNX default domain, which a node or an opset import may spell either way.
pub fn is_default_domain(domain: &str) -> bool {
    domain.is_empty() || domain == "ai.onnx"
}

/// Symbolic dimensions of the graph inputs and outputs, bound by the runtime per call.
pub const DIM_BATCH: &str = "B";
pub const DIM_FRAMES: &str = "T";
pub const DIM_PERSONS: &str = "N";

pub const INPUT_KEYPOINTS: &str = "keypoints";
pub const INPUT_CONFIDENCE: &str = "confidence";
pub const INPUT_INTRINSICS: &str = "intrinsics";
pub const INPUT_IMAGE_SIZE: &str = "image_size";
/// The graph inputs in declaration order; the runtime feeds them by position.
pub const INPUTS: [&str; 4] = [INPUT_KEYPOINTS, INPUT_CONFIDENCE, INPUT_INTRINSICS, INPUT_IMAGE_SIZE];

pub const OUTPUT_JOINTS: &str = "joints_cam";
pub const OUTPUT_RAW: &str = "raw";
/// The graph outputs in declaration order; the runtime reads them by position.
pub const OUTPUTS: [&str; 2] = [OUTPUT_JOINTS, OUTPUT_RAW];

/// The version of this contract, in [`KEY_FORMAT_VERSION`]; the runtime reads only this one.
pub const FORMAT_VERSION: &str = "1";

/// Keys of the ONNX `metadata_props` the exporter writes and the runtime reads.
pub const KEY_FORMAT_VERSION: &str = "potr3d.format_version";
pub const KEY_NAME: &str = "potr3d.name";
/// The exporter's full model config, as JSON.
pub const KEY_CONFIG: &str = "potr3d.config";
pub const KEY_JOINT_SET: &str = "potr3d.joint_set";
/// The joint names, a JSON list.
pub const KEY_JOINTS: &str = "potr3d.joints";
/// The parent of each joint, a JSON list.
pub const KEY_PARENTS: &str = "potr3d.parents";
pub const KEY_MASK_THRESHOLD: &str = "potr3d.mask_threshold";
pub const KEY_T_MAX: &str = "potr3d.t_max";
pub const KEY_N_MAX: &str = "potr3d.n_max";
pub const KEY_PARAMETERS: &str = "potr3d.parameters";
/// [`io_description`], for people and other runtimes (the runtime does not read it).
pub const KEY_IO: &str = "potr3d.io";

/// The inputs and outputs in words, stored under [`KEY_IO`].
pub fn io_description() -> String {
    format!(
        "inputs: {INPUT_KEYPOINTS} [B,T,N,K,2] pixels, {INPUT_CONFIDENCE} [B,T,N,K] in [0,1], {INPUT_INTRINSICS} [B,4] (fx,fy,cx,cy) pixels, \
         {INPUT_IMAGE_SIZE} [B,2] (width,height) pixels; outputs: {OUTPUT_JOINTS} [B,T,N,K,3] metres in camera space \
         (x right, y down, z forward), {OUTPUT_RAW} [B,T,N,K,3] head output (root: screen x, screen y, depth / (2 fx / width); \
         others: metric offset from the root); T <= t_max"
    )
}
