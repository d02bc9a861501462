//! The level as a navigation scene: the meshes below a [`HosigScene`] root (at any depth) become a
//! [`NavScene`] (triangles, point cloud, obstacle map), built on the async compute pool and rebuilt
//! when they change; [`HosigObject`]s are added to it, moved and removed incrementally.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, RwLock};

use bevy::ecs::relationship::Relationship;
use bevy::math::Affine3A;
use bevy::mesh::{Mesh3d, VertexAttributeValues};
use bevy::prelude::*;
use bevy::tasks::futures::check_ready;
use bevy::tasks::{AsyncComputeTaskPool, Task};

use super::tasks::HosigCharacter;
use crate::nav::{MapConfig, NavScene};
use crate::scene::points::PointCloudConfig;
use crate::scene::procedural::object_mesh;
use crate::scene::{ObjectId, TriangleScene};

/// Where a scene's geometry comes from.
#[derive(Clone, Debug)]
pub enum HosigSceneSource {
    /// The `Mesh3d`s below the entity, at any depth (objects and characters excluded).
    Meshes,
    /// Triangles given directly (a loaded `TriangleScene`, tests, procedural levels).
    Triangles(Arc<TriangleScene>),
}

/// Marks a level root. Its navigation scene appears as [`SceneNav`] once built.
#[derive(Component, Clone, Debug)]
pub struct HosigScene {
    pub source: HosigSceneSource,
    pub cloud: PointCloudConfig,
    pub map: MapConfig,
}

impl HosigScene {
    pub fn from_meshes() -> Self {
        Self { source: HosigSceneSource::Meshes, cloud: PointCloudConfig::default(), map: MapConfig::default() }
    }

    pub fn from_triangles(scene: TriangleScene) -> Self {
        Self { source: HosigSceneSource::Triangles(Arc::new(scene)), ..Self::from_meshes() }
    }
}

/// A movable object of kind `kind` (bottle, cup, mouse, book, bowl, can). Its `Transform` is its
/// base centre and yaw, in world space (the entity has no parent). Its shape is the kind's mesh.
#[derive(Component, Clone, Debug)]
#[require(Transform)]
pub struct HosigObject {
    pub kind: String,
}

/// The built navigation scene of a [`HosigScene`] and the scene ids of the objects in it.
#[derive(Component, Clone)]
pub struct SceneNav {
    pub nav: Arc<RwLock<NavScene>>,
    pub objects: HashMap<Entity, ObjectId>,
    /// Counts rebuilds.
    pub generation: u64,
    /// Counts changes of the obstacle map: rebuilds and incremental object updates (running tasks
    /// check their routes when it changes).
    pub revision: u64,
}

/// An object being carried by a task: the scene keeps it at its resting place (`resting`, its
/// transform when the task took it) until the task ends, rebuilds included.
#[derive(Component, Clone, Copy, Debug)]
pub struct Carried {
    pub resting: Transform,
}

type BuildResult = Result<(NavScene, HashMap<Entity, ObjectId>), String>;

#[derive(Component)]
pub(crate) struct SceneBuild(Task<BuildResult>);

/// The scene must be (re)built.
#[derive(Component)]
pub(crate) struct SceneDirty;

fn object_geometry(kind: &str) -> Option<(Vec<Vec3>, Vec<[u32; 3]>)> {
    let (meshes, _) = object_mesh(kind)?;
    Some(crate::task::testing::merge(&meshes.iter().map(|(_, m)| m).collect::<Vec<_>>()))
}

/// Triangles of a mesh in world space (`None`: not a readable triangle list).
fn world_triangles(mesh: &Mesh, world: &GlobalTransform) -> Option<(Vec<Vec3>, Vec<[u32; 3]>)> {
    if mesh.primitive_topology() != bevy::mesh::PrimitiveTopology::TriangleList {
        return None;
    }
    let VertexAttributeValues::Float32x3(p) = mesh.try_attribute(Mesh::ATTRIBUTE_POSITION).ok()? else {
        return None;
    };
    let m = world.affine();
    let positions: Vec<Vec3> = p.iter().map(|v| m.transform_point3(Vec3::from_array(*v))).collect();
    let idx: Vec<u32> = match mesh.try_indices_option().ok()? {
        Some(i) => i.iter().map(|i| i as u32).collect(),
        None => (0..positions.len() as u32).collect(),
    };
    Some((positions, idx.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect()))
}

#[allow(clippy::type_complexity)]
pub(crate) fn start_scene_builds(
    mut commands: Commands,
    scenes: Query<(Entity, &HosigScene, Option<&SceneNav>, Has<SceneDirty>), Without<SceneBuild>>,
    children: Query<&Children>,
    meshes: Query<(&Mesh3d, &GlobalTransform, Option<&Name>)>,
    excluded: Query<(), Or<(With<HosigObject>, With<HosigCharacter>)>>,
    objects: Query<(Entity, &HosigObject, &Transform, Option<&Carried>)>,
    assets: Option<Res<Assets<Mesh>>>,
    settings: Option<Res<super::HosigSettings>>,
) {
    let nice = settings.map_or(0, |s| s.background_nice);
    for (root, hs, nav, dirty) in &scenes {
        if nav.is_some() && !dirty {
            continue;
        }
        let scene = match &hs.source {
            HosigSceneSource::Triangles(t) => (**t).clone(),
            HosigSceneSource::Meshes => {
                let Some(assets) = assets.as_ref() else {
                    continue;
                };
                let mut scene = TriangleScene::new();
                let mut pending = false;
                let mut stack = vec![root];
                while let Some(e) = stack.pop() {
                    if excluded.contains(e) {
                        continue;
                    }
                    if let Ok((mesh, world, name)) = meshes.get(e) {
                        match assets.get(&mesh.0) {
                            None => pending = true,
                            Some(m) => {
                                if let Some((p, t)) = world_triangles(m, world) {
                                    let name = name.map_or_else(|| format!("mesh_{e}"), |n| n.as_str().to_string());
                                    if let Err(err) = scene.add_object(&name, &p, &t, Affine3A::IDENTITY) {
                                        warn!("bevy_hosig: scene mesh {e} skipped: {err}");
                                    }
                                }
                            }
                        }
                    }
                    if let Ok(c) = children.get(e) {
                        stack.extend(c.iter());
                    }
                }
                if pending || scene.objects().is_empty() {
                    // Meshes still loading: try again next frame.
                    commands.entity(root).insert(SceneDirty);
                    continue;
                }
                scene
            }
        };
        // A carried object counts where it rests, not where the hand holds it now.
        let objects: Vec<(Entity, String, Transform)> =
            objects.iter().map(|(e, o, t, c)| (e, o.kind.clone(), c.map_or(*t, |c| c.resting))).collect();
        let (cloud, map) = (hs.cloud.clone(), hs.map.clone());
        let task = AsyncComputeTaskPool::get().spawn(async move {
            super::priority::lower_current_thread(nice);
            let mut nav = NavScene::new(scene, cloud, map).map_err(|e| e.to_string())?;
            let mut ids = HashMap::new();
            for (e, kind, t) in objects {
                match object_geometry(&kind) {
                    Some((p, tri)) => match nav.add_object(&format!("object:{kind}:{e}"), &p, &tri, t.compute_affine())
                    {
                        Ok((id, _)) => {
                            ids.insert(e, id);
                        }
                        Err(err) => warn!("bevy_hosig: object {e} not added to the scene: {err}"),
                    },
                    None => warn!("bevy_hosig: object {e}: unknown kind `{kind}`"),
                }
            }
            Ok((nav, ids))
        });
        commands.entity(root).remove::<SceneDirty>().insert(SceneBuild(task));
    }
}

pub(crate) fn poll_scene_builds(
    mut commands: Commands,
    mut builds: Query<(Entity, &mut SceneBuild, Option<&SceneNav>)>,
) {
    for (e, mut build, old) in &mut builds {
        let Some(result) = check_ready(&mut build.0) else { continue };
        let mut ec = commands.entity(e);
        ec.remove::<SceneBuild>();
        match result {
            Ok((nav, objects)) => {
                let generation = old.map_or(0, |o| o.generation + 1);
                let revision = old.map_or(0, |o| o.revision + 1);
                ec.insert(SceneNav { nav: Arc::new(RwLock::new(nav)), objects, generation, revision });
            }
            Err(err) => error!("bevy_hosig: the scene of {e} cannot be built: {err}"),
        }
    }
}

/// Meshes that changed below a scene root, or a changed [`HosigScene`] (new triangles, settings),
/// mark it for a rebuild.
#[allow(clippy::type_complexity)]
pub(crate) fn mark_changed_scenes(
    mut commands: Commands,
    changed_roots: Query<Entity, (Changed<HosigScene>, With<SceneNav>)>,
    changed: Query<Entity, (With<Mesh3d>, Or<(Changed<Mesh3d>, Changed<GlobalTransform>)>)>,
    parents: Query<&ChildOf>,
    scenes: Query<(), (With<HosigScene>, With<SceneNav>)>,
    excluded: Query<(), Or<(With<HosigObject>, With<HosigCharacter>)>>,
) {
    for root in &changed_roots {
        commands.entity(root).insert(SceneDirty);
    }
    for e in &changed {
        let mut cur = e;
        for _ in 0..256 {
            if excluded.contains(cur) {
                break;
            }
            if scenes.contains(cur) {
                commands.entity(cur).insert(SceneDirty);
                break;
            }
            match parents.get(cur) {
                Ok(p) => cur = p.get(),
                Err(_) => break,
            }
        }
    }
}

/// Objects spawned, moved by game code, or despawned update the map incrementally (carried objects
/// keep their resting place until their task ends).
#[allow(clippy::type_complexity)]
pub(crate) fn sync_objects(
    mut scenes: Query<&mut SceneNav>,
    all: Query<(Entity, &HosigObject, &Transform, Has<Carried>)>,
    moved: Query<Entity, (With<HosigObject>, Changed<Transform>, Without<Carried>)>,
    mut removed: RemovedComponents<HosigObject>,
    mut pending: Local<Vec<Entity>>,
    mut pending_moves: Local<HashSet<Entity>>,
) {
    // Removals and moves wait while a planning task or a route check reads the scene; they are
    // not lost (a change is seen on one frame only).
    pending.extend(removed.read());
    pending_moves.extend(moved.iter());
    let mut all_applied = true;
    for mut sn in &mut scenes {
        let sn = &mut *sn;
        let Ok(mut nav) = sn.nav.try_write() else {
            all_applied = false;
            continue;
        };
        let mut changed = false;
        for e in pending.iter() {
            if let Some(id) = sn.objects.remove(e) {
                changed = true;
                if let Err(err) = nav.remove_object(id) {
                    warn!("bevy_hosig: removing object {e}: {err}");
                }
            }
        }
        // Every object not yet in the scene (also those spawned while it was being built).
        for (e, o, t, _) in &all {
            if sn.objects.contains_key(&e) {
                continue;
            }
            if let Some((p, tri)) = object_geometry(&o.kind) {
                match nav.add_object(&format!("object:{}:{e}", o.kind), &p, &tri, t.compute_affine()) {
                    Ok((id, _)) => {
                        sn.objects.insert(e, id);
                        changed = true;
                    }
                    Err(err) => warn!("bevy_hosig: object {e} not added: {err}"),
                }
            } else {
                warn!("bevy_hosig: object {e}: unknown kind `{}`", o.kind);
            }
        }
        for e in pending_moves.iter() {
            // A carried object keeps its resting place in the scene until its task ends.
            let Ok((_, _, t, false)) = all.get(*e) else { continue };
            if let Some(id) = sn.objects.get(e) {
                let target = t.compute_affine();
                let same = nav.scene().object(*id).is_ok_and(|o| o.transform.abs_diff_eq(target, 1e-5));
                if !same {
                    changed = true;
                    if let Err(err) = nav.move_object(*id, target) {
                        warn!("bevy_hosig: moving object {e}: {err}");
                    }
                }
            }
        }
        if changed {
            sn.revision += 1;
        }
    }
    if all_applied {
        pending.clear();
        pending_moves.clear();
    }
}
