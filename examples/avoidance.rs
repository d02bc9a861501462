//! Two characters swap places across the kitchen, head-on, with `Avoidance::Replan`: when their
//! walks are about to meet, one re-plans a detour around the other (the debug view draws both
//! routes, green, and the sampled pelvis paths, blue). Then they swap back, over and over.
//!
//! ```sh
//! cargo run --release --features viewer --example avoidance
//! xvfb-run -a -s "-screen 0 1280x720x24" cargo run --release --features viewer --example avoidance -- \
//!     --debug --size 1280x720 --screenshot-at approaching=docs/images/avoidance.png --frames 3000
//! ```

use std::f32::consts::PI;

use bevy::prelude::*;
use bevy_hosig::plugin::{Avoidance, TaskSettings};
use bevy_hosig::prelude::*;

mod common;

/// The two characters and the ends of the kitchen they swap between.
#[derive(Resource)]
struct Swappers {
    npcs: [Entity; 2],
    ends: [Vec2; 2],
    /// Which end each walks to next.
    next: [usize; 2],
}

fn main() {
    let options = common::options_or_exit("avoidance", common::defaults(1, 2));
    let mut app = common::base_app("bevy_hosig avoidance", &options);
    // Walkers about to meet re-plan around each other (the default only plans around bodies that
    // stand still when a task starts).
    app.world_mut().resource_mut::<TaskSettings>().avoidance = Avoidance::Replan;
    let rig = common::rig_asset(options.rig.as_ref());
    common::add_kitchen_startup(&mut app, &options, "avoidance", move |s| {
        let common::KitchenStartup { commands, assets, level, kitchen: k, .. } = s;
        // From the kitchen's free point farthest from the counter, 3.5 m towards the table.
        let along = (k.bottle_target.xz() - k.start).normalize_or_zero();
        let ends = [k.start, k.start + along * 3.5];
        let floor = level.metadata.floor_height;
        let at = |p: Vec2| Vec3::new(p.x, floor, p.y);
        let facing = along.x.atan2(along.y);
        let a = common::spawn_character(commands, assets, &rig, "npc A", at(ends[0]), facing);
        let b = common::spawn_character(commands, assets, &rig, "npc B", at(ends[1]), facing + PI);
        commands.insert_resource(Swappers { npcs: [a, b], ends, next: [1, 0] });
        let middle = at((ends[0] + ends[1]) * 0.5) + Vec3::Y * 0.8;
        let side = Vec3::new(-along.y, 0.0, along.x);
        commands.spawn((
            Camera3d::default(),
            Transform::from_translation(middle + side * 3.6 + Vec3::Y * 3.2).looking_at(middle, Vec3::Y),
        ));
        common::spawn_lights(commands, middle);
    });
    app.add_systems(Update, swap_places);
    app.run();
}

/// Each character with nothing to do walks to the other end.
fn swap_places(swappers: Option<ResMut<Swappers>>, mut queues: Query<(&TaskStatus, &mut TaskQueue)>) {
    let Some(mut s) = swappers else { return };
    for i in 0..2 {
        let Ok((status, mut queue)) = queues.get_mut(s.npcs[i]) else { continue };
        if status.current.is_none() && queue.tasks.is_empty() {
            let target = s.ends[s.next[i]];
            queue.push(HosigTask::GoTo { target });
            s.next[i] = 1 - s.next[i];
        }
    }
}
