//! A game's own character controller moves the NPC; the plugin only publishes root motion.
//!
//! Headless (no window): a procedural apartment is the level, one NPC has
//! [`RootMotionMode::Publish`], and a kinematic controller (the game's, here a few lines) applies
//! the published [`RootMotion`] with its own rule, here a speed limit below the plan's walking
//! speed (a game's would also collide). The plugin never writes the NPC's `Transform`; the body is
//! drawn where the controller put it. Once a second the example prints where the plan has the NPC
//! and where the controller does: the controller falls behind the plan by its speed limit.
//!
//! ```sh
//! cargo run --release --example kinematic_controller
//! ```

use std::time::Duration;

use bevy::app::ScheduleRunnerPlugin;
use bevy::asset::AssetPlugin;
use bevy::prelude::*;
use bevy_hosig::plugin::*;
use bevy_hosig::procedural::{ApartmentConfig, generate_apartment};

/// The game's controller: its speed limit.
#[derive(Component)]
struct KinematicController {
    max_speed: f32,
}

#[derive(Resource)]
struct Demo {
    npc: Entity,
    goal: Vec2,
    next_report: f32,
    done: bool,
}

fn main() -> AppExit {
    let mut app = App::new();
    app.add_plugins((
        // A game loop at 60 Hz: the plugin paces its sampling by real time, as in a game.
        MinimalPlugins.set(ScheduleRunnerPlugin::run_loop(Duration::from_secs_f64(1.0 / 60.0))),
        TransformPlugin,
        AssetPlugin { file_path: concat!(env!("CARGO_MANIFEST_DIR"), "/assets").into(), ..default() },
        HosigPlugins::default(),
    ))
    .add_systems(Startup, setup)
    .add_systems(Update, (move_with_root_motion.after(HosigSystems::Apply), report).chain())
    .add_systems(Last, finish);
    app.run()
}

fn setup(mut commands: Commands) {
    let apartment = generate_apartment(7, &ApartmentConfig::default()).expect("apartment 7 generates");
    let free: Vec<Vec2> = apartment.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
    commands.spawn(HosigScene::from_triangles(apartment.to_scene().expect("the apartment has triangles")));
    // From one free point to the free point farthest from it.
    let start = free[0];
    let goal = free.iter().copied().max_by(|a, b| a.distance(start).total_cmp(&b.distance(start))).unwrap_or(start);
    let npc = commands
        .spawn((
            HosigCharacter,
            RootMotionMode::Publish,
            KinematicController { max_speed: 1.0 },
            Transform::from_xyz(start.x, 0.0, start.y),
        ))
        .id();
    commands.trigger(IssueTask::new(npc, HosigTask::GoTo { target: goal }));
    commands.insert_resource(Demo { npc, goal, next_report: 1.0, done: false });
    println!("NPC at ({:.2}, {:.2}) walks to ({:.2}, {:.2})", start.x, start.y, goal.x, goal.y);
}

/// The game's controller: the published velocity, capped at its speed limit.
fn move_with_root_motion(time: Res<Time>, mut npcs: Query<(&mut Transform, &RootMotion, &KinematicController)>) {
    let dt = time.delta_secs();
    for (mut t, motion, ctl) in &mut npcs {
        t.translation += motion.velocity.with_y(0.0).clamp_length_max(ctl.max_speed) * dt;
        t.rotation = Quat::from_rotation_y(motion.yaw_delta) * t.rotation;
    }
}

fn report(
    time: Res<Time>,
    mut demo: ResMut<Demo>,
    npcs: Query<(&Transform, &RootMotion)>,
    mut completed: MessageReader<TaskCompleted>,
    mut failed: MessageReader<TaskFailed>,
) {
    let npc = demo.npc;
    if let Ok((t, m)) = npcs.get(npc)
        && time.elapsed_secs() >= demo.next_report
    {
        demo.next_report += 1.0;
        let (at, plan) = (Vec2::new(t.translation.x, t.translation.z), m.planned.translation);
        println!(
            "t = {:4.1} s: controller at ({:5.2}, {:5.2}), plan at ({:5.2}, {:5.2}), {:.2} m apart, {:.2} m/s asked",
            time.elapsed_secs(),
            at.x,
            at.y,
            plan.x,
            plan.z,
            at.distance(Vec2::new(plan.x, plan.z)),
            m.velocity.length()
        );
    }
    for c in completed.read().filter(|c| c.character == npc) {
        let at = npcs.get(npc).map(|(t, _)| Vec2::new(t.translation.x, t.translation.z)).unwrap_or_default();
        println!("task {:?} completed; the controller stopped {:.2} m from the goal", c.task, at.distance(demo.goal));
        demo.done = true;
    }
    for f in failed.read().filter(|f| f.character == npc) {
        println!("task {:?} failed: {}", f.task, f.reason);
        demo.done = true;
    }
}

fn finish(time: Res<Time>, demo: Res<Demo>, mut exit: MessageWriter<AppExit>) {
    // Two minutes at most.
    if demo.done || time.elapsed_secs() > 120.0 {
        exit.write(AppExit::Success);
    }
}
