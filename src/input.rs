//! The inputs `potr3d lift` takes, wired from their parts: the format is recognised and read by
//! `potr3d_core::formats` (a `potr3d.tracks2d.v1` file, or what a 2D pose estimator writes: COCO
//! keypoint results, AlphaPose results), detections are tracked by `potr3d_track` when they carry no identities,
//! and the camera flags are applied here.

use anyhow::{bail, Context, Result};
use potr3d_core::camera::{CameraOverride, ImageSize, Intrinsics, DEFAULT_FOCAL_PX};
use potr3d_core::formats::{self, Head, Input, Reader, Tracks2d, Tracks2dFile, Tracks2dReader, TRACKS2D_FORMAT};
use std::path::Path;

/// The `--format` of `potr3d lift`: a file reader by name, or an OpenPose folder's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Reader(&'static str),
    OpenPose(formats::OpenPoseLayout),
}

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
    if path.is_dir() {
        return Ok(true);
    }
    let head = Head::read(path).with_context(|| format!("{}: file: cannot read", path.display()))?;
    Ok(formats::detect(&head).name() != Tracks2dReader.name())
}

/// Reads `path` in whichever format [`formats::detect`] finds, tracks detections that need it,
/// and applies the camera flags; `threshold` is the model's confidence threshold.
pub fn read_input(path: &Path, camera: &CameraFlags, threshold: f32, format: Option<Format>) -> Result<(Tracks2d, InputKind)> {
    let name = path.display().to_string();
    let (detections, title) = if path.is_dir() {
        let layout = match format {
            None => None,
            Some(Format::OpenPose(l)) => Some(l),
            Some(Format::Reader(r)) => bail!("{name}: a folder (OpenPose, one JSON file per frame), not a {r} file"),
        };
        let folder = formats::read_openpose_folder(path, layout)?;
        println!(
            "OpenPose folder: {} files, layout {} ({})",
            folder.files,
            folder.layout.name(),
            if folder.layout_detected { "told from the content; --format openpose-... forces one" } else { "given" }
        );
        (folder.detections, "OpenPose keypoints")
    } else {
        let bytes = std::fs::read(path).with_context(|| format!("{}: file: cannot read", path.display()))?;
        let reader = match format {
            None => formats::detect(&Head::of(&bytes)),
            Some(Format::Reader(r)) => formats::reader_by_name(r).with_context(|| format!("no reader {r}"))?,
            Some(Format::OpenPose(_)) => bail!("{name}: OpenPose writes a folder of JSON files (one per frame); give the folder"),
        };
        match reader.read(&bytes, &name, threshold)? {
            Input::Tracked(mut tracks) => {
                if let Some(o) = camera.camera {
                    tracks.camera = o.apply(tracks.image, tracks.camera);
                    tracks.camera_defaulted = false;
                }
                return Ok((tracks, InputKind::Tracks2d));
            }
            Input::Detections(d) => (d, reader.title()),
        }
    };
    // Detections carry no camera: the flags give it.
    let Some(image) = camera.image_size else {
        bail!("{name}: {title} carry no image size: give --image-size WIDTHxHEIGHT");
    };
    if detections.frames.is_empty() {
        bail!("{name}: no person detections in the file");
    }
    let tracked = potr3d_track::track_detections(&detections, &potr3d_track::TrackerConfig::default())
        .with_context(|| format!("{name}: tracking"))?;
    let centred = Intrinsics { fx: DEFAULT_FOCAL_PX, fy: DEFAULT_FOCAL_PX, cx: image.width / 2.0, cy: image.height / 2.0 };
    let intrinsics = camera.camera.map_or(centred, |o| o.apply(image, centred));
    let kind = InputKind::Detections {
        title,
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
