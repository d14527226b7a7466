//! Model loading from bytes: the ONNX protobuf parse, potr3d's metadata, op, opset and
//! initializer checks, then tract's translation of what passes them.
#![no_main]
use libfuzzer_sys::fuzz_target;
use potr3d_runtime::Model;

fuzz_target!(|data: &[u8]| {
    if let Err(e) = Model::from_bytes(data, "fuzz.onnx", None) {
        assert!(e.to_string().starts_with("fuzz.onnx: "));
    }
});
