//! Characters walk around each other and around obstacles (headless, the tiny random model). A
//! test binary of its own: the walks are paced like a game's frames, and the sampler must keep
//! ahead of playback as it does at 30 fps, which other tests running beside it would prevent.

use std::time::Duration;

use bevy::prelude::*;
use bevy_hosig::plugin::testing::{headless_app, spawn_test_level};
use bevy_hosig::plugin::*;
use bevy_hosig::task::TaskFailure;

/// Each task's result.
#[derive(Resource, Default)]
struct Results(Vec<(TaskId, Result<(), TaskFailure>)>);

fn collect(mut r: ResMut<Results>, mut done: MessageReader<TaskCompleted>, mut failed: MessageReader<TaskFailed>) {
    r.0.extend(done.read().map(|m| (m.task, Ok(()))));
    r.0.extend(failed.read().map(|m| (m.task, Err(m.reason.clone()))));
}

/// Held by each test for its whole run: the walks are paced by wall time, so the file's tests run
/// one at a time (run side by side, the head-on walkers started frames apart and passed each other
/// 0.37 m apart without avoidance, where alone they meet within 0.15 m).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn app(avoidance: Avoidance) -> App {
    let mut app = headless_app(20.0, 1.0 / 30.0);
    app.world_mut().resource_mut::<TaskSettings>().avoidance = avoidance;
    app.init_resource::<Results>().add_systems(Last, collect);
    app
}

fn issue(app: &mut App, character: Entity, to: Vec2) -> TaskId {
    let event = IssueTask::new(character, HosigTask::GoTo { target: to });
    let id = event.id;
    app.world_mut().commands().trigger(event);
    app.world_mut().flush();
    id
}

/// Updates, a frame's worth of wall time apart, until every task in `ids` has a result; returns
/// the closest the pelvis of `walker` came to each of `others`, and the results.
fn walk(app: &mut App, ids: &[TaskId], walker: Entity, others: &[Entity]) -> (Vec<f32>, Vec<Result<(), TaskFailure>>) {
    let mut closest = vec![f32::INFINITY; others.len()];
    for _ in 0..2000 {
        app.update();
        let p = |e: Entity| app.world().get::<Transform>(e).unwrap().translation.xz();
        for (c, o) in closest.iter_mut().zip(others) {
            *c = c.min(p(walker).distance(p(*o)));
        }
        let results = &app.world().resource::<Results>().0;
        if ids.iter().all(|id| results.iter().any(|(r, _)| r == id)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(30));
    }
    let results = &app.world().resource::<Results>().0;
    let outcomes = ids.iter().map(|id| results.iter().find(|(r, _)| r == id).expect("a result").1.clone()).collect();
    (closest, outcomes)
}

/// Two characters walk head-on through the gap between the tables; returns the closest their
/// pelvises came and the avoidance re-plans.
fn head_on(avoidance: Avoidance) -> (f32, u64) {
    let mut app = app(avoidance);
    let w = spawn_test_level(app.world_mut());
    app.world_mut().entity_mut(w.character).insert(Transform::from_xyz(0.0, 0.0, -3.0));
    let other = app.world_mut().spawn((HosigCharacter, Transform::from_xyz(0.0, 0.0, 3.0))).id();
    let a = issue(&mut app, w.character, Vec2::new(0.0, 3.0));
    let b = issue(&mut app, other, Vec2::new(0.0, -3.0));
    let (closest, outcomes) = walk(&mut app, &[a, b], w.character, &[other]);
    assert!(outcomes.iter().all(Result::is_ok), "{outcomes:?}");
    println!("head-on, avoidance {avoidance:?}: pelvises {:.3} m apart at the closest", closest[0]);
    (closest[0], app.world().resource::<HosigStats>().avoidance_replans)
}

#[test]
fn characters_walking_head_on_go_around_each_other() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (apart, replans) = head_on(Avoidance::Replan);
    assert!(replans >= 1 && apart > 0.35, "with avoidance: {apart:.3} m apart at the closest, {replans} re-plans");
    // The same walks without it run into each other: the measure sees the difference.
    let (through, _) = head_on(Avoidance::Off);
    assert!(through < 0.35, "without avoidance: {through:.3} m");
}

#[test]
fn a_standing_character_and_an_obstacle_are_planned_around() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app(Avoidance::PlanAround);
    let w = spawn_test_level(app.world_mut());
    app.world_mut().entity_mut(w.character).insert(Transform::from_xyz(0.0, 0.0, -3.0));
    let idle = app.world_mut().spawn((HosigCharacter, Transform::from_xyz(0.0, 0.0, 0.0))).id();
    let player = app.world_mut().spawn((HosigObstacle { radius: 0.4 }, Transform::from_xyz(0.0, 0.0, 1.6))).id();
    let id = issue(&mut app, w.character, Vec2::new(0.0, 3.0));
    let (closest, outcomes) = walk(&mut app, &[id], w.character, &[idle, player]);
    assert!(outcomes[0].is_ok(), "{outcomes:?}");
    assert!(closest[0] > 0.35 && closest[1] > 0.35, "closest: {closest:?}");
}
