//! A shipped model: weights, config and optional extra data, loaded with errors that name the file.
//!
//! For weights `NAME.safetensors` the config is `NAME.json`:
//! `{"model": "sgap", "format_version": 1, "config": {...}}` and the optional extra JSON
//! (normalization statistics and the like) is `NAME.stats.json`.
//!
//! Weights are written as f16 ([`STORED_DTYPE`]): half the size of f32, which keeps the shipped
//! models inside a crates.io package, and read back into the model's f32 variables. Files with f32
//! weights (older ones, checkpoints) load the same way; [`rewrite_weights_f16`] converts them.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// The config layout version this code writes and reads.
pub const MODEL_FORMAT_VERSION: u32 = 1;

/// The dtype model weights are stored in (models compute in f32).
pub const STORED_DTYPE: DType = DType::F16;

/// Errors of reading, checking and writing model files; each names the file at fault (`path`).
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The file does not exist.
    #[error("{path}: model file not found")]
    Missing {
        /// The file that does not exist.
        path: PathBuf,
    },
    /// Reading or writing the file, or creating its directory, failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory being read, written or created.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The weights are not readable safetensors, or a tensor could not be copied into its variable.
    #[error("{path}: not readable safetensors: {reason}")]
    Safetensors {
        /// The weights file.
        path: PathBuf,
        /// candle's message.
        reason: String,
    },
    /// The config or extra file is not valid JSON, or not of the expected shape.
    #[error("{path}: invalid JSON: {source}")]
    Json {
        /// The config or extra file.
        path: PathBuf,
        /// The parse or deserialization error.
        source: serde_json::Error,
    },
    /// The config is that of another model (`found`) than the one being loaded (`expected`).
    #[error("{path}: this is a `{found}` model, expected `{expected}`")]
    WrongModel {
        /// The config file.
        path: PathBuf,
        /// The model name the caller loads.
        expected: String,
        /// The config's `model` field.
        found: String,
    },
    /// The config's `format_version` is `found`; this build reads only `supported` ([`MODEL_FORMAT_VERSION`]).
    #[error("{path}: format version {found}, this build reads {supported}")]
    UnsupportedVersion {
        /// The config file.
        path: PathBuf,
        /// The config's `format_version`.
        found: u32,
        /// The version this build reads ([`MODEL_FORMAT_VERSION`]).
        supported: u32,
    },
    /// The weights lack the tensor `name` that the model expects.
    #[error("{path}: tensor `{name}` is missing")]
    MissingTensor {
        /// The weights file.
        path: PathBuf,
        /// The missing tensor.
        name: String,
    },
    /// The tensor `name` has shape `found` where the model expects `expected`.
    #[error("{path}: tensor `{name}` has shape {found:?}, the model expects {expected:?}")]
    WrongShape {
        /// The weights file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// The model's shape for it.
        expected: Vec<usize>,
        /// The file's shape.
        found: Vec<usize>,
    },
    /// The weights hold a tensor `name` that the model does not have.
    #[error("{path}: tensor `{name}` is not part of this model")]
    UnexpectedTensor {
        /// The weights file.
        path: PathBuf,
        /// The first such tensor (sorted by name).
        name: String,
    },
    /// The config does not parse as the model's config type or fails a check the model makes (`reason`).
    #[error("{path}: config does not fit this model: {reason}")]
    ConfigMismatch {
        /// The config file (the weights file when the variable store lock is poisoned).
        path: PathBuf,
        /// What does not fit.
        reason: String,
    },
    /// Preparing or writing the weights, or writing the config, failed (`reason` says why).
    #[error("{path}: cannot write: {reason}")]
    Write {
        /// The file being written.
        path: PathBuf,
        /// Why it failed.
        reason: String,
    },
}

#[derive(serde::Deserialize)]
struct Envelope {
    model: String,
    format_version: u32,
    config: serde_json::Value,
}

/// A loaded model file. `C` is the model's config type.
#[derive(Debug)]
pub struct ModelFile<C> {
    /// The weights file (`NAME.safetensors`), as given.
    pub weights_path: PathBuf,
    /// The config file beside it (`NAME.json`).
    pub config_path: PathBuf,
    /// The model's config: the `config` object of the JSON file.
    pub config: C,
    /// The `NAME.stats.json` contents, when that file exists.
    pub extra: Option<serde_json::Value>,
    tensors: HashMap<String, Tensor>,
}

/// `NAME.safetensors` -> `NAME.json`.
pub fn config_path_for(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// `NAME.safetensors` -> `NAME.stats.json`.
pub fn extra_path_for(weights: &Path) -> PathBuf {
    weights.with_extension("stats.json")
}

/// The contents of a model's files, read by whoever has them (the file system in
/// [`ModelFile::load`], the asset server in the Bevy plugin's loaders). `extra` is `None` when the
/// `NAME.stats.json` file does not exist.
#[derive(Clone, Copy, Debug)]
pub struct ModelFileBytes<'a> {
    /// Contents of `NAME.safetensors`.
    pub weights: &'a [u8],
    /// Contents of `NAME.json`.
    pub config: &'a [u8],
    /// Contents of `NAME.stats.json`; `None` when that file does not exist.
    pub extra: Option<&'a [u8]>,
}

fn parse_json(path: &Path, bytes: &[u8]) -> Result<serde_json::Value, ModelFileError> {
    serde_json::from_slice(bytes).map_err(|source| ModelFileError::Json { path: path.to_path_buf(), source })
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, ModelFileError> {
    std::fs::read(path).map_err(|source| match source.kind() {
        std::io::ErrorKind::NotFound => ModelFileError::Missing { path: path.to_path_buf() },
        _ => ModelFileError::Io { path: path.to_path_buf(), source },
    })
}

/// A model's files read from the file system (see [`ModelFileBytes`]).
#[derive(Clone, Debug)]
pub struct ModelFileContents {
    /// Contents of `NAME.safetensors`.
    pub weights: Vec<u8>,
    /// Contents of `NAME.json`.
    pub config: Vec<u8>,
    /// Contents of `NAME.stats.json`; `None` when that file does not exist.
    pub extra: Option<Vec<u8>>,
}

impl ModelFileContents {
    /// Reads `weights`, its config and, if present, its extra JSON.
    pub fn read(weights: &Path) -> Result<Self, ModelFileError> {
        // The config first: a missing config is the likelier mistake and names the file to fix.
        let config = read_bytes(&config_path_for(weights))?;
        let weight_bytes = read_bytes(weights)?;
        let extra_path = extra_path_for(weights);
        let extra = if extra_path.is_file() { Some(read_bytes(&extra_path)?) } else { None };
        Ok(Self { weights: weight_bytes, config, extra })
    }

    /// The contents borrowed as [`ModelFileBytes`], for [`ModelFile::from_bytes`].
    pub fn bytes(&self) -> ModelFileBytes<'_> {
        ModelFileBytes { weights: &self.weights, config: &self.config, extra: self.extra.as_deref() }
    }
}

impl<C: DeserializeOwned> ModelFile<C> {
    /// Loads `weights` and its config (which must say `model`), and the extra JSON if present.
    /// Reads the files and hands them to [`ModelFile::from_bytes`].
    pub fn load(weights: &Path, model: &str, device: &Device) -> Result<Self, ModelFileError> {
        Self::from_bytes(weights, ModelFileContents::read(weights)?.bytes(), model, device)
    }

    /// A model file from its files' contents. `weights` is the weights file's path, used to name
    /// the config (`NAME.json`) and extra (`NAME.stats.json`) files in errors.
    pub fn from_bytes(
        weights: &Path,
        bytes: ModelFileBytes<'_>,
        model: &str,
        device: &Device,
    ) -> Result<Self, ModelFileError> {
        let config_path = config_path_for(weights);
        let envelope: Envelope = serde_json::from_value(parse_json(&config_path, bytes.config)?)
            .map_err(|source| ModelFileError::Json { path: config_path.clone(), source })?;
        if envelope.model != model {
            return Err(ModelFileError::WrongModel {
                path: config_path,
                expected: model.into(),
                found: envelope.model,
            });
        }
        if envelope.format_version != MODEL_FORMAT_VERSION {
            return Err(ModelFileError::UnsupportedVersion {
                path: config_path,
                found: envelope.format_version,
                supported: MODEL_FORMAT_VERSION,
            });
        }
        let config: C = serde_json::from_value(envelope.config)
            .map_err(|e| ModelFileError::ConfigMismatch { path: config_path.clone(), reason: e.to_string() })?;
        let tensors = candle_core::safetensors::load_buffer(bytes.weights, device)
            .map_err(|e| ModelFileError::Safetensors { path: weights.to_path_buf(), reason: e.to_string() })?;
        let extra = bytes.extra.map(|b| parse_json(&extra_path_for(weights), b)).transpose()?;
        Ok(Self { weights_path: weights.to_path_buf(), config_path, config, extra, tensors })
    }
}

impl<C> ModelFile<C> {
    /// Tensor names in the file, sorted.
    pub fn tensor_names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self.tensors.keys().map(String::as_str).collect();
        names.sort();
        names
    }

    /// Every tensor in the file by name.
    pub fn tensor_map(&self) -> &HashMap<String, Tensor> {
        &self.tensors
    }

    /// One tensor, which must have `shape`.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<&Tensor, ModelFileError> {
        let t = self
            .tensors
            .get(name)
            .ok_or_else(|| ModelFileError::MissingTensor { path: self.weights_path.clone(), name: name.into() })?;
        if t.dims() != shape {
            return Err(ModelFileError::WrongShape {
                path: self.weights_path.clone(),
                name: name.into(),
                expected: shape.to_vec(),
                found: t.dims().to_vec(),
            });
        }
        Ok(t)
    }

    /// Copies the file's tensors into the variables the model created in `varmap`. Every variable
    /// must be in the file with its shape, and the file may hold nothing else.
    pub fn load_into(&self, varmap: &VarMap) -> Result<(), ModelFileError> {
        self.load_part_into(varmap)?;
        let data = self.lock(varmap)?;
        if let Some(extra) = self.tensor_names().into_iter().find(|n| !data.contains_key(*n)) {
            return Err(ModelFileError::UnexpectedTensor { path: self.weights_path.clone(), name: extra.into() });
        }
        Ok(())
    }

    /// Like [`load_into`](Self::load_into), but the file may hold more tensors than `varmap` has
    /// variables (one branch of a model, fine-tuning from a complete model).
    pub fn load_part_into(&self, varmap: &VarMap) -> Result<(), ModelFileError> {
        let data = self.lock(varmap)?;
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        for name in &names {
            let var = &data[*name];
            let t = self.tensor(name, var.dims())?;
            let t = t.to_dtype(var.dtype()).and_then(|t| t.to_device(var.device())).and_then(|t| var.set(&t));
            t.map_err(|e| ModelFileError::Safetensors { path: self.weights_path.clone(), reason: e.to_string() })?;
        }
        Ok(())
    }

    fn lock<'a>(
        &self,
        varmap: &'a VarMap,
    ) -> Result<std::sync::MutexGuard<'a, HashMap<String, candle_core::Var>>, ModelFileError> {
        varmap.data().lock().map_err(|_| ModelFileError::ConfigMismatch {
            path: self.weights_path.clone(),
            reason: "variable store lock poisoned".into(),
        })
    }

    /// A [`VarBuilder`] over the file's tensors (for models built straight from it; shape errors
    /// then come from candle, so prefer [`load_into`](Self::load_into) for friendlier errors).
    pub fn var_builder(&self, dtype: DType, device: &Device) -> VarBuilder<'static> {
        VarBuilder::from_tensors(self.tensors.clone(), dtype, device)
    }

    /// The extra JSON as a typed value; `Ok(None)` when there was no extra file.
    pub fn extra_as<E: DeserializeOwned>(&self) -> Result<Option<E>, ModelFileError> {
        let path = extra_path_for(&self.weights_path);
        self.extra
            .clone()
            .map(|v| serde_json::from_value(v).map_err(|source| ModelFileError::Json { path, source }))
            .transpose()
    }

    /// A [`ModelFileError::ConfigMismatch`] naming this file's config, for checks the model makes.
    pub fn config_mismatch(&self, reason: impl Into<String>) -> ModelFileError {
        ModelFileError::ConfigMismatch { path: self.config_path.clone(), reason: reason.into() }
    }
}

/// Writes `varmap` to `weights`, the config beside it and, when given, the extra JSON.
pub fn save_model_file<C: Serialize>(
    weights: &Path,
    model: &str,
    varmap: &VarMap,
    config: &C,
    extra: Option<&serde_json::Value>,
) -> Result<(), ModelFileError> {
    let write_err = |path: &Path| {
        let path = path.to_path_buf();
        move |e: String| ModelFileError::Write { path, reason: e }
    };
    if let Some(dir) = weights.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| ModelFileError::Io { path: dir.to_path_buf(), source })?;
    }
    let tensors = {
        let data = varmap.data().lock().map_err(|_| write_err(weights)("variable store lock poisoned".into()))?;
        data.iter()
            .map(|(name, var)| Ok((name.clone(), stored(var.as_tensor())?)))
            .collect::<candle_core::Result<HashMap<String, Tensor>>>()
            .map_err(|e| write_err(weights)(e.to_string()))?
    };
    candle_core::safetensors::save(&tensors, weights).map_err(|e| write_err(weights)(e.to_string()))?;
    let config_path = config_path_for(weights);
    let envelope = serde_json::json!({
        "model": model,
        "format_version": MODEL_FORMAT_VERSION,
        "config": serde_json::to_value(config).map_err(|e| write_err(&config_path)(e.to_string()))?,
    });
    let text = serde_json::to_string_pretty(&envelope).map_err(|e| write_err(&config_path)(e.to_string()))?;
    std::fs::write(&config_path, text).map_err(|source| ModelFileError::Io { path: config_path.clone(), source })?;
    if let Some(extra) = extra {
        let path = extra_path_for(weights);
        let text = serde_json::to_string(extra).map_err(|e| write_err(&path)(e.to_string()))?;
        std::fs::write(&path, text).map_err(|source| ModelFileError::Io { path: path.clone(), source })?;
    }
    Ok(())
}

/// A float tensor in [`STORED_DTYPE`] (other dtypes are kept).
fn stored(t: &Tensor) -> candle_core::Result<Tensor> {
    if t.dtype().is_float() { t.to_dtype(STORED_DTYPE) } else { Ok(t.clone()) }
}

/// Rewrites a weights file with its float tensors in [`STORED_DTYPE`] (config and extra files are
/// left alone). Returns the file's size before and after (bytes).
pub fn rewrite_weights_f16(weights: &Path) -> Result<(u64, u64), ModelFileError> {
    let before = read_bytes(weights)?;
    let tensors = candle_core::safetensors::load_buffer(&before, &Device::Cpu)
        .map_err(|e| ModelFileError::Safetensors { path: weights.to_path_buf(), reason: e.to_string() })?;
    let converted = tensors
        .iter()
        .map(|(name, t)| Ok((name.clone(), stored(t)?)))
        .collect::<candle_core::Result<HashMap<String, Tensor>>>()
        .map_err(|e| ModelFileError::Write { path: weights.to_path_buf(), reason: e.to_string() })?;
    candle_core::safetensors::save(&converted, weights)
        .map_err(|e| ModelFileError::Write { path: weights.to_path_buf(), reason: e.to_string() })?;
    let after =
        std::fs::metadata(weights).map_err(|source| ModelFileError::Io { path: weights.to_path_buf(), source })?;
    Ok((before.len() as u64, after.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::Init;
    use serde::Deserialize;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct TinyConfig {
        width: usize,
    }

    fn build(vm: &VarMap, width: usize) {
        let vb = VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu);
        vb.get_with_hints((width, 2), "fc.weight", Init::Randn { mean: 0.0, stdev: 1.0 }).unwrap();
        vb.get_with_hints(width, "fc.bias", Init::Const(0.5)).unwrap();
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hosig_model_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn round_trip_and_typed_errors() {
        let dir = temp_dir("round_trip");
        let weights = dir.join("tiny.safetensors");
        let vm = VarMap::new();
        build(&vm, 4);
        let stats = serde_json::json!({"mean": [1.0, 2.0]});
        save_model_file(&weights, "tiny", &vm, &TinyConfig { width: 4 }, Some(&stats)).unwrap();
        assert!(dir.join("tiny.json").is_file() && dir.join("tiny.stats.json").is_file());

        let file = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap();
        assert_eq!(file.config, TinyConfig { width: 4 });
        assert_eq!(file.tensor_names(), vec!["fc.bias", "fc.weight"]);
        let loaded = VarMap::new();
        build(&loaded, 4);
        file.load_into(&loaded).unwrap();
        let a = vm.data().lock().unwrap()["fc.weight"].as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = loaded.data().lock().unwrap()["fc.weight"].as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Stored as f16: each value within half a unit in the last place of f16 (2^-11 relative).
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= x.abs() * 4.9e-4 + 1e-7), "{a:?} vs {b:?}");
        assert!(file.tensor_map().values().all(|t| t.dtype() == STORED_DTYPE));
        #[derive(Deserialize)]
        struct Stats {
            mean: Vec<f32>,
        }
        assert_eq!(file.extra_as::<Stats>().unwrap().unwrap().mean, vec![1.0, 2.0]);

        // A model of another width: the shape error names the tensor and the file.
        let wider = VarMap::new();
        build(&wider, 8);
        let err = file.load_into(&wider).unwrap_err();
        assert!(matches!(&err, ModelFileError::WrongShape { name, .. } if name == "fc.bias"), "{err}");
        assert!(err.to_string().contains("tiny.safetensors"), "{err}");

        // A model with fewer tensors than the file.
        let smaller = VarMap::new();
        VarBuilder::from_varmap(&smaller, DType::F32, &Device::Cpu)
            .get_with_hints(4, "fc.bias", Init::Const(0.0))
            .unwrap();
        assert!(matches!(file.load_into(&smaller).unwrap_err(), ModelFileError::UnexpectedTensor { .. }));
        assert!(matches!(file.tensor("nope", &[1]).unwrap_err(), ModelFileError::MissingTensor { .. }));

        let err = ModelFile::<TinyConfig>::load(&weights, "sgap", &Device::Cpu).unwrap_err();
        assert!(matches!(err, ModelFileError::WrongModel { .. }), "{err}");
        std::fs::write(dir.join("tiny.json"), r#"{"model":"tiny","format_version":1,"config":{"depth":3}}"#).unwrap();
        let err = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap_err();
        assert!(matches!(err, ModelFileError::ConfigMismatch { .. }), "{err}");
        std::fs::write(dir.join("tiny.json"), r#"{"model":"tiny","format_version":9,"config":{"width":4}}"#).unwrap();
        let err = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap_err();
        assert!(matches!(err, ModelFileError::UnsupportedVersion { found: 9, .. }), "{err}");
        std::fs::write(dir.join("tiny.json"), r#"{"model":"tiny","format_version":1,"config":{"width":4}}"#).unwrap();
        std::fs::write(&weights, b"not safetensors").unwrap();
        let err = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap_err();
        assert!(matches!(err, ModelFileError::Safetensors { .. }), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn f32_weights_are_rewritten_as_f16_and_load_the_same() {
        let dir = temp_dir("rewrite");
        let weights = dir.join("tiny.safetensors");
        let vm = VarMap::new();
        build(&vm, 64);
        vm.save(&weights).unwrap(); // f32, as older files are
        save_model_file(&dir.join("unused.safetensors"), "tiny", &vm, &TinyConfig { width: 64 }, None).unwrap();
        std::fs::copy(dir.join("unused.json"), dir.join("tiny.json")).unwrap();
        let before = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap();
        assert!(before.tensor_map().values().all(|t| t.dtype() == DType::F32));
        let (old, new) = rewrite_weights_f16(&weights).unwrap();
        assert!(new < old * 6 / 10, "{old} -> {new} bytes");
        let after = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap();
        let (x, y) = (&before.tensor_map()["fc.weight"], &after.tensor_map()["fc.weight"]);
        assert_eq!(y.dtype(), DType::F16);
        let diff = (x - y.to_dtype(DType::F32).unwrap()).unwrap().abs().unwrap().max_all().unwrap();
        assert!(diff.to_scalar::<f32>().unwrap() < 5e-3);
        assert!(rewrite_weights_f16(&dir.join("absent.safetensors")).is_err());
    }

    #[test]
    fn missing_files_are_named() {
        let dir = temp_dir("missing");
        let weights = dir.join("absent.safetensors");
        let err = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap_err();
        assert!(matches!(&err, ModelFileError::Missing { path } if path.ends_with("absent.json")), "{err}");
        std::fs::write(dir.join("absent.json"), r#"{"model":"tiny","format_version":1,"config":{"width":4}}"#).unwrap();
        let err = ModelFile::<TinyConfig>::load(&weights, "tiny", &Device::Cpu).unwrap_err();
        assert!(matches!(&err, ModelFileError::Missing { path } if path.ends_with("absent.safetensors")), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
