//! BVH reader and rig mapping: any text gives a motion or an error naming the file.
#![no_main]
use libfuzzer_sys::fuzz_target;
use potr3d_mocap::{body15_from_bvh, Bvh, LoadOptions};

fuzz_target!(|data: &[u8]| {
    // As `Bvh::read` does: lossy UTF-8.
    let text = String::from_utf8_lossy(data);
    match Bvh::parse(&text, "fuzz.bvh") {
        Ok(b) => {
            let _ = b.world_positions(potr3d_mocap::OffsetMode::Replace);
            if let Err(e) = body15_from_bvh(&b, &LoadOptions::default()) {
                assert!(e.to_string().starts_with("fuzz.bvh"));
            }
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.bvh")),
    }
});
