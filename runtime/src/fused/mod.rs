//! Fusing each transformer block of a checked potr3d graph into one node that tract runs with
//! the hand-written kernels of `potr3d-kernels` (`infer::block_forward`).
//!
//! tract runs a block as some 40 ops (three projections, head split and merge transposes,
//! batched matmuls over 8-wide heads, softmax, the GELU's five element-wise ops, ...), each a
//! pass over memory with its own dispatch; at B=1, T=27, N=3 that is 65 ms per clip at one
//! thread against 28 ms for onnxruntime. The rewrite happens on the ONNX protobuf after
//! `Model::check_bytes` (the contract forbids foreign ops in files): each LayerNormalization is
//! followed along its edges, and where the whole pre-norm block the exporter writes is found
//! exactly (op types, edges, single consumers of every internal value, the constants) its nodes
//! become one `Potr3dBlock` node of a private domain whose inputs are the block input, the 16
//! parameter initializers and, for IPST, the key-padding bias. Anything else is left alone, so
//! a graph that does not match still runs unfused. The file on disk is never changed.

mod op;

pub use op::register;

use std::collections::HashMap;
use tract_onnx::pb;

/// The fused node's op type and (private) domain.
pub const OP_TYPE: &str = "Potr3dBlock";
pub const DOMAIN: &str = "ai.potr3d.fused";

/// The environment variable that turns the fusion off (`0`) for comparisons.
pub const ENV_FUSION: &str = "POTR3D_TRACT_FUSION";

/// Whether this CPU runs the fused kernels (x86-64 with AVX2 and FMA).
pub fn cpu_supported() -> bool {
    potr3d_kernels::infer::cpu_supported()
}

/// Whether the fusion is on by default in this process: yes unless `POTR3D_TRACT_FUSION=0`,
/// and only where the kernels run (x86-64 with AVX2 and FMA); elsewhere the plain graph runs.
pub fn enabled_by_default() -> bool {
    std::env::var(ENV_FUSION).map(|v| v.trim() != "0").unwrap_or(true) && cpu_supported()
}

/// A deliberately wrong rewrite, for the tests' negative controls (the comparison against the
/// unfused graph must catch it).
#[cfg(feature = "fault-injection")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    None,
    /// The fused node's LayerNorm epsilon a thousand times too large.
    WrongEps,
    /// The IPST key-padding bias dropped from the fused node.
    SkipKeyPaddingBias,
}

#[cfg(not(feature = "fault-injection"))]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    None,
}

/// One matched block.
struct Block {
    /// Indices of the block's nodes in the graph.
    nodes: Vec<usize>,
    x: String,
    bias: Option<String>,
    y: String,
    /// The 16 parameters in `potr3d_kernels::infer::PARAM_ORDER` (weights as stored, [in, out]).
    params: Vec<String>,
    heads: usize,
    eps: f32,
    name: String,
}

/// Replaces every block of `proto`'s graph that matches the exporter's pattern exactly by one
/// fused node, and returns how many were replaced.
pub fn fuse_blocks(proto: &mut pb::ModelProto) -> usize {
    rewrite(proto, Fault::None)
}

/// [`fuse_blocks`] with a deliberately wrong rewrite (tests only).
#[cfg(feature = "fault-injection")]
pub fn fuse_blocks_with_fault(proto: &mut pb::ModelProto, fault: Fault) -> usize {
    rewrite(proto, fault)
}

fn rewrite(proto: &mut pb::ModelProto, fault: Fault) -> usize {
    let Some(graph) = proto.graph.as_mut() else { return 0 };
    let blocks = {
        let g = GraphView::new(graph);
        let mut used = vec![false; graph.node.len()];
        let mut found = vec![];
        for (i, n) in graph.node.iter().enumerate() {
            if n.op_type != "LayerNormalization" || used[i] {
                continue;
            }
            if let Some(b) = g.match_block(i) {
                if b.nodes.iter().all(|&j| !used[j]) {
                    for &j in &b.nodes {
                        used[j] = true;
                    }
                    found.push(b);
                }
            }
        }
        found
    };
    if blocks.is_empty() {
        return 0;
    }
    // Each fused node takes the place of its block's last node: everything the block reads is
    // produced before that, everything that reads its output comes after.
    let mut replace: HashMap<usize, pb::NodeProto> = HashMap::new();
    let mut drop = vec![false; graph.node.len()];
    for b in &blocks {
        for &j in &b.nodes {
            drop[j] = true;
        }
        let last = *b.nodes.iter().max().expect("a block has nodes");
        replace.insert(last, fused_node(b, fault));
    }
    let old = std::mem::take(&mut graph.node);
    graph.node = old.into_iter().enumerate().filter_map(|(i, n)| if drop[i] { replace.remove(&i) } else { Some(n) }).collect();
    if !proto.opset_import.iter().any(|o| o.domain == DOMAIN) {
        proto.opset_import.push(pb::OperatorSetIdProto { domain: DOMAIN.into(), version: 1 });
    }
    blocks.len()
}

fn fused_node(b: &Block, fault: Fault) -> pb::NodeProto {
    #[cfg(feature = "fault-injection")]
    let (eps, bias) = match fault {
        Fault::None => (b.eps, b.bias.clone()),
        Fault::WrongEps => (b.eps * 1000.0, b.bias.clone()),
        Fault::SkipKeyPaddingBias => (b.eps, None),
    };
    #[cfg(not(feature = "fault-injection"))]
    let (eps, bias) = {
        let Fault::None = fault;
        (b.eps, b.bias.clone())
    };
    let mut input = vec![b.x.clone()];
    input.extend(b.params.iter().cloned());
    input.extend(bias);
    let int = |name: &str, v: i64| pb::AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i: v,
        ..Default::default()
    };
    let float = |name: &str, v: f32| pb::AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Float as i32,
        f: v,
        ..Default::default()
    };
    pb::NodeProto {
        name: format!("{}.fused", b.name),
        op_type: OP_TYPE.into(),
        domain: DOMAIN.into(),
        input,
        output: vec![b.y.clone()],
        attribute: vec![int("heads", b.heads as i64), float("epsilon", eps)],
        ..Default::default()
    }
}

/// Producers, consumers and initializers of a graph, for following edges.
struct GraphView<'a> {
    nodes: &'a [pb::NodeProto],
    consumers: HashMap<&'a str, Vec<usize>>,
    inits: HashMap<&'a str, &'a pb::TensorProto>,
    outputs: Vec<&'a str>,
}

impl<'a> GraphView<'a> {
    fn new(g: &'a pb::GraphProto) -> Self {
        let mut consumers: HashMap<&str, Vec<usize>> = HashMap::new();
        for (i, n) in g.node.iter().enumerate() {
            for input in &n.input {
                let c = consumers.entry(input.as_str()).or_default();
                // A node reading a value twice (`Mul(x, x)`) counts once per read.
                c.push(i);
            }
        }
        GraphView {
            nodes: &g.node,
            consumers,
            inits: g.initializer.iter().map(|t| (t.name.as_str(), t)).collect(),
            outputs: g.output.iter().map(|o| o.name.as_str()).collect(),
        }
    }

    fn consumers(&self, value: &str) -> &[usize] {
        self.consumers.get(value).map(Vec::as_slice).unwrap_or(&[])
    }

    /// The one node reading `value` (once), if `value` is internal: read by exactly one node
    /// and not a graph output.
    fn only_consumer(&self, value: &str) -> Option<usize> {
        match self.consumers(value) {
            [c] if !self.outputs.contains(&value) => Some(*c),
            _ => None,
        }
    }

    /// The two consumers of `value` (not a graph output), the one of op type `op` first (the
    /// other is checked by the caller).
    fn two_consumers(&self, value: &str, op: &str) -> Option<(usize, usize)> {
        match self.consumers(value) {
            [a, b] if !self.outputs.contains(&value) => Some(if self.nodes[*a].op_type == op { (*a, *b) } else { (*b, *a) }),
            _ => None,
        }
    }

    /// The only consumer of node `i`'s single output, if it has op type `op`.
    fn next(&self, i: usize, op: &str) -> Option<usize> {
        let n = &self.nodes[i];
        if n.output.len() != 1 {
            return None;
        }
        let c = self.only_consumer(&n.output[0])?;
        (self.nodes[c].op_type == op).then_some(c)
    }

    fn out(&self, i: usize) -> &'a str {
        &self.nodes[i].output[0]
    }

    fn init(&self, name: &str) -> Option<&'a pb::TensorProto> {
        self.inits.get(name).copied()
    }

    fn f32_init(&self, name: &str, dims: &[i64]) -> bool {
        self.init(name).is_some_and(|t| t.data_type == pb::tensor_proto::DataType::Float as i32 && t.dims == dims)
    }

    fn scalar(&self, name: &str) -> Option<f32> {
        let t = self.init(name)?;
        if t.data_type != pb::tensor_proto::DataType::Float as i32 || t.dims.iter().product::<i64>() != 1 {
            return None;
        }
        if t.raw_data.len() == 4 {
            return Some(f32::from_le_bytes(t.raw_data[..4].try_into().ok()?));
        }
        t.float_data.first().copied()
    }

    fn ints(&self, name: &str) -> Option<Vec<i64>> {
        let t = self.init(name)?;
        if t.data_type != pb::tensor_proto::DataType::Int64 as i32 || t.dims.len() != 1 {
            return None;
        }
        if !t.raw_data.is_empty() {
            return Some(t.raw_data.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes"))).collect());
        }
        Some(t.int64_data.clone())
    }

    fn attr(&self, i: usize, name: &str) -> Option<&'a pb::AttributeProto> {
        self.nodes[i].attribute.iter().find(|a| a.name == name)
    }

    /// The node has exactly these attribute names.
    fn attrs_are(&self, i: usize, names: &[&str]) -> bool {
        let a = &self.nodes[i].attribute;
        a.len() == names.len() && a.iter().all(|a| names.contains(&a.name.as_str()))
    }

    fn perm(&self, i: usize) -> Option<&'a [i64]> {
        (self.attrs_are(i, &["perm"])).then(|| self.attr(i, "perm").map(|a| a.ints.as_slice()))?
    }

    /// `LayerNormalization(input, gamma [d], beta [d])` over the last axis: (epsilon).
    fn layer_norm(&self, i: usize, input: &str, d: i64) -> Option<f32> {
        let n = &self.nodes[i];
        if n.op_type != "LayerNormalization" || n.input.len() != 3 || n.output.len() != 1 || n.input[0] != input {
            return None;
        }
        if !self.f32_init(&n.input[1], &[d]) || !self.f32_init(&n.input[2], &[d]) {
            return None;
        }
        for a in &n.attribute {
            match a.name.as_str() {
                "axis" if a.i == -1 => {}
                "epsilon" => {}
                _ => return None,
            }
        }
        Some(self.attr(i, "epsilon").map(|a| a.f).unwrap_or(1e-5))
    }

    /// `Add(MatMul(input, W [k, n]), b [n])` starting at MatMul node `i`: (W, b, the Add).
    fn linear(&self, i: usize, input: &str, k: i64, n: i64) -> Option<(String, String, usize)> {
        let mm = &self.nodes[i];
        if mm.op_type != "MatMul"
            || mm.input.len() != 2
            || mm.input[0] != input
            || !mm.attribute.is_empty()
            || !self.f32_init(&mm.input[1], &[k, n])
        {
            return None;
        }
        let add = self.next(i, "Add")?;
        let a = &self.nodes[add];
        if a.input.len() != 2 || a.input[0] != self.out(i) || !self.f32_init(&a.input[1], &[n]) || !a.attribute.is_empty() {
            return None;
        }
        Some((mm.input[1].clone(), a.input[1].clone(), add))
    }

    /// `Reshape(input, [0, .., 0, last...])` at node `i` (no attributes but the default
    /// allowzero = 0): the shape constant's length.
    fn reshape(&self, i: usize, input: &str, last: &[i64]) -> Option<usize> {
        let n = &self.nodes[i];
        if n.op_type != "Reshape"
            || n.input.len() != 2
            || n.input[0] != input
            || n.attribute.iter().any(|a| !(a.name == "allowzero" && a.i == 0))
        {
            return None;
        }
        let shape = self.ints(&n.input[1])?;
        let lead = shape.len().checked_sub(last.len())?;
        (shape[..lead].iter().all(|&v| v == 0) && shape[lead..] == *last).then_some(shape.len())
    }

    /// Follows one LayerNormalization at node `ln1` through the whole block.
    fn match_block(&self, ln1: usize) -> Option<Block> {
        let n1 = &self.nodes[ln1];
        let x = n1.input.first()?.clone();
        let gamma = self.init(n1.input.get(1)?)?;
        let [d] = gamma.dims[..] else { return None };
        let eps = self.layer_norm(ln1, &x, d)?;
        let h1 = self.out(ln1);
        if self.outputs.contains(&h1) {
            return None;
        }
        let mut nodes = vec![ln1];
        // The three projections, told apart by what reads them.
        let proj = self.consumers(h1);
        if proj.len() != 3 {
            return None;
        }
        let mut q = None;
        let mut k = None;
        let mut v = None;
        let mut heads = 0i64;
        let mut rank6 = 0usize;
        for &mm in proj {
            let (w, b, add) = self.linear(mm, h1, d, d)?;
            let reshape = self.next(add, "Reshape")?;
            // [.., S, D] -> [.., S, H, dh]: read the head count off the shape constant.
            let shape = self.ints(&self.nodes[reshape].input[1])?;
            let h = *shape.get(shape.len().checked_sub(2)?)?;
            if h <= 0 || d % h != 0 || self.reshape(reshape, self.out(add), &[h, d / h])? < 3 {
                return None;
            }
            let r = shape.len();
            if (heads != 0 && heads != h) || (rank6 != 0 && rank6 != r) {
                return None;
            }
            (heads, rank6) = (h, r);
            let split = self.next(reshape, "Transpose")?;
            let swap: Vec<i64> = swap_perm(r, r - 3, r - 2);
            if self.perm(split)? != swap.as_slice() {
                return None;
            }
            nodes.extend([mm, add, reshape, split]);
            let c = self.only_consumer(self.out(split))?;
            let slot = match self.nodes[c].op_type.as_str() {
                "Mul" => &mut q,
                "Transpose" => &mut k,
                "MatMul" => &mut v,
                _ => return None,
            };
            if slot.replace((w, b, split)).is_some() {
                return None;
            }
        }
        let (q, k, v) = (q?, k?, v?);
        let r = rank6;
        let dh = d / heads;
        // q * (1 / sqrt(dh)).
        let scale = self.only_consumer(self.out(q.2))?;
        let sn = &self.nodes[scale];
        let want = 1.0 / (dh as f32).sqrt();
        if sn.input.len() != 2
            || sn.input[0] != self.out(q.2)
            || !sn.attribute.is_empty()
            || (self.scalar(&sn.input[1])? - want).abs() > 1e-6 * want
        {
            return None;
        }
        // k^T.
        let kt = self.only_consumer(self.out(k.2))?;
        if self.perm(kt)? != swap_perm(r, r - 2, r - 1).as_slice() {
            return None;
        }
        // scores = q k^T.
        let scores = self.next(scale, "MatMul")?;
        let sc = &self.nodes[scores];
        if sc.input != [self.out(scale), self.out(kt)] || self.only_consumer(self.out(kt)) != Some(scores) || !sc.attribute.is_empty() {
            return None;
        }
        nodes.extend([scale, kt, scores]);
        // Optional additive bias (IPST's key padding), then the softmax over keys.
        let mut last = scores;
        let mut bias = None;
        let after = self.only_consumer(self.out(scores))?;
        if self.nodes[after].op_type == "Add" {
            let a = &self.nodes[after];
            if a.input.len() != 2 || a.input[0] != self.out(scores) || !a.attribute.is_empty() || self.init(&a.input[1]).is_some() {
                return None;
            }
            bias = Some(a.input[1].clone());
            nodes.push(after);
            last = after;
        }
        let softmax = self.next(last, "Softmax")?;
        if !(self.attrs_are(softmax, &["axis"]) && matches!(self.attr(softmax, "axis")?.i, -1) || self.attrs_are(softmax, &[])) {
            return None;
        }
        // p v.
        let pv = self.next(softmax, "MatMul")?;
        if self.nodes[pv].input != [self.out(softmax), self.out(v.2)]
            || self.only_consumer(self.out(v.2)) != Some(pv)
            || !self.nodes[pv].attribute.is_empty()
        {
            return None;
        }
        // Heads merged back: transpose, reshape to [.., S, D].
        let merge = self.next(pv, "Transpose")?;
        if self.perm(merge)? != swap_perm(r, r - 3, r - 2).as_slice() {
            return None;
        }
        let flat = self.next(merge, "Reshape")?;
        if self.reshape(flat, self.out(merge), &[d])? != r - 1 {
            return None;
        }
        nodes.extend([softmax, pv, merge, flat]);
        // Output projection and the first residual.
        let mm_o = self.only_consumer(self.out(flat))?;
        let (wo, bo, add_o) = self.linear(mm_o, self.out(flat), d, d)?;
        let res1 = self.next(add_o, "Add")?;
        if self.nodes[res1].input != [x.as_str(), self.out(add_o)] || !self.nodes[res1].attribute.is_empty() {
            return None;
        }
        nodes.extend([mm_o, add_o, res1]);
        // x1 feeds LN2 and the second residual, nothing else.
        let x1 = self.out(res1);
        let (ln2, res2) = self.two_consumers(x1, "LayerNormalization")?;
        if self.layer_norm(ln2, x1, d)? != eps {
            return None;
        }
        let h2 = self.out(ln2);
        let mm1 = self.only_consumer(h2)?;
        let hidden = self.init(self.nodes[mm1].input.get(1)?)?.dims.get(1).copied()?;
        let (w1, b1, add1) = self.linear(mm1, h2, d, hidden)?;
        nodes.extend([ln2, mm1, add1]);
        // Exact GELU: 0.5 * f * (1 + erf(f / sqrt 2)).
        let f = self.out(add1);
        let (div, mul) = self.two_consumers(f, "Div")?;
        let dn = &self.nodes[div];
        if dn.op_type != "Div"
            || dn.input.len() != 2
            || dn.input[0] != f
            || (self.scalar(&dn.input[1])? - std::f32::consts::SQRT_2).abs() > 1e-6
        {
            return None;
        }
        let erf = self.next(div, "Erf")?;
        let one = self.next(erf, "Add")?;
        let on = &self.nodes[one];
        if on.input.len() != 2 || on.input[0] != self.out(erf) || self.scalar(&on.input[1])? != 1.0 {
            return None;
        }
        if self.only_consumer(self.out(one)) != Some(mul) || self.nodes[mul].op_type != "Mul" || self.nodes[mul].input != [f, self.out(one)]
        {
            return None;
        }
        let half = self.next(mul, "Mul")?;
        let hn = &self.nodes[half];
        if hn.input.len() != 2 || hn.input[0] != self.out(mul) || self.scalar(&hn.input[1])? != 0.5 {
            return None;
        }
        if [div, erf, one, mul, half].iter().any(|&j| !self.nodes[j].attribute.is_empty()) {
            return None;
        }
        nodes.extend([div, erf, one, mul, half]);
        let mm2 = self.only_consumer(self.out(half))?;
        let (w2, b2, add2) = self.linear(mm2, self.out(half), hidden, d)?;
        if self.next(add2, "Add") != Some(res2) {
            return None;
        }
        let rn = &self.nodes[res2];
        if rn.input != [x1, self.out(add2)] || !rn.attribute.is_empty() || rn.output.len() != 1 {
            return None;
        }
        nodes.extend([mm2, add2, res2]);
        let shape = potr3d_kernels::infer::BlockShape { dim: d as usize, hidden: hidden as usize, heads: heads as usize, eps };
        if !potr3d_kernels::infer::supported(&shape) {
            return None;
        }
        let p = |i: usize, j: usize| self.nodes[i].input[j].clone();
        let params = vec![p(ln1, 1), p(ln1, 2), q.0, q.1, k.0, k.1, v.0, v.1, wo, bo, p(ln2, 1), p(ln2, 2), w1, b1, w2, b2];
        let name = n1.name.strip_suffix("_node").unwrap_or(&n1.name).to_string();
        Some(Block { nodes, x, bias, y: rn.output[0].clone(), params, heads: heads as usize, eps, name })
    }
}

/// The identity permutation of `rank` axes with `a` and `b` swapped.
fn swap_perm(rank: usize, a: usize, b: usize) -> Vec<i64> {
    let mut p: Vec<i64> = (0..rank as i64).collect();
    p.swap(a, b);
    p
}
