//! The `potr3d` command line: a thin layer over the model, exporter and runtime crates.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use potr3d_core::formats::{write_atomic, Tracks2d};
use potr3d_model::{Config, Lifter};
use potr3d_runtime::{LiftOptions, Model};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "potr3d", version, about = "Smooth metric 3D poses of everyone in a video, from tracked 2D keypoints (POTR-3D)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Export a candle model (config + safetensors weights, or seeded random weights) to ONNX.
    Export(ExportArgs),
    /// Lift tracked 2D keypoints (potr3d.tracks2d.v1) to 3D poses (potr3d.poses3d.v1) with tract.
    Lift(LiftArgs),
    /// Print what a model file says about itself.
    Describe {
        /// The .onnx model.
        model: PathBuf,
    },
    /// Write a procedural sample (people walking across a fixed camera) as potr3d.tracks2d.v1.
    Sample {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 90)]
        frames: usize,
        #[arg(long, default_value_t = 2)]
        people: usize,
        /// Pixel noise added to every keypoint.
        #[arg(long, default_value_t = 1.5)]
        noise: f32,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Write the default model config as JSON.
    Config {
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Args)]
struct ExportArgs {
    /// Model config (JSON); the default config when omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Trained weights (safetensors written by potr3d).
    #[arg(long, conflicts_with = "init")]
    weights: Option<PathBuf>,
    /// Initialise the weights instead of loading them: only "random" exists.
    #[arg(long, value_parser = ["random"])]
    init: Option<String>,
    /// Seed of --init random.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output .onnx file.
    #[arg(long)]
    out: PathBuf,
    /// Also save the weights used (useful with --init random).
    #[arg(long)]
    save_weights: Option<PathBuf>,
}

#[derive(Args)]
struct LiftArgs {
    /// Input keypoints, potr3d.tracks2d.v1 JSON.
    input: PathBuf,
    /// The .onnx model.
    #[arg(long)]
    model: PathBuf,
    /// Output poses, potr3d.poses3d.v1 JSON.
    #[arg(long)]
    out: PathBuf,
    /// Frames shared by consecutive clips of a long input (default T_max / 3).
    #[arg(long)]
    overlap: Option<usize>,
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Export(a) => export(a),
        Command::Lift(a) => lift(a),
        Command::Describe { model } => describe(model),
        Command::Config { out } => write_config(out),
        Command::Sample { out, frames, people, noise, seed } => sample(out, frames, people, noise, seed),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn export(a: ExportArgs) -> Result<()> {
    let dev = candle_core::Device::Cpu;
    let cfg = match &a.config {
        Some(p) => Some(Config::from_file(p)?),
        None => None,
    };
    let lifter = match (&a.weights, a.init.as_deref()) {
        (Some(w), None) => Lifter::load(w, cfg.as_ref(), &dev)?,
        (None, Some("random")) => Lifter::random(&cfg.unwrap_or_default(), a.seed, &dev)?,
        _ => bail!("give either --weights W.safetensors or --init random"),
    };
    if let Some(p) = &a.save_weights {
        lifter.save(p)?;
    }
    let model = potr3d_export::export_to_file(&lifter, &a.out, &Default::default())?;
    let graph = model.graph.as_ref().expect("exported graph");
    let cfg = &lifter.cfg;
    println!(
        "wrote {} ({}: {} parameters, {:.3} GFLOP per clip of T={} N={}, {} nodes, {} initializers, opset {})",
        a.out.display(),
        cfg.name,
        lifter.param_count(),
        cfg.flops_per_clip(cfg.t_max, cfg.n_max) as f64 * 1e-9,
        cfg.t_max,
        cfg.n_max,
        graph.node.len(),
        graph.initializer.len(),
        potr3d_export::OPSET
    );
    Ok(())
}

fn lift(a: LiftArgs) -> Result<()> {
    let model = Model::load(&a.model)?;
    let tracks = Tracks2d::read(&a.input, model.info().mask_threshold)?;
    let bar = ProgressBar::new(0).with_style(ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} clips {elapsed} ETA {eta}").expect("template"));
    bar.set_message("lifting");
    let poses = model.lift(&tracks, &LiftOptions { overlap: a.overlap }, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let json = serde_json::to_vec(&poses).context("serialising the poses")?;
    write_atomic(&a.out, &json).with_context(|| format!("{}: cannot write", a.out.display()))?;
    let people: usize = poses.frames.iter().map(|f| f.people.len()).sum();
    println!("wrote {} ({} frames, {} person-frames, model {})", a.out.display(), poses.frames.len(), people, poses.model.name);
    if tracks.camera_defaulted {
        println!("note: the input has no camera; assumed focal {} px at the image centre", potr3d_core::camera::DEFAULT_FOCAL_PX);
    }
    Ok(())
}

fn describe(path: PathBuf) -> Result<()> {
    let model = Model::load(&path)?;
    println!("{}", serde_json::to_string_pretty(model.info())?);
    Ok(())
}

fn write_config(out: Option<PathBuf>) -> Result<()> {
    let json = serde_json::to_string_pretty(&Config::default())? + "\n";
    match out {
        Some(p) => write_atomic(&p, json.as_bytes()).with_context(|| format!("{}: cannot write", p.display()))?,
        None => print!("{json}"),
    }
    Ok(())
}

fn sample(out: PathBuf, frames: usize, people: usize, noise: f32, seed: u64) -> Result<()> {
    if frames == 0 || people == 0 || frames > 100_000 || people > 16 {
        bail!("--frames must be in 1..=100000 and --people in 1..=16");
    }
    if !(noise.is_finite() && noise >= 0.0) {
        bail!("--noise must be a non-negative number of pixels");
    }
    let (file, _) = potr3d_core::synthetic::walking_scene(frames, people, noise, seed);
    let json = serde_json::to_vec(&file)?;
    write_atomic(&out, &json).with_context(|| format!("{}: cannot write", out.display()))?;
    println!("wrote {} ({frames} frames, {people} people walking, seed {seed})", out.display());
    Ok(())
}
