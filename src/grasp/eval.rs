//! Held-out evaluation (like the paper's Table 2): cases from evaluation-seed apartments, every
//! candidate refined and gripped, scene penetration and hand-object contact counted for all
//! candidates and for the chosen ones.

use bevy::math::Vec3;
use serde::Serialize;

use super::GraspError;
use super::body::BodyModel;
use super::object::{GraspObject, ObjectPose};
use super::optimizer::AnyFloor;
use super::optimizer::OptimizerConfig;
use super::select::{GraspRequest, SgapModel, evaluate_candidates, grasp_pose, grasp_with_model, grasp_with_optimizer};
use crate::procedural::{ApartmentConfig, generate_apartment};
use crate::scene::TriangleScene;
use crate::scene::points::{PointCloudConfig, sample_object};
use crate::scene::sdf::SceneSdf;

/// One grasp problem taken from a generated apartment.
pub struct GraspCase {
    /// Seed of the evaluation apartment the case comes from.
    pub seed: u64,
    /// Object kind to grasp; it stands where the apartment has a small object, of this kind when there is one.
    pub kind: String,
    /// The object's pose: its placement's position (world, metres) and yaw.
    pub pose: ObjectPose,
    /// Floor height of the apartment (world y, metres).
    pub floor: f32,
    /// The scene without the object.
    pub env: SceneSdf,
    /// Its point sample near the object.
    pub cloud: Vec<Vec3>,
}

impl GraspCase {
    /// The request for this case: either hand, `candidates` candidates, sampling seed `seed`.
    pub fn request<'a>(&'a self, object: &'a GraspObject, candidates: usize, seed: u64) -> GraspRequest<'a> {
        GraspRequest {
            object,
            pose: self.pose,
            scene: &self.env,
            scene_points: &self.cloud,
            floor: self.floor,
            hand: None,
            candidates,
            seed,
            standing: &AnyFloor,
        }
    }
}

/// For each kind, the first object on a 0.4-1.3 m surface of the apartment `seed`; a kind the
/// apartment lacks takes the place of another small object (the next one not used yet).
pub fn scene_cases(seed: u64, kinds: &[&str]) -> Result<Vec<GraspCase>, GraspError> {
    let apartment = generate_apartment(seed, &ApartmentConfig::default())?;
    let scene: TriangleScene = apartment.to_scene()?;
    let floor = apartment.metadata.floor_height;
    let full = SceneSdf::new(&scene)?;
    let usable: Vec<_> = apartment
        .metadata
        .objects
        .iter()
        .filter(|o| (0.4..=1.3).contains(&(o.position[1] - floor)) && scene.find_object(&o.node).is_some())
        .collect();
    let mut used = vec![false; usable.len()];
    let mut cases = Vec::new();
    for kind in kinds {
        let pick =
            usable.iter().position(|o| o.kind == *kind).filter(|&i| !used[i]).or_else(|| used.iter().position(|u| !u));
        let Some(i) = pick else { continue };
        used[i] = true;
        let placement = usable[i];
        let Some(target) = scene.find_object(&placement.node) else { continue };
        let others = super::dataset::other_objects(&scene, target);
        let env = SceneSdf::for_objects(&scene, &others)?;
        let p = Vec3::from_array(placement.position);
        let mut cloud = Vec::new();
        for id in others {
            if scene.object_bounds(id).is_ok_and(|b| !b.is_empty() && b.distance(p) < 1.2) {
                let config = PointCloudConfig { seed, ..PointCloudConfig::default() };
                cloud.extend(sample_object(&scene, Some(&full), id, &config)?.positions);
            }
        }
        cases.push(GraspCase {
            seed,
            kind: kind.to_string(),
            pose: ObjectPose::new(p, placement.yaw_deg.to_radians()),
            floor,
            env,
            cloud,
        });
    }
    Ok(cases)
}

/// Counts over a set of trials.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TrialStats {
    /// Number of trials counted.
    pub trials: usize,
    /// Share of trials with summed interior depth above 1 mm.
    pub penetration_rate: f64,
    /// Mean summed interior depth of the checked body vertices in the scene (metres).
    pub penetration_mean: f64,
    /// Largest summed interior depth over the trials (metres).
    pub penetration_max: f64,
    /// Share of trials whose fingers hold the object.
    pub contact_rate: f64,
    /// Mean depth of the deepest finger or palm point inside the object (metres).
    pub object_penetration_mean: f64,
    /// Largest such depth over the trials (metres).
    pub object_penetration_max: f64,
}

fn stats(trials: &[(f32, bool, f32)]) -> TrialStats {
    let n = trials.len().max(1) as f64;
    TrialStats {
        trials: trials.len(),
        penetration_rate: trials.iter().filter(|t| t.0 > 1e-3).count() as f64 / n,
        penetration_mean: trials.iter().map(|t| t.0 as f64).sum::<f64>() / n,
        penetration_max: trials.iter().map(|t| t.0 as f64).fold(0.0, f64::max),
        contact_rate: trials.iter().filter(|t| t.1).count() as f64 / n,
        object_penetration_mean: trials.iter().map(|t| t.2 as f64).sum::<f64>() / n,
        object_penetration_max: trials.iter().map(|t| t.2 as f64).fold(0.0, f64::max),
    }
}

/// An evaluation over cases.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EvalReport {
    /// Number of cases evaluated.
    pub cases: usize,
    /// Every candidate of every case (refined and gripped).
    pub all_candidates: TrialStats,
    /// The automatically chosen candidate of every case (a failed case counts as no contact).
    pub chosen: TrialStats,
    /// The chosen grasp when the optimizer steps in for the model's failures (equal to `chosen`
    /// when evaluating the optimizer).
    pub with_fallback: TrialStats,
    /// Cases where selection returned an error, by reason.
    pub failures: Vec<String>,
    /// Mean time of a successful grasp selection (milliseconds; 0 when none succeeded).
    pub mean_grasp_ms: f64,
}

/// Evaluates the model (or, with `model == None`, the optimizer) on `cases`.
pub fn evaluate(model: Option<&SgapModel>, cases: &[GraspCase], candidates: usize) -> Result<EvalReport, GraspError> {
    let body = BodyModel::canonical();
    let mut all = Vec::new();
    let mut chosen = Vec::new();
    let mut failures = Vec::new();
    let mut fallback = Vec::new();
    let mut ms = 0.0;
    for (k, case) in cases.iter().enumerate() {
        let object = GraspObject::new(&case.kind)?;
        let req = case.request(&object, candidates, 1000 + k as u64);
        let outcome = match model {
            Some(m) => {
                if let Ok(c) = evaluate_candidates(m, body, &req, crate::skeleton::Hand::Right) {
                    all.extend(c.iter().map(|c| (c.scene_penetration, c.contact, c.object_penetration)));
                }
                match grasp_pose(Some(m), body, &req) {
                    Ok((o, _)) => fallback.push((o.scene_penetration, o.contact, o.fingers.object_penetration)),
                    Err(_) => fallback.push((0.0, false, 0.0)),
                }
                grasp_with_model(m, body, &req)
            }
            None => grasp_with_optimizer(body, &req, &OptimizerConfig::default()),
        };
        match outcome {
            Ok(o) => {
                ms += o.grasp_ms;
                chosen.push((o.scene_penetration, o.contact, o.fingers.object_penetration));
            }
            Err(e) => {
                failures.push(format!("seed {} {}: {e}", case.seed, case.kind));
                chosen.push((0.0, false, 0.0));
            }
        }
    }
    let succeeded = cases.len() - failures.len();
    Ok(EvalReport {
        cases: cases.len(),
        all_candidates: stats(&all),
        with_fallback: stats(if model.is_some() { &fallback } else { &chosen }),
        chosen: stats(&chosen),
        failures,
        mean_grasp_ms: if succeeded > 0 { ms / succeeded as f64 } else { 0.0 },
    })
}
