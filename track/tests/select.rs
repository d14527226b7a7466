//! Property 5: `select_tracks` keeps the N best tracks by its rule and drops short or
//! low-scoring ones.

use potr3d_track::{select_tracks, summarize_tracks, to_frames2d, Detection, Keypoint2, SelectConfig, TrackError};
use std::collections::BTreeSet;

fn det(score: f32) -> Detection {
    Detection { keypoints: vec![Keypoint2 { x: 1.0, y: 2.0, score: 0.9 }], score, bbox: None, embedding: None }
}

/// (id, frames, score). Totals: 0 -> 9.0 (starts 0), 1 -> 10.0 (mean 0.5), 2 -> 3.0 (3 frames),
/// 3 -> 9.0 (starts 10, ties with 0), 4 -> 6.0 (mean 0.2).
const TRACKS: [(i64, std::ops::Range<usize>, f32); 5] =
    [(0, 0..10, 0.9), (1, 0..20, 0.5), (2, 5..8, 1.0), (3, 10..20, 0.9), (4, 0..30, 0.2)];

fn clip() -> (Vec<Vec<Detection>>, Vec<Vec<Option<i64>>>) {
    let mut frames = vec![Vec::new(); 30];
    let mut ids = vec![Vec::new(); 30];
    for (id, range, score) in TRACKS {
        for f in range {
            frames[f].push(det(score));
            ids[f].push(Some(id));
        }
    }
    // An unassigned detection in every frame.
    for f in 0..30 {
        frames[f].insert(0, det(0.05));
        ids[f].insert(0, None);
    }
    (frames, ids)
}

fn kept(ids: &[Vec<Option<i64>>]) -> BTreeSet<i64> {
    ids.iter().flatten().flatten().copied().collect()
}

#[test]
fn summaries() {
    let (frames, ids) = clip();
    let s = summarize_tracks(&frames, &ids).unwrap();
    assert_eq!(s.iter().map(|s| s.id).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
    assert_eq!((s[2].first_frame, s[2].last_frame, s[2].length), (5, 7, 3));
    assert!((s[1].total_score - 10.0).abs() < 1e-5 && (s[1].mean_score - 0.5).abs() < 1e-6);
}

#[test]
fn keeps_the_n_best_by_total_score_ties_to_the_earlier_start() {
    let (frames, ids) = clip();
    let sel = |cfg: SelectConfig| kept(&select_tracks(&frames, &ids, &cfg).unwrap());
    // Ranking: 1 (10.0), 0 (9.0, starts at 0), 3 (9.0, starts at 10), 4 (6.0), 2 (3.0).
    assert_eq!(sel(SelectConfig { max_tracks: Some(1), ..Default::default() }), BTreeSet::from([1]));
    assert_eq!(sel(SelectConfig { max_tracks: Some(2), ..Default::default() }), BTreeSet::from([0, 1]));
    assert_eq!(sel(SelectConfig { max_tracks: Some(3), ..Default::default() }), BTreeSet::from([0, 1, 3]));
    assert_eq!(sel(SelectConfig { max_tracks: Some(4), ..Default::default() }), BTreeSet::from([0, 1, 3, 4]));
    assert_eq!(sel(SelectConfig { max_tracks: Some(0), ..Default::default() }), BTreeSet::new());
    // Negative control: no limit keeps all five.
    assert_eq!(sel(SelectConfig::default()), BTreeSet::from([0, 1, 2, 3, 4]));
}

#[test]
fn drops_short_and_low_scoring_tracks_before_ranking() {
    let (frames, ids) = clip();
    let sel = |cfg: SelectConfig| kept(&select_tracks(&frames, &ids, &cfg).unwrap());
    assert_eq!(sel(SelectConfig { min_length: 4, ..Default::default() }), BTreeSet::from([0, 1, 3, 4]));
    assert_eq!(sel(SelectConfig { min_length: 3, ..Default::default() }), BTreeSet::from([0, 1, 2, 3, 4]));
    assert_eq!(sel(SelectConfig { min_length: 11, ..Default::default() }), BTreeSet::from([1, 4]));
    // Mean score 0.5 and 0.2 fall below 0.55: the slots go to 0 and 3.
    assert_eq!(sel(SelectConfig { max_tracks: Some(2), min_mean_score: 0.55, ..Default::default() }), BTreeSet::from([0, 3]));
    // Dropping happens first: the short track 2 does not take a slot.
    assert_eq!(sel(SelectConfig { max_tracks: Some(4), min_length: 5, min_mean_score: 0.0 }), BTreeSet::from([0, 1, 3, 4]));
}

#[test]
fn kept_assignments_are_untouched_and_dropped_ones_become_none() {
    let (frames, ids) = clip();
    let out = select_tracks(&frames, &ids, &SelectConfig { max_tracks: Some(2), ..Default::default() }).unwrap();
    for (a, b) in ids.iter().zip(&out) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            match x {
                Some(0) | Some(1) => assert_eq!(x, y),
                _ => assert_eq!(*y, None),
            }
        }
    }
}

#[test]
fn shape_errors_and_frames2d() {
    let (frames, ids) = clip();
    assert!(matches!(select_tracks(&frames[1..], &ids, &SelectConfig::default()), Err(TrackError::Input(_))));
    let mut twice = ids.clone();
    twice[5][1] = twice[5][2];
    assert!(matches!(summarize_tracks(&frames, &twice), Err(TrackError::Input(_))));
    let f2d = to_frames2d(&frames, &ids, 100).unwrap();
    assert_eq!(f2d.len(), 30);
    assert_eq!(f2d[0].frame, 100);
    assert_eq!(f2d[5].people.iter().map(|p| p.id).collect::<Vec<_>>(), vec![0, 1, 2, 4]);
    assert_eq!(f2d[5].people[0].keypoints, vec![[1.0, 2.0, 0.9]]);
}
