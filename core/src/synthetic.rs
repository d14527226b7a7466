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
    let image = ImageSize { width: 1280.0, height: 720.0 };
    let camera = Intrinsics { fx: 1000.0, fy: 1000.0, cx: 640.0, cy: 360.0 };
    let mut rng = Rng::new(seed);
    let walkers: Vec<([f32; 3], f32, f32)> = (0..people)
        .map(|i| {
            let z = 4.0 + 1.5 * i as f32;
            let dir = if i % 2 == 0 { 1.0 } else { -1.0 };
            ([-1.5 * dir, 0.05, z], 1.1 * dir, rng.range(0.0, 6.28) as f32)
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
                    let pose = walker_pose(t, start, speed, phase);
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
    let file = Tracks2dFile { format: TRACKS2D_FORMAT.into(), image, camera: Some(camera), fps: Some(30.0), layout: Layout::Body15, frames: out_frames };
    (file, truth)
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
}
