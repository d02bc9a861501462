//! The checks every corpus clip must pass, measured per clip and summed over a corpus: foot skating,
//! joint jumps, joint limits, hand-to-object distance at grasp frames and finiteness. Bone lengths are
//! constant by construction (clips store rotations only).

use bevy::math::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::corpus::{ClipSource, CorpusClip};
use crate::motion::ObjectTrack;
use crate::motion::metrics::foot_skating_ratio;
use crate::skeleton::{FINGERTIP_LENGTHS, Hand, JOINT_COUNT, JOINT_NAMES, Skeleton};

/// Measurements of one clip.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClipQuality {
    /// The clip's name, so that a summary can say where its worst values are.
    #[serde(default)]
    pub clip: String,
    /// Number of frames in the clip.
    pub frames: usize,
    /// Share of frames (0..=1) in which a grounded foot skates, per [`foot_skating_ratio`].
    pub foot_skating_ratio: f32,
    /// Largest distance any joint moves between two frames (m).
    pub max_joint_step: f32,
    /// Where that step is: the joint and the frame it arrives at (the step is from the frame before).
    #[serde(default)]
    pub max_joint_step_joint: usize,
    /// The frame that largest step arrives at.
    #[serde(default)]
    pub max_joint_step_frame: usize,
    /// Largest (over grasp events) distance from the grasping hand to the object surface at the grasp
    /// frame (m); 0 when the clip has no grasp.
    pub max_grasp_distance: f32,
    /// Frames with at least one joint beyond its rotation limit by more than [`LIMIT_TOLERANCE`].
    pub limit_violation_frames: usize,
    /// Largest excess of any joint over its limit in any frame (rad; 0 without limits).
    #[serde(default)]
    pub max_limit_excess: f32,
    /// Whether the clip passes [`crate::motion::MotionClip::validate`] (consistent lengths, finite values,
    /// unit quaternions) and its object track, if any, is finite with one entry per frame.
    pub finite: bool,
}

/// Slack on joint limits before a frame counts as violating them (rad).
pub const LIMIT_TOLERANCE: f32 = 0.05;

/// Signed distance from `p` to an object's surface, with the object approximated by its kind's
/// primitive: an upright cylinder (bottle, cup, can, bowl) or a box (mouse, book, anything else).
pub fn object_surface_distance(kind: &str, size: Vec3, base: Vec3, rotation: Quat, p: Vec3) -> f32 {
    let local = rotation.inverse() * (p - base) - Vec3::Y * (size.y * 0.5);
    let half = size * 0.5;
    match kind {
        "bottle" | "cup" | "can" | "bowl" => {
            let radius = half.x.min(half.z);
            let radial = Vec3::new(local.x, 0.0, local.z).length() - radius;
            let vertical = local.y.abs() - half.y;
            let outside = Vec3::new(radial.max(0.0), vertical.max(0.0), 0.0).length();
            outside + radial.max(vertical).min(0.0)
        }
        _ => {
            let q = local.abs() - half;
            q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
        }
    }
}

/// The points of a hand that can touch an object: the wrist (palm), every finger joint and fingertip.
pub fn hand_contact_points(skeleton: &Skeleton, positions: &[Vec3], rotations: &[Quat], hand: Hand) -> Vec<Vec3> {
    let mut points = vec![positions[hand.wrist()]];
    for (finger, first) in hand.fingers().step_by(3).enumerate() {
        points.extend_from_slice(&positions[first..first + 3]);
        let last = first + 2;
        let dir = skeleton.offsets[last].normalize_or(Vec3::X);
        points.push(positions[last] + rotations[last] * dir * FINGERTIP_LENGTHS[finger]);
    }
    points
}

/// Distance from a hand to the object at a frame: the smallest |signed distance| over its contact
/// points (a fingertip resting on the surface reads 0).
pub fn hand_object_distance(
    skeleton: &Skeleton,
    positions: &[Vec3],
    rotations: &[Quat],
    hand: Hand,
    object: &ObjectTrack,
    frame: usize,
) -> f32 {
    hand_contact_points(skeleton, positions, rotations, hand)
        .into_iter()
        .map(|p| {
            object_surface_distance(&object.kind, object.size, object.positions[frame], object.rotations[frame], p)
                .abs()
        })
        .fold(f32::INFINITY, f32::min)
}

/// Measures one clip. `limits` returns the worst violation (rad) of a pose, when joint limits are known.
pub fn check_clip(
    clip: &CorpusClip,
    skeleton: &Skeleton,
    limits: Option<&dyn Fn(&crate::skeleton::Pose) -> f32>,
) -> ClipQuality {
    let c = &clip.clip;
    let n = c.frame_count();
    let finite = c.validate().is_ok()
        && clip.object.as_ref().is_none_or(|o| o.positions.iter().all(|p| p.is_finite()) && o.positions.len() == n);
    let mut positions = vec![Vec3::ZERO; n * JOINT_COUNT];
    let mut rotations = vec![Quat::IDENTITY; n * JOINT_COUNT];
    for f in 0..n {
        let range = f * JOINT_COUNT..(f + 1) * JOINT_COUNT;
        skeleton.forward_kinematics_into(&c.pose(f), &mut positions[range.clone()], &mut rotations[range]);
    }
    let (max_joint_step, max_joint_step_frame, max_joint_step_joint) = (1..n)
        .flat_map(|f| (0..JOINT_COUNT).map(move |j| (f, j)))
        .map(|(f, j)| (positions[f * JOINT_COUNT + j].distance(positions[(f - 1) * JOINT_COUNT + j]), f, j))
        .fold((0.0f32, 0, 0), |best, x| if x.0 > best.0 { x } else { best });
    let mut max_grasp_distance = 0.0f32;
    if let Some(object) = &clip.object {
        for g in &clip.grasps {
            if g.grasp_frame < n && object.positions.len() == n {
                let range = g.grasp_frame * JOINT_COUNT..(g.grasp_frame + 1) * JOINT_COUNT;
                let d = hand_object_distance(
                    skeleton,
                    &positions[range.clone()],
                    &rotations[range],
                    g.hand,
                    object,
                    g.grasp_frame,
                );
                max_grasp_distance = max_grasp_distance.max(d);
            } else {
                max_grasp_distance = f32::INFINITY;
            }
        }
    }
    let excess: Vec<f32> = limits.map_or_else(Vec::new, |worst| (0..n).map(|f| worst(&c.pose(f))).collect());
    ClipQuality {
        clip: c.name.clone(),
        frames: n,
        foot_skating_ratio: foot_skating_ratio(&positions, c.fps, 0.0),
        max_joint_step,
        max_joint_step_joint,
        max_joint_step_frame,
        max_grasp_distance,
        limit_violation_frames: excess.iter().filter(|&&e| e > LIMIT_TOLERANCE).count(),
        max_limit_excess: excess.iter().copied().fold(0.0f32, f32::max),
        finite,
    }
}

/// Totals over a set of clips, split by source.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct QualitySummary {
    /// Number of clips summarized.
    pub clips: usize,
    /// Frames summed over the clips.
    pub frames: usize,
    /// Frame-weighted mean foot skating ratio.
    pub foot_skating_ratio: f32,
    /// Largest distance any joint moves between two frames, over all clips (m).
    pub max_joint_step: f32,
    /// Where the largest joint step is: clip (its name, which need not be unique, and its index in the
    /// clips summarized, which is its file number in a saved corpus), joint name and frame.
    pub max_joint_step_clip: String,
    /// Index of that clip among the clips summarized.
    pub max_joint_step_clip_index: usize,
    /// Name of the joint making that step (`?` for an unknown index).
    pub max_joint_step_joint: String,
    /// Frame of that clip the step arrives at.
    pub max_joint_step_frame: usize,
    /// Largest hand-to-object-surface distance at a grasp frame over all clips (m; infinite when a grasp
    /// frame lies outside its clip or the object track).
    pub max_grasp_distance: f32,
    /// Frames (summed over clips) with a joint beyond its limit by more than [`LIMIT_TOLERANCE`], the
    /// clips they are in and the largest excess (rad).
    pub limit_violation_frames: usize,
    /// Clips with at least one such frame.
    pub limit_violation_clips: usize,
    /// Largest excess of any joint over its limit (rad).
    pub max_limit_excess: f32,
    /// Clips that failed the finiteness check ([`ClipQuality::finite`] false).
    pub nonfinite_clips: usize,
}

impl QualitySummary {
    /// Totals over the given clip measurements, indexed in iteration order.
    pub fn of<'a>(items: impl IntoIterator<Item = &'a ClipQuality>) -> Self {
        Self::of_indexed(items.into_iter().enumerate())
    }

    /// [`QualitySummary::of`] with each clip's index (reported with the largest joint step).
    pub fn of_indexed<'a>(items: impl IntoIterator<Item = (usize, &'a ClipQuality)>) -> Self {
        let mut s = Self::default();
        let mut skating = 0.0f64;
        for (index, q) in items {
            s.clips += 1;
            s.frames += q.frames;
            skating += q.foot_skating_ratio as f64 * q.frames as f64;
            if q.max_joint_step > s.max_joint_step {
                s.max_joint_step = q.max_joint_step;
                s.max_joint_step_clip = q.clip.clone();
                s.max_joint_step_clip_index = index;
                s.max_joint_step_joint = JOINT_NAMES.get(q.max_joint_step_joint).copied().unwrap_or("?").to_string();
                s.max_joint_step_frame = q.max_joint_step_frame;
            }
            s.max_grasp_distance = s.max_grasp_distance.max(q.max_grasp_distance);
            s.limit_violation_frames += q.limit_violation_frames;
            s.limit_violation_clips += (q.limit_violation_frames > 0) as usize;
            s.max_limit_excess = s.max_limit_excess.max(q.max_limit_excess);
            s.nonfinite_clips += (!q.finite) as usize;
        }
        s.foot_skating_ratio = (skating / s.frames.max(1) as f64) as f32;
        s
    }

    /// Summaries of the real and the synthetic clips of a checked corpus.
    pub fn by_source(clips: &[CorpusClip], quality: &[ClipQuality]) -> (Self, Self) {
        let pick = |src: ClipSource| {
            Self::of_indexed(
                clips.iter().zip(quality).enumerate().filter(|(_, (c, _))| c.source == src).map(|(i, (_, q))| (i, q)),
            )
        };
        (pick(ClipSource::Real), pick(ClipSource::Synthetic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus::GraspEvent;
    use crate::motion::{ActionLabel, MotionClip};
    use crate::skeleton::Pose;

    #[test]
    fn cylinder_and_box_distances() {
        let base = Vec3::new(1.0, 0.8, 0.0);
        let size = Vec3::new(0.068, 0.25, 0.068);
        let d = object_surface_distance("bottle", size, base, Quat::IDENTITY, base + Vec3::new(0.034, 0.1, 0.0));
        assert!(d.abs() < 1e-5);
        let d = object_surface_distance("bottle", size, base, Quat::IDENTITY, base + Vec3::new(0.0, 0.1, 0.0));
        assert!((d + 0.034).abs() < 1e-5, "inside by the radius: {d}");
        let d =
            object_surface_distance("book", Vec3::new(0.17, 0.03, 0.24), base, Quat::IDENTITY, base + Vec3::Y * 0.13);
        assert!((d - 0.1).abs() < 1e-5);
    }

    #[test]
    fn a_grasp_far_from_the_object_is_measured_as_far() {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..10).map(|_| Pose::rest(&sk)).collect();
        let clip = MotionClip::from_poses("stand", &poses, ActionLabel::Grasp);
        let wrist = sk.rest_positions()[Hand::Right.wrist()];
        let object = |at: Vec3| ObjectTrack {
            kind: "can".into(),
            size: Vec3::new(0.066, 0.12, 0.066),
            positions: vec![at; 10],
            rotations: vec![Quat::IDENTITY; 10],
        };
        let mut c = CorpusClip::synthetic(clip);
        c.grasps.push(GraspEvent { hand: Hand::Right, grasp_frame: 5, release_frame: 9 });
        c.object = Some(object(wrist + Vec3::new(0.0, -0.5, 0.0)));
        let q = check_clip(&c, &sk, None);
        assert!(q.finite && q.foot_skating_ratio == 0.0 && q.max_joint_step < 1e-6);
        assert!(q.max_grasp_distance > 0.3, "{}", q.max_grasp_distance);
        // The can held right under the wrist, touching it.
        c.object = Some(object(wrist - Vec3::Y * 0.12));
        assert!(check_clip(&c, &sk, None).max_grasp_distance < 1e-3);
    }
}
