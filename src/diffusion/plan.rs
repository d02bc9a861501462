//! What a generation is asked to do, in world space: the start pose, labels per frame, pelvis
//! waypoints, wrist anchors, finger holds and the scene. The task planner ([`crate::task`]) makes a
//! [`MotionPlan`]; the generator ([`crate::diffusion::autoregress`]) and the clean-up
//! ([`crate::diffusion::cleanup`]) read it.

use bevy::math::{Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::diffusion::sampler::GuidanceConfig;
use crate::motion::{ActionLabel, FPS};
use crate::skeleton::{FINGER_JOINTS_PER_HAND, Hand, Pose};

/// A pelvis position the motion must pass at a frame (world; y is the pelvis height).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PelvisAnchor {
    /// Output frame (30 fps, 0 = first generated frame) the pelvis must be at `position`.
    pub frame: usize,
    /// Pelvis position (world, m); the generator hints it in full, y included.
    pub position: Vec3,
}

/// A heading the body must face at a frame (world yaw about +Y, radians, 0 facing +Z, as
/// [`crate::skeleton::rotation::heading_of`]). The guidance turns the root to it the short way, the
/// turn spread evenly over the frames since the heading anchor before it; the network gets no hint
/// of it. For turning on the spot before a walk, and for holding an idle's facing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadingAnchor {
    /// Output frame (30 fps, 0 = first generated frame) the body must face `heading`.
    pub frame: usize,
    /// World yaw (rad).
    pub heading: f32,
}

/// A wrist placement at a frame (world), for grasping and releasing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandAnchor {
    /// Output frame (30 fps, 0 = first generated frame) the wrist must be placed at.
    pub frame: usize,
    /// The hand whose wrist is placed.
    pub hand: Hand,
    /// Wrist joint position (world, m).
    pub wrist_position: Vec3,
    /// Wrist joint rotation (world).
    pub wrist_rotation: Quat,
}

/// Fingers held in a grasp from `grasp_frame - 5` to `release_frame + 5`, blended in and out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FingerHold {
    /// The hand whose fingers are held.
    pub hand: Hand,
    /// Output frame the grasp closes at; the fingers are fully held from here.
    pub grasp_frame: usize,
    /// Output frame the grasp opens at; the fingers are fully held up to here.
    pub release_frame: usize,
    /// Local rotations of the hand's finger joints, in [`Hand::fingers`] order.
    pub fingers: [Quat; FINGER_JOINTS_PER_HAND],
}

/// Frames blended around a finger hold, on each side.
pub const FINGER_HOLD_MARGIN: usize = 5;

/// Everything a generation needs. Frame 0 is the first generated frame; `start` is the pose before it.
#[derive(Clone, Debug)]
pub struct MotionPlan {
    /// The pose before frame 0 (world); the first window's prefix repeats it.
    pub start: Pose,
    /// Action label per output frame; its length is the number of frames generated.
    pub labels: Vec<ActionLabel>,
    /// Pelvis waypoints; one past the last frame but inside the last segment's window still steers it.
    pub pelvis: Vec<PelvisAnchor>,
    /// Headings to face, in frame order (guidance only).
    pub headings: Vec<HeadingAnchor>,
    /// Wrist placements for grasps and releases.
    pub hands: Vec<HandAnchor>,
    /// Grasps whose finger rotations replace the network's, blended over [`FINGER_HOLD_MARGIN`] frames.
    pub finger_holds: Vec<FingerHold>,
    /// Scene points (world); cropped per segment to 0.2-1.8 m height and the segment's corridor.
    pub scene_points: Vec<Vec3>,
    /// Height of the floor the feet are planted on (world y).
    pub floor_y: f32,
    /// Seed of the sampling noise; segment k samples with `seed + k * 0x9E37_79B9` (wrapping).
    pub seed: u64,
    /// Gradient guidance of every segment's sampling.
    pub guidance: GuidanceConfig,
}

/// A route walked at `speed`: pelvis anchors every `spacing` metres (arc length), ending with
/// `idle_frames` standing at the goal. Returns the anchors and the frame count.
pub fn walk_anchors(
    points: &[Vec2],
    speed: f32,
    spacing: f32,
    pelvis_height: f32,
    idle_frames: usize,
) -> (Vec<PelvisAnchor>, usize) {
    let mut anchors = Vec::new();
    let mut travelled = 0.0f32;
    let speed = speed.max(0.1);
    let mut next = spacing;
    let to3 = |p: Vec2| Vec3::new(p.x, pelvis_height, p.y);
    for w in points.windows(2) {
        let len = w[0].distance(w[1]);
        while next <= travelled + len && len > 1e-6 {
            let p = w[0].lerp(w[1], (next - travelled) / len);
            anchors.push(PelvisAnchor { frame: (next / speed * FPS).round() as usize, position: to3(p) });
            next += spacing;
        }
        travelled += len;
    }
    let arrive = (travelled / speed * FPS).round() as usize;
    if let Some(last) = points.last() {
        if anchors.last().is_none_or(|a| a.frame < arrive) {
            anchors.push(PelvisAnchor { frame: arrive, position: to3(*last) });
        }
        // Standing at the goal: the pelvis stays put.
        anchors.push(PelvisAnchor { frame: arrive + idle_frames, position: to3(*last) });
    }
    (anchors, arrive + idle_frames + 1)
}
