//! The benchmark: tasks sampled on evaluation-seed apartments (seeds from 100,000 on, never used in
//! training), run in parallel, reported per case and averaged.
//!
//! Per scene and object kind, a start spot and a target spot are drawn on two different pieces of
//! furniture (open surfaces 0.4-1.3 m above the floor with room for a hand above them, clear of the
//! objects already there, near an edge a person can stand at), and the character's start on a free
//! standing point of the apartment (another room when one is reachable), all in one connected free
//! region of the map. The draws depend on the scene seed and the benchmark seed only, so a report
//! is reproducible whatever the number of workers.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, mpsc};

use bevy::math::{Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    CaseSpec, EvalError, QualityAccumulator, TaskMetrics, deepest_inside, measure_case, other_objects, run_case,
};
use crate::diffusion::sampler::ScoMoGen;
use crate::grasp::{GraspObject, ObjectPose};
use crate::humanoid::build_humanoid_mesh;
use crate::nav::render::{DEFAULT_SCALE, Overlay, write_png};
use crate::nav::{FloorHeight, MapConfig, NavScene, ObstacleMap};
use crate::procedural::{ApartmentConfig, generate_apartment};
use crate::scene::points::PointCloudConfig;
use crate::scene::sdf::SceneSdf;
use crate::scene::{SceneMetadata, TriangleScene, is_evaluation_seed};
use crate::skeleton::Skeleton;
use crate::task::TaskPlanner;

/// The first evaluation scene seed.
pub const FIRST_EVAL_SEED: u64 = 100_000;
/// Surfaces objects are taken from and put on: height above the floor (m).
const SURFACE_HEIGHTS: std::ops::RangeInclusive<f32> = 0.4..=1.3;
/// Free height a hand needs above a surface (m): shelf boards under another board are left out.
const MIN_CLEAR_HEIGHT: f32 = 0.6;
/// A spot is at most this far in from the edge a person stands at (m)...
const EDGE_REACH: f32 = 0.2;
/// ... and that person stands this far out from the edge, with this much clearance (m).
const STANCE_OUT: f32 = 0.4;
const STANCE_CLEARANCE: f32 = 0.2;
/// Gap between a drawn spot and an object already on the surface (m).
const OBJECT_GAP: f32 = 0.04;
/// The character starts at least this far from the object (m).
const MIN_START_DISTANCE: f32 = 1.5;

/// One benchmark task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchmarkCase {
    /// `SEED-KIND`.
    pub id: String,
    /// Seed of the evaluation apartment the case runs in (from [`FIRST_EVAL_SEED`] on).
    pub scene_seed: u64,
    /// Object kind (bottle, cup, mouse, book, bowl, can).
    pub object: String,
    /// The object's start base centre (world, m), on `from_surface`.
    pub from: [f32; 3],
    /// The object's yaw when it is added at `from` (degrees, drawn in 0..360).
    pub from_yaw_deg: f32,
    /// The target base centre (world, m), on `to_surface`; the object keeps its start yaw.
    pub to: [f32; 3],
    /// The character's start floor position (x, z; m), a free standing point of the scene's metadata.
    pub start: [f32; 2],
    /// Id of the metadata surface the object starts on.
    pub from_surface: String,
    /// Id of the surface it is put on (on other furniture than `from_surface`).
    pub to_surface: String,
    /// The room `from_surface` stands in.
    pub from_room: String,
    /// The room `to_surface` stands in.
    pub to_room: String,
    /// The room of the character's start (empty when the metadata gives none).
    pub start_room: String,
}

impl BenchmarkCase {
    /// The case to run: yaw in radians, no turn, no sitting afterwards.
    pub fn spec(&self) -> CaseSpec {
        CaseSpec {
            object: self.object.clone(),
            from: Vec3::from_array(self.from),
            from_yaw: self.from_yaw_deg.to_radians(),
            to: Vec3::from_array(self.to),
            turn: 0.0,
            start: Vec2::from_array(self.start),
            sit: None,
        }
    }
}

/// The navigation scene of apartment `seed` (map floor from its metadata).
pub fn apartment_nav(seed: u64) -> Result<NavScene, EvalError> {
    let apartment =
        generate_apartment(seed, &ApartmentConfig::default()).map_err(|e| EvalError::Scene(e.to_string()))?;
    let scene = apartment.to_scene().map_err(|e| EvalError::Scene(e.to_string()))?;
    nav_scene(scene)
}

/// A navigation scene from a loaded scene: point cloud seeded by the scene's seed, the map's floor
/// from its metadata when it has some.
pub fn nav_scene(scene: TriangleScene) -> Result<NavScene, EvalError> {
    let seed = scene.metadata.as_ref().map_or(0, |m| m.seed);
    let floor = scene.metadata.as_ref().map_or(FloorHeight::Detect, |m| FloorHeight::At(m.floor_height));
    NavScene::new(scene, PointCloudConfig { seed, ..Default::default() }, MapConfig { floor, ..Default::default() })
        .map_err(|e| EvalError::Scene(e.to_string()))
}

/// A drawn object spot: base centre, the surface's id and room, the stance in front of it.
struct Spot {
    at: Vec3,
    surface: usize,
    stance: Vec2,
}

fn region(map: &ObstacleMap, p: Vec2) -> Option<u32> {
    map.cell_of(p).and_then(|c| map.region_of(c))
}

/// Draws a spot for an object of horizontal radius `radius` on surface `si`, clear of the
/// metadata's objects and of the scene (`sdf`), with a stance in `want_region` (any when `None`).
#[allow(clippy::too_many_arguments)]
fn draw_spot(
    rng: &mut ChaCha8Rng,
    meta: &SceneMetadata,
    map: &ObstacleMap,
    sdf: &SceneSdf,
    object: &GraspObject,
    si: usize,
    want_region: Option<u32>,
    taken: &[(Vec3, f32)],
) -> Option<Spot> {
    let s = &meta.surfaces[si];
    let radius = 0.5 * Vec2::new(object.size.x, object.size.z).length();
    let (lo, hi) = (Vec2::from_array(s.min) + radius + 0.03, Vec2::from_array(s.max) - radius - 0.03);
    if lo.x > hi.x || lo.y > hi.y {
        return None;
    }
    for _ in 0..30 {
        // An edge first (-x, +x, -z, +z), then a point at most EDGE_REACH in from it.
        let edge = rng.random_range(0..4);
        let mut p = Vec2::new(rng.random_range(lo.x..=hi.x), rng.random_range(lo.y..=hi.y));
        let (outward, edge_point) = match edge {
            0 => {
                p.x = rng.random_range(lo.x..=(lo.x + EDGE_REACH).min(hi.x));
                (Vec2::NEG_X, Vec2::new(s.min[0], p.y))
            }
            1 => {
                p.x = rng.random_range((hi.x - EDGE_REACH).max(lo.x)..=hi.x);
                (Vec2::X, Vec2::new(s.max[0], p.y))
            }
            2 => {
                p.y = rng.random_range(lo.y..=(lo.y + EDGE_REACH).min(hi.y));
                (Vec2::NEG_Y, Vec2::new(p.x, s.min[1]))
            }
            _ => {
                p.y = rng.random_range((hi.y - EDGE_REACH).max(lo.y)..=hi.y);
                (Vec2::Y, Vec2::new(p.x, s.max[1]))
            }
        };
        let stance = edge_point + outward * STANCE_OUT;
        if map.clearance_at(stance, 1.0) < STANCE_CLEARANCE {
            continue;
        }
        let r = region(map, stance);
        if r.is_none() || (want_region.is_some() && r != want_region) {
            continue;
        }
        let at = Vec3::new(p.x, s.height, p.y);
        let clear_of_objects = meta
            .objects
            .iter()
            .map(|o| (Vec3::from_array(o.position), 0.5 * Vec2::new(o.size[0], o.size[2]).length()))
            .chain(taken.iter().copied())
            .all(|(q, qr)| {
                (q.y - at.y).abs() > 0.05 || Vec2::new(q.x - at.x, q.z - at.z).length() > radius + qr + OBJECT_GAP
            });
        if !clear_of_objects || deepest_inside(object, &ObjectPose::new(at, 0.0), sdf) > 0.005 {
            continue;
        }
        return Some(Spot { at, surface: si, stance });
    }
    None
}

/// Samples one case per kind in apartment `scene_seed` (a kind that finds no spots is left out).
pub fn sample_scene_cases(
    nav: &NavScene,
    scene_seed: u64,
    kinds: &[String],
    seed: u64,
) -> Result<Vec<BenchmarkCase>, EvalError> {
    let meta = nav.scene().metadata.as_ref().ok_or_else(|| EvalError::Scene("the scene has no metadata".into()))?;
    let map = nav.map();
    let sdf = SceneSdf::for_objects(nav.scene(), &other_objects(nav.scene(), None))
        .map_err(|e| EvalError::Scene(e.to_string()))?;
    let floor = meta.floor_height;
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ scene_seed);
    let mut taken: Vec<(Vec3, f32)> = Vec::new();
    let mut out = Vec::new();
    for kind in kinds {
        let object = GraspObject::new(kind).map_err(|_| EvalError::UnknownObject(kind.clone()))?;
        let usable: Vec<usize> = (0..meta.surfaces.len())
            .filter(|&i| {
                let s = &meta.surfaces[i];
                SURFACE_HEIGHTS.contains(&(s.height - floor)) && s.clear_height >= MIN_CLEAR_HEIGHT
            })
            .collect();
        let radius = 0.5 * Vec2::new(object.size.x, object.size.z).length();
        let mut found = None;
        'tries: for _ in 0..40 {
            if usable.len() < 2 {
                break;
            }
            let a = usable[rng.random_range(0..usable.len())];
            let Some(from) = draw_spot(&mut rng, meta, map, &sdf, &object, a, None, &taken) else { continue };
            let want = region(map, from.stance);
            // The target on other furniture, in another room half of the time when there is one.
            let other_room = rng.random_bool(0.5);
            let mut targets: Vec<usize> =
                usable.iter().copied().filter(|&b| meta.surfaces[b].furniture != meta.surfaces[a].furniture).collect();
            if other_room && targets.iter().any(|&b| meta.surfaces[b].room != meta.surfaces[a].room) {
                targets.retain(|&b| meta.surfaces[b].room != meta.surfaces[a].room);
            }
            for _ in 0..10 {
                if targets.is_empty() {
                    continue 'tries;
                }
                let b = targets[rng.random_range(0..targets.len())];
                let Some(to) = draw_spot(&mut rng, meta, map, &sdf, &object, b, want, &taken) else { continue };
                // The start: a free point in the same region, away from the object, preferably in
                // a third room.
                let starts: Vec<usize> = (0..meta.free_points.len())
                    .filter(|&k| {
                        let p = Vec2::from_array(meta.free_points[k]);
                        region(map, p) == want && p.distance(from.stance) >= MIN_START_DISTANCE
                    })
                    .collect();
                if starts.is_empty() {
                    continue 'tries;
                }
                let room_of = |k: usize| meta.free_point_rooms.get(k).cloned().unwrap_or_default();
                let elsewhere: Vec<usize> =
                    starts.iter().copied().filter(|&k| room_of(k) != meta.surfaces[a].room).collect();
                let pool = if elsewhere.is_empty() { &starts } else { &elsewhere };
                let k = pool[rng.random_range(0..pool.len())];
                found = Some((from, to, k));
                break 'tries;
            }
        }
        let Some((from, to, k)) = found else { continue };
        taken.push((from.at, radius));
        taken.push((to.at, radius));
        let (sa, sb) = (&meta.surfaces[from.surface], &meta.surfaces[to.surface]);
        out.push(BenchmarkCase {
            id: format!("{scene_seed}-{kind}"),
            scene_seed,
            object: kind.clone(),
            from: from.at.to_array(),
            from_yaw_deg: rng.random_range(0.0..360.0),
            to: to.at.to_array(),
            start: meta.free_points[k],
            from_surface: sa.id.clone(),
            to_surface: sb.id.clone(),
            from_room: sa.room.clone(),
            to_room: sb.room.clone(),
            start_room: meta.free_point_rooms.get(k).cloned().unwrap_or_default(),
        });
    }
    Ok(out)
}

/// One case's outcome in the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseReport {
    /// The case that was run.
    pub case: BenchmarkCase,
    /// `None` when the case failed; `error` says why.
    pub metrics: Option<TaskMetrics>,
    /// Why the case failed (the [`EvalError`] message); `None` when it completed.
    pub error: Option<String>,
    /// The failure's short name ([`EvalError::kind`]); `None` when it completed.
    pub error_kind: Option<String>,
    /// Generated motion segments; 0 when the case could not be run.
    pub segments: usize,
    /// Planning time (ms, to 0.1); 0 when the case could not be run.
    pub plan_ms: f64,
    /// Route length (m).
    pub route_m: f64,
    /// Path of the route's top-view PNG, when a PNG folder was given and the file was written.
    pub png: Option<String>,
}

/// Averages over the cases. Success and contact count a failed case as a failure; the other means
/// are over the completed cases.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Cases in the report, failed ones included.
    pub cases: usize,
    /// Cases that ran to the end and were measured.
    pub completed: usize,
    /// Share of all cases that succeeded (0 to 1).
    pub success_rate: f64,
    /// Mean [`TaskMetrics::dist_m`] (m).
    pub dist_m: f64,
    /// Mean task duration (s).
    pub time_s: f64,
    /// Mean share of frames penetrating the scene (0 to 1).
    pub scene_penetration_rate: f64,
    /// Mean of the cases' mean per-frame summed body-in-scene depth (m).
    pub scene_penetration_mean: f64,
    /// Mean of the cases' largest per-frame summed body-in-scene depth (m).
    pub scene_penetration_max: f64,
    /// Contact rate over all cases, a failed case counting 0 (0 to 1).
    pub contact_rate: f64,
    /// Mean of the cases' mean summed body-in-object depth over carrying frames (m).
    pub object_penetration_mean: f64,
    /// Mean of the cases' largest summed body-in-object depth (m).
    pub object_penetration_max: f64,
    /// Mean foot skating ratio of the final frames (0 to 1).
    pub foot_skating_ratio: f64,
    /// Mean waypoint error of the generated frames (m).
    pub waypoint_error_m: f64,
    /// Mean planning and generation time (ms).
    pub wall_ms: f64,
    /// The slowest case's planning and generation time.
    pub wall_ms_max: f64,
    /// Mean distance of the generated wrist to the placement anchor at the release frame (m).
    pub release_wrist_error_m: f64,
    /// Mean distance of the generated wrist to the pick-up anchor at the grasp frame (m).
    pub grasp_wrist_error_m: f64,
    /// Mean foot skating ratio of the frames as the model generated them (0 to 1).
    pub foot_skating_ratio_generated: f64,
    /// Mean of the cases' mean per-frame summed object-in-scene depth (m).
    pub object_scene_penetration_mean: f64,
    /// Failed cases per failure kind ([`EvalError::kind`]), in order of first appearance.
    pub failures: Vec<(String, usize)>,
    /// The motion measures pooled over every completed case: the network's frames and the played
    /// ones (set by the caller from [`BenchmarkRun::quality`]).
    #[serde(default)]
    pub network: Option<super::MotionQuality>,
    #[serde(default)]
    /// The motion measures of the played frames, pooled like `network`.
    pub played: Option<super::MotionQuality>,
}

fn r(v: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (v * s).round() / s
}

/// The averages of `reports`.
pub fn summarize(reports: &[CaseReport]) -> Summary {
    let done: Vec<&TaskMetrics> = reports.iter().filter_map(|r| r.metrics.as_ref()).collect();
    let n = done.len().max(1) as f64;
    let mean = |f: &dyn Fn(&TaskMetrics) -> f64| done.iter().map(|m| f(m)).sum::<f64>() / n;
    let mut failures: Vec<(String, usize)> = Vec::new();
    for k in reports.iter().filter_map(|r| r.error_kind.clone()) {
        match failures.iter_mut().find(|(name, _)| *name == k) {
            Some(entry) => entry.1 += 1,
            None => failures.push((k, 1)),
        }
    }
    let all = reports.len().max(1) as f64;
    Summary {
        cases: reports.len(),
        completed: done.len(),
        success_rate: r(done.iter().filter(|m| m.success).count() as f64 / all, 4),
        dist_m: r(mean(&|m| m.dist_m), 4),
        time_s: r(mean(&|m| m.time_s), 3),
        scene_penetration_rate: r(mean(&|m| m.scene_penetration_rate), 4),
        scene_penetration_mean: r(mean(&|m| m.scene_penetration_mean), 5),
        scene_penetration_max: r(mean(&|m| m.scene_penetration_max), 5),
        contact_rate: r(done.iter().map(|m| m.contact_rate).sum::<f64>() / all, 4),
        object_penetration_mean: r(mean(&|m| m.object_penetration_mean), 5),
        object_penetration_max: r(mean(&|m| m.object_penetration_max), 5),
        foot_skating_ratio: r(mean(&|m| m.foot_skating_ratio), 4),
        waypoint_error_m: r(mean(&|m| m.waypoint_error_m), 4),
        wall_ms: r(mean(&|m| m.wall_ms), 1),
        wall_ms_max: done.iter().map(|m| m.wall_ms).fold(0.0, f64::max),
        release_wrist_error_m: r(mean(&|m| m.release_wrist_error_m), 4),
        grasp_wrist_error_m: r(mean(&|m| m.grasp_wrist_error_m), 4),
        foot_skating_ratio_generated: r(mean(&|m| m.foot_skating_ratio_generated), 4),
        object_scene_penetration_mean: r(mean(&|m| m.object_scene_penetration_mean), 5),
        failures,
        network: None,
        played: None,
    }
}

/// How a benchmark runs.
pub struct BenchmarkOptions {
    /// Apartments to run, with consecutive seeds.
    pub scenes: usize,
    /// Seed of the first apartment; it must be an evaluation seed (from [`FIRST_EVAL_SEED`] on).
    pub first_scene_seed: u64,
    /// Benchmark seed: with each scene seed it fixes the drawn cases.
    pub seed: u64,
    /// Object kinds to draw a case for in each scene.
    pub kinds: Vec<String>,
    /// Worker threads, each running one scene at a time (clamped to 1..=scenes).
    pub workers: usize,
    /// A top-view PNG of each case's route, written here as `CASE.png`.
    pub png_dir: Option<PathBuf>,
    /// The clean-up on (the played motion) or off (the network's frames, `--no-cleanup`).
    pub cleanup: bool,
}

/// What a benchmark run gives: one report per case, and the motion measures of every completed
/// case pooled (`[network, played]`, finished by the caller with its realism reference).
pub struct BenchmarkRun {
    /// One report per case, in scene seed then kind order.
    pub reports: Vec<CaseReport>,
    /// The motion measures of every completed case pooled, `[network, played]` (not yet finished).
    pub quality: [QualityAccumulator; 2],
}

/// Progress: `(cases finished, cases in all, failures so far)` after each case; the total is known
/// once every scene has been sampled, `0` until then.
pub type Progress = mpsc::Sender<(usize, usize, usize)>;

fn route_png(nav: &NavScene, run: &super::CaseRun, path: &Path) -> Result<(), EvalError> {
    let route = run.plan.route.as_ref();
    let overlay = Overlay {
        paths: route.map(|r| vec![r.floor_points()]).unwrap_or_default(),
        key_points: run.plan.key_points.iter().map(|k| k.position).collect(),
        marks: route.map(|r| r.snapped.iter().map(|s| s.from).collect()).unwrap_or_default(),
    };
    write_png(nav.map(), &overlay, DEFAULT_SCALE, path)
        .map_err(|e| EvalError::Scene(format!("{}: {e}", path.display())))
}

/// Runs the cases of one scene on `nav` (each added object is removed again after its case).
fn run_scene(
    nav: &mut NavScene,
    cases: &[BenchmarkCase],
    planner: &TaskPlanner,
    model: &Arc<ScoMoGen>,
    options: &BenchmarkOptions,
    blocks: &Mutex<[QualityAccumulator; 2]>,
    mut done: impl FnMut(bool),
) -> Vec<CaseReport> {
    let png_dir = options.png_dir.as_deref();
    let mesh = build_humanoid_mesh(&Skeleton::canonical());
    let mut out = Vec::new();
    for case in cases {
        let result = run_case(nav, planner, model, &case.spec(), options.cleanup);
        let mut report = CaseReport {
            case: case.clone(),
            metrics: None,
            error: None,
            error_kind: None,
            segments: 0,
            plan_ms: 0.0,
            route_m: 0.0,
            png: None,
        };
        match result.and_then(|run| {
            let m = measure_case(nav, &run, &mesh);
            if m.is_ok()
                && let Ok(mut b) = blocks.lock()
            {
                run.add_quality(nav.map().floor(), &mut b);
            }
            if let Some(dir) = png_dir {
                let path = dir.join(format!("{}.png", case.id));
                if route_png(nav, &run, &path).is_ok() {
                    report.png = Some(path.display().to_string());
                }
            }
            report.segments = run.segments;
            report.plan_ms = r(run.plan_ms, 1);
            report.route_m = r(run.plan.route.as_ref().map_or(0.0, |x| x.length as f64), 3);
            if run.object_added {
                let _ = nav.remove_object(run.object_id);
            }
            m
        }) {
            Ok(m) => report.metrics = Some(m),
            Err(e) => {
                report.error_kind = Some(e.kind().to_string());
                report.error = Some(e.to_string());
                // A failed case may have added its object before failing.
                let spec = case.spec();
                if let Some(id) = super::find_object(nav.scene(), &spec.object, spec.from) {
                    let _ = nav.remove_object(id);
                }
            }
        }
        done(report.metrics.is_none());
        out.push(report);
    }
    out
}

/// One scene's cases (its seed and its reports, or why it failed).
type SceneCases = (u64, Result<Vec<CaseReport>, EvalError>);

/// Runs the benchmark: `scenes` apartments from `first_scene_seed`, one case per kind in each, on
/// `workers` threads (a scene per task). Reports come back in scene then kind order.
pub fn run_benchmark(
    options: &BenchmarkOptions,
    planner: Arc<TaskPlanner>,
    model: Arc<ScoMoGen>,
    progress: Option<Progress>,
) -> Result<BenchmarkRun, EvalError> {
    if !is_evaluation_seed(options.first_scene_seed) {
        return Err(EvalError::Invalid(format!(
            "scene seed {}: evaluation uses seeds from {FIRST_EVAL_SEED} on",
            options.first_scene_seed
        )));
    }
    if let Some(dir) = &options.png_dir {
        std::fs::create_dir_all(dir).map_err(|e| EvalError::Scene(format!("{}: {e}", dir.display())))?;
    }
    let seeds: Vec<u64> = (0..options.scenes as u64).map(|i| options.first_scene_seed + i).collect();
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let failed = AtomicUsize::new(0);
    let total = AtomicUsize::new(seeds.len() * options.kinds.len());
    let results: Mutex<Vec<SceneCases>> = Mutex::new(Vec::new());
    let blocks = Mutex::new([QualityAccumulator::default(), QualityAccumulator::default()]);
    let workers = options.workers.clamp(1, seeds.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&seed) = seeds.get(i) else { break };
                    let result = apartment_nav(seed).and_then(|mut nav| {
                        let cases = sample_scene_cases(&nav, seed, &options.kinds, options.seed)?;
                        // A kind without spots in this scene leaves the benchmark smaller.
                        total.fetch_sub(options.kinds.len() - cases.len(), Ordering::SeqCst);
                        Ok(run_scene(&mut nav, &cases, &planner, &model, options, &blocks, |fail| {
                            let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
                            let f = failed.fetch_add(fail as usize, Ordering::SeqCst) + fail as usize;
                            if let Some(p) = &progress {
                                let _ = p.send((k, total.load(Ordering::SeqCst), f));
                            }
                        }))
                    });
                    if let Ok(mut all) = results.lock() {
                        all.push((seed, result));
                    }
                }
            });
        }
    });
    let mut all = results.into_inner().map_err(|_| EvalError::Invalid("a worker panicked".into()))?;
    all.sort_by_key(|(seed, _)| *seed);
    let mut reports = Vec::new();
    for (_, r) in all {
        reports.extend(r?);
    }
    let quality = blocks.into_inner().map_err(|_| EvalError::Invalid("a worker panicked".into()))?;
    Ok(BenchmarkRun { reports, quality })
}

/// The report as Markdown: the averages, then one row per case.
pub fn markdown(title: &str, summary: &Summary, reports: &[CaseReport]) -> String {
    let mut s = format!("# {title}\n\n");
    s.push_str(&format!(
        "{} cases, {} completed. Penetration sums are metres of summed interior depth over our humanoid's body-mesh vertices above 0.2 m.\n\n",
        summary.cases, summary.completed
    ));
    s.push_str("| | Dist (m) | Time (s) | Rate | scene Pene. Rate | scene Pene. Mean | scene Pene. Max | Contact Rate | obj. Pene. Mean | obj. Pene. Max | Foot skating | Waypoint err. (m) | Wall (ms) |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    s.push_str(&format!(
        "| **mean** | {:.4} | {:.2} | {:.3} | {:.3} | {:.4} | {:.4} | {:.3} | {:.5} | {:.5} | {:.3} | {:.3} | {:.0} |\n",
        summary.dist_m,
        summary.time_s,
        summary.success_rate,
        summary.scene_penetration_rate,
        summary.scene_penetration_mean,
        summary.scene_penetration_max,
        summary.contact_rate,
        summary.object_penetration_mean,
        summary.object_penetration_max,
        summary.foot_skating_ratio,
        summary.waypoint_error_m,
        summary.wall_ms
    ));
    for rep in reports {
        match &rep.metrics {
            Some(m) => s.push_str(&format!(
                "| {} | {:.4} | {:.2} | {} | {:.3} | {:.4} | {:.4} | {:.3} | {:.5} | {:.5} | {:.3} | {:.3} | {:.0} |\n",
                rep.case.id,
                m.dist_m,
                m.time_s,
                if m.success { "yes" } else { "no" },
                m.scene_penetration_rate,
                m.scene_penetration_mean,
                m.scene_penetration_max,
                m.contact_rate,
                m.object_penetration_mean,
                m.object_penetration_max,
                m.foot_skating_ratio,
                m.waypoint_error_m,
                m.wall_ms
            )),
            None => s.push_str(&format!(
                "| {} | failed: {} |||||||||||| \n",
                rep.case.id,
                rep.error.as_deref().unwrap_or("?").replace('|', "/")
            )),
        }
    }
    if !summary.failures.is_empty() {
        s.push_str("\nFailures: ");
        let parts: Vec<String> = summary.failures.iter().map(|(k, n)| format!("{k} x{n}")).collect();
        s.push_str(&parts.join(", "));
        s.push('\n');
    }
    s.push_str(&format!(
        "\nAlso (means): generated wrist to the pick-up anchor {:.3} m at the grasp and to the placement anchor {:.3} m at the release; foot skating of the frames as generated (before root correction) {:.3}; object inside the scene {:.5} m summed per frame; slowest case {:.0} ms.\n",
        summary.grasp_wrist_error_m,
        summary.release_wrist_error_m,
        summary.foot_skating_ratio_generated,
        summary.object_scene_penetration_mean,
        summary.wall_ms_max
    ));
    if let (Some(n), Some(p)) = (&summary.network, &summary.played) {
        s.push_str(&quality_table(n, p));
    }
    s
}

/// The `network` and `played` blocks side by side (Markdown).
pub fn quality_table(network: &super::MotionQuality, played: &super::MotionQuality) -> String {
    let opt = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |x| format!("{x:.d$}"));
    let mut s = String::from(
        "\n| motion, all completed cases | foot skating | planted while walking | pelvis acc. p95 / max (m/s^2) | head acc. p95 | wrist acc. p95 | pelvis jumps > 3 cm | feet below / floating | frames beyond limits (body joints) | wrist at anchors (m) | pelvis at waypoints (m) | realism FD (floor) | clean-up moved (mean / p95 / outside contacts, m) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (name, q) in [("network", network), ("played", played)] {
        s.push_str(&format!(
            "| {name} | {:.3} | {} | {:.1} / {:.1} | {:.1} | {:.1} | {} of {} | {:.3} / {:.3} | {} ({}) | {} | {} | {} ({}) | {} |\n",
            q.foot_skating_ratio,
            opt(q.planted_while_walking_ratio, 3),
            q.pelvis_accel_p95_ms2,
            q.pelvis_accel_max_ms2,
            q.head_accel_p95_ms2,
            q.wrist_accel_p95_ms2,
            q.pelvis_jump_frames,
            q.frames,
            q.feet_below_floor_rate,
            q.feet_floating_rate,
            q.joint_limit_frames,
            q.joint_limit_body_frames,
            opt(q.wrist_error_m, 3),
            opt(q.waypoint_error_m, 3),
            opt(q.realism_fd, 2),
            opt(q.realism_fd_floor, 2),
            match (q.cleanup_displacement_mean_m, q.cleanup_displacement_p95_m) {
                (Some(m), Some(p95)) => format!(
                    "{m:.3} / {p95:.3} / {}",
                    opt(q.cleanup_displacement_mean_outside_contacts_m, 3)
                ),
                _ => "-".to_string(),
            }
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluation_cases_are_reproducible_on_two_surfaces_with_a_reachable_start() {
        let nav = apartment_nav(FIRST_EVAL_SEED).unwrap();
        let kinds: Vec<String> = ["bottle", "cup", "mouse"].iter().map(|s| s.to_string()).collect();
        let a = sample_scene_cases(&nav, FIRST_EVAL_SEED, &kinds, 1).unwrap();
        let b = sample_scene_cases(&nav, FIRST_EVAL_SEED, &kinds, 1).unwrap();
        assert_eq!(a, b);
        assert!(!a.is_empty());
        let meta = nav.scene().metadata.as_ref().unwrap();
        for c in &a {
            assert_ne!(c.from_surface, c.to_surface, "{c:?}");
            let fa = &meta.surface(&c.from_surface).unwrap().furniture;
            let fb = &meta.surface(&c.to_surface).unwrap().furniture;
            assert_ne!(fa, fb, "{c:?}");
            let start = Vec2::from_array(c.start);
            assert!(start.distance(Vec2::new(c.from[0], c.from[2])) > 1.0);
        }
        let other = sample_scene_cases(&nav, FIRST_EVAL_SEED, &kinds, 2).unwrap();
        assert_ne!(a, other, "the benchmark seed changes the draws");
    }

    #[test]
    fn the_summary_counts_failed_cases_as_unsuccessful() {
        let case = BenchmarkCase {
            id: "1-cup".into(),
            scene_seed: 1,
            object: "cup".into(),
            from: [0.0; 3],
            from_yaw_deg: 0.0,
            to: [1.0; 3],
            start: [0.0; 2],
            from_surface: "a".into(),
            to_surface: "b".into(),
            from_room: String::new(),
            to_room: String::new(),
            start_room: String::new(),
        };
        let ok = TaskMetrics { dist_m: 0.02, success: true, contact_rate: 1.0, ..TaskMetrics::default() };
        let reports = vec![
            CaseReport {
                case: case.clone(),
                metrics: Some(ok),
                error: None,
                error_kind: None,
                segments: 1,
                plan_ms: 0.0,
                route_m: 0.0,
                png: None,
            },
            CaseReport {
                case,
                metrics: None,
                error: Some("no grasp".into()),
                error_kind: Some("no_grasp".into()),
                segments: 0,
                plan_ms: 0.0,
                route_m: 0.0,
                png: None,
            },
        ];
        let s = summarize(&reports);
        assert_eq!((s.cases, s.completed), (2, 1));
        assert_eq!(s.success_rate, 0.5);
        assert_eq!(s.contact_rate, 0.5);
        assert_eq!(s.dist_m, 0.02);
        assert_eq!(s.failures, vec![("no_grasp".to_string(), 1)]);
        let md = markdown("t", &s, &reports);
        assert!(md.contains("| **mean** |") && md.contains("failed: no grasp"));
    }
}
