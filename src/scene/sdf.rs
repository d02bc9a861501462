//! Signed distance and inside queries against a scene's triangles.
//!
//! [`SceneSdf`] answers exactly, with parry3d's BVH-accelerated triangle meshes:
//!
//! - the unsigned distance to the nearest triangle comes from one `TriMesh` of the whole soup;
//! - *inside* means inside some closed piece of the scene ([`super::MeshComponent`]); each closed
//!   piece is its own oriented `TriMesh` (pseudo-normals give a robust inside test), found through a
//!   coarse bucket grid on the floor plane. Open pieces (a lone quad, a mesh with holes) have no inside.
//! - the signed distance is negative inside: minus the largest depth below the surface of a closed
//!   piece that holds the point (the union of solids), else the distance to the nearest triangle.
//!
//! [`SdfGrid`] samples that function on a regular grid, brick by brick on first use, and
//! interpolates trilinearly: the per-frame path for body-vertex checks (see `docs/NAVIGATION.md`
//! for the measured numbers and why both exist).

use std::sync::OnceLock;

use bevy::math::Vec3;
use parry3d::query::PointQuery;
use parry3d::shape::{TriMesh, TriMeshFlags};

use super::{Aabb, ObjectId, SceneError, TriangleScene};

fn pv(p: Vec3) -> parry3d::math::Vector {
    parry3d::math::Vector::new(p.x, p.y, p.z)
}

fn bv(p: parry3d::math::Vector) -> Vec3 {
    Vec3::new(p.x, p.y, p.z)
}

/// One closed piece of the scene, with an inside.
struct ClosedPart {
    mesh: TriMesh,
    bounds: Aabb,
    object: ObjectId,
}

/// Side of the floor-plane buckets that index closed pieces.
const BUCKET: f32 = 0.5;

/// Exact signed distance and inside queries. See the [module docs](self).
pub struct SceneSdf {
    soup: TriMesh,
    parts: Vec<ClosedPart>,
    /// Floor-plane buckets of part indices: `(bx, bz)` at `bx + bz * buckets_x`.
    buckets: Vec<Vec<u32>>,
    buckets_x: usize,
    buckets_z: usize,
    origin: [f32; 2],
    bounds: Aabb,
    open_pieces: usize,
}

impl std::fmt::Debug for SceneSdf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneSdf")
            .field("triangles", &self.soup.num_triangles())
            .field("closed_pieces", &self.parts.len())
            .field("open_pieces", &self.open_pieces)
            .field("bounds", &self.bounds)
            .finish()
    }
}

impl SceneSdf {
    /// Builds the query structures for the scene as it is now (rebuild after moving objects; it
    /// takes milliseconds).
    pub fn new(scene: &TriangleScene) -> Result<Self, SceneError> {
        Self::build(scene, None)
    }

    /// The same queries against some objects only (for example one just added, to sample its
    /// interior without rebuilding the whole scene's structures).
    pub fn for_objects(scene: &TriangleScene, objects: &[ObjectId]) -> Result<Self, SceneError> {
        for &id in objects {
            scene.object(id)?;
        }
        Self::build(scene, Some(objects))
    }

    fn build(scene: &TriangleScene, only: Option<&[ObjectId]>) -> Result<Self, SceneError> {
        let positions: Vec<parry3d::math::Vector> = scene.positions().iter().map(|p| pv(*p)).collect();
        let area2 = |t: &[u32; 3]| {
            let [a, b, c] = t.map(|i| scene.positions()[i as usize]);
            (b - a).cross(c - a).length_squared()
        };
        let wanted = |t: usize| only.is_none_or(|ids| ids.contains(&ObjectId(scene.triangle_objects()[t])));
        let triangles: Vec<[u32; 3]> = scene
            .triangles()
            .iter()
            .enumerate()
            .filter(|(i, t)| wanted(*i) && area2(t) > 1e-20)
            .map(|(_, t)| *t)
            .collect();
        if triangles.is_empty() {
            return Err(SceneError::Empty);
        }
        let mut bounds = Aabb::EMPTY;
        for t in &triangles {
            for &v in t {
                bounds.extend(scene.positions()[v as usize]);
            }
        }
        let soup = TriMesh::new(positions, triangles)
            .map_err(|e| SceneError::InvalidMesh { object: "scene".into(), message: format!("{e:?}") })?;
        let mut parts = Vec::new();
        let mut open_pieces = 0;
        let components = match only {
            None => scene.components(),
            Some(ids) => ids.iter().flat_map(|id| scene.components_of(*id)).collect(),
        };
        for c in components {
            if !c.closed {
                open_pieces += 1;
                continue;
            }
            // A compact vertex buffer for the piece, wound outwards.
            let mut map = std::collections::HashMap::new();
            let mut verts = Vec::new();
            let mut tris = Vec::with_capacity(c.triangles.len());
            for &t in &c.triangles {
                let mut tri = scene.triangles()[t as usize].map(|v| {
                    *map.entry(v).or_insert_with(|| {
                        verts.push(pv(scene.positions()[v as usize]));
                        (verts.len() - 1) as u32
                    })
                });
                if tri[0] == tri[1]
                    || tri[1] == tri[2]
                    || tri[0] == tri[2]
                    || area2(&scene.triangles()[t as usize]) <= 1e-20
                {
                    continue;
                }
                if c.inverted {
                    tri.swap(1, 2);
                }
                tris.push(tri);
            }
            if tris.is_empty() {
                continue;
            }
            let flags = TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES;
            match TriMesh::with_flags(verts, tris, flags) {
                Ok(mesh) if mesh.pseudo_normals().is_some() => {
                    parts.push(ClosedPart { mesh, bounds: c.bounds, object: c.object })
                }
                _ => open_pieces += 1,
            }
        }
        let origin = [bounds.min.x, bounds.min.z];
        let buckets_x = ((bounds.size().x / BUCKET).ceil() as usize).max(1);
        let buckets_z = ((bounds.size().z / BUCKET).ceil() as usize).max(1);
        let mut buckets = vec![Vec::new(); buckets_x * buckets_z];
        let bucket_of = |x: f32, z: f32| {
            let bx = (((x - origin[0]) / BUCKET).floor().max(0.0) as usize).min(buckets_x - 1);
            let bz = (((z - origin[1]) / BUCKET).floor().max(0.0) as usize).min(buckets_z - 1);
            (bx, bz)
        };
        for (i, part) in parts.iter().enumerate() {
            let (x0, z0) = bucket_of(part.bounds.min.x, part.bounds.min.z);
            let (x1, z1) = bucket_of(part.bounds.max.x, part.bounds.max.z);
            for bz in z0..=z1 {
                for bx in x0..=x1 {
                    buckets[bx + bz * buckets_x].push(i as u32);
                }
            }
        }
        Ok(Self { soup, parts, buckets, buckets_x, buckets_z, origin, bounds, open_pieces })
    }

    /// Number of closed pieces (with an inside) and of open pieces (surfaces only).
    pub fn piece_counts(&self) -> (usize, usize) {
        (self.parts.len(), self.open_pieces)
    }

    /// Bounds of the scene's vertices.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }

    fn candidate_parts(&self, p: Vec3) -> &[u32] {
        if !self.bounds.contains(p) {
            return &[];
        }
        let bx = (((p.x - self.origin[0]) / BUCKET).floor().max(0.0) as usize).min(self.buckets_x - 1);
        let bz = (((p.z - self.origin[1]) / BUCKET).floor().max(0.0) as usize).min(self.buckets_z - 1);
        &self.buckets[bx + bz * self.buckets_x]
    }

    /// Distance from `p` to the nearest triangle.
    pub fn distance(&self, p: Vec3) -> f32 {
        self.soup.distance_to_local_point(pv(p), false).abs()
    }

    /// The nearest point on any triangle.
    pub fn closest_point(&self, p: Vec3) -> Vec3 {
        bv(self.soup.project_local_point(pv(p), false).point)
    }

    /// Whether `p` is inside a closed piece of the scene.
    pub fn is_inside(&self, p: Vec3) -> bool {
        self.containing_part(p).is_some()
    }

    /// The object whose closed piece holds `p`, if any.
    pub fn inside_object(&self, p: Vec3) -> Option<ObjectId> {
        self.containing_part(p).map(|i| self.parts[i].object)
    }

    /// Whether `p` is inside a closed piece of object `id`.
    pub fn is_inside_object(&self, p: Vec3, id: ObjectId) -> bool {
        let q = pv(p);
        self.candidate_parts(p)
            .iter()
            .map(|&i| &self.parts[i as usize])
            .any(|part| part.object == id && part.bounds.contains(p) && part.mesh.contains_local_point(q))
    }

    /// Depth of `p` below the surface of object `id`'s closed pieces (0 outside them).
    pub fn object_depth(&self, p: Vec3, id: ObjectId) -> f32 {
        let q = pv(p);
        let mut depth = 0.0f32;
        for &i in self.candidate_parts(p) {
            let part = &self.parts[i as usize];
            if part.object != id || !part.bounds.contains(p) {
                continue;
            }
            let proj = part.mesh.project_local_point(q, false);
            if proj.is_inside {
                depth = depth.max((bv(proj.point) - p).length());
            }
        }
        depth
    }

    fn containing_part(&self, p: Vec3) -> Option<usize> {
        let q = pv(p);
        self.candidate_parts(p)
            .iter()
            .map(|&i| i as usize)
            .find(|&i| self.parts[i].bounds.contains(p) && self.parts[i].mesh.contains_local_point(q))
    }

    /// Largest depth of `p` below the surface of a closed piece holding it (0 when outside all).
    pub fn penetration_depth(&self, p: Vec3) -> f32 {
        let q = pv(p);
        let mut depth = 0.0f32;
        for &i in self.candidate_parts(p) {
            let part = &self.parts[i as usize];
            if !part.bounds.contains(p) {
                continue;
            }
            let proj = part.mesh.project_local_point(q, false);
            if proj.is_inside {
                depth = depth.max((bv(proj.point) - p).length());
            }
        }
        depth
    }

    /// Signed distance: negative inside closed pieces (minus [`SceneSdf::penetration_depth`]),
    /// otherwise the distance to the nearest triangle.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let depth = self.penetration_depth(p);
        if depth > 0.0 { -depth } else { self.distance(p) }
    }

    /// Like [`SceneSdf::signed_distance`] but any distance beyond `max` comes back as `max`, which
    /// lets the BVH stop early (penetration and contact checks only care about the near field).
    pub fn signed_distance_clamped(&self, p: Vec3, max: f32) -> f32 {
        let depth = self.penetration_depth(p);
        if depth > 0.0 {
            return -depth.min(max);
        }
        match self.soup.project_local_point_with_max_dist(pv(p), false, max) {
            Some(proj) => (bv(proj.point) - p).length().min(max),
            None => max,
        }
    }

    /// Signed distances of many points (clamped to `max`), written into `out`.
    pub fn signed_distances_clamped(&self, points: &[Vec3], max: f32, out: &mut Vec<f32>) {
        out.clear();
        out.extend(points.iter().map(|p| self.signed_distance_clamped(*p, max)));
    }
}

/// Samples per brick edge (bricks hold `(BRICK + 1)^3` corner samples, shared faces repeated).
const BRICK: usize = 8;

/// A signed distance sampled on a regular grid of corner points, filled brick by brick on first
/// use (thread-safe), interpolated trilinearly. Distances are clamped to `band` (the near field
/// that contact and penetration checks need); points outside the grid ask the exact [`SceneSdf`].
pub struct SdfGrid<'a> {
    exact: &'a SceneSdf,
    origin: Vec3,
    spacing: f32,
    band: f32,
    /// Cells per axis (corner samples per axis = cells + 1).
    cells: [usize; 3],
    bricks_per_axis: [usize; 3],
    bricks: Vec<OnceLock<Box<[f32]>>>,
}

impl<'a> SdfGrid<'a> {
    /// A grid over `bounds` with `spacing` between samples (2 cm is a good default for body-vertex
    /// checks), clamping distances to `band`.
    pub fn new(exact: &'a SceneSdf, bounds: Aabb, spacing: f32, band: f32) -> Result<Self, SceneError> {
        if !(spacing > 0.0 && spacing.is_finite() && band > 0.0 && band.is_finite()) || bounds.is_empty() {
            return Err(SceneError::InvalidConfig("the SDF grid needs a positive spacing and band, and bounds".into()));
        }
        let size = bounds.size();
        let cells = [size.x, size.y, size.z].map(|s| ((s / spacing).ceil() as usize).max(1));
        let samples = cells.iter().map(|c| (c + 1) as f64).product::<f64>();
        if samples > 2.0e9 {
            return Err(SceneError::InvalidConfig(format!("an SDF grid of {samples} samples is too large")));
        }
        let bricks_per_axis = cells.map(|c| c.div_ceil(BRICK));
        let count = bricks_per_axis.iter().product();
        Ok(Self {
            exact,
            origin: bounds.min,
            spacing,
            band,
            cells,
            bricks_per_axis,
            bricks: (0..count).map(|_| OnceLock::new()).collect(),
        })
    }

    /// Number of bricks filled so far and in all.
    pub fn filled_bricks(&self) -> (usize, usize) {
        (self.bricks.iter().filter(|b| b.get().is_some()).count(), self.bricks.len())
    }

    fn brick(&self, b: [usize; 3]) -> &[f32] {
        let index = b[0] + self.bricks_per_axis[0] * (b[1] + self.bricks_per_axis[1] * b[2]);
        self.bricks[index].get_or_init(|| {
            let n = BRICK + 1;
            let mut values = vec![0.0f32; n * n * n];
            for k in 0..n {
                for j in 0..n {
                    for i in 0..n {
                        let g = [b[0] * BRICK + i, b[1] * BRICK + j, b[2] * BRICK + k];
                        let p = self.origin + Vec3::new(g[0] as f32, g[1] as f32, g[2] as f32) * self.spacing;
                        values[i + n * (j + n * k)] = self.exact.signed_distance_clamped(p, self.band);
                    }
                }
            }
            values.into_boxed_slice()
        })
    }

    /// Interpolated signed distance (clamped to the band).
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let g = (p - self.origin) / self.spacing;
        let inside = g.x >= 0.0
            && g.y >= 0.0
            && g.z >= 0.0
            && g.x < self.cells[0] as f32
            && g.y < self.cells[1] as f32
            && g.z < self.cells[2] as f32;
        if !inside {
            return self.exact.signed_distance_clamped(p, self.band);
        }
        let cell = [g.x as usize, g.y as usize, g.z as usize];
        let t = g - Vec3::new(cell[0] as f32, cell[1] as f32, cell[2] as f32);
        let b = cell.map(|c| c / BRICK);
        let l = [cell[0] - b[0] * BRICK, cell[1] - b[1] * BRICK, cell[2] - b[2] * BRICK];
        let v = self.brick(b);
        let n = BRICK + 1;
        let at = |i: usize, j: usize, k: usize| v[(l[0] + i) + n * ((l[1] + j) + n * (l[2] + k))];
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let x00 = lerp(at(0, 0, 0), at(1, 0, 0), t.x);
        let x10 = lerp(at(0, 1, 0), at(1, 1, 0), t.x);
        let x01 = lerp(at(0, 0, 1), at(1, 0, 1), t.x);
        let x11 = lerp(at(0, 1, 1), at(1, 1, 1), t.x);
        lerp(lerp(x00, x10, t.y), lerp(x01, x11, t.y), t.z)
    }
}

#[cfg(test)]
mod tests {
    use bevy::math::Affine3A;

    use super::*;
    use crate::scene::shapes::{cuboid, cylinder};

    fn two_boxes_and_a_quad() -> TriangleScene {
        let mut scene = TriangleScene::new();
        let b = cuboid(Vec3::ZERO, Vec3::ONE);
        scene.add_object("a", &b.positions, &b.triangles, Affine3A::IDENTITY).unwrap();
        // Overlapping the first: the union must still read as one solid.
        scene
            .add_object("b", &b.positions, &b.triangles, Affine3A::from_translation(Vec3::new(0.5, 0.0, 0.0)))
            .unwrap();
        let quad = [Vec3::new(-3.0, 0.0, -3.0), Vec3::new(-3.0, 0.0, -1.0), Vec3::new(-1.0, 0.0, -1.0)];
        scene.add_object("quad", &quad, &[[0, 1, 2]], Affine3A::IDENTITY).unwrap();
        scene
    }

    #[test]
    fn signs_and_distances_of_a_union_of_boxes() {
        let sdf = SceneSdf::new(&two_boxes_and_a_quad()).unwrap();
        assert_eq!(sdf.piece_counts(), (2, 1));
        assert!((sdf.signed_distance(Vec3::new(0.5, 0.5, 0.5)) + 0.5).abs() < 1e-5);
        assert!((sdf.signed_distance(Vec3::new(0.5, 0.9, 0.5)) + 0.1).abs() < 1e-5);
        assert!((sdf.signed_distance(Vec3::new(0.5, 2.0, 0.5)) - 1.0).abs() < 1e-5);
        assert!((sdf.signed_distance(Vec3::new(2.0, 0.5, 0.5)) - 0.5).abs() < 1e-5);
        // Inside the overlap, and at a point of box a covered by box b's wall.
        assert!(sdf.is_inside(Vec3::new(0.75, 0.5, 0.5)));
        assert!(sdf.signed_distance(Vec3::new(1.01, 0.5, 0.5)) < 0.0);
        // An open triangle has a surface but no inside.
        let below = Vec3::new(-2.5, -0.2, -1.5);
        assert!(!sdf.is_inside(below));
        assert!((sdf.signed_distance(below) - 0.2).abs() < 1e-5);
    }

    #[test]
    fn a_cylinder_is_solid() {
        let mut scene = TriangleScene::new();
        let c = cylinder(0.05, 0.0, 0.2, 24);
        scene.add_object("object:can:1", &c.positions, &c.triangles, Affine3A::IDENTITY).unwrap();
        let sdf = SceneSdf::new(&scene).unwrap();
        assert!(sdf.is_inside(Vec3::new(0.0, 0.1, 0.0)));
        assert!(sdf.is_inside(Vec3::new(0.04, 0.19, 0.0)));
        assert!(!sdf.is_inside(Vec3::new(0.06, 0.1, 0.0)));
        assert!(!sdf.is_inside(Vec3::new(0.0, 0.21, 0.0)));
    }

    #[test]
    fn the_grid_agrees_with_the_exact_function() {
        let sdf = SceneSdf::new(&two_boxes_and_a_quad()).unwrap();
        let bounds = Aabb::new(Vec3::splat(-0.5), Vec3::new(2.0, 1.5, 1.5));
        let grid = SdfGrid::new(&sdf, bounds, 0.02, 0.3).unwrap();
        let mut worst = 0.0f32;
        for i in 0..400 {
            let f = i as f32;
            let p = Vec3::new(
                -0.4 + (f * 0.6180339).fract() * 2.3,
                -0.4 + (f * 0.4142135).fract() * 1.8,
                -0.4 + (f * 0.7320508).fract() * 1.8,
            );
            let exact = sdf.signed_distance_clamped(p, 0.3);
            worst = worst.max((grid.signed_distance(p) - exact).abs());
            if exact.abs() > 0.03 {
                assert_eq!(grid.signed_distance(p) < 0.0, exact < 0.0, "{p}");
            }
        }
        assert!(worst < 0.015, "worst error {worst}");
        let (filled, total) = grid.filled_bricks();
        assert!(filled > 0 && filled <= total);
        assert!(SdfGrid::new(&sdf, bounds, 0.0, 0.3).is_err());
    }
}
