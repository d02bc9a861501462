//! Task commands from game code: three characters in the apartment; click the floor to send the
//! selected one there (1, 2, 3 or Tab select; Shift-click queues instead of replacing; S sits the
//! selected character on the nearest chair, U stands it up, C cancels its task). Each click is one
//! `commands.trigger(IssueTask::new(character, HosigTask::GoTo { target: point }))`; progress arrives as
//! `TaskStarted` / `TaskProgress` / `TaskCompleted` / `TaskFailed` messages. F3 opens the debug view.
//!
//! ```sh
//! cargo run --release --features viewer --example task_commands
//! xvfb-run -s "-screen 0 1280x720x24" cargo run --release --features viewer --example task_commands -- \
//!     --debug --size 1280x720 --screenshot-at approaching=docs/images/task_commands.png --frames 2000
//! ```
//!
//! With screenshots, scripted clicks (one per character, at frame 5) stand in for the mouse;
//! `--no-script` leaves the input to a real mouse, e.g. `xdotool` under `xvfb-run`
//! (`examples/real_clicks.sh` does that and checks where the characters were sent).

mod common;

use bevy::prelude::*;
use bevy::window::PrimaryWindow;
use bevy_hosig::plugin::HosigDebugView;
use bevy_hosig::prelude::*;
use bevy_hosig::scene::SceneMetadata;

#[derive(Resource)]
struct Npcs {
    list: Vec<Entity>,
    selected: usize,
    /// Where each was last sent (drawn as a marker).
    targets: Vec<Option<Vec3>>,
    metadata: SceneMetadata,
    floor: f32,
}

#[derive(Component)]
struct HelpText;

const COLOURS: [Color; 3] = [Color::srgb(0.1, 0.8, 1.0), Color::srgb(1.0, 0.6, 0.1), Color::srgb(0.6, 1.0, 0.2)];

fn main() {
    let options = common::options_or_exit("task_commands", common::defaults(1, 3));
    let mut app = common::base_app("bevy_hosig task commands", &options);
    let npcs = options.npcs.clamp(1, 3);
    let rig = common::rig_asset(options.rig.as_ref());
    let seed = options.seed;
    app.add_systems(
        Startup,
        move |mut commands: Commands,
              assets: Res<AssetServer>,
              mut meshes: ResMut<Assets<Mesh>>,
              mut materials: ResMut<Assets<StandardMaterial>>,
              mut exit: MessageWriter<AppExit>| {
            let level = common::spawn_apartment(&mut commands, &mut meshes, &mut materials, seed, Some(1.1));
            let Some(level) = common::ok_or_exit(level, "task_commands", &mut exit) else { return };
            let meta = level.metadata.clone();
            let floor = meta.floor_height;
            // For scripts that click them (`examples/real_clicks.sh`).
            for o in &meta.objects {
                let [x, y, z] = o.position;
                info!("object {} at ({x:.3}, {y:.3}, {z:.3})", o.node);
            }
            for f in &meta.surfaces {
                let ([x0, z0], [x1, z1]) = (f.min, f.max);
                info!(
                    "surface {} of {} at height {:.3}, x {x0:.3}..{x1:.3}, z {z0:.3}..{z1:.3}",
                    f.id, f.furniture, f.height
                );
            }
            // Start in the kitchen and the dining room, at the generator's free standing points.
            let starts: Vec<Vec2> = meta.free_points.iter().map(|p| Vec2::from_array(*p)).take(6).step_by(2).collect();
            let mut list = Vec::new();
            for (i, s) in starts.iter().take(npcs).enumerate() {
                let e = common::spawn_character(
                    &mut commands,
                    &assets,
                    &rig,
                    &format!("npc {}", i + 1),
                    Vec3::new(s.x, floor, s.y),
                    0.0,
                );
                list.push(e);
            }
            // Over the kitchen and the dining room, from the south.
            // Shifted west (screen left) so that the debug panel, on the left, covers little of them.
            let centre = Vec3::new(5.5, 0.0, 3.2);
            commands.spawn((Camera3d::default(), Transform::from_xyz(5.5, 8.8, -3.1).looking_at(centre, Vec3::Y)));
            common::spawn_lights(&mut commands, centre);
            commands.spawn((
                HelpText,
                Text::new(""),
                TextFont { font_size: FontSize::Px(15.0), ..default() },
                TextColor(Color::srgb(0.05, 0.05, 0.1)),
                Node {
                    position_type: PositionType::Absolute,
                    bottom: Val::Px(8.0),
                    right: Val::Px(8.0),
                    padding: UiRect::all(Val::Px(6.0)),
                    ..default()
                },
                BackgroundColor(Color::srgba(1.0, 1.0, 1.0, 0.75)),
            ));
            let n = list.len();
            commands.insert_resource(Npcs { list, selected: 0, targets: vec![None; n], metadata: meta, floor });
        },
    )
    .add_systems(Update, (select, click_to_send, keys_to_command, help_text, draw_markers).chain());
    if options.scripted_input() {
        app.add_systems(Update, scripted_clicks);
    }
    app.run();
}

fn select(keys: Res<ButtonInput<KeyCode>>, npcs: Option<ResMut<Npcs>>, mut view: ResMut<HosigDebugView>) {
    let Some(mut npcs) = npcs else { return };
    let n = npcs.list.len();
    for (k, i) in [(KeyCode::Digit1, 0), (KeyCode::Digit2, 1), (KeyCode::Digit3, 2)] {
        if keys.just_pressed(k) && i < n {
            npcs.selected = i;
        }
    }
    if keys.just_pressed(KeyCode::Tab) && n > 0 {
        npcs.selected = (npcs.selected + 1) % n;
    }
    // The debug view's panel commands the same character.
    view.selected = npcs.list.get(npcs.selected).copied();
}

/// Where the cursor's ray meets the floor.
fn floor_point(
    windows: &Query<&Window, With<PrimaryWindow>>,
    cameras: &Query<(&Camera, &GlobalTransform)>,
    floor: f32,
) -> Option<Vec3> {
    let cursor = windows.iter().next()?.cursor_position()?;
    let (camera, gt) = cameras.iter().next()?;
    let ray = camera.viewport_to_world(gt, cursor).ok()?;
    let t = ray.intersect_plane(Vec3::Y * floor, InfinitePlane3d::new(Vec3::Y))?;
    Some(ray.get_point(t))
}

fn send(commands: &mut Commands, npcs: &mut Npcs, index: usize, point: Vec3, queue: bool) {
    let Some(&npc) = npcs.list.get(index) else { return };
    let mut ev = IssueTask::new(npc, HosigTask::GoTo { target: Vec2::new(point.x, point.z) });
    if !queue {
        ev = ev.replacing();
    }
    info!("npc {} sent to ({:.2}, {:.2})", index + 1, point.x, point.z);
    commands.trigger(ev);
    if let Some(t) = npcs.targets.get_mut(index) {
        *t = Some(point);
    }
}

#[allow(clippy::too_many_arguments)]
fn click_to_send(
    mut commands: Commands,
    buttons: Res<ButtonInput<MouseButton>>,
    keys: Res<ButtonInput<KeyCode>>,
    view: Res<HosigDebugView>,
    egui: Option<Res<bevy_egui::input::EguiWantsInput>>,
    windows: Query<&Window, With<PrimaryWindow>>,
    cameras: Query<(&Camera, &GlobalTransform)>,
    npcs: Option<ResMut<Npcs>>,
) {
    let Some(mut npcs) = npcs else { return };
    // Clicks on the debug panel, or while the panel's own click mode is on, are not ours.
    if !buttons.just_pressed(MouseButton::Left)
        || egui.is_some_and(|e| e.wants_pointer_input())
        || (view.open && view.click != bevy_hosig::plugin::ClickMode::Off)
    {
        return;
    }
    let Some(p) = floor_point(&windows, &cameras, npcs.floor) else { return };
    if let Some(c) = windows.iter().next().and_then(|w| w.cursor_position()) {
        info!("click at pixel ({:.0}, {:.0}), floor at {:.3}", c.x, c.y, npcs.floor);
    }
    let queue = keys.pressed(KeyCode::ShiftLeft) || keys.pressed(KeyCode::ShiftRight);
    let i = npcs.selected;
    send(&mut commands, &mut npcs, i, p, queue);
}

fn keys_to_command(
    mut commands: Commands,
    keys: Res<ButtonInput<KeyCode>>,
    npcs: Option<Res<Npcs>>,
    transforms: Query<&Transform, With<HosigCharacter>>,
) {
    let Some(npcs) = npcs else { return };
    let Some(&npc) = npcs.list.get(npcs.selected) else { return };
    if keys.just_pressed(KeyCode::KeyS)
        && let Ok(t) = transforms.get(npc)
        && let Some(chair) = npcs.metadata.chairs.iter().min_by(|a, b| {
            let d = |c: &bevy_hosig::scene::metadata::Chair| Vec3::from_array(c.position).distance(t.translation);
            d(a).total_cmp(&d(b))
        })
    {
        commands.trigger(IssueTask::new(npc, HosigTask::SitOn { chair: ChairRef::Id(chair.id.clone()) }).replacing());
    }
    if keys.just_pressed(KeyCode::KeyU) {
        commands.trigger(IssueTask::new(npc, HosigTask::StandUp).replacing());
    }
    if keys.just_pressed(KeyCode::KeyC) {
        commands.trigger(CancelTask::current(npc));
    }
}

fn help_text(
    npcs: Option<Res<Npcs>>,
    phases: Query<Option<&bevy_hosig::plugin::ActiveTask>>,
    mut text: Query<&mut Text, With<HelpText>>,
) {
    let Some(npcs) = npcs else { return };
    let mut s = String::from(
        "click the floor: send the selected NPC (shift: queue)\n1/2/3, Tab: select   S: sit   U: stand up\nC: cancel   F3: debug view\n",
    );
    for (i, e) in npcs.list.iter().enumerate() {
        let state = match phases.get(*e) {
            Ok(Some(a)) => format!("{:?}", a.phase),
            _ => "idle".into(),
        };
        let mark = if i == npcs.selected { ">" } else { " " };
        s.push_str(&format!("{mark} npc {}: {state}\n", i + 1));
    }
    for mut t in &mut text {
        if t.0 != s {
            t.0 = s.clone();
        }
    }
}

fn draw_markers(mut gizmos: Gizmos, npcs: Option<Res<Npcs>>, transforms: Query<&Transform, With<HosigCharacter>>) {
    let Some(npcs) = npcs else { return };
    let flat = Quat::from_rotation_arc(Vec3::Z, Vec3::Y);
    for (i, e) in npcs.list.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        if let Ok(t) = transforms.get(*e) {
            let r = if i == npcs.selected { 0.5 } else { 0.35 };
            gizmos.circle(Isometry3d::new(t.translation + Vec3::Y * 0.03, flat), r, colour);
        }
        if let Some(Some(p)) = npcs.targets.get(i) {
            gizmos.circle(Isometry3d::new(*p + Vec3::Y * 0.03, flat), 0.2, colour);
            gizmos.line(*p + Vec3::Y * 0.03, *p + Vec3::Y * 0.6, colour);
        }
    }
}

/// Stands in for mouse clicks under `--screenshot`: one target per character at frame 5, in its
/// own room and across the kitchen.
fn scripted_clicks(mut commands: Commands, mut frame: Local<u32>, npcs: Option<ResMut<Npcs>>) {
    let Some(mut npcs) = npcs else { return };
    *frame += 1;
    if *frame != 5 {
        return;
    }
    let free: Vec<Vec2> = npcs.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
    let floor = npcs.floor;
    // Each character goes to the free point after its start (same room).
    for i in 0..npcs.list.len() {
        if let Some(p) = free.get(i * 2 + 1) {
            send(&mut commands, &mut npcs, i, Vec3::new(p.x, floor, p.y), false);
        }
    }
    // The second goes farthest (through three rooms): select it, so the debug view follows it.
    npcs.selected = 1.min(npcs.list.len().saturating_sub(1));
}
