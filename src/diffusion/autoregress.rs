//! Autoregressive generation without length limit: a plan (pelvis waypoints at frames, hand anchors,
//! labels per frame, scene points) becomes as many segments as it needs, each window starting with the
//! last `prefix` frames of what was generated before. [`MotionGenerator`] is a steppable state
//! machine over the segments (the plugin advances it within a frame budget and plays the frames
//! already finished); [`generate`] runs it to the end.
//!
//! Each segment's features become poses through [`features_to_poses`]: body rotations from the
//! rotation block, the root from the integrated velocities, then the arms bent by IK so the wrists
//! sit where the position block (the one guidance steers) puts them, with the wrist rotation from the
//! hand block.

use std::sync::Arc;

use bevy::math::{Quat, Vec2, Vec3};
use serde::Serialize;

use crate::diffusion::cleanup::{Cleanup, CleanupInputs};
use crate::diffusion::layout::{CONTROL_DIM, MASK_PELVIS, controls_to_window_frame, hand_control, hand_mask};
use crate::diffusion::plan::{FINGER_HOLD_MARGIN, FingerHold, MotionPlan, PelvisAnchor, walk_anchors};
use crate::diffusion::sampler::{GuidanceConfig, SampleError, Sampler, ScoMoGen, Segment, SegmentRequest};
use crate::motion::{
    ActionLabel, FEATURE_DIM, MotionClip, MotionFeatures, ROOT_ANG_VEL, RootState, decode_clip, encode_clip, hand_range,
};
use crate::skeleton::ik::{TwoBoneChain, lean_towards, set_world_rotation, solve_arm_hinge};
use crate::skeleton::rotation::{heading_of, quat_from_6d, quat_to_6d};
use crate::skeleton::{Hand, JOINT_COUNT, PELVIS, Pose, Skeleton};

/// Features of a run of poses (the first pose only provides velocities for the second).
fn features_of(poses: &[Pose], skeleton: &Skeleton) -> MotionFeatures {
    let clip = MotionClip::from_poses("prefix", poses, ActionLabel::Idle);
    encode_clip(&clip, skeleton)
}

/// Turns a segment's features (window frame, root `root`) into world poses (see the module docs).
pub fn features_to_poses(features: &[f32], root: RootState, skeleton: &Skeleton) -> Vec<Pose> {
    let mf = MotionFeatures { start: root, data: features.to_vec() };
    let clip = decode_clip(&mf, ActionLabel::Idle);
    let positions = crate::motion::decode_positions(&mf, skeleton);
    let n = clip.frame_count();
    // The integrated heading per frame, as the decoders integrate it.
    let headings: Vec<f32> = (0..n)
        .scan(root.heading, |h, f| {
            if f > 0 {
                *h += mf.frame(f)[ROOT_ANG_VEL];
            }
            Some(*h)
        })
        .collect();
    let mut out = Vec::with_capacity(n);
    for f in 0..n {
        let mut pose = clip.pose(f);
        let x = &features[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
        let h = Quat::from_rotation_y(headings[f]);
        for hand in Hand::BOTH {
            let target = positions[f * JOINT_COUNT + hand.wrist()];
            let w = skeleton.forward_kinematics(&pose);
            let chain = TwoBoneChain::arm(hand);
            // Keep the decoded elbow's swivel; a nearly straight arm bends back and down, as arms do.
            let pole = w.positions[chain.mid] + h * Vec3::new(0.0, -0.001, -0.002);
            // Only where rotations and positions disagree: a solve of a straight arm would bend it a little.
            if w.positions[hand.wrist()].distance(target) > 0.005 {
                lean_towards(skeleton, &mut pose, hand, target);
                solve_arm_hinge(skeleton, &mut pose, hand, target, pole);
            }
            let w = skeleton.forward_kinematics(&pose);
            let r = hand_range(hand).start;
            let wrist_world = h * quat_from_6d(&x[r..r + 6]);
            set_world_rotation(&mut pose, &w.rotations, hand.wrist(), wrist_world);
            // Fingers are stored relative to the heading frame: re-express them under the new wrist.
            let w = skeleton.forward_kinematics(&pose);
            let mut world = w.rotations.clone();
            for (k, j) in hand.fingers().enumerate() {
                let fw = h * quat_from_6d(&x[r + (k + 1) * 6..r + (k + 2) * 6]);
                let parent = crate::skeleton::PARENTS[j].expect("fingers have parents");
                pose.local_rotations[j] = (world[parent].inverse() * fw).normalize();
                world[j] = fw;
            }
        }
        out.push(pose);
    }
    out
}

/// Per-segment timing.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SegmentTiming {
    /// Wall time from starting the segment's sampler to its last step (ms), time between steps included.
    pub sample_ms: f64,
}

/// A steppable generation over segments.
pub struct MotionGenerator {
    model: Arc<ScoMoGen>,
    plan: MotionPlan,
    skeleton: Skeleton,
    /// `prefix` copies of the start pose, then every generated frame.
    poses: Vec<Pose>,
    current: Option<(Sampler, RootState, std::time::Instant)>,
    segments_done: usize,
    timings: Vec<SegmentTiming>,
    cancelled: bool,
}

impl MotionGenerator {
    /// Starts generating `plan` (nothing is sampled until [`MotionGenerator::step`]). Errors with
    /// [`SampleError::InvalidRequest`] when the plan has no frames or a non-finite start pose or pelvis anchor.
    pub fn new(model: Arc<ScoMoGen>, plan: MotionPlan) -> Result<Self, SampleError> {
        if plan.labels.is_empty() {
            return Err(SampleError::InvalidRequest("the plan generates no frames".into()));
        }
        if !plan.start.is_finite() || plan.pelvis.iter().any(|a| !a.position.is_finite()) {
            return Err(SampleError::InvalidRequest("non-finite start pose or anchor".into()));
        }
        let prefix = model.config.prefix;
        let poses = vec![plan.start.clone(); prefix];
        Ok(Self {
            model,
            plan,
            skeleton: Skeleton::canonical(),
            poses,
            current: None,
            segments_done: 0,
            timings: Vec::new(),
            cancelled: false,
        })
    }

    /// Frames the plan asks for.
    pub fn total_frames(&self) -> usize {
        self.plan.labels.len()
    }

    /// Segments the plan needs.
    pub fn total_segments(&self) -> usize {
        self.total_frames().div_ceil(self.model.config.frames)
    }

    /// Frames generated so far (complete segments only).
    pub fn frames_ready(&self) -> usize {
        (self.poses.len() - self.model.config.prefix).min(self.total_frames())
    }

    /// Whether every segment is generated, or the generation was cancelled.
    pub fn is_done(&self) -> bool {
        self.cancelled || self.segments_done >= self.total_segments()
    }

    /// Stops the generation: the current segment's sampler is cancelled and later steps return
    /// [`SampleError::Cancelled`]; the frames already generated stay available.
    pub fn cancel(&mut self) {
        self.cancelled = true;
        if let Some((s, _, _)) = self.current.as_mut() {
            s.cancel();
        }
    }

    /// Timing of each finished segment, in order.
    pub fn timings(&self) -> &[SegmentTiming] {
        &self.timings
    }

    /// The generated poses so far (world), frame 0 first.
    pub fn poses(&self) -> &[Pose] {
        let p = self.model.config.prefix;
        &self.poses[p..p + self.frames_ready()]
    }

    /// The segment's request: prefix features, labels, hints and scene points in the window frame.
    fn request(&self, k: usize) -> SegmentRequest {
        let cfg = &self.model.config;
        let (p, n, l) = (cfg.prefix, cfg.frames, cfg.window());
        // Internal index of the window's first frame; output frame f is internal f + p.
        let first = k * n;
        let root = {
            let pose = &self.poses[first];
            RootState {
                position: [pose.root_translation.x, pose.root_translation.z],
                heading: heading_of(pose.local_rotations[PELVIS]),
            }
        };
        let tail_start = first.saturating_sub(1);
        let feats = features_of(&self.poses[tail_start..first + p], &self.skeleton);
        let skip = first - tail_start;
        let prefix = feats.data[skip * FEATURE_DIM..].to_vec();
        let out_frame = |i: usize| (first + i).checked_sub(p);
        let labels = (0..l)
            .map(|i| {
                out_frame(i).map_or(ActionLabel::Idle, |f| {
                    self.plan.labels.get(f).copied().unwrap_or(*self.plan.labels.last().expect("non-empty"))
                })
            })
            .collect();
        let mut controls = vec![0.0f32; l * CONTROL_DIM];
        let mut mask = vec![0u8; l];
        let window_index = |frame: usize| (frame + p).checked_sub(first).filter(|i| *i >= p && *i < l);
        for a in &self.plan.pelvis {
            if let Some(i) = window_index(a.frame) {
                controls[i * CONTROL_DIM..i * CONTROL_DIM + 3].copy_from_slice(&a.position.to_array());
                mask[i] |= MASK_PELVIS;
            }
        }
        // Anchors past the plan's end still steer the last segment's final frames.
        for a in &self.plan.hands {
            if let Some(i) = window_index(a.frame) {
                let (pos, rot) = hand_control(a.hand);
                controls[i * CONTROL_DIM + pos.start..i * CONTROL_DIM + pos.end]
                    .copy_from_slice(&a.wrist_position.to_array());
                controls[i * CONTROL_DIM + rot.start..i * CONTROL_DIM + rot.end]
                    .copy_from_slice(&quat_to_6d(a.wrist_rotation));
                mask[i] |= hand_mask(a.hand);
            }
        }
        controls_to_window_frame(&mut controls, root);
        let headings = self
            .plan
            .headings
            .iter()
            .filter_map(|a| window_index(a.frame).map(|i| (i, a.heading - root.heading)))
            .collect();
        // Scene points: 0.2-1.8 m high, within reach of this window's part of the route.
        let inv = Quat::from_rotation_y(-root.heading);
        let origin = Vec3::new(root.position[0], 0.0, root.position[1]);
        let corridor: Vec<Vec3> = std::iter::once(self.poses[first + p - 1].root_translation)
            .chain(self.plan.pelvis.iter().filter(|a| window_index(a.frame).is_some()).map(|a| a.position))
            .collect();
        let scene_points = self
            .plan
            .scene_points
            .iter()
            .filter(|q| q.y > 0.2 && q.y < 1.8)
            .filter(|q| corridor.iter().any(|c| Vec2::new(c.x - q.x, c.z - q.z).length() < 1.6))
            .map(|q| inv * (*q - origin))
            .collect();
        SegmentRequest {
            prefix,
            labels,
            controls,
            mask,
            headings,
            scene_points,
            seed: self.plan.seed.wrapping_add(k as u64 * 0x9E37_79B9),
            guidance: self.plan.guidance.clone(),
        }
    }

    /// Advances one denoising step of the current segment (starting the next one when needed).
    /// Returns true when the whole plan is done.
    pub fn step(&mut self) -> Result<bool, SampleError> {
        if self.cancelled {
            return Err(SampleError::Cancelled);
        }
        if self.is_done() {
            return Ok(true);
        }
        if self.current.is_none() {
            let k = self.segments_done;
            let req = self.request(k);
            let first = k * self.model.config.frames;
            let root = {
                let pose = &self.poses[first];
                RootState {
                    position: [pose.root_translation.x, pose.root_translation.z],
                    heading: heading_of(pose.local_rotations[PELVIS]),
                }
            };
            self.current = Some((Sampler::new(Arc::clone(&self.model), req)?, root, std::time::Instant::now()));
        }
        let (sampler, _, _) = self.current.as_mut().expect("a segment is being sampled");
        sampler.step()?;
        if sampler.is_finished() {
            let (mut sampler, root, started) = self.current.take().expect("current segment");
            let segment: Segment = sampler.take_segment().ok_or(SampleError::Finished)?;
            let p = self.model.config.prefix;
            // The network's own frames: the next segment continues from them, never from cleaned
            // frames, so the clean-up (`diffusion::cleanup`) stays a pure post-process.
            self.poses.extend(features_to_poses(&segment.features, root, &self.skeleton).into_iter().skip(p));
            self.timings.push(SegmentTiming { sample_ms: started.elapsed().as_secs_f64() * 1e3 });
            self.segments_done += 1;
        }
        Ok(self.is_done())
    }

    /// The network's clip: generated frames with the plan's labels, finger holds applied (fingers come
    /// from the grasp anchor, as in the paper), nothing else changed.
    pub fn clip(&self) -> MotionClip {
        let mut poses = self.poses().to_vec();
        apply_finger_holds(&mut poses, &self.plan.finger_holds);
        let mut clip = MotionClip::from_poses("scomogen", &poses, ActionLabel::Idle);
        clip.labels = self.plan.labels[..poses.len()].to_vec();
        clip
    }
}

/// Holds the fingers of each grasp, blending in over the margin before and out over the one after.
pub fn apply_finger_holds(poses: &mut [Pose], holds: &[FingerHold]) {
    let n = poses.len();
    for h in holds {
        let start = h.grasp_frame.saturating_sub(FINGER_HOLD_MARGIN);
        let end = (h.release_frame + FINGER_HOLD_MARGIN).min(n.saturating_sub(1));
        for f in start..=end.min(n.saturating_sub(1)) {
            let w = if f < h.grasp_frame {
                1.0 - (h.grasp_frame - f) as f32 / (FINGER_HOLD_MARGIN + 1) as f32
            } else if f > h.release_frame {
                1.0 - (f - h.release_frame) as f32 / (FINGER_HOLD_MARGIN + 1) as f32
            } else {
                1.0
            };
            for (k, j) in h.hand.fingers().enumerate() {
                let q = poses[f].local_rotations[j];
                poses[f].local_rotations[j] = q.slerp(h.fingers[k], w).normalize();
            }
        }
    }
}

/// Runs a plan to the end.
pub fn generate(model: Arc<ScoMoGen>, plan: MotionPlan) -> Result<(MotionClip, Vec<SegmentTiming>), SampleError> {
    let mut g = MotionGenerator::new(model, plan)?;
    while !g.step()? {}
    Ok((g.clip(), g.timings().to_vec()))
}

/// Settings of [`walk_along`].
#[derive(Clone, Debug)]
pub struct WalkOptions {
    /// Walking speed (m/s, at least 0.1); it spaces the waypoints' frames.
    pub speed: f32,
    /// Action label of the frames before arrival; the standing frames after it are [`ActionLabel::Idle`].
    pub label: ActionLabel,
    /// Seed of the sampling noise ([`MotionPlan::seed`]).
    pub seed: u64,
    /// Scene points (world, m) for the guidance's scene term; empty for open ground.
    pub scene_points: Vec<Vec3>,
    /// Gradient guidance of every segment.
    pub guidance: GuidanceConfig,
}

/// A generated walk: the network's frames and the played ones (after [`Cleanup`]).
#[derive(Clone, Debug)]
pub struct WalkResult {
    /// What the network made (sampling and guidance, nothing after).
    pub network: MotionClip,
    /// What a character plays: `network` with footsteps.
    pub clip: MotionClip,
    /// The pelvis waypoints the walk followed (every [`WAYPOINT_SPACING`] m, then the stand at the goal).
    pub anchors: Vec<PelvisAnchor>,
    /// Segments generated.
    pub segments: usize,
    /// Median wall time of one segment (all denoising steps, both branches, guidance).
    pub sample_ms_per_segment: f64,
    /// Seconds of motion per second of sampling.
    pub realtime_factor: f64,
}

/// Pelvis height of the waypoints of a walk: the median walking pelvis of the corpus (0.79-0.92 m
/// from the 5th to the 95th percentile; standing: 0.91 m).
pub const WALK_PELVIS_HEIGHT: f32 = 0.86;
/// Spacing of pelvis waypoints along a route (m), as in the paper.
pub const WAYPOINT_SPACING: f32 = 0.5;
/// Frames of standing still after arriving.
pub const ARRIVAL_IDLE_FRAMES: usize = 20;

/// Mean horizontal distance from the clip's pelvis to each anchor at its frame (anchors past the clip
/// are skipped).
pub fn pelvis_anchor_error(clip: &MotionClip, anchors: &[PelvisAnchor]) -> f32 {
    let errs: Vec<f32> = anchors
        .iter()
        .filter(|a| a.frame < clip.frame_count())
        .map(|a| {
            let p = clip.root_translations[a.frame];
            Vec2::new(p.x - a.position.x, p.z - a.position.z).length()
        })
        .collect();
    if errs.is_empty() { 0.0 } else { errs.iter().sum::<f32>() / errs.len() as f32 }
}

/// A standing start at `points[0]` facing `points[1]`.
pub fn start_pose_facing(points: &[Vec2], skeleton: &Skeleton) -> Pose {
    let mut pose = crate::skeleton::standing_pose(skeleton);
    let (a, b) = (points[0], points.get(1).copied().unwrap_or(points[0] + Vec2::Y));
    let d = b - a;
    pose.local_rotations[PELVIS] = Quat::from_rotation_y(d.x.atan2(d.y)) * pose.local_rotations[PELVIS];
    pose.root_translation = Vec3::new(a.x, pose.root_translation.y, a.y);
    pose
}

/// Walks a floor polyline: waypoints every [`WAYPOINT_SPACING`] at `speed`, then a short stand.
pub fn walk_along(model: Arc<ScoMoGen>, points: &[Vec2], opts: &WalkOptions) -> Result<WalkResult, SampleError> {
    if points.len() < 2 || points.iter().any(|p| !p.is_finite()) {
        return Err(SampleError::InvalidRequest("a walk needs at least two finite points".into()));
    }
    let skeleton = Skeleton::canonical();
    let (anchors, frames) = walk_anchors(points, opts.speed, WAYPOINT_SPACING, WALK_PELVIS_HEIGHT, ARRIVAL_IDLE_FRAMES);
    let arrive = frames - ARRIVAL_IDLE_FRAMES - 1;
    let labels = (0..frames).map(|f| if f < arrive { opts.label } else { ActionLabel::Idle }).collect();
    let plan = MotionPlan {
        start: start_pose_facing(points, &skeleton),
        labels,
        pelvis: anchors.clone(),
        headings: Vec::new(),
        hands: Vec::new(),
        finger_holds: Vec::new(),
        scene_points: opts.scene_points.clone(),
        floor_y: 0.0,
        seed: opts.seed,
        guidance: opts.guidance.clone(),
    };
    let started = std::time::Instant::now();
    let (network, timings) = generate(model, plan)?;
    let wall = started.elapsed().as_secs_f64();
    let mut ms: Vec<f64> = timings.iter().map(|t| t.sample_ms).collect();
    ms.sort_by(f64::total_cmp);
    let frames: Vec<Pose> = (0..network.frame_count()).map(|f| network.pose(f)).collect();
    let played = Cleanup::default().push(&skeleton, &frames, true, &CleanupInputs::default());
    let mut clip = MotionClip::from_poses("scomogen", &played, ActionLabel::Idle);
    clip.labels = network.labels.clone();
    Ok(WalkResult {
        realtime_factor: network.duration_s() as f64 / wall.max(1e-9),
        sample_ms_per_segment: ms.get(ms.len() / 2).copied().unwrap_or(0.0),
        segments: timings.len(),
        anchors,
        network,
        clip,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walk_anchors_follow_arc_length_at_the_given_speed() {
        let pts = [Vec2::ZERO, Vec2::new(3.0, 0.0), Vec2::new(3.0, 2.0)];
        let (a, frames) = walk_anchors(&pts, 1.0, 0.5, 0.9, 30);
        // 5 m at 1 m/s: 150 frames, then 30 idle.
        assert_eq!(frames, 181);
        assert_eq!(a[0].frame, 15);
        assert!((a[0].position - Vec3::new(0.5, 0.9, 0.0)).length() < 1e-5);
        assert_eq!(a.iter().filter(|x| x.frame == 150).count(), 1);
        assert_eq!(a.last().unwrap().frame, 180);
        assert!((a.last().unwrap().position - Vec3::new(3.0, 0.9, 2.0)).length() < 1e-5);
    }

    #[test]
    fn features_to_poses_reproduces_encoded_motion() {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..20)
            .map(|f| {
                let mut p = Pose::rest(&sk);
                p.local_rotations[PELVIS] = Quat::from_rotation_y(0.3 + 0.02 * f as f32);
                p.local_rotations[crate::skeleton::LEFT_ELBOW] = Quat::from_rotation_y(-0.6);
                p.root_translation += Vec3::new(0.01 * f as f32, 0.0, 0.03 * f as f32);
                p
            })
            .collect();
        let clip = MotionClip::from_poses("t", &poses, ActionLabel::Walk);
        let feats = encode_clip(&clip, &sk);
        let back = features_to_poses(&feats.data, feats.start, &sk);
        for (a, b) in poses.iter().zip(&back) {
            let (wa, wb) = (sk.forward_kinematics(a), sk.forward_kinematics(b));
            for j in 0..JOINT_COUNT {
                assert!(wa.positions[j].distance(wb.positions[j]) < 2e-3, "joint {j}");
            }
        }
    }

    #[test]
    fn finger_holds_blend_in_and_out() {
        let sk = Skeleton::canonical();
        let mut poses: Vec<Pose> = (0..40).map(|_| Pose::rest(&sk)).collect();
        let fist = crate::skeleton::finger_curl_rotations(&sk, Hand::Right, 1.0);
        apply_finger_holds(
            &mut poses,
            &[FingerHold { hand: Hand::Right, grasp_frame: 10, release_frame: 20, fingers: fist }],
        );
        let j = Hand::Right.fingers().start + 4;
        let k = 4;
        assert!(poses[15].local_rotations[j].angle_between(fist[k]) < 1e-4);
        assert!(poses[2].local_rotations[j].angle_between(Quat::IDENTITY) < 1e-4);
        let mid = poses[7].local_rotations[j].angle_between(Quat::IDENTITY);
        assert!(mid > 0.05 && mid < fist[k].angle_between(Quat::IDENTITY));
    }
}
