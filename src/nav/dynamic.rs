//! A scene kept in step with its navigation map: objects move, appear and disappear at run time,
//! and only the map cells under them change (no rebuild), so a character can re-plan from where it
//! stands.

use bevy::math::{Affine3A, Vec2, Vec3};

use super::{KeyPoint, MapConfig, NavError, ObstacleMap, PathConfig, PlannerConfig, Route, UpdateStats, plan_route};
use crate::scene::points::{PointCloudConfig, ScenePoints, sample_object, sample_scene};
use crate::scene::sdf::SceneSdf;
use crate::scene::{ObjectId, SceneError, TriangleScene};

/// Why a dynamic-scene operation failed.
#[derive(Debug, thiserror::Error)]
pub enum DynamicError {
    /// A scene operation failed (sampling it, or changing an object).
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// Building the obstacle map failed.
    #[error(transparent)]
    Nav(#[from] NavError),
}

/// Points filling each disc at chest height, one per map cell, for [`ObstacleMap::add_points`].
fn body_points(map: &ObstacleMap, bodies: &[(Vec2, f32)]) -> Vec<Vec3> {
    let step = map.cell_size() * 0.5;
    let y = map.floor() + 1.0;
    let mut out = Vec::new();
    for &(c, r) in bodies {
        let n = (r / step).ceil() as i32;
        for i in -n..=n {
            for j in -n..=n {
                let p = c + Vec2::new(i as f32, j as f32) * step;
                if p.distance(c) <= r {
                    out.push(Vec3::new(p.x, y, p.y));
                }
            }
        }
    }
    out
}

/// A scene, its point cloud and its obstacle map, updated together. The map keeps the extent and
/// floor it was built with; points that leave the extent stop counting.
pub struct NavScene {
    scene: TriangleScene,
    points: ScenePoints,
    map: ObstacleMap,
    cloud: PointCloudConfig,
}

impl NavScene {
    /// Samples the scene and builds its map.
    pub fn new(scene: TriangleScene, cloud: PointCloudConfig, map: MapConfig) -> Result<Self, DynamicError> {
        let points = sample_scene(&scene, &cloud)?;
        let map = ObstacleMap::from_scene_points(&points, map)?;
        Ok(Self { scene, points, map, cloud })
    }

    /// The scene with its objects where they are now.
    pub fn scene(&self) -> &TriangleScene {
        &self.scene
    }

    /// The scene's point cloud, following the objects as they move, appear and disappear.
    pub fn points(&self) -> &ScenePoints {
        &self.points
    }

    /// The obstacle map, updated with the points (its extent and floor fixed at build time).
    pub fn map(&self) -> &ObstacleMap {
        &self.map
    }

    /// Moves an object to a new world transform; its samples move with it.
    pub fn move_object(&mut self, id: ObjectId, transform: Affine3A) -> Result<UpdateStats, DynamicError> {
        let motion = self.scene.set_object_transform(id, transform)?;
        let (old, new) = self.points.transform_object(id, motion);
        self.map.move_points(&old, &new);
        Ok(self.map.last_update())
    }

    /// Adds an object (local vertices placed with `transform`), samples it and counts its points.
    pub fn add_object(
        &mut self,
        name: &str,
        local_positions: &[Vec3],
        triangles: &[[u32; 3]],
        transform: Affine3A,
    ) -> Result<(ObjectId, UpdateStats), DynamicError> {
        let id = self.scene.add_object(name, local_positions, triangles, transform)?;
        let sdf = if self.cloud.voxel.is_some() { Some(SceneSdf::for_objects(&self.scene, &[id])?) } else { None };
        let points = sample_object(&self.scene, sdf.as_ref(), id, &self.cloud)?;
        self.map.add_points(&points.positions);
        self.points.extend(&points);
        Ok((id, self.map.last_update()))
    }

    /// Removes an object and its points.
    pub fn remove_object(&mut self, id: ObjectId) -> Result<UpdateStats, DynamicError> {
        self.scene.remove_object(id)?;
        let removed = self.points.remove_object(id);
        self.map.remove_points(&removed);
        Ok(self.map.last_update())
    }

    /// Plans a route on the current map.
    pub fn plan(&self, key_points: &[KeyPoint], planner: &PlannerConfig, path: &PathConfig) -> Result<Route, NavError> {
        plan_route(&self.map, key_points, planner, path)
    }

    /// Plans a route on the current map with `bodies` (floor centre and radius, metres: other
    /// characters, the player) added as obstacles, on a copy of the map. Bodies never make a goal
    /// unreachable: one that covers a key point is left out, and when no route goes around them
    /// (a body in a doorway) the route is planned without them.
    pub fn plan_avoiding(
        &self,
        bodies: &[(Vec2, f32)],
        key_points: &[KeyPoint],
        planner: &PlannerConfig,
        path: &PathConfig,
    ) -> Result<Route, NavError> {
        let keep: Vec<(Vec2, f32)> = bodies
            .iter()
            .copied()
            .filter(|&(c, r)| r > 0.0 && c.is_finite() && key_points.iter().all(|k| k.position.distance(c) > r + 0.1))
            .collect();
        if keep.is_empty() {
            return self.plan(key_points, planner, path);
        }
        let mut map = self.map.clone();
        map.add_points(&body_points(&map, &keep));
        plan_route(&map, key_points, planner, path).or_else(|_| self.plan(key_points, planner, path))
    }

    /// Re-plans from where the character is now through the key points it has still to reach.
    pub fn replan_from(
        &self,
        position: Vec2,
        remaining: &[KeyPoint],
        planner: &PlannerConfig,
        path: &PathConfig,
    ) -> Result<Route, NavError> {
        super::path::replan_from(&self.map, position, remaining, planner, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::testing::test_nav_scene;

    fn route_near(nav: &NavScene, bodies: &[(Vec2, f32)], from: Vec2, to: Vec2) -> (Route, f32) {
        let kp = |p: Vec2| KeyPoint { position: p, height: None };
        let r = nav
            .plan_avoiding(bodies, &[kp(from), kp(to)], &PlannerConfig::default(), &PathConfig::default())
            .expect("a route");
        let closest = bodies
            .iter()
            .map(|(c, _)| {
                r.dense.windows(2).map(|w| segment_point_distance(w[0], w[1], *c)).fold(f32::INFINITY, f32::min)
            })
            .fold(f32::INFINITY, f32::min);
        (r, closest)
    }

    fn segment_point_distance(a: Vec2, b: Vec2, p: Vec2) -> f32 {
        let t = ((p - a).dot(b - a) / (b - a).length_squared().max(1e-9)).clamp(0.0, 1.0);
        (a + (b - a) * t).distance(p)
    }

    #[test]
    fn routes_go_around_bodies_and_bodies_never_make_a_goal_unreachable() {
        let nav = test_nav_scene(false).unwrap();
        let (from, to) = (Vec2::new(0.0, -3.0), Vec2::new(0.0, 3.0));
        let body = (Vec2::new(0.0, 0.0), 0.45);
        let (_, straight) = route_near(&nav, &[body], from, to);
        assert!(straight > 0.45, "the route passes {straight} m from the body's centre");
        let (alone, _) = route_near(&nav, &[], from, to);
        assert!(alone.length < 6.5, "{}", alone.length);
        // A wall of bodies across the room (no way around): planned without them.
        let wall: Vec<(Vec2, f32)> = (-8..=8).map(|i| (Vec2::new(i as f32 * 0.5, 1.5), 0.45)).collect();
        let (blocked, _) = route_near(&nav, &wall, from, to);
        assert!((blocked.length - alone.length).abs() < 0.3, "{} vs {}", blocked.length, alone.length);
        // A body standing on the goal is left out (the route still ends there).
        let (on_goal, _) = route_near(&nav, &[(to, 0.45)], from, to);
        assert!(on_goal.dense.last().unwrap().distance(to) < 0.1);
    }
}
