//! The SCoMoGen denoiser: a transformer over motion tokens (several frames each) predicting the clean
//! motion from a noised one, conditioned on the diffusion step and per-token action labels, with the
//! prefix frames given clean (in-painting). The control branch is ControlNet-style: a trainable copy of
//! the main branch's embedding and blocks, fed the hints too, whose per-block outputs enter the frozen
//! main branch through zero-initialised linear layers.
//!
//! Variables: `main.*` (stage 1) and `control.*` (stage 2), one safetensors file holds both. With
//! [`HintEntry::Main`] there is no control branch: a hint encoder (`main.hint1`, `main.hint2`) adds
//! the hints to the main branch's token embedding, and one stage trains it all.

use candle_core::{D, DType, Device, Module, Result, Tensor};
use candle_nn::{Embedding, Init, Linear, VarBuilder};

use crate::diffusion::config::{HintEntry, NoisyInput, ScoMoGenConfig};

/// Training builds graphs that can be differentiated; inference uses candle's fused kernels, which
/// have no backward pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Differentiable ops (slow layer norm, generic softmax), for training.
    Train,
    /// Candle's fused layer norm and last-dimension softmax, for sampling; no backward pass.
    Infer,
}

struct Norm {
    weight: Tensor,
    bias: Tensor,
}

impl Norm {
    fn new(d: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints(d, "weight", Init::Const(1.0))?,
            bias: vb.get_with_hints(d, "bias", Init::Const(0.0))?,
        })
    }

    fn forward(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        match mode {
            Mode::Train => candle_nn::ops::layer_norm_slow(x, &self.weight, &self.bias, 1e-5),
            Mode::Infer => candle_nn::ops::layer_norm(&x.contiguous()?, &self.weight, &self.bias, 1e-5),
        }
    }
}

fn linear(i: usize, o: usize, vb: VarBuilder) -> Result<Linear> {
    candle_nn::linear(i, o, vb)
}

fn zero_linear(i: usize, o: usize, vb: VarBuilder) -> Result<Linear> {
    let w = vb.get_with_hints((o, i), "weight", Init::Const(0.0))?;
    let b = vb.get_with_hints(o, "bias", Init::Const(0.0))?;
    Ok(Linear::new(w, Some(b)))
}

struct Attention {
    qkv: Linear,
    out: Linear,
    heads: usize,
}

impl Attention {
    fn forward(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        let (b, t, d) = x.dims3()?;
        let dh = d / self.heads;
        let qkv = x.apply(&self.qkv)?.reshape((b, t, 3, self.heads, dh))?.permute((2, 0, 3, 1, 4))?;
        let q = qkv.get(0)?.contiguous()?;
        let k = qkv.get(1)?.contiguous()?;
        let v = qkv.get(2)?.contiguous()?;
        let scores = (q.matmul(&k.t()?)? * (1.0 / (dh as f64).sqrt()))?;
        let weights = match mode {
            Mode::Train => candle_nn::ops::softmax(&scores, D::Minus1)?,
            Mode::Infer => candle_nn::ops::softmax_last_dim(&scores)?,
        };
        weights.matmul(&v)?.transpose(1, 2)?.reshape((b, t, d))?.apply(&self.out)
    }
}

struct Block {
    norm1: Norm,
    attn: Attention,
    norm2: Norm,
    ff1: Linear,
    ff2: Linear,
}

impl Block {
    fn new(cfg: &ScoMoGenConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.d_model;
        Ok(Self {
            norm1: Norm::new(d, vb.pp("norm1"))?,
            attn: Attention {
                qkv: linear(d, 3 * d, vb.pp("qkv"))?,
                out: linear(d, d, vb.pp("attn_out"))?,
                heads: cfg.heads,
            },
            norm2: Norm::new(d, vb.pp("norm2"))?,
            ff1: linear(d, cfg.ff, vb.pp("ff1"))?,
            ff2: linear(cfg.ff, d, vb.pp("ff2"))?,
        })
    }

    fn forward(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        let x = (x + self.attn.forward(&self.norm1.forward(x, mode)?, mode)?)?;
        let h = self.norm2.forward(&x, mode)?.apply(&self.ff1)?.gelu()?.apply(&self.ff2)?;
        x + h
    }
}

/// Token embedding: frames -> tokens, plus position, diffusion step and label embeddings.
struct Embedder {
    input: Linear,
    position: Tensor,
    time1: Linear,
    time2: Linear,
    label: Embedding,
}

impl Embedder {
    fn new(cfg: &ScoMoGenConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.d_model;
        let stdev = cfg.position_init_std as f64;
        let position = vb.get_with_hints((cfg.tokens(), d), "position", Init::Randn { mean: 0.0, stdev })?;
        Ok(Self {
            input: linear(cfg.frames_per_token * cfg.frame_input(), d, vb.pp("input"))?,
            position,
            time1: linear(d, d, vb.pp("time1"))?,
            time2: linear(d, d, vb.pp("time2"))?,
            label: candle_nn::embedding(cfg.labels, d, vb.pp("label"))?,
        })
    }

    fn forward(&self, tokens: &Tensor, time: &Tensor, labels: &Tensor) -> Result<Tensor> {
        let t = time.apply(&self.time1)?.silu()?.apply(&self.time2)?.unsqueeze(1)?;
        tokens.apply(&self.input)?.broadcast_add(&self.position)?.broadcast_add(&t)? + self.label.forward(labels)?
    }
}

/// The denoiser's frame input `[b, window, frame_input]` from `x_t` `[b, window, feature_dim]`
/// (normalized, the prefix frames clean, the others noised to `alpha_bar[row]`) and the known flag
/// `[b, window, 1]`: the prefix as given, the noisy frames as `cfg.noisy_input` says.
pub fn denoiser_frames(cfg: &ScoMoGenConfig, x_t: &Tensor, known: &Tensor, alpha_bar: &[f32]) -> Result<Tensor> {
    let frames = match (cfg.noisy_input, cfg.prefix) {
        (NoisyInput::Unscaled, _) | (_, 0) => x_t.clone(),
        (NoisyInput::TowardPrefix, p) => {
            let b = x_t.dim(0)?;
            let s: Vec<f32> = alpha_bar.iter().map(|ab| ab.max(0.0).sqrt()).collect();
            let s = Tensor::from_vec(s, (b, 1, 1), x_t.device())?;
            let last = x_t.narrow(1, p - 1, 1)?;
            let noisy = x_t.narrow(1, p, cfg.frames)?;
            let blended = noisy.broadcast_mul(&s)?.broadcast_add(&last.broadcast_mul(&(1.0 - &s)?)?)?;
            Tensor::cat(&[&x_t.narrow(1, 0, p)?, &blended], 1)?
        }
    };
    Tensor::cat(&[&frames, known], 2)
}

/// Sinusoidal embedding of the diffusion step, `[batch, d]`.
pub fn timestep_embedding(steps: &[f32], d: usize, device: &Device) -> Result<Tensor> {
    let half = d / 2;
    let mut out = Vec::with_capacity(steps.len() * d);
    for &s in steps {
        for i in 0..half {
            let f = (-(10000f32.ln()) * i as f32 / half as f32).exp();
            out.push((s * f).sin());
        }
        for i in 0..half {
            let f = (-(10000f32.ln()) * i as f32 / half as f32).exp();
            out.push((s * f).cos());
        }
        out.extend(std::iter::repeat_n(0.0, d - 2 * half));
    }
    Tensor::from_vec(out, (steps.len(), d), device)
}

/// Hints per frame, folded into tokens, to a token embedding: two layers.
struct HintEncoder {
    hint1: Linear,
    hint2: Linear,
}

impl HintEncoder {
    fn new(cfg: &ScoMoGenConfig, vb: &VarBuilder) -> Result<Self> {
        let d = cfg.d_model;
        Ok(Self {
            hint1: linear(cfg.frames_per_token * cfg.hint_input(), d, vb.pp("hint1"))?,
            hint2: linear(d, d, vb.pp("hint2"))?,
        })
    }

    /// `hints` `[b, window, hint_input]` -> `[b, tokens, d_model]`.
    fn forward(&self, cfg: &ScoMoGenConfig, hints: &Tensor) -> Result<Tensor> {
        let b = hints.dim(0)?;
        let tokens = hints.reshape((b, cfg.tokens(), cfg.frames_per_token * cfg.hint_input()))?;
        tokens.apply(&self.hint1)?.silu()?.apply(&self.hint2)
    }
}

struct ControlBranch {
    embed: Embedder,
    hint: HintEncoder,
    blocks: Vec<Block>,
    zero: Vec<Linear>,
}

/// One denoiser call's inputs.
pub struct DenoiserInput<'a> {
    /// `[batch, window, frame_input]`: normalized noisy features (clean in the prefix) + known flag.
    pub frames: &'a Tensor,
    /// `[batch, d_model]`, from [`timestep_embedding`].
    pub time: &'a Tensor,
    /// `[batch, tokens]` u32 action label per token.
    pub labels: &'a Tensor,
    /// `[batch, window, hint_input]`, when the hint path runs (none: the control branch is skipped,
    /// the main branch's hint encoder sees no hints).
    pub hints: Option<&'a Tensor>,
}

/// The denoiser (main branch, optional control branch).
pub struct Denoiser {
    /// The size and layout the denoiser was built with.
    pub config: ScoMoGenConfig,
    embed: Embedder,
    blocks: Vec<Block>,
    final_norm: Norm,
    output: Linear,
    /// The main branch's hint encoder ([`HintEntry::Main`]).
    hint: Option<HintEncoder>,
    control: Option<ControlBranch>,
}

impl Denoiser {
    /// Builds the main branch from `main` (variables under `main.`) and, when given, the control
    /// branch from `control` (variables under `control.`). The two builders may differ: stage 2 trains
    /// the control variables while the main ones are frozen constants.
    pub fn new(config: &ScoMoGenConfig, main: VarBuilder, control: Option<VarBuilder>) -> Result<Self> {
        config.validate().map_err(candle_core::Error::msg)?;
        let main = main.pp("main");
        let blocks =
            (0..config.layers).map(|i| Block::new(config, main.pp(format!("blocks.{i}")))).collect::<Result<_>>()?;
        let control = match (control, config.hint_entry) {
            (None, _) | (_, HintEntry::Main) => None,
            (Some(vb), HintEntry::ControlBranch) => {
                let vb = vb.pp("control");
                let d = config.d_model;
                Some(ControlBranch {
                    embed: Embedder::new(config, vb.pp("embed"))?,
                    hint: HintEncoder::new(config, &vb)?,
                    blocks: (0..config.layers)
                        .map(|i| Block::new(config, vb.pp(format!("blocks.{i}"))))
                        .collect::<Result<_>>()?,
                    zero: (0..config.layers)
                        .map(|i| zero_linear(d, d, vb.pp(format!("zero.{i}"))))
                        .collect::<Result<_>>()?,
                })
            }
        };
        Ok(Self {
            config: config.clone(),
            embed: Embedder::new(config, main.pp("embed"))?,
            blocks,
            final_norm: Norm::new(config.d_model, main.pp("final_norm"))?,
            output: linear(config.d_model, config.frames_per_token * config.feature_dim, main.pp("output"))?,
            hint: match config.hint_entry {
                HintEntry::Main => Some(HintEncoder::new(config, &main)?),
                HintEntry::ControlBranch => None,
            },
            control,
        })
    }

    /// Whether the denoiser takes hints: it has the control branch or the main branch's hint
    /// encoder (hints in [`DenoiserInput::hints`] are ignored otherwise).
    pub fn takes_hints(&self) -> bool {
        self.control.is_some() || self.hint.is_some()
    }

    /// Predicts the clean normalized features `[batch, window, feature_dim]`.
    pub fn forward(&self, input: &DenoiserInput, mode: Mode) -> Result<Tensor> {
        let cfg = &self.config;
        let (b, l, _) = input.frames.dims3()?;
        let tokens = input.frames.reshape((b, cfg.tokens(), cfg.frames_per_token * cfg.frame_input()))?;
        let mut h = self.embed.forward(&tokens, input.time, input.labels)?;
        if let Some(encoder) = &self.hint {
            // No hints is all groups masked, as the training's dropped rows are.
            let none;
            let hints = match input.hints {
                Some(h) => h,
                None => {
                    none = Tensor::zeros((b, l, cfg.hint_input()), input.frames.dtype(), input.frames.device())?;
                    &none
                }
            };
            h = (h + encoder.forward(cfg, hints)?)?;
        }
        let mut c = match (&self.control, input.hints) {
            (Some(ctrl), Some(hints)) => {
                let hint = ctrl.hint.forward(cfg, hints)?;
                Some((ctrl, (ctrl.embed.forward(&tokens, input.time, input.labels)? + hint)?))
            }
            _ => None,
        };
        for (i, block) in self.blocks.iter().enumerate() {
            h = block.forward(&h, mode)?;
            if let Some((ctrl, x)) = c.as_mut() {
                *x = ctrl.blocks[i].forward(x, mode)?;
                h = (h + x.apply(&ctrl.zero[i])?)?;
            }
        }
        self.final_norm.forward(&h, mode)?.apply(&self.output)?.reshape((b, l, cfg.feature_dim))
    }
}

/// Names of the main-branch variables the control branch copies at initialisation, mapped to their
/// control-branch names.
pub fn control_copy_name(main_name: &str) -> Option<String> {
    let rest = main_name.strip_prefix("main.")?;
    (rest.starts_with("embed.") || rest.starts_with("blocks.")).then(|| format!("control.{rest}"))
}

/// Parameter count of a set of tensors.
pub fn parameter_count<'a>(tensors: impl IntoIterator<Item = &'a Tensor>) -> usize {
    tensors.into_iter().map(|t| t.elem_count()).sum()
}

/// The dtype every model uses.
pub const DTYPE: DType = DType::F32;

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarMap;

    fn tiny() -> ScoMoGenConfig {
        ScoMoGenConfig { prefix: 5, frames: 15, d_model: 32, heads: 2, ff: 64, layers: 2, ..Default::default() }
    }

    fn inputs(cfg: &ScoMoGenConfig, dev: &Device) -> (Tensor, Tensor, Tensor, Tensor) {
        let frames = Tensor::randn(0f32, 1.0, (2, cfg.window(), cfg.frame_input()), dev).unwrap();
        let time = timestep_embedding(&[3.0, 40.0], cfg.d_model, dev).unwrap();
        let labels = Tensor::zeros((2, cfg.tokens()), DType::U32, dev).unwrap();
        let hints = Tensor::randn(0f32, 1.0, (2, cfg.window(), cfg.hint_input()), dev).unwrap();
        (frames, time, labels, hints)
    }

    #[test]
    fn zero_initialised_control_leaves_the_main_branch_unchanged_and_modes_agree() {
        let dev = Device::Cpu;
        let cfg = tiny();
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DTYPE, &dev);
        let with = Denoiser::new(&cfg, vb.clone(), Some(vb.clone())).unwrap();
        let without = Denoiser::new(&cfg, vb, None).unwrap();
        let (frames, time, labels, hints) = inputs(&cfg, &dev);
        let a = with
            .forward(&DenoiserInput { frames: &frames, time: &time, labels: &labels, hints: Some(&hints) }, Mode::Infer)
            .unwrap();
        let b = without
            .forward(&DenoiserInput { frames: &frames, time: &time, labels: &labels, hints: None }, Mode::Train)
            .unwrap();
        assert_eq!(a.dims(), &[2, cfg.window(), cfg.feature_dim]);
        let diff = (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(diff < 1e-4, "{diff}");
    }

    #[test]
    fn training_mode_is_differentiable_end_to_end() {
        let dev = Device::Cpu;
        let cfg = tiny();
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DTYPE, &dev);
        let model = Denoiser::new(&cfg, vb, None).unwrap();
        let (frames, time, labels, _) = inputs(&cfg, &dev);
        let y = model
            .forward(&DenoiserInput { frames: &frames, time: &time, labels: &labels, hints: None }, Mode::Train)
            .unwrap();
        let loss = y.sqr().unwrap().mean_all().unwrap();
        let grads = loss.backward().unwrap();
        // Every variable, the layer norms and the first block included, gets a gradient.
        for (name, var) in vm.data().lock().unwrap().iter() {
            let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("no gradient for {name}"));
            let n = g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(n > 0.0 || name.contains("label"), "zero gradient for {name}");
        }
    }

    #[test]
    fn noisy_frames_start_from_the_last_prefix_frame_where_they_hold_no_signal() {
        let dev = Device::Cpu;
        let cfg = ScoMoGenConfig { noisy_input: NoisyInput::TowardPrefix, ..tiny() };
        let x = Tensor::randn(0f32, 1.0, (2, cfg.window(), cfg.feature_dim), &dev).unwrap();
        let known = Tensor::zeros((2, cfg.window(), 1), DType::F32, &dev).unwrap();
        let input = denoiser_frames(&cfg, &x, &known, &[1.0, 0.0]).unwrap();
        assert_eq!(input.dims(), &[2, cfg.window(), cfg.frame_input()]);
        let gap =
            |a: &Tensor, b: &Tensor| (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        let features = input.narrow(2, 0, cfg.feature_dim).unwrap();
        // All signal: the frames as they are; no signal: every noisy frame is the last prefix frame.
        assert!(gap(&features.get(0).unwrap(), &x.get(0).unwrap()) < 1e-6);
        let last = x.get(1).unwrap().narrow(0, cfg.prefix - 1, 1).unwrap();
        let noisy = features.get(1).unwrap().narrow(0, cfg.prefix, cfg.frames).unwrap();
        assert!(gap(&noisy, &last.broadcast_as(noisy.shape()).unwrap()) < 1e-6);
        let prefix = features.get(1).unwrap().narrow(0, 0, cfg.prefix).unwrap();
        assert!(gap(&prefix, &x.get(1).unwrap().narrow(0, 0, cfg.prefix).unwrap()) < 1e-6);
        // Weights from before the field read their input unscaled.
        let mut json = serde_json::to_value(&cfg).unwrap();
        json.as_object_mut().unwrap().remove("noisy_input");
        json.as_object_mut().unwrap().remove("position_init_std");
        let old: ScoMoGenConfig = serde_json::from_value(json).unwrap();
        assert_eq!(old.noisy_input, NoisyInput::Unscaled);
        assert_eq!(old.position_init_std, crate::diffusion::config::LEGACY_POSITION_INIT_STD);
        let unscaled = denoiser_frames(&old, &x, &known, &[1.0, 0.0]).unwrap();
        assert!(gap(&unscaled.narrow(2, 0, cfg.feature_dim).unwrap(), &x) < 1e-6);
    }

    #[test]
    fn hints_in_the_main_branch_need_no_control_branch_and_change_the_output() {
        let dev = Device::Cpu;
        let cfg = ScoMoGenConfig { hint_entry: HintEntry::Main, ..tiny() };
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DTYPE, &dev);
        // The control builder is ignored: the file holds `main.*` only, the hint encoder among them.
        let model = Denoiser::new(&cfg, vb.clone(), Some(vb)).unwrap();
        assert!(model.takes_hints());
        let names: Vec<String> = vm.data().lock().unwrap().keys().cloned().collect();
        assert!(names.iter().all(|n| n.starts_with("main.")), "{names:?}");
        assert!(names.iter().any(|n| n == "main.hint1.weight"));
        let (frames, time, labels, hints) = inputs(&cfg, &dev);
        let run = |hints: Option<&Tensor>| {
            model.forward(&DenoiserInput { frames: &frames, time: &time, labels: &labels, hints }, Mode::Infer).unwrap()
        };
        let gap =
            |a: &Tensor, b: &Tensor| (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(gap(&run(Some(&hints)), &run(None)) > 1e-3);
        // No hints is the all-masked input the training's dropped rows get.
        let zeros = hints.zeros_like().unwrap();
        assert!(gap(&run(Some(&zeros)), &run(None)) < 1e-6);
        // Files from before the field keep the control branch.
        let mut json = serde_json::to_value(&cfg).unwrap();
        json.as_object_mut().unwrap().remove("hint_entry");
        let old: ScoMoGenConfig = serde_json::from_value(json).unwrap();
        assert_eq!(old.hint_entry, HintEntry::ControlBranch);
    }

    #[test]
    fn cost_model_counts_the_control_branch() {
        let cfg = ScoMoGenConfig::default();
        let main = cfg.flops_per_call(false);
        let both = cfg.flops_per_call(true);
        assert!(main > 1e7 && both > 1.5 * main && both < 2.5 * main, "{main} {both}");
    }
}
