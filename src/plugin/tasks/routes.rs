//! Route closures: the route still ahead checked when the obstacle map changes, re-planned around.

use std::sync::Arc;

use bevy::prelude::*;
use bevy::tasks::futures::check_ready;

use super::active::{ActiveTask, Planned, Replan, TaskEnds};
use super::{HosigStats, TaskSettings};
use crate::diffusion::sampler::ScoMoGen;
use crate::grasp::ObjectPose;
use crate::plugin::HosigModels;
use crate::plugin::HosigWorkers;
use crate::plugin::scene::SceneNav;
use crate::task::{TaskFailure, TaskPhase, TaskPlan, TaskPlanner, TaskRunner, first_blocked, route_samples};

/// Whether the phase at a frame walks a route (the only time a closure is acted on).
pub(super) fn walking(phase: TaskPhase) -> bool {
    matches!(phase, TaskPhase::Approaching | TaskPhase::Carrying)
}

/// When the obstacle map changed (an object moved, a scene rebuilt), checks on the async pool
/// whether the route still ahead is open; when it is not, re-plans from the pose a few frames
/// ahead of playback (the frames up to there keep playing while the new plan is made).
pub(super) fn check_routes(
    settings: Res<TaskSettings>,
    workers: Res<HosigWorkers>,
    models: Res<HosigModels>,
    mut stats: ResMut<HosigStats>,
    scenes: Query<&SceneNav>,
    mut tasks: Query<(Entity, &mut ActiveTask)>,
) {
    let Some(scene) = scenes.iter().next() else { return };
    let pool = &*workers;
    for (character, mut active) in &mut tasks {
        let active = &mut *active;
        if active.timeline.plan.is_none() || active.replan.is_some() || active.timeline.frames.is_empty() {
            continue;
        }
        let now = active.current_frame();
        if !walking(active.timeline.phase_at(now)) {
            // Checked once walking resumes (a route may close while the character grasps).
            continue;
        }
        if active.check.is_none() && active.checked_revision != Some(scene.revision) {
            let (nav, route) = (Arc::clone(&scene.nav), Arc::clone(&active.route));
            let task = pool.spawn(async move {
                let nav = nav.read().ok()?;
                first_blocked(&route, nav.map(), now)
            });
            active.check = Some((scene.revision, task));
            active.checked_revision = Some(scene.revision);
            stats.route_checks += 1;
        }
        let Some((revision, task)) = active.check.as_mut() else { continue };
        let Some(blocked) = check_ready(task) else { continue };
        let revision = *revision;
        active.check = None;
        let (Some(blocked), Some(model), Some(old)) = (blocked, models.motion.ready(), active.timeline.plan.clone())
        else {
            continue;
        };
        // The switch frame: ahead of playback, within the frames of the current plan that are ready.
        let Some(after) = active.timeline.replan_frame(settings.replan_lead_frames) else {
            // The current plan has no frames yet: check again once it has.
            active.checked_revision = None;
            continue;
        };
        debug!(
            "bevy_hosig: the route of {character} is blocked at ({:.2}, {:.2}): re-planning from frame {after}",
            blocked.position.x, blocked.position.y
        );
        let planner = TaskPlanner { config: active.config.clone(), sgap: models.sgap.ready(), avoid: Vec::new() };
        start_replan(active, scene, ReplanJob { after, revision, planner, model, old, put_back: false }, pool);
        stats.replans += 1;
    }
}

/// What a re-plan needs besides the task: where it switches, on which map, how it plans.
pub(super) struct ReplanJob {
    /// The task frame after which the new plan's frames follow.
    pub after: usize,
    /// The scene revision it plans on.
    pub revision: u64,
    pub planner: TaskPlanner,
    pub model: Arc<ScoMoGen>,
    /// The plan the task follows now.
    pub old: Arc<TaskPlan>,
    /// Plan putting the object back where it was taken from ([`TaskPlanner::put_back`]) instead of
    /// the rest of the task.
    pub put_back: bool,
}

/// Re-plans `active` from task frame `job.after` (the frames up to there keep playing; playback
/// waits there if the new plan is late) on the workers.
pub(super) fn start_replan(active: &mut ActiveTask, scene: &SceneNav, job: ReplanJob, pool: &HosigWorkers) {
    let ReplanJob { after, revision, planner, model, old, put_back } = job;
    let local = after - active.timeline.plan_offset;
    let object_id = active.object.and_then(|(e, _, _)| scene.objects.get(&e).copied());
    if let (Some(o), Some(id)) = (active.object.as_mut(), object_id) {
        o.1 = id;
    }
    // The old plan's sampling stops (dropping its task cancels it) and its frames past the
    // switch are dropped: the new plan continues from the switch frame's pose.
    active.slot = None;
    let (start, object_now) = active.timeline.splice_after(after);
    let object_now = object_now.unwrap_or_else(|| active.object.map_or(ObjectPose::new(Vec3::ZERO, 0.0), |o| o.2));
    // Where the object rested before it was taken: a put-back carries it there.
    let back_to = active.object.map_or(object_now, |o| o.2);
    let nav = Arc::clone(&scene.nav);
    let core = old.task.clone();
    let task = pool.spawn(async move {
        let nav = nav.read().map_err(|_| TaskFailure::NoScene("the scene lock was poisoned".into()))?;
        let plan = if put_back {
            planner.put_back(&nav, &start, &old, local, object_id, object_now, back_to)?
        } else {
            planner.replan(&nav, &start, &old, local, object_id, object_now)?
        };
        let route = route_samples(&plan, nav.map(), after + 1).into();
        let mut runner = TaskRunner::new(core, start);
        runner.start_plan(plan.clone(), model)?;
        Ok(Planned { runner: Box::new(runner), plan: Arc::new(plan), route })
    });
    active.replan = Some(Replan { after, revision, task });
    active.replans += 1;
}

/// Adopts finished re-plans; when no route exists any more the task fails (unreachable), with a
/// carried object kept in the hand ([`super::hold`]).
pub(super) fn poll_replans(mut ends: TaskEnds, mut tasks: Query<(Entity, &mut ActiveTask)>) {
    for (e, mut active) in &mut tasks {
        let Some(replan) = active.replan.as_mut() else { continue };
        let Some(result) = check_ready(&mut replan.task) else { continue };
        let (after, revision) = (replan.after, replan.revision);
        active.replan = None;
        match result {
            Ok(planned) => {
                active.adopt(planned, after + 1);
                // The new route was planned on the map of `revision` or later.
                active.checked_revision = Some(revision);
            }
            Err(reason) if active.putting_back => {
                // No way back (the stance became unreachable): the cancel ends here, with the
                // object still in the hand.
                warn!("bevy_hosig: {e} cannot put its object back ({reason}); it keeps it in the hand");
                ends.end(e, &active, Err(TaskFailure::Cancelled));
            }
            Err(reason) => ends.end(e, &active, Err(reason)),
        }
    }
}
