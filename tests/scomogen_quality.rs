//! The shipped SCoMoGen weights must earn their motion: on the network's own frames (no clean-up)
//! they beat the same model with random weights (`ScoMoGen::load_random`, `--model random`) by a
//! wide margin. The comparison is checked to fail when the model under test is the random one.

use std::path::Path;
use std::sync::Arc;

use bevy::math::Vec2;
use bevy_hosig::diffusion::autoregress::{WalkOptions, walk_along};
use bevy_hosig::diffusion::sampler::{GuidanceConfig, ScoMoGen};
use bevy_hosig::eval::motion_quality::{MotionQuality, add_walk, finish_blocks};
use bevy_hosig::eval::realism::RealismReference;
use bevy_hosig::motion::ActionLabel;

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/scomogen.safetensors");

fn network_block(model: ScoMoGen, reference: Option<&RealismReference>) -> MotionQuality {
    let model = Arc::new(model);
    let mut blocks = Default::default();
    for (seed, route) in
        [(7u64, vec![(0.0, 0.0), (1.5, 0.5), (3.0, 2.0), (3.5, 4.0)]), (3, vec![(0.0, 0.0), (3.0, 0.0), (4.0, 2.0)])]
    {
        let points: Vec<Vec2> = route.into_iter().map(|(x, z)| Vec2::new(x, z)).collect();
        let opts = WalkOptions {
            speed: 1.1,
            label: ActionLabel::Walk,
            seed,
            scene_points: Vec::new(),
            guidance: GuidanceConfig::default(),
        };
        add_walk(&mut blocks, &walk_along(model.clone(), &points, &opts).unwrap());
    }
    finish_blocks(blocks, reference).network
}

/// The measures on which the trained network must be at least 3 times better than random weights.
fn beats(candidate: &MotionQuality, random: &MotionQuality) -> Result<(), String> {
    let mut failures = Vec::new();
    let mut check = |name: &str, c: f64, r: f64| {
        if c * 3.0 > r {
            failures.push(format!("{name}: {c} vs random {r}"));
        }
    };
    check("head_accel_p95_ms2", candidate.head_accel_p95_ms2, random.head_accel_p95_ms2);
    check("wrist_accel_p95_ms2", candidate.wrist_accel_p95_ms2, random.wrist_accel_p95_ms2);
    check("joint_limit_frames", candidate.joint_limit_frames as f64, random.joint_limit_frames as f64);
    if let (Some(c), Some(r)) = (candidate.realism_fd, random.realism_fd) {
        check("realism_fd", c, r);
    }
    if failures.is_empty() { Ok(()) } else { Err(failures.join("; ")) }
}

#[test]
fn the_shipped_network_beats_random_weights_on_its_own_frames() {
    let reference = match RealismReference::load_cmu() {
        Ok(r) => Some(r),
        Err(e) => {
            eprintln!("realism distance not compared: {e}");
            None
        }
    };
    let trained = network_block(ScoMoGen::load(Path::new(MODEL)).unwrap(), reference.as_ref());
    let random = network_block(ScoMoGen::load_random(Path::new(MODEL), 16).unwrap(), reference.as_ref());
    let other_random = network_block(ScoMoGen::load_random(Path::new(MODEL), 17).unwrap(), reference.as_ref());
    eprintln!("trained: {trained:?}\nrandom: {random:?}");
    beats(&trained, &random).unwrap();
    // The same comparison fails for random weights: this test can fail.
    assert!(beats(&other_random, &random).is_err(), "random weights passed: {other_random:?}");
}
