//! The corpus as `hosig corpus build` makes it, at a small size: the JSON contract, the quality bars
//! of the corpus issue on the synthesized clips, and determinism. Needs the CMU capture (skips
//! otherwise); `corpus_fixture_*` runs on the small committed fixture and always runs.

use std::path::Path;
use std::process::Command;

use bevy_hosig::corpus::ClipSource;
use bevy_hosig::corpus::quality::{QualitySummary, check_clip};
use bevy_hosig::corpus::real::default_cmu_root;
use bevy_hosig::corpus::windows::{CorpusData, load_clips, load_manifest};
use bevy_hosig::skeleton::Skeleton;

fn hosig() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hosig"))
}

#[test]
fn corpus_build_prints_the_contract_and_meets_the_quality_bars() {
    let cmu = default_cmu_root();
    if !cmu.is_dir() {
        eprintln!("skipping: CMU mocap not found at {}", cmu.display());
        return;
    }
    let tmp = std::env::temp_dir().join(format!("hosig_corpus_build_{}", std::process::id()));
    let build = |dir: &Path| {
        let out = hosig()
            .args(["corpus", "build", "--json", "--locomotion-minutes", "1", "--pick-place-minutes", "1"])
            .args(["--sit-minutes", "1", "--out"])
            .arg(dir)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let (a, b) = (tmp.join("a"), tmp.join("b"));
    let summary = build(&a);
    for label in ["walk", "turn", "reach", "grasp", "carry", "place", "sit_down", "sit", "stand_up", "idle"] {
        assert!(summary["minutes"][label].as_f64().unwrap() > 0.0, "no {label} frames: {summary}");
    }
    assert!(summary["windows"].as_u64().unwrap() > 0);
    assert!(summary["real_minutes"].as_f64().unwrap() > 3.0);
    let synthetic = summary["synthetic_minutes"].as_f64().unwrap();
    assert!((2.5..4.0).contains(&synthetic), "{synthetic} synthetic minutes for 3 requested");

    let clips = load_clips(&a).unwrap();
    let skeleton = Skeleton::canonical();
    let limits = |p: &bevy_hosig::skeleton::Pose| {
        bevy_hosig::skeleton::limits::limit_violations(p).iter().map(|(_, r)| *r).fold(0.0f32, f32::max)
    };
    let quality: Vec<_> = clips.iter().map(|c| check_clip(c, &skeleton, Some(&limits))).collect();
    let (_, synth) = QualitySummary::by_source(&clips, &quality);
    assert!(synth.foot_skating_ratio <= 0.08, "synthetic foot skating {}", synth.foot_skating_ratio);
    assert!(synth.max_grasp_distance < 0.01, "hand-to-object at grasp {}", synth.max_grasp_distance);
    assert_eq!(synth.nonfinite_clips, 0);
    assert!(clips.iter().filter(|c| c.source == ClipSource::Synthetic).any(|c| !c.grasps.is_empty()));
    assert!(clips.iter().any(|c| c.seat_height.is_some()));

    // Deterministic: a second build gives the same manifest and features.
    build(&b);
    let (ma, mb) = (load_manifest(&a).unwrap(), load_manifest(&b).unwrap());
    assert_eq!(serde_json::to_string(&ma).unwrap(), serde_json::to_string(&mb).unwrap());
    assert_eq!(std::fs::read(a.join("features.f32")).unwrap(), std::fs::read(b.join("features.f32")).unwrap());
    std::fs::remove_dir_all(&tmp).ok();
}

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/corpus_small");

#[test]
fn corpus_fixture_loads_and_its_clips_pass_the_checks() {
    let dir = Path::new(FIXTURE);
    let data = CorpusData::load(dir).unwrap();
    assert!(!data.manifest.windows.is_empty());
    let clips = load_clips(dir).unwrap();
    let skeleton = Skeleton::canonical();
    for c in &clips {
        let q = check_clip(c, &skeleton, None);
        assert!(q.finite, "{}", c.clip.name);
        assert!(q.foot_skating_ratio <= 0.08, "{}: skating {}", c.clip.name, q.foot_skating_ratio);
        assert!(q.max_grasp_distance < 0.01, "{}: grasp distance {}", c.clip.name, q.max_grasp_distance);
    }
    for w in &data.manifest.windows {
        let (controls, mask) = data.window_controls(w);
        assert_eq!(mask.len(), data.manifest.spec.len());
        assert!(controls.iter().all(|v| v.is_finite()));
    }
}

/// Regenerates the fixture from a built corpus:
/// `hosig corpus build --out target/corpus` then
/// `cargo test --test corpus_build -- --ignored write_corpus_fixture`.
#[test]
#[ignore]
fn write_corpus_fixture() {
    let source = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/target/corpus"));
    let clips = load_clips(source).unwrap();
    let shortest = |pred: &dyn Fn(&bevy_hosig::corpus::CorpusClip) -> bool| {
        clips
            .iter()
            .filter(|c| pred(c) && c.clip.frame_count() >= 180)
            .min_by_key(|c| c.clip.frame_count())
            .cloned()
            .expect("a matching clip")
    };
    let picked = vec![
        shortest(&|c| !c.grasps.is_empty()),
        shortest(&|c| c.seat_height.is_some()),
        shortest(&|c| c.source == ClipSource::Synthetic && c.object.is_none() && c.seat_height.is_none()),
    ];
    let spec = bevy_hosig::corpus::windows::WindowSpec { stride: 60, ..Default::default() };
    let dir = Path::new(FIXTURE);
    let _ = std::fs::remove_dir_all(dir);
    bevy_hosig::corpus::windows::save_corpus(dir, &picked, &spec, 1, &Skeleton::canonical()).unwrap();
}

/// Lists the clips of a built corpus that fail a check (diagnostics):
/// `cargo test --test corpus_build -- --ignored list_corpus_outliers --nocapture`.
#[test]
#[ignore]
fn list_corpus_outliers() {
    let source = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/target/corpus"));
    let clips = load_clips(source).unwrap();
    let skeleton = Skeleton::canonical();
    let limits = |p: &bevy_hosig::skeleton::Pose| {
        bevy_hosig::skeleton::limits::limit_violations(p).iter().map(|(_, r)| *r).fold(0.0f32, f32::max)
    };
    for c in &clips {
        let q = check_clip(c, &skeleton, Some(&limits));
        if q.max_joint_step > 0.2 || q.limit_violation_frames > 0 || q.max_grasp_distance > 0.008 {
            println!("{} ({:?}): {:?}", c.clip.name, c.source, q);
        }
    }
}
