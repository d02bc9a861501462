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
    /// The object kind is none of the known small objects (the unknown name).
    #[error("unknown object kind `{0}` (known: bottle, cup, mouse, book, bowl, can)")]
    UnknownObject(String),
    /// No stance reaches the object: it stands outside 0.15-1.75 m above the floor, or no candidate brings the
    /// wrist close enough to its target (the reason).
    #[error("the object is out of reach: {0}")]
    OutOfReach(String),
    /// No side of the object leaves room for the hand (behind glass, inside a closed piece; the reason).
    #[error("the object is enclosed: {0}")]
    Enclosed(String),
    /// No free floor to stand on within reach of the object (the reason).
    #[error("no standing place: {0}")]
    NoStandingRoom(String),
    /// Every stance that reaches the object penetrates the scene beyond the allowed bound.
    #[error("every candidate collides with the scene (least penetration {penetration:.4} m summed over body vertices)")]
    Collides {
        /// The smallest summed interior depth of the checked body vertices over all candidates (m).
        penetration: f32,
    },
    /// Candidates reach the object without scene collision, but the closed fingers do not hold it (the reason).
    #[error("no candidate reaches contact with the object: {0}")]
    NoContact(String),
    /// Nothing could be tried, or a configuration would not serialize (the reason).
    #[error("invalid input: {0}")]
    Invalid(String),
    /// Building or loading the scene failed (e.g. an evaluation seed where training seeds are required).
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
    /// The SGAP model file could not be read or does not fit this model.
    #[error(transparent)]
    Model(#[from] crate::nn::ModelFileError),
    /// A training step failed (its file and reason, from the trainer).
    #[error("training: {0}")]
    Training(String),
    /// A candle tensor operation failed while running or training the model.
    #[error("model evaluation failed: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Reading or writing a data set file or checkpoint folder failed, or the data set is unusable.
    #[error("{path}: {reason}")]
    Dataset {
        /// The file or folder concerned.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

/// Mirrors a point across the plane `x = about.x` (the left-right mirror of the canonical frame).
pub fn mirror_point(p: Vec3, about: Vec3) -> Vec3 {
    Vec3::new(2.0 * about.x - p.x, p.y, p.z)
}
