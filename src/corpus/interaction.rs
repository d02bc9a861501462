//! Synthesized interactions on top of real locomotion: pick-and-place (reach, grasp, lift, carry, put
//! down, release), sitting down on a chair or sofa and standing up, and idling with weight shifts.
//!
//! Everything is kinematic. The walks come from the locomotion synthesizer (real walking bent along
//! paths); around them the body is keyframed relative to the standing pose the walk ends in (pelvis
//! drop and pitch, spine bend), the feet stay planted by leg IK, the arms reach by arm IK, and fingers
//! close on the object by a collision search against the object's primitive (the same primitive the
//! quality check measures with). Knees and elbows are solved as hinges about the axes of the joint
//! limits, and every frame is clamped into the limits.
//!
//! Timing is eased (minimum-jerk) so that phases start and end at rest and join without jumps; each
//! phase starts from the exact last pose of the one before.

use bevy::math::{Mat3, Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::corpus::locomotion::LocomotionLibrary;
use crate::corpus::quality::{hand_contact_points, object_surface_distance};
use crate::corpus::{CorpusClip, GraspEvent};
use crate::motion::ObjectTrack;
use crate::motion::{ActionLabel, FPS, MotionClip};
use crate::scene::objects::{OBJECT_KINDS, object_mesh};
use crate::skeleton::ik::{TwoBoneChain, set_world_rotation, solve_hinge};
use crate::skeleton::limits::{JointLimits, joint_limits};
use crate::skeleton::rotation::{heading_of, wrap_angle};
use crate::skeleton::{
    FINGER_JOINTS_PER_HAND, HEAD, Hand, LEFT_ANKLE, LEFT_HIP, NECK, PARENTS, PELVIS, Pose, RELAXED_CURL, RIGHT_ANKLE,
    RIGHT_HIP, SPINE1, SPINE2, SPINE3, Skeleton, WorldPose, finger_curl_rotations,
};

/// What to synthesize: minutes of pick-and-place episodes and of sit episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct InteractionSetSpec {
    /// Minutes of pick-and-place episodes to make (at least; the last episode may overshoot).
    pub pick_place_minutes: f32,
    /// Minutes of sit episodes to make (at least).
    pub sit_minutes: f32,
    /// Seed every episode's generator is derived from.
    pub seed: u64,
}

/// A walk to synthesize (the fields of `locomotion::PathRequest`).
#[derive(Clone, Debug, PartialEq)]
pub struct WalkRequest {
    /// Floor polyline (x, z) the pelvis follows, at least 2 points.
    pub points: Vec<Vec2>,
    /// Cruise speed (m/s).
    pub speed: f32,
    /// Heading at the start (rad, 0 faces +Z); `None` starts facing along the path.
    pub start_heading: Option<f32>,
    /// Heading to turn to in place at the end (rad); `None` keeps the path's final direction.
    pub end_heading: Option<f32>,
    /// Standing frames before the walk.
    pub start_idle_frames: usize,
    /// Standing frames after the walk.
    pub end_idle_frames: usize,
}

/// What the interaction synthesizer needs from locomotion. Implemented by the locomotion library;
/// tests use a procedural walker.
pub trait Locomotion {
    /// A standing pose of real capture.
    fn idle_pose(&self, rng: &mut ChaCha8Rng) -> Pose;
    /// A walk along `req.points` (x, z on the floor), starting and ending idle.
    fn walk(&self, req: &WalkRequest, rng: &mut ChaCha8Rng) -> Result<MotionClip, InteractionError>;
}

/// Why an episode could not be synthesized.
#[derive(Debug, thiserror::Error)]
pub enum InteractionError {
    /// The walk could not be synthesized (the locomotion error's message).
    #[error("locomotion failed: {0}")]
    Locomotion(String),
    /// The walk came back with no frames.
    #[error("the walk clip has no frames")]
    EmptyWalk,
    /// The object kind has no mesh in `scene::objects`.
    #[error("unknown object kind {0:?}")]
    UnknownObject(String),
    /// The finished episode (`pick-place` or `sit`) has non-finite values.
    #[error("the synthesized {0} episode is not finite")]
    NonFinite(&'static str),
}

/// Frames over which the fingers close before contact (and open after release).
pub const FINGER_CLOSE_FRAMES: usize = 8;
/// Gap the closing fingers stop at, from the object's surface (m).
const FINGER_CONTACT_GAP: f32 = 0.003;
/// Gap the fingers and hand keep above a supporting surface (m).
const SURFACE_CLEARANCE: f32 = 0.006;
/// Heights of the surfaces objects are taken from and put on (m).
pub const SURFACE_HEIGHTS: (f32, f32) = (0.4, 1.3);
/// Seat heights of chairs (m); sofas are a little lower.
pub const CHAIR_SEAT_HEIGHTS: (f32, f32) = (0.40, 0.50);
/// Seat heights of sofas (m).
pub const SOFA_SEAT_HEIGHTS: (f32, f32) = (0.38, 0.45);

/// The palm's centre on its skin, in the wrist frame of the left hand (the right mirrors x).
const LEFT_PALM: Vec3 = Vec3::new(0.05, -0.02, -0.005);

// ---- timing ------------------------------------------------------------------------------------

/// Minimum-jerk ease 0 -> 1 (zero velocity and acceleration at both ends).
fn ease(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (t * (6.0 * t - 15.0) + 10.0)
}

/// `ease` over the sub-interval `[a, b]` of `s`.
fn window(s: f32, a: f32, b: f32) -> f32 {
    ease((s - a) / (b - a).max(1e-6))
}

/// A smooth 0 -> 1 -> 0 bump peaking at `peak`.
fn bump(s: f32, peak: f32) -> f32 {
    if s < peak { ease(s / peak.max(1e-6)) } else { 1.0 - ease((s - peak) / (1.0 - peak).max(1e-6)) }
}

/// A C1 path through `points` reached at parameter values `times` (increasing from 0 to 1): cubic
/// Hermite pieces with Catmull-Rom tangents inside and zero velocity at both ends.
fn path_through(points: &[Vec3], times: &[f32], s: f32) -> Vec3 {
    let n = points.len();
    let s = s.clamp(0.0, 1.0);
    let tangent = |i: usize| {
        if i == 0 || i == n - 1 {
            Vec3::ZERO
        } else {
            (points[i + 1] - points[i - 1]) / (times[i + 1] - times[i - 1]).max(1e-6)
        }
    };
    let i = (0..n - 1).find(|&i| s <= times[i + 1]).unwrap_or(n - 2);
    let dt = (times[i + 1] - times[i]).max(1e-6);
    let u = ((s - times[i]) / dt).clamp(0.0, 1.0);
    let (u2, u3) = (u * u, u * u * u);
    points[i] * (2.0 * u3 - 3.0 * u2 + 1.0)
        + tangent(i) * dt * (u3 - 2.0 * u2 + u)
        + points[i + 1] * (-2.0 * u3 + 3.0 * u2)
        + tangent(i + 1) * dt * (u3 - u2)
}

/// Length of a path sampled at 24 points.
fn path_length(path: impl Fn(f32) -> Vec3) -> f32 {
    (1..=24).map(|i| path(i as f32 / 24.0).distance(path((i - 1) as f32 / 24.0))).sum()
}

/// Frames for a hand movement along a path of `length` m: a mean speed of about 0.6 m/s (the eased
/// peak is near twice that), at least `min_s` seconds.
fn movement_frames(length: f32, min_s: f32) -> usize {
    frames_of((0.35 + length / 0.6).max(min_s))
}

fn frames_of(seconds: f32) -> usize {
    (seconds * FPS).round().max(2.0) as usize
}

fn yaw(a: f32) -> Quat {
    Quat::from_rotation_y(a)
}

// ---- the rig: IK that respects the limits --------------------------------------------------------

/// A planted foot: where its ankle is and how it is turned.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FootPlant {
    ankle: Vec3,
    rotation: Quat,
}

struct Rig {
    sk: Skeleton,
    limits: &'static JointLimits,
}

impl Rig {
    fn new() -> Self {
        Self { sk: Skeleton::canonical(), limits: joint_limits() }
    }

    fn fk(&self, pose: &Pose) -> WorldPose {
        self.sk.forward_kinematics(pose)
    }

    /// Two-bone IK with the middle joint a hinge about its limit's flex axis: flexes it by the angle that
    /// puts the end at `target`, then turns the root so the chain points at the target with the middle
    /// joint bulging towards `pole`. `flex_sign` is the sign of a flexion about the axis (knees +,
    /// elbows -). Returns the residual distance.
    fn hinge_ik(&self, pose: &mut Pose, chain: TwoBoneChain, flex_sign: f32, target: Vec3, pole: Vec3) -> f32 {
        let w = self.fk(pose);
        let h = self.limits.flex_axis(chain.mid).unwrap_or(Vec3::X);
        let parent = PARENTS[chain.root].map_or(Quat::IDENTITY, |p| w.rotations[p]);
        solve_hinge(&self.sk, pose, chain, h, flex_sign, w.positions[chain.root], parent, target, pole);
        let after = self.fk(pose);
        after.positions[chain.end].distance(target)
    }

    fn foot_plants(&self, pose: &Pose) -> [FootPlant; 2] {
        let w = self.fk(pose);
        [LEFT_ANKLE, RIGHT_ANKLE].map(|j| FootPlant { ankle: w.positions[j], rotation: w.rotations[j] })
    }

    /// Solves both legs so the ankles sit at the plants, knees pointing over the feet.
    fn plant_legs(&self, pose: &mut Pose, plants: &[FootPlant; 2]) {
        for (side, plant) in Hand::BOTH.into_iter().zip(plants) {
            let chain = TwoBoneChain::leg(side);
            let w = self.fk(pose);
            let foot_forward = yaw(heading_of(plant.rotation)) * Vec3::Z;
            let pole = (w.positions[chain.root] + plant.ankle) * 0.5 + foot_forward;
            self.hinge_ik(pose, chain, 1.0, plant.ankle, pole);
            let w = self.fk(pose);
            set_world_rotation(pose, &w.rotations, chain.end, plant.rotation);
            for j in [chain.root, chain.mid, chain.end] {
                pose.local_rotations[j] = self.limits.clamp(j, pose.local_rotations[j]);
            }
        }
    }

    /// Puts a hand's wrist at `position` (arm IK, elbow towards `pole`) turned as `turn` says, without
    /// clamping. Returns how far the arm's joints are outside their limits (rad, summed).
    fn solve_arm(&self, pose: &mut Pose, hand: Hand, position: Vec3, turn: WristTurn, pole: Vec3) -> f32 {
        let chain = TwoBoneChain::arm(hand);
        self.hinge_ik(pose, chain, -1.0, position, pole);
        match turn {
            WristTurn::World(rotation) => {
                let w = self.fk(pose);
                set_world_rotation(pose, &w.rotations, chain.end, rotation);
            }
            WristTurn::Local(local) => pose.local_rotations[chain.end] = local,
        }
        [chain.root, chain.mid, chain.end].iter().map(|&j| self.limits.excess(j, pose.local_rotations[j])).sum()
    }

    /// [`Rig::solve_arm`], then clamped into the limits. Returns the wrist's residual distance.
    fn place_hand(&self, pose: &mut Pose, hand: Hand, position: Vec3, turn: WristTurn, pole: Vec3) -> f32 {
        let chain = TwoBoneChain::arm(hand);
        self.solve_arm(pose, hand, position, turn, pole);
        for j in [chain.root, chain.mid, chain.end] {
            pose.local_rotations[j] = self.limits.clamp(j, pose.local_rotations[j]);
        }
        self.fk(pose).positions[chain.end].distance(position)
    }

    /// Where a hand's elbow should point: down, out and back, in the body's heading frame.
    fn arm_pole(&self, w: &WorldPose, hand: Hand, heading: f32) -> Vec3 {
        let out = if hand == Hand::Left { 1.0 } else { -1.0 };
        w.positions[TwoBoneChain::arm(hand).root] + yaw(heading) * Vec3::new(0.6 * out, -1.0, -0.45)
    }

    fn clamp(&self, pose: &mut Pose) {
        self.limits.clamp_pose(pose);
    }
}

/// How a wrist is turned: in the world, or relative to the forearm (its local rotation).
#[derive(Clone, Copy, Debug, PartialEq)]
enum WristTurn {
    World(Quat),
    Local(Quat),
}

fn palm_local(hand: Hand) -> Vec3 {
    match hand {
        Hand::Left => LEFT_PALM,
        Hand::Right => Vec3::new(-LEFT_PALM.x, LEFT_PALM.y, LEFT_PALM.z),
    }
}

/// The world rotation of a hand whose fingers point along `fingers` and whose palm faces `palm_normal`
/// (the thumb follows). The left hand's fingers run along +X of its frame, the right's along -X, both
/// palms face -Y.
fn hand_rotation(hand: Hand, fingers: Vec3, palm_normal: Vec3) -> Quat {
    let f = fingers.normalize();
    let n = (palm_normal - f * f.dot(palm_normal)).normalize();
    let m = match hand {
        Hand::Left => Mat3::from_cols(f, -n, n.cross(f)),
        Hand::Right => Mat3::from_cols(-f, -n, f.cross(n)),
    };
    Quat::from_mat3(&m).normalize()
}

/// A body posture relative to a standing pose: pelvis drop/back shift, trunk flexion, a turn and roll
/// of the spine towards a target, and the head looking.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Bend {
    drop: f32,
    back: f32,
    lateral: f32,
    pelvis_pitch: f32,
    spine_pitch: f32,
    spine_yaw: f32,
    spine_roll: f32,
    neck_pitch: f32,
}

impl Bend {
    fn scaled(self, k: f32) -> Self {
        Self {
            drop: self.drop * k,
            back: self.back * k,
            lateral: self.lateral * k,
            pelvis_pitch: self.pelvis_pitch * k,
            spine_pitch: self.spine_pitch * k,
            spine_yaw: self.spine_yaw * k,
            spine_roll: self.spine_roll * k,
            neck_pitch: self.neck_pitch * k,
        }
    }

    /// A reaching posture for bend amount `b` (0 upright, 1 deep), turning the trunk by `turn`.
    fn reach(b: f32, turn: f32) -> Self {
        Self {
            drop: 0.30 * b * b,
            back: 0.10 * b,
            lateral: 0.0,
            pelvis_pitch: 0.50 * b,
            spine_pitch: 0.70 * b,
            spine_yaw: turn * b.max(0.3),
            spine_roll: 0.0,
            neck_pitch: -0.35 * b,
        }
    }

    /// Applies the bend to `pose` (a standing pose); the legs must be re-planted afterwards.
    fn apply(&self, pose: &mut Pose) {
        let h = heading_of(pose.local_rotations[PELVIS]);
        let (fwd, left) = (yaw(h) * Vec3::Z, yaw(h) * Vec3::X);
        pose.root_translation += Vec3::NEG_Y * self.drop - fwd * self.back + left * self.lateral;
        pose.local_rotations[PELVIS] =
            (Quat::from_axis_angle(left, self.pelvis_pitch) * pose.local_rotations[PELVIS]).normalize();
        for (j, share) in [(SPINE1, 0.4), (SPINE2, 0.3), (SPINE3, 0.3)] {
            let q = Quat::from_rotation_x(self.spine_pitch * share)
                * Quat::from_rotation_y(self.spine_yaw * share)
                * Quat::from_rotation_z(self.spine_roll * share);
            pose.local_rotations[j] = (pose.local_rotations[j] * q).normalize();
        }
        pose.local_rotations[NECK] = (pose.local_rotations[NECK] * Quat::from_rotation_x(self.neck_pitch)).normalize();
    }
}

// ---- objects and grasps ------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq)]
enum GraspKind {
    /// Palm on the side at this height above the base, fingers wrapping round (upright cylinders).
    Side { height: f32 },
    /// Palm on top, this far back from the top's centre towards the character.
    Top { back: f32 },
}

fn grasp_kind(kind: &str, size: Vec3) -> GraspKind {
    match kind {
        "bottle" => GraspKind::Side { height: 0.10 },
        "cup" => GraspKind::Side { height: 0.05 },
        "can" => GraspKind::Side { height: 0.065 },
        "bowl" => GraspKind::Top { back: size.x * 0.5 - 0.03 },
        "book" => GraspKind::Top { back: 0.05 },
        _ => GraspKind::Top { back: 0.0 },
    }
}

/// A rigid pose (rotation, then translation).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rigid {
    rotation: Quat,
    translation: Vec3,
}

impl Rigid {
    fn inverse(self) -> Self {
        let r = self.rotation.inverse();
        Self { rotation: r, translation: -(r * self.translation) }
    }

    fn then(self, child: Rigid) -> Self {
        Self {
            rotation: (self.rotation * child.rotation).normalize(),
            translation: self.translation + self.rotation * child.translation,
        }
    }
}

fn wrist_of(w: &WorldPose, hand: Hand) -> Rigid {
    Rigid { rotation: w.rotations[hand.wrist()], translation: w.positions[hand.wrist()] }
}

fn object_distance(kind: &str, size: Vec3, object: Rigid, p: Vec3) -> f32 {
    object_surface_distance(kind, size, object.translation, object.rotation, p)
}

/// Closes each finger of `hand` (in `pose`, at the object) until it is [`FINGER_CONTACT_GAP`] from the
/// object's surface or [`SURFACE_CLEARANCE`] above the supporting surface. Returns the 15 finger
/// rotations of the grasp.
fn close_fingers(
    rig: &Rig,
    pose: &Pose,
    hand: Hand,
    kind: &str,
    size: Vec3,
    object: Rigid,
    support_y: f32,
) -> [Quat; FINGER_JOINTS_PER_HAND] {
    let first = hand.fingers().start;
    let mut work = pose.clone();
    let mut out = [Quat::IDENTITY; FINGER_JOINTS_PER_HAND];
    // The finger's clearance (object gap and surface gap, the smaller) at curl `c`.
    let clearance = |finger: usize, c: f32, work: &mut Pose| -> f32 {
        let rots = finger_curl_rotations(&rig.sk, hand, c);
        work.local_rotations[first + finger * 3..first + finger * 3 + 3]
            .copy_from_slice(&rots[finger * 3..finger * 3 + 3]);
        let w = rig.fk(work);
        let pts = hand_contact_points(&rig.sk, &w.positions, &w.rotations, hand);
        // Points per finger in `hand_contact_points`: 1 (wrist) + 4 per finger (3 joints and the tip);
        // the knuckle does not move with its own curl.
        let fp = &pts[1 + finger * 4 + 1..1 + finger * 4 + 4];
        fp.iter()
            .map(|p| {
                (object_distance(kind, size, object, *p) - FINGER_CONTACT_GAP).min(p.y - support_y - SURFACE_CLEARANCE)
            })
            .fold(f32::INFINITY, f32::min)
    };
    for finger in 0..5 {
        const STEPS: usize = 40;
        const MAX_CURL: f32 = 0.9;
        let mut lo = 0.0f32;
        let mut hi = None;
        if clearance(finger, 0.0, &mut work) > 0.0 {
            for step in 1..=STEPS {
                let c = MAX_CURL * step as f32 / STEPS as f32;
                if clearance(finger, c, &mut work) <= 0.0 {
                    hi = Some(c);
                    break;
                }
                lo = c;
            }
            if let Some(mut hi) = hi {
                for _ in 0..10 {
                    let mid = 0.5 * (lo + hi);
                    if clearance(finger, mid, &mut work) > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
            }
        }
        let rots = finger_curl_rotations(&rig.sk, hand, lo);
        out[finger * 3..finger * 3 + 3].copy_from_slice(&rots[finger * 3..finger * 3 + 3]);
        work.local_rotations[first + finger * 3..first + finger * 3 + 3]
            .copy_from_slice(&out[finger * 3..finger * 3 + 3]);
    }
    out
}

fn set_fingers(pose: &mut Pose, hand: Hand, rots: &[Quat; FINGER_JOINTS_PER_HAND]) {
    pose.local_rotations[hand.fingers()].copy_from_slice(rots);
}

fn blend_fingers(a: &[Quat; FINGER_JOINTS_PER_HAND], b: &[Quat; FINGER_JOINTS_PER_HAND], t: f32) -> [Quat; 15] {
    std::array::from_fn(|i| a[i].slerp(b[i], t).normalize())
}

// ---- episode assembly --------------------------------------------------------------------------

/// Frames of an episode under construction; every pushed pose is clamped into the joint limits.
struct Episode<'a> {
    rig: &'a Rig,
    poses: Vec<Pose>,
    labels: Vec<ActionLabel>,
}

impl<'a> Episode<'a> {
    fn new(rig: &'a Rig) -> Self {
        Self { rig, poses: Vec::new(), labels: Vec::new() }
    }

    fn push(&mut self, mut pose: Pose, label: ActionLabel) {
        self.rig.clamp(&mut pose);
        self.poses.push(pose);
        self.labels.push(label);
    }

    fn last(&self) -> &Pose {
        self.poses.last().expect("episodes start with a pose")
    }

    fn len(&self) -> usize {
        self.poses.len()
    }

    fn into_clip(self, name: String) -> MotionClip {
        let mut clip = MotionClip::from_poses(name, &self.poses, ActionLabel::Idle);
        clip.labels = self.labels;
        clip
    }
}

/// Idle with small weight shifts: the pelvis sways sideways (and a little down) over the planted feet,
/// the trunk counter-rolls, the head drifts. `frames` poses, starting exactly at `start`.
pub fn weight_shift_idle(start: &Pose, frames: usize, rng: &mut impl Rng) -> Vec<Pose> {
    let rig = Rig::new();
    let plants = rig.foot_plants(start);
    let h = heading_of(start.local_rotations[PELVIS]);
    let left = yaw(h) * Vec3::X;
    let amplitude = rng.random_range(0.015..0.04);
    let period = rng.random_range(2.5..5.0) * FPS;
    let direction = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let head_yaw = rng.random_range(-0.25..0.25f32);
    let duration = frames.max(1) as f32;
    (0..frames)
        .map(|f| {
            let t = f as f32;
            // Zero at both ends (a full number of half-waves would be needed otherwise): the sway is
            // windowed so the idle returns to the start pose.
            let envelope = bump(t / duration, 0.5);
            let sway = direction * amplitude * (std::f32::consts::TAU * t / period).sin() * envelope.sqrt();
            let mut pose = start.clone();
            pose.root_translation += left * sway - Vec3::Y * (sway.abs() * 0.15);
            pose.local_rotations[SPINE1] =
                (pose.local_rotations[SPINE1] * Quat::from_rotation_z(-sway * 1.5)).normalize();
            pose.local_rotations[HEAD] =
                (pose.local_rotations[HEAD] * Quat::from_rotation_y(head_yaw * envelope)).normalize();
            rig.plant_legs(&mut pose, &plants);
            rig.clamp(&mut pose);
            pose
        })
        .collect()
}

/// A point `min..max` m from `centre` in the direction `heading` (0 = +Z) give or take `spread` rad.
fn random_point_towards(rng: &mut ChaCha8Rng, centre: Vec2, heading: f32, spread: f32, min: f32, max: f32) -> Vec2 {
    let a = heading + rng.random_range(-spread..spread);
    centre + Vec2::new(a.sin(), a.cos()) * rng.random_range(min..max)
}

fn heading_towards(from: Vec2, to: Vec2) -> f32 {
    (to.x - from.x).atan2(to.y - from.y)
}

/// A slightly curved path from `from` to `to` (a bent middle point).
fn curved_path(rng: &mut ChaCha8Rng, from: Vec2, to: Vec2) -> Vec<Vec2> {
    let d = to - from;
    let len = d.length();
    if len < 0.8 {
        return vec![from, to];
    }
    let side = d.perp().normalize_or_zero() * rng.random_range(-0.25..0.25) * len;
    vec![from, from + d * rng.random_range(0.4..0.6) + side, to]
}

fn walk(
    loco: &impl Locomotion,
    rng: &mut ChaCha8Rng,
    points: Vec<Vec2>,
    start_heading: Option<f32>,
    end_heading: Option<f32>,
) -> Result<MotionClip, InteractionError> {
    let req = WalkRequest {
        points,
        speed: rng.random_range(0.85..1.25),
        start_heading,
        end_heading,
        start_idle_frames: rng.random_range(6..15),
        end_idle_frames: rng.random_range(8..15),
    };
    let clip = loco.walk(&req, rng)?;
    if clip.frame_count() == 0 {
        return Err(InteractionError::EmptyWalk);
    }
    Ok(clip)
}

fn pose_heading(pose: &Pose) -> f32 {
    heading_of(pose.local_rotations[PELVIS])
}

/// Smoothed body frames of a walk (pelvis position and heading averaged over about half a second), so
/// that a carried object does not jitter with every step.
fn smoothed_frames(clip: &MotionClip) -> Vec<(Vec3, f32)> {
    const HALF: usize = 7;
    let n = clip.frame_count();
    let headings: Vec<f32> = (0..n).map(|f| heading_of(clip.rotations(f)[PELVIS])).collect();
    (0..n)
        .map(|f| {
            let (a, b) = (f.saturating_sub(HALF), (f + HALF).min(n - 1));
            let m = (b - a + 1) as f32;
            let p = clip.root_translations[a..=b].iter().copied().sum::<Vec3>() / m;
            let (s, c) = headings[a..=b].iter().fold((0.0, 0.0), |(s, c), h| (s + h.sin(), c + h.cos()));
            (p, s.atan2(c))
        })
        .collect()
}

// ---- pick and place ----------------------------------------------------------------------------

/// One reach (or put-down) target: where the wrist goes, the posture, and what is under the hand.
#[derive(Clone, Copy, Debug)]
struct ReachPlan {
    /// The wrist at the target, in the world...
    wrist: Rigid,
    /// ... and its local rotation there (inside the limits), which the reach interpolates towards.
    wrist_local: Quat,
    bend: Bend,
    /// Waypoint the wrist passes through on its way to the target.
    via: Vec3,
    /// The surface under the target.
    surface: Surface,
}

/// A surface objects stand on: its height and the edge of its footprint (a half plane: points with
/// `(p - edge_point) . edge_normal > 0` are over the surface).
#[derive(Clone, Copy, Debug)]
struct Surface {
    y: f32,
    edge_point: Vec3,
    edge_normal: Vec3,
}

impl Surface {
    /// Signed horizontal distance of `p` past the surface's edge (positive over the surface).
    fn past_edge(&self, p: Vec3) -> f32 {
        (p - self.edge_point).dot(self.edge_normal)
    }

    /// `p` pulled back horizontally until it is `margin` outside the edge (unchanged when it already is).
    fn outside(&self, p: Vec3, margin: f32) -> Vec3 {
        p - self.edge_normal * (self.past_edge(p) + margin).max(0.0)
    }

    /// How much `p` is over the surface's footprint as the carry sees it: 1 inside, fading to 0 over
    /// `fade` m before the edge and outside a bounded extent ([`CARRY_SURFACE_DEPTH`] deep,
    /// [`CARRY_SURFACE_HALF_WIDTH`] to either side of the edge point).
    fn carry_weight(&self, p: Vec3, fade: f32) -> f32 {
        let d = self.past_edge(p);
        let along = self.edge_normal.cross(Vec3::Y).normalize_or_zero();
        let lateral = (p - self.edge_point).dot(along).abs();
        window(d, -fade, 0.0)
            * (1.0 - window(d, CARRY_SURFACE_DEPTH, CARRY_SURFACE_DEPTH + fade))
            * (1.0 - window(lateral, CARRY_SURFACE_HALF_WIDTH, CARRY_SURFACE_HALF_WIDTH + fade))
    }
}

impl ReachPlan {
    fn outside(&self, p: Vec3, margin: f32) -> Vec3 {
        self.surface.outside(p, margin)
    }

    /// The wrist's path to the target: from `start`, up or down to the surface's height outside its
    /// edge, then over the surface to the waypoint and onto the target.
    fn path(&self, start: Vec3, s: f32) -> Vec3 {
        // Far enough out that the fingers, a hand's length ahead of the wrist, are outside too.
        let mut pre = self.outside(self.via, 0.14);
        pre.y = self.via.y;
        path_through(&[start, pre, self.via, self.wrist.translation], &[0.0, 0.45, 0.75, 1.0], s)
    }
}

/// Chooses the smallest bend that brings the shoulder within comfortable reach of the wrist target.
fn choose_bend(rig: &Rig, standing: &Pose, plants: &[FootPlant; 2], hand: Hand, wrist: Vec3, turn: f32) -> Bend {
    let arm = TwoBoneChain::arm(hand);
    let reach = rig.sk.offsets[arm.mid].length() + rig.sk.offsets[arm.end].length();
    // Low targets always bend a little, even when the arm alone could reach them.
    let b_min = ((1.0 - wrist.y) / 0.55).clamp(0.0, 1.0) * 0.6;
    for step in 0..=20 {
        let b = b_min + (1.0 - b_min) * step as f32 / 20.0;
        let bend = Bend::reach(b, turn);
        let mut p = standing.clone();
        bend.apply(&mut p);
        rig.plant_legs(&mut p, plants);
        let w = rig.fk(&p);
        if w.positions[arm.root].distance(wrist) < 0.9 * reach {
            return bend;
        }
    }
    Bend::reach(1.0, turn)
}

/// The candidate wrist target that the arm reaches best, least outside its limits, at the target
/// posture (ties go to the smaller preference cost), with its posture. Returns the plan and the chosen candidate's index.
#[allow(clippy::too_many_arguments)]
fn plan_reach(
    rig: &Rig,
    standing: &Pose,
    plants: &[FootPlant; 2],
    hand: Hand,
    candidates: &[(Rigid, f32)],
    turn: f32,
    via_of: impl Fn(Rigid) -> Vec3,
    surface: (f32, Vec3, Vec3),
) -> (ReachPlan, usize) {
    let mut best: Option<(f32, usize, Bend, Quat)> = None;
    let mut last_bend: Option<(Vec3, Bend)> = None;
    for (i, (wrist, preference)) in candidates.iter().enumerate() {
        // Candidates differ mostly in the hand's turn: reuse the bend while the wrist barely moves.
        let bend = match last_bend {
            Some((at, bend)) if at.distance(wrist.translation) < 0.03 => bend,
            _ => choose_bend(rig, standing, plants, hand, wrist.translation, turn),
        };
        last_bend = Some((wrist.translation, bend));
        let mut pose = standing.clone();
        bend.apply(&mut pose);
        rig.plant_legs(&mut pose, plants);
        let w = rig.fk(&pose);
        let pole = rig.arm_pole(&w, hand, pose_heading(&pose));
        let excess = rig.solve_arm(&mut pose, hand, wrist.translation, WristTurn::World(wrist.rotation), pole);
        let residual = rig.fk(&pose).positions[hand.wrist()].distance(wrist.translation);
        let cost = 10.0 * excess + 100.0 * residual + preference;
        if best.as_ref().is_none_or(|b| cost < b.0) {
            let j = hand.wrist();
            best = Some((cost, i, bend, rig.limits.clamp(j, pose.local_rotations[j])));
        }
    }
    let (_, index, bend, wrist_local) = best.expect("at least one candidate");
    let wrist = candidates[index].0;
    let plan = ReachPlan {
        wrist,
        wrist_local,
        bend,
        via: via_of(wrist),
        surface: Surface { y: surface.0, edge_point: surface.1, edge_normal: surface.2 },
    };
    (plan, index)
}

/// The pose of a reach (or put-down) at progress `s` in 0..=1 from `start` (a standing pose, its wrist
/// at `start_wrist` with local rotation `start_local`) to the plan's target. The wrist's local rotation
/// is interpolated, so it stays inside its limits; it arrives a little before the position.
#[allow(clippy::too_many_arguments)]
fn reach_pose(
    rig: &Rig,
    start: &Pose,
    plants: &[FootPlant; 2],
    hand: Hand,
    start_wrist: Vec3,
    start_local: Quat,
    plan: &ReachPlan,
    s: f32,
    fingers: &[Quat; FINGER_JOINTS_PER_HAND],
) -> Pose {
    let mut pose = start.clone();
    plan.bend.scaled(window(s, 0.0, 0.85)).apply(&mut pose);
    rig.plant_legs(&mut pose, plants);
    set_fingers(&mut pose, hand, fingers);
    let target = plan.path(start_wrist, ease(s));
    let local = start_local.slerp(plan.wrist_local, window(s, 0.05, 0.85)).normalize();
    keep_hand_above_surface(rig, &mut pose, hand, target, WristTurn::Local(local), plan);
    pose
}

/// How far before a surface's edge (m) the raise of [`keep_hand_above_surface`] fades in.
const EDGE_FADE: f32 = 0.03;
/// The same while carrying (only where the raise is needed: the carry spreads it out in time, see
/// [`CARRY_RAISE_FRAMES`]).
const CARRY_EDGE_FADE: f32 = 0.03;
/// Frames over which the carry's raise of the hand over a surface eases in and out. The walking body
/// sweeps the hand over a surface's edge several centimetres a frame, so a raise that faded in over
/// the edge in space would rise tens of centimetres in a frame or two; eased over 0.8 s a raise of
/// 0.35 m changes by at most 2.7 cm a frame.
const CARRY_RAISE_FRAMES: usize = 24;
/// Extent of a surface's footprint while carrying: up to this far past its edge (m) and this far to
/// either side of its edge point (the objects stand within a few tens of centimetres of it), so that
/// the hand is not raised over a table's line far from the table itself.
const CARRY_SURFACE_DEPTH: f32 = 1.0;
const CARRY_SURFACE_HALF_WIDTH: f32 = 0.9;

/// The smallest curve at or above `values` whose every peak eases in and out over `frames` frames:
/// each value holds at its frame and falls off with [`ease`] over `frames` frames either side, so the
/// curve changes by at most `1.875 * max(values) / frames` from one frame to the next.
fn eased_envelope(values: &[f32], frames: usize) -> Vec<f32> {
    let n = values.len();
    let frames = frames.max(1);
    (0..n)
        .map(|f| {
            let lo = f.saturating_sub(frames);
            let hi = (f + frames).min(n.saturating_sub(1));
            (lo..=hi).map(|g| values[g] * (1.0 - ease(f.abs_diff(g) as f32 / frames as f32))).fold(0.0f32, f32::max)
        })
        .collect()
}

/// Places the hand, raising the wrist when a hand point over the surface's footprint would be below the
/// surface. The raise fades in over the last centimetres before the edge,
/// so that it stays continuous from frame to frame.
fn keep_hand_above_surface(rig: &Rig, pose: &mut Pose, hand: Hand, target: Vec3, turn: WristTurn, plan: &ReachPlan) {
    let heading = pose_heading(pose);
    let pole = |w: &WorldPose| rig.arm_pole(w, hand, heading);
    keep_hand_above_surfaces(rig, pose, hand, target, turn, &pole, &[plan.surface], EDGE_FADE, false);
}

/// [`keep_hand_above_surface`] over several surfaces, the raise fading in over `fade` m before each
/// edge (and, with `footprint`, outside the carry's bounded footprint, see [`Surface::carry_weight`]),
/// the elbow towards `pole` (of the pose's world joints). Returns how far the target was raised.
#[allow(clippy::too_many_arguments)]
fn keep_hand_above_surfaces(
    rig: &Rig,
    pose: &mut Pose,
    hand: Hand,
    target: Vec3,
    turn: WristTurn,
    pole: &dyn Fn(&WorldPose) -> Vec3,
    surfaces: &[Surface],
    fade: f32,
    footprint: bool,
) -> f32 {
    let mut raised = target;
    for _ in 0..4 {
        let w = rig.fk(pose);
        rig.place_hand(pose, hand, raised, turn, pole(&w));
        let w = rig.fk(pose);
        let points = hand_contact_points(&rig.sk, &w.positions, &w.rotations, hand);
        let deficit = surfaces
            .iter()
            .flat_map(|s| {
                points.iter().map(move |p| {
                    let weight = if footprint { s.carry_weight(*p, fade) } else { window(s.past_edge(*p), -fade, 0.0) };
                    weight * (s.y + SURFACE_CLEARANCE * 0.5 - p.y)
                })
            })
            .fold(0.0f32, f32::max);
        if deficit <= 1e-4 {
            break;
        }
        raised.y += deficit;
    }
    raised.y - target.y
}

/// Parameters of one pick-and-place episode (all sampled by [`pick_place_episode`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PickPlaceParams {
    /// The hand that grasps and carries the object.
    pub hand: Hand,
    /// Object kind, one of `scene::objects::OBJECT_KINDS`.
    pub kind: String,
    /// Height of the surface the object is picked up from (m; sampled within [`SURFACE_HEIGHTS`]).
    pub from_height: f32,
    /// Height of the surface it is put down on (m; sampled within [`SURFACE_HEIGHTS`]).
    pub to_height: f32,
}

/// One pick-and-place episode: idle, walk to a surface, reach, grasp, lift, carry to another surface,
/// put down, release, retract, idle. Either hand; surfaces 0.4-1.3 m high; any approach direction.
pub fn pick_place_episode(loco: &impl Locomotion, rng: &mut ChaCha8Rng) -> Result<CorpusClip, InteractionError> {
    let params = PickPlaceParams {
        hand: if rng.random_bool(0.5) { Hand::Left } else { Hand::Right },
        kind: OBJECT_KINDS[rng.random_range(0..OBJECT_KINDS.len())].to_string(),
        from_height: rng.random_range(SURFACE_HEIGHTS.0..SURFACE_HEIGHTS.1),
        to_height: rng.random_range(SURFACE_HEIGHTS.0..SURFACE_HEIGHTS.1),
    };
    pick_place_episode_with(loco, &params, rng)
}

/// Samples where the object stands relative to the standing character: (lateral towards the hand,
/// forward) in the heading frame, and the distance of the surface's edge in front of the pelvis.
fn sample_placement(rng: &mut ChaCha8Rng, hand: Hand, height: f32) -> (Vec2, f32) {
    let side = if hand == Hand::Left { 1.0 } else { -1.0 };
    // Low surfaces are reached with a bent trunk, which carries the shoulder forward.
    let low = ((1.0 - height) / 0.6).clamp(0.0, 1.0);
    let forward = rng.random_range(0.46..0.58) + 0.08 * low;
    let lateral = side * rng.random_range(0.05..0.22);
    // The edge stays clear of the hand held in front of the hip (see `carry_wrist_local`).
    let edge = rng.random_range(0.33..0.38);
    (Vec2::new(lateral, forward), edge)
}

/// Distances in front of the pelvis to try an object at: the sampled one, then nearer, but always
/// at least 8 cm past the surface's edge.
fn placement_depths(sampled: f32, edge: f32) -> impl Iterator<Item = f32> + Clone {
    [0.0, 0.06, 0.12].into_iter().map(move |d| (sampled - d).max(edge + 0.08))
}

/// (palm turn, finger pitch, preference cost) of the grasps tried around the sampled palm turn.
fn grasp_candidates(grasp: GraspKind, sampled_turn: f32) -> Vec<(f32, f32, f32)> {
    let mut out = Vec::new();
    match grasp {
        GraspKind::Side { .. } => {
            for k in -3..=3 {
                let dt = k as f32 * 0.2;
                for pitch in [0.0, 0.15, 0.3, 0.45, 0.6] {
                    out.push(((sampled_turn + dt).clamp(0.1, 1.6), pitch, 0.1 * dt.abs() + 0.05 * pitch));
                }
            }
        }
        GraspKind::Top { .. } => {
            for k in -2..=4 {
                let dt = k as f32 * 0.3;
                out.push((sampled_turn - 0.85 + dt, 0.0, 0.1 * dt.abs()));
            }
        }
    }
    out
}

/// [`pick_place_episode`] with chosen hand, object and surface heights.
pub fn pick_place_episode_with(
    loco: &impl Locomotion,
    params: &PickPlaceParams,
    rng: &mut ChaCha8Rng,
) -> Result<CorpusClip, InteractionError> {
    let rig = Rig::new();
    let hand = params.hand;
    let kind = params.kind.as_str();
    let size = object_mesh(kind).ok_or_else(|| InteractionError::UnknownObject(kind.to_string()))?.1;
    let grasp = grasp_kind(kind, size);
    let side = if hand == Hand::Left { 1.0 } else { -1.0 };
    let wrist_joint = hand.wrist();

    // 1. Walk to the first surface, facing it.
    let mut ep = Episode::new(&rig);
    approach_first_surface(&mut ep, loco, rng)?;
    let s0 = ep.last().clone();
    let plants0 = rig.foot_plants(&s0);
    let heading_a = pose_heading(&s0);

    // 2. The object on the first surface, in front of the reaching shoulder, and the grasp.
    let (plan_a, object_a, object_yaw_a) =
        place_first_object(&rig, (&s0, &plants0), hand, (grasp, size), params.from_height, rng);

    // 3. Reach and grasp.
    let Grasped { relaxed, fingers: grasp_fingers, grasp_frame, held_pose, hand_at_grasp, object_in_hand } =
        reach_and_grasp(&mut ep, (&s0, &plants0), hand, &plan_a, (kind, size, object_a), params.from_height, rng);

    // 4. The carry walk to the second surface; the object stays upright, turned with the body.
    // Away from the first surface, arriving at the second from its open side.
    let from = Vec2::new(s0.root_translation.x, s0.root_translation.z);
    let stand_b = random_point_towards(rng, from, heading_a + std::f32::consts::PI, 1.4, 2.0, 4.5);
    let face_b = heading_towards(from, stand_b) + rng.random_range(-1.4..1.4);
    let path = curved_path(rng, from, stand_b);
    let walk2 = walk(loco, rng, path, Some(heading_a), Some(face_b))?;
    let body = smoothed_frames(&walk2);
    // In front of the hip, short of the surface's edge.
    let carry_wrist_local =
        Vec3::new(side * rng.random_range(0.17..0.22), rng.random_range(0.03..0.13), rng.random_range(0.12..0.18));
    let carry_target = |f: usize, object_yaw: f32| -> Rigid {
        let (p, h) = body[f];
        let rotation = (yaw(h + object_yaw) * object_in_hand.rotation.inverse()).normalize();
        Rigid { rotation, translation: p + yaw(h) * carry_wrist_local }
    };
    // The object's turn relative to the body while carried: as grasped, or turned as little as keeps the
    // wrist inside its limits.
    let grasped_yaw = object_yaw_a - heading_a;
    let carry_yaw = {
        let walk0 = walk2.pose(0);
        let w = rig.fk(&walk0);
        let pole = rig.arm_pole(&w, hand, body[0].1);
        let mut best = (f32::INFINITY, grasped_yaw);
        for k in [0.0f32, 0.3, -0.3, 0.6, -0.6, 0.9, -0.9, 1.2, -1.2, 1.6, -1.6] {
            let target = carry_target(0, grasped_yaw + k);
            let mut pose = walk0.clone();
            let cost = 10.0
                * rig.solve_arm(&mut pose, hand, target.translation, WristTurn::World(target.rotation), pole)
                + 0.05 * k.abs();
            if cost < best.0 {
                best = (cost, grasped_yaw + k);
            }
        }
        best.1
    };
    // The hand in the carry hold, kept above both surfaces (as the lift and the put-down keep it): a
    // hold low in front of the hip can be under a high surface's top while the body stands at it, and
    // the lift ends and the put-down starts from this pose, so the hand rises over the edge here
    // rather than jumping up in their first frame.
    // The raise needed frame by frame changes as fast as the body sweeps the hand over an edge, so
    // the carry raises the hand by an eased envelope of it (see [`CARRY_RAISE_FRAMES`]), topped up
    // only where that still leaves a hand point under a surface.
    let carry_pose = |f: usize, raise: f32, surfaces: &[Surface]| -> (Pose, f32) {
        let mut pose = walk2.pose(f);
        set_fingers(&mut pose, hand, &grasp_fingers);
        let target = carry_target(f, carry_yaw);
        let pole = |w: &WorldPose| rig.arm_pole(w, hand, body[f].1);
        let turn = WristTurn::World(target.rotation);
        let at = target.translation + Vec3::Y * raise;
        let more = keep_hand_above_surfaces(&rig, &mut pose, hand, at, turn, &pole, surfaces, CARRY_EDGE_FADE, true);
        (pose, raise + more)
    };

    // 5. Lift: up off the surface, then to the carry hold of the walk's first frame, unbending.
    let lift_extra = rng.random_range(0.0..0.25);
    // The second surface, where the walk ends, facing it.
    let walk2_end = walk2.pose(walk2.frame_count() - 1);
    let heading_b = pose_heading(&walk2_end);
    let (rel_b, edge_b) = sample_placement(rng, hand, params.to_height);
    let fwd_b = yaw(heading_b) * Vec3::Z;
    let floor_b = Vec3::new(walk2_end.root_translation.x, params.to_height, walk2_end.root_translation.z);
    let surfaces =
        [plan_a.surface, Surface { y: params.to_height, edge_point: floor_b + fwd_b * edge_b, edge_normal: fwd_b }];
    let needed: Vec<f32> = (0..walk2.frame_count()).map(|f| carry_pose(f, 0.0, &surfaces).1).collect();
    let carry_raise = eased_envelope(&needed, CARRY_RAISE_FRAMES);
    let carry0 = carry_pose(0, carry_raise[0], &surfaces).0;
    let plants_carry0 = rig.foot_plants(&carry0);
    let carry0_wrist = rig.fk(&carry0).positions[wrist_joint];
    let held_local = held_pose.local_rotations[wrist_joint];
    let carry0_local = carry0.local_rotations[wrist_joint];
    let lift_via = hand_at_grasp.translation + Vec3::Y * 0.12;
    let lift_plan = ReachPlan {
        wrist: hand_at_grasp,
        wrist_local: held_local,
        bend: plan_a.bend,
        via: lift_via,
        surface: plan_a.surface,
    };
    let lift_path = |s: f32| {
        // Up, back over the edge, down to the carry hold.
        let mut back = lift_plan.outside(carry0_wrist, 0.04);
        back.y = lift_via.y;
        path_through(&[hand_at_grasp.translation, lift_via, back, carry0_wrist], &[0.0, 0.3, 0.65, 1.0], s)
    };
    let lift_frames = movement_frames(path_length(lift_path), 0.8) + frames_of(lift_extra);
    let lift_at = |i: usize, lift_frames: usize| {
        let s = i as f32 / lift_frames as f32;
        let e = ease(s);
        let mut pose = s0.interpolate(&carry0, e);
        plan_a.bend.scaled(1.0 - window(s, 0.15, 1.0)).apply(&mut pose);
        let plants = lerp_plants(&plants0, &plants_carry0, window(s, 0.3, 1.0));
        rig.plant_legs(&mut pose, &plants);
        set_fingers(&mut pose, hand, &grasp_fingers);
        let target = lift_path(e);
        let local = held_local.slerp(carry0_local, window(s, 0.2, 1.0)).normalize();
        let w = rig.fk(&pose);
        let pole_heading = heading_a + wrap_angle(body[0].1 - heading_a) * e;
        let pole = rig.arm_pole(&w, hand, pole_heading);
        rig.place_hand(&mut pose, hand, target, WristTurn::Local(local), pole);
        keep_hand_above_surface(&rig, &mut pose, hand, target, WristTurn::Local(local), &lift_plan);
        pose
    };
    for pose in paced(&rig, &held_pose, lift_frames, lift_at) {
        ep.push(pose, ActionLabel::Carry);
    }
    for f in 1..walk2.frame_count() {
        ep.push(carry_pose(f, carry_raise[f], &surfaces).0, ActionLabel::Carry);
    }

    // 6. Put down on the second surface, at the object turn that suits the wrist best.
    let s2 = ep.last().clone();
    let s2_free = walk2.pose(walk2.frame_count() - 1);
    let plants2 = rig.foot_plants(&s2);
    let surface_b = SurfaceSpot { rel: rel_b, edge: edge_b, floor: floor_b, heading: heading_b };
    let hold = Hold { hand, fingers: grasp_fingers, object_in_hand };
    let (placed, object_b, plan_b) = put_down(&mut ep, &s2, &plants2, &hold, &surface_b, carry_yaw, params.to_height);

    // 7. Release (the fingers open) and retract to the walk's own free arm, unbending.
    let release_frame = ep.len();
    release_and_retract(&mut ep, &placed, &hold, &relaxed, &plan_b, (&s2_free, &plants2), rng);
    let end = ep.last().clone();
    for p in weight_shift_idle(&end, rng.random_range(20..60), rng).into_iter().skip(1) {
        ep.push(p, ActionLabel::Idle);
    }

    // 8. The object track: resting, then rigidly in the hand, then resting on the second surface.
    let (positions, rotations) = object_track(&ep, &hold, (grasp_frame, release_frame), object_a, object_b);
    let name = format!("synthetic pick-place {kind} {hand:?}");
    let mut out = CorpusClip::synthetic(ep.into_clip(name));
    out.object = Some(ObjectTrack { kind: kind.to_string(), size, positions, rotations });
    out.grasps.push(GraspEvent { hand, grasp_frame, release_frame });
    if out.clip.validate().is_err() {
        return Err(InteractionError::NonFinite("pick-place"));
    }
    Ok(out)
}

/// Where the object stands on the first surface (in front of the reaching shoulder, at a random
/// turn, moved nearer the edge when the arm cannot reach it there) and the reach that grasps it from
/// `s0`. Returns the reach plan, the object's place and its yaw.
fn place_first_object(
    rig: &Rig,
    (s0, plants0): (&Pose, &[FootPlant; 2]),
    hand: Hand,
    (grasp, size): (GraspKind, Vec3),
    height: f32,
    rng: &mut ChaCha8Rng,
) -> (ReachPlan, Rigid, f32) {
    let side = if hand == Hand::Left { 1.0 } else { -1.0 };
    let heading_a = pose_heading(s0);
    let w0 = rig.fk(s0);
    let (rel_a, edge_a) = sample_placement(rng, hand, height);
    let (fwd_a, left_a) = (yaw(heading_a) * Vec3::Z, yaw(heading_a) * Vec3::X);
    let floor_a = Vec3::new(s0.root_translation.x, height, s0.root_translation.z);
    let object_yaw_a = match grasp {
        // Boxes lie roughly square to the approach; cylinders at any turn.
        GraspKind::Top { .. } => heading_a + rng.random_range(-0.3..0.3),
        GraspKind::Side { .. } => rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
    };
    // The object where sampled, or nearer the edge when the arm cannot reach it there.
    let objects_a: Vec<Rigid> = placement_depths(rel_a.y, edge_a)
        .map(|forward| Rigid { rotation: yaw(object_yaw_a), translation: floor_a + left_a * rel_a.x + fwd_a * forward })
        .collect();
    let sampled_turn = rng.random_range(0.6..1.1f32);
    let grasps = grasp_candidates(grasp, sampled_turn);
    let w0_ref = &w0;
    let grasps_ref = &grasps;
    let candidates: Vec<(Rigid, f32)> = objects_a
        .iter()
        .enumerate()
        .flat_map(|(k, object)| {
            grasps_ref.iter().map(move |&(turn, pitch, preference)| {
                (grasp_wrist(w0_ref, hand, size, grasp, *object, turn, pitch), preference + 0.3 * k as f32)
            })
        })
        .collect();
    let trunk_turn = side * 0.25 * rel_a.x.abs() / 0.22;
    let (plan_a, chosen) = plan_reach(
        rig,
        s0,
        plants0,
        hand,
        &candidates,
        trunk_turn,
        |wrist| {
            let object = objects_a.iter().min_by(|a, b| {
                a.translation.distance(wrist.translation).total_cmp(&b.translation.distance(wrist.translation))
            });
            approach_via(grasp, wrist.translation, *object.unwrap_or(&objects_a[0]), height, size)
        },
        (height, floor_a + fwd_a * edge_a, fwd_a),
    );
    (plan_a, objects_a[chosen / grasps.len()], object_yaw_a)
}

/// Idle, then a walk to the first surface, facing it. The surface is in front of the stand point; the
/// walk comes from the open side, never through it.
fn approach_first_surface(
    ep: &mut Episode,
    loco: &impl Locomotion,
    rng: &mut ChaCha8Rng,
) -> Result<(), InteractionError> {
    let stand_a = random_point_towards(rng, Vec2::ZERO, 0.0, std::f32::consts::PI, 0.0, 2.0);
    let face_a = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
    let start = random_point_towards(rng, stand_a, face_a + std::f32::consts::PI, 1.4, 2.0, 4.5);
    let start_heading = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
    let path = curved_path(rng, start, stand_a);
    let walk1 = walk(loco, rng, path, Some(start_heading), Some(face_a))?;
    let idle_frames = rng.random_range(20..60);
    for p in weight_shift_idle(&walk1.pose(0), idle_frames, rng) {
        ep.push(p, ActionLabel::Idle);
    }
    for f in 1..walk1.frame_count() {
        ep.push(walk1.pose(f), walk1.labels[f]);
    }
    Ok(())
}

/// What the reach and grasp leave: the relaxed and the grasping fingers, the first frame of contact,
/// the pose holding the object, the wrist there and the object in the wrist's frame.
struct Grasped {
    relaxed: [Quat; FINGER_JOINTS_PER_HAND],
    fingers: [Quat; FINGER_JOINTS_PER_HAND],
    grasp_frame: usize,
    held_pose: Pose,
    hand_at_grasp: Rigid,
    object_in_hand: Rigid,
}

/// Reach from `s0` (feet at `plants0`) along `plan_a`: the fingers relaxed until the last frames,
/// where they close to the grasp found at the contact pose; then a short hold. `object`: the kind, its
/// size and where it stands, on a support at height `support_y`.
fn reach_and_grasp(
    ep: &mut Episode,
    (s0, plants0): (&Pose, &[FootPlant; 2]),
    hand: Hand,
    plan_a: &ReachPlan,
    (kind, size, object_a): (&str, Vec3, Rigid),
    support_y: f32,
    rng: &mut ChaCha8Rng,
) -> Grasped {
    let rig = ep.rig;
    let wrist_joint = hand.wrist();
    let relaxed = finger_curl_rotations(&rig.sk, hand, RELAXED_CURL);
    let start_wrist = rig.fk(s0).positions[wrist_joint];
    let start_local = s0.local_rotations[wrist_joint];
    let reach_frames = movement_frames(path_length(|s| plan_a.path(start_wrist, s)), 0.8);
    let mut contact = reach_pose(rig, s0, plants0, hand, start_wrist, start_local, plan_a, 1.0, &relaxed);
    rig.clamp(&mut contact);
    let grasp_fingers = close_fingers(rig, &contact, hand, kind, size, object_a, support_y);
    let reach_at = |i: usize, reach_frames: usize| {
        let s = i as f32 / reach_frames as f32;
        let closing = (i + FINGER_CLOSE_FRAMES).saturating_sub(reach_frames) as f32 / FINGER_CLOSE_FRAMES as f32;
        let fingers = blend_fingers(&relaxed, &grasp_fingers, ease(closing));
        reach_pose(rig, s0, plants0, hand, start_wrist, start_local, plan_a, s, &fingers)
    };
    let reach = paced(rig, s0, reach_frames, reach_at);
    let reach_frames = reach.len();
    for (k, pose) in reach.into_iter().enumerate() {
        let i = k + 1;
        let label = if i + FINGER_CLOSE_FRAMES > reach_frames { ActionLabel::Grasp } else { ActionLabel::Reach };
        ep.push(pose, label);
    }
    let grasp_frame = ep.len() - 1;
    let held_pose = ep.last().clone();
    let hand_at_grasp = wrist_of(&rig.fk(&held_pose), hand);
    // The object in the hand's frame, from the pose actually pushed.
    let object_in_hand = hand_at_grasp.inverse().then(object_a);
    for _ in 0..rng.random_range(6..12) {
        ep.push(held_pose.clone(), ActionLabel::Grasp);
    }
    Grasped { relaxed, fingers: grasp_fingers, grasp_frame, held_pose, hand_at_grasp, object_in_hand }
}

/// Where on a surface the object goes: its offset from the stand point (`rel`), the surface's edge
/// distance, the floor point under the stand point at the surface's height, the body's heading.
struct SurfaceSpot {
    rel: Vec2,
    edge: f32,
    floor: Vec3,
    heading: f32,
}

/// The hand holding the object: which, its fingers, the object in the hand's frame.
struct Hold {
    hand: Hand,
    fingers: [Quat; FINGER_JOINTS_PER_HAND],
    object_in_hand: Rigid,
}

/// Put-down: the reach onto the second surface, at the object turn that suits the wrist best, from
/// `s2` (the carry's last pose, feet at `plants2`). Returns the placed pose, where the object was put
/// (settled upright onto the surface) and the reach's plan (the retract leaves by it).
fn put_down(
    ep: &mut Episode,
    s2: &Pose,
    plants2: &[FootPlant; 2],
    hold: &Hold,
    spot: &SurfaceSpot,
    carry_yaw: f32,
    height: f32,
) -> (Pose, Rigid, ReachPlan) {
    let rig = ep.rig;
    let (hand, object_in_hand) = (hold.hand, hold.object_in_hand);
    let side = if hand == Hand::Left { 1.0 } else { -1.0 };
    let wrist_joint = hand.wrist();
    let (fwd_b, left_b) = (yaw(spot.heading) * Vec3::Z, yaw(spot.heading) * Vec3::X);
    let place_candidates: Vec<(Rigid, f32)> = placement_depths(spot.rel.y, spot.edge)
        .enumerate()
        .flat_map(|(depth, forward)| {
            let base_b = spot.floor + left_b * spot.rel.x + fwd_b * forward;
            [0.0f32, 0.3, -0.3, 0.6, -0.6, 0.9, -0.9].into_iter().map(move |k| {
                let object_b = Rigid { rotation: yaw(spot.heading + carry_yaw + k), translation: base_b };
                (object_b.then(object_in_hand.inverse()), 0.05 * k.abs() + 0.3 * depth as f32)
            })
        })
        .collect();
    let (plan_b, _) = plan_reach(
        rig,
        s2,
        plants2,
        hand,
        &place_candidates,
        side * 0.25 * spot.rel.x.abs() / 0.22,
        // Come down onto the surface from above.
        |wrist| wrist.translation + Vec3::Y * 0.08 - fwd_b * 0.04,
        (height, spot.floor + fwd_b * spot.edge, fwd_b),
    );
    let w2 = rig.fk(s2);
    let start_wrist_b = w2.positions[wrist_joint];
    let start_local_b = s2.local_rotations[wrist_joint];
    let place_frames = movement_frames(path_length(|s| plan_b.path(start_wrist_b, s)), 0.9);
    let place_at = |i: usize, place_frames: usize| {
        let s = i as f32 / place_frames as f32;
        reach_pose(rig, s2, plants2, hand, start_wrist_b, start_local_b, &plan_b, s, &hold.fingers)
    };
    for pose in paced(rig, s2, place_frames, place_at) {
        ep.push(pose, ActionLabel::Place);
    }
    let placed = ep.last().clone();
    // The object where the hand actually put it, settled upright onto the surface.
    let put = wrist_of(&rig.fk(&placed), hand).then(object_in_hand);
    let object_b = Rigid {
        rotation: yaw(heading_of(put.rotation)),
        translation: Vec3::new(put.translation.x, height, put.translation.z),
    };
    (placed, object_b, plan_b)
}

/// Release (the fingers open) and retract to the walk's own free arm (`free`: the carry walk's last
/// pose and the feet's plants), unbending, the hand kept above the surface.
fn release_and_retract(
    ep: &mut Episode,
    placed: &Pose,
    hold: &Hold,
    relaxed: &[Quat; FINGER_JOINTS_PER_HAND],
    plan_b: &ReachPlan,
    (s2_free, plants2): (&Pose, &[FootPlant; 2]),
    rng: &mut ChaCha8Rng,
) {
    let rig = ep.rig;
    let hand = hold.hand;
    let wrist_joint = hand.wrist();
    for i in 1..=FINGER_CLOSE_FRAMES {
        let mut pose = placed.clone();
        let opening = ease(i as f32 / FINGER_CLOSE_FRAMES as f32);
        set_fingers(&mut pose, hand, &blend_fingers(&hold.fingers, relaxed, opening));
        ep.push(pose, ActionLabel::Place);
    }
    let released = ep.last().clone();
    let placed_wrist = rig.fk(&released).positions[wrist_joint];
    let released_local = released.local_rotations[wrist_joint];
    let retract_seconds = rng.random_range(1.4..1.8);
    let retract_up = placed_wrist + Vec3::Y * 0.08;
    // Far enough out that the fingers, a hand's length ahead of the wrist, are outside too.
    let mut retract_to = plan_b.outside(retract_up, 0.14);
    retract_to.y = retract_up.y;
    let mut unbent = s2_free.clone();
    rig.plant_legs(&mut unbent, plants2);
    let unbent_wrist = rig.fk(&unbent).positions[wrist_joint];
    // The path's times by the lengths of its legs (each at least 15% of the way), so that the long way
    // down from a high surface is not rushed.
    let retract_times = {
        let legs =
            [placed_wrist.distance(retract_up), retract_up.distance(retract_to), retract_to.distance(unbent_wrist)];
        let total: f32 = legs.iter().map(|l| l.max(0.01)).sum();
        let mut w = legs.map(|l| (l.max(0.01) / total).max(0.15));
        let sum: f32 = w.iter().sum();
        w.iter_mut().for_each(|x| *x /= sum);
        [0.0, w[0], w[0] + w[1], 1.0]
    };
    let retract_path =
        |free_wrist: Vec3, s: f32| path_through(&[placed_wrist, retract_up, retract_to, free_wrist], &retract_times, s);
    // The hand's way down from a high surface is long: at least the usual pace of a hand movement over
    // the part of the retract that moves the wrist.
    let retract_frames = {
        let length = path_length(|s| retract_path(unbent_wrist, s));
        frames_of(retract_seconds).max((movement_frames(length, 0.0) as f32 / 0.85).ceil() as usize)
    };
    let arm = TwoBoneChain::arm(hand);
    for i in 1..=retract_frames {
        let s = i as f32 / retract_frames as f32;
        let mut pose = s2_free.clone();
        plan_b.bend.scaled(1.0 - window(s, 0.1, 1.0)).apply(&mut pose);
        rig.plant_legs(&mut pose, plants2);
        set_fingers(&mut pose, hand, relaxed);
        // Lift the hand off, back over the edge and down to the walk's free arm by IK, kept above the
        // surface all the way, then hand the arm over to the free arm (by then only the elbow's swing
        // differs). A blend of the joints alone from the raised arm would swing the hand forward and
        // down through a high surface.
        let free = rig.fk(&pose);
        let free_wrist = free.positions[wrist_joint];
        let free_local = pose.local_rotations[wrist_joint];
        let mut lifted = pose.clone();
        let target = retract_path(free_wrist, window(s, 0.0, 0.85));
        let local = released_local.slerp(free_local, window(s, 0.3, 0.85)).normalize();
        keep_hand_above_surface(rig, &mut lifted, hand, target, WristTurn::Local(local), plan_b);
        let k = window(s, 0.8, 1.0);
        for j in [arm.root, arm.mid, arm.end] {
            pose.local_rotations[j] = lifted.local_rotations[j].slerp(pose.local_rotations[j], k).normalize();
        }
        ep.push(pose, ActionLabel::Place);
    }
}

/// The object's track over the episode: resting at `object_a` until the grasp, rigidly in the hand
/// until the release, then resting at `object_b`.
fn object_track(
    ep: &Episode,
    hold: &Hold,
    (grasp_frame, release_frame): (usize, usize),
    object_a: Rigid,
    object_b: Rigid,
) -> (Vec<Vec3>, Vec<Quat>) {
    let mut positions = Vec::with_capacity(ep.len());
    let mut rotations = Vec::with_capacity(ep.len());
    for (f, pose) in ep.poses.iter().enumerate() {
        let o = if f < grasp_frame {
            object_a
        } else if f < release_frame {
            wrist_of(&ep.rig.fk(pose), hold.hand).then(hold.object_in_hand)
        } else {
            object_b
        };
        positions.push(o.translation);
        rotations.push(o.rotation);
    }
    (positions, rotations)
}

/// Largest distance any joint moves from frame to frame along `first`, then `poses`.
fn max_joint_step(rig: &Rig, first: &Pose, poses: &[Pose]) -> f32 {
    let mut last = rig.fk(first).positions;
    let mut worst = 0.0f32;
    for p in poses {
        let w = rig.fk(p).positions;
        worst = last.iter().zip(&w).map(|(a, b)| a.distance(*b)).fold(worst, f32::max);
        last = w;
    }
    worst
}

/// Largest joint step a hand movement may take (m a frame); [`paced`] slows movements down to it.
const MAX_MOVEMENT_STEP: f32 = 0.08;

/// The poses `pose_at(i, frames)` for `i` in `1..=frames` of a movement from `first`, with `frames`
/// stretched (up to three times) until no joint moves more than [`MAX_MOVEMENT_STEP`] a frame: an arm
/// passing close to its shoulder swings its elbow round fast, faster than the wrist's own pace.
fn paced(rig: &Rig, first: &Pose, frames: usize, pose_at: impl Fn(usize, usize) -> Pose) -> Vec<Pose> {
    let mut frames = frames.max(1);
    let mut poses: Vec<Pose> = (1..=frames).map(|i| pose_at(i, frames)).collect();
    for _ in 0..3 {
        let step = max_joint_step(rig, first, &poses);
        if step <= MAX_MOVEMENT_STEP {
            break;
        }
        frames = ((frames as f32 * step / (0.95 * MAX_MOVEMENT_STEP)).ceil() as usize).min(4 * frames);
        poses = (1..=frames).map(|i| pose_at(i, frames)).collect();
    }
    poses
}

fn lerp_plants(a: &[FootPlant; 2], b: &[FootPlant; 2], t: f32) -> [FootPlant; 2] {
    std::array::from_fn(|i| FootPlant {
        ankle: a[i].ankle.lerp(b[i].ankle, t),
        rotation: a[i].rotation.slerp(b[i].rotation, t).normalize(),
    })
}

/// Where the wrist must be for a grasp. Side grasps put the palm on the object's side at the grasp
/// height, facing its axis, turned `turn` rad from the line of approach towards the body's middle, the
/// fingers wrapping round it and pitched down by `pitch`. Top grasps put the palm on the top, the
/// fingers along the approach turned `turn` rad towards the middle.
fn grasp_wrist(
    standing: &WorldPose,
    hand: Hand,
    size: Vec3,
    grasp: GraspKind,
    object: Rigid,
    turn: f32,
    pitch: f32,
) -> Rigid {
    let shoulder = standing.positions[TwoBoneChain::arm(hand).root];
    let heading = heading_of(standing.rotations[PELVIS]);
    let medial = yaw(heading) * if hand == Hand::Left { Vec3::NEG_X } else { Vec3::X };
    let mut approach = object.translation - shoulder;
    approach.y = 0.0;
    let approach = approach.normalize_or(yaw(heading) * Vec3::Z);
    let radius = 0.5 * size.x.min(size.z);
    let (contact, normal, fingers) = match grasp {
        GraspKind::Side { height } => {
            let n = (approach * turn.cos() + medial * turn.sin()).normalize();
            let mut f = Vec3::Y.cross(n);
            if f.dot(approach) < 0.0 {
                f = -f;
            }
            let f = (f * pitch.cos() - Vec3::Y * pitch.sin()).normalize();
            (object.translation + Vec3::Y * height - n * radius, n, f)
        }
        GraspKind::Top { back } => {
            let top = object.translation + Vec3::Y * size.y - approach * back;
            let f = (approach * turn.cos() + medial * turn.sin()).normalize();
            (top, Vec3::NEG_Y, f)
        }
    };
    let rotation = hand_rotation(hand, fingers, normal);
    Rigid { rotation, translation: contact - rotation * palm_local(hand) }
}

/// The waypoint a reaching wrist passes on its way to the grasp: back along the palm normal and up for
/// side grasps, straight above for top grasps; never below the surface plus some clearance.
fn approach_via(grasp: GraspKind, wrist: Vec3, object: Rigid, surface_y: f32, size: Vec3) -> Vec3 {
    let mut via = match grasp {
        GraspKind::Side { .. } => {
            let mut away = wrist - object.translation;
            away.y = 0.0;
            wrist + away.normalize_or(Vec3::Z) * 0.08 + Vec3::Y * 0.05
        }
        GraspKind::Top { .. } => wrist + Vec3::Y * 0.1,
    };
    via.y = via.y.max(surface_y + size.y + 0.06);
    via
}

// ---- sitting -----------------------------------------------------------------------------------

/// One sit episode: walk to a chair (or sofa), turn the back to it, sit down, sit a few seconds, stand
/// up (leaning forward first) and walk away.
pub fn sit_episode(loco: &impl Locomotion, rng: &mut ChaCha8Rng) -> Result<CorpusClip, InteractionError> {
    let rig = Rig::new();
    let sofa = rng.random_bool(0.3);
    let seat_height = if sofa {
        rng.random_range(SOFA_SEAT_HEIGHTS.0..SOFA_SEAT_HEIGHTS.1)
    } else {
        rng.random_range(CHAIR_SEAT_HEIGHTS.0..CHAIR_SEAT_HEIGHTS.1)
    };
    // The seat faces `facing`; the character ends the walk facing the same way, its back to the seat,
    // having come from the open side in front of it.
    let stand = random_point_towards(rng, Vec2::ZERO, 0.0, std::f32::consts::PI, 0.0, 2.0);
    let facing = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
    let start = random_point_towards(rng, stand, facing, 1.4, 2.0, 4.5);
    let start_heading = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
    let path = curved_path(rng, start, stand);
    let walk1 = walk(loco, rng, path, Some(start_heading), Some(facing))?;

    let mut ep = Episode::new(&rig);
    for p in weight_shift_idle(&walk1.pose(0), rng.random_range(15..45), rng) {
        ep.push(p, ActionLabel::Idle);
    }
    for f in 0..walk1.frame_count() {
        ep.push(walk1.pose(f), walk1.labels[f]);
    }
    let s0 = ep.last().clone();
    let plants0 = rig.foot_plants(&s0);
    let heading = pose_heading(&s0);
    let fwd = yaw(heading) * Vec3::Z;
    let back = if sofa { rng.random_range(0.40..0.46) } else { rng.random_range(0.34..0.40) };
    let seated_offset = -fwd * back + Vec3::Y * (seat_height + 0.145 - s0.root_translation.y);
    let seated_pitch = if sofa { rng.random_range(-0.25..-0.12) } else { rng.random_range(-0.1..0.05) };
    let seated_spine = if sofa { 0.12 } else { rng.random_range(0.0..0.12) };
    let lean = Bend {
        pelvis_pitch: rng.random_range(0.45..0.6),
        spine_pitch: rng.random_range(0.3..0.45),
        neck_pitch: -0.25,
        ..Default::default()
    };
    let hands_on_thighs = rng.random_bool(0.75);

    // The seated posture at progress `settle` (0 standing .. 1 seated) with lean `lean_k`.
    let sit_pose = |base: &Pose, plants: &[FootPlant; 2], settle_h: f32, settle_v: f32, lean_k: f32, arms: f32| {
        let mut pose = base.clone();
        let off = Vec3::new(seated_offset.x, 0.0, seated_offset.z) * settle_h + Vec3::Y * seated_offset.y * settle_v;
        let bend = Bend {
            drop: -off.y,
            back: -off.dot(fwd),
            pelvis_pitch: seated_pitch * settle_v + lean.pelvis_pitch * lean_k,
            spine_pitch: seated_spine * settle_v + lean.spine_pitch * lean_k,
            neck_pitch: lean.neck_pitch * lean_k,
            ..Default::default()
        };
        bend.apply(&mut pose);
        rig.plant_legs(&mut pose, plants);
        if hands_on_thighs && arms > 0.0 {
            let w = rig.fk(&pose);
            for hand in Hand::BOTH {
                let (hip, knee) = match hand {
                    Hand::Left => (LEFT_HIP, crate::skeleton::LEFT_KNEE),
                    Hand::Right => (RIGHT_HIP, crate::skeleton::RIGHT_KNEE),
                };
                let on_thigh = w.positions[hip].lerp(w.positions[knee], 0.7) + Vec3::Y * 0.1;
                let rot = yaw(heading)
                    * Quat::from_rotation_y(if hand == Hand::Left {
                        -std::f32::consts::FRAC_PI_2
                    } else {
                        std::f32::consts::FRAC_PI_2
                    });
                let target = on_thigh - rot * palm_local(hand) + Vec3::Y * 0.02;
                let mut ik = pose.clone();
                let pole = rig.arm_pole(&w, hand, heading);
                rig.place_hand(&mut ik, hand, target, WristTurn::World(rot), pole);
                let arm = TwoBoneChain::arm(hand);
                for j in [arm.root, arm.mid, arm.end] {
                    pose.local_rotations[j] = pose.local_rotations[j].slerp(ik.local_rotations[j], arms).normalize();
                }
            }
        }
        pose
    };

    // Sit down: back first, then down; the lean peaks midway.
    let down_frames = frames_of(rng.random_range(1.4..2.0));
    for i in 1..=down_frames {
        let s = i as f32 / down_frames as f32;
        let pose =
            sit_pose(&s0, &plants0, window(s, 0.0, 0.85), window(s, 0.15, 1.0), bump(s, 0.5), window(s, 0.3, 1.0));
        ep.push(pose, ActionLabel::SitDown);
    }
    // Sit: breathing, a look around.
    let seated = ep.last().clone();
    let sit_frames = frames_of(rng.random_range(2.0..5.0));
    let look = rng.random_range(-0.5..0.5f32);
    let breath_period = rng.random_range(3.0..4.5) * FPS;
    for i in 1..=sit_frames {
        let s = i as f32 / sit_frames as f32;
        let mut pose = seated.clone();
        let breath = 0.02 * (std::f32::consts::TAU * i as f32 / breath_period).sin() * bump(s, 0.5);
        pose.local_rotations[SPINE3] = (pose.local_rotations[SPINE3] * Quat::from_rotation_x(breath)).normalize();
        pose.local_rotations[HEAD] =
            (pose.local_rotations[HEAD] * Quat::from_rotation_y(look * bump(s, 0.4))).normalize();
        ep.push(pose, ActionLabel::Sit);
    }
    // Stand up: lean forward first, then rise, ending in the next walk's first pose.
    let away =
        random_point_towards(rng, Vec2::new(s0.root_translation.x, s0.root_translation.z), heading, 1.4, 2.0, 4.5);
    let from = Vec2::new(s0.root_translation.x, s0.root_translation.z);
    let path = curved_path(rng, from, away);
    let walk2 = walk(loco, rng, path, Some(heading), None)?;
    let s1 = walk2.pose(0);
    let plants1 = rig.foot_plants(&s1);
    let up_frames = frames_of(rng.random_range(1.3..1.8));
    for i in 1..=up_frames {
        let s = i as f32 / up_frames as f32;
        let base = s0.interpolate(&s1, window(s, 0.4, 1.0));
        let plants = lerp_plants(&plants0, &plants1, window(s, 0.5, 1.0));
        let pose = sit_pose(
            &base,
            &plants,
            1.0 - window(s, 0.1, 0.85),
            1.0 - window(s, 0.25, 1.0),
            bump(s, 0.35),
            1.0 - window(s, 0.2, 0.8),
        );
        ep.push(pose, ActionLabel::StandUp);
    }
    for f in 1..walk2.frame_count() {
        ep.push(walk2.pose(f), walk2.labels[f]);
    }
    let end = ep.last().clone();
    for p in weight_shift_idle(&end, rng.random_range(15..45), rng).into_iter().skip(1) {
        ep.push(p, ActionLabel::Idle);
    }
    let name = format!("synthetic sit {}", if sofa { "sofa" } else { "chair" });
    let mut out = CorpusClip::synthetic(ep.into_clip(name));
    out.seat_height = Some(seat_height);
    if out.clip.validate().is_err() {
        return Err(InteractionError::NonFinite("sit"));
    }
    Ok(out)
}

/// A standing idle clip with weight shifts, from one of the library's idle poses.
pub fn idle_episode(loco: &impl Locomotion, seconds: f32, rng: &mut ChaCha8Rng) -> CorpusClip {
    let mut start = loco.idle_pose(rng);
    finger_relax(&mut start);
    let poses = weight_shift_idle(&start, frames_of(seconds), rng);
    CorpusClip::synthetic(MotionClip::from_poses("synthetic idle", &poses, ActionLabel::Idle))
}

fn finger_relax(pose: &mut Pose) {
    let sk = Skeleton::canonical();
    for hand in Hand::BOTH {
        set_fingers(pose, hand, &finger_curl_rotations(&sk, hand, RELAXED_CURL));
    }
}

/// Pick-and-place and sit episodes on top of the library's real walks and standing poses, until the
/// requested minutes of each are reached; deterministic for a seed.
pub fn synthesize_interactions(lib: &LocomotionLibrary, spec: &InteractionSetSpec) -> Vec<CorpusClip> {
    synthesize_interactions_with(lib, spec)
}

/// [`synthesize_interactions`] over any [`Locomotion`]. Each episode draws from its own generator,
/// seeded from the set's seed and the episode's number; an episode whose walk fails is skipped.
pub fn synthesize_interactions_with(loco: &impl Locomotion, spec: &InteractionSetSpec) -> Vec<CorpusClip> {
    let mut out = Vec::new();
    let kinds: [(f32, u64); 2] = [(spec.pick_place_minutes, 1), (spec.sit_minutes, 2)];
    for (minutes, stream) in kinds {
        let want = (minutes.max(0.0) * 60.0 * FPS) as usize;
        let mut have = 0usize;
        let mut index = 0u64;
        let mut failures = 0;
        while have < want && failures < 100 {
            let mut rng = ChaCha8Rng::seed_from_u64(
                spec.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ (stream << 56)
                    ^ index.wrapping_mul(0xD6E8_FEB8_6659_FD93),
            );
            index += 1;
            let episode = if stream == 1 { pick_place_episode(loco, &mut rng) } else { sit_episode(loco, &mut rng) };
            match episode {
                Ok(clip) => {
                    have += clip.clip.frame_count();
                    out.push(clip);
                }
                Err(_) => failures += 1,
            }
        }
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::corpus::quality::{check_clip, hand_object_distance};
    use crate::skeleton::limits::limit_violations;
    use crate::skeleton::{LEFT_ELBOW, LEFT_KNEE, LEFT_SHOULDER, RIGHT_SHOULDER};

    /// A procedural walker standing in for the locomotion library in tests: the body glides along the
    /// path (turning in place at the ends), the feet step on a fixed cadence and stay planted between
    /// steps, legs by hinge IK, arms swinging.
    pub(crate) struct TestWalker;

    const PELVIS_Y: f32 = 0.87;
    const ANKLE_Y: f32 = 0.075;
    const STEP_FRAMES: usize = 13;
    const SWING_FRAMES: usize = 12;

    fn ideal_feet(p: Vec2, h: f32) -> [FootPlant; 2] {
        [0.1f32, -0.1].map(|x| FootPlant {
            ankle: Vec3::new(p.x, ANKLE_Y, p.y) + yaw(h) * Vec3::new(x, 0.0, -0.02),
            rotation: yaw(h),
        })
    }

    fn body_pose(rig: &Rig, p: Vec2, h: f32, swing: f32, feet: &[FootPlant; 2]) -> Pose {
        let mut pose = Pose::rest(&rig.sk);
        pose.root_translation = Vec3::new(p.x, PELVIS_Y, p.y);
        pose.local_rotations[PELVIS] = yaw(h);
        pose.local_rotations[LEFT_SHOULDER] = Quat::from_rotation_z(-1.25) * Quat::from_rotation_y(-0.2 * swing);
        pose.local_rotations[RIGHT_SHOULDER] = Quat::from_rotation_z(1.25) * Quat::from_rotation_y(-0.2 * swing);
        for (hand, elbow) in [(Hand::Left, LEFT_ELBOW), (Hand::Right, crate::skeleton::RIGHT_ELBOW)] {
            let axis = rig.limits.flex_axis(elbow).unwrap();
            pose.local_rotations[elbow] = Quat::from_axis_angle(axis, -0.3);
            set_fingers(&mut pose, hand, &finger_curl_rotations(&rig.sk, hand, RELAXED_CURL));
        }
        rig.plant_legs(&mut pose, feet);
        pose
    }

    impl Locomotion for TestWalker {
        fn idle_pose(&self, rng: &mut ChaCha8Rng) -> Pose {
            let rig = Rig::new();
            let h = rng.random_range(-3.0..3.0);
            body_pose(&rig, Vec2::ZERO, h, 0.0, &ideal_feet(Vec2::ZERO, h))
        }

        fn walk(&self, req: &WalkRequest, _rng: &mut ChaCha8Rng) -> Result<MotionClip, InteractionError> {
            let rig = Rig::new();
            if req.points.len() < 2 {
                return Err(InteractionError::Locomotion("fewer than two points".into()));
            }
            // Body frames.
            let mut body: Vec<(Vec2, f32, ActionLabel)> = Vec::new();
            let dir = |a: Vec2, b: Vec2| (b.x - a.x).atan2(b.y - a.y);
            let first_dir = dir(req.points[0], req.points[1]);
            let mut h = req.start_heading.unwrap_or(first_dir);
            for _ in 0..req.start_idle_frames.max(1) {
                body.push((req.points[0], h, ActionLabel::Idle));
            }
            let turn_to = |body: &mut Vec<(Vec2, f32, ActionLabel)>, h: &mut f32, to: f32, at: Vec2| {
                let delta = wrap_angle(to - *h);
                let n = ((delta.abs() / 1.8) * FPS).ceil() as usize;
                for i in 1..=n {
                    body.push((at, *h + delta * ease(i as f32 / n as f32), ActionLabel::Turn));
                }
                *h += delta;
            };
            turn_to(&mut body, &mut h, first_dir, req.points[0]);
            let lengths: Vec<f32> = req.points.windows(2).map(|w| w[0].distance(w[1])).collect();
            let total: f32 = lengths.iter().sum();
            let at = |d: f32| -> Vec2 {
                let mut d = d.clamp(0.0, total);
                for (i, l) in lengths.iter().enumerate() {
                    if d <= *l || i == lengths.len() - 1 {
                        return req.points[i].lerp(req.points[i + 1], (d / l.max(1e-6)).min(1.0));
                    }
                    d -= l;
                }
                req.points[req.points.len() - 1]
            };
            let accel = 0.6 * FPS;
            // Slower than asked: this walker's steps are short.
            let speed = req.speed.min(0.7);
            let cruise = ((total / speed * FPS) - accel).max(0.0);
            let frames = (cruise + accel).ceil().max(2.0) as usize;
            for i in 1..=frames {
                // Trapezoid speed: accelerate over `accel` frames, cruise, decelerate.
                let t = i as f32 / frames as f32;
                let d = total * trapezoid(t, accel / frames as f32);
                let p = at(d);
                let a = at(d - 0.3);
                let b = at(d + 0.3);
                let hh = if a.distance(b) > 1e-3 { dir(a, b) } else { h };
                h = h + wrap_angle(hh - h);
                body.push((p, h, ActionLabel::Walk));
            }
            let end = req.points[req.points.len() - 1];
            if let Some(e) = req.end_heading {
                turn_to(&mut body, &mut h, e, end);
            }
            // Settle steps, then idle.
            for _ in 0..req.end_idle_frames.max(1) + 2 * STEP_FRAMES {
                body.push((end, h, ActionLabel::Idle));
            }
            // Feet.
            let n = body.len();
            let mut feet = ideal_feet(body[0].0, body[0].1);
            let mut swing: [Option<(usize, FootPlant, FootPlant)>; 2] = [None, None];
            let mut next_foot = 0usize;
            let mut last_step = 0usize;
            let mut poses = Vec::with_capacity(n);
            for f in 0..n {
                let lookahead = body[(f + 6).min(n - 1)];
                let ideal = ideal_feet(lookahead.0, lookahead.1);
                let off = [0, 1].map(|i| feet[i].ankle.distance(ideal[i].ankle));
                let busy = swing.iter().any(|s| s.is_some());
                if !busy && f >= last_step + STEP_FRAMES && (off[0] > 0.03 || off[1] > 0.03) {
                    let i = if off[next_foot] > 0.03 { next_foot } else { 1 - next_foot };
                    let land = body[(f + SWING_FRAMES + 6).min(n - 1)];
                    swing[i] = Some((f, feet[i], ideal_feet(land.0, land.1)[i]));
                    next_foot = 1 - i;
                    last_step = f;
                }
                let mut now = feet;
                let mut phase = 0.0;
                for i in 0..2 {
                    if let Some((t0, from, to)) = swing[i] {
                        let u = (f - t0) as f32 / SWING_FRAMES as f32;
                        let k = {
                            let x = u.clamp(0.0, 1.0);
                            x * x * (3.0 - 2.0 * x)
                        };
                        now[i].ankle =
                            from.ankle.lerp(to.ankle, k) + Vec3::Y * 0.11 * (std::f32::consts::PI * u).sin().sqrt();
                        now[i].rotation = from.rotation.slerp(to.rotation, k);
                        phase =
                            if i == 0 { (std::f32::consts::PI * u).sin() } else { -(std::f32::consts::PI * u).sin() };
                        if f - t0 >= SWING_FRAMES {
                            feet[i] = to;
                            now[i] = to;
                            swing[i] = None;
                        }
                    }
                }
                poses.push(body_pose(&rig, body[f].0, body[f].1, phase, &now));
            }
            let mut clip = MotionClip::from_poses("test walk", &poses, ActionLabel::Walk);
            clip.labels = body.iter().map(|b| b.2).collect();
            Ok(clip)
        }
    }

    fn trapezoid(t: f32, ramp: f32) -> f32 {
        // Distance share covered at time share t with a smooth ramp up and down of length `ramp`.
        let ramp = ramp.clamp(1e-3, 0.5);
        let v = 1.0 / (1.0 - ramp);
        let up = |x: f32| v * ramp * (x - (std::f32::consts::PI * x).sin() / std::f32::consts::PI) / 2.0;
        if t < ramp {
            up(t / ramp) * 1.0
        } else if t > 1.0 - ramp {
            1.0 - up((1.0 - t) / ramp)
        } else {
            up(1.0) + v * (t - ramp)
        }
    }

    fn positions(clip: &MotionClip) -> Vec<Vec3> {
        let sk = Skeleton::canonical();
        (0..clip.frame_count()).flat_map(|f| sk.forward_kinematics(&clip.pose(f)).positions).collect()
    }

    #[test]
    fn the_test_walker_walks_without_skating() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let req = WalkRequest {
            points: vec![Vec2::ZERO, Vec2::new(1.0, 2.0), Vec2::new(3.0, 3.0)],
            speed: 1.3,
            start_heading: Some(2.0),
            end_heading: Some(-1.0),
            start_idle_frames: 10,
            end_idle_frames: 10,
        };
        let clip = TestWalker.walk(&req, &mut rng).unwrap();
        let skating = crate::motion::metrics::foot_skating_ratio(&positions(&clip), FPS, 0.0);
        assert!(skating < 0.05, "skating {skating}");
        let last = clip.pose(clip.frame_count() - 1);
        assert!(last.root_translation.distance(Vec3::new(3.0, PELVIS_Y, 3.0)) < 1e-3);
        assert!(angle(pose_heading(&last), -1.0) < 1e-3);
    }

    fn angle(a: f32, b: f32) -> f32 {
        wrap_angle(a - b).abs()
    }

    #[test]
    fn hinge_ik_reaches_and_stays_inside_the_limits() {
        let rig = Rig::new();
        let w_rest = rig.sk.rest_positions();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let mut pose = Pose::rest(&rig.sk);
            let hand = if rng.random_bool(0.5) { Hand::Left } else { Hand::Right };
            let shoulder = w_rest[TwoBoneChain::arm(hand).root];
            let side = if hand == Hand::Left { 1.0 } else { -1.0 };
            let offset =
                Vec3::new(side * rng.random_range(-0.1..0.3), rng.random_range(-0.4..0.2), rng.random_range(0.15..0.4));
            let target = shoulder + offset.clamp_length_max(0.47);
            let w = rig.fk(&pose);
            let pole = rig.arm_pole(&w, hand, 0.0);
            let rot = hand_rotation(hand, Vec3::Z, -Vec3::X * side);
            let residual = rig.place_hand(&mut pose, hand, target, WristTurn::World(rot), pole);
            assert!(residual < 2e-3, "residual {residual} for {target}");
            // The elbow points down and out, not up.
            let w = rig.fk(&pose);
            let elbow = w.positions[TwoBoneChain::arm(hand).mid];
            assert!(elbow.y < (shoulder.y + target.y) * 0.5 + 0.05);
        }
        // A knee bent by the leg IK is a pure hinge: no side swing.
        let mut pose = Pose::rest(&rig.sk);
        pose.root_translation.y -= 0.2;
        let target = w_rest[LEFT_ANKLE] + Vec3::new(0.0, 0.0, 0.1);
        let r = rig.hinge_ik(&mut pose, TwoBoneChain::leg(Hand::Left), 1.0, target, target + Vec3::new(0.0, 0.5, 1.0));
        assert!(r < 1e-4, "{r}");
        let st = rig.limits.components(LEFT_KNEE, pose.local_rotations[LEFT_KNEE]).unwrap();
        assert!(st.flex > 0.5 && st.side.abs() < 1e-4 && st.twist.abs() < 1e-4, "{st:?}");
        assert!(limit_violations(&pose).is_empty(), "{:?}", limit_violations(&pose));
        let w = rig.fk(&pose);
        assert!(w.positions[LEFT_KNEE].z > w.positions[LEFT_HIP].z + 0.05, "the knee bends forward");
    }

    #[test]
    fn fingers_close_onto_a_cylinder() {
        let rig = Rig::new();
        let mut pose = Pose::rest(&rig.sk);
        let hand = Hand::Right;
        set_fingers(&mut pose, hand, &finger_curl_rotations(&rig.sk, hand, RELAXED_CURL));
        let w = rig.fk(&pose);
        let size = object_mesh("can").unwrap().1;
        let object = Rigid { rotation: Quat::IDENTITY, translation: Vec3::new(-0.25, 1.1, 0.35) };
        let target = grasp_wrist(&w, hand, size, grasp_kind("can", size), object, 0.9, 0.2);
        let pole = rig.arm_pole(&w, hand, 0.0);
        rig.place_hand(&mut pose, hand, target.translation, WristTurn::World(target.rotation), pole);
        let fingers = close_fingers(&rig, &pose, hand, "can", size, object, 1.1);
        set_fingers(&mut pose, hand, &fingers);
        let w = rig.fk(&pose);
        let track = ObjectTrack {
            kind: "can".into(),
            size,
            positions: vec![object.translation],
            rotations: vec![Quat::IDENTITY],
        };
        let d = hand_object_distance(&rig.sk, &w.positions, &w.rotations, hand, &track, 0);
        assert!(d < 0.006, "{d}");
        // The palm touches the side and no finger point is deep inside the can.
        let palm = w.positions[hand.wrist()] + w.rotations[hand.wrist()] * palm_local(hand);
        assert!(
            object_distance("can", size, object, palm).abs() < 5e-3,
            "palm {}",
            object_distance("can", size, object, palm)
        );
        for p in hand_contact_points(&rig.sk, &w.positions, &w.rotations, hand) {
            assert!(object_distance("can", size, object, p) > -0.004, "{p}");
        }
        // More curl than relaxed on at least the index, middle and ring fingers.
        let curled = |i: usize| fingers[i * 3].angle_between(Quat::IDENTITY);
        let relaxed = finger_curl_rotations(&rig.sk, hand, RELAXED_CURL);
        for i in 1..4 {
            assert!(curled(i) > relaxed[i * 3].angle_between(Quat::IDENTITY), "finger {i}");
        }
    }

    #[test]
    fn weight_shifts_keep_the_feet_and_return_to_the_start() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let start = TestWalker.idle_pose(&mut rng);
        let poses = weight_shift_idle(&start, 120, &mut rng);
        assert_eq!(poses.len(), 120);
        let rig = Rig::new();
        let feet0 = rig.foot_plants(&start);
        let moved = poses.iter().map(|p| p.root_translation.distance(start.root_translation)).fold(0.0, f32::max);
        assert!(moved > 0.005, "the pelvis sways {moved}");
        for p in &poses {
            let feet = rig.foot_plants(p);
            for i in 0..2 {
                assert!(feet[i].ankle.distance(feet0[i].ankle) < 1e-3);
            }
            assert!(limit_violations(p).is_empty());
        }
        assert!(poses[0].root_translation.distance(start.root_translation) < 1e-3);
        assert!(poses[119].root_translation.distance(start.root_translation) < 5e-3);
    }

    /// Every hand point over a surface's footprint in a frame is above it. The surfaces are recovered
    /// from the object track: it rests on the first one before the grasp, on the second after release.
    fn lowest_hand_point_over_objects(clip: &CorpusClip, rig: &Rig) -> f32 {
        let object = clip.object.as_ref().unwrap();
        let g = clip.grasps[0];
        let n = clip.clip.frame_count();
        let mut worst = f32::INFINITY;
        for f in 0..n {
            let surface = if f <= g.grasp_frame {
                object.positions[0]
            } else if f >= g.release_frame {
                object.positions[n - 1]
            } else {
                continue;
            };
            let w = rig.fk(&clip.clip.pose(f));
            for p in hand_contact_points(&rig.sk, &w.positions, &w.rotations, g.hand) {
                // Within 7 cm of the object's centre horizontally: over the surface (objects stand at
                // least 8 cm past its edge).
                if Vec2::new(p.x - surface.x, p.z - surface.z).length() < 0.07 {
                    worst = worst.min(p.y - surface.y);
                }
            }
        }
        worst
    }

    fn check_pick_place(clip: &CorpusClip) {
        let rig = Rig::new();
        let q =
            check_clip(clip, &rig.sk, Some(&|p: &Pose| limit_violations(p).iter().map(|v| v.1).fold(0.0, f32::max)));
        assert!(q.finite);
        assert_eq!(q.limit_violation_frames, 0);
        for f in 0..clip.clip.frame_count() {
            assert!(
                limit_violations(&clip.clip.pose(f)).is_empty(),
                "frame {f}: {:?}",
                limit_violations(&clip.clip.pose(f))
            );
        }
        assert!(q.max_grasp_distance < 0.01, "grasp distance {}", q.max_grasp_distance);
        assert!(q.max_joint_step < 0.1, "joint step {}", q.max_joint_step);
        assert!(q.foot_skating_ratio <= 0.08, "skating {}", q.foot_skating_ratio);
        let low = lowest_hand_point_over_objects(clip, &rig);
        assert!(low > 0.0, "a hand point {low} m below the surface");
        // The object rests, then follows the hand rigidly, then rests on the second surface.
        let object = clip.object.as_ref().unwrap();
        let g = clip.grasps[0];
        assert!(g.grasp_frame < g.release_frame);
        let n = clip.clip.frame_count();
        assert_eq!(object.positions.len(), n);
        for f in 1..g.grasp_frame {
            assert_eq!(object.positions[f], object.positions[0]);
        }
        let rel = |f: usize| {
            let w = rig.fk(&clip.clip.pose(f));
            wrist_of(&w, g.hand)
                .inverse()
                .then(Rigid { rotation: object.rotations[f], translation: object.positions[f] })
        };
        let r0 = rel(g.grasp_frame);
        for f in g.grasp_frame..g.release_frame {
            let r = rel(f);
            assert!(r.translation.distance(r0.translation) < 1e-4 && r.rotation.angle_between(r0.rotation) < 1e-3);
        }
        // Placed: the base on the surface, upright, no jump at release.
        let placed = object.positions[g.release_frame];
        let before = rel(g.release_frame - 1);
        let held = wrist_of(&rig.fk(&clip.clip.pose(g.release_frame - 1)), g.hand).then(before);
        assert!(
            held.translation.distance(placed) < 0.01,
            "the object jumps {} at release",
            held.translation.distance(placed)
        );
        assert!((object.rotations[n - 1] * Vec3::Y).dot(Vec3::Y) > 0.9999);
        // Labels in the order of the story.
        let labels = &clip.clip.labels;
        let first = |l: ActionLabel| labels.iter().position(|x| *x == l).unwrap();
        assert!(first(ActionLabel::Walk) < first(ActionLabel::Reach));
        assert!(first(ActionLabel::Reach) < first(ActionLabel::Grasp));
        assert!(first(ActionLabel::Grasp) < first(ActionLabel::Carry));
        assert!(first(ActionLabel::Carry) < first(ActionLabel::Place));
        assert_eq!(labels[g.grasp_frame], ActionLabel::Grasp);
        assert_eq!(*labels.last().unwrap(), ActionLabel::Idle);
    }

    #[test]
    fn pick_and_place_episodes_pass_the_checks() {
        for seed in 0..6u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let kind = OBJECT_KINDS[seed as usize % OBJECT_KINDS.len()];
            let params = PickPlaceParams {
                hand: if seed % 2 == 0 { Hand::Left } else { Hand::Right },
                kind: kind.into(),
                from_height: [0.4, 0.75, 1.3][seed as usize % 3],
                to_height: [1.25, 0.45, 0.9][seed as usize % 3],
            };
            let clip = pick_place_episode_with(&TestWalker, &params, &mut rng).unwrap();
            let q = check_clip(&clip, &Rig::new().sk, None);
            let at = q.max_joint_step_frame;
            println!(
                "{kind} {:?} {} frames, max step {:.3} at {at} {:?} {:?} joint {}",
                params.hand,
                clip.clip.frame_count(),
                q.max_joint_step,
                clip.clip.labels[at - 1],
                clip.clip.labels[at],
                q.max_joint_step_joint
            );
            check_pick_place(&clip);
        }
    }

    /// High surfaces: the carry hold in front of the hip is below their top, and the hand must rise over
    /// the edge while the body stands at either surface. The hand used to be raised by the lift and the
    /// put-down only, so it dropped 0.2-0.35 m in the first carry frame and jumped up as much in the first
    /// put-down frame.
    #[test]
    fn no_jump_between_lift_carry_and_put_down_at_high_surfaces() {
        for seed in 0..6u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(40 + seed);
            let params = PickPlaceParams {
                hand: if seed % 2 == 0 { Hand::Left } else { Hand::Right },
                kind: ["mouse", "bowl", "book"][seed as usize % 3].into(),
                from_height: 1.22 + 0.015 * seed as f32,
                to_height: 1.3 - 0.015 * seed as f32,
            };
            let clip = pick_place_episode_with(&TestWalker, &params, &mut rng).unwrap();
            let q = check_clip(&clip, &Rig::new().sk, None);
            println!(
                "{} {:?}: max joint step {:.3} m at frame {} {:?} joint {}",
                params.kind,
                params.hand,
                q.max_joint_step,
                q.max_joint_step_frame,
                clip.clip.labels[q.max_joint_step_frame],
                q.max_joint_step_joint
            );
            check_pick_place(&clip);
        }
    }

    #[test]
    fn sit_episodes_sit_on_the_seat() {
        let rig = Rig::new();
        for seed in 0..4u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let clip = sit_episode(&TestWalker, &mut rng).unwrap();
            let seat = clip.seat_height.unwrap();
            let q = check_clip(&clip, &rig.sk, None);
            assert!(q.finite && q.max_joint_step < 0.1 && q.foot_skating_ratio <= 0.08, "{q:?}");
            for f in 0..clip.clip.frame_count() {
                assert!(
                    limit_violations(&clip.clip.pose(f)).is_empty(),
                    "frame {f}: {:?}",
                    limit_violations(&clip.clip.pose(f))
                );
            }
            let labels = &clip.clip.labels;
            let sit: Vec<usize> = (0..labels.len()).filter(|f| labels[*f] == ActionLabel::Sit).collect();
            assert!(sit.len() >= 60);
            for f in sit {
                let y = clip.clip.root_translations[f].y;
                assert!((y - (seat + 0.145)).abs() < 0.01, "pelvis at {y} on a seat of {seat}");
            }
            let first = |l: ActionLabel| labels.iter().position(|x| *x == l).unwrap();
            assert!(first(ActionLabel::Walk) < first(ActionLabel::SitDown));
            assert!(first(ActionLabel::SitDown) < first(ActionLabel::Sit));
            assert!(first(ActionLabel::Sit) < first(ActionLabel::StandUp));
        }
    }

    #[test]
    fn sets_are_deterministic_and_sized() {
        let spec = InteractionSetSpec { pick_place_minutes: 0.3, sit_minutes: 0.3, seed: 9 };
        let a = synthesize_interactions_with(&TestWalker, &spec);
        let b = synthesize_interactions_with(&TestWalker, &spec);
        assert_eq!(a, b);
        let frames = |pick: bool| -> usize {
            a.iter().filter(|c| c.object.is_some() == pick).map(|c| c.clip.frame_count()).sum()
        };
        assert!(frames(true) >= (0.3 * 60.0 * FPS) as usize && frames(false) >= (0.3 * 60.0 * FPS) as usize);
        let c = synthesize_interactions_with(&TestWalker, &InteractionSetSpec { seed: 10, ..spec });
        assert_ne!(a, c);
    }
}
