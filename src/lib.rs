//! # bevy_hosig
//!
//! Full-body human-object-scene interaction for Bevy, after HOSIG: scene-aware grasp poses,
//! heuristic navigation and scene-guided motion diffusion, running on the CPU.
//!
//! The algorithms live in engine-free modules ([`skeleton`], [`motion`], [`bvh`], [`rig`]) that can be
//! tested and benchmarked alone; [`plugin`] only moves data between the ECS and them.

// Every public item says what it is (the build warns, and CI's clippy denies warnings).
#![warn(missing_docs)]

pub mod bvh;
#[cfg(feature = "training")]
pub mod corpus;
pub mod diffusion;
#[cfg(feature = "training")]
pub mod eval;
#[cfg(feature = "training")]
pub mod export;
pub mod gltf_write;
pub mod grasp;
pub mod humanoid;
#[cfg(feature = "training")]
pub mod learn;
pub mod motion;
pub mod nav;
pub mod nn;
pub mod plugin;
pub mod procedural;
pub mod raster;
pub mod rig;
pub mod scene;
pub mod skeleton;
pub mod task;

/// Makes candle run every model call on the calling thread (`RAYON_NUM_THREADS=1`; an explicit
/// value is left alone). One sampler's (or ten grasp candidates') matmuls are too small for candle's
/// thread pool (measured: 222 ms vs 299 ms per motion segment on 2 cores), and the pool's threads
/// would run at normal priority beside the game's, out of reach of
/// [`plugin::BackgroundPriority`]; the plugin runs many samplers at once on the async compute pool
/// instead. Games call it first thing in `main` ([`plugin::HosigTasksPlugin`] warns when candle is
/// threaded).
///
/// # Safety
/// It sets an environment variable: no other thread may exist yet (one reading the environment
/// concurrently is undefined behaviour).
pub unsafe fn single_threaded_candle() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: the caller guarantees no other thread exists.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
}

/// The common imports for game code.
pub mod prelude {
    pub use crate::motion::{ActionLabel, MotionClip};
    pub use crate::plugin::{
        BackgroundPriority, CancelTask, CharacterSettings, ClearQueue, EMBEDDED_HUMANOID, Holding, HosigCharacter,
        HosigModels, HosigModelsPlugin, HosigObject, HosigObstacle, HosigPlugins, HosigScene, HosigScenePlugin,
        HosigSystems, HosigTask, HosigTasksPlugin, IssueTask, RootMotion, RootMotionMode, TaskCompleted, TaskFailed,
        TaskId, TaskProgress, TaskQueue, TaskStarted, TaskStatus,
    };
    pub use crate::plugin::{
        BodyMask, BoundRig, CurrentPose, HosigPosePlugin, HosigRig, PoseBlend, PosePlayback, PoseSystems,
    };
    #[cfg(feature = "viewer")]
    pub use crate::plugin::{HosigDebugPlugin, HosigDebugView};
    pub use crate::rig::RigMap;
    pub use crate::skeleton::{Hand, Pose, Skeleton};
    pub use crate::task::{ChairRef, TaskFailure, TaskPhase};
}

/// The README's code blocks compile as doc tests, so the front page cannot rot.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
