//! Properties of the augmentation engine, checked on procedural walking motions (so the tests
//! need no data from ../shared).

use potr3d_augment::geometry::{norm, sub};
use potr3d_augment::scene::{feasible_interval, flip_pose, is_valid};
use potr3d_augment::{AugmentConfig, Generator, Sequence, Switches, Visibility, K};
use potr3d_core::camera::{ImageSize, Intrinsics};
use potr3d_core::synthetic::walker_pose;

/// Walkers in world coordinates (Y up): the synthetic poses are y-down, so turn them half a turn
/// about x.
fn motions() -> Vec<Sequence> {
    (0..4)
        .map(|i| Sequence {
            name: format!("walk{i}"),
            frames: (0..60)
                .map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 0.8 + 0.2 * i as f32, i as f32).map(|q| [q[0], -q[1], -q[2]]))
                .collect(),
        })
        .collect()
}

fn generator(cfg: AugmentConfig, seed: u64) -> Generator {
    Generator::new(cfg, motions(), seed).unwrap()
}

#[test]
fn reprojecting_the_targets_gives_the_inputs_wherever_no_noise_was_added() {
    let cfg = AugmentConfig { jitter_px: 0.0, ..AugmentConfig::default() };
    let g = generator(cfg, 1);
    let mut checked = 0;
    let mut perturbed = 0;
    for clip in g.clips(0, 40, 2).unwrap() {
        for t in 0..clip.t {
            for n in 0..clip.persons {
                for k in 0..K {
                    let i = clip.index_of(t, n, k);
                    let uv = clip.intrinsics.project(clip.joint(t, n, k)).unwrap();
                    let kp = clip.keypoint(t, n, k);
                    let d = ((uv[0] - kp[0]).powi(2) + (uv[1] - kp[1]).powi(2)).sqrt();
                    if clip.perturbed[i] {
                        perturbed += 1;
                    } else {
                        assert!(d < 1e-3, "clip {} t {t} n {n} k {k}: {d} px", clip.index);
                        checked += 1;
                    }
                }
            }
        }
    }
    assert!(checked > 1000 && perturbed > 100, "checked {checked}, perturbed {perturbed}");
}

#[test]
fn every_clip_is_valid_even_with_extreme_translations() {
    // Adversarial: PT drawn with a 1 km standard deviation, persons starting close, wide and
    // narrow lenses, steep tilts.
    let cfg = AugmentConfig {
        pt_std: 1000.0,
        distance: [1.5, 20.0],
        focal_over_width: [0.3, 3.0],
        gpr_choices: vec![-0.8, 0.8],
        gpt_choices: vec![-1.0, 5.0],
        max_depth: 30.0,
        ..AugmentConfig::default()
    };
    let g = generator(cfg.clone(), 2);
    let mut moved = 0;
    for clip in g.clips(0, 200, 2).unwrap() {
        for t in 0..clip.t {
            for n in 0..clip.persons {
                for k in 0..K {
                    assert!(clip.joint(t, n, k)[2] >= cfg.min_depth - 1e-4, "depth");
                }
                let [u, v] = clip.intrinsics.project(clip.joint(t, n, 0)).unwrap();
                assert!(clip.joint(t, n, 0)[2] <= cfg.max_depth + 1e-3, "too far");
                assert!((0.0..=clip.image.width).contains(&u) && (0.0..=clip.image.height).contains(&v), "root outside: {u} {v}");
            }
        }
        // Clipping kept the translations within the view, yet PT still moved people.
        assert!(clip.people.iter().all(|p| p.alpha.abs() < 100.0 && p.beta.abs() < 100.0));
        moved += clip.people.iter().filter(|p| p.alpha.abs() > 0.5 || p.beta.abs() > 0.5).count();
    }
    assert!(moved > 50, "PT moved {moved} persons");
}

#[test]
fn the_pt_interval_is_exact() {
    let image = ImageSize { width: 1280.0, height: 720.0 };
    let cam = Intrinsics { fx: 900.0, fy: 900.0, cx: 640.0, cy: 360.0 };
    let person: Vec<[[f32; 3]; K]> = (0..27).map(|f| walker_pose(f as f32 / 30.0, [1.0, 0.2, 4.0], 1.0, 0.0)).collect();
    assert!(is_valid(&person, &cam, image, [0.5, 30.0]));
    for dir in [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 1.0, 0.0]] {
        let (lo, hi) = feasible_interval(&person, dir, &cam, image, [0.5, 30.0]).unwrap();
        assert!(lo <= 0.0 && 0.0 <= hi);
        let moved = |a: f32| -> Vec<[[f32; 3]; K]> {
            person.iter().map(|f| f.map(|q| [q[0] + a * dir[0], q[1] + a * dir[1], q[2] + a * dir[2]])).collect()
        };
        for a in [lo, hi] {
            if a.is_finite() {
                let eps = 1e-3 * a.abs().max(1.0);
                assert!(is_valid(&moved(a - eps.copysign(a)), &cam, image, [0.5, 30.0]), "inside the bound {a} along {dir:?}");
                assert!(!is_valid(&moved(a + eps.copysign(a)), &cam, image, [0.5, 30.0]), "beyond the bound {a} along {dir:?}");
            }
        }
    }
}

#[test]
fn flipping_twice_is_the_identity_and_once_swaps_sides() {
    let p = walker_pose(0.3, [0.2, 0.0, 3.0], 1.0, 0.5);
    assert_eq!(flip_pose(&flip_pose(&p)), p);
    let f = flip_pose(&p);
    assert_eq!(f[4], [-p[1][0], p[1][1], p[1][2]]); // new l_hip is the mirrored old r_hip
    assert_ne!(f, p);
}

#[test]
fn same_seed_same_clips_on_any_thread_count() {
    let a = generator(AugmentConfig::default(), 7).clips(100, 12, 1).unwrap();
    let b = generator(AugmentConfig::default(), 7).clips(100, 12, 3).unwrap();
    assert_eq!(a, b);
    let c = generator(AugmentConfig::default(), 8).clips(100, 12, 2).unwrap();
    assert_ne!(a, c);
    // The endless stream gives the same clips in any chunking.
    let g = generator(AugmentConfig::default(), 7);
    let streamed: Vec<_> = g.stream(100, 2, 5).take(12).map(|c| c.unwrap()).collect();
    assert_eq!(a, streamed);
}

#[test]
fn empty_slots_are_masked_and_switches_turn_things_off() {
    let off = Switches {
        person_translation: false,
        person_rotation: false,
        ground_plane_translation: false,
        ground_plane_rotation: false,
        occlusion: false,
        body_size: false,
        flip: false,
    };
    let g = generator(AugmentConfig { switches: off, ..AugmentConfig::default() }, 3);
    let mut saw_partial = false;
    for clip in g.clips(0, 30, 2).unwrap() {
        assert_eq!((clip.gamma, clip.phi), (0.0, 0.0));
        for p in &clip.people {
            assert_eq!((p.theta, p.alpha, p.beta, p.size, p.flipped), (0.0, 0.0, 0.0, 1.0, false));
        }
        assert!(clip.visibility.iter().all(|&v| v == Visibility::Visible));
        for t in 0..clip.t {
            for n in clip.persons..clip.n {
                saw_partial = true;
                for k in 0..K {
                    assert_eq!(clip.confidence[clip.index_of(t, n, k)], 0.0);
                }
            }
        }
        // Without GPR the floor stays level: the fitted normal points straight up.
        assert!(clip.plane.n[1] < -0.99, "{:?}", clip.plane.n);
    }
    assert!(saw_partial);
    // With everything on, occlusion happens somewhere.
    let on = generator(AugmentConfig { persons_min: 3, ..AugmentConfig::default() }, 3).clips(0, 30, 2).unwrap();
    assert!(on.iter().any(|c| c.visibility.contains(&Visibility::OccludedByOther)));
    // And some occluded joints were dropped (confidence 0, so masked).
    assert!(on.iter().any(|c| (0..c.visibility.len()).any(|i| c.visibility[i] == Visibility::OccludedByOther && c.confidence[i] == 0.0)));
}

#[test]
fn detector_style_hips_widen_the_2d_hips_and_nothing_else() {
    let base = AugmentConfig { jitter_px: 0.0, switches: Switches { occlusion: false, ..Switches::default() }, ..AugmentConfig::default() };
    let off = generator(base.clone(), 5).clips(0, 6, 1).unwrap();
    let on = generator(AugmentConfig { hip_spread: [0.05, 0.05], ..base }, 5).clips(0, 6, 1).unwrap();
    let (l, r) = (4, 1); // body15 l_hip, r_hip
    let dist = |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let mut checked = 0;
    for (a, b) in off.iter().zip(&on) {
        assert_eq!(a.joints_cam, b.joints_cam, "the 3D targets stay the joints");
        for t in 0..b.t {
            for n in 0..b.persons {
                let (jl, jr) = (b.joint(t, n, l), b.joint(t, n, r));
                let d: Vec<f32> = (0..3).map(|i| jl[i] - jr[i]).collect();
                let len = d.iter().map(|x| x * x).sum::<f32>().sqrt();
                let out = |j: [f32; 3], sign: f32| std::array::from_fn(|i| j[i] + sign * d[i] / len * 0.05);
                let want_l = b.intrinsics.project(out(jl, 1.0)).unwrap();
                let want_r = b.intrinsics.project(out(jr, -1.0)).unwrap();
                assert!(dist(b.keypoint(t, n, l), want_l) < 1e-2 && dist(b.keypoint(t, n, r), want_r) < 1e-2);
                // Negative control: without the spread the hips are the joints' projections, and
                // narrower in 2D.
                assert!(dist(a.keypoint(t, n, l), a.intrinsics.project(jl).unwrap()) < 1e-3);
                assert!(dist(b.keypoint(t, n, l), b.keypoint(t, n, r)) > dist(a.keypoint(t, n, l), a.keypoint(t, n, r)));
                // Every other joint is seen where it was.
                for k in (0..K).filter(|&k| k != l && k != r) {
                    assert!(dist(a.keypoint(t, n, k), b.keypoint(t, n, k)) < 1e-4);
                }
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "{checked}");
}

/// Bone lengths of a body15 pose, parent order.
fn bones(p: &[[f32; 3]; K]) -> Vec<f32> {
    potr3d_core::BODY15.parents.iter().enumerate().skip(1).map(|(j, &a)| norm(sub(p[j], p[a as usize]))).collect()
}

/// Person `n` of clip `c` keeps every bone's length through the clip (an edited skeleton is still
/// one rigid skeleton).
fn assert_rigid(c: &potr3d_augment::Clip, n: usize) {
    let pose = |t: usize| std::array::from_fn::<[f32; 3], K, _>(|k| c.joint(t, n, k));
    let first = bones(&pose(0));
    for t in 1..c.t {
        assert!(bones(&pose(t)).iter().zip(&first).all(|(a, b)| (a - b).abs() < 1e-4 * b.max(0.1)), "person {n}, frame {t}");
    }
}

#[test]
fn a_mixed_limb_keeps_the_base_bones_and_bends_as_the_donor_does() {
    use potr3d_augment::geometry::{apply, rotation};
    use potr3d_augment::limbs::{mix_limbs, LIMBS};
    let seqs = motions();
    let base = seqs[0].frames[10];
    // Another walker: another size and phase.
    let donor = seqs[3].frames[37];
    // The donor turned and moved anywhere: the body frame makes that irrelevant.
    let turn = rotation([0.3, 1.0, -0.2], 2.1);
    let moved: [[f32; 3]; K] = donor.map(|q| {
        let r = apply(&turn, q);
        [r[0] + 4.0, r[1] - 1.0, r[2] + 7.0]
    });
    for mask in 1..16u32 {
        let limbs = std::array::from_fn(|i| mask & (1 << i) != 0);
        let out = mix_limbs(&base, &donor, limbs);
        let b = (bones(&out), bones(&base));
        assert!(b.0.iter().zip(&b.1).all(|(x, y)| (x - y).abs() < 1e-5), "bone lengths {b:?}");
        let again = mix_limbs(&base, &moved, limbs);
        assert!(out.iter().zip(&again).all(|(p, q)| norm(sub(*p, *q)) < 1e-4), "depends on where the donor stands");
        for (i, limb) in LIMBS.iter().enumerate() {
            let changed = limb[1..].iter().map(|&j| norm(sub(out[j], base[j]))).fold(0.0, f32::max);
            if limbs[i] {
                assert!(changed > 0.02, "limb {i} mixed but moved only {changed} m");
            } else {
                assert_eq!(changed, 0.0, "limb {i} not mixed but moved");
            }
        }
        // Torso and head stay the base's.
        for j in [0, 1, 4, 7, 8, 9, 12] {
            assert_eq!(out[j], base[j]);
        }
    }
    // Negative controls: no limbs, or the base as its own donor, change nothing.
    assert_eq!(mix_limbs(&base, &donor, [false; 4]), base);
    let own = mix_limbs(&base, &base, [true; 4]);
    assert!(own.iter().zip(&base).all(|(p, q)| norm(sub(*p, *q)) < 1e-5));
}

#[test]
fn limb_mixing_is_off_by_default_and_keeps_each_skeleton_rigid_when_on() {
    let base = AugmentConfig { jitter_px: 0.0, ..AugmentConfig::default() };
    let off = generator(base.clone(), 6).clips(0, 20, 1).unwrap();
    assert!(off.iter().all(|c| c.people.iter().all(|p| p.limb_donor.is_none())));
    let on = generator(AugmentConfig { limb_mix: 1.0, ..base.clone() }, 6).clips(0, 20, 2).unwrap();
    let mut mixed = 0;
    for c in &on {
        for (n, rec) in c.people.iter().enumerate() {
            let donor = rec.limb_donor.as_ref().expect("limb_mix 1 mixes everyone");
            assert!(donor.limbs.iter().any(|&l| l));
            assert_rigid(c, n);
            mixed += 1;
        }
    }
    assert!(mixed >= 20, "{mixed}");
    // The mixed stream differs from the unmixed one (the control that the switch does something).
    assert!(on.iter().zip(&off).any(|(a, b)| a.joints_cam != b.joints_cam));
    // The setting is refused outside [0, 1].
    assert!(Generator::new(AugmentConfig { limb_mix: 1.5, ..base }, motions(), 1).is_err());
}

#[test]
fn a_bent_trunk_turns_the_upper_body_forward_and_keeps_every_bone() {
    use potr3d_augment::geometry::{cross, dot, normalize};
    use potr3d_augment::limbs::{bend_trunk, UPPER_BODY};
    let base = motions()[1].frames[20];
    let spine = |p: &[[f32; 3]; K]| normalize(sub(p[7], p[0]));
    // The body's forward: across (right to left hip) x the spine, as the limb module's frame.
    let forward = normalize(cross(normalize(sub(base[4], base[1])), spine(&base)));
    for angle in [-0.35f32, 0.4, 1.0, 1.57] {
        let out = bend_trunk(&base, angle);
        let b = (bones(&out), bones(&base));
        assert!(b.0.iter().zip(&b.1).all(|(x, y)| (x - y).abs() < 1e-5), "bone lengths {b:?}");
        // The spine turned by the angle, towards the front for a positive angle.
        let turned = dot(spine(&out), spine(&base)).clamp(-1.0, 1.0).acos();
        assert!((turned - angle.abs()).abs() < 1e-3, "angle {angle}: spine turned {turned}");
        let lean = dot(spine(&out), forward) - dot(spine(&base), forward);
        assert!(lean * angle > 0.0, "angle {angle}: lean {lean}");
        // Pelvis and legs stay; every upper-body joint moves.
        for j in 0..7 {
            assert_eq!(out[j], base[j], "joint {j}");
        }
        for j in UPPER_BODY {
            assert!(norm(sub(out[j], base[j])) > 0.01, "angle {angle}: joint {j} did not move");
        }
    }
    // Negative control: no angle, no change.
    assert!(bend_trunk(&base, 0.0).iter().zip(&base).all(|(p, q)| norm(sub(*p, *q)) < 1e-6));
}

#[test]
fn trunk_bending_is_off_by_default_and_bends_within_its_range_when_on() {
    let base = AugmentConfig { jitter_px: 0.0, ..AugmentConfig::default() };
    let off = generator(base.clone(), 8).clips(0, 20, 1).unwrap();
    assert!(off.iter().all(|c| c.people.iter().all(|p| p.trunk_bend.is_none())));
    let range = [0.5f32, 1.2];
    let on_cfg = AugmentConfig { trunk_bend: 1.0, trunk_bend_range: range, limb_mix: 0.5, ..base.clone() };
    let on = generator(on_cfg, 8).clips(0, 20, 2).unwrap();
    let mut bent = 0;
    for c in &on {
        for (n, rec) in c.people.iter().enumerate() {
            let angle = rec.trunk_bend.expect("trunk_bend 1 bends everyone");
            assert!((range[0]..=range[1]).contains(&angle), "{angle}");
            assert_rigid(c, n);
            bent += 1;
        }
    }
    assert!(bent >= 20, "{bent}");
    assert!(on.iter().zip(&off).any(|(a, b)| a.joints_cam != b.joints_cam));
    // Refused: a probability outside [0, 1], a range past a quarter turn or decreasing.
    for bad in [
        AugmentConfig { trunk_bend: 1.5, ..base.clone() },
        AugmentConfig { trunk_bend_range: [-0.2, 2.0], ..base.clone() },
        AugmentConfig { trunk_bend_range: [0.5, 0.2], ..base },
    ] {
        assert!(Generator::new(bad, motions(), 1).is_err());
    }
}

#[test]
fn scaled_bones_keep_their_directions_and_take_their_groups_factor() {
    use potr3d_augment::geometry::{dot, normalize};
    use potr3d_augment::limbs::{scale_bones, BONE_GROUP};
    let base = motions()[2].frames[33];
    let factors = [0.9, 1.1, 0.95, 1.05, 0.92, 1.08, 0.97, 1.03];
    let out = scale_bones(&base, factors);
    let parents = potr3d_core::BODY15.parents;
    for j in 1..K {
        let a = parents[j] as usize;
        let (b0, b1) = (sub(base[j], base[a]), sub(out[j], out[a]));
        let ratio = norm(b1) / norm(b0);
        assert!((ratio - factors[BONE_GROUP[j]]).abs() < 1e-4, "joint {j}: ratio {ratio}");
        assert!(dot(normalize(b0), normalize(b1)) > 1.0 - 1e-5, "joint {j} turned");
    }
    assert_eq!(out[0], base[0]);
    // Negative control: factors of 1 change nothing.
    assert!(scale_bones(&base, [1.0; 8]).iter().zip(&base).all(|(p, q)| norm(sub(*p, *q)) < 1e-6));
}

#[test]
fn bone_scaling_is_off_by_default_and_keeps_each_skeleton_rigid_when_on() {
    let base = AugmentConfig { jitter_px: 0.0, ..AugmentConfig::default() };
    let off = generator(base.clone(), 9).clips(0, 20, 1).unwrap();
    assert!(off.iter().all(|c| c.people.iter().all(|p| p.bone_scales.is_none())));
    let on = generator(AugmentConfig { bone_scale: 0.1, limb_mix: 0.5, ..base.clone() }, 9).clips(0, 20, 2).unwrap();
    let mut scaled = 0;
    for c in &on {
        for (n, rec) in c.people.iter().enumerate() {
            let f = rec.bone_scales.expect("bone_scale > 0 scales everyone");
            assert!(f.iter().all(|x| (0.9..=1.1).contains(x)), "{f:?}");
            assert_rigid(c, n);
            scaled += 1;
        }
    }
    assert!(scaled >= 20, "{scaled}");
    assert!(on.iter().zip(&off).any(|(a, b)| a.joints_cam != b.joints_cam));
    assert!(Generator::new(AugmentConfig { bone_scale: 0.6, ..base }, motions(), 1).is_err());
}
