//! The shipped SCoMoGen weights must earn their motion: on the network's own frames (no clean-up)
//! they beat the same model with random weights (`ScoMoGen::load_random`, `--model random`) by a
//! wide margin. The comparison is checked to fail when the model under test is the random one.

use std::path::Path;
use std::sync::Arc;

use bevy::math::Vec2;
use bevy_hosig::diffusion::autoregress::{WalkOptions, walk_along};
use bevy_hosig::diffusion::evaluate::GaitReport;
use bevy_hosig::diffusion::sampler::{GuidanceConfig, ScoMoGen};
use bevy_hosig::eval::motion_quality::{MotionQuality, add_walk, finish_blocks};
use bevy_hosig::eval::realism::RealismReference;
use bevy_hosig::motion::ActionLabel;

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/scomogen.safetensors");

fn network_block(model: ScoMoGen, reference: Option<&RealismReference>) -> MotionQuality {
    let model = Arc::new(model);
    let mut blocks = Default::default();
    for (seed, route) in
        [(7u64, vec![(0.0, 0.0), (1.5, 0.5), (3.0, 2.0), (3.5, 4.0)]), (3, vec![(0.0, 0.0), (3.0, 0.0), (4.0, 2.0)])]
    {
        let points: Vec<Vec2> = route.into_iter().map(|(x, z)| Vec2::new(x, z)).collect();
        let opts = WalkOptions {
            speed: 1.1,
            label: ActionLabel::Walk,
            seed,
            scene_points: Vec::new(),
            guidance: GuidanceConfig::default(),
        };
        add_walk(&mut blocks, &walk_along(model.clone(), &points, &opts).unwrap());
    }
    finish_blocks(blocks, reference).network
}

/// The measures on which the trained network must be at least 3 times better than random weights.
fn beats(candidate: &MotionQuality, random: &MotionQuality) -> Result<(), String> {
    let mut failures = Vec::new();
    let mut check = |name: &str, c: f64, r: f64| {
        if c * 3.0 > r {
            failures.push(format!("{name}: {c} vs random {r}"));
        }
    };
    check("head_accel_p95_ms2", candidate.head_accel_p95_ms2, random.head_accel_p95_ms2);
    check("wrist_accel_p95_ms2", candidate.wrist_accel_p95_ms2, random.wrist_accel_p95_ms2);
    check("joint_limit_frames", candidate.joint_limit_frames as f64, random.joint_limit_frames as f64);
    if let (Some(c), Some(r)) = (candidate.realism_fd, random.realism_fd) {
        check("realism_fd", c, r);
    }
    if failures.is_empty() { Ok(()) } else { Err(failures.join("; ")) }
}

#[test]
fn the_shipped_network_beats_random_weights_on_its_own_frames() {
    let reference = match RealismReference::load_cmu() {
        Ok(r) => Some(r),
        Err(e) => {
            eprintln!("realism distance not compared: {e}");
            None
        }
    };
    let trained = network_block(ScoMoGen::load(Path::new(MODEL)).unwrap(), reference.as_ref());
    let random = network_block(ScoMoGen::load_random(Path::new(MODEL), 16).unwrap(), reference.as_ref());
    let other_random = network_block(ScoMoGen::load_random(Path::new(MODEL), 17).unwrap(), reference.as_ref());
    eprintln!("trained: {trained:?}\nrandom: {random:?}");
    beats(&trained, &random).unwrap();
    // The same comparison fails for random weights: this test can fail.
    assert!(beats(&other_random, &random).is_err(), "random weights passed: {other_random:?}");
}

/// Mean horizontal speed (m/s) of joint `j` over frames `range` of a clip.
fn mean_speed(clip: &bevy_hosig::motion::MotionClip, j: usize, range: std::ops::Range<usize>) -> f32 {
    let sk = bevy_hosig::skeleton::Skeleton::canonical();
    let at = |f: usize| {
        let p = sk.forward_kinematics(&clip.pose(f)).positions[j];
        Vec2::new(p.x, p.z)
    };
    let n = range.len().saturating_sub(1).max(1);
    range.clone().zip(range.skip(1)).map(|(a, b)| at(a).distance(at(b))).sum::<f32>() / n as f32 * clip.fps
}

/// How an idle generated from mid-stride goes, for the network's frames and the played loop:
/// (pelvis speed, foot speed) over its last two seconds (m/s), the pelvis' distance from where the
/// idle started and its first frame's pelvis step (m), and the largest turn away from the heading
/// it started with (degrees).
fn idle_after_a_walk(model: ScoMoGen) -> [(f32, f32, f32, f32, f32); 2] {
    use bevy_hosig::diffusion::idle::{IdleGenerator, idle_plan};
    use bevy_hosig::skeleton::{LEFT_FOOT, PELVIS, RIGHT_FOOT};
    let model = Arc::new(model);
    let points = [Vec2::ZERO, Vec2::new(0.0, 6.0)];
    let opts = WalkOptions {
        speed: 1.1,
        label: ActionLabel::Walk,
        seed: 5,
        scene_points: Vec::new(),
        guidance: GuidanceConfig::default(),
    };
    let walk = walk_along(Arc::clone(&model), &points, &opts).unwrap().network;
    let f = 70; // mid-stride, about 2.3 m along
    let (here, before) = (walk.pose(f), walk.pose(f - 1));
    let d = (here.root_translation - before.root_translation) * walk.fps;
    let plan = idle_plan(&here, Vec2::new(d.x, d.z), 11, GuidanceConfig::default());
    let mut g = IdleGenerator::new(model, plan).unwrap();
    while !g.step().unwrap() {}
    let played = g.finish().unwrap().clip;
    [g.network_clip(), (*played).clone()].map(|idle| {
        let n = idle.frame_count();
        let tail = n - 60..n;
        let pelvis = mean_speed(&idle, PELVIS, tail.clone());
        let feet = 0.5 * (mean_speed(&idle, LEFT_FOOT, tail.clone()) + mean_speed(&idle, RIGHT_FOOT, tail));
        let end = idle.pose(n - 1).root_translation;
        let travel = Vec2::new(end.x - here.root_translation.x, end.z - here.root_translation.z).length();
        let jump = idle.pose(0).root_translation.distance(here.root_translation);
        let heading =
            |p: &bevy_hosig::skeleton::Pose| bevy_hosig::skeleton::rotation::heading_of(p.local_rotations[PELVIS]);
        let turn = (0..n)
            .map(|f| bevy_hosig::skeleton::rotation::wrap_angle(heading(&idle.pose(f)) - heading(&here)).abs())
            .fold(0.0f32, f32::max)
            .to_degrees();
        (pelvis, feet, travel, jump, turn)
    })
}

#[test]
fn an_idle_from_mid_stride_stops_and_stands() {
    let [network, played] = idle_after_a_walk(ScoMoGen::load(Path::new(MODEL)).unwrap());
    for (name, (pelvis, feet, travel, jump, turn)) in [("network", network), ("played", played)] {
        eprintln!(
            "{name}: pelvis {pelvis} m/s, feet {feet} m/s at the end; travelled {travel} m; first step {jump} m; \
             turned up to {turn} deg"
        );
    }
    let (pelvis, _, travel, _, turn) = network;
    // The heading anchors hold where it faced (it drifted 45 degrees over the idle before them).
    assert!(turn < 15.0, "the idle keeps facing where it walked: it turned {turn} deg");
    assert!(pelvis < 0.15, "the network stands still at the end: pelvis {pelvis} m/s");
    assert!(travel > 0.1 && travel < 1.0, "it stops a short way ahead, not at once and not far: {travel} m");
    let (pelvis, feet, _, jump, _) = played;
    assert!(pelvis < 0.15 && feet < 0.15, "the played idle stands still: pelvis {pelvis}, feet {feet} m/s");
    // A walk at 1.1 m/s moves the pelvis 3.7 cm per frame.
    assert!(jump < 0.07, "the first frame continues the walk: {jump} m");
}

/// Real CMU walking windows (both conversions, mirrored copies included), each sampled from its
/// real prefix with its own pelvis hints, beside what the capture did next; `None` without the data.
fn real_gait(model: ScoMoGen) -> Option<GaitReport> {
    use bevy_hosig::corpus::real::{default_cmu_root, load_real_clips};
    use bevy_hosig::corpus::windows::{WindowSpec, save_corpus};
    let clips = match load_real_clips(&default_cmu_root()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("skipped, no CMU capture: {e}");
            return None;
        }
    };
    let spec = WindowSpec { prefix: model.config.prefix, frames: model.config.frames, ..WindowSpec::default() };
    let dir = std::env::temp_dir().join(format!("bevy_hosig_real_gait_{}", std::process::id()));
    save_corpus(&dir, &clips, &spec, 1, &bevy_hosig::skeleton::Skeleton::canonical()).unwrap();
    // Every window is held out (the trainer's split is of its own corpus); every 4th is sampled.
    let report = bevy_hosig::diffusion::evaluate::evaluate_walk_windows(Arc::new(model), &dir, 60, 4, 1);
    std::fs::remove_dir_all(&dir).ok();
    Some(report.unwrap())
}

/// The gait weights: 40-frame segments that start from the prefix, hints through the paper's ControlNet.
const GAIT_MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/scomogen_gait.safetensors");
/// The path weights: the gait recipe with the hints in the main branch and a dense pelvis path.
const PATH_MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/scomogen_path.safetensors");

/// Steps like the capture did after the same prefixes, as shares of it: a shuffle has almost no
/// stride, random legs too much, and neither puts a foot down.
fn steps(r: &GaitReport) -> Result<(), String> {
    let planted = r.network.planted_while_walking_ratio.unwrap_or(0.0)
        / r.ground_truth.planted_while_walking_ratio.unwrap_or(1.0);
    let stride = r.network_stride_m / r.ground_truth_stride_m;
    if r.windows >= 20 && stride > 0.5 && stride < 1.5 && planted > 0.2 {
        Ok(())
    } else {
        Err(format!("{} windows, stride {stride:.2} and planted frames {planted:.2} of the capture's", r.windows))
    }
}

/// Follows its pelvis hints with the guidance off: a fifth nearer them than with no hint at all,
/// within a fifth of the distance the capture covered, and covering that distance within a quarter.
fn follows_hints(r: &GaitReport) -> Result<(), String> {
    let hinted = r.unguided.waypoint_error_m.unwrap_or(f64::INFINITY);
    let unhinted = r.unhinted.waypoint_error_m.unwrap_or(0.0);
    let travel = r.unguided_travel_m / r.ground_truth_travel_m;
    if hinted < 0.8 * unhinted && hinted < 0.2 * r.ground_truth_travel_m as f64 && (0.75..1.25).contains(&travel) {
        Ok(())
    } else {
        Err(format!(
            "waypoint error {hinted:.3} m with hints, {unhinted:.3} m without; travel {travel:.2} of the capture's"
        ))
    }
}

#[test]
fn from_a_real_walking_prefix_the_40_frame_weights_step_the_path_weights_follow_their_hints_and_random_ones_do_neither()
{
    let Some(path) = real_gait(ScoMoGen::load(Path::new(PATH_MODEL)).unwrap()) else { return };
    let gait = real_gait(ScoMoGen::load(Path::new(GAIT_MODEL)).unwrap()).unwrap();
    let shipped = real_gait(ScoMoGen::load(Path::new(MODEL)).unwrap()).unwrap();
    let random = real_gait(ScoMoGen::load_random(Path::new(PATH_MODEL), 16).unwrap()).unwrap();
    for (name, r) in [("path", &path), ("gait", &gait), ("shipped", &shipped), ("random", &random)] {
        eprintln!(
            "{name}: {} windows; stride {:.3} m (capture {:.3}); first step {:.3} m (capture {:.3}); planted while walking {:?} (capture {:?}); skating {:.3}; unguided waypoint error {:?} m (no hints {:?}), travel {:.3} m (capture {:.3}); {:?}; {:?}",
            r.windows,
            r.network_stride_m,
            r.ground_truth_stride_m,
            r.network_first_step_m,
            r.ground_truth_first_step_m,
            r.network.planted_while_walking_ratio,
            r.ground_truth.planted_while_walking_ratio,
            r.network.foot_skating_ratio,
            r.unguided.waypoint_error_m,
            r.unhinted.waypoint_error_m,
            r.unguided_travel_m,
            r.ground_truth_travel_m,
            steps(r),
            follows_hints(r)
        );
    }
    steps(&path).unwrap();
    steps(&gait).unwrap();
    follows_hints(&path).unwrap();
    // The gait and shipped weights' hint following is printed, not asserted: their ControlNet
    // does not steer (docs/MODELS.md, "The control branch that did not steer").
    assert!(steps(&random).is_err() && follows_hints(&random).is_err(), "random weights passed");
}

/// The network's heading error to the route's first direction at the frame the walk starts, and how
/// far its pelvis moved before then, for a character facing away from its goal.
fn turn_before_walking(model: Arc<ScoMoGen>, turn_on_spot_above_deg: f32) -> (f32, f32, usize) {
    use bevy_hosig::skeleton::rotation::{heading_of, wrap_angle};
    use bevy_hosig::task::testing::test_nav_scene;
    use bevy_hosig::task::{Task, TaskPlanner, TaskPlannerConfig, TaskRunner};
    let nav = test_nav_scene(false).unwrap();
    let from = Vec2::new(-2.5, -2.0);
    let skeleton = bevy_hosig::skeleton::Skeleton::canonical();
    let start = bevy_hosig::diffusion::autoregress::start_pose_facing(&[from, from + Vec2::NEG_X], &skeleton);
    let planner = TaskPlanner::new(TaskPlannerConfig { turn_on_spot_above_deg, ..Default::default() });
    let mut runner = TaskRunner::new(Task::GoTo { target: Vec2::new(2.5, 2.0) }, start).with_cleanup(false);
    runner.plan(&planner, &nav, model).unwrap();
    runner.run_to_end().unwrap();
    let plan = runner.plan_ref().unwrap();
    let walk = &plan.walks[0];
    let ahead = *walk.points.iter().find(|p| p.distance(from) > 0.4).unwrap();
    let dir = (ahead - from).x.atan2((ahead - from).y);
    // Where the walk starts (the turn's end), and 10 frames into the walk without a turn.
    let at = walk.start.max(10);
    let pose = &runner.generated_frames()[at];
    let pelvis = pose.root_translation;
    let error = wrap_angle(heading_of(pose.local_rotations[bevy_hosig::skeleton::PELVIS]) - dir).abs().to_degrees();
    (error, Vec2::new(pelvis.x, pelvis.z).distance(from), at)
}

#[test]
fn a_character_facing_away_turns_on_the_spot_to_face_its_route() {
    let model = Arc::new(ScoMoGen::load(Path::new(MODEL)).unwrap());
    let (error, moved, frame) = turn_before_walking(model.clone(), 50.0);
    let (error_without, moved_without, frame_without) = turn_before_walking(model, 180.0);
    println!(
        "facing error {error:.1} deg after moving {moved:.2} m (frame {frame}); without the turn \
         {error_without:.1} deg after {moved_without:.2} m (frame {frame_without})"
    );
    assert!(error < 20.0, "after the turn the body faces its route: {error:.1} deg off");
    assert!(moved < 0.3, "it turned on the spot: the pelvis moved {moved:.2} m");
}

const OWN_PREFIX_MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/scomogen_own_prefix.safetensors");

/// The network's frames of the six-waypoint walk with the guidance's pelvis terms off: how far the
/// network alone keeps to the route's pace over its own chained segments (waypoint error), and its
/// realism distance when the CMU reference is there.
fn unguided_pace(model: ScoMoGen, reference: Option<&RealismReference>) -> MotionQuality {
    let points: Vec<Vec2> =
        [(0.0, 0.0), (1.5, 0.5), (3.0, 2.0), (3.5, 4.0), (2.0, 5.5), (0.0, 6.0)].map(|(x, z)| Vec2::new(x, z)).to_vec();
    let opts = WalkOptions {
        speed: 1.1,
        label: ActionLabel::Walk,
        seed: 7,
        scene_points: Vec::new(),
        guidance: GuidanceConfig { root_weight: 0.0, ..GuidanceConfig::default() },
    };
    let mut blocks = Default::default();
    add_walk(&mut blocks, &walk_along(Arc::new(model), &points, &opts).unwrap());
    finish_blocks(blocks, reference).network
}

#[test]
fn trained_on_its_own_prefixes_the_network_keeps_the_pace_of_a_route_by_itself() {
    let reference = RealismReference::load_cmu().map_err(|e| eprintln!("realism distance not compared: {e}")).ok();
    let own = unguided_pace(ScoMoGen::load(Path::new(OWN_PREFIX_MODEL)).unwrap(), reference.as_ref());
    let path = unguided_pace(ScoMoGen::load(Path::new(PATH_MODEL)).unwrap(), reference.as_ref());
    let random = unguided_pace(ScoMoGen::load_random(Path::new(OWN_PREFIX_MODEL), 16).unwrap(), reference.as_ref());
    let error = |q: &MotionQuality| q.waypoint_error_m.expect("the walk has waypoints");
    for (name, q) in [("own prefix", &own), ("path", &path), ("random", &random)] {
        eprintln!(
            "{name}: waypoint error {:.3} m, realism FD {:?}, foot skating {:.3}",
            error(q),
            q.realism_fd,
            q.foot_skating_ratio
        );
    }
    // Measured 2026-12-21: 1.07 m, the path weights (real prefixes only) 3.41 m.
    assert!(error(&own) < 1.6, "own-prefix weights fall behind: {own:?}");
    assert!(error(&path) > 2.0 * error(&own), "no gain over the path weights: {} vs {}", error(&path), error(&own));
    assert!(error(&random) > 2.5, "random weights kept the pace: {random:?}");
    if let (Some(o), Some(p)) = (own.realism_fd, path.realism_fd) {
        assert!(o < p, "own-prefix weights are not nearer real capture: FD {o} vs {p}");
    }
}
