//! The bone fit: each lifted person redrawn with the bone lengths its own 2D shows.
//!
//! Why: the lifter draws the proportions of the three motion-capture rigs it learnt from,
//! whatever the person. A real person's proportions differ, and so do a 2D detector's joints
//! (its hips 1.7 times as far apart as the rigs', its shoulders higher: [`DETECTOR_TO_RIG`]).
//! On the real multi-view trials the model's PA-MPJPE falls from 100.5 to 83.0 mm when its
//! bones are given the reference's lengths (docs/collapse.md, "Eighth session"). On 2D drawn on
//! the rigs' own joints (the synthetic protocols) the lifter knows the lengths better than the
//! fit reads them, so the runtime applies it to a detector's input only
//! (`potr3d_runtime::BoneFitUse`).
//!
//! How: a bone of length L whose midpoint is at depth Z spans at most L f / Z pixels, and spans
//! that when it lies in the image plane. So over the frames seen of a person, a high percentile
//! of the bone's extent `|2D bone| Z / f` (Z the lifted depth) is a lower bound that reads L
//! whenever the bone passed near the image plane. A bone that stays foreshortened (a still
//! person, a thigh pointing at the camera) would read too short, so no bone is made shorter
//! than a fraction of the lifted length ([`BoneFit::floor`]). Every bone keeps its lifted
//! direction; the root stays where the lifter put it, and the skeleton is redrawn from the
//! root outwards.
//!
//! What is "seen so far": a video is lifted clip by clip, in order ([`BoneEvidence`]). Each
//! clip's persons are fitted on the extents of their frames up to the clip's end (at most the
//! last [`EVIDENCE_FRAMES`]), so a person's lengths settle as the video shows more of it, the
//! streamed and the whole-file lift agree bit for bit, and the memory stays bounded.
//!
//! The extents are read from the 2D as the detector placed it: where the reader moved a
//! detector's hips and shoulders to the rigs' joints for the network, the move is undone here
//! first ([`DetectorDefinitions::undo`]), so the output's joints are the detector's joints.

use crate::batch::InputBatch;
use crate::skeleton::{DetectorDefinitions, Keypoint2, BODY15};
use std::collections::VecDeque;

#[cfg(doc)]
use crate::skeleton::DETECTOR_TO_RIG;

/// How the bone fit reads lengths from the 2D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneFit {
    /// The percentile (0 to 1) of a bone's extent over the frames seen taken as its length.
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

/// The most frames of one person the evidence keeps (30 s at 30 fps): older ones are dropped.
pub const EVIDENCE_FRAMES: usize = 900;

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

/// One frame's extent of each bone (by child joint, `parents` its tree): `|2D bone| Z / f`, Z
/// the lifted depth of the bone's midpoint, `focal` fx and fy in pixels; NaN for the root, and
/// where an end is below `threshold` or behind the camera.
pub fn extents(pose: &[[f32; 3]], keypoints: &[Keypoint2], parents: &[i32], threshold: f32, focal: [f32; 2]) -> Vec<f32> {
    (0..parents.len())
        .map(|j| {
            let Ok(p) = usize::try_from(parents[j]) else { return f32::NAN };
            let z = 0.5 * (pose[j][2] + pose[p][2]);
            if keypoints[j].score < threshold || keypoints[p].score < threshold || !(z > 0.0) {
                return f32::NAN;
            }
            let (dx, dy) = ((keypoints[j].x - keypoints[p].x) / focal[0], (keypoints[j].y - keypoints[p].y) / focal[1]);
            (dx * dx + dy * dy).sqrt() * z
        })
        .collect()
}

/// Each bone's length under `fit` from the extents of the frames seen (`evidence`, each
/// [`extents`]' output), floored against the lifted poses being redrawn; `None` for the root
/// and for a bone the fit leaves as lifted.
pub fn lengths<'a>(
    evidence: impl Iterator<Item = &'a [f32]> + Clone,
    lifted: &[Vec<[f32; 3]>],
    parents: &[i32],
    fit: &BoneFit,
) -> Vec<Option<f32>> {
    (0..parents.len())
        .map(|j| {
            let p = usize::try_from(parents[j]).ok()?;
            let mut seen: Vec<f32> = evidence.clone().map(|e| e[j]).filter(|v| v.is_finite()).collect();
            if seen.len() < fit.min_frames {
                return None;
            }
            let mut drawn: Vec<f32> = lifted.iter().map(|pose| norm(sub(pose[j], pose[p]))).filter(|l| l.is_finite() && *l > 0.0).collect();
            let from_2d = percentile(&mut seen, fit.percentile)?;
            Some(from_2d.max(fit.floor * percentile(&mut drawn, 0.5)?))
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

/// What a video has shown so far of each person's bones: per person id, the extents of its
/// frames (the last [`EVIDENCE_FRAMES`]), in frame order.
#[derive(Debug, Clone, Default)]
pub struct BoneEvidence {
    /// (id, timeline index of its last frame added, extents of its frames).
    people: Vec<(i64, usize, VecDeque<Vec<f32>>)>,
}

impl BoneEvidence {
    /// Fits the output `joints` (`[1, T, N, K, 3]`, camera coordinates) of one clip whose input
    /// is `batch` (B = 1, body15), whose slots hold persons `ids`, and whose first frame is the
    /// video's timeline index `start`. Clips must come in timeline order. Each person's frames
    /// after the last one added join its evidence (a person is in a frame where a keypoint
    /// reaches `threshold`), then its frames in the clip are redrawn with the lengths of all its
    /// evidence. `definitions` is the map the reader applied to the 2D, undone before the
    /// extents are read.
    #[allow(clippy::too_many_arguments)]
    pub fn fit_clip(
        &mut self,
        fit: &BoneFit,
        batch: &InputBatch,
        ids: &[i64],
        start: usize,
        joints: &mut [f32],
        threshold: f32,
        definitions: DetectorDefinitions,
    ) {
        let (t, n, k) = (batch.t, batch.n, batch.k);
        if batch.b != 1 || k != BODY15.len() || ids.len() != n || joints.len() != t * n * k * 3 {
            return;
        }
        let parents = BODY15.parents;
        let focal = [batch.intrinsics[0], batch.intrinsics[1]];
        // People not seen for longer than the evidence holds are forgotten.
        self.people.retain(|e| e.1 + EVIDENCE_FRAMES >= start);
        for (slot, &id) in ids.iter().enumerate() {
            let at = |tt: usize| (tt * n + slot) * k;
            let present: Vec<usize> = (0..t).filter(|&tt| batch.confidence[at(tt)..at(tt) + k].iter().any(|&c| c >= threshold)).collect();
            let poses: Vec<Vec<[f32; 3]>> =
                present.iter().map(|&tt| (0..k).map(|j| std::array::from_fn(|c| joints[(at(tt) + j) * 3 + c])).collect()).collect();
            let e = match self.people.iter().position(|e| e.0 == id) {
                Some(i) => &mut self.people[i],
                None => {
                    self.people.push((id, 0, VecDeque::new()));
                    self.people.last_mut().expect("just pushed")
                }
            };
            for (&tt, pose) in present.iter().zip(&poses) {
                if !e.2.is_empty() && start + tt <= e.1 {
                    continue; // an overlap frame an earlier clip added
                }
                let mut kp: Vec<Keypoint2> = (0..k)
                    .map(|j| {
                        let i = at(tt) + j;
                        Keypoint2 { x: batch.keypoints[i * 2], y: batch.keypoints[i * 2 + 1], score: batch.confidence[i] }
                    })
                    .collect();
                definitions.undo(&mut kp, threshold);
                e.2.push_back(extents(pose, &kp, parents, threshold, focal));
                e.1 = start + tt;
                if e.2.len() > EVIDENCE_FRAMES {
                    e.2.pop_front();
                }
            }
            if poses.is_empty() {
                continue;
            }
            let lengths = lengths(e.2.iter().map(|v| v.as_slice()), &poses, parents, fit);
            for (&tt, pose) in present.iter().zip(&poses) {
                for (j, p) in redraw(pose, parents, &lengths).iter().enumerate() {
                    joints[(at(tt) + j) * 3..(at(tt) + j) * 3 + 3].copy_from_slice(p);
                }
            }
        }
    }
}

/// The bone fit applied to an engine's output `joints` (`[B, T, N, K, 3]`) for `batch`, each
/// batch item a clip of its own (fresh evidence): what `potr3d eval --bone-fit` scores.
pub fn fit_batch(fit: &BoneFit, batch: &InputBatch, joints: &mut [f32], threshold: f32, definitions: DetectorDefinitions) {
    let (t, n, k) = (batch.t, batch.n, batch.k);
    let (per_kp, per_conf, per_out) = (t * n * k * 2, t * n * k, t * n * k * 3);
    if joints.len() != batch.b * per_out {
        return;
    }
    let ids: Vec<i64> = (0..n as i64).collect();
    for b in 0..batch.b {
        let item = InputBatch {
            b: 1,
            keypoints: batch.keypoints[b * per_kp..(b + 1) * per_kp].to_vec(),
            confidence: batch.confidence[b * per_conf..(b + 1) * per_conf].to_vec(),
            intrinsics: batch.intrinsics[b * 4..b * 4 + 4].to_vec(),
            image_size: batch.image_size[b * 2..b * 2 + 2].to_vec(),
            ..*batch
        };
        BoneEvidence::default().fit_clip(fit, &item, &ids, 0, &mut joints[b * per_out..(b + 1) * per_out], threshold, definitions);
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

    /// The lengths of one track whose frames are all its evidence.
    fn track_lengths(lifted: &[Vec<[f32; 3]>], kp: &[Vec<Keypoint2>], f: f32, fit: &BoneFit) -> Vec<Option<f32>> {
        let evidence: Vec<Vec<f32>> = lifted.iter().zip(kp).map(|(p, k)| extents(p, k, BODY15.parents, 0.3, [f, f])).collect();
        lengths(evidence.iter().map(|e| e.as_slice()), lifted, BODY15.parents, fit)
    }

    /// One person's clip as the runtime hands it to [`BoneEvidence::fit_clip`].
    fn clip(kp: &[Vec<Keypoint2>], f: f32) -> InputBatch {
        InputBatch {
            b: 1,
            t: kp.len(),
            n: 1,
            k: 15,
            keypoints: kp.iter().flatten().flat_map(|k| [k.x, k.y]).collect(),
            confidence: kp.iter().flatten().map(|k| k.score).collect(),
            intrinsics: vec![f, f, 500.0, 500.0],
            image_size: vec![1000.0, 1000.0],
        }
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
        let lengths = track_lengths(&lifted, &kp, f, &fit);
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
        let short = track_lengths(&lifted, &tilted, f, &fit);
        assert!(short[5].unwrap() < 0.6 * truth[5], "foreshortened: {:?}", short[5]);
        let floored = track_lengths(&lifted, &tilted, f, &BONE_FIT);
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
        let l = track_lengths(&lifted, &kp, 800.0, &BONE_FIT);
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
    fn a_persons_lengths_carry_over_from_the_clips_before() {
        // Clip 1 shows the bones in the image plane, clip 2 (a still, foreshortened person) does
        // not: fitted after clip 1, clip 2 keeps clip 1's lengths.
        let f = 1000.0;
        let truth = [0.4; 15];
        let lifted = |t: usize| posed([0.0, 0.0, 5.0], &dirs(t, 1.2), &[0.3; 15]);
        let first: Vec<Vec<Keypoint2>> = (0..9).map(|t| project(&posed([0.0, 0.0, 5.0], &dirs(t, 1.2), &truth), f)).collect();
        let second: Vec<Vec<Keypoint2>> = (0..9).map(|_| project(&posed([0.0, 0.0, 5.0], &dirs(1, 1.2), &truth), f)).collect();
        let joints = |frames: usize| -> Vec<f32> { (0..frames).flat_map(|_| lifted(1).into_iter().flatten()).collect() };
        let shin = |j: &[f32]| ((j[9] - j[6]).powi(2) + (j[10] - j[7]).powi(2) + (j[11] - j[8]).powi(2)).sqrt();
        let fit = BoneFit { floor: 0.0, ..BONE_FIT };
        let mut evidence = BoneEvidence::default();
        let mut out1: Vec<f32> = (0..9).flat_map(|t| lifted(t).into_iter().flatten()).collect();
        evidence.fit_clip(&fit, &clip(&first, f), &[7], 0, &mut out1, 0.3, DetectorDefinitions::IDENTITY);
        let mut out2 = joints(9);
        // Overlapping clip 1 by 3 frames, as the runtime's clips do.
        evidence.fit_clip(&fit, &clip(&second, f), &[7], 6, &mut out2, 0.3, DetectorDefinitions::IDENTITY);
        assert!((shin(&out2) - 0.4).abs() < 0.01, "carried over: {}", shin(&out2));
        // Negative control: clip 2 on fresh evidence reads its foreshortened 2D.
        let mut alone = joints(9);
        BoneEvidence::default().fit_clip(&fit, &clip(&second, f), &[7], 6, &mut alone, 0.3, DetectorDefinitions::IDENTITY);
        assert!(shin(&alone) < 0.6 * 0.4, "alone: {}", shin(&alone));
        // Another person's evidence is its own.
        let mut other = joints(9);
        evidence.fit_clip(&fit, &clip(&second, f), &[8], 6, &mut other, 0.3, DetectorDefinitions::IDENTITY);
        assert!((shin(&other) - shin(&alone)).abs() < 1e-6);
        // A person unseen for longer than the evidence holds is forgotten.
        let mut late = joints(9);
        evidence.fit_clip(&fit, &clip(&second, f), &[7], 6 + EVIDENCE_FRAMES + 9, &mut late, 0.3, DetectorDefinitions::IDENTITY);
        assert!((shin(&late) - shin(&alone)).abs() < 1e-6, "late: {}", shin(&late));
    }

    #[test]
    fn percentile_interpolates_like_numpy() {
        assert_eq!(percentile(&mut [3.0, 1.0, 2.0, 4.0], 0.5), Some(2.5));
        assert_eq!(percentile(&mut [5.0], 0.9), Some(5.0));
        assert!((percentile(&mut [0.0, 10.0], 0.9).unwrap() - 9.0).abs() < 1e-6);
        assert_eq!(percentile(&mut [], 0.9), None);
    }
}
