//! `potr3d bench ...`: the data engine, the training step (naive beside fused) and the deployer.
//! The runtime comparison (candle / tract / onnxruntime) is a cargo bench, `benches/runtimes.rs`,
//! because onnxruntime is only a development dependency.

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use potr3d_model::Config;
use potr3d_runtime::{LiftOptions, Model};
use potr3d_train::bench::{candle_matmul_peak, cpu_name, median, time_path, StepTimes, TrainPath};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Frames per second of `potr3d lift` end to end (read a tracks2d file, lift, write the
    /// poses) for each engine at each thread count, beside onnxruntime's inference alone on the
    /// same clips, one run, medians; the input is the demo sample (3 persons, CMU subject 131)
    /// repeated to --frames.
    Lift {
        #[arg(long, default_value = "models/potr3d.onnx")]
        model: PathBuf,
        /// Frames of the input (30 fps).
        #[arg(long, default_value_t = 2700)]
        frames: usize,
        /// Timed runs per row (after one warm-up run).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Engines to compare.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "tract,ort,candle")]
        engines: Vec<crate::engines::EngineArg>,
        /// Thread counts to compare [default: 1 and every core].
        #[arg(long, value_delimiter = ',')]
        threads: Vec<usize>,
        /// Also write the table (markdown) here.
        #[arg(long)]
        table: Option<PathBuf>,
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
        BenchCommand::Lift { model, frames, repeats, engines, threads, table } => {
            bench_lift(LiftBench { model, frames, repeats, engines, threads, table })
        }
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

struct LiftBench {
    model: PathBuf,
    frames: usize,
    repeats: usize,
    engines: Vec<crate::engines::EngineArg>,
    threads: Vec<usize>,
    table: Option<PathBuf>,
}

/// An engine that keeps a copy of every batch it runs: the clips a lift ran, to time an engine's
/// inference alone on exactly those.
struct Recorder<E> {
    inner: E,
    batches: std::sync::Mutex<Vec<potr3d_core::batch::InputBatch>>,
}

impl<E: potr3d_runtime::Engine> potr3d_runtime::Engine for Recorder<E> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn run(&self, b: &potr3d_core::batch::InputBatch) -> Result<potr3d_runtime::RunOutput, potr3d_runtime::EngineError> {
        self.batches.lock().unwrap_or_else(|e| e.into_inner()).push(b.clone());
        self.inner.run(b)
    }
}

/// The demo sample repeated to `frames` frames (frame numbers running on), as a tracks2d file
/// with its header before its frames (so that it streams).
fn repeated_demo(frames: usize) -> Result<Vec<u8>> {
    let mut v: serde_json::Value = serde_json::from_slice(crate::DEMO_SAMPLE)?;
    let one = v.as_object_mut().and_then(|o| o.remove("frames")).context("the demo sample has frames")?;
    let one = one.as_array().context("the demo sample's frames are a list")?;
    let repeated: Vec<serde_json::Value> = (0..frames)
        .map(|i| {
            let mut f = one[i % one.len()].clone();
            f["frame"] = serde_json::json!(i);
            f
        })
        .collect();
    let mut text = serde_json::to_vec(&v)?;
    text.pop(); // the header's closing brace
    text.extend_from_slice(b",\"frames\":");
    text.extend(serde_json::to_vec(&repeated)?);
    text.push(b'}');
    Ok(text)
}

fn bench_lift(b: LiftBench) -> Result<()> {
    use crate::engines::{EngineArg, EngineFlags};
    if b.frames == 0 || b.repeats == 0 || b.engines.is_empty() || b.threads.contains(&0) {
        bail!("--frames, --repeats and every --threads must be positive, and --engines not empty");
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut threads = if b.threads.is_empty() { vec![1, cores] } else { b.threads.clone() };
    threads.dedup();
    let dir = std::env::temp_dir().join(format!("potr3d-bench-lift-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let input = dir.join("input.tracks2d.json");
    std::fs::write(&input, repeated_demo(b.frames)?)?;
    let out = dir.join("poses.json");
    let cpu = cpu_name();
    println!(
        "bench lift: {} frames, 3 persons (the demo sample repeated), model {}, {cores} cores, CPU {cpu}",
        b.frames,
        b.model.display()
    );

    // Every row: `potr3d lift`'s path for a tracks2d file, streamed (read, lift, write).
    let time_lift = |model: &Model, threads: usize| -> Result<Vec<f64>> {
        let job = potr3d_runtime::FileLift {
            input: &input,
            out: &out,
            tracks_out: None,
            camera: None,
            opts: LiftOptions { threads, ..LiftOptions::default() },
        };
        let mut times = vec![];
        for _ in 0..b.repeats + 1 {
            let t0 = std::time::Instant::now();
            match potr3d_runtime::lift_tracks2d_file(model, &job, &mut || {})? {
                potr3d_runtime::Streamed::Done(_) => {}
                potr3d_runtime::Streamed::Unstreamable(why) => bail!("the bench input did not stream: {why}"),
            }
            times.push(t0.elapsed().as_secs_f64());
        }
        times.remove(0); // the warm-up
        Ok(times)
    };
    let mut rows: Vec<(String, usize, Vec<f64>, usize)> = vec![];

    // onnxruntime's inference alone, one thread, on the clips the lift runs.
    let bytes = std::fs::read(&b.model).with_context(|| format!("{}: cannot read", b.model.display()))?;
    let ort_alone = potr3d_runtime::engine::OrtEngine::new(&bytes, None, 1).map(|inner| Recorder { inner, batches: Default::default() });
    match ort_alone {
        Ok(rec) => {
            let rec = std::sync::Arc::new(rec);
            let shared = rec.clone();
            let model = Model::with_engine(&b.model, move |_| Ok(Box::new(shared) as Box<dyn potr3d_runtime::Engine>))?;
            time_lift(&model, 1)?;
            let batches = std::mem::take(&mut *rec.batches.lock().unwrap_or_else(|e| e.into_inner()));
            let per_lift = batches.len() / (b.repeats + 1);
            let clips = &batches[..per_lift];
            let mut times = vec![];
            for _ in 0..b.repeats + 1 {
                let t0 = std::time::Instant::now();
                for c in clips {
                    std::hint::black_box(potr3d_runtime::Engine::run(&rec.inner, c)?);
                }
                times.push(t0.elapsed().as_secs_f64());
            }
            times.remove(0);
            rows.push(("onnxruntime inference alone (no reading, stitching or writing)".into(), 1, times, per_lift));
            // The same for tract, to show what the lift adds around its engine.
            let tract = EngineFlags { engine: EngineArg::Tract, threads: Some(1), weights: None }.open(&b.model)?;
            let mut times = vec![];
            for _ in 0..b.repeats + 1 {
                let t0 = std::time::Instant::now();
                for c in clips {
                    std::hint::black_box(tract.run(c)?);
                }
                times.push(t0.elapsed().as_secs_f64());
            }
            times.remove(0);
            rows.push((format!("tract inference alone{}", crate::engines::fused_note(&tract)), 1, times, per_lift));
        }
        Err(e) => println!("onnxruntime inference alone: skipped ({e})"),
    }
    for &engine in &b.engines {
        for &t in &threads {
            let flags = EngineFlags { engine, threads: Some(t), weights: None };
            let model = match flags.open(&b.model) {
                Ok(m) => m,
                Err(e) if engine != EngineArg::Tract => {
                    println!("{engine:?}: skipped ({e:#})");
                    break;
                }
                Err(e) => return Err(e),
            };
            let mut label = format!("potr3d lift --engine {}{}", model.engine_name(), crate::engines::fused_note(&model));
            if engine == EngineArg::Candle {
                // candle's own worker pool (CANDLE_NUM_THREADS, else every core) runs inside each clip.
                label += &format!(" (candle's pool: {} threads inside each clip)", candle_core::utils::get_num_threads());
            }
            rows.push((label, t, time_lift(&model, t)?, 0));
        }
    }
    let base = rows.iter().find(|r| r.0.starts_with("onnxruntime")).map(|r| median(&mut r.2.clone()));
    let mut table = format!(
        "CPU: {cpu} ({cores} cores); input {} frames x 3 persons; medians of {} runs after one warm-up\n\n\
         | what | threads | median s | min s | max s | frames/s | speed / onnxruntime inference alone |\n|---|---|---|---|---|---|---|\n",
        b.frames, b.repeats
    );
    for (label, t, times, clips) in &rows {
        let med = median(&mut times.clone());
        let (min, max) = times.iter().fold((f64::INFINITY, 0f64), |(a, z), &x| (a.min(x), z.max(x)));
        let ratio = base.map_or("".into(), |base| format!("{:.2}", base / med));
        let label = if *clips > 0 { format!("{label}, {clips} clips") } else { label.clone() };
        table += &format!("| {label} | {t} | {med:.3} | {min:.3} | {max:.3} | {:.0} | {ratio} |\n", b.frames as f64 / med);
    }
    print!("{table}");
    if let Some(p) = &b.table {
        potr3d_core::formats::write_atomic(p, table.as_bytes()).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    std::fs::remove_dir_all(&dir).ok();
    Ok(())
}
