//! A clip played once from its start and then looped over its tail with a cross-fade. Why: a
//! generated idle begins from whatever pose the character was in (mid-stride after a cancel, the
//! last frame of a task), so its first seconds are a settling motion that must not repeat, and the
//! loop's seam must not pop.

use std::sync::Arc;

use crate::motion::MotionClip;
use crate::skeleton::Pose;

/// A clip that plays `0..loop_start_s` once, then repeats `loop_start_s..end`; the last
/// `crossfade_s` of each pass blend into the loop's first `crossfade_s`, so the pose is continuous.
#[derive(Clone, Debug)]
pub struct LoopedClip {
    /// The clip.
    pub clip: Arc<MotionClip>,
    /// Where each repetition starts (s).
    pub loop_start_s: f32,
    /// Length of the blend at the seam (s).
    pub crossfade_s: f32,
}

/// Why a clip cannot loop as asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("a {duration_s} s clip cannot loop from {loop_start_s} s with a {crossfade_s} s cross-fade")]
pub struct LoopError {
    /// The clip's length.
    pub duration_s: f32,
    /// The asked loop start.
    pub loop_start_s: f32,
    /// The asked cross-fade.
    pub crossfade_s: f32,
}

impl LoopedClip {
    /// Loops `clip` from `loop_start_s` with a `crossfade_s` seam; the looped part must be longer
    /// than two cross-fades and every value finite and non-negative.
    pub fn new(clip: Arc<MotionClip>, loop_start_s: f32, crossfade_s: f32) -> Result<Self, LoopError> {
        let duration_s = clip.duration_s();
        let ok = loop_start_s.is_finite()
            && crossfade_s.is_finite()
            && loop_start_s >= 0.0
            && crossfade_s >= 0.0
            && duration_s - loop_start_s > 2.0 * crossfade_s
            && clip.frame_count() >= 2;
        if !ok {
            return Err(LoopError { duration_s, loop_start_s, crossfade_s });
        }
        Ok(Self { clip, loop_start_s, crossfade_s })
    }

    /// Seconds of each repetition.
    pub fn period_s(&self) -> f32 {
        self.clip.duration_s() - self.crossfade_s - self.loop_start_s
    }

    /// The pose at `t` seconds from the start (any `t >= 0`; negative times give the first frame).
    pub fn sample(&self, t: f32) -> Pose {
        let (a, w, p) = (self.loop_start_s, self.crossfade_s, self.period_s());
        if t < a + p {
            return self.clip.sample(t.max(0.0));
        }
        let s = (t - a).rem_euclid(p);
        if s < w {
            // From the end of the pass that just finished into the start of the next one.
            self.clip.sample(a + p + s).interpolate(&self.clip.sample(a + s), s / w)
        } else {
            self.clip.sample(a + s)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::ActionLabel;
    use crate::skeleton::{LEFT_ELBOW, Skeleton};
    use bevy::math::{Quat, Vec3};

    /// A clip whose pelvis moves steadily and whose elbow turns: every frame differs from the next.
    fn ramp() -> Arc<MotionClip> {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..90)
            .map(|f| {
                let mut p = Pose::rest(&sk);
                p.root_translation = Vec3::new(0.01 * f as f32, 0.9, 0.0);
                p.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(0.02 * f as f32);
                p
            })
            .collect();
        Arc::new(MotionClip::from_poses("ramp", &poses, ActionLabel::Idle))
    }

    #[test]
    fn plays_through_once_then_loops_without_a_jump() {
        let clip = ramp();
        let looped = LoopedClip::new(Arc::clone(&clip), 1.0, 0.3).unwrap();
        // The first pass is the clip itself.
        assert_eq!(looped.sample(0.5).root_translation, clip.sample(0.5).root_translation);
        // Over several passes no step between 1/120 s samples is much larger than the clip's own.
        let clip_step = 0.01 * 30.0 / 120.0;
        let mut previous = looped.sample(0.0);
        for i in 1..(120 * 10) {
            let pose = looped.sample(i as f32 / 120.0);
            let step = pose.root_translation.distance(previous.root_translation);
            assert!(step < 6.0 * clip_step, "step {step} at {} s", i as f32 / 120.0);
            previous = pose;
        }
        // And it does come back: later times stay inside the looped part.
        let late = looped.sample(100.0).root_translation.x;
        assert!(late >= clip.sample(1.0).root_translation.x - 1e-4, "{late}");
    }

    #[test]
    fn refuses_a_loop_that_does_not_fit() {
        assert!(LoopedClip::new(ramp(), 2.5, 0.3).is_err());
        assert!(LoopedClip::new(ramp(), f32::NAN, 0.3).is_err());
        assert!(LoopedClip::new(ramp(), 0.0, -1.0).is_err());
    }
}
