//! Per-frame rules applied to generated frames: the root bent onto the planned pelvis anchors, the
//! finger holds, and the handled object's pose.

use bevy::math::{Quat, Vec2, Vec3};

use crate::diffusion::plan::{FINGER_HOLD_MARGIN, FingerHold, PelvisAnchor};
use crate::grasp::ObjectPose;
use crate::grasp::select::GraspOutcome;
use crate::scene::ObjectId;
use crate::skeleton::Hand;

/// Horizontal root correction: at each pelvis anchor the generated pelvis is moved onto the anchor;
/// between anchors the offset is interpolated linearly (zero at frame 0, where the character stands);
/// after the last anchor it is held. A frame is final once the anchor after it has been generated.
#[derive(Clone, Debug)]
pub struct RootCorrection {
    enabled: bool,
    /// (frame, planned floor position), by frame, one per frame.
    anchors: Vec<(usize, Vec2)>,
    /// Residual (planned - generated) of each anchor, once its frame exists.
    residuals: Vec<Option<Vec2>>,
}

impl RootCorrection {
    /// Whether the root is corrected at all.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// A correction onto the floor positions of `anchors` (any order; of anchors sharing a frame the last
    /// is kept). With `enabled` false every offset is zero and every generated frame is final at once.
    pub fn new(anchors: &[PelvisAnchor], enabled: bool) -> Self {
        let mut a: Vec<(usize, Vec2)> =
            anchors.iter().map(|p| (p.frame, Vec2::new(p.position.x, p.position.z))).collect();
        a.sort_by_key(|p| p.0);
        // Keep the last of anchors sharing a frame.
        let mut anchors: Vec<(usize, Vec2)> = Vec::with_capacity(a.len());
        for p in a {
            match anchors.last_mut() {
                Some(last) if last.0 == p.0 => *last = p,
                _ => anchors.push(p),
            }
        }
        let residuals = vec![None; anchors.len()];
        Self { enabled, anchors, residuals }
    }

    /// Records the residuals of the anchors whose frames are among `pelvis` (generated floor positions).
    pub fn observe(&mut self, pelvis: &[Vec2]) {
        for (k, (frame, target)) in self.anchors.iter().enumerate() {
            if self.residuals[k].is_none()
                && let Some(p) = pelvis.get(*frame)
            {
                self.residuals[k] = Some(*target - *p);
            }
        }
    }

    /// How many of `generated` frames are final (`done`: no more frames will come).
    pub fn finalizable(&self, generated: usize, done: bool) -> usize {
        if !self.enabled || done {
            return generated;
        }
        match self.anchors.iter().position(|(f, _)| *f >= generated) {
            None => generated,
            Some(0) => 0,
            Some(k) => (self.anchors[k - 1].0 + 1).min(generated),
        }
    }

    /// The horizontal offset of frame `frame`.
    pub fn offset(&self, frame: usize) -> Vec2 {
        if !self.enabled {
            return Vec2::ZERO;
        }
        let next = self.anchors.iter().position(|(f, _)| *f >= frame);
        let (f0, r0) = match next.map_or(self.anchors.len(), |k| k).checked_sub(1) {
            Some(k) => (self.anchors[k].0, self.residuals[k].unwrap_or(Vec2::ZERO)),
            None => (0, Vec2::ZERO),
        };
        match next {
            Some(k) => match self.residuals[k] {
                Some(r1) => {
                    let f1 = self.anchors[k].0;
                    if f1 <= f0 || f1 == frame { r1 } else { r0.lerp(r1, (frame - f0) as f32 / (f1 - f0) as f32) }
                }
                None => r0,
            },
            None => r0,
        }
    }
}

/// Weight of a finger hold at a frame: 1 from grasp to release, blended over the margins.
pub fn finger_hold_weight(hold: &FingerHold, frame: usize) -> f32 {
    let m = FINGER_HOLD_MARGIN;
    if frame + m < hold.grasp_frame || frame > hold.release_frame + m {
        0.0
    } else if frame < hold.grasp_frame {
        1.0 - (hold.grasp_frame - frame) as f32 / (m + 1) as f32
    } else if frame > hold.release_frame {
        1.0 - (frame - hold.release_frame) as f32 / (m + 1) as f32
    } else {
        1.0
    }
}

/// How the handled object moves: resting at `start` until the grasp, attached to the wrist (with
/// the offset the grasp anchors planned) until the release, resting at `target` after; blended from
/// resting into the hand over `blend_frames` after the grasp, and from the hand onto the target over
/// `blend_frames` before the release, so it never jumps and always ends exactly on its target.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectTrackRule {
    /// The handled object in the scene.
    pub id: ObjectId,
    /// Its kind (bottle, cup, mouse, book, bowl, can).
    pub kind: String,
    /// Its bounding size in its own frame (x, y, z, metres).
    pub size: Vec3,
    /// Where it rests until the grasp (for a re-plan while carrying: its pose at the switch).
    pub start: ObjectPose,
    /// Where it is put down and rests after the release.
    pub target: ObjectPose,
    /// The hand that holds it.
    pub hand: Hand,
    /// First plan frame attached to the wrist (0 for a re-plan while carrying).
    pub grasp_frame: usize,
    /// First plan frame resting at `target` again.
    pub release_frame: usize,
    /// Frames of the blends into and out of the hand (0: no blends).
    pub blend_frames: usize,
    /// The object's base centre and rotation in the wrist's frame.
    pub offset_position: Vec3,
    /// The object's rotation in the wrist's frame.
    pub offset_rotation: Quat,
}

impl ObjectTrackRule {
    /// The object's pose (base centre, rotation) at `frame`, with the wrist's world pose there.
    pub fn at(&self, frame: usize, wrist: (Vec3, Quat)) -> (Vec3, Quat) {
        let start = (self.start.position, Quat::from_rotation_y(self.start.yaw));
        let target = (self.target.position, Quat::from_rotation_y(self.target.yaw));
        if frame < self.grasp_frame {
            return start;
        }
        if frame >= self.release_frame {
            return target;
        }
        let (wp, wr) = wrist;
        let mut pose = (wp + wr * self.offset_position, (wr * self.offset_rotation).normalize());
        let b = self.blend_frames;
        let blend = |a: (Vec3, Quat), b: (Vec3, Quat), w: f32| (a.0.lerp(b.0, w), a.1.slerp(b.1, w).normalize());
        if frame < self.grasp_frame + b {
            let w = (frame - self.grasp_frame + 1) as f32 / (b + 1) as f32;
            pose = blend(start, pose, w);
        }
        if frame + b >= self.release_frame {
            let w = 1.0 - (self.release_frame - frame) as f32 / (b + 1) as f32;
            pose = blend(pose, target, w);
        }
        pose
    }

    /// Where the object rests when a task ends after `played` frames without finishing: where it was
    /// until it has been put down, at its target after.
    pub fn resting_after(&self, played: usize) -> ObjectPose {
        if played >= self.release_frame { self.target } else { self.start }
    }

    /// The object's pose in the hand (no blends) for the wrist's world pose.
    pub fn in_hand(&self, wrist: (Vec3, Quat)) -> (Vec3, Quat) {
        let (wp, wr) = wrist;
        (wp + wr * self.offset_position, (wr * self.offset_rotation).normalize())
    }
}

/// An object a character still holds when a task ends in the middle of carrying it (a cancel, a
/// route that closed for good) or after a walk with it: how it sits in the hand, the grasp that took
/// it, and where it rested before. The next task starts from it ([`super::TaskPlanner::plan_holding`]).
#[derive(Clone, Debug)]
pub struct HeldGrip {
    /// The object, its hand and its offset in the wrist's frame (the rule of the plan that held it).
    pub rule: ObjectTrackRule,
    /// The grasp it was taken with: its fingers stay closed, and putting it back reuses it.
    pub pick: GraspOutcome,
    /// Where it rested before it was taken (always a valid place to put it back).
    pub taken_from: ObjectPose,
}

impl HeldGrip {
    /// What `plan` holds at its frame `frame` (`None`: nothing in the hand there, or no pick-up
    /// grasp to hold it with). `taken_from`: where the object rested before the task took it.
    pub fn from_plan(plan: &super::TaskPlan, frame: usize, taken_from: ObjectPose) -> Option<Self> {
        let rule = plan.object_in_hand(frame)?;
        let pick = plan.pick.clone()?;
        Some(Self { rule: rule.clone(), pick, taken_from })
    }

    /// The grasp's fingers held closed over frames `0..frames` (for motion generated while the
    /// object stays in the hand).
    pub fn finger_hold(&self, frames: usize) -> FingerHold {
        let fingers = super::plan::fingers_of(&self.pick);
        FingerHold { hand: self.rule.hand, grasp_frame: 0, release_frame: frames, fingers }
    }
}
