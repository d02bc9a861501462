//! Soak test of the plugin (its own test binary, so the memory it reports is its own): 16 characters
//! and 10,000 frames of random tasks on the tiny random model, with characters, objects and the
//! level despawned and respawned mid-task, commands that cancel and clear at random, and tasks aimed
//! at furniture, closed rooms and entities that are not characters. Afterwards every issued task
//! has exactly one result, no task, carried object or background job is left behind, and the
//! process's resident memory has not grown beyond a bound (the readings are printed).

use std::collections::HashMap;
use std::time::Duration;

use bevy::prelude::*;
use bevy_hosig::grasp::ObjectPose;
use bevy_hosig::plugin::testing::headless_app;
use bevy_hosig::plugin::*;
use bevy_hosig::task::testing::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CHARACTERS: usize = 16;
const FRAMES: usize = 10_000;

/// Every result, by task id.
#[derive(Resource, Default)]
struct Results {
    by_task: HashMap<TaskId, Vec<Result<(), String>>>,
}

fn collect(
    mut results: ResMut<Results>,
    mut done: MessageReader<TaskCompleted>,
    mut failed: MessageReader<TaskFailed>,
) {
    for m in done.read() {
        results.by_task.entry(m.task).or_default().push(Ok(()));
    }
    for m in failed.read() {
        results.by_task.entry(m.task).or_default().push(Err(format!("{:?}", m.reason)));
    }
}

fn spawn_level(world: &mut World) -> Entity {
    let mut scene = HosigScene::from_triangles(test_scene(false).expect("the test scene builds"));
    scene.map = test_map_config();
    world.spawn(scene).id()
}

fn spawn_character(world: &mut World, rng: &mut ChaCha8Rng) -> Entity {
    // On a ring around the two tables, clear of them.
    let a = rng.random_range(0.0..std::f32::consts::TAU);
    let r = rng.random_range(2.2..3.2);
    world.spawn((HosigCharacter, Transform::from_xyz(r * a.cos(), 0.0, r * a.sin()))).id()
}

/// An object on one of the two tables.
fn table_spot(rng: &mut ChaCha8Rng) -> Vec3 {
    let x = if rng.random_bool(0.5) { TEST_BOTTLE.x } else { TEST_PLACE.x };
    Vec3::new(x + rng.random_range(-0.15..0.15), TEST_BOTTLE.y, rng.random_range(-0.25..0.25))
}

fn spawn_object(world: &mut World, rng: &mut ChaCha8Rng) -> Entity {
    let kind = ["bottle", "cup", "can"][rng.random_range(0..3)];
    world.spawn((HosigObject { kind: kind.into() }, Transform::from_translation(table_spot(rng)))).id()
}

/// Resident memory of this process (bytes), where Linux tells it.
fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

fn random_task(rng: &mut ChaCha8Rng, objects: &[Entity]) -> HosigTask {
    if rng.random_bool(0.35) && !objects.is_empty() {
        let object = objects[rng.random_range(0..objects.len())];
        HosigTask::Relocate { object, target: ObjectPose::new(table_spot(rng), rng.random_range(-3.0..3.0)) }
    } else {
        // Anywhere on the floor: some goals are in furniture or in the closed box (typed failures).
        HosigTask::GoTo { target: Vec2::new(rng.random_range(-3.8..3.8), rng.random_range(-3.8..3.8)) }
    }
}

#[test]
fn sixteen_characters_ten_thousand_frames_of_chaos_leave_nothing_behind() {
    let mut app = headless_app(2.0, 1.0 / 30.0);
    app.init_resource::<Results>().add_systems(Last, collect);
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let world = app.world_mut();
    let mut level = Some(spawn_level(world));
    let mut characters: Vec<Entity> = (0..CHARACTERS).map(|_| spawn_character(world, &mut rng)).collect();
    let mut objects: Vec<Entity> = (0..5).map(|_| spawn_object(world, &mut rng)).collect();
    let mut issued: Vec<TaskId> = Vec::new();
    let (mut memory_at_start, mut memory_at_middle) = (None, None);
    let (mut despawned_characters, mut despawned_objects, mut level_swaps) = (0, 0, 0);
    // Character-frames with an object in the hand (cancels and failures mid-carry keep it there).
    let mut holding_frames = 0usize;

    for frame in 0..FRAMES {
        // Commands: new tasks for idle characters; cancels and clears now and then.
        for &c in &characters {
            let status = app.world().get::<TaskStatus>(c).cloned().unwrap_or_default();
            if status.queued == 0 && rng.random_bool(0.02) {
                let task = random_task(&mut rng, &objects);
                let event = IssueTask::new(c, task);
                let event = if rng.random_bool(0.03) { event.replacing() } else { event };
                issued.push(event.id);
                app.world_mut().commands().trigger(event);
            }
            if rng.random_bool(0.0002) {
                app.world_mut().commands().trigger(CancelTask::current(c));
            }
            if rng.random_bool(0.0001) {
                app.world_mut().commands().trigger(ClearQueue { character: c });
            }
        }
        // Now and then a carry cancelled: the object stays in the hand for the tasks that follow.
        if frame % 300 == 150 {
            let carrying = characters.iter().copied().find(|&c| {
                app.world().get::<ActiveTask>(c).is_some_and(|a| a.phase == bevy_hosig::task::TaskPhase::Carrying)
            });
            if let Some(c) = carrying {
                app.world_mut().commands().trigger(CancelTask::current(c));
            }
        }
        // A task for an entity that is not a character (an object) fails, typed.
        if frame % 1500 == 700 {
            let event = IssueTask::new(objects[0], HosigTask::GoTo { target: Vec2::ZERO });
            issued.push(event.id);
            app.world_mut().commands().trigger(event);
        }
        // Characters and objects despawned mid-task, and new ones.
        if frame % 400 == 200 {
            let i = rng.random_range(0..characters.len());
            app.world_mut().entity_mut(characters[i]).despawn();
            characters[i] = spawn_character(app.world_mut(), &mut rng);
            despawned_characters += 1;
        }
        if frame % 600 == 300 {
            let i = rng.random_range(0..objects.len());
            app.world_mut().entity_mut(objects[i]).despawn();
            objects[i] = spawn_object(app.world_mut(), &mut rng);
            despawned_objects += 1;
        }
        // The level goes away for a while, mid-task, then comes back.
        if frame % 2500 == 1200 {
            app.world_mut().entity_mut(level.take().unwrap()).despawn();
            level_swaps += 1;
        }
        if frame % 2500 == 1400 {
            level = Some(spawn_level(app.world_mut()));
        }
        app.world_mut().flush();
        app.update();
        // Time for the workers (one thread on two cores), as a game's frame leaves them.
        std::thread::sleep(Duration::from_micros(500));
        let world = app.world_mut();
        holding_frames += world.query::<&Holding>().iter(world).count();
        if frame == 2000 {
            memory_at_start = resident_bytes();
        }
        if frame == 6000 {
            memory_at_middle = resident_bytes();
        }
    }
    let memory_at_end = resident_bytes();

    // Drain: no new commands; every character finishes what it has.
    let idle = |app: &App| {
        characters.iter().all(|&c| app.world().get::<TaskStatus>(c).is_some_and(|s| *s == TaskStatus::default()))
    };
    let mut drained = false;
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while std::time::Instant::now() < deadline {
        app.update();
        if idle(&app) {
            drained = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    if !drained {
        for &c in &characters {
            let s = app.world().get::<TaskStatus>(c).cloned();
            let a = app.world().get::<ActiveTask>(c).map(|a| {
                (
                    a.timeline.frames.len(),
                    a.timeline.total_frames,
                    a.current_frame(),
                    a.is_replanning(),
                    a.sampler_state(),
                    a.timeline.generation_done,
                )
            });
            eprintln!("{c}: {s:?} {a:?}");
        }
        eprintln!("jobs {}", app.world().resource::<HosigWorkers>().jobs_in_flight());
    }
    assert!(drained, "every character ends idle");
    // The last tasks' frames are freed on the workers: wait for those jobs.
    let workers = app.world().resource::<HosigWorkers>().clone();
    for _ in 0..2000 {
        if workers.jobs_in_flight() == 0 {
            break;
        }
        app.update();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(workers.jobs_in_flight(), 0, "no background job is left");

    let world = app.world_mut();
    assert_eq!(world.query::<&ActiveTask>().iter(world).count(), 0, "no task is left");
    // Objects still carried are in a hand (a cancel mid-carry keeps them there), nowhere else.
    let held: Vec<Entity> = world.query::<&Holding>().iter(world).map(|h| h.object).collect();
    let carried: Vec<Entity> = world.query_filtered::<Entity, With<Carried>>().iter(world).collect();
    assert!(carried.iter().all(|o| held.contains(o)) && held.len() == carried.len(), "{carried:?} vs {held:?}");
    println!("soak: {holding_frames} character-frames with an object in the hand, {} held at the end", held.len());
    assert_eq!(world.query::<&HosigCharacter>().iter(world).count(), CHARACTERS);
    assert_eq!(world.query::<&HosigObject>().iter(world).count(), objects.len());
    let results = app.world().resource::<Results>();
    let mut outcomes: HashMap<String, usize> = HashMap::new();
    for id in &issued {
        let r = results.by_task.get(id).map_or(&[][..], |v| v.as_slice());
        assert_eq!(r.len(), 1, "task {id:?} has exactly one result: {r:?}");
        let kind = match &r[0] {
            Ok(()) => "completed".to_string(),
            Err(e) => e.split(['(', ' ']).next().unwrap_or_default().to_string(),
        };
        *outcomes.entry(kind).or_default() += 1;
    }
    assert!(outcomes.get("completed").copied().unwrap_or(0) > issued.len() / 10, "{outcomes:?}");
    println!(
        "soak: {} tasks issued, outcomes {outcomes:?}; {despawned_characters} characters, {despawned_objects} objects \
         and the level {level_swaps} times despawned mid-run",
        issued.len()
    );
    if let (Some(a), Some(m), Some(b)) = (memory_at_start, memory_at_middle, memory_at_end) {
        let mb = |x: u64| x as f64 / 1e6;
        let growth = mb(b) - mb(a);
        println!(
            "soak: resident memory {:.1} MB at frame 2000, {:.1} MB at 6000, {:.1} MB at {FRAMES} ({growth:+.1} MB)",
            mb(a),
            mb(m),
            mb(b)
        );
        assert!(growth < 64.0, "memory grew {growth:.1} MB over {} frames", FRAMES - 2000);
    } else {
        println!("soak: resident memory not readable here (no /proc/self/statm)");
    }
}
