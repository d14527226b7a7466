//! The fused transformer block (one op for LN, attention, MLP, residuals and branch masks)
//! against the lifter block's composition of the reference ops (masks as explicit tensors) and
//! an f64 re-implementation: gradients w.r.t. x and all 16 parameters, over axis -2 and in place
//! over axis 1 (SJTT), with and without key padding and masks; the key bias's true gradient is
//! zero, so its error is relative to the largest gradient. And its negative controls.

mod common;

use candle_core::Tensor;
use common::exact::{attn64, gelu64, linear64, ln64};
use common::{check_op_with_zero_grads, dev, randn, reference, values64, Report, Res};
use potr3d_core::rng::Rng;
use potr3d_kernels::block::{block_with_fault, flat_params, BlockFault, BlockShape};

/// `[outer, seq, inner, D]` -> `[outer, inner, seq, D]` (`back`: the inverse): the layout the
/// fused block attends in (attention over `seq`).
fn permute_seq64(x: &[f64], outer: usize, seq: usize, inner: usize, d: usize, back: bool) -> Vec<f64> {
    let mut y = vec![0.0; x.len()];
    for o in 0..outer {
        for s in 0..seq {
            for i in 0..inner {
                let (a, b) = ((((o * seq) + s) * inner + i) * d, ((o * inner + i) * seq + s) * d);
                let (from, to) = if back { (b, a) } else { (a, b) };
                y[to..to + d].copy_from_slice(&x[from..from + d]);
            }
        }
    }
    y
}

/// One fused-block case: the input's dims, the attention axis, the block's sizes, and whether
/// it gets a model-like key-padding bias ([lead..., 1, 1, S] of 0 / -1e9, lead = the axes before
/// the last two; only with attention over axis -2) and branch masks.
struct BlockSpec<'a> {
    dims: &'a [usize],
    seq_axis: usize,
    hidden: usize,
    heads: usize,
    key_padding: bool,
    masked: bool,
}

impl BlockSpec<'_> {
    fn name(&self) -> String {
        let d = self.dims[self.dims.len() - 1];
        format!(
            "block {:?} seq axis {} D={d} H={} heads={} (dh {}){}{}",
            self.dims,
            self.seq_axis,
            self.hidden,
            self.heads,
            d / self.heads,
            if self.key_padding { ", key padding" } else { "" },
            if self.masked { ", masks" } else { ", no masks" }
        )
    }
}

/// Everything the three implementations of one case share.
struct BlockCase {
    shape: BlockShape,
    dims: Vec<usize>,
    seq_axis: usize,
    /// x viewed as [outer, seq, inner, D]; the block attends in [outer, inner, seq, D].
    outer: usize,
    seq: usize,
    inner: usize,
    masks: [Option<Vec<f32>>; 2],
    /// The bias broadcast to the full scores [lead..., H, S, S] (empty: none), for the f64 path.
    full_bias: Vec<f64>,
}

impl BlockCase {
    /// The axis order that moves `seq_axis` to position rank - 2, and its inverse.
    fn orders(&self) -> (Vec<usize>, Vec<usize>) {
        let r = self.dims.len();
        let mut to: Vec<usize> = (0..r - 1).filter(|&a| a != self.seq_axis).collect();
        to.extend([self.seq_axis, r - 1]);
        let mut back = vec![0; r];
        for (i, &a) in to.iter().enumerate() {
            back[a] = i;
        }
        (to, back)
    }

    /// The fused block; `xs` = [x, the 16 parameters, (bias)].
    fn fast(&self, xs: &[Tensor], fault: BlockFault) -> Res<Tensor> {
        let parts: Vec<&Tensor> = xs[1..17].iter().collect();
        let p = flat_params(&parts)?;
        block_with_fault(&xs[0], &p, self.shape, xs.get(17), self.seq_axis, self.masks.clone(), fault)
    }

    /// The lifter's block (`potr3d_model::lifter::Block::forward`) composed of the reference
    /// ops, the dropout and drop-path multipliers as explicit mask tensors; over axis `seq_axis`
    /// by transposing it to -2 and back, as the reference SJTT does.
    fn reference(&self, xs: &[Tensor]) -> Res<Tensor> {
        let (to, back) = self.orders();
        let x = xs[0].permute(to)?.contiguous()?;
        let p = &xs[1..17];
        let lin = |x: &Tensor, i: usize| reference::linear(x, &p[i], &p[i + 1]);
        let ln = |x: &Tensor, i: usize| reference::layer_norm(x, &p[i], &p[i + 1], 1e-5);
        let mask = |i: usize| self.masks[i].as_ref().map(|m| Tensor::from_vec(m.clone(), x.dims(), &dev()).unwrap());
        let branch = |h: Tensor, i: usize| -> Res<Tensor> {
            match mask(i) {
                Some(m) => h.mul(&m),
                None => Ok(h),
            }
        };
        let h = ln(&x, 0)?;
        let (q, k, v) = (lin(&h, 2)?, lin(&h, 4)?, lin(&h, 6)?);
        let a = reference::attention_packed(&q, &k, &v, xs.get(17), self.shape.heads)?;
        let o = branch(lin(&a, 8)?, 0)?;
        let x1 = x.broadcast_add(&o)?;
        let h = ln(&x1, 10)?;
        let f = lin(&h, 12)?.gelu_erf()?;
        let o = branch(lin(&f, 14)?, 1)?;
        let y = x1.broadcast_add(&o)?;
        y.permute(back)?.contiguous()
    }

    /// The block in f64: the same steps on the permuted layout, then permuted back.
    fn exact(&self, xs: &[Vec<f64>]) -> Vec<f64> {
        let (d, heads) = (self.shape.dim, self.shape.heads);
        let eps = self.shape.eps as f64;
        let (outer, seq, inner) = (self.outer, self.seq, self.inner);
        let x = permute_seq64(&xs[0], outer, seq, inner, d, false);
        let p = &xs[1..17];
        let masks: Vec<Vec<f64>> = self
            .masks
            .iter()
            .map(|m| m.as_ref().map(|m| m.iter().map(|v| *v as f64).collect()).unwrap_or_else(|| vec![1.0; x.len()]))
            .collect();
        let h1 = ln64(&x, &p[0], &p[1], eps);
        let (q, k, v) = (linear64(&h1, &p[2], &p[3]), linear64(&h1, &p[4], &p[5]), linear64(&h1, &p[6], &p[7]));
        let a = attn64(&q, &k, &v, &self.full_bias, outer * inner, heads, seq, d / heads, true);
        let o = linear64(&a, &p[8], &p[9]);
        let x1: Vec<f64> = x.iter().zip(&o).zip(&masks[0]).map(|((x, o), m)| x + m * o).collect();
        let h2 = ln64(&x1, &p[10], &p[11], eps);
        let f = gelu64(&linear64(&h2, &p[12], &p[13]));
        let o = linear64(&f, &p[14], &p[15]);
        let y: Vec<f64> = x1.iter().zip(&o).zip(&masks[1]).map(|((x, o), m)| x + m * o).collect();
        permute_seq64(&y, outer, seq, inner, d, true)
    }
}

/// A branch's multipliers, one per element of x [batch, ...] (any layout with the batch axis
/// first): dropout (0 with probability 0.1, else 1/0.9) times a per-item drop path (0 or 1/0.9).
/// Item `dropped` (0 or 1) is always dropped, the other of items 0 and 1 always kept (so no
/// branch is switched off as a whole), items from 2 on dropped with probability 0.3.
fn branch_mask(rng: &mut Rng, n: usize, batch: usize, dropped: usize) -> Vec<f32> {
    let keep = (1.0 / 0.9) as f32;
    let items: Vec<f32> = (0..batch).map(|b| if b == dropped || (b >= 2 && rng.bernoulli(0.3)) { 0.0 } else { keep }).collect();
    assert!(items.iter().any(|v| *v != 0.0));
    (0..n).map(|i| if rng.bernoulli(0.1) { 0.0 } else { keep * items[i / (n / batch)] }).collect()
}

/// Index, among the check's inputs [x, LN1 gamma, LN1 beta, Wq, bq, Wk, bk, ...], of the key
/// bias, whose true gradient is exactly zero.
const KEY_BIAS_INPUT: usize = 6;

fn block_case(spec: &BlockSpec, fault: BlockFault, seed: u64) -> Option<Report> {
    let dims = spec.dims;
    let r = dims.len();
    let d = dims[r - 1];
    let shape = BlockShape { dim: d, hidden: spec.hidden, heads: spec.heads, eps: 1e-5 };
    if !shape.supported() {
        eprintln!("{}: the fused block is not supported on this CPU ({shape:?}); skipped", spec.name());
        return None;
    }
    let mut rng = Rng::new(seed);
    let hd = spec.hidden;
    // Weights scaled so every activation is O(1); q and k larger (scores of std ~2: peaked
    // but not one-hot softmaxes).
    let (sd, sh) = (1.0 / (d as f64).sqrt(), 1.0 / (hd as f64).sqrt());
    let param_dims: [(Vec<usize>, f64, f64); 16] = [
        (vec![d], 1.0, 0.2),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, 1.5 * sd),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, 1.5 * sd),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, sd),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, sd),
        (vec![d], 0.0, 0.2),
        (vec![d], 1.0, 0.2),
        (vec![d], 0.0, 0.2),
        (vec![hd, d], 0.0, sd),
        (vec![hd], 0.0, 0.2),
        (vec![d, hd], 0.0, sh),
        (vec![d], 0.0, 0.2),
    ];
    let mut inputs = vec![randn(&mut rng, dims, 0.3, 1.0)];
    let mut scales = vec![1.0];
    for (pd, mean, std) in &param_dims {
        inputs.push(randn(&mut rng, pd, *mean, *std));
        scales.push(if *mean != 0.0 { mean.abs() } else { *std });
    }
    let (outer, seq) = (dims[..spec.seq_axis].iter().product::<usize>(), dims[spec.seq_axis]);
    let inner: usize = dims[spec.seq_axis + 1..r - 1].iter().product();
    let mut full_bias = vec![];
    if spec.key_padding {
        assert_eq!(spec.seq_axis, r - 2);
        // Key j of a sequence masked with probability 0.3, never key 0.
        let lead = &dims[..r - 2];
        let mut v = vec![0f32; outer * seq];
        for o in 0..outer {
            for j in 1..seq {
                if rng.bernoulli(0.3) {
                    v[o * seq + j] = -1e9;
                }
            }
        }
        let mut bdims = lead.to_vec();
        bdims.extend([1, 1, seq]);
        let b = Tensor::from_vec(v, bdims, &dev()).unwrap();
        let mut scores = lead.to_vec();
        scores.extend([spec.heads, seq, seq]);
        full_bias = values64(&b.broadcast_as(scores).unwrap().contiguous().unwrap());
        inputs.push(b);
    }
    let n: usize = dims.iter().product();
    let masks =
        if spec.masked { [Some(branch_mask(&mut rng, n, dims[0], 1)), Some(branch_mask(&mut rng, n, dims[0], 0))] } else { [None, None] };
    let case = BlockCase { shape, dims: dims.to_vec(), seq_axis: spec.seq_axis, outer, seq, inner, masks, full_bias };
    let fast = |xs: &[Tensor]| case.fast(xs, fault);
    let reference = |xs: &[Tensor]| case.reference(xs);
    let exact = |xs: &[Vec<f64>]| case.exact(xs);
    Some(check_op_with_zero_grads(&fast, &reference, &exact, &inputs, 17, &scales, &[KEY_BIAS_INPUT], seed + 1))
}

#[test]
fn block_matches_reference_and_finite_differences() {
    let cases = [
        // SPST-like: attention over axis -2, both head widths of D = 16, masks off and on.
        BlockSpec { dims: &[2, 3, 5, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: false, masked: false },
        BlockSpec { dims: &[2, 3, 5, 16], seq_axis: 2, hidden: 32, heads: 4, key_padding: false, masked: true },
        BlockSpec { dims: &[2, 3, 5, 32], seq_axis: 2, hidden: 64, heads: 2, key_padding: false, masked: true },
        // SJTT: x [B, T, N, K, D], attention over T (axis 1) in place.
        BlockSpec { dims: &[2, 4, 3, 2, 16], seq_axis: 1, hidden: 32, heads: 2, key_padding: false, masked: true },
        BlockSpec { dims: &[2, 4, 3, 2, 16], seq_axis: 1, hidden: 32, heads: 4, key_padding: false, masked: false },
        // IPST: x [B, T, N*K, D] with the key-padding bias [B, T, 1, 1, N*K]; and [B, 1, 1, S].
        BlockSpec { dims: &[2, 3, 9, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: true, masked: true },
        BlockSpec { dims: &[3, 7, 16], seq_axis: 1, hidden: 32, heads: 4, key_padding: true, masked: false },
        // The model's widths: D 64, hidden 128, 8 heads of 8.
        BlockSpec { dims: &[2, 3, 9, 64], seq_axis: 2, hidden: 128, heads: 8, key_padding: true, masked: true },
        // Enough rows (> 2 * 1024) for the multi-threaded phases.
        BlockSpec { dims: &[2, 8, 12, 12, 16], seq_axis: 1, hidden: 32, heads: 2, key_padding: false, masked: true },
        BlockSpec { dims: &[4, 9, 64, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: true, masked: true },
    ];
    for (i, spec) in cases.iter().enumerate() {
        if let Some(rep) = block_case(spec, BlockFault::None, 200 + 10 * i as u64) {
            rep.assert_ok(&spec.name());
        }
    }
}

#[test]
fn block_negative_controls_are_caught() {
    let spst = BlockSpec { dims: &[2, 3, 5, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: false, masked: true };
    let sjtt = BlockSpec { dims: &[2, 4, 3, 2, 16], seq_axis: 1, hidden: 32, heads: 4, key_padding: false, masked: true };
    let ipst = BlockSpec { dims: &[2, 3, 9, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: true, masked: true };
    for (i, spec) in [spst, sjtt, ipst].iter().enumerate() {
        let seed = 300 + 10 * i as u64;
        for (fault, what) in [
            (BlockFault::DropSkipGradient, "dx without the skip connection"),
            (BlockFault::IgnoreMasks, "branch gradients without the masks"),
        ] {
            if let Some(rep) = block_case(spec, fault, seed) {
                rep.assert_caught(&format!("{}, {what}", spec.name()));
            }
        }
    }
}
