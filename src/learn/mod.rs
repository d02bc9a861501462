//! Shared training utilities (feature `training`): everything a trainer of ours needs besides its
//! model. Used by the SGAP trainer and the SCoMoGen trainer; what the runtime shares with them (the
//! model file format, seeded noise) is in [`crate::nn`].
//!
//! - [`Progress`]: a one-line progress bar on stderr (step / total, losses, steps/s, ETA).
//! - [`LossLog`]: loss rows in a CSV (`step,name1,name2,...`), reloaded on resume, plotted as a PNG
//!   with a log-scale y axis.
//! - [`checkpoint`]: save / load a training state (weights, a JSON sidecar with the step and
//!   config, optimizer moments) and the `--resume` rule ([`resume_or_start`]).
//! - [`AdamW`] (`optim.rs`): AdamW whose moment state can be saved (candle's keeps it private).

pub mod checkpoint;
pub mod loss_log;
pub mod optim;
pub mod progress;

use std::path::PathBuf;

pub use checkpoint::{CheckpointMeta, CheckpointPaths, load_checkpoint, resume_or_start, save_checkpoint};
pub use loss_log::LossLog;
pub use optim::{AdamW, AdamWParams};
pub use progress::Progress;

/// A training-side failure; every variant that concerns a file names it.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Candle { path: PathBuf, source: candle_core::Error },
    #[error("{path}: invalid JSON: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("{path}: line {line}: {reason}")]
    Csv { path: PathBuf, line: usize, reason: String },
    #[error("{path}: cannot write image: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("{path}: the checkpoint was made with another configuration ({reason}); start without --resume")]
    ConfigMismatch { path: PathBuf, reason: String },
    #[error("--resume: no checkpoint in {dir} (expected {expected})")]
    NoCheckpoint { dir: PathBuf, expected: PathBuf },
    #[error("tensor operation failed: {0}")]
    Tensor(#[from] candle_core::Error),
}

impl LearnError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
        move |source| LearnError::Io { path: path.to_path_buf(), source }
    }

    pub(crate) fn candle(path: &std::path::Path) -> impl FnOnce(candle_core::Error) -> LearnError + '_ {
        move |source| LearnError::Candle { path: path.to_path_buf(), source }
    }

    pub(crate) fn json(path: &std::path::Path) -> impl FnOnce(serde_json::Error) -> LearnError + '_ {
        move |source| LearnError::Json { path: path.to_path_buf(), source }
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename, so that a run killed mid-write
/// never leaves a truncated checkpoint behind.
pub(crate) fn write_atomically(
    path: &std::path::Path,
    write: impl FnOnce(&std::path::Path) -> Result<(), LearnError>,
) -> Result<(), LearnError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    write(&tmp)?;
    std::fs::rename(&tmp, path).map_err(LearnError::io(path))
}
