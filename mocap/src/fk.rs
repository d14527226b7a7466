//! Forward kinematics: world transforms and positions of every joint, frame by frame.
//!
//! Conventions (the usual BVH ones):
//! - column vectors, `world = parent_rotation * local + parent_translation`;
//! - a joint's local transform is a translation followed by a rotation: the joint sits at its
//!   translation in the parent's frame and its children are placed in its rotated frame;
//! - the rotation channels are in degrees and compose in the order they are listed, as
//!   intrinsic rotations: `Zrotation Xrotation Yrotation` gives `Rz * Rx * Ry`;
//! - the position channels form the translation wherever they are listed among the channels;
//!   whether they replace the `OFFSET` or add to it is [`OffsetMode`], an explicit choice
//!   because rigs disagree (see there).
//!
//! The math is done in `f64`: chains are short, but the Bandai root translations are several
//! metres in centimetres and `f32` would lose the last millimetre there.

use crate::bvh::{Bvh, Channel};

pub type Vec3 = [f64; 3];

/// A 3x3 matrix, row-major (`m[row][col]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mat3(pub [[f64; 3]; 3]);

impl Mat3 {
    pub const IDENTITY: Mat3 = Mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// Right-handed rotation by `degrees` about the X (axis 0), Y (1) or Z (2) axis.
    pub fn rotation(axis: usize, degrees: f64) -> Mat3 {
        let (s, c) = degrees.to_radians().sin_cos();
        match axis {
            0 => Mat3([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]),
            1 => Mat3([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]),
            _ => Mat3([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),
        }
    }

    pub fn mul(&self, other: &Mat3) -> Mat3 {
        let (a, b) = (&self.0, &other.0);
        let mut m = [[0.0; 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, cell) in row.iter_mut().enumerate() {
                *cell = a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c];
            }
        }
        Mat3(m)
    }

    pub fn apply(&self, v: Vec3) -> Vec3 {
        let m = &self.0;
        [
            m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
        ]
    }
}

/// A rigid transform: `p -> rotation * p + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    pub rotation: Mat3,
    pub translation: Vec3,
}

impl Transform {
    pub const IDENTITY: Transform = Transform { rotation: Mat3::IDENTITY, translation: [0.0; 3] };

    /// Maps a point given in this transform's local frame.
    pub fn apply(&self, local: Vec3) -> Vec3 {
        let r = self.rotation.apply(local);
        [r[0] + self.translation[0], r[1] + self.translation[1], r[2] + self.translation[2]]
    }

    /// `self * child`: the child's local transform expressed in this transform's parent frame.
    pub fn then(&self, child: &Transform) -> Transform {
        Transform { rotation: self.rotation.mul(&child.rotation), translation: self.apply(child.translation) }
    }
}

/// How a joint's position channels combine with its `OFFSET`.
///
/// The BVH format leaves this open, and rigs differ:
/// - the Bandai Namco files give every joint six channels whose positions hold the joint's whole
///   local translation (equal to its OFFSET for non-root joints): they must **replace** the
///   offset, or every bone comes out twice as long;
/// - most other exporters write positions on the root only, as a displacement from the root's
///   OFFSET (**add**). The CMU files here have a zero root OFFSET, so both readings agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OffsetMode {
    /// translation = OFFSET + positions (missing position channels count as 0).
    #[default]
    Add,
    /// Each position channel replaces that component of the OFFSET; components without a
    /// position channel keep the OFFSET value.
    Replace,
}

/// World positions of every joint (End Sites included) for every frame, in file units.
#[derive(Debug, Clone, PartialEq)]
pub struct Positions {
    joint_count: usize,
    data: Vec<[f32; 3]>,
}

impl Positions {
    pub fn joint_count(&self) -> usize {
        self.joint_count
    }
    pub fn frame_count(&self) -> usize {
        self.data.len().checked_div(self.joint_count).unwrap_or(0)
    }
    /// Positions of all joints in one frame, indexed like [`Bvh::joints`].
    ///
    /// # Panics
    /// If `frame >= frame_count()`.
    pub fn frame(&self, frame: usize) -> &[[f32; 3]] {
        &self.data[frame * self.joint_count..(frame + 1) * self.joint_count]
    }
}

impl Bvh {
    /// The local transform of `joint` in `frame` (relative to its parent).
    ///
    /// # Panics
    /// If `frame` or `joint` is out of range.
    pub fn local_transform(&self, frame: usize, joint: usize, mode: OffsetMode) -> Transform {
        let j = &self.joints()[joint];
        let values = &self.frame(frame)[j.first_channel..j.first_channel + j.channels.len()];
        let mut t: Vec3 = [j.offset[0] as f64, j.offset[1] as f64, j.offset[2] as f64];
        let mut r = Mat3::IDENTITY;
        for (&ch, &v) in j.channels.iter().zip(values) {
            let v = v as f64;
            match ch {
                Channel::Xposition | Channel::Yposition | Channel::Zposition => match mode {
                    OffsetMode::Add => t[ch.axis()] += v,
                    OffsetMode::Replace => t[ch.axis()] = v,
                },
                // Intrinsic order: each new rotation multiplies on the right.
                _ => r = r.mul(&Mat3::rotation(ch.axis(), v)),
            }
        }
        Transform { rotation: r, translation: t }
    }

    /// World transforms of every joint in one frame into `out` (resized to the joint count).
    /// A joint's transform places its own frame: its translation is the joint's world position.
    ///
    /// # Panics
    /// If `frame >= frame_count()`.
    pub fn world_transforms_into(&self, frame: usize, mode: OffsetMode, out: &mut Vec<Transform>) {
        out.clear();
        for (i, j) in self.joints().iter().enumerate() {
            let local = self.local_transform(frame, i, mode);
            // Parents precede children (the parser builds the list in pre-order).
            let world = match j.parent {
                Some(p) => out[p].then(&local),
                None => local,
            };
            out.push(world);
        }
    }

    /// World transforms of every joint in one frame.
    ///
    /// # Panics
    /// If `frame >= frame_count()`.
    pub fn world_transforms(&self, frame: usize, mode: OffsetMode) -> Vec<Transform> {
        let mut out = Vec::with_capacity(self.joints().len());
        self.world_transforms_into(frame, mode, &mut out);
        out
    }

    /// World positions of every joint in every frame, in the file's units and axes.
    pub fn world_positions(&self, mode: OffsetMode) -> Positions {
        let n = self.joints().len();
        let mut data = Vec::with_capacity(n * self.frame_count());
        let mut buf = Vec::with_capacity(n);
        for f in 0..self.frame_count() {
            self.world_transforms_into(f, mode, &mut buf);
            data.extend(buf.iter().map(|t| t.translation.map(|x| x as f32)));
        }
        Positions { joint_count: n, data }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f32; 3], b: [f32; 3]) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-5)
    }

    /// A root with the given channels and values, a child at (1, 0, 0) and its End Site at
    /// (1, 0, 0) from the child.
    fn chain(root_channels: &str, values: &str) -> Bvh {
        let n = root_channels.split_whitespace().count();
        let text = format!(
            "HIERARCHY\nROOT r\n{{\nOFFSET 0 0 0\nCHANNELS {n} {root_channels}\nJOINT c\n{{\nOFFSET 1 0 0\nCHANNELS 0\nEnd Site\n{{\nOFFSET 1 0 0\n}}\n}}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n{values}\n"
        );
        Bvh::parse(&text, "chain.bvh").unwrap()
    }

    #[test]
    fn known_rotation_gives_known_position() {
        // +90 degrees about Z turns +X into +Y (right-handed).
        let p = chain("Zrotation", "90").world_positions(OffsetMode::Add);
        assert!(close(p.frame(0)[0], [0.0, 0.0, 0.0]), "a joint's own rotation does not move it");
        assert!(close(p.frame(0)[1], [0.0, 1.0, 0.0]), "{:?}", p.frame(0));
        assert!(close(p.frame(0)[2], [0.0, 2.0, 0.0]), "End Site follows: {:?}", p.frame(0));
        // +90 about Y turns +X into -Z; about X leaves it alone.
        assert!(close(chain("Yrotation", "90").world_positions(OffsetMode::Add).frame(0)[1], [0.0, 0.0, -1.0]));
        assert!(close(chain("Xrotation", "90").world_positions(OffsetMode::Add).frame(0)[1], [1.0, 0.0, 0.0]));
    }

    #[test]
    fn rotations_compose_intrinsically_in_listed_order() {
        // "Xrotation Yrotation" = Rx * Ry: Ry(90) takes +X to -Z, then Rx(90) takes -Z to +Y.
        let xy = chain("Xrotation Yrotation", "90 90").world_positions(OffsetMode::Add);
        assert!(close(xy.frame(0)[1], [0.0, 1.0, 0.0]), "{:?}", xy.frame(0));
        // Negative control: the same angles listed the other way round ("Yrotation Xrotation" =
        // Ry * Rx) leave +X on -Z.
        let yx = chain("Yrotation Xrotation", "90 90").world_positions(OffsetMode::Add);
        assert!(close(yx.frame(0)[1], [0.0, 0.0, -1.0]), "{:?}", yx.frame(0));
        // Three channels: Rz * Rx * Ry against the product built by hand.
        let b = chain("Zrotation Xrotation Yrotation", "30 -50 70");
        let r = Mat3::rotation(2, 30.0).mul(&Mat3::rotation(0, -50.0)).mul(&Mat3::rotation(1, 70.0));
        let want = r.apply([1.0, 0.0, 0.0]).map(|x| x as f32);
        assert!(close(b.world_positions(OffsetMode::Add).frame(0)[1], want));
        assert_eq!(b.world_transforms(0, OffsetMode::Add)[0].rotation, r);
    }

    #[test]
    fn root_translation_then_rotation() {
        let p = chain("Xposition Yposition Zposition Zrotation", "10 20 30 90").world_positions(OffsetMode::Add);
        assert!(close(p.frame(0)[0], [10.0, 20.0, 30.0]));
        assert!(close(p.frame(0)[1], [10.0, 21.0, 30.0]));
        // Position channels listed after the rotation are still the translation.
        let q = chain("Zrotation Xposition Yposition Zposition", "90 10 20 30").world_positions(OffsetMode::Add);
        assert_eq!(p, q);
    }

    /// A root and a child whose own position channels hold `pos`, with OFFSET (3, 0, 0).
    fn positioned_child(channels: &str, pos: &str) -> Bvh {
        let n = channels.split_whitespace().count();
        let text = format!(
            "HIERARCHY\nROOT r\n{{\nOFFSET 0 0 0\nCHANNELS 1 Zrotation\nJOINT c\n{{\nOFFSET 3 0 0\nCHANNELS {n} {channels}\nEnd Site\n{{\nOFFSET 0 1 0\n}}\n}}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 {pos}\n"
        );
        Bvh::parse(&text, "pos.bvh").unwrap()
    }

    #[test]
    fn position_channels_on_a_non_root_joint_replace_or_add() {
        // Bandai-style: the channels repeat the OFFSET.
        let b = positioned_child("Xposition Yposition Zposition Zrotation Xrotation Yrotation", "3 0 0 0 0 0");
        let replace = b.world_positions(OffsetMode::Replace);
        let add = b.world_positions(OffsetMode::Add);
        assert!(close(replace.frame(0)[1], [3.0, 0.0, 0.0]));
        // The "add" reading doubles the bone: the failure the Bandai rig must avoid.
        assert!(close(add.frame(0)[1], [6.0, 0.0, 0.0]));
        // Replace is per component: a lone Yposition keeps the OFFSET's X.
        let y = positioned_child("Yposition", "2").world_positions(OffsetMode::Replace);
        assert!(close(y.frame(0)[1], [3.0, 2.0, 0.0]));
        let y = positioned_child("Yposition", "2").world_positions(OffsetMode::Add);
        assert!(close(y.frame(0)[1], [3.0, 2.0, 0.0]));
        // The child's own rotation turns its End Site, not itself.
        let r = positioned_child("Xposition Yposition Zposition Zrotation", "3 0 0 -90").world_positions(OffsetMode::Replace);
        assert!(close(r.frame(0)[1], [3.0, 0.0, 0.0]));
        assert!(close(r.frame(0)[2], [4.0, 0.0, 0.0]), "{:?}", r.frame(0));
    }

    #[test]
    fn world_positions_cover_every_frame() {
        let text = "HIERARCHY\nROOT r\n{\nOFFSET 1 0 0\nCHANNELS 1 Yposition\n}\nMOTION\nFrames: 3\nFrame Time: 0.1\n0\n1\n2\n";
        let b = Bvh::parse(text, "t.bvh").unwrap();
        let p = b.world_positions(OffsetMode::Add);
        assert_eq!((p.frame_count(), p.joint_count()), (3, 1));
        assert_eq!(p.frame(2)[0], [1.0, 2.0, 0.0]);
        assert_eq!(b.world_positions(OffsetMode::Replace).frame(2)[0], [1.0, 2.0, 0.0]);
    }
}
