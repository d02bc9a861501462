//! Characters alive between tasks ([`crate::diffusion::idle`]): with no task and nothing queued, a
//! standing (or seated) motion is generated from the character's current pose on the plugin's
//! workers and then played in a loop; a task starts from whatever pose the loop shows, and a
//! cancelled walk ends in the model's own stop. A character never shows its bind pose: until it has
//! a pose of its own it stands.
//!
//! The idle moves the body in the character's model space only; its `Transform` stays where it is.

use bevy::prelude::*;
use bevy::tasks::Task;
use bevy::tasks::futures::check_ready;
use bevy::tasks::futures_lite::future::yield_now;

use super::TaskSettings;
use super::active::ActiveTask;
use super::api::{HosigCharacter, RootMotion, TaskQueue};
use super::hold::Holding;
use crate::diffusion::idle::{IDLE_FRAMES, IdleGenerator, idle_plan};
use crate::diffusion::sampler::SampleError;
use crate::motion::looping::LoopedClip;
use crate::plugin::{CurrentPose, HosigModels, HosigWorkers};
use crate::skeleton::{Skeleton, standing_pose};

/// Where a character's motion between tasks is (a component every [`HosigCharacter`] has).
#[derive(Component, Default)]
pub struct IdleMotion {
    state: IdleState,
    /// The floor velocity (world, m/s) of the last task frame played: how fast it was going.
    last_velocity: Vec2,
    /// Idle periods started, for the seeds.
    periods: u64,
}

#[derive(Default)]
enum IdleState {
    /// No idle yet (a task runs, or one just ended): the pose holds.
    #[default]
    Waiting,
    /// Being generated on the workers.
    Generating(Task<Result<LoopedClip, SampleError>>),
    /// Played in a loop from `time` seconds.
    Playing { clip: LoopedClip, time: f32 },
    /// The model failed on this pose (logged); the pose holds until the next task.
    Failed,
}

impl IdleMotion {
    /// Whether an idle loop is playing.
    pub fn is_playing(&self) -> bool {
        matches!(self.state, IdleState::Playing { .. })
    }

    /// Whether an idle is being generated.
    pub fn is_generating(&self) -> bool {
        matches!(self.state, IdleState::Generating(_))
    }
}

type IdleCharacters<'a> =
    (Entity, &'a mut IdleMotion, &'a mut CurrentPose, &'a TaskQueue, &'a Transform, Option<&'a Holding>);

/// Starts an idle for each character with no task and nothing queued; stands characters that have
/// no pose yet. A character holding an object keeps the grasp's fingers closed on it.
pub(super) fn start_idle(
    settings: Res<TaskSettings>,
    models: Res<HosigModels>,
    workers: Res<HosigWorkers>,
    mut characters: Query<IdleCharacters, (With<HosigCharacter>, Without<ActiveTask>)>,
) {
    for (e, mut idle, mut current, queue, transform, holding) in &mut characters {
        if current.0.is_none() {
            current.0 = Some(standing_pose(&Skeleton::canonical()));
        }
        if !settings.idle_motion || !queue.tasks.is_empty() || !matches!(idle.state, IdleState::Waiting) {
            continue;
        }
        let Some(model) = models.motion.ready() else { continue };
        let start = current.0.clone().expect("set above");
        // The last task velocity, into model space (the character faces its +Z).
        let v = transform.rotation.inverse() * Vec3::new(idle.last_velocity.x, 0.0, idle.last_velocity.y);
        let seed = e.to_bits() ^ idle.periods.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut plan = idle_plan(&start, Vec2::new(v.x, v.z), seed, settings.planner.guidance.clone());
        if let Some(grip) = holding.and_then(Holding::grip) {
            plan.finger_holds.push(grip.finger_hold(IDLE_FRAMES));
        }
        idle.periods += 1;
        idle.last_velocity = Vec2::ZERO;
        idle.state = IdleState::Generating(workers.spawn(async move {
            let mut generator = IdleGenerator::new(model, plan)?;
            // One denoising step per poll: a task that starts meanwhile drops this future, and the
            // work stops at the next step instead of running to the end.
            while !generator.step()? {
                yield_now().await;
            }
            generator.finish()
        }));
    }
}

/// Takes finished idle generations.
pub(super) fn poll_idle(mut characters: Query<(Entity, &mut IdleMotion), Without<ActiveTask>>) {
    for (e, mut idle) in &mut characters {
        let IdleState::Generating(task) = &mut idle.state else { continue };
        let Some(result) = check_ready(task) else { continue };
        idle.state = match result {
            Ok(clip) => IdleState::Playing { clip, time: 0.0 },
            Err(err) => {
                warn!("bevy_hosig: no idle motion for {e}: {err}");
                IdleState::Failed
            }
        };
    }
}

/// Plays the idle loops into [`CurrentPose`].
pub(super) fn play_idle(
    time: Res<Time>,
    mut characters: Query<(&mut IdleMotion, &mut CurrentPose), Without<ActiveTask>>,
) {
    for (mut idle, mut current) in &mut characters {
        let IdleState::Playing { clip, time: t } = &mut idle.state else { continue };
        *t += time.delta_secs();
        current.0 = Some(clip.sample(*t));
    }
}

/// While a task runs: any idle is dropped (its generation with it) and the task's velocity kept for
/// the stop that follows it.
pub(super) fn track_tasks(mut characters: Query<(&mut IdleMotion, &RootMotion), With<ActiveTask>>) {
    for (mut idle, motion) in &mut characters {
        let idle = idle.bypass_change_detection();
        if !matches!(idle.state, IdleState::Waiting) {
            idle.state = IdleState::Waiting;
        }
        idle.last_velocity = Vec2::new(motion.velocity.x, motion.velocity.z);
    }
}
