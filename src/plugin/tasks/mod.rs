//! Task commands for game code, run in the background ([`HosigTasksPlugin`]): planning and sampling
//! on the async compute pool, playback interpolated to the frame time, the object following its
//! track, root motion moving the character. Every way a task can end (done, failed, cancelled,
//! replaced, its object or character despawned) reports one message and drops its background work.
//!
//! The engine-free core does the work: [`crate::task::TaskPlanner`] plans, [`crate::task::TaskRunner`]
//! generates, [`crate::task::TaskTimeline`] holds the frames, splices re-plans and interpolates. These
//! systems only move data between the ECS and it.
//!
//! - [`api`]: what game code uses: [`HosigCharacter`], [`IssueTask`], [`CancelTask`], [`TaskQueue`],
//!   the messages.
//! - `active`: [`ActiveTask`], the per-character state of a running task, and how a task ends.
//! - `start`: commands in, tasks started and planned, despawned characters noticed.
//! - `routes`: route closures checked and re-planned around.
//! - `sampling`: the samplers stepped, earliest deadline first.
//! - `playback`: frames played into [`super::CurrentPose`], the character's and the object's transforms.
//!
//! Route closures: when the obstacle map changes ([`super::SceneNav::revision`]: an object moved, added
//! or removed, the scene rebuilt) while a character walks (approaching or carrying), the route still
//! ahead is checked on the async pool ([`crate::task::first_blocked`]). When it is blocked the task
//! is re-planned from the pose a few frames ahead of playback ([`TaskSettings::replan_lead_frames`];
//! playback goes on up to there, and waits there if the new plan is not ready yet): a relocation
//! with the object in the hand goes on carrying it to the same place. When no route exists any more
//! the task fails with [`crate::task::TaskFailure::Unreachable`].

mod active;
pub mod api;
mod playback;
mod routes;
mod sampling;
mod start;

use std::time::Duration;

use bevy::ecs::schedule::{InternedScheduleLabel, ScheduleLabel};
use bevy::prelude::*;

pub use active::ActiveTask;
pub use api::{
    CancelTask, HosigCharacter, HosigTask, IssueTask, TaskCompleted, TaskFailed, TaskId, TaskProgress, TaskQueue,
    TaskStarted,
};

use super::priority::BackgroundPriority;
use super::{HosigPosePlugin, HosigSystems, configure_hosig_sets};
use crate::diffusion::sampler::GuidanceConfig;
use crate::task::TaskPlannerConfig;

/// Tasks for characters: planning, sampling, playback (adds [`HosigPosePlugin`] when missing).
pub struct HosigTasksPlugin {
    pub schedule: InternedScheduleLabel,
    /// Sampling time per character per frame, spent on the async compute pool (ms).
    pub sampling_budget_ms: f32,
    pub guidance: GuidanceConfig,
    pub planner: TaskPlannerConfig,
    /// How far the async compute threads running the plugin's background work are lowered, so that
    /// where cores are few they give way to the main thread whenever it wakes for a frame instead
    /// of holding its core for milliseconds (Linux; [`BackgroundPriority::Idle`] by default). Inserted
    /// as a resource, which the scene plugin's background work reads too.
    pub background_priority: BackgroundPriority,
}

impl Default for HosigTasksPlugin {
    fn default() -> Self {
        Self {
            schedule: Update.intern(),
            sampling_budget_ms: 6.0,
            guidance: GuidanceConfig::default(),
            planner: TaskPlannerConfig::default(),
            background_priority: BackgroundPriority::default(),
        }
    }
}

/// Settings the task systems read (from [`HosigTasksPlugin`]).
#[derive(Resource, Clone)]
pub struct TaskSettings {
    pub sampling_budget: Duration,
    /// The planner's settings, guidance included.
    pub planner: TaskPlannerConfig,
    /// A re-plan takes over this many frames after the frame playing when a closure is found, so
    /// playback goes on while the new plan is made.
    pub replan_lead_frames: usize,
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

impl Plugin for HosigTasksPlugin {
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
        app.insert_resource(TaskSettings {
            sampling_budget: Duration::from_secs_f32(self.sampling_budget_ms.max(0.1) / 1e3),
            planner,
            replan_lead_frames: 10,
        })
        .insert_resource(self.background_priority)
        .init_resource::<super::HosigModels>()
        .init_resource::<HosigStats>()
        .init_resource::<active::TaskRegistry>()
        .add_message::<TaskStarted>()
        .add_message::<TaskProgress>()
        .add_message::<TaskCompleted>()
        .add_message::<TaskFailed>()
        .add_observer(start::on_issue_task)
        .add_observer(start::on_cancel_task);
        configure_hosig_sets(app, self.schedule);
        app.add_systems(
            self.schedule,
            (
                start::detect_despawned.in_set(HosigSystems::Perceive),
                (
                    start::cancel_requested,
                    start::start_tasks,
                    start::poll_planning,
                    routes::check_routes,
                    routes::poll_replans,
                )
                    .chain()
                    .in_set(HosigSystems::Plan),
                sampling::step_sampling.in_set(HosigSystems::Sample),
                playback::play_tasks.in_set(HosigSystems::Apply),
            ),
        );
    }
}
