//! Task commands for game code, run in the background: planning and sampling on the async compute
//! pool, playback interpolated to the frame time, the object following its track, root motion
//! moving the character. Every way a task can end (done, failed, cancelled, replaced, its object or
//! character despawned) reports one message and drops its background work.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use bevy::ecs::schedule::{InternedScheduleLabel, ScheduleLabel};
use bevy::prelude::*;
use bevy::tasks::futures::check_ready;
use bevy::tasks::{AsyncComputeTaskPool, Task as BgTask};

use super::assets::{HosigModels, ModelPaths, poll_model_loads, start_model_loads};
use super::scene::{
    Carried, HosigObject, SceneBuild, SceneNav, mark_changed_scenes, poll_scene_builds, start_scene_builds,
    sync_objects,
};
use super::{CurrentPose, HosigPosePlugin, HosigRig};
use crate::diffusion::sampler::GuidanceConfig;
use crate::grasp::ObjectPose;
use crate::motion::FPS;
use crate::scene::ObjectId;
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{PELVIS, Pose, Skeleton, standing_pose};
use crate::task::{
    ChairRef, FrameSpan, ObjectRef, Task, TaskFailure, TaskPhase, TaskPlanner, TaskPlannerConfig, TaskRunner,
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
pub struct HosigPlugin {
    pub schedule: InternedScheduleLabel,
    /// Sampling time per character per frame, spent on the async compute pool (ms).
    pub sampling_budget_ms: f32,
    /// SCoMoGen weights (`None`: insert [`HosigModels`] yourself).
    pub motion_model: Option<std::path::PathBuf>,
    /// SGAP weights, used when the file exists (the grasp optimizer otherwise).
    pub sgap_model: Option<std::path::PathBuf>,
    pub guidance: GuidanceConfig,
    pub planner: TaskPlannerConfig,
}

impl Default for HosigPlugin {
    fn default() -> Self {
        Self {
            schedule: Update.intern(),
            sampling_budget_ms: 6.0,
            motion_model: Some("assets/models/scomogen.safetensors".into()),
            sgap_model: Some("assets/models/sgap.safetensors".into()),
            guidance: GuidanceConfig::default(),
            planner: TaskPlannerConfig::default(),
        }
    }
}

/// Settings the systems read.
#[derive(Resource, Clone)]
pub struct HosigSettings {
    pub sampling_budget: Duration,
    pub planner: TaskPlannerConfig,
}

impl Plugin for HosigPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<HosigPosePlugin>() {
            app.add_plugins(HosigPosePlugin);
        }
        let mut planner = self.planner.clone();
        planner.guidance = self.guidance.clone();
        app.insert_resource(HosigSettings {
            sampling_budget: Duration::from_secs_f32(self.sampling_budget_ms.max(0.1) / 1e3),
            planner,
        })
        .insert_resource(ModelPaths { motion: self.motion_model.clone(), sgap: self.sgap_model.clone() })
        .init_resource::<HosigModels>()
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
                (cancel_requested, start_tasks, poll_planning).chain().in_set(HosigSystems::Plan),
                step_sampling.in_set(HosigSystems::Sample),
                play_tasks.in_set(HosigSystems::Apply),
            ),
        );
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

enum Slot {
    Planning(BgTask<Result<Box<TaskRunner>, TaskFailure>>),
    Ready(Box<TaskRunner>),
    Stepping(BgTask<(Box<TaskRunner>, Result<bool, TaskFailure>)>),
}

/// The task a character is running, for playback and debug views.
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
    slot: Option<Slot>,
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
    scenes: Query<&SceneNav>,
    building: Query<(), With<SceneBuild>>,
    mut characters: Query<
        (Entity, &mut TaskQueue, &Transform, &CurrentPose),
        (With<HosigCharacter>, Without<ActiveTask>),
    >,
    object_poses: Query<&Transform, (With<HosigObject>, Without<HosigCharacter>)>,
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
        let Some(scene) = scenes.iter().next() else {
            if building.is_empty() {
                queue.tasks.pop_front();
                let reason = TaskFailure::NoScene("no HosigScene has been built".into());
                failed.write(TaskFailed { character, task: id, reason });
            }
            continue;
        };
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
        let bg = AsyncComputeTaskPool::get().spawn(async move {
            let nav = nav.read().map_err(|_| TaskFailure::NoScene("the scene lock was poisoned".into()))?;
            let mut runner = TaskRunner::new(core, start);
            runner.plan(&planner, &nav, model)?;
            Ok(Box::new(runner))
        });
        progress.write(TaskProgress { character, task: id, phase: TaskPhase::Planning });
        registry.running.insert(character, (id, object.map(|(e, _, p)| (e, p))));
        if let Some((e, _, _)) = object {
            commands.entity(e).insert(Carried);
        }
        commands.entity(character).insert(ActiveTask {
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
            slot: Some(Slot::Planning(bg)),
        });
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
            Ok(runner) => {
                let plan = runner.plan_ref().expect("planned");
                active.total_frames = plan.total_frames();
                active.planned_pelvis = plan.final_pelvis;
                active.release_frame = plan.object.as_ref().map(|o| o.release_frame);
                active.target = plan.object.as_ref().map(|o| o.target);
                active.spans = plan.spans.clone();
                active.slot = Some(Slot::Ready(runner));
            }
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

#[allow(clippy::too_many_arguments)]
fn step_sampling(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
    settings: Res<HosigSettings>,
    mut tasks: Query<(Entity, &mut ActiveTask)>,
    mut objects: Query<&mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    mut completed: MessageWriter<TaskCompleted>,
    mut failed: MessageWriter<TaskFailed>,
) {
    let pool = AsyncComputeTaskPool::get();
    for (e, mut active) in &mut tasks {
        let active = &mut *active;
        let slot = active.slot.take();
        active.slot = match slot {
            Some(Slot::Ready(mut runner)) if !runner.is_finished() => {
                let budget = settings.sampling_budget;
                Some(Slot::Stepping(pool.spawn(async move {
                    let r = runner.step_for(budget);
                    (runner, r)
                })))
            }
            Some(Slot::Stepping(mut bg)) => match check_ready(&mut bg) {
                None => Some(Slot::Stepping(bg)),
                Some((runner, result)) => {
                    let n = active.frames.len();
                    active.frames.extend_from_slice(&runner.frames()[n..]);
                    let m = active.object_poses.len();
                    active.object_poses.extend_from_slice(&runner.object_poses()[m..]);
                    match result {
                        Ok(done) => {
                            active.generation_done = done;
                            Some(Slot::Ready(runner))
                        }
                        Err(reason) => {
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
                            None
                        }
                    }
                }
            },
            other => other,
        };
    }
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn play_tasks(
    mut commands: Commands,
    mut registry: ResMut<TaskRegistry>,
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
            if !active.generation_done {
                active.stalls += 1;
            }
            t = last;
        }
        active.time_s = t;
        let x = t * FPS;
        let i = (x.floor() as usize).min(n - 1);
        let j = (i + 1).min(n - 1);
        let w = (x - i as f32).clamp(0.0, 1.0);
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
        if active.generation_done && i + 1 >= n && n >= active.total_frames {
            end_task(&mut commands, &mut registry, e, active, Ok(()), &mut objects, &mut completed, &mut failed);
        }
    }
}
