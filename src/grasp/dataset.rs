//! The SGAP training set: grasps solved by the optimizer over training-seed procedural apartments.
//!
//! For every scene seed (training seeds only, [`check_training_seed`]) the apartment is generated,
//! its volumetric point sample taken, and each small object on a surface 0.4-1.3 m high is tried
//! from random approaches with a random hand (and a random turn of the object about +Y), against
//! the scene without that object. Every solved grasp becomes one record
//! ([`super::features`]). Scenes run on worker threads; the output is the seed-ordered prefix
//! of scenes that reaches the requested count, so it does not depend on the thread count.
//!
//! Files in the output directory: `samples.f32` (records, little-endian f32), `samples.jsonl`
//! (one line of facts per record), `manifest.json` (layout, counts, configuration, build time).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

use bevy::math::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::GraspError;
use super::body::BodyModel;
use super::features::{GraspCondition, RECORD_LEN, training_record};
use super::object::{GraspObject, ObjectPose};
use super::optimizer::{AnyFloor, GraspSetup, OptimizerConfig, synthesize_grasp};
use crate::learn::Progress;
use crate::procedural::{ApartmentConfig, generate_apartment};
use crate::scene::objects::OBJECT_KINDS;
use crate::scene::points::{PointCloudConfig, sample_object};
use crate::scene::sdf::SceneSdf;
use crate::scene::{ObjectId, TriangleScene, check_training_seed};
use crate::skeleton::Hand;

/// What to build.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetConfig {
    /// Records wanted.
    pub samples: usize,
    /// First scene seed (scenes use `first_seed..`, all below the evaluation range).
    pub first_seed: u64,
    /// Object kinds used.
    pub kinds: Vec<String>,
    /// Surface heights used (m above the floor).
    pub heights: [f32; 2],
    /// Grasps kept per object and tries per object.
    pub per_object: usize,
    /// Grasp attempts per object at most (random hand, approach and turn each).
    pub tries_per_object: usize,
    /// Worker threads solving scenes (at least one runs); the output does not depend on it.
    pub workers: usize,
    /// Settings of the grasp synthesis optimizer that solves each try.
    pub optimizer: OptimizerConfig,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            samples: 20_000,
            first_seed: 1,
            kinds: OBJECT_KINDS.iter().map(|k| k.to_string()).collect(),
            heights: [0.4, 1.3],
            per_object: 4,
            tries_per_object: 10,
            workers: 2,
            optimizer: OptimizerConfig::default(),
        }
    }
}

/// Facts about one record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleInfo {
    /// Seed of the procedural apartment the grasp was solved in.
    pub seed: u64,
    /// Scene node name of the grasped object.
    pub object: String,
    /// Object kind (bottle, cup, ...).
    pub kind: String,
    /// Hand that grasps.
    pub hand: Hand,
    /// The object's position in the apartment (world, metres, Y up).
    pub position: [f32; 3],
    /// The object's yaw about +Y in the record (radians): its placement yaw plus a random turn.
    pub yaw: f32,
    /// Yaw of the approach about +Y (radians; 0 = +Z), the forearm's horizontal direction.
    pub approach_yaw: f32,
    /// Summed interior depth of the 1200 checked body vertices in the scene (metres).
    pub scene_penetration: f32,
    /// Whether the closed fingers hold the object ([`FingerReport::holds`](super::hand::FingerReport::holds)).
    pub contact: bool,
    /// Fingers (of 5) that ended in contact with the object.
    pub fingers_in_contact: usize,
}

/// The manifest written beside the records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetManifest {
    /// Values per record ([`RECORD_LEN`] of the build that wrote it; loading refuses another length).
    pub record_len: usize,
    /// Records in `samples.f32` (and lines in `samples.jsonl`).
    pub count: usize,
    /// Scenes (seeds) in the seed-ordered prefix used, including ones that failed to build.
    pub scenes: usize,
    /// First and last scene seed used (inclusive).
    pub seeds: [u64; 2],
    /// Grasp attempts over the scenes used.
    pub tries: u64,
    /// Failed attempts and scenes by reason (`out_of_reach`, `collides`, `no_free_side`, `scene_error: ...`, ...).
    pub failures: BTreeMap<String, u64>,
    /// Wall-clock time of the build, in seconds.
    pub build_seconds: f64,
    /// The configuration the data set was built with.
    pub config: DatasetConfig,
}

/// The records of one scene.
struct SceneResult {
    samples: Vec<(SampleInfo, Vec<f32>)>,
    tries: u64,
    failures: BTreeMap<String, u64>,
}

fn failure_name(e: &GraspError) -> &'static str {
    match e {
        GraspError::OutOfReach(_) => "out_of_reach",
        GraspError::Enclosed(_) => "enclosed",
        GraspError::NoStandingRoom(_) => "no_standing_room",
        GraspError::Collides { .. } => "collides",
        GraspError::NoContact(_) => "no_contact",
        _ => "other",
    }
}

/// Every object of `scene` except `skip`.
pub fn other_objects(scene: &TriangleScene, skip: ObjectId) -> Vec<ObjectId> {
    scene.object_ids().filter(|id| *id != skip).collect()
}

/// Solves the grasps of one scene.
fn scene_samples(
    seed: u64,
    config: &DatasetConfig,
    objects: &BTreeMap<String, GraspObject>,
) -> Result<SceneResult, GraspError> {
    check_training_seed(seed)?;
    let body = BodyModel::canonical();
    let apartment = generate_apartment(seed, &ApartmentConfig::default())?;
    let scene = apartment.to_scene()?;
    let floor = apartment.metadata.floor_height;
    let full = SceneSdf::new(&scene)?;
    let cloud_config = PointCloudConfig { seed, ..PointCloudConfig::default() };
    let mut cloud: Vec<(ObjectId, Vec<Vec3>)> = Vec::new();
    for id in scene.object_ids() {
        cloud.push((id, sample_object(&scene, Some(&full), id, &cloud_config)?.positions));
    }
    let mut result = SceneResult { samples: Vec::new(), tries: 0, failures: BTreeMap::new() };
    for (index, placement) in apartment.metadata.objects.iter().enumerate() {
        let height = placement.position[1] - floor;
        let Some(object) = objects.get(&placement.kind) else { continue };
        if height < config.heights[0] || height > config.heights[1] {
            continue;
        }
        let Some(target) = scene.find_object(&placement.node) else { continue };
        let env = SceneSdf::for_objects(&scene, &other_objects(&scene, target))?;
        // Only the points near the object matter; crop before the per-try work.
        let p = Vec3::from_array(placement.position);
        let near: Vec<Vec3> = cloud
            .iter()
            .filter(|(id, _)| *id != target)
            .flat_map(|(_, pts)| pts.iter().copied())
            .filter(|q| (q.x - p.x).abs() <= 0.85 && (q.z - p.z).abs() <= 0.85)
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1_000_003) ^ index as u64);
        // Approaches from where a body could stand (free space at chest height in front of the
        // object); tries from a wall's side would only fail.
        let sector = std::f32::consts::TAU / 16.0;
        let free: Vec<f32> = (0..16)
            .map(|k| k as f32 * sector - std::f32::consts::PI)
            .filter(|yaw| {
                let forward = Vec3::new(yaw.sin(), 0.0, yaw.cos());
                let stand = Vec3::new(p.x, floor + 1.0, p.z) - forward * 0.55;
                crate::grasp::SceneField::signed_distance(&env, stand) >= 0.2
            })
            .collect();
        if free.is_empty() {
            *result.failures.entry("no_free_side".to_string()).or_default() += 1;
            continue;
        }
        let mut kept = 0;
        for _ in 0..config.tries_per_object {
            if kept >= config.per_object {
                break;
            }
            let hand = if rng.random::<bool>() { Hand::Right } else { Hand::Left };
            let approach = free[rng.random_range(0..free.len())] + rng.random_range(-0.5..0.5) * sector;
            let yaw = placement.yaw_deg.to_radians() + rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            let pose = ObjectPose::new(p, yaw);
            let setup = GraspSetup { object, pose, scene: &env, floor, standing: &AnyFloor };
            result.tries += 1;
            match synthesize_grasp(body, &setup, hand, approach, &config.optimizer) {
                Ok(solved) => {
                    let condition = GraspCondition::new(object, &pose, &near, floor, hand);
                    let record = training_record(body, &condition, &solved.pose);
                    let info = SampleInfo {
                        seed,
                        object: placement.node.clone(),
                        kind: placement.kind.clone(),
                        hand,
                        position: placement.position,
                        yaw,
                        approach_yaw: approach,
                        scene_penetration: solved.scene_penetration,
                        contact: solved.contact(),
                        fingers_in_contact: solved.fingers.contacts.iter().filter(|c| **c).count(),
                    };
                    result.samples.push((info, record));
                    kept += 1;
                }
                Err(e) => *result.failures.entry(failure_name(&e).to_string()).or_default() += 1,
            }
        }
    }
    Ok(result)
}

/// Builds the data set into `dir`. See the [module docs](self).
pub fn build_dataset(dir: &Path, config: &DatasetConfig, show_progress: bool) -> Result<DatasetManifest, GraspError> {
    let started = Instant::now();
    let io = |path: &Path, e: std::io::Error| GraspError::Dataset { path: path.to_path_buf(), reason: e.to_string() };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let mut objects = BTreeMap::new();
    for kind in &config.kinds {
        objects.insert(kind.clone(), GraspObject::new(kind)?);
    }
    check_training_seed(config.first_seed)?;
    let next_seed = AtomicU64::new(config.first_seed);
    let done = AtomicBool::new(false);
    let results: Mutex<BTreeMap<u64, Result<SceneResult, String>>> = Mutex::new(BTreeMap::new());
    let progress = Mutex::new(Progress::new("grasp dataset", 0, config.samples as u64));
    // Samples in the contiguous, seed-ordered prefix of finished scenes.
    let prefix_count = |map: &BTreeMap<u64, Result<SceneResult, String>>| -> (usize, bool) {
        let mut count = 0;
        for (expected, (seed, r)) in (config.first_seed..).zip(map) {
            if *seed != expected {
                break;
            }
            if let Ok(r) = r {
                count += r.samples.len();
            }
        }
        (count, count >= config.samples)
    };
    std::thread::scope(|s| {
        for _ in 0..config.workers.max(1) {
            s.spawn(|| {
                while !done.load(Ordering::SeqCst) {
                    let seed = next_seed.fetch_add(1, Ordering::SeqCst);
                    if check_training_seed(seed).is_err() {
                        done.store(true, Ordering::SeqCst);
                        break;
                    }
                    let r = scene_samples(seed, config, &objects).map_err(|e| e.to_string());
                    let mut map = results.lock().unwrap_or_else(|p| p.into_inner());
                    map.insert(seed, r);
                    let (count, enough) = prefix_count(&map);
                    if enough {
                        done.store(true, Ordering::SeqCst);
                    }
                    drop(map);
                    if show_progress {
                        progress
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .tick(count.min(config.samples) as u64, &[("seed", seed as f64)]);
                    }
                }
            });
        }
    });
    if show_progress {
        progress.lock().unwrap_or_else(|p| p.into_inner()).finish();
    }
    let map = results.into_inner().unwrap_or_else(|p| p.into_inner());
    let records_path = dir.join("samples.f32");
    let info_path = dir.join("samples.jsonl");
    let mut records = std::io::BufWriter::new(std::fs::File::create(&records_path).map_err(|e| io(&records_path, e))?);
    let mut infos = std::io::BufWriter::new(std::fs::File::create(&info_path).map_err(|e| io(&info_path, e))?);
    let mut count = 0;
    let mut scenes = 0;
    let mut tries = 0;
    let mut failures: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_seed = config.first_seed;
    'scenes: for (expected, (seed, r)) in (config.first_seed..).zip(&map) {
        if *seed != expected || count >= config.samples {
            break;
        }
        scenes += 1;
        last_seed = *seed;
        let r = match r {
            Ok(r) => r,
            Err(reason) => {
                *failures.entry(format!("scene_error: {reason}")).or_default() += 1;
                continue;
            }
        };
        tries += r.tries;
        for (k, v) in &r.failures {
            *failures.entry(k.clone()).or_default() += v;
        }
        for (info, record) in &r.samples {
            if count >= config.samples {
                break 'scenes;
            }
            let bytes: Vec<u8> = record.iter().flat_map(|v| v.to_le_bytes()).collect();
            records.write_all(&bytes).map_err(|e| io(&records_path, e))?;
            let line = serde_json::to_string(info).map_err(|e| io(&info_path, e.into()))?;
            writeln!(infos, "{line}").map_err(|e| io(&info_path, e))?;
            count += 1;
        }
    }
    records.flush().map_err(|e| io(&records_path, e))?;
    infos.flush().map_err(|e| io(&info_path, e))?;
    let manifest = DatasetManifest {
        record_len: RECORD_LEN,
        count,
        scenes,
        seeds: [config.first_seed, last_seed],
        tries,
        failures,
        build_seconds: started.elapsed().as_secs_f64(),
        config: config.clone(),
    };
    let manifest_path = dir.join("manifest.json");
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| io(&manifest_path, e.into()))?;
    std::fs::write(&manifest_path, text).map_err(|e| io(&manifest_path, e))?;
    Ok(manifest)
}

/// A loaded data set.
#[derive(Clone, Debug)]
pub struct GraspDataset {
    /// The manifest read from `manifest.json`.
    pub manifest: DatasetManifest,
    /// `count * RECORD_LEN` values.
    pub records: Vec<f32>,
    /// The directory the data set was loaded from.
    pub dir: PathBuf,
}

impl GraspDataset {
    /// Loads `manifest.json` and `samples.f32` from `dir`, refusing another record length, a size that does not
    /// match the manifest's count, or non-finite values.
    pub fn load(dir: &Path) -> Result<Self, GraspError> {
        let bad = |path: &Path, reason: String| GraspError::Dataset { path: path.to_path_buf(), reason };
        let manifest_path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&manifest_path).map_err(|e| bad(&manifest_path, e.to_string()))?;
        let manifest: DatasetManifest = serde_json::from_str(&text).map_err(|e| bad(&manifest_path, e.to_string()))?;
        if manifest.record_len != RECORD_LEN {
            return Err(bad(
                &manifest_path,
                format!("records of {} values, this build reads {RECORD_LEN}", manifest.record_len),
            ));
        }
        let records_path = dir.join("samples.f32");
        let bytes = std::fs::read(&records_path).map_err(|e| bad(&records_path, e.to_string()))?;
        if bytes.len() != manifest.count * RECORD_LEN * 4 {
            return Err(bad(
                &records_path,
                format!("{} bytes, the manifest announces {} records of {RECORD_LEN} f32", bytes.len(), manifest.count),
            ));
        }
        let records: Vec<f32> = bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if let Some(i) = records.iter().position(|v| !v.is_finite()) {
            return Err(bad(&records_path, format!("record {} holds a non-finite value", i / RECORD_LEN)));
        }
        Ok(Self { manifest, records, dir: dir.to_path_buf() })
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.manifest.count
    }

    /// Whether the data set holds no records.
    pub fn is_empty(&self) -> bool {
        self.manifest.count == 0
    }

    /// The [`RECORD_LEN`] values of record `i` (panics when `i` is out of range).
    pub fn record(&self, i: usize) -> &[f32] {
        &self.records[i * RECORD_LEN..(i + 1) * RECORD_LEN]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluation_seeds_are_refused() {
        let config = DatasetConfig { first_seed: 100_000, samples: 1, ..DatasetConfig::default() };
        let dir = std::env::temp_dir().join(format!("hosig_grasp_eval_seed_{}", std::process::id()));
        let err = build_dataset(&dir, &config, false).unwrap_err();
        assert!(matches!(err, GraspError::Scene(crate::scene::SceneError::EvaluationSeed(100_000))), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
