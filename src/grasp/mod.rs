//! Scene-aware grasp poses (SGAP): where the character stands and how it holds an object at pick-up
//! and at placement, without putting an elbow through the shelf above.
//!
//! - [`bps`]: basis point set encodings (1024 fixed points; distance to the nearest cloud point,
//!   through a k-d tree) of the object and of the 8 cm volumetric scene sample around it.
//! - [`object`]: graspable object shapes (the generator's small objects) with exact signed distance.
//! - [`body`]: the humanoid's sampled body vertices, posed by linear blend skinning.
//! - [`hand`]: hand geometry: palm frame, finger probes, closing the fingers until contact.
//! - [`optimizer`]: the grasp synthesis optimizer (training data, and the exact fallback):
//!   candidate stances scored by the scene's signed distance, arm IK, joint limits, balance.
//! - [`features`]: the cVAE's input and output vectors, in the object's canonical frame.
//! - [`dataset`]: building the training set over training-seed procedural apartments.
//! - [`cvae`]: the conditional VAE (candle): config, normalization statistics, encoder, decoder.
//! - [`train`]: its losses and training loop.
//! - [`eval`]: held-out evaluation on evaluation-seed apartments (penetration, contact).
//! - [`select`]: inference: 10 candidates, a short refinement, automatic collision-aware
//!   selection, anchors.
//!
//! Conventions: Y up, metres; the model works in the object's canonical frame (origin at the
//! object's base centre projected to the floor, world-aligned axes) and always for the right hand:
//! a left-hand grasp is the mirror image (x -> -x about the object) of a right-hand one.

pub mod body;
pub mod bps;
pub mod cvae;
#[cfg(feature = "training")]
pub mod dataset;
#[cfg(feature = "training")]
pub mod eval;
pub mod features;
pub mod hand;
pub mod object;
pub mod optimizer;
pub mod select;
#[cfg(feature = "training")]
pub mod train;

use std::path::PathBuf;

use bevy::math::Vec3;

pub use body::BodyModel;
pub use bps::{BPS_SIZE, BpsBasis, PointTree};
pub use object::{GraspObject, ObjectPose};
pub use optimizer::{AnyFloor, OptimizerConfig, SceneField, SolvedGrasp, StandingArea, synthesize_grasp};
pub use select::{GraspAnchors, GraspOutcome, GraspRequest, SgapModel, grasp_with_model, grasp_with_optimizer};

/// Why no grasp came out.
#[derive(Debug, thiserror::Error)]
pub enum GraspError {
    #[error("unknown object kind `{0}` (known: bottle, cup, mouse, book, bowl, can)")]
    UnknownObject(String),
    #[error("the object is out of reach: {0}")]
    OutOfReach(String),
    #[error("the object is enclosed: {0}")]
    Enclosed(String),
    #[error("no standing place: {0}")]
    NoStandingRoom(String),
    #[error("every candidate collides with the scene (least penetration {penetration:.4} m summed over body vertices)")]
    Collides { penetration: f32 },
    #[error("no candidate reaches contact with the object: {0}")]
    NoContact(String),
    #[error("invalid input: {0}")]
    Invalid(String),
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
    #[error(transparent)]
    Model(#[from] crate::nn::ModelFileError),
    /// A training step failed (its file and reason, from the trainer).
    #[error("training: {0}")]
    Training(String),
    #[error("model evaluation failed: {0}")]
    Tensor(#[from] candle_core::Error),
    #[error("{path}: {reason}")]
    Dataset { path: PathBuf, reason: String },
}

/// Mirrors a point across the plane `x = about.x` (the left-right mirror of the canonical frame).
pub fn mirror_point(p: Vec3, about: Vec3) -> Vec3 {
    Vec3::new(2.0 * about.x - p.x, p.y, p.z)
}
