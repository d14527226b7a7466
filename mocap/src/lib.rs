//! BVH motion capture to body15 joint positions in metres.
//!
//! Layers, each usable on its own:
//! - [`bvh`]: a reader for any BVH hierarchy ([`Bvh::parse`], [`Bvh::read`]), with errors that
//!   name the file and line;
//! - [`fk`]: forward kinematics to world transforms and positions
//!   ([`Bvh::world_positions`]), with the "position channels replace or add to the OFFSET"
//!   choice made explicit ([`OffsetMode`]);
//! - [`rig`]: adapters from the three rigs of the shared data (Bandai, CMU 3ds Max, CMU
//!   MotionBuilder) to body15, detected from joint names ([`Rig::detect`]); the mapping table
//!   and the measured reasons for it are documented there;
//! - [`resample`]: linear resampling of positions to a target frame rate.
//!
//! [`load_body15`] chains them: read, detect, map, drop the T-pose frame, resample.

pub mod bvh;
pub mod error;
pub mod fk;
pub mod resample;
pub mod rig;
#[cfg(test)]
mod testutil;

pub use bvh::{Bvh, Channel, Joint};
pub use error::MocapError;
pub use fk::{OffsetMode, Positions, Transform};
pub use rig::Rig;

use std::path::Path;

/// The frame rate [`LoadOptions::default`] resamples to (the rate of the Bandai data and of
/// the model's clips).
pub const DEFAULT_FPS: f64 = 30.0;

/// One clip of one person as body15 joint positions.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// Frames per second of `joints`.
    pub fps: f32,
    /// Per frame, the 15 joints in `potr3d_core::BODY15` order, in metres, in the file's world
    /// axes (Y up, right-handed; see [`rig`]).
    pub joints: Vec<[[f32; 3]; 15]>,
    /// Where the clip came from (the path as given).
    pub source: String,
    /// The rig it was read with.
    pub rig: Rig,
}

/// Options of [`load_body15_with`]; every `None` means "what the rig says".
#[derive(Debug, Clone, PartialEq)]
pub struct LoadOptions {
    /// Resample to this rate; `None` keeps the file's own rate.
    pub target_fps: Option<f64>,
    /// Use this rig instead of detecting it from joint names.
    pub rig: Option<Rig>,
    /// Override the rig's [`OffsetMode`] (for experiments and negative controls).
    pub offset_mode: Option<OffsetMode>,
    /// Override how many leading frames are dropped (the rig's T-pose frames).
    pub drop_leading_frames: Option<usize>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { target_fps: Some(DEFAULT_FPS), rig: None, offset_mode: None, drop_leading_frames: None }
    }
}

/// Reads a BVH file of a known rig as body15 in metres, resampled to `target_fps`.
pub fn load_body15(path: impl AsRef<Path>, target_fps: f64) -> Result<Motion, MocapError> {
    load_body15_with(path, &LoadOptions { target_fps: Some(target_fps), ..LoadOptions::default() })
}

/// [`load_body15`] with every choice explicit.
pub fn load_body15_with(path: impl AsRef<Path>, options: &LoadOptions) -> Result<Motion, MocapError> {
    let bvh = Bvh::read(path)?;
    body15_from_bvh(&bvh, options)
}

/// Maps an already parsed file to body15 (see [`load_body15_with`]).
pub fn body15_from_bvh(bvh: &Bvh, options: &LoadOptions) -> Result<Motion, MocapError> {
    let file = || bvh.name.clone();
    if let Some(fps) = options.target_fps {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(MocapError::InvalidArgument {
                file: file(),
                message: format!("target frame rate {fps} (expected a positive number)"),
            });
        }
    }
    let rig = match options.rig {
        Some(rig) => rig,
        None => Rig::detect(bvh)?,
    };
    let mut frames = rig.body15_frames(bvh, options.offset_mode)?;
    let drop = options.drop_leading_frames.unwrap_or(rig.leading_frames_to_drop());
    if frames.len() <= drop {
        return Err(MocapError::Empty {
            file: file(),
            message: format!("{} frames, none left after dropping {drop} leading frame(s)", frames.len()),
        });
    }
    frames.drain(..drop);
    let src_fps = bvh.fps();
    if let Some(target) = options.target_fps {
        let count = resample::output_frame_count(frames.len(), src_fps, target);
        if count as u64 > bvh::MAX_FRAMES {
            return Err(MocapError::TooLarge {
                file: file(),
                message: format!(
                    "resampling {} frames from {src_fps} to {target} fps gives {count} frames, more than {}",
                    frames.len(),
                    bvh::MAX_FRAMES
                ),
            });
        }
    }
    let (fps, joints) = match options.target_fps {
        Some(target) => (target, resample::resample(&frames, src_fps, target)),
        None => (src_fps, frames),
    };
    Ok(Motion { fps: fps as f32, joints, source: file(), rig })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{bvh, cmu_mb};

    /// A MotionBuilder-named clip at 120 fps: a T-pose frame with the root at y = 100, then
    /// eight frames with the root at y = 1 ... 8 (CMU units).
    fn mb_clip(frames: usize) -> Bvh {
        let lines: Vec<String> = (0..frames).map(|i| format!("0 {} 0 0 0 0", if i == 0 { 100 } else { i })).collect();
        let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
        bvh(&cmu_mb(), &refs)
    }

    #[test]
    fn motionbuilder_t_pose_is_dropped_then_resampled() {
        let u = 0.056444f32;
        let m = body15_from_bvh(&mb_clip(9), &LoadOptions::default()).unwrap();
        assert_eq!(m.rig, Rig::CmuMotionBuilder);
        assert_eq!(m.fps, 30.0);
        // Source frames 1..=8 at 120 fps -> 30 fps keeps frames 1 and 5; the pelvis is two
        // units below the root.
        assert_eq!(m.joints.len(), 2);
        assert!((m.joints[0][0][1] - (1.0 - 2.0) * u).abs() < 1e-6, "{:?}", m.joints[0][0]);
        assert!((m.joints[1][0][1] - (5.0 - 2.0) * u).abs() < 1e-6);
        // Negative control: keeping the T-pose puts it first.
        let keep = LoadOptions { drop_leading_frames: Some(0), target_fps: None, ..LoadOptions::default() };
        let m = body15_from_bvh(&mb_clip(9), &keep).unwrap();
        assert_eq!(m.joints.len(), 9);
        assert!((m.joints[0][0][1] - 98.0 * u).abs() < 1e-5);
        assert!((m.fps - 120.0).abs() < 0.01);
    }

    #[test]
    fn nothing_left_and_bad_rates_are_errors() {
        let e = body15_from_bvh(&mb_clip(1), &LoadOptions::default()).unwrap_err();
        assert!(matches!(e, MocapError::Empty { .. }), "{e}");
        assert!(e.to_string().contains("none left after dropping 1 leading frame"), "{e}");
        for fps in [0.0, -30.0, f64::NAN, f64::INFINITY] {
            let o = LoadOptions { target_fps: Some(fps), ..LoadOptions::default() };
            let e = body15_from_bvh(&mb_clip(3), &o).unwrap_err();
            assert!(matches!(e, MocapError::InvalidArgument { .. }), "{e}");
        }
        let o = LoadOptions { target_fps: Some(1e12), ..LoadOptions::default() };
        let e = body15_from_bvh(&mb_clip(3), &o).unwrap_err();
        assert!(matches!(e, MocapError::TooLarge { .. }), "{e}");
        let e = load_body15("/nonexistent/a.bvh", 30.0).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/a.bvh: "), "{e}");
    }

    #[test]
    fn an_explicit_rig_is_used_instead_of_detection() {
        let o = LoadOptions { rig: Some(Rig::CmuMax), ..LoadOptions::default() };
        let e = body15_from_bvh(&mb_clip(3), &o).unwrap_err().to_string();
        assert!(e.contains("not a cmu-3dsmax skeleton"), "{e}");
    }
}
