//! Shared, framework-free pieces of potr3d: the joint set, the camera model, the JSON file
//! formats and their readers, the exporter/runtime contract, metrics, dense clip packing and the
//! seeded random generator.
//!
//! Both the candle side (model, exporter, trainer) and the tract runtime depend on this crate,
//! and it depends on neither, so the runtime never links candle.

pub mod batch;
pub mod bones;
pub mod camera;
pub mod clip;
pub mod contract;
pub mod engine;
pub mod formats;
pub mod metrics;
pub mod rng;
pub mod skeleton;
pub mod synthetic;

/// COCO keypoint results, a format among the others (kept at this path for its users).
pub use formats::coco;

pub use camera::{ImageSize, Intrinsics};
pub use skeleton::{JointSet, BODY15};
