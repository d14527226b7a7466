//! What an exported file says about itself, in ONNX `metadata_props`. The runtime reads these
//! keys back; they are the contract between exporter and runtime.

use potr3d_model::{Config, Lifter, ModelError};
use tract_onnx::pb;

pub const FORMAT_VERSION: &str = "1";
pub const KEY_FORMAT_VERSION: &str = "potr3d.format_version";
pub const KEY_NAME: &str = "potr3d.name";
pub const KEY_CONFIG: &str = "potr3d.config";
pub const KEY_JOINT_SET: &str = "potr3d.joint_set";
pub const KEY_JOINTS: &str = "potr3d.joints";
pub const KEY_PARENTS: &str = "potr3d.parents";
pub const KEY_MASK_THRESHOLD: &str = "potr3d.mask_threshold";
pub const KEY_T_MAX: &str = "potr3d.t_max";
pub const KEY_N_MAX: &str = "potr3d.n_max";
pub const KEY_PARAMETERS: &str = "potr3d.parameters";
pub const KEY_IO: &str = "potr3d.io";

#[derive(Debug, Clone)]
pub struct ModelMetadata {
    pub cfg: Config,
    pub joints: Vec<String>,
    pub parents: Vec<i32>,
    pub parameters: usize,
}

impl ModelMetadata {
    pub fn for_lifter(lifter: &Lifter) -> Result<Self, ModelError> {
        let js = lifter.cfg.joint_set()?;
        Ok(ModelMetadata {
            cfg: lifter.cfg.clone(),
            joints: js.joints.iter().map(|s| s.to_string()).collect(),
            parents: js.parents.to_vec(),
            parameters: lifter.param_count(),
        })
    }

    pub fn to_props(&self) -> Vec<pb::StringStringEntryProto> {
        let kv = |k: &str, v: String| pb::StringStringEntryProto { key: k.to_string(), value: v };
        vec![
            kv(KEY_FORMAT_VERSION, FORMAT_VERSION.into()),
            kv(KEY_NAME, self.cfg.name.clone()),
            kv(KEY_CONFIG, serde_json::to_string(&self.cfg).expect("config serialises")),
            kv(KEY_JOINT_SET, self.cfg.joint_set.clone()),
            kv(KEY_JOINTS, serde_json::to_string(&self.joints).expect("strings serialise")),
            kv(KEY_PARENTS, serde_json::to_string(&self.parents).expect("ints serialise")),
            kv(KEY_MASK_THRESHOLD, self.cfg.mask_threshold.to_string()),
            kv(KEY_T_MAX, self.cfg.t_max.to_string()),
            kv(KEY_N_MAX, self.cfg.n_max.to_string()),
            kv(KEY_PARAMETERS, self.parameters.to_string()),
            kv(
                KEY_IO,
                "inputs: keypoints [B,T,N,K,2] pixels, confidence [B,T,N,K] in [0,1], intrinsics [B,4] (fx,fy,cx,cy) pixels, \
                 image_size [B,2] (width,height) pixels; outputs: joints_cam [B,T,N,K,3] metres in camera space \
                 (x right, y down, z forward), raw [B,T,N,K,3] head output (root: screen x, screen y, depth / (2 fx / width); \
                 others: metric offset from the root); T <= t_max"
                    .into(),
            ),
        ]
    }
}
