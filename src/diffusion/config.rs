//! The model's configuration, saved beside its weights as JSON.

use serde::{Deserialize, Serialize};

use crate::diffusion::layout::CONTROL_DIM;
use crate::motion::{ActionLabel, FEATURE_DIM};

/// Hint groups with one mask bit each: pelvis, left hand, right hand.
pub const HINT_GROUPS: usize = 3;

/// How the noisy frames enter the denoiser (the trainer and the sampler both build the input with
/// [`crate::diffusion::model::denoiser_frames`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoisyInput {
    /// As they are (the weights shipped before 2026-12-20). At high noise a generated token is a
    /// projection of pure noise, and measured, the first generated frame ignored the prefix: the
    /// left foot's lead over the right went from 0.83 m to -0.13 m between the last prefix frame
    /// and the first generated one (docs/MODELS.md, "Why it did not step").
    #[default]
    Unscaled,
    /// `s x_t + (1 - s) p` with `s = sqrt(alpha_bar)` and `p` the last prefix frame: where the
    /// frames hold no signal yet they hold the pose and velocities the prefix ended with, so each
    /// generated token starts from where the body is and how it moves, and continuing the prefix is
    /// a local step rather than one the attention must find through the noise.
    TowardPrefix,
}

/// Where the hints (pelvis waypoints, wrist anchors) enter the denoiser.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HintEntry {
    /// The paper's ControlNet: a trainable copy of the main branch, fed the hints, trained in a
    /// second stage with the main branch frozen, its blocks' outputs added through zero-initialised
    /// layers. Measured on our budget (1,500 steps), it learned nothing: scaling every pelvis hint of
    /// a held-out window by 0 or 2 moved the generated pelvis by 1 cm (docs/MODELS.md, "The control
    /// branch that did not steer").
    #[default]
    ControlBranch,
    /// A hint encoder in the main branch, added to each token's embedding and trained with the rest
    /// of the denoiser in one stage, hint groups dropped at random so it also runs without them.
    Main,
}

/// The position embedding's initial deviation of the shipped weights (and of files without the field).
pub const LEGACY_POSITION_INIT_STD: f32 = 0.02;

fn legacy_position_init_std() -> f32 {
    LEGACY_POSITION_INIT_STD
}

/// Size and schedule of a SCoMoGen model. See docs/MODELS.md for the cost model behind the defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScoMoGenConfig {
    /// Values per motion frame ([`FEATURE_DIM`]); [`ScoMoGenConfig::validate`] requires this build's.
    pub feature_dim: usize,
    /// Control values per window frame ([`CONTROL_DIM`]: pelvis and both wrists); must match this build's.
    pub control_dim: usize,
    /// Frames of the previous segment held fixed at the start of each window.
    pub prefix: usize,
    /// Frames generated per segment.
    pub frames: usize,
    /// Consecutive frames folded into one transformer token (cuts the token count, and so the cost, 5x).
    pub frames_per_token: usize,
    /// Width of the transformer's tokens (both branches); a multiple of `heads`.
    pub d_model: usize,
    /// Attention heads per block.
    pub heads: usize,
    /// Hidden width of each block's feed-forward layer.
    pub ff: usize,
    /// Transformer blocks in the main branch (the control branch has as many).
    pub layers: usize,
    /// Action labels the label embedding knows ([`ActionLabel::COUNT`]).
    pub labels: usize,
    /// Diffusion steps of the training schedule (cosine).
    pub diffusion_steps: usize,
    /// Denoising steps the sampler takes (strided DDIM over the training schedule).
    pub sample_steps: usize,
    /// Scale of hint positions before the hint encoder (m).
    pub hint_position_scale: f32,
    /// How the noisy frames are scaled before the denoiser (files without the field predate it:
    /// [`NoisyInput::Unscaled`]).
    #[serde(default)]
    pub noisy_input: NoisyInput,
    /// Standard deviation of the position embedding at initialization (training only; files
    /// without the field were trained with [`LEGACY_POSITION_INIT_STD`]). The gait recipe uses 1.0,
    /// the label embedding's scale, so a token knows where it is before its frames carry signal.
    #[serde(default = "legacy_position_init_std")]
    pub position_init_std: f32,
    /// Where the hints enter (files without the field: [`HintEntry::ControlBranch`]).
    #[serde(default)]
    pub hint_entry: HintEntry,
}

impl Default for ScoMoGenConfig {
    fn default() -> Self {
        Self {
            feature_dim: FEATURE_DIM,
            control_dim: CONTROL_DIM,
            prefix: 20,
            frames: 160,
            frames_per_token: 5,
            d_model: 160,
            heads: 4,
            ff: 640,
            layers: 4,
            labels: ActionLabel::COUNT,
            diffusion_steps: 100,
            sample_steps: 8,
            hint_position_scale: 2.0,
            noisy_input: NoisyInput::Unscaled,
            position_init_std: LEGACY_POSITION_INIT_STD,
            hint_entry: HintEntry::ControlBranch,
        }
    }
}

impl ScoMoGenConfig {
    /// Frames per window (prefix + generated).
    pub fn window(&self) -> usize {
        self.prefix + self.frames
    }

    /// Transformer tokens per window (`window() / frames_per_token`).
    pub fn tokens(&self) -> usize {
        self.window() / self.frames_per_token
    }

    /// Values per frame entering the main branch: features plus the "known frame" flag.
    pub fn frame_input(&self) -> usize {
        self.feature_dim + 1
    }

    /// Values per frame entering the hint encoder: controls plus one mask per group (and with
    /// [`HintEntry::Main`] the dense pelvis path, [`crate::diffusion::layout::pelvis_path`]).
    pub fn hint_input(&self) -> usize {
        let path = match self.hint_entry {
            HintEntry::Main => crate::diffusion::layout::PELVIS_PATH_DIM,
            HintEntry::ControlBranch => 0,
        };
        self.control_dim + HINT_GROUPS + path
    }

    /// Checks the invariants the model relies on.
    pub fn validate(&self) -> Result<(), String> {
        if !self.window().is_multiple_of(self.frames_per_token) || !self.prefix.is_multiple_of(self.frames_per_token) {
            return Err(format!(
                "prefix {} and window {} must be multiples of frames_per_token {}",
                self.prefix,
                self.window(),
                self.frames_per_token
            ));
        }
        if !self.d_model.is_multiple_of(self.heads) {
            return Err(format!("d_model {} is not divisible by heads {}", self.d_model, self.heads));
        }
        if self.feature_dim != FEATURE_DIM || self.control_dim != CONTROL_DIM {
            return Err(format!(
                "feature/control sizes {}/{} differ from this build's {FEATURE_DIM}/{CONTROL_DIM}",
                self.feature_dim, self.control_dim
            ));
        }
        if self.sample_steps == 0 || self.sample_steps > self.diffusion_steps {
            return Err(format!("sample_steps {} must be in 1..={}", self.sample_steps, self.diffusion_steps));
        }
        Ok(())
    }

    /// Multiply-adds x 2 of one denoiser call at batch 1 (the cost model in docs/MODELS.md), with the
    /// hint path when `with_hints` (the control branch, or the main branch's hint encoder).
    pub fn flops_per_call(&self, with_hints: bool) -> f64 {
        let t = self.tokens() as f64;
        let d = self.d_model as f64;
        let k = self.frames_per_token as f64;
        let layer = t * (4.0 * d * d + 2.0 * d * self.ff as f64) + 2.0 * t * t * d;
        let main =
            t * k * self.frame_input() as f64 * d + self.layers as f64 * layer + t * d * k * self.feature_dim as f64;
        let control = match (with_hints, self.hint_entry) {
            (false, _) => 0.0,
            (true, HintEntry::Main) => t * k * self.hint_input() as f64 * d + t * d * d,
            (true, HintEntry::ControlBranch) => {
                t * k * (self.frame_input() + self.hint_input()) as f64 * d
                    + t * d * d
                    + self.layers as f64 * (layer + t * d * d)
            }
        };
        2.0 * (main + control)
    }
}
