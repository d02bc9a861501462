//! Headless Bevy tests of the task pipeline (MinimalPlugins, manual time, a tiny random-weight
//! model): tasks complete end to end, and every way a task can fail reports the right reason.

use std::time::Duration;

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_hosig::diffusion::sampler::GuidanceConfig;
use bevy_hosig::grasp::ObjectPose;
use bevy_hosig::plugin::*;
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
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        HosigPlugin {
            motion_model: None,
            sgap_model: None,
            sampling_budget_ms: 20.0,
            guidance: GuidanceConfig::off(),
            planner: TaskPlannerConfig::default(),
            ..Default::default()
        },
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 30.0)))
    .insert_resource(HosigModels::with_motion(tiny_random_model().unwrap()))
    .init_resource::<Log>()
    .add_systems(Last, collect);
    app.finish();
    app.cleanup();
    app
}

struct World3 {
    bottle: Entity,
    character: Entity,
}

fn spawn(app: &mut App) -> World3 {
    let w = app.world_mut();
    let mut scene = HosigScene::from_triangles(test_scene(false).unwrap());
    scene.map = test_map_config();
    w.spawn(scene);
    let bottle = w.spawn((HosigObject { kind: "bottle".into() }, Transform::from_translation(TEST_BOTTLE))).id();
    let character = w.spawn((HosigCharacter, Transform::from_xyz(0.0, 0.0, -1.5))).id();
    World3 { bottle, character }
}

/// Updates until `done` holds (false after `max` updates).
fn run_until(app: &mut App, max: usize, done: impl Fn(&App) -> bool) -> bool {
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
    app.world().get::<ActiveTask>(character).is_some_and(|a| a.time_s > 0.1)
}

#[test]
fn go_to_completes_at_the_planned_pelvis_anchor() {
    let mut app = app();
    let w = spawn(&mut app);
    let goal = Vec2::new(2.5, 2.0);
    let id = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo(goal)));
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

#[test]
fn unreachable_goals_and_targets_inside_furniture_fail_with_their_reasons() {
    let mut app = app();
    let w = spawn(&mut app);
    let a = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo(TEST_CLOSED)));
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
    let next = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo(Vec2::new(-2.0, -2.0))));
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
    let a = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo(Vec2::new(2.5, 2.0))));
    assert!(run_until(&mut app, 1000, |x| playing(x, w.character)));
    app.world_mut().commands().trigger(CancelTask { character: w.character });
    assert!(run_until(&mut app, 10, |x| finished(x, a)));
    assert_eq!(failure(&app, a), Some(TaskFailure::Cancelled));

    let target = ObjectPose::new(TEST_PLACE, 0.0);
    let b = issue(&mut app, IssueTask::new(w.character, HosigTask::Relocate { object: w.bottle, target }));
    assert!(run_until(&mut app, 1000, |x| playing(x, w.character)));
    let c = issue(&mut app, IssueTask::new(w.character, HosigTask::GoTo(Vec2::new(-2.0, -2.0))).replacing());
    assert!(run_until(&mut app, 2000, |x| finished(x, c)));
    assert_eq!(failure(&app, b), Some(TaskFailure::Cancelled));
    assert_eq!(failure(&app, c), None);
    // The replaced relocation put the object back where it was (it had not been put down).
    let t = app.world().get::<Transform>(w.bottle).unwrap();
    assert!(t.translation.distance(TEST_BOTTLE) < 1e-5, "{}", t.translation);
}
