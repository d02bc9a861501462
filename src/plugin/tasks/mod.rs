//! Task commands for game code, run in the background ([`HosigTasksPlugin`]): planning and sampling
//! on the async compute pool, playback interpolated to the frame time, the object following its
//! track, root motion moving the character. Every way a task can end (done, failed, cancelled,
//! replaced, its object or character despawned) reports one result and drops its background work.
//!
//! The engine-free core does the work: [`crate::task::TaskPlanner`] plans, [`crate::task::TaskRunner`]
//! generates, [`crate::task::TaskTimeline`] holds the frames, splices re-plans and interpolates. These
//! systems only move data between the ECS and it.
//!
//! - [`api`]: what game code uses: [`HosigCharacter`], [`CharacterSettings`], the commands
//!   ([`IssueTask`], [`CancelTask`], [`ClearQueue`]), [`TaskQueue`], [`TaskStatus`] and the results.
//! - `report`: results sent both as entity events on the character and as messages.
//! - `active`: [`ActiveTask`], the per-character state of a running task, and how a task ends.
//! - `start`: commands in, tasks started and planned, despawned characters noticed.
//! - `routes`: route closures checked and re-planned around.
//! - `avoid`: characters walk around each other and [`HosigObstacle`]s (re-planned detours).
//! - `sampling`: the samplers stepped, earliest deadline first.
//! - `idle`: between tasks, motion generated from the current pose and looped ([`IdleMotion`]).
//! - `hold`: objects kept in the hand between tasks ([`Holding`]) and the next task planned from there.
//! - `playback`: frames played into [`super::CurrentPose`], the character's and the object's transforms.
//!
//! Route closures: when the obstacle map changes ([`super::SceneNav::revision`]: an object moved, added
//! or removed, the scene rebuilt) while a character walks (approaching or carrying), the route still
//! ahead is checked on the async pool ([`crate::task::first_blocked`]). When it is blocked the task
//! is re-planned from the pose a few frames ahead of playback ([`TaskSettings::replan_lead_frames`];
//! playback goes on up to there, and waits there if the new plan is not ready yet): a relocation
//! with the object in the hand goes on carrying it to the same place. When no route exists any more
//! the task fails with [`crate::task::TaskFailure::Unreachable`] (a carried object stays in the
//! hand, [`Holding`]).

mod active;
pub mod api;
mod avoid;
mod hold;
mod idle;
mod playback;
mod report;
mod routes;
mod sampling;
mod start;

use std::time::Duration;

use bevy::ecs::schedule::{InternedScheduleLabel, ScheduleLabel};
use bevy::prelude::*;

pub use active::ActiveTask;
pub use api::{
    CancelTask, CharacterSettings, ClearQueue, HosigCharacter, HosigTask, IssueTask, RootMotion, RootMotionMode,
    TaskCompleted, TaskFailed, TaskId, TaskProgress, TaskQueue, TaskStarted, TaskStatus,
};
pub use avoid::{Avoidance, BODY_RADIUS, CONTACT, HORIZON_S, HosigObstacle, YIELD_COOLDOWN_S};
pub use hold::Holding;
pub use idle::IdleMotion;
pub use start::LEVEL_WAIT_S;

use super::workers::{BackgroundPriority, HosigWorkers};
use super::{HosigPosePlugin, HosigSystems, configure_hosig_sets};
use crate::diffusion::sampler::GuidanceConfig;
use crate::task::TaskPlannerConfig;

/// Tasks for characters: planning, sampling, playback (adds [`HosigPosePlugin`] when missing).
pub struct HosigTasksPlugin {
    /// The schedule the task systems run in.
    pub schedule: InternedScheduleLabel,
    /// Sampling time per character per step, spent on the plugin's workers (ms).
    pub sampling_budget_ms: f32,
    /// The sampler's guidance (waypoints, hand anchors).
    pub guidance: GuidanceConfig,
    /// The task planner's settings (speeds, frame counts, grasp candidates, ...); per character,
    /// [`CharacterSettings`] overrides some of them.
    pub planner: TaskPlannerConfig,
    /// How far the plugin's own worker threads ([`HosigWorkers`]) are lowered, so that where cores
    /// are few they give way to the main thread whenever it wakes for a frame instead of holding its
    /// core for milliseconds (Linux; [`BackgroundPriority::Idle`] by default). Bevy's shared pools
    /// are never touched.
    pub background_priority: BackgroundPriority,
    /// Worker threads (`None`: a quarter of the cores, 1 to 4, as Bevy sizes its async compute pool).
    pub worker_threads: Option<usize>,
    /// How characters walk around each other and [`HosigObstacle`]s (see `avoid`).
    pub avoidance: Avoidance,
    /// Between tasks, characters stand with motion the model generates from their pose (`false`:
    /// they hold their last pose).
    pub idle_motion: bool,
}

impl Default for HosigTasksPlugin {
    fn default() -> Self {
        Self {
            schedule: Update.intern(),
            sampling_budget_ms: 6.0,
            guidance: GuidanceConfig::default(),
            planner: TaskPlannerConfig::default(),
            background_priority: BackgroundPriority::default(),
            worker_threads: None,
            avoidance: Avoidance::default(),
            idle_motion: true,
        }
    }
}

/// Settings the task systems read (from [`HosigTasksPlugin`]).
#[derive(Resource, Clone)]
pub struct TaskSettings {
    /// Sampling time per character per step.
    pub sampling_budget: Duration,
    /// The planner's settings, guidance included.
    pub planner: TaskPlannerConfig,
    /// A re-plan takes over this many frames after the frame playing when a closure is found, so
    /// playback goes on while the new plan is made.
    pub replan_lead_frames: usize,
    /// How characters walk around each other and [`HosigObstacle`]s.
    pub avoidance: Avoidance,
    /// Whether idle characters get generated motion ([`HosigTasksPlugin::idle_motion`]).
    pub idle_motion: bool,
}

/// Counters of the pipeline, for benchmarks and the debug view.
///
/// A segment switch is playback moving onto frames that the sampler appended after playback had
/// started (a new segment, or a re-plan's first frames); it was *ready* when those frames were
/// there before playback reached the end of the previous ones.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct HosigStats {
    /// Segment switches played.
    pub segment_switches: u64,
    /// Segment switches whose frames were there in time.
    pub segment_switches_ready: u64,
    /// Frames on which a character's playback waited for the sampler (or a re-plan).
    pub stalled_frames: u64,
    /// Route checks run after the obstacle map changed, and the re-plans they started.
    pub route_checks: u64,
    /// Re-plans started after a route closed.
    pub replans: u64,
    /// Re-plans started to walk around another body.
    pub avoidance_replans: u64,
    /// Tasks taken from a queue and planned.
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
            avoidance: self.avoidance,
            idle_motion: self.idle_motion,
        })
        .insert_resource(HosigWorkers::new(self.background_priority, self.worker_threads))
        .init_resource::<super::HosigModels>()
        .init_resource::<HosigStats>()
        .init_resource::<active::TaskRegistry>()
        .add_message::<TaskStarted>()
        .add_message::<TaskProgress>()
        .add_message::<TaskCompleted>()
        .add_message::<TaskFailed>()
        .register_type::<HosigCharacter>()
        .register_type::<TaskStatus>()
        .register_type::<CharacterSettings>()
        .register_type::<RootMotion>()
        .register_type::<RootMotionMode>()
        .register_type::<HosigObstacle>()
        .register_type::<Holding>()
        .register_type::<Avoidance>()
        .add_observer(start::on_issue_task)
        .add_observer(start::on_cancel_task)
        .add_observer(start::on_clear_queue)
        .add_observer(start::on_queue_removed);
        configure_hosig_sets(app, self.schedule);
        app.add_systems(
            self.schedule,
            (
                start::detect_despawned.in_set(HosigSystems::Perceive),
                (
                    start::fail_undrivable,
                    start::cancel_requested,
                    idle::start_idle,
                    idle::poll_idle,
                    start::start_tasks,
                    start::poll_planning,
                    routes::check_routes,
                    routes::poll_replans,
                    avoid::avoid_bodies,
                )
                    .chain()
                    .in_set(HosigSystems::Plan),
                sampling::step_sampling.in_set(HosigSystems::Sample),
                (
                    idle::play_idle,
                    playback::play_tasks,
                    hold::hold_objects,
                    idle::track_tasks,
                    playback::publish_status,
                )
                    .chain()
                    .in_set(HosigSystems::Apply),
            ),
        );
    }
}
