//! The level as a navigation scene: the meshes below a [`HosigScene`] root (at any depth) become a
//! [`NavScene`] (triangles, point cloud, obstacle map), built on the async compute pool and rebuilt
//! when they change; [`HosigObject`]s are added to it, moved and removed incrementally.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, RwLock};

use bevy::ecs::relationship::Relationship;
use bevy::ecs::system::SystemParam;
use bevy::math::Affine3A;
use bevy::mesh::{Mesh3d, VertexAttributeValues};
use bevy::prelude::*;
use bevy::tasks::Task;
use bevy::tasks::futures::check_ready;

use super::HosigWorkers;
use super::{HosigRig, HosigSystems, configure_hosig_sets};
use crate::nav::{MapConfig, NavScene};
use crate::scene::objects::object_mesh;
use crate::scene::points::PointCloudConfig;
use crate::scene::{ObjectId, TriangleScene};
use bevy::ecs::schedule::{InternedScheduleLabel, ScheduleLabel};

/// Where a scene's geometry comes from.
/// Scene perception ([`HosigScene`] levels and [`HosigObject`]s into navigation scenes): builds on the
/// async compute pool, rebuilds when meshes change, object edits in batches off the main thread. The
/// level's meshes and the objects' entities are excluded from each other, and characters (entities
/// with a [`HosigRig`]) from both.
pub struct HosigScenePlugin {
    /// The schedule its systems run in ([`HosigSystems::Perceive`]).
    pub schedule: InternedScheduleLabel,
}

impl Default for HosigScenePlugin {
    fn default() -> Self {
        Self { schedule: Update.intern() }
    }
}

impl Plugin for HosigScenePlugin {
    fn build(&self, app: &mut App) {
        configure_hosig_sets(app, self.schedule);
        app.add_systems(
            self.schedule,
            (poll_scene_builds, start_scene_builds, mark_changed_scenes, sync_objects)
                .chain()
                .in_set(HosigSystems::Perceive),
        );
    }

    fn finish(&self, app: &mut App) {
        // After every build: the tasks plugin's workers (with its priority) when it is there, so
        // no second pool is made; normal-priority workers of its own when used alone.
        app.init_resource::<HosigWorkers>();
    }
}

type MovedObject = (With<HosigObject>, Changed<Transform>, Without<Carried>);
type SceneWithEdits<'a> = (&'a mut SceneNav, &'a mut SceneEdits, Has<SceneBuild>);

/// Where a [`HosigScene`]'s geometry comes from.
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
    /// The level's geometry.
    pub source: HosigSceneSource,
    /// How the scene is sampled into points (grasp and guidance queries).
    pub cloud: PointCloudConfig,
    /// The obstacle map's settings (cell size, heights, smoothing).
    pub map: MapConfig,
}

impl HosigScene {
    /// A level made of the meshes below the entity (a spawned glTF scene, say).
    pub fn from_meshes() -> Self {
        Self { source: HosigSceneSource::Meshes, cloud: PointCloudConfig::default(), map: MapConfig::default() }
    }

    /// A level made of these triangles.
    pub fn from_triangles(scene: TriangleScene) -> Self {
        Self { source: HosigSceneSource::Triangles(Arc::new(scene)), ..Self::from_meshes() }
    }
}

/// A movable object of kind `kind` (bottle, cup, mouse, book, bowl, can). Its `Transform` is its
/// base centre and yaw, in world space (the entity has no parent). Its shape is the kind's mesh.
#[derive(Component, Clone, Debug, Reflect)]
#[reflect(Component, Debug)]
#[require(Transform)]
pub struct HosigObject {
    /// The object kind (its shape, grasp style and size).
    pub kind: String,
}

/// The built navigation scene of a [`HosigScene`] and the scene ids of the objects in it.
#[derive(Component, Clone)]
pub struct SceneNav {
    /// The navigation scene (obstacle map, points, distance field), shared with background work.
    pub nav: Arc<RwLock<NavScene>>,
    /// The scene id of each object entity in it.
    pub objects: HashMap<Entity, ObjectId>,
    /// Counts rebuilds.
    pub generation: u64,
    /// Counts changes of the obstacle map: rebuilds and incremental object updates (running tasks
    /// check their routes when it changes).
    pub revision: u64,
}

/// An object being carried by a task: the scene keeps it at its resting place (`resting`, its
/// transform when the task took it) until the task ends, rebuilds included.
#[derive(Component, Clone, Copy, Debug, Reflect)]
#[reflect(Component, Debug)]
pub struct Carried {
    /// Where the object rested when the task took it.
    pub resting: Transform,
}

type BuildResult = Result<(NavScene, HashMap<Entity, ObjectId>), String>;

#[derive(Component)]
pub(crate) struct SceneBuild(Task<BuildResult>);

/// The scene must be (re)built.
#[derive(Component)]
pub(crate) struct SceneDirty;

/// Adds the object entity `e` of kind `kind` to the scene (`None`, with a warning: an unknown kind,
/// or a shape the scene refused).
fn add_scene_object(nav: &mut NavScene, e: Entity, kind: &str, transform: Affine3A) -> Option<ObjectId> {
    let Some((meshes, _)) = object_mesh(kind) else {
        warn!("bevy_hosig: object {e}: unknown kind `{kind}`");
        return None;
    };
    let (p, tri) = crate::task::testing::merge(&meshes.iter().map(|(_, m)| m).collect::<Vec<_>>());
    nav.add_object(&format!("object:{kind}:{e}"), &p, &tri, transform)
        .map(|(id, _)| id)
        .map_err(|err| warn!("bevy_hosig: object {e} not added to the scene: {err}"))
        .ok()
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

type SceneToBuild<'a> = (Entity, &'a HosigScene, Option<&'a SceneNav>, Has<SceneDirty>);
type ChangedMesh = (With<Mesh3d>, Or<(Changed<Mesh3d>, Changed<GlobalTransform>)>);
/// Entities that are never level geometry: objects and characters.
type NotLevel = Or<(With<HosigObject>, With<HosigRig>)>;
type ObjectState<'a> = (Entity, &'a HosigObject, &'a Transform, Option<&'a Carried>);

/// The geometry a scene build reads: the meshes below a root and the objects to add.
#[derive(SystemParam)]
struct LevelGeometry<'w, 's> {
    children: Query<'w, 's, &'static Children>,
    meshes: Query<'w, 's, (&'static Mesh3d, &'static GlobalTransform, Option<&'static Name>)>,
    excluded: Query<'w, 's, (), NotLevel>,
    objects: Query<'w, 's, ObjectState<'static>>,
    assets: Option<Res<'w, Assets<Mesh>>>,
}

fn start_scene_builds(
    mut commands: Commands,
    scenes: Query<SceneToBuild, Without<SceneBuild>>,
    geometry: LevelGeometry,
    workers: Res<HosigWorkers>,
) {
    let LevelGeometry { children, meshes, excluded, objects, assets } = geometry;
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
        let task = workers.spawn(async move {
            let mut nav = NavScene::new(scene, cloud, map).map_err(|e| e.to_string())?;
            let mut ids = HashMap::new();
            for (e, kind, t) in objects {
                if let Some(id) = add_scene_object(&mut nav, e, &kind, t.compute_affine()) {
                    ids.insert(e, id);
                }
            }
            Ok((nav, ids))
        });
        commands.entity(root).remove::<SceneDirty>().insert(SceneBuild(task));
    }
}

fn poll_scene_builds(
    mut commands: Commands,
    mut builds: Query<(Entity, &mut SceneBuild, Option<&SceneNav>, Option<&mut SceneEdits>)>,
) {
    for (e, mut build, old, edits) in &mut builds {
        let Some(result) = check_ready(&mut build.0) else { continue };
        let mut ec = commands.entity(e);
        ec.remove::<SceneBuild>();
        match result {
            Ok((nav, objects)) => {
                let generation = old.map_or(0, |o| o.generation + 1);
                let revision = old.map_or(0, |o| o.revision + 1);
                ec.insert(SceneNav { nav: Arc::new(RwLock::new(nav)), objects, generation, revision });
                // Changes queued during the build are applied to the new scene (those it already
                // saw are no-ops); objects it could not add are tried once more.
                match edits {
                    Some(mut edits) => {
                        edits.unaddable.clear();
                        edits.running = None;
                    }
                    None => {
                        ec.insert(SceneEdits::default());
                    }
                }
            }
            Err(err) => error!("bevy_hosig: the scene of {e} cannot be built: {err}"),
        }
    }
}

/// Meshes that changed below a scene root, or a changed [`HosigScene`] (new triangles, settings),
/// mark it for a rebuild.
fn mark_changed_scenes(
    mut commands: Commands,
    changed_roots: Query<Entity, (Changed<HosigScene>, With<SceneNav>)>,
    changed: Query<Entity, ChangedMesh>,
    parents: Query<&ChildOf>,
    scenes: Query<(), (With<HosigScene>, With<SceneNav>)>,
    excluded: Query<(), NotLevel>,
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

/// Object changes waiting to reach a scene's [`NavScene`], and the edit applying the last batch on
/// the async compute pool (sampling an added object and updating the obstacle map cost up to a few
/// milliseconds: too much for the main thread's frame).
#[derive(Component, Default)]
pub(crate) struct SceneEdits {
    removed: HashSet<Entity>,
    moved: HashSet<Entity>,
    /// Objects whose kind has no shape or whose shape the scene refused (not retried until a rebuild).
    unaddable: HashSet<Entity>,
    running: Option<Task<EditOutcome>>,
}

impl SceneEdits {
    /// Whether `object`, a [`HosigObject`] entity, is still on its way into the scene `nav`.
    pub(crate) fn is_adding(&self, nav: &SceneNav, object: Entity) -> bool {
        !nav.objects.contains_key(&object) && !self.unaddable.contains(&object)
    }
}

/// One batch of object changes for a scene.
#[derive(Default)]
struct EditBatch {
    /// The scene generation the batch was made for.
    generation: u64,
    remove: Vec<(Entity, ObjectId)>,
    add: Vec<(Entity, String, Affine3A)>,
    moves: Vec<(Entity, ObjectId, Affine3A)>,
}

impl EditBatch {
    fn is_empty(&self) -> bool {
        self.remove.is_empty() && self.add.is_empty() && self.moves.is_empty()
    }
}

enum EditOutcome {
    /// A planning task or route check was reading the scene: nothing was applied.
    Busy(EditBatch),
    Applied {
        generation: u64,
        removed: Vec<Entity>,
        added: Vec<(Entity, ObjectId)>,
        refused: Vec<Entity>,
        changed: bool,
    },
}

/// Applies a batch to the scene (on the async pool; never waits for the lock).
fn apply_edits(nav: &RwLock<NavScene>, batch: EditBatch) -> EditOutcome {
    let mut nav = match nav.try_write() {
        Ok(nav) => nav,
        Err(std::sync::TryLockError::WouldBlock) => return EditOutcome::Busy(batch),
        Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner(),
    };
    let mut changed = false;
    let mut removed = Vec::new();
    for (e, id) in batch.remove {
        if let Err(err) = nav.remove_object(id) {
            warn!("bevy_hosig: removing object {e}: {err}");
        }
        removed.push(e);
        changed = true;
    }
    let (mut added, mut refused) = (Vec::new(), Vec::new());
    for (e, kind, transform) in batch.add {
        match add_scene_object(&mut nav, e, &kind, transform) {
            Some(id) => {
                added.push((e, id));
                changed = true;
            }
            None => refused.push(e),
        }
    }
    for (e, id, transform) in batch.moves {
        if nav.scene().object(id).is_ok_and(|o| o.transform.abs_diff_eq(transform, 1e-5)) {
            continue;
        }
        match nav.move_object(id, transform) {
            Ok(_) => changed = true,
            Err(err) => warn!("bevy_hosig: moving object {e}: {err}"),
        }
    }
    EditOutcome::Applied { generation: batch.generation, removed, added, refused, changed }
}

/// Objects spawned, moved by game code, or despawned update the scene incrementally, in batches
/// applied on the async compute pool (carried objects keep their resting place until their task
/// ends). A change waits while the scene is being rebuilt (the rebuild reads every object as it is
/// when it starts) or while the previous batch is applied; none is lost (a change is seen on one
/// frame only).
fn sync_objects(
    mut scenes: Query<SceneWithEdits>,
    all: Query<(Entity, &HosigObject, &Transform, Has<Carried>)>,
    moved: Query<Entity, MovedObject>,
    mut removed: RemovedComponents<HosigObject>,
    workers: Res<HosigWorkers>,
) {
    let removed: Vec<Entity> = removed.read().collect();
    let moved: Vec<Entity> = moved.iter().collect();
    for (mut sn, mut edits, building) in &mut scenes {
        let (sn, edits) = (&mut *sn, &mut *edits);
        edits.removed.extend(&removed);
        edits.moved.extend(&moved);
        if let Some(task) = edits.running.as_mut() {
            let Some(outcome) = check_ready(task) else { continue };
            edits.running = None;
            match outcome {
                EditOutcome::Busy(batch) => {
                    edits.removed.extend(batch.remove.iter().map(|(e, _)| *e));
                    edits.moved.extend(batch.moves.iter().map(|(e, _, _)| *e));
                }
                // A batch made for an older generation was overtaken by the rebuild that started
                // after it (and read every object as it was then).
                EditOutcome::Applied { generation, .. } if generation != sn.generation => {}
                EditOutcome::Applied { removed, added, refused, changed, .. } => {
                    for e in removed {
                        sn.objects.remove(&e);
                    }
                    sn.objects.extend(added);
                    edits.unaddable.extend(refused);
                    if changed {
                        sn.revision += 1;
                    }
                }
            }
        }
        if building {
            continue;
        }
        let mut batch = EditBatch { generation: sn.generation, ..Default::default() };
        for e in edits.removed.drain() {
            edits.unaddable.remove(&e);
            if let Some(id) = sn.objects.get(&e) {
                batch.remove.push((e, *id));
            }
        }
        for (e, o, t, _) in &all {
            if edits.is_adding(sn, e) {
                batch.add.push((e, o.kind.clone(), t.compute_affine()));
            }
        }
        for e in edits.moved.drain() {
            // A carried object keeps its resting place in the scene until its task ends.
            if let (Ok((_, _, t, false)), Some(id)) = (all.get(e), sn.objects.get(&e)) {
                batch.moves.push((e, *id, t.compute_affine()));
            }
        }
        if batch.is_empty() {
            continue;
        }
        let nav = Arc::clone(&sn.nav);
        edits.running = Some(workers.spawn(async move { apply_edits(&nav, batch) }));
    }
}
