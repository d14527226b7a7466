//! Writing a JSON object whose last field is "frames" a frame at a time, so that a long output
//! is never held in memory whole.

use serde::Serialize;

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

    /// Closes the list and the object; returns the writer (an [`AtomicFile`](super::AtomicFile) still to commit).
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.write_all(b"]}")?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{body15_person, file};
    use super::super::{Tracks2d, Tracks2dFile};
    use super::*;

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
}
