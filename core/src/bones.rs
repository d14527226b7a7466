//! The bone fit: each lifted person redrawn with the bone lengths its own 2D shows.
//!
//! Why: the lifter draws the proportions of the three motion-capture rigs it learnt from,
//! whatever the person. A real person's proportions differ, and so do a 2D detector's joints
//! (its hips 1.7 times as far apart as the rigs', its shoulders higher: [`DETECTOR_TO_RIG`]).
//! On the real multi-view trials the model's PA-MPJPE falls from 100.5 to 83.0 mm when its
//! bones are given the reference's lengths, and to 89.6 with this fit (docs/collapse.md,
//! "Eighth session"). On 2D drawn on the rigs' own joints (the synthetic protocols) the lifter
//! knows the lengths better than the fit reads them, so the runtime applies it to a detector's
//! input only (`potr3d_runtime::BoneFitUse`).
//!
//! How: a bone of length L whose midpoint is at depth Z spans at most L f / Z pixels, and spans
//! that when it lies in the image plane. So over the frames of a clip, a high percentile of
//! `|2D bone| Z / f` (Z the lifted depth) is a lower bound that reads L whenever the bone
//! passes near the image plane. A bone that stays foreshortened the whole clip (a still person,
//! a thigh pointing at the camera) would read too short, so no bone is made shorter than a
//! fraction of the lifted length ([`BoneFit::floor`]). Every bone keeps its lifted direction;
//! the root stays where the lifter put it, and the skeleton is redrawn from the root outwards.
//!
//! The lengths are read from the 2D as the detector placed it: where the reader moved a
//! detector's hips and shoulders to the rigs' joints for the network, the move is undone here
//! first ([`DetectorDefinitions::undo`]), so the output's joints are the detector's joints.

use crate::batch::InputBatch;
use crate::skeleton::{DetectorDefinitions, Keypoint2, BODY15};

#[cfg(doc)]
use crate::skeleton::DETECTOR_TO_RIG;

/// How the bone fit reads lengths from the 2D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneFit {
    /// The percentile (0 to 1) of a bone's `|2D| Z / f` over the clip's frames taken as its
    /// length.
    pub percentile: f32,
    /// No bone is made shorter than this fraction of its lifted length (median over the clip).
    pub floor: f32,
    /// A bone seen with both ends valid in fewer frames than this keeps its lifted length.
    pub min_frames: usize,
}

/// The fit `potr3d lift` applies to a detector's input (and `potr3d eval --bone-fit`). Set on
/// the real multi-view trials' whole-track estimates (docs/collapse.md, "Eighth session"): the
/// floor is what keeps a still person's foreshortened bones.
pub const BONE_FIT: BoneFit = BoneFit { percentile: 0.9, floor: 0.85, min_frames: 5 };

impl Default for BoneFit {
    fn default() -> Self {
        BONE_FIT
    }
}

/// `v`'s percentile `p` (0 to 1), linearly interpolated between order statistics (numpy's
/// default); `None` for no values.
fn percentile(v: &mut [f32], p: f32) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let pos = p.clamp(0.0, 1.0) * (v.len() - 1) as f32;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f32))
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: [f32; 3]) -> f32 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// One person's track over a clip: `poses[t]` the lifted joints (camera coordinates, metres),
/// `keypoints[t]` its 2D (pixels; `score` against `threshold` says which are seen).
pub struct PersonTrack<'a> {
    pub poses: &'a [Vec<[f32; 3]>],
    pub keypoints: &'a [Vec<Keypoint2>],
    pub threshold: f32,
    /// fx, fy in pixels.
    pub focal: [f32; 2],
}

/// Each joint's bone (to its parent in `parents`) length as the track's 2D shows it, under
/// `fit`; `None` for the root and for a bone the fit leaves as lifted.
pub fn lengths_from_2d(track: &PersonTrack, parents: &[i32], fit: &BoneFit) -> Vec<Option<f32>> {
    let [fx, fy] = track.focal;
    (0..parents.len())
        .map(|j| {
            let p = usize::try_from(parents[j]).ok()?;
            let mut seen = vec![];
            let mut lifted = vec![];
            for (pose, kp) in track.poses.iter().zip(track.keypoints) {
                let l3 = norm(sub(pose[j], pose[p]));
                if l3.is_finite() && l3 > 0.0 {
                    lifted.push(l3);
                }
                let z = 0.5 * (pose[j][2] + pose[p][2]);
                if kp[j].score >= track.threshold && kp[p].score >= track.threshold && z > 0.0 {
                    let (dx, dy) = ((kp[j].x - kp[p].x) / fx, (kp[j].y - kp[p].y) / fy);
                    seen.push((dx * dx + dy * dy).sqrt() * z);
                }
            }
            if seen.len() < fit.min_frames {
                return None;
            }
            let from_2d = percentile(&mut seen, fit.percentile)?;
            let lifted = percentile(&mut lifted, 0.5)?;
            Some(from_2d.max(fit.floor * lifted))
        })
        .collect()
}

/// `pose` redrawn from the root outwards with each bone of `lengths` (by child joint; `None`:
/// as it is) at that length in its own direction. `parents` must list parents before children.
pub fn redraw(pose: &[[f32; 3]], parents: &[i32], lengths: &[Option<f32>]) -> Vec<[f32; 3]> {
    let mut out = pose.to_vec();
    for j in 0..pose.len() {
        let Ok(p) = usize::try_from(parents[j]) else { continue };
        debug_assert!(p < j, "parents before children");
        let bone = sub(pose[j], pose[p]);
        let l = norm(bone);
        let scale = match lengths[j] {
            Some(target) if l > 1e-9 => target / l,
            _ => 1.0,
        };
        out[j] = [out[p][0] + bone[0] * scale, out[p][1] + bone[1] * scale, out[p][2] + bone[2] * scale];
    }
    out
}

/// The bone fit applied to an engine's output `joints` (`[B, T, N, K, 3]`, camera coordinates)
/// for `batch`, its input: every person slot of every batch item is fitted on its own 2D over
/// the batch's T frames. `definitions` is the map the reader applied to the 2D (undone before
/// the lengths are read; [`DetectorDefinitions::IDENTITY`] for none). Needs body15 (`K = 15`);
/// other joint sets are left as they are.
pub fn fit_batch(fit: &BoneFit, batch: &InputBatch, joints: &mut [f32], threshold: f32, definitions: DetectorDefinitions) {
    let (t, n, k) = (batch.t, batch.n, batch.k);
    if k != BODY15.len() || joints.len() != batch.b * t * n * k * 3 {
        return;
    }
    let parents = BODY15.parents;
    for b in 0..batch.b {
        let focal = [batch.intrinsics[b * 4], batch.intrinsics[b * 4 + 1]];
        for slot in 0..n {
            let at = |tt: usize| ((b * t + tt) * n + slot) * k;
            let poses: Vec<Vec<[f32; 3]>> =
                (0..t).map(|tt| (0..k).map(|j| std::array::from_fn(|c| joints[(at(tt) + j) * 3 + c])).collect()).collect();
            let keypoints: Vec<Vec<Keypoint2>> = (0..t)
                .map(|tt| {
                    let mut kp: Vec<Keypoint2> = (0..k)
                        .map(|j| {
                            let i = at(tt) + j;
                            Keypoint2 { x: batch.keypoints[i * 2], y: batch.keypoints[i * 2 + 1], score: batch.confidence[i] }
                        })
                        .collect();
                    definitions.undo(&mut kp, threshold);
                    kp
                })
                .collect();
            let track = PersonTrack { poses: &poses, keypoints: &keypoints, threshold, focal };
            let lengths = lengths_from_2d(&track, parents, fit);
            for (tt, pose) in poses.iter().enumerate() {
                // Frames where the slot is empty (no keypoint seen) are left to the caller, who
                // drops them; redrawing them changes nothing that is read.
                for (j, p) in redraw(pose, parents, &lengths).iter().enumerate() {
                    joints[(at(tt) + j) * 3..(at(tt) + j) * 3 + 3].copy_from_slice(p);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::DETECTOR_TO_RIG;

    /// A straight 3D chain pelvis -> r_hip -> ... on body15's tree, every bone `len` long along
    /// `dir` from a root at `root`.
    fn posed(root: [f32; 3], dirs: &[[f32; 3]], lens: &[f32]) -> Vec<[f32; 3]> {
        let parents = BODY15.parents;
        let mut out = vec![root; parents.len()];
        for j in 1..parents.len() {
            let p = parents[j] as usize;
            let d = dirs[j];
            let n = norm(d);
            out[j] = [out[p][0] + d[0] / n * lens[j], out[p][1] + d[1] / n * lens[j], out[p][2] + d[2] / n * lens[j]];
        }
        out
    }

    fn project(pose: &[[f32; 3]], f: f32) -> Vec<Keypoint2> {
        pose.iter().map(|p| Keypoint2 { x: p[0] / p[2] * f + 500.0, y: p[1] / p[2] * f + 500.0, score: 0.9 }).collect()
    }

    /// Bone directions: in the image plane in even frames, turned towards the camera by
    /// `tilt` radians in odd frames.
    fn dirs(frame: usize, tilt: f32) -> Vec<[f32; 3]> {
        let (c, s) = if frame % 2 == 0 { (1.0, 0.0) } else { (tilt.cos(), tilt.sin()) };
        (0..15)
            .map(|j| {
                let a = j as f32 * 0.4;
                [a.cos() * c, a.sin() * c, s]
            })
            .collect()
    }

    #[test]
    fn lengths_come_from_the_2d_where_the_bones_pass_the_image_plane() {
        // Truth: bones of 0.2 to 0.48 m; the lifter drew every bone 0.3 m in the same directions.
        let truth: Vec<f32> = (0..15).map(|j| 0.2 + 0.02 * j as f32).collect();
        let f = 1000.0;
        let frames = 10;
        let real: Vec<Vec<[f32; 3]>> = (0..frames).map(|t| posed([0.1, 0.0, 5.0], &dirs(t, 1.0), &truth)).collect();
        let lifted: Vec<Vec<[f32; 3]>> = (0..frames).map(|t| posed([0.1, 0.0, 5.0], &dirs(t, 1.0), &[0.3; 15])).collect();
        let kp: Vec<Vec<Keypoint2>> = real.iter().map(|p| project(p, f)).collect();
        let fit = BoneFit { floor: 0.0, ..BONE_FIT };
        let track = PersonTrack { poses: &lifted, keypoints: &kp, threshold: 0.3, focal: [f, f] };
        let lengths = lengths_from_2d(&track, BODY15.parents, &fit);
        assert_eq!(lengths[0], None, "the root has no bone");
        for j in 1..15 {
            let l = lengths[j].unwrap();
            // Perspective: the 2D extent at the midpoint's depth is within 2 % of the length.
            assert!((l - truth[j]).abs() < 0.02 * truth[j], "joint {j}: {l} against {}", truth[j]);
        }
        // Redrawn, the lifted pose takes those lengths and keeps its root and directions.
        let out = redraw(&lifted[0], BODY15.parents, &lengths);
        assert_eq!(out[0], lifted[0][0]);
        for j in 1..15 {
            let p = BODY15.parents[j] as usize;
            let (a, b) = (sub(out[j], out[p]), sub(lifted[0][j], lifted[0][p]));
            assert!((norm(a) - lengths[j].unwrap()).abs() < 1e-5);
            let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / norm(a) / norm(b);
            assert!(cos > 0.99999, "joint {j} turned");
        }
        // Negative control: a clip whose bones never leave their foreshortened direction reads
        // too short, and the floor is what stops it.
        let tilted: Vec<Vec<Keypoint2>> = (0..frames).map(|_| project(&posed([0.1, 0.0, 5.0], &dirs(1, 1.0), &truth), f)).collect();
        let track = PersonTrack { keypoints: &tilted, ..track };
        let short = lengths_from_2d(&track, BODY15.parents, &fit);
        assert!(short[5].unwrap() < 0.6 * truth[5], "foreshortened: {:?}", short[5]);
        let floored = lengths_from_2d(&track, BODY15.parents, &BONE_FIT);
        assert!((floored[5].unwrap() - BONE_FIT.floor * 0.3).abs() < 1e-4, "{:?}", floored[5]);
    }

    #[test]
    fn a_bone_seen_in_too_few_frames_keeps_its_lifted_length() {
        let lifted: Vec<Vec<[f32; 3]>> = (0..10).map(|t| posed([0.0, 0.0, 4.0], &dirs(t, 0.5), &[0.3; 15])).collect();
        let mut kp: Vec<Vec<Keypoint2>> = lifted.iter().map(|p| project(p, 800.0)).collect();
        for (t, frame) in kp.iter_mut().enumerate() {
            if t >= BONE_FIT.min_frames - 1 {
                frame[3].score = 0.1; // r_ankle below the threshold from here on
            }
        }
        let track = PersonTrack { poses: &lifted, keypoints: &kp, threshold: 0.3, focal: [800.0, 800.0] };
        let l = lengths_from_2d(&track, BODY15.parents, &BONE_FIT);
        assert_eq!(l[3], None);
        assert!(l[2].is_some());
        let out = redraw(&lifted[0], BODY15.parents, &l);
        let shin = norm(sub(out[3], out[2]));
        assert!((shin - 0.3).abs() < 1e-5, "{shin}");
    }

    #[test]
    fn the_fit_reads_the_detectors_own_hips_where_the_reader_moved_them() {
        // A batch of one still person whose 2D hips were moved in by the reader's map: fitted
        // with that map undone, the 3D hips come out as far apart as the detector put them.
        let f = 1000.0;
        // Hips (and shoulders) either side of their midpoint, as a body's are.
        let mut d = dirs(0, 0.0);
        d[4] = d[1].map(|c| -c);
        d[12] = d[9].map(|c| -c);
        let lifted = posed([0.0, 0.0, 4.0], &d, &[0.3; 15]);
        let detector = project(&lifted, f);
        // The reader's map, as coco17_to_body15 applies it (hips only: shoulders fixed here).
        let mut moved = detector.clone();
        let hx = 0.5 * (detector[1].x + detector[4].x);
        let hy = 0.5 * (detector[1].y + detector[4].y);
        for j in [1, 4] {
            moved[j].x = hx + DETECTOR_TO_RIG.hip_scale * (detector[j].x - hx);
            moved[j].y = hy + DETECTOR_TO_RIG.hip_scale * (detector[j].y - hy);
        }
        moved[0] = Keypoint2 { x: hx, y: hy, score: 0.9 };
        let (sx, sy) = (0.5 * (detector[9].x + detector[12].x), 0.5 * (detector[9].y + detector[12].y));
        moved[7] = Keypoint2 { x: sx, y: sy, score: 0.9 };
        let t = 6;
        let batch = InputBatch {
            b: 1,
            t,
            n: 1,
            k: 15,
            keypoints: (0..t).flat_map(|_| moved.iter().flat_map(|k| [k.x, k.y])).collect(),
            confidence: vec![0.9; t * 15],
            intrinsics: vec![f, f, 500.0, 500.0],
            image_size: vec![1000.0, 1000.0],
        };
        // The lifter drew hips 0.1 m from the pelvis where the detector's are 0.3 m.
        let mut drawn = lifted.clone();
        for j in [1, 4] {
            drawn[j] = [lifted[0][0] + (lifted[j][0] - lifted[0][0]) / 3.0, lifted[0][1] + (lifted[j][1] - lifted[0][1]) / 3.0, 4.0];
        }
        let joints: Vec<f32> = (0..t).flat_map(|_| drawn.iter().flatten().copied()).collect();
        let hip = |j: &[f32]| ((j[3] - j[0]).powi(2) + (j[4] - j[1]).powi(2) + (j[5] - j[2]).powi(2)).sqrt();
        let fit = BoneFit { floor: 0.0, ..BONE_FIT };
        let mut undone = joints.clone();
        fit_batch(&fit, &batch, &mut undone, 0.3, DETECTOR_TO_RIG);
        assert!((hip(&undone) - 0.3).abs() < 0.01, "hip {}", hip(&undone));
        // Negative control: fitted on the moved 2D as it is, the hips come out the map's width.
        let mut kept = joints;
        fit_batch(&fit, &batch, &mut kept, 0.3, DetectorDefinitions::IDENTITY);
        assert!((hip(&kept) - 0.3 * DETECTOR_TO_RIG.hip_scale).abs() < 0.01, "hip {}", hip(&kept));
    }

    #[test]
    fn percentile_interpolates_like_numpy() {
        assert_eq!(percentile(&mut [3.0, 1.0, 2.0, 4.0], 0.5), Some(2.5));
        assert_eq!(percentile(&mut [5.0], 0.9), Some(5.0));
        assert!((percentile(&mut [0.0, 10.0], 0.9).unwrap() - 9.0).abs() < 1e-6);
        assert_eq!(percentile(&mut [], 0.9), None);
    }
}
