//! How results reach the game: each one is triggered as an entity event on its character (for
//! per-character observers) and written as a message (for global listeners), in one place.

use bevy::ecs::system::SystemParam;
use bevy::prelude::*;

use super::api::{TaskCompleted, TaskFailed, TaskProgress, TaskStarted};

/// Writes task results both ways. Its `commands` serve the system's other commands too.
#[derive(SystemParam)]
pub(super) struct TaskReports<'w, 's> {
    pub commands: Commands<'w, 's>,
    started: MessageWriter<'w, TaskStarted>,
    progress: MessageWriter<'w, TaskProgress>,
    completed: MessageWriter<'w, TaskCompleted>,
    failed: MessageWriter<'w, TaskFailed>,
}

impl TaskReports<'_, '_> {
    pub fn started(&mut self, ev: TaskStarted) {
        self.commands.trigger(ev.clone());
        self.started.write(ev);
    }

    pub fn progress(&mut self, ev: TaskProgress) {
        self.commands.trigger(ev.clone());
        self.progress.write(ev);
    }

    pub fn completed(&mut self, ev: TaskCompleted) {
        self.commands.trigger(ev.clone());
        self.completed.write(ev);
    }

    pub fn failed(&mut self, ev: TaskFailed) {
        self.commands.trigger(ev.clone());
        self.failed.write(ev);
    }
}
