//! The `potr3d` command line: parses arguments and wires the library crates (model, export,
//! runtime, train, eval, render); the work itself is theirs.

mod args;
mod bench;
mod engines;

use args::{BoneFitArg, BonePassesArg, FormatArg, InitArg, LensArg, ProtocolArg, TooManyArg};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use potr3d_core::camera::CameraOverride;
use potr3d_core::formats::poses_tables::{table_of, write_poses as write_poses_to};
use potr3d_core::formats::write_atomic;
use potr3d_core::skeleton::{DetectorDefinitions, DETECTOR_TO_RIG};
use potr3d_model::{Config, Lifter};
use potr3d_runtime::{lift_tracks2d_file, FileLift, LiftOptions, Model, Streamed};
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
    /// The main job on the shipped default: lift the bundled sample (examples/demo.tracks2d.json)
    /// with the shipped model and write the poses and a render.
    Demo {
        /// The model [default: the shipped one, built into this binary and written to the
        /// output folder].
        #[arg(long)]
        model: Option<PathBuf>,
        /// The output folder.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
    /// Write a self-contained HTML viewer of lifted poses (orbit, zoom, frame slider; no network).
    View {
        /// Poses written by `potr3d lift` (potr3d.poses3d.v1 JSON).
        poses: PathBuf,
        /// The .html file to write.
        #[arg(long, short)]
        out: PathBuf,
    },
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
        /// Write COCO keypoint results without identities instead of tracks2d.
        #[arg(long)]
        coco: bool,
    },
    /// Metrics of a model (.onnx with tract, or .safetensors with candle) on a protocol.
    Eval {
        #[arg(long)]
        model: PathBuf,
        /// ../shared/data/train for val and unseen-views, ../shared/data/holdout/cmu-pairs for holdout.
        #[arg(long)]
        data: PathBuf,
        #[arg(long, value_enum)]
        protocol: ProtocolArg,
        /// Clips (val and unseen-views).
        #[arg(long, default_value_t = 256)]
        clips: usize,
        /// Camera views per window (holdout).
        #[arg(long, default_value_t = 8)]
        views: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The training data the mean-pose and linear baselines are fitted on (its training
        /// split); defaults to --data, or to ../../train beside a holdout folder.
        #[arg(long)]
        train_data: Option<PathBuf>,
        /// Lift each person alone, the others cut out of the input (what attention across
        /// persons contributes, on the same clips).
        #[arg(long)]
        alone: bool,
        /// Apply the bone fit (`potr3d lift --bone-fit always`) before scoring. Off by default:
        /// the synthetic 2D is on the rigs' joints, where `potr3d lift` does not fit either.
        #[arg(long)]
        bone_fit: bool,
        /// [DRAWN,]SHOWN: every camera (drawn with a focal length of DRAWN x the image width,
        /// else as the protocol draws it) shown to the model as the same rays through SHOWN x
        /// (what `potr3d lift --lens` does for a camera outside the training range).
        #[arg(long, value_parser = args::parse_eval_lens)]
        lens: Option<potr3d_eval::EvalLens>,
        /// Also write the metrics as JSON.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        engine: engines::EngineFlags,
    },
    /// Train the lifter on endless augmented clips made from motion capture.
    Train(TrainArgs),
    /// Generate multi-person training clips from motion capture (the data engine).
    Augment(AugmentArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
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
    /// Initialise the weights instead of loading them.
    #[arg(long, value_enum)]
    init: Option<InitArg>,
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
struct TrainArgs {
    /// Training config (JSON, see `potr3d_train::TrainConfig`) or a model config (then the
    /// training defaults apply); the defaults when omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Folder of .bvh motion capture, e.g. ../shared/data/train.
    #[arg(long)]
    data: PathBuf,
    /// The run folder (checkpoints, log, best model, loss curve).
    #[arg(long)]
    out: PathBuf,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Override the number of steps (e.g. to extend a run on resume).
    #[arg(long)]
    steps: Option<u64>,
    /// Override the seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this many steps in this invocation (the schedule still spans --steps).
    #[arg(long)]
    max_steps_now: Option<u64>,
}

#[derive(Args)]
struct AugmentArgs {
    /// Folder of .bvh motion capture (searched recursively), e.g. ../shared/data/train.
    #[arg(long)]
    data: PathBuf,
    /// Augmentation config (JSON); the defaults when omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of clips.
    #[arg(long, default_value_t = 4)]
    count: usize,
    /// Index of the first clip in the seed's endless stream.
    #[arg(long, default_value_t = 0)]
    start: u64,
    /// Draw the clips (2D view with occlusions, top view with plane and camera) to a PNG.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Write the clips as potr3d.augmented.v1 JSON (tracks2d inputs + 3D truth).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the first clip's 2D input alone as potr3d.tracks2d.v1 (e.g. a sample to lift).
    #[arg(long)]
    tracks2d: Option<PathBuf>,
    #[arg(long, default_value_t = 2)]
    threads: usize,
}

#[derive(Args)]
struct LiftArgs {
    /// Input keypoints: a potr3d.tracks2d.v1 file, COCO keypoint results, AlphaPose results, or
    /// an OpenPose output folder (one JSON file per frame); detections are tracked here when they
    /// carry no ids. The format is told from the content.
    input: PathBuf,
    /// Read the input as this format instead of telling it from the content.
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// The .onnx model (default: models/potr3d.onnx).
    #[arg(long, default_value = "models/potr3d.onnx")]
    model: PathBuf,
    /// Image size WIDTHxHEIGHT (needed for COCO results, which do not carry it).
    #[arg(long, value_parser = potr3d_core::camera::parse_image_size)]
    image_size: Option<potr3d_core::ImageSize>,
    /// Focal length in pixels (default: the input's camera, else 1500 px as the paper used for
    /// in-the-wild video).
    #[arg(long, conflicts_with_all = ["camera", "fov"])]
    focal: Option<f32>,
    /// The whole calibration, fx,fy,cx,cy in pixels (replaces the input's camera).
    #[arg(long, value_parser = potr3d_core::camera::parse_intrinsics, conflicts_with = "fov")]
    camera: Option<potr3d_core::Intrinsics>,
    /// Horizontal field of view in degrees (fx = fy = width / 2 / tan(fov / 2)), for a camera
    /// known by its lens rather than its calibration.
    #[arg(long)]
    fov: Option<f32>,
    /// When a clip holds more persons than the model takes.
    #[arg(long, value_enum, default_value = "group")]
    too_many: TooManyArg,
    /// Output poses: potr3d.poses3d.v1 JSON, or by its extension `.csv` (one row per joint)
    /// or `.trc` (OpenSim markers: one file NAME.personID.trc per person).
    #[arg(long)]
    out: PathBuf,
    /// Frames shared by consecutive clips of a long input (default T_max / 3).
    #[arg(long)]
    overlap: Option<usize>,
    /// Also write the tracked 2D input (body15, with the ids used) as potr3d.tracks2d.v1.
    #[arg(long)]
    tracks_out: Option<PathBuf>,
    /// Take a detector's COCO-17 hips and shoulders as it placed them (for a detector trained on
    /// motion-capture joints). By default they are moved to the motion capture's joints, where
    /// the model learnt them (README, "Input"). Not for tracks2d files: their body15 layout is
    /// taken as it is and their coco17 layout mapped.
    #[arg(long)]
    keep_detector_joints: bool,
    /// When each clip's persons are redrawn with the bone lengths their 2D shows (README,
    /// "Output").
    #[arg(long, value_enum, default_value = "detector")]
    bone_fit: BoneFitArg,
    /// How many frames past each clip the bone fit reads the person's 2D before fitting the
    /// clip: the output comes that much later in a stream (0: no delay, the lengths of the
    /// frames so far).
    #[arg(long, default_value_t = potr3d_runtime::BONE_LOOKAHEAD)]
    bone_lookahead: usize,
    /// How many times the bone fit runs each clip through the network (README, "Output").
    #[arg(long, value_enum, default_value = "two")]
    bone_passes: BonePassesArg,
    /// How a camera whose focal length lies outside the range the model was trained on (its
    /// metadata says which) is shown to it (README, "Output").
    #[arg(long, value_enum, default_value = "training-range")]
    lens: LensArg,
    /// Also draw the result: an animated .gif, or a folder of PNGs for any other path.
    #[arg(long)]
    render: Option<PathBuf>,
    #[command(flatten)]
    engine: engines::EngineFlags,
}

/// Keeps freed tensor buffers in the process instead of unmapping them (glibc only): candle
/// allocates and frees large buffers at every op, and page faults on fresh mappings dominated the
/// training step.
/// `POTR3D_DEFAULT_ALLOCATOR=1` leaves glibc's defaults (the naive baseline of `bench train`).
fn tune_allocator() {
    if std::env::var_os("POTR3D_DEFAULT_ALLOCATOR").is_some() {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    unsafe {
        // M_TRIM_THRESHOLD = -1, M_MMAP_THRESHOLD = -3 in glibc's malloc.h; 32 MiB is the largest
        // mmap threshold glibc accepts on 64-bit (larger values are refused).
        libc::mallopt(-3, 32 << 20);
        libc::mallopt(-1, i32::MAX);
    }
}

/// Rust ignores SIGPIPE, so `println!` panics once a reader of stdout has gone (`potr3d describe
/// m.onnx | head -1`); with the default action the process ends quietly, as Unix tools do.
fn default_sigpipe() {
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() {
    default_sigpipe();
    tune_allocator();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Export(a) => export(a),
        Command::Lift(a) => lift(a),
        Command::Describe { model } => describe(model),
        Command::View { poses, out } => view(poses, out),
        Command::Demo { model, out } => demo(model, out),
        Command::Config { out } => write_config(out),
        Command::Augment(a) => augment(a),
        Command::Train(a) => train(a),
        Command::Eval { model, data, train_data, protocol, clips, views, seed, alone, bone_fit, lens, out, engine } => {
            let bone_fit = bone_fit.then_some(potr3d_core::bones::BONE_FIT);
            let opts = potr3d_eval::EvalOptions { clips, seed, views, alone, bone_fit, lens };
            eval(model, data, train_data, protocol.into(), opts, out, engine)
        }
        Command::Bench(b) => bench::run(b),
        Command::Sample { out, frames, people, noise, seed, coco } => sample(out, frames, people, noise, seed, coco),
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
    let lifter = match (&a.weights, a.init) {
        (Some(w), None) => Lifter::load(w, cfg.as_ref(), &dev)?,
        (None, Some(InitArg::Random)) => Lifter::random(&cfg.unwrap_or_default(), a.seed, &dev)?,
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
    if !a.model.exists() {
        bail!("{}: model not found (export one with `potr3d export` and pass --model)", a.model.display());
    }
    if let Some(f) = a.focal {
        if !(f.is_finite() && f > 0.0) {
            bail!("--focal must be a positive number of pixels, found {f}");
        }
    }
    if let Some(f) = a.fov {
        if !(f > 1.0 && f < 179.0) {
            bail!("--fov must be a horizontal field of view in degrees, between 1 and 179, found {f}");
        }
    }
    let model = a.engine.open(&a.model)?;
    println!("engine: {}, {} clip thread(s){}", model.engine_name(), a.engine.threads(), engines::fused_note(&model));
    // A tracks2d file is streamed (constant memory whatever the video's length) unless --render
    // asks for every frame at once; COCO results are tracked in memory, so they take the
    // whole-file path, as does a tracks2d file whose header fields follow its frames.
    // CSV and TRC are written from the whole lift.
    let forced_whole = a.format.is_some_and(|f| f != FormatArg::Tracks2d) || table_of(&a.out).is_some();
    if a.render.is_none() && !forced_whole && !potr3d_track::input::is_read_whole(&a.input)? {
        match lift_streaming(&a, &model)? {
            Streamed::Done(_) => return Ok(()),
            Streamed::Unstreamable(why) => eprintln!("note: {}: {why}; reading the whole file", a.input.display()),
        }
    }
    let flags = potr3d_track::input::CameraFlags { image_size: a.image_size, camera: camera_override(&a) };
    let definitions = if a.keep_detector_joints { DetectorDefinitions::IDENTITY } else { DETECTOR_TO_RIG };
    let (tracks, kind) =
        potr3d_track::input::read_input(&a.input, &flags, definitions, model.info().mask_threshold, a.format.map(Into::into))?;
    if let Some(p) = &a.tracks_out {
        let json = serde_json::to_vec(&tracks.to_file())?;
        write_atomic(p, &json).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    if let potr3d_track::input::InputKind::Detections {
        title,
        detections,
        tracked,
        tracks,
        skipped_categories,
        skipped_empty,
        clamped_scores,
        layout_note,
    } = &kind
    {
        if let Some(n) = layout_note {
            println!("{n}");
        }
        println!(
            "{title}: {detections} person detections{}, {tracks} tracks{}; skipped {skipped_categories} of other categories and {skipped_empty} empty (all-zero or without keypoints)",
            if *tracked { " without ids" } else { " with track ids" },
            if *tracked { " found by the tracker" } else { "" }
        );
        if *clamped_scores > 0 {
            eprintln!("warning: {clamped_scores} keypoint scores above 1 were read as 1");
        }
    }
    let bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} clips {elapsed} ETA {eta}").expect("template"));
    bar.set_message("lifting");
    let poses = model
        .lift(&tracks, &lift_options(&a), &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })
        .with_context(|| a.input.display().to_string())?;
    bar.finish_and_clear();
    write_poses(&a.out, &poses)?;
    let people: usize = poses.frames.iter().map(|f| f.people.len()).sum();
    let what = if table_of(&a.out) == Some("trc") { "lifted".to_string() } else { format!("wrote {}", a.out.display()) };
    println!("{what} ({} frames, {} person-frames, model {})", poses.frames.len(), people, poses.model.name);
    let thr = model.info().mask_threshold;
    let people_in: usize =
        tracks.frames.iter().map(|f| f.people.iter().filter(|p| potr3d_core::clip::has_valid_keypoint(&p.keypoints, thr)).count()).sum();
    println!("person-frames: {people_in} in the input (with a keypoint above the threshold), {people} lifted");
    if let Some(r) = &a.render {
        let n = potr3d_render::lift::render(&tracks, &poses, r, model.info().mask_threshold)?;
        println!("rendered {n} frames to {}", r.display());
    }
    print_camera(&tracks.camera, tracks.camera_defaulted, camera_override(&a));
    print_lens(model.info(), &tracks.camera, tracks.image, a.lens);
    Ok(())
}

/// Writes the poses in the format `--out` names (`core::formats::poses_tables::write_poses`).
fn write_poses(out: &std::path::Path, poses: &potr3d_core::formats::Poses3dFile) -> Result<()> {
    for (path, person) in write_poses_to(out, poses).with_context(|| format!("{}: cannot write", out.display()))? {
        if let Some(id) = person {
            println!("wrote {} (person {id}, OpenSim markers, metres, Y up)", path.display());
        }
    }
    Ok(())
}

/// --focal, --camera or --fov (clap lets through at most one).
fn camera_override(a: &LiftArgs) -> Option<CameraOverride> {
    a.focal.map(CameraOverride::Focal).or(a.camera.map(CameraOverride::Intrinsics)).or(a.fov.map(CameraOverride::HorizontalFov))
}

/// Says when the camera was shown to the model through another lens (`--lens`).
fn print_lens(info: &potr3d_runtime::ModelInfo, k: &potr3d_core::Intrinsics, image: potr3d_core::ImageSize, lens: LensArg) {
    let zoom = potr3d_runtime::LensUse::from(lens).zoom(k, image, info.focal_over_width);
    if let (Some([lo, hi]), true) = (info.focal_over_width, zoom != 1.0) {
        let r = k.fx / image.width;
        println!(
            "note: the camera's focal length is {r:.2} x the image width, outside the {lo:.2} to {hi:.2} the model was trained on: \
             the model saw the same rays through {:.2} x (--lens as-given keeps the camera as it is)",
            r * zoom
        );
    }
}

/// Says which camera the poses were lifted with, and where it came from.
fn print_camera(k: &potr3d_core::Intrinsics, defaulted: bool, given: Option<CameraOverride>) {
    let from = match (defaulted, given) {
        (true, _) => {
            println!("note: the input has no camera; assumed focal {} px at the image centre", potr3d_core::camera::DEFAULT_FOCAL_PX);
            "assumed".to_string()
        }
        (false, Some(o)) => format!("from {}", o.flag()),
        (false, None) => "from the input".to_string(),
    };
    println!("camera: fx {:.1}, fy {:.1}, cx {:.1}, cy {:.1} px ({from})", k.fx, k.fy, k.cx, k.cy);
}

/// The lift's options from `potr3d lift`'s flags.
fn lift_options(a: &LiftArgs) -> LiftOptions {
    LiftOptions {
        overlap: a.overlap,
        too_many: a.too_many.into(),
        threads: a.engine.threads(),
        bone_fit: a.bone_fit.into(),
        bone_lookahead: Some(a.bone_lookahead),
        bone_passes: a.bone_passes.into(),
        lens: a.lens.into(),
    }
}

/// `potr3d lift` of a tracks2d file in one pass (`potr3d_runtime::lift_tracks2d_file`), with a
/// spinner.
fn lift_streaming(a: &LiftArgs, model: &Model) -> Result<Streamed> {
    let job =
        FileLift { input: &a.input, out: &a.out, tracks_out: a.tracks_out.as_deref(), camera: camera_override(a), opts: lift_options(a) };
    let bar =
        ProgressBar::new_spinner().with_style(ProgressStyle::with_template("{spinner} lifting: {pos} frames {elapsed}").expect("template"));
    let done = lift_tracks2d_file(model, &job, &mut || bar.inc(1));
    bar.finish_and_clear();
    let done = done?;
    if let Streamed::Done(s) = &done {
        println!("wrote {} ({} frames, {} person-frames, model {})", a.out.display(), s.frames, s.person_frames, model.info().name);
        println!("person-frames: {} in the input (with a keypoint above the threshold), {} lifted", s.person_frames_in, s.person_frames);
        print_camera(&s.camera, s.camera_defaulted, camera_override(a));
        print_lens(model.info(), &s.camera, s.image, a.lens);
    }
    Ok(done)
}

fn view(poses: PathBuf, out: PathBuf) -> Result<()> {
    let p = potr3d_core::formats::Poses3dFile::read(&poses)?;
    let title = poses.file_name().map_or_else(|| poses.display().to_string(), |n| n.to_string_lossy().to_string());
    write_atomic(&out, potr3d_render::viewer::viewer_html(&p, &title).as_bytes())
        .with_context(|| format!("{}: cannot write", out.display()))?;
    let people: usize = p.frames.iter().map(|f| f.people.len()).sum();
    println!("wrote {} ({} frames, {people} person-frames; open it in a browser)", out.display(), p.frames.len());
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

fn sample(out: PathBuf, frames: usize, people: usize, noise: f32, seed: u64, coco: bool) -> Result<()> {
    if frames == 0 || people == 0 || frames > 100_000 || people > 16 {
        bail!("--frames must be in 1..=100000 and --people in 1..=16");
    }
    if !(noise.is_finite() && noise >= 0.0) {
        bail!("--noise must be a non-negative number of pixels");
    }
    let (file, _) = potr3d_core::synthetic::walking_scene(frames, people, noise, seed);
    let json = if coco { serde_json::to_vec(&potr3d_core::synthetic::scene_as_coco(&file, seed))? } else { serde_json::to_vec(&file)? };
    write_atomic(&out, &json).with_context(|| format!("{}: cannot write", out.display()))?;
    println!(
        "wrote {} ({frames} frames, {people} people walking, seed {seed}, {}; image 1280x720, focal 1000 px)",
        out.display(),
        if coco { "COCO results without ids" } else { "potr3d.tracks2d.v1" }
    );
    Ok(())
}

fn augment_config(path: &Option<PathBuf>) -> Result<potr3d_augment::AugmentConfig> {
    Ok(match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
            let cfg: potr3d_augment::AugmentConfig =
                serde_json::from_str(&text).with_context(|| format!("{}: not an augmentation config", p.display()))?;
            cfg.validate().with_context(|| p.display().to_string())?;
            cfg
        }
        None => potr3d_augment::AugmentConfig::default(),
    })
}

fn augment(a: AugmentArgs) -> Result<()> {
    if a.count == 0 || a.count > 1_000_000 {
        bail!("--count must be in 1..=1000000");
    }
    if a.preview.is_none() && a.out.is_none() && a.tracks2d.is_none() {
        bail!("nothing to do: give --preview PNG, --out FILE and/or --tracks2d FILE");
    }
    let cfg = augment_config(&a.config)?;
    let motions = potr3d_augment::dataset::load_motions(&a.data, a.threads)?;
    let frames: usize = motions.iter().map(|m| m.frames.len()).sum();
    println!("{} motions, {} frames at 30 fps", motions.len(), frames);
    let gen = potr3d_augment::Generator::new(cfg.clone(), motions, a.seed)?;
    let clips = gen.clips(a.start, a.count, a.threads)?;
    if let Some(p) = &a.preview {
        let shown = &clips[..clips.len().min(6)];
        let canvas = potr3d_render::clips::render(shown);
        write_atomic(p, &canvas.to_png()).with_context(|| format!("{}: cannot write", p.display()))?;
        println!("wrote {} ({} clips drawn)", p.display(), shown.len());
    }
    if let Some(p) = &a.out {
        let file = potr3d_augment::export::to_file(&clips, &cfg, a.seed);
        write_atomic(p, &serde_json::to_vec(&file)?).with_context(|| format!("{}: cannot write", p.display()))?;
        println!("wrote {} ({} clips)", p.display(), clips.len());
    }
    if let Some(p) = &a.tracks2d {
        let file = potr3d_augment::export::to_file(&clips[..1], &cfg, a.seed);
        write_atomic(p, &serde_json::to_vec(&file.clips[0].tracks)?).with_context(|| format!("{}: cannot write", p.display()))?;
        println!(
            "wrote {} (clip {} as potr3d.tracks2d.v1, {} people, {} frames)",
            p.display(),
            clips[0].index,
            clips[0].persons,
            clips[0].t
        );
    }
    Ok(())
}

fn train(a: TrainArgs) -> Result<()> {
    let mut cfg = potr3d_train::load_train_config(a.config.as_deref())?;
    if let Some(s) = a.steps {
        cfg.steps = s;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    let motions = potr3d_augment::dataset::load_motions(&a.data, cfg.threads)?;
    let mut t = potr3d_train::Trainer::open(cfg.clone(), motions, &a.out, a.resume)?;
    println!(
        "{} {} at step {} of {} ({} parameters); run folder {}",
        if t.step > 0 { "resuming" } else { "training" },
        cfg.model.name,
        t.step,
        cfg.steps,
        t.model.lifter.param_count(),
        a.out.display()
    );
    let done = potr3d_train::run(&mut t, potr3d_train::RunOptions { max_steps_now: a.max_steps_now })?;
    println!(
        "stopped at step {} of {} after {:.0} s; checkpoint {}",
        done.step,
        cfg.steps,
        done.seconds,
        a.out.join("last.ckpt.safetensors").display()
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn eval(
    model: PathBuf,
    data: PathBuf,
    train_data: Option<PathBuf>,
    protocol: potr3d_eval::Protocol,
    opts: potr3d_eval::EvalOptions,
    out: Option<PathBuf>,
    engine: engines::EngineFlags,
) -> Result<()> {
    if opts.clips == 0 || opts.views == 0 {
        bail!("--clips and --views must be positive");
    }
    let train_dir = match train_data {
        Some(p) => p,
        None => potr3d_eval::protocols::default_train_dir(&data, protocol)?,
    };
    // A .safetensors is evaluated in candle directly (a training checkpoint, before export).
    let model = if model.extension().is_some_and(|e| e == "safetensors") {
        potr3d_eval::EvalModel::load(&model)?
    } else {
        potr3d_eval::EvalModel::Runtime(engine.open(&model)?)
    };
    let r = potr3d_eval::evaluate(&model, &data, &train_dir, protocol, &opts)?;
    print!("{}", potr3d_eval::markdown(&r));
    if let Some(p) = out {
        write_atomic(&p, &serde_json::to_vec_pretty(&r)?).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    Ok(())
}

/// The demo's sample and the shipped model, built into the binary so that `potr3d demo` runs
/// in any folder after `cargo install`.
pub(crate) const DEMO_SAMPLE: &[u8] = include_bytes!("../examples/demo.tracks2d.json");
const SHIPPED_MODEL: &[u8] = include_bytes!("../models/potr3d.onnx");

fn demo(model: Option<PathBuf>, out: PathBuf) -> Result<()> {
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    let input = out.join("demo.tracks2d.json");
    write_atomic(&input, DEMO_SAMPLE).with_context(|| format!("{}: cannot write", input.display()))?;
    let model = match model {
        Some(m) => m,
        None => {
            let m = out.join("potr3d.onnx");
            write_atomic(&m, SHIPPED_MODEL).with_context(|| format!("{}: cannot write", m.display()))?;
            m
        }
    };
    lift(LiftArgs {
        input,
        format: None,
        model,
        image_size: None,
        focal: None,
        camera: None,
        fov: None,
        too_many: TooManyArg::Group,
        out: out.join("demo.poses3d.json"),
        overlap: None,
        tracks_out: None,
        keep_detector_joints: false,
        bone_fit: BoneFitArg::Detector,
        bone_lookahead: potr3d_runtime::BONE_LOOKAHEAD,
        bone_passes: BonePassesArg::Two,
        lens: LensArg::TrainingRange,
        render: Some(out.join("demo.gif")),
        engine: engines::EngineFlags { engine: engines::EngineArg::Tract, threads: None, weights: None },
    })
}
