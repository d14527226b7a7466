//! Limb mixing and trunk bending: poses the motion capture does not hold, made from the poses it
//! does.
//!
//! Limb mixing: a person keeps its own torso, head and bone lengths, and takes the bone directions of one or
//! more limbs from a donor motion, frame by frame, measured in each body's own frame (so the
//! donor's facing and position do not matter). The multi-view check found the real balancing
//! poses 90 mm (PA-MPJPE, median 95) from their nearest training pose, where a training pose's
//! nearest pose in another motion is 13 mm (median) away: the lifter cannot draw what it never
//! saw. Both windows are smooth in time, so the mixed motion is too.
//!
//! Bone scaling: each person's own proportions, every bone pair (hips, thighs, shins, spine, head,
//! clavicles, upper arms, forearms) scaled by its own factor, once per person and clip. The
//! motions come from three rigs, so the lifter has seen three sets of proportions; people have
//! many.
//!
//! Trunk bending: the upper body turned forward or back about the hips' axis, by one angle per
//! person and clip. The motions hold bows but few trunks pitched over a standing leg. Bent before
//! limbs are mixed, a mixed leg follows the bent spine (a standing donor leg becomes a leg held
//! out behind), while an unmixed leg keeps standing.

use crate::geometry::{add, apply, cross, dot, norm, normalize, rotate_about, rotation, scale, sub, V3};
use crate::K;
use potr3d_core::skeleton::body15::{L_HIP, L_SHOULDER, PELVIS, R_HIP, R_SHOULDER, THORAX};
use serde::{Deserialize, Serialize};

/// The four limbs as (attachment, middle, end) joints of body15: right leg, left leg, left arm,
/// right arm. The attachment (hip or shoulder) stays the base's.
pub const LIMBS: [[usize; 3]; 4] = [[1, 2, 3], [4, 5, 6], [9, 10, 11], [12, 13, 14]];

/// The upper body of body15 (thorax, head, both arms): what [`bend_trunk`] turns.
pub const UPPER_BODY: [usize; 8] = [7, 8, 9, 10, 11, 12, 13, 14];

/// Where a mixed person's limbs came from, kept for inspection and tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LimbDonor {
    pub source: String,
    pub start_frame: usize,
    /// Which of [`LIMBS`] came from the donor.
    pub limbs: [bool; 4],
}

/// A drawn donor: a window of motion `seq` from `start`, and the limbs it gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimbPick {
    pub seq: usize,
    pub start: usize,
    pub limbs: [bool; 4],
}

/// A pose's body frame as rows (across from right to left, up the spine, forward), with the
/// across axis through `pair` (the hips for the legs, the shoulders for the arms, so a limb
/// follows the part of the body it hangs from). `None` when the pose is degenerate.
fn body_frame(p: &[V3; K], pair: (usize, usize)) -> Option<[V3; 3]> {
    let across = sub(p[pair.0], p[pair.1]);
    let spine = sub(p[THORAX], p[PELVIS]);
    if norm(across) < 1e-4 || norm(spine) < 1e-4 {
        return None;
    }
    let x = normalize(across);
    let up = sub(spine, scale(x, dot(spine, x)));
    if norm(up) < 1e-4 {
        return None;
    }
    let y = normalize(up);
    Some([x, y, cross(x, y)])
}

/// `frame` transposed times `v`: a body-frame vector back to the world.
fn to_world(frame: &[V3; 3], v: V3) -> V3 {
    add(add(scale(frame[0], v[0]), scale(frame[1], v[1])), scale(frame[2], v[2]))
}

/// `base` with each limb flagged in `limbs` bent as `donor` bends it: every bone of the limb
/// keeps the base's length and takes the donor's direction in the body frame. The base unchanged
/// where either body frame is degenerate.
pub fn mix_limbs(base: &[V3; K], donor: &[V3; K], limbs: [bool; 4]) -> [V3; K] {
    let mut out = *base;
    for (limb, _) in LIMBS.iter().zip(limbs).filter(|(_, on)| *on) {
        let pair = if limb[0] == R_HIP || limb[0] == L_HIP { (L_HIP, R_HIP) } else { (L_SHOULDER, R_SHOULDER) };
        let (Some(fb), Some(fd)) = (body_frame(base, pair), body_frame(donor, pair)) else {
            continue;
        };
        for bone in limb.windows(2) {
            let (a, b) = (bone[0], bone[1]);
            let local = apply(&fd, normalize(sub(donor[b], donor[a])));
            out[b] = add(out[a], scale(to_world(&fb, local), norm(sub(base[b], base[a]))));
        }
    }
    out
}

/// `p` bent at the hips: the upper body ([`UPPER_BODY`]) turned by `angle` radians about the
/// line through the pelvis along the hips' axis, forward for a positive angle (the thorax moves
/// towards the body's front). Bones keep their lengths and the legs stay where they are. `p`
/// unchanged where its body frame is degenerate.
pub fn bend_trunk(p: &[V3; K], angle: f32) -> [V3; K] {
    let Some(frame) = body_frame(p, (L_HIP, R_HIP)) else {
        return *p;
    };
    // About the right-to-left axis, a positive turn takes up (the spine) towards forward.
    let rot = rotation(frame[0], angle);
    let mut out = *p;
    for j in UPPER_BODY {
        out[j] = rotate_about(&rot, p[PELVIS], p[j]);
    }
    out
}

/// The bone group of each body15 joint's bone (the bone from its parent), for [`scale_bones`]:
/// 0 hips, 1 thighs, 2 shins, 3 spine (pelvis to thorax), 4 head, 5 clavicles (thorax to
/// shoulder), 6 upper arms, 7 forearms; left and right share a group. The pelvis has none.
pub const BONE_GROUP: [usize; K] = [usize::MAX, 0, 1, 2, 0, 1, 2, 3, 4, 5, 6, 7, 5, 6, 7];

/// `p` with each bone (joint minus parent) scaled by its group's factor in `factors`, built from
/// the pelvis outwards, so every joint below a scaled bone moves with it and directions stay.
pub fn scale_bones(p: &[V3; K], factors: [f32; 8]) -> [V3; K] {
    let parents = potr3d_core::BODY15.parents;
    let mut out = *p;
    for j in 1..K {
        let a = parents[j] as usize;
        out[j] = add(out[a], scale(sub(p[j], p[a]), factors[BONE_GROUP[j]]));
    }
    out
}
