//! The checks of a `potr3d.tracks2d.v1` file, shared by the whole-file reader
//! ([`super::Tracks2d::validate`]) and the streaming one ([`super::stream_tracks2d`]), so that
//! both refuse the same files with the same words.

use super::error::{err, FormatError};
use super::tracks2d::{Frame2d, TrackedFrame, TrackedPerson, Tracks2dHeader, TRACKS2D_FORMAT};
use super::{MAX_FRAMES, MAX_PERSONS_PER_FRAME};
use crate::camera::{ImageSize, Intrinsics};
use crate::skeleton::{coco17_to_body15_with, DetectorDefinitions, Keypoint2, Layout, DETECTOR_TO_RIG};

/// The header checks of [`Tracks2d::validate`](super::Tracks2d::validate), in its order.
/// `definitions` is the map the frames get (`applied_definitions`), carried into the header.
pub(super) fn check_header(
    format: &str,
    image: ImageSize,
    camera: Option<Intrinsics>,
    fps: Option<f32>,
    name: &str,
    definitions: DetectorDefinitions,
) -> Result<Tracks2dHeader, FormatError> {
    if format != TRACKS2D_FORMAT {
        return Err(err(name, "format", format!("expected \"{TRACKS2D_FORMAT}\", found \"{format}\"")));
    }
    for (what, v) in [("image.width", image.width), ("image.height", image.height)] {
        if !(v.is_finite() && (1.0..=100_000.0).contains(&v)) {
            return Err(err(name, what, format!("must be a size in pixels between 1 and 100000, found {v}")));
        }
    }
    let (camera, camera_defaulted) = match camera {
        Some(c) => {
            for (what, v, positive) in
                [("camera.fx", c.fx, true), ("camera.fy", c.fy, true), ("camera.cx", c.cx, false), ("camera.cy", c.cy, false)]
            {
                if !v.is_finite() || (positive && v <= 0.0) {
                    return Err(err(name, what, format!("must be a finite{} number, found {v}", if positive { " positive" } else { "" })));
                }
            }
            (c, false)
        }
        None => (Intrinsics::default_for(image), true),
    };
    let fps = fps.unwrap_or(30.0);
    if !(fps.is_finite() && fps > 0.0) {
        return Err(err(name, "fps", format!("must be a positive number, found {fps}")));
    }
    Ok(Tracks2dHeader { image, camera, camera_defaulted, fps, definitions })
}

pub(super) fn too_many_frames(name: &str, count: usize) -> FormatError {
    err(name, "frames", format!("{count} frames is more than the {MAX_FRAMES} this tool accepts"))
}

pub(super) fn span_too_long(name: &str, first: u64, last: u64) -> FormatError {
    err(name, "frames", format!("frames {first} to {last} span more than the {MAX_FRAMES} frames this tool accepts"))
}

/// The per-frame checks of [`Tracks2d::validate`](super::Tracks2d::validate), one frame at a time in file order (shared by
/// the whole-file and the streaming reader, so both give the same errors).
pub(super) struct FrameChecker {
    layout: Layout,
    threshold: f32,
    /// The map from a detector's COCO-17 joints to body15's (COCO-17 layout only).
    definitions: DetectorDefinitions,
    /// Frames checked so far.
    pub(super) index: usize,
    previous: Option<u64>,
    anyone: bool,
}

impl FrameChecker {
    pub(super) fn new(layout: Layout, threshold: f32) -> Self {
        Self::with_definitions(layout, threshold, DETECTOR_TO_RIG)
    }

    pub(super) fn with_definitions(layout: Layout, threshold: f32, definitions: DetectorDefinitions) -> Self {
        FrameChecker { layout, threshold, definitions, index: 0, previous: None, anyone: false }
    }

    /// Checks frame `frames[self.index]` and converts it to body15.
    pub(super) fn check(&mut self, f: Frame2d, name: &str) -> Result<TrackedFrame, FormatError> {
        let fi = self.index;
        self.index += 1;
        if let Some(p) = self.previous {
            if f.frame == p {
                return Err(err(name, format!("frames[{fi}]"), format!("frame {} appears twice", f.frame)));
            }
            if f.frame < p {
                return Err(err(
                    name,
                    format!("frames[{fi}]"),
                    format!("frame {} comes after frame {p}: frames must be in increasing order", f.frame),
                ));
            }
        }
        self.previous = Some(f.frame);
        if f.people.len() > MAX_PERSONS_PER_FRAME {
            return Err(err(
                name,
                format!("frames[{fi}] (frame {})", f.frame),
                format!("{} persons, more than the {MAX_PERSONS_PER_FRAME} this tool accepts in one frame", f.people.len()),
            ));
        }
        let want = self.layout.keypoint_count();
        let mut people = Vec::with_capacity(f.people.len());
        for (pi, p) in f.people.into_iter().enumerate() {
            let place = format!("frames[{fi}] (frame {}) people[{pi}] (id {})", f.frame, p.id);
            if people.iter().any(|q: &TrackedPerson| q.id == p.id) {
                return Err(err(name, place, format!("id {} appears twice in this frame", p.id)));
            }
            if p.keypoints.len() != want {
                return Err(err(name, place, format!("{} keypoints, but layout {:?} has {want}", p.keypoints.len(), self.layout)));
            }
            let mut kps = Vec::with_capacity(want);
            for (ki, k) in p.keypoints.iter().enumerate() {
                if !k[0].is_finite() || !k[1].is_finite() {
                    return Err(err(
                        name,
                        format!("{place} keypoints[{ki}]"),
                        format!("coordinates must be finite, found ({}, {})", k[0], k[1]),
                    ));
                }
                if !(0.0..=1.0).contains(&k[2]) {
                    return Err(err(name, format!("{place} keypoints[{ki}]"), format!("score must be in [0, 1], found {}", k[2])));
                }
                kps.push(Keypoint2 { x: k[0], y: k[1], score: k[2] });
            }
            let keypoints = match self.layout {
                Layout::Body15 => kps,
                Layout::Coco17 => {
                    let arr: [Keypoint2; 17] = kps.try_into().expect("length checked above");
                    coco17_to_body15_with(&arr, self.threshold, self.definitions).to_vec()
                }
            };
            people.push(TrackedPerson { id: p.id, keypoints });
        }
        self.anyone |= !people.is_empty();
        Ok(TrackedFrame { frame: f.frame, people })
    }

    /// The check once every frame passed: someone is in some frame.
    pub(super) fn check_end(&self, name: &str) -> Result<(), FormatError> {
        if !self.anyone {
            return Err(err(name, "frames", format!("no person in any of the {} frames: nothing to lift", self.index)));
        }
        Ok(())
    }
}
