//! What an exported file says about itself, in ONNX `metadata_props`. The keys and the format
//! version are the contract with the runtime, so they live in [`potr3d_core::contract`].

use potr3d_core::contract::{
    io_description, FORMAT_VERSION, KEY_CONFIG, KEY_FORMAT_VERSION, KEY_IO, KEY_JOINTS, KEY_JOINT_SET, KEY_MASK_THRESHOLD, KEY_NAME,
    KEY_N_MAX, KEY_PARAMETERS, KEY_PARENTS, KEY_T_MAX,
};
use potr3d_model::{Config, Lifter, ModelError};
use tract_onnx::pb;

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
            kv(KEY_IO, io_description()),
        ]
    }
}
