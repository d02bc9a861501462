//! The scene as a dense point cloud: area-weighted surface samples plus a volumetric interior sample.
//!
//! The paper counts "surface vertices and interior points"; raw mesh vertices would make a big flat
//! table top (four corners) all but invisible, so the surfaces are sampled by area instead
//! ([`PointCloudConfig::surface_density`] points per square metre, every triangle rounded randomly
//! so the expected count is exact), and the inside of every closed piece gets one point per cell of a
//! world-aligned voxel grid ([`PointCloudConfig::voxel`], 8 cm as in the paper's scene context).
//! Open meshes have no inside and are sampled as surfaces only.
//!
//! Sampling is deterministic: each object draws from its own ChaCha8 stream seeded from the cloud's
//! seed and the object's index, so one object's samples do not depend on the others (moving an
//! object moves its samples; [`ScenePoints::transform_object`]).

use std::collections::HashSet;

use bevy::math::{Affine3A, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::sdf::SceneSdf;
use super::{ObjectId, SceneError, TriangleScene};

/// How densely to sample a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloudConfig {
    /// Surface samples per square metre (400: one per 5 cm x 5 cm on average).
    pub surface_density: f32,
    /// Interior voxel size in metres (the paper's 8 cm); `None` for surfaces only.
    pub voxel: Option<f32>,
    /// Seed of the per-object ChaCha8 streams; the same seed gives the same samples.
    pub seed: u64,
}

impl Default for PointCloudConfig {
    fn default() -> Self {
        Self { surface_density: 400.0, voxel: Some(0.08), seed: 0 }
    }
}

/// Whether a point lies on a surface or fills an interior.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointKind {
    /// Sampled on a triangle, by area.
    Surface,
    /// A voxel centre strictly inside a closed piece.
    Interior,
}

/// A scene point cloud. Surface points carry their triangle's normal; interior points a zero normal.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScenePoints {
    /// World position of each point (metres).
    pub positions: Vec<Vec3>,
    /// Unit normal of each surface point's triangle, on the side its winding faces (counter-clockwise
    /// corners); zero for interior points.
    pub normals: Vec<Vec3>,
    /// Object index of each point ([`ObjectId::0`]).
    pub objects: Vec<u32>,
    /// Whether each point is a surface or an interior sample.
    pub kinds: Vec<PointKind>,
}

impl ScenePoints {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Appends one point.
    pub fn push(&mut self, p: Vec3, normal: Vec3, object: ObjectId, kind: PointKind) {
        self.positions.push(p);
        self.normals.push(normal);
        self.objects.push(object.0);
        self.kinds.push(kind);
    }

    /// Appends all of `other`'s points.
    pub fn extend(&mut self, other: &ScenePoints) {
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.objects.extend_from_slice(&other.objects);
        self.kinds.extend_from_slice(&other.kinds);
    }

    /// Number of [`PointKind::Surface`] points.
    pub fn surface_count(&self) -> usize {
        self.kinds.iter().filter(|k| **k == PointKind::Surface).count()
    }

    /// The positions belonging to one object.
    pub fn object_positions(&self, id: ObjectId) -> Vec<Vec3> {
        self.positions.iter().zip(&self.objects).filter(|(_, o)| **o == id.0).map(|(p, _)| *p).collect()
    }

    /// Moves one object's points by a world-space motion (see
    /// [`TriangleScene::relative_motion`]); returns (old, new) positions of the moved points.
    pub fn transform_object(&mut self, id: ObjectId, motion: Affine3A) -> (Vec<Vec3>, Vec<Vec3>) {
        let (mut old, mut new) = (Vec::new(), Vec::new());
        for i in 0..self.positions.len() {
            if self.objects[i] == id.0 {
                old.push(self.positions[i]);
                self.positions[i] = motion.transform_point3(self.positions[i]);
                self.normals[i] = motion.transform_vector3(self.normals[i]).normalize_or_zero();
                new.push(self.positions[i]);
            }
        }
        (old, new)
    }

    /// Removes one object's points; returns their positions.
    pub fn remove_object(&mut self, id: ObjectId) -> Vec<Vec3> {
        let mut removed = Vec::new();
        let mut keep = 0;
        for i in 0..self.positions.len() {
            if self.objects[i] == id.0 {
                removed.push(self.positions[i]);
            } else {
                self.positions[keep] = self.positions[i];
                self.normals[keep] = self.normals[i];
                self.objects[keep] = self.objects[i];
                self.kinds[keep] = self.kinds[i];
                keep += 1;
            }
        }
        self.positions.truncate(keep);
        self.normals.truncate(keep);
        self.objects.truncate(keep);
        self.kinds.truncate(keep);
        removed
    }
}

fn object_rng(seed: u64, object: ObjectId, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (object.0 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    rng.set_stream(stream);
    rng
}

fn check_config(config: &PointCloudConfig) -> Result<(), SceneError> {
    if !(config.surface_density >= 0.0 && config.surface_density.is_finite()) {
        return Err(SceneError::InvalidConfig(format!("surface density {} per m²", config.surface_density)));
    }
    if let Some(v) = config.voxel
        && !(v >= 0.005 && v.is_finite())
    {
        return Err(SceneError::InvalidConfig(format!("voxel size {v} m (at least 5 mm)")));
    }
    Ok(())
}

/// Samples the whole scene: surfaces of every object, plus the interiors of closed pieces.
pub fn sample_scene(scene: &TriangleScene, config: &PointCloudConfig) -> Result<ScenePoints, SceneError> {
    check_config(config)?;
    let sdf = if config.voxel.is_some() { Some(SceneSdf::new(scene)?) } else { None };
    let mut points = ScenePoints::default();
    for id in scene.object_ids().collect::<Vec<_>>() {
        sample_object_into(scene, sdf.as_ref(), id, config, &mut points)?;
    }
    Ok(points)
}

/// Samples one object (surfaces, and interiors when `config.voxel` is set), as [`sample_scene`]
/// would; `sdf` must be built from the same scene when interiors are wanted.
pub fn sample_object(
    scene: &TriangleScene,
    sdf: Option<&SceneSdf>,
    id: ObjectId,
    config: &PointCloudConfig,
) -> Result<ScenePoints, SceneError> {
    check_config(config)?;
    let mut points = ScenePoints::default();
    sample_object_into(scene, sdf, id, config, &mut points)?;
    Ok(points)
}

fn sample_object_into(
    scene: &TriangleScene,
    sdf: Option<&SceneSdf>,
    id: ObjectId,
    config: &PointCloudConfig,
    out: &mut ScenePoints,
) -> Result<(), SceneError> {
    let object = scene.object(id)?;
    let mut rng = object_rng(config.seed, id, 1);
    for t in object.triangle_range() {
        let [a, b, c] = scene.triangle(t);
        let cross = (b - a).cross(c - a);
        let area = 0.5 * cross.length();
        if !(area > 0.0) {
            continue;
        }
        let normal = cross / (2.0 * area);
        let expected = area * config.surface_density;
        let count = expected.floor() as usize + usize::from(rng.random::<f32>() < expected.fract());
        for _ in 0..count {
            let (mut u, mut v): (f32, f32) = (rng.random(), rng.random());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            out.push(a + (b - a) * u + (c - a) * v, normal, id, PointKind::Surface);
        }
    }
    if let (Some(voxel), Some(sdf)) = (config.voxel, sdf) {
        sample_interior_into(scene, sdf, id, voxel, out);
    }
    Ok(())
}

/// Exactly `count` surface samples over the whole scene, placed by area (for benchmarks and for
/// callers that want a fixed budget rather than a density).
pub fn sample_surface_count(scene: &TriangleScene, count: usize, seed: u64) -> ScenePoints {
    let mut cumulative = Vec::with_capacity(scene.triangle_count());
    let mut total = 0.0f64;
    for t in 0..scene.triangle_count() {
        let [a, b, c] = scene.triangle(t);
        total += 0.5 * (b - a).cross(c - a).length() as f64;
        cumulative.push(total);
    }
    let mut out = ScenePoints::default();
    if !(total > 0.0) {
        return out;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let objects = scene.triangle_objects();
    for _ in 0..count {
        let r = rng.random::<f64>() * total;
        let t = cumulative.partition_point(|c| *c < r).min(cumulative.len() - 1);
        let [a, b, c] = scene.triangle(t);
        let (mut u, mut v): (f32, f32) = (rng.random(), rng.random());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let normal = (b - a).cross(c - a).normalize_or_zero();
        out.push(a + (b - a) * u + (c - a) * v, normal, ObjectId(objects[t]), PointKind::Surface);
    }
    out
}

/// One point per voxel of a world-aligned grid (centres at `(i + 1/2) * voxel`) strictly inside the
/// object's closed pieces (centres on a face are left to the surface samples).
fn sample_interior_into(scene: &TriangleScene, sdf: &SceneSdf, id: ObjectId, voxel: f32, out: &mut ScenePoints) {
    let Ok(bounds) = scene.object_bounds(id) else { return };
    if bounds.is_empty() {
        return;
    }
    let lo = ((bounds.min / voxel) - Vec3::splat(0.5)).ceil();
    let hi = ((bounds.max / voxel) - Vec3::splat(0.5)).floor();
    let mut seen: HashSet<[i32; 3]> = HashSet::new();
    let (x0, y0, z0) = (lo.x as i32, lo.y as i32, lo.z as i32);
    let (x1, y1, z1) = (hi.x as i32, hi.y as i32, hi.z as i32);
    for k in z0..=z1 {
        for j in y0..=y1 {
            for i in x0..=x1 {
                let p = (Vec3::new(i as f32, j as f32, k as f32) + Vec3::splat(0.5)) * voxel;
                if sdf.object_depth(p, id) > 1e-4 && seen.insert([i, j, k]) {
                    out.push(p, Vec3::ZERO, id, PointKind::Interior);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::shapes::cuboid;

    #[test]
    fn a_table_top_is_dense_and_a_solid_box_is_filled() {
        let mut scene = TriangleScene::new();
        // A 1 x 1 m top, 4 cm thick, at 0.75 m: 12 triangles, 8 corners.
        let top = cuboid(Vec3::new(0.0, 0.71, 0.0), Vec3::new(1.0, 0.75, 1.0));
        scene.add_object("furniture:table:t", &top.positions, &top.triangles, Affine3A::IDENTITY).unwrap();
        let block = cuboid(Vec3::new(3.02, 0.01, 0.02), Vec3::new(3.82, 0.81, 0.82));
        scene.add_object("furniture:cabinet:c", &block.positions, &block.triangles, Affine3A::IDENTITY).unwrap();
        let points = sample_scene(&scene, &PointCloudConfig::default()).unwrap();
        let on_top = points.positions.iter().filter(|p| p.x < 1.5 && (p.y - 0.75).abs() < 1e-4).count();
        assert!((330..=470).contains(&on_top), "{on_top} samples on a 1 m² top at 400/m²");
        let interior =
            points.kinds.iter().zip(&points.positions).filter(|(k, p)| **k == PointKind::Interior && p.x > 2.0).count();
        assert_eq!(interior, 10 * 10 * 10, "an 80 cm cube holds 10^3 voxel centres");
        // Determinism.
        assert_eq!(points, sample_scene(&scene, &PointCloudConfig::default()).unwrap());
    }

    #[test]
    fn open_meshes_get_no_interior() {
        let mut scene = TriangleScene::new();
        let quad = [Vec3::ZERO, Vec3::X, Vec3::new(1.0, 0.0, 1.0), Vec3::Z];
        scene.add_object("floor", &quad, &[[0, 2, 1], [0, 3, 2]], Affine3A::IDENTITY).unwrap();
        let points = sample_scene(&scene, &PointCloudConfig::default()).unwrap();
        assert!(points.kinds.iter().all(|k| *k == PointKind::Surface));
        assert!(points.len() > 300);
    }

    #[test]
    fn exact_count_sampling_and_bad_configs() {
        let b = cuboid(Vec3::ZERO, Vec3::ONE);
        let scene = TriangleScene::from_triangles(b.positions, b.triangles).unwrap();
        assert_eq!(sample_surface_count(&scene, 1234, 7).len(), 1234);
        let bad = PointCloudConfig { surface_density: f32::NAN, ..Default::default() };
        assert!(sample_scene(&scene, &bad).is_err());
        let bad = PointCloudConfig { voxel: Some(0.0), ..Default::default() };
        assert!(sample_scene(&scene, &bad).is_err());
    }
}
