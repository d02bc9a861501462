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
    /// Short identifier (`"cmu-motionbuilder"`, `"cmu-daz"`), copied into [`BvhImportReport::skeleton`].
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

    /// The first built-in map whose joints all exist in `bvh`, or an error listing what the closest
    /// one misses.
    pub fn detect(bvh: &BvhFile) -> Result<Self, BvhImportError> {
        let mut best: Option<(usize, Vec<String>)> = None;
        for map in Self::builtin() {
            let missing = map.missing_joints(bvh);
            if missing.is_empty() {
                return Ok(map);
            }
            if best.as_ref().is_none_or(|(n, _)| missing.len() < *n) {
                best = Some((missing.len(), missing));
            }
        }
        Err(BvhImportError::UnknownSkeleton { missing: best.map(|b| b.1).unwrap_or_default() })
    }

    fn missing_joints(&self, bvh: &BvhFile) -> Vec<String> {
        let mut missing = Vec::new();
        for e in &self.joints {
            let mut need = vec![];
            if e.direction != BoneDirection::InheritParent {
                need.push(&e.source);
            }
            if let BoneDirection::Joint(d) = &e.direction {
                need.push(d);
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

/// Why a BVH file could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum BvhImportError {
    /// The text is not valid BVH.
    #[error(transparent)]
    Parse(#[from] BvhError),
    /// No built-in [`BvhSkeletonMap`] finds all its joints in the file (or a map names a joint the
    /// file lacks).
    #[error("unknown skeleton: no built-in joint map fits (missing joints: {})", missing.join(", "))]
    UnknownSkeleton {
        /// Source joint names that the closest built-in map (or the given map) needs but the file lacks.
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
            let source_dir = match &e.direction {
                BoneDirection::Joint(d) => Some(zero[find(d)?] - zero[s]),
                BoneDirection::EndSite => bvh.joints[s].end_site,
                BoneDirection::Frame | BoneDirection::InheritParent => None,
            };
            let align = match source_dir {
                Some(d) => rotation_between(canonical_bone_direction(e.canonical, &rest), d),
                None => Quat::IDENTITY,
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
}
