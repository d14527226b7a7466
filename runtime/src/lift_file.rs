//! A `potr3d.tracks2d.v1` file lifted to a `potr3d.poses3d.v1` file in one pass: frames are
//! read, lifted and written one at a time (constant memory whatever the video's length), and
//! the outputs appear (renamed into place) only once everything succeeded.

use crate::{LiftOptions, LiftStream, Model, RuntimeError};
use potr3d_core::camera::{CameraOverride, ImageSize, Intrinsics};
use potr3d_core::formats::{
    stream_tracks2d, AtomicFile, FormatError, Frame2d, Frame3d, JsonFramesWriter, Person2d, StreamError, TrackedFrame, Tracks2dFile,
    Tracks2dHeader, Tracks2dSink, TRACKS2D_FORMAT,
};
use std::path::{Path, PathBuf};

/// What to lift and where to write it.
#[derive(Debug, Clone)]
pub struct FileLift<'a> {
    pub input: &'a Path,
    pub out: &'a Path,
    /// Also copy the input (body15, the camera made explicit) here.
    pub tracks_out: Option<&'a Path>,
    /// Replaces the file's camera (or part of it).
    pub camera: Option<CameraOverride>,
    pub opts: LiftOptions,
}

#[derive(Debug, Clone, Copy)]
pub struct FileLiftSummary {
    pub frames: usize,
    /// Person-frames written.
    pub person_frames: usize,
    /// Person-frames of the input with at least one keypoint at or above the model's threshold
    /// (the ones a lift can give an output for).
    pub person_frames_in: usize,
    /// The camera the poses were lifted with.
    pub camera: Intrinsics,
    /// The input had no camera and none was given: the default one was assumed.
    pub camera_defaulted: bool,
    /// The input's image size.
    pub image: ImageSize,
}

pub enum Streamed {
    Done(FileLiftSummary),
    /// Valid JSON that cannot be read in one pass (its header fields follow its frames);
    /// nothing was written.
    Unstreamable(String),
}

#[derive(Debug, thiserror::Error)]
pub enum FileLiftError {
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error("{path}: cannot write")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{input}")]
    Lift {
        input: PathBuf,
        #[source]
        source: RuntimeError,
    },
}

fn write_error(path: &Path, source: std::io::Error) -> FileLiftError {
    FileLiftError::Write { path: path.to_path_buf(), source }
}

/// Lifts `job.input` to `job.out` a frame at a time; `on_frame` is called once per frame read.
/// Errors are reported after the whole input was read and checked, in the order of the
/// whole-file path: input, `tracks_out`, lift, output.
pub fn lift_tracks2d_file(model: &Model, job: &FileLift, on_frame: &mut dyn FnMut()) -> Result<Streamed, FileLiftError> {
    let mut sink = Sink {
        model,
        job,
        on_frame,
        header: None,
        stream: None,
        poses: None,
        tracks: None,
        lift_error: None,
        poses_error: None,
        tracks_error: None,
        person_frames: 0,
        person_frames_in: 0,
    };
    let summary = match stream_tracks2d(job.input, model.info().mask_threshold, &mut sink) {
        Ok(s) => s,
        Err(StreamError::Format(e)) => return Err(e.into()),
        Err(StreamError::Unstreamable(why)) => return Ok(Streamed::Unstreamable(why)), // the writers' temporary files go with `sink`
        Err(StreamError::Sink(never)) => match never {},
    };
    if let Some(e) = sink.tracks_error.take() {
        return Err(e);
    }
    if let (Some(w), Some(p)) = (sink.tracks.take(), job.tracks_out) {
        w.finish().and_then(|f| f.commit()).map_err(|e| write_error(p, e))?;
    }
    if let Some(e) = sink.lift_error.take() {
        return Err(e);
    }
    let stream = sink.stream.take().expect("a valid file has a header");
    let rest = stream.finish().map_err(|source| FileLiftError::Lift { input: job.input.to_path_buf(), source })?;
    sink.write_poses(rest);
    if let Some(e) = sink.poses_error.take() {
        return Err(e);
    }
    let w = sink.poses.take().expect("no write error");
    let frames = w.frames();
    w.finish().and_then(|f| f.commit()).map_err(|e| write_error(job.out, e))?;
    debug_assert_eq!(frames, summary.frames);
    Ok(Streamed::Done(FileLiftSummary {
        frames,
        person_frames: sink.person_frames,
        person_frames_in: sink.person_frames_in,
        camera: sink.header.map(|h| h.camera).expect("a valid file has a header"),
        camera_defaulted: sink.header.is_some_and(|h| h.camera_defaulted),
        image: sink.header.map(|h| h.image).expect("a valid file has a header"),
    }))
}

/// What happens to each frame of the streamed file: it is lifted and the poses that became
/// final are written, and it is copied to `tracks_out`. Each part keeps its first error and
/// stops working.
struct Sink<'m, 'j> {
    model: &'m Model,
    job: &'j FileLift<'j>,
    on_frame: &'j mut dyn FnMut(),
    header: Option<Tracks2dHeader>,
    stream: Option<LiftStream<'m>>,
    poses: Option<JsonFramesWriter<AtomicFile>>,
    tracks: Option<JsonFramesWriter<AtomicFile>>,
    lift_error: Option<FileLiftError>,
    poses_error: Option<FileLiftError>,
    tracks_error: Option<FileLiftError>,
    person_frames: usize,
    person_frames_in: usize,
}

impl Sink<'_, '_> {
    fn write_poses(&mut self, frames: Vec<Frame3d>) {
        let Some(w) = &mut self.poses else { return };
        for f in &frames {
            self.person_frames += f.people.len();
            if let Err(e) = w.frame(f) {
                self.poses_error = Some(write_error(self.job.out, e));
                self.poses = None;
                return;
            }
        }
    }
}

impl Tracks2dSink for Sink<'_, '_> {
    type Error = std::convert::Infallible;

    fn header(&mut self, h: &Tracks2dHeader) -> Result<(), Self::Error> {
        let mut h = *h;
        if let Some(o) = self.job.camera {
            h.camera = o.apply(h.image, h.camera);
            h.camera_defaulted = false;
        }
        self.header = Some(h);
        if let Some(p) = self.job.tracks_out {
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
                Err(e) => self.tracks_error = Some(write_error(p, e)),
            }
        }
        match self.model.lift_stream(&h, &self.job.opts) {
            Ok(s) => {
                match AtomicFile::create(self.job.out).and_then(|f| JsonFramesWriter::new(f, s.header())) {
                    Ok(w) => self.poses = Some(w),
                    Err(e) => self.poses_error = Some(write_error(self.job.out, e)),
                }
                self.stream = Some(s);
            }
            Err(source) => self.lift_error = Some(FileLiftError::Lift { input: self.job.input.to_path_buf(), source }),
        }
        Ok(())
    }

    fn frame(&mut self, f: TrackedFrame) -> Result<(), Self::Error> {
        (self.on_frame)();
        let thr = self.model.info().mask_threshold;
        self.person_frames_in += f.people.iter().filter(|p| potr3d_core::clip::has_valid_keypoint(&p.keypoints, thr)).count();
        if let (Some(w), Some(p)) = (&mut self.tracks, self.job.tracks_out) {
            let file_frame = Frame2d {
                frame: f.frame,
                people: f
                    .people
                    .iter()
                    .map(|p| Person2d { id: p.id, keypoints: p.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect() })
                    .collect(),
            };
            if let Err(e) = w.frame(&file_frame) {
                self.tracks_error = Some(write_error(p, e));
                self.tracks = None;
            }
        }
        if let Some(s) = &mut self.stream {
            match s.push(f) {
                Ok(done) => self.write_poses(done),
                Err(source) => {
                    self.lift_error = Some(FileLiftError::Lift { input: self.job.input.to_path_buf(), source });
                    self.stream = None;
                    self.poses = None;
                }
            }
        }
        Ok(())
    }
}
