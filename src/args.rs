//! The typed values of the command line's options (`clap::ValueEnum`) and what each means to
//! the libraries.

use clap::ValueEnum;
use potr3d_runtime::{BoneFitUse, BonePasses, LensUse, TooManyPersons};

#[derive(Clone, Copy, ValueEnum)]
pub enum ProtocolArg {
    /// Clips of the validation split of the training data.
    Val,
    /// The validation motions seen from cameras outside the training ranges.
    UnseenViews,
    /// The real two-person interactions of data/holdout/cmu-pairs.
    Holdout,
}

impl From<ProtocolArg> for potr3d_eval::Protocol {
    fn from(p: ProtocolArg) -> Self {
        match p {
            ProtocolArg::Val => potr3d_eval::Protocol::Val,
            ProtocolArg::UnseenViews => potr3d_eval::Protocol::UnseenViews,
            ProtocolArg::Holdout => potr3d_eval::Protocol::Holdout,
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// potr3d.tracks2d.v1.
    Tracks2d,
    /// COCO keypoint results.
    Coco,
    /// AlphaPose results (COCO-17, Halpe-26, Halpe-136, COCO-WholeBody).
    Alphapose,
    /// MMPose predictions (--save-predictions).
    Mmpose,
    /// An OpenPose folder written with the BODY_25 model.
    OpenposeBody25,
    /// An OpenPose folder written with the BODY_25B model.
    OpenposeBody25b,
    /// An OpenPose folder written with the COCO (18 points) model.
    OpenposeCoco18,
}

impl From<FormatArg> for potr3d_track::input::Format {
    fn from(f: FormatArg) -> Self {
        use potr3d_core::formats::OpenPoseLayout as L;
        match f {
            FormatArg::Tracks2d => potr3d_track::input::Format::Reader("tracks2d"),
            FormatArg::Coco => potr3d_track::input::Format::Reader("coco"),
            FormatArg::Alphapose => potr3d_track::input::Format::Reader("alphapose"),
            FormatArg::Mmpose => potr3d_track::input::Format::Reader("mmpose"),
            FormatArg::OpenposeBody25 => potr3d_track::input::Format::OpenPose(L::Body25),
            FormatArg::OpenposeBody25b => potr3d_track::input::Format::OpenPose(L::Body25B),
            FormatArg::OpenposeCoco18 => potr3d_track::input::Format::OpenPose(L::Coco18),
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InitArg {
    /// Seeded random weights (--seed).
    Random,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum TooManyArg {
    /// Lift everyone, in groups of at most N_max persons, nearby persons together.
    Group,
    /// Refuse the input, naming the frames and ids.
    Refuse,
    /// Keep the N_max most confident persons of each clip.
    KeepMostConfident,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum BoneFitArg {
    /// Where the input is a detector's COCO-17 joints, moved to the rigs' for the model: each
    /// clip's persons redrawn with the bone lengths their 2D shows, on the detector's joints.
    Detector,
    /// On every input, body15 files included.
    Always,
    /// Never: the lifter's own bone lengths.
    Off,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum BonePassesArg {
    /// One pass through the network; its output redrawn with the lengths the 2D shows.
    One,
    /// A second pass reads the 2D on the lifter's own proportions; twice the network's time.
    Two,
}

impl From<BonePassesArg> for BonePasses {
    fn from(b: BonePassesArg) -> Self {
        match b {
            BonePassesArg::One => BonePasses::One,
            BonePassesArg::Two => BonePasses::Two,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum LensArg {
    /// A camera outside the focal lengths the model was trained on is shown to it as the same
    /// rays through the focal length in their middle.
    TrainingRange,
    /// The camera as given.
    AsGiven,
}

impl From<LensArg> for LensUse {
    fn from(l: LensArg) -> Self {
        match l {
            LensArg::TrainingRange => LensUse::TrainingRange,
            LensArg::AsGiven => LensUse::AsGiven,
        }
    }
}

impl From<BoneFitArg> for BoneFitUse {
    fn from(b: BoneFitArg) -> Self {
        match b {
            BoneFitArg::Detector => BoneFitUse::Detector,
            BoneFitArg::Always => BoneFitUse::Always,
            BoneFitArg::Off => BoneFitUse::Off,
        }
    }
}

impl From<TooManyArg> for TooManyPersons {
    fn from(t: TooManyArg) -> Self {
        match t {
            TooManyArg::Group => TooManyPersons::Group,
            TooManyArg::Refuse => TooManyPersons::Refuse,
            TooManyArg::KeepMostConfident => TooManyPersons::KeepMostConfident,
        }
    }
}

/// `potr3d eval --lens [DRAWN,]SHOWN`: one or two focal lengths over the image width, each
/// positive and finite.
pub fn parse_eval_lens(s: &str) -> Result<potr3d_eval::EvalLens, String> {
    let bad = || format!("expected [DRAWN,]SHOWN, positive focal lengths over the image width, found {s:?}");
    let v: Vec<f32> = s.split(',').map(|x| x.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|_| bad())?;
    if !v.iter().all(|x| x.is_finite() && *x > 0.0) {
        return Err(bad());
    }
    match v[..] {
        [shown] => Ok(potr3d_eval::EvalLens { drawn: None, shown }),
        [drawn, shown] => Ok(potr3d_eval::EvalLens { drawn: Some(drawn), shown }),
        _ => Err(bad()),
    }
}
