//! Loading motion capture folders for the data engine.

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use potr3d_augment::Sequence;
use std::path::{Path, PathBuf};

/// Every `.bvh` file under `dir`, sorted, so the order (and with it every seeded draw) does not
/// depend on the file system.
pub fn bvh_files(dir: &Path) -> Result<Vec<PathBuf>> {
    fn walk(d: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
        for e in std::fs::read_dir(d)? {
            let p = e?.path();
            if p.is_dir() {
                walk(&p, out)?;
            } else if p.extension().map(|x| x.eq_ignore_ascii_case("bvh")).unwrap_or(false) {
                out.push(p);
            }
        }
        Ok(())
    }
    let mut out = vec![];
    walk(dir, &mut out).with_context(|| format!("{}: cannot list motion files", dir.display()))?;
    out.sort();
    if out.is_empty() {
        bail!("{}: no .bvh files found", dir.display());
    }
    Ok(out)
}

/// Loads every motion under `dir` as body15 at 30 fps, on `threads` threads, with a progress bar.
/// Refuses a folder inside `holdout`: that data is for evaluation only.
pub fn load_motions(dir: &Path, threads: usize) -> Result<Vec<Sequence>> {
    let canonical = dir.canonicalize().with_context(|| format!("{}: not found", dir.display()))?;
    if canonical.components().any(|c| c.as_os_str() == "holdout") {
        bail!("{}: the holdout data is for evaluation only and is never used to make training clips", dir.display());
    }
    load_any(dir, threads)
}

/// [`load_motions`] without the holdout guard, for `potr3d eval` only.
pub fn load_for_evaluation(dir: &Path, threads: usize) -> Result<Vec<Sequence>> {
    load_any(dir, threads)
}

fn load_any(dir: &Path, threads: usize) -> Result<Vec<Sequence>> {
    let files = bvh_files(dir)?;
    let bar = ProgressBar::new(files.len() as u64)
        .with_style(ProgressStyle::with_template("loading motion [{bar:30}] {pos}/{len} files {elapsed}").expect("template"));
    let threads = threads.clamp(1, files.len());
    let chunk = files.len().div_ceil(threads);
    let results: Vec<Result<Vec<Sequence>>> = std::thread::scope(|s| {
        let handles: Vec<_> = files
            .chunks(chunk)
            .map(|part| {
                let bar = bar.clone();
                s.spawn(move || {
                    part.iter()
                        .map(|p| {
                            let m = potr3d_mocap::load_body15(p, 30.0).with_context(|| format!("{}: cannot load", p.display()))?;
                            bar.inc(1);
                            Ok(Sequence { name: p.strip_prefix(dir).unwrap_or(p).display().to_string(), frames: m.joints })
                        })
                        .collect()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("loader thread")).collect()
    });
    bar.finish_and_clear();
    let mut out = vec![];
    for r in results {
        out.extend(r?);
    }
    Ok(out)
}
