//! Held-out evaluation (like the paper's Table 2): cases from evaluation-seed apartments, every
//! candidate refined and gripped, scene penetration, wrist distance to its target and hand-object
//! contact counted for all candidates and for the chosen ones, and for the network's raw
//! candidates before refinement (so that what the cVAE itself earns is visible, not only what
//! refinement and selection make of it).

use bevy::math::Vec3;
use serde::Serialize;

use super::GraspError;
use super::body::BodyModel;
use super::object::{GraspObject, ObjectPose};
use super::optimizer::AnyFloor;
use super::optimizer::OptimizerConfig;
use super::select::{
    GraspMethod, GraspOutcome, GraspRequest, SgapModel, evaluate_candidates, grasp_pose, grasp_with_model,
    grasp_with_optimizer,
};
use crate::procedural::{ApartmentConfig, generate_apartment};
use crate::scene::TriangleScene;
use crate::scene::points::{PointCloudConfig, sample_object};
use crate::scene::sdf::SceneSdf;
use crate::skeleton::Hand;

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
    /// Mean distance of the wrist from its target (metres), over the trials with a pose (a failed
    /// case has none); absent when no trial has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrist_distance_mean: Option<f64>,
    /// Median of the same distances (metres): robust to the few candidates the network throws far off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrist_distance_median: Option<f64>,
    /// Share of the same trials whose wrist is within 3 cm of its target (the bound above which
    /// selection does not grip a refined candidate).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrist_within_3cm_rate: Option<f64>,
}

/// One trial as the statistics count it.
#[derive(Clone, Copy, Debug)]
struct Trial {
    scene_penetration: f32,
    contact: bool,
    object_penetration: f32,
    /// `None` for a failed case (no pose to measure).
    wrist: Option<f32>,
}

impl Trial {
    /// A case without a grasp: no penetration, no contact, no wrist.
    const FAILED: Trial = Trial { scene_penetration: 0.0, contact: false, object_penetration: 0.0, wrist: None };

    fn of_outcome(o: &GraspOutcome) -> Self {
        Trial {
            scene_penetration: o.scene_penetration,
            contact: o.contact,
            object_penetration: o.fingers.object_penetration,
            wrist: Some(o.wrist_error),
        }
    }
}

fn stats(trials: &[Trial]) -> TrialStats {
    let n = trials.len().max(1) as f64;
    // A fold from +0.0, not `sum` (which starts at -0.0): an empty block reads 0.0, not -0.0, in the JSON.
    let mean = |value: fn(&Trial) -> f32| trials.iter().map(|t| value(t) as f64).fold(0.0, |a, b| a + b) / n;
    // A non-finite distance (a diverged decode) sorts last and counts as a miss, never as a hit.
    let mut wrists: Vec<f64> = trials.iter().filter_map(|t| t.wrist).map(f64::from).collect();
    wrists.sort_by(f64::total_cmp);
    let m = wrists.len() as f64;
    let (wrist_mean, wrist_median, wrist_near) = if wrists.is_empty() {
        (None, None, None)
    } else {
        let mid = wrists.len() / 2;
        let median = if wrists.len() % 2 == 1 { wrists[mid] } else { 0.5 * (wrists[mid - 1] + wrists[mid]) };
        (
            Some(wrists.iter().fold(0.0, |a, b| a + b) / m),
            Some(median),
            Some(wrists.iter().filter(|w| **w <= 0.03).count() as f64 / m),
        )
    };
    TrialStats {
        trials: trials.len(),
        penetration_rate: trials.iter().filter(|t| t.scene_penetration > 1e-3).count() as f64 / n,
        penetration_mean: mean(|t| t.scene_penetration),
        penetration_max: trials.iter().map(|t| t.scene_penetration as f64).fold(0.0, f64::max),
        contact_rate: trials.iter().filter(|t| t.contact).count() as f64 / n,
        object_penetration_mean: mean(|t| t.object_penetration),
        object_penetration_max: trials.iter().map(|t| t.object_penetration as f64).fold(0.0, f64::max),
        wrist_distance_mean: wrist_mean,
        wrist_distance_median: wrist_median,
        wrist_within_3cm_rate: wrist_near,
    }
}

/// An evaluation over cases.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EvalReport {
    /// Number of cases evaluated.
    pub cases: usize,
    /// Every candidate of every case as the network decoded it, before refinement (fingers closed
    /// where the decoded wrist is): what the cVAE itself proposes. Empty when evaluating the optimizer.
    pub raw_candidates: TrialStats,
    /// Every candidate of every case (refined and gripped).
    pub all_candidates: TrialStats,
    /// The automatically chosen candidate of every case (a failed case counts as no contact).
    pub chosen: TrialStats,
    /// The chosen grasp when the optimizer steps in for the model's failures (equal to `chosen`
    /// when evaluating the optimizer).
    pub with_fallback: TrialStats,
    /// Share of cases where the model found no grasp and the optimizer answered with one in
    /// `with_fallback` (0 when evaluating the optimizer: there is no model to fall back from).
    pub fallback_rate: f64,
    /// Cases where selection returned an error, by reason.
    pub failures: Vec<String>,
    /// Mean time of a successful grasp selection (milliseconds; 0 when none succeeded).
    pub mean_grasp_ms: f64,
}

/// Evaluates the model (or, with `model == None`, the optimizer) on `cases`.
pub fn evaluate(model: Option<&SgapModel>, cases: &[GraspCase], candidates: usize) -> Result<EvalReport, GraspError> {
    let body = BodyModel::canonical();
    let mut raw = Vec::new();
    let mut all = Vec::new();
    let mut chosen = Vec::new();
    let mut failures = Vec::new();
    let mut fallback = Vec::new();
    let mut fell_back = 0;
    let mut ms = 0.0;
    for (k, case) in cases.iter().enumerate() {
        let object = GraspObject::new(&case.kind)?;
        let req = case.request(&object, candidates, 1000 + k as u64);
        let outcome = match model {
            Some(m) => {
                if let Ok(c) = evaluate_candidates(m, body, &req, Hand::Right) {
                    raw.extend(c.iter().map(|c| Trial {
                        scene_penetration: c.raw.scene_penetration,
                        contact: c.raw.contact,
                        object_penetration: c.raw.object_penetration,
                        wrist: Some(c.raw.wrist_distance),
                    }));
                    all.extend(c.iter().map(|c| Trial {
                        scene_penetration: c.scene_penetration,
                        contact: c.contact,
                        object_penetration: c.object_penetration,
                        wrist: Some(c.wrist_error),
                    }));
                }
                match grasp_pose(Some(m), body, &req) {
                    Ok((o, method)) => {
                        fell_back += usize::from(method == GraspMethod::Optimizer);
                        fallback.push(Trial::of_outcome(&o));
                    }
                    Err(_) => fallback.push(Trial::FAILED),
                }
                grasp_with_model(m, body, &req)
            }
            None => grasp_with_optimizer(body, &req, &OptimizerConfig::default()),
        };
        match outcome {
            Ok(o) => {
                ms += o.grasp_ms;
                chosen.push(Trial::of_outcome(&o));
            }
            Err(e) => {
                failures.push(format!("seed {} {}: {e}", case.seed, case.kind));
                chosen.push(Trial::FAILED);
            }
        }
    }
    let succeeded = cases.len() - failures.len();
    Ok(EvalReport {
        cases: cases.len(),
        raw_candidates: stats(&raw),
        all_candidates: stats(&all),
        with_fallback: stats(if model.is_some() { &fallback } else { &chosen }),
        chosen: stats(&chosen),
        fallback_rate: fell_back as f64 / cases.len().max(1) as f64,
        failures,
        mean_grasp_ms: if succeeded > 0 { ms / succeeded as f64 } else { 0.0 },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrist_statistics_skip_failed_cases_and_take_the_median() {
        let t =
            |wrist: f32| Trial { scene_penetration: 0.0, contact: true, object_penetration: 0.0, wrist: Some(wrist) };
        let s = stats(&[t(0.01), t(0.5), Trial::FAILED, t(0.02), t(0.04)]);
        assert_eq!(s.trials, 5);
        assert!((s.contact_rate - 0.8).abs() < 1e-9);
        // Four wrists: the failed case has none.
        assert!((s.wrist_distance_median.unwrap() - 0.03).abs() < 1e-6);
        assert!((s.wrist_distance_mean.unwrap() - 0.1425).abs() < 1e-6);
        assert!((s.wrist_within_3cm_rate.unwrap() - 0.5).abs() < 1e-9);
        let none = stats(&[Trial::FAILED]);
        assert_eq!(none.wrist_distance_median, None);
        // Absent, not null, where nothing was measured (the optimizer's raw block).
        let json = serde_json::to_string(&stats(&[])).unwrap();
        assert!(!json.contains("wrist_distance_mean") && json.contains("\"trials\":0"), "{json}");
        assert!(!json.contains("-0.0"), "{json}");
    }
}
