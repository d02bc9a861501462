//! Subcommands for grasp poses: `grasp-dataset`, `train sgap` and `grasp`.

use crate::coords::parse_xyz;
use std::path::PathBuf;

use bevy_hosig::grasp::dataset::{DatasetConfig, build_dataset};
use clap::Args;

#[derive(Args)]
pub struct GraspDatasetArgs {
    /// Output directory (samples.f32, samples.jsonl, manifest.json); keep it out of the repository.
    #[arg(long)]
    out: PathBuf,
    /// Number of solved grasps.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// First scene seed (training seeds only, below 100000).
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// Print the manifest as JSON.
    #[arg(long)]
    json: bool,
}

pub fn grasp_dataset(args: GraspDatasetArgs) -> Result<(), String> {
    let config = DatasetConfig {
        samples: args.samples,
        first_seed: args.first_seed,
        workers: args.workers,
        ..DatasetConfig::default()
    };
    let manifest = build_dataset(&args.out, &config, true).map_err(|e| e.to_string())?;
    if args.json {
        println!("{}", serde_json::to_string(&manifest).map_err(|e| e.to_string())?);
    } else {
        println!(
            "{} grasps from {} scenes (seeds {}..={}), {} tries, in {:.1} s -> {}",
            manifest.count,
            manifest.scenes,
            manifest.seeds[0],
            manifest.seeds[1],
            manifest.tries,
            manifest.build_seconds,
            args.out.display()
        );
        for (reason, n) in &manifest.failures {
            println!("  failed tries: {reason}: {n}");
        }
    }
    Ok(())
}

#[derive(Args)]
pub struct TrainSgapArgs {
    /// Data set directory written by `hosig grasp-dataset`.
    #[arg(long)]
    data: PathBuf,
    /// Model file to write (decoder weights; config and statistics beside it).
    #[arg(long, default_value = "assets/models/sgap.safetensors")]
    out: PathBuf,
    /// Checkpoints, loss.csv and loss.png.
    #[arg(long, default_value = "target/sgap-train")]
    checkpoints: PathBuf,
    /// Total optimizer steps.
    #[arg(long, default_value_t = 20_000)]
    steps: u64,
    /// Wall-clock limit in minutes (the run stops and saves when it is reached).
    #[arg(long, default_value_t = 30.0)]
    minutes: f64,
    #[arg(long, default_value_t = 128)]
    batch: usize,
    #[arg(long, default_value_t = 5e-4)]
    lr: f64,
    /// Continue from the checkpoint in --checkpoints (same architecture required).
    #[arg(long)]
    resume: bool,
    /// The ablation: no scene BPS, no scene-distance loss.
    #[arg(long)]
    no_scene: bool,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn train_sgap(args: TrainSgapArgs) -> Result<(), String> {
    use bevy_hosig::grasp::{
        cvae::SgapConfig,
        train::{TrainOptions, train},
    };
    let config = SgapConfig {
        scene_aware: !args.no_scene,
        learning_rate: args.lr,
        batch: args.batch,
        steps: args.steps,
        seed: args.seed,
        ..SgapConfig::default()
    };
    let options = TrainOptions {
        data: args.data,
        out: args.out,
        checkpoints: args.checkpoints,
        resume: args.resume,
        max_seconds: args.minutes * 60.0,
        log_every: 50,
        checkpoint_every: 500,
        quiet: false,
    };
    let report = train(&config, &options).map_err(|e| e.to_string())?;
    if args.json {
        println!("{}", serde_json::to_string(&report).map_err(|e| e.to_string())?);
    } else {
        println!(
            "{} steps in {:.0} s: train loss {:.4}, validation loss {:.4} (pose {:.4}, vertices {:.4} m) -> {}",
            report.steps,
            report.seconds,
            report.train_loss,
            report.validation_loss,
            report.validation_pose,
            report.validation_vertices,
            report.out.display()
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct GraspArgs {
    /// Scene file (glTF/GLB).
    #[arg(long)]
    scene: PathBuf,
    /// Object kind: bottle, cup, mouse, book, bowl, can.
    #[arg(long)]
    object: String,
    /// Object base centre (world). An `object:*` node of the scene within 10 cm of it is taken to
    /// be that object and left out of the collision checks.
    #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true)]
    at: bevy::math::Vec3,
    /// Object rotation about +Y, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    yaw: f32,
    /// left or right (default: right, then left).
    #[arg(long)]
    hand: Option<String>,
    /// Trained model, or `random` (the ablation); a missing file is an error (`--optimizer` uses the optimizer instead).
    #[arg(long, default_value = "assets/models/sgap.safetensors")]
    model: PathBuf,
    /// Use the grasp synthesis optimizer instead of the model.
    #[arg(long)]
    optimizer: bool,
    #[arg(long, default_value_t = 10)]
    candidates: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the humanoid holding the object as a GLB.
    #[arg(long)]
    glb: Option<PathBuf>,
    /// Write a picture of the chosen pose (side and top view, the gripping hand magnified).
    #[arg(long)]
    png: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

pub fn grasp(args: GraspArgs) -> Result<(), String> {
    use bevy::math::Vec3;
    use bevy_hosig::eval::cases::nav_scene;
    use bevy_hosig::grasp::body::BodyModel;
    use bevy_hosig::grasp::select::{GraspRequest, grasp_glb, grasp_pose};
    use bevy_hosig::grasp::{GraspObject, ObjectPose};
    use bevy_hosig::nav::StandingFloor;
    use bevy_hosig::scene::gltf_load::load_gltf;
    use bevy_hosig::scene::points::{PointCloudConfig, sample_object};
    use bevy_hosig::scene::sdf::{SceneSdf, SdfGrid};
    use bevy_hosig::scene::{Aabb, ObjectId};
    use bevy_hosig::skeleton::Hand;

    // Ten candidates are too small a batch for threaded matmuls (see benches/grasp.rs).
    crate::single_threaded_candle();
    let hand = match args.hand.as_deref() {
        None => None,
        Some("left") => Some(Hand::Left),
        Some("right") => Some(Hand::Right),
        Some(other) => return Err(format!("--hand {other}: expected left or right")),
    };
    let object = GraspObject::new(&args.object).map_err(|e| e.to_string())?;
    // The navigation map says where a stance can stand (any free floor of the level).
    let nav = nav_scene(load_gltf(&args.scene).map_err(|e| e.to_string())?).map_err(|e| e.to_string())?;
    let scene = nav.scene();
    let floor = scene.metadata.as_ref().map_or(scene.bounds().min.y, |m| m.floor_height);
    // The object itself, when the scene holds it.
    let target: Option<ObjectId> = scene.object_ids().find(|id| {
        scene.object(*id).is_ok_and(|o| o.movable && o.transform.translation.distance(args.at.into()) < 0.1)
    });
    let others: Vec<ObjectId> = scene.object_ids().filter(|id| Some(*id) != target).collect();
    let env = SceneSdf::for_objects(scene, &others).map_err(|e| e.to_string())?;
    let context = Aabb::new(
        args.at - Vec3::new(1.3, args.at.y - floor, 1.3),
        args.at + Vec3::new(1.3, floor + 2.0 - args.at.y, 1.3),
    );
    let grid = SdfGrid::new(&env, context, 0.02, 0.3).map_err(|e| e.to_string())?;
    let full = SceneSdf::new(scene).map_err(|e| e.to_string())?;
    let mut cloud = Vec::new();
    for id in &others {
        // Only pieces near the object reach into the context box.
        if scene.object_bounds(*id).is_ok_and(|b| !b.is_empty() && b.distance(args.at) < 1.2) {
            let points =
                sample_object(scene, Some(&full), *id, &PointCloudConfig::default()).map_err(|e| e.to_string())?;
            cloud.extend(points.positions);
        }
    }
    let pose = ObjectPose::new(args.at, args.yaw.to_radians());
    let req = GraspRequest {
        object: &object,
        pose,
        scene: &grid,
        scene_points: &cloud,
        floor,
        hand,
        candidates: args.candidates,
        seed: args.seed,
        standing: &StandingFloor::anywhere(nav.map()),
    };
    let body = BodyModel::canonical();
    let model = if args.optimizer {
        None
    } else if args.model.is_file() || crate::models::is_random(&args.model) {
        Some(crate::models::load_sgap(&args.model)?)
    } else {
        return Err(format!(
            "{}: no such model file (train one with `hosig train sgap`, or pass --optimizer)",
            args.model.display()
        ));
    };
    let (outcome, method) = grasp_pose(model.as_ref(), body, &req).map_err(|e| e.to_string())?;
    if let Some(path) = &args.glb {
        let bytes = grasp_glb(&outcome.pose, &object, &pose).map_err(|e| e.to_string())?;
        std::fs::write(path, bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = &args.png {
        write_grasp_png(&outcome.pose, outcome.hand, &object, &pose, &args.object, path)?;
    }
    if args.json {
        let value = serde_json::json!({
            "anchors": outcome.anchors,
            "candidates": outcome.candidates,
            "chosen": outcome.chosen,
            "scene_penetration": outcome.scene_penetration,
            "contact": outcome.contact,
            "grasp_ms": outcome.grasp_ms,
            "method": method,
            "hand": outcome.hand,
            "object_penetration": outcome.fingers.object_penetration,
            "scores": outcome.scores,
        });
        println!("{value}");
    } else {
        println!(
            "{method:?}: {:?} hand, candidate {} of {}, scene penetration {:.4} m, contact {}, {:.1} ms; pelvis {:?}, wrist {:?}",
            outcome.hand,
            outcome.chosen,
            outcome.candidates,
            outcome.scene_penetration,
            outcome.contact,
            outcome.grasp_ms,
            outcome.anchors.pelvis,
            outcome.anchors.wrist
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct GraspEvalArgs {
    /// Trained model, or `random` (the ablation); without it the optimizer is evaluated (the upper reference).
    #[arg(long)]
    model: Option<PathBuf>,
    /// First evaluation seed (>= 100000).
    #[arg(long, default_value_t = 100_000)]
    first_seed: u64,
    /// Number of evaluation scenes (each gives a bottle, a cup and a mouse case).
    #[arg(long, default_value_t = 10)]
    scenes: u64,
    #[arg(long, default_value_t = 10)]
    candidates: usize,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn grasp_eval(args: GraspEvalArgs) -> Result<(), String> {
    use bevy_hosig::grasp::eval::{evaluate, scene_cases};
    if !bevy_hosig::scene::is_evaluation_seed(args.first_seed) {
        return Err(format!("--first-seed {}: evaluation uses seeds from 100000 on", args.first_seed));
    }
    let mut cases = Vec::new();
    for seed in args.first_seed..args.first_seed + args.scenes {
        cases.extend(scene_cases(seed, &["bottle", "cup", "mouse"]).map_err(|e| e.to_string())?);
    }
    let model = args.model.as_deref().map(crate::models::load_sgap).transpose()?;
    let report = evaluate(model.as_ref(), &cases, args.candidates).map_err(|e| e.to_string())?;
    if args.json {
        println!("{}", serde_json::to_string(&report).map_err(|e| e.to_string())?);
    } else {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
    }
    Ok(())
}

/// The chosen pose as a one-pose contact sheet: side and top view with the object, the gripping hand
/// magnified.
fn write_grasp_png(
    pose: &bevy_hosig::skeleton::Pose,
    hand: bevy_hosig::skeleton::Hand,
    object: &bevy_hosig::grasp::GraspObject,
    object_pose: &bevy_hosig::grasp::ObjectPose,
    kind: &str,
    path: &std::path::Path,
) -> Result<(), String> {
    use bevy::math::Quat;
    use bevy_hosig::corpus::preview::{SheetOptions, render_contact_sheet};
    use bevy_hosig::corpus::{CorpusClip, GraspEvent};
    use bevy_hosig::motion::ObjectTrack;
    use bevy_hosig::motion::{ActionLabel, MotionClip};

    let mut clip = CorpusClip::synthetic(MotionClip::from_poses(
        format!("grasp {kind}"),
        std::slice::from_ref(pose),
        ActionLabel::Grasp,
    ));
    clip.object = Some(ObjectTrack {
        kind: kind.to_string(),
        size: object.size,
        positions: vec![object_pose.position],
        rotations: vec![Quat::from_rotation_y(object_pose.yaw)],
    });
    clip.grasps = vec![GraspEvent { hand, grasp_frame: 0, release_frame: 1 }];
    let sheet = render_contact_sheet(
        &clip,
        &SheetOptions { poses: 1, pixels_per_metre: 200.0, hand_inset: true, trajectory: false },
    );
    sheet.save(path).map_err(|e| format!("{}: {e}", path.display()))
}
