//! `hosig motion` on the shipped SCoMoGen weights: the JSON contract, an animated GLB that loads, the
//! waypoints followed, and typed errors for bad input and bad model files.

use std::process::Command;

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/scomogen.safetensors");

fn hosig() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hosig"))
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hosig-motion-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn a_curved_walk_follows_its_waypoints_and_plays_back_as_gltf() {
    let out_glb = temp("walk.glb");
    let out = hosig()
        .args(["motion", "--waypoints", "0,0;2,0;3,1.5;3,3.5", "--seed", "3", "--json", "--model", MODEL, "--out"])
        .arg(&out_glb)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["frames", "segments", "sample_ms_per_segment", "realtime_factor"] {
        assert!(v[key].is_number(), "{key} missing: {v}");
    }
    // Both blocks, with the keys scripts read; `played` also says how far the clean-up moved joints.
    for block in ["network", "played"] {
        for key in [
            "foot_skating_ratio",
            "pelvis_accel_p95_ms2",
            "pelvis_accel_max_ms2",
            "pelvis_jump_frames",
            "waypoint_error_m",
            "feet_below_floor_rate",
            "feet_floating_rate",
            "joint_limit_frames",
        ] {
            assert!(v[block][key].is_number(), "{block}.{key} missing: {v}");
        }
        assert!(v[block].get("realism_fd").is_some() && v[block].get("realism_fd_floor").is_some(), "{v}");
    }
    assert!(v["played"]["cleanup_displacement_mean_m"].is_number(), "{v}");
    assert!(v["network"].get("cleanup_displacement_mean_m").is_none(), "{v}");
    // 6 m at 1.1 m/s is about 5.5 s plus a stand: two segments.
    assert!(v["frames"].as_u64().unwrap() > 150 && v["segments"].as_u64().unwrap() >= 2, "{v}");
    assert!(v["network"]["waypoint_error_m"].as_f64().unwrap() < 0.2, "{v}");
    let (doc, _, _) = gltf::import(&out_glb).unwrap();
    assert_eq!(doc.animations().count(), 1);
}

#[test]
fn bad_waypoints_and_model_files_are_one_line_errors() {
    let out =
        hosig().args(["motion", "--waypoints", "0,0", "--model", MODEL, "--out"]).arg(temp("x.glb")).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least two"), "{}", String::from_utf8_lossy(&out.stderr));
    let missing = temp("nothing.safetensors");
    let out = hosig()
        .args(["motion", "--waypoints", "0,0;1,1", "--model"])
        .arg(&missing)
        .arg("--out")
        .arg(temp("y.glb"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nothing"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
