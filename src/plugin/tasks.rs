//! Task commands for game code, run in the background: planning and sampling on the async compute
//! pool, playback interpolated to the frame time, the object following its track, root motion
//! moving the character. Every way a task can end (done, failed, cancelled, replaced, its object or
//! character despawned) reports one message and drops its background work.
//!
//! Route closures: when the obstacle map changes ([`SceneNav::revision`]: an object moved, added or
//! removed, the scene rebuilt) while a character walks (approaching or carrying), the route still
//! ahead is checked on the async pool ([`crate::task::first_blocked`]). When it is blocked the task
//! is re-planned from the pose a few frames ahead of playback ([`HosigSettings::replan_lead_frames`];
//! playback goes on up to there, and waits there if the new plan is not ready yet): a relocation
//! with the object in the hand goes on carrying it to the same place grasp. When no route exists
//! any more the task fails with [`TaskFailure::Unreachable`].
//!
//! Where the object rests when a task ends early: at its target once it has been put down, and
//! otherwise back where the task took it from (also when it was in the hand). That place is always
//! valid (the object stood there, and the scene kept it there while it was carried), unlike a drop
//! under the hand, which may be over a gap or inside the furniture the route was closed by.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use bevy::ecs::schedule::{InternedScheduleLabel, ScheduleLabel};
use bevy::prelude::*;
use bevy::tasks::futures::check_ready;
use bevy::tasks::{AsyncComputeTaskPool, Task as BgTask};

use super::assets::{HosigModels, ModelLoads, poll_model_loads, register_model_assets, start_model_loads};
use super::priority::{BackgroundPriority, lower_current_thread};
use super::scene::{
    Carried, HosigObject, SceneBuild, SceneEdits, SceneNav, mark_changed_scenes, poll_scene_builds, start_scene_builds,
    sync_objects,
};
use super::{BoundRig, CurrentPose, HosigPosePlugin, HosigRig};
use crate::diffusion::sampler::GuidanceConfig;
use crate::grasp::ObjectPose;
use crate::motion::FPS;
use crate::rig::Retargeter;
use crate::scene::ObjectId;
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{PELVIS, Pose, Skeleton, standing_pose};
use crate::task::{
    ChairRef, FrameSpan, ObjectRef, ObjectTrackRule, RouteSample, Task, TaskFailure, TaskPhase, TaskPlan, TaskPlanner,
    TaskPlannerConfig, TaskRunner, first_blocked, route_samples,
};

/// The task pipeline's system sets, chained in this order in [`HosigPlugin::schedule`].
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HosigSystems {
    /// Models, scene geometry and maps, objects, despawned characters.
    Perceive,
    /// Starting, cancelling and planning tasks.
    Plan,
    /// Advancing the motion sampler.
    Sample,
    /// Playback into [`CurrentPose`], object transforms, root motion, completion.
    Apply,
}

/// The whole pipeline: models, scenes, objects, characters and their tasks (adds [`HosigPosePlugin`]).
///
/// The models are assets: with an `AssetPlugin` (e.g. from `DefaultPlugins`) the SCoMoGen weights
/// at `motion_model` (an asset path, `models/scomogen.safetensors` under `assets/` by default) are
/// loaded with their `.json` and `.stats.json`, and the optional SGAP weights at `sgap_model` when
/// that file exists. `None` loads nothing (insert [`HosigModels`] yourself).
pub struct HosigPlugin {
    pub schedule: InternedScheduleLabel,
    /// Sampling time per character per frame, spent on the async compute pool (ms).
    pub sampling_budget_ms: f32,
    /// SCoMoGen weights, an asset path (`None`: insert [`HosigModels`] yourself).
    pub motion_model: Option<String>,
    /// SGAP weights, an asset path, used when the file exists (the grasp optimizer otherwise).
    pub sgap_model: Option<String>,
    pub guidance: GuidanceConfig,
    pub planner: TaskPlannerConfig,
    /// How far the async compute threads running the plugin's background work are lowered, so that
    /// where cores are few they give way to the main thread whenever it wakes for a frame instead
    /// of holding its core for milliseconds (Linux; [`BackgroundPriority::Idle`] by default).
    pub background_priority: BackgroundPriority,
}

impl Default for HosigPlugin {
    fn default() -> Self {
        Self {
            schedule: Update.intern(),
            sampling_budget_ms: 6.0,
            motion_model: Some("models/scomogen.safetensors".into()),
            sgap_model: Some("models/sgap.safetensors".into()),
            guidance: GuidanceConfig::default(),
            planner: TaskPlannerConfig::default(),
            background_priority: BackgroundPriority::default(),
        }
    }
}

/// Settings the systems read (from [`HosigPlugin`]).
#[derive(Resource, Clone)]
pub struct HosigSettings {
    pub sampling_budget: Duration,
    /// The planner's settings, guidance included.
    pub planner: TaskPlannerConfig,
    /// The model asset paths being (or to be) loaded.
    pub motion_model: Option<String>,
    pub sgap_model: Option<String>,
    /// A re-plan takes over this many frames after the frame playing when a closure is found, so
    /// playback goes on while the new plan is made.
    pub replan_lead_frames: usize,
    /// See [`HosigPlugin::background_priority`].
    pub background_priority: BackgroundPriority,
}

/// Counters of the pipeline, for benchmarks and the debug view.
///
/// A segment switch is playback moving onto frames that the sampler appended after playback had
/// started (a new segment, or a re-plan's first frames); it was *ready* when those frames were
/// there before playback reached the end of the previous ones.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct HosigStats {
    pub segment_switches: u64,
    pub segment_switches_ready: u64,
    /// Frames on which a character's playback waited for the sampler (or a re-plan).
    pub stalled_frames: u64,
    /// Route checks run after the obstacle map changed, and the re-plans they started.
    pub route_checks: u64,
    pub replans: u64,
    pub tasks_started: u64,
}

impl HosigStats {
    /// The fraction of segment switches that were ready (1 when there were none).
    pub fn ready_fraction(&self) -> f64 {
        if self.segment_switches == 0 { 1.0 } else { self.segment_switches_ready as f64 / self.segment_switches as f64 }
    }
}

impl Plugin for HosigPlugin {
    fn build(&self, app: &mut App) {
        let candle_threads = candle_core::utils::get_num_threads();
        if candle_threads > 1 {
            warn!(
                "bevy_hosig: candle runs each model call on {candle_threads} threads at normal priority beside the \
                 game's (slower per call, and the main thread waits for them); call \
                 `bevy_hosig::single_threaded_candle()` first thing in main, or set RAYON_NUM_THREADS=1"
            );
        }
        if !app.is_plugin_added::<HosigPosePlugin>() {
            app.add_plugins(HosigPosePlugin);
        }
        let mut planner = self.planner.clone();
        planner.guidance = self.guidance.clone();
        app.insert_resource(HosigSettings {
            sampling_budget: Duration::from_secs_f32(self.sampling_budget_ms.max(0.1) / 1e3),
            planner,
            motion_model: self.motion_model.clone(),
            sgap_model: self.sgap_model.clone(),
            replan_lead_frames: 10,
            background_priority: self.background_priority,
        })
        .init_resource::<HosigModels>()
        .init_resource::<ModelLoads>()
        .init_resource::<HosigStats>()
        .init_resource::<TaskRegistry>()
        .add_message::<TaskStarted>()
        .add_message::<TaskProgress>()
        .add_message::<TaskCompleted>()
        .add_message::<TaskFailed>()
        .add_observer(on_issue_task)
        .add_observer(on_cancel_task)
        .configure_sets(
            self.schedule,
            (HosigSystems::Perceive, HosigSystems::Plan, HosigSystems::Sample, HosigSystems::Apply).chain(),
        );
        if self.schedule == PostUpdate.intern() {
            // Poses must be written before the pose pipeline applies them.
            app.configure_sets(PostUpdate, HosigSystems::Apply.before(super::PoseSystems::Bind));
        }
        app.add_systems(
            self.schedule,
            (
                (
                    start_model_loads,
                    poll_model_loads,
                    poll_scene_builds,
                    start_scene_builds,
                    mark_changed_scenes,
                    sync_objects,
                    detect_despawned,
                )
                    .chain()
                    .in_set(HosigSystems::Perceive),
                (cancel_requested, start_tasks, poll_planning, check_routes, poll_replans)
                    .chain()
                    .in_set(HosigSystems::Plan),
                step_sampling.in_set(HosigSystems::Sample),
                play_tasks.in_set(HosigSystems::Apply),
            ),
        );
    }

    fn finish(&self, app: &mut App) {
        // After every plugin's build, so an AssetPlugin added after this one is found too.
        register_model_assets(app);
    }
}

/// A character that takes tasks. Its `Transform` is moved by root motion (world space, no parent).
#[derive(Component, Clone, Debug, Default)]
#[require(HosigRig, CurrentPose, TaskQueue, Transform)]
pub struct HosigCharacter;

/// Identifies one issued task in the messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TaskId(pub u64);

static NEXT_TASK: AtomicU64 = AtomicU64::new(1);

impl TaskId {
    pub fn next() -> Self {
        Self(NEXT_TASK.fetch_add(1, Ordering::Relaxed))
    }
}

/// A task as game code gives it (objects are entities).
#[derive(Clone, Debug, PartialEq)]
pub enum HosigTask {
    GoTo(Vec2),
    Relocate { object: Entity, target: ObjectPose },
    SitOn(ChairRef),
    StandUp,
}

/// Tasks waiting for a character, run in order.
#[derive(Component, Clone, Debug, Default)]
pub struct TaskQueue {
    pub tasks: VecDeque<(TaskId, HosigTask)>,
}

impl TaskQueue {
    pub fn push(&mut self, task: HosigTask) -> TaskId {
        let id = TaskId::next();
        self.tasks.push_back((id, task));
        id
    }
}

/// Observer event: give a character a task (`replace`: cancel the current one and drop the queue).
#[derive(Event, Clone, Debug)]
pub struct IssueTask {
    pub character: Entity,
    pub task: HosigTask,
    pub replace: bool,
    /// Chosen by the caller to match the messages; `TaskId::next()`.
    pub id: TaskId,
}

impl IssueTask {
    pub fn new(character: Entity, task: HosigTask) -> Self {
        Self { character, task, replace: false, id: TaskId::next() }
    }

    pub fn replacing(mut self) -> Self {
        self.replace = true;
        self
    }
}

/// Observer event: cancel a character's current task (the queue goes on).
#[derive(Event, Clone, Copy, Debug)]
pub struct CancelTask {
    pub character: Entity,
}

#[derive(Message, Clone, Debug)]
pub struct TaskStarted {
    pub character: Entity,
    pub task: TaskId,
}

#[derive(Message, Clone, Debug)]
pub struct TaskProgress {
    pub character: Entity,
    pub task: TaskId,
    pub phase: TaskPhase,
}

#[derive(Message, Clone, Debug)]
pub struct TaskCompleted {
    pub character: Entity,
    pub task: TaskId,
    /// The planned final pelvis position (world).
    pub planned_pelvis: Vec3,
}

#[derive(Message, Clone, Debug)]
pub struct TaskFailed {
    pub character: Entity,
    pub task: TaskId,
    pub reason: TaskFailure,
}

#[derive(Component)]
struct CancelRequested;

/// A plan ready to run, made on the async compute pool: the runner, a copy of its plan (for debug
/// views and re-plans) and the samples of its route (for closure checks).
struct Planned {
    runner: Box<TaskRunner>,
    plan: Arc<TaskPlan>,
    route: Arc<[RouteSample]>,
}

type PlanTask = BgTask<Result<Planned, TaskFailure>>;

enum Slot {
    Planning(PlanTask),
    Ready(Box<TaskRunner>),
    Stepping(BgTask<(Box<TaskRunner>, Result<bool, TaskFailure>)>),
}

/// A re-plan in flight: its frames continue after frame `after` (global).
struct Replan {
    after: usize,
    revision: u64,
    task: PlanTask,
}

/// The task a character is running, for playback and debug views. Frame indices are the task's
/// (global): after a re-plan, the new plan's frame 0 is frame `plan_offset`.
#[derive(Component)]
pub struct ActiveTask {
    pub id: TaskId,
    pub task: HosigTask,
    pub phase: TaskPhase,
    pub object: Option<(Entity, ObjectId, ObjectPose)>,
    /// Ready frames (world poses) and the object's pose at each.
    pub frames: Vec<Pose>,
    pub object_poses: Vec<(Vec3, Quat)>,
    pub total_frames: usize,
    pub generation_done: bool,
    /// Seconds played.
    pub time_s: f32,
    /// Frames on which playback had to wait for the sampler.
    pub stalls: usize,
    pub planned_pelvis: Vec3,
    pub release_frame: Option<usize>,
    pub target: Option<ObjectPose>,
    /// The plan's phases over its frames.
    pub spans: Vec<FrameSpan>,
    /// The plan being played (route, waypoints, grasps; `None` while planning) and the task frame
    /// of its frame 0.
    pub plan: Option<Arc<TaskPlan>>,
    pub plan_offset: usize,
    /// Re-plans after route closures.
    pub replans: usize,
    slot: Option<Slot>,
    route: Arc<[RouteSample]>,
    /// The scene revision the route was last checked against.
    checked_revision: Option<u64>,
    check: Option<(u64, BgTask<Option<RouteSample>>)>,
    replan: Option<Replan>,
    /// Where the frames appended after playback started begin, and whether playback had to wait for them.
    boundaries: VecDeque<(usize, bool)>,
    waiting: bool,
}

/// A finished task's frames, runner and plan are freed on the async compute pool: thousands of
/// pose allocations and the scene distance field of a relocation would otherwise be freed inside
/// the frame that ends the task (measured: 4-6 ms spikes of main-thread CPU in the crowd benchmark).
impl Drop for ActiveTask {
    fn drop(&mut self) {
        let heavy = (
            std::mem::take(&mut self.frames),
            std::mem::take(&mut self.object_poses),
            self.slot.take(),
            self.plan.take(),
            self.replan.take(),
        );
        match AsyncComputeTaskPool::try_get() {
            Some(pool) => pool.spawn(async move { drop(heavy) }).detach(),
            None => drop(heavy),
        }
    }
}

impl ActiveTask {
    fn new(id: TaskId, task: HosigTask, object: Option<(Entity, ObjectId, ObjectPose)>, slot: Slot) -> Self {
        Self {
            id,
            task,
            phase: TaskPhase::Planning,
            object,
            frames: Vec::new(),
            object_poses: Vec::new(),
            total_frames: 0,
            generation_done: false,
            time_s: 0.0,
            stalls: 0,
            planned_pelvis: Vec3::ZERO,
            release_frame: None,
            target: None,
            spans: Vec::new(),
            plan: None,
            plan_offset: 0,
            replans: 0,
            slot: Some(slot),
            route: Arc::from(Vec::new()),
            checked_revision: None,
            check: None,
            replan: None,
            boundaries: VecDeque::new(),
            waiting: false,
        }
    }

    /// Whether a re-plan is being made (playback holds at its switch frame until it is ready).
    pub fn is_replanning(&self) -> bool {
        self.replan.is_some()
    }

    /// The frame being played.
    pub fn current_frame(&self) -> usize {
        playback_position(self.time_s, self.frames.len()).0
    }

    /// Takes over a plan whose frame 0 is task frame `offset`.
    fn adopt(&mut self, planned: Planned, offset: usize) {
        let plan = &planned.plan;
        self.total_frames = offset + plan.total_frames();
        self.planned_pelvis = plan.final_pelvis;
        self.release_frame = plan.object.as_ref().map(|o| offset + o.release_frame);
        self.target = plan.object.as_ref().map(|o| o.target);
        self.spans.retain(|s| s.start < offset);
        if let Some(last) = self.spans.last_mut() {
            last.end = last.end.min(offset);
        }
        self.spans.extend(plan.spans.iter().map(|s| FrameSpan { start: s.start + offset, end: s.end + offset, ..*s }));
        self.plan = Some(Arc::clone(&planned.plan));
        self.plan_offset = offset;
        self.route = planned.route;
        self.generation_done = false;
        self.slot = Some(Slot::Ready(planned.runner));
    }
}

/// The frame playing `time_s` into `frames` frames and the blend weight towards the next one.
/// Times within a thousandth of a frame of a frame's own time are that frame: playback clamped to
/// the last frame's time, `(n - 1) / FPS`, must play frame `n - 1` (in `f32` that time times `FPS`
/// can come out just below `n - 1`, and the task would never end).
fn playback_position(time_s: f32, frames: usize) -> (usize, f32) {
    let x = time_s * FPS;
    let x = if (x - x.round()).abs() < 1e-3 { x.round() } else { x };
    let i = (x.max(0.0).floor() as usize).min(frames.saturating_sub(1));
    (i, (x - i as f32).clamp(0.0, 1.0))
}

/// What each running task would need to clean up if its character vanished.
#[derive(Resource, Default)]
struct TaskRegistry {
    running: HashMap<Entity, (TaskId, Option<(Entity, ObjectPose)>)>,
}

fn on_issue_task(
    ev: On<IssueTask>,
    mut commands: Commands,
    mut queues: Query<&mut TaskQueue>,
    active: Query<(), With<ActiveTask>>,
) {
    let Ok(mut q) = queues.get_mut(ev.character) else {
        warn!("bevy_hosig: task for {} which is not a HosigCharacter", ev.character);
        return;
    };
    if ev.replace {
        q.tasks.clear();
        if active.contains(ev.character) {
            commands.entity(ev.character).insert(CancelRequested);
        }
    }
    q.tasks.push_back((ev.id, ev.task.clone()));
}

fn on_cancel_task(ev: On<CancelTask>, mut commands: Commands, active: Query<(), With<ActiveTask>>) {
    if active.contains(ev.character) {
        commands.entity(ev.character).insert(CancelRequested);
    }
}

fn pose_to_transform(world: &Pose, y: f32) -> (Transform, Pose) {
    let yaw = heading_of(world.local_rotations[PELVIS]);
    let t = Transform::from_translation(Vec3::new(world.root_translation.x, y, world.root_translation.z))
        .with_rotation(Quat::from_rotation_y(yaw));
    let inv = Quat::from_rotation_y(-yaw);
    let mut local = world.clone();
    local.root_translation = inv * (world.root_translation - t.translation);
    local.local_rotations[PELVIS] = (inv * world.local_rotations[PELVIS]).normalize();
    (t, local)
}

fn world_pose(t: &Transform, current: &CurrentPose) -> Pose {
    let mut pose = current.0.clone().unwrap_or_else(|| standing_pose(&Skeleton::canonical()));
    let yaw = heading_of(t.rotation);
    let q = Quat::from_rotation_y(yaw);
    pose.root_translation = t.translation + q * pose.root_translation;
    pose.local_rotations[PELVIS] = (q * pose.local_rotations[PELVIS]).normalize();
    pose
}

/// Ends a task: the object rests at a valid place, the message is sent, the background work dropped.
fn end_task(
    commands: &mut Commands,
    registry: &mut TaskRegistry,
    character: Entity,
    active: &ActiveTask,
    result: Result<(), TaskFailure>,
    objects: &mut Query<&mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    completed: &mut MessageWriter<TaskCompleted>,
    failed: &mut MessageWriter<TaskFailed>,
) {
    registry.running.remove(&character);
    if let Some((e, _, start)) = active.object {
        let played = (active.time_s * FPS) as usize;
        let rest = match (&result, active.release_frame, active.target) {
            (Ok(()), _, Some(t)) => t,
            (Err(_), Some(r), Some(t)) if played >= r && active.frames.len() > r => t,
            _ => start,
        };
        if let Ok(mut tr) = objects.get_mut(e) {
            tr.translation = rest.position;
            tr.rotation = Quat::from_rotation_y(rest.yaw);
            commands.entity(e).remove::<Carried>();
        }
    }
    commands.entity(character).remove::<(ActiveTask, CancelRequested)>();
    match result {
        Ok(()) => {
            completed.write(TaskCompleted { character, task: active.id, planned_pelvis: active.planned_pelvis });
        }
        Err(reason) => {
            failed.write(TaskFailed { character, task: active.id, reason });
        }
    }
}

fn detect_despawned(
    mut registry: ResMut<TaskRegistry>,
    characters: Query<(), With<ActiveTask>>,
    mut objects: Query<&mut Transform, With<HosigObject>>,
    mut failed: MessageWriter<TaskFailed>,
    mut commands: Commands,
) {
    let gone: Vec<Entity> = registry.running.keys().copied().filter(|e| !characters.contains(*e)).collect();
    for character in gone {
        let Some((task, object)) = registry.running.remove(&character) else { continue };
        if let Some((e, rest)) = object
            && let Ok(mut t) = objects.get_mut(e)
        {
            t.translation = rest.position;
            t.rotation = Quat::from_rotation_y(rest.yaw);
            commands.entity(e).remove::<Carried>();
        }
        failed.write(TaskFailed {
            character,
            task,
            reason: TaskFailure::CharacterMissing(format!("character {character} was despawned (or its task removed)")),
        });
    }
}

#[allow(clippy::too_many_arguments)]
fn cancel_requested(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
    cancelled: Query<(Entity, &ActiveTask), With<CancelRequested>>,
    mut objects: Query<&mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    mut completed: MessageWriter<TaskCompleted>,
    mut failed: MessageWriter<TaskFailed>,
) {
    for (e, active) in &cancelled {
        end_task(
            &mut commands,
            &mut registry,
            e,
            active,
            Err(TaskFailure::Cancelled),
            &mut objects,
            &mut completed,
            &mut failed,
        );
    }
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn start_tasks(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
    settings: Res<HosigSettings>,
    models: Res<HosigModels>,
    scenes: Query<(&SceneNav, &SceneEdits)>,
    building: Query<(), With<SceneBuild>>,
    mut characters: Query<
        (Entity, &mut TaskQueue, &Transform, &CurrentPose),
        (With<HosigCharacter>, Without<ActiveTask>),
    >,
    object_poses: Query<&Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    mut stats: ResMut<HosigStats>,
    mut started: MessageWriter<TaskStarted>,
    mut progress: MessageWriter<TaskProgress>,
    mut failed: MessageWriter<TaskFailed>,
) {
    for (character, mut queue, transform, current) in &mut characters {
        let Some((id, _)) = queue.tasks.front() else { continue };
        let id = *id;
        let model = match models.motion.ready() {
            Some(m) => m,
            None if models.motion.is_loading() => continue,
            None => {
                let (_, _) = queue.tasks.pop_front().expect("front exists");
                let reason = models.motion.problem().unwrap_or_default();
                failed.write(TaskFailed { character, task: id, reason: TaskFailure::ModelError(reason) });
                continue;
            }
        };
        let Some((scene, edits)) = scenes.iter().next() else {
            if building.is_empty() {
                queue.tasks.pop_front();
                let reason = TaskFailure::NoScene("no HosigScene has been built".into());
                failed.write(TaskFailed { character, task: id, reason });
            }
            continue;
        };
        // An object spawned a moment ago is still being added to the scene: the task waits for it.
        if let Some((_, HosigTask::Relocate { object, .. })) = queue.tasks.front()
            && object_poses.contains(*object)
            && edits.is_adding(scene, *object)
        {
            continue;
        }
        let (id, task) = queue.tasks.pop_front().expect("front exists");
        let mut object = None;
        let core = match &task {
            HosigTask::GoTo(p) => Ok(Task::GoTo { target: *p }),
            HosigTask::SitOn(c) => Ok(Task::SitOn { chair: c.clone() }),
            HosigTask::StandUp => Ok(Task::StandUp),
            HosigTask::Relocate { object: e, target } => match (scene.objects.get(e), object_poses.get(*e)) {
                (Some(oid), Ok(t)) => {
                    object = Some((*e, *oid, ObjectPose::new(t.translation, heading_of(t.rotation))));
                    Ok(Task::Relocate { object: ObjectRef::Id(*oid), target: *target })
                }
                _ => Err(TaskFailure::ObjectMissing(format!("entity {e} is not an object of the scene"))),
            },
        };
        started.write(TaskStarted { character, task: id });
        let core = match core {
            Ok(c) => c,
            Err(reason) => {
                failed.write(TaskFailed { character, task: id, reason });
                continue;
            }
        };
        let start = world_pose(transform, current);
        let nav = Arc::clone(&scene.nav);
        let planner = TaskPlanner { config: settings.planner.clone(), sgap: models.sgap.ready() };
        let nice = settings.background_priority;
        let bg = AsyncComputeTaskPool::get().spawn(async move {
            lower_current_thread(nice);
            let nav = nav.read().map_err(|_| TaskFailure::NoScene("the scene lock was poisoned".into()))?;
            let mut runner = TaskRunner::new(core, start);
            runner.plan(&planner, &nav, model)?;
            let plan = runner.plan_ref().cloned().ok_or_else(|| TaskFailure::ModelError("no plan".into()))?;
            let route = route_samples(&plan, nav.map(), 0).into();
            Ok(Planned { runner: Box::new(runner), plan: Arc::new(plan), route })
        });
        progress.write(TaskProgress { character, task: id, phase: TaskPhase::Planning });
        stats.tasks_started += 1;
        registry.running.insert(character, (id, object.map(|(e, _, p)| (e, p))));
        if let Some((e, _, p)) = object {
            let resting = Transform::from_translation(p.position).with_rotation(Quat::from_rotation_y(p.yaw));
            commands.entity(e).insert(Carried { resting });
        }
        let mut active = ActiveTask::new(id, task, object, Slot::Planning(bg));
        // The plan reads the scene as it is now; later changes are checked against its route.
        active.checked_revision = Some(scene.revision);
        commands.entity(character).insert(active);
    }
}

#[allow(clippy::too_many_arguments)]
fn poll_planning(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
    mut tasks: Query<(Entity, &mut ActiveTask)>,
    mut objects: Query<&mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    mut completed: MessageWriter<TaskCompleted>,
    mut failed: MessageWriter<TaskFailed>,
) {
    for (e, mut active) in &mut tasks {
        let Some(Slot::Planning(bg)) = active.slot.as_mut() else { continue };
        let Some(result) = check_ready(bg) else { continue };
        match result {
            Ok(planned) => active.adopt(planned, 0),
            Err(reason) => {
                active.slot = None;
                end_task(
                    &mut commands,
                    &mut registry,
                    e,
                    &active,
                    Err(reason),
                    &mut objects,
                    &mut completed,
                    &mut failed,
                );
            }
        }
    }
}

/// Whether the phase at a frame walks a route (the only time a closure is acted on).
fn walking(phase: TaskPhase) -> bool {
    matches!(phase, TaskPhase::Approaching | TaskPhase::Carrying)
}

/// When the obstacle map changed (an object moved, a scene rebuilt), checks on the async pool
/// whether the route still ahead is open; when it is not, re-plans from the pose a few frames
/// ahead of playback (the frames up to there keep playing while the new plan is made).
#[allow(clippy::type_complexity)]
fn check_routes(
    settings: Res<HosigSettings>,
    models: Res<HosigModels>,
    mut stats: ResMut<HosigStats>,
    scenes: Query<&SceneNav>,
    mut tasks: Query<(Entity, &mut ActiveTask)>,
) {
    let Some(scene) = scenes.iter().next() else { return };
    let pool = AsyncComputeTaskPool::get();
    for (character, mut active) in &mut tasks {
        let active = &mut *active;
        if active.plan.is_none() || active.replan.is_some() || active.frames.is_empty() {
            continue;
        }
        let now = active.current_frame();
        let phase = active.spans.iter().find(|s| now >= s.start && now < s.end).map_or(TaskPhase::Done, |s| s.phase);
        if !walking(phase) {
            // Checked once walking resumes (a route may close while the character grasps).
            continue;
        }
        if active.check.is_none() && active.checked_revision != Some(scene.revision) {
            let (nav, route) = (Arc::clone(&scene.nav), Arc::clone(&active.route));
            let nice = settings.background_priority;
            let task = pool.spawn(async move {
                lower_current_thread(nice);
                let nav = nav.read().ok()?;
                first_blocked(&route, nav.map(), now)
            });
            active.check = Some((scene.revision, task));
            active.checked_revision = Some(scene.revision);
            stats.route_checks += 1;
        }
        let Some((revision, task)) = active.check.as_mut() else { continue };
        let Some(blocked) = check_ready(task) else { continue };
        let revision = *revision;
        active.check = None;
        let (Some(blocked), Some(model), Some(old)) = (blocked, models.motion.ready(), active.plan.clone()) else {
            continue;
        };
        // The switch frame: ahead of playback, within the frames of the current plan that are ready.
        let after =
            (active.current_frame() + settings.replan_lead_frames).max(active.plan_offset).min(active.frames.len() - 1);
        let Some(local) = after.checked_sub(active.plan_offset) else {
            // The current plan has no frames yet: check again once it has.
            active.checked_revision = None;
            continue;
        };
        debug!(
            "bevy_hosig: the route of {character} is blocked at ({:.2}, {:.2}): re-planning from frame {after}",
            blocked.position.x, blocked.position.y
        );
        let start = active.frames[after].clone();
        let object_now = active.object_poses.get(after).map_or_else(
            || active.object.map_or(ObjectPose::new(Vec3::ZERO, 0.0), |o| o.2),
            |(p, q)| ObjectPose::new(*p, heading_of(*q)),
        );
        let object_id = active.object.and_then(|(e, _, _)| scene.objects.get(&e).copied());
        if let (Some(o), Some(id)) = (active.object.as_mut(), object_id) {
            o.1 = id;
        }
        // The old plan's sampling stops (dropping its task cancels it) and its frames past the
        // switch are dropped: the new plan continues from the switch frame's pose.
        active.slot = None;
        active.frames.truncate(after + 1);
        active.object_poses.truncate(after + 1);
        active.boundaries.retain(|b| b.0 <= after);
        active.generation_done = false;
        let nav = Arc::clone(&scene.nav);
        let planner = TaskPlanner { config: settings.planner.clone(), sgap: models.sgap.ready() };
        let core = old.task.clone();
        let nice = settings.background_priority;
        let task = pool.spawn(async move {
            lower_current_thread(nice);
            let nav = nav.read().map_err(|_| TaskFailure::NoScene("the scene lock was poisoned".into()))?;
            let plan = planner.replan(&nav, &start, &old, local, object_id, object_now)?;
            let route = route_samples(&plan, nav.map(), after + 1).into();
            let mut runner = TaskRunner::new(core, start);
            runner.start_plan(plan.clone(), model)?;
            Ok(Planned { runner: Box::new(runner), plan: Arc::new(plan), route })
        });
        active.replan = Some(Replan { after, revision, task });
        active.replans += 1;
        stats.replans += 1;
    }
}

#[allow(clippy::too_many_arguments)]
fn poll_replans(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
    mut tasks: Query<(Entity, &mut ActiveTask)>,
    mut objects: Query<&mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    mut completed: MessageWriter<TaskCompleted>,
    mut failed: MessageWriter<TaskFailed>,
) {
    for (e, mut active) in &mut tasks {
        let Some(replan) = active.replan.as_mut() else { continue };
        let Some(result) = check_ready(&mut replan.task) else { continue };
        let (after, revision) = (replan.after, replan.revision);
        active.replan = None;
        match result {
            Ok(planned) => {
                active.adopt(planned, after + 1);
                // The new route was planned on the map of `revision` or later.
                active.checked_revision = Some(revision);
            }
            // No route any more: the typed reason (unreachable), the object back at rest.
            Err(reason) => end_task(
                &mut commands,
                &mut registry,
                e,
                &active,
                Err(reason),
                &mut objects,
                &mut completed,
                &mut failed,
            ),
        }
    }
}

/// Advances the samplers on the async compute pool, earliest deadline first: at most two steps per
/// pool thread are in flight, and the runners whose playback will run out of frames
/// soonest step first. (Spawning a step for every runner would queue them in spawn order, so a
/// character about to run out would wait behind characters seconds ahead.)
#[allow(clippy::too_many_arguments)]
fn step_sampling(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
    settings: Res<HosigSettings>,
    mut tasks: Query<(Entity, &mut ActiveTask)>,
    rigs: Query<(&BoundRig, &Transform), With<HosigCharacter>>,
    mut objects: Query<&mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    mut completed: MessageWriter<TaskCompleted>,
    mut failed: MessageWriter<TaskFailed>,
    mut waiting: Local<Vec<(f32, Entity)>>,
) {
    let pool = AsyncComputeTaskPool::get();
    let mut in_flight = 0usize;
    waiting.clear();
    for (e, mut active) in &mut tasks {
        let active = &mut *active;
        if let Some(Slot::Stepping(bg)) = active.slot.as_mut() {
            let Some((runner, result)) = check_ready(bg) else {
                in_flight += 1;
                continue;
            };
            // Only the frames that are new: the runner's frame k is task frame offset + k.
            let n = active.frames.len();
            let have = n.saturating_sub(active.plan_offset);
            if let Some(new) = runner.frames().get(have..).filter(|f| !f.is_empty()) {
                if n > 0 {
                    active.boundaries.push_back((n, active.waiting));
                    active.waiting = false;
                }
                active.frames.extend_from_slice(new);
            }
            let have = active.object_poses.len().saturating_sub(active.plan_offset);
            if let Some(new) = runner.object_poses().get(have..) {
                let first = active.object_poses.len();
                active.object_poses.extend_from_slice(new);
                // The track holds the object at the canonical wrist; a rig's hand is elsewhere.
                if let (Ok((rig, transform)), Some(rule)) =
                    (rigs.get(e), runner.plan_ref().and_then(|p| p.object.as_ref()))
                {
                    let held = RigHold { retargeter: &rig.retargeter, rule, y: transform.translation.y };
                    held.apply(&active.frames, active.plan_offset, first, &mut active.object_poses);
                }
            }
            match result {
                Ok(done) => {
                    active.generation_done = done;
                    active.slot = Some(Slot::Ready(runner));
                }
                Err(reason) => {
                    active.slot = None;
                    end_task(
                        &mut commands,
                        &mut registry,
                        e,
                        active,
                        Err(reason),
                        &mut objects,
                        &mut completed,
                        &mut failed,
                    );
                    continue;
                }
            }
        }
        if let Some(Slot::Ready(runner)) = &active.slot
            && !runner.is_finished()
        {
            // Seconds of ready frames ahead of playback.
            let lead = active.frames.len().saturating_sub(active.current_frame() + 1) as f32 / FPS;
            waiting.push((lead, e));
        }
    }
    waiting.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Two per thread: when a step ends the next is already queued, so no thread idles until the
    // next frame spawns more.
    let free = (2 * pool.thread_num().max(1)).saturating_sub(in_flight);
    for &(_, e) in waiting.iter().take(free) {
        let Ok((_, mut active)) = tasks.get_mut(e) else { continue };
        if let Some(Slot::Ready(mut runner)) = active.slot.take() {
            let (budget, nice) = (settings.sampling_budget, settings.background_priority);
            active.slot = Some(Slot::Stepping(pool.spawn(async move {
                lower_current_thread(nice);
                let r = runner.step_for(budget);
                (runner, r)
            })));
        }
    }
}

/// Puts the object, between grasp and release, in a rig's own hand: the track rule's offset (planned
/// for the canonical wrist) placed on the rig's hand bone in the retargeted pose of each frame, the
/// same pose and model the pose pipeline writes onto the joints. The rule's blends into and out of the
/// hand are kept. For our humanoid the hand bone is the canonical wrist and nothing changes.
struct RigHold<'a> {
    retargeter: &'a Retargeter,
    rule: &'a ObjectTrackRule,
    /// The character's height (playback keeps it).
    y: f32,
}

impl RigHold<'_> {
    /// Re-places the object poses of task frames `from..` (`frames`: the world poses; the plan's frame
    /// 0 is task frame `plan_offset`).
    fn apply(&self, frames: &[Pose], plan_offset: usize, from: usize, objects: &mut [(Vec3, Quat)]) {
        let rule = self.rule;
        for (f, object) in objects.iter_mut().enumerate().skip(from) {
            let Some(local) = f.checked_sub(plan_offset).filter(|l| (rule.grasp_frame..rule.release_frame).contains(l))
            else {
                continue;
            };
            let Some(pose) = frames.get(f) else { continue };
            // The character's transform and model-space pose at this frame, as playback splits them.
            let (root, model) = pose_to_transform(pose, self.y);
            let rig_pose = self.retargeter.retarget(&model);
            let Some(hand) = self.retargeter.joint_frame(&rig_pose, rule.hand.wrist()) else { continue };
            let (grip, _) = hand.place(rule.offset_position, rule.offset_rotation);
            let grip = root.transform_point(grip);
            // The wrist at which the rule's offset lands on the rig's grip (the rule blends from it).
            let wrist_rotation = (root.rotation * hand.rotation).normalize();
            let wrist = grip - wrist_rotation * rule.offset_position;
            let at = rule.at(local, (wrist, wrist_rotation));
            if at.0.is_finite() && at.1.is_finite() {
                *object = at;
            }
        }
    }
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn play_tasks(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
    mut stats: ResMut<HosigStats>,
    time: Res<Time>,
    mut characters: Query<(Entity, &mut ActiveTask, &mut Transform, &mut CurrentPose), With<HosigCharacter>>,
    mut objects: Query<&mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    mut progress: MessageWriter<TaskProgress>,
    mut completed: MessageWriter<TaskCompleted>,
    mut failed: MessageWriter<TaskFailed>,
) {
    for (e, mut active, mut transform, mut current) in &mut characters {
        let active = &mut *active;
        if let Some((obj, _, _)) = active.object
            && objects.get(obj).is_err()
        {
            let reason = TaskFailure::ObjectMissing(format!("object {obj} was despawned"));
            end_task(&mut commands, &mut registry, e, active, Err(reason), &mut objects, &mut completed, &mut failed);
            continue;
        }
        let n = active.frames.len();
        if n == 0 {
            continue;
        }
        let last = (n - 1) as f32 / FPS;
        let mut t = active.time_s + time.delta_secs();
        if t > last {
            if !active.generation_done || active.replan.is_some() {
                active.stalls += 1;
                stats.stalled_frames += 1;
                active.waiting = true;
            }
            t = last;
        }
        active.time_s = t;
        let (i, w) = playback_position(t, n);
        let x = i as f32 + w;
        // Playback moved onto frames appended after it started: a segment switch.
        while let Some(&(b, waited)) = active.boundaries.front()
            && x > (b - 1) as f32
        {
            active.boundaries.pop_front();
            stats.segment_switches += 1;
            stats.segment_switches_ready += u64::from(!waited);
        }
        let j = (i + 1).min(n - 1);
        let pose = active.frames[i].interpolate(&active.frames[j], w);
        let (root, local) = pose_to_transform(&pose, transform.translation.y);
        transform.translation = root.translation;
        transform.rotation = root.rotation;
        current.0 = Some(local);
        if let Some((obj, _, _)) = active.object
            && let (Some(a), Some(b)) = (active.object_poses.get(i), active.object_poses.get(j))
            && let Ok(mut ot) = objects.get_mut(obj)
        {
            ot.translation = a.0.lerp(b.0, w);
            ot.rotation = a.1.slerp(b.1, w).normalize();
        }
        let phase = active.spans.iter().find(|s| i >= s.start && i < s.end).map_or(TaskPhase::Done, |s| s.phase);
        if phase != active.phase && phase != TaskPhase::Done {
            active.phase = phase;
            progress.write(TaskProgress { character: e, task: active.id, phase });
        }
        if active.generation_done && active.replan.is_none() && i + 1 >= n && n >= active.total_frames {
            end_task(&mut commands, &mut registry, e, active, Ok(()), &mut objects, &mut completed, &mut failed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn playback_clamped_to_the_last_frame_plays_the_last_frame() {
        // Playback waiting at the end clamps its time to the last frame's: every length must then
        // reach its last frame (in f32, 254 / 30 * 30 is 253.99998: a task of 255 frames hung).
        for n in 1..3000 {
            let last = (n - 1) as f32 / FPS;
            assert_eq!(playback_position(last, n), (n - 1, 0.0), "{n} frames");
        }
        let (i, w) = playback_position(10.5 / FPS, 100);
        assert_eq!(i, 10);
        assert!((w - 0.5).abs() < 1e-4);
        assert_eq!(playback_position(5.0, 20).0, 19, "beyond the ready frames: the last one");
    }
}
