//! `hosig generate` and `hosig eval` on the shipped models: the JSON contract of the issue, an
//! animated GLB that loads with the `gltf` crate, and one-line typed errors for bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

use bevy_hosig::eval::cases::{nav_scene, sample_scene_cases};
use bevy_hosig::scene::gltf_load::load_gltf;

/// The keys `hosig generate --json` must print (issue 8).
const KEYS: [&str; 12] = [
    "dist_m",
    "time_s",
    "success",
    "scene_penetration_rate",
    "scene_penetration_mean",
    "scene_penetration_max",
    "contact_rate",
    "object_penetration_mean",
    "object_penetration_max",
    "foot_skating_ratio",
    "waypoint_error_m",
    "wall_ms",
];

fn hosig() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hosig"));
    // The default model paths are relative to the repository root.
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn temp_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hosig-generate-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small two-room apartment written by `hosig make-scene`.
fn small_scene(dir: &Path) -> PathBuf {
    let glb = dir.join("scene.glb");
    let out = hosig()
        .args(["make-scene", "--seed", "7", "--width", "8", "--depth", "6", "--rooms", "2", "--out"])
        .arg(&glb)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    glb
}

fn xyz(v: [f32; 3]) -> String {
    format!("{},{},{}", v[0], v[1], v[2])
}

#[test]
fn generate_moves_an_object_and_writes_a_playable_glb_with_the_metrics() {
    let dir = temp_dir();
    let scene = small_scene(&dir);
    // A start, a target and a character start the benchmark would draw in this scene.
    let nav = nav_scene(load_gltf(&scene).unwrap()).unwrap();
    let cases = sample_scene_cases(&nav, 7, &["bottle".to_string()], 1).unwrap();
    let case = cases.first().expect("a bottle case in the small scene");
    let out_glb = dir.join("result.glb");
    let png = dir.join("route.png");
    let out = hosig()
        .arg("generate")
        .arg("--scene")
        .arg(&scene)
        .args(["--object", "bottle", "--from", &xyz(case.from), "--to", &xyz(case.to)])
        .args(["--start", &format!("{},{}", case.start[0], case.start[1]), "--seed", "1", "--json"])
        .arg("--out")
        .arg(&out_glb)
        .arg("--png")
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "one JSON object: {stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    for key in KEYS {
        match key {
            "success" => assert!(v[key].is_boolean(), "{key}: {v}"),
            _ => assert!(v[key].as_f64().is_some_and(|x| x.is_finite() && x >= 0.0), "{key}: {v}"),
        }
    }
    for rate in ["scene_penetration_rate", "contact_rate", "foot_skating_ratio"] {
        assert!(v[rate].as_f64().unwrap() <= 1.0, "{rate}: {v}");
    }
    assert!(v["time_s"].as_f64().unwrap() > 1.0, "{v}");
    assert!(["sgap", "optimizer"].contains(&v["grasp_source"].as_str().unwrap()), "{v}");
    let (doc, _, _) = gltf::import(&out_glb).unwrap();
    assert_eq!(doc.animations().count(), 1);
    assert!(doc.nodes().any(|n| n.name() == Some("object:bottle:0")));
    assert!(doc.nodes().any(|n| n.name() == Some("scene")));
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // The network's own frames and the played ones, measured alike.
    for block in ["network", "played"] {
        for key in
            ["foot_skating_ratio", "pelvis_accel_p95_ms2", "pelvis_jump_frames", "wrist_error_m", "waypoint_error_m"]
        {
            assert!(v[block][key].is_number(), "{block}.{key}: {v}");
        }
    }
    assert!(v["played"]["cleanup_displacement_mean_m"].as_f64().unwrap() > 0.0, "{v}");

    // Without the clean-up a character plays the network's frames: nothing moved them.
    let out = hosig()
        .arg("generate")
        .arg("--scene")
        .arg(&scene)
        .args(["--object", "bottle", "--from", &xyz(case.from), "--to", &xyz(case.to)])
        .args(["--start", &format!("{},{}", case.start[0], case.start[1]), "--seed", "1", "--json", "--no-cleanup"])
        .arg("--out")
        .arg(dir.join("raw.glb"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let raw: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(raw["cleanup"], false, "{raw}");
    assert_eq!(raw["played"]["cleanup_displacement_mean_m"].as_f64(), Some(0.0), "{raw}");
    assert_eq!(raw["played"]["pelvis_accel_p95_ms2"], raw["network"]["pelvis_accel_p95_ms2"], "{raw}");
}

#[test]
fn generate_with_an_unknown_object_is_a_one_line_error() {
    let dir = temp_dir().join("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = small_scene(&dir);
    let out = hosig()
        .arg("generate")
        .arg("--scene")
        .arg(&scene)
        .args(["--object", "banana", "--from", "1,0.8,1", "--to", "2,0.8,2", "--start", "1,1", "--json", "--out"])
        .arg(dir.join("x.glb"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown object `banana`"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn eval_on_one_scene_writes_the_report_with_the_averages() {
    let dir = temp_dir().join("eval");
    let (json_path, md_path, png_dir) = (dir.join("report.json"), dir.join("report.md"), dir.join("png"));
    let out = hosig()
        .args(["eval", "--scenes", "1", "--seed", "1", "--objects", "bottle", "--quiet", "--json"])
        .arg(&json_path)
        .arg("--md")
        .arg(&md_path)
        .arg("--png-dir")
        .arg(&png_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let line: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(line["cases"], 1, "{line}");
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&json_path).unwrap()).unwrap();
    let cases = report["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 1);
    assert!(cases[0]["case"]["scene_seed"].as_u64().unwrap() >= 100_000, "evaluation seeds only");
    // A case either has the metrics or says why it failed.
    match cases[0]["metrics"].as_object() {
        Some(m) => {
            for key in KEYS {
                assert!(m.contains_key(key), "{key}: {m:?}");
            }
            assert!(png_dir.join("100000-bottle.png").is_file());
        }
        None => assert!(cases[0]["error"].is_string(), "{}", cases[0]),
    }
    for key in ["success_rate", "dist_m", "scene_penetration_rate", "contact_rate", "foot_skating_ratio", "wall_ms"] {
        assert!(report["summary"][key].is_number(), "{key}: {}", report["summary"]);
    }
    let md = std::fs::read_to_string(&md_path).unwrap();
    assert!(md.contains("| **mean** |") && md.contains("100000-bottle"), "{md}");
}

#[test]
fn eval_refuses_unknown_objects_in_one_line() {
    let out = hosig().args(["eval", "--scenes", "1", "--objects", "bottle,banana"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown object `banana`") && err.lines().count() == 1, "{err}");
}
