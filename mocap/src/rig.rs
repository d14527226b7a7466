//! Rig adapters: from the joints of a known BVH skeleton to body15, in metres.
//!
//! # Output world
//! The file's own world axes, scaled to metres: **Y up**, X and Z horizontal, right-handed (a
//! person facing +Z has their left side at +X), the floor near `y = 0`, the origin wherever the
//! capture put it. Nothing is re-centred or rotated here; that belongs to whoever builds
//! training clips.
//!
//! # What the body15 joints are
//! Chosen so that the three rigs agree with each other and with the 2D side
//! (`potr3d_core::skeleton::coco17_to_body15`), measured rather than guessed from names:
//! - hips, knees, ankles, elbows, wrists: the rig's joint at that anatomical joint centre;
//! - **shoulders**: the gleno-humeral joint centre (where COCO puts shoulders). The CMU rigs
//!   have a joint there (`LeftShoulder` / `LeftArm`, 0.33 to 0.38 m apart). Bandai's
//!   `UpperArm_L/_R` are only 0.21 m apart, far inside a human shoulder, while its hip width,
//!   torso and limbs match CMU's within 10 to 20 %; the shoulder is taken
//!   [`BANDAI_SHOULDER_EXTENSION_CM`] further out along its clavicle (`Shoulder_L` ->
//!   `UpperArm_L`), which moves with shrugs as a real shoulder does. The price: that point is
//!   not the rig's rotation centre, so Bandai's upper arm is not rigid (0.19 to 0.26 m with the
//!   arm's pose, 0.23 m typical; the rig's own is 0.243 m);
//! - **pelvis**: the midpoint of the two hips, not the rig root (the CMU root sits about 0.1 m
//!   above the hip centres, Bandai's 0.02 m);
//! - **thorax**: the midpoint of the two shoulders. The joints called "Neck" sit at different
//!   heights in each rig (CMU 3ds Max `Neck` about level with the shoulders, CMU MotionBuilder
//!   `Neck` 0.05 m below them, Bandai `Neck` 0.04 m above), so none of them is used;
//! - **head**: the centre of the head. CMU: the midpoint of the `Head` joint (skull base) and
//!   its End Site (top of the head segment, 0.09 m further). Bandai's `Head` has a zero-length
//!   End Site, so the centre is taken [`BANDAI_HEAD_CENTRE_CM`] up the head's own axis (local
//!   +X, the axis its bones are laid along), which follows nods as the head does.
//!
//! Measured on every shared file with the mapping below (`examples/proportions.rs`; median
//! over files of the per-clip median, metres):
//!
//! | rig (files)              | shoulder w | hip w | pelvis-head | pelvis-thorax | femur | tibia | upper arm | forearm |
//! |--------------------------|-----------:|------:|------------:|--------------:|------:|------:|----------:|--------:|
//! | Bandai (734)             | 0.315      | 0.129 | 0.544       | 0.396         | 0.391 | 0.410 | 0.225     | 0.223   |
//! | CMU 3ds Max, 131 (3)     | 0.333      | 0.137 | 0.543       | 0.396         | 0.409 | 0.392 | 0.246     | 0.190   |
//! | CMU MotionBuilder (12)   | 0.382      | 0.153 | 0.597       | 0.420         | 0.423 | 0.458 | 0.308     | 0.206   |
//!
//! Shoulder over hip width comes out 2.44 (Bandai), 2.43 (CMU 131), 2.39 to 2.50 (holdout);
//! pelvis-to-head over pelvis-to-thorax 1.37, 1.37 and 1.42.
//!
//! | body15     | Bandai (`bandai`)               | CMU 3ds Max (`cmu-3dsmax`, train) | CMU MotionBuilder (`cmu-motionbuilder`, holdout) |
//! |------------|---------------------------------|-----------------------------------|--------------------------------------------------|
//! | pelvis     | mid(UpperLeg_L, UpperLeg_R)     | mid(LeftHip, RightHip)            | mid(LeftUpLeg, RightUpLeg)                       |
//! | r_hip      | UpperLeg_R                      | RightHip                          | RightUpLeg                                       |
//! | r_knee     | LowerLeg_R                      | RightKnee                         | RightLeg                                         |
//! | r_ankle    | Foot_R                          | RightAnkle                        | RightFoot                                        |
//! | l_hip      | UpperLeg_L                      | LeftHip                           | LeftUpLeg                                        |
//! | l_knee     | LowerLeg_L                      | LeftKnee                          | LeftLeg                                          |
//! | l_ankle    | Foot_L                          | LeftAnkle                         | LeftFoot                                         |
//! | thorax     | mid(l_shoulder, r_shoulder)     | mid(l_shoulder, r_shoulder)       | mid(l_shoulder, r_shoulder)                      |
//! | head       | Head + 5 cm along Head's +X     | mid(Head, Head End Site)          | mid(Head, Head End Site)                         |
//! | l_shoulder | UpperArm_L + 6 cm along Shoulder_L->UpperArm_L | LeftShoulder       | LeftArm                                          |
//! | l_elbow    | LowerArm_L                      | LeftElbow                         | LeftForeArm                                      |
//! | l_wrist    | Hand_L                          | LeftWrist                         | LeftHand                                         |
//! | r_shoulder | UpperArm_R + 6 cm along Shoulder_R->UpperArm_R | RightShoulder      | RightArm                                         |
//! | r_elbow    | LowerArm_R                      | RightElbow                        | RightForeArm                                     |
//! | r_wrist    | Hand_R                          | RightWrist                        | RightHand                                        |
//!
//! Units and readings: Bandai is in centimetres with position channels that replace the OFFSET
//! ([`OffsetMode::Replace`]); CMU is in CMU length units (x 0.056444 = metres) with positions on
//! the root only (either reading). The CMU MotionBuilder files start with an added T-pose
//! frame, which is dropped.

use crate::bvh::Bvh;
use crate::error::MocapError;
use crate::fk::{OffsetMode, Transform, Vec3};

/// How far beyond Bandai's `UpperArm` joints the shoulder centre is put, along the clavicle
/// (whose own length is 5.3 cm). With it the Bandai shoulders are 0.30 to 0.33 m apart (0.315
/// typical), giving the same shoulder-to-hip width ratio as the CMU rigs (about 2.4).
pub const BANDAI_SHOULDER_EXTENSION_CM: f64 = 6.0;
/// How far up the head's own axis Bandai's head centre is put from its `Head` joint: about half
/// the CMU head segment (0.09 m). Bandai's `Head` sits 0.10 m above its shoulders, like CMU
/// 131's, and with this its pelvis-to-head over pelvis-to-thorax ratio (1.37) matches CMU's.
pub const BANDAI_HEAD_CENTRE_CM: f64 = 5.0;

/// A skeleton this crate knows how to map to body15.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rig {
    /// Bandai-Namco-Research-Motiondataset-1 and -2: 21 joints, 6 channels each, cm, 30 fps.
    Bandai,
    /// CMU in the cgspeed 3ds-Max-friendly naming (`LeftHip`, `LeftShoulder`, ...), as in
    /// `train/cmu-131`: 31 joints, CMU length units, 120 fps.
    CmuMax,
    /// CMU in B. Hahne's MotionBuilder-friendly naming (`LeftUpLeg`, `LeftArm`, ...), as in
    /// `holdout/cmu-pairs`: 31 joints, CMU length units, 120 fps, an added T-pose first frame.
    CmuMotionBuilder,
}

/// Where a body15 joint comes from, in terms of rig joint names.
#[derive(Debug, Clone, Copy)]
enum Source {
    Joint(&'static str),
    /// Midpoint of a joint and its End Site.
    SegmentMid(&'static str),
    /// The point `distance` (file units) beyond `to`, on the line from `from` through `to`.
    Beyond {
        from: &'static str,
        to: &'static str,
        distance: f64,
    },
    /// A point fixed in a joint's local frame (file units).
    Local {
        joint: &'static str,
        offset: Vec3,
    },
}

/// The sources of the 13 body15 joints that are not midpoints (pelvis and thorax are).
type Spec = [(usize, Source); 13];

use potr3d_core::skeleton::body15::{L_HIP, L_SHOULDER, PELVIS, R_HIP, R_SHOULDER, THORAX};

const BANDAI: Spec = [
    (1, Source::Joint("UpperLeg_R")),
    (2, Source::Joint("LowerLeg_R")),
    (3, Source::Joint("Foot_R")),
    (4, Source::Joint("UpperLeg_L")),
    (5, Source::Joint("LowerLeg_L")),
    (6, Source::Joint("Foot_L")),
    (8, Source::Local { joint: "Head", offset: [BANDAI_HEAD_CENTRE_CM, 0.0, 0.0] }),
    (9, Source::Beyond { from: "Shoulder_L", to: "UpperArm_L", distance: BANDAI_SHOULDER_EXTENSION_CM }),
    (10, Source::Joint("LowerArm_L")),
    (11, Source::Joint("Hand_L")),
    (12, Source::Beyond { from: "Shoulder_R", to: "UpperArm_R", distance: BANDAI_SHOULDER_EXTENSION_CM }),
    (13, Source::Joint("LowerArm_R")),
    (14, Source::Joint("Hand_R")),
];

const CMU_MAX: Spec = [
    (1, Source::Joint("RightHip")),
    (2, Source::Joint("RightKnee")),
    (3, Source::Joint("RightAnkle")),
    (4, Source::Joint("LeftHip")),
    (5, Source::Joint("LeftKnee")),
    (6, Source::Joint("LeftAnkle")),
    (8, Source::SegmentMid("Head")),
    (9, Source::Joint("LeftShoulder")),
    (10, Source::Joint("LeftElbow")),
    (11, Source::Joint("LeftWrist")),
    (12, Source::Joint("RightShoulder")),
    (13, Source::Joint("RightElbow")),
    (14, Source::Joint("RightWrist")),
];

const CMU_MB: Spec = [
    (1, Source::Joint("RightUpLeg")),
    (2, Source::Joint("RightLeg")),
    (3, Source::Joint("RightFoot")),
    (4, Source::Joint("LeftUpLeg")),
    (5, Source::Joint("LeftLeg")),
    (6, Source::Joint("LeftFoot")),
    (8, Source::SegmentMid("Head")),
    (9, Source::Joint("LeftArm")),
    (10, Source::Joint("LeftForeArm")),
    (11, Source::Joint("LeftHand")),
    (12, Source::Joint("RightArm")),
    (13, Source::Joint("RightForeArm")),
    (14, Source::Joint("RightHand")),
];

/// A [`Source`] with names looked up.
#[derive(Debug, Clone, Copy)]
enum Resolved {
    Joint(usize),
    SegmentMid(usize, usize),
    Beyond { from: usize, to: usize, distance: f64 },
    Local { joint: usize, offset: Vec3 },
}

impl Rig {
    pub const ALL: [Rig; 3] = [Rig::Bandai, Rig::CmuMax, Rig::CmuMotionBuilder];

    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Rig::Bandai => "bandai",
            Rig::CmuMax => "cmu-3dsmax",
            Rig::CmuMotionBuilder => "cmu-motionbuilder",
        }
    }

    pub fn from_name(name: &str) -> Option<Rig> {
        Rig::ALL.into_iter().find(|r| r.name() == name)
    }

    /// Metres per file length unit.
    pub fn metres_per_unit(self) -> f64 {
        match self {
            Rig::Bandai => 0.01,
            // CMU's unit is 1/0.45 inch.
            Rig::CmuMax | Rig::CmuMotionBuilder => 0.056444,
        }
    }

    /// How the rig's position channels combine with OFFSETs.
    pub fn offset_mode(self) -> OffsetMode {
        match self {
            Rig::Bandai => OffsetMode::Replace,
            // Root-only positions with a zero OFFSET: both readings agree; Add is the BVH default.
            Rig::CmuMax | Rig::CmuMotionBuilder => OffsetMode::Add,
        }
    }

    /// Frames at the start of every file that are not motion (the added T-pose).
    pub fn leading_frames_to_drop(self) -> usize {
        match self {
            Rig::CmuMotionBuilder => 1,
            Rig::Bandai | Rig::CmuMax => 0,
        }
    }

    fn spec(self) -> &'static Spec {
        match self {
            Rig::Bandai => &BANDAI,
            Rig::CmuMax => &CMU_MAX,
            Rig::CmuMotionBuilder => &CMU_MB,
        }
    }

    /// The joint names this rig's mapping needs that `bvh` lacks (empty when it fits).
    fn missing(self, bvh: &Bvh) -> Vec<String> {
        let mut missing = Vec::new();
        for (_, src) in self.spec() {
            let names: Vec<&str> = match *src {
                Source::Joint(n) | Source::SegmentMid(n) => vec![n],
                Source::Beyond { from, to, .. } => vec![from, to],
                Source::Local { joint, .. } => vec![joint],
            };
            for n in names {
                match bvh.find(n) {
                    None => missing.push(n.to_string()),
                    Some(j) if matches!(src, Source::SegmentMid(_)) && bvh.end_site_of(j).is_none() => {
                        missing.push(format!("{n} End Site"))
                    }
                    _ => {}
                }
            }
        }
        missing
    }

    /// Recognises the rig from joint names: the rig whose every needed joint is present. The
    /// three rigs need disjoint names (`UpperArm_L`, `LeftHip`, `LeftUpLeg`), so at most one fits.
    pub fn detect(bvh: &Bvh) -> Result<Rig, MocapError> {
        let fits: Vec<Rig> = Rig::ALL.into_iter().filter(|r| r.missing(bvh).is_empty()).collect();
        match fits.as_slice() {
            [rig] => Ok(*rig),
            [] => {
                let why: Vec<String> = Rig::ALL
                    .iter()
                    .map(|r| {
                        let m = r.missing(bvh);
                        format!("{} lacks {}", r.name(), m.iter().take(4).cloned().collect::<Vec<_>>().join(", "))
                    })
                    .collect();
                Err(MocapError::Rig { file: bvh.name.clone(), message: format!("unknown rig ({})", why.join("; ")) })
            }
            many => Err(MocapError::Rig {
                file: bvh.name.clone(),
                message: format!(
                    "ambiguous rig: fits {} (pass the rig explicitly)",
                    many.iter().map(|r| r.name()).collect::<Vec<_>>().join(", ")
                ),
            }),
        }
    }

    fn resolve(self, bvh: &Bvh) -> Result<Vec<(usize, Resolved)>, MocapError> {
        let missing = self.missing(bvh);
        if !missing.is_empty() {
            return Err(MocapError::Rig {
                file: bvh.name.clone(),
                message: format!("not a {} skeleton: no joint {}", self.name(), missing.join(", ")),
            });
        }
        // `missing` is empty, so every lookup below succeeds; `ok_or` keeps it panic-free anyway.
        let find = |n: &str| bvh.find(n).ok_or_else(|| MocapError::Rig { file: bvh.name.clone(), message: format!("no joint {n}") });
        self.spec()
            .iter()
            .map(|(b, src)| {
                let r = match *src {
                    Source::Joint(n) => Resolved::Joint(find(n)?),
                    Source::SegmentMid(n) => {
                        let j = find(n)?;
                        let end = bvh
                            .end_site_of(j)
                            .ok_or_else(|| MocapError::Rig { file: bvh.name.clone(), message: format!("joint {n} has no End Site") })?;
                        Resolved::SegmentMid(j, end)
                    }
                    Source::Beyond { from, to, distance } => Resolved::Beyond { from: find(from)?, to: find(to)?, distance },
                    Source::Local { joint, offset } => Resolved::Local { joint: find(joint)?, offset },
                };
                Ok((*b, r))
            })
            .collect()
    }

    /// body15 positions (metres, file axes) of every frame of `bvh`, without dropping or
    /// resampling anything. `mode` overrides the rig's [`OffsetMode`] (for experiments and
    /// negative controls).
    pub fn body15_frames(self, bvh: &Bvh, mode: Option<OffsetMode>) -> Result<Vec<[[f32; 3]; 15]>, MocapError> {
        let spec = self.resolve(bvh)?;
        let mode = mode.unwrap_or(self.offset_mode());
        let scale = self.metres_per_unit();
        let mut world: Vec<Transform> = Vec::with_capacity(bvh.joints().len());
        let mut out = Vec::with_capacity(bvh.frame_count());
        for f in 0..bvh.frame_count() {
            bvh.world_transforms_into(f, mode, &mut world);
            let mut pose = [[0f64; 3]; 15];
            for &(b, r) in &spec {
                pose[b] = match r {
                    Resolved::Joint(j) => world[j].translation,
                    Resolved::SegmentMid(j, e) => mid(world[j].translation, world[e].translation),
                    Resolved::Beyond { from, to, distance } => beyond(world[from].translation, world[to].translation, distance),
                    Resolved::Local { joint, offset } => world[joint].apply(offset),
                };
            }
            pose[PELVIS] = mid(pose[L_HIP], pose[R_HIP]);
            pose[THORAX] = mid(pose[L_SHOULDER], pose[R_SHOULDER]);
            out.push(pose.map(|p| p.map(|x| (x * scale) as f32)));
        }
        Ok(out)
    }
}

fn mid(a: Vec3, b: Vec3) -> Vec3 {
    [(a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5, (a[2] + b[2]) * 0.5]
}

/// `to + distance * unit(to - from)`; `to` itself when the two points coincide.
fn beyond(from: Vec3, to: Vec3, distance: f64) -> Vec3 {
    let d = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if len < 1e-9 {
        return to;
    }
    let k = distance / len;
    [to[0] + k * d[0], to[1] + k * d[1], to[2] + k * d[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{bvh, cmu_max, Node, NONE};

    fn close(a: [f32; 3], b: [f64; 3]) -> bool {
        (0..3).all(|i| (a[i] as f64 - b[i]).abs() < 1e-5)
    }

    #[test]
    fn cmu_mapping_uses_midpoints_and_metres() {
        let b = bvh(&cmu_max("LeftHip"), &["0 20 0 0 0 0"]);
        assert_eq!(Rig::detect(&b).unwrap(), Rig::CmuMax);
        let p = Rig::CmuMax.body15_frames(&b, None).unwrap();
        let u = 0.056444;
        let at = |x: f64, y: f64, z: f64| [x * u, y * u, z * u];
        // pelvis is the mid-hip, two units below the root.
        assert!(close(p[0][0], at(0.0, 18.0, 0.0)), "{:?}", p[0][0]);
        assert!(close(p[0][4], at(1.0, 18.0, 0.0)));
        assert!(close(p[0][6], at(1.0, 4.0, 0.0)));
        // thorax is the mid-shoulder, not a spine joint.
        assert!(close(p[0][7], at(0.0, 26.0, 0.0)));
        // head centre halfway up the head segment.
        assert!(close(p[0][8], at(0.0, 29.0, 0.0)));
        assert!(close(p[0][9], at(3.0, 26.0, 0.0)));
        assert!(close(p[0][14], at(-10.0, 26.0, 0.0)));
    }

    #[test]
    fn detection_needs_every_mapped_joint() {
        let b = bvh(&cmu_max("LeftThigh"), &["0 0 0 0 0 0"]);
        let e = Rig::detect(&b).unwrap_err().to_string();
        assert!(e.starts_with("rig.bvh: unknown rig"), "{e}");
        assert!(e.contains("cmu-3dsmax lacks LeftHip"), "{e}");
        // An explicit rig that does not fit says what is missing.
        let good = bvh(&cmu_max("LeftHip"), &["0 0 0 0 0 0"]);
        let e = Rig::Bandai.body15_frames(&good, None).unwrap_err().to_string();
        assert!(e.contains("not a bandai skeleton: no joint UpperLeg_R"), "{e}");
        // A Head without its End Site is not the CMU head segment.
        let mut nodes = cmu_max("LeftHip");
        nodes.retain(|n| n.0 != "Head/End");
        let e = Rig::detect(&bvh(&nodes, &["0 0 0 0 0 0"])).unwrap_err().to_string();
        assert!(e.contains("Head End Site"), "{e}");
    }

    #[test]
    fn a_skeleton_fitting_two_rigs_is_ambiguous() {
        let mut nodes = cmu_max("LeftHip");
        let mb = [
            ("LeftUpLeg", "LeftHip"),
            ("LeftLeg", "LeftKnee"),
            ("LeftFoot", "LeftAnkle"),
            ("RightUpLeg", "RightHip"),
            ("RightLeg", "RightKnee"),
            ("RightFoot", "RightAnkle"),
            ("LeftArm", "LeftShoulder"),
            ("LeftForeArm", "LeftElbow"),
            ("LeftHand", "LeftWrist"),
            ("RightArm", "RightShoulder"),
            ("RightForeArm", "RightElbow"),
            ("RightHand", "RightWrist"),
        ];
        for (name, parent) in mb {
            nodes.push((name, Some(parent), [0.0; 3], NONE));
        }
        let e = Rig::detect(&bvh(&nodes, &["0 0 0 0 0 0"])).unwrap_err().to_string();
        assert!(e.contains("ambiguous rig: fits cmu-3dsmax, cmu-motionbuilder"), "{e}");
    }

    const SIX: &str = "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation";

    /// Bandai's needed joints, laid out like the real rig (bones along local X), in cm.
    fn bandai() -> Vec<Node<'static>> {
        vec![
            ("Hips", None, [0.0, 0.0, 0.0], SIX),
            ("Chest", Some("Hips"), [0.0, 40.0, 0.0], SIX),
            ("Head", Some("Chest"), [0.0, 10.0, 0.0], SIX),
            ("Head/End", Some("Head"), [0.0, 0.0, 0.0], NONE),
            ("Shoulder_L", Some("Chest"), [5.0, 0.0, 0.0], SIX),
            ("UpperArm_L", Some("Shoulder_L"), [5.0, 0.0, 0.0], SIX),
            ("LowerArm_L", Some("UpperArm_L"), [0.0, -24.0, 0.0], SIX),
            ("Hand_L", Some("LowerArm_L"), [0.0, -22.0, 0.0], SIX),
            ("Shoulder_R", Some("Chest"), [-5.0, 0.0, 0.0], SIX),
            ("UpperArm_R", Some("Shoulder_R"), [-5.0, 0.0, 0.0], SIX),
            ("LowerArm_R", Some("UpperArm_R"), [0.0, -24.0, 0.0], SIX),
            ("Hand_R", Some("LowerArm_R"), [0.0, -22.0, 0.0], SIX),
            ("UpperLeg_L", Some("Hips"), [7.0, -2.0, 0.0], SIX),
            ("LowerLeg_L", Some("UpperLeg_L"), [0.0, -40.0, 0.0], SIX),
            ("Foot_L", Some("LowerLeg_L"), [0.0, -40.0, 0.0], SIX),
            ("UpperLeg_R", Some("Hips"), [-7.0, -2.0, 0.0], SIX),
            ("LowerLeg_R", Some("UpperLeg_R"), [0.0, -40.0, 0.0], SIX),
            ("Foot_R", Some("LowerLeg_R"), [0.0, -40.0, 0.0], SIX),
        ]
    }

    /// One Bandai frame: every joint's position channels repeat its OFFSET (as in the real
    /// files); `head_z` rotates the Head joint about Z.
    fn bandai_frame(nodes: &[Node], root_y: f32, head_z: f32) -> String {
        nodes
            .iter()
            .filter(|n| !n.0.ends_with("/End"))
            .map(|n| {
                let o = if n.1.is_none() { [0.0, root_y, 0.0] } else { n.2 };
                let rz = if n.0 == "Head" { head_z } else { 0.0 };
                format!("{} {} {} {rz} 0 0", o[0], o[1], o[2])
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    #[test]
    fn bandai_shoulders_head_and_offset_reading() {
        let nodes = bandai();
        let b = bvh(&nodes, &[&bandai_frame(&nodes, 100.0, 0.0), &bandai_frame(&nodes, 100.0, 90.0)]);
        assert_eq!(Rig::detect(&b).unwrap(), Rig::Bandai);
        let p = Rig::Bandai.body15_frames(&b, None).unwrap();
        let cm = |x: f64, y: f64, z: f64| [x * 0.01, y * 0.01, z * 0.01];
        let ext = BANDAI_SHOULDER_EXTENSION_CM;
        // Shoulders sit `ext` beyond UpperArm along the clavicle; thorax between them.
        assert!(close(p[0][9], cm(10.0 + ext, 140.0, 0.0)), "{:?}", p[0][9]);
        assert!(close(p[0][12], cm(-10.0 - ext, 140.0, 0.0)));
        assert!(close(p[0][7], cm(0.0, 140.0, 0.0)));
        assert!(close(p[0][1], cm(-7.0, 98.0, 0.0)));
        assert!(close(p[0][0], cm(0.0, 98.0, 0.0)));
        // The head centre is along the Head's local +X, so it follows the head's rotation.
        let h = BANDAI_HEAD_CENTRE_CM;
        assert!(close(p[0][8], cm(h, 150.0, 0.0)), "{:?}", p[0][8]);
        assert!(close(p[1][8], cm(0.0, 150.0 + h, 0.0)), "{:?}", p[1][8]);
        // Negative control: reading the positions as added to the OFFSETs doubles every bone.
        let add = Rig::Bandai.body15_frames(&b, Some(OffsetMode::Add)).unwrap();
        let femur = |q: &[[f32; 3]; 15]| (q[4][1] - q[5][1]).abs();
        assert!((femur(&p[0]) - 0.40).abs() < 1e-5);
        assert!((femur(&add[0]) - 0.80).abs() < 1e-5);
    }

    #[test]
    fn rig_names_round_trip() {
        for r in Rig::ALL {
            assert_eq!(Rig::from_name(r.name()), Some(r));
        }
        assert_eq!(Rig::from_name("bvh"), None);
    }
}
