//! Loading a folder of motion capture (`.bvh` files, any depth) as the [`Sequence`]s the
//! generator draws from: body15 at 30 fps, on several threads, with a progress bar.

use crate::Sequence;
use indicatif::{ProgressBar, ProgressStyle};
use potr3d_core::rng::name_hash;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct DatasetError {
    pub path: String,
    pub problem: String,
}

fn err(path: &Path, problem: impl Into<String>) -> DatasetError {
    DatasetError { path: path.display().to_string(), problem: problem.into() }
}

/// The share of motion files held out for validation by default (whole files): the trainer's
/// validation and the evaluation protocols split the same way.
pub const VAL_FRACTION: f64 = 0.1;

/// Splits motions into (train, validation) by a hash of their name: whole files, stable across
/// runs and machines.
pub fn split_motions(motions: Vec<Sequence>, val_fraction: f64) -> (Vec<Sequence>, Vec<Sequence>) {
    let cut = (val_fraction * 10_000.0) as u64;
    motions.into_iter().partition(|m| name_hash(&m.name) % 10_000 >= cut)
}

/// Every `.bvh` file under `dir`, sorted, so the order (and with it every seeded draw) does not
/// depend on the file system.
pub fn bvh_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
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
    walk(dir, &mut out).map_err(|e| err(dir, format!("cannot list motion files: {e}")))?;
    out.sort();
    if out.is_empty() {
        return Err(err(dir, "no .bvh files found"));
    }
    Ok(out)
}

/// Loads every motion under `dir` for training, on `threads` threads, with a progress bar.
/// Refuses a folder inside `holdout`: that data is for evaluation only.
pub fn load_motions(dir: &Path, threads: usize) -> Result<Vec<Sequence>, DatasetError> {
    let canonical = dir.canonicalize().map_err(|e| err(dir, format!("not found: {e}")))?;
    if canonical.components().any(|c| c.as_os_str() == "holdout") {
        return Err(err(dir, "the holdout data is for evaluation only and is never used to make training clips"));
    }
    load_any(dir, threads)
}

/// [`load_motions`] without the holdout guard, for evaluation only.
pub fn load_for_evaluation(dir: &Path, threads: usize) -> Result<Vec<Sequence>, DatasetError> {
    load_any(dir, threads)
}

fn load_any(dir: &Path, threads: usize) -> Result<Vec<Sequence>, DatasetError> {
    let files = bvh_files(dir)?;
    let bar = ProgressBar::new(files.len() as u64)
        .with_style(ProgressStyle::with_template("loading motion [{bar:30}] {pos}/{len} files {elapsed}").expect("template"));
    let threads = threads.clamp(1, files.len());
    let chunk = files.len().div_ceil(threads);
    let results: Vec<Result<Vec<Sequence>, DatasetError>> = std::thread::scope(|s| {
        let handles: Vec<_> = files
            .chunks(chunk)
            .map(|part| {
                let bar = bar.clone();
                s.spawn(move || {
                    part.iter()
                        .map(|p| {
                            let m = potr3d_mocap::load_body15(p, 30.0).map_err(|e| err(p, format!("cannot load: {e}")))?;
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
