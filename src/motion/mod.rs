//! Motion data: clips of canonical poses, the per-frame feature vectors the diffusion model learns,
//! and the quality metrics measured on both.
//!
//! - [`clip`]: [`MotionClip`](clip::MotionClip) (30 fps root translation, local rotations, labels;
//!   JSON and `.hclip`) and [`ObjectTrack`](clip::ObjectTrack) (a handled object's trajectory beside
//!   a clip).
//! - [`features`]: the 461-value feature vector per frame and its statistics.
//! - [`looping`]: [`LoopedClip`](looping::LoopedClip), a clip played once and then looped over its tail.
//! - [`metrics`]: foot skating and the other measures shared by the corpus, the model and the evaluation.
//! - [`runs`]: runs of frames by label.

pub mod clip;
pub mod features;
pub mod looping;
pub mod metrics;
pub mod runs;

pub use clip::*;
pub use features::*;
