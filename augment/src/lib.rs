//! POTR-3D's data engine: unlimited multi-person training clips composed from single-person
//! motion capture, seen by a sampled pinhole camera, with the ground plane, the view and
//! occlusion treated geometrically.
//!
//! A clip is made in this order (the paper and its appendix; see [`scene`]):
//! 1. pick N persons (1..=N_max) and a T-frame window of a motion for each; optional left-right
//!    flip and body-size scaling; a random azimuth;
//! 2. place them on one floor in front of a camera with sampled intrinsics and height;
//! 3. fit the ground plane to all ankle positions (basis b1, b2, normal n);
//! 4. PR: rotate each person about n through its mean root; GPT: shift everything along the
//!    camera z axis; GPR: tilt everything about b1; PT: translate each person along b1 and b2,
//!    clipped to the exact interval that keeps its roots in the image and all its joints in
//!    front of the camera;
//! 5. project; the sphere model marks occluded joints; occlusion noise and drops, detector jitter
//!    and detector-like confidences.
//!
//! Every random choice of clip `i` comes from `Rng::stream(seed, i)`: the same seed gives
//! bit-identical clips on any thread count.

pub mod dataset;
pub mod geometry;
pub mod group;
pub mod limbs;
pub mod occlusion;
pub mod scene;

use potr3d_core::camera::{ImageSize, Intrinsics};
use potr3d_core::rng::Rng;
use serde::{Deserialize, Serialize};

pub use scene::Scene;

/// Joints per person (body15).
pub const K: usize = 15;

/// One motion: body15 world positions in metres, Y up, at the engine's frame rate.
#[derive(Debug, Clone)]
pub struct Sequence {
    pub name: String,
    pub frames: Vec<[[f32; 3]; K]>,
}

#[derive(Debug, thiserror::Error)]
pub enum AugmentError {
    #[error("invalid augmentation config: {0}")]
    Config(String),
    #[error("no motion has {0} frames or more")]
    NoMotion(usize),
    #[error("clip {index}: no valid scene after {attempts} attempts (check the camera and distance ranges)")]
    NoValidScene { index: u64, attempts: usize },
}

/// Which augmentations are on (each can be switched off for ablations).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Switches {
    pub person_translation: bool,
    pub person_rotation: bool,
    pub ground_plane_translation: bool,
    pub ground_plane_rotation: bool,
    pub occlusion: bool,
    pub body_size: bool,
    pub flip: bool,
}

impl Default for Switches {
    fn default() -> Self {
        Switches {
            person_translation: true,
            person_rotation: true,
            ground_plane_translation: true,
            ground_plane_rotation: true,
            occlusion: true,
            body_size: true,
            flip: true,
        }
    }
}

/// What happens to a joint in one occlusion class: dropped (confidence 0, so masked) with
/// `drop`, else moved by Gaussian noise with `noise` probability and standard deviation `std`
/// in units of the joint's projected sphere radius.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcclusionRule {
    pub drop: f64,
    pub noise: f64,
    pub std: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Frames per clip.
    pub frames: usize,
    pub persons_min: usize,
    pub persons_max: usize,
    /// Image sizes (width, height) in pixels, one drawn per clip.
    pub image_sizes: Vec<[f32; 2]>,
    /// Focal length as a fraction of the image width.
    pub focal_over_width: [f32; 2],
    /// Principal point offset from the centre, as a fraction of each side.
    pub principal_jitter: f32,
    /// Camera height above the floor, metres.
    pub camera_height: [f32; 2],
    /// Initial depth of each person's mean root, metres (before GPT and PT).
    pub distance: [f32; 2],
    pub switches: Switches,
    /// PR: theta ~ U[-pr_max, pr_max] radians.
    pub pr_max: f32,
    /// GPT: gamma (metres along the camera z axis), one drawn uniformly.
    pub gpt_choices: Vec<f32>,
    /// GPR: phi (radians about b1), one drawn uniformly.
    pub gpr_choices: Vec<f32>,
    /// PT: alpha, beta ~ N(0, pt_std^2) metres along b1, b2.
    pub pt_std: f32,
    /// Body-size factor range.
    pub size_range: [f32; 2],
    pub flip_probability: f64,
    /// Radius of each joint's sphere, metres.
    pub sphere_radius: f32,
    pub occlusion_all: OcclusionRule,
    pub occlusion_self: OcclusionRule,
    pub occlusion_other: OcclusionRule,
    /// Gaussian detector jitter on every keypoint, pixels (standard deviation).
    pub jitter_px: f32,
    /// Detector-style hips: each 2D hip keypoint is projected from a point this far (metres,
    /// drawn per person and clip) outward of the hip joint along the line between the hips; the
    /// 3D targets stay the joints. 2D detectors place hips wider than motion capture's joint
    /// centres (0.23 m apart against the rigs' 0.13 m on the Pose2Sim trial). [0, 0] is off
    /// and draws nothing, so clips stay as they were.
    pub hip_spread: [f32; 2],
    /// Limb mixing ([`limbs`]): the probability that a person takes the bone directions of 1 to
    /// 4 of its limbs (a uniform non-empty subset) from another motion window, to cover poses
    /// the motion capture does not hold. 0 is off and draws nothing, so clips stay as they were.
    pub limb_mix: f64,
    /// Trunk bending ([`limbs::bend_trunk`]): the probability that a person's upper body is
    /// turned about the hips' axis by an angle drawn from `trunk_bend_range`, once per person
    /// and clip, before its limbs are mixed. 0 is off and draws nothing, so clips stay as they
    /// were.
    pub trunk_bend: f64,
    /// The trunk bend's angle range, radians, positive forward (within [-pi/2, pi/2]).
    pub trunk_bend_range: [f32; 2],
    /// Bone scaling ([`limbs::scale_bones`]): each of a person's eight bone groups scaled by a
    /// factor drawn from U[1 - b, 1 + b], once per person and clip, before the trunk is bent
    /// and limbs are mixed. 0 is off and draws nothing, so clips stay as they were.
    pub bone_scale: f32,
    /// Every joint at least this far in front of the camera, metres.
    pub min_depth: f32,
    /// Every root at most this far in front of the camera, metres (PT would otherwise be free to
    /// push a person towards the vanishing point of its direction).
    pub max_depth: f32,
    pub max_attempts: usize,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        use std::f32::consts::PI;
        AugmentConfig {
            frames: 27,
            persons_min: 1,
            persons_max: 3,
            image_sizes: vec![[1920.0, 1080.0], [1280.0, 720.0], [1080.0, 1080.0], [1080.0, 1920.0], [640.0, 480.0]],
            focal_over_width: [0.6, 1.3],
            principal_jitter: 0.02,
            camera_height: [0.8, 2.0],
            distance: [3.0, 8.0],
            switches: Switches::default(),
            pr_max: PI / 4.0,
            gpt_choices: vec![-1.0, 0.0, 1.5, 3.0],
            gpr_choices: vec![-PI / 6.0, 0.0, PI / 6.0],
            // People spread over the plane by metres, not tens of metres: with 6 m the quality
            // issue (#13) measured a median root depth of 7.4 m and people 62 px tall at the
            // 5th percentile, and the root loss, whose errors grow with depth, went there.
            pt_std: 3.0,
            // Relative to the training rigs, whose legs (hip to ankle) are 0.80 m: a stature of
            // 1.63 m by Winter's segment ratio (0.491 of the stature). 0.95 to 1.14 gives
            // statures of 1.55 to 1.86 m, mean 1.70 m and spread 5.5 % (adults of both sexes).
            // The depth the network learns from a 2D size is only as right as this prior.
            size_range: [0.95, 1.14],
            flip_probability: 0.5,
            sphere_radius: 0.14,
            // The released POTR-3D code's values.
            occlusion_all: OcclusionRule { drop: 0.0, noise: 0.2, std: 0.1 },
            occlusion_self: OcclusionRule { drop: 0.05, noise: 0.3, std: 0.2 },
            occlusion_other: OcclusionRule { drop: 0.5, noise: 1.0, std: 1.0 },
            jitter_px: 1.0,
            hip_spread: [0.0, 0.0],
            limb_mix: 0.0,
            trunk_bend: 0.0,
            // From 20 degrees back to 90 forward: a trunk's hip and spine flexion together.
            trunk_bend_range: [-0.35, 1.57],
            bone_scale: 0.0,
            min_depth: 0.5,
            max_depth: 30.0,
            max_attempts: 50,
        }
    }
}

impl AugmentConfig {
    pub fn validate(&self) -> Result<(), AugmentError> {
        let bad = |m: String| Err(AugmentError::Config(m));
        let range_ok = |r: [f32; 2]| r[0].is_finite() && r[1].is_finite() && r[0] <= r[1];
        if self.frames == 0 || self.frames > 4096 {
            return bad(format!("frames must be in 1..=4096, found {}", self.frames));
        }
        if self.persons_min == 0 || self.persons_min > self.persons_max || self.persons_max > 64 {
            return bad(format!("persons must satisfy 1 <= min <= max <= 64, found {}..={}", self.persons_min, self.persons_max));
        }
        if self.image_sizes.is_empty()
            || self.image_sizes.iter().any(|s| !(s[0] >= 16.0 && s[1] >= 16.0 && s[0] <= 100_000.0 && s[1] <= 100_000.0))
        {
            return bad("image_sizes must list sizes of at least 16 x 16 pixels".into());
        }
        for (name, r, min) in [
            ("focal_over_width", self.focal_over_width, 0.05),
            ("camera_height", self.camera_height, -10.0),
            ("distance", self.distance, 0.5),
            ("size_range", self.size_range, 0.1),
        ] {
            if !range_ok(r) || r[0] < min {
                return bad(format!("{name} must be an increasing range with lower end at least {min}, found {r:?}"));
            }
        }
        if self.gpt_choices.is_empty() || self.gpr_choices.is_empty() {
            return bad("gpt_choices and gpr_choices must not be empty (use [0.0] for none)".into());
        }
        for rule in [self.occlusion_all, self.occlusion_self, self.occlusion_other] {
            if ![rule.drop, rule.noise].iter().all(|p| (0.0..=1.0).contains(p)) || !(rule.std >= 0.0) {
                return bad(format!("occlusion rule {rule:?}: probabilities in [0, 1], std >= 0"));
            }
        }
        if !(self.sphere_radius > 0.0 && self.jitter_px >= 0.0 && self.pt_std >= 0.0 && self.min_depth > 0.0 && self.pr_max >= 0.0) {
            return bad("sphere_radius, min_depth must be positive; jitter_px, pt_std, pr_max non-negative".into());
        }
        if !(self.max_depth > self.distance[1] && self.max_depth.is_finite()) {
            return bad(format!("max_depth must exceed the largest initial distance {}", self.distance[1]));
        }
        if !(self.hip_spread[0] >= 0.0 && self.hip_spread[0] <= self.hip_spread[1] && self.hip_spread[1] <= 0.2) {
            return bad(format!("hip_spread must be 0 <= low <= high <= 0.2 m, found {:?}", self.hip_spread));
        }
        if !(0.0..=1.0).contains(&self.flip_probability)
            || !(0.0..=1.0).contains(&self.limb_mix)
            || !(0.0..=1.0).contains(&self.trunk_bend)
            || self.max_attempts == 0
        {
            return bad("flip_probability, limb_mix and trunk_bend in [0, 1], and max_attempts >= 1".into());
        }
        if !(0.0..=0.5).contains(&self.bone_scale) {
            return bad(format!("bone_scale must be in [0, 0.5], found {}", self.bone_scale));
        }
        let half_turn = std::f32::consts::FRAC_PI_2 + 1e-3;
        if !(range_ok(self.trunk_bend_range) && self.trunk_bend_range[0] >= -half_turn && self.trunk_bend_range[1] <= half_turn) {
            return bad(format!("trunk_bend_range must be an increasing range within [-pi/2, pi/2], found {:?}", self.trunk_bend_range));
        }
        Ok(())
    }
}

/// What happened to a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum Visibility {
    Visible = 0,
    /// Behind another joint of the same person.
    SelfOccluded = 1,
    /// Behind a joint of another person.
    OccludedByOther = 2,
}

/// The augmentation choices of one person, kept for inspection and tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PersonRecord {
    pub source: String,
    pub start_frame: usize,
    pub flipped: bool,
    pub size: f32,
    pub azimuth: f32,
    pub theta: f32,
    pub alpha: f32,
    pub beta: f32,
    /// Where the limbs came from when the person was limb-mixed (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limb_donor: Option<limbs::LimbDonor>,
    /// The trunk bend's angle, radians, when the person was bent (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trunk_bend: Option<f32>,
    /// The bone groups' factors ([`limbs::BONE_GROUP`]) when bones were scaled (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bone_scales: Option<[f32; 8]>,
}

/// One training clip, slots beyond `persons` empty (confidence 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub index: u64,
    pub t: usize,
    /// Person slots (= persons_max of the config).
    pub n: usize,
    /// Filled slots, the first `persons`.
    pub persons: usize,
    pub image: ImageSize,
    pub intrinsics: Intrinsics,
    /// [T, N, K, 2] pixels as a detector would give them.
    pub keypoints: Vec<f32>,
    /// [T, N, K]; 0 = dropped (masked).
    pub confidence: Vec<f32>,
    /// [T, N, K, 3] metres, camera space: the 3D targets.
    pub joints_cam: Vec<f32>,
    /// [T, N, K] occlusion class.
    pub visibility: Vec<Visibility>,
    /// [T, N, K] true where any noise (occlusion noise or jitter) moved the keypoint.
    pub perturbed: Vec<bool>,
    pub camera_height: f32,
    pub gamma: f32,
    pub phi: f32,
    pub people: Vec<PersonRecord>,
    /// The fitted ground plane after GPT and GPR (camera space).
    pub plane: geometry::Plane,
}

impl Clip {
    pub fn joint(&self, t: usize, n: usize, k: usize) -> [f32; 3] {
        let i = ((t * self.n + n) * K + k) * 3;
        [self.joints_cam[i], self.joints_cam[i + 1], self.joints_cam[i + 2]]
    }
    pub fn keypoint(&self, t: usize, n: usize, k: usize) -> [f32; 2] {
        let i = ((t * self.n + n) * K + k) * 2;
        [self.keypoints[i], self.keypoints[i + 1]]
    }
    pub fn index_of(&self, t: usize, n: usize, k: usize) -> usize {
        (t * self.n + n) * K + k
    }
}

/// Makes clips from a set of motions.
pub struct Generator {
    cfg: AugmentConfig,
    seqs: Vec<Sequence>,
    /// Cumulative count of T-frame windows, to draw windows uniformly over all motions.
    windows: Vec<u64>,
    seed: u64,
}

impl Generator {
    pub fn new(cfg: AugmentConfig, seqs: Vec<Sequence>, seed: u64) -> Result<Self, AugmentError> {
        cfg.validate()?;
        let seqs: Vec<Sequence> = seqs.into_iter().filter(|s| s.frames.len() >= cfg.frames).collect();
        if seqs.is_empty() {
            return Err(AugmentError::NoMotion(cfg.frames));
        }
        let mut total = 0u64;
        let windows = seqs
            .iter()
            .map(|s| {
                total += (s.frames.len() - cfg.frames + 1) as u64;
                total
            })
            .collect();
        Ok(Generator { cfg, seqs, windows, seed })
    }

    pub fn config(&self) -> &AugmentConfig {
        &self.cfg
    }

    pub fn sequences(&self) -> &[Sequence] {
        &self.seqs
    }

    /// A uniformly drawn T-frame window over all motions: (sequence, start frame).
    fn draw_window(&self, rng: &mut Rng) -> (usize, usize) {
        let total = *self.windows.last().expect("at least one motion");
        let w = (rng.uniform() * total as f64) as u64;
        let w = w.min(total - 1);
        let s = self.windows.partition_point(|&c| c <= w);
        let before = if s == 0 { 0 } else { self.windows[s - 1] };
        (s, (w - before) as usize)
    }

    /// A limb donor for one person: with probability `limb_mix`, a window and a non-empty set
    /// of limbs. Draws nothing when limb mixing is off.
    fn draw_donor(&self, rng: &mut Rng) -> Option<limbs::LimbPick> {
        if self.cfg.limb_mix <= 0.0 || !rng.bernoulli(self.cfg.limb_mix) {
            return None;
        }
        let (seq, start) = self.draw_window(rng);
        let mask = 1 + rng.below(15);
        Some(limbs::LimbPick { seq, start, limbs: std::array::from_fn(|i| mask & (1 << i) != 0) })
    }

    /// A trunk bend angle for one person: with probability `trunk_bend`, one drawn from
    /// `trunk_bend_range`. Draws nothing when trunk bending is off.
    fn draw_bend(&self, rng: &mut Rng) -> Option<f32> {
        if self.cfg.trunk_bend <= 0.0 || !rng.bernoulli(self.cfg.trunk_bend) {
            return None;
        }
        let [lo, hi] = self.cfg.trunk_bend_range;
        Some(rng.range(lo as f64, hi as f64) as f32)
    }

    /// Bone factors for one person, each from U[1 - b, 1 + b]. Draws nothing when bone scaling
    /// is off.
    fn draw_bone_scales(&self, rng: &mut Rng) -> Option<[f32; 8]> {
        let b = self.cfg.bone_scale as f64;
        if b <= 0.0 {
            return None;
        }
        Some(std::array::from_fn(|_| rng.range(1.0 - b, 1.0 + b) as f32))
    }

    /// Clip number `index` of this generator's endless stream.
    pub fn clip(&self, index: u64) -> Result<Clip, AugmentError> {
        let mut rng = Rng::stream(self.seed, index);
        for _ in 0..self.cfg.max_attempts {
            let n = self.cfg.persons_min + rng.below(self.cfg.persons_max - self.cfg.persons_min + 1);
            let picks: Vec<(usize, usize)> = (0..n).map(|_| self.draw_window(&mut rng)).collect();
            let donors: Vec<Option<limbs::LimbPick>> = (0..n).map(|_| self.draw_donor(&mut rng)).collect();
            let bends: Vec<Option<f32>> = (0..n).map(|_| self.draw_bend(&mut rng)).collect();
            let bones: Vec<Option<[f32; 8]>> = (0..n).map(|_| self.draw_bone_scales(&mut rng)).collect();
            let edits = scene::PoseEdits { donors: &donors, bends: &bends, bones: &bones };
            if let Some(scene) = Scene::compose(&self.cfg, &self.seqs, &picks, edits, &mut rng) {
                return Ok(occlusion::observe(&self.cfg, scene, index, &mut rng));
            }
        }
        Err(AugmentError::NoValidScene { index, attempts: self.cfg.max_attempts })
    }

    /// Clips `start..start + count`, made on `threads` threads; identical for any thread count.
    pub fn clips(&self, start: u64, count: usize, threads: usize) -> Result<Vec<Clip>, AugmentError> {
        let threads = threads.clamp(1, count.max(1));
        let per = count.div_ceil(threads);
        let results: Vec<Result<Vec<Clip>, AugmentError>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|w| {
                    let lo = (w * per).min(count);
                    let hi = ((w + 1) * per).min(count);
                    s.spawn(move || (lo..hi).map(|i| self.clip(start + i as u64)).collect::<Result<Vec<_>, _>>())
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("generator thread")).collect()
        });
        let mut out = Vec::with_capacity(count);
        for r in results {
            out.extend(r?);
        }
        Ok(out)
    }
}

/// `potr3d.augmented.v1`: generated clips as `potr3d.tracks2d.v1` inputs with their 3D truth,
/// so anyone can inspect what the model trains on.
pub mod export {
    use super::*;
    use potr3d_core::formats::{Frame2d, Person2d, Tracks2dFile, TRACKS2D_FORMAT};
    use potr3d_core::skeleton::Layout;

    pub const AUGMENTED_FORMAT: &str = "potr3d.augmented.v1";

    #[derive(Debug, Clone, Serialize, Deserialize)]
    pub struct AugmentedFile {
        pub format: String,
        pub seed: u64,
        pub config: AugmentConfig,
        pub clips: Vec<AugmentedClip>,
    }

    #[derive(Debug, Clone, Serialize, Deserialize)]
    pub struct AugmentedClip {
        pub index: u64,
        /// The 2D input; person `id` is slot + 1.
        pub tracks: Tracks2dFile,
        pub truth: Vec<TruthFrame>,
        pub camera_height: f32,
        pub gamma: f32,
        pub phi: f32,
        pub people: Vec<PersonRecord>,
    }

    #[derive(Debug, Clone, Serialize, Deserialize)]
    pub struct TruthFrame {
        pub frame: u64,
        pub people: Vec<TruthPerson>,
    }

    #[derive(Debug, Clone, Serialize, Deserialize)]
    pub struct TruthPerson {
        pub id: i64,
        /// Camera space, metres (x right, y down, z forward).
        pub joints: Vec<[f32; 3]>,
        pub visibility: Vec<Visibility>,
        /// True where noise moved the 2D keypoint.
        pub perturbed: Vec<bool>,
    }

    pub fn to_file(clips: &[Clip], cfg: &AugmentConfig, seed: u64) -> AugmentedFile {
        let clips = clips
            .iter()
            .map(|c| {
                let frames = (0..c.t)
                    .map(|t| Frame2d {
                        frame: t as u64,
                        people: (0..c.persons)
                            .map(|n| Person2d {
                                id: n as i64 + 1,
                                keypoints: (0..K)
                                    .map(|k| {
                                        let kp = c.keypoint(t, n, k);
                                        [kp[0], kp[1], c.confidence[c.index_of(t, n, k)]]
                                    })
                                    .collect(),
                            })
                            .collect(),
                    })
                    .collect();
                let truth = (0..c.t)
                    .map(|t| TruthFrame {
                        frame: t as u64,
                        people: (0..c.persons)
                            .map(|n| TruthPerson {
                                id: n as i64 + 1,
                                joints: (0..K).map(|k| c.joint(t, n, k)).collect(),
                                visibility: (0..K).map(|k| c.visibility[c.index_of(t, n, k)]).collect(),
                                perturbed: (0..K).map(|k| c.perturbed[c.index_of(t, n, k)]).collect(),
                            })
                            .collect(),
                    })
                    .collect();
                AugmentedClip {
                    index: c.index,
                    tracks: Tracks2dFile {
                        format: TRACKS2D_FORMAT.into(),
                        image: c.image,
                        camera: Some(c.intrinsics),
                        fps: Some(30.0),
                        layout: Layout::Body15,
                        frames,
                    },
                    truth,
                    camera_height: c.camera_height,
                    gamma: c.gamma,
                    phi: c.phi,
                    people: c.people.clone(),
                }
            })
            .collect();
        AugmentedFile { format: AUGMENTED_FORMAT.into(), seed, config: cfg.clone(), clips }
    }
}

/// The endless stream of clips `start, start + 1, ...`, made `chunk` at a time on `threads`
/// threads. The clips are the same whatever `threads` and `chunk` are.
pub struct ClipStream<'a> {
    generator: &'a Generator,
    next: u64,
    threads: usize,
    chunk: usize,
    buffer: std::collections::VecDeque<Clip>,
}

impl Generator {
    pub fn stream(&self, start: u64, threads: usize, chunk: usize) -> ClipStream<'_> {
        ClipStream { generator: self, next: start, threads, chunk: chunk.max(1), buffer: Default::default() }
    }
}

impl Iterator for ClipStream<'_> {
    type Item = Result<Clip, AugmentError>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.buffer.is_empty() {
            match self.generator.clips(self.next, self.chunk, self.threads) {
                Ok(clips) => {
                    self.next += clips.len() as u64;
                    self.buffer.extend(clips);
                }
                Err(e) => return Some(Err(e)),
            }
        }
        self.buffer.pop_front().map(Ok)
    }
}
