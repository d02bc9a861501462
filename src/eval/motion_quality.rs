//! The motion measures of every report, computed the same way on the network's frames (`network`
//! block) and on the played frames (`played` block): `hosig motion --json`, `hosig motion-eval`,
//! `hosig generate --json` and `hosig eval` all print one [`MotionQuality`] per stream.
//!
//! - **Foot skating** ([`foot_skating_ratio`]): share of frames whose foot ball is low and sliding.
//! - **Accelerations** of the pelvis, the head and the wrists: second differences of world positions
//!   times fps squared (m/s^2), 95th percentile and maximum over every frame. Real CMU walks: about
//!   5-11 (p95) and under 17 (max) for the pelvis.
//! - **Planted while walking** (gait): of the frames whose pelvis moves faster than
//!   [`WALKING_SPEED`], the share with a foot planted: a foot joint below the corpus's contact
//!   height above the floor and slower than its contact speed
//!   ([`crate::motion::features::CONTACT_HEIGHT`], [`crate::motion::features::CONTACT_SPEED`]).
//!   Walking puts a foot down in almost every frame; feet that glide with the body (a shuffle) or
//!   float (random weights) do not, so this is the gait measure that foot skating is not.
//! - **Pelvis jumps**: frames whose pelvis moves more than [`PELVIS_JUMP_M`] vertically from the frame before.
//! - **Feet below the floor** (the lowest foot joint more than [`FOOT_BELOW_M`] under its standing
//!   height) and **floating** (both feet more than [`FOOT_FLOAT_M`] above it), as shares of frames.
//! - **Joint limits**: frames with a joint beyond its canonical limit by more than 0.05 rad, and of
//!   those the frames where a body joint (not a finger) is.
//! - **Anchor errors**: wrist distance at hand-anchor frames, horizontal pelvis distance at waypoint frames.
//! - **Realism** ([`super::realism`]): a Fréchet distance to real capture, beside its real-vs-real floor.
//! - **Clean-up displacement** (`played` only): how far the clean-up moved each body joint from the
//!   network's frame, mean and 95th percentile, and the mean outside the [`CONTACT_WINDOW`] frames
//!   around each hand anchor (where the arm IK and the grasp-pose blend are meant to act).

use bevy::math::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use super::realism::{RealismReference, realism_features};
use crate::diffusion::autoregress::WalkResult;
use crate::diffusion::plan::{HandAnchor, PelvisAnchor};
use crate::motion::ActionLabel;
use crate::motion::features::{CONTACT_HEIGHT, CONTACT_SPEED};
use crate::motion::metrics::foot_skating_ratio;
use crate::skeleton::limits::limit_violations;
use crate::skeleton::{
    BODY_JOINTS, HEAD, JOINT_COUNT, JointId, LEFT_ANKLE, LEFT_FOOT, LEFT_WRIST, PELVIS, Pose, RIGHT_ANKLE, RIGHT_FOOT,
    RIGHT_WRIST, Skeleton, standing_pose,
};

/// A pelvis that moves more than this vertically in one frame pops (m).
pub const PELVIS_JUMP_M: f32 = 0.03;
/// A foot this far below its standing height is under the floor (m).
pub const FOOT_BELOW_M: f32 = 0.03;
/// Both feet this far above their standing height float (m).
pub const FOOT_FLOAT_M: f32 = 0.05;
/// A pelvis moving faster than this horizontally counts as walking for the planted-foot measure (m/s).
pub const WALKING_SPEED: f32 = 0.5;
/// A joint beyond its limit by more than this counts (rad), as in the corpus checks.
pub const LIMIT_TOLERANCE: f32 = 0.05;
/// Frames on each side of a hand anchor where the clean-up is expected to move the arm.
pub const CONTACT_WINDOW: usize = 10;

const FOOT_JOINTS: [usize; 4] = [LEFT_ANKLE, LEFT_FOOT, RIGHT_ANKLE, RIGHT_FOOT];

/// The measures of one stream (see the module docs). JSON keys are stable: scripts read them.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct MotionQuality {
    /// Frames measured, over every pooled clip.
    pub frames: usize,
    /// Share of frames in which a grounded foot skates, clips weighted by their frames (0 to 1).
    pub foot_skating_ratio: f64,
    /// Of the frames whose pelvis moves faster than [`WALKING_SPEED`], the share with a foot planted
    /// (0 to 1; see the module docs); `None` when no frame walks.
    pub planted_while_walking_ratio: Option<f64>,
    /// Frames whose pelvis moves faster than [`WALKING_SPEED`].
    pub walking_frames: usize,
    /// 95th percentile of the pelvis acceleration over the frames (m/s^2).
    pub pelvis_accel_p95_ms2: f64,
    /// Largest pelvis acceleration (m/s^2).
    pub pelvis_accel_max_ms2: f64,
    /// 95th percentile of the head acceleration (m/s^2).
    pub head_accel_p95_ms2: f64,
    /// Largest head acceleration (m/s^2).
    pub head_accel_max_ms2: f64,
    /// 95th percentile of the acceleration of both wrists pooled (m/s^2).
    pub wrist_accel_p95_ms2: f64,
    /// Largest acceleration of either wrist (m/s^2).
    pub wrist_accel_max_ms2: f64,
    /// Frames whose pelvis moves more than [`PELVIS_JUMP_M`] vertically from the frame before.
    pub pelvis_jump_frames: usize,
    /// Share of frames with a foot joint more than [`FOOT_BELOW_M`] below its standing height (0 to 1).
    pub feet_below_floor_rate: f64,
    /// Share of frames with both feet more than [`FOOT_FLOAT_M`] above their standing height (0 to 1).
    pub feet_floating_rate: f64,
    /// Frames with a joint beyond its canonical limit by more than [`LIMIT_TOLERANCE`].
    pub joint_limit_frames: usize,
    /// Of those, frames with a body joint (pelvis to wrists, fingers left out) beyond its limit: the
    /// fingers are most of the rest, and they are checked against a tight curl-only range.
    #[serde(default)]
    pub joint_limit_body_frames: usize,
    /// Mean wrist distance to its anchor at hand-anchor frames (m); `None` without hand anchors.
    pub wrist_error_m: Option<f64>,
    /// Mean horizontal pelvis distance to its waypoints at their frames (m); `None` without waypoints.
    pub waypoint_error_m: Option<f64>,
    /// Fréchet distance to real capture over the walk and turn frames, and the same distance between
    /// two halves of real capture; `None` without the CMU data or without enough such frames.
    pub realism_fd: Option<f64>,
    /// The real-vs-real distance (half B of the capture to half A); `None` only without the CMU data.
    pub realism_fd_floor: Option<f64>,
    /// Frames that gave realism features: the walk and turn frames (every frame when unlabelled), less
    /// each clip's first.
    pub realism_frames: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    /// Mean distance the clean-up moved a body joint from the network's frame (m); `None` when no clip
    /// came with its network frames (the `network` block).
    pub cleanup_displacement_mean_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    /// 95th percentile of that distance (m); `None` like the mean.
    pub cleanup_displacement_p95_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    /// Mean of that distance outside the [`CONTACT_WINDOW`] frames around each hand anchor (m); `None`
    /// like the mean.
    pub cleanup_displacement_mean_outside_contacts_m: Option<f64>,
}

/// One clip of world poses to measure.
pub struct QualityInput<'a> {
    /// The clip's world poses, one per frame.
    pub poses: &'a [Pose],
    /// Frame rate (frames/s), for the accelerations, foot skating and realism velocities.
    pub fps: f32,
    /// Floor height (world y, m) that foot heights are measured from.
    pub floor_y: f32,
    /// Per-frame labels (realism uses the walk and turn frames); `None`: every frame counts.
    pub labels: Option<&'a [ActionLabel]>,
    /// Waypoints for the waypoint error (those past the clip's end are skipped).
    pub pelvis_anchors: &'a [PelvisAnchor],
    /// Wrist anchors for the wrist error; they also mark the contact windows of the clean-up displacement.
    pub hand_anchors: &'a [HandAnchor],
    /// The network's frames these were cleaned from (`played` blocks only).
    pub network: Option<&'a [Pose]>,
}

/// Pools the measures over many clips ([`QualityAccumulator::add`]) into one block.
#[derive(Default)]
pub struct QualityAccumulator {
    frames: usize,
    skating_frames: f64,
    walking: usize,
    planted: usize,
    pelvis_acc: Vec<f32>,
    head_acc: Vec<f32>,
    wrist_acc: Vec<f32>,
    pelvis_jumps: usize,
    below: usize,
    floating: usize,
    limit_frames: usize,
    limit_body_frames: usize,
    wrist_err: Vec<f32>,
    waypoint_err: Vec<f32>,
    realism: Vec<Vec<f32>>,
    displacement: Vec<f32>,
    displacement_outside: Vec<f32>,
    cleaned: bool,
}

fn percentile(v: &mut [f32], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f32::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i] as f64
}

fn mean(v: &[f32]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().map(|x| *x as f64).sum::<f64>() / v.len() as f64)
}

/// World positions of every joint of every pose (`frames x JOINT_COUNT`).
pub fn world_positions(skeleton: &Skeleton, poses: &[Pose]) -> Vec<Vec3> {
    poses.iter().flat_map(|p| skeleton.forward_kinematics(p).positions).collect()
}

impl QualityAccumulator {
    /// Adds one clip's measures to the pool (an empty clip adds nothing).
    pub fn add(&mut self, input: &QualityInput) {
        let skeleton = Skeleton::canonical();
        let n = input.poses.len();
        if n == 0 {
            return;
        }
        let pos = world_positions(&skeleton, input.poses);
        let at = |f: usize, j: usize| pos[f * JOINT_COUNT + j];
        // The standing pose stands on y = 0: its foot joints' heights are those of planted feet.
        let rest = skeleton.forward_kinematics(&standing_pose(&skeleton)).positions;
        self.frames += n;
        self.skating_frames += foot_skating_ratio(&pos, input.fps, input.floor_y) as f64 * n as f64;
        let fps2 = input.fps * input.fps;
        for f in 1..n.saturating_sub(1) {
            let acc = |j: usize| (at(f + 1, j) - 2.0 * at(f, j) + at(f - 1, j)).length() * fps2;
            self.pelvis_acc.push(acc(PELVIS));
            self.head_acc.push(acc(HEAD));
            self.wrist_acc.push(acc(LEFT_WRIST));
            self.wrist_acc.push(acc(RIGHT_WRIST));
        }
        for f in 1..n {
            let planar = |j: usize| (at(f, j) - at(f - 1, j)).with_y(0.0).length() * input.fps;
            if planar(PELVIS) <= WALKING_SPEED {
                continue;
            }
            self.walking += 1;
            let planted = FOOT_JOINTS
                .iter()
                .zip([0, 1, 0, 1])
                .any(|(&j, k)| at(f, j).y - input.floor_y < CONTACT_HEIGHT[k] && planar(j) < CONTACT_SPEED);
            self.planted += planted as usize;
        }
        self.pelvis_jumps += (1..n).filter(|&f| (at(f, PELVIS).y - at(f - 1, PELVIS).y).abs() > PELVIS_JUMP_M).count();
        for f in 0..n {
            let lift = FOOT_JOINTS.map(|j| at(f, j).y - input.floor_y - rest[j].y);
            if lift.iter().any(|d| *d < -FOOT_BELOW_M) {
                self.below += 1;
            }
            let side = |a: usize, b: usize| lift[a].min(lift[b]);
            if side(0, 1) > FOOT_FLOAT_M && side(2, 3) > FOOT_FLOAT_M {
                self.floating += 1;
            }
            let over: Vec<JointId> = limit_violations(&input.poses[f])
                .into_iter()
                .filter(|(_, over)| *over > LIMIT_TOLERANCE)
                .map(|(j, _)| j)
                .collect();
            self.limit_frames += !over.is_empty() as usize;
            self.limit_body_frames += over.iter().any(|&j| j < BODY_JOINTS) as usize;
        }
        for a in input.hand_anchors.iter().filter(|a| a.frame < n) {
            self.wrist_err.push(at(a.frame, a.hand.wrist()).distance(a.wrist_position));
        }
        for a in input.pelvis_anchors.iter().filter(|a| a.frame < n) {
            let p = at(a.frame, PELVIS);
            self.waypoint_err.push(Vec2::new(p.x - a.position.x, p.z - a.position.z).length());
        }
        let keep: Vec<bool> = (0..n)
            .map(|f| {
                input
                    .labels
                    .is_none_or(|l| l.get(f).is_some_and(|x| matches!(x, ActionLabel::Walk | ActionLabel::Turn)))
            })
            .collect();
        self.realism.extend(realism_features(&pos, input.fps, &keep));
        if let Some(network) = input.network {
            self.cleaned = true;
            let raw = world_positions(&skeleton, &network[..n.min(network.len())]);
            for f in 0..n.min(network.len()) {
                let near = input.hand_anchors.iter().any(|a| a.frame.abs_diff(f) <= CONTACT_WINDOW);
                for j in 0..BODY_JOINTS {
                    let d = at(f, j).distance(raw[f * JOINT_COUNT + j]);
                    self.displacement.push(d);
                    if !near {
                        self.displacement_outside.push(d);
                    }
                }
            }
        }
    }

    /// The block; `reference` gives the realism distance.
    pub fn finish(mut self, reference: Option<&RealismReference>) -> MotionQuality {
        let r = |x: f64, d: i32| (x * 10f64.powi(d)).round() / 10f64.powi(d);
        let frames = self.frames.max(1) as f64;
        let (fd, floor) = match reference {
            Some(reference) if self.realism.len() >= super::realism::MIN_FRAMES => {
                (Some(r(reference.distance(&self.realism), 3)), Some(r(reference.floor, 3)))
            }
            _ => (None, reference.map(|x| r(x.floor, 3))),
        };
        let cleaned = self.cleaned;
        MotionQuality {
            frames: self.frames,
            foot_skating_ratio: r(self.skating_frames / frames, 4),
            planted_while_walking_ratio: (self.walking > 0).then(|| r(self.planted as f64 / self.walking as f64, 4)),
            walking_frames: self.walking,
            pelvis_accel_p95_ms2: r(percentile(&mut self.pelvis_acc, 0.95), 2),
            pelvis_accel_max_ms2: r(percentile(&mut self.pelvis_acc, 1.0), 2),
            head_accel_p95_ms2: r(percentile(&mut self.head_acc, 0.95), 2),
            head_accel_max_ms2: r(percentile(&mut self.head_acc, 1.0), 2),
            wrist_accel_p95_ms2: r(percentile(&mut self.wrist_acc, 0.95), 2),
            wrist_accel_max_ms2: r(percentile(&mut self.wrist_acc, 1.0), 2),
            pelvis_jump_frames: self.pelvis_jumps,
            feet_below_floor_rate: r(self.below as f64 / frames, 4),
            feet_floating_rate: r(self.floating as f64 / frames, 4),
            joint_limit_frames: self.limit_frames,
            joint_limit_body_frames: self.limit_body_frames,
            wrist_error_m: mean(&self.wrist_err).map(|x| r(x, 4)),
            waypoint_error_m: mean(&self.waypoint_err).map(|x| r(x, 4)),
            realism_fd: fd,
            realism_fd_floor: floor,
            realism_frames: self.realism.len(),
            cleanup_displacement_mean_m: cleaned.then(|| mean(&self.displacement).map_or(0.0, |x| r(x, 4))),
            cleanup_displacement_p95_m: cleaned.then(|| r(percentile(&mut self.displacement, 0.95), 4)),
            cleanup_displacement_mean_outside_contacts_m: cleaned
                .then(|| mean(&self.displacement_outside).map_or(0.0, |x| r(x, 4))),
        }
    }
}

/// The `network` and `played` blocks of one report.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct StreamQuality {
    /// Measures of the frames as the network generated them.
    pub network: MotionQuality,
    /// Measures of the played frames (after the clean-up), with the clean-up displacement.
    pub played: MotionQuality,
}

/// The two streams of one clip: the network's frames and the played frames made from them.
pub struct StreamPair<'a> {
    /// The network's frames (world poses).
    pub network: &'a [Pose],
    /// The played frames cleaned from `network`, frame for frame.
    pub played: &'a [Pose],
    /// Frame rate of both streams (frames/s).
    pub fps: f32,
    /// Floor height (world y, m).
    pub floor_y: f32,
    /// Per-frame action labels (realism keeps the walk and turn frames).
    pub labels: &'a [ActionLabel],
    /// The clip's waypoints, for the waypoint error.
    pub pelvis_anchors: &'a [PelvisAnchor],
    /// The clip's hand anchors, for the wrist error and the clean-up's contact windows.
    pub hand_anchors: &'a [HandAnchor],
}

/// Adds the network's frames to `blocks[0]` and the played frames to `blocks[1]`.
pub fn add_pair(blocks: &mut [QualityAccumulator; 2], pair: &StreamPair) {
    for (k, poses) in [pair.network, pair.played].into_iter().enumerate() {
        blocks[k].add(&QualityInput {
            poses,
            fps: pair.fps,
            floor_y: pair.floor_y,
            labels: Some(pair.labels),
            pelvis_anchors: pair.pelvis_anchors,
            hand_anchors: pair.hand_anchors,
            network: (k == 1).then_some(pair.network),
        });
    }
}

/// [`add_pair`] for a walk.
pub fn add_walk(blocks: &mut [QualityAccumulator; 2], walk: &WalkResult) {
    let network: Vec<Pose> = (0..walk.network.frame_count()).map(|f| walk.network.pose(f)).collect();
    let played: Vec<Pose> = (0..walk.clip.frame_count()).map(|f| walk.clip.pose(f)).collect();
    add_pair(
        blocks,
        &StreamPair {
            network: &network,
            played: &played,
            fps: walk.clip.fps,
            floor_y: 0.0,
            labels: &walk.clip.labels,
            pelvis_anchors: &walk.anchors,
            hand_anchors: &[],
        },
    );
}

/// The two blocks of `[network, played]` accumulators.
pub fn finish_blocks(blocks: [QualityAccumulator; 2], reference: Option<&RealismReference>) -> StreamQuality {
    let [network, played] = blocks.map(|b| b.finish(reference));
    StreamQuality { network, played }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::math::Quat;

    fn walk(frames: usize, pop_at: Option<usize>) -> Vec<Pose> {
        let sk = Skeleton::canonical();
        (0..frames)
            .map(|f| {
                let mut p = standing_pose(&sk);
                p.root_translation.z += f as f32 * 0.04;
                if Some(f) == pop_at {
                    p.root_translation.y += 0.1;
                }
                p
            })
            .collect()
    }

    fn measure(poses: &[Pose], network: Option<&[Pose]>) -> MotionQuality {
        let mut acc = QualityAccumulator::default();
        acc.add(&QualityInput {
            poses,
            fps: 30.0,
            floor_y: 0.0,
            labels: None,
            pelvis_anchors: &[PelvisAnchor { frame: 10, position: Vec3::new(0.0, 0.9, 0.5) }],
            hand_anchors: &[],
            network,
        });
        acc.finish(None)
    }

    #[test]
    fn a_smooth_glide_has_no_jumps_and_a_one_frame_pop_is_seen() {
        let smooth = measure(&walk(60, None), None);
        assert_eq!(smooth.pelvis_jump_frames, 0);
        assert!(smooth.pelvis_accel_max_ms2 < 1e-2, "{smooth:?}");
        assert_eq!(smooth.feet_below_floor_rate, 0.0);
        assert_eq!(smooth.feet_floating_rate, 0.0);
        // Frame 10 is 10 cm from its waypoint (0.40 vs 0.50 m along z).
        assert!((smooth.waypoint_error_m.unwrap() - 0.1).abs() < 1e-3);
        assert!(smooth.cleanup_displacement_mean_m.is_none());
        // 1.2 m/s with the feet gliding along: walking in every frame, never a foot planted.
        assert_eq!(smooth.walking_frames, 59);
        assert_eq!(smooth.planted_while_walking_ratio, Some(0.0));
        let standing = measure(&vec![walk(1, None)[0].clone(); 30], None);
        assert_eq!((standing.walking_frames, standing.planted_while_walking_ratio), (0, None));
        let popped = measure(&walk(60, Some(30)), None);
        assert_eq!(popped.pelvis_jump_frames, 2, "up and down again");
        assert!(popped.pelvis_accel_max_ms2 > 100.0);
        // Lifted 10 cm, both feet float on that one frame.
        assert!((popped.feet_floating_rate - 1.0 / 60.0).abs() < 1e-3);
    }

    #[test]
    fn cleanup_displacement_measures_how_far_played_frames_moved() {
        let network = walk(40, None);
        let mut played = network.clone();
        for p in &mut played {
            p.root_translation.x += 0.02;
            p.local_rotations[0] = Quat::IDENTITY * p.local_rotations[0];
        }
        let q = measure(&played, Some(&network));
        assert!((q.cleanup_displacement_mean_m.unwrap() - 0.02).abs() < 1e-4);
        assert!((q.cleanup_displacement_p95_m.unwrap() - 0.02).abs() < 1e-4);
    }
}
