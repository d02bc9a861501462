//! What game code uses to give characters tasks and hear how they went.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};

use bevy::prelude::*;

use crate::task::{Task, TaskFailure, TaskPhase};

/// A character that takes tasks. Its `Transform` is moved by root motion (world space, no parent).
#[derive(Component, Clone, Debug, Default)]
#[require(super::super::HosigRig, super::super::CurrentPose, TaskQueue, Transform)]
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

/// A task as game code gives it: the engine-free [`Task`] with its object named by entity.
pub type HosigTask = Task<Entity>;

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
