//! What game code uses to give characters tasks and hear how they went.
//!
//! Commands are entity events aimed at a character ([`IssueTask`], [`CancelTask`], [`ClearQueue`]):
//! `commands.trigger(IssueTask::new(npc, task))`. Results are both entity events on the character,
//! for a game that observes one NPC (`commands.entity(npc).observe(|done: On<TaskCompleted>| ..)`),
//! and messages, for global listeners (`MessageReader<TaskCompleted>`); every issued task ends in
//! exactly one [`TaskCompleted`] or [`TaskFailed`]. [`TaskStatus`] shows the current task, its phase
//! and progress; [`CharacterSettings`] changes walking speeds and the hand per character.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};

use bevy::prelude::*;

use crate::skeleton::Hand;
use crate::task::{Task, TaskFailure, TaskPhase};

/// A character that takes tasks. Its `Transform` (world space, no parent) is moved by the plugin
/// during tasks, or by the game from [`RootMotion`] ([`RootMotionMode::Publish`]).
#[derive(Component, Clone, Debug, Default, Reflect)]
#[reflect(Component, Default, Debug)]
#[require(
    super::super::HosigRig,
    super::super::CurrentPose,
    TaskQueue,
    TaskStatus,
    RootMotion,
    Transform,
    super::IdleMotion
)]
pub struct HosigCharacter;

/// Identifies one issued task in the events and messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Reflect)]
#[reflect(Debug, PartialEq, Hash)]
pub struct TaskId(pub u64);

static NEXT_TASK: AtomicU64 = AtomicU64::new(1);

impl TaskId {
    /// A fresh id, unique in this process.
    pub fn next() -> Self {
        Self(NEXT_TASK.fetch_add(1, Ordering::Relaxed))
    }
}

/// A task as game code gives it: the engine-free [`Task`] with its object named by entity.
pub type HosigTask = Task<Entity>;

/// Tasks waiting for a character, run in order. Pushing onto it directly is the same as an
/// [`IssueTask`] without `replace`.
#[derive(Component, Clone, Debug, Default)]
pub struct TaskQueue {
    /// The waiting tasks, next first.
    pub tasks: VecDeque<(TaskId, HosigTask)>,
}

impl TaskQueue {
    /// Queues `task` and returns its id.
    pub fn push(&mut self, task: HosigTask) -> TaskId {
        let id = TaskId::next();
        self.tasks.push_back((id, task));
        id
    }
}

/// Where a character's tasks stand, kept up to date by the plugin every frame (read it; writing it
/// changes nothing).
#[derive(Component, Clone, Debug, Default, PartialEq, Reflect)]
#[reflect(Component, Default, Debug)]
pub struct TaskStatus {
    /// The task running now (`None`: the character is idle).
    pub current: Option<TaskId>,
    /// Its phase (`None` when idle).
    pub phase: Option<TaskPhase>,
    /// The share of the current task's planned frames played, 0 to 1 (0 while it is planned).
    pub progress: f32,
    /// Tasks waiting in the [`TaskQueue`].
    pub queued: usize,
}

/// Per-character settings; a field left `None` keeps the plugin's
/// ([`super::HosigTasksPlugin::planner`]). Read when a task is planned.
#[derive(Component, Clone, Debug, Default, PartialEq, Reflect)]
#[reflect(Component, Default, Debug)]
pub struct CharacterSettings {
    /// Walking speed without an object (m/s).
    pub walk_speed: Option<f32>,
    /// Walking speed while carrying (m/s).
    pub carry_speed: Option<f32>,
    /// The hand that grasps (`None` in the plugin's setting: right first, then left).
    pub hand: Option<Hand>,
}

/// Who moves a character's `Transform` while it runs a task.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Eq, Reflect)]
#[reflect(Component, Default, Debug, PartialEq)]
pub enum RootMotionMode {
    /// The plugin writes the floor position and heading every frame.
    #[default]
    Transform,
    /// The plugin only publishes [`RootMotion`]; the game's character controller moves the
    /// `Transform` (collisions, physics). The body is drawn where the `Transform` is, and a held
    /// object follows the body.
    Publish,
}

/// The root motion of the frame just played (written during tasks, whatever the
/// [`RootMotionMode`]): what a character controller applies.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Reflect)]
#[reflect(Component, Default, Debug, PartialEq)]
pub struct RootMotion {
    /// Floor-plane move of the planned root this frame (world, metres).
    pub delta: Vec3,
    /// Heading change this frame (radians about +Y).
    pub yaw_delta: f32,
    /// The desired velocity: `delta` over the frame time (m/s).
    pub velocity: Vec3,
    /// Where the plan has the character this frame (floor position and heading).
    pub planned: Transform,
}

/// Command: give `character` a task. With `replace`, the current task is cancelled and the queue
/// dropped (each dropped task reports [`TaskFailed`] with `Cancelled`).
#[derive(EntityEvent, Clone, Debug)]
pub struct IssueTask {
    /// The character that takes the task.
    #[event_target]
    pub character: Entity,
    /// What it is to do.
    pub task: HosigTask,
    /// Cancel what it does and what it was told before.
    pub replace: bool,
    /// The id its events and messages carry (from [`TaskId::next`]; keep it to match them).
    pub id: TaskId,
}

impl IssueTask {
    /// `task` for `character`, queued after what it has been told before.
    pub fn new(character: Entity, task: HosigTask) -> Self {
        Self { character, task, replace: false, id: TaskId::next() }
    }

    /// The same task, replacing the current one and the queue.
    pub fn replacing(mut self) -> Self {
        self.replace = true;
        self
    }
}

/// Command: cancel a task of `character`: the current one (`task: None`, or its id), or a queued one
/// (its id; it leaves the queue). The task reports [`TaskFailed`] with `Cancelled`; the queue goes on.
/// An id the character does not have is ignored.
///
/// With `put_down`, a running task whose object is in the hand carries it back to where it was
/// taken from and puts it down there, in generated motion (a route and a place grasp planned from
/// where the character is), and reports `Cancelled` once it is down. Without it, the task ends at
/// once: an object in the hand stays there ([`super::Holding`]; the next task is planned from the
/// hand, and a relocation of the object puts it down), one not yet taken stays where it is, one
/// already put down stays on its target. When no route back is found, the object stays in the hand.
#[derive(EntityEvent, Clone, Copy, Debug)]
pub struct CancelTask {
    /// The character whose task ends.
    #[event_target]
    pub character: Entity,
    /// Which task (`None`: the current one).
    pub task: Option<TaskId>,
    /// Put a carried object back down before the task ends (see the type's docs).
    pub put_down: bool,
}

impl CancelTask {
    /// Cancels the task `character` runs now.
    pub fn current(character: Entity) -> Self {
        Self { character, task: None, put_down: false }
    }

    /// Cancels task `id` of `character`, running or queued.
    pub fn task(character: Entity, id: TaskId) -> Self {
        Self { character, task: Some(id), put_down: false }
    }

    /// Cancels the task `character` runs now; an object in its hand is first carried back and put
    /// down where it was taken from.
    pub fn put_down(character: Entity) -> Self {
        Self { character, task: None, put_down: true }
    }
}

/// Command: drop the tasks waiting in `character`'s queue (each reports [`TaskFailed`] with
/// `Cancelled`); the current task goes on.
#[derive(EntityEvent, Clone, Copy, Debug)]
pub struct ClearQueue {
    /// The character whose queue is cleared.
    #[event_target]
    pub character: Entity,
}

/// A task left the queue and is being planned (entity event on the character, and a message).
#[derive(Message, EntityEvent, Clone, Debug)]
pub struct TaskStarted {
    /// The character running it.
    #[event_target]
    pub character: Entity,
    /// The task.
    pub task: TaskId,
}

/// A task entered a new phase (entity event on the character, and a message).
#[derive(Message, EntityEvent, Clone, Debug)]
pub struct TaskProgress {
    /// The character running it.
    #[event_target]
    pub character: Entity,
    /// The task.
    pub task: TaskId,
    /// The phase it entered.
    pub phase: TaskPhase,
}

/// A task finished (entity event on the character, and a message).
#[derive(Message, EntityEvent, Clone, Debug)]
pub struct TaskCompleted {
    /// The character that ran it.
    #[event_target]
    pub character: Entity,
    /// The task.
    pub task: TaskId,
    /// The planned final pelvis position (world).
    pub planned_pelvis: Vec3,
}

/// A task ended without finishing: it could not be planned, was cancelled or replaced, or its
/// character or object went away (entity event on the character, and a message).
#[derive(Message, EntityEvent, Clone, Debug)]
pub struct TaskFailed {
    /// The character that ran it (it may have been despawned).
    #[event_target]
    pub character: Entity,
    /// The task.
    pub task: TaskId,
    /// Why.
    pub reason: TaskFailure,
}
