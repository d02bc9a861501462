//! Every BVH file of the CMU subset in `shared/data/cmu-mocap` parses with the expected skeleton.
//! Skips (with a message) where the data folder is absent, as on a user's machine.

use std::fs;
use std::path::{Path, PathBuf};

use bevy_hosig::bvh::{BvhFile, Channel, parse_bvh};

const DATA_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/cmu-mocap");

/// The `.bvh` files of one conversion folder, sorted; `None` when the data is absent.
fn bvh_files(folder: &str) -> Option<Vec<PathBuf>> {
    let dir = Path::new(DATA_DIR).join(folder);
    let entries = fs::read_dir(&dir).ok()?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|entry| entry.ok().map(|entry| entry.path()))
        .filter(|path| path.extension().is_some_and(|ext| ext == "bvh"))
        .collect();
    files.sort();
    Some(files)
}

/// The `Frames:` count as written in the file, read independently of the parser.
fn declared_frames(text: &str) -> usize {
    let line = text.lines().find(|line| line.trim_start().starts_with("Frames:")).expect("a Frames: line");
    line.trim_start()["Frames:".len()..].trim().parse().expect("a frame count")
}

fn check_folder(folder: &str, joint_count: usize, rotation_order: [Channel; 3]) -> usize {
    let Some(files) = bvh_files(folder) else {
        eprintln!("skipping: {DATA_DIR}/{folder} is absent");
        return 0;
    };
    assert!(!files.is_empty(), "no .bvh files in {folder}");
    for path in &files {
        let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let bvh: BvhFile = parse_bvh(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let name = path.display();
        assert_eq!(bvh.joints.len(), joint_count, "{name}: joint count");
        assert_eq!(bvh.frames, declared_frames(&text), "{name}: frame count");
        assert_eq!(bvh.channels_per_frame, 6 + 3 * (joint_count - 1), "{name}: channels per frame");
        assert_eq!(bvh.motion.len(), bvh.frames * bvh.channels_per_frame, "{name}: motion size");
        assert!((bvh.frame_time - 1.0 / 120.0).abs() < 1e-5, "{name}: frame time {}", bvh.frame_time);

        let root = &bvh.joints[0];
        assert_eq!(root.parent, None);
        assert_eq!(root.channels.len(), 6, "{name}: root channels");
        assert!(root.channels[..3].iter().all(|c| c.is_position()), "{name}: root positions first");
        for joint in &bvh.joints[1..] {
            assert!(joint.parent.is_some(), "{name}: {} has no parent", joint.name);
            assert_eq!(joint.channels, rotation_order, "{name}: {} channel order", joint.name);
        }
        assert!(bvh.joints.iter().any(|joint| joint.end_site.is_some()), "{name}: no End Site");

        // Forward kinematics of the last frame stays finite and near the root: a skeleton a few
        // metres tall at most, in either file unit (ASF units or centimetres).
        let last = bvh.frames - 1;
        let positions = bvh.world_positions(last);
        let root_position = positions[0];
        for (joint, position) in bvh.joints.iter().zip(&positions) {
            assert!(position.is_finite(), "{name}: {} at {position}", joint.name);
            assert!(position.distance(root_position) < 200.0, "{name}: {} at {position}", joint.name);
        }
    }
    files.len()
}

#[test]
fn motionbuilder_files_parse() {
    let zyx = [Channel::Zrotation, Channel::Yrotation, Channel::Xrotation];
    let count = check_folder("mb-hahne-2010", 31, zyx);
    if count > 0 {
        assert_eq!(count, 33);
    }
}

#[test]
fn daz_files_parse() {
    let zxy = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let count = check_folder("daz-hahne", 43, zxy);
    if count > 0 {
        assert_eq!(count, 32);
    }
}

/// The README's description of the MotionBuilder T-pose (frame 1): all rotations zero but a few
/// listed ones, so forward kinematics there is close to the rest pose.
#[test]
fn motionbuilder_tpose_frame_matches_readme() {
    let Some(files) = bvh_files("mb-hahne-2010") else {
        eprintln!("skipping: {DATA_DIR}/mb-hahne-2010 is absent");
        return;
    };
    let Some(path) = files.iter().find(|path| path.ends_with("07_01.bvh")) else {
        eprintln!("skipping: 07_01.bvh is absent");
        return;
    };
    let bvh = parse_bvh(&fs::read_to_string(path).unwrap()).unwrap();
    let left_up_leg = bvh.joint_by_name("LeftUpLeg").expect("LeftUpLeg");
    let joint = &bvh.joints[left_up_leg];
    let z = bvh.frame(0)[joint.channel_offset]; // Zrotation is listed first
    assert!((z + 21.0).abs() < 0.5, "LeftUpLeg Z in the T-pose frame: {z}");
    let spine = bvh.joint_by_name("Spine").expect("Spine");
    let (_, rotation) = bvh.local_transform(spine, 0);
    assert!(rotation.angle_between(bevy::math::Quat::IDENTITY) < 1e-3, "Spine rotated in T-pose");
}
