//! Graspable objects: the apartment generator's small objects, with exact signed distance in their
//! own frame and a dense surface sample.

use bevy::math::{Affine3A, Quat, Vec3};

use super::GraspError;
use super::bps::{BpsBasis, PointTree};
use crate::scene::TriangleScene;
use crate::scene::objects::object_mesh;
use crate::scene::points::{PointCloudConfig, sample_object};
use crate::scene::sdf::SceneSdf;

/// How the hand takes an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspStyle {
    /// Palm against the side of an upright body, fingers wrapping around it (bottle, can, cup, bowl).
    SideWrap,
    /// Palm on top, fingers down the sides (mouse, book).
    Top,
}

/// Where an object stands: its base centre (world) and its rotation about +Y.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectPose {
    /// The object's base centre (world, metres).
    pub position: Vec3,
    /// Rotation about +Y (radians).
    pub yaw: f32,
}

impl ObjectPose {
    /// The pose with base centre `position` (world, metres) and `yaw` (radians) about +Y.
    pub fn new(position: Vec3, yaw: f32) -> Self {
        Self { position, yaw }
    }

    /// The object-to-world transform (rotation about +Y, then translation to `position`).
    pub fn transform(&self) -> Affine3A {
        Affine3A::from_rotation_translation(Quat::from_rotation_y(self.yaw), self.position)
    }

    /// A world point in the object's frame.
    pub fn to_local(&self, p: Vec3) -> Vec3 {
        Quat::from_rotation_y(-self.yaw) * (p - self.position)
    }

    /// A point of the object's frame in the world.
    pub fn to_world(&self, p: Vec3) -> Vec3 {
        self.position + Quat::from_rotation_y(self.yaw) * p
    }
}

/// An object the hand can take. Built once per kind; queries take the object's pose.
pub struct GraspObject {
    /// The object kind (bottle, cup, mouse, book, bowl, can).
    pub kind: String,
    /// How the hand takes this kind.
    pub style: GraspStyle,
    /// Bounding size in the object's frame.
    pub size: Vec3,
    /// Height (in the object's frame) at which a side grasp holds it.
    pub grasp_height: f32,
    /// Surface samples in the object's frame (about 1 per 4 mm²).
    pub surface_points: Vec<Vec3>,
    /// Local mesh (positions, triangles), for drawing it.
    pub mesh: (Vec<Vec3>, Vec<[u32; 3]>),
    sdf: SceneSdf,
}

impl std::fmt::Debug for GraspObject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspObject").field("kind", &self.kind).field("size", &self.size).finish()
    }
}

impl GraspObject {
    /// The object of the apartment generator's `kind` (bottle, cup, mouse, book, bowl, can).
    pub fn new(kind: &str) -> Result<Self, GraspError> {
        let (meshes, size) = object_mesh(kind).ok_or_else(|| GraspError::UnknownObject(kind.to_string()))?;
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for (_, m) in &meshes {
            let base = positions.len() as u32;
            positions.extend_from_slice(&m.positions);
            triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
        }
        let mut scene = TriangleScene::new();
        let id = scene.add_object(&format!("object:{kind}:grasp"), &positions, &triangles, Affine3A::IDENTITY)?;
        let sdf = SceneSdf::new(&scene)?;
        let config = PointCloudConfig { surface_density: 250_000.0, voxel: None, seed: 17 };
        let surface_points = sample_object(&scene, None, id, &config)?.positions;
        // Tall, narrow bodies are wrapped; flat or wide ones (a bowl wider than a hand) are taken from above.
        let style = if size.y >= 0.055 && size.x.max(size.z) <= 0.15 { GraspStyle::SideWrap } else { GraspStyle::Top };
        let grasp_height = match kind {
            "bottle" => 0.10,
            "cup" => 0.05,
            "can" => 0.065,
            _ => size.y * 0.6,
        };
        Ok(Self {
            kind: kind.to_string(),
            style,
            size,
            grasp_height,
            surface_points,
            mesh: (positions, triangles),
            sdf,
        })
    }

    /// Signed distance (negative inside) of a point in the object's own frame.
    pub fn local_signed_distance(&self, p: Vec3) -> f32 {
        self.sdf.signed_distance_clamped(p, 0.25)
    }

    /// Signed distance of a world point for the object at `pose`.
    pub fn signed_distance(&self, pose: &ObjectPose, p: Vec3) -> f32 {
        self.local_signed_distance(pose.to_local(p))
    }

    /// Centre of the bounding box in the object's frame.
    pub fn local_center(&self) -> Vec3 {
        Vec3::new(0.0, self.size.y * 0.5, 0.0)
    }

    /// Distance from the vertical axis to the surface along the horizontal local direction `dir`
    /// at local height `h` (bisection on the signed distance; 0 when the axis is outside).
    pub fn radius_towards(&self, dir: Vec3, h: f32) -> f32 {
        let dir = Vec3::new(dir.x, 0.0, dir.z).normalize_or(Vec3::X);
        let at = |r: f32| self.local_signed_distance(Vec3::new(0.0, h, 0.0) + dir * r);
        if at(0.0) > 0.0 {
            return 0.0;
        }
        let (mut lo, mut hi) = (0.0f32, 0.25f32);
        for _ in 0..24 {
            let mid = 0.5 * (lo + hi);
            if at(mid) > 0.0 { hi = mid } else { lo = mid }
        }
        0.5 * (lo + hi)
    }

    /// World surface samples for the object at `pose`.
    pub fn world_points(&self, pose: &ObjectPose) -> Vec<Vec3> {
        self.surface_points.iter().map(|p| pose.to_world(*p)).collect()
    }

    /// The object BPS for the object at `pose`, world-aligned around its bounding-box centre;
    /// `mirrored` encodes the mirror image (x -> -x) for the right-hand canonical frame.
    pub fn bps(&self, pose: &ObjectPose, mirrored: bool) -> Vec<f32> {
        let points = self.world_points(pose);
        let center = pose.to_world(self.local_center());
        let tree = PointTree::new(points);
        if mirrored {
            BpsBasis::object().encode_mirrored(center, tree.as_ref())
        } else {
            BpsBasis::object().encode(center, tree.as_ref())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_have_insides_and_sensible_radii() {
        let bottle = GraspObject::new("bottle").unwrap();
        assert_eq!(bottle.style, GraspStyle::SideWrap);
        assert!(bottle.local_signed_distance(Vec3::new(0.0, 0.1, 0.0)) < -0.02);
        assert!(bottle.local_signed_distance(Vec3::new(0.1, 0.1, 0.0)) > 0.05);
        let r = bottle.radius_towards(Vec3::Z, 0.1);
        assert!((r - 0.034).abs() < 0.003, "{r}");
        assert!(bottle.surface_points.len() > 2000);
        let mouse = GraspObject::new("mouse").unwrap();
        assert_eq!(mouse.style, GraspStyle::Top);
        assert!(matches!(GraspObject::new("piano"), Err(GraspError::UnknownObject(_))));

        let pose = ObjectPose::new(Vec3::new(1.0, 0.8, -2.0), 0.7);
        let p = Vec3::new(0.03, 0.05, 0.01);
        assert!(pose.to_local(pose.to_world(p)).distance(p) < 1e-6);
        let code = bottle.bps(&pose, false);
        assert_eq!(code.len(), crate::grasp::BPS_SIZE);
        assert!(code.iter().all(|d| (0.0..=0.3).contains(d)));
        // A rotated bottle (symmetric) encodes almost the same; a cup's handle does not.
        let turned = bottle.bps(&ObjectPose::new(pose.position, 2.0), false);
        let diff: f32 = code.iter().zip(&turned).map(|(a, b)| (a - b).abs()).sum::<f32>() / code.len() as f32;
        assert!(diff < 0.004, "{diff}");
        let cup = GraspObject::new("cup").unwrap();
        let a = cup.bps(&pose, false);
        let b = cup.bps(&ObjectPose::new(pose.position, pose.yaw + 2.0), false);
        let diff: f32 = a.iter().zip(&b).map(|(a, b)| (a - b).abs()).sum::<f32>() / a.len() as f32;
        assert!(diff > 0.002, "{diff}");
    }
}
