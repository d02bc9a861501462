//! The humanoid's body as the grasp module sees it: 400 sampled vertices (the cVAE's body input)
//! and a denser check set for scene penetration, posed by linear blend skinning.

use std::sync::OnceLock;

use bevy::math::{Affine3A, Vec3};

use crate::humanoid::{HumanoidMesh, build_humanoid_mesh, posed_vertex, skinning_transforms};
use crate::skeleton::{Pose, Skeleton, WorldPose};

/// Body vertices the cVAE sees.
pub const BODY_SAMPLES: usize = 400;
/// Body vertices checked against the scene.
pub const CHECK_SAMPLES: usize = 1200;

/// The canonical skeleton, its mannequin and the vertex subsets.
pub struct BodyModel {
    /// The canonical skeleton ([`Skeleton::canonical`]) the body is posed with.
    pub skeleton: Skeleton,
    /// The mannequin mesh built for `skeleton`, in its rest pose (metres, Y up, facing +Z).
    pub mesh: HumanoidMesh,
    /// [`BODY_SAMPLES`] vertex indices, farthest-point sampled over the rest mesh.
    pub samples: Vec<usize>,
    /// [`CHECK_SAMPLES`] vertex indices for penetration checks (a superset of `samples`).
    pub check: Vec<usize>,
}

impl std::fmt::Debug for BodyModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BodyModel").field("vertices", &self.mesh.vertex_count()).finish()
    }
}

/// Farthest-point sampling from vertex 0: deterministic and even over the surface.
fn farthest_points(points: &[Vec3], count: usize) -> Vec<usize> {
    let count = count.min(points.len());
    let mut chosen = Vec::with_capacity(count);
    if count == 0 {
        return chosen;
    }
    let mut nearest = vec![f32::INFINITY; points.len()];
    let mut next = 0usize;
    for _ in 0..count {
        chosen.push(next);
        let c = points[next];
        let mut best = (0usize, -1.0f32);
        for (i, p) in points.iter().enumerate() {
            let d = p.distance_squared(c);
            if d < nearest[i] {
                nearest[i] = d;
            }
            if nearest[i] > best.1 {
                best = (i, nearest[i]);
            }
        }
        next = best.0;
    }
    chosen
}

impl BodyModel {
    /// The shared canonical body (built once).
    pub fn canonical() -> &'static BodyModel {
        static MODEL: OnceLock<BodyModel> = OnceLock::new();
        MODEL.get_or_init(|| {
            let skeleton = Skeleton::canonical();
            let mesh = build_humanoid_mesh(&skeleton);
            let check = farthest_points(&mesh.positions, CHECK_SAMPLES);
            // The first samples of a farthest-point order are themselves an even sample.
            let samples = check[..BODY_SAMPLES.min(check.len())].to_vec();
            BodyModel { skeleton, mesh, samples, check }
        })
    }

    /// Linear-blend-skinning transforms (one per joint) that carry rest-mesh vertices into `world`, the
    /// forward kinematics of a pose of `skeleton`; pass them to [`Self::posed`].
    pub fn transforms(&self, world: &WorldPose) -> Vec<Affine3A> {
        skinning_transforms(&self.skeleton, world)
    }

    /// The posed positions of the vertices `ids`.
    pub fn posed(&self, transforms: &[Affine3A], ids: &[usize]) -> Vec<Vec3> {
        ids.iter().map(|&v| posed_vertex(&self.mesh, transforms, v)).collect()
    }

    /// The 400 sampled vertices for `pose`.
    pub fn sample_vertices(&self, pose: &Pose) -> Vec<Vec3> {
        let world = self.skeleton.forward_kinematics(pose);
        self.posed(&self.transforms(&world), &self.samples)
    }
}

/// Scene penetration of a set of body points: how many are inside (depth beyond 1 mm) and the
/// summed interior depth (the paper's per-frame penetration measure).
pub fn penetration(points: &[Vec3], signed_distance: impl Fn(Vec3) -> f32) -> (usize, f32) {
    let mut count = 0;
    let mut sum = 0.0;
    for p in points {
        let d = signed_distance(*p);
        if d < 0.0 {
            sum += -d;
            if d < -1e-3 {
                count += 1;
            }
        }
    }
    (count, sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_distinct_spread_and_follow_the_pose() {
        let body = BodyModel::canonical();
        assert_eq!(body.samples.len(), BODY_SAMPLES);
        assert_eq!(body.check.len(), CHECK_SAMPLES);
        let mut ids = body.check.clone();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), CHECK_SAMPLES);
        let rest = body.sample_vertices(&Pose::rest(&body.skeleton));
        let (lo, hi) = rest.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(a, b), p| (a.min(*p), b.max(*p)));
        assert!(hi.y - lo.y > 1.6 && hi.x - lo.x > 1.5, "{lo} {hi}");
        let mut moved = Pose::rest(&body.skeleton);
        moved.root_translation += Vec3::new(1.0, 0.0, 0.0);
        let shifted = body.sample_vertices(&moved);
        assert!(rest.iter().zip(&shifted).all(|(a, b)| (b.x - a.x - 1.0).abs() < 1e-5));
        let (count, sum) = penetration(&rest, |p| p.y - 0.5);
        assert!(count > 20 && sum > 1.0);
    }
}
