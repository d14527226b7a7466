//! The runtime must never link candle, directly or through another crate.

fn normal_dependencies(package: &str) -> String {
    let out = std::process::Command::new(env!("CARGO"))
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none", "-p", package])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("runs cargo tree");
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_runtime_does_not_depend_on_candle() {
    let runtime = normal_dependencies("potr3d-runtime");
    assert!(runtime.contains("tract-onnx"), "{runtime}");
    assert!(!runtime.contains("candle"), "the runtime links candle:\n{runtime}");
    // Negative control: the same query sees candle under the exporter.
    assert!(normal_dependencies("potr3d-export").contains("candle-core"));
}
