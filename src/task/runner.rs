//! The task state machine: planning, then sampling segment by segment while finished frames become
//! playable, then done or failed.

use std::sync::Arc;
use std::time::{Duration, Instant};

use bevy::math::{Quat, Vec2, Vec3};

use super::plan::{TaskPlan, TaskPlanner};
use super::track::{HeldGrip, RootCorrection, finger_hold_weight};
use super::{Task, TaskFailure, TaskPhase};
use crate::diffusion::autoregress::{MotionGenerator, SegmentTiming};
use crate::diffusion::cleanup::{Cleanup, CleanupInputs, KeyPose};
use crate::diffusion::sampler::{SampleError, ScoMoGen};
use crate::grasp::ObjectPose;
use crate::motion::ObjectTrack;
use crate::motion::{ActionLabel, MotionClip};
use crate::nav::NavScene;
use crate::scene::ObjectId;
use crate::skeleton::{Pose, Skeleton};

/// Where a runner is.
#[derive(Clone, Debug, PartialEq)]
pub enum RunnerState {
    /// Waiting for [`TaskRunner::plan`].
    Planning,
    /// Frames are being generated (some may be ready).
    Sampling,
    /// Every frame is ready.
    Finished,
    /// Planning or generation failed, or the task was cancelled.
    Failed(TaskFailure),
}

fn sample_failure(e: SampleError) -> TaskFailure {
    match e {
        SampleError::Cancelled => TaskFailure::Cancelled,
        SampleError::NonFinite { .. } => TaskFailure::NonFinite(e.to_string()),
        other => TaskFailure::ModelError(other.to_string()),
    }
}

/// Runs one task. See the [module docs](super).
pub struct TaskRunner {
    task: Task,
    start: Pose,
    plan: Option<TaskPlan>,
    generator: Option<MotionGenerator>,
    correction: RootCorrection,
    /// The clean-up of the played frames (`None`: the network's frames are played as they are).
    cleanup: Option<Cleanup>,
    skeleton: Skeleton,
    frames: Vec<Pose>,
    objects: Vec<(Vec3, Quat)>,
    state: RunnerState,
}

impl TaskRunner {
    /// A runner for `task`, the character standing in `start` (world pose).
    pub fn new(task: Task, start: Pose) -> Self {
        Self {
            task,
            start,
            plan: None,
            generator: None,
            correction: RootCorrection::new(&[], false),
            cleanup: Some(Cleanup::default()),
            skeleton: Skeleton::canonical(),
            frames: Vec::new(),
            objects: Vec::new(),
            state: RunnerState::Planning,
        }
    }

    /// Turns the clean-up (root correction, key-pose blend, footsteps, arm IK, hands out of the scene)
    /// on or off; off, a character plays the network's frames (with finger holds) and a held object
    /// rides on the network's own hand. Before planning.
    pub fn with_cleanup(mut self, on: bool) -> Self {
        self.cleanup = on.then(Cleanup::default);
        self
    }

    /// Plans the task and prepares its generation. A failure is also kept as the runner's state.
    pub fn plan(&mut self, planner: &TaskPlanner, nav: &NavScene, model: Arc<ScoMoGen>) -> Result<(), TaskFailure> {
        self.plan_with(model, |start, task| planner.plan(nav, start, task))
    }

    /// Plans the task for a character holding an object ([`TaskPlanner::plan_holding`]: `held`,
    /// at `object_now`) and starts generating it; fails as [`TaskRunner::plan`] does.
    pub fn plan_holding(
        &mut self,
        planner: &TaskPlanner,
        nav: &NavScene,
        model: Arc<ScoMoGen>,
        held: &HeldGrip,
        object_now: ObjectPose,
    ) -> Result<(), TaskFailure> {
        self.plan_with(model, |start, task| planner.plan_holding(nav, start, task, held, object_now))
    }

    /// Plans with `plan` (from the start pose and the task) once, and starts generating; a failure
    /// leaves the runner failed.
    fn plan_with(
        &mut self,
        model: Arc<ScoMoGen>,
        plan: impl FnOnce(&Pose, &Task) -> Result<TaskPlan, TaskFailure>,
    ) -> Result<(), TaskFailure> {
        if self.state != RunnerState::Planning {
            return Err(self.failure().unwrap_or(TaskFailure::ModelError("the task was already planned".into())));
        }
        let result = plan(&self.start, &self.task).and_then(|plan| self.start_plan(plan, model));
        if let Err(e) = &result {
            self.state = RunnerState::Failed(e.clone());
        }
        result
    }

    /// Starts generating an existing plan.
    pub fn start_plan(&mut self, plan: TaskPlan, model: Arc<ScoMoGen>) -> Result<(), TaskFailure> {
        let generator = MotionGenerator::new(model, plan.motion.clone()).map_err(sample_failure)?;
        self.correction = RootCorrection::new(&plan.motion.pelvis, plan.root_correction);
        self.plan = Some(plan);
        self.generator = Some(generator);
        self.state = RunnerState::Sampling;
        Ok(())
    }

    /// The task this runner runs.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The plan being generated (`None` until planned).
    pub fn plan_ref(&self) -> Option<&TaskPlan> {
        self.plan.as_ref()
    }

    /// Where the runner is.
    pub fn state(&self) -> &RunnerState {
        &self.state
    }

    /// Why the runner failed (`None` unless it is [`RunnerState::Failed`]).
    pub fn failure(&self) -> Option<TaskFailure> {
        match &self.state {
            RunnerState::Failed(e) => Some(e.clone()),
            _ => None,
        }
    }

    /// Whether every frame is ready.
    pub fn is_finished(&self) -> bool {
        self.state == RunnerState::Finished
    }

    /// Frames the plan asks for (0 before planning).
    pub fn total_frames(&self) -> usize {
        self.plan.as_ref().map_or(0, |p| p.total_frames())
    }

    /// Final frames ready for playback.
    pub fn frames_ready(&self) -> usize {
        self.frames.len()
    }

    /// The ready frames (world poses).
    pub fn frames(&self) -> &[Pose] {
        &self.frames
    }

    /// The network's frames as generated, before the clean-up and the finger holds (the `network`
    /// block of `hosig eval`).
    pub fn generated_frames(&self) -> &[Pose] {
        self.generator.as_ref().map_or(&[], |g| g.poses())
    }

    /// The handled object's pose at each ready frame (empty when the task moves no object).
    pub fn object_poses(&self) -> &[(Vec3, Quat)] {
        &self.objects
    }

    /// Sampling time of each segment generated so far (empty before planning).
    pub fn timings(&self) -> &[SegmentTiming] {
        self.generator.as_ref().map_or(&[], |g| g.timings())
    }

    /// The phase of a frame being played.
    pub fn phase_at(&self, frame: usize) -> TaskPhase {
        match (&self.state, &self.plan) {
            (RunnerState::Failed(_), _) => TaskPhase::Failed,
            (RunnerState::Planning, _) | (_, None) => TaskPhase::Planning,
            (_, Some(p)) => p.phase_at(frame),
        }
    }

    /// Stops generation; the runner fails with [`TaskFailure::Cancelled`].
    pub fn cancel(&mut self) {
        if let Some(g) = self.generator.as_mut() {
            g.cancel();
        }
        if !matches!(self.state, RunnerState::Failed(_)) {
            self.state = RunnerState::Failed(TaskFailure::Cancelled);
        }
    }

    /// Where the handled object rests if the task stops after `played` frames (`None`: no object).
    pub fn resting_object_pose(&self, played: usize) -> Option<(ObjectId, ObjectPose)> {
        let rule = self.plan.as_ref()?.object.as_ref()?;
        let done = self.is_finished() && played >= self.frames.len();
        Some((rule.id, if done { rule.target } else { rule.resting_after(played) }))
    }

    /// One denoising step; finished frames become ready. Returns true when every frame is ready.
    pub fn step(&mut self) -> Result<bool, TaskFailure> {
        match &self.state {
            RunnerState::Finished => return Ok(true),
            RunnerState::Failed(e) => return Err(e.clone()),
            RunnerState::Planning => return Err(TaskFailure::ModelError("the task has not been planned".into())),
            RunnerState::Sampling => {}
        }
        let generator = self.generator.as_mut().expect("sampling has a generator");
        let done = match generator.step() {
            Ok(done) => done,
            Err(e) => {
                let f = sample_failure(e);
                self.state = RunnerState::Failed(f.clone());
                return Err(f);
            }
        };
        if let Err(f) = self.finalize(done) {
            self.state = RunnerState::Failed(f.clone());
            return Err(f);
        }
        if done {
            self.state = RunnerState::Finished;
        }
        Ok(done)
    }

    /// Steps until `budget` has passed (at least one step) or every frame is ready.
    pub fn step_for(&mut self, budget: Duration) -> Result<bool, TaskFailure> {
        let started = Instant::now();
        loop {
            if self.step()? {
                return Ok(true);
            }
            if started.elapsed() >= budget {
                return Ok(false);
            }
        }
    }

    /// Steps to the end.
    pub fn run_to_end(&mut self) -> Result<(), TaskFailure> {
        while !self.step()? {}
        Ok(())
    }

    /// Makes the generated frames final up to where the root correction allows.
    fn finalize(&mut self, done: bool) -> Result<(), TaskFailure> {
        let (Some(generator), Some(plan)) = (self.generator.as_ref(), self.plan.as_ref()) else {
            return Ok(());
        };
        let generated = generator.poses();
        // Network frames already taken (by the clean-up, which may hold some back for look-ahead).
        let first = self.cleanup.as_ref().map_or(self.frames.len(), |c| c.received());
        if generated.len() == first && !done {
            return Ok(());
        }
        let limit = if self.cleanup.is_some() {
            let floor: Vec<Vec2> =
                generated.iter().map(|p| Vec2::new(p.root_translation.x, p.root_translation.z)).collect();
            self.correction.observe(&floor);
            self.correction.finalizable(generated.len(), done)
        } else {
            generated.len()
        };
        let mut batch: Vec<Pose> = generated[first..limit.max(first)].to_vec();
        if let Some(cleanup) = self.cleanup.as_mut() {
            for (f, pose) in (first..limit).zip(batch.iter_mut()) {
                let o = self.correction.offset(f);
                pose.root_translation += Vec3::new(o.x, 0.0, o.y);
            }
            // The planned grasp poses at pick-up and release: the body bends into them, the feet step
            // and stay planted, the wrists meet their anchors. A plan that starts with the object in
            // the hand (a carry re-planned, an object held from an earlier task) has no pick-up.
            let keys: Vec<KeyPose> = plan
                .object
                .as_ref()
                .map(|rule| {
                    let pick = if rule.grasp_frame > 0 { &plan.pick } else { &None };
                    [(rule.grasp_frame, pick), (rule.release_frame, &plan.place)]
                        .into_iter()
                        .filter_map(|(frame, g)| g.as_ref().map(|g| KeyPose { frame, pose: g.pose.clone() }))
                        .collect()
                })
                .unwrap_or_default();
            let inputs = CleanupInputs {
                floor_y: plan.motion.floor_y,
                hands: &plan.motion.hands,
                keys: &keys,
                scene: plan.scene.as_deref().map(|s| s as &dyn crate::grasp::SceneField),
            };
            let last = done && limit == generated.len();
            batch = cleanup.push(&self.skeleton, &batch, last, &inputs);
        }
        let first = self.frames.len();
        let limit = first + batch.len();
        for (f, mut pose) in (first..limit).zip(batch) {
            for hold in &plan.motion.finger_holds {
                let w = finger_hold_weight(hold, f);
                if w > 0.0 {
                    for (k, j) in hold.hand.fingers().enumerate() {
                        let q = pose.local_rotations[j];
                        pose.local_rotations[j] = q.slerp(hold.fingers[k], w).normalize();
                    }
                }
            }
            if !pose.is_finite() {
                return Err(TaskFailure::NonFinite(format!("generated frame {f}")));
            }
            if let Some(rule) = &plan.object {
                let wrist = if f >= rule.grasp_frame && f < rule.release_frame {
                    let w = self.skeleton.forward_kinematics(&pose);
                    (w.positions[rule.hand.wrist()], w.rotations[rule.hand.wrist()])
                } else {
                    (Vec3::ZERO, Quat::IDENTITY)
                };
                let at = rule.at(f, wrist);
                if !at.0.is_finite() || !at.1.is_finite() {
                    return Err(TaskFailure::NonFinite(format!("object pose at frame {f}")));
                }
                self.objects.push(at);
            }
            self.frames.push(pose);
        }
        Ok(())
    }

    /// The ready frames as a clip, with the plan's labels.
    pub fn clip(&self) -> MotionClip {
        let mut clip = MotionClip::from_poses("task", &self.frames, ActionLabel::Idle);
        if let Some(p) = &self.plan {
            clip.labels = p.motion.labels.iter().take(self.frames.len()).copied().collect();
        }
        clip
    }

    /// The handled object's track over the ready frames.
    pub fn object_track(&self) -> Option<ObjectTrack> {
        let rule = self.plan.as_ref()?.object.as_ref()?;
        Some(ObjectTrack {
            kind: rule.kind.clone(),
            size: rule.size,
            positions: self.objects.iter().map(|o| o.0).collect(),
            rotations: self.objects.iter().map(|o| o.1).collect(),
        })
    }
}
