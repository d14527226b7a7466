//! `--engine`, `--threads` and `--weights`: which engine runs the `.onnx` and how many clips
//! run at once, shared by `lift`, `eval` and `bench lift`.

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use potr3d_runtime::{EngineKind, LoadOptions, Model};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, PartialEq, Eq, Debug, ValueEnum)]
pub enum EngineArg {
    /// tract: pure Rust, any CPU, nothing to install.
    Tract,
    /// onnxruntime (ORT_DYLIB_PATH, or the wheel scripts/setup-python.sh installs into .venv).
    Ort,
    /// candle, on the model's weights (--weights, default: the .safetensors beside the .onnx).
    Candle,
}

#[derive(Args, Clone, Debug)]
pub struct EngineFlags {
    /// The engine that runs the model.
    #[arg(long, value_enum, default_value = "tract")]
    pub engine: EngineArg,
    /// Clips lifted at once, one thread each [default: every core].
    #[arg(long)]
    pub threads: Option<usize>,
    /// The candle engine's weights [default: the .onnx's path with .safetensors].
    #[arg(long)]
    pub weights: Option<PathBuf>,
}

/// ", 9 transformer blocks fused" when the tract engine fused any (lift's and bench's lines).
pub fn fused_note(model: &Model) -> String {
    match model.fused_blocks() {
        0 => String::new(),
        n => format!(", {n} transformer blocks fused"),
    }
}

impl EngineFlags {
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1)
    }

    /// The model at `onnx`, run by the chosen engine.
    pub fn open(&self, onnx: &Path) -> Result<Model> {
        if self.threads == Some(0) {
            anyhow::bail!("--threads must be at least 1");
        }
        if self.weights.is_some() && self.engine != EngineArg::Candle {
            anyhow::bail!("--weights is for --engine candle (tract and ort read the weights from the .onnx)");
        }
        let kind = match self.engine {
            EngineArg::Tract => EngineKind::Tract,
            EngineArg::Ort => EngineKind::Ort,
            EngineArg::Candle => {
                let weights = self.weights.clone().unwrap_or_else(|| onnx.with_extension("safetensors"));
                return Model::with_engine(onnx, |info| {
                    Ok(Box::new(potr3d_model::engine::CandleEngine::load(&weights, &info.config)?) as Box<dyn potr3d_runtime::Engine>)
                })
                .with_context(|| format!("--engine candle with the weights {}", weights.display()));
            }
        };
        Ok(Model::load_with(onnx, LoadOptions { engine: kind, threads: self.threads(), ..LoadOptions::default() })?)
    }
}
