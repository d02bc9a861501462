//! Pose playback and application ([`HosigPosePlugin`]): binds a spawned skinned character to a
//! [`Retargeter`], advances clip playback into [`CurrentPose`] and writes the joint transforms.
//!
//! Joint transforms are written in `PostUpdate` after [`AnimationSystems`] (rigs are bound before
//! it, from their rest transforms) and before
//! [`TransformSystems::Propagate`] (so they render this frame). By default our pose replaces what an
//! `AnimationPlayer` wrote; a [`PoseBlend`] on the character blends the two by a weight that can
//! fade, over the whole body or a [`BodyMask`] (upper body from the game's clip, legs from ours).

use std::sync::Arc;

use bevy::app::AnimationSystems;
use bevy::ecs::relationship::Relationship;
use bevy::math::Affine3A;
use bevy::mesh::skinning::SkinnedMesh;
use bevy::prelude::*;
use bevy::transform::TransformSystems;

use crate::motion::MotionClip;
use crate::rig::{Retargeter, RigMap, RigSkeleton};
use crate::skeleton::{Hand, JointId, LEFT_COLLAR, PARENTS, Pose, RIGHT_COLLAR, SPINE1};

/// The system sets of the pose pipeline, chained in this order.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PoseSystems {
    /// Finds the joints of newly spawned characters and builds their retargeters (before
    /// `AnimationSystems`: the joints still hold their rest transforms).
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
        // Binding reads the joints' transforms as the rig's rest pose, so it runs before an
        // `AnimationPlayer` moves them in the frame the character's scene spawned.
        app.configure_sets(
            PostUpdate,
            (PoseSystems::Bind, PoseSystems::Advance, PoseSystems::Apply).chain().before(TransformSystems::Propagate),
        )
        .configure_sets(PostUpdate, PoseSystems::Bind.before(AnimationSystems))
        .configure_sets(PostUpdate, PoseSystems::Advance.after(AnimationSystems))
        .add_systems(
            PostUpdate,
            (
                bind_rigs.in_set(PoseSystems::Bind),
                (advance_playback, fade_blends).in_set(PoseSystems::Advance),
                apply_poses.in_set(PoseSystems::Apply),
            ),
        )
        .register_type::<PoseBlend>()
        .register_type::<BodyMask>();
    }
}

/// Marks a character whose skinned descendants should be driven by canonical poses. `map: None`
/// picks the built-in joint-name map (ours, Rigify, Mixamo) that fits best.
#[derive(Component, Clone, Debug, Default)]
#[require(CurrentPose)]
pub struct HosigRig {
    /// Which rig joint is which canonical joint (`None`: detected from the joint names).
    pub map: Option<RigMap>,
    /// Keep the rig's size as authored even when its legs are outside [`AUTHORED_SCALE_RANGE`]
    /// times ours (by default such a rig, authored in other units, is scaled to our size).
    pub keep_authored_scale: bool,
}

/// Leg lengths, over ours, that a rig keeps as authored (a child, a tall adult, a troll). Outside
/// it the rig was authored in other units (centimetres, a tool's own) and is scaled to our size
/// when it is bound: its armature node (the joints' parent) gets the scale.
pub const AUTHORED_SCALE_RANGE: std::ops::RangeInclusive<f32> = 0.5..=2.0;

/// The canonical pose to show this frame (written by playback or by the motion sampler).
#[derive(Component, Clone, Debug, Default)]
pub struct CurrentPose(pub Option<Pose>);

/// A rig that has been bound: its joint entities (in [`RigSkeleton`] order) and its retargeter
/// (driving the rig facing the character's +Z, [`Retargeter::face_forward`]).
#[derive(Component)]
pub struct BoundRig {
    /// The rig's joint entities, parents before children.
    pub joints: Vec<Entity>,
    /// Canonical poses to this rig's joint transforms.
    pub retargeter: Retargeter,
    /// For each joint, the canonical joint it follows: its own, or the nearest mapped ancestor's
    /// (what a [`BodyMask`] decides by).
    pub canonical: Vec<Option<JointId>>,
}

/// Which joints the plugin's pose drives under a [`PoseBlend`]; the others keep what the game's
/// animation wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Reflect)]
#[reflect(Default, Debug, PartialEq)]
pub enum BodyMask {
    /// Every joint.
    #[default]
    WholeBody,
    /// The spine from its first joint up: chest, neck, head, arms, hands and fingers.
    UpperBody,
    /// The pelvis (position and rotation) and the legs.
    LowerBody,
    /// Everything but one arm (collar, shoulder, elbow, wrist and fingers): the game's clip moves
    /// that arm (a wave, a torch held up) while the plugin walks the rest.
    WithoutArm(Hand),
}

impl BodyMask {
    /// Whether canonical joint `j` is driven by the plugin under this mask.
    pub fn contains(self, j: JointId) -> bool {
        let below = |root: JointId| {
            let mut k = Some(j);
            loop {
                match k {
                    Some(x) if x == root => break true,
                    Some(x) => k = PARENTS[x],
                    None => break false,
                }
            }
        };
        match self {
            Self::WholeBody => true,
            Self::UpperBody => below(SPINE1),
            Self::LowerBody => !below(SPINE1),
            Self::WithoutArm(hand) => !below(if hand == Hand::Left { LEFT_COLLAR } else { RIGHT_COLLAR }),
        }
    }
}

/// How much of the plugin's pose a character shows over what its joints hold when poses are
/// applied: the game's `AnimationPlayer` writes them earlier in `PostUpdate` (`AnimationSystems`).
/// Without this component the plugin's pose replaces the joints (weight 1, whole body). With no
/// animation player, the joints hold the last pose written, so a weight below 1 lags behind.
#[derive(Component, Clone, Debug, PartialEq, Reflect)]
#[reflect(Component, Default, Debug)]
pub struct PoseBlend {
    /// 0: the joints keep the game's animation; 1: the plugin's pose.
    pub weight: f32,
    /// Where `weight` moves, at `1 / fade_s` per second, so control passes over smoothly.
    pub target: f32,
    /// Seconds a fade from 0 to 1 takes (0: at once).
    pub fade_s: f32,
    /// Which joints the plugin drives; the others keep the game's animation.
    pub mask: BodyMask,
}

impl Default for PoseBlend {
    fn default() -> Self {
        Self { weight: 1.0, target: 1.0, fade_s: 0.3, mask: BodyMask::WholeBody }
    }
}

impl PoseBlend {
    /// The plugin drives the joints of `mask` fully; the game's animation the others.
    pub fn masked(mask: BodyMask) -> Self {
        Self { mask, ..Self::default() }
    }

    /// Fades the weight to `target` (0 to 1) over `seconds` for a full 0-to-1 change.
    pub fn fade_to(&mut self, target: f32, seconds: f32) {
        self.target = target.clamp(0.0, 1.0);
        self.fade_s = seconds.max(0.0);
    }
}

/// Why a character could not be bound (shown once in the log, kept for debug views).
#[derive(Component, Debug, Clone)]
pub struct RigBindError(pub String);

/// Plays a clip in a loop (or once) on a [`HosigRig`] character. When looping, each pass starts
/// where the previous one ended on the floor, so a walk keeps walking instead of jumping back.
#[derive(Component, Clone, Debug)]
pub struct PosePlayback {
    /// The clip played.
    pub clip: Arc<MotionClip>,
    /// Seconds into the clip.
    pub time: f32,
    /// Playback rate (1: real time).
    pub speed: f32,
    /// Start over at the end (otherwise hold the last frame).
    pub looping: bool,
    /// Planar offset accumulated over completed loops.
    pub loop_offset: Vec3,
}

impl PosePlayback {
    /// Plays `clip` over and over from its start.
    pub fn looping(clip: Arc<MotionClip>) -> Self {
        Self { clip, time: 0.0, speed: 1.0, looping: true, loop_offset: Vec3::ZERO }
    }

    /// Plays `clip` once and holds its last frame.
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
            Ok((bound, refit)) => {
                commands.entity(character).insert(bound);
                if let Some((armature, transform)) = refit {
                    commands.entity(armature).insert(transform);
                }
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
) -> Result<(BoundRig, Option<(Entity, Transform)>), String> {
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
    let mut retargeter = Retargeter::new(skeleton.clone(), &map).map_err(|e| e.to_string())?.face_forward();
    let mut refit = None;
    let size = retargeter.root_scale();
    if !rig.keep_authored_scale && !AUTHORED_SCALE_RANGE.contains(&size) && top_parent != character && size > 0.0 {
        // Scale the model space about the character's origin: the armature node carries it, and
        // the rig's rest is read through it.
        let scale = Affine3A::from_scale(Vec3::splat(1.0 / size));
        let top_local = transforms.get(top_parent).map_err(|_| "the armature has no Transform".to_string())?;
        let above = skeleton.root_parent * top_local.compute_affine().inverse();
        let local = above.inverse() * scale * skeleton.root_parent;
        skeleton.root_parent = scale * skeleton.root_parent;
        retargeter = Retargeter::new(skeleton, &map).map_err(|e| e.to_string())?.face_forward();
        info!(
            "bevy_hosig: the rig of {character} is {size:.2} times our size (other units?): scaled by {:.4}",
            1.0 / size
        );
        refit = Some((top_parent, Transform::from_matrix(bevy::math::Mat4::from(local))));
    }
    let canonical = followed_canonical_joints(&retargeter);
    Ok((BoundRig { joints, retargeter, canonical }, refit))
}

/// For each rig joint, the canonical joint mapped onto it or onto its nearest mapped ancestor.
fn followed_canonical_joints(retargeter: &Retargeter) -> Vec<Option<JointId>> {
    let rig = retargeter.rig();
    let mut out = vec![None; rig.names.len()];
    for j in 0..PARENTS.len() {
        if let Some(k) = retargeter.rig_joint(j) {
            out[k] = Some(j);
        }
    }
    // Joints are ordered parents first (bind_one sorts them by depth).
    for k in 0..out.len() {
        if out[k].is_none() {
            out[k] = rig.parents[k].and_then(|p| out[p]);
        }
    }
    out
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

/// Moves each [`PoseBlend`]'s weight toward its target.
fn fade_blends(time: Res<Time>, mut blends: Query<&mut PoseBlend>) {
    for mut b in &mut blends {
        if b.weight == b.target {
            continue;
        }
        let step = if b.fade_s > 0.0 { time.delta_secs() / b.fade_s } else { f32::INFINITY };
        let w = if b.weight < b.target { (b.weight + step).min(b.target) } else { (b.weight - step).max(b.target) };
        b.weight = w.clamp(0.0, 1.0);
    }
}

fn apply_poses(rigs: Query<(&BoundRig, &CurrentPose, Option<&PoseBlend>)>, mut transforms: Query<&mut Transform>) {
    for (rig, pose, blend) in &rigs {
        let Some(pose) = &pose.0 else { continue };
        let (weight, mask) = blend.map_or((1.0, BodyMask::WholeBody), |b| (b.weight.clamp(0.0, 1.0), b.mask));
        // Nothing of ours shows (a NaN weight counts as 0).
        if !(weight > 0.0) {
            continue;
        }
        let out = rig.retargeter.retarget(pose);
        for (k, &joint) in rig.joints.iter().enumerate() {
            // Joints that follow no canonical joint (above the hips) count as the lower body's.
            let driven = rig.canonical[k].map_or(mask != BodyMask::UpperBody, |j| mask.contains(j));
            if !driven {
                continue;
            }
            // A joint despawned by game code is skipped, not a panic.
            if let Ok(mut t) = transforms.get_mut(joint) {
                if weight >= 1.0 {
                    t.translation = out.translations[k];
                    t.rotation = out.rotations[k];
                } else {
                    t.translation = t.translation.lerp(out.translations[k], weight);
                    t.rotation = t.rotation.slerp(out.rotations[k], weight);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{HEAD, JOINT_COUNT, LEFT_KNEE, LEFT_WRIST, PELVIS, RIGHT_ELBOW, RIGHT_WRIST};

    #[test]
    fn masks_split_the_body_where_they_say() {
        let arm: Vec<JointId> = (0..JOINT_COUNT).filter(|j| !BodyMask::WithoutArm(Hand::Right).contains(*j)).collect();
        // The collar, shoulder, elbow, wrist and the 15 finger joints of that side, nothing else.
        assert_eq!(arm.len(), 4 + 15, "{arm:?}");
        assert!(arm.contains(&RIGHT_COLLAR) && arm.contains(&RIGHT_ELBOW) && arm.contains(&RIGHT_WRIST));
        assert!(Hand::Right.fingers().all(|f| arm.contains(&f)));
        for j in [PELVIS, HEAD, LEFT_KNEE, LEFT_WRIST] {
            assert!(BodyMask::WithoutArm(Hand::Right).contains(j), "{j}");
        }
        assert!(!BodyMask::WithoutArm(Hand::Left).contains(LEFT_WRIST));
        for j in 0..JOINT_COUNT {
            assert_ne!(BodyMask::UpperBody.contains(j), BodyMask::LowerBody.contains(j), "{j}");
            assert!(BodyMask::WholeBody.contains(j));
        }
        assert!(BodyMask::UpperBody.contains(HEAD) && BodyMask::LowerBody.contains(LEFT_KNEE));
    }
}
