//! `potr3d.tracks2d.v1`, tracked 2D keypoints in: the file's types, the validated form every
//! lifter takes ([`Tracks2d`]), the whole-file reader and its [`Reader`] entry.

use super::error::{err, FormatError};
use super::tracks2d_check::{check_header, span_too_long, too_many_frames, FrameChecker};
use super::{Head, Input, Reader, MAX_FRAMES};
use crate::camera::{ImageSize, Intrinsics};
use crate::skeleton::{DetectorDefinitions, Keypoint2, Layout, BODY15, DETECTOR_TO_RIG};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const TRACKS2D_FORMAT: &str = "potr3d.tracks2d.v1";

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Tracks2dFile {
    pub format: String,
    pub image: ImageSize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<Intrinsics>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f32>,
    pub layout: Layout,
    pub frames: Vec<Frame2d>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Frame2d {
    pub frame: u64,
    pub people: Vec<Person2d>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Person2d {
    pub id: i64,
    /// `[x, y, score]` per keypoint, in pixels, score in [0, 1].
    pub keypoints: Vec<[f32; 3]>,
}

/// A validated tracks file, keypoints already in body15.
#[derive(Debug, Clone)]
pub struct Tracks2d {
    pub image: ImageSize,
    pub camera: Intrinsics,
    /// True when the file gave no camera and `Intrinsics::default_for` was used.
    pub camera_defaulted: bool,
    pub fps: f32,
    /// The map the reader applied to a detector's COCO-17 hips and shoulders
    /// (`DetectorDefinitions::IDENTITY` for keypoints taken as the file has them, as body15
    /// files are): the bone fit undoes it where it reads the 2D (`potr3d_core::bones`).
    pub definitions: DetectorDefinitions,
    /// Frames in increasing frame order.
    pub frames: Vec<TrackedFrame>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrackedFrame {
    pub frame: u64,
    pub people: Vec<TrackedPerson>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrackedPerson {
    pub id: i64,
    pub keypoints: Vec<Keypoint2>,
}

impl Tracks2d {
    /// Reads and validates a tracks file. `threshold` is the model's confidence threshold, used
    /// when COCO-17 face points are merged into the body15 head.
    pub fn read(path: &Path, threshold: f32) -> Result<Self, FormatError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| err(&name, "file", format!("cannot read: {e}")))?;
        Self::from_bytes(&bytes, &name, threshold)
    }

    pub fn from_bytes(bytes: &[u8], name: &str, threshold: f32) -> Result<Self, FormatError> {
        let text =
            std::str::from_utf8(bytes).map_err(|e| err(name, format!("byte {}", e.valid_up_to()), "the file is not valid UTF-8 text"))?;
        if text.trim().is_empty() {
            return Err(err(name, "file", "the file is empty"));
        }
        let file: Tracks2dFile = serde_json::from_str(text)
            .map_err(|e| err(name, format!("line {} column {}", e.line(), e.column()), format!("not a {TRACKS2D_FORMAT} file: {e}")))?;
        Self::validate(file, name, threshold)
    }

    pub fn validate(file: Tracks2dFile, name: &str, threshold: f32) -> Result<Self, FormatError> {
        Self::validate_with(file, name, threshold, DETECTOR_TO_RIG)
    }

    /// [`Tracks2d::validate`] with `definitions` as the map of COCO-17 hips and shoulders to
    /// body15's (`DetectorDefinitions::IDENTITY` keeps them as the file has them).
    pub fn validate_with(file: Tracks2dFile, name: &str, threshold: f32, definitions: DetectorDefinitions) -> Result<Self, FormatError> {
        let header = check_header(&file.format, file.image, file.camera, file.fps, name, applied_definitions(file.layout, definitions))?;
        if file.frames.len() > MAX_FRAMES {
            return Err(too_many_frames(name, file.frames.len()));
        }
        if file.frames.is_empty() {
            return Err(err(name, "frames", "the file has no frames"));
        }
        if let (Some(a), Some(b)) = (file.frames.first(), file.frames.last()) {
            if b.frame >= a.frame && b.frame - a.frame >= MAX_FRAMES as u64 {
                return Err(span_too_long(name, a.frame, b.frame));
            }
        }
        let mut checker = FrameChecker::with_definitions(file.layout, threshold, definitions);
        let mut frames = Vec::with_capacity(file.frames.len());
        for f in file.frames {
            frames.push(checker.check(f, name)?);
        }
        checker.check_end(name)?;
        let Tracks2dHeader { image, camera, camera_defaulted, fps, definitions } = header;
        Ok(Tracks2d { image, camera, camera_defaulted, fps, definitions, frames })
    }

    /// Everything but the frames.
    pub fn header(&self) -> Tracks2dHeader {
        Tracks2dHeader {
            image: self.image,
            camera: self.camera,
            camera_defaulted: self.camera_defaulted,
            fps: self.fps,
            definitions: self.definitions,
        }
    }

    pub fn joint_count(&self) -> usize {
        BODY15.len()
    }

    /// Back to the file format (layout body15, the camera made explicit).
    pub fn to_file(&self) -> Tracks2dFile {
        Tracks2dFile {
            format: TRACKS2D_FORMAT.into(),
            image: self.image,
            camera: Some(self.camera),
            fps: Some(self.fps),
            layout: Layout::Body15,
            frames: self
                .frames
                .iter()
                .map(|f| Frame2d {
                    frame: f.frame,
                    people: f
                        .people
                        .iter()
                        .map(|p| Person2d { id: p.id, keypoints: p.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect() })
                        .collect(),
                })
                .collect(),
        }
    }
}

/// A validated tracks file's fields other than the frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracks2dHeader {
    pub image: ImageSize,
    pub camera: Intrinsics,
    /// True when the file gave no camera and `Intrinsics::default_for` was used.
    pub camera_defaulted: bool,
    pub fps: f32,
    /// The map applied to the frames' hips and shoulders ([`Tracks2d::definitions`]).
    pub definitions: DetectorDefinitions,
}

/// The map a file of `layout` gets when read with `definitions`: COCO-17 keypoints are mapped,
/// body15 ones taken as they are.
pub(super) fn applied_definitions(layout: Layout, definitions: DetectorDefinitions) -> DetectorDefinitions {
    match layout {
        Layout::Coco17 => definitions,
        Layout::Body15 => DetectorDefinitions::IDENTITY,
    }
}

/// The [`Reader`] of `potr3d.tracks2d.v1` files. It is also what [`super::detect`] falls back
/// to, so a file no reader claims gets this reader's errors, which say what a potr3d input is.
pub struct Tracks2dReader;

impl Reader for Tracks2dReader {
    fn name(&self) -> &'static str {
        "tracks2d"
    }

    fn title(&self) -> &'static str {
        "potr3d.tracks2d.v1 files"
    }

    fn sniff(&self, head: &Head) -> bool {
        // An object that names the format near its start (a COCO object with "annotations" and
        // this name is a tracks file too).
        head.first == Some(b'{') && head.contains(TRACKS2D_FORMAT)
    }

    fn read(&self, bytes: &[u8], source_name: &str, threshold: f32) -> Result<Input, FormatError> {
        Tracks2d::from_bytes(bytes, source_name, threshold).map(Input::Tracked)
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{body15_person, file, one_frame_with};
    use super::super::MAX_PERSONS_PER_FRAME;
    use super::*;

    #[test]
    fn reads_a_valid_file_with_default_camera() {
        let text = file(&format!("{{\"frame\":0,\"people\":[{}]}},{{\"frame\":2,\"people\":[]}}", body15_person(7, 0.9)));
        let t = Tracks2d::from_bytes(text.as_bytes(), "t.json", 0.3).unwrap();
        assert!(t.camera_defaulted);
        assert_eq!(t.camera.cx, 320.0);
        assert_eq!(t.frames.len(), 2);
        assert_eq!(t.frames[0].people[0].keypoints[3].x, 103.0);
    }

    #[test]
    fn refuses_bad_inputs_naming_the_place() {
        let cases = [
            (file(&format!("{{\"frame\":3,\"people\":[]}},{{\"frame\":1,\"people\":[{}]}}", body15_person(1, 0.5))), "increasing order"),
            (file("{\"frame\":3,\"people\":[]},{\"frame\":3,\"people\":[]}"), "appears twice"),
            (file(&format!("{{\"frame\":0,\"people\":[{}]}}", body15_person(1, 1.5))), "score must be in [0, 1]"),
            (file(&format!("{{\"frame\":0,\"people\":[{},{}]}}", body15_person(1, 0.5), body15_person(1, 0.5))), "id 1 appears twice"),
            (file("{\"frame\":0,\"people\":[{\"id\":1,\"keypoints\":[[1,2,0.5]]}]}"), "1 keypoints, but layout Body15 has 15"),
            (file("").replace("640", "0"), "image.width"),
            ("{\"format\":\"potr3d.tracks2d.v1\"".to_string(), "line 1"),
            ("".to_string(), "empty"),
        ];
        for (text, want) in cases {
            let e = Tracks2d::from_bytes(text.as_bytes(), "bad.json", 0.3).unwrap_err().to_string();
            assert!(e.starts_with("bad.json: "), "{e}");
            assert!(e.contains(want), "expected {want:?} in {e:?}");
        }
        let e = Tracks2d::from_bytes(&[0xff, 0xfe, b'{'], "bin.json", 0.3).unwrap_err().to_string();
        assert!(e.contains("not valid UTF-8"), "{e}");
    }

    /// The error for `text`, checked to name the file.
    fn refused(text: &str) -> String {
        let e = Tracks2d::from_bytes(text.as_bytes(), "bad.json", 0.3).unwrap_err().to_string();
        assert!(e.starts_with("bad.json: "), "{e}");
        e
    }

    #[test]
    fn valid_file_control() {
        // The file every case below breaks in one place.
        assert!(Tracks2d::from_bytes(one_frame_with(&body15_person(1, 0.5)).as_bytes(), "ok.json", 0.3).is_ok());
    }

    #[test]
    fn nan_literal_is_refused() {
        let e = refused(&one_frame_with(&body15_person(1, 0.5).replacen("100", "NaN", 1)));
        assert!(e.contains("line 1 column") && e.contains("not a potr3d.tracks2d.v1 file"), "{e}");
    }

    #[test]
    fn infinite_coordinate_is_refused() {
        // 1e39 does not fit an f32: it would become infinity.
        let e = refused(&one_frame_with(&body15_person(1, 0.5).replacen("100", "1e39", 1)));
        assert!(e.contains("people[0] (id 1) keypoints[0]: coordinates must be finite, found (inf, 200)"), "{e}");
    }

    #[test]
    fn negative_score_is_refused() {
        let e = refused(&one_frame_with(&body15_person(1, -0.1)));
        assert!(e.contains("keypoints[0]: score must be in [0, 1], found -0.1"), "{e}");
    }

    #[test]
    fn unknown_layout_is_refused() {
        let e = refused(&one_frame_with(&body15_person(1, 0.5)).replace("body15", "mpii16"));
        assert!(e.contains("unknown variant `mpii16`"), "{e}");
    }

    #[test]
    fn coco17_with_body15_count_is_refused() {
        let e = refused(&one_frame_with(&body15_person(1, 0.5)).replace("\"body15\"", "\"coco17\""));
        assert!(e.contains("15 keypoints, but layout Coco17 has 17"), "{e}");
    }

    #[test]
    fn whitespace_only_file_is_empty() {
        assert!(refused(" \n\t ").contains("file: the file is empty"));
    }

    #[test]
    fn truncated_file_names_the_line() {
        let text = one_frame_with(&body15_person(1, 0.5));
        let e = refused(&text[..text.len() / 2]);
        assert!(e.contains("line 1 column") && e.contains("EOF"), "{e}");
    }

    #[test]
    fn no_frames_is_refused() {
        assert!(refused(&file("")).contains("frames: the file has no frames"));
    }

    #[test]
    fn zero_persons_is_refused() {
        let e = refused(&file("{\"frame\":0,\"people\":[]},{\"frame\":1,\"people\":[]}"));
        assert!(e.contains("frames: no person in any of the 2 frames"), "{e}");
    }

    #[test]
    fn zero_height_is_refused() {
        let e = refused(&one_frame_with(&body15_person(1, 0.5)).replace("480", "0"));
        assert!(e.contains("image.height: must be a size in pixels between 1 and 100000, found 0"), "{e}");
    }

    #[test]
    fn absurd_frame_span_is_refused_before_allocation() {
        // Two frames 10^19 apart: a dense timeline would need exabytes.
        let text =
            file(&format!("{{\"frame\":0,\"people\":[{}]}},{{\"frame\":18446744073709551615,\"people\":[]}}", body15_person(1, 0.5)));
        let e = refused(&text);
        assert!(e.contains("frames: frames 0 to 18446744073709551615 span more than the 1080000 frames"), "{e}");
    }

    #[test]
    fn too_many_persons_in_one_frame_is_refused() {
        let people: Vec<String> = (0..=MAX_PERSONS_PER_FRAME as i64).map(|i| body15_person(i, 0.5)).collect();
        let e = refused(&one_frame_with(&people.join(",")));
        assert!(e.contains("frames[0] (frame 0): 513 persons, more than the 512"), "{e}");
    }

    #[test]
    fn wrong_format_name_is_refused() {
        let e = refused(&one_frame_with(&body15_person(1, 0.5)).replace("potr3d.tracks2d.v1", "potr3d.tracks2d.v9"));
        assert!(e.contains("format: expected \"potr3d.tracks2d.v1\", found \"potr3d.tracks2d.v9\""), "{e}");
    }
}
