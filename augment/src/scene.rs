//! Composing persons into one camera-space scene: placement, then PR, GPT, GPR and PT.

use crate::geometry::{add, apply, dot, fit_plane, rotate_about, rotation, scale, sub, Plane, V3};
use crate::limbs::{bend_trunk, mix_limbs, scale_bones, LimbDonor, LimbPick};
use crate::{AugmentConfig, PersonRecord, Sequence, K};
use potr3d_core::camera::{ImageSize, Intrinsics};
use potr3d_core::rng::Rng;
use potr3d_core::BODY15;

const ROOT: usize = 0;
const ANKLES: [usize; 2] = [3, 6];

/// Persons in camera space (x right, y down, z forward, metres), before projection.
#[derive(Debug, Clone)]
pub struct Scene {
    pub image: ImageSize,
    pub intrinsics: Intrinsics,
    /// persons[p][t][k]
    pub persons: Vec<Vec<[V3; K]>>,
    pub people: Vec<PersonRecord>,
    pub camera_height: f32,
    pub gamma: f32,
    pub phi: f32,
    pub plane: Plane,
}

/// Mirrors a pose left-right (x -> -x in the motion's own frame) and swaps left and right joints.
pub fn flip_pose(p: &[V3; K]) -> [V3; K] {
    let mut out = *p;
    for q in out.iter_mut() {
        q[0] = -q[0];
    }
    for &(l, r) in BODY15.mirror_pairs {
        out.swap(l, r);
    }
    out
}

fn mean_root(frames: &[[V3; K]]) -> V3 {
    let n = frames.len() as f32;
    frames.iter().fold([0.0; 3], |a, f| add(a, scale(f[ROOT], 1.0 / n)))
}

fn pick<T: Copy>(rng: &mut Rng, xs: &[T]) -> T {
    xs[rng.below(xs.len())]
}

fn uniform(rng: &mut Rng, r: [f32; 2]) -> f32 {
    rng.range(r[0] as f64, r[1] as f64) as f32
}

/// The exact interval of `a` for which every joint `q + a d` is at least `depth[0]` in front of
/// the camera and every root `r + a d` projects inside the image, at most `depth[1]` away. Each condition is linear in
/// `a` once the depth is positive, so the set is an interval. `None` if it is empty.
pub fn feasible_interval(frames: &[[V3; K]], d: V3, cam: &Intrinsics, image: ImageSize, depth: [f32; 2]) -> Option<(f32, f32)> {
    let (mut lo, mut hi) = (f32::NEG_INFINITY, f32::INFINITY);
    // c * a >= e
    let mut constrain = |c: f32, e: f32| {
        if c > 1e-12 {
            lo = lo.max(e / c);
        } else if c < -1e-12 {
            hi = hi.min(e / c);
        } else if e > 0.0 {
            lo = f32::INFINITY; // infeasible whatever a is
        }
    };
    for f in frames {
        for q in f {
            constrain(d[2], depth[0] - q[2]);
        }
        let r = f[ROOT];
        constrain(-d[2], r[2] - depth[1]);
        // 0 <= fx x / z + cx <= w  <=>  fx x + cx z >= 0  and  fx x + (cx - w) z <= 0
        constrain(cam.fx * d[0] + cam.cx * d[2], -(cam.fx * r[0] + cam.cx * r[2]));
        constrain(-(cam.fx * d[0] + (cam.cx - image.width) * d[2]), cam.fx * r[0] + (cam.cx - image.width) * r[2]);
        constrain(cam.fy * d[1] + cam.cy * d[2], -(cam.fy * r[1] + cam.cy * r[2]));
        constrain(-(cam.fy * d[1] + (cam.cy - image.height) * d[2]), cam.fy * r[1] + (cam.cy - image.height) * r[2]);
    }
    (lo <= hi).then_some((lo, hi))
}

/// True when every joint is at least `depth[0]` in front and every root is inside the image and
/// at most `depth[1]` away.
pub fn is_valid(frames: &[[V3; K]], cam: &Intrinsics, image: ImageSize, depth: [f32; 2]) -> bool {
    frames.iter().all(|f| {
        f.iter().all(|q| q[2] >= depth[0])
            && f[ROOT][2] <= depth[1]
            && match cam.project(f[ROOT]) {
                Some([u, v]) => (0.0..=image.width).contains(&u) && (0.0..=image.height).contains(&v),
                None => false,
            }
    })
}

/// What changes each person's own pose before placement, one entry per pick (a missing entry
/// changes nothing).
#[derive(Debug, Clone, Copy, Default)]
pub struct PoseEdits<'a> {
    /// The limb donor, where the person's limbs are mixed.
    pub donors: &'a [Option<LimbPick>],
    /// The trunk bend angle (radians), where the person is bent; applied before the mixing.
    pub bends: &'a [Option<f32>],
    /// The bone groups' factors, where the person's bones are scaled; applied first.
    pub bones: &'a [Option<[f32; 8]>],
}

impl Scene {
    /// Composes one scene from `picks` (sequence, start frame), each person's pose first edited
    /// as `edits` says. `None` when the draw gives no valid scene (the caller draws again).
    pub fn compose(cfg: &AugmentConfig, seqs: &[Sequence], picks: &[(usize, usize)], edits: PoseEdits, rng: &mut Rng) -> Option<Scene> {
        let sw = cfg.switches;
        let t = cfg.frames;
        // Camera.
        let [w, h] = pick(rng, &cfg.image_sizes);
        let image = ImageSize { width: w, height: h };
        let f = uniform(rng, cfg.focal_over_width) * w;
        let jx = cfg.principal_jitter * w * rng.range(-1.0, 1.0) as f32;
        let jy = cfg.principal_jitter * h * rng.range(-1.0, 1.0) as f32;
        let cam = Intrinsics { fx: f, fy: f, cx: w / 2.0 + jx, cy: h / 2.0 + jy };
        let camera_height = uniform(rng, cfg.camera_height);

        // Placement: each person on the floor y = camera_height (camera space, y down).
        let mut persons = Vec::with_capacity(picks.len());
        let mut people = Vec::with_capacity(picks.len());
        for (i, &(si, start)) in picks.iter().enumerate() {
            let seq = &seqs[si];
            let flipped = sw.flip && rng.bernoulli(cfg.flip_probability);
            let size = if sw.body_size { uniform(rng, cfg.size_range) } else { 1.0 };
            let azimuth = rng.range(0.0, std::f64::consts::TAU) as f32;
            let donor = edits.donors.get(i).copied().flatten();
            let bend = edits.bends.get(i).copied().flatten();
            let bones = edits.bones.get(i).copied().flatten();
            // Each frame: bones scaled, trunk bent, limbs mixed, in that order, then the flip.
            let mut frames: Vec<[V3; K]> = seq.frames[start..start + t]
                .iter()
                .enumerate()
                .map(|(f, p)| {
                    let p = bones.map_or(*p, |factors| scale_bones(p, factors));
                    let p = bend.map_or(p, |angle| bend_trunk(&p, angle));
                    let p = donor.map_or(p, |d| mix_limbs(&p, &seqs[d.seq].frames[d.start + f], d.limbs));
                    if flipped {
                        flip_pose(&p)
                    } else {
                        p
                    }
                })
                .collect();
            // World (Y up) -> the motion's floor point under its mean root.
            let floor = frames.iter().flat_map(|p| ANKLES.map(|a| p[a][1])).fold(f32::INFINITY, f32::min);
            let m = mean_root(&frames);
            let ground = [m[0], floor, m[2]];
            let yaw = rotation([0.0, 1.0, 0.0], azimuth);
            let depth = uniform(rng, cfg.distance);
            let u0 = rng.range(0.25, 0.75) as f32 * w;
            let x0 = depth * (u0 - cam.cx) / cam.fx;
            for p in frames.iter_mut() {
                for q in p.iter_mut() {
                    // Scale about the floor point, turn about the vertical, then to camera axes
                    // by a half turn about x ((x, y, z) -> (x, -y, -z): a rotation, so no
                    // mirroring), standing on the floor camera_height below the camera.
                    let local = apply(&yaw, scale(sub(*q, ground), size));
                    *q = [local[0] + x0, camera_height - local[1], depth - local[2]];
                }
            }
            persons.push(frames);
            people.push(PersonRecord {
                source: seq.name.clone(),
                start_frame: start,
                flipped,
                size,
                azimuth,
                theta: 0.0,
                alpha: 0.0,
                beta: 0.0,
                limb_donor: donor.map(|d| LimbDonor { source: seqs[d.seq].name.clone(), start_frame: d.start, limbs: d.limbs }),
                trunk_bend: bend,
                bone_scales: bones,
            });
        }

        // The ground plane fitted to every ankle of every person and frame.
        let ankles: Vec<V3> = persons.iter().flat_map(|p| p.iter().flat_map(|f| ANKLES.map(|a| f[a]))).collect();
        let mut plane = fit_plane(&ankles).unwrap_or(Plane {
            centroid: [0.0, camera_height, cfg.distance[0]],
            b1: [1.0, 0.0, 0.0],
            b2: [0.0, 0.0, 1.0],
            n: [0.0, -1.0, 0.0],
        });

        // PR: each person about the plane normal through its mean root.
        for (p, rec) in persons.iter_mut().zip(people.iter_mut()) {
            rec.theta = if sw.person_rotation { rng.range(-cfg.pr_max as f64, cfg.pr_max as f64) as f32 } else { 0.0 };
            let rot = rotation(plane.n, rec.theta);
            let c = mean_root(p);
            p.iter_mut().for_each(|f| f.iter_mut().for_each(|q| *q = rotate_about(&rot, c, *q)));
        }
        // GPT: everything along the camera z axis.
        let gamma = if sw.ground_plane_translation { pick(rng, &cfg.gpt_choices) } else { 0.0 };
        let shift = [0.0, 0.0, gamma];
        persons.iter_mut().for_each(|p| p.iter_mut().for_each(|f| f.iter_mut().for_each(|q| *q = add(*q, shift))));
        plane.centroid = add(plane.centroid, shift);
        // GPR: everything about b1 through the plane's centroid.
        let phi = if sw.ground_plane_rotation { pick(rng, &cfg.gpr_choices) } else { 0.0 };
        let tilt = rotation(plane.b1, phi);
        persons.iter_mut().for_each(|p| p.iter_mut().for_each(|f| f.iter_mut().for_each(|q| *q = rotate_about(&tilt, plane.centroid, *q))));
        plane.b2 = apply(&tilt, plane.b2);
        plane.n = apply(&tilt, plane.n);

        // The scene before PT must already be valid: PT only moves within the valid set.
        if !persons.iter().all(|p| is_valid(p, &cam, image, [cfg.min_depth, cfg.max_depth])) {
            return None;
        }
        // PT: along b1, then b2, each clipped to its exact feasible interval (0 is inside it).
        for (p, rec) in persons.iter_mut().zip(people.iter_mut()) {
            if !sw.person_translation {
                break;
            }
            for (dir, value) in [(plane.b1, &mut rec.alpha), (plane.b2, &mut rec.beta)] {
                let (lo, hi) = feasible_interval(p, dir, &cam, image, [cfg.min_depth, cfg.max_depth])?;
                // Stay a hair inside the boundary so rounding cannot push a root out.
                let margin = 1e-3 * (hi - lo).min(1.0);
                let a = (cfg.pt_std * rng.normal() as f32).clamp(lo + margin, hi - margin);
                let a = if lo + margin > hi - margin { 0.0 } else { a };
                *value = a;
                let step = scale(dir, a);
                p.iter_mut().for_each(|f| f.iter_mut().for_each(|q| *q = add(*q, step)));
            }
        }
        if !persons.iter().all(|p| is_valid(p, &cam, image, [cfg.min_depth, cfg.max_depth])) {
            return None;
        }
        debug_assert!(dot(plane.n, plane.b1).abs() < 1e-4);
        Some(Scene { image, intrinsics: cam, persons, people, camera_height, gamma, phi, plane })
    }
}
