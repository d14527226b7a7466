//! Joint sets. The model works on "body15"; "coco17" (the layout of most 2D detectors) is
//! mapped onto it.

use serde::{Deserialize, Serialize};

/// A named joint set with a tree (parent of each joint, -1 for the root).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JointSet {
    pub name: &'static str,
    pub joints: &'static [&'static str],
    pub parents: &'static [i32],
    /// Index pairs (left, right) swapped by a horizontal flip.
    pub mirror_pairs: &'static [(usize, usize)],
}

impl JointSet {
    pub fn len(&self) -> usize {
        self.joints.len()
    }
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }
    pub fn root(&self) -> usize {
        self.parents.iter().position(|&p| p < 0).expect("joint set has a root")
    }
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|&j| j == name)
    }
    /// Looks a joint set up by the name stored in configs and model metadata.
    pub fn by_name(name: &str) -> Option<JointSet> {
        match name {
            "body15" => Some(BODY15),
            _ => None,
        }
    }
}

/// The body15 joint set of POTR-3D. "head" is the centre of the head, "thorax" the base of the
/// neck. The pelvis (index 0) is the root.
pub const BODY15: JointSet = JointSet {
    name: "body15",
    joints: &[
        "pelvis",
        "r_hip",
        "r_knee",
        "r_ankle",
        "l_hip",
        "l_knee",
        "l_ankle",
        "thorax",
        "head",
        "l_shoulder",
        "l_elbow",
        "l_wrist",
        "r_shoulder",
        "r_elbow",
        "r_wrist",
    ],
    parents: &[-1, 0, 1, 2, 0, 4, 5, 0, 7, 7, 9, 10, 7, 12, 13],
    mirror_pairs: &[(4, 1), (5, 2), (6, 3), (9, 12), (10, 13), (11, 14)],
};

/// The 17 COCO keypoints in the order detectors write them.
/// Indices of the body15 joints that code addresses by name (the order of [`BODY15`]).
pub mod body15 {
    pub const PELVIS: usize = 0;
    pub const R_HIP: usize = 1;
    pub const L_HIP: usize = 4;
    pub const THORAX: usize = 7;
    pub const L_SHOULDER: usize = 9;
    pub const R_SHOULDER: usize = 12;
}

pub const COCO17_NAMES: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// Keypoint layouts accepted in `potr3d.tracks2d.v1` files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    Body15,
    Coco17,
}

impl Layout {
    pub fn keypoint_count(self) -> usize {
        match self {
            Layout::Body15 => BODY15.len(),
            Layout::Coco17 => COCO17_NAMES.len(),
        }
    }
}

/// A 2D keypoint with a detector confidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint2 {
    pub x: f32,
    pub y: f32,
    pub score: f32,
}

/// Where a 2D detector's COCO-17 hips and shoulders sit against the motion-capture joints that
/// body15 is trained on, as the map [`coco17_to_body15`] applies.
///
/// Measured on the Pose2Sim balancing trial's multi-view reference (OpenPose BODY_25B,
/// triangulated; `scripts/pose_coverage.py`'s bone table) against the training rigs' medians:
/// the detector's hips are 0.116 m from the mid-hip against the rigs' 0.068 m, and its upper
/// arms 0.05 m longer (0.285 against 0.234 m, where the legs are no longer than the rigs'), as
/// shoulders placed 0.05 m higher make them: a tenth of its 0.50 m mid-hip to mid-shoulder
/// line. Checked on the other Pose2Sim trial (a child and the adult): docs/collapse.md,
/// "Seventh session".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorDefinitions {
    /// Each hip's distance from the mid-hip, times this.
    pub hip_scale: f32,
    /// Each shoulder moved towards the mid-hip by this fraction of the mid-shoulder to mid-hip line.
    pub shoulder_drop: f32,
}

/// The map `coco17_to_body15` applies: from the detector's definitions to the rigs'.
pub const DETECTOR_TO_RIG: DetectorDefinitions = DetectorDefinitions { hip_scale: 0.586, shoulder_drop: 0.10 };

impl DetectorDefinitions {
    /// No change.
    pub const IDENTITY: DetectorDefinitions = DetectorDefinitions { hip_scale: 1.0, shoulder_drop: 0.0 };

    /// Undoes this map on one person's body15 keypoints `b` that [`coco17_to_body15_with`] made
    /// with it at `threshold`: the hips and shoulders go back where the detector put them. The
    /// map's conditions are read back from the keypoints (the pelvis carries the weaker hip's
    /// score, the thorax the weaker shoulder's). Anything but 15 keypoints is left as it is.
    pub fn undo(&self, b: &mut [Keypoint2], threshold: f32) {
        use body15::{L_HIP, L_SHOULDER, PELVIS, R_HIP, R_SHOULDER, THORAX};
        if b.len() != BODY15.len() || *self == Self::IDENTITY || self.hip_scale <= 0.0 || self.shoulder_drop >= 1.0 {
            return;
        }
        let hips = b[PELVIS];
        if hips.score < threshold {
            return;
        }
        for j in [L_HIP, R_HIP] {
            (b[j].x, b[j].y) = (hips.x + (b[j].x - hips.x) / self.hip_scale, hips.y + (b[j].y - hips.y) / self.hip_scale);
        }
        let moved = b[THORAX];
        if moved.score >= threshold {
            // The map took the mid-shoulder m to m + d (hips - m); so m = (moved - d hips) / (1 - d).
            let d = self.shoulder_drop;
            let (dx, dy) = ((moved.x - d * hips.x) / (1.0 - d) - moved.x, (moved.y - d * hips.y) / (1.0 - d) - moved.y);
            for j in [L_SHOULDER, R_SHOULDER, THORAX] {
                (b[j].x, b[j].y) = (b[j].x + dx, b[j].y + dy);
            }
        }
    }
}

/// Maps one person's COCO-17 keypoints to body15, with the detector's hips and shoulders moved
/// to where the rigs' joints are ([`DETECTOR_TO_RIG`]).
///
/// - knees, ankles, elbows and wrists are taken as they are;
/// - hips and shoulders are moved by [`DETECTOR_TO_RIG`] when both hips (for the hips) or both
///   hips and both shoulders (for the shoulders) reach `threshold`; as they are otherwise;
/// - pelvis = midpoint of the two hips, thorax = midpoint of the two (moved) shoulders, each with
///   the smaller of the two confidences (a midpoint is only as good as its worse end);
/// - head = mean of the face points (nose, eyes, ears) whose confidence reaches `threshold`,
///   with their mean confidence; when none does, the mean of all five with the highest of their
///   confidences (which is then below the threshold, so the joint stays masked).
pub fn coco17_to_body15(coco: &[Keypoint2; 17], threshold: f32) -> [Keypoint2; 15] {
    coco17_to_body15_with(coco, threshold, DETECTOR_TO_RIG)
}

/// [`coco17_to_body15`] with the given definitions map.
pub fn coco17_to_body15_with(coco: &[Keypoint2; 17], threshold: f32, defs: DetectorDefinitions) -> [Keypoint2; 15] {
    let mid = |a: Keypoint2, b: Keypoint2| Keypoint2 { x: 0.5 * (a.x + b.x), y: 0.5 * (a.y + b.y), score: a.score.min(b.score) };
    let face = &coco[0..5];
    let confident: Vec<&Keypoint2> = face.iter().filter(|k| k.score >= threshold).collect();
    let head = if confident.is_empty() {
        let n = face.len() as f32;
        Keypoint2 {
            x: face.iter().map(|k| k.x).sum::<f32>() / n,
            y: face.iter().map(|k| k.y).sum::<f32>() / n,
            score: face.iter().map(|k| k.score).fold(0.0, f32::max),
        }
    } else {
        let n = confident.len() as f32;
        Keypoint2 {
            x: confident.iter().map(|k| k.x).sum::<f32>() / n,
            y: confident.iter().map(|k| k.y).sum::<f32>() / n,
            score: confident.iter().map(|k| k.score).sum::<f32>() / n,
        }
    };
    let (mut l_sh, mut r_sh, l_el, r_el, l_wr, r_wr) = (coco[5], coco[6], coco[7], coco[8], coco[9], coco[10]);
    let (mut l_hip, mut r_hip, l_kn, r_kn, l_an, r_an) = (coco[11], coco[12], coco[13], coco[14], coco[15], coco[16]);
    let hips = mid(l_hip, r_hip);
    if hips.score >= threshold {
        let shoulders = mid(l_sh, r_sh);
        if shoulders.score >= threshold {
            let (dx, dy) = (defs.shoulder_drop * (hips.x - shoulders.x), defs.shoulder_drop * (hips.y - shoulders.y));
            for k in [&mut l_sh, &mut r_sh] {
                (k.x, k.y) = (k.x + dx, k.y + dy);
            }
        }
        for k in [&mut l_hip, &mut r_hip] {
            (k.x, k.y) = (hips.x + defs.hip_scale * (k.x - hips.x), hips.y + defs.hip_scale * (k.y - hips.y));
        }
    }
    [mid(l_hip, r_hip), r_hip, r_kn, r_an, l_hip, l_kn, l_an, mid(l_sh, r_sh), head, l_sh, l_el, l_wr, r_sh, r_el, r_wr]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undoing_the_map_gives_back_the_detectors_joints() {
        let mut coco = standing();
        coco[0] = Keypoint2 { x: 510.0, y: 40.0, score: 0.9 };
        let detector = coco17_to_body15_with(&coco, 0.3, DetectorDefinitions::IDENTITY);
        let mut mapped = coco17_to_body15_with(&coco, 0.3, DETECTOR_TO_RIG);
        assert!((mapped[1].x - detector[1].x).abs() > 1.0, "the map moves the hips");
        DETECTOR_TO_RIG.undo(&mut mapped, 0.3);
        for (j, (a, b)) in mapped.iter().zip(&detector).enumerate() {
            assert!((a.x - b.x).abs() < 1e-3 && (a.y - b.y).abs() < 1e-3 && a.score == b.score, "joint {j}: {a:?} against {b:?}");
        }
        // A hip under the threshold: the map left the joints alone, and so does the undo.
        coco[12].score = 0.1;
        let mut unmapped = coco17_to_body15_with(&coco, 0.3, DETECTOR_TO_RIG);
        let before = unmapped;
        DETECTOR_TO_RIG.undo(&mut unmapped, 0.3);
        assert_eq!(unmapped, before);
    }

    #[test]
    fn body15_tree_is_well_formed() {
        assert_eq!(BODY15.joints.len(), BODY15.parents.len());
        assert_eq!(BODY15.root(), 0);
        for (i, &p) in BODY15.parents.iter().enumerate() {
            // Parents come before children, so a single forward pass visits the tree.
            assert!(p < i as i32, "joint {i} has parent {p}");
        }
        for &(l, r) in BODY15.mirror_pairs {
            assert!(BODY15.joints[l].starts_with("l_") && BODY15.joints[r].starts_with("r_"));
            assert_eq!(&BODY15.joints[l][2..], &BODY15.joints[r][2..]);
        }
    }

    #[test]
    fn coco_mapping_midpoints_and_head() {
        let mut coco = [Keypoint2 { x: 0.0, y: 0.0, score: 0.9 }; 17];
        coco[11] = Keypoint2 { x: 10.0, y: 20.0, score: 0.8 };
        coco[12] = Keypoint2 { x: 30.0, y: 40.0, score: 0.6 };
        coco[0] = Keypoint2 { x: 100.0, y: 0.0, score: 0.9 };
        coco[1] = Keypoint2 { x: 200.0, y: 0.0, score: 0.9 };
        for k in &mut coco[2..5] {
            k.score = 0.1; // below threshold: must not pull the head
            k.x = -1000.0;
        }
        let b = coco17_to_body15_with(&coco, 0.3, DetectorDefinitions::IDENTITY);
        assert_eq!((b[0].x, b[0].y, b[0].score), (20.0, 30.0, 0.6));
        assert_eq!(b[8].x, 150.0);
        assert_eq!(b[1], coco[12]); // r_hip is COCO right_hip
        assert_eq!(b[4], coco[11]);
    }

    /// A standing person's COCO-17 points: shoulders at y 100, hips at y 300 (40 px apart).
    fn standing() -> [Keypoint2; 17] {
        let mut coco = [Keypoint2 { x: 500.0, y: 50.0, score: 0.9 }; 17];
        let at = |x: f32, y: f32| Keypoint2 { x, y, score: 0.9 };
        (coco[5], coco[6]) = (at(560.0, 100.0), at(440.0, 100.0));
        (coco[11], coco[12]) = (at(520.0, 300.0), at(480.0, 300.0));
        (coco[13], coco[14], coco[15], coco[16]) = (at(520.0, 420.0), at(480.0, 420.0), at(520.0, 540.0), at(480.0, 540.0));
        coco
    }

    #[test]
    fn detector_hips_come_in_and_shoulders_down_to_the_rigs_joints() {
        let coco = standing();
        let b = coco17_to_body15(&coco, 0.3);
        let d = DETECTOR_TO_RIG;
        // Hips about their unchanged midpoint; shoulders a tenth of the 200 px spine down.
        assert_eq!((b[0].x, b[0].y), (500.0, 300.0));
        assert!((b[4].x - (500.0 + 20.0 * d.hip_scale)).abs() < 1e-3 && (b[1].x - (500.0 - 20.0 * d.hip_scale)).abs() < 1e-3);
        assert!((b[9].y - (100.0 + 200.0 * d.shoulder_drop)).abs() < 1e-3 && b[9].x == 560.0);
        assert!((b[7].y - b[9].y).abs() < 1e-3, "the thorax is the moved shoulders' midpoint");
        // Knees, ankles and the head as they were.
        assert_eq!((b[2], b[5], b[3], b[6]), (coco[14], coco[13], coco[16], coco[15]));
        // Negative control: the identity map leaves hips and shoulders where the detector put them.
        let raw = coco17_to_body15_with(&coco, 0.3, DetectorDefinitions::IDENTITY);
        assert_eq!((raw[4], raw[9]), (coco[11], coco[5]));
        assert_ne!((b[4], b[9]), (raw[4], raw[9]));
    }

    #[test]
    fn a_missing_hip_leaves_the_other_joints_where_the_detector_put_them() {
        let mut coco = standing();
        coco[12] = Keypoint2 { x: 0.0, y: 0.0, score: 0.0 };
        let b = coco17_to_body15(&coco, 0.3);
        // No valid mid-hip: nothing to move the left hip or the shoulders towards.
        assert_eq!((b[4], b[9], b[12]), (coco[11], coco[5], coco[6]));
        // A missing shoulder still lets the hips move, and leaves the other shoulder.
        let mut coco = standing();
        coco[6].score = 0.1;
        let b = coco17_to_body15(&coco, 0.3);
        assert_eq!(b[9], coco[5]);
        assert_ne!(b[4], coco[11]);
    }
}
