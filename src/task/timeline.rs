//! A running task's frames as playback sees them, without an engine: the world poses and the
//! object's pose at each frame, the phases over them, re-plans spliced in, interpolated playback, the
//! order in which runners are stepped and where the object rests when the task ends.
//!
//! Frame indices are the task's (global): after a re-plan, the new plan's frame 0 is task frame
//! [`TaskTimeline::plan_offset`]. The Bevy layer holds one timeline per running task and only copies
//! what [`TaskTimeline::advance`] returns into the ECS.

use std::collections::VecDeque;
use std::sync::Arc;

use bevy::math::{Quat, Vec3};

use super::TaskPhase;
use super::plan::{FrameSpan, TaskPlan};
use super::runner::TaskRunner;
use super::track::ObjectTrackRule;
use crate::grasp::ObjectPose;
use crate::motion::FPS;
use crate::skeleton::Pose;

/// The frames of one task, ready for playback.
#[derive(Default)]
pub struct TaskTimeline {
    /// Ready frames (world poses) and the object's pose at each.
    pub frames: Vec<Pose>,
    /// The object's pose (base centre, rotation; world) at each ready frame; empty when no object is moved.
    pub object_poses: Vec<(Vec3, Quat)>,
    /// The task's frame count once every frame is generated.
    pub total_frames: usize,
    /// Whether the runner of the plan being played has generated all its frames.
    pub generation_done: bool,
    /// Seconds played.
    pub time_s: f32,
    /// Frames on which playback had to wait for the sampler.
    pub stalls: usize,
    /// The planned final pelvis position (world).
    pub planned_pelvis: Vec3,
    /// The task frame at which the object is let go, and where it is put down.
    pub release_frame: Option<usize>,
    /// The object's target pose (`None` when the task moves no object).
    pub target: Option<ObjectPose>,
    /// The phases over the task's frames.
    pub spans: Vec<FrameSpan>,
    /// The plan being played (route, waypoints, grasps; `None` while planning) and the task frame
    /// of its frame 0.
    pub plan: Option<Arc<TaskPlan>>,
    /// The task frame of the current plan's frame 0 (0 until a re-plan).
    pub plan_offset: usize,
    /// Where the frames appended after playback started begin, and whether playback had to wait for them.
    boundaries: VecDeque<(usize, bool)>,
    waiting: bool,
}

/// What one playback step shows: the interpolated pose and object pose, the phase, and the segment
/// switches it passed (frames appended after playback had started; `ready` of them were there before
/// playback reached them).
#[derive(Clone, Debug)]
pub struct PlaybackFrame {
    /// The frame playing and the blend weight towards the next one.
    pub frame: usize,
    /// Blend weight towards the next frame (0..=1).
    pub weight: f32,
    /// The pose blended between the frame and the next (world).
    pub pose: Pose,
    /// The object's blended pose (base centre, rotation); `None` when there is no object pose at the frame.
    pub object: Option<(Vec3, Quat)>,
    /// The phase of the frame playing.
    pub phase: TaskPhase,
    /// Playback waited this step (the sampler or a re-plan was behind).
    pub stalled: bool,
    /// Segment switches passed this step.
    pub segment_switches: u64,
    /// Of those, the ones whose frames were ready before playback reached them.
    pub segment_switches_ready: u64,
    /// The last frame of a fully generated task is playing.
    pub finished: bool,
}

/// The frame playing `time_s` into `frames` frames and the blend weight towards the next one.
/// Times within a thousandth of a frame of a frame's own time are that frame: playback clamped to
/// the last frame's time, `(n - 1) / FPS`, must play frame `n - 1` (in `f32` that time times `FPS`
/// can come out just below `n - 1`, and the task would never end).
pub fn playback_position(time_s: f32, frames: usize) -> (usize, f32) {
    let x = time_s * FPS;
    let x = if (x - x.round()).abs() < 1e-3 { x.round() } else { x };
    let i = (x.max(0.0).floor() as usize).min(frames.saturating_sub(1));
    (i, (x - i as f32).clamp(0.0, 1.0))
}

/// The order in which runners step, earliest deadline first: `leads` are `(seconds of ready frames
/// ahead of playback, key)`; at most `free` are returned, the ones about to run out first. (Stepping
/// every runner in turn would let a character about to run out wait behind ones seconds ahead.)
pub fn earliest_deadline_first<K: Copy>(leads: &mut [(f32, K)], free: usize) -> impl Iterator<Item = K> + '_ {
    leads.sort_by(|a, b| a.0.total_cmp(&b.0));
    leads.iter().take(free).map(|l| l.1)
}

impl TaskTimeline {
    /// The frame being played.
    pub fn current_frame(&self) -> usize {
        playback_position(self.time_s, self.frames.len()).0
    }

    /// The phase at a task frame ([`TaskPhase::Done`] past the last span).
    pub fn phase_at(&self, frame: usize) -> TaskPhase {
        self.spans.iter().find(|s| frame >= s.start && frame < s.end).map_or(TaskPhase::Done, |s| s.phase)
    }

    /// Seconds of ready frames ahead of playback (the sampling deadline).
    pub fn lead_s(&self) -> f32 {
        self.frames.len().saturating_sub(self.current_frame() + 1) as f32 / FPS
    }

    /// Takes over a plan whose frame 0 is task frame `offset` (0 for the first plan, the frame after
    /// the switch frame for a re-plan): its phases replace the old plan's from there on.
    pub fn adopt(&mut self, plan: Arc<TaskPlan>, offset: usize) {
        self.total_frames = offset + plan.total_frames();
        self.planned_pelvis = plan.final_pelvis;
        self.release_frame = plan.object.as_ref().map(|o| offset + o.release_frame);
        self.target = plan.object.as_ref().map(|o| o.target);
        self.spans.retain(|s| s.start < offset);
        if let Some(last) = self.spans.last_mut() {
            last.end = last.end.min(offset);
        }
        self.spans.extend(plan.spans.iter().map(|s| FrameSpan { start: s.start + offset, end: s.end + offset, ..*s }));
        self.plan = Some(plan);
        self.plan_offset = offset;
        self.generation_done = false;
    }

    /// Cuts the frames after task frame `after` for a re-plan that continues from it; the pose and
    /// object pose there are the new plan's start.
    pub fn splice_after(&mut self, after: usize) -> (Pose, Option<ObjectPose>) {
        self.frames.truncate(after + 1);
        self.object_poses.truncate(after + 1);
        self.boundaries.retain(|b| b.0 <= after);
        self.generation_done = false;
        let object =
            self.object_poses.get(after).map(|(p, q)| ObjectPose::new(*p, crate::skeleton::rotation::heading_of(*q)));
        (self.frames[after].clone(), object)
    }

    /// The switch frame of a re-plan `lead` frames ahead of playback, within the ready frames of the
    /// current plan (`None` while that plan has no frames yet).
    pub fn replan_frame(&self, lead: usize) -> Option<usize> {
        let last = self.frames.len().checked_sub(1)?;
        let after = (self.current_frame() + lead).max(self.plan_offset).min(last);
        (after >= self.plan_offset).then_some(after)
    }

    /// Appends the runner's frames that are new (the runner's frame `k` is task frame
    /// `plan_offset + k`). Returns the task frame of the first new object pose, for [`HeldObject`]
    /// placement on another rig.
    pub fn append_from(&mut self, runner: &TaskRunner) -> usize {
        let n = self.frames.len();
        let have = n.saturating_sub(self.plan_offset);
        if let Some(new) = runner.frames().get(have..).filter(|f| !f.is_empty()) {
            if n > 0 {
                self.boundaries.push_back((n, self.waiting));
                self.waiting = false;
            }
            self.frames.extend_from_slice(new);
        }
        let first = self.object_poses.len();
        let have = first.saturating_sub(self.plan_offset);
        if let Some(new) = runner.object_poses().get(have..) {
            self.object_poses.extend_from_slice(new);
        }
        first
    }

    /// Advances playback by `dt` seconds. `replanning`: a re-plan is being made (playback holds at
    /// the last ready frame until it is adopted). `None` while no frame is ready.
    pub fn advance(&mut self, dt: f32, replanning: bool) -> Option<PlaybackFrame> {
        let n = self.frames.len();
        if n == 0 {
            return None;
        }
        let last = (n - 1) as f32 / FPS;
        let mut t = self.time_s + dt;
        let mut stalled = false;
        if t > last {
            if !self.generation_done || replanning {
                self.stalls += 1;
                self.waiting = true;
                stalled = true;
            }
            t = last;
        }
        self.time_s = t;
        let (i, w) = playback_position(t, n);
        let x = i as f32 + w;
        let (mut switches, mut ready) = (0, 0);
        while let Some(&(b, waited)) = self.boundaries.front()
            && x > (b - 1) as f32
        {
            self.boundaries.pop_front();
            switches += 1;
            ready += u64::from(!waited);
        }
        let j = (i + 1).min(n - 1);
        let object = match (self.object_poses.get(i), self.object_poses.get(j)) {
            (Some(a), Some(b)) => Some((a.0.lerp(b.0, w), a.1.slerp(b.1, w).normalize())),
            _ => None,
        };
        Some(PlaybackFrame {
            frame: i,
            weight: w,
            pose: self.frames[i].interpolate(&self.frames[j], w),
            object,
            phase: self.phase_at(i),
            stalled,
            segment_switches: switches,
            segment_switches_ready: ready,
            finished: self.generation_done && !replanning && i + 1 >= n && n >= self.total_frames,
        })
    }

    /// Where the object rests when the task ends: at its target once it has been put down (or the
    /// task succeeded), otherwise back at `start`, where the task took it from. That place is always
    /// valid (the object stood there, and the scene kept it there while it was carried), unlike a
    /// drop under the hand, which may be over a gap or inside the furniture a route was closed by.
    pub fn resting_object(&self, succeeded: bool, start: ObjectPose) -> ObjectPose {
        let played = (self.time_s * FPS) as usize;
        match (succeeded, self.release_frame, self.target) {
            (true, _, Some(t)) => t,
            (false, Some(r), Some(t)) if played >= r && self.frames.len() > r => t,
            _ => start,
        }
    }
}

/// Places a held object on another rig's hand: the track rule's offset (planned for the canonical
/// wrist) applied to the hand bone's frame in each frame, with the rule's blends into and out of the
/// hand kept. For our humanoid the hand bone is the canonical wrist and nothing changes.
pub struct HeldObject<'a> {
    /// The plan's object rule (its offset, grasp and release frames, blends).
    pub rule: &'a ObjectTrackRule,
}

impl HeldObject<'_> {
    /// Re-places the object poses of task frames `from..` (the plan's frame 0 is task frame
    /// `plan_offset`). `grip(pose)`: the rig's grip point and hand rotation (world) for the rule's
    /// offset at that frame's pose.
    pub fn apply(
        &self,
        frames: &[Pose],
        plan_offset: usize,
        from: usize,
        objects: &mut [(Vec3, Quat)],
        grip: impl Fn(&Pose) -> Option<(Vec3, Quat)>,
    ) {
        let rule = self.rule;
        for (f, object) in objects.iter_mut().enumerate().skip(from) {
            let Some(local) = f.checked_sub(plan_offset).filter(|l| (rule.grasp_frame..rule.release_frame).contains(l))
            else {
                continue;
            };
            let Some(pose) = frames.get(f) else { continue };
            let Some((grip, wrist_rotation)) = grip(pose) else { continue };
            // The wrist at which the rule's offset lands on the rig's grip (the rule blends from it).
            let wrist = grip - wrist_rotation * rule.offset_position;
            let at = rule.at(local, (wrist, wrist_rotation));
            if at.0.is_finite() && at.1.is_finite() {
                *object = at;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{Skeleton, standing_pose};

    fn timeline(frames: usize) -> TaskTimeline {
        let pose = standing_pose(&Skeleton::canonical());
        let mut t = TaskTimeline { total_frames: frames, ..Default::default() };
        for f in 0..frames {
            let mut p = pose.clone();
            p.root_translation.x = f as f32 * 0.1;
            t.frames.push(p);
            t.object_poses.push((Vec3::new(f as f32, 0.0, 0.0), Quat::IDENTITY));
        }
        t
    }

    #[test]
    fn playback_clamped_to_the_last_frame_plays_the_last_frame() {
        // Playback waiting at the end clamps its time to the last frame's: every length must then
        // reach its last frame (in f32, 254 / 30 * 30 is 253.99998: a task of 255 frames hung).
        for n in 1..3000 {
            let last = (n - 1) as f32 / FPS;
            assert_eq!(playback_position(last, n), (n - 1, 0.0), "{n} frames");
        }
        let (i, w) = playback_position(10.5 / FPS, 100);
        assert_eq!(i, 10);
        assert!((w - 0.5).abs() < 1e-4);
        assert_eq!(playback_position(5.0, 20).0, 19, "beyond the ready frames: the last one");
    }

    #[test]
    fn playback_interpolates_pose_and_object_and_ends_once_everything_played() {
        let mut t = timeline(10);
        let f = t.advance(2.5 / FPS, false).unwrap();
        assert_eq!(f.frame, 2);
        assert!((f.pose.root_translation.x - 0.25).abs() < 1e-4, "half-way between frames 2 and 3");
        assert!((f.object.unwrap().0.x - 2.5).abs() < 1e-4);
        assert!(!f.finished && !f.stalled);
        // Past the end while the sampler is still working: a stall, held on the last frame.
        let f = t.advance(1.0, false).unwrap();
        assert!(f.stalled && !f.finished && f.frame == 9);
        assert_eq!(t.stalls, 1);
        t.generation_done = true;
        let f = t.advance(1.0 / FPS, false).unwrap();
        assert!(f.finished && !f.stalled);
        // A re-plan in flight holds the end too.
        assert!(!t.advance(0.0, true).unwrap().finished);
    }

    #[test]
    fn segment_switches_count_frames_appended_after_playback_started() {
        let mut t = timeline(10);
        t.advance(0.0, false);
        // The sampler appends 10 frames before playback runs out: a ready switch.
        t.boundaries.push_back((10, false));
        let more = timeline(20);
        t.frames.extend_from_slice(&more.frames[10..]);
        t.object_poses.extend_from_slice(&more.object_poses[10..]);
        t.total_frames = 20;
        let f = t.advance(9.5 / FPS, false).unwrap();
        assert_eq!((f.segment_switches, f.segment_switches_ready), (1, 1));
        assert_eq!(t.advance(0.0, false).unwrap().segment_switches, 0, "each switch counts once");
    }

    #[test]
    fn a_replan_splices_at_the_switch_frame_and_keeps_the_played_phases() {
        let mut t = timeline(30);
        t.spans = vec![
            FrameSpan { start: 0, end: 20, phase: TaskPhase::Approaching },
            FrameSpan { start: 20, end: 30, phase: TaskPhase::Grasping },
        ];
        t.advance(5.0 / FPS, false);
        let after = t.replan_frame(10).unwrap();
        assert_eq!(after, 15, "10 frames ahead of frame 5");
        let (start, object) = t.splice_after(after);
        assert_eq!(t.frames.len(), 16);
        assert!((start.root_translation.x - 1.5).abs() < 1e-5);
        assert!((object.unwrap().position.x - 15.0).abs() < 1e-5);
        assert_eq!(t.phase_at(3), TaskPhase::Approaching, "the frames already played keep their phase");
        assert_eq!(timeline(0).replan_frame(10), None, "no frames yet: no switch frame");
    }

    #[test]
    fn a_failed_task_puts_the_object_back_unless_it_was_already_put_down() {
        let start = ObjectPose::new(Vec3::new(1.0, 0.9, 0.0), 0.0);
        let target = ObjectPose::new(Vec3::new(-1.0, 0.75, 0.0), 0.5);
        let mut t = timeline(40);
        t.release_frame = Some(30);
        t.target = Some(target);
        t.time_s = 10.0 / FPS;
        assert_eq!(t.resting_object(false, start), start, "failed while carrying: back where it was");
        assert_eq!(t.resting_object(true, start), target);
        t.time_s = 31.0 / FPS;
        assert_eq!(t.resting_object(false, start), target, "failed after the release: at the target");
    }

    #[test]
    fn earliest_deadline_first_steps_the_runner_about_to_run_out() {
        let mut leads = [(2.0, 'a'), (0.1, 'b'), (1.0, 'c')];
        let order: Vec<char> = earliest_deadline_first(&mut leads, 2).collect();
        assert_eq!(order, vec!['b', 'c']);
    }
}
