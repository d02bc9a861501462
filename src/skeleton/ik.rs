//! Inverse kinematics on the canonical skeleton: analytic two-bone chains (legs, arms) and helpers to
//! set a joint's world rotation. Used by the corpus synthesizer (foot locks, reaching, sitting), the
//! clean-up of generated motion (`diffusion::cleanup`) and the grasp optimizer; engine-free.

use bevy::math::{Mat3, Quat, Vec3};

use crate::skeleton::limits::joint_limits;
use crate::skeleton::rotation::rotation_between;
use crate::skeleton::{
    Hand, JointId, LEFT_ANKLE, LEFT_ELBOW, LEFT_HIP, LEFT_KNEE, LEFT_SHOULDER, LEFT_WRIST, PARENTS, PELVIS, Pose,
    RIGHT_ANKLE, RIGHT_ELBOW, RIGHT_HIP, RIGHT_KNEE, RIGHT_SHOULDER, RIGHT_WRIST, SPINE1, SPINE2, SPINE3, Skeleton,
};

/// A chain of three joints, each the parent of the next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TwoBoneChain {
    /// The chain's first joint (hip or shoulder), which swings the whole chain.
    pub root: JointId,
    /// The middle joint (knee or elbow), which bends.
    pub mid: JointId,
    /// The end effector (ankle or wrist).
    pub end: JointId,
}

impl TwoBoneChain {
    /// The leg on this side: hip, knee, ankle.
    pub fn leg(side: Hand) -> Self {
        match side {
            Hand::Left => Self { root: LEFT_HIP, mid: LEFT_KNEE, end: LEFT_ANKLE },
            Hand::Right => Self { root: RIGHT_HIP, mid: RIGHT_KNEE, end: RIGHT_ANKLE },
        }
    }

    /// The arm on this side: shoulder, elbow, wrist.
    pub fn arm(side: Hand) -> Self {
        match side {
            Hand::Left => Self { root: LEFT_SHOULDER, mid: LEFT_ELBOW, end: LEFT_WRIST },
            Hand::Right => Self { root: RIGHT_SHOULDER, mid: RIGHT_ELBOW, end: RIGHT_WRIST },
        }
    }
}

/// World rotation of every joint's parent frame, i.e. the frame its local rotation is expressed in.
fn parent_world_rotation(rotations: &[Quat], j: JointId) -> Quat {
    PARENTS[j].map_or(Quat::IDENTITY, |p| rotations[p])
}

/// Sets joint `j`'s local rotation so that its world rotation becomes `world`, given the current world
/// rotations (from forward kinematics of `pose`). Descendants' world rotations change accordingly; run
/// forward kinematics again before using them.
pub fn set_world_rotation(pose: &mut Pose, world_rotations: &[Quat], j: JointId, world: Quat) {
    let parent = parent_world_rotation(world_rotations, j);
    pose.local_rotations[j] = (parent.inverse() * world).normalize();
}

/// Rotates joint `j` in the world by `delta` (pre-multiplied), keeping its parent fixed.
fn rotate_world(pose: &mut Pose, world_rotations: &[Quat], j: JointId, delta: Quat) {
    set_world_rotation(pose, world_rotations, j, delta * world_rotations[j]);
}

/// Largest bend of one spine joint when the torso leans towards an arm's target (radians).
const SPINE_REACH_BEND: f32 = 0.35;

/// Leans the torso (spine3, then spine2, then spine1, each by at most [`SPINE_REACH_BEND`]) so that
/// `hand`'s shoulder comes within reach of `target` (97% of the arm's length), when it is not
/// already. Call before the arm's [`solve_two_bone`]: an arm alone cannot get a wrist to a point
/// further than its own length from a shoulder the decoded body holds upright.
pub fn lean_towards(skeleton: &Skeleton, pose: &mut Pose, hand: Hand, target: Vec3) {
    let chain = TwoBoneChain::arm(hand);
    let reach = 0.97 * (skeleton.offsets[chain.mid].length() + skeleton.offsets[chain.end].length());
    for j in [SPINE3, SPINE2, SPINE1] {
        let w = skeleton.forward_kinematics(pose);
        let shoulder = w.positions[chain.root];
        let gap = target - shoulder;
        if gap.length() <= reach {
            return;
        }
        // Where the shoulder would have to be, seen from this spine joint.
        let wanted = target - gap.normalize() * reach;
        let (from, to) = (shoulder - w.positions[j], wanted - w.positions[j]);
        let full = rotation_between(from, to);
        let (axis, angle) = full.to_axis_angle();
        let delta = Quat::from_axis_angle(axis, angle.min(SPINE_REACH_BEND));
        rotate_world(pose, &w.rotations, j, delta);
    }
}

/// Result of a two-bone solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkReport {
    /// Distance from the end joint to the target after the solve (non-zero when out of reach).
    pub residual: f32,
    /// True when the target was farther than the chain can reach (the chain is then nearly straight).
    pub clamped: bool,
}

/// Analytic two-bone IK: moves `chain.end` to `target`, bending the middle joint towards `pole` (a
/// world point the knee or elbow should point at; for a knee, in front of the character). Only the
/// root and middle joints' rotations change; the end joint keeps its local rotation (so its world
/// rotation follows the chain; call [`set_world_rotation`] afterwards to pin it).
pub fn solve_two_bone(skeleton: &Skeleton, pose: &mut Pose, chain: TwoBoneChain, target: Vec3, pole: Vec3) -> IkReport {
    let mut pos = vec![Vec3::ZERO; skeleton.joint_count()];
    let mut rot = vec![Quat::IDENTITY; skeleton.joint_count()];
    skeleton.forward_kinematics_into(pose, &mut pos, &mut rot);
    let (a, b, c) = (pos[chain.root], pos[chain.mid], pos[chain.end]);
    let l1 = skeleton.offsets[chain.mid].length();
    let l2 = skeleton.offsets[chain.end].length();
    let to_target = target - a;
    let reach = l1 + l2;
    let min_reach = (l1 - l2).abs() + 1e-4;
    let raw_d = to_target.length();
    // Keep a sliver of bend so the solve stays well conditioned and the pole decides the bend side.
    let d = raw_d.clamp(min_reach, reach * 0.9995);
    let clamped = raw_d > reach * 0.9995;
    let u = if raw_d > 1e-6 { to_target / raw_d } else { (c - a).normalize_or(Vec3::NEG_Y) };
    // Bend direction: the pole, else the current bend, projected perpendicular to the chain axis.
    let perp = |v: Vec3| v - u * v.dot(u);
    let mut v = perp(pole - a);
    if v.length_squared() < 1e-8 {
        v = perp(b - a);
    }
    if v.length_squared() < 1e-8 {
        v = u.any_orthonormal_vector();
    }
    let v = v.normalize();
    let cos_a = ((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)).clamp(-1.0, 1.0);
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    let new_b = a + l1 * (u * cos_a + v * sin_a);
    let new_c = a + u * d;

    rotate_world(pose, &rot, chain.root, rotation_between(b - a, new_b - a));
    skeleton.forward_kinematics_into(pose, &mut pos, &mut rot);
    rotate_world(pose, &rot, chain.mid, rotation_between(pos[chain.end] - pos[chain.mid], new_c - pos[chain.mid]));
    skeleton.forward_kinematics_into(pose, &mut pos, &mut rot);
    IkReport { residual: pos[chain.end].distance(target), clamped }
}

/// Two-bone IK whose middle joint is a hinge about `axis` (in the middle joint's parent frame), so knees
/// and elbows never twist or bend sideways: flexes the middle joint by the angle that puts the end at
/// `target`'s distance from the root joint, then turns the root joint so the chain points at the
/// target with the middle joint bulging towards `pole`. `flex_sign` is the sign of a flexion about
/// the axis (knees +, elbows -). `root_position` and `parent_rotation` are the root joint's world
/// position and its parent's world rotation. Sets the two local rotations.
#[allow(clippy::too_many_arguments)]
pub fn solve_hinge(
    skeleton: &Skeleton,
    pose: &mut Pose,
    chain: TwoBoneChain,
    axis: Vec3,
    flex_sign: f32,
    root_position: Vec3,
    parent_rotation: Quat,
    target: Vec3,
    pole: Vec3,
) {
    let h = axis.normalize_or(Vec3::X);
    let a = root_position;
    let (o1, o2) = (skeleton.offsets[chain.mid], skeleton.offsets[chain.end]);
    let (l1, l2) = (o1.length(), o2.length());
    // |o1 + R_h(theta) o2|^2 = l1^2 + l2^2 + 2 (c0 + rho cos(theta - phi)).
    let o2_par = h * h.dot(o2);
    let o2_perp = o2 - o2_par;
    let (ca, cb, c0) = (o1.dot(o2_perp), o1.dot(h.cross(o2_perp)), o1.dot(o2_par));
    let rho = (ca * ca + cb * cb).sqrt().max(1e-9);
    let phi = cb.atan2(ca);
    let reach_max = (l1 * l1 + l2 * l2 + 2.0 * (c0 + rho)).max(0.0).sqrt();
    let reach_min = (l1 * l1 + l2 * l2 + 2.0 * (c0 - rho)).max(0.0).sqrt();
    let to = target - a;
    let raw = to.length();
    let d = raw.clamp(reach_min + 1e-3, reach_max * 0.9995);
    let k = 0.5 * (d * d - l1 * l1 - l2 * l2);
    let delta = ((k - c0) / rho).clamp(-1.0, 1.0).acos();
    let mid_local = Quat::from_axis_angle(h, phi + flex_sign * delta);
    // The chain's frame (root -> end direction, hinge axis) in the root's local frame and in the world.
    let e1 = (o1 + mid_local * o2).normalize();
    let h_perp = (h - e1 * h.dot(e1)).normalize_or(e1.any_orthonormal_vector());
    let big_e1 = if raw > 1e-6 { to / raw } else { Vec3::NEG_Y };
    let mut pw = pole - a;
    pw -= big_e1 * pw.dot(big_e1);
    let pw = pw.try_normalize().unwrap_or(big_e1.any_orthonormal_vector()) * flex_sign;
    let m_local = Mat3::from_cols(e1, h_perp, e1.cross(h_perp));
    let m_world = Mat3::from_cols(big_e1, pw.cross(big_e1), pw);
    let root_world = Quat::from_mat3(&(m_world * m_local.transpose())).normalize();
    pose.local_rotations[chain.root] = (parent_rotation.inverse() * root_world).normalize();
    pose.local_rotations[chain.mid] = mid_local;
}

/// Two-bone leg IK with the knee a hinge about its joint-limit flex axis (so knees never twist or bend
/// sideways): flexes the knee by the angle that puts the ankle at `target`'s distance from the hip, then
/// turns the hip so the leg points at the target with the knee towards `pole`. Falls back to
/// [`solve_two_bone`] when the limits have no knee axis.
pub fn solve_leg_hinge(sk: &Skeleton, pose: &mut Pose, chain: TwoBoneChain, target: Vec3, pole: Vec3) {
    let Some(h) = joint_limits().flex_axis(chain.mid).and_then(|a| a.try_normalize()) else {
        solve_two_bone(sk, pose, chain, target, pole);
        return;
    };
    // The hips hang from the pelvis, whose local rotation is its world rotation. Knees flex positively.
    let parent = pose.local_rotations[PELVIS];
    let hip = pose.root_translation + parent * sk.offsets[chain.root];
    solve_hinge(sk, pose, chain, h, 1.0, hip, parent, target, pole);
}

/// Two-bone arm IK with the elbow a hinge about its joint-limit flex axis (elbows flex negatively), the
/// elbow bulging towards `pole`. Why not [`solve_two_bone`]: its shortest-arc turn of the forearm can
/// bend an elbow sideways or twist it, which a decoded pose whose wrist must move a few centimetres
/// turns into elbows outside their limits. Falls back to [`solve_two_bone`] when the limits have no
/// elbow axis.
pub fn solve_arm_hinge(sk: &Skeleton, pose: &mut Pose, hand: Hand, target: Vec3, pole: Vec3) {
    let chain = TwoBoneChain::arm(hand);
    let Some(h) = joint_limits().flex_axis(chain.mid).and_then(|a| a.try_normalize()) else {
        solve_two_bone(sk, pose, chain, target, pole);
        return;
    };
    let w = sk.forward_kinematics(pose);
    let parent = PARENTS[chain.root].map_or(Quat::IDENTITY, |p| w.rotations[p]);
    solve_hinge(sk, pose, chain, h, -1.0, w.positions[chain.root], parent, target, pole);
}

/// [`solve_leg_hinge`] whose result stays inside the joint limits: where the solve needs a hip rotation
/// outside its limit (a planted foot that the body has turned or moved across, so the leg would have to
/// cross under the body), the hip is clamped into its limit and the knee re-aimed, within its own
/// limit, as close to `target` as the clamped thigh allows. The ankle then falls short of the target
/// rather than the leg leaving its range of motion. Returns whether anything had to be clamped.
pub fn solve_leg_hinge_within_limits(
    sk: &Skeleton,
    pose: &mut Pose,
    chain: TwoBoneChain,
    target: Vec3,
    pole: Vec3,
) -> bool {
    solve_leg_hinge(sk, pose, chain, target, pole);
    let limits = joint_limits();
    let (hip, knee) = (pose.local_rotations[chain.root], pose.local_rotations[chain.mid]);
    let hip_clamped = limits.clamp(chain.root, hip);
    if hip_clamped == hip {
        let knee_clamped = limits.clamp(chain.mid, knee);
        pose.local_rotations[chain.mid] = knee_clamped;
        return knee_clamped != knee;
    }
    pose.local_rotations[chain.root] = hip_clamped;
    // The knee turns about its hinge axis (in the thigh's frame) by the angle that points the shin at
    // the target as seen from the knee.
    let mut knee_new = knee;
    if let Some(h) = limits.flex_axis(chain.mid).and_then(|a| a.try_normalize()) {
        let pelvis = pose.local_rotations[PELVIS];
        let thigh = pelvis * hip_clamped;
        let knee_position = pose.root_translation + pelvis * sk.offsets[chain.root] + thigh * sk.offsets[chain.mid];
        let perp = |v: Vec3| v - h * v.dot(h);
        let (shin, want) = (perp(sk.offsets[chain.end]), perp(thigh.inverse() * (target - knee_position)));
        if shin.length_squared() > 1e-10 && want.length_squared() > 1e-10 {
            knee_new = Quat::from_axis_angle(h, shin.cross(want).dot(h).atan2(shin.dot(want)));
        }
    }
    pose.local_rotations[chain.mid] = limits.clamp(chain.mid, knee_new);
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{LEFT_FOOT, PELVIS};

    #[test]
    fn the_torso_leans_only_for_targets_beyond_the_arm() {
        let sk = Skeleton::canonical();
        let rest = Pose::rest(&sk);
        let w = sk.forward_kinematics(&rest);
        let shoulder = w.positions[RIGHT_SHOULDER];
        let arm = sk.offsets[RIGHT_ELBOW].length() + sk.offsets[RIGHT_WRIST].length();
        // Within reach: nothing moves.
        let mut near = rest.clone();
        lean_towards(&sk, &mut near, Hand::Right, shoulder + Vec3::new(0.0, -0.3, 0.2));
        assert_eq!(near.local_rotations, rest.local_rotations);
        // 25 cm beyond reach, low in front: the spine bends, each joint by at most the limit, and the
        // shoulder comes within reach so that the arm solve lands the wrist on the target.
        let target = shoulder + Vec3::new(0.0, -0.5, 1.0).normalize() * (arm + 0.25);
        let mut far = rest.clone();
        lean_towards(&sk, &mut far, Hand::Right, target);
        for j in [SPINE1, SPINE2, SPINE3] {
            let bend = far.local_rotations[j].angle_between(rest.local_rotations[j]);
            assert!(bend <= SPINE_REACH_BEND + 1e-4, "joint {j} bends {bend}");
        }
        let pole = w.positions[RIGHT_ELBOW] + Vec3::new(0.0, -0.1, -0.1);
        solve_two_bone(&sk, &mut far, TwoBoneChain::arm(Hand::Right), target, pole);
        let wrist = sk.forward_kinematics(&far).positions[RIGHT_WRIST];
        assert!(wrist.distance(target) < 0.01, "wrist {} m from the target", wrist.distance(target));
    }

    #[test]
    fn leg_reaches_reachable_targets_and_bends_forward() {
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        pose.root_translation.y -= 0.15; // crouch: the ankles must move up relative to the hips
        let rest = sk.rest_positions();
        let target = rest[LEFT_ANKLE] + Vec3::new(0.02, 0.0, 0.1);
        let pole = rest[LEFT_KNEE] + Vec3::Z;
        let r = solve_two_bone(&sk, &mut pose, TwoBoneChain::leg(Hand::Left), target, pole);
        assert!(!r.clamped);
        assert!(r.residual < 1e-4, "residual {}", r.residual);
        let w = sk.forward_kinematics(&pose);
        // The knee points forward (+Z), in front of the hip-ankle line.
        let mid = (w.positions[LEFT_HIP] + w.positions[LEFT_ANKLE]) * 0.5;
        assert!(w.positions[LEFT_KNEE].z > mid.z + 0.05);
        // Bone lengths are unchanged by construction; the foot follows the ankle.
        assert!((w.positions[LEFT_FOOT] - w.positions[LEFT_ANKLE]).length() > 0.05);
        assert_eq!(w.positions[PELVIS], pose.root_translation);
    }

    #[test]
    fn out_of_reach_targets_are_clamped_not_nan() {
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        let r = solve_two_bone(&sk, &mut pose, TwoBoneChain::arm(Hand::Right), Vec3::new(-3.0, 1.4, 0.5), Vec3::ZERO);
        assert!(r.clamped && r.residual > 1.0);
        assert!(pose.is_finite());
        // Degenerate: target at the shoulder itself.
        let w = sk.forward_kinematics(&pose);
        let r = solve_two_bone(&sk, &mut pose, TwoBoneChain::arm(Hand::Right), w.positions[RIGHT_SHOULDER], Vec3::ZERO);
        assert!(pose.is_finite() && r.residual.is_finite());
    }

    #[test]
    fn leg_ik_within_limits_keeps_a_crossed_foot_inside_the_hip_range() {
        use crate::skeleton::limits::joint_limits;
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        pose.root_translation.y -= 0.08;
        let rest = sk.rest_positions();
        let chain = TwoBoneChain::leg(Hand::Right);
        // A right foot still planted far to the left, behind the left foot (what a sharp left turn about a
        // planted right foot leads to): plain IK adducts the hip well past its limit.
        let target = rest[RIGHT_ANKLE] + Vec3::new(0.6, 0.05, -0.15);
        let pole = (rest[RIGHT_HIP] + target) * 0.5 + Vec3::Z;
        let mut plain = pose.clone();
        solve_leg_hinge(&sk, &mut plain, chain, target, pole);
        let limits = joint_limits();
        assert!(limits.excess(RIGHT_HIP, plain.local_rotations[RIGHT_HIP]) > 0.1);
        assert!(solve_leg_hinge_within_limits(&sk, &mut pose, chain, target, pole));
        for j in [chain.root, chain.mid] {
            assert!(limits.excess(j, pose.local_rotations[j]) < 1e-3, "joint {j}");
        }
        // The ankle gets as near as the clamped hip lets it, not flung away.
        let w = sk.forward_kinematics(&pose);
        assert!(w.positions[RIGHT_ANKLE].distance(target) < 0.3, "{}", w.positions[RIGHT_ANKLE].distance(target));
        // A reachable target inside the range is solved exactly as plain IK does.
        let easy = rest[RIGHT_ANKLE] + Vec3::new(0.0, 0.05, 0.1);
        let (mut a, mut b) = (Pose::rest(&sk), Pose::rest(&sk));
        solve_leg_hinge(&sk, &mut a, chain, easy, pole);
        assert!(!solve_leg_hinge_within_limits(&sk, &mut b, chain, easy, pole));
        assert_eq!(a, b);
    }

    #[test]
    fn set_world_rotation_pins_a_joint() {
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        pose.local_rotations[LEFT_SHOULDER] = Quat::from_rotation_z(-1.0);
        let w = sk.forward_kinematics(&pose);
        let want = Quat::from_rotation_y(0.7);
        set_world_rotation(&mut pose, &w.rotations, LEFT_WRIST, want);
        let w = sk.forward_kinematics(&pose);
        assert!(w.rotations[LEFT_WRIST].angle_between(want) < 1e-4);
    }
}
