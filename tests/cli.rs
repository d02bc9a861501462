//! The `hosig` command-line contract that scripts depend on.

use std::path::Path;
use std::process::Command;

fn hosig() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hosig"))
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hosig-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn every_subcommand_has_help() {
    for sub in ["import-bvh", "info", "make-humanoid"] {
        let out = hosig().args([sub, "--help"]).output().unwrap();
        assert!(out.status.success(), "{sub}");
        assert!(String::from_utf8_lossy(&out.stdout).contains("Usage"), "{sub}");
    }
}

#[test]
fn a_malformed_bvh_exits_non_zero_with_one_line_naming_file_and_line() {
    let bad = temp("bad.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zero\n").unwrap();
    let out = hosig()
        .args(["import-bvh", bad.to_str().unwrap(), "--out", temp("bad.json").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("bad.bvh") && lines[0].contains("line 4"), "{err}");
}

#[test]
fn import_then_info_reports_the_contract_fields() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/cmu-mocap/mb-hahne-2010/07_01.bvh");
    if !src.exists() {
        eprintln!("skipping: {} is absent", src.display());
        return;
    }
    let clip = temp("walk.json");
    let out = hosig().args(["import-bvh", src.to_str().unwrap(), "--out", clip.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = hosig().args(["info", clip.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fps"], 30.0);
    assert_eq!(v["joints"], 52);
    assert!(v["frames"].as_u64().unwrap() > 60);
    let speed = v["mean_root_speed"].as_f64().unwrap();
    assert!((1.0..=1.6).contains(&speed), "{speed}");
    assert!((v["duration_s"].as_f64().unwrap() - (v["frames"].as_f64().unwrap() - 1.0) / 30.0).abs() < 1e-3);
}

#[test]
fn the_shipped_walk_clip_is_valid() {
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/motions/cmu_07_01_walk.hclip");
    let out = hosig().args(["info", clip.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["mean_root_speed"].as_f64().unwrap() > 1.0);
}

/// `hosig grasp` on the shipped SGAP model: the JSON contract, a picture of the chosen pose, and a
/// missing model file as a one-line error naming it (never a silent switch to the optimizer).
#[test]
fn grasp_prints_its_contract_writes_a_png_and_names_a_missing_model() {
    let scene = temp("grasp_scene.glb");
    let out = hosig().args(["make-scene", "--seed", "100003", "--json", "--out"]).arg(&scene).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let bottle = meta["objects"].as_array().unwrap().iter().find(|o| o["kind"] == "bottle").expect("a bottle");
    let p: Vec<f64> = bottle["position"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let at = format!("{},{},{}", p[0], p[1], p[2]);
    let yaw = bottle["yaw_deg"].as_f64().unwrap().to_string();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/sgap.safetensors");
    let png = temp("grasp.png");
    let out = hosig()
        .args(["grasp", "--object", "bottle", "--at", &at, "--yaw", &yaw, "--json", "--scene"])
        .arg(&scene)
        .arg("--model")
        .arg(&model)
        .arg("--png")
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["anchors", "candidates", "chosen", "scene_penetration", "contact", "grasp_ms"] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["candidates"], 10);
    assert_eq!(v["contact"], true);
    let picture = image::open(&png).expect("a PNG");
    assert!(picture.width() > 200 && picture.height() > 200);

    let out = hosig()
        .args(["grasp", "--object", "bottle", "--at", &at, "--scene"])
        .arg(&scene)
        .args(["--model", "no/such/sgap.safetensors"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no/such/sgap.safetensors") && err.trim().lines().count() == 1, "{err}");
}
