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
    /// characters, the player) added as obstacles, on a copy of the map. A body that covers a key
    /// point is left out, so a character standing at a goal never makes the goal unreachable.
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
        plan_route(&map, key_points, planner, path)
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
