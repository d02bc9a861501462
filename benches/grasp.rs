//! Grasp benchmarks (criterion, release): 10 SGAP candidates + refinement + automatic selection
//! for a bottle and a cup on a held-out evaluation apartment, against a 2 cm SDF grid of the scene
//! (warmed once); and the exact optimizer for comparison.
//!
//! The model is `$SGAP_MODEL` or `assets/models/sgap.safetensors` when it is there, else an untrained decoder of the
//! same size (the time does not depend on the weights, only the chosen candidate does).

use std::hint::black_box;
use std::path::Path;

use bevy::math::Vec3;
use bevy_hosig::grasp::eval::scene_cases;
use bevy_hosig::grasp::features::{ENCODER_DIM, GraspCondition};
use bevy_hosig::grasp::select::{GraspRequest, grasp_with_model, grasp_with_optimizer, select_candidates};
use bevy_hosig::grasp::{AnyFloor, BodyModel, GraspObject, OptimizerConfig, SgapModel};
use bevy_hosig::grasp::{
    cvae::{SgapConfig, SgapStats},
    train::SgapTrainer,
};
use bevy_hosig::scene::Aabb;
use bevy_hosig::scene::sdf::SdfGrid;
use bevy_hosig::skeleton::Hand;
use candle_core::Device;
use criterion::{Criterion, criterion_group, criterion_main};

fn model() -> SgapModel {
    // SGAP_MODEL names another model file (a training run's output).
    let path = std::env::var("SGAP_MODEL").unwrap_or_else(|_| "assets/models/sgap.safetensors".into());
    let shipped = Path::new(&path);
    if shipped.is_file()
        && let Ok(m) = SgapModel::load(shipped)
    {
        return m;
    }
    let stats = SgapStats { input_mean: vec![0.0; ENCODER_DIM], input_std: vec![1.0; ENCODER_DIM] };
    let trainer = SgapTrainer::new(&SgapConfig::default(), stats, &Device::Cpu).expect("model");
    SgapModel::from_decoder(trainer.decoder)
}

fn bench_selection(c: &mut Criterion) {
    // A batch of 10 is too small to share among threads: on this 2-core machine candle's threaded
    // matmul spends more time synchronizing than computing (decoder 2.4 ms threaded, 0.8 ms not).
    // SAFETY: no other thread exists yet.
    unsafe { bevy_hosig::single_threaded_candle() };
    let model = model();
    let body = BodyModel::canonical();
    let cases = scene_cases(100_001, &["bottle", "cup"]).expect("evaluation scene");
    for case in &cases {
        let object = GraspObject::new(&case.kind).unwrap();
        let p = case.pose.position;
        let context =
            Aabb::new(Vec3::new(p.x - 1.3, case.floor, p.z - 1.3), Vec3::new(p.x + 1.3, case.floor + 2.0, p.z + 1.3));
        let grid = SdfGrid::new(&case.env, context, 0.02, 0.3).expect("grid");
        let req = GraspRequest {
            object: &object,
            pose: case.pose,
            scene: &grid,
            scene_points: &case.cloud,
            floor: case.floor,
            hand: None,
            candidates: 10,
            seed: 7,
            standing: &AnyFloor,
        };
        // Warm the grid's bricks around every candidate and report what is chosen.
        match grasp_with_model(&model, body, &req) {
            Ok(o) => println!(
                "{}: chose {} of {} ({:?} hand), penetration {:.4}, contact {}",
                case.kind, o.chosen, o.candidates, o.hand, o.scene_penetration, o.contact
            ),
            Err(e) => println!("{}: {e}", case.kind),
        }
        // Where the time goes: the condition (both BPS), the decoder, the rest (refine + select).
        let t = std::time::Instant::now();
        let condition = GraspCondition::new(&object, &case.pose, &case.cloud, case.floor, Hand::Right);
        let t_condition = t.elapsed();
        let t = std::time::Instant::now();
        let _ = model.sample(&condition, 10, 7);
        println!(
            "{}: condition {:?}, decoder {:?}, cloud {} points",
            case.kind,
            t_condition,
            t.elapsed(),
            case.cloud.len()
        );
        for hand in [Hand::Right, Hand::Left] {
            let condition = GraspCondition::new(&object, &case.pose, &case.cloud, case.floor, hand);
            c.bench_function(
                &format!("sgap 10 candidates + selection, condition ready ({}, {hand:?})", case.kind),
                |b| b.iter(|| black_box(select_candidates(&model, body, black_box(&req), &condition).is_ok())),
            );
        }
        c.bench_function(&format!("sgap decoder, 10 candidates ({})", case.kind), |b| {
            b.iter(|| black_box(model.sample(&condition, 10, 7).is_ok()))
        });
        c.bench_function(&format!("sgap condition (object + scene BPS) ({})", case.kind), |b| {
            b.iter(|| black_box(GraspCondition::new(&object, &case.pose, &case.cloud, case.floor, Hand::Right)))
        });
        c.bench_function(&format!("sgap full request, both hands if needed ({})", case.kind), |b| {
            b.iter(|| black_box(grasp_with_model(&model, body, black_box(&req)).is_ok()))
        });
        let mut group = c.benchmark_group("optimizer");
        group.sample_size(10);
        group.bench_function(format!("optimizer, 24 approaches ({})", case.kind), |b| {
            b.iter(|| black_box(grasp_with_optimizer(body, black_box(&req), &OptimizerConfig::default()).is_ok()))
        });
        group.finish();
    }
}

criterion_group!(benches, bench_selection);
criterion_main!(benches);
