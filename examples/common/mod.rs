//! What the windowed examples share: options, the app with the HOSIG plugins, a procedural
//! apartment spawned as Bevy meshes plus its navigation scene and movable objects, characters,
//! cameras and the screenshot driver used under `xvfb-run`.

// Each example uses a part of this module.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Duration;

use bevy::asset::UnapprovedPathMode;
use bevy::gltf::GltfAssetLabel;
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy::time::TimeUpdateStrategy;
use bevy::world_serialization::WorldAssetRoot;
use bevy_hosig::motion::FPS;
use bevy_hosig::plugin::{ActiveTask, CurrentPose, HosigDebugPlugin};
use bevy_hosig::prelude::*;
use bevy_hosig::procedural::{Apartment, ApartmentConfig, generate_apartment};
use bevy_hosig::scene::SceneMetadata;
use bevy_hosig::scene::objects::Finish;
use bevy_hosig::scene::shapes::MeshData;
use bevy_hosig::skeleton::standing_pose;

pub const MANIFEST: &str = env!("CARGO_MANIFEST_DIR");

/// When a screenshot is taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShotTrigger {
    /// At this frame.
    Frame(u32),
    /// When a character has played `fraction` of the first span of this phase.
    Phase(TaskPhase, f32),
    /// When every task has ended (every character idle, queues empty).
    Done,
}

/// Command-line options common to the examples.
#[derive(Clone, Debug)]
pub struct Options {
    /// Screenshots to take; the app exits once all are saved.
    pub shots: Vec<(ShotTrigger, PathBuf)>,
    /// With screenshots: the last frame (shots not triggered by then are taken anyway and the app
    /// exits with an error). Defaults to the `--screenshot` frame, or 3000.
    pub frames: Option<u32>,
    pub rig: Option<PathBuf>,
    pub seed: u64,
    pub npcs: usize,
    /// Open the debug panel at start.
    pub debug: bool,
    /// Open it with the obstacle heat map shown.
    pub heat_map: bool,
    pub size: (u32, u32),
    /// With screenshots, stand in for the player's input (`task_commands`: scripted clicks);
    /// `--no-script` leaves the input to a real mouse and keyboard (e.g. `xdotool` under `xvfb-run`).
    pub scripted: bool,
}

impl Options {
    pub fn screenshot_mode(&self) -> bool {
        !self.shots.is_empty()
    }

    /// Whether scripted input stands in for the player's.
    pub fn scripted_input(&self) -> bool {
        self.screenshot_mode() && self.scripted
    }
}

pub const USAGE: &str = "options: --screenshot PATH --frames N (a PNG at frame N, then exit); \
     --screenshot-at PHASE=PATH (PHASE: approaching, grasping, carrying, placing, sitting, done; \
     repeatable; --frames N is then the last frame); --rig PATH; --seed N; --npcs N; --debug \
     (open the debug panel); --heat-map (open it with the obstacle heat map); --size WxH; --no-script \
     (with screenshots, no scripted input: drive the example with a real mouse and keyboard)";

fn phase_trigger(name: &str) -> Result<ShotTrigger, String> {
    Ok(match name {
        "approaching" => ShotTrigger::Phase(TaskPhase::Approaching, 0.5),
        "grasping" => ShotTrigger::Phase(TaskPhase::Grasping, 0.9),
        "carrying" => ShotTrigger::Phase(TaskPhase::Carrying, 0.5),
        "placing" => ShotTrigger::Phase(TaskPhase::Placing, 0.5),
        // Late in the span: seated, not still sitting down.
        "sitting" => ShotTrigger::Phase(TaskPhase::Sitting, 0.9),
        "done" => ShotTrigger::Done,
        other => return Err(format!("unknown phase `{other}` in --screenshot-at")),
    })
}

/// Parses the options; `defaults` gives the example's seed and character count.
pub fn parse_options(defaults: Options) -> Result<Options, String> {
    let mut o = defaults;
    let mut plain_shot = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--screenshot" => plain_shot = Some(PathBuf::from(value()?)),
            "--screenshot-at" => {
                let v = value()?;
                let (phase, path) = v.split_once('=').ok_or("--screenshot-at needs PHASE=PATH")?;
                o.shots.push((phase_trigger(phase)?, PathBuf::from(path)));
            }
            "--frames" => o.frames = Some(value()?.parse().map_err(|_| "--frames needs a number".to_string())?),
            "--rig" => o.rig = Some(PathBuf::from(value()?)),
            "--seed" => o.seed = value()?.parse().map_err(|_| "--seed needs a number".to_string())?,
            "--npcs" => o.npcs = value()?.parse().map_err(|_| "--npcs needs a number".to_string())?,
            "--debug" => o.debug = true,
            "--no-script" => o.scripted = false,
            "--heat-map" => {
                o.debug = true;
                o.heat_map = true;
            }
            "--size" => {
                let v = value()?;
                let (w, h) = v.split_once('x').ok_or("--size needs WxH")?;
                o.size = (w.parse().map_err(|_| "bad --size")?, h.parse().map_err(|_| "bad --size")?);
            }
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown option {other}; {USAGE}")),
        }
    }
    if let Some(p) = plain_shot {
        o.shots.push((ShotTrigger::Frame(o.frames.unwrap_or(60)), p));
    }
    Ok(o)
}

pub fn defaults(seed: u64, npcs: usize) -> Options {
    Options {
        shots: Vec::new(),
        frames: None,
        rig: None,
        seed,
        npcs,
        debug: false,
        heat_map: false,
        size: (960, 540),
        scripted: true,
    }
}

/// Options or a clear message and exit code 2.
pub fn options_or_exit(name: &str, defaults: Options) -> Options {
    match parse_options(defaults) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("{name}: {e}");
            std::process::exit(2);
        }
    }
}

/// The app: default plugins, the HOSIG pipeline with the shipped models, the debug view, lights'
/// ambient, and (with screenshots) fixed 30 fps steps and the screenshot driver.
pub fn base_app(title: &str, options: &Options) -> App {
    // SAFETY: called from `main` before the app exists, so before any other thread.
    unsafe { bevy_hosig::single_threaded_candle() };
    let mut app = App::new();
    app.add_plugins(
        DefaultPlugins
            .set(WindowPlugin {
                primary_window: Some(Window { title: title.into(), resolution: options.size.into(), ..default() }),
                ..default()
            })
            .set(AssetPlugin {
                file_path: format!("{MANIFEST}/assets"),
                // The custom rig lives outside the assets folder.
                unapproved_path_mode: UnapprovedPathMode::Allow,
                ..default()
            }),
    )
    // The shipped models, loaded as assets from the assets folder above.
    .add_plugins(HosigPlugins::default())
    .add_plugins(HosigDebugPlugin { open: options.debug, ..default() })
    .insert_resource(GlobalAmbientLight { brightness: 500.0, ..default() })
    .insert_resource(ClearColor(Color::srgb(0.78, 0.84, 0.9)))
    .add_systems(Update, print_task_messages.after(HosigSystems::Apply));
    if options.heat_map {
        app.world_mut().resource_mut::<bevy_hosig::plugin::HosigDebugView>().heat_map = true;
    }
    if options.screenshot_mode() {
        // Fixed 30 fps steps: the pictures do not depend on how slowly the machine renders (playback
        // waits for the sampler when it falls behind, so motion is never skipped).
        app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 30.0)));
        let last = options.frames.unwrap_or_else(|| {
            options
                .shots
                .iter()
                .map(|(t, _)| match t {
                    ShotTrigger::Frame(n) => *n,
                    _ => 3000,
                })
                .max()
                .unwrap_or(3000)
        });
        app.insert_resource(Shots {
            list: options
                .shots
                .iter()
                .map(|(t, p)| PendingShot { trigger: *t, path: p.clone(), taken_at: None })
                .collect(),
            frame: 0,
            last_frame: last,
            ended_tasks: 0,
            idle_frames: 0,
            failed: false,
            always_render: !options.scripted,
        })
        .add_systems(Update, drive_screenshots.after(HosigSystems::Apply));
    }
    app
}

fn print_task_messages(
    names: Query<&Name>,
    mut started: MessageReader<TaskStarted>,
    mut progress: MessageReader<TaskProgress>,
    mut completed: MessageReader<TaskCompleted>,
    mut failed: MessageReader<TaskFailed>,
    mut shots: Option<ResMut<Shots>>,
) {
    let who = |e: Entity| names.get(e).map_or_else(|_| format!("{e}"), |n| n.as_str().to_string());
    for m in started.read() {
        info!("{}: task {} started", who(m.character), m.task.0);
    }
    for m in progress.read() {
        info!("{}: task {} {:?}", who(m.character), m.task.0, m.phase);
    }
    for m in completed.read() {
        let p = m.planned_pelvis;
        info!("{}: task {} completed, pelvis at ({:.2}, {:.2})", who(m.character), m.task.0, p.x, p.z);
        if let Some(s) = shots.as_mut() {
            s.ended_tasks += 1;
        }
    }
    for m in failed.read() {
        warn!("{}: task {} failed: {}", who(m.character), m.task.0, m.reason);
        if let Some(s) = shots.as_mut() {
            s.ended_tasks += 1;
        }
    }
}

struct PendingShot {
    trigger: ShotTrigger,
    path: PathBuf,
    taken_at: Option<u32>,
}

#[derive(Resource)]
pub struct Shots {
    list: Vec<PendingShot>,
    frame: u32,
    last_frame: u32,
    ended_tasks: usize,
    idle_frames: u32,
    failed: bool,
    /// Render every frame (real input drives the example: its clicks need an active camera).
    always_render: bool,
}

fn phase_reached(active: &ActiveTask, phase: TaskPhase, fraction: f32) -> bool {
    let played = (active.timeline.time_s * FPS) as usize;
    active.timeline.spans.iter().find(|s| s.phase == phase).is_some_and(|s| {
        let at = s.start + ((s.end - s.start) as f32 * fraction) as usize;
        played >= at && played < s.end + 30 && active.timeline.frames.len() > at
    })
}

/// Frames a camera renders before a shot (shadows, pipelines and the camera easing settle).
const RENDER_AHEAD: usize = 8;
/// Frames rendered at start, so that every pipeline is compiled before the first shot.
const WARM_UP: u32 = 30;

/// Whether `shot` is due within [`RENDER_AHEAD`] frames.
fn shot_soon(trigger: ShotTrigger, frame: u32, characters: &[(Option<&ActiveTask>, bool)]) -> bool {
    match trigger {
        ShotTrigger::Frame(n) => frame as usize + RENDER_AHEAD >= n as usize,
        ShotTrigger::Phase(p, f) => characters.iter().any(|(a, _)| {
            a.is_some_and(|a| {
                let played = (a.timeline.time_s * FPS) as usize;
                a.timeline.spans.iter().find(|s| s.phase == p).is_some_and(|s| {
                    let at = s.start + ((s.end - s.start) as f32 * f) as usize;
                    played + RENDER_AHEAD >= at && played < s.end + 30
                })
            })
        }),
        ShotTrigger::Done => characters.iter().all(|(a, queued)| {
            !queued
                && a.is_none_or(|a| {
                    a.timeline.generation_done
                        && (a.timeline.time_s * FPS) as usize + RENDER_AHEAD >= a.timeline.total_frames
                })
        }),
    }
}

fn drive_screenshots(
    mut commands: Commands,
    mut shots: ResMut<Shots>,
    characters: Query<(Option<&ActiveTask>, &TaskQueue), With<HosigCharacter>>,
    mut cameras: Query<&mut Camera>,
    mut exit: MessageWriter<AppExit>,
) {
    let shots = &mut *shots;
    shots.frame += 1;
    let frame = shots.frame;
    let idle = characters.iter().all(|(a, q)| a.is_none() && q.tasks.is_empty());
    shots.idle_frames = if idle && shots.ended_tasks > 0 { shots.idle_frames + 1 } else { 0 };
    let last = frame >= shots.last_frame;
    // Software renderers take most of a second per frame: the cameras render only while warming up
    // and around the shots (the simulation runs every frame either way), unless real input drives
    // the example (a click is cast from the active camera).
    let states: Vec<(Option<&ActiveTask>, bool)> = characters.iter().map(|(a, q)| (a, !q.tasks.is_empty())).collect();
    let recent = shots.list.iter().filter_map(|s| s.taken_at).any(|t| frame <= t + 3);
    let render = shots.always_render
        || frame <= WARM_UP
        || recent
        || frame as usize + RENDER_AHEAD >= shots.last_frame as usize
        || shots.list.iter().any(|s| s.taken_at.is_none() && shot_soon(s.trigger, frame, &states));
    for mut camera in &mut cameras {
        if camera.is_active != render {
            camera.is_active = render;
        }
    }
    for shot in shots.list.iter_mut().filter(|s| s.taken_at.is_none()) {
        let due = match shot.trigger {
            ShotTrigger::Frame(n) => frame >= n,
            ShotTrigger::Phase(p, f) => characters.iter().any(|(a, _)| a.is_some_and(|a| phase_reached(a, p, f))),
            // A few frames after the end, so that the last pose has been applied and rendered.
            ShotTrigger::Done => shots.idle_frames >= 5,
        };
        if due || last {
            if !due {
                error!(
                    "screenshot {}: {:?} not reached by frame {frame}; taken anyway",
                    shot.path.display(),
                    shot.trigger
                );
                shots.failed = true;
            }
            info!("screenshot {} at frame {frame}", shot.path.display());
            commands.spawn(Screenshot::primary_window()).observe(save_to_disk(shot.path.clone()));
            shot.taken_at = Some(frame);
        }
    }
    let all_taken = shots.list.iter().all(|s| s.taken_at.is_some());
    let latest = shots.list.iter().filter_map(|s| s.taken_at).max().unwrap_or(0);
    // Give the captures a few frames to reach the disk.
    let saved = shots.list.iter().all(|s| s.path.exists() && s.taken_at.is_some_and(|t| frame > t + 2));
    if all_taken && (saved || frame > latest + 120) {
        exit.write(if shots.failed { AppExit::error() } else { AppExit::Success });
    }
}

// ---- the apartment ---------------------------------------------------------------------------------

/// A spawned apartment: its metadata and its movable objects by metadata id.
pub struct Level {
    pub metadata: SceneMetadata,
    pub objects: HashMap<String, Entity>,
    pub root: Entity,
}

fn bevy_mesh(mesh: &MeshData, cut: Option<f32>) -> Mesh {
    let mut positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| p.to_array()).collect();
    let normals: Vec<[f32; 3]> = mesh.normals.iter().map(|n| n.to_array()).collect();
    let mut triangles: Vec<[u32; 3]> = mesh.triangles.clone();
    if let Some(cut) = cut {
        // A cut-away: what lies wholly above the cut (lintels) goes, the rest is lowered to it, so
        // that the camera sees into the rooms. Only the picture changes; navigation keeps the walls.
        triangles.retain(|t| t.iter().any(|i| mesh.positions.get(*i as usize).is_some_and(|p| p.y < cut)));
        for p in &mut positions {
            p[1] = p[1].min(cut);
        }
    }
    let mut m = Mesh::new(PrimitiveTopology::TriangleList, default())
        .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
        .with_inserted_indices(Indices::U32(triangles.into_iter().flatten().collect()));
    if normals.len() == mesh.positions.len() {
        m.insert_attribute(Mesh::ATTRIBUTE_NORMAL, normals);
    } else {
        m.compute_flat_normals();
    }
    m
}

fn finish_material(finish: Finish) -> StandardMaterial {
    let m = finish.material();
    let [r, g, b, a] = m.base_color;
    StandardMaterial {
        base_color: Color::linear_rgba(r, g, b, a),
        perceptual_roughness: m.roughness,
        metallic: m.metallic,
        double_sided: m.double_sided,
        cull_mode: if m.double_sided { None } else { Some(bevy::render::render_resource::Face::Back) },
        ..default()
    }
}

/// The value, or (logging the error under the example's `name`) a request to exit with an error.
pub fn ok_or_exit<T>(result: Result<T, String>, name: &str, exit: &mut MessageWriter<AppExit>) -> Option<T> {
    match result {
        Ok(v) => Some(v),
        Err(e) => {
            error!("{name}: {e}");
            exit.write(AppExit::error());
            None
        }
    }
}

/// Spawns apartment `seed`: meshes (walls cut at `wall_cut` metres for the camera), a
/// [`HosigScene`] of its furniture and structure, and a [`HosigObject`] for every small object.
pub fn spawn_apartment(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    seed: u64,
    wall_cut: Option<f32>,
) -> Result<Level, String> {
    let apartment = generate_apartment(seed, &ApartmentConfig::default()).map_err(|e| e.to_string())?;
    let floor = apartment.metadata.floor_height;
    let (object_parts, level_parts): (Vec<_>, Vec<_>) =
        apartment.parts.iter().cloned().partition(|p| p.name.starts_with("object:"));
    // The level's triangles without the small objects: those join the scene as HosigObjects.
    let level = Apartment { parts: level_parts.clone(), metadata: apartment.metadata.clone() };
    let scene = level.to_scene().map_err(|e| e.to_string())?;
    let root = commands.spawn((Name::new(format!("apartment {seed}")), HosigScene::from_triangles(scene))).id();
    let mut cache: HashMap<Finish, Handle<StandardMaterial>> = HashMap::new();
    let mut material = |f: Finish, materials: &mut Assets<StandardMaterial>| {
        cache.entry(f).or_insert_with(|| materials.add(finish_material(f))).clone()
    };
    // The visible meshes are not below the scene root: its geometry is given as triangles.
    let visuals = commands.spawn((Name::new("apartment meshes"), Transform::default(), Visibility::default())).id();
    for part in &level_parts {
        let cut = if part.name == "structure:walls" { wall_cut } else { None };
        let t = Transform::from_translation(part.translation + Vec3::Y * floor)
            .with_rotation(Quat::from_rotation_y(part.yaw));
        for (finish, mesh) in &part.meshes {
            if mesh.triangles.is_empty() {
                continue;
            }
            let child = commands
                .spawn((
                    Name::new(part.name.clone()),
                    Mesh3d(meshes.add(bevy_mesh(mesh, cut))),
                    MeshMaterial3d(material(*finish, materials)),
                    t,
                ))
                .id();
            commands.entity(visuals).add_child(child);
        }
    }
    let mut objects = HashMap::new();
    for part in &object_parts {
        let mut it = part.name.split(':');
        let (Some(_), Some(kind), Some(id)) = (it.next(), it.next(), it.next()) else { continue };
        let e = commands
            .spawn((
                Name::new(format!("{kind} {id}")),
                HosigObject { kind: kind.to_string() },
                Transform::from_translation(part.translation + Vec3::Y * floor)
                    .with_rotation(Quat::from_rotation_y(part.yaw)),
                Visibility::default(),
            ))
            .id();
        for (finish, mesh) in &part.meshes {
            let child = commands
                .spawn((Mesh3d(meshes.add(bevy_mesh(mesh, None))), MeshMaterial3d(material(*finish, materials))))
                .id();
            commands.entity(e).add_child(child);
        }
        objects.insert(id.to_string(), e);
    }
    Ok(Level { metadata: apartment.metadata, objects, root })
}

/// Spawns a small object of `kind` at `position` (its base centre) with its procedural mesh.
pub fn spawn_object(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    kind: &str,
    name: &str,
    position: Vec3,
    yaw: f32,
) -> Option<Entity> {
    let (parts, _) = bevy_hosig::scene::objects::object_mesh(kind)?;
    let e = commands
        .spawn((
            Name::new(name.to_string()),
            HosigObject { kind: kind.to_string() },
            Transform::from_translation(position).with_rotation(Quat::from_rotation_y(yaw)),
            Visibility::default(),
        ))
        .id();
    for (finish, mesh) in &parts {
        let child = commands
            .spawn((Mesh3d(meshes.add(bevy_mesh(mesh, None))), MeshMaterial3d(materials.add(finish_material(*finish)))))
            .id();
        commands.entity(e).add_child(child);
    }
    Some(e)
}

/// Sun and fill lights for the apartment (shadows from the sun only: software renderers are slow).
pub fn spawn_lights(commands: &mut Commands, centre: Vec3) {
    commands.spawn((
        DirectionalLight { illuminance: 7000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_translation(centre + Vec3::new(3.0, 9.0, 5.0)).looking_at(centre, Vec3::Y),
    ));
    commands.spawn((
        DirectionalLight { illuminance: 1800.0, shadow_maps_enabled: false, ..default() },
        Transform::from_translation(centre + Vec3::new(-4.0, 6.0, -3.0)).looking_at(centre, Vec3::Y),
    ));
}

/// Spawns a task-taking character from a skinned glTF (`rig`: an asset path or an absolute file).
pub fn spawn_character(
    commands: &mut Commands,
    assets: &AssetServer,
    rig: &str,
    name: &str,
    at: Vec3,
    yaw: f32,
) -> Entity {
    commands
        .spawn((
            Name::new(name.to_string()),
            WorldAssetRoot(assets.load(GltfAssetLabel::Scene(0).from_asset(rig.to_string()))),
            HosigCharacter,
            // Stand naturally (not in the bind pose) until the first task's motion arrives.
            CurrentPose(Some(standing_pose(&Skeleton::canonical()))),
            Transform::from_translation(at).with_rotation(Quat::from_rotation_y(yaw)),
            Visibility::default(),
        ))
        .id()
}

/// A camera that keeps `target` in view from a fixed world offset, easing after it.
#[derive(Component, Clone, Copy, Debug)]
pub struct FollowCamera {
    pub target: Entity,
    pub offset: Vec3,
    pub look_height: f32,
    /// Fraction of the way to the goal per 30 fps frame.
    pub ease: f32,
}

pub fn follow_camera(
    time: Res<Time>,
    targets: Query<&Transform, Without<FollowCamera>>,
    mut cameras: Query<(&mut Transform, &FollowCamera)>,
) {
    for (mut cam, follow) in &mut cameras {
        let Ok(t) = targets.get(follow.target) else { continue };
        let look = t.translation + Vec3::Y * follow.look_height;
        let goal = look + follow.offset;
        let k = 1.0 - (1.0 - follow.ease).powf(time.delta_secs() * 30.0);
        let pos = cam.translation.lerp(goal, k.clamp(0.0, 1.0));
        *cam = Transform::from_translation(pos).looking_at(look, Vec3::Y);
    }
}

/// The rig path to load: an absolute file (any location) or our humanoid.
pub fn rig_asset(rig: Option<&PathBuf>) -> String {
    match rig {
        Some(p) => std::path::absolute(p).unwrap_or(p.clone()).to_string_lossy().into_owned(),
        None => "models/humanoid.glb".to_string(),
    }
}

/// The centre of a surface's top, pulled `inset` metres from its edges towards `towards`
/// (clamped inside the surface).
pub fn surface_point(meta: &SceneMetadata, id: &str, towards: Vec2, inset: f32) -> Option<Vec3> {
    let s = meta.surfaces.iter().find(|s| s.id == id)?;
    let (lo, hi) = (Vec2::from_array(s.min) + inset, Vec2::from_array(s.max) - inset);
    let p = towards.clamp(lo.min(hi), hi.max(lo));
    Some(Vec3::new(p.x, s.height, p.y))
}

// ---- the kitchen scenario (apartment, custom_rig) -------------------------------------------------

/// What the kitchen scenario found in the apartment's metadata.
#[derive(Clone, Debug)]
pub struct KitchenTasks {
    pub start: Vec2,
    pub bottle: String,
    pub bottle_yaw: f32,
    pub bottle_target: Vec3,
    pub cup_at: Vec3,
    pub cup_target: Vec3,
    pub chair: String,
}

/// Picks the scenario from the metadata: a bottle on a kitchen counter, the dining table in the same
/// room, a shelf board at hand height there, and the chair nearest that shelf.
pub fn kitchen_tasks(meta: &SceneMetadata) -> Result<KitchenTasks, String> {
    let surface = |id: &str| meta.surfaces.iter().find(|s| s.id == id);
    let bottle = meta
        .objects
        .iter()
        .find(|o| o.kind == "bottle" && surface(&o.surface).is_some_and(|s| s.furniture.contains(":counter:")))
        .ok_or("no bottle on a kitchen counter in this apartment (try --seed 1)")?;
    let room = surface(&bottle.surface).map(|s| s.room.clone()).unwrap_or_default();
    let bottle_at = Vec3::from_array(bottle.position);
    let table = meta
        .surfaces
        .iter()
        .find(|s| s.room == room && s.furniture.contains(":dining_table:"))
        .ok_or("no dining table in the kitchen (try --seed 1)")?;
    let shelf = meta
        .surfaces
        .iter()
        .filter(|s| s.room == room && s.furniture.contains("shelf") && (0.8..=1.4).contains(&s.height))
        .min_by(|a, b| {
            let d = |s: &bevy_hosig::scene::metadata::Surface| {
                ((Vec2::from_array(s.min) + Vec2::from_array(s.max)) * 0.5).distance(bottle_at.xz())
            };
            d(a).total_cmp(&d(b))
        })
        .ok_or("no shelf board at hand height in the kitchen (try --seed 1)")?;
    let bottle_target = surface_point(meta, &table.id, bottle_at.xz(), 0.12).ok_or("bad table")?;
    let shelf_centre = (Vec2::from_array(shelf.min) + Vec2::from_array(shelf.max)) * 0.5;
    let (table_lo, table_hi) = (Vec2::from_array(table.min), Vec2::from_array(table.max));
    // The cup starts at the table's end away from the bottle's target, on the same long side.
    let far_z = if bottle_target.z - table_lo.y > table_hi.y - bottle_target.z { table_lo.y } else { table_hi.y };
    let far = Vec2::new(bottle_target.x, far_z);
    let cup_at = surface_point(meta, &table.id, far, 0.14).ok_or("bad table")?;
    let cup_target = surface_point(meta, &shelf.id, bottle_target.xz(), 0.1).ok_or("bad shelf")?;
    let chair = meta
        .chairs
        .iter()
        .filter(|c| c.room == room && c.kind == "chair")
        .min_by(|a, b| {
            let d = |c: &bevy_hosig::scene::metadata::Chair| Vec3::from_array(c.position).xz().distance(shelf_centre);
            d(a).total_cmp(&d(b))
        })
        .ok_or("no chair in the kitchen (try --seed 1)")?;
    let start = meta
        .free_points
        .iter()
        .zip(&meta.free_point_rooms)
        .filter(|(_, r)| **r == room)
        .map(|(p, _)| Vec2::from_array(*p))
        .max_by(|a, b| a.distance(bottle_at.xz()).total_cmp(&b.distance(bottle_at.xz())))
        .ok_or("no free standing point in the kitchen")?;
    Ok(KitchenTasks {
        start,
        bottle: bottle.id.clone(),
        bottle_yaw: bottle.yaw_deg.to_radians(),
        bottle_target,
        cup_at,
        cup_target,
        chair: chair.id.clone(),
    })
}

/// What a kitchen example builds at startup, once the apartment is spawned and its kitchen found.
pub struct KitchenStartup<'a, 'w, 's, 'x> {
    pub commands: &'a mut Commands<'w, 's>,
    pub assets: &'a AssetServer,
    pub meshes: &'a mut Assets<Mesh>,
    pub materials: &'a mut Assets<StandardMaterial>,
    pub exit: &'a mut MessageWriter<'x, AppExit>,
    pub level: Level,
    pub kitchen: KitchenTasks,
}

/// At startup: apartment `options.seed` (walls cut at 1.1 m), its kitchen scenario found
/// ([`kitchen_tasks`]), then `build` (an error exits the app with it, under `name`).
pub fn add_kitchen_startup(
    app: &mut App,
    options: &Options,
    name: &'static str,
    build: impl Fn(KitchenStartup) + Send + Sync + 'static,
) {
    let seed = options.seed;
    app.add_systems(
        Startup,
        move |mut commands: Commands,
              assets: Res<AssetServer>,
              mut meshes: ResMut<Assets<Mesh>>,
              mut materials: ResMut<Assets<StandardMaterial>>,
              mut exit: MessageWriter<AppExit>| {
            let result = spawn_apartment(&mut commands, &mut meshes, &mut materials, seed, Some(1.1))
                .and_then(|level| kitchen_tasks(&level.metadata).map(|k| (level, k)));
            let Some((level, kitchen)) = ok_or_exit(result, name, &mut exit) else { return };
            info!("{name}: scenario {kitchen:?}");
            build(KitchenStartup {
                commands: &mut commands,
                assets: &assets,
                meshes: &mut meshes,
                materials: &mut materials,
                exit: &mut exit,
                level,
                kitchen,
            });
        },
    );
}

/// The main demo's content: apartment `options.seed`, one character (`rig`) with three queued tasks
/// (bottle from the counter to the dining table, a cup from the table to a shelf, sit on a chair),
/// a camera following it.
pub fn add_kitchen_scenario(app: &mut App, options: &Options, rig: String, name: &'static str) {
    add_kitchen_startup(app, options, name, move |s| {
        let KitchenStartup { commands, assets, meshes, materials, exit, level, kitchen: k } = s;
        let Some(&bottle) = level.objects.get(&k.bottle) else {
            error!("{name}: the bottle {} was not spawned", k.bottle);
            exit.write(AppExit::error());
            return;
        };
        let Some(cup) = spawn_object(commands, meshes, materials, "cup", "cup (demo)", k.cup_at, 0.4) else {
            exit.write(AppExit::error());
            return;
        };
        let start = Vec3::new(k.start.x, level.metadata.floor_height, k.start.y);
        let to_bottle = k.bottle_target.xz() - k.start;
        let npc = spawn_character(commands, assets, &rig, "npc", start, to_bottle.x.atan2(to_bottle.y));
        let mut queue = TaskQueue::default();
        queue.push(HosigTask::Relocate {
            object: bottle,
            target: bevy_hosig::grasp::ObjectPose::new(k.bottle_target, k.bottle_yaw),
        });
        queue.push(HosigTask::Relocate { object: cup, target: bevy_hosig::grasp::ObjectPose::new(k.cup_target, 0.4) });
        queue.push(HosigTask::SitOn { chair: ChairRef::Id(k.chair.clone()) });
        commands.entity(npc).insert(queue);
        let offset = Vec3::new(-2.3, 1.9, -2.0);
        commands.spawn((
            Camera3d::default(),
            FollowCamera { target: npc, offset, look_height: 0.9, ease: 0.08 },
            Transform::from_translation(start + Vec3::Y * 0.9 + offset).looking_at(start + Vec3::Y * 0.9, Vec3::Y),
        ));
        let c = (Vec3::from_array(level.metadata.bounds.min) + Vec3::from_array(level.metadata.bounds.max)) * 0.5;
        spawn_lights(commands, Vec3::new(start.x, 0.0, start.z).lerp(c, 0.3));
    });
    app.add_systems(PostUpdate, follow_camera.before(bevy::transform::TransformSystems::Propagate));
}
