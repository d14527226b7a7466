//! Splitting a video into model-sized clips, packing a clip into dense arrays, and blending
//! overlapping clip outputs back into one sequence.

use crate::formats::{TrackedFrame, MAX_FRAMES};
use crate::skeleton::Keypoint2;

/// A window of `len` consecutive frames of the video timeline starting at `start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClipWindow {
    pub start: usize,
    pub len: usize,
}

/// Covers `total` frames with windows of at most `t_max` frames overlapping by `overlap`.
/// A video no longer than `t_max` is one window of its own length; otherwise every window is
/// full length and the last one ends at the last frame.
pub fn plan_clips(total: usize, t_max: usize, overlap: usize) -> Vec<ClipWindow> {
    assert!(t_max > 0 && overlap < t_max);
    if total == 0 {
        return vec![];
    }
    if total <= t_max {
        return vec![ClipWindow { start: 0, len: total }];
    }
    let stride = t_max - overlap;
    let mut out = Vec::new();
    let mut start = 0;
    loop {
        if start + t_max >= total {
            out.push(ClipWindow { start: total - t_max, len: t_max });
            break;
        }
        out.push(ClipWindow { start, len: t_max });
        start += stride;
    }
    out
}

/// [`plan_clips`] worked out slot by slot, for a stream whose length is not known in advance.
/// Feed it one [`ClipPlanner::push_slot`] per timeline slot (gaps included); it hands out each
/// regular window as soon as the slot after its end has been seen, which proves the video is
/// longer than that window's end, and the last window at [`ClipPlanner::finish`]. The windows
/// come out exactly as `plan_clips(total, t_max, overlap)` lists them, in the same order.
#[derive(Debug, Clone)]
pub struct ClipPlanner {
    t_max: usize,
    stride: usize,
    next_start: usize,
    seen: usize,
}

impl ClipPlanner {
    pub fn new(t_max: usize, overlap: usize) -> Self {
        assert!(t_max > 0 && overlap < t_max);
        ClipPlanner { t_max, stride: t_max - overlap, next_start: 0, seen: 0 }
    }

    /// Slots seen so far.
    pub fn seen(&self) -> usize {
        self.seen
    }

    /// One more slot; returns the regular window it confirms (at most one: the stride is at
    /// least 1 and a window is confirmed by the slot right after its end).
    pub fn push_slot(&mut self) -> Option<ClipWindow> {
        self.seen += 1;
        if self.next_start + self.t_max < self.seen {
            let w = ClipWindow { start: self.next_start, len: self.t_max };
            self.next_start += self.stride;
            Some(w)
        } else {
            None
        }
    }

    /// Every slot below this is final: no window still to come (the next regular one starts at
    /// or after the next start, the last one ends at the last slot and so starts at or after
    /// `seen - t_max`, or at 0 while the video may still be one short window) covers it.
    pub fn final_below(&self) -> usize {
        if self.seen <= self.t_max {
            0
        } else {
            self.next_start.min(self.seen - self.t_max)
        }
    }

    /// The last window once the stream has ended (`None` for an empty stream).
    pub fn finish(&self) -> Option<ClipWindow> {
        match self.seen {
            0 => None,
            total if total <= self.t_max => Some(ClipWindow { start: 0, len: total }),
            total => Some(ClipWindow { start: total - self.t_max, len: self.t_max }),
        }
    }
}

/// The weight of frame `t` (absolute) in `w` when overlapping windows are averaged: a linear
/// ramp over the first and last `overlap` frames, so each seam is a cross-fade and no joint jumps.
pub fn blend_weight(w: ClipWindow, t: usize, overlap: usize) -> f32 {
    debug_assert!(t >= w.start && t < w.start + w.len);
    let i = (t - w.start) as f32;
    let ramp = (overlap + 1) as f32;
    let from_start = (i + 1.0) / ramp;
    let from_end = (w.len as f32 - i) / ramp;
    from_start.min(from_end).min(1.0)
}

/// The frames of a tracks file laid on a dense timeline: `timeline[t]` is the index into
/// `frames` of video frame `first + t`, or `None` where the file has no entry for that frame.
#[derive(Debug, Clone)]
pub struct Timeline {
    pub first: u64,
    pub slots: Vec<Option<usize>>,
}

impl Timeline {
    /// Frames must be in increasing order (the tracks reader guarantees it).
    pub fn new(frames: &[TrackedFrame]) -> Result<Self, String> {
        let (Some(first), Some(last)) = (frames.first(), frames.last()) else {
            return Ok(Timeline { first: 0, slots: vec![] });
        };
        if last.frame < first.frame || last.frame - first.frame >= MAX_FRAMES as u64 {
            return Err(format!(
                "frames {} to {} span more than the {MAX_FRAMES} frames this tool accepts (or are not in increasing order)",
                first.frame, last.frame
            ));
        }
        let span = (last.frame - first.frame + 1) as usize;
        let mut slots = vec![None; span];
        for (i, f) in frames.iter().enumerate() {
            let at = f.frame.checked_sub(first.frame).map(|d| d as usize).filter(|&d| d < span);
            match at {
                Some(d) if frames[..i].last().is_none_or(|p| p.frame < f.frame) => slots[d] = Some(i),
                _ => return Err(format!("frame {} is out of order or repeated: frames must increase", f.frame)),
            }
        }
        Ok(Timeline { first: first.frame, slots })
    }
}

/// The most values (T x N x K) one packed clip may hold: about 200 MB of keypoints and
/// confidences. A clip asking for more is refused before anything is allocated.
pub const MAX_CLIP_VALUES: usize = 1 << 24;

/// Refuses a clip shape whose dense arrays would be absurdly large.
pub fn check_clip_size(t: usize, n: usize, k: usize) -> Result<(), String> {
    match t.checked_mul(n).and_then(|v| v.checked_mul(k)) {
        Some(v) if v <= MAX_CLIP_VALUES => Ok(()),
        _ => Err(format!("a clip of {t} frames x {n} persons x {k} joints is more than the {MAX_CLIP_VALUES} values this tool packs")),
    }
}

/// One clip packed as the model's input arrays (batch of one).
#[derive(Debug, Clone)]
pub struct DenseClip {
    pub t: usize,
    pub n: usize,
    pub k: usize,
    /// The person id in each slot.
    pub ids: Vec<i64>,
    /// `[T, N, K, 2]` pixels, row-major; 0 where a person is absent.
    pub keypoints: Vec<f32>,
    /// `[T, N, K]`; 0 where a person is absent.
    pub confidence: Vec<f32>,
}

impl DenseClip {
    /// Packs `window` of `timeline`. Slots are the ids with at least one keypoint at or above
    /// `threshold` in the window, in increasing id order.
    pub fn pack(frames: &[TrackedFrame], timeline: &Timeline, window: ClipWindow, k: usize, threshold: f32) -> Self {
        Self::pack_only(frames, timeline, window, k, threshold, &|_| true)
    }

    /// [`DenseClip::pack`] of the persons for whom `keep(id)` holds.
    pub fn pack_only(
        frames: &[TrackedFrame],
        timeline: &Timeline,
        window: ClipWindow,
        k: usize,
        threshold: f32,
        keep: &dyn Fn(i64) -> bool,
    ) -> Self {
        Self::pack_slots(&window_slots(frames, timeline, window), k, threshold, keep)
    }

    /// [`DenseClip::pack_only`] of a window given as its slots in order (`None`: no entry for
    /// that frame), so that a streaming caller can pack from its own buffer.
    pub fn pack_slots(slots: &[Option<&TrackedFrame>], k: usize, threshold: f32, keep: &dyn Fn(i64) -> bool) -> Self {
        let ids = Self::slot_ids_of(slots, threshold, keep);
        let (t_len, n) = (slots.len(), ids.len());
        let mut keypoints = vec![0f32; t_len * n * k * 2];
        let mut confidence = vec![0f32; t_len * n * k];
        for (tt, f) in slots.iter().enumerate().filter_map(|(tt, f)| f.map(|f| (tt, f))) {
            for p in &f.people {
                let Ok(slot) = ids.binary_search(&p.id) else { continue };
                for (j, kp) in p.keypoints.iter().enumerate().take(k) {
                    let base = (tt * n + slot) * k + j;
                    keypoints[2 * base] = kp.x;
                    keypoints[2 * base + 1] = kp.y;
                    confidence[base] = kp.score;
                }
            }
        }
        DenseClip { t: t_len, n, k, ids, keypoints, confidence }
    }

    /// The ids [`DenseClip::pack_only`] gives slots to, in slot order, without packing: callers
    /// check the clip's size with it before anything is allocated.
    pub fn slot_ids(
        frames: &[TrackedFrame],
        timeline: &Timeline,
        window: ClipWindow,
        threshold: f32,
        keep: &dyn Fn(i64) -> bool,
    ) -> Vec<i64> {
        Self::slot_ids_of(&window_slots(frames, timeline, window), threshold, keep)
    }

    /// [`DenseClip::slot_ids`] of a window given as its slots in order.
    pub fn slot_ids_of(slots: &[Option<&TrackedFrame>], threshold: f32, keep: &dyn Fn(i64) -> bool) -> Vec<i64> {
        let mut ids: Vec<i64> = slots
            .iter()
            .flatten()
            .flat_map(|f| f.people.iter())
            .filter(|p| keep(p.id) && p.keypoints.iter().any(|kp| kp.score >= threshold))
            .map(|p| p.id)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }
}

/// The frames of `window` of `timeline`, slot by slot.
fn window_slots<'a>(frames: &'a [TrackedFrame], timeline: &Timeline, window: ClipWindow) -> Vec<Option<&'a TrackedFrame>> {
    (window.start..window.start + window.len).map(|t| timeline.slots[t].map(|i| &frames[i])).collect()
}

/// True when `keypoints` has at least one keypoint at or above `threshold`.
pub fn has_valid_keypoint(keypoints: &[Keypoint2], threshold: f32) -> bool {
    keypoints.iter().any(|k| k.score >= threshold)
}

/// The 2D centre (mean of the keypoints at or above `threshold`, pixels) of each of `ids` over
/// the frames of a clip; `None` for a person with no valid keypoint there.
pub fn person_centres(slots: &[Option<&TrackedFrame>], ids: &[i64], threshold: f32) -> Vec<Option<[f32; 2]>> {
    let mut sums = vec![([0f64; 2], 0usize); ids.len()];
    for p in slots.iter().flatten().flat_map(|f| f.people.iter()) {
        let Ok(i) = ids.binary_search(&p.id) else { continue };
        for kp in p.keypoints.iter().filter(|k| k.score >= threshold) {
            sums[i].0[0] += kp.x as f64;
            sums[i].0[1] += kp.y as f64;
            sums[i].1 += 1;
        }
    }
    sums.iter().map(|&(s, n)| (n > 0).then(|| [(s[0] / n as f64) as f32, (s[1] / n as f64) as f32])).collect()
}

/// Splits persons into groups of at most `n_max`, nearby persons together: single linkage on
/// the distance between their centres with the group size capped (the closest pair not yet in
/// one group is joined first when the joined group fits). Persons without a centre stay alone.
/// Deterministic: ties go to the smaller ids. Groups come back sorted by their smallest id, each
/// sorted; every person is in exactly one.
pub fn group_nearby(ids: &[i64], centres: &[Option<[f32; 2]>], n_max: usize) -> Vec<Vec<i64>> {
    assert_eq!(ids.len(), centres.len());
    let n = ids.len();
    let mut pairs: Vec<(f32, usize, usize)> = Vec::with_capacity(n * n.saturating_sub(1) / 2);
    for a in 0..n {
        for b in a + 1..n {
            if let (Some(p), Some(q)) = (centres[a], centres[b]) {
                pairs.push((((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt(), a, b));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((ids[x.1], ids[x.2]).cmp(&(ids[y.1], ids[y.2]))));
    // Union-find with the group sizes at the roots.
    let mut parent: Vec<usize> = (0..n).collect();
    let mut size = vec![1usize; n];
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (_, a, b) in pairs {
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        if ra != rb && size[ra] + size[rb] <= n_max.max(1) {
            let (big, small) = if size[ra] >= size[rb] { (ra, rb) } else { (rb, ra) };
            parent[small] = big;
            size[big] += size[small];
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<i64>> = Default::default();
    for i in 0..n {
        let r = root(&mut parent, i);
        groups.entry(r).or_default().push(ids[i]);
    }
    let mut out: Vec<Vec<i64>> = groups
        .into_values()
        .map(|mut g| {
            g.sort_unstable();
            g
        })
        .collect();
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearby_persons_are_grouped_and_groups_fit() {
        // Two clusters of three (around x = 100 and x = 1000) and one person far away.
        let ids = [1, 2, 3, 4, 5, 6, 7];
        let c = |x: f32| Some([x, 300.0]);
        let centres = [c(100.0), c(1000.0), c(120.0), c(1010.0), c(90.0), c(1030.0), c(3000.0)];
        let groups = group_nearby(&ids, &centres, 3);
        assert_eq!(groups, vec![vec![1, 3, 5], vec![2, 4, 6], vec![7]]);
        // Every person once, no group above the cap, for any cap.
        for cap in 1..=7 {
            let g = group_nearby(&ids, &centres, cap);
            let mut all: Vec<i64> = g.iter().flatten().copied().collect();
            all.sort_unstable();
            assert_eq!(all, ids, "cap {cap}");
            assert!(g.iter().all(|g| !g.is_empty() && g.len() <= cap), "cap {cap}: {g:?}");
        }
        // Negative control: with room for all, the far one joins too (the check above can fail).
        assert_eq!(group_nearby(&ids, &centres, 7), vec![ids.to_vec()]);
        // Persons without a centre stay alone.
        assert_eq!(group_nearby(&[1, 2], &[None, c(5.0)], 3), vec![vec![1], vec![2]]);
    }
    use crate::formats::TrackedPerson;

    #[test]
    fn clips_cover_every_frame_and_respect_t_max() {
        for total in [1, 26, 27, 28, 53, 54, 100, 1000] {
            let w = plan_clips(total, 27, 9);
            let mut covered = vec![false; total];
            for c in &w {
                assert!(c.len <= 27 && c.start + c.len <= total);
                covered[c.start..c.start + c.len].iter_mut().for_each(|x| *x = true);
            }
            assert!(covered.iter().all(|&c| c), "total {total}");
            if total > 27 {
                assert!(w.iter().all(|c| c.len == 27));
            }
        }
    }

    #[test]
    fn the_planner_gives_plan_clips_slot_by_slot() {
        for (t_max, overlap) in [(27, 9), (5, 0), (5, 4), (1, 0), (9, 3), (8, 7)] {
            for total in 0..120 {
                let mut p = ClipPlanner::new(t_max, overlap);
                let mut got = Vec::new();
                // (window, slots seen when it was handed out)
                let mut issued = Vec::new();
                let mut finals = Vec::new();
                for _ in 0..total {
                    if let Some(w) = p.push_slot() {
                        got.push(w);
                        issued.push((w, p.seen()));
                    }
                    finals.push((p.final_below(), got.len()));
                }
                if let Some(w) = p.finish() {
                    got.push(w);
                    issued.push((w, total));
                }
                assert_eq!(got, plan_clips(total, t_max, overlap), "t_max {t_max} overlap {overlap} total {total}");
                // A window is handed out only once all its slots were seen, and no window handed
                // out later touches a slot that was final before.
                for (i, &(w, seen)) in issued.iter().enumerate() {
                    assert!(w.start + w.len <= seen);
                    for &(below, issued_then) in &finals {
                        if i >= issued_then {
                            assert!(
                                w.start >= below,
                                "t_max {t_max} overlap {overlap} total {total}: {w:?} after slots below {below} were final"
                            );
                        }
                    }
                }
                // Memory stays bounded: at most t_max + stride slots are ever not final.
                let mut q = ClipPlanner::new(t_max, overlap);
                for _ in 0..total {
                    q.push_slot();
                    assert!(q.seen() - q.final_below() <= t_max + (t_max - overlap));
                }
            }
        }
    }

    #[test]
    fn blend_weights_cross_fade() {
        let w = ClipWindow { start: 10, len: 27 };
        assert!(blend_weight(w, 10, 9) < 0.2);
        assert_eq!(blend_weight(w, 23, 9), 1.0);
        assert!(blend_weight(w, 36, 9) < 0.2);
        assert!(blend_weight(w, 36, 9) > 0.0);
    }

    #[test]
    fn timeline_refuses_overflowing_and_unordered_frames() {
        let f = |frame| TrackedFrame { frame, people: vec![] };
        // Regression: `last - first + 1` overflowed for frames 0 and u64::MAX, and a release build
        // then indexed an empty timeline.
        let e = Timeline::new(&[f(0), f(u64::MAX)]).unwrap_err();
        assert!(e.contains("span more than the 1080000 frames"), "{e}");
        let e = Timeline::new(&[f(0), f(5), f(3), f(9)]).unwrap_err();
        assert!(e.contains("frame 3 is out of order or repeated"), "{e}");
        let e = Timeline::new(&[f(0), f(0)]).unwrap_err();
        assert!(e.contains("frame 0 is out of order or repeated"), "{e}");
        assert_eq!(Timeline::new(&[f(2), f(4)]).unwrap().slots, vec![Some(0), None, Some(1)]);
    }

    #[test]
    fn absurd_clip_sizes_are_refused() {
        assert!(check_clip_size(27, 3, 15).is_ok());
        let e = check_clip_size(27, 1 << 20, 15).unwrap_err();
        assert!(e.contains("27 frames x 1048576 persons x 15 joints is more than"), "{e}");
        assert!(check_clip_size(usize::MAX, 2, 15).is_err());
    }

    #[test]
    fn pack_places_people_by_id_and_skips_invisible_ones() {
        let kp = |s| vec![Keypoint2 { x: 1.0, y: 2.0, score: s }; 3];
        let frames = vec![
            TrackedFrame {
                frame: 5,
                people: vec![TrackedPerson { id: 9, keypoints: kp(0.9) }, TrackedPerson { id: 2, keypoints: kp(0.1) }],
            },
            TrackedFrame { frame: 7, people: vec![TrackedPerson { id: 4, keypoints: kp(0.8) }] },
        ];
        let tl = Timeline::new(&frames).unwrap();
        assert_eq!(tl.slots, vec![Some(0), None, Some(1)]);
        let c = DenseClip::pack(&frames, &tl, ClipWindow { start: 0, len: 3 }, 3, 0.3);
        assert_eq!(c.ids, vec![4, 9]); // id 2 never has a valid keypoint
        assert_eq!(c.confidence[3], 0.9); // frame 0, slot of id 9
        assert_eq!(c.confidence[0], 0.0); // id 4 absent in frame 0 (frame 0, slot 0)
        assert_eq!(c.confidence[(2 * 2) * 3], 0.8);
    }
}
