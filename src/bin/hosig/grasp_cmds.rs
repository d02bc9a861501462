//! Subcommands for grasp poses: `grasp-dataset`, `train sgap` and `grasp`.

use std::path::PathBuf;

use bevy_hosig::grasp::dataset::{DatasetConfig, build_dataset};
use clap::Args;

#[derive(Args)]
pub struct GraspDatasetArgs {
    /// Output directory (samples.f32, samples.jsonl, manifest.json); keep it out of the repository.
    #[arg(long)]
    out: PathBuf,
    /// Number of solved grasps.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// First scene seed (training seeds only, below 100000).
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// Print the manifest as JSON.
    #[arg(long)]
    json: bool,
}

pub fn grasp_dataset(args: GraspDatasetArgs) -> Result<(), String> {
    let config = DatasetConfig {
        samples: args.samples,
        first_seed: args.first_seed,
        workers: args.workers,
        ..DatasetConfig::default()
    };
    let manifest = build_dataset(&args.out, &config, true).map_err(|e| e.to_string())?;
    if args.json {
        println!("{}", serde_json::to_string(&manifest).map_err(|e| e.to_string())?);
    } else {
        println!(
            "{} grasps from {} scenes (seeds {}..={}), {} tries, in {:.1} s -> {}",
            manifest.count,
            manifest.scenes,
            manifest.seeds[0],
            manifest.seeds[1],
            manifest.tries,
            manifest.build_seconds,
            args.out.display()
        );
        for (reason, n) in &manifest.failures {
            println!("  failed tries: {reason}: {n}");
        }
    }
    Ok(())
}
