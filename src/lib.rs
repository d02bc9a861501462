//! # bevy_hosig
//!
//! Full-body human-object-scene interaction for Bevy, after HOSIG: scene-aware grasp poses,
//! heuristic navigation and scene-guided motion diffusion, running on the CPU.
//!
//! The algorithms live in engine-free modules ([`skeleton`], [`motion`], [`bvh`], [`rig`]) that can be
//! tested and benchmarked alone; [`plugin`] only moves data between the ECS and them.

pub mod bvh;
pub mod corpus;
pub mod diffusion;
pub mod eval;
pub mod export;
pub mod gltf_write;
pub mod grasp;
pub mod humanoid;
pub mod learn;
pub mod motion;
pub mod nav;
pub mod plugin;
pub mod rig;
pub mod scene;
pub mod skeleton;
pub mod task;

/// The common imports for game code.
pub mod prelude {
    pub use crate::motion::{ActionLabel, MotionClip};
    pub use crate::plugin::{
        BackgroundPriority, CancelTask, HosigCharacter, HosigModels, HosigObject, HosigPlugin, HosigScene,
        HosigSystems, HosigTask, IssueTask, TaskCompleted, TaskFailed, TaskId, TaskProgress, TaskQueue, TaskStarted,
    };
    pub use crate::plugin::{BoundRig, CurrentPose, HosigPosePlugin, HosigRig, PosePlayback, PoseSystems};
    #[cfg(feature = "viewer")]
    pub use crate::plugin::{HosigDebugPlugin, HosigDebugView};
    pub use crate::rig::RigMap;
    pub use crate::skeleton::{Pose, Skeleton};
    pub use crate::task::{ChairRef, TaskFailure, TaskPhase};
}

/// The README's code blocks compile as doc tests, so the front page cannot rot.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
