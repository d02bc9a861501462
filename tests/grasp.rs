//! Integration tests of the grasp module (SGAP): the data set builder is deterministic whatever the
//! thread count, a briefly trained model ships and loads, selection keeps its rules on a held-out
//! evaluation scene, the optimizer grasps there, infeasible requests are typed errors, the GLB
//! of the chosen pose is valid glTF, and the shipped model's own candidates (before refinement)
//! beat random weights of the same shapes.

use std::path::PathBuf;

use bevy::math::{Vec2, Vec3};
use bevy_hosig::grasp::dataset::{DatasetConfig, GraspDataset, build_dataset};
use bevy_hosig::grasp::eval::scene_cases;
use bevy_hosig::grasp::features::RECORD_LEN;
use bevy_hosig::grasp::optimizer::FnField;
use bevy_hosig::grasp::select::{
    GraspMethod, GraspRequest, RawCandidate, evaluate_candidates, grasp_glb, grasp_pose, grasp_with_model, precheck,
};
use bevy_hosig::grasp::{AnyFloor, BodyModel, GraspError, GraspObject, ObjectPose, SgapModel, StandingArea};
use bevy_hosig::grasp::{
    cvae::SgapConfig,
    train::{TrainOptions, train},
};
use bevy_hosig::nn::ModelFileError;
use bevy_hosig::skeleton::Hand;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hosig_grasp_it_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn small_dataset(dir: &std::path::Path, samples: usize, workers: usize) -> GraspDataset {
    let config = DatasetConfig { samples, workers, first_seed: 40, ..DatasetConfig::default() };
    let manifest = build_dataset(dir, &config, false).expect("data set");
    assert_eq!(manifest.count, samples);
    GraspDataset::load(dir).expect("loads")
}

#[test]
fn dataset_is_deterministic_across_worker_counts() {
    let (a, b) = (temp("det_a"), temp("det_b"));
    let one = small_dataset(&a, 12, 1);
    let two = small_dataset(&b, 12, 2);
    assert_eq!(one.records.len(), 12 * RECORD_LEN);
    assert_eq!(one.records, two.records, "the same records whatever the thread count");
    let infos = std::fs::read_to_string(a.join("samples.jsonl")).unwrap();
    for line in infos.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(v["seed"].as_u64().unwrap() < 100_000, "training seeds only");
        assert_eq!(v["contact"], true);
        assert!(v["scene_penetration"].as_f64().unwrap() <= 0.01);
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn a_trained_model_ships_loads_and_selects_by_its_rules() {
    let data = temp("train_data");
    small_dataset(&data, 16, 2);
    let out_dir = temp("train_out");
    let out = out_dir.join("sgap.safetensors");
    let config = SgapConfig { steps: 4, batch: 8, ..SgapConfig::default() };
    let options = TrainOptions {
        data: data.clone(),
        out: out.clone(),
        checkpoints: out_dir.join("ckpt"),
        resume: false,
        max_seconds: 120.0,
        log_every: 2,
        checkpoint_every: 2,
        quiet: true,
    };
    let report = train(&config, &options).expect("trains");
    assert_eq!(report.steps, 4);
    assert!(report.validation_loss.is_finite());
    assert!(std::fs::metadata(&out).unwrap().len() < 10 * 1024 * 1024, "ships under 10 MB");
    assert!(out_dir.join("ckpt/loss.png").is_file() && out_dir.join("ckpt/loss.csv").is_file());
    // Resuming continues from step 4.
    let more = TrainOptions { resume: true, ..options.clone() };
    let resumed = train(&SgapConfig { steps: 6, ..config.clone() }, &more).expect("resumes");
    assert_eq!(resumed.steps, 6);

    let model = SgapModel::load(&out).expect("loads");
    assert_eq!(model.config.latent, 16);
    // A config naming another model is a typed error naming the file.
    let wrong = out_dir.join("wrong.safetensors");
    std::fs::copy(&out, &wrong).unwrap();
    let text = std::fs::read_to_string(out_dir.join("sgap.json")).unwrap().replace("\"sgap\"", "\"scomogen\"");
    std::fs::write(out_dir.join("wrong.json"), text).unwrap();
    match SgapModel::load(&wrong) {
        Err(GraspError::Model(ModelFileError::WrongModel { path, .. })) => assert!(path.ends_with("wrong.json")),
        other => panic!("{other:?}"),
    }

    let body = BodyModel::canonical();
    let case = scene_cases(100_000, &["bottle"]).expect("evaluation scene").remove(0);
    let object = GraspObject::new(&case.kind).unwrap();
    let req = case.request(&object, 10, 3);
    match grasp_with_model(&model, body, &req) {
        Ok(outcome) => {
            assert_eq!(outcome.candidates, 10);
            assert!(outcome.chosen < 10);
            assert!(outcome.contact && outcome.fingers.holds());
            assert!(outcome.scene_penetration <= 0.01);
            assert_eq!(outcome.anchors.fingers_6d.len(), 15);
            // Nothing ranked before the chosen candidate held the object.
            for s in &outcome.scores {
                assert_ne!(s.contact, Some(true).filter(|_| s.scene_penetration < outcome.scene_penetration - 1e-3));
            }
        }
        Err(e) => assert!(
            matches!(e, GraspError::Collides { .. } | GraspError::NoContact(_) | GraspError::OutOfReach(_)),
            "{e}"
        ),
    }
    // With the optimizer as fallback a grasp is found on this case.
    let (outcome, method) = grasp_pose(Some(&model), body, &req).expect("a grasp");
    assert!(outcome.contact, "{method:?}");
    assert!(outcome.scene_penetration <= 0.01 || method == GraspMethod::Sgap);
    let glb = grasp_glb(&outcome.pose, &object, &case.pose).expect("glb");
    let gltf = gltf::Gltf::from_slice(&glb).expect("valid glTF");
    assert_eq!(gltf.animations().count(), 1);
    assert!(gltf.nodes().any(|n| n.name() == Some("object:bottle")));
    let _ = std::fs::remove_dir_all(&data);
    let _ = std::fs::remove_dir_all(&out_dir);
}

#[test]
fn infeasible_requests_are_typed_errors() {
    let object = GraspObject::new("cup").unwrap();
    // Behind glass: a closed box holds the object.
    let glass = FnField(|p: Vec3| {
        let q = (p - Vec3::new(0.0, 1.0, 0.0)).abs() - Vec3::splat(0.4);
        q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
    });
    let req = |pose, scene| GraspRequest {
        object: &object,
        pose,
        scene,
        scene_points: &[],
        floor: 0.0,
        hand: None,
        candidates: 10,
        seed: 1,
        standing: &AnyFloor,
    };
    let inside = ObjectPose::new(Vec3::new(0.0, 0.9, 0.0), 0.0);
    assert!(matches!(precheck(&req(inside, &glass)), Err(GraspError::Enclosed(_))));
    let open = FnField(|p: Vec3| p.y + 0.05);
    let high = ObjectPose::new(Vec3::new(0.0, 2.5, 0.0), 0.0);
    assert!(matches!(precheck(&req(high, &open)), Err(GraspError::OutOfReach(_))));
    let body = BodyModel::canonical();
    assert!(matches!(grasp_pose(None, body, &req(inside, &glass)), Err(GraspError::Enclosed(_))));
    assert!(matches!(GraspObject::new("piano"), Err(GraspError::UnknownObject(_))));
}

/// The shipped model (assets/models/sgap.safetensors) on two held-out evaluation scenes: most cases
/// get a held, collision-free grasp from the model alone, and every failure is a typed reason.
#[test]
fn the_shipped_model_grasps_held_out_cases() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models/sgap.safetensors");
    let model = SgapModel::load(&path).expect("the shipped SGAP model loads");
    let body = BodyModel::canonical();
    let mut held = 0;
    let mut cases = 0;
    for seed in [100_003u64, 100_004] {
        for case in scene_cases(seed, &["bottle", "cup", "mouse"]).expect("evaluation cases") {
            cases += 1;
            let object = GraspObject::new(&case.kind).unwrap();
            let req = case.request(&object, 10, 1);
            match grasp_with_model(&model, body, &req) {
                Ok(outcome) => {
                    assert!(outcome.contact && outcome.scene_penetration <= 0.01, "{}: {outcome:?}", case.kind);
                    held += 1;
                }
                Err(e) => assert!(
                    matches!(e, GraspError::Collides { .. } | GraspError::NoContact(_) | GraspError::OutOfReach(_)),
                    "{e}"
                ),
            }
        }
    }
    assert!(held * 3 >= cases * 2, "the model alone held {held} of {cases} cases");
}

/// Nowhere to stand (a level whose map has no floor near the object): both the model and the
/// optimizer answer NoStandingRoom instead of a grasp the character could never walk to.
#[test]
fn grasps_stand_only_where_the_standing_area_allows() {
    struct Nowhere;
    impl StandingArea for Nowhere {
        fn can_stand(&self, _: Vec2) -> bool {
            false
        }
    }
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models/sgap.safetensors");
    let model = SgapModel::load(&path).expect("the shipped SGAP model loads");
    let body = BodyModel::canonical();
    let case = scene_cases(100_003, &["bottle"]).expect("evaluation cases").remove(0);
    let object = GraspObject::new(&case.kind).unwrap();
    let mut req = case.request(&object, 10, 1);
    assert!(grasp_with_model(&model, body, &req).is_ok(), "the case is graspable where anyone may stand");
    req.standing = &Nowhere;
    let sgap = grasp_with_model(&model, body, &req).unwrap_err();
    assert!(matches!(sgap, GraspError::NoStandingRoom(_)), "{sgap}");
    let optimizer = grasp_pose(None, body, &req).unwrap_err();
    assert!(matches!(optimizer, GraspError::NoStandingRoom(_)), "{optimizer}");
}

/// The raw candidates (decoded poses, before refinement) of `model` on the held-out cases of
/// `seeds`, as `grasp-eval` samples them (10 per case, sampling seed 1000 + case index).
fn raw_candidates(model: &SgapModel, seeds: std::ops::Range<u64>) -> Vec<RawCandidate> {
    let body = BodyModel::canonical();
    let mut out = Vec::new();
    let mut k = 0;
    for seed in seeds {
        for case in scene_cases(seed, &["bottle", "cup", "mouse"]).expect("evaluation cases") {
            let object = GraspObject::new(&case.kind).unwrap();
            let req = case.request(&object, 10, 1000 + k);
            k += 1;
            out.extend(
                evaluate_candidates(model, body, &req, Hand::Right).expect("candidates").into_iter().map(|c| c.raw),
            );
        }
    }
    out
}

/// (median wrist distance to its target in metres, share within 3 cm, contact rate).
fn raw_summary(candidates: &[RawCandidate]) -> (f32, f64, f64) {
    let mut d: Vec<f32> = candidates.iter().map(|c| c.wrist_distance).collect();
    d.sort_by(f32::total_cmp);
    let n = candidates.len() as f64;
    let near = candidates.iter().filter(|c| c.wrist_distance <= 0.03).count() as f64 / n;
    let contact = candidates.iter().filter(|c| c.contact).count() as f64 / n;
    (d[d.len() / 2], near, contact)
}

/// SGAP must earn its place: refinement and selection (and the optimizer fallback) can make good
/// grasps out of poor proposals, so the learning shows only in the network's own candidates. On
/// held-out cases the shipped model's decoded wrists land near their targets and some hold the
/// object with the fingers closed where they are; random weights of the same shapes
/// ([`SgapModel::load_random`], the `--model random` ablation) put them far off and never hold.
#[test]
fn the_shipped_models_raw_candidates_beat_random_weights() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models/sgap.safetensors");
    let shipped = SgapModel::load(&path).expect("the shipped SGAP model loads");
    // The seed `hosig grasp-eval --model random` uses (src/bin/hosig/models.rs).
    let random = SgapModel::load_random(&path, 0x5EED_0016).expect("random weights of the same shapes");
    let seeds = 100_000..100_005;
    let trained = raw_candidates(&shipped, seeds.clone());
    let noise = raw_candidates(&random, seeds);
    assert_eq!(trained.len(), noise.len());
    let (t_median, t_near, t_contact) = raw_summary(&trained);
    let (r_median, r_near, r_contact) = raw_summary(&noise);
    println!(
        "raw candidates ({}): shipped median wrist {t_median:.4} m, within 3 cm {t_near:.3}, contact {t_contact:.3}; \
         random median wrist {r_median:.4} m, within 3 cm {r_near:.3}, contact {r_contact:.3}",
        trained.len()
    );
    // Measured (15 cases, 150 candidates each): shipped 0.141 m, 0.24 within 3 cm, contact 0.187;
    // random 0.634 m, 0.00, 0.000. The bounds leave about half of each gap as margin.
    assert!(t_median < 0.5 * r_median, "shipped median wrist {t_median} m against random {r_median} m");
    assert!(t_near >= r_near + 0.1, "shipped within 3 cm {t_near} against random {r_near}");
    assert!(t_contact >= r_contact + 0.08, "shipped contact {t_contact} against random {r_contact}");
}
