//! Imports every real CMU clip in ../shared (skipped with a message when it is absent, as on a user's
//! machine) and checks what the foundation promises about them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bevy::math::Vec3;
use bevy_hosig::bvh::{BvhImportOptions, import_bvh_file};
use bevy_hosig::motion::{ActionLabel, decode_clip, decode_positions, encode_clip};
use bevy_hosig::rig::gltf_rig::rig_from_gltf;
use bevy_hosig::rig::{Retargeter, RigMap};
use bevy_hosig::skeleton::*;

fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared");
    if p.join("data/cmu-mocap").is_dir() {
        Some(p)
    } else {
        eprintln!("skipping: {} is absent (only developers' machines have it)", p.display());
        None
    }
}

fn bvh_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_cmu_clip_imports_with_feet_on_the_floor() {
    let Some(shared) = shared() else { return };
    let sk = Skeleton::canonical();
    let rest = sk.rest_positions();
    let mut minutes: BTreeMap<String, f32> = BTreeMap::new();
    let mut count = 0;
    for folder in ["mb-hahne-2010", "daz-hahne"] {
        for f in bvh_files(&shared.join("data/cmu-mocap").join(folder)) {
            let (clip, report) =
                import_bvh_file(&f, &BvhImportOptions::default()).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            clip.validate().unwrap();
            assert!(clip.frame_count() > 30, "{}", f.display());
            *minutes.entry(folder.into()).or_default() += clip.duration_s() / 60.0;
            count += 1;
            // Feet on the floor: the per-frame lowest foot joint, at its 2nd percentile over the clip,
            // is near its rest height (a robust minimum: Daz feet have no toe joint, so at toe-off
            // the rigid foot's ball dips a few centimetres).
            let mut lows: Vec<f32> = (0..clip.frame_count())
                .map(|fr| {
                    let w = sk.forward_kinematics(&clip.pose(fr));
                    w.positions[LEFT_FOOT].y.min(w.positions[RIGHT_FOOT].y) - rest[LEFT_FOOT].y
                })
                .collect();
            lows.sort_by(f32::total_cmp);
            let low = lows[lows.len() / 50];
            let name = f.file_stem().unwrap().to_string_lossy().to_string();
            // The floor is detected per clip; uneven-terrain takes (03_*) step up and down.
            let tolerance = if name.starts_with("03_") { 0.08 } else { 0.03 };
            assert!(low.abs() < tolerance, "{}: lowest foot {low}", f.display());
            if !report.glitches.is_empty() {
                eprintln!("{folder}/{name}: {}", report.glitches.join("; "));
            }
        }
    }
    assert_eq!(count, 65);
    for (folder, m) in &minutes {
        eprintln!("{folder}: {m:.2} min");
    }
    assert!(minutes["mb-hahne-2010"] > 3.0 && minutes["daz-hahne"] > 2.0, "{minutes:?}");
}

#[test]
fn a_normal_cmu_walk_is_between_one_and_1_6_m_per_s() {
    let Some(shared) = shared() else { return };
    for folder in ["mb-hahne-2010", "daz-hahne"] {
        let path = shared.join(format!("data/cmu-mocap/{folder}/07_01.bvh"));
        let (clip, _) = import_bvh_file(&path, &Default::default()).unwrap();
        let v = clip.mean_root_speed();
        eprintln!("{folder}/07_01: {v:.3} m/s over {:.2} s", clip.duration_s());
        assert!((1.0..=1.6).contains(&v), "{folder}: {v}");
        let walking = clip.labels.iter().filter(|l| **l == ActionLabel::Walk).count();
        assert!(walking > clip.frame_count() * 8 / 10);
    }
}

#[test]
fn both_conversions_of_one_take_agree() {
    let Some(shared) = shared() else { return };
    let (mb, _) = import_bvh_file(&shared.join("data/cmu-mocap/mb-hahne-2010/08_03.bvh"), &Default::default()).unwrap();
    let (daz, _) = import_bvh_file(&shared.join("data/cmu-mocap/daz-hahne/08_03.bvh"), &Default::default()).unwrap();
    let sk = Skeleton::canonical();
    // Same take, two skeletons: bone directions of the limbs agree closely in the middle of the clip.
    let f = mb.frame_count().min(daz.frame_count()) / 2;
    let (a, b) = (sk.forward_kinematics(&mb.pose(f)), sk.forward_kinematics(&daz.pose(f)));
    for (j, c) in
        [(LEFT_KNEE, LEFT_ANKLE), (RIGHT_HIP, RIGHT_KNEE), (LEFT_SHOULDER, LEFT_ELBOW), (RIGHT_ELBOW, RIGHT_WRIST)]
    {
        let da = (a.positions[c] - a.positions[j]).normalize();
        let db = (b.positions[c] - b.positions[j]).normalize();
        let deg = da.angle_between(db).to_degrees();
        assert!(deg < 20.0, "{} {deg:.1} deg", JOINT_NAMES[j]);
    }
}

#[test]
fn a_real_ten_second_clip_round_trips_through_features() {
    let Some(shared) = shared() else { return };
    let (clip, _) =
        import_bvh_file(&shared.join("data/cmu-mocap/mb-hahne-2010/09_12.bvh"), &Default::default()).unwrap();
    let clip = clip.slice(0..300);
    let sk = Skeleton::canonical();
    let features = encode_clip(&clip, &sk);
    let positions = decode_positions(&features, &sk);
    let decoded = decode_clip(&features, ActionLabel::Walk);
    let mut worst: f32 = 0.0;
    for f in 0..300 {
        let truth = sk.forward_kinematics(&clip.pose(f)).positions;
        let again = sk.forward_kinematics(&decoded.pose(f)).positions;
        for j in 0..JOINT_COUNT {
            worst = worst.max((truth[j] - positions[f * JOINT_COUNT + j]).length());
            worst = worst.max((truth[j] - again[j]).length());
        }
    }
    eprintln!("worst joint error after encode -> decode of 10 s of 09_12: {worst:.6} m");
    assert!(worst < 1e-3);
}

#[test]
fn a_cmu_walk_retargets_onto_the_rigify_rig() {
    let Some(shared) = shared() else { return };
    let rig = rig_from_gltf(&shared.join("assets/rigs/male_base_mesh.glb")).unwrap();
    assert_eq!(rig.names.len(), 56);
    let map = RigMap::detect(&rig);
    assert_eq!(map.name, "rigify");
    let resolved = map.resolve(&rig);
    assert!(resolved.iter().all(|r| r.is_some()), "every canonical joint has a Rigify joint");
    let r = Retargeter::new(rig.clone(), &map).unwrap();
    let (clip, _) =
        import_bvh_file(&shared.join("data/cmu-mocap/mb-hahne-2010/07_01.bvh"), &Default::default()).unwrap();
    let sk = Skeleton::canonical();
    for f in [0, clip.frame_count() / 2] {
        let pose = clip.pose(f);
        let out = r.retarget(&pose);
        // Rig world positions by FK over the rig's own hierarchy.
        let mut world: Vec<bevy::math::Affine3A> = Vec::new();
        for k in 0..rig.names.len() {
            let (_, _, scale) = rig.rest_local[k];
            let local =
                bevy::math::Affine3A::from_scale_rotation_translation(scale, out.rotations[k], out.translations[k]);
            world.push(rig.parents[k].map_or(rig.root_parent, |p| world[p]) * local);
        }
        let w = sk.forward_kinematics(&pose);
        let pos = |j: usize| Vec3::from(world[resolved[j].unwrap()].translation);
        for (j, c) in
            [(LEFT_HIP, LEFT_KNEE), (LEFT_KNEE, LEFT_ANKLE), (RIGHT_SHOULDER, RIGHT_ELBOW), (LEFT_ELBOW, LEFT_WRIST)]
        {
            let a = (pos(c) - pos(j)).normalize();
            let b = r.facing() * (w.positions[c] - w.positions[j]).normalize();
            let deg = a.angle_between(b).to_degrees();
            assert!(deg < 2.0, "frame {f} {}: {deg:.2} deg", JOINT_NAMES[j]);
        }
        // The rig's feet stay near the floor.
        let foot = pos(LEFT_ANKLE).y.min(pos(RIGHT_ANKLE).y);
        assert!(foot > -0.05 && foot < 0.25, "ankle height {foot}");
    }
}
