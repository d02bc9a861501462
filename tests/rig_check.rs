//! `hosig rig-check`: the joint map of a skinned glTF rig (built-in or matched from the joint names),
//! its JSON contract, and one-line errors for files that are missing, not glTF or without a skin.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use bevy_hosig::rig::RigMap;
use bevy_hosig::rig::gltf_rig::rig_from_gltf;
use bevy_hosig::rig::names::match_joints;
use bevy_hosig::skeleton::{BODY_JOINTS, JOINT_COUNT, JOINT_NAMES};

fn rig_check(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hosig")).arg("rig-check").args(args).output().unwrap()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hosig-rig-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn male_base_mesh() -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets/rigs/male_base_mesh.glb");
    if !path.exists() {
        eprintln!("skipping: {} is absent", path.display());
        return None;
    }
    Some(path)
}

fn json_of(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "one JSON object: {stdout}");
    serde_json::from_str(&stdout).unwrap()
}

/// The command failed with one line on stderr mentioning `needle`, and did not panic.
fn assert_clean_failure(out: &Output, needle: &str) {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(needle) && !err.contains("panicked"), "{err}");
}

#[test]
fn the_rigify_base_mesh_resolves_every_canonical_joint() {
    let Some(path) = male_base_mesh() else { return };
    let v = json_of(&rig_check(&[path.to_str().unwrap(), "--json"]));
    assert_eq!(v["map"], "rigify");
    assert_eq!(v["missing"].as_array().unwrap().len(), 0, "{v}");
    let matched = v["matched"].as_object().unwrap();
    assert_eq!(matched.len(), JOINT_COUNT);
    assert_eq!(matched["left_hip"], "thigh.L");
    assert_eq!(matched["right_index3"], "f_index.03.R");
    // The text report says the same.
    let out = rig_check(&[path.to_str().unwrap()]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("\"rigify\"") && text.contains("missing: none"), "{text}");
}

#[test]
fn the_name_matcher_agrees_with_the_rigify_map_on_the_base_mesh() {
    let Some(path) = male_base_mesh() else { return };
    let rig = rig_from_gltf(&path).unwrap();
    let want = RigMap::rigify().resolve(&rig);
    let got = match_joints(&rig.names, &rig.parents);
    for j in 0..JOINT_COUNT {
        if got.joints[j] != want[j] {
            let name = |k: Option<usize>| k.map_or("-", |k| rig.names[k].as_str());
            // Body joints must agree; fingers may differ only by being unmatched.
            assert!(
                j >= BODY_JOINTS && got.joints[j].is_none(),
                "{}: {} vs {}",
                JOINT_NAMES[j],
                name(got.joints[j]),
                name(want[j])
            );
        }
    }
    assert_eq!(got.body_joints_matched(), BODY_JOINTS);
}

/// A skinned glTF (JSON, no buffers) with VRM joint names: (name, parent, translation).
fn write_vrm_rig(path: &Path) {
    let mut joints: Vec<(String, Option<usize>, [f32; 3])> = vec![
        ("J_Bip_C_Hips".into(), None, [0.0, 1.0, 0.0]),
        ("J_Bip_C_Spine".into(), Some(0), [0.0, 0.1, 0.0]),
        ("J_Bip_C_Chest".into(), Some(1), [0.0, 0.15, 0.0]),
        ("J_Bip_C_UpperChest".into(), Some(2), [0.0, 0.15, 0.0]),
        ("J_Bip_C_Neck".into(), Some(3), [0.0, 0.15, 0.0]),
        ("J_Bip_C_Head".into(), Some(4), [0.0, 0.1, 0.0]),
    ];
    for (s, x) in [("L", 1.0f32), ("R", -1.0)] {
        let at = |joints: &Vec<(String, Option<usize>, [f32; 3])>, n: &str| joints.iter().position(|j| j.0 == n);
        let chain = [
            ("Shoulder", "J_Bip_C_UpperChest".to_string(), [0.05 * x, 0.1, 0.0]),
            ("UpperArm", format!("J_Bip_{s}_Shoulder"), [0.1 * x, 0.0, 0.0]),
            ("LowerArm", format!("J_Bip_{s}_UpperArm"), [0.28 * x, 0.0, 0.0]),
            ("Hand", format!("J_Bip_{s}_LowerArm"), [0.25 * x, 0.0, 0.0]),
            ("UpperLeg", "J_Bip_C_Hips".to_string(), [0.09 * x, -0.05, 0.0]),
            ("LowerLeg", format!("J_Bip_{s}_UpperLeg"), [0.0, -0.43, 0.0]),
            ("Foot", format!("J_Bip_{s}_LowerLeg"), [0.0, -0.42, 0.0]),
        ];
        for (bone, parent, t) in chain {
            let p = at(&joints, &parent);
            joints.push((format!("J_Bip_{s}_{bone}"), p, t));
        }
    }
    let nodes: Vec<serde_json::Value> = (0..joints.len())
        .map(|k| {
            let children: Vec<usize> = (0..joints.len()).filter(|&c| joints[c].1 == Some(k)).collect();
            let mut node = serde_json::json!({ "name": joints[k].0, "translation": joints[k].2 });
            if !children.is_empty() {
                node["children"] = serde_json::json!(children);
            }
            node
        })
        .collect();
    let doc = serde_json::json!({
        "asset": { "version": "2.0" },
        "nodes": nodes,
        "scenes": [{ "nodes": [0] }],
        "scene": 0,
        "skins": [{ "joints": (0..joints.len()).collect::<Vec<_>>() }],
    });
    std::fs::write(path, doc.to_string()).unwrap();
}

#[test]
fn a_vrm_rig_gets_a_matched_map() {
    let path = temp("vrm.gltf");
    write_vrm_rig(&path);
    let v = json_of(&rig_check(&[path.to_str().unwrap(), "--json"]));
    assert_eq!(v["map"], "auto", "{v}");
    let matched = v["matched"].as_object().unwrap();
    assert_eq!(matched["pelvis"], "J_Bip_C_Hips");
    assert_eq!(matched["left_collar"], "J_Bip_L_Shoulder");
    assert_eq!(matched["right_shoulder"], "J_Bip_R_UpperArm");
    assert_eq!(matched["spine3"], "J_Bip_C_UpperChest");
    let missing: Vec<&str> = v["missing"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
    // No toes and no fingers in this rig.
    assert!(missing.contains(&"left_foot") && missing.contains(&"right_index1"), "{missing:?}");
    assert_eq!(matched.len() + missing.len(), JOINT_COUNT);
}

#[test]
fn unreadable_files_are_one_line_errors() {
    let absent = temp("absent.glb");
    assert_clean_failure(&rig_check(&[absent.to_str().unwrap(), "--json"]), "absent.glb");
    let garbage = temp("garbage.glb");
    std::fs::write(&garbage, b"not a glTF file").unwrap();
    assert_clean_failure(&rig_check(&[garbage.to_str().unwrap()]), "garbage.glb");
    let unskinned = temp("unskinned.gltf");
    let doc = r#"{"asset":{"version":"2.0"},"nodes":[{"name":"Hips"}],"scenes":[{"nodes":[0]}]}"#;
    std::fs::write(&unskinned, doc).unwrap();
    assert_clean_failure(&rig_check(&[unskinned.to_str().unwrap(), "--json"]), "no skin");
}

#[test]
fn the_png_draws_the_rig_in_a_stride_beside_ours() {
    // Our own humanoid ships with the crate: no skip.
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/humanoid.glb");
    let png = std::env::temp_dir().join(format!("hosig_rig_check_{}.png", std::process::id()));
    let out = rig_check(&[rig.to_str().unwrap(), "--png", png.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(&png).unwrap().to_rgb8();
    let _ = std::fs::remove_file(&png);
    assert_eq!(img.dimensions(), (960, 560));
    // Left bones blue, right bones red, in both figures (each half of the picture).
    let count = |x0: u32, colour: [u8; 3]| {
        img.enumerate_pixels().filter(|(x, y, p)| *y > 60 && (x0..x0 + 480).contains(x) && p.0 == colour).count()
    };
    for half in [0, 480] {
        assert!(count(half, [40, 90, 200]) > 500 && count(half, [200, 60, 40]) > 500, "half at {half}");
    }
}
