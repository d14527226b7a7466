//! The `MOTION` section: the frame count, the frame time and one line of values per frame.

use super::{Joint, MAX_FRAMES, MAX_FRAME_TIME, MAX_VALUES, MIN_FRAME_TIME};
use crate::error::MocapError;

/// Reads the value after a `Frames` / `Frame Time` label. The tokens of the line are glued
/// together first so that `Frames: 10`, `Frames 10`, `Frames:10` and `Frame Time:\t0.03` all
/// read the same.
fn labelled_value<'a>(glued: &'a str, label: &str) -> Option<&'a str> {
    let rest = glued.strip_prefix(label)?;
    Some(rest.strip_prefix(':').unwrap_or(rest))
}

/// The frame count, the frame time in seconds and the values, frame-major.
type Motion = (usize, f64, Vec<f32>);

/// Parses everything after the `MOTION` line (index `motion_line`).
pub(super) fn parse_motion(
    lines: &[&str],
    motion_line: usize,
    channel_count: usize,
    joints: &[Joint],
    file: &str,
) -> Result<Motion, MocapError> {
    // The next non-blank lines after MOTION must be `Frames:` and `Frame Time:`.
    let mut rest = lines.iter().enumerate().skip(motion_line + 1).filter(|(_, l)| !l.trim().is_empty());
    // `split('\n')` yields an empty last piece when the text ends with a newline.
    let last_line = if lines.last().is_some_and(|l| l.is_empty()) { lines.len() - 1 } else { lines.len() }.max(1);
    // Each value takes at least two bytes ("0 "), which bounds what is worth reserving even when
    // `Frames:` is far larger than the file.
    let remaining_bytes: usize = lines[motion_line..].iter().map(|l| l.len() + 1).sum();

    let (frames_idx, frames_raw) =
        rest.next().ok_or_else(|| MocapError::parse(file, last_line, "file ends after `MOTION` (expected `Frames:`)"))?;
    let glued: String = frames_raw.split_ascii_whitespace().collect();
    let frames_line = frames_idx + 1;
    let frames_tok = labelled_value(&glued, "Frames")
        .ok_or_else(|| MocapError::parse(file, frames_line, format!("expected `Frames: N`, found `{}`", frames_raw.trim())))?;
    let frames: u64 = frames_tok.parse().map_err(|_| MocapError::parse(file, frames_line, format!("bad frame count `{frames_tok}`")))?;
    if frames > MAX_FRAMES || frames.saturating_mul(channel_count as u64) > MAX_VALUES {
        return Err(MocapError::TooLarge {
            file: file.to_string(),
            message: format!(
                "line {frames_line}: {frames} frames x {channel_count} channels is more than the {MAX_VALUES} values (or {MAX_FRAMES} frames) this reader accepts"
            ),
        });
    }
    let frames = frames as usize;

    let (time_idx, time_raw) =
        rest.next().ok_or_else(|| MocapError::parse(file, last_line, "file ends after `Frames:` (expected `Frame Time:`)"))?;
    let time_line = time_idx + 1;
    let glued: String = time_raw.split_ascii_whitespace().collect();
    let time_tok = labelled_value(&glued, "FrameTime")
        .ok_or_else(|| MocapError::parse(file, time_line, format!("expected `Frame Time: T`, found `{}`", time_raw.trim())))?;
    let frame_time: f64 = match time_tok.parse::<f64>() {
        Ok(t) if (MIN_FRAME_TIME..=MAX_FRAME_TIME).contains(&t) => t,
        _ => {
            return Err(MocapError::parse(
                file,
                time_line,
                format!("bad frame time `{time_tok}` (expected {MIN_FRAME_TIME} to {MAX_FRAME_TIME} seconds)"),
            ))
        }
    };

    // Which joint and channel a value index belongs to, for messages about bad numbers.
    let describe = |k: usize| -> String {
        joints
            .iter()
            .find(|j| k >= j.first_channel && k < j.first_channel + j.channels.len())
            .map(|j| format!("value {} of {channel_count}, {} of `{}`", k + 1, j.channels[k - j.first_channel].name(), j.name))
            .unwrap_or_else(|| format!("value {}", k + 1))
    };

    let mut values: Vec<f32> = Vec::with_capacity((frames * channel_count).min(remaining_bytes / 2));
    let mut read = 0usize;
    for (idx, raw) in rest {
        let line = idx + 1;
        if read == frames {
            return Err(MocapError::parse(file, line, format!("more frame lines than `Frames: {frames}` (line {frames_line})")));
        }
        let start = values.len();
        let mut found = 0usize;
        for tok in raw.split_ascii_whitespace() {
            if found < channel_count {
                let v = match tok.parse::<f32>() {
                    Ok(v) if v.is_finite() => v,
                    _ => return Err(MocapError::parse(file, line, format!("bad number `{tok}` ({})", describe(found)))),
                };
                values.push(v);
            }
            found += 1;
        }
        if found != channel_count {
            values.truncate(start);
            return Err(MocapError::parse(file, line, format!("expected {channel_count} channel values, found {found}")));
        }
        read += 1;
    }
    // A motion without channels has no value lines at all: every frame is the rest pose.
    if read < frames && channel_count > 0 {
        return Err(MocapError::parse(
            file,
            last_line,
            format!("file ends after {read} of the {frames} frames declared on line {frames_line} (truncated?)"),
        ));
    }
    Ok((frames, frame_time, values))
}
