//! Plays a canonical motion clip (by default a CMU walk imported by `hosig import-bvh`) on a skinned
//! character: our humanoid, or any humanoid glTF with Rigify or Mixamo joint names.
//!
//! ```sh
//! cargo run --example playback --features viewer
//! cargo run --example playback --features viewer -- --rig ../shared/assets/rigs/male_base_mesh.glb
//! xvfb-run -s "-screen 0 1280x720x24" cargo run --example playback --features viewer -- \
//!     --screenshot docs/images/playback.png --frames 45
//! ```
//!
//! Options: `--clip PATH` (a .json or .hclip clip), `--rig PATH` (a skinned .glb),
//! `--screenshot PATH --frames N` (advance N frames at 30 fps, save a PNG, exit).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use bevy::asset::UnapprovedPathMode;
use bevy::gltf::GltfAssetLabel;
use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy::time::TimeUpdateStrategy;
use bevy::world_serialization::WorldAssetRoot;
use bevy_hosig::motion::MotionClip;
use bevy_hosig::plugin::{BoundRig, HosigPosePlugin, HosigRig, PosePlayback};

const MANIFEST: &str = env!("CARGO_MANIFEST_DIR");

struct Options {
    clip: PathBuf,
    rig: PathBuf,
    screenshot: Option<(PathBuf, u32)>,
}

fn parse_options() -> Result<Options, String> {
    let mut o = Options {
        clip: PathBuf::from(MANIFEST).join("assets/motions/cmu_07_01_walk.hclip"),
        rig: PathBuf::from(MANIFEST).join("assets/models/humanoid.glb"),
        screenshot: None,
    };
    let mut frames = 60;
    let mut shot = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--clip" => o.clip = PathBuf::from(value()?),
            "--rig" => o.rig = PathBuf::from(value()?),
            "--screenshot" => shot = Some(PathBuf::from(value()?)),
            "--frames" => frames = value()?.parse().map_err(|_| "--frames needs a number".to_string())?,
            other => return Err(format!("unknown option {other}")),
        }
    }
    o.screenshot = shot.map(|p| (p, frames));
    Ok(o)
}

#[derive(Resource)]
struct Shot {
    path: PathBuf,
    at_frame: u32,
    frame: u32,
}

fn main() {
    let options = match parse_options() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("playback: {e}");
            std::process::exit(2);
        }
    };
    let clip = match MotionClip::load(&options.clip) {
        Ok(c) => Arc::new(c),
        Err(e) => {
            eprintln!("playback: {}: {e}", options.clip.display());
            std::process::exit(1);
        }
    };
    let rig_path = std::path::absolute(&options.rig).unwrap_or(options.rig.clone());
    let mut app = App::new();
    app.add_plugins(
        DefaultPlugins
            .set(WindowPlugin {
                primary_window: Some(Window {
                    title: "bevy_hosig playback".into(),
                    resolution: (1280, 720).into(),
                    ..default()
                }),
                ..default()
            })
            .set(AssetPlugin {
                file_path: format!("{MANIFEST}/assets"),
                unapproved_path_mode: UnapprovedPathMode::Allow,
                ..default()
            }),
    )
    .add_plugins(HosigPosePlugin)
    .insert_resource(GlobalAmbientLight { brightness: 400.0, ..default() })
    .insert_resource(ClearColor(Color::srgb(0.78, 0.84, 0.9)));
    if let Some((path, frames)) = &options.screenshot {
        // Fixed 30 fps steps so the picture is the same on any machine, however slow it renders.
        app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 30.0)))
            .insert_resource(Shot { path: path.clone(), at_frame: *frames, frame: 0 })
            .add_systems(Update, take_screenshot);
    }
    let rig_asset = rig_path.to_string_lossy().into_owned();
    app.add_systems(
        Startup,
        move |mut commands: Commands,
              assets: Res<AssetServer>,
              mut meshes: ResMut<Assets<Mesh>>,
              mut materials: ResMut<Assets<StandardMaterial>>| {
            setup(&mut commands, &assets, &mut meshes, &mut materials, &rig_asset, clip.clone());
        },
    )
    .add_systems(PostUpdate, follow_camera.after(bevy::transform::TransformSystems::Propagate));
    app.run();
}

#[derive(Component)]
struct Character;

fn setup(
    commands: &mut Commands,
    assets: &AssetServer,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    rig: &str,
    clip: Arc<MotionClip>,
) {
    // A tiled floor, so motion over the ground is visible.
    let tile = meshes.add(Plane3d::default().mesh().size(1.0, 1.0));
    let light_tile = materials.add(StandardMaterial {
        base_color: Color::srgb(0.62, 0.6, 0.56),
        perceptual_roughness: 0.9,
        ..default()
    });
    let dark_tile = materials.add(StandardMaterial {
        base_color: Color::srgb(0.5, 0.48, 0.45),
        perceptual_roughness: 0.9,
        ..default()
    });
    for x in -12..12 {
        for z in -12..12 {
            let m = if (x + z) % 2 == 0 { light_tile.clone() } else { dark_tile.clone() };
            commands.spawn((
                Mesh3d(tile.clone()),
                MeshMaterial3d(m),
                Transform::from_xyz(x as f32 + 0.5, 0.0, z as f32 + 0.5),
            ));
        }
    }
    commands.spawn((
        DirectionalLight { illuminance: 9000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(4.0, 8.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    commands
        .spawn((Camera3d::default(), Transform::from_xyz(3.0, 1.6, 3.0).looking_at(Vec3::new(0.0, 0.9, 0.0), Vec3::Y)));
    commands.spawn((
        Character,
        WorldAssetRoot(assets.load(GltfAssetLabel::Scene(0).from_asset(rig.to_string()))),
        HosigRig::default(),
        PosePlayback::looping(clip),
        Transform::default(),
    ));
}

/// Keeps the camera beside the walking character, looking at its pelvis.
fn follow_camera(
    characters: Query<&BoundRig, With<Character>>,
    globals: Query<&GlobalTransform>,
    mut cameras: Query<&mut Transform, With<Camera3d>>,
) {
    let Some(rig) = characters.iter().next() else { return };
    let Some(pelvis) = rig.joints.first().and_then(|j| globals.get(*j).ok()) else { return };
    let target = pelvis.translation() * Vec3::new(1.0, 0.0, 1.0) + Vec3::Y * 0.9;
    for mut cam in &mut cameras {
        *cam = Transform::from_translation(target + Vec3::new(2.6, 0.5, 1.6)).looking_at(target, Vec3::Y);
    }
}

fn take_screenshot(mut commands: Commands, mut shot: ResMut<Shot>, mut exit: MessageWriter<AppExit>) {
    shot.frame += 1;
    if shot.frame == shot.at_frame {
        commands.spawn(Screenshot::primary_window()).observe(save_to_disk(shot.path.clone()));
    }
    // Give the capture a few frames to reach the disk.
    if shot.frame > shot.at_frame && shot.path.exists() || shot.frame > shot.at_frame + 120 {
        exit.write(AppExit::Success);
    }
}
