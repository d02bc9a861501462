//! Frames played into [`CurrentPose`]: the character's transform from the pose's root (root
//! motion), the object's transform from its track, progress and completion.

use bevy::prelude::*;

use super::HosigStats;
use super::active::{ActiveTask, TaskEnds};
use super::api::{HosigCharacter, RootMotion, RootMotionMode, TaskProgress, TaskQueue, TaskStatus};
use crate::plugin::CurrentPose;
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{PELVIS, Pose, Skeleton, standing_pose};
use crate::task::{TaskFailure, TaskPhase};

/// Splits a world pose into the character's transform (floor position at height `y`, heading) and
/// the model-space pose under it.
pub(super) fn pose_to_transform(world: &Pose, y: f32) -> (Transform, Pose) {
    let yaw = heading_of(world.local_rotations[PELVIS]);
    let t = Transform::from_translation(Vec3::new(world.root_translation.x, y, world.root_translation.z))
        .with_rotation(Quat::from_rotation_y(yaw));
    let inv = Quat::from_rotation_y(-yaw);
    let mut local = world.clone();
    local.root_translation = inv * (world.root_translation - t.translation);
    local.local_rotations[PELVIS] = (inv * world.local_rotations[PELVIS]).normalize();
    (t, local)
}

/// The world pose of a character: its transform applied to its current model-space pose (standing
/// when it has none yet).
pub(super) fn world_pose(t: &Transform, current: &CurrentPose) -> Pose {
    let mut pose = current.0.clone().unwrap_or_else(|| standing_pose(&Skeleton::canonical()));
    let yaw = heading_of(t.rotation);
    let q = Quat::from_rotation_y(yaw);
    pose.root_translation = t.translation + q * pose.root_translation;
    pose.local_rotations[PELVIS] = (q * pose.local_rotations[PELVIS]).normalize();
    pose
}

type PlayingCharacters<'a> = (
    Entity,
    &'a mut ActiveTask,
    &'a mut Transform,
    &'a mut CurrentPose,
    &'a mut RootMotion,
    Option<&'a RootMotionMode>,
);

pub(super) fn play_tasks(
    mut ends: TaskEnds,
    mut stats: ResMut<HosigStats>,
    time: Res<Time>,
    mut characters: Query<PlayingCharacters, With<HosigCharacter>>,
) {
    for (e, mut active, mut transform, mut current, mut motion, mode) in &mut characters {
        let active = &mut *active;
        if let Some((obj, _, _)) = active.object
            && ends.objects.get(obj).is_err()
        {
            let reason = TaskFailure::ObjectMissing(format!("object {obj} was despawned"));
            ends.end(e, active, Err(reason));
            continue;
        }
        let replanning = active.is_replanning();
        let Some(frame) = active.timeline.advance(time.delta_secs(), replanning) else { continue };
        stats.stalled_frames += u64::from(frame.stalled);
        stats.segment_switches += frame.segment_switches;
        stats.segment_switches_ready += frame.segment_switches_ready;
        let (root, local) = pose_to_transform(&frame.pose, transform.translation.y);
        let dt = time.delta_secs();
        let first = motion.planned == Transform::default();
        let (delta, yaw_delta) = if first {
            (Vec3::ZERO, 0.0)
        } else {
            let d = root.translation - motion.planned.translation;
            (Vec3::new(d.x, 0.0, d.z), heading_of(root.rotation * motion.planned.rotation.inverse()))
        };
        *motion =
            RootMotion { delta, yaw_delta, velocity: if dt > 0.0 { delta / dt } else { Vec3::ZERO }, planned: root };
        if mode.copied().unwrap_or_default() == RootMotionMode::Transform {
            transform.translation = root.translation;
            transform.rotation = root.rotation;
        }
        current.0 = Some(local);
        if let (Some((obj, _, _)), Some((p, q))) = (active.object, frame.object)
            && let Ok(mut ot) = ends.objects.get_mut(obj)
        {
            // The object is planned in the plan's world; it goes where the body actually is (the
            // identity when the plugin moves the transform).
            let to_actual = Transform::from_isometry(transform.to_isometry() * root.to_isometry().inverse());
            ot.translation = to_actual.transform_point(p);
            ot.rotation = (to_actual.rotation * q).normalize();
        }
        if frame.phase != active.phase && frame.phase != TaskPhase::Done {
            active.phase = frame.phase;
            ends.reports.progress(TaskProgress { character: e, task: active.id, phase: frame.phase });
        }
        if frame.finished {
            // A task cancelled with `put_down` has put its object back: it was still cancelled.
            let result = if active.putting_back { Err(TaskFailure::Cancelled) } else { Ok(()) };
            ends.end(e, active, result);
        }
    }
}

/// Keeps each character's [`TaskStatus`] in step with its task and queue, and its [`RootMotion`] at
/// rest when no task runs (written only when they change, so change detection means something).
pub(super) fn publish_status(
    mut characters: Query<(&mut TaskStatus, &mut RootMotion, &TaskQueue, Option<&ActiveTask>)>,
) {
    for (mut status, mut motion, queue, active) in &mut characters {
        // At rest once idle; the last frame's motion stays for one frame, for the controller.
        if active.is_none() && !motion.is_changed() {
            motion.set_if_neq(RootMotion::default());
        }
        let now = match active {
            Some(a) => TaskStatus {
                current: Some(a.id),
                phase: Some(a.phase),
                progress: if a.timeline.total_frames > 0 {
                    (a.current_frame() as f32 / a.timeline.total_frames as f32).clamp(0.0, 1.0)
                } else {
                    0.0
                },
                queued: queue.tasks.len(),
            },
            None => TaskStatus { queued: queue.tasks.len(), ..Default::default() },
        };
        status.set_if_neq(now);
    }
}
