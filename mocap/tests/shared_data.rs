//! Loads every BVH file of the shared data to body15 and checks that what comes out is a
//! plausible human in metres: finite, bones of human length that stay constant over a clip,
//! the floor near y = 0, walks facing the way they go, and the CMU MotionBuilder T-pose gone.
//!
//! The data is found at `$POTR3D_DATA`, by default `../shared/data` from the workspace root.
//! Without it these tests print why they skip and pass: the project must build and test
//! without the shared folder.

use potr3d_mocap::{load_body15, load_body15_with, LoadOptions, Motion, OffsetMode, Rig};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("POTR3D_DATA") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    };
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("skipping: shared data folder {} not found (set POTR3D_DATA)", dir.display());
        None
    }
}

fn bvh_files(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() && depth < 8 {
            bvh_files(&p, depth + 1, out);
        } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
}

fn all_files() -> Option<Vec<PathBuf>> {
    let dir = data_dir()?;
    let mut files = Vec::new();
    bvh_files(&dir, 0, &mut files);
    files.sort();
    assert!(!files.is_empty(), "{} exists but holds no .bvh file", dir.display());
    Some(files)
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// A measured length: its plausible range for the clip's median, and how far any frame may
/// stray from that median.
struct Check {
    name: &'static str,
    a: usize,
    b: usize,
    range: (f32, f32),
    spread: f32,
}

/// Limb segments are rigid in every rig; a 5 mm spread allows for interpolation. Bandai's
/// body15 shoulder is not its rig's rotation centre (it is put 6 cm out along the clavicle, see
/// `potr3d_mocap::rig`), so there the upper arm varies with the arm's pose, by up to 7 cm in a
/// punch: [`BANDAI_UPPER_ARM_SPREAD`] replaces its spread. Widths get a range only.
const BANDAI_UPPER_ARM_SPREAD: f32 = 0.08;

const CHECKS: [Check; 10] = [
    Check { name: "r_femur", a: 1, b: 2, range: (0.30, 0.60), spread: 0.005 },
    Check { name: "l_femur", a: 4, b: 5, range: (0.30, 0.60), spread: 0.005 },
    Check { name: "r_tibia", a: 2, b: 3, range: (0.30, 0.60), spread: 0.005 },
    Check { name: "l_tibia", a: 5, b: 6, range: (0.30, 0.60), spread: 0.005 },
    Check { name: "l_upper_arm", a: 9, b: 10, range: (0.18, 0.40), spread: 0.005 },
    Check { name: "r_upper_arm", a: 12, b: 13, range: (0.18, 0.40), spread: 0.005 },
    Check { name: "l_forearm", a: 10, b: 11, range: (0.15, 0.35), spread: 0.005 },
    Check { name: "r_forearm", a: 13, b: 14, range: (0.15, 0.35), spread: 0.005 },
    Check { name: "hip_width", a: 1, b: 4, range: (0.10, 0.25), spread: f32::INFINITY },
    Check { name: "shoulder_width", a: 9, b: 12, range: (0.25, 0.45), spread: f32::INFINITY },
];

/// Everything a loaded clip must satisfy; `Err` says what failed.
fn check_motion(m: &Motion) -> Result<(), String> {
    if m.joints.is_empty() {
        return Err("no frames".into());
    }
    if let Some((f, _)) = m.joints.iter().enumerate().find(|(_, p)| p.iter().flatten().any(|x| !x.is_finite())) {
        return Err(format!("non-finite value in frame {f}"));
    }
    for c in &CHECKS {
        let lens: Vec<f32> = m.joints.iter().map(|p| dist(p[c.a], p[c.b])).collect();
        let med = median(lens.clone());
        if !(c.range.0..=c.range.1).contains(&med) {
            return Err(format!("{} median {med:.3} m outside {:?}", c.name, c.range));
        }
        let worst = lens.iter().map(|l| (l - med).abs()).fold(0.0, f32::max);
        let spread = if m.rig == Rig::Bandai && c.name.ends_with("upper_arm") { BANDAI_UPPER_ARM_SPREAD } else { c.spread };
        if worst > spread {
            return Err(format!("{} varies by {worst:.4} m around {med:.3} (allowed {spread})", c.name));
        }
    }
    let torso = median(m.joints.iter().map(|p| dist(p[0], p[7])).collect());
    if !(0.30..=0.50).contains(&torso) {
        return Err(format!("pelvis-to-thorax median {torso:.3} m"));
    }
    let floor = m.joints.iter().map(|p| p[3][1].min(p[6][1])).fold(f32::INFINITY, f32::min);
    if !(-0.05..=0.20).contains(&floor) {
        return Err(format!("lowest ankle at y = {floor:.3} m (Y up, floor near 0 expected)"));
    }
    Ok(())
}

/// The rig each shared folder is known to use.
fn expected_rig(path: &Path) -> Option<Rig> {
    let s = path.to_string_lossy();
    if s.contains("bandai-") {
        Some(Rig::Bandai)
    } else if s.contains("cmu-131") {
        Some(Rig::CmuMax)
    } else if s.contains("cmu-pairs") {
        Some(Rig::CmuMotionBuilder)
    } else {
        None
    }
}

#[test]
fn every_shared_file_loads_as_a_plausible_body15_motion() {
    let Some(files) = all_files() else { return };
    let start = Instant::now();
    let mut failures = Vec::new();
    let mut per_rig: Vec<(Rig, usize, usize)> = Rig::ALL.iter().map(|&r| (r, 0, 0)).collect();
    for path in &files {
        let m = match load_body15(path, 30.0) {
            Ok(m) => m,
            Err(e) => {
                failures.push(e.to_string());
                continue;
            }
        };
        assert_eq!(m.fps, 30.0);
        if let Some(want) = expected_rig(path) {
            if m.rig != want {
                failures.push(format!("{}: detected {}, expected {}", path.display(), m.rig.name(), want.name()));
            }
        }
        if let Err(e) = check_motion(&m) {
            failures.push(format!("{}: {e}", path.display()));
        }
        let entry = per_rig.iter_mut().find(|(r, _, _)| *r == m.rig).expect("known rig");
        entry.1 += 1;
        entry.2 += m.joints.len();
    }
    let elapsed = start.elapsed();
    for (rig, n, frames) in &per_rig {
        println!("{:<18} {n:4} files {frames:7} frames at 30 fps", rig.name());
    }
    println!("loaded {} files in {:.2} s", files.len(), elapsed.as_secs_f64());
    assert!(failures.is_empty(), "{} of {} files failed:\n{}", failures.len(), files.len(), failures.join("\n"));
}

#[test]
fn bandai_read_as_added_offsets_fails_the_bone_check() {
    let Some(files) = all_files() else { return };
    let Some(path) = files.into_iter().find(|p| expected_rig(p) == Some(Rig::Bandai)) else {
        println!("skipping: no Bandai file in the shared data");
        return;
    };
    let right = load_body15(&path, 30.0).unwrap();
    check_motion(&right).unwrap();
    // Negative control: the "add" reading doubles every bone, and the check catches it.
    let wrong = load_body15_with(&path, &LoadOptions { offset_mode: Some(OffsetMode::Add), ..LoadOptions::default() }).unwrap();
    let err = check_motion(&wrong).expect_err("doubled bones must fail");
    assert!(err.contains("median"), "{err}");
    let femur = |m: &Motion| median(m.joints.iter().map(|p| dist(p[1], p[2])).collect());
    let ratio = femur(&wrong) / femur(&right);
    assert!((ratio - 2.0).abs() < 0.01, "femur ratio {ratio}");
}

/// Largest displacement of any joint between consecutive frames.
fn largest_step(m: &Motion) -> (usize, f32) {
    (1..m.joints.len())
        .map(|f| (f, (0..15).map(|j| dist(m.joints[f][j], m.joints[f - 1][j])).fold(0.0, f32::max)))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
}

#[test]
fn motionbuilder_t_pose_frame_is_dropped() {
    let Some(files) = all_files() else { return };
    let mb: Vec<_> = files.iter().filter(|p| expected_rig(p) == Some(Rig::CmuMotionBuilder)).collect();
    if mb.is_empty() {
        println!("skipping: no CMU MotionBuilder file in the shared data");
        return;
    }
    let native = LoadOptions { target_fps: None, ..LoadOptions::default() };
    for path in mb {
        // At 120 fps no joint moves 10 cm in one frame...
        let m = load_body15_with(path, &native).unwrap();
        let (f, step) = largest_step(&m);
        assert!(step < 0.10, "{}: {step:.3} m jump into frame {f}", path.display());
        // ...except out of the added T-pose (negative control), where the arms drop.
        let keep = LoadOptions { drop_leading_frames: Some(0), ..native.clone() };
        let t = load_body15_with(path, &keep).unwrap();
        assert_eq!(t.joints.len(), m.joints.len() + 1);
        let (f, step) = largest_step(&t);
        assert!(f == 1 && step > 0.2, "{}: largest jump {step:.3} m into frame {f}", path.display());
    }
    // The 3ds Max conversion of CMU 131 has no such frame: nothing is dropped and nothing jumps.
    for path in files.iter().filter(|p| expected_rig(p) == Some(Rig::CmuMax)) {
        let m = load_body15_with(path, &native).unwrap();
        let (f, step) = largest_step(&m);
        assert!(step < 0.10, "{}: {step:.3} m jump into frame {f}", path.display());
    }
}

/// Horizontal forward direction implied by the hips for a right-handed Y-up world:
/// `(l_hip - r_hip) x up`.
fn facing_dot_travel(m: &Motion, swap_sides: bool) -> f32 {
    let (l, r) = if swap_sides { (1, 4) } else { (4, 1) };
    let (a, b) = (m.joints[0][0], m.joints[m.joints.len() - 1][0]);
    let travel = [b[0] - a[0], b[2] - a[2]];
    m.joints
        .iter()
        .map(|p| {
            let side = [p[l][0] - p[r][0], p[l][2] - p[r][2]];
            let forward = [-side[1], side[0]];
            forward[0] * travel[0] + forward[1] * travel[1]
        })
        .sum()
}

#[test]
fn walks_face_the_way_they_go() {
    let Some(files) = all_files() else { return };
    // Bandai "walk" clips and CMU 131_01/02 ("start walk stop"): forward walking.
    let walks: Vec<_> = files
        .iter()
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.contains("_walk_") || n == "131_01.bvh" || n == "131_02.bvh"
        })
        .collect();
    if walks.is_empty() {
        println!("skipping: no walk clip in the shared data");
        return;
    }
    for path in &walks {
        let m = load_body15(path, 30.0).unwrap();
        assert!(facing_dot_travel(&m, false) > 0.0, "{}: walks backwards (left/right swapped?)", path.display());
        // Negative control: swapping left and right makes the same walk go backwards.
        assert!(facing_dot_travel(&m, true) < 0.0);
    }
    println!("{} walks face forward", walks.len());
}
