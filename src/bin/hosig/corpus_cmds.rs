//! `hosig corpus build`: the training corpus from the CMU capture plus synthesized motion.

use std::path::PathBuf;

use bevy_hosig::corpus::build::{CorpusBuildOptions, build_corpus};
use bevy_hosig::corpus::real::default_cmu_root;
use clap::Args;

#[derive(Args)]
pub struct CorpusBuildArgs {
    /// Output directory (clips, features, controls, windows, statistics).
    #[arg(long)]
    out: PathBuf,
    /// The CMU mocap folder (default: ../shared/data/cmu-mocap, or $HOSIG_CMU_DIR).
    #[arg(long)]
    cmu: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Minutes of synthesized locomotion along random paths.
    #[arg(long, default_value_t = 30.0)]
    locomotion_minutes: f32,
    /// Minutes of pick-and-place episodes.
    #[arg(long, default_value_t = 20.0)]
    pick_place_minutes: f32,
    /// Minutes of sit-down / stand-up episodes.
    #[arg(long, default_value_t = 20.0)]
    sit_minutes: f32,
    /// Frames the model generates per training window (after the 20-frame prefix): 160 for the
    /// shipped SCoMoGen, 40 for the gait recipe (docs/MODELS.md).
    #[arg(long, default_value_t = 160)]
    window_frames: usize,
    /// Frames between successive window starts.
    #[arg(long, default_value_t = 30)]
    window_stride: usize,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn build(a: CorpusBuildArgs) -> Result<(), String> {
    let mut opts = CorpusBuildOptions::new(a.cmu.unwrap_or_else(default_cmu_root));
    opts.seed = a.seed;
    opts.locomotion_minutes = a.locomotion_minutes;
    opts.pick_place_minutes = a.pick_place_minutes;
    opts.sit_minutes = a.sit_minutes;
    opts.spec.frames = a.window_frames;
    opts.spec.stride = a.window_stride.max(1);
    let summary = build_corpus(&opts, &a.out).map_err(|e| e.to_string())?;
    let text = serde_json::to_string(&summary).map_err(|e| e.to_string())?;
    if a.json {
        println!("{text}");
    } else {
        eprintln!("{text}");
    }
    Ok(())
}
