//! The default engine: tract, pure Rust, on any CPU.
//!
//! tract optimises much better for known shapes (measured in benches/runtimes.rs: 1.6x faster
//! per clip than one plan with B, T, N symbolic), so the engine keeps the decluttered graph with
//! the symbols open and builds one optimised plan per input shape on first use: (1, T_max,
//! N_max) at load time, any other (B, T, N) when it first comes.

use crate::{fused, panic_text, quietly, LoadOptions};
use potr3d_core::batch::InputBatch;
use potr3d_core::contract::{DIM_BATCH, DIM_FRAMES, DIM_PERSONS, OUTPUTS};
use potr3d_core::engine::{Engine, EngineError, RunOutput};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use tract_onnx::pb;
use tract_onnx::prelude::*;

/// Plans kept per model; beyond this, a new shape's plan is built for the call and dropped.
const MAX_CACHED_PLANS: usize = 32;

pub struct TractEngine {
    typed: TypedModel,
    /// Transformer blocks running as one fused node each (0: the plain graph).
    fused_blocks: usize,
    plans: Mutex<HashMap<[usize; 3], Arc<TypedRunnableModel>>>,
}

/// `typed` with B, T, N set to `shape`, optimised into a plan. tract panics become errors.
fn plan_for(typed: &TypedModel, shape: [usize; 3]) -> std::result::Result<Arc<TypedRunnableModel>, String> {
    quietly(|| {
        let subs: HashMap<Symbol, TDim> = [DIM_BATCH, DIM_FRAMES, DIM_PERSONS]
            .iter()
            .zip(shape)
            .map(|(name, v)| (typed.symbols.sym(name), TDim::Val(v as i64)))
            .collect();
        typed
            .set_symbols(&subs)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| format!("cannot optimize the graph for shape {shape:?}: {e:#}"))
    })
    .unwrap_or_else(|payload| Err(format!("tract failed while optimizing the graph for shape {shape:?}: {}", panic_text(&payload))))
}

impl TractEngine {
    /// Translates a checked model (`Model::check_bytes`), its blocks fused when
    /// `opts.fuse_blocks`, and builds the plan for `first_shape`, which also proves the graph
    /// optimises before the model is handed out. External data is read from `folder`.
    pub fn new(proto: &pb::ModelProto, folder: Option<&str>, first_shape: [usize; 3], opts: &LoadOptions) -> Result<Self, String> {
        // After the checks: the fused nodes are ours, not the file's.
        let mut proto = proto.clone();
        #[cfg(feature = "fault-injection")]
        let fused_blocks = if opts.fuse_blocks { fused::fuse_blocks_with_fault(&mut proto, opts.fault) } else { 0 };
        #[cfg(not(feature = "fault-injection"))]
        let fused_blocks = if opts.fuse_blocks { fused::fuse_blocks(&mut proto) } else { 0 };
        // tract is third-party code fed with a file from elsewhere: a panic inside it (fuzzing
        // found `unwrap`s on out-of-range attributes) becomes an error naming the file, and is
        // not printed as a crash.
        let translated = quietly(|| -> std::result::Result<_, String> {
            let mut onnx = tract_onnx::onnx();
            fused::register(&mut onnx);
            let parsed = onnx.parse(&proto, folder).map_err(|e| format!("cannot translate the graph: {e:#}"))?;
            if !parsed.unresolved_inputs.is_empty() {
                return Err(format!("unresolved inputs: {:?}", parsed.unresolved_inputs));
            }
            parsed.model.into_typed().and_then(|m| m.into_decluttered()).map_err(|e| format!("cannot translate the graph: {e:#}"))
        });
        let typed = match translated {
            Ok(r) => r?,
            Err(payload) => {
                return Err(format!(
                    "the ONNX translator failed on this graph (corrupted, or not made by potr3d?): {}",
                    panic_text(&payload)
                ))
            }
        };
        let plan = plan_for(&typed, first_shape)?;
        Ok(TractEngine { typed, fused_blocks, plans: Mutex::new(HashMap::from([(first_shape, plan)])) })
    }

    pub fn fused_blocks(&self) -> usize {
        self.fused_blocks
    }

    /// The optimised plan for one input shape (built and cached on first use).
    fn plan(&self, shape: [usize; 3]) -> Result<Arc<TypedRunnableModel>, EngineError> {
        let poisoned = || EngineError::Run("the plan cache is poisoned".into());
        if let Some(p) = self.plans.lock().map_err(|_| poisoned())?.get(&shape) {
            return Ok(p.clone());
        }
        let plan = plan_for(&self.typed, shape).map_err(EngineError::Run)?;
        let mut plans = self.plans.lock().map_err(|_| poisoned())?;
        if plans.len() < MAX_CACHED_PLANS {
            plans.insert(shape, plan.clone());
        }
        Ok(plan)
    }
}

impl Engine for TractEngine {
    fn name(&self) -> &'static str {
        "tract"
    }

    fn run(&self, batch: &InputBatch) -> Result<RunOutput, EngineError> {
        let tensor = |shape: &[usize], data: &[f32]| Tensor::from_shape(shape, data).map_err(|e| EngineError::Run(format!("{e}")));
        // By position, in `contract::INPUTS` order.
        let inputs: TVec<TValue> = tvec![
            tensor(&batch.keypoints_shape(), &batch.keypoints)?.into(),
            tensor(&batch.confidence_shape(), &batch.confidence)?.into(),
            tensor(&[batch.b, 4], &batch.intrinsics)?.into(),
            tensor(&[batch.b, 2], &batch.image_size)?.into(),
        ];
        let plan = self.plan([batch.b, batch.t, batch.n])?;
        let out = quietly(|| plan.run(inputs))
            .map_err(|payload| EngineError::Run(format!("tract failed while running the graph: {}", panic_text(&payload))))?
            .map_err(|e| EngineError::Run(format!("{e:#}")))?;
        // tract does not enforce declared output shapes (ARCHITECTURE.md, "Facts the code relies
        // on"): check them here.
        let want = [batch.b, batch.t, batch.n, batch.k, 3];
        let take = |i: usize| -> Result<Vec<f32>, EngineError> {
            let t = out
                .get(i)
                .ok_or_else(|| EngineError::Run(format!("the model returned {} outputs, expected {}", out.len(), OUTPUTS.len())))?;
            if t.shape() != want {
                return Err(EngineError::Run(format!("output {i} has shape {:?}, expected {want:?}", t.shape())));
            }
            let v = t.to_plain_array_view::<f32>().map_err(|e| EngineError::Run(format!("{e}")))?;
            Ok(v.iter().copied().collect())
        };
        // By position, in `contract::OUTPUTS` order.
        Ok(RunOutput { joints_cam: take(0)?, raw: take(1)? })
    }
}
