//! `potr3d.poses3d.v1`, metric 3D joints out: what `potr3d lift` writes, and its reader.

use super::error::{err, FormatError};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const POSES3D_FORMAT: &str = "potr3d.poses3d.v1";

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Poses3dFile {
    pub format: String,
    pub joints: Vec<String>,
    pub parents: Vec<i32>,
    pub units: String,
    pub axes: String,
    pub camera: CameraRecord,
    pub fps: f32,
    pub model: ModelRecord,
    pub frames: Vec<Frame3d>,
}

/// The camera the poses are expressed in, and whether it was given or assumed.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CameraRecord {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: f32,
    pub height: f32,
    /// "input" when the tracks file gave the intrinsics, otherwise a note of what was assumed.
    pub source: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ModelRecord {
    pub name: String,
    pub sha256: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Frame3d {
    pub frame: u64,
    pub people: Vec<Person3d>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Person3d {
    pub id: i64,
    pub joints: Vec<[f32; 3]>,
}

pub const POSES3D_UNITS: &str = "m";
pub const POSES3D_AXES: &str = "camera: x right, y down, z forward";

impl Poses3dFile {
    pub fn read(path: &Path) -> Result<Self, FormatError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| err(&name, "file", format!("cannot read: {e}")))?;
        let file: Poses3dFile = serde_json::from_slice(&bytes)
            .map_err(|e| err(&name, format!("line {} column {}", e.line(), e.column()), format!("not a {POSES3D_FORMAT} file: {e}")))?;
        if file.format != POSES3D_FORMAT {
            return Err(err(&name, "format", format!("expected \"{POSES3D_FORMAT}\", found \"{}\"", file.format)));
        }
        Ok(file)
    }
}
