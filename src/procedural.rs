//! Seeded apartment-like indoor levels for training and evaluation.
//!
//! [`generate_apartment`] lays out a rectangular apartment (9-15 m by 8-12 m unless configured),
//! splits it into 4-6 rooms by binary space partitioning, puts one doorway (0.8-1.0 m wide, with a
//! lintel) in every partition wall so that every room is reachable, and furnishes each room by kind
//! (living room, kitchen, bedroom, study, cluttered storage room, dining room) with pieces at real
//! sizes: tables, kitchen counters, shelves with boards at several heights, chairs, sofas, beds,
//! cabinets, wardrobes, plants, lamps, boxes. Some gaps are narrow on purpose (0.8-1.0 m between a
//! kitchen counter and the dining table, between storage shelf rows, every doorway). After each piece
//! a 5 cm raster check keeps every doorway and an open standing area of every room connected.
//! Finally small objects (bottle, cup, mouse, book, bowl, can) are put on the surfaces, and free
//! standing points (at least 0.4 m from any obstacle of the navigation map) are picked in every room.
//!
//! The same seed gives the same scene. Seeds below [`crate::scene::EVALUATION_SEED_START`] are for training data;
//! seeds from it on are for evaluation only ([`crate::scene::check_training_seed`]).
//!
//! [`Apartment::to_glb`] writes one node per piece (`structure:KIND`, `furniture:KIND:ID`,
//! `chair:ID`), one per small object (`object:KIND:ID`, movable), marker nodes `surface:ID`, and the
//! [`SceneMetadata`] in the root node's `extras`. [`Apartment::to_scene`] gives the same triangles as
//! loading that GLB.

use bevy::math::{Affine3A, Quat, Vec2, Vec3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::gltf_write::{GlbBuilder, Node, Primitive};
use crate::nav::{MapConfig, ObstacleMap};
use crate::scene::metadata::{self, Bounds, Chair, Door, ObjectPlacement, Room, Surface};
use crate::scene::objects::{Finish, object_mesh};
use crate::scene::points::{PointCloudConfig, sample_scene};
use crate::scene::shapes::{MeshData, cuboid, cylinder, lathe};
use crate::scene::{SceneError, SceneMetadata, TriangleScene, is_evaluation_seed};

/// Name of this generator in the metadata.
pub const GENERATOR: &str = "hosig-apartment-1";

/// What kind of apartment to generate. `None` fields are drawn from the seed.
#[derive(Clone, Debug, PartialEq)]
pub struct ApartmentConfig {
    /// Outer size along X and Z (metres).
    pub width: Option<f32>,
    /// Outer size along Z (metres); drawn from 8-12 m when `None` (the width from 9-15 m).
    pub depth: Option<f32>,
    /// Number of rooms (at least 2).
    pub rooms: Option<usize>,
    /// Height of the walls above the floor (metres).
    pub wall_height: f32,
    /// Thickness of every wall (metres).
    pub wall_thickness: f32,
    /// Height of each doorway's opening, up to the lintel (metres).
    pub door_height: f32,
    /// Clear doorway widths are drawn from this range.
    pub door_width: [f32; 2],
    /// World height of the floor surface.
    pub floor_height: f32,
    /// Small objects per room (storage rooms get twice as many).
    pub objects_per_room: [usize; 2],
    /// At most this many free standing points per room, at least 0.5 m apart (fewer when they do not fit).
    pub free_points_per_room: usize,
    /// Minimum distance of a free standing point to any obstacle cell.
    pub free_clearance: f32,
}

impl Default for ApartmentConfig {
    fn default() -> Self {
        Self {
            width: None,
            depth: None,
            rooms: None,
            wall_height: 2.6,
            wall_thickness: 0.1,
            door_height: 2.05,
            door_width: [0.8, 1.0],
            floor_height: 0.0,
            objects_per_room: [1, 3],
            free_points_per_room: 3,
            free_clearance: 0.4,
        }
    }
}

/// One node of the generated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    /// Node name (`structure:walls`, `furniture:table:furn_3`, `chair:chair_2`, `object:cup:obj_1`).
    pub name: String,
    /// Meshes in the part's own frame, by finish.
    pub meshes: Vec<(Finish, MeshData)>,
    /// Placement on the floor (y is relative to the floor).
    pub translation: Vec3,
    /// Rotation about +Y (radians).
    pub yaw: f32,
}

impl Part {
    /// Local-to-apartment transform (without the floor offset).
    pub fn transform(&self) -> Affine3A {
        Affine3A::from_rotation_translation(Quat::from_rotation_y(self.yaw), self.translation)
    }

    fn merged(&self) -> MeshData {
        let mut m = MeshData::default();
        for (_, mesh) in &self.meshes {
            m.append(mesh);
        }
        m
    }
}

/// A generated apartment: its nodes and what is known about them.
#[derive(Clone, Debug, PartialEq)]
pub struct Apartment {
    /// Every node: floor and walls, furniture and chairs, then the small objects.
    pub parts: Vec<Part>,
    /// Rooms, doors, surfaces, chairs, objects and free points, as written to the GLB root's `extras`.
    pub metadata: SceneMetadata,
}

// ---- small geometry -----------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq)]
struct Rect {
    min: Vec2,
    max: Vec2,
}

impl Rect {
    fn new(min: Vec2, max: Vec2) -> Self {
        Self { min, max }
    }
    fn centered(c: Vec2, size: Vec2) -> Self {
        Self { min: c - size * 0.5, max: c + size * 0.5 }
    }
    fn size(&self) -> Vec2 {
        self.max - self.min
    }
    fn center(&self) -> Vec2 {
        (self.min + self.max) * 0.5
    }
    fn area(&self) -> f32 {
        let s = self.size();
        s.x.max(0.0) * s.y.max(0.0)
    }
    fn overlaps(&self, o: &Rect, gap: f32) -> bool {
        self.min.x < o.max.x + gap
            && o.min.x < self.max.x + gap
            && self.min.y < o.max.y + gap
            && o.min.y < self.max.y + gap
    }
    fn inside(&self, o: &Rect) -> bool {
        self.min.x >= o.min.x - 1e-3
            && self.min.y >= o.min.y - 1e-3
            && self.max.x <= o.max.x + 1e-3
            && self.max.y <= o.max.y + 1e-3
    }
    fn shrunk(&self, m: f32) -> Rect {
        Rect { min: self.min + Vec2::splat(m), max: self.max - Vec2::splat(m) }
    }
    fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }
}

/// Rotation of a local floor vector by `yaw` about +Y (x, z).
fn rot(v: Vec2, yaw: f32) -> Vec2 {
    let (s, c) = yaw.sin_cos();
    // R_y(yaw) maps (x, z) to (x cos + z sin, -x sin + z cos).
    Vec2::new(v.x * c + v.y * s, -v.x * s + v.y * c)
}

fn snap(v: f32, step: f32) -> f32 {
    (v / step).round() * step
}

// ---- furniture and objects ----------------------------------------------------------------------

#[derive(Clone, Debug)]
struct LocalSurface {
    min: Vec2,
    max: Vec2,
    height: f32,
    clear: f32,
}

#[derive(Clone, Debug)]
struct LocalSeat {
    pos: Vec3,
    kind: &'static str,
}

/// A piece of furniture in its own frame: footprint centred at the origin, `size.x` along X and
/// `size.y` along Z, front facing +Z.
#[derive(Clone, Debug)]
struct Piece {
    kind: &'static str,
    size: Vec2,
    meshes: Vec<(Finish, MeshData)>,
    surfaces: Vec<LocalSurface>,
    seats: Vec<LocalSeat>,
}

impl Piece {
    fn new(kind: &'static str, size: Vec2) -> Self {
        Self { kind, size, meshes: Vec::new(), surfaces: Vec::new(), seats: Vec::new() }
    }
    fn add(&mut self, finish: Finish, mesh: MeshData) {
        if let Some((_, m)) = self.meshes.iter_mut().find(|(f, _)| *f == finish) {
            m.append(&mesh);
        } else {
            self.meshes.push((finish, mesh));
        }
    }
    fn boxed(&mut self, finish: Finish, min: [f32; 3], max: [f32; 3]) {
        self.add(finish, cuboid(Vec3::from_array(min), Vec3::from_array(max)));
    }
    fn surface(&mut self, min: Vec2, max: Vec2, height: f32, clear: f32) {
        self.surfaces.push(LocalSurface { min, max, height, clear });
    }
}

fn legs(p: &mut Piece, finish: Finish, w: f32, d: f32, h: f32, leg: f32, inset: f32) {
    for sx in [-1.0, 1.0] {
        for sz in [-1.0, 1.0] {
            let cx = sx * (w / 2.0 - inset - leg / 2.0);
            let cz = sz * (d / 2.0 - inset - leg / 2.0);
            p.boxed(finish, [cx - leg / 2.0, 0.0, cz - leg / 2.0], [cx + leg / 2.0, h, cz + leg / 2.0]);
        }
    }
}

fn table(kind: &'static str, w: f32, d: f32, h: f32, finish: Finish) -> Piece {
    let mut p = Piece::new(kind, Vec2::new(w, d));
    p.boxed(finish, [-w / 2.0, h - 0.04, -d / 2.0], [w / 2.0, h, d / 2.0]);
    legs(&mut p, finish, w, d, h - 0.04, 0.05, 0.04);
    p.surface(Vec2::new(-w / 2.0, -d / 2.0), Vec2::new(w / 2.0, d / 2.0), h, 1.0);
    p
}

fn desk(w: f32, d: f32) -> Piece {
    let mut p = table("desk", w, d, 0.74, Finish::Wood);
    // A drawer block under one end.
    p.boxed(Finish::White, [w / 2.0 - 0.42, 0.02, -d / 2.0 + 0.03], [w / 2.0 - 0.03, 0.69, d / 2.0 - 0.05]);
    p
}

fn coffee_table(w: f32, d: f32) -> Piece {
    let mut p = table("coffee_table", w, d, 0.42, Finish::DarkWood);
    p.boxed(Finish::DarkWood, [-w / 2.0 + 0.05, 0.12, -d / 2.0 + 0.05], [w / 2.0 - 0.05, 0.14, d / 2.0 - 0.05]);
    p
}

fn counter(len: f32) -> Piece {
    let d = 0.62;
    let mut p = Piece::new("counter", Vec2::new(len, d));
    p.boxed(Finish::White, [-len / 2.0, 0.0, -d / 2.0], [len / 2.0, 0.86, d / 2.0 - 0.03]);
    p.boxed(Finish::Counter, [-len / 2.0, 0.86, -d / 2.0], [len / 2.0, 0.9, d / 2.0]);
    p.surface(Vec2::new(-len / 2.0, -d / 2.0), Vec2::new(len / 2.0, d / 2.0), 0.9, 1.0);
    p
}

/// A shelf unit with `boards` boards from near the floor to the top, open at the front.
fn shelf(kind: &'static str, w: f32, d: f32, h: f32, boards: usize) -> Piece {
    let mut p = Piece::new(kind, Vec2::new(w, d));
    let t = 0.02;
    p.boxed(Finish::Wood, [-w / 2.0, 0.0, -d / 2.0], [-w / 2.0 + t, h, d / 2.0]);
    p.boxed(Finish::Wood, [w / 2.0 - t, 0.0, -d / 2.0], [w / 2.0, h, d / 2.0]);
    p.boxed(Finish::Wood, [-w / 2.0 + t, 0.0, -d / 2.0], [w / 2.0 - t, h, -d / 2.0 + 0.01]);
    let boards = boards.max(2);
    let tops: Vec<f32> = (0..boards).map(|i| 0.06 + (h - 0.06) * i as f32 / (boards - 1) as f32).collect();
    for (i, &top) in tops.iter().enumerate() {
        p.boxed(Finish::Wood, [-w / 2.0 + t, top - t, -d / 2.0 + 0.01], [w / 2.0 - t, top, d / 2.0]);
        let clear = if i + 1 < boards { tops[i + 1] - t - top } else { 0.4 };
        p.surface(Vec2::new(-w / 2.0 + t, -d / 2.0 + 0.01), Vec2::new(w / 2.0 - t, d / 2.0), top, clear);
    }
    p
}

fn cabinet(kind: &'static str, w: f32, d: f32, h: f32, finish: Finish) -> Piece {
    let mut p = Piece::new(kind, Vec2::new(w, d));
    p.boxed(finish, [-w / 2.0, 0.0, -d / 2.0], [w / 2.0, h - 0.03, d / 2.0 - 0.01]);
    p.boxed(Finish::DarkWood, [-w / 2.0, h - 0.03, -d / 2.0], [w / 2.0, h, d / 2.0]);
    p.surface(Vec2::new(-w / 2.0, -d / 2.0), Vec2::new(w / 2.0, d / 2.0), h, 1.0);
    p
}

fn wardrobe(w: f32) -> Piece {
    let d = 0.6;
    let mut p = Piece::new("wardrobe", Vec2::new(w, d));
    p.boxed(Finish::White, [-w / 2.0, 0.0, -d / 2.0], [w / 2.0, 2.0, d / 2.0]);
    p.boxed(Finish::Metal, [-0.03, 0.9, d / 2.0], [-0.01, 1.2, d / 2.0 + 0.02]);
    p.boxed(Finish::Metal, [0.01, 0.9, d / 2.0], [0.03, 1.2, d / 2.0 + 0.02]);
    p.size.y += 0.02;
    p
}

fn fridge() -> Piece {
    let mut p = Piece::new("fridge", Vec2::new(0.7, 0.7));
    p.boxed(Finish::Metal, [-0.35, 0.0, -0.35], [0.35, 1.85, 0.35]);
    p
}

fn bed(w: f32) -> Piece {
    let len = 2.05;
    let mut p = Piece::new("bed", Vec2::new(w, len));
    p.boxed(Finish::Wood, [-w / 2.0, 0.0, -len / 2.0], [w / 2.0, 0.3, len / 2.0]);
    p.boxed(Finish::White, [-w / 2.0 + 0.03, 0.3, -len / 2.0 + 0.06], [w / 2.0 - 0.03, 0.52, len / 2.0 - 0.03]);
    p.boxed(Finish::Wood, [-w / 2.0, 0.0, -len / 2.0], [w / 2.0, 1.0, -len / 2.0 + 0.06]);
    let pillows = if w > 1.2 { 2 } else { 1 };
    for k in 0..pillows {
        let pw = (w - 0.2) / pillows as f32;
        let x0 = -w / 2.0 + 0.1 + k as f32 * pw;
        p.boxed(Finish::Fabric, [x0 + 0.03, 0.52, -len / 2.0 + 0.1], [x0 + pw - 0.03, 0.62, -len / 2.0 + 0.5]);
    }
    p
}

fn sofa(w: f32) -> Piece {
    let d = 0.9;
    let mut p = Piece::new(if w > 1.2 { "sofa" } else { "armchair" }, Vec2::new(w, d));
    let arm = 0.15;
    p.boxed(Finish::Fabric, [-w / 2.0 + arm, 0.0, -d / 2.0 + 0.2], [w / 2.0 - arm, 0.42, d / 2.0]);
    p.boxed(Finish::Fabric, [-w / 2.0, 0.0, -d / 2.0], [w / 2.0, 0.85, -d / 2.0 + 0.2]);
    p.boxed(Finish::Fabric, [-w / 2.0, 0.0, -d / 2.0 + 0.2], [-w / 2.0 + arm, 0.62, d / 2.0]);
    p.boxed(Finish::Fabric, [w / 2.0 - arm, 0.0, -d / 2.0 + 0.2], [w / 2.0, 0.62, d / 2.0]);
    let inner = w - 2.0 * arm;
    let seats = if w > 1.6 {
        3
    } else if w > 1.2 {
        2
    } else {
        1
    };
    for k in 0..seats {
        let x = -inner / 2.0 + inner * (k as f32 + 0.5) / seats as f32;
        let kind = if seats == 1 { "armchair" } else { "sofa" };
        p.seats.push(LocalSeat { pos: Vec3::new(x, 0.42, (-d / 2.0 + 0.2 + d / 2.0) / 2.0), kind });
    }
    p
}

fn chair() -> Piece {
    let s = 0.44;
    let mut p = Piece::new("chair", Vec2::new(s, s));
    p.boxed(Finish::Wood, [-s / 2.0, 0.42, -s / 2.0], [s / 2.0, 0.46, s / 2.0]);
    legs(&mut p, Finish::Wood, s, s, 0.42, 0.035, 0.0);
    p.boxed(Finish::Wood, [-s / 2.0, 0.46, -s / 2.0], [s / 2.0, 0.9, -s / 2.0 + 0.03]);
    p.seats.push(LocalSeat { pos: Vec3::new(0.0, 0.46, 0.02), kind: "chair" });
    p
}

fn tv_stand(w: f32) -> Piece {
    let d = 0.42;
    let mut p = cabinet("tv_stand", w, d, 0.5, Finish::DarkWood);
    p.surfaces.clear();
    p.boxed(Finish::Plastic, [-0.2, 0.5, -0.12], [0.2, 0.52, 0.0]);
    p.boxed(Finish::Plastic, [-0.03, 0.52, -0.08], [0.03, 0.6, -0.04]);
    p.boxed(Finish::Plastic, [-0.55, 0.6, -0.09], [0.55, 1.22, -0.04]);
    p.surface(Vec2::new(-w / 2.0, 0.02), Vec2::new(w / 2.0, d / 2.0), 0.5, 1.0);
    p
}

fn storage_box(s: f32, stacked: bool) -> Piece {
    let mut p = Piece::new("box", Vec2::new(s, s));
    p.boxed(Finish::Cardboard, [-s / 2.0, 0.0, -s / 2.0], [s / 2.0, s, s / 2.0]);
    if stacked {
        let t = s * 0.8;
        p.boxed(Finish::Cardboard, [-t / 2.0, s, -t / 2.0], [t / 2.0, s + t, t / 2.0]);
    }
    p
}

fn floor_lamp() -> Piece {
    let mut p = Piece::new("lamp", Vec2::new(0.4, 0.4));
    p.add(Finish::Metal, cylinder(0.15, 0.0, 0.03, 16));
    p.add(Finish::Metal, cylinder(0.015, 0.03, 1.45, 8));
    p.add(Finish::White, lathe(&[(0.19, 1.35), (0.11, 1.62)], 16));
    p
}

fn plant() -> Piece {
    let mut p = Piece::new("plant", Vec2::new(0.56, 0.56));
    p.add(Finish::Terracotta, lathe(&[(0.12, 0.0), (0.17, 0.36)], 16));
    p.add(Finish::Leaves, lathe(&[(0.0, 0.3), (0.2, 0.45), (0.27, 0.7), (0.2, 0.95), (0.0, 1.05)], 12));
    p
}

// ---- layout --------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    South,
    North,
    West,
    East,
}

const SIDES: [Side; 4] = [Side::South, Side::North, Side::West, Side::East];

impl Side {
    /// Yaw that turns a piece's front (+Z) away from this wall into the room.
    fn yaw(self) -> f32 {
        use std::f32::consts::{FRAC_PI_2, PI};
        match self {
            Side::South => 0.0,
            Side::North => PI,
            Side::West => FRAC_PI_2,
            Side::East => -FRAC_PI_2,
        }
    }
    fn along_x(self) -> bool {
        matches!(self, Side::South | Side::North)
    }
}

#[derive(Clone, Debug)]
struct WallLine {
    /// True: the wall runs along X at z = coord.
    along_x: bool,
    coord: f32,
    from: f32,
    to: f32,
    doors: Vec<(f32, f32)>,
}

#[derive(Clone, Debug)]
struct RoomState {
    id: String,
    kind: &'static str,
    inner: Rect,
}

#[derive(Clone, Debug)]
struct Placed {
    piece: Piece,
    name: String,
    id: String,
    center: Vec2,
    yaw: f32,
    footprint: Rect,
    room: usize,
}

struct Layout {
    rng: ChaCha8Rng,
    config: ApartmentConfig,
    width: f32,
    depth: f32,
    rooms: Vec<RoomState>,
    walls: Vec<WallLine>,
    doors: Vec<Door>,
    keepouts: Vec<(Rect, usize)>,
    placed: Vec<Placed>,
    next_furniture: usize,
    next_chair: usize,
    raster: Raster,
}

/// A 5 cm occupancy raster of the apartment used while furnishing it.
struct Raster {
    origin: Vec2,
    cell: f32,
    w: usize,
    h: usize,
    walls: Vec<bool>,
}

impl Raster {
    fn new(width: f32, depth: f32) -> Self {
        let cell = 0.05;
        let origin = Vec2::splat(-0.2);
        let w = ((width + 0.4) / cell).ceil() as usize;
        let h = ((depth + 0.4) / cell).ceil() as usize;
        Self { origin, cell, w, h, walls: vec![true; w * h] }
    }
    fn cell_center(&self, i: usize, j: usize) -> Vec2 {
        self.origin + (Vec2::new(i as f32, j as f32) + Vec2::splat(0.5)) * self.cell
    }
    fn fill(&self, grid: &mut [bool], r: &Rect, value: bool) {
        let i0 = (((r.min.x - self.origin.x) / self.cell - 0.5).ceil().max(0.0)) as usize;
        let j0 = (((r.min.y - self.origin.y) / self.cell - 0.5).ceil().max(0.0)) as usize;
        let i1 = (((r.max.x - self.origin.x) / self.cell - 0.5).floor()).min(self.w as f32 - 1.0);
        let j1 = (((r.max.y - self.origin.y) / self.cell - 0.5).floor()).min(self.h as f32 - 1.0);
        if i1 < 0.0 || j1 < 0.0 {
            return;
        }
        for j in j0..=j1 as usize {
            for i in i0..=i1 as usize {
                grid[i + j * self.w] = value;
            }
        }
    }
    fn index_of(&self, p: Vec2) -> Option<usize> {
        let u = (p - self.origin) / self.cell;
        if u.x < 0.0 || u.y < 0.0 || u.x >= self.w as f32 || u.y >= self.h as f32 {
            return None;
        }
        Some(u.x as usize + u.y as usize * self.w)
    }
}

/// Walking clearance (metres from a cell centre to blocked cell centres) a person needs.
const WALK_RADIUS: f32 = 0.38;
/// Clearance of the open standing area each room must keep.
const OPEN_RADIUS: f32 = 0.55;

impl Layout {
    /// Whether every doorway and an open area of every room are connected for a walking person.
    fn navigable(&self, extra: Option<&Rect>) -> bool {
        let r = &self.raster;
        let mut grid = r.walls.clone();
        for p in &self.placed {
            r.fill(&mut grid, &p.footprint, true);
        }
        if let Some(e) = extra {
            r.fill(&mut grid, e, true);
        }
        let d2 = crate::nav::distance_transform(&grid, r.w, r.h);
        let walk = (WALK_RADIUS / r.cell).powi(2);
        let open = (OPEN_RADIUS / r.cell).powi(2);
        // Flood from the first door.
        let Some(door) = self.doors.first() else { return true };
        let start = match self.nearest_walkable(Vec2::from_array(door.center), &d2, walk) {
            Some(s) => s,
            None => return false,
        };
        let mut seen = vec![false; grid.len()];
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(i) = stack.pop() {
            let (x, z) = (i % r.w, i / r.w);
            let mut go = |j: usize| {
                if !seen[j] && d2[j] >= walk {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                go(i - 1);
            }
            if x + 1 < r.w {
                go(i + 1);
            }
            if z > 0 {
                go(i - r.w);
            }
            if z + 1 < r.h {
                go(i + r.w);
            }
        }
        for door in &self.doors {
            match self.nearest_walkable(Vec2::from_array(door.center), &d2, walk) {
                Some(i) if seen[i] => {}
                _ => return false,
            }
        }
        for room in &self.rooms {
            let mut ok = false;
            'scan: for j in 0..r.h {
                for i in 0..r.w {
                    let k = i + j * r.w;
                    if seen[k] && d2[k] >= open && room.inner.contains(r.cell_center(i, j)) {
                        ok = true;
                        break 'scan;
                    }
                }
            }
            if !ok {
                return false;
            }
        }
        true
    }

    fn nearest_walkable(&self, p: Vec2, d2: &[f32], walk: f32) -> Option<usize> {
        let r = &self.raster;
        let centre = r.index_of(p)?;
        let (cx, cz) = ((centre % r.w) as i64, (centre / r.w) as i64);
        let reach = (0.15 / r.cell).ceil() as i64;
        let mut best: Option<(i64, usize)> = None;
        for dz in -reach..=reach {
            for dx in -reach..=reach {
                let (x, z) = (cx + dx, cz + dz);
                if x < 0 || z < 0 || x >= r.w as i64 || z >= r.h as i64 {
                    continue;
                }
                let k = x as usize + z as usize * r.w;
                let d = dx * dx + dz * dz;
                if d2[k] >= walk && best.is_none_or(|(bd, bk)| d < bd || (d == bd && k < bk)) {
                    best = Some((d, k));
                }
            }
        }
        best.map(|(_, k)| k)
    }

    fn fits(&self, room: usize, footprint: &Rect) -> bool {
        if !footprint.inside(&self.rooms[room].inner) {
            return false;
        }
        if self.keepouts.iter().any(|(k, _)| k.overlaps(footprint, 0.0)) {
            return false;
        }
        !self.placed.iter().any(|p| p.footprint.overlaps(footprint, 0.02))
    }

    /// Places a piece with its centre and yaw if it fits and keeps the apartment walkable.
    fn place_at(&mut self, room: usize, piece: &Piece, center: Vec2, yaw: f32) -> Option<usize> {
        let half = rot(piece.size * 0.5, yaw).abs().max(rot(Vec2::new(piece.size.x, -piece.size.y) * 0.5, yaw).abs());
        let footprint = Rect::new(center - half, center + half);
        if !self.fits(room, &footprint) || !self.navigable(Some(&footprint)) {
            return None;
        }
        let (name, id) = if piece.kind == "chair" {
            self.next_chair += 1;
            let id = format!("chair_{}", self.next_chair);
            (format!("chair:{id}"), id)
        } else {
            self.next_furniture += 1;
            let id = format!("furn_{}", self.next_furniture);
            (format!("furniture:{}:{id}", piece.kind), id)
        };
        self.placed.push(Placed { piece: piece.clone(), name, id, center, yaw, footprint, room });
        Some(self.placed.len() - 1)
    }

    /// Against a wall of the room, at `t` (0..1) along it, `gap` off the wall.
    fn place_against(&mut self, room: usize, piece: &Piece, side: Side, t: f32, gap: f32) -> Option<usize> {
        let inner = self.rooms[room].inner;
        let (w, d) = (piece.size.x, piece.size.y);
        let center = match side {
            Side::South | Side::North => {
                let x = inner.min.x + w / 2.0 + (inner.size().x - w).max(0.0) * t;
                let z = if side == Side::South { inner.min.y + gap + d / 2.0 } else { inner.max.y - gap - d / 2.0 };
                Vec2::new(x, z)
            }
            Side::West | Side::East => {
                let z = inner.min.y + w / 2.0 + (inner.size().y - w).max(0.0) * t;
                let x = if side == Side::West { inner.min.x + gap + d / 2.0 } else { inner.max.x - gap - d / 2.0 };
                Vec2::new(x, z)
            }
        };
        self.place_at(room, piece, center, side.yaw())
    }

    /// Tries random positions along the given sides (in random order).
    fn place_somewhere(&mut self, room: usize, piece: &Piece, sides: &[Side], tries: usize) -> Option<(usize, Side)> {
        let mut order: Vec<Side> = sides.to_vec();
        order.shuffle(&mut self.rng);
        for k in 0..tries {
            let side = order[k % order.len()];
            let t = self.rng.random::<f32>();
            if let Some(i) = self.place_against(room, piece, side, t, 0.0) {
                return Some((i, side));
            }
        }
        None
    }

    fn wall_length(&self, room: usize, side: Side) -> f32 {
        let s = self.rooms[room].inner.size();
        if side.along_x() { s.x } else { s.y }
    }

    /// Chairs around a table piece (index into `placed`), on the sides allowed.
    fn chairs_around(&mut self, room: usize, table: usize, sides: &[Side], max: usize) -> usize {
        let fp = self.placed[table].footprint;
        let mut count = 0;
        for &side in sides {
            let len = if side.along_x() { fp.size().x } else { fp.size().y };
            let n = ((len / 0.6).floor() as usize).clamp(1, 3);
            for k in 0..n {
                if count >= max {
                    return count;
                }
                let t = (k as f32 + 0.5) / n as f32;
                // Chairs face the table: a chair south of the table faces north (+Z), yaw 0.
                let (center, yaw) = match side {
                    Side::South => (Vec2::new(fp.min.x + len * t, fp.min.y - 0.27), Side::South.yaw()),
                    Side::North => (Vec2::new(fp.min.x + len * t, fp.max.y + 0.27), Side::North.yaw()),
                    Side::West => (Vec2::new(fp.min.x - 0.27, fp.min.y + len * t), Side::West.yaw()),
                    Side::East => (Vec2::new(fp.max.x + 0.27, fp.min.y + len * t), Side::East.yaw()),
                };
                if self.place_at(room, &chair(), center, yaw).is_some() {
                    count += 1;
                }
            }
        }
        count
    }
}

/// Binary space partition of the apartment rectangle into rooms; returns leaves and split walls.
fn partition(rng: &mut ChaCha8Rng, width: f32, depth: f32, rooms: usize) -> (Vec<Rect>, Vec<WallLine>) {
    let min_side = 2.8;
    let mut leaves = vec![Rect::new(Vec2::ZERO, Vec2::new(width, depth))];
    let mut walls = Vec::new();
    while leaves.len() < rooms {
        // The largest leaf that can be split.
        let mut order: Vec<usize> = (0..leaves.len()).collect();
        order.sort_by(|&a, &b| leaves[b].area().total_cmp(&leaves[a].area()).then(a.cmp(&b)));
        let Some(&k) = order.iter().find(|&&k| leaves[k].size().max_element() >= 2.0 * min_side) else { break };
        let r = leaves[k];
        let s = r.size();
        let split_x = s.x >= s.y; // cut across the longer side
        let len = if split_x { s.x } else { s.y };
        let lo = min_side.max(len * 0.35);
        let hi = (len - min_side).min(len * 0.65);
        let cut = snap(if hi > lo { rng.random_range(lo..hi) } else { len / 2.0 }, 0.05);
        let (a, b, wall) = if split_x {
            let x = r.min.x + cut;
            (
                Rect::new(r.min, Vec2::new(x, r.max.y)),
                Rect::new(Vec2::new(x, r.min.y), r.max),
                WallLine { along_x: false, coord: x, from: r.min.y, to: r.max.y, doors: vec![] },
            )
        } else {
            let z = r.min.y + cut;
            (
                Rect::new(r.min, Vec2::new(r.max.x, z)),
                Rect::new(Vec2::new(r.min.x, z), r.max),
                WallLine { along_x: true, coord: z, from: r.min.x, to: r.max.x, doors: vec![] },
            )
        };
        leaves[k] = a;
        leaves.push(b);
        walls.push(wall);
    }
    (leaves, walls)
}

/// Generates an apartment from a seed. See the [module docs](self).
pub fn generate_apartment(seed: u64, config: &ApartmentConfig) -> Result<Apartment, SceneError> {
    check_config(config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    let width = snap(config.width.unwrap_or_else(|| rng.random_range(9.0..15.0)), 0.1);
    let depth = snap(config.depth.unwrap_or_else(|| rng.random_range(8.0..12.0)), 0.1);
    let max_rooms = ((width * depth) / 9.0).floor().max(2.0) as usize;
    // 4-6 rooms, more in large apartments (no room much above 30 m²).
    let by_area = ((width * depth) / 30.0).ceil() as usize;
    let rooms =
        config.rooms.unwrap_or_else(|| rng.random_range(4..=6usize).max(by_area).min(8)).clamp(2, max_rooms.max(2));
    let t = config.wall_thickness;

    let (leaves, mut walls) = partition(&mut rng, width, depth, rooms);
    // Doorways: one per partition wall, away from the ends and from walls that meet it.
    let mut doors = Vec::new();
    let mut layout_doors: Vec<(usize, f32, f32)> = Vec::new();
    for wi in 0..walls.len() {
        let w = snap(rng.random_range(config.door_width[0]..=config.door_width[1]), 0.05);
        let line = walls[wi].clone();
        let junctions: Vec<f32> = walls
            .iter()
            .enumerate()
            .filter(|(j, o)| {
                *j != wi
                    && o.along_x != line.along_x
                    && ((o.from - line.coord).abs() < 1e-3 || (o.to - line.coord).abs() < 1e-3)
                    && o.coord > line.from - 1e-3
                    && o.coord < line.to + 1e-3
            })
            .map(|(_, o)| o.coord)
            .collect();
        let margin = w / 2.0 + 0.35;
        let ok = |c: f32| {
            c >= line.from + margin && c <= line.to - margin && junctions.iter().all(|j| (c - j).abs() >= w / 2.0 + 0.4)
        };
        let mut centre = None;
        for _ in 0..60 {
            let c = snap(rng.random_range(line.from + margin..(line.to - margin).max(line.from + margin + 0.01)), 0.05);
            if ok(c) {
                centre = Some(c);
                break;
            }
        }
        let centre = centre.unwrap_or_else(|| {
            // The spot farthest from every junction and end.
            let steps = ((line.to - line.from) / 0.05) as usize;
            (0..=steps)
                .map(|k| line.from + k as f32 * 0.05)
                .filter(|c| *c >= line.from + margin && *c <= line.to - margin)
                .max_by(|a, b| {
                    let da = junctions.iter().map(|j| (a - j).abs()).fold(f32::INFINITY, f32::min);
                    let db = junctions.iter().map(|j| (b - j).abs()).fold(f32::INFINITY, f32::min);
                    da.total_cmp(&db)
                })
                .unwrap_or((line.from + line.to) / 2.0)
        });
        walls[wi].doors.push((centre, w));
        layout_doors.push((wi, centre, w));
    }
    // Rooms: kinds by size (the largest is the living room; a kitchen always).
    let mut order: Vec<usize> = (0..leaves.len()).collect();
    order.sort_by(|&a, &b| leaves[b].area().total_cmp(&leaves[a].area()).then(a.cmp(&b)));
    let mut kinds: Vec<&'static str> = vec!["kitchen", "bedroom", "storage", "study"];
    kinds.shuffle(&mut rng);
    kinds.insert(0, "living");
    kinds.extend(["dining", "bedroom", "study", "storage"]);
    let mut room_states: Vec<RoomState> = leaves
        .iter()
        .map(|r| RoomState {
            id: String::new(),
            kind: "",
            inner: Rect::new(r.min + Vec2::splat(t / 2.0), r.max - Vec2::splat(t / 2.0)),
        })
        .collect();
    for (rank, &leaf) in order.iter().enumerate() {
        room_states[leaf].kind = kinds[rank.min(kinds.len() - 1)];
    }
    for (i, r) in room_states.iter_mut().enumerate() {
        r.id = format!("room_{i}");
    }
    for (k, &(wi, centre, w)) in layout_doors.iter().enumerate() {
        let line = &walls[wi];
        let c = if line.along_x { Vec2::new(centre, line.coord) } else { Vec2::new(line.coord, centre) };
        let probe = if line.along_x { Vec2::new(0.0, 0.2) } else { Vec2::new(0.2, 0.0) };
        let room_at = |p: Vec2| leaves.iter().position(|r| r.contains(p)).unwrap_or(0);
        let (ra, rb) = (room_at(c - probe), room_at(c + probe));
        doors.push(Door {
            id: format!("door_{k}"),
            center: [c.x, c.y],
            width: w,
            wall_axis: if line.along_x { "x".into() } else { "z".into() },
            rooms: [room_states[ra].id.clone(), room_states[rb].id.clone()],
        });
    }
    // Exterior walls.
    walls.push(WallLine { along_x: true, coord: 0.0, from: 0.0, to: width, doors: vec![] });
    walls.push(WallLine { along_x: true, coord: depth, from: 0.0, to: width, doors: vec![] });
    walls.push(WallLine { along_x: false, coord: 0.0, from: 0.0, to: depth, doors: vec![] });
    walls.push(WallLine { along_x: false, coord: width, from: 0.0, to: depth, doors: vec![] });

    let mut raster = Raster::new(width, depth);
    {
        let mut grid = std::mem::take(&mut raster.walls);
        // Outside the apartment is blocked; rooms are free; walls blocked; doorways free.
        for r in &room_states {
            raster.fill(&mut grid, &r.inner, false);
        }
        for d in &doors {
            let c = Vec2::from_array(d.center);
            let size = if d.wall_axis == "x" { Vec2::new(d.width, t + 0.1) } else { Vec2::new(t + 0.1, d.width) };
            raster.fill(&mut grid, &Rect::centered(c, size), false);
        }
        raster.walls = grid;
    }
    let keepouts: Vec<(Rect, usize)> = doors
        .iter()
        .enumerate()
        .map(|(k, d)| {
            let c = Vec2::from_array(d.center);
            let size = if d.wall_axis == "x" { Vec2::new(d.width + 0.3, 1.9) } else { Vec2::new(1.9, d.width + 0.3) };
            (Rect::centered(c, size), k)
        })
        .collect();
    let mut layout = Layout {
        rng,
        config: config.clone(),
        width,
        depth,
        rooms: room_states,
        walls,
        doors,
        keepouts,
        placed: Vec::new(),
        next_furniture: 0,
        next_chair: 0,
        raster,
    };
    for room in 0..layout.rooms.len() {
        furnish(&mut layout, room);
    }
    build(layout, seed)
}

fn check_config(c: &ApartmentConfig) -> Result<(), SceneError> {
    let bad = |m: &str| Err(SceneError::InvalidConfig(m.to_string()));
    for (name, v) in [("width", c.width), ("depth", c.depth)] {
        if let Some(v) = v
            && !(6.0..=60.0).contains(&v)
        {
            return bad(&format!("{name} must be between 6 and 60 m"));
        }
    }
    if c.rooms.is_some_and(|r| !(2..=40).contains(&r)) {
        return bad("rooms must be between 2 and 40");
    }
    if !(c.wall_thickness > 0.02 && c.wall_thickness <= 0.4) {
        return bad("wall thickness must be in (0.02, 0.4] m");
    }
    if !(c.door_width[0] >= 0.7 && c.door_width[0] <= c.door_width[1] && c.door_width[1] <= 2.0) {
        return bad("door widths must satisfy 0.7 <= min <= max <= 2.0 m");
    }
    if !(c.door_height > 1.8 && c.wall_height > c.door_height && c.wall_height < 6.0) {
        return bad("need 1.8 < door height < wall height < 6 m");
    }
    if !c.floor_height.is_finite() || !(c.free_clearance >= 0.0 && c.free_clearance < 2.0) {
        return bad("floor height must be finite and free clearance in [0, 2) m");
    }
    if c.objects_per_room[0] > c.objects_per_room[1] || c.objects_per_room[1] > 50 {
        return bad("objects per room: min <= max <= 50");
    }
    Ok(())
}

/// Furnishes one room according to its kind.
fn furnish(l: &mut Layout, room: usize) {
    let kind = l.rooms[room].kind;
    match kind {
        "living" => furnish_living(l, room),
        "kitchen" => furnish_kitchen(l, room),
        "bedroom" => furnish_bedroom(l, room),
        "study" => furnish_study(l, room),
        "storage" => furnish_storage(l, room),
        _ => furnish_dining(l, room),
    }
}

fn opposite(s: Side) -> Side {
    match s {
        Side::South => Side::North,
        Side::North => Side::South,
        Side::West => Side::East,
        Side::East => Side::West,
    }
}

/// The point `dist` in front of a placed piece's front face (along its facing), at its centre line.
fn in_front(p: &Placed, dist: f32) -> Vec2 {
    p.center + rot(Vec2::new(0.0, p.piece.size.y / 2.0 + dist), p.yaw)
}

/// Clutter: plants, lamps, boxes and cabinets along the walls; `n` plus one per 12 m² of floor.
fn extras(l: &mut Layout, room: usize, n: usize) {
    let area = l.rooms[room].inner.area();
    let n = n + (area / 12.0).floor() as usize;
    for _ in 0..n {
        let pick = l.rng.random_range(0..4);
        let piece = match pick {
            0 => plant(),
            1 => floor_lamp(),
            2 => {
                let s = l.rng.random_range(0.35..0.55);
                storage_box(s, l.rng.random_bool(0.4))
            }
            _ => {
                let w = l.rng.random_range(0.8..1.2);
                cabinet("cabinet", w, 0.45, 0.8, Finish::White)
            }
        };
        l.place_somewhere(room, &piece, &SIDES, 12);
    }
}

fn furnish_living(l: &mut Layout, room: usize) {
    let w = l.rng.random_range(1.8..2.3);
    let sofa_piece = sofa(w);
    let sides: Vec<Side> = SIDES.iter().copied().filter(|&s| l.wall_length(room, s) >= w + 0.6).collect();
    if let Some((s, side)) = l.place_somewhere(room, &sofa_piece, &sides, 16) {
        let sofa_placed = l.placed[s].clone();
        let table = coffee_table(l.rng.random_range(0.9..1.2), 0.55);
        let c = in_front(&sofa_placed, 0.42 + table.size.y / 2.0);
        l.place_at(room, &table, c, sofa_placed.yaw);
        let tv = tv_stand(l.rng.random_range(1.3..1.7));
        let far = opposite(side);
        let tv_t = 0.5;
        if l.place_against(room, &tv, far, tv_t, 0.0).is_none() {
            l.place_somewhere(room, &tv, &[far], 8);
        }
        if l.rng.random_bool(0.6) {
            let arm = sofa(0.85);
            // Beside the coffee table, turned towards it.
            let side_dir = rot(Vec2::new(w / 2.0 + 0.6, 0.9), sofa_placed.yaw);
            l.place_at(room, &arm, sofa_placed.center + side_dir, sofa_placed.yaw - std::f32::consts::FRAC_PI_2);
        }
    }
    let tall = shelf("bookshelf", l.rng.random_range(0.8..1.0), 0.33, l.rng.random_range(1.8..2.0), 5);
    l.place_somewhere(room, &tall, &SIDES, 16);
    let low = shelf("low_shelf", l.rng.random_range(0.8..1.2), 0.33, l.rng.random_range(0.8..1.1), 3);
    l.place_somewhere(room, &low, &SIDES, 12);
    let n = l.rng.random_range(1..=3);
    extras(l, room, n);
}

fn furnish_kitchen(l: &mut Layout, room: usize) {
    let mut sides = SIDES.to_vec();
    sides.shuffle(&mut l.rng);
    sides.sort_by(|a, b| l.wall_length(room, *b).total_cmp(&l.wall_length(room, *a)));
    let mut main: Option<(usize, Side)> = None;
    'outer: for &side in &sides {
        let wall = l.wall_length(room, side);
        for len in [3.2f32, 2.8, 2.4, 2.0, 1.6, 1.2] {
            if len > wall - 0.1 {
                continue;
            }
            let piece = counter(len);
            for t in [0.0, 1.0, 0.5, 0.25, 0.75] {
                if let Some(i) = l.place_against(room, &piece, side, t, 0.0) {
                    main = Some((i, side));
                    break 'outer;
                }
            }
        }
    }
    l.place_somewhere(room, &fridge(), &SIDES, 12);
    if l.rng.random_bool(0.6) {
        let len = l.rng.random_range(1.2..1.8);
        let adj: Vec<Side> =
            SIDES.iter().copied().filter(|s| main.is_none_or(|m| s.along_x() != m.1.along_x())).collect();
        l.place_somewhere(room, &counter(len), &adj, 10);
    }
    // Dining table a narrow passage (0.8-1.0 m) away from the counter's front.
    let tw = l.rng.random_range(1.2..1.6);
    let td = l.rng.random_range(0.8..0.9);
    let table_piece = table("dining_table", tw, td, 0.75, Finish::Wood);
    let mut table_idx = None;
    if let Some((ci, side)) = main {
        let c = l.placed[ci].clone();
        for _ in 0..6 {
            let gap = l.rng.random_range(0.8..1.0);
            let along = l.rng.random_range(-0.4..0.4);
            let centre = in_front(&c, gap + td / 2.0) + rot(Vec2::new(along, 0.0), c.yaw);
            if let Some(t) = l.place_at(room, &table_piece, centre, c.yaw) {
                table_idx = Some((t, side));
                break;
            }
        }
    }
    if table_idx.is_none() {
        let centre = l.rooms[room].inner.center();
        if let Some(t) = l.place_at(room, &table_piece, centre, 0.0) {
            table_idx = Some((t, Side::South));
        }
    }
    if let Some((t, side)) = table_idx {
        // No chairs on the counter side: that passage stays narrow but open.
        let chair_sides: Vec<Side> = SIDES.iter().copied().filter(|s| *s != side).collect();
        l.chairs_around(room, t, &chair_sides, 4);
    }
    let low = shelf("low_shelf", 0.8, 0.33, 1.0, 3);
    l.place_somewhere(room, &low, &SIDES, 8);
    let n = l.rng.random_range(0..=1);
    extras(l, room, n);
}

fn furnish_bedroom(l: &mut Layout, room: usize) {
    let w = if l.rng.random_bool(0.6) { l.rng.random_range(1.4..1.7) } else { 0.95 };
    let b = bed(w);
    if let Some((bi, _)) = l.place_somewhere(room, &b, &SIDES, 16) {
        let placed = l.placed[bi].clone();
        for sx in [-1.0f32, 1.0] {
            let ns = cabinet("nightstand", 0.45, 0.4, 0.55, Finish::Wood);
            let local = Vec2::new(sx * (w / 2.0 + 0.05 + 0.225), -placed.piece.size.y / 2.0 + 0.2);
            l.place_at(room, &ns, placed.center + rot(local, placed.yaw), placed.yaw);
        }
    }
    let wr = wardrobe(l.rng.random_range(1.0..1.6));
    l.place_somewhere(room, &wr, &SIDES, 16);
    if l.rng.random_bool(0.5) {
        place_desk(l, room);
    } else {
        let low = shelf("low_shelf", l.rng.random_range(0.8..1.1), 0.33, 0.9, 3);
        l.place_somewhere(room, &low, &SIDES, 10);
    }
    let n = l.rng.random_range(0..=2);
    extras(l, room, n);
}

fn place_desk(l: &mut Layout, room: usize) -> bool {
    let d = desk(l.rng.random_range(1.1..1.45), l.rng.random_range(0.6..0.7));
    if let Some((di, _)) = l.place_somewhere(room, &d, &SIDES, 16) {
        let placed = l.placed[di].clone();
        // The chair faces the desk: its front turned towards the wall.
        let c = in_front(&placed, 0.05 + 0.22);
        l.place_at(room, &chair(), c, placed.yaw + std::f32::consts::PI);
        return true;
    }
    false
}

fn furnish_study(l: &mut Layout, room: usize) {
    place_desk(l, room);
    for _ in 0..2 {
        let tall = shelf("bookshelf", l.rng.random_range(0.8..1.0), 0.33, l.rng.random_range(1.7..2.0), 5);
        l.place_somewhere(room, &tall, &SIDES, 12);
    }
    let cab = cabinet("cabinet", l.rng.random_range(0.8..1.2), 0.45, 0.75, Finish::White);
    l.place_somewhere(room, &cab, &SIDES, 10);
    if l.rng.random_bool(0.5) {
        l.place_somewhere(room, &sofa(0.85), &SIDES, 8);
    }
    let n = l.rng.random_range(1..=2);
    extras(l, room, n);
}

fn furnish_storage(l: &mut Layout, room: usize) {
    let inner = l.rooms[room].inner;
    let along_x = inner.size().x >= inner.size().y;
    let (a, b) = if along_x { (Side::South, Side::North) } else { (Side::West, Side::East) };
    let across = if along_x { inner.size().y } else { inner.size().x };
    let run = if along_x { inner.size().x } else { inner.size().y };
    let depth = 0.4;
    // Rows of shelves along both long walls, and an island row between them when there is room for
    // two aisles of 0.8-1.0 m.
    let unit = 0.9;
    let units = ((run - 0.2) / unit).floor().max(1.0) as usize;
    for side in [a, b] {
        for k in 0..units {
            let h = l.rng.random_range(1.2..2.0);
            let boards = if h > 1.6 { 5 } else { 4 };
            let piece = shelf("shelf", unit - 0.02, depth, h, boards);
            let t = if units > 1 { k as f32 / (units - 1) as f32 } else { 0.5 };
            l.place_against(room, &piece, side, t, 0.0);
        }
    }
    let aisle = l.rng.random_range(0.8..1.0);
    let island_depth = 0.6;
    if across >= 2.0 * depth + 2.0 * aisle + island_depth {
        let island_units = (units.saturating_sub(2)).max(1);
        let start = if along_x { inner.min.x } else { inner.min.y } + (run - island_units as f32 * unit) / 2.0;
        let across_c = if along_x { inner.min.y } else { inner.min.x } + depth + aisle + island_depth / 2.0;
        for k in 0..island_units {
            let c_along = start + unit * (k as f32 + 0.5);
            let centre = if along_x { Vec2::new(c_along, across_c) } else { Vec2::new(across_c, c_along) };
            let piece = shelf("shelf", unit - 0.02, island_depth, 1.5, 4);
            let yaw = if along_x { 0.0 } else { std::f32::consts::FRAC_PI_2 };
            l.place_at(room, &piece, centre, yaw);
        }
    }
    // Boxes along the walls, one per 4 m² or so.
    let n = l.rng.random_range(2..=4) + (inner.area() / 4.0) as usize;
    for _ in 0..n {
        let s = l.rng.random_range(0.35..0.6);
        let stacked = l.rng.random_bool(0.5);
        l.place_somewhere(room, &storage_box(s, stacked), &SIDES, 10);
    }
}

fn furnish_dining(l: &mut Layout, room: usize) {
    let inner = l.rooms[room].inner;
    let along_x = inner.size().x >= inner.size().y;
    let (w, d) = (l.rng.random_range(1.5..1.9), l.rng.random_range(0.85..0.95));
    let yaw = if along_x { 0.0 } else { std::f32::consts::FRAC_PI_2 };
    if let Some(t) = l.place_at(room, &table("dining_table", w, d, 0.75, Finish::Wood), inner.center(), yaw) {
        l.chairs_around(room, t, &SIDES, 6);
    }
    let sb = cabinet("sideboard", l.rng.random_range(1.2..1.6), 0.45, 0.85, Finish::DarkWood);
    l.place_somewhere(room, &sb, &SIDES, 12);
    let n = l.rng.random_range(1..=2);
    extras(l, room, n);
}

// ---- assembling the scene -------------------------------------------------------------------------

fn wall_parts(l: &Layout) -> MeshData {
    let (t, h, dh) = (l.config.wall_thickness, l.config.wall_height, l.config.door_height);
    let mut m = MeshData::default();
    for w in &l.walls {
        let mut doors = w.doors.clone();
        doors.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut start = w.from - t / 2.0;
        let mut pieces = Vec::new();
        for &(c, dw) in &doors {
            pieces.push((start, c - dw / 2.0, 0.0, h));
            pieces.push((c - dw / 2.0, c + dw / 2.0, dh, h));
            start = c + dw / 2.0;
        }
        pieces.push((start, w.to + t / 2.0, 0.0, h));
        for (a, b, y0, y1) in pieces {
            if b - a < 1e-3 {
                continue;
            }
            let (min, max) = if w.along_x {
                (Vec3::new(a, y0, w.coord - t / 2.0), Vec3::new(b, y1, w.coord + t / 2.0))
            } else {
                (Vec3::new(w.coord - t / 2.0, y0, a), Vec3::new(w.coord + t / 2.0, y1, b))
            };
            m.append(&cuboid(min, max));
        }
    }
    m
}

fn structure_parts(l: &Layout) -> Vec<Part> {
    let t = l.config.wall_thickness;
    let floor = cuboid(Vec3::new(-t / 2.0, -0.1, -t / 2.0), Vec3::new(l.width + t / 2.0, 0.0, l.depth + t / 2.0));
    vec![
        Part {
            name: "structure:floor".into(),
            meshes: vec![(Finish::Floor, floor)],
            translation: Vec3::ZERO,
            yaw: 0.0,
        },
        Part {
            name: "structure:walls".into(),
            meshes: vec![(Finish::Wall, wall_parts(l))],
            translation: Vec3::ZERO,
            yaw: 0.0,
        },
    ]
}

fn furniture_parts(l: &Layout) -> Vec<Part> {
    l.placed
        .iter()
        .map(|p| Part {
            name: p.name.clone(),
            meshes: p.piece.meshes.clone(),
            translation: Vec3::new(p.center.x, 0.0, p.center.y),
            yaw: p.yaw,
        })
        .collect()
}

fn parts_scene(parts: &[Part], floor_height: f32) -> Result<TriangleScene, SceneError> {
    let mut scene = TriangleScene::new();
    let lift = Affine3A::from_translation(Vec3::Y * floor_height);
    for part in parts {
        let m = part.merged();
        if m.is_empty() {
            continue;
        }
        scene.add_object(&part.name, &m.positions, &m.triangles, lift * part.transform())?;
    }
    Ok(scene)
}

struct WorldSurface {
    id: String,
    furniture: String,
    rect: Rect,
    height: f32,
    clear: f32,
    room: usize,
    kind: &'static str,
}

fn world_surfaces(l: &Layout) -> Vec<WorldSurface> {
    let mut out = Vec::new();
    for p in &l.placed {
        for s in &p.piece.surfaces {
            let corners = [s.min, Vec2::new(s.max.x, s.min.y), s.max, Vec2::new(s.min.x, s.max.y)]
                .map(|c| p.center + rot(c, p.yaw));
            let min = corners.iter().fold(Vec2::splat(f32::INFINITY), |a, c| a.min(*c));
            let max = corners.iter().fold(Vec2::splat(f32::NEG_INFINITY), |a, c| a.max(*c));
            out.push(WorldSurface {
                id: format!("surf_{}", out.len() + 1),
                furniture: p.name.clone(),
                rect: Rect::new(min, max),
                height: s.height,
                clear: s.clear,
                room: p.room,
                kind: p.piece.kind,
            });
        }
    }
    out
}

/// Puts small objects on surfaces: at least one bottle, cup and mouse, then some per room.
fn place_objects(l: &mut Layout, surfaces: &[WorldSurface]) -> Vec<(ObjectPlacement, Part)> {
    let mut wanted: Vec<(&'static str, Option<usize>)> = vec![("bottle", None), ("cup", None), ("mouse", None)];
    for (room, r) in l.rooms.iter().enumerate() {
        let [lo, hi] = l.config.objects_per_room;
        let mut n = l.rng.random_range(lo..=hi);
        if r.kind == "storage" {
            n *= 2;
        }
        for _ in 0..n {
            let kind = ["bottle", "cup", "book", "bowl", "can", "bottle", "cup", "book"][l.rng.random_range(0..8)];
            wanted.push((kind, Some(room)));
        }
    }
    let mut placed: Vec<(usize, Vec2, f32)> = Vec::new(); // surface, centre, radius
    let mut out = Vec::new();
    for (kind, room) in wanted {
        let Some((meshes, size)) = object_mesh(kind) else { continue };
        let radius = 0.5 * Vec2::new(size.x, size.z).length();
        let fits = |s: &WorldSurface| {
            s.clear >= size.y + 0.03 && s.rect.size().x > 2.0 * radius + 0.06 && s.rect.size().y > 2.0 * radius + 0.06
        };
        let mut candidates: Vec<usize> =
            (0..surfaces.len()).filter(|&i| fits(&surfaces[i]) && room.is_none_or(|r| surfaces[i].room == r)).collect();
        if kind == "mouse" {
            let desks: Vec<usize> = candidates.iter().copied().filter(|&i| surfaces[i].kind == "desk").collect();
            if !desks.is_empty() {
                candidates = desks;
            } else {
                let tables: Vec<usize> = candidates
                    .iter()
                    .copied()
                    .filter(|&i| surfaces[i].kind.contains("table") || surfaces[i].kind == "counter")
                    .collect();
                if !tables.is_empty() {
                    candidates = tables;
                }
            }
        }
        if candidates.is_empty() {
            continue;
        }
        for _ in 0..40 {
            let si = candidates[l.rng.random_range(0..candidates.len())];
            let s = &surfaces[si];
            let area = s.rect.shrunk(radius + 0.03);
            if area.size().x <= 0.0 || area.size().y <= 0.0 {
                continue;
            }
            let c = Vec2::new(l.rng.random_range(area.min.x..=area.max.x), l.rng.random_range(area.min.y..=area.max.y));
            if placed.iter().any(|(ps, pc, pr)| *ps == si && (*pc - c).length() < pr + radius + 0.03) {
                continue;
            }
            let yaw = l.rng.random_range(0.0..std::f32::consts::TAU);
            placed.push((si, c, radius));
            let id = format!("obj_{}", out.len() + 1);
            let node = format!("object:{kind}:{id}");
            let y = s.height + l.config.floor_height;
            out.push((
                ObjectPlacement {
                    id: id.clone(),
                    kind: kind.to_string(),
                    position: [c.x, y, c.y],
                    yaw_deg: yaw.to_degrees(),
                    size: size.to_array(),
                    surface: s.id.clone(),
                    node: node.clone(),
                },
                Part { name: node, meshes: meshes.clone(), translation: Vec3::new(c.x, s.height, c.y), yaw },
            ));
            break;
        }
    }
    out
}

/// Picks standing points on the real navigation map: per room, cells at least `clearance` from
/// any obstacle cell in the largest free region, spread out by farthest-point sampling.
fn free_points(l: &Layout, map: &ObstacleMap) -> Vec<Vec<[f32; 2]>> {
    let cs = map.cell_size();
    let d = map.centre_distances();
    let regions = map.regions();
    // The free region holding most of the rooms' open cells.
    let mut counts = std::collections::BTreeMap::new();
    for (i, &r) in regions.iter().enumerate() {
        if r != u32::MAX && (d[i] - 0.7072) * cs >= l.config.free_clearance {
            *counts.entry(r).or_insert(0usize) += 1;
        }
    }
    let main = counts.iter().max_by_key(|(r, c)| (**c, std::cmp::Reverse(**r))).map(|(r, _)| *r);
    let mut out = Vec::new();
    for room in &l.rooms {
        let mut cand: Vec<(usize, Vec2)> = Vec::new();
        for (i, &r) in regions.iter().enumerate() {
            if Some(r) != main || (d[i] - 0.7072) * cs < l.config.free_clearance {
                continue;
            }
            let p = map.center_of(map.cell_at(i));
            if room.inner.shrunk(0.05).contains(p) {
                cand.push((i, p));
            }
        }
        let mut chosen: Vec<Vec2> = Vec::new();
        if let Some(&(_, first)) = cand.iter().max_by(|a, b| d[a.0].total_cmp(&d[b.0]).then(b.0.cmp(&a.0))) {
            chosen.push(first);
        }
        while chosen.len() < l.config.free_points_per_room && chosen.len() < cand.len() {
            let next = cand
                .iter()
                .map(|(_, p)| (chosen.iter().map(|c| (*c - *p).length()).fold(f32::INFINITY, f32::min), *p))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            match next {
                Some((dist, p)) if dist > 0.5 => chosen.push(p),
                _ => break,
            }
        }
        out.push(chosen.iter().map(|p| [p.x, p.y]).collect());
    }
    out
}

fn build(mut l: Layout, seed: u64) -> Result<Apartment, SceneError> {
    let floor_height = l.config.floor_height;
    let cloud = PointCloudConfig { seed, ..PointCloudConfig::default() };
    let map_config = MapConfig::default();
    // The structure and furniture alone decide the free points (objects stand on furniture).
    let mut attempts = 0;
    let free = loop {
        let mut parts = structure_parts(&l);
        parts.extend(furniture_parts(&l));
        let scene = parts_scene(&parts, floor_height)?;
        let points = sample_scene(&scene, &cloud)?;
        let map = ObstacleMap::from_scene_points(&points, map_config.clone())
            .map_err(|e| SceneError::InvalidConfig(format!("navigation map: {e}")))?;
        let free = free_points(&l, &map);
        let empty = free.iter().position(|f| f.is_empty());
        match empty {
            Some(room) if attempts < 8 => {
                // Drop that room's last piece and try again.
                match l.placed.iter().rposition(|p| p.room == room) {
                    Some(i) => {
                        l.placed.remove(i);
                    }
                    None => break free,
                }
                attempts += 1;
            }
            _ => break free,
        }
    };
    let surfaces = world_surfaces(&l);
    let objects = place_objects(&mut l, &surfaces);

    let mut parts = structure_parts(&l);
    parts.extend(furniture_parts(&l));
    parts.extend(objects.iter().map(|(_, p)| p.clone()));
    let scene = parts_scene(&parts, floor_height)?;
    let b = scene.bounds();

    let mut chairs = Vec::new();
    for p in &l.placed {
        for (k, seat) in p.piece.seats.iter().enumerate() {
            let pos = p.center + rot(Vec2::new(seat.pos.x, seat.pos.z), p.yaw);
            let facing = rot(Vec2::new(0.0, 1.0), p.yaw);
            let id = if p.piece.kind == "chair" { p.id.clone() } else { format!("{}_seat_{}", p.id, k + 1) };
            chairs.push(Chair {
                id,
                kind: seat.kind.to_string(),
                seat_height: seat.pos.y,
                position: [pos.x, seat.pos.y + floor_height, pos.y],
                facing_deg: snap(facing.x.atan2(facing.y).to_degrees(), 0.001),
                room: l.rooms[p.room].id.clone(),
            });
        }
    }
    let mut free_points_flat = Vec::new();
    let mut free_rooms = Vec::new();
    for (room, pts) in free.iter().enumerate() {
        for p in pts {
            free_points_flat.push(*p);
            free_rooms.push(l.rooms[room].id.clone());
        }
    }
    let metadata = SceneMetadata {
        version: metadata::METADATA_VERSION,
        generator: GENERATOR.to_string(),
        seed,
        evaluation: is_evaluation_seed(seed),
        bounds: Bounds { min: b.min.to_array(), max: b.max.to_array() },
        floor_height,
        wall_height: l.config.wall_height,
        rooms: l
            .rooms
            .iter()
            .map(|r| Room {
                id: r.id.clone(),
                kind: r.kind.to_string(),
                min: r.inner.min.to_array(),
                max: r.inner.max.to_array(),
            })
            .collect(),
        doors: l.doors.clone(),
        free_points: free_points_flat,
        free_point_rooms: free_rooms,
        surfaces: surfaces
            .iter()
            .map(|s| Surface {
                id: s.id.clone(),
                furniture: s.furniture.clone(),
                height: s.height + floor_height,
                min: s.rect.min.to_array(),
                max: s.rect.max.to_array(),
                clear_height: s.clear,
                room: l.rooms[s.room].id.clone(),
            })
            .collect(),
        chairs,
        objects: objects.into_iter().map(|(o, _)| o).collect(),
    };
    Ok(Apartment { parts, metadata })
}

impl Apartment {
    /// The scene as triangles (the same as loading [`Apartment::to_glb`]'s file), with its metadata.
    pub fn to_scene(&self) -> Result<TriangleScene, SceneError> {
        let mut scene = parts_scene(&self.parts, self.metadata.floor_height)?;
        scene.metadata = Some(self.metadata.clone());
        Ok(scene)
    }

    /// A binary glTF of the apartment: a root node holding the metadata in its `extras`, one node
    /// per part, marker nodes `surface:ID`.
    pub fn to_glb(&self) -> Result<Vec<u8>, SceneError> {
        let mut b = GlbBuilder::new();
        let mut materials: Vec<(Finish, usize)> = Vec::new();
        let mut children = Vec::new();
        for part in &self.parts {
            let mut primitives = Vec::new();
            for (finish, mesh) in &part.meshes {
                if mesh.is_empty() {
                    continue;
                }
                let material = match materials.iter().find(|(f, _)| f == finish) {
                    Some((_, m)) => *m,
                    None => {
                        let m = b.add_material(finish.material());
                        materials.push((*finish, m));
                        m
                    }
                };
                let pos = b.add_vec3s(&mesh.positions);
                let nor = b.add_vec3s(&mesh.normals);
                let idx: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
                let ind = b.add_u32_indices(&idx);
                primitives.push(Primitive::new(pos).with_normals(nor).with_indices(ind).with_material(material));
            }
            if primitives.is_empty() {
                continue;
            }
            let mesh = b.add_mesh(part.name.clone(), primitives);
            let mut node = Node::named(part.name.clone()).with_mesh(mesh).with_translation(part.translation);
            if part.yaw != 0.0 {
                node = node.with_rotation(Quat::from_rotation_y(part.yaw));
            }
            children.push(b.add_node(node));
        }
        for s in &self.metadata.surfaces {
            let c = (Vec2::from_array(s.min) + Vec2::from_array(s.max)) * 0.5;
            let y = s.height - self.metadata.floor_height;
            children
                .push(b.add_node(Node::named(format!("surface:{}", s.id)).with_translation(Vec3::new(c.x, y, c.y))));
        }
        let extras = serde_json::json!({ metadata::EXTRAS_KEY: self.metadata.to_json() });
        let root_node = Node::named("hosig_apartment")
            .with_translation(Vec3::new(0.0, self.metadata.floor_height, 0.0))
            .with_children(children)
            .with_extras(extras);
        let root = b.add_node(root_node);
        b.set_scene_roots(vec![root]);
        Ok(b.to_bytes()?)
    }

    /// Writes [`Apartment::to_glb`] to a file.
    pub fn write_glb(&self, path: &std::path::Path) -> Result<(), SceneError> {
        let bytes = self.to_glb()?;
        std::fs::write(path, bytes).map_err(|source| SceneError::Io { path: path.display().to_string(), source })
    }
}
