//! Retargeting canonical motion onto any humanoid rig: another rest pose, other bone lengths, other
//! joint names (given a name map). Our own humanoid is just one more rig, with the identity map.
//!
//! For a target joint `k` mapped to canonical joint `j`: `G_t(k) = G_c(j) * A_k * R_k`, where `R_k`
//! is the target's rest world rotation and `A_k` turns the target's rest bone direction into the
//! canonical rest bone direction. In the canonical T-pose the target therefore stands in a T-pose
//! whatever its own rest pose (A-pose, bent fingers), its bones then follow the canonical bones'
//! directions, and its own bone rolls are kept. Unmapped target joints keep their rest rotation
//! relative to their parent. Root motion is scaled by the ratio of leg lengths.
//!
//! The driven rig faces its file's forward (`facing`: canonical motion is expressed in the rig's
//! model frame turned by it) or, after [`Retargeter::face_forward`], canonical +Z whatever way the
//! file turns it (what the Bevy layer does: the character entity's transform says where it faces).
//! [`Retargeter::joint_frame`] says where a canonical joint's frame is on the driven rig, for
//! placing what is held in it (a grasped object in the wrist's) on the rig's own bone.
//!
//! Files: `mod.rs` ([`RigSkeleton`], [`RigMap`], [`Retargeter`]), [`gltf_rig`] (a rig's skeleton read
//! from a skinned glTF), [`names`] (canonical joints found from joint names and the hierarchy, for
//! rigs and BVH captures no built-in map fits).

pub mod gltf_rig;
pub mod names;

use bevy::math::{Affine3A, Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::skeleton::rotation::rotation_between;
use crate::skeleton::{JOINT_COUNT, JOINT_NAMES, JointId, LEFT_ANKLE, LEFT_HIP, LEFT_KNEE, PELVIS, Pose, Skeleton};

/// A rig's skeleton: joints in an order where parents precede children.
#[derive(Clone, Debug, PartialEq)]
pub struct RigSkeleton {
    /// Joint names as in the rig's file (empty for an unnamed glTF node).
    pub names: Vec<String>,
    /// Index of each joint's parent in this skeleton; `None` for a root (its parent is `root_parent`).
    pub parents: Vec<Option<usize>>,
    /// Rest local transform of each joint relative to its parent (translation, rotation, scale).
    pub rest_local: Vec<(Vec3, Quat, Vec3)>,
    /// Transform from the root joint's parent space to the character's model space (the armature
    /// nodes above the skeleton in a glTF scene).
    pub root_parent: Affine3A,
}

/// Errors building a rig or a retargeter.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The rig has no joint of this name, which the map gives for a canonical joint retargeting needs
    /// (the pelvis or the left hip, knee or ankle).
    #[error("the rig has no joint named {0:?} (needed by the joint map)")]
    MissingJoint(String),
    /// The map has no entry for this canonical joint, which retargeting needs.
    #[error("the joint map has no entry for the canonical {0}")]
    Unmapped(&'static str),
    /// The named joint's parent index is not smaller than its own.
    #[error("joint {0:?}'s parent comes after it")]
    BadOrder(String),
    /// The glTF file could not be read or holds no usable skin.
    #[error("glTF error in {path}: {message}")]
    Gltf {
        /// The file's path, as displayed.
        path: String,
        /// What went wrong (the `gltf` crate's error, or e.g. "the file has no skin").
        message: String,
    },
}

impl RigSkeleton {
    /// The canonical skeleton as a rig (our humanoid's rest pose).
    pub fn canonical() -> Self {
        let sk = Skeleton::canonical();
        Self {
            names: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            parents: crate::skeleton::PARENTS.to_vec(),
            rest_local: sk.offsets.iter().map(|o| (*o, Quat::IDENTITY, Vec3::ONE)).collect(),
            root_parent: Affine3A::IDENTITY,
        }
    }

    /// Index of the joint with exactly this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Model-space rest transforms of all joints.
    pub fn rest_world(&self) -> Vec<Affine3A> {
        let mut out: Vec<Affine3A> = Vec::with_capacity(self.names.len());
        for (k, (t, r, s)) in self.rest_local.iter().enumerate() {
            let local = Affine3A::from_scale_rotation_translation(*s, *r, *t);
            let parent = self.parents[k].map_or(self.root_parent, |p| out[p]);
            out.push(parent * local);
        }
        out
    }

    /// Checks that parents precede children.
    pub fn validate(&self) -> Result<(), RigError> {
        for (k, p) in self.parents.iter().enumerate() {
            if p.is_some_and(|p| p >= k) {
                return Err(RigError::BadOrder(self.names[k].clone()));
            }
        }
        Ok(())
    }
}

/// Canonical joint name -> rig joint name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigMap {
    /// Short identifier (`"humanoid"`, `"rigify"`, `"mixamo"`).
    pub name: String,
    /// (canonical joint name, rig joint name) pairs; canonical joints not listed drive nothing.
    pub joints: Vec<(String, String)>,
}

impl RigMap {
    /// Our humanoid: canonical names.
    pub fn humanoid() -> Self {
        Self { name: "humanoid".into(), joints: JOINT_NAMES.iter().map(|n| (n.to_string(), n.to_string())).collect() }
    }

    /// Blender Rigify / metarig names (`spine`, `thigh.L`, `f_index.01.L`, ...).
    pub fn rigify() -> Self {
        let mut joints: Vec<(String, String)> = [
            ("pelvis", "spine"),
            ("spine1", "spine.001"),
            ("spine2", "spine.002"),
            ("spine3", "spine.003"),
            ("neck", "spine.004"),
            ("head", "spine.005"),
        ]
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
        for (side, s) in [("left", "L"), ("right", "R")] {
            for (c, r) in [
                ("hip", "thigh"),
                ("knee", "shin"),
                ("ankle", "foot"),
                ("foot", "toe"),
                ("collar", "shoulder"),
                ("shoulder", "upper_arm"),
                ("elbow", "forearm"),
                ("wrist", "hand"),
            ] {
                joints.push((format!("{side}_{c}"), format!("{r}.{s}")));
            }
            for (finger, rigify) in [
                ("thumb", "thumb"),
                ("index", "f_index"),
                ("middle", "f_middle"),
                ("ring", "f_ring"),
                ("pinky", "f_pinky"),
            ] {
                for seg in 1..=3 {
                    joints.push((format!("{side}_{finger}{seg}"), format!("{rigify}.0{seg}.{s}")));
                }
            }
        }
        Self { name: "rigify".into(), joints }
    }

    /// Mixamo names without their `mixamorig:` prefix (the prefix is matched loosely, see
    /// [`RigMap::resolve`]).
    pub fn mixamo() -> Self {
        let mut joints = vec![
            ("pelvis".to_string(), "Hips".to_string()),
            ("spine1".into(), "Spine".into()),
            ("spine2".into(), "Spine1".into()),
            ("spine3".into(), "Spine2".into()),
            ("neck".into(), "Neck".into()),
            ("head".into(), "Head".into()),
        ];
        for (side, s) in [("left", "Left"), ("right", "Right")] {
            for (c, m) in [
                ("hip", "UpLeg"),
                ("knee", "Leg"),
                ("ankle", "Foot"),
                ("foot", "ToeBase"),
                ("collar", "Shoulder"),
                ("shoulder", "Arm"),
                ("elbow", "ForeArm"),
                ("wrist", "Hand"),
            ] {
                joints.push((format!("{side}_{c}"), format!("{s}{m}")));
            }
            for (finger, m) in
                [("thumb", "Thumb"), ("index", "Index"), ("middle", "Middle"), ("ring", "Ring"), ("pinky", "Pinky")]
            {
                for seg in 1..=3 {
                    joints.push((format!("{side}_{finger}{seg}"), format!("{s}Hand{m}{seg}")));
                }
            }
        }
        Self { name: "mixamo".into(), joints }
    }

    /// The built-in maps.
    pub fn builtin() -> Vec<Self> {
        vec![Self::humanoid(), Self::rigify(), Self::mixamo()]
    }

    /// For each canonical joint, the rig joint it drives (None when the map or the rig lacks it).
    /// Rig names match exactly, or after a namespace prefix ending in `:` or `_` (`mixamorig:Hips`).
    pub fn resolve(&self, rig: &RigSkeleton) -> Vec<Option<usize>> {
        let mut out = vec![None; JOINT_COUNT];
        for (canonical, target) in &self.joints {
            let Some(j) = crate::skeleton::joint_by_name(canonical) else { continue };
            out[j] = rig.names.iter().position(|n| {
                n == target || n.strip_suffix(target.as_str()).is_some_and(|p| p.ends_with(':') || p.ends_with('_'))
            });
        }
        out
    }

    /// The map for `rig`: the built-in map that resolves the most body joints when it resolves all
    /// of them; otherwise the map found from the rig's joint names and hierarchy
    /// ([`names::match_joints`], named `"auto"`) when that resolves more body joints, else that
    /// built-in map. So our own, Rigify and Mixamo rigs keep their exact maps, and other rigs
    /// (Unreal, VRM, Character Creator, ...) get a matched one. A matched joint whose name
    /// [`RigMap::resolve`] would find elsewhere first (an `ik_hand_l` before `hand_l`) is left out.
    pub fn detect(rig: &RigSkeleton) -> Self {
        let body =
            |m: &RigMap| m.resolve(rig).iter().take(crate::skeleton::BODY_JOINTS).filter(|j| j.is_some()).count();
        let builtin = Self::builtin().into_iter().max_by_key(body).expect("there are built-in maps");
        let resolved = body(&builtin);
        if resolved == crate::skeleton::BODY_JOINTS {
            return builtin;
        }
        let found = names::match_joints(&rig.names, &rig.parents);
        let mut auto = found.to_rig_map(&rig.names);
        // `resolve` also takes a name after a `_` prefix (`ik_hand_l` for `hand_l`): a pair that
        // resolves to another joint than the matched one would drive the wrong bone, so it goes.
        let via_names = auto.resolve(rig);
        auto.joints.retain(|(c, _)| crate::skeleton::joint_by_name(c).is_some_and(|j| via_names[j] == found.joints[j]));
        if body(&auto) > resolved { auto } else { builtin }
    }
}

/// A pose of a rig: local translation and rotation per rig joint (scales stay at rest).
#[derive(Clone, Debug, PartialEq)]
pub struct RigPose {
    /// Local translation of each rig joint (rig order): relative to its parent, or in the
    /// [`RigSkeleton::root_parent`] space for a root.
    pub translations: Vec<Vec3>,
    /// Local rotation of each rig joint (rig order), relative to its parent (or the root parent).
    pub rotations: Vec<Quat>,
}

/// A canonical joint's frame on a driven rig, in the rig's model space ([`Retargeter::joint_frame`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointFrame {
    /// The position of the rig joint the canonical joint drives.
    pub position: Vec3,
    /// The canonical joint's rotation as the rig shows it: the rig bone's rotation less its rest
    /// alignment, so an offset in the canonical joint's frame keeps its place relative to the bone.
    pub rotation: Quat,
    /// The rig bone's length over the canonical one (towards the bone's child joint), to scale
    /// offsets by: a larger hand holds its grip further from the wrist.
    pub scale: f32,
}

impl JointFrame {
    /// An offset given in the canonical joint's frame (position, rotation), placed on the rig.
    pub fn place(&self, position: Vec3, rotation: Quat) -> (Vec3, Quat) {
        (self.position + self.rotation * (position * self.scale), (self.rotation * rotation).normalize())
    }
}

/// Precomputed retargeting from the canonical skeleton onto one rig.
#[derive(Clone, Debug)]
pub struct Retargeter {
    rig: RigSkeleton,
    /// Per rig joint: the canonical joint driving it and `A_k * R_k`.
    drive: Vec<Option<(JointId, Quat)>>,
    /// Yaw from the canonical forward (+Z) to the rig's forward in its model space: canonical
    /// motion is expressed in this rotated frame, so a rig modelled facing +X walks towards +X.
    facing: Quat,
    /// A yaw of the whole driven rig about its model-space origin: identity (it faces `facing`) or
    /// `facing⁻¹` (it faces canonical +Z, [`Retargeter::face_forward`]).
    turn: Quat,
    /// For each canonical joint, the rig joint it drives.
    resolved: Vec<Option<usize>>,
    /// For each canonical joint, the rig's bone length over the canonical one ([`JointFrame::scale`]).
    bone_ratio: Vec<f32>,
    root: usize,
    /// The rig's rest pelvis position in model space, raised so its feet stand on y = 0.
    root_rest_world: Vec3,
    root_scale: f32,
    canonical: Skeleton,
}

impl Retargeter {
    /// Builds a retargeter. The map must resolve at least the pelvis, hips, knees and ankles (root
    /// motion needs them); other unmapped joints keep their rest pose.
    pub fn new(rig: RigSkeleton, map: &RigMap) -> Result<Self, RigError> {
        rig.validate()?;
        let canonical = Skeleton::canonical();
        let resolved = map.resolve(&rig);
        for j in [PELVIS, LEFT_HIP, LEFT_KNEE, LEFT_ANKLE] {
            if resolved[j].is_none() {
                let target = map.joints.iter().find(|(c, _)| c == JOINT_NAMES[j]).map(|(_, t)| t.clone());
                return Err(match target {
                    Some(t) => RigError::MissingJoint(t),
                    None => RigError::Unmapped(JOINT_NAMES[j]),
                });
            }
        }
        let rest = rig.rest_world();
        let rest_pos: Vec<Vec3> = rest.iter().map(|a| Vec3::from(a.translation)).collect();
        let rest_world_rot: Vec<Quat> =
            rest.iter().map(|a| Quat::from_mat3a(&orthonormal(a.matrix3)).normalize()).collect();
        let canonical_rest = canonical.rest_positions();
        let facing = rig_facing(&resolved, &rest_pos);
        let mut drive = vec![None; rig.names.len()];
        for (j, k) in resolved.iter().enumerate() {
            let Some(k) = *k else { continue };
            // Bone direction: towards the rig joint driven by the canonical joint's main child.
            let align = match crate::skeleton::bone_child(j).and_then(|c| resolved[c].map(|kc| (c, kc))) {
                Some((c, kc)) => {
                    rotation_between(rest_pos[kc] - rest_pos[k], facing * (canonical_rest[c] - canonical_rest[j]))
                }
                None => Quat::IDENTITY,
            };
            drive[k] = Some((j, align * rest_world_rot[k]));
        }
        let root = resolved[PELVIS].expect("checked");
        let leg = |a: JointId, b: JointId| (rest_pos[resolved[b].unwrap()] - rest_pos[resolved[a].unwrap()]).length();
        let rig_leg = leg(LEFT_HIP, LEFT_KNEE) + leg(LEFT_KNEE, LEFT_ANKLE);
        let root_scale = if rig_leg > 1e-6 { rig_leg / canonical.leg_length() } else { 1.0 };
        // The rig's floor in its model space: its toe (or ankle) joint's rest height minus the height
        // that joint has above the floor on the canonical skeleton, scaled. Rigs are grounded so
        // their feet stand on y = 0 of the character, whatever offset their file carries.
        use crate::skeleton::LEFT_FOOT;
        let floor_joint = if resolved[LEFT_FOOT].is_some() { LEFT_FOOT } else { LEFT_ANKLE };
        let rig_floor =
            rest_pos[resolved[floor_joint].expect("checked")].y - canonical_rest[floor_joint].y * root_scale;
        let mut root_rest_world = rest_pos[root];
        root_rest_world.y -= rig_floor;
        let bone_ratio = (0..JOINT_COUNT)
            .map(|j| {
                let bone = crate::skeleton::bone_child(j).and_then(|c| Some((c, resolved[j]?, resolved[c]?)));
                let ratio = bone.map(|(c, k, kc)| {
                    (rest_pos[kc] - rest_pos[k]).length() / (canonical_rest[c] - canonical_rest[j]).length().max(1e-6)
                });
                ratio.filter(|r| r.is_finite() && *r > 1e-3).unwrap_or(root_scale)
            })
            .collect();
        Ok(Self {
            root_rest_world,
            rig,
            drive,
            facing,
            turn: Quat::IDENTITY,
            resolved,
            bone_ratio,
            root,
            root_scale,
            canonical,
        })
    }

    /// Drives the rig facing canonical +Z in its model space whatever way its file turns it (the
    /// whole rig is turned by the inverse of [`Retargeter::facing`] about the model-space origin):
    /// where the model space is a character's, whose transform carries the heading of the motion.
    pub fn face_forward(mut self) -> Self {
        self.turn = self.facing.inverse();
        self
    }

    /// The rig this retargeter drives.
    pub fn rig(&self) -> &RigSkeleton {
        &self.rig
    }

    /// The yaw from canonical forward (+Z) to the rig's forward in its model space, as modelled.
    pub fn facing(&self) -> Quat {
        self.facing
    }

    /// The yaw from canonical forward (+Z) to where the driven rig faces in its model space:
    /// [`Retargeter::facing`], or identity after [`Retargeter::face_forward`]. Canonical motion
    /// appears on the rig turned by it.
    pub fn driven_facing(&self) -> Quat {
        (self.turn * self.facing).normalize()
    }

    /// The rig joint that canonical joint `j` drives.
    pub fn rig_joint(&self, j: JointId) -> Option<usize> {
        self.resolved.get(j).copied().flatten()
    }

    /// The model-space transform of rig joint `k` in `pose`: the root parent, then the joints' local
    /// transforms with their rest scales, as the engine composes the joint transforms written from
    /// the pose.
    pub fn joint_model_transform(&self, pose: &RigPose, k: usize) -> Affine3A {
        let mut m = Affine3A::IDENTITY;
        let mut joint = Some(k);
        while let Some(x) = joint {
            let local = Affine3A::from_scale_rotation_translation(
                self.rig.rest_local[x].2,
                pose.rotations[x],
                pose.translations[x],
            );
            m = local * m;
            joint = self.rig.parents[x];
        }
        self.rig.root_parent * m
    }

    /// Where canonical joint `j`'s frame is on the rig in `pose` (a [`Retargeter::retarget`] result),
    /// in model space: on the rig joint it drives, from that joint's transform in the pose. `None`
    /// when `j` drives no rig joint. An offset planned in the canonical joint's frame (a grasped
    /// object in the wrist's) placed with [`JointFrame::place`] follows the rig's own bone.
    pub fn joint_frame(&self, pose: &RigPose, j: JointId) -> Option<JointFrame> {
        let k = self.rig_joint(j)?;
        let (_, offset) = self.drive[k]?;
        let m = self.joint_model_transform(pose, k);
        let bone = Quat::from_mat3a(&orthonormal(m.matrix3)).normalize();
        // The bone's rotation is `turn * facing * G_c * facing⁻¹ * offset`: the canonical joint's
        // rotation as the rig shows it is `turn * facing * G_c`.
        Some(JointFrame {
            position: Vec3::from(m.translation),
            rotation: (bone * offset.inverse() * self.facing).normalize(),
            scale: self.bone_ratio[j],
        })
    }

    /// How much the rig's legs are longer than the canonical ones.
    pub fn root_scale(&self) -> f32 {
        self.root_scale
    }

    /// The rig pose for a canonical pose.
    pub fn retarget(&self, pose: &Pose) -> RigPose {
        let world_c = self.canonical.forward_kinematics(pose);
        let n = self.rig.names.len();
        let mut world = vec![Quat::IDENTITY; n];
        let mut rotations = vec![Quat::IDENTITY; n];
        let mut translations: Vec<Vec3> = self.rig.rest_local.iter().map(|(t, _, _)| *t).collect();
        let (_, parent_rot, _) = self.rig.root_parent.to_scale_rotation_translation();
        let frame = self.turn * self.facing;
        for k in 0..n {
            // Joints under the root parent are turned with the whole rig.
            let parent_world = self.rig.parents[k].map_or(self.turn * parent_rot, |p| world[p]);
            world[k] = match self.drive[k] {
                Some((j, offset)) => (frame * world_c.rotations[j] * self.facing.inverse() * offset).normalize(),
                None => parent_world * self.rig.rest_local[k].1,
            };
            let parent = self.rig.parents[k].map_or(parent_rot, |p| world[p]);
            rotations[k] = (parent.inverse() * world[k]).normalize();
        }
        let turned = !self.turn.abs_diff_eq(Quat::IDENTITY, 1e-7);
        if turned {
            // Other joints under the root parent keep their rest offsets, turned with the rig.
            let inv = self.rig.root_parent.inverse();
            for k in (0..n).filter(|&k| self.rig.parents[k].is_none() && k != self.root) {
                translations[k] =
                    inv.transform_point3(self.turn * self.rig.root_parent.transform_point3(translations[k]));
            }
        }
        // Root: planar motion scaled by leg length, height relative to the rig's own standing height.
        let c = self.facing * pose.root_translation;
        let rest_h = self.canonical.rest_pelvis_height();
        let target = self.turn
            * Vec3::new(
                c.x * self.root_scale,
                self.root_rest_world.y + (c.y - rest_h) * self.root_scale,
                c.z * self.root_scale,
            );
        let mut out = RigPose { translations, rotations };
        // Into the pelvis's parent space: the root parent's, or that of the joints above the pelvis
        // (an Unreal `root`, a Character Creator `CC_Base_Hip`), which keep their rest pose.
        let to_parent = match self.rig.parents[self.root] {
            Some(p) => self.joint_model_transform(&out, p).inverse(),
            None => self.rig.root_parent.inverse(),
        };
        out.translations[self.root] = to_parent.transform_point3(target);
        out
    }
}

/// The rig's forward direction in its model space, from its rest pose: left (hips and shoulders,
/// left minus right) crossed with up, flattened to the floor. Canonical: left +X, forward +Z.
fn rig_facing(resolved: &[Option<usize>], rest_pos: &[Vec3]) -> Quat {
    use crate::skeleton::{LEFT_SHOULDER, RIGHT_HIP, RIGHT_SHOULDER};
    let pair = |l: JointId, r: JointId| match (resolved[l], resolved[r]) {
        (Some(a), Some(b)) => rest_pos[a] - rest_pos[b],
        _ => Vec3::ZERO,
    };
    let left = pair(LEFT_HIP, RIGHT_HIP) + pair(LEFT_SHOULDER, RIGHT_SHOULDER);
    let forward = left.cross(Vec3::Y) * Vec3::new(1.0, 0.0, 1.0);
    match forward.try_normalize() {
        Some(f) => Quat::from_rotation_y(f.x.atan2(f.z)),
        None => Quat::IDENTITY,
    }
}

fn orthonormal(m: bevy::math::Mat3A) -> bevy::math::Mat3A {
    // Strip scale (and any shear) so a scaled armature still yields a pure rotation.
    let x = m.x_axis.normalize();
    let y = (m.y_axis - x * x.dot(m.y_axis)).normalize();
    bevy::math::Mat3A::from_cols(x, y, x.cross(y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::*;

    fn bent_pose() -> Pose {
        let sk = Skeleton::canonical();
        let mut p = Pose::rest(&sk);
        p.root_translation = Vec3::new(0.5, 0.9, 1.0);
        p.local_rotations[PELVIS] = Quat::from_rotation_y(0.8);
        p.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(1.2);
        p.local_rotations[RIGHT_KNEE] = Quat::from_rotation_x(1.0);
        p.local_rotations[LEFT_HAND_FIRST + 4] = Quat::from_rotation_z(-1.0);
        p
    }

    fn rig_world_positions(rig: &RigSkeleton, pose: &RigPose) -> Vec<Vec3> {
        let mut w: Vec<Affine3A> = Vec::new();
        for k in 0..rig.names.len() {
            let local =
                Affine3A::from_scale_rotation_translation(rig.rest_local[k].2, pose.rotations[k], pose.translations[k]);
            w.push(rig.parents[k].map_or(rig.root_parent, |p| w[p]) * local);
        }
        w.iter().map(|a| Vec3::from(a.translation)).collect()
    }

    #[test]
    fn identity_rig_reproduces_the_canonical_pose() {
        let r = Retargeter::new(RigSkeleton::canonical(), &RigMap::humanoid()).unwrap();
        let pose = bent_pose();
        let out = r.retarget(&pose);
        for j in 0..JOINT_COUNT {
            assert!(out.rotations[j].angle_between(pose.local_rotations[j]) < 1e-4, "{}", JOINT_NAMES[j]);
        }
        assert!((out.translations[PELVIS] - pose.root_translation).length() < 1e-5);
    }

    /// A rig with other names, longer bones (1.2), an A-pose (arms 40 degrees down), rolled bone
    /// frames and a scaled, rotated armature above it; the armature compensated so the rig stands in
    /// model space as ours does, or (`turned`) not: the rig then faces 1 rad from +Z.
    fn foreign_rig(turned: bool) -> RigSkeleton {
        let sk = Skeleton::canonical();
        let map = RigMap::mixamo();
        let mut rest_local = Vec::new();
        let roll = Quat::from_rotation_x(0.7);
        let a_pose = |j: JointId| match j {
            LEFT_SHOULDER => Quat::from_rotation_z(-0.7),
            RIGHT_SHOULDER => Quat::from_rotation_z(0.7),
            _ => Quat::IDENTITY,
        };
        // Build world rest rotations (A-pose arms, rolled frames) and convert to locals.
        let mut world_rot = vec![Quat::IDENTITY; JOINT_COUNT];
        let mut world_pos = vec![Vec3::ZERO; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            let parent_r = PARENTS[j].map_or(Quat::IDENTITY, |p| world_rot[p]);
            let parent_dir = PARENTS[j].map_or(Quat::IDENTITY, |p| {
                // accumulated A-pose bend of the parent chain
                let mut q = Quat::IDENTITY;
                let mut c = Some(p);
                while let Some(x) = c {
                    q = a_pose(x) * q;
                    c = PARENTS[x];
                }
                q
            });
            world_pos[j] = match PARENTS[j] {
                Some(p) => world_pos[p] + parent_dir * (sk.offsets[j] * 1.2),
                None => sk.offsets[j] * 1.2,
            };
            let mut bend = Quat::IDENTITY;
            let mut c = Some(j);
            while let Some(x) = c {
                bend = a_pose(x) * bend;
                c = PARENTS[x];
            }
            world_rot[j] = bend * roll;
            let local_t = match PARENTS[j] {
                Some(p) => world_rot[p].inverse() * (world_pos[j] - world_pos[p]),
                None => world_pos[j],
            };
            rest_local.push((local_t, parent_r.inverse() * world_rot[j], Vec3::ONE));
        }
        let names: Vec<String> = JOINT_NAMES
            .iter()
            .map(|n| format!("mixamorig:{}", map.joints.iter().find(|(c, _)| c == n).unwrap().1))
            .collect();
        let armature = Affine3A::from_scale_rotation_translation(
            Vec3::splat(0.5),
            Quat::from_rotation_y(1.0),
            Vec3::new(0.0, 0.0, 0.0),
        );
        // Compensate the armature so the rig stands in model space the same way.
        let inv = armature.inverse();
        let (t0, r0, _) = rest_local[0];
        let root_model = Affine3A::from_rotation_translation(r0, t0);
        let turn = if turned { Affine3A::from_rotation_y(1.0) } else { Affine3A::IDENTITY };
        let root_local = inv * turn * root_model;
        let (s, r, t) = root_local.to_scale_rotation_translation();
        rest_local[0] = (t, r, s);
        RigSkeleton { names, parents: PARENTS.to_vec(), rest_local, root_parent: armature }
    }

    #[test]
    fn a_pelvis_below_a_root_joint_still_carries_the_root_motion() {
        // Our skeleton under an extra, unmapped `root` joint (turned and offset, as an exporter's
        // root bone may be): the pelvis goes where the motion puts it, not to its rest offset.
        let mut rig = RigSkeleton::canonical();
        let root_rest = (Vec3::new(0.1, 0.0, -0.2), Quat::from_rotation_y(0.3), Vec3::ONE);
        let (t0, r0, s0) = rig.rest_local[PELVIS];
        let root_model = Affine3A::from_scale_rotation_translation(root_rest.2, root_rest.1, root_rest.0);
        let pelvis_local = root_model.inverse() * Affine3A::from_scale_rotation_translation(s0, r0, t0);
        let (s1, r1, t1) = pelvis_local.to_scale_rotation_translation();
        rig.rest_local[PELVIS] = (t1, r1, s1);
        rig.names.insert(0, "root".into());
        rig.rest_local.insert(0, root_rest);
        rig.parents = std::iter::once(None).chain(PARENTS.iter().map(|p| Some(p.map_or(0, |p| p + 1)))).collect();
        let r = Retargeter::new(rig.clone(), &RigMap::detect(&rig)).unwrap();
        let mut pose = bent_pose();
        pose.root_translation = Vec3::new(0.5, Skeleton::canonical().rest_pelvis_height() - 0.4, 1.0);
        let out = r.retarget(&pose);
        let pelvis = Vec3::from(r.joint_model_transform(&out, PELVIS + 1).translation);
        assert!((pelvis - pose.root_translation).length() < 1e-4, "{pelvis} vs {}", pose.root_translation);
    }

    #[test]
    fn a_foreign_rig_follows_bone_directions() {
        let sk = Skeleton::canonical();
        let map = RigMap::mixamo();
        let rig = foreign_rig(false);
        assert_eq!(RigMap::detect(&rig).name, "mixamo");
        let r = Retargeter::new(rig.clone(), &map).unwrap();
        assert!((r.root_scale() - 1.2).abs() < 1e-3);
        let pose = bent_pose();
        let out = r.retarget(&pose);
        let got = rig_world_positions(&rig, &out);
        let want = sk.forward_kinematics(&pose).positions;
        for (j, c) in [(LEFT_ELBOW, LEFT_WRIST), (RIGHT_KNEE, RIGHT_ANKLE), (LEFT_SHOULDER, LEFT_ELBOW), (SPINE3, NECK)]
        {
            let a = (got[c] - got[j]).normalize();
            let b = (want[c] - want[j]).normalize();
            assert!(a.angle_between(b) < 0.01, "{} -> {}: {a} vs {b}", JOINT_NAMES[j], JOINT_NAMES[c]);
        }
        // Planar root motion scaled by the leg ratio.
        assert!((got[PELVIS].x - 0.5 * 1.2).abs() < 1e-3 && (got[PELVIS].z - 1.2).abs() < 1e-3, "{}", got[PELVIS]);
    }

    /// The rig's joint positions against `frame.place` of the canonical joints' offsets in the
    /// canonical wrist's frame: the hand's finger bases land where the rig's are.
    fn assert_hand_follows(r: &Retargeter, rig: &RigSkeleton, out: &RigPose, hand: Hand, tolerance: f32) {
        let sk = Skeleton::canonical();
        let frame = r.joint_frame(out, hand.wrist()).unwrap();
        let got = rig_world_positions(rig, out);
        let rest = sk.rest_positions();
        let k = |j: JointId| r.rig_joint(j).unwrap();
        assert!((frame.position - got[k(hand.wrist())]).length() < 1e-4);
        for finger in [0, 3, 6, 9, 12] {
            let j = hand.fingers().start + finger;
            let offset = rest[j] - rest[hand.wrist()];
            let (p, _) = frame.place(offset, Quat::IDENTITY);
            let d = (p - got[k(j)]).length();
            assert!(d < tolerance, "{}: {d:.4} m from the rig's joint", JOINT_NAMES[j]);
        }
    }

    #[test]
    fn a_turned_rig_faces_forward_and_holds_in_its_own_hand() {
        let sk = Skeleton::canonical();
        let rig = foreign_rig(true);
        let r = Retargeter::new(rig.clone(), &RigMap::mixamo()).unwrap();
        assert!(r.facing().angle_between(Quat::from_rotation_y(1.0)) < 1e-3, "{:?}", r.facing());
        let pose = bent_pose();
        let want = sk.forward_kinematics(&pose);
        let pairs = [(LEFT_ELBOW, LEFT_WRIST), (RIGHT_KNEE, RIGHT_ANKLE), (LEFT_HIP, RIGHT_HIP), (SPINE3, NECK)];
        for (r, frame) in [(r.clone(), r.facing()), (r.face_forward(), Quat::IDENTITY)] {
            assert!(r.driven_facing().angle_between(frame) < 1e-4);
            let out = r.retarget(&pose);
            let got = rig_world_positions(&rig, &out);
            let k = |j: JointId| r.rig_joint(j).unwrap();
            for (j, c) in pairs {
                let a = (got[k(c)] - got[k(j)]).normalize();
                let b = frame * (want.positions[c] - want.positions[j]).normalize();
                assert!(a.angle_between(b) < 0.01, "{} -> {}: {a} vs {b}", JOINT_NAMES[j], JOINT_NAMES[c]);
            }
            let root = frame * Vec3::new(0.6, 0.0, 1.2);
            assert!((got[k(PELVIS)] * Vec3::new(1.0, 0.0, 1.0) - root).length() < 1e-3, "{}", got[k(PELVIS)]);
            // The wrist's frame on the rig is the canonical wrist's, turned like the rig.
            for hand in Hand::BOTH {
                let f = r.joint_frame(&out, hand.wrist()).unwrap();
                assert!((f.scale - 1.2).abs() < 1e-3, "{}", f.scale);
                let rot = frame * want.rotations[hand.wrist()];
                assert!(f.rotation.angle_between(rot) < 1e-3, "{:?} vs {rot:?}", f.rotation);
                assert_hand_follows(&r, &rig, &out, hand, 0.005);
            }
        }
    }

    #[test]
    fn the_canonical_rig_holds_at_the_canonical_wrist() {
        let r = Retargeter::new(RigSkeleton::canonical(), &RigMap::humanoid()).unwrap().face_forward();
        let pose = bent_pose();
        let want = Skeleton::canonical().forward_kinematics(&pose);
        let out = r.retarget(&pose);
        for hand in Hand::BOTH {
            let f = r.joint_frame(&out, hand.wrist()).unwrap();
            assert!((f.position - want.positions[hand.wrist()]).length() < 1e-5);
            assert!(f.rotation.angle_between(want.rotations[hand.wrist()]) < 1e-4);
            assert!((f.scale - 1.0).abs() < 1e-5);
            assert_hand_follows(&r, &RigSkeleton::canonical(), &out, hand, 1e-4);
        }
    }

    #[test]
    fn missing_joints_are_errors() {
        let mut rig = RigSkeleton::canonical();
        rig.names[LEFT_KNEE] = "kneeee".into();
        assert!(
            matches!(Retargeter::new(rig, &RigMap::humanoid()), Err(RigError::MissingJoint(n)) if n == "left_knee")
        );
    }
}
