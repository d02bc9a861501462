//! Routes through key points: dense cell paths become sparse 3D root waypoints.
//!
//! For each pair of consecutive key points (start -> pick-up -> place -> ...): snap blocked key
//! points to the nearest free cell, check that the goal is on the map and in the start's free
//! region (a closed room is reported as [`NavError::Unreachable`] without searching), run the
//! heuristic A*, then resample the dense polyline (the key point, the cell centres, the next key
//! point) every [`PathConfig::spacing`] metres of arc length. Every straight piece between two
//! waypoints is checked against the raw obstacles; a piece that would cut through one is split at
//! the dense path's vertices until it does not. Heights: the pelvis height above the detected
//! floor, or a key point's own height at interaction nodes (sitting, reaching).

use bevy::math::{Vec2, Vec3};

use super::astar::{CellPath, PlannerConfig, plan_cells, snap_to_free_in};
use super::{NavError, ObstacleMap};
use crate::skeleton::Skeleton;

/// A point the route must pass through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyPoint {
    /// Floor position (world x, world z).
    pub position: Vec2,
    /// Pelvis height above the floor at this node (`None`: the walking height).
    pub height: Option<f32>,
}

impl KeyPoint {
    /// A key point at world floor position (`x`, `z`) at the walking height.
    pub fn new(x: f32, z: f32) -> Self {
        Self { position: Vec2::new(x, z), height: None }
    }

    /// This key point with its own pelvis height above the floor (metres; sitting, reaching).
    pub fn with_height(mut self, height: f32) -> Self {
        self.height = Some(height);
        self
    }
}

/// How dense paths become waypoints.
#[derive(Clone, Debug, PartialEq)]
pub struct PathConfig {
    /// Arc length between waypoints (0.5 m: one per 38 frames in the paper's controller).
    pub spacing: f32,
    /// Walking pelvis height above the floor; default: the canonical skeleton's rest pelvis height.
    pub pelvis_height: f32,
    /// Clearances are measured up to this distance (metres); farther counts as this.
    pub clearance_cap: f32,
    /// Path relaxation: dense path vertices nearer than this to an obstacle are pushed away (and the
    /// staircase of cell steps is smoothed) before waypoints are taken; 0 turns it off.
    pub relax_clearance: f32,
    /// Relaxation sweeps over the dense path.
    pub relax_iterations: usize,
}

impl Default for PathConfig {
    fn default() -> Self {
        Self {
            spacing: 0.5,
            pelvis_height: Skeleton::canonical().rest_pelvis_height(),
            clearance_cap: 5.0,
            relax_clearance: 0.4,
            relax_iterations: 12,
        }
    }
}

/// A root waypoint in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    /// World root (pelvis) position in metres: y is the floor plus the walking or key point's pelvis height.
    pub position: Vec3,
    /// The key point this waypoint stands for, if any.
    pub key_point: Option<usize>,
}

/// A key point that was inside an obstacle and moved to the nearest free cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snap {
    /// Index of the key point in the route's key points.
    pub index: usize,
    /// Where it was asked for (world x, z).
    pub from: Vec2,
    /// The centre of the free cell it moved to (world x, z).
    pub to: Vec2,
    /// How far it moved (metres).
    pub distance: f32,
}

/// Statistics of one leg.
#[derive(Clone, Debug, PartialEq)]
pub struct Leg {
    /// Index in [`Route::waypoints`] of the leg's first waypoint.
    pub first_waypoint: usize,
    /// Cells of the leg's dense path, both ends included.
    pub dense_cells: usize,
    /// Nodes the search expanded for this leg.
    pub expanded: usize,
    /// Path cost of the leg in the planner's units.
    pub cost: f64,
}

/// A planned route.
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    /// The root waypoints from the first key point to the last, every key point among them.
    pub waypoints: Vec<Waypoint>,
    /// The dense polyline on the floor (key points and cell centres, after relaxation).
    pub dense: Vec<Vec2>,
    /// The cells the search returned, all legs in order.
    pub cells: Vec<super::Cell>,
    /// One per pair of consecutive key points, in order.
    pub legs: Vec<Leg>,
    /// Length of the waypoint polyline on the floor.
    pub length: f32,
    /// Nodes expanded, all legs together.
    pub expanded: usize,
    /// Smallest distance from the waypoint polyline to a raw obstacle cell (capped).
    pub min_clearance: f32,
    /// The key points moved out of obstacles (empty when none was).
    pub snapped: Vec<Snap>,
}

impl Route {
    /// Floor positions of the waypoints.
    pub fn floor_points(&self) -> Vec<Vec2> {
        self.waypoints.iter().map(|w| Vec2::new(w.position.x, w.position.z)).collect()
    }
}

/// Plans a route through `key_points` in order. See the [module docs](self).
pub fn plan_route(
    map: &ObstacleMap,
    key_points: &[KeyPoint],
    planner: &PlannerConfig,
    config: &PathConfig,
) -> Result<Route, NavError> {
    if key_points.len() < 2 {
        return Err(NavError::TooFewKeyPoints(key_points.len()));
    }
    if !(config.spacing > 0.0 && config.spacing.is_finite() && config.pelvis_height.is_finite())
        || !(config.clearance_cap > 0.0)
        || !(config.relax_clearance >= 0.0 && config.relax_clearance.is_finite())
    {
        return Err(NavError::InvalidConfig("waypoint spacing and clearance cap must be positive".into()));
    }
    for (i, k) in key_points.iter().enumerate() {
        if !k.position.is_finite() || k.height.is_some_and(|h| !h.is_finite()) {
            return Err(NavError::NonFinite(i));
        }
    }
    // Snap every key point first, so that errors name the right one whatever the order.
    let mut snapped = Vec::new();
    let mut points = Vec::with_capacity(key_points.len());
    for (i, k) in key_points.iter().enumerate() {
        let (p, cell, d) = if planner.allow_occupied {
            let cell = map.cell_of(k.position).ok_or_else(|| outside(map, i, k.position))?;
            (k.position, cell, 0.0)
        } else {
            // Later key points prefer cells the first one can reach.
            let region = points.first().and_then(|(_, c): &(Vec2, super::Cell)| map.region_of(*c));
            snap_to_free_in(map, k.position, planner.snap_radius, i, region)?
        };
        if d > 0.0 {
            snapped.push(Snap { index: i, from: k.position, to: p, distance: d });
        }
        points.push((p, cell));
    }
    let floor = map.floor();
    let height_of = |k: &KeyPoint| floor + k.height.unwrap_or(config.pelvis_height);
    let walk = floor + config.pelvis_height;

    let mut waypoints: Vec<Waypoint> = Vec::new();
    let mut dense_all: Vec<Vec2> = Vec::new();
    let mut cells_all = Vec::new();
    let mut legs = Vec::new();
    let mut expanded = 0;
    for leg in 0..key_points.len() - 1 {
        let ((pa, ca), (pb, cb)) = (points[leg], points[leg + 1]);
        if !planner.allow_occupied {
            let (ra, rb) = (map.region_of(ca), map.region_of(cb));
            if ra != rb {
                let reason = match (ra, rb) {
                    (Some(ra), Some(rb)) => format!(
                        "no free path joins them (the goal's free region has {} cells, the start's {})",
                        map.region_size(rb),
                        map.region_size(ra)
                    ),
                    _ => "one of them is inside an obstacle".to_string(),
                };
                return Err(unreachable(leg, leg + 1, pa, pb, reason));
            }
        }
        let CellPath { cells, expanded: e, cost, .. } = plan_cells(map, ca, cb, planner)?.ok_or_else(|| {
            unreachable(leg, leg + 1, pa, pb, "the search ran out of cells before reaching the goal".into())
        })?;
        expanded += e;
        // Dense polyline: the key point, the centres of the cells between, the next key point.
        let mut dense = Vec::with_capacity(cells.len() + 1);
        dense.push(pa);
        for c in cells.iter().skip(1).take(cells.len().saturating_sub(2)) {
            dense.push(map.center_of(*c));
        }
        dense.push(pb);
        dense.dedup();
        if config.relax_clearance > 0.0 {
            // Pull the string (the greedy search leaves detours), then push it off obstacles.
            dense = densify(&shortcut(map, &dense, config.relax_clearance), 2.0 * map.cell_size());
            relax(map, &mut dense, config.relax_clearance, config.relax_iterations);
        }
        let mut sparse = sparsify(map, &dense, config.spacing);
        if sparse.len() == 1 {
            sparse.push(sparse[0]); // start and goal in one spot: a waypoint for each key point
        }
        let first_waypoint = waypoints.len().saturating_sub(1);
        for (k, p) in sparse.iter().enumerate() {
            let (key, y) = if k == 0 {
                (Some(leg), height_of(&key_points[leg]))
            } else if k + 1 == sparse.len() {
                (Some(leg + 1), height_of(&key_points[leg + 1]))
            } else {
                (None, walk)
            };
            if k == 0 && !waypoints.is_empty() {
                continue; // the previous leg ended here
            }
            waypoints.push(Waypoint { position: Vec3::new(p.x, y, p.y), key_point: key });
        }
        if !dense_all.is_empty() {
            dense.remove(0);
        }
        dense_all.extend(dense);
        legs.push(Leg { first_waypoint, dense_cells: cells.len(), expanded: e, cost });
        cells_all.extend(cells.iter().skip(usize::from(!cells_all.is_empty())));
    }
    let floor_points: Vec<Vec2> = waypoints.iter().map(|w| Vec2::new(w.position.x, w.position.z)).collect();
    let length = floor_points.windows(2).map(|p| (p[1] - p[0]).length()).sum();
    let min_clearance = polyline_clearance(map, &floor_points, config.clearance_cap);
    Ok(Route { waypoints, dense: dense_all, cells: cells_all, legs, length, expanded, min_clearance, snapped })
}

fn outside(map: &ObstacleMap, index: usize, p: Vec2) -> NavError {
    let [min, max] = map.extent();
    NavError::OutsideMap { index, x: p.x, z: p.y, min_x: min.x, max_x: max.x, min_z: min.y, max_z: max.y }
}

fn unreachable(from: usize, to: usize, a: Vec2, b: Vec2, reason: String) -> NavError {
    NavError::Unreachable { from, to, from_x: a.x, from_z: a.y, to_x: b.x, to_z: b.y, reason }
}

/// Smallest clearance of a polyline (exact, capped).
pub fn polyline_clearance(map: &ObstacleMap, points: &[Vec2], cap: f32) -> f32 {
    match points {
        [] => cap,
        [p] => map.clearance_at(*p, cap),
        _ => points.windows(2).fold(cap, |best, s| best.min(map.segment_clearance(s[0], s[1], best))),
    }
}

/// How much closer to an obstacle than the dense path a straight piece may pass (metres).
const CHORD_TOLERANCE: f32 = 0.03;
/// Clearances are compared up to this distance when simplifying.
const CHORD_CAP: f32 = 0.6;

/// Resamples a dense polyline every `spacing` metres of arc length (ends kept), then splits any
/// straight piece that enters an obstacle, or passes more than a few centimetres closer to one than
/// the dense path it replaces, at the dense vertices between its ends.
pub fn sparsify(map: &ObstacleMap, dense: &[Vec2], spacing: f32) -> Vec<Vec2> {
    if dense.len() < 2 {
        return dense.to_vec();
    }
    // Samples as (position, index of the dense segment it lies on).
    let mut samples: Vec<(Vec2, usize)> = vec![(dense[0], 0)];
    let mut next = spacing;
    for (s, seg) in dense.windows(2).enumerate() {
        let (a, b) = (seg[0], seg[1]);
        let len = (b - a).length();
        while next < len - 1e-6 {
            samples.push((a + (b - a) * (next / len), s));
            next += spacing;
        }
        next = (next - len).max(0.0);
    }
    samples.push((dense[dense.len() - 1], dense.len() - 2));
    let clearance: Vec<f32> = dense.windows(2).map(|s| map.segment_clearance(s[0], s[1], CHORD_CAP)).collect();
    let mut out = vec![samples[0].0];
    for pair in samples.windows(2) {
        refine(map, dense, &clearance, pair[0], pair[1], &mut out);
    }
    out
}

/// Appends the piece from `a` to `b` (excluding `a`), split at dense vertices until each piece is
/// clear and nearly as far from obstacles as the dense path under it.
fn refine(
    map: &ObstacleMap,
    dense: &[Vec2],
    clearance: &[f32],
    a: (Vec2, usize),
    b: (Vec2, usize),
    out: &mut Vec<Vec2>,
) {
    // Dense vertices strictly between a and b: indices a.1 + 1 ..= b.1.
    if b.1 <= a.1 {
        out.push(b.0);
        return;
    }
    let under = clearance[a.1..=b.1].iter().copied().fold(CHORD_CAP, f32::min);
    let need = (under - CHORD_TOLERANCE).max(1e-4);
    if map.segment_keeps(a.0, b.0, need) {
        out.push(b.0);
        return;
    }
    let mid = (a.1 + 1 + b.1) / 2;
    // dense[mid] ends segment mid - 1 and starts segment mid.
    refine(map, dense, clearance, a, (dense[mid], mid - 1), out);
    refine(map, dense, clearance, (dense[mid], mid), b, out);
}

/// A smooth estimate of clearance (metres) and its gradient: the cell-centre distance transform,
/// interpolated bilinearly, less half a cell.
fn clearance_field(map: &ObstacleMap, p: Vec2) -> (f32, Vec2) {
    let cs = map.cell_size();
    let d = map.centre_distances();
    let (w, h) = map.size();
    let u = (p - map.origin()) / cs - Vec2::splat(0.5);
    let (x0, z0) = (u.x.floor(), u.y.floor());
    let t = u - Vec2::new(x0, z0);
    let at = |x: f32, z: f32| {
        let (xi, zi) = ((x as i64).clamp(0, w as i64 - 1) as usize, (z as i64).clamp(0, h as i64 - 1) as usize);
        d[xi + zi * w].min(1e4)
    };
    let (a, b, c, e) = (at(x0, z0), at(x0 + 1.0, z0), at(x0, z0 + 1.0), at(x0 + 1.0, z0 + 1.0));
    let value = a * (1.0 - t.x) * (1.0 - t.y) + b * t.x * (1.0 - t.y) + c * (1.0 - t.x) * t.y + e * t.x * t.y;
    let gx = (b - a) * (1.0 - t.y) + (e - c) * t.y;
    let gz = (c - a) * (1.0 - t.x) + (e - b) * t.x;
    ((value - 0.5) * cs, Vec2::new(gx, gz))
}

/// A lower bound of the exact clearance at `p` (the centre distance of its cell less half a
/// diagonal), so that a piece shorter than it cannot reach an obstacle.
fn clearance_lower_bound(map: &ObstacleMap, p: Vec2) -> f32 {
    match map.cell_of(p) {
        Some(c) if map.is_free(c) => {
            (map.centre_distances()[map.index(c)] - std::f32::consts::FRAC_1_SQRT_2) * map.cell_size()
        }
        _ => 0.0,
    }
}

/// Relaxes a dense polyline (ends fixed): every sweep pulls each vertex a little towards the middle
/// of its neighbours (straightening cell staircases) and pushes it up the clearance field while it
/// is nearer than `target` to an obstacle. A move is kept only if the vertex stays in a free cell
/// and both pieces next to it stay clear, so the path never enters an obstacle and keeps its way
/// around them.
pub fn relax(map: &ObstacleMap, dense: &mut [Vec2], target: f32, iterations: usize) {
    let n = dense.len();
    if n < 3 {
        return;
    }
    let cs = map.cell_size();
    let max_step = 0.3 * cs;
    let clear = |a: Vec2, b: Vec2| clearance_lower_bound(map, a) > (b - a).length() || map.segment_is_clear(a, b);
    for _ in 0..iterations {
        let mut moved = 0.0f32;
        for i in 1..n - 1 {
            let p = dense[i];
            let (prev, next) = (dense[i - 1], dense[i + 1]);
            let smooth = 0.35 * ((prev + next) * 0.5 - p);
            let lower = clearance_lower_bound(map, p);
            let reach = (prev - p).length().max((next - p).length()) + max_step;
            let q = if lower >= target + reach {
                // Far from everything: the waypoint chords straighten it anyway.
                continue;
            } else {
                let (c, g) = clearance_field(map, p);
                let mut step = smooth;
                if c < target && g.length() > 1e-6 {
                    step += g.normalize() * (target - c).min(max_step);
                }
                let step = step.clamp_length_max(max_step);
                if step.length() < 1e-5 {
                    continue;
                }
                let q = p + step;
                let free = map.cell_of(q).is_some_and(|c| map.is_free(c));
                // Never trade clearance away below the target to straighten.
                let keeps = c >= target || clearance_field(map, q).0 >= c - 1e-4;
                if !(free && keeps && clear(prev, q) && clear(q, next)) {
                    continue;
                }
                q
            };
            moved = moved.max((q - p).length());
            dense[i] = q;
        }
        if moved < 5e-4 {
            break;
        }
    }
}

/// Re-plans from the character's current floor position through the key points still ahead (a
/// position that brushed into an obstacle is snapped like any key point). Errors number the key
/// points with the current position as 0.
pub fn replan_from(
    map: &ObstacleMap,
    position: Vec2,
    remaining: &[KeyPoint],
    planner: &PlannerConfig,
    config: &PathConfig,
) -> Result<Route, NavError> {
    let mut keys = Vec::with_capacity(remaining.len() + 1);
    keys.push(KeyPoint { position, height: None });
    keys.extend_from_slice(remaining);
    plan_route(map, &keys, planner, config)
}

/// Pulls a polyline tight: from each kept vertex, jumps to the farthest later vertex (up to a few
/// metres of path ahead) that a straight piece reaches while staying clear and at least as far
/// from obstacles as the vertices it replaces were (or `floor`, whichever is less), less 2 cm.
/// Removes the detours and staircases a greedy search leaves, without cutting corners closer.
pub fn shortcut(map: &ObstacleMap, dense: &[Vec2], floor: f32) -> Vec<Vec2> {
    let n = dense.len();
    if n < 3 {
        return dense.to_vec();
    }
    const LOOKAHEAD: usize = 80;
    const STRIDE: usize = 8;
    let clearance: Vec<f32> = dense.iter().map(|p| map.clearance_at(*p, floor)).collect();
    let ok = |i: usize, j: usize| {
        let need = (clearance[i..=j].iter().copied().fold(floor, f32::min) - 0.02).max(1e-4);
        map.segment_keeps(dense[i], dense[j], need)
    };
    let mut out = vec![dense[0]];
    let mut i = 0;
    while i < n - 1 {
        let last = (i + LOOKAHEAD).min(n - 1);
        // The farthest good jump on a coarse stride (a detour can hide a visible vertex behind
        // invisible ones), then the farthest good one up to the next stride.
        let mut good = i + 1;
        let mut j = last;
        while j > i + 1 {
            if ok(i, j) {
                good = j;
                break;
            }
            j = j.saturating_sub(STRIDE).max(i + 1);
        }
        let mut hi = (good + STRIDE).min(last + 1);
        while hi - good > 1 {
            let mid = (good + hi) / 2;
            if ok(i, mid) { good = mid } else { hi = mid }
        }
        out.push(dense[good]);
        i = good;
    }
    out
}

/// Splits every piece of a polyline into pieces no longer than `step`.
pub fn densify(points: &[Vec2], step: f32) -> Vec<Vec2> {
    let mut out = Vec::with_capacity(points.len() * 2);
    for (k, p) in points.iter().enumerate() {
        if k > 0 {
            let a = points[k - 1];
            let parts = ((*p - a).length() / step).ceil().max(1.0) as usize;
            for s in 1..parts {
                out.push(a + (*p - a) * (s as f32 / parts as f32));
            }
        }
        out.push(*p);
    }
    out
}
