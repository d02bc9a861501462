//! The clean-up: the one place where played frames are made from the network's frames
//! ([`Cleanup`]). Everything here is polish on top of the model's own motion, and every report shows
//! both (`network` and `played` blocks, `hosig motion --json`, `hosig eval`):
//!
//! - **Key poses** ([`blend_key_poses`]): the body bends into the planned grasp pose around a
//!   pick-up and a put-down.
//! - **Footsteps.** Each foot is either planted (its ball held at one world point) or swinging from
//!   one plant to the next on an arc. A planted foot steps when the model's own foot has drifted more
//!   than [`STEP_TRIGGER`] from the plant, or when the leg can no longer reach it, and only while the
//!   other foot is planted; it lands, [`SWING_FRAMES`] later, where the model's foot is by then. The
//!   leg is re-solved by hinge IK to carry the foot there, the foot keeping its decoded orientation;
//!   a plant the leg cannot reach while the other foot swings slides just enough to stay reachable.
//!   The state carries across batches, so steps continue over segment boundaries.
//! - **Hands at anchors.** Around each hand anchor (grasp, release) the arm is re-solved so the wrist
//!   reaches the anchor's position and rotation, blended in and out over [`REACH_FRAMES`] on each side.
//! - **Hands out of the scene** ([`keep_hands_out_of_scene`], the task pipeline's scene guidance): a
//!   hand whose palm or finger joints are inside the scene (a reach that sweeps through a table edge)
//!   is moved out along the scene's distance gradient and the arm re-solved, fading to nothing at the
//!   anchors themselves, which the grasp planner already checked.
//!
//! The clean-up never feeds back into generation: each segment's prefix is the network's own earlier
//! frames, so what the network does can be measured without it (`--no-cleanup`). Procedural footsteps
//! and hand IK on top of a motion source are what game animation does anyway; docs/DEVIATIONS.md lists them.

use bevy::math::{Quat, Vec3};

use crate::diffusion::plan::HandAnchor;
use crate::grasp::SceneField;
use crate::grasp::hand::rest_frame;
use crate::skeleton::ik::{TwoBoneChain, lean_towards, set_world_rotation, solve_arm_hinge, solve_leg_hinge};
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{BODY_JOINTS, Hand, LEFT_ANKLE, LEFT_FOOT, PELVIS, Pose, RIGHT_ANKLE, RIGHT_FOOT, Skeleton};

/// A planted foot steps when the model's foot is this far from the plant (m, horizontal).
pub const STEP_TRIGGER: f32 = 0.08;
/// Frames of one swing (0.27 s at 30 fps, a brisk walking swing phase).
pub const SWING_FRAMES: usize = 8;
/// Share of a swing at its start (and its end) in which the foot only rises (lands).
const SWING_LIFT_SHARE: f32 = 0.175;
/// Height of the swing arc of the ball of the foot (m).
pub const STEP_LIFT: f32 = 0.09;
/// Share of the leg's length the hip-to-ankle distance may use (a straight knee looks locked).
const LEG_REACH: f32 = 0.985;
/// Frames over which a hand blends towards an anchor before it, and away after it.
pub const REACH_FRAMES: usize = 20;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
enum FootState {
    /// Before the first frame.
    #[default]
    Unset,
    /// The ball of the foot is held at this world point.
    Planted(Vec3),
    /// On the way from one plant to the next; `done` frames of [`SWING_FRAMES`] are over.
    Swinging { from: Vec3, to: Vec3, done: usize },
}

/// The footstep state carried from one segment to the next (per side, left then right).
#[derive(Clone, Debug, Default)]
pub struct FootLock {
    feet: [FootState; 2],
}

const ANKLES: [usize; 2] = [LEFT_ANKLE, RIGHT_ANKLE];
const BALLS: [usize; 2] = [LEFT_FOOT, RIGHT_FOOT];
const SIDES: [Hand; 2] = [Hand::Left, Hand::Right];

/// One foot of one decoded frame (world).
#[derive(Clone, Copy)]
struct DecodedFoot {
    ball: Vec3,
    ankle: Vec3,
    ankle_rotation: Quat,
    hip: Vec3,
}

fn smoothstep(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl FootLock {
    /// Plants and steps the feet of `poses` (consecutive frames that follow the frames of earlier
    /// calls). `floor_y` is the floor height; a foot is never planted below it.
    pub fn apply(&mut self, skeleton: &Skeleton, poses: &mut [Pose], floor_y: f32) {
        let n = poses.len();
        let decoded: Vec<[DecodedFoot; 2]> = poses
            .iter()
            .map(|p| {
                let w = skeleton.forward_kinematics(p);
                [0, 1].map(|s| DecodedFoot {
                    ball: w.positions[BALLS[s]],
                    ankle: w.positions[ANKLES[s]],
                    ankle_rotation: w.rotations[ANKLES[s]],
                    hip: w.positions[TwoBoneChain::leg(SIDES[s]).root],
                })
            })
            .collect();
        let reach = [0, 1].map(|s| {
            let chain = TwoBoneChain::leg(SIDES[s]);
            LEG_REACH * (skeleton.offsets[chain.mid].length() + skeleton.offsets[chain.end].length())
        });
        let on_floor = |p: Vec3| p.with_y(p.y.max(floor_y));
        for f in 0..n {
            let d = decoded[f];
            // Where the ball of each foot is shown this frame.
            let mut shown = [Vec3::ZERO; 2];
            for s in 0..2 {
                shown[s] = match self.feet[s] {
                    FootState::Unset => {
                        let p = on_floor(d[s].ball);
                        self.feet[s] = FootState::Planted(p);
                        p
                    }
                    FootState::Planted(p) => p,
                    FootState::Swinging { from, to, done } => {
                        let done = done + 1;
                        let u = done as f32 / SWING_FRAMES as f32;
                        // A steep arc (square root of a sine): one frame after lift-off the ball is
                        // already above the 5 cm at which the skating measure counts a moving foot.
                        let lift = STEP_LIFT * (std::f32::consts::PI * u).sin().max(0.0).sqrt();
                        self.feet[s] = if done >= SWING_FRAMES {
                            FootState::Planted(to)
                        } else {
                            FootState::Swinging { from, to, done }
                        };
                        // The foot rises before it travels and travels before it lands: a grounded foot
                        // never moves sideways (which the skating measure would count).
                        from.lerp(to, smoothstep((u - SWING_LIFT_SHARE) / (1.0 - 2.0 * SWING_LIFT_SHARE)))
                            + Vec3::Y * lift
                    }
                };
            }
            // A planted foot that has fallen behind steps (one foot at a time); one the leg cannot
            // reach while the other swings slides along.
            let needs = |s: usize, p: Vec3| {
                let drift = (d[s].ball - p).with_y(0.0).length();
                let ankle = d[s].ankle + (p - d[s].ball);
                (drift > STEP_TRIGGER, ankle.distance(d[s].hip) > reach[s])
            };
            let mut order = [0usize, 1];
            let drift_of = |s: usize| match self.feet[s] {
                FootState::Planted(p) => (d[s].ball - p).with_y(0.0).length(),
                _ => 0.0,
            };
            if drift_of(1) > drift_of(0) {
                order = [1, 0];
            }
            for s in order {
                let FootState::Planted(p) = self.feet[s] else { continue };
                let other_planted = matches!(self.feet[1 - s], FootState::Planted(_));
                let (drifted, unreachable) = needs(s, p);
                if other_planted && (drifted || unreachable) {
                    // Land where the model's foot will be when the swing ends.
                    let to = on_floor(decoded[(f + SWING_FRAMES).min(n - 1)][s].ball);
                    self.feet[s] = FootState::Swinging { from: p, to, done: 0 };
                } else if unreachable {
                    let q = d[s].ball + reachable_offset(d[s].hip, d[s].ankle, p - d[s].ball, reach[s]);
                    self.feet[s] = FootState::Planted(q);
                    shown[s] = q;
                }
            }
            let pose = &mut poses[f];
            let heading = heading_of(pose.local_rotations[PELVIS]);
            let forward = Quat::from_rotation_y(heading) * Vec3::Z;
            for s in 0..2 {
                let target = d[s].ankle + (shown[s] - d[s].ball);
                // The knee points forward, as the decoded knee does.
                let pole = (d[s].hip + target) * 0.5 + forward;
                solve_leg_hinge(skeleton, pose, TwoBoneChain::leg(SIDES[s]), target, pole);
            }
            // The feet keep their decoded world orientation.
            let solved = skeleton.forward_kinematics(pose);
            for s in 0..2 {
                set_world_rotation(pose, &solved.rotations, ANKLES[s], d[s].ankle_rotation);
            }
        }
    }
}

/// The part of `offset` (added to the ankle at `ankle`) that keeps the ankle within `reach` of `hip`:
/// the whole offset when reachable, else the largest share found by bisection.
fn reachable_offset(hip: Vec3, ankle: Vec3, offset: Vec3, reach: f32) -> Vec3 {
    if (ankle + offset).distance(hip) <= reach {
        return offset;
    }
    if ankle.distance(hip) > reach {
        return Vec3::ZERO;
    }
    let (mut lo, mut hi) = (0.0f32, 1.0f32);
    for _ in 0..12 {
        let mid = 0.5 * (lo + hi);
        if (ankle + offset * mid).distance(hip) <= reach {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    offset * lo
}

/// Smooth 0-1 weight of frame `f` for an anchor at `anchor_frame`: 1 at the anchor, 0 beyond
/// [`REACH_FRAMES`] away.
fn reach_weight(f: usize, anchor_frame: usize) -> f32 {
    blend_weight(f, anchor_frame, REACH_FRAMES as f32)
}

/// Smoothstep weight, 1 at `anchor_frame` and 0 from `frames` away.
fn blend_weight(f: usize, anchor_frame: usize, frames: f32) -> f32 {
    let d = f.abs_diff(anchor_frame) as f32 / frames;
    if d >= 1.0 {
        return 0.0;
    }
    let t = 1.0 - d;
    t * t * (3.0 - 2.0 * t)
}

/// Fastest vertical pelvis speed a key-pose blend may ask for (m per frame; the reports count a
/// frame whose pelvis moves 3 cm vertically as a jump).
pub const KEY_BLEND_MAX_DROP: f32 = 0.02;

/// A whole-body key pose at a frame (world), e.g. the grasp pose the planner chose for a pick-up.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyPose {
    /// Output frame (30 fps) the body reaches the key pose at (blend weight 1).
    pub frame: usize,
    /// The whole-body pose (world); its root and body-joint rotations are blended in, its fingers not.
    pub pose: Pose,
}

/// Blends the body of `poses` (output frames `first..first + poses.len()`) towards the key poses: the
/// body joints' rotations and the root, with the weight of [`reach_weight`] (1 at the key frame). The
/// fingers are left alone (finger holds set them). Why: a grasp on a low shelf needs the crouch and
/// the bend of the grasp pose; the arm alone cannot reach it from the model's upright posture.
pub fn blend_key_poses(poses: &mut [Pose], first: usize, keys: &[KeyPose]) {
    for (i, pose) in poses.iter_mut().enumerate() {
        let f = first + i;
        // A deep crouch blends in over more frames: the smoothstep's steepest slope is 1.5 / width,
        // so the width keeps the pelvis under `KEY_BLEND_MAX_DROP` per frame.
        let width = |k: &KeyPose| {
            let drop = (k.pose.root_translation.y - pose.root_translation.y).abs();
            (REACH_FRAMES as f32).max(1.5 * drop / KEY_BLEND_MAX_DROP)
        };
        let best = keys
            .iter()
            .map(|k| (blend_weight(f, k.frame, width(k)), k))
            .filter(|(w, _)| *w > 0.0)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let Some((w, key)) = best else { continue };
        pose.root_translation = pose.root_translation.lerp(key.pose.root_translation, w);
        for j in 0..BODY_JOINTS {
            pose.local_rotations[j] = pose.local_rotations[j].slerp(key.pose.local_rotations[j], w).normalize();
        }
    }
}

/// Bends the arms of `poses` (output frames `first..first + poses.len()`) towards the hand anchors:
/// at each anchor's frame the wrist is at the anchor (as far as the arm reaches), blended around it.
pub fn reach_hand_anchors(skeleton: &Skeleton, poses: &mut [Pose], first: usize, anchors: &[HandAnchor]) {
    for (i, pose) in poses.iter_mut().enumerate() {
        let f = first + i;
        for hand in Hand::BOTH {
            // The strongest anchor of this hand wins (anchors are far apart in practice).
            let best = anchors
                .iter()
                .filter(|a| a.hand == hand)
                .map(|a| (reach_weight(f, a.frame), a))
                .filter(|(w, _)| *w > 0.0)
                .max_by(|a, b| a.0.total_cmp(&b.0));
            let Some((w, anchor)) = best else { continue };
            let world = skeleton.forward_kinematics(pose);
            let chain = TwoBoneChain::arm(hand);
            let wrist = world.positions[hand.wrist()];
            let target = wrist.lerp(anchor.wrist_position, w);
            // Keep the decoded elbow's swivel; a nearly straight arm bends back and down.
            let heading = Quat::from_rotation_y(heading_of(pose.local_rotations[PELVIS]));
            let pole = world.positions[chain.mid] + heading * Vec3::new(0.0, -0.001, -0.002);
            lean_towards(skeleton, pose, hand, target);
            solve_arm_hinge(skeleton, pose, hand, target, pole);
            let solved = skeleton.forward_kinematics(pose);
            let rotation = world.rotations[hand.wrist()].slerp(anchor.wrist_rotation, w).normalize();
            set_world_rotation(pose, &solved.rotations, hand.wrist(), rotation);
        }
    }
}

/// Finger joints and palm deeper than this inside the scene are pushed out (m): fingers closed on an
/// object rest on its support, and a millimetre is the metric's own threshold.
const HAND_SCENE_TOLERANCE: f32 = 0.002;
/// Push-and-solve rounds per hand and frame (each clears the deepest point it sees).
const HAND_SCENE_ITERATIONS: usize = 8;
/// Radius of the wrist, as a probe (m).
const WRIST_RADIUS: f32 = 0.025;
/// Radius of a finger joint, as a probe (m).
const FINGER_RADIUS: f32 = 0.008;

/// How far the hand of `pose` is inside the scene (m, 0 when clear) and the deepest probe point.
fn hand_depth(skeleton: &Skeleton, pose: &Pose, hand: Hand, scene: &dyn SceneField) -> (f32, Vec3) {
    let world = skeleton.forward_kinematics(pose);
    let (wrist, rotation) = (world.positions[hand.wrist()], world.rotations[hand.wrist()]);
    let (_, _, palm) = rest_frame(hand);
    // Along each finger: its three joints, the points between them and the tip (a thin shelf board
    // can pass between two joints).
    let joints: Vec<usize> = hand.fingers().collect();
    let mut probes = vec![(wrist + rotation * palm, 0.0), (wrist, WRIST_RADIUS)];
    for finger in joints.chunks_exact(3) {
        let p: Vec<Vec3> = finger.iter().map(|&j| world.positions[j]).collect();
        let tip = p[2] + (p[2] - p[1]) * 0.8;
        for (a, b) in [(p[0], p[1]), (p[1], p[2]), (p[2], tip)] {
            probes.push((a, FINGER_RADIUS));
            probes.push((a.lerp(b, 0.5), FINGER_RADIUS));
        }
        probes.push((tip, FINGER_RADIUS));
    }
    probes.into_iter().fold((0.0, wrist), |(depth, at), (p, r)| {
        let d = r - scene.signed_distance(p);
        if d > depth { (d, p) } else { (depth, at) }
    })
}

/// Unit gradient of the scene's distance at `p` (central differences), pointing out of the scene.
fn outward(scene: &dyn SceneField, p: Vec3) -> Vec3 {
    let h = 0.005;
    let d = |o: Vec3| scene.signed_distance(p + o) - scene.signed_distance(p - o);
    Vec3::new(d(Vec3::X * h), d(Vec3::Y * h), d(Vec3::Z * h)).normalize_or(Vec3::Y)
}

/// Scene guidance on the played pose: moves each hand of `poses` (output frames
/// `first..first + poses.len()`) that is inside `scene` out of it, along the distance gradient at its
/// deepest point, and re-solves the arm there (the wrist keeps its rotation). The push fades to zero
/// at the hand's anchors (weight `1 - reach_weight`), where the planned grasp is exact and collision
/// checked. Why here and not in the sampler: played bodies come from the rotation features, which
/// the feature-space repulsion does not reach; there it can only move the root (docs/DEVIATIONS.md).
pub fn keep_hands_out_of_scene(
    skeleton: &Skeleton,
    poses: &mut [Pose],
    first: usize,
    anchors: &[HandAnchor],
    scene: &dyn SceneField,
) {
    for (i, pose) in poses.iter_mut().enumerate() {
        let f = first + i;
        for hand in Hand::BOTH {
            let near = anchors.iter().filter(|a| a.hand == hand).map(|a| reach_weight(f, a.frame)).fold(0.0, f32::max);
            let strength = 1.0 - near;
            if strength <= 0.0 {
                continue;
            }
            for _ in 0..HAND_SCENE_ITERATIONS {
                let (depth, at) = hand_depth(skeleton, pose, hand, scene);
                if depth <= HAND_SCENE_TOLERANCE {
                    break;
                }
                // Out along the distance gradient; inside a thin board or at its edge that can point
                // the wrong way, so up and the opposite way are tried too and the shallowest wins.
                let g = outward(scene, at);
                let best = [g, Vec3::Y, -g]
                    .into_iter()
                    .map(|out| {
                        let mut trial = pose.clone();
                        push_hand(skeleton, &mut trial, hand, out * (depth + 0.003) * strength);
                        (hand_depth(skeleton, &trial, hand, scene).0, trial)
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                match best {
                    Some((d, trial)) if d < depth => *pose = trial,
                    _ => break,
                }
            }
        }
    }
}

/// Moves the wrist of `hand` by `shift` (world), re-solving the arm; the wrist keeps its rotation.
fn push_hand(skeleton: &Skeleton, pose: &mut Pose, hand: Hand, shift: Vec3) {
    let world = skeleton.forward_kinematics(pose);
    let chain = TwoBoneChain::arm(hand);
    let rotation = world.rotations[hand.wrist()];
    let heading = Quat::from_rotation_y(heading_of(pose.local_rotations[PELVIS]));
    let pole = world.positions[chain.mid] + heading * Vec3::new(0.0, -0.001, -0.002);
    solve_arm_hinge(skeleton, pose, hand, world.positions[hand.wrist()] + shift, pole);
    let solved = skeleton.forward_kinematics(pose);
    set_world_rotation(pose, &solved.rotations, hand.wrist(), rotation);
}

/// What the clean-up works from besides the frames themselves.
#[derive(Clone, Copy, Default)]
pub struct CleanupInputs<'a> {
    /// Height of the floor (world y, m); a foot is never planted below it.
    pub floor_y: f32,
    /// Wrist anchors the arms are bent onto, over [`REACH_FRAMES`] each side; empty: no arm IK.
    pub hands: &'a [HandAnchor],
    /// Key poses the body is blended towards; empty: no key-pose blend.
    pub keys: &'a [KeyPose],
    /// The scene the hands are pushed out of; `None` skips that stage.
    pub scene: Option<&'a dyn SceneField>,
}

/// Standard deviation (frames) of the temporal smoothing that opens the clean-up (50 ms).
pub const SMOOTH_SIGMA: f32 = 1.5;
/// Frames the smoothing looks ahead (and back): played frames lag the network's by this many until
/// the stream's last frames arrive.
pub const SMOOTH_RADIUS: usize = 4;

/// Fastest vertical pelvis motion the played frames keep (m per frame), below the 3 cm the reports
/// count as a jump. Why: the network crouches and stands up faster than that in places (the
/// `network` block counts them). Key-pose blends already stay under [`KEY_BLEND_MAX_DROP`] by their
/// width, so this limit acts where the network itself crouches fast (alone or on top of a blend).
pub const MAX_PELVIS_STEP: f32 = 0.025;

/// Limits the pelvis' vertical motion per frame to [`MAX_PELVIS_STEP`], continuing from the height
/// of the frame before `poses` (`previous`, updated): a faster drop or rise is followed at that speed
/// and caught up after it. Causal, so batches chain exactly.
fn limit_pelvis_speed(poses: &mut [Pose], previous: &mut Option<f32>) {
    for pose in poses {
        if let Some(prev) = *previous {
            let step = (pose.root_translation.y - prev).clamp(-MAX_PELVIS_STEP, MAX_PELVIS_STEP);
            pose.root_translation.y = prev + step;
        }
        *previous = Some(pose.root_translation.y);
    }
}

/// The clean-up of one motion stream: consecutive batches of network frames become played frames.
/// Stages, in order: a short centred temporal smoothing of the root and every joint rotation (the
/// network's 5-frame tokens leave steps at their seams, docs/MODELS.md; the `network` report block
/// still shows them), the key-pose blend, the pelvis speed limit, footsteps, arms onto hand anchors
/// and hands out of the scene. The smoothing needs [`SMOOTH_RADIUS`] frames of look-ahead, so [`Cleanup::push`] returns
/// the frames that are final so far; the footstep state carries from one batch to the next.
#[derive(Clone, Debug, Default)]
pub struct Cleanup {
    feet: FootLock,
    /// Every network frame received so far (world poses).
    network: Vec<Pose>,
    /// Played frames handed out so far.
    emitted: usize,
    /// Pelvis height of the last played frame.
    pelvis_y: Option<f32>,
}

impl Cleanup {
    /// Network frames received so far.
    pub fn received(&self) -> usize {
        self.network.len()
    }

    /// Takes the next network frames (they follow the ones before) and returns the played frames
    /// that are final now, in order: all received but the last [`SMOOTH_RADIUS`], or all when
    /// `last` (the stream ends with these frames).
    pub fn push(&mut self, skeleton: &Skeleton, frames: &[Pose], last: bool, inputs: &CleanupInputs) -> Vec<Pose> {
        self.network.extend_from_slice(frames);
        let n = self.network.len();
        let limit = if last { n } else { n.saturating_sub(SMOOTH_RADIUS) };
        if limit <= self.emitted {
            return Vec::new();
        }
        let first = self.emitted;
        let mut batch: Vec<Pose> = (first..limit).map(|f| smoothed(&self.network, f)).collect();
        blend_key_poses(&mut batch, first, inputs.keys);
        limit_pelvis_speed(&mut batch, &mut self.pelvis_y);
        self.feet.apply(skeleton, &mut batch, inputs.floor_y);
        reach_hand_anchors(skeleton, &mut batch, first, inputs.hands);
        if let Some(scene) = inputs.scene {
            keep_hands_out_of_scene(skeleton, &mut batch, first, inputs.hands, scene);
        }
        self.emitted = limit;
        batch
    }
}

/// Frame `f` of `poses` smoothed by a Gaussian of [`SMOOTH_SIGMA`] frames over a window centred on
/// it: [`SMOOTH_RADIUS`] frames each side, fewer near either end so the window stays symmetric (the
/// first and last frames are kept exactly, and a steady motion is not dragged). Root translation
/// averaged, each rotation the normalised weighted sum of the quaternions turned into one hemisphere.
fn smoothed(poses: &[Pose], f: usize) -> Pose {
    let radius = SMOOTH_RADIUS.min(f).min(poses.len() - 1 - f);
    let (lo, hi) = (f - radius, f + radius + 1);
    let weights: Vec<f32> = (lo..hi).map(|k| (-0.5 * (k.abs_diff(f) as f32 / SMOOTH_SIGMA).powi(2)).exp()).collect();
    let total: f32 = weights.iter().sum();
    let mut out = poses[f].clone();
    out.root_translation = (lo..hi).zip(&weights).map(|(k, w)| poses[k].root_translation * *w).sum::<Vec3>() / total;
    for j in 0..out.local_rotations.len() {
        let centre = poses[f].local_rotations[j];
        let sum = (lo..hi).zip(&weights).fold(Quat::from_xyzw(0.0, 0.0, 0.0, 0.0), |acc, (k, w)| {
            let q = poses[k].local_rotations[j];
            let q = if q.dot(centre) < 0.0 { -q } else { q };
            acc + q * *w
        });
        out.local_rotations[j] = sum.normalize();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::metrics::foot_skating_ratio;

    fn positions(sk: &Skeleton, poses: &[Pose]) -> Vec<Vec3> {
        poses.iter().flat_map(|p| sk.forward_kinematics(p).positions).collect()
    }

    /// A standing body with bent knees gliding forward at 0.6 m/s with both feet on the floor.
    fn gliding(sk: &Skeleton, frames: usize) -> Vec<Pose> {
        let mut base = Pose::rest(sk);
        let rest = sk.forward_kinematics(&base);
        base.root_translation.y -= 0.08;
        for side in [Hand::Left, Hand::Right] {
            let chain = TwoBoneChain::leg(side);
            let pole = rest.positions[chain.mid] + Vec3::Z;
            solve_leg_hinge(sk, &mut base, chain, rest.positions[chain.end], pole);
        }
        (0..frames)
            .map(|f| {
                let mut p = base.clone();
                p.root_translation.z += f as f32 * 0.02;
                p
            })
            .collect()
    }

    fn floor_of(sk: &Skeleton, poses: &[Pose]) -> f32 {
        sk.forward_kinematics(&poses[0]).positions[LEFT_FOOT].y - 0.03
    }

    #[test]
    fn a_gliding_body_gets_alternating_footsteps_instead_of_skating() {
        let sk = Skeleton::canonical();
        let mut poses = gliding(&sk, 90);
        let floor = floor_of(&sk, &poses);
        let before = foot_skating_ratio(&positions(&sk, &poses), 30.0, floor);
        assert!(before > 0.9, "the glide skates: {before}");
        FootLock::default().apply(&sk, &mut poses, floor);
        let after = foot_skating_ratio(&positions(&sk, &poses), 30.0, floor);
        assert!(after < 0.2, "skating {before} -> {after}");
        let mut lifted = [false; 2];
        for p in &poses {
            let w = sk.forward_kinematics(p);
            for (s, side) in SIDES.into_iter().enumerate() {
                let chain = TwoBoneChain::leg(side);
                let reach = sk.offsets[chain.mid].length() + sk.offsets[chain.end].length();
                assert!(w.positions[chain.end].distance(w.positions[chain.root]) <= reach + 1e-3);
                lifted[s] |= w.positions[BALLS[s]].y > floor + 0.06;
            }
            // Never both feet in the air.
            assert!(w.positions[LEFT_FOOT].y.min(w.positions[RIGHT_FOOT].y) < floor + 0.05);
            assert!(p.local_rotations.iter().all(|q| q.is_finite()));
        }
        assert_eq!(lifted, [true, true], "both feet step");
    }

    #[test]
    fn steps_continue_across_calls_without_jumps_and_standing_feet_stay() {
        let sk = Skeleton::canonical();
        let floor = floor_of(&sk, &gliding(&sk, 1));
        // The largest frame-to-frame move of a ball of the foot, in one call or in chunks of 17.
        let max_step = |chunk: usize| {
            let mut poses = gliding(&sk, 60);
            let mut lock = FootLock::default();
            for c in poses.chunks_mut(chunk) {
                lock.apply(&sk, c, floor);
            }
            let balls: Vec<[Vec3; 2]> = poses
                .iter()
                .map(|p| {
                    let w = sk.forward_kinematics(p);
                    [w.positions[LEFT_FOOT], w.positions[RIGHT_FOOT]]
                })
                .collect();
            (1..balls.len()).flat_map(|f| [0, 1].map(|s| balls[f][s].distance(balls[f - 1][s]))).fold(0.0f32, f32::max)
        };
        let (whole, chunked) = (max_step(60), max_step(17));
        assert!(whole < 0.12, "a swing moves the foot at most {whole} m per frame");
        assert!(chunked < whole + 0.02, "chunk boundaries add jumps: {chunked} vs {whole}");
        // A body standing still with feet that shuffle a little keeps its feet where they are.
        let mut standing: Vec<Pose> = gliding(&sk, 30);
        let first = standing[0].root_translation;
        for (f, p) in standing.iter_mut().enumerate() {
            p.root_translation = first + Vec3::X * 0.03 * (f as f32 * 0.5).sin();
        }
        let start = sk.forward_kinematics(&standing[0]).positions[LEFT_FOOT];
        FootLock::default().apply(&sk, &mut standing, floor);
        for p in &standing {
            assert!(sk.forward_kinematics(p).positions[LEFT_FOOT].distance(start) < 1e-3);
        }
    }

    #[test]
    fn hands_reach_their_anchor_and_blend_around_it() {
        let sk = Skeleton::canonical();
        let mut poses: Vec<Pose> = (0..60).map(|_| Pose::rest(&sk)).collect();
        let rest = sk.forward_kinematics(&poses[0]);
        let shoulder = rest.positions[TwoBoneChain::arm(Hand::Right).root];
        let target = shoulder + (rest.positions[Hand::Right.wrist()] - shoulder) * 0.6 + Vec3::new(0.0, 0.1, 0.15);
        let rotation = Quat::from_rotation_x(0.5) * rest.rotations[Hand::Right.wrist()];
        let anchor = HandAnchor { frame: 30, hand: Hand::Right, wrist_position: target, wrist_rotation: rotation };
        // Two calls (two segments) must give the same as one.
        let (a, b) = poses.split_at_mut(25);
        reach_hand_anchors(&sk, a, 0, &[anchor]);
        reach_hand_anchors(&sk, b, 25, &[anchor]);
        let at = sk.forward_kinematics(&poses[30]);
        assert!(at.positions[Hand::Right.wrist()].distance(target) < 0.005);
        assert!(at.rotations[Hand::Right.wrist()].angle_between(rotation) < 0.01);
        // Far from the anchor the arm is untouched; in between it is on its way.
        let far = sk.forward_kinematics(&poses[5]);
        assert!(far.positions[Hand::Right.wrist()].distance(rest.positions[Hand::Right.wrist()]) < 1e-5);
        let mid = sk.forward_kinematics(&poses[20]).positions[Hand::Right.wrist()];
        let d0 = rest.positions[Hand::Right.wrist()].distance(target);
        assert!(mid.distance(target) < d0 && mid.distance(target) > 0.01);
    }

    #[test]
    fn hands_inside_a_table_are_moved_out_except_at_their_anchor() {
        use crate::grasp::optimizer::FnField;
        let sk = Skeleton::canonical();
        let rest = sk.forward_kinematics(&Pose::rest(&sk));
        let wrist = rest.positions[Hand::Right.wrist()];
        // A 4 cm table top through the hanging right wrist, reaching 10 cm past it on every side.
        let (centre, half) = (wrist, Vec3::new(0.1, 0.02, 0.1));
        let table = FnField(move |p: Vec3| {
            let q = (p - centre).abs() - half;
            q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
        });
        let mut poses: Vec<Pose> = (0..60).map(|_| Pose::rest(&sk)).collect();
        let anchor = HandAnchor {
            frame: 50,
            hand: Hand::Right,
            wrist_position: wrist,
            wrist_rotation: rest.rotations[Hand::Right.wrist()],
        };
        assert!(hand_depth(&sk, &poses[0], Hand::Right, &table).0 > 0.02, "the test hand starts inside");
        keep_hands_out_of_scene(&sk, &mut poses, 0, &[anchor], &table);
        for f in [0, 10, 25] {
            let depth = hand_depth(&sk, &poses[f], Hand::Right, &table).0;
            assert!(depth <= HAND_SCENE_TOLERANCE, "frame {f}: {depth}");
        }
        // At the anchor the planned grasp rules; the left hand was never inside.
        let at = sk.forward_kinematics(&poses[50]);
        assert!(at.positions[Hand::Right.wrist()].distance(wrist) < 1e-5);
        assert_eq!(
            poses[10].local_rotations[crate::skeleton::LEFT_SHOULDER],
            Pose::rest(&sk).local_rotations[crate::skeleton::LEFT_SHOULDER]
        );
    }

    #[test]
    fn cleanup_smooths_a_one_frame_step_and_hands_out_every_frame_once() {
        let sk = Skeleton::canonical();
        let mut poses: Vec<Pose> = (0..40).map(|_| crate::skeleton::standing_pose(&sk)).collect();
        // A 6 cm step of the root at frame 20, as at a token seam.
        for p in &mut poses[20..] {
            p.root_translation.y += 0.06;
        }
        let mut c = Cleanup::default();
        let mut out = c.push(&sk, &poses[..25], false, &CleanupInputs::default());
        assert_eq!(out.len(), 25 - SMOOTH_RADIUS, "the last frames wait for look-ahead");
        out.extend(c.push(&sk, &poses[25..], true, &CleanupInputs::default()));
        assert_eq!(out.len(), 40);
        let jumps: Vec<f32> =
            out.windows(2).map(|w| (w[1].root_translation.y - w[0].root_translation.y).abs()).collect();
        assert!(jumps.iter().all(|j| *j < 0.03), "largest step {:?}", jumps.iter().copied().fold(0.0, f32::max));
        assert!((out[39].root_translation.y - poses[39].root_translation.y).abs() < 1e-5);
    }

    #[test]
    fn a_fast_crouch_is_played_at_the_pelvis_speed_limit_and_caught_up() {
        let sk = Skeleton::canonical();
        let mut poses: Vec<Pose> = (0..60).map(|_| crate::skeleton::standing_pose(&sk)).collect();
        // The network drops the pelvis 30 cm in 5 frames (6 cm per frame) and stays down.
        for (f, p) in poses.iter_mut().enumerate().skip(20) {
            p.root_translation.y -= 0.06 * (f - 19).min(5) as f32;
        }
        let mut c = Cleanup::default();
        let mut out = c.push(&sk, &poses[..30], false, &CleanupInputs::default());
        out.extend(c.push(&sk, &poses[30..], true, &CleanupInputs::default()));
        let steps: Vec<f32> =
            out.windows(2).map(|w| (w[1].root_translation.y - w[0].root_translation.y).abs()).collect();
        assert!(steps.iter().all(|s| *s <= MAX_PELVIS_STEP + 1e-5), "{steps:?}");
        assert!(steps.iter().any(|s| *s > MAX_PELVIS_STEP - 1e-4), "the limit is reached: {steps:?}");
        assert!((out[59].root_translation.y - poses[59].root_translation.y).abs() < 1e-5, "caught up");
    }
}
