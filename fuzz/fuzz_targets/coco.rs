//! COCO keypoint results reader: any bytes give frames or an error naming the file.
#![no_main]
use libfuzzer_sys::fuzz_target;
use potr3d_core::coco::coco_from_bytes;

fuzz_target!(|data: &[u8]| {
    match coco_from_bytes(data, "fuzz.json") {
        Ok((frames, _)) => assert!(frames.windows(2).all(|w| w[0].frame + 1 == w[1].frame)),
        Err(e) => assert!(e.to_string().starts_with("fuzz.json: ")),
    }
});
