//! A reader for BVH (Biovision Hierarchy) files, for any hierarchy.
//!
//! What it accepts, and why:
//! - `HIERARCHY`, then one or more `ROOT` trees of `JOINT`s and `End Site`s, each with one
//!   `OFFSET` and (except End Sites) one `CHANNELS` line of 0 to 6 distinct channels in any
//!   order. Position channels are allowed on any joint, because the Bandai Namco files put six
//!   channels on every joint.
//! - `MOTION`, `Frames: N`, `Frame Time: T`, then exactly N lines of values, one line per frame
//!   (blank lines are ignored). A frame line with the wrong number of values is an error rather
//!   than something to re-flow, because a silently shifted frame would corrupt every joint after
//!   the break.
//! - CRLF or LF line ends, tabs, any amount of spaces; braces on their own line or after the
//!   joint name; joint names with spaces (the rest of the line up to `{`).
//!
//! Every error names the file and the 1-based line. Sizes are checked before allocating, so a
//! corrupt `Frames:` count cannot make the reader reserve gigabytes, and the hierarchy is parsed
//! with an explicit stack, so deep nesting cannot overflow the call stack.

use crate::error::MocapError;
use std::path::Path;

/// Largest file [`Bvh::read`] opens (the largest shared clip is about 0.6 MB).
pub const MAX_FILE_BYTES: u64 = 512 * 1024 * 1024;
/// Most joints (End Sites included) in one hierarchy.
pub const MAX_JOINTS: usize = 4096;
/// Most frames declared by `Frames:`.
pub const MAX_FRAMES: u64 = 10_000_000;
/// Most values (frames x channels) in the motion section: 100 M values are 400 MB as `f32`.
pub const MAX_VALUES: u64 = 100_000_000;

/// Shortest and longest accepted `Frame Time`, in seconds (1 MHz to one frame an hour): outside
/// them the frame rate is meaningless and resampling to 30 fps would create absurd frame counts.
pub const MIN_FRAME_TIME: f64 = 1e-6;
pub const MAX_FRAME_TIME: f64 = 3600.0;

/// One animation channel of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    fn from_name(name: &str) -> Option<Channel> {
        // Case-insensitive: some exporters write "XPOSITION" or "xrotation".
        let lower = name.to_ascii_lowercase();
        Some(match lower.as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    /// 0, 1 or 2 for X, Y or Z.
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }

    pub fn is_position(self) -> bool {
        matches!(self, Channel::Xposition | Channel::Yposition | Channel::Zposition)
    }

    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }
}

/// One node of the hierarchy: a `ROOT`, a `JOINT` or an `End Site`.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// The name as written; End Sites are called `End Site`.
    pub name: String,
    /// Index of the parent in [`Bvh::joints`]; parents always come before their children.
    pub parent: Option<usize>,
    /// `OFFSET`, in the file's length unit, in the parent's frame.
    pub offset: [f32; 3],
    /// `CHANNELS`, in the order written (which is also the order of the values in a frame and,
    /// for rotations, the order in which they are composed).
    pub channels: Vec<Channel>,
    /// Index of this joint's first value within a frame.
    pub first_channel: usize,
    pub end_site: bool,
    /// 1-based line of the `ROOT`/`JOINT`/`End Site` keyword, for messages.
    pub line: usize,
}

/// A parsed BVH file: the hierarchy and the raw channel values of every frame.
#[derive(Debug, Clone)]
pub struct Bvh {
    /// The file name used in messages.
    pub name: String,
    joints: Vec<Joint>,
    channel_count: usize,
    frame_count: usize,
    frame_time: f64,
    /// Frame-major: frame `f` is `values[f * channel_count..(f + 1) * channel_count]`.
    values: Vec<f32>,
}

impl Bvh {
    /// Reads and parses a file; `path` as displayed names it in errors.
    pub fn read(path: impl AsRef<Path>) -> Result<Bvh, MocapError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let io = |source| MocapError::Io { file: name.clone(), source };
        let len = std::fs::metadata(path).map_err(io)?.len();
        if len > MAX_FILE_BYTES {
            return Err(MocapError::TooLarge {
                file: name,
                message: format!("{len} bytes, more than the {MAX_FILE_BYTES} this reader accepts"),
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        // Lossy: a stray Latin-1 byte in a joint name should not make a file unreadable; real
        // garbage still fails below, with a line number.
        let text = String::from_utf8_lossy(&bytes);
        Bvh::parse(&text, &name)
    }

    /// Parses BVH text; `name` is used in error messages (`name:line: ...`).
    pub fn parse(text: &str, name: &str) -> Result<Bvh, MocapError> {
        // A UTF-8 byte order mark is not whitespace to `split_ascii_whitespace`.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let lines: Vec<&str> = text.split('\n').collect();
        let (joints, motion_line) = parse_hierarchy(&lines, name)?;
        let channel_count = joints.iter().map(|j| j.channels.len()).sum();
        let (frame_count, frame_time, values) = parse_motion(&lines, motion_line, channel_count, &joints, name)?;
        Ok(Bvh { name: name.to_string(), joints, channel_count, frame_count, frame_time, values })
    }

    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// Number of values in one frame.
    pub fn channel_count(&self) -> usize {
        self.channel_count
    }
    pub fn frame_count(&self) -> usize {
        self.frame_count
    }
    /// Seconds between frames, as written.
    pub fn frame_time(&self) -> f64 {
        self.frame_time
    }
    /// Frames per second, `1 / frame_time`.
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }
    /// The channel values of one frame.
    ///
    /// # Panics
    /// If `frame >= frame_count()`.
    pub fn frame(&self, frame: usize) -> &[f32] {
        &self.values[frame * self.channel_count..(frame + 1) * self.channel_count]
    }
    /// The first joint (End Sites excluded) with this exact name.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| !j.end_site && j.name == name)
    }
    /// The End Site child of a joint, if it has one.
    pub fn end_site_of(&self, joint: usize) -> Option<usize> {
        self.joints.iter().position(|j| j.end_site && j.parent == Some(joint))
    }
}

fn parse_number(tok: &str, file: &str, line: usize, what: &str) -> Result<f32, MocapError> {
    match tok.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(MocapError::parse(file, line, format!("bad number `{tok}` ({what})"))),
    }
}

/// Parses everything before `MOTION`. Returns the joints and the index of the `MOTION` line.
fn parse_hierarchy(lines: &[&str], file: &str) -> Result<(Vec<Joint>, usize), MocapError> {
    let mut joints: Vec<Pending> = Vec::new();
    // Open joints, innermost last.
    let mut stack: Vec<usize> = Vec::new();
    // A ROOT/JOINT/End Site whose `{` has not been seen yet.
    let mut pending_open: Option<usize> = None;
    let mut seen_header = false;

    for (idx, raw) in lines.iter().enumerate() {
        let line = idx + 1;
        let toks: Vec<&str> = raw.split_ascii_whitespace().collect();
        let mut i = 0;
        while i < toks.len() {
            let tok = toks[i];
            i += 1;
            if !seen_header {
                if tok != "HIERARCHY" {
                    return Err(MocapError::parse(file, line, format!("expected `HIERARCHY`, found `{tok}`")));
                }
                seen_header = true;
                continue;
            }
            if let Some(j) = pending_open {
                if tok != "{" {
                    return Err(MocapError::parse(file, line, format!("expected `{{` to open `{}`, found `{tok}`", joints[j].joint.name)));
                }
                pending_open = None;
                stack.push(j);
                continue;
            }
            let current = stack.last().copied();
            match tok {
                "ROOT" | "JOINT" => {
                    if tok == "ROOT" && current.is_some() {
                        return Err(MocapError::parse(file, line, "`ROOT` inside another joint (missing `}`?)"));
                    }
                    if tok == "JOINT" {
                        match current {
                            None => return Err(MocapError::parse(file, line, "`JOINT` outside any `ROOT`")),
                            Some(c) if joints[c].joint.end_site => {
                                return Err(MocapError::parse(file, line, "`JOINT` inside an `End Site`"))
                            }
                            _ => {}
                        }
                    }
                    // The name is the rest of the line up to an optional `{`.
                    let mut name_toks = Vec::new();
                    let mut opened = false;
                    while i < toks.len() {
                        let t = toks[i];
                        i += 1;
                        if t == "{" {
                            opened = true;
                            break;
                        }
                        name_toks.push(t);
                    }
                    if name_toks.is_empty() {
                        return Err(MocapError::parse(file, line, format!("`{tok}` without a joint name")));
                    }
                    let j = push_joint(&mut joints, file, line, name_toks.join(" "), current, false)?;
                    if opened {
                        stack.push(j);
                    } else {
                        pending_open = Some(j);
                    }
                }
                "End" => {
                    if toks.get(i) != Some(&"Site") {
                        return Err(MocapError::parse(file, line, "expected `End Site`"));
                    }
                    i += 1;
                    let parent = match current {
                        None => return Err(MocapError::parse(file, line, "`End Site` outside any joint")),
                        Some(c) if joints[c].joint.end_site => {
                            return Err(MocapError::parse(file, line, "`End Site` inside an `End Site`"))
                        }
                        Some(c) => c,
                    };
                    let j = push_joint(&mut joints, file, line, "End Site".to_string(), Some(parent), true)?;
                    if toks.get(i) == Some(&"{") {
                        i += 1;
                        stack.push(j);
                    } else {
                        pending_open = Some(j);
                    }
                }
                "OFFSET" => {
                    let Some(c) = current else {
                        return Err(MocapError::parse(file, line, "`OFFSET` outside any joint"));
                    };
                    if joints[c].line_of_offset.is_some() {
                        return Err(MocapError::parse(file, line, format!("second `OFFSET` for `{}`", joints[c].joint.name)));
                    }
                    let args = &toks[i..];
                    if args.len() < 3 {
                        return Err(MocapError::parse(file, line, format!("expected 3 numbers after `OFFSET`, found {}", args.len())));
                    }
                    let mut offset = [0f32; 3];
                    for (k, o) in offset.iter_mut().enumerate() {
                        *o = parse_number(args[k], file, line, "OFFSET")?;
                    }
                    i += 3;
                    joints[c].joint.offset = offset;
                    joints[c].line_of_offset = Some(line);
                }
                "CHANNELS" => {
                    let Some(c) = current else {
                        return Err(MocapError::parse(file, line, "`CHANNELS` outside any joint"));
                    };
                    if joints[c].joint.end_site {
                        return Err(MocapError::parse(file, line, "`CHANNELS` in an `End Site`"));
                    }
                    if joints[c].has_channels {
                        return Err(MocapError::parse(file, line, format!("second `CHANNELS` for `{}`", joints[c].joint.name)));
                    }
                    let Some(count_tok) = toks.get(i) else {
                        return Err(MocapError::parse(file, line, "`CHANNELS` without a count"));
                    };
                    i += 1;
                    let count: usize = match count_tok.parse() {
                        Ok(n) if n <= 6 => n,
                        _ => return Err(MocapError::parse(file, line, format!("bad channel count `{count_tok}` (expected 0 to 6)"))),
                    };
                    let names = &toks[i..];
                    if names.len() < count {
                        return Err(MocapError::parse(file, line, format!("`CHANNELS {count}` lists {} channel names", names.len())));
                    }
                    let mut channels = Vec::with_capacity(count);
                    for name in &names[..count] {
                        let ch =
                            Channel::from_name(name).ok_or_else(|| MocapError::parse(file, line, format!("unknown channel `{name}`")))?;
                        if channels.contains(&ch) {
                            return Err(MocapError::parse(file, line, format!("channel `{name}` listed twice")));
                        }
                        channels.push(ch);
                    }
                    i += count;
                    joints[c].joint.channels = channels;
                    joints[c].has_channels = true;
                }
                "}" => {
                    let Some(c) = stack.pop() else {
                        return Err(MocapError::parse(file, line, "`}` without a matching `{`"));
                    };
                    if joints[c].line_of_offset.is_none() {
                        return Err(MocapError::parse(
                            file,
                            line,
                            format!("`{}` (line {}) has no `OFFSET`", joints[c].joint.name, joints[c].joint.line),
                        ));
                    }
                }
                "MOTION" => {
                    if let Some(&c) = stack.last() {
                        return Err(MocapError::parse(
                            file,
                            line,
                            format!(
                                "`MOTION` while `{}` (line {}) is still open (missing `}}`)",
                                joints[c].joint.name, joints[c].joint.line
                            ),
                        ));
                    }
                    if i < toks.len() {
                        return Err(MocapError::parse(file, line, format!("unexpected `{}` after `MOTION`", toks[i])));
                    }
                    if joints.is_empty() {
                        return Err(MocapError::parse(file, line, "no `ROOT` before `MOTION`"));
                    }
                    let mut out: Vec<Joint> = joints.into_iter().map(|p| p.joint).collect();
                    let mut next = 0;
                    for j in &mut out {
                        j.first_channel = next;
                        next += j.channels.len();
                    }
                    return Ok((out, idx));
                }
                other => {
                    return Err(MocapError::parse(
                        file,
                        line,
                        format!("unknown keyword `{other}` (expected ROOT, JOINT, End Site, OFFSET, CHANNELS, braces or MOTION)"),
                    ));
                }
            }
        }
    }
    let last = if lines.last().is_some_and(|l| l.is_empty()) { lines.len() - 1 } else { lines.len() }.max(1);
    if !seen_header {
        return Err(MocapError::parse(file, last, "empty file (expected `HIERARCHY`)"));
    }
    match stack.last().or(pending_open.as_ref()) {
        Some(&c) => {
            Err(MocapError::parse(file, last, format!("file ends inside `{}` (line {})", joints[c].joint.name, joints[c].joint.line)))
        }
        None => Err(MocapError::parse(file, last, "file ends before `MOTION`")),
    }
}

/// A joint while its body is being read.
struct Pending {
    joint: Joint,
    line_of_offset: Option<usize>,
    has_channels: bool,
}

fn push_joint(
    joints: &mut Vec<Pending>,
    file: &str,
    line: usize,
    name: String,
    parent: Option<usize>,
    end_site: bool,
) -> Result<usize, MocapError> {
    if joints.len() >= MAX_JOINTS {
        return Err(MocapError::TooLarge { file: file.to_string(), message: format!("more than {MAX_JOINTS} joints") });
    }
    joints.push(Pending {
        joint: Joint { name, parent, offset: [0.0; 3], channels: Vec::new(), first_channel: 0, end_site, line },
        line_of_offset: None,
        has_channels: false,
    });
    Ok(joints.len() - 1)
}

/// Reads the value after a `Frames` / `Frame Time` label. The tokens of the line are glued
/// together first so that `Frames: 10`, `Frames 10`, `Frames:10` and `Frame Time:\t0.03` all
/// read the same.
fn labelled_value<'a>(glued: &'a str, label: &str) -> Option<&'a str> {
    let rest = glued.strip_prefix(label)?;
    Some(rest.strip_prefix(':').unwrap_or(rest))
}

type Motion = (usize, f64, Vec<f32>);

fn parse_motion(lines: &[&str], motion_line: usize, channel_count: usize, joints: &[Joint], file: &str) -> Result<Motion, MocapError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A valid two-joint file; the error tests break one thing in it at a time, so each of them
    /// has this parse as its negative control.
    const SMALL: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 0 0 0 0 0 0
4 5 6 10 20 30 40 50 60
";

    fn parse_err(text: &str) -> MocapError {
        Bvh::parse(text, "t.bvh").expect_err("must not parse")
    }

    #[test]
    fn parses_hierarchy_channels_and_frames() {
        let b = Bvh::parse(SMALL, "t.bvh").unwrap();
        let names: Vec<&str> = b.joints().iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["Hips", "Chest", "End Site"]);
        assert_eq!(b.joints()[1].parent, Some(0));
        assert_eq!(b.joints()[2].parent, Some(1));
        assert!(b.joints()[2].end_site && !b.joints()[1].end_site);
        assert_eq!(b.joints()[1].offset, [0.0, 10.0, 0.0]);
        assert_eq!(b.joints()[1].channels, [Channel::Yrotation, Channel::Xrotation, Channel::Zrotation]);
        assert_eq!(b.joints()[1].first_channel, 6);
        assert_eq!(b.channel_count(), 9);
        assert_eq!(b.frame_count(), 2);
        assert_eq!(b.frame(1), &[4.0, 5.0, 6.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]);
        assert!((b.fps() - 30.0).abs() < 1e-3);
        assert_eq!(b.find("Chest"), Some(1));
        assert_eq!(b.find("End Site"), None);
        assert_eq!(b.end_site_of(1), Some(2));
        assert_eq!(b.end_site_of(0), None);
        assert_eq!(b.joints()[1].line, 6);
    }

    #[test]
    fn tolerates_crlf_tabs_spacing_and_brace_placement() {
        let text = "HIERARCHY\r\nROOT\tMy Root {\r\n\tOFFSET\t0.5  0\t-1e1\r\n  CHANNELS 3 zrotation XROTATION Yrotation   \r\n\tEnd Site {\r\n OFFSET 1 2 3 } }\r\nMOTION\r\nFrames:2\r\nFrame Time:\t0.008333\r\n\r\n 1\t2  3 \r\n4 5 6\r\n\r\n";
        let b = Bvh::parse(text, "crlf.bvh").unwrap();
        assert_eq!(b.joints()[0].name, "My Root");
        assert_eq!(b.joints()[0].offset, [0.5, 0.0, -10.0]);
        assert_eq!(b.joints()[0].channels, [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]);
        assert_eq!(b.joints()[1].offset, [1.0, 2.0, 3.0]);
        assert_eq!(b.frame_count(), 2);
        assert_eq!(b.frame(0), &[1.0, 2.0, 3.0]);
        assert!((b.fps() - 120.0).abs() < 0.01);
    }

    #[test]
    fn byte_order_mark_is_skipped() {
        let b = Bvh::parse(&format!("\u{feff}{SMALL}"), "bom.bvh").unwrap();
        assert_eq!(b.frame_count(), 2);
    }

    #[test]
    fn multiple_roots_and_channel_free_joints() {
        let text = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nROOT B\n{\nOFFSET 1 0 0\nCHANNELS 1 Xposition\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n7\n";
        let b = Bvh::parse(text, "t.bvh").unwrap();
        assert_eq!(b.joints().len(), 2);
        assert_eq!(b.joints()[1].parent, None);
        assert_eq!(b.joints()[1].first_channel, 0);
        assert_eq!(b.frame(0), &[7.0]);
    }

    fn assert_error_at(text: &str, line: usize, needle: &str) {
        let e = parse_err(text);
        let msg = e.to_string();
        assert_eq!(e.line(), Some(line), "{msg}");
        assert!(msg.starts_with(&format!("t.bvh:{line}: ")), "{msg}");
        assert!(msg.contains(needle), "`{msg}` lacks `{needle}`");
    }

    #[test]
    fn wrong_value_count_names_the_frame_line() {
        let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 20 30 40 50");
        assert_error_at(&text, 20, "expected 9 channel values, found 8");
        let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 20 30 40 50 60 70");
        assert_error_at(&text, 20, "expected 9 channel values, found 10");
    }

    #[test]
    fn truncated_motion_is_an_error() {
        let text = SMALL.replace("4 5 6 10 20 30 40 50 60\n", "");
        assert_error_at(&text, 19, "file ends after 1 of the 2 frames declared on line 17");
        let text = SMALL.replace("Frames: 2", "Frames: 3");
        assert_error_at(&text, 20, "file ends after 2 of the 3 frames");
        let text = SMALL.replace("Frames: 2", "Frames: 1");
        assert_error_at(&text, 20, "more frame lines than `Frames: 1` (line 17)");
        // Cut inside the hierarchy.
        let text: String = SMALL.lines().take(9).collect::<Vec<_>>().join("\n");
        assert_error_at(&text, 9, "file ends inside `Chest` (line 6)");
        let text: String = SMALL.lines().take(15).collect::<Vec<_>>().join("\n");
        assert_error_at(&text, 15, "file ends before `MOTION`");
        let text: String = SMALL.lines().take(16).collect::<Vec<_>>().join("\n");
        assert_error_at(&text, 16, "file ends after `MOTION`");
    }

    #[test]
    fn bad_numbers_name_line_joint_and_channel() {
        let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 20 30 4O 50 60");
        assert_error_at(&text, 20, "bad number `4O` (value 7 of 9, Yrotation of `Chest`)");
        let text = SMALL.replace("4 5 6 10 20 30 40 50 60", "4 5 6 10 NaN 30 40 50 60");
        assert_error_at(&text, 20, "bad number `NaN`");
        let text = SMALL.replace("OFFSET 0 10 0", "OFFSET 0 1x 0");
        assert_error_at(&text, 8, "bad number `1x` (OFFSET)");
        let text = SMALL.replace("OFFSET 0 10 0", "OFFSET 0 10");
        assert_error_at(&text, 8, "expected 3 numbers after `OFFSET`, found 2");
        let text = SMALL.replace("Frame Time: 0.0333333", "Frame Time: 0");
        assert_error_at(&text, 18, "bad frame time `0`");
        let text = SMALL.replace("Frame Time: 0.0333333", "Frame Time: 1e300");
        assert_error_at(&text, 18, "bad frame time `1e300`");
        let text = SMALL.replace("Frames: 2", "Frames: two");
        assert_error_at(&text, 17, "bad frame count `two`");
    }

    #[test]
    fn structural_errors_name_the_line() {
        let text = SMALL.replace("    End Site", "    Ending Site");
        assert_error_at(&text, 10, "unknown keyword `Ending`");
        let text = SMALL.replace("CHANNELS 3 Yrotation", "CHANNELS 3 Wrotation");
        assert_error_at(&text, 9, "unknown channel `Wrotation`");
        let text = SMALL.replace("CHANNELS 3 Yrotation Xrotation", "CHANNELS 3 Xrotation Xrotation");
        assert_error_at(&text, 9, "channel `Xrotation` listed twice");
        let text = SMALL.replace("CHANNELS 3 Yrotation", "CHANNELS 4 Yrotation");
        assert_error_at(&text, 9, "`CHANNELS 4` lists 3 channel names");
        let text = SMALL.replace("CHANNELS 3 Yrotation", "CHANNELS 7 Yrotation");
        assert_error_at(&text, 9, "bad channel count `7`");
        let text = SMALL.replace("  JOINT Chest\n  {", "  JOINT Chest\n  OFFSET 1 1 1");
        assert_error_at(&text, 7, "expected `{` to open `Chest`, found `OFFSET`");
        let text = SMALL.replace("    OFFSET 0 10 0\n", "");
        assert_error_at(&text, 13, "`Chest` (line 6) has no `OFFSET`");
        let text = SMALL.replace("}\nMOTION", "MOTION");
        assert_error_at(&text, 15, "`MOTION` while `Hips` (line 2) is still open");
        let text = SMALL.replace("HIERARCHY", "HIERARCHIE");
        assert_error_at(&text, 1, "expected `HIERARCHY`");
        let text = SMALL.replace("      OFFSET 0 5 0", "      OFFSET 0 5 0\n      CHANNELS 1 Xrotation");
        assert_error_at(&text, 13, "`CHANNELS` in an `End Site`");
        assert_error_at("", 1, "empty file");
        assert_error_at("HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 1\n", 2, "no `ROOT` before `MOTION`");
    }

    #[test]
    fn refuses_absurd_sizes_before_allocating() {
        // 10^9 frames x 9 channels: refused from the header alone.
        let text = SMALL.replace("Frames: 2", "Frames: 1000000000");
        let e = parse_err(&text);
        assert!(matches!(e, MocapError::TooLarge { .. }), "{e}");
        assert!(e.to_string().contains("line 17"), "{e}");
        // Below the caps but far more than the text holds: an ordinary truncation error.
        let text = SMALL.replace("Frames: 2", "Frames: 9000000");
        assert_error_at(&text, 20, "2 of the 9000000 frames");
        // Deep nesting does not overflow the stack; the joint cap stops it.
        let mut deep = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
        for _ in 0..(MAX_JOINTS + 10) {
            deep.push_str("JOINT j\n{\nOFFSET 0 0 0\n");
        }
        assert!(matches!(parse_err(&deep), MocapError::TooLarge { .. }));
    }

    #[test]
    fn zero_frames_parse() {
        let text = SMALL.replace("Frames: 2", "Frames: 0").replace("1 2 3 0 0 0 0 0 0\n4 5 6 10 20 30 40 50 60\n", "");
        let b = Bvh::parse(&text, "t.bvh").unwrap();
        assert_eq!(b.frame_count(), 0);
    }

    #[test]
    fn truncated_and_mangled_files_never_panic() {
        // Every prefix, and a few thousand single-byte corruptions (seeded, so reproducible):
        // each either parses (and then runs through forward kinematics) or is an error.
        let run = |text: &str| {
            if let Ok(b) = Bvh::parse(text, "m.bvh") {
                b.world_positions(crate::fk::OffsetMode::Replace);
            }
        };
        for i in 0..=SMALL.len() {
            run(&SMALL[..i]);
        }
        let alphabet = b" \t\n\r{}0123456789.-eE+xNaIfOFSETJiMR";
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..5000 {
            let mut bytes = SMALL.as_bytes().to_vec();
            for _ in 0..1 + next() % 3 {
                let at = (next() % bytes.len() as u64) as usize;
                bytes[at] = alphabet[(next() % alphabet.len() as u64) as usize];
            }
            run(&String::from_utf8(bytes).unwrap());
        }
    }

    #[test]
    fn read_names_the_path() {
        let e = Bvh::read("/nonexistent/dir/x.bvh").unwrap_err();
        assert!(matches!(e, MocapError::Io { .. }));
        assert!(e.to_string().starts_with("/nonexistent/dir/x.bvh: "), "{e}");
    }
}
