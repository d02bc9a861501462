//! Training checkpoints on a [`VarMap`], and the `--resume` rule.
//!
//! A checkpoint directory holds `checkpoint.safetensors` (the weights), `checkpoint.json`
//! ([`CheckpointMeta`]: step, config, free-form extra) and, when an optimizer is given,
//! `checkpoint.adam.safetensors` (its moments). Every file is written to a temporary name and
//! renamed, so an interrupted save leaves the previous checkpoint whole.

use std::path::{Path, PathBuf};

use candle_core::Device;
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use super::{AdamW, LearnError, write_atomically};

/// Where a checkpoint's files live.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckpointPaths {
    /// `checkpoint.safetensors`: the model's variables.
    pub weights: PathBuf,
    /// `checkpoint.json`: the [`CheckpointMeta`] sidecar, written last to mark the checkpoint complete.
    pub meta: PathBuf,
    /// `checkpoint.adam.safetensors`: the optimizer's moments (present only when saved with an optimizer).
    pub optimizer: PathBuf,
}

impl CheckpointPaths {
    /// The checkpoint file paths in `dir` (nothing is checked or created).
    pub fn in_dir(dir: &Path) -> Self {
        Self {
            weights: dir.join("checkpoint.safetensors"),
            meta: dir.join("checkpoint.json"),
            optimizer: dir.join("checkpoint.adam.safetensors"),
        }
    }

    /// Whether a complete checkpoint (weights and sidecar) is there.
    pub fn exists(&self) -> bool {
        self.weights.is_file() && self.meta.is_file()
    }
}

/// The JSON sidecar of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Training steps completed.
    pub step: u64,
    /// The run's configuration, compared on resume.
    pub config: serde_json::Value,
    /// Anything else the trainer wants back (best loss, data set hash, ...).
    #[serde(default)]
    pub extra: serde_json::Value,
}

/// Saves `varmap` (and the optimizer's moments) with its sidecar into `dir` (created if needed).
pub fn save_checkpoint(
    dir: &Path,
    varmap: &VarMap,
    meta: &CheckpointMeta,
    optimizer: Option<&AdamW>,
) -> Result<CheckpointPaths, LearnError> {
    std::fs::create_dir_all(dir).map_err(LearnError::io(dir))?;
    let paths = CheckpointPaths::in_dir(dir);
    write_atomically(&paths.weights, |tmp| varmap.save(tmp).map_err(LearnError::candle(&paths.weights)))?;
    if let Some(optimizer) = optimizer {
        let state = optimizer.state_tensors()?;
        write_atomically(&paths.optimizer, |tmp| {
            candle_core::safetensors::save(&state, tmp).map_err(LearnError::candle(&paths.optimizer))
        })?;
    }
    // The sidecar goes last: its presence marks the checkpoint complete.
    let text = serde_json::to_string_pretty(meta).map_err(LearnError::json(&paths.meta))?;
    write_atomically(&paths.meta, |tmp| std::fs::write(tmp, &text).map_err(LearnError::io(&paths.meta)))?;
    Ok(paths)
}

/// Loads a checkpoint from `dir` into the variables of `varmap` (which the model has created)
/// and, when given and saved, the optimizer's moments.
pub fn load_checkpoint(
    dir: &Path,
    varmap: &mut VarMap,
    optimizer: Option<&mut AdamW>,
) -> Result<CheckpointMeta, LearnError> {
    let paths = CheckpointPaths::in_dir(dir);
    let text = std::fs::read_to_string(&paths.meta).map_err(LearnError::io(&paths.meta))?;
    let meta: CheckpointMeta = serde_json::from_str(&text).map_err(LearnError::json(&paths.meta))?;
    if !paths.weights.is_file() {
        return Err(LearnError::Io {
            path: paths.weights.clone(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "checkpoint weights missing"),
        });
    }
    varmap.load(&paths.weights).map_err(LearnError::candle(&paths.weights))?;
    if let Some(optimizer) = optimizer
        && paths.optimizer.is_file()
    {
        let state = candle_core::safetensors::load(&paths.optimizer, &Device::Cpu)
            .map_err(LearnError::candle(&paths.optimizer))?;
        optimizer.load_state(&state).map_err(LearnError::candle(&paths.optimizer))?;
    }
    Ok(meta)
}

/// The `--resume` rule. Without `resume`, training starts at step 0 (a checkpoint already in
/// `dir` will be overwritten). With it, the checkpoint in `dir` must exist and have been made with
/// the same `config`, except for the top-level keys in `may_change` (for example the total step
/// count, to extend a run); its weights and optimizer state are loaded and its step returned.
pub fn resume_or_start(
    dir: &Path,
    resume: bool,
    config: &serde_json::Value,
    may_change: &[&str],
    varmap: &mut VarMap,
    optimizer: Option<&mut AdamW>,
) -> Result<Option<CheckpointMeta>, LearnError> {
    if !resume {
        return Ok(None);
    }
    let paths = CheckpointPaths::in_dir(dir);
    if !paths.exists() {
        return Err(LearnError::NoCheckpoint { dir: dir.to_path_buf(), expected: paths.meta });
    }
    let text = std::fs::read_to_string(&paths.meta).map_err(LearnError::io(&paths.meta))?;
    let meta: CheckpointMeta = serde_json::from_str(&text).map_err(LearnError::json(&paths.meta))?;
    if let Some(reason) = config_difference(&meta.config, config, may_change) {
        return Err(LearnError::ConfigMismatch { path: paths.meta, reason });
    }
    load_checkpoint(dir, varmap, optimizer).map(Some)
}

/// The first differing top-level key of two JSON configs, ignoring `may_change`.
fn config_difference(saved: &serde_json::Value, now: &serde_json::Value, may_change: &[&str]) -> Option<String> {
    match (saved.as_object(), now.as_object()) {
        (Some(a), Some(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().filter(|k| !may_change.contains(&k.as_str())).find_map(|k| {
                let (x, y) = (a.get(k), b.get(k));
                (x != y).then(|| format!("{k}: saved {}, now {}", show(x), show(y)))
            })
        }
        _ => (saved != now).then(|| format!("saved {saved}, now {now}")),
    }
}

fn show(v: Option<&serde_json::Value>) -> String {
    v.map_or("(absent)".to_string(), |v| v.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::AdamWParams;
    use candle_core::{DType, Tensor};
    use candle_nn::{Init, VarBuilder};
    use serde_json::json;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hosig_ckpt_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn model(vm: &VarMap) -> Tensor {
        let vb = VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu);
        let w = vb.get_with_hints((2, 3), "layer.w", Init::Randn { mean: 0.0, stdev: 1.0 }).unwrap();
        w.sqr().unwrap().sum_all().unwrap()
    }

    fn weights(vm: &VarMap) -> Vec<f32> {
        vm.data().lock().unwrap()["layer.w"].as_tensor().flatten_all().unwrap().to_vec1().unwrap()
    }

    #[test]
    fn save_then_resume_restores_weights_step_and_moments() {
        let dir = temp_dir("resume");
        let config = json!({"hidden": 256, "steps": 1000});
        let vm = VarMap::new();
        model(&vm);
        let mut opt = AdamW::new(&vm, AdamWParams::default()).unwrap();
        opt.backward_step(&model(&vm)).unwrap();
        let meta = CheckpointMeta { step: 1, config: config.clone(), extra: json!({"best": 0.5}) };
        save_checkpoint(&dir, &vm, &meta, Some(&opt)).unwrap();

        let mut vm2 = VarMap::new();
        model(&vm2);
        assert_ne!(weights(&vm), weights(&vm2));
        let mut opt2 = AdamW::new(&vm2, AdamWParams::default()).unwrap();
        let longer = json!({"hidden": 256, "steps": 5000});
        let loaded = resume_or_start(&dir, true, &longer, &["steps"], &mut vm2, Some(&mut opt2)).unwrap().unwrap();
        assert_eq!(loaded, meta);
        assert_eq!(weights(&vm), weights(&vm2));
        assert_eq!(opt2.steps_taken(), 1);

        // Not resuming ignores the checkpoint; another architecture is refused.
        assert!(resume_or_start(&dir, false, &config, &[], &mut vm2, None).unwrap().is_none());
        let other = json!({"hidden": 128, "steps": 1000});
        let err = resume_or_start(&dir, true, &other, &["steps"], &mut vm2, None).unwrap_err();
        assert!(matches!(err, LearnError::ConfigMismatch { .. }), "{err}");
        assert!(err.to_string().contains("hidden"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn resume_without_a_checkpoint_is_an_error_naming_the_dir() {
        let dir = temp_dir("none");
        let mut vm = VarMap::new();
        let err = resume_or_start(&dir, true, &json!({}), &[], &mut vm, None).unwrap_err();
        assert!(matches!(err, LearnError::NoCheckpoint { .. }));
        assert!(err.to_string().contains("hosig_ckpt_none"), "{err}");
    }
}
