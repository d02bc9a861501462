//! Contact clean-up of generated motion, applied to every finished segment before it is played or
//! used as the next segment's prefix:
//!
//! - **Planted feet.** A foot the model marks as in contact (its contact features) and that is near
//!   the floor is locked where it touched down: the leg is re-solved by hinge IK so the ankle carries
//!   the foot to the lock, the foot keeping its decoded orientation. When the body has moved so far that
//!   the leg cannot reach the lock, the lock slides just enough to stay reachable. After lift-off the
//!   remaining offset fades out over [`RELEASE_FRAMES`]. The state carries across segments, so a
//!   contact that spans a segment boundary stays planted.
//! - **Hands at anchors.** Around each hand anchor (grasp, release) the arm is re-solved so the wrist
//!   reaches the anchor's position and rotation, blended in and out over [`REACH_FRAMES`] on each side.
//!
//! Why: the undertrained denoiser's guidance alone leaves feet sliding and wrists centimetres to
//! decimetres off (docs/MODELS.md). A kinematic clean-up is what game animation does on top of any
//! motion source (foot IK, hand IK); it is measured separately from the model (motion-eval reports
//! both) and listed in docs/DEVIATIONS.md.

use bevy::math::{Quat, Vec3};

use crate::diffusion::autoregress::HandAnchor;
use crate::motion::{FEATURE_DIM, FOOT_CONTACT};
use crate::skeleton::ik::{TwoBoneChain, set_world_rotation, solve_leg_hinge, solve_two_bone};
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{Hand, LEFT_ANKLE, LEFT_FOOT, PELVIS, Pose, RIGHT_ANKLE, RIGHT_FOOT, Skeleton};

/// A foot is planted only when its ball is at most this high above the floor (m).
pub const PLANT_HEIGHT: f32 = 0.08;
/// Frames over which a released foot's remaining offset fades out.
pub const RELEASE_FRAMES: usize = 6;
/// Share of the leg's length the hip-to-ankle distance may use (a straight knee looks locked).
const LEG_REACH: f32 = 0.985;
/// Frames over which a hand blends towards an anchor before it, and away after it.
pub const REACH_FRAMES: usize = 20;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
enum FootState {
    #[default]
    Free,
    /// Planted: the ball of the foot is held at this world point.
    Locked(Vec3),
    /// Lifted: the ankle offset at lift-off, and the frames left of its linear fade.
    Releasing(Vec3, usize),
}

/// The foot-lock state carried from one segment to the next (per side, left then right).
#[derive(Clone, Debug, Default)]
pub struct FootLock {
    feet: [FootState; 2],
}

const ANKLES: [usize; 2] = [LEFT_ANKLE, RIGHT_ANKLE];
const BALLS: [usize; 2] = [LEFT_FOOT, RIGHT_FOOT];

impl FootLock {
    /// Plants the feet of `poses` (consecutive frames that follow the frames seen by earlier calls).
    /// `contacts[f][side]` is the model's contact flag for frame `f`; `floor_y` the floor height.
    pub fn apply(&mut self, skeleton: &Skeleton, poses: &mut [Pose], contacts: &[[bool; 2]], floor_y: f32) {
        let sides = [Hand::Left, Hand::Right];
        for (f, pose) in poses.iter_mut().enumerate() {
            let world = skeleton.forward_kinematics(pose);
            let heading = heading_of(pose.local_rotations[PELVIS]);
            let mut targets: [Option<(Vec3, Quat)>; 2] = [None, None];
            for (s, side) in sides.into_iter().enumerate() {
                let ball = world.positions[BALLS[s]];
                let ankle = world.positions[ANKLES[s]];
                let planted = contacts.get(f).is_some_and(|c| c[s]) && ball.y - floor_y <= PLANT_HEIGHT;
                let chain = TwoBoneChain::leg(side);
                let hip = world.positions[chain.root];
                let reach = LEG_REACH * (skeleton.offsets[chain.mid].length() + skeleton.offsets[chain.end].length());
                let offset = match (self.feet[s], planted) {
                    (FootState::Free, true) => {
                        self.feet[s] = FootState::Locked(ball);
                        Vec3::ZERO
                    }
                    (FootState::Releasing(d0, left), true) => {
                        // Touching down while still fading: plant where the foot is shown now.
                        let d = d0 * (left as f32 / RELEASE_FRAMES as f32);
                        self.feet[s] = FootState::Locked(ball + d);
                        d
                    }
                    (FootState::Locked(lock), true) => {
                        let d = reachable_offset(hip, ankle, lock - ball, reach);
                        self.feet[s] = FootState::Locked(ball + d);
                        d
                    }
                    (FootState::Locked(lock), false) => {
                        let d = reachable_offset(hip, ankle, lock - ball, reach);
                        self.feet[s] = FootState::Releasing(d, RELEASE_FRAMES);
                        d
                    }
                    (FootState::Releasing(d0, left), false) => {
                        let left = left.saturating_sub(1);
                        self.feet[s] = if left == 0 { FootState::Free } else { FootState::Releasing(d0, left) };
                        d0 * (left as f32 / RELEASE_FRAMES as f32)
                    }
                    (FootState::Free, false) => Vec3::ZERO,
                };
                if offset.length_squared() > 1e-10 {
                    targets[s] = Some((ankle + offset, world.rotations[ANKLES[s]]));
                }
            }
            if targets.iter().all(Option::is_none) {
                continue;
            }
            for (s, side) in sides.into_iter().enumerate() {
                let Some((target, _)) = targets[s] else { continue };
                let chain = TwoBoneChain::leg(side);
                let hip = world.positions[chain.root];
                // The knee points forward, as the decoded knee does.
                let forward = Quat::from_rotation_y(heading) * Vec3::Z;
                let pole = (hip + target) * 0.5 + forward;
                solve_leg_hinge(skeleton, pose, chain, target, pole);
            }
            // The feet keep their decoded world orientation.
            let solved = skeleton.forward_kinematics(pose);
            for s in 0..2 {
                if let Some((_, rotation)) = targets[s] {
                    set_world_rotation(pose, &solved.rotations, ANKLES[s], rotation);
                }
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

/// The model's foot-contact flags of a segment's frames (`features` is frames x FEATURE_DIM): a foot is
/// in contact when its ankle or ball flag is above one half.
pub fn contact_flags(features: &[f32]) -> Vec<[bool; 2]> {
    features
        .chunks_exact(FEATURE_DIM)
        .map(|x| {
            let c = &x[FOOT_CONTACT];
            [c[0] > 0.5 || c[1] > 0.5, c[2] > 0.5 || c[3] > 0.5]
        })
        .collect()
}

/// Smooth 0-1 weight of frame `f` for an anchor at `anchor_frame`: 1 at the anchor, 0 beyond
/// [`REACH_FRAMES`] away.
fn reach_weight(f: usize, anchor_frame: usize) -> f32 {
    let d = f.abs_diff(anchor_frame) as f32 / REACH_FRAMES as f32;
    if d >= 1.0 {
        return 0.0;
    }
    let t = 1.0 - d;
    t * t * (3.0 - 2.0 * t)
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
            solve_two_bone(skeleton, pose, chain, target, pole);
            let solved = skeleton.forward_kinematics(pose);
            let rotation = world.rotations[hand.wrist()].slerp(anchor.wrist_rotation, w).normalize();
            set_world_rotation(pose, &solved.rotations, hand.wrist(), rotation);
        }
    }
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

    #[test]
    fn planted_feet_stop_skating_and_stay_on_the_leg() {
        let sk = Skeleton::canonical();
        let mut poses = gliding(&sk, 16);
        let floor = sk.forward_kinematics(&poses[0]).positions[LEFT_FOOT].y - 0.03;
        let before = foot_skating_ratio(&positions(&sk, &poses), 30.0, floor);
        assert!(before > 0.9, "the glide skates: {before}");
        let contacts = vec![[true, true]; poses.len()];
        FootLock::default().apply(&sk, &mut poses, &contacts, floor);
        let after = foot_skating_ratio(&positions(&sk, &poses), 30.0, floor);
        assert!(after < before * 0.5, "skating {before} -> {after}");
        // The lock slides only as much as the leg needs: the ankle never leaves the leg's reach.
        for p in &poses {
            let w = sk.forward_kinematics(p);
            let chain = TwoBoneChain::leg(Hand::Left);
            let reach = sk.offsets[chain.mid].length() + sk.offsets[chain.end].length();
            assert!(w.positions[LEFT_ANKLE].distance(w.positions[chain.root]) <= reach + 1e-3);
            assert!(p.local_rotations.iter().all(|q| q.is_finite()));
        }
    }

    #[test]
    fn locks_carry_across_calls_and_fade_after_lift_off() {
        let sk = Skeleton::canonical();
        let mut poses = gliding(&sk, 16);
        let floor = sk.forward_kinematics(&poses[0]).positions[LEFT_FOOT].y - 0.03;
        let start_ball = sk.forward_kinematics(&poses[0]).positions[LEFT_FOOT];
        let mut lock = FootLock::default();
        let (a, b) = poses.split_at_mut(4);
        lock.apply(&sk, a, &vec![[true, false]; 4], floor);
        // The second call continues the same plant.
        lock.apply(&sk, &mut b[..2], &vec![[true, false]; 2], floor);
        let ball = sk.forward_kinematics(&b[1]).positions[LEFT_FOOT];
        assert!(ball.distance(start_ball) < 0.01, "planted across calls: moved {}", ball.distance(start_ball));
        // Lifted: the offset fades out, then the decoded foot is back.
        let original = gliding(&sk, 16);
        lock.apply(&sk, &mut b[2..], &vec![[false, false]; 10], floor);
        let last = sk.forward_kinematics(&b[11]).positions[LEFT_FOOT];
        let decoded = sk.forward_kinematics(&original[15]).positions[LEFT_FOOT];
        assert!(last.distance(decoded) < 1e-3);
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
}

#[cfg(test)]
mod diagnose {
    use std::sync::Arc;

    use super::*;
    use crate::diffusion::autoregress::{WalkOptions, walk_along};
    use crate::diffusion::sampler::{GuidanceConfig, ScoMoGen};
    use crate::motion::ActionLabel;

    /// Prints foot heights, speeds and contact flags of a generated walk (run by hand).
    #[test]
    #[ignore]
    fn print_foot_tracks_of_a_generated_walk() {
        let path = std::env::var_os("HOSIG_MODEL").map_or_else(
            || std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/scomogen.safetensors"),
            std::path::PathBuf::from,
        );
        let model = Arc::new(ScoMoGen::load(&path).unwrap());
        let pts = [bevy::math::Vec2::new(0.0, 0.0), bevy::math::Vec2::new(3.0, 0.0), bevy::math::Vec2::new(4.0, 2.0)];
        let opts = WalkOptions {
            speed: 1.1,
            label: ActionLabel::Walk,
            seed: 3,
            scene_points: Vec::new(),
            guidance: GuidanceConfig::default(),
        };
        let walk = walk_along(model, &pts, &opts).unwrap();
        let sk = Skeleton::canonical();
        let n = walk.clip.frame_count();
        let mut prev: Option<[Vec3; 2]> = None;
        for f in 0..n {
            let w = sk.forward_kinematics(&walk.clip.pose(f));
            let balls = [w.positions[LEFT_FOOT], w.positions[RIGHT_FOOT]];
            let speed = prev.map_or([0.0; 2], |p| {
                [0, 1].map(|s| (balls[s] - p[s]).with_y(0.0).length() * 30.0)
            });
            println!(
                "{f:4} L y={:.3} v={:.2}   R y={:.3} v={:.2}   pelvis y={:.3}",
                balls[0].y, speed[0], balls[1].y, speed[1], w.positions[0].y
            );
            prev = Some(balls);
        }
    }
}
