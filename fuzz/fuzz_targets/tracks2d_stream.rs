//! The streamed potr3d.tracks2d.v1 reader (what `potr3d lift` uses) against the whole-file
//! reader: any bytes give no panic, and the two agree: both accept with the same frames, or both
//! refuse, or the stream says the file must be read whole.
#![no_main]
use libfuzzer_sys::fuzz_target;
use potr3d_core::formats::{stream_tracks2d_from, StreamError, TrackedFrame, Tracks2d, Tracks2dHeader, Tracks2dSink};

#[derive(Default)]
struct Collect {
    frames: Vec<TrackedFrame>,
}

impl Tracks2dSink for Collect {
    type Error = ();
    fn header(&mut self, _: &Tracks2dHeader) -> Result<(), ()> {
        Ok(())
    }
    fn frame(&mut self, frame: TrackedFrame) -> Result<(), ()> {
        self.frames.push(frame);
        Ok(())
    }
}

fuzz_target!(|data: &[u8]| {
    let mut sink = Collect::default();
    let streamed = stream_tracks2d_from(data, "fuzz.json", 0.3, &mut sink);
    let whole = Tracks2d::from_bytes(data, "fuzz.json", 0.3);
    match (streamed, whole) {
        (Ok(_), Ok(w)) => assert!(sink.frames == w.frames, "the streamed frames differ from the whole file's"),
        (Err(StreamError::Format(e)), Err(_)) => assert!(e.to_string().starts_with("fuzz.json: ")),
        (Err(StreamError::Unstreamable(_)), _) => {}
        (Ok(_), Err(e)) => panic!("the stream accepted what the whole-file reader refuses: {e}"),
        (Err(StreamError::Format(e)), Ok(_)) => panic!("the stream refused a valid file: {e}"),
        (Err(StreamError::Sink(())), _) => unreachable!("the sink never fails"),
    }
});
