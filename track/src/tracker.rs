//! The online tracker and the whole-sequence function built on it.

use crate::config::{Motion, TrackerConfig};
use crate::detection::{canonical_cmp, cosine, iou, oks, unit, Detection, Prepared};
use crate::error::TrackError;
use crate::hungarian::hungarian;
use potr3d_core::skeleton::Keypoint2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// The identity of a track. A tracker hands ids out from 0 upwards in order of track birth
/// (within a frame, in the canonical detection order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct TrackId(pub i64);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Born less than `min_hits` frames ago; dropped at its first miss.
    Tentative,
    /// Confirmed and matched in the last update.
    Tracked,
    /// Confirmed, missed since `last_frame`; kept for re-identification.
    Lost,
}

#[derive(Debug, Clone)]
struct Track {
    id: i64,
    state: State,
    hits: u32,
    last_frame: u64,
    bbox: [f32; 4],
    keypoints: Vec<Keypoint2>,
    /// Box centre displacement per frame.
    velocity: Option<[f32; 2]>,
    /// Unit-norm appearance (moving average of high-score detections' embeddings).
    embedding: Option<Vec<f32>>,
}

/// A track's predicted box and pose at the frame being matched.
struct Predicted {
    bbox: [f32; 4],
    keypoints: Vec<Keypoint2>,
}

/// ByteTrack-style online tracker. Per [`Tracker::update`]:
///
/// 1. lost tracks missing for more than `max_lost_frames` frames are dropped, and every track
///    is predicted to the frame (see [`Motion`]);
/// 2. high-score detections (`score >= high_score`) are matched to all live tracks (tentative,
///    tracked and lost, so a lost track is re-identified here) by optimal (Hungarian)
///    assignment on the combined similarity (IoU, OKS and appearance, renormalised over the
///    available terms), keeping only pairs with similarity `>= min_similarity_high`;
/// 3. low-score detections (`low_score <= score < high_score`) are matched the same way to the
///    confirmed tracks that were tracked in the previous update and are still unmatched,
///    on IoU and OKS only, with `min_similarity_low`;
/// 4. unmatched high-score detections start tentative tracks; unmatched tentative tracks are
///    dropped and unmatched tracked ones become lost.
///
/// The assignment maximises the sum of `similarity - min_similarity` over matched pairs (as
/// ByteTrack's thresholded linear assignment does). Detections are put in a canonical order and
/// tracks in id order before the similarity matrix is built, so the result does not depend on
/// the order of the input and ties resolve deterministically.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    next_id: i64,
    last_frame: Option<u64>,
    keypoint_count: Option<usize>,
    embedding_dim: Option<usize>,
    sigmas: Vec<f32>,
    confirmed: BTreeSet<i64>,
}

impl Tracker {
    /// A tracker with no tracks; fails if the config is invalid.
    pub fn new(cfg: TrackerConfig) -> Result<Self, TrackError> {
        cfg.validate()?;
        Ok(Tracker {
            cfg,
            tracks: Vec::new(),
            next_id: 0,
            last_frame: None,
            keypoint_count: None,
            embedding_dim: None,
            sigmas: Vec::new(),
            confirmed: BTreeSet::new(),
        })
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Whether the track has ever been confirmed (`min_hits` matches in a row from its birth).
    /// Ids returned by [`Tracker::update`] include tentative tracks, which may be dropped before
    /// they are confirmed; [`track_sequence`] keeps confirmed tracks only.
    pub fn is_confirmed(&self, id: TrackId) -> bool {
        self.confirmed.contains(&id.0)
    }

    /// Tracks one frame. `frame` must increase from call to call (gaps are allowed and count as
    /// frames without detections). Returns, for each detection in the caller's order, the id
    /// of the track it was assigned to or started (tentative tracks included, see
    /// [`Tracker::is_confirmed`]); `None` for detections below `low_score` and for unmatched
    /// low-score detections. On error the tracker is left as it was.
    pub fn update(&mut self, frame: u64, detections: &[Detection]) -> Result<Vec<Option<TrackId>>, TrackError> {
        if let Some(previous) = self.last_frame {
            if frame <= previous {
                return Err(TrackError::FrameOrder { frame, previous });
            }
        }
        self.check(frame, detections)?;
        self.last_frame = Some(frame);

        let cfg = &self.cfg;
        let mut prepared: Vec<Prepared> = detections
            .iter()
            .enumerate()
            .map(|(index, d)| Prepared {
                index,
                score: d.score,
                bbox: d.effective_bbox(cfg).expect("checked: a box or keypoints"),
                keypoints: &d.keypoints,
                embedding: d.embedding.as_deref().and_then(unit),
            })
            .collect();
        prepared.sort_by(canonical_cmp);
        let high: Vec<usize> = (0..prepared.len()).filter(|&p| prepared[p].score >= cfg.high_score).collect();
        let low: Vec<usize> =
            (0..prepared.len()).filter(|&p| prepared[p].score >= cfg.low_score && prepared[p].score < cfg.high_score).collect();

        // 1. Expire lost tracks, predict the others.
        let max_lost = cfg.max_lost_frames as u64;
        self.tracks.retain(|t| !(t.state == State::Lost && frame - t.last_frame - 1 > max_lost));
        let predicted: Vec<Predicted> = self.tracks.iter().map(|t| predict(t, frame, cfg.motion)).collect();

        // 2. High-score detections against every live track.
        let mut track_match: Vec<Option<(usize, bool)>> = vec![None; self.tracks.len()]; // (prepared idx, high)
        let mut det_matched = vec![false; prepared.len()];
        let rows: Vec<usize> = (0..self.tracks.len()).collect();
        for (r, c) in self.assign(&rows, &predicted, &prepared, &high, true, cfg.min_similarity_high) {
            let p = high[c];
            track_match[rows[r]] = Some((p, true));
            det_matched[p] = true;
        }

        // 3. Low-score detections against tracks tracked last time and still unmatched.
        let rows: Vec<usize> =
            (0..self.tracks.len()).filter(|&t| track_match[t].is_none() && self.tracks[t].state == State::Tracked).collect();
        for (r, c) in self.assign(&rows, &predicted, &prepared, &low, false, cfg.min_similarity_low) {
            let p = low[c];
            track_match[rows[r]] = Some((p, false));
            det_matched[p] = true;
        }

        // 4. Update matched tracks, start new ones, age the rest.
        let mut out: Vec<Option<TrackId>> = vec![None; detections.len()];
        let (motion_alpha, momentum, min_hits) = (self.cfg.velocity_smoothing, self.cfg.embedding_momentum, self.cfg.min_hits);
        for (t, m) in self.tracks.iter_mut().zip(&track_match) {
            match m {
                Some((p, is_high)) => {
                    let d = &prepared[*p];
                    observe(t, frame, d, *is_high, motion_alpha, momentum);
                    t.hits += 1;
                    t.state = match t.state {
                        State::Tentative if t.hits < min_hits => State::Tentative,
                        _ => State::Tracked,
                    };
                    out[d.index] = Some(TrackId(t.id));
                }
                None => {
                    t.hits = 0;
                    if t.state == State::Tracked {
                        t.state = State::Lost;
                    }
                }
            }
        }
        self.tracks.retain(|t| !(t.state == State::Tentative && t.hits == 0));
        for t in &self.tracks {
            if t.state == State::Tracked {
                self.confirmed.insert(t.id);
            }
        }
        for (p, d) in prepared.iter().enumerate() {
            if det_matched[p] || d.score < self.cfg.high_score {
                continue;
            }
            let id = self.next_id;
            self.next_id += 1;
            let state = if min_hits <= 1 { State::Tracked } else { State::Tentative };
            if state == State::Tracked {
                self.confirmed.insert(id);
            }
            self.tracks.push(Track {
                id,
                state,
                hits: 1,
                last_frame: frame,
                bbox: d.bbox,
                keypoints: d.keypoints.to_vec(),
                velocity: None,
                embedding: d.embedding.clone(),
            });
            out[d.index] = Some(TrackId(id));
        }
        Ok(out)
    }

    fn check(&mut self, frame: u64, detections: &[Detection]) -> Result<(), TrackError> {
        let fail = |index: usize, problem: String| Err(TrackError::Detection { frame, index, problem });
        let (mut k, mut e) = (self.keypoint_count, self.embedding_dim);
        for (i, d) in detections.iter().enumerate() {
            if let Some(p) = d.problem() {
                return fail(i, p);
            }
            match k {
                Some(k) if k != d.keypoints.len() => {
                    return fail(i, format!("{} keypoints, but earlier detections have {k}", d.keypoints.len()));
                }
                None => k = Some(d.keypoints.len()),
                _ => {}
            }
            if let Some(emb) = &d.embedding {
                match e {
                    Some(e) if e != emb.len() => {
                        return fail(i, format!("embedding of length {}, but earlier ones have {e}", emb.len()));
                    }
                    None => e = Some(emb.len()),
                    _ => {}
                }
            }
        }
        if self.keypoint_count.is_none() {
            if let Some(k) = k {
                self.sigmas = self.cfg.sigmas_for(k).map_err(|p| TrackError::Detection { frame, index: 0, problem: p })?;
            }
        }
        self.keypoint_count = k;
        self.embedding_dim = e;
        Ok(())
    }

    /// Optimal assignment of the detections `cols` (indices into `prepared`) to the tracks
    /// `rows` (indices into `self.tracks`); returns (position in `rows`, position in `cols`)
    /// pairs whose similarity reaches `min_sim`.
    #[allow(clippy::too_many_arguments)]
    fn assign(
        &self,
        rows: &[usize],
        predicted: &[Predicted],
        prepared: &[Prepared],
        cols: &[usize],
        appearance: bool,
        min_sim: f32,
    ) -> Vec<(usize, usize)> {
        if rows.is_empty() || cols.is_empty() {
            return Vec::new();
        }
        let sim: Vec<Vec<f32>> = rows
            .iter()
            .map(|&t| cols.iter().map(|&c| self.similarity(&self.tracks[t], &predicted[t], &prepared[c], appearance)).collect())
            .collect();
        // Matching a pair gains (sim - min_sim); a pair below min_sim costs the same as no match.
        // The tiny constant makes a pair exactly at min_sim strictly better than no match.
        let cost: Vec<Vec<f64>> =
            sim.iter().map(|r| r.iter().map(|&s| if s >= min_sim { -((s - min_sim) as f64 + 1e-9) } else { 0.0 }).collect()).collect();
        hungarian(&cost).into_iter().enumerate().filter_map(|(r, c)| c.map(|c| (r, c))).filter(|&(r, c)| sim[r][c] >= min_sim).collect()
    }

    /// The combined similarity in [0, 1]: weighted mean over the available terms (IoU always;
    /// OKS when a keypoint is confident in both; appearance when `appearance` is set and both
    /// have an embedding).
    fn similarity(&self, track: &Track, pred: &Predicted, det: &Prepared, appearance: bool) -> f32 {
        let w = self.cfg.weights;
        let mut num = w.iou * iou(&pred.bbox, &det.bbox);
        let mut den = w.iou;
        let area = |b: &[f32; 4]| b[2] * b[3];
        if let Some(o) = oks(&pred.keypoints, det.keypoints, area(&pred.bbox), area(&det.bbox), &self.sigmas, self.cfg.keypoint_threshold) {
            num += w.oks * o;
            den += w.oks;
        }
        if appearance {
            if let (Some(a), Some(b)) = (&track.embedding, &det.embedding) {
                num += w.appearance * cosine(a, b);
                den += w.appearance;
            }
        }
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    }
}

fn predict(t: &Track, frame: u64, motion: Motion) -> Predicted {
    let shift = match (motion, t.velocity) {
        (Motion::ConstantVelocity, Some(v)) => {
            let dt = (frame - t.last_frame) as f32;
            [v[0] * dt, v[1] * dt]
        }
        _ => [0.0, 0.0],
    };
    let b = t.bbox;
    Predicted {
        bbox: [b[0] + shift[0], b[1] + shift[1], b[2], b[3]],
        keypoints: t.keypoints.iter().map(|k| Keypoint2 { x: k.x + shift[0], y: k.y + shift[1], score: k.score }).collect(),
    }
}

fn centre(b: &[f32; 4]) -> [f32; 2] {
    [b[0] + 0.5 * b[2], b[1] + 0.5 * b[3]]
}

fn observe(t: &mut Track, frame: u64, d: &Prepared, high: bool, alpha: f32, momentum: f32) {
    let dt = (frame - t.last_frame) as f32;
    let (c0, c1) = (centre(&t.bbox), centre(&d.bbox));
    let meas = [(c1[0] - c0[0]) / dt, (c1[1] - c0[1]) / dt];
    t.velocity = Some(match t.velocity {
        None => meas,
        Some(v) => [alpha * meas[0] + (1.0 - alpha) * v[0], alpha * meas[1] + (1.0 - alpha) * v[1]],
    });
    t.bbox = d.bbox;
    t.keypoints = d.keypoints.to_vec();
    t.last_frame = frame;
    if high {
        if let Some(e) = &d.embedding {
            t.embedding = match &t.embedding {
                None => Some(e.clone()),
                Some(old) => {
                    let mixed: Vec<f32> = old.iter().zip(e).map(|(a, b)| momentum * a + (1.0 - momentum) * b).collect();
                    unit(&mixed).or_else(|| Some(e.clone()))
                }
            };
        }
    }
}

/// Tracks a whole sequence: `frames[i]` are the detections of frame `i`. Returns, per frame and
/// per detection (in the caller's order), the track id, or `None` for ignored or unmatched
/// detections and for detections of tracks that were never confirmed (see
/// `TrackerConfig::min_hits`; a confirmed track keeps its tentative frames too). Ids are
/// renumbered 0, 1, 2, ... in order of the tracks' first frames.
pub fn track_sequence(frames: &[Vec<Detection>], cfg: &TrackerConfig) -> Result<Vec<Vec<Option<i64>>>, TrackError> {
    let mut tracker = Tracker::new(cfg.clone())?;
    let mut raw = Vec::with_capacity(frames.len());
    for (f, dets) in frames.iter().enumerate() {
        raw.push(tracker.update(f as u64, dets)?);
    }
    // Raw ids grow with birth order, so renumbering confirmed ids in increasing order numbers
    // them by first appearance.
    let renumber: std::collections::BTreeMap<i64, i64> = tracker.confirmed.iter().enumerate().map(|(n, &id)| (id, n as i64)).collect();
    Ok(raw.into_iter().map(|ids| ids.into_iter().map(|id| id.and_then(|id| renumber.get(&id.0).copied())).collect()).collect())
}
