//! potr3d.tracks2d.v1 reader: any bytes give a value or an error naming the file, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use potr3d_core::clip::Timeline;
use potr3d_core::formats::Tracks2d;

fuzz_target!(|data: &[u8]| {
    match Tracks2d::from_bytes(data, "fuzz.json", 0.3) {
        Ok(t) => {
            // What `lift` does next with a valid file: lay it on a timeline.
            let _ = Timeline::new(&t.frames);
            let _ = t.to_file();
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.json: ")),
    }
});
