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
        let header = check_header(&file.format, file.image, file.camera, file.fps, name)?;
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
        let mut checker = FrameChecker::new(file.layout, threshold);
        let mut frames = Vec::with_capacity(file.frames.len());
        for f in file.frames {
            frames.push(checker.check(f, name)?);
        }
        checker.check_end(name)?;
        let Tracks2dHeader { image, camera, camera_defaulted, fps } = header;
        Ok(Tracks2d { image, camera, camera_defaulted, fps, frames })
    }

    /// Everything but the frames.
    pub fn header(&self) -> Tracks2dHeader {
        Tracks2dHeader { image: self.image, camera: self.camera, camera_defaulted: self.camera_defaulted, fps: self.fps }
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
}

/// The header checks of [`Tracks2d::validate`], in its order.
fn check_header(
    format: &str,
    image: ImageSize,
    camera: Option<Intrinsics>,
    fps: Option<f32>,
    name: &str,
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
    Ok(Tracks2dHeader { image, camera, camera_defaulted, fps })
}

fn too_many_frames(name: &str, count: usize) -> FormatError {
    err(name, "frames", format!("{count} frames is more than the {MAX_FRAMES} this tool accepts"))
}

fn span_too_long(name: &str, first: u64, last: u64) -> FormatError {
    err(name, "frames", format!("frames {first} to {last} span more than the {MAX_FRAMES} frames this tool accepts"))
}

/// The per-frame checks of [`Tracks2d::validate`], one frame at a time in file order (shared by
/// the whole-file and the streaming reader, so both give the same errors).
struct FrameChecker {
    layout: Layout,
    threshold: f32,
    index: usize,
    previous: Option<u64>,
    anyone: bool,
}

impl FrameChecker {
    fn new(layout: Layout, threshold: f32) -> Self {
        FrameChecker { layout, threshold, index: 0, previous: None, anyone: false }
    }

    /// Checks frame `frames[self.index]` and converts it to body15.
    fn check(&mut self, f: Frame2d, name: &str) -> Result<TrackedFrame, FormatError> {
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
                    coco17_to_body15(&arr, self.threshold).to_vec()
                }
            };
            people.push(TrackedPerson { id: p.id, keypoints });
        }
        self.anyone |= !people.is_empty();
        Ok(TrackedFrame { frame: f.frame, people })
    }

    /// The check once every frame passed: someone is in some frame.
    fn check_end(&self, name: &str) -> Result<(), FormatError> {
        if !self.anyone {
            return Err(err(name, "frames", format!("no person in any of the {} frames: nothing to lift", self.index)));
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// potr3d.tracks2d.v1, streamed

/// Where [`stream_tracks2d`] hands a tracks file: the validated header once, then each validated
/// frame (body15) in file order.
pub trait Tracks2dSink {
    type Error;
    fn header(&mut self, header: &Tracks2dHeader) -> Result<(), Self::Error>;
    fn frame(&mut self, frame: TrackedFrame) -> Result<(), Self::Error>;
}

/// Why [`stream_tracks2d`] stopped.
#[derive(Debug)]
pub enum StreamError<E> {
    /// The file is refused, with the error [`Tracks2d::read`] gives for it.
    Format(FormatError),
    /// The sink failed; the file was still read to its end and is valid (a bad file is reported
    /// as [`StreamError::Format`] instead, as the whole-file reader would have refused it before
    /// anything was lifted). The sink got no call after its first error.
    Sink(E),
    /// The file is valid JSON whose header fields do not all come before "frames" (or a JSON
    /// list of fields): it cannot be read in one pass. Whatever the sink received must be
    /// discarded; read the file whole with [`Tracks2d::read`] instead.
    Unstreamable(String),
}

/// What a streamed file held.
#[derive(Debug, Clone, Copy)]
pub struct Tracks2dSummary {
    pub header: Tracks2dHeader,
    pub frames: usize,
}

/// Reads a tracks file in one pass with constant memory: a `BufReader` over the file and
/// serde_json's streaming deserializer, the header fields first, then each element of "frames"
/// deserialized, validated exactly as [`Tracks2d::validate`] validates it, and handed to `sink`
/// before the next one is read. The file must give "format", "image", "layout" and, when it has
/// them, "camera" and "fps" before "frames" (as potr3d and serde write them); otherwise the
/// result is [`StreamError::Unstreamable`] and the caller reads the file whole.
///
/// Errors are those of the whole-file reader, texts and precedence: when the stream finds a
/// problem, the file is read again whole to report the problem that reader reports first (a file
/// truncated at its end is refused as truncated even when an earlier frame is also bad). Only a
/// refused file is read whole.
pub fn stream_tracks2d<S: Tracks2dSink>(path: &Path, threshold: f32, sink: &mut S) -> Result<Tracks2dSummary, StreamError<S::Error>> {
    match stream_tracks2d_first_error(path, threshold, sink) {
        Err(StreamError::Format(found)) => match Tracks2d::read(path, threshold) {
            Err(whole) => Err(StreamError::Format(whole)),
            Ok(_) => Err(StreamError::Format(found)), // cannot happen: both readers make the same checks
        },
        r => r,
    }
}

/// [`stream_tracks2d`] reporting the first problem met in file order, without reading the file
/// again (for a single problem, the same error as [`Tracks2d::read`]).
pub fn stream_tracks2d_first_error<S: Tracks2dSink>(
    path: &Path,
    threshold: f32,
    sink: &mut S,
) -> Result<Tracks2dSummary, StreamError<S::Error>> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| StreamError::Format(err(&name, "file", format!("cannot read: {e}"))))?;
    stream_tracks2d_from(file, &name, threshold, sink)
}

/// [`stream_tracks2d_first_error`] from any reader; `name` names it in errors.
pub fn stream_tracks2d_from<R: std::io::Read, S: Tracks2dSink>(
    reader: R,
    name: &str,
    threshold: f32,
    sink: &mut S,
) -> Result<Tracks2dSummary, StreamError<S::Error>> {
    let reader = std::io::BufReader::with_capacity(64 << 10, Utf8Checked::new(reader));
    let mut de = serde_json::Deserializer::from_reader(reader);
    let mut st = StreamState {
        name,
        threshold,
        sink,
        format: None,
        image: None,
        camera: None,
        fps: None,
        layout: None,
        header: None,
        checker: None,
        first: None,
        frames_done: false,
        stop: None,
        sink_error: None,
    };
    let parsed = serde::de::DeserializeSeed::deserialize(FileSeed(&mut st), &mut de).and_then(|()| de.end());
    if let Some(stop) = st.stop.take() {
        return Err(stop);
    }
    let json = |e: serde_json::Error| {
        let problem = if e.is_io() {
            format!("the file is not valid UTF-8 text or cannot be read: {e}")
        } else {
            format!("not a {TRACKS2D_FORMAT} file: {e}")
        };
        StreamError::Format(err(name, format!("line {} column {}", e.line(), e.column()), problem))
    };
    parsed.map_err(json)?;
    let (Some(header), Some(checker)) = (st.header, st.checker) else {
        return Err(StreamError::Format(err(name, "frames", "the file has no \"frames\"")));
    };
    if checker.index == 0 {
        return Err(StreamError::Format(err(name, "frames", "the file has no frames")));
    }
    checker.check_end(name).map_err(StreamError::Format)?;
    match st.sink_error {
        Some(e) => Err(StreamError::Sink(e)),
        None => Ok(Tracks2dSummary { header, frames: checker.index }),
    }
}

struct StreamState<'a, S: Tracks2dSink> {
    name: &'a str,
    threshold: f32,
    sink: &'a mut S,
    format: Option<String>,
    image: Option<ImageSize>,
    camera: Option<Option<Intrinsics>>,
    fps: Option<Option<f32>>,
    layout: Option<Layout>,
    header: Option<Tracks2dHeader>,
    checker: Option<FrameChecker>,
    first: Option<u64>,
    frames_done: bool,
    /// Set with the reason whenever the visitors abort the parse.
    stop: Option<StreamError<S::Error>>,
    sink_error: Option<S::Error>,
}

impl<S: Tracks2dSink> StreamState<'_, S> {
    /// Aborts the parse with `why` (the serde error itself is discarded).
    fn abort<E: serde::de::Error>(&mut self, why: StreamError<S::Error>) -> E {
        self.stop = Some(why);
        E::custom("stopped")
    }

    /// The "frames" key: every header field must have come.
    fn start_frames(&mut self) -> Result<(), StreamError<S::Error>> {
        let missing = [("format", self.format.is_none()), ("image", self.image.is_none()), ("layout", self.layout.is_none())];
        if let Some((field, _)) = missing.iter().find(|m| m.1) {
            return Err(StreamError::Unstreamable(format!("\"frames\" comes before \"{field}\"")));
        }
        let header = check_header(
            self.format.as_deref().unwrap_or_default(),
            self.image.expect("checked"),
            self.camera.flatten(),
            self.fps.flatten(),
            self.name,
        )
        .map_err(StreamError::Format)?;
        self.header = Some(header);
        self.checker = Some(FrameChecker::new(self.layout.expect("checked"), self.threshold));
        if let Err(e) = self.sink.header(&header) {
            self.sink_error = Some(e);
        }
        Ok(())
    }

    fn frame(&mut self, f: Frame2d) -> Result<(), StreamError<S::Error>> {
        let checker = self.checker.as_mut().expect("frames started");
        if checker.index >= MAX_FRAMES {
            return Err(StreamError::Format(too_many_frames(self.name, checker.index + 1)));
        }
        let first = *self.first.get_or_insert(f.frame);
        if f.frame >= first && f.frame - first >= MAX_FRAMES as u64 {
            return Err(StreamError::Format(span_too_long(self.name, first, f.frame)));
        }
        let frame = checker.check(f, self.name).map_err(StreamError::Format)?;
        if self.sink_error.is_none() {
            if let Err(e) = self.sink.frame(frame) {
                self.sink_error = Some(e);
            }
        }
        Ok(())
    }
}

struct FileSeed<'s, 'a, S: Tracks2dSink>(&'s mut StreamState<'a, S>);

const TRACKS2D_FIELDS: &[&str] = &["format", "image", "camera", "fps", "layout", "frames"];

impl<'de, S: Tracks2dSink> serde::de::DeserializeSeed<'de> for FileSeed<'_, '_, S> {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        // As the derived `Tracks2dFile` does, so that the same JSON is accepted.
        d.deserialize_struct("Tracks2dFile", TRACKS2D_FIELDS, self)
    }
}

impl<'de, S: Tracks2dSink> serde::de::Visitor<'de> for FileSeed<'_, '_, S> {
    type Value = ();

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("struct Tracks2dFile")
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, _seq: A) -> Result<(), A::Error> {
        Err(self.0.abort(StreamError::Unstreamable("the file is a JSON list, not an object".into())))
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        use serde::de::Error;
        let st = self.0;
        // A repeated field is refused at its key, before its value is read, as the derive does.
        fn set<'de, T: Deserialize<'de>, A: serde::de::MapAccess<'de>>(
            slot: &mut Option<T>,
            field: &'static str,
            map: &mut A,
        ) -> Result<(), A::Error> {
            if slot.is_some() {
                return Err(A::Error::duplicate_field(field));
            }
            *slot = Some(map.next_value::<T>()?);
            Ok(())
        }
        while let Some(key) = map.next_key::<std::borrow::Cow<'de, str>>()? {
            let key: &str = &key;
            if st.frames_done && TRACKS2D_FIELDS.contains(&key) {
                if key == "frames" {
                    return Err(A::Error::duplicate_field("frames"));
                }
                return Err(st.abort(StreamError::Unstreamable(format!("\"{key}\" comes after \"frames\""))));
            }
            match key {
                "format" => set(&mut st.format, "format", &mut map)?,
                "image" => set(&mut st.image, "image", &mut map)?,
                "camera" => set(&mut st.camera, "camera", &mut map)?,
                "fps" => set(&mut st.fps, "fps", &mut map)?,
                "layout" => set(&mut st.layout, "layout", &mut map)?,
                "frames" => {
                    if let Err(why) = st.start_frames() {
                        return Err(st.abort(why));
                    }
                    map.next_value_seed(FramesSeed(&mut *st))?;
                    st.frames_done = true;
                }
                _ => {
                    map.next_value::<serde::de::IgnoredAny>()?;
                }
            }
        }
        if !st.frames_done {
            return Err(A::Error::missing_field("frames"));
        }
        Ok(())
    }
}

struct FramesSeed<'s, 'a, S: Tracks2dSink>(&'s mut StreamState<'a, S>);

impl<'de, S: Tracks2dSink> serde::de::DeserializeSeed<'de> for FramesSeed<'_, '_, S> {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de, S: Tracks2dSink> serde::de::Visitor<'de> for FramesSeed<'_, '_, S> {
    type Value = ();

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a sequence")
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        // One frame at a time: only the frame being read is in memory here.
        while let Some(f) = seq.next_element::<Frame2d>()? {
            if let Err(why) = self.0.frame(f) {
                return Err(self.0.abort(why));
            }
        }
        Ok(())
    }
}

/// Refuses bytes that are not UTF-8 as they pass (`std::str::from_utf8` of the whole file is
/// what the whole-file reader checks; serde_json's reader checks only the strings it keeps).
struct Utf8Checked<R> {
    inner: R,
    /// The start of a character split across two reads.
    pending: [u8; 4],
    pending_len: usize,
}

impl<R> Utf8Checked<R> {
    fn new(inner: R) -> Self {
        Utf8Checked { inner, pending: [0; 4], pending_len: 0 }
    }
}

fn not_utf8() -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, "the file is not valid UTF-8 text")
}

impl<R: std::io::Read> std::io::Read for Utf8Checked<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n == 0 {
            return if self.pending_len > 0 { Err(not_utf8()) } else { Ok(0) };
        }
        let mut data = &buf[..n];
        if self.pending_len > 0 {
            let want = match self.pending[0] {
                0xC0..=0xDF => 2,
                0xE0..=0xEF => 3,
                _ => 4,
            };
            let take = (want - self.pending_len).min(data.len());
            self.pending[self.pending_len..self.pending_len + take].copy_from_slice(&data[..take]);
            self.pending_len += take;
            data = &data[take..];
            if self.pending_len < want {
                return Ok(n);
            }
            std::str::from_utf8(&self.pending[..want]).map_err(|_| not_utf8())?;
            self.pending_len = 0;
        }
        if let Err(e) = std::str::from_utf8(data) {
            if e.error_len().is_some() {
                return Err(not_utf8());
            }
            let tail = &data[e.valid_up_to()..];
            self.pending[..tail.len()].copy_from_slice(tail);
            self.pending_len = tail.len();
        }
        Ok(n)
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
        let file: Poses3dFile = serde_json::from_slice(&bytes)
            .map_err(|e| err(&name, format!("line {} column {}", e.line(), e.column()), format!("not a {POSES3D_FORMAT} file: {e}")))?;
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
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// A file written in pieces that appears at its path only whole: the pieces go to a temporary
/// file beside the destination, which [`AtomicFile::commit`] fsyncs and renames over it (the
/// folder fsynced too). Dropped without a commit, or on a failed commit, the temporary file is
/// removed and an existing destination is untouched.
pub struct AtomicFile {
    path: std::path::PathBuf,
    dir: std::path::PathBuf,
    tmp: std::path::PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        };
        let file_name =
            path.file_name().ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "output path has no file name"))?;
        // Unique per process and per call, so two writers (threads or processes) never share one.
        static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let tmp = dir.join(format!(".{}.tmp-{}-{n}", file_name.to_string_lossy(), std::process::id()));
        // `create`, not `create_new`: a leftover of a killed process that had the same id is
        // stale and may be overwritten; no live writer shares this name.
        let file = std::fs::File::create(&tmp)?;
        Ok(AtomicFile { path: path.to_path_buf(), dir, tmp, file: Some(std::io::BufWriter::with_capacity(64 << 10, file)) })
    }

    /// Flushes, fsyncs and renames the file into place.
    pub fn commit(mut self) -> std::io::Result<()> {
        let file = self.file.take().expect("not committed yet");
        let result = (|| {
            let f = file.into_inner().map_err(|e| e.into_error())?;
            f.sync_all()?;
            drop(f);
            std::fs::rename(&self.tmp, &self.path)?;
            // Make the rename itself durable (best effort: not every platform opens folders).
            #[cfg(unix)]
            if let Ok(d) = std::fs::File::open(&self.dir) {
                let _ = d.sync_all();
            }
            Ok(())
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result
    }
}

impl std::io::Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.as_mut().expect("not committed yet").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().expect("not committed yet").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if let Some(f) = self.file.take() {
            drop(f);
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes a JSON object whose last field is "frames" a frame at a time: the header's fields,
/// then each frame as it comes, then the closing brackets. The bytes are exactly
/// `serde_json::to_vec` of the whole object (compact form).
pub struct JsonFramesWriter<W: std::io::Write> {
    out: W,
    frames: usize,
}

impl<W: std::io::Write> JsonFramesWriter<W> {
    /// `header` is the object with an empty "frames" list as its last field (a `Poses3dFile` or
    /// a `Tracks2dFile` with no frames).
    pub fn new(mut out: W, header: &impl Serialize) -> std::io::Result<Self> {
        let mut head = serde_json::to_vec(header)?;
        const TAIL: &[u8] = b"\"frames\":[]}";
        if !head.ends_with(TAIL) {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, "the header's last field is not an empty \"frames\" list"));
        }
        head.truncate(head.len() - 2);
        out.write_all(&head)?;
        Ok(JsonFramesWriter { out, frames: 0 })
    }

    pub fn frame(&mut self, frame: &impl Serialize) -> std::io::Result<()> {
        if self.frames > 0 {
            self.out.write_all(b",")?;
        }
        serde_json::to_writer(&mut self.out, frame)?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Closes the list and the object; returns the writer (an [`AtomicFile`] still to commit).
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.write_all(b"]}")?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body15_person(id: i64, score: f32) -> String {
        let kps: Vec<String> = (0..15).map(|k| format!("[{}, {}, {score}]", 100 + k, 200 + k)).collect();
        format!("{{\"id\": {id}, \"keypoints\": [{}]}}", kps.join(","))
    }

    fn file(frames: &str) -> String {
        format!(
            "{{\"format\":\"potr3d.tracks2d.v1\",\"image\":{{\"width\":640,\"height\":480}},\"layout\":\"body15\",\"frames\":[{frames}]}}"
        )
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

    /// Collects what the streaming reader hands out.
    #[derive(Default)]
    struct Collect {
        header: Option<Tracks2dHeader>,
        frames: Vec<TrackedFrame>,
    }

    impl Tracks2dSink for Collect {
        type Error = String;
        fn header(&mut self, h: &Tracks2dHeader) -> Result<(), String> {
            self.header = Some(*h);
            Ok(())
        }
        fn frame(&mut self, f: TrackedFrame) -> Result<(), String> {
            self.frames.push(f);
            Ok(())
        }
    }

    fn stream_error_text(r: Result<Tracks2dSummary, StreamError<String>>) -> String {
        match r {
            Err(StreamError::Format(e)) => e.to_string(),
            Err(StreamError::Sink(e)) => format!("sink: {e}"),
            Err(StreamError::Unstreamable(e)) => format!("unstreamable: {e}"),
            Ok(_) => "accepted".into(),
        }
    }

    /// (first-error stream, whole-file-precedence stream) errors of `bytes`, and the whole-file
    /// reader's.
    fn three_ways(bytes: &[u8], file: &str) -> (String, String, String) {
        let whole = match Tracks2d::from_bytes(bytes, file, 0.3) {
            Err(e) => e.to_string(),
            Ok(_) => "accepted".into(),
        };
        let raw = stream_error_text(stream_tracks2d_from(bytes, file, 0.3, &mut Collect::default()));
        let dir = std::env::temp_dir().join(format!("potr3d-core-stream-{}-{}", std::process::id(), bytes.len()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(file);
        std::fs::write(&p, bytes).unwrap();
        let canonical = stream_error_text(stream_tracks2d(&p, 0.3, &mut Collect::default()));
        std::fs::remove_dir_all(&dir).unwrap();
        // The path-based readers name the file by its path.
        (raw, canonical.replace(&p.display().to_string(), file), whole)
    }

    /// Every bad input of the tests above, one problem each.
    fn bad_cases() -> Vec<String> {
        let ok = one_frame_with(&body15_person(1, 0.5));
        let people: Vec<String> = (0..=MAX_PERSONS_PER_FRAME as i64).map(|i| body15_person(i, 0.5)).collect();
        vec![
            file(&format!("{{\"frame\":3,\"people\":[]}},{{\"frame\":1,\"people\":[{}]}}", body15_person(1, 0.5))),
            file("{\"frame\":3,\"people\":[]},{\"frame\":3,\"people\":[]}"),
            file(&format!("{{\"frame\":0,\"people\":[{}]}}", body15_person(1, 1.5))),
            file(&format!("{{\"frame\":0,\"people\":[{},{}]}}", body15_person(1, 0.5), body15_person(1, 0.5))),
            file("{\"frame\":0,\"people\":[{\"id\":1,\"keypoints\":[[1,2,0.5]]}]}"),
            file("").replace("640", "0"),
            "{\"format\":\"potr3d.tracks2d.v1\"".to_string(),
            one_frame_with(&body15_person(1, 0.5).replacen("100", "NaN", 1)),
            one_frame_with(&body15_person(1, 0.5).replacen("100", "1e39", 1)),
            one_frame_with(&body15_person(1, -0.1)),
            ok.replace("body15", "mpii16"),
            ok.replace("\"body15\"", "\"coco17\""),
            ok[..ok.len() / 2].to_string(),
            file(""),
            file("{\"frame\":0,\"people\":[]},{\"frame\":1,\"people\":[]}"),
            ok.replace("480", "0"),
            file(&format!("{{\"frame\":0,\"people\":[{}]}},{{\"frame\":18446744073709551615,\"people\":[]}}", body15_person(1, 0.5))),
            one_frame_with(&people.join(",")),
            ok.replace("potr3d.tracks2d.v1", "potr3d.tracks2d.v9"),
            ok.replace("\"layout\"", "\"layout\":\"body15\",\"layout\""),
            ok.clone() + " x",
            ok.replace("\"frames\":[", "\"frames\":{").replace("]}]}", "]}}}"),
        ]
    }

    /// `e` with the numbers after "column " blanked.
    fn unplaced(e: &str) -> String {
        let mut out = String::new();
        let mut rest = e;
        while let Some(i) = rest.find("column ") {
            out.push_str(&rest[..i + 7]);
            rest = rest[i + 7..].trim_start_matches(|c: char| c.is_ascii_digit());
            out.push('_');
        }
        out + rest
    }

    #[test]
    fn streamed_reader_refuses_what_the_whole_file_reader_refuses_with_the_same_error() {
        for text in bad_cases() {
            let (raw, canonical, whole) = three_ways(text.as_bytes(), "bad.json");
            assert_ne!(whole, "accepted", "{text}");
            assert_eq!(canonical, whole, "{text}");
            // One problem per file: the stream finds it itself, with the same words.
            // (serde_json's reader and its slice reader place some type errors a column apart;
            // `stream_tracks2d` reports the whole-file reader's place, checked above.)
            if raw.contains(" column ") {
                assert_eq!(unplaced(&raw), unplaced(&whole), "{text}");
            } else {
                assert_eq!(raw, whole, "{text}");
            }
            eprintln!("{whole}");
        }
        // Not UTF-8, and blank: the stream stops, and reports what the whole-file reader does.
        for bytes in [&[0xff, 0xfe, b'{'][..], b" \n\t ", b"", b"{\"format\":\"potr3d.tracks2d.v1\",\"x\":\"\xe2\x82\"}"] {
            let (raw, canonical, whole) = three_ways(bytes, "bin.json");
            assert_ne!(raw, "accepted");
            assert_eq!(canonical, whole);
        }
        // Invalid UTF-8 inside an ignored string: serde_json's reader would skip it unchecked.
        let mut bytes = one_frame_with(&body15_person(1, 0.5)).into_bytes();
        let at = bytes.iter().position(|&b| b == b'{').unwrap() + 1;
        bytes.splice(at..at, b"\"note\":\"caf\xe9\",".iter().copied());
        let (raw, canonical, whole) = three_ways(&bytes, "latin.json");
        assert!(whole.contains("not valid UTF-8"), "{whole}");
        assert!(raw.contains("not valid UTF-8"), "{raw}");
        assert_eq!(canonical, whole);
    }

    #[test]
    fn streamed_errors_take_the_whole_file_readers_precedence() {
        // A bad score in frame 0 and the file cut off at its end: the whole-file reader refuses
        // the truncation first (it parses everything before validating), and so does the stream.
        let good: Vec<String> = (1..40).map(|f| format!("{{\"frame\":{f},\"people\":[{}]}}", body15_person(1, 0.5))).collect();
        let text = file(&format!("{{\"frame\":0,\"people\":[{}]}},{}", body15_person(1, 1.5), good.join(",")));
        let cut = &text[..text.len() - 30];
        let (raw, canonical, whole) = three_ways(cut.as_bytes(), "cut.json");
        assert!(raw.contains("score must be in [0, 1]"), "{raw}");
        assert!(whole.contains("EOF") && whole.contains("line 1 column"), "{whole}");
        assert_eq!(canonical, whole);
    }

    #[test]
    fn streamed_reader_gives_the_whole_file_readers_frames() {
        let mut people = [body15_person(7, 0.9), body15_person(3, 0.2)];
        let frames: Vec<String> = (0..30u64)
            .filter(|f| f % 7 != 3)
            .map(|f| {
                people.rotate_left(1);
                format!("{{\"frame\":{},\"people\":[{}]}}", 10 + f, if f % 5 == 0 { String::new() } else { people.join(",") })
            })
            .collect();
        let coco: Vec<String> = (0..17).map(|k| format!("[{}, {}, 0.{}]", 50 + k, 60 + k, k % 9 + 1)).collect();
        let coco_file = format!(
            "{{\"format\":\"potr3d.tracks2d.v1\",\"image\":{{\"width\":640,\"height\":480}},\"camera\":{{\"fx\":900,\"fy\":901,\"cx\":300,\"cy\":200}},\"fps\":25,\"layout\":\"coco17\",\"extra\":{{\"a\":[1,2]}},\"frames\":[{{\"frame\":4,\"people\":[{{\"id\":1,\"keypoints\":[{}]}}]}}]}}",
            coco.join(",")
        );
        for text in [file(&frames.join(",")), coco_file] {
            let whole = Tracks2d::from_bytes(text.as_bytes(), "t.json", 0.3).unwrap();
            let mut c = Collect::default();
            let summary = stream_tracks2d_from(text.as_bytes(), "t.json", 0.3, &mut c).unwrap();
            assert_eq!(summary.frames, whole.frames.len());
            assert_eq!(c.header.unwrap(), whole.header());
            assert_eq!(summary.header, whole.header());
            assert_eq!(c.frames, whole.frames);
        }
    }

    #[test]
    fn header_fields_after_frames_are_not_streamed() {
        let ok = one_frame_with(&body15_person(1, 0.5));
        let v: serde_json::Value = serde_json::from_str(&ok).unwrap();
        let frames = serde_json::to_string(&v["frames"]).unwrap();
        // Legal JSON that the whole-file reader takes: the stream says it cannot, and sends nothing
        // when "frames" comes first.
        let first = format!(
            "{{\"frames\":{frames},\"format\":\"potr3d.tracks2d.v1\",\"image\":{{\"width\":640,\"height\":480}},\"layout\":\"body15\"}}"
        );
        assert!(Tracks2d::from_bytes(first.as_bytes(), "f.json", 0.3).is_ok());
        let mut c = Collect::default();
        let e = stream_error_text(stream_tracks2d_from(first.as_bytes(), "f.json", 0.3, &mut c));
        assert_eq!(e, "unstreamable: \"frames\" comes before \"format\"");
        assert!(c.header.is_none() && c.frames.is_empty());
        let late_camera =
            ok.replacen('}', "},\"zzz\":1", 0).trim_end_matches('}').to_string() + ",\"camera\":{\"fx\":1,\"fy\":1,\"cx\":0,\"cy\":0}}";
        assert!(Tracks2d::from_bytes(late_camera.as_bytes(), "c.json", 0.3).is_ok(), "{late_camera}");
        let e = stream_error_text(stream_tracks2d_from(late_camera.as_bytes(), "c.json", 0.3, &mut Collect::default()));
        assert_eq!(e, "unstreamable: \"camera\" comes after \"frames\"");
        // Control: the same file with the camera first streams.
        let early_camera = ok.replacen("\"layout\"", "\"camera\":{\"fx\":1,\"fy\":1,\"cx\":0,\"cy\":0},\"layout\"", 1);
        assert!(stream_tracks2d_from(early_camera.as_bytes(), "c.json", 0.3, &mut Collect::default()).is_ok());
    }

    #[test]
    fn a_failing_sink_still_gets_the_files_own_errors_first() {
        struct Fails(usize);
        impl Tracks2dSink for Fails {
            type Error = String;
            fn header(&mut self, _: &Tracks2dHeader) -> Result<(), String> {
                Ok(())
            }
            fn frame(&mut self, f: TrackedFrame) -> Result<(), String> {
                self.0 += 1;
                Err(format!("sink refused frame {}", f.frame))
            }
        }
        let good = file(&format!("{{\"frame\":0,\"people\":[{p}]}},{{\"frame\":1,\"people\":[{p}]}}", p = body15_person(1, 0.5)));
        let mut s = Fails(0);
        assert_eq!(stream_error_text(stream_tracks2d_from(good.as_bytes(), "g.json", 0.3, &mut s)), "sink: sink refused frame 0");
        assert_eq!(s.0, 1, "no call after the sink's first error");
        let bad =
            file(&format!("{{\"frame\":0,\"people\":[{}]}},{{\"frame\":1,\"people\":[{}]}}", body15_person(1, 0.5), body15_person(1, 2.0)));
        let e = stream_error_text(stream_tracks2d_from(bad.as_bytes(), "b.json", 0.3, &mut Fails(0)));
        assert!(e.contains("b.json: frames[1] (frame 1) people[0] (id 1) keypoints[0]: score must be in [0, 1]"), "{e}");
    }

    #[test]
    fn frames_writer_writes_serde_jsons_bytes() {
        let whole = Tracks2d::from_bytes(
            file(&format!("{{\"frame\":0,\"people\":[{}]}},{{\"frame\":2,\"people\":[]}}", body15_person(7, 0.9))).as_bytes(),
            "t.json",
            0.3,
        )
        .unwrap();
        for file in [whole.to_file(), Tracks2dFile { frames: vec![], ..whole.to_file() }] {
            let mut header = file.clone();
            header.frames.clear();
            let mut w = JsonFramesWriter::new(Vec::new(), &header).unwrap();
            for f in &file.frames {
                w.frame(f).unwrap();
            }
            assert_eq!(w.finish().unwrap(), serde_json::to_vec(&file).unwrap());
        }
        // A header whose last field is not "frames" is refused.
        assert!(JsonFramesWriter::new(Vec::new(), &serde_json::json!({"a": 1})).is_err());
    }

    #[test]
    fn atomic_file_appears_only_on_commit() {
        use std::io::Write;
        let dir = std::env::temp_dir().join(format!("potr3d-core-atomic-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("out.json");
        std::fs::write(&p, b"previous").unwrap();
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"half").unwrap();
        drop(f); // an error part way: the destination is untouched, the temporary file gone
        assert_eq!(std::fs::read(&p).unwrap(), b"previous");
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(&vec![b'x'; 200_000]).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"previous");
        f.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap().len(), 200_000);
        let leftovers: Vec<_> =
            std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().contains(".tmp-")).collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
        std::fs::remove_dir_all(&dir).unwrap();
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
        let leftovers: Vec<_> =
            std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().contains(".tmp-")).collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
