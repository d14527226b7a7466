//! The POTR-3D lifter: embedding, L x (SPST, IPST, SJTT), head, decoding to metres.
//!
//! Every `forward` is generic over [`Graph`], so the same code runs in candle and is emitted to
//! ONNX. Shapes in comments: B batch, T frames, N persons, K joints, D width, H heads.

use crate::config::Config;
use crate::graph::{AttentionParams, BlockParams, Dim, GResult, Graph, GraphError, LayerNormParams, LinearParams, MlpParams, Param};
use crate::Result;
use candle_core::Tensor;
use candle_nn::{Init, VarBuilder};

/// Standard deviation of the truncated-normal-like init of weights and embeddings (ViT's).
const INIT_STD: f64 = 0.02;
/// Added to attention scores of keys that belong to an empty person slot.
const MASKED_SCORE: f32 = -1e9;

fn param(vb: &VarBuilder, shape: &[usize], name: &str, init: Init) -> Result<Param> {
    let value = vb.get_with_hints(shape, name, init)?;
    let prefix = vb.prefix();
    let name = if prefix.is_empty() { name.to_string() } else { format!("{prefix}.{name}") };
    Ok(Param { name, value })
}

fn linear(vb: &VarBuilder, inp: usize, out: usize) -> Result<LinearParams> {
    Ok(LinearParams {
        weight: param(vb, &[out, inp], "weight", Init::Randn { mean: 0.0, stdev: INIT_STD })?,
        bias: param(vb, &[out], "bias", Init::Const(0.0))?,
    })
}

fn layer_norm(vb: &VarBuilder, dim: usize, eps: f64) -> Result<LayerNormParams> {
    Ok(LayerNormParams { gamma: param(vb, &[dim], "weight", Init::Const(1.0))?, beta: param(vb, &[dim], "bias", Init::Const(0.0))?, eps })
}

fn mlp(cfg: &Config, vb: VarBuilder) -> Result<MlpParams> {
    Ok(MlpParams {
        fc1: linear(&vb.pp("fc1"), cfg.dim, cfg.mlp_hidden())?,
        fc2: linear(&vb.pp("fc2"), cfg.mlp_hidden(), cfg.dim)?,
        dropout: cfg.dropout,
    })
}

fn self_attention(cfg: &Config, vb: VarBuilder) -> Result<AttentionParams> {
    let d = cfg.dim;
    Ok(AttentionParams {
        q: linear(&vb.pp("q"), d, d)?,
        k: linear(&vb.pp("k"), d, d)?,
        v: linear(&vb.pp("v"), d, d)?,
        out: linear(&vb.pp("out"), d, d)?,
        heads: cfg.heads,
        dim: d,
        dropout: cfg.dropout,
    })
}

/// Two-layer MLP with exact GELU.
fn mlp_forward<G: Graph>(p: &MlpParams, g: &mut G, x: &G::T) -> GResult<G::T> {
    let h = g.linear(x, &p.fc1)?;
    let h = g.gelu(&h)?;
    let y = g.linear(&h, &p.fc2)?;
    g.dropout(&y, p.dropout)
}

/// Multi-head self-attention over axis -2. x: [..., S, D]; bias broadcastable to [..., H, S, S].
fn attention_forward<G: Graph>(p: &AttentionParams, g: &mut G, x: &G::T, bias: Option<&G::T>) -> GResult<G::T> {
    let q = g.linear(x, &p.q)?;
    let k = g.linear(x, &p.k)?;
    let v = g.linear(x, &p.v)?;
    let a = g.attention(&q, &k, &v, bias, p.heads, p.dim)?;
    let y = g.linear(&a, &p.out)?;
    g.dropout(&y, p.dropout)
}

/// A pre-norm transformer block: x + attn(LN(x)), then x + mlp(LN(x)). Its parameters are the
/// graph's [`BlockParams`], so that a target can run the whole block in one piece.
#[derive(Debug, Clone)]
pub struct Block {
    params: BlockParams,
}

impl Block {
    pub fn new(cfg: &Config, vb: VarBuilder, drop_path: f64) -> Result<Self> {
        Ok(Block {
            params: BlockParams {
                norm1: layer_norm(&vb.pp("norm1"), cfg.dim, cfg.layer_norm_eps)?,
                attn: self_attention(cfg, vb.pp("attn"))?,
                norm2: layer_norm(&vb.pp("norm2"), cfg.dim, cfg.layer_norm_eps)?,
                mlp: mlp(cfg, vb.pp("mlp"))?,
                drop_path,
            },
        })
    }

    pub fn params(&self) -> &BlockParams {
        &self.params
    }

    /// x: [B, ..., S, D]
    pub fn forward<G: Graph>(&self, g: &mut G, x: &G::T, bias: Option<&G::T>) -> GResult<G::T> {
        let p = &self.params;
        let seq_axis = g.rank(x) - 2;
        if let Some(y) = g.fused_block(p, x, bias, seq_axis)? {
            return Ok(y);
        }
        let h = g.layer_norm(x, &p.norm1)?;
        let h = attention_forward(&p.attn, g, &h, bias)?;
        let h = g.drop_path(&h, p.drop_path)?;
        let x = g.add(x, &h)?;
        let h = g.layer_norm(&x, &p.norm2)?;
        let h = mlp_forward(&p.mlp, g, &h)?;
        let h = g.drop_path(&h, p.drop_path)?;
        g.add(&x, &h)
    }
}

/// One layer: SPST (over the K joints of a person in a frame), IPST (over all N*K tokens of a
/// frame) and SJTT (over the T frames of one joint of one person).
#[derive(Debug, Clone)]
pub struct Layer {
    spst: Block,
    /// `None` when the config switches the block off (ablations).
    ipst: Option<Block>,
    sjtt: Option<Block>,
    joints: usize,
    dim: usize,
}

impl Layer {
    /// `drop_path` gives the rates of the three blocks.
    pub fn new(cfg: &Config, vb: VarBuilder, drop_path: [f64; 3]) -> Result<Self> {
        Ok(Layer {
            spst: Block::new(cfg, vb.pp("spst"), drop_path[0])?,
            ipst: if cfg.ipst { Some(Block::new(cfg, vb.pp("ipst"), drop_path[1])?) } else { None },
            sjtt: if cfg.sjtt { Some(Block::new(cfg, vb.pp("sjtt"), drop_path[2])?) } else { None },
            joints: cfg.joints(),
            dim: cfg.dim,
        })
    }

    /// x: [B, T, N, K, D]; person_bias: [B, T, 1, 1, N*K] (0 or MASKED_SCORE per key).
    pub fn forward<G: Graph>(&self, g: &mut G, x: &G::T, person_bias: &G::T) -> GResult<G::T> {
        let (k, d) = (self.joints, self.dim);
        // SPST: attention over K, axis -2 of [B, T, N, K, D].
        let x = self.spst.forward(g, x, None)?;
        // IPST: [B, T, N, K, D] -> [B, T, N*K, D], attention over N*K.
        let x = match &self.ipst {
            Some(ipst) => {
                let xi = g.reshape(&x, &[Dim::Keep, Dim::Keep, Dim::Infer, Dim::Fixed(d)])?;
                let xi = ipst.forward(g, &xi, Some(person_bias))?;
                // [B, T, N*K, D] -> [B, T, N, K, D]
                g.reshape(&xi, &[Dim::Keep, Dim::Keep, Dim::Infer, Dim::Fixed(k), Dim::Fixed(d)])?
            }
            None => x,
        };
        // SJTT: [B, T, N, K, D] -> [B, N, K, T, D], attention over T. A fused block attends
        // over axis 1 in place and needs neither transpose.
        match &self.sjtt {
            Some(sjtt) => {
                if let Some(y) = g.fused_block(sjtt.params(), &x, None, 1)? {
                    return Ok(y);
                }
                let xt = g.transpose(&x, &[0, 2, 3, 1, 4])?;
                let xt = sjtt.forward(g, &xt, None)?;
                // [B, N, K, T, D] -> [B, T, N, K, D]
                g.transpose(&xt, &[0, 3, 1, 2, 4])
            }
            None => Ok(x),
        }
    }
}

/// Inputs of one forward pass.
#[derive(Debug, Clone)]
pub struct LifterInputs<T> {
    /// [B, T, N, K, 2] pixels.
    pub keypoints: T,
    /// [B, T, N, K] detector confidence; below the config's threshold the keypoint is masked.
    pub confidence: T,
    /// [B, 4] (fx, fy, cx, cy) in pixels.
    pub intrinsics: T,
    /// [B, 2] (width, height) in pixels.
    pub image_size: T,
}

#[derive(Debug, Clone)]
pub struct LifterOutputs<T> {
    /// [B, T, N, K, 3] metric camera coordinates (x right, y down, z forward).
    pub joints_cam: T,
    /// [B, T, N, K, 3] the head's output: for the root (screen x, screen y, depth / focal in
    /// screen units), for the other joints the metric offset from the root.
    pub raw: T,
}

/// The whole model.
#[derive(Debug, Clone)]
pub struct Lifter {
    pub cfg: Config,
    embed: LinearParams,
    mask_token: Param,
    spatial_pos: Param,
    temporal_pos: Param,
    layers: Vec<Layer>,
    head_norm: LayerNormParams,
    head: LinearParams,
    /// A learned bias per joint [K, 3] on the head's output: the root and the other joints
    /// regress quantities of different kinds and sizes.
    joint_bias: Param,
}

impl Lifter {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        cfg.validate()?;
        let (k, d) = (cfg.joints(), cfg.dim);
        let blocks = 3 * cfg.layers;
        // Stochastic depth grows linearly over the blocks, from 0 to cfg.drop_path.
        let rate = |i: usize| if blocks > 1 { cfg.drop_path * i as f64 / (blocks - 1) as f64 } else { 0.0 };
        let layers = (0..cfg.layers)
            .map(|l| Layer::new(cfg, vb.pp(format!("layers.{l}")), [rate(3 * l), rate(3 * l + 1), rate(3 * l + 2)]))
            .collect::<Result<Vec<_>>>()?;
        let randn = Init::Randn { mean: 0.0, stdev: INIT_STD };
        Ok(Lifter {
            cfg: cfg.clone(),
            embed: linear(&vb.pp("embed"), cfg.input_features(), d)?,
            mask_token: param(&vb, &[d], "mask_token", randn)?,
            spatial_pos: param(&vb, &[k, d], "spatial_pos", randn)?,
            temporal_pos: param(&vb, &[cfg.t_max, d], "temporal_pos", randn)?,
            layers,
            head_norm: layer_norm(&vb.pp("head_norm"), d, cfg.layer_norm_eps)?,
            head: linear(&vb.pp("head"), d, 3)?,
            joint_bias: param(&vb, &[k, 3], "joint_bias", Init::Const(0.0))?,
        })
    }

    /// Every parameter, in a fixed order.
    pub fn params(&self) -> Vec<&Param> {
        let mut out = vec![&self.embed.weight, &self.embed.bias, &self.mask_token, &self.spatial_pos, &self.temporal_pos];
        fn lin<'a>(o: &mut Vec<&'a Param>, l: &'a LinearParams) {
            o.extend([&l.weight, &l.bias]);
        }
        fn ln<'a>(o: &mut Vec<&'a Param>, l: &'a LayerNormParams) {
            o.extend([&l.gamma, &l.beta]);
        }
        for layer in &self.layers {
            for b in [Some(&layer.spst), layer.ipst.as_ref(), layer.sjtt.as_ref()].into_iter().flatten() {
                let b = b.params();
                ln(&mut out, &b.norm1);
                for l in [&b.attn.q, &b.attn.k, &b.attn.v, &b.attn.out, &b.mlp.fc1, &b.mlp.fc2] {
                    lin(&mut out, l);
                }
                ln(&mut out, &b.norm2);
            }
        }
        ln(&mut out, &self.head_norm);
        lin(&mut out, &self.head);
        out.push(&self.joint_bias);
        out
    }

    pub fn param_count(&self) -> usize {
        self.params().iter().map(|p| p.value.elem_count()).sum()
    }

    /// The parameters by name, for saving as safetensors.
    pub fn tensors(&self) -> std::collections::HashMap<String, Tensor> {
        self.params().into_iter().map(|p| (p.name.clone(), p.value.clone())).collect()
    }

    pub fn forward<G: Graph>(&self, g: &mut G, inp: &LifterInputs<G::T>) -> GResult<LifterOutputs<G::T>> {
        let (k, d) = (self.cfg.joints(), self.cfg.dim);
        let keep = Dim::Keep;
        let one = Dim::Fixed(1);

        // Per-batch camera scalars, each [B, 1, 1, 1, 1] so they broadcast over [B, T, N, K, 1].
        let per_item = |g: &mut G, x: &G::T, i: usize| -> GResult<G::T> {
            let c = g.slice(x, 1, i, i + 1)?; // [B, 1]
            g.reshape(&c, &[keep, one, one, one, one])
        };
        let width = per_item(g, &inp.image_size, 0)?;
        let height = per_item(g, &inp.image_size, 1)?;
        let (fx, fy) = (per_item(g, &inp.intrinsics, 0)?, per_item(g, &inp.intrinsics, 1)?);
        let (cx, cy) = (per_item(g, &inp.intrinsics, 2)?, per_item(g, &inp.intrinsics, 3)?);
        let two = g.scalar(2.0)?;
        let one_c = g.scalar(1.0)?;
        let s = g.div(&two, &width)?; // pixels -> screen scale 2 / w
        let aspect = g.div(&height, &width)?;

        // Screen coordinates: x * s - 1, y * s - h / w. [B, T, N, K, 2]
        let px = g.slice(&inp.keypoints, 4, 0, 1)?;
        let py = g.slice(&inp.keypoints, 4, 1, 2)?;
        let sx = g.mul(&px, &s)?;
        let sx = g.sub(&sx, &one_c)?;
        let sy = g.mul(&py, &s)?;
        let sy = g.sub(&sy, &aspect)?;
        let screen = g.concat(&[&sx, &sy], 4)?;

        let threshold = g.scalar(self.cfg.mask_threshold)?;
        let valid = g.greater_equal(&inp.confidence, &threshold)?; // [B, T, N, K] bool
        let valid5 = g.reshape(&valid, &[keep, keep, keep, keep, one])?; // [B, T, N, K, 1]
        let valid_f = g.to_f32(&valid)?;
        let valid5f = g.reshape(&valid_f, &[keep, keep, keep, keep, one])?; // [B, T, N, K, 1]
                                                                            // Masked keypoints are zeroed first: their coordinates may be anything finite, and
                                                                            // nothing computed from them may overflow (0 * inf is NaN).
        let zero = g.scalar(0.0)?;
        let screen = g.select(&valid5, &screen, &zero)?;
        // The mean of the person's valid keypoints in each frame, 0 for an empty slot.
        let sum_xy = g.reduce_sum(&screen, 3)?; // [B, T, N, 1, 2]
        let count = g.reduce_sum(&valid5f, 3)?; // [B, T, N, 1, 1]
        let has_any = g.greater_equal(&count, &one_c)?;
        let count = g.select(&has_any, &count, &one_c)?;
        let mean_xy = g.div(&sum_xy, &count)?; // [B, T, N, 1, 2]
        let person = self.cfg.person_norm.then(|| self.person_frame(g, &screen, &valid5f, &mean_xy, &count, &has_any)).transpose()?;

        // Tokens [B, T, N, K, D]; masked keypoints become the mask token.
        let features = match &person {
            Some(p) => p.features.clone(),
            None => screen.clone(),
        };
        let emb = g.linear(&features, &self.embed)?;
        let mask_token = g.param(&self.mask_token)?; // [D]
        let x = g.select(&valid5, &emb, &mask_token)?;
        let spatial = g.param(&self.spatial_pos)?; // [K, D]
        let x = g.add(&x, &spatial)?;
        let temporal = g.param(&self.temporal_pos)?; // [T_max, D]
        let temporal = g.slice_rows_like(&temporal, &inp.keypoints, 1)?; // [T, D]
        let temporal = g.reshape(&temporal, &[Dim::Infer, one, one, Dim::Fixed(d)])?; // [T, 1, 1, D]
        let x = g.add(&x, &temporal)?;
        let mut x = g.dropout(&x, self.cfg.dropout)?;

        // IPST key-padding bias: a person slot with no valid keypoint in a frame is empty there
        // and no token attends to it. [B, T, N, K] -> [B, T, 1, 1, N*K]
        let present = g.reduce_max_last(&valid_f)?; // [B, T, N, 1]
        let present = g.expand_like(&present, &valid_f)?; // [B, T, N, K]
        let present = g.sub(&present, &one_c)?; // 0 valid, -1 empty
        let big = g.scalar(-MASKED_SCORE)?;
        let bias = g.mul(&present, &big)?;
        let bias = g.reshape(&bias, &[keep, keep, one, one, Dim::Infer])?;

        for layer in &self.layers {
            x = layer.forward(g, &x, &bias)?;
        }

        // Head: [B, T, N, K, D] -> [B, T, N, K, 3], plus a bias per joint.
        let h = g.layer_norm(&x, &self.head_norm)?;
        let h = g.linear(&h, &self.head)?;
        let joint_bias = g.param(&self.joint_bias)?; // [K, 3]
        let h = g.add(&h, &joint_bias)?;
        // The root's raw output is the head's correction to a prior. Raw keeps its meaning
        // (screen x, screen y, depth / focal); the network only has to learn the difference.
        let h_root = g.slice(&h, 3, 0, 1)?; // [B, T, N, 1, 3]
        let (hx, hz) = (g.slice(&h_root, 4, 0, 2)?, g.slice(&h_root, 4, 2, 3)?);
        let (root_xy, root_z) = match &person {
            // Position: the keypoints' mean plus a correction in units of the person's 2D size.
            // Depth: a metric size over the 2D size (depth / focal = R / size for a person of RMS
            // spread R), the network correcting the typical R.
            Some(p) => {
                let anchor = if self.cfg.root_from_hips { self.hips_anchor(g, &screen, &valid5f, &mean_xy)? } else { mean_xy.clone() };
                let dxy = g.mul(&hx, &p.size)?;
                let root_xy = g.add(&anchor, &dxy)?;
                let prior = g.scalar(self.cfg.root_size_prior)?;
                let metric = g.add(&hz, &prior)?;
                (root_xy, g.div(&metric, &p.size)?)
            }
            // The mean of the valid keypoints, and the config's root_depth_prior.
            None => {
                let prior = g.scalar(self.cfg.root_depth_prior)?;
                (g.add(&hx, &mean_xy)?, g.add(&hz, &prior)?)
            }
        };
        let root_raw = g.concat(&[&root_xy, &root_z], 4)?;
        let rest_raw = g.slice(&h, 3, 1, k)?;
        let raw = g.concat(&[&root_raw, &rest_raw], 3)?;

        // Decode the root (joint 0): pixels from screen, depth from depth / focal_screen.
        let root = g.slice(&raw, 3, 0, 1)?; // [B, T, N, 1, 3]
        let (a, b, c) = (g.slice(&root, 4, 0, 1)?, g.slice(&root, 4, 1, 2)?, g.slice(&root, 4, 2, 3)?);
        let u = g.add(&a, &one_c)?;
        let u = g.div(&u, &s)?;
        let v = g.add(&b, &aspect)?;
        let v = g.div(&v, &s)?;
        let f_screen = g.mul(&fx, &s)?;
        let z = g.mul(&c, &f_screen)?;
        let du = g.sub(&u, &cx)?;
        let xm = g.mul(&du, &z)?;
        let xm = g.div(&xm, &fx)?;
        let dv = g.sub(&v, &cy)?;
        let ym = g.mul(&dv, &z)?;
        let ym = g.div(&ym, &fy)?;
        let root_cam = g.concat(&[&xm, &ym, &z], 4)?; // [B, T, N, 1, 3]
                                                      // Other joints: root + metric offset.
        let offsets = g.slice(&raw, 3, 1, k)?; // [B, T, N, K-1, 3]
        let others = g.add(&offsets, &root_cam)?;
        let joints_cam = g.concat(&[&root_cam, &others], 3)?;
        Ok(LifterOutputs { joints_cam, raw })
    }
}

/// A person's 2D frame of reference, for `person_norm` inputs.
struct PersonFrame<T> {
    /// [B, T, N, K, 5]: normalised x, y; screen centre x, y; 2D size x SIZE_FEATURE_SCALE.
    features: T,
    /// [B, 1, N, 1, 1]: the person's 2D size in screen units over the clip (1 for an empty slot).
    size: T,
}

/// Keeps the size feature near 1 (people span about 0.02 to 0.3 screen units of RMS spread).
const SIZE_FEATURE_SCALE: f32 = 10.0;
/// Added to the 2D variance (screen units squared) before the square root: a person whose valid
/// keypoints coincide still has a size (1e-3, a pixel or two).
const SIZE_EPS: f32 = 1e-6;

impl Lifter {
    /// The midpoint of the two hip keypoints where both are valid, else `mean_xy`.
    /// screen: [B, T, N, K, 2] with masked keypoints zeroed; valid5f: [B, T, N, K, 1];
    /// mean_xy: [B, T, N, 1, 2]. Returns [B, T, N, 1, 2].
    fn hips_anchor<G: Graph>(&self, g: &mut G, screen: &G::T, valid5f: &G::T, mean_xy: &G::T) -> GResult<G::T> {
        let js = self.cfg.joint_set().map_err(|e| GraphError::Emit(e.to_string()))?;
        let hip = |name: &str| js.index_of(name).ok_or_else(|| GraphError::Emit(format!("the joint set has no {name}")));
        let (l, r) = (hip("l_hip")?, hip("r_hip")?);
        let l_xy = g.slice(screen, 3, l, l + 1)?; // [B, T, N, 1, 2]
        let r_xy = g.slice(screen, 3, r, r + 1)?;
        let sum = g.add(&l_xy, &r_xy)?;
        let half = g.scalar(0.5)?;
        let mid = g.mul(&sum, &half)?;
        let l_ok = g.slice(valid5f, 3, l, l + 1)?; // [B, T, N, 1, 1], 1 valid / 0 masked
        let r_ok = g.slice(valid5f, 3, r, r + 1)?;
        let both = g.mul(&l_ok, &r_ok)?; // 1 where both are valid, else 0
        let both = g.greater_equal(&both, &half)?;
        g.select(&both, &mid, mean_xy)
    }

    /// screen: [B, T, N, K, 2] with masked keypoints zeroed; valid5f: [B, T, N, K, 1];
    /// mean_xy: [B, T, N, 1, 2]; count: [B, T, N, 1, 1] valid keypoints (at least 1);
    /// has_any: [B, T, N, 1, 1] whether the slot holds the person in that frame.
    fn person_frame<G: Graph>(
        &self,
        g: &mut G,
        screen: &G::T,
        valid5f: &G::T,
        mean_xy: &G::T,
        count: &G::T,
        has_any: &G::T,
    ) -> GResult<PersonFrame<G::T>> {
        let one = g.scalar(1.0)?;
        // Per frame: RMS distance of the valid keypoints from their mean. [B, T, N, 1, 1]
        let centred = g.sub(screen, mean_xy)?; // [B, T, N, K, 2]
        let centred = g.mul(&centred, valid5f)?;
        let sq = g.mul(&centred, &centred)?;
        let sq = g.reduce_sum(&sq, 4)?; // [B, T, N, K, 1]
        let var = g.reduce_sum(&sq, 3)?; // [B, T, N, 1, 1]
        let var = g.div(&var, count)?;
        let eps = g.scalar(SIZE_EPS)?;
        let var = g.add(&var, &eps)?;
        let size_t = g.sqrt(&var)?;
        // Over the clip: the mean over the frames where the person is seen, so one dropped
        // wrist does not rescale the whole pose. [B, 1, N, 1, 1]
        let seen = g.to_f32(has_any)?;
        let size_t = g.mul(&size_t, &seen)?;
        let size_sum = g.reduce_sum(&size_t, 1)?;
        let frames = g.reduce_sum(&seen, 1)?;
        let any_frame = g.greater_equal(&frames, &one)?;
        let frames = g.select(&any_frame, &frames, &one)?;
        let size = g.div(&size_sum, &frames)?;
        let size = g.select(&any_frame, &size, &one)?;
        let rel = g.div(&centred, &size)?; // [B, T, N, K, 2]; 0 where masked
                                           // Broadcast by adding to zeros of the token shape, not by Expand: tract 0.23's
                                           // declutter pass fails on a MatMul over a Concat that has an Expand among its inputs.
        let zero = g.scalar(0.0)?;
        let zeros2 = g.mul(&rel, &zero)?; // [B, T, N, K, 2]
        let centre = g.add(&zeros2, mean_xy)?; // [B, T, N, K, 2]
        let scale = g.scalar(SIZE_FEATURE_SCALE)?;
        let size_feature = g.mul(&size, &scale)?;
        let zeros1 = g.mul(valid5f, &zero)?; // [B, T, N, K, 1]
        let size_feature = g.add(&zeros1, &size_feature)?; // [B, T, N, K, 1]
        let features = g.concat(&[&rel, &centre, &size_feature], 4)?;
        Ok(PersonFrame { features, size })
    }
}

impl LifterInputs<Tensor> {
    pub fn from_batch(b: &potr3d_core::batch::InputBatch, device: &candle_core::Device) -> Result<Self> {
        Ok(LifterInputs {
            keypoints: Tensor::from_slice(&b.keypoints, b.keypoints_shape().as_slice(), device)?,
            confidence: Tensor::from_slice(&b.confidence, b.confidence_shape().as_slice(), device)?,
            intrinsics: Tensor::from_slice(&b.intrinsics, (b.b, 4), device)?,
            image_size: Tensor::from_slice(&b.image_size, (b.b, 2), device)?,
        })
    }
}

impl Lifter {
    /// Inference in candle on a batch: returns (joints_cam, raw), each [B, T, N, K, 3] flattened.
    pub fn infer(&self, batch: &potr3d_core::batch::InputBatch, device: &candle_core::Device) -> Result<(Vec<f32>, Vec<f32>)> {
        let inputs = LifterInputs::from_batch(batch, device)?;
        let mut g = crate::CandleGraph::inference(device);
        let out = self.forward(&mut g, &inputs)?;
        Ok((out.joints_cam.flatten_all()?.to_vec1()?, out.raw.flatten_all()?.to_vec1()?))
    }
}
