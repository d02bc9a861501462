//! The shipped models as Bevy assets: [`ScoMoGenAsset`] and [`SgapAsset`], loaded by the
//! `AssetServer` from `NAME.safetensors` with `NAME.json` (config) and `NAME.stats.json`
//! (normalization) read beside it through the loader's `LoadContext`. A missing or mismatched file
//! becomes an error naming the file, never a panic; tasks then fail with `TaskFailure::ModelError`.
//!
//! The shipped weights are compiled into the library (feature `embedded_models`, on by default) and
//! loaded from the `embedded://` asset source ([`EMBEDDED_SCOMOGEN`], [`EMBEDDED_SGAP`]), so a game
//! copies nothing; point [`HosigModelsPlugin`] at an asset path to use the game's own files instead.
//!
//! SGAP is optional (its weights may not have been trained yet): its file is first looked up
//! through the asset source, and only loaded when it exists; otherwise the planner keeps using the
//! grasp optimizer and the log says so once, as information rather than as an error.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use bevy::asset::io::{AssetReaderError, Reader};
use bevy::asset::{AssetLoader, AssetPath, LoadContext, LoadState, ReadAssetBytesError};
use bevy::prelude::*;
use bevy::tasks::futures::check_ready;
use bevy::tasks::{IoTaskPool, Task};

use super::{HosigSystems, configure_hosig_sets};
use crate::diffusion::sampler::ScoMoGen;
use crate::grasp::SgapModel;
use crate::nn::ModelFileError;
use crate::nn::model_file::{ModelFileBytes, ModelFileContents, config_path_for, extra_path_for};
use bevy::ecs::schedule::{InternedScheduleLabel, ScheduleLabel};

/// A SCoMoGen model loaded by the asset server (`models/scomogen.safetensors`).
#[derive(Asset, TypePath, Clone)]
pub struct ScoMoGenAsset(pub Arc<ScoMoGen>);

/// An SGAP grasp model loaded by the asset server (`models/sgap.safetensors`).
#[derive(Asset, TypePath, Clone)]
pub struct SgapAsset(pub Arc<SgapModel>);

/// Why a model asset could not be loaded; the message names the file at fault.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct ModelAssetError(pub String);

impl From<ModelFileError> for ModelAssetError {
    fn from(e: ModelFileError) -> Self {
        Self(e.to_string())
    }
}

/// Loads [`ScoMoGenAsset`]s (`.safetensors` + `.json` + `.stats.json`).
#[derive(Default, TypePath)]
pub struct ScoMoGenLoader;

/// Loads [`SgapAsset`]s (`.safetensors` + `.json` + `.stats.json`).
#[derive(Default, TypePath)]
pub struct SgapLoader;

/// One file beside the loaded one, from the same asset source; `None` when it does not exist.
async fn read_sibling(ctx: &mut LoadContext<'_>, path: &Path) -> Result<Option<Vec<u8>>, ModelFileError> {
    let asset_path = AssetPath::from_path_buf(path.to_path_buf()).with_source(ctx.path().source().clone_owned());
    match ctx.read_asset_bytes(asset_path).await {
        Ok(bytes) => Ok(Some(bytes)),
        Err(ReadAssetBytesError::AssetReaderError(AssetReaderError::NotFound(_))) => Ok(None),
        Err(e) => Err(ModelFileError::Io { path: path.to_path_buf(), source: std::io::Error::other(e.to_string()) }),
    }
}

/// A model's three files read through the asset source: weights (from `reader`), config (required)
/// and extra (optional, `None` when absent).
async fn read_model_files(
    reader: &mut dyn Reader,
    ctx: &mut LoadContext<'_>,
) -> Result<(PathBuf, ModelFileContents), ModelFileError> {
    let weights_path = ctx.path().path().to_path_buf();
    let mut weights = Vec::new();
    reader
        .read_to_end(&mut weights)
        .await
        .map_err(|source| ModelFileError::Io { path: weights_path.clone(), source })?;
    let config_path = config_path_for(&weights_path);
    let config = read_sibling(ctx, &config_path).await?.ok_or(ModelFileError::Missing { path: config_path.clone() })?;
    let extra = read_sibling(ctx, &extra_path_for(&weights_path)).await?;
    Ok((weights_path, ModelFileContents { weights, config, extra }))
}

/// Reads a model's files through the loader and builds it with `from_bytes` (the model's own
/// constructor, which the path-based `load` also uses).
async fn load_model<M, E: std::fmt::Display>(
    reader: &mut dyn Reader,
    ctx: &mut LoadContext<'_>,
    from_bytes: impl FnOnce(&Path, ModelFileBytes<'_>) -> Result<M, E>,
) -> Result<Arc<M>, ModelAssetError> {
    let (path, files) = read_model_files(reader, ctx).await?;
    let model = from_bytes(&path, files.bytes()).map_err(|e| ModelAssetError(e.to_string()))?;
    Ok(Arc::new(model))
}

impl AssetLoader for ScoMoGenLoader {
    type Asset = ScoMoGenAsset;
    type Settings = ();
    type Error = ModelAssetError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        ctx: &mut LoadContext<'_>,
    ) -> Result<ScoMoGenAsset, ModelAssetError> {
        load_model(reader, ctx, ScoMoGen::from_bytes).await.map(ScoMoGenAsset)
    }

    fn extensions(&self) -> &[&str] {
        &["safetensors"]
    }
}

impl AssetLoader for SgapLoader {
    type Asset = SgapAsset;
    type Settings = ();
    type Error = ModelAssetError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        ctx: &mut LoadContext<'_>,
    ) -> Result<SgapAsset, ModelAssetError> {
        load_model(reader, ctx, SgapModel::from_bytes).await.map(SgapAsset)
    }

    fn extensions(&self) -> &[&str] {
        &["safetensors"]
    }
}

/// The shipped SCoMoGen weights in the `embedded://` asset source (feature `embedded_models`).
pub const EMBEDDED_SCOMOGEN: &str = "embedded://bevy_hosig/models/scomogen.safetensors";
/// The shipped SGAP weights in the `embedded://` asset source (feature `embedded_models`).
pub const EMBEDDED_SGAP: &str = "embedded://bevy_hosig/models/sgap.safetensors";
/// Our skinned humanoid (52 joints with fingers) in the `embedded://` asset source (feature
/// `embedded_models`): `assets.load(GltfAssetLabel::Scene(0).from_asset(EMBEDDED_HUMANOID))`.
pub const EMBEDDED_HUMANOID: &str = "embedded://bevy_hosig/models/humanoid.glb";

/// The shipped models as assets ([`HosigModels`]): with an `AssetPlugin` (e.g. from `DefaultPlugins`)
/// the SCoMoGen weights at `motion_model` (an asset path: the embedded copy by default, or
/// `models/scomogen.safetensors` under the game's `assets/` without the feature `embedded_models`)
/// are loaded with their `.json` and `.stats.json`, and the optional SGAP weights at `sgap_model`
/// when that file exists (the grasp optimizer answers otherwise). `None` loads nothing (insert
/// [`HosigModels`] yourself).
pub struct HosigModelsPlugin {
    /// The schedule its load systems run in ([`HosigSystems::Perceive`]).
    pub schedule: InternedScheduleLabel,
    /// SCoMoGen weights, an asset path (`None`: insert [`HosigModels`] yourself).
    pub motion_model: Option<String>,
    /// SGAP weights, an asset path, used when the file exists.
    pub sgap_model: Option<String>,
}

impl Default for HosigModelsPlugin {
    fn default() -> Self {
        Self {
            schedule: Update.intern(),
            motion_model: Some(if cfg!(feature = "embedded_models") {
                EMBEDDED_SCOMOGEN.into()
            } else {
                "models/scomogen.safetensors".into()
            }),
            sgap_model: Some(if cfg!(feature = "embedded_models") {
                EMBEDDED_SGAP.into()
            } else {
                "models/sgap.safetensors".into()
            }),
        }
    }
}

/// The model asset paths being (or to be) loaded (from [`HosigModelsPlugin`]).
#[derive(Resource, Clone, Debug, Default)]
pub struct ModelPaths {
    /// The SCoMoGen weights' asset path.
    pub motion_model: Option<String>,
    /// The SGAP weights' asset path (optional file).
    pub sgap_model: Option<String>,
}

impl Plugin for HosigModelsPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(ModelPaths {
            motion_model: self.motion_model.clone(),
            sgap_model: self.sgap_model.clone(),
        })
        .init_resource::<HosigModels>()
        .init_resource::<ModelLoads>();
        configure_hosig_sets(app, self.schedule);
        app.add_systems(self.schedule, (start_model_loads, poll_model_loads).chain().in_set(HosigSystems::Perceive));
    }

    fn finish(&self, app: &mut App) {
        // After every plugin's build, so an AssetPlugin added after this one is found too.
        register_model_assets(app);
    }
}

/// Registers the asset types and loaders when the app has an `AssetServer` (called from
/// `HosigModelsPlugin::finish`, when every plugin has been built). Without one, configured model paths
/// fail with a message saying so.
fn register_model_assets(app: &mut App) {
    #[cfg(feature = "embedded_models")]
    if let Some(embedded) = app.world().get_resource::<bevy::asset::io::embedded::EmbeddedAssetRegistry>() {
        macro_rules! embed {
            ($($name:literal),*) => {$(
                embedded.insert_asset(
                    PathBuf::new(),
                    Path::new(concat!("bevy_hosig/models/", $name)),
                    include_bytes!(concat!("../../assets/models/", $name)).as_slice(),
                );
            )*};
        }
        embed!(
            "scomogen.safetensors",
            "scomogen.json",
            "scomogen.stats.json",
            "sgap.safetensors",
            "sgap.json",
            "sgap.stats.json",
            "humanoid.glb"
        );
    }
    if app.world().contains_resource::<AssetServer>() {
        app.init_asset::<ScoMoGenAsset>()
            .init_asset::<SgapAsset>()
            .register_asset_loader(ScoMoGenLoader)
            .register_asset_loader(SgapLoader);
    }
}

/// A model that is not configured, loading (from the asset path), ready, or failed (with the
/// message naming the file).
#[derive(Default)]
pub enum ModelSlot<T> {
    /// No path was configured and none was inserted.
    #[default]
    NotConfigured,
    /// Being loaded from this asset path.
    Loading(String),
    /// Loaded and ready for tasks.
    Ready(Arc<T>),
    /// Could not be loaded: the message names the file and the reason.
    Failed(String),
}

impl<T> ModelSlot<T> {
    /// The model, when it is ready.
    pub fn ready(&self) -> Option<Arc<T>> {
        match self {
            Self::Ready(m) => Some(Arc::clone(m)),
            _ => None,
        }
    }

    /// Whether the model is still being loaded (tasks wait for it).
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
    /// SCoMoGen, the motion model every task needs.
    pub motion: ModelSlot<ScoMoGen>,
    /// SGAP, the grasp model (optional: the grasp optimizer answers without it).
    pub sgap: ModelSlot<SgapModel>,
}

impl HosigModels {
    /// Models with this motion model ready and no grasp model.
    pub fn with_motion(model: Arc<ScoMoGen>) -> Self {
        Self { motion: ModelSlot::Ready(model), sgap: ModelSlot::NotConfigured }
    }
}

enum SgapLoad {
    Idle,
    /// Whether the optional file exists in its asset source.
    Probing(Task<Result<bool, String>>),
    Loading(Handle<SgapAsset>),
}

/// The asset handles being loaded (kept so the assets stay alive while loading).
#[derive(Resource)]
struct ModelLoads {
    motion: Option<Handle<ScoMoGenAsset>>,
    sgap: SgapLoad,
}

impl Default for ModelLoads {
    fn default() -> Self {
        Self { motion: None, sgap: SgapLoad::Idle }
    }
}

const NO_ASSETS: &str =
    "no AssetServer with the bevy_hosig model loaders (add AssetPlugin, e.g. through DefaultPlugins)";

async fn asset_exists(server: AssetServer, path: AssetPath<'static>) -> Result<bool, String> {
    let source = server.get_source(path.source()).map_err(|e| format!("{path}: {e}"))?;
    match source.reader().read(path.path()).await {
        Ok(_) => Ok(true),
        Err(AssetReaderError::NotFound(_)) => Ok(false),
        Err(e) => Err(format!("{path}: {e}")),
    }
}

fn start_model_loads(
    settings: Res<ModelPaths>,
    mut models: ResMut<HosigModels>,
    mut loads: ResMut<ModelLoads>,
    server: Option<Res<AssetServer>>,
    motion_assets: Option<Res<Assets<ScoMoGenAsset>>>,
) {
    let registered = server.is_some() && motion_assets.is_some();
    if matches!(models.motion, ModelSlot::NotConfigured)
        && let Some(path) = settings.motion_model.clone()
    {
        match server.as_ref().filter(|_| registered) {
            Some(server) => {
                loads.motion = Some(server.load::<ScoMoGenAsset>(path.clone()));
                models.motion = ModelSlot::Loading(path);
            }
            None => {
                let message = format!("{path}: cannot load the motion model: {NO_ASSETS}");
                error!("bevy_hosig: {message}");
                models.motion = ModelSlot::Failed(message);
            }
        }
    }
    if matches!(models.sgap, ModelSlot::NotConfigured)
        && matches!(loads.sgap, SgapLoad::Idle)
        && let Some(path) = settings.sgap_model.clone()
    {
        match server.as_ref().filter(|_| registered) {
            Some(server) => {
                let probe = asset_exists((**server).clone(), AssetPath::parse(&path).into_owned());
                loads.sgap = SgapLoad::Probing(IoTaskPool::get().spawn(probe));
                models.sgap = ModelSlot::Loading(path);
            }
            None => {
                info!("bevy_hosig: grasps come from the optimizer: {path} cannot be loaded: {NO_ASSETS}");
                models.sgap = ModelSlot::Failed(format!("{path}: {NO_ASSETS}"));
            }
        }
    }
}

/// The slot's state after looking at its handle's load state.
fn poll_handle<A: Asset, T>(
    slot: &mut ModelSlot<T>,
    handle: &Handle<A>,
    server: &AssetServer,
    assets: Option<&Assets<A>>,
    model: impl Fn(&A) -> Arc<T>,
    what: &str,
) {
    let ModelSlot::Loading(path) = slot else { return };
    match server.load_state(handle.id()) {
        LoadState::Loaded => {
            let Some(asset) = assets.and_then(|a| a.get(handle)) else { return };
            info!("bevy_hosig: {what} model loaded from {path}");
            *slot = ModelSlot::Ready(model(asset));
        }
        LoadState::Failed(e) => {
            error!("bevy_hosig: cannot load the {what} model: {e}");
            *slot = ModelSlot::Failed(format!("{path}: {e}"));
        }
        LoadState::NotLoaded | LoadState::Loading => {}
    }
}

fn poll_model_loads(
    mut models: ResMut<HosigModels>,
    mut loads: ResMut<ModelLoads>,
    server: Option<Res<AssetServer>>,
    motion_assets: Option<Res<Assets<ScoMoGenAsset>>>,
    sgap_assets: Option<Res<Assets<SgapAsset>>>,
) {
    let Some(server) = server else { return };
    let (models, loads) = (&mut *models, &mut *loads);
    if let Some(handle) = &loads.motion {
        poll_handle(&mut models.motion, handle, &server, motion_assets.as_deref(), |a| Arc::clone(&a.0), "motion");
    }
    let next = match &mut loads.sgap {
        SgapLoad::Probing(task) => match check_ready(task) {
            None => None,
            Some(Ok(true)) => match &models.sgap {
                ModelSlot::Loading(path) => Some(SgapLoad::Loading(server.load::<SgapAsset>(path.clone()))),
                _ => Some(SgapLoad::Idle),
            },
            Some(Ok(false)) => {
                if let ModelSlot::Loading(path) = &models.sgap {
                    info!("bevy_hosig: {path} not found: grasps come from the optimizer");
                    models.sgap = ModelSlot::Failed(format!("{path}: model file not found (optional)"));
                }
                Some(SgapLoad::Idle)
            }
            Some(Err(e)) => {
                warn!("bevy_hosig: grasps come from the optimizer: {e}");
                models.sgap = ModelSlot::Failed(e);
                Some(SgapLoad::Idle)
            }
        },
        SgapLoad::Loading(handle) => {
            poll_handle(&mut models.sgap, handle, &server, sgap_assets.as_deref(), |a| Arc::clone(&a.0), "grasp");
            None
        }
        SgapLoad::Idle => None,
    };
    if let Some(next) = next {
        loads.sgap = next;
    }
}
