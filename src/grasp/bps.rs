//! Basis point sets (Prokudin et al. 2019): a cloud is encoded as the distance from each of 1024
//! fixed basis points to its nearest cloud point.
//!
//! The basis is deterministic without a random generator: a Halton sequence (bases 2, 3, 5), kept
//! inside a ball for the object and filling the scene box for the scene context. Nearest points
//! come from a kiddo k-d tree.

use std::sync::OnceLock;

use bevy::math::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// Basis points per encoding (object and scene each).
pub const BPS_SIZE: usize = 1024;
/// Radius of the object basis ball around the object's bounding-box centre.
pub const OBJECT_BPS_RADIUS: f32 = 0.15;
/// The scene box around the object: `[x - 0.8, x + 0.8] x [0.2, 1.8] (above the floor) x [z - 0.8, z + 0.8]`.
pub const SCENE_HALF_WIDTH: f32 = 0.8;
/// Bottom of the scene box, in metres above the floor.
pub const SCENE_MIN_HEIGHT: f32 = 0.2;
/// Top of the scene box, in metres above the floor.
pub const SCENE_MAX_HEIGHT: f32 = 1.8;
/// Encoded distances are capped here (an empty box encodes as all-cap).
pub const OBJECT_BPS_CAP: f32 = 0.3;
/// Cap on scene encoding distances, in metres ([`OBJECT_BPS_CAP`] is the object's).
pub const SCENE_BPS_CAP: f32 = 1.0;

fn halton(mut i: u32, base: u32) -> f32 {
    let (mut f, mut r) = (1.0f64, 0.0f64);
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r as f32
}

/// A fixed set of basis points, relative to the encoding's origin.
#[derive(Clone, Debug, PartialEq)]
pub struct BpsBasis {
    /// The [`BPS_SIZE`] basis points, as offsets (metres) from the encoding's origin.
    pub points: Vec<Vec3>,
    /// Encoded distances are clamped to this (metres); an empty cloud encodes as all `cap`.
    pub cap: f32,
}

impl BpsBasis {
    /// The object basis: 1024 points inside a ball of [`OBJECT_BPS_RADIUS`].
    pub fn object() -> &'static BpsBasis {
        static BASIS: OnceLock<BpsBasis> = OnceLock::new();
        BASIS.get_or_init(|| {
            let mut points = Vec::with_capacity(BPS_SIZE);
            let mut i = 1u32;
            while points.len() < BPS_SIZE {
                let p = Vec3::new(halton(i, 2), halton(i, 3), halton(i, 5)) * 2.0 - Vec3::ONE;
                i += 1;
                if p.length_squared() <= 1.0 {
                    points.push(p * OBJECT_BPS_RADIUS);
                }
            }
            BpsBasis { points, cap: OBJECT_BPS_CAP }
        })
    }

    /// The scene basis: 1024 points filling the scene box (origin: the object's base centre on the
    /// floor, so heights are above the floor).
    pub fn scene() -> &'static BpsBasis {
        static BASIS: OnceLock<BpsBasis> = OnceLock::new();
        BASIS.get_or_init(|| {
            let points = (1..=BPS_SIZE as u32)
                .map(|i| {
                    Vec3::new(
                        (halton(i, 2) * 2.0 - 1.0) * SCENE_HALF_WIDTH,
                        SCENE_MIN_HEIGHT + halton(i, 3) * (SCENE_MAX_HEIGHT - SCENE_MIN_HEIGHT),
                        (halton(i, 5) * 2.0 - 1.0) * SCENE_HALF_WIDTH,
                    )
                })
                .collect();
            BpsBasis { points, cap: SCENE_BPS_CAP }
        })
    }

    /// Distances (capped) from each basis point, placed at `origin`, to the nearest point of `cloud`
    /// (`None`: an empty cloud, every distance at the cap).
    pub fn encode(&self, origin: Vec3, cloud: Option<&PointTree>) -> Vec<f32> {
        match cloud {
            None => vec![self.cap; self.points.len()],
            Some(tree) => self.points.iter().map(|b| tree.nearest(origin + *b).1.min(self.cap)).collect(),
        }
    }

    /// [`encode`](Self::encode) of the cloud mirrored across `x = origin.x` (for left-hand grasps in
    /// the right-hand model), without building another tree.
    pub fn encode_mirrored(&self, origin: Vec3, cloud: Option<&PointTree>) -> Vec<f32> {
        match cloud {
            None => vec![self.cap; self.points.len()],
            Some(tree) => {
                self.points.iter().map(|b| tree.nearest(origin + Vec3::new(-b.x, b.y, b.z)).1.min(self.cap)).collect()
            }
        }
    }
}

/// A k-d tree over 3D points.
pub struct PointTree {
    tree: ImmutableKdTree<f32, 3>,
    points: Vec<Vec3>,
}

impl std::fmt::Debug for PointTree {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointTree").field("points", &self.points.len()).finish()
    }
}

impl PointTree {
    /// `None` for an empty cloud (nothing to be nearest to).
    pub fn new(points: Vec<Vec3>) -> Option<Self> {
        let points: Vec<Vec3> = points.into_iter().filter(|p| p.is_finite()).collect();
        if points.is_empty() {
            return None;
        }
        let entries: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        let tree = ImmutableKdTree::new_from_slice(&entries).ok()?;
        Some(Self { tree, points })
    }

    /// The tree's points (the finite ones passed to [`Self::new`]), indexed as [`Self::nearest`] reports them.
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }

    /// Index and distance of the nearest point.
    pub fn nearest(&self, p: Vec3) -> (usize, f32) {
        let hit = self.tree.query(&p.to_array()).nearest_one::<SquaredEuclidean<f32>>().execute();
        (hit.item as usize, hit.distance.max(0.0).sqrt())
    }
}

/// The scene points in the SGAP context box around `object_base` (world), for the scene BPS.
pub fn scene_box_points(points: &[Vec3], object_base: Vec3, floor: f32) -> Vec<Vec3> {
    let lo = Vec3::new(object_base.x - SCENE_HALF_WIDTH, floor + SCENE_MIN_HEIGHT, object_base.z - SCENE_HALF_WIDTH);
    let hi = Vec3::new(object_base.x + SCENE_HALF_WIDTH, floor + SCENE_MAX_HEIGHT, object_base.z + SCENE_HALF_WIDTH);
    points.iter().copied().filter(|p| p.cmpge(lo).all() && p.cmple(hi).all()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bases_are_fixed_distinct_and_inside_their_regions() {
        let object = BpsBasis::object();
        assert_eq!(object.points.len(), BPS_SIZE);
        assert!(object.points.iter().all(|p| p.length() <= OBJECT_BPS_RADIUS + 1e-6));
        let scene = BpsBasis::scene();
        assert_eq!(scene.points.len(), BPS_SIZE);
        for p in &scene.points {
            assert!(p.x.abs() <= SCENE_HALF_WIDTH && p.z.abs() <= SCENE_HALF_WIDTH);
            assert!(p.y >= SCENE_MIN_HEIGHT && p.y <= SCENE_MAX_HEIGHT);
        }
        let mut keys: Vec<[i32; 3]> = scene.points.iter().map(|p| (*p * 1e4).as_ivec3().to_array()).collect();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), BPS_SIZE);
        // The low-discrepancy basis covers the box: every octant holds about an eighth.
        let octant = scene.points.iter().filter(|p| p.x > 0.0 && p.z > 0.0 && p.y > 1.0).count();
        assert!((100..160).contains(&octant), "{octant}");
    }

    #[test]
    fn encoding_matches_brute_force_and_mirrors() {
        let cloud: Vec<Vec3> =
            (0..500).map(|i| Vec3::new(halton(i, 7) - 0.5, halton(i, 11) * 2.0, halton(i, 13) - 0.5)).collect();
        let tree = PointTree::new(cloud.clone()).unwrap();
        let basis = BpsBasis::scene();
        let origin = Vec3::new(0.1, 0.0, -0.2);
        let code = basis.encode(origin, Some(&tree));
        for (b, d) in basis.points.iter().zip(&code) {
            let q = origin + *b;
            let brute = cloud.iter().map(|c| c.distance(q)).fold(f32::INFINITY, f32::min).min(basis.cap);
            assert!((brute - d).abs() < 1e-5, "{brute} vs {d}");
        }
        let mirrored_cloud: Vec<Vec3> = cloud.iter().map(|p| crate::grasp::mirror_point(*p, origin)).collect();
        let mirrored_tree = PointTree::new(mirrored_cloud).unwrap();
        let direct = basis.encode_mirrored(origin, Some(&mirrored_tree));
        for (a, b) in direct.iter().zip(&code) {
            assert!((a - b).abs() < 1e-5);
        }
        assert_eq!(basis.encode(origin, None), vec![SCENE_BPS_CAP; BPS_SIZE]);
        assert!(PointTree::new(vec![]).is_none());
    }
}
