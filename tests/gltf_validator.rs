//! Every kind of GLB we write passes the Khronos glTF validator (npm package `gltf-validator`) with no
//! error and no warning: the humanoid, a procedural scene, an animated result (what `hosig motion`
//! and `hosig generate` write: humanoid, objects, scene) and a grasp pose.
//!
//! The validator runs on Node.js. The test looks for the package in `$GLTF_VALIDATOR_DIR` (a folder
//! holding `node_modules/gltf-validator`) or in `~/.cache/bevy_hosig/npm` (where `.ci/run` installs
//! it), and says why it skipped when `node` or the package is missing.

use std::path::PathBuf;
use std::process::Command;

use bevy::math::Vec3;
use bevy_hosig::export::animated_glb;
use bevy_hosig::grasp::select::grasp_glb;
use bevy_hosig::grasp::{GraspObject, ObjectPose};
use bevy_hosig::humanoid::humanoid_glb;
use bevy_hosig::motion::{ActionLabel, MotionClip, ObjectTrack};
use bevy_hosig::procedural::{ApartmentConfig, generate_apartment};
use bevy_hosig::skeleton::{Pose, Skeleton, standing_pose};

const SCRIPT: &str = r#"
const validator = require('gltf-validator');
const fs = require('fs');
(async () => {
  for (const f of process.argv.slice(2)) {
    const r = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)), { maxIssues: 100 });
    const issues = r.issues.messages.filter(m => m.severity <= 1).map(m => `${m.code} at ${m.pointer || '-'}: ${m.message}`);
    console.log(JSON.stringify({ file: f, errors: r.issues.numErrors, warnings: r.issues.numWarnings, issues }));
  }
})().catch(e => { console.error(e); process.exit(2); });
"#;

/// The folder whose `node_modules` holds the validator, or why there is none.
fn validator_dir() -> Result<PathBuf, String> {
    if Command::new("node").arg("--version").output().map(|o| !o.status.success()).unwrap_or(true) {
        return Err("node is not installed".into());
    }
    let dir = match std::env::var_os("GLTF_VALIDATOR_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(std::env::var_os("HOME").ok_or("HOME is not set")?).join(".cache/bevy_hosig/npm"),
    };
    if dir.join("node_modules/gltf-validator/package.json").is_file() {
        Ok(dir)
    } else {
        Err(format!("no gltf-validator in {} (npm install --prefix {} gltf-validator)", dir.display(), dir.display()))
    }
}

fn walk_clip(frames: usize) -> MotionClip {
    let skeleton = Skeleton::canonical();
    let poses: Vec<Pose> = (0..frames)
        .map(|f| {
            let mut pose = standing_pose(&skeleton);
            pose.root_translation.z += f as f32 * 0.04;
            pose
        })
        .collect();
    MotionClip::from_poses("walk", &poses, ActionLabel::Walk)
}

#[test]
fn every_glb_we_write_passes_the_khronos_validator() {
    let dir = match validator_dir() {
        Ok(d) => d,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let out = std::env::temp_dir().join(format!("hosig_gltf_validator_{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let skeleton = Skeleton::canonical();
    let apartment = generate_apartment(3, &ApartmentConfig::default()).unwrap();
    let scene = apartment.to_scene().unwrap();
    let clip = walk_clip(20);
    let track = ObjectTrack {
        kind: "bottle".into(),
        size: Vec3::new(0.07, 0.25, 0.07),
        positions: (0..20).map(|f| Vec3::new(0.3, 0.9, f as f32 * 0.04)).collect(),
        rotations: vec![Default::default(); 20],
    };
    let bottle = GraspObject::new("bottle").unwrap();
    let files = [
        ("humanoid.glb", humanoid_glb(&skeleton).unwrap()),
        ("scene.glb", apartment.to_glb().unwrap()),
        ("result.glb", animated_glb(&clip, &[track], Some(&scene)).unwrap()),
        ("motion.glb", animated_glb(&clip, &[], None).unwrap()),
        (
            "grasp.glb",
            grasp_glb(&standing_pose(&skeleton), &bottle, &ObjectPose::new(Vec3::new(0.3, 0.9, 0.4), 0.0)).unwrap(),
        ),
    ];
    let mut paths = Vec::new();
    for (name, bytes) in &files {
        let p = out.join(name);
        std::fs::write(&p, bytes).unwrap();
        paths.push(p);
    }
    // The shipped humanoid too: it must be what `hosig make-humanoid` writes today.
    paths.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models/humanoid.glb"));
    let script = out.join("validate.js");
    std::fs::write(&script, SCRIPT).unwrap();
    let output = Command::new("node")
        .arg(&script)
        .args(&paths)
        .env("NODE_PATH", dir.join("node_modules"))
        .output()
        .expect("node runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "the validator failed: {}", String::from_utf8_lossy(&output.stderr));
    let reports: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(reports.len(), paths.len(), "{stdout}");
    for r in &reports {
        eprintln!("{r}");
        assert_eq!(r["errors"], 0, "{r}");
        assert_eq!(r["warnings"], 0, "{r}");
    }
    std::fs::remove_dir_all(&out).unwrap();
}
