//! Scenes of people who were captured together (the evaluation-only two-person holdout): their
//! relative placement is kept, only the camera is sampled.

use crate::geometry::{add, apply, fit_plane, rotation, scale, sub, Plane, V3};
use crate::scene::{is_valid, Scene};
use crate::{AugmentConfig, PersonRecord, K};
use potr3d_core::camera::{ImageSize, Intrinsics};
use potr3d_core::rng::Rng;

/// Places a group of time-aligned motions (world, Y up, `persons[p][t]`) in front of a sampled
/// camera: one azimuth about the group's centre, the group's mean root at a sampled depth and
/// image column, the floor a sampled height below the camera. No per-person augmentation.
/// `None` when the draw is not valid (the caller draws again).
pub fn compose_group(cfg: &AugmentConfig, persons: &[Vec<[V3; K]>], names: &[String], rng: &mut Rng) -> Option<Scene> {
    persons.first()?;
    let [w, h] = cfg.image_sizes[rng.below(cfg.image_sizes.len())];
    let image = ImageSize { width: w, height: h };
    let f = rng.range(cfg.focal_over_width[0] as f64, cfg.focal_over_width[1] as f64) as f32 * w;
    let cam = Intrinsics { fx: f, fy: f, cx: w / 2.0, cy: h / 2.0 };
    let camera_height = rng.range(cfg.camera_height[0] as f64, cfg.camera_height[1] as f64) as f32;
    let all: Vec<V3> = persons.iter().flat_map(|p| p.iter().map(|f| f[0])).collect();
    let centre = scale(all.iter().fold([0.0; 3], |a, &b| add(a, b)), 1.0 / all.len() as f32);
    let floor = persons.iter().flat_map(|p| p.iter().flat_map(|f| [f[3][1], f[6][1]])).fold(f32::INFINITY, f32::min);
    let ground = [centre[0], floor, centre[2]];
    let yaw = rotation([0.0, 1.0, 0.0], rng.range(0.0, std::f64::consts::TAU) as f32);
    let depth = rng.range(cfg.distance[0] as f64, cfg.distance[1] as f64) as f32;
    let u0 = rng.range(0.4, 0.6) as f32 * w;
    let x0 = depth * (u0 - cam.cx) / cam.fx;
    // Pitch the camera (GPR-like) by a draw from the config's GPR choices, about the camera x axis.
    let phi = cfg.gpr_choices[rng.below(cfg.gpr_choices.len())];
    let tilt = rotation([1.0, 0.0, 0.0], phi);
    let placed: Vec<Vec<[V3; K]>> = persons
        .iter()
        .map(|p| {
            p.iter()
                .map(|f| {
                    f.map(|q| {
                        let local = apply(&yaw, sub(q, ground));
                        let c = [local[0] + x0, camera_height - local[1], depth - local[2]];
                        let pivot = [x0, camera_height, depth];
                        add(pivot, apply(&tilt, sub(c, pivot)))
                    })
                })
                .collect()
        })
        .collect();
    if !placed.iter().all(|p| is_valid(p, &cam, image, [cfg.min_depth, cfg.max_depth])) {
        return None;
    }
    let ankles: Vec<V3> = placed.iter().flat_map(|p| p.iter().flat_map(|f| [f[3], f[6]])).collect();
    let plane = fit_plane(&ankles).unwrap_or(Plane {
        centroid: [x0, camera_height, depth],
        b1: [1.0, 0.0, 0.0],
        b2: [0.0, 0.0, 1.0],
        n: [0.0, -1.0, 0.0],
    });
    let people = names
        .iter()
        .map(|n| PersonRecord {
            source: n.clone(),
            start_frame: 0,
            flipped: false,
            size: 1.0,
            azimuth: 0.0,
            theta: 0.0,
            alpha: 0.0,
            beta: 0.0,
            limb_donor: None,
            trunk_bend: None,
            bone_scales: None,
        })
        .collect();
    Some(Scene { image, intrinsics: cam, persons: placed, people, camera_height, gamma: 0.0, phi, plane })
}
