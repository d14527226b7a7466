//! The `potr3d` command line: a thin layer over the model, exporter and runtime crates.

mod bench;
mod data;
mod eval;
mod input;
mod render;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use potr3d_core::formats::write_atomic;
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
    /// The main job on the shipped default: lift the bundled sample (examples/demo.tracks2d.json)
    /// with the shipped model and write the poses and a render.
    Demo {
        /// The model (default: the shipped one).
        #[arg(long, default_value = "models/potr3d.onnx")]
        model: PathBuf,
        /// The output folder.
        #[arg(long, default_value = "out")]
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
        /// val, unseen-views or holdout.
        #[arg(long)]
        protocol: String,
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
        /// Also write the metrics as JSON.
        #[arg(long)]
        out: Option<PathBuf>,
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
struct TrainArgs {
    /// Training config (JSON, see `potr3d-model`'s TrainConfig) or a model config (then the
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
    /// Input keypoints: potr3d.tracks2d.v1 JSON, or COCO keypoint results (a JSON list of
    /// {"image_id", "category_id", "keypoints", "score", "bbox"?}), tracked here when they carry
    /// no "track_id".
    input: PathBuf,
    /// The .onnx model (default: models/potr3d.onnx).
    #[arg(long, default_value = "models/potr3d.onnx")]
    model: PathBuf,
    /// Image size WIDTHxHEIGHT (needed for COCO results, which do not carry it).
    #[arg(long, value_parser = input::parse_image_size)]
    image_size: Option<potr3d_core::ImageSize>,
    /// Focal length in pixels (default: the input's camera, else 1500 px as the paper used for
    /// in-the-wild video).
    #[arg(long)]
    focal: Option<f32>,
    /// When a clip holds more persons than the model takes: refuse (default for tracks2d input)
    /// or keep the most confident (default for COCO input).
    #[arg(long, value_parser = ["refuse", "keep-most-confident"])]
    too_many: Option<String>,
    /// Output poses, potr3d.poses3d.v1 JSON.
    #[arg(long)]
    out: PathBuf,
    /// Frames shared by consecutive clips of a long input (default T_max / 3).
    #[arg(long)]
    overlap: Option<usize>,
    /// Also write the tracked 2D input (body15, with the ids used) as potr3d.tracks2d.v1.
    #[arg(long)]
    tracks_out: Option<PathBuf>,
    /// Also draw the result: an animated .gif, or a folder of PNGs for any other path.
    #[arg(long)]
    render: Option<PathBuf>,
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

fn main() {
    tune_allocator();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Export(a) => export(a),
        Command::Lift(a) => lift(a),
        Command::Describe { model } => describe(model),
        Command::Demo { model, out } => demo(model, out),
        Command::Config { out } => write_config(out),
        Command::Augment(a) => augment(a),
        Command::Train(a) => train(a),
        Command::Eval { model, data, train_data, protocol, clips, views, seed, out } => {
            eval::run(model, data, train_data, protocol, clips, seed, views, out)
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
    if !a.model.exists() {
        bail!("{}: model not found (export one with `potr3d export` and pass --model)", a.model.display());
    }
    if let Some(f) = a.focal {
        if !(f.is_finite() && f > 0.0) {
            bail!("--focal must be a positive number of pixels, found {f}");
        }
    }
    let model = Model::load(&a.model)?;
    // A tracks2d file is streamed (constant memory whatever the video's length) unless --render
    // asks for every frame at once; COCO results are tracked in memory, so they take the
    // whole-file path, as does a tracks2d file whose header fields follow its frames.
    if a.render.is_none() && !input::is_coco_file(&a.input)? {
        match lift_streaming(&a, &model)? {
            Streamed::Done => return Ok(()),
            Streamed::Unstreamable(why) => eprintln!("note: {}: {why}; reading the whole file", a.input.display()),
        }
    }
    let flags = input::CameraFlags { image_size: a.image_size, focal: a.focal };
    let (tracks, kind) = input::read_input(&a.input, &flags, model.info().mask_threshold)?;
    if let Some(p) = &a.tracks_out {
        let json = serde_json::to_vec(&tracks.to_file())?;
        write_atomic(p, &json).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    let too_many = match (a.too_many.as_deref(), &kind) {
        (Some("refuse"), _) | (None, input::InputKind::Tracks2d) => potr3d_runtime::TooManyPersons::Refuse,
        _ => potr3d_runtime::TooManyPersons::KeepMostConfident,
    };
    if let input::InputKind::Coco { detections, tracked, tracks, skipped_categories, skipped_empty } = &kind {
        println!(
            "COCO results: {detections} person detections{}, {tracks} tracks{}; skipped {skipped_categories} of other categories and {skipped_empty} all-zero",
            if *tracked { " without ids" } else { " with track ids" },
            if *tracked { " found by the tracker" } else { "" }
        );
    }
    let bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} clips {elapsed} ETA {eta}").expect("template"));
    bar.set_message("lifting");
    let poses = model
        .lift(&tracks, &LiftOptions { overlap: a.overlap, too_many }, &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })
        .with_context(|| a.input.display().to_string())?;
    bar.finish_and_clear();
    let json = serde_json::to_vec(&poses).context("serialising the poses")?;
    write_atomic(&a.out, &json).with_context(|| format!("{}: cannot write", a.out.display()))?;
    let people: usize = poses.frames.iter().map(|f| f.people.len()).sum();
    println!("wrote {} ({} frames, {} person-frames, model {})", a.out.display(), poses.frames.len(), people, poses.model.name);
    if let Some(r) = &a.render {
        let n = render::render(&tracks, &poses, r, model.info().mask_threshold)?;
        println!("rendered {n} frames to {}", r.display());
    }
    if tracks.camera_defaulted {
        println!("note: the input has no camera; assumed focal {} px at the image centre", potr3d_core::camera::DEFAULT_FOCAL_PX);
    }
    Ok(())
}

enum Streamed {
    Done,
    /// Valid JSON that cannot be read in one pass; nothing was written.
    Unstreamable(String),
}

/// What `potr3d lift` does with each frame of a streamed tracks2d file: lift it and write the
/// poses that became final, and copy it to --tracks-out. Each part keeps its first error and
/// stops working; the errors are reported after the whole input was read and checked, in the
/// order of the whole-file path (input, --tracks-out, lift, output).
struct LiftSink<'m> {
    model: &'m Model,
    args: &'m LiftArgs,
    opts: LiftOptions,
    header: Option<potr3d_core::formats::Tracks2dHeader>,
    stream: Option<potr3d_runtime::LiftStream<'m>>,
    poses: Option<potr3d_core::formats::JsonFramesWriter<potr3d_core::formats::AtomicFile>>,
    tracks: Option<potr3d_core::formats::JsonFramesWriter<potr3d_core::formats::AtomicFile>>,
    lift_error: Option<anyhow::Error>,
    poses_error: Option<anyhow::Error>,
    tracks_error: Option<anyhow::Error>,
    person_frames: usize,
    bar: ProgressBar,
}

impl LiftSink<'_> {
    fn write_poses(&mut self, frames: Vec<potr3d_core::formats::Frame3d>) {
        let Some(w) = &mut self.poses else { return };
        for f in &frames {
            self.person_frames += f.people.len();
            if let Err(e) = w.frame(f) {
                self.poses_error = Some(anyhow::Error::new(e).context(format!("{}: cannot write", self.args.out.display())));
                self.poses = None;
                return;
            }
        }
    }
}

impl potr3d_core::formats::Tracks2dSink for LiftSink<'_> {
    type Error = std::convert::Infallible;

    fn header(&mut self, h: &potr3d_core::formats::Tracks2dHeader) -> Result<(), Self::Error> {
        use potr3d_core::formats::{AtomicFile, JsonFramesWriter, Tracks2dFile, TRACKS2D_FORMAT};
        let mut h = *h;
        if let Some(f) = self.args.focal {
            h.camera.fx = f;
            h.camera.fy = f;
            h.camera_defaulted = false;
        }
        self.header = Some(h);
        if let Some(p) = &self.args.tracks_out {
            // What `Tracks2d::to_file` writes: body15, the camera made explicit.
            let file = Tracks2dFile {
                format: TRACKS2D_FORMAT.into(),
                image: h.image,
                camera: Some(h.camera),
                fps: Some(h.fps),
                layout: potr3d_core::skeleton::Layout::Body15,
                frames: vec![],
            };
            match AtomicFile::create(p).and_then(|f| JsonFramesWriter::new(f, &file)) {
                Ok(w) => self.tracks = Some(w),
                Err(e) => self.tracks_error = Some(anyhow::Error::new(e).context(format!("{}: cannot write", p.display()))),
            }
        }
        match self.model.lift_stream(&h, &self.opts) {
            Ok(s) => {
                match AtomicFile::create(&self.args.out).and_then(|f| JsonFramesWriter::new(f, s.header())) {
                    Ok(w) => self.poses = Some(w),
                    Err(e) => self.poses_error = Some(anyhow::Error::new(e).context(format!("{}: cannot write", self.args.out.display()))),
                }
                self.stream = Some(s);
            }
            Err(e) => self.lift_error = Some(anyhow::Error::new(e).context(self.args.input.display().to_string())),
        }
        Ok(())
    }

    fn frame(&mut self, f: potr3d_core::formats::TrackedFrame) -> Result<(), Self::Error> {
        self.bar.inc(1);
        if let Some(w) = &mut self.tracks {
            let file_frame = potr3d_core::formats::Frame2d {
                frame: f.frame,
                people: f
                    .people
                    .iter()
                    .map(|p| potr3d_core::formats::Person2d {
                        id: p.id,
                        keypoints: p.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect(),
                    })
                    .collect(),
            };
            if let Err(e) = w.frame(&file_frame) {
                self.tracks_error = Some(
                    anyhow::Error::new(e)
                        .context(format!("{}: cannot write", self.args.tracks_out.as_ref().expect("tracks writer").display())),
                );
                self.tracks = None;
            }
        }
        if let Some(s) = &mut self.stream {
            match s.push(f) {
                Ok(done) => self.write_poses(done),
                Err(e) => {
                    self.lift_error = Some(anyhow::Error::new(e).context(self.args.input.display().to_string()));
                    self.stream = None;
                    self.poses = None;
                }
            }
        }
        Ok(())
    }
}

/// `potr3d lift` of a tracks2d file in one pass: frames are read, lifted and written one at a
/// time, the outputs appear (renamed into place) only once everything succeeded.
fn lift_streaming(a: &LiftArgs, model: &Model) -> Result<Streamed> {
    use potr3d_core::formats::StreamError;
    let too_many = match a.too_many.as_deref() {
        Some("keep-most-confident") => potr3d_runtime::TooManyPersons::KeepMostConfident,
        _ => potr3d_runtime::TooManyPersons::Refuse,
    };
    let bar =
        ProgressBar::new_spinner().with_style(ProgressStyle::with_template("{spinner} lifting: {pos} frames {elapsed}").expect("template"));
    let mut sink = LiftSink {
        model,
        args: a,
        opts: LiftOptions { overlap: a.overlap, too_many },
        header: None,
        stream: None,
        poses: None,
        tracks: None,
        lift_error: None,
        poses_error: None,
        tracks_error: None,
        person_frames: 0,
        bar,
    };
    let summary = match potr3d_core::formats::stream_tracks2d(&a.input, model.info().mask_threshold, &mut sink) {
        Ok(s) => s,
        Err(StreamError::Format(e)) => return Err(e.into()),
        Err(StreamError::Unstreamable(why)) => return Ok(Streamed::Unstreamable(why)), // the writers' temporary files go with `sink`
        Err(StreamError::Sink(never)) => match never {},
    };
    sink.bar.finish_and_clear();
    if let Some(e) = sink.tracks_error.take() {
        return Err(e);
    }
    if let (Some(w), Some(p)) = (sink.tracks.take(), &a.tracks_out) {
        w.finish().and_then(|f| f.commit()).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    if let Some(e) = sink.lift_error.take() {
        return Err(e);
    }
    let stream = sink.stream.take().expect("a valid file has a header");
    let rest = stream.finish().with_context(|| a.input.display().to_string())?;
    sink.write_poses(rest);
    if let Some(e) = sink.poses_error.take() {
        return Err(e);
    }
    let w = sink.poses.take().expect("no write error");
    let frames = w.frames();
    w.finish().and_then(|f| f.commit()).with_context(|| format!("{}: cannot write", a.out.display()))?;
    debug_assert_eq!(frames, summary.frames);
    println!("wrote {} ({} frames, {} person-frames, model {})", a.out.display(), frames, sink.person_frames, model.info().name);
    if sink.header.is_some_and(|h| h.camera_defaulted) {
        println!("note: the input has no camera; assumed focal {} px at the image centre", potr3d_core::camera::DEFAULT_FOCAL_PX);
    }
    Ok(Streamed::Done)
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
    let motions = data::load_motions(&a.data, a.threads)?;
    let frames: usize = motions.iter().map(|m| m.frames.len()).sum();
    println!("{} motions, {} frames at 30 fps", motions.len(), frames);
    let gen = potr3d_augment::Generator::new(cfg.clone(), motions, a.seed)?;
    let clips = gen.clips(a.start, a.count, a.threads)?;
    if let Some(p) = &a.preview {
        let shown = &clips[..clips.len().min(6)];
        let canvas = potr3d_augment::preview::render(shown);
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

fn train_config(path: &Option<PathBuf>) -> Result<potr3d_model::trainer::TrainConfig> {
    use potr3d_model::trainer::TrainConfig;
    let Some(p) = path else { return Ok(TrainConfig::default()) };
    let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
    if let Ok(cfg) = serde_json::from_str::<TrainConfig>(&text) {
        return Ok(cfg);
    }
    let model = Config::from_json(&text).with_context(|| format!("{}: neither a training config nor a model config", p.display()))?;
    Ok(TrainConfig { model, ..TrainConfig::default() })
}

fn plot_run(dir: &std::path::Path) -> Result<()> {
    use potr3d_core::plot::{line_plot, Series};
    let text = std::fs::read_to_string(dir.join("log.jsonl")).unwrap_or_default();
    let (mut train, mut val, mut val_rel, mut val_pa) = (vec![], vec![], vec![], vec![]);
    let mut ema: Option<f64> = None;
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else { continue };
        let step = v["step"].as_f64().unwrap_or(0.0);
        if let Some(m) = v["val"]["mpjpe_abs_mm"].as_f64() {
            val.push((step, m));
            if let Some(r) = v["val"]["mpjpe_rel_mm"].as_f64() {
                val_rel.push((step, r));
            }
            if let Some(r) = v["val"]["pa_mpjpe_mm"].as_f64() {
                val_pa.push((step, r));
            }
        } else if let Some(m) = v["mpjpe_mm"].as_f64() {
            let e = ema.map_or(m, |e| 0.98 * e + 0.02 * m);
            ema = Some(e);
            train.push((step, e));
        }
    }
    let c = line_plot(
        "mpjpe (mm)",
        "step",
        &[
            Series { label: "train (ema)", colour: [0, 90, 200], points: &train },
            Series { label: "validation abs", colour: [220, 30, 30], points: &val },
            Series { label: "validation rel", colour: [20, 150, 60], points: &val_rel },
            Series { label: "validation PA", colour: [150, 60, 200], points: &val_pa },
        ],
        720,
        420,
    );
    let p = dir.join("loss.png");
    write_atomic(&p, &c.to_png()).with_context(|| format!("{}: cannot write", p.display()))
}

fn train(a: TrainArgs) -> Result<()> {
    use potr3d_model::trainer::{LogLine, Trainer};
    let mut cfg = train_config(&a.config)?;
    if let Some(s) = a.steps {
        cfg.steps = s;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    let motions = data::load_motions(&a.data, cfg.threads)?;
    let mut t = Trainer::open(cfg.clone(), motions, &a.out, a.resume)?;
    println!(
        "{} {} at step {} of {} ({} parameters); run folder {}",
        if t.step > 0 { "resuming" } else { "training" },
        cfg.model.name,
        t.step,
        cfg.steps,
        t.model.lifter.param_count(),
        a.out.display()
    );
    let end = a.max_steps_now.map_or(cfg.steps, |m| (t.step + m).min(cfg.steps));
    let bar = ProgressBar::new(cfg.steps)
        .with_style(ProgressStyle::with_template("step {pos}/{len} [{bar:30}] {msg} {per_sec} ETA {eta}").expect("template"));
    bar.set_position(t.step);
    let started = std::time::Instant::now();
    while t.step < end {
        let t0 = std::time::Instant::now();
        let st = t.train_one()?;
        let dt = t0.elapsed().as_secs_f64();
        t.append_log(&LogLine::Step {
            step: t.step,
            loss: st.loss,
            mpjpe_mm: st.mpjpe_m * 1e3,
            mpjve_mm: st.mpjve_m * 1e3,
            lr: cfg.lr_at(t.step - 1),
            grad_norm: st.grad_norm,
            step_s: dt,
        })?;
        bar.set_position(t.step);
        bar.set_message(format!("loss {:.4} mpjpe {:.0} mm", st.loss, st.mpjpe_m * 1e3));
        if t.step % cfg.val_every == 0 || t.step == cfg.steps {
            let (m, probe) = t.validate()?;
            t.append_log(&LogLine::Val { step: t.step, val: m, probe: Some(probe) })?;
            let score = cfg.best_by.value(&m);
            if score < t.best_val_mm {
                t.best_val_mm = score;
                t.save_best()?;
            }
            bar.println(format!(
                "step {}: validation MPJPE abs {:.1} rel {:.1} PA {:.1} mm, shoulder/hip width {:.2}/{:.2}, PCK_abs {:.1} %; wrist probe {:.0} mm (others {:.0}); {:?} {:.1} (best {:.1})",
                t.step, m.mpjpe_abs_mm, m.mpjpe_rel_mm, m.pa_mpjpe_mm, m.shoulder_ratio, m.hip_ratio, m.pck_abs, probe.wrist_mm, probe.others_mm, cfg.best_by, score, t.best_val_mm
            ));
        }
        if t.step % cfg.checkpoint_every == 0 || t.step == end {
            t.save_checkpoint()?;
            plot_run(&a.out)?;
        }
    }
    bar.finish_and_clear();
    println!(
        "stopped at step {} of {} after {:.0} s; checkpoint {}",
        t.step,
        cfg.steps,
        started.elapsed().as_secs_f64(),
        a.out.join("last.ckpt.safetensors").display()
    );
    Ok(())
}

fn demo(model: PathBuf, out: PathBuf) -> Result<()> {
    let input = PathBuf::from("examples/demo.tracks2d.json");
    if !input.exists() {
        bail!("{}: the bundled sample is missing (run from the repository root)", input.display());
    }
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    lift(LiftArgs {
        input,
        model,
        image_size: None,
        focal: None,
        too_many: None,
        out: out.join("demo.poses3d.json"),
        overlap: None,
        tracks_out: None,
        render: Some(out.join("demo.gif")),
    })
}
