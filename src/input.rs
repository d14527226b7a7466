//! The inputs `potr3d lift` takes: a `potr3d.tracks2d.v1` file, or the COCO keypoint results a
//! 2D pose estimator writes (tracked here when they carry no identities).

use anyhow::{bail, Context, Result};
use potr3d_core::camera::{ImageSize, Intrinsics, DEFAULT_FOCAL_PX};
use potr3d_core::coco::read_coco;
use potr3d_core::formats::{Tracks2d, Tracks2dFile, TRACKS2D_FORMAT};
use potr3d_core::skeleton::Layout;
use std::path::Path;

/// Camera flags of `potr3d lift`.
#[derive(Debug, Clone, Default)]
pub struct CameraFlags {
    pub image_size: Option<ImageSize>,
    pub focal: Option<f32>,
}

/// How the input was read, for the user.
#[derive(Debug, Clone)]
pub enum InputKind {
    Tracks2d,
    Coco { detections: usize, tracked: bool, tracks: usize, skipped_categories: usize, skipped_empty: usize },
}

/// Parses "1920x1080".
pub fn parse_image_size(s: &str) -> Result<ImageSize, String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("expected WIDTHxHEIGHT, found \"{s}\""))?;
    let parse = |v: &str| v.trim().parse::<f32>().ok().filter(|x| x.is_finite() && *x >= 1.0 && *x <= 100_000.0);
    match (parse(w), parse(h)) {
        (Some(width), Some(height)) => Ok(ImageSize { width, height }),
        _ => Err(format!("expected WIDTHxHEIGHT in pixels, found \"{s}\"")),
    }
}

fn is_coco(bytes: &[u8]) -> bool {
    is_coco_probe(bytes.iter().find(|b| !b.is_ascii_whitespace()).copied(), bytes)
}

/// [`is_coco`] of a file from its first non-blank byte and its first 4096 bytes, without reading
/// the rest (`potr3d lift` streams tracks2d files).
pub fn is_coco_file(path: &Path) -> Result<bool> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).with_context(|| format!("{}: file: cannot read", path.display()))?;
    let mut probe = Vec::with_capacity(4096);
    (&mut f).take(4096).read_to_end(&mut probe).with_context(|| format!("{}: file: cannot read", path.display()))?;
    let mut first = probe.iter().find(|b| !b.is_ascii_whitespace()).copied();
    let mut chunk = vec![0u8; 64 << 10];
    while first.is_none() {
        let n = f.read(&mut chunk).with_context(|| format!("{}: file: cannot read", path.display()))?;
        if n == 0 {
            break;
        }
        first = chunk[..n].iter().find(|b| !b.is_ascii_whitespace()).copied();
    }
    Ok(is_coco_probe(first, &probe))
}

fn is_coco_probe(first: Option<u8>, bytes: &[u8]) -> bool {
    // A COCO results file is a JSON list (or an object with "annotations"); tracks2d is an
    // object with "format". Only the first non-blank byte and a cheap probe are looked at.
    match first {
        Some(b'[') => true,
        Some(b'{') => {
            let probe = &bytes[..bytes.len().min(4096)];
            let text = String::from_utf8_lossy(probe);
            text.contains("\"annotations\"") && !text.contains(TRACKS2D_FORMAT)
        }
        _ => false,
    }
}

/// Reads `path` as tracks2d or COCO results; `threshold` is the model's confidence threshold.
pub fn read_input(path: &Path, camera: &CameraFlags, threshold: f32) -> Result<(Tracks2d, InputKind)> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: file: cannot read", path.display()))?;
    if !is_coco(&bytes) {
        let mut tracks = Tracks2d::from_bytes(&bytes, &path.display().to_string(), threshold)?;
        if let Some(f) = camera.focal {
            tracks.camera.fx = f;
            tracks.camera.fy = f;
            tracks.camera_defaulted = false;
        }
        return Ok((tracks, InputKind::Tracks2d));
    }
    let (frames, skipped) = read_coco(path)?;
    let Some(image) = camera.image_size else {
        bail!("{}: COCO results carry no image size: give --image-size WIDTHxHEIGHT", path.display());
    };
    if frames.is_empty() {
        bail!("{}: no person detections in the file", path.display());
    }
    let detections: usize = frames.iter().map(|f| f.detections.len()).sum();
    let all_tracked = frames.iter().flat_map(|f| &f.detections).all(|d| d.track_id.is_some());
    let first = frames[0].frame;
    let frames2d = if all_tracked {
        frames
            .iter()
            .map(|f| potr3d_core::formats::Frame2d {
                frame: f.frame,
                people: f
                    .detections
                    .iter()
                    .map(|d| potr3d_core::formats::Person2d {
                        id: d.track_id.expect("checked"),
                        keypoints: d.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect(),
                    })
                    .collect(),
            })
            .collect()
    } else {
        let dets: Vec<Vec<potr3d_track::Detection>> = frames
            .iter()
            .map(|f| {
                f.detections
                    .iter()
                    .map(|d| potr3d_track::Detection {
                        keypoints: d.keypoints.to_vec(),
                        score: d.score,
                        bbox: d.bbox,
                        embedding: d.embedding.clone(),
                    })
                    .collect()
            })
            .collect();
        let ids = potr3d_track::track_sequence(&dets, &potr3d_track::TrackerConfig::default())
            .with_context(|| format!("{}: tracking", path.display()))?;
        potr3d_track::to_frames2d(&dets, &ids, first).with_context(|| format!("{}: tracking", path.display()))?
    };
    let tracks_count = {
        let mut ids: Vec<i64> = frames2d.iter().flat_map(|f: &potr3d_core::formats::Frame2d| f.people.iter().map(|p| p.id)).collect();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    };
    let focal = camera.focal.unwrap_or(DEFAULT_FOCAL_PX);
    let file = Tracks2dFile {
        format: TRACKS2D_FORMAT.into(),
        image,
        camera: Some(Intrinsics { fx: focal, fy: focal, cx: image.width / 2.0, cy: image.height / 2.0 }),
        fps: None,
        layout: Layout::Coco17,
        frames: frames2d,
    };
    let mut tracks = Tracks2d::validate(file, &path.display().to_string(), threshold)?;
    tracks.camera_defaulted = camera.focal.is_none();
    Ok((
        tracks,
        InputKind::Coco {
            detections,
            tracked: !all_tracked,
            tracks: tracks_count,
            skipped_categories: skipped.other_categories,
            skipped_empty: skipped.all_zero,
        },
    ))
}
