//! `potr3d.tracks2d.v1` streamed: a tracks file read in one pass with constant memory, each
//! frame validated as the whole-file reader validates it and handed to a [`Tracks2dSink`]
//! (what `potr3d lift` uses, so that a video's length costs no memory).

use super::error::{err, FormatError};
use super::tracks2d::{TrackedFrame, Tracks2d, Tracks2dHeader, TRACKS2D_FORMAT};
use super::tracks2d_visit::{FileSeed, StreamState};
use super::utf8::Utf8Checked;
use std::path::Path;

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
    let mut st = StreamState::new(name, threshold, sink);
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

#[cfg(test)]
mod tests {
    use super::super::fixtures::{body15_person, file, one_frame_with};
    use super::super::MAX_PERSONS_PER_FRAME;
    use super::*;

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
}
