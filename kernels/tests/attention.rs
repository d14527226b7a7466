//! The fused attention (heads-first and packed layouts, with and without key padding or a
//! random bias, AVX2 and portable kernels) against the reference composition and f64 finite
//! differences, its negative controls, exact zero weight for masked keys, and a timing at the
//! model's three shapes.

mod common;

use candle_core::{Tensor, Var};
use common::exact::attn64;
use common::{check_op, dev, randn, reference, values, values64, Report, Res};
use potr3d_core::rng::Rng;
use potr3d_kernels::attention::{attention_with_fault, AttnFault};
use potr3d_kernels::{par, prof};

fn attn_reference_heads_first(xs: &[Tensor]) -> Res<Tensor> {
    reference::attention_heads_first(&xs[0], &xs[1], &xs[2], xs.get(3))
}

/// Exactly the model's reference attention.
fn attn_reference_packed(xs: &[Tensor], heads: usize) -> Res<Tensor> {
    reference::attention_packed(&xs[0], &xs[1], &xs[2], xs.get(3), heads)
}

enum BiasKind {
    None,
    /// Model-like key padding: [lead..., 1, 1, S] of 0 / -1e9.
    KeyPadding,
    /// A generic random bias [lead[1..], H, S, S] broadcast over the first lead axis.
    Random,
}

/// q, k, v of [lead, H, S, dh] (heads first) or [lead, S, H * dh] (packed), lead = [2, 5] (10
/// outer indices: enough for the multi-threaded path).
/// `portable` forces the portable kernels (the AVX2 ones run otherwise where the CPU has them).
fn attn_case(fault: AttnFault, portable: bool, heads: usize, s: usize, dh: usize, packed: bool, bias: BiasKind, seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let lead = [2usize, 5];
    let outer = 10;
    let dims: Vec<usize> = if packed { vec![2, 5, s, heads * dh] } else { vec![2, 5, heads, s, dh] };
    // Scale 1.5 gives peaked but not one-hot softmaxes.
    let mut inputs = vec![randn(&mut rng, &dims, 0.0, 1.5), randn(&mut rng, &dims, 0.0, 1.5), randn(&mut rng, &dims, 0.0, 1.0)];
    let scores: Vec<usize> = vec![lead[0], lead[1], heads, s, s];
    match bias {
        BiasKind::None => {}
        BiasKind::KeyPadding => {
            // Key j of item (b, t) masked with probability 0.3, never all of them.
            let mut v = vec![0f32; outer * s];
            for o in 0..outer {
                for j in 1..s {
                    if rng.bernoulli(0.3) {
                        v[o * s + j] = -1e9;
                    }
                }
            }
            inputs.push(Tensor::from_vec(v, (2, 5, 1, 1, s), &dev()).unwrap());
        }
        BiasKind::Random => inputs.push(randn(&mut rng, &[5, heads, s, s], 0.0, 1.0)),
    }
    let full_bias: Vec<f64> = match inputs.get(3) {
        Some(b) => values64(&b.broadcast_as(scores.as_slice()).unwrap().contiguous().unwrap()),
        None => vec![],
    };
    let fast = move |xs: &[Tensor]| {
        attention_with_fault(&xs[0], &xs[1], &xs[2], xs.get(3), if packed { Some(heads) } else { None }, fault, portable)
    };
    let reference = move |xs: &[Tensor]| if packed { attn_reference_packed(xs, heads) } else { attn_reference_heads_first(xs) };
    let exact = move |xs: &[Vec<f64>]| attn64(&xs[0], &xs[1], &xs[2], &full_bias, outer, heads, s, dh, packed);
    check_op(&fast, &reference, &exact, &inputs, 3, &[1.5, 1.5, 1.0], seed + 1)
}

fn attention_cases(portable: bool) {
    let kernel = if portable { "portable" } else { "default" };
    for (i, &s) in [15usize, 27, 45].iter().enumerate() {
        let seed = 10 + 10 * i as u64 + portable as u64 * 1000;
        attn_case(AttnFault::None, portable, 4, s, 8, false, BiasKind::None, seed)
            .assert_ok(&format!("attention ({kernel}) heads-first H=4 S={s}"));
        attn_case(AttnFault::None, portable, 4, s, 8, false, BiasKind::Random, seed + 1)
            .assert_ok(&format!("attention ({kernel}) heads-first H=4 S={s} random bias"));
        attn_case(AttnFault::None, portable, 8, s, 8, true, BiasKind::None, seed + 2)
            .assert_ok(&format!("attention ({kernel}) packed H=8 S={s}"));
        attn_case(AttnFault::None, portable, 8, s, 8, true, BiasKind::KeyPadding, seed + 3)
            .assert_ok(&format!("attention ({kernel}) packed H=8 S={s} key padding"));
    }
    // Other head widths (4 has no AVX2 kernel: always portable).
    attn_case(AttnFault::None, portable, 2, 27, 16, true, BiasKind::Random, 77)
        .assert_ok(&format!("attention ({kernel}) packed H=2 dh=16 S=27 random bias"));
    attn_case(AttnFault::None, portable, 4, 9, 4, true, BiasKind::KeyPadding, 78)
        .assert_ok(&format!("attention ({kernel}) packed H=4 dh=4 S=9 key padding"));
}

#[test]
fn attention_matches_reference_and_finite_differences() {
    attention_cases(false);
}

#[test]
fn portable_attention_matches_reference_and_finite_differences() {
    attention_cases(true);
}

#[test]
fn attention_negative_controls_are_caught() {
    for portable in [false, true] {
        let kernel = if portable { "portable" } else { "default" };
        attn_case(AttnFault::TransposedDk, portable, 4, 15, 8, false, BiasKind::None, 90)
            .assert_caught(&format!("attention ({kernel}), transposed dK"));
        attn_case(AttnFault::TransposedDk, portable, 8, 45, 8, true, BiasKind::KeyPadding, 91)
            .assert_caught(&format!("attention ({kernel}) packed, transposed dK"));
        attn_case(AttnFault::MissingSoftmaxCorrection, portable, 8, 27, 8, true, BiasKind::None, 92)
            .assert_caught(&format!("attention ({kernel}) packed, softmax backward without -D_i"));
    }
}

#[test]
fn key_padding_gives_masked_keys_exactly_zero_weight() {
    // Changing the value (and key) of a masked key changes no output at all.
    let mut rng = Rng::new(5);
    let (s, h, dh) = (45, 8, 8);
    let q = randn(&mut rng, &[1, 1, s, h * dh], 0.0, 1.0);
    let k = randn(&mut rng, &[1, 1, s, h * dh], 0.0, 1.0);
    let v = randn(&mut rng, &[1, 1, s, h * dh], 0.0, 1.0);
    let mut b = vec![0f32; s];
    b[30..].iter_mut().for_each(|x| *x = -1e9);
    let bias = Tensor::from_vec(b, (1, 1, 1, 1, s), &dev()).unwrap();
    let y0 = values(&potr3d_kernels::attention_packed(&q, &k, &v, Some(&bias), h).unwrap());
    let mut kv = values(&v);
    kv[40 * h * dh..].iter_mut().for_each(|x| *x += 100.0);
    let v2 = Tensor::from_vec(kv, (1, 1, s, h * dh), &dev()).unwrap();
    let y1 = values(&potr3d_kernels::attention_packed(&q, &k, &v2, Some(&bias), h).unwrap());
    assert_eq!(y0, y1);
}

/// Timing only (nothing asserted): the fused attention alone at the model's three shapes.
/// `cargo test --release -p potr3d-kernels --test attention -- --ignored --nocapture time_attention`
#[test]
#[ignore]
fn time_attention() {
    let mut rng = Rng::new(1);
    for (name, dims) in [("SPST", vec![16usize, 27, 3, 15, 64]), ("IPST", vec![16, 27, 45, 64]), ("SJTT", vec![16, 3, 15, 27, 64])] {
        let q = Var::from_tensor(&randn(&mut rng, &dims, 0.0, 1.0)).unwrap();
        let k = Var::from_tensor(&randn(&mut rng, &dims, 0.0, 1.0)).unwrap();
        let v = Var::from_tensor(&randn(&mut rng, &dims, 0.0, 1.0)).unwrap();
        let r = randn(&mut rng, &dims, 0.0, 1.0);
        let (mut tf, mut tb) = (vec![], vec![]);
        let slot = |v: Vec<(prof::Slot, f64, u64)>| v.iter().find(|x| x.0 == prof::Slot::AttentionBwd).unwrap().1;
        for _ in 0..15 {
            let t0 = std::time::Instant::now();
            let y = potr3d_kernels::attention_packed(q.as_tensor(), k.as_tensor(), v.as_tensor(), None, 8).unwrap();
            let t1 = std::time::Instant::now();
            let l = (y * &r).unwrap().sum_all().unwrap();
            let b0 = slot(prof::snapshot());
            let _g = l.backward().unwrap();
            tf.push((t1 - t0).as_secs_f64());
            tb.push(slot(prof::snapshot()) - b0);
        }
        tf.sort_by(|a, b| a.partial_cmp(b).unwrap());
        tb.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let (tf, tb) = (&tf[5..], &tb[5..]);
        let s = dims[dims.len() - 2];
        let heads_total = dims.iter().product::<usize>() / (s * 8);
        let flops = 4.0 * (heads_total * s * s * 8) as f64;
        eprintln!(
            "{name}: forward {:.2} ms ({:.1} GFLOP/s), backward op {:.2} ms (threads {})",
            tf[2] * 1e3,
            flops / tf[2] * 1e-9,
            tb[2] * 1e3,
            par::threads()
        );
    }
}
