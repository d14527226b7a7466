//! Inference side by side: candle's forward, tract and onnxruntime (through `ort`) on the same
//! weights, the same `.onnx` and the same inputs, each with 1 and 2 threads; a large f32 matmul
//! through each library as the machine's measured peak; latency against N and T; and the peak
//! memory of `potr3d lift` on videos of growing length.
//!
//! Run it with `./scripts/bench.sh` (sets up onnxruntime, then
//! `cargo bench --bench runtimes -- [--model models/potr3d.onnx] [--runs 20] [--quick]`).
//! Every figure is a median over timed runs after warm-up runs; min and max are printed beside.

#[path = "../tests/common/mod.rs"]
mod common;

use anyhow::{bail, Context, Result};
use candle_core::Device;
use potr3d_core::batch::InputBatch;
use potr3d_model::{Config, Lifter};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tract_linalg::multithread::{multithread_tract_scope, Executor};
use tract_onnx::pb;
use tract_onnx::prelude::*;
// Linked for its model transforms (registered by name, found through `get_transform`).
use tract_transformers as _;

struct Args {
    model: PathBuf,
    weights: PathBuf,
    runs: usize,
    warmup: usize,
    quick: bool,
    profile: bool,
    memory_only: bool,
    /// Only the one-clip table, at 1 thread.
    clip_only: bool,
    /// Single-input ONNX files to time in tract and onnxruntime (graph-form experiments).
    time_files: Vec<PathBuf>,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        model: "models/potr3d.onnx".into(),
        weights: PathBuf::new(),
        runs: 20,
        warmup: 3,
        quick: false,
        profile: false,
        memory_only: false,
        clip_only: false,
        time_files: vec![],
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--model" => a.model = it.next().context("--model needs a path")?.into(),
            "--runs" => a.runs = it.next().context("--runs needs a number")?.parse()?,
            "--quick" => a.quick = true,
            "--profile" => a.profile = true,
            "--memory-only" => a.memory_only = true,
            "--clip-only" => a.clip_only = true,
            "--time-file" => a.time_files.push(it.next().context("--time-file needs a path")?.into()),
            "--bench" => {} // passed by cargo bench
            other => {
                bail!("unknown argument {other}; expected --model PATH, --runs N, --quick, --profile, --memory-only, --clip-only, --time-file PATH")
            }
        }
    }
    if a.runs < 1 {
        bail!("--runs must be positive");
    }
    a.weights = a.model.with_extension("safetensors");
    Ok(a)
}

/// Median, min and max of wall-clock seconds.
#[derive(Clone, Copy)]
struct Stats {
    median: f64,
    min: f64,
    max: f64,
}

fn time_runs(warmup: usize, runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<Stats> {
    for _ in 0..warmup {
        f()?;
    }
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t0 = Instant::now();
        f()?;
        t.push(t0.elapsed().as_secs_f64());
    }
    t.sort_by(f64::total_cmp);
    Ok(Stats { median: t[t.len() / 2], min: t[0], max: t[t.len() - 1] })
}

/// Candle's CPU matmul reads RAYON_NUM_THREADS at every call (rayon's pool itself keeps the
/// size it started with, the machine's 2 cores).
fn set_candle_threads(n: usize) {
    std::env::set_var("RAYON_NUM_THREADS", n.to_string());
}

fn tract_executor(threads: usize) -> Executor {
    if threads > 1 {
        Executor::multithread(threads)
    } else {
        Executor::SingleThread
    }
}

/// A tract plan for the file, optimised either with B, T, N symbolic (what the runtime loads
/// for arbitrary clips) or concretised to one input shape before optimisation, after the named
/// tract model transforms (e.g. tract-transformers' "detect_sdpa").
fn tract_plan(path: &Path, shape: Option<(usize, usize, usize, usize)>, transforms: &[&str]) -> Result<std::sync::Arc<TypedRunnableModel>> {
    tract_plan_of(tract_onnx::onnx().model_for_path(path)?, shape, transforms)
}

/// [`tract_plan`] of the graph with its transformer blocks fused as the runtime fuses them
/// (`potr3d_runtime::fused`), and how many were.
fn tract_fused_plan(path: &Path, shape: Option<(usize, usize, usize, usize)>) -> Result<(std::sync::Arc<TypedRunnableModel>, usize)> {
    use prost::Message;
    let mut proto = pb::ModelProto::decode(std::fs::read(path)?.as_slice())?;
    let fused = potr3d_runtime::fused::fuse_blocks(&mut proto);
    let mut onnx = tract_onnx::onnx();
    potr3d_runtime::fused::register(&mut onnx);
    let folder = path.parent().map(|p| p.display().to_string());
    Ok((tract_plan_of(onnx.parse(&proto, folder.as_deref())?.model, shape, &[])?, fused))
}

fn tract_plan_of(
    mut m: InferenceModel,
    shape: Option<(usize, usize, usize, usize)>,
    transforms: &[&str],
) -> Result<std::sync::Arc<TypedRunnableModel>> {
    if let Some((b, t, n, k)) = shape {
        m = m
            .with_input_fact(0, f32::fact([b, t, n, k, 2]).into())?
            .with_input_fact(1, f32::fact([b, t, n, k]).into())?
            .with_input_fact(2, f32::fact([b, 4]).into())?
            .with_input_fact(3, f32::fact([b, 2]).into())?;
    }
    let mut typed = m.into_typed()?.into_decluttered()?;
    for name in transforms {
        let t = tract_onnx::tract_core::transform::get_transform(name)?.with_context(|| format!("tract has no transform {name}"))?;
        t.transform(&mut typed)?;
    }
    typed.into_optimized()?.into_runnable()
}

/// A clip of `n` synthetic walkers seen by a 1280x720 camera: the kind of input the runtime
/// gets. (Random keypoints are not used for timing: they drive activations into denormal
/// floats, which slow every runtime by different, unrepresentative factors.)
fn walking_batch(t: usize, n: usize, seed: u64) -> Result<InputBatch> {
    use potr3d_core::clip::{ClipWindow, DenseClip, Timeline};
    let (file, _) = potr3d_core::synthetic::pacing_scene(t, n, 1.5, seed);
    let tracks = potr3d_core::formats::Tracks2d::validate(file, "walkers", 0.3)?;
    let timeline = Timeline::new(&tracks.frames).map_err(anyhow::Error::msg)?;
    let clip = DenseClip::pack(&tracks.frames, &timeline, ClipWindow { start: 0, len: t }, 15, 0.3);
    if clip.n != n || clip.t != t {
        bail!("the walking scene gave a {}x{} clip, wanted {t}x{n}", clip.t, clip.n);
    }
    Ok(InputBatch::from_clip(&clip, &tracks.camera, tracks.image))
}

fn tract_inputs(b: &InputBatch) -> Result<TVec<TValue>> {
    Ok(tvec![
        Tensor::from_shape(&b.keypoints_shape(), &b.keypoints)?.into(),
        Tensor::from_shape(&b.confidence_shape(), &b.confidence)?.into(),
        Tensor::from_shape(&[b.b, 4], &b.intrinsics)?.into(),
        Tensor::from_shape(&[b.b, 2], &b.image_size)?.into(),
    ])
}

/// A one-node ONNX model C = A x B with A, B as inputs (nothing to constant-fold).
fn matmul_model(n: usize, path: &Path) -> Result<()> {
    let value = |name: &str| pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: pb::tensor_proto::DataType::Float as i32,
                shape: Some(pb::TensorShapeProto {
                    dim: (0..2)
                        .map(|_| pb::tensor_shape_proto::Dimension {
                            value: Some(pb::tensor_shape_proto::dimension::Value::DimValue(n as i64)),
                            ..Default::default()
                        })
                        .collect(),
                }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    };
    let graph = pb::GraphProto {
        name: "matmul".into(),
        node: vec![pb::NodeProto {
            input: vec!["A".into(), "B".into()],
            output: vec!["C".into()],
            op_type: "MatMul".into(),
            name: "mm".into(),
            ..Default::default()
        }],
        input: vec![value("A"), value("B")],
        output: vec![value("C")],
        ..Default::default()
    };
    let model = pb::ModelProto {
        ir_version: 8,
        opset_import: vec![pb::OperatorSetIdProto { domain: String::new(), version: 17 }],
        graph: Some(graph),
        ..Default::default()
    };
    use prost::Message;
    std::fs::write(path, model.encode_to_vec())?;
    Ok(())
}

/// GFLOP/s of an n x n x n f32 matmul through tract, onnxruntime and candle, per thread count.
fn matmul_peak(args: &Args, dir: &Path) -> Result<Vec<(&'static str, usize, f64)>> {
    let n = 1024;
    let flops = 2.0 * (n * n * n) as f64;
    let path = dir.join("matmul.onnx");
    matmul_model(n, &path)?;
    let a: Vec<f32> = (0..n * n).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
    let runs = args.runs.min(10);
    let mut out = vec![];
    let plan = tract_onnx::onnx().model_for_path(&path)?.into_optimized()?.into_runnable()?;
    let ta = Tensor::from_shape(&[n, n], &a)?;
    for threads in [1, 2] {
        let s = multithread_tract_scope(tract_executor(threads), || {
            time_runs(2, runs, || {
                let _: () = drop(plan.run(tvec![ta.clone().into(), ta.clone().into()])?);
                Ok(())
            })
        })?;
        out.push(("tract (tract-linalg)", threads, flops / s.median * 1e-9));
    }
    for threads in [1, 2] {
        let mut ort = common::OrtMatmul::load(&path, threads);
        let s = time_runs(2, runs, || {
            ort.run(&a, n);
            Ok(())
        })?;
        out.push(("onnxruntime (MLAS)", threads, flops / s.median * 1e-9));
    }
    let ca = candle_core::Tensor::from_slice(&a, (n, n), &Device::Cpu)?;
    for threads in [1, 2] {
        set_candle_threads(threads);
        let s = time_runs(2, runs, || {
            let _: () = drop(ca.matmul(&ca)?);
            Ok(())
        })?;
        out.push(("candle (gemm)", threads, flops / s.median * 1e-9));
    }
    Ok(out)
}

/// One engine's latency on one batch.
struct Row {
    engine: String,
    threads: usize,
    stats: Stats,
}

/// Times every engine on `batch` with 1 and 2 threads. `onnx` and `lifter` hold the same weights.
fn engines(args: &Args, onnx: &Path, lifter: &Lifter, batch: &InputBatch, threads: &[usize], with_symbolic: bool) -> Result<Vec<Row>> {
    let dev = Device::Cpu;
    let (warmup, runs) = (args.warmup, args.runs);
    let mut rows = vec![];
    let shape = Some((batch.b, batch.t, batch.n, batch.k));
    let concrete = tract_plan(onnx, shape, &[])?;
    let (fused, blocks) = tract_fused_plan(onnx, shape)?;
    let fused_engine = format!("tract, shape concretised, {blocks} blocks fused");
    let symbolic = if with_symbolic { Some(tract_plan(onnx, None, &[])?) } else { None };
    let inputs = tract_inputs(batch)?;
    for &th in threads {
        set_candle_threads(th);
        let s = time_runs(warmup, runs, || {
            let _: () = drop(lifter.infer(batch, &dev)?);
            Ok(())
        })?;
        rows.push(Row { engine: "candle forward".into(), threads: th, stats: s });
        if let Some(plan) = &symbolic {
            let s = multithread_tract_scope(tract_executor(th), || {
                time_runs(warmup, runs, || {
                    let _: () = drop(plan.run(inputs.clone())?);
                    Ok(())
                })
            })?;
            rows.push(Row { engine: "tract, B/T/N symbolic".into(), threads: th, stats: s });
        }
        let s = multithread_tract_scope(tract_executor(th), || {
            time_runs(warmup, runs, || {
                let _: () = drop(concrete.run(inputs.clone())?);
                Ok(())
            })
        })?;
        rows.push(Row { engine: "tract, shape concretised".into(), threads: th, stats: s });
        // The fused op runs on the calling thread whatever the executor.
        let s = multithread_tract_scope(tract_executor(th), || {
            time_runs(warmup, runs, || {
                let _: () = drop(fused.run(inputs.clone())?);
                Ok(())
            })
        })?;
        rows.push(Row { engine: fused_engine.clone(), threads: th, stats: s });
        if with_symbolic {
            // Four clips in one run (B=4), timed per clip: what batching windows would buy.
            let b4 = stack4(batch);
            let plan4 = tract_plan(onnx, Some((4, batch.t, batch.n, batch.k)), &[])?;
            let in4 = tract_inputs(&b4)?;
            let s = multithread_tract_scope(tract_executor(th), || {
                time_runs(warmup, runs, || {
                    let _: () = drop(plan4.run(in4.clone())?);
                    Ok(())
                })
            })?;
            rows.push(Row { engine: "tract, concretised, B=4 (per clip)".into(), threads: th, stats: per_clip(s, 4) });
            let (fused4, _) = tract_fused_plan(onnx, Some((4, batch.t, batch.n, batch.k)))?;
            let s = multithread_tract_scope(tract_executor(th), || {
                time_runs(warmup, runs, || {
                    let _: () = drop(fused4.run(in4.clone())?);
                    Ok(())
                })
            })?;
            rows.push(Row {
                engine: format!("tract, concretised, {blocks} blocks fused, B=4 (per clip)"),
                threads: th,
                stats: per_clip(s, 4),
            });
            let mut ort = common::OrtModel::load(onnx, th);
            let s = time_runs(warmup, runs, || {
                drop(ort.run(&b4));
                Ok(())
            })?;
            rows.push(Row { engine: "onnxruntime, B=4 (per clip)".into(), threads: th, stats: per_clip(s, 4) });
            let model = potr3d_runtime::Model::load(onnx)?;
            let s = multithread_tract_scope(tract_executor(th), || {
                time_runs(warmup, runs, || {
                    let _: () = drop(model.run(batch)?);
                    Ok(())
                })
            })?;
            let how = if model.fused_blocks() > 0 { format!("{} blocks fused", model.fused_blocks()) } else { "unfused".into() };
            rows.push(Row { engine: format!("tract via potr3d-runtime (plan per shape, {how})"), threads: th, stats: s });
        }
        let mut ort = common::OrtModel::load(onnx, th);
        let s = time_runs(warmup, runs, || {
            drop(ort.run(batch));
            Ok(())
        })?;
        rows.push(Row { engine: "onnxruntime".into(), threads: th, stats: s });
    }
    Ok(rows)
}

/// Where tract's time goes: total seconds per op kind over `runs` runs of the concretised plan.
fn profile_tract(plan: &std::sync::Arc<TypedRunnableModel>, inputs: &TVec<TValue>, runs: usize) -> Result<()> {
    use std::collections::HashMap;
    let mut per_op: HashMap<String, (f64, usize)> = HashMap::new();
    let mut state = plan.spawn()?;
    for _ in 0..runs {
        state.run_plan_with_eval(inputs.clone(), |ctx, op_state, node, inp| -> TractResult<TVec<TValue>> {
            let t0 = Instant::now();
            let out = tract_onnx::tract_core::plan::eval(ctx, op_state, node, inp);
            let key = if std::env::var("POTR3D_PROFILE_NODES").is_ok() {
                format!("{} {} {:?}", node.op().name(), node.name, node.outputs[0].fact.shape)
            } else {
                node.op().name().to_string()
            };
            let e = per_op.entry(key).or_default();
            e.0 += t0.elapsed().as_secs_f64();
            e.1 += 1;
            out
        })?;
    }
    let mut v: Vec<_> = per_op.into_iter().collect();
    v.sort_by(|a, b| b.1 .0.total_cmp(&a.1 .0));
    let total: f64 = v.iter().map(|x| x.1 .0).sum();
    println!(
        "\n## tract profile (concretised plan, 1 thread, {runs} runs): {} nodes, {:.2} ms per run\n",
        plan.model().nodes().len(),
        total / runs as f64 * 1e3
    );
    println!("| op | nodes | ms per run | share |");
    println!("|---|---|---|---|");
    for (op, (t, n)) in v.iter().take(15) {
        println!("| {op} | {} | {:.2} | {:.0} % |", n / runs, t / runs as f64 * 1e3, 100.0 * t / total);
    }
    Ok(())
}

/// Four copies of a batch-of-one as one batch of four.
fn stack4(b: &InputBatch) -> InputBatch {
    let rep = |v: &Vec<f32>| v.iter().copied().cycle().take(4 * v.len()).collect::<Vec<f32>>();
    InputBatch {
        b: 4 * b.b,
        keypoints: rep(&b.keypoints),
        confidence: rep(&b.confidence),
        intrinsics: rep(&b.intrinsics),
        image_size: rep(&b.image_size),
        ..b.clone()
    }
}

fn per_clip(s: Stats, clips: usize) -> Stats {
    let c = clips as f64;
    Stats { median: s.median / c, min: s.min / c, max: s.max / c }
}

fn ms(s: f64) -> String {
    format!("{:.2}", s * 1e3)
}

/// Peak resident memory (KiB) of one `potr3d` run: the child's own high-water mark (VmHWM in
/// /proc/PID/status, which is per address space), polled every 5 ms until it exits. (The
/// rusage of a child is not used: on Linux it inherits the parent's peak at fork.)
fn peak_rss_kib(args: &[&str]) -> Result<(i64, f64)> {
    let t0 = Instant::now();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_potr3d")).args(args).stdout(std::process::Stdio::null()).spawn()?;
    let status_path = format!("/proc/{}/status", child.id());
    let mut peak = 0i64;
    let status = loop {
        if let Ok(text) = std::fs::read_to_string(&status_path) {
            if let Some(kib) =
                text.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse().ok())
            {
                peak = peak.max(kib);
            }
        }
        if let Some(st) = child.try_wait()? {
            break st;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    if !status.success() {
        bail!("potr3d {args:?} failed ({status})");
    }
    Ok((peak, t0.elapsed().as_secs_f64()))
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let dir = std::env::temp_dir().join(format!("potr3d-bench-runtimes-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let dev = Device::Cpu;
    let lifter = Lifter::load(&args.weights, None, &dev).with_context(|| format!("the candle weights beside {}", args.model.display()))?;
    let cfg = lifter.cfg.clone();
    let k = cfg.joints();
    println!("# potr3d runtimes benchmark");
    println!(
        "machine: {}, {} cores; model {} ({}, D={} L={} T_max={} N_max={}); {} timed runs after {} warm-up runs, medians",
        potr3d_train::bench::cpu_name(),
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        args.model.display(),
        cfg.name,
        cfg.dim,
        cfg.layers,
        cfg.t_max,
        cfg.n_max,
        args.runs,
        args.warmup
    );

    if !args.time_files.is_empty() {
        return time_files(&args);
    }
    if args.memory_only {
        return lift_memory(&args, &dir);
    }

    // 1. The hardware as the libraries see it.
    let peaks = matmul_peak(&args, &dir)?;
    println!("\n## Matmul peak (1024 x 1024 x 1024 f32, median of {} runs)\n", args.runs.min(10));
    println!("| library | threads | GFLOP/s |");
    println!("|---|---|---|");
    for (lib, th, g) in &peaks {
        println!("| {lib} | {th} | {g:.1} |");
    }
    let peak = |threads: usize| peaks.iter().filter(|p| p.1 == threads).map(|p| p.2).fold(0.0, f64::max);

    // 2. The shipped shape: B=1, T=T_max, N=3.
    let n = 3;
    let batch = if std::env::var("POTR3D_BENCH_RANDOM_INPUT").is_ok() {
        InputBatch::random(1, cfg.t_max, n, k, 1)
    } else {
        walking_batch(cfg.t_max, n, 1)?
    };
    if args.profile {
        for transforms in [&[][..], &["detect_sdpa"][..]] {
            let plan = tract_plan(&args.model, Some((1, cfg.t_max, n, k)), transforms)?;
            println!("\ntransforms: {transforms:?}");
            profile_tract(&plan, &tract_inputs(&batch)?, args.runs)?;
        }
        let (plan, blocks) = tract_fused_plan(&args.model, Some((1, cfg.t_max, n, k)))?;
        println!("\n{blocks} transformer blocks fused (potr3d_runtime::fused)");
        profile_tract(&plan, &tract_inputs(&batch)?, args.runs)?;
        return Ok(());
    }
    let flops = cfg.flops_per_clip(cfg.t_max, n) as f64;
    let threads: &[usize] = if args.clip_only { &[1] } else { &[1, 2] };
    let rows = engines(&args, &args.model, &lifter, &batch, threads, true)?;
    println!("\n## One clip, B=1 T={} N={n} ({:.3} GFLOP per clip)\n", cfg.t_max, flops * 1e-9);
    println!("| engine | threads | median ms | min ms | max ms | frames/s | GFLOP/s | of matmul peak | / onnxruntime |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let ort_engine = if r.engine.contains("B=4") { "onnxruntime, B=4 (per clip)" } else { "onnxruntime" };
        let ort = rows.iter().find(|o| o.engine == ort_engine && o.threads == r.threads).map(|o| o.stats.median).unwrap_or(f64::NAN);
        let g = flops / r.stats.median * 1e-9;
        println!(
            "| {} | {} | {} | {} | {} | {:.0} | {:.1} | {:.0} % | {:.2} |",
            r.engine,
            r.threads,
            ms(r.stats.median),
            ms(r.stats.min),
            ms(r.stats.max),
            cfg.t_max as f64 / r.stats.median,
            g,
            100.0 * g / peak(r.threads),
            r.stats.median / ort
        );
    }
    if args.clip_only {
        return Ok(());
    }

    // 3. Latency against N (the graph is symbolic in N; beyond N_max the weights are the
    // shipped ones, only the speed is of interest) and against T (a T_max=243 model with random
    // weights, since the shipped model's temporal encoding stops at its T_max).
    let scaling = |title: &str, label: &str, cases: Vec<(usize, PathBuf, Lifter, InputBatch)>| -> Result<()> {
        println!("\n## {title} (1 thread, median ms; tract concretised)\n");
        println!(
            "| {label} | candle | tract | tract, fused blocks | onnxruntime | tract / onnxruntime | fused / onnxruntime | tract GFLOP/s |"
        );
        println!("|---|---|---|---|---|---|---|---|");
        for (x, onnx, lifter, b) in cases {
            let rows = engines(&args, &onnx, &lifter, &b, &[1], false)?;
            let get = |e: &str| rows.iter().find(|r| r.engine == e).map(|r| r.stats.median).unwrap_or(f64::NAN);
            let (c, t, o) = (get("candle forward"), get("tract, shape concretised"), get("onnxruntime"));
            let fu = rows.iter().find(|r| r.engine.contains("blocks fused")).map(|r| r.stats.median).unwrap_or(f64::NAN);
            let f = lifter.cfg.flops_per_clip(b.t, b.n) as f64;
            println!("| {x} | {} | {} | {} | {} | {:.2} | {:.2} | {:.1} |", ms(c), ms(t), ms(fu), ms(o), t / o, fu / o, f / t * 1e-9);
        }
        Ok(())
    };
    let ns: Vec<usize> = if args.quick { vec![1, 8] } else { vec![1, 2, 4, 8] };
    scaling(
        &format!("Latency against N (T={})", cfg.t_max),
        "N",
        ns.iter().map(|&n| Ok((n, args.model.clone(), lifter.clone(), walking_batch(cfg.t_max, n, 2)?))).collect::<Result<Vec<_>>>()?,
    )?;
    let long_cfg = Config { name: "bench-t243".into(), t_max: 243, ..cfg.clone() };
    let long = Lifter::random(&long_cfg, 3, &dev)?;
    let long_onnx = dir.join("t243.onnx");
    potr3d_export::export_to_file(&long, &long_onnx, &Default::default())?;
    let ts: Vec<usize> = if args.quick { vec![27, 81] } else { vec![27, 81, 243] };
    scaling(
        "Latency against T (N=3, random weights, T_max=243)",
        "T",
        ts.iter().map(|&t| Ok((t, long_onnx.clone(), long.clone(), walking_batch(t, 3, 4)?))).collect::<Result<Vec<_>>>()?,
    )?;

    lift_memory(&args, &dir)?;
    std::fs::remove_dir_all(&dir).ok();
    Ok(())
}

/// Peak memory while lifting ever longer videos with the CLI (3 persons, 30 fps).
fn lift_memory(args: &Args, dir: &Path) -> Result<()> {
    println!("\n## Peak memory of `potr3d lift` (3 persons in view in every frame, tracks2d JSON in, poses3d JSON out)\n");
    println!("| frames | video | input file MB | peak RSS MiB | seconds |");
    println!("|---|---|---|---|---|");
    let lengths: Vec<usize> = if args.quick { vec![1800, 3600] } else { vec![1800, 6000, 18000] };
    for frames in lengths {
        let input = dir.join(format!("video-{frames}.json"));
        let out = dir.join(format!("video-{frames}.poses3d.json"));
        let (inp, outp, model) = (input.display().to_string(), out.display().to_string(), args.model.display().to_string());
        let (video, _) = potr3d_core::synthetic::pacing_scene(frames, 3, 1.5, 5);
        std::fs::write(&input, serde_json::to_vec(&video)?)?;
        let (kib, secs) = peak_rss_kib(&["lift", &inp, "--model", &model, "--out", &outp])?;
        let mb = std::fs::metadata(&input)?.len() as f64 / 1e6;
        println!("| {frames} | {:.1} min | {mb:.1} | {:.1} | {secs:.1} |", frames as f64 / 1800.0, kib as f64 / 1024.0);
    }
    Ok(())
}

/// Times single-input, single-output ONNX files with static shapes (e.g. two forms of one
/// op) in tract and onnxruntime, 1 thread, on the same random input.
fn time_files(args: &Args) -> Result<()> {
    println!("| file | input shape | tract ms | onnxruntime ms | tract / onnxruntime |");
    println!("|---|---|---|---|---|");
    for path in &args.time_files {
        let model = tract_onnx::onnx().model_for_path(path)?.into_optimized()?;
        let shape: Vec<usize> = model.input_fact(0)?.shape.as_concrete().context("the input shape must be static")?.to_vec();
        let plan = model.into_runnable()?;
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n).map(|i| ((i * 7919) % 1013) as f32 / 101.3 - 5.0).collect();
        let input = Tensor::from_shape(&shape, &data)?;
        let t = time_runs(args.warmup, args.runs, || {
            let _: () = drop(plan.run(tvec![input.clone().into()])?);
            Ok(())
        })?;
        let mut session = ort::session::Session::builder(common::ort_env())?
            .with_intra_threads(1)
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .commit_from_file(path)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let name = session.inputs()[0].name().to_string();
        let view = ndarray::ArrayViewD::from_shape(ndarray::IxDyn(&shape), &data)?;
        let o = time_runs(args.warmup, args.runs, || {
            let out = session.run(ort::inputs![name.as_str() => ort::value::TensorRef::from_array_view(view.clone())?])?;
            drop(out);
            Ok(())
        })?;
        println!("| {} | {shape:?} | {} | {} | {:.2} |", path.display(), ms(t.median), ms(o.median), t.median / o.median);
    }
    Ok(())
}
