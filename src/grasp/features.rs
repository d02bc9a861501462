//! The cVAE's vectors, in the canonical frame: origin at the object's base centre projected to the
//! floor, world-aligned axes, and always the right hand (left-hand grasps are mirrored, x -> -x).
//!
//! One training record (f32, in this order):
//!
//! | values | what |
//! |---|---|
//! | 225 | pose: pelvis position (3), 22 body joint rotations (6D), 15 right-hand finger rotations (6D) |
//! | 1200 | the 400 sampled body vertices |
//! | 1200 | each vertex's offset to its nearest object surface point |
//! | 3 | head direction (the head joint's +Z) |
//! | 3 | object translation (its base centre; x = z = 0, y = height above the floor) |
//! | 1024 | object BPS |
//! | 1024 | scene BPS |
//! | 768 | 256 scene points of the context box nearest to the body (for the scene-distance loss; unused points far away) |
//!
//! The encoder sees the first 4679 values, the decoder the condition (object translation and both
//! BPS, 2051 values) and the latent.

use std::ops::Range;

use bevy::math::{Quat, Vec3};

use super::body::{BODY_SAMPLES, BodyModel};
use super::bps::{BPS_SIZE, BpsBasis, PointTree, scene_box_points};
use super::object::{GraspObject, ObjectPose};
use crate::skeleton::rotation::{quat_from_6d, quat_to_6d};
use crate::skeleton::{
    BODY_JOINTS, FINGER_JOINTS_PER_HAND, HEAD, Hand, Pose, RELAXED_CURL, Skeleton, finger_curl_rotations,
};

/// Pose values (225): pelvis position, then 22 body joint and 15 right-hand finger rotations as 6D.
pub const POSE_DIM: usize = 3 + BODY_JOINTS * 6 + FINGER_JOINTS_PER_HAND * 6;
/// Values of the 400 sampled body vertices, x, y, z each (the offsets take as many).
pub const VERTEX_DIM: usize = BODY_SAMPLES * 3;
/// Scene points per record for the scene-distance loss (those nearest the body joints).
pub const SCENE_POINT_COUNT: usize = 256;

/// Record columns of the pose.
pub const POSE: Range<usize> = 0..POSE_DIM;
/// Record columns of the sampled body vertices (canonical, metres).
pub const VERTICES: Range<usize> = POSE.end..POSE.end + VERTEX_DIM;
/// Record columns of each vertex's offset to its nearest object surface point (metres).
pub const OFFSETS: Range<usize> = VERTICES.end..VERTICES.end + VERTEX_DIM;
/// Record columns of the head direction (the head joint's +Z, a unit vector).
pub const HEAD_DIRECTION: Range<usize> = OFFSETS.end..OFFSETS.end + 3;
/// Record columns of the object translation (its base centre, canonical).
pub const OBJECT_TRANSLATION: Range<usize> = HEAD_DIRECTION.end..HEAD_DIRECTION.end + 3;
/// Record columns of the object BPS encoding.
pub const OBJECT_BPS: Range<usize> = OBJECT_TRANSLATION.end..OBJECT_TRANSLATION.end + BPS_SIZE;
/// Record columns of the scene BPS encoding (zeroed for the model without scene awareness).
pub const SCENE_BPS: Range<usize> = OBJECT_BPS.end..OBJECT_BPS.end + BPS_SIZE;
/// Record columns of the scene points for the scene-distance loss (x, y, z each; unused ones at [`FAR_POINT`]).
pub const SCENE_POINTS: Range<usize> = SCENE_BPS.end..SCENE_BPS.end + SCENE_POINT_COUNT * 3;
/// Values per training record (5447).
pub const RECORD_LEN: usize = SCENE_POINTS.end;
/// Encoder input: everything up to the scene points.
pub const ENCODER_DIM: usize = SCENE_BPS.end;
/// The condition: object translation and both BPS.
pub const CONDITION: Range<usize> = OBJECT_TRANSLATION.start..SCENE_BPS.end;
/// Values in the condition (2051).
pub const CONDITION_DIM: usize = CONDITION.end - CONDITION.start;
/// Where unused scene-point slots sit (beyond any loss radius).
pub const FAR_POINT: f32 = 100.0;

/// The canonical frame of one grasp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanonicalFrame {
    /// Object base centre (x, z) on the floor (y).
    pub origin: Vec3,
    /// True for left-hand grasps.
    pub mirrored: bool,
}

impl CanonicalFrame {
    /// The frame for an object at `object` on the floor at height `floor` (world y), grasped with `hand`
    /// (mirrored for the left hand).
    pub fn new(object: &ObjectPose, floor: f32, hand: Hand) -> Self {
        Self { origin: Vec3::new(object.position.x, floor, object.position.z), mirrored: hand == Hand::Left }
    }

    /// A world point in this frame (mirrored x for a left-hand grasp).
    pub fn to_canonical(&self, p: Vec3) -> Vec3 {
        let q = p - self.origin;
        if self.mirrored { Vec3::new(-q.x, q.y, q.z) } else { q }
    }

    /// A point of this frame back in the world (the inverse of [`Self::to_canonical`]).
    pub fn from_canonical(&self, q: Vec3) -> Vec3 {
        self.origin + if self.mirrored { Vec3::new(-q.x, q.y, q.z) } else { q }
    }

    /// A world pose as the right-hand pose of the canonical frame.
    pub fn pose_to_canonical(&self, pose: &Pose) -> Pose {
        let mut p = if self.mirrored { pose.mirrored() } else { pose.clone() };
        p.root_translation = self.to_canonical(pose.root_translation);
        p
    }

    /// A canonical right-hand pose back as a world pose (mirrored back for a left-hand frame).
    pub fn pose_from_canonical(&self, canonical: &Pose) -> Pose {
        let mut p = if self.mirrored { canonical.mirrored() } else { canonical.clone() };
        p.root_translation = self.from_canonical(canonical.root_translation);
        p
    }
}

/// A canonical pose as its 225 values.
pub fn pose_vector(canonical: &Pose) -> Vec<f32> {
    let mut v = Vec::with_capacity(POSE_DIM);
    v.extend_from_slice(&canonical.root_translation.to_array());
    for q in &canonical.local_rotations[..BODY_JOINTS] {
        v.extend_from_slice(&quat_to_6d(*q));
    }
    for j in Hand::Right.fingers() {
        v.extend_from_slice(&quat_to_6d(canonical.local_rotations[j]));
    }
    v
}

/// 225 values back to a canonical pose (the left hand relaxed).
pub fn pose_from_vector(skeleton: &Skeleton, v: &[f32]) -> Pose {
    let mut pose = Pose::rest(skeleton);
    if v.len() < POSE_DIM {
        return pose;
    }
    let root = Vec3::new(v[0], v[1], v[2]);
    pose.root_translation = if root.is_finite() { root } else { Vec3::ZERO };
    for j in 0..BODY_JOINTS {
        pose.local_rotations[j] = quat_from_6d(&v[3 + j * 6..3 + j * 6 + 6]);
    }
    for (k, j) in Hand::Right.fingers().enumerate() {
        let at = 3 + BODY_JOINTS * 6 + k * 6;
        pose.local_rotations[j] = quat_from_6d(&v[at..at + 6]);
    }
    let relaxed = finger_curl_rotations(skeleton, Hand::Left, RELAXED_CURL);
    for (k, j) in Hand::Left.fingers().enumerate() {
        pose.local_rotations[j] = relaxed[k];
    }
    pose
}

/// The condition of one grasp problem, in the canonical frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspCondition {
    /// The canonical frame the other values are in.
    pub frame: CanonicalFrame,
    /// The object's base centre in the frame (x = z = 0, y = height above the floor, metres).
    pub object_translation: Vec3,
    /// Object BPS: capped distances from the [`BpsBasis::object`] points, around the object's bounding-box centre.
    pub object_bps: Vec<f32>,
    /// Scene BPS: capped distances from the [`BpsBasis::scene`] points to the context box points.
    pub scene_bps: Vec<f32>,
    /// The scene context box points, canonical.
    pub scene_points: Vec<Vec3>,
    /// The object's surface points, canonical.
    pub object_points: Vec<Vec3>,
}

impl GraspCondition {
    /// `scene_points`: the scene's volumetric sample without the object (world); only the box around
    /// the object is used.
    pub fn new(object: &GraspObject, pose: &ObjectPose, scene_points: &[Vec3], floor: f32, hand: Hand) -> Self {
        let frame = CanonicalFrame::new(pose, floor, hand);
        let object_points: Vec<Vec3> = object.world_points(pose).into_iter().map(|p| frame.to_canonical(p)).collect();
        let centre = frame.to_canonical(pose.to_world(object.local_center()));
        let object_bps = BpsBasis::object().encode(centre, PointTree::new(object_points.clone()).as_ref());
        let boxed: Vec<Vec3> =
            scene_box_points(scene_points, pose.position, floor).into_iter().map(|p| frame.to_canonical(p)).collect();
        let scene_bps = BpsBasis::scene().encode(Vec3::ZERO, PointTree::new(boxed.clone()).as_ref());
        Self {
            frame,
            object_translation: frame.to_canonical(pose.position),
            object_bps,
            scene_bps,
            scene_points: boxed,
            object_points,
        }
    }

    /// The decoder's condition values (2051).
    pub fn vector(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(CONDITION_DIM);
        v.extend_from_slice(&self.object_translation.to_array());
        v.extend_from_slice(&self.object_bps);
        v.extend_from_slice(&self.scene_bps);
        v
    }
}

/// A full training record for a world pose grasping with `hand` under `condition`.
pub fn training_record(body: &BodyModel, condition: &GraspCondition, world_pose: &Pose) -> Vec<f32> {
    let canonical = condition.frame.pose_to_canonical(world_pose);
    let mut record = Vec::with_capacity(RECORD_LEN);
    record.extend(pose_vector(&canonical));
    let world = body.skeleton.forward_kinematics(&canonical);
    let vertices = body.posed(&body.transforms(&world), &body.samples);
    for v in &vertices {
        record.extend_from_slice(&v.to_array());
    }
    let object_tree = PointTree::new(condition.object_points.clone());
    for v in &vertices {
        let offset = match &object_tree {
            Some(tree) => tree.points()[tree.nearest(*v).0] - *v,
            None => Vec3::ZERO,
        };
        record.extend_from_slice(&offset.to_array());
    }
    let head: Quat = world.rotations[HEAD];
    record.extend_from_slice(&(head * Vec3::Z).to_array());
    record.extend(condition.vector());
    // The scene points nearest to the body joints, for the scene-distance loss.
    let mut scored: Vec<(f32, Vec3)> = condition
        .scene_points
        .iter()
        .map(|p| {
            (world.positions[..BODY_JOINTS].iter().map(|j| j.distance_squared(*p)).fold(f32::INFINITY, f32::min), *p)
        })
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    for k in 0..SCENE_POINT_COUNT {
        let p = scored.get(k).map_or(Vec3::splat(FAR_POINT), |s| s.1);
        record.extend_from_slice(&p.to_array());
    }
    debug_assert_eq!(record.len(), RECORD_LEN);
    record
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{LEFT_ELBOW, PELVIS, RIGHT_HAND_FIRST};

    #[test]
    fn layout_matches_the_paper_sizes() {
        assert_eq!(POSE_DIM, 225);
        assert_eq!(CONDITION_DIM, 2051);
        assert_eq!(ENCODER_DIM, 4679);
        assert_eq!(RECORD_LEN, 5447);
    }

    #[test]
    fn poses_round_trip_through_vectors_and_mirrored_frames() {
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        pose.root_translation = Vec3::new(2.0, 0.8, -1.0);
        pose.local_rotations[PELVIS] = Quat::from_rotation_y(0.8);
        pose.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(-1.0);
        pose.local_rotations[RIGHT_HAND_FIRST + 4] = Quat::from_rotation_z(0.6);
        let object = ObjectPose::new(Vec3::new(2.3, 0.9, -0.6), 0.0);
        for hand in Hand::BOTH {
            let frame = CanonicalFrame::new(&object, 0.0, hand);
            let canonical = frame.pose_to_canonical(&pose);
            let back = frame.pose_from_canonical(&canonical);
            assert!(back.root_translation.distance(pose.root_translation) < 1e-5);
            let decoded = pose_from_vector(&sk, &pose_vector(&canonical));
            assert!(decoded.root_translation.distance(canonical.root_translation) < 1e-6);
            for j in 0..BODY_JOINTS {
                assert!(decoded.local_rotations[j].angle_between(canonical.local_rotations[j]) < 1e-3);
            }
            // Mirroring maps the world's left wrist onto the canonical right wrist.
            let w = sk.forward_kinematics(&pose);
            let c = sk.forward_kinematics(&canonical);
            let (world_wrist, canon_wrist) = match hand {
                Hand::Right => (w.positions[crate::skeleton::RIGHT_WRIST], c.positions[crate::skeleton::RIGHT_WRIST]),
                Hand::Left => (w.positions[crate::skeleton::LEFT_WRIST], c.positions[crate::skeleton::RIGHT_WRIST]),
            };
            assert!(frame.from_canonical(canon_wrist).distance(world_wrist) < 1e-5);
        }
    }
}
