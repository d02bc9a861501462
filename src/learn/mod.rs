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
    /// Reading, writing, creating or renaming `path` failed (also a checkpoint's missing weights file).
    #[error("{path}: {source}")]
    Io {
        /// The file or folder concerned.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// candle could not save or load the safetensors file `path` (weights or optimizer moments).
    #[error("{path}: {source}")]
    Candle {
        /// The safetensors file concerned.
        path: PathBuf,
        /// candle's error.
        source: candle_core::Error,
    },
    /// A checkpoint sidecar `path` could not be encoded or parsed as JSON.
    #[error("{path}: invalid JSON: {source}")]
    Json {
        /// The sidecar file concerned.
        path: PathBuf,
        /// The JSON error.
        source: serde_json::Error,
    },
    /// A loss log at `path` is malformed at 1-based `line`, or a row does not match its columns.
    #[error("{path}: line {line}: {reason}")]
    Csv {
        /// The loss log file.
        path: PathBuf,
        /// The 1-based line at fault (1 is the header).
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// The loss plot could not be written to `path`.
    #[error("{path}: cannot write image: {reason}")]
    Image {
        /// The PNG file.
        path: PathBuf,
        /// The image crate's error (encoding or writing the PNG).
        reason: String,
    },
    /// `--resume` found a checkpoint whose sidecar `path` holds a different configuration (`reason` names
    /// the first differing key).
    #[error("{path}: the checkpoint was made with another configuration ({reason}); start without --resume")]
    ConfigMismatch {
        /// The checkpoint's sidecar (`checkpoint.json`).
        path: PathBuf,
        /// The first differing top-level key with its saved and current values (whole configs if not objects).
        reason: String,
    },
    /// `--resume` found no complete checkpoint (weights and sidecar) in `dir`; `expected` is the sidecar path.
    #[error("--resume: no checkpoint in {dir} (expected {expected})")]
    NoCheckpoint {
        /// The checkpoint folder searched.
        dir: PathBuf,
        /// The sidecar path that was expected there.
        expected: PathBuf,
    },
    /// A tensor operation outside file input and output failed (e.g. collecting the optimizer's state).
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
