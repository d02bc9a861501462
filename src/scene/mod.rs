//! Scenes as one triangle soup, and everything the later stages perceive of them.
//!
//! A [`TriangleScene`] holds world-space triangles grouped into [`SceneObject`]s (a glTF mesh node, a
//! Bevy mesh entity, a generated piece of furniture). Every stage reads the same scene through the
//! same three views:
//!
//! - [`points`]: a dense point sample, area-weighted on the surfaces plus an 8 cm voxel sample of the
//!   interiors of closed meshes (the paper's "surface vertices and interior points");
//! - [`sdf`]: signed distance and inside queries (parry3d's BVH, see `docs/NAVIGATION.md`);
//! - the 2D obstacle map in [`crate::nav`].
//!
//! Files: [`gltf_load`] (any glTF file), [`metadata`] (rooms, surfaces, chairs, objects, carried in
//! the GLB), [`objects`] (the kinds of small objects, their meshes and finishes), [`points`],
//! [`sdf`]; [`shapes`] (mesh helpers) is inline.
//!
//! Scenes come from any glTF file ([`gltf_load`]), from triangles handed over at run time
//! ([`TriangleScene::from_triangles`], [`TriangleScene::add_object`]), or from the seeded apartment
//! generator ([`crate::procedural`]), whose metadata (rooms, surfaces, chairs, objects, free standing
//! points) travels inside the GLB it writes ([`metadata`]).
//!
//! Metres, Y up; the floor is the XZ plane.

pub mod gltf_load;
pub mod metadata;
pub mod objects;
pub mod points;
pub mod sdf;

use std::collections::HashMap;
use std::ops::Range;

use bevy::math::{Affine3A, Vec3};

pub use metadata::SceneMetadata;

/// Why a scene could not be built, loaded or changed.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A glTF file that cannot be read or that holds something we cannot use.
    #[error("{path}: {message}")]
    Gltf {
        /// The file's path as displayed, or `<bytes>` for a GLB given in memory.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Triangles that refer to vertices that do not exist, or coordinates that are not finite.
    #[error("invalid mesh data for '{object}': {message}")]
    InvalidMesh {
        /// The object's name as given, or `#ID` for an object already in the scene.
        object: String,
        /// What is wrong (which vertex or triangle, or the transform).
        message: String,
    },
    /// A scene (or a selection of it) without a single triangle.
    #[error("the scene has no triangles")]
    Empty,
    /// An object id or name that the scene does not hold (or no longer holds).
    #[error("the scene has no object {0}")]
    NoSuchObject(String),
    /// Scene metadata that is not what the generator writes.
    #[error("scene metadata: {0}")]
    Metadata(String),
    /// A seed of the evaluation range used where only training seeds are allowed.
    #[error(
        "seed {0} is reserved for evaluation (seeds >= {EVALUATION_SEED_START}); training data must use seeds below it"
    )]
    EvaluationSeed(u64),
    /// A generator configuration that cannot produce an apartment.
    #[error("invalid apartment configuration: {0}")]
    InvalidConfig(String),
    /// Writing a scene as GLB failed.
    #[error(transparent)]
    Glb(#[from] crate::gltf_write::GlbError),
    /// Reading or writing a scene file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file's path, as displayed.
        path: String,
        /// The underlying I/O error.
        source: std::io::Error,
    },
}

/// Seeds at and above this value are reserved for evaluation scenes; training data uses seeds below.
pub const EVALUATION_SEED_START: u64 = 100_000;

/// Whether a generator seed belongs to the evaluation range (never to be used for training data).
pub fn is_evaluation_seed(seed: u64) -> bool {
    seed >= EVALUATION_SEED_START
}

/// Refuses evaluation seeds; training-data builders call this for every scene seed they use.
pub fn check_training_seed(seed: u64) -> Result<u64, SceneError> {
    if is_evaluation_seed(seed) { Err(SceneError::EvaluationSeed(seed)) } else { Ok(seed) }
}

/// An axis-aligned box. The empty box has `min > max` and contains nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// The corner with the smallest coordinate on every axis.
    pub min: Vec3,
    /// The corner with the largest coordinate on every axis.
    pub max: Vec3,
}

impl Default for Aabb {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Aabb {
    /// The empty box (`min` = +inf, `max` = -inf): extending it by a point gives that point.
    pub const EMPTY: Aabb = Aabb { min: Vec3::splat(f32::INFINITY), max: Vec3::splat(f32::NEG_INFINITY) };

    /// The box from `min` to `max`, as given (not reordered).
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Self { min, max }
    }

    /// The smallest box holding all `points`; [`Aabb::EMPTY`] for none.
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Vec3>) -> Self {
        let mut b = Self::EMPTY;
        for p in points {
            b.extend(*p);
        }
        b
    }

    /// Whether the box holds no point: `min > max` (or NaN) on some axis.
    pub fn is_empty(&self) -> bool {
        !(self.min.x <= self.max.x && self.min.y <= self.max.y && self.min.z <= self.max.z)
    }

    /// Grows the box to hold `p`.
    pub fn extend(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }

    /// The smallest box holding both boxes.
    pub fn union(&self, other: &Aabb) -> Aabb {
        Aabb { min: self.min.min(other.min), max: self.max.max(other.max) }
    }

    /// Whether `p` is inside the box or on its boundary.
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// Grown by `margin` on every side.
    pub fn expanded(&self, margin: f32) -> Aabb {
        Aabb { min: self.min - Vec3::splat(margin), max: self.max + Vec3::splat(margin) }
    }

    /// Extent along each axis; zero for an empty box.
    pub fn size(&self) -> Vec3 {
        if self.is_empty() { Vec3::ZERO } else { self.max - self.min }
    }

    /// The midpoint of `min` and `max` (NaN for [`Aabb::EMPTY`]).
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }

    /// Distance from `p` to the box (zero inside).
    pub fn distance(&self, p: Vec3) -> f32 {
        (self.min - p).max(p - self.max).max(Vec3::ZERO).length()
    }
}

/// Index of an object in its [`TriangleScene`]. Stays valid when other objects are removed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ObjectId(pub u32);

impl ObjectId {
    /// The id as an index into [`TriangleScene::objects`].
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// One object of a scene: a named group of triangles with the world transform they were placed with.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    /// Unique name: the glTF node name (generated scenes use `object:KIND:ID`, `chair:ID`,
    /// `furniture:KIND:ID`, `structure:...`), or a made-up `mesh_N`.
    pub name: String,
    /// What the object is: `bottle`, `table`, `wall`, ... (from the name, or the whole name).
    pub label: String,
    /// Small objects that the character may pick up and move (`object:*` nodes).
    pub movable: bool,
    /// The transform from the object's own coordinates to the world, as last placed.
    pub transform: Affine3A,
    /// False once removed; its triangles are gone, the id is not reused.
    pub alive: bool,
    vertices: Range<u32>,
    triangles: Range<u32>,
}

impl SceneObject {
    /// The object's vertices as indices into [`TriangleScene::positions`] (empty once removed; shifts
    /// when an earlier object is removed).
    pub fn vertex_range(&self) -> Range<usize> {
        self.vertices.start as usize..self.vertices.end as usize
    }

    /// The object's triangles as indices into [`TriangleScene::triangles`] (empty once removed; shifts
    /// when an earlier object is removed).
    pub fn triangle_range(&self) -> Range<usize> {
        self.triangles.start as usize..self.triangles.end as usize
    }
}

/// Splits a node name `role:kind:id` into (label, movable); other names are their own label.
pub fn label_of_name(name: &str) -> (String, bool) {
    let mut parts = name.split(':');
    match (parts.next(), parts.next()) {
        (Some("object"), Some(kind)) if !kind.is_empty() => (kind.to_string(), true),
        (Some("furniture" | "structure"), Some(kind)) if !kind.is_empty() => (kind.to_string(), false),
        (Some("chair"), _) => ("chair".to_string(), false),
        _ => (name.to_string(), false),
    }
}

/// A scene as one world-space triangle soup, grouped into objects. See the [module docs](self).
#[derive(Clone, Debug, Default)]
pub struct TriangleScene {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    triangle_object: Vec<u32>,
    objects: Vec<SceneObject>,
    /// What the generator knew about the scene (rooms, surfaces, chairs, objects, free points), when
    /// the scene came from it or from a GLB it wrote.
    pub metadata: Option<SceneMetadata>,
}

impl TriangleScene {
    /// An empty scene: no objects, no metadata.
    pub fn new() -> Self {
        Self::default()
    }

    /// A scene of one object named `mesh` from world-space triangles (for example the vertex and
    /// index buffers of Bevy meshes, already transformed to world space).
    pub fn from_triangles(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Result<Self, SceneError> {
        let mut scene = Self::new();
        scene.add_object("mesh", &positions, &triangles, Affine3A::IDENTITY)?;
        Ok(scene)
    }

    /// Adds an object from local-space vertices, placed with `transform`. The name decides the label
    /// and whether it is movable (see [`label_of_name`]); a name already taken gets a `#N` suffix.
    /// Degenerate triangles are kept (they sample to nothing); bad indices and non-finite numbers are
    /// errors.
    pub fn add_object(
        &mut self,
        name: &str,
        local_positions: &[Vec3],
        triangles: &[[u32; 3]],
        transform: Affine3A,
    ) -> Result<ObjectId, SceneError> {
        let invalid = |message: String| SceneError::InvalidMesh { object: name.to_string(), message };
        if !transform.is_finite() {
            return Err(invalid("the transform is not finite".into()));
        }
        if let Some(i) = local_positions.iter().position(|p| !p.is_finite()) {
            return Err(invalid(format!("vertex {i} is not finite")));
        }
        let n = local_positions.len();
        if let Some(t) = triangles.iter().position(|t| t.iter().any(|&i| i as usize >= n)) {
            return Err(invalid(format!("triangle {t} refers to a vertex beyond the {n} given")));
        }
        let base = self.positions.len();
        let tri_base = self.triangles.len();
        if base + n > u32::MAX as usize || tri_base + triangles.len() > u32::MAX as usize {
            return Err(invalid("the scene would exceed 2^32 vertices or triangles".into()));
        }
        let id = ObjectId(self.objects.len() as u32);
        self.positions.extend(local_positions.iter().map(|p| transform.transform_point3(*p)));
        self.triangles.extend(triangles.iter().map(|t| t.map(|i| i + base as u32)));
        self.triangle_object.extend(std::iter::repeat_n(id.0, triangles.len()));
        let mut unique = name.to_string();
        let mut k = 2;
        while self.objects.iter().any(|o| o.alive && o.name == unique) {
            unique = format!("{name}#{k}");
            k += 1;
        }
        let (label, movable) = label_of_name(name);
        self.objects.push(SceneObject {
            name: unique,
            label,
            movable,
            transform,
            alive: true,
            vertices: base as u32..(base + n) as u32,
            triangles: tri_base as u32..(tri_base + triangles.len()) as u32,
        });
        Ok(id)
    }

    /// All vertices, world space.
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// All triangles (indices into [`TriangleScene::positions`]).
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The object each triangle belongs to.
    pub fn triangle_objects(&self) -> &[u32] {
        &self.triangle_object
    }

    /// Number of triangles of the live objects.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The corners of triangle `i`.
    pub fn triangle(&self, i: usize) -> [Vec3; 3] {
        self.triangles[i].map(|v| self.positions[v as usize])
    }

    /// Every object ever added (removed ones have `alive == false`).
    pub fn objects(&self) -> &[SceneObject] {
        &self.objects
    }

    /// Ids of the objects still in the scene.
    pub fn object_ids(&self) -> impl Iterator<Item = ObjectId> + '_ {
        self.objects.iter().enumerate().filter(|(_, o)| o.alive).map(|(i, _)| ObjectId(i as u32))
    }

    /// The object with this id; [`SceneError::NoSuchObject`] if it was removed or never added.
    pub fn object(&self, id: ObjectId) -> Result<&SceneObject, SceneError> {
        self.objects.get(id.index()).filter(|o| o.alive).ok_or_else(|| SceneError::NoSuchObject(format!("#{}", id.0)))
    }

    /// The live object with this exact name.
    pub fn find_object(&self, name: &str) -> Option<ObjectId> {
        self.objects.iter().position(|o| o.alive && o.name == name).map(|i| ObjectId(i as u32))
    }

    /// Bounds of every vertex (empty for an empty scene).
    pub fn bounds(&self) -> Aabb {
        Aabb::from_points(&self.positions)
    }

    /// Bounds of one object's vertices.
    pub fn object_bounds(&self, id: ObjectId) -> Result<Aabb, SceneError> {
        let o = self.object(id)?;
        Ok(Aabb::from_points(&self.positions[o.vertex_range()]))
    }

    /// Moves an object so that its transform becomes `transform` (its vertices are re-placed; the
    /// triangles keep their order, so samples taken before can be moved the same way with
    /// [`TriangleScene::relative_motion`]).
    pub fn set_object_transform(&mut self, id: ObjectId, transform: Affine3A) -> Result<Affine3A, SceneError> {
        if !transform.is_finite() {
            return Err(SceneError::InvalidMesh {
                object: format!("#{}", id.0),
                message: "the transform is not finite".into(),
            });
        }
        let delta = self.relative_motion(id, transform)?;
        let range = self.objects[id.index()].vertex_range();
        for p in &mut self.positions[range] {
            *p = delta.transform_point3(*p);
        }
        self.objects[id.index()].transform = transform;
        Ok(delta)
    }

    /// The world-space motion `new * old^-1` that takes the object from its current placement to
    /// `transform`.
    pub fn relative_motion(&self, id: ObjectId, transform: Affine3A) -> Result<Affine3A, SceneError> {
        let o = self.object(id)?;
        Ok(transform * o.transform.inverse())
    }

    /// Removes an object and its triangles. Other ids stay valid.
    pub fn remove_object(&mut self, id: ObjectId) -> Result<(), SceneError> {
        let o = self.object(id)?.clone();
        let (v, t) = (o.vertex_range(), o.triangle_range());
        let (nv, nt) = (v.len() as u32, t.len() as u32);
        self.positions.drain(v.clone());
        self.triangles.drain(t.clone());
        self.triangle_object.drain(t.clone());
        for tri in &mut self.triangles[t.start..] {
            for i in tri.iter_mut() {
                *i -= nv;
            }
        }
        for other in &mut self.objects {
            if other.vertices.start >= v.end as u32 && other.alive {
                other.vertices = other.vertices.start - nv..other.vertices.end - nv;
                other.triangles = other.triangles.start - nt..other.triangles.end - nt;
            }
        }
        let dead = &mut self.objects[id.index()];
        dead.alive = false;
        dead.vertices = 0..0;
        dead.triangles = 0..0;
        Ok(())
    }

    /// Splits the scene into connected pieces (triangles sharing a corner, within one object) and
    /// says which are closed. See [`MeshComponent`].
    pub fn components(&self) -> Vec<MeshComponent> {
        let mut out = Vec::new();
        for id in self.object_ids() {
            components_of_object(self, id, &mut out);
        }
        out
    }

    /// The connected pieces of one object (none for a removed or unknown id).
    pub fn components_of(&self, id: ObjectId) -> Vec<MeshComponent> {
        let mut out = Vec::new();
        if self.object(id).is_ok() {
            components_of_object(self, id, &mut out);
        }
        out
    }
}

/// A connected piece of one object's mesh.
///
/// `closed` means watertight and consistently oriented after welding coincident vertices: every edge
/// is used by exactly two triangles, once in each direction. Closed pieces have an inside (they get
/// interior samples and negative signed distances); open pieces are surfaces only.
#[derive(Clone, Debug)]
pub struct MeshComponent {
    /// The object the piece belongs to.
    pub object: ObjectId,
    /// Indices into [`TriangleScene::triangles`].
    pub triangles: Vec<u32>,
    /// Watertight and consistently oriented (see above), with a non-zero enclosed volume.
    pub closed: bool,
    /// For a closed piece: its triangles wind inwards (negative enclosed volume), so normals point in.
    pub inverted: bool,
    /// World-space bounds of the piece's triangle corners.
    pub bounds: Aabb,
}

/// Welding tolerance: vertices closer than this (per axis, on a grid) are one vertex.
const WELD: f32 = 1e-4;

fn components_of_object(scene: &TriangleScene, id: ObjectId, out: &mut Vec<MeshComponent>) {
    let o = &scene.objects[id.index()];
    let tris = o.triangle_range();
    if tris.is_empty() {
        return;
    }
    // Weld vertices by position.
    let mut weld: HashMap<[i64; 3], u32> = HashMap::new();
    let mut welded = vec![0u32; o.vertices.len()];
    for (k, v) in o.vertex_range().enumerate() {
        let p = scene.positions[v];
        let key = [(p.x / WELD).round() as i64, (p.y / WELD).round() as i64, (p.z / WELD).round() as i64];
        let next = weld.len() as u32;
        welded[k] = *weld.entry(key).or_insert(next);
    }
    let base = o.vertices.start;
    let corner = |t: usize| scene.triangles[t].map(|i| welded[(i - base) as usize]);
    // Union-find over triangles that share an edge (pieces touching at a corner stay apart).
    let first = tris.start;
    let mut parent: Vec<u32> = (0..tris.len() as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    let mut edge_owner: HashMap<(u32, u32), u32> = HashMap::new();
    for t in tris.clone() {
        let [a, b, c] = corner(t);
        let me = (t - first) as u32;
        for (x, y) in [(a, b), (b, c), (c, a)] {
            if x == y {
                continue;
            }
            let other = *edge_owner.entry((x.min(y), x.max(y))).or_insert(me);
            let (ra, rb) = (find(&mut parent, me), find(&mut parent, other));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
    }
    let mut groups: Vec<(u32, Vec<u32>)> = Vec::new();
    let mut group_of_root: HashMap<u32, usize> = HashMap::new();
    for t in tris.clone() {
        let root = find(&mut parent, (t - first) as u32);
        let g = *group_of_root.entry(root).or_insert_with(|| {
            groups.push((root, Vec::new()));
            groups.len() - 1
        });
        groups[g].1.push(t as u32);
    }
    for (_, triangles) in groups {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        let mut bounds = Aabb::EMPTY;
        let mut volume6 = 0.0f64;
        let mut degenerate_only = true;
        for &t in &triangles {
            let [a, b, c] = corner(t as usize);
            let [pa, pb, pc] = scene.triangle(t as usize);
            for p in [pa, pb, pc] {
                bounds.extend(p);
            }
            if a == b || b == c || a == c {
                continue;
            }
            degenerate_only = false;
            for e in [(a, b), (b, c), (c, a)] {
                *directed.entry(e).or_insert(0) += 1;
            }
            volume6 += pa.as_dvec3().dot(pb.as_dvec3().cross(pc.as_dvec3()));
        }
        let closed = !degenerate_only
            && directed.iter().all(|(&(a, b), &n)| n == 1 && directed.get(&(b, a)) == Some(&1))
            && volume6.abs() > 1e-12;
        out.push(MeshComponent { object: id, triangles, closed, inverted: closed && volume6 < 0.0, bounds });
    }
}

/// Triangle mesh helpers shared by the generator and the tests.
pub mod shapes {
    use bevy::math::Vec3;

    /// Positions, normals and triangles of one mesh in its own coordinates.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct MeshData {
        /// Vertex positions (metres).
        pub positions: Vec<Vec3>,
        /// Unit vertex normals, one per position.
        pub normals: Vec<Vec3>,
        /// Triangles as indices into `positions`; the helpers here wind them counter-clockwise seen
        /// from outside.
        pub triangles: Vec<[u32; 3]>,
    }

    impl MeshData {
        /// Appends another mesh.
        pub fn append(&mut self, other: &MeshData) {
            let base = self.positions.len() as u32;
            self.positions.extend_from_slice(&other.positions);
            self.normals.extend_from_slice(&other.normals);
            self.triangles.extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
        }

        /// Translated copy.
        pub fn translated(mut self, offset: Vec3) -> Self {
            for p in &mut self.positions {
                *p += offset;
            }
            self
        }

        /// Rotated about +Y by `yaw` radians.
        pub fn rotated_y(mut self, yaw: f32) -> Self {
            let q = bevy::math::Quat::from_rotation_y(yaw);
            for p in &mut self.positions {
                *p = q * *p;
            }
            for n in &mut self.normals {
                *n = q * *n;
            }
            self
        }

        /// Whether the mesh has no triangles.
        pub fn is_empty(&self) -> bool {
            self.triangles.is_empty()
        }
    }

    /// A closed axis-aligned box from `min` to `max` (flat normals, outward winding).
    pub fn cuboid(min: Vec3, max: Vec3) -> MeshData {
        let mut m = MeshData::default();
        let c = |x: bool, y: bool, z: bool| {
            Vec3::new(if x { max.x } else { min.x }, if y { max.y } else { min.y }, if z { max.z } else { min.z })
        };
        // Each face: normal and four corners counter-clockwise seen from outside.
        let faces: [(Vec3, [Vec3; 4]); 6] = [
            (Vec3::X, [c(true, false, false), c(true, true, false), c(true, true, true), c(true, false, true)]),
            (Vec3::NEG_X, [c(false, false, false), c(false, false, true), c(false, true, true), c(false, true, false)]),
            (Vec3::Y, [c(false, true, false), c(false, true, true), c(true, true, true), c(true, true, false)]),
            (Vec3::NEG_Y, [c(false, false, false), c(true, false, false), c(true, false, true), c(false, false, true)]),
            (Vec3::Z, [c(false, false, true), c(true, false, true), c(true, true, true), c(false, true, true)]),
            (Vec3::NEG_Z, [c(false, false, false), c(false, true, false), c(true, true, false), c(true, false, false)]),
        ];
        for (normal, corners) in faces {
            let base = m.positions.len() as u32;
            m.positions.extend_from_slice(&corners);
            m.normals.extend([normal; 4]);
            m.triangles.push([base, base + 1, base + 2]);
            m.triangles.push([base, base + 2, base + 3]);
        }
        m
    }

    /// A box given by its centre and full size.
    pub fn cuboid_centered(center: Vec3, size: Vec3) -> MeshData {
        cuboid(center - size * 0.5, center + size * 0.5)
    }

    /// A closed solid of revolution about +Y through a profile of (radius, height) rings, bottom to
    /// top. A ring of radius zero is a pole (one vertex); other end rings get flat caps.
    /// `segments` around.
    pub fn lathe(profile: &[(f32, f32)], segments: u32) -> MeshData {
        let mut m = MeshData::default();
        let segments = segments.max(3);
        let n = profile.len();
        if n < 2 {
            return m;
        }
        let dir = |s: u32| {
            let a = s as f32 / segments as f32 * std::f32::consts::TAU;
            (a.cos(), a.sin())
        };
        // First vertex of each ring; a pole has one vertex.
        let mut first = Vec::with_capacity(n);
        for (k, &(r, h)) in profile.iter().enumerate() {
            let (r0, h0) = profile[k.saturating_sub(1)];
            let (r1, h1) = profile[(k + 1).min(n - 1)];
            let (dr, dh) = (r1 - r0, h1 - h0);
            first.push(m.positions.len() as u32);
            if r <= 0.0 {
                m.positions.push(Vec3::new(0.0, h, 0.0));
                m.normals.push(if k == 0 { Vec3::NEG_Y } else { Vec3::Y });
                continue;
            }
            for s in 0..segments {
                let (c, sn) = dir(s);
                m.positions.push(Vec3::new(r * c, h, r * sn));
                m.normals.push(Vec3::new(dh * c, -dr, dh * sn).normalize_or(Vec3::Y));
            }
        }
        let pole = |k: usize| profile[k].0 <= 0.0;
        for k in 0..n - 1 {
            if pole(k) && pole(k + 1) {
                continue;
            }
            for s in 0..segments {
                let s1 = (s + 1) % segments;
                // Outward winding with angle increasing from +X towards +Z (seen from outside).
                match (pole(k), pole(k + 1)) {
                    (false, false) => {
                        let (a, b) = (first[k] + s, first[k] + s1);
                        let (c, d) = (first[k + 1] + s, first[k + 1] + s1);
                        m.triangles.push([a, c, d]);
                        m.triangles.push([a, d, b]);
                    }
                    (false, true) => m.triangles.push([first[k] + s, first[k + 1], first[k] + s1]),
                    (true, false) => m.triangles.push([first[k], first[k + 1] + s, first[k + 1] + s1]),
                    (true, true) => {}
                }
            }
        }
        // Flat caps on end rings that are not poles.
        for (ring, up) in [(0usize, false), (n - 1, true)] {
            let (r, h) = profile[ring];
            if r <= 0.0 {
                continue;
            }
            let centre = m.positions.len() as u32;
            let normal = if up { Vec3::Y } else { Vec3::NEG_Y };
            m.positions.push(Vec3::new(0.0, h, 0.0));
            m.normals.push(normal);
            let rim = m.positions.len() as u32;
            for s in 0..segments {
                let (c, sn) = dir(s);
                m.positions.push(Vec3::new(r * c, h, r * sn));
                m.normals.push(normal);
            }
            for s in 0..segments {
                let (a, b) = (rim + s, rim + (s + 1) % segments);
                if up { m.triangles.push([centre, b, a]) } else { m.triangles.push([centre, a, b]) }
            }
        }
        m
    }

    /// A closed cylinder of radius `r` from `y0` to `y1`.
    pub fn cylinder(r: f32, y0: f32, y1: f32, segments: u32) -> MeshData {
        lathe(&[(r, y0), (r, y1)], segments)
    }
}

#[cfg(test)]
mod tests {
    use super::shapes::*;
    use super::*;

    #[test]
    fn a_box_is_one_closed_outward_component() {
        let b = cuboid(Vec3::ZERO, Vec3::ONE);
        let scene = TriangleScene::from_triangles(b.positions, b.triangles).unwrap();
        let c = scene.components();
        assert_eq!(c.len(), 1);
        assert!(c[0].closed && !c[0].inverted);
    }

    #[test]
    fn lathe_solids_are_closed_and_outward() {
        for m in [cylinder(0.1, 0.0, 0.3, 12), lathe(&[(0.0, 0.0), (0.2, 0.1), (0.1, 0.3), (0.0, 0.4)], 9)] {
            let scene = TriangleScene::from_triangles(m.positions, m.triangles).unwrap();
            let c = scene.components();
            assert_eq!(c.len(), 1);
            assert!(c[0].closed, "not closed");
            assert!(!c[0].inverted, "inverted");
        }
    }

    #[test]
    fn an_open_quad_and_a_flipped_box_are_told_apart() {
        let mut scene = TriangleScene::new();
        let quad = [Vec3::ZERO, Vec3::X, Vec3::new(1.0, 0.0, 1.0), Vec3::Z];
        scene.add_object("floor", &quad, &[[0, 2, 1], [0, 3, 2]], Affine3A::IDENTITY).unwrap();
        let mut b = cuboid(Vec3::ZERO, Vec3::ONE);
        for t in &mut b.triangles {
            t.swap(1, 2);
        }
        scene.add_object("flipped", &b.positions, &b.triangles, Affine3A::from_translation(Vec3::Y * 3.0)).unwrap();
        let c = scene.components();
        assert_eq!(c.len(), 2);
        assert!(!c[0].closed);
        assert!(c[1].closed && c[1].inverted);
    }

    #[test]
    fn boxes_touching_at_a_corner_are_two_closed_pieces() {
        let mut m = cuboid(Vec3::ZERO, Vec3::ONE);
        m.append(&cuboid(Vec3::ONE, Vec3::splat(2.0)));
        let scene = TriangleScene::from_triangles(m.positions, m.triangles).unwrap();
        let c = scene.components();
        assert_eq!(c.len(), 2);
        assert!(c.iter().all(|c| c.closed));
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let mut scene = TriangleScene::new();
        assert!(scene.add_object("a", &[Vec3::ZERO], &[[0, 1, 2]], Affine3A::IDENTITY).is_err());
        assert!(scene.add_object("a", &[Vec3::NAN; 3], &[[0, 1, 2]], Affine3A::IDENTITY).is_err());
        assert!(scene.object(ObjectId(7)).is_err());
        assert!(check_training_seed(100_000).is_err());
        assert_eq!(check_training_seed(99_999).unwrap(), 99_999);
    }

    #[test]
    fn moving_and_removing_objects_keeps_other_ids_valid() {
        let mut scene = TriangleScene::new();
        let b = cuboid(Vec3::ZERO, Vec3::ONE);
        let a = scene.add_object("object:cup:a", &b.positions, &b.triangles, Affine3A::IDENTITY).unwrap();
        let c = scene.add_object("object:cup:c", &b.positions, &b.triangles, Affine3A::IDENTITY).unwrap();
        assert!(scene.object(a).unwrap().movable);
        assert_eq!(scene.object(a).unwrap().label, "cup");
        scene.set_object_transform(c, Affine3A::from_translation(Vec3::X * 5.0)).unwrap();
        assert!((scene.object_bounds(c).unwrap().min.x - 5.0).abs() < 1e-6);
        scene.remove_object(a).unwrap();
        assert!(scene.object(a).is_err());
        assert_eq!(scene.triangle_count(), 12);
        assert!((scene.object_bounds(c).unwrap().min.x - 5.0).abs() < 1e-6);
        assert!(scene.triangles().iter().flatten().all(|&i| (i as usize) < scene.positions().len()));
    }
}
