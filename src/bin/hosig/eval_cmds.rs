//! The whole pipeline as one command (`generate`) and the paper's evaluation on our benchmark
//! (`eval`). The work is in `bevy_hosig::eval`; these only read arguments, load models and write files.

use crate::coords::{parse_xyz, parse_xz};
use crate::single_threaded_candle;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crate::models::{is_random, load_scomogen, load_sgap, realism_reference};
use bevy::math::{Vec2, Vec3};
use bevy_hosig::eval::cases::{BenchmarkOptions, FIRST_EVAL_SEED, markdown, nav_scene, run_benchmark, summarize};
use bevy_hosig::eval::motion_quality::finish_blocks;
use bevy_hosig::eval::{CaseSpec, measure_case, run_case};
use bevy_hosig::export::animated_glb;
use bevy_hosig::grasp::SgapModel;
use bevy_hosig::humanoid::build_humanoid_mesh;
use bevy_hosig::nav::PlannerConfig;
use bevy_hosig::nav::render::{DEFAULT_SCALE, Overlay, write_png};
use bevy_hosig::scene::gltf_load::load_gltf;
use bevy_hosig::skeleton::Skeleton;
use bevy_hosig::task::{TaskPlanner, TaskPlannerConfig};
use clap::{Args, ValueEnum};
use serde_json::json;

use crate::models::SGAP;
const SGAP_NOSCENE: &str = "assets/models/sgap_noscene.safetensors";

/// Which navigator plans the routes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Navigator {
    /// The paper's heuristic A* on the obstacle-aware map.
    Paper,
    /// Plain A* with a Euclidean heuristic (the ablation).
    Plain,
}

/// Models and switches shared by both commands.
#[derive(Args, Clone)]
pub struct PipelineArgs {
    /// SCoMoGen weights, or `random` (the shipped shapes with random weights: the ablation).
    #[arg(long, default_value = "assets/models/scomogen.safetensors")]
    model: PathBuf,
    /// Play the network's frames as they are: no root correction, key-pose blend, footsteps, arm IK
    /// or hand push-out; a held object rides on the network's own hand.
    #[arg(long)]
    no_cleanup: bool,
    /// SGAP weights, or `random` (the ablation); when the file is missing the grasp optimizer answers.
    #[arg(long, default_value = SGAP)]
    sgap: PathBuf,
    /// Use the grasp optimizer even when an SGAP model exists.
    #[arg(long)]
    optimizer: bool,
    /// Turn the scene guidance off (ablation): hands inside the scene are left there.
    #[arg(long)]
    no_scene_guidance: bool,
    /// SGAP without scene awareness (ablation): loads assets/models/sgap_noscene.safetensors.
    #[arg(long)]
    no_scene_aware_grasp: bool,
    #[arg(long, value_enum, default_value = "paper")]
    navigator: Navigator,
}

/// The planner and where its grasps come from (`sgap`, `sgap_noscene`, `optimizer`).
fn planner_of(a: &PipelineArgs, seed: u64) -> Result<(TaskPlanner, &'static str), String> {
    // Scene guidance acts on the played hands (the planner's default); the ablation turns it off.
    let mut config = TaskPlannerConfig { seed, scene_guidance: !a.no_scene_guidance, ..TaskPlannerConfig::default() };
    if a.navigator == Navigator::Plain {
        config.planner = PlannerConfig::plain();
    }
    let planner = TaskPlanner::new(config);
    if a.no_scene_aware_grasp {
        let path = Path::new(SGAP_NOSCENE);
        if !path.is_file() {
            return Err(format!(
                "--no-scene-aware-grasp needs {SGAP_NOSCENE} (train it with `hosig train sgap --no-scene --out {SGAP_NOSCENE}`)"
            ));
        }
        let model = SgapModel::load(path).map_err(|e| format!("{}: {e}", path.display()))?;
        return Ok((planner.with_sgap(Arc::new(model)), "sgap_noscene"));
    }
    if !a.optimizer && (a.sgap.is_file() || is_random(&a.sgap)) {
        let model = load_sgap(&a.sgap)?;
        return Ok((planner.with_sgap(Arc::new(model)), if is_random(&a.sgap) { "sgap_random" } else { "sgap" }));
    }
    Ok((planner, "optimizer"))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

#[derive(Args)]
pub struct GenerateArgs {
    /// Scene file (glTF/GLB; generated scenes carry their metadata).
    #[arg(long)]
    scene: PathBuf,
    /// Object kind: bottle, cup, mouse, book, bowl, can.
    #[arg(long)]
    object: String,
    /// The object's base centre now. The scene's object of that kind within 15 cm is moved; when
    /// there is none, one is put there.
    #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true)]
    from: Vec3,
    /// Where its base centre should end up.
    #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true)]
    to: Vec3,
    /// The character's floor position (default: a free standing point of the scene 1.5-4 m from
    /// the object).
    #[arg(long, value_parser = parse_xz, allow_hyphen_values = true)]
    start: Option<Vec2>,
    /// Sit down on this chair of the scene's metadata afterwards.
    #[arg(long)]
    sit: Option<String>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output animated GLB: the scene, our humanoid and the object.
    #[arg(long)]
    out: PathBuf,
    /// Top view of the route over the obstacle map.
    #[arg(long)]
    png: Option<PathBuf>,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Print the metrics as one JSON object.
    #[arg(long)]
    json: bool,
}

/// A free standing point of the scene's metadata for a character fetching an object at `object`:
/// the nearest one at least 1.5 m away (a real walk, not a step).
fn default_start(meta: Option<&bevy_hosig::scene::SceneMetadata>, object: Vec3) -> Result<Vec2, String> {
    let meta = meta.ok_or("the scene has no metadata: give --start X,Z")?;
    let o = Vec2::new(object.x, object.z);
    meta.free_points
        .iter()
        .map(|p| Vec2::from_array(*p))
        .filter(|p| p.distance(o) >= 1.5)
        .min_by(|a, b| a.distance(o).total_cmp(&b.distance(o)))
        .ok_or_else(|| "the scene has no free standing point 1.5 m from the object: give --start X,Z".to_string())
}

pub fn generate(a: GenerateArgs) -> Result<(), String> {
    single_threaded_candle();
    let loading = Instant::now();
    let scene = load_gltf(&a.scene).map_err(|e| format!("{}: {e}", a.scene.display()))?;
    let start = match a.start {
        Some(s) => s,
        None => default_start(scene.metadata.as_ref(), a.from)?,
    };
    let (planner, grasp_source) = planner_of(&a.pipeline, a.seed)?;
    let model = load_scomogen(&a.pipeline.model)?;
    let mut nav = nav_scene(scene).map_err(|e| e.to_string())?;
    let load_ms = loading.elapsed().as_secs_f64() * 1e3;
    let spec = CaseSpec {
        object: a.object.clone(),
        from: a.from,
        from_yaw: 0.0,
        to: a.to,
        turn: 0.0,
        start,
        sit: a.sit.clone(),
    };
    let run =
        run_case(&mut nav, &planner, &model, &spec, !a.pipeline.no_cleanup).map_err(|e| format!("generate: {e}"))?;
    let measuring = Instant::now();
    let mesh = build_humanoid_mesh(&Skeleton::canonical());
    let metrics = measure_case(&nav, &run, &mesh).map_err(|e| format!("generate: {e}"))?;
    let metrics_ms = measuring.elapsed().as_secs_f64() * 1e3;

    let writing = Instant::now();
    // The handled object is drawn by its track, not left standing in the scene.
    let mut shown = nav.scene().clone();
    shown.remove_object(run.object_id).map_err(|e| format!("generate: {e}"))?;
    let bytes = animated_glb(&run.clip, std::slice::from_ref(&run.track), Some(&shown))
        .map_err(|e| format!("generate: {e}"))?;
    write_file(&a.out, &bytes)?;
    if let Some(png) = &a.png {
        let mut paths = Vec::new();
        let mut key_points = Vec::new();
        for plan in std::iter::once(&run.plan).chain(run.sit_plan.as_ref()) {
            if let Some(r) = &plan.route {
                paths.push(r.floor_points());
            }
            key_points.extend(plan.key_points.iter().map(|k| k.position));
        }
        let overlay = Overlay { paths, key_points, marks: Vec::new() };
        if let Some(dir) = png.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        write_png(nav.map(), &overlay, DEFAULT_SCALE, png).map_err(|e| format!("{}: {e}", png.display()))?;
    }
    let write_ms = writing.elapsed().as_secs_f64() * 1e3;

    let mut blocks = Default::default();
    run.add_quality(nav.map().floor(), &mut blocks);
    let quality = finish_blocks(blocks, realism_reference().as_ref());
    let mut v = serde_json::to_value(&metrics).map_err(|e| e.to_string())?;
    if let Some(m) = v.as_object_mut() {
        m.remove("quality");
    }
    v["network"] = json!(quality.network);
    v["played"] = json!(quality.played);
    v["cleanup"] = json!(!a.pipeline.no_cleanup);
    let round1 = |x: f64| (x * 10.0).round() / 10.0;
    v["grasp_source"] = json!(grasp_source);
    v["object_added"] = json!(run.object_added);
    v["start"] = json!([start.x, start.y]);
    v["segments"] = json!(run.segments);
    v["plan_ms"] = json!(round1(run.plan_ms));
    v["load_ms"] = json!(round1(load_ms));
    v["metrics_ms"] = json!(round1(metrics_ms));
    v["write_ms"] = json!(round1(write_ms));
    v["route_m"] = json!(run.plan.route.as_ref().map_or(0.0, |r| (r.length as f64 * 1e3).round() / 1e3));
    v["out"] = json!(a.out.display().to_string());
    if a.json {
        println!("{v}");
    } else {
        println!(
            "{}: {} frames ({:.1} s), Dist {:.3} m ({}), scene penetration rate {:.3}, contact rate {:.3}, {:.0} ms ({grasp_source})",
            a.out.display(),
            metrics.frames,
            metrics.time_s,
            metrics.dist_m,
            if metrics.success { "success" } else { "miss" },
            metrics.scene_penetration_rate,
            metrics.contact_rate,
            metrics.wall_ms
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct EvalArgs {
    /// Number of evaluation scenes (seeds 100000, 100001, ...).
    #[arg(long, default_value_t = 10)]
    scenes: usize,
    /// Seed of the start and target draws.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Object kinds, one case per kind and scene.
    #[arg(long, default_value = "bottle,cup,mouse")]
    objects: String,
    /// First scene seed (evaluation seeds only, from 100000).
    #[arg(long, default_value_t = FIRST_EVAL_SEED)]
    first_scene_seed: u64,
    /// Worker threads (default: the available cores).
    #[arg(long)]
    workers: Option<usize>,
    /// Write the full report (cases and averages) as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write the tables as Markdown here.
    #[arg(long)]
    md: Option<PathBuf>,
    /// A top-view PNG of each case's route in this folder.
    #[arg(long)]
    png_dir: Option<PathBuf>,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
}

pub fn eval(a: EvalArgs) -> Result<(), String> {
    single_threaded_candle();
    let started = Instant::now();
    let kinds: Vec<String> = a.objects.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
    if kinds.is_empty() {
        return Err("--objects: no object kinds".into());
    }
    for k in &kinds {
        if !bevy_hosig::scene::objects::OBJECT_KINDS.contains(&k.as_str()) {
            return Err(format!("--objects: unknown object `{k}` (known: bottle, cup, mouse, book, bowl, can)"));
        }
    }
    let (planner, grasp_source) = planner_of(&a.pipeline, a.seed)?;
    let model = load_scomogen(&a.pipeline.model)?;
    let workers = a.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let options = BenchmarkOptions {
        scenes: a.scenes,
        first_scene_seed: a.first_scene_seed,
        seed: a.seed,
        kinds: kinds.clone(),
        workers,
        png_dir: a.png_dir.clone(),
        cleanup: !a.pipeline.no_cleanup,
    };
    let reference = realism_reference();
    let (tx, rx) = std::sync::mpsc::channel();
    let quiet = a.quiet;
    let printer = std::thread::spawn(move || {
        let t = Instant::now();
        let mut last = (0, 0, 0);
        for (done, total, failed) in rx {
            last = (done, total, failed);
            if !quiet {
                let width = 30usize;
                let filled = (done * width).checked_div(total).map_or(0, |f| f.min(width));
                eprint!(
                    "\reval [{}{}] {done}/{total} cases, {failed} failed, {:.0} s ",
                    "#".repeat(filled),
                    "-".repeat(width - filled),
                    t.elapsed().as_secs_f64()
                );
                let _ = std::io::stderr().flush();
            }
        }
        if !quiet && last.1 > 0 {
            eprintln!();
        }
    });
    let reports = run_benchmark(&options, Arc::new(planner), model, Some(tx)).map_err(|e| format!("eval: {e}"));
    let _ = printer.join();
    let run = reports?;
    let reports = run.reports;
    let quality = finish_blocks(run.quality, reference.as_ref());
    let mut summary = summarize(&reports);
    summary.network = Some(quality.network);
    summary.played = Some(quality.played);
    let settings = json!({
        "scenes": a.scenes,
        "first_scene_seed": a.first_scene_seed,
        "seed": a.seed,
        "objects": kinds,
        "workers": workers,
        "grasp_source": grasp_source,
        "scene_guidance": !a.pipeline.no_scene_guidance,
        "cleanup": !a.pipeline.no_cleanup,
        "model": a.pipeline.model.display().to_string(),
        "navigator": format!("{:?}", a.pipeline.navigator).to_lowercase(),
        "seconds": (started.elapsed().as_secs_f64() * 10.0).round() / 10.0,
    });
    if let Some(path) = &a.json {
        let report = json!({ "settings": settings, "summary": summary, "cases": reports });
        let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
        write_file(path, text.as_bytes())?;
    }
    if let Some(path) = &a.md {
        let title = format!(
            "hosig eval: {} scenes x {}, seed {}, grasps {grasp_source}, scene guidance {}, navigator {}, clean-up {}, model {}",
            a.scenes,
            kinds.join("/"),
            a.seed,
            if a.pipeline.no_scene_guidance { "off" } else { "on" },
            format!("{:?}", a.pipeline.navigator).to_lowercase(),
            if a.pipeline.no_cleanup { "off" } else { "on" },
            a.pipeline.model.display()
        );
        write_file(path, markdown(&title, &summary, &reports).as_bytes())?;
    }
    let mut line = serde_json::to_value(&summary).map_err(|e| e.to_string())?;
    line["settings"] = settings;
    println!("{line}");
    Ok(())
}
