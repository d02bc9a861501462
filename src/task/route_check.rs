//! Whether the route a plan still has to walk is still open on the current obstacle map: the
//! plan's walks are sampled every half cell, with the frame the character passes each sample and
//! the clearance the sample had when the plan was made; a later map blocks the route where a
//! sample that was free is now inside an obstacle, or has lost its clearance down to less than a
//! body's half width. Only samples that were free when planned count, so snapped key points and
//! stances next to furniture never read as closures.

use bevy::math::Vec2;

use super::plan::TaskPlan;
use crate::nav::ObstacleMap;

/// Clearance (m) a sample must keep once the map changes, unless it had less when planned.
pub const ROUTE_MIN_CLEARANCE: f32 = 0.15;

/// A point of a plan's walks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RouteSample {
    /// The frame (of the plan) at which the character passes it.
    pub frame: usize,
    /// The point on the floor (world x, z, metres).
    pub position: Vec2,
    /// Its clearance when planned, capped at [`ROUTE_MIN_CLEARANCE`].
    pub clearance: f32,
}

/// Samples the walks of `plan` on the map it was planned on; frames are offset by `frame_offset`.
pub fn route_samples(plan: &TaskPlan, map: &ObstacleMap, frame_offset: usize) -> Vec<RouteSample> {
    let step = (0.5 * map.cell_size()).max(0.01);
    let mut out = Vec::new();
    for walk in &plan.walks {
        let length: f32 = walk.points.windows(2).map(|w| w[0].distance(w[1])).sum();
        if length <= 0.0 || walk.end <= walk.start {
            continue;
        }
        let frames = (walk.end - walk.start) as f32;
        let mut travelled = 0.0f32;
        for w in walk.points.windows(2) {
            let piece = w[0].distance(w[1]);
            let n = (piece / step).ceil().max(1.0) as usize;
            for k in 0..n {
                let along = piece * k as f32 / n as f32;
                let p = w[0].lerp(w[1], k as f32 / n as f32);
                let frame = walk.start + ((travelled + along) / length * frames) as usize;
                let free = map.cell_of(p).is_some_and(|c| map.is_free(c));
                if free {
                    let clearance = map.clearance_at(p, ROUTE_MIN_CLEARANCE);
                    out.push(RouteSample { frame: frame + frame_offset, position: p, clearance });
                }
            }
            travelled += piece;
        }
    }
    out
}

/// The first sample at or after `from_frame` that `map` blocks (see the [module docs](self)).
pub fn first_blocked(samples: &[RouteSample], map: &ObstacleMap, from_frame: usize) -> Option<RouteSample> {
    samples.iter().filter(|s| s.frame >= from_frame).copied().find(|s| {
        let occupied = map.cell_of(s.position).is_none_or(|c| !map.is_free(c));
        // A little slack: map updates move a few points, not the route's clearance by millimetres.
        occupied || map.clearance_at(s.position, ROUTE_MIN_CLEARANCE) < s.clearance.min(ROUTE_MIN_CLEARANCE) - 0.02
    })
}
