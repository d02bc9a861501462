//! Motion between tasks: the model generates a character standing (or sitting) from whatever pose it
//! is in, then that motion loops ([`LoopedClip`]). From mid-stride (a cancelled walk) the first
//! frames are the model's own stop: the pelvis is only held from [`IDLE_SETTLE_FRAMES`] on, a short
//! way ahead of where it was going.
//!
//! Everything is in the character's model space (floor at y = 0); nothing here knows the level.

use std::sync::Arc;

use bevy::math::{Vec2, Vec3};

use crate::diffusion::autoregress::{MotionGenerator, WALK_PELVIS_HEIGHT};
use crate::diffusion::cleanup::{Cleanup, CleanupInputs};
use crate::diffusion::plan::{HeadingAnchor, MotionPlan, PelvisAnchor};
use crate::diffusion::sampler::{GuidanceConfig, SampleError, ScoMoGen};
use crate::motion::looping::LoopedClip;
use crate::motion::{ActionLabel, FPS, MotionClip};
use crate::skeleton::rotation::heading_of;
use crate::skeleton::{PELVIS, Pose, Skeleton};

/// Frames generated per idle period: two segments of the shipped model (10.7 s).
pub const IDLE_FRAMES: usize = 320;
/// Frames before the pelvis is held: time to stop walking.
pub const IDLE_SETTLE_FRAMES: usize = 30;
/// Frames between the pelvis anchors that keep the character on its spot.
pub const IDLE_ANCHOR_EVERY: usize = 20;
/// Where the loop starts (s): after the settling.
pub const IDLE_LOOP_START_S: f32 = 2.0;
/// The cross-fade at the loop's seam (s).
pub const IDLE_CROSSFADE_S: f32 = 1.0;
/// A pelvis lower than this (m above the floor) is sitting: the idle sits on.
pub const SEATED_BELOW: f32 = 0.7;
/// Seconds of the current velocity the body still travels while it stops.
pub const STOPPING_S: f32 = 0.35;

/// The plan of an idle period from `start` (model space), moving at `velocity` (m/s on the floor)
/// when it began.
pub fn idle_plan(start: &Pose, velocity: Vec2, seed: u64, guidance: GuidanceConfig) -> MotionPlan {
    let root = start.root_translation;
    let seated = root.y < SEATED_BELOW;
    let (label, height) = if seated { (ActionLabel::Sit, root.y) } else { (ActionLabel::Idle, WALK_PELVIS_HEIGHT) };
    let velocity = if velocity.is_finite() { velocity.clamp_length_max(2.0) } else { Vec2::ZERO };
    let rest = Vec2::new(root.x, root.z) + if seated { Vec2::ZERO } else { velocity * STOPPING_S };
    let frames: Vec<usize> =
        (IDLE_SETTLE_FRAMES..IDLE_FRAMES).step_by(IDLE_ANCHOR_EVERY).chain(std::iter::once(IDLE_FRAMES - 1)).collect();
    let pelvis =
        frames.iter().map(|&frame| PelvisAnchor { frame, position: Vec3::new(rest.x, height, rest.y) }).collect();
    // The body keeps facing where it faced: nothing else holds the network's heading, and an idle
    // that drifts a few degrees a second has turned away after a minute.
    let heading = heading_of(start.local_rotations[PELVIS]);
    let headings = if heading.is_finite() {
        frames.iter().map(|&frame| HeadingAnchor { frame, heading }).collect()
    } else {
        Vec::new()
    };
    MotionPlan {
        start: start.clone(),
        labels: vec![label; IDLE_FRAMES],
        pelvis,
        headings,
        hands: Vec::new(),
        finger_holds: Vec::new(),
        scene_points: Vec::new(),
        floor_y: 0.0,
        seed,
        guidance,
    }
}

/// A steppable idle generation ([`MotionGenerator`] over an [`idle_plan`]), finished into a loop.
pub struct IdleGenerator {
    generator: MotionGenerator,
}

impl IdleGenerator {
    /// Starts an idle period from `start`; errors as [`MotionGenerator::new`] does (non-finite pose).
    pub fn new(model: Arc<ScoMoGen>, plan: MotionPlan) -> Result<Self, SampleError> {
        Ok(Self { generator: MotionGenerator::new(model, plan)? })
    }

    /// One denoising step; true when every frame is generated.
    pub fn step(&mut self) -> Result<bool, SampleError> {
        self.generator.step()
    }

    /// The network's own frames so far (before the clean-up).
    pub fn network_clip(&self) -> MotionClip {
        self.generator.clip()
    }

    /// The played loop: the network's frames through the clean-up (feet planted on the floor),
    /// looping from [`IDLE_LOOP_START_S`]. Errors with [`SampleError::Finished`] before the last step.
    pub fn finish(&self) -> Result<LoopedClip, SampleError> {
        if !self.generator.is_done() {
            return Err(SampleError::Finished);
        }
        let network = self.generator.clip();
        let frames: Vec<Pose> = (0..network.frame_count()).map(|f| network.pose(f)).collect();
        let played = Cleanup::default().push(&Skeleton::canonical(), &frames, true, &CleanupInputs::default());
        let mut clip = MotionClip::from_poses("idle", &played, ActionLabel::Idle);
        clip.labels = network.labels.clone();
        clip.fps = FPS;
        LoopedClip::new(Arc::new(clip), IDLE_LOOP_START_S, IDLE_CROSSFADE_S)
            .map_err(|e| SampleError::InvalidRequest(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::standing_pose;

    #[test]
    fn a_walking_start_stops_ahead_and_a_seated_one_stays() {
        let sk = Skeleton::canonical();
        let standing = standing_pose(&sk);
        let plan = idle_plan(&standing, Vec2::new(0.0, 1.2), 1, GuidanceConfig::default());
        assert_eq!(plan.labels.len(), IDLE_FRAMES);
        assert!(plan.labels.iter().all(|l| *l == ActionLabel::Idle));
        assert!(plan.pelvis.iter().all(|a| a.frame >= IDLE_SETTLE_FRAMES));
        let ahead = plan.pelvis[0].position.z - standing.root_translation.z;
        assert!((ahead - 1.2 * STOPPING_S).abs() < 1e-4, "{ahead}");
        let mut seated = standing.clone();
        seated.root_translation.y = 0.5;
        let plan = idle_plan(&seated, Vec2::new(0.0, 1.2), 1, GuidanceConfig::default());
        assert!(plan.labels.iter().all(|l| *l == ActionLabel::Sit));
        assert!(plan.pelvis.iter().all(|a| (a.position - seated.root_translation).length() < 1e-4));
        // A non-finite velocity is ignored, not carried into the anchors.
        let plan = idle_plan(&standing, Vec2::NAN, 1, GuidanceConfig::default());
        assert!(plan.pelvis.iter().all(|a| a.position.is_finite()));
    }

    #[test]
    fn the_tiny_model_generates_a_loop_from_the_start_pose() {
        let model = Arc::new(ScoMoGen::tiny_random(true).unwrap());
        let start = standing_pose(&Skeleton::canonical());
        let mut g = IdleGenerator::new(model, idle_plan(&start, Vec2::ZERO, 3, GuidanceConfig::default())).unwrap();
        assert!(g.finish().is_err(), "not done yet");
        while !g.step().unwrap() {}
        let looped = g.finish().unwrap();
        assert_eq!(looped.clip.frame_count(), IDLE_FRAMES);
        assert!(looped.sample(1000.0).root_translation.is_finite());
    }
}
