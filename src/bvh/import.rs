//! BVH import: a parsed BVH file retargeted onto the canonical skeleton as a 30 fps [`MotionClip`].
//!
//! Retargeting transfers *world* rotations. For each canonical joint `j` mapped to a source joint `s`,
//! `G_c(j) = G_s(s) * A_j`, where `A_j` is the constant rotation that turns the canonical rest bone
//! direction of `j` into the source's bone direction in the source's zero pose. So every canonical
//! bone points where its source bone points, the twist comes along, and the source's rest pose
//! (T-pose, A-pose, splayed legs) does not matter. Root motion is scaled by the ratio of leg lengths
//! and the floor is detected from the feet. Fingers are not captured in CMU data (their channels are
//! constants), so the hands get the canonical relaxed pose.

use std::path::Path;

use bevy::math::{Quat, Vec3};
use serde::Serialize;

use crate::bvh::parse::{BvhError, BvhFile, parse_bvh};
use crate::motion::clip::{ActionLabel, FPS, MotionClip};
use crate::skeleton::rotation::rotation_between;
use crate::skeleton::{
    BODY_JOINTS, Hand, JOINT_NAMES, JointId, LEFT_ANKLE, LEFT_FOOT, PARENTS, PELVIS, Pose, RELAXED_CURL, RIGHT_ANKLE,
    RIGHT_FOOT, Skeleton, finger_curl_rotations,
};

/// Which source point gives a canonical joint its bone direction.
#[derive(Clone, Debug, PartialEq)]
pub enum BoneDirection {
    /// Towards this source joint (its zero-pose position).
    Joint(String),
    /// Towards source joint `joint`, turned about that direction so the line from source joint
    /// `right` to source joint `left` (zero-pose positions) lies along the canonical left side
    /// (+X). For joints whose children branch off sideways (the pelvis and its thighs, the chest and
    /// its collars): a direction alone leaves their roll to the source's bone axes, which only CMU
    /// files happen to share with the canonical skeleton.
    JointSided {
        /// The joint the bone points at.
        joint: String,
        /// A joint on the character's left of the bone (the left thigh or collar).
        left: String,
        /// Its right counterpart.
        right: String,
    },
    /// Towards the source joint's End Site.
    EndSite,
    /// No direction: the source frame is taken as it is (`A_j` = identity).
    Frame,
    /// The canonical joint takes its parent's world rotation (a local identity), for joints the
    /// source does not have (toes, an extra spine segment).
    InheritParent,
}

/// One canonical joint's source.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSource {
    /// The canonical body joint (index below [`BODY_JOINTS`]) this entry drives.
    pub canonical: JointId,
    /// Source joint name (ignored for [`BoneDirection::InheritParent`]).
    pub source: String,
    /// How the alignment rotation `A_j` between the canonical and the source bone is found.
    pub direction: BoneDirection,
}

/// How a BVH skeleton maps onto the canonical body joints.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhSkeletonMap {
    /// Short identifier (`"cmu-motionbuilder"`, `"cmu-daz"`, `"auto"` for a map found from the
    /// joint names), copied into [`BvhImportReport::skeleton`].
    pub name: String,
    /// Metres per BVH length unit.
    pub unit_to_m: f32,
    /// Exactly one entry per canonical body joint (fingers are not imported).
    pub joints: Vec<JointSource>,
}

fn entries(spec: &[(JointId, &str, &str)]) -> Vec<JointSource> {
    spec.iter()
        .map(|(c, s, d)| JointSource {
            canonical: *c,
            source: s.to_string(),
            direction: match *d {
                "@end" => BoneDirection::EndSite,
                "@frame" => BoneDirection::Frame,
                "@parent" => BoneDirection::InheritParent,
                j => BoneDirection::Joint(j.to_string()),
            },
        })
        .collect()
}

impl BvhSkeletonMap {
    /// Bruce Hahne's MotionBuilder-friendly CMU conversion (31 joints, ASF units).
    pub fn cmu_motionbuilder() -> Self {
        use crate::skeleton::*;
        Self {
            name: "cmu-motionbuilder".into(),
            unit_to_m: 0.056444,
            joints: entries(&[
                (PELVIS, "Hips", "Spine"),
                (LEFT_HIP, "LeftUpLeg", "LeftLeg"),
                (RIGHT_HIP, "RightUpLeg", "RightLeg"),
                (SPINE1, "LowerBack", "Spine"),
                (LEFT_KNEE, "LeftLeg", "LeftFoot"),
                (RIGHT_KNEE, "RightLeg", "RightFoot"),
                (SPINE2, "Spine", "Spine1"),
                (LEFT_ANKLE, "LeftFoot", "LeftToeBase"),
                (RIGHT_ANKLE, "RightFoot", "RightToeBase"),
                (SPINE3, "Spine1", "@frame"),
                (LEFT_FOOT, "LeftToeBase", "@end"),
                (RIGHT_FOOT, "RightToeBase", "@end"),
                (NECK, "Neck", "Neck1"),
                (LEFT_COLLAR, "LeftShoulder", "LeftArm"),
                (RIGHT_COLLAR, "RightShoulder", "RightArm"),
                (HEAD, "Head", "@end"),
                (LEFT_SHOULDER, "LeftArm", "LeftForeArm"),
                (RIGHT_SHOULDER, "RightArm", "RightForeArm"),
                (LEFT_ELBOW, "LeftForeArm", "LeftHand"),
                (RIGHT_ELBOW, "RightForeArm", "RightHand"),
                (LEFT_WRIST, "LeftHand", "LeftHandIndex1"),
                (RIGHT_WRIST, "RightHand", "RightHandIndex1"),
            ]),
        }
    }

    /// Bruce Hahne's Daz-friendly CMU conversion (43 joints, centimetres).
    pub fn cmu_daz() -> Self {
        use crate::skeleton::*;
        Self {
            name: "cmu-daz".into(),
            unit_to_m: 0.01,
            joints: entries(&[
                (PELVIS, "hip", "abdomen"),
                (LEFT_HIP, "lThigh", "lShin"),
                (RIGHT_HIP, "rThigh", "rShin"),
                (SPINE1, "abdomen", "chest"),
                (LEFT_KNEE, "lShin", "lFoot"),
                (RIGHT_KNEE, "rShin", "rFoot"),
                (SPINE2, "abdomen", "@parent"),
                (LEFT_ANKLE, "lFoot", "@end"),
                (RIGHT_ANKLE, "rFoot", "@end"),
                (SPINE3, "chest", "neck"),
                (LEFT_FOOT, "lFoot", "@parent"),
                (RIGHT_FOOT, "rFoot", "@parent"),
                (NECK, "neck", "head"),
                (LEFT_COLLAR, "lCollar", "lShldr"),
                (RIGHT_COLLAR, "rCollar", "rShldr"),
                (HEAD, "head", "@frame"),
                (LEFT_SHOULDER, "lShldr", "lForeArm"),
                (RIGHT_SHOULDER, "rShldr", "rForeArm"),
                (LEFT_ELBOW, "lForeArm", "lHand"),
                (RIGHT_ELBOW, "rForeArm", "rHand"),
                (LEFT_WRIST, "lHand", "lMid1"),
                (RIGHT_WRIST, "rHand", "rMid1"),
            ]),
        }
    }

    /// The built-in maps, tried in order by [`BvhSkeletonMap::detect`].
    pub fn builtin() -> Vec<Self> {
        vec![Self::cmu_motionbuilder(), Self::cmu_daz()]
    }

    /// The first built-in map whose joints all exist in `bvh`, else the map found from the joint
    /// names and hierarchy ([`BvhSkeletonMap::auto`]), else an error listing the canonical joints
    /// that even the name matcher could not find.
    pub fn detect(bvh: &BvhFile) -> Result<Self, BvhImportError> {
        if let Some(map) = Self::builtin().into_iter().find(|m| m.missing_joints(bvh).is_empty()) {
            return Ok(map);
        }
        Self::auto(bvh)
    }

    /// A map named `"auto"` from the joint names and hierarchy ([`crate::rig::names::match_joints`]):
    /// each matched joint's bone points at the source joint of its canonical child (the next
    /// matched spine segment, a finger for the wrist), else at its End Site or only child; a joint
    /// the source lacks (toes, collars, wrists, spine segments) inherits its parent's rotation. The
    /// pelvis and the chest are also rolled by the thighs and collars ([`BoneDirection::JointSided`]),
    /// so bone axes other than CMU's import the same. `unit_to_m` is guessed from the leg length
    /// ([`guess_unit_to_m`]). Fails with [`BvhImportError::UnknownSkeleton`] listing the canonical
    /// [`crate::rig::names::REQUIRED_JOINTS`] not found.
    pub fn auto(bvh: &BvhFile) -> Result<Self, BvhImportError> {
        let names: Vec<String> = bvh.joints.iter().map(|j| j.name.clone()).collect();
        let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
        let found = crate::rig::names::match_joints(&names, &parents);
        // The importer finds sources by name: a joint sharing its name with an earlier one is unusable.
        let matched: Vec<Option<usize>> =
            found.joints.iter().map(|k| k.filter(|&k| bvh.joint_by_name(&names[k]) == Some(k))).collect();
        let missing: Vec<String> = crate::rig::names::REQUIRED_JOINTS
            .iter()
            .filter(|&&j| matched[j].is_none())
            .map(|&j| JOINT_NAMES[j].to_string())
            .collect();
        if !missing.is_empty() {
            return Err(BvhImportError::UnknownSkeleton { missing });
        }
        let zero = zero_pose_positions(bvh);
        let at = |j: JointId| zero[matched[j].expect("required joints are matched")];
        use crate::skeleton::{LEFT_HIP, LEFT_KNEE};
        let leg = (at(LEFT_KNEE) - at(LEFT_HIP)).length() + (at(LEFT_ANKLE) - at(LEFT_KNEE)).length();
        let joints = (0..BODY_JOINTS).map(|j| auto_source(bvh, &zero, &matched, j)).collect();
        Ok(Self { name: "auto".into(), unit_to_m: guess_unit_to_m(leg), joints })
    }

    fn missing_joints(&self, bvh: &BvhFile) -> Vec<String> {
        let mut missing = Vec::new();
        for e in &self.joints {
            let mut need = vec![];
            if e.direction != BoneDirection::InheritParent {
                need.push(&e.source);
            }
            match &e.direction {
                BoneDirection::Joint(d) => need.push(d),
                BoneDirection::JointSided { joint, left, right } => need.extend([joint, left, right]),
                _ => {}
            }
            for n in need {
                if bvh.joint_by_name(n).is_none() && !missing.contains(n) {
                    missing.push(n.clone());
                }
            }
        }
        missing
    }
}

/// Length units of BVH files, in metres: metres, centimetres, inches, millimetres and the CMU ASF
/// unit.
const UNITS_TO_M: [f32; 5] = [1.0, 0.01, 0.0254, 0.001, 0.056444];
/// A typical adult leg (hip to ankle), in metres.
const TYPICAL_LEG_M: f32 = 0.85;

/// Metres per file unit for a skeleton whose leg (hip to ankle) measures `leg` file units: the
/// unit of [`UNITS_TO_M`] that makes the leg nearest 0.85 m, when that is within a factor 1.5 of
/// it (a child, a tall adult), else the scale that makes the leg exactly 0.85 m.
pub fn guess_unit_to_m(leg: f32) -> f32 {
    if !(leg.is_finite() && leg > 0.0) {
        return 1.0; // nothing to measure: the importer reports the unusable leg itself
    }
    let off = |unit: f32| (leg * unit / TYPICAL_LEG_M).ln().abs();
    let best = UNITS_TO_M.into_iter().min_by(|a, b| off(*a).total_cmp(&off(*b))).expect("units are listed");
    if off(best) <= 1.5f32.ln() { best } else { TYPICAL_LEG_M / leg }
}

/// The [`JointSource`] of canonical body joint `j` in an automatic map (`matched`: per canonical
/// joint, the source joint index; `zero`: the source's zero-pose positions).
fn auto_source(bvh: &BvhFile, zero: &[Vec3], matched: &[Option<usize>], j: JointId) -> JointSource {
    let name = |k: usize| bvh.joints[k].name.clone();
    let Some(s) = matched[j] else {
        return JointSource { canonical: j, source: String::new(), direction: BoneDirection::InheritParent };
    };
    let direction = match (sided_pair(zero, matched, j), auto_target(bvh, zero, matched, j, s)) {
        (Some((l, r)), BoneDirection::Joint(joint)) => {
            BoneDirection::JointSided { joint, left: name(l), right: name(r) }
        }
        (_, direction) => direction,
    };
    JointSource { canonical: j, source: name(s), direction }
}

/// Shorter than this (file units) a bone or a side has no direction (CMU's `LowerBack` and
/// `LeftShoulder` sit exactly on their parents).
const MIN_LENGTH: f32 = 1e-4;

/// The left and right source joints that fix the roll of canonical joint `j`: the thighs for the
/// pelvis; for the last matched spine segment (the one the arms hang from) the collars, or the
/// upper arms when the collars coincide.
fn sided_pair(zero: &[Vec3], matched: &[Option<usize>], j: JointId) -> Option<(usize, usize)> {
    use crate::skeleton::*;
    let pair = |l: JointId, r: JointId| {
        let (l, r) = (matched[l]?, matched[r]?);
        ((zero[l] - zero[r]).length() > MIN_LENGTH).then_some((l, r))
    };
    let chest = [SPINE3, SPINE2, SPINE1].into_iter().find(|&s| matched[s].is_some());
    if j == PELVIS {
        pair(LEFT_HIP, RIGHT_HIP)
    } else if Some(j) == chest {
        pair(LEFT_COLLAR, RIGHT_COLLAR).or_else(|| pair(LEFT_SHOULDER, RIGHT_SHOULDER))
    } else {
        None
    }
}

/// Where the bone of canonical joint `j` (source joint `s`) points: at the first source joint
/// along its canonical chain ([`chain_targets`]) that does not sit on `s`, else its End Site, else
/// its only child joint; with none of these it inherits its parent's rotation (`Frame` would assume
/// CMU's bone axes).
fn auto_target(bvh: &BvhFile, zero: &[Vec3], matched: &[Option<usize>], j: JointId, s: usize) -> BoneDirection {
    let apart = |k: usize| (zero[k] - zero[s]).length() > MIN_LENGTH;
    if let Some(c) = chain_targets(matched, j).into_iter().find(|&k| apart(k)) {
        return BoneDirection::Joint(bvh.joints[c].name.clone());
    }
    if bvh.joints[s].end_site.is_some_and(|e| e.length() > MIN_LENGTH) {
        return BoneDirection::EndSite;
    }
    let mut children = (0..bvh.joints.len()).filter(|&c| bvh.joints[c].parent == Some(s));
    match (children.next(), children.next()) {
        (Some(c), None) if apart(c) && bvh.joint_by_name(&bvh.joints[c].name) == Some(c) => {
            BoneDirection::Joint(bvh.joints[c].name.clone())
        }
        _ => BoneDirection::InheritParent,
    }
}

/// The matched source joints along canonical joint `j`'s bone, nearest first: its bone child, that
/// one's bone child and so on (missing spine segments skipped, so a single `Chest` bone points at
/// the neck); for a wrist the finger bases, the middle finger first.
fn chain_targets(matched: &[Option<usize>], j: JointId) -> Vec<usize> {
    use crate::skeleton::{SPINE2, SPINE3, bone_child};
    if let Some(hand) = Hand::BOTH.into_iter().find(|h| h.wrist() == j) {
        let f = hand.fingers().start;
        return [f + 6, f + 3, f + 9, f + 12, f].into_iter().filter_map(|c| matched[c]).collect();
    }
    let mut out = Vec::new();
    let mut c = bone_child(j);
    while let Some(x) = c {
        match matched[x] {
            Some(k) => out.push(k),
            None if x == SPINE2 || x == SPINE3 => {}
            None => break,
        }
        c = bone_child(x);
    }
    out
}

/// Why a BVH file could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum BvhImportError {
    /// The text is not valid BVH.
    #[error(transparent)]
    Parse(#[from] BvhError),
    /// No built-in [`BvhSkeletonMap`] finds all its joints in the file and the name matcher misses
    /// required joints (or a given map names a joint the file lacks).
    #[error("unknown skeleton: no joint map fits (missing joints: {})", missing.join(", "))]
    UnknownSkeleton {
        /// The canonical joints the name matcher could not find (`pelvis`, `left_knee`, ...), or,
        /// from [`import_bvh`] with a given map, the source joint names it needs but the file lacks.
        missing: Vec<String>,
    },
    /// The map is inconsistent: a joint mapped twice or not a body joint, a body joint without a
    /// source, the pelvis set to inherit, or a source leg too short to measure.
    #[error("joint map is invalid: {0}")]
    BadMap(String),
    /// Fewer than 2 frames remain after dropping the first frame and removing glitches.
    #[error("the motion is too short after cleaning ({frames} frames)")]
    TooShort {
        /// Source frames left.
        frames: usize,
    },
    /// Retargeting a source frame produced NaN or infinite values.
    #[error("non-finite values in the motion at frame {frame}")]
    NonFinite {
        /// 1-based source frame number (the first frame row is 1, dropped or not).
        frame: usize,
    },
    /// The file's `Frame Time:` (seconds) is not finite and positive.
    #[error("frame time {0} is not a positive number of seconds")]
    BadFrameTime(f64),
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file's path, as displayed.
        path: String,
        /// The underlying read error.
        source: std::io::Error,
    },
}

/// Options for [`import_bvh`].
#[derive(Clone, Debug)]
pub struct BvhImportOptions {
    /// Drop the first frame (the converters' synthetic T-pose in the CMU conversions).
    pub drop_first_frame: bool,
    /// Output frame rate.
    pub fps: f32,
    /// Mirror left/right.
    pub mirror: bool,
    /// Root speed above which a frame-to-frame jump counts as a capture glitch (m/s).
    pub glitch_speed: f32,
}

impl Default for BvhImportOptions {
    fn default() -> Self {
        Self { drop_first_frame: true, fps: FPS, mirror: false, glitch_speed: 8.0 }
    }
}

/// What an import did, for logs and the CLI.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BvhImportReport {
    /// Name of the [`BvhSkeletonMap`] used.
    pub skeleton: String,
    /// Frame rows in the file (`Frames:`), before dropping or cleaning.
    pub source_frames: usize,
    /// Source frame rate, `1 / Frame Time`, snapped to a whole number when within 1% of one.
    pub source_fps: f32,
    /// Frames of the imported clip, at [`BvhImportOptions::fps`].
    pub frames: usize,
    /// Length of the imported clip in seconds.
    pub duration_s: f32,
    /// Human-readable notes on glitches found and how they were handled.
    pub glitches: Vec<String>,
}

/// Parses and imports a BVH file; errors name the file.
pub fn import_bvh_file(
    path: &Path,
    options: &BvhImportOptions,
) -> Result<(MotionClip, BvhImportReport), BvhImportError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| BvhImportError::Io { path: path.display().to_string(), source })?;
    let bvh = parse_bvh(&text)?;
    let map = BvhSkeletonMap::detect(&bvh)?;
    let (mut clip, report) = import_bvh(&bvh, &map, options)?;
    clip.name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok((clip, report))
}

/// Retargets a parsed BVH onto the canonical skeleton.
pub fn import_bvh(
    bvh: &BvhFile,
    map: &BvhSkeletonMap,
    options: &BvhImportOptions,
) -> Result<(MotionClip, BvhImportReport), BvhImportError> {
    if !(bvh.frame_time.is_finite() && bvh.frame_time > 0.0) {
        return Err(BvhImportError::BadFrameTime(bvh.frame_time));
    }
    let canonical = Skeleton::canonical();
    let plan = RetargetPlan::new(bvh, map, &canonical)?;
    let mut report = BvhImportReport { skeleton: map.name.clone(), source_frames: bvh.frames, ..Default::default() };

    // Source frame rate, snapped to a whole number when the file rounds it (".0083333").
    let raw_fps = 1.0 / bvh.frame_time;
    let source_fps = if (raw_fps - raw_fps.round()).abs() < 0.01 * raw_fps { raw_fps.round() } else { raw_fps } as f32;
    report.source_fps = source_fps;

    let first = usize::from(options.drop_first_frame);
    let mut frames: Vec<usize> = (first..bvh.frames).collect();
    clean_glitches(bvh, map, &plan, &mut frames, source_fps, options.glitch_speed, &mut report.glitches);
    if frames.len() < 2 {
        return Err(BvhImportError::TooShort { frames: frames.len() });
    }

    // Retarget every kept source frame, then resample to the output rate.
    let mut poses = Vec::with_capacity(frames.len());
    for &f in &frames {
        let pose = plan.retarget_frame(bvh, f, &canonical);
        if !pose.is_finite() {
            return Err(BvhImportError::NonFinite { frame: f + 1 });
        }
        poses.push(pose);
    }
    let mut poses = resample(&frames, &poses, source_fps, options.fps);
    place_on_floor(&mut poses, &canonical);
    if options.mirror {
        poses = poses.iter().map(Pose::mirrored).collect();
    }
    let mut clip = MotionClip::from_poses("", &poses, ActionLabel::Idle);
    clip.fps = options.fps;
    label_locomotion(&mut clip);
    report.frames = clip.frame_count();
    report.duration_s = clip.duration_s();
    Ok((clip, report))
}

/// Precomputed per-joint source indices and alignment rotations.
struct RetargetPlan {
    /// Per canonical body joint: the source joint (None = inherit the parent's world rotation) and `A_j`.
    sources: Vec<(Option<usize>, Quat)>,
    root_source: usize,
    /// Metres of canonical root motion per source unit.
    root_scale: f32,
    fingers: [Quat; 2 * 15],
}

impl RetargetPlan {
    fn new(bvh: &BvhFile, map: &BvhSkeletonMap, canonical: &Skeleton) -> Result<Self, BvhImportError> {
        let zero = zero_pose_positions(bvh);
        let rest = canonical.rest_positions();
        let mut sources = vec![(None, Quat::IDENTITY); BODY_JOINTS];
        let mut seen = [false; BODY_JOINTS];
        let find = |name: &str| {
            bvh.joint_by_name(name).ok_or_else(|| BvhImportError::UnknownSkeleton { missing: vec![name.to_string()] })
        };
        for e in &map.joints {
            if e.canonical >= BODY_JOINTS || std::mem::replace(&mut seen[e.canonical], true) {
                return Err(BvhImportError::BadMap(format!("joint {} mapped twice or not a body joint", e.canonical)));
            }
            if e.direction == BoneDirection::InheritParent {
                if e.canonical == PELVIS {
                    return Err(BvhImportError::BadMap("the pelvis cannot inherit a parent".into()));
                }
                continue;
            }
            let s = find(&e.source)?;
            let canonical_dir = canonical_bone_direction(e.canonical, &rest);
            let align = match &e.direction {
                BoneDirection::Joint(d) => rotation_between(canonical_dir, zero[find(d)?] - zero[s]),
                BoneDirection::JointSided { joint, left, right } => rotation_between_frames(
                    (canonical_dir, Vec3::X),
                    (zero[find(joint)?] - zero[s], zero[find(left)?] - zero[find(right)?]),
                ),
                BoneDirection::EndSite => {
                    bvh.joints[s].end_site.map_or(Quat::IDENTITY, |d| rotation_between(canonical_dir, d))
                }
                BoneDirection::Frame | BoneDirection::InheritParent => Quat::IDENTITY,
            };
            sources[e.canonical] = (Some(s), align);
        }
        if let Some(j) = seen.iter().position(|s| !s) {
            return Err(BvhImportError::BadMap(format!("canonical joint {} has no source", JOINT_NAMES[j])));
        }
        let root_source = sources[PELVIS].0.expect("checked above");
        let leg = |hip: &str, knee: &str, ankle: &str| -> Option<f32> {
            let (h, k, a) = (bvh.joint_by_name(hip)?, bvh.joint_by_name(knee)?, bvh.joint_by_name(ankle)?);
            Some((zero[k] - zero[h]).length() + (zero[a] - zero[k]).length())
        };
        let source_of = |j: JointId| &map.joints.iter().find(|e| e.canonical == j).expect("complete").source;
        use crate::skeleton::{LEFT_HIP, LEFT_KNEE};
        let source_leg_m = leg(source_of(LEFT_HIP), source_of(LEFT_KNEE), source_of(LEFT_ANKLE))
            .map(|l| l * map.unit_to_m)
            .filter(|l| *l > 1e-3)
            .ok_or_else(|| BvhImportError::BadMap("cannot measure the source leg".into()))?;
        let root_scale = map.unit_to_m * canonical.leg_length() / source_leg_m;
        let mut fingers = [Quat::IDENTITY; 30];
        fingers[..15].copy_from_slice(&finger_curl_rotations(canonical, Hand::Left, RELAXED_CURL));
        fingers[15..].copy_from_slice(&finger_curl_rotations(canonical, Hand::Right, RELAXED_CURL));
        Ok(Self { sources, root_source, root_scale, fingers })
    }

    fn retarget_frame(&self, bvh: &BvhFile, frame: usize, canonical: &Skeleton) -> Pose {
        let source_world = world_rotations(bvh, frame);
        let mut world = [Quat::IDENTITY; BODY_JOINTS];
        let mut pose = Pose::rest(canonical);
        for j in 0..BODY_JOINTS {
            world[j] = match self.sources[j] {
                (Some(s), align) => (source_world[s] * align).normalize(),
                (None, _) => world[PARENTS[j].expect("only the pelvis has no parent")],
            };
            pose.local_rotations[j] = match PARENTS[j] {
                Some(p) => (world[p].inverse() * world[j]).normalize(),
                None => world[j],
            };
        }
        pose.local_rotations[BODY_JOINTS..].copy_from_slice(&self.fingers);
        let (t, _) = bvh.local_transform(self.root_source, frame);
        pose.root_translation = root_world_translation(bvh, self.root_source, frame, t) * self.root_scale;
        pose
    }
}

/// The root joint's world translation (its ancestors, if any, are static offsets in CMU files).
fn root_world_translation(bvh: &BvhFile, joint: usize, frame: usize, local: Vec3) -> Vec3 {
    let mut t = local;
    let mut p = bvh.joints[joint].parent;
    while let Some(j) = p {
        let (lt, lr) = bvh.local_transform(j, frame);
        t = lt + lr * t;
        p = bvh.joints[j].parent;
    }
    t
}

/// Direction of a canonical joint's bone in the rest pose (towards its bone child; the head points
/// up and the toes forward).
fn canonical_bone_direction(j: JointId, rest: &[Vec3]) -> Vec3 {
    match crate::skeleton::bone_child(j) {
        Some(c) => rest[c] - rest[j],
        None if j == crate::skeleton::HEAD => Vec3::Y,
        None => Vec3::Z,
    }
}

/// The rotation taking direction `from.0` to `to.0` and, about it, side `from.1` to where `to.1`
/// lies across `to.0`; the shortest rotation between the directions when a side is parallel to its
/// direction (or zero).
fn rotation_between_frames(from: (Vec3, Vec3), to: (Vec3, Vec3)) -> Quat {
    let basis = |(dir, side): (Vec3, Vec3)| {
        let x = dir.try_normalize()?;
        let y = (side - x * x.dot(side)).try_normalize()?;
        Some(bevy::math::Mat3::from_cols(x, y, x.cross(y)))
    };
    match (basis(from), basis(to)) {
        (Some(a), Some(b)) => Quat::from_mat3(&(b * a.transpose())).normalize(),
        _ => rotation_between(from.0, to.0),
    }
}

/// Source joint positions in the zero pose (all rotations zero): the sums of the offsets.
fn zero_pose_positions(bvh: &BvhFile) -> Vec<Vec3> {
    let mut p = vec![Vec3::ZERO; bvh.joints.len()];
    for (j, joint) in bvh.joints.iter().enumerate() {
        p[j] = joint.parent.map_or(Vec3::ZERO, |q| p[q]) + joint.offset;
    }
    p
}

/// Source world rotations of one frame.
fn world_rotations(bvh: &BvhFile, frame: usize) -> Vec<Quat> {
    let mut w = vec![Quat::IDENTITY; bvh.joints.len()];
    for (j, joint) in bvh.joints.iter().enumerate() {
        let (_, r) = bvh.local_transform(j, frame);
        w[j] = joint.parent.map_or(r, |p| w[p] * r);
    }
    w
}

/// Finds capture glitches in the kept frames and removes them: runs of identical frames (the capture
/// lost the subject and the converter froze it) and root positions that jump faster than
/// `glitch_speed` from the last good frame. A glitch in the first or last quarter trims the clip
/// there; one in the middle is dropped, and the resampler interpolates across the gap by time.
fn clean_glitches(
    bvh: &BvhFile,
    map: &BvhSkeletonMap,
    plan: &RetargetPlan,
    frames: &mut Vec<usize>,
    fps: f32,
    glitch_speed: f32,
    notes: &mut Vec<String>,
) {
    let n = frames.len();
    if n < 3 {
        return;
    }
    let root = |i: usize| bvh.local_transform(plan.root_source, frames[i]).0 * map.unit_to_m;
    let max_step = glitch_speed / fps;
    let mut bad = vec![false; n];
    // Frozen runs: 4 or more bit-identical rows; the first row of a run is real.
    let mut run_start = 0;
    for i in 1..=n {
        if i < n && bvh.frame(frames[i]) == bvh.frame(frames[i - 1]) {
            continue;
        }
        if i - run_start >= 4 {
            bad[run_start + 1..i].iter_mut().for_each(|b| *b = true);
            notes.push(format!("frames {}..={} frozen (identical rows)", frames[run_start] + 2, frames[i - 1] + 1));
        }
        run_start = i;
    }
    // Root jumps, measured from the last good frame so a gap is not mistaken for a jump.
    let mut last_good: Option<usize> = None;
    for i in 0..n {
        if bad[i] {
            continue;
        }
        let Some(g) = last_good else {
            last_good = Some(i);
            continue;
        };
        let step = (root(i) - root(g)).length() / (i - g) as f32;
        if step <= max_step {
            last_good = Some(i);
        } else if bad[..g].iter().all(|b| *b) && i + 1 < n && (root(i + 1) - root(i)).length() <= max_step {
            // The very first good frame was the outlier (a corrupt first frame, as in 07_12).
            bad[g] = true;
            notes.push(format!("root jump of {step:.3} m/frame: frame {} corrupt", frames[g] + 1));
            last_good = Some(i);
        } else {
            bad[i] = true;
            notes.push(format!("root jump of {step:.3} m/frame at frame {}", frames[i] + 1));
        }
    }
    let quarter = n / 4;
    let keep_from = (0..quarter).filter(|i| bad[*i]).map(|i| i + 1).max().unwrap_or(0);
    let keep_to = (n - quarter..n).find(|i| bad[*i]).unwrap_or(n);
    if keep_from > 0 {
        notes.push(format!("trimmed {keep_from} frames at the start"));
    }
    if keep_to < n {
        notes.push(format!("trimmed {} frames at the end", n - keep_to));
    }
    let span = keep_from..keep_to.max(keep_from);
    let kept: Vec<usize> = span.clone().filter(|i| !bad[*i]).map(|i| frames[i]).collect();
    if kept.len() != span.len() {
        notes.push(format!("bridged {} glitch frames", span.len() - kept.len()));
    }
    *frames = kept;
}

/// Resamples poses taken at source rows `rows` (ascending, possibly with gaps where glitches were
/// removed) at `source_fps` to `fps`, interpolating by time.
fn resample(rows: &[usize], poses: &[Pose], source_fps: f32, fps: f32) -> Vec<Pose> {
    let t0 = rows[0];
    let time = |i: usize| (rows[i] - t0) as f32 / source_fps;
    let duration = time(rows.len() - 1);
    let n = (duration * fps + 1e-4).floor() as usize + 1;
    let mut i = 0;
    (0..n)
        .map(|k| {
            let t = k as f32 / fps;
            while i + 2 < rows.len() && time(i + 1) <= t {
                i += 1;
            }
            let (a, b) = (time(i), time(i + 1));
            let x = ((t - a) / (b - a)).clamp(0.0, 1.0);
            poses[i].interpolate(&poses[i + 1], x)
        })
        .collect()
}

/// Shifts the clip vertically so the feet stand on y = 0: the floor is the 5th percentile over frames
/// of the lowest foot joint's height above its own rest height.
fn place_on_floor(poses: &mut [Pose], canonical: &Skeleton) {
    let rest = canonical.rest_positions();
    let mut lows: Vec<f32> = poses
        .iter()
        .map(|p| {
            let w = canonical.forward_kinematics(p);
            [LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT]
                .iter()
                .map(|&j| w.positions[j].y - rest[j].y)
                .fold(f32::INFINITY, f32::min)
        })
        .collect();
    lows.sort_by(f32::total_cmp);
    let floor = lows[lows.len() / 20];
    for p in poses {
        p.root_translation.y -= floor;
    }
}

/// Labels frames walk, turn or idle from the motion: planar speed and heading rate, smoothed over
/// half a second. (The corpus builder refines these labels.)
pub fn label_locomotion(clip: &mut MotionClip) {
    let n = clip.frame_count();
    let half = (clip.fps * 0.25) as usize;
    let heading = |f: usize| crate::skeleton::rotation::heading_of(clip.rotations(f)[PELVIS]);
    let labels: Vec<ActionLabel> = (0..n)
        .map(|f| {
            let (a, b) = (f.saturating_sub(half), (f + half).min(n - 1));
            if a == b {
                return ActionLabel::Idle;
            }
            let dt = (b - a) as f32 / clip.fps;
            let d = clip.root_translations[b] - clip.root_translations[a];
            let speed = (d.x * d.x + d.z * d.z).sqrt() / dt;
            let turn = crate::skeleton::rotation::wrap_angle(heading(b) - heading(a)).abs() / dt;
            if speed > 0.3 {
                ActionLabel::Walk
            } else if turn > 0.5 {
                ActionLabel::Turn
            } else {
                ActionLabel::Idle
            }
        })
        .collect();
    clip.labels = labels;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CMU-MotionBuilder-like hierarchy: (name, parent, offset, end site).
    type TestJoint = (&'static str, Option<usize>, [f32; 3], Option<[f32; 3]>);
    const JOINTS: &[TestJoint] = &[
        ("Hips", None, [0.0, 0.0, 0.0], None),
        ("LeftUpLeg", Some(0), [1.5, -1.5, 0.0], None),
        ("LeftLeg", Some(1), [0.0, -7.0, 0.0], None),
        ("LeftFoot", Some(2), [0.0, -7.0, 0.0], None),
        ("LeftToeBase", Some(3), [0.0, -0.5, 2.0], Some([0.0, 0.0, 1.0])),
        ("RightUpLeg", Some(0), [-1.5, -1.5, 0.0], None),
        ("RightLeg", Some(5), [0.0, -7.0, 0.0], None),
        ("RightFoot", Some(6), [0.0, -7.0, 0.0], None),
        ("RightToeBase", Some(7), [0.0, -0.5, 2.0], Some([0.0, 0.0, 1.0])),
        ("LowerBack", Some(0), [0.0, 0.0, 0.0], None),
        ("Spine", Some(9), [0.0, 2.2, 0.0], None),
        ("Spine1", Some(10), [0.0, 2.2, 0.0], None),
        ("Neck", Some(11), [0.0, 0.0, 0.0], None),
        ("Neck1", Some(12), [0.0, 1.4, 0.0], None),
        ("Head", Some(13), [0.0, 1.4, 0.0], Some([0.0, 1.5, 0.0])),
        ("LeftShoulder", Some(11), [0.0, 0.0, 0.0], None),
        ("LeftArm", Some(15), [3.0, 0.8, 0.0], None),
        ("LeftForeArm", Some(16), [5.0, 0.0, 0.0], None),
        ("LeftHand", Some(17), [3.4, 0.0, 0.0], None),
        ("LeftHandIndex1", Some(18), [0.8, 0.0, 0.0], Some([0.6, 0.0, 0.0])),
        ("RightShoulder", Some(11), [0.0, 0.0, 0.0], None),
        ("RightArm", Some(20), [-3.0, 0.8, 0.0], None),
        ("RightForeArm", Some(21), [-5.0, 0.0, 0.0], None),
        ("RightHand", Some(22), [-3.4, 0.0, 0.0], None),
        ("RightHandIndex1", Some(23), [-0.8, 0.0, 0.0], Some([-0.6, 0.0, 0.0])),
    ];
    const LEFT_FOREARM_FILE_INDEX: usize = 17;

    fn hierarchy_text() -> String {
        fn write(j: usize, depth: usize, out: &mut String) {
            let (name, parent, o, end) = JOINTS[j];
            let pad = "  ".repeat(depth);
            let kw = if parent.is_none() { "ROOT" } else { "JOINT" };
            out.push_str(&format!("{pad}{kw} {name}\n{pad}{{\n{pad}  OFFSET {} {} {}\n", o[0], o[1], o[2]));
            let channels = if parent.is_none() { "6 Xposition Yposition Zposition" } else { "3" };
            out.push_str(&format!("{pad}  CHANNELS {channels} Zrotation Yrotation Xrotation\n"));
            for c in (0..JOINTS.len()).filter(|c| JOINTS[*c].1 == Some(j)) {
                write(c, depth + 1, out);
            }
            if let Some(e) = end {
                out.push_str(&format!(
                    "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {} {} {}\n{pad}  }}\n",
                    e[0], e[1], e[2]
                ));
            }
            out.push_str(&format!("{pad}}}\n"));
        }
        let mut s = String::from("HIERARCHY\n");
        write(0, 0, &mut s);
        s.push_str("MOTION\n");
        s
    }

    fn small_bvh(frames: &[(f32, f32)]) -> BvhFile {
        // Motion: walk forward in z, the left elbow bending by the given angle (degrees about Y).
        // Channels are written in file (depth-first) order, which is the order of JOINTS here.
        let mut s = hierarchy_text();
        s.push_str(&format!("Frames: {}\nFrame Time: 0.0083333\n", frames.len()));
        for (z, elbow) in frames {
            let mut row = vec![0.0f32; 6 + (JOINTS.len() - 1) * 3];
            row[1] = 16.0;
            row[2] = *z;
            row[6 + (LEFT_FOREARM_FILE_INDEX - 1) * 3 + 1] = *elbow;
            s.push_str(&row.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(" "));
            s.push('\n');
        }
        parse_bvh(&s).unwrap()
    }

    #[test]
    fn bone_directions_follow_the_source() {
        let frames: Vec<(f32, f32)> = (0..121).map(|i| (i as f32 * 0.2, 90.0)).collect();
        let bvh = small_bvh(&frames);
        let map = BvhSkeletonMap::detect(&bvh).unwrap();
        assert_eq!(map.name, "cmu-motionbuilder");
        let opts = BvhImportOptions::default();
        let (clip, report) = import_bvh(&bvh, &map, &opts).unwrap();
        assert_eq!(report.frames, 30);
        let sk = Skeleton::canonical();
        let w = sk.forward_kinematics(&clip.pose(10));
        use crate::skeleton::*;
        // The source elbow bends 90 degrees about +Y: the forearm (+X at rest) points to -Z.
        let forearm = (w.positions[LEFT_WRIST] - w.positions[LEFT_ELBOW]).normalize();
        assert!(forearm.abs_diff_eq(Vec3::NEG_Z, 1e-3), "{forearm}");
        // The upper arm keeps the source direction (5, 0, 0); the collar bone (3, 0.8, 0).
        let upper = (w.positions[LEFT_ELBOW] - w.positions[LEFT_SHOULDER]).normalize();
        assert!(upper.abs_diff_eq(Vec3::X, 1e-3), "{upper}");
        let collar = (w.positions[LEFT_SHOULDER] - w.positions[LEFT_COLLAR]).normalize();
        assert!(collar.abs_diff_eq(Vec3::new(3.0, 0.8, 0.0).normalize(), 1e-3), "{collar}");
        // Legs straight down, feet on the floor.
        let shin = (w.positions[LEFT_ANKLE] - w.positions[LEFT_KNEE]).normalize();
        assert!(shin.abs_diff_eq(Vec3::NEG_Y, 1e-3));
        let lowest = [LEFT_FOOT, RIGHT_FOOT].iter().map(|&j| w.positions[j].y).fold(f32::INFINITY, f32::min);
        assert!((lowest - sk.rest_positions()[LEFT_FOOT].y).abs() < 0.03, "{lowest}");
        // 0.2 units per 1/120 s, scaled to canonical legs.
        let speed = clip.mean_root_speed();
        let expected = 0.2 * 120.0 * 0.056444 * sk.leg_length() / (14.0 * 0.056444);
        assert!((speed - expected).abs() < 0.01 * expected, "{speed} vs {expected}");
        assert!(clip.labels.iter().all(|l| *l == ActionLabel::Walk));
    }

    #[test]
    fn glitches_are_trimmed_or_bridged() {
        let mut frames: Vec<(f32, f32)> = (0..241).map(|i| (i as f32 * 0.1, 0.0)).collect();
        frames[1].0 = -500.0; // a corrupt first motion frame (like 07_12)
        frames[120].0 = 900.0; // a spike in the middle
        let bvh = small_bvh(&frames);
        let (clip, report) = import_bvh(&bvh, &BvhSkeletonMap::detect(&bvh).unwrap(), &Default::default()).unwrap();
        assert!(report.glitches.iter().any(|g| g.contains("corrupt")), "{:?}", report.glitches);
        assert!(report.glitches.iter().any(|g| g.contains("trimmed 1 frames at the start")), "{:?}", report.glitches);
        assert!(report.glitches.iter().any(|g| g.contains("bridged")), "{:?}", report.glitches);
        let max_step = clip.root_translations.windows(2).map(|w| (w[1] - w[0]).length()).fold(0.0, f32::max);
        assert!(max_step < 0.1, "{max_step}");
    }

    #[test]
    fn unknown_skeletons_are_reported() {
        let text = "HIERARCHY\nROOT Foo\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n0 0 0\n";
        let bvh = parse_bvh(text).unwrap();
        match BvhSkeletonMap::detect(&bvh) {
            Err(BvhImportError::UnknownSkeleton { missing }) => assert!(!missing.is_empty()),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn mirroring_swaps_sides() {
        let frames: Vec<(f32, f32)> = (0..61).map(|i| (i as f32 * 0.2, 60.0)).collect();
        let bvh = small_bvh(&frames);
        let map = BvhSkeletonMap::detect(&bvh).unwrap();
        let (clip, _) = import_bvh(&bvh, &map, &Default::default()).unwrap();
        let (mirror, _) = import_bvh(&bvh, &map, &BvhImportOptions { mirror: true, ..Default::default() }).unwrap();
        let sk = Skeleton::canonical();
        use crate::skeleton::*;
        let a = sk.forward_kinematics(&clip.pose(5)).positions;
        let b = sk.forward_kinematics(&mirror.pose(5)).positions;
        for j in 0..JOINT_COUNT {
            let m = b[mirror_joint(j)];
            assert!((a[j] - Vec3::new(-m.x, m.y, m.z)).length() < 1e-4);
        }
    }

    #[test]
    fn a_renamed_cmu_skeleton_imports_like_the_builtin_map() {
        let frames: Vec<(f32, f32)> = (0..61).map(|i| (i as f32 * 0.2, 60.0)).collect();
        let bvh = small_bvh(&frames);
        let mut renamed = bvh.clone();
        for j in &mut renamed.joints {
            j.name = format!("mixamorig:{}", j.name);
        }
        let map = BvhSkeletonMap::detect(&renamed).unwrap();
        assert_eq!(map.name, "auto");
        assert_eq!(map.unit_to_m, 0.056444, "14 units of leg are CMU's ASF unit");
        let (auto, _) = import_bvh(&renamed, &map, &Default::default()).unwrap();
        let (builtin, _) = import_bvh(&bvh, &BvhSkeletonMap::detect(&bvh).unwrap(), &Default::default()).unwrap();
        let sk = Skeleton::canonical();
        use crate::skeleton::*;
        let a = sk.forward_kinematics(&auto.pose(10)).positions;
        let b = sk.forward_kinematics(&builtin.pose(10)).positions;
        for (j, c) in
            [(LEFT_HIP, LEFT_KNEE), (RIGHT_KNEE, RIGHT_ANKLE), (LEFT_SHOULDER, LEFT_ELBOW), (LEFT_ELBOW, LEFT_WRIST)]
        {
            let angle = (a[c] - a[j]).angle_between(b[c] - b[j]);
            assert!(angle < 1e-3, "{}: {angle}", JOINT_NAMES[j]);
        }
        // Only the chest's tilt differs (CMU's map takes its frame as it is): joints stay close.
        for j in 0..BODY_JOINTS {
            assert!((a[j] - b[j]).length() < 0.03, "{}: {} vs {}", JOINT_NAMES[j], a[j], b[j]);
        }
    }

    /// A studio-style hierarchy (name, parent, world rest position in centimetres, world End Site),
    /// whose bones run along their joints' local +X with arbitrary rolls, as Maya-like exporters
    /// write them.
    const STUDIO: &[TestJoint] = &[
        ("Hips", None, [0.0, 95.0, 0.0], None),
        ("Chest", Some(0), [0.0, 120.0, -2.0], None),
        ("Neck", Some(1), [0.0, 150.0, 0.0], None),
        ("Head", Some(2), [0.0, 160.0, 1.0], Some([0.0, 180.0, 1.0])),
        ("Shoulder_L", Some(1), [4.0, 145.0, 0.0], None),
        ("UpperArm_L", Some(4), [17.0, 145.0, 0.0], None),
        ("LowerArm_L", Some(5), [45.0, 145.0, 0.0], None),
        ("Hand_L", Some(6), [70.0, 145.0, 0.0], Some([80.0, 145.0, 0.0])),
        ("Shoulder_R", Some(1), [-4.0, 145.0, 0.0], None),
        ("UpperArm_R", Some(8), [-17.0, 145.0, 0.0], None),
        ("LowerArm_R", Some(9), [-45.0, 145.0, 0.0], None),
        ("Hand_R", Some(10), [-70.0, 145.0, 0.0], Some([-80.0, 145.0, 0.0])),
        ("UpperLeg_L", Some(0), [9.0, 90.0, 0.0], None),
        ("LowerLeg_L", Some(12), [9.0, 47.0, 0.0], None),
        ("Foot_L", Some(13), [9.0, 5.0, 0.0], None),
        ("Toe_L", Some(14), [9.0, 0.0, 12.0], Some([9.0, 0.0, 18.0])),
        ("UpperLeg_R", Some(0), [-9.0, 90.0, 0.0], None),
        ("LowerLeg_R", Some(16), [-9.0, 47.0, 0.0], None),
        ("Foot_R", Some(17), [-9.0, 5.0, 0.0], None),
        ("Toe_R", Some(18), [-9.0, 0.0, 12.0], Some([-9.0, 0.0, 18.0])),
    ];

    /// Rest world rotations of [`STUDIO`]: local +X along the bone (towards the first child or the
    /// End Site), rolled about it by a different angle per joint.
    fn studio_rest_rotations() -> Vec<Quat> {
        (0..STUDIO.len())
            .map(|j| {
                let p = Vec3::from(STUDIO[j].2);
                let target = (0..STUDIO.len()).find(|&c| STUDIO[c].1 == Some(j)).map(|c| Vec3::from(STUDIO[c].2));
                let target = target.or(STUDIO[j].3.map(Vec3::from)).unwrap();
                Quat::from_rotation_arc(Vec3::X, (target - p).normalize())
                    * Quat::from_rotation_x(0.9 * (j as f32 + 1.0))
            })
            .collect()
    }

    /// A walking-like pose of [`STUDIO`] as world-space turns of each joint (applied down the chain).
    fn studio_turn(j: usize) -> Quat {
        match STUDIO[j].0 {
            "Hips" => Quat::from_rotation_y(0.3),
            "Chest" => Quat::from_rotation_x(0.1),
            "UpperLeg_L" => Quat::from_rotation_x(-0.4),
            "LowerLeg_L" => Quat::from_rotation_x(0.5),
            "UpperLeg_R" => Quat::from_rotation_x(0.3),
            "LowerLeg_R" => Quat::from_rotation_x(0.2),
            "UpperArm_L" => Quat::from_rotation_z(-1.2),
            "LowerArm_L" => Quat::from_rotation_y(-0.4),
            "UpperArm_R" => Quat::from_rotation_z(1.2),
            "Head" => Quat::from_rotation_y(0.2),
            _ => Quat::IDENTITY,
        }
    }

    /// The BVH text of [`STUDIO`] in the walking-like pose, six channels on every joint, `frames`
    /// frames stepping 2 cm forward each; and the posed world positions (cm) of its last frame.
    fn studio_bvh(frames: usize) -> (String, Vec<Vec3>) {
        let rest = studio_rest_rotations();
        let n = STUDIO.len();
        let (mut turn, mut posed) = (vec![Quat::IDENTITY; n], vec![Vec3::ZERO; n]);
        let mut text = String::from("HIERARCHY\n");
        let mut row = Vec::new();
        for (j, (name, parent, p, end)) in STUDIO.iter().enumerate() {
            let p = Vec3::from(*p);
            let (offset, local) = match *parent {
                Some(q) => {
                    let q_rest = Vec3::from(STUDIO[q].2);
                    turn[j] = turn[q] * studio_turn(j);
                    posed[j] = posed[q] + turn[q] * (p - q_rest);
                    (rest[q].inverse() * (p - q_rest), rest[q].inverse() * studio_turn(j) * rest[j])
                }
                None => {
                    turn[j] = studio_turn(j);
                    posed[j] = p;
                    (Vec3::ZERO, turn[j] * rest[j])
                }
            };
            let depth = std::iter::successors(*parent, |&q| STUDIO[q].1).count();
            let pad = "  ".repeat(depth);
            let kw = if parent.is_none() { "ROOT" } else { "JOINT" };
            text += &format!("{pad}{kw} {name}\n{pad}{{\n{pad}  OFFSET {} {} {}\n", offset.x, offset.y, offset.z);
            text += &format!("{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n");
            if let Some(e) = end {
                let e = rest[j].inverse() * (Vec3::from(*e) - p);
                text += &format!("{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {} {} {}\n{pad}  }}\n", e.x, e.y, e.z);
            }
            // Close this joint and any ancestors the next joint in file order is not below.
            let next_parent = STUDIO.get(j + 1).and_then(|c| c.1);
            let mut open = Some(j);
            while let Some(o) = open {
                if Some(o) == next_parent {
                    break;
                }
                let d = std::iter::successors(STUDIO[o].1, |&q| STUDIO[q].1).count();
                text += &format!("{}}}\n", "  ".repeat(d));
                open = STUDIO[o].1;
            }
            let (z, y, x) = local.to_euler(bevy::math::EulerRot::ZYX);
            let position = if parent.is_none() { p } else { Vec3::ZERO };
            row.push([position.x, position.y, position.z, z.to_degrees(), y.to_degrees(), x.to_degrees()]);
        }
        text += &format!("MOTION\nFrames: {frames}\nFrame Time: 0.0333333\n");
        for f in 0..frames {
            let mut values: Vec<f32> = row.iter().flatten().copied().collect();
            values[2] += 2.0 * f as f32;
            text += &values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(" ");
            text.push('\n');
        }
        let last = Vec3::new(0.0, 0.0, 2.0 * (frames - 1) as f32);
        (text, posed.iter().map(|p| *p + last).collect())
    }

    #[test]
    fn a_studio_capture_with_bones_along_x_imports_by_name() {
        let (text, posed) = studio_bvh(6);
        let bvh = parse_bvh(&text).unwrap();
        let source: Vec<Vec3> = bvh.world_positions(5);
        for (j, p) in posed.iter().enumerate() {
            assert!((source[j] - *p).length() < 0.01, "test file: {} at {} not {p}", STUDIO[j].0, source[j]);
        }
        let map = BvhSkeletonMap::detect(&bvh).unwrap();
        assert_eq!(map.name, "auto");
        assert_eq!(map.unit_to_m, 0.01, "centimetres");
        let opts = BvhImportOptions { drop_first_frame: false, ..Default::default() };
        let (clip, report) = import_bvh(&bvh, &map, &opts).unwrap();
        assert_eq!((report.skeleton.as_str(), report.frames), ("auto", 6));
        let sk = Skeleton::canonical();
        let w = sk.forward_kinematics(&clip.pose(5)).positions;
        use crate::skeleton::*;
        let at = |name: &str| posed[STUDIO.iter().position(|j| j.0 == name).unwrap()];
        // Every canonical bone points where the source bone does, whatever the source's bone axes.
        let bones = [
            (LEFT_HIP, LEFT_KNEE, "UpperLeg_L", "LowerLeg_L"),
            (LEFT_KNEE, LEFT_ANKLE, "LowerLeg_L", "Foot_L"),
            (RIGHT_HIP, RIGHT_KNEE, "UpperLeg_R", "LowerLeg_R"),
            (RIGHT_KNEE, RIGHT_ANKLE, "LowerLeg_R", "Foot_R"),
            (LEFT_ANKLE, LEFT_FOOT, "Foot_L", "Toe_L"),
            (LEFT_COLLAR, LEFT_SHOULDER, "Shoulder_L", "UpperArm_L"),
            (LEFT_SHOULDER, LEFT_ELBOW, "UpperArm_L", "LowerArm_L"),
            (LEFT_ELBOW, LEFT_WRIST, "LowerArm_L", "Hand_L"),
            (RIGHT_SHOULDER, RIGHT_ELBOW, "UpperArm_R", "LowerArm_R"),
            (NECK, HEAD, "Neck", "Head"),
            // The hips and collars branch sideways: right only with the pelvis and chest rolled.
            (RIGHT_HIP, LEFT_HIP, "UpperLeg_R", "UpperLeg_L"),
            (RIGHT_COLLAR, LEFT_COLLAR, "Shoulder_R", "Shoulder_L"),
        ];
        for (j, c, sj, sc) in bones {
            let angle = (w[c] - w[j]).angle_between(at(sc) - at(sj)).to_degrees();
            assert!(angle < 0.5, "{} -> {}: {angle:.2} deg", JOINT_NAMES[j], JOINT_NAMES[c]);
        }
        // Sensible as a body: feet below the hips, the head above, the left leg forward.
        assert!(w[LEFT_ANKLE].y < w[LEFT_HIP].y - 0.6 && w[RIGHT_ANKLE].y < w[RIGHT_HIP].y - 0.6);
        assert!(w[HEAD].y > w[PELVIS].y + 0.4, "{} vs {}", w[HEAD], w[PELVIS]);
        let forward = Quat::from_rotation_y(0.3) * Vec3::Z;
        assert!((w[LEFT_ANKLE] - w[RIGHT_ANKLE]).dot(forward) > 0.1);
        assert!((w[LEFT_HIP] - w[RIGHT_HIP]).dot(Quat::from_rotation_y(0.3) * Vec3::X) > 0.0, "left stays left");
        let leg_m = ((at("LowerLeg_L") - at("UpperLeg_L")).length() + (at("Foot_L") - at("LowerLeg_L")).length())
            * map.unit_to_m;
        assert!((leg_m - 0.85).abs() < 0.01, "{leg_m}");
    }

    #[test]
    fn units_are_guessed_from_the_leg() {
        assert_eq!(guess_unit_to_m(85.0), 0.01);
        assert_eq!(guess_unit_to_m(0.9), 1.0);
        assert_eq!(guess_unit_to_m(33.0), 0.0254);
        assert_eq!(guess_unit_to_m(870.0), 0.001);
        assert_eq!(guess_unit_to_m(14.0), 0.056444);
        assert!((guess_unit_to_m(4.0) * 4.0 - 0.85).abs() < 1e-6, "no unit fits: scaled to 0.85 m");
    }

    #[test]
    fn a_chain_of_bones_is_an_unknown_skeleton_naming_what_is_missing() {
        let mut text = String::from(
            "HIERARCHY\nROOT Bone\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n",
        );
        for i in 1..5 {
            text += &format!("JOINT Bone.{i:03}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n");
        }
        text += "End Site\n{\nOFFSET 0 1 0\n}\n";
        text += &"}\n".repeat(5);
        text += &format!("MOTION\nFrames: 2\nFrame Time: 0.1\n{}\n{}\n", ["0"; 18].join(" "), ["0"; 18].join(" "));
        let bvh = parse_bvh(&text).unwrap();
        assert_eq!(bvh.joints.len(), 5);
        let err = BvhSkeletonMap::detect(&bvh).unwrap_err();
        assert!(err.to_string().contains("missing joints: pelvis, left_hip"), "{err}");
        let BvhImportError::UnknownSkeleton { missing } = err else { panic!("not an unknown skeleton") };
        let want: Vec<&str> = crate::rig::names::REQUIRED_JOINTS.iter().map(|&j| JOINT_NAMES[j]).collect();
        assert_eq!(missing, want);
    }
}
