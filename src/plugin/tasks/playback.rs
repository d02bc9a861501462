//! Frames played into [`CurrentPose`]: the character's transform from the pose's root (root
//! motion), the object's transform from its track, progress and completion.

use bevy::prelude::*;

use super::HosigStats;
use super::active::{ActiveTask, TaskEnds};
use super::api::{HosigCharacter, TaskProgress};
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

type PlayingCharacters<'a> = (Entity, &'a mut ActiveTask, &'a mut Transform, &'a mut CurrentPose);

pub(super) fn play_tasks(
    mut ends: TaskEnds,
    mut stats: ResMut<HosigStats>,
    time: Res<Time>,
    mut characters: Query<PlayingCharacters, With<HosigCharacter>>,
    mut progress: MessageWriter<TaskProgress>,
) {
    for (e, mut active, mut transform, mut current) in &mut characters {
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
        transform.translation = root.translation;
        transform.rotation = root.rotation;
        current.0 = Some(local);
        if let (Some((obj, _, _)), Some((p, q))) = (active.object, frame.object)
            && let Ok(mut ot) = ends.objects.get_mut(obj)
        {
            ot.translation = p;
            ot.rotation = q;
        }
        if frame.phase != active.phase && frame.phase != TaskPhase::Done {
            active.phase = frame.phase;
            progress.write(TaskProgress { character: e, task: active.id, phase: frame.phase });
        }
        if frame.finished {
            ends.end(e, active, Ok(()));
        }
    }
}
