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

/// Maps one person's COCO-17 keypoints to body15.
///
/// - limbs (hips, knees, ankles, shoulders, elbows, wrists) are taken as they are;
/// - pelvis = midpoint of the two hips, thorax = midpoint of the two shoulders, each with the
///   smaller of the two confidences (a midpoint is only as good as its worse end);
/// - head = mean of the face points (nose, eyes, ears) whose confidence reaches `threshold`,
///   with their mean confidence; when none does, the mean of all five with the highest of their
///   confidences (which is then below the threshold, so the joint stays masked).
pub fn coco17_to_body15(coco: &[Keypoint2; 17], threshold: f32) -> [Keypoint2; 15] {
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
    let (l_sh, r_sh, l_el, r_el, l_wr, r_wr) = (coco[5], coco[6], coco[7], coco[8], coco[9], coco[10]);
    let (l_hip, r_hip, l_kn, r_kn, l_an, r_an) = (coco[11], coco[12], coco[13], coco[14], coco[15], coco[16]);
    [mid(l_hip, r_hip), r_hip, r_kn, r_an, l_hip, l_kn, l_an, mid(l_sh, r_sh), head, l_sh, l_el, l_wr, r_sh, r_el, r_wr]
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let b = coco17_to_body15(&coco, 0.3);
        assert_eq!((b[0].x, b[0].y, b[0].score), (20.0, 30.0, 0.6));
        assert_eq!(b[8].x, 150.0);
        assert_eq!(b[1], coco[12]); // r_hip is COCO right_hip
        assert_eq!(b[4], coco[11]);
    }
}
