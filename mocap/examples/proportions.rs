//! Measures body15 proportions of BVH files (after the rig mapping), to check that the rigs
//! agree: `cargo run --release -p potr3d-mocap --example proportions -- FILE...`.
//!
//! For each file: median over frames of shoulder width, hip width, pelvis-to-head,
//! pelvis-to-thorax (mid-hip to mid-shoulder), thorax-to-head, and the limb lengths (mean of
//! left and right), with the spread (5th to 95th percentile) of the upper arm; plus the lowest
//! ankle height (floor check) and the facing check for walks.
use potr3d_mocap::{load_body15_with, LoadOptions};

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn pct(v: &mut [f32], p: f32) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f32 * p).round() as usize]
}

fn main() {
    println!(
        "{:<44} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>13} {:>6} {:>6}",
        "file", "rig", "sh_w", "hip_w", "pe-hd", "pe-th", "th-hd", "femur", "tibia", "u_arm", "f_arm", "u_arm p5-p95", "floor", "facing"
    );
    for path in std::env::args().skip(1) {
        let m = match load_body15_with(&path, &LoadOptions::default()) {
            Ok(m) => m,
            Err(e) => {
                println!("{e}");
                continue;
            }
        };
        let j = &m.joints;
        let series = |f: &dyn Fn(&[[f32; 3]; 15]) -> f32| -> Vec<f32> { j.iter().map(f).collect() };
        let med = |mut v: Vec<f32>| pct(&mut v, 0.5);
        let sym = |a: usize, b: usize, c: usize, d: usize| move |p: &[[f32; 3]; 15]| 0.5 * (dist(p[a], p[b]) + dist(p[c], p[d]));
        let mut uarm = series(&sym(9, 10, 12, 13));
        let (u5, u95) = (pct(&mut uarm, 0.05), pct(&mut uarm, 0.95));
        let floor = j.iter().map(|p| p[3][1].min(p[6][1])).fold(f32::INFINITY, f32::min);
        // Facing: forward = (l_hip - r_hip) x up should point along the pelvis velocity in walks.
        let first = j[0][0];
        let last = j[j.len() - 1][0];
        let vel = [last[0] - first[0], last[2] - first[2]];
        let mut dot = 0.0;
        for p in j {
            let l = [p[4][0] - p[1][0], p[4][2] - p[1][2]];
            // (lx, ly, lz) x (0, 1, 0) = (-lz, 0, lx)
            let fwd = [-l[1], l[0]];
            dot += fwd[0] * vel[0] + fwd[1] * vel[1];
        }
        let travel = (vel[0] * vel[0] + vel[1] * vel[1]).sqrt();
        let facing = if travel < 0.5 {
            "-".to_string()
        } else if dot > 0.0 {
            "fwd".into()
        } else {
            "back".into()
        };
        let name = std::path::Path::new(&path).file_name().unwrap().to_string_lossy().to_string();
        println!(
            "{:<44} {:>5} {:6.3} {:6.3} {:6.3} {:6.3} {:6.3} {:6.3} {:6.3} {:6.3} {:6.3} {:6.3}-{:6.3} {:6.3} {:>6}",
            name,
            &m.rig.name()[..5.min(m.rig.name().len())],
            med(series(&|p| dist(p[9], p[12]))),
            med(series(&|p| dist(p[1], p[4]))),
            med(series(&|p| dist(p[0], p[8]))),
            med(series(&|p| dist(p[0], p[7]))),
            med(series(&|p| dist(p[7], p[8]))),
            med(series(&sym(1, 2, 4, 5))),
            med(series(&sym(2, 3, 5, 6))),
            med(uarm.clone()),
            med(series(&sym(10, 11, 13, 14))),
            u5,
            u95,
            floor,
            facing
        );
    }
}
