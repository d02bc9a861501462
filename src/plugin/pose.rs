//! Pose playback and application ([`HosigPosePlugin`]): binds a spawned skinned character to a
//! [`Retargeter`], advances clip playback into [`CurrentPose`] and writes the joint transforms.
//!
//! Joint transforms are written in `PostUpdate` after [`AnimationSystems`] (so our poses win over
//! any `AnimationPlayer`) and before [`TransformSystems::Propagate`] (so they render this frame).

use std::sync::Arc;

use bevy::app::AnimationSystems;
use bevy::ecs::relationship::Relationship;
use bevy::math::Affine3A;
use bevy::mesh::skinning::SkinnedMesh;
use bevy::prelude::*;
use bevy::transform::TransformSystems;

use crate::motion::MotionClip;
use crate::rig::{Retargeter, RigMap, RigSkeleton};
use crate::skeleton::Pose;

/// The system sets of the pose pipeline, chained in this order.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PoseSystems {
    /// Finds the joints of newly spawned characters and builds their retargeters.
    Bind,
    /// Advances pose streams (clip playback) into [`CurrentPose`].
    Advance,
    /// Retargets [`CurrentPose`] and writes the joint transforms.
    Apply,
}

/// Registers pose playback and application (part of [`super::HosigPlugins`]; usable alone to play
/// clips).
#[derive(Default)]
pub struct HosigPosePlugin;

impl Plugin for HosigPosePlugin {
    fn build(&self, app: &mut App) {
        app.configure_sets(
            PostUpdate,
            (PoseSystems::Bind, PoseSystems::Advance, PoseSystems::Apply)
                .chain()
                .after(AnimationSystems)
                .before(TransformSystems::Propagate),
        )
        .add_systems(
            PostUpdate,
            (
                bind_rigs.in_set(PoseSystems::Bind),
                advance_playback.in_set(PoseSystems::Advance),
                apply_poses.in_set(PoseSystems::Apply),
            ),
        );
    }
}

/// Marks a character whose skinned descendants should be driven by canonical poses. `map: None`
/// picks the built-in joint-name map (ours, Rigify, Mixamo) that fits best.
#[derive(Component, Clone, Debug, Default)]
#[require(CurrentPose)]
pub struct HosigRig {
    pub map: Option<RigMap>,
}

/// The canonical pose to show this frame (written by playback or by the motion sampler).
#[derive(Component, Clone, Debug, Default)]
pub struct CurrentPose(pub Option<Pose>);

/// A rig that has been bound: its joint entities (in [`RigSkeleton`] order) and its retargeter
/// (driving the rig facing the character's +Z, [`Retargeter::face_forward`]).
#[derive(Component)]
pub struct BoundRig {
    pub joints: Vec<Entity>,
    pub retargeter: Retargeter,
}

/// Why a character could not be bound (shown once in the log, kept for debug views).
#[derive(Component, Debug, Clone)]
pub struct RigBindError(pub String);

/// Plays a clip in a loop (or once) on a [`HosigRig`] character. When looping, each pass starts
/// where the previous one ended on the floor, so a walk keeps walking instead of jumping back.
#[derive(Component, Clone, Debug)]
pub struct PosePlayback {
    pub clip: Arc<MotionClip>,
    /// Seconds into the clip.
    pub time: f32,
    pub speed: f32,
    pub looping: bool,
    /// Planar offset accumulated over completed loops.
    pub loop_offset: Vec3,
}

impl PosePlayback {
    pub fn looping(clip: Arc<MotionClip>) -> Self {
        Self { clip, time: 0.0, speed: 1.0, looping: true, loop_offset: Vec3::ZERO }
    }

    pub fn once(clip: Arc<MotionClip>) -> Self {
        Self { looping: false, ..Self::looping(clip) }
    }
}

/// Rigs not bound yet (and not failed).
type Unbound = (Without<BoundRig>, Without<RigBindError>);

fn bind_rigs(
    mut commands: Commands,
    rigs: Query<(Entity, &HosigRig), Unbound>,
    children: Query<&Children>,
    skinned: Query<&SkinnedMesh>,
    parents: Query<&ChildOf>,
    transforms: Query<&Transform>,
    names: Query<&Name>,
) {
    for (character, rig) in &rigs {
        // Wait until the scene has spawned a skinned mesh below the character.
        let Some(skin) = children.iter_descendants(character).find_map(|e| skinned.get(e).ok()) else {
            continue;
        };
        match bind_one(character, rig, skin, &parents, &transforms, &names) {
            Ok(bound) => {
                commands.entity(character).insert(bound);
            }
            Err(message) => {
                warn!("bevy_hosig: cannot drive character {character}: {message}");
                commands.entity(character).insert(RigBindError(message));
            }
        }
    }
}

fn bind_one(
    character: Entity,
    rig: &HosigRig,
    skin: &SkinnedMesh,
    parents: &Query<&ChildOf>,
    transforms: &Query<&Transform>,
    names: &Query<&Name>,
) -> Result<BoundRig, String> {
    let depth = |mut e: Entity| {
        let mut d = 0usize;
        while let Ok(p) = parents.get(e) {
            e = p.get();
            d += 1;
            if d > 10_000 {
                break;
            }
        }
        d
    };
    let mut joints = skin.joints.clone();
    joints.sort_by_key(|&e| depth(e));
    let mut skeleton =
        RigSkeleton { names: vec![], parents: vec![], rest_local: vec![], root_parent: Affine3A::IDENTITY };
    // Model space = the character entity's local space: the transforms between it and a joint.
    let to_model = |mut e: Entity| {
        let mut m = Affine3A::IDENTITY;
        while e != character {
            let t = transforms.get(e).map_err(|_| format!("joint ancestor {e} has no Transform"))?;
            m = t.compute_affine() * m;
            e = parents.get(e).map_err(|_| "joint is not below the character".to_string())?.get();
        }
        Ok::<Affine3A, String>(m)
    };
    let top_parent = parents.get(joints[0]).map_err(|_| "the skeleton has no parent".to_string())?.get();
    skeleton.root_parent = to_model(top_parent)?;
    let inv = skeleton.root_parent.inverse();
    for &j in &joints {
        skeleton.names.push(names.get(j).map(|n| n.as_str().to_string()).unwrap_or_default());
        let parent = parents.get(j).ok().and_then(|p| joints.iter().position(|&o| o == p.get()));
        let t = transforms.get(j).map_err(|_| format!("joint {j} has no Transform"))?;
        skeleton.parents.push(parent);
        match parent {
            Some(_) => skeleton.rest_local.push((t.translation, t.rotation, t.scale)),
            None => {
                let (s, r, tr) = (inv * to_model(j)?).to_scale_rotation_translation();
                skeleton.rest_local.push((tr, r, s));
            }
        }
    }
    let map = rig.map.clone().unwrap_or_else(|| RigMap::detect(&skeleton));
    // The character's transform says where it faces: the rig faces its +Z whatever way the file
    // turns it (a glTF armature node a quarter turn round, say), as our humanoid does.
    let retargeter = Retargeter::new(skeleton, &map).map_err(|e| e.to_string())?.face_forward();
    Ok(BoundRig { joints, retargeter })
}

fn advance_playback(time: Res<Time>, mut players: Query<(&mut PosePlayback, &mut CurrentPose)>) {
    for (mut play, mut current) in &mut players {
        let duration = play.clip.duration_s();
        if play.clip.frame_count() == 0 {
            continue;
        }
        let mut t = play.time + time.delta_secs() * play.speed;
        if play.looping && duration > 0.0 {
            let laps = (t / duration).floor();
            if laps != 0.0 {
                let roots = &play.clip.root_translations;
                let lap = (roots[roots.len() - 1] - roots[0]) * Vec3::new(1.0, 0.0, 1.0);
                play.loop_offset += lap * laps;
            }
            t -= laps * duration;
        } else {
            t = t.clamp(0.0, duration);
        }
        play.time = t;
        let mut pose = play.clip.sample(t);
        pose.root_translation += play.loop_offset;
        current.0 = Some(pose);
    }
}

fn apply_poses(rigs: Query<(&BoundRig, &CurrentPose)>, mut transforms: Query<&mut Transform>) {
    for (rig, pose) in &rigs {
        let Some(pose) = &pose.0 else { continue };
        let out = rig.retargeter.retarget(pose);
        for (k, &joint) in rig.joints.iter().enumerate() {
            // A joint despawned by game code is skipped, not a panic.
            if let Ok(mut t) = transforms.get_mut(joint) {
                t.translation = out.translations[k];
                t.rotation = out.rotations[k];
            }
        }
    }
}
