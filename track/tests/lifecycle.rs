//! Property 3: track birth, loss and re-identification within the lost window, a new id after
//! a longer gap.

mod common;

use common::*;
use potr3d_core::rng::Rng;
use potr3d_track::{track_sequence, Detection, TrackId, Tracker, TrackerConfig};
use std::ops::Range;

const FRAMES: usize = 200;
/// P2 enters at frame 20, is gone for 20 frames (60..80), then for 40 (110..150).
const P2_SEGMENTS: [Range<usize>; 3] = [20..60, 80..110, 150..200];

fn scene(seed: u64, embeddings: bool) -> (Vec<Vec<Detection>>, Vec<Vec<Option<usize>>>) {
    let mut rng = Rng::new(seed);
    let p1 = Walker::new(&mut rng, 200.0, 2.0, 150.0, 300.0);
    let p2 = Walker::new(&mut rng, 1500.0, -2.0, 300.0, 250.0);
    let opts = DetOpts { with_embedding: embeddings, ..DetOpts::default() };
    split(
        (0..FRAMES)
            .map(|t| {
                let mut dets = vec![detect(&mut rng, &p1, t, opts)];
                let mut labels = vec![Some(0)];
                if P2_SEGMENTS.iter().any(|s| s.contains(&t)) {
                    dets.push(detect(&mut rng, &p2, t, opts));
                    labels.push(Some(1));
                }
                (dets, labels)
            })
            .collect(),
    )
}

/// The distinct ids of person `p`'s detections in `frames`.
fn ids_in(labels: &[Vec<Option<usize>>], ids: &[Vec<Option<i64>>], p: usize, frames: Range<usize>) -> Vec<Option<i64>> {
    let mut out = Vec::new();
    for t in frames {
        for (l, id) in labels[t].iter().zip(&ids[t]) {
            if *l == Some(p) && !out.contains(id) {
                out.push(*id);
            }
        }
    }
    out
}

#[test]
fn birth_loss_reidentification_and_new_id_after_long_gap() {
    for seed in 1..=5 {
        for embeddings in [true, false] {
            let (frames, labels) = scene(seed, embeddings);
            let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
            let p1 = ids_in(&labels, &ids, 0, 0..FRAMES);
            assert_eq!(p1.len(), 1, "seed {seed}: P1 keeps one id: {p1:?}");
            assert!(p1[0].is_some());
            let seg: Vec<Vec<Option<i64>>> = P2_SEGMENTS.iter().map(|r| ids_in(&labels, &ids, 1, r.clone())).collect();
            for s in &seg {
                assert_eq!(s.len(), 1, "seed {seed} embeddings {embeddings}: one id per segment: {seg:?}");
                assert!(s[0].is_some());
            }
            // Birth: a new id, different from P1's.
            assert_ne!(seg[0][0], p1[0]);
            // Gap of 20 frames <= max_lost_frames (30): re-identified.
            assert_eq!(seg[1][0], seg[0][0], "seed {seed} embeddings {embeddings}");
            // Gap of 40 frames > 30: a new id.
            assert_ne!(seg[2][0], seg[0][0], "seed {seed} embeddings {embeddings}");
            assert_ne!(seg[2][0], p1[0]);
            // Ids are numbered by first appearance.
            assert_eq!((p1[0], seg[0][0], seg[2][0]), (Some(0), Some(1), Some(2)));
        }
    }
}

/// Control: the outcome is set by `max_lost_frames`: with a 50-frame window the 40-frame gap is
/// bridged too, with a 10-frame window neither gap is.
#[test]
fn lost_window_decides_reidentification() {
    let (frames, labels) = scene(1, true);
    let seg = |cfg: &TrackerConfig| -> Vec<Option<i64>> {
        let ids = track_sequence(&frames, cfg).unwrap();
        P2_SEGMENTS.iter().map(|r| ids_in(&labels, &ids, 1, r.clone())[0]).collect()
    };
    let long = seg(&TrackerConfig { max_lost_frames: 50, ..TrackerConfig::default() });
    assert_eq!((long[1], long[2]), (long[0], long[0]));
    let short = seg(&TrackerConfig { max_lost_frames: 10, ..TrackerConfig::default() });
    assert!(short[0] != short[1] && short[1] != short[2] && short[0] != short[2], "{short:?}");
}

/// The window boundary, for a person standing still without embeddings: missing for exactly
/// `max_lost_frames` frames is re-identified, one frame more is not.
#[test]
fn lost_window_boundary_is_exact() {
    let mut rng = Rng::new(9);
    let p = Walker::new(&mut rng, 640.0, 0.0, 200.0, 300.0);
    let opts = DetOpts { with_embedding: false, ..DetOpts::default() };
    for (gap, same) in [(30, true), (31, false)] {
        let frames: Vec<Vec<Detection>> =
            (0..40 + gap + 10).map(|t| if (40..40 + gap).contains(&t) { vec![] } else { vec![detect(&mut rng, &p, t, opts)] }).collect();
        let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
        let (before, after) = (ids[39][0], ids[40 + gap][0]);
        assert!(before.is_some() && after.is_some());
        assert_eq!(before == after, same, "gap {gap}: {before:?} -> {after:?}");
    }
}

/// Online: a new track is tentative for `min_hits` frames, and a tentative track that misses a
/// frame is dropped (its detections get no id from `track_sequence`).
#[test]
fn tentative_tracks_confirmation_and_spurious_births() {
    let mut rng = Rng::new(4);
    let p = Walker::new(&mut rng, 300.0, 3.0, 200.0, 300.0);
    let ghost = Walker::new(&mut rng, 1200.0, 0.0, 100.0, 200.0);
    let opts = DetOpts::default();
    let mut frames: Vec<Vec<Detection>> = (0..30).map(|t| vec![detect(&mut rng, &p, t, opts)]).collect();
    // A high-score false positive for two frames in a row: never confirmed (min_hits 3).
    for t in [10, 11] {
        frames[t].push(detect(&mut rng, &ghost, t, opts));
    }
    let mut tracker = Tracker::new(TrackerConfig::default()).unwrap();
    let mut raw = Vec::new();
    for (t, d) in frames.iter().enumerate() {
        raw.push(tracker.update(t as u64, d).unwrap());
        if t == 1 {
            assert!(!tracker.is_confirmed(TrackId(0)), "not yet confirmed after 2 frames");
        }
        if t == 2 {
            assert!(tracker.is_confirmed(TrackId(0)), "confirmed after 3 frames");
        }
    }
    assert_eq!(raw[10][1], raw[11][1]);
    let ghost_id = raw[10][1].unwrap();
    assert!(!tracker.is_confirmed(ghost_id));
    let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
    assert_eq!((ids[0][0], ids[10][1], ids[11][1]), (Some(0), None, None));
    assert!(ids.iter().all(|f| f[0] == Some(0)));
    // With min_hits = 1 the false positive is a (short) track of its own.
    let ids = track_sequence(&frames, &TrackerConfig { min_hits: 1, ..TrackerConfig::default() }).unwrap();
    assert_eq!((ids[10][1], ids[11][1]), (Some(1), Some(1)));
}
