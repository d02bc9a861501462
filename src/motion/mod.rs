//! Motion data: clips of canonical poses and the per-frame feature vectors the diffusion model learns.

pub mod clip;
pub mod features;

pub use clip::*;
pub use features::*;
