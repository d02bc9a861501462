//! Headless Bevy tests of tasks on a skinned character whose skeleton is not ours: the rig faces where
//! the canonical skeleton of the motion faces, whatever way its file turns it, and the carried object
//! sits in the rig's own hand (not at the canonical skeleton's wrist).

use std::time::Duration;

use bevy::math::Affine3A;
use bevy::mesh::skinning::SkinnedMesh;
use bevy::prelude::*;
use bevy_hosig::grasp::ObjectPose;
use bevy_hosig::plugin::testing::{TestLevel, headless_app, spawn_test_level};
use bevy_hosig::plugin::*;
use bevy_hosig::rig::{RigMap, RigSkeleton};
use bevy_hosig::skeleton::*;
use bevy_hosig::task::TaskPhase;
use bevy_hosig::task::testing::*;

fn app() -> App {
    headless_app(20.0, 1.0 / 30.0)
}

/// How a test rig differs from our skeleton.
#[derive(Clone, Copy)]
struct RigShape {
    /// The armature node above the skeleton (a glTF scene's `metarig`): its yaw and offset.
    armature_yaw: f32,
    armature_offset: Vec3,
    /// Bone length factors: legs and spine, arms, hands.
    body: f32,
    arms: f32,
    hands: f32,
}

const CANONICAL: RigShape =
    RigShape { armature_yaw: 0.0, armature_offset: Vec3::ZERO, body: 1.0, arms: 1.0, hands: 1.0 };

/// Like `male_base_mesh.glb`: the armature turns the rig a quarter turn and sinks it a metre (the
/// skeleton's root lifts it back), longer bones, much longer arms.
const FOREIGN: RigShape = RigShape {
    armature_yaw: std::f32::consts::FRAC_PI_2,
    armature_offset: Vec3::new(0.0, -1.0, 0.0),
    body: 1.1,
    arms: 1.3,
    hands: 1.2,
};

fn bone_scale(shape: RigShape, j: JointId) -> f32 {
    let arm = [LEFT_ELBOW, RIGHT_ELBOW, LEFT_WRIST, RIGHT_WRIST];
    if j >= LEFT_HAND_FIRST {
        shape.hands
    } else if arm.contains(&j) {
        shape.arms
    } else {
        shape.body
    }
}

/// A rig of our joints (our names, identity rest rotations) with scaled bones below an armature.
fn test_rig(shape: RigShape) -> RigSkeleton {
    let sk = Skeleton::canonical();
    let rest_local = (0..JOINT_COUNT)
        .map(|j| {
            let t = match PARENTS[j] {
                Some(_) => sk.offsets[j] * bone_scale(shape, j),
                None => sk.offsets[j] * shape.body - shape.armature_offset,
            };
            (t, Quat::IDENTITY, Vec3::ONE)
        })
        .collect();
    RigSkeleton {
        names: JOINT_NAMES.iter().map(|n| n.to_string()).collect(),
        parents: PARENTS.to_vec(),
        rest_local,
        root_parent: Affine3A::from_rotation_translation(
            Quat::from_rotation_y(shape.armature_yaw),
            shape.armature_offset,
        ),
    }
}

/// The rig in `male_base_mesh.glb`, when the shared assets are there.
fn file_rig() -> Option<RigSkeleton> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets/rigs/male_base_mesh.glb");
    path.is_file().then(|| bevy_hosig::rig::gltf_rig::rig_from_gltf(&path).unwrap())
}

/// Spawns `rig` below `character` the way a glTF scene is: character -> scene root -> armature
/// (`root_parent`) -> joints, plus a skinned mesh. Returns the entity of each canonical joint's rig
/// joint.
fn spawn_rig(world: &mut World, character: Entity, rig: &RigSkeleton) -> Vec<Entity> {
    let scene_root = world.spawn((Transform::default(), ChildOf(character))).id();
    let (s, r, t) = rig.root_parent.to_scale_rotation_translation();
    let armature = world
        .spawn((Name::new("metarig"), Transform { translation: t, rotation: r, scale: s }, ChildOf(scene_root)))
        .id();
    let mut joints: Vec<Entity> = Vec::new();
    for k in 0..rig.names.len() {
        let parent = rig.parents[k].map_or(armature, |p| joints[p]);
        let (translation, rotation, scale) = rig.rest_local[k];
        joints.push(
            world
                .spawn((Name::new(rig.names[k].clone()), Transform { translation, rotation, scale }, ChildOf(parent)))
                .id(),
        );
    }
    world.spawn((SkinnedMesh { joints: joints.clone(), ..default() }, Transform::default(), ChildOf(armature)));
    let resolved = RigMap::detect(rig).resolve(rig);
    resolved.iter().map(|k| k.map_or(Entity::PLACEHOLDER, |k| joints[k])).collect()
}

/// A hand's palm frame from its joint positions: the wrist, towards the middle finger's base (the
/// hand's length), across from the pinky's base to the index's, and the normal scaled like the
/// length. A point in it keeps its place relative to the palm whatever the hand's size and bone axes.
fn palm(wrist: Vec3, index: Vec3, middle: Vec3, pinky: Vec3) -> Affine3A {
    let x = middle - wrist;
    let across = index - pinky;
    let y = (across - x * (x.dot(across) / x.length_squared())).normalize() * across.length();
    let z = x.cross(y).normalize() * x.length();
    Affine3A::from_cols(x.into(), y.into(), z.into(), wrist.into())
}

fn hand_joints(hand: Hand) -> [JointId; 4] {
    let f = hand.fingers().start;
    // index, middle, ring, pinky bases come after the thumb's three joints.
    [hand.wrist(), f + 3, f + 6, f + 12]
}

struct Carry {
    /// Distance from the object to the rig hand's grip point over the carry (max, mean).
    max_m: f32,
    mean_m: f32,
    /// The same for the canonical wrist's grip point (where the object was before it followed rigs).
    canonical_mean_m: f32,
    /// The largest angle between the rig's hips and the canonical skeleton's, seen from above (degrees).
    facing_deg: f32,
    samples: usize,
}

/// Relocates the test bottle with `rig`; while it is carried (fully in the hand) compares the bottle
/// with the rig hand's grip point: the point where the planned grip (the object's offset from the
/// canonical wrist) is relative to the canonical palm, put at the same place relative to the rig's
/// palm, from the joints' global transforms after propagation.
fn carry_on(rig: &RigSkeleton) -> Carry {
    let mut app = app();
    let w = app.world_mut();
    let TestLevel { bottle, character, .. } = spawn_test_level(w);
    let joints = spawn_rig(w, character, rig);
    let target = ObjectPose::new(TEST_PLACE, 0.3);
    app.world_mut().commands().trigger(IssueTask::new(character, HosigTask::Relocate { object: bottle, target }));
    app.world_mut().flush();
    let sk = Skeleton::canonical();
    let mut out = Carry { max_m: 0.0, mean_m: 0.0, canonical_mean_m: 0.0, facing_deg: 0.0, samples: 0 };
    let mut started = false;
    for _ in 0..4000 {
        app.update();
        std::thread::sleep(Duration::from_millis(1));
        let world = app.world();
        assert!(world.get::<BoundRig>(character).is_some(), "the rig is bound");
        let Some(active) = world.get::<ActiveTask>(character) else {
            if started {
                break;
            }
            continue;
        };
        started = true;
        let Some(rule) = active.timeline.plan.as_ref().and_then(|p| p.object.clone()) else { continue };
        let frame = active.current_frame().saturating_sub(active.timeline.plan_offset);
        let held = frame > rule.grasp_frame + rule.blend_frames && frame + rule.blend_frames + 1 < rule.release_frame;
        if active.phase != TaskPhase::Carrying || !held {
            continue;
        }
        let global = |j: JointId| world.get::<GlobalTransform>(joints[j]).unwrap().translation();
        // The canonical skeleton in the pose shown, in the world.
        let character_t = *world.get::<Transform>(character).unwrap();
        let pose = world.get::<CurrentPose>(character).unwrap().0.clone().unwrap();
        let fk = sk.forward_kinematics(&pose);
        let canonical = |j: JointId| character_t.transform_point(fk.positions[j]);
        let wrist_rotation = character_t.rotation * fk.rotations[rule.hand.wrist()];
        let canonical_grip = canonical(rule.hand.wrist()) + wrist_rotation * rule.offset_position;
        let [wj, ij, mj, pj] = hand_joints(rule.hand);
        let in_palm =
            palm(canonical(wj), canonical(ij), canonical(mj), canonical(pj)).inverse().transform_point3(canonical_grip);
        let grip = palm(global(wj), global(ij), global(mj), global(pj)).transform_point3(in_palm);
        let object = world.get::<Transform>(bottle).unwrap().translation;
        let d = object.distance(grip);
        out.max_m = out.max_m.max(d);
        out.mean_m += d;
        out.canonical_mean_m += canonical_grip.distance(grip);
        let flat = |v: Vec3| Vec3::new(v.x, 0.0, v.z).normalize();
        let hips = global(LEFT_HIP) - global(RIGHT_HIP);
        let canonical_hips = canonical(LEFT_HIP) - canonical(RIGHT_HIP);
        out.facing_deg = out.facing_deg.max(flat(hips).angle_between(flat(canonical_hips)).to_degrees());
        out.samples += 1;
    }
    out.mean_m /= out.samples.max(1) as f32;
    out.canonical_mean_m /= out.samples.max(1) as f32;
    out
}

fn check(name: &str, c: &Carry) {
    println!(
        "{name}: {} carried frames, object to the rig hand's grip point: max {:.4} m, mean {:.4} m \
         (the canonical wrist's grip point is {:.4} m from it); rig facing off by {:.2} deg",
        c.samples, c.max_m, c.mean_m, c.canonical_mean_m, c.facing_deg
    );
    assert!(c.samples > 10, "{name}: the bottle was carried ({} frames)", c.samples);
    assert!(
        c.facing_deg < 3.0,
        "{name}: the rig faces the way the canonical skeleton does ({:.1} deg off)",
        c.facing_deg
    );
    assert!(c.max_m < 0.02, "{name}: the object is in the rig's hand ({:.3} m off)", c.max_m);
}

#[test]
fn the_carried_object_sits_in_a_foreign_rigs_hand() {
    let c = carry_on(&test_rig(FOREIGN));
    check("foreign rig", &c);
    assert!(c.canonical_mean_m > 0.05, "the test rig's hand is not where ours is");
}

#[test]
fn the_carried_object_sits_in_our_rigs_hand() {
    let c = carry_on(&test_rig(CANONICAL));
    check("canonical rig", &c);
    assert!(c.max_m < 0.002 && c.canonical_mean_m < 0.002, "nothing changes on our skeleton");
}

#[test]
fn the_carried_object_sits_in_the_male_base_mesh_hand() {
    let Some(rig) = file_rig() else {
        println!("../shared/assets/rigs/male_base_mesh.glb is not there: skipped");
        return;
    };
    check("male_base_mesh.glb", &carry_on(&rig));
}
