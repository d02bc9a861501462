//! The crowd benchmark, headless: 16 NPCs doing random relocation tasks in a procedural apartment
//! with the shipped SCoMoGen (`assets/models/scomogen.safetensors`, loaded through the asset
//! server), `MinimalPlugins`, time advanced at 60 fps and frames paced to real time (the sampling
//! runs on the async compute pool meanwhile, as in a game).
//!
//! Measured per frame, on the thread that calls `app.update()`:
//! - the plugin's main-thread cost: the wall time from just before `HosigSystems::Perceive` to just
//!   after `HosigSystems::Apply` in `Update`, plus from just before `PoseSystems::Bind` to just after
//!   `PoseSystems::Apply` in `PostUpdate` (both schedules run single-threaded here, so every plugin
//!   system, its commands and its observers run on that thread and nothing else of the app runs in
//!   between); the background work (planning, sampling, route checks, scene builds) is not in it;
//! - the same span's thread CPU time (wall time minus the time the OS gave the core to other
//!   threads: the async pool, candle, anything else on the machine);
//! - the whole `app.update()` for reference;
//! - from [`HosigStats`]: the segment switches and how many had the next segment ready;
//! - pelvis overlaps: frames on which two NPCs' pelvises (their `Transform`s) are closer than
//!   0.35 m, with the closest distance seen, and the re-plans avoidance made.
//!
//! `cargo bench --bench crowd` (release) runs 60 s of play; `cargo test --benches` runs 2 s.
//! `CROWD_SECONDS=N` overrides the length; `CROWD_PRIORITY=idle|normal|nice:N` the plugin's
//! `background_priority` (normal: the background threads at the main thread's priority);
//! `CROWD_NPCS=N` the number of NPCs (16); `CROWD_AVOIDANCE=off|plan|replan` the plugin's
//! `avoidance` (plan: `PlanAround`, the default); `CROWD_IDLE=off` turns the plugin's idle motion
//! off; `CROWD_JSON=PATH` also writes the figures as one JSON object. Frames whose plugin span goes over 4 ms are
//! listed with their wall time split into CPU time, time waiting for a core (the thread's run-queue
//! delay) and the rest.

use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

use bevy::asset::AssetPlugin;
use bevy::ecs::schedule::SingleThreadedExecutor;
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_hosig::grasp::ObjectPose;
use bevy_hosig::nav::{FloorHeight, MapConfig, NavScene};
use bevy_hosig::plugin::*;
use bevy_hosig::procedural::{Apartment, ApartmentConfig, generate_apartment};
use bevy_hosig::scene::metadata::SceneMetadata;
use bevy_hosig::scene::points::PointCloudConfig;
use bevy_hosig::skeleton::{Skeleton, standing_pose};
use bevy_hosig::task::TaskFailure;
use bevy_hosig::task::{ObjectRef, Task, TaskPlanner, TaskPlannerConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NPCS: usize = 16;
/// Two pelvises closer than this overlap (m).
const OVERLAP_M: f32 = 0.35;
const FPS: f64 = 60.0;
const SEED: u64 = 7;
const SPIKE_MS: f64 = 4.0;
/// The plugin's main-thread budget per frame.
const BUDGET_MS: f64 = 1.0;

#[repr(C)]
struct Timespec {
    sec: i64,
    nsec: i64,
}

unsafe extern "C" {
    fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
}

/// CPU time of the calling thread (Linux `CLOCK_THREAD_CPUTIME_ID`).
fn thread_cpu() -> Duration {
    let mut t = Timespec { sec: 0, nsec: 0 };
    // SAFETY: `t` is a valid, writable timespec; clock 3 is CLOCK_THREAD_CPUTIME_ID on Linux.
    let ok = unsafe { clock_gettime(3, &mut t) } == 0;
    if ok { Duration::new(t.sec as u64, t.nsec as u32) } else { Duration::ZERO }
}

/// Time the calling thread spent runnable but waiting for a core (Linux `schedstat`: the run
/// queue's delay; zero where it cannot be read). Wall time that is neither CPU time nor this was
/// spent blocked or with the virtual CPU itself descheduled by the hypervisor (steal).
fn thread_run_delay() -> Duration {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap_or_default();
    Duration::from_nanos(s.split_whitespace().nth(1).and_then(|d| d.parse().ok()).unwrap_or(0))
}

/// The plugin's span of this frame (wall, thread CPU, waiting for a core), summed over both
/// schedules.
#[derive(Resource, Default)]
struct Probe {
    started: Option<(Instant, Duration, Duration)>,
    wall: Duration,
    cpu: Duration,
    delay: Duration,
    /// Thread CPU time per set: Perceive, Plan, Sample, Apply, and the pose sets.
    sets: [Duration; 5],
    lap: Duration,
    /// Thread CPU time of the game code that issues tasks (`drive`, in `PreUpdate`), the plugin's
    /// `IssueTask` observer that runs when its commands are applied included.
    game_cpu: Duration,
    game_started: Duration,
}

fn game_start(mut p: ResMut<Probe>) {
    p.game_started = thread_cpu();
}

fn game_end(mut p: ResMut<Probe>) {
    let spent = thread_cpu().saturating_sub(p.game_started);
    p.game_cpu += spent;
}

const SETS: [&str; 5] = ["Perceive", "Plan", "Sample", "Apply", "PoseSystems (PostUpdate)"];

fn mark_start(mut p: ResMut<Probe>) {
    let delay = thread_run_delay();
    let cpu = thread_cpu();
    p.started = Some((Instant::now(), cpu, delay));
    p.lap = cpu;
}

fn lap(k: usize) -> impl FnMut(ResMut<Probe>) {
    move |mut p: ResMut<Probe>| {
        let cpu = thread_cpu();
        let d = cpu.saturating_sub(p.lap);

        p.sets[k] += d;
        p.lap = cpu;
    }
}

fn mark_end(mut p: ResMut<Probe>) {
    if let Some((wall, cpu, delay)) = p.started.take() {
        p.wall += wall.elapsed();
        p.cpu += thread_cpu().saturating_sub(cpu);
        p.delay += thread_run_delay().saturating_sub(delay);
    }
}

/// Gives every idle NPC a new random relocation: an object that no task holds to a free spot. The
/// spots are where the generator placed objects (reachable places on counters, tables and shelves);
/// the objects start on the generator's placements, and twice as many spots as NPCs are free.
#[derive(Resource)]
struct Driver {
    rng: ChaCha8Rng,
    spots: Vec<ObjectPose>,
    /// The spot each object stands on (`None`: on none, e.g. left elsewhere by a failed task).
    at: HashMap<Entity, Option<usize>>,
    /// Running tasks: their object and target spot.
    busy: HashMap<TaskId, (Entity, usize)>,
    completed: usize,
    failed: HashMap<String, usize>,
    examples: Vec<String>,
}

#[derive(Component)]
struct Npc;

/// The failure's variant name (`Unreachable`, `NoGrasp`, ...).
fn failure_kind(f: &TaskFailure) -> String {
    format!("{f:?}").split('(').next().unwrap_or_default().to_string()
}

fn drive(
    mut commands: Commands,
    mut driver: ResMut<Driver>,
    models: Res<HosigModels>,
    npcs: Query<(Entity, &TaskQueue, Has<ActiveTask>), With<Npc>>,
    objects: Query<&Transform, With<HosigObject>>,
    mut done: MessageReader<TaskCompleted>,
    mut failed: MessageReader<TaskFailed>,
) {
    let d = &mut *driver;
    let mut ended = Vec::new();
    for m in done.read() {
        ended.extend(d.busy.remove(&m.task));
        d.completed += 1;
    }
    for m in failed.read() {
        ended.extend(d.busy.remove(&m.task));
        let kind = failure_kind(&m.reason);
        if d.failed.get(&kind).is_none_or(|n| *n < 2) {
            d.examples.push(m.reason.to_string());
        }
        *d.failed.entry(kind).or_default() += 1;
    }
    // Where each object of an ended task stands now.
    for (object, _) in ended {
        let spot = objects
            .get(object)
            .ok()
            .and_then(|t| d.spots.iter().position(|s| s.position.distance(t.translation) < 0.05));
        d.at.insert(object, spot);
    }
    if models.motion.ready().is_none() {
        return;
    }
    let held: HashSet<Entity> = d.busy.values().map(|b| b.0).collect();
    let mut used: HashSet<usize> = d.at.values().flatten().copied().collect();
    used.extend(d.busy.values().map(|b| b.1));
    let mut free_objects: Vec<Entity> = d.at.keys().filter(|e| !held.contains(e)).copied().collect();
    free_objects.sort();
    // No two NPCs are sent to spots within 1 m of each other at once (their stances would meet):
    // the driver's job, as a game's job system's; the plugin does not reserve spots.
    let targets: Vec<Vec3> = d.busy.values().map(|b| d.spots[b.1].position).collect();
    let mut free_spots: Vec<usize> = (0..d.spots.len())
        .filter(|s| !used.contains(s) && targets.iter().all(|t| t.distance(d.spots[*s].position) >= 1.0))
        .collect();
    for (npc, queue, active) in &npcs {
        if active || !queue.tasks.is_empty() || free_objects.is_empty() || free_spots.is_empty() {
            continue;
        }
        let object = free_objects.swap_remove(d.rng.random_range(0..free_objects.len()));
        let spot = free_spots.swap_remove(d.rng.random_range(0..free_spots.len()));
        let taken = d.spots[spot].position;
        free_spots.retain(|s| d.spots[*s].position.distance(taken) >= 1.0);
        let mut target = d.spots[spot];
        target.yaw += d.rng.random_range(-0.5..0.5);
        let event = IssueTask::new(npc, HosigTask::Relocate { object, target });
        d.busy.insert(event.id, (object, spot));
        commands.trigger(event);
    }
}

/// The apartment; larger crowds get more free points per room (16 NPCs: the generator's 4), so
/// that every NPC can start on a point of its own.
fn level(npcs: usize) -> (Apartment, SceneMetadata) {
    let config = ApartmentConfig {
        width: Some(14.0),
        depth: Some(12.0),
        rooms: Some(6),
        objects_per_room: [5, 7],
        free_points_per_room: (npcs / 6 + 2).max(4),
        ..Default::default()
    };
    let apartment = generate_apartment(SEED, &config).expect("a procedural apartment");
    let metadata = apartment.metadata.clone();
    (apartment, metadata)
}

/// Where the NPCs start: the generator's free points, each at least 1 m from the others picked
/// while any is left (then the points again, spread as far as they go).
fn start_points(free: &[[f32; 2]], npcs: usize) -> Vec<Vec2> {
    let points: Vec<Vec2> = free.iter().map(|p| Vec2::new(p[0], p[1])).collect();
    let mut picked: Vec<Vec2> = Vec::with_capacity(npcs);
    for k in 0..npcs {
        let apart = points.iter().copied().find(|p| picked.iter().all(|q| q.distance(*p) >= 1.0));
        picked.push(apart.unwrap_or(points[(k * 7) % points.len()]));
    }
    picked
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

struct Summary {
    median: f64,
    p99: f64,
    max: f64,
    /// Frames over the main-thread budget (1 ms) and over the spike limit (4 ms).
    over_budget: usize,
    spikes: usize,
}

fn summarize(ms: &[f64]) -> Summary {
    let mut s = ms.to_vec();
    s.sort_by(f64::total_cmp);
    Summary {
        median: percentile(&s, 0.5),
        p99: percentile(&s, 0.99),
        max: s.last().copied().unwrap_or(0.0),
        over_budget: s.iter().filter(|m| **m > BUDGET_MS).count(),
        spikes: s.iter().filter(|m| **m > SPIKE_MS).count(),
    }
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` runs us too: keep that short.
    let quick = !std::env::args().any(|a| a == "--bench");
    let seconds: f64 =
        std::env::var("CROWD_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(if quick { 2.0 } else { 60.0 });
    // SAFETY: no other thread exists yet.
    unsafe { bevy_hosig::single_threaded_candle() };
    let assets = concat!(env!("CARGO_MANIFEST_DIR"), "/assets");
    if !std::path::Path::new(assets).join("models/scomogen.safetensors").is_file() {
        eprintln!("crowd: skipped, {assets}/models/scomogen.safetensors is missing");
        return;
    }

    let npcs: usize = std::env::var("CROWD_NPCS").ok().and_then(|s| s.parse().ok()).unwrap_or(NPCS);
    let (apartment, metadata) = level(npcs);
    let mut structure = apartment.clone();
    structure.parts.retain(|p| !p.name.starts_with("object:"));
    let triangles = structure.to_scene().expect("the apartment's triangles");
    let b = &metadata.bounds;
    let mut scene = HosigScene::from_triangles(triangles);
    scene.map = MapConfig {
        floor: FloorHeight::At(metadata.floor_height),
        bounds: Some([Vec2::new(b.min[0], b.min[2]), Vec2::new(b.max[0], b.max[2])]),
        ..MapConfig::default()
    };

    // Spots a character can take an object from and put one on (the generator also fills the lowest
    // shelf boards and spots behind furniture): each placement is planned once as a relocation onto
    // itself, engine-free, before the app starts (not measured).
    let checked = Instant::now();
    let nav =
        NavScene::new(apartment.to_scene().expect("the apartment"), PointCloudConfig::default(), scene.map.clone())
            .expect("the apartment's navigation scene");
    let planner = TaskPlanner::new(TaskPlannerConfig::default());
    let mut stand = standing_pose(&Skeleton::canonical());
    let p0 = metadata.free_points[0];
    stand.root_translation = Vec3::new(p0[0], stand.root_translation.y + metadata.floor_height, p0[1]);
    let can_take_and_place = |node: &str, target: ObjectPose| {
        let task = Task::Relocate { object: ObjectRef::Name(node.to_string()), target };
        planner.plan(&nav, &stand, &task).is_ok()
    };
    let placements: Vec<_> = metadata
        .objects
        .iter()
        .filter(|o| can_take_and_place(&o.node, ObjectPose::new(Vec3::from_array(o.position), o.yaw_deg.to_radians())))
        .cloned()
        .collect();
    // More free spots on tables, counters and shelves within reach, checked with one of those objects.
    let mut rng = ChaCha8Rng::seed_from_u64(SEED + 1);
    let mut spots: Vec<ObjectPose> =
        placements.iter().map(|o| ObjectPose::new(Vec3::from_array(o.position), o.yaw_deg.to_radians())).collect();
    let surfaces: Vec<_> = metadata
        .surfaces
        .iter()
        .filter(|s| s.clear_height >= 0.3 && (0.5..1.4).contains(&(s.height - metadata.floor_height)))
        .collect();
    if let Some(probe) = placements.first() {
        for _ in 0..4 {
            for s in &surfaces {
                if spots.len() >= 2 * NPCS + placements.len() / 2 + 4 {
                    break;
                }
                let (lo, hi) = (Vec2::from_array(s.min) + 0.1, Vec2::from_array(s.max) - 0.1);
                if hi.x <= lo.x || hi.y <= lo.y {
                    continue;
                }
                let p = Vec3::new(rng.random_range(lo.x..hi.x), s.height, rng.random_range(lo.y..hi.y));
                let target = ObjectPose::new(p, rng.random_range(-3.1..3.1));
                if spots.iter().all(|o| o.position.distance(p) > 0.25) && can_take_and_place(&probe.node, target) {
                    spots.push(target);
                }
            }
        }
    }
    println!(
        "crowd: {} of {} object placements can be taken and put back, {} spots in all ({:.1} s to check)",
        placements.len(),
        metadata.objects.len(),
        spots.len(),
        checked.elapsed().as_secs_f64()
    );

    let priority = match std::env::var("CROWD_PRIORITY").as_deref() {
        Ok("normal") => BackgroundPriority::Normal,
        Ok("idle") => BackgroundPriority::Idle,
        Ok(s) if s.starts_with("nice:") => {
            BackgroundPriority::Nice(s["nice:".len()..].parse().expect("CROWD_PRIORITY=nice:N with N in 0..=19"))
        }
        Ok(s) => panic!("CROWD_PRIORITY={s}: expected idle, normal or nice:N"),
        Err(_) => HosigTasksPlugin::default().background_priority,
    };
    let avoidance = match std::env::var("CROWD_AVOIDANCE").as_deref() {
        Ok("off") => Avoidance::Off,
        Ok("plan") | Err(_) => Avoidance::PlanAround,
        Ok("replan") => Avoidance::Replan,
        Ok(s) => panic!("CROWD_AVOIDANCE={s}: expected off, plan or replan"),
    };
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin { file_path: assets.into(), ..Default::default() },
        TransformPlugin,
        HosigPlugins::default().build().set(HosigTasksPlugin {
            background_priority: priority,
            avoidance,
            idle_motion: std::env::var("CROWD_IDLE").map_or(true, |v| v != "off"),
            ..HosigTasksPlugin::default()
        }),
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / FPS)))
    .init_resource::<Probe>()
    .insert_resource(Driver {
        rng: ChaCha8Rng::seed_from_u64(SEED),
        spots: spots.clone(),
        at: HashMap::new(),
        busy: HashMap::new(),
        completed: 0,
        failed: HashMap::new(),
        examples: Vec::new(),
    })
    .add_systems(PreUpdate, (game_start, drive, game_end).chain())
    .add_systems(
        Update,
        (
            mark_start.before(HosigSystems::Perceive),
            lap(0).after(HosigSystems::Perceive).before(HosigSystems::Plan),
            lap(1).after(HosigSystems::Plan).before(HosigSystems::Sample),
            lap(2).after(HosigSystems::Sample).before(HosigSystems::Apply),
            (lap(3), mark_end).chain().after(HosigSystems::Apply),
        ),
    )
    .add_systems(
        PostUpdate,
        (mark_start.before(PoseSystems::Bind), (lap(4), mark_end).chain().after(PoseSystems::Apply)),
    );
    app.edit_schedule(Update, |s| {
        s.set_executor(SingleThreadedExecutor::new());
    });
    app.edit_schedule(PostUpdate, |s| {
        s.set_executor(SingleThreadedExecutor::new());
    });
    app.finish();
    app.cleanup();

    let w = app.world_mut();
    w.spawn(scene);
    let mut at = HashMap::new();
    for (k, o) in placements.iter().enumerate() {
        let t = Transform::from_translation(Vec3::from_array(o.position))
            .with_rotation(Quat::from_rotation_y(o.yaw_deg.to_radians()));
        at.insert(w.spawn((HosigObject { kind: o.kind.clone() }, t)).id(), Some(k));
    }
    w.resource_mut::<Driver>().at = at;
    for p in start_points(&metadata.free_points, npcs) {
        w.spawn((HosigCharacter, Npc, Transform::from_xyz(p.x, metadata.floor_height, p.y)));
    }
    println!(
        "crowd: {npcs} NPCs (avoidance {:?}), {} objects on {} spots, apartment {:.0} x {:.0} m, {seconds:.0} s at {FPS} fps, \
         background threads at priority {priority:?}",
        avoidance,
        app.world().resource::<Driver>().at.len(),
        spots.len(),
        b.max[0] - b.min[0],
        b.max[2] - b.min[2]
    );

    // Until the model is loaded and the scene built (not measured).
    let frame = Duration::from_secs_f64(1.0 / FPS);
    let ready = Instant::now();
    loop {
        app.update();
        let w = app.world_mut();
        let built = w.query::<&SceneNav>().iter(w).next().is_some();
        let models = w.resource::<HosigModels>();
        if let Some(problem) = models.motion.problem() {
            eprintln!("crowd: the motion model did not load: {problem}");
            std::process::exit(1);
        }
        if built && models.motion.ready().is_some() {
            break;
        }
        std::thread::sleep(frame);
    }
    println!("crowd: model loaded and scene built in {:.1} s", ready.elapsed().as_secs_f64());

    let frames = (seconds * FPS) as usize;
    let before = app.world().resource::<HosigStats>().clone();
    let (mut plugin_ms, mut plugin_cpu_ms, mut update_ms, mut update_cpu_ms) = (vec![], vec![], vec![], vec![]);
    let mut late = 0usize;
    let mut busy_sum = 0usize;
    let mut per_set: [Vec<f64>; 5] = Default::default();
    let mut game_cpu_ms = Vec::new();
    // Frames whose whole update took over SPIKE_MS of CPU: (frame, update, plugin, game code) in ms.
    let mut update_spikes: Vec<(usize, f64, f64, f64)> = Vec::new();
    // The plugin span of frames over SPIKE_MS: (frame, wall, CPU, waiting for a core) in ms.
    let mut spikes: Vec<(usize, f64, f64, f64)> = Vec::new();
    let (mut overlap_frames, mut closest) = (0usize, f32::INFINITY);
    let start = Instant::now();
    for k in 0..frames {
        *app.world_mut().resource_mut::<Probe>() = Probe::default();
        let (t, c) = (Instant::now(), thread_cpu());
        app.update();
        update_ms.push(t.elapsed().as_secs_f64() * 1e3);
        update_cpu_ms.push(thread_cpu().saturating_sub(c).as_secs_f64() * 1e3);
        let w = app.world_mut();
        busy_sum += w.query::<&ActiveTask>().iter(w).filter(|a| !a.timeline.frames.is_empty()).count();
        let pelvises: Vec<Vec2> = w
            .query_filtered::<&Transform, With<Npc>>()
            .iter(w)
            .map(|t| Vec2::new(t.translation.x, t.translation.z))
            .collect();
        let mut overlapping = false;
        for (i, a) in pelvises.iter().enumerate() {
            for b in &pelvises[i + 1..] {
                let d = a.distance(*b);
                closest = closest.min(d);
                overlapping |= d < OVERLAP_M;
            }
        }
        overlap_frames += usize::from(overlapping);
        let p = app.world().resource::<Probe>();
        plugin_ms.push(p.wall.as_secs_f64() * 1e3);
        plugin_cpu_ms.push(p.cpu.as_secs_f64() * 1e3);
        if p.wall.as_secs_f64() * 1e3 > SPIKE_MS {
            let ms = |d: Duration| d.as_secs_f64() * 1e3;
            spikes.push((k, ms(p.wall), ms(p.cpu), ms(p.delay)));
        }
        for (k, d) in p.sets.iter().enumerate() {
            per_set[k].push(d.as_secs_f64() * 1e3);
        }
        game_cpu_ms.push(p.game_cpu.as_secs_f64() * 1e3);
        let update_cpu = *update_cpu_ms.last().unwrap_or(&0.0);
        if update_cpu > SPIKE_MS {
            update_spikes.push((k, update_cpu, p.cpu.as_secs_f64() * 1e3, p.game_cpu.as_secs_f64() * 1e3));
        }
        let next = start + frame * (k as u32 + 1);
        match next.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            None => late += 1,
        }
    }
    let after = app.world().resource::<HosigStats>().clone();
    let switches = after.segment_switches - before.segment_switches;
    let ready_switches = after.segment_switches_ready - before.segment_switches_ready;
    let driver = app.world().resource::<Driver>();

    let report = |name: &str, ms: &[f64]| {
        let s = summarize(ms);
        println!(
            "  {name:<28} median {:>6.3} ms  p99 {:>6.3} ms  max {:>7.3} ms  frames > {BUDGET_MS} ms: {:>4}  > {SPIKE_MS} ms: {}",
            s.median, s.p99, s.max, s.over_budget, s.spikes
        );
    };
    println!(
        "crowd: {frames} frames ({late} finished after their 60 fps slot), {:.1} NPCs playing a task on average",
        busy_sum as f64 / frames.max(1) as f64
    );
    report("plugin main thread (wall)", &plugin_ms);
    report("plugin main thread (CPU)", &plugin_cpu_ms);
    report("app.update() (wall)", &update_ms);
    report("app.update() (CPU)", &update_cpu_ms);
    for (k, ms) in per_set.iter().enumerate() {
        report(&format!("  CPU in {}", SETS[k]), ms);
    }
    report("CPU in game code issuing tasks", &game_cpu_ms);
    for (k, update, plugin, game) in &update_spikes {
        println!(
            "    app.update() over {SPIKE_MS} ms of CPU at frame {k}: {update:.3} ms = plugin span {plugin:.3} + game \
             code {game:.3} + the rest of the app {:.3}",
            (update - plugin - game).max(0.0)
        );
    }
    for (k, wall, cpu, delay) in &spikes {
        println!(
            "    plugin span over {SPIKE_MS} ms at frame {k}: wall {wall:.3} ms = CPU {cpu:.3} + waiting for a core \
             {delay:.3} + neither (blocked, or the virtual CPU descheduled) {:.3}",
            (wall - cpu - delay).max(0.0)
        );
    }
    println!(
        "  segment switches {switches}, next segment ready {ready_switches} ({:.1} %), stalled frames {}",
        if switches == 0 { 100.0 } else { 100.0 * ready_switches as f64 / switches as f64 },
        after.stalled_frames - before.stalled_frames
    );
    println!(
        "  tasks started {}, completed {}, failed {:?}; route checks {}, re-plans {}",
        after.tasks_started - before.tasks_started,
        driver.completed,
        driver.failed,
        after.route_checks - before.route_checks,
        after.replans - before.replans
    );
    for e in &driver.examples {
        println!("    e.g. {e}");
    }
    let avoidance_replans = after.avoidance_replans - before.avoidance_replans;
    println!(
        "  pelvis overlaps (< {OVERLAP_M} m): {overlap_frames} of {frames} frames, closest {closest:.3} m; avoidance re-plans {avoidance_replans}"
    );
    if let Ok(path) = std::env::var("CROWD_JSON") {
        let plugin = summarize(&plugin_ms);
        let json = serde_json::json!({
            "npcs": npcs,
            "frames": frames,
            "avoidance": format!("{avoidance:?}"),
            "pelvis_overlap_frames": overlap_frames,
            "closest_pelvis_m": closest,
            "avoidance_replans": avoidance_replans,
            "segments_ready_fraction": if switches == 0 { 1.0 } else { ready_switches as f64 / switches as f64 },
            "main_thread_median_ms": plugin.median,
            "main_thread_p99_ms": plugin.p99,
            "tasks_started": after.tasks_started - before.tasks_started,
            "tasks_completed": driver.completed,
        });
        std::fs::write(&path, serde_json::to_string_pretty(&json).expect("JSON")).expect("CROWD_JSON is writable");
        println!("  figures written to {path}");
    }
}
