//! `potr3d bench ...`: the data engine, the training step (naive beside fused) and the deployer.
//! The runtime comparison (candle / tract / onnxruntime) is a cargo bench, `benches/runtimes.rs`,
//! because onnxruntime is only a development dependency.

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use potr3d_model::Config;
use potr3d_runtime::{LiftOptions, Model};
use potr3d_train::bench::{candle_matmul_peak, median, time_path, StepTimes, TrainPath};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Frames per second of the deployer: COCO results without ids -> tracker -> clips -> tract,
    /// on one thread (tract runs single-threaded here).
    Lift {
        #[arg(long, default_value = "models/potr3d.onnx")]
        model: PathBuf,
        /// Frames of the synthetic 30 fps input.
        #[arg(long, default_value_t = 900)]
        frames: usize,
        #[arg(long, default_value_t = 3)]
        people: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// Training-step speed of the candle lifter on augmented clips.
    Train {
        /// Model config (JSON); the default config when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        data: PathBuf,
        #[arg(long, default_value_t = 16)]
        batch: usize,
        #[arg(long, default_value_t = 5)]
        steps: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Threads for candle's matmuls, the fused kernels and the data engine [default: the
        /// machine's cores].
        #[arg(long)]
        threads: Option<usize>,
        /// Also draw the step times as a bar chart (PNG).
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Internal: time only this path ("naive", "fused-ops" or "fused-blocks") and print JSON.
        #[arg(long, hide = true)]
        only: Option<String>,
    },
    /// Clips per second of the data engine (T and N from the augmentation config).
    Augment {
        #[arg(long)]
        data: PathBuf,
        #[arg(long, default_value_t = 2000)]
        count: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Augment { data, count, seed } => bench_augment(data, count, seed),
        BenchCommand::Lift { model, frames, people, repeats } => bench_lift(model, frames, people, repeats),
        BenchCommand::Train { config, data, batch, steps, seed, threads, plot, only } => {
            let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            bench_train(TrainBench { config, data, batch, steps, seed, threads, plot }, only)
        }
    }
}

fn bench_augment(data: PathBuf, count: usize, seed: u64) -> Result<()> {
    if count == 0 {
        bail!("--count must be positive");
    }
    let cfg = potr3d_augment::AugmentConfig { persons_min: 3, ..Default::default() };
    let motions = potr3d_augment::dataset::load_motions(&data, 2)?;
    let gen = potr3d_augment::Generator::new(cfg.clone(), motions, seed)?;
    gen.clips(0, 50, 1)?; // warm-up
    let mut times = vec![];
    for rep in 0..5 {
        let t0 = std::time::Instant::now();
        let clips = gen.clips(1000 + rep * count as u64, count, 1)?;
        times.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(clips);
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!(
        "data engine, T={} N={} (all slots filled), one thread: {:.0} clips/s (median of 5 runs of {count} clips; min {:.0}, max {:.0})",
        cfg.frames,
        cfg.persons_max,
        count as f64 / median,
        count as f64 / times[times.len() - 1],
        count as f64 / times[0]
    );
    Ok(())
}

/// `potr3d bench train`: the naive candle path with glibc's default allocator (timed in a child
/// process, since the allocator is tuned at start-up), the naive path with the tuned allocator,
/// the fused ops, and the fused blocks the trainer uses, on the same batches, with `threads`
/// threads for candle's matmuls and the fused kernels.
/// The settings of `potr3d bench train`.
struct TrainBench {
    config: Option<PathBuf>,
    data: PathBuf,
    batch: usize,
    steps: usize,
    seed: u64,
    threads: usize,
    plot: Option<PathBuf>,
}

fn bench_train(args: TrainBench, only: Option<String>) -> Result<()> {
    use potr3d_train::step::TrainBatch;
    let TrainBench { config, data, batch, steps, seed, threads, plot } = args;
    // Before minutes of timing: the chart must have somewhere to go.
    if let Some(p) = &plot {
        let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
        if !dir.is_dir() {
            bail!("{}: --plot: the folder {} does not exist", p.display(), dir.display());
        }
    }
    if batch == 0 || steps == 0 || threads == 0 {
        bail!("--batch, --steps and --threads must be positive");
    }
    // candle's CPU matmul reads this at every call.
    std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    let dev = candle_core::Device::Cpu;
    let cfg = match &config {
        Some(p) => Config::from_file(p)?,
        None => Config::default(),
    };
    let aug = potr3d_augment::AugmentConfig { frames: cfg.t_max, persons_max: cfg.n_max, persons_min: cfg.n_max, ..Default::default() };
    let gen = potr3d_augment::Generator::new(aug, potr3d_augment::dataset::load_motions(&data, 2)?, seed)?;
    let batches: Vec<TrainBatch> = (0..steps + 1)
        .map(|s| {
            TrainBatch::from_clips(&gen.clips((s * batch) as u64, batch, threads)?, cfg.mask_threshold, &dev).map_err(anyhow::Error::from)
        })
        .collect::<Result<_>>()?;
    if let Some(path) = only {
        // Child mode: one path, its medians as JSON on stdout.
        let times = time_path(&cfg, &batches, TrainPath::parse(&path)?, seed)?;
        println!("{}", serde_json::to_string(&times)?);
        return Ok(());
    }
    let mut child = std::process::Command::new(std::env::current_exe()?);
    child.args(["bench", "train", "--data"]).arg(&data).args([
        "--batch",
        &batch.to_string(),
        "--steps",
        &steps.to_string(),
        "--seed",
        &seed.to_string(),
    ]);
    child.args(["--threads", &threads.to_string(), "--only", "naive"]).env("POTR3D_DEFAULT_ALLOCATOR", "1");
    if let Some(p) = &config {
        child.arg("--config").arg(p);
    }
    let out = child.output()?;
    if !out.status.success() {
        bail!("the default-allocator run failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let baseline: StepTimes = serde_json::from_slice(&out.stdout)?;
    let rows = [
        ("naive candle, glibc default allocator", baseline),
        ("naive candle, tuned allocator", time_path(&cfg, &batches, TrainPath::Naive, seed)?),
        ("+ fused ops (LayerNorm, GELU, attention, linear)", time_path(&cfg, &batches, TrainPath::FusedOps, seed)?),
        ("+ fused blocks (one op per transformer block)", time_path(&cfg, &batches, TrainPath::FusedBlocks, seed)?),
    ];
    let peak = candle_matmul_peak()?;
    let flops = 3.0 * batch as f64 * cfg.flops_per_clip(cfg.t_max, cfg.n_max) as f64;
    println!(
        "{} (D={} L={} T={} N={}), batch {batch}, {threads} thread(s); candle matmul peak {peak:.1} GFLOP/s (1024^3 f32, same threads)\n",
        cfg.name, cfg.dim, cfg.layers, cfg.t_max, cfg.n_max
    );
    println!("| path | forward s | backward s | update s | step s | steps/s | clips/s | GFLOP/s (3 x forward FLOPs) | of matmul peak | speed-up |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let base = rows[0].1.step;
    for (name, t) in &rows {
        let g = flops / t.step * 1e-9;
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {g:.1} | {:.0} % | {:.1}x |",
            t.forward,
            t.backward,
            t.update,
            t.step,
            1.0 / t.step,
            batch as f64 / t.step,
            100.0 * g / peak,
            base / t.step
        );
    }
    println!("\n(medians of {steps} steps after one warm-up step, the same batches for every path)");
    if let Some(path) = plot {
        let bars: Vec<potr3d_render::plot::Bar> = rows
            .iter()
            .map(|(name, t)| potr3d_render::plot::Bar {
                label: name,
                value: t.step,
                note: format!("{:.3} s  {:.1}x  {:.1} gflop/s", t.step, base / t.step, flops / t.step * 1e-9),
            })
            .collect();
        let title = format!("training step, {} d{} l{}, batch {batch}, {threads} thread(s)", cfg.name, cfg.dim, cfg.layers);
        let png = potr3d_render::plot::bar_chart(&title, &bars, [0, 110, 170], 1100).to_png();
        potr3d_core::formats::write_atomic(&path, &png).with_context(|| format!("{}: cannot write", path.display()))?;
        println!("bar chart: {}", path.display());
    }
    Ok(())
}

fn bench_lift(model_path: PathBuf, frames: usize, people: usize, repeats: usize) -> Result<()> {
    if frames == 0 || people == 0 || repeats == 0 {
        bail!("--frames, --people and --repeats must be positive");
    }
    let model = Model::load(&model_path)?;
    let (scene, _) = potr3d_core::synthetic::pacing_scene(frames, people, 1.5, 7);
    let coco = potr3d_core::synthetic::scene_as_coco(&scene, 7);
    let dir = std::env::temp_dir().join(format!("potr3d-bench-lift-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("dets.json");
    std::fs::write(&path, serde_json::to_vec(&coco)?)?;
    let flags = potr3d_track::input::CameraFlags {
        image_size: Some(potr3d_core::ImageSize { width: 1280.0, height: 720.0 }),
        camera: Some(potr3d_core::camera::CameraOverride::Focal(1000.0)),
    };
    let (mut track_s, mut lift_s, mut total_s) = (vec![], vec![], vec![]);
    for _ in 0..repeats + 1 {
        let t0 = std::time::Instant::now();
        let (tracks, _) = potr3d_track::input::read_input(&path, &flags, model.info().mask_threshold, None)?;
        let t1 = std::time::Instant::now();
        let poses = model.lift(
            &tracks,
            &LiftOptions { overlap: None, too_many: potr3d_runtime::TooManyPersons::KeepMostConfident },
            &mut |_, _| {},
        )?;
        let t2 = std::time::Instant::now();
        std::hint::black_box(poses);
        track_s.push((t1 - t0).as_secs_f64());
        lift_s.push((t2 - t1).as_secs_f64());
        total_s.push((t2 - t0).as_secs_f64());
    }
    // Drop the warm-up run.
    track_s.remove(0);
    lift_s.remove(0);
    total_s.remove(0);
    let (tr, li, to) = (median(&mut track_s), median(&mut lift_s), median(&mut total_s));
    println!(
        "deployer, {people} persons, {frames} frames at 30 fps, model {} (T_max {}): {:.0} frames/s end to end ({:.2}x real time); read + track {:.3} s, lift {:.3} s, total {:.3} s (medians of {repeats})",
        model.info().name, model.info().t_max, frames as f64 / to, frames as f64 / to / 30.0, tr, li, to
    );
    std::fs::remove_dir_all(&dir).ok();
    Ok(())
}
