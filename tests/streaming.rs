//! `potr3d lift` streams: the frame-at-a-time lift (`Model::lift_stream`, which `Model::lift`
//! now runs on) gives bit for bit the output of the whole-file lift as it was written before
//! streaming (kept here as `reference_lift`), on inputs shorter than T_max, exactly T_max,
//! T_max + 1, long with gaps, with persons entering and leaving and with crowds; the CLI's
//! streamed reader and writer give the same file as the whole-file path; and the stream holds
//! a bounded number of frames.

mod common;
use common::{ok, potr3d};

use candle_core::Device;
use potr3d_core::batch::InputBatch;
use potr3d_core::clip::{blend_weight, check_clip_size, has_valid_keypoint, plan_clips, ClipWindow, DenseClip, Timeline};
use potr3d_core::formats::{Frame3d, Person3d, Poses3dFile, Tracks2d, Tracks2dFile};
use potr3d_core::synthetic::{pacing_scene, walking_scene};
use potr3d_model::{Config, Lifter};
use potr3d_runtime::{BoneFitUse, BonePasses, LiftOptions, Model, RuntimeError, TooManyPersons};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A clip run by the reference lift: its window, persons, input and output.
type Run = (ClipWindow, DenseClip, InputBatch, Vec<f32>);

/// The whole-file lift as `runtime/src/lift.rs` had it before streaming (commit 23d0152),
/// unchanged but for returning only the frames.
fn reference_lift(model: &Model, tracks: &Tracks2d, opts: &LiftOptions) -> Result<Vec<Frame3d>, RuntimeError> {
    let info = model.info();
    let (k, t_max, thr) = (info.joints.len(), info.t_max, info.mask_threshold);
    let overlap = opts.overlap.unwrap_or(t_max / 3);
    if overlap >= t_max {
        return Err(RuntimeError::Input(format!("overlap {overlap} must be below the model's T_max {t_max}")));
    }
    let timeline = Timeline::new(&tracks.frames).map_err(RuntimeError::Input)?;
    let windows = plan_clips(timeline.slots.len(), t_max, overlap);
    let mut acc: HashMap<(usize, i64), (Vec<f32>, f32)> = HashMap::new();
    let mut runs: Vec<Run> = Vec::new();
    for &w in &windows {
        let ids = DenseClip::slot_ids(&tracks.frames, &timeline, w, thr, &|_| true);
        if ids.len() > info.n_max && opts.too_many == TooManyPersons::Refuse {
            return Err(too_many_error(&timeline, w, &ids, info.n_max));
        }
        check_clip_size(w.len, ids.len(), k).map_err(RuntimeError::Input)?;
        let mut clip = DenseClip::pack(&tracks.frames, &timeline, w, k, thr);
        if clip.n > info.n_max && opts.too_many == TooManyPersons::KeepMostConfident {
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
            clip = DenseClip::pack_only(&tracks.frames, &timeline, w, k, thr, &|id| keep.contains(&id));
        }
        if clip.n > info.n_max {
            return Err(too_many_error(&timeline, w, &clip.ids, info.n_max));
        }
        if clip.n > 0 {
            let batch = InputBatch::from_clip(&clip, &tracks.camera, tracks.image);
            let joints = model.run(&batch)?.joints_cam;
            runs.push((w, clip, batch, joints));
        }
    }
    // The bone fit, added to the lift after streaming came: each clip's output is fitted on the
    // evidence of the clips up to the first that ends `lookahead` frames past it (all of them
    // where none does).
    if let Some(fit) = &opts.bone_fit.fit_for(&tracks.header()) {
        let lookahead = opts.bone_lookahead.unwrap_or(potr3d_runtime::BONE_LOOKAHEAD);
        let end = |r: &Run| r.0.start + r.0.len;
        let upto: Vec<usize> =
            runs.iter().map(|c| runs.iter().position(|j| end(j) >= end(c) + lookahead).unwrap_or(runs.len() - 1)).collect();
        let mut evidence = potr3d_core::bones::BoneEvidence::default();
        for j in 0..runs.len() {
            let (w, clip, batch, joints) = &runs[j];
            evidence.observe(batch, &clip.ids, w.start, joints, thr, tracks.definitions);
            for c in (0..runs.len()).filter(|&c| upto[c] == j) {
                let (_, clip, batch, joints) = &mut runs[c];
                let Some(plan) = evidence.plan(fit, batch, &clip.ids, joints, thr) else { continue };
                if opts.bone_passes == BonePasses::Two {
                    let mut second = batch.clone();
                    plan.rescale_input(&mut second, thr);
                    let out = model.run(&second)?.joints_cam;
                    // At the first pass's roots.
                    for (pose, first) in out.chunks(k * 3).zip(joints.chunks_mut(k * 3)) {
                        let root = [first[0], first[1], first[2]];
                        for (i, v) in first.iter_mut().enumerate() {
                            *v = pose[i] + (root[i % 3] - pose[i % 3]);
                        }
                    }
                }
                plan.redraw_output(batch, joints, thr);
            }
        }
    }
    for (w, clip, _, joints) in &runs {
        for tt in 0..clip.t {
            let ti = w.start + tt;
            let Some(fi) = timeline.slots[ti] else { continue };
            let weight = blend_weight(*w, ti, overlap);
            for p in &tracks.frames[fi].people {
                if !has_valid_keypoint(&p.keypoints, thr) {
                    continue;
                }
                let Ok(slot) = clip.ids.binary_search(&p.id) else { continue };
                let base = (tt * clip.n + slot) * k * 3;
                let e = acc.entry((ti, p.id)).or_insert_with(|| (vec![0.0; k * 3], 0.0));
                for (s, v) in e.0.iter_mut().zip(&joints[base..base + k * 3]) {
                    *s += weight * v;
                }
                e.1 += weight;
            }
        }
    }
    Ok(tracks
        .frames
        .iter()
        .map(|f| {
            let ti = (f.frame - timeline.first) as usize;
            let people = f
                .people
                .iter()
                .filter(|p| has_valid_keypoint(&p.keypoints, thr))
                .filter_map(|p| {
                    let (sum, wsum) = acc.get(&(ti, p.id))?;
                    Some(Person3d { id: p.id, joints: sum.chunks(3).map(|c| [c[0] / wsum, c[1] / wsum, c[2] / wsum]).collect() })
                })
                .collect();
            Frame3d { frame: f.frame, people }
        })
        .collect())
}

fn too_many_error(timeline: &Timeline, w: ClipWindow, ids: &[i64], n_max: usize) -> RuntimeError {
    let (a, b) = (timeline.first + w.start as u64, timeline.first + (w.start + w.len - 1) as u64);
    let shown = if ids.len() > 16 { format!("{:?} and {} more", &ids[..16], ids.len() - 16) } else { format!("{ids:?}") };
    RuntimeError::Input(format!("frames {a} to {b} hold {} persons (ids {shown}); the model takes at most {n_max}", ids.len()))
}

/// Random-weights models exported once: a small one (T_max 9, N_max 3) and the default config
/// (T_max 27, N_max 3).
fn models() -> &'static (PathBuf, PathBuf) {
    static M: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    M.get_or_init(|| {
        let dir = common::scratch("streaming-models");
        let small = Config { name: "small".into(), dim: 16, heads: 2, layers: 1, t_max: 9, n_max: 3, mlp_ratio: 2.0, ..Config::default() };
        let paths = (dir.join("small.onnx"), dir.join("default.onnx"));
        for (cfg, path) in [(small, &paths.0), (Config::default(), &paths.1)] {
            let lifter = Lifter::random(&cfg, 1, &Device::Cpu).unwrap();
            potr3d_export::export_to_file(&lifter, path, &Default::default()).unwrap();
        }
        paths
    })
}

fn small() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| Model::load(&models().0).unwrap())
}

fn default_model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| Model::load(&models().1).unwrap())
}

fn tracks(file: &Tracks2dFile) -> Tracks2d {
    Tracks2d::validate(file.clone(), "synthetic", 0.3).unwrap()
}

/// Bit for bit: frame numbers, ids and every joint coordinate's f32 bits.
fn assert_bits_equal(a: &[Frame3d], b: &[Frame3d], case: &str) {
    assert_eq!(a.len(), b.len(), "{case}: frame counts");
    for (fa, fb) in a.iter().zip(b) {
        assert_eq!(fa.frame, fb.frame, "{case}");
        assert_eq!(fa.people.len(), fb.people.len(), "{case}: frame {}", fa.frame);
        for (pa, pb) in fa.people.iter().zip(&fb.people) {
            assert_eq!(pa.id, pb.id, "{case}: frame {}", fa.frame);
            let bits = |p: &Person3d| p.joints.iter().flatten().map(|v| v.to_bits()).collect::<Vec<u32>>();
            assert_eq!(bits(pa), bits(pb), "{case}: frame {} id {}", fa.frame, pa.id);
        }
    }
}

/// Pushes `tracks` through a `LiftStream` one frame at a time, checking that it holds at most
/// T_max + stride + 1 slots (and the bone fit's look-ahead) and hands frames out as it goes.
fn streamed(model: &Model, tracks: &Tracks2d, opts: &LiftOptions) -> Result<Vec<Frame3d>, RuntimeError> {
    let t_max = model.info().t_max;
    let stride = t_max - opts.overlap.unwrap_or(t_max / 3).min(t_max - 1);
    let lookahead = if opts.bone_fit.fit_for(&tracks.header()).is_some() {
        opts.bone_lookahead.unwrap_or(potr3d_runtime::BONE_LOOKAHEAD) + stride
    } else {
        0
    };
    let mut s = model.lift_stream(&tracks.header(), opts)?;
    let mut out = Vec::new();
    for f in &tracks.frames {
        out.extend(s.push(f.clone())?);
        assert!(s.buffered_slots() <= t_max + stride + 1 + lookahead, "{} slots buffered", s.buffered_slots());
    }
    if tracks.frames.len() > 2 * (t_max + stride) + lookahead {
        assert!(!out.is_empty(), "a long input gave nothing before its end");
    }
    out.extend(s.finish()?);
    Ok(out)
}

/// The three lifts of `file` with `opts` agree bit for bit, or fail with the same error.
fn check(model: &Model, file: &Tracks2dFile, opts: &LiftOptions, case: &str) -> Option<Vec<Frame3d>> {
    let t = tracks(file);
    let reference = reference_lift(model, &t, opts);
    let batch = model.lift(&t, opts, &mut |_, _| {}).map(|p| p.frames);
    let stream = streamed(model, &t, opts);
    match (reference, batch, stream) {
        (Ok(r), Ok(b), Ok(s)) => {
            assert_bits_equal(&r, &b, case);
            assert_bits_equal(&r, &s, case);
            let people: usize = r.iter().map(|f| f.people.len()).sum();
            eprintln!("{case}: {} frames, {people} person-frames, identical", r.len());
            Some(r)
        }
        (Err(r), Err(b), Err(s)) => {
            assert_eq!(r.to_string(), b.to_string(), "{case}");
            assert_eq!(r.to_string(), s.to_string(), "{case}");
            eprintln!("{case}: the same error: {r}");
            None
        }
        (r, b, s) => panic!("{case}: reference {:?}, batch {:?}, stream {:?}", r.map(|f| f.len()), b.map(|f| f.len()), s.map(|f| f.len())),
    }
}

fn opts(overlap: Option<usize>, too_many: TooManyPersons) -> LiftOptions {
    LiftOptions { overlap, too_many, ..Default::default() }
}

#[test]
fn short_exact_and_one_over_t_max() {
    let m = small();
    for frames in [1, 5, 8, 9, 10, 11, 15, 16, 17] {
        let (file, _) = pacing_scene(frames, 2, 1.5, frames as u64);
        check(m, &file, &LiftOptions::default(), &format!("{frames} frames, T_max 9"));
    }
    let d = default_model();
    for frames in [26, 27, 28] {
        let (file, _) = pacing_scene(frames, 3, 1.5, 7);
        check(d, &file, &LiftOptions::default(), &format!("{frames} frames, T_max 27"));
    }
}

#[test]
fn long_with_gaps_and_persons_entering_and_leaving() {
    let m = small();
    // Walkers leave the view (their keypoints drop to score 0), frames are missing here and
    // there and for a stretch longer than a clip, and person 3 arrives late.
    let (mut file, _) = walking_scene(160, 3, 1.5, 2);
    file.frames.retain(|f| f.frame % 13 != 5 && !(60..85).contains(&f.frame));
    for f in &mut file.frames {
        if f.frame < 40 {
            f.people.retain(|p| p.id != 3);
        }
        if (100..120).contains(&f.frame) {
            f.people.retain(|p| p.id != 1);
        }
        if (130..135).contains(&f.frame) {
            for p in f.people.iter_mut().filter(|p| p.id == 2) {
                p.keypoints.iter_mut().for_each(|k| k[2] = 0.1); // present, but nothing valid
            }
        }
    }
    // Frame numbers start late.
    for f in &mut file.frames {
        f.frame += 1000;
    }
    for overlap in [None, Some(0), Some(1), Some(4), Some(8)] {
        check(m, &file, &opts(overlap, TooManyPersons::Refuse), &format!("gaps, overlap {overlap:?}"));
    }
    let (long, _) = pacing_scene(200, 3, 1.5, 3);
    check(default_model(), &long, &LiftOptions::default(), "200 frames, T_max 27");
    // The bone fit runs on each clip before the seams are blended, streamed or not; it must
    // change the output (its control: the default, which leaves body15 input unfitted).
    let fitted = check(default_model(), &long, &LiftOptions { bone_fit: BoneFitUse::Always, ..Default::default() }, "bone fit");
    let plain = check(default_model(), &long, &LiftOptions::default(), "no bone fit");
    assert_ne!(fitted, plain, "the bone fit changed nothing");
    // Its look-ahead, streamed too: the default (150 frames), none, and one of a few clips,
    // each different from the others (the controls: the look-ahead reaches the fit).
    let la = |l: usize| LiftOptions { bone_fit: BoneFitUse::Always, bone_lookahead: Some(l), ..Default::default() };
    let none = check(default_model(), &long, &la(0), "bone fit, no look-ahead");
    let some = check(default_model(), &long, &la(40), "bone fit, look-ahead 40");
    assert_ne!(fitted, none, "the default look-ahead changed nothing");
    assert_ne!(some, none, "a look-ahead of 40 frames changed nothing");
    assert_ne!(some, fitted, "a look-ahead of 40 frames fits as 150 does");
    // The default's second pass against one pass, streamed too.
    let one = LiftOptions { bone_fit: BoneFitUse::Always, bone_passes: BonePasses::One, ..Default::default() };
    assert_ne!(check(default_model(), &long, &one, "bone fit, one pass"), fitted, "the second pass changed nothing");
}

#[test]
fn crowds_keep_the_most_confident_or_are_refused_alike() {
    let m = small();
    // Five persons for a model that takes three; their confidences differ from clip to clip.
    let (mut file, _) = pacing_scene(60, 5, 1.5, 4);
    for f in &mut file.frames {
        for p in &mut f.people {
            let s = 0.4 + 0.1 * (((f.frame / 9) as i64 + p.id) % 5) as f32;
            p.keypoints.iter_mut().for_each(|k| k[2] = k[2].min(s));
        }
        if f.frame >= 45 {
            f.people.retain(|p| p.id <= 2);
        }
    }
    let kept = check(m, &file, &opts(None, TooManyPersons::KeepMostConfident), "crowd, keep most confident").unwrap();
    assert!(kept.iter().any(|f| f.people.len() == 3));
    assert!(check(m, &file, &opts(None, TooManyPersons::Refuse), "crowd, refuse").is_none());
    // The crowd only arrives late: the stream has handed out frames before it refuses.
    for f in &mut file.frames {
        if f.frame < 30 {
            f.people.retain(|p| p.id <= 2);
        }
    }
    let t = tracks(&file);
    let e = model_error(m, &t);
    assert!(e.contains("hold 5 persons (ids [1, 2, 3, 4, 5]); the model takes at most 3"), "{e}");
    check(m, &file, &opts(None, TooManyPersons::Refuse), "late crowd, refuse");
    check(m, &file, &opts(Some(9), TooManyPersons::Refuse), "overlap T_max");
}

/// The error of lifting `t` with crowds refused (the default lifts them in groups).
fn model_error(m: &Model, t: &Tracks2d) -> String {
    m.lift(t, &LiftOptions { too_many: TooManyPersons::Refuse, ..Default::default() }, &mut |_, _| {}).unwrap_err().to_string()
}

#[test]
fn a_different_overlap_gives_different_output() {
    // Negative control: the comparison above can see a difference in the blending.
    let m = small();
    let (file, _) = pacing_scene(40, 2, 1.5, 5);
    let t = tracks(&file);
    let reference = reference_lift(m, &t, &opts(Some(3), TooManyPersons::Refuse)).unwrap();
    let other = streamed(m, &t, &opts(Some(2), TooManyPersons::Refuse)).unwrap();
    let diff = |a: &Frame3d, b: &Frame3d| {
        a.people
            .iter()
            .zip(&b.people)
            .flat_map(|(p, q)| p.joints.iter().flatten().zip(q.joints.iter().flatten()))
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max)
    };
    let diffs: Vec<f32> = reference.iter().zip(&other).map(|(a, b)| diff(a, b)).collect();
    eprintln!("largest joint difference per frame, overlap 3 vs 2 (m): {diffs:?}");
    // Frames that only the first clip covers agree but for rounding (their weights differ, the
    // weighted mean does not); the blended seams differ.
    assert!(diffs[..5].iter().all(|&d| d < 1e-5), "{diffs:?}");
    assert!(diffs.iter().any(|&d| d > 1e-3), "overlap 2 and 3 gave the same output");
}

#[test]
fn progress_reports_every_clip() {
    let m = small();
    let (file, _) = pacing_scene(50, 2, 1.5, 6);
    let t = tracks(&file);
    let mut calls = Vec::new();
    m.lift(&t, &LiftOptions::default(), &mut |done, total| calls.push((done, total))).unwrap();
    let n = plan_clips(50, 9, 3).len();
    assert_eq!(calls, (1..=n).map(|d| (d, n)).collect::<Vec<_>>());
}

#[test]
fn unordered_frames_are_refused_by_the_stream_as_by_the_timeline() {
    let m = small();
    let (file, _) = pacing_scene(20, 2, 1.5, 6);
    let mut t = tracks(&file);
    t.frames.swap(10, 12);
    let whole = model_error(m, &t);
    assert!(whole.contains("frame 11 is out of order or repeated"), "{whole}");
    let e = streamed(m, &t, &LiftOptions::default()).unwrap_err().to_string();
    assert_eq!(e, whole);
}

// ---------------------------------------------------------------------------------------------
// The CLI: streamed reader and writer.

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.contains(".tmp-"))
        .collect()
}

#[test]
fn the_cli_streams_the_same_file_the_whole_file_path_writes() {
    let dir = common::scratch("streaming-cli");
    let model_path = &models().0;
    let m = small();
    let (mut file, _) = walking_scene(120, 3, 1.5, 8);
    file.frames.retain(|f| f.frame % 11 != 4 && !(50..62).contains(&f.frame));
    let input = dir.join("walk.json");
    std::fs::write(&input, serde_json::to_vec(&file).unwrap()).unwrap();
    let t = tracks(&file);
    for (overlap, flags) in [(None, vec![]), (Some(5), vec!["--overlap", "5"])] {
        let (out, tracks_out) = (dir.join("poses.json"), dir.join("tracks.json"));
        let mut args = vec!["lift", s(&input), "--model", s(model_path), "--out", s(&out), "--tracks-out", s(&tracks_out)];
        args.extend(flags);
        let text = ok(&potr3d(&args));
        assert!(!text.contains("reading the whole file"), "{text}");
        let batch = m.lift(&t, &opts(overlap, TooManyPersons::Refuse), &mut |_, _| {}).unwrap();
        let streamed = Poses3dFile::read(&out).unwrap();
        assert_eq!(streamed, batch);
        assert_bits_equal(&streamed.frames, &reference_lift(m, &t, &opts(overlap, TooManyPersons::Refuse)).unwrap(), "cli");
        // Byte for byte what serialising the whole result writes.
        assert_eq!(std::fs::read(&out).unwrap(), serde_json::to_vec(&batch).unwrap());
        assert_eq!(std::fs::read(&tracks_out).unwrap(), serde_json::to_vec(&t.to_file()).unwrap());
    }
    // --focal and a file without a camera.
    let mut nocam = file.clone();
    nocam.camera = None;
    let nocam_path = dir.join("nocam.json");
    std::fs::write(&nocam_path, serde_json::to_vec(&nocam).unwrap()).unwrap();
    for focal in [None, Some("1200")] {
        let out = dir.join("nocam.poses.json");
        let mut args = vec!["lift", s(&nocam_path), "--model", s(model_path), "--out", s(&out)];
        let mut t = tracks(&nocam);
        if let Some(f) = focal {
            args.extend(["--focal", f]);
            t.camera.fx = 1200.0;
            t.camera.fy = 1200.0;
            t.camera_defaulted = false;
        }
        let text = ok(&potr3d(&args));
        assert_eq!(text.contains("note: the input has no camera"), focal.is_none(), "{text}");
        assert_eq!(
            std::fs::read(&out).unwrap(),
            serde_json::to_vec(&m.lift(&t, &LiftOptions::default(), &mut |_, _| {}).unwrap()).unwrap()
        );
    }
    // Header fields after "frames" (legal JSON): read whole instead, the same result.
    let v = serde_json::to_value(&file).unwrap();
    let reordered = format!(
        "{{\"frames\":{},\"layout\":{},\"fps\":{},\"camera\":{},\"image\":{},\"format\":{}}}",
        v["frames"], v["layout"], v["fps"], v["camera"], v["image"], v["format"]
    );
    let reordered_path = dir.join("reordered.json");
    std::fs::write(&reordered_path, reordered).unwrap();
    let out = dir.join("reordered.poses.json");
    let text = ok(&potr3d(&["lift", s(&reordered_path), "--model", s(model_path), "--out", s(&out)]));
    assert!(text.contains("\"frames\" comes before \"format\"; reading the whole file"), "{text}");
    assert_eq!(std::fs::read(&out).unwrap(), serde_json::to_vec(&m.lift(&t, &LiftOptions::default(), &mut |_, _| {}).unwrap()).unwrap());
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_cli_reports_errors_in_the_whole_file_order() {
    let dir = common::scratch("streaming-cli-errors");
    let model_path = &models().0;
    let out = dir.join("poses.json");
    let tracks_out = dir.join("tracks.json");
    std::fs::write(&out, b"previous result").unwrap();
    // A crowd in the first clip and a bad score in the last frame: the input is refused (the
    // whole-file path validates everything before lifting), not the crowd.
    let (file, _) = pacing_scene(80, 4, 1.5, 9);
    let mut v = serde_json::to_value(&file).unwrap();
    v["frames"][79]["people"][0]["keypoints"][2][2] = 1.5.into();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, serde_json::to_vec(&v).unwrap()).unwrap();
    let o = potr3d(&["lift", s(&bad), "--model", s(model_path), "--out", s(&out), "--tracks-out", s(&tracks_out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("bad.json: frames[79] (frame 79) people[0] (id 1) keypoints[2]: score must be in [0, 1], found 1.5"), "{err}");
    assert!(!tracks_out.exists());
    // The crowd alone, refused when asked to be: the lift's error, and --tracks-out is written
    // as before streaming.
    let crowd = dir.join("crowd.json");
    std::fs::write(&crowd, serde_json::to_vec(&file).unwrap()).unwrap();
    let o =
        potr3d(&["lift", s(&crowd), "--model", s(model_path), "--out", s(&out), "--tracks-out", s(&tracks_out), "--too-many", "refuse"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("crowd.json: frames 0 to 8 hold 4 persons (ids [1, 2, 3, 4]); the model takes at most 3"), "{err}");
    assert_eq!(std::fs::read(&tracks_out).unwrap(), serde_json::to_vec(&tracks(&file).to_file()).unwrap());
    // A file cut short after many good frames: the JSON error, with its line and column.
    let text = serde_json::to_string(&pacing_scene(80, 2, 1.5, 9).0).unwrap();
    let cut = dir.join("cut.json");
    std::fs::write(&cut, &text[..text.len() - 100]).unwrap();
    let o = potr3d(&["lift", s(&cut), "--model", s(model_path), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cut.json: line 1 column") && err.contains("EOF"), "{err}");
    // A missing output folder: the lift runs, the write fails naming the path.
    let nowhere = dir.join("no-such-folder").join("poses.json");
    let o = potr3d(&["lift", s(&crowd), "--model", s(model_path), "--out", s(&nowhere), "--too-many", "keep-most-confident"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no-such-folder/poses.json: cannot write"), "{err}");
    assert_eq!(std::fs::read(&out).unwrap(), b"previous result");
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
    std::fs::remove_dir_all(&dir).ok();
}
