//! The inputs `potr3d lift` takes, wired from their parts: the format is recognised and read by
//! `potr3d_core::formats` (a `potr3d.tracks2d.v1` file, or what a 2D pose estimator writes: COCO
//! keypoint results, AlphaPose results), detections are tracked by `potr3d_track` when they carry no identities,
//! and the camera flags are applied here.

use anyhow::{bail, Context, Result};
use potr3d_core::camera::{CameraOverride, ImageSize, Intrinsics, DEFAULT_FOCAL_PX};
use potr3d_core::formats::{self, Head, Input, Reader, Tracks2d, Tracks2dFile, Tracks2dReader, TRACKS2D_FORMAT};
use std::path::Path;

/// Camera flags of `potr3d lift`.
#[derive(Debug, Clone, Default)]
pub struct CameraFlags {
    pub image_size: Option<ImageSize>,
    /// --focal, --camera or --fov.
    pub camera: Option<CameraOverride>,
}

/// How the input was read, for the user.
#[derive(Debug, Clone)]
pub enum InputKind {
    Tracks2d,
    /// A detector's output ("COCO results", "AlphaPose results"), tracked here when it had no ids.
    Detections {
        title: &'static str,
        detections: usize,
        tracked: bool,
        tracks: usize,
        skipped_categories: usize,
        skipped_empty: usize,
        clamped_scores: usize,
    },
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

/// Whether `potr3d lift` reads `path` whole: true for every input but a tracks2d file (a
/// detector's output), which is streamed. Only the head of the file is read.
pub fn is_read_whole(path: &Path) -> Result<bool> {
    let head = Head::read(path).with_context(|| format!("{}: file: cannot read", path.display()))?;
    Ok(formats::detect(&head).name() != Tracks2dReader.name())
}

/// Reads `path` in whichever format [`formats::detect`] finds, tracks detections that need it,
/// and applies the camera flags; `threshold` is the model's confidence threshold.
pub fn read_input(path: &Path, camera: &CameraFlags, threshold: f32) -> Result<(Tracks2d, InputKind)> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: file: cannot read", path.display()))?;
    let name = path.display().to_string();
    let reader = formats::detect(&Head::of(&bytes));
    let detections = match reader.read(&bytes, &name, threshold)? {
        Input::Tracked(mut tracks) => {
            if let Some(o) = camera.camera {
                tracks.camera = o.apply(tracks.image, tracks.camera);
                tracks.camera_defaulted = false;
            }
            return Ok((tracks, InputKind::Tracks2d));
        }
        Input::Detections(d) => d,
    };
    // Detections carry no camera: the flags give it.
    let Some(image) = camera.image_size else {
        bail!("{name}: {} carry no image size: give --image-size WIDTHxHEIGHT", reader.title());
    };
    if detections.frames.is_empty() {
        bail!("{name}: no person detections in the file");
    }
    let tracked = potr3d_track::track_detections(&detections, &potr3d_track::TrackerConfig::default())
        .with_context(|| format!("{name}: tracking"))?;
    let centred = Intrinsics { fx: DEFAULT_FOCAL_PX, fy: DEFAULT_FOCAL_PX, cx: image.width / 2.0, cy: image.height / 2.0 };
    let intrinsics = camera.camera.map_or(centred, |o| o.apply(image, centred));
    let kind = InputKind::Detections {
        title: reader.title(),
        detections: detections.count(),
        tracked: tracked.by_tracker,
        tracks: tracked.track_count(),
        skipped_categories: detections.skipped.other_categories,
        skipped_empty: detections.skipped.all_zero,
        clamped_scores: detections.skipped.clamped_scores,
    };
    let file = Tracks2dFile {
        format: TRACKS2D_FORMAT.into(),
        image,
        camera: Some(intrinsics),
        fps: None,
        layout: detections.layout,
        frames: tracked.frames,
    };
    let mut tracks = Tracks2d::validate(file, &name, threshold)?;
    tracks.camera_defaulted = camera.camera.is_none();
    Ok((tracks, kind))
}
