//! Property 1: two people crossing paths, one hidden by the other around the crossing, keep
//! their identities end to end.

mod common;

use common::*;
use potr3d_core::rng::Rng;
use potr3d_track::{track_sequence, Motion, TrackerConfig, Weights};

const FRAMES: usize = 100;
/// A walks right, B walks left; they meet at frame 50 at x = 600.
const MEET: usize = 50;
/// A is hidden behind B in these frames (15 frames around the crossing).
const HIDDEN: std::ops::RangeInclusive<usize> = 43..=57;

#[derive(Clone, Copy, PartialEq)]
enum Hidden {
    /// No detection of A while hidden.
    Missing,
    /// Only a low-score detection of A (box only trustworthy, keypoints not visible).
    LowScore,
}

fn walkers(seed: u64) -> (Walker, Walker) {
    let mut rng = Rng::new(seed);
    let a = Walker::new(&mut rng, 300.0, 6.0, 200.0, 300.0);
    let b = Walker::new(&mut rng, 900.0, -6.0, 210.0, 320.0); // B is a bit closer to the camera
    (a, b)
}

type Scene = (Vec<Vec<potr3d_track::Detection>>, Vec<Vec<Option<usize>>>);

fn scene(seed: u64, hidden: Hidden, embeddings: bool) -> Scene {
    let (a, b) = walkers(seed);
    scene_of(seed, &a, &b, hidden, embeddings)
}

fn scene_of(seed: u64, a: &Walker, b: &Walker, hidden: Hidden, embeddings: bool) -> Scene {
    let mut rng = Rng::stream(seed, 1);
    let opts = DetOpts { with_embedding: embeddings, ..DetOpts::default() };
    let frames: Vec<LabelledFrame> = (0..FRAMES)
        .map(|t| {
            let mut dets = Vec::new();
            let mut labels = Vec::new();
            // B first in some frames, A first in others: input order must not matter anyway.
            let mut push = |d, l| {
                if t % 2 == 0 {
                    dets.push(d);
                    labels.push(l);
                } else {
                    dets.insert(0, d);
                    labels.insert(0, l);
                }
            };
            if !HIDDEN.contains(&t) {
                push(detect(&mut rng, a, t, opts), Some(0));
            } else if hidden == Hidden::LowScore {
                let low = DetOpts { score: 0.3, keypoint_score: 0.15, with_bbox: true, noise_px: 3.0, ..opts };
                push(detect(&mut rng, a, t, low), Some(0));
            }
            push(detect(&mut rng, b, t, opts), Some(1));
            (dets, labels)
        })
        .collect();
    split(frames)
}

/// True when each person's high-score detections all got one id, the two ids differ, and no
/// detection of one person got the other's id.
fn identities_kept(labels: &[Vec<Option<usize>>], ids: &[Vec<Option<i64>>]) -> bool {
    let per = ids_per_person(labels, ids, 2);
    let a: Vec<i64> = per[0].iter().flatten().copied().collect();
    let b: Vec<i64> = per[1].iter().flatten().copied().collect();
    a.len() == 1 && b.len() == 1 && a != b && !per[1].contains(&None)
}

fn a_ids_before_and_after(labels: &[Vec<Option<usize>>], ids: &[Vec<Option<i64>>]) -> (Option<i64>, Option<i64>) {
    let id_of = |t: usize| labels[t].iter().position(|l| *l == Some(0)).and_then(|i| ids[t][i]);
    (id_of(*HIDDEN.start() - 1), id_of(*HIDDEN.end() + 1))
}

#[test]
fn scenario_is_hard_boxes_overlap_at_the_crossing() {
    let (a, b) = walkers(1);
    let overlap = iou(a.bbox(MEET), b.bbox(MEET));
    assert!(overlap > 0.7, "IoU at the crossing {overlap}");
    // A reappears where B was when A vanished, and B is where A was: a tracker that compares
    // boxes at their last positions is pointed at the wrong person.
    let (before, after) = (*HIDDEN.start() - 1, *HIDDEN.end() + 1);
    assert!(iou(a.bbox(after), b.bbox(before)) > 0.7);
    assert!(iou(b.bbox(after), a.bbox(before)) > 0.7);
    assert!(iou(a.bbox(after), a.bbox(before)) < 0.3);
}

#[test]
fn crossing_with_missing_detections_keeps_both_ids() {
    for seed in 1..=10 {
        let (frames, labels) = scene(seed, Hidden::Missing, true);
        let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
        assert!(identities_kept(&labels, &ids), "seed {seed}: {:?}", ids_per_person(&labels, &ids, 2));
        let (before, after) = a_ids_before_and_after(&labels, &ids);
        assert!(before.is_some() && before == after);
    }
}

#[test]
fn crossing_with_low_score_detections_keeps_both_ids() {
    for seed in 1..=10 {
        let (frames, labels) = scene(seed, Hidden::LowScore, true);
        let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
        assert!(identities_kept(&labels, &ids), "seed {seed}: {:?}", ids_per_person(&labels, &ids, 2));
        // The low-score detections of A were matched in the second stage, to A.
        let per = ids_per_person(&labels, &ids, 2);
        assert_eq!(per[0].len(), 1, "seed {seed}: A's low-score detections were not all matched: {per:?}");
    }
}

#[test]
fn crossing_without_embeddings_keeps_both_ids() {
    // IoU + OKS only (weights renormalised to 0.5 / 0.5) with constant-velocity motion.
    for seed in 1..=10 {
        for hidden in [Hidden::Missing, Hidden::LowScore] {
            let (frames, labels) = scene(seed, hidden, false);
            let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
            assert!(identities_kept(&labels, &ids), "seed {seed}: {:?}", ids_per_person(&labels, &ids, 2));
        }
    }
}

/// Negative control: IoU only, no motion prediction. The gap breaks A's identity (A comes back
/// too far from where it vanished, or B takes A's id).
#[test]
fn negative_control_iou_only_without_motion_loses_identity() {
    let cfg = TrackerConfig { weights: Weights { iou: 1.0, oks: 0.0, appearance: 0.0 }, motion: Motion::None, ..TrackerConfig::default() };
    for seed in 1..=10 {
        let (frames, labels) = scene(seed, Hidden::Missing, true);
        let ids = track_sequence(&frames, &cfg).unwrap();
        assert!(!identities_kept(&labels, &ids), "seed {seed}");
        let (before, after) = a_ids_before_and_after(&labels, &ids);
        assert_ne!(before, after, "seed {seed}");
    }
}

/// Negative control: the same tracker with a lost-track window shorter than the occlusion
/// gives A a new id after the crossing, so the re-identification is what keeps it.
#[test]
fn negative_control_short_lost_window_breaks_identity() {
    let cfg = TrackerConfig { max_lost_frames: 5, ..TrackerConfig::default() };
    let (frames, labels) = scene(1, Hidden::Missing, true);
    let ids = track_sequence(&frames, &cfg).unwrap();
    let (before, after) = a_ids_before_and_after(&labels, &ids);
    assert!(before.is_some() && after.is_some());
    assert_ne!(before, after);
}

/// Negative control: a naive greedy matcher (each detection takes the nearest previous box,
/// lost people forgotten) swaps or breaks the identities in the same scene.
#[test]
fn negative_control_greedy_nearest_box_breaks_identity() {
    for seed in 1..=10 {
        let (frames, labels) = scene(seed, Hidden::Missing, true);
        let cfg = TrackerConfig::default();
        let mut prev: Vec<([f32; 4], i64)> = Vec::new();
        let mut next_id = 0;
        let mut ids = Vec::new();
        for dets in &frames {
            let mut cur = Vec::new();
            let mut frame_ids = Vec::new();
            let mut taken = vec![false; prev.len()];
            for d in dets {
                let b = d.effective_bbox(&cfg).unwrap();
                let c = [b[0] + 0.5 * b[2], b[1] + 0.5 * b[3]];
                let best = prev
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| !taken[*i])
                    .map(|(i, (p, id))| {
                        let pc = [p[0] + 0.5 * p[2], p[1] + 0.5 * p[3]];
                        (i, *id, (c[0] - pc[0]).hypot(c[1] - pc[1]))
                    })
                    .filter(|x| x.2 < 60.0)
                    .min_by(|x, y| x.2.total_cmp(&y.2));
                let id = match best {
                    Some((i, id, _)) => {
                        taken[i] = true;
                        id
                    }
                    None => {
                        next_id += 1;
                        next_id - 1
                    }
                };
                cur.push((b, id));
                frame_ids.push(Some(id));
            }
            prev = cur;
            ids.push(frame_ids);
        }
        assert!(!identities_kept(&labels, &ids), "seed {seed}");
    }
}

/// A turns back while hidden (at the crossing, then walks left at 4 px/frame): constant-velocity
/// prediction points the wrong way and A now faces the other way, so only appearance can
/// re-identify A.
fn turning_walkers(seed: u64) -> (Walker, Walker) {
    let (mut a, b) = walkers(seed);
    a.turn = Some((MEET, -4.0));
    (a, b)
}

#[test]
fn person_turning_back_while_hidden_is_reidentified_by_appearance() {
    for seed in 1..=10 {
        let (a, b) = turning_walkers(seed);
        let (frames, labels) = scene_of(seed, &a, &b, Hidden::Missing, true);
        let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
        assert!(identities_kept(&labels, &ids), "seed {seed}: {:?}", ids_per_person(&labels, &ids, 2));
    }
}

/// Negative control: the same scene without embeddings: A's id breaks.
#[test]
fn negative_control_turning_back_without_embeddings_breaks_identity() {
    for seed in 1..=10 {
        let (a, b) = turning_walkers(seed);
        let (frames, labels) = scene_of(seed, &a, &b, Hidden::Missing, false);
        let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
        assert!(!identities_kept(&labels, &ids), "seed {seed}");
        let (before, after) = a_ids_before_and_after(&labels, &ids);
        assert_ne!(before, after, "seed {seed}");
    }
}
