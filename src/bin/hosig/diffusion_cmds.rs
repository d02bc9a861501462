//! Subcommands of the motion diffusion model: `train scomogen`.

use std::path::PathBuf;

use bevy_hosig::diffusion::ScoMoGenConfig;
use bevy_hosig::diffusion::train::{RunPaths, Stage, TrainConfig, train};
use clap::Args;

#[derive(Args)]
pub struct TrainScomogenArgs {
    /// Corpus directory (from `hosig corpus build`).
    #[arg(long)]
    corpus: PathBuf,
    /// Which stage: `main` (the denoiser) or `control` (the control branch; needs `main` first).
    #[arg(long, value_enum)]
    stage: Stage,
    /// Run directory: checkpoints, loss CSV and plot, the stage-1 weights.
    #[arg(long, default_value = "target/scomogen-run")]
    run: PathBuf,
    /// Where stage 2 writes the finished model (+ .json config, .stats.json statistics).
    #[arg(long, default_value = "assets/models/scomogen.safetensors")]
    out: PathBuf,
    /// Model configuration JSON (default: the built-in configuration).
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    steps: Option<u64>,
    /// Stop after this many minutes even if `steps` are not done.
    #[arg(long)]
    minutes: Option<f64>,
    #[arg(long)]
    batch: Option<usize>,
    #[arg(long)]
    lr: Option<f64>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from the stage's checkpoint in the run directory.
    #[arg(long)]
    resume: bool,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn train_scomogen(a: TrainScomogenArgs) -> Result<(), String> {
    let cfg = match &a.config {
        Some(p) => serde_json::from_slice(&std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))?)
            .map_err(|e| format!("{}: {e}", p.display()))?,
        None => ScoMoGenConfig::default(),
    };
    let mut tc = TrainConfig::new(a.stage);
    tc.seed = a.seed;
    tc.minutes = a.minutes;
    if let Some(s) = a.steps {
        tc.steps = s;
    }
    if let Some(b) = a.batch {
        tc.batch = b;
    }
    if let Some(lr) = a.lr {
        tc.lr = lr;
    }
    let run = RunPaths { dir: a.run };
    let report = train(&a.corpus, &run, &a.out, &cfg, &tc, a.resume).map_err(|e| e.to_string())?;
    if a.json {
        println!("{}", serde_json::to_string(&report).map_err(|e| e.to_string())?);
    } else {
        eprintln!(
            "stage {:?}: steps {}..{} in {:.0} s ({:.2} steps/s), loss {:.4}, validation {:.4}; weights {}",
            report.stage,
            report.first_step,
            report.last_step,
            report.seconds,
            report.steps_per_second,
            report.final_loss,
            report.final_validation,
            report.weights.display()
        );
    }
    Ok(())
}
