//! Config validation, input errors and the renormalisation of weights.

use potr3d_track::{Detection, Keypoint2, Motion, TrackError, Tracker, TrackerConfig, Weights, COCO17_SIGMAS};

fn person(x: f32, score: f32) -> Detection {
    let keypoints = (0..17).map(|i| Keypoint2 { x: x + (i % 3) as f32 * 20.0, y: 100.0 + i as f32 * 15.0, score: 0.9 }).collect();
    Detection { keypoints, score, bbox: None, embedding: None }
}

#[test]
fn defaults_are_documented_values() {
    let c = TrackerConfig::default();
    assert_eq!((c.high_score, c.low_score), (0.6, 0.1));
    assert_eq!(c.weights, Weights { iou: 0.3, oks: 0.3, appearance: 0.4 });
    assert_eq!((c.min_similarity_high, c.min_similarity_low), (0.3, 0.4));
    assert_eq!((c.max_lost_frames, c.min_hits), (30, 3));
    assert_eq!(c.motion, Motion::ConstantVelocity);
    assert_eq!((c.velocity_smoothing, c.embedding_momentum), (0.3, 0.9));
    assert_eq!((c.oks_sigmas.clone(), c.uniform_sigma, c.keypoint_threshold, c.bbox_margin), (None, 0.07, 0.3, 0.1));
    assert_eq!(COCO17_SIGMAS[0], 0.026);
    assert!(c.validate().is_ok());
}

#[test]
fn invalid_configs_are_refused() {
    let bad = [
        TrackerConfig { low_score: 0.7, ..Default::default() },
        TrackerConfig { weights: Weights { iou: 0.0, oks: 0.0, appearance: 0.0 }, ..Default::default() },
        TrackerConfig { weights: Weights { iou: -1.0, oks: 0.0, appearance: 0.0 }, ..Default::default() },
        TrackerConfig { min_hits: 0, ..Default::default() },
        TrackerConfig { min_similarity_high: 1.5, ..Default::default() },
        TrackerConfig { velocity_smoothing: 0.0, ..Default::default() },
        TrackerConfig { embedding_momentum: 1.0, ..Default::default() },
        TrackerConfig { oks_sigmas: Some(vec![0.1, -0.1]), ..Default::default() },
        TrackerConfig { high_score: f32::NAN, ..Default::default() },
    ];
    for c in bad {
        assert!(matches!(Tracker::new(c.clone()), Err(TrackError::Config(_))), "{c:?}");
    }
}

#[test]
fn input_errors() {
    let mut t = Tracker::new(TrackerConfig::default()).unwrap();
    t.update(5, &[person(0.0, 0.9)]).unwrap();
    assert!(matches!(t.update(5, &[]), Err(TrackError::FrameOrder { frame: 5, previous: 5 })));
    let mut short = person(0.0, 0.9);
    short.keypoints.truncate(15);
    assert!(matches!(t.update(6, &[short]), Err(TrackError::Detection { frame: 6, index: 0, .. })));
    let mut nan = person(0.0, 0.9);
    nan.keypoints[3].x = f32::NAN;
    assert!(matches!(t.update(7, &[person(0.0, 0.9), nan]), Err(TrackError::Detection { index: 1, .. })));
    let empty = Detection { keypoints: vec![], score: 0.9, bbox: None, embedding: None };
    let mut t = Tracker::new(TrackerConfig::default()).unwrap();
    assert!(t.update(0, &[empty]).is_err());
    // Wrong number of sigmas for the keypoint count.
    let mut t = Tracker::new(TrackerConfig { oks_sigmas: Some(vec![0.07; 15]), ..Default::default() }).unwrap();
    assert!(t.update(0, &[person(0.0, 0.9)]).is_err());
    // Embedding lengths must agree.
    let mut t = Tracker::new(TrackerConfig::default()).unwrap();
    let (mut a, mut b) = (person(0.0, 0.9), person(500.0, 0.9));
    a.embedding = Some(vec![1.0; 8]);
    b.embedding = Some(vec![1.0; 4]);
    assert!(t.update(0, &[a, b]).is_err());
}

#[test]
fn box_only_and_body15_detections_are_tracked() {
    // No keypoints at all: IoU (and appearance) only.
    let mut t = Tracker::new(TrackerConfig { min_hits: 1, ..Default::default() }).unwrap();
    for f in 0..10u64 {
        let d = |x: f32| Detection { keypoints: vec![], score: 0.9, bbox: Some([x + 3.0 * f as f32, 50.0, 80.0, 200.0]), embedding: None };
        let ids = t.update(f, &[d(0.0), d(400.0)]).unwrap();
        assert_eq!(ids, vec![Some(potr3d_track::TrackId(0)), Some(potr3d_track::TrackId(1))]);
    }
    // 15 keypoints: uniform sigma.
    let mut t = Tracker::new(TrackerConfig { min_hits: 1, ..Default::default() }).unwrap();
    for f in 0..10u64 {
        let mut d = person(2.0 * f as f32, 0.9);
        d.keypoints.truncate(15);
        assert_eq!(t.update(f, &[d]).unwrap(), vec![Some(potr3d_track::TrackId(0))]);
    }
}

#[test]
fn below_low_score_is_ignored_and_unmatched_low_score_gets_none() {
    let mut t = Tracker::new(TrackerConfig::default()).unwrap();
    // A low-score detection never starts a track.
    assert_eq!(t.update(0, &[person(0.0, 0.5), person(500.0, 0.05)]).unwrap(), vec![None, None]);
    let ids = t.update(1, &[person(0.0, 0.9)]).unwrap();
    assert!(ids[0].is_some());
}
