//! Any input file to tracks: the format is recognised and read by `potr3d_core::formats` (a
//! `potr3d.tracks2d.v1` file, or what a 2D pose estimator writes: COCO keypoint results,
//! AlphaPose results, MMPose predictions, an OpenPose folder), detections are tracked here when
//! they carry no identities ([`crate::track_detections`]), and the user's camera is applied.

use crate::track_detections;
use potr3d_core::camera::{CameraOverride, ImageSize, Intrinsics, DEFAULT_FOCAL_PX};
use potr3d_core::formats::FormatError;
use potr3d_core::formats::{self, Head, Input, Reader, Tracks2d, Tracks2dFile, Tracks2dReader, TRACKS2D_FORMAT};
use potr3d_core::skeleton::DetectorDefinitions;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error("{0}")]
    Invalid(String),
}

type Result<T> = std::result::Result<T, InputError>;

fn invalid(m: String) -> InputError {
    InputError::Invalid(m)
}

/// The `--format` of `potr3d lift`: a file reader by name, or an OpenPose folder's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Reader(&'static str),
    OpenPose(formats::OpenPoseLayout),
}

/// The camera given by the user (`--image-size`, and `--focal`, `--camera` or `--fov`).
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
        /// How the layout was found, for folders whose files do not say it (OpenPose).
        layout_note: Option<String>,
    },
}

/// Whether `potr3d lift` reads `path` whole: true for every input but a tracks2d file (a
/// detector's output), which is streamed. Only the head of the file is read.
pub fn is_read_whole(path: &Path) -> Result<bool> {
    if path.is_dir() {
        return Ok(true);
    }
    let head = Head::read(path).map_err(|e| invalid(format!("{}: file: cannot read: {e}", path.display())))?;
    Ok(formats::detect(&head).name() != Tracks2dReader.name())
}

/// Reads `path` in whichever format [`formats::detect`] finds, tracks detections that need it,
/// and applies the camera flags; `threshold` is the model's confidence threshold, `definitions`
/// the map of a detector's COCO-17 hips and shoulders to body15's (`DETECTOR_TO_RIG`, or
/// `DetectorDefinitions::IDENTITY` for `--keep-detector-joints`).
pub fn read_input(
    path: &Path,
    camera: &CameraFlags,
    definitions: DetectorDefinitions,
    threshold: f32,
    format: Option<Format>,
) -> Result<(Tracks2d, InputKind)> {
    let name = path.display().to_string();
    let (detections, title, layout_note) = if path.is_dir() {
        let layout = match format {
            None => None,
            Some(Format::OpenPose(l)) => Some(l),
            Some(Format::Reader(r)) => {
                return Err(invalid(format!("{name}: a folder (OpenPose, one JSON file per frame), not a {r} file")))
            }
        };
        let folder = formats::read_openpose_folder(path, layout)?;
        let note = format!(
            "OpenPose folder: {} files, layout {} ({})",
            folder.files,
            folder.layout.name(),
            if folder.layout_detected { "told from the content; --format openpose-... forces one" } else { "given" }
        );
        (folder.detections, "OpenPose keypoints", Some(note))
    } else {
        let bytes = std::fs::read(path).map_err(|e| invalid(format!("{}: file: cannot read: {e}", path.display())))?;
        let reader = match format {
            None => formats::detect(&Head::of(&bytes)),
            Some(Format::Reader(r)) => formats::reader_by_name(r).ok_or_else(|| invalid(format!("no reader {r}")))?,
            Some(Format::OpenPose(_)) => {
                return Err(invalid(format!("{name}: OpenPose writes a folder of JSON files (one per frame); give the folder")))
            }
        };
        match reader.read(&bytes, &name, threshold)? {
            Input::Tracked(mut tracks) => {
                if let Some(o) = camera.camera {
                    tracks.camera = o.apply(tracks.image, tracks.camera);
                    tracks.camera_defaulted = false;
                }
                return Ok((tracks, InputKind::Tracks2d));
            }
            Input::Detections(d) => (d, reader.title(), None),
        }
    };
    // Detections carry no camera: the flags give it.
    let Some(image) = camera.image_size else {
        return Err(invalid(format!("{name}: {title} carry no image size: give --image-size WIDTHxHEIGHT")));
    };
    if detections.frames.is_empty() {
        return Err(invalid(format!("{name}: no person detections in the file")));
    }
    let tracked = track_detections(&detections, &crate::TrackerConfig::default()).map_err(|e| invalid(format!("{name}: tracking: {e}")))?;
    let centred = Intrinsics { fx: DEFAULT_FOCAL_PX, fy: DEFAULT_FOCAL_PX, cx: image.width / 2.0, cy: image.height / 2.0 };
    let intrinsics = camera.camera.map_or(centred, |o| o.apply(image, centred));
    let kind = InputKind::Detections {
        title,
        detections: detections.count(),
        tracked: tracked.by_tracker,
        tracks: tracked.track_count(),
        skipped_categories: detections.skipped.other_categories,
        skipped_empty: detections.skipped.empty,
        clamped_scores: detections.skipped.clamped_scores,
        layout_note,
    };
    let file = Tracks2dFile {
        format: TRACKS2D_FORMAT.into(),
        image,
        camera: Some(intrinsics),
        fps: None,
        layout: detections.layout,
        frames: tracked.frames,
    };
    let mut tracks = Tracks2d::validate_with(file, &name, threshold, definitions)?;
    tracks.camera_defaulted = camera.camera.is_none();
    Ok((tracks, kind))
}
