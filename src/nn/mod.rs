//! Runtime support shared by the two networks (SGAP in [`crate::grasp`], SCoMoGen in
//! [`crate::diffusion`]): the shipped model file format and seeded noise. Training code writes
//! models through the same format, so there is one reader and one writer.
//!
//! - [`model_file`]: a shipped model = weights (safetensors) + config (JSON) + optional extra JSON
//!   (normalization statistics), with typed errors that name the file; [`save_model_file`] writes it.
//! - [`noise`]: [`NoiseRng`], seeded, deterministic noise as candle tensors, and [`reinit_varmap`],
//!   reproducible initial (or random-ablation) weights.

pub mod model_file;
pub mod noise;

pub use model_file::{MODEL_FORMAT_VERSION, ModelFile, ModelFileError, save_model_file};
pub use noise::{NoiseRng, reinit_varmap};
