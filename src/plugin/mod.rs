//! The Bevy layer: [`HosigPlugins`], a group of small plugins that only move data between the ECS and
//! the engine-free core ([`crate::task`], [`crate::nav`], [`crate::diffusion`], [`crate::rig`]).
//!
//! - [`pose`]: [`HosigPosePlugin`]: binds skinned characters to a [`crate::rig::Retargeter`], plays
//!   clips, writes joint transforms (`PostUpdate`, after `AnimationSystems`, before transform
//!   propagation).
//! - `assets`: [`HosigModelsPlugin`]: the SCoMoGen and SGAP weights as assets ([`HosigModels`]).
//! - `scene`: [`HosigScenePlugin`]: levels and objects into navigation scenes, off the main thread.
//! - [`tasks`]: [`HosigTasksPlugin`]: task commands, planning, sampling and playback.
//! - `workers`: [`HosigWorkers`], the plugin's own background threads, and their [`BackgroundPriority`].
//! - `debug` (feature `viewer`): `HosigDebugPlugin`, the debug view (panels, overlays, clicks). It
//!   needs a window and egui, so it is added on its own, not by the group.
//!
//! The pipeline's systems run in the [`HosigSystems`] sets, chained Perceive -> Plan -> Sample ->
//! Apply in the schedule the group is given (`Update` by default).

use bevy::app::PluginGroupBuilder;
use bevy::ecs::schedule::{InternedScheduleLabel, ScheduleLabel};
use bevy::prelude::*;

mod assets;
#[cfg(feature = "viewer")]
mod debug;
pub mod pose;
mod scene;
pub mod tasks;
mod workers;

/// The headless app of the plugin's behaviour tests (and of code built on the plugin).
pub mod testing {
    use std::time::Duration;

    use bevy::prelude::*;
    use bevy::time::TimeUpdateStrategy;

    use super::{BackgroundPriority, HosigCharacter, HosigModels, HosigObject, HosigPlugins, HosigScene};
    use super::{HosigModelsPlugin, HosigTasksPlugin};
    use crate::diffusion::sampler::GuidanceConfig;
    use crate::task::TaskPlannerConfig;
    use crate::task::testing::{TEST_BOTTLE, test_map_config, test_scene, tiny_random_model};

    /// `MinimalPlugins` + transforms + [`HosigPlugins`] on the tiny random motion model (no SGAP: the
    /// grasp optimizer answers), no guidance, `budget_ms` of sampling per frame and `frame_s` of time
    /// per update; finished and cleaned up, ready for `update()`.
    ///
    /// The background threads keep their priority ([`BackgroundPriority::Normal`]): tests run in
    /// parallel, and under `Idle` one test's planning and sampling would wait behind the other
    /// tests' main threads for as long as they keep the cores busy.
    pub fn headless_app(budget_ms: f32, frame_s: f64) -> App {
        let mut app = App::new();
        app.add_plugins((
            MinimalPlugins,
            TransformPlugin,
            HosigPlugins::default()
                .build()
                .set(HosigModelsPlugin { motion_model: None, sgap_model: None, ..Default::default() })
                .set(HosigTasksPlugin {
                    sampling_budget_ms: budget_ms,
                    guidance: GuidanceConfig::off(),
                    planner: TaskPlannerConfig::default(),
                    background_priority: BackgroundPriority::Normal,
                    ..Default::default()
                }),
        ))
        .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(frame_s)))
        .insert_resource(HosigModels::with_motion(
            tiny_random_model().expect("the tiny random model builds from fixed shapes"),
        ));
        app.finish();
        app.cleanup();
        app
    }

    /// What [`spawn_test_level`] spawned.
    pub struct TestLevel {
        /// The level ([`HosigScene`]).
        pub scene: Entity,
        /// The bottle ([`HosigObject`]).
        pub bottle: Entity,
        /// The character ([`HosigCharacter`]).
        pub character: Entity,
    }

    /// The task tests' level ([`crate::task::testing::test_scene`], two tables), a bottle on one
    /// table at [`TEST_BOTTLE`] and a character 1.5 m south of the middle.
    pub fn spawn_test_level(world: &mut World) -> TestLevel {
        let mut scene = HosigScene::from_triangles(test_scene(false).expect("the test scene builds"));
        scene.map = test_map_config();
        let scene = world.spawn(scene).id();
        let bottle =
            world.spawn((HosigObject { kind: "bottle".into() }, Transform::from_translation(TEST_BOTTLE))).id();
        let character = world.spawn((HosigCharacter, Transform::from_xyz(0.0, 0.0, -1.5))).id();
        TestLevel { scene, bottle, character }
    }
}

pub use assets::{
    EMBEDDED_HUMANOID, EMBEDDED_SCOMOGEN, EMBEDDED_SGAP, HosigModels, HosigModelsPlugin, ModelAssetError, ModelPaths,
    ModelSlot, ScoMoGenAsset, ScoMoGenLoader, SgapAsset, SgapLoader,
};
#[cfg(feature = "viewer")]
pub use debug::{ClickMode, HosigDebugPlugin, HosigDebugView};
pub use pose::{
    AUTHORED_SCALE_RANGE, BodyMask, BoundRig, CurrentPose, HosigPosePlugin, HosigRig, PoseBlend, PosePlayback,
    PoseSystems, RigBindError,
};
pub use scene::{Carried, HosigObject, HosigScene, HosigScenePlugin, HosigSceneSource, SceneNav};
pub use tasks::{
    ActiveTask, Avoidance, CancelTask, CharacterSettings, ClearQueue, Holding, HosigCharacter, HosigObstacle,
    HosigStats, HosigTask, HosigTasksPlugin, IdleMotion, IssueTask, LEVEL_WAIT_S, RootMotion, RootMotionMode,
    TaskCompleted, TaskFailed, TaskId, TaskProgress, TaskQueue, TaskSettings, TaskStarted, TaskStatus,
};
pub use workers::{BackgroundPriority, HosigWorkers};

/// The task pipeline's system sets, chained in this order in the group's schedule.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HosigSystems {
    /// Models, scene geometry and maps, objects, despawned characters.
    Perceive,
    /// Starting, cancelling and planning tasks.
    Plan,
    /// Advancing the motion sampler.
    Sample,
    /// Playback into [`CurrentPose`], object transforms, root motion, completion.
    Apply,
}

/// Chains the [`HosigSystems`] sets in `schedule` (each plugin of the group calls it; chaining twice
/// adds nothing). In `PostUpdate`, poses are written before the pose pipeline applies them.
fn configure_hosig_sets(app: &mut App, schedule: InternedScheduleLabel) {
    app.configure_sets(
        schedule,
        (HosigSystems::Perceive, HosigSystems::Plan, HosigSystems::Sample, HosigSystems::Apply).chain(),
    );
    if schedule == PostUpdate.intern() {
        app.configure_sets(PostUpdate, HosigSystems::Apply.before(PoseSystems::Bind));
    }
}

/// The whole pipeline: pose playback, model assets, scene perception and tasks, each a plugin with its
/// own settings (replace one with `HosigPlugins::default().build().set(HosigTasksPlugin { .. })`).
/// [`HosigPlugins::new`] runs the pipeline in another schedule.
pub struct HosigPlugins {
    schedule: InternedScheduleLabel,
}

impl Default for HosigPlugins {
    fn default() -> Self {
        Self::new(Update)
    }
}

impl HosigPlugins {
    /// The pipeline's systems run in `schedule` (the pose pipeline always writes joints in `PostUpdate`).
    pub fn new(schedule: impl ScheduleLabel) -> Self {
        Self { schedule: schedule.intern() }
    }
}

impl PluginGroup for HosigPlugins {
    fn build(self) -> PluginGroupBuilder {
        let schedule = self.schedule;
        PluginGroupBuilder::start::<Self>()
            .add(HosigPosePlugin)
            .add(HosigModelsPlugin { schedule, ..Default::default() })
            .add(HosigScenePlugin { schedule })
            .add(HosigTasksPlugin { schedule, ..Default::default() })
    }
}
