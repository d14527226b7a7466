//! MMPose predictions reader: any bytes give gapless frames of COCO-17 points with scores in
//! [0, 1], or an error naming the file.
#![no_main]
use libfuzzer_sys::fuzz_target;
use potr3d_core::formats::mmpose::mmpose_from_bytes;

fuzz_target!(|data: &[u8]| {
    match mmpose_from_bytes(data, "fuzz.json") {
        Ok(d) => {
            assert!(d.frames.windows(2).all(|w| w[0].frame + 1 == w[1].frame));
            assert!(d.frames.iter().flat_map(|f| &f.detections).all(|p| p.keypoints.len() == 17
                && p.keypoints.iter().all(|k| (0.0..=1.0).contains(&k.score))));
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.json: ")),
    }
});
