//! Hand geometry for grasping: the palm frame, probe points on the fingers and the palm, and
//! closing the fingers until they touch.
//!
//! In the rest pose (world rotation identity) the left hand's fingers point +X, its palm faces -Y
//! and its thumb sits on the +Z side; the right hand mirrors it (fingers -X).

use bevy::math::{Mat3, Quat, Vec3};

use crate::skeleton::{FINGERTIP_LENGTHS, Hand, JOINT_COUNT, Pose, Skeleton, finger_curl_rotations};

/// Finger radii (thumb .. pinky), about the mannequin's middle segments.
pub const FINGER_RADII: [f32; 5] = [0.011, 0.0088, 0.009, 0.0085, 0.0076];
/// Distance of a finger surface to the object that counts as contact.
pub const CONTACT_TOLERANCE: f32 = 0.004;
/// Depth of a finger surface inside the object that counts as penetration.
pub const PENETRATION_TOLERANCE: f32 = 0.003;

/// Rest-frame finger direction, palm normal and the palm's centre on its surface, relative to the
/// wrist.
pub fn rest_frame(hand: Hand) -> (Vec3, Vec3, Vec3) {
    match hand {
        Hand::Left => (Vec3::X, Vec3::NEG_Y, Vec3::new(0.05, -0.014, 0.0)),
        Hand::Right => (Vec3::NEG_X, Vec3::NEG_Y, Vec3::new(-0.05, -0.014, 0.0)),
    }
}

/// The wrist world rotation that points the fingers along `fingers` and the palm along `palm`
/// (`palm` is made perpendicular to `fingers`).
pub fn wrist_rotation(hand: Hand, fingers: Vec3, palm: Vec3) -> Quat {
    let (f0, n0, _) = rest_frame(hand);
    let f = fingers.normalize_or(f0);
    let n = (palm - f * palm.dot(f)).normalize_or(f.any_orthonormal_vector());
    let rest = Mat3::from_cols(f0, n0, f0.cross(n0));
    let target = Mat3::from_cols(f, n, f.cross(n));
    Quat::from_mat3(&(target * rest.transpose())).normalize()
}

/// A probe on the hand: a point on a finger's centre line (with the finger's radius) or on the
/// palm surface (radius 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Probe {
    /// World position of the probe (metres): on the finger's centre line, or on the palm surface.
    pub point: Vec3,
    /// Finger radius around `point` (metres; 0.9 of it at the fingertip, 0 on the palm).
    pub radius: f32,
    /// 0..5 for fingers (thumb first), 5 for the palm.
    pub part: usize,
}

/// Probes of one finger from world joint positions / rotations.
fn finger_probes(
    skeleton: &Skeleton,
    positions: &[Vec3],
    rotations: &[Quat],
    hand: Hand,
    finger: usize,
    out: &mut Vec<Probe>,
) {
    let first = hand.fingers().start + finger * 3;
    let j = [first, first + 1, first + 2];
    let tip_dir = skeleton.offsets[j[2]].normalize_or(Vec3::X);
    let tip = positions[j[2]] + rotations[j[2]] * (tip_dir * FINGERTIP_LENGTHS[finger]);
    let radius = FINGER_RADII[finger];
    let chain = [positions[j[0]], positions[j[1]], positions[j[2]], tip];
    for s in 0..3 {
        for t in [0.0, 0.5] {
            if finger == 0 && s == 0 && t == 0.0 {
                // The thumb's first joint is the ball of the thumb, part of the palm: it cannot move.
                continue;
            }
            out.push(Probe { point: chain[s].lerp(chain[s + 1], t), radius, part: finger });
        }
    }
    out.push(Probe { point: tip, radius: radius * 0.9, part: finger });
}

/// Points on the palm surface (3 x 3 grid) for the wrist at `wrist` / `rotation`.
fn palm_probes(hand: Hand, wrist: Vec3, rotation: Quat, out: &mut Vec<Probe>) {
    let (f0, n0, centre) = rest_frame(hand);
    let side = f0.cross(n0);
    for a in [-0.025, 0.0, 0.025] {
        for b in [-0.022, 0.0, 0.022] {
            let local = centre + f0 * a + side * b;
            out.push(Probe { point: wrist + rotation * local, radius: 0.0, part: 5 });
        }
    }
    let _ = n0;
}

/// All probes of a hand in a posed skeleton.
pub fn hand_probes(skeleton: &Skeleton, positions: &[Vec3], rotations: &[Quat], hand: Hand) -> Vec<Probe> {
    let mut out = Vec::with_capacity(45);
    for finger in 0..5 {
        finger_probes(skeleton, positions, rotations, hand, finger, &mut out);
    }
    let w = hand.wrist();
    palm_probes(hand, positions[w], rotations[w], &mut out);
    out
}

/// What closing the fingers achieved.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FingerReport {
    /// Curl of each finger (0 open .. 1 fist).
    pub curls: [f32; 5],
    /// Whether each finger ended within [`CONTACT_TOLERANCE`] of the object.
    pub contacts: [bool; 5],
    /// Whether the palm touches the object.
    pub palm_contact: bool,
    /// Deepest finger or palm surface point inside the object (0 when none).
    pub object_penetration: f32,
}

impl FingerReport {
    /// At least two fingers in contact, the thumb or the palm among the contacts (a hold, not a touch).
    pub fn holds(&self) -> bool {
        let fingers = self.contacts.iter().filter(|c| **c).count();
        fingers >= 2 && (self.contacts[0] || self.palm_contact) && self.object_penetration <= PENETRATION_TOLERANCE
    }
}

/// How far a grasping thumb is turned out of the palm plane (radians, about the finger axis):
/// the rest thumb lies under the palm and would be inside anything the palm touches.
pub const THUMB_OPPOSITION: f32 = 0.75;

/// Sets the 3 local rotations of one finger to the curl `c` (the thumb opposed).
pub fn set_finger_curl(skeleton: &Skeleton, pose: &mut Pose, hand: Hand, finger: usize, curl: f32) {
    let rotations = finger_curl_rotations(skeleton, hand, curl);
    let first = hand.fingers().start;
    for s in 0..3 {
        pose.local_rotations[first + finger * 3 + s] = rotations[finger * 3 + s];
    }
    if finger == 0 {
        // Mirroring keeps a rotation about X, so both hands use the same one.
        pose.local_rotations[first] = Quat::from_rotation_x(-THUMB_OPPOSITION) * rotations[0];
    }
}

/// Closes each finger of `hand` from open until it touches the object (`object_sd`: signed
/// distance of a world point to the object) or the scene (`scene_sd`), never into either.
pub fn close_fingers(
    skeleton: &Skeleton,
    pose: &mut Pose,
    hand: Hand,
    object_sd: &dyn Fn(Vec3) -> f32,
    scene_sd: &dyn Fn(Vec3) -> f32,
) -> FingerReport {
    let mut positions = vec![Vec3::ZERO; JOINT_COUNT];
    let mut rotations = vec![Quat::IDENTITY; JOINT_COUNT];
    let mut report = FingerReport::default();
    let mut probes = Vec::with_capacity(8);
    // Clearance of one finger at one curl: (to the object, to the scene).
    let mut clearance = |pose: &mut Pose, finger: usize, curl: f32| -> (f32, f32) {
        set_finger_curl(skeleton, pose, hand, finger, curl);
        skeleton.forward_kinematics_into(pose, &mut positions, &mut rotations);
        probes.clear();
        finger_probes(skeleton, &positions, &rotations, hand, finger, &mut probes);
        probes.iter().fold((f32::INFINITY, f32::INFINITY), |(o, s), p| {
            (o.min(object_sd(p.point) - p.radius), s.min(scene_sd(p.point) - p.radius))
        })
    };
    for finger in 0..5 {
        let (open_object, _) = clearance(pose, finger, 0.0);
        if open_object < -PENETRATION_TOLERANCE {
            // Already inside with the finger straight: leave it open and report the depth.
            report.object_penetration = report.object_penetration.max(-open_object);
            continue;
        }
        let stops = |(o, s): (f32, f32)| o <= CONTACT_TOLERANCE * 0.5 || s <= 0.0;
        let mut free = 0.0f32;
        let mut blocked = None;
        let steps = 16;
        for k in 1..=steps {
            let c = k as f32 / steps as f32;
            if stops(clearance(pose, finger, c)) {
                blocked = Some(c);
                break;
            }
            free = c;
        }
        let curl = match blocked {
            None => 1.0,
            Some(mut hi) => {
                for _ in 0..5 {
                    let mid = 0.5 * (free + hi);
                    if stops(clearance(pose, finger, mid)) { hi = mid } else { free = mid }
                }
                free
            }
        };
        let (o, _) = clearance(pose, finger, curl);
        report.curls[finger] = curl;
        report.contacts[finger] = o <= CONTACT_TOLERANCE;
        report.object_penetration = report.object_penetration.max(-o.min(0.0));
    }
    skeleton.forward_kinematics_into(pose, &mut positions, &mut rotations);
    let mut palm = Vec::with_capacity(9);
    let w = hand.wrist();
    palm_probes(hand, positions[w], rotations[w], &mut palm);
    let palm_clearance = palm.iter().map(|p| object_sd(p.point)).fold(f32::INFINITY, f32::min);
    report.palm_contact = palm_clearance <= CONTACT_TOLERANCE * 2.0;
    report.object_penetration = report.object_penetration.max(-palm_clearance.min(0.0));
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::ik::set_world_rotation;

    #[test]
    fn wrist_rotation_points_fingers_and_palm() {
        for hand in Hand::BOTH {
            let (f0, n0, _) = rest_frame(hand);
            let f = Vec3::new(0.3, -0.2, 1.0).normalize();
            let n = Vec3::new(1.0, 0.0, -0.3).normalize();
            let q = wrist_rotation(hand, f, n);
            assert!((q * f0).distance(f) < 1e-4);
            let n_perp = (n - f * n.dot(f)).normalize();
            assert!((q * n0).distance(n_perp) < 1e-4);
        }
        assert!(wrist_rotation(Hand::Left, Vec3::X, Vec3::NEG_Y).angle_between(Quat::IDENTITY) < 1e-4);
    }

    #[test]
    fn fingers_close_around_a_cylinder_and_stop_at_its_surface() {
        let sk = Skeleton::canonical();
        let hand = Hand::Right;
        let mut pose = Pose::rest(&sk);
        // The right palm faces -Y at the rest wrist; put a horizontal cylinder (axis along Z... the
        // thumb side) under the palm, touching it.
        let world = sk.forward_kinematics(&pose);
        set_world_rotation(&mut pose, &world.rotations, hand.wrist(), Quat::IDENTITY);
        let wrist = world.positions[hand.wrist()];
        let (_, _, palm_centre) = rest_frame(hand);
        let radius = 0.035;
        let axis_point = wrist + palm_centre + Vec3::new(-0.02, -radius - 0.002, 0.0);
        let cylinder = move |p: Vec3| {
            let d = p - axis_point;
            Vec3::new(d.x, d.y, 0.0).length() - radius
        };
        let report = close_fingers(&sk, &mut pose, hand, &cylinder, &|_| 1.0);
        assert!(report.holds(), "{report:?}");
        assert!(report.contacts[1..].iter().all(|c| *c), "{report:?}");
        assert!(report.object_penetration <= PENETRATION_TOLERANCE, "{report:?}");
        assert!(report.curls[2] > 0.2 && report.curls[2] < 1.0, "{report:?}");
        // A wall right under the fingers stops them before the object.
        let mut blocked = Pose::rest(&sk);
        let floor_y = wrist.y - 0.02;
        let report = close_fingers(&sk, &mut blocked, hand, &|_| 1.0, &move |p: Vec3| p.y - floor_y);
        assert!(!report.holds());
        let w = sk.forward_kinematics(&blocked);
        let probes = hand_probes(&sk, &w.positions, &w.rotations, hand);
        assert!(probes.iter().filter(|p| p.part < 5).all(|p| p.point.y - p.radius > floor_y - 1e-3));
    }
}
