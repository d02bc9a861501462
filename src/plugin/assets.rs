//! The shipped models, loaded in the background: SCoMoGen (`.safetensors` + `.json` config +
//! `.stats.json` normalization) and, optionally, SGAP. A missing or mismatched file becomes an error
//! line naming the file, never a panic; tasks then fail with `TaskFailure::ModelError`.

use std::path::PathBuf;
use std::sync::Arc;

use bevy::prelude::*;
use bevy::tasks::futures::check_ready;
use bevy::tasks::{AsyncComputeTaskPool, Task};

use crate::diffusion::sampler::ScoMoGen;
use crate::grasp::SgapModel;

/// A model that is not configured, loading, ready, or failed (with the message naming the file).
pub enum ModelSlot<T> {
    NotConfigured,
    Loading(PathBuf, Task<Result<T, String>>),
    Ready(Arc<T>),
    Failed(String),
}

impl<T> Default for ModelSlot<T> {
    fn default() -> Self {
        Self::NotConfigured
    }
}

impl<T> ModelSlot<T> {
    pub fn ready(&self) -> Option<Arc<T>> {
        match self {
            Self::Ready(m) => Some(Arc::clone(m)),
            _ => None,
        }
    }

    pub fn is_loading(&self) -> bool {
        matches!(self, Self::Loading(..))
    }

    /// Why the model is not available (`None` when ready or loading).
    pub fn problem(&self) -> Option<String> {
        match self {
            Self::NotConfigured => Some("no model file configured".into()),
            Self::Failed(e) => Some(e.clone()),
            _ => None,
        }
    }
}

/// The models tasks use. Insert one with [`HosigModels::with_motion`] to skip loading (tests,
/// models built in code).
#[derive(Resource, Default)]
pub struct HosigModels {
    pub motion: ModelSlot<ScoMoGen>,
    pub sgap: ModelSlot<SgapModel>,
}

impl HosigModels {
    pub fn with_motion(model: Arc<ScoMoGen>) -> Self {
        Self { motion: ModelSlot::Ready(model), sgap: ModelSlot::NotConfigured }
    }
}

/// Which files to load (from `HosigPlugin`).
#[derive(Resource, Clone, Debug, Default)]
pub(crate) struct ModelPaths {
    pub motion: Option<PathBuf>,
    /// Loaded only when the file exists (the grasp optimizer answers otherwise).
    pub sgap: Option<PathBuf>,
}

pub(crate) fn start_model_loads(paths: Res<ModelPaths>, mut models: ResMut<HosigModels>) {
    let pool = AsyncComputeTaskPool::get();
    if matches!(models.motion, ModelSlot::NotConfigured)
        && let Some(path) = paths.motion.clone()
    {
        let p = path.clone();
        let task = pool.spawn(async move {
            if !p.is_file() {
                return Err(format!("{}: model file not found", p.display()));
            }
            ScoMoGen::load(&p).map_err(|e| e.to_string())
        });
        models.motion = ModelSlot::Loading(path, task);
    }
    if matches!(models.sgap, ModelSlot::NotConfigured)
        && let Some(path) = paths.sgap.clone().filter(|p| p.is_file())
    {
        let p = path.clone();
        let task = pool.spawn(async move { SgapModel::load(&p).map_err(|e| e.to_string()) });
        models.sgap = ModelSlot::Loading(path, task);
    }
}

fn poll_slot<T>(slot: &mut ModelSlot<T>, what: &str) {
    if let ModelSlot::Loading(path, task) = slot
        && let Some(result) = check_ready(task)
    {
        *slot = match result {
            Ok(model) => {
                info!("bevy_hosig: {what} model loaded from {}", path.display());
                ModelSlot::Ready(Arc::new(model))
            }
            Err(e) => {
                error!("bevy_hosig: cannot load the {what} model: {e}");
                ModelSlot::Failed(e)
            }
        };
    }
}

pub(crate) fn poll_model_loads(mut models: ResMut<HosigModels>) {
    let models = &mut *models;
    poll_slot(&mut models.motion, "motion");
    poll_slot(&mut models.sgap, "grasp");
}
