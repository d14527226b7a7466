//! Shared, framework-free pieces of potr3d: the joint set, the camera model, the JSON file
//! formats, dense clip packing and the seeded random generator.
//!
//! Both the candle side (model, exporter, trainer) and the tract runtime depend on this crate,
//! and it depends on neither, so the runtime never links candle.

pub mod batch;
pub mod camera;
pub mod clip;
pub mod coco;
pub mod contract;
pub mod formats;
pub mod metrics;
pub mod rng;
pub mod skeleton;
pub mod synthetic;

pub use camera::{ImageSize, Intrinsics};
pub use skeleton::{JointSet, BODY15};
