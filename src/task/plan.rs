//! From a task to a plan: key points, route, grasp anchors, the whole task's [`MotionPlan`].

use std::sync::Arc;
use std::time::Instant;

use bevy::math::{Quat, Vec2, Vec3};

use super::track::{HeldGrip, ObjectTrackRule};
use super::{ChairRef, ObjectRef, Task, TaskFailure, TaskPhase};
use crate::diffusion::autoregress::{ARRIVAL_IDLE_FRAMES, WALK_PELVIS_HEIGHT, WAYPOINT_SPACING};
use crate::diffusion::plan::{FingerHold, HandAnchor, HeadingAnchor, MotionPlan, PelvisAnchor, walk_anchors};
use crate::diffusion::sampler::GuidanceConfig;
use crate::grasp::body::BodyModel;
use crate::grasp::select::{
    GraspOutcome, GraspRequest, SgapModel, context_points, grasp_with_model, grasp_with_optimizer,
};
use crate::grasp::{GraspObject, ObjectPose, OptimizerConfig};
use crate::motion::ActionLabel;
use crate::nav::{KeyPoint, NavError, NavScene, PathConfig, PlannerConfig, Route, StandingFloor};
use crate::scene::sdf::SceneSdf;
use crate::scene::{ObjectId, TriangleScene};
use crate::skeleton::rotation::{heading_of, quat_from_6d, wrap_angle};
use crate::skeleton::{FINGER_JOINTS_PER_HAND, Hand, PELVIS, Pose};

/// Timing and behaviour of the plans. Frame counts are at 30 fps.
#[derive(Clone, Debug)]
pub struct TaskPlannerConfig {
    /// Walking speed (m/s) without and with an object in hand.
    pub walk_speed: f32,
    /// Walking speed with the object in hand (m/s).
    pub carry_speed: f32,
    /// Frames from arriving at the stance to the wrist at the object.
    pub reach_frames: usize,
    /// Frames the hand closes on the object (wrist held at the grasp anchor).
    pub grasp_frames: usize,
    /// Frames from arriving at the place stance to the release.
    pub place_frames: usize,
    /// Frames standing after the release, after arriving, or after standing up.
    pub idle_frames: usize,
    /// Frames from arriving at the chair's front to seated.
    pub sit_down_frames: usize,
    /// Frames sitting after sitting down (the end of a sit task).
    pub sit_frames: usize,
    /// Frames from seated to standing (with a step forward of `stand_up_step`).
    pub stand_up_frames: usize,
    /// Frames over which the object blends from resting into the hand and from the hand onto its target.
    pub attach_blend_frames: usize,
    /// Distance from the seat's centre to the standing point in front of it (m).
    pub chair_front: f32,
    /// Pelvis height above the seat's top when seated (m).
    pub seated_pelvis_above_seat: f32,
    /// Steps forward while standing up (m).
    pub stand_up_step: f32,
    /// Bend the generated root onto the planned pelvis anchors (horizontally), so that the character
    /// arrives where the navigator planned even when the model drifts.
    pub root_correction: bool,
    /// The route search's settings.
    pub planner: PlannerConfig,
    /// How the searched path becomes waypoints.
    pub path: PathConfig,
    /// The grasp optimizer's settings (used without SGAP, or when SGAP finds nothing).
    pub optimizer: OptimizerConfig,
    /// The sampler's guidance. Its scene term stays off in tasks: it can only move the root there
    /// (the played body comes from rotation features), and the root already follows a clear route.
    pub guidance: GuidanceConfig,
    /// Scene guidance on the played pose: hands inside the scene are moved out of it
    /// ([`crate::diffusion::cleanup::keep_hands_out_of_scene`]).
    pub scene_guidance: bool,
    /// `None`: right hand first, then left.
    pub hand: Option<Hand>,
    /// SGAP candidates sampled per hand (the optimizer ignores it).
    pub grasp_candidates: usize,
    /// Seed of the grasp search (the place grasp uses `seed + 1`) and of the sampling noise.
    pub seed: u64,
    /// A surface sample of the target pose deeper than this inside the scene makes the target invalid (m).
    pub inside_tolerance: f32,
    /// A plan whose first walk leaves at more than this angle (degrees) from where the character
    /// faces starts by turning on the spot to face it (a `Turn` span with heading anchors); at or
    /// under it the character turns while it walks. 180 turns it off.
    pub turn_on_spot_above_deg: f32,
    /// Frames a half turn (180 degrees) on the spot takes; smaller turns take proportionally fewer,
    /// and never fewer than [`MIN_TURN_FRAMES`].
    pub half_turn_frames: usize,
}

/// The shortest turn on the spot (frames).
pub const MIN_TURN_FRAMES: usize = 12;
/// Heading anchors of a turn on the spot are this many frames apart (and one at its end), so every
/// segment that a turn reaches into holds some.
pub const TURN_ANCHOR_EVERY: usize = 6;

impl TaskPlannerConfig {
    /// Walking speeds the motion can follow (m/s): the corpus walks span about 0.5 to 1.8.
    pub const SPEED_RANGE: std::ops::RangeInclusive<f32> = 0.3..=2.5;

    /// Both speeds are finite and within [`Self::SPEED_RANGE`].
    pub fn check_speeds(&self) -> Result<(), TaskFailure> {
        for (name, v) in [("walk_speed", self.walk_speed), ("carry_speed", self.carry_speed)] {
            if !Self::SPEED_RANGE.contains(&v) {
                let (lo, hi) = (Self::SPEED_RANGE.start(), Self::SPEED_RANGE.end());
                return Err(TaskFailure::InvalidSettings(format!("{name} {v} m/s is outside {lo}..={hi}")));
            }
        }
        Ok(())
    }
}

impl Default for TaskPlannerConfig {
    fn default() -> Self {
        Self {
            walk_speed: 1.1,
            carry_speed: 0.9,
            reach_frames: 24,
            grasp_frames: 12,
            place_frames: 24,
            idle_frames: ARRIVAL_IDLE_FRAMES,
            sit_down_frames: 45,
            sit_frames: 30,
            stand_up_frames: 45,
            attach_blend_frames: 8,
            chair_front: 0.55,
            seated_pelvis_above_seat: 0.1,
            stand_up_step: 0.35,
            root_correction: true,
            planner: PlannerConfig::default(),
            path: PathConfig::default(),
            optimizer: OptimizerConfig::default(),
            guidance: GuidanceConfig::default(),
            scene_guidance: true,
            hand: None,
            grasp_candidates: 10,
            seed: 0,
            inside_tolerance: 0.01,
            turn_on_spot_above_deg: 50.0,
            half_turn_frames: 36,
        }
    }
}

/// Frames `start..end` belong to `phase`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameSpan {
    /// First frame of the span.
    pub start: usize,
    /// Frame after the span's last (exclusive).
    pub end: usize,
    /// The phase of those frames.
    pub phase: TaskPhase,
}

/// One walk of a plan: frames `start..end` follow the floor polyline `points` at constant speed.
#[derive(Clone, Debug, PartialEq)]
pub struct WalkLeg {
    /// The plan frame the walk starts at.
    pub start: usize,
    /// The frame after the walk's last (exclusive).
    pub end: usize,
    /// The floor polyline (world x, z, metres), from the start of the leg to its end.
    pub points: Vec<Vec2>,
}

/// Everything a task needs to be generated and played.
#[derive(Clone, Debug)]
pub struct TaskPlan {
    /// The task planned.
    pub task: Task,
    /// The route through the key points (none for standing up).
    pub route: Option<Route>,
    /// The route's key points: where the character starts, then the goal, the stances or the chair's front
    /// (for standing up, where it ends).
    pub key_points: Vec<KeyPoint>,
    /// What the motion generator follows: per-frame labels, pelvis and hand anchors, finger holds.
    pub motion: MotionPlan,
    /// Phases over the frames, in order, covering every frame.
    pub spans: Vec<FrameSpan>,
    /// The walks, in order (to check the route that remains when the map changes).
    pub walks: Vec<WalkLeg>,
    /// The grasp at the pick-up (relocations only).
    pub pick: Option<GraspOutcome>,
    /// The grasp at the place pose, same hand (relocations only).
    pub place: Option<GraspOutcome>,
    /// How the handled object moves (`None` when the task moves no object).
    pub object: Option<ObjectTrackRule>,
    /// The last planned pelvis anchor (world), where the character ends.
    pub final_pelvis: Vec3,
    /// Whether the runner bends the generated root onto the pelvis anchors
    /// ([`TaskPlannerConfig::root_correction`]).
    pub root_correction: bool,
    /// The scene without the handled object, for the scene guidance of the played hands (`None`
    /// when it is off or nothing is handled).
    pub scene: Option<Arc<SceneSdf>>,
    /// Wall time spent planning (ms).
    pub planning_ms: f64,
}

impl TaskPlan {
    /// Frames the plan asks for (one per label).
    pub fn total_frames(&self) -> usize {
        self.motion.labels.len()
    }

    /// The phase of a frame (`Done` past the end).
    pub fn phase_at(&self, frame: usize) -> TaskPhase {
        self.spans.iter().find(|s| frame >= s.start && frame < s.end).map_or(TaskPhase::Done, |s| s.phase)
    }

    /// The rule of the object in the hand at plan frame `frame` (from its grasp to its release).
    pub fn object_in_hand(&self, frame: usize) -> Option<&ObjectTrackRule> {
        self.object.as_ref().filter(|r| frame >= r.grasp_frame && frame < r.release_frame)
    }

    /// Where the plan has the pelvis on the floor (world x, z) at plan frame `frame`: along a walk
    /// leg at its constant speed, at the end of the last leg before `frame` between and after legs,
    /// at the first leg's start before it. `None` for a plan without walks (standing up).
    pub fn planned_floor_at(&self, frame: usize) -> Option<Vec2> {
        let first = self.walks.first()?;
        if frame < first.start {
            return first.points.first().copied();
        }
        let leg = self.walks.iter().rev().find(|w| w.start <= frame)?;
        if frame >= leg.end || leg.points.len() < 2 {
            return leg.points.last().copied();
        }
        let length: f32 = leg.points.windows(2).map(|w| w[0].distance(w[1])).sum();
        let mut left = length * (frame - leg.start) as f32 / (leg.end - leg.start).max(1) as f32;
        for w in leg.points.windows(2) {
            let d = w[0].distance(w[1]);
            if left <= d {
                return Some(w[0].lerp(w[1], if d > 0.0 { left / d } else { 0.0 }));
            }
            left -= d;
        }
        leg.points.last().copied()
    }
}

/// Turns tasks into plans. Cheap to share (`Arc`) between planning tasks.
#[derive(Clone)]
pub struct TaskPlanner {
    /// Timing and behaviour of the plans.
    pub config: TaskPlannerConfig,
    /// The SGAP model; without it (or when it finds nothing) the grasp optimizer answers.
    pub sgap: Option<Arc<SgapModel>>,
    /// Other bodies to walk around (floor centre and radius, metres): characters standing or
    /// about to be where the route goes, the player ([`NavScene::plan_avoiding`]).
    pub avoid: Vec<(Vec2, f32)>,
}

/// The scene without object `id` (and without despawned objects): what the handled object's
/// grasps and the played hands are checked against.
fn scene_without(scene: &TriangleScene, id: ObjectId) -> Result<Arc<SceneSdf>, TaskFailure> {
    let others: Vec<ObjectId> =
        scene.object_ids().filter(|i| *i != id && scene.object(*i).is_ok_and(|o| o.alive)).collect();
    SceneSdf::for_objects(scene, &others)
        .map(Arc::new)
        .map_err(|e| TaskFailure::NoScene(format!("scene without the object: {e}")))
}

/// The scene's points without object `id`'s (the context of its grasps).
fn points_without(nav: &NavScene, id: ObjectId) -> Vec<Vec3> {
    let points = nav.points();
    points.positions.iter().zip(&points.objects).filter(|(_, o)| **o != id.0).map(|(p, _)| *p).collect()
}

/// A relocation's target is finite and puts no part of the object (`shape`) deeper than
/// `tolerance` inside the scene without it (`env`).
fn check_target(env: &SceneSdf, shape: &GraspObject, target: &ObjectPose, tolerance: f32) -> Result<(), TaskFailure> {
    if !target.position.is_finite() || !target.yaw.is_finite() {
        return Err(TaskFailure::NonFinite("the target pose".into()));
    }
    let step = (shape.surface_points.len() / 400).max(1);
    let deepest = shape
        .surface_points
        .iter()
        .step_by(step)
        .map(|p| env.signed_distance(target.to_world(*p)))
        .fold(f32::INFINITY, f32::min)
        .min(env.signed_distance(target.to_world(shape.local_center())));
    if deepest < -tolerance {
        return Err(TaskFailure::TargetInsideFurniture(format!(
            "the {} at ({:.2}, {:.2}, {:.2}) would be {:.3} m inside the scene",
            shape.kind, target.position.x, target.position.y, target.position.z, -deepest
        )));
    }
    Ok(())
}

/// The id of the object a task refers to, alive and movable.
pub fn resolve_object(scene: &TriangleScene, object: &ObjectRef) -> Result<ObjectId, TaskFailure> {
    let id = match object {
        ObjectRef::Id(id) => *id,
        ObjectRef::Name(name) => scene
            .find_object(name)
            .or_else(|| scene.object_ids().find(|id| scene.object(*id).is_ok_and(|o| o.movable && o.label == *name)))
            .ok_or_else(|| TaskFailure::ObjectMissing(format!("no object named `{name}` in the scene")))?,
    };
    match scene.object(id) {
        Ok(o) if o.alive => Ok(id),
        Ok(o) => Err(TaskFailure::ObjectMissing(format!("object `{}` was removed", o.name))),
        Err(e) => Err(TaskFailure::ObjectMissing(e.to_string())),
    }
}

fn nav_failure(e: NavError) -> TaskFailure {
    match e {
        NavError::NonFinite(_) => TaskFailure::NonFinite(e.to_string()),
        NavError::InvalidConfig(_) => TaskFailure::Unreachable(format!("invalid navigation settings: {e}")),
        _ => TaskFailure::Unreachable(e.to_string()),
    }
}

/// When the first walk of a plan starts by turning on the spot.
#[derive(Clone, Copy)]
struct TurnFirst {
    /// Where the character faces before frame 0 (rad).
    heading: f32,
    /// A walk leaving more than this from `heading` turns first (rad).
    above: f32,
    /// Frames of a half turn.
    half_turn_frames: usize,
}

/// Builds labels, anchors and phase spans frame by frame.
#[derive(Default)]
struct Timeline {
    /// `None`: the plan never turns on the spot first (re-plans, standing up).
    turn_first: Option<TurnFirst>,
    labels: Vec<ActionLabel>,
    pelvis: Vec<PelvisAnchor>,
    headings: Vec<HeadingAnchor>,
    hands: Vec<HandAnchor>,
    spans: Vec<FrameSpan>,
    walks: Vec<WalkLeg>,
}

impl Timeline {
    fn frame(&self) -> usize {
        self.labels.len()
    }

    fn push(&mut self, frames: usize, label: ActionLabel, phase: TaskPhase) -> (usize, usize) {
        let start = self.frame();
        self.labels.extend(std::iter::repeat_n(label, frames));
        let end = self.frame();
        match self.spans.last_mut() {
            Some(s) if s.phase == phase && s.end == start => s.end = end,
            _ if end > start => self.spans.push(FrameSpan { start, end, phase }),
            _ => {}
        }
        (start, end)
    }

    /// Walks a floor polyline at `speed`, pelvis at `height` (world); returns the arrival frame.
    fn walk(&mut self, points: &[Vec2], speed: f32, height: f32, label: ActionLabel, phase: TaskPhase) -> usize {
        let length: f32 = points.windows(2).map(|w| w[0].distance(w[1])).sum();
        if points.len() < 2 || length < 0.05 {
            return self.frame();
        }
        if self.frame() == 0
            && let Some(turn) = self.turn_first
        {
            self.turn_on_spot(points, turn, height, phase);
        }
        let (anchors, frames) = walk_anchors(points, speed, WAYPOINT_SPACING, height, 0);
        let arrive = frames.saturating_sub(1).max(1);
        let base = self.frame();
        for a in anchors {
            let frame = base + a.frame.min(arrive);
            if self.pelvis.last().is_none_or(|p| p.frame < frame) {
                self.pelvis.push(PelvisAnchor { frame, position: a.position });
            }
        }
        self.push(arrive, label, phase);
        self.walks.push(WalkLeg { start: base, end: self.frame(), points: points.to_vec() });
        self.frame()
    }

    /// Turns on the spot at `points[0]` to face along the walk's first 0.4 m, when that direction
    /// is more than `first.above` from `first.heading`: a `Turn` span whose heading anchors ease
    /// from the start heading to the walk's direction, the pelvis held where it stands.
    fn turn_on_spot(&mut self, points: &[Vec2], first: TurnFirst, height: f32, phase: TaskPhase) {
        let Some(ahead) = points.iter().find(|p| p.distance(points[0]) > 0.4) else { return };
        let d = *ahead - points[0];
        let heading = first.heading;
        let turn = wrap_angle(d.x.atan2(d.y) - heading);
        if !turn.is_finite() || turn.abs() <= first.above {
            return;
        }
        let frames =
            ((turn.abs() / std::f32::consts::PI * first.half_turn_frames as f32).round() as usize).max(MIN_TURN_FRAMES);
        let (_, end) = self.push(frames, ActionLabel::Turn, phase);
        let ease = |t: f32| t * t * (3.0 - 2.0 * t);
        for frame in (TURN_ANCHOR_EVERY..end).step_by(TURN_ANCHOR_EVERY).chain(std::iter::once(end - 1)) {
            let t = (frame + 1) as f32 / end as f32;
            if self.headings.last().is_none_or(|h| h.frame < frame) {
                self.headings.push(HeadingAnchor { frame, heading: heading + turn * ease(t) });
            }
        }
        let at = Vec3::new(points[0].x, height, points[0].y);
        self.anchor(end / 2, at);
        self.anchor(end - 1, at);
    }

    fn anchor(&mut self, frame: usize, position: Vec3) {
        self.pelvis.retain(|p| p.frame != frame);
        self.pelvis.push(PelvisAnchor { frame, position });
        self.pelvis.sort_by_key(|p| p.frame);
    }
}

fn wrist_of(outcome: &GraspOutcome) -> (Vec3, Quat) {
    (Vec3::from_array(outcome.anchors.wrist), quat_from_6d(&outcome.anchors.wrist_6d).normalize())
}

pub(super) fn fingers_of(outcome: &GraspOutcome) -> [Quat; FINGER_JOINTS_PER_HAND] {
    let mut out = [Quat::IDENTITY; FINGER_JOINTS_PER_HAND];
    for (k, f) in outcome.anchors.fingers_6d.iter().take(FINGER_JOINTS_PER_HAND).enumerate() {
        out[k] = quat_from_6d(f).normalize();
    }
    out
}

/// The floor points of a route between two of its key points.
fn leg_points(route: &Route, from: usize, to: usize) -> Vec<Vec2> {
    let pts = route.floor_points();
    let a = route.waypoints.iter().position(|w| w.key_point == Some(from)).unwrap_or(0);
    let b = route.waypoints.iter().rposition(|w| w.key_point == Some(to)).unwrap_or(pts.len().saturating_sub(1));
    if a > b { Vec::new() } else { pts[a..=b].to_vec() }
}

fn yaw_of(q: Quat) -> f32 {
    heading_of(q)
}

impl TaskPlanner {
    /// A planner without SGAP: grasps come from the optimizer.
    pub fn new(config: TaskPlannerConfig) -> Self {
        Self { config, sgap: None, avoid: Vec::new() }
    }

    /// The same planner with grasps proposed by `model` (the optimizer still answers when it finds none).
    pub fn with_sgap(mut self, model: Arc<SgapModel>) -> Self {
        self.sgap = Some(model);
        self
    }

    /// Plans `task` for a character standing in `start` (world pose). See the [module docs](super).
    pub fn plan(&self, nav: &NavScene, start: &Pose, task: &Task) -> Result<TaskPlan, TaskFailure> {
        let started = Instant::now();
        if !start.is_finite() {
            return Err(TaskFailure::NonFinite("the character's current pose".into()));
        }
        self.config.check_speeds()?;
        let draft = Draft::new(task, start, nav, started);
        match task {
            Task::GoTo { target } => self.plan_go_to(draft, target, None),
            Task::Relocate { object, target } => self.plan_relocate(draft, object, target),
            Task::SitOn { chair } => self.plan_sit_on(draft, chair),
            Task::StandUp => self.plan_stand_up(draft),
        }
    }

    /// Walk the route to `target`, then stand; with `carrying` (a held object and its pose now), at
    /// the carrying speed with the object in the hand from the first frame to the last.
    fn plan_go_to(
        &self,
        d: Draft,
        target: &Vec2,
        carrying: Option<(&HeldGrip, ObjectPose)>,
    ) -> Result<TaskPlan, TaskFailure> {
        let (c, here, walk_height) = (&self.config, d.here, d.walk_height);
        let (nav, mut t, mut key_points) = (d.nav, d.timeline(&self.config), d.key_points());
        if !target.is_finite() {
            return Err(TaskFailure::NonFinite("the goal".into()));
        }
        let (speed, label, phase) = match carrying {
            Some(_) => (c.carry_speed, ActionLabel::Carry, TaskPhase::Carrying),
            None => (c.walk_speed, ActionLabel::Walk, TaskPhase::Approaching),
        };
        key_points.push(KeyPoint { position: *target, height: None });
        let r = nav.plan_avoiding(&self.avoid, &key_points, &c.planner, &c.path).map_err(nav_failure)?;
        let pts = r.floor_points();
        t.walk(&pts, speed, walk_height, label, phase);
        let end = pts.last().copied().unwrap_or(here);
        let final_pelvis = Vec3::new(end.x, walk_height, end.y);
        let (_, e) = t.push(c.idle_frames, ActionLabel::Idle, phase);
        t.anchor(e.saturating_sub(1), final_pelvis);
        let mut args = d.args(t, Some(r), key_points, final_pelvis);
        if let Some((held, now)) = carrying {
            // Never released within the plan: the object is still in the hand when it ends.
            let total = args.t.frame();
            let id = held.rule.id;
            args.object = Some(ObjectTrackRule {
                start: now,
                target: now,
                grasp_frame: 0,
                release_frame: total,
                blend_frames: 0,
                ..held.rule.clone()
            });
            args.holds = vec![held.finger_hold(total)];
            args.pick = Some(held.pick.clone());
            args.exclude = Some(id);
            args.scene = Some(scene_without(nav.scene(), id)?);
        }
        Ok(self.finish(args))
    }

    /// Walk to the pick-up stance, reach, grasp, carry to the place stance, put down, let go, stand.
    fn plan_relocate(&self, d: Draft, which: &ObjectRef, target: &ObjectPose) -> Result<TaskPlan, TaskFailure> {
        let (c, here, floor, walk_height) = (&self.config, d.here, d.floor, d.walk_height);
        let (nav, mut t, mut key_points) = (d.nav, d.timeline(&self.config), d.key_points());
        let (route, pick, place, object, exclude, final_pelvis);
        let scene = nav.scene();
        let id = resolve_object(scene, which)?;
        exclude = Some(id);
        let o = scene.object(id).map_err(|e| TaskFailure::ObjectMissing(e.to_string()))?;
        let shape = GraspObject::new(&o.label).map_err(|e| TaskFailure::NoGrasp(e.to_string()))?;
        let (_, rotation, position) = o.transform.to_scale_rotation_translation();
        let from = ObjectPose::new(position, yaw_of(rotation));
        let env = scene_without(scene, id)?;
        check_target(&env, &shape, target, c.inside_tolerance)?;
        let cloud = points_without(nav, id);
        // Both stances where the character can walk from where it stands.
        let standing = StandingFloor::reachable_from(nav.map(), here);
        let around = GraspSurroundings { env: &env, cloud: &cloud, floor, standing: &standing };
        let p = self.grasp(&shape, from, &around, c.hand, c.seed)?;
        // The object is put down by the hand that holds it.
        let q = self.grasp(&shape, *target, &around, Some(p.hand), c.seed.wrapping_add(1))?;
        let stance = |g: &GraspOutcome| Vec2::new(g.anchors.pelvis[0], g.anchors.pelvis[2]);
        key_points.push(KeyPoint { position: stance(&p), height: None });
        key_points.push(KeyPoint { position: stance(&q), height: None });
        let r = nav.plan_avoiding(&self.avoid, &key_points, &c.planner, &c.path).map_err(nav_failure)?;

        let leg1 = leg_points(&r, 0, 1);
        t.walk(&leg1, c.walk_speed, walk_height, ActionLabel::Walk, TaskPhase::Approaching);
        let (_, reach_end) = t.push(c.reach_frames, ActionLabel::Reach, TaskPhase::Grasping);
        let pick_pelvis = Vec3::from_array(p.anchors.pelvis);
        t.anchor(reach_end, pick_pelvis);
        let grasp_frame = reach_end;
        let (_, grasp_end) = t.push(c.grasp_frames, ActionLabel::Grasp, TaskPhase::Grasping);
        t.anchor(grasp_end, Vec3::new(pick_pelvis.x, walk_height, pick_pelvis.z));
        let (pw, pr) = wrist_of(&p);
        for frame in [grasp_frame, grasp_end.saturating_sub(1)] {
            t.hands.push(HandAnchor { frame, hand: p.hand, wrist_position: pw, wrist_rotation: pr });
        }
        let mut leg2 = leg_points(&r, 1, 2);
        if let Some(first) = leg2.first_mut() {
            *first = Vec2::new(pick_pelvis.x, pick_pelvis.z);
        }
        t.walk(&leg2, c.carry_speed, walk_height, ActionLabel::Carry, TaskPhase::Carrying);
        let (_, place_end) = t.push(c.place_frames, ActionLabel::Place, TaskPhase::Placing);
        let place_pelvis = Vec3::from_array(q.anchors.pelvis);
        t.anchor(place_end, place_pelvis);
        let release_frame = place_end;
        let (qw, qr) = wrist_of(&q);
        t.hands.push(HandAnchor { frame: release_frame, hand: q.hand, wrist_position: qw, wrist_rotation: qr });
        let (_, end) = t.push(c.idle_frames, ActionLabel::Idle, TaskPhase::Placing);
        final_pelvis = Vec3::new(place_pelvis.x, walk_height, place_pelvis.z);
        t.anchor(end.saturating_sub(1), final_pelvis);
        let rot = Quat::from_rotation_y(from.yaw);
        object = Some(ObjectTrackRule {
            id,
            kind: shape.kind.clone(),
            size: shape.size,
            start: from,
            target: *target,
            hand: p.hand,
            grasp_frame,
            release_frame,
            blend_frames: c.attach_blend_frames,
            offset_position: pr.inverse() * (from.position - pw),
            offset_rotation: (pr.inverse() * rot).normalize(),
        });
        let holds = vec![FingerHold { hand: p.hand, grasp_frame, release_frame, fingers: fingers_of(&p) }];
        pick = Some(p);
        place = Some(q);
        route = Some(r);
        Ok(self.finish(FinishArgs {
            task: d.task,
            start: d.start,
            nav,
            t,
            route,
            key_points,
            pick,
            place,
            object,
            holds,
            exclude,
            scene: Some(env),
            final_pelvis,
            started: d.started,
        }))
    }

    /// Walk to the chair's front, sit down, sit.
    fn plan_sit_on(&self, d: Draft, chair: &ChairRef) -> Result<TaskPlan, TaskFailure> {
        let (c, walk_height) = (&self.config, d.walk_height);
        let (nav, mut t, mut key_points) = (d.nav, d.timeline(&self.config), d.key_points());
        let (route, final_pelvis);
        let (seat, facing_deg) = match chair {
            ChairRef::Seat { position, facing_deg } => (*position, *facing_deg),
            ChairRef::Id(id) => {
                let meta = nav
                    .scene()
                    .metadata
                    .as_ref()
                    .ok_or_else(|| TaskFailure::ChairMissing(format!("chair `{id}`: the scene has no metadata")))?;
                let ch = meta
                    .chairs
                    .iter()
                    .find(|c| c.id == *id)
                    .ok_or_else(|| TaskFailure::ChairMissing(format!("no chair `{id}` in the scene")))?;
                (Vec3::from_array(ch.position), ch.facing_deg)
            }
        };
        if !seat.is_finite() || !facing_deg.is_finite() {
            return Err(TaskFailure::NonFinite("the seat".into()));
        }
        let yaw = facing_deg.to_radians();
        let facing = Vec2::new(yaw.sin(), yaw.cos());
        let front = Vec2::new(seat.x, seat.z) + facing * c.chair_front;
        key_points.push(KeyPoint { position: front, height: None });
        let r = nav.plan_avoiding(&self.avoid, &key_points, &c.planner, &c.path).map_err(nav_failure)?;
        let pts = r.floor_points();
        t.walk(&pts, c.walk_speed, walk_height, ActionLabel::Walk, TaskPhase::Approaching);
        let (_, sat) = t.push(c.sit_down_frames, ActionLabel::SitDown, TaskPhase::Sitting);
        let seated =
            Vec3::new(seat.x, seat.y + c.seated_pelvis_above_seat, seat.z) + 0.05 * Vec3::new(facing.x, 0.0, facing.y);
        t.anchor(sat, seated);
        let (_, end) = t.push(c.sit_frames, ActionLabel::Sit, TaskPhase::Sitting);
        t.anchor(end.saturating_sub(1), seated);
        final_pelvis = seated;
        route = Some(r);
        Ok(self.finish(d.args(t, route, key_points, final_pelvis)))
    }

    /// Stand up with a step forward, then stand.
    fn plan_stand_up(&self, d: Draft) -> Result<TaskPlan, TaskFailure> {
        let (c, here, walk_height) = (&self.config, d.here, d.walk_height);
        let (mut t, mut key_points) = (Timeline::default(), d.key_points());
        let heading = heading_of(d.start.local_rotations[PELVIS]);
        let forward = Vec2::new(heading.sin(), heading.cos());
        let to = here + forward * c.stand_up_step;
        let (_, up) = t.push(c.stand_up_frames, ActionLabel::StandUp, TaskPhase::StandingUp);
        let final_pelvis = Vec3::new(to.x, walk_height, to.y);
        t.anchor(up, final_pelvis);
        let (_, end) = t.push(c.idle_frames, ActionLabel::Idle, TaskPhase::StandingUp);
        t.anchor(end.saturating_sub(1), final_pelvis);
        key_points.push(KeyPoint { position: to, height: None });
        Ok(self.finish(d.args(t, None, key_points, final_pelvis)))
    }

    /// Re-plans what remains of `old` for a character standing in `start` (its world pose where the
    /// new plan takes over, at `old`'s frame `from_frame`), on the current map. A relocation whose
    /// object is in the hand at `from_frame` goes on carrying it: a walk to the place stance `old`
    /// planned (same grip, same place grasp), the placing and the idle frames; its object rule
    /// attaches the object to the wrist from frame 0, without blends (it is in the hand already),
    /// and its `start` is the object's pose at the switch, `object_now`; where a failed carry leaves
    /// the object is the caller's choice. Any other task is planned again from `start`; a relocation
    /// refers to its object by `object` (its id in `nav`, which a rebuilt scene renumbers).
    pub fn replan(
        &self,
        nav: &NavScene,
        start: &Pose,
        old: &TaskPlan,
        from_frame: usize,
        object: Option<ObjectId>,
        object_now: ObjectPose,
    ) -> Result<TaskPlan, TaskFailure> {
        match (&old.task, old.object_in_hand(from_frame), &old.pick, &old.place) {
            (Task::Relocate { .. }, Some(rule), Some(pick), Some(place)) => {
                let id = object.unwrap_or(rule.id);
                self.plan_carry(nav, start, &old.task, rule, pick, place, id, object_now)
            }
            (Task::Relocate { object: which, target }, _, _, _) => {
                let which = match object.or(old.object.as_ref().map(|r| r.id)) {
                    Some(id) => ObjectRef::Id(id),
                    None => which.clone(),
                };
                self.plan(nav, start, &Task::Relocate { object: which, target: *target })
            }
            (task, _, _, _) => self.plan(nav, start, task),
        }
    }

    /// Plans putting back the object of relocation `old`, in the hand at `old`'s frame `from_frame`,
    /// at `back_to`, where it rested before the task took it, for a character standing in `start`
    /// there: a carry to the pick-up stance, the pick-up grasp played as a placing, the idle frames.
    /// For a cancel that must not drop or teleport the object: that place is always valid (the
    /// object stood there). `object` and `object_now` as in [`TaskPlanner::replan`]. Fails with
    /// [`TaskFailure::NothingInHand`] when the object is not in the hand at `from_frame`.
    #[allow(clippy::too_many_arguments)]
    pub fn put_back(
        &self,
        nav: &NavScene,
        start: &Pose,
        old: &TaskPlan,
        from_frame: usize,
        object: Option<ObjectId>,
        object_now: ObjectPose,
        back_to: ObjectPose,
    ) -> Result<TaskPlan, TaskFailure> {
        let (Some(rule), Some(pick)) = (old.object_in_hand(from_frame), &old.pick) else {
            return Err(TaskFailure::NothingInHand(format!("frame {from_frame} of the task holds no object")));
        };
        let id = object.unwrap_or(rule.id);
        let task = Task::Relocate { object: ObjectRef::Id(id), target: back_to };
        let back = ObjectTrackRule { target: back_to, ..rule.clone() };
        self.plan_carry(nav, start, &task, &back, pick, pick, id, object_now)
    }

    /// Plans `task` for a character standing in `start` with an object in the hand (`held`, at
    /// `object_now`). A relocation of that object carries it to its target and puts it down there,
    /// with a place grasp of the holding hand; a walk carries it along and ends with it still in the
    /// hand. Sitting, standing up or relocating another object need a free hand:
    /// [`TaskFailure::HandsFull`] (the character keeps holding it).
    pub fn plan_holding(
        &self,
        nav: &NavScene,
        start: &Pose,
        task: &Task,
        held: &HeldGrip,
        object_now: ObjectPose,
    ) -> Result<TaskPlan, TaskFailure> {
        let started = Instant::now();
        if !start.is_finite() {
            return Err(TaskFailure::NonFinite("the character's current pose".into()));
        }
        if !object_now.position.is_finite() || !object_now.yaw.is_finite() {
            return Err(TaskFailure::NonFinite("the held object's pose".into()));
        }
        self.config.check_speeds()?;
        let c = &self.config;
        let id = held.rule.id;
        let scene = nav.scene();
        let holding = || format!("the {} in the {:?} hand", held.rule.kind, held.rule.hand);
        match task {
            Task::GoTo { target } => {
                self.plan_go_to(Draft::new(task, start, nav, started), target, Some((held, object_now)))
            }
            Task::Relocate { object, target } if resolve_object(scene, object)? == id => {
                let shape = GraspObject::new(&held.rule.kind).map_err(|e| TaskFailure::NoGrasp(e.to_string()))?;
                let env = scene_without(scene, id)?;
                check_target(&env, &shape, target, c.inside_tolerance)?;
                let cloud = points_without(nav, id);
                let here = Vec2::new(start.root_translation.x, start.root_translation.z);
                let standing = StandingFloor::reachable_from(nav.map(), here);
                let floor = nav.map().floor();
                let around = GraspSurroundings { env: &env, cloud: &cloud, floor, standing: &standing };
                let place = self.grasp(&shape, *target, &around, Some(held.rule.hand), c.seed.wrapping_add(1))?;
                let rule = ObjectTrackRule { target: *target, ..held.rule.clone() };
                self.plan_carry(nav, start, task, &rule, &held.pick, &place, id, object_now)
            }
            _ => Err(TaskFailure::HandsFull(format!("{} must be put down first", holding()))),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn plan_carry(
        &self,
        nav: &NavScene,
        start: &Pose,
        task: &Task,
        rule: &ObjectTrackRule,
        pick: &GraspOutcome,
        place: &GraspOutcome,
        id: ObjectId,
        object_now: ObjectPose,
    ) -> Result<TaskPlan, TaskFailure> {
        let started = Instant::now();
        if !start.is_finite() {
            return Err(TaskFailure::NonFinite("the character's current pose".into()));
        }
        let c = &self.config;
        let walk_height = nav.map().floor() + WALK_PELVIS_HEIGHT;
        let here = Vec2::new(start.root_translation.x, start.root_translation.z);
        let stance = Vec2::new(place.anchors.pelvis[0], place.anchors.pelvis[2]);
        let key_points = vec![KeyPoint { position: here, height: None }, KeyPoint { position: stance, height: None }];
        let r = nav.plan_avoiding(&self.avoid, &key_points, &c.planner, &c.path).map_err(nav_failure)?;
        let mut t = Timeline::default();
        t.walk(&leg_points(&r, 0, 1), c.carry_speed, walk_height, ActionLabel::Carry, TaskPhase::Carrying);
        let (_, place_end) = t.push(c.place_frames, ActionLabel::Place, TaskPhase::Placing);
        let place_pelvis = Vec3::from_array(place.anchors.pelvis);
        t.anchor(place_end, place_pelvis);
        let release_frame = place_end;
        let (qw, qr) = wrist_of(place);
        t.hands.push(HandAnchor { frame: release_frame, hand: place.hand, wrist_position: qw, wrist_rotation: qr });
        let (_, end) = t.push(c.idle_frames, ActionLabel::Idle, TaskPhase::Placing);
        let final_pelvis = Vec3::new(place_pelvis.x, walk_height, place_pelvis.z);
        t.anchor(end.saturating_sub(1), final_pelvis);
        let object =
            ObjectTrackRule { id, start: object_now, grasp_frame: 0, release_frame, blend_frames: 0, ..rule.clone() };
        let holds = vec![FingerHold { hand: rule.hand, grasp_frame: 0, release_frame, fingers: fingers_of(pick) }];
        Ok(self.finish(FinishArgs {
            task,
            start,
            nav,
            t,
            route: Some(r),
            key_points,
            pick: Some(pick.clone()),
            place: Some(place.clone()),
            object: Some(object),
            holds,
            exclude: Some(id),
            scene: Some(scene_without(nav.scene(), id)?),
            final_pelvis,
            started,
        }))
    }

    fn finish(&self, a: FinishArgs) -> TaskPlan {
        let c = &self.config;
        let mut t = a.t;
        if t.labels.is_empty() {
            t.push(c.idle_frames.max(1), ActionLabel::Idle, TaskPhase::Approaching);
        }
        // Anchors past the last frame would never be reached.
        let last = t.labels.len() - 1;
        for p in &mut t.pelvis {
            p.frame = p.frame.min(last);
        }
        t.pelvis.dedup_by(|b, a| {
            if a.frame == b.frame {
                a.position = b.position;
                true
            } else {
                false
            }
        });
        let scene_points = match a.exclude {
            Some(id) => a
                .nav
                .points()
                .positions
                .iter()
                .zip(&a.nav.points().objects)
                .filter(|(_, o)| **o != id.0)
                .map(|(p, _)| *p)
                .collect(),
            None => a.nav.points().positions.clone(),
        };
        let motion = MotionPlan {
            start: a.start.clone(),
            labels: t.labels,
            pelvis: t.pelvis,
            headings: t.headings,
            hands: t.hands,
            finger_holds: a.holds,
            scene_points,
            floor_y: a.nav.map().floor(),
            seed: c.seed,
            guidance: c.guidance.clone(),
        };
        TaskPlan {
            task: a.task.clone(),
            route: a.route,
            key_points: a.key_points,
            motion,
            spans: t.spans,
            walks: t.walks,
            pick: a.pick,
            place: a.place,
            object: a.object,
            final_pelvis: a.final_pelvis,
            root_correction: c.root_correction,
            scene: a.scene.filter(|_| c.scene_guidance),
            planning_ms: a.started.elapsed().as_secs_f64() * 1e3,
        }
    }

    fn grasp(
        &self,
        object: &GraspObject,
        pose: ObjectPose,
        around: &GraspSurroundings<'_>,
        hand: Option<Hand>,
        seed: u64,
    ) -> Result<GraspOutcome, TaskFailure> {
        let GraspSurroundings { env, cloud, floor, standing } = *around;
        let context = context_points(cloud, pose.position, floor);
        let req = GraspRequest {
            object,
            pose,
            scene: env,
            scene_points: &context,
            floor,
            hand,
            candidates: self.config.grasp_candidates,
            seed,
            standing,
        };
        let body = BodyModel::canonical();
        let outcome = match &self.sgap {
            Some(model) => grasp_with_model(model, body, &req)
                .or_else(|_| grasp_with_optimizer(body, &req, &self.config.optimizer)),
            None => grasp_with_optimizer(body, &req, &self.config.optimizer),
        };
        outcome.map_err(|e| TaskFailure::NoGrasp(e.to_string()))
    }
}

/// The scene a grasp is planned in: its distance field, its points without the handled object,
/// the floor height and where the character can stand.
#[derive(Clone, Copy)]
struct GraspSurroundings<'a> {
    env: &'a SceneSdf,
    cloud: &'a [Vec3],
    floor: f32,
    standing: &'a StandingFloor<'a>,
}

/// What every task kind's plan starts from.
#[derive(Clone, Copy)]
struct Draft<'a> {
    task: &'a Task,
    start: &'a Pose,
    nav: &'a NavScene,
    started: Instant,
    /// The character's floor position, the floor height and the walking pelvis height.
    here: Vec2,
    floor: f32,
    walk_height: f32,
}

impl<'a> Draft<'a> {
    /// A task for a character standing in `start` on `nav`, planned from `started`.
    fn new(task: &'a Task, start: &'a Pose, nav: &'a NavScene, started: Instant) -> Self {
        let floor = nav.map().floor();
        let here = Vec2::new(start.root_translation.x, start.root_translation.z);
        Self { task, start, nav, started, here, floor, walk_height: floor + WALK_PELVIS_HEIGHT }
    }

    /// The route's key points so far: where the character stands.
    fn key_points(&self) -> Vec<KeyPoint> {
        vec![KeyPoint { position: self.here, height: None }]
    }

    /// An empty timeline whose first walk may start by turning on the spot.
    fn timeline(&self, c: &TaskPlannerConfig) -> Timeline {
        let heading = heading_of(self.start.local_rotations[PELVIS]);
        let turn =
            TurnFirst { heading, above: c.turn_on_spot_above_deg.to_radians(), half_turn_frames: c.half_turn_frames };
        Timeline { turn_first: Some(turn), ..Timeline::default() }
    }

    /// A plan without an object: no grasps, no holds, no scene field.
    fn args(self, t: Timeline, route: Option<Route>, key_points: Vec<KeyPoint>, final_pelvis: Vec3) -> FinishArgs<'a> {
        FinishArgs {
            task: self.task,
            start: self.start,
            nav: self.nav,
            t,
            route,
            key_points,
            pick: None,
            place: None,
            object: None,
            holds: Vec::new(),
            exclude: None,
            scene: None,
            final_pelvis,
            started: self.started,
        }
    }
}

struct FinishArgs<'a> {
    task: &'a Task,
    start: &'a Pose,
    nav: &'a NavScene,
    t: Timeline,
    route: Option<Route>,
    key_points: Vec<KeyPoint>,
    pick: Option<GraspOutcome>,
    place: Option<GraspOutcome>,
    object: Option<ObjectTrackRule>,
    holds: Vec<FingerHold>,
    exclude: Option<ObjectId>,
    scene: Option<Arc<SceneSdf>>,
    final_pelvis: Vec3,
    started: Instant,
}
