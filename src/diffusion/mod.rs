//! SCoMoGen, the scene-guided motion diffusion model, in candle.
//!
//! Runtime (what a game runs):
//! - [`config`]: the model's size and schedule, saved beside its weights.
//! - [`layout`]: the model-input layout shared with training: control columns and mask bits, hint
//!   encoding, token labels, the model name.
//! - [`model`]: the transformer denoiser with its ControlNet-style control branch.
//! - [`schedule`]: the cosine noise schedule and strided DDIM steps.
//! - [`decode`]: differentiable feature-to-joint decoding (guidance and the control loss use it).
//! - [`guidance`]: gradient guidance towards anchors and away from the scene.
//! - [`sampler`]: the loaded model ([`sampler::ScoMoGen`]) and a steppable sampler of one segment.
//! - [`plan`]: what a generation is asked to do ([`plan::MotionPlan`]: waypoints, anchors, holds).
//! - [`autoregress`]: segment after segment, features to poses ([`autoregress::MotionGenerator`]).
//! - [`idle`]: motion between tasks, generated from the current pose and looped.
//! - [`cleanup`]: the one clean-up from network frames to played frames (foot locks, arm IK onto anchors, key-pose
//!   blends, hands out of the scene).
//!
//! Training (feature `training`):
//! - [`train`]: batches, losses and the resumable training loop of both stages.
//! - [`evaluate`]: `hosig motion-eval`, planned routes and held-out grasp windows.

pub mod autoregress;
pub mod cleanup;
pub mod config;
pub mod decode;
#[cfg(feature = "training")]
pub mod evaluate;
pub mod guidance;
pub mod idle;
pub mod layout;
pub mod model;
pub mod plan;
pub mod sampler;
pub mod schedule;
#[cfg(feature = "training")]
pub mod train;

pub use config::ScoMoGenConfig;
pub use model::{Denoiser, DenoiserInput, Mode};
pub use schedule::NoiseSchedule;
