//! Locomotion along arbitrary floor paths, made from real walking: gait cycles cut from the walk
//! frames of the real clips are replayed on a gait clock, bent along the requested polyline, re-timed
//! for the requested speed, and stood on the floor by leg inverse kinematics.
//!
//! How a clip is made ([`synthesize_path`]):
//! - **Body track.** Start idle, turn in place to the path direction, walk the path (speed eased up
//!   from rest and braked to a stop at the end, slowed in sharp corners), turn in place to the end
//!   heading, step the feet together, end idle. The pelvis' floor point follows the polyline with its
//!   corners rounded over 0.2 m; the heading follows the path tangent with a look-ahead, so the body
//!   turns before a corner.
//! - **Gait clock.** A phase in gait cycles advances with the cadence: the source cadence scaled by
//!   `sqrt(speed / source speed)` within [`CADENCE_RANGE`] (stride takes the rest of the change). In a
//!   turn in place the clock runs at a stepping cadence, so turning is small alternating steps.
//! - **Body pose.** Every joint's local rotation and the pelvis' sway, bob and surge come from the
//!   source cycle at the clock's phase, blended with a real standing pose by a walk weight that follows
//!   the speed (standing at rest, about a third of the gait while stepping in place).
//! - **Feet.** The source cycle's contact phases (detected from ankle height and speed) give each
//!   foot's touch-downs and lift-offs on the clock. Every contact gets one floor position: where the
//!   source puts that foot relative to the body at mid-contact, placed around the synthesized body at
//!   that time (the standing pose's stance at the start and the end). The ankle is pinned there for the
//!   whole contact, with the foot flat and turned to the plant's yaw; between contacts the foot swings
//!   from plant to plant (minimum-jerk along the floor, lifted 5-13 cm by the step length). Both legs
//!   are solved by two-bone IK every frame, the knee pole in front of the foot; the pelvis is lowered
//!   (smoothly) where a target would otherwise be out of reach, so pinned feet never slide.

use std::f32::consts::PI;

use bevy::math::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::corpus::CorpusClip;
use crate::corpus::interaction::{InteractionError, Locomotion, WalkRequest};
use crate::motion::runs::{close_gaps, drop_short_runs};
use crate::motion::{ActionLabel, FPS, MotionClip};
use crate::skeleton::ik::{TwoBoneChain, set_world_rotation, solve_leg_hinge_within_limits};
use crate::skeleton::limits::joint_limits;
use crate::skeleton::rotation::{heading_of, wrap_angle};
use crate::skeleton::{
    HEAD, Hand, JOINT_COUNT, LEFT_ANKLE, LEFT_FOOT, LEFT_HIP, LEFT_KNEE, LEFT_SHOULDER, LEFT_WRIST, PELVIS, Pose,
    RIGHT_ANKLE, RIGHT_FOOT, RIGHT_HIP, RIGHT_KNEE, RIGHT_SHOULDER, RIGHT_WRIST, Skeleton,
};

/// Requested cruise speeds outside this range are rejected (m/s); the corpus uses 0.6..1.6.
pub const SPEED_RANGE: (f32, f32) = (0.2, 2.5);
/// Longest path a request may ask for (m), and most idle frames at either end: bounds the clip size.
pub const MAX_PATH_LENGTH: f32 = 500.0;
/// Most idle frames a request may ask for at either end (5 minutes at 30 fps).
pub const MAX_IDLE_FRAMES: usize = 30 * 60 * 5;
/// Cadence relative to the source cycle's, as speed changes (stride length takes the rest).
pub const CADENCE_RANGE: (f32, f32) = (0.72, 1.15);
/// Cadence of stepping turns in place, relative to the source cycle's.
const TURN_CADENCE: f32 = 1.15;
/// Mean body yaw rate of a turn in place (rad/s); each foot turns about 40 degrees per step.
const TURN_RATE: f32 = 0.8;
/// Accelerating from rest and braking to a stop (m/s^2).
const ACCELERATION: f32 = 1.1;
const DECELERATION: f32 = 0.9;
/// The body's heading may not turn faster than this while walking (rad/s): sharp corners slow down.
const MAX_WALK_TURN_RATE: f32 = 1.8;
/// Half-width of the corner rounding of the pelvis path (m).
const CORNER_ROUNDING: f32 = 0.2;
/// Look-ahead and look-behind of the heading along the path (m).
const HEADING_AHEAD: f32 = 0.45;
const HEADING_BEHIND: f32 = 0.1;
/// Source foot contact: ankle slower than this (m/s) and within this of its lowest height (m).
const CONTACT_SPEED: f32 = 0.45;
const CONTACT_HEIGHT: f32 = 0.06;
/// A source walk run must have this many frames; a gait cycle lasts between these (frames).
const MIN_WALK_RUN: usize = 30;
const CYCLE_FRAMES: (usize, usize) = (18, 54);
/// Feet this close (m, rad) count as the same plant: no step is taken between them.
const SAME_PLANT_DISTANCE: f32 = 0.025;
const SAME_PLANT_YAW: f32 = 0.1;
/// Swing lift of the ankle: base plus per metre of step, capped (m).
const SWING_LIFT_BASE: f32 = 0.05;
const SWING_LIFT_PER_METRE: f32 = 0.1;
const SWING_LIFT_MAX: f32 = 0.13;
/// Legs are kept at most this share of their length from hip to ankle (a little knee bend).
const MAX_LEG_EXTENSION: f32 = 0.985;
/// The pelvis is lowered at most this far for reach (m); a leg that still cannot reach stays straight
/// and its foot short of the plant (rare first steps), rather than the body crouching.
const MAX_PELVIS_DROP: f32 = 0.1;
/// The walk weight of a turn in place (share of the gait's upper-body motion).
const TURN_WEIGHT: f32 = 0.3;
/// Frames the walk weight is smoothed over (half-width) and frames of stillness after the last step.
const WEIGHT_SMOOTHING: usize = 9;
const SETTLE_FRAMES: usize = 8;

/// Why a library could not be built or a path not synthesized.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LocomotionError {
    /// None of the clips (count given) has a usable walking gait cycle.
    #[error("no usable walking gait cycle in the {0} clips given")]
    NoGaitCycles(usize),
    /// None of the clips has a real standing pose.
    #[error("no real standing pose in the clips given")]
    NoStandingPose,
    /// The path has fewer than two points (count given).
    #[error("a path needs at least two points, got {0}")]
    TooFewPoints(usize),
    /// A request value (named) is NaN or infinite.
    #[error("the request's {0} is not finite")]
    NonFinite(&'static str),
    /// The cruise speed (m/s) is outside [`SPEED_RANGE`].
    #[error("speed {0} m/s is outside {lo}..={hi} m/s", lo = SPEED_RANGE.0, hi = SPEED_RANGE.1)]
    BadSpeed(f32),
    /// The path (length in m) is longer than [`MAX_PATH_LENGTH`].
    #[error("the path is {0:.1} m long; at most {MAX_PATH_LENGTH} m")]
    PathTooLong(f32),
    /// More idle frames than [`MAX_IDLE_FRAMES`] at one end (the larger count given).
    #[error("{0} idle frames requested; at most {MAX_IDLE_FRAMES}")]
    TooManyIdleFrames(usize),
    /// Synthesis produced a clip with non-finite values.
    #[error("the synthesized clip is not finite")]
    NonFiniteResult,
}

/// A walk to synthesize: the pelvis follows `points` (x, z on the floor) from rest to rest.
#[derive(Clone, Debug, PartialEq)]
pub struct PathRequest {
    /// Floor polyline (x, z) the pelvis follows, at least 2 points.
    pub points: Vec<Vec2>,
    /// Cruise speed (m/s), typically 0.6..1.6.
    pub speed: f32,
    /// Heading at the start (rad, 0 faces +Z, [`heading_of`]); the body turns in place to the path
    /// direction first when it differs.
    pub start_heading: Option<f32>,
    /// Heading to turn to in place at the end.
    pub end_heading: Option<f32>,
    /// Standing frames before the motion starts (at least one is always made).
    pub start_idle_frames: usize,
    /// Standing frames after the feet have come together and settled.
    pub end_idle_frames: usize,
}

/// Where a foot stands relative to the body's floor frame: (lateral +x, forward +z) and yaw.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FootOffset {
    offset: Vec2,
    yaw: f32,
}

/// Consecutive gait cycles (left heel strike to left heel strike) of one real walk.
#[derive(Clone, Debug)]
struct Gait {
    /// The real clip it comes from (for test messages and debugging).
    #[cfg_attr(not(test), allow(dead_code))]
    name: String,
    /// `frames x JOINT_COUNT` local rotations; the pelvis' relative to its cycle's walking direction.
    rotations: Vec<Quat>,
    /// Pelvis (lateral, height above the floor, surge) relative to its cycle's chord.
    pelvis: Vec<Vec3>,
    /// Frame index of each cycle's start, and of the last cycle's end (cycles + 1 entries).
    cycle_starts: Vec<usize>,
    /// Per foot (left, right): touch-down phase in [0, 1) and duty (share of the cycle in contact).
    contact: [(f32, f32); 2],
    /// Phases just before a lift-off with both feet down, where the clock may start.
    start_phases: Vec<f32>,
    speed: f32,
    cycle_seconds: f32,
    stance: [FootOffset; 2],
    /// Mean peak ankle lift in swing (m).
    lift: f32,
    /// From the first frame to the last, per joint and for the pelvis: eases loops back to the start.
    wrap_rotations: Vec<Quat>,
    wrap_pelvis: Vec3,
}

impl Gait {
    fn cycles(&self) -> usize {
        self.cycle_starts.len() - 1
    }

    /// The source pose at clock phase `phase` (cycles; the gait loops): local rotations into `out`,
    /// the pelvis offset returned.
    fn sample(&self, phase: f32, out: &mut [Quat]) -> Vec3 {
        let k = self.cycles();
        let whole = phase.max(0.0).floor();
        let u = phase.max(0.0) - whole;
        let c = (whole as usize) % k;
        let (a, b) = (self.cycle_starts[c], self.cycle_starts[c + 1]);
        let x = a as f32 + u * (b - a) as f32;
        let i = (x.floor() as usize).min(b - 1);
        let t = x - i as f32;
        let r0 = &self.rotations[i * JOINT_COUNT..(i + 1) * JOINT_COUNT];
        let r1 = &self.rotations[(i + 1) * JOINT_COUNT..(i + 2) * JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            out[j] = r0[j].slerp(r1[j], t);
        }
        let mut pelvis = self.pelvis[i].lerp(self.pelvis[i + 1], t);
        // After looping from the last cycle back to the first, start from where the last one ended.
        const WRAP_BLEND: f32 = 0.35;
        if c == 0 && whole >= 1.0 && u < WRAP_BLEND {
            let k = 1.0 - ease(u / WRAP_BLEND);
            for j in 0..JOINT_COUNT {
                out[j] = out[j].slerp((self.wrap_rotations[j] * out[j]).normalize(), k);
            }
            pelvis += self.wrap_pelvis * k;
        }
        for q in out.iter_mut() {
            *q = q.normalize();
        }
        pelvis
    }

    fn in_contact(&self, side: usize, phase: f32) -> bool {
        let (td, duty) = self.contact[side];
        (phase - td).rem_euclid(1.0) < duty
    }
}

/// A real standing pose at the origin facing +Z, and where its feet stand.
#[derive(Clone, Debug)]
struct StandingPose {
    pose: Pose,
    feet: [FootOffset; 2],
}

/// Gait cycles and standing poses cut from real clips.
#[derive(Clone, Debug)]
pub struct LocomotionLibrary {
    gaits: Vec<Gait>,
    standing: Vec<StandingPose>,
    skeleton: Skeleton,
    /// Height of a flat foot's ankle joint above the floor (the rest pose's).
    ankle_height: f32,
}

impl LocomotionLibrary {
    /// Cuts gait cycles from the walk-labelled frames and standing poses from the idle-labelled frames
    /// of `clips`.
    pub fn from_clips(clips: &[CorpusClip]) -> Result<Self, LocomotionError> {
        let skeleton = Skeleton::canonical();
        let ankle_height = skeleton.rest_positions()[LEFT_ANKLE].y;
        let mut gaits = Vec::new();
        let mut standing = Vec::new();
        for c in clips {
            let clip = &c.clip;
            if clip.validate().is_err() || clip.frame_count() < 2 {
                continue;
            }
            let world = ClipWorld::new(clip, &skeleton);
            gaits_of_clip(clip, &world, ankle_height, &mut gaits);
            standing_poses_of_clip(clip, &world, ankle_height, &mut standing);
        }
        if gaits.is_empty() {
            return Err(LocomotionError::NoGaitCycles(clips.len()));
        }
        if standing.is_empty() {
            return Err(LocomotionError::NoStandingPose);
        }
        // Keep the standing poses few and spread over the clips.
        const MAX_STANDING: usize = 64;
        if standing.len() > MAX_STANDING {
            let step = standing.len() as f32 / MAX_STANDING as f32;
            standing = (0..MAX_STANDING).map(|i| standing[(i as f32 * step) as usize].clone()).collect();
        }
        Ok(Self { gaits, standing, skeleton, ankle_height })
    }

    /// A real standing pose, at the origin facing +Z (feet on the floor).
    pub fn idle_pose(&self, rng: &mut impl Rng) -> Pose {
        self.standing[rng.random_range(0..self.standing.len())].pose.clone()
    }

    /// Number of gait cycles in the library.
    pub fn cycle_count(&self) -> usize {
        self.gaits.iter().map(Gait::cycles).sum()
    }

    /// Number of standing poses in the library.
    pub fn standing_pose_count(&self) -> usize {
        self.standing.len()
    }

    /// Speeds of the source walks (m/s), one per run of consecutive cycles.
    pub fn source_speeds(&self) -> Vec<f32> {
        self.gaits.iter().map(|g| g.speed).collect()
    }
}

impl Locomotion for LocomotionLibrary {
    fn idle_pose(&self, rng: &mut ChaCha8Rng) -> Pose {
        LocomotionLibrary::idle_pose(self, rng)
    }

    fn walk(&self, req: &WalkRequest, rng: &mut ChaCha8Rng) -> Result<MotionClip, InteractionError> {
        let req = PathRequest {
            points: req.points.clone(),
            speed: req.speed,
            start_heading: req.start_heading,
            end_heading: req.end_heading,
            start_idle_frames: req.start_idle_frames,
            end_idle_frames: req.end_idle_frames,
        };
        synthesize_path(self, &req, rng).map_err(|e| InteractionError::Locomotion(e.to_string()))
    }
}

// ---- the source clips ----------------------------------------------------------------------------

/// World joint positions and rotations of every frame of a clip.
struct ClipWorld {
    positions: Vec<Vec3>,
    rotations: Vec<Quat>,
}

impl ClipWorld {
    fn new(clip: &MotionClip, skeleton: &Skeleton) -> Self {
        let n = clip.frame_count();
        let mut positions = vec![Vec3::ZERO; n * JOINT_COUNT];
        let mut rotations = vec![Quat::IDENTITY; n * JOINT_COUNT];
        for f in 0..n {
            let r = f * JOINT_COUNT..(f + 1) * JOINT_COUNT;
            skeleton.forward_kinematics_into(&clip.pose(f), &mut positions[r.clone()], &mut rotations[r]);
        }
        Self { positions, rotations }
    }

    fn at(&self, f: usize, j: usize) -> Vec3 {
        self.positions[f * JOINT_COUNT + j]
    }

    fn rot(&self, f: usize, j: usize) -> Quat {
        self.rotations[f * JOINT_COUNT + j]
    }
}

fn planar(v: Vec3) -> Vec2 {
    Vec2::new(v.x, v.z)
}

fn yaw(h: f32) -> Quat {
    Quat::from_rotation_y(h)
}

/// Heading (0 faces +Z) of a floor direction (x, z).
fn direction_heading(d: Vec2) -> f32 {
    d.x.atan2(d.y)
}

/// `v` (lateral x, forward z) in a body frame with heading `h`, on the floor.
fn rotate_floor(v: Vec2, h: f32) -> Vec2 {
    planar(yaw(h) * Vec3::new(v.x, 0.0, v.y))
}

/// Minimum-jerk ease 0 -> 1.
fn ease(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (t * (6.0 * t - 15.0) + 10.0)
}

fn median(mut v: Vec<f32>) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    Some(v[v.len() / 2])
}

fn mean(v: &[f32]) -> Option<f32> {
    (!v.is_empty()).then(|| v.iter().sum::<f32>() / v.len() as f32)
}

fn gaits_of_clip(clip: &MotionClip, world: &ClipWorld, ankle_height: f32, out: &mut Vec<Gait>) {
    let n = clip.frame_count();
    let mut f = 0;
    while f < n {
        if clip.labels[f] != ActionLabel::Walk {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && clip.labels[f] == ActionLabel::Walk {
            f += 1;
        }
        if f - start >= MIN_WALK_RUN {
            gaits_of_run(clip, world, start..f, ankle_height, out);
        }
    }
}

/// Per-frame foot contact of a walk run (frames relative to the run).
fn contacts_of_run(world: &ClipWorld, range: &std::ops::Range<usize>, ankle: usize) -> Vec<bool> {
    let frames = range.len();
    let at = |f: usize| world.at(range.start + f, ankle);
    // The floor under the foot drifts over a take: the lowest height within about a cycle.
    const FLOOR_WINDOW: usize = 25;
    let mut contact: Vec<bool> = (0..frames)
        .map(|f| {
            let low = (f.saturating_sub(FLOOR_WINDOW)..(f + FLOOR_WINDOW + 1).min(frames))
                .map(|x| at(x).y)
                .fold(f32::INFINITY, f32::min);
            let (a, b) = (f.saturating_sub(1), (f + 1).min(frames - 1));
            let speed = planar(at(b) - at(a)).length() / ((b - a).max(1) as f32 / FPS);
            speed < CONTACT_SPEED && at(f).y < low + CONTACT_HEIGHT
        })
        .collect();
    close_gaps(&mut contact, 2);
    drop_short_runs(&mut contact, 4);
    // The speed test misses the heel's landing and the toe's push-off (the ankle still rolls): widen
    // each contact by that, which restores the double support of walking.
    let mut widened = contact.clone();
    for f in 0..frames {
        if contact[f] {
            widened[f.saturating_sub(CONTACT_WIDEN)..(f + CONTACT_WIDEN + 1).min(frames)].fill(true);
        }
    }
    widened
}

/// The joints below the hips; the others may not move more than [`MAX_SOURCE_STEP`] per frame in a
/// source walk (m).
const LEG_JOINTS: [usize; 6] = [LEFT_KNEE, RIGHT_KNEE, LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT];
const MAX_SOURCE_STEP: f32 = 0.14;

/// Frames each detected source contact is widened by at both ends.
const CONTACT_WIDEN: usize = 2;

/// One cycle of a run: frames (relative to the run) of its start (left touch-down), left lift-off,
/// right touch-down and right lift-off, and its end (the next left touch-down).
#[derive(Clone, Copy, Debug)]
struct CycleEvents {
    start: usize,
    left_off: usize,
    right_on: usize,
    right_off: usize,
    end: usize,
}

fn gaits_of_run(
    clip: &MotionClip,
    world: &ClipWorld,
    range: std::ops::Range<usize>,
    ankle_height: f32,
    out: &mut Vec<Gait>,
) {
    let frames = range.len();
    let left = contacts_of_run(world, &range, LEFT_ANKLE);
    let right = contacts_of_run(world, &range, RIGHT_ANKLE);
    let rises = |c: &[bool]| (1..frames).filter(|&f| c[f] && !c[f - 1]).collect::<Vec<_>>();
    let falls = |c: &[bool]| (1..frames).filter(|&f| !c[f] && c[f - 1]).collect::<Vec<_>>();
    let (left_on, left_off, right_on, right_off) = (rises(&left), falls(&left), rises(&right), falls(&right));
    let first_in = |v: &[usize], a: usize, b: usize| v.iter().copied().find(|&x| x > a && x < b);
    let mut cycles: Vec<CycleEvents> = Vec::new();
    for w in left_on.windows(2) {
        let (start, end) = (w[0], w[1]);
        if !(CYCLE_FRAMES.0..=CYCLE_FRAMES.1).contains(&(end - start)) {
            continue;
        }
        let Some(lo) = first_in(&left_off, start, end) else { continue };
        let Some(ro) = first_in(&right_on, start, end) else { continue };
        let Some(roff) = first_in(&right_off, ro, ro + (end - start)) else { continue };
        // One step each: a second right touch-down inside the cycle is a detection glitch.
        if right_on.iter().filter(|&&x| x > start && x < end).count() != 1 {
            continue;
        }
        let chord = planar(world.at(range.start + end, PELVIS) - world.at(range.start + start, PELVIS));
        let speed = chord.length() / ((end - start) as f32 / FPS);
        if !(0.45..2.3).contains(&speed) {
            continue;
        }
        cycles.push(CycleEvents { start, left_off: lo, right_on: ro, right_off: roff, end });
    }
    // Consecutive cycles form one gait.
    let mut group: Vec<CycleEvents> = Vec::new();
    for c in cycles {
        if group.last().is_some_and(|g| g.end != c.start) {
            if let Some(g) = gait_of_cycles(clip, world, &range, &group, ankle_height) {
                out.push(g);
            }
            group.clear();
        }
        group.push(c);
    }
    if let Some(g) = gait_of_cycles(clip, world, &range, &group, ankle_height) {
        out.push(g);
    }
}

fn gait_of_cycles(
    clip: &MotionClip,
    world: &ClipWorld,
    range: &std::ops::Range<usize>,
    cycles: &[CycleEvents],
    ankle_height: f32,
) -> Option<Gait> {
    let (first, last) = (cycles.first()?, cycles.last()?);
    let g = |f: usize| range.start + f; // run frame -> clip frame
    // Capture glitches: a joint above the knees jumping between frames rules the walk out.
    let glitch = (g(first.start) + 1..=g(last.end)).any(|f| {
        (0..JOINT_COUNT)
            .filter(|j| !LEG_JOINTS.contains(j))
            .any(|j| world.at(f, j).distance(world.at(f - 1, j)) > MAX_SOURCE_STEP)
    });
    if glitch {
        return None;
    }
    let pelvis_floor = |f: usize| planar(world.at(g(f), PELVIS));
    // The floor: where the ankles are in mid-contact.
    let mut contact_heights = Vec::new();
    for c in cycles {
        contact_heights.push(world.at(g((c.start + c.left_off) / 2), LEFT_ANKLE).y);
        contact_heights.push(world.at(g((c.right_on + c.right_off) / 2), RIGHT_ANKLE).y);
    }
    let floor_shift = median(contact_heights)? - ankle_height;
    // The cycle frame of run frame `f` of cycle `c`: chord point and heading.
    let chord = |c: &CycleEvents, f: usize| {
        let (a, b) = (pelvis_floor(c.start), pelvis_floor(c.end));
        let u = (f as f32 - c.start as f32) / (c.end - c.start) as f32;
        (a.lerp(b, u), direction_heading(b - a))
    };
    let mut rotations = Vec::new();
    let mut pelvis = Vec::new();
    let mut cycle_starts = Vec::new();
    for (k, c) in cycles.iter().enumerate() {
        cycle_starts.push(c.start - first.start);
        let end = if k + 1 == cycles.len() { c.end + 1 } else { c.end };
        for f in c.start..end {
            let (base, h) = chord(c, f);
            let inv = yaw(-h);
            let p = world.at(g(f), PELVIS);
            let rel = inv * Vec3::new(p.x - base.x, 0.0, p.z - base.y);
            pelvis.push(Vec3::new(rel.x, p.y - floor_shift, rel.z));
            let local = clip.rotations(g(f));
            rotations.extend_from_slice(local);
            let i = rotations.len() - JOINT_COUNT;
            rotations[i + PELVIS] = (inv * local[PELVIS]).normalize();
        }
    }
    cycle_starts.push(last.end - first.start);
    // Contact phases, stance offsets and swing lift, averaged over the cycles.
    let mut left_duty = Vec::new();
    let mut right_on = Vec::new();
    let mut right_duty = Vec::new();
    let mut stance: [Vec<(Vec2, f32)>; 2] = [Vec::new(), Vec::new()];
    let mut lifts = Vec::new();
    for c in cycles {
        let len = (c.end - c.start) as f32;
        left_duty.push((c.left_off - c.start) as f32 / len);
        right_on.push((c.right_on - c.start) as f32 / len);
        right_duty.push((c.right_off - c.right_on) as f32 / len);
        for (side, ankle, on, off) in [(0, LEFT_ANKLE, c.start, c.left_off), (1, RIGHT_ANKLE, c.right_on, c.right_off)]
        {
            let mid = (on + off) / 2;
            let (base, h) = chord(c, mid);
            let a = world.at(g(mid), ankle);
            let offset = planar(yaw(-h) * Vec3::new(a.x - base.x, 0.0, a.z - base.y));
            let foot_yaw = wrap_angle(heading_of(world.rot(g(mid), ankle)) - h);
            stance[side].push((offset, foot_yaw));
            // Swing after this contact: up to the next touch-down of the same foot, within the run.
            let swing_end = (off + (c.end - c.start) / 2).min(range.len() - 1);
            let peak = (off..=swing_end).map(|f| world.at(g(f), ankle).y).fold(f32::NEG_INFINITY, f32::max);
            lifts.push(peak - a.y);
        }
    }
    let contact = [(0.0, mean(&left_duty)?), (mean(&right_on)?, mean(&right_duty)?)];
    if !contact.iter().all(|&(_, d)| (0.4..0.85).contains(&d)) || !(0.3..0.7).contains(&contact[1].0) {
        return None;
    }
    let stance = [0, 1].map(|s| {
        let n = stance[s].len().max(1) as f32;
        let offset = stance[s].iter().map(|x| x.0).sum::<Vec2>() / n;
        let foot_yaw = (stance[s].iter().map(|x| x.1).sum::<f32>() / n).clamp(-0.35, 0.35);
        FootOffset { offset, yaw: foot_yaw }
    });
    // Both sides must stand where a walker stands: left foot left of the body, right foot right.
    if !(stance[0].offset.x > 0.02 && stance[1].offset.x < -0.02) {
        return None;
    }
    let seconds = (last.end - first.start) as f32 / FPS;
    let distance: f32 = cycles.iter().map(|c| pelvis_floor(c.end).distance(pelvis_floor(c.start))).sum();
    let frames = pelvis.len();
    let wrap_rotations = (0..JOINT_COUNT)
        .map(|j| (rotations[(frames - 1) * JOINT_COUNT + j] * rotations[j].inverse()).normalize())
        .collect();
    let mut gait = Gait {
        name: clip.name.clone(),
        rotations,
        wrap_pelvis: pelvis[frames - 1] - pelvis[0],
        pelvis,
        cycle_starts,
        contact,
        start_phases: Vec::new(),
        speed: distance / seconds,
        cycle_seconds: seconds / cycles.len() as f32,
        stance,
        lift: mean(&lifts)?.clamp(0.06, 0.2),
        wrap_rotations,
    };
    // The clock starts just before a lift-off, with both feet down.
    for side in 0..2 {
        let (td, duty) = gait.contact[side];
        let phase = (td + duty - 0.04).rem_euclid(1.0);
        if gait.in_contact(0, phase) && gait.in_contact(1, phase) {
            gait.start_phases.push(phase);
        }
    }
    (!gait.start_phases.is_empty() && gait.rotations.iter().all(|q| q.is_finite())).then_some(gait)
}

/// Standing poses: idle frames with both feet still, the body upright and the hands down.
fn standing_poses_of_clip(clip: &MotionClip, world: &ClipWorld, ankle_height: f32, out: &mut Vec<StandingPose>) {
    let n = clip.frame_count();
    const STILL_HALF: usize = 4;
    const EVERY: usize = 12;
    let mut last_taken: Option<usize> = None;
    for f in STILL_HALF..n.saturating_sub(STILL_HALF) {
        if clip.labels[f] != ActionLabel::Idle || last_taken.is_some_and(|l| f < l + EVERY) {
            continue;
        }
        let window = f - STILL_HALF..=f + STILL_HALF;
        if !window.clone().all(|x| clip.labels[x] == ActionLabel::Idle) {
            continue;
        }
        let still = [LEFT_ANKLE, RIGHT_ANKLE, PELVIS].iter().all(|&j| {
            let d = world.at(f + STILL_HALF, j) - world.at(f - STILL_HALF, j);
            d.length() < 0.04
        });
        let la = world.at(f, LEFT_ANKLE);
        let ra = world.at(f, RIGHT_ANKLE);
        let p = world.at(f, PELVIS);
        let low = la.y.min(ra.y);
        let upright = world.at(f, HEAD).y - p.y > 0.55 && p.y - low > 0.72;
        let hands_down = [(LEFT_WRIST, LEFT_SHOULDER), (RIGHT_WRIST, RIGHT_SHOULDER)]
            .iter()
            .all(|&(w, s)| world.at(f, w).y < world.at(f, s).y - 0.25);
        let feet_level = (la.y - ra.y).abs() < 0.03;
        let h = heading_of(clip.rotations(f)[PELVIS]);
        let inv = yaw(-h);
        let feet = [la, ra].map(|a| inv * Vec3::new(a.x - p.x, 0.0, a.z - p.z));
        let stance_ok = feet[0].x > 0.03 && feet[1].x < -0.03 && (feet[0].x - feet[1].x) < 0.45;
        let stride_ok = (feet[0].z - feet[1].z).abs() < 0.3;
        if !(still && upright && hands_down && feet_level && stance_ok && stride_ok) {
            continue;
        }
        let mut pose = clip.pose(f);
        pose.root_translation = Vec3::new(0.0, p.y - (low - ankle_height), 0.0);
        pose.local_rotations[PELVIS] = (inv * pose.local_rotations[PELVIS]).normalize();
        let yaws = [LEFT_ANKLE, RIGHT_ANKLE].map(|a| wrap_angle(heading_of(world.rot(f, a)) - h).clamp(-0.5, 0.5));
        out.push(StandingPose {
            pose,
            feet: [0, 1].map(|s| FootOffset { offset: Vec2::new(feet[s].x, feet[s].z), yaw: yaws[s] }),
        });
        last_taken = Some(f);
    }
}

// ---- the path ------------------------------------------------------------------------------------

/// A polyline parameterized by arc length, with corners rounded.
struct FloorPath {
    points: Vec<Vec2>,
    /// Arc length at each point.
    lengths: Vec<f32>,
}

impl FloorPath {
    fn new(points: &[Vec2]) -> Self {
        let mut kept: Vec<Vec2> = Vec::with_capacity(points.len());
        for &p in points {
            if kept.last().is_none_or(|l: &Vec2| l.distance(p) > 1e-4) {
                kept.push(p);
            }
        }
        let mut lengths = vec![0.0];
        for w in kept.windows(2) {
            lengths.push(lengths.last().unwrap_or(&0.0) + w[0].distance(w[1]));
        }
        Self { points: kept, lengths }
    }

    fn length(&self) -> f32 {
        *self.lengths.last().unwrap_or(&0.0)
    }

    /// The polyline point at arc length `s` (clamped).
    fn raw(&self, s: f32) -> Vec2 {
        let total = self.length();
        if self.points.len() < 2 || total <= 0.0 {
            return self.points.first().copied().unwrap_or(Vec2::ZERO);
        }
        let s = s.clamp(0.0, total);
        let i = self.lengths.partition_point(|&l| l <= s).clamp(1, self.points.len() - 1);
        let (a, b) = (self.lengths[i - 1], self.lengths[i]);
        self.points[i - 1].lerp(self.points[i], ((s - a) / (b - a).max(1e-9)).clamp(0.0, 1.0))
    }

    /// The rounded path: the polyline averaged over +-[`CORNER_ROUNDING`] of arc length, the window
    /// shrinking at the ends so the path starts and ends exactly at the polyline's ends.
    fn at(&self, s: f32) -> Vec2 {
        let total = self.length();
        let s = s.clamp(0.0, total);
        let half = CORNER_ROUNDING.min(s).min(total - s);
        if half < 1e-4 {
            return self.raw(s);
        }
        const SAMPLES: usize = 8;
        let mut sum = Vec2::ZERO;
        for k in 0..=2 * SAMPLES {
            sum += self.raw(s - half + half * k as f32 / SAMPLES as f32);
        }
        sum / (2 * SAMPLES + 1) as f32
    }

    /// Walking heading at arc length `s`: towards a point ahead, from a point a little behind.
    fn heading(&self, s: f32) -> f32 {
        let total = self.length();
        let ahead = (s + HEADING_AHEAD).min(total);
        let behind = (s - HEADING_BEHIND).max(0.0).min((ahead - 0.05).max(0.0));
        let d = self.at(ahead) - self.at(behind);
        if d.length() > 1e-5 { direction_heading(d) } else { direction_heading(self.raw(total) - self.raw(0.0)) }
    }
}

// ---- the body track ------------------------------------------------------------------------------

/// Speed along the path (m/s) as a function of arc length.
#[derive(Clone, Debug, PartialEq)]
struct SpeedProfile {
    /// (arc length, speed), sorted by arc length; piecewise linear, constant beyond the ends.
    knots: Vec<(f32, f32)>,
}

impl SpeedProfile {
    fn constant(v: f32) -> Self {
        Self { knots: vec![(0.0, v)] }
    }

    fn at(&self, s: f32) -> f32 {
        let k = &self.knots;
        let i = k.partition_point(|&(x, _)| x <= s);
        if i == 0 {
            return k[0].1;
        }
        if i == k.len() {
            return k[k.len() - 1].1;
        }
        let (a, b) = (k[i - 1], k[i]);
        a.1 + (b.1 - a.1) * ((s - a.0) / (b.0 - a.0).max(1e-6))
    }
}

#[derive(Clone, Copy, Debug)]
struct BodyFrame {
    pos: Vec2,
    heading: f32,
    speed: f32,
    /// Walk weight before smoothing.
    weight: f32,
    turning: bool,
    label: ActionLabel,
}

/// Frames of a turn in place from `from` to `to` (radians, unwrapped), eased in and out.
fn turn_frames(pos: Vec2, from: f32, to: f32, out: &mut Vec<BodyFrame>) {
    let delta = wrap_angle(to - from);
    if delta.abs() < 0.05 {
        return;
    }
    // A linear turn with eased quarter-length ends: peak rate 4/3 of the mean.
    let seconds = delta.abs() / TURN_RATE;
    let n = ((seconds * FPS).ceil() as usize).max(8);
    let profile = |t: f32| {
        const R: f32 = 0.25;
        // Integral of a rate that ramps up over R, holds, ramps down over R; normalized to 1.
        let v = 1.0 / (1.0 - R);
        if t < R {
            v * R * 0.5 * ease_int(t / R)
        } else if t > 1.0 - R {
            1.0 - v * R * 0.5 * ease_int((1.0 - t) / R)
        } else {
            v * R * 0.5 + v * (t - R)
        }
    };
    for i in 1..=n {
        let t = i as f32 / n as f32;
        out.push(BodyFrame {
            pos,
            heading: from + delta * profile(t),
            speed: 0.0,
            weight: TURN_WEIGHT,
            turning: true,
            label: ActionLabel::Turn,
        });
    }
}

/// `2 * integral_0^x ease`, so that a rate ramp by `ease` over [0, 1] covers 1 at x = 1.
fn ease_int(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    // integral of 6t^5 - 15t^4 + 10t^3 = t^6 - 3t^5 + 2.5t^4; at 1: 0.5.
    2.0 * (x.powi(6) - 3.0 * x.powi(5) + 2.5 * x.powi(4))
}

/// Frames walking the path from rest to rest.
fn walk_frames(path: &FloorPath, profile: &SpeedProfile, out: &mut Vec<BodyFrame>) {
    let total = path.length();
    if total < 0.02 {
        return;
    }
    let dt = 1.0 / FPS;
    // Corner speed limit from the heading change over a metre of path.
    let corner_limit = |s: f32| {
        let turn = wrap_angle(path.heading((s + 0.5).min(total)) - path.heading((s - 0.5).max(0.0))).abs();
        (MAX_WALK_TURN_RATE / turn.max(1e-3)).max(0.45)
    };
    let mut arc = vec![0.0f32];
    let (mut s, mut v) = (0.0f32, 0.0f32);
    while total - s > 1e-4 && arc.len() < 200_000 {
        let brake = (2.0 * DECELERATION * (total - s)).sqrt();
        let target = profile.at(s).min(corner_limit(s)).min(brake);
        v = if target > v { (v + ACCELERATION * dt).min(target) } else { (v - 2.0 * DECELERATION * dt).max(target) };
        v = v.max(0.06);
        s = (s + v * dt).min(total);
        arc.push(s);
    }
    // Smooth the arc length over time (ends fixed) so acceleration changes gently.
    const HALF: usize = 4;
    let n = arc.len();
    let smooth: Vec<f32> = (0..n)
        .map(|f| {
            let h = HALF.min(f).min(n - 1 - f);
            arc[f - h..=f + h].iter().sum::<f32>() / (2 * h + 1) as f32
        })
        .collect();
    let cruise = profile.knots.iter().map(|k| k.1).fold(0.0f32, f32::max).max(0.3);
    for f in 1..n {
        let speed = (smooth[f] - smooth[f - 1]) * FPS;
        out.push(BodyFrame {
            pos: path.at(smooth[f]),
            heading: path.heading(smooth[f]),
            speed,
            weight: ease((speed / (0.7 * cruise)).clamp(0.0, 1.0)).max(TURN_WEIGHT * 0.5),
            turning: false,
            label: ActionLabel::Walk,
        });
    }
}

// ---- feet ----------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq)]
struct Plant {
    ankle: Vec2,
    yaw: f32,
}

impl Plant {
    fn same_as(&self, o: &Plant) -> bool {
        self.ankle.distance(o.ankle) < SAME_PLANT_DISTANCE && wrap_angle(self.yaw - o.yaw).abs() < SAME_PLANT_YAW
    }
}

/// One contact of a foot: touch-down and lift-off times (frames, fractional; infinite when open).
#[derive(Clone, Copy, Debug)]
struct Contact {
    on: f32,
    off: f32,
    plant: Plant,
}

/// Where a foot stands for a body frame and walk weight.
fn stance(body: &BodyFrame, standing: &FootOffset, gait: &FootOffset, w: f32) -> Plant {
    let offset = standing.offset.lerp(gait.offset, w);
    let foot_yaw = standing.yaw + (gait.yaw - standing.yaw) * w;
    Plant { ankle: body.pos + rotate_floor(offset, body.heading), yaw: body.heading + foot_yaw }
}

/// Largest heel rise about the ball of a stance foot (rad), and its largest change per frame.
const MAX_HEEL_ROLL: f32 = 0.8;
const HEEL_ROLL_RATE: f32 = 0.08;

/// Per frame and foot, the ankle's world target and rotation. Stance: the ankle pinned flat on its
/// plant; before a lift-off, once the hip has passed over the foot and the leg could not reach the flat
/// ankle, the heel rises about the pinned ball (as in a push-off) by as little as reaches. Swing: from
/// the lift-off state to the next flat plant, smoothstep along the way, lifted by the step length.
fn foot_targets(
    sk: &Skeleton,
    poses: &[Pose],
    feet: &[Vec<Contact>; 2],
    ankle_height: f32,
    reach: f32,
    max_lift: f32,
) -> Vec<[(Vec3, Quat); 2]> {
    let frames = poses.len();
    let mut targets = vec![[(Vec3::ZERO, Quat::IDENTITY); 2]; frames];
    for (s, (hip_joint, ball_joint)) in [(LEFT_HIP, LEFT_FOOT), (RIGHT_HIP, RIGHT_FOOT)].into_iter().enumerate() {
        let ball_offset = sk.offsets[ball_joint];
        let contacts = &feet[s];
        let flat = |c: &Contact| (Vec3::new(c.plant.ankle.x, ankle_height, c.plant.ankle.y), yaw(c.plant.yaw));
        let mut in_stance = vec![false; frames];
        // The state at each contact's last stance frame, where its swing starts.
        let mut lift_off: Vec<Option<(Vec3, Quat)>> = vec![None; contacts.len()];
        for (ci, c) in contacts.iter().enumerate() {
            let first = if c.on.is_finite() { (c.on.max(0.0).ceil() as usize).min(frames) } else { 0 };
            let end = if c.off.is_finite() { (c.off.max(0.0).ceil() as usize).min(frames) } else { frames };
            let (ankle, rot) = flat(c);
            let ball = ankle + rot * ball_offset;
            let forward = rot * Vec3::Z;
            let mut roll = 0.0f32;
            for f in first..end {
                let p = &poses[f];
                let hip = p.root_translation + p.local_rotations[PELVIS] * sk.offsets[hip_joint];
                if c.off.is_finite() && (ankle - hip).dot(forward) < 0.0 {
                    let cap = (roll + HEEL_ROLL_RATE).min(MAX_HEEL_ROLL);
                    let rolled = |r: f32| ball - rot * Quat::from_rotation_x(r) * ball_offset;
                    while roll < cap && rolled(roll).distance(hip) > reach {
                        roll = (roll + 0.01).min(cap);
                    }
                }
                let r = rot * Quat::from_rotation_x(roll);
                targets[f][s] = (ball - r * ball_offset, r);
                in_stance[f] = true;
                lift_off[ci] = Some(targets[f][s]);
            }
        }
        for f in (0..frames).filter(|&f| !in_stance[f]) {
            let t = f as f32;
            let Some(next) = contacts.iter().position(|c| t < c.on) else {
                targets[f][s] = contacts.last().map_or((Vec3::ZERO, Quat::IDENTITY), flat);
                continue;
            };
            let end = flat(&contacts[next]);
            let Some(prev) = next.checked_sub(1) else {
                targets[f][s] = end;
                continue;
            };
            let start = lift_off[prev].unwrap_or_else(|| flat(&contacts[prev]));
            let (off, on) = (contacts[prev].off, contacts[next].on);
            let u = ((t - off) / (on - off).max(1e-3)).clamp(0.0, 1.0);
            // Smoothstep along the floor: slow off and onto the floor, a lower peak than minimum jerk.
            let e = u * u * (3.0 - 2.0 * u);
            let step = planar(end.0 - start.0).length();
            let lift = (SWING_LIFT_BASE + SWING_LIFT_PER_METRE * step).min(SWING_LIFT_MAX).min(max_lift);
            let height = lift * (PI * u).sin().max(0.0).powf(0.6);
            targets[f][s] = (start.0.lerp(end.0, e) + Vec3::Y * height, start.1.slerp(end.1, ease(u)).normalize());
        }
    }
    targets
}

// ---- synthesis -----------------------------------------------------------------------------------

fn validate(req: &PathRequest) -> Result<(), LocomotionError> {
    if req.points.len() < 2 {
        return Err(LocomotionError::TooFewPoints(req.points.len()));
    }
    if !req.points.iter().all(|p| p.is_finite()) {
        return Err(LocomotionError::NonFinite("points"));
    }
    if !req.speed.is_finite() {
        return Err(LocomotionError::NonFinite("speed"));
    }
    if !(SPEED_RANGE.0..=SPEED_RANGE.1).contains(&req.speed) {
        return Err(LocomotionError::BadSpeed(req.speed));
    }
    if req.start_heading.is_some_and(|h| !h.is_finite()) {
        return Err(LocomotionError::NonFinite("start heading"));
    }
    if req.end_heading.is_some_and(|h| !h.is_finite()) {
        return Err(LocomotionError::NonFinite("end heading"));
    }
    let length: f32 = req.points.windows(2).map(|w| w[0].distance(w[1])).sum();
    if !(length <= MAX_PATH_LENGTH) {
        return Err(LocomotionError::PathTooLong(length));
    }
    let idle = req.start_idle_frames.max(req.end_idle_frames);
    if idle > MAX_IDLE_FRAMES {
        return Err(LocomotionError::TooManyIdleFrames(idle));
    }
    Ok(())
}

/// A walk along `req.points` from standing to standing, as described in the module documentation.
/// The pelvis starts at the first point and ends at the last.
pub fn synthesize_path(
    lib: &LocomotionLibrary,
    req: &PathRequest,
    rng: &mut impl Rng,
) -> Result<MotionClip, LocomotionError> {
    validate(req)?;
    synthesize_with_profile(lib, req, &SpeedProfile::constant(req.speed), rng)
}

fn synthesize_with_profile(
    lib: &LocomotionLibrary,
    req: &PathRequest,
    profile: &SpeedProfile,
    rng: &mut impl Rng,
) -> Result<MotionClip, LocomotionError> {
    let (gait, standing, phase0) = pick_sources(lib, req.speed, rng);
    let mut track = body_track(req, profile);
    smooth_headings(&mut track.body);
    let weight = walk_weights(&track.body);
    let clock = GaitClock::run(&track, gait, phase0);
    let (feet, end_clock) = plan_contacts(&track, &clock, &weight, gait, standing, phase0);
    let BodyTrack { mut body, stop, moving, end, heading: h, .. } = track;
    let n = body.len();
    let end_motion = if moving { (end_clock.ceil() as usize).max(stop) } else { stop };
    let keep = (end_motion + SETTLE_FRAMES).min(n);
    body.truncate(keep);
    for b in body.iter_mut().skip(end_motion + 1) {
        b.label = ActionLabel::Idle;
    }
    for _ in 0..req.end_idle_frames {
        body.push(idle_frame(end, h));
    }
    let mut poses = blend_gait_poses(&body, &weight, &clock.phase, gait, standing);
    fit_legs(lib, &mut poses, &feet, gait);
    let mut clip = MotionClip::from_poses("synthetic walk", &poses, ActionLabel::Walk);
    clip.labels = body.iter().map(|b| b.label).collect();
    if clip.validate().is_err() {
        return Err(LocomotionError::NonFiniteResult);
    }
    Ok(clip)
}

/// The sources of a walk: a gait near the cruise speed, a standing pose, the phase the gait clock
/// starts at (which foot steps first). The only random draws of a walk, in this order.
fn pick_sources<'a>(lib: &'a LocomotionLibrary, cruise: f32, rng: &mut impl Rng) -> (&'a Gait, &'a StandingPose, f32) {
    let weights: Vec<f32> = lib.gaits.iter().map(|g| (-((g.speed - cruise) / 0.25).powi(2)).exp() + 1e-4).collect();
    let total_w: f32 = weights.iter().sum();
    let mut pick = rng.random_range(0.0..1.0f32) * total_w;
    let mut gi = lib.gaits.len() - 1;
    for (i, w) in weights.iter().enumerate() {
        if pick < *w {
            gi = i;
            break;
        }
        pick -= w;
    }
    let gait = &lib.gaits[gi];
    let standing = &lib.standing[rng.random_range(0..lib.standing.len())];
    let phase0 = gait.start_phases[rng.random_range(0..gait.start_phases.len())];
    (gait, standing, phase0)
}

/// A standing body frame.
fn idle_frame(pos: Vec2, heading: f32) -> BodyFrame {
    BodyFrame { pos, heading, speed: 0.0, weight: 0.0, turning: false, label: ActionLabel::Idle }
}

/// The body's way along the path, frame by frame, before the feet are placed.
struct BodyTrack {
    body: Vec<BodyFrame>,
    /// The first frame the gait clock runs in, the last frame of motion, whether there is any.
    clock_start: usize,
    stop: usize,
    moving: bool,
    /// Where and facing where the body ends (heading unwrapped).
    end: Vec2,
    heading: f32,
}

/// Standing frames appended after the motion, in which the feet close up (trimmed to what they need).
const TAIL: usize = 120;

/// Idle at the start, a turn onto the path, the walk, a turn to the end heading, and the tail.
fn body_track(req: &PathRequest, profile: &SpeedProfile) -> BodyTrack {
    let path = FloorPath::new(&req.points);
    let walking = path.length() >= 0.02;
    let start = path.raw(0.0);
    let end = path.raw(path.length());
    let path_heading0 = if walking { path.heading(0.0) } else { req.start_heading.unwrap_or(0.0) };
    let h0 = req.start_heading.unwrap_or(path_heading0);
    let mut body: Vec<BodyFrame> = Vec::new();
    for _ in 0..req.start_idle_frames.max(1) {
        body.push(idle_frame(start, h0));
    }
    let clock_start = body.len();
    let mut h = h0;
    turn_frames(start, h, h + wrap_angle(path_heading0 - h), &mut body);
    h = body.last().map_or(h, |b| b.heading);
    if walking {
        let before = body.len();
        walk_frames(&path, profile, &mut body);
        // Continuous (unwrapped) heading across the walk.
        for b in &mut body[before..] {
            b.heading = h + wrap_angle(b.heading - h);
            h = b.heading;
        }
    }
    if let Some(e) = req.end_heading {
        turn_frames(end, h, h + wrap_angle(e - h), &mut body);
        h = body.last().map_or(h, |b| b.heading);
    }
    let stop = body.len() - 1;
    let moving = stop >= clock_start;
    let last_label = body[stop].label;
    for _ in 0..TAIL {
        body.push(BodyFrame { label: last_label, ..idle_frame(end, h) });
    }
    BodyTrack { body, clock_start, stop, moving, end, heading: h }
}

/// Smooths the heading (unwrapped) a little: turns join walks without a kink.
fn smooth_headings(body: &mut [BodyFrame]) {
    let n = body.len();
    let raw: Vec<f32> = body.iter().map(|b| b.heading).collect();
    const HALF: usize = 4;
    for f in 0..n {
        let hw = HALF.min(f).min(n - 1 - f);
        body[f].heading = raw[f - hw..=f + hw].iter().sum::<f32>() / (2 * hw + 1) as f32;
    }
}

/// The walk weight per frame, smoothed over idle frames too, so the gait fades in and out instead of
/// switching.
fn walk_weights(body: &[BodyFrame]) -> Vec<f32> {
    let n = body.len();
    (0..n)
        .map(|f| {
            let (a, b) = (f.saturating_sub(WEIGHT_SMOOTHING), (f + WEIGHT_SMOOTHING).min(n - 1));
            body[a..=b].iter().map(|x| x.weight).sum::<f32>() / (b - a + 1) as f32
        })
        .collect()
}

/// The gait clock: the gait's phase at every frame, advancing with the walking speed.
struct GaitClock {
    phase: Vec<f32>,
    clock_start: usize,
    moving: bool,
}

impl GaitClock {
    fn run(track: &BodyTrack, gait: &Gait, phase0: f32) -> Self {
        let (body, n) = (&track.body, track.body.len());
        let mut phase = vec![phase0; n];
        for f in track.clock_start..n.saturating_sub(1) {
            let b = &body[f];
            let rate = if b.turning || f > track.stop {
                TURN_CADENCE
            } else {
                (b.speed.max(0.05) / gait.speed).sqrt().clamp(CADENCE_RANGE.0, CADENCE_RANGE.1)
            };
            phase[f + 1] = phase[f] + rate / (gait.cycle_seconds * FPS);
        }
        Self { phase, clock_start: track.clock_start, moving: track.moving }
    }

    /// Time (fractional frame) at which the clock reaches `p`, if it does.
    fn time_of(&self, p: f32) -> Option<f32> {
        let (phase, n) = (&self.phase, self.phase.len());
        if !self.moving || p < phase[self.clock_start] {
            return None;
        }
        let i = phase.partition_point(|&x| x <= p);
        if i == 0 || i >= n {
            return None;
        }
        let (a, b) = (phase[i - 1], phase[i]);
        Some((i - 1) as f32 + (p - a) / (b - a).max(1e-9))
    }
}

/// The contacts and plants of each foot, and the time the last step lands.
fn plan_contacts(
    track: &BodyTrack,
    clock: &GaitClock,
    weight: &[f32],
    gait: &Gait,
    standing: &StandingPose,
    phase0: f32,
) -> ([Vec<Contact>; 2], f32) {
    let (body, n, stop) = (&track.body, track.body.len(), track.stop);
    let final_body = BodyFrame { pos: track.end, heading: track.heading, ..body[n - 1] };
    let mut feet: [Vec<Contact>; 2] = [Vec::new(), Vec::new()];
    let mut end_clock = track.clock_start as f32;
    for side in 0..2 {
        let initial = stance(&body[0], &standing.feet[side], &gait.stance[side], 0.0);
        let last = stance(&final_body, &standing.feet[side], &gait.stance[side], 0.0);
        let (td, duty) = gait.contact[side];
        let contacts = &mut feet[side];
        if !track.moving {
            contacts.push(Contact { on: f32::NEG_INFINITY, off: f32::INFINITY, plant: initial });
            continue;
        }
        // The contact the clock starts in (both feet are down at the start phase).
        let n0 = (phase0 - td).floor();
        let first_off = clock.time_of(n0 + td + duty).unwrap_or(f32::INFINITY);
        contacts.push(Contact { on: f32::NEG_INFINITY, off: first_off, plant: initial });
        let mut k = n0 + 1.0;
        while let Some(on) = clock.time_of(k + td) {
            let off = clock.time_of(k + td + duty).unwrap_or(f32::INFINITY);
            let mid = 0.5 * (on + off);
            let plant = if mid >= stop as f32 {
                last
            } else {
                let f = (mid.round() as usize).min(n - 1);
                stance(&body[f], &standing.feet[side], &gait.stance[side], weight[f])
            };
            contacts.push(Contact { on, off, plant });
            if plant == last {
                break;
            }
            k += 1.0;
        }
        // The last contact stays.
        if let Some(c) = contacts.last_mut() {
            c.plant = last;
            c.off = f32::INFINITY;
            end_clock = end_clock.max(if c.on.is_finite() { c.on } else { stop as f32 });
        }
        // No step between equal plants.
        let mut merged: Vec<Contact> = Vec::with_capacity(contacts.len());
        for c in contacts.drain(..) {
            match merged.last_mut() {
                Some(m) if m.plant.same_as(&c.plant) => m.off = c.off,
                _ => merged.push(c),
            }
        }
        *contacts = merged;
    }
    (feet, end_clock)
}

/// The source gait blended with the standing pose by the walk weight, on the body track.
fn blend_gait_poses(
    body: &[BodyFrame],
    weight: &[f32],
    phase: &[f32],
    gait: &Gait,
    standing: &StandingPose,
) -> Vec<Pose> {
    let n = phase.len();
    let mut gait_rot = vec![Quat::IDENTITY; JOINT_COUNT];
    let mut poses: Vec<Pose> = Vec::with_capacity(body.len());
    for (f, b) in body.iter().enumerate() {
        let w = if f < weight.len() { weight[f] } else { 0.0 };
        let ph = phase[f.min(n - 1)];
        let pelvis_off = gait.sample(ph, &mut gait_rot);
        let mut pose = standing.pose.clone();
        for j in 0..JOINT_COUNT {
            pose.local_rotations[j] = standing.pose.local_rotations[j].slerp(gait_rot[j], w).normalize();
        }
        pose.local_rotations[PELVIS] = (yaw(b.heading) * pose.local_rotations[PELVIS]).normalize();
        let sway = rotate_floor(Vec2::new(pelvis_off.x, pelvis_off.z) * w, b.heading);
        let height = standing.pose.root_translation.y + (pelvis_off.y - standing.pose.root_translation.y) * w;
        pose.root_translation = Vec3::new(b.pos.x + sway.x, height, b.pos.y + sway.y);
        poses.push(pose);
    }
    poses
}

/// The legs by IK onto the planted feet; the pelvis lowered, smoothly, where a leg could not reach
/// its ankle target.
fn fit_legs(lib: &LocomotionLibrary, poses: &mut [Pose], feet: &[Vec<Contact>; 2], gait: &Gait) {
    let sk = &lib.skeleton;
    let frames = poses.len();
    let max_lift = gait.lift.max(0.08);
    let reach = MAX_LEG_EXTENSION * (sk.offsets[LEFT_KNEE].length() + sk.offsets[LEFT_ANKLE].length());
    let targets = foot_targets(sk, poses, feet, lib.ankle_height, reach, max_lift);
    let raw_drop: Vec<f32> = (0..frames)
        .map(|f| {
            let p = &poses[f];
            [LEFT_HIP, RIGHT_HIP]
                .iter()
                .zip(&targets[f])
                .map(|(&hip, (target, _))| {
                    let hp = p.root_translation + p.local_rotations[PELVIS] * sk.offsets[hip];
                    let v = *target - hp;
                    let horizontal = Vec2::new(v.x, v.z).length().min(reach * 0.98);
                    let need = (reach * reach - horizontal * horizontal).sqrt();
                    (-v.y - need).max(0.0)
                })
                .fold(0.0f32, f32::max)
                .min(MAX_PELVIS_DROP)
        })
        .collect();
    const DROP_HALF: usize = 5;
    let window = |f: usize| f.saturating_sub(DROP_HALF)..=(f + DROP_HALF).min(frames - 1);
    let widened: Vec<f32> = (0..frames).map(|f| raw_drop[window(f)].iter().copied().fold(0.0, f32::max)).collect();
    let mut world = sk.forward_kinematics(&poses[0]);
    for f in 0..frames {
        let r = window(f);
        let drop = widened[r.clone()].iter().sum::<f32>() / r.count() as f32;
        let pose = &mut poses[f];
        pose.root_translation.y -= drop;
        let pelvis_heading = heading_of(pose.local_rotations[PELVIS]);
        for (s, side) in Hand::BOTH.into_iter().enumerate() {
            let (target, foot_rotation) = targets[f][s];
            let foot_yaw = heading_of(foot_rotation);
            let chain = TwoBoneChain::leg(side);
            let hip = pose.root_translation + pose.local_rotations[PELVIS] * sk.offsets[chain.root];
            let fwd = (yaw(foot_yaw) * Vec3::Z + yaw(pelvis_heading) * Vec3::Z).normalize_or(Vec3::Z);
            let pole = (hip + target) * 0.5 + fwd;
            // Within the limits: in a sharp turn the body can swing round a foot still planted behind it
            // until the leg would have to cross under the body; the foot then falls a little short of
            // its plant rather than the hip leaving its range.
            solve_leg_hinge_within_limits(sk, pose, chain, target, pole);
        }
        sk.forward_kinematics_into(pose, &mut world.positions, &mut world.rotations);
        for (s, ankle) in [LEFT_ANKLE, RIGHT_ANKLE].into_iter().enumerate() {
            set_world_rotation(pose, &world.rotations, ankle, targets[f][s].1);
            // A flat foot turned further than the ankle allows (a turning step) keeps what it can.
            pose.local_rotations[ankle] = joint_limits().clamp(ankle, pose.local_rotations[ankle]);
        }
    }
}

// ---- the locomotion set --------------------------------------------------------------------------

/// A random episode: a curved path of 2-15 m with turns, a speed profile with changes, start and end
/// headings that make the body turn in place (up to 180 degrees), idle at both ends.
fn random_episode(rng: &mut ChaCha8Rng) -> (PathRequest, SpeedProfile) {
    let total = rng.random_range(2.0..15.0f32);
    let segments = rng.random_range(1..=4usize).min((total / 1.2).ceil() as usize).max(1);
    let mut heading = rng.random_range(-PI..PI);
    let start_dir = heading;
    let mut points = vec![Vec2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0))];
    let shares: Vec<f32> = (0..segments).map(|_| rng.random_range(0.5..1.5f32)).collect();
    let share_sum: f32 = shares.iter().sum();
    for (i, share) in shares.iter().enumerate() {
        if i > 0 {
            let r = rng.random_range(0.0..1.0f32);
            let max_turn = if r < 0.5 {
                0.5
            } else if r < 0.85 {
                1.2
            } else {
                2.1
            };
            heading += rng.random_range(-max_turn..max_turn);
        }
        let len = total * share / share_sum;
        // Bend long segments through an intermediate point.
        let last = *points.last().unwrap_or(&Vec2::ZERO);
        if len > 3.0 && rng.random_bool(0.5) {
            let bend = rng.random_range(-0.5..0.5f32);
            let mid = last + Vec2::new((heading + bend).sin(), (heading + bend).cos()) * len * 0.5;
            points.push(mid);
            heading += 2.0 * bend;
            points.push(mid + Vec2::new(heading.sin(), heading.cos()) * len * 0.5);
        } else {
            points.push(last + Vec2::new(heading.sin(), heading.cos()) * len);
        }
    }
    let speed = rng.random_range(0.6..1.6f32);
    let mut knots = vec![(0.0, speed)];
    if rng.random_bool(0.5) {
        let changes = rng.random_range(1..=3usize);
        let mut s = 0.0;
        for _ in 0..changes {
            s += rng.random_range(1.5..5.0f32);
            let v = rng.random_range(0.6..1.6f32);
            let hold = knots.last().map_or(speed, |k| k.1);
            knots.push((s, hold));
            knots.push((s + rng.random_range(1.0..2.5f32), v));
            s = knots.last().map_or(s, |k| k.0);
        }
    }
    let req = PathRequest {
        points,
        speed: knots.iter().map(|k| k.1).fold(0.0f32, f32::max),
        start_heading: rng.random_bool(0.6).then(|| wrap_angle(start_dir + rng.random_range(-PI..PI))),
        end_heading: rng.random_bool(0.6).then(|| rng.random_range(-PI..PI)),
        start_idle_frames: rng.random_range(8..40),
        end_idle_frames: rng.random_range(8..40),
    };
    (req, SpeedProfile { knots })
}

/// Random walks until `minutes` of motion: curved paths of 2-15 m, corners up to 120 degrees and turns
/// in place up to 180, speed changes within 0.6..1.6 m/s, starts and stops. Deterministic for a seed
/// (each episode draws from its own generator, seeded from the seed and the episode's number).
pub fn synthesize_locomotion_set(lib: &LocomotionLibrary, minutes: f32, seed: u64) -> Vec<CorpusClip> {
    let want = if minutes.is_finite() { (minutes.max(0.0) * 60.0 * FPS) as usize } else { 0 };
    let mut out = Vec::new();
    let (mut have, mut index, mut failures) = (0usize, 0u64, 0usize);
    while have < want && failures < 100 {
        let mut rng = ChaCha8Rng::seed_from_u64(
            seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index.wrapping_mul(0xD6E8_FEB8_6659_FD93),
        );
        let (req, profile) = random_episode(&mut rng);
        match validate(&req).and_then(|_| synthesize_with_profile(lib, &req, &profile, &mut rng)) {
            Ok(mut clip) => {
                clip.name = format!("synthetic/locomotion_{seed}_{index:05}");
                have += clip.frame_count();
                out.push(CorpusClip::synthetic(clip));
            }
            Err(_) => failures += 1,
        }
        index += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus::real::{default_cmu_root, load_real_clips};
    use crate::motion::metrics::foot_skating_ratio;
    use crate::skeleton::limits::limit_violations;

    use std::sync::OnceLock;

    fn real_clips() -> Option<&'static Vec<CorpusClip>> {
        static CLIPS: OnceLock<Option<Vec<CorpusClip>>> = OnceLock::new();
        CLIPS
            .get_or_init(|| {
                let root = default_cmu_root();
                if !root.is_dir() {
                    eprintln!("skipping: {} is absent (only developers' machines have the CMU data)", root.display());
                    return None;
                }
                Some(load_real_clips(&root).expect("the CMU data loads"))
            })
            .as_ref()
    }

    fn library() -> Option<&'static LocomotionLibrary> {
        static LIB: OnceLock<Option<LocomotionLibrary>> = OnceLock::new();
        LIB.get_or_init(|| real_clips().map(|c| LocomotionLibrary::from_clips(c).expect("library builds"))).as_ref()
    }

    fn positions(clip: &MotionClip) -> Vec<Vec3> {
        let sk = Skeleton::canonical();
        (0..clip.frame_count()).flat_map(|f| sk.forward_kinematics(&clip.pose(f)).positions).collect()
    }

    /// Distance from `p` to the polyline.
    fn distance_to_polyline(points: &[Vec2], p: Vec2) -> f32 {
        points
            .windows(2)
            .map(|w| {
                let d = w[1] - w[0];
                let t = ((p - w[0]).dot(d) / d.length_squared().max(1e-9)).clamp(0.0, 1.0);
                p.distance(w[0] + d * t)
            })
            .fold(f32::INFINITY, f32::min)
    }

    struct Measures {
        skating: f32,
        /// Largest joint step between frames, of the legs below the hips and of everything else.
        max_foot_step: f32,
        max_step: f32,
        violating: std::collections::BTreeSet<usize>,
        limit_frames: usize,
        knees_backward: usize,
    }

    fn measure(clip: &MotionClip) -> Measures {
        let p = positions(clip);
        let n = clip.frame_count();
        let at = |f: usize, j: usize| p[f * JOINT_COUNT + j];
        let feet = LEG_JOINTS;
        let step = |foot: bool| {
            (1..n)
                .flat_map(|f| (0..JOINT_COUNT).map(move |j| (f, j)))
                .filter(|(_, j)| feet.contains(j) == foot)
                .map(|(f, j)| at(f, j).distance(at(f - 1, j)))
                .fold(0.0f32, f32::max)
        };
        let mut violating = std::collections::BTreeSet::new();
        let limit_frames = (0..n)
            .filter(|&f| {
                let v = limit_violations(&clip.pose(f));
                violating.extend(v.iter().filter(|(_, e)| *e > 0.05).map(|(j, _)| *j));
                v.iter().any(|(_, e)| *e > 0.05)
            })
            .count();
        // A knee bends forward: in front of the hip-ankle line along the foot direction.
        let knees_backward = (0..n)
            .filter(|&f| {
                [(LEFT_HIP, LEFT_KNEE, LEFT_ANKLE, LEFT_FOOT), (RIGHT_HIP, RIGHT_KNEE, RIGHT_ANKLE, RIGHT_FOOT)]
                    .iter()
                    .any(|&(h, k, a, t)| {
                        let mid = (at(f, h) + at(f, a)) * 0.5;
                        let fwd = planar(at(f, t) - at(f, a)).normalize_or_zero();
                        planar(at(f, k) - mid).dot(fwd) < -0.01
                    })
            })
            .count();
        Measures {
            skating: foot_skating_ratio(&p, FPS, 0.0),
            max_foot_step: step(true),
            max_step: step(false),
            violating,
            limit_frames,
            knees_backward,
        }
    }

    #[test]
    fn bad_requests_are_typed_errors() {
        let ok = PathRequest {
            points: vec![Vec2::ZERO, Vec2::new(0.0, 3.0)],
            speed: 1.2,
            start_heading: None,
            end_heading: None,
            start_idle_frames: 5,
            end_idle_frames: 5,
        };
        assert!(validate(&ok).is_ok());
        let e = |r: PathRequest| validate(&r).unwrap_err();
        assert_eq!(e(PathRequest { points: vec![Vec2::ZERO], ..ok.clone() }), LocomotionError::TooFewPoints(1));
        assert!(matches!(
            e(PathRequest { points: vec![Vec2::ZERO, Vec2::new(f32::NAN, 1.0)], ..ok.clone() }),
            LocomotionError::NonFinite(_)
        ));
        assert!(matches!(e(PathRequest { speed: f32::INFINITY, ..ok.clone() }), LocomotionError::NonFinite(_)));
        assert!(matches!(e(PathRequest { speed: 9.0, ..ok.clone() }), LocomotionError::BadSpeed(_)));
        assert!(matches!(
            e(PathRequest { start_heading: Some(f32::NAN), ..ok.clone() }),
            LocomotionError::NonFinite(_)
        ));
        assert!(matches!(
            e(PathRequest { points: vec![Vec2::ZERO, Vec2::new(1e4, 0.0)], ..ok.clone() }),
            LocomotionError::PathTooLong(_)
        ));
        assert!(matches!(
            e(PathRequest { end_idle_frames: usize::MAX, ..ok.clone() }),
            LocomotionError::TooManyIdleFrames(_)
        ));
        assert_eq!(LocomotionLibrary::from_clips(&[]).unwrap_err(), LocomotionError::NoGaitCycles(0));
    }

    #[test]
    fn rounded_path_stays_near_the_polyline_and_keeps_its_ends() {
        let pts = vec![Vec2::ZERO, Vec2::new(0.0, 3.0), Vec2::new(3.0, 3.0), Vec2::new(3.0, 0.5)];
        let path = FloorPath::new(&pts);
        assert!((path.length() - 8.5).abs() < 1e-4);
        assert_eq!(path.at(0.0), pts[0]);
        assert!(path.at(path.length()).distance(pts[3]) < 1e-5);
        for i in 0..=200 {
            let p = path.at(path.length() * i as f32 / 200.0);
            assert!(distance_to_polyline(&pts, p) < 0.08, "{p}");
        }
        // The heading looks ahead: just before the first corner it already turns towards +X.
        assert!(path.heading(0.5).abs() < 1e-3);
        assert!(path.heading(2.9) > 0.3);
    }

    #[test]
    fn library_has_real_cycles_and_standing_poses() {
        let Some(lib) = library() else { return };
        eprintln!(
            "{} gaits, {} cycles, {} standing poses, source speeds {:?}",
            lib.gaits.len(),
            lib.cycle_count(),
            lib.standing_pose_count(),
            lib.source_speeds()
        );
        assert!(lib.cycle_count() >= 40, "{}", lib.cycle_count());
        assert!(lib.standing_pose_count() >= 5);
        for g in &lib.gaits {
            assert!(g.cycle_seconds > 0.6 && g.cycle_seconds < 1.8, "{} {}", g.name, g.cycle_seconds);
            assert!(g.stance[0].offset.x > 0.0 && g.stance[1].offset.x < 0.0);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pose = lib.idle_pose(&mut rng);
        assert!(pose.root_translation.x == 0.0 && pose.root_translation.z == 0.0);
        assert!(heading_of(pose.local_rotations[PELVIS]).abs() < 1e-4);
        let w = lib.skeleton.forward_kinematics(&pose);
        let low = w.positions[LEFT_ANKLE].y.min(w.positions[RIGHT_ANKLE].y);
        assert!((low - lib.ankle_height).abs() < 1e-4);
    }

    #[test]
    fn a_curved_walk_follows_its_path_with_planted_feet() {
        let Some(lib) = library() else { return };
        let req = PathRequest {
            points: vec![Vec2::ZERO, Vec2::new(0.0, 3.0), Vec2::new(2.5, 5.0), Vec2::new(4.0, 4.0)],
            speed: 1.3,
            start_heading: Some(2.5),
            end_heading: Some(-1.0),
            start_idle_frames: 10,
            end_idle_frames: 12,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let clip = synthesize_path(lib, &req, &mut rng).unwrap();
        clip.validate().unwrap();
        let n = clip.frame_count();
        let deviation =
            clip.root_translations.iter().map(|p| distance_to_polyline(&req.points, planar(*p))).fold(0.0f32, f32::max);
        let end = planar(clip.root_translations[n - 1]).distance(req.points[3]);
        let m = measure(&clip);
        eprintln!(
            "{n} frames: deviation {deviation:.3} m, end {end:.3} m, skating {:.3}, max step {:.3} m (feet {:.3}), \
             limit frames {} {:?}, knees backward {}",
            m.skating, m.max_step, m.max_foot_step, m.limit_frames, m.violating, m.knees_backward
        );
        assert!(deviation < 0.15 && end < 0.1);
        assert!(m.skating <= 0.08);
        assert!(m.max_step < 0.14);
        assert_eq!(m.knees_backward, 0);
        // Starts and ends idle, turns, walks.
        assert_eq!(clip.labels[0], ActionLabel::Idle);
        assert_eq!(clip.labels[n - 1], ActionLabel::Idle);
        assert!(clip.labels.contains(&ActionLabel::Turn) && clip.labels.contains(&ActionLabel::Walk));
        let first = clip.pose(0);
        assert!(wrap_angle(heading_of(first.local_rotations[PELVIS]) - 2.5).abs() < 0.25);
        let last = clip.pose(n - 1);
        assert!(wrap_angle(heading_of(last.local_rotations[PELVIS]) + 1.0).abs() < 0.25);
        // Mean speed of the walking part is near the request.
        let walk: Vec<usize> = (1..n).filter(|&f| clip.labels[f] == ActionLabel::Walk).collect();
        let dist: f32 =
            walk.iter().map(|&f| planar(clip.root_translations[f] - clip.root_translations[f - 1]).length()).sum();
        let speed = dist / (walk.len() as f32 / FPS);
        assert!(speed > 0.7 && speed < 1.4, "{speed}");
    }

    #[test]
    fn the_set_is_deterministic_clean_and_fast_enough() {
        let Some(lib) = library() else { return };
        let started = std::time::Instant::now();
        let a = synthesize_locomotion_set(lib, 0.6, 11);
        let seconds = started.elapsed().as_secs_f64();
        let frames: usize = a.iter().map(|c| c.clip.frame_count()).sum();
        let minutes = frames as f64 / FPS as f64 / 60.0;
        let b = synthesize_locomotion_set(lib, 0.6, 11);
        assert_eq!(a, b);
        assert_ne!(synthesize_locomotion_set(lib, 0.1, 12)[0].clip, a[0].clip);
        let mut skating_frames = 0.0;
        let mut worst = Measures {
            skating: 0.0,
            max_foot_step: 0.0,
            max_step: 0.0,
            violating: Default::default(),
            limit_frames: 0,
            knees_backward: 0,
        };
        for c in &a {
            assert_eq!(c.source, crate::corpus::ClipSource::Synthetic);
            assert_eq!(c.clip.labels[0], ActionLabel::Idle);
            assert_eq!(*c.clip.labels.last().unwrap(), ActionLabel::Idle);
            let m = measure(&c.clip);
            skating_frames += m.skating * c.clip.frame_count() as f32;
            worst.skating = worst.skating.max(m.skating);
            worst.max_step = worst.max_step.max(m.max_step);
            worst.max_foot_step = worst.max_foot_step.max(m.max_foot_step);
            worst.violating.extend(m.violating);
            worst.limit_frames += m.limit_frames;
            worst.knees_backward += m.knees_backward;
        }
        let skating = skating_frames / frames as f32;
        let real: Vec<&CorpusClip> = real_clips().unwrap().iter().collect();
        let real_frames: usize = real.iter().map(|c| c.clip.frame_count()).sum();
        let real_measures: Vec<Measures> = real.iter().map(|c| measure(&c.clip)).collect();
        let real_skating =
            real_measures.iter().zip(&real).map(|(m, c)| m.skating * c.clip.frame_count() as f32).sum::<f32>()
                / real_frames as f32;
        let real_foot_step = real_measures.iter().map(|m| m.max_foot_step).fold(0.0f32, f32::max);
        let real_step = real_measures.iter().map(|m| m.max_step).fold(0.0f32, f32::max);
        let real_limit_frames: usize = real_measures.iter().map(|m| m.limit_frames).sum();
        eprintln!(
            "{} clips, {minutes:.2} min in {seconds:.2} s ({:.1} s per minute, dev profile); skating {skating:.4} \
             (worst clip {:.3}; real clips {real_skating:.4}); max step {:.3} m, feet {:.3} m (real {real_step:.3}, \
             feet {real_foot_step:.3}); limit frames {} of {frames} {:?} (real {real_limit_frames} of {real_frames}); \
             knees backward {}",
            a.len(),
            seconds / minutes,
            worst.skating,
            worst.max_step,
            worst.max_foot_step,
            worst.limit_frames,
            worst.violating,
            worst.knees_backward
        );
        assert!(minutes >= 0.6);
        assert!(skating <= 0.08, "{skating}");
        // Fingertips of a fast real walk move up to 0.14 m per frame (the glitch filter of the source walks),
        // a swinging real leg 0.2 m: not much more than that (a glitch or a pop would).
        assert!(worst.max_step < 0.16, "{}", worst.max_step);
        assert!(worst.max_foot_step < 0.25, "{}", worst.max_foot_step);
        assert_eq!(worst.knees_backward, 0);
        // 30 minutes must take at most about 2 minutes in release: dev is slower, allow 20 s per minute.
        assert!(seconds / minutes < 20.0, "{seconds} s for {minutes} min");
    }

    #[test]
    fn the_interaction_trait_walks_through_the_library() {
        let Some(lib) = library() else { return };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let req = WalkRequest {
            points: vec![Vec2::new(1.0, 1.0), Vec2::new(2.0, 3.0)],
            speed: 1.0,
            start_heading: None,
            end_heading: Some(0.5),
            start_idle_frames: 6,
            end_idle_frames: 8,
        };
        let clip = Locomotion::walk(lib, &req, &mut rng).unwrap();
        let last = clip.root_translations[clip.frame_count() - 1];
        assert!(planar(last).distance(Vec2::new(2.0, 3.0)) < 0.1);
        let bad = WalkRequest { points: vec![Vec2::ZERO], ..req };
        assert!(matches!(Locomotion::walk(lib, &bad, &mut rng), Err(InteractionError::Locomotion(_))));
        let idle = Locomotion::idle_pose(lib, &mut rng);
        assert!(idle.is_finite());
    }
}

#[cfg(test)]
mod corpus_scale_tests {
    use super::*;

    /// The corpus command's 30 minutes: fast, no deep crouch, little skating over the whole set.
    #[test]
    fn thirty_minutes_are_fast_and_clean() {
        let root = crate::corpus::real::default_cmu_root();
        if !root.is_dir() {
            eprintln!("skipping: {} is absent", root.display());
            return;
        }
        let clips = crate::corpus::real::load_real_clips(&root).expect("the CMU data loads");
        let lib = LocomotionLibrary::from_clips(&clips).expect("library builds");
        let started = std::time::Instant::now();
        let set = synthesize_locomotion_set(&lib, 30.0, 1);
        let seconds = started.elapsed().as_secs_f64();
        let frames: usize = set.iter().map(|c| c.clip.frame_count()).sum();
        let sk = Skeleton::canonical();
        let (mut skating, mut worst_step, mut min_pelvis, mut deviation) = (0.0, 0.0f32, f32::INFINITY, 0.0f32);
        let mut labels = [0usize; ActionLabel::COUNT];
        for c in &set {
            let n = c.clip.frame_count();
            let p: Vec<Vec3> = (0..n).flat_map(|f| sk.forward_kinematics(&c.clip.pose(f)).positions).collect();
            skating += crate::motion::metrics::foot_skating_ratio(&p, FPS, 0.0) * n as f32;
            for f in 1..n {
                for j in (0..JOINT_COUNT).filter(|j| !LEG_JOINTS.contains(j)) {
                    worst_step = worst_step.max(p[f * JOINT_COUNT + j].distance(p[(f - 1) * JOINT_COUNT + j]));
                }
            }
            min_pelvis = c.clip.root_translations.iter().map(|t| t.y).fold(min_pelvis, f32::min);
            // Idle at the start: the pelvis does not move in the first frame.
            let first = planar(c.clip.root_translations[0]);
            deviation = deviation.max(first.distance(planar(c.clip.root_translations[1])));
            for l in &c.clip.labels {
                labels[l.index()] += 1;
            }
        }
        let skating = skating / frames as f32;
        let minutes = frames as f32 / FPS / 60.0;
        eprintln!(
            "30 min set: {} clips, {minutes:.1} min in {seconds:.2} s (dev profile); skating {skating:.4}; worst non-leg \
             step {worst_step:.3} m; lowest pelvis {min_pelvis:.3} m; frames walk {} turn {} idle {}",
            set.len(),
            labels[ActionLabel::Walk.index()],
            labels[ActionLabel::Turn.index()],
            labels[ActionLabel::Idle.index()]
        );
        assert!(minutes >= 30.0 && seconds < 60.0);
        assert!(skating <= 0.08);
        assert!(worst_step < 0.16);
        assert!(min_pelvis > 0.65, "{min_pelvis}");
        assert!(deviation < 0.05);
        assert!(labels[ActionLabel::Turn.index()] > 0 && labels[ActionLabel::Idle.index()] > 0);
    }
}
