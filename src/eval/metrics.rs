//! The paper's metrics over one finished task (supplementary section of HOSIG, and the authors'
//! evaluation code as summarized in `REFERENCE.md`):
//!
//! - **Dist**: the object's final position to its target. Our object track blends onto the target
//!   before the release by construction, so that distance is always 0 and says nothing; Dist here
//!   is where the *hand* brings the object: the object rigidly attached to the generated wrist at
//!   the release frame, against the target ([`TaskMetrics::dist_rendered_m`] keeps the other one).
//! - **Time**: the task's duration.
//! - **Scene penetration**: per frame, the summed interior depth (m) of the posed body-mesh
//!   vertices above floor + 0.2 m; a frame penetrates from 1 mm of summed depth; rate over frames,
//!   mean and max of the per-frame sum.
//! - **Contact rate**: share of carrying frames (grasp to release) in which a vertex of the holding
//!   hand is within [`CONTACT_DISTANCE`] of the object's surface.
//! - **Object penetration**: per carrying frame, the summed depth of body vertices inside the
//!   object; mean and max (the paper's hand-object penetration). The object's own penetration into
//!   the scene is reported beside it ([`TaskMetrics::object_scene_penetration_mean`]).
//! - **Foot skating ratio** ([`crate::motion::metrics::foot_skating_ratio`]) and **waypoint error**
//!   (mean horizontal pelvis distance to the planned anchors, on the frames as the model generated
//!   them: the root correction puts the final frames onto the anchors exactly).

use bevy::math::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::diffusion::autoregress::pelvis_anchor_error;
use crate::diffusion::plan::PelvisAnchor;
use crate::grasp::GraspObject;
use crate::humanoid::{HumanoidMesh, posed_vertices};
use crate::motion::MotionClip;
use crate::motion::metrics::foot_skating_ratio;
use crate::scene::sdf::SceneSdf;
use crate::skeleton::{Hand, Skeleton};
use crate::task::ObjectTrackRule;

/// Body vertices lower than this above the floor are not checked (feet on the floor, as in the
/// authors' evaluation code).
pub const PENETRATION_MIN_HEIGHT: f32 = 0.2;
/// A frame penetrates when its summed interior depth exceeds this (m), as in the authors' code.
pub const PENETRATING_FRAME_DEPTH: f32 = 1e-3;
/// A hand vertex this close to the object's surface (or inside it) is in contact (m).
pub const CONTACT_DISTANCE: f32 = 0.01;
/// A task succeeds when the object ends this close to its target (m).
pub const SUCCESS_DISTANCE: f32 = 0.05;
/// Object surface samples checked against the scene per frame (a uniform subsample).
const OBJECT_SAMPLES: usize = 300;

/// Rate, mean and max of per-frame summed depths.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PenetrationStats {
    /// Share of frames whose summed depth exceeds [`PENETRATING_FRAME_DEPTH`] (0 to 1).
    pub rate: f64,
    /// Mean per-frame summed depth (m).
    pub mean: f64,
    /// Largest per-frame summed depth (m).
    pub max: f64,
}

impl PenetrationStats {
    /// From per-frame summed depths (m). No frames give zeros.
    pub fn from_sums(sums: &[f32]) -> Self {
        if sums.is_empty() {
            return Self::default();
        }
        let n = sums.len() as f64;
        Self {
            rate: sums.iter().filter(|s| **s > PENETRATING_FRAME_DEPTH).count() as f64 / n,
            mean: sums.iter().map(|s| *s as f64).sum::<f64>() / n,
            max: sums.iter().map(|s| *s as f64).fold(0.0, f64::max),
        }
    }
}

/// Summed depth of `vertices` (world) inside the scene, counting only those above
/// `floor + PENETRATION_MIN_HEIGHT`.
pub fn scene_penetration_sum(vertices: &[Vec3], sdf: &SceneSdf, floor: f32) -> f32 {
    vertices.iter().filter(|v| v.y > floor + PENETRATION_MIN_HEIGHT).map(|v| sdf.penetration_depth(*v)).sum()
}

/// The object as the hand-object checks see it: its signed distance in its own frame, and a sphere
/// around it that prefilters far vertices (most of the body).
pub struct ObjectProbe<'a> {
    /// The object's shape, queried in its own frame.
    pub object: &'a GraspObject,
    center: Vec3,
    radius: f32,
}

impl<'a> ObjectProbe<'a> {
    /// A probe of `object`: its bounding sphere is centred on the local centre, with half the box diagonal as radius.
    pub fn new(object: &'a GraspObject) -> Self {
        let center = object.local_center();
        let radius = 0.5 * object.size.length();
        Self { object, center, radius }
    }

    /// Signed distance of world points to the object at `(position, rotation)`; points farther
    /// than `CONTACT_DISTANCE` outside the bounding sphere come back as `None` (not asked).
    fn local(&self, position: Vec3, rotation: Quat, p: Vec3) -> Option<f32> {
        let q = rotation.inverse() * (p - position);
        if q.distance(self.center) > self.radius + CONTACT_DISTANCE {
            return None;
        }
        Some(self.object.local_signed_distance(q))
    }

    /// Smallest signed distance of `vertices` to the object (infinite when none is near).
    pub fn min_distance(&self, position: Vec3, rotation: Quat, vertices: &[Vec3]) -> f32 {
        vertices.iter().filter_map(|v| self.local(position, rotation, *v)).fold(f32::INFINITY, f32::min)
    }

    /// Summed depth of `vertices` inside the object.
    pub fn penetration_sum(&self, position: Vec3, rotation: Quat, vertices: &[Vec3]) -> f32 {
        vertices.iter().filter_map(|v| self.local(position, rotation, *v)).map(|d| (-d).max(0.0)).sum()
    }
}

/// The vertices of `mesh` that belong to `hand` (its wrist and finger shapes).
pub fn hand_vertex_indices(mesh: &HumanoidMesh, hand: Hand) -> Vec<usize> {
    let fingers = hand.fingers();
    mesh.parts
        .iter()
        .filter(|p| p.joint == hand.wrist() || fingers.contains(&p.joint))
        .flat_map(|p| p.vertices.clone())
        .collect()
}

/// The metrics of one task. The first twelve fields are the keys `hosig generate --json` prints;
/// the rest explain them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TaskMetrics {
    /// Where the generated wrist holds the object at the release frame, to its target (m); the object's start
    /// to its target when the task never reaches the release.
    pub dist_m: f64,
    /// The task's duration: frames over fps (s).
    pub time_s: f64,
    /// Whether the release frame was reached with `dist_m` under [`SUCCESS_DISTANCE`].
    pub success: bool,
    /// Share of frames whose summed body-in-scene depth exceeds [`PENETRATING_FRAME_DEPTH`] (0 to 1).
    pub scene_penetration_rate: f64,
    /// Mean per-frame summed depth of the body-mesh vertices inside the scene (m), counting only vertices
    /// above floor + [`PENETRATION_MIN_HEIGHT`].
    pub scene_penetration_mean: f64,
    /// Largest per-frame summed depth of the body-mesh vertices inside the scene (m).
    pub scene_penetration_max: f64,
    /// Share of carrying frames in which a vertex of the holding hand is within [`CONTACT_DISTANCE`] of the
    /// object (0 when no frame carries).
    pub contact_rate: f64,
    /// Mean over carrying frames of the summed depth of body vertices inside the object (m).
    pub object_penetration_mean: f64,
    /// Largest summed depth of body vertices inside the object over the carrying frames (m).
    pub object_penetration_max: f64,
    /// Share of the final frames in which a grounded foot skates
    /// ([`crate::motion::metrics::foot_skating_ratio`]).
    pub foot_skating_ratio: f64,
    /// Mean horizontal pelvis distance to the planned pelvis anchors (m), on the frames as the model
    /// generated them.
    pub waypoint_error_m: f64,
    /// Planning and generation (no scene or model loading, no metrics, no file writing).
    pub wall_ms: f64,
    /// Frames of the final clip.
    pub frames: usize,
    /// Frames from the grasp frame to just before the release frame that have an object pose.
    pub carry_frames: usize,
    /// The object's last tracked position to its target (0 by construction of the track).
    pub dist_rendered_m: f64,
    /// The generated wrist at the release frame to the planned placement wrist anchor, and at the
    /// grasp frame to the pick-up anchor.
    pub release_wrist_error_m: f64,
    /// The generated wrist at the grasp frame to the pick-up wrist anchor (m); 0 without either.
    pub grasp_wrist_error_m: f64,
    /// The foot skating ratio of the frames as the model generated them (before root correction).
    pub foot_skating_ratio_generated: f64,
    /// Summed depth of object surface samples inside the scene, per frame: mean and max.
    pub object_scene_penetration_mean: f64,
    /// Largest per-frame summed depth of object surface samples inside the scene (m).
    pub object_scene_penetration_max: f64,
    /// The waypoint error of the final (root-corrected) frames.
    pub waypoint_error_corrected_m: f64,
    /// The motion measures of the network's frames and of the played ones (no realism per case:
    /// `hosig eval` pools it over every case).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<super::StreamQuality>,
}

/// What [`measure`] looks at.
pub struct MeasureInput<'a> {
    /// The final frames (world).
    pub clip: &'a MotionClip,
    /// The frames as the model generated them (before root correction), for the waypoint error.
    pub generated: &'a MotionClip,
    /// The planned pelvis anchors of the generated frames.
    pub pelvis_anchors: &'a [PelvisAnchor],
    /// The handled object's pose per frame of `clip`, its rule and its shape.
    pub object_poses: &'a [(Vec3, Quat)],
    /// How the handled object moves: holding hand, grasp and release frames, start, target, hold offset.
    pub rule: &'a ObjectTrackRule,
    /// The handled object's shape.
    pub object: &'a GraspObject,
    /// The pick-up and placement wrist anchors (world), when known.
    pub grasp_wrist: Option<Vec3>,
    /// The placement wrist anchor (world); `None` leaves `release_wrist_error_m` at 0.
    pub release_wrist: Option<Vec3>,
    /// The scene without the handled object.
    pub scene: &'a SceneSdf,
    /// Floor height (world y, m): penetration skips vertices below floor + [`PENETRATION_MIN_HEIGHT`], and
    /// foot skating measures foot height from it.
    pub floor: f32,
}

fn skating_of(clip: &MotionClip, skeleton: &Skeleton, floor: f32) -> f64 {
    let joints: Vec<Vec3> =
        (0..clip.frame_count()).flat_map(|f| skeleton.forward_kinematics(&clip.pose(f)).positions).collect();
    foot_skating_ratio(&joints, clip.fps, floor) as f64
}

fn round(v: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (v * s).round() / s
}

/// Computes the metrics of one task (see the [module docs](self)); `wall_ms` is left at 0 for the
/// caller, which knows what it timed.
pub fn measure(input: &MeasureInput, mesh: &HumanoidMesh, skeleton: &Skeleton) -> TaskMetrics {
    let clip = input.clip;
    let n = clip.frame_count();
    let rule = input.rule;
    let probe = ObjectProbe::new(input.object);
    let hand_vertices = hand_vertex_indices(mesh, rule.hand);
    let step = (input.object.surface_points.len() / OBJECT_SAMPLES).max(1);
    let object_points: Vec<Vec3> = input.object.surface_points.iter().step_by(step).copied().collect();

    let mut scene_sums = Vec::with_capacity(n);
    let mut object_sums = Vec::new();
    let mut object_scene_sums = Vec::with_capacity(n);
    let (mut carry, mut contacts) = (0usize, 0usize);
    let mut joints = Vec::with_capacity(n * crate::skeleton::JOINT_COUNT);
    let mut held_at_release = None;
    let mut wrist_at_release = None;
    let mut wrist_at_grasp = None;
    let mut hand = Vec::with_capacity(hand_vertices.len());
    for f in 0..n {
        let world = skeleton.forward_kinematics(&clip.pose(f));
        let vertices = posed_vertices(mesh, skeleton, &world);
        scene_sums.push(scene_penetration_sum(&vertices, input.scene, input.floor));
        if let Some(&(position, rotation)) = input.object_poses.get(f) {
            let sum: f32 = object_points.iter().map(|p| input.scene.penetration_depth(position + rotation * *p)).sum();
            object_scene_sums.push(sum);
            if f >= rule.grasp_frame && f < rule.release_frame {
                carry += 1;
                hand.clear();
                hand.extend(hand_vertices.iter().map(|&v| vertices[v]));
                if probe.min_distance(position, rotation, &hand) <= CONTACT_DISTANCE {
                    contacts += 1;
                }
                object_sums.push(probe.penetration_sum(position, rotation, &vertices));
            }
        }
        if f == rule.grasp_frame {
            wrist_at_grasp = Some(world.positions[rule.hand.wrist()]);
        }
        if f == rule.release_frame {
            let w = rule.hand.wrist();
            let (wp, wr) = (world.positions[w], world.rotations[w]);
            held_at_release = Some(wp + wr * rule.offset_position);
            wrist_at_release = Some(wp);
        }
        joints.extend_from_slice(&world.positions);
    }
    let target = rule.target.position;
    // A task cut short before the release never put the object down: its distance is where the
    // object still rests.
    let held = held_at_release.unwrap_or(rule.start.position);
    let dist = held.distance(target) as f64;
    let rendered = input.object_poses.last().map_or(rule.start.position, |p| p.0).distance(target) as f64;
    let scene = PenetrationStats::from_sums(&scene_sums);
    let object = PenetrationStats::from_sums(&object_sums);
    let object_scene = PenetrationStats::from_sums(&object_scene_sums);
    TaskMetrics {
        dist_m: round(dist, 4),
        time_s: round(n as f64 / clip.fps.max(1.0) as f64, 3),
        success: held_at_release.is_some() && dist < SUCCESS_DISTANCE as f64,
        scene_penetration_rate: round(scene.rate, 4),
        scene_penetration_mean: round(scene.mean, 5),
        scene_penetration_max: round(scene.max, 5),
        contact_rate: round(if carry == 0 { 0.0 } else { contacts as f64 / carry as f64 }, 4),
        object_penetration_mean: round(object.mean, 5),
        object_penetration_max: round(object.max, 5),
        foot_skating_ratio: round(foot_skating_ratio(&joints, clip.fps, input.floor) as f64, 4),
        waypoint_error_m: round(pelvis_anchor_error(input.generated, input.pelvis_anchors) as f64, 4),
        wall_ms: 0.0,
        frames: n,
        carry_frames: carry,
        dist_rendered_m: round(rendered, 4),
        release_wrist_error_m: match (wrist_at_release, input.release_wrist) {
            (Some(a), Some(b)) => round(a.distance(b) as f64, 4),
            _ => 0.0,
        },
        grasp_wrist_error_m: match (wrist_at_grasp, input.grasp_wrist) {
            (Some(a), Some(b)) => round(a.distance(b) as f64, 4),
            _ => 0.0,
        },
        foot_skating_ratio_generated: round(skating_of(input.generated, skeleton, input.floor), 4),
        object_scene_penetration_mean: round(object_scene.mean, 5),
        object_scene_penetration_max: round(object_scene.max, 5),
        waypoint_error_corrected_m: round(pelvis_anchor_error(clip, input.pelvis_anchors) as f64, 4),
        quality: None,
    }
}

#[cfg(test)]
mod tests {
    use bevy::math::Affine3A;

    use super::*;
    use crate::grasp::ObjectPose;
    use crate::humanoid::build_humanoid_mesh;
    use crate::motion::ActionLabel;
    use crate::scene::shapes::cuboid;
    use crate::scene::{ObjectId, TriangleScene};
    use crate::skeleton::{Pose, standing_pose};

    /// A floor and one 10 cm thick wall across x = 0 (from z = -2 to 2, 2 m high).
    fn wall_scene() -> TriangleScene {
        let mut s = TriangleScene::new();
        for (name, min, max) in [
            ("structure:floor:0", Vec3::new(-3.0, -0.05, -3.0), Vec3::new(3.0, 0.0, 3.0)),
            ("structure:wall:0", Vec3::new(-0.05, 0.0, -2.0), Vec3::new(0.05, 2.0, 2.0)),
        ] {
            let m = cuboid(min, max);
            s.add_object(name, &m.positions, &m.triangles, Affine3A::IDENTITY).unwrap();
        }
        s
    }

    fn standing_at(x: f32, z: f32) -> Pose {
        let sk = Skeleton::canonical();
        let mut p = standing_pose(&sk);
        p.root_translation = Vec3::new(x, sk.rest_pelvis_height(), z);
        p
    }

    fn frame_sum(pose: &Pose, sdf: &SceneSdf) -> f32 {
        let sk = Skeleton::canonical();
        let mesh = build_humanoid_mesh(&sk);
        let v = posed_vertices(&mesh, &sk, &sk.forward_kinematics(pose));
        scene_penetration_sum(&v, sdf, 0.0)
    }

    #[test]
    fn a_body_through_a_wall_penetrates_and_one_in_free_space_does_not() {
        let sdf = SceneSdf::new(&wall_scene()).unwrap();
        // Standing on the floor 1.5 m from the wall: the feet touch the floor but are below 0.2 m.
        assert_eq!(frame_sum(&standing_at(1.5, 0.0), &sdf), 0.0);
        // Standing across the wall's plane: the torso is cut by it.
        let through = frame_sum(&standing_at(0.0, 0.0), &sdf);
        assert!(through > 0.05, "summed depth {through}");
        let stats = PenetrationStats::from_sums(&[0.0, through, 0.0005, 0.0]);
        assert_eq!(stats.rate, 0.25, "a frame counts from 1 mm");
        assert!((stats.max - through as f64).abs() < 1e-6);
    }

    #[test]
    fn the_hand_of_the_mesh_is_found_and_touches_an_object_at_the_wrist() {
        let sk = Skeleton::canonical();
        let mesh = build_humanoid_mesh(&sk);
        let right = hand_vertex_indices(&mesh, Hand::Right);
        let left = hand_vertex_indices(&mesh, Hand::Left);
        assert!(right.len() > 50 && left.len() == right.len(), "{} / {}", right.len(), left.len());
        let pose = standing_at(0.0, 0.0);
        let world = sk.forward_kinematics(&pose);
        let vertices: Vec<Vec3> = posed_vertices(&mesh, &sk, &world);
        let hand: Vec<Vec3> = right.iter().map(|&v| vertices[v]).collect();
        let cup = GraspObject::new("cup").unwrap();
        let probe = ObjectProbe::new(&cup);
        // The cup centred on the right wrist overlaps the hand; 1 m away it does not.
        let wrist = world.positions[Hand::Right.wrist()];
        let at = wrist - cup.local_center();
        assert!(probe.min_distance(at, Quat::IDENTITY, &hand) <= CONTACT_DISTANCE);
        assert!(probe.penetration_sum(at, Quat::IDENTITY, &vertices) > 0.0);
        let far = at + Vec3::X;
        assert!(probe.min_distance(far, Quat::IDENTITY, &hand) > CONTACT_DISTANCE);
        assert_eq!(probe.penetration_sum(far, Quat::IDENTITY, &vertices), 0.0);
    }

    /// A still character holding nothing for 20 frames, the "object" resting 1 m in front of it.
    fn still_task(x: f32) -> (MotionClip, ObjectTrackRule, Vec<(Vec3, Quat)>) {
        let poses: Vec<Pose> = (0..20).map(|_| standing_at(x, 0.0)).collect();
        let clip = MotionClip::from_poses("still", &poses, ActionLabel::Idle);
        let start = ObjectPose::new(Vec3::new(x, 0.75, 1.0), 0.0);
        let rule = ObjectTrackRule {
            id: ObjectId(0),
            kind: "cup".into(),
            size: Vec3::splat(0.1),
            start,
            target: ObjectPose::new(Vec3::new(x + 0.2, 0.75, 1.0), 0.0),
            hand: Hand::Right,
            grasp_frame: 5,
            release_frame: 15,
            blend_frames: 2,
            offset_position: Vec3::new(0.0, 0.0, 0.05),
            offset_rotation: Quat::IDENTITY,
        };
        let objects = vec![(start.position, Quat::IDENTITY); 20];
        (clip, rule, objects)
    }

    #[test]
    fn a_still_task_in_free_space_has_no_penetration_no_contact_and_misses_its_target() {
        let scene = wall_scene();
        // The scene without the wall piece 0 (the floor) is irrelevant here: measure against all.
        let sdf = SceneSdf::for_objects(&scene, &scene.object_ids().collect::<Vec<_>>()).unwrap();
        let sk = Skeleton::canonical();
        let mesh = build_humanoid_mesh(&sk);
        let cup = GraspObject::new("cup").unwrap();
        let (clip, rule, objects) = still_task(1.5);
        let input = MeasureInput {
            clip: &clip,
            generated: &clip,
            pelvis_anchors: &[PelvisAnchor { frame: 10, position: Vec3::new(1.5, 0.9, 0.3) }],
            object_poses: &objects,
            rule: &rule,
            object: &cup,
            grasp_wrist: None,
            release_wrist: None,
            scene: &sdf,
            floor: 0.0,
        };
        let m = measure(&input, &mesh, &sk);
        assert_eq!(m.frames, 20);
        assert_eq!(m.carry_frames, 10);
        assert_eq!(m.scene_penetration_rate, 0.0);
        assert_eq!(m.scene_penetration_max, 0.0);
        assert_eq!(m.contact_rate, 0.0, "the hand never reaches the object 1 m away");
        assert_eq!(m.foot_skating_ratio, 0.0);
        assert!((m.waypoint_error_m - 0.3).abs() < 1e-3, "{}", m.waypoint_error_m);
        // The wrist at the release frame holds the object nowhere near its target.
        assert!(m.dist_m > SUCCESS_DISTANCE as f64 && !m.success);
        assert!((m.time_s - 20.0 / 30.0).abs() < 1e-3);

        // The same standing inside the wall penetrates in every frame.
        let (clip, rule, objects) = still_task(0.0);
        let input = MeasureInput { clip: &clip, generated: &clip, object_poses: &objects, rule: &rule, ..input };
        let m = measure(&input, &mesh, &sk);
        assert_eq!(m.scene_penetration_rate, 1.0);
        assert!(m.scene_penetration_mean > 0.05);
    }
}
