//! The JSON formats other tools read and write: `potr3d.tracks2d.v1` (tracked 2D keypoints in)
//! and `potr3d.poses3d.v1` (metric 3D joints out). Readers validate everything and name the file,
//! the place and the problem.

use crate::camera::{ImageSize, Intrinsics};
use crate::skeleton::{coco17_to_body15, Keypoint2, Layout, BODY15};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const TRACKS2D_FORMAT: &str = "potr3d.tracks2d.v1";
pub const POSES3D_FORMAT: &str = "potr3d.poses3d.v1";

/// The largest number of frames a tracks file may hold (10 hours at 30 fps). Larger counts are
/// refused before anything is allocated for them.
pub const MAX_FRAMES: usize = 1_080_000;

/// The most persons one frame may hold (tracks2d) or detections one image may hold (COCO).
/// More is refused, so that no clip's T x N x K arrays (and no tracker's N x N matrices) can be
/// sized from a count the file merely claims.
pub const MAX_PERSONS_PER_FRAME: usize = 512;

#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {place}: {problem}")]
pub struct FormatError {
    pub source_name: String,
    pub place: String,
    pub problem: String,
}

fn err(source_name: &str, place: impl Into<String>, problem: impl Into<String>) -> FormatError {
    FormatError { source_name: source_name.to_string(), place: place.into(), problem: problem.into() }
}

// ---------------------------------------------------------------------------------------------
// potr3d.tracks2d.v1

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
    /// Frames in increasing frame order.
    pub frames: Vec<TrackedFrame>,
}

#[derive(Debug, Clone)]
pub struct TrackedFrame {
    pub frame: u64,
    pub people: Vec<TrackedPerson>,
}

#[derive(Debug, Clone)]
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
        let text = std::str::from_utf8(bytes).map_err(|e| {
            err(name, format!("byte {}", e.valid_up_to()), "the file is not valid UTF-8 text")
        })?;
        if text.trim().is_empty() {
            return Err(err(name, "file", "the file is empty"));
        }
        let file: Tracks2dFile = serde_json::from_str(text).map_err(|e| {
            err(name, format!("line {} column {}", e.line(), e.column()), format!("not a {TRACKS2D_FORMAT} file: {e}"))
        })?;
        Self::validate(file, name, threshold)
    }

    pub fn validate(file: Tracks2dFile, name: &str, threshold: f32) -> Result<Self, FormatError> {
        if file.format != TRACKS2D_FORMAT {
            return Err(err(name, "format", format!("expected \"{TRACKS2D_FORMAT}\", found \"{}\"", file.format)));
        }
        let image = file.image;
        for (what, v) in [("image.width", image.width), ("image.height", image.height)] {
            if !(v.is_finite() && v >= 1.0 && v <= 100_000.0) {
                return Err(err(name, what, format!("must be a size in pixels between 1 and 100000, found {v}")));
            }
        }
        let (camera, camera_defaulted) = match file.camera {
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
        let fps = file.fps.unwrap_or(30.0);
        if !(fps.is_finite() && fps > 0.0) {
            return Err(err(name, "fps", format!("must be a positive number, found {fps}")));
        }
        if file.frames.len() > MAX_FRAMES {
            return Err(err(name, "frames", format!("{} frames is more than the {MAX_FRAMES} this tool accepts", file.frames.len())));
        }
        if file.frames.is_empty() {
            return Err(err(name, "frames", "the file has no frames"));
        }
        if let (Some(a), Some(b)) = (file.frames.first(), file.frames.last()) {
            if b.frame >= a.frame && b.frame - a.frame >= MAX_FRAMES as u64 {
                return Err(err(name, "frames", format!("frames {} to {} span more than the {MAX_FRAMES} frames this tool accepts", a.frame, b.frame)));
            }
        }
        let want = file.layout.keypoint_count();
        let mut frames = Vec::with_capacity(file.frames.len());
        let mut previous: Option<u64> = None;
        for (fi, f) in file.frames.into_iter().enumerate() {
            if let Some(p) = previous {
                if f.frame == p {
                    return Err(err(name, format!("frames[{fi}]"), format!("frame {} appears twice", f.frame)));
                }
                if f.frame < p {
                    return Err(err(name, format!("frames[{fi}]"), format!("frame {} comes after frame {p}: frames must be in increasing order", f.frame)));
                }
            }
            previous = Some(f.frame);
            if f.people.len() > MAX_PERSONS_PER_FRAME {
                return Err(err(name, format!("frames[{fi}] (frame {})", f.frame), format!("{} persons, more than the {MAX_PERSONS_PER_FRAME} this tool accepts in one frame", f.people.len())));
            }
            let mut people = Vec::with_capacity(f.people.len());
            for (pi, p) in f.people.into_iter().enumerate() {
                let place = format!("frames[{fi}] (frame {}) people[{pi}] (id {})", f.frame, p.id);
                if people.iter().any(|q: &TrackedPerson| q.id == p.id) {
                    return Err(err(name, place, format!("id {} appears twice in this frame", p.id)));
                }
                if p.keypoints.len() != want {
                    return Err(err(name, place, format!("{} keypoints, but layout {:?} has {want}", p.keypoints.len(), file.layout)));
                }
                let mut kps = Vec::with_capacity(want);
                for (ki, k) in p.keypoints.iter().enumerate() {
                    if !k[0].is_finite() || !k[1].is_finite() {
                        return Err(err(name, format!("{place} keypoints[{ki}]"), format!("coordinates must be finite, found ({}, {})", k[0], k[1])));
                    }
                    if !(0.0..=1.0).contains(&k[2]) {
                        return Err(err(name, format!("{place} keypoints[{ki}]"), format!("score must be in [0, 1], found {}", k[2])));
                    }
                    kps.push(Keypoint2 { x: k[0], y: k[1], score: k[2] });
                }
                let keypoints = match file.layout {
                    Layout::Body15 => kps,
                    Layout::Coco17 => {
                        let arr: [Keypoint2; 17] = kps.try_into().expect("length checked above");
                        coco17_to_body15(&arr, threshold).to_vec()
                    }
                };
                people.push(TrackedPerson { id: p.id, keypoints });
            }
            frames.push(TrackedFrame { frame: f.frame, people });
        }
        if frames.iter().all(|f| f.people.is_empty()) {
            return Err(err(name, "frames", format!("no person in any of the {} frames: nothing to lift", frames.len())));
        }
        Ok(Tracks2d { image, camera, camera_defaulted, fps, frames })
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
                    people: f.people.iter().map(|p| Person2d { id: p.id, keypoints: p.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect() }).collect(),
                })
                .collect(),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// potr3d.poses3d.v1

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Poses3dFile {
    pub format: String,
    pub joints: Vec<String>,
    pub parents: Vec<i32>,
    pub units: String,
    pub axes: String,
    pub camera: CameraRecord,
    pub fps: f32,
    pub model: ModelRecord,
    pub frames: Vec<Frame3d>,
}

/// The camera the poses are expressed in, and whether it was given or assumed.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CameraRecord {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: f32,
    pub height: f32,
    /// "input" when the tracks file gave the intrinsics, otherwise a note of what was assumed.
    pub source: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ModelRecord {
    pub name: String,
    pub sha256: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Frame3d {
    pub frame: u64,
    pub people: Vec<Person3d>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Person3d {
    pub id: i64,
    pub joints: Vec<[f32; 3]>,
}

pub const POSES3D_UNITS: &str = "m";
pub const POSES3D_AXES: &str = "camera: x right, y down, z forward";

impl Poses3dFile {
    pub fn read(path: &Path) -> Result<Self, FormatError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| err(&name, "file", format!("cannot read: {e}")))?;
        let file: Poses3dFile = serde_json::from_slice(&bytes).map_err(|e| {
            err(&name, format!("line {} column {}", e.line(), e.column()), format!("not a {POSES3D_FORMAT} file: {e}"))
        })?;
        if file.format != POSES3D_FORMAT {
            return Err(err(&name, "format", format!("expected \"{POSES3D_FORMAT}\", found \"{}\"", file.format)));
        }
        Ok(file)
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a crash
/// never leaves a half-written file in place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let file_name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "output path has no file name"))?;
    // Unique per process and per call, so two writers (threads or processes) never share one.
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{}.tmp-{}-{n}", file_name.to_string_lossy(), std::process::id()));
    let result = (|| {
        // `create`, not `create_new`: a leftover of a killed process that had the same id is
        // stale and may be overwritten; no live writer shares this name.
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // Make the rename itself durable (best effort: not every platform opens folders).
        #[cfg(unix)]
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body15_person(id: i64, score: f32) -> String {
        let kps: Vec<String> = (0..15).map(|k| format!("[{}, {}, {score}]", 100 + k, 200 + k)).collect();
        format!("{{\"id\": {id}, \"keypoints\": [{}]}}", kps.join(","))
    }

    fn file(frames: &str) -> String {
        format!("{{\"format\":\"potr3d.tracks2d.v1\",\"image\":{{\"width\":640,\"height\":480}},\"layout\":\"body15\",\"frames\":[{frames}]}}")
    }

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
            (file(&format!("{{\"frame\":3,\"people\":[]}},{{\"frame\":3,\"people\":[]}}")), "appears twice"),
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

    fn one_frame_with(person: &str) -> String {
        file(&format!("{{\"frame\":0,\"people\":[{person}]}}"))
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
        let text = file(&format!("{{\"frame\":0,\"people\":[{}]}},{{\"frame\":18446744073709551615,\"people\":[]}}", body15_person(1, 0.5)));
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

    #[test]
    fn atomic_write_never_shows_a_partial_file() {
        // A writer thread replaces the file again and again while a reader reads it: every read
        // sees one whole version, never a mix or a truncation.
        let dir = std::env::temp_dir().join(format!("potr3d-core-atomic-race-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("out.bin");
        let (a, b) = (vec![b'a'; 1 << 20], vec![b'b'; 1 << 19]);
        write_atomic(&p, &a).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let writer = {
            let (p, a, b, stop) = (p.clone(), a.clone(), b.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut i = 0;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) && i < 200 {
                    write_atomic(&p, if i % 2 == 0 { &b } else { &a }).unwrap();
                    i += 1;
                }
            })
        };
        for _ in 0..200 {
            let got = std::fs::read(&p).unwrap();
            assert!(got == a || got == b, "a partial file of {} bytes", got.len());
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        writer.join().unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn atomic_write_replaces_whole_file() {
        let dir = std::env::temp_dir().join(format!("potr3d-core-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("out.json");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().contains(".tmp-")).collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
