//! The lifted poses as the tables the tools after potr3d read: CSV (one row per joint, for
//! spreadsheets, pandas, R) and TRC (OpenSim / Pose2Sim marker files, one per person).
//!
//! Both are in metres. CSV keeps potr3d's camera axes (x right, y down, z forward). TRC turns
//! them half a turn about x (X right, Y up, Z towards the camera), the Y-up right-handed frame
//! OpenSim expects; frames where a person is absent are left blank in that person's TRC.

use super::poses3d::Poses3dFile;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The table `out` names by its extension (`csv` or `trc`, any case); `None` for JSON.
pub fn table_of(out: &Path) -> Option<&'static str> {
    match out.extension()?.to_str()?.to_ascii_lowercase().as_str() {
        "csv" => Some("csv"),
        "trc" => Some("trc"),
        _ => None,
    }
}

/// Writes `poses` in the format `out`'s extension names, atomically: JSON (anything but the
/// tables), CSV to `out`, or one TRC file per person beside it (`NAME.personID.trc`). Returns
/// the files written, with the person of each TRC.
pub fn write_poses(out: &Path, poses: &Poses3dFile) -> std::io::Result<Vec<(PathBuf, Option<i64>)>> {
    match table_of(out) {
        Some("csv") => super::write_atomic(out, to_csv(poses).as_bytes()).map(|_| vec![(out.to_path_buf(), None)]),
        Some(_) => {
            let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("poses");
            let mut written = vec![];
            for id in person_ids(poses) {
                let name = format!("{stem}.person{id}.trc");
                let path = out.with_file_name(&name);
                super::write_atomic(&path, to_trc(poses, id, &name).as_bytes())?;
                written.push((path, Some(id)));
            }
            Ok(written)
        }
        None => {
            super::write_atomic(out, &serde_json::to_vec(poses).map_err(std::io::Error::other)?).map(|_| vec![(out.to_path_buf(), None)])
        }
    }
}

/// `frame,time_s,person,joint,x_m,y_m,z_m`, one row per joint of every person in every frame.
pub fn to_csv(poses: &Poses3dFile) -> String {
    let mut out = String::from("frame,time_s,person,joint,x_m,y_m,z_m\n");
    let first = poses.frames.first().map_or(0, |f| f.frame);
    for f in &poses.frames {
        let t = (f.frame - first) as f64 / poses.fps as f64;
        for p in &f.people {
            for (name, q) in poses.joints.iter().zip(&p.joints) {
                let _ = writeln!(out, "{},{:.6},{},{},{:.6},{:.6},{:.6}", f.frame, t, p.id, name, q[0], q[1], q[2]);
            }
        }
    }
    out
}

/// Every person id of `poses`, sorted.
pub fn person_ids(poses: &Poses3dFile) -> Vec<i64> {
    let mut ids: Vec<i64> = poses.frames.iter().flat_map(|f| f.people.iter().map(|p| p.id)).collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// The TRC marker file of person `id` (`file_name` is written into its header, as OpenSim's
/// files do): a row for every frame from the first to the last of the video, blank where the
/// person is absent.
pub fn to_trc(poses: &Poses3dFile, id: i64, file_name: &str) -> String {
    let frames = &poses.frames;
    let (first, last) = (frames.first().map_or(0, |f| f.frame), frames.last().map_or(0, |f| f.frame));
    let n = if frames.is_empty() { 0 } else { last - first + 1 };
    let k = poses.joints.len();
    let mut out = String::new();
    let _ = writeln!(out, "PathFileType\t4\t(X/Y/Z)\t{file_name}");
    let _ = writeln!(out, "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames");
    let _ = writeln!(out, "{:.2}\t{:.2}\t{n}\t{k}\tm\t{:.2}\t1\t{n}", poses.fps, poses.fps, poses.fps);
    let _ = writeln!(out, "Frame#\tTime\t{}", poses.joints.iter().map(|j| format!("{j}\t\t\t")).collect::<String>().trim_end());
    let _ = writeln!(out, "\t\t{}", (1..=k).map(|i| format!("X{i}\tY{i}\tZ{i}")).collect::<Vec<_>>().join("\t"));
    let mut by_frame = frames.iter().peekable();
    for (row, frame) in (first..first + n).enumerate() {
        let _ = write!(out, "{}\t{:.6}", row + 1, row as f64 / poses.fps as f64);
        while by_frame.peek().is_some_and(|f| f.frame < frame) {
            by_frame.next();
        }
        let person = by_frame.peek().filter(|f| f.frame == frame).and_then(|f| f.people.iter().find(|p| p.id == id));
        for j in 0..k {
            match person {
                Some(p) => {
                    let q = p.joints[j];
                    let _ = write!(out, "\t{:.6}\t{:.6}\t{:.6}", q[0], -q[1], -q[2]);
                }
                None => out.push_str("\t\t\t"),
            }
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::poses3d::{CameraRecord, Frame3d, ModelRecord, Person3d};

    fn poses() -> Poses3dFile {
        let person = |id: i64, z: f32| Person3d { id, joints: vec![[0.1, 0.2, z], [0.3, -0.4, z + 0.1]] };
        Poses3dFile {
            format: "potr3d.poses3d.v1".into(),
            joints: vec!["pelvis".into(), "r_hip".into()],
            parents: vec![-1, 0],
            units: "m".into(),
            axes: "camera: x right, y down, z forward".into(),
            camera: CameraRecord { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0, width: 2.0, height: 2.0, source: "input".into() },
            fps: 25.0,
            model: ModelRecord { name: "m".into(), sha256: "0".into() },
            // Frame 11 is a gap: no output frame.
            frames: vec![
                Frame3d { frame: 10, people: vec![person(1, 3.0), person(2, 5.0)] },
                Frame3d { frame: 12, people: vec![person(2, 5.5)] },
            ],
        }
    }

    #[test]
    fn csv_has_one_row_per_joint_in_camera_axes() {
        let csv = to_csv(&poses());
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows[0], "frame,time_s,person,joint,x_m,y_m,z_m");
        assert_eq!(rows.len(), 1 + 2 * 2 + 2);
        assert_eq!(rows[1], "10,0.000000,1,pelvis,0.100000,0.200000,3.000000");
        assert_eq!(rows[6], "12,0.080000,2,r_hip,0.300000,-0.400000,5.600000");
    }

    #[test]
    fn trc_is_one_person_every_frame_y_up_blank_where_absent() {
        let p = poses();
        assert_eq!(person_ids(&p), [1, 2]);
        let trc = to_trc(&p, 1, "x.person1.trc");
        let rows: Vec<&str> = trc.lines().collect();
        assert_eq!(rows[0], "PathFileType\t4\t(X/Y/Z)\tx.person1.trc");
        assert_eq!(rows[2], "25.00\t25.00\t3\t2\tm\t25.00\t1\t3", "frames 10 to 12, the gap included");
        assert_eq!(rows[3], "Frame#\tTime\tpelvis\t\t\tr_hip");
        assert_eq!(rows[4], "\t\tX1\tY1\tZ1\tX2\tY2\tZ2");
        // Y up and Z towards the camera: (x, -y, -z).
        assert_eq!(rows[5], "1\t0.000000\t0.100000\t-0.200000\t-3.000000\t0.300000\t0.400000\t-3.100000");
        // Person 1 is absent from frames 11 and 12: blank cells, the row kept.
        assert_eq!(rows[6], "2\t0.040000\t\t\t\t\t\t");
        assert_eq!(rows.len(), 8);
        // Negative control: person 2 is there in frame 12.
        assert!(to_trc(&p, 2, "y").lines().nth(7).unwrap().contains("-5.500000"));
    }
}
