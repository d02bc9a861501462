//! The grasp synthesis optimizer: a full-body standing pose that brings one hand to a grasp on the
//! object, fingers closed until contact, body out of the scene, balanced, within joint limits.
//!
//! It is a search over a handful of stances, each solved analytically:
//!
//! 1. the hand target: for an upright object the palm goes against its side at the grasp height,
//!    fingers pointing along the approach (the forearm's direction) and wrapping around it; for a
//!    flat object the palm goes on top; the palm distance comes from the object's exact surface;
//! 2. stances: body headings around the approach, a crouch and a forward bend chosen by the hand's
//!    height; the pelvis is placed so that the shoulder sits at 85% of the arm's reach from the
//!    wrist target; feet are put under the centre of mass (balance by construction), legs and arm
//!    solved with two-bone IK (three elbow poles), the wrist rotation pinned, the pose clamped into
//!    the joint limits (`skeleton::limits`) and re-solved;
//! 3. each stance is scored by scene penetration of 1200 body vertices (signed distance), the
//!    wrist's residual after clamping, and balance; the best one gets its fingers closed
//!    ([`super::hand::close_fingers`]).

use bevy::math::{Quat, Vec2, Vec3};

use super::GraspError;
use super::body::{BodyModel, penetration};
use super::hand::{FingerReport, close_fingers, rest_frame, wrist_rotation};
use super::object::{GraspObject, GraspStyle, ObjectPose};
use crate::scene::sdf::{SceneSdf, SdfGrid};
use crate::skeleton::ik::{TwoBoneChain, set_world_rotation, solve_two_bone};
use crate::skeleton::limits::{clamp_pose, limit_violations};
use crate::skeleton::{
    BODY_JOINTS, Hand, JOINT_COUNT, LEFT_ANKLE, LEFT_FOOT, LEFT_SHOULDER, NECK, PELVIS, Pose, RELAXED_CURL,
    RIGHT_ANKLE, RIGHT_FOOT, RIGHT_SHOULDER, SPINE1, SPINE2, SPINE3, Skeleton, finger_curl_rotations,
};

/// A signed distance field of the scene (negative inside).
pub trait SceneField: Sync {
    /// Signed distance (metres) from the world point `p` to the scene surface, negative inside.
    fn signed_distance(&self, p: Vec3) -> f32;
}

/// Where a grasp's pelvis may stand, seen from above (x, z). The body check alone cannot see that
/// a stance lies behind a thin outer wall, off the level: a navigation map can.
pub trait StandingArea: Sync {
    /// Whether the pelvis may stand above `pelvis_xz` (world x, z, metres).
    fn can_stand(&self, pelvis_xz: Vec2) -> bool;
}

/// Anywhere: the body check against the scene decides alone.
pub struct AnyFloor;

impl StandingArea for AnyFloor {
    fn can_stand(&self, _: Vec2) -> bool {
        true
    }
}

impl SceneField for SceneSdf {
    fn signed_distance(&self, p: Vec3) -> f32 {
        self.signed_distance_clamped(p, 0.3)
    }
}

impl SceneField for SdfGrid<'_> {
    fn signed_distance(&self, p: Vec3) -> f32 {
        SdfGrid::signed_distance(self, p)
    }
}

/// Any closure as a field (tests, analytic scenes).
pub struct FnField<F>(pub F);

impl<F: Fn(Vec3) -> f32 + Sync> SceneField for FnField<F> {
    fn signed_distance(&self, p: Vec3) -> f32 {
        (self.0)(p)
    }
}

/// Knobs of the search.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizerConfig {
    /// Body headings tried, relative to the approach direction (degrees).
    pub heading_offsets_deg: Vec<f32>,
    /// Shoulder-to-wrist distance as a share of the arm's length.
    pub reach_ratio: f32,
    /// Summed interior depth of the checked body vertices above which a stance is refused (m).
    pub max_penetration: f32,
    /// Gap left between the palm and the object surface (m).
    pub palm_gap: f32,
    /// Largest wrist position error after clamping into the joint limits (m).
    pub max_wrist_error: f32,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            heading_offsets_deg: vec![-30.0, 0.0, 30.0],
            reach_ratio: 0.85,
            max_penetration: 0.01,
            palm_gap: 0.003,
            max_wrist_error: 0.015,
        }
    }
}

/// The object to grasp and its surroundings.
pub struct GraspSetup<'a> {
    /// The object to grasp.
    pub object: &'a GraspObject,
    /// Where the object stands (world).
    pub pose: ObjectPose,
    /// The scene without the object.
    pub scene: &'a dyn SceneField,
    /// Height of the floor the body stands on (world y, metres).
    pub floor: f32,
    /// Where the pelvis may stand ([`AnyFloor`] to let the body check decide alone).
    pub standing: &'a dyn StandingArea,
}

/// A solved grasp.
#[derive(Clone, Debug, PartialEq)]
pub struct SolvedGrasp {
    /// The full-body world pose, fingers closed on the object.
    pub pose: Pose,
    /// The grasping hand.
    pub hand: Hand,
    /// Yaw of the approach (the forearm's horizontal direction; 0 = +Z).
    pub approach_yaw: f32,
    /// What closing the fingers achieved (curls, contacts, depth inside the object).
    pub fingers: FingerReport,
    /// Summed interior depth of the 1200 checked body vertices (m).
    pub scene_penetration: f32,
    /// Checked body vertices deeper than 1 mm inside the scene.
    pub penetrating_vertices: usize,
    /// Signed distance of the centre of mass's floor projection to the edge of the support area
    /// (positive inside).
    pub balance_margin: f32,
    /// Summed joint-limit excess (radians) of the final pose.
    pub limit_excess: f32,
    /// Wrist distance to its target (m).
    pub wrist_error: f32,
}

impl SolvedGrasp {
    /// Whether the fingers hold the object ([`FingerReport::holds`]).
    pub fn contact(&self) -> bool {
        self.fingers.holds()
    }
}

/// The hand target for an approach: wrist position and rotation.
pub fn hand_target(object: &GraspObject, pose: &ObjectPose, hand: Hand, approach_yaw: f32, gap: f32) -> (Vec3, Quat) {
    let forward = Vec3::new(approach_yaw.sin(), 0.0, approach_yaw.cos());
    let (fingers, palm, contact) = match object.style {
        GraspStyle::SideWrap => {
            // Palm normal horizontal and perpendicular to the fingers, thumb up.
            let palm = match hand {
                Hand::Right => Vec3::Y.cross(forward),
                Hand::Left => forward.cross(Vec3::Y),
            };
            let axis = pose.to_world(Vec3::new(0.0, object.grasp_height, 0.0));
            let local_out = Quat::from_rotation_y(-pose.yaw) * -palm;
            let r = object.radius_towards(local_out, object.grasp_height);
            // The palm sits a little behind the axis so that the fingers wrap its far side.
            (forward, palm, axis - palm * (r + gap) - forward * 0.012)
        }
        GraspStyle::Top => {
            // The palm rests on the back half, the fingers drape over the front: its centre goes
            // behind the object's centre (TOP_PALM_BACK), as high as the highest surface point under the palm.
            let side = Vec3::Y.cross(forward);
            let centre = pose.position - forward * TOP_PALM_BACK;
            let mut top = 0.0f32;
            // Under the palm and the straight fingers (which reach about 13 cm past the palm centre).
            for a in [-0.03, 0.0, 0.03, 0.06, 0.09, 0.12] {
                for b in [-0.03, 0.0, 0.03] {
                    let local = pose.to_local(centre + forward * a + side * b);
                    top = top.max(top_height(object, local.x, local.z));
                }
            }
            (forward, Vec3::NEG_Y, Vec3::new(centre.x, pose.position.y + top + gap, centre.z))
        }
    };
    let rotation = wrist_rotation(hand, fingers, palm);
    let (_, _, palm_local) = rest_frame(hand);
    (contact - rotation * palm_local, rotation)
}

/// How far behind a top-grasped object's centre the palm centre goes (m). Flexing fingers on a low
/// object (a 3.8 cm mouse) touch its far shoulder only when the knuckles stand well behind its far
/// edge; further forward they overshoot and stop on the table. On an open table, mouse grasps
/// from 24 approaches x 4 object turns hold in 22 of 96 at 3.5 cm, 38 at 4 cm, 60 at 4.5 cm, 58 at
/// 5 cm and 36 at 5.5 cm (the rest of the 96 collide with the small test table's corners).
const TOP_PALM_BACK: f32 = 0.045;

/// Height of the object's highest surface point above local `(x, z)` (0 where nothing is there):
/// a downward march in 3 mm steps, then bisection.
fn top_height(object: &GraspObject, x: f32, z: f32) -> f32 {
    let inside = |y: f32| object.local_signed_distance(Vec3::new(x, y, z)) <= 0.0;
    let mut hi = object.size.y + 0.01;
    let mut lo = hi;
    while lo > 0.0 {
        lo -= 0.003;
        if inside(lo) {
            break;
        }
        hi = lo;
    }
    if lo <= 0.0 {
        return 0.0;
    }
    for _ in 0..10 {
        let mid = 0.5 * (lo + hi);
        if inside(mid) { lo = mid } else { hi = mid }
    }
    lo
}

/// Crouch (m) and forward bend (radians) pairs to try, least effort first.
const POSTURES: [(f32, f32); 20] = [
    (0.0, 0.0),
    (0.0, 0.2),
    (0.0, 0.4),
    (0.05, 0.6),
    (0.1, 0.3),
    (0.1, 0.8),
    (0.15, 0.5),
    (0.2, 0.3),
    (0.2, 0.7),
    (0.25, 0.5),
    (0.25, 0.9),
    (0.3, 0.3),
    (0.3, 0.7),
    (0.35, 0.5),
    (0.35, 0.9),
    (0.4, 0.4),
    (0.4, 0.7),
    (0.45, 0.6),
    (0.45, 0.9),
    (0.5, 0.8),
];

/// How many postures each heading tries.
const POSTURES_PER_HEADING: usize = 2;

/// The pose of a stance before the arm reaches: heading, crouch, bend, pelvis on the floor plane.
fn stance(skeleton: &Skeleton, heading: f32, crouch: f32, bend: f32, pelvis_xz: (f32, f32), floor: f32) -> Pose {
    let mut pose = Pose::rest(skeleton);
    pose.root_translation = Vec3::new(pelvis_xz.0, floor + skeleton.rest_pelvis_height() - crouch, pelvis_xz.1);
    pose.local_rotations[PELVIS] = Quat::from_rotation_y(heading);
    for (j, share) in [(SPINE1, 0.4), (SPINE2, 0.35), (SPINE3, 0.25)] {
        pose.local_rotations[j] = Quat::from_rotation_x(bend * share);
    }
    // Look a little down towards the hands.
    pose.local_rotations[NECK] = Quat::from_rotation_x(0.25 + 0.2 * bend);
    // Arms hang relaxed; the grasping one is solved later.
    pose.local_rotations[LEFT_SHOULDER] = Quat::from_rotation_z(-1.25) * Quat::from_rotation_y(-0.15);
    pose.local_rotations[RIGHT_SHOULDER] = Quat::from_rotation_z(1.25) * Quat::from_rotation_y(0.15);
    for hand in Hand::BOTH {
        let curl = finger_curl_rotations(skeleton, hand, RELAXED_CURL);
        for (k, j) in hand.fingers().enumerate() {
            pose.local_rotations[j] = curl[k];
        }
    }
    pose
}

/// Centre of mass (floor plane) from the body joints, torso weighted more.
fn centre_of_mass(positions: &[Vec3]) -> Vec3 {
    let mut sum = Vec3::ZERO;
    let mut weight = 0.0;
    for (j, p) in positions.iter().enumerate().take(BODY_JOINTS) {
        let w = match j {
            PELVIS | SPINE1 | SPINE2 | SPINE3 => 3.0,
            _ => 1.0,
        };
        sum += *p * w;
        weight += w;
    }
    sum / weight
}

/// Puts the feet flat on the floor under the centre of mass.
fn plant_feet(skeleton: &Skeleton, pose: &mut Pose, heading: f32, floor: f32) {
    let world = skeleton.forward_kinematics(pose);
    let com = centre_of_mass(&world.positions);
    let rest = skeleton.rest_positions();
    let yaw = Quat::from_rotation_y(heading);
    let pelvis = pose.root_translation;
    let forward = yaw * Vec3::Z;
    let shift = (com - pelvis).dot(forward).max(0.0);
    for (side, ankle) in [(Hand::Left, LEFT_ANKLE), (Hand::Right, RIGHT_ANKLE)] {
        let lateral = rest[ankle].x * 1.15;
        let target = Vec3::new(pelvis.x, floor + rest[ankle].y, pelvis.z)
            + yaw * Vec3::new(lateral, 0.0, 0.0)
            + forward * (shift - 0.03);
        let knee_pole = target + forward * 1.0 + Vec3::Y * 0.45;
        solve_two_bone(skeleton, pose, TwoBoneChain::leg(side), target, knee_pole);
        let world = skeleton.forward_kinematics(pose);
        set_world_rotation(pose, &world.rotations, ankle, yaw);
    }
}

/// Support area check: signed distance of the centre of mass to the edge of the feet's rectangle
/// (in the body's heading frame), positive inside.
fn balance_margin(positions: &[Vec3], heading: f32) -> f32 {
    let inv = Quat::from_rotation_y(-heading);
    let com = inv * centre_of_mass(positions);
    let feet = [LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT].map(|j| inv * positions[j]);
    let (lo, hi) = feet.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(a, b), p| (a.min(*p), b.max(*p)));
    // The foot's sole reaches a little beyond its joints.
    let (lo, hi) = (lo - Vec3::new(0.05, 0.0, 0.08), hi + Vec3::new(0.05, 0.0, 0.06));
    (com.x - lo.x).min(hi.x - com.x).min(com.z - lo.z).min(hi.z - com.z)
}

/// Solves the grasping arm (three elbow poles), pins the wrist, clamps into the limits; returns
/// the wrist position error.
fn reach(skeleton: &Skeleton, pose: &mut Pose, hand: Hand, wrist: Vec3, rotation: Quat, heading: f32) -> f32 {
    let chain = TwoBoneChain::arm(hand);
    let yaw = Quat::from_rotation_y(heading);
    let outward = yaw * if hand == Hand::Left { Vec3::X } else { Vec3::NEG_X };
    let start = pose.clone();
    let mut best: Option<(f32, Pose)> = None;
    for (down, out, back) in [(0.6, 0.5, 0.2), (0.8, 0.25, 0.35), (0.4, 0.8, 0.0)] {
        let mut candidate = start.clone();
        let mut error = f32::INFINITY;
        for _ in 0..3 {
            let world = skeleton.forward_kinematics(&candidate);
            let shoulder = world.positions[chain.root];
            let pole = shoulder + Vec3::NEG_Y * down + outward * out - yaw * Vec3::Z * back;
            solve_two_bone(skeleton, &mut candidate, chain, wrist, pole);
            let world = skeleton.forward_kinematics(&candidate);
            set_world_rotation(&mut candidate, &world.rotations, hand.wrist(), rotation);
            clamp_pose(&mut candidate);
            let world = skeleton.forward_kinematics(&candidate);
            let rot_error = world.rotations[hand.wrist()].angle_between(rotation);
            error = world.positions[hand.wrist()].distance(wrist) + 0.05 * rot_error;
            if error < 2e-3 {
                break;
            }
        }
        if best.as_ref().is_none_or(|(e, _)| error < *e) {
            best = Some((error, candidate));
        }
    }
    let (error, solved) = best.unwrap_or((f32::INFINITY, start));
    *pose = solved;
    error
}

/// The grasp synthesis optimizer for one hand and one approach direction. See the
/// [module docs](self).
pub fn synthesize_grasp(
    body: &BodyModel,
    setup: &GraspSetup,
    hand: Hand,
    approach_yaw: f32,
    config: &OptimizerConfig,
) -> Result<SolvedGrasp, GraspError> {
    let skeleton = &body.skeleton;
    let height = setup.pose.position.y - setup.floor;
    if !(0.15..=1.75).contains(&height) || !setup.pose.position.is_finite() {
        return Err(GraspError::OutOfReach(format!("the object stands {height:.2} m above the floor")));
    }
    let (wrist, rotation) = hand_target(setup.object, &setup.pose, hand, approach_yaw, config.palm_gap);
    // The palm itself must have room: a wrist target inside the scene (behind glass, in a closed
    // cabinet) cannot be reached from any stance.
    let (_, _, palm_local) = rest_frame(hand);
    let palm = wrist + rotation * palm_local;
    let palm_room = setup.scene.signed_distance(palm).min(setup.scene.signed_distance(wrist));
    if palm_room < 0.01 {
        return Err(GraspError::Enclosed(format!(
            "the hand would be {:.3} m inside the scene at the object (approach {:.0} deg)",
            -palm_room.min(0.0),
            approach_yaw.to_degrees()
        )));
    }
    let arm_length = skeleton.offsets[hand.wrist()].length() + skeleton.offsets[TwoBoneChain::arm(hand).mid].length();
    let target_reach = config.reach_ratio * arm_length;
    let forward = Vec3::new(approach_yaw.sin(), 0.0, approach_yaw.cos());
    let check_transforms_pen = |pose: &Pose| {
        let world = skeleton.forward_kinematics(pose);
        let points = body.posed(&body.transforms(&world), &body.check);
        (penetration(&points, |p| setup.scene.signed_distance(p)), world)
    };

    let mut best: Option<(f32, SolvedGrasp)> = None;
    let mut least_penetration = f32::INFINITY;
    let mut standing_room = false;
    for offset in &config.heading_offsets_deg {
        let heading = approach_yaw + offset.to_radians();
        let mut tried = 0;
        for &(crouch, bend) in &POSTURES {
            if tried >= POSTURES_PER_HEADING {
                break;
            }
            // Where the shoulder is for a stance at the origin; the wrist should hang a little below it.
            let trial = stance(skeleton, heading, crouch, bend, (0.0, 0.0), setup.floor);
            let shoulder_joint = if hand == Hand::Left { LEFT_SHOULDER } else { RIGHT_SHOULDER };
            let shoulder = skeleton.forward_kinematics(&trial).positions[shoulder_joint];
            let dy = wrist.y - shoulder.y;
            if dy < -0.8 * target_reach || dy > 0.35 * target_reach {
                continue;
            }
            tried += 1;
            let dh = (target_reach * target_reach - dy * dy).sqrt();
            let shoulder_xz = Vec3::new(wrist.x, 0.0, wrist.z) - forward * dh;
            let pelvis_xz = (shoulder_xz.x - shoulder.x, shoulder_xz.z - shoulder.z);
            let mut pose = stance(skeleton, heading, crouch, bend, pelvis_xz, setup.floor);
            // Cheap rejection: the torso must stand in free space.
            let torso = pose.root_translation + Vec3::Y * 0.25;
            if setup.scene.signed_distance(torso) < 0.12
                || !setup.standing.can_stand(Vec2::new(pose.root_translation.x, pose.root_translation.z))
            {
                continue;
            }
            standing_room = true;
            plant_feet(skeleton, &mut pose, heading, setup.floor);
            let wrist_error = reach(skeleton, &mut pose, hand, wrist, rotation, heading);
            if wrist_error > config.max_wrist_error {
                continue;
            }
            let ((count, depth), world) = check_transforms_pen(&pose);
            least_penetration = least_penetration.min(depth);
            if depth > config.max_penetration {
                continue;
            }
            let margin = balance_margin(&world.positions, heading);
            let limit_excess: f32 = limit_violations(&pose).iter().map(|(_, e)| e).sum();
            let score = depth * 50.0 + wrist_error * 20.0 + (-margin).max(0.0) * 10.0 + limit_excess;
            if best.as_ref().is_none_or(|(s, _)| score < *s) {
                let solved = SolvedGrasp {
                    pose,
                    hand,
                    approach_yaw,
                    fingers: FingerReport::default(),
                    scene_penetration: depth,
                    penetrating_vertices: count,
                    balance_margin: margin,
                    limit_excess,
                    wrist_error,
                };
                best = Some((score, solved));
            }
        }
    }
    let Some((_, mut solved)) = best else {
        if !standing_room {
            return Err(GraspError::NoStandingRoom(format!(
                "no free floor within reach on the approach at {:.0} deg",
                approach_yaw.to_degrees()
            )));
        }
        if least_penetration.is_finite() {
            return Err(GraspError::Collides { penetration: least_penetration });
        }
        return Err(GraspError::OutOfReach(format!(
            "no stance brings the wrist within {:.0} mm of its target",
            config.max_wrist_error * 1000.0
        )));
    };
    let object_sd = |p: Vec3| setup.object.signed_distance(&setup.pose, p);
    let scene_sd = |p: Vec3| setup.scene.signed_distance(p);
    solved.fingers = close_fingers(skeleton, &mut solved.pose, hand, &object_sd, &scene_sd);
    let ((count, depth), _) = check_transforms_pen(&solved.pose);
    solved.scene_penetration = depth;
    solved.penetrating_vertices = count;
    solved.limit_excess = limit_violations(&solved.pose).iter().map(|(_, e)| e).sum();
    if !solved.fingers.holds() {
        return Err(GraspError::NoContact(format!("{:?}", solved.fingers)));
    }
    debug_assert_eq!(solved.pose.local_rotations.len(), JOINT_COUNT);
    Ok(solved)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table top 0.9 m high (1 m x 0.6 m, 4 cm thick) centred at the origin, as a field.
    fn table(p: Vec3) -> f32 {
        let half = Vec3::new(0.5, 0.02, 0.3);
        let q = (p - Vec3::new(0.0, 0.88, 0.0)).abs() - half;
        q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
    }

    #[test]
    fn grasps_a_bottle_on_a_table_with_either_hand() {
        let body = BodyModel::canonical();
        let bottle = GraspObject::new("bottle").unwrap();
        let field = FnField(|p: Vec3| table(p).min(p.y + 0.05));
        let setup = GraspSetup {
            object: &bottle,
            pose: ObjectPose::new(Vec3::new(0.1, 0.9, -0.2), 0.3),
            scene: &field,
            floor: 0.0,
            standing: &AnyFloor,
        };
        for hand in Hand::BOTH {
            // Approach from -Z (standing on the -Z side of the table, facing +Z).
            let solved = synthesize_grasp(body, &setup, hand, 0.0, &OptimizerConfig::default()).unwrap();
            assert!(solved.contact(), "{hand:?}: {:?}", solved.fingers);
            assert!(solved.scene_penetration <= 0.01, "{}", solved.scene_penetration);
            assert!(solved.wrist_error < 0.015);
            assert!(solved.balance_margin > -0.02, "{}", solved.balance_margin);
            assert!(solved.pose.root_translation.z < -0.5, "stands in front of the table");
            let world = body.skeleton.forward_kinematics(&solved.pose);
            for foot in [LEFT_FOOT, RIGHT_FOOT] {
                assert!(world.positions[foot].y < 0.06, "feet on the floor");
            }
        }
    }

    #[test]
    fn grasps_every_kind_high_and_low() {
        let body = BodyModel::canonical();
        for kind in ["bottle", "cup", "mouse", "book", "bowl", "can"] {
            let object = GraspObject::new(kind).unwrap();
            for top in [0.45f32, 0.9, 1.25] {
                let field = FnField(move |p: Vec3| {
                    let q = (p - Vec3::new(0.0, top - 0.02, 0.0)).abs() - Vec3::new(0.5, 0.02, 0.3);
                    (q.max(Vec3::ZERO).length() + q.max_element().min(0.0)).min(p.y + 0.05)
                });
                let setup = GraspSetup {
                    object: &object,
                    pose: ObjectPose::new(Vec3::new(0.0, top, -0.15), 0.4),
                    scene: &field,
                    floor: 0.0,
                    standing: &AnyFloor,
                };
                let solved = synthesize_grasp(body, &setup, Hand::Right, 0.2, &OptimizerConfig::default());
                let solved = solved.unwrap_or_else(|e| panic!("{kind} at {top}: {e}"));
                assert!(solved.contact(), "{kind} at {top}");
            }
        }
    }

    #[test]
    fn a_mouse_on_an_open_table_is_held_from_most_approaches() {
        // Palm on top of a 3.8 cm dome: the fingers must reach its far shoulder, not the table.
        let body = BodyModel::canonical();
        let object = GraspObject::new("mouse").unwrap();
        let top = 0.75f32;
        // A round table top, 0.3 m radius and 4 cm thick, so that every approach sees the same edge.
        let field = FnField(move |p: Vec3| {
            let d = Vec2::new(Vec2::new(p.x, p.z).length() - 0.3, (p.y - (top - 0.02)).abs() - 0.02);
            (d.max(Vec2::ZERO).length() + d.max_element().min(0.0)).min(p.y + 0.05)
        });
        let mut held = 0;
        for turn in [0.0f32, std::f32::consts::FRAC_PI_2] {
            let pose = ObjectPose::new(Vec3::new(0.0, top, 0.0), turn);
            let setup = GraspSetup { object: &object, pose, scene: &field, floor: 0.0, standing: &AnyFloor };
            for k in 0..8 {
                let approach = k as f32 * std::f32::consts::FRAC_PI_2 * 0.5;
                let solved = synthesize_grasp(body, &setup, Hand::Right, approach, &OptimizerConfig::default());
                held += usize::from(solved.is_ok_and(|s| s.contact()));
            }
        }
        assert!(held >= 12, "{held} of 16 approaches hold the mouse");
    }

    #[test]
    fn infeasible_targets_are_typed_errors() {
        let body = BodyModel::canonical();
        let bottle = GraspObject::new("bottle").unwrap();
        let open = FnField(|p: Vec3| p.y + 0.05);
        let high = GraspSetup {
            object: &bottle,
            pose: ObjectPose::new(Vec3::new(0.0, 2.4, 0.0), 0.0),
            scene: &open,
            floor: 0.0,
            standing: &AnyFloor,
        };
        assert!(matches!(
            synthesize_grasp(body, &high, Hand::Right, 0.0, &OptimizerConfig::default()),
            Err(GraspError::OutOfReach(_))
        ));
        // Behind glass: the bottle stands inside a closed box.
        let glass = FnField(|p: Vec3| {
            let q = (p - Vec3::new(0.0, 1.0, 0.0)).abs() - Vec3::splat(0.3);
            q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
        });
        let behind = GraspSetup {
            object: &bottle,
            pose: ObjectPose::new(Vec3::new(0.0, 0.9, 0.0), 0.0),
            scene: &glass,
            floor: 0.0,
            standing: &AnyFloor,
        };
        let err = synthesize_grasp(body, &behind, Hand::Right, 0.0, &OptimizerConfig::default()).unwrap_err();
        assert!(matches!(err, GraspError::Enclosed(_)), "{err}");
    }
}
