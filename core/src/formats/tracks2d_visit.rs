//! The serde visitors behind [`super::stream_tracks2d`]: they walk a tracks file's object field
//! by field, collect the header, and deserialize, check and hand on one frame of "frames" at a
//! time. They accept exactly the JSON the derived `Tracks2dFile` accepts.

use super::tracks2d::{applied_definitions, Frame2d, Tracks2dHeader};
use super::tracks2d_check::{check_header, span_too_long, too_many_frames, FrameChecker};
use super::tracks2d_stream::{StreamError, Tracks2dSink};
use super::MAX_FRAMES;
use crate::camera::{ImageSize, Intrinsics};
use crate::skeleton::{Layout, DETECTOR_TO_RIG};
use serde::Deserialize;

/// What the visitors have read so far, and why they stopped.
pub(super) struct StreamState<'a, S: Tracks2dSink> {
    name: &'a str,
    threshold: f32,
    sink: &'a mut S,
    format: Option<String>,
    image: Option<ImageSize>,
    camera: Option<Option<Intrinsics>>,
    fps: Option<Option<f32>>,
    layout: Option<Layout>,
    pub(super) header: Option<Tracks2dHeader>,
    pub(super) checker: Option<FrameChecker>,
    first: Option<u64>,
    frames_done: bool,
    /// Set with the reason whenever the visitors abort the parse.
    pub(super) stop: Option<StreamError<S::Error>>,
    pub(super) sink_error: Option<S::Error>,
}

impl<'a, S: Tracks2dSink> StreamState<'a, S> {
    pub(super) fn new(name: &'a str, threshold: f32, sink: &'a mut S) -> Self {
        StreamState {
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
        }
    }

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
            applied_definitions(self.layout.expect("checked"), DETECTOR_TO_RIG),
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

/// The whole file: a `DeserializeSeed` that fills the state it borrows.
pub(super) struct FileSeed<'s, 'a, S: Tracks2dSink>(pub(super) &'s mut StreamState<'a, S>);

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

/// The "frames" list.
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
