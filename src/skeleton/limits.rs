//! Per-joint rotation limits of the canonical skeleton, as swing/twist ranges in the parent frame.
//!
//! Every local rotation is split into a twist about the joint's rest bone direction and a swing that
//! moves the bone (`q = swing * twist`). The swing is written as a rotation vector (axis * angle, the
//! axis perpendicular to the bone) and measured along two anatomical axes: `flex` and `side`. Each of
//! the three numbers has its own range, so a limit is a box in (flex, side, twist). Knees and elbows
//! are hinges (wide flex range one way, a few degrees elsewhere), fingers flex mostly towards the palm.
//!
//! Only the centre and left joints are tabled; a right joint is checked by mirroring its rotation onto
//! the left side (the right side of the canonical skeleton mirrors the left exactly), so the limits are
//! symmetric by construction. The pelvis is the root: its rotation is the body's orientation in the
//! world and is not limited.
//!
//! The ranges are anatomical ranges of motion, widened where the CMU capture (retargeted by
//! `bvh::import`) needs it; `tests::real_capture_is_within_the_limits` checks the capture.

use bevy::math::{Quat, Vec3};

use super::{
    FINGER_JOINTS_PER_HAND, HEAD, JOINT_COUNT, JointId, LEFT_ANKLE, LEFT_COLLAR, LEFT_ELBOW, LEFT_FOOT,
    LEFT_HAND_FIRST, LEFT_HIP, LEFT_KNEE, LEFT_SHOULDER, LEFT_WRIST, NECK, PELVIS, Pose, RIGHT_HAND_FIRST, SPINE1,
    SPINE2, SPINE3, Skeleton, bone_child, mirror_joint,
};

/// A closed range of angles in radians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleRange {
    /// Lower bound (radians).
    pub min: f32,
    /// Upper bound (radians).
    pub max: f32,
}

impl AngleRange {
    /// The range from `min` to `max` radians.
    pub const fn new(min: f32, max: f32) -> Self {
        Self { min, max }
    }

    /// How far `a` lies outside the range (0 inside).
    pub fn excess(self, a: f32) -> f32 {
        (self.min - a).max(a - self.max).max(0.0)
    }

    /// `a` clamped into the range.
    pub fn clamp(self, a: f32) -> f32 {
        a.clamp(self.min, self.max)
    }
}

/// The limit of one joint: its frame (bone axis, flex axis, side axis, all in the parent frame, which
/// is also the joint's rest frame) and the allowed swing and twist.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimit {
    /// Rest direction of the bone the joint moves (unit). Twist turns about it.
    pub bone_axis: Vec3,
    /// Unit axis perpendicular to the bone; a positive swing about it is this joint's "flex".
    pub flex_axis: Vec3,
    /// `bone_axis x flex_axis`.
    pub side_axis: Vec3,
    /// Allowed swing about `flex_axis`.
    pub flex: AngleRange,
    /// Allowed swing about `side_axis`.
    pub side: AngleRange,
    /// Allowed twist about `bone_axis`.
    pub twist: AngleRange,
}

/// A rotation split into its swing components and its twist, radians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwingTwist {
    /// The swing's rotation vector along the flex axis.
    pub flex: f32,
    /// The swing's rotation vector along the side axis.
    pub side: f32,
    /// Twist about the bone axis, in (-pi, pi] (0 for a half-turn swing, where it is undefined).
    pub twist: f32,
}

impl JointLimit {
    fn new(bone: Vec3, flex_reference: Vec3, flex: AngleRange, side: AngleRange, twist: AngleRange) -> Self {
        let bone_axis = bone.normalize();
        let flex_axis = (flex_reference - bone_axis * flex_reference.dot(bone_axis)).normalize();
        Self { bone_axis, flex_axis, side_axis: bone_axis.cross(flex_axis), flex, side, twist }
    }

    /// Splits a local rotation into (flex, side, twist).
    pub fn decompose(&self, q: Quat) -> SwingTwist {
        let q = if q.w < 0.0 { -q } else { q }.normalize();
        let v = Vec3::new(q.x, q.y, q.z);
        let along = v.dot(self.bone_axis);
        let twist_q =
            Quat::from_xyzw(self.bone_axis.x * along, self.bone_axis.y * along, self.bone_axis.z * along, q.w);
        let (twist, twist_q) = if twist_q.length_squared() < 1e-12 {
            // A half-turn swing: the twist is undefined, take none.
            (0.0, Quat::IDENTITY)
        } else {
            let t = twist_q.normalize();
            (super::rotation::wrap_angle(2.0 * along.atan2(q.w)), t)
        };
        let swing = q * twist_q.inverse();
        let swing = if swing.w < 0.0 { -swing } else { swing };
        let sv = Vec3::new(swing.x, swing.y, swing.z);
        let s = sv.length();
        let rotvec = if s < 1e-9 { Vec3::ZERO } else { sv / s * (2.0 * s.atan2(swing.w)) };
        SwingTwist { flex: rotvec.dot(self.flex_axis), side: rotvec.dot(self.side_axis), twist }
    }

    /// Builds the rotation with the given components.
    pub fn compose(&self, st: SwingTwist) -> Quat {
        let rotvec = self.flex_axis * st.flex + self.side_axis * st.side;
        let swing = Quat::from_scaled_axis(rotvec);
        let twist = Quat::from_axis_angle(self.bone_axis, st.twist);
        (swing * twist).normalize()
    }

    /// Radians by which `q` lies outside the limit (0 inside): the length of the swing excess plus the
    /// twist excess.
    pub fn excess(&self, q: Quat) -> f32 {
        let st = self.decompose(q);
        let e1 = self.flex.excess(st.flex);
        let e2 = self.side.excess(st.side);
        (e1 * e1 + e2 * e2).sqrt() + self.twist.excess(st.twist)
    }

    /// The nearest rotation inside the limit (componentwise), `q` itself when inside.
    pub fn clamp(&self, q: Quat) -> Quat {
        let st = self.decompose(q);
        let clamped = SwingTwist {
            flex: self.flex.clamp(st.flex),
            side: self.side.clamp(st.side),
            twist: self.twist.clamp(st.twist),
        };
        if clamped == st { q } else { self.compose(clamped) }
    }
}

/// The left elbow's hinge axis in its parent frame (before normalisation); flexion is negative about it.
const ELBOW_HINGE: Vec3 = Vec3::new(0.0, 1.0, -0.62);

const fn r(min_deg: f32, max_deg: f32) -> AngleRange {
    AngleRange::new(min_deg.to_radians(), max_deg.to_radians())
}

/// The limits of all joints: index by [`JointId`]. `None` for the pelvis (the root) and for right
/// joints, which use their left counterpart through mirroring (see [`joint_limit_excess`]).
pub struct JointLimits {
    left: Vec<Option<JointLimit>>,
}

impl JointLimits {
    /// The canonical skeleton's limits.
    pub fn canonical() -> Self {
        let sk = Skeleton::canonical();
        let bone = |j: JointId| bone_child(j).map_or(sk.offsets[j], |c| sk.offsets[c]);
        let mut left = vec![None; JOINT_COUNT];
        // Spine and head: vertical bones; flex = pitch about +X (positive bends forward), side = roll
        // towards the left/right, twist = yaw.
        for (j, flex, side, twist) in [
            (SPINE1, r(-35.0, 60.0), r(-35.0, 35.0), r(-55.0, 55.0)),
            (SPINE2, r(-30.0, 45.0), r(-30.0, 30.0), r(-35.0, 35.0)),
            (SPINE3, r(-30.0, 45.0), r(-30.0, 30.0), r(-35.0, 35.0)),
            (NECK, r(-55.0, 60.0), r(-45.0, 45.0), r(-60.0, 60.0)),
            (HEAD, r(-70.0, 80.0), r(-75.0, 75.0), r(-60.0, 60.0)),
        ] {
            left[j] = Some(JointLimit::new(bone(j), Vec3::X, flex, side, twist));
        }
        // Legs. Hip: flex = swing about +X (negative lifts the thigh forward), side = abduction.
        left[LEFT_HIP] =
            Some(JointLimit::new(bone(LEFT_HIP), Vec3::X, r(-130.0, 65.0), r(-35.0, 60.0), r(-60.0, 50.0)));
        // Knee: a hinge about +X, flexing the shin backwards (positive).
        left[LEFT_KNEE] =
            Some(JointLimit::new(bone(LEFT_KNEE), Vec3::X, r(-10.0, 150.0), r(-15.0, 15.0), r(-35.0, 50.0)));
        // Ankle: dorsi/plantar flexion about +X (negative lifts the toes), some inversion/eversion.
        left[LEFT_ANKLE] =
            Some(JointLimit::new(bone(LEFT_ANKLE), Vec3::X, r(-60.0, 60.0), r(-45.0, 45.0), r(-35.0, 35.0)));
        left[LEFT_FOOT] =
            Some(JointLimit::new(bone(LEFT_FOOT), Vec3::X, r(-60.0, 75.0), r(-25.0, 25.0), r(-20.0, 20.0)));
        // Arms (bones along +X): flex = swing about +Y (negative brings the bone forward, towards +Z),
        // side = swing about +X x +Y = +Z (positive raises the bone, negative lowers it).
        left[LEFT_COLLAR] =
            Some(JointLimit::new(bone(LEFT_COLLAR), Vec3::Y, r(-40.0, 35.0), r(-35.0, 45.0), r(-40.0, 40.0)));
        left[LEFT_SHOULDER] =
            Some(JointLimit::new(bone(LEFT_SHOULDER), Vec3::Y, r(-140.0, 85.0), r(-115.0, 115.0), r(-110.0, 100.0)));
        // Elbow: a hinge about +Y, the forearm flexing forward (negative); twist is the forearm's
        // pronation/supination.
        // The capture's hinge axis leans about 32 degrees from +Y towards -Z (the upper arm's rest twist
        // in the CMU skeletons), so the hinge is tabled about that axis.
        left[LEFT_ELBOW] =
            Some(JointLimit::new(bone(LEFT_ELBOW), ELBOW_HINGE, r(-155.0, 10.0), r(-15.0, 15.0), r(-100.0, 100.0)));
        left[LEFT_WRIST] =
            Some(JointLimit::new(bone(LEFT_WRIST), Vec3::Y, r(-50.0, 50.0), r(-85.0, 80.0), r(-95.0, 95.0)));
        // Fingers: flex about `bone x -Y` (towards the palm, as `finger_curl_rotations` bends them).
        for f in 0..FINGER_JOINTS_PER_HAND {
            let j = LEFT_HAND_FIRST + f;
            let b = bone(j);
            let flex_ref = b.cross(Vec3::NEG_Y);
            let (finger, segment) = (f / 3, f % 3);
            let limit = match (finger, segment) {
                (0, 0) => JointLimit::new(b, flex_ref, r(-40.0, 60.0), r(-50.0, 50.0), r(-45.0, 45.0)),
                (0, _) => JointLimit::new(b, flex_ref, r(-20.0, 80.0), r(-20.0, 20.0), r(-20.0, 20.0)),
                (_, 0) => JointLimit::new(b, flex_ref, r(-25.0, 95.0), r(-25.0, 25.0), r(-15.0, 15.0)),
                (_, _) => JointLimit::new(b, flex_ref, r(-10.0, 110.0), r(-10.0, 10.0), r(-10.0, 10.0)),
            };
            left[j] = Some(limit);
        }
        Self { left }
    }

    /// The limit that applies to joint `j` after mirroring a right joint onto the left (`None` for
    /// the pelvis), and whether `j` is mirrored.
    fn limit_of(&self, j: JointId) -> Option<(&JointLimit, bool)> {
        if j == PELVIS || j >= JOINT_COUNT {
            return None;
        }
        let m = mirror_joint(j);
        let mirrored = m != j && is_right(j);
        let table = if mirrored { m } else { j };
        self.left[table].as_ref().map(|l| (l, mirrored))
    }

    /// Joint `j`'s flex axis in its parent frame (mirrored for right joints), with the sign a flexion
    /// has about it: the hinge axis of a knee or an elbow, for inverse kinematics that must stay inside
    /// the limits. `None` for the pelvis.
    pub fn flex_axis(&self, j: JointId) -> Option<Vec3> {
        let (limit, mirrored) = self.limit_of(j)?;
        let a = limit.flex_axis;
        Some(if mirrored { Vec3::new(a.x, -a.y, -a.z) } else { a })
    }

    /// Swing/twist components of joint `j`'s local rotation in its (left-side) limit frame.
    pub fn components(&self, j: JointId, q: Quat) -> Option<SwingTwist> {
        let (limit, mirrored) = self.limit_of(j)?;
        Some(limit.decompose(if mirrored { mirror_quat(q) } else { q }))
    }

    /// Radians by which joint `j`'s local rotation `q` lies outside its limit.
    pub fn excess(&self, j: JointId, q: Quat) -> f32 {
        match self.limit_of(j) {
            Some((limit, mirrored)) => limit.excess(if mirrored { mirror_quat(q) } else { q }),
            None => 0.0,
        }
    }

    /// Joint `j`'s local rotation `q` moved inside its limit.
    pub fn clamp(&self, j: JointId, q: Quat) -> Quat {
        match self.limit_of(j) {
            Some((limit, true)) => mirror_quat(limit.clamp(mirror_quat(q))),
            Some((limit, false)) => limit.clamp(q),
            None => q,
        }
    }

    /// Clamps every joint of a pose into its limit.
    pub fn clamp_pose(&self, pose: &mut Pose) {
        for (j, q) in pose.local_rotations.iter_mut().enumerate().take(JOINT_COUNT) {
            *q = self.clamp(j, *q);
        }
    }

    /// Every joint outside its limit, with the radians by which it is over.
    pub fn violations(&self, pose: &Pose) -> Vec<(JointId, f32)> {
        pose.local_rotations
            .iter()
            .enumerate()
            .take(JOINT_COUNT)
            .filter_map(|(j, q)| {
                let e = self.excess(j, *q);
                (e > VIOLATION_TOLERANCE).then_some((j, e))
            })
            .collect()
    }
}

/// Excess below this many radians (numerical noise of the decomposition) is not a violation.
pub const VIOLATION_TOLERANCE: f32 = 1e-4;

fn is_right(j: JointId) -> bool {
    use super::{
        RIGHT_ANKLE, RIGHT_COLLAR, RIGHT_ELBOW, RIGHT_FOOT, RIGHT_HIP, RIGHT_KNEE, RIGHT_SHOULDER, RIGHT_WRIST,
    };
    matches!(
        j,
        RIGHT_HIP | RIGHT_KNEE | RIGHT_ANKLE | RIGHT_FOOT | RIGHT_COLLAR | RIGHT_SHOULDER | RIGHT_ELBOW | RIGHT_WRIST
    ) || (RIGHT_HAND_FIRST..JOINT_COUNT).contains(&j)
}

/// The local rotation a joint's mirror image has (mirroring across the YZ plane).
fn mirror_quat(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

fn canonical_limits() -> &'static JointLimits {
    static LIMITS: std::sync::OnceLock<JointLimits> = std::sync::OnceLock::new();
    LIMITS.get_or_init(JointLimits::canonical)
}

/// Moves every joint of `pose` inside its limit (the canonical limits).
pub fn clamp_pose(pose: &mut Pose) {
    canonical_limits().clamp_pose(pose);
}

/// Every joint of `pose` outside its canonical limit, with the radians by which it is over.
pub fn limit_violations(pose: &Pose) -> Vec<(JointId, f32)> {
    canonical_limits().violations(pose)
}

/// The canonical limits (shared, built once).
pub fn joint_limits() -> &'static JointLimits {
    canonical_limits()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{Hand, JOINT_NAMES, RELAXED_CURL, finger_curl_rotations};

    fn cmu_dir() -> Option<std::path::PathBuf> {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/cmu-mocap");
        if p.is_dir() {
            Some(p)
        } else {
            eprintln!("skipping: {} is absent", p.display());
            None
        }
    }

    fn real_poses() -> Option<Vec<Pose>> {
        let dir = cmu_dir()?;
        let mut poses = Vec::new();
        for sub in ["mb-hahne-2010", "daz-hahne"] {
            let mut files: Vec<_> = std::fs::read_dir(dir.join(sub))
                .ok()?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
                .collect();
            files.sort();
            for f in files {
                let Ok((clip, _)) = crate::bvh::import_bvh_file(&f, &Default::default()) else { continue };
                poses.extend((0..clip.frame_count()).map(|i| clip.pose(i)));
            }
        }
        Some(poses)
    }

    #[test]
    #[ignore = "calibration printout"]
    fn print_real_capture_ranges() {
        let Some(poses) = real_poses() else { return };
        let limits = JointLimits::canonical();
        for j in 1..crate::skeleton::BODY_JOINTS {
            let mut comps: Vec<SwingTwist> =
                poses.iter().filter_map(|p| limits.components(j, p.local_rotations[j])).collect();
            let pct = |v: &mut Vec<f32>, q: f32| {
                v.sort_by(f32::total_cmp);
                v[((v.len() - 1) as f32 * q) as usize].to_degrees()
            };
            let mut fl: Vec<f32> = comps.iter().map(|c| c.flex).collect();
            let mut si: Vec<f32> = comps.iter().map(|c| c.side).collect();
            let mut tw: Vec<f32> = comps.iter().map(|c| c.twist).collect();
            println!(
                "{:>15} flex {:7.1} {:7.1} {:7.1} {:7.1} | side {:7.1} {:7.1} {:7.1} {:7.1} | twist {:7.1} {:7.1} {:7.1} {:7.1}",
                JOINT_NAMES[j],
                pct(&mut fl, 0.0),
                pct(&mut fl, 0.001),
                pct(&mut fl, 0.999),
                pct(&mut fl, 1.0),
                pct(&mut si, 0.0),
                pct(&mut si, 0.001),
                pct(&mut si, 0.999),
                pct(&mut si, 1.0),
                pct(&mut tw, 0.0),
                pct(&mut tw, 0.001),
                pct(&mut tw, 0.999),
                pct(&mut tw, 1.0),
            );
            comps.clear();
        }
    }

    #[test]
    fn real_capture_is_within_the_limits() {
        let Some(poses) = real_poses() else { return };
        let mut frames_with_violation = 0usize;
        let mut worst = (0, 0.0f32);
        let mut per_joint = [0usize; JOINT_COUNT];
        for p in &poses {
            let v = limit_violations(p);
            if !v.is_empty() {
                frames_with_violation += 1;
            }
            for (j, e) in v {
                per_joint[j] += 1;
                if e > worst.1 {
                    worst = (j, e);
                }
            }
        }
        let share = frames_with_violation as f32 / poses.len() as f32;
        for (j, n) in per_joint.iter().enumerate().filter(|(_, n)| **n > 0) {
            println!("{}: {n} frames over", JOINT_NAMES[j]);
        }
        println!(
            "{} real frames, {:.4}% with a violation, worst {} by {:.1} deg",
            poses.len(),
            share * 100.0,
            JOINT_NAMES[worst.0],
            worst.1.to_degrees()
        );
        assert!(share < 0.003, "{share}");
    }

    #[test]
    fn rest_and_relaxed_hands_are_inside() {
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        assert!(limit_violations(&pose).is_empty());
        for hand in Hand::BOTH {
            for curl in [0.0, RELAXED_CURL, 0.5, 1.0] {
                let rots = finger_curl_rotations(&sk, hand, curl);
                pose.local_rotations[hand.fingers()].copy_from_slice(&rots);
                assert!(limit_violations(&pose).is_empty(), "{hand:?} curl {curl}: {:?}", limit_violations(&pose));
            }
        }
    }

    #[test]
    fn decompose_compose_round_trip() {
        let limits = JointLimits::canonical();
        for j in 1..JOINT_COUNT {
            let (l, _) = limits.limit_of(j).unwrap();
            for (a, b, c) in [(0.3, -0.2, 0.4), (-1.2, 0.5, -0.7), (0.0, 0.0, 1.0), (1.4, 0.9, 0.0)] {
                let st = SwingTwist { flex: a, side: b, twist: c };
                let back = l.decompose(l.compose(st));
                assert!((back.flex - a).abs() < 1e-4 && (back.side - b).abs() < 1e-4 && (back.twist - c).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn knee_is_a_hinge_and_clamping_is_symmetric() {
        let sk = Skeleton::canonical();
        let mut pose = Pose::rest(&sk);
        // Knees bend backwards freely, not forwards, not sideways.
        pose.local_rotations[LEFT_KNEE] = Quat::from_rotation_x(2.0);
        assert!(limit_violations(&pose).is_empty());
        pose.local_rotations[LEFT_KNEE] = Quat::from_rotation_x(-0.8);
        let v = limit_violations(&pose);
        assert_eq!(v.len(), 1);
        assert!((v[0].1 - (0.8 - 10f32.to_radians())).abs() < 1e-3, "{v:?}");
        pose.local_rotations[LEFT_KNEE] = Quat::from_rotation_z(0.9);
        assert!(!limit_violations(&pose).is_empty());
        // A clamped pose has no violations, and mirroring commutes with clamping.
        let mut wild = Pose::rest(&sk);
        for (j, q) in wild.local_rotations.iter_mut().enumerate().skip(1) {
            *q = Quat::from_euler(bevy::math::EulerRot::XYZ, 2.5 * (j as f32).sin(), 1.7, -2.2 * (j as f32).cos());
        }
        let mut clamped = wild.clone();
        clamp_pose(&mut clamped);
        assert!(limit_violations(&clamped).is_empty(), "{:?}", limit_violations(&clamped));
        let mut mirrored = wild.mirrored();
        clamp_pose(&mut mirrored);
        let back = mirrored.mirrored();
        for j in 0..JOINT_COUNT {
            assert!(back.local_rotations[j].angle_between(clamped.local_rotations[j]) < 1e-3, "{}", JOINT_NAMES[j]);
        }
    }
}
