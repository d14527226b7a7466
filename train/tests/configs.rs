//! Every training config under `experiments/` is one the trainer takes as it stands: it parses
//! as a `TrainConfig` (unknown fields refused) and validates. Configs are written by hand and by
//! scripts, and a typo would otherwise show only when a long run starts.

use potr3d_train::TrainConfig;
use std::path::{Path, PathBuf};

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments")
}

/// The training configs: every `.json` under experiments/ except eval results.
fn configs(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n != "results") {
                configs(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "json") {
            out.push(p);
        }
    }
}

fn check(text: &str) -> Result<(), String> {
    let cfg: TrainConfig = serde_json::from_str(text).map_err(|e| e.to_string())?;
    cfg.validate().map_err(|e| e.to_string())
}

#[test]
fn every_experiment_config_parses_and_validates() {
    let mut found = vec![];
    configs(&experiments(), &mut found);
    assert!(found.len() >= 20, "only {} configs found under {}", found.len(), experiments().display());
    let bad: Vec<String> =
        found.iter().filter_map(|p| check(&std::fs::read_to_string(p).unwrap()).err().map(|e| format!("{}: {e}", p.display()))).collect();
    assert!(bad.is_empty(), "{bad:#?}");

    // Negative controls on one of them: a misspelt field, and a value out of range.
    let text = std::fs::read_to_string(experiments().join("h10-limb-mix.json")).unwrap();
    assert!(check(&text).is_ok());
    let typo = text.replacen("\"lambda\"", "\"lamdba\"", 1);
    assert!(check(&typo).unwrap_err().contains("lamdba"));
    let zero_lr = text.replacen("\"lr\": 0.0002", "\"lr\": 0.0", 1);
    assert_ne!(zero_lr, text);
    assert!(check(&zero_lr).is_err());
}
