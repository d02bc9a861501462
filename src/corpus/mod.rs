//! The training corpus: real motion capture plus kinematically synthesized locomotion and
//! interactions, labelled per frame, annotated with object tracks and grasp events, and cut into the
//! fixed-length training windows (features + control hints) the diffusion model learns from.
//!
//! - [`real`]: every usable CMU clip, cleaned, mirrored, relabelled.
//! - [`locomotion`]: real walking bent and re-timed along random curved paths, feet locked by IK.
//! - [`interaction`]: reach, grasp, lift, carry, place, release, sit down, stand up, idle.
//! - [`windows`]: training windows with hints and masks; normalization statistics; the on-disk format.
//! - [`quality`]: the checks every clip must pass (skating, limits, grasp distance, finiteness).
//! - [`preview`]: contact sheets for looking at clips.

use crate::motion::ObjectTrack;
use serde::{Deserialize, Serialize};

use crate::motion::MotionClip;
use crate::skeleton::Hand;

/// Where a clip's motion came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipSource {
    /// Motion capture (possibly mirrored, relabelled).
    Real,
    /// Made by our kinematic synthesizer on top of real motion.
    Synthetic,
}

/// One hand holding the object from `grasp_frame` (first frame of contact) to `release_frame` (first
/// frame without contact).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct GraspEvent {
    /// The hand holding the object.
    pub hand: Hand,
    /// First frame with the hand in contact (clip frame index, 30 fps).
    pub grasp_frame: usize,
    /// First frame after the grasp without contact (exclusive end of the hold).
    pub release_frame: usize,
}

/// A clip of the corpus with everything the windows and checks need.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CorpusClip {
    /// The motion with its per-frame labels.
    pub clip: MotionClip,
    /// Whether the motion is captured or synthesized.
    pub source: ClipSource,
    /// The handled object's per-frame track; `None` for clips without an object.
    #[serde(default)]
    pub object: Option<ObjectTrack>,
    /// Every grasp of the object in the clip; empty when nothing is held.
    #[serde(default)]
    pub grasps: Vec<GraspEvent>,
    /// Sit target height when the clip sits (m), for reports.
    #[serde(default)]
    pub seat_height: Option<f32>,
}

impl CorpusClip {
    /// A motion-capture clip with no object, grasps or seat.
    pub fn real(clip: MotionClip) -> Self {
        Self { clip, source: ClipSource::Real, object: None, grasps: Vec::new(), seat_height: None }
    }

    /// A synthesized clip with no object, grasps or seat (callers fill them in).
    pub fn synthetic(clip: MotionClip) -> Self {
        Self { clip, source: ClipSource::Synthetic, object: None, grasps: Vec::new(), seat_height: None }
    }
}

pub mod build;
pub mod interaction;
pub mod locomotion;
pub mod preview;
pub mod quality;
pub mod real;
pub mod windows;
