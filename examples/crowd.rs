//! A crowd: 16 characters in the apartment, each moving its own object to a random surface point,
//! again and again (a new random task on every `TaskCompleted` or `TaskFailed`). Planning and
//! sampling run on the async compute pool; the main thread only moves data. F3 opens the debug view.
//!
//! ```sh
//! cargo run --release --features viewer --example crowd
//! xvfb-run -s "-screen 0 1280x720x24" cargo run --release --features viewer --example crowd -- \
//!     --debug --size 1280x720 --screenshot-at carrying=docs/images/crowd.png --frames 8000
//! ```
//!
//! Options: `--npcs N` (default 16), `--seed N` (apartment and task choice), the screenshot options.

mod common;

use std::collections::HashMap;

use bevy::prelude::*;
use bevy_hosig::grasp::ObjectPose;
use bevy_hosig::prelude::*;
use bevy_hosig::scene::SceneMetadata;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Resource)]
struct Crowd {
    npcs: Vec<Entity>,
    objects: Vec<Entity>,
    /// The object each character is moving.
    carrying: HashMap<Entity, Entity>,
    /// Which object each issued task moves, and how often an object could not be taken.
    tasks: HashMap<TaskId, Entity>,
    failures: HashMap<Entity, u32>,
    metadata: SceneMetadata,
    rng: ChaCha8Rng,
}

impl Crowd {
    /// A random point on a random surface at reachable height, inset from its edges.
    fn random_target(&mut self) -> Option<Vec3> {
        let candidates: Vec<_> = self
            .metadata
            .surfaces
            .iter()
            .filter(|s| (0.4..=1.5).contains(&s.height) && s.clear_height > 0.3)
            .filter(|s| s.max[0] - s.min[0] > 0.3 && s.max[1] - s.min[1] > 0.3)
            .collect();
        if candidates.is_empty() {
            return None;
        }
        let s = candidates[self.rng.random_range(0..candidates.len())];
        let x = self.rng.random_range(s.min[0] + 0.12..s.max[0] - 0.12);
        let z = self.rng.random_range(s.min[1] + 0.12..s.max[1] - 0.12);
        Some(Vec3::new(x, s.height, z))
    }
}

fn main() {
    let options = common::options_or_exit("crowd", common::defaults(1, 16));
    let mut app = common::base_app("bevy_hosig crowd", &options);
    let (seed, count) = (options.seed, options.npcs.max(1));
    let rig = common::rig_asset(options.rig.as_ref());
    app.add_systems(
        Startup,
        move |mut commands: Commands,
              assets: Res<AssetServer>,
              mut meshes: ResMut<Assets<Mesh>>,
              mut materials: ResMut<Assets<StandardMaterial>>,
              mut exit: MessageWriter<AppExit>| {
            let level = common::spawn_apartment(&mut commands, &mut meshes, &mut materials, seed, Some(1.1));
            let Some(level) = common::ok_or_exit(level, "crowd", &mut exit) else { return };
            let meta = level.metadata.clone();
            let floor = meta.floor_height;
            let mut crowd = Crowd {
                npcs: Vec::new(),
                objects: Vec::new(),
                carrying: HashMap::new(),
                tasks: HashMap::new(),
                failures: HashMap::new(),
                metadata: meta.clone(),
                rng: ChaCha8Rng::seed_from_u64(seed),
            };
            // At least one object per character: the apartment's own within reach (not those on the
            // lowest shelf boards), then cans on random surfaces.
            let mut objects: Vec<Entity> = meta
                .objects
                .iter()
                .filter(|o| (0.2..=1.6).contains(&(o.position[1] - floor)))
                .filter_map(|o| level.objects.get(&o.id).copied())
                .collect();
            while objects.len() < count {
                let Some(p) = crowd.random_target() else { break };
                let name = format!("can (crowd {})", objects.len());
                match common::spawn_object(&mut commands, &mut meshes, &mut materials, "can", &name, p, 0.0) {
                    Some(e) => objects.push(e),
                    None => break,
                }
            }
            let mut starts: Vec<Vec2> = meta.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
            // More characters than free points: the rest stand beside them.
            let n = starts.len().max(1);
            for i in n..count {
                let base = starts.get(i % n).copied().unwrap_or(Vec2::splat(1.0));
                starts.push(base + Vec2::new(0.6, 0.0));
            }
            crowd.objects = objects;
            for i in 0..count {
                let Some(s) = starts.get(i) else { break };
                let yaw = crowd.rng.random_range(-3.1..3.1);
                let npc = common::spawn_character(
                    &mut commands,
                    &assets,
                    &rig,
                    &format!("npc {}", i + 1),
                    Vec3::new(s.x, floor, s.y),
                    yaw,
                );
                crowd.npcs.push(npc);
            }
            info!("crowd: {} characters", crowd.npcs.len());
            let lo = Vec3::from_array(meta.bounds.min);
            let hi = Vec3::from_array(meta.bounds.max);
            let centre = Vec3::new((lo.x + hi.x) * 0.5, 0.0, (lo.z + hi.z) * 0.5);
            let depth = hi.z - lo.z;
            // From the south, a little to the west (screen left) so that the debug panel, on the
            // left, covers little of the apartment.
            let look = centre + Vec3::new(1.6, 0.0, 0.6);
            commands.spawn((
                Camera3d::default(),
                Transform::from_translation(look + Vec3::new(0.0, depth * 0.95, -depth * 0.62))
                    .looking_at(look, Vec3::Y),
            ));
            common::spawn_lights(&mut commands, centre);
            commands.insert_resource(crowd);
        },
    )
    .add_systems(Update, assign_tasks.after(HosigSystems::Apply));
    app.run();
}

/// Idle characters with an empty queue take one of the free objects near them (one of the three
/// nearest, at random) to a random surface point. An object that could not be taken twice is left.
fn assign_tasks(
    mut commands: Commands,
    crowd: Option<ResMut<Crowd>>,
    mut failed: MessageReader<TaskFailed>,
    idle: Query<&TaskQueue, (With<HosigCharacter>, Without<bevy_hosig::plugin::ActiveTask>)>,
    transforms: Query<&Transform>,
) {
    let Some(mut crowd) = crowd else { return };
    let crowd = &mut *crowd;
    for m in failed.read() {
        let Some(object) = crowd.tasks.remove(&m.task) else { continue };
        // A target inside furniture is the target's fault, not the object's.
        if !matches!(m.reason, TaskFailure::TargetInsideFurniture(_) | TaskFailure::Cancelled) {
            *crowd.failures.entry(object).or_default() += 1;
        }
    }
    for k in 0..crowd.npcs.len() {
        let npc = crowd.npcs[k];
        let Ok(queue) = idle.get(npc) else { continue };
        if !queue.tasks.is_empty() {
            continue;
        }
        crowd.carrying.remove(&npc);
        let Ok(at) = transforms.get(npc).map(|t| t.translation) else { continue };
        let mut free: Vec<(Entity, f32)> = crowd
            .objects
            .iter()
            .filter(|o| !crowd.carrying.values().any(|c| c == *o))
            .filter(|o| crowd.failures.get(*o).copied().unwrap_or(0) < 2)
            .filter_map(|o| transforms.get(*o).ok().map(|t| (*o, t.translation.distance(at))))
            .collect();
        if free.is_empty() {
            continue;
        }
        free.sort_by(|a, b| a.1.total_cmp(&b.1));
        let object = free[crowd.rng.random_range(0..free.len().min(3))].0;
        let Some(target) = crowd.random_target() else { continue };
        let yaw = transforms.get(object).map_or(0.0, |t| bevy_hosig::skeleton::rotation::heading_of(t.rotation));
        let ev = IssueTask::new(npc, HosigTask::Relocate { object, target: ObjectPose::new(target, yaw) });
        crowd.tasks.insert(ev.id, object);
        crowd.carrying.insert(npc, object);
        commands.trigger(ev);
    }
}
