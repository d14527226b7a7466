//! OpenPose keypoints file reader: any bytes give persons of 18 or 25 finite points with
//! non-negative scores, or an error naming the file.
#![no_main]
use libfuzzer_sys::fuzz_target;
use potr3d_core::formats::openpose::parse_openpose_file;

fuzz_target!(|data: &[u8]| {
    match parse_openpose_file(data, "fuzz.json") {
        Ok(people) => assert!(people.iter().all(|p| (p.points.len() == 18 || p.points.len() == 25)
            && p.points.iter().all(|q| q.iter().all(|v| v.is_finite()) && q[2] >= 0.0))),
        Err(e) => assert!(e.to_string().starts_with("fuzz.json: ")),
    }
});
