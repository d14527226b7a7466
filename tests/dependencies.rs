//! The arrows between the crates (ARCHITECTURE.md): the runtime never links candle or the
//! candle side, directly or through another crate, and the lower crates never reach up.

fn normal_dependencies(package: &str) -> String {
    let out = std::process::Command::new(env!("CARGO"))
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none", "-p", package])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("runs cargo tree");
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// The crate names (first word of each line) in `package`'s normal dependency tree, itself
/// excluded.
fn dependency_names(package: &str) -> Vec<String> {
    normal_dependencies(package).lines().filter_map(|l| l.split_whitespace().next().map(str::to_string)).filter(|n| n != package).collect()
}

/// The arrows that must never exist: (crate, crates it must not reach).
const FORBIDDEN: &[(&str, &[&str])] = &[
    // The runtime uses potr3d-kernels' candle-free inference forward (`default-features = false`).
    ("potr3d-runtime", &["candle-core", "candle-nn", "potr3d-model", "potr3d-train", "potr3d-export"]),
    (
        "potr3d-core",
        &[
            "potr3d-mocap",
            "potr3d-augment",
            "potr3d-track",
            "potr3d-model",
            "potr3d-kernels",
            "potr3d-runtime",
            "candle-core",
            "tract-onnx",
        ],
    ),
    ("potr3d-kernels", &["potr3d-model", "potr3d-core", "potr3d-train"]),
    ("potr3d-model", &["potr3d-train", "potr3d-export", "potr3d-runtime", "potr3d-eval", "tract-onnx"]),
    ("potr3d-train", &["potr3d-export", "potr3d-runtime", "potr3d-eval", "tract-onnx"]),
    ("potr3d-export", &["potr3d-train", "potr3d-runtime", "potr3d-eval"]),
    ("potr3d-eval", &["potr3d-train", "potr3d-export"]),
];

fn violations(rules: &[(&str, &[&str])]) -> Vec<String> {
    let mut bad = vec![];
    for (package, never) in rules {
        let deps = dependency_names(package);
        for n in *never {
            if deps.iter().any(|d| d == n) {
                bad.push(format!("{package} -> {n}"));
            }
        }
    }
    bad
}

#[test]
fn the_runtime_does_not_depend_on_candle() {
    let runtime = normal_dependencies("potr3d-runtime");
    assert!(runtime.contains("tract-onnx"), "{runtime}");
    assert!(!runtime.contains("candle"), "the runtime links candle:\n{runtime}");
    // Negative control: the same query sees candle under the exporter.
    assert!(normal_dependencies("potr3d-export").contains("candle-core"));
}

#[test]
fn no_forbidden_arrow_exists() {
    let bad = violations(FORBIDDEN);
    assert!(bad.is_empty(), "forbidden dependencies: {bad:?}");
    // Negative control: arrows that do exist are seen by the same check.
    let existing: &[(&str, &[&str])] = &[("potr3d-train", &["potr3d-model"]), ("potr3d-export", &["candle-core"])];
    assert_eq!(violations(existing), ["potr3d-train -> potr3d-model", "potr3d-export -> candle-core"]);
}
