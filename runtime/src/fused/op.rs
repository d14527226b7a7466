//! The fused block as a tract op: an `Expansion` registered with tract-onnx for
//! [`super::OP_TYPE`] that reads the 16 parameter constants once (packed by
//! `potr3d_kernels::infer::BlockWeights`) and wires [`FusedBlock`], a typed op of our own that
//! runs `potr3d_kernels::infer::block_forward`.

use potr3d_kernels::infer::{self, BlockShape, BlockWeights, ScoreBias};
use std::sync::Arc;
use tract_onnx::model::ParsingContext;
use tract_onnx::pb::NodeProto;
use tract_onnx::tract_hir::internal::*;

/// Registers the fused op's builder with a tract-onnx parser.
pub fn register(onnx: &mut tract_onnx::Onnx) {
    onnx.op_register.insert(super::OP_TYPE, build);
}

fn build(_ctx: &ParsingContext, node: &NodeProto) -> TractResult<(Box<dyn InferenceOp>, Vec<String>)> {
    let heads: i64 = node.get_attr("heads")?;
    let eps: f32 = node.get_attr("epsilon")?;
    node.expect(heads > 0, "a positive head count")?;
    let has_bias = match node.input.len() {
        17 => false,
        18 => true,
        n => bail!("{} takes 17 or 18 inputs, got {n}", super::OP_TYPE),
    };
    Ok((expand(BlockExpansion { heads: heads as usize, eps, has_bias }), vec![]))
}

#[derive(Debug, Clone)]
struct BlockExpansion {
    heads: usize,
    eps: f32,
    has_bias: bool,
}

impl Expansion for BlockExpansion {
    fn name(&self) -> StaticName {
        "Potr3dBlock".into()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(&'s self, s: &mut Solver<'r>, inputs: &'p [TensorProxy], outputs: &'p [TensorProxy]) -> InferenceResult {
        check_input_arity(inputs, 17 + self.has_bias as usize)?;
        check_output_arity(outputs, 1)?;
        s.equals(&inputs[0].datum_type, f32::datum_type())?;
        s.equals(&outputs[0].datum_type, f32::datum_type())?;
        s.equals(&inputs[0].shape, &outputs[0].shape)?;
        Ok(())
    }

    fn wire(&self, prefix: &str, model: &mut TypedModel, inputs: &[OutletId]) -> TractResult<TVec<OutletId>> {
        let mut consts = vec![];
        for (i, name) in inputs[1..17].iter().zip(infer::PARAM_ORDER) {
            let k = model.outlet_fact(*i)?.konst.clone().with_context(|| format!("{prefix}: parameter {name} is not a constant"))?;
            consts.push(k.cast_to::<f32>()?.into_owned());
        }
        let slices = consts.iter().map(|t| t.try_as_plain_ram()?.as_slice::<f32>()).collect::<TractResult<Vec<&[f32]>>>()?;
        let dim = slices[0].len();
        let hidden = slices[13].len();
        let shape = BlockShape { dim, hidden, heads: self.heads, eps: self.eps };
        let weights = BlockWeights::new(shape, &slices).map_err(|e| format_err!("{prefix}: {e}"))?;
        let op = FusedBlock { weights: Arc::new(weights) };
        let mut wired: TVec<OutletId> = tvec![inputs[0]];
        if self.has_bias {
            wired.push(inputs[17]);
        }
        model.wire_node(prefix, op, &wired)
    }
}

/// One transformer block over axis -2 of its input [..., S, D], with the key-padding bias as
/// an optional second input.
#[derive(Debug, Clone)]
pub struct FusedBlock {
    weights: Arc<BlockWeights>,
}

// Two fused blocks are the same op only when they share their weights.
impl PartialEq for FusedBlock {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.weights, &other.weights)
    }
}
impl Eq for FusedBlock {}

impl Op for FusedBlock {
    fn name(&self) -> StaticName {
        "Potr3dBlock".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        let s = self.weights.shape();
        Ok(vec![format!("dim {}, hidden {}, heads {}, eps {:e}", s.dim, s.hidden, s.heads, s.eps)])
    }

    op_as_typed_op!();
}

impl EvalOp for FusedBlock {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let x = inputs[0].try_as_plain_ram()?;
        let xs = x.as_slice::<f32>()?;
        let dims = inputs[0].shape();
        let bias_view = inputs.get(1).map(|b| b.try_as_plain_ram()).transpose()?;
        let bias = match (&bias_view, inputs.get(1)) {
            (Some(v), Some(t)) => Some(ScoreBias { data: v.as_slice::<f32>()?, dims: t.shape() }),
            _ => None,
        };
        // SAFETY: f32 has no invalid bit patterns, and `block_forward` writes every value.
        let mut out = unsafe { Tensor::uninitialized::<f32>(dims)? };
        {
            let mut view = out.try_as_plain_ram_mut()?;
            infer::block_forward(&self.weights, xs, dims, bias, view.as_slice_mut::<f32>()?).map_err(|e| format_err!("{e}"))?;
        }
        Ok(tvec!(out.into_tvalue()))
    }
}

impl TypedOp for FusedBlock {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        ensure!(inputs[0].datum_type == f32::datum_type(), "{} runs on f32", self.name());
        Ok(tvec!(f32::fact(inputs[0].shape.clone())))
    }
}
