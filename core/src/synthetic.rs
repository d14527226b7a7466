//! A procedural scene for examples and tests: people walking across a fixed pinhole camera,
//! each a body15 skeleton with fixed bone lengths whose hips, knees and shoulders swing with
//! the gait. It is not motion capture; it gives a known 3D truth and plausible 2D tracks.

use crate::camera::{ImageSize, Intrinsics};
use crate::formats::{Frame2d, Person2d, Tracks2dFile, TRACKS2D_FORMAT};
use crate::rng::Rng;
use crate::skeleton::Layout;

/// One walker's joints at time `t` seconds, in camera space (metres), walking along x at
/// `speed` m/s starting at `start` (the pelvis), facing the direction of travel.
pub fn walker_pose(t: f32, start: [f32; 3], speed: f32, phase: f32) -> [[f32; 3]; 15] {
    let w = std::f32::consts::TAU * 0.9; // about 0.9 strides per second
    let s = (w * t + phase).sin();
    let bob = 0.02 * (2.0 * (w * t + phase)).cos();
    let pelvis = [start[0] + speed * t, start[1] + bob, start[2]];
    let add = |a: [f32; 3], b: [f32; 3]| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
    // Leg: thigh 0.45 m, shin 0.43 m, swinging in the x-y plane (y down).
    let leg = |hip: [f32; 3], swing: f32| {
        let knee = add(hip, [0.45 * swing.sin(), 0.45 * swing.cos(), 0.0]);
        let bend = swing - 0.3 * (swing.max(0.0));
        let ankle = add(knee, [0.43 * bend.sin(), 0.43 * bend.cos(), 0.0]);
        (knee, ankle)
    };
    let r_hip = add(pelvis, [0.0, 0.0, 0.1]);
    let l_hip = add(pelvis, [0.0, 0.0, -0.1]);
    let (r_knee, r_ankle) = leg(r_hip, 0.45 * s);
    let (l_knee, l_ankle) = leg(l_hip, -0.45 * s);
    let thorax = add(pelvis, [0.0, -0.5, 0.0]);
    let head = add(thorax, [0.02, -0.2, 0.0]);
    let arm = |sh: [f32; 3], swing: f32| {
        let el = add(sh, [0.28 * swing.sin(), 0.28 * swing.cos(), 0.0]);
        let wr = add(el, [0.25 * (swing + 0.3).sin(), 0.25 * (swing + 0.3).cos(), 0.0]);
        (el, wr)
    };
    let r_sh = add(thorax, [0.0, 0.03, 0.18]);
    let l_sh = add(thorax, [0.0, 0.03, -0.18]);
    let (r_el, r_wr) = arm(r_sh, -0.35 * s);
    let (l_el, l_wr) = arm(l_sh, 0.35 * s);
    [pelvis, r_hip, r_knee, r_ankle, l_hip, l_knee, l_ankle, thorax, head, l_sh, l_el, l_wr, r_sh, r_el, r_wr]
}

/// `people` walkers at different depths crossing a 1280 x 720 view for `frames` frames at
/// 30 fps. Keypoints get pixel noise of `noise_px` and detector-like scores in [0.5, 1.0];
/// joints outside the image are given score 0.
pub fn walking_scene(frames: usize, people: usize, noise_px: f32, seed: u64) -> (Tracks2dFile, Vec<Vec<[[f32; 3]; 15]>>) {
    scene(frames, people, noise_px, seed, false)
}

/// Like [`walking_scene`], but every walker stays in view for any number of frames: they walk
/// on the spot while drifting from side to side (for benchmarks of long videos, where people
/// who left the view would make frames free).
pub fn pacing_scene(frames: usize, people: usize, noise_px: f32, seed: u64) -> (Tracks2dFile, Vec<Vec<[[f32; 3]; 15]>>) {
    scene(frames, people, noise_px, seed, true)
}

fn scene(frames: usize, people: usize, noise_px: f32, seed: u64, pacing: bool) -> (Tracks2dFile, Vec<Vec<[[f32; 3]; 15]>>) {
    let image = ImageSize { width: 1280.0, height: 720.0 };
    let camera = Intrinsics { fx: 1000.0, fy: 1000.0, cx: 640.0, cy: 360.0 };
    let mut rng = Rng::new(seed);
    let walkers: Vec<([f32; 3], f32, f32)> = (0..people)
        .map(|i| {
            let z = 4.0 + 1.5 * i as f32;
            let dir = if i % 2 == 0 { 1.0 } else { -1.0 };
            // 6.28, not TAU: the committed procedural samples were drawn with it.
            #[allow(clippy::approx_constant)]
            let phase = rng.range(0.0, 6.28) as f32;
            ([-1.5 * dir, 0.05, z], 1.1 * dir, phase)
        })
        .collect();
    let mut truth = vec![Vec::with_capacity(frames); people];
    let out_frames = (0..frames)
        .map(|f| {
            let t = f as f32 / 30.0;
            let people = walkers
                .iter()
                .enumerate()
                .map(|(i, &(start, speed, phase))| {
                    let pose = if pacing {
                        let lane = [1.2 * (i as f32 - 1.0), start[1], start[2]];
                        let sway = 0.8 * (std::f32::consts::TAU * t / 10.0 + i as f32).sin();
                        walker_pose(t, lane, 0.0, phase).map(|p| [p[0] + sway, p[1], p[2]])
                    } else {
                        walker_pose(t, start, speed, phase)
                    };
                    truth[i].push(pose);
                    let keypoints = pose
                        .iter()
                        .map(|&p| match camera.project(p) {
                            Some([u, v]) if u >= 0.0 && v >= 0.0 && u < image.width && v < image.height => {
                                let nu = u + noise_px * rng.normal() as f32;
                                let nv = v + noise_px * rng.normal() as f32;
                                [nu, nv, rng.range(0.5, 1.0) as f32]
                            }
                            _ => [0.0, 0.0, 0.0],
                        })
                        .collect();
                    Person2d { id: i as i64 + 1, keypoints }
                })
                .collect();
            Frame2d { frame: f as u64, people }
        })
        .collect();
    let file = Tracks2dFile {
        format: TRACKS2D_FORMAT.into(),
        image,
        camera: Some(camera),
        fps: Some(30.0),
        layout: Layout::Body15,
        frames: out_frames,
    };
    (file, truth)
}

/// The scene's 2D tracks written as COCO keypoint results without identities, as a 2D pose
/// estimator would: COCO-17 keypoints (face points placed around the head), a box from the
/// keypoints, detections of a frame in shuffled order. Invisible people are left out.
pub fn scene_as_coco(file: &Tracks2dFile, seed: u64) -> serde_json::Value {
    let mut rng = Rng::new(seed);
    let mut out = vec![];
    for f in &file.frames {
        let mut dets = vec![];
        for p in &f.people {
            let k = &p.keypoints;
            let (head, thorax) = (k[8], k[7]);
            let scale = ((head[0] - thorax[0]).powi(2) + (head[1] - thorax[1]).powi(2)).sqrt().max(1.0);
            let face = |dx: f32, dy: f32| [head[0] + dx * scale, head[1] + dy * scale, head[2]];
            // COCO order: nose, eyes, ears, then shoulders, elbows, wrists, hips, knees, ankles
            // (left before right).
            let coco: Vec<[f32; 3]> = vec![
                face(0.0, 0.1),
                face(0.15, -0.05),
                face(-0.15, -0.05),
                face(0.3, 0.0),
                face(-0.3, 0.0),
                k[9],
                k[12],
                k[10],
                k[13],
                k[11],
                k[14],
                k[4],
                k[1],
                k[5],
                k[2],
                k[6],
                k[3],
            ];
            let visible: Vec<&[f32; 3]> = coco.iter().filter(|q| q[2] > 0.0).collect();
            if visible.is_empty() {
                continue;
            }
            let (x0, x1) = visible.iter().fold((f32::MAX, f32::MIN), |a, q| (a.0.min(q[0]), a.1.max(q[0])));
            let (y0, y1) = visible.iter().fold((f32::MAX, f32::MIN), |a, q| (a.0.min(q[1]), a.1.max(q[1])));
            let score = visible.iter().map(|q| q[2]).sum::<f32>() / 17.0;
            let flat: Vec<f32> = coco.iter().flat_map(|q| if q[2] > 0.0 { *q } else { [0.0, 0.0, 0.0] }).collect();
            dets.push(serde_json::json!({
                "image_id": f.frame, "category_id": 1, "keypoints": flat, "score": score,
                "bbox": [x0, y0, x1 - x0, y1 - y0],
            }));
        }
        // Detectors list people in no particular order.
        for i in (1..dets.len()).rev() {
            dets.swap(i, rng.below(i + 1));
        }
        out.extend(dets);
    }
    serde_json::Value::Array(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bones_keep_their_lengths() {
        let len = |a: [f32; 3], b: [f32; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        for i in 0..30 {
            let p = walker_pose(i as f32 * 0.1, [0.0, 0.0, 5.0], 1.0, 0.3);
            assert!((len(p[1], p[2]) - 0.45).abs() < 1e-4);
            assert!((len(p[2], p[3]) - 0.43).abs() < 1e-4);
            assert!((len(p[9], p[10]) - 0.28).abs() < 1e-4);
        }
    }

    #[test]
    fn scene_projects_its_truth() {
        let (file, truth) = walking_scene(10, 2, 0.0, 1);
        let cam = file.camera.unwrap();
        for (f, frame) in file.frames.iter().enumerate() {
            for (i, p) in frame.people.iter().enumerate() {
                for (j, k) in p.keypoints.iter().enumerate() {
                    if k[2] > 0.0 {
                        let uv = cam.project(truth[i][f][j]).unwrap();
                        assert!((uv[0] - k[0]).abs() < 1e-3 && (uv[1] - k[1]).abs() < 1e-3);
                    }
                }
            }
        }
    }

    #[test]
    fn pacing_walkers_stay_in_view_where_walkers_leave_it() {
        let visible =
            |f: &Tracks2dFile| f.frames.iter().flat_map(|fr| &fr.people).filter(|p| p.keypoints.iter().all(|k| k[2] > 0.0)).count();
        let (pacing, _) = pacing_scene(3000, 3, 1.5, 1);
        assert_eq!(visible(&pacing), 3000 * 3);
        let (walking, _) = walking_scene(3000, 3, 1.5, 1);
        assert!(visible(&walking) < 3000, "{}", visible(&walking));
    }
}
