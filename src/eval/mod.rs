//! The whole pipeline on one task, and the paper's evaluation over a benchmark of tasks, without an
//! engine: what `hosig generate` and `hosig eval` run.
//!
//! [`run_case`] takes a scene ([`NavScene`]), an object (found in the scene at its start position,
//! or added there), its target and the character's start, and runs the task pipeline to the end
//! ([`TaskPlanner`] then [`TaskRunner`]: grasp anchors for pick-up and placement, the route, the
//! autoregressive SCoMoGen with control and guidance, the object attached to the hand), optionally
//! followed by sitting down on a chair. [`measure_case`] computes the paper's metrics of the result
//! ([`metrics`]); [`cases`] samples the benchmark's tasks on evaluation-seed scenes and averages
//! the reports.

pub mod cases;
pub mod metrics;
pub mod motion_quality;
pub mod realism;

use std::sync::Arc;
use std::time::Instant;

use bevy::math::{Affine3A, Quat, Vec2, Vec3};

use crate::diffusion::autoregress::start_pose_facing;
use crate::diffusion::plan::{HandAnchor, PelvisAnchor};
use crate::diffusion::sampler::ScoMoGen;
use crate::grasp::{GraspObject, ObjectPose};
use crate::humanoid::HumanoidMesh;
use crate::motion::MotionClip;
use crate::motion::ObjectTrack;
use crate::nav::NavScene;
use crate::scene::objects::{OBJECT_KINDS, object_mesh};
use crate::scene::sdf::SceneSdf;
use crate::scene::{ObjectId, TriangleScene};
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{Pose, Skeleton};
use crate::task::{ChairRef, ObjectRef, Task, TaskFailure, TaskPlan, TaskPlanner, TaskRunner};

pub use metrics::{MeasureInput, TaskMetrics, measure};
pub use motion_quality::{MotionQuality, QualityAccumulator, StreamQuality};

/// Why a case could not be run. Every failure is one of these; none is a panic.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// The object kind is not one of the six known kinds (or has no mesh or grasp shape).
    #[error("unknown object `{0}` (known: bottle, cup, mouse, book, bowl, can)")]
    UnknownObject(String),
    /// An added object would stand more than 1 cm deep inside the scene at its start pose.
    #[error("the object's start lies inside furniture: {0}")]
    StartInsideFurniture(String),
    /// The scene could not be generated, built, queried or changed (apartment, SDF, navigation, object edits),
    /// or an output folder or file could not be read or written.
    #[error("scene: {0}")]
    Scene(String),
    /// The case or run cannot be carried out as given (non-finite positions, a plan without an object, a worker
    /// that panicked).
    #[error("invalid case: {0}")]
    Invalid(String),
    /// The task pipeline failed (planning, route, grasp or generation).
    #[error(transparent)]
    Task(#[from] TaskFailure),
}

impl EvalError {
    /// A short stable name of the failure (for the report's failure counts).
    pub fn kind(&self) -> &'static str {
        match self {
            EvalError::UnknownObject(_) => "unknown_object",
            EvalError::StartInsideFurniture(_) => "start_inside_furniture",
            EvalError::Scene(_) => "scene",
            EvalError::Invalid(_) => "invalid",
            EvalError::Task(t) => match t {
                TaskFailure::Unreachable(_) => "unreachable",
                TaskFailure::TargetInsideFurniture(_) => "target_inside_furniture",
                TaskFailure::NoGrasp(_) => "no_grasp",
                TaskFailure::ObjectMissing(_) => "object_missing",
                TaskFailure::ChairMissing(_) => "chair_missing",
                TaskFailure::NonFinite(_) => "non_finite",
                TaskFailure::ModelError(_) => "model_error",
                _ => "task",
            },
        }
    }
}

/// One task: move `object` from `from` to `to`, the character starting at `start`.
#[derive(Clone, Debug, PartialEq)]
pub struct CaseSpec {
    /// Object kind (bottle, cup, mouse, book, bowl, can).
    pub object: String,
    /// The object's base centre now. A movable object of that kind within [`FIND_RADIUS`] of it is
    /// the one moved; otherwise one is added there.
    pub from: Vec3,
    /// Its yaw (radians) when it is added (a found object keeps its own).
    pub from_yaw: f32,
    /// The target base centre; the yaw is the start yaw plus `turn` (radians).
    pub to: Vec3,
    /// Target yaw minus the object's start yaw (radians).
    pub turn: f32,
    /// The character's floor position (x, z); it starts facing the object.
    pub start: Vec2,
    /// Sit on this chair of the scene's metadata after putting the object down.
    pub sit: Option<String>,
}

/// How far from `CaseSpec::from` a scene object may stand to be taken as the one meant (m).
pub const FIND_RADIUS: f32 = 0.15;

/// A finished case.
pub struct CaseRun {
    /// The final frames (with sitting, when asked).
    pub clip: MotionClip,
    /// The network's frames of every task of the case (before the clean-up), frame for frame with `clip`.
    pub network: MotionClip,
    /// Every pelvis and hand anchor of the case, in `clip`'s frames.
    pub pelvis_anchors: Vec<PelvisAnchor>,
    /// Every hand anchor (grasp and release wrist placements) of the case, in `clip`'s frames.
    pub hand_anchors: Vec<HandAnchor>,
    /// The handled object over every frame of `clip`.
    pub track: ObjectTrack,
    /// The handled object's position and rotation at every frame of `clip` (what `track` holds).
    pub object_poses: Vec<(Vec3, Quat)>,
    /// The relocation's plan (route, grasps, anchors, object rule).
    pub plan: TaskPlan,
    /// The sitting task's plan, when asked.
    pub sit_plan: Option<TaskPlan>,
    /// The handled object's id in the scene.
    pub object_id: ObjectId,
    /// Whether the object was added at `CaseSpec::from` because none of its kind was found there.
    pub object_added: bool,
    /// Planning and generation time (ms), and the planning part of it.
    pub wall_ms: f64,
    /// The planning part of `wall_ms` (ms), the relocation's plus the sitting task's.
    pub plan_ms: f64,
    /// Generated motion segments (diffusion windows) over every task of the case.
    pub segments: usize,
}

fn merged_mesh(kind: &str) -> Option<(Vec<Vec3>, Vec<[u32; 3]>)> {
    let (parts, _) = object_mesh(kind)?;
    let (mut positions, mut triangles) = (Vec::new(), Vec::new());
    for (_, m) in &parts {
        let base = positions.len() as u32;
        positions.extend_from_slice(&m.positions);
        triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
    }
    Some((positions, triangles))
}

/// The movable object of `kind` nearest to `at`, when within [`FIND_RADIUS`].
pub fn find_object(scene: &TriangleScene, kind: &str, at: Vec3) -> Option<ObjectId> {
    scene
        .object_ids()
        .filter_map(|id| {
            let o = scene.object(id).ok()?;
            (o.alive && o.movable && o.label == kind).then(|| (id, Vec3::from(o.transform.translation).distance(at)))
        })
        .filter(|(_, d)| *d < FIND_RADIUS)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(id, _)| id)
}

/// The deepest point of `object` at `pose` inside `sdf` (positive depth, m; 0 when clear).
pub fn deepest_inside(object: &GraspObject, pose: &ObjectPose, sdf: &SceneSdf) -> f32 {
    let step = (object.surface_points.len() / 400).max(1);
    object
        .surface_points
        .iter()
        .step_by(step)
        .map(|p| sdf.signed_distance(pose.to_world(*p)))
        .fold(sdf.signed_distance(pose.to_world(object.local_center())), f32::min)
        .min(0.0)
        .abs()
}

/// Objects of `scene` other than `id` (alive).
pub fn other_objects(scene: &TriangleScene, id: Option<ObjectId>) -> Vec<ObjectId> {
    scene.object_ids().filter(|i| Some(*i) != id && scene.object(*i).is_ok_and(|o| o.alive)).collect()
}

/// Finds or adds the case's object; returns its id and whether it was added.
fn place_object(nav: &mut NavScene, spec: &CaseSpec, shape: &GraspObject) -> Result<(ObjectId, bool), EvalError> {
    if let Some(id) = find_object(nav.scene(), &spec.object, spec.from) {
        return Ok((id, false));
    }
    let pose = ObjectPose::new(spec.from, spec.from_yaw);
    let env = SceneSdf::for_objects(nav.scene(), &other_objects(nav.scene(), None))
        .map_err(|e| EvalError::Scene(e.to_string()))?;
    let depth = deepest_inside(shape, &pose, &env);
    if depth > 0.01 {
        return Err(EvalError::StartInsideFurniture(format!(
            "the {} at ({:.2}, {:.2}, {:.2}) would be {depth:.3} m inside the scene",
            spec.object, spec.from.x, spec.from.y, spec.from.z
        )));
    }
    let (positions, triangles) =
        merged_mesh(&spec.object).ok_or_else(|| EvalError::UnknownObject(spec.object.clone()))?;
    let (id, _) = nav
        .add_object(&format!("object:{}:task", spec.object), &positions, &triangles, pose.transform())
        .map_err(|e| EvalError::Scene(e.to_string()))?;
    Ok((id, true))
}

/// The character standing at `at` (floor position) on the floor at `floor`, facing `towards`.
pub fn standing_start(at: Vec2, towards: Vec2, floor: f32) -> Pose {
    let sk = Skeleton::canonical();
    let towards = if towards.distance(at) < 1e-3 { at + Vec2::Y } else { towards };
    let mut pose = start_pose_facing(&[at, towards], &sk);
    pose.root_translation.y += floor;
    pose
}

fn run_task(
    runner: &mut TaskRunner,
    planner: &TaskPlanner,
    nav: &NavScene,
    model: &Arc<ScoMoGen>,
) -> Result<TaskPlan, EvalError> {
    runner.plan(planner, nav, model.clone())?;
    runner.run_to_end()?;
    runner.plan_ref().cloned().ok_or_else(|| EvalError::Invalid("the runner lost its plan".into()))
}

/// Runs one case to the end. `nav` is changed: the object is added when it was not found, and it
/// is moved onto its target when the character sits down afterwards.
/// `cleanup` off plays the network's frames as they are (`hosig eval --no-cleanup`).
pub fn run_case(
    nav: &mut NavScene,
    planner: &TaskPlanner,
    model: &Arc<ScoMoGen>,
    spec: &CaseSpec,
    cleanup: bool,
) -> Result<CaseRun, EvalError> {
    if !OBJECT_KINDS.contains(&spec.object.as_str()) {
        return Err(EvalError::UnknownObject(spec.object.clone()));
    }
    if !(spec.from.is_finite() && spec.to.is_finite() && spec.start.is_finite() && spec.turn.is_finite()) {
        return Err(EvalError::Invalid("positions must be finite".into()));
    }
    let shape = GraspObject::new(&spec.object).map_err(|_| EvalError::UnknownObject(spec.object.clone()))?;
    let (id, added) = place_object(nav, spec, &shape)?;
    let from_yaw = {
        let o = nav.scene().object(id).map_err(|e| EvalError::Scene(e.to_string()))?;
        let (_, rotation, _) = o.transform.to_scale_rotation_translation();
        heading_of(rotation)
    };
    let from = Vec3::from(nav.scene().object(id).map_err(|e| EvalError::Scene(e.to_string()))?.transform.translation);
    let target = ObjectPose::new(spec.to, from_yaw + spec.turn);
    let floor = nav.map().floor();
    let start = standing_start(spec.start, Vec2::new(from.x, from.z), floor);

    let started = Instant::now();
    let mut runner = TaskRunner::new(Task::Relocate { object: ObjectRef::Id(id), target }, start).with_cleanup(cleanup);
    let plan = run_task(&mut runner, planner, nav, model)?;
    let mut poses = runner.frames().to_vec();
    let mut network = runner.generated_frames()[..poses.len()].to_vec();
    let mut pelvis_anchors = plan.motion.pelvis.clone();
    let mut hand_anchors = plan.motion.hands.clone();
    let mut object_poses = runner.object_poses().to_vec();
    let mut labels = runner.clip().labels;
    let mut segments = runner.timings().len();
    let mut plan_ms = plan.planning_ms;

    let mut sit_plan = None;
    if let Some(chair) = &spec.sit {
        // The object now stands on its target: the sitting route must see it there.
        nav.move_object(id, Affine3A::from_rotation_translation(Quat::from_rotation_y(target.yaw), target.position))
            .map_err(|e| EvalError::Scene(e.to_string()))?;
        let last = poses.last().cloned().ok_or_else(|| EvalError::Invalid("the relocation made no frames".into()))?;
        let mut sit = TaskRunner::new(Task::SitOn { chair: ChairRef::Id(chair.clone()) }, last).with_cleanup(cleanup);
        let p = run_task(&mut sit, planner, nav, model)?;
        // Frame k of the sitting task is frame `offset + k` of the case.
        let offset = poses.len() - 1;
        network.extend(sit.generated_frames().iter().take(sit.frames().len()).skip(1).cloned());
        pelvis_anchors.extend(p.motion.pelvis.iter().map(|a| PelvisAnchor { frame: a.frame + offset, ..*a }));
        hand_anchors.extend(p.motion.hands.iter().map(|a| HandAnchor { frame: a.frame + offset, ..*a }));
        // The sitting task starts from the last frame: leave its first out so no frame repeats.
        let rest = object_poses.last().copied().unwrap_or((target.position, Quat::from_rotation_y(target.yaw)));
        for (k, pose) in sit.frames().iter().enumerate().skip(1) {
            poses.push(pose.clone());
            object_poses.push(rest);
            labels.push(sit.clip().labels.get(k).copied().unwrap_or(crate::motion::ActionLabel::Sit));
        }
        segments += sit.timings().len();
        plan_ms += p.planning_ms;
        sit_plan = Some(p);
    }
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    let mut clip = MotionClip::from_poses("task", &poses, crate::motion::ActionLabel::Idle);
    if labels.len() == clip.frame_count() {
        clip.labels = labels;
    }
    let rule = plan.object.as_ref().ok_or_else(|| EvalError::Invalid("the plan moves no object".into()))?;
    let track = ObjectTrack {
        kind: rule.kind.clone(),
        size: rule.size,
        positions: object_poses.iter().map(|o| o.0).collect(),
        rotations: object_poses.iter().map(|o| o.1).collect(),
    };
    let network = MotionClip::from_poses("network", &network, crate::motion::ActionLabel::Idle);
    Ok(CaseRun {
        clip,
        network,
        pelvis_anchors,
        hand_anchors,
        track,
        object_poses,
        plan,
        sit_plan,
        object_id: id,
        object_added: added,
        wall_ms,
        plan_ms,
        segments,
    })
}

/// The paper's metrics of a finished case (the scene without the handled object).
pub fn measure_case(nav: &NavScene, run: &CaseRun, mesh: &HumanoidMesh) -> Result<TaskMetrics, EvalError> {
    let scene = nav.scene();
    let env = SceneSdf::for_objects(scene, &other_objects(scene, Some(run.object_id)))
        .map_err(|e| EvalError::Scene(e.to_string()))?;
    let rule = run.plan.object.as_ref().ok_or_else(|| EvalError::Invalid("the plan moves no object".into()))?;
    let object = GraspObject::new(&rule.kind).map_err(|_| EvalError::UnknownObject(rule.kind.clone()))?;
    let grasp_wrist = run.plan.pick.as_ref().map(|p| Vec3::from_array(p.anchors.wrist));
    let release_wrist = run.plan.place.as_ref().map(|q| Vec3::from_array(q.anchors.wrist));
    let input = MeasureInput {
        clip: &run.clip,
        generated: &run.network,
        pelvis_anchors: &run.plan.motion.pelvis,
        object_poses: &run.object_poses,
        rule,
        object: &object,
        grasp_wrist,
        release_wrist,
        scene: &env,
        floor: nav.map().floor(),
    };
    let mut m = measure(&input, mesh, &Skeleton::canonical());
    m.wall_ms = (run.wall_ms * 10.0).round() / 10.0;
    let mut blocks = [QualityAccumulator::default(), QualityAccumulator::default()];
    run.add_quality(nav.map().floor(), &mut blocks);
    let [network, played] = blocks.map(|b| b.finish(None));
    m.quality = Some(StreamQuality { network, played });
    Ok(m)
}

impl CaseRun {
    /// Adds the case's network frames to `blocks[0]` and its played frames to `blocks[1]`.
    pub fn add_quality(&self, floor_y: f32, blocks: &mut [QualityAccumulator; 2]) {
        let network: Vec<Pose> = (0..self.network.frame_count()).map(|f| self.network.pose(f)).collect();
        let played: Vec<Pose> = (0..self.clip.frame_count()).map(|f| self.clip.pose(f)).collect();
        motion_quality::add_pair(
            blocks,
            &motion_quality::StreamPair {
                network: &network,
                played: &played,
                fps: self.clip.fps,
                floor_y,
                labels: &self.clip.labels,
                pelvis_anchors: &self.pelvis_anchors,
                hand_anchors: &self.hand_anchors,
            },
        );
    }
}
