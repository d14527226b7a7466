//! The ONNX back end: one small emitter per `Graph` operation.

use potr3d_model::graph::{
    scaled_dot_product_attention, Dim, Elementwise, GResult, Graph, GraphError, LayerNormParams, LinearParams, Param,
};
use std::collections::HashMap;
use tract_onnx::pb;
use tract_onnx::pb::tensor_proto::DataType;

/// A value in the graph being built: its name, rank and element type.
#[derive(Debug, Clone, PartialEq)]
pub struct Value {
    pub name: String,
    pub rank: usize,
    pub elem: DataType,
}

/// A dimension of a graph input or output.
#[derive(Debug, Clone)]
pub enum SymDim {
    Param(&'static str),
    Value(i64),
}

#[derive(Default)]
pub struct OnnxGraph {
    nodes: Vec<pb::NodeProto>,
    initializers: Vec<pb::TensorProto>,
    inputs: Vec<pb::ValueInfoProto>,
    outputs: Vec<pb::ValueInfoProto>,
    /// Parameters already emitted, by parameter name.
    params: HashMap<String, Value>,
    /// f32 scalars and i64 vectors already emitted, by value.
    f32_consts: HashMap<u32, Value>,
    i64_consts: HashMap<Vec<i64>, Value>,
    counter: usize,
    #[cfg(feature = "fault-injection")]
    sabotage: crate::fault::Sabotage,
}

fn attr_int(name: &str, i: i64) -> pb::AttributeProto {
    pb::AttributeProto { name: name.into(), r#type: pb::attribute_proto::AttributeType::Int as i32, i, ..Default::default() }
}
fn attr_ints(name: &str, ints: &[i64]) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Ints as i32,
        ints: ints.to_vec(),
        ..Default::default()
    }
}
fn attr_float(name: &str, f: f32) -> pb::AttributeProto {
    pb::AttributeProto { name: name.into(), r#type: pb::attribute_proto::AttributeType::Float as i32, f, ..Default::default() }
}

fn value_info(name: &str, elem: DataType, dims: &[SymDim]) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{dimension, Dimension};
    let dim = dims
        .iter()
        .map(|d| Dimension {
            denotation: String::new(),
            value: Some(match d {
                SymDim::Param(p) => dimension::Value::DimParam(p.to_string()),
                SymDim::Value(v) => dimension::Value::DimValue(*v),
            }),
        })
        .collect();
    pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: elem as i32,
                shape: Some(pb::TensorShapeProto { dim }),
            })),
        }),
        ..Default::default()
    }
}

fn f32_tensor(name: &str, dims: &[usize], data: &[f32]) -> pb::TensorProto {
    pb::TensorProto {
        name: name.into(),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Float as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

fn i64_tensor(name: &str, dims: &[usize], data: &[i64]) -> pb::TensorProto {
    pb::TensorProto {
        name: name.into(),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Int64 as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

fn candle_values(t: &candle_core::Tensor) -> GResult<Vec<f32>> {
    Ok(t.flatten_all()?.to_vec1::<f32>()?)
}

impl OnnxGraph {
    /// An empty graph.
    pub fn new() -> Self {
        OnnxGraph::default()
    }

    /// An emitter that makes the faults of `sabotage` (negative controls only).
    #[cfg(feature = "fault-injection")]
    pub fn with_fault(sabotage: crate::fault::Sabotage) -> Self {
        OnnxGraph { sabotage, ..OnnxGraph::new() }
    }

    pub fn input_f32(&mut self, name: &str, dims: &[SymDim]) -> Value {
        self.inputs.push(value_info(name, DataType::Float, dims));
        Value { name: name.into(), rank: dims.len(), elem: DataType::Float }
    }

    /// Declares `v` as a graph output called `name` (through an Identity, so that the output
    /// name is stable whatever node produced it).
    pub fn output_f32(&mut self, v: &Value, name: &str, dims: &[SymDim]) {
        self.nodes.push(pb::NodeProto {
            op_type: "Identity".into(),
            name: format!("{name}_out"),
            input: vec![v.name.clone()],
            output: vec![name.into()],
            ..Default::default()
        });
        self.outputs.push(value_info(name, DataType::Float, dims));
    }

    pub fn finish(self, name: &str) -> pb::GraphProto {
        pb::GraphProto {
            name: name.into(),
            node: self.nodes,
            initializer: self.initializers,
            input: self.inputs,
            output: self.outputs,
            ..Default::default()
        }
    }

    fn fresh(&mut self, op: &str) -> String {
        self.counter += 1;
        format!("{}_{}", op.to_lowercase(), self.counter)
    }

    /// Appends a node with one output and returns that output.
    fn node(&mut self, op: &str, inputs: &[&str], attrs: Vec<pb::AttributeProto>, rank: usize, elem: DataType) -> Value {
        let out = self.fresh(op);
        self.nodes.push(pb::NodeProto {
            op_type: op.into(),
            name: format!("{out}_node"),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            attribute: attrs,
            ..Default::default()
        });
        Value { name: out, rank, elem }
    }

    fn initializer_f32(&mut self, name: &str, dims: &[usize], data: &[f32]) -> Value {
        self.initializers.push(f32_tensor(name, dims, data));
        Value { name: name.into(), rank: dims.len(), elem: DataType::Float }
    }

    fn const_i64(&mut self, data: &[i64]) -> Value {
        if let Some(v) = self.i64_consts.get(data) {
            return v.clone();
        }
        let name = format!("const_i64_{}", self.i64_consts.len());
        self.initializers.push(i64_tensor(&name, &[data.len()], data));
        let v = Value { name, rank: 1, elem: DataType::Int64 };
        self.i64_consts.insert(data.to_vec(), v.clone());
        v
    }

    fn binary(&mut self, op: &str, a: &Value, b: &Value) -> Value {
        let elem = if op == "GreaterOrEqual" { DataType::Bool } else { a.elem };
        self.node(op, &[&a.name, &b.name], vec![], a.rank.max(b.rank), elem)
    }

    fn emit_param(&mut self, p: &Param, transposed: bool) -> GResult<Value> {
        let key = if transposed { format!("{}.T", p.name) } else { p.name.clone() };
        if let Some(v) = self.params.get(&key) {
            return Ok(v.clone());
        }
        let t = if transposed { p.value.t()?.contiguous()? } else { p.value.clone() };
        let v = self.initializer_f32(&key, t.dims(), &candle_values(&t)?);
        self.params.insert(key, v.clone());
        Ok(v)
    }
}

impl Graph for OnnxGraph {
    type T = Value;

    fn param(&mut self, p: &Param) -> GResult<Value> {
        self.emit_param(p, false)
    }

    fn scalar(&mut self, v: f32) -> GResult<Value> {
        if let Some(c) = self.f32_consts.get(&v.to_bits()) {
            return Ok(c.clone());
        }
        let name = format!("const_f32_{}", self.f32_consts.len());
        let c = self.initializer_f32(&name, &[], &[v]);
        self.f32_consts.insert(v.to_bits(), c.clone());
        Ok(c)
    }

    fn rank(&self, x: &Value) -> usize {
        x.rank
    }

    fn reshape(&mut self, x: &Value, dims: &[Dim]) -> GResult<Value> {
        // ONNX Reshape: 0 copies the input's dimension, -1 is inferred (allowzero = 0).
        let spec: Vec<i64> = dims
            .iter()
            .map(|d| match d {
                Dim::Keep => 0,
                Dim::Infer => -1,
                Dim::Fixed(n) => *n as i64,
            })
            .collect();
        let shape = self.const_i64(&spec);
        Ok(self.node("Reshape", &[&x.name, &shape.name], vec![], dims.len(), x.elem))
    }

    fn transpose(&mut self, x: &Value, perm: &[usize]) -> GResult<Value> {
        let perm: Vec<i64> = perm.iter().map(|&p| p as i64).collect();
        Ok(self.node("Transpose", &[&x.name], vec![attr_ints("perm", &perm)], x.rank, x.elem))
    }

    fn slice(&mut self, x: &Value, axis: usize, start: usize, end: usize) -> GResult<Value> {
        let (s, e, a) = (self.const_i64(&[start as i64]), self.const_i64(&[end as i64]), self.const_i64(&[axis as i64]));
        Ok(self.node("Slice", &[&x.name, &s.name, &e.name, &a.name], vec![], x.rank, x.elem))
    }

    fn slice_rows_like(&mut self, table: &Value, like: &Value, like_axis: usize) -> GResult<Value> {
        // Shape(like)[axis] as a 1-element int64 tensor, then table[0..that] along axis 0.
        let ax = like_axis as i64;
        let len = self.node("Shape", &[&like.name], vec![attr_int("start", ax), attr_int("end", ax + 1)], 1, DataType::Int64);
        let (zero, axis0) = (self.const_i64(&[0]), self.const_i64(&[0]));
        Ok(self.node("Slice", &[&table.name, &zero.name, &len.name, &axis0.name], vec![], table.rank, table.elem))
    }

    fn concat(&mut self, xs: &[&Value], axis: usize) -> GResult<Value> {
        let names: Vec<&str> = xs.iter().map(|x| x.name.as_str()).collect();
        Ok(self.node("Concat", &names, vec![attr_int("axis", axis as i64)], xs[0].rank, xs[0].elem))
    }

    fn expand_like(&mut self, x: &Value, like: &Value) -> GResult<Value> {
        let shape = self.node("Shape", &[&like.name], vec![], 1, DataType::Int64);
        Ok(self.node("Expand", &[&x.name, &shape.name], vec![], like.rank.max(x.rank), x.elem))
    }

    fn elementwise(&mut self, op: Elementwise, xs: &[&Value]) -> GResult<Value> {
        if xs.len() != op.arity() {
            return Err(Self::error(format!("{op:?} takes {} operands, given {}", op.arity(), xs.len())));
        }
        let names: Vec<&str> = xs.iter().map(|x| x.name.as_str()).collect();
        let rank = xs.iter().map(|x| x.rank).max().unwrap_or(0);
        Ok(self.node(op.onnx_op(), &names, vec![], rank, xs[0].elem))
    }

    fn matmul(&mut self, a: &Value, b: &Value) -> GResult<Value> {
        Ok(self.binary("MatMul", a, b))
    }

    fn softmax_last(&mut self, x: &Value) -> GResult<Value> {
        // Per-axis from opset 13.
        Ok(self.node("Softmax", &[&x.name], vec![attr_int("axis", -1)], x.rank, x.elem))
    }

    fn reduce_max_last(&mut self, x: &Value) -> GResult<Value> {
        // Opset 17: axes is an attribute (an input from opset 18).
        Ok(self.node("ReduceMax", &[&x.name], vec![attr_ints("axes", &[-1]), attr_int("keepdims", 1)], x.rank, x.elem))
    }

    fn reduce_sum(&mut self, x: &Value, axis: usize) -> GResult<Value> {
        // ReduceSum takes `axes` as an input from opset 13 (the other Reduce* ops from 18).
        let axes = self.const_i64(&[axis as i64]);
        Ok(self.node("ReduceSum", &[&x.name, &axes.name], vec![attr_int("keepdims", 1)], x.rank, x.elem))
    }

    fn greater_equal(&mut self, a: &Value, b: &Value) -> GResult<Value> {
        Ok(self.binary("GreaterOrEqual", a, b))
    }

    fn to_f32(&mut self, cond: &Value) -> GResult<Value> {
        Ok(self.node("Cast", &[&cond.name], vec![attr_int("to", DataType::Float as i64)], cond.rank, DataType::Float))
    }

    fn select(&mut self, cond: &Value, a: &Value, b: &Value) -> GResult<Value> {
        let rank = cond.rank.max(a.rank).max(b.rank);
        Ok(self.node("Where", &[&cond.name, &a.name, &b.name], vec![], rank, a.elem))
    }

    fn linear(&mut self, x: &Value, p: &LinearParams) -> GResult<Value> {
        // MatMul against the weight stored pre-transposed [in, out], then the bias.
        let w = self.emit_param(&p.weight, true)?;
        let b = self.emit_param(&p.bias, false)?;
        let y = self.node("MatMul", &[&x.name, &w.name], vec![], x.rank, x.elem);
        Ok(self.binary("Add", &y, &b))
    }

    fn layer_norm(&mut self, x: &Value, p: &LayerNormParams) -> GResult<Value> {
        let g = self.emit_param(&p.gamma, false)?;
        let b = self.emit_param(&p.beta, false)?;
        Ok(self.node(
            "LayerNormalization",
            &[&x.name, &g.name, &b.name],
            vec![attr_int("axis", -1), attr_float("epsilon", p.eps as f32)],
            x.rank,
            x.elem,
        ))
    }

    fn gelu(&mut self, x: &Value) -> GResult<Value> {
        // Exact GELU in its Erf form, 0.5 x (1 + erf(x / sqrt 2)): `Gelu` is opset 20.
        let sqrt2 = self.scalar(std::f32::consts::SQRT_2)?;
        let (one, half) = (self.scalar(1.0)?, self.scalar(0.5)?);
        let t = self.binary("Div", x, &sqrt2);
        let e = self.node("Erf", &[&t.name], vec![], x.rank, x.elem);
        let e = self.binary("Add", &e, &one);
        let y = self.binary("Mul", x, &e);
        Ok(self.binary("Mul", &y, &half))
    }

    fn dropout(&mut self, x: &Value, _p: f64) -> GResult<Value> {
        Ok(x.clone()) // inference graph
    }

    fn drop_path(&mut self, x: &Value, _p: f64) -> GResult<Value> {
        Ok(x.clone())
    }

    fn attention(&mut self, q: &Value, k: &Value, v: &Value, bias: Option<&Value>, heads: usize, dim: usize) -> GResult<Value> {
        #[cfg(feature = "fault-injection")]
        if self.sabotage.attention_wrong_axis && bias.is_none() && q.rank >= 3 {
            return crate::fault::attention_wrong_axis(self, q, k, v, heads, dim);
        }
        scaled_dot_product_attention(self, q, k, v, bias, heads, dim)
    }
}

impl OnnxGraph {
    /// Errors surface as `GraphError::Emit`.
    pub fn error(msg: impl Into<String>) -> GraphError {
        GraphError::Emit(msg.into())
    }
}
