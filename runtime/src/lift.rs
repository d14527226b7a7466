//! Tracked 2D keypoints to metric 3D poses: clips of at most T_max frames, overlapping and
//! cross-faded at the seams, each run through the model.

use crate::{Model, RuntimeError};
use potr3d_core::batch::InputBatch;
use potr3d_core::clip::{blend_weight, check_clip_size, has_valid_keypoint, plan_clips, DenseClip, Timeline};
use potr3d_core::formats::{CameraRecord, Frame3d, ModelRecord, Person3d, Poses3dFile, Tracks2d, POSES3D_AXES, POSES3D_FORMAT, POSES3D_UNITS};
use std::collections::HashMap;

#[derive(Debug, Clone, Default)]
pub struct LiftOptions {
    /// Frames shared by consecutive clips; default T_max / 3.
    pub overlap: Option<usize>,
    /// What to do with a clip that holds more persons than the model's N_max.
    pub too_many: TooManyPersons,
}

/// The rule for clips with more persons than the model takes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum TooManyPersons {
    /// Refuse the input, naming the frames and ids (the default for already-tracked input).
    #[default]
    Refuse,
    /// Keep the N_max persons with the largest sum of keypoint confidences in the clip (ties:
    /// the smaller id); the others get no output in that clip.
    KeepMostConfident,
}

impl Model {
    /// Lifts a whole tracks file. `progress(done, total)` is called after each clip.
    pub fn lift(&self, tracks: &Tracks2d, opts: &LiftOptions, progress: &mut dyn FnMut(usize, usize)) -> Result<Poses3dFile, RuntimeError> {
        let info = &self.info;
        let (k, t_max, thr) = (info.joints.len(), info.t_max, info.mask_threshold);
        let overlap = opts.overlap.unwrap_or(t_max / 3);
        if overlap >= t_max {
            return Err(RuntimeError::Input(format!("overlap {overlap} must be below the model's T_max {t_max}")));
        }
        let timeline = Timeline::new(&tracks.frames).map_err(RuntimeError::Input)?;
        let windows = plan_clips(timeline.slots.len(), t_max, overlap);
        // (timeline index, person id) -> (weighted sum of joints, total weight)
        let mut acc: HashMap<(usize, i64), (Vec<f32>, f32)> = HashMap::new();
        for (wi, &w) in windows.iter().enumerate() {
            // Sizes are checked before anything is packed: a crowd is refused (or cut) without
            // allocating its T x N x K arrays.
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
                        let total: f32 = (0..clip.t).map(|t| clip.confidence[(t * clip.n + slot) * k..(t * clip.n + slot + 1) * k].iter().sum::<f32>()).sum();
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
                let (joints, _) = self.run(&batch)?;
                for tt in 0..clip.t {
                    let ti = w.start + tt;
                    let Some(fi) = timeline.slots[ti] else { continue };
                    let weight = blend_weight(w, ti, overlap);
                    for p in &tracks.frames[fi].people {
                        if !has_valid_keypoint(&p.keypoints, thr) {
                            continue;
                        }
                        let Ok(slot) = clip.ids.binary_search(&p.id) else { continue }; // not kept in this clip
                        let base = (tt * clip.n + slot) * k * 3;
                        let e = acc.entry((ti, p.id)).or_insert_with(|| (vec![0.0; k * 3], 0.0));
                        for (s, v) in e.0.iter_mut().zip(&joints[base..base + k * 3]) {
                            *s += weight * v;
                        }
                        e.1 += weight;
                    }
                }
            }
            progress(wi + 1, windows.len());
        }
        let frames = tracks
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
            .collect();
        let c = tracks.camera;
        Ok(Poses3dFile {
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
                width: tracks.image.width,
                height: tracks.image.height,
                source: if tracks.camera_defaulted {
                    format!("assumed: no camera in the input, focal {} px and the image centre", potr3d_core::camera::DEFAULT_FOCAL_PX)
                } else {
                    "input".into()
                },
            },
            fps: tracks.fps,
            model: ModelRecord { name: info.name.clone(), sha256: info.sha256.clone() },
            frames,
        })
    }
}

fn too_many_error(timeline: &Timeline, w: potr3d_core::clip::ClipWindow, ids: &[i64], n_max: usize) -> RuntimeError {
    let (a, b) = (timeline.first + w.start as u64, timeline.first + (w.start + w.len - 1) as u64);
    let shown = if ids.len() > 16 { format!("{:?} and {} more", &ids[..16], ids.len() - 16) } else { format!("{ids:?}") };
    RuntimeError::Input(format!("frames {a} to {b} hold {} persons (ids {shown}); the model takes at most {n_max}", ids.len()))
}
