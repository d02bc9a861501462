//! Objects kept in the hand between tasks: a task that ends while its object is in the hand (a
//! plain cancel, a route that closed for good, a walk with the object) leaves it there, in a
//! [`Holding`], instead of dropping it or sending it back. Between tasks the object follows the hand
//! of whatever pose plays (the idle keeps the grasp's fingers closed); the next task is planned
//! from the hand ([`crate::task::TaskPlanner::plan_holding`]): a relocation of the held object
//! carries it to its target, a walk carries it along, anything needing the hand fails with
//! [`crate::task::TaskFailure::HandsFull`].
//!
//! The object stays [`Carried`] while held, so the scene keeps it at the place it was taken from;
//! a character despawned with an object in the hand leaves the object there.

use std::sync::Arc;

use bevy::prelude::*;

use super::active::{ActiveTask, TaskEnds};
use super::playback::world_pose;
use super::sampling::rig_grip;
use crate::grasp::ObjectPose;
use crate::plugin::scene::Carried;
use crate::plugin::{BoundRig, CurrentPose};
use crate::skeleton::{Hand, Pose, Skeleton};
use crate::task::HeldGrip;

use super::api::HosigCharacter;

/// An object a character holds between tasks (and during the next task, until it is put down).
/// Written by the plugin; read it to know what is in the hand. To put the object down, issue a
/// relocation of it ([`crate::task::Task::Relocate`]).
#[derive(Component, Clone, Debug, Reflect)]
#[reflect(Component, Debug)]
pub struct Holding {
    /// The held object.
    pub object: Entity,
    /// The hand that holds it.
    pub hand: Hand,
    /// How it sits in the hand and where it was taken from (`None` only for a `Holding` made by
    /// reflection, which holds nothing and is removed).
    #[reflect(ignore)]
    pub(crate) grip: Option<Arc<HeldGrip>>,
}

impl Holding {
    pub(super) fn new(object: Entity, grip: HeldGrip) -> Self {
        Self { object, hand: grip.rule.hand, grip: Some(Arc::new(grip)) }
    }

    /// How the object sits in the hand.
    pub fn grip(&self) -> Option<&HeldGrip> {
        self.grip.as_deref()
    }

    /// Where the object rested before it was taken (where it goes when its character vanishes).
    pub fn taken_from(&self) -> Option<ObjectPose> {
        self.grip.as_ref().map(|g| g.taken_from)
    }
}

/// The held object's world pose (base centre, rotation) for a character's world pose: at the rig's
/// hand when the character drives a rig, at the canonical wrist otherwise.
pub(super) fn held_object_pose(
    grip: &HeldGrip,
    pose: &Pose,
    y: f32,
    rig: Option<&BoundRig>,
    skeleton: &Skeleton,
) -> Option<(Vec3, Quat)> {
    let rule = &grip.rule;
    let wrist = rule.hand.wrist();
    let at = match rig {
        Some(rig) => {
            let (grip, hand) = rig_grip(&rig.retargeter, pose, y, wrist, rule.offset_position, rule.offset_rotation)?;
            (grip, (hand * rule.offset_rotation).normalize())
        }
        None => {
            let w = skeleton.forward_kinematics(pose);
            rule.in_hand((w.positions[wrist], w.rotations[wrist]))
        }
    };
    (at.0.is_finite() && at.1.is_finite()).then_some(at)
}

type Holders<'a> = (Entity, &'a Holding, &'a Transform, &'a CurrentPose, Option<&'a BoundRig>, Option<&'a ActiveTask>);

/// Puts each held object in its character's hand, unless a task moves it (between tasks, and during
/// a task planned while the scene did not have it, a level being rebuilt); forgets holdings whose
/// object is gone (despawned) and those made by reflection without a grip.
pub(super) fn hold_objects(
    mut ends: TaskEnds,
    holders: Query<Holders, With<HosigCharacter>>,
    carried: Query<(), With<Carried>>,
    mut skeleton: Local<Option<Skeleton>>,
) {
    let skeleton = skeleton.get_or_insert_with(Skeleton::canonical);
    for (character, holding, transform, current, rig, active) in &holders {
        let Some(grip) = holding.grip() else {
            ends.reports.commands.entity(character).remove::<Holding>();
            continue;
        };
        if ends.objects.get(holding.object).is_err() || !carried.contains(holding.object) {
            ends.registry.holding.remove(&character);
            ends.reports.commands.entity(character).remove::<Holding>();
            continue;
        }
        if active.is_some_and(|a| a.object.is_some_and(|(e, _, _)| e == holding.object)) {
            // The task's playback moves it.
            continue;
        }
        let pose = world_pose(transform, current);
        let Some((p, q)) = held_object_pose(grip, &pose, transform.translation.y, rig, skeleton) else { continue };
        if let Ok(mut t) = ends.objects.get_mut(holding.object) {
            t.translation = p;
            t.rotation = q;
        }
    }
}
