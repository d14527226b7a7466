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
//! What is "seen": a video is lifted clip by clip, in order ([`BoneEvidence`]). Each clip adds
//! its persons' extents ([`BoneEvidence::observe`]); a clip is fitted ([`BoneEvidence::plan`])
//! on what is held of its persons when the runtime releases it, the frames up to its end plus
//! the runtime's look-ahead (at most the last [`EVIDENCE_FRAMES`]). So a person's lengths settle
//! as the video shows more of it, the streamed and the whole-file lift agree bit for bit, and
//! the memory stays bounded.
//!
//! Two passes ([`ClipFit`]): the network reads 2D on the rigs' proportions best, since it was
//! trained on them. So the runtime's default runs each clip twice: the first pass's depths give
//! the person's lengths, the second reads the person's 2D with each bone scaled to the lifter's
//! proportions ([`ClipFit::rescale_input`], the 2D size kept), and its pose is redrawn with the
//! person's lengths ([`ClipFit::redraw_output`]).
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
    /// A bone seen with both ends valid in fewer frames than this (with its twin, where they
    /// are read together) keeps its lifted length.
    pub min_frames: usize,
    /// A left bone and its right twin read as one: their extents pooled, one length for both
    /// (a bone that stays foreshortened, the leg a still person stands on, takes its twin's).
    pub symmetric: bool,
}

/// The fit `potr3d lift` applies to a detector's input (and `potr3d eval --bone-fit`). Set on
/// the real multi-view trials' whole-track estimates (docs/collapse.md, "Eighth session"): the
/// floor is what keeps a still person's foreshortened bones; the twins read together since the
/// ninth session.
pub const BONE_FIT: BoneFit = BoneFit { percentile: 0.9, floor: 0.85, min_frames: 5, symmetric: true };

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
/// and for a bone the fit leaves as lifted. With [`BoneFit::symmetric`], each of
/// `mirror_pairs` (by child joint) is read as one bone.
pub fn lengths<'a>(
    evidence: impl Iterator<Item = &'a [f32]> + Clone,
    lifted: &[Vec<[f32; 3]>],
    parents: &[i32],
    mirror_pairs: &[(usize, usize)],
    fit: &BoneFit,
) -> Vec<Option<f32>> {
    (0..parents.len())
        .map(|j| {
            usize::try_from(parents[j]).ok()?;
            // The bones read together: this one, and with `symmetric` its mirror twin.
            let twin = mirror_pairs.iter().find_map(|&(a, b)| (a == j).then_some(b).or((b == j).then_some(a)));
            let bones: Vec<usize> = std::iter::once(j).chain(twin.filter(|_| fit.symmetric)).collect();
            let mut seen: Vec<f32> = bones.iter().flat_map(|&b| evidence.clone().map(move |e| e[b])).filter(|v| v.is_finite()).collect();
            if seen.len() < fit.min_frames {
                return None;
            }
            let from_2d = percentile(&mut seen, fit.percentile)?;
            Some(from_2d.max(fit.floor * drawn_median(lifted, parents, &bones)?))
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
/// frames (the last [`EVIDENCE_FRAMES`]), in frame order, each frame's both on the detector's
/// own joints and on the 2D as the network reads it (the reader's map applied).
#[derive(Debug, Clone, Default)]
pub struct BoneEvidence {
    /// (id, timeline index of its last frame added, per frame: K detector extents then K read).
    people: Vec<(i64, usize, VecDeque<Vec<f32>>)>,
}

/// One clip's bone fit, planned from the evidence held when it was made
/// ([`BoneEvidence::plan`]): per person slot, the lengths its output is redrawn with
/// ([`ClipFit::redraw_output`]) and the factors that give its 2D the lifter's proportions for a
/// second pass through the network ([`ClipFit::rescale_input`]).
#[derive(Debug, Clone)]
pub struct ClipFit {
    slots: Vec<SlotFit>,
}

/// One person slot's part of a [`ClipFit`].
#[derive(Debug, Clone)]
struct SlotFit {
    /// The lengths the output is redrawn with (the detector's joints); `None`: as lifted.
    lengths: Vec<Option<f32>>,
    /// Each bone's (by child joint) factor in the 2D a second pass reads: the lifter's own
    /// length over the one the 2D shows, divided by their geometric mean so that the person's
    /// 2D size, the depth cue, stays.
    input_scale: Vec<f32>,
}

/// The geometric mean of the finite, positive `v`; 1 for none.
fn geometric_mean(v: impl Iterator<Item = f32>) -> f32 {
    let (sum, n) = v.filter(|x| x.is_finite() && *x > 0.0).fold((0.0f64, 0usize), |(s, n), x| (s + (x as f64).ln(), n + 1));
    if n == 0 {
        1.0
    } else {
        (sum / n as f64).exp() as f32
    }
}

/// The median length, over the poses `lifted` and the bones (by child joint) `bones` pooled,
/// that the lifter drew; `None` for the root or no bone drawn.
fn drawn_median(lifted: &[Vec<[f32; 3]>], parents: &[i32], bones: &[usize]) -> Option<f32> {
    let mut drawn = Vec::with_capacity(lifted.len() * bones.len());
    for &b in bones {
        let p = usize::try_from(parents[b]).ok()?;
        drawn.extend(lifted.iter().map(|pose| norm(sub(pose[b], pose[p]))).filter(|l| l.is_finite() && *l > 0.0));
    }
    percentile(&mut drawn, 0.5)
}

impl BoneEvidence {
    /// Fits the output `joints` (`[1, T, N, K, 3]`, camera coordinates) of one clip whose input
    /// is `batch` (B = 1, body15), whose slots hold persons `ids`, and whose first frame is the
    /// video's timeline index `start`: [`BoneEvidence::observe`], then [`BoneEvidence::fit`].
    /// Clips must come in timeline order.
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
        self.observe(batch, ids, start, joints, threshold, definitions);
        self.fit(fit, batch, ids, joints, threshold);
    }

    /// Redraws each person's frames in one clip's output `joints` with the lengths of all the
    /// evidence held of that person now (which may run past the clip's end: the lift's
    /// look-ahead): [`BoneEvidence::plan`], then [`ClipFit::redraw_output`]. A person with no
    /// evidence keeps its lifted lengths. Arguments as in [`BoneEvidence::fit_clip`].
    pub fn fit(&self, fit: &BoneFit, batch: &InputBatch, ids: &[i64], joints: &mut [f32], threshold: f32) {
        if let Some(plan) = self.plan(fit, batch, ids, joints, threshold) {
            plan.redraw_output(batch, joints, threshold);
        }
    }

    /// Adds what one clip shows of its persons' bones: each person's frames after the last one
    /// added join its evidence (a person is in a frame where a keypoint reaches `threshold`),
    /// their extents read from `batch`'s 2D (with `definitions`, the map the reader applied,
    /// undone) at the depths of the clip's lifted, not yet fitted, `joints`. Arguments as in
    /// [`BoneEvidence::fit_clip`]; clips must come in timeline order.
    pub fn observe(
        &mut self,
        batch: &InputBatch,
        ids: &[i64],
        start: usize,
        joints: &[f32],
        threshold: f32,
        definitions: DetectorDefinitions,
    ) {
        let Some((n, k)) = fits(batch, ids, joints) else { return };
        let focal = [batch.intrinsics[0], batch.intrinsics[1]];
        // People not seen for longer than the evidence holds are forgotten.
        self.people.retain(|e| e.1 + EVIDENCE_FRAMES >= start);
        for (slot, &id) in ids.iter().enumerate() {
            let at = |tt: usize| (tt * n + slot) * k;
            let e = match self.people.iter().position(|e| e.0 == id) {
                Some(i) => &mut self.people[i],
                None => {
                    self.people.push((id, 0, VecDeque::new()));
                    self.people.last_mut().expect("just pushed")
                }
            };
            for tt in present(batch, slot, threshold) {
                if !e.2.is_empty() && start + tt <= e.1 {
                    continue; // an overlap frame an earlier clip added
                }
                let read: Vec<Keypoint2> = (0..k)
                    .map(|j| {
                        let i = at(tt) + j;
                        Keypoint2 { x: batch.keypoints[i * 2], y: batch.keypoints[i * 2 + 1], score: batch.confidence[i] }
                    })
                    .collect();
                let mut detector = read.clone();
                definitions.undo(&mut detector, threshold);
                let pose = pose_at(joints, at(tt), k);
                let mut both = extents(&pose, &detector, BODY15.parents, threshold, focal);
                both.extend(extents(&pose, &read, BODY15.parents, threshold, focal));
                e.2.push_back(both);
                e.1 = start + tt;
                if e.2.len() > EVIDENCE_FRAMES {
                    e.2.pop_front();
                }
            }
        }
    }

    /// Plans the fit of one clip whose lifted output is `joints` from the evidence held of its
    /// persons now; `None` where the fit cannot read the clip (not B = 1 and body15). Arguments
    /// as in [`BoneEvidence::fit_clip`].
    pub fn plan(&self, fit: &BoneFit, batch: &InputBatch, ids: &[i64], joints: &[f32], threshold: f32) -> Option<ClipFit> {
        let (n, k) = fits(batch, ids, joints)?;
        let parents = BODY15.parents;
        let as_lifted = || SlotFit { lengths: vec![None; k], input_scale: vec![1.0; k] };
        let slots = ids
            .iter()
            .enumerate()
            .map(|(slot, &id)| {
                let Some(e) = self.people.iter().find(|e| e.0 == id) else { return as_lifted() };
                let poses: Vec<Vec<[f32; 3]>> =
                    present(batch, slot, threshold).into_iter().map(|tt| pose_at(joints, (tt * n + slot) * k, k)).collect();
                if poses.is_empty() {
                    return as_lifted();
                }
                let lengths = lengths(e.2.iter().map(|v| &v[..k]), &poses, parents, BODY15.mirror_pairs, fit);
                let read = self::lengths(e.2.iter().map(|v| &v[k..]), &poses, parents, BODY15.mirror_pairs, fit);
                let mut input_scale: Vec<f32> = (0..k)
                    .map(|j| match (read[j], drawn_median(&poses, parents, &[j])) {
                        (Some(r), Some(m)) if r > 0.0 => m / r,
                        _ => 1.0,
                    })
                    .collect();
                let g = geometric_mean(input_scale.iter().copied().skip(1));
                input_scale.iter_mut().skip(1).for_each(|s| *s /= g);
                SlotFit { lengths, input_scale }
            })
            .collect();
        Some(ClipFit { slots })
    }
}

impl ClipFit {
    /// The clip's input `batch` with each person's 2D bones scaled by its `input_scale`, from
    /// the root outwards, each frame: what a second pass reads. A joint with an end of its bone
    /// below `threshold` moves with its parent.
    pub fn rescale_input(&self, batch: &mut InputBatch, threshold: f32) {
        let (t, n, k) = (batch.t, batch.n, batch.k);
        let parents = BODY15.parents;
        for (slot, f) in self.slots.iter().enumerate() {
            for tt in 0..t {
                let base = (tt * n + slot) * k;
                let old: Vec<[f32; 2]> = (0..k).map(|j| [batch.keypoints[(base + j) * 2], batch.keypoints[(base + j) * 2 + 1]]).collect();
                let seen = |j: usize| batch.confidence[base + j] >= threshold;
                let mut shift = vec![[0.0f32; 2]; k];
                for j in 0..k {
                    let Ok(p) = usize::try_from(parents[j]) else { continue };
                    shift[j] = shift[p];
                    if seen(j) && seen(p) {
                        for c in 0..2 {
                            shift[j][c] += (old[j][c] - old[p][c]) * (f.input_scale[j] - 1.0);
                        }
                    }
                }
                for j in 0..k {
                    batch.keypoints[(base + j) * 2] += shift[j][0];
                    batch.keypoints[(base + j) * 2 + 1] += shift[j][1];
                }
            }
        }
    }

    /// What a second pass reads: `batch` with its 2D given the lifter's proportions
    /// ([`ClipFit::rescale_input`]).
    pub fn second_pass_input(&self, batch: &InputBatch, threshold: f32) -> InputBatch {
        let mut second = batch.clone();
        self.rescale_input(&mut second, threshold);
        second
    }

    /// The fitted output of a clip whose input is `batch` and whose first pass gave `first`:
    /// the second pass's pose (`second`, if one ran) moved onto the first pass's roots, which
    /// read the person's 2D size as it is (the second pass's proportions move the depth, 11
    /// points on the real child, docs/collapse.md "Ninth session"); then redrawn with the
    /// person's lengths ([`ClipFit::redraw_output`]).
    pub fn fitted(&self, batch: &InputBatch, first: Vec<f32>, second: Option<Vec<f32>>, threshold: f32) -> Vec<f32> {
        let k = batch.k;
        let mut joints = match second {
            Some(mut pose) => {
                for (f, p) in first.chunks_exact(k * 3).zip(pose.chunks_exact_mut(k * 3)) {
                    let shift: [f32; 3] = std::array::from_fn(|c| f[c] - p[c]);
                    p.iter_mut().enumerate().for_each(|(i, v)| *v += shift[i % 3]);
                }
                pose
            }
            None => first,
        };
        self.redraw_output(batch, &mut joints, threshold);
        joints
    }

    /// An output `joints` (`[1, T, N, K, 3]`) for input `batch`: each person's frames (a
    /// keypoint at `threshold` or above) redrawn with its lengths, each bone in its direction.
    pub fn redraw_output(&self, batch: &InputBatch, joints: &mut [f32], threshold: f32) {
        let (n, k) = (batch.n, batch.k);
        for (slot, f) in self.slots.iter().enumerate() {
            for tt in present(batch, slot, threshold) {
                let base = (tt * n + slot) * k;
                for (j, p) in redraw(&pose_at(joints, base, k), BODY15.parents, &f.lengths).iter().enumerate() {
                    joints[(base + j) * 3..(base + j) * 3 + 3].copy_from_slice(p);
                }
            }
        }
    }
}

/// `(N, K)` of a clip the fit can read (B = 1, body15, one id per slot, `joints` of the
/// batch's size); `None` otherwise.
fn fits(batch: &InputBatch, ids: &[i64], joints: &[f32]) -> Option<(usize, usize)> {
    let (t, n, k) = (batch.t, batch.n, batch.k);
    (batch.b == 1 && k == BODY15.len() && ids.len() == n && joints.len() == t * n * k * 3).then_some((n, k))
}

/// The frames of the clip in which the person in `slot` is present (a keypoint reaches
/// `threshold`).
fn present(batch: &InputBatch, slot: usize, threshold: f32) -> Vec<usize> {
    let (n, k) = (batch.n, batch.k);
    (0..batch.t)
        .filter(|&tt| {
            let at = (tt * n + slot) * k;
            batch.confidence[at..at + k].iter().any(|&c| c >= threshold)
        })
        .collect()
}

/// The `k` joints from offset `at` (in joints) of `joints`.
fn pose_at(joints: &[f32], at: usize, k: usize) -> Vec<[f32; 3]> {
    (0..k).map(|j| std::array::from_fn(|c| joints[(at + j) * 3 + c])).collect()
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
        lengths(evidence.iter().map(|e| e.as_slice()), lifted, BODY15.parents, BODY15.mirror_pairs, fit)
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
        // Each bone on its own: the truth here is not left-right symmetric.
        let fit = BoneFit { floor: 0.0, symmetric: false, ..BONE_FIT };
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
    fn a_bone_and_its_twin_read_one_length() {
        // The right shin (joint 3) points at the camera in every frame, the left one (6) turns
        // through the image plane; both are 0.45 m. The lifter drew 0.3 m.
        let f = 1000.0;
        let frames = 10;
        let foreshortened = |t: usize| {
            let mut d = dirs(t, 1.0);
            d[3] = [0.05, 0.05, 1.0];
            d
        };
        let real: Vec<Vec<[f32; 3]>> = (0..frames).map(|t| posed([0.1, 0.0, 5.0], &foreshortened(t), &[0.45; 15])).collect();
        let lifted: Vec<Vec<[f32; 3]>> = (0..frames).map(|t| posed([0.1, 0.0, 5.0], &foreshortened(t), &[0.3; 15])).collect();
        let kp: Vec<Vec<Keypoint2>> = real.iter().map(|p| project(p, f)).collect();
        let fit = BoneFit { floor: 0.0, ..BONE_FIT };
        let l = track_lengths(&lifted, &kp, f, &fit);
        assert!(fit.symmetric, "the default reads twins together");
        for j in [3, 6] {
            assert!((l[j].unwrap() - 0.45).abs() < 0.02 * 0.45, "joint {j}: {:?}", l[j]);
        }
        // Negative control: read on its own, the right shin reads its foreshortened 2D.
        let alone = track_lengths(&lifted, &kp, f, &BoneFit { symmetric: false, ..fit });
        assert!(alone[3].unwrap() < 0.5 * 0.45, "alone: {:?}", alone[3]);
        assert!((alone[6].unwrap() - 0.45).abs() < 0.02 * 0.45);
        // A bone never seen takes its twin's length.
        let mut hidden = kp.clone();
        hidden.iter_mut().for_each(|frame| frame[3].score = 0.1);
        let l = track_lengths(&lifted, &hidden, f, &fit);
        assert!((l[3].unwrap() - 0.45).abs() < 0.02 * 0.45, "{:?}", l[3]);
    }

    #[test]
    fn a_bone_seen_in_too_few_frames_keeps_its_lifted_length() {
        let lifted: Vec<Vec<[f32; 3]>> = (0..10).map(|t| posed([0.0, 0.0, 4.0], &dirs(t, 0.5), &[0.3; 15])).collect();
        let mut kp: Vec<Vec<Keypoint2>> = lifted.iter().map(|p| project(p, 800.0)).collect();
        for (t, frame) in kp.iter_mut().enumerate() {
            if 2 * t >= BONE_FIT.min_frames - 1 {
                // Both ankles (twins, read together: min_frames - 1 frames between them) below
                // the threshold from here on.
                (frame[3].score, frame[6].score) = (0.1, 0.1);
            }
        }
        let l = track_lengths(&lifted, &kp, 800.0, &BONE_FIT);
        assert_eq!((l[3], l[6]), (None, None));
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
    fn a_clip_fitted_after_the_next_one_is_observed_gets_the_lengths_it_shows() {
        // The look-ahead: clip 1 is a still, foreshortened person, clip 2 shows its bones in the
        // image plane. Clip 1 fitted once clip 2 has been observed takes clip 2's lengths.
        let f = 1000.0;
        let truth = [0.4; 15];
        let still: Vec<Vec<Keypoint2>> = (0..9).map(|_| project(&posed([0.0, 0.0, 5.0], &dirs(1, 1.2), &truth), f)).collect();
        let moving: Vec<Vec<Keypoint2>> = (0..9).map(|t| project(&posed([0.0, 0.0, 5.0], &dirs(t, 1.2), &truth), f)).collect();
        let lifted = |t: usize| posed([0.0, 0.0, 5.0], &dirs(t, 1.2), &[0.3; 15]);
        let out_still: Vec<f32> = (0..9).flat_map(|_| lifted(1).into_iter().flatten()).collect();
        let out_moving: Vec<f32> = (0..9).flat_map(|t| lifted(t).into_iter().flatten()).collect();
        let shin = |j: &[f32]| ((j[9] - j[6]).powi(2) + (j[10] - j[7]).powi(2) + (j[11] - j[8]).powi(2)).sqrt();
        let fit = BoneFit { floor: 0.0, ..BONE_FIT };
        let defs = DetectorDefinitions::IDENTITY;
        let mut evidence = BoneEvidence::default();
        evidence.observe(&clip(&still, f), &[7], 0, &out_still, 0.3, defs);
        evidence.observe(&clip(&moving, f), &[7], 6, &out_moving, 0.3, defs);
        let mut first = out_still.clone();
        evidence.fit(&fit, &clip(&still, f), &[7], &mut first, 0.3);
        assert!((shin(&first) - 0.4).abs() < 0.01, "with the look-ahead: {}", shin(&first));
        // Negative control: fitted on its own frames (no look-ahead) it reads its foreshortened 2D.
        let mut alone = out_still.clone();
        BoneEvidence::default().fit_clip(&fit, &clip(&still, f), &[7], 0, &mut alone, 0.3, defs);
        assert!(shin(&alone) < 0.6 * 0.4, "alone: {}", shin(&alone));
        // A person the evidence has not seen keeps the lifted lengths.
        let mut unseen = out_still.clone();
        evidence.fit(&fit, &clip(&still, f), &[8], &mut unseen, 0.3);
        assert_eq!(unseen, out_still);
    }

    #[test]
    fn the_second_pass_reads_the_2d_on_the_lifters_proportions() {
        // The 2D shows shins twice as long as the lifter draws them (0.6 m against 0.3), every
        // other bone as it draws them.
        let f = 1000.0;
        let mut truth = [0.3; 15];
        (truth[3], truth[6]) = (0.6, 0.6);
        let frames: Vec<Vec<Keypoint2>> = (0..8).map(|t| project(&posed([0.0, 0.0, 5.0], &dirs(t, 1.0), &truth), f)).collect();
        let joints: Vec<f32> = (0..8).flat_map(|t| posed([0.0, 0.0, 5.0], &dirs(t, 1.0), &[0.3; 15]).into_iter().flatten()).collect();
        let batch = clip(&frames, f);
        let fit = BoneFit { floor: 0.0, ..BONE_FIT };
        let mut evidence = BoneEvidence::default();
        evidence.observe(&batch, &[0], 0, &joints, 0.3, DetectorDefinitions::IDENTITY);
        let plan = evidence.plan(&fit, &batch, &[0], &joints, 0.3).unwrap();
        let scale = &plan.slots[0].input_scale;
        assert!((scale[3] / scale[2] - 0.5).abs() < 0.01 && (scale[6] / scale[5] - 0.5).abs() < 0.01, "{scale:?}");
        // Only proportions change: the factors' geometric mean is 1, so the 2D size stays.
        assert!((geometric_mean(scale[1..].iter().copied()) - 1.0).abs() < 1e-4);
        let mut second = batch.clone();
        plan.rescale_input(&mut second, 0.3);
        let px = |b: &InputBatch, j: usize| [b.keypoints[j * 2], b.keypoints[j * 2 + 1]];
        let len = |b: &InputBatch, a: usize, c: usize| (px(b, a)[0] - px(b, c)[0]).hypot(px(b, a)[1] - px(b, c)[1]);
        assert_eq!(px(&second, 0), px(&batch, 0), "the root stays");
        let shin_over_thigh = |b: &InputBatch| len(b, 3, 2) / len(b, 2, 1);
        assert!((shin_over_thigh(&second) / shin_over_thigh(&batch) - 0.5).abs() < 0.01);
        // The output is still redrawn with the 2D's own lengths: the shin 0.6 m.
        let mut out = joints.clone();
        plan.redraw_output(&batch, &mut out, 0.3);
        let shin = ((out[9] - out[6]).powi(2) + (out[10] - out[7]).powi(2) + (out[11] - out[8]).powi(2)).sqrt();
        assert!((shin - 0.6).abs() < 0.01, "shin {shin}");
        // A joint whose bone has an end unseen moves with its parent only (the control: with both
        // ends seen the ankle moves by another amount than the knee).
        let mut masked = batch.clone();
        masked.confidence[2] = 0.1; // r_knee
        plan.rescale_input(&mut masked, 0.3);
        let shift = |b: &InputBatch, j: usize| [px(b, j)[0] - px(&batch, j)[0], px(b, j)[1] - px(&batch, j)[1]];
        let (knee, ankle) = (shift(&masked, 2), shift(&masked, 3));
        assert!((knee[0] - ankle[0]).abs() < 1e-4 && (knee[1] - ankle[1]).abs() < 1e-4, "{knee:?} {ankle:?}");
        let (knee, ankle) = (shift(&second, 2), shift(&second, 3));
        assert!((knee[0] - ankle[0]).abs() + (knee[1] - ankle[1]).abs() > 1.0, "{knee:?} {ankle:?}");
    }

    #[test]
    fn percentile_interpolates_like_numpy() {
        assert_eq!(percentile(&mut [3.0, 1.0, 2.0, 4.0], 0.5), Some(2.5));
        assert_eq!(percentile(&mut [5.0], 0.9), Some(5.0));
        assert!((percentile(&mut [0.0, 10.0], 0.9).unwrap() - 9.0).abs() < 1e-6);
        assert_eq!(percentile(&mut [], 0.9), None);
    }
}
