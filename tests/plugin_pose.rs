//! Headless Bevy tests of the pose pipeline: binding a skinned character, playing a clip onto its
//! joints, blending with the game's own animation, and surviving game code that despawns joints.

use std::sync::Arc;
use std::time::Duration;

use bevy::mesh::skinning::SkinnedMesh;
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_hosig::motion::{ActionLabel, MotionClip};
use bevy_hosig::plugin::{BodyMask, BoundRig, HosigPosePlugin, HosigRig, PoseBlend, PosePlayback, RigBindError};
use bevy_hosig::skeleton::*;

fn app() -> App {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, TransformPlugin, HosigPosePlugin))
        .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 30.0)));
    app.finish();
    app.cleanup();
    app
}

/// Spawns a character the way a glTF scene would: root -> armature -> joints, plus a skinned mesh.
fn spawn_character(world: &mut World, names: impl Fn(usize) -> String) -> (Entity, Vec<Entity>) {
    spawn_scaled_character(world, names, 1.0)
}

/// The same, its bones `units` times ours (a rig authored in centimetres: 100).
fn spawn_scaled_character(world: &mut World, names: impl Fn(usize) -> String, units: f32) -> (Entity, Vec<Entity>) {
    let sk = Skeleton::canonical();
    let character = world.spawn((HosigRig::default(), Transform::default())).id();
    let armature = world.spawn((Name::new("armature"), Transform::default(), ChildOf(character))).id();
    let mut joints: Vec<Entity> = Vec::new();
    for j in 0..JOINT_COUNT {
        let parent = PARENTS[j].map_or(armature, |p| joints[p]);
        joints.push(
            world
                .spawn((Name::new(names(j)), Transform::from_translation(sk.offsets[j] * units), ChildOf(parent)))
                .id(),
        );
    }
    world.spawn((SkinnedMesh { joints: joints.clone(), ..default() }, Transform::default(), ChildOf(armature)));
    (character, joints)
}

fn walking_clip() -> MotionClip {
    let sk = Skeleton::canonical();
    let poses: Vec<Pose> = (0..60)
        .map(|f| {
            let mut p = Pose::rest(&sk);
            p.root_translation.z = f as f32 * 0.04;
            p.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(f as f32 * 0.02);
            p
        })
        .collect();
    MotionClip::from_poses("walk", &poses, ActionLabel::Walk)
}

#[test]
fn a_clip_plays_onto_the_joints() {
    let mut app = app();
    let (character, joints) = spawn_character(app.world_mut(), |j| JOINT_NAMES[j].to_string());
    let clip = Arc::new(walking_clip());
    app.world_mut().entity_mut(character).insert(PosePlayback::once(clip.clone()));
    for _ in 0..11 {
        app.update();
    }
    assert!(app.world().get::<BoundRig>(character).is_some());
    let t = app.world().get::<PosePlayback>(character).unwrap().time;
    let want = clip.sample(t);
    let elbow = app.world().get::<Transform>(joints[LEFT_ELBOW]).unwrap();
    assert!(elbow.rotation.angle_between(want.local_rotations[LEFT_ELBOW]) < 1e-4);
    let pelvis = app.world().get::<Transform>(joints[PELVIS]).unwrap();
    assert!(
        (pelvis.translation - want.root_translation).length() < 1e-4,
        "{} vs {}",
        pelvis.translation,
        want.root_translation
    );
    assert!(pelvis.translation.z > 0.1, "the character walked");
    // Propagation ran after our write: the global transform of the wrist reflects the pose.
    let wrist = app.world().get::<GlobalTransform>(joints[LEFT_WRIST]).unwrap().translation();
    let fk = Skeleton::canonical().forward_kinematics(&want).positions[LEFT_WRIST];
    assert!((wrist - fk).length() < 1e-3, "{wrist} vs {fk}");
}

#[test]
fn looping_walks_on_instead_of_jumping_back() {
    let mut app = app();
    let (character, joints) = spawn_character(app.world_mut(), |j| JOINT_NAMES[j].to_string());
    app.world_mut().entity_mut(character).insert(PosePlayback::looping(Arc::new(walking_clip())));
    let mut last = 0.0;
    for _ in 0..150 {
        app.update();
        let z = app.world().get::<Transform>(joints[PELVIS]).unwrap().translation.z;
        assert!(z + 1e-3 >= last, "pelvis went back from {last} to {z}");
        last = z;
    }
    assert!(last > 4.0, "{last}");
}

#[test]
fn foreign_joint_names_bind_through_the_mixamo_map() {
    let mut app = app();
    let map = bevy_hosig::rig::RigMap::mixamo();
    let names = move |j: usize| {
        let target = &map.joints.iter().find(|(c, _)| c == JOINT_NAMES[j]).unwrap().1;
        format!("mixamorig:{target}")
    };
    let (character, joints) = spawn_character(app.world_mut(), names);
    app.world_mut().entity_mut(character).insert(PosePlayback::once(Arc::new(walking_clip())));
    for _ in 0..5 {
        app.update();
    }
    assert!(app.world().get::<BoundRig>(character).is_some());
    assert!(app.world().get::<Transform>(joints[PELVIS]).unwrap().translation.z > 0.05);
}

#[test]
fn an_unmappable_rig_is_an_error_component_not_a_panic() {
    let mut app = app();
    let (character, _) = spawn_character(app.world_mut(), |j| format!("bone{j}"));
    app.update();
    let err = app.world().get::<RigBindError>(character).expect("binding failed cleanly");
    assert!(err.0.contains("pelvis") || err.0.contains("Hips") || err.0.contains("no joint"), "{}", err.0);
}

#[test]
fn despawned_joints_and_characters_do_not_panic() {
    let mut app = app();
    let (character, joints) = spawn_character(app.world_mut(), |j| JOINT_NAMES[j].to_string());
    app.world_mut().entity_mut(character).insert(PosePlayback::looping(Arc::new(walking_clip())));
    app.update();
    app.world_mut().entity_mut(joints[LEFT_WRIST]).despawn();
    app.update();
    app.world_mut().entity_mut(character).despawn();
    app.update();
}

/// The game's own animation, written where an `AnimationPlayer` writes (`AnimationSystems`, after
/// rigs are bound and before our poses are applied): the left elbow and left knee bent about X,
/// every frame.
#[derive(Resource, Clone)]
struct GameJoints(Vec<Entity>);

const GAME_BEND: f32 = 1.0;

fn game_animation(joints: Res<GameJoints>, mut transforms: Query<&mut Transform>) {
    for j in [LEFT_ELBOW, LEFT_KNEE] {
        transforms.get_mut(joints.0[j]).unwrap().rotation = Quat::from_rotation_x(GAME_BEND);
    }
}

/// A character playing our walk (the elbow turns about Y, the knee stays straight) under a game
/// animation that bends the elbow and the knee about X.
fn blended_app(blend: PoseBlend) -> (App, Entity, Vec<Entity>, Arc<MotionClip>) {
    let mut app = app();
    let (character, joints) = spawn_character(app.world_mut(), |j| JOINT_NAMES[j].to_string());
    let clip = Arc::new(walking_clip());
    app.world_mut().entity_mut(character).insert((PosePlayback::looping(clip.clone()), blend));
    app.insert_resource(GameJoints(joints.clone()))
        .add_systems(PostUpdate, game_animation.in_set(bevy::app::AnimationSystems));
    (app, character, joints, clip)
}

fn rotation(app: &App, joint: Entity) -> Quat {
    app.world().get::<Transform>(joint).unwrap().rotation
}

#[test]
fn a_body_mask_takes_the_upper_body_from_the_game_and_the_legs_from_us() {
    let (mut app, character, joints, clip) = blended_app(PoseBlend::masked(BodyMask::LowerBody));
    for _ in 0..10 {
        app.update();
    }
    let game = Quat::from_rotation_x(GAME_BEND);
    let ours = clip.sample(app.world().get::<PosePlayback>(character).unwrap().time);
    assert!(rotation(&app, joints[LEFT_ELBOW]).angle_between(game) < 1e-4, "the arm is the game's");
    let knee = rotation(&app, joints[LEFT_KNEE]);
    assert!(knee.angle_between(ours.local_rotations[LEFT_KNEE]) < 1e-4, "the leg is ours: {knee}");
    assert!(app.world().get::<Transform>(joints[PELVIS]).unwrap().translation.z > 0.1, "and the walk");
    app.world_mut().entity_mut(character).insert(PoseBlend::masked(BodyMask::UpperBody));
    app.update();
    let ours = clip.sample(app.world().get::<PosePlayback>(character).unwrap().time);
    let elbow = rotation(&app, joints[LEFT_ELBOW]);
    assert!(
        elbow.angle_between(ours.local_rotations[LEFT_ELBOW]) < 1e-4,
        "{elbow} vs {}",
        ours.local_rotations[LEFT_ELBOW]
    );
    assert!(rotation(&app, joints[LEFT_KNEE]).angle_between(game) < 1e-4);
}

#[test]
fn a_blend_weight_mixes_the_two_and_fades_control_back_to_the_game() {
    let (mut app, character, joints, clip) =
        blended_app(PoseBlend { weight: 0.5, target: 0.5, ..PoseBlend::default() });
    for _ in 0..5 {
        app.update();
    }
    let game = Quat::from_rotation_x(GAME_BEND);
    let ours = clip.sample(app.world().get::<PosePlayback>(character).unwrap().time).local_rotations[LEFT_ELBOW];
    let elbow = rotation(&app, joints[LEFT_ELBOW]);
    // (f32 `angle_between` resolves about 7e-4 rad near zero.)
    assert!(elbow.angle_between(game.slerp(ours, 0.5)) < 2e-3, "half way: {elbow}");
    assert!(elbow.angle_between(game) > 0.3 && elbow.angle_between(ours) > 0.3, "neither alone: {elbow}");
    // Hand control back to the game over 0.5 s: the weight falls 2 per second, one step a frame.
    app.world_mut().get_mut::<PoseBlend>(character).unwrap().fade_to(0.0, 0.5);
    let mut weights = Vec::new();
    for _ in 0..12 {
        app.update();
        weights.push(app.world().get::<PoseBlend>(character).unwrap().weight);
    }
    assert!(weights.windows(2).all(|w| w[1] <= w[0] && w[0] - w[1] <= 2.0 / 30.0 + 1e-5), "{weights:?}");
    assert_eq!(*weights.last().unwrap(), 0.0);
    assert!(rotation(&app, joints[LEFT_ELBOW]).angle_between(game) < 1e-4, "the game's pose alone");
}

#[test]
fn a_rig_authored_in_centimetres_is_fitted_to_our_size_unless_kept() {
    for keep in [false, true] {
        let mut app = app();
        let (character, joints) = spawn_scaled_character(app.world_mut(), |j| JOINT_NAMES[j].to_string(), 100.0);
        app.world_mut().get_mut::<HosigRig>(character).unwrap().keep_authored_scale = keep;
        app.world_mut().entity_mut(character).insert(PosePlayback::looping(Arc::new(walking_clip())));
        for _ in 0..3 {
            app.update();
        }
        let bound = app.world().get::<BoundRig>(character).expect("bound");
        let pelvis = app.world().get::<GlobalTransform>(joints[PELVIS]).unwrap().translation();
        let head = app.world().get::<GlobalTransform>(joints[HEAD]).unwrap().translation();
        println!("keep {keep}: pelvis at {pelvis}, head at {head}, root scale {}", bound.retargeter.root_scale());
        if keep {
            assert!(pelvis.y > 50.0, "kept at its authored size: {pelvis}");
            assert!((bound.retargeter.root_scale() - 100.0).abs() < 1.0);
        } else {
            // Our size: the pelvis at our standing height, the head above it by ours.
            let sk = Skeleton::canonical();
            assert!((pelvis.y - sk.rest_pelvis_height()).abs() < 0.05, "{pelvis}");
            assert!((head.y - pelvis.y - (sk.rest_positions()[HEAD].y - sk.rest_positions()[PELVIS].y)).abs() < 0.05);
            assert!((bound.retargeter.root_scale() - 1.0).abs() < 0.01, "{}", bound.retargeter.root_scale());
        }
    }
}
