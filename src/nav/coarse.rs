//! The coarse pass of route planning: which doorways and gaps a route goes through, found on a
//! graph derived from the obstacle map itself (so it works for any loaded level, not only for
//! generated scenes that come with room metadata).
//!
//! Why: the paper's heuristic sums the heat on the straight line from a node to the goal. When that
//! line crosses walls, every node behind them carries the walls' heat and the search floods whole
//! rooms before it finds the door (12-13 k expansions on a nine-room level). Between two points
//! that see each other the same heuristic leads the search almost straight there. So the coarse
//! pass finds the sequence of crossings a route takes and keeps, from them, the few key cells that
//! each see the next one; the fine search then runs from key cell to key cell.
//!
//! The graph (HPA*-style clustering): the map is cut into square clusters of about 1 m; the free
//! cells of each cluster fall into components (4-connected inside the cluster); where free cells of
//! two components face each other across a cluster border, each unbroken run of such pairs is a
//! *portal*, represented by its cell with the most clearance. Two components are joined exactly
//! when the fine grid joins them across that border, so the graph's connectivity is the map's.
//! A coarse search runs over portals (the cost of moving between two portals of one component is
//! their distance times one plus their mean heat, the fine step cost's shape), then the portal cells
//! are pulled tight: from each key cell, the farthest portal cell along the coarse route that a
//! straight piece reaches while keeping [`SIGHT_MARGIN`] from obstacles is the next key cell.

use bevy::math::Vec2;

use super::{Cell, ObstacleMap};

/// Side of a cluster in metres (rounded to whole cells, at least 4 of them).
pub const CLUSTER_SIDE: f32 = 1.0;

/// A straight piece between successive key cells keeps this far (metres) from obstacles, or as far
/// as its ends are if less; at 0.3 m it stays out of the 5 x 5 smoothing window's reach of most
/// obstacle cells, so the heuristic's line sum is small along it.
pub const SIGHT_MARGIN: f32 = 0.3;

const NONE: u32 = u32::MAX;

/// A crossing between two components of neighbouring clusters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Portal {
    /// The crossing's free cell with the most clearance (on either side of the border).
    pub cell: Cell,
    /// The components on the two sides.
    pub components: [u32; 2],
    /// Smoothed heat of `cell`.
    pub heat: f32,
}

/// The clusters, components and portals of an [`ObstacleMap`] (see the [module docs](self)).
/// Built lazily by [`ObstacleMap::coarse_graph`] and rebuilt after the map changes.
#[derive(Clone, Debug)]
pub struct CoarseGraph {
    /// Cluster side in cells.
    cluster: usize,
    width: usize,
    /// Component of every cell; `NONE` on obstacles.
    component: Vec<u32>,
    component_count: usize,
    portals: Vec<Portal>,
    /// Portals of component `c`: `portal_list[first[c]..first[c + 1]]`.
    first: Vec<u32>,
    portal_list: Vec<u32>,
}

/// How the coarse search weighs moving between portals: `length * (length_cost + heat_weight *
/// mean heat of the two ends)`, in cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoarseCost {
    /// Cost per cell of length (also scales the search's distance heuristic, so keep it positive).
    pub length_cost: f64,
    /// Weight of the two ends' mean smoothed heat (1 for the paper's search, 0 for plain A*).
    pub heat_weight: f64,
}

/// What the coarse pass found for one query.
#[derive(Clone, Debug, PartialEq)]
pub struct CoarseRoute {
    /// The portal cells of the coarse route, in order (neither end included).
    pub portals: Vec<Cell>,
    /// The key cells the fine search passes through (a subset of `portals`), in order.
    pub key_cells: Vec<Cell>,
    /// Nodes the coarse search expanded.
    pub expanded: usize,
}

impl CoarseGraph {
    /// Builds the graph of a map: one pass to label components, one over the cluster borders.
    pub fn build(map: &ObstacleMap) -> Self {
        let (w, h) = map.size();
        let cluster = ((CLUSTER_SIDE / map.cell_size()).round() as usize).clamp(4, 64);
        let (clusters_x, clusters_z) = (w.div_ceil(cluster), h.div_ceil(cluster));
        let mut component = vec![NONE; w * h];
        let mut count = 0u32;
        let mut stack: Vec<(usize, usize)> = Vec::new();
        for cz in 0..clusters_z {
            for cx in 0..clusters_x {
                let (x0, x1) = (cx * cluster, ((cx + 1) * cluster).min(w));
                let (z0, z1) = (cz * cluster, ((cz + 1) * cluster).min(h));
                for z in z0..z1 {
                    for x in x0..x1 {
                        let i = x + z * w;
                        if component[i] != NONE || map.occupied_index(i) {
                            continue;
                        }
                        component[i] = count;
                        stack.push((x, z));
                        while let Some((x, z)) = stack.pop() {
                            let mut visit = |x: usize, z: usize| {
                                let j = x + z * w;
                                if component[j] == NONE && !map.occupied_index(j) {
                                    component[j] = count;
                                    stack.push((x, z));
                                }
                            };
                            if x > x0 {
                                visit(x - 1, z);
                            }
                            if x + 1 < x1 {
                                visit(x + 1, z);
                            }
                            if z > z0 {
                                visit(x, z - 1);
                            }
                            if z + 1 < z1 {
                                visit(x, z + 1);
                            }
                        }
                        count += 1;
                    }
                }
            }
        }
        let distance = map.centre_distances();
        let smooth = map.smoothed_values();
        let mut portals = Vec::new();
        // A run of facing free pairs (a, b) across one border with the same two components.
        struct Run {
            components: [u32; 2],
            best: usize,
            best_distance: f32,
        }
        let flush = |run: &mut Option<Run>, portals: &mut Vec<Portal>| {
            if let Some(r) = run.take() {
                let cell = Cell::new((r.best % w) as i32, (r.best / w) as i32);
                portals.push(Portal { cell, components: r.components, heat: smooth[r.best] });
            }
        };
        let scan = |pairs: &mut dyn Iterator<Item = (usize, usize)>, portals: &mut Vec<Portal>| {
            let mut run: Option<Run> = None;
            for (a, b) in pairs {
                let (ca, cb) = (component[a], component[b]);
                if ca == NONE || cb == NONE {
                    flush(&mut run, portals);
                    continue;
                }
                // The pair's clearance is its worse cell's; its better cell represents it.
                let (cell, d) = if distance[b] > distance[a] { (b, distance[a]) } else { (a, distance[b]) };
                match &mut run {
                    Some(r) if r.components == [ca, cb] => {
                        if d > r.best_distance {
                            (r.best, r.best_distance) = (cell, d);
                        }
                    }
                    _ => {
                        flush(&mut run, portals);
                        run = Some(Run { components: [ca, cb], best: cell, best_distance: d });
                    }
                }
            }
            flush(&mut run, portals);
        };
        // Borders between clusters side by side along X, then along Z.
        for k in 1..clusters_x {
            let x = k * cluster;
            scan(&mut (0..h).map(|z| (x - 1 + z * w, x + z * w)), &mut portals);
        }
        for k in 1..clusters_z {
            let z = k * cluster;
            scan(&mut (0..w).map(|x| (x + (z - 1) * w, x + z * w)), &mut portals);
        }
        // Portals by component (counting sort).
        let components = count as usize;
        let mut first = vec![0u32; components + 1];
        for p in &portals {
            for c in p.components {
                first[c as usize + 1] += 1;
            }
        }
        for c in 0..components {
            first[c + 1] += first[c];
        }
        let mut fill = first.clone();
        let mut portal_list = vec![0u32; first[components] as usize];
        for (i, p) in portals.iter().enumerate() {
            for c in p.components {
                portal_list[fill[c as usize] as usize] = i as u32;
                fill[c as usize] += 1;
            }
        }
        Self { cluster, width: w, component, component_count: components, portals, first, portal_list }
    }

    /// Cluster side in cells.
    pub fn cluster_side(&self) -> usize {
        self.cluster
    }

    /// Number of free components over all clusters (ids `0..component_count`, as [`Self::component_of`] gives).
    pub fn component_count(&self) -> usize {
        self.component_count
    }

    /// Every portal of the graph.
    pub fn portals(&self) -> &[Portal] {
        &self.portals
    }

    /// The component of an on-map cell (`None` on obstacles and off the map).
    pub fn component_of(&self, c: Cell) -> Option<u32> {
        if c.x < 0 || c.z < 0 || c.x as usize >= self.width {
            return None;
        }
        let i = c.x as usize + c.z as usize * self.width;
        self.component.get(i).copied().filter(|&k| k != NONE)
    }

    fn portals_of(&self, component: u32) -> &[u32] {
        let c = component as usize;
        &self.portal_list[self.first[c] as usize..self.first[c + 1] as usize]
    }

    /// The coarse route from `start` to `goal` (free cells): the portal cells it crosses and the key
    /// cells the fine search should pass through. `None` when no route joins them.
    pub fn route(&self, map: &ObstacleMap, start: Cell, goal: Cell, cost: CoarseCost) -> Option<CoarseRoute> {
        let (cs, cg) = (self.component_of(start)?, self.component_of(goal)?);
        if cs == cg {
            return Some(CoarseRoute { portals: Vec::new(), key_cells: Vec::new(), expanded: 0 });
        }
        let count = self.portals.len() as u32;
        let (start_node, goal_node) = (count, count + 1);
        let cell_of = |n: u32| match n {
            n if n == start_node => start,
            n if n == goal_node => goal,
            n => self.portals[n as usize].cell,
        };
        let heat_of = |n: u32| match n {
            n if n < count => self.portals[n as usize].heat as f64,
            n => map.smoothed(cell_of(n)) as f64,
        };
        let distance = |a: Cell, b: Cell| {
            let (dx, dz) = ((a.x - b.x) as f64, (a.z - b.z) as f64);
            (dx * dx + dz * dz).sqrt()
        };
        let step = |a: u32, b: u32| {
            let length = distance(cell_of(a), cell_of(b));
            let c = length * (cost.length_cost + cost.heat_weight * 0.5 * (heat_of(a) + heat_of(b)));
            fixed(c)
        };
        let mut expanded = 0usize;
        let successors = |&n: &u32| {
            expanded += 1;
            let components = if n == start_node { [cs, cs] } else { self.portals[n as usize].components };
            let mut out: Vec<(u32, u64)> = Vec::new();
            for (k, &c) in components.iter().enumerate() {
                if k == 1 && c == components[0] {
                    continue;
                }
                if c == cg {
                    out.push((goal_node, step(n, goal_node)));
                }
                for &q in self.portals_of(c) {
                    if q != n {
                        out.push((q, step(n, q)));
                    }
                }
            }
            out
        };
        let heuristic = |&n: &u32| fixed(distance(cell_of(n), goal) * cost.length_cost);
        let (nodes, _) = pathfinding::directed::astar::astar(&start_node, successors, heuristic, |&n| n == goal_node)?;
        let portals: Vec<Cell> = nodes[1..nodes.len() - 1].iter().map(|&n| cell_of(n)).collect();
        let key_cells = pull_tight(map, start, &portals, goal);
        Some(CoarseRoute { portals, key_cells, expanded })
    }
}

fn fixed(v: f64) -> u64 {
    (v * 1000.0 + 0.5).min(1e18) as u64
}

/// From each key cell (the start first), the next key cell is the farthest cell of the sequence
/// `portals, goal` up to the first one it cannot see (a straight piece between the cell centres
/// that keeps [`SIGHT_MARGIN`], or the smaller clearance of its ends, less 5 cm); the next cell when
/// it sees none. Returns the key cells between the start and the goal.
fn pull_tight(map: &ObstacleMap, start: Cell, portals: &[Cell], goal: Cell) -> Vec<Cell> {
    let sequence: Vec<Cell> = std::iter::once(start).chain(portals.iter().copied()).chain([goal]).collect();
    let centre: Vec<Vec2> = sequence.iter().map(|c| map.center_of(*c)).collect();
    let clearance: Vec<f32> = centre.iter().map(|p| map.clearance_at(*p, SIGHT_MARGIN)).collect();
    let sees = |i: usize, j: usize| {
        let need = (clearance[i].min(clearance[j]) - 0.05).max(1e-4);
        map.segment_keeps(centre[i], centre[j], need)
    };
    let last = sequence.len() - 1;
    let mut keys = Vec::new();
    let mut i = 0;
    while i < last {
        let mut j = i + 1;
        while j < last && sees(i, j + 1) {
            j += 1;
        }
        if j < last {
            keys.push(sequence[j]);
        }
        i = j;
    }
    keys
}

#[cfg(test)]
mod tests {
    use bevy::math::Vec3;

    use super::*;
    use crate::nav::{FloorHeight, MapConfig};

    /// A map from rows of text: `#` is an obstacle cell, anything else free; row 0 is z = 0.
    pub(crate) fn map_from_rows(rows: &[&str]) -> ObstacleMap {
        let (w, h) = (rows[0].len(), rows.len());
        let mut points = Vec::new();
        for (z, row) in rows.iter().enumerate() {
            for (x, ch) in row.bytes().enumerate() {
                if ch == b'#' {
                    // A column of points, as a wall's samples (heat like a real wall's).
                    for k in 0..20 {
                        points.push(Vec3::new(x as f32 * 0.1 + 0.05, 0.3 + k as f32 * 0.08, z as f32 * 0.1 + 0.05));
                    }
                }
            }
        }
        let max = Vec2::new(w as f32 * 0.1 - 0.05, h as f32 * 0.1 - 0.05);
        let config = MapConfig { floor: FloorHeight::At(0.0), bounds: Some([Vec2::ZERO, max]), ..Default::default() };
        let map = ObstacleMap::from_points(&points, None, config).unwrap();
        assert_eq!(map.size(), (w, h));
        map
    }

    /// Two rooms side by side, 4 x 3 m each, a 1-cell wall between with a 0.9 m door near one end,
    /// and a closed 1 m box in the second room.
    fn two_rooms() -> ObstacleMap {
        let (w, h) = (81, 30);
        let mut rows: Vec<String> = Vec::new();
        for z in 0..h {
            let row: String = (0..w)
                .map(|x| {
                    let wall = x == 40 && !(3..12).contains(&z);
                    let box_edge =
                        (55..=65).contains(&x) && (10..=20).contains(&z) && (x == 55 || x == 65 || z == 10 || z == 20);
                    if wall || box_edge { '#' } else { '.' }
                })
                .collect();
            rows.push(row);
        }
        let refs: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        map_from_rows(&refs)
    }

    const COST: CoarseCost = CoarseCost { length_cost: 1.0, heat_weight: 1.0 };

    #[test]
    fn the_graph_joins_components_exactly_where_the_map_does() {
        let map = two_rooms();
        let graph = CoarseGraph::build(&map);
        assert_eq!(graph.cluster_side(), 10);
        let (w, h) = map.size();
        // Every pair of free cells: a coarse route exactly when they share a free region.
        let free: Vec<Cell> = (0..w * h).step_by(7).map(|i| map.cell_at(i)).filter(|c| map.is_free(*c)).collect();
        let mut inside_box = 0;
        for (k, a) in free.iter().enumerate() {
            let b = free[(k * 31 + 5) % free.len()];
            let same = map.region_of(*a) == map.region_of(b);
            assert_eq!(graph.route(&map, *a, b, COST).is_some(), same, "{a:?} -> {b:?}");
            inside_box += usize::from(!same);
        }
        assert!(inside_box > 0, "some pairs start or end inside the closed box");
        // Obstacles belong to no component.
        assert_eq!(graph.component_of(Cell::new(40, 20)), None);
        assert!(graph.component_of(Cell::new(39, 20)).is_some());
        assert_eq!(graph.component_of(Cell::new(-1, 0)), None);
    }

    #[test]
    fn a_route_between_rooms_goes_through_the_door_and_keys_see_each_other() {
        let map = two_rooms();
        let graph = CoarseGraph::build(&map);
        let (start, goal) = (Cell::new(10, 25), Cell::new(75, 25));
        let route = graph.route(&map, start, goal, COST).unwrap();
        assert!(route.expanded > 0);
        // Some portal lies in the doorway (the wall's x, z 3..12), and so does a key cell or the
        // piece between two key cells.
        assert!(route.portals.iter().any(|c| (39..=40).contains(&c.x) && (3..12).contains(&c.z)), "{route:?}");
        assert!(!route.key_cells.is_empty() && route.key_cells.len() <= route.portals.len());
        let mut chain = vec![start];
        chain.extend(&route.key_cells);
        chain.push(goal);
        for pair in chain.windows(2) {
            let (a, b) = (map.center_of(pair[0]), map.center_of(pair[1]));
            assert!(map.segment_is_clear(a, b), "{:?} -> {:?}", pair[0], pair[1]);
        }
        // Key cells are portal cells, in route order.
        let mut at = 0;
        for k in &route.key_cells {
            at += route.portals[at..].iter().position(|c| c == k).expect("a portal cell") + 1;
        }
        // Within one room, in sight: no key cells; in one component: nothing at all.
        let same_room = graph.route(&map, Cell::new(2, 2), Cell::new(35, 27), COST).unwrap();
        assert!(same_room.key_cells.is_empty() && !same_room.portals.is_empty());
        let same_cluster = graph.route(&map, Cell::new(1, 1), Cell::new(3, 2), COST).unwrap();
        assert_eq!(same_cluster, CoarseRoute { portals: vec![], key_cells: vec![], expanded: 0 });
    }

    #[test]
    fn heat_steers_the_coarse_route_to_the_roomier_gap() {
        // A wall across the map with two gaps: a narrow one (3 cells) on the direct line and a wide
        // one (9 cells) a little aside. With heat in the cost the route takes the wide one.
        let (w, h) = (60, 60);
        let rows: Vec<String> = (0..h)
            .map(|z| {
                (0..w)
                    .map(|x| {
                        let gap = (29..32).contains(&x) || (40..49).contains(&x);
                        if z == 30 && !gap { '#' } else { '.' }
                    })
                    .collect()
            })
            .collect();
        let refs: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        let map = map_from_rows(&refs);
        let graph = CoarseGraph::build(&map);
        let crossing = |cost: CoarseCost| {
            let route = graph.route(&map, Cell::new(30, 5), Cell::new(30, 55), cost).unwrap();
            route.portals.iter().find(|c| (29..=30).contains(&c.z)).map(|c| c.x).unwrap()
        };
        assert!((29..32).contains(&crossing(CoarseCost { length_cost: 1.0, heat_weight: 0.0 })));
        assert!((40..49).contains(&crossing(CoarseCost { length_cost: 1.0, heat_weight: 1.0 })));
    }
}
