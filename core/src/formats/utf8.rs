//! A reader that refuses bytes that are not UTF-8 as they pass, for the streaming tracks2d
//! reader.

/// Refuses bytes that are not UTF-8 as they pass (`std::str::from_utf8` of the whole file is
/// what the whole-file reader checks; serde_json's reader checks only the strings it keeps).
pub(super) struct Utf8Checked<R> {
    inner: R,
    /// The start of a character split across two reads.
    pending: [u8; 4],
    pending_len: usize,
}

impl<R> Utf8Checked<R> {
    pub(super) fn new(inner: R) -> Self {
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
