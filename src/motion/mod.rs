//! Motion data: clips of canonical poses, the per-frame feature vectors the diffusion model learns,
//! and the quality metrics measured on both.

pub mod clip;
pub mod features;
pub mod metrics;
pub mod runs;

pub use clip::*;
pub use features::*;
