//! The model's quality report (docs/MODELS.md): walks along routes planned in evaluation-seed scenes
//! (pelvis error at waypoint frames, foot skating, joints inside the scene with scene guidance on and
//! off), hand anchors on held-out grasp windows of the corpus (wrist position and rotation error), and
//! gait on held-out walking windows: each sampled from its own real prefix with its own pelvis hints,
//! beside the ground truth that followed that prefix.

use std::path::Path;
use std::sync::Arc;

use bevy::math::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::corpus::windows::{CorpusData, Window};
use crate::diffusion::autoregress::{WalkOptions, features_to_poses, walk_along};
use crate::diffusion::cleanup::reach_hand_anchors;
use crate::diffusion::config::ScoMoGenConfig;
use crate::diffusion::layout::{
    CONTROL_DIM, CONTROL_PELVIS, MASK_LEFT, MASK_PELVIS, MASK_RIGHT, hand_control, hand_mask,
};
use crate::diffusion::plan::{HandAnchor, PelvisAnchor};
use crate::diffusion::sampler::{GuidanceConfig, SampleError, Sampler, ScoMoGen, SegmentRequest};
use crate::diffusion::train::split_windows;
use crate::eval::motion_quality::{
    MotionQuality, QualityAccumulator, QualityInput, add_walk, finish_blocks, world_positions,
};
use crate::eval::realism::RealismReference;
use crate::motion::{ActionLabel, FEATURE_DIM, MotionClip, RootState};
use crate::nav::{KeyPoint, MapConfig, ObstacleMap, PathConfig, PlannerConfig, plan_route};
use crate::procedural::{ApartmentConfig, generate_apartment};
use crate::scene::points::{PointCloudConfig, sample_scene};
use crate::scene::sdf::SceneSdf;
use crate::skeleton::rotation::{quat_from_6d, wrap_angle};
use crate::skeleton::{BODY_JOINTS, Hand, Skeleton};

/// Errors of the quality report.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Sampling a walk or a window failed.
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// An evaluation apartment could not be generated, turned into a scene, sampled or mapped.
    #[error("scene: {0}")]
    Scene(String),
    /// The corpus of held-out windows could not be loaded.
    #[error(transparent)]
    Corpus(#[from] crate::corpus::windows::CorpusError),
}

/// Walks along planned routes.
#[derive(Clone, Debug, Serialize)]
pub struct PathReport {
    /// Routes walked (each twice); routes that fail to plan or are not 2-15 m long are skipped.
    pub paths: usize,
    /// Frames of all unguided walks together (30 fps).
    pub frames: usize,
    /// Mean route length (m); NaN when no route was walked.
    pub mean_length_m: f32,
    /// Sharpest turn between consecutive legs of any route (degrees).
    pub max_turn_deg: f32,
    /// The motion measures of the network's frames and of the played frames, with the default
    /// guidance (scene term off).
    pub network: MotionQuality,
    /// The same measures of the played frames (after the clean-up).
    pub played: MotionQuality,
    /// Share of frames with a body joint above 0.2 m inside the scene, with and without scene guidance.
    pub inside_rate_guided: f32,
    /// The same share without scene guidance; NaN when no route was walked.
    pub inside_rate_unguided: f32,
    /// Median over the unguided walks of their median sampling time per segment (ms); NaN when none.
    pub sample_ms_per_segment: f64,
    /// Median over the unguided walks of seconds of motion per second of generation; NaN when none.
    pub realtime_factor: f64,
}

/// Share of frames in which some body joint (above 0.2 m) is inside the scene.
pub fn inside_rate(clip: &MotionClip, sdf: &SceneSdf, skeleton: &Skeleton) -> f32 {
    let n = clip.frame_count();
    let inside = (0..n)
        .filter(|&f| {
            let w = skeleton.forward_kinematics(&clip.pose(f));
            w.positions[..BODY_JOINTS].iter().any(|p| p.y > 0.2 && sdf.is_inside(*p))
        })
        .count();
    inside as f32 / n.max(1) as f32
}

fn max_turn(points: &[Vec2]) -> f32 {
    points
        .windows(3)
        .map(|w| {
            let (a, b) = (w[1] - w[0], w[2] - w[1]);
            wrap_angle(b.y.atan2(b.x) - a.y.atan2(a.x)).abs()
        })
        .fold(0.0, f32::max)
}

/// `paths` routes over `scenes` evaluation-seed apartments (seeds from 100,000 + `seed`), each walked
/// twice: with scene guidance and without.
pub fn evaluate_paths(
    model: Arc<ScoMoGen>,
    scenes: usize,
    paths: usize,
    seed: u64,
    reference: Option<&RealismReference>,
) -> Result<PathReport, EvalError> {
    let skeleton = Skeleton::canonical();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut blocks: [QualityAccumulator; 2] = Default::default();
    let (mut count, mut lengths, mut frames, mut turn) = (0usize, Vec::new(), 0usize, 0.0f32);
    let (mut inside_on, mut inside_off, mut ms, mut rt) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let per_scene = paths.div_ceil(scenes.max(1));
    for s in 0..scenes {
        let apartment = generate_apartment(100_000 + seed * 1000 + s as u64, &ApartmentConfig::default())
            .map_err(|e| EvalError::Scene(e.to_string()))?;
        let scene = apartment.to_scene().map_err(|e| EvalError::Scene(e.to_string()))?;
        let points = sample_scene(&scene, &PointCloudConfig::default()).map_err(|e| EvalError::Scene(e.to_string()))?;
        let map = ObstacleMap::from_scene_points(&points, MapConfig::default())
            .map_err(|e| EvalError::Scene(e.to_string()))?;
        let sdf = SceneSdf::new(&scene).map_err(|e| EvalError::Scene(e.to_string()))?;
        let free: Vec<Vec2> = apartment.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
        let mut done = 0;
        let mut tries = 0;
        while done < per_scene && done + s * per_scene < paths && tries < 200 && free.len() >= 2 {
            tries += 1;
            let (a, b) = (free[rng.random_range(0..free.len())], free[rng.random_range(0..free.len())]);
            let keys = [KeyPoint { position: a, height: None }, KeyPoint { position: b, height: None }];
            let Ok(route) = plan_route(&map, &keys, &PlannerConfig::default(), &PathConfig::default()) else {
                continue;
            };
            if !(2.0..=15.0).contains(&route.length) {
                continue;
            }
            let pts = route.floor_points();
            let speed = rng.random_range(0.8..1.4);
            for (guided, inside) in [(true, &mut inside_on), (false, &mut inside_off)] {
                let scene_weight = if guided { crate::diffusion::sampler::SCENE_WEIGHT } else { 0.0 };
                let guidance = GuidanceConfig { scene_weight, ..GuidanceConfig::default() };
                let opts = WalkOptions {
                    speed,
                    label: ActionLabel::Walk,
                    seed: rng.random(),
                    scene_points: points.positions.clone(),
                    guidance,
                };
                let w = walk_along(model.clone(), &pts, &opts)?;
                inside.push(inside_rate(&w.clip, &sdf, &skeleton));
                // Quality is that of the default guidance, which leaves the scene term off
                // (`GuidanceConfig::default`); the scene-guided run only gives its inside rate.
                if !guided {
                    add_walk(&mut blocks, &w);
                    count += 1;
                    frames += w.clip.frame_count();
                    lengths.push(route.length);
                    turn = turn.max(max_turn(&pts));
                    ms.push(w.sample_ms_per_segment);
                    rt.push(w.realtime_factor);
                }
            }
            done += 1;
        }
    }
    let mean = |v: &[f32]| if v.is_empty() { f32::NAN } else { v.iter().sum::<f32>() / v.len() as f32 };
    ms.sort_by(f64::total_cmp);
    rt.sort_by(f64::total_cmp);
    let quality = finish_blocks(blocks, reference);
    Ok(PathReport {
        paths: count,
        frames,
        mean_length_m: mean(&lengths),
        max_turn_deg: turn.to_degrees(),
        network: quality.network,
        played: quality.played,
        inside_rate_guided: mean(&inside_on),
        inside_rate_unguided: mean(&inside_off),
        sample_ms_per_segment: ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN),
        realtime_factor: rt.get(rt.len() / 2).copied().unwrap_or(f64::NAN),
    })
}

/// Held-out walking windows, each sampled from its real prefix with its pelvis hints.
#[derive(Clone, Debug, Serialize)]
pub struct GaitReport {
    /// Windows sampled: held-out windows labelled walk or turn throughout, every `stride`-th of them.
    pub windows: usize,
    /// The network's generated frames (after guidance, before the clean-up). Its
    /// `waypoint_error_m` is the pelvis's horizontal distance from its hints at the hinted frames.
    pub network: MotionQuality,
    /// The same windows sampled with their hints but no guidance: what the network makes of the
    /// hints (through the control branch or the main branch's hint encoder).
    pub unguided: MotionQuality,
    /// The same windows sampled with every hint removed (mask 0, so no guidance either): what the
    /// network does from the prefix and labels alone.
    pub unhinted: MotionQuality,
    /// The ground truth's generated frames: what the same prefixes were followed by.
    pub ground_truth: MotionQuality,
    /// Mean stride, the network's: the spread (90th less 10th percentile) of the horizontal
    /// distance between the balls of the feet over each window's generated frames (m).
    pub network_stride_m: f32,
    /// The same of the ground truth (m).
    pub ground_truth_stride_m: f32,
    /// Mean distance the balls of the feet move from the last prefix frame to the first generated
    /// one, the network's (m): a network that ignores its prefix jumps here.
    pub network_first_step_m: f32,
    /// The same of the ground truth (m).
    pub ground_truth_first_step_m: f32,
    /// Mean horizontal distance the pelvis travels over each window's generated frames, the
    /// network's with its hints (m): the pace it walks at.
    pub network_travel_m: f32,
    /// The same, sampled with hints and no guidance (m).
    pub unguided_travel_m: f32,
    /// The same, sampled without hints (m).
    pub unhinted_travel_m: f32,
    /// The same of the ground truth (m).
    pub ground_truth_travel_m: f32,
}

/// The request that samples corpus window `w` from its real prefix with its own hints and labels.
fn window_request(data: &CorpusData, w: &Window, cfg: &ScoMoGenConfig, seed: u64) -> SegmentRequest {
    let (controls, mask) = data.window_controls(w);
    SegmentRequest {
        prefix: data.window_features(w)[..cfg.prefix * FEATURE_DIM].to_vec(),
        labels: data
            .window_labels(w)
            .iter()
            .map(|l| ActionLabel::from_index(*l as usize).unwrap_or_default())
            .collect(),
        controls,
        mask,
        headings: Vec::new(),
        scene_points: Vec::new(),
        seed,
        guidance: GuidanceConfig::default(),
    }
}

fn stride_and_first_step(pos: &[Vec3], prefix: usize) -> (f32, f32) {
    use crate::skeleton::{JOINT_COUNT, LEFT_FOOT, RIGHT_FOOT};
    let n = pos.len() / JOINT_COUNT;
    let at = |f: usize, j: usize| pos[f * JOINT_COUNT + j];
    let mut gap: Vec<f32> = (prefix..n).map(|f| (at(f, LEFT_FOOT) - at(f, RIGHT_FOOT)).with_y(0.0).length()).collect();
    gap.sort_by(f32::total_cmp);
    let spread = gap[gap.len() * 9 / 10] - gap[gap.len() / 10];
    let before = prefix.saturating_sub(1);
    let step = [LEFT_FOOT, RIGHT_FOOT].iter().map(|&j| at(prefix, j).distance(at(before, j))).sum::<f32>() / 2.0;
    (spread, step)
}

/// Samples every `stride`-th held-out walking window (at most `count`) from its real prefix with its
/// pelvis hints, and measures the gait of the network's frames beside the ground truth's.
pub fn evaluate_walk_windows(
    model: Arc<ScoMoGen>,
    corpus: &Path,
    count: usize,
    stride: usize,
    holdout_every: usize,
) -> Result<GaitReport, EvalError> {
    let data = CorpusData::load(corpus)?;
    let skeleton = Skeleton::canonical();
    let (_, held_out) = split_windows(&data, holdout_every);
    let cfg = &model.config;
    let mut acc: [QualityAccumulator; 4] = Default::default();
    let (mut strides, mut steps, mut travel) = ([0.0f32; 4], [0.0f32; 4], [0.0f32; 4]);
    let mut windows = 0;
    let walking =
        |l: &u8| matches!(ActionLabel::from_index(*l as usize), Some(ActionLabel::Walk) | Some(ActionLabel::Turn));
    for w in held_out.iter().filter(|w| data.window_labels(w).iter().all(walking)).step_by(stride.max(1)) {
        if windows >= count {
            break;
        }
        windows += 1;
        let raw = data.window_features(w);
        let req = window_request(&data, w, cfg, windows as u64);
        let labels = req.labels.clone();
        let anchors: Vec<PelvisAnchor> = (cfg.prefix..req.mask.len())
            .filter(|&f| req.mask[f] & MASK_PELVIS != 0)
            .map(|f| PelvisAnchor {
                frame: f - cfg.prefix,
                position: Vec3::from_slice(&req.controls[f * CONTROL_DIM + CONTROL_PELVIS.start..][..3]),
            })
            .collect();
        let unguided_req = SegmentRequest { guidance: GuidanceConfig::off(), ..req.clone() };
        let unhinted_req = SegmentRequest { mask: vec![0; req.mask.len()], ..req.clone() };
        let seg = Sampler::new(model.clone(), req)?.run_to_end()?;
        let unguided = Sampler::new(model.clone(), unguided_req)?.run_to_end()?;
        let unhinted = Sampler::new(model.clone(), unhinted_req)?.run_to_end()?;
        let sampled = [&seg.features[..], &unguided.features[..], &unhinted.features[..], raw];
        for (k, features) in sampled.into_iter().enumerate() {
            let poses = features_to_poses(features, RootState::default(), &skeleton);
            let pos = world_positions(&skeleton, &poses);
            let (stride, step) = stride_and_first_step(&pos, cfg.prefix);
            strides[k] += stride;
            steps[k] += step;
            let pelvis = |f: usize| pos[f * crate::skeleton::JOINT_COUNT + crate::skeleton::PELVIS].with_y(0.0);
            travel[k] += pelvis(poses.len() - 1).distance(pelvis(cfg.prefix - 1));
            acc[k].add(&QualityInput {
                poses: &poses[cfg.prefix..],
                fps: crate::motion::FPS,
                floor_y: 0.0,
                labels: Some(&labels[cfg.prefix..]),
                pelvis_anchors: &anchors,
                hand_anchors: &[],
                network: None,
            });
        }
    }
    let n = windows.max(1) as f32;
    let [network, unguided, unhinted, truth] = acc;
    Ok(GaitReport {
        windows,
        network: network.finish(None),
        unguided: unguided.finish(None),
        unhinted: unhinted.finish(None),
        ground_truth: truth.finish(None),
        network_stride_m: strides[0] / n,
        ground_truth_stride_m: strides[3] / n,
        network_first_step_m: steps[0] / n,
        ground_truth_first_step_m: steps[3] / n,
        network_travel_m: travel[0] / n,
        unguided_travel_m: travel[1] / n,
        unhinted_travel_m: travel[2] / n,
        ground_truth_travel_m: travel[3] / n,
    })
}

/// Hand anchors on held-out windows.
#[derive(Clone, Debug, Serialize)]
pub struct HandReport {
    /// Held-out windows sampled: those with a hand hint, at most the `count` asked of [`evaluate_hand_anchors`].
    pub windows: usize,
    /// Hand hints measured (one per hand and hinted frame).
    pub anchors: usize,
    /// The network's own wrists (decoded, before the clean-up).
    pub wrist_error_m: f32,
    /// Mean angle between the network's wrist rotation and its hint (degrees).
    pub rotation_error_deg: f32,
    /// Largest distance of the network's wrist from its hint (m).
    pub max_wrist_error_m: f32,
    /// After the arm IK of [`reach_hand_anchors`], as played.
    pub played_wrist_error_m: f32,
    /// Mean angle between the played wrist rotation and its anchor (degrees).
    pub played_rotation_error_deg: f32,
    /// Largest distance of the played wrist from its anchor (m).
    pub played_max_wrist_error_m: f32,
}

/// Samples `count` held-out corpus windows that hold a hand anchor, with their pelvis and hand hints,
/// and measures the played wrist against each anchor.
pub fn evaluate_hand_anchors(
    model: Arc<ScoMoGen>,
    corpus: &Path,
    count: usize,
    holdout_every: usize,
) -> Result<HandReport, EvalError> {
    let data = CorpusData::load(corpus)?;
    let skeleton = Skeleton::canonical();
    let (_, held_out) = split_windows(&data, holdout_every);
    let cfg = &model.config;
    let (mut pos_err, mut rot_err) = (Vec::new(), Vec::new());
    let (mut played_pos, mut played_rot) = (Vec::new(), Vec::new());
    let mut windows = 0;
    for w in held_out.iter() {
        if windows >= count {
            break;
        }
        let (controls, mask) = data.window_controls(w);
        if !mask.iter().any(|m| m & (MASK_LEFT | MASK_RIGHT) != 0) {
            continue;
        }
        windows += 1;
        let seg = Sampler::new(model.clone(), window_request(&data, w, cfg, windows as u64))?.run_to_end()?;
        let poses = features_to_poses(&seg.features, RootState::default(), &skeleton);
        // The played poses: the same, with the arms bent onto this window's hand anchors.
        let anchors: Vec<HandAnchor> = mask
            .iter()
            .enumerate()
            .flat_map(|(f, m)| {
                let c = &controls[f * CONTROL_DIM..(f + 1) * CONTROL_DIM];
                Hand::BOTH.into_iter().filter(move |h| m & hand_mask(*h) != 0).map(move |hand| {
                    let (pos, rot) = hand_control(hand);
                    HandAnchor {
                        frame: f,
                        hand,
                        wrist_position: Vec3::from_slice(&c[pos]),
                        wrist_rotation: quat_from_6d(&c[rot]),
                    }
                })
            })
            .collect();
        let mut played = poses.clone();
        reach_hand_anchors(&skeleton, &mut played, 0, &anchors);
        for a in &anchors {
            let world = skeleton.forward_kinematics(&played[a.frame]);
            played_pos.push(world.positions[a.hand.wrist()].distance(a.wrist_position));
            played_rot.push(world.rotations[a.hand.wrist()].angle_between(a.wrist_rotation).to_degrees());
        }
        for (f, m) in mask.iter().enumerate() {
            for hand in Hand::BOTH {
                let bit = if hand == Hand::Left { MASK_LEFT } else { MASK_RIGHT };
                if m & bit == 0 {
                    continue;
                }
                let (pos, rot) = hand_control(hand);
                let c = &controls[f * CONTROL_DIM..(f + 1) * CONTROL_DIM];
                let world = skeleton.forward_kinematics(&poses[f]);
                pos_err.push(world.positions[hand.wrist()].distance(Vec3::from_slice(&c[pos])));
                let target: Quat = quat_from_6d(&c[rot]);
                rot_err.push(world.rotations[hand.wrist()].angle_between(target).to_degrees());
            }
        }
    }
    let mean = |v: &[f32]| if v.is_empty() { f32::NAN } else { v.iter().sum::<f32>() / v.len() as f32 };
    Ok(HandReport {
        windows,
        anchors: pos_err.len(),
        wrist_error_m: mean(&pos_err),
        rotation_error_deg: mean(&rot_err),
        max_wrist_error_m: pos_err.iter().copied().fold(0.0, f32::max),
        played_wrist_error_m: mean(&played_pos),
        played_rotation_error_deg: mean(&played_rot),
        played_max_wrist_error_m: played_pos.iter().copied().fold(0.0, f32::max),
    })
}
