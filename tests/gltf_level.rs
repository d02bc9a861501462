//! A level that arrives as a GLB through the `AssetServer` (issue 17): its meshes spawn under the
//! level root, the plugin builds the navigation scene from them (`HosigScene::from_meshes`), a task
//! issued before that waits for it, and a character relocates a bottle and then sits on a chair of
//! the level. Headless: `MinimalPlugins`, the asset plugins a glTF needs, the tiny random motion
//! model (the tasks' planning is what is tested, not the motion).
//!
//! The test spawns the GLB's nodes itself from the loaded [`Gltf`] asset. A game spawns the glTF
//! scene (`WorldAssetRoot`), which needs every component type of the scene registered for
//! reflection: `DefaultPlugins` do that, a headless app of the few plugins here does not.

use std::time::Duration;

use bevy::asset::AssetPlugin;
use bevy::gltf::{Gltf, GltfMesh, GltfNode, GltfPlugin};
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy::world_serialization::WorldSerializationPlugin;
use bevy_hosig::diffusion::sampler::GuidanceConfig;
use bevy_hosig::grasp::ObjectPose;
use bevy_hosig::nav::NavScene;
use bevy_hosig::plugin::*;
use bevy_hosig::procedural::{ApartmentConfig, generate_apartment};
use bevy_hosig::scene::points::PointCloudConfig;
use bevy_hosig::skeleton::{Skeleton, standing_pose};
use bevy_hosig::task::testing::tiny_random_model;
use bevy_hosig::task::{ChairRef, ObjectRef, Task, TaskPlanner, TaskPlannerConfig};

#[derive(Resource, Default)]
struct Results(Vec<(TaskId, Option<String>)>);

fn collect(
    mut results: ResMut<Results>,
    mut done: MessageReader<TaskCompleted>,
    mut failed: MessageReader<TaskFailed>,
) {
    results.0.extend(done.read().map(|m| (m.task, None)));
    results.0.extend(failed.read().map(|m| (m.task, Some(m.reason.to_string()))));
}

/// The level being loaded: its GLB and the root its nodes go under, once it has loaded.
#[derive(Resource)]
struct LevelFile {
    gltf: Handle<Gltf>,
    root: Entity,
    spawned: bool,
}

fn spawn_level_nodes(
    mut commands: Commands,
    mut level: ResMut<LevelFile>,
    server: Res<AssetServer>,
    gltfs: Res<Assets<Gltf>>,
    nodes: Res<Assets<GltfNode>>,
    meshes: Res<Assets<GltfMesh>>,
) {
    if level.spawned || !server.is_loaded_with_dependencies(&level.gltf) {
        return;
    }
    let Some(gltf) = gltfs.get(&level.gltf) else { return };
    let children: std::collections::HashSet<AssetId<GltfNode>> =
        gltf.nodes.iter().filter_map(|h| nodes.get(h)).flat_map(|n| n.children.iter().map(|c| c.id())).collect();
    for node in gltf.nodes.iter().filter(|h| !children.contains(&h.id())) {
        spawn_node(&mut commands, level.root, node, &nodes, &meshes);
    }
    level.spawned = true;
}

fn spawn_node(
    commands: &mut Commands,
    parent: Entity,
    node: &Handle<GltfNode>,
    nodes: &Assets<GltfNode>,
    meshes: &Assets<GltfMesh>,
) {
    let Some(n) = nodes.get(node) else { return };
    let e = commands.spawn((n.transform, ChildOf(parent))).id();
    for p in n.mesh.as_ref().and_then(|m| meshes.get(m)).map_or(&[][..], |m| &m.primitives[..]) {
        commands.spawn((Mesh3d(p.mesh.clone()), Transform::default(), ChildOf(e)));
    }
    for c in &n.children {
        spawn_node(commands, e, c, nodes, meshes);
    }
}

#[test]
fn a_glb_level_loads_through_the_asset_server_and_takes_a_relocation_and_a_sit() {
    // The level: a procedural apartment without its small objects, written as a GLB.
    let config = ApartmentConfig { width: Some(9.0), depth: Some(8.0), rooms: Some(3), ..Default::default() };
    let apartment = generate_apartment(3, &config).expect("a procedural apartment");
    let metadata = apartment.metadata.clone();
    let mut structure = apartment.clone();
    structure.parts.retain(|p| !p.name.starts_with("object:"));
    let root = std::env::temp_dir().join(format!("bevy_hosig_gltf_level_{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    structure.write_glb(&root.join("level.glb")).unwrap();

    // A bottle that can be taken to another placement, and a chair that can be sat on, checked with
    // the engine-free planner on the same geometry.
    let nav = NavScene::new(
        apartment.to_scene().unwrap(),
        PointCloudConfig::default(),
        bevy_hosig::nav::MapConfig {
            floor: bevy_hosig::nav::FloorHeight::At(metadata.floor_height),
            ..Default::default()
        },
    )
    .unwrap();
    let planner = TaskPlanner::new(TaskPlannerConfig::default());
    let start_xz = metadata.free_points[0];
    let mut stand = standing_pose(&Skeleton::canonical());
    stand.root_translation = Vec3::new(start_xz[0], stand.root_translation.y + metadata.floor_height, start_xz[1]);
    let (from, to) = metadata
        .objects
        .iter()
        .flat_map(|a| metadata.objects.iter().map(move |b| (a, b)))
        .filter(|(a, b)| a.id != b.id && Vec3::from_array(a.position).distance(Vec3::from_array(b.position)) > 1.5)
        .find(|(a, b)| {
            let target = ObjectPose::new(Vec3::from_array(b.position), b.yaw_deg.to_radians());
            planner.plan(&nav, &stand, &Task::Relocate { object: ObjectRef::Name(a.node.clone()), target }).is_ok()
        })
        .expect("a relocation the planner can make");
    let seat = metadata
        .chairs
        .iter()
        .map(|c| ChairRef::Seat { position: Vec3::from_array(c.position), facing_deg: c.facing_deg })
        .find(|c| planner.plan(&nav, &stand, &Task::SitOn { chair: c.clone() }).is_ok())
        .expect("a chair the planner can reach");

    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin { file_path: root.to_string_lossy().into_owned(), ..Default::default() },
        TransformPlugin,
        bevy::mesh::MeshPlugin,
        bevy::image::ImagePlugin::default(),
        bevy::animation::AnimationPlugin,
        WorldSerializationPlugin,
        GltfPlugin::default(),
        HosigPlugins::default()
            .build()
            .set(HosigModelsPlugin { motion_model: None, sgap_model: None, ..Default::default() })
            .set(HosigTasksPlugin {
                guidance: GuidanceConfig::off(),
                background_priority: BackgroundPriority::Normal,
                sampling_budget_ms: 20.0,
                ..Default::default()
            }),
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 30.0)))
    .insert_resource(HosigModels::with_motion(tiny_random_model().unwrap()))
    .init_resource::<Results>()
    .add_systems(Last, collect);
    app.finish();
    app.cleanup();

    let gltf = app.world().resource::<AssetServer>().load("level.glb");
    let level_root = app.world_mut().spawn((HosigScene::from_meshes(), Transform::default())).id();
    app.insert_resource(LevelFile { gltf, root: level_root, spawned: false }).add_systems(PreUpdate, spawn_level_nodes);
    let bottle = app
        .world_mut()
        .spawn((HosigObject { kind: "bottle".into() }, Transform::from_translation(Vec3::from_array(from.position))))
        .id();
    let character = app
        .world_mut()
        .spawn((
            HosigCharacter,
            Transform::from_translation(Vec3::new(start_xz[0], metadata.floor_height, start_xz[1])),
        ))
        .id();
    // Issued at once: the level is still loading, and the task waits for it.
    let target = ObjectPose::new(Vec3::from_array(to.position), to.yaw_deg.to_radians());
    let relocate = IssueTask::new(character, HosigTask::Relocate { object: bottle, target });
    let sit = IssueTask::new(character, HosigTask::SitOn { chair: seat });
    let (relocate_id, sit_id) = (relocate.id, sit.id);
    app.world_mut().commands().trigger(relocate);
    app.world_mut().commands().trigger(sit);
    app.world_mut().flush();

    let mut built_after = None;
    for frame in 0..8000 {
        app.update();
        if built_after.is_none() && app.world_mut().query::<&SceneNav>().iter(app.world()).next().is_some() {
            built_after = Some(frame);
        }
        if app.world().resource::<Results>().0.len() == 2 {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let built_after = built_after.expect("the level's navigation scene is built from its spawned meshes");
    eprintln!("navigation scene built after {built_after} updates");
    let results = &app.world().resource::<Results>().0;
    assert_eq!(results.len(), 2, "both tasks end: {results:?}");
    assert_eq!(results[0], (relocate_id, None), "the relocation completes");
    assert_eq!(results[1], (sit_id, None), "the sit completes");
    let at = app.world().get::<Transform>(bottle).unwrap().translation;
    assert!(at.distance(target.position) < 0.05, "the bottle is on its target: {at} vs {}", target.position);
    let _ = std::fs::remove_dir_all(&root);
}
