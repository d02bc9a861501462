//! Commands in, tasks started and planned on the plugin's workers, despawned characters noticed.

use std::collections::HashMap;
use std::sync::Arc;

use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy::tasks::futures::check_ready;

use super::active::{ActiveTask, CancelRequested, Planned, Slot, TaskEnds, TaskRegistry};
use super::api::{
    CancelTask, CharacterSettings, ClearQueue, HosigCharacter, IssueTask, TaskFailed, TaskId, TaskProgress, TaskQueue,
    TaskStarted,
};
use super::avoid::{Avoidance, HosigObstacle, standing_bodies};
use super::hold::Holding;
use super::playback::world_pose;
use super::report::TaskReports;
use super::{HosigStats, TaskSettings};
use crate::grasp::ObjectPose;
use crate::plugin::HosigWorkers;
use crate::plugin::scene::{Carried, HosigObject, HosigScene, SceneBuild, SceneEdits, SceneNav};
use crate::plugin::{CurrentPose, HosigModels, RigBindError};
use crate::skeleton::rotation::heading_of;
use crate::task::{ObjectRef, Task, TaskFailure, TaskPhase, TaskPlanner, TaskRunner, route_samples};

pub(super) fn on_issue_task(
    ev: On<IssueTask>,
    mut reports: TaskReports,
    mut queues: Query<&mut TaskQueue>,
    active: Query<(), With<ActiveTask>>,
) {
    let Ok(mut q) = queues.get_mut(ev.character) else {
        warn!("bevy_hosig: task for {} which is not a HosigCharacter", ev.character);
        reports.failed(TaskFailed {
            character: ev.character,
            task: ev.id,
            reason: TaskFailure::CharacterMissing(format!("{} is not a HosigCharacter", ev.character)),
        });
        return;
    };
    if ev.replace {
        drop_queued(&mut reports, ev.character, &mut q, |_| true);
        if active.contains(ev.character) {
            reports.commands.entity(ev.character).insert(CancelRequested { put_down: false });
        }
    }
    q.tasks.push_back((ev.id, ev.task.clone()));
}

/// Removes the queued tasks `which` selects; each reports that it was cancelled.
fn drop_queued(reports: &mut TaskReports, character: Entity, queue: &mut TaskQueue, which: impl Fn(TaskId) -> bool) {
    let (dropped, kept) = std::mem::take(&mut queue.tasks).into_iter().partition(|(id, _)| which(*id));
    queue.tasks = kept;
    let dropped: std::collections::VecDeque<_> = dropped;
    for (task, _) in dropped {
        reports.failed(TaskFailed { character, task, reason: TaskFailure::Cancelled });
    }
}

pub(super) fn on_cancel_task(
    ev: On<CancelTask>,
    mut reports: TaskReports,
    active: Query<&ActiveTask>,
    mut queues: Query<&mut TaskQueue>,
) {
    let running = active.get(ev.character).ok().map(|a| a.id);
    let request = CancelRequested { put_down: ev.put_down };
    match ev.task {
        None if running.is_some() => {
            reports.commands.entity(ev.character).insert(request);
        }
        Some(id) if running == Some(id) => {
            reports.commands.entity(ev.character).insert(request);
        }
        Some(id) => {
            if let Ok(mut q) = queues.get_mut(ev.character) {
                drop_queued(&mut reports, ev.character, &mut q, |t| t == id);
            }
        }
        None => {}
    }
}

pub(super) fn on_clear_queue(ev: On<ClearQueue>, mut reports: TaskReports, mut queues: Query<&mut TaskQueue>) {
    if let Ok(mut q) = queues.get_mut(ev.character) {
        drop_queued(&mut reports, ev.character, &mut q, |_| true);
    }
}

/// A character despawned (or its queue removed) with tasks still queued: each reports that its
/// character is missing (the running one reports through [`detect_despawned`]).
pub(super) fn on_queue_removed(ev: On<Remove, TaskQueue>, queues: Query<&TaskQueue>, mut reports: TaskReports) {
    let Ok(queue) = queues.get(ev.entity) else { return };
    for (task, _) in &queue.tasks {
        let reason = TaskFailure::CharacterMissing(format!("character {} went away with the task queued", ev.entity));
        reports.failed(TaskFailed { character: ev.entity, task: *task, reason });
    }
}

/// A character despawned (or its task removed) mid-task: the task fails and its object rests where
/// it stood. A character despawned with an object in the hand leaves it where it was taken from.
pub(super) fn detect_despawned(mut ends: TaskEnds, characters: Query<(), With<ActiveTask>>, holders: Query<&Holding>) {
    let dropped: Vec<Entity> = ends
        .registry
        .holding
        .iter()
        .filter(|(c, (o, _))| !holders.get(**c).is_ok_and(|h| h.object == *o))
        .map(|(c, _)| *c)
        .collect();
    for character in dropped {
        if let Some((object, rest)) = ends.registry.holding.remove(&character) {
            ends.rest_object(object, rest);
        }
    }
    let gone: Vec<Entity> = ends.registry.running.keys().copied().filter(|e| !characters.contains(*e)).collect();
    for character in gone {
        let Some((task, object)) = ends.registry.running.remove(&character) else { continue };
        if let Some((e, rest)) = object {
            ends.rest_object(e, rest);
        }
        ends.reports.failed(TaskFailed {
            character,
            task,
            reason: TaskFailure::CharacterMissing(format!("character {character} was despawned (or its task removed)")),
        });
    }
}

/// A task that started before its character's rig was bound, and whose rig then failed to bind,
/// fails: nothing would show it.
pub(super) fn fail_undrivable(
    mut ends: TaskEnds,
    failed: Query<(Entity, &ActiveTask, &RigBindError), Added<RigBindError>>,
) {
    for (e, active, RigBindError(why)) in &failed {
        ends.end(e, active, Err(TaskFailure::RigUnusable(why.clone())));
    }
}

/// Ends cancelled tasks, or, for a `put_down` cancel with the object in the hand, re-plans the rest
/// of the task as carrying it back ([`TaskPlanner::put_back`]); the task ends `Cancelled` when that
/// plan has played (or at once when it cannot be made: [`super::routes::poll_replans`]).
pub(super) fn cancel_requested(
    mut ends: TaskEnds,
    settings: Res<TaskSettings>,
    workers: Res<HosigWorkers>,
    models: Res<HosigModels>,
    scenes: Query<&SceneNav>,
    mut cancelled: Query<(Entity, &mut ActiveTask, &CancelRequested)>,
) {
    for (e, mut active, request) in &mut cancelled {
        let active = &mut *active;
        if request.put_down && !active.putting_back {
            let (plan, offset) = (active.timeline.plan.clone(), active.timeline.plan_offset);
            let after = active.timeline.replan_frame(settings.replan_lead_frames);
            if let (Some(scene), Some(model), Some(old), Some(after)) =
                (scenes.iter().next(), models.motion.ready(), plan, after)
                && old.object_in_hand(after - offset).is_some()
            {
                let planner =
                    TaskPlanner { config: active.config.clone(), sgap: models.sgap.ready(), avoid: Vec::new() };
                let job =
                    super::routes::ReplanJob { after, revision: scene.revision, planner, model, old, put_back: true };
                super::routes::start_replan(active, scene, job, &workers);
                active.putting_back = true;
                ends.reports.commands.entity(e).remove::<CancelRequested>();
                continue;
            }
        } else if request.put_down {
            // Already putting it back: a second put-down cancel changes nothing.
            ends.reports.commands.entity(e).remove::<CancelRequested>();
            continue;
        }
        ends.end(e, active, Err(TaskFailure::Cancelled));
    }
}

/// What planning a task reads: settings, models and the scene.
#[derive(SystemParam)]
pub(super) struct PlanningInputs<'w, 's> {
    pub settings: Res<'w, TaskSettings>,
    pub workers: Res<'w, HosigWorkers>,
    pub models: Res<'w, HosigModels>,
    pub scenes: Query<'w, 's, (&'static SceneNav, &'static SceneEdits)>,
    pub building: Query<'w, 's, (), With<SceneBuild>>,
    /// Levels, built or not (one still loading its meshes has no [`SceneNav`] yet).
    pub levels: Query<'w, 's, (), With<HosigScene>>,
    pub time: Res<'w, Time>,
    pub object_poses: Query<'w, 's, &'static Transform, (With<HosigObject>, Without<HosigCharacter>)>,
    pub carried: Query<'w, 's, (), With<Carried>>,
    pub bodies: Query<'w, 's, (Entity, &'static Transform, Option<&'static ActiveTask>), With<HosigCharacter>>,
    pub obstacles: Query<'w, 's, (&'static Transform, &'static HosigObstacle), Without<HosigCharacter>>,
}

/// How long a task waits for a level that is still loading before it fails (s of game time).
pub const LEVEL_WAIT_S: f64 = 30.0;

type IdleCharacters<'a> = (
    Entity,
    &'a mut TaskQueue,
    &'a Transform,
    &'a CurrentPose,
    Option<&'a CharacterSettings>,
    Option<&'a Holding>,
    Option<&'a RigBindError>,
);

/// Starts the next queued task of each idle character: the model and the scene must be there (a task
/// fails with a typed reason when they never will be), then planning runs on the plugin's workers.
pub(super) fn start_tasks(
    mut registry: ResMut<TaskRegistry>,
    mut stats: ResMut<HosigStats>,
    inputs: PlanningInputs,
    mut characters: Query<IdleCharacters, (With<HosigCharacter>, Without<ActiveTask>)>,
    mut messages: TaskReports,
    mut waiting_for_level: Local<HashMap<TaskId, f64>>,
) {
    let now = inputs.time.elapsed_secs_f64();
    let mut fronts = Vec::new();
    for (character, mut queue, transform, current, own, holding, unusable) in &mut characters {
        let Some((id, _)) = queue.tasks.front() else { continue };
        let id = *id;
        fronts.push(id);
        if let Some(RigBindError(why)) = unusable {
            // It would complete its tasks unseen, frozen in its bind pose.
            queue.tasks.pop_front();
            messages.failed(TaskFailed { character, task: id, reason: TaskFailure::RigUnusable(why.clone()) });
            continue;
        }
        let model = match inputs.models.motion.ready() {
            Some(m) => m,
            None if inputs.models.motion.is_loading() => continue,
            None => {
                queue.tasks.pop_front();
                let reason = inputs.models.motion.problem().unwrap_or_default();
                messages.failed(TaskFailed { character, task: id, reason: TaskFailure::ModelError(reason) });
                continue;
            }
        };
        let Some((scene, edits)) = inputs.scenes.iter().next() else {
            // A level that is loading (its meshes not spawned yet) or being built is waited for,
            // up to LEVEL_WAIT_S; with no level at all the task fails at once.
            let since = *waiting_for_level.entry(id).or_insert(now);
            let loading = !inputs.levels.is_empty() || !inputs.building.is_empty();
            if !loading || now - since > LEVEL_WAIT_S {
                waiting_for_level.remove(&id);
                queue.tasks.pop_front();
                let reason = TaskFailure::NoScene(if loading {
                    format!("the level has not finished loading after {LEVEL_WAIT_S} s")
                } else {
                    "no HosigScene in the world".into()
                });
                messages.failed(TaskFailed { character, task: id, reason });
            }
            continue;
        };
        waiting_for_level.remove(&id);
        // An object spawned a moment ago is still being added to the scene: the task waits for it.
        if let Some((_, Task::Relocate { object, .. })) = queue.tasks.front()
            && inputs.object_poses.contains(*object)
            && edits.is_adding(scene, *object)
        {
            continue;
        }
        // So is a held object (a rebuilt level adds it again): the task is planned from the hand.
        if holding.is_some_and(|h| edits.is_adding(scene, h.object)) {
            continue;
        }
        let (id, task) = queue.tasks.pop_front().expect("front exists");
        // What the hand holds: the task moves that object whatever it is (a walk carries it along),
        // and it rests, if it must, where it was taken from. Its pose now is where the hand has it.
        let held = holding.and_then(|h| {
            let (grip, oid, now) =
                (h.grip.clone()?, scene.objects.get(&h.object)?, inputs.object_poses.get(h.object).ok()?);
            Some((h.object, *oid, grip, ObjectPose::new(now.translation, heading_of(now.rotation))))
        });
        let mut object = held.as_ref().map(|(e, oid, grip, _)| (*e, *oid, grip.taken_from));
        let core = task.clone().try_map_object(|e| match (scene.objects.get(&e), inputs.object_poses.get(e)) {
            (Some(oid), _) if held.as_ref().is_some_and(|h| h.0 == e) => Ok(ObjectRef::Id(*oid)),
            _ if inputs.carried.contains(e) => {
                Err(TaskFailure::ObjectInUse(format!("object {e} is being carried by another task")))
            }
            (Some(oid), Ok(t)) => {
                if held.is_none() {
                    object = Some((e, *oid, ObjectPose::new(t.translation, heading_of(t.rotation))));
                }
                Ok(ObjectRef::Id(*oid))
            }
            _ => Err(TaskFailure::ObjectMissing(format!("entity {e} is not an object of the scene"))),
        });
        messages.started(TaskStarted { character, task: id });
        let core = match core {
            Ok(c) => c,
            Err(reason) => {
                messages.failed(TaskFailed { character, task: id, reason });
                continue;
            }
        };
        let start = world_pose(transform, current);
        let nav = Arc::clone(&scene.nav);
        let bodies = if inputs.settings.avoidance != Avoidance::Off {
            standing_bodies(character, inputs.bodies.iter(), inputs.obstacles.iter())
        } else {
            Vec::new()
        };
        let mut config = inputs.settings.planner.clone();
        if let Some(own) = own {
            config.walk_speed = own.walk_speed.unwrap_or(config.walk_speed);
            config.carry_speed = own.carry_speed.unwrap_or(config.carry_speed);
            config.hand = own.hand.or(config.hand);
        }
        let planner = TaskPlanner { config: config.clone(), sgap: inputs.models.sgap.ready(), avoid: bodies };
        let from_hand = held.as_ref().map(|(_, _, grip, now)| (Arc::clone(grip), *now));
        let bg = inputs.workers.spawn(async move {
            let nav = nav.read().map_err(|_| TaskFailure::NoScene("the scene lock was poisoned".into()))?;
            let mut runner = TaskRunner::new(core, start);
            match &from_hand {
                Some((grip, now)) => runner.plan_holding(&planner, &nav, model, grip, *now)?,
                None => runner.plan(&planner, &nav, model)?,
            }
            let plan = runner.plan_ref().cloned().ok_or_else(|| TaskFailure::ModelError("no plan".into()))?;
            let route = route_samples(&plan, nav.map(), 0).into();
            Ok(Planned { runner: Box::new(runner), plan: Arc::new(plan), route })
        });
        messages.progress(TaskProgress { character, task: id, phase: TaskPhase::Planning });
        stats.tasks_started += 1;
        registry.running.insert(character, (id, object.map(|(e, _, p)| (e, p))));
        if let Some((e, _, p)) = object {
            let resting = Transform::from_translation(p.position).with_rotation(Quat::from_rotation_y(p.yaw));
            messages.commands.entity(e).insert(Carried { resting });
        }
        let mut active = ActiveTask::new(id, task, object, Slot::Planning(bg), config, inputs.workers.clone());
        active.held = held.map(|(_, _, grip, _)| grip);
        // The plan reads the scene as it is now; later changes are checked against its route.
        active.checked_revision = Some(scene.revision);
        messages.commands.entity(character).insert(active);
    }
    // Tasks no longer at the front of a queue (cancelled, cleared, despawned) stop waiting.
    waiting_for_level.retain(|id, _| fronts.contains(id));
}

/// Adopts finished plans; a plan that failed ends its task with the typed reason.
pub(super) fn poll_planning(mut ends: TaskEnds, mut tasks: Query<(Entity, &mut ActiveTask)>) {
    for (e, mut active) in &mut tasks {
        let Some(Slot::Planning(bg)) = active.slot.as_mut() else { continue };
        let Some(result) = check_ready(bg) else { continue };
        match result {
            Ok(planned) => active.adopt(planned, 0),
            Err(reason) => {
                active.slot = None;
                ends.end(e, &active, Err(reason));
            }
        }
    }
}
