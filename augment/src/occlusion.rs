//! From a camera-space scene to what a 2D detector would report: projection, the sphere
//! occlusion model, occlusion noise and drops, jitter, the image border and confidences.

use crate::{AugmentConfig, Clip, OcclusionRule, Scene, Visibility, K};
use potr3d_core::rng::Rng;

/// Classifies every joint of one frame with the sphere model. Each joint is a ball of radius
/// `radius`; two projected balls overlap when their centres are closer than the larger projected
/// radius, and then the farther joint is occluded. Occlusion by another person wins over
/// self-occlusion. `joints[p][k]` in camera space; all depths positive.
pub fn classify(joints: &[[[f32; 3]; K]], fx: f32, fy: f32, cx: f32, cy: f32, radius: f32) -> Vec<[Visibility; K]> {
    let n = joints.len();
    let proj: Vec<[([f32; 2], f32, f32); K]> =
        joints.iter().map(|p| p.map(|q| ([fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy], fx * radius / q[2], q[2]))).collect();
    let mut vis = vec![[Visibility::Visible; K]; n];
    for a in 0..n {
        for i in 0..K {
            let (ua, ra, za) = proj[a][i];
            for b in 0..n {
                for j in 0..K {
                    if a == b && i == j {
                        continue;
                    }
                    let (ub, rb, zb) = proj[b][j];
                    // Joint (a, i) is hidden by (b, j) when (b, j) is nearer and the balls overlap.
                    if zb < za {
                        let d = ((ua[0] - ub[0]).powi(2) + (ua[1] - ub[1]).powi(2)).sqrt();
                        if d < ra.max(rb) {
                            let class = if a == b { Visibility::SelfOccluded } else { Visibility::OccludedByOther };
                            if class == Visibility::OccludedByOther || vis[a][i] == Visibility::Visible {
                                vis[a][i] = class;
                            }
                        }
                    }
                }
            }
        }
    }
    vis
}

/// Where a detector sees joint `k`: the joint itself, or for a hip a point `spread` metres
/// outward of it, away from the other hip.
fn detector_point(pose: &[[f32; 3]; K], k: usize, spread: f32) -> [f32; 3] {
    use potr3d_core::skeleton::body15::{L_HIP, R_HIP};
    let other = match k {
        L_HIP => R_HIP,
        R_HIP => L_HIP,
        _ => return pose[k],
    };
    if spread == 0.0 {
        return pose[k];
    }
    let d = [pose[k][0] - pose[other][0], pose[k][1] - pose[other][1], pose[k][2] - pose[other][2]];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if len < 1e-6 {
        return pose[k];
    }
    std::array::from_fn(|i| pose[k][i] + d[i] / len * spread)
}

/// Projects the scene and applies the detector model.
pub fn observe(cfg: &AugmentConfig, scene: Scene, index: u64, rng: &mut Rng) -> Clip {
    let (t, n, persons) = (cfg.frames, cfg.persons_max, scene.persons.len());
    let cam = scene.intrinsics;
    let mut keypoints = vec![0f32; t * n * K * 2];
    let mut confidence = vec![0f32; t * n * K];
    let mut joints_cam = vec![0f32; t * n * K * 3];
    let mut visibility = vec![Visibility::Visible; t * n * K];
    let mut perturbed = vec![false; t * n * K];
    // Detector-style hips, one spread per person (no draw when off: clips stay as they were).
    let spread: Vec<f32> = (0..persons)
        .map(|_| if cfg.hip_spread[1] > 0.0 { rng.range(cfg.hip_spread[0] as f64, cfg.hip_spread[1] as f64) as f32 } else { 0.0 })
        .collect();
    for ti in 0..t {
        let frame: Vec<[[f32; 3]; K]> = scene.persons.iter().map(|p| p[ti]).collect();
        let vis = if cfg.switches.occlusion {
            classify(&frame, cam.fx, cam.fy, cam.cx, cam.cy, cfg.sphere_radius)
        } else {
            vec![[Visibility::Visible; K]; persons]
        };
        for (pi, pose) in frame.iter().enumerate() {
            for (k, q) in pose.iter().enumerate() {
                let idx = (ti * n + pi) * K + k;
                joints_cam[3 * idx..3 * idx + 3].copy_from_slice(q);
                visibility[idx] = vis[pi][k];
                let seen = detector_point(pose, k, spread[pi]);
                if seen != *q {
                    perturbed[idx] = true;
                }
                let mut u = cam.fx * seen[0] / seen[2] + cam.cx;
                let mut v = cam.fy * seen[1] / seen[2] + cam.cy;
                let r_px = cam.fx * cfg.sphere_radius / q[2];
                let (rule, base): (Option<OcclusionRule>, [f64; 2]) = match (cfg.switches.occlusion, vis[pi][k]) {
                    (false, _) => (None, [0.75, 1.0]),
                    (true, Visibility::Visible) => (Some(cfg.occlusion_all), [0.75, 1.0]),
                    (true, Visibility::SelfOccluded) => (Some(cfg.occlusion_self), [0.5, 0.9]),
                    (true, Visibility::OccludedByOther) => (Some(cfg.occlusion_other), [0.3, 0.8]),
                };
                let mut score = rng.range(base[0], base[1]) as f32;
                let mut dropped = false;
                if let Some(rule) = rule {
                    if rng.bernoulli(rule.drop) {
                        dropped = true;
                    } else if rng.bernoulli(rule.noise) && rule.std > 0.0 {
                        let (du, dv) = (rule.std as f32 * r_px * rng.normal() as f32, rule.std as f32 * r_px * rng.normal() as f32);
                        u += du;
                        v += dv;
                        perturbed[idx] = true;
                        // A detector is less sure the farther it is off.
                        let off = (du * du + dv * dv).sqrt() / r_px.max(1e-6);
                        score *= 1.0 - 0.5 * off.min(1.0);
                    }
                }
                if cfg.jitter_px > 0.0 {
                    u += cfg.jitter_px * rng.normal() as f32;
                    v += cfg.jitter_px * rng.normal() as f32;
                    perturbed[idx] = true;
                }
                let inside = (0.0..scene.image.width).contains(&u) && (0.0..scene.image.height).contains(&v);
                if dropped || !inside {
                    score = 0.0;
                }
                keypoints[2 * idx] = u;
                keypoints[2 * idx + 1] = v;
                confidence[idx] = score;
            }
        }
    }
    Clip {
        index,
        t,
        n,
        persons,
        image: scene.image,
        intrinsics: cam,
        keypoints,
        confidence,
        joints_cam,
        visibility,
        perturbed,
        camera_height: scene.camera_height,
        gamma: scene.gamma,
        phi: scene.phi,
        people: scene.people,
        plane: scene.plane,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person_at(x: f32, z: f32) -> [[f32; 3]; K] {
        // A vertical column of joints 20 cm apart, so a person's own joints never overlap at
        // these depths (projected radius well below the projected spacing).
        let mut p = [[0.0; 3]; K];
        for (k, q) in p.iter_mut().enumerate() {
            *q = [x, -1.5 + 0.2 * k as f32 - 0.0, z];
        }
        p.iter_mut().enumerate().for_each(|(k, q)| q[0] = x + if k % 2 == 0 { 0.0 } else { 0.3 });
        p
    }

    #[test]
    fn two_people_occlude_exactly_when_they_overlap() {
        let (fx, cx, cy, r) = (1000.0, 640.0, 360.0, 0.14);
        // Behind each other on the optical ray: the farther one is occluded by the nearer.
        let near = person_at(0.0, 3.0);
        let far = person_at(0.0, 6.0);
        let vis = classify(&[near, far], fx, fx, cx, cy, r);
        assert!(vis[0].iter().all(|&v| v != Visibility::OccludedByOther), "the nearer person is never hidden by the farther");
        let hidden = vis[1].iter().filter(|&&v| v == Visibility::OccludedByOther).count();
        assert!(hidden > 0, "{vis:?}");
        // Side by side 3 m apart: nobody is occluded by anybody else.
        let vis = classify(&[person_at(-1.5, 5.0), person_at(1.5, 5.0)], fx, fx, cx, cy, r);
        assert!(vis.iter().flatten().all(|&v| v != Visibility::OccludedByOther));
        // The exact boundary: a single joint pair at the same depth ratio, centres just inside
        // and just outside the larger projected radius.
        let mut a = [[10.0, 10.0, 50.0]; K];
        let mut b = [[-10.0, -10.0, 50.0]; K];
        a[0] = [0.0, 0.0, 4.0];
        let rb = fx * r / 2.0; // nearer joint at z = 2 has the larger projected radius
        for (offset_px, expect) in [(rb * 0.99, true), (rb * 1.01, false)] {
            b[0] = [offset_px * 2.0 / fx, 0.0, 2.0];
            let vis = classify(&[a, b], fx, fx, 0.0, 0.0, r);
            assert_eq!(vis[0][0] == Visibility::OccludedByOther, expect, "offset {offset_px}");
        }
    }
}
