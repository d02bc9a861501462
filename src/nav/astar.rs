//! The paper's heuristic A* on an [`ObstacleMap`] (with the `pathfinding` crate's A*), the
//! Bresenham line it sums along, and deterministic snapping of blocked key points.
//!
//! Costs, in cell units:
//!
//! - step: `smoothed(entered cell) + length_cost * step length` (1 for a side step, sqrt 2 for a
//!   diagonal), so that free space is not free;
//! - heuristic [`Heuristic::Hosig`]: `distance_weight * |n - goal| + line_weight * sum of smoothed
//!   values on the Bresenham line from n to the goal (both ends included) + occupied_penalty if n is
//!   an obstacle`. The authors' code uses 7.5, 1 and 1e6; so do the defaults.
//! - [`Heuristic::Euclidean`]: plain A* (step = length, heuristic = Euclidean distance), the
//!   baseline the benchmark compares against.
//!
//! Obstacle cells are never entered unless [`PlannerConfig::allow_occupied`] (then they cost the
//! penalty, as in the authors' code). With 8 neighbours a diagonal step may not cut the corner of an
//! obstacle. Costs are fixed-point integers, so planning is deterministic.

use bevy::math::Vec2;

use super::{Cell, NavError, ObstacleMap};

/// Which cells are neighbours.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Neighbours {
    /// Left, right, front, back (the paper's).
    #[default]
    Four,
    /// Also the diagonals (never across an obstacle's corner).
    Eight,
}

/// Which search to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Heuristic {
    /// The paper's: smoothed step costs, Euclidean + Bresenham line-sum heuristic.
    #[default]
    Hosig,
    /// Plain A*: length only, Euclidean heuristic (shortest path, hugs obstacles).
    Euclidean,
}

/// Planner settings. The defaults are the authors' weights.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannerConfig {
    /// Which cells a step may reach (by default the paper's four).
    pub neighbours: Neighbours,
    /// The paper's search or plain A*.
    pub heuristic: Heuristic,
    /// `w`, weight of the Euclidean term (cells); authors: 7.5.
    pub distance_weight: f32,
    /// `lambda`, weight of the line sum; authors: 1 (their line sum is unweighted).
    pub line_weight: f32,
    /// Cost per cell of length, added to every step.
    pub length_cost: f32,
    /// Added to the heuristic of an obstacle cell; authors: 1e6.
    pub occupied_penalty: f32,
    /// Let the search enter obstacle cells (at the penalty) instead of never entering them.
    pub allow_occupied: bool,
    /// How far a key point inside an obstacle may be moved to a free cell (metres).
    pub snap_radius: f32,
    /// Run the coarse pass first ([`super::coarse`]): find the doorways and gaps the route
    /// crosses on a graph of ~1 m clusters, then search from key cell to key cell, so the line
    /// heuristic never looks through walls. Ignored with `allow_occupied`.
    pub coarse: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            neighbours: Neighbours::Four,
            heuristic: Heuristic::Hosig,
            distance_weight: 7.5,
            line_weight: 1.0,
            length_cost: 1.0,
            occupied_penalty: 1e6,
            allow_occupied: false,
            snap_radius: 1.5,
            coarse: true,
        }
    }
}

impl PlannerConfig {
    /// Plain A* with a Euclidean heuristic and no coarse pass (the benchmark's baseline).
    pub fn plain() -> Self {
        Self { heuristic: Heuristic::Euclidean, coarse: false, ..Self::default() }
    }

    fn check(&self) -> Result<(), NavError> {
        let finite_non_negative = [self.distance_weight, self.line_weight, self.length_cost, self.occupied_penalty]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0);
        if !finite_non_negative || !(self.snap_radius >= 0.0 && self.snap_radius.is_finite()) {
            return Err(NavError::InvalidConfig("planner weights must be finite and non-negative".into()));
        }
        Ok(())
    }
}

/// Fixed-point scale of costs.
const SCALE: f64 = 1000.0;

fn fixed(v: f64) -> u64 {
    // Costs are never negative; `as` saturates (and takes NaN to 0).
    (v * SCALE + 0.5).min(1e18) as u64
}

/// The cells of a Bresenham line from `a` to `b`, both included.
///
/// For the major axis (the longer one; X on a tie) every cell is visited once, and the minor
/// coordinate is the exact line's rounded to the nearest cell, halves rounding up in absolute
/// coordinates; so the line from `b` to `a` visits exactly the same cells, in reverse.
#[derive(Clone, Debug)]
pub struct Bresenham {
    // Major and minor coordinates of the current cell.
    major: i64,
    minor: i64,
    major_step: i64,
    remaining: i64,
    // minor = base + floor(num / den), with num advanced by `inc` per step.
    num: i64,
    den: i64,
    inc: i64,
    x_major: bool,
}

impl Bresenham {
    /// The line from `a` to `b`, both included (a single cell when they are equal).
    pub fn new(a: Cell, b: Cell) -> Self {
        let (dx, dz) = ((b.x - a.x) as i64, (b.z - a.z) as i64);
        let x_major = dx.abs() >= dz.abs();
        let (major, minor, d_major, d_minor) =
            if x_major { (a.x as i64, a.z as i64, dx, dz) } else { (a.z as i64, a.x as i64, dz, dx) };
        let n = d_major.abs();
        // minor(k) = minor0 + floor((2 * d_minor * k + n) / (2 n)) for k = 0..=n.
        let den = (2 * n).max(1);
        let num = n;
        let q = num.div_euclid(den);
        Self {
            major,
            minor: minor + q,
            major_step: d_major.signum(),
            remaining: n + 1,
            num: num - q * den,
            den,
            inc: 2 * d_minor,
            x_major,
        }
    }
}

impl Iterator for Bresenham {
    type Item = Cell;

    fn next(&mut self) -> Option<Cell> {
        if self.remaining == 0 {
            return None;
        }
        self.remaining -= 1;
        let cell = if self.x_major {
            Cell::new(self.major as i32, self.minor as i32)
        } else {
            Cell::new(self.minor as i32, self.major as i32)
        };
        self.major += self.major_step;
        self.num += self.inc;
        // |inc| <= den, so one correction suffices.
        if self.num >= self.den {
            self.num -= self.den;
            self.minor += 1;
        } else if self.num < 0 {
            self.num += self.den;
            self.minor -= 1;
        }
        Some(cell)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.remaining as usize, Some(self.remaining as usize))
    }
}

/// The Bresenham line from `a` to `b` as a vector (see [`Bresenham`]).
pub fn bresenham(a: Cell, b: Cell) -> Vec<Cell> {
    Bresenham::new(a, b).collect()
}

/// A dense path of cells from start to goal.
#[derive(Clone, Debug, PartialEq)]
pub struct CellPath {
    /// The cells from start to goal, both included, each a neighbour of the one before.
    pub cells: Vec<Cell>,
    /// Nodes the fine search expanded (all its pieces together).
    pub expanded: usize,
    /// Total cost in the planner's units.
    pub cost: f64,
    /// The key cells the coarse pass chose, in order (empty without it, or when the start sees
    /// the goal or shares its cluster component); the path passes through each.
    pub via: Vec<Cell>,
    /// Nodes the coarse search expanded.
    pub coarse_expanded: usize,
}

/// Free regions smaller than this (cells) are pockets nobody can stand in; snapping avoids them.
pub const MIN_SNAP_REGION: usize = 50;

/// Moves a point inside an obstacle to the centre of the nearest free cell (by distance from the
/// point to the cell centre; ties broken by row, then column) within `radius`, preferring cells of
/// free regions of at least [`MIN_SNAP_REGION`] cells (a pocket between table legs is no place to
/// stand). Free points come back unchanged. Deterministic.
pub fn snap_to_free(map: &ObstacleMap, p: Vec2, radius: f32, index: usize) -> Result<(Vec2, Cell, f32), NavError> {
    snap_to_free_in(map, p, radius, index, None)
}

/// Like [`snap_to_free`], but when `region` is given, the nearest free cell of that region wins if
/// one lies within `radius` (a goal snaps to where the start can get to).
pub fn snap_to_free_in(
    map: &ObstacleMap,
    p: Vec2,
    radius: f32,
    index: usize,
    region: Option<u32>,
) -> Result<(Vec2, Cell, f32), NavError> {
    let [min, max] = map.extent();
    if !p.is_finite() {
        return Err(NavError::NonFinite(index));
    }
    let Some(cell) = map.cell_of(p) else {
        return Err(NavError::OutsideMap {
            index,
            x: p.x,
            z: p.y,
            min_x: min.x,
            max_x: max.x,
            min_z: min.y,
            max_z: max.y,
        });
    };
    if map.is_free(cell) {
        return Ok((p, cell, 0.0));
    }
    let cs = map.cell_size();
    let reach = (radius / cs).ceil() as i32 + 1;
    let mut candidates: Vec<(f32, Cell)> = Vec::new();
    for dz in -reach..=reach {
        for dx in -reach..=reach {
            let c = Cell::new(cell.x + dx, cell.z + dz);
            if !map.contains_cell(c) || map.is_occupied(c) {
                continue;
            }
            let d = (map.center_of(c) - p).length();
            if d <= radius {
                candidates.push((d, c));
            }
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1.z, a.1.x).cmp(&(b.1.z, b.1.x))));
    let in_region = |c: &Cell| region.is_some() && map.region_of(*c) == region;
    let roomy = |c: &Cell| map.region_of(*c).is_some_and(|r| map.region_size(r) >= MIN_SNAP_REGION);
    let best = candidates
        .iter()
        .find(|(_, c)| in_region(c))
        .or_else(|| candidates.iter().find(|(_, c)| roomy(c)))
        .or_else(|| candidates.first());
    match best {
        Some(&(d, c)) => Ok((map.center_of(c), c, d)),
        None => Err(NavError::NoFreeCell { index, x: p.x, z: p.y, radius }),
    }
}

/// Plans a dense cell path. Both cells must be on the map; the start may be an obstacle only when
/// `allow_occupied` is set (otherwise snap first). `None` when the goal cannot be reached.
///
/// With [`PlannerConfig::coarse`], the coarse pass picks key cells first (unless the start sees
/// the goal) and the search runs from key cell to key cell; the pieces are joined into one path.
pub fn plan_cells(
    map: &ObstacleMap,
    start: Cell,
    goal: Cell,
    config: &PlannerConfig,
) -> Result<Option<CellPath>, NavError> {
    config.check()?;
    if !map.contains_cell(start) || !map.contains_cell(goal) {
        return Ok(None);
    }
    if !config.allow_occupied && (map.is_occupied(start) || map.is_occupied(goal)) {
        return Ok(None);
    }
    if !config.coarse || config.allow_occupied {
        return Ok(search(map, start, goal, config));
    }
    let length_cost = if config.heuristic == Heuristic::Hosig { config.length_cost as f64 } else { 1.0 };
    let heat_weight = if config.heuristic == Heuristic::Hosig { 1.0 } else { 0.0 };
    let cost = super::coarse::CoarseCost { length_cost: length_cost.max(1e-3), heat_weight };
    // The coarse graph joins exactly the cells the map joins: no coarse route, no path.
    let Some(coarse) = map.coarse_graph().route(map, start, goal, cost) else { return Ok(None) };
    let mut path = CellPath { cells: vec![start], expanded: 0, cost: 0.0, via: Vec::new(), coarse_expanded: 0 };
    let mut from = start;
    for to in coarse.key_cells.iter().copied().chain([goal]) {
        let Some(piece) = search(map, from, to, config) else { return Ok(None) };
        path.cells.extend(piece.cells.into_iter().skip(1));
        path.expanded += piece.expanded;
        path.cost += piece.cost;
        from = to;
    }
    path.via = coarse.key_cells;
    path.coarse_expanded = coarse.expanded;
    Ok(Some(path))
}

/// One A* search from `start` to `goal` (checked by [`plan_cells`]).
fn search(map: &ObstacleMap, start: Cell, goal: Cell, config: &PlannerConfig) -> Option<CellPath> {
    let (w, h) = (map.size().0 as i32, map.size().1 as i32);
    let raw = map.raw_values();
    let smooth = map.smoothed_values();
    let min_points = map.config().min_points;
    let width = map.size().0;
    let idx = |c: Cell| c.x as usize + c.z as usize * width;
    let occupied = |c: Cell| raw[idx(c)] >= min_points;
    let hosig = config.heuristic == Heuristic::Hosig;
    let length_cost = if hosig { config.length_cost as f64 } else { 1.0 };
    let side = fixed(length_cost);
    let diagonal = fixed(length_cost * std::f64::consts::SQRT_2);
    let penalty = fixed(config.occupied_penalty as f64);
    let step_cost = |c: Cell, diag: bool| -> u64 {
        let base = if diag { diagonal } else { side };
        let mut cost = base;
        if hosig {
            cost += fixed(smooth[idx(c)] as f64);
        }
        if config.allow_occupied && occupied(c) {
            cost += penalty;
        }
        cost
    };
    // Per-thread scratch (memoised heuristic, closed cells), reset by bumping a generation instead
    // of clearing map-sized arrays on every query.
    SCRATCH.with_borrow_mut(|scratch| {
        let cells = raw.len();
        if scratch.generation.len() != cells || scratch.current == u32::MAX {
            *scratch = Scratch { generation: vec![0; cells], memo: vec![0; cells], closed: vec![0; cells], current: 0 };
        }
        scratch.current += 1;
        let Scratch { generation, memo, closed, current } = scratch;
        let current = *current;
        // Search nodes are flat cell indices (cheap to hash), turned back into cells at the end.
        let cell = |i: u32| Cell::new((i as usize % width) as i32, (i as usize / width) as i32);
        let mut heuristic = |&i: &u32| -> u64 {
            let i = i as usize;
            if generation[i] == current {
                return memo[i];
            }
            let c = cell(i as u32);
            let (dx, dz) = ((goal.x - c.x) as f64, (goal.z - c.z) as f64);
            let euclid = (dx * dx + dz * dz).sqrt();
            let v = if hosig {
                let line = map.line_heat(c, goal) as f64;
                let mut v = fixed(config.distance_weight as f64 * euclid + config.line_weight as f64 * line);
                if raw[i] >= min_points {
                    v += penalty;
                }
                v
            } else {
                fixed(euclid)
            };
            generation[i] = current;
            memo[i] = v;
            v
        };
        let mut expanded = 0usize;
        let eight = config.neighbours == Neighbours::Eight;
        let allow = config.allow_occupied;
        // Expanded cells are closed for good: with an inconsistent heuristic, re-opening them can
        // expand the same cells over and over; without it every cell is expanded at most once.
        let successors = |&i: &u32| {
            expanded += 1;
            closed[i as usize] = current;
            let c = cell(i);
            let mut out: [Option<(u32, u64)>; 8] = [None; 8];
            let inside = |n: Cell| n.x >= 0 && n.z >= 0 && n.x < w && n.z < h;
            let walkable = |n: Cell| inside(n) && (allow || !occupied(n));
            let open = |n: Cell| walkable(n) && closed[idx(n)] != current;
            for (k, (dx, dz)) in [(1, 0), (-1, 0), (0, 1), (0, -1)].into_iter().enumerate() {
                let n = Cell::new(c.x + dx, c.z + dz);
                if open(n) {
                    out[k] = Some((idx(n) as u32, step_cost(n, false)));
                }
            }
            if eight {
                for (k, (dx, dz)) in [(1, 1), (1, -1), (-1, 1), (-1, -1)].into_iter().enumerate() {
                    let n = Cell::new(c.x + dx, c.z + dz);
                    // Never across an obstacle's corner.
                    let corner_free = walkable(Cell::new(c.x + dx, c.z)) && walkable(Cell::new(c.x, c.z + dz));
                    if open(n) && corner_free {
                        out[4 + k] = Some((idx(n) as u32, step_cost(n, true)));
                    }
                }
            }
            out.into_iter().flatten()
        };
        let (start, goal_index) = (idx(start) as u32, idx(goal) as u32);
        let result = pathfinding::directed::astar::astar(&start, successors, &mut heuristic, |i| *i == goal_index);
        result.map(|(path, cost)| CellPath {
            cells: path.into_iter().map(cell).collect(),
            expanded,
            cost: cost as f64 / SCALE,
            via: Vec::new(),
            coarse_expanded: 0,
        })
    })
}

/// Map-sized working memory of [`plan_cells`], one per thread.
struct Scratch {
    generation: Vec<u32>,
    memo: Vec<u64>,
    closed: Vec<u32>,
    current: u32,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> =
        const { std::cell::RefCell::new(Scratch { generation: Vec::new(), memo: Vec::new(), closed: Vec::new(), current: 0 }) };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cells a line should visit: for each major coordinate, the exact minor coordinate rounded
    /// half up (computed with rationals, independently of the iterator).
    fn reference(a: Cell, b: Cell) -> Vec<Cell> {
        let (dx, dz) = ((b.x - a.x) as i64, (b.z - a.z) as i64);
        if dx == 0 && dz == 0 {
            return vec![a];
        }
        let mut out = Vec::new();
        if dx.abs() >= dz.abs() {
            let n = dx.abs();
            for k in 0..=n {
                let x = a.x as i64 + k * dx.signum();
                // z = a.z + dz * k / n, rounded half up: floor((2 (a.z n + dz k) + n) / (2 n)).
                let z = (2 * (a.z as i64 * n + dz * k) + n).div_euclid(2 * n);
                out.push(Cell::new(x as i32, z as i32));
            }
        } else {
            let n = dz.abs();
            for k in 0..=n {
                let z = a.z as i64 + k * dz.signum();
                let x = (2 * (a.x as i64 * n + dx * k) + n).div_euclid(2 * n);
                out.push(Cell::new(x as i32, z as i32));
            }
        }
        out
    }

    #[test]
    fn bresenham_visits_exactly_the_right_cells_in_every_octant_and_both_directions() {
        let a = Cell::new(3, -2);
        for dx in -9..=9 {
            for dz in -9..=9 {
                let b = Cell::new(a.x + dx, a.z + dz);
                let forward = bresenham(a, b);
                assert_eq!(forward, reference(a, b), "{a:?} -> {b:?}");
                let mut backward = bresenham(b, a);
                backward.reverse();
                assert_eq!(forward, backward, "{a:?} <-> {b:?}");
                // A line of cells: one per major step, neighbours 8-connected, ends included.
                assert_eq!(forward.len() as i32, dx.abs().max(dz.abs()) + 1);
                assert_eq!((forward[0], *forward.last().unwrap()), (a, b));
                for pair in forward.windows(2) {
                    assert!((pair[0].x - pair[1].x).abs() <= 1 && (pair[0].z - pair[1].z).abs() <= 1);
                }
            }
        }
        // Steep lines visit a cell in every row (the authors' x-stepping line skips rows).
        let steep = bresenham(Cell::new(0, 0), Cell::new(2, 7));
        assert_eq!(steep.len(), 8);
        assert_eq!(
            steep,
            vec![(0, 0), (0, 1), (1, 2), (1, 3), (1, 4), (1, 5), (2, 6), (2, 7)]
                .into_iter()
                .map(|(x, z)| Cell::new(x, z))
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn long_lines_match_the_reference() {
        for (a, b) in [((0, 0), (1000, 377)), ((-50, 20), (13, -901)), ((5, 5), (-700, 699))] {
            let (a, b) = (Cell::new(a.0, a.1), Cell::new(b.0, b.1));
            assert_eq!(bresenham(a, b), reference(a, b));
        }
    }
}
