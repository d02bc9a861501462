//! SCoMoGen end to end on real capture: corpus -> stage 1 (with resume) -> stage 2 -> load the shipped
//! file format -> sample a guided segment. A small model keeps it fast; skips without the CMU data.

use std::path::PathBuf;
use std::sync::Arc;

use bevy_hosig::corpus::real::{default_cmu_root, load_real_clips};
use bevy_hosig::corpus::windows::{CorpusData, WindowSpec, save_corpus};
use bevy_hosig::diffusion::ScoMoGenConfig;
use bevy_hosig::diffusion::layout::{CONTROL_DIM, MASK_PELVIS};
use bevy_hosig::diffusion::sampler::{GuidanceConfig, Sampler, ScoMoGen, SegmentRequest};
use bevy_hosig::diffusion::train::{RunPaths, Stage, TrainConfig, TrainError, train};
use bevy_hosig::motion::{ActionLabel, FEATURE_DIM};
use bevy_hosig::skeleton::Skeleton;

/// A fresh temporary folder `name` holding a corpus of the first `clips` real CMU clips in 10 + 40
/// frame windows; `None` (printed) without the capture.
fn small_corpus(name: &str, clips: usize) -> Option<(PathBuf, PathBuf)> {
    small_corpus_with_stride(name, clips, 25)
}

/// [`small_corpus`] with windows every `stride` frames.
fn small_corpus_with_stride(name: &str, clips: usize, stride: usize) -> Option<(PathBuf, PathBuf)> {
    let root = default_cmu_root();
    if !root.is_dir() {
        eprintln!("skipping: CMU mocap not found at {}", root.display());
        return None;
    }
    let tmp = std::env::temp_dir().join(format!("{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let corpus = tmp.join("corpus");
    let clips: Vec<_> = load_real_clips(&root).unwrap().into_iter().take(clips).collect();
    let spec = WindowSpec { prefix: 10, frames: 40, stride, min_interval: 10, max_interval: 20 };
    save_corpus(&corpus, &clips, &spec, 3, &Skeleton::canonical()).unwrap();
    Some((tmp, corpus))
}

/// A model small enough to train in a test, shaped for [`small_corpus`].
fn small_config() -> ScoMoGenConfig {
    ScoMoGenConfig {
        prefix: 10,
        frames: 40,
        d_model: 32,
        heads: 2,
        ff: 64,
        layers: 2,
        diffusion_steps: 20,
        sample_steps: 4,
        ..Default::default()
    }
}

#[test]
fn trains_both_stages_resumes_and_samples_from_the_saved_model() {
    // Ten real clips are plenty to exercise the pipeline.
    let Some((tmp, corpus)) = small_corpus("hosig_scomogen_train", 10) else { return };
    let cfg = small_config();
    let run = RunPaths { dir: tmp.join("run") };
    let model_out = tmp.join("model/scomogen.safetensors");
    let mut tc = TrainConfig::new(Stage::Main);
    tc.steps = 3;
    tc.batch = 4;
    tc.log_every = 1;
    tc.checkpoint_every = 2;
    tc.holdout_every = 5;
    let r = train(&corpus, &run, &model_out, &cfg, &tc, false).unwrap();
    assert_eq!((r.first_step, r.last_step), (0, 3));
    assert!(r.final_loss.is_finite() && r.final_validation.is_finite());
    // Resume with more steps: continues from the checkpoint, appends to the same loss log.
    tc.steps = 5;
    let r = train(&corpus, &run, &model_out, &cfg, &tc, true).unwrap();
    assert_eq!((r.first_step, r.last_step), (3, 5));
    let log = std::fs::read_to_string(run.stage_dir(Stage::Main).join("loss.csv")).unwrap();
    assert_eq!(log.lines().count(), 1 + 5, "{log}");
    assert!(run.stage_dir(Stage::Main).join("loss.png").is_file());
    // A different model config cannot resume.
    let other = ScoMoGenConfig { d_model: 64, ..cfg.clone() };
    assert!(matches!(train(&corpus, &run, &model_out, &other, &tc, true), Err(TrainError::Learn(_))));

    let mut tc2 = TrainConfig::new(Stage::Control);
    tc2.steps = 2;
    tc2.batch = 4;
    tc2.holdout_every = 5;
    let r = train(&corpus, &run, &model_out, &cfg, &tc2, false).unwrap();
    assert!(r.final_loss.is_finite());
    assert!(model_out.is_file());

    let model = Arc::new(ScoMoGen::load(&model_out).unwrap());
    assert!(model.takes_hints());
    let data = CorpusData::load(&corpus).unwrap();
    let w = data.manifest.windows[0];
    let raw = data.window_features(&w);
    let (controls, mut mask) = data.window_controls(&w);
    mask.iter_mut().for_each(|m| *m &= MASK_PELVIS);
    let req = SegmentRequest {
        prefix: raw[..cfg.prefix * FEATURE_DIM].to_vec(),
        labels: vec![ActionLabel::Walk; cfg.window()],
        controls,
        mask,
        headings: Vec::new(),
        scene_points: Vec::new(),
        seed: 5,
        guidance: GuidanceConfig::default(),
    };
    let seg = Sampler::new(model.clone(), req.clone()).unwrap().run_to_end().unwrap();
    assert_eq!(seg.features.len(), cfg.window() * FEATURE_DIM);
    assert!(seg.features.iter().all(|v| v.is_finite()));
    assert_eq!(req.controls.len(), cfg.window() * CONTROL_DIM);

    // Fine-tuning: a main stage started from the finished model, with the leg kinematics losses on.
    let fine = RunPaths { dir: tmp.join("fine") };
    let mut tc3 = TrainConfig::new(Stage::Main);
    (tc3.steps, tc3.batch, tc3.log_every, tc3.holdout_every) = (1, 4, 1, 5);
    (tc3.leg_weight, tc3.leg_contact_weight) = (1.0, 1.0);
    tc3.init = Some(model_out.clone());
    let r = train(&corpus, &fine, &model_out, &cfg, &tc3, false).unwrap();
    assert!(r.final_loss.is_finite());
    let log = std::fs::read_to_string(fine.stage_dir(Stage::Main).join("loss.csv")).unwrap();
    let row: Vec<f64> = log.lines().nth(1).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    assert!(row[6] > 0.0 && row[6].is_finite(), "the leg loss is computed: {log}");
    // A missing init file is an error.
    tc3.init = Some(tmp.join("missing.safetensors"));
    assert!(train(&corpus, &fine, &model_out, &cfg, &tc3, false).is_err());

    // A truncated weights file is an error naming it, not a panic.
    std::fs::write(&model_out, b"not safetensors").unwrap();
    let err = ScoMoGen::load(&model_out).err().expect("corrupt weights must fail").to_string();
    assert!(err.contains("scomogen.safetensors"), "{err}");
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn hints_in_the_main_branch_train_in_one_stage_and_steer_the_loaded_model() {
    use bevy_hosig::diffusion::config::HintEntry;
    let Some((tmp, corpus)) = small_corpus("hosig_scomogen_main_hints", 6) else { return };
    let cfg = ScoMoGenConfig { hint_entry: HintEntry::Main, ..small_config() };
    let run = RunPaths { dir: tmp.join("run") };
    let model_out = tmp.join("model/scomogen.safetensors");
    let mut tc = TrainConfig::new(Stage::Main);
    (tc.steps, tc.batch, tc.log_every, tc.holdout_every) = (2, 4, 1, 5);
    let r = train(&corpus, &run, &model_out, &cfg, &tc, false).unwrap();
    // The one stage makes the whole model, and the control loss is part of it.
    assert_eq!(r.weights, model_out);
    let log = std::fs::read_to_string(run.stage_dir(Stage::Main).join("loss.csv")).unwrap();
    let row: Vec<f64> = log.lines().nth(1).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    assert!(row[8] > 0.0 && row[8].is_finite(), "the control loss is computed: {log}");
    // There is no control stage to run.
    let mut tc2 = TrainConfig::new(Stage::Control);
    (tc2.steps, tc2.batch) = (1, 4);
    assert!(matches!(train(&corpus, &run, &model_out, &cfg, &tc2, false), Err(TrainError::Invalid(_))));

    let model = Arc::new(ScoMoGen::load(&model_out).unwrap());
    assert!(model.takes_hints());
    let data = CorpusData::load(&corpus).unwrap();
    let w = data.manifest.windows[0];
    let (controls, mask) = data.window_controls(&w);
    let req = SegmentRequest {
        prefix: data.window_features(&w)[..cfg.prefix * FEATURE_DIM].to_vec(),
        labels: vec![ActionLabel::Walk; cfg.window()],
        controls,
        mask: mask.clone(),
        headings: Vec::new(),
        scene_points: Vec::new(),
        seed: 5,
        guidance: GuidanceConfig::off(),
    };
    let hinted = Sampler::new(model.clone(), req.clone()).unwrap().run_to_end().unwrap();
    let unhinted =
        Sampler::new(model, SegmentRequest { mask: vec![0; mask.len()], ..req }).unwrap().run_to_end().unwrap();
    assert!(hinted.features.iter().all(|v| v.is_finite()));
    // Without guidance the hints reach the motion through the network alone.
    let moved = hinted.features.iter().zip(&unhinted.features).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(moved > 1e-4, "the hints changed nothing: {moved}");
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn own_prefix_training_samples_the_earlier_segment_and_needs_consecutive_windows() {
    use bevy_hosig::diffusion::config::HintEntry;
    let cfg = ScoMoGenConfig { hint_entry: HintEntry::Main, ..small_config() };
    // Windows 25 frames apart never pair with the one 40 frames earlier: a typed error, not a silent
    // run on real prefixes only.
    let Some((tmp, corpus)) = small_corpus("hosig_scomogen_own_prefix_bad", 4) else { return };
    let mut tc = TrainConfig::new(Stage::Main);
    (tc.steps, tc.batch, tc.log_every, tc.holdout_every, tc.own_prefix) = (1, 4, 1, 0, 0.5);
    let run = RunPaths { dir: tmp.join("run") };
    let out = tmp.join("m.safetensors");
    assert!(
        matches!(train(&corpus, &run, &out, &cfg, &tc, false), Err(TrainError::Invalid(m)) if m.contains("own-prefix"))
    );
    std::fs::remove_dir_all(&tmp).ok();
    // Every 20 frames they do, and half of each batch then continues the model's own frames.
    let Some((tmp, corpus)) = small_corpus_with_stride("hosig_scomogen_own_prefix", 10, 20) else { return };
    let run = RunPaths { dir: tmp.join("run") };
    let out = tmp.join("m.safetensors");
    let r = train(&corpus, &run, &out, &cfg, &tc, false).unwrap();
    assert_eq!(r.last_step, 1);
    assert!(r.final_loss.is_finite());
    std::fs::remove_dir_all(&tmp).ok();
}
