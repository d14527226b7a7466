//! Property 2: the order of detections within a frame, and low-score spurious detections,
//! change nothing for the other detections.

mod common;

use common::*;
use potr3d_core::rng::Rng;
use potr3d_track::{track_sequence, Detection, Keypoint2, TrackId, Tracker, TrackerConfig};

struct Scene {
    frames: Vec<Vec<Detection>>,
    /// Per detection: true for spurious low-score ones (score below `high_score`).
    spurious: Vec<Vec<bool>>,
}

/// Six walkers with random speeds, sizes and directions, some detections dropped, some
/// low-score frames, embeddings on half of the people, boxes given for some detections, plus
/// spurious low-score detections (some below `low_score`) in a strip where nobody walks.
fn scene(seed: u64, frames: usize) -> Scene {
    let mut rng = Rng::new(seed);
    let walkers: Vec<Walker> = (0..6)
        .map(|i| {
            let dir = if i % 2 == 0 { 1.0 } else { -1.0 };
            let x0 = if dir > 0.0 { rng.range(0.0, 600.0) } else { rng.range(1300.0, 1900.0) } as f32;
            let (v, top, h) = (dir * rng.range(1.0, 8.0) as f32, rng.range(50.0, 350.0) as f32, rng.range(150.0, 400.0) as f32);
            Walker::new(&mut rng, x0, v, top, h)
        })
        .collect();
    let mut out = Scene { frames: Vec::new(), spurious: Vec::new() };
    for t in 0..frames {
        let mut dets = Vec::new();
        let mut spur = Vec::new();
        for (i, w) in walkers.iter().enumerate() {
            if rng.bernoulli(0.08) {
                continue; // missed by the detector
            }
            let low = rng.bernoulli(0.1);
            let o = DetOpts {
                score: if low { rng.range(0.15, 0.55) as f32 } else { rng.range(0.6, 1.0) as f32 },
                with_bbox: rng.bernoulli(0.5),
                with_embedding: i % 2 == 0,
                ..DetOpts::default()
            };
            dets.push(detect(&mut rng, w, t, o));
            spur.push(false);
        }
        for _ in 0..rng.below(4) {
            let (x, y) = (rng.range(0.0, 1900.0) as f32, rng.range(980.0, 1060.0) as f32);
            let keypoints = (0..17)
                .map(|_| {
                    let (dx, dy) = (rng.range(0.0, 20.0) as f32, rng.range(0.0, 15.0) as f32);
                    Keypoint2 { x: x + dx, y: y + dy, score: 0.5 }
                })
                .collect();
            dets.push(Detection { keypoints, score: rng.range(0.0, 0.5) as f32, bbox: None, embedding: None });
            spur.push(true);
        }
        out.frames.push(dets);
        out.spurious.push(spur);
    }
    out
}

fn shuffled<T: Clone>(rng: &mut Rng, v: &[T]) -> (Vec<T>, Vec<usize>) {
    let mut perm: Vec<usize> = (0..v.len()).collect();
    for i in (1..perm.len()).rev() {
        perm.swap(i, rng.below(i + 1));
    }
    (perm.iter().map(|&p| v[p].clone()).collect(), perm)
}

/// Runs the online tracker (raw ids, tentative tracks included).
fn online(frames: &[Vec<Detection>]) -> Vec<Vec<Option<TrackId>>> {
    let mut t = Tracker::new(TrackerConfig::default()).unwrap();
    frames.iter().enumerate().map(|(f, d)| t.update(f as u64, d).unwrap()).collect()
}

#[test]
fn shuffling_detections_gives_identical_ids() {
    for seed in 1..=5 {
        let s = scene(seed, 150);
        let base = track_sequence(&s.frames, &TrackerConfig::default()).unwrap();
        let base_online = online(&s.frames);
        let distinct: std::collections::BTreeSet<i64> = base.iter().flatten().flatten().copied().collect();
        assert!(distinct.len() >= 5, "seed {seed}: the scene should have several tracks, got {distinct:?}");

        let mut rng = Rng::stream(seed, 7);
        let mut frames = Vec::new();
        let mut perms = Vec::new();
        for f in &s.frames {
            let (d, p) = shuffled(&mut rng, f);
            frames.push(d);
            perms.push(p);
        }
        let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
        let ids_online = online(&frames);
        // Negative control: the raw outputs differ, so the shuffle did change the input.
        assert_ne!(ids, base, "seed {seed}: shuffling changed nothing, the test would be vacuous");
        for (f, p) in perms.iter().enumerate() {
            for (k, &orig) in p.iter().enumerate() {
                assert_eq!(ids[f][k], base[f][orig], "seed {seed} frame {f}");
                assert_eq!(ids_online[f][k], base_online[f][orig], "seed {seed} frame {f} (online)");
            }
        }
    }
}

#[test]
fn removing_spurious_low_score_detections_changes_nothing_else() {
    for seed in 1..=5 {
        let s = scene(seed, 150);
        let cfg = TrackerConfig::default();
        let base = track_sequence(&s.frames, &cfg).unwrap();
        let n_spurious: usize = s.spurious.iter().flatten().filter(|x| **x).count();
        assert!(n_spurious > 50, "seed {seed}: only {n_spurious} spurious detections");
        // Spurious detections never get an id here (none is near a track).
        for (f, sp) in s.spurious.iter().enumerate() {
            for (k, &is) in sp.iter().enumerate() {
                if is {
                    assert_eq!(base[f][k], None);
                }
            }
        }
        let kept: Vec<Vec<Detection>> = s
            .frames
            .iter()
            .zip(&s.spurious)
            .map(|(f, sp)| f.iter().zip(sp).filter(|(_, s)| !**s).map(|(d, _)| d.clone()).collect())
            .collect();
        let ids = track_sequence(&kept, &cfg).unwrap();
        let ids_online = online(&kept);
        let base_online = online(&s.frames);
        for (f, sp) in s.spurious.iter().enumerate() {
            let expected: Vec<Option<i64>> = base[f].iter().zip(sp).filter(|(_, s)| !**s).map(|(id, _)| *id).collect();
            assert_eq!(ids[f], expected, "seed {seed} frame {f}");
            let expected: Vec<Option<TrackId>> = base_online[f].iter().zip(sp).filter(|(_, s)| !**s).map(|(id, _)| *id).collect();
            assert_eq!(ids_online[f], expected, "seed {seed} frame {f} (online)");
        }
    }
}

#[test]
fn removing_a_real_detection_only_affects_that_detection() {
    // Dropping one real detection in the middle of a track leaves every other detection's id
    // unchanged: the track is lost for a frame and re-identified by the next high-score
    // detection. (Were the next detection low-score it would stay unmatched, as in ByteTrack:
    // the low-score stage only considers tracks matched in the previous frame.)
    let s = scene(3, 120);
    let cfg = TrackerConfig::default();
    let base = track_sequence(&s.frames, &cfg).unwrap();
    let mut tried = 0;
    for f in (40..80).step_by(7) {
        let next_high =
            |id: i64| (0..s.frames[f + 1].len()).any(|j| base[f + 1][j] == Some(id) && s.frames[f + 1][j].score >= cfg.high_score);
        let Some(k) = (0..s.frames[f].len()).find(|&k| base[f][k].is_some_and(next_high)) else { continue };
        tried += 1;
        let mut frames = s.frames.clone();
        frames[f].remove(k);
        let ids = track_sequence(&frames, &cfg).unwrap();
        for t in 0..frames.len() {
            let mut expected = base[t].clone();
            if t == f {
                expected.remove(k);
            }
            assert_eq!(ids[t], expected, "removed frame {f} detection {k}; frame {t}");
        }
    }
    assert!(tried >= 4);
}
