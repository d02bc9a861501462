//! SCoMoGen speed: one denoiser call (main branch; main + control), one full segment (all steps, both
//! branches, guidance with hints and scene points), and the peak memory of a sampler.
//! `cargo bench --bench scomogen` (release), candle single-threaded (as the plugin runs it). Weights
//! are random for the timings: the cost does not depend on them. Prints medians, GFLOP/s and the
//! ratio to this machine's nominal peak (2 cores x 2 AVX-512 FMA units x 16 lanes x 2 flops x 2.6 GHz
//! = 333 GFLOP/s).
//!
//! Then, on the shipped weights (when `assets/models/scomogen.safetensors` is there), the same walk
//! sampled two ways: the product's sampler and the paper's (1000 DDPM steps, classifier-free
//! guidance, 14,900 guidance iterations per segment), with the time per segment, their ratio and
//! the network's quality under each (`SCOMOGEN_PAPER=0` skips the paper run, which takes minutes;
//! the quality half needs `--features training`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use bevy::math::Vec3;
use bevy_hosig::diffusion::layout::{CONTROL_DIM, MASK_PELVIS, MASK_RIGHT};
use bevy_hosig::diffusion::model::{DTYPE, timestep_embedding};
use bevy_hosig::diffusion::sampler::{GuidanceConfig, Sampler, ScoMoGen, SegmentRequest};
use bevy_hosig::diffusion::{Denoiser, DenoiserInput, Mode, ScoMoGenConfig};
use bevy_hosig::motion::{ActionLabel, FEATURE_DIM, FeatureStats};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

/// Counts live heap bytes, to measure a sampler's peak memory.
struct Counting;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const PEAK_GFLOPS: f64 = 2.0 * 2.0 * 16.0 * 2.0 * 2.6;

fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` runs us too: keep that short.
    let quick = !std::env::args().any(|a| a == "--bench");
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { bevy_hosig::single_threaded_candle() };
    let runs = if quick { 1 } else { 15 };
    time_config("shipped", &ScoMoGenConfig::default(), runs);
    // The other recipes' shapes, from the configs shipped beside their weights (skipped without them).
    for name in ["scomogen_gait", "scomogen_path"] {
        let path = format!("{}/assets/models/{name}.json", env!("CARGO_MANIFEST_DIR"));
        let config = std::fs::read(&path).ok().and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok());
        match config.and_then(|v| serde_json::from_value::<ScoMoGenConfig>(v["config"].clone()).ok()) {
            Some(cfg) if !quick => time_config(name, &cfg, runs),
            Some(_) => {}
            None => println!("{name}: not timed ({path} missing or unreadable)"),
        }
    }
    paper_against_fast(quick);
}

/// Times one denoiser call, one segment and 5 s of motion of a model shaped like `cfg` (random weights).
fn time_config(name: &str, cfg: &ScoMoGenConfig, runs: usize) {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DTYPE, &dev);
    let model = Denoiser::new(cfg, vb.clone(), Some(vb.clone())).unwrap();
    let main_only = Denoiser::new(cfg, vb, None).unwrap();
    let params: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();

    let frames = Tensor::randn(0f32, 1.0, (1, cfg.window(), cfg.frame_input()), &dev).unwrap();
    let time = timestep_embedding(&[50.0], cfg.d_model, &dev).unwrap();
    let labels = Tensor::zeros((1, cfg.tokens()), DType::U32, &dev).unwrap();
    let hints = Tensor::randn(0f32, 1.0, (1, cfg.window(), cfg.hint_input()), &dev).unwrap();
    let call = |m: &Denoiser, h: Option<&Tensor>| {
        m.forward(&DenoiserInput { frames: &frames, time: &time, labels: &labels, hints: h }, Mode::Infer).unwrap()
    };
    let main_ms = median_ms(runs * 3, || drop(call(&main_only, None)));
    let both_ms = median_ms(runs * 3, || drop(call(&model, Some(&hints))));
    let (f_main, f_both) = (cfg.flops_per_call(false), cfg.flops_per_call(true));

    let stats = FeatureStats { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM], frames: 1 };
    let scomogen = Arc::new(ScoMoGen::from_parts(cfg.clone(), stats, model).unwrap());
    let l = cfg.window();
    let mut mask = vec![0u8; l];
    let mut controls = vec![0.0f32; l * CONTROL_DIM];
    for f in (cfg.prefix + 14..l).step_by(15) {
        mask[f] |= MASK_PELVIS;
        controls[f * CONTROL_DIM + 2] = 0.04 * f as f32;
        controls[f * CONTROL_DIM + 1] = 0.92;
    }
    mask[l - 30] |= MASK_RIGHT;
    // A wall of points beside the path, 2,000 of them.
    let scene_points: Vec<Vec3> =
        (0..2000).map(|i| Vec3::new(0.35, 0.2 + (i % 40) as f32 * 0.04, (i / 40) as f32 * 0.15)).collect();
    let request = SegmentRequest {
        prefix: vec![0.0; cfg.prefix * FEATURE_DIM],
        labels: vec![ActionLabel::Walk; l],
        controls,
        mask,
        headings: Vec::new(),
        scene_points,
        seed: 1,
        guidance: GuidanceConfig::default(),
    };
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let segment_ms = median_ms(runs.max(3) / 3 + 2, || {
        let mut s = Sampler::new(scomogen.clone(), request.clone()).unwrap();
        s.run_to_end().unwrap();
    });
    let peak_mb = (PEAK.load(Ordering::Relaxed) - base) as f64 / 1e6;
    let unguided_ms = median_ms(runs.max(3) / 3 + 2, || {
        let mut r = request.clone();
        r.guidance = GuidanceConfig::off();
        Sampler::new(scomogen.clone(), r).unwrap().run_to_end().unwrap();
    });
    let seconds_of_motion = cfg.frames as f64 / 30.0;
    println!(
        "{name} config: d={} layers={} tokens={} ({} frames/token), {} steps, hints {:?}; {:.2} M parameters ({:.1} MB f32)",
        cfg.d_model,
        cfg.layers,
        cfg.tokens(),
        cfg.frames_per_token,
        cfg.sample_steps,
        cfg.hint_entry,
        params as f64 / 1e6,
        params as f64 * 4.0 / 1e6
    );
    println!(
        "denoiser call, main branch:        {main_ms:7.2} ms median, {:.3} GFLOP, {:5.1} GFLOP/s ({:.1}% of peak)",
        f_main / 1e9,
        f_main / main_ms / 1e6,
        100.0 * f_main / main_ms / 1e6 / PEAK_GFLOPS
    );
    println!(
        "denoiser call, with the hint path: {both_ms:7.2} ms median, {:.3} GFLOP, {:5.1} GFLOP/s ({:.1}% of peak)",
        f_both / 1e9,
        f_both / both_ms / 1e6,
        100.0 * f_both / both_ms / 1e6 / PEAK_GFLOPS
    );
    println!(
        "segment ({} frames, {} steps, hints, guidance): {segment_ms:.1} ms median = {:.0}x real time; without guidance {unguided_ms:.1} ms",
        cfg.frames,
        cfg.sample_steps,
        seconds_of_motion * 1e3 / segment_ms
    );
    // The budget is for 5 s of motion, however many segments that takes.
    let per_5s = 150usize.div_ceil(cfg.frames);
    println!(
        "5 s of motion = {per_5s} segment(s): {:.1} ms with guidance ({:.1} ms without)",
        per_5s as f64 * segment_ms,
        per_5s as f64 * unguided_ms
    );
    println!("sampler peak heap above the loaded model: {peak_mb:.1} MB");
}

/// The quality half needs the evaluation code (feature `training`).
#[cfg(not(feature = "training"))]
fn paper_against_fast(_quick: bool) {
    println!("paper sampler: not compared (needs --features training for the quality measures)");
}

/// The shipped weights on one walk under the product's sampler and the paper's.
#[cfg(feature = "training")]
fn paper_against_fast(quick: bool) {
    use bevy::math::Vec2;
    use bevy_hosig::diffusion::autoregress::{WalkOptions, walk_along};
    use bevy_hosig::diffusion::sampler::SamplerKind;
    use bevy_hosig::eval::motion_quality::{add_walk, finish_blocks};
    use bevy_hosig::eval::realism::RealismReference;

    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/scomogen.safetensors"));
    let model = match ScoMoGen::load(path) {
        Ok(m) => Arc::new(m),
        Err(e) => return println!("paper sampler: not compared ({e})"),
    };
    if quick || std::env::var("SCOMOGEN_PAPER").is_ok_and(|v| v == "0") {
        return println!("paper sampler: skipped (cargo bench --bench scomogen runs it)");
    }
    let reference = RealismReference::load_cmu().ok();
    let points = [Vec2::ZERO, Vec2::new(1.5, 0.5), Vec2::new(3.0, 2.0), Vec2::new(3.5, 4.0)];
    let mut ms = Vec::new();
    let samplers = [
        ("product (8 DDIM steps)", SamplerKind::Fast),
        ("paper (1000 DDPM steps, CFG 2.5)", SamplerKind::Paper { cfg_scale: 2.5 }),
    ];
    for (name, sampler) in samplers {
        let opts = WalkOptions {
            speed: 1.1,
            label: ActionLabel::Walk,
            seed: 7,
            scene_points: Vec::new(),
            guidance: GuidanceConfig { sampler, ..GuidanceConfig::default() },
        };
        let walk = walk_along(Arc::clone(&model), &points, &opts).unwrap();
        let mut blocks = Default::default();
        add_walk(&mut blocks, &walk);
        let q = finish_blocks(blocks, reference.as_ref()).network;
        println!(
            "{name}: {:.0} ms per segment ({} segments); network: foot skating {:.3}, pelvis accel p95 {:.1} m/s^2, \
             pelvis jumps {}, feet below floor {:.3}, joint-limit frames {}, waypoint error {:.3} m, realism FD {}",
            walk.sample_ms_per_segment,
            walk.segments,
            q.foot_skating_ratio,
            q.pelvis_accel_p95_ms2,
            q.pelvis_jump_frames,
            q.feet_below_floor_rate,
            q.joint_limit_frames,
            q.waypoint_error_m.unwrap_or(f64::NAN),
            q.realism_fd.map_or("-".into(), |v| format!("{v:.2}")),
        );
        ms.push(walk.sample_ms_per_segment);
    }
    println!("paper sampler / product sampler, time per segment: {:.0}x", ms[1] / ms[0].max(1e-9));
}
