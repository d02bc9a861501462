//! Training of SCoMoGen in two stages, as in the paper: `main` trains the denoiser (diffusion loss on
//! the clean-motion prediction, plus velocity, acceleration and foot-contact losses); `control`
//! freezes it and trains the control branch (diffusion loss plus the control loss: decoded pelvis
//! and wrists against the hints at the hinted frames). Checkpoints, a loss CSV and its plot go to the run directory.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{D, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use crate::corpus::windows::{CorpusData, CorpusError, Window};
use crate::diffusion::config::{HintEntry, ScoMoGenConfig};
use crate::diffusion::decode::{LEG_JOINTS, decode_window, leg_positions};
use crate::diffusion::layout::{
    CONTROL_DIM, CONTROL_LEFT_ROT, CONTROL_LEFT_WRIST, CONTROL_PELVIS, CONTROL_RIGHT_ROT, CONTROL_RIGHT_WRIST,
    MASK_LEFT, MASK_PELVIS, MASK_RIGHT, MODEL_NAME, hint_input, token_labels,
};
use crate::diffusion::model::{
    DTYPE, Denoiser, DenoiserInput, Mode, control_copy_name, denoiser_frames, timestep_embedding,
};
use crate::diffusion::schedule::NoiseSchedule;
use crate::learn::{
    AdamW, AdamWParams, CheckpointMeta, LearnError, LossLog, Progress, resume_or_start, save_checkpoint,
};
use crate::motion::{FEATURE_DIM, FOOT_CONTACT, FeatureStats, JOINT_VEL, LOCAL_POS};
use crate::nn::{ModelFile, ModelFileError, NoiseRng, save_model_file};
use crate::skeleton::{LEFT_ANKLE, LEFT_FOOT, RIGHT_ANKLE, RIGHT_FOOT, Skeleton};

/// Which of the two training stages runs (`--stage`); each keeps its checkpoints in its own directory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Stage 1: the denoiser's main branch (with its hint encoder when the config's `hint_entry` is
    /// `main`, and then the whole model).
    Main,
    /// Stage 2: the control branch, initialised as a copy of the frozen stage-1 main branch.
    Control,
}

/// Training settings (saved in the checkpoint; `steps`, `minutes` and the paths may change on resume).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The stage trained.
    pub stage: Stage,
    /// Optimizer steps to train up to, counted from the start (a resumed run continues to the same total).
    pub steps: u64,
    /// Wall-clock budget; training stops at whichever of `steps` and this comes first.
    pub minutes: Option<f64>,
    /// Windows per batch, drawn at random (with replacement) from the training windows.
    pub batch: usize,
    /// Peak learning rate, reached after `warmup` steps, then decayed by a cosine to a tenth at `steps`.
    pub lr: f64,
    /// Steps of the linear learning-rate warm-up.
    pub warmup: u64,
    /// Seed of the window picks, noise levels and noise (and of the fixed validation batch).
    pub seed: u64,
    /// Steps between checkpoints (one is also saved when training stops).
    pub checkpoint_every: u64,
    /// Steps between rows of `loss.csv`, each with the validation loss (when windows are held out).
    pub log_every: u64,
    /// Weight of the velocity loss: error of the frame-to-frame differences of the features.
    pub velocity_weight: f32,
    /// Weight of the frame-to-frame change of velocity (second differences of the features): what
    /// pops and token seams are made of.
    pub acceleration_weight: f32,
    /// Weight of the foot-contact loss: squared velocity of the feet in ground-truth contact ((cm/frame)^2).
    pub foot_weight: f32,
    /// Weight of the leg kinematics loss: hips, knees, ankles and feet placed by forward kinematics
    /// of the predicted rotations against the ground truth's positions, in units of each position
    /// feature's standard deviation (so it weighs like the diffusion loss). Why: a character plays the
    /// rotations; the position and velocity blocks alone let the two disagree, and the feet slide.
    #[serde(default)]
    pub leg_weight: f32,
    /// Weight of the kinematic foot-contact loss: squared window-frame velocity ((cm/frame)^2) of the
    /// ankles and balls placed by the rotations and the root, where the ground truth has contact.
    #[serde(default)]
    pub leg_contact_weight: f32,
    /// Weight of the control loss ([`control_error`]): wherever the model takes hints (stage `control`,
    /// or stage `main` with `hint_entry: main`).
    pub control_weight: f32,
    /// Every `holdout_every`-th clip is held out for validation (and the quality report).
    pub holdout_every: usize,
    /// Diffusion steps are drawn from `min_noise_step..` (0: all). Hints matter where the noise
    /// hides the motion: at low noise the noisy frames already carry the hinted path, so the
    /// control loss is met with the control branch doing nothing.
    pub min_noise_step: usize,
    /// A model file whose tensors start the trained variables (fine-tuning; ignored on resume): every
    /// variable the stage trains must be in it, with its shape, and its config must be the run's.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// Largest standard deviation (normalized feature units) of the noise put on the prefix the
    /// network is given, in half the training windows (each such window draws its own level up to
    /// this; 0 turns it off). Why: in the product the prefix is the network's own last frames, never
    /// as clean as capture, and a network that only ever saw clean prefixes steps from a real
    /// prefix and glides from its own (docs/MODELS.md). The losses still see the clean prefix.
    #[serde(default)]
    pub prefix_noise: f32,
    /// Fraction of each batch whose prefix is the network's own: the window `frames` earlier in the
    /// same clip is sampled by the model being trained (DDIM, its `sample_steps`, with its hints, no
    /// guidance), and its last `prefix` generated frames, which stand where this window's prefix
    /// stands, replace the real ones. The target is the real continuation with the prefix's offset
    /// at the seam fading out over [`OWN_PREFIX_FADE`] frames, so the network learns to continue its
    /// own frames and to recover towards the hints, without a jump at the seam. 0 turns it off.
    /// Why: in the product every segment continues the network's own frames; trained on real
    /// prefixes only, the path weights step from capture and glide on the product's routes.
    #[serde(default)]
    pub own_prefix: f32,
}

/// Frames (one e-folding) over which an own-prefix window's target moves from where the network's
/// prefix ended to the real continuation ([`TrainConfig::own_prefix`]).
pub const OWN_PREFIX_FADE: f32 = 10.0;

impl TrainConfig {
    /// The default settings of `stage` (stage `control` takes half the learning rate of `main`).
    pub fn new(stage: Stage) -> Self {
        Self {
            stage,
            steps: 2400,
            minutes: None,
            batch: 16,
            lr: match stage {
                Stage::Main => 4e-4,
                Stage::Control => 2e-4,
            },
            warmup: 100,
            seed: 1,
            checkpoint_every: 200,
            log_every: 20,
            velocity_weight: 1.0,
            acceleration_weight: 1.0,
            foot_weight: 2.0,
            // Off: tried on the shipped weights and not kept (docs/MODELS.md, "Leg kinematics loss").
            leg_weight: 0.0,
            leg_contact_weight: 0.0,
            control_weight: 1.0,
            holdout_every: 20,
            min_noise_step: 0,
            init: None,
            prefix_noise: 0.0,
            own_prefix: 0.0,
        }
    }
}

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The corpus could not be loaded.
    #[error(transparent)]
    Corpus(#[from] CorpusError),
    /// A checkpoint, the loss log or its plot could not be read or written.
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// The stage-1 weights could not be loaded or do not fit, or the trained model could not be written.
    #[error(transparent)]
    ModelFile(#[from] ModelFileError),
    /// A tensor operation failed.
    #[error("model error: {0}")]
    Candle(#[from] candle_core::Error),
    /// The model config, the corpus windows or the stage-1 variables do not fit the run.
    #[error("{0}")]
    Invalid(String),
    /// The loss became non-finite: `loss` is its value at optimizer step `step`.
    #[error("training diverged at step {step}: loss {loss}")]
    Diverged {
        /// The optimizer step whose loss was non-finite.
        step: u64,
        /// That loss (NaN or infinite).
        loss: f64,
    },
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// The stage trained.
    pub stage: Stage,
    /// The step training started from: 0, or the checkpoint's step on resume.
    pub first_step: u64,
    /// The step training stopped at: `steps`, or earlier when `minutes` ran out.
    pub last_step: u64,
    /// Wall time of the training loop, final checkpoint and plot included (s).
    pub seconds: f64,
    /// Steps of this run per second of `seconds`.
    pub steps_per_second: f64,
    /// Total training loss of the last step; NaN when no step ran.
    pub final_loss: f64,
    /// Total loss of the fixed validation batch at the last logged step; NaN when none was computed.
    pub final_validation: f64,
    /// Parameters of the model: the trained variables, plus the frozen main branch in stage `control`.
    pub parameters: usize,
    /// The model file the stage wrote: the stage-1 weights, or the complete model (`model_out`).
    pub weights: PathBuf,
}

/// Windows split into training and held-out sets by clip.
pub fn split_windows(data: &CorpusData, holdout_every: usize) -> (Vec<Window>, Vec<Window>) {
    data.manifest
        .windows
        .iter()
        .partition(|w| holdout_every == 0 || (w.clip as usize) % holdout_every != holdout_every - 1)
}

/// A batch in tensors.
pub struct Batch {
    /// `[b, window, feature_dim]` clean normalized features.
    pub clean: Tensor,
    /// `[b, window, frame_input]` noised, with the prefix clean and flagged.
    pub noisy: Tensor,
    /// `[b, d_model]` embedding of each window's diffusion step.
    pub time: Tensor,
    /// `[b, tokens]` u32 action label per token.
    pub labels: Tensor,
    /// `[b, window, hint_input]`.
    pub hints: Tensor,
    /// `[b, window, CONTROL_DIM]` targets and `[b, window, 3]` masks (pelvis, left, right), window frame.
    pub targets: Tensor,
    /// `[b, window, 3]`: 1 where the group is hinted (after the augmentation's drops), else 0.
    pub target_mask: Tensor,
    /// `[b, window, 4]` ground-truth foot contacts (left ankle, left foot, right ankle, right foot).
    pub contacts: Tensor,
}

struct BatchMaker<'a> {
    cfg: &'a ScoMoGenConfig,
    data: &'a CorpusData,
    normalized: Vec<f32>,
    schedule: NoiseSchedule,
    min_step: usize,
    prefix_noise: f32,
    device: Device,
}

impl<'a> BatchMaker<'a> {
    fn new(cfg: &'a ScoMoGenConfig, data: &'a CorpusData, min_step: usize, prefix_noise: f32) -> Self {
        let mut normalized = data.features.clone();
        for frame in normalized.chunks_exact_mut(FEATURE_DIM) {
            data.stats.normalize(frame);
        }
        let schedule = NoiseSchedule::cosine(cfg.diffusion_steps);
        let min_step = min_step.min(schedule.steps() - 1);
        Self { cfg, data, normalized, schedule, min_step, prefix_noise, device: Device::Cpu }
    }

    /// A batch of `windows` with noise levels and noise from `rng`. `augment` drops hint groups at
    /// random so the control branch learns every combination (including none); `noise_prefix`
    /// noises the prefixes ([`TrainConfig::prefix_noise`]; no draws when that is 0, so runs without
    /// it repeat exactly).
    fn make(
        &self,
        windows: &[Window],
        rng: &mut NoiseRng,
        augment: bool,
        noise_prefix: bool,
    ) -> candle_core::Result<Batch> {
        self.make_with(windows, &[], rng, augment, noise_prefix)
    }

    /// [`BatchMaker::make`] where `own[i]`, for each of the first `own.len()` windows, is its prefix
    /// as the network made it (`prefix x FEATURE_DIM`, normalized): it replaces the real prefix, and
    /// the target fades from its offset at the seam to the real continuation
    /// ([`TrainConfig::own_prefix`]).
    fn make_with(
        &self,
        windows: &[Window],
        own: &[Vec<f32>],
        rng: &mut NoiseRng,
        augment: bool,
        noise_prefix: bool,
    ) -> candle_core::Result<Batch> {
        let cfg = self.cfg;
        let (l, fdim) = (cfg.window(), FEATURE_DIM);
        let b = windows.len();
        let mut clean = Vec::with_capacity(b * l * fdim);
        let mut noisy = Vec::with_capacity(b * l * fdim);
        let mut known = Vec::with_capacity(b * l);
        let mut alpha_bar = Vec::with_capacity(b);
        let mut steps = Vec::with_capacity(b);
        let mut labels = Vec::with_capacity(b * cfg.tokens());
        let mut hints = Vec::with_capacity(b * l * cfg.hint_input());
        let mut targets = Vec::with_capacity(b * l * CONTROL_DIM);
        let mut target_mask = Vec::with_capacity(b * l * 3);
        let mut contacts = Vec::with_capacity(b * l * 4);
        for (i, w) in windows.iter().enumerate() {
            let first = self.data.manifest.clips[w.clip as usize].frame_offset + w.start as usize;
            let real = &self.normalized[first * fdim..(first + l) * fdim];
            let own_window;
            let x0 = match own.get(i) {
                Some(prefix) => {
                    own_window = own_prefix_window(real, prefix, cfg.prefix);
                    &own_window[..]
                }
                None => real,
            };
            let raw = self.data.window_features(w);
            let t = self.min_step + rng.below(self.schedule.steps() - self.min_step);
            let ab = self.schedule.alpha_bar[t];
            let (sa, sn) = (ab.sqrt(), (1.0 - ab).sqrt());
            let prefix_sigma = if noise_prefix && self.prefix_noise > 0.0 && rng.uniform01() < 0.5 {
                self.prefix_noise * rng.uniform01()
            } else {
                0.0
            };
            for f in 0..l {
                let row = &x0[f * fdim..(f + 1) * fdim];
                clean.extend_from_slice(row);
                if f < cfg.prefix {
                    if prefix_sigma > 0.0 {
                        noisy.extend(row.iter().map(|v| v + prefix_sigma * rng.standard_normal()));
                    } else {
                        noisy.extend_from_slice(row);
                    }
                } else {
                    noisy.extend(row.iter().map(|v| sa * v + sn * rng.standard_normal()));
                }
                known.push((f < cfg.prefix) as u8 as f32);
                contacts.extend_from_slice(&raw[f * fdim + FOOT_CONTACT.start..f * fdim + FOOT_CONTACT.end]);
            }
            steps.push(t as f32);
            alpha_bar.push(ab);
            labels.extend(token_labels(cfg, self.data.window_labels(w)));
            let (controls, mut mask) = self.data.window_controls(w);
            if augment {
                let r = rng.uniform01();
                let drop = if r < 0.1 {
                    MASK_PELVIS | MASK_LEFT | MASK_RIGHT
                } else if r < 0.25 {
                    MASK_PELVIS
                } else {
                    0
                };
                for m in &mut mask {
                    *m &= !drop;
                    // Thin the waypoints now and then, so sparse hints are followed too.
                    if *m & MASK_PELVIS != 0 && rng.uniform01() < 0.15 {
                        *m &= !MASK_PELVIS;
                    }
                }
            }
            hints.extend(hint_input(cfg, &controls, &mask));
            targets.extend_from_slice(&controls);
            for m in &mask {
                target_mask.extend([MASK_PELVIS, MASK_LEFT, MASK_RIGHT].map(|bit| (m & bit != 0) as u8 as f32));
            }
        }
        let dev = &self.device;
        Ok(Batch {
            clean: Tensor::from_vec(clean, (b, l, fdim), dev)?,
            noisy: denoiser_frames(
                cfg,
                &Tensor::from_vec(noisy, (b, l, fdim), dev)?,
                &Tensor::from_vec(known, (b, l, 1), dev)?,
                &alpha_bar,
            )?,
            time: timestep_embedding(&steps, cfg.d_model, dev)?,
            labels: Tensor::from_vec(labels, (b, cfg.tokens()), dev)?,
            hints: Tensor::from_vec(hints, (b, l, cfg.hint_input()), dev)?,
            targets: Tensor::from_vec(targets, (b, l, CONTROL_DIM), dev)?,
            target_mask: Tensor::from_vec(target_mask, (b, l, 3), dev)?,
            contacts: Tensor::from_vec(contacts, (b, l, 4), dev)?,
        })
    }
}

/// A window (normalized, `len x FEATURE_DIM`) whose prefix is `own` (`prefix x FEATURE_DIM`) instead
/// of the real one, and whose later frames are the real ones plus the seam's offset (own last prefix
/// frame less the real one) fading over [`OWN_PREFIX_FADE`] frames. Foot contacts stay the real
/// ones: they are labels, not motion.
fn own_prefix_window(real: &[f32], own: &[f32], prefix: usize) -> Vec<f32> {
    let fdim = FEATURE_DIM;
    let mut out = real.to_vec();
    out[..prefix * fdim].copy_from_slice(own);
    let last = (prefix - 1) * fdim;
    let offset: Vec<f32> = (0..fdim).map(|k| own[last + k] - real[last + k]).collect();
    for (f, row) in out.chunks_exact_mut(fdim).enumerate().skip(prefix) {
        let fade = (-((f + 1 - prefix) as f32) / OWN_PREFIX_FADE).exp();
        for (k, v) in row.iter_mut().enumerate() {
            if !FOOT_CONTACT.contains(&k) {
                *v += fade * offset[k];
            }
        }
    }
    out
}

/// Pairs of training windows (this window, the one `frames` earlier in the same clip): the earlier
/// one's generated frames end where this one's prefix ends, as consecutive segments do in the product.
fn segment_pairs(windows: &[Window], frames: usize) -> Vec<(Window, Window)> {
    let by_start: std::collections::HashMap<(u32, u32), Window> =
        windows.iter().map(|w| ((w.clip, w.start), *w)).collect();
    windows
        .iter()
        .filter_map(|w| {
            let start = w.start.checked_sub(frames as u32)?;
            by_start.get(&(w.clip, start)).map(|before| (*w, *before))
        })
        .collect()
}

/// Samples `windows` with `model` as the product's sampler does (DDIM over `cfg.sample_steps`, from
/// each window's real prefix, with its hints, no guidance) and returns each one's last `prefix`
/// generated frames (normalized, `prefix x FEATURE_DIM`): the prefix the next segment would get.
fn own_prefixes(
    model: &Denoiser,
    cfg: &ScoMoGenConfig,
    maker: &BatchMaker,
    windows: &[Window],
    rng: &mut NoiseRng,
) -> candle_core::Result<Vec<Vec<f32>>> {
    let (b, p, l) = (windows.len(), cfg.prefix, cfg.window());
    let batch = maker.make(windows, rng, false, false)?;
    let prefix = batch.clean.narrow(1, 0, p)?;
    let known: Vec<f32> = (0..b * l).map(|i| ((i % l) < p) as u8 as f32).collect();
    let known = Tensor::from_vec(known, (b, l, 1), &maker.device)?;
    let steps = maker.schedule.sampling_steps(cfg.sample_steps);
    let mut x = rng.normal((b, l, FEATURE_DIM), &maker.device)?;
    let mut x0 = x.clone();
    for (i, &t) in steps.iter().enumerate() {
        let ab = maker.schedule.alpha_bar[t] as f64;
        let with_prefix = Tensor::cat(&[&prefix, &x.narrow(1, p, cfg.frames)?], 1)?;
        let frames = denoiser_frames(cfg, &with_prefix, &known, &vec![ab as f32; b])?;
        let time = timestep_embedding(&vec![t as f32; b], cfg.d_model, &maker.device)?;
        let input = DenoiserInput {
            frames: &frames,
            time: &time,
            labels: &batch.labels,
            hints: model.takes_hints().then_some(&batch.hints),
        };
        let pred = model.forward(&input, Mode::Infer)?.detach();
        x0 = Tensor::cat(&[&prefix, &pred.narrow(1, p, cfg.frames)?], 1)?;
        if let Some(&next) = steps.get(i + 1) {
            x = crate::diffusion::schedule::ddim_step(&x, &x0, ab, maker.schedule.alpha_bar[next] as f64)?;
        }
    }
    let tail = x0.narrow(1, l - p, p)?.flatten_all()?.to_vec1::<f32>()?;
    Ok(tail.chunks_exact(p * FEATURE_DIM).map(<[f32]>::to_vec).collect())
}

/// Feature statistics as tensors `[1, 1, F]` for denormalizing inside the graph.
pub struct StatTensors {
    /// `[1, 1, FEATURE_DIM]` mean of each feature.
    pub mean: Tensor,
    /// `[1, 1, FEATURE_DIM]` standard deviation of each feature.
    pub std: Tensor,
    /// The skeleton the features were encoded with (for the leg kinematics loss).
    pub skeleton: Skeleton,
}

impl StatTensors {
    /// The mean and standard deviation of `stats` as `[1, 1, FEATURE_DIM]` tensors on `device`.
    pub fn new(stats: &FeatureStats, device: &Device) -> candle_core::Result<Self> {
        Ok(Self {
            mean: Tensor::from_vec(stats.mean.clone(), (1, 1, FEATURE_DIM), device)?,
            std: Tensor::from_vec(stats.std.clone(), (1, 1, FEATURE_DIM), device)?,
            skeleton: Skeleton::canonical(),
        })
    }

    /// Raw features from normalized ones `[b, frames, FEATURE_DIM]`: `x * std + mean`.
    pub fn denormalize(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.broadcast_mul(&self.std)?.broadcast_add(&self.mean)
    }
}

/// The losses of one batch.
pub struct Losses {
    /// The weighted sum of the terms (a scalar), which the optimizer steps on.
    pub total: Tensor,
    /// Mean squared error of the clean-motion prediction over the generated frames (normalized features).
    pub diffusion: f64,
    /// Mean squared error of the prediction's frame-to-frame differences (normalized features).
    pub velocity: f64,
    /// Mean squared error of the prediction's second differences (normalized features).
    pub acceleration: f64,
    /// Mean squared velocity of the predicted feet where the ground truth has contact ((cm/frame)^2).
    pub foot: f64,
    /// Leg kinematics error ([`TrainConfig::leg_weight`]); 0 when its weight is 0.
    pub leg: f64,
    /// Kinematic foot velocity at ground-truth contacts ([`TrainConfig::leg_contact_weight`]).
    pub leg_contact: f64,
    /// Control error of the decoded pelvis and wrists ([`control_error`]); 0 without a control branch.
    pub control: f64,
}

/// Mean over the generated frames (the prefix is given, not predicted).
fn generated(cfg: &ScoMoGenConfig, x: &Tensor) -> candle_core::Result<Tensor> {
    x.narrow(1, cfg.prefix, cfg.frames)
}

/// Control error: mean masked squared distance of pelvis, wrists (m) and wrist rotations (6D) at hinted frames.
pub fn control_error(
    decoded: &crate::diffusion::decode::DecodedWindow,
    targets: &Tensor,
    mask: &Tensor,
) -> candle_core::Result<Tensor> {
    let count = (mask.sum_all()? + 1.0)?;
    control_error_sum(decoded, targets, mask)?.broadcast_div(&count)
}

/// The sum behind [`control_error`]; `mask` may weight the groups (pelvis, left, right).
pub fn control_error_sum(
    decoded: &crate::diffusion::decode::DecodedWindow,
    targets: &Tensor,
    mask: &Tensor,
) -> candle_core::Result<Tensor> {
    use crate::skeleton::{LEFT_WRIST, PELVIS, RIGHT_WRIST};
    let j = &decoded.joints;
    let sq = |a: &Tensor, b: &Tensor| -> candle_core::Result<Tensor> { (a - b)?.sqr()?.sum_keepdim(D::Minus1) };
    let pelvis = sq(&j.narrow(2, PELVIS, 1)?.squeeze(2)?, &targets.narrow(2, CONTROL_PELVIS.start, 3)?)?;
    let lw = sq(&j.narrow(2, LEFT_WRIST, 1)?.squeeze(2)?, &targets.narrow(2, CONTROL_LEFT_WRIST.start, 3)?)?;
    let rw = sq(&j.narrow(2, RIGHT_WRIST, 1)?.squeeze(2)?, &targets.narrow(2, CONTROL_RIGHT_WRIST.start, 3)?)?;
    let rot = &decoded.wrist_rotations;
    let lr = sq(&rot.narrow(2, 0, 1)?.squeeze(2)?, &targets.narrow(2, CONTROL_LEFT_ROT.start, 6)?)?;
    let rr = sq(&rot.narrow(2, 1, 1)?.squeeze(2)?, &targets.narrow(2, CONTROL_RIGHT_ROT.start, 6)?)?;
    // Rotations weigh less: a 6D error of 0.1 is about 6 degrees, a position error of 0.1 is 10 cm.
    let per_group = Tensor::cat(&[pelvis, (lw + (lr * 0.1)?)?, (rw + (rr * 0.1)?)?], 2)?;
    (per_group * mask)?.sum_all()
}

fn batch_losses(
    model: &Denoiser,
    cfg: &ScoMoGenConfig,
    tc: &TrainConfig,
    stats: &StatTensors,
    batch: &Batch,
    mode: Mode,
) -> candle_core::Result<Losses> {
    let with_hints = model.takes_hints();
    let pred = model.forward(
        &DenoiserInput {
            frames: &batch.noisy,
            time: &batch.time,
            labels: &batch.labels,
            hints: with_hints.then_some(&batch.hints),
        },
        mode,
    )?;
    // The sampler puts the real prefix in place of the network's own prefix frames
    // (`Sampler::with_prefix`), so every term that reaches across the seam (the velocity and
    // acceleration at the first generated frames, the root integrated into the decoded pelvis) sees
    // it here too. Before 2026-12-20 they saw the network's prefix output, which no loss ties to the
    // real prefix. (Measured on the path weights, trained with this: the first generated frame
    // still moves the feet 8.5-11 cm, the capture 2-4 cm; the seam has another cause too.)
    let p = cfg.prefix;
    let pred = Tensor::cat(&[batch.clean.narrow(1, 0, p)?, pred.narrow(1, p, cfg.frames)?], 1)?;
    let diff = generated(cfg, &(&pred - &batch.clean)?)?.sqr()?.mean_all()?;
    let vel = |x: &Tensor| -> candle_core::Result<Tensor> {
        let l = x.dim(1)?;
        x.narrow(1, 1, l - 1)? - x.narrow(1, 0, l - 1)?
    };
    let velocity_error = (vel(&pred)? - vel(&batch.clean)?)?;
    let velocity = generated(cfg, &velocity_error.pad_with_zeros(1, 1, 0)?)?.sqr()?.mean_all()?;
    let acceleration = generated(cfg, &vel(&velocity_error)?.pad_with_zeros(1, 2, 0)?)?.sqr()?.mean_all()?;
    // Feet that the ground truth has in contact must not move: their velocity features (m/frame, in
    // the heading frame) are pulled to zero there. Cheaper than decoding positions, and the same quantity.
    let den = stats.denormalize(&pred)?;
    let feet: Vec<Tensor> = [LEFT_ANKLE, LEFT_FOOT, RIGHT_ANKLE, RIGHT_FOOT]
        .iter()
        .map(|&j| den.narrow(2, JOINT_VEL.start + 3 * j, 3)?.sqr()?.sum_keepdim(D::Minus1))
        .collect::<candle_core::Result<_>>()?;
    let foot_vel = generated(cfg, &Tensor::cat(&feet, 2)?)?; // [b, frames, 4]
    let contact = generated(cfg, &batch.contacts)?;
    let foot = ((foot_vel * &contact)?.sum_all()? / (contact.sum_all()?.to_scalar::<f32>()? as f64 + 1.0))?;
    let foot = (foot * 1e4)?; // (cm/frame)^2, comparable to the feature losses
    let mut total = (((&diff + (&velocity * tc.velocity_weight as f64)?)?
        + (&acceleration * tc.acceleration_weight as f64)?)?
        + (&foot * tc.foot_weight as f64)?)?;
    let (mut leg_value, mut leg_contact_value) = (0.0, 0.0);
    if tc.leg_weight > 0.0 || tc.leg_contact_weight > 0.0 {
        let (local, window) = leg_positions(&den, &stats.skeleton)?;
        // The ground truth's positions of the same joints, and their deviations, `[.., 8, 3]`.
        let (b, l, _) = den.dims3()?;
        let pick = |x: &Tensor| -> candle_core::Result<Tensor> {
            let cols: Vec<Tensor> = LEG_JOINTS
                .iter()
                .map(|j| x.narrow(2, LOCAL_POS.start + 3 * (j - 1), 3))
                .collect::<candle_core::Result<_>>()?;
            Tensor::stack(&cols, 2)
        };
        let truth = pick(&stats.denormalize(&batch.clean)?)?;
        let std = pick(&stats.std.broadcast_as((b, l, FEATURE_DIM))?)?;
        let leg = generated(cfg, &((local - truth)? / std)?)?.sqr()?.mean_all()?;
        // LEG_JOINTS[4..8] are left ankle, right ankle, left ball, right ball; contacts are stored
        // left ankle, left ball, right ankle, right ball.
        let feet = window.narrow(2, 4, 4)?;
        let step = (feet.narrow(1, 1, l - 1)? - feet.narrow(1, 0, l - 1)?)?.sqr()?.sum(3)?.pad_with_zeros(1, 1, 0)?;
        let c = &batch.contacts;
        let contact =
            Tensor::cat(&[c.narrow(2, 0, 1)?, c.narrow(2, 2, 1)?, c.narrow(2, 1, 1)?, c.narrow(2, 3, 1)?], 2)?;
        let (step, contact) = (generated(cfg, &step)?, generated(cfg, &contact)?);
        let leg_contact =
            (((step * &contact)?.sum_all()? / (contact.sum_all()?.to_scalar::<f32>()? as f64 + 1.0))? * 1e4)?;
        leg_value = leg.to_scalar::<f32>()? as f64;
        leg_contact_value = leg_contact.to_scalar::<f32>()? as f64;
        total = ((total + (leg * tc.leg_weight as f64)?)? + (leg_contact * tc.leg_contact_weight as f64)?)?;
    }
    let mut control_value = 0.0;
    if with_hints {
        let decoded = decode_window(&den)?;
        let control = control_error(&decoded, &batch.targets, &batch.target_mask)?;
        control_value = control.to_scalar::<f32>()? as f64;
        total = (total + (control * tc.control_weight as f64)?)?;
    }
    Ok(Losses {
        diffusion: diff.to_scalar::<f32>()? as f64,
        velocity: velocity.to_scalar::<f32>()? as f64,
        acceleration: acceleration.to_scalar::<f32>()? as f64,
        foot: foot.to_scalar::<f32>()? as f64,
        leg: leg_value,
        leg_contact: leg_contact_value,
        control: control_value,
        total,
    })
}

/// Paths of a training run.
pub struct RunPaths {
    /// The run directory: one directory per stage (checkpoints, loss log and plot) and the stage-1 weights.
    pub dir: PathBuf,
}

impl RunPaths {
    /// Where a stage's checkpoints, `loss.csv` and `loss.png` go (`dir/main` or `dir/control`).
    pub fn stage_dir(&self, stage: Stage) -> PathBuf {
        self.dir.join(match stage {
            Stage::Main => "main",
            Stage::Control => "control",
        })
    }

    /// The main branch's weights after stage 1 (the input of stage 2).
    pub fn main_weights(&self) -> PathBuf {
        self.dir.join("scomogen_main.safetensors")
    }
}

/// Trains one stage. Stage `main` writes `run/scomogen_main.safetensors` (with `hint_entry: main`,
/// the complete model to `model_out`); stage `control` reads it
/// and writes the complete model to `model_out` (with its config and normalization statistics).
pub fn train(
    corpus: &Path,
    run: &RunPaths,
    model_out: &Path,
    cfg: &ScoMoGenConfig,
    tc: &TrainConfig,
    resume: bool,
) -> Result<TrainReport, TrainError> {
    cfg.validate().map_err(TrainError::Invalid)?;
    let data = CorpusData::load(corpus)?;
    if data.manifest.spec.len() != cfg.window() || data.manifest.spec.prefix != cfg.prefix {
        return Err(TrainError::Invalid(format!(
            "corpus windows are {}+{} frames, the model wants {}+{}",
            data.manifest.spec.prefix, data.manifest.spec.frames, cfg.prefix, cfg.frames
        )));
    }
    let (train_windows, val_windows) = split_windows(&data, tc.holdout_every);
    if train_windows.is_empty() {
        return Err(TrainError::Invalid("the corpus has no training windows".into()));
    }
    let device = Device::Cpu;
    let maker = BatchMaker::new(cfg, &data, tc.min_noise_step, tc.prefix_noise);
    let pairs = if tc.own_prefix > 0.0 { segment_pairs(&train_windows, cfg.frames) } else { Vec::new() };
    // Windows per batch that continue the network's own prefix.
    let own_count =
        if pairs.is_empty() { 0 } else { (tc.own_prefix.clamp(0.0, 1.0) * tc.batch as f32).round() as usize };
    if tc.own_prefix > 0.0 && pairs.is_empty() {
        return Err(TrainError::Invalid(format!(
            "--own-prefix needs windows {} frames apart in the same clip (a corpus cut with a stride that divides {})",
            cfg.frames, cfg.frames
        )));
    }
    let stats = StatTensors::new(&data.stats, &device)?;

    // Variables: stage 1 trains `main.*`; stage 2 holds the stage-1 weights as constants and trains `control.*`.
    let mut varmap = VarMap::new();
    let trained_vb = VarBuilder::from_varmap(&varmap, DTYPE, &device);
    let (model, frozen) = match tc.stage {
        Stage::Main => (Denoiser::new(cfg, trained_vb, None)?, None),
        Stage::Control if cfg.hint_entry == HintEntry::Main => {
            return Err(TrainError::Invalid(
                "this config takes its hints in the main branch (hint_entry: main): stage main trains the whole model"
                    .into(),
            ));
        }
        Stage::Control => {
            let main_file = ModelFile::<ScoMoGenConfig>::load(&run.main_weights(), MODEL_NAME, &device)?;
            if main_file.config != *cfg {
                return Err(main_file.config_mismatch("the stage-1 model was trained with another config").into());
            }
            let frozen_vb = main_file.var_builder(DTYPE, &device);
            let model = Denoiser::new(cfg, frozen_vb, Some(trained_vb))?;
            if !resume {
                // ControlNet: the trainable copy starts as the main branch.
                let vars = varmap.data().lock().expect("varmap lock").clone();
                for name in main_file.tensor_names() {
                    if let Some(copy) = control_copy_name(name) {
                        let var = vars.get(&copy).ok_or_else(|| TrainError::Invalid(format!("no variable {copy}")))?;
                        var.set(&main_file.tensor(name, var.dims())?.to_dtype(var.dtype())?)?;
                    }
                }
            }
            (model, Some(main_file))
        }
    };
    if let (Some(init), false) = (&tc.init, resume) {
        let file = ModelFile::<ScoMoGenConfig>::load(init, MODEL_NAME, &device)?;
        if file.config != *cfg {
            return Err(file.config_mismatch("the --init model has another config").into());
        }
        file.load_part_into(&varmap)?;
    }
    let parameters = varmap.all_vars().iter().map(|v| v.elem_count()).sum::<usize>()
        + frozen.as_ref().map_or(0, |f| f.tensor_map().values().map(|t| t.elem_count()).sum());
    let mut optimizer = AdamW::new(
        &varmap,
        AdamWParams { lr: tc.lr, weight_decay: 0.0, max_grad_norm: Some(1.0), ..Default::default() },
    )?;
    let stage_dir = run.stage_dir(tc.stage);
    let config_json = serde_json::json!({ "model": cfg, "train": tc });
    let meta = resume_or_start(&stage_dir, resume, &config_json, &["train"], &mut varmap, Some(&mut optimizer))?;
    let first_step = match meta {
        Some(m) => m.step,
        None => 0,
    };
    let columns =
        ["loss", "diffusion", "velocity", "acceleration", "foot", "leg", "leg_contact", "control", "validation"];
    let log_path = stage_dir.join("loss.csv");
    std::fs::create_dir_all(&stage_dir).map_err(|source| LearnError::Io { path: stage_dir.clone(), source })?;
    let mut log =
        if resume { LossLog::resume(&log_path, &columns, first_step)? } else { LossLog::create(&log_path, &columns)? };
    let mut rng = NoiseRng::with_stream(tc.seed, first_step);
    // A fixed validation batch: same windows, noise levels and noise at every evaluation.
    let val_batch = if val_windows.is_empty() {
        None
    } else {
        let mut vr = NoiseRng::new(tc.seed ^ 0x5eed);
        let pick: Vec<Window> =
            (0..tc.batch.min(val_windows.len())).map(|_| val_windows[vr.below(val_windows.len())]).collect();
        Some(maker.make(&pick, &mut vr, false, false)?)
    };
    let started = Instant::now();
    let mut progress = Progress::new(
        match tc.stage {
            Stage::Main => "scomogen main",
            Stage::Control => "scomogen control",
        },
        first_step,
        tc.steps,
    );
    let mut step = first_step;
    let mut last_loss = f64::NAN;
    let mut last_val = f64::NAN;
    let save = |step: u64, optimizer: &AdamW| -> Result<(), TrainError> {
        save_checkpoint(
            &stage_dir,
            &varmap,
            &CheckpointMeta { step, config: config_json.clone(), extra: serde_json::Value::Null },
            Some(optimizer),
        )?;
        Ok(())
    };
    while step < tc.steps {
        if tc.minutes.is_some_and(|m| started.elapsed().as_secs_f64() > m * 60.0) {
            break;
        }
        // Warm-up, then cosine decay to a tenth.
        let progress_frac = step as f64 / tc.steps.max(1) as f64;
        let lr = if step < tc.warmup {
            tc.lr * (step + 1) as f64 / tc.warmup as f64
        } else {
            tc.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * progress_frac).cos()))
        };
        optimizer.set_learning_rate(lr);
        let mut picks: Vec<Window> = Vec::with_capacity(tc.batch);
        let mut before: Vec<Window> = Vec::with_capacity(own_count);
        for _ in 0..own_count {
            let (w, b) = pairs[rng.below(pairs.len())];
            picks.push(w);
            before.push(b);
        }
        picks.extend((own_count..tc.batch).map(|_| train_windows[rng.below(train_windows.len())]));
        let own = if own_count > 0 { own_prefixes(&model, cfg, &maker, &before, &mut rng)? } else { Vec::new() };
        let batch = maker.make_with(&picks, &own, &mut rng, model.takes_hints(), true)?;
        let losses = batch_losses(&model, cfg, tc, &stats, &batch, Mode::Train)?;
        let loss = losses.total.to_scalar::<f32>()? as f64;
        if !loss.is_finite() {
            return Err(TrainError::Diverged { step, loss });
        }
        optimizer.backward_step(&losses.total)?;
        step += 1;
        last_loss = loss;
        if step % tc.log_every == 0 || step == tc.steps {
            if let Some(vb) = &val_batch {
                last_val = batch_losses(&model, cfg, tc, &stats, vb, Mode::Infer)?.total.to_scalar::<f32>()? as f64;
            }
            log.append(
                step,
                &[
                    loss,
                    losses.diffusion,
                    losses.velocity,
                    losses.acceleration,
                    losses.foot,
                    losses.leg,
                    losses.leg_contact,
                    losses.control,
                    last_val,
                ],
            )?;
        }
        progress.tick(step, &[("loss", loss), ("val", last_val)]);
        if step % tc.checkpoint_every == 0 {
            save(step, &optimizer)?;
        }
    }
    save(step, &optimizer)?;
    progress.finish();
    log.plot_png(&stage_dir.join("loss.png"))?;
    let seconds = started.elapsed().as_secs_f64();
    // The stage's product.
    let weights = match tc.stage {
        Stage::Main => {
            // With the hints in the main branch this stage makes the whole model.
            let out = match cfg.hint_entry {
                HintEntry::Main => model_out.to_path_buf(),
                HintEntry::ControlBranch => run.main_weights(),
            };
            save_model_file(&out, MODEL_NAME, &varmap, cfg, Some(&serde_json::to_value(&data.stats).unwrap()))?;
            out
        }
        Stage::Control => {
            let frozen = frozen.expect("stage 2 has the frozen main branch");
            let all = VarMap::new();
            {
                let mut out = all.data().lock().expect("varmap lock");
                for (name, t) in frozen.tensor_map() {
                    out.insert(name.clone(), Var::from_tensor(t)?);
                }
                for (name, var) in varmap.data().lock().expect("varmap lock").iter() {
                    out.insert(name.clone(), var.clone());
                }
            }
            save_model_file(model_out, MODEL_NAME, &all, cfg, Some(&serde_json::to_value(&data.stats).unwrap()))?;
            model_out.to_path_buf()
        }
    };
    Ok(TrainReport {
        stage: tc.stage,
        first_step,
        last_step: step,
        seconds,
        steps_per_second: (step - first_step) as f64 / seconds.max(1e-9),
        final_loss: last_loss,
        final_validation: last_val,
        parameters,
        weights,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{FOOT_CONTACT, RootState};

    fn window(clip: u32, start: u32) -> Window {
        Window { clip, start, interval: 10, root: RootState { position: [0.0, 0.0], heading: 0.0 } }
    }

    #[test]
    fn consecutive_segments_pair_within_a_clip_only() {
        let windows = [window(0, 0), window(0, 10), window(0, 40), window(0, 50), window(1, 40), window(2, 0)];
        let pairs = segment_pairs(&windows, 40);
        let starts: Vec<(u32, u32, u32)> = pairs.iter().map(|(w, b)| (w.clip, w.start, b.start)).collect();
        assert_eq!(starts, vec![(0, 40, 0), (0, 50, 10)]);
    }

    #[test]
    fn an_own_prefix_window_starts_at_the_own_seam_and_fades_to_the_real_motion() {
        let (p, l) = (4, 60);
        let real: Vec<f32> = (0..l * FEATURE_DIM).map(|i| (i / FEATURE_DIM) as f32 * 0.1).collect();
        let own = vec![5.0f32; p * FEATURE_DIM];
        let w = own_prefix_window(&real, &own, p);
        assert_eq!(&w[..p * FEATURE_DIM], &own[..]);
        let k = 3; // a motion feature
        assert!(!FOOT_CONTACT.contains(&k));
        let at = |f: usize| w[f * FEATURE_DIM + k];
        let offset = 5.0 - real[(p - 1) * FEATURE_DIM + k];
        // The first generated frame keeps most of the offset, and it fades monotonically.
        assert!((at(p) - real[p * FEATURE_DIM + k] - offset * (-1.0 / OWN_PREFIX_FADE).exp()).abs() < 1e-5);
        let gap = |f: usize| at(f) - real[f * FEATURE_DIM + k];
        assert!((p..l - 1).all(|f| gap(f + 1) < gap(f)));
        assert!(gap(l - 1) < 0.01 * offset);
        // Contacts are labels: the real ones stay.
        let c = FOOT_CONTACT.start;
        assert_eq!(w[p * FEATURE_DIM + c], real[p * FEATURE_DIM + c]);
    }
}
