//! Heuristic navigation on a 2D obstacle-aware map (the paper's "Heuristic Navigation").
//!
//! 1. [`ObstacleMap`]: the scene's points are binned into 0.1 m floor cells, counting those with
//!    `floor + 0.2 < y < floor + 2.0` (the floor is detected from the points, not assumed at zero);
//!    the counts are kept raw (any point makes a cell an obstacle) and smoothed by a 5 x 5 mean
//!    filter (the "heat" that keeps paths off obstacles). Moving, adding or removing an object's
//!    points updates only the cells it touches ([`ObstacleMap::add_points`],
//!    [`ObstacleMap::remove_points`]).
//! 2. [`astar`]: A* with the dual heuristic `w * |n - goal| + lambda * sum(smoothed cells on the
//!    Bresenham line n -> goal)`, 4 or 8 neighbours, blocked key points snapped to the nearest free
//!    cell, unreachable goals reported as [`NavError`]. By default a [`coarse`] pass first finds the
//!    doorways and gaps the route crosses (on clusters of the map itself) and the search runs from
//!    key cell to key cell, so the line heuristic never looks through walls.
//! 3. [`path`]: the dense cell path becomes sparse 3D root waypoints every 0.5 m of arc length with
//!    every straight piece checked clear; multi-keypoint routes; re-planning from anywhere.
//! 4. [`render`]: a top-view PNG of the heat map, the obstacles, the path and the key points.
//!
//! Map coordinates: cell `(x, z)` covers world `[origin.x + x * cell, origin.x + (x + 1) * cell)` on
//! X and likewise on Z. `Vec2` positions on the floor are `(world x, world z)`.

pub mod astar;
pub mod coarse;
pub mod dynamic;
pub mod path;
pub mod render;

use std::sync::OnceLock;

use bevy::math::{Vec2, Vec3};

use crate::scene::points::ScenePoints;

pub use astar::{Heuristic, Neighbours, PlannerConfig};
pub use dynamic::{DynamicError, NavScene};
pub use path::{KeyPoint, PathConfig, Route, Snap, Waypoint, plan_route, replan_from};

/// Why a map could not be built or a route not planned. Every variant is reported, never a panic.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NavError {
    /// Key point `index` at world (`x`, `z`) lies outside the map's floor extent (metres).
    #[error(
        "key point {index} ({x:.2}, {z:.2}) lies outside the map (x {min_x:.2}..{max_x:.2}, z {min_z:.2}..{max_z:.2})"
    )]
    OutsideMap {
        /// Which key point.
        index: usize,
        /// Its world floor position (m).
        x: f32,
        /// Its world floor position (m).
        z: f32,
        /// The map's world extent (m).
        min_x: f32,
        /// The map's world extent (m).
        max_x: f32,
        /// The map's world extent (m).
        min_z: f32,
        /// The map's world extent (m).
        max_z: f32,
    },
    /// Key point `index` at world (`x`, `z`) is in an obstacle with no free cell within `radius` metres.
    #[error("key point {index} ({x:.2}, {z:.2}) is inside an obstacle with no free cell within {radius:.2} m")]
    NoFreeCell {
        /// Which key point.
        index: usize,
        /// Its world floor position (m).
        x: f32,
        /// Its world floor position (m).
        z: f32,
        /// How far the search for a free cell went (m).
        radius: f32,
    },
    /// No path joins key point `from` to key point `to` (world floor positions, metres); `reason` says why.
    #[error(
        "key point {to} ({to_x:.2}, {to_z:.2}) cannot be reached from key point {from} ({from_x:.2}, {from_z:.2}): {reason}"
    )]
    Unreachable {
        /// The key point the leg starts at.
        from: usize,
        /// The key point it cannot reach.
        to: usize,
        /// The start's world floor position (m).
        from_x: f32,
        /// The start's world floor position (m).
        from_z: f32,
        /// The goal's world floor position (m).
        to_x: f32,
        /// The goal's world floor position (m).
        to_z: f32,
        /// Why no path joins them.
        reason: String,
    },
    /// A route was asked for with fewer than two key points (the count given).
    #[error("a route needs at least two key points, got {0}")]
    TooFewKeyPoints(usize),
    /// The key point at this index has a NaN or infinite coordinate.
    #[error("key point {0} has a non-finite coordinate")]
    NonFinite(usize),
    /// A map, planner or path setting is out of range (the reason).
    #[error("invalid navigation settings: {0}")]
    InvalidConfig(String),
    /// No usable points: the extent or the floor height could not be found from them.
    #[error("no points to build a map from")]
    NoPoints,
}

/// Where the floor is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FloorHeight {
    /// Detected from the points ([`detect_floor`]).
    Detect,
    /// A known floor height (world Y).
    At(f32),
}

/// How to build an [`ObstacleMap`]. The defaults are the paper's.
#[derive(Clone, Debug, PartialEq)]
pub struct MapConfig {
    /// Cell side in metres (0.1).
    pub cell_size: f32,
    /// Points count when `floor + band_min < y < floor + band_max` (0.2 and 2.0 m).
    pub band_min: f32,
    /// Top of the counted height band, in metres above the floor.
    pub band_max: f32,
    /// Where the floor is: detected from the points, or a known height.
    pub floor: FloorHeight,
    /// Side of the mean filter in cells, odd (5).
    pub smoothing: usize,
    /// Floor-plane extent `[min, max]` as (x, z); `None`: the points' extent.
    pub bounds: Option<[Vec2; 2]>,
    /// A cell is an obstacle from this many points on (1).
    pub min_points: u32,
    /// Heat each point adds to the smoothed map. The paper counts mesh vertices; our area-weighted
    /// sample is sparser than a detailed mesh, so each sample stands for several vertices (see
    /// `docs/NAVIGATION.md` for the measured choice). Raw counts are never weighted.
    pub point_weight: f32,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            cell_size: 0.1,
            band_min: 0.2,
            band_max: 2.0,
            floor: FloorHeight::Detect,
            smoothing: 5,
            bounds: None,
            min_points: 1,
            point_weight: DEFAULT_POINT_WEIGHT,
        }
    }
}

/// Default [`MapConfig::point_weight`].
pub const DEFAULT_POINT_WEIGHT: f32 = 10.0;

/// A cell of the map; may lie outside it (then no query accepts it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Cell {
    /// Column along world X (0 at the map's origin).
    pub x: i32,
    /// Row along world Z (0 at the map's origin).
    pub z: i32,
}

impl Cell {
    /// The cell at column `x`, row `z`.
    pub const fn new(x: i32, z: i32) -> Self {
        Self { x, z }
    }
}

/// An inclusive rectangle of cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellRect {
    /// The corner cell with the smallest x and z.
    pub min: Cell,
    /// The corner cell with the largest x and z (a rectangle with `max < min` on either axis is empty).
    pub max: Cell,
}

impl CellRect {
    /// Number of cells in the rectangle (0 when empty).
    pub fn cell_count(&self) -> usize {
        if self.max.x < self.min.x || self.max.z < self.min.z {
            0
        } else {
            ((self.max.x - self.min.x + 1) * (self.max.z - self.min.z + 1)) as usize
        }
    }
}

/// What the last incremental update touched.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Cells whose raw count changed.
    pub raw_cells: usize,
    /// Cells whose smoothed value was recomputed.
    pub smoothed_cells: usize,
}

/// The paper's 2D obstacle-aware map. See the [module docs](self).
#[derive(Debug)]
pub struct ObstacleMap {
    config: MapConfig,
    origin: Vec2,
    width: usize,
    height: usize,
    floor: f32,
    raw: Vec<u32>,
    smooth: Vec<f32>,
    /// The smoothing window's raw sums (smoothed = window * weight / kernel²), row by row and,
    /// for lines that step along Z, column by column: the heuristic sums lines over these.
    window: Vec<u32>,
    window_t: Vec<u32>,
    regions: OnceLock<(Vec<u32>, Vec<usize>)>,
    clearance: OnceLock<Vec<f32>>,
    coarse: OnceLock<coarse::CoarseGraph>,
    last_update: UpdateStats,
}

impl Clone for ObstacleMap {
    fn clone(&self) -> Self {
        Self {
            config: self.config.clone(),
            origin: self.origin,
            width: self.width,
            height: self.height,
            floor: self.floor,
            raw: self.raw.clone(),
            smooth: self.smooth.clone(),
            window: self.window.clone(),
            window_t: self.window_t.clone(),
            regions: OnceLock::new(),
            clearance: OnceLock::new(),
            coarse: OnceLock::new(),
            last_update: self.last_update,
        }
    }
}

/// Finds the floor height from scene points: the most populated 2 cm height bin among points that
/// face up (normal y > 0.9; all points when no normals are given) within the lowest 1.5 m, counted
/// over an even sample of at most 200,000 points. Without
/// normals, a bin up to 0.3 m higher with at least half the count wins (the top of a floor slab,
/// not its underside). `None` for no finite points.
pub fn detect_floor(positions: &[Vec3], normals: Option<&[Vec3]>) -> Option<f32> {
    let scan = Scan::of(positions, normals);
    floor_from_scan(positions, normals, &scan)
}

/// At most this many points (an even stride through them) are used to find the floor.
const FLOOR_SAMPLE: usize = 200_000;

/// What one pass over the points finds: the floor-plane extent and the lowest heights (the heights
/// from the floor sample only).
struct Scan {
    min: Vec2,
    max: Vec2,
    /// Lowest finite height, and lowest among points facing up, in the floor sample.
    lowest: f32,
    lowest_up: f32,
    stride: usize,
}

impl Scan {
    fn of(positions: &[Vec3], normals: Option<&[Vec3]>) -> Self {
        // f32::min and max skip NaNs by themselves; infinities need the slower filtered pass.
        let (mut min, mut max) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        for p in positions {
            min = min.min(Vec2::new(p.x, p.z));
            max = max.max(Vec2::new(p.x, p.z));
        }
        if !(min.is_finite() && max.is_finite()) {
            (min, max) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
            for p in positions.iter().filter(|p| p.is_finite()) {
                min = min.min(Vec2::new(p.x, p.z));
                max = max.max(Vec2::new(p.x, p.z));
            }
        }
        let stride = positions.len().div_ceil(FLOOR_SAMPLE).max(1);
        let (mut lowest, mut lowest_up) = (f32::INFINITY, f32::INFINITY);
        for i in (0..positions.len()).step_by(stride) {
            let p = positions[i];
            if p.is_finite() {
                lowest = lowest.min(p.y);
                if normals.is_some_and(|n| n.get(i).is_some_and(|n| n.y > 0.9)) {
                    lowest_up = lowest_up.min(p.y);
                }
            }
        }
        Self { min, max, lowest, lowest_up, stride }
    }
}

fn floor_from_scan(positions: &[Vec3], normals: Option<&[Vec3]>, scan: &Scan) -> Option<f32> {
    const BIN: f32 = 0.02;
    const RANGE: f32 = 1.5;
    let use_up = normals.is_some() && scan.lowest_up.is_finite();
    let lowest = if use_up { scan.lowest_up } else { scan.lowest };
    if !lowest.is_finite() {
        return None;
    }
    let bins = (RANGE / BIN) as usize + 1;
    let mut count = vec![0u32; bins];
    let mut sum = vec![0.0f64; bins];
    let inv = 1.0 / BIN;
    // Branch-free: a point that does not count adds zero to bin 0.
    let mut add = |p: &Vec3, up: bool| {
        let b = (p.y - lowest) * inv; // non-finite points fail the range test
        let take = up & (b >= 0.0) & (b < bins as f32) & p.x.is_finite() & p.z.is_finite();
        let i = if take { b as usize } else { 0 };
        count[i] += take as u32;
        sum[i] += if take { p.y as f64 } else { 0.0 };
    };
    for i in (0..positions.len()).step_by(scan.stride) {
        match normals {
            Some(n) if use_up => add(&positions[i], n[i].y > 0.9),
            _ => add(&positions[i], true),
        }
    }
    let mut best = (0..bins).max_by_key(|&b| (count[b], std::cmp::Reverse(b)))?;
    if !use_up {
        let reach = (0.3 / BIN) as usize;
        for b in best + 1..(best + reach + 1).min(bins) {
            if count[b] * 2 >= count[best] {
                best = b;
            }
        }
    }
    // Mean height of the winning bin and its neighbours (a floor sampled exactly at a bin edge).
    let (lo, hi) = (best.saturating_sub(1), (best + 1).min(bins - 1));
    let (c, s) = (lo..=hi).fold((0u32, 0.0f64), |(c, s), b| (c + count[b], s + sum[b]));
    Some(if c > 0 { (s / c as f64) as f32 } else { lowest + best as f32 * BIN })
}

impl ObstacleMap {
    /// Builds the map from a scene point cloud (its normals help find the floor).
    pub fn from_scene_points(points: &ScenePoints, config: MapConfig) -> Result<Self, NavError> {
        Self::from_points(&points.positions, Some(&points.normals), config)
    }

    /// Builds the map from points (world space); `normals` (one per point) only help find the floor.
    pub fn from_points(positions: &[Vec3], normals: Option<&[Vec3]>, config: MapConfig) -> Result<Self, NavError> {
        let bad = |m: &str| Err(NavError::InvalidConfig(m.to_string()));
        if !(config.cell_size > 0.0 && config.cell_size.is_finite()) {
            return bad("the cell size must be positive");
        }
        if !(config.band_min < config.band_max && config.band_min.is_finite() && config.band_max.is_finite()) {
            return bad("the height band must be finite with min < max");
        }
        if !(config.point_weight > 0.0 && config.point_weight.is_finite()) {
            return bad("the point weight must be positive");
        }
        if config.smoothing == 0 || config.smoothing.is_multiple_of(2) {
            return bad("the smoothing kernel must be odd (1, 3, 5, ...)");
        }
        if normals.is_some_and(|n| n.len() != positions.len()) {
            return bad("normals must match the points one to one");
        }
        // One pass for the extent and the lowest heights, one for the floor, one for the counts.
        let scan =
            (config.bounds.is_none() || config.floor == FloorHeight::Detect).then(|| Scan::of(positions, normals));
        let floor = match config.floor {
            FloorHeight::At(y) if y.is_finite() => y,
            FloorHeight::At(_) => return bad("the floor height must be finite"),
            FloorHeight::Detect => {
                scan.as_ref().and_then(|s| floor_from_scan(positions, normals, s)).ok_or(NavError::NoPoints)?
            }
        };
        let [min, max] = match (config.bounds, &scan) {
            (Some(b), _) => b,
            (None, Some(s)) if s.min.is_finite() => [s.min, s.max],
            _ => return Err(NavError::NoPoints),
        };
        if !(min.is_finite() && max.is_finite() && min.x <= max.x && min.y <= max.y) {
            return bad("the map bounds must be finite with min <= max");
        }
        let width = (((max.x - min.x) / config.cell_size).floor() as usize + 1).max(1);
        let height = (((max.y - min.y) / config.cell_size).floor() as usize + 1).max(1);
        if width.saturating_mul(height) > 64_000_000 {
            return bad("the map would have more than 64 million cells");
        }
        let mut map = Self {
            config,
            origin: min,
            width,
            height,
            floor,
            raw: vec![0; width * height],
            smooth: vec![0.0; width * height],
            window: vec![0; width * height],
            window_t: vec![0; width * height],
            regions: OnceLock::new(),
            clearance: OnceLock::new(),
            coarse: OnceLock::new(),
            last_update: UpdateStats::default(),
        };
        let (lo, hi) = map.band();
        let inv = 1.0 / map.config.cell_size;
        let (ox, oz) = (map.origin.x, map.origin.y);
        for p in positions {
            // The same arithmetic as `counted_index`, inlined and branch-free (the points come in
            // no particular order); NaNs fail every comparison and `as` saturates.
            let (u, v) = ((p.x - ox) * inv, (p.z - oz) * inv);
            let (x, z) = (u as usize, v as usize);
            let take = (p.y > lo) & (p.y < hi) & (u >= 0.0) & (v >= 0.0) & (x < width) & (z < height);
            let i = if take { x + z * width } else { 0 };
            map.raw[i] += take as u32;
        }
        map.smooth_all();
        Ok(map)
    }

    /// The cell index a point counts in, if it is in the band and on the map.
    fn counted_index(&self, p: Vec3) -> Option<usize> {
        let (lo, hi) = self.band();
        if !(p.y > lo && p.y < hi) {
            return None;
        }
        let c = self.cell_of(Vec2::new(p.x, p.z))?;
        Some(self.index(c))
    }

    /// World heights between which points count.
    fn band(&self) -> (f32, f32) {
        (self.floor + self.config.band_min, self.floor + self.config.band_max)
    }

    fn smooth_all(&mut self) {
        let (w, h) = (self.width, self.height);
        let r = self.config.smoothing / 2;
        let norm = self.config.point_weight / (self.config.smoothing * self.config.smoothing) as f32;
        // Separable box sums with zero padding: rows, then columns.
        let mut rows = vec![0u64; w * h];
        for z in 0..h {
            let row = &self.raw[z * w..(z + 1) * w];
            let mut prefix = vec![0u64; w + 1];
            for x in 0..w {
                prefix[x + 1] = prefix[x] + row[x] as u64;
            }
            for x in 0..w {
                rows[z * w + x] = prefix[(x + r + 1).min(w)] - prefix[x.saturating_sub(r)];
            }
        }
        let mut prefix = vec![0u64; h + 1];
        for x in 0..w {
            for z in 0..h {
                prefix[z + 1] = prefix[z] + rows[z * w + x];
            }
            for z in 0..h {
                let sum = (prefix[(z + r + 1).min(h)] - prefix[z.saturating_sub(r)]) as u32;
                self.window[z * w + x] = sum;
                self.window_t[x * h + z] = sum;
                self.smooth[z * w + x] = sum as f32 * norm;
            }
        }
    }

    /// The settings the map was built with.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// World (x, z) of the corner of cell (0, 0).
    pub fn origin(&self) -> Vec2 {
        self.origin
    }

    /// Cells along X and along Z.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Cell side in metres.
    pub fn cell_size(&self) -> f32 {
        self.config.cell_size
    }

    /// The floor height the band was measured from.
    pub fn floor(&self) -> f32 {
        self.floor
    }

    /// World extent `[min, max]` as (x, z).
    pub fn extent(&self) -> [Vec2; 2] {
        let c = self.config.cell_size;
        [self.origin, self.origin + Vec2::new(self.width as f32 * c, self.height as f32 * c)]
    }

    /// Whether the cell lies on the map.
    pub fn contains_cell(&self, c: Cell) -> bool {
        c.x >= 0 && c.z >= 0 && (c.x as usize) < self.width && (c.z as usize) < self.height
    }

    /// The cell holding a floor position, or `None` off the map.
    pub fn cell_of(&self, p: Vec2) -> Option<Cell> {
        let u = (p - self.origin) * (1.0 / self.config.cell_size);
        if !(u.x >= 0.0 && u.y >= 0.0) {
            return None;
        }
        let c = Cell::new(u.x as i32, u.y as i32);
        self.contains_cell(c).then_some(c)
    }

    /// The cell a position falls in, even off the map.
    pub fn cell_of_unchecked(&self, p: Vec2) -> Cell {
        let u = (p - self.origin) * (1.0 / self.config.cell_size);
        Cell::new(u.x.floor() as i32, u.y.floor() as i32)
    }

    /// World (x, z) of a cell's centre.
    pub fn center_of(&self, c: Cell) -> Vec2 {
        self.origin + (Vec2::new(c.x as f32, c.z as f32) + Vec2::splat(0.5)) * self.config.cell_size
    }

    /// Flat index of an on-map cell.
    pub fn index(&self, c: Cell) -> usize {
        c.x as usize + c.z as usize * self.width
    }

    /// The cell of a flat index.
    pub fn cell_at(&self, index: usize) -> Cell {
        Cell::new((index % self.width) as i32, (index / self.width) as i32)
    }

    /// Raw point count of a cell (0 off the map).
    pub fn raw(&self, c: Cell) -> u32 {
        if self.contains_cell(c) { self.raw[self.index(c)] } else { 0 }
    }

    /// Smoothed value of a cell (0 off the map).
    pub fn smoothed(&self, c: Cell) -> f32 {
        if self.contains_cell(c) { self.smooth[self.index(c)] } else { 0.0 }
    }

    /// All raw counts, row by row (z major).
    pub fn raw_values(&self) -> &[u32] {
        &self.raw
    }

    /// Sum of the smoothed values of the cells on the Bresenham line from `a` to `b` (both on the
    /// map; exactly the cells of [`astar::Bresenham`]), computed exactly in integers. The paper's
    /// heuristic term, and its inner loop: lines along X walk rows, lines along Z walk a transposed
    /// copy, so memory is read in order.
    pub fn line_heat(&self, a: Cell, b: Cell) -> f32 {
        let norm = self.config.point_weight as f64 / (self.config.smoothing * self.config.smoothing) as f64;
        (self.line_window_sum(a, b) as f64 * norm) as f32
    }

    fn line_window_sum(&self, a: Cell, b: Cell) -> u64 {
        let (dx, dz) = ((b.x - a.x) as i64, (b.z - a.z) as i64);
        let x_major = dx.abs() >= dz.abs();
        let (values, n, d_minor, major_stride, minor_stride, start) = if x_major {
            let w = self.width as i64;
            (&self.window, dx.abs(), dz, dx.signum(), w, a.x as i64 + a.z as i64 * w)
        } else {
            let h = self.height as i64;
            (&self.window_t, dz.abs(), dx, dz.signum(), h, a.z as i64 + a.x as i64 * h)
        };
        let den = (2 * n).max(1);
        // Count the minor coordinate's steps in its own direction so that the update is branch-free
        // (a line's carries are as unpredictable as its slope).
        // (For a falling minor coordinate, num' = den - 1 - num turns "num < 0" into "num' >= den".)
        let (inc, minor_stride, num) =
            if d_minor >= 0 { (2 * d_minor, minor_stride, n) } else { (-2 * d_minor, -minor_stride, n - 1) };
        walk_line(values, start, n as usize + 1, major_stride, minor_stride, num, inc, den)
    }

    /// All smoothed values, row by row (z major).
    pub fn smoothed_values(&self) -> &[f32] {
        &self.smooth
    }

    /// Whether a cell is an obstacle (raw count at least `min_points`). Off-map cells are obstacles.
    pub fn is_occupied(&self, c: Cell) -> bool {
        !self.contains_cell(c) || self.raw[self.index(c)] >= self.config.min_points
    }

    /// Whether a cell is on the map and not an obstacle.
    pub fn is_free(&self, c: Cell) -> bool {
        !self.is_occupied(c)
    }

    fn occupied_index(&self, i: usize) -> bool {
        self.raw[i] >= self.config.min_points
    }

    /// What the last [`ObstacleMap::add_points`] / [`ObstacleMap::remove_points`] touched.
    pub fn last_update(&self) -> UpdateStats {
        self.last_update
    }

    /// Adds points (an object placed or moved in); returns the cells whose counts changed.
    pub fn add_points(&mut self, points: &[Vec3]) -> Option<CellRect> {
        self.change_points(points, true)
    }

    /// Removes points added before (an object taken away or moved out). Counts never go below zero.
    pub fn remove_points(&mut self, points: &[Vec3]) -> Option<CellRect> {
        self.change_points(points, false)
    }

    /// Moves an object's points: removes `old`, adds `new`, re-smoothing only around them.
    pub fn move_points(&mut self, old: &[Vec3], new: &[Vec3]) -> Option<CellRect> {
        let a = self.change_points(old, false);
        let stats = self.last_update;
        let b = self.change_points(new, true);
        self.last_update.raw_cells += stats.raw_cells;
        self.last_update.smoothed_cells += stats.smoothed_cells;
        match (a, b) {
            (Some(a), Some(b)) => Some(CellRect {
                min: Cell::new(a.min.x.min(b.min.x), a.min.z.min(b.min.z)),
                max: Cell::new(a.max.x.max(b.max.x), a.max.z.max(b.max.z)),
            }),
            (a, b) => a.or(b),
        }
    }

    fn change_points(&mut self, points: &[Vec3], add: bool) -> Option<CellRect> {
        let mut changed: Vec<usize> = Vec::new();
        let mut rect: Option<CellRect> = None;
        for p in points {
            let Some(i) = self.counted_index(*p) else { continue };
            if add {
                self.raw[i] += 1;
            } else if self.raw[i] > 0 {
                self.raw[i] -= 1;
            } else {
                continue;
            }
            changed.push(i);
            let c = self.cell_at(i);
            rect = Some(match rect {
                None => CellRect { min: c, max: c },
                Some(r) => CellRect {
                    min: Cell::new(r.min.x.min(c.x), r.min.z.min(c.z)),
                    max: Cell::new(r.max.x.max(c.x), r.max.z.max(c.z)),
                },
            });
        }
        changed.sort_unstable();
        changed.dedup();
        let smoothed = rect.map_or(0, |r| self.resmooth(r));
        self.last_update = UpdateStats { raw_cells: changed.len(), smoothed_cells: smoothed };
        if rect.is_some() {
            self.regions = OnceLock::new();
            self.clearance = OnceLock::new();
            self.coarse = OnceLock::new();
        }
        rect
    }

    /// Recomputes the smoothed values that depend on the cells of `rect`.
    fn resmooth(&mut self, rect: CellRect) -> usize {
        let r = (self.config.smoothing / 2) as i32;
        let norm = self.config.point_weight / (self.config.smoothing * self.config.smoothing) as f32;
        let (w, h) = (self.width as i32, self.height as i32);
        let (x0, x1) = ((rect.min.x - r).max(0), (rect.max.x + r).min(w - 1));
        let (z0, z1) = ((rect.min.z - r).max(0), (rect.max.z + r).min(h - 1));
        for z in z0..=z1 {
            for x in x0..=x1 {
                let mut sum = 0u64;
                for zz in (z - r).max(0)..=(z + r).min(h - 1) {
                    let row = zz as usize * self.width;
                    for xx in (x - r).max(0)..=(x + r).min(w - 1) {
                        sum += self.raw[row + xx as usize] as u64;
                    }
                }
                let (xi, zi) = (x as usize, z as usize);
                self.window[zi * self.width + xi] = sum as u32;
                self.window_t[xi * self.height + zi] = sum as u32;
                self.smooth[zi * self.width + xi] = sum as f32 * norm;
            }
        }
        ((x1 - x0 + 1) * (z1 - z0 + 1)) as usize
    }

    /// Connected regions of free cells (4-neighbour), one label per cell; `u32::MAX` on obstacles.
    pub fn regions(&self) -> &[u32] {
        &self.region_table().0
    }

    fn region_table(&self) -> &(Vec<u32>, Vec<usize>) {
        self.regions.get_or_init(|| {
            let mut label = vec![u32::MAX; self.raw.len()];
            let mut next = 0u32;
            let mut stack = Vec::new();
            for start in 0..self.raw.len() {
                if label[start] != u32::MAX || self.occupied_index(start) {
                    continue;
                }
                label[start] = next;
                stack.push(start);
                while let Some(i) = stack.pop() {
                    let (x, z) = (i % self.width, i / self.width);
                    let mut visit = |j: usize| {
                        if label[j] == u32::MAX && !self.occupied_index(j) {
                            label[j] = next;
                            stack.push(j);
                        }
                    };
                    if x > 0 {
                        visit(i - 1);
                    }
                    if x + 1 < self.width {
                        visit(i + 1);
                    }
                    if z > 0 {
                        visit(i - self.width);
                    }
                    if z + 1 < self.height {
                        visit(i + self.width);
                    }
                }
                next += 1;
            }
            let mut sizes = vec![0usize; next as usize];
            for &l in &label {
                if l != u32::MAX {
                    sizes[l as usize] += 1;
                }
            }
            (label, sizes)
        })
    }

    /// The free region of a cell (`None` for obstacles and off-map cells).
    pub fn region_of(&self, c: Cell) -> Option<u32> {
        if !self.contains_cell(c) {
            return None;
        }
        let r = self.regions()[self.index(c)];
        (r != u32::MAX).then_some(r)
    }

    /// Number of cells in a region.
    pub fn region_size(&self, region: u32) -> usize {
        self.region_table().1.get(region as usize).copied().unwrap_or(0)
    }

    /// The coarse graph of clusters, components and portals the planner's coarse pass searches
    /// ([`coarse`]); built on first use (with [`ObstacleMap::centre_distances`]) and after changes.
    pub fn coarse_graph(&self) -> &coarse::CoarseGraph {
        self.coarse.get_or_init(|| coarse::CoarseGraph::build(self))
    }

    /// Distance in cells from each cell's centre to the nearest obstacle cell's centre (exact
    /// Euclidean distance transform; infinite when the map has no obstacle).
    pub fn centre_distances(&self) -> &[f32] {
        self.clearance.get_or_init(|| {
            let blocked: Vec<bool> = (0..self.raw.len()).map(|i| self.occupied_index(i)).collect();
            distance_transform(&blocked, self.width, self.height).into_iter().map(f32::sqrt).collect()
        })
    }

    /// Exact distance (metres) from a floor position to the nearest obstacle cell (its square), up to
    /// `cap`; 0 inside an obstacle, `cap` when none is nearer. Off-map positions count as obstacles.
    pub fn clearance_at(&self, p: Vec2, cap: f32) -> f32 {
        self.segment_clearance(p, p, cap)
    }

    /// Exact distance (metres) from a straight piece to the nearest obstacle cell, up to `cap`.
    pub fn segment_clearance(&self, a: Vec2, b: Vec2, cap: f32) -> f32 {
        self.segment_clearance_until(a, b, cap, 0.0)
    }

    /// Whether a straight piece keeps at least `need` metres from every obstacle cell (it may
    /// stop looking at the first obstacle nearer than that).
    pub fn segment_keeps(&self, a: Vec2, b: Vec2, need: f32) -> bool {
        self.segment_clearance_until(a, b, need + 1e-4, need) >= need
    }

    /// [`ObstacleMap::segment_clearance`], which may return early with any value below `stop` as
    /// soon as it knows the clearance is below `stop`. Long pieces are searched in short sections,
    /// each only where the distance transform says an obstacle can be near.
    fn segment_clearance_until(&self, a: Vec2, b: Vec2, cap: f32, stop: f32) -> f32 {
        let cs = self.config.cell_size;
        if self.cell_of(a).is_none() || self.cell_of(b).is_none() {
            return 0.0;
        }
        let d = self.centre_distances();
        // Lower and upper bounds of the exact clearance at a point, from its cell's centre distance.
        let centre = |p: Vec2| self.cell_of(p).map_or(0.0, |c| d[self.index(c)]);
        let mut best = cap;
        // Off-map space counts as an obstacle too (its distance is least at an end).
        let [emin, emax] = self.extent();
        for p in [a, b] {
            best = best.min((p.x - emin.x).min(emax.x - p.x).min(p.y - emin.y).min(emax.y - p.y).max(0.0));
        }
        let length = (b - a).length();
        let section = (best.max(2.0 * cs)).min(1.0);
        let sections = ((length / section).ceil() as usize).max(1);
        let half = 0.5 * cs;
        for k in 0..sections {
            if best < stop {
                return best;
            }
            let (pa, pb) =
                (a + (b - a) * (k as f32 / sections as f32), a + (b - a) * ((k + 1) as f32 / sections as f32));
            let (da, db) = (centre(pa), centre(pb));
            // Every point of the section is within half its length of an end, and each end is at
            // least (centre distance - half a diagonal) from any obstacle: far sections need no search.
            let lower = (da.min(db) - std::f32::consts::FRAC_1_SQRT_2) * cs - 0.5 * (pb - pa).length();
            if lower >= best {
                continue;
            }
            // Some obstacle lies within (centre distance + half a diagonal) of each end.
            let radius = ((da.min(db) + 0.75) * cs).min(best);
            let lo = self.cell_of_unchecked(pa.min(pb) - Vec2::splat(radius));
            let hi = self.cell_of_unchecked(pa.max(pb) + Vec2::splat(radius));
            let (dir, len2) = (pb - pa, (pb - pa).length_squared());
            for z in lo.z.max(0)..=hi.z.min(self.height as i32 - 1) {
                let row = z as usize * self.width;
                for x in lo.x.max(0)..=hi.x.min(self.width as i32 - 1) {
                    if self.raw[row + x as usize] < self.config.min_points {
                        continue;
                    }
                    let min = self.origin + Vec2::new(x as f32, z as f32) * cs;
                    // Cheap rejection: the cell's centre is farther than best + half a diagonal.
                    let c = min + Vec2::splat(half);
                    let t = if len2 > 0.0 { ((c - pa).dot(dir) / len2).clamp(0.0, 1.0) } else { 0.0 };
                    if (pa + dir * t - c).length() - std::f32::consts::FRAC_1_SQRT_2 * cs >= best {
                        continue;
                    }
                    best = best.min(segment_box_distance(pa, pb, min, min + Vec2::splat(cs)));
                }
            }
        }
        best.max(0.0)
    }

    /// Whether a straight piece passes only through free cells (touching obstacle boundaries is
    /// allowed; entering an obstacle's interior is not).
    pub fn segment_is_clear(&self, a: Vec2, b: Vec2) -> bool {
        self.segment_keeps(a, b, 1e-5)
    }
}

/// Sums `count` values along a digital line: each step moves `major` and, when the error term
/// `num` (advanced by `inc`, kept in `[0, den)`) reaches `den`, also `minor`. Long lines are
/// walked as four interleaved quarters (each started from the closed form of the error term), so
/// that four independent dependency chains keep the CPU busy; the sum is the same.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn walk_line(values: &[u32], start: i64, count: usize, major: i64, minor: i64, num: i64, inc: i64, den: i64) -> u64 {
    // State after k steps: carries q = floor((num + k inc) / den).
    let state = |k: i64| {
        let t = num + k * inc;
        let q = t.div_euclid(den);
        (start + k * major + q * minor, t - q * den)
    };
    let step = |index: &mut i64, num: &mut i64| {
        *num += inc;
        let carry = ((*num >= den) as i64).wrapping_neg(); // all ones on a carry
        *num -= carry & den;
        *index += major + (carry & minor);
    };
    let mut sum = 0u64;
    let quarter = count / 4;
    let (mut done, mut index, mut n) = (0usize, start, num);
    if quarter >= 16 {
        let (mut i0, mut n0) = (start, num);
        let (mut i1, mut n1) = state(quarter as i64);
        let (mut i2, mut n2) = state(2 * quarter as i64);
        let (mut i3, mut n3) = state(3 * quarter as i64);
        let (mut s0, mut s1, mut s2, mut s3) = (0u64, 0u64, 0u64, 0u64);
        for _ in 0..quarter {
            s0 += values[i0 as usize] as u64;
            s1 += values[i1 as usize] as u64;
            s2 += values[i2 as usize] as u64;
            s3 += values[i3 as usize] as u64;
            step(&mut i0, &mut n0);
            step(&mut i1, &mut n1);
            step(&mut i2, &mut n2);
            step(&mut i3, &mut n3);
        }
        sum = s0 + s1 + s2 + s3;
        done = 4 * quarter;
        (index, n) = (i3, n3);
    }
    for _ in done..count {
        sum += values[index as usize] as u64;
        step(&mut index, &mut n);
    }
    sum
}

/// Distance between a segment and an axis-aligned box (0 when they meet).
pub fn segment_box_distance(a: Vec2, b: Vec2, min: Vec2, max: Vec2) -> f32 {
    let point_box = |p: Vec2| (min - p).max(p - max).max(Vec2::ZERO).length();
    if segment_meets_box(a, b, min, max) {
        return 0.0;
    }
    let point_segment = |p: Vec2| {
        let ab = b - a;
        let t = if ab.length_squared() > 0.0 { ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
        (a + ab * t - p).length()
    };
    let corners = [min, Vec2::new(max.x, min.y), max, Vec2::new(min.x, max.y)];
    let mut d = point_box(a).min(point_box(b));
    for c in corners {
        d = d.min(point_segment(c));
    }
    d
}

/// Whether a segment meets a closed box (slab test).
fn segment_meets_box(a: Vec2, b: Vec2, min: Vec2, max: Vec2) -> bool {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for k in 0..2 {
        let (o, dk, lo, hi) = (a[k], d[k], min[k], max[k]);
        if dk.abs() < 1e-12 {
            if o < lo || o > hi {
                return false;
            }
        } else {
            let (mut ta, mut tb) = ((lo - o) / dk, (hi - o) / dk);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Exact squared Euclidean distance transform (Felzenszwalb and Huttenlocher): for every cell, the
/// squared distance in cells to the nearest blocked cell centre (`f32::INFINITY` with none blocked).
pub fn distance_transform(blocked: &[bool], width: usize, height: usize) -> Vec<f32> {
    const INF: f64 = 1e30;
    let mut grid: Vec<f64> = blocked.iter().map(|&b| if b { 0.0 } else { INF }).collect();
    let n = width.max(height);
    let (mut f, mut out) = (vec![0.0f64; n], vec![0.0f64; n]);
    let (mut v, mut z) = (vec![0usize; n], vec![0.0f64; n + 1]);
    // Columns (along z), then rows (along x).
    for x in 0..width {
        for k in 0..height {
            f[k] = grid[k * width + x];
        }
        dt_1d(&f[..height], &mut out[..height], &mut v, &mut z);
        for k in 0..height {
            grid[k * width + x] = out[k];
        }
    }
    for row in 0..height {
        f[..width].copy_from_slice(&grid[row * width..(row + 1) * width]);
        dt_1d(&f[..width], &mut out[..width], &mut v, &mut z);
        grid[row * width..(row + 1) * width].copy_from_slice(&out[..width]);
    }
    grid.into_iter().map(|g| if g >= INF * 0.5 { f32::INFINITY } else { g as f32 }).collect()
}

/// One-dimensional squared distance transform by lower envelopes of parabolas.
fn dt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let qf = q as f64;
        let mut s;
        loop {
            let p = v[k] as f64;
            s = ((f[q] + qf * qf) - (f[v[k]] + p * p)) / (2.0 * qf - 2.0 * p);
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                break;
            }
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate().take(n) {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let diff = q as f64 - v[k] as f64;
        *dq = diff * diff + f[v[k]];
    }
}

/// Where a grasp may stand: free cells of the map, and when built [`StandingFloor::reachable_from`]
/// a place, only those of that place's free region (a stance behind a wall, or in a pocket the
/// character cannot walk into, is no stance).
pub struct StandingFloor<'a> {
    map: &'a ObstacleMap,
    region: Option<u32>,
}

impl<'a> StandingFloor<'a> {
    /// Any free cell of the map.
    pub fn anywhere(map: &'a ObstacleMap) -> Self {
        Self { map, region: None }
    }

    /// The free cells a character at `here` can walk to (`here` snapped to free floor first, as a
    /// route's start is); any free cell when `here` has no free floor near it.
    pub fn reachable_from(map: &'a ObstacleMap, here: Vec2) -> Self {
        let region = astar::snap_to_free(map, here, 1.0, 0).ok().and_then(|(_, cell, _)| map.region_of(cell));
        Self { map, region }
    }
}

impl crate::grasp::StandingArea for StandingFloor<'_> {
    fn can_stand(&self, pelvis_xz: Vec2) -> bool {
        self.map
            .cell_of(pelvis_xz)
            .is_some_and(|c| self.map.is_free(c) && (self.region.is_none() || self.map.region_of(c) == self.region))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn column(x: f32, z: f32, y0: f32, y1: f32, n: usize) -> Vec<Vec3> {
        (0..n).map(|i| Vec3::new(x, y0 + (y1 - y0) * (i as f32 + 0.5) / n as f32, z)).collect()
    }

    fn floor_points(size: f32, y: f32) -> (Vec<Vec3>, Vec<Vec3>) {
        let mut p = Vec::new();
        let steps = (size / 0.05) as i32;
        for i in 0..steps {
            for j in 0..steps {
                p.push(Vec3::new(i as f32 * 0.05 + 0.025, y, j as f32 * 0.05 + 0.025));
            }
        }
        let n = vec![Vec3::Y; p.len()];
        (p, n)
    }

    #[test]
    fn the_floor_is_detected_not_assumed() {
        let (mut p, mut n) = floor_points(4.0, 1.3);
        // A table top above it, with upward normals too, and the slab's underside facing down.
        let (t, tn) = floor_points(1.0, 2.05);
        p.extend(t);
        n.extend(tn);
        let (u, _) = floor_points(4.0, 1.2);
        n.extend(vec![Vec3::NEG_Y; u.len()]);
        p.extend(u);
        let floor = detect_floor(&p, Some(&n)).unwrap();
        assert!((floor - 1.3).abs() < 0.011, "{floor}");
        // Without normals, the slab's top wins over its underside.
        let floor = detect_floor(&p, None).unwrap();
        assert!((floor - 1.3).abs() < 0.011, "{floor}");
        assert_eq!(detect_floor(&[], None), None);
    }

    #[test]
    fn the_band_is_relative_to_the_floor_and_smoothing_is_a_5x5_mean() {
        let (mut p, mut n) = floor_points(3.0, 1.0);
        // An obstacle column in cell (15, 15) (x, z = 1.55) within the band, 25 points.
        p.extend(column(1.55, 1.55, 1.25, 2.95, 25));
        // Points below floor+0.2 and above floor+2.0 do not count.
        p.extend(column(0.55, 0.55, 1.0, 1.19, 10));
        p.extend(column(0.55, 0.55, 3.01, 3.5, 10));
        n.extend(vec![Vec3::ZERO; 45]);
        let map =
            ObstacleMap::from_points(&p, Some(&n), MapConfig { point_weight: 1.0, ..Default::default() }).unwrap();
        assert!((map.floor() - 1.0).abs() < 0.011);
        assert_eq!(map.raw(Cell::new(15, 15)), 25);
        assert_eq!(map.raw(Cell::new(5, 5)), 0);
        assert!(map.is_occupied(Cell::new(15, 15)) && map.is_free(Cell::new(14, 15)));
        for (dx, dz, v) in [(0, 0, 1.0), (2, 2, 1.0), (-2, 1, 1.0), (3, 0, 0.0), (0, -3, 0.0)] {
            assert!((map.smoothed(Cell::new(15 + dx, 15 + dz)) - v).abs() < 1e-6, "{dx} {dz}");
        }
    }

    #[test]
    fn incremental_updates_match_a_rebuild_and_stay_local() {
        let (mut p, n0) = floor_points(6.0, 0.0);
        let mut n = n0;
        let a = column(2.05, 2.05, 0.3, 1.5, 40);
        let b = column(4.05, 3.05, 0.3, 1.5, 40);
        p.extend(a.iter().copied());
        n.extend(vec![Vec3::ZERO; a.len()]);
        let config = MapConfig { floor: FloorHeight::At(0.0), ..Default::default() };
        let mut map = ObstacleMap::from_points(&p, Some(&n), config.clone()).unwrap();
        map.move_points(&a, &b);
        let stats = map.last_update();
        assert_eq!(stats.raw_cells, 2);
        assert!(stats.smoothed_cells <= 50, "{stats:?}");
        let mut q: Vec<Vec3> = p[..p.len() - a.len()].to_vec();
        q.extend(b.iter().copied());
        let rebuilt = ObstacleMap::from_points(
            &q,
            None,
            MapConfig { bounds: Some([map.origin(), map.extent()[1] - Vec2::splat(0.05)]), ..config },
        )
        .unwrap();
        assert_eq!(rebuilt.size(), map.size());
        assert_eq!(rebuilt.raw_values(), map.raw_values());
        for (x, y) in rebuilt.smoothed_values().iter().zip(map.smoothed_values()) {
            assert!((x - y).abs() < 1e-6);
        }
    }

    #[test]
    fn line_heat_sums_the_smoothed_cells_of_the_bresenham_line_also_after_updates() {
        // 16 m across: lines long enough to be walked in interleaved quarters.
        let (mut p, _) = floor_points(16.0, 0.0);
        for k in 0..40 {
            p.extend(column(0.35 + k as f32 * 0.39, 0.15 + (k * 7 % 41) as f32 * 0.38, 0.3, 1.5, 3 + k));
        }
        let mut map =
            ObstacleMap::from_points(&p, None, MapConfig { floor: FloorHeight::At(0.0), ..Default::default() })
                .unwrap();
        let check = |map: &ObstacleMap| {
            let (w, h) = map.size();
            let lines = [
                (0, 0, w - 1, h - 1),
                (w - 1, 0, 0, h - 1),
                (5, 130, 153, 2),
                (10, 10, 10, 10),
                (3, 158, 4, 0),
                (150, 1, 2, 3),
                (7, 0, 159, 70),
                (159, 100, 0, 101),
                (80, 159, 81, 0),
            ];
            for (ax, az, bx, bz) in lines {
                let (a, b) = (Cell::new(ax as i32, az), Cell::new(bx as i32, bz as i32));
                let slow: f32 = astar::bresenham(a, b).iter().map(|c| map.smoothed(*c)).sum();
                let fast = map.line_heat(a, b);
                assert!((fast - slow).abs() <= 1e-4 * slow.max(1.0), "{a:?} -> {b:?}: {fast} vs {slow}");
            }
        };
        check(&map);
        map.add_points(&column(8.05, 6.05, 0.3, 1.5, 50));
        check(&map);
    }

    #[test]
    fn distance_transform_is_exact() {
        let (w, h) = (9, 7);
        let mut blocked = vec![false; w * h];
        blocked[3 + 2 * w] = true;
        blocked[8 + 6 * w] = true;
        let d = distance_transform(&blocked, w, h);
        for z in 0..h {
            for x in 0..w {
                let brute = [(3, 2), (8, 6)]
                    .iter()
                    .map(|&(bx, bz)| ((x as i32 - bx).pow(2) + (z as i32 - bz).pow(2)) as f32)
                    .fold(f32::INFINITY, f32::min);
                assert_eq!(d[x + z * w], brute, "{x} {z}");
            }
        }
        assert!(distance_transform(&[false; 4], 2, 2).iter().all(|v| v.is_infinite()));
    }

    #[test]
    fn a_grasp_stands_only_on_free_floor_the_character_can_walk_to() {
        use crate::grasp::StandingArea;
        // A wall along x = 1.5 splits a 3 m floor into two rooms.
        let (mut p, _) = floor_points(3.0, 0.0);
        for k in 0..60 {
            p.extend(column(1.525, k as f32 * 0.05 + 0.025, 0.3, 1.5, 5));
        }
        let config = MapConfig {
            floor: FloorHeight::At(0.0),
            bounds: Some([Vec2::ZERO, Vec2::splat(2.99)]),
            ..Default::default()
        };
        let map = ObstacleMap::from_points(&p, None, config).unwrap();
        let here = StandingFloor::reachable_from(&map, Vec2::new(0.5, 1.0));
        assert!(here.can_stand(Vec2::new(1.2, 2.0)), "same room");
        assert!(!here.can_stand(Vec2::new(2.0, 2.0)), "behind the wall");
        assert!(!here.can_stand(Vec2::new(1.52, 2.0)), "inside the wall");
        assert!(!here.can_stand(Vec2::new(-0.3, 1.0)), "off the map");
        let anywhere = StandingFloor::anywhere(&map);
        assert!(anywhere.can_stand(Vec2::new(2.0, 2.0)) && !anywhere.can_stand(Vec2::new(1.52, 2.0)));
    }

    #[test]
    fn segment_clearance_is_exact() {
        let (mut p, _) = floor_points(3.0, 0.0);
        p.extend(column(1.55, 1.55, 0.3, 1.5, 5));
        let config = MapConfig {
            floor: FloorHeight::At(0.0),
            bounds: Some([Vec2::ZERO, Vec2::splat(2.99)]),
            ..Default::default()
        };
        let map = ObstacleMap::from_points(&p, None, config).unwrap();
        // The obstacle square is x, z in [1.5, 1.6].
        let c = map.segment_clearance(Vec2::new(1.0, 1.55), Vec2::new(1.2, 1.55), 5.0);
        assert!((c - 0.3).abs() < 1e-5, "{c}");
        let c = map.segment_clearance(Vec2::new(1.0, 1.0), Vec2::new(2.0, 2.0), 5.0);
        assert_eq!(c, 0.0);
        assert!(!map.segment_is_clear(Vec2::new(1.0, 1.0), Vec2::new(2.0, 2.0)));
        assert!(map.segment_is_clear(Vec2::new(1.0, 1.0), Vec2::new(1.0, 2.0)));
        let c = map.clearance_at(Vec2::new(1.8, 1.9), 5.0);
        assert!((c - (0.2f32 * 0.2 + 0.3 * 0.3).sqrt()).abs() < 1e-5, "{c}");
    }
}
