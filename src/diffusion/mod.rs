//! SCoMoGen, the scene-guided motion diffusion model, in candle: a transformer denoiser with a
//! ControlNet-style control branch ([`model`]), its noise schedule ([`schedule`]), the differentiable
//! feature-to-joint decoding the control loss and the guidance use ([`decode`]).

pub mod autoregress;
pub mod config;
pub mod contact;
pub mod decode;
pub mod evaluate;
pub mod guidance;
pub mod model;
pub mod sampler;
pub mod schedule;
pub mod train;

pub use config::ScoMoGenConfig;
pub use model::{Denoiser, DenoiserInput, Mode};
pub use schedule::NoiseSchedule;
