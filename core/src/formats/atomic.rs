//! Output files that appear only whole: a crash or an error part way never leaves a
//! half-written file at the destination, and an existing one stays until the new one is complete.

use std::path::Path;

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

#[cfg(test)]
mod tests {
    use super::*;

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
