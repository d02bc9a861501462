use bevy::math::{Quat, Vec2, Vec3};

use super::testing::*;
use super::*;
use crate::diffusion::autoregress::start_pose_facing;
use crate::diffusion::plan::{FingerHold, PelvisAnchor};
use crate::diffusion::sampler::GuidanceConfig;
use crate::motion::ActionLabel;
use crate::skeleton::{Hand, Pose, Skeleton};

fn planner() -> TaskPlanner {
    // Guidance off: the random model's motion is noise either way, and the tests stay fast.
    TaskPlanner::new(TaskPlannerConfig { guidance: GuidanceConfig::off(), ..Default::default() })
}

fn standing_at(p: Vec2, facing: Vec2) -> Pose {
    start_pose_facing(&[p, p + facing], &Skeleton::canonical())
}

fn xz(v: Vec3) -> Vec2 {
    Vec2::new(v.x, v.z)
}

#[test]
fn go_to_walks_the_route_and_ends_on_the_goal_anchor() {
    let nav = test_nav_scene(false).unwrap();
    let start = standing_at(Vec2::new(-2.5, -2.0), Vec2::X);
    let task = Task::GoTo { target: Vec2::new(2.5, 2.0) };
    let plan = planner().plan(&nav, &start, &task).unwrap();
    let n = plan.total_frames();
    // ~6.4 m at 1.1 m/s and a short stand.
    assert!(n > 150 && n < 400, "{n} frames");
    assert_eq!(plan.spans.first().unwrap().start, 0);
    assert_eq!(plan.spans.last().unwrap().end, n);
    assert!(plan.spans.iter().all(|s| s.phase == TaskPhase::Approaching));
    assert!(xz(plan.final_pelvis).distance(Vec2::new(2.5, 2.0)) < 0.15);
    let last = plan.motion.pelvis.last().unwrap();
    assert_eq!(last.frame, n - 1);
    assert!(plan.motion.pelvis.windows(2).all(|w| w[0].frame < w[1].frame));
    // The planned floor position walks the route at constant speed and stands at its end.
    let at = |f: usize| plan.planned_floor_at(f).unwrap();
    assert!(at(0).distance(Vec2::new(-2.5, -2.0)) < 0.15);
    assert!(at(n + 50).distance(Vec2::new(2.5, 2.0)) < 0.15);
    let leg = &plan.walks[0];
    let speed = at(leg.start + 30).distance(at(leg.start + 60));
    assert!((speed - 1.1).abs() < 0.1, "{speed} m in a second");
    for anchor in plan.motion.pelvis.iter().filter(|a| a.frame > leg.start && a.frame < leg.end) {
        assert!(at(anchor.frame).distance(xz(anchor.position)) < 0.1, "frame {}", anchor.frame);
    }

    let mut runner = TaskRunner::new(task, start);
    runner.plan(&planner(), &nav, tiny_random_model().unwrap()).unwrap();
    assert_eq!(runner.frames_ready(), 0);
    let mut ready = Vec::new();
    while !runner.step().unwrap() {
        ready.push(runner.frames_ready());
    }
    assert!(ready.windows(2).all(|w| w[0] <= w[1]), "frames only become ready");
    assert!(ready.iter().any(|r| *r > 0 && *r < n), "frames are playable before the end");
    assert_eq!(runner.frames_ready(), n);
    // The root correction puts the (random) motion onto the planned anchors.
    let end = runner.frames().last().unwrap().root_translation;
    assert!(xz(end).distance(xz(plan.final_pelvis)) < 0.02, "{end} vs {}", plan.final_pelvis);
    assert_eq!(runner.phase_at(n), TaskPhase::Done);
}

#[test]
fn a_character_facing_away_turns_on_the_spot_before_it_walks() {
    let nav = test_nav_scene(false).unwrap();
    let (from, goal) = (Vec2::new(-2.5, -2.0), Vec2::new(2.5, 2.0));
    let task = Task::GoTo { target: goal };
    // Facing away from the goal (-X; the route leaves towards +X+Z): a turn on the spot first.
    let plan = planner().plan(&nav, &standing_at(from, Vec2::NEG_X), &task).unwrap();
    // The turn and the walk share the `Approaching` phase; the walk leg starts where the turn ends.
    let turn_end = plan.walks[0].start;
    assert!((MIN_TURN_FRAMES..=36).contains(&turn_end), "a {turn_end} frame turn");
    assert!(plan.motion.labels[..turn_end].iter().all(|l| *l == crate::motion::ActionLabel::Turn));
    assert_eq!(plan.motion.labels[turn_end], crate::motion::ActionLabel::Walk);
    let headings = &plan.motion.headings;
    assert!(headings.len() >= 3 && headings.windows(2).all(|w| w[0].frame < w[1].frame));
    let route = plan.walks[0].points.iter().find(|p| p.distance(from) > 0.4).unwrap();
    let dir = (*route - from).x.atan2((*route - from).y);
    let last = headings.last().unwrap();
    assert_eq!(last.frame, turn_end - 1);
    assert!(crate::skeleton::rotation::wrap_angle(last.heading - dir).abs() < 1e-3);
    // The turn eases out of the start heading (-90 degrees) and goes the short way (under 180).
    let start_heading = -std::f32::consts::FRAC_PI_2;
    let turned = last.heading - start_heading;
    assert!(turned.abs() > 100f32.to_radians() && turned.abs() < 180f32.to_radians(), "{turned}");
    assert!((headings[0].heading - start_heading).abs() < turned.abs() * 0.2);
    // The pelvis stays where it stands while it turns.
    for a in plan.motion.pelvis.iter().filter(|a| a.frame < turn_end) {
        assert!(xz(a.position).distance(from) < 0.05, "frame {}", a.frame);
    }
    // Facing roughly along the route: no turn, the walk starts at once.
    let plan = planner().plan(&nav, &standing_at(from, Vec2::new(1.0, 0.3)), &task).unwrap();
    assert_eq!(plan.walks[0].start, 0);
    assert!(plan.motion.headings.is_empty());
}

#[test]
fn relocate_carries_the_object_from_its_place_to_the_target() {
    let nav = test_nav_scene(true).unwrap();
    let start = standing_at(Vec2::new(0.0, -1.5), Vec2::Y);
    let target = crate::grasp::ObjectPose::new(TEST_PLACE, 0.5);
    let task = Task::Relocate { object: ObjectRef::Name("bottle".into()), target };
    let mut runner = TaskRunner::new(task, start);
    runner.plan(&planner(), &nav, tiny_random_model().unwrap()).unwrap();
    let plan = runner.plan_ref().unwrap().clone();
    let phases: Vec<TaskPhase> = plan.spans.iter().map(|s| s.phase).collect();
    assert_eq!(phases, [TaskPhase::Approaching, TaskPhase::Grasping, TaskPhase::Carrying, TaskPhase::Placing]);
    let rule = plan.object.clone().unwrap();
    assert!(rule.grasp_frame < rule.release_frame);
    assert!((rule.start.position - TEST_BOTTLE).length() < 1e-5);
    assert_eq!(plan.motion.hands.len(), 3);
    assert_eq!(plan.motion.finger_holds.len(), 1);
    assert_eq!(plan.route.as_ref().unwrap().waypoints.iter().filter(|w| w.key_point.is_some()).count(), 3);
    // The pick-up stance is beside the first table, the place stance beside the second.
    let (pick, place) = (plan.pick.as_ref().unwrap(), plan.place.as_ref().unwrap());
    assert!(pick.anchors.pelvis[0] > 0.3 && place.anchors.pelvis[0] < -0.3, "{:?} {:?}", pick.anchors, place.anchors);
    assert_eq!(pick.hand, place.hand);
    assert!(plan.motion.scene_points.len() < nav.points().len(), "the object's own points are left out");

    let sampling = std::time::Instant::now();
    runner.run_to_end().unwrap();
    eprintln!(
        "relocate: {} frames, planning {:.0} ms (two grasps + route), sampling {:.0} ms (tiny model)",
        plan.total_frames(),
        plan.planning_ms,
        sampling.elapsed().as_secs_f64() * 1e3
    );
    let objects = runner.object_poses();
    assert_eq!(objects.len(), plan.total_frames());
    for f in 0..rule.grasp_frame {
        assert!((objects[f].0 - TEST_BOTTLE).length() < 1e-6, "resting before the grasp");
    }
    let (end, rot) = *objects.last().unwrap();
    assert!((end - TEST_PLACE).length() < 1e-4);
    assert!(rot.angle_between(Quat::from_rotation_y(0.5)) < 1e-3);
    // Attached between the blends: the object follows the (random) wrist, so it left its place.
    let mid = (rule.grasp_frame + rule.release_frame) / 2;
    assert!((objects[mid].0 - TEST_BOTTLE).length() > 1e-3);
    let track = runner.object_track().unwrap();
    assert_eq!(track.kind, "bottle");
    assert_eq!(track.positions.len(), runner.frames_ready());
    assert_eq!(runner.resting_object_pose(runner.frames_ready()).unwrap().1, target);
}

#[test]
fn failures_are_typed() {
    let nav = test_nav_scene(true).unwrap();
    let start = standing_at(Vec2::new(0.0, -1.5), Vec2::Y);
    let p = planner();
    let closed = p.plan(&nav, &start, &Task::GoTo { target: TEST_CLOSED });
    assert!(matches!(closed, Err(TaskFailure::Unreachable(_))), "{closed:?}");
    let inside = Task::Relocate {
        object: ObjectRef::Name("bottle".into()),
        target: crate::grasp::ObjectPose::new(TEST_TABLE_CENTRE, 0.0),
    };
    assert!(matches!(p.plan(&nav, &start, &inside), Err(TaskFailure::TargetInsideFurniture(_))));
    let missing = Task::Relocate {
        object: ObjectRef::Name("cup".into()),
        target: crate::grasp::ObjectPose::new(TEST_PLACE, 0.0),
    };
    assert!(matches!(p.plan(&nav, &start, &missing), Err(TaskFailure::ObjectMissing(_))));
    let nan = Task::GoTo { target: Vec2::new(f32::NAN, 0.0) };
    assert!(matches!(p.plan(&nav, &start, &nan), Err(TaskFailure::NonFinite(_))));
    let chair = Task::SitOn { chair: ChairRef::Id("chair_9".into()) };
    assert!(matches!(p.plan(&nav, &start, &chair), Err(TaskFailure::ChairMissing(_))));
    for speed in [0.0, -1.0, f32::NAN, 9.0] {
        let mut slow = planner();
        slow.config.walk_speed = speed;
        let r = slow.plan(&nav, &start, &Task::GoTo { target: Vec2::new(2.5, 2.0) });
        assert!(matches!(r, Err(TaskFailure::InvalidSettings(_))), "speed {speed}: {r:?}");
    }
    // A failed plan leaves the runner failed, not half-started.
    let mut runner = TaskRunner::new(Task::GoTo { target: TEST_CLOSED }, start);
    assert!(runner.plan(&p, &nav, tiny_random_model().unwrap()).is_err());
    assert!(matches!(runner.state(), RunnerState::Failed(TaskFailure::Unreachable(_))));
    assert!(matches!(runner.step(), Err(TaskFailure::Unreachable(_))));
    assert_eq!(runner.phase_at(0), TaskPhase::Failed);
}

/// The bottle's relocation planned from (0, -1.5), and half way through its carry: the frame, where
/// the plan has the character there, and an object pose in the hand.
struct MidCarry {
    nav: crate::nav::NavScene,
    start: Pose,
    plan: TaskPlan,
    rule: ObjectTrackRule,
    frame: usize,
    here: Vec2,
    now: crate::grasp::ObjectPose,
}

fn mid_carry(p: &TaskPlanner) -> MidCarry {
    let nav = test_nav_scene(true).unwrap();
    let start = standing_at(Vec2::new(0.0, -1.5), Vec2::Y);
    let target = crate::grasp::ObjectPose::new(TEST_PLACE, 0.5);
    let task = Task::Relocate { object: ObjectRef::Name("bottle".into()), target };
    let plan = p.plan(&nav, &start, &task).unwrap();
    let rule = plan.object.clone().unwrap();
    let frame = (rule.grasp_frame + rule.release_frame) / 2;
    let here = plan.planned_floor_at(frame).unwrap();
    let now = crate::grasp::ObjectPose::new(Vec3::new(here.x, 1.0, here.y), 0.0);
    MidCarry { nav, start, plan, rule, frame, here, now }
}

#[test]
fn an_object_in_the_hand_is_put_back_where_it_was_taken_from() {
    let p = planner();
    let MidCarry { nav, start, plan, rule, frame, here, now } = mid_carry(&p);
    let pick = plan.pick.clone().unwrap();
    let back = p.put_back(&nav, &standing_at(here, Vec2::Y), &plan, frame, None, now, rule.start).unwrap();
    let back_rule = back.object.clone().unwrap();
    assert_eq!(back_rule.target, rule.start, "it goes back where it stood");
    assert_eq!(back_rule.grasp_frame, 0, "it is in the hand from the first frame");
    assert_eq!(back_rule.start, now);
    let release = back.motion.hands.iter().find(|h| h.frame == back_rule.release_frame).unwrap();
    assert!(release.wrist_position.distance(Vec3::from_array(pick.anchors.wrist)) < 1e-5, "the pick-up grasp, undone");
    let stance = Vec2::new(pick.anchors.pelvis[0], pick.anchors.pelvis[2]);
    assert!(xz(back.final_pelvis).distance(stance) < 0.05);
    let phases: Vec<TaskPhase> = back.spans.iter().map(|s| s.phase).collect();
    assert_eq!(phases, [TaskPhase::Carrying, TaskPhase::Placing]);
    // Before the grasp or after the release there is nothing to put back.
    for frame in [rule.grasp_frame - 1, rule.release_frame] {
        let r = p.put_back(&nav, &start, &plan, frame, None, now, rule.start);
        assert!(matches!(r, Err(TaskFailure::NothingInHand(_))), "frame {frame}: {r:?}");
    }
}

#[test]
fn a_held_object_is_carried_on_a_walk_put_down_by_its_relocation_and_blocks_the_rest() {
    let p = planner();
    let MidCarry { nav, plan, rule, frame, here, now, .. } = mid_carry(&p);
    // Cancelled half way through the carry: what the hand holds there.
    assert!(HeldGrip::from_plan(&plan, rule.grasp_frame - 1, rule.start).is_none(), "not yet taken");
    assert!(HeldGrip::from_plan(&plan, rule.release_frame, rule.start).is_none(), "already put down");
    let held = HeldGrip::from_plan(&plan, frame, rule.start).unwrap();
    let body = standing_at(here, Vec2::Y);
    // A walk carries it: in the hand, fingers closed, from the first frame to the last.
    let walk = p.plan_holding(&nav, &body, &Task::GoTo { target: Vec2::new(-1.0, -1.0) }, &held, now).unwrap();
    let n = walk.total_frames();
    assert!(walk.object_in_hand(0).is_some() && walk.object_in_hand(n - 1).is_some());
    assert!(walk.motion.labels.contains(&ActionLabel::Carry));
    assert_eq!(walk.motion.finger_holds[0].release_frame, n);
    assert_eq!(walk.object.as_ref().unwrap().hand, rule.hand);
    assert!(HeldGrip::from_plan(&walk, n - 1, rule.start).is_some(), "still held when the walk ends");
    // Its relocation carries it on and puts it down on the target, with the hand that holds it.
    let other = crate::grasp::ObjectPose::new(TEST_PLACE, 0.0);
    let put = Task::Relocate { object: ObjectRef::Name("bottle".into()), target: other };
    let down = p.plan_holding(&nav, &body, &put, &held, now).unwrap();
    let r = down.object.clone().unwrap();
    assert_eq!((r.grasp_frame, r.blend_frames, r.target, r.start), (0, 0, other, now));
    assert!(r.release_frame < down.total_frames());
    assert_eq!(down.place.as_ref().unwrap().hand, rule.hand);
    let phases: Vec<TaskPhase> = down.spans.iter().map(|s| s.phase).collect();
    assert_eq!(phases, [TaskPhase::Carrying, TaskPhase::Placing]);
    // A target inside the table is refused as for any relocation.
    let inside = Task::Relocate {
        object: ObjectRef::Name("bottle".into()),
        target: crate::grasp::ObjectPose::new(TEST_TABLE_CENTRE, 0.0),
    };
    assert!(matches!(p.plan_holding(&nav, &body, &inside, &held, now), Err(TaskFailure::TargetInsideFurniture(_))));
    // Anything that needs the hand is refused, typed.
    let seat = ChairRef::Seat { position: Vec3::new(0.0, 0.45, 1.5), facing_deg: 180.0 };
    for task in [Task::SitOn { chair: seat }, Task::StandUp] {
        let r = p.plan_holding(&nav, &body, &task, &held, now);
        assert!(matches!(r, Err(TaskFailure::HandsFull(_))), "{task:?}: {r:?}");
    }
    let nan = crate::grasp::ObjectPose::new(Vec3::NAN, 0.0);
    assert!(matches!(p.plan_holding(&nav, &body, &put, &held, nan), Err(TaskFailure::NonFinite(_))));
}

#[test]
fn a_cancelled_relocation_leaves_the_object_where_it_was() {
    let nav = test_nav_scene(true).unwrap();
    let start = standing_at(Vec2::new(0.0, -1.5), Vec2::Y);
    let target = crate::grasp::ObjectPose::new(TEST_PLACE, 0.0);
    let mut runner = TaskRunner::new(Task::Relocate { object: ObjectRef::Name("bottle".into()), target }, start);
    runner.plan(&planner(), &nav, tiny_random_model().unwrap()).unwrap();
    for _ in 0..6 {
        runner.step().unwrap();
    }
    runner.cancel();
    assert!(matches!(runner.step(), Err(TaskFailure::Cancelled)));
    let (id, rest) = runner.resting_object_pose(runner.frames_ready()).unwrap();
    assert_eq!(nav.scene().object(id).unwrap().label, "bottle");
    assert!((rest.position - TEST_BOTTLE).length() < 1e-6);
}

#[test]
fn sitting_and_standing_up_are_planned_around_the_seat() {
    let nav = test_nav_scene(false).unwrap();
    let start = standing_at(Vec2::new(0.0, -2.0), Vec2::Y);
    let seat = Vec3::new(0.0, 0.45, 1.5);
    let plan =
        planner().plan(&nav, &start, &Task::SitOn { chair: ChairRef::Seat { position: seat, facing_deg: 180.0 } });
    let plan = plan.unwrap();
    let phases: Vec<TaskPhase> = plan.spans.iter().map(|s| s.phase).collect();
    assert_eq!(phases, [TaskPhase::Approaching, TaskPhase::Sitting]);
    // Walks to the front of the seat (facing -Z: the front is at smaller z), then sits.
    let route = plan.route.as_ref().unwrap().floor_points();
    assert!(route.last().unwrap().distance(Vec2::new(0.0, 0.95)) < 0.15, "{:?}", route.last());
    assert!((plan.final_pelvis.y - 0.55).abs() < 1e-4);
    assert!(plan.motion.labels.contains(&crate::motion::ActionLabel::SitDown));

    let mut seated = standing_at(Vec2::new(0.0, 1.45), -Vec2::Y);
    seated.root_translation.y = 0.55;
    let up = planner().plan(&nav, &seated, &Task::StandUp).unwrap();
    assert!(up.spans.iter().all(|s| s.phase == TaskPhase::StandingUp));
    assert!(xz(up.final_pelvis).distance(Vec2::new(0.0, 1.1)) < 1e-3, "steps forward: {}", up.final_pelvis);
}

#[test]
fn root_correction_interpolates_residuals_and_waits_for_the_next_anchor() {
    let anchors = [
        PelvisAnchor { frame: 10, position: Vec3::new(1.0, 0.9, 0.0) },
        PelvisAnchor { frame: 20, position: Vec3::new(2.0, 0.9, 1.0) },
    ];
    let mut c = RootCorrection::new(&anchors, true);
    let pelvis = vec![Vec2::ZERO; 15];
    c.observe(&pelvis);
    assert_eq!(c.finalizable(15, false), 11, "frames after anchor 10 wait for anchor 20");
    assert_eq!(c.finalizable(15, true), 15);
    assert!((c.offset(5) - Vec2::new(0.5, 0.0)).length() < 1e-6);
    assert!((c.offset(10) - Vec2::new(1.0, 0.0)).length() < 1e-6);
    c.observe(&[Vec2::ZERO; 25]);
    assert_eq!(c.finalizable(25, false), 25);
    assert!((c.offset(15) - Vec2::new(1.5, 0.5)).length() < 1e-6);
    assert!((c.offset(24) - Vec2::new(2.0, 1.0)).length() < 1e-6, "held after the last anchor");
    let off = RootCorrection::new(&anchors, false);
    assert_eq!(off.offset(10), Vec2::ZERO);
    assert_eq!(off.finalizable(3, false), 3);
}

#[test]
fn the_object_track_blends_into_and_out_of_the_hand() {
    let rule = ObjectTrackRule {
        id: crate::scene::ObjectId(0),
        kind: "bottle".into(),
        size: Vec3::splat(0.1),
        start: crate::grasp::ObjectPose::new(Vec3::ZERO, 0.0),
        target: crate::grasp::ObjectPose::new(Vec3::new(2.0, 0.0, 0.0), 1.0),
        hand: Hand::Right,
        grasp_frame: 10,
        release_frame: 40,
        blend_frames: 4,
        offset_position: Vec3::new(0.0, -0.1, 0.0),
        offset_rotation: Quat::IDENTITY,
    };
    let wrist = (Vec3::new(1.0, 1.0, 0.0), Quat::IDENTITY);
    assert_eq!(rule.at(9, wrist).0, Vec3::ZERO);
    assert!((rule.at(25, wrist).0 - Vec3::new(1.0, 0.9, 0.0)).length() < 1e-6, "attached");
    let first = rule.at(10, wrist).0;
    assert!(first.length() > 0.0 && first.length() < 0.5, "blends in: {first}");
    let before = rule.at(39, wrist).0;
    assert!(before.distance(Vec3::new(2.0, 0.0, 0.0)) < 0.5, "blends out: {before}");
    assert_eq!(rule.at(40, wrist).0, Vec3::new(2.0, 0.0, 0.0));
    assert_eq!(rule.resting_after(39).position, Vec3::ZERO);
    assert_eq!(rule.resting_after(40).position.x, 2.0);
    let hold = FingerHold { hand: Hand::Right, grasp_frame: 10, release_frame: 20, fingers: [Quat::IDENTITY; 15] };
    assert_eq!(finger_hold_weight(&hold, 2), 0.0);
    assert_eq!(finger_hold_weight(&hold, 15), 1.0);
    let w = finger_hold_weight(&hold, 7);
    assert!(w > 0.0 && w < 1.0);
}
