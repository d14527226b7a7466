//! Properties of the candle forward pass that hold for any weights.

use candle_core::Device;
use potr3d_core::batch::InputBatch;
use potr3d_core::camera::{decode_root, ImageSize, Intrinsics};
use potr3d_model::{Config, Lifter};

fn tiny() -> Config {
    Config { name: "tiny".into(), dim: 16, heads: 2, layers: 2, t_max: 9, n_max: 3, ..Config::default() }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn shapes_and_root_decoding_match_the_camera_model() {
    let cfg = tiny();
    let dev = Device::Cpu;
    let model = Lifter::random(&cfg, 11, &dev).unwrap();
    let batch = InputBatch::random(2, 7, 3, 15, 5);
    let (joints, raw) = model.infer(&batch, &dev).unwrap();
    assert_eq!(joints.len(), 2 * 7 * 3 * 15 * 3);
    assert!(joints.iter().all(|v| v.is_finite()));
    // Every token: root decodes by the reference camera functions, others are root + offset.
    for b in 0..2 {
        let intr = Intrinsics {
            fx: batch.intrinsics[4 * b],
            fy: batch.intrinsics[4 * b + 1],
            cx: batch.intrinsics[4 * b + 2],
            cy: batch.intrinsics[4 * b + 3],
        };
        let image = ImageSize { width: batch.image_size[2 * b], height: batch.image_size[2 * b + 1] };
        for tn in 0..7 * 3 {
            let base = (b * 7 * 3 + tn) * 15 * 3;
            let r = [raw[base], raw[base + 1], raw[base + 2]];
            let root = decode_root(r, &intr, image);
            for i in 0..3 {
                assert!(
                    (joints[base + i] - root[i]).abs() <= 1e-4 * root[i].abs().max(1.0),
                    "root {i}: {} vs {}",
                    joints[base + i],
                    root[i]
                );
            }
            for j in 1..15 {
                for i in 0..3 {
                    let want = root[i] + raw[base + 3 * j + i];
                    assert!((joints[base + 3 * j + i] - want).abs() <= 1e-4 * want.abs().max(1.0));
                }
            }
        }
    }
}

#[test]
fn masked_keypoints_and_empty_persons_do_not_leak() {
    let cfg = tiny();
    let dev = Device::Cpu;
    let model = Lifter::random(&cfg, 12, &dev).unwrap();
    let (t, n, k) = (6, 3, 15);
    let mut batch = InputBatch::random(1, t, n, k, 9);
    // Person 2 is empty in frame 3; person 0 has joint 4 masked in every frame.
    for j in 0..k {
        batch.confidence[(3 * n + 2) * k + j] = 0.0;
    }
    for f in 0..t {
        batch.confidence[(f * n) * k + 4] = 0.1;
    }
    let (base, _) = model.infer(&batch, &dev).unwrap();

    // Moving a masked keypoint changes nothing at all.
    let mut moved = batch.clone();
    for f in 0..t {
        let i = (f * n) * k + 4;
        moved.keypoints[2 * i] += 300.0;
        moved.keypoints[2 * i + 1] -= 200.0;
    }
    let (out, _) = model.infer(&moved, &dev).unwrap();
    assert_eq!(max_abs_diff(&base, &out), 0.0);

    // Moving the empty person's keypoints in frame 3 changes nothing for persons 0 and 1 in that
    // frame (IPST masks it; temporal mixing happens only within a person).
    let mut moved = batch.clone();
    for j in 0..k {
        let i = (3 * n + 2) * k + j;
        moved.keypoints[2 * i] += 500.0;
    }
    let (out, _) = model.infer(&moved, &dev).unwrap();
    let frame3_p01 = |v: &[f32]| v[(3 * n) * k * 3..(3 * n + 2) * k * 3].to_vec();
    assert_eq!(max_abs_diff(&frame3_p01(&base), &frame3_p01(&out)), 0.0);

    // Negative control: moving a *valid* keypoint of person 2 does change persons 0 and 1.
    let mut moved = batch.clone();
    let i = (2 * n + 2) * k + 1;
    assert!(
        moved.confidence[i] >= cfg.mask_threshold || {
            moved.confidence[i] = 0.9;
            true
        }
    );
    for j in 0..k {
        moved.confidence[(2 * n + 2) * k + j] = 0.9;
    }
    let mut moved2 = moved.clone();
    moved2.keypoints[2 * i] += 500.0;
    let (a, _) = model.infer(&moved, &dev).unwrap();
    let (b, _) = model.infer(&moved2, &dev).unwrap();
    let frame2_p01 = |v: &[f32]| v[(2 * n) * k * 3..(2 * n + 2) * k * 3].to_vec();
    assert!(max_abs_diff(&frame2_p01(&a), &frame2_p01(&b)) > 1e-6);
}

#[test]
fn shorter_clips_and_person_order() {
    let cfg = tiny();
    let dev = Device::Cpu;
    let model = Lifter::random(&cfg, 13, &dev).unwrap();
    // T below t_max works; T above is refused with an error, not a panic.
    let short = InputBatch::random(1, 4, 2, 15, 1);
    assert!(model.infer(&short, &dev).is_ok());
    let long = InputBatch::random(1, 10, 2, 15, 1);
    assert!(model.infer(&long, &dev).is_err());
    // No positional encoding for persons: swapping two persons swaps their outputs.
    let (t, n, k) = (5, 2, 15);
    let batch = InputBatch::random(1, t, n, k, 2);
    let mut swapped = batch.clone();
    for f in 0..t {
        for j in 0..k {
            let (a, b) = ((f * n) * k + j, (f * n + 1) * k + j);
            swapped.confidence.swap(a, b);
            swapped.keypoints.swap(2 * a, 2 * b);
            swapped.keypoints.swap(2 * a + 1, 2 * b + 1);
        }
    }
    let (o1, _) = model.infer(&batch, &dev).unwrap();
    let (o2, _) = model.infer(&swapped, &dev).unwrap();
    for f in 0..t {
        let p = |v: &[f32], ni: usize| v[((f * n + ni) * k) * 3..((f * n + ni + 1) * k) * 3].to_vec();
        assert!(max_abs_diff(&p(&o1, 0), &p(&o2, 1)) < 1e-4);
    }
}

/// The ablation switches: without IPST persons are lifted independently of each other, and
/// without SJTT frames are lifted independently; with the block on, the same change leaks.
#[test]
fn ablation_switches_remove_the_mixing_they_name() {
    let dev = Device::Cpu;
    let (t, n, k) = (5, 2, 15);
    let batch = InputBatch::random(1, t, n, k, 21);
    // Move person 1 in every frame; look at person 0.
    let mut other_person = batch.clone();
    for f in 0..t {
        for j in 0..k {
            other_person.keypoints[2 * ((f * n + 1) * k + j)] += 120.0;
        }
    }
    // Move every keypoint of frame 4; look at frames 0..4.
    let mut other_frame = batch.clone();
    for i in 4 * n * k..5 * n * k {
        other_frame.keypoints[2 * i + 1] -= 90.0;
    }
    let person0 = |v: &[f32]| (0..t).flat_map(|f| v[(f * n) * k * 3..(f * n + 1) * k * 3].to_vec()).collect::<Vec<_>>();
    let frames0to3 = |v: &[f32]| v[..4 * n * k * 3].to_vec();
    for (ipst, sjtt) in [(true, true), (false, true), (true, false)] {
        let cfg = Config { ipst, sjtt, ..tiny() };
        let model = Lifter::random(&cfg, 13, &dev).unwrap();
        let (base, _) = model.infer(&batch, &dev).unwrap();
        let (moved_p, _) = model.infer(&other_person, &dev).unwrap();
        let (moved_f, _) = model.infer(&other_frame, &dev).unwrap();
        let across_persons = max_abs_diff(&person0(&base), &person0(&moved_p));
        let across_frames = max_abs_diff(&frames0to3(&base), &frames0to3(&moved_f));
        assert_eq!(across_persons == 0.0, !ipst, "ipst={ipst}: person 0 moved by {across_persons}");
        assert_eq!(across_frames == 0.0, !sjtt, "sjtt={sjtt}: frames 0..4 moved by {across_frames}");
    }
    let full = Lifter::random(&tiny(), 1, &dev).unwrap().param_count();
    let no_ipst = Lifter::random(&Config { ipst: false, ..tiny() }, 1, &dev).unwrap().param_count();
    assert!(no_ipst < full);
    assert!(Config { ipst: false, ..tiny() }.flops_per_clip(9, 3) < tiny().flops_per_clip(9, 3));
}

#[test]
fn the_root_is_placed_from_the_hips_where_both_are_seen() {
    // The same weights decoded both ways: only the anchor of the root's image position differs,
    // by the hips' midpoint minus the valid keypoints' mean, and only where both hips are valid.
    let dev = Device::Cpu;
    let hips = Lifter::random(&Config { root_from_hips: true, ..tiny() }, 13, &dev).unwrap();
    let mean = Lifter::random(&Config { root_from_hips: false, ..tiny() }, 13, &dev).unwrap();
    let (b_n, t_n, n_n, k_n) = (2, 7, 3, 15);
    let batch = InputBatch::random(b_n, t_n, n_n, k_n, 21);
    let (_, raw_h) = hips.infer(&batch, &dev).unwrap();
    let (_, raw_m) = mean.infer(&batch, &dev).unwrap();
    let threshold = tiny().mask_threshold;
    let (l, r) = (4, 1); // body15 l_hip, r_hip
    let (mut anchored, mut fell_back) = (0, 0);
    for b in 0..b_n {
        let (w, h) = (batch.image_size[2 * b], batch.image_size[2 * b + 1]);
        let screen = |x: f32, y: f32| [x * 2.0 / w - 1.0, y * 2.0 / w - h / w];
        for tn in 0..t_n * n_n {
            let token = b * t_n * n_n + tn;
            let valid = |k: usize| batch.confidence[token * k_n + k] >= threshold;
            let at = |k: usize| screen(batch.keypoints[(token * k_n + k) * 2], batch.keypoints[(token * k_n + k) * 2 + 1]);
            let count = (0..k_n).filter(|&k| valid(k)).count();
            let mut m = [0.0f32; 2];
            for k in (0..k_n).filter(|&k| valid(k)) {
                let p = at(k);
                m = [m[0] + p[0] / count as f32, m[1] + p[1] / count as f32];
            }
            let want = if valid(l) && valid(r) {
                anchored += 1;
                let (a, c) = (at(l), at(r));
                [(a[0] + c[0]) / 2.0 - m[0], (a[1] + c[1]) / 2.0 - m[1]]
            } else {
                fell_back += 1;
                [0.0, 0.0]
            };
            for i in 0..2 {
                let got = raw_h[token * k_n * 3 + i] - raw_m[token * k_n * 3 + i];
                assert!((got - want[i]).abs() < 1e-4, "token {token} axis {i}: {got} vs {}", want[i]);
            }
            // Depth and the other joints do not depend on the anchor.
            assert!(
                max_abs_diff(&raw_h[token * k_n * 3 + 2..(token + 1) * k_n * 3], &raw_m[token * k_n * 3 + 2..(token + 1) * k_n * 3]) < 1e-6
            );
        }
    }
    // Both cases occurred, so neither branch went untested.
    assert!(anchored > 0 && fell_back > 0, "anchored {anchored}, fell back {fell_back}");
}
