//! The sampler: a steppable state machine (the plugin advances it within a frame budget, on a task
//! pool), strided DDIM over the training schedule with the prefix in-painted (or, for comparison,
//! the paper's 1000 DDPM steps with classifier-free guidance: [`SamplerKind`]), and gradient guidance on
//! each step's clean-motion prediction:
//! `x0 -= tau * grad(l_root * L_root + l_hand * L_hand + l_scene * L_scene)`, the gradient taken
//! through the feature-to-joint decoding ([`guidance`], analytic), not through the network.

use std::path::Path;
use std::sync::Arc;

use bevy::math::Vec3;
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::diffusion::config::ScoMoGenConfig;
use crate::diffusion::guidance;
use crate::diffusion::layout::CONTROL_DIM;
use crate::diffusion::layout::{MODEL_NAME, hint_input, token_labels};
use crate::diffusion::model::{DTYPE, Denoiser, DenoiserInput, Mode, denoiser_frames, timestep_embedding};
use crate::diffusion::schedule::NoiseSchedule;
use crate::motion::{ActionLabel, FEATURE_DIM, FeatureStats, ROOT_ANG_VEL, ROOT_LIN_VEL};
use crate::nn::{ModelFile, ModelFileError, NoiseRng};
use crate::skeleton::BODY_JOINTS;

/// Errors of loading or sampling the model.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// The model's files are missing, unreadable or do not fit the model.
    #[error(transparent)]
    ModelFile(#[from] ModelFileError),
    /// A tensor operation failed.
    #[error("model error: {0}")]
    Candle(#[from] candle_core::Error),
    /// The request or plan is malformed (sizes, non-finite values, hints without a control branch).
    #[error("invalid segment request: {0}")]
    InvalidRequest(String),
    /// The denoiser or its guidance produced NaN or infinite features; `step` is the 0-based denoising step.
    #[error("the model produced non-finite values at denoising step {step}")]
    NonFinite {
        /// 0-based index of the denoising step.
        step: usize,
    },
    /// The sampler (or the generation) was cancelled.
    #[error("the sampler was cancelled")]
    Cancelled,
    /// A step was asked of a sampler that is done or has failed, or its segment was already taken.
    #[error("the sampler has already finished")]
    Finished,
}

/// A loaded SCoMoGen model, shareable between samplers.
pub struct ScoMoGen {
    /// Size, layout and schedule of the loaded model.
    pub config: ScoMoGenConfig,
    /// Per-feature mean and standard deviation of the training corpus, which the features are normalized by.
    pub stats: FeatureStats,
    denoiser: Denoiser,
    schedule: NoiseSchedule,
    device: Device,
}

impl ScoMoGen {
    /// Loads `weights` (+ its `.json` config and `.stats.json` normalization). The file must hold
    /// both branches: a missing, extra or misshapen tensor is an error naming the file. Reads the
    /// files and hands them to [`ScoMoGen::from_bytes`].
    pub fn load(weights: &Path) -> Result<Self, SampleError> {
        Self::from_bytes(weights, crate::nn::model_file::ModelFileContents::read(weights)?.bytes())
    }

    /// A model from the contents of its three files (read by an asset loader, or by
    /// [`ScoMoGen::load`]). `weights` names the weights file in errors; the config and statistics
    /// files are named after it (`NAME.json`, `NAME.stats.json`).
    pub fn from_bytes(weights: &Path, bytes: crate::nn::model_file::ModelFileBytes<'_>) -> Result<Self, SampleError> {
        Self::build(weights, bytes, None)
    }

    /// The random-weights ablation (`--model random`): the model at `weights` (its config and
    /// statistics) with every tensor replaced by Gaussian noise of that tensor's mean and standard
    /// deviation ([`crate::nn::noise::randomize_like`]). Whatever it scores, the learning did not earn.
    pub fn load_random(weights: &Path, seed: u64) -> Result<Self, SampleError> {
        Self::build(weights, crate::nn::model_file::ModelFileContents::read(weights)?.bytes(), Some(seed))
    }

    fn build(
        weights: &Path,
        bytes: crate::nn::model_file::ModelFileBytes<'_>,
        randomize: Option<u64>,
    ) -> Result<Self, SampleError> {
        let device = Device::Cpu;
        let file = ModelFile::<ScoMoGenConfig>::from_bytes(weights, bytes, MODEL_NAME, &device)?;
        file.config.validate().map_err(|e| file.config_mismatch(e))?;
        let stats: FeatureStats = file
            .extra_as()?
            .ok_or_else(|| ModelFileError::Missing { path: crate::nn::model_file::extra_path_for(weights) })?;
        if stats.mean.len() != FEATURE_DIM || stats.std.len() != FEATURE_DIM {
            return Err(file.config_mismatch(format!("statistics have {} values", stats.mean.len())).into());
        }
        // Build through a VarMap so every expected tensor is checked by name and shape.
        let varmap = candle_nn::VarMap::new();
        let vb = candle_nn::VarBuilder::from_varmap(&varmap, DTYPE, &device);
        let denoiser = Denoiser::new(&file.config, vb.clone(), Some(vb))?;
        file.load_into(&varmap)?;
        if let Some(seed) = randomize {
            crate::nn::noise::randomize_like(&varmap, &mut NoiseRng::new(seed))?;
        }
        Self::from_parts(file.config, stats, denoiser)
    }

    /// A model from an already built denoiser (tests, training).
    pub fn from_parts(config: ScoMoGenConfig, stats: FeatureStats, denoiser: Denoiser) -> Result<Self, SampleError> {
        let device = Device::Cpu;
        Ok(Self { schedule: NoiseSchedule::cosine(config.diffusion_steps), config, stats, denoiser, device })
    }

    /// Whether the model takes hints (the control branch or the main branch's hint encoder;
    /// loaded files always do).
    pub fn takes_hints(&self) -> bool {
        self.denoiser.takes_hints()
    }

    /// A model with random weights and a tiny configuration (5-frame prefix, 15-frame segments, 4
    /// denoising steps): fast, and its motion is noise. For behaviour tests that must not depend on
    /// motion quality.
    pub fn tiny_random(with_control: bool) -> Result<Self, SampleError> {
        let config = ScoMoGenConfig {
            prefix: 5,
            frames: 15,
            d_model: 32,
            heads: 2,
            ff: 64,
            layers: 2,
            sample_steps: 4,
            diffusion_steps: 20,
            ..Default::default()
        };
        let varmap = candle_nn::VarMap::new();
        let vb = candle_nn::VarBuilder::from_varmap(&varmap, DTYPE, &Device::Cpu);
        let denoiser = Denoiser::new(&config, vb.clone(), with_control.then_some(vb))?;
        let stats = FeatureStats { mean: vec![0.0; FEATURE_DIM], std: vec![0.1; FEATURE_DIM], frames: 1 };
        Self::from_parts(config, stats, denoiser)
    }
}

/// Which sampler runs a segment's denoising steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum SamplerKind {
    /// What the product runs: the model's `sample_steps` strided DDIM steps over its training
    /// schedule, one pass per step, [`GuidanceConfig::iterations`] guidance iterations per step and
    /// [`GuidanceConfig::final_iterations`] on the last.
    #[default]
    Fast,
    /// The paper's sampler (its authors' settings, REFERENCE.md): 1000 DDPM (ancestral) steps on the
    /// cosine schedule, each at the model's time scaled to its own schedule; classifier-free guidance
    /// on the hints (two passes per step when there are hints: with the control branch and without
    /// it, mixed at `cfg_scale`); 10 guidance iterations per step, 500 on each of the last 10 steps
    /// (14,900 per segment). An offline reference, not for games.
    Paper {
        /// Classifier-free guidance scale (the authors use 2.5).
        cfg_scale: f32,
    },
}

/// The paper sampler's step count and guidance iterations (REFERENCE.md).
pub const PAPER_STEPS: usize = 1000;
/// Guidance iterations per paper step, and on each of its last [`PAPER_FINAL_STEPS`] steps.
pub const PAPER_ITERATIONS: (usize, usize) = (10, 500);
/// The paper steps that take the larger iteration count.
pub const PAPER_FINAL_STEPS: usize = 10;

/// Guidance weights. Each term can be switched off for ablations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuidanceConfig {
    /// Weight of the pelvis-anchor term (`L_root`, and the root velocity step); 0 switches it off.
    pub root_weight: f32,
    /// Weight of the wrist-anchor term (`L_hand`, both hands); 0 switches it off.
    pub hand_weight: f32,
    /// Weight of the scene repulsion (`L_scene`); 0 (the default) switches it off, [`SCENE_WEIGHT`] turns it on.
    pub scene_weight: f32,
    /// Step size on the denormalized prediction (see `Sampler::guide`).
    pub tau: f32,
    /// Gradient iterations per denoising step, and on the last step.
    pub iterations: usize,
    /// Gradient iterations on the last denoising step (instead of `iterations`).
    pub final_iterations: usize,
    /// Joints closer than this to a scene point are pushed away (m).
    pub scene_radius: f32,
    /// The sampler the guidance runs in.
    #[serde(default)]
    pub sampler: SamplerKind,
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self {
            root_weight: 1.0,
            hand_weight: 1.0,
            // Off by default: summed over every scene point near every joint, the repulsion still
            // overwhelms the anchor terms in narrow passages (docs/MODELS.md); `SCENE_WEIGHT` turns it on.
            scene_weight: 0.0,
            tau: 0.002,
            iterations: 1,
            final_iterations: 30,
            scene_radius: 0.3,
            sampler: SamplerKind::Fast,
        }
    }
}

impl GuidanceConfig {
    /// No guidance at all.
    pub fn off() -> Self {
        Self {
            root_weight: 0.0,
            hand_weight: 0.0,
            scene_weight: 0.0,
            iterations: 0,
            final_iterations: 0,
            ..Self::default()
        }
    }
}

/// What to generate: one window in its own frame (see `corpus::windows`).
#[derive(Clone, Debug)]
pub struct SegmentRequest {
    /// `prefix x FEATURE_DIM` raw features of the frames held fixed (the end of the previous segment).
    pub prefix: Vec<f32>,
    /// Action label per window frame.
    pub labels: Vec<ActionLabel>,
    /// `window x CONTROL_DIM` hints in the window frame and their per-frame masks.
    pub controls: Vec<f32>,
    /// Hinted groups per window frame (`layout::MASK_*` bits, 0 for none); any bit set needs the control branch.
    pub mask: Vec<u8>,
    /// Headings to face: (window frame, heading in the window frame, rad), frame order; the
    /// guidance's root step turns to them (no hint reaches the network).
    pub headings: Vec<(usize, f32)>,
    /// Scene points in the window frame (already cropped to the corridor and 0.2-1.8 m height).
    pub scene_points: Vec<Vec3>,
    /// Seed of the initial noise: the same request with the same seed gives the same segment.
    pub seed: u64,
    /// Guidance of this segment's denoising steps.
    pub guidance: GuidanceConfig,
}

/// A finished segment: `window x FEATURE_DIM` raw features, the prefix included.
#[derive(Clone, Debug)]
pub struct Segment {
    /// Raw (denormalized) features in the window frame, frame-major; the prefix comes back as given.
    pub features: Vec<f32>,
    /// Frames in `features`: the model's whole window (prefix plus generated frames).
    pub frames: usize,
}

/// Where a sampler is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SamplerState {
    /// Denoising: `step` of the `of` denoising steps are done.
    Running {
        /// Denoising steps done.
        step: usize,
        /// Denoising steps in all (the model's `sample_steps`).
        of: usize,
    },
    /// The last step ran; the segment waits in [`Sampler::take_segment`].
    Done,
    /// [`Sampler::cancel`] stopped it before the last step.
    Cancelled,
    /// A step failed (model error or non-finite values); the sampler cannot go on.
    Failed,
}

/// Points bucketed into a dense grid of cells the size of the repulsion radius (compressed rows:
/// every cell's points are contiguous), for the scene term: a lookup is a few array reads.
pub struct SceneRepulsion {
    radius: f32,
    origin: Vec3,
    dims: [usize; 3],
    /// Start of each cell's points in `points`; `dims` product + 1 entries.
    starts: Vec<u32>,
    points: Vec<Vec3>,
}

impl SceneRepulsion {
    /// Buckets the finite `points` (m) into cells of `radius` (at least 1 mm); the repulsion radius too.
    pub fn new(points: &[Vec3], radius: f32) -> Self {
        let radius = radius.max(1e-3);
        let finite: Vec<Vec3> = points.iter().copied().filter(|p| p.is_finite()).collect();
        if finite.is_empty() {
            return Self { radius, origin: Vec3::ZERO, dims: [0; 3], starts: vec![0], points: Vec::new() };
        }
        let min = finite.iter().fold(Vec3::splat(f32::INFINITY), |a, p| a.min(*p));
        let max = finite.iter().fold(Vec3::splat(f32::NEG_INFINITY), |a, p| a.max(*p));
        let dims = ((max - min) / radius).floor().as_uvec3() + 1;
        let dims = [dims.x as usize, dims.y as usize, dims.z as usize];
        let cell_of = |p: Vec3| {
            let c = ((p - min) / radius).floor().as_uvec3();
            (c.x as usize * dims[1] + c.y as usize) * dims[2] + c.z as usize
        };
        let cells = dims[0] * dims[1] * dims[2];
        let mut counts = vec![0u32; cells + 1];
        for p in &finite {
            counts[cell_of(*p) + 1] += 1;
        }
        for i in 0..cells {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut sorted = vec![Vec3::ZERO; finite.len()];
        for p in &finite {
            let c = cell_of(*p);
            sorted[fill[c] as usize] = *p;
            fill[c] += 1;
        }
        Self { radius, origin: min, dims, starts: counts, points: sorted }
    }

    /// Whether there are no (finite) points: the energy is then zero everywhere.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Repulsion energy `sum (r - d)^2` over points within `r` of `p`, and its gradient.
    pub fn energy(&self, p: Vec3) -> (f32, Vec3) {
        let mut e = 0.0;
        let mut g = Vec3::ZERO;
        if self.points.is_empty() {
            return (e, g);
        }
        let r = self.radius;
        let c = ((p - self.origin) / r).floor();
        let [nx, ny, nz] = self.dims.map(|d| d as i64);
        let (cx, cy, cz) = (c.x as i64, c.y as i64, c.z as i64);
        if cx < -1 || cy < -1 || cz < -1 || cx > nx || cy > ny || cz > nz {
            return (e, g);
        }
        for x in (cx - 1).max(0)..=(cx + 1).min(nx - 1) {
            for y in (cy - 1).max(0)..=(cy + 1).min(ny - 1) {
                let row = ((x * ny + y) * nz) as usize;
                let (z0, z1) = ((cz - 1).max(0) as usize, (cz + 1).min(nz - 1));
                if z1 < z0 as i64 {
                    continue;
                }
                let (a, b) = (self.starts[row + z0] as usize, self.starts[row + z1 as usize + 1] as usize);
                for q in &self.points[a..b] {
                    let d = p.distance(*q);
                    if d < r && d > 1e-6 {
                        e += (r - d) * (r - d);
                        g += -2.0 * (r - d) * (p - *q) / d;
                    }
                }
            }
        }
        (e, g)
    }
}

/// The scene term's weight when it is switched on (`hosig motion --scene`, the evaluation).
pub const SCENE_WEIGHT: f32 = 0.02;

/// Guidance step of local joint positions (m per unit gradient; see `Sampler::guide`): with a
/// term's weight 1 an iteration closes half of a wrist's error at its anchor.
pub const LOCAL_STEP: f32 = 0.25;

/// Share of the pelvis anchors' horizontal error that one guidance iteration's root step removes
/// ([`guidance::pelvis_velocity_step`]).
pub const ROOT_STEP_FRACTION: f32 = 0.5;

/// Relative guidance step of the root's heading rate (see `Sampler::guide`).
pub const HEADING_STEP_SCALE: f32 = 0.05;

/// One segment being sampled.
pub struct Sampler {
    model: Arc<ScoMoGen>,
    x_t: Tensor,
    prefix: Tensor,
    known: Tensor,
    labels: Tensor,
    hints: Tensor,
    controls: Vec<f32>,
    mask: Vec<u8>,
    headings: Vec<(usize, f32)>,
    has_hints: bool,
    scene: SceneRepulsion,
    guidance: GuidanceConfig,
    /// The denoising steps: the model time each is run at and its signal level.
    steps: Vec<(f32, f64)>,
    next: usize,
    state: SamplerState,
    output: Option<Segment>,
    /// The ancestral noise of the paper sampler.
    rng: NoiseRng,
}

impl Sampler {
    /// Checks `req` against the model and draws the initial noise; nothing is denoised until [`Sampler::step`].
    /// Errors with [`SampleError::InvalidRequest`] on wrong sizes, non-finite values or hints without control.
    pub fn new(model: Arc<ScoMoGen>, req: SegmentRequest) -> Result<Self, SampleError> {
        let cfg = &model.config;
        let (l, p) = (cfg.window(), cfg.prefix);
        let bad = |m: String| Err(SampleError::InvalidRequest(m));
        if req.prefix.len() != p * FEATURE_DIM {
            return bad(format!("prefix has {} values, expected {p} frames x {FEATURE_DIM}", req.prefix.len()));
        }
        if req.labels.len() != l || req.mask.len() != l || req.controls.len() != l * CONTROL_DIM {
            return bad(format!("labels, mask and controls must cover the {l}-frame window"));
        }
        if req.prefix.iter().chain(&req.controls).any(|v| !v.is_finite())
            || req.scene_points.iter().any(|q| !q.is_finite())
            || req.headings.iter().any(|(_, h)| !h.is_finite())
        {
            return bad("non-finite values in the request".into());
        }
        if req.headings.iter().any(|(f, _)| *f < p || *f >= l) || req.headings.windows(2).any(|w| w[0].0 >= w[1].0) {
            return bad(format!("heading anchors must be on generated frames {p}..{l}, in frame order"));
        }
        if req.mask.iter().any(|m| *m != 0) && !model.takes_hints() {
            return bad("hints given but the model takes none (no control branch)".into());
        }
        let dev = &model.device;
        let mut prefix = req.prefix.clone();
        for frame in prefix.chunks_exact_mut(FEATURE_DIM) {
            model.stats.normalize(frame);
        }
        let prefix = Tensor::from_vec(prefix, (1, p, FEATURE_DIM), dev)?;
        let known: Vec<f32> = (0..l).map(|f| if f < p { 1.0 } else { 0.0 }).collect();
        let known = Tensor::from_vec(known, (1, l, 1), dev)?;
        let frame_labels: Vec<u8> = req.labels.iter().map(|x| x.index() as u8).collect();
        let labels = Tensor::from_vec(token_labels(cfg, &frame_labels), (1, cfg.tokens()), dev)?;
        let hints = Tensor::from_vec(hint_input(cfg, &req.controls, &req.mask), (1, l, cfg.hint_input()), dev)?;
        let mut rng = NoiseRng::new(req.seed);
        let x_t = rng.normal((1, l, FEATURE_DIM), dev)?;
        let steps: Vec<(f32, f64)> = match req.guidance.sampler {
            SamplerKind::Fast => model
                .schedule
                .sampling_steps(cfg.sample_steps)
                .into_iter()
                .map(|t| (t as f32, model.schedule.alpha_bar[t] as f64))
                .collect(),
            SamplerKind::Paper { .. } => {
                // The same cosine curve at 1000 points; the model sees each at its own time scale.
                let fine = NoiseSchedule::cosine(PAPER_STEPS);
                let scale = model.schedule.steps() as f32 / PAPER_STEPS as f32;
                (0..PAPER_STEPS).rev().map(|t| (t as f32 * scale, fine.alpha_bar[t] as f64)).collect()
            }
        };
        let scene = SceneRepulsion::new(&req.scene_points, req.guidance.scene_radius);
        Ok(Self {
            state: SamplerState::Running { step: 0, of: steps.len() },
            model,
            x_t,
            prefix,
            known,
            labels,
            hints,
            has_hints: req.mask.iter().any(|m| *m != 0),
            controls: req.controls,
            mask: req.mask,
            headings: req.headings,
            scene,
            guidance: req.guidance,
            steps,
            next: 0,
            output: None,
            rng,
        })
    }

    /// Where the sampler is.
    pub fn state(&self) -> SamplerState {
        self.state
    }

    /// Whether the sampler has stopped: done, cancelled or failed.
    pub fn is_finished(&self) -> bool {
        !matches!(self.state, SamplerState::Running { .. })
    }

    /// Stops the sampler; later steps return [`SampleError::Cancelled`].
    pub fn cancel(&mut self) {
        if !self.is_finished() {
            self.state = SamplerState::Cancelled;
        }
    }

    /// The finished segment, once (after the last step).
    pub fn take_segment(&mut self) -> Option<Segment> {
        self.output.take()
    }

    fn with_prefix(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let cfg = &self.model.config;
        Tensor::cat(&[&self.prefix, &x.narrow(1, cfg.prefix, cfg.frames)?], 1)
    }

    /// Advances one denoising step (with its guidance). Returns the new state.
    pub fn step(&mut self) -> Result<SamplerState, SampleError> {
        match self.state {
            SamplerState::Running { .. } => {}
            SamplerState::Cancelled => return Err(SampleError::Cancelled),
            _ => return Err(SampleError::Finished),
        }
        let result = self.step_inner();
        if result.is_err() {
            self.state = SamplerState::Failed;
        }
        result
    }

    fn step_inner(&mut self) -> Result<SamplerState, SampleError> {
        let model = Arc::clone(&self.model);
        let cfg = &model.config;
        let (t, ab) = self.steps[self.next];
        let frames = denoiser_frames(cfg, &self.with_prefix(&self.x_t)?, &self.known, &[ab as f32])?;
        let time = timestep_embedding(&[t], cfg.d_model, &model.device)?;
        let pass = |hints: Option<&Tensor>| {
            let input = DenoiserInput { frames: &frames, time: &time, labels: &self.labels, hints };
            model.denoiser.forward(&input, Mode::Infer)
        };
        let mut x0 = pass(model.takes_hints().then_some(&self.hints))?;
        if let SamplerKind::Paper { cfg_scale } = self.guidance.sampler
            && model.takes_hints()
            && self.has_hints
        {
            let unconditional = pass(None)?;
            x0 = (&unconditional + ((&x0 - &unconditional)? * cfg_scale as f64)?)?;
        }
        x0 = self.with_prefix(&x0)?;
        let last = self.next + 1 == self.steps.len();
        let iterations = match self.guidance.sampler {
            SamplerKind::Fast if last => self.guidance.final_iterations,
            SamplerKind::Fast => self.guidance.iterations,
            SamplerKind::Paper { .. } if self.steps.len() - self.next <= PAPER_FINAL_STEPS => PAPER_ITERATIONS.1,
            SamplerKind::Paper { .. } => PAPER_ITERATIONS.0,
        };
        x0 = self.guide(&x0, iterations)?;
        if x0.abs()?.max_all()?.to_scalar::<f32>()?.is_nan() || !x0.sum_all()?.to_scalar::<f32>()?.is_finite() {
            return Err(SampleError::NonFinite { step: self.next });
        }
        self.next += 1;
        if last {
            let mut features = x0.flatten_all()?.to_vec1::<f32>()?;
            for frame in features.chunks_exact_mut(FEATURE_DIM) {
                model.stats.denormalize(frame);
            }
            // The prefix comes back exactly as given.
            self.output = Some(Segment { features, frames: cfg.window() });
            self.state = SamplerState::Done;
        } else {
            let ab_next = self.steps[self.next].1;
            self.x_t = match self.guidance.sampler {
                SamplerKind::Fast => crate::diffusion::schedule::ddim_step(&self.x_t, &x0, ab, ab_next)?,
                SamplerKind::Paper { .. } => {
                    // DDPM: a draw from the posterior q(x_next | x_t, x0).
                    let alpha = ab / ab_next;
                    let beta = 1.0 - alpha;
                    let c0 = ab_next.sqrt() * beta / (1.0 - ab);
                    let ct = alpha.sqrt() * (1.0 - ab_next) / (1.0 - ab);
                    let sigma = (beta * (1.0 - ab_next) / (1.0 - ab)).max(0.0).sqrt();
                    let z = self.rng.normal(x0.shape(), x0.device())?;
                    (((&x0 * c0)? + (&self.x_t * ct)?)? + (z * sigma)?)?
                }
            };
            self.state = SamplerState::Running { step: self.next, of: self.steps.len() };
        }
        Ok(self.state)
    }

    /// Guidance iterations on a normalized clean prediction. Steps are taken on the denormalized
    /// features (metres, radians), where one `tau` suits every term: a pelvis anchor `n` frames into the
    /// window moves by about `2 n tau` of its error per iteration, so `tau` below `1 / (2 window)` never
    /// overshoots. The gradient is the exact one of the decoding ([`guidance::backward`]).
    fn guide(&self, x0: &Tensor, iterations: usize) -> Result<Tensor, SampleError> {
        let g = &self.guidance;
        let cfg = &self.model.config;
        let use_hints = self.has_hints && (g.root_weight > 0.0 || g.hand_weight > 0.0);
        let use_scene = g.scene_weight > 0.0 && !self.scene.is_empty();
        let use_headings = g.root_weight > 0.0 && !self.headings.is_empty();
        if iterations == 0 || !(use_hints || use_scene || use_headings) {
            return Ok(x0.clone());
        }
        let stats = &self.model.stats;
        let mut x = x0.flatten_all()?.to_vec1::<f32>()?;
        for frame in x.chunks_exact_mut(FEATURE_DIM) {
            stats.denormalize(frame);
        }
        let n = cfg.window();
        // Gradient descent on summed root displacements is stable below 1 / (sum over hinted frames of
        // the frames integrated to reach them): the largest curvature of the anchor energy. With many
        // waypoints that bound is far below `tau`, and a larger step makes the root oscillate.
        let integrated: f32 = self
            .mask
            .iter()
            .enumerate()
            .filter(|(_, m)| **m != 0)
            .map(|(f, m)| {
                let w = if m & crate::diffusion::layout::MASK_PELVIS != 0 { g.root_weight } else { 0.0 }
                    + if m & (crate::diffusion::layout::MASK_LEFT | crate::diffusion::layout::MASK_RIGHT) != 0 {
                        g.hand_weight
                    } else {
                        0.0
                    };
                w * (f + 1).saturating_sub(cfg.prefix) as f32
            })
            .sum();
        let tau = if use_hints { g.tau.min(0.5 / integrated.max(1.0)) } else { g.tau };
        let mut g_joints = vec![Vec3::ZERO; n * BODY_JOINTS];
        let mut g_columns = vec![Vec3::ZERO; n * 4];
        let mut tau = tau;
        let mut previous: Option<(f32, Vec<f32>)> = None;
        for _ in 0..iterations {
            let d = guidance::decode(&x);
            g_joints.iter_mut().for_each(|v| *v = Vec3::ZERO);
            g_columns.iter_mut().for_each(|v| *v = Vec3::ZERO);
            let mut energy = 0.0;
            if use_hints {
                let w = [g.root_weight, g.hand_weight, g.hand_weight];
                energy += guidance::hint_energy(&d, &self.controls, &self.mask, w, &mut g_joints, &mut g_columns);
            }
            if use_scene {
                for f in cfg.prefix..n {
                    for j in 0..BODY_JOINTS {
                        let (_, gr) = self.scene.energy(d.joints[f * BODY_JOINTS + j]);
                        g_joints[f * BODY_JOINTS + j] += gr * g.scene_weight;
                    }
                }
            }
            // Backtracking on the anchor energy: a step that raised it is undone and the step halved, so
            // guidance never takes the motion further from its anchors. (The scene repulsion is left out
            // of this test: pushing a shoulder off a door frame may cost a little anchor energy.)
            if let Some((e_prev, x_prev)) = &previous
                && energy > *e_prev
            {
                x.copy_from_slice(x_prev);
                tau *= 0.5;
                previous = None;
                continue;
            }
            let mut grad = guidance::backward(&x, &d, &g_joints, &g_columns);
            guidance::spread_over_time(
                &mut grad,
                n,
                cfg.prefix,
                &[
                    crate::motion::ROOT_HEIGHT..crate::motion::ROOT_HEIGHT + 1,
                    crate::motion::LOCAL_POS,
                    crate::motion::LEFT_HAND,
                    crate::motion::RIGHT_HAND,
                ],
            );
            previous = Some((energy, x.clone()));
            if use_hints && g.root_weight > 0.0 {
                let root =
                    guidance::pelvis_velocity_step(&d, &self.controls, &self.mask, cfg.prefix, ROOT_STEP_FRACTION);
                for (f, dv) in root.iter().enumerate().skip(cfg.prefix) {
                    x[f * FEATURE_DIM + ROOT_LIN_VEL.start] += dv[0];
                    x[f * FEATURE_DIM + ROOT_LIN_VEL.start + 1] += dv[1];
                }
            }
            if use_headings {
                let turn = guidance::heading_step(&d, &self.headings, cfg.prefix, ROOT_STEP_FRACTION);
                for (f, dh) in turn.iter().enumerate().skip(cfg.prefix) {
                    x[f * FEATURE_DIM + ROOT_ANG_VEL] += dh;
                }
            }
            // The prefix is given: it never moves.
            for (i, (v, gr)) in x.iter_mut().zip(&grad).enumerate().skip(cfg.prefix * FEATURE_DIM) {
                // Per-group steps (a diagonal preconditioner). A heading change swings every later
                // displacement about it: its curvature is larger by the squared lever arm, so it takes
                // a smaller step. A frame's local joint positions and hand rotations enter only that
                // frame's terms (curvature 2 w, 2 w ROTATION_WEIGHT): they take steps that close half
                // of their error per iteration instead of the root's tiny, integrated-frame-capped one.
                let step = match i % FEATURE_DIM {
                    crate::motion::ROOT_ANG_VEL => tau * HEADING_STEP_SCALE,
                    k if crate::motion::LOCAL_POS.contains(&k) || k == crate::motion::ROOT_HEIGHT => LOCAL_STEP,
                    k if crate::motion::LEFT_HAND.contains(&k) || crate::motion::RIGHT_HAND.contains(&k) => {
                        LOCAL_STEP / guidance::ROTATION_WEIGHT
                    }
                    _ => tau,
                };
                *v -= step * gr;
            }
        }
        for frame in x.chunks_exact_mut(FEATURE_DIM) {
            stats.normalize(frame);
        }
        Ok(Tensor::from_vec(x, x0.shape(), x0.device())?)
    }

    /// Runs every remaining step.
    pub fn run_to_end(&mut self) -> Result<Segment, SampleError> {
        while !self.is_finished() {
            self.step()?;
        }
        self.take_segment().ok_or(SampleError::Finished)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::decode::decode_window;
    use crate::diffusion::layout::{CONTROL_DIM, MASK_PELVIS};

    fn tiny_model(control: bool) -> Arc<ScoMoGen> {
        Arc::new(ScoMoGen::tiny_random(control).unwrap())
    }

    fn request(model: &ScoMoGen, seed: u64) -> SegmentRequest {
        let l = model.config.window();
        let mut mask = vec![0u8; l];
        mask[l - 1] = MASK_PELVIS;
        let mut controls = vec![0.0; l * CONTROL_DIM];
        controls[(l - 1) * CONTROL_DIM..(l - 1) * CONTROL_DIM + 3].copy_from_slice(&[0.3, 0.9, 1.0]);
        SegmentRequest {
            prefix: vec![0.01; model.config.prefix * FEATURE_DIM],
            labels: vec![ActionLabel::Walk; l],
            controls,
            mask,
            headings: Vec::new(),
            scene_points: vec![Vec3::new(0.0, 1.0, 0.5)],
            seed,
            guidance: GuidanceConfig::default(),
        }
    }

    #[test]
    fn sampling_is_deterministic_keeps_the_prefix_and_can_be_cancelled() {
        let model = tiny_model(true);
        let run = |seed| Sampler::new(model.clone(), request(&model, seed)).unwrap().run_to_end().unwrap();
        let (a, b, c) = (run(3), run(3), run(4));
        assert_eq!(a.features, b.features);
        assert_ne!(a.features, c.features);
        assert!(a.features.iter().all(|v| v.is_finite()));
        for v in &a.features[..model.config.prefix * FEATURE_DIM] {
            assert!((v - 0.01).abs() < 1e-5);
        }
        let mut s = Sampler::new(model.clone(), request(&model, 3)).unwrap();
        assert_eq!(s.step().unwrap(), SamplerState::Running { step: 1, of: 4 });
        s.cancel();
        assert!(matches!(s.step(), Err(SampleError::Cancelled)));
        assert!(s.take_segment().is_none());
    }

    #[test]
    fn guidance_pulls_the_pelvis_towards_its_anchor() {
        let model = tiny_model(true);
        let mut req = request(&model, 9);
        req.scene_points.clear();
        let err = |g: GuidanceConfig| {
            let mut r = req.clone();
            r.guidance = g;
            let seg = Sampler::new(model.clone(), r).unwrap().run_to_end().unwrap();
            let x = Tensor::from_vec(seg.features, (1, seg.frames, FEATURE_DIM), &Device::Cpu).unwrap();
            let j = decode_window(&x).unwrap().joints.squeeze(0).unwrap().to_vec3::<f32>().unwrap();
            Vec3::from_slice(&j[seg.frames - 1][0]).distance(Vec3::new(0.3, 0.9, 1.0))
        };
        let off = err(GuidanceConfig::off());
        let on = err(GuidanceConfig { final_iterations: 200, ..GuidanceConfig::default() });
        assert!(on < 0.5 * off, "guided {on} vs unguided {off}");
    }

    #[test]
    fn guidance_puts_a_wrist_on_its_anchor_within_two_centimetres() {
        use crate::diffusion::layout::{CONTROL_RIGHT_ROT, CONTROL_RIGHT_WRIST, MASK_RIGHT};
        use crate::skeleton::RIGHT_WRIST;
        let model = tiny_model(true);
        let mut req = request(&model, 5);
        req.scene_points.clear();
        let l = model.config.window();
        let f = l - 10;
        let target = Vec3::new(0.4, 1.0, 0.6);
        req.mask[f] |= MASK_RIGHT;
        let row = &mut req.controls[f * CONTROL_DIM..(f + 1) * CONTROL_DIM];
        row[CONTROL_RIGHT_WRIST].copy_from_slice(&target.to_array());
        row[CONTROL_RIGHT_ROT].copy_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        // The pelvis anchor's many integrated frames cap the root's step; the wrist's own features
        // take the local step and converge in the final iterations all the same.
        let error = |g: GuidanceConfig| {
            let mut r = req.clone();
            r.guidance = g;
            let seg = Sampler::new(model.clone(), r).unwrap().run_to_end().unwrap();
            let x = Tensor::from_vec(seg.features, (1, seg.frames, FEATURE_DIM), &Device::Cpu).unwrap();
            let j = decode_window(&x).unwrap().joints.squeeze(0).unwrap().to_vec3::<f32>().unwrap();
            Vec3::from_slice(&j[f][RIGHT_WRIST]).distance(target)
        };
        let (off, on) = (error(GuidanceConfig::off()), error(GuidanceConfig::default()));
        // The model issue's bar: 2 cm (1.4 cm here with the default 30 final iterations).
        assert!(on < 0.02 && off > 0.5, "wrist {on} m from its anchor guided, {off} m unguided");
    }

    #[test]
    fn the_paper_sampler_takes_a_thousand_ddpm_steps_and_is_seeded() {
        let model = tiny_model(true);
        let mut r = request(&model, 4);
        r.guidance.sampler = SamplerKind::Paper { cfg_scale: 2.5 };
        let mut s = Sampler::new(Arc::clone(&model), r.clone()).unwrap();
        assert_eq!(s.state(), SamplerState::Running { step: 0, of: PAPER_STEPS });
        let a = s.run_to_end().unwrap();
        assert!(a.features.iter().all(|v| v.is_finite()));
        // Seeded: the ancestral noise repeats too.
        let b = Sampler::new(model, r).unwrap().run_to_end().unwrap();
        assert_eq!(a.features, b.features);
    }

    #[test]
    fn bad_requests_are_typed_errors() {
        let model = tiny_model(false);
        let mut r = request(&model, 1);
        assert!(
            matches!(Sampler::new(model.clone(), r.clone()), Err(SampleError::InvalidRequest(_))),
            "hints without control"
        );
        r.mask.iter_mut().for_each(|m| *m = 0);
        r.prefix[3] = f32::NAN;
        assert!(matches!(Sampler::new(model.clone(), r.clone()), Err(SampleError::InvalidRequest(_))));
        r.prefix[3] = 0.0;
        r.labels.pop();
        assert!(matches!(Sampler::new(model, r), Err(SampleError::InvalidRequest(_))));
        assert!(matches!(
            ScoMoGen::load(Path::new("/nonexistent/scomogen.safetensors")),
            Err(SampleError::ModelFile(_))
        ));
    }

    #[test]
    fn repulsion_pushes_away_from_near_points_only() {
        let s = SceneRepulsion::new(&[Vec3::ZERO], 0.3);
        let (e, g) = s.energy(Vec3::new(0.1, 0.0, 0.0));
        assert!(e > 0.0 && g.x < 0.0, "descending the gradient moves +x, away");
        assert_eq!(s.energy(Vec3::new(0.5, 0.0, 0.0)).0, 0.0);
        // The grid gives the brute-force answer for scattered points.
        let pts: Vec<Vec3> = (0..500)
            .map(|i| {
                let t = i as f32;
                Vec3::new((t * 0.37).sin() * 2.0, (t * 0.11).cos() + 1.0, (t * 0.73).sin() * 3.0)
            })
            .collect();
        let grid = SceneRepulsion::new(&pts, 0.3);
        for k in 0..200 {
            let t = k as f32;
            let p = Vec3::new((t * 0.5).cos() * 2.2, (t * 0.3).sin() + 1.0, (t * 0.2).cos() * 3.1);
            let brute: f32 = pts.iter().map(|q| p.distance(*q)).filter(|d| *d < 0.3).map(|d| (0.3 - d).powi(2)).sum();
            assert!((grid.energy(p).0 - brute).abs() < 1e-5, "point {p}");
        }
    }
}
