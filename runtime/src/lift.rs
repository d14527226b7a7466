//! Tracked 2D keypoints to metric 3D poses: clips of at most T_max frames, overlapping and
//! cross-faded at the seams, each run through the model.
//!
//! One implementation, streaming: [`LiftStream`] takes frames one at a time and hands back each
//! output frame as soon as no clip still to come covers it, so it holds at most about
//! T_max + stride frames whatever the video's length (with the bone fit on, its look-ahead
//! more: [`LiftOptions::bone_lookahead`]). [`Model::lift`] (a whole tracks file) is
//! that stream fed with every frame.

use crate::{Model, RuntimeError};
use potr3d_core::batch::InputBatch;
use potr3d_core::bones::{BoneEvidence, BoneFit, ClipFit, BONE_FIT, EVIDENCE_FRAMES};
use potr3d_core::camera::{ImageSize, Intrinsics};
use potr3d_core::clip::{
    blend_weight, check_clip_size, group_nearby, has_valid_keypoint, person_centres, plan_clips, ClipPlanner, ClipWindow, DenseClip,
    Timeline,
};
use potr3d_core::formats::{
    CameraRecord, Frame3d, ModelRecord, Person3d, Poses3dFile, TrackedFrame, Tracks2d, Tracks2dHeader, MAX_FRAMES, POSES3D_AXES,
    POSES3D_FORMAT, POSES3D_UNITS,
};
use potr3d_core::skeleton::DetectorDefinitions;
use std::collections::VecDeque;

#[derive(Debug, Clone, Default)]
pub struct LiftOptions {
    /// Frames shared by consecutive clips; default T_max / 3.
    pub overlap: Option<usize>,
    /// What to do with a clip that holds more persons than the model's N_max.
    pub too_many: TooManyPersons,
    /// Clips run at once, each on a thread of its own (clips are independent); 0 or 1: one at
    /// a time on the calling thread. The output is the same bit for bit: the clips are blended
    /// in the same order whatever the thread count.
    pub threads: usize,
    /// When each clip's persons are redrawn with the bone lengths their 2D shows
    /// (`potr3d_core::bones`).
    pub bone_fit: BoneFitUse,
    /// How many frames past a clip's end the bone fit's evidence reaches before the clip is
    /// fitted; default [`BONE_LOOKAHEAD`]. The output comes that much later in a stream.
    pub bone_lookahead: Option<usize>,
    /// How many times each clip goes through the network when the bone fit is on.
    pub bone_passes: BonePasses,
    /// How a camera outside the focal lengths the model was trained on is shown to it.
    pub lens: LensUse,
}

/// How the lift shows the network a camera whose focal length (over the image width) lies
/// outside the range the model was trained on ([`crate::ModelInfo::focal_over_width`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum LensUse {
    /// As the same rays through the focal length in the middle of the range: the 2D scaled
    /// about the principal point and the focal length alike. The 3D comes back in the same
    /// camera frame, so nothing is undone afterwards (docs/collapse.md, "Eighth session"). The
    /// middle, not the nearest end: on synthetic val clips drawn through a 1.54 x width lens
    /// the model reads MPJPE rel 60.5 mm through 0.95 x against 62.0 through 1.3 x and 64.2
    /// as given ("Ninth session"). A camera inside the range is shown as it is.
    #[default]
    TrainingRange,
    /// As given.
    AsGiven,
}

impl LensUse {
    /// The factor the 2D and the focal lengths are scaled by for a camera `camera` on an
    /// image `image`, for a model trained on `range`; 1 where nothing changes.
    pub fn zoom(self, camera: &Intrinsics, image: ImageSize, range: Option<[f32; 2]>) -> f32 {
        match (self, range) {
            (LensUse::TrainingRange, Some([lo, hi])) if camera.fx > 0.0 && image.width > 0.0 => {
                let r = camera.fx / image.width;
                if (lo..=hi).contains(&r) {
                    1.0
                } else {
                    0.5 * (lo + hi) / r
                }
            }
            _ => 1.0,
        }
    }
}

/// When the lift applies the bone fit ([`BONE_FIT`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum BoneFitUse {
    /// Where the reader moved a detector's COCO-17 hips and shoulders to the rigs' joints (the
    /// header's `definitions` are not the identity): there the lifter's skeleton, the rigs', is
    /// not the detector's, and the fit reads the detector's own from the 2D (the map undone).
    /// 2D already on the rigs' joints (body15 files, `--keep-detector-joints`) keeps the
    /// lifter's lengths, which read it better (docs/collapse.md, "Eighth session").
    #[default]
    Detector,
    /// Every input.
    Always,
    /// Never: the lifter's own bone lengths.
    Off,
}

impl BoneFitUse {
    /// The fit for a video with `header`, if any.
    pub fn fit_for(self, header: &Tracks2dHeader) -> Option<BoneFit> {
        match self {
            BoneFitUse::Always => Some(BONE_FIT),
            BoneFitUse::Detector if header.definitions != DetectorDefinitions::IDENTITY => Some(BONE_FIT),
            _ => None,
        }
    }
}

/// The default look-ahead of the bone fit ([`LiftOptions::bone_lookahead`]), in frames: 5 s at
/// 30 fps. A clip is fitted on what the person shows up to this far past its end, so the first
/// clips of a video get the lengths the next seconds show rather than their own frames alone
/// (on the real multi-view trials, docs/collapse.md, "Ninth session"). 0: the lengths of the
/// frames up to the clip's end, with no delay.
pub const BONE_LOOKAHEAD: usize = 150;

/// How the bone fit uses the network ([`LiftOptions::bone_passes`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum BonePasses {
    /// The network's output redrawn with the lengths the 2D shows.
    One,
    /// The first pass's depths give the lengths; a second pass reads the person's 2D redrawn on
    /// the lifter's own proportions (the rigs' it was trained on, the 2D size kept), and its
    /// pose, placed at the first pass's root, is redrawn with the person's lengths. Twice the
    /// network's time. On the real multi-view trials 3.0 to 11.2 mm of PA-MPJPE better than
    /// [`BonePasses::One`] (docs/collapse.md, "Ninth session").
    #[default]
    Two,
}

/// The rule for clips with more persons than the model takes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum TooManyPersons {
    /// Lift everyone: the clip's persons are split into groups of at most N_max, nearby persons
    /// together (`potr3d_core::clip::group_nearby`, so that the persons who interact see each
    /// other), and each group is run as a clip of its own.
    #[default]
    Group,
    /// Refuse the input, naming the frames and ids.
    Refuse,
    /// Keep the N_max persons with the largest sum of keypoint confidences in the clip (ties:
    /// the smaller id); the others get no output in that clip.
    KeepMostConfident,
}

/// One clip's `joints_cam`, or why it failed.
type ClipResult = Result<Vec<f32>, RuntimeError>;

/// A clip run but not yet blended in: its bone fit waits for the evidence of the frames after it.
struct Unfitted {
    window: ClipWindow,
    clip: DenseClip,
    batch: InputBatch,
    joints: Vec<f32>,
}

/// A clip whose evidence has come in, with its fit planned (`None`: a clip the fit cannot read).
type Released = (Unfitted, Option<ClipFit>);

/// One timeline slot not yet final: its input frame (`None` in a gap of the frame numbers) and,
/// per person id, the weighted sum of the joints of the clips run so far and the total weight.
struct Slot {
    frame: Option<TrackedFrame>,
    acc: Vec<(i64, Vec<f32>, f32)>,
}

/// A lift in progress. Feed frames in increasing frame order with [`LiftStream::push`], then call
/// [`LiftStream::finish`]; the output frames come back in input order, one per input frame, and
/// are bit for bit those of lifting the whole file at once: the clips are `plan_clips`'s, run in
/// the same order and blended with the same weights.
///
/// After an error the stream is spent: every later call returns an error.
pub struct LiftStream<'m> {
    model: &'m Model,
    camera: Intrinsics,
    image: ImageSize,
    header: Poses3dFile,
    overlap: usize,
    too_many: TooManyPersons,
    planner: ClipPlanner,
    /// The first and the last frame number pushed.
    first: Option<u64>,
    last: Option<u64>,
    /// The timeline index of `slots[0]`; `slots` runs to the last slot seen.
    base: usize,
    slots: VecDeque<Slot>,
    /// Windows confirmed but not run yet: they run together once `threads` of them are in.
    pending: Vec<ClipWindow>,
    threads: usize,
    bone_fit: Option<BoneFit>,
    /// The lens the network is shown the camera through ([`LensUse::zoom`]).
    zoom: f32,
    definitions: DetectorDefinitions,
    /// What the clips run so far showed of each person's bones.
    evidence: BoneEvidence,
    /// Frames past a clip's end the evidence must reach before the clip is fitted.
    lookahead: usize,
    /// Clips run, in order, waiting for that evidence.
    unfitted: VecDeque<Unfitted>,
    passes: BonePasses,
    clips: usize,
    failed: bool,
}

impl Model {
    /// Starts a streaming lift of a video whose header (image, camera, fps) is `header`.
    pub fn lift_stream(&self, header: &Tracks2dHeader, opts: &LiftOptions) -> Result<LiftStream<'_>, RuntimeError> {
        let t_max = self.info.t_max;
        let overlap = opts.overlap.unwrap_or(t_max / 3);
        if overlap >= t_max {
            return Err(RuntimeError::Input(format!("overlap {overlap} must be below the model's T_max {t_max}")));
        }
        let lookahead = opts.bone_lookahead.unwrap_or(BONE_LOOKAHEAD);
        // A clip is fitted on evidence that still holds its own frames and its persons.
        if lookahead + t_max > EVIDENCE_FRAMES {
            return Err(RuntimeError::Input(format!(
                "a bone-fit look-ahead of {lookahead} frames is more than the {} the evidence holds past a clip of {t_max}",
                EVIDENCE_FRAMES - t_max
            )));
        }
        Ok(LiftStream {
            model: self,
            camera: header.camera,
            image: header.image,
            header: self.poses_header(header),
            overlap,
            too_many: opts.too_many,
            planner: ClipPlanner::new(t_max, overlap),
            first: None,
            last: None,
            base: 0,
            slots: VecDeque::new(),
            pending: Vec::new(),
            threads: opts.threads.max(1),
            bone_fit: opts.bone_fit.fit_for(header),
            zoom: opts.lens.zoom(&header.camera, header.image, self.info.focal_over_width),
            definitions: header.definitions,
            evidence: BoneEvidence::default(),
            lookahead,
            unfitted: VecDeque::new(),
            passes: opts.bone_passes,
            clips: 0,
            failed: false,
        })
    }

    /// The `potr3d.poses3d.v1` fields other than the frames for a video with `header`.
    pub fn poses_header(&self, header: &Tracks2dHeader) -> Poses3dFile {
        let (info, c) = (&self.info, header.camera);
        Poses3dFile {
            format: POSES3D_FORMAT.into(),
            joints: info.joints.clone(),
            parents: info.parents.clone(),
            units: POSES3D_UNITS.into(),
            axes: POSES3D_AXES.into(),
            camera: CameraRecord {
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                width: header.image.width,
                height: header.image.height,
                source: if header.camera_defaulted {
                    format!("assumed: no camera in the input, focal {} px and the image centre", potr3d_core::camera::DEFAULT_FOCAL_PX)
                } else {
                    "input".into()
                },
            },
            fps: header.fps,
            model: ModelRecord { name: info.name.clone(), sha256: info.sha256.clone() },
            frames: vec![],
        }
    }

    /// Lifts a whole tracks file. `progress(done, total)` is called after each clip.
    pub fn lift(&self, tracks: &Tracks2d, opts: &LiftOptions, progress: &mut dyn FnMut(usize, usize)) -> Result<Poses3dFile, RuntimeError> {
        let mut stream = self.lift_stream(&tracks.header(), opts)?;
        // The whole timeline is at hand: check it (the errors of an unordered or absurdly long
        // input, as the stream would find them only part way) and count the clips.
        let timeline = Timeline::new(&tracks.frames).map_err(RuntimeError::Input)?;
        let total = plan_clips(timeline.slots.len(), self.info.t_max, stream.overlap).len();
        drop(timeline);
        let mut frames = Vec::with_capacity(tracks.frames.len());
        let mut reported = 0;
        for f in &tracks.frames {
            frames.extend(stream.push(f.clone())?);
            while reported < stream.clips_run() {
                reported += 1;
                progress(reported, total);
            }
        }
        let mut out = stream.header().clone();
        frames.extend(stream.finish()?);
        while reported < total {
            reported += 1;
            progress(reported, total);
        }
        out.frames = frames;
        Ok(out)
    }
}

impl<'m> LiftStream<'m> {
    /// The output file's fields other than the frames.
    pub fn header(&self) -> &Poses3dFile {
        &self.header
    }

    /// Clips planned and run so far (clips with nobody in them count, as in the whole-file lift).
    pub fn clips_run(&self) -> usize {
        self.clips
    }

    /// Frames held (the input frames and sums of the slots not yet final).
    pub fn buffered_slots(&self) -> usize {
        self.slots.len()
    }

    /// Adds the next input frame; returns the output frames that became final, in order.
    pub fn push(&mut self, frame: TrackedFrame) -> Result<Vec<Frame3d>, RuntimeError> {
        if self.failed {
            return Err(RuntimeError::Input("the lift stopped at an earlier error".into()));
        }
        let r = self.push_inner(frame);
        self.failed = r.is_err();
        r
    }

    fn push_inner(&mut self, frame: TrackedFrame) -> Result<Vec<Frame3d>, RuntimeError> {
        let first = *self.first.get_or_insert(frame.frame);
        if self.last.is_some_and(|l| frame.frame <= l) {
            return Err(RuntimeError::Input(format!("frame {} is out of order or repeated: frames must increase", frame.frame)));
        }
        if frame.frame - first >= MAX_FRAMES as u64 {
            return Err(RuntimeError::Input(format!(
                "frames {first} to {} span more than the {MAX_FRAMES} frames this tool accepts (or are not in increasing order)",
                frame.frame
            )));
        }
        self.last = Some(frame.frame);
        let at = (frame.frame - first) as usize;
        let mut out = Vec::new();
        while self.planner.seen() < at {
            self.advance(None, &mut out)?; // a gap in the frame numbers: empty slots
        }
        self.advance(Some(frame), &mut out)?;
        Ok(out)
    }

    /// Ends the input; returns the remaining output frames.
    pub fn finish(mut self) -> Result<Vec<Frame3d>, RuntimeError> {
        if self.failed {
            return Err(RuntimeError::Input("the lift stopped at an earlier error".into()));
        }
        if let Some(w) = self.planner.finish() {
            self.pending.push(w);
        }
        self.run_pending()?;
        let ready = self.release(usize::MAX);
        self.complete(ready)?;
        let mut out = Vec::new();
        while let Some(slot) = self.slots.pop_front() {
            out.extend(self.output(slot));
        }
        Ok(out)
    }

    /// One more timeline slot: runs the regular clip it confirms, then hands out what is final.
    fn advance(&mut self, frame: Option<TrackedFrame>, out: &mut Vec<Frame3d>) -> Result<(), RuntimeError> {
        self.slots.push_back(Slot { frame, acc: Vec::new() });
        if let Some(w) = self.planner.push_slot() {
            self.pending.push(w);
            if self.pending.len() >= self.threads {
                self.run_pending()?;
            }
        }
        // A slot is final once no window to come covers it, the pending ones have run and the
        // ones run have been fitted.
        let final_below = [self.pending.first().map(|w| w.start), self.unfitted.front().map(|u| u.window.start)]
            .into_iter()
            .flatten()
            .fold(self.planner.final_below(), usize::min);
        while self.base < final_below {
            let slot = self.slots.pop_front().expect("final slots are buffered");
            self.base += 1;
            out.extend(self.output(slot));
        }
        Ok(())
    }

    /// The output frame of a final slot (none for a gap).
    fn output(&self, slot: Slot) -> Option<Frame3d> {
        let thr = self.model.info.mask_threshold;
        let f = slot.frame?;
        let people = f
            .people
            .iter()
            .filter(|p| has_valid_keypoint(&p.keypoints, thr))
            .filter_map(|p| {
                let (_, sum, wsum) = slot.acc.iter().find(|e| e.0 == p.id)?;
                Some(Person3d { id: p.id, joints: sum.chunks(3).map(|c| [c[0] / wsum, c[1] / wsum, c[2] / wsum]).collect() })
            })
            .collect();
        Some(Frame3d { frame: f.frame, people })
    }

    /// Runs the pending windows (their clips in parallel on up to `threads` threads), then, in
    /// window order, adds their weighted outputs to their slots' sums, or with the bone fit on
    /// adds what they show to the evidence and queues them until it reaches far enough.
    fn run_pending(&mut self) -> Result<(), RuntimeError> {
        let windows = std::mem::take(&mut self.pending);
        let mut jobs: Vec<(ClipWindow, DenseClip)> = Vec::new();
        for &w in &windows {
            jobs.extend(self.pack(w)?.into_iter().map(|c| (w, c)));
        }
        // Each clip's input, built once: the engine reads it, then the bone fit.
        let batches: Vec<InputBatch> =
            jobs.iter().map(|(_, clip)| InputBatch::from_clip(clip, &self.camera, self.image).zoomed(self.zoom)).collect();
        let outputs = self.run_all(&batches);
        let thr = self.model.info.mask_threshold;
        let mut ready = Vec::new();
        for (((window, clip), batch), joints) in jobs.into_iter().zip(batches).zip(outputs) {
            let joints = joints?;
            if self.bone_fit.is_none() {
                self.accumulate(window, &clip, &joints);
                continue;
            }
            // In clip order, whatever the thread count: a clip is fitted on the evidence of the
            // clips up to the first that ends `lookahead` frames past it.
            self.evidence.observe(&batch, &clip.ids, window.start, &joints, thr, self.definitions);
            self.unfitted.push_back(Unfitted { window, clip, batch, joints });
            ready.extend(self.release(window.start + window.len));
        }
        self.complete(ready)?;
        self.clips += windows.len();
        Ok(())
    }

    /// The queued clips that the evidence, which now reaches timeline slot `seen` (exclusive;
    /// `usize::MAX` at the end of the input), covers `lookahead` frames past, each with its fit
    /// planned now.
    fn release(&mut self, seen: usize) -> Vec<Released> {
        let Some(fit) = self.bone_fit else { return vec![] };
        let thr = self.model.info.mask_threshold;
        let mut ready = Vec::new();
        while let Some(u) = self.unfitted.front() {
            if seen != usize::MAX && u.window.start + u.window.len + self.lookahead > seen {
                break;
            }
            let u = self.unfitted.pop_front().expect("a front clip");
            let plan = self.evidence.plan(&fit, &u.batch, &u.clip.ids, &u.joints, thr);
            ready.push((u, plan));
        }
        ready
    }

    /// Fits the released clips (through a second pass first with [`BonePasses::Two`]) and adds
    /// them to their slots' sums, in order.
    fn complete(&mut self, ready: Vec<Released>) -> Result<(), RuntimeError> {
        let thr = self.model.info.mask_threshold;
        // The second passes, of the clips the fit can read, run together.
        let second: Vec<InputBatch> = match self.passes {
            BonePasses::Two => ready.iter().filter_map(|(u, plan)| Some(plan.as_ref()?.second_pass_input(&u.batch, thr))).collect(),
            BonePasses::One => vec![],
        };
        let mut second = self.run_all(&second).into_iter();
        for (u, plan) in ready {
            let joints = match plan {
                Some(plan) => {
                    let again = if self.passes == BonePasses::Two { Some(second.next().expect("one per plan")?) } else { None };
                    plan.fitted(&u.batch, u.joints, again, thr)
                }
                None => u.joints,
            };
            self.accumulate(u.window, &u.clip, &joints);
        }
        Ok(())
    }

    /// Runs the network on `batches`, in parallel on up to `threads` threads.
    fn run_all(&self, batches: &[InputBatch]) -> Vec<ClipResult> {
        let model = self.model;
        let run = |b: &InputBatch| model.run(b).map(|o| o.joints_cam);
        if self.threads <= 1 || batches.len() <= 1 {
            return batches.iter().map(run).collect();
        }
        let next = std::sync::atomic::AtomicUsize::new(0);
        let done: Vec<std::sync::Mutex<Option<ClipResult>>> = batches.iter().map(|_| Default::default()).collect();
        std::thread::scope(|scope| {
            for _ in 0..self.threads.min(batches.len()) {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(b) = batches.get(i) else { break };
                    *done[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(run(b));
                });
            }
        });
        done.into_iter()
            .map(|d| {
                d.into_inner()
                    .unwrap_or_else(|e| e.into_inner())
                    .unwrap_or_else(|| Err(RuntimeError::Inference("a clip worker stopped".into())))
            })
            .collect()
    }

    /// The packed clips window `w` (all its slots buffered) runs as: one, none (nobody in it),
    /// or one per group when it holds more persons than the model takes.
    fn pack(&self, w: ClipWindow) -> Result<Vec<DenseClip>, RuntimeError> {
        let info = &self.model.info;
        let (k, thr) = (info.joints.len(), info.mask_threshold);
        debug_assert!(w.start >= self.base && w.start + w.len <= self.base + self.slots.len());
        let window: Vec<Option<&TrackedFrame>> =
            self.slots.range(w.start - self.base..w.start - self.base + w.len).map(|s| s.frame.as_ref()).collect();
        // Sizes are checked before anything is packed: a crowd is refused (or cut) without
        // allocating its T x N x K arrays.
        let ids = DenseClip::slot_ids_of(&window, thr, &|_| true);
        if ids.len() > info.n_max && self.too_many == TooManyPersons::Refuse {
            return Err(self.too_many_error(w, &ids));
        }
        check_clip_size(w.len, ids.len(), k).map_err(RuntimeError::Input)?;
        if ids.len() > info.n_max && self.too_many == TooManyPersons::Group {
            let groups = group_nearby(&ids, &person_centres(&window, &ids, thr), info.n_max);
            return Ok(groups.iter().map(|g| DenseClip::pack_slots(&window, k, thr, &|id| g.binary_search(&id).is_ok())).collect());
        }
        let mut clip = DenseClip::pack_slots(&window, k, thr, &|_| true);
        if clip.n > info.n_max && self.too_many == TooManyPersons::KeepMostConfident {
            let mut totals: Vec<(f32, i64)> = clip
                .ids
                .iter()
                .enumerate()
                .map(|(slot, &id)| {
                    let total: f32 = (0..clip.t)
                        .map(|t| clip.confidence[(t * clip.n + slot) * k..(t * clip.n + slot + 1) * k].iter().sum::<f32>())
                        .sum();
                    (total, id)
                })
                .collect();
            totals.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            let keep: std::collections::HashSet<i64> = totals.iter().take(info.n_max).map(|&(_, id)| id).collect();
            clip = DenseClip::pack_slots(&window, k, thr, &|id| keep.contains(&id));
        }
        if clip.n > info.n_max {
            return Err(self.too_many_error(w, &clip.ids));
        }
        Ok(if clip.n == 0 { vec![] } else { vec![clip] })
    }

    /// Adds the output `joints` of the packed persons `clip` of window `w` to the sums of
    /// `w`'s slots, with the window's blend weights.
    fn accumulate(&mut self, w: ClipWindow, clip: &DenseClip, joints: &[f32]) {
        let model = self.model;
        let (k, thr) = (model.info.joints.len(), model.info.mask_threshold);
        for tt in 0..clip.t {
            let ti = w.start + tt;
            let Slot { frame, acc } = &mut self.slots[ti - self.base];
            let Some(f) = frame else { continue };
            let weight = blend_weight(w, ti, self.overlap);
            for p in &f.people {
                if !has_valid_keypoint(&p.keypoints, thr) {
                    continue;
                }
                let Ok(slot) = clip.ids.binary_search(&p.id) else { continue }; // not in this clip (or group)
                let base = (tt * clip.n + slot) * k * 3;
                let e = match acc.iter().position(|e| e.0 == p.id) {
                    Some(i) => &mut acc[i],
                    None => {
                        acc.push((p.id, vec![0.0; k * 3], 0.0));
                        acc.last_mut().expect("just pushed")
                    }
                };
                for (s, v) in e.1.iter_mut().zip(&joints[base..base + k * 3]) {
                    *s += weight * v;
                }
                e.2 += weight;
            }
        }
    }

    fn too_many_error(&self, w: ClipWindow, ids: &[i64]) -> RuntimeError {
        let first = self.first.unwrap_or(0);
        let n_max = self.model.info.n_max;
        let (a, b) = (first + w.start as u64, first + (w.start + w.len - 1) as u64);
        let shown = if ids.len() > 16 { format!("{:?} and {} more", &ids[..16], ids.len() - 16) } else { format!("{ids:?}") };
        RuntimeError::Input(format!("frames {a} to {b} hold {} persons (ids {shown}); the model takes at most {n_max}", ids.len()))
    }
}
