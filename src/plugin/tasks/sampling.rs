//! The samplers stepped on the async compute pool, earliest deadline first.

use bevy::prelude::*;
use bevy::tasks::futures::check_ready;

use super::TaskSettings;
use super::active::{ActiveTask, Slot, TaskEnds};
use super::api::HosigCharacter;
use super::playback::pose_to_transform;
use crate::plugin::BoundRig;
use crate::plugin::HosigWorkers;
use crate::rig::Retargeter;
use crate::skeleton::Pose;
use crate::task::{HeldObject, earliest_deadline_first};

/// Advances the samplers on the async compute pool, earliest deadline first: at most two steps per
/// pool thread are in flight, and the runners whose playback will run out of frames soonest step
/// first ([`earliest_deadline_first`]). Finished steps hand their new frames to the timeline.
pub(super) fn step_sampling(
    mut ends: TaskEnds,
    (settings, workers): (Res<TaskSettings>, Res<HosigWorkers>),
    mut tasks: Query<(Entity, &mut ActiveTask)>,
    rigs: Query<(&BoundRig, &Transform), With<HosigCharacter>>,
    mut waiting: Local<Vec<(f32, Entity)>>,
) {
    let pool = &*workers;
    let mut in_flight = 0usize;
    waiting.clear();
    for (e, mut active) in &mut tasks {
        let active = &mut *active;
        if let Some(Slot::Stepping(bg)) = active.slot.as_mut() {
            let Some((runner, result)) = check_ready(bg) else {
                in_flight += 1;
                continue;
            };
            let first = active.timeline.append_from(&runner);
            // The track holds the object at the canonical wrist; a rig's hand is elsewhere.
            if let (Ok((rig, transform)), Some(rule)) = (rigs.get(e), runner.plan_ref().and_then(|p| p.object.as_ref()))
            {
                let hand = rule.hand.wrist();
                let (offset_position, offset_rotation) = (rule.offset_position, rule.offset_rotation);
                let y = transform.translation.y;
                let grip = |pose: &Pose| rig_grip(&rig.retargeter, pose, y, hand, offset_position, offset_rotation);
                let t = &mut active.timeline;
                HeldObject { rule }.apply(&t.frames, t.plan_offset, first, &mut t.object_poses, grip);
            }
            match result {
                Ok(done) => {
                    active.timeline.generation_done = done;
                    active.slot = Some(Slot::Ready(runner));
                }
                Err(reason) => {
                    active.slot = None;
                    ends.end(e, active, Err(reason));
                    continue;
                }
            }
        }
        if let Some(Slot::Ready(runner)) = &active.slot
            && !runner.is_finished()
        {
            waiting.push((active.timeline.lead_s(), e));
        }
    }
    // Two per thread: when a step ends the next is already queued, so no thread idles until the
    // next frame spawns more.
    let free = (2 * pool.threads().max(1)).saturating_sub(in_flight);
    let budget = settings.sampling_budget;
    for e in earliest_deadline_first(&mut waiting, free) {
        let Ok((_, mut active)) = tasks.get_mut(e) else { continue };
        if let Some(Slot::Ready(mut runner)) = active.slot.take() {
            active.slot = Some(Slot::Stepping(pool.spawn(async move {
                let r = runner.step_for(budget);
                (runner, r)
            })));
        }
    }
}

/// The rig's grip point for the track rule's offset and its hand rotation (world) at a canonical
/// world pose, in the retargeted pose the pose pipeline writes onto the joints; the character's
/// transform is split from the pose as playback splits it.
pub(super) fn rig_grip(
    retargeter: &Retargeter,
    pose: &Pose,
    y: f32,
    wrist: usize,
    offset_position: Vec3,
    offset_rotation: Quat,
) -> Option<(Vec3, Quat)> {
    let (root, model) = pose_to_transform(pose, y);
    let rig_pose = retargeter.retarget(&model);
    let hand = retargeter.joint_frame(&rig_pose, wrist)?;
    let (grip, _) = hand.place(offset_position, offset_rotation);
    Some((root.transform_point(grip), (root.rotation * hand.rotation).normalize()))
}
