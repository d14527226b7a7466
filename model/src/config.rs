//! The lifter's hyper-parameters. Stored in every checkpoint and in every exported `.onnx`
//! (metadata key `potr3d.config`), so a model file describes itself.

use crate::ModelError;
use potr3d_core::JointSet;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// A short name carried into outputs (`model.name`).
    pub name: String,
    /// The joint set; only "body15" exists today.
    pub joint_set: String,
    /// Longest clip in frames; shorter clips use the first T rows of the temporal encoding.
    pub t_max: usize,
    /// The number of person slots the model was trained for.
    pub n_max: usize,
    /// Token width D.
    pub dim: usize,
    /// Number of layers L, each SPST -> IPST -> SJTT.
    pub layers: usize,
    pub heads: usize,
    /// MLP hidden width = mlp_ratio * dim.
    pub mlp_ratio: f64,
    pub dropout: f64,
    /// Largest stochastic-depth rate; the 3 * L blocks ramp linearly from 0 to this.
    pub drop_path: f64,
    /// Keypoints whose confidence is below this become the mask token.
    pub mask_threshold: f32,
    pub layer_norm_eps: f64,
    /// A constant added to the head's root depth output before decoding, in the raw unit
    /// (depth / focal in screen units): the network starts from a person about this far away
    /// (4 x 2 fx / w, 7.6 m for fx = 0.95 w) instead of at the camera.
    #[serde(default = "default_root_depth_prior")]
    pub root_depth_prior: f32,
    /// How keypoints enter the tokens. `true`: each person's keypoints relative to the mean of
    /// its valid keypoints in that frame, divided by the person's 2D size (the RMS spread of its
    /// valid keypoints, averaged over the clip), with the absolute screen position and size as
    /// extra features; the root is decoded relative to that centre and size (depth = metric
    /// size / 2D size). `false`: raw screen coordinates (models made before this switch, which
    /// collapsed to a mean pose: the pose differences were 1 to 5 % of the input's range).
    #[serde(default)]
    pub person_norm: bool,
    /// With `person_norm`: the root's raw depth (depth / focal in screen units) is
    /// `(root_size_prior + head) / size`, `size` the person's 2D RMS spread in screen units; this
    /// is the typical metric RMS spread of a person's keypoints seen by the camera (metres).
    #[serde(default = "default_root_size_prior")]
    pub root_size_prior: f32,
    /// With `person_norm`: the root's image position is corrected from the midpoint of the two
    /// hip keypoints where both are valid (the 2D gives the pelvis there, to a pixel or two),
    /// and from the mean of the valid keypoints elsewhere. `false` (models before this switch):
    /// always from the mean, which left the root 3 times further off across the line of sight
    /// than the hips' midpoint.
    #[serde(default)]
    pub root_from_hips: bool,
    /// Ablation switch: with `false` the layers have no IPST block (persons never see each
    /// other). Shipped models keep it on.
    #[serde(default = "default_true")]
    pub ipst: bool,
    /// Ablation switch: with `false` the layers have no SJTT block (no attention over time).
    #[serde(default = "default_true")]
    pub sjtt: bool,
    /// The focal lengths, over the image width, the model was trained on (the data engine's
    /// `focal_over_width`; the trainer writes it). The runtime shows the network a camera
    /// outside them as the same rays through the nearest lens inside (`potr3d_runtime::LensUse`).
    /// `None` for models made before this field: cameras are taken as given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_over_width: Option<[f32; 2]>,
}

fn default_true() -> bool {
    true
}

fn default_root_depth_prior() -> f32 {
    4.0
}

fn default_root_size_prior() -> f32 {
    0.36
}

impl Default for Config {
    /// The default config: small enough to train on two CPU cores, the shape measured in
    /// docs/performance.md.
    fn default() -> Self {
        Config {
            name: "potr3d-d64-l3".into(),
            joint_set: "body15".into(),
            t_max: 27,
            n_max: 3,
            dim: 64,
            layers: 3,
            heads: 8,
            mlp_ratio: 2.0,
            dropout: 0.1,
            drop_path: 0.1,
            mask_threshold: 0.3,
            layer_norm_eps: 1e-5,
            root_depth_prior: default_root_depth_prior(),
            person_norm: true,
            root_size_prior: default_root_size_prior(),
            root_from_hips: true,
            ipst: true,
            sjtt: true,
            focal_over_width: None,
        }
    }
}

impl Config {
    pub fn joint_set(&self) -> Result<JointSet, ModelError> {
        JointSet::by_name(&self.joint_set).ok_or_else(|| ModelError::Config(format!("unknown joint set \"{}\"", self.joint_set)))
    }

    /// Number of joints K.
    pub fn joints(&self) -> usize {
        self.joint_set().map(|j| j.len()).unwrap_or(0)
    }

    pub fn head_dim(&self) -> usize {
        self.dim / self.heads
    }

    /// Numbers per keypoint fed to the embedding: screen x, y; or, with `person_norm`, the
    /// normalised x, y, the person's screen centre x, y and its 2D size.
    pub fn input_features(&self) -> usize {
        if self.person_norm {
            5
        } else {
            2
        }
    }

    pub fn mlp_hidden(&self) -> usize {
        (self.dim as f64 * self.mlp_ratio).round() as usize
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: String| Err(ModelError::Config(m));
        let js = self.joint_set()?;
        if js.root() != 0 {
            return bad("the root joint must come first".into());
        }
        if self.t_max == 0 || self.t_max > 4096 {
            return bad(format!("t_max must be in 1..=4096, found {}", self.t_max));
        }
        if self.n_max == 0 || self.n_max > 64 {
            return bad(format!("n_max must be in 1..=64, found {}", self.n_max));
        }
        if self.dim == 0 || self.heads == 0 || self.dim % self.heads != 0 {
            return bad(format!("dim ({}) must be a positive multiple of heads ({})", self.dim, self.heads));
        }
        if self.dim > 4096 || self.layers > 64 {
            return bad(format!("dim {} / layers {} out of range", self.dim, self.layers));
        }
        if !(self.mlp_ratio > 0.0 && self.mlp_ratio <= 16.0) || self.mlp_hidden() == 0 {
            return bad(format!("mlp_ratio must be in (0, 16], found {}", self.mlp_ratio));
        }
        for (what, p) in [("dropout", self.dropout), ("drop_path", self.drop_path)] {
            if !(0.0..1.0).contains(&p) {
                return bad(format!("{what} must be in [0, 1), found {p}"));
            }
        }
        if !(0.0..=1.0).contains(&self.mask_threshold) {
            return bad(format!("mask_threshold must be in [0, 1], found {}", self.mask_threshold));
        }
        if !(self.root_depth_prior.is_finite() && self.root_depth_prior.abs() < 1000.0) {
            return bad(format!("root_depth_prior must be a finite number, found {}", self.root_depth_prior));
        }
        if !(self.root_size_prior.is_finite() && self.root_size_prior > 0.0 && self.root_size_prior < 100.0) {
            return bad(format!("root_size_prior must be in (0, 100) metres, found {}", self.root_size_prior));
        }
        if self.root_from_hips && !(self.person_norm && js.index_of("l_hip").is_some() && js.index_of("r_hip").is_some()) {
            return bad("root_from_hips needs person_norm and a joint set with l_hip and r_hip".into());
        }
        if !(self.layer_norm_eps > 0.0 && self.layer_norm_eps < 1.0) {
            return bad(format!("layer_norm_eps must be in (0, 1), found {}", self.layer_norm_eps));
        }
        Ok(())
    }

    pub fn from_json(text: &str) -> Result<Self, ModelError> {
        let cfg: Config = serde_json::from_str(text).map_err(|e| ModelError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn from_file(path: &std::path::Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ModelError::File { path: path.display().to_string(), problem: format!("cannot read config: {e}") })?;
        Self::from_json(&text).map_err(|e| ModelError::File { path: path.display().to_string(), problem: e.to_string() })
    }

    /// Multiply-adds x 2 of one forward pass over a clip of `t` frames and `n` persons (batch 1):
    /// the matrix products of every linear layer and attention; element-wise work is not counted.
    pub fn flops_per_clip(&self, t: usize, n: usize) -> u64 {
        let (k, d, h) = (self.joints() as u64, self.dim as u64, self.mlp_hidden() as u64);
        let (t, n) = (t as u64, n as u64);
        let tokens = t * n * k;
        let linear = |i: u64, o: u64| 2 * tokens * i * o;
        // q, k, v, out projections and the MLP of one block.
        let block_linear = 4 * linear(d, d) + linear(d, h) + linear(h, d);
        // scores and weighted sum: 2 * 2 * S * S * D per sequence.
        let attn = |seqs: u64, s: u64| 4 * seqs * s * s * d;
        let mut per_layer = block_linear + attn(t * n, k);
        if self.ipst {
            per_layer += block_linear + attn(t, n * k);
        }
        if self.sjtt {
            per_layer += block_linear + attn(n * k, t);
        }
        linear(self.input_features() as u64, d) + self.layers as u64 * per_layer + linear(d, 3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_configs_are_refused() {
        Config::default().validate().unwrap();
        let c = Config { heads: 7, ..Config::default() };
        assert!(c.validate().unwrap_err().to_string().contains("multiple of heads"));
        let c = Config { joint_set: "coco99".into(), ..Config::default() };
        assert!(c.validate().unwrap_err().to_string().contains("unknown joint set"));
        assert!(Config::from_json("{\"name\":\"x\"}").is_err());
    }

    #[test]
    fn flop_count_scales_with_tokens() {
        let c = Config::default();
        let f1 = c.flops_per_clip(27, 1);
        let f3 = c.flops_per_clip(27, 3);
        assert!(f3 > 3 * f1 - f1 / 2 && f3 < 4 * f1, "{f1} {f3}");
    }
}
