//! Headless Bevy tests of the task pipeline (MinimalPlugins, manual time, a tiny random-weight
//! model): tasks complete end to end, and every way a task can fail reports the right reason;
//! routes closed mid-task are re-planned or fail as unreachable; models load as assets, and a
//! missing or mismatched model file fails tasks with an error naming it.

use std::path::PathBuf;
use std::time::Duration;

use bevy::asset::AssetPlugin;
use bevy::math::Affine3A;
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_hosig::diffusion::sampler::GuidanceConfig;
use bevy_hosig::grasp::ObjectPose;
use bevy_hosig::plugin::testing::{TestLevel, headless_app, spawn_test_level};
use bevy_hosig::plugin::*;
use bevy_hosig::scene::TriangleScene;
use bevy_hosig::scene::shapes::cuboid;
use bevy_hosig::task::testing::*;
use bevy_hosig::task::{TaskFailure, TaskPhase, TaskPlannerConfig};

#[derive(Resource, Default)]
struct Log {
    started: Vec<TaskId>,
    phases: Vec<(TaskId, TaskPhase)>,
    completed: Vec<TaskCompleted>,
    failed: Vec<TaskFailed>,
}

fn collect(
    mut log: ResMut<Log>,
    mut s: MessageReader<TaskStarted>,
    mut p: MessageReader<TaskProgress>,
    mut c: MessageReader<TaskCompleted>,
    mut f: MessageReader<TaskFailed>,
) {
    log.started.extend(s.read().map(|m| m.task));
    log.phases.extend(p.read().map(|m| (m.task, m.phase)));
    log.completed.extend(c.read().cloned());
    log.failed.extend(f.read().cloned());
}

fn app() -> App {
    app_with(20.0, 1.0 / 30.0)
}

/// The headless test app: the tiny random model, `budget_ms` of sampling per frame, `frame_s` of time
/// per update.
fn app_with(budget_ms: f32, frame_s: f64) -> App {
    let mut app = headless_app(budget_ms, frame_s);
    app.init_resource::<Log>().add_systems(Last, collect);
    app
}

fn spawn(app: &mut App) -> TestLevel {
    spawn_test_level(app.world_mut())
}

/// Updates until `done` holds (false after `max` updates).
fn run_until(app: &mut App, max: usize, mut done: impl FnMut(&App) -> bool) -> bool {
    for _ in 0..max {
        app.update();
        if done(app) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

fn issue(app: &mut App, event: IssueTask) -> TaskId {
    let id = event.id;
    app.world_mut().commands().trigger(event);
    app.world_mut().flush();
    id
}

fn finished(app: &App, id: TaskId) -> bool {
    let log = app.world().resource::<Log>();
    log.completed.iter().any(|c| c.task == id) || log.failed.iter().any(|f| f.task == id)
}

fn failure(app: &App, id: TaskId) -> Option<TaskFailure> {
    app.world().resource::<Log>().failed.iter().find(|f| f.task == id).map(|f| f.reason.clone())
}

fn reached(app: &App, id: TaskId, phase: TaskPhase) -> bool {
    app.world().resource::<Log>().phases.contains(&(id, phase))
}

fn playing(app: &App, character: Entity) -> bool {
    app.world().get::<ActiveTask>(character).is_some_and(|a| a.timeline.time_s > 0.1)
}

#[test]
fn go_to_completes_at_the_planned_pelvis_anchor() {
    let mut app = app();
    let w = spawn(&mut app);
    let goal = Vec2::new(2.5, 2.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: goal }));
    assert!(run_until(&mut app, 2000, |a| finished(a, id)), "the task ends");
    assert_eq!(failure(&app, id), None);
    let log = app.world().resource::<Log>();
    assert_eq!(log.started, [id]);
    assert!(log.phases.contains(&(id, TaskPhase::Planning)) && log.phases.contains(&(id, TaskPhase::Approaching)));
    let done = log.completed.iter().find(|c| c.task == id).unwrap().clone();
    let t = app.world().get::<Transform>(w.character).unwrap();
    let end = Vec2::new(t.translation.x, t.translation.z);
    assert!(
        end.distance(Vec2::new(done.planned_pelvis.x, done.planned_pelvis.z)) < 0.05,
        "{end} vs {}",
        done.planned_pelvis
    );
    assert!(end.distance(goal) < 0.2);
    assert!(app.world().get::<CurrentPose>(w.character).unwrap().0.is_some());
    assert!(app.world().get::<ActiveTask>(w.character).is_none());
}

#[test]
fn relocate_puts_the_object_on_its_target() {
    let mut app = app();
    let w = spawn(&mut app);
    let target = ObjectPose::new(TEST_PLACE, 0.3);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 3000, |a| finished(a, id)), "the task ends");
    assert_eq!(failure(&app, id), None);
    for phase in [TaskPhase::Approaching, TaskPhase::Grasping, TaskPhase::Carrying, TaskPhase::Placing] {
        assert!(reached(&app, id, phase), "{phase:?}");
    }
    let t = app.world().get::<Transform>(w.bottle).unwrap();
    assert!(t.translation.distance(TEST_PLACE) < 0.05, "{}", t.translation);
    assert!(app.world().get::<Carried>(w.bottle).is_none());
}

/// Updates until the scene holds `object` with a transform and revision that pass `done`.
fn wait_for_scene_object(app: &mut App, object: Entity, done: impl Fn(Affine3A, u64) -> bool) -> bool {
    for _ in 0..500 {
        app.update();
        if scene_object(app, object).is_some_and(|(_, t, r)| done(t, r)) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

fn scene_object(app: &mut App, object: Entity) -> Option<(bevy_hosig::scene::ObjectId, Affine3A, u64)> {
    let root = scene_entity(app);
    let sn = app.world().get::<SceneNav>(root)?;
    let id = *sn.objects.get(&object)?;
    let transform = sn.nav.read().unwrap().scene().object(id).ok()?.transform;
    Some((id, transform, sn.revision))
}

#[test]
fn objects_spawned_moved_and_despawned_reach_the_scene_off_the_main_thread() {
    let mut app = app();
    let w = spawn(&mut app);
    assert!(wait_for_scene_object(&mut app, w.bottle, |_, _| true), "the scene is built");
    // A cup spawned and sent off in the same frame: the task waits for the cup to be in the scene.
    let cup_at = Vec3::new(1.0, 0.75, 0.3);
    let cup = app.world_mut().spawn((HosigObject { kind: "cup".into() }, Transform::from_translation(cup_at))).id();
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: cup, target }));
    assert!(run_until(&mut app, 3000, |a| finished(a, id)), "the task ends");
    assert_eq!(failure(&app, id), None);
    // The put-down reached the scene: the cup's triangles stand on the target.
    let on_target = |t: Affine3A| t.translation.distance(TEST_PLACE.into()) < 0.05;
    assert!(wait_for_scene_object(&mut app, cup, |t, _| on_target(t)), "{:?}", scene_object(&mut app, cup));

    // Game code moves the bottle: the scene follows and its revision counts the change.
    let (bottle_id, _, revision) = scene_object(&mut app, w.bottle).expect("the bottle is in the scene");
    let moved_to = Vec3::new(1.0, 0.75, -0.3);
    app.world_mut().get_mut::<Transform>(w.bottle).unwrap().translation = moved_to;
    let followed = |t: Affine3A, r: u64| t.translation.distance(moved_to.into()) < 1e-5 && r > revision;
    assert!(wait_for_scene_object(&mut app, w.bottle, followed), "the scene moved the bottle");

    // Despawned, it leaves the scene.
    app.world_mut().despawn(w.bottle);
    let root = scene_entity(&mut app);
    assert!(run_until(&mut app, 200, |a| a
        .world()
        .get::<SceneNav>(root)
        .is_some_and(|s| !s.objects.contains_key(&w.bottle))));
    let nav = app.world().get::<SceneNav>(root).unwrap().nav.clone();
    assert!(nav.read().unwrap().scene().object(bottle_id).is_err(), "its triangles are gone");

    // An object of an unknown kind never enters the scene: a task for it fails instead of waiting.
    let teapot =
        app.world_mut().spawn((HosigObject { kind: "teapot".into() }, Transform::from_translation(cup_at))).id();
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: teapot, target }));
    assert!(run_until(&mut app, 200, |a| finished(a, id)));
    assert!(matches!(failure(&app, id), Some(TaskFailure::ObjectMissing(_))), "{:?}", failure(&app, id));
}

#[test]
fn unreachable_goals_and_targets_inside_furniture_fail_with_their_reasons() {
    let mut app = app();
    let w = spawn(&mut app);
    let a = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: TEST_CLOSED }));
    let inside = ObjectPose::new(TEST_TABLE_CENTRE, 0.0);
    let b = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target: inside }));
    assert!(run_until(&mut app, 600, |x| finished(x, a) && finished(x, b)));
    assert!(matches!(failure(&app, a), Some(TaskFailure::Unreachable(_))), "{:?}", failure(&app, a));
    assert!(matches!(failure(&app, b), Some(TaskFailure::TargetInsideFurniture(_))), "{:?}", failure(&app, b));
    // The object never moved.
    assert!(app.world().get::<Transform>(w.bottle).unwrap().translation.distance(TEST_BOTTLE) < 1e-6);
}

#[test]
fn despawning_the_object_mid_task_fails_cleanly() {
    let mut app = app();
    let w = spawn(&mut app);
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 1000, |a| playing(a, w.character)));
    app.world_mut().despawn(w.bottle);
    assert!(run_until(&mut app, 50, |a| finished(a, id)));
    assert!(matches!(failure(&app, id), Some(TaskFailure::ObjectMissing(_))), "{:?}", failure(&app, id));
    assert!(app.world().get::<ActiveTask>(w.character).is_none());
    // The character keeps its last played pose, and can take the next task.
    assert!(app.world().get::<CurrentPose>(w.character).unwrap().0.is_some());
    let next = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(-2.0, -2.0) }));
    assert!(run_until(&mut app, 2000, |a| finished(a, next)));
    assert_eq!(failure(&app, next), None);
}

#[test]
fn despawning_the_character_mid_task_leaves_the_object_resting() {
    let mut app = app();
    let w = spawn(&mut app);
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 1000, |a| playing(a, w.character)));
    app.world_mut().despawn(w.character);
    assert!(run_until(&mut app, 50, |a| finished(a, id)));
    assert!(matches!(failure(&app, id), Some(TaskFailure::CharacterMissing(_))), "{:?}", failure(&app, id));
    let t = app.world().get::<Transform>(w.bottle).unwrap();
    assert!(t.translation.distance(TEST_BOTTLE) < 1e-5, "back where it was: {}", t.translation);
    assert!(app.world().get::<Carried>(w.bottle).is_none());
}

#[test]
fn cancelled_and_replaced_tasks_report_cancelled() {
    let mut app = app();
    let w = spawn(&mut app);
    let a = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    assert!(run_until(&mut app, 1000, |x| playing(x, w.character)));
    app.world_mut().commands().trigger(CancelTask::current(w.character));
    assert!(run_until(&mut app, 10, |x| finished(x, a)));
    assert_eq!(failure(&app, a), Some(TaskFailure::Cancelled));

    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let b = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 1000, |x| playing(x, w.character)));
    let c = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(-2.0, -2.0) }).replacing());
    assert!(run_until(&mut app, 2000, |x| finished(x, c)));
    assert_eq!(failure(&app, b), Some(TaskFailure::Cancelled));
    assert_eq!(failure(&app, c), None);
    // The replaced relocation put the object back where it was (it had not been put down).
    let t = app.world().get::<Transform>(w.bottle).unwrap();
    assert!(t.translation.distance(TEST_BOTTLE) < 1e-5, "{}", t.translation);
}

/// What one character's observers heard (entity events on that character only).
#[derive(Component, Default)]
struct Heard {
    started: Vec<TaskId>,
    completed: Vec<TaskId>,
    failed: Vec<(TaskId, TaskFailure)>,
}

fn observe_results(app: &mut App, character: Entity) {
    let mut e = app.world_mut().entity_mut(character);
    e.insert(Heard::default());
    e.observe(|ev: On<TaskStarted>, mut h: Query<&mut Heard>| h.get_mut(ev.character).unwrap().started.push(ev.task));
    e.observe(|ev: On<TaskCompleted>, mut h: Query<&mut Heard>| {
        h.get_mut(ev.character).unwrap().completed.push(ev.task)
    });
    e.observe(|ev: On<TaskFailed>, mut h: Query<&mut Heard>| {
        h.get_mut(ev.character).unwrap().failed.push((ev.task, ev.reason.clone()))
    });
}

#[test]
fn results_are_entity_events_on_their_character_and_the_status_follows_the_task() {
    let mut app = app();
    let w = spawn(&mut app);
    let other = app.world_mut().spawn((HosigCharacter, Transform::from_xyz(-2.0, 0.0, -2.0))).id();
    observe_results(&mut app, w.character);
    observe_results(&mut app, other);
    let goal = Vec2::new(2.5, 2.0);
    let a = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: goal }));
    let b = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(2.0, -1.0) }));
    assert!(run_until(&mut app, 100, |x| x.world().get::<TaskStatus>(w.character).unwrap().current.is_some()));
    let status = app.world().get::<TaskStatus>(w.character).unwrap().clone();
    assert_eq!((status.current, status.queued), (Some(a), 1), "{status:?}");
    assert!(run_until(&mut app, 1000, |x| playing(x, w.character)));
    let mut last = 0.0;
    assert!(run_until(&mut app, 2000, |x| {
        let s = x.world().get::<TaskStatus>(w.character).unwrap();
        if s.current == Some(a) {
            assert!(s.progress >= last && s.progress <= 1.0, "progress {} after {last}", s.progress);
            last = s.progress;
            assert_eq!(s.phase, Some(TaskPhase::Approaching));
        }
        finished(x, a)
    }));
    assert!(last > 0.5, "progress reached {last}");
    assert!(run_until(&mut app, 2000, |x| finished(x, b)));
    app.update();
    assert_eq!(*app.world().get::<TaskStatus>(w.character).unwrap(), TaskStatus::default(), "idle again");
    let heard = app.world().get::<Heard>(w.character).unwrap();
    assert_eq!((heard.started.as_slice(), heard.completed.as_slice()), ([a, b].as_slice(), [a, b].as_slice()));
    assert!(heard.failed.is_empty());
    let quiet = app.world().get::<Heard>(other).unwrap();
    assert!(quiet.started.is_empty() && quiet.completed.is_empty() && quiet.failed.is_empty());
}

#[test]
fn queued_tasks_are_cancelled_by_id_or_cleared_and_each_reports_it() {
    let mut app = app();
    let w = spawn(&mut app);
    observe_results(&mut app, w.character);
    let go = |x: f32| HosigTask::GoTo { target: Vec2::new(x, 2.0) };
    let a = issue(&mut app, IssueTask::new(w.character, go(2.5)));
    let b = issue(&mut app, IssueTask::new(w.character, go(2.0)));
    let c = issue(&mut app, IssueTask::new(w.character, go(1.5)));
    let d = issue(&mut app, IssueTask::new(w.character, go(1.0)));
    assert!(run_until(&mut app, 1000, |x| playing(x, w.character)));
    // A queued task by id leaves the queue; the running one goes on.
    app.world_mut().commands().trigger(CancelTask::task(w.character, c));
    app.update();
    assert_eq!(failure(&app, c), Some(TaskFailure::Cancelled));
    assert!(!finished(&app, a));
    assert_eq!(app.world().get::<TaskStatus>(w.character).unwrap().queued, 2);
    // An id the character does not have changes nothing.
    app.world_mut().commands().trigger(CancelTask::task(w.character, TaskId(u64::MAX)));
    app.update();
    assert_eq!(app.world().get::<TaskStatus>(w.character).unwrap().queued, 2);
    // Clearing drops b and d; the running task by its id ends too.
    app.world_mut().commands().trigger(ClearQueue { character: w.character });
    app.world_mut().commands().trigger(CancelTask::task(w.character, a));
    assert!(run_until(&mut app, 10, |x| finished(x, a)));
    for id in [a, b, d] {
        assert_eq!(failure(&app, id), Some(TaskFailure::Cancelled), "{id:?}");
    }
    let heard = app.world().get::<Heard>(w.character).unwrap();
    assert_eq!(heard.failed.len(), 4, "one result per task: {:?}", heard.failed);
    assert_eq!(heard.started, [a], "the dropped tasks never started");
    app.update();
    assert_eq!(*app.world().get::<TaskStatus>(w.character).unwrap(), TaskStatus::default());
    // A replacing task cancels what was queued too.
    let e = issue(&mut app, IssueTask::new(w.character, go(2.5)));
    let f = issue(&mut app, IssueTask::new(w.character, go(2.0)));
    let g = issue(&mut app, IssueTask::new(w.character, go(1.5)).replacing());
    assert!(run_until(&mut app, 2000, |x| finished(x, g)));
    assert_eq!(failure(&app, f), Some(TaskFailure::Cancelled));
    assert!(finished(&app, e));
    // A task for an entity that is not a character fails instead of vanishing.
    let stranger = app.world_mut().spawn(Transform::default()).id();
    let h = issue(&mut app, IssueTask::new(stranger, go(1.0)));
    app.update();
    assert!(matches!(failure(&app, h), Some(TaskFailure::CharacterMissing(_))), "{:?}", failure(&app, h));
}

#[test]
fn per_character_settings_change_the_walk_and_bad_ones_fail_typed() {
    let mut app = app();
    let w = spawn(&mut app);
    let goal = HosigTask::GoTo { target: Vec2::new(2.5, 2.0) };
    let frames = |app: &mut App, id: TaskId| {
        let mut total = 0;
        assert!(run_until(app, 3000, |x| {
            if let Some(a) = x.world().get::<ActiveTask>(w.character).filter(|a| a.id == id) {
                total = total.max(a.timeline.total_frames);
            }
            finished(x, id)
        }));
        assert_eq!(failure(app, id), None);
        total
    };
    let normal = issue(&mut app, IssueTask::new(w.character, goal.clone()));
    let normal_frames = frames(&mut app, normal);
    // Back to the start, then the same walk at half the speed.
    let back = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(0.0, -1.5) }));
    assert!(run_until(&mut app, 3000, |x| finished(x, back)));
    let speed = TaskPlannerConfig::default().walk_speed / 2.0;
    app.world_mut().entity_mut(w.character).insert(CharacterSettings { walk_speed: Some(speed), ..Default::default() });
    let slow = issue(&mut app, IssueTask::new(w.character, goal.clone()));
    let slow_frames = frames(&mut app, slow);
    assert!(slow_frames as f32 > normal_frames as f32 * 1.4, "{slow_frames} vs {normal_frames} frames");
    app.world_mut().entity_mut(w.character).insert(CharacterSettings { walk_speed: Some(-1.0), ..Default::default() });
    let bad = issue(&mut app, IssueTask::new(w.character, goal));
    assert!(run_until(&mut app, 1000, |x| finished(x, bad)));
    assert!(matches!(failure(&app, bad), Some(TaskFailure::InvalidSettings(_))), "{:?}", failure(&app, bad));
}

/// A kinematic character controller: applies the published root motion (a game's would collide).
fn controller(mut npcs: Query<(&mut Transform, &RootMotion), With<Controlled>>) {
    for (mut t, m) in &mut npcs {
        t.translation += m.delta;
        t.rotation = Quat::from_rotation_y(m.yaw_delta) * t.rotation;
    }
}

#[derive(Component)]
struct Controlled;

#[test]
fn a_character_whose_rig_cannot_be_driven_fails_its_tasks_typed() {
    let mut app = app();
    let w = spawn(&mut app);
    // A skinned mesh below the character whose joints match no humanoid: a chain of five bones.
    let world = app.world_mut();
    let mut joints: Vec<Entity> = Vec::new();
    for j in 0..5 {
        let parent = joints.last().copied().unwrap_or(w.character);
        joints.push(
            world.spawn((Name::new(format!("Bone.00{j}")), Transform::from_xyz(0.0, 0.2, 0.0), ChildOf(parent))).id(),
        );
    }
    world.spawn((
        bevy::mesh::skinning::SkinnedMesh { joints, ..default() },
        Transform::default(),
        ChildOf(w.character),
    ));
    // Issued before the rig is bound: the task starts, then fails once the binding has.
    let early = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    assert!(run_until(&mut app, 50, |a| finished(a, early)));
    assert!(app.world().get::<RigBindError>(w.character).is_some());
    assert!(matches!(failure(&app, early), Some(TaskFailure::RigUnusable(_))), "{:?}", failure(&app, early));
    // Issued after: it fails as it starts, naming what is missing.
    let late = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    assert!(run_until(&mut app, 10, |a| finished(a, late)));
    let reason = failure(&app, late);
    assert!(matches!(&reason, Some(TaskFailure::RigUnusable(why)) if why.contains("no joint")), "{reason:?}");
    assert!(app.world().get::<ActiveTask>(w.character).is_none());
}

#[test]
fn published_root_motion_leaves_the_transform_to_the_game() {
    let mut app = app();
    app.add_systems(Update, controller.after(HosigSystems::Apply));
    let w = spawn(&mut app);
    let start = app.world().get::<Transform>(w.character).unwrap().translation;
    app.world_mut().entity_mut(w.character).insert(RootMotionMode::Publish);
    let goal = Vec2::new(2.5, 2.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: goal }));
    // Nothing applies the motion: the character stays, the plan walks on, the body is drawn at the
    // character (its model-space pose stays near the origin).
    let (mut path, mut net, mut moving) = (0.0f32, Vec3::ZERO, 0usize);
    let (mut first, mut last) = (None, Vec3::ZERO);
    assert!(run_until(&mut app, 2000, |a| {
        let m = a.world().get::<RootMotion>(w.character).unwrap();
        path += m.delta.length();
        net += m.delta;
        if m.planned != Transform::default() {
            first.get_or_insert(m.planned.translation);
            last = m.planned.translation;
        }
        moving += usize::from(m.velocity.length() > 0.2);
        let pose = a.world().get::<CurrentPose>(w.character).unwrap().0.as_ref();
        assert!(pose.is_none_or(|p| Vec2::new(p.root_translation.x, p.root_translation.z).length() < 0.3));
        finished(a, id)
    }));
    assert_eq!(failure(&app, id), None);
    let t = app.world().get::<Transform>(w.character).unwrap().translation;
    assert!((t - start).length() < 1e-5, "the plugin left the transform alone: {t}");
    // The deltas add up to the plan's own move, which ends at the goal. (Their summed length is
    // no measure: the random model's root jitters, 7-14 m of it on this 4.3 m walk.)
    let straight = goal.distance(Vec2::new(start.x, start.z));
    let planned = last - first.unwrap();
    assert!(Vec2::new(net.x - planned.x, net.z - planned.z).length() < 1e-3, "published {net}, planned {planned}");
    assert!(Vec2::new(last.x, last.z).distance(goal) < 0.3, "the plan ends at {last}, the goal is {goal}");
    assert!(path > 0.8 * straight, "the published walk: {path} m for {straight} m");
    println!("published path {path:.2} m, net {:.2} m, planned end {last}", net.length());
    assert!(moving > 30, "a walking velocity was published on {moving} frames");
    app.update();
    assert_eq!(*app.world().get::<RootMotion>(w.character).unwrap(), RootMotion::default(), "at rest after");
    // A controller that applies it arrives where the plan does.
    app.world_mut().entity_mut(w.character).insert(Controlled);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: goal }));
    let (mut first, mut last) = (None::<Vec3>, Vec3::ZERO);
    assert!(run_until(&mut app, 2000, |a| {
        let m = a.world().get::<RootMotion>(w.character).unwrap();
        if m.planned != Transform::default() {
            first.get_or_insert(m.planned.translation);
            last = m.planned.translation;
        }
        finished(a, id)
    }));
    app.update();
    // Every frame's move was applied: the character moved as far as the plan did (from where it
    // was: the random model's first frame is not where the character stands).
    let (first, t) = (first.unwrap(), app.world().get::<Transform>(w.character).unwrap().translation);
    let moved = Vec2::new(t.x - start.x, t.z - start.z);
    let planned = Vec2::new(last.x - first.x, last.z - first.z);
    assert!(moved.distance(planned) < 1e-3, "moved {moved}, the plan {planned}");
    assert!(planned.length() > 2.0);
}

#[test]
fn a_task_waits_for_a_level_that_is_still_loading() {
    let mut app = app();
    // A level whose meshes have not spawned yet (a glTF level loading): no scene is built.
    let level = app.world_mut().spawn(HosigScene::from_meshes()).id();
    let character = app.world_mut().spawn((HosigCharacter, Transform::from_xyz(0.0, 0.0, -1.5))).id();
    let id = issue(&mut app, IssueTask::new(character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    for _ in 0..60 {
        app.update();
    }
    assert!(!finished(&app, id), "the task waits: {:?}", failure(&app, id));
    // The level finishes loading: the task runs on it.
    let mut scene = HosigScene::from_triangles(test_scene(false).unwrap());
    scene.map = test_map_config();
    app.world_mut().entity_mut(level).insert(scene);
    assert!(run_until(&mut app, 3000, |a| finished(a, id)));
    assert_eq!(failure(&app, id), None);

    // A level that never loads fails the task, typed, after LEVEL_WAIT_S of game time.
    let mut app = app_with(20.0, 0.5);
    app.world_mut().spawn(HosigScene::from_meshes());
    let character = app.world_mut().spawn((HosigCharacter, Transform::default())).id();
    let id = issue(&mut app, IssueTask::new(character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    // (Virtual time advances at most 0.25 s per update.)
    assert!(run_until(&mut app, (LEVEL_WAIT_S / 0.25) as usize + 20, |a| finished(a, id)));
    assert!(
        matches!(failure(&app, id), Some(TaskFailure::NoScene(m)) if m.contains("loading")),
        "{:?}",
        failure(&app, id)
    );
}

#[test]
fn segment_switches_that_playback_waits_for_are_counted() {
    // One denoising step per sampling task and half a second per update: the sampler is slower than
    // playback, which runs out of frames at every segment.
    let mut app = app_with(0.1, 0.5);
    let w = spawn(&mut app);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    assert!(run_until(&mut app, 3000, |a| finished(a, id)));
    assert_eq!(failure(&app, id), None);
    let stats = app.world().resource::<HosigStats>().clone();
    assert!(stats.segment_switches > 0, "{stats:?}");
    assert!(stats.segment_switches_ready < stats.segment_switches, "{stats:?}");
    assert!(stats.stalled_frames > 0 && stats.ready_fraction() < 1.0, "{stats:?}");
    assert_eq!(stats.tasks_started, 1);
}

// ---- routes that close mid-task ----------------------------------------------------------------

/// The test room with extra wall boxes `(min, max)`.
fn room_with(walls: &[(Vec3, Vec3)]) -> TriangleScene {
    let mut scene = test_scene(false).unwrap();
    for (k, (min, max)) in walls.iter().enumerate() {
        let m = cuboid(*min, *max);
        scene.add_object(&format!("structure:wall:extra{k}"), &m.positions, &m.triangles, Affine3A::IDENTITY).unwrap();
    }
    scene
}

/// Four walls closing a square of half size `half` around `c` (floor x, z).
fn closed_box(c: Vec2, half: f32) -> Vec<(Vec3, Vec3)> {
    let (t, h) = (0.1, 2.0);
    vec![
        (Vec3::new(c.x - half, 0.0, c.y - half), Vec3::new(c.x + half, h, c.y - half + t)),
        (Vec3::new(c.x - half, 0.0, c.y + half - t), Vec3::new(c.x + half, h, c.y + half)),
        (Vec3::new(c.x - half, 0.0, c.y - half), Vec3::new(c.x - half + t, h, c.y + half)),
        (Vec3::new(c.x + half - t, 0.0, c.y - half), Vec3::new(c.x + half, h, c.y + half)),
    ]
}

fn scene_entity(app: &mut App) -> Entity {
    let mut q = app.world_mut().query_filtered::<Entity, With<HosigScene>>();
    q.single(app.world()).unwrap()
}

fn generation(app: &mut App) -> Option<u64> {
    let e = scene_entity(app);
    app.world().get::<SceneNav>(e).map(|s| s.generation)
}

fn set_time_step(app: &mut App, seconds: f64) {
    app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(seconds)));
}

/// Replaces the level's triangles (a door closing, furniture moved) while time stands still, and
/// keeps it still until the running task has reacted (re-planned or ended): manual time makes the
/// test independent of how fast the rebuild runs.
fn close_route_and_wait(app: &mut App, id: TaskId, walls: &[(Vec3, Vec3)]) {
    let before = generation(app).unwrap();
    set_time_step(app, 0.0);
    let root = scene_entity(app);
    let mut scene = HosigScene::from_triangles(room_with(walls));
    scene.map = test_map_config();
    app.world_mut().entity_mut(root).insert(scene);
    assert!(
        run_until(app, 5000, |a| { a.world().resource::<HosigStats>().replans > 0 || finished(a, id) }),
        "the closure is noticed"
    );
    assert!(generation(app).unwrap() > before, "the scene was rebuilt");
    set_time_step(app, 1.0 / 30.0);
}

fn phase_playing(app: &App, character: Entity, phase: TaskPhase) -> bool {
    app.world().get::<ActiveTask>(character).is_some_and(|a| a.phase == phase && a.timeline.time_s > 0.2)
}

/// Playback is half-way through the first span of `phase`.
fn half_way_through(app: &App, character: Entity, phase: TaskPhase) -> bool {
    app.world().get::<ActiveTask>(character).is_some_and(|a| {
        let played = (a.timeline.time_s * bevy_hosig::motion::FPS) as usize;
        a.timeline
            .spans
            .iter()
            .find(|s| s.phase == phase)
            .is_some_and(|s| played >= (s.start + s.end) / 2 && played < s.end)
    })
}

#[test]
fn a_goal_closed_off_mid_walk_fails_as_unreachable() {
    let mut app = app();
    let w = spawn(&mut app);
    let goal = Vec2::new(0.0, 2.5);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: goal }));
    assert!(run_until(&mut app, 1000, |a| phase_playing(a, w.character, TaskPhase::Approaching)));
    assert!(!finished(&app, id));
    close_route_and_wait(&mut app, id, &closed_box(goal, 0.6));
    assert!(run_until(&mut app, 2000, |a| finished(a, id)));
    assert!(matches!(failure(&app, id), Some(TaskFailure::Unreachable(_))), "{:?}", failure(&app, id));
    assert!(app.world().get::<ActiveTask>(w.character).is_none());
    assert_eq!(app.world().resource::<HosigStats>().replans, 1);
}

#[test]
fn a_route_blocked_mid_walk_is_replanned_and_completes() {
    let mut app = app();
    let w = spawn(&mut app);
    let goal = Vec2::new(0.0, 2.5);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: goal }));
    assert!(run_until(&mut app, 1000, |a| phase_playing(a, w.character, TaskPhase::Approaching)));
    // A wall across the gap between the tables: the way around them stays open.
    close_route_and_wait(&mut app, id, &[(Vec3::new(-1.0, 0.0, -0.05), Vec3::new(1.0, 1.0, 0.05))]);
    assert!(app.world().get::<ActiveTask>(w.character).is_some_and(|a| a.replans == 1));
    assert!(run_until(&mut app, 4000, |a| finished(a, id)), "the task ends");
    assert_eq!(failure(&app, id), None);
    let t = app.world().get::<Transform>(w.character).unwrap();
    let end = Vec2::new(t.translation.x, t.translation.z);
    assert!(end.distance(goal) < 0.2, "{end}");
    assert_eq!(app.world().resource::<HosigStats>().replans, 1);
}

#[test]
fn a_target_closed_off_mid_carry_fails_as_unreachable_and_the_object_stays_in_the_hand() {
    let mut app = app();
    let w = spawn(&mut app);
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 3000, |a| phase_playing(a, w.character, TaskPhase::Carrying)));
    assert!(app.world().get::<Carried>(w.bottle).is_some());
    // Walls around the other table and the place to stand at it.
    let mut walls = closed_box(Vec2::new(-1.25, 0.0), 1.0);
    walls.push((Vec3::new(-2.3, 0.0, -1.0), Vec3::new(-2.2, 2.0, 1.0)));
    close_route_and_wait(&mut app, id, &walls);
    assert!(run_until(&mut app, 2000, |a| finished(a, id)));
    assert!(matches!(failure(&app, id), Some(TaskFailure::Unreachable(_))), "{:?}", failure(&app, id));
    // Never dropped over a gap, never teleported: it stays in the hand (the carry had just begun:
    // the hand is still by the table), for a later relocation to take on.
    app.update();
    let (at, hand) = object_and_hand(&app, w.character).expect("held");
    assert!(at.distance(hand) < 1e-3, "in the hand at {at}, the hand at {hand}");
    assert_eq!(app.world().get::<Holding>(w.character).map(|h| h.object), Some(w.bottle));
    assert!(app.world().get::<Carried>(w.bottle).is_some());
}

#[test]
fn a_route_blocked_mid_carry_is_replanned_and_the_object_reaches_its_target() {
    let mut app = app();
    let w = spawn(&mut app);
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 3000, |a| phase_playing(a, w.character, TaskPhase::Carrying)));
    // A wall between the tables, across the carry: the way around it stays open.
    close_route_and_wait(&mut app, id, &[(Vec3::new(-0.05, 0.0, -1.2), Vec3::new(0.05, 1.0, 1.2))]);
    assert!(app.world().get::<ActiveTask>(w.character).is_some_and(|a| a.replans == 1));
    assert!(run_until(&mut app, 4000, |a| finished(a, id)), "the task ends");
    assert_eq!(failure(&app, id), None);
    assert!(reached(&app, id, TaskPhase::Placing));
    let t = app.world().get::<Transform>(w.bottle).unwrap();
    assert!(t.translation.distance(TEST_PLACE) < 0.05, "{}", t.translation);
    assert!(app.world().get::<Carried>(w.bottle).is_none());
}

/// Where the hand of a character holding an object has it now (the canonical wrist with the grip's
/// offset, on the character's world pose), and where the object is.
fn object_and_hand(app: &App, character: Entity) -> Option<(Vec3, Vec3)> {
    let holding = app.world().get::<Holding>(character)?;
    let grip = holding.grip()?;
    let t = app.world().get::<Transform>(character)?;
    let mut pose = app.world().get::<CurrentPose>(character)?.0.clone()?;
    let q = Quat::from_rotation_y(bevy_hosig::skeleton::rotation::heading_of(t.rotation));
    pose.root_translation = t.translation + q * pose.root_translation;
    pose.local_rotations[bevy_hosig::skeleton::PELVIS] = q * pose.local_rotations[bevy_hosig::skeleton::PELVIS];
    let w = bevy_hosig::skeleton::Skeleton::canonical().forward_kinematics(&pose);
    let wrist = grip.rule.hand.wrist();
    let hand = grip.rule.in_hand((w.positions[wrist], w.rotations[wrist])).0;
    Some((app.world().get::<Transform>(holding.object)?.translation, hand))
}

/// Cancels `character`'s relocation of the bottle half-way through the carry; returns where the
/// bottle was on the last frame the task played.
fn cancel_mid_carry(app: &mut App, w: &TestLevel) -> Vec3 {
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let id = issue(app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(app, 3000, |a| half_way_through(a, w.character, TaskPhase::Carrying)));
    let before = app.world().get::<Transform>(w.bottle).unwrap().translation;
    assert!(before.distance(TEST_BOTTLE) > 0.05, "the bottle is in the hand: {before}");
    app.world_mut().commands().trigger(CancelTask::current(w.character));
    assert!(run_until(app, 10, |a| finished(a, id)));
    assert_eq!(failure(app, id), Some(TaskFailure::Cancelled));
    before
}

#[test]
fn a_plain_cancel_mid_carry_keeps_the_object_in_the_hand_until_a_relocation_puts_it_down() {
    let mut app = app();
    let w = spawn(&mut app);
    let before = cancel_mid_carry(&mut app, &w);
    app.update();
    assert_eq!(app.world().get::<Holding>(w.character).map(|h| h.object), Some(w.bottle), "it is held");
    assert!(app.world().get::<Carried>(w.bottle).is_some(), "the scene still has it where it was taken from");
    let (at, hand) = object_and_hand(&app, w.character).unwrap();
    assert!(at.distance(before) < 0.05, "no teleport: {before} -> {at}");
    assert!(at.distance(hand) < 1e-3, "in the hand: {at} vs {hand}");
    // While the character idles (generated on the workers in wall time) the object stays in its hand.
    let mut idled = 0;
    assert!(run_until(&mut app, 6000, |a| {
        let (at, hand) = object_and_hand(a, w.character).unwrap();
        assert!(at.distance(hand) < 1e-3, "in the hand: {at} vs {hand}");
        idled += usize::from(a.world().get::<IdleMotion>(w.character).is_some_and(|i| i.is_playing()));
        idled > 30
    }));
    // A task that needs the hand fails, typed, and the object stays in it.
    let seat = bevy_hosig::task::ChairRef::Seat { position: Vec3::new(0.0, 0.45, 1.5), facing_deg: 180.0 };
    let sit = issue(&mut app, IssueTask::new(w.character, HosigTask::SitOn { chair: seat }));
    assert!(run_until(&mut app, 2000, |a| finished(a, sit)));
    assert!(matches!(failure(&app, sit), Some(TaskFailure::HandsFull(_))), "{:?}", failure(&app, sit));
    app.update();
    assert!(app.world().get::<Holding>(w.character).is_some());
    // A walk carries it along and ends with it still in the hand.
    let from = app.world().get::<Transform>(w.bottle).unwrap().translation;
    let walk = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(0.0, -1.5) }));
    assert!(run_until(&mut app, 3000, |a| finished(a, walk)));
    assert_eq!(failure(&app, walk), None);
    app.update();
    let (at, hand) = object_and_hand(&app, w.character).expect("still held after the walk");
    // Where the walk starts depends on when the cancel came (wall-time sampling): the bottle is
    // checked against the character that carried it, not against a distance.
    let body = app.world().get::<Transform>(w.character).unwrap().translation;
    assert!(Vec2::new(body.x, body.z).distance(Vec2::new(0.0, -1.5)) < 0.3, "the walk ended at {body}");
    assert!(at.distance(hand) < 1e-3, "in the hand: {at} vs {hand}");
    assert!(
        Vec2::new(at.x - body.x, at.z - body.z).length() < 1.0,
        "carried along from {from} to {at}, body at {body}"
    );
    // Its relocation carries it to the target and puts it down there.
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let put = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 3000, |a| finished(a, put)));
    assert_eq!(failure(&app, put), None);
    assert!(!reached(&app, put, TaskPhase::Grasping), "no second pick-up");
    app.update();
    assert!(app.world().get::<Transform>(w.bottle).unwrap().translation.distance(TEST_PLACE) < 0.05);
    assert!(app.world().get::<Holding>(w.character).is_none());
    assert!(app.world().get::<Carried>(w.bottle).is_none());
}

#[test]
fn a_character_despawned_or_an_object_despawned_while_held_leaves_the_rest_valid() {
    let mut app = app();
    let w = spawn(&mut app);
    cancel_mid_carry(&mut app, &w);
    app.update();
    assert!(app.world().get::<Holding>(w.character).is_some());
    // Nobody else can take it from the hand.
    let other = app.world_mut().spawn((HosigCharacter, Transform::from_xyz(-1.0, 0.0, -1.5))).id();
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let take = issue(&mut app, IssueTask::new(other, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 50, |a| finished(a, take)));
    assert!(matches!(failure(&app, take), Some(TaskFailure::ObjectInUse(_))), "{:?}", failure(&app, take));
    // Its character vanishes: the bottle goes back where it was taken from, free again.
    app.world_mut().despawn(w.character);
    app.update();
    app.update();
    assert!(app.world().get::<Transform>(w.bottle).unwrap().translation.distance(TEST_BOTTLE) < 1e-5);
    assert!(app.world().get::<Carried>(w.bottle).is_none());
    let again = issue(&mut app, IssueTask::new(other, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 4000, |a| finished(a, again)));
    assert_eq!(failure(&app, again), None);
    // A held object despawned: the holding ends and its character takes any task again.
    let mut app = self::app();
    let w = spawn(&mut app);
    cancel_mid_carry(&mut app, &w);
    app.update();
    app.world_mut().despawn(w.bottle);
    app.update();
    app.update();
    assert!(app.world().get::<Holding>(w.character).is_none());
    let seat = bevy_hosig::task::ChairRef::Seat { position: Vec3::new(0.0, 0.45, 1.5), facing_deg: 180.0 };
    let sit = issue(&mut app, IssueTask::new(w.character, HosigTask::SitOn { chair: seat }));
    assert!(run_until(&mut app, 3000, |a| finished(a, sit)));
    assert_eq!(failure(&app, sit), None);
}

#[test]
fn a_put_down_cancel_mid_carry_carries_the_object_back_and_sets_it_down_there() {
    let mut app = app();
    let w = spawn(&mut app);
    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 3000, |a| half_way_through(a, w.character, TaskPhase::Carrying)));
    app.world_mut().commands().trigger(CancelTask::put_down(w.character));
    app.update();
    assert!(!finished(&app, id), "the task goes on while the object is carried back");
    assert!(app.world().get::<ActiveTask>(w.character).is_some_and(|a| a.is_putting_back()));
    // Where the played frames hold the object in the last frame before the task ends: the hand
    // sets it down there, so ending the task moves nothing (the test model's hand motion is
    // noise, but the clean-up puts the wrist on the release anchor).
    let mut before_end = Vec3::ZERO;
    let done = run_until(&mut app, 4000, |a| {
        let ended = finished(a, id);
        if !ended {
            before_end = a.world().get::<Transform>(w.bottle).unwrap().translation;
        }
        ended
    });
    assert!(done, "the put-back ends");
    assert_eq!(failure(&app, id), Some(TaskFailure::Cancelled), "it is still a cancel");
    assert!(reached(&app, id, TaskPhase::Placing));
    assert!(before_end.distance(TEST_BOTTLE) < 0.05, "set down by the hand at {before_end}");
    let t = app.world().get::<Transform>(w.bottle).unwrap();
    assert!(t.translation.distance(TEST_BOTTLE) < 0.05, "back where it was taken from: {}", t.translation);
    assert!(app.world().get::<Carried>(w.bottle).is_none());
}

#[test]
fn idle_characters_move_on_their_spot_and_a_cancelled_walk_ends_in_generated_motion() {
    let mut app = app();
    let w = spawn(&mut app);
    app.update();
    // Never the bind pose: a character stands before any motion is ready.
    assert!(app.world().get::<CurrentPose>(w.character).unwrap().0.is_some());
    let playing = |a: &App| a.world().get::<IdleMotion>(w.character).is_some_and(|i| i.is_playing());
    assert!(run_until(&mut app, 6000, playing), "an idle is generated");
    let spot = *app.world().get::<Transform>(w.character).unwrap();
    let pose_now = |a: &App| a.world().get::<CurrentPose>(w.character).unwrap().0.clone().unwrap();
    let first = pose_now(&app);
    for _ in 0..30 {
        app.update();
    }
    let later = pose_now(&app);
    let moved = first.local_rotations.iter().zip(&later.local_rotations).map(|(a, b)| a.angle_between(*b)).sum::<f32>();
    assert!(moved > 1e-3, "the idle moves the body ({moved} rad over 30 frames)");
    assert_eq!(*app.world().get::<Transform>(w.character).unwrap(), spot, "on its spot");

    // A walk cancelled half-way: the idle takes over from the pose the walk was in.
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    // Planning runs on the workers, in wall time: on a loaded machine it can take more than a few
    // frames (this waited 5 frames once and failed once in a full test run).
    assert!(!playing(&app) || run_until(&mut app, 600, |a| !playing(a)), "a task stops the idle");
    // Sampled on the workers in wall time: twice in full test runs 3,000 frames were not enough
    // (never when the file runs alone, even beside two busy loops).
    let half_way = run_until(&mut app, 20_000, |a| half_way_through(a, w.character, TaskPhase::Approaching));
    let state = app.world().get::<ActiveTask>(w.character).map(|a| {
        let t = &a.timeline;
        (a.sampler_state(), a.current_frame(), t.frames.len(), t.total_frames, t.spans.clone(), t.stalls)
    });
    assert!(
        half_way,
        "half-way through the walk: it ended {:?}; (sampler, frame, ready, total, spans, stalls) {state:?}",
        finished(&app, id).then(|| failure(&app, id))
    );
    app.world_mut().commands().trigger(CancelTask::current(w.character));
    assert!(run_until(&mut app, 10, |a| finished(a, id)));
    let stopped_at = *app.world().get::<Transform>(w.character).unwrap();
    let held = pose_now(&app);
    // Generated on the workers in wall time: with the other tests of this file running at once on
    // 2 cores it took more than 600 frames (0.6 s) here.
    assert!(run_until(&mut app, 6000, playing), "an idle follows the cancel");
    let idle_start = app.world().get::<IdleMotion>(w.character).unwrap();
    assert!(idle_start.is_playing());
    assert_eq!(*app.world().get::<Transform>(w.character).unwrap(), stopped_at);
    // (Whether its first frame continues the held pose is the model's to earn: tests/scomogen_quality.rs.)
    assert!(pose_now(&app).root_translation.is_finite() && held.root_translation.is_finite());
    assert_eq!(app.world().resource::<HosigWorkers>().jobs_in_flight(), 0, "nothing left running once it plays");
}

// ---- models as assets --------------------------------------------------------------------------

fn asset_app(root: PathBuf, motion: Option<&str>, sgap: Option<&str>) -> App {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin { file_path: root.to_string_lossy().into_owned(), ..Default::default() },
        TransformPlugin,
        HosigPlugins::default()
            .build()
            .set(HosigModelsPlugin {
                motion_model: motion.map(String::from),
                sgap_model: sgap.map(String::from),
                ..Default::default()
            })
            .set(HosigTasksPlugin {
                guidance: GuidanceConfig::off(),
                background_priority: BackgroundPriority::Normal,
                ..Default::default()
            }),
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 30.0)))
    .init_resource::<Log>()
    .add_systems(Last, collect);
    app.finish();
    app.cleanup();
    app
}

fn temp_assets(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hosig_plugin_assets_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("models")).unwrap();
    dir
}

/// A task on an app whose motion model cannot load fails with a model error; returns its message.
fn model_error_of_a_task(app: &mut App) -> String {
    let w = spawn(app);
    let id = issue(app, IssueTask::new(w.character, HosigTask::GoTo { target: Vec2::new(2.5, 2.0) }));
    assert!(run_until(app, 3000, |a| finished(a, id)), "the task ends");
    match failure(app, id) {
        Some(TaskFailure::ModelError(m)) => m,
        other => panic!("expected a model error, got {other:?}"),
    }
}

#[test]
fn a_missing_model_file_fails_tasks_with_its_name() {
    let dir = temp_assets("missing");
    let mut app = asset_app(dir.clone(), Some("models/absent.safetensors"), Some("models/sgap.safetensors"));
    let message = model_error_of_a_task(&mut app);
    assert!(message.contains("absent.safetensors"), "{message}");
    // The optional grasp model is simply not there: not loading, not an error that stops tasks.
    assert!(!app.world().resource::<HosigModels>().sgap.is_loading());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_mismatched_model_config_fails_tasks_naming_the_config() {
    let dir = temp_assets("mismatched");
    std::fs::write(dir.join("models/bad.safetensors"), b"not used").unwrap();
    std::fs::write(dir.join("models/bad.json"), r#"{"model":"sgap","format_version":1,"config":{}}"#).unwrap();
    let mut app = asset_app(dir.clone(), Some("models/bad.safetensors"), None);
    let message = model_error_of_a_task(&mut app);
    assert!(message.contains("bad.json") && message.contains("sgap"), "{message}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn without_an_asset_plugin_configured_models_fail_with_a_message() {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, TransformPlugin, HosigPlugins::default()))
        .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 30.0)))
        .init_resource::<Log>()
        .add_systems(Last, collect);
    app.finish();
    app.cleanup();
    let message = model_error_of_a_task(&mut app);
    assert!(message.contains("scomogen.safetensors") && message.contains("AssetPlugin"), "{message}");
}

/// Updates until both models have finished loading; the motion model must be ready, with its
/// control branch.
fn loaded_models(app: &mut App) -> &HosigModels {
    let loaded = run_until(app, 20_000, |a| {
        let m = a.world().resource::<HosigModels>();
        !m.motion.is_loading() && !m.sgap.is_loading()
    });
    assert!(loaded, "the models finish loading");
    let models = app.world().resource::<HosigModels>();
    let motion = models.motion.ready().unwrap_or_else(|| panic!("{:?}", models.motion.problem()));
    assert!(motion.takes_hints());
    models
}

#[test]
fn the_shipped_motion_model_loads_as_an_asset() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets");
    if !root.join("models/scomogen.safetensors").is_file() {
        eprintln!("skipped: no shipped model");
        return;
    }
    let mut app = asset_app(root, Some("models/scomogen.safetensors"), Some("models/sgap.safetensors"));
    let models = loaded_models(&mut app);
    // SGAP is optional: either trained and loaded, or absent with a message naming the file.
    if models.sgap.ready().is_none() {
        let problem = models.sgap.problem().unwrap();
        assert!(problem.contains("sgap"), "{problem}");
    }
}

/// The default plugin loads the weights compiled into the library: a game copies no files (its
/// asset folder here is empty).
#[cfg(feature = "embedded_models")]
#[test]
fn the_embedded_models_load_with_no_files() {
    let dir = temp_assets("embedded");
    let defaults = HosigModelsPlugin::default();
    assert_eq!(defaults.motion_model.as_deref(), Some(bevy_hosig::plugin::EMBEDDED_SCOMOGEN));
    let mut app = asset_app(dir.clone(), defaults.motion_model.as_deref(), defaults.sgap_model.as_deref());
    let models = loaded_models(&mut app);
    assert!(models.sgap.ready().is_some(), "{:?}", models.sgap.problem());
    std::fs::remove_dir_all(&dir).unwrap();
}
