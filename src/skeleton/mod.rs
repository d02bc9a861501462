//! The canonical skeleton that every model, clip and feature in bevy_hosig speaks: 22 body joints in
//! SMPL order followed by 15 finger joints per hand (left hand, then right hand; thumb, index, middle,
//! ring, pinky, three segments each). Metres, Y up, the rest pose is a T-pose facing +Z with the
//! character's left side at +X, and every joint's rest rotation is the identity, so a local rotation
//! of `Quat::IDENTITY` everywhere *is* the rest pose.
//!
//! - [`rotation`]: the 6D rotation representation, headings, angle wrapping.
//! - [`ik`]: analytic two-bone IK for arms and legs, setting a joint's world rotation, torso lean.
//! - [`limits`]: per-joint rotation limits, clamping and violation checks.

pub mod ik;
pub mod limits;
pub mod rotation;

use bevy::math::{Quat, Vec3};
use serde::{Deserialize, Serialize};

/// Number of body joints (SMPL order).
pub const BODY_JOINTS: usize = 22;
/// Finger joints per hand.
pub const FINGER_JOINTS_PER_HAND: usize = 15;
/// All joints: body plus both hands.
pub const JOINT_COUNT: usize = BODY_JOINTS + 2 * FINGER_JOINTS_PER_HAND;

/// Index of a canonical joint.
pub type JointId = usize;

/// Pelvis: the root joint.
pub const PELVIS: JointId = 0;
/// Left hip.
pub const LEFT_HIP: JointId = 1;
/// Right hip.
pub const RIGHT_HIP: JointId = 2;
/// Lower spine, above the pelvis.
pub const SPINE1: JointId = 3;
/// Left knee.
pub const LEFT_KNEE: JointId = 4;
/// Right knee.
pub const RIGHT_KNEE: JointId = 5;
/// Middle spine.
pub const SPINE2: JointId = 6;
/// Left ankle.
pub const LEFT_ANKLE: JointId = 7;
/// Right ankle.
pub const RIGHT_ANKLE: JointId = 8;
/// Upper spine (chest): parent of the neck and the collars.
pub const SPINE3: JointId = 9;
/// Ball of the left foot (toe base).
pub const LEFT_FOOT: JointId = 10;
/// Ball of the right foot (toe base).
pub const RIGHT_FOOT: JointId = 11;
/// Neck.
pub const NECK: JointId = 12;
/// Left collarbone.
pub const LEFT_COLLAR: JointId = 13;
/// Right collarbone.
pub const RIGHT_COLLAR: JointId = 14;
/// Head.
pub const HEAD: JointId = 15;
/// Left shoulder (the upper arm's root).
pub const LEFT_SHOULDER: JointId = 16;
/// Right shoulder (the upper arm's root).
pub const RIGHT_SHOULDER: JointId = 17;
/// Left elbow.
pub const LEFT_ELBOW: JointId = 18;
/// Right elbow.
pub const RIGHT_ELBOW: JointId = 19;
/// Left wrist.
pub const LEFT_WRIST: JointId = 20;
/// Right wrist.
pub const RIGHT_WRIST: JointId = 21;
/// First finger joint of the left hand; the right hand starts [`FINGER_JOINTS_PER_HAND`] later.
pub const LEFT_HAND_FIRST: JointId = 22;
/// First finger joint of the right hand (its thumb1).
pub const RIGHT_HAND_FIRST: JointId = LEFT_HAND_FIRST + FINGER_JOINTS_PER_HAND;

/// Which hand.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, bevy::reflect::Reflect)]
#[serde(rename_all = "snake_case")]
pub enum Hand {
    /// The character's left hand (towards +X in the rest pose).
    Left,
    /// The character's right hand (towards -X in the rest pose).
    Right,
}

impl Hand {
    /// Both hands, left first.
    pub const BOTH: [Hand; 2] = [Hand::Left, Hand::Right];

    /// The hand's wrist joint.
    pub fn wrist(self) -> JointId {
        match self {
            Hand::Left => LEFT_WRIST,
            Hand::Right => RIGHT_WRIST,
        }
    }

    /// The 15 finger joints of this hand, in canonical order.
    pub fn fingers(self) -> std::ops::Range<JointId> {
        let first = match self {
            Hand::Left => LEFT_HAND_FIRST,
            Hand::Right => RIGHT_HAND_FIRST,
        };
        first..first + FINGER_JOINTS_PER_HAND
    }

    /// The opposite hand.
    pub fn other(self) -> Hand {
        match self {
            Hand::Left => Hand::Right,
            Hand::Right => Hand::Left,
        }
    }
}

/// The five fingers, in canonical order.
pub const FINGER_NAMES: [&str; 5] = ["thumb", "index", "middle", "ring", "pinky"];

/// Canonical joint names, indexed by [`JointId`]. These are also the node names of our humanoid glTF.
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_thumb1",
    "left_thumb2",
    "left_thumb3",
    "left_index1",
    "left_index2",
    "left_index3",
    "left_middle1",
    "left_middle2",
    "left_middle3",
    "left_ring1",
    "left_ring2",
    "left_ring3",
    "left_pinky1",
    "left_pinky2",
    "left_pinky3",
    "right_thumb1",
    "right_thumb2",
    "right_thumb3",
    "right_index1",
    "right_index2",
    "right_index3",
    "right_middle1",
    "right_middle2",
    "right_middle3",
    "right_ring1",
    "right_ring2",
    "right_ring3",
    "right_pinky1",
    "right_pinky2",
    "right_pinky3",
];

/// Parent of each joint (`None` for the pelvis). Parents always precede their children.
pub const PARENTS: [Option<JointId>; JOINT_COUNT] = {
    let mut p = [None; JOINT_COUNT];
    let body: [Option<JointId>; BODY_JOINTS] = [
        None,
        Some(PELVIS),
        Some(PELVIS),
        Some(PELVIS),
        Some(LEFT_HIP),
        Some(RIGHT_HIP),
        Some(SPINE1),
        Some(LEFT_KNEE),
        Some(RIGHT_KNEE),
        Some(SPINE2),
        Some(LEFT_ANKLE),
        Some(RIGHT_ANKLE),
        Some(SPINE3),
        Some(SPINE3),
        Some(SPINE3),
        Some(NECK),
        Some(LEFT_COLLAR),
        Some(RIGHT_COLLAR),
        Some(LEFT_SHOULDER),
        Some(RIGHT_SHOULDER),
        Some(LEFT_ELBOW),
        Some(RIGHT_ELBOW),
    ];
    let mut i = 0;
    while i < BODY_JOINTS {
        p[i] = body[i];
        i += 1;
    }
    // Each finger: segment 1 hangs off the wrist, segments 2 and 3 off the previous segment.
    let mut f = 0;
    while f < 2 * FINGER_JOINTS_PER_HAND {
        let wrist = if f < FINGER_JOINTS_PER_HAND { LEFT_WRIST } else { RIGHT_WRIST };
        let j = LEFT_HAND_FIRST + f;
        p[j] = if f % 3 == 0 { Some(wrist) } else { Some(j - 1) };
        f += 1;
    }
    p
};

/// Left/right counterpart of each joint (centre joints map to themselves).
pub fn mirror_joint(j: JointId) -> JointId {
    match j {
        LEFT_HIP => RIGHT_HIP,
        RIGHT_HIP => LEFT_HIP,
        LEFT_KNEE => RIGHT_KNEE,
        RIGHT_KNEE => LEFT_KNEE,
        LEFT_ANKLE => RIGHT_ANKLE,
        RIGHT_ANKLE => LEFT_ANKLE,
        LEFT_FOOT => RIGHT_FOOT,
        RIGHT_FOOT => LEFT_FOOT,
        LEFT_COLLAR => RIGHT_COLLAR,
        RIGHT_COLLAR => LEFT_COLLAR,
        LEFT_SHOULDER => RIGHT_SHOULDER,
        RIGHT_SHOULDER => LEFT_SHOULDER,
        LEFT_ELBOW => RIGHT_ELBOW,
        RIGHT_ELBOW => LEFT_ELBOW,
        LEFT_WRIST => RIGHT_WRIST,
        RIGHT_WRIST => LEFT_WRIST,
        j if (LEFT_HAND_FIRST..RIGHT_HAND_FIRST).contains(&j) => j + FINGER_JOINTS_PER_HAND,
        j if (RIGHT_HAND_FIRST..JOINT_COUNT).contains(&j) => j - FINGER_JOINTS_PER_HAND,
        j => j,
    }
}

/// Index of a joint by canonical name.
pub fn joint_by_name(name: &str) -> Option<JointId> {
    JOINT_NAMES.iter().position(|n| *n == name)
}

/// Rest offsets of the left hand's finger joints from their parents, in the T-pose (fingers along
/// +X, palm facing -Y, thumb towards +Z). The right hand mirrors these in X.
const LEFT_FINGER_OFFSETS: [[f32; 3]; FINGER_JOINTS_PER_HAND] = [
    [0.022, -0.012, 0.024], // thumb1 (carpometacarpal)
    [0.032, -0.006, 0.020],
    [0.028, -0.002, 0.012],
    [0.092, 0.002, 0.024], // index1 (knuckle)
    [0.036, 0.0, 0.0],
    [0.024, 0.0, 0.0],
    [0.096, 0.002, 0.004], // middle1
    [0.040, 0.0, 0.0],
    [0.027, 0.0, 0.0],
    [0.090, 0.0, -0.015], // ring1
    [0.036, 0.0, 0.0],
    [0.025, 0.0, 0.0],
    [0.082, -0.003, -0.033], // pinky1
    [0.027, 0.0, 0.0],
    [0.020, 0.0, 0.0],
];

/// Rest offsets of the left side and spine (the right side mirrors the left in X).
const BODY_OFFSETS: [[f32; 3]; BODY_JOINTS] = [
    [0.0, 0.93, 0.0],       // pelvis: rest translation from the floor origin
    [0.085, -0.075, 0.0],   // left_hip
    [-0.085, -0.075, 0.0],  // right_hip
    [0.0, 0.105, -0.015],   // spine1
    [0.008, -0.385, 0.008], // left_knee
    [-0.008, -0.385, 0.008],
    [0.0, 0.13, 0.01],    // spine2
    [0.0, -0.395, -0.03], // left_ankle
    [0.0, -0.395, -0.03],
    [0.0, 0.06, 0.015],   // spine3
    [0.01, -0.055, 0.13], // left_foot (ball)
    [-0.01, -0.055, 0.13],
    [0.0, 0.235, -0.02],    // neck
    [0.075, 0.135, -0.015], // left_collar
    [-0.075, 0.135, -0.015],
    [0.0, 0.11, 0.03],     // head
    [0.105, 0.035, -0.01], // left_shoulder
    [-0.105, 0.035, -0.01],
    [0.265, 0.0, -0.01], // left_elbow
    [-0.265, 0.0, -0.01],
    [0.25, 0.0, 0.0], // left_wrist
    [-0.25, 0.0, 0.0],
];

/// Distance from the head joint to the top of the head, and from each finger's last joint to its tip,
/// used by the mesh generator and for end-effector positions.
pub const HEAD_TOP_OFFSET: f32 = 0.18;
/// Length from each finger's last joint to its tip (metres), in [`FINGER_NAMES`] order.
pub const FINGERTIP_LENGTHS: [f32; 5] = [0.024, 0.02, 0.022, 0.021, 0.018];

/// A skeleton: names, parents and rest offsets. [`Skeleton::canonical`] is the one all data uses;
/// other instances (with other bone lengths) describe rigs to retarget to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Skeleton {
    /// Offset of each joint from its parent in the rest pose; for the root, its rest position.
    pub offsets: Vec<Vec3>,
}

impl Default for Skeleton {
    fn default() -> Self {
        Self::canonical()
    }
}

impl Skeleton {
    /// The canonical 52-joint skeleton (1.75 m tall, feet on y = 0 in the rest pose).
    pub fn canonical() -> Self {
        let mut offsets = Vec::with_capacity(JOINT_COUNT);
        offsets.extend(BODY_OFFSETS.iter().map(|o| Vec3::from_array(*o)));
        offsets.extend(LEFT_FINGER_OFFSETS.iter().map(|o| Vec3::from_array(*o)));
        offsets.extend(LEFT_FINGER_OFFSETS.iter().map(|o| Vec3::new(-o[0], o[1], o[2])));
        Self { offsets }
    }

    /// Number of joints ([`JOINT_COUNT`] for the canonical skeleton).
    pub fn joint_count(&self) -> usize {
        self.offsets.len()
    }

    /// Height of the pelvis above the floor in the rest pose.
    pub fn rest_pelvis_height(&self) -> f32 {
        self.offsets[PELVIS].y
    }

    /// Length of the left leg chain (hip -> knee -> ankle), used to scale root motion between rigs.
    pub fn leg_length(&self) -> f32 {
        self.offsets[LEFT_KNEE].length() + self.offsets[LEFT_ANKLE].length()
    }

    /// World positions of all joints in the rest pose.
    pub fn rest_positions(&self) -> Vec<Vec3> {
        let pose = Pose::rest(self);
        self.forward_kinematics(&pose).positions
    }

    /// Forward kinematics: local rotations + root translation -> world joint positions and rotations.
    pub fn forward_kinematics(&self, pose: &Pose) -> WorldPose {
        let n = self.offsets.len();
        let mut positions = vec![Vec3::ZERO; n];
        let mut rotations = vec![Quat::IDENTITY; n];
        self.forward_kinematics_into(pose, &mut positions, &mut rotations);
        WorldPose { positions, rotations }
    }

    /// Allocation-free forward kinematics into caller-owned buffers of length `joint_count()`.
    pub fn forward_kinematics_into(&self, pose: &Pose, positions: &mut [Vec3], rotations: &mut [Quat]) {
        for j in 0..self.offsets.len() {
            match PARENTS[j] {
                None => {
                    positions[j] = pose.root_translation;
                    rotations[j] = pose.local_rotations[j];
                }
                Some(p) => {
                    rotations[j] = rotations[p] * pose.local_rotations[j];
                    positions[j] = positions[p] + rotations[p] * self.offsets[j];
                }
            }
        }
    }
}

/// One pose of the canonical skeleton: the pelvis position in the world and every joint's rotation
/// relative to its parent (the pelvis' relative to the world).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// World position of the pelvis (metres).
    pub root_translation: Vec3,
    /// Rotation of each joint relative to its parent (the pelvis' relative to the world), indexed by
    /// [`JointId`].
    pub local_rotations: Vec<Quat>,
}

impl Pose {
    /// The rest (T-) pose of a skeleton.
    pub fn rest(skeleton: &Skeleton) -> Self {
        Self {
            root_translation: skeleton.offsets[PELVIS],
            local_rotations: vec![Quat::IDENTITY; skeleton.joint_count()],
        }
    }

    /// Mirrors the pose across the YZ plane (x -> -x), swapping left and right joints.
    /// Valid for the canonical skeleton, whose right side mirrors its left.
    pub fn mirrored(&self) -> Self {
        let m = |q: Quat| Quat::from_xyzw(q.x, -q.y, -q.z, q.w);
        let mut local_rotations = vec![Quat::IDENTITY; self.local_rotations.len()];
        for (j, q) in self.local_rotations.iter().enumerate() {
            local_rotations[mirror_joint(j)] = m(*q);
        }
        let t = self.root_translation;
        Self { root_translation: Vec3::new(-t.x, t.y, t.z), local_rotations }
    }

    /// Spherical interpolation between two poses (linear for the root translation).
    pub fn interpolate(&self, other: &Pose, t: f32) -> Pose {
        Pose {
            root_translation: self.root_translation.lerp(other.root_translation, t),
            local_rotations: self
                .local_rotations
                .iter()
                .zip(&other.local_rotations)
                .map(|(a, b)| a.slerp(*b, t).normalize())
                .collect(),
        }
    }

    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        self.root_translation.is_finite() && self.local_rotations.iter().all(|q| q.is_finite())
    }
}

/// The child joint whose direction defines joint `j`'s bone (None for the toes, the head and the
/// fingertips). Retargeting aligns bones by these directions, in both directions.
pub fn bone_child(j: JointId) -> Option<JointId> {
    Some(match j {
        PELVIS => SPINE1,
        LEFT_HIP => LEFT_KNEE,
        RIGHT_HIP => RIGHT_KNEE,
        SPINE1 => SPINE2,
        LEFT_KNEE => LEFT_ANKLE,
        RIGHT_KNEE => RIGHT_ANKLE,
        SPINE2 => SPINE3,
        LEFT_ANKLE => LEFT_FOOT,
        RIGHT_ANKLE => RIGHT_FOOT,
        SPINE3 => NECK,
        NECK => HEAD,
        LEFT_COLLAR => LEFT_SHOULDER,
        RIGHT_COLLAR => RIGHT_SHOULDER,
        LEFT_SHOULDER => LEFT_ELBOW,
        RIGHT_SHOULDER => RIGHT_ELBOW,
        LEFT_ELBOW => LEFT_WRIST,
        RIGHT_ELBOW => RIGHT_WRIST,
        LEFT_WRIST => LEFT_HAND_FIRST + 6,
        RIGHT_WRIST => RIGHT_HAND_FIRST + 6,
        j if j >= LEFT_HAND_FIRST && (j - LEFT_HAND_FIRST) % 3 != 2 => j + 1,
        _ => return None,
    })
}

/// Local rotations of one hand's 15 finger joints for a curl between 0 (flat, the rest pose) and 1
/// (a loose fist). Each segment bends towards the palm (-Y in the rest pose) about the axis
/// perpendicular to its rest direction; the thumb bends less. `0.2` is a relaxed hand.
pub fn finger_curl_rotations(skeleton: &Skeleton, hand: Hand, curl: f32) -> [Quat; FINGER_JOINTS_PER_HAND] {
    // Maximum flexion per segment (proximal, middle, distal), radians.
    const FINGER_MAX: [f32; 3] = [1.4, 1.6, 1.1];
    const THUMB_MAX: [f32; 3] = [0.5, 0.8, 0.9];
    let mut out = [Quat::IDENTITY; FINGER_JOINTS_PER_HAND];
    let first = hand.fingers().start;
    for finger in 0..5 {
        for seg in 0..3 {
            let j = first + finger * 3 + seg;
            // The segment's rest direction: towards its child, or along itself for the last one.
            let dir = if seg < 2 { skeleton.offsets[j + 1] } else { skeleton.offsets[j] };
            let axis = dir.cross(Vec3::NEG_Y).try_normalize().unwrap_or(Vec3::Z);
            let max = if finger == 0 { THUMB_MAX[seg] } else { FINGER_MAX[seg] };
            out[finger * 3 + seg] = Quat::from_axis_angle(axis, curl.clamp(0.0, 1.0) * max);
        }
    }
    out
}

/// The curl of a relaxed hand (used for locomotion and for imported capture without fingers).
pub const RELAXED_CURL: f32 = 0.2;

/// World-space joint positions and rotations produced by forward kinematics.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldPose {
    /// World position of each joint (metres), indexed by [`JointId`].
    pub positions: Vec<Vec3>,
    /// World rotation of each joint, indexed by [`JointId`].
    pub rotations: Vec<Quat>,
}

/// A neutral standing pose (arms down at the sides, elbows and fingers relaxed), at the origin
/// facing +Z: where a character starts when no earlier motion exists.
pub fn standing_pose(skeleton: &Skeleton) -> Pose {
    let mut pose = Pose::rest(skeleton);
    // The rest pose holds the arms out along +-X; lower them by ~80 degrees about the forward axis.
    pose.local_rotations[LEFT_SHOULDER] = Quat::from_rotation_z(-1.4);
    pose.local_rotations[RIGHT_SHOULDER] = Quat::from_rotation_z(1.4);
    // Forearms bend slightly forward (+Z): about -Y for the left arm, +Y for the right.
    pose.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(-0.25);
    pose.local_rotations[RIGHT_ELBOW] = Quat::from_rotation_y(0.25);
    for hand in Hand::BOTH {
        let curl = finger_curl_rotations(skeleton, hand, RELAXED_CURL);
        for (k, j) in hand.fingers().enumerate() {
            pose.local_rotations[j] = curl[k];
        }
    }
    pose
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_precede_children_and_names_are_unique() {
        for (j, p) in PARENTS.iter().enumerate() {
            if let Some(p) = p {
                assert!(*p < j);
            } else {
                assert_eq!(j, PELVIS);
            }
        }
        let mut names = JOINT_NAMES.to_vec();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), JOINT_COUNT);
        assert_eq!(joint_by_name("right_wrist"), Some(RIGHT_WRIST));
        assert_eq!(PARENTS[RIGHT_HAND_FIRST + 4], Some(RIGHT_HAND_FIRST + 3));
        assert_eq!(PARENTS[RIGHT_HAND_FIRST + 3], Some(RIGHT_WRIST));
    }

    #[test]
    fn curled_fingers_move_towards_the_palm() {
        let sk = Skeleton::canonical();
        for hand in Hand::BOTH {
            let mut pose = Pose::rest(&sk);
            let curl = finger_curl_rotations(&sk, hand, 1.0);
            for (k, j) in hand.fingers().enumerate() {
                pose.local_rotations[j] = curl[k];
            }
            let rest = sk.rest_positions();
            let w = sk.forward_kinematics(&pose);
            for f in 1..5 {
                let last = hand.fingers().start + f * 3 + 2;
                assert!(w.positions[last].y < rest[last].y - 0.02, "{} finger {f}", JOINT_NAMES[last]);
            }
            assert_eq!(finger_curl_rotations(&sk, hand, 0.0), [Quat::IDENTITY; FINGER_JOINTS_PER_HAND]);
        }
    }

    #[test]
    fn rest_pose_proportions() {
        let sk = Skeleton::canonical();
        let p = sk.rest_positions();
        // Feet on the floor, head top about 1.75 m, arms horizontal, left at +X.
        assert!(p[LEFT_ANKLE].y > 0.05 && p[LEFT_ANKLE].y < 0.12, "{}", p[LEFT_ANKLE]);
        assert!(p[LEFT_FOOT].y.abs() < 0.03);
        let top = p[HEAD].y + HEAD_TOP_OFFSET;
        assert!((top - 1.75).abs() < 0.03, "height {top}");
        assert!((p[LEFT_WRIST].y - p[LEFT_SHOULDER].y).abs() < 1e-6);
        assert!(p[LEFT_WRIST].x > 0.6 && p[RIGHT_WRIST].x < -0.6);
        assert!(p[LEFT_FOOT].z > p[LEFT_ANKLE].z, "feet point forward (+Z)");
    }

    #[test]
    fn right_side_mirrors_left() {
        let sk = Skeleton::canonical();
        for j in 0..JOINT_COUNT {
            let m = mirror_joint(j);
            assert_eq!(mirror_joint(m), j);
            let (a, b) = (sk.offsets[j], sk.offsets[m]);
            assert!((a - Vec3::new(-b.x, b.y, b.z)).length() < 1e-7, "{}", JOINT_NAMES[j]);
        }
    }

    #[test]
    fn fk_matches_hand_computation_and_mirroring_commutes() {
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        pose.root_translation = Vec3::new(1.0, 0.9, -2.0);
        pose.local_rotations[PELVIS] = Quat::from_rotation_y(0.7);
        pose.local_rotations[LEFT_SHOULDER] = Quat::from_rotation_z(-1.2);
        pose.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(0.5);
        pose.local_rotations[RIGHT_KNEE] = Quat::from_rotation_x(0.9);
        let w = sk.forward_kinematics(&pose);
        let r_sh = pose.local_rotations[PELVIS] * pose.local_rotations[LEFT_SHOULDER];
        let elbow = w.positions[LEFT_SHOULDER] + r_sh * sk.offsets[LEFT_ELBOW];
        assert!((w.positions[LEFT_ELBOW] - elbow).length() < 1e-6);
        // Bone lengths are preserved by FK.
        for j in 1..JOINT_COUNT {
            let p = PARENTS[j].unwrap();
            let l = (w.positions[j] - w.positions[p]).length();
            assert!((l - sk.offsets[j].length()).abs() < 1e-5);
        }
        let wm = sk.forward_kinematics(&pose.mirrored());
        for j in 0..JOINT_COUNT {
            let a = w.positions[j];
            let b = wm.positions[mirror_joint(j)];
            assert!((a - Vec3::new(-b.x, b.y, b.z)).length() < 1e-5, "{}", JOINT_NAMES[j]);
        }
    }
}
