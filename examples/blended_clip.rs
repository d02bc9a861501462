//! The game's own animation on top of the plugin's motion: a character walks back and forth across
//! the kitchen (the plugin's generated walk), while the game's `AnimationPlayer` plays a wave clip
//! on its right arm. `PoseBlend::masked(BodyMask::WithoutArm(Hand::Right))` leaves that arm to the
//! game's clip; the plugin drives the rest.
//!
//! The clip is made here, as a game would author one, from canonical key poses retargeted onto the
//! rig ([`bevy_hosig::rig::Retargeter::retarget`]), so it fits any rig the plugin drives.
//!
//! ```sh
//! cargo run --release --features viewer --example blended_clip
//! xvfb-run -a -s "-screen 0 1280x720x24" cargo run --release --features viewer --example blended_clip -- \
//!     --size 1280x720 --screenshot docs/images/blended_clip.png --frames 240
//! ```

use bevy::animation::{AnimatedBy, AnimationTargetId, animated_field};
use bevy::prelude::*;
use bevy_hosig::plugin::{BodyMask, BoundRig, PoseBlend};
use bevy_hosig::prelude::*;
use bevy_hosig::skeleton::{Hand, RIGHT_ELBOW, RIGHT_SHOULDER, Skeleton, standing_pose};

mod common;

/// The character and the two kitchen points it walks between.
#[derive(Resource)]
struct Walker {
    npc: Entity,
    ends: [Vec2; 2],
    next: usize,
}

fn main() {
    let options = common::options_or_exit("blended_clip", common::defaults(1, 1));
    let mut app = common::base_app("bevy_hosig blended clip", &options);
    let rig = common::rig_asset(options.rig.as_ref());
    common::add_kitchen_startup(&mut app, &options, "blended_clip", move |s| {
        let common::KitchenStartup { commands, assets, level, kitchen: k, .. } = s;
        // From the kitchen's free point farthest from the counter to 2.5 m towards the table.
        let towards = (k.bottle_target.xz() - k.start).normalize_or_zero();
        let ends = [k.start, k.start + towards * 2.5];
        let start = Vec3::new(ends[0].x, level.metadata.floor_height, ends[0].y);
        let npc = common::spawn_character(commands, assets, &rig, "npc", start, towards.x.atan2(towards.y));
        commands.insert_resource(Walker { npc, ends, next: 1 });
        // From the side of the walk, a little ahead: the waving arm and the striding legs in view.
        let side = Vec3::new(-towards.y, 0.0, towards.x);
        let offset = -side * 2.6 + Vec3::new(towards.x, 0.0, towards.y) * 0.8 + Vec3::Y * 1.0;
        commands.spawn((
            Camera3d::default(),
            common::FollowCamera { target: npc, offset, look_height: 1.1, ease: 0.08 },
            Transform::from_translation(start + Vec3::Y * 1.1 + offset).looking_at(start + Vec3::Y * 1.1, Vec3::Y),
        ));
        common::spawn_lights(commands, start);
    });
    app.add_systems(Update, (walk_back_and_forth, start_waving))
        .add_systems(PostUpdate, common::follow_camera.before(bevy::transform::TransformSystems::Propagate));
    app.run();
}

/// A GoTo to the other end whenever the character has nothing to do.
fn walk_back_and_forth(walker: Option<ResMut<Walker>>, mut queues: Query<(&TaskStatus, &mut TaskQueue)>) {
    let Some(mut walker) = walker else { return };
    let Ok((status, mut queue)) = queues.get_mut(walker.npc) else { return };
    if status.current.is_none() && queue.tasks.is_empty() {
        let target = walker.ends[walker.next];
        queue.push(HosigTask::GoTo { target });
        walker.next = 1 - walker.next;
    }
}

/// The wave's key poses (canonical, arm only): the upper arm raised above the shoulder, the
/// forearm up and swinging from side to side about the elbow.
fn wave_keys() -> Vec<(f32, bevy_hosig::skeleton::Pose)> {
    let rest = standing_pose(&Skeleton::canonical());
    // The right arm points along -X at rest; a rotation about -Z raises it (standing_pose lowers it
    // with +1.4).
    [(0.0, -1.0), (0.35, -1.6), (0.7, -1.0), (1.05, -1.6), (1.4, -1.0)]
        .into_iter()
        .map(|(t, elbow)| {
            let mut pose = rest.clone();
            pose.local_rotations[RIGHT_SHOULDER] = Quat::from_rotation_z(-0.35);
            pose.local_rotations[RIGHT_ELBOW] = Quat::from_rotation_z(elbow);
            (t, pose)
        })
        .collect()
}

/// Once the rig is bound: the wave clip for its right-arm joints, an `AnimationPlayer` playing it
/// on a loop, and the mask that leaves that arm to it.
fn start_waving(
    mut commands: Commands,
    rigs: Query<(Entity, &BoundRig), Added<BoundRig>>,
    mut clips: ResMut<Assets<AnimationClip>>,
    mut graphs: ResMut<Assets<AnimationGraph>>,
) {
    for (character, rig) in &rigs {
        let arm = BodyMask::WithoutArm(Hand::Right);
        let keys: Vec<(f32, bevy_hosig::rig::RigPose)> =
            wave_keys().into_iter().map(|(t, pose)| (t, rig.retargeter.retarget(&pose))).collect();
        let mut clip = AnimationClip::default();
        for (k, &joint) in rig.joints.iter().enumerate() {
            if rig.canonical[k].is_none_or(|j| arm.contains(j)) {
                continue;
            }
            let id = AnimationTargetId::from_iter([format!("wave/{k}")]);
            let frames = keys.iter().map(|(t, pose)| (*t, pose.rotations[k]));
            let Ok(curve) = AnimatableKeyframeCurve::new(frames) else { continue };
            clip.add_curve_to_target(id, AnimatableCurve::new(animated_field!(Transform::rotation), curve));
            commands.entity(joint).insert((id, AnimatedBy(character)));
        }
        let (graph, node) = AnimationGraph::from_clip(clips.add(clip));
        let mut player = AnimationPlayer::default();
        player.play(node).repeat();
        commands.entity(character).insert((player, AnimationGraphHandle(graphs.add(graph)), PoseBlend::masked(arm)));
        info!("blended_clip: the game's wave plays on the right arm; the plugin drives the rest");
    }
}
