//! Model loading shared by the commands, with the random-weights ablation (`--model random`) and the
//! realism reference of the motion reports.

use std::path::Path;
use std::sync::Arc;

use bevy_hosig::diffusion::sampler::ScoMoGen;
use bevy_hosig::eval::realism::RealismReference;
use bevy_hosig::grasp::SgapModel;

/// The shipped SGAP weights.
pub const SGAP: &str = "assets/models/sgap.safetensors";

/// The shipped SCoMoGen weights.
pub const SCOMOGEN: &str = "assets/models/scomogen.safetensors";
/// Seed of the random weights of `--model random` (fixed, so its rows reproduce).
pub const RANDOM_WEIGHTS_SEED: u64 = 0x5EED_0016;

/// SCoMoGen from `path`, or, for `random`, the shipped model's shapes and per-tensor scales filled
/// with Gaussian noise ([`ScoMoGen::load_random`]).
pub fn load_scomogen(path: &Path) -> Result<Arc<ScoMoGen>, String> {
    let model = if is_random(path) {
        ScoMoGen::load_random(Path::new(SCOMOGEN), RANDOM_WEIGHTS_SEED)
            .map_err(|e| format!("--model random (the shapes of {SCOMOGEN}): {e}"))?
    } else {
        ScoMoGen::load(path).map_err(|e| format!("{}: {e}", path.display()))?
    };
    Ok(Arc::new(model))
}

/// SGAP from `path`, or, for `random`, the shipped model's shapes and scales with Gaussian noise.
pub fn load_sgap(path: &Path) -> Result<SgapModel, String> {
    if is_random(path) {
        SgapModel::load_random(Path::new(SGAP), RANDOM_WEIGHTS_SEED)
            .map_err(|e| format!("--model random (the shapes of {SGAP}): {e}"))
    } else {
        SgapModel::load(path).map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// Whether a model argument asks for the random-weights ablation.
pub fn is_random(path: &Path) -> bool {
    path.as_os_str() == "random"
}

/// The real-capture reference of the realism distance, or `None` (with the reason on stderr) when
/// the CMU capture is not there.
pub fn realism_reference() -> Option<RealismReference> {
    match RealismReference::load_cmu() {
        Ok(r) => Some(r),
        Err(e) => {
            eprintln!("realism distance skipped: {e}");
            None
        }
    }
}

/// `hosig model-f16 FILE.safetensors...`
#[derive(clap::Args)]
pub struct ModelF16Args {
    /// Weights files, rewritten in place (their `.json` and `.stats.json` stay as they are).
    #[arg(required = true)]
    pub weights: Vec<std::path::PathBuf>,
}

pub fn model_f16(args: ModelF16Args) -> Result<(), String> {
    for path in &args.weights {
        let (before, after) = bevy_hosig::nn::model_file::rewrite_weights_f16(path).map_err(|e| e.to_string())?;
        println!("{}: {before} -> {after} bytes", path.display());
    }
    Ok(())
}
