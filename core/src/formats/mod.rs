//! The files potr3d reads and writes, one module per format, and the one way inputs are read.
//!
//! Formats:
//! - `potr3d.tracks2d.v1` (tracked 2D keypoints in): the types and whole-file reader in
//!   `tracks2d`, the checks both its readers make in `tracks2d_check`, the one-pass reader
//!   (`stream_tracks2d`) in `tracks2d_stream` with its serde visitors in `tracks2d_visit`;
//! - COCO keypoint results, what 2D pose estimators write: [`coco`]; AlphaPose's results in its
//!   dialect of them (17 to 136 points, scores above 1, `box`, `idx`): [`alphapose`]; OpenPose
//!   output folders (one file per frame; BODY_25, BODY_25B, COCO-18): [`openpose`]; MMPose's
//!   `--save-predictions` files: [`mmpose`];
//! - `potr3d.poses3d.v1` (metric 3D joints out): `poses3d`; the same as CSV and as OpenSim TRC
//!   marker files: [`poses_tables`];
//! - writing outputs: whole files atomically (`atomic`), long ones a frame at a time
//!   (`frames_writer`).
//!
//! Every reader validates everything and names the file, the place and the problem
//! ([`FormatError`]).
//!
//! Inputs go through one trait, [`Reader`]: [`detect`] picks a reader from the start of the
//! file ([`Head`]), [`Reader::read`] gives an [`Input`], either tracks ready to lift or a
//! detector's [`Detections`], which the tracker (`potr3d_track::track_detections`) makes into
//! tracks. A new input format is a new module with a `Reader` and a line in [`readers`].

pub mod alphapose;
mod atomic;
pub mod coco;
mod detections;
mod error;
mod frames_writer;
pub mod mmpose;
pub mod openpose;
mod poses3d;
pub mod poses_tables;
mod tracks2d;
mod tracks2d_check;
mod tracks2d_stream;
mod tracks2d_visit;
mod utf8;

#[cfg(test)]
mod fixtures;

pub use alphapose::AlphaPoseReader;
pub use atomic::{write_atomic, AtomicFile};
pub use coco::CocoReader;
pub use detections::{DetectionFrame, Detections, PersonDetection, Skipped};
pub use error::FormatError;
pub use frames_writer::JsonFramesWriter;
pub use mmpose::MmPoseReader;
pub use openpose::{read_openpose_folder, OpenPoseFolder, OpenPoseLayout};
pub use poses3d::{CameraRecord, Frame3d, ModelRecord, Person3d, Poses3dFile, POSES3D_AXES, POSES3D_FORMAT, POSES3D_UNITS};
pub use tracks2d::{
    Frame2d, Person2d, TrackedFrame, TrackedPerson, Tracks2d, Tracks2dFile, Tracks2dHeader, Tracks2dReader, TRACKS2D_FORMAT,
};
pub use tracks2d_stream::{stream_tracks2d, stream_tracks2d_first_error, stream_tracks2d_from, StreamError, Tracks2dSink, Tracks2dSummary};

use std::path::Path;

/// The largest number of frames a tracks file may hold (10 hours at 30 fps). Larger counts are
/// refused before anything is allocated for them.
pub const MAX_FRAMES: usize = 1_080_000;

/// The most persons one frame may hold (tracks2d) or detections one image may hold (COCO).
/// More is refused, so that no clip's T x N x K arrays (and no tracker's N x N matrices) can be
/// sized from a count the file merely claims.
pub const MAX_PERSONS_PER_FRAME: usize = 512;

/// How many bytes from the start of a file [`Reader::sniff`] sees.
pub const SNIFF_LEN: usize = 4096;

/// One input format.
pub trait Reader: Sync {
    /// A short, stable name ("tracks2d", "coco") for [`reader_by_name`].
    fn name(&self) -> &'static str;

    /// What the files are called in messages to the user ("COCO results").
    fn title(&self) -> &'static str;

    /// Whether a file that starts with `head` is in this format. Cheap, and never decisive on
    /// validity: [`Reader::read`] still refuses a bad file.
    fn sniff(&self, head: &Head) -> bool;

    /// Reads and validates a whole file; `source_name` names it in errors, `threshold` is the
    /// model's confidence threshold (for readers that merge keypoints, as COCO-17 face points
    /// into the body15 head).
    fn read(&self, bytes: &[u8], source_name: &str, threshold: f32) -> Result<Input, FormatError>;
}

/// What a [`Reader`] gives.
#[derive(Debug, Clone)]
pub enum Input {
    /// Tracks with identities, in body15, ready to lift.
    Tracked(Tracks2d),
    /// A detector's per-frame detections, still to be tracked (unless they all carry ids).
    Detections(Detections),
}

/// The start of a file: what [`Reader::sniff`] looks at.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Head {
    /// The first byte that is not ASCII whitespace, wherever it is in the file; `None` when the
    /// file is blank.
    pub first: Option<u8>,
    /// The file's first [`SNIFF_LEN`] bytes (all of a shorter file), leading blanks included.
    pub bytes: Vec<u8>,
}

impl Head {
    /// The head of a file already in memory.
    pub fn of(bytes: &[u8]) -> Head {
        Head { first: first_non_blank(bytes), bytes: bytes[..bytes.len().min(SNIFF_LEN)].to_vec() }
    }

    /// The head of the file at `path`, read without reading the rest (beyond [`SNIFF_LEN`] only
    /// while the file is blank), so that a file to be streamed is not read twice.
    pub fn read(path: &Path) -> std::io::Result<Head> {
        use std::io::Read;
        let mut f = std::fs::File::open(path)?;
        let mut bytes = Vec::with_capacity(SNIFF_LEN);
        (&mut f).take(SNIFF_LEN as u64).read_to_end(&mut bytes)?;
        let mut first = first_non_blank(&bytes);
        let mut chunk = vec![0u8; 64 << 10];
        while first.is_none() {
            let n = f.read(&mut chunk)?;
            if n == 0 {
                break;
            }
            first = first_non_blank(&chunk[..n]);
        }
        Ok(Head { first, bytes })
    }

    /// Whether `needle` occurs in [`Head::bytes`].
    pub fn contains(&self, needle: &str) -> bool {
        needle.is_empty() || self.bytes.windows(needle.len()).any(|w| w == needle.as_bytes())
    }
}

fn first_non_blank(bytes: &[u8]) -> Option<u8> {
    bytes.iter().find(|b| !b.is_ascii_whitespace()).copied()
}

/// Every input reader, in the order [`detect`] asks them.
pub fn readers() -> &'static [&'static dyn Reader] {
    // AlphaPose before COCO: its files are COCO-like lists that COCO's reader would claim.
    &[&Tracks2dReader, &MmPoseReader, &AlphaPoseReader, &CocoReader]
}

/// The first reader of [`readers`] that claims a file starting with `head`; the tracks2d reader
/// when none does, so that a file in no known format is refused with tracks2d's errors (what
/// a potr3d input is expected to be).
pub fn detect(head: &Head) -> &'static dyn Reader {
    readers().iter().copied().find(|r| r.sniff(head)).unwrap_or(&Tracks2dReader)
}

/// The reader called `name` ([`Reader::name`]).
pub fn reader_by_name(name: &str) -> Option<&'static dyn Reader> {
    readers().iter().copied().find(|r| r.name() == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rule `potr3d lift` had before the readers: a JSON list, or an object with
    /// "annotations" that does not name the tracks2d format, is COCO; anything else tracks2d.
    fn old_rule_says_coco(bytes: &[u8]) -> bool {
        match bytes.iter().find(|b| !b.is_ascii_whitespace()) {
            Some(b'[') => true,
            Some(b'{') => {
                let text = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]);
                text.contains("\"annotations\"") && !text.contains(TRACKS2D_FORMAT)
            }
            _ => false,
        }
    }

    #[test]
    fn detect_picks_what_the_old_rule_picked() {
        let pad = " ".repeat(5000);
        let late = format!("{{{pad}\"annotations\": []}}");
        let cases: Vec<Vec<u8>> = vec![
            b"[]".to_vec(),
            b"  \n[{\"image_id\": 1}]".to_vec(),
            b"{\"annotations\": []}".to_vec(),
            b"{\"annotations\": [], \"format\": \"potr3d.tracks2d.v1\"}".to_vec(),
            b"{\"format\": \"potr3d.tracks2d.v1\", \"frames\": []}".to_vec(),
            b"{\"frames\": []}".to_vec(),
            b"{\"annotations\xff\": []}".to_vec(),
            b"{\"annot\xffations\": []}".to_vec(),
            late.into_bytes(),
            format!("{pad}{pad}[1]").into_bytes(),
            b"".to_vec(),
            b" \t\n".to_vec(),
            b"\xff\xfe[".to_vec(),
            b"null".to_vec(),
        ];
        for bytes in cases {
            let want = if old_rule_says_coco(&bytes) { "coco" } else { "tracks2d" };
            assert_eq!(detect(&Head::of(&bytes)).name(), want, "{:?}", String::from_utf8_lossy(&bytes));
            // The head read from a file is the head of the bytes in memory.
            let dir = std::env::temp_dir().join(format!("potr3d-core-head-{}-{}", std::process::id(), bytes.len()));
            std::fs::create_dir_all(&dir).unwrap();
            let p = dir.join("in.json");
            std::fs::write(&p, &bytes).unwrap();
            assert_eq!(Head::read(&p).unwrap(), Head::of(&bytes));
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    #[test]
    fn readers_are_found_by_name() {
        for r in readers() {
            assert_eq!(reader_by_name(r.name()).map(|r| r.name()), Some(r.name()));
        }
        assert!(reader_by_name("openpose").is_none());
        assert_eq!(readers().iter().map(|r| r.name()).collect::<Vec<_>>(), ["tracks2d", "mmpose", "alphapose", "coco"]);
    }

    #[test]
    fn readers_give_tracks_or_detections() {
        let tracks = fixtures::one_frame_with(&fixtures::body15_person(3, 0.5));
        match Tracks2dReader.read(tracks.as_bytes(), "t.json", 0.3).unwrap() {
            Input::Tracked(t) => {
                let whole = Tracks2d::from_bytes(tracks.as_bytes(), "t.json", 0.3).unwrap();
                assert_eq!((t.header(), &t.frames), (whole.header(), &whole.frames));
            }
            other => panic!("{other:?}"),
        }
        let kps: Vec<String> = (0..51).map(|i| if i % 3 == 2 { "0.9".to_string() } else { format!("{}", 10 + i) }).collect();
        let det = |id: &str, extra: &str| format!("{{\"image_id\": {id}, \"keypoints\": [{}]{extra}}}", kps.join(","));
        let coco = format!("[{}, {}, {}]", det("2", ", \"track_id\": 5"), det("4", ", \"category_id\": 3"), det("4", ""));
        let (frames, skipped) = coco::coco_from_bytes(coco.as_bytes(), "c.json").unwrap();
        let Input::Detections(d) = CocoReader.read(coco.as_bytes(), "c.json", 0.3).unwrap() else { panic!("not detections") };
        assert_eq!((d.layout, &d.skipped, d.count(), d.all_identified()), (crate::skeleton::Layout::Coco17, &skipped, 2, false));
        assert_eq!(d.frames.iter().map(|f| f.frame).collect::<Vec<_>>(), frames.iter().map(|f| f.frame).collect::<Vec<_>>());
        for (a, b) in d.frames.iter().flat_map(|f| &f.detections).zip(frames.iter().flat_map(|f| &f.detections)) {
            assert_eq!(
                (&a.keypoints[..], a.score, a.bbox, a.track_id, &a.embedding),
                (&b.keypoints[..], b.score, b.bbox, b.track_id, &b.embedding)
            );
        }
        // The tracks2d reader's errors for what no reader claims.
        let e = Tracks2dReader.read(b"{}", "x.json", 0.3).unwrap_err().to_string();
        assert!(e.starts_with("x.json: line 1 column"), "{e}");
    }
}
