//! Subcommands of the motion diffusion model: `train scomogen` and `motion`.

use crate::coords::parse_waypoints;
use crate::single_threaded_candle;
use std::path::PathBuf;

use crate::models::{load_scomogen, realism_reference};
use bevy_hosig::diffusion::ScoMoGenConfig;
use bevy_hosig::diffusion::autoregress::{WalkOptions, walk_along};
use bevy_hosig::diffusion::sampler::{GuidanceConfig, SCENE_WEIGHT, SamplerKind};
use bevy_hosig::diffusion::train::{RunPaths, Stage, TrainConfig, train};
use bevy_hosig::eval::motion_quality::{add_walk, finish_blocks};
use bevy_hosig::export::animated_glb;
use bevy_hosig::motion::ActionLabel;
use bevy_hosig::scene::gltf_load::load_gltf;
use bevy_hosig::scene::points::{PointCloudConfig, sample_scene};
use clap::Args;
use serde_json::json;

#[derive(Args)]
pub struct TrainScomogenArgs {
    /// Corpus directory (from `hosig corpus build`).
    #[arg(long)]
    corpus: PathBuf,
    /// Which stage: `main` (the denoiser) or `control` (the control branch; needs `main` first).
    #[arg(long, value_enum)]
    stage: Stage,
    /// Run directory: checkpoints, loss CSV and plot, the stage-1 weights.
    #[arg(long, default_value = "target/scomogen-run")]
    run: PathBuf,
    /// Where stage 2 writes the finished model (+ .json config, .stats.json statistics).
    #[arg(long, default_value = "assets/models/scomogen.safetensors")]
    out: PathBuf,
    /// Model configuration JSON (default: the built-in configuration).
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    steps: Option<u64>,
    /// Stop after this many minutes even if `steps` are not done.
    #[arg(long)]
    minutes: Option<f64>,
    #[arg(long)]
    batch: Option<usize>,
    #[arg(long)]
    lr: Option<f64>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from the stage's checkpoint in the run directory.
    #[arg(long)]
    resume: bool,
    /// Start the stage's variables from this model file (fine-tuning) instead of fresh ones.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Train on diffusion steps from this one up (0: all; see `TrainConfig::min_noise_step`).
    #[arg(long)]
    min_noise_step: Option<usize>,
    /// Weight of the foot-contact loss on the velocity features (0 turns it off).
    #[arg(long)]
    foot_weight: Option<f32>,
    /// Weight of the leg kinematics loss (0 turns it off).
    #[arg(long)]
    leg_weight: Option<f32>,
    /// Weight of the kinematic foot-contact loss (0 turns it off).
    #[arg(long)]
    leg_contact_weight: Option<f32>,
    /// Weight of the control loss: stage `control`, or stage `main` of a config with
    /// `hint_entry: main` (see `TrainConfig::control_weight`).
    #[arg(long)]
    control_weight: Option<f32>,
    /// Largest noise on the given prefix, in normalized units (see `TrainConfig::prefix_noise`).
    #[arg(long)]
    prefix_noise: Option<f32>,
    /// Fraction of each batch trained on the network's own prefix (see `TrainConfig::own_prefix`).
    #[arg(long)]
    own_prefix: Option<f32>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn train_scomogen(a: TrainScomogenArgs) -> Result<(), String> {
    let cfg = match &a.config {
        Some(p) => serde_json::from_slice(&std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))?)
            .map_err(|e| format!("{}: {e}", p.display()))?,
        None => ScoMoGenConfig::default(),
    };
    let mut tc = TrainConfig::new(a.stage);
    tc.seed = a.seed;
    tc.minutes = a.minutes;
    if let Some(s) = a.steps {
        tc.steps = s;
    }
    if let Some(b) = a.batch {
        tc.batch = b;
    }
    if let Some(lr) = a.lr {
        tc.lr = lr;
    }
    if let Some(t) = a.min_noise_step {
        tc.min_noise_step = t;
    }
    if let Some(w) = a.foot_weight {
        tc.foot_weight = w;
    }
    if let Some(w) = a.leg_weight {
        tc.leg_weight = w;
    }
    if let Some(w) = a.leg_contact_weight {
        tc.leg_contact_weight = w;
    }
    if let Some(w) = a.control_weight {
        tc.control_weight = w;
    }
    if let Some(n) = a.prefix_noise {
        tc.prefix_noise = n;
    }
    if let Some(f) = a.own_prefix {
        tc.own_prefix = f;
    }
    tc.init = a.init;
    let run = RunPaths { dir: a.run };
    let report = train(&a.corpus, &run, &a.out, &cfg, &tc, a.resume).map_err(|e| e.to_string())?;
    if a.json {
        println!("{}", serde_json::to_string(&report).map_err(|e| e.to_string())?);
    } else {
        eprintln!(
            "stage {:?}: steps {}..{} in {:.0} s ({:.2} steps/s), loss {:.4}, validation {:.4}; weights {}",
            report.stage,
            report.first_step,
            report.last_step,
            report.seconds,
            report.steps_per_second,
            report.final_loss,
            report.final_validation,
            report.weights.display()
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct MotionArgs {
    /// Floor waypoints the pelvis walks through: "X,Z;X,Z;...".
    #[arg(long, allow_hyphen_values = true)]
    waypoints: String,
    /// Action label of the walk.
    #[arg(long, default_value = "walk")]
    label: String,
    /// Walking speed (m/s); waypoints are spaced every 0.5 m along the path at this speed.
    #[arg(long, default_value_t = 1.1)]
    speed: f32,
    /// Scene for the scene-guidance term (any glTF/GLB).
    #[arg(long)]
    scene: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Turn scene guidance off (ablation).
    #[arg(long)]
    no_scene_guidance: bool,
    /// Turn all gradient guidance off (ablation: the control branch alone follows the waypoints).
    #[arg(long)]
    no_guidance: bool,
    /// Turn the pelvis terms of the guidance off, keep the others (ablation: the network alone keeps
    /// the pace of the route, the guidance neither pushes the pelvis nor turns it).
    #[arg(long)]
    no_root_guidance: bool,
    /// Sample with the paper's settings (1000 DDPM steps, classifier-free guidance 2.5, 14,900
    /// guidance iterations per segment): minutes per segment, an offline reference.
    #[arg(long)]
    paper_sampler: bool,
    /// Model weights, or `random` (the shipped shapes with random weights: the ablation).
    #[arg(long, default_value = "assets/models/scomogen.safetensors")]
    model: PathBuf,
    /// Output animated GLB of our humanoid.
    #[arg(long)]
    out: PathBuf,
    /// Also save the played motion as a clip (`.hclip` binary or `.json`), e.g. for the playback example.
    #[arg(long)]
    clip: Option<PathBuf>,
    /// Also save the network's own motion (before the clean-up) as a clip.
    #[arg(long)]
    network_clip: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn motion(a: MotionArgs) -> Result<(), String> {
    single_threaded_candle();
    let points = parse_waypoints(&a.waypoints)?;
    let label = ActionLabel::from_name(&a.label).ok_or_else(|| format!("unknown label '{}'", a.label))?;
    if !(a.speed.is_finite() && a.speed > 0.1 && a.speed < 3.0) {
        return Err(format!("--speed {} is outside 0.1..3 m/s", a.speed));
    }
    let scene = match &a.scene {
        Some(p) => Some(load_gltf(p).map_err(|e| format!("{}: {e}", p.display()))?),
        None => None,
    };
    let scene_points = match &scene {
        Some(s) => sample_scene(s, &PointCloudConfig::default()).map_err(|e| e.to_string())?.positions,
        None => Vec::new(),
    };
    let model = load_scomogen(&a.model)?;
    let result = walk_along(
        model,
        &points,
        &WalkOptions {
            speed: a.speed,
            label,
            seed: a.seed,
            scene_points,
            guidance: if a.no_guidance {
                GuidanceConfig::off()
            } else {
                GuidanceConfig {
                    root_weight: if a.no_root_guidance { 0.0 } else { GuidanceConfig::default().root_weight },
                    scene_weight: if a.no_scene_guidance { 0.0 } else { SCENE_WEIGHT },
                    sampler: if a.paper_sampler { SamplerKind::Paper { cfg_scale: 2.5 } } else { SamplerKind::Fast },
                    ..GuidanceConfig::default()
                }
            },
        },
    )
    .map_err(|e| e.to_string())?;
    let bytes = animated_glb(&result.clip, &[], scene.as_ref()).map_err(|e| e.to_string())?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(&a.out, bytes).map_err(|e| format!("{}: {e}", a.out.display()))?;
    if let Some(path) = &a.clip {
        result.clip.save(path).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = &a.network_clip {
        result.network.save(path).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    let mut blocks = Default::default();
    add_walk(&mut blocks, &result);
    let quality = finish_blocks(blocks, realism_reference().as_ref());
    let report = json!({
        "frames": result.clip.frame_count(),
        "segments": result.segments,
        "sample_ms_per_segment": result.sample_ms_per_segment,
        "realtime_factor": result.realtime_factor,
        "network": quality.network,
        "played": quality.played,
    });
    if a.json {
        println!("{report}");
    } else {
        eprintln!("{report}");
    }
    Ok(())
}

#[derive(Args)]
pub struct MotionEvalArgs {
    /// Model weights, or `random`.
    #[arg(long, default_value = "assets/models/scomogen.safetensors")]
    model: PathBuf,
    /// Corpus (for the held-out hand-anchor and walking windows); without it only paths are measured.
    #[arg(long)]
    corpus: Option<PathBuf>,
    /// Evaluation-seed scenes to walk through.
    #[arg(long, default_value_t = 10)]
    scenes: usize,
    /// Planned routes, each walked with and without scene guidance.
    #[arg(long, default_value_t = 100)]
    paths: usize,
    /// Held-out grasp windows.
    #[arg(long, default_value_t = 100)]
    hands: usize,
    /// Held-out walking windows sampled from their real prefix for the gait measures.
    #[arg(long, default_value_t = 100)]
    walks: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    json: bool,
}

/// Every how many held-out walking windows one is sampled (neighbours overlap by most of their frames).
const GAIT_STRIDE: usize = 4;

pub fn motion_eval(a: MotionEvalArgs) -> Result<(), String> {
    single_threaded_candle();
    use bevy_hosig::diffusion::evaluate::{evaluate_hand_anchors, evaluate_paths, evaluate_walk_windows};
    let model = load_scomogen(&a.model)?;
    let reference = realism_reference();
    let paths =
        evaluate_paths(model.clone(), a.scenes, a.paths, a.seed, reference.as_ref()).map_err(|e| e.to_string())?;
    let holdout = TrainConfig::new(Stage::Main).holdout_every;
    let (hands, gait) = match &a.corpus {
        Some(c) => (
            Some(evaluate_hand_anchors(model.clone(), c, a.hands, holdout).map_err(|e| e.to_string())?),
            Some(evaluate_walk_windows(model, c, a.walks, GAIT_STRIDE, holdout).map_err(|e| e.to_string())?),
        ),
        None => (None, None),
    };
    let report = json!({ "paths": paths, "hands": hands, "gait": gait });
    if a.json {
        println!("{report}");
    } else {
        eprintln!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
    }
    Ok(())
}
