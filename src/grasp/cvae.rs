//! The SGAP conditional VAE (after GOAL's GNet), in candle.
//!
//! - Encoder: the whole training record up to the scene points (pose, 400 body vertices, their
//!   offsets to the object, head direction, object translation, object and scene BPS: 4679
//!   values, normalized) -> 256 -> two residual blocks -> mean and log-variance of a 16-d latent.
//! - Decoder: the condition (object translation, object BPS, scene BPS: 2051) and the latent ->
//!   256 -> two residual blocks -> the 225 pose values (normalized, de-normalized inside).
//! - Losses: pose (L1), body vertices (L1, through differentiable forward kinematics and linear
//!   blend skinning of the decoded pose), KL, and the scene-distance loss `L_sd`: the mean squared
//!   distance of the 22 body joints to the context points within 0.3 m, with the negative weight of
//!   the authors' config (a repulsion). Weights: pose 20, vertices 5, scene -0.5 (REFERENCE.md);
//!   KL 0.005 (GOAL's coefficient; REFERENCE.md lists none).
//! - Without scene awareness (the ablation), the scene BPS is zeroed and `L_sd` dropped.

use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::{Linear, Module, VarBuilder};
use serde::{Deserialize, Serialize};

use super::features::{CONDITION, CONDITION_DIM, ENCODER_DIM, POSE, POSE_DIM, RECORD_LEN, SCENE_BPS};

/// Name of the model in its config file.
pub const MODEL_NAME: &str = "sgap";

/// Weights of the cVAE's loss terms in the training total (see the [module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    /// Weight of the L1 loss on the raw pose values.
    pub pose: f64,
    /// Weight of the L1 loss on the 400 sampled body vertices of the decoded pose.
    pub vertices: f64,
    /// Weight of the KL divergence of the latent from a standard normal.
    pub kl: f64,
    /// Weight of the scene-distance loss `L_sd`; negative, so it repels the joints from the scene.
    pub scene: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self { pose: 20.0, vertices: 5.0, kl: 0.005, scene: -0.5 }
    }
}

/// Architecture and training settings (the architecture part is checked on resume).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SgapConfig {
    /// Latent dimension (16).
    pub latent: usize,
    /// Width of the hidden layers of the encoder and decoder (256).
    pub hidden: usize,
    /// Residual blocks in each of the encoder and decoder (2).
    pub blocks: usize,
    /// False for the ablation without scene BPS and `L_sd`.
    pub scene_aware: bool,
    /// Loss weights for training.
    pub weights: LossWeights,
    /// AdamW learning rate.
    pub learning_rate: f64,
    /// Records per training step (capped at the training set's size).
    pub batch: usize,
    /// Total optimizer steps of a run (may change on resume).
    pub steps: u64,
    /// Seeds the weight initialization, the per-epoch shuffle and the latent noise of training.
    pub seed: u64,
}

impl Default for SgapConfig {
    fn default() -> Self {
        Self {
            latent: 16,
            hidden: 256,
            blocks: 2,
            scene_aware: true,
            weights: LossWeights::default(),
            learning_rate: 5e-4,
            batch: 128,
            steps: 20_000,
            seed: 1,
        }
    }
}

/// Normalization statistics (the model file's extra JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SgapStats {
    /// Per-column mean of the first [`ENCODER_DIM`] record values over the training rows.
    pub input_mean: Vec<f32>,
    /// Per-column standard deviation of the same columns, floored at 0.01.
    pub input_std: Vec<f32>,
}

impl SgapStats {
    /// Per-column mean and standard deviation of the first [`ENCODER_DIM`] values of `rows`.
    pub fn from_records(records: &[f32], rows: &[usize]) -> Self {
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0f64; ENCODER_DIM];
        let mut sq = vec![0f64; ENCODER_DIM];
        for &r in rows {
            let rec = &records[r * RECORD_LEN..r * RECORD_LEN + ENCODER_DIM];
            for (k, v) in rec.iter().enumerate() {
                mean[k] += *v as f64;
                sq[k] += (*v as f64) * (*v as f64);
            }
        }
        let input_mean: Vec<f32> = mean.iter().map(|m| (m / n) as f32).collect();
        // A floor on the spread keeps near-constant columns (object x, z) from exploding.
        let input_std: Vec<f32> =
            sq.iter().zip(&mean).map(|(s, m)| ((s / n - (m / n).powi(2)).max(0.0).sqrt() as f32).max(0.01)).collect();
        Self { input_mean, input_std }
    }
}

struct ResBlock {
    fc1: Linear,
    fc2: Linear,
}

impl ResBlock {
    fn new(width: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            fc1: candle_nn::linear(width, width, vb.pp("fc1"))?,
            fc2: candle_nn::linear(width, width, vb.pp("fc2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let h = candle_nn::ops::leaky_relu(&self.fc1.forward(x)?, 0.2)?;
        candle_nn::ops::leaky_relu(&(x + self.fc2.forward(&h)?)?, 0.2)
    }
}

/// Normalization constants as tensors.
struct Normalizer {
    mean: Tensor,
    std: Tensor,
}

impl Normalizer {
    fn new(stats: &SgapStats, columns: std::ops::Range<usize>, device: &Device) -> candle_core::Result<Self> {
        let mean = Tensor::from_slice(&stats.input_mean[columns.clone()], columns.len(), device)?;
        let std = Tensor::from_slice(&stats.input_std[columns.clone()], columns.len(), device)?;
        Ok(Self { mean, std })
    }

    fn normalize(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.broadcast_sub(&self.mean)?.broadcast_div(&self.std)
    }

    fn denormalize(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.broadcast_mul(&self.std)?.broadcast_add(&self.mean)
    }
}

/// The decoder: condition + latent -> pose. All that inference needs.
pub struct SgapDecoder {
    /// The configuration the decoder was built with.
    pub config: SgapConfig,
    input: Linear,
    blocks: Vec<ResBlock>,
    output: Linear,
    condition: Normalizer,
    pose: Normalizer,
    scene_mask: Tensor,
}

impl SgapDecoder {
    /// Builds the decoder from the variables under `dec.` in `vb`, normalizing with `stats`; without scene
    /// awareness the scene BPS columns of the condition are masked to zero.
    pub fn new(config: &SgapConfig, stats: &SgapStats, vb: VarBuilder) -> candle_core::Result<Self> {
        let device = vb.device().clone();
        let input = candle_nn::linear(CONDITION_DIM + config.latent, config.hidden, vb.pp("dec.in"))?;
        let blocks = (0..config.blocks)
            .map(|i| ResBlock::new(config.hidden, vb.pp(format!("dec.block{i}"))))
            .collect::<candle_core::Result<_>>()?;
        let output = candle_nn::linear(config.hidden, POSE_DIM, vb.pp("dec.out"))?;
        let mask: Vec<f32> =
            CONDITION.map(|c| if !config.scene_aware && SCENE_BPS.contains(&c) { 0.0 } else { 1.0 }).collect();
        Ok(Self {
            config: config.clone(),
            input,
            blocks,
            output,
            condition: Normalizer::new(stats, CONDITION, &device)?,
            pose: Normalizer::new(stats, POSE, &device)?,
            scene_mask: Tensor::from_vec(mask, CONDITION_DIM, &device)?,
        })
    }

    /// Raw condition values (B, 2051) and latents (B, latent) -> raw pose values (B, 225).
    pub fn decode(&self, condition: &Tensor, z: &Tensor) -> candle_core::Result<Tensor> {
        let c = self.condition.normalize(condition)?.broadcast_mul(&self.scene_mask)?;
        let mut h = candle_nn::ops::leaky_relu(&self.input.forward(&Tensor::cat(&[&c, z], 1)?)?, 0.2)?;
        for b in &self.blocks {
            h = b.forward(&h)?;
        }
        self.pose.denormalize(&self.output.forward(&h)?)
    }
}

/// The encoder, for training.
pub struct SgapEncoder {
    input: Linear,
    blocks: Vec<ResBlock>,
    output: Linear,
    norm: Normalizer,
    scene_mask: Tensor,
    latent: usize,
}

impl SgapEncoder {
    /// Builds the encoder from the variables under `enc.` in `vb`, normalizing with `stats`; without scene
    /// awareness the scene BPS columns are masked to zero.
    pub fn new(config: &SgapConfig, stats: &SgapStats, vb: VarBuilder) -> candle_core::Result<Self> {
        let device = vb.device().clone();
        let mask: Vec<f32> =
            (0..ENCODER_DIM).map(|c| if !config.scene_aware && SCENE_BPS.contains(&c) { 0.0 } else { 1.0 }).collect();
        Ok(Self {
            input: candle_nn::linear(ENCODER_DIM, config.hidden, vb.pp("enc.in"))?,
            blocks: (0..config.blocks)
                .map(|i| ResBlock::new(config.hidden, vb.pp(format!("enc.block{i}"))))
                .collect::<candle_core::Result<_>>()?,
            output: candle_nn::linear(config.hidden, 2 * config.latent, vb.pp("enc.out"))?,
            norm: Normalizer::new(stats, 0..ENCODER_DIM, &device)?,
            scene_mask: Tensor::from_vec(mask, ENCODER_DIM, &device)?,
            latent: config.latent,
        })
    }

    /// Raw encoder inputs (B, [`ENCODER_DIM`]) -> the latent's mean and log-variance (each (B, latent); the
    /// log-variance clamped to [-10, 10]).
    pub fn encode(&self, x: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let x = self.norm.normalize(x)?.broadcast_mul(&self.scene_mask)?;
        let mut h = candle_nn::ops::leaky_relu(&self.input.forward(&x)?, 0.2)?;
        for b in &self.blocks {
            h = b.forward(&h)?;
        }
        let out = self.output.forward(&h)?;
        Ok((out.narrow(1, 0, self.latent)?, out.narrow(1, self.latent, self.latent)?.clamp(-10f32, 10f32)?))
    }
}

/// Whether `path` looks like a trained SGAP model file (weights and config present).
pub fn model_exists(path: &Path) -> bool {
    path.is_file() && crate::nn::model_file::config_path_for(path).is_file()
}
