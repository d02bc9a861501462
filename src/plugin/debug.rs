//! The debug view (feature `viewer`): an egui panel with each character's task, phase, progress,
//! queue and segment timings; gizmo overlays (obstacle heat map, planned route and waypoints,
//! sampled pelvis path, grasp anchors and grasp poses); and a small panel that issues tasks from
//! clicks in the level (go to a floor point, relocate an object to a surface point, sit on a chair).
//!
//! It only reads what the task pipeline exposes ([`ActiveTask`] and its plan, [`TaskQueue`],
//! [`SceneNav`], [`HosigStats`], the task messages) and issues tasks through the same observer
//! events as game code; it changes nothing else.
//!
//! Add it next to [`HosigPlugins`](super::HosigPlugins); F3 (by default) shows and hides the panel.

use std::collections::VecDeque;
use std::fmt::Write as _;

use bevy::asset::RenderAssetUsages;
use bevy::ecs::system::SystemParam;
use bevy::image::{Image, ImageSampler};
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use bevy::window::PrimaryWindow;
use bevy_egui::input::EguiWantsInput;
use bevy_egui::{EguiContexts, EguiPlugin, EguiPrimaryContextPass, egui};

use super::scene::{HosigObject, SceneNav};
use super::tasks::{
    ActiveTask, CancelTask, HosigCharacter, HosigStats, HosigTask, IssueTask, TaskCompleted, TaskFailed, TaskId,
    TaskProgress, TaskQueue, TaskStarted,
};
use crate::grasp::ObjectPose;
use crate::motion::FPS;
use crate::nav::Cell;
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{PARENTS, Pose, Skeleton};
use crate::task::{ChairRef, TaskPhase};

/// Adds the debug view (and `EguiPlugin` when it is not there yet).
pub struct HosigDebugPlugin {
    /// Shows and hides the panel.
    pub toggle_key: KeyCode,
    /// Whether the panel is open at start.
    pub open: bool,
}

impl Default for HosigDebugPlugin {
    fn default() -> Self {
        Self { toggle_key: KeyCode::F3, open: false }
    }
}

impl Plugin for HosigDebugPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<EguiPlugin>() {
            app.add_plugins(EguiPlugin::default());
        }
        app.insert_resource(HosigDebugView { open: self.open, toggle_key: self.toggle_key, ..default() })
            .add_systems(Update, (toggle_panel, handle_clicks).chain())
            .add_systems(
                PostUpdate,
                (log_messages, track_tasks, update_heat_map, draw_overlays)
                    .chain()
                    .before(bevy::transform::TransformSystems::Propagate),
            )
            .add_systems(EguiPrimaryContextPass, debug_panel);
    }
}

/// What a click in the level does.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ClickMode {
    /// Clicks go to the game.
    #[default]
    Off,
    /// The selected character walks to the clicked floor point.
    GoTo,
    /// The first click picks an object (or pick it in the list), the next the surface point it goes to.
    Relocate,
    /// The selected character sits on the clicked chair.
    SitOn,
}

/// The debug view's state; game code may set it (open the view, switch overlays on). The overlays
/// are drawn while the view is open.
#[derive(Resource, Clone, Debug)]
pub struct HosigDebugView {
    /// Whether the panels and overlays are shown.
    pub open: bool,
    /// The key that opens and closes the view (F3 by default).
    pub toggle_key: KeyCode,
    /// Obstacle map as a coloured overlay on the floor.
    pub heat_map: bool,
    /// The planned route: key points, waypoints, dense polyline.
    pub route: bool,
    /// The pelvis path of the frames sampled so far.
    pub sampled_path: bool,
    /// Grasp anchors at pick-up and placement and the grasp poses as stick figures.
    pub anchors: bool,
    /// The character whose tasks the click panel issues.
    pub selected: Option<Entity>,
    /// What a click on the floor does.
    pub click: ClickMode,
    /// The object a relocation click moves.
    pub object: Option<Entity>,
    /// Issued tasks replace the current one (otherwise they queue).
    pub replace: bool,
    /// What the last click did.
    pub status: String,
    log: VecDeque<String>,
    /// The selection the panel last showed (its character sections follow a new selection).
    shown_selection: Option<Entity>,
}

impl Default for HosigDebugView {
    fn default() -> Self {
        Self {
            open: false,
            toggle_key: KeyCode::F3,
            heat_map: false,
            route: true,
            sampled_path: true,
            anchors: true,
            selected: None,
            click: ClickMode::Off,
            object: None,
            replace: true,
            status: String::new(),
            log: VecDeque::new(),
            shown_selection: None,
        }
    }
}

/// A batch of frames that became ready for playback.
#[derive(Clone, Copy, Debug)]
struct SegmentInfo {
    first: usize,
    end: usize,
    /// Real seconds since the task started.
    ready_at: f32,
    /// Seconds of motion that were still queued before playback would have reached this batch
    /// (negative: playback had to wait).
    lead: f32,
}

/// Per-character bookkeeping of the view.
#[derive(Component, Default)]
struct DebugTrack {
    task: Option<TaskId>,
    started_real: f32,
    frames_seen: usize,
    segments: Vec<SegmentInfo>,
}

/// The heat map overlay's entity and image.
#[derive(Resource)]
struct HeatMap {
    entity: Entity,
    image: Handle<Image>,
    material: Handle<StandardMaterial>,
    /// A cheap fingerprint of the map it shows, to skip unchanged rebuilds.
    fingerprint: u64,
    since_check: f32,
}

const LOG_LINES: usize = 12;

fn toggle_panel(keys: Res<ButtonInput<KeyCode>>, mut view: ResMut<HosigDebugView>) {
    if keys.just_pressed(view.toggle_key) {
        view.open = !view.open;
    }
}

fn push_log(view: &mut HosigDebugView, line: String) {
    view.log.push_back(line);
    while view.log.len() > LOG_LINES {
        view.log.pop_front();
    }
}

fn log_messages(
    mut view: ResMut<HosigDebugView>,
    names: Query<&Name>,
    mut started: MessageReader<TaskStarted>,
    mut progress: MessageReader<TaskProgress>,
    mut completed: MessageReader<TaskCompleted>,
    mut failed: MessageReader<TaskFailed>,
) {
    let who = |e: Entity| names.get(e).map_or_else(|_| format!("{e}"), |n| n.as_str().to_string());
    for m in started.read() {
        push_log(&mut view, format!("{}: task {} started", who(m.character), m.task.0));
    }
    for m in progress.read() {
        push_log(&mut view, format!("{}: task {} {:?}", who(m.character), m.task.0, m.phase));
    }
    for m in completed.read() {
        push_log(&mut view, format!("{}: task {} completed", who(m.character), m.task.0));
    }
    for m in failed.read() {
        push_log(&mut view, format!("{}: task {} failed: {}", who(m.character), m.task.0, m.reason));
    }
}

type TrackedCharacters<'a> = (Entity, Option<&'a ActiveTask>, Option<&'a mut DebugTrack>);

/// Notes when each batch of frames arrives, and how far ahead of playback it was.
fn track_tasks(
    mut commands: Commands,
    time: Res<Time<Real>>,
    mut characters: Query<TrackedCharacters, With<HosigCharacter>>,
) {
    let now = time.elapsed_secs();
    for (e, active, track) in &mut characters {
        let Some(mut track) = track else {
            commands.entity(e).insert(DebugTrack::default());
            continue;
        };
        let Some(active) = active else { continue };
        if track.task != Some(active.id) {
            *track = DebugTrack { task: Some(active.id), started_real: now, ..default() };
        }
        let n = active.timeline.frames.len();
        if n > track.frames_seen {
            let first = track.frames_seen;
            let lead = first as f32 / FPS - active.timeline.time_s;
            let ready_at = now - track.started_real;
            track.segments.push(SegmentInfo { first, end: n, ready_at, lead });
            track.frames_seen = n;
        } else if n < track.frames_seen {
            // A re-plan replaced the frames not yet played.
            track.frames_seen = n;
        }
    }
}

/// Colour of a heat value: transparent when free and far from obstacles, yellow to red near them,
/// dark red where occupied.
fn heat_colour(heat: f32, max: f32, occupied: bool) -> [u8; 4] {
    if occupied {
        return [150, 20, 20, 170];
    }
    let h = if max > 0.0 { (heat / max).clamp(0.0, 1.0) } else { 0.0 };
    if h < 0.02 {
        return [40, 160, 80, 40];
    }
    let r = 255.0;
    let g = 230.0 * (1.0 - h);
    [r as u8, g as u8, 30, (60.0 + 140.0 * h) as u8]
}

/// A horizontal quad of the given size with UVs running along +X (u) and +Z (v).
fn floor_quad(size: Vec2) -> Mesh {
    let (hx, hz) = (size.x * 0.5, size.y * 0.5);
    Mesh::new(PrimitiveTopology::TriangleList, RenderAssetUsages::default())
        .with_inserted_attribute(
            Mesh::ATTRIBUTE_POSITION,
            vec![[-hx, 0.0, -hz], [hx, 0.0, -hz], [hx, 0.0, hz], [-hx, 0.0, hz]],
        )
        .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, vec![[0.0, 1.0, 0.0]; 4])
        .with_inserted_attribute(Mesh::ATTRIBUTE_UV_0, vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
        .with_inserted_indices(Indices::U32(vec![0, 2, 1, 0, 3, 2]))
}

/// Keeps the heat map overlay in step with the first scene's obstacle map (checked twice a second;
/// a mesh quad with the map as its texture, far cheaper than one gizmo per cell).
/// The render assets the heat map overlay is made of (absent in apps that do not render).
#[derive(SystemParam)]
struct OverlayAssets<'w> {
    images: Option<ResMut<'w, Assets<Image>>>,
    meshes: Option<ResMut<'w, Assets<Mesh>>>,
    materials: Option<ResMut<'w, Assets<StandardMaterial>>>,
}

fn update_heat_map(
    mut commands: Commands,
    time: Res<Time<Real>>,
    view: Res<HosigDebugView>,
    scenes: Query<&SceneNav>,
    heat: Option<ResMut<HeatMap>>,
    assets: OverlayAssets,
    mut visibility: Query<&mut Visibility>,
) {
    let OverlayAssets { mut images, mut meshes, mut materials } = assets;
    if let Some(h) = heat.as_ref()
        && let Ok(mut v) = visibility.get_mut(h.entity)
    {
        let want = if view.heat_map && view.open { Visibility::Inherited } else { Visibility::Hidden };
        if *v != want {
            *v = want;
        }
    }
    if !view.heat_map || !view.open {
        return;
    }
    let (Some(images), Some(meshes), Some(materials)) = (images.as_mut(), meshes.as_mut(), materials.as_mut()) else {
        return;
    };
    let Some(scene) = scenes.iter().next() else { return };
    let mut heat = heat;
    if let Some(h) = heat.as_mut() {
        h.since_check += time.delta_secs();
        if h.since_check < 0.5 {
            return;
        }
        h.since_check = 0.0;
    }
    // A planner may hold the lock for writing; try again at the next check.
    let Ok(nav) = scene.nav.try_read() else { return };
    let map = nav.map();
    let (w, h) = map.size();
    if w == 0 || h == 0 {
        return;
    }
    let raw = map.raw_values();
    let fingerprint = raw
        .iter()
        .enumerate()
        .fold(w as u64 * 31 + h as u64, |acc, (i, v)| acc.wrapping_mul(1_000_003).wrapping_add(*v as u64 ^ i as u64));
    if heat.as_ref().is_some_and(|h| h.fingerprint == fingerprint) {
        return;
    }
    let max = map.smoothed_values().iter().copied().fold(0.0f32, f32::max);
    let mut data = Vec::with_capacity(w * h * 4);
    for z in 0..h as i32 {
        for x in 0..w as i32 {
            let c = Cell { x, z };
            data.extend_from_slice(&heat_colour(map.smoothed(c), max, map.is_occupied(c)));
        }
    }
    let mut image = Image::new(
        Extent3d { width: w as u32, height: h as u32, depth_or_array_layers: 1 },
        TextureDimension::D2,
        data,
        TextureFormat::Rgba8UnormSrgb,
        RenderAssetUsages::default(),
    );
    image.sampler = ImageSampler::nearest();
    let [lo, hi] = map.extent();
    let centre = (lo + hi) * 0.5;
    let at = Transform::from_xyz(centre.x, map.floor() + 0.015, centre.y);
    match heat {
        Some(mut hm) => {
            if let Some(mut img) = images.get_mut(&hm.image) {
                *img = image;
            }
            // Touch the material so that it picks up the new texture.
            if let Some(mut m) = materials.get_mut(&hm.material) {
                m.base_color_texture = Some(hm.image.clone());
            }
            hm.fingerprint = fingerprint;
            commands.entity(hm.entity).insert(at);
        }
        None => {
            let image = images.add(image);
            let material = materials.add(StandardMaterial {
                base_color_texture: Some(image.clone()),
                unlit: true,
                alpha_mode: AlphaMode::Blend,
                cull_mode: None,
                double_sided: true,
                ..default()
            });
            let mesh = meshes.add(floor_quad(hi - lo));
            let entity = commands
                .spawn((Name::new("hosig debug heat map"), Mesh3d(mesh), MeshMaterial3d(material.clone()), at))
                .id();
            commands.insert_resource(HeatMap { entity, image, material, fingerprint, since_check: 0.0 });
        }
    }
}

fn stick_figure(gizmos: &mut Gizmos, pose: &Pose, colour: Color) {
    let world = Skeleton::canonical().forward_kinematics(pose);
    for (j, parent) in PARENTS.iter().enumerate() {
        if let (Some(p), Some(a)) = (parent, world.positions.get(j))
            && let Some(b) = world.positions.get(*p)
        {
            gizmos.line(*b, *a, colour);
        }
    }
}

fn floor_circle(gizmos: &mut Gizmos, at: Vec3, radius: f32, colour: Color) {
    gizmos.circle(Isometry3d::new(at, Quat::from_rotation_arc(Vec3::Z, Vec3::Y)), radius, colour);
}

fn draw_overlays(
    mut gizmos: Gizmos,
    view: Res<HosigDebugView>,
    characters: Query<(Entity, &Transform, Option<&ActiveTask>), With<HosigCharacter>>,
    objects: Query<&Transform, With<HosigObject>>,
) {
    // The overlays belong to the view: hidden with its panel.
    if !view.open {
        return;
    }
    let lift = Vec3::Y * 0.03;
    for (e, transform, active) in &characters {
        let selected = view.selected == Some(e);
        if selected {
            floor_circle(&mut gizmos, transform.translation + lift, 0.45, Color::srgb(0.2, 0.9, 1.0));
        }
        let Some(active) = active else { continue };
        if view.sampled_path && active.timeline.frames.len() > 1 {
            let step = (active.timeline.frames.len() / 200).max(1);
            let pts = active.timeline.frames.iter().step_by(step).map(|f| {
                let p = f.root_translation;
                Vec3::new(p.x, transform.translation.y + 0.05, p.z)
            });
            gizmos.linestrip(pts, Color::srgb(0.3, 0.5, 1.0));
        }
        if let Some(target) = active.timeline.target {
            floor_circle(&mut gizmos, target.position + Vec3::Y * 0.005, 0.06, Color::srgb(1.0, 0.3, 1.0));
        }
        if let Some((obj, _, _)) = active.object
            && let Ok(t) = objects.get(obj)
        {
            gizmos.sphere(t.translation + Vec3::Y * 0.1, 0.03, Color::srgb(1.0, 0.6, 0.0));
        }
        let Some(plan) = active.timeline.plan.as_deref() else { continue };
        if view.route
            && let Some(route) = &plan.route
        {
            let y = transform.translation.y + 0.04;
            gizmos.linestrip(route.dense.iter().map(|p| Vec3::new(p.x, y, p.y)), Color::srgb(0.1, 0.9, 0.3));
            for w in &route.waypoints {
                let p = Vec3::new(w.position.x, y, w.position.z);
                let (r, c) = if w.key_point.is_some() {
                    (0.12, Color::srgb(1.0, 0.9, 0.1))
                } else {
                    (0.05, Color::srgb(0.1, 0.9, 0.3))
                };
                floor_circle(&mut gizmos, p, r, c);
            }
        }
        if view.anchors {
            for (outcome, colour) in
                [(plan.pick.as_ref(), Color::srgb(1.0, 0.55, 0.1)), (plan.place.as_ref(), Color::srgb(0.9, 0.2, 1.0))]
            {
                let Some(o) = outcome else { continue };
                let wrist = Vec3::from_array(o.anchors.wrist);
                let pelvis = Vec3::from_array(o.anchors.pelvis);
                gizmos.sphere(wrist, 0.04, colour);
                gizmos.sphere(pelvis, 0.06, colour);
                let yaw = o.anchors.heading_deg.to_radians();
                let facing = Vec3::new(yaw.sin(), 0.0, yaw.cos()) * 0.35;
                gizmos.arrow(pelvis, pelvis + facing, colour);
                stick_figure(&mut gizmos, &o.pose, colour.with_alpha(0.8));
            }
        }
    }
}

// ---- clicks ---------------------------------------------------------------------------------------

/// The first scene triangle a ray hits: distance along the ray and the triangle's unit normal.
fn raycast(scene: &crate::scene::TriangleScene, origin: Vec3, dir: Vec3) -> Option<(f32, Vec3)> {
    let mut best: Option<(f32, Vec3)> = None;
    for i in 0..scene.triangle_count() {
        let [a, b, c] = scene.triangle(i);
        let (e1, e2) = (b - a, c - a);
        let p = dir.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-9 {
            continue;
        }
        let inv = 1.0 / det;
        let s = origin - a;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            continue;
        }
        let q = s.cross(e1);
        let v = dir.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            continue;
        }
        let t = e2.dot(q) * inv;
        if t > 1e-4 && best.is_none_or(|(bt, _)| t < bt) {
            let mut n = e1.cross(e2).normalize_or_zero();
            if n.dot(dir) > 0.0 {
                n = -n;
            }
            best = Some((t, n));
        }
    }
    best
}

/// Distance from a point to a ray (points behind the origin count from the origin).
fn ray_distance(origin: Vec3, dir: Vec3, p: Vec3) -> f32 {
    let t = (p - origin).dot(dir).max(0.0);
    (origin + dir * t).distance(p)
}

fn describe(task: &HosigTask, names: &Query<&Name>) -> String {
    match task {
        HosigTask::GoTo { target: p } => format!("go to ({:.2}, {:.2})", p.x, p.y),
        HosigTask::Relocate { object, target } => {
            let n = names.get(*object).map_or_else(|_| format!("{object}"), |n| n.as_str().to_string());
            let p = target.position;
            format!("relocate {n} to ({:.2}, {:.2}, {:.2})", p.x, p.y, p.z)
        }
        HosigTask::SitOn { chair: ChairRef::Id(id) } => format!("sit on {id}"),
        HosigTask::SitOn { chair: ChairRef::Seat { position, .. } } => {
            format!("sit at ({:.2}, {:.2}, {:.2})", position.x, position.y, position.z)
        }
        HosigTask::StandUp => "stand up".into(),
    }
}

/// Where a click landed: the mouse, whether egui took it, the window and the cameras to cast from.
#[derive(SystemParam)]
struct ClickInput<'w, 's> {
    buttons: Res<'w, ButtonInput<MouseButton>>,
    egui_input: Option<Res<'w, EguiWantsInput>>,
    windows: Query<'w, 's, &'static Window, With<PrimaryWindow>>,
    cameras: Query<'w, 's, (&'static Camera, &'static GlobalTransform)>,
}

fn handle_clicks(
    mut commands: Commands,
    mut view: ResMut<HosigDebugView>,
    input: ClickInput,
    scenes: Query<&SceneNav>,
    characters: Query<(Entity, &Transform), With<HosigCharacter>>,
    objects: Query<(Entity, &Transform), With<HosigObject>>,
    names: Query<&Name>,
) {
    let ClickInput { buttons, egui_input, windows, cameras } = input;
    if view.selected.is_some_and(|s| !characters.contains(s)) {
        view.selected = None;
    }
    if view.selected.is_none() {
        view.selected = characters.iter().map(|(e, _)| e).min();
    }
    if view.click == ClickMode::Off || !view.open || !buttons.just_pressed(MouseButton::Left) {
        return;
    }
    if egui_input.is_some_and(|i| i.wants_pointer_input() || i.is_pointer_over_area()) {
        return;
    }
    let Some(cursor) = windows.iter().next().and_then(|w| w.cursor_position()) else { return };
    let Some(ray) = cameras
        .iter()
        .filter(|(c, _)| c.is_active)
        .max_by_key(|(c, _)| c.order)
        .and_then(|(c, gt)| c.viewport_to_world(gt, cursor).ok())
    else {
        view.status = "no active camera to cast the click from".into();
        return;
    };
    let (origin, dir) = (ray.origin, *ray.direction);
    let Some(character) = view.selected else {
        view.status = "no character to command".into();
        return;
    };
    let Some(scene) = scenes.iter().next() else {
        view.status = "the scene is not built yet".into();
        return;
    };
    let Ok(nav) = scene.nav.try_read() else {
        view.status = "the scene is busy, click again".into();
        return;
    };
    let hit = raycast(nav.scene(), origin, dir).map(|(t, n)| (origin + dir * t, n));
    let task = match view.click {
        ClickMode::Off => return,
        ClickMode::GoTo => match hit {
            Some((p, _)) => Some(HosigTask::GoTo { target: Vec2::new(p.x, p.z) }),
            None => {
                view.status = "no floor under the cursor".into();
                None
            }
        },
        ClickMode::Relocate => {
            // A click near an object picks it; any other click is the target once one is picked.
            let picked = objects
                .iter()
                .map(|(e, t)| (e, ray_distance(origin, dir, t.translation + Vec3::Y * 0.06)))
                .filter(|(_, d)| *d < 0.12)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(e, _)| e);
            match (picked, view.object, hit) {
                (Some(o), _, _) if view.object != Some(o) => {
                    view.object = Some(o);
                    view.status = "object picked: now click the surface to put it on".into();
                    None
                }
                (_, Some(o), Some((p, n))) if n.y > 0.7 => {
                    let yaw = objects.get(o).map_or(0.0, |(_, t)| heading_of(t.rotation));
                    Some(HosigTask::Relocate { object: o, target: ObjectPose::new(p, yaw) })
                }
                (_, Some(_), _) => {
                    view.status = "that is not a horizontal surface".into();
                    None
                }
                (_, None, _) => {
                    view.status = "pick an object first (click it or choose it in the list)".into();
                    None
                }
            }
        }
        ClickMode::SitOn => {
            let chair = nav.scene().metadata.as_ref().and_then(|m| {
                m.chairs
                    .iter()
                    .map(|c| (c, ray_distance(origin, dir, Vec3::from_array(c.position))))
                    .filter(|(_, d)| *d < 0.45)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(c, _)| c.id.clone())
            });
            match (chair, hit) {
                (Some(id), _) => Some(HosigTask::SitOn { chair: ChairRef::Id(id) }),
                // No chair metadata: sit on the clicked seat, facing the character's side.
                (None, Some((p, n))) if n.y > 0.7 => {
                    let from = characters.get(character).map_or(p, |(_, t)| t.translation);
                    let d = Vec2::new(from.x - p.x, from.z - p.z);
                    let facing_deg = d.x.atan2(d.y).to_degrees();
                    Some(HosigTask::SitOn { chair: ChairRef::Seat { position: p, facing_deg } })
                }
                _ => {
                    view.status = "no chair under the cursor".into();
                    None
                }
            }
        }
    };
    drop(nav);
    if let Some(task) = task {
        view.status = format!("issued: {}", describe(&task, &names));
        let mut ev = IssueTask::new(character, task);
        if view.replace {
            ev = ev.replacing();
        }
        commands.trigger(ev);
    }
}

// ---- the panel ------------------------------------------------------------------------------------

fn phase_colour(phase: TaskPhase) -> egui::Color32 {
    match phase {
        TaskPhase::Planning => egui::Color32::from_rgb(160, 160, 160),
        TaskPhase::Approaching => egui::Color32::from_rgb(90, 160, 255),
        TaskPhase::Grasping | TaskPhase::Placing => egui::Color32::from_rgb(255, 170, 60),
        TaskPhase::Carrying => egui::Color32::from_rgb(255, 120, 40),
        TaskPhase::Sitting | TaskPhase::StandingUp => egui::Color32::from_rgb(120, 220, 120),
        TaskPhase::Done => egui::Color32::from_rgb(200, 200, 200),
        TaskPhase::Failed => egui::Color32::from_rgb(255, 80, 80),
    }
}

type PanelCharacter<'a> = (Entity, &'a TaskQueue, Option<&'a ActiveTask>, Option<&'a DebugTrack>);

fn debug_panel(
    mut contexts: EguiContexts,
    mut commands: Commands,
    mut view: ResMut<HosigDebugView>,
    characters: Query<PanelCharacter, With<HosigCharacter>>,
    objects: Query<Entity, With<HosigObject>>,
    names: Query<&Name>,
    stats: Option<Res<HosigStats>>,
) {
    if !view.open {
        return;
    }
    let Ok(ctx) = contexts.ctx_mut() else { return };
    let name = |e: Entity| names.get(e).map_or_else(|_| format!("{e}"), |n| n.as_str().to_string());
    let view = &mut *view;
    egui::Window::new("HOSIG debug").default_pos(egui::pos2(8.0, 8.0)).default_width(330.0).resizable(true).show(
        ctx,
        |ui| {
            ui.horizontal_wrapped(|ui| {
                ui.checkbox(&mut view.heat_map, "heat map");
                ui.checkbox(&mut view.route, "route");
                ui.checkbox(&mut view.sampled_path, "sampled path");
                ui.checkbox(&mut view.anchors, "grasp anchors");
            });
            ui.separator();
            // Issuing tasks by clicks.
            ui.horizontal(|ui| {
                ui.label("command");
                egui::ComboBox::from_id_salt("hosig_debug_character")
                    .selected_text(view.selected.map_or_else(|| "-".to_string(), name))
                    .show_ui(ui, |ui| {
                        for (e, ..) in &characters {
                            ui.selectable_value(&mut view.selected, Some(e), name(e));
                        }
                    });
                ui.checkbox(&mut view.replace, "replace");
            });
            ui.horizontal(|ui| {
                ui.selectable_value(&mut view.click, ClickMode::Off, "off");
                ui.selectable_value(&mut view.click, ClickMode::GoTo, "go to");
                ui.selectable_value(&mut view.click, ClickMode::Relocate, "relocate");
                ui.selectable_value(&mut view.click, ClickMode::SitOn, "sit");
            });
            if view.click == ClickMode::Relocate {
                ui.horizontal(|ui| {
                    ui.label("object");
                    egui::ComboBox::from_id_salt("hosig_debug_object")
                        .selected_text(view.object.map_or_else(|| "click one".to_string(), name))
                        .show_ui(ui, |ui| {
                            for e in &objects {
                                ui.selectable_value(&mut view.object, Some(e), name(e));
                            }
                        });
                });
            }
            ui.horizontal(|ui| {
                if let Some(c) = view.selected {
                    if ui.button("stand up").clicked() {
                        let mut ev = IssueTask::new(c, HosigTask::StandUp);
                        if view.replace {
                            ev = ev.replacing();
                        }
                        commands.trigger(ev);
                    }
                    if ui.button("cancel task").clicked() {
                        commands.trigger(CancelTask::current(c));
                    }
                }
            });
            if !view.status.is_empty() {
                ui.small(view.status.as_str());
            }
            ui.separator();
            if let Some(st) = stats.as_ref() {
                ui.small(format!(
                    "{} tasks, segment switches ready {:.1}% of {}, {} stalled frames, {} route checks, {} re-plans",
                    st.tasks_started,
                    st.ready_fraction() * 100.0,
                    st.segment_switches,
                    st.stalled_frames,
                    st.route_checks,
                    st.replans
                ));
            }
            // A new selection opens its character's section and closes the others.
            let reselected = view.shown_selection != view.selected;
            view.shown_selection = view.selected;
            egui::ScrollArea::vertical().max_height(300.0).show(ui, |ui| {
                let mut list: Vec<_> = characters.iter().collect();
                list.sort_by_key(|(e, ..)| *e);
                for (e, queue, active, track) in list {
                    let open = reselected.then(|| view.selected == Some(e));
                    egui::CollapsingHeader::new(name(e)).id_salt(e).open(open).show(ui, |ui| {
                        character_section(ui, queue, active, track, &names);
                    });
                }
            });
            ui.separator();
            ui.collapsing("messages", |ui| {
                for line in view.log.iter().rev() {
                    ui.small(line.as_str());
                }
            });
        },
    );
}

fn character_section(
    ui: &mut egui::Ui,
    queue: &TaskQueue,
    active: Option<&ActiveTask>,
    track: Option<&DebugTrack>,
    names: &Query<&Name>,
) {
    match active {
        None => {
            ui.label("idle");
        }
        Some(a) => {
            ui.label(format!("task {}: {}", a.id.0, describe(&a.task, names)));
            ui.horizontal(|ui| {
                ui.label("phase");
                ui.colored_label(phase_colour(a.phase), format!("{:?}", a.phase));
            });
            let played = a.timeline.time_s * FPS;
            let total = a.timeline.total_frames.max(1) as f32;
            ui.add(
                egui::ProgressBar::new((played / total).clamp(0.0, 1.0))
                    .text(format!("{:.0} / {} frames", played, a.timeline.total_frames)),
            );
            let ahead = (a.timeline.frames.len() as f32 - 1.0 - played).max(0.0) / FPS;
            ui.small(format!(
                "sampled {} / {} frames, {:.1} s ahead of playback{}, {} stalled frames",
                a.timeline.frames.len(),
                a.timeline.total_frames,
                ahead,
                if a.timeline.generation_done { " (done)" } else { "" },
                a.timeline.stalls
            ));
            if !a.timeline.spans.is_empty() {
                let mut s = String::new();
                for span in &a.timeline.spans {
                    let _ = write!(s, "{:?} {}-{}  ", span.phase, span.start, span.end);
                }
                ui.small(s);
            }
            if let Some(p) = a.timeline.plan.as_deref() {
                let len = p.route.as_ref().map_or(0.0, |r| r.length);
                let replans = if a.replans > 0 { format!(", {} re-plans", a.replans) } else { String::new() };
                ui.small(format!("plan: {:.0} ms, route {:.1} m{replans}", p.planning_ms, len));
            }
            if let Some(t) = track
                && !t.segments.is_empty()
            {
                ui.small("segments (frames, ready at, lead over playback)");
                egui::Grid::new(("hosig_segments", a.id.0)).striped(true).show(ui, |ui| {
                    for s in t.segments.iter().rev().take(8) {
                        ui.small(format!("{}-{}", s.first, s.end));
                        ui.small(format!("{:.2} s", s.ready_at));
                        let c = if s.lead < 0.0 { egui::Color32::LIGHT_RED } else { egui::Color32::LIGHT_GREEN };
                        ui.colored_label(c, format!("{:+.2} s", s.lead));
                        ui.end_row();
                    }
                });
            }
        }
    }
    if !queue.tasks.is_empty() {
        ui.small("queued:");
        for (id, task) in &queue.tasks {
            ui.small(format!("  {}: {}", id.0, describe(task, names)));
        }
    }
}
