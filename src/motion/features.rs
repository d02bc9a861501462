//! Motion features: the per-frame vector the diffusion model learns, in the style of HumanML3D (263
//! values for 22 body joints) plus the paper's hand representation (wrist and finger rotations in a
//! world-aligned frame, so trunk errors do not spread into the fingers), for both hands.
//!
//! ## Layout (461 values per frame)
//! | range | size | what |
//! |---|---|---|
//! | `ROOT_ANG_VEL` 0 | 1 | heading change since the previous frame (rad/frame, about +Y) |
//! | `ROOT_LIN_VEL` 1..3 | 2 | pelvis planar displacement since the previous frame, in the current heading frame (x, z; m/frame) |
//! | `ROOT_HEIGHT` 3 | 1 | pelvis height (m) |
//! | `LOCAL_POS` 4..67 | 63 | joints 1..21: position relative to the pelvis' floor projection, rotated into the heading frame; y is the height above the floor |
//! | `ROT6D` 67..199 | 132 | 6D rotations: the pelvis relative to the heading frame, then joints 1..21 relative to their parents |
//! | `JOINT_VEL` 199..265 | 66 | joints 0..21: displacement since the previous frame, in the heading frame (m/frame) |
//! | `FOOT_CONTACT` 265..269 | 4 | left ankle, left foot, right ankle, right foot in contact (0/1) |
//! | `LEFT_HAND` 269..365 | 96 | left wrist + 15 fingers: 6D rotations relative to the heading frame (not the parent) |
//! | `RIGHT_HAND` 365..461 | 96 | the same for the right hand |
//!
//! The heading is the yaw of the pelvis' forward (+Z) axis. Frame 0's velocities are zero: a
//! decoder starts from a given [`RootState`] and integrates frames 1.. from it, so any window of a
//! longer encoding decodes exactly from the root state of its first frame.
//!
//! One deviation from HumanML3D: its rotation block holds 21 joints and loses the pelvis' pitch and
//! roll; ours holds the pelvis too (6 more values) so decoding to rotations is exact.

use std::ops::Range;

use bevy::math::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::motion::clip::{ActionLabel, FPS, MotionClip};
use crate::skeleton::rotation::{heading_of, quat_from_6d, quat_to_6d, wrap_angle};
use crate::skeleton::{
    BODY_JOINTS, FINGER_JOINTS_PER_HAND, Hand, JOINT_COUNT, LEFT_ANKLE, LEFT_FOOT, PARENTS, PELVIS, Pose, RIGHT_ANKLE,
    RIGHT_FOOT, Skeleton,
};

/// Heading change since the previous frame (rad/frame, about +Y; 0 at frame 0).
pub const ROOT_ANG_VEL: usize = 0;
/// Pelvis planar displacement since the previous frame in the current heading frame (x, z; m/frame).
pub const ROOT_LIN_VEL: Range<usize> = 1..3;
/// Pelvis height above the floor (m).
pub const ROOT_HEIGHT: usize = 3;
/// Joints 1..21: position relative to the pelvis' floor projection in the heading frame (3 each, m).
pub const LOCAL_POS: Range<usize> = 4..67;
/// 6D rotations: the pelvis relative to the heading frame, then joints 1..21 relative to their parents.
pub const ROT6D: Range<usize> = 67..199;
/// Joints 0..21: displacement since the previous frame in the heading frame (3 each, m/frame).
pub const JOINT_VEL: Range<usize> = 199..265;
/// Contact flags (0 or 1) of the [`CONTACT_JOINTS`]: left ankle, left foot, right ankle, right foot.
pub const FOOT_CONTACT: Range<usize> = 265..269;
/// Left wrist and its 15 fingers: 6D rotations relative to the heading frame.
pub const LEFT_HAND: Range<usize> = 269..365;
/// Right wrist and its 15 fingers: 6D rotations relative to the heading frame.
pub const RIGHT_HAND: Range<usize> = 365..461;
/// Values per frame.
pub const FEATURE_DIM: usize = 461;
/// Values per hand block: wrist plus 15 fingers, 6D each.
pub const HAND_DIM: usize = (1 + FINGER_JOINTS_PER_HAND) * 6;

/// The feature columns of one hand.
pub fn hand_range(hand: Hand) -> Range<usize> {
    match hand {
        Hand::Left => LEFT_HAND,
        Hand::Right => RIGHT_HAND,
    }
}

/// The joints whose contact flags are stored, in feature order.
pub const CONTACT_JOINTS: [usize; 4] = [LEFT_ANKLE, LEFT_FOOT, RIGHT_ANKLE, RIGHT_FOOT];
/// A foot joint counts as in contact below this height above the floor (ankle, ball)...
pub const CONTACT_HEIGHT: [f32; 2] = [0.12, 0.06];
/// ... while moving slower than this (m/s).
pub const CONTACT_SPEED: f32 = 0.3;

/// Where and which way the character stands at the first frame of an encoding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RootState {
    /// Pelvis floor position (x, z).
    pub position: [f32; 2],
    /// Heading (rad, 0 faces +Z).
    pub heading: f32,
}

/// Feature vectors of a clip: `frames x FEATURE_DIM`, frame-major, plus the root state of frame 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionFeatures {
    /// Pelvis floor position and heading at frame 0, where decoding starts integrating the velocities.
    pub start: RootState,
    /// `frames x FEATURE_DIM` raw (not normalised) values, frame-major.
    pub data: Vec<f32>,
}

impl MotionFeatures {
    /// Number of frames (`data.len() / FEATURE_DIM`).
    pub fn frame_count(&self) -> usize {
        self.data.len() / FEATURE_DIM
    }

    /// The [`FEATURE_DIM`] values of frame `f`; panics if `f` is out of range.
    pub fn frame(&self, f: usize) -> &[f32] {
        &self.data[f * FEATURE_DIM..(f + 1) * FEATURE_DIM]
    }
}

fn heading_rotation(heading: f32) -> Quat {
    Quat::from_rotation_y(heading)
}

/// Encodes a clip of the given skeleton into features.
pub fn encode_clip(clip: &MotionClip, skeleton: &Skeleton) -> MotionFeatures {
    let n = clip.frame_count();
    // Forward kinematics once per frame; every block below reads these.
    let mut positions = vec![Vec3::ZERO; n * JOINT_COUNT];
    let mut rotations = vec![Quat::IDENTITY; n * JOINT_COUNT];
    for f in 0..n {
        let pose = Pose { root_translation: clip.root_translations[f], local_rotations: clip.rotations(f).to_vec() };
        let range = f * JOINT_COUNT..(f + 1) * JOINT_COUNT;
        skeleton.forward_kinematics_into(&pose, &mut positions[range.clone()], &mut rotations[range]);
    }
    let pos = |f: usize, j: usize| positions[f * JOINT_COUNT + j];
    let rot = |f: usize, j: usize| rotations[f * JOINT_COUNT + j];
    let heading = |f: usize| heading_of(rot(f, PELVIS));
    let mut data = vec![0.0f32; n * FEATURE_DIM];
    let mut start = RootState::default();
    for f in 0..n {
        let h = heading(f);
        let to_heading = heading_rotation(h).inverse();
        let root = pos(f, PELVIS);
        let out = &mut data[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
        if f == 0 {
            start = RootState { position: [root.x, root.z], heading: h };
        } else {
            out[ROOT_ANG_VEL] = wrap_angle(h - heading(f - 1));
            let d = to_heading * (root - pos(f - 1, PELVIS));
            out[ROOT_LIN_VEL.start] = d.x;
            out[ROOT_LIN_VEL.start + 1] = d.z;
        }
        out[ROOT_HEIGHT] = root.y;
        for j in 1..BODY_JOINTS {
            let local = to_heading * (pos(f, j) - Vec3::new(root.x, 0.0, root.z));
            out[LOCAL_POS.start + (j - 1) * 3..][..3].copy_from_slice(&local.to_array());
        }
        out[ROT6D.start..ROT6D.start + 6].copy_from_slice(&quat_to_6d(to_heading * rot(f, PELVIS)));
        let local_rotations = clip.rotations(f);
        for j in 1..BODY_JOINTS {
            out[ROT6D.start + j * 6..][..6].copy_from_slice(&quat_to_6d(local_rotations[j]));
        }
        if f > 0 {
            for j in 0..BODY_JOINTS {
                let v = to_heading * (pos(f, j) - pos(f - 1, j));
                out[JOINT_VEL.start + j * 3..][..3].copy_from_slice(&v.to_array());
            }
        }
        for (k, &j) in CONTACT_JOINTS.iter().enumerate() {
            // Speed over the neighbouring frames, so the first frame gets a value too.
            let speed = if n < 2 {
                0.0
            } else {
                let (a, b) = if f == 0 { (0, 1) } else { (f - 1, f) };
                (pos(b, j) - pos(a, j)).length() * clip.fps
            };
            let low = pos(f, j).y < CONTACT_HEIGHT[k % 2];
            out[FOOT_CONTACT.start + k] = if low && speed < CONTACT_SPEED { 1.0 } else { 0.0 };
        }
        for hand in Hand::BOTH {
            let range = hand_range(hand);
            let joints = std::iter::once(hand.wrist()).chain(hand.fingers());
            for (k, j) in joints.enumerate() {
                out[range.start + k * 6..][..6].copy_from_slice(&quat_to_6d(to_heading * rot(f, j)));
            }
        }
    }
    MotionFeatures { start, data }
}

/// Integrates the root: per frame, the pelvis floor position and heading.
fn integrate_root(features: &MotionFeatures) -> Vec<(Vec3, f32)> {
    let n = features.frame_count();
    let mut out = Vec::with_capacity(n);
    let mut heading = features.start.heading;
    let mut pos = Vec3::new(features.start.position[0], 0.0, features.start.position[1]);
    for f in 0..n {
        let x = features.frame(f);
        if f > 0 {
            heading += x[ROOT_ANG_VEL];
            let v = Vec3::new(x[ROOT_LIN_VEL.start], 0.0, x[ROOT_LIN_VEL.start + 1]);
            pos += heading_rotation(heading) * v;
        }
        out.push((pos, heading));
    }
    out
}

/// Decodes joint positions straight from the position block (body) and the hand rotation blocks
/// (fingers), without using the body rotations: `frames x JOINT_COUNT` world positions.
pub fn decode_positions(features: &MotionFeatures, skeleton: &Skeleton) -> Vec<Vec3> {
    let roots = integrate_root(features);
    let mut out = vec![Vec3::ZERO; roots.len() * JOINT_COUNT];
    let mut world_rot = [Quat::IDENTITY; JOINT_COUNT];
    for (f, (root, heading)) in roots.iter().enumerate() {
        let x = features.frame(f);
        let h = heading_rotation(*heading);
        let p = &mut out[f * JOINT_COUNT..(f + 1) * JOINT_COUNT];
        p[PELVIS] = Vec3::new(root.x, x[ROOT_HEIGHT], root.z);
        for j in 1..BODY_JOINTS {
            let l = Vec3::from_slice(&x[LOCAL_POS.start + (j - 1) * 3..][..3]);
            p[j] = h * l + *root;
        }
        for hand in Hand::BOTH {
            let range = hand_range(hand);
            let joints = std::iter::once(hand.wrist()).chain(hand.fingers());
            for (k, j) in joints.enumerate() {
                world_rot[j] = h * quat_from_6d(&x[range.start + k * 6..][..6]);
            }
            for j in hand.fingers() {
                let parent = PARENTS[j].expect("fingers have parents");
                p[j] = p[parent] + world_rot[parent] * skeleton.offsets[j];
            }
        }
    }
    out
}

/// Decodes features into a clip (local rotations + root translation). Body rotations come from the
/// rotation block; finger rotations from the hand blocks, made local to the wrist that the body
/// chain produces. Labels are set to `label`.
pub fn decode_clip(features: &MotionFeatures, label: ActionLabel) -> MotionClip {
    let roots = integrate_root(features);
    let mut poses = Vec::with_capacity(roots.len());
    let mut world = vec![Quat::IDENTITY; JOINT_COUNT];
    for (f, (root, heading)) in roots.iter().enumerate() {
        let x = features.frame(f);
        let h = heading_rotation(*heading);
        let mut local = vec![Quat::IDENTITY; JOINT_COUNT];
        local[PELVIS] = (h * quat_from_6d(&x[ROT6D.start..ROT6D.start + 6])).normalize();
        for j in 1..BODY_JOINTS {
            local[j] = quat_from_6d(&x[ROT6D.start + j * 6..][..6]);
        }
        for j in 0..BODY_JOINTS {
            world[j] = match PARENTS[j] {
                Some(p) => world[p] * local[j],
                None => local[j],
            };
        }
        for hand in Hand::BOTH {
            let range = hand_range(hand);
            for (k, j) in hand.fingers().enumerate() {
                let w = h * quat_from_6d(&x[range.start + (k + 1) * 6..][..6]);
                let parent = PARENTS[j].expect("fingers have parents");
                local[j] = (world[parent].inverse() * w).normalize();
                world[j] = w;
            }
        }
        poses.push(Pose { root_translation: Vec3::new(root.x, x[ROOT_HEIGHT], root.z), local_rotations: local });
    }
    let mut clip = MotionClip::from_poses("decoded", &poses, label);
    clip.fps = FPS;
    clip
}

/// Per-dimension mean and standard deviation of a corpus' features, saved beside it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureStats {
    /// Mean of each of the [`FEATURE_DIM`] dimensions.
    pub mean: Vec<f32>,
    /// Population standard deviation of each dimension, floored at [`MIN_STD`].
    pub std: Vec<f32>,
    /// Frames the statistics were computed from.
    pub frames: usize,
}

/// Standard deviations are floored here so near-constant dimensions (contacts that never change,
/// a joint that never moves in the corpus) do not blow up when normalised.
pub const MIN_STD: f32 = 1e-3;

impl FeatureStats {
    /// Computes statistics over all frames of all encodings (in f64, so large corpora stay exact).
    pub fn compute<'a>(encodings: impl IntoIterator<Item = &'a MotionFeatures>) -> Self {
        let mut sum = vec![0.0f64; FEATURE_DIM];
        let mut sum_sq = vec![0.0f64; FEATURE_DIM];
        let mut frames = 0usize;
        for e in encodings {
            for f in 0..e.frame_count() {
                for (i, v) in e.frame(f).iter().enumerate() {
                    sum[i] += *v as f64;
                    sum_sq[i] += (*v as f64) * (*v as f64);
                }
                frames += 1;
            }
        }
        let n = frames.max(1) as f64;
        let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
        let std = sum
            .iter()
            .zip(&sum_sq)
            .map(|(s, q)| (((q / n) - (s / n).powi(2)).max(0.0).sqrt() as f32).max(MIN_STD))
            .collect();
        Self { mean, std, frames }
    }

    /// Normalises one frame in place: `(v - mean) / std` per dimension.
    pub fn normalize(&self, frame: &mut [f32]) {
        for ((v, m), s) in frame.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }

    /// Undoes [`FeatureStats::normalize`] in place: `v * std + mean` per dimension.
    pub fn denormalize(&self, frame: &mut [f32]) {
        for ((v, m), s) in frame.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = *v * s + m;
        }
    }

    /// Writes the statistics as JSON.
    pub fn save(&self, path: &std::path::Path) -> std::io::Result<()> {
        std::fs::write(path, serde_json::to_string(self)?)
    }

    /// Reads statistics written by [`FeatureStats::save`]; `InvalidData` unless they hold [`FEATURE_DIM`]
    /// means and deviations.
    pub fn load(path: &std::path::Path) -> std::io::Result<Self> {
        let s: Self = serde_json::from_slice(&std::fs::read(path)?)?;
        if s.mean.len() != FEATURE_DIM || s.std.len() != FEATURE_DIM {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: statistics have {} values, expected {FEATURE_DIM}", path.display(), s.mean.len()),
            ));
        }
        Ok(s)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::skeleton::*;

    /// A 10 s synthetic clip: walking around a curve with every joint (fingers included) moving.
    pub(crate) fn synthetic_clip(frames: usize) -> MotionClip {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..frames)
            .map(|f| {
                let t = f as f32 / FPS;
                let mut p = Pose::rest(&sk);
                let heading = 0.6 * t + 0.3 * (1.3 * t).sin();
                p.root_translation = Vec3::new(3.0 * (0.4 * t).sin(), 0.92 + 0.02 * (6.0 * t).sin(), 1.2 * t);
                p.local_rotations[PELVIS] =
                    Quat::from_rotation_y(heading) * Quat::from_rotation_x(0.1 * (2.0 * t).sin());
                for j in 1..JOINT_COUNT {
                    let a = 0.4 * (t * (1.0 + j as f32 * 0.13) + j as f32).sin();
                    let axis = Vec3::new((j as f32).sin(), (j as f32 * 1.7).cos(), 0.5).normalize();
                    p.local_rotations[j] = Quat::from_axis_angle(axis, a);
                }
                p
            })
            .collect();
        MotionClip::from_poses("synthetic", &poses, ActionLabel::Walk)
    }

    #[test]
    fn layout_is_contiguous() {
        assert_eq!(ROOT_LIN_VEL.start, ROOT_ANG_VEL + 1);
        assert_eq!(ROOT_HEIGHT, ROOT_LIN_VEL.end);
        assert_eq!(LOCAL_POS.start, ROOT_HEIGHT + 1);
        assert_eq!(LOCAL_POS.len(), 21 * 3);
        assert_eq!(ROT6D.start, LOCAL_POS.end);
        assert_eq!(ROT6D.len(), 22 * 6);
        assert_eq!(JOINT_VEL.start, ROT6D.end);
        assert_eq!(JOINT_VEL.len(), 22 * 3);
        assert_eq!(FOOT_CONTACT.start, JOINT_VEL.end);
        assert_eq!(LEFT_HAND.start, FOOT_CONTACT.end);
        assert_eq!(LEFT_HAND.len(), HAND_DIM);
        assert_eq!(RIGHT_HAND.start, LEFT_HAND.end);
        assert_eq!(RIGHT_HAND.end, FEATURE_DIM);
    }

    fn max_error(a: &[Vec3], b: &[Vec3]) -> f32 {
        a.iter().zip(b).map(|(x, y)| (*x - *y).length()).fold(0.0, f32::max)
    }

    #[test]
    fn ten_second_round_trip_within_a_millimetre() {
        let sk = Skeleton::canonical();
        let clip = synthetic_clip(300);
        let truth: Vec<Vec3> =
            (0..clip.frame_count()).flat_map(|f| sk.forward_kinematics(&clip.pose(f)).positions).collect();
        let features = encode_clip(&clip, &sk);
        assert_eq!(features.frame_count(), 300);
        assert!(features.data.iter().all(|v| v.is_finite()));
        let from_positions = decode_positions(&features, &sk);
        assert!(max_error(&truth, &from_positions) < 1e-3, "positions {}", max_error(&truth, &from_positions));
        let decoded = decode_clip(&features, ActionLabel::Walk);
        let from_rotations: Vec<Vec3> =
            (0..decoded.frame_count()).flat_map(|f| sk.forward_kinematics(&decoded.pose(f)).positions).collect();
        assert!(max_error(&truth, &from_rotations) < 1e-3, "rotations {}", max_error(&truth, &from_rotations));
        // Re-encoding the decoded clip gives the same features.
        let again = encode_clip(&decoded, &sk);
        let d = features.data.iter().zip(&again.data).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(d < 1e-3, "re-encode differs by {d}");
    }

    #[test]
    fn windows_decode_from_their_own_root_state() {
        let sk = Skeleton::canonical();
        let clip = synthetic_clip(120);
        let full = encode_clip(&clip, &sk);
        let window = encode_clip(&clip.slice(40..100), &sk);
        // Apart from frame 0's velocities (which a window cannot know), the window's features are the
        // full encoding's rows.
        for f in 1..60 {
            let (a, b) = (window.frame(f), full.frame(f + 40));
            let d = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
            assert!(d < 1e-4, "frame {f}: {d}");
        }
    }

    #[test]
    fn features_are_invariant_to_where_the_clip_starts() {
        let sk = Skeleton::canonical();
        let clip = synthetic_clip(60);
        let mut moved = clip.clone();
        let yaw = Quat::from_rotation_y(1.1);
        for f in 0..moved.frame_count() {
            moved.root_translations[f] = yaw * clip.root_translations[f] + Vec3::new(5.0, 0.0, -2.0);
            moved.local_rotations[f * JOINT_COUNT] = yaw * clip.local_rotations[f * JOINT_COUNT];
        }
        let (a, b) = (encode_clip(&clip, &sk), encode_clip(&moved, &sk));
        let d = a.data.iter().zip(&b.data).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
        assert!(d < 1e-4, "{d}");
    }

    #[test]
    fn contacts_and_stats() {
        let sk = Skeleton::canonical();
        let still = MotionClip::from_poses("still", &vec![Pose::rest(&sk); 10], ActionLabel::Idle);
        let e = encode_clip(&still, &sk);
        for f in 0..10 {
            assert_eq!(&e.frame(f)[FOOT_CONTACT], &[1.0; 4]);
            assert_eq!(e.frame(f)[ROOT_ANG_VEL], 0.0);
        }
        let walk = encode_clip(&synthetic_clip(90), &sk);
        let stats = FeatureStats::compute([&e, &walk]);
        assert_eq!(stats.frames, 100);
        assert!(stats.std.iter().all(|s| *s >= MIN_STD));
        let mut x = walk.frame(5).to_vec();
        stats.normalize(&mut x);
        stats.denormalize(&mut x);
        let d = x.iter().zip(walk.frame(5)).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(d < 1e-4);
        let dir = std::env::temp_dir().join(format!("hosig-stats-{}.json", std::process::id()));
        stats.save(&dir).unwrap();
        assert_eq!(FeatureStats::load(&dir).unwrap(), stats);
        std::fs::remove_file(&dir).ok();
    }
}
