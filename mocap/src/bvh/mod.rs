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

mod hierarchy;
mod motion;
#[cfg(test)]
mod tests;

use crate::error::MocapError;
use hierarchy::parse_hierarchy;
use motion::parse_motion;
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
