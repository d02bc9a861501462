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

/// Triggers `ev` on its character and writes it as a message.
fn both<E>(commands: &mut Commands, messages: &mut MessageWriter<E>, ev: E)
where
    E: Message + EntityEvent + Clone,
    for<'t> E::Trigger<'t>: Default,
{
    commands.trigger(ev.clone());
    messages.write(ev);
}

impl TaskReports<'_, '_> {
    pub fn started(&mut self, ev: TaskStarted) {
        both(&mut self.commands, &mut self.started, ev);
    }

    pub fn progress(&mut self, ev: TaskProgress) {
        both(&mut self.commands, &mut self.progress, ev);
    }

    pub fn completed(&mut self, ev: TaskCompleted) {
        both(&mut self.commands, &mut self.completed, ev);
    }

    pub fn failed(&mut self, ev: TaskFailed) {
        both(&mut self.commands, &mut self.failed, ev);
    }
}
