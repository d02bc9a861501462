//! The state of a running task on its character, and how a task ends.

use std::collections::HashMap;
use std::sync::Arc;

use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy::tasks::Task as BgTask;

use super::api::{HosigCharacter, HosigTask, TaskCompleted, TaskFailed, TaskId};
use super::hold::Holding;
use super::report::TaskReports;
use crate::grasp::ObjectPose;
use crate::plugin::HosigWorkers;
use crate::plugin::scene::{Carried, HosigObject};
use crate::scene::ObjectId;
use crate::task::{
    HeldGrip, RouteSample, TaskFailure, TaskPhase, TaskPlan, TaskPlannerConfig, TaskRunner, TaskTimeline,
};

/// A plan ready to run, made on the async compute pool: the runner, a copy of its plan (for debug
/// views and re-plans) and the samples of its route (for closure checks).
pub(super) struct Planned {
    pub runner: Box<TaskRunner>,
    pub plan: Arc<TaskPlan>,
    pub route: Arc<[RouteSample]>,
}

pub(super) type PlanTask = BgTask<Result<Planned, TaskFailure>>;

/// Where the task's runner is: being planned, ready to step, or stepping on the pool.
pub(super) enum Slot {
    Planning(PlanTask),
    Ready(Box<TaskRunner>),
    Stepping(BgTask<(Box<TaskRunner>, Result<bool, TaskFailure>)>),
}

/// A re-plan in flight: its frames continue after task frame `after`.
pub(super) struct Replan {
    pub after: usize,
    pub revision: u64,
    pub task: PlanTask,
}

/// The task a character is running, for playback and debug views.
#[derive(Component)]
pub struct ActiveTask {
    /// The task's id.
    pub id: TaskId,
    /// What the task is.
    pub task: HosigTask,
    /// The phase being played.
    pub phase: TaskPhase,
    /// The object moved (entity, scene id, where it rested before it was taken: when the task
    /// started, or before an earlier task took it into the hand).
    pub object: Option<(Entity, ObjectId, ObjectPose)>,
    /// What the character held when the task started (planned from the hand).
    pub(super) held: Option<Arc<HeldGrip>>,
    /// The frames, phases and playback time (engine-free; see [`TaskTimeline`]).
    pub timeline: TaskTimeline,
    /// Re-plans after route closures and to walk around other bodies.
    pub replans: usize,
    /// The planner settings this task was planned with (the plugin's, with the character's own
    /// [`super::CharacterSettings`]); re-plans use them too.
    pub config: TaskPlannerConfig,
    /// Playback time before which no re-plan around another body starts (s), so one encounter
    /// re-plans once.
    pub(super) avoid_after_s: f32,
    pub(super) slot: Option<Slot>,
    pub(super) route: Arc<[RouteSample]>,
    /// The scene revision the route was last checked against.
    pub(super) checked_revision: Option<u64>,
    pub(super) check: Option<(u64, BgTask<Option<RouteSample>>)>,
    pub(super) replan: Option<Replan>,
    /// The task was cancelled with `put_down` and now carries its object back: it ends `Cancelled`.
    pub(super) putting_back: bool,
    /// The plugin's workers, which free the task's frames when it ends.
    pub(super) workers: HosigWorkers,
}

/// A finished task's frames, runner and plan are freed on the plugin's workers: thousands of
/// pose allocations and the scene distance field of a relocation would otherwise be freed inside
/// the frame that ends the task (measured: 4-6 ms spikes of main-thread CPU in the crowd benchmark).
impl Drop for ActiveTask {
    fn drop(&mut self) {
        let heavy = (std::mem::take(&mut self.timeline), self.slot.take(), self.replan.take());
        self.workers.spawn(async move { drop(heavy) }).detach();
    }
}

impl ActiveTask {
    pub(super) fn new(
        id: TaskId,
        task: HosigTask,
        object: Option<(Entity, ObjectId, ObjectPose)>,
        slot: Slot,
        config: TaskPlannerConfig,
        workers: HosigWorkers,
    ) -> Self {
        Self {
            id,
            task,
            phase: TaskPhase::Planning,
            object,
            held: None,
            timeline: TaskTimeline::default(),
            replans: 0,
            config,
            avoid_after_s: 0.0,
            slot: Some(slot),
            route: Arc::from(Vec::new()),
            checked_revision: None,
            check: None,
            replan: None,
            putting_back: false,
            workers,
        }
    }

    /// Where the task's generation is: `planning`, `ready` (waiting for a worker), `stepping` (on a
    /// worker) or `idle` (finished, or waiting for a re-plan).
    pub fn sampler_state(&self) -> &'static str {
        match &self.slot {
            Some(Slot::Planning(_)) => "planning",
            Some(Slot::Ready(r)) if !r.is_finished() => "ready",
            Some(Slot::Ready(_)) => "finished",
            Some(Slot::Stepping(_)) => "stepping",
            None => "idle",
        }
    }

    /// Whether a re-plan is being made (playback holds at its switch frame until it is ready).
    pub fn is_replanning(&self) -> bool {
        self.replan.is_some()
    }

    /// Whether the task was cancelled with [`super::CancelTask::put_down`] and is putting its object
    /// back (it reports `Cancelled` when the object is down).
    pub fn is_putting_back(&self) -> bool {
        self.putting_back
    }

    /// The frame being played.
    pub fn current_frame(&self) -> usize {
        self.timeline.current_frame()
    }

    /// Takes over a plan whose frame 0 is task frame `offset`.
    pub(super) fn adopt(&mut self, planned: Planned, offset: usize) {
        self.timeline.adopt(planned.plan, offset);
        self.route = planned.route;
        self.slot = Some(Slot::Ready(planned.runner));
    }
}

/// Marks a character whose task is to be cancelled this frame (`put_down`: as
/// [`super::CancelTask::put_down`]).
#[derive(Component)]
pub(super) struct CancelRequested {
    pub put_down: bool,
}

/// What each running task, and each character holding an object, would need to clean up if its
/// character vanished.
#[derive(Resource, Default)]
pub(crate) struct TaskRegistry {
    pub running: HashMap<Entity, (TaskId, Option<(Entity, ObjectPose)>)>,
    /// Characters with an object in the hand: the object and where it rested before.
    pub holding: HashMap<Entity, (Entity, ObjectPose)>,
}

/// Everything ending a task touches: the object comes to rest at a valid place, the result is
/// reported, the task component (and with it the background work) is dropped.
#[derive(SystemParam)]
pub(super) struct TaskEnds<'w, 's> {
    pub reports: TaskReports<'w, 's>,
    pub registry: ResMut<'w, TaskRegistry>,
    pub objects: Query<'w, 's, &'static mut Transform, (With<HosigObject>, Without<HosigCharacter>)>,
}

impl TaskEnds<'_, '_> {
    pub fn end(&mut self, character: Entity, active: &ActiveTask, result: Result<(), TaskFailure>) {
        self.registry.running.remove(&character);
        if let Some((e, _, start)) = active.object {
            match self.still_held(active, start).filter(|_| self.objects.contains(e)) {
                Some(grip) => {
                    self.registry.holding.insert(character, (e, grip.taken_from));
                    self.reports.commands.entity(character).insert(Holding::new(e, grip));
                }
                None => {
                    self.rest_object(e, active.timeline.resting_object(result.is_ok(), start));
                    self.registry.holding.remove(&character);
                    self.reports.commands.entity(character).remove::<Holding>();
                }
            }
        }
        self.reports.commands.entity(character).remove::<(ActiveTask, CancelRequested)>();
        match result {
            Ok(()) => {
                let planned_pelvis = active.timeline.planned_pelvis;
                self.reports.completed(TaskCompleted { character, task: active.id, planned_pelvis });
            }
            Err(reason) => {
                self.reports.failed(TaskFailed { character, task: active.id, reason });
            }
        }
    }

    /// What the hand holds where playback of `active` stands (`start`: where the object rested
    /// before it was taken); before the task has a plan, what it held when it started.
    fn still_held(&self, active: &ActiveTask, start: ObjectPose) -> Option<HeldGrip> {
        let Some(plan) = active.timeline.plan.as_deref() else {
            return active.held.as_deref().cloned();
        };
        let frame = active.current_frame().checked_sub(active.timeline.plan_offset)?;
        HeldGrip::from_plan(plan, frame, start)
    }

    /// Puts an object down at `rest` and lets the scene see it again (it is no longer carried).
    pub fn rest_object(&mut self, object: Entity, rest: ObjectPose) {
        if let Ok(mut tr) = self.objects.get_mut(object) {
            tr.translation = rest.position;
            tr.rotation = Quat::from_rotation_y(rest.yaw);
            self.reports.commands.entity(object).remove::<Carried>();
        }
    }
}
