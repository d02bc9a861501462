//! A small writer for binary glTF 2.0 (`.glb`) files.
//!
//! [`GlbBuilder`] collects binary data (each accessor gets its own buffer view in the single BIN
//! chunk), meshes, PBR materials, a node hierarchy, skins and keyframe animations, and serializes them
//! as `gltf::json` (the gltf crate's own document types) in the crate's GLB framing. Adding things never fails; everything is checked once in
//! [`GlbBuilder::to_bytes`], which refuses to produce a file that glTF loaders would reject (dangling
//! indices, non-finite numbers, cyclic hierarchies, unsorted keyframe times, ...).
//!
//! Indices returned by the `add_*` methods are glTF indices: pass them on to the items that refer to
//! them (an accessor to a [`Primitive`], a mesh to a [`Node`], nodes to a [`Skin`], ...).

use std::io;
use std::path::Path;

use bevy::math::{Mat4, Quat, Vec3, Vec4};
use gltf::json;
use gltf::json::validation::{Checked, USize64};

/// GLB header (magic, version, length) plus the two chunk headers (length, type).
const GLB_OVERHEAD_BYTES: usize = 12 + 8 + 8;

const COMPONENT_U8: u32 = 5121;
const COMPONENT_U16: u32 = 5123;
const COMPONENT_U32: u32 = 5125;
const COMPONENT_F32: u32 = 5126;

/// Why a glTF file could not be produced.
#[derive(Debug, thiserror::Error)]
pub enum GlbError {
    /// An item refers to another item that does not exist.
    #[error("{what} refers to index {index}, but only {available} exist")]
    InvalidReference {
        /// The referring item and field, e.g. `node 3 (hips) mesh`.
        what: String,
        /// The index it holds.
        index: usize,
        /// How many items of the referred kind exist (valid indices are `0..available`).
        available: usize,
    },
    /// Data that glTF requires to be finite holds a NaN or an infinity.
    #[error("{0} contains a non-finite value")]
    NonFinite(String),
    /// Data that is well-referenced but not valid glTF (empty accessors, mismatched counts,
    /// unsorted keyframe times, a node with two parents, ...).
    #[error("invalid glTF content: {0}")]
    InvalidContent(String),
    /// The file would exceed the 4 GiB a GLB length field can describe.
    #[error("the GLB file would be {0} bytes, more than its 32-bit length field can describe")]
    TooLarge(usize),
    /// The JSON document could not be encoded.
    #[error("cannot encode the glTF JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The GLB framing failed.
    #[error("cannot frame the GLB: {0}")]
    Framing(String),
    /// Writing the file failed.
    #[error(transparent)]
    Io(#[from] io::Error),
}

impl From<GlbError> for io::Error {
    fn from(error: GlbError) -> Self {
        match error {
            GlbError::Io(inner) => inner,
            other => io::Error::new(io::ErrorKind::InvalidData, other),
        }
    }
}

/// A PBR metallic-roughness material with constant factors (no textures).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Material name, written to the file.
    pub name: String,
    /// Linear RGBA.
    pub base_color: [f32; 4],
    /// Metallic factor (0 = dielectric, 1 = metal).
    pub metallic: f32,
    /// Perceptual roughness factor (0 = mirror-smooth, 1 = fully rough).
    pub roughness: f32,
    /// Whether back faces are rendered too (glTF `doubleSided`).
    pub double_sided: bool,
}

impl Material {
    /// An opaque dielectric of the given linear RGB colour and roughness.
    pub fn new(name: impl Into<String>, base_color: [f32; 3], roughness: f32) -> Self {
        Self {
            name: name.into(),
            base_color: [base_color[0], base_color[1], base_color[2], 1.0],
            metallic: 0.0,
            roughness,
            double_sided: false,
        }
    }

    /// Sets the metallic factor (0 = dielectric, 1 = metal).
    pub fn with_metallic(mut self, metallic: f32) -> Self {
        self.metallic = metallic;
        self
    }

    /// Renders back faces too.
    pub fn with_double_sided(mut self, double_sided: bool) -> Self {
        self.double_sided = double_sided;
        self
    }
}

/// One triangle-list primitive of a mesh; every field is an accessor index.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Primitive {
    /// `POSITION`: a VEC3 f32 accessor (written with the min/max glTF requires).
    pub positions: usize,
    /// `NORMAL`: a VEC3 f32 accessor of unit vectors.
    pub normals: Option<usize>,
    /// `JOINTS_0`: a VEC4 u8 or u16 accessor of indices into the skin's joint list.
    pub joints: Option<usize>,
    /// `WEIGHTS_0`: a VEC4 f32 accessor whose rows sum to 1.
    pub weights: Option<usize>,
    /// Triangle indices: a SCALAR u16 or u32 accessor; without it the vertices are the triangles.
    pub indices: Option<usize>,
    /// Material index.
    pub material: Option<usize>,
}

impl Primitive {
    /// A primitive with only positions; add the rest with the `with_*` methods.
    pub fn new(positions: usize) -> Self {
        Self { positions, normals: None, joints: None, weights: None, indices: None, material: None }
    }

    /// Sets the `NORMAL` accessor.
    pub fn with_normals(mut self, normals: usize) -> Self {
        self.normals = Some(normals);
        self
    }

    /// Skinning attributes: `JOINTS_0` and `WEIGHTS_0`.
    pub fn with_skinning(mut self, joints: usize, weights: usize) -> Self {
        self.joints = Some(joints);
        self.weights = Some(weights);
        self
    }

    /// Sets the triangle index accessor.
    pub fn with_indices(mut self, indices: usize) -> Self {
        self.indices = Some(indices);
        self
    }

    /// Sets the material index.
    pub fn with_material(mut self, material: usize) -> Self {
        self.material = Some(material);
        self
    }
}

/// A scene-graph node. Unset transform components mean the glTF defaults (no translation, identity
/// rotation, unit scale).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Node {
    /// Node name; `None` writes an unnamed node.
    pub name: Option<String>,
    /// Translation relative to the parent; `None` is no translation.
    pub translation: Option<Vec3>,
    /// Rotation relative to the parent; `None` is the identity.
    pub rotation: Option<Quat>,
    /// Scale relative to the parent; `None` is unit scale.
    pub scale: Option<Vec3>,
    /// Node indices; each node may have at most one parent.
    pub children: Vec<usize>,
    /// Mesh index drawn at this node.
    pub mesh: Option<usize>,
    /// Skin index; only meaningful together with `mesh`.
    pub skin: Option<usize>,
    /// Application data (glTF `extras`), e.g. a scene's metadata on its root.
    pub extras: Option<serde_json::Value>,
}

impl Node {
    /// A named node with the default transform and nothing attached.
    pub fn named(name: impl Into<String>) -> Self {
        Self { name: Some(name.into()), ..Self::default() }
    }

    /// Sets the translation relative to the parent.
    pub fn with_translation(mut self, translation: Vec3) -> Self {
        self.translation = Some(translation);
        self
    }

    /// Sets the rotation relative to the parent.
    pub fn with_rotation(mut self, rotation: Quat) -> Self {
        self.rotation = Some(rotation);
        self
    }

    /// Sets the scale relative to the parent.
    pub fn with_scale(mut self, scale: Vec3) -> Self {
        self.scale = Some(scale);
        self
    }

    /// Sets the child node indices.
    pub fn with_children(mut self, children: Vec<usize>) -> Self {
        self.children = children;
        self
    }

    /// Attaches a mesh.
    pub fn with_mesh(mut self, mesh: usize) -> Self {
        self.mesh = Some(mesh);
        self
    }

    /// Attaches a skin (the node must also have a mesh).
    pub fn with_skin(mut self, skin: usize) -> Self {
        self.skin = Some(skin);
        self
    }

    /// Attaches application data (written as the node's `extras`).
    pub fn with_extras(mut self, extras: serde_json::Value) -> Self {
        self.extras = Some(extras);
        self
    }
}

/// A skin: the joint nodes a skinned mesh's `JOINTS_0` indices refer to.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Skin {
    /// Skin name; `None` writes an unnamed skin.
    pub name: Option<String>,
    /// Node indices; `JOINTS_0` value `i` means `joints[i]`.
    pub joints: Vec<usize>,
    /// One matrix per joint (the inverse of its bind-pose world transform), or empty for identities.
    pub inverse_bind_matrices: Vec<Mat4>,
    /// The common root of the joint hierarchy.
    pub skeleton: Option<usize>,
}

/// How an animation sampler interpolates between keyframes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Interpolation {
    /// Linear interpolation (a slerp for rotations); the default.
    #[default]
    Linear,
    /// Each keyframe's value holds until the next keyframe.
    Step,
}

impl Interpolation {
    fn as_gltf(self) -> json::animation::Interpolation {
        match self {
            Interpolation::Linear => json::animation::Interpolation::Linear,
            Interpolation::Step => json::animation::Interpolation::Step,
        }
    }
}

/// Keyframe values of one animated node property, one per keyframe time.
#[derive(Clone, Debug, PartialEq)]
pub enum ChannelValues {
    /// Node translations.
    Translation(Vec<Vec3>),
    /// Node rotations.
    Rotation(Vec<Quat>),
    /// Node scales.
    Scale(Vec<Vec3>),
}

impl ChannelValues {
    fn len(&self) -> usize {
        match self {
            ChannelValues::Translation(v) | ChannelValues::Scale(v) => v.len(),
            ChannelValues::Rotation(v) => v.len(),
        }
    }

    fn target_path(&self) -> json::animation::Property {
        match self {
            ChannelValues::Translation(_) => json::animation::Property::Translation,
            ChannelValues::Rotation(_) => json::animation::Property::Rotation,
            ChannelValues::Scale(_) => json::animation::Property::Scale,
        }
    }
}

/// One animated property of one node.
#[derive(Clone, Debug, PartialEq)]
pub struct AnimationChannel {
    /// Index of the animated node.
    pub node: usize,
    /// Keyframe times in seconds, strictly increasing.
    pub times: Vec<f32>,
    /// The property animated and its value at each keyframe, as many as `times`.
    pub values: ChannelValues,
    /// How values are interpolated between keyframes.
    pub interpolation: Interpolation,
}

impl AnimationChannel {
    /// Linearly interpolated node translations.
    pub fn translation(node: usize, times: Vec<f32>, values: Vec<Vec3>) -> Self {
        Self { node, times, values: ChannelValues::Translation(values), interpolation: Interpolation::Linear }
    }

    /// Spherically interpolated node rotations (glTF's LINEAR for rotations is a slerp).
    pub fn rotation(node: usize, times: Vec<f32>, values: Vec<Quat>) -> Self {
        Self { node, times, values: ChannelValues::Rotation(values), interpolation: Interpolation::Linear }
    }

    /// Linearly interpolated node scales.
    pub fn scale(node: usize, times: Vec<f32>, values: Vec<Vec3>) -> Self {
        Self { node, times, values: ChannelValues::Scale(values), interpolation: Interpolation::Linear }
    }

    /// Sets how the sampler interpolates between keyframes.
    pub fn with_interpolation(mut self, interpolation: Interpolation) -> Self {
        self.interpolation = interpolation;
        self
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum AccessorShape {
    Scalar,
    Vec3,
    Vec4,
    Mat4,
}

impl AccessorShape {
    fn as_gltf(self) -> json::accessor::Type {
        match self {
            AccessorShape::Scalar => json::accessor::Type::Scalar,
            AccessorShape::Vec3 => json::accessor::Type::Vec3,
            AccessorShape::Vec4 => json::accessor::Type::Vec4,
            AccessorShape::Mat4 => json::accessor::Type::Mat4,
        }
    }

    fn components(self) -> usize {
        match self {
            AccessorShape::Scalar => 1,
            AccessorShape::Vec3 => 3,
            AccessorShape::Vec4 => 4,
            AccessorShape::Mat4 => 16,
        }
    }
}

/// Bookkeeping for one accessor and its (exclusive) buffer view.
#[derive(Clone, Debug)]
struct AccessorRecord {
    component_type: u32,
    shape: AccessorShape,
    count: usize,
    byte_offset: usize,
    byte_length: usize,
    /// Per-component bounds, written for float accessors.
    bounds: Option<(Vec<f32>, Vec<f32>)>,
    /// Largest value of an integer accessor, to check indices against what they index.
    max_integer: Option<u32>,
}

#[derive(Clone, Debug)]
struct MeshRecord {
    name: String,
    primitives: Vec<Primitive>,
}

#[derive(Clone, Debug)]
struct SkinRecord {
    name: Option<String>,
    joints: Vec<usize>,
    inverse_bind_matrices: Option<usize>,
    inverse_bind_matrix_count: usize,
    skeleton: Option<usize>,
}

#[derive(Clone, Debug)]
struct ChannelRecord {
    node: usize,
    path: json::animation::Property,
    input: usize,
    output: usize,
    interpolation: Interpolation,
}

#[derive(Clone, Debug)]
struct AnimationRecord {
    name: String,
    channels: Vec<ChannelRecord>,
}

/// Builds a binary glTF 2.0 file in memory. See the [module docs](self).
#[derive(Clone, Debug, Default)]
pub struct GlbBuilder {
    bin: Vec<u8>,
    accessors: Vec<AccessorRecord>,
    materials: Vec<Material>,
    meshes: Vec<MeshRecord>,
    nodes: Vec<Node>,
    skins: Vec<SkinRecord>,
    animations: Vec<AnimationRecord>,
    scene_roots: Option<Vec<usize>>,
    /// Keyframe time arrays already written, so channels sampled at the same times share one input
    /// accessor (typical for exported clips: every joint is keyed on every frame).
    time_accessors: Vec<(Vec<f32>, usize)>,
    /// Problems found while adding data; reported by `to_bytes` so that adding stays infallible.
    deferred_errors: Vec<DeferredError>,
}

impl GlbBuilder {
    /// An empty file.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of nodes added so far (the index the next [`GlbBuilder::add_node`] returns).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    // ---- accessors -----------------------------------------------------------------------------

    /// A SCALAR f32 accessor (with min/max, as animation inputs require).
    pub fn add_f32s(&mut self, values: &[f32]) -> usize {
        self.push_float_accessor("f32 scalars", AccessorShape::Scalar, values)
    }

    /// A VEC3 f32 accessor (with min/max, as `POSITION` requires).
    pub fn add_vec3s(&mut self, values: &[Vec3]) -> usize {
        let flat: Vec<f32> = values.iter().flat_map(|v| v.to_array()).collect();
        self.push_float_accessor("vec3s", AccessorShape::Vec3, &flat)
    }

    /// A VEC4 f32 accessor (e.g. `WEIGHTS_0`).
    pub fn add_vec4s(&mut self, values: &[Vec4]) -> usize {
        let flat: Vec<f32> = values.iter().flat_map(|v| v.to_array()).collect();
        self.push_float_accessor("vec4s", AccessorShape::Vec4, &flat)
    }

    /// A VEC4 f32 accessor from arrays (e.g. `WEIGHTS_0`).
    pub fn add_f32x4s(&mut self, values: &[[f32; 4]]) -> usize {
        let flat: Vec<f32> = values.iter().flatten().copied().collect();
        self.push_float_accessor("vec4s", AccessorShape::Vec4, &flat)
    }

    /// A VEC4 f32 accessor of quaternions in glTF's `[x, y, z, w]` order.
    pub fn add_quats(&mut self, values: &[Quat]) -> usize {
        let flat: Vec<f32> = values.iter().flat_map(|q| q.to_array()).collect();
        self.push_float_accessor("quaternions", AccessorShape::Vec4, &flat)
    }

    /// A MAT4 f32 accessor (column-major, as glTF and glam both store matrices).
    pub fn add_mat4s(&mut self, values: &[Mat4]) -> usize {
        let flat: Vec<f32> = values.iter().flat_map(|m| m.to_cols_array()).collect();
        self.push_float_accessor("matrices", AccessorShape::Mat4, &flat)
    }

    /// A SCALAR u16 accessor of triangle indices.
    pub fn add_u16_indices(&mut self, indices: &[u16]) -> usize {
        let bytes: Vec<u8> = indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        let max = indices.iter().copied().max().map(u32::from);
        self.push_accessor("u16 indices", COMPONENT_U16, AccessorShape::Scalar, indices.len(), &bytes, None, max)
    }

    /// A SCALAR u32 accessor of triangle indices.
    pub fn add_u32_indices(&mut self, indices: &[u32]) -> usize {
        let bytes: Vec<u8> = indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        let max = indices.iter().copied().max();
        self.push_accessor("u32 indices", COMPONENT_U32, AccessorShape::Scalar, indices.len(), &bytes, None, max)
    }

    /// A VEC4 u8 accessor of skin joint indices (`JOINTS_0`).
    pub fn add_u8_joints(&mut self, joints: &[[u8; 4]]) -> usize {
        let bytes: Vec<u8> = joints.iter().flatten().copied().collect();
        let max = joints.iter().flatten().copied().max().map(u32::from);
        self.push_accessor("u8 joints", COMPONENT_U8, AccessorShape::Vec4, joints.len(), &bytes, None, max)
    }

    /// A VEC4 u16 accessor of skin joint indices (`JOINTS_0`).
    pub fn add_u16_joints(&mut self, joints: &[[u16; 4]]) -> usize {
        let bytes: Vec<u8> = joints.iter().flatten().flat_map(|j| j.to_le_bytes()).collect();
        let max = joints.iter().flatten().copied().max().map(u32::from);
        self.push_accessor("u16 joints", COMPONENT_U16, AccessorShape::Vec4, joints.len(), &bytes, None, max)
    }

    fn push_float_accessor(&mut self, label: &str, shape: AccessorShape, components: &[f32]) -> usize {
        let width = shape.components();
        let count = components.len() / width;
        let index = self.accessors.len();
        if components.iter().any(|c| !c.is_finite()) {
            self.deferred_errors.push(DeferredError::NonFinite(format!("accessor {index} ({label})")));
        }
        let mut min = vec![f32::INFINITY; width];
        let mut max = vec![f32::NEG_INFINITY; width];
        for row in components.chunks_exact(width) {
            for (c, value) in row.iter().enumerate() {
                min[c] = min[c].min(*value);
                max[c] = max[c].max(*value);
            }
        }
        let bytes: Vec<u8> = components.iter().flat_map(|c| c.to_le_bytes()).collect();
        let bounds = (count > 0).then_some((min, max));
        self.push_accessor(label, COMPONENT_F32, shape, count, &bytes, bounds, None)
    }

    #[allow(clippy::too_many_arguments)]
    fn push_accessor(
        &mut self,
        label: &str,
        component_type: u32,
        shape: AccessorShape,
        count: usize,
        bytes: &[u8],
        bounds: Option<(Vec<f32>, Vec<f32>)>,
        max_integer: Option<u32>,
    ) -> usize {
        let index = self.accessors.len();
        if count == 0 {
            self.deferred_errors.push(DeferredError::InvalidContent(format!("accessor {index} ({label}) is empty")));
        }
        // Every buffer view starts on a 4-byte boundary, which satisfies the alignment of every
        // component type and glTF's rule that vertex attribute elements be 4-byte aligned.
        pad_to_four(&mut self.bin, 0);
        let byte_offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.accessors.push(AccessorRecord {
            component_type,
            shape,
            count,
            byte_offset,
            byte_length: bytes.len(),
            bounds,
            max_integer,
        });
        index
    }

    // ---- materials, meshes, nodes, skins, animations, scene -------------------------------------

    /// Adds a material; returns its index.
    pub fn add_material(&mut self, material: Material) -> usize {
        self.materials.push(material);
        self.materials.len() - 1
    }

    /// Adds a mesh made of `primitives`; returns its index.
    pub fn add_mesh(&mut self, name: impl Into<String>, primitives: Vec<Primitive>) -> usize {
        self.meshes.push(MeshRecord { name: name.into(), primitives });
        self.meshes.len() - 1
    }

    /// Adds a node; returns its index.
    pub fn add_node(&mut self, node: Node) -> usize {
        self.nodes.push(node);
        self.nodes.len() - 1
    }

    /// Appends `child` to `parent`'s children (both must be added already; checked on output).
    pub fn add_child(&mut self, parent: usize, child: usize) {
        match self.nodes.get_mut(parent) {
            Some(node) => node.children.push(child),
            None => self.deferred_errors.push(DeferredError::InvalidReference {
                what: format!("add_child(parent {parent}, child {child})"),
                index: parent,
                available: self.nodes.len(),
            }),
        }
    }

    /// Adds a skin, writing its inverse bind matrices (if any) to the binary chunk.
    pub fn add_skin(&mut self, skin: Skin) -> usize {
        let inverse_bind_matrices =
            (!skin.inverse_bind_matrices.is_empty()).then(|| self.add_mat4s(&skin.inverse_bind_matrices));
        self.skins.push(SkinRecord {
            name: skin.name,
            joints: skin.joints,
            inverse_bind_matrices,
            inverse_bind_matrix_count: skin.inverse_bind_matrices.len(),
            skeleton: skin.skeleton,
        });
        self.skins.len() - 1
    }

    /// Adds an animation, one sampler per channel. Channels keyed at identical times share their
    /// input accessor.
    pub fn add_animation(&mut self, name: impl Into<String>, channels: Vec<AnimationChannel>) -> usize {
        let name = name.into();
        let index = self.animations.len();
        if channels.is_empty() {
            self.deferred_errors
                .push(DeferredError::InvalidContent(format!("animation {index} ({name}) has no channels")));
        }
        let mut records = Vec::with_capacity(channels.len());
        for (c, channel) in channels.into_iter().enumerate() {
            let label = format!("animation {index} ({name}) channel {c}");
            if channel.times.len() != channel.values.len() {
                self.deferred_errors.push(DeferredError::InvalidContent(format!(
                    "{label} has {} keyframe times but {} values",
                    channel.times.len(),
                    channel.values.len()
                )));
            }
            if channel.times.windows(2).any(|w| w[0].partial_cmp(&w[1]) != Some(std::cmp::Ordering::Less)) {
                self.deferred_errors.push(DeferredError::InvalidContent(format!(
                    "{label}: keyframe times are not strictly increasing"
                )));
            }
            let input = self.time_accessor(&channel.times);
            let output = match &channel.values {
                ChannelValues::Translation(v) | ChannelValues::Scale(v) => self.add_vec3s(v),
                ChannelValues::Rotation(v) => self.add_quats(v),
            };
            records.push(ChannelRecord {
                node: channel.node,
                path: channel.values.target_path(),
                input,
                output,
                interpolation: channel.interpolation,
            });
        }
        self.animations.push(AnimationRecord { name, channels: records });
        index
    }

    fn time_accessor(&mut self, times: &[f32]) -> usize {
        if let Some((_, accessor)) = self.time_accessors.iter().find(|(t, _)| t.as_slice() == times) {
            return *accessor;
        }
        let accessor = self.add_f32s(times);
        self.time_accessors.push((times.to_vec(), accessor));
        accessor
    }

    /// Sets the root nodes of the (single) scene. Without this call the scene holds every node that
    /// has no parent.
    pub fn set_scene_roots(&mut self, roots: Vec<usize>) {
        self.scene_roots = Some(roots);
    }

    /// Adds a root node to the scene roots already set (the humanoid's, say).
    pub fn add_scene_root(&mut self, root: usize) {
        self.scene_roots.get_or_insert_with(Vec::new).push(root);
    }

    // ---- output ---------------------------------------------------------------------------------

    /// Validates everything added and serializes it as a GLB file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, GlbError> {
        let parents = self.validate()?;
        let roots = match &self.scene_roots {
            Some(roots) => roots.clone(),
            None => (0..self.nodes.len()).filter(|n| parents[*n].is_none()).collect(),
        };
        let json = json::serialize::to_vec(&self.json_document(roots)?)?;
        let total = GLB_OVERHEAD_BYTES + json.len().next_multiple_of(4) + self.bin.len().next_multiple_of(4);
        if u32::try_from(total).is_err() {
            return Err(GlbError::TooLarge(total));
        }
        let glb = gltf::binary::Glb {
            header: gltf::binary::Header { magic: *b"glTF", version: 2, length: total as u32 },
            json: json.into(),
            bin: (!self.bin.is_empty()).then(|| self.bin.as_slice().into()),
        };
        glb.to_vec().map_err(|e| GlbError::Framing(e.to_string()))
    }

    /// Validates, serializes and writes the file.
    pub fn write(&self, path: &Path) -> Result<(), GlbError> {
        let bytes = self.to_bytes()?;
        std::fs::write(path, bytes)?;
        Ok(())
    }

    /// Checks every cross-reference and invariant; returns each node's parent.
    fn validate(&self) -> Result<Vec<Option<usize>>, GlbError> {
        if let Some(first) = self.deferred_errors.first() {
            return Err(first.clone().into());
        }
        let check = |what: &dyn Fn() -> String, index: usize, available: usize| {
            if index < available { Ok(()) } else { Err(GlbError::InvalidReference { what: what(), index, available }) }
        };
        let accessor_count = self.accessors.len();

        for (m, mesh) in self.meshes.iter().enumerate() {
            if mesh.primitives.is_empty() {
                return Err(GlbError::InvalidContent(format!("mesh {m} ({}) has no primitives", mesh.name)));
            }
            for (p, primitive) in mesh.primitives.iter().enumerate() {
                let label = format!("mesh {m} ({}) primitive {p}", mesh.name);
                let attributes = [
                    ("POSITION", Some(primitive.positions)),
                    ("NORMAL", primitive.normals),
                    ("JOINTS_0", primitive.joints),
                    ("WEIGHTS_0", primitive.weights),
                ];
                for (attribute, accessor) in attributes {
                    if let Some(a) = accessor {
                        check(&|| format!("{label} {attribute}"), a, accessor_count)?;
                    }
                }
                let position = &self.accessors[primitive.positions];
                let expect = |attribute: &str, accessor: Option<usize>, shapes: &[(u32, AccessorShape)]| {
                    let Some(a) = accessor else { return Ok(()) };
                    let record = &self.accessors[a];
                    if !shapes.contains(&(record.component_type, record.shape)) {
                        return Err(GlbError::InvalidContent(format!(
                            "{label} {attribute} uses accessor {a} of the wrong type"
                        )));
                    }
                    if record.count != position.count {
                        return Err(GlbError::InvalidContent(format!(
                            "{label} {attribute} has {} elements but POSITION has {}",
                            record.count, position.count
                        )));
                    }
                    Ok(())
                };
                expect("POSITION", Some(primitive.positions), &[(COMPONENT_F32, AccessorShape::Vec3)])?;
                expect("NORMAL", primitive.normals, &[(COMPONENT_F32, AccessorShape::Vec3)])?;
                expect(
                    "JOINTS_0",
                    primitive.joints,
                    &[(COMPONENT_U8, AccessorShape::Vec4), (COMPONENT_U16, AccessorShape::Vec4)],
                )?;
                expect("WEIGHTS_0", primitive.weights, &[(COMPONENT_F32, AccessorShape::Vec4)])?;
                if primitive.joints.is_some() != primitive.weights.is_some() {
                    return Err(GlbError::InvalidContent(format!(
                        "{label} needs both JOINTS_0 and WEIGHTS_0 or neither"
                    )));
                }
                if let Some(i) = primitive.indices {
                    check(&|| format!("{label} indices"), i, accessor_count)?;
                    let record = &self.accessors[i];
                    let integer_scalar = record.shape == AccessorShape::Scalar
                        && matches!(record.component_type, COMPONENT_U16 | COMPONENT_U32);
                    if !integer_scalar || !record.count.is_multiple_of(3) {
                        return Err(GlbError::InvalidContent(format!(
                            "{label} indices must be u16/u32 scalars, three per triangle"
                        )));
                    }
                    if let Some(max) = record.max_integer {
                        check(&|| format!("{label} indices"), max as usize, position.count)?;
                    }
                } else if !position.count.is_multiple_of(3) {
                    return Err(GlbError::InvalidContent(format!(
                        "{label} has no indices and a vertex count that is not a multiple of 3"
                    )));
                }
                if let Some(material) = primitive.material {
                    check(&|| format!("{label} material"), material, self.materials.len())?;
                }
            }
        }

        for (m, material) in self.materials.iter().enumerate() {
            let factors = [material.metallic, material.roughness];
            if material.base_color.iter().chain(&factors).any(|v| !v.is_finite()) {
                return Err(GlbError::NonFinite(format!("material {m} ({})", material.name)));
            }
        }

        let node_count = self.nodes.len();
        let mut parents: Vec<Option<usize>> = vec![None; node_count];
        for (n, node) in self.nodes.iter().enumerate() {
            let label = || format!("node {n} ({})", node.name.as_deref().unwrap_or("unnamed"));
            let finite = node.translation.is_none_or(|t| t.is_finite())
                && node.rotation.is_none_or(|r| r.is_finite())
                && node.scale.is_none_or(|s| s.is_finite());
            if !finite {
                return Err(GlbError::NonFinite(label()));
            }
            for &child in &node.children {
                check(&|| format!("{} child", label()), child, node_count)?;
                if parents[child].is_some() || child == n {
                    return Err(GlbError::InvalidContent(format!("node {child} has more than one parent")));
                }
                parents[child] = Some(n);
            }
            if let Some(mesh) = node.mesh {
                check(&|| format!("{} mesh", label()), mesh, self.meshes.len())?;
            }
            if let Some(skin) = node.skin {
                check(&|| format!("{} skin", label()), skin, self.skins.len())?;
                let Some(mesh) = node.mesh else {
                    return Err(GlbError::InvalidContent(format!("{} has a skin but no mesh", label())));
                };
                let joint_count = self.skins[skin].joints.len();
                for primitive in &self.meshes[mesh].primitives {
                    if let Some(max) = primitive.joints.and_then(|j| self.accessors[j].max_integer) {
                        check(&|| format!("{} JOINTS_0", label()), max as usize, joint_count)?;
                    }
                }
            }
        }
        // With at most one parent each, the hierarchy is a forest exactly when every node can be
        // reached from a parentless one; whatever cannot is on a cycle.
        let mut reached = vec![false; node_count];
        let mut stack: Vec<usize> = (0..node_count).filter(|n| parents[*n].is_none()).collect();
        while let Some(n) = stack.pop() {
            reached[n] = true;
            stack.extend(self.nodes[n].children.iter().copied());
        }
        if let Some(n) = reached.iter().position(|r| !r) {
            return Err(GlbError::InvalidContent(format!("node {n} is part of a cycle in the hierarchy")));
        }

        for (s, skin) in self.skins.iter().enumerate() {
            if skin.joints.is_empty() {
                return Err(GlbError::InvalidContent(format!("skin {s} has no joints")));
            }
            for &joint in &skin.joints {
                check(&|| format!("skin {s} joint"), joint, node_count)?;
            }
            let mut sorted = skin.joints.clone();
            sorted.sort_unstable();
            if sorted.windows(2).any(|w| w[0] == w[1]) {
                return Err(GlbError::InvalidContent(format!("skin {s} lists a joint twice")));
            }
            if let Some(root) = skin.skeleton {
                check(&|| format!("skin {s} skeleton"), root, node_count)?;
            }
            if skin.inverse_bind_matrices.is_some() && skin.inverse_bind_matrix_count != skin.joints.len() {
                return Err(GlbError::InvalidContent(format!(
                    "skin {s} has {} joints but {} inverse bind matrices",
                    skin.joints.len(),
                    skin.inverse_bind_matrix_count
                )));
            }
        }

        for (a, animation) in self.animations.iter().enumerate() {
            for channel in &animation.channels {
                check(&|| format!("animation {a} ({}) channel", animation.name), channel.node, node_count)?;
            }
        }

        if let Some(roots) = &self.scene_roots {
            for (i, &root) in roots.iter().enumerate() {
                check(&|| "scene root".to_string(), root, node_count)?;
                if parents[root].is_some() || roots[..i].contains(&root) {
                    return Err(GlbError::InvalidContent(format!("scene root {root} has a parent or is listed twice")));
                }
            }
        }
        Ok(parents)
    }

    /// The document as the gltf crate's JSON types: one buffer (the BIN chunk), one buffer view
    /// per accessor, one scene.
    fn json_document(&self, scene_roots: Vec<usize>) -> Result<json::Root, GlbError> {
        fn index<T>(i: usize) -> json::Index<T> {
            json::Index::new(i as u32)
        }
        // A buffer view's target is a hint for GPU uploads; derive it from how meshes use it.
        let mut targets: Vec<Option<json::buffer::Target>> = vec![None; self.accessors.len()];
        for primitive in self.meshes.iter().flat_map(|m| &m.primitives) {
            let attributes = [primitive.normals, primitive.joints, primitive.weights];
            for a in std::iter::once(primitive.positions).chain(attributes.into_iter().flatten()) {
                targets[a] = Some(json::buffer::Target::ArrayBuffer);
            }
            if let Some(i) = primitive.indices {
                targets[i] = Some(json::buffer::Target::ElementArrayBuffer);
            }
        }
        let mut root = json::Root {
            asset: json::Asset {
                generator: Some(concat!("bevy_hosig ", env!("CARGO_PKG_VERSION")).into()),
                ..Default::default()
            },
            scene: Some(index(0)),
            ..Default::default()
        };
        if !self.bin.is_empty() {
            root.buffers.push(json::Buffer {
                byte_length: USize64(self.bin.len() as u64),
                name: None,
                uri: None,
                extensions: None,
                extras: Default::default(),
            });
        }
        for (i, (a, target)) in self.accessors.iter().zip(&targets).enumerate() {
            root.buffer_views.push(json::buffer::View {
                buffer: index(0),
                byte_length: USize64(a.byte_length as u64),
                byte_offset: Some(USize64(a.byte_offset as u64)),
                byte_stride: None,
                name: None,
                target: target.map(Checked::Valid),
                extensions: None,
                extras: Default::default(),
            });
            let component = match a.component_type {
                COMPONENT_U8 => json::accessor::ComponentType::U8,
                COMPONENT_U16 => json::accessor::ComponentType::U16,
                COMPONENT_U32 => json::accessor::ComponentType::U32,
                _ => json::accessor::ComponentType::F32,
            };
            root.accessors.push(json::Accessor {
                buffer_view: Some(index(i)),
                byte_offset: None,
                count: USize64(a.count as u64),
                component_type: Checked::Valid(json::accessor::GenericComponentType(component)),
                extensions: None,
                extras: Default::default(),
                type_: Checked::Valid(a.shape.as_gltf()),
                min: a.bounds.as_ref().map(|b| serde_json::json!(b.0)),
                max: a.bounds.as_ref().map(|b| serde_json::json!(b.1)),
                name: None,
                normalized: false,
                sparse: None,
            });
        }
        for m in &self.materials {
            root.materials.push(json::Material {
                name: Some(m.name.clone()),
                pbr_metallic_roughness: json::material::PbrMetallicRoughness {
                    base_color_factor: json::material::PbrBaseColorFactor(m.base_color),
                    metallic_factor: json::material::StrengthFactor(m.metallic),
                    roughness_factor: json::material::StrengthFactor(m.roughness),
                    ..Default::default()
                },
                double_sided: m.double_sided,
                ..Default::default()
            });
        }
        for m in &self.meshes {
            let primitives = m
                .primitives
                .iter()
                .map(|p| {
                    use json::mesh::Semantic;
                    let mut attributes = std::collections::BTreeMap::new();
                    attributes.insert(Checked::Valid(Semantic::Positions), index(p.positions));
                    for (semantic, a) in [
                        (Semantic::Normals, p.normals),
                        (Semantic::Joints(0), p.joints),
                        (Semantic::Weights(0), p.weights),
                    ] {
                        if let Some(a) = a {
                            attributes.insert(Checked::Valid(semantic), index(a));
                        }
                    }
                    json::mesh::Primitive {
                        attributes,
                        extensions: None,
                        extras: Default::default(),
                        indices: p.indices.map(index),
                        material: p.material.map(index),
                        mode: Checked::Valid(json::mesh::Mode::Triangles),
                        targets: None,
                    }
                })
                .collect();
            root.meshes.push(json::Mesh {
                extensions: None,
                extras: Default::default(),
                name: Some(m.name.clone()),
                primitives,
                weights: None,
            });
        }
        for n in &self.nodes {
            let extras = match &n.extras {
                Some(v) => Some(serde_json::value::to_raw_value(v)?),
                None => None,
            };
            root.nodes.push(json::Node {
                children: (!n.children.is_empty()).then(|| n.children.iter().copied().map(index).collect()),
                extras,
                mesh: n.mesh.map(index),
                name: n.name.clone(),
                rotation: n.rotation.map(|r| json::scene::UnitQuaternion(r.to_array())),
                scale: n.scale.map(|s| s.to_array()),
                translation: n.translation.map(|t| t.to_array()),
                skin: n.skin.map(index),
                ..Default::default()
            });
        }
        for s in &self.skins {
            root.skins.push(json::Skin {
                extensions: None,
                extras: Default::default(),
                inverse_bind_matrices: s.inverse_bind_matrices.map(index),
                joints: s.joints.iter().copied().map(index).collect(),
                name: s.name.clone(),
                skeleton: s.skeleton.map(index),
            });
        }
        for a in &self.animations {
            let channels = a
                .channels
                .iter()
                .enumerate()
                .map(|(i, c)| json::animation::Channel {
                    sampler: index(i),
                    target: json::animation::Target {
                        extensions: None,
                        extras: Default::default(),
                        node: index(c.node),
                        path: Checked::Valid(c.path),
                    },
                    extensions: None,
                    extras: Default::default(),
                })
                .collect();
            let samplers = a
                .channels
                .iter()
                .map(|c| json::animation::Sampler {
                    extensions: None,
                    extras: Default::default(),
                    input: index(c.input),
                    interpolation: Checked::Valid(c.interpolation.as_gltf()),
                    output: index(c.output),
                })
                .collect();
            root.animations.push(json::Animation {
                extensions: None,
                extras: Default::default(),
                channels,
                name: Some(a.name.clone()),
                samplers,
            });
        }
        root.scenes.push(json::Scene {
            extensions: None,
            extras: Default::default(),
            name: None,
            nodes: scene_roots.into_iter().map(index).collect(),
        });
        Ok(root)
    }
}

/// A problem noticed while adding data, kept until `to_bytes` reports it. (`GlbError` itself holds
/// `io::Error`, which is not `Clone`, and the builder is.)
#[derive(Clone, Debug)]
enum DeferredError {
    InvalidReference { what: String, index: usize, available: usize },
    NonFinite(String),
    InvalidContent(String),
}

impl From<DeferredError> for GlbError {
    fn from(error: DeferredError) -> Self {
        match error {
            DeferredError::InvalidReference { what, index, available } => {
                GlbError::InvalidReference { what, index, available }
            }
            DeferredError::NonFinite(what) => GlbError::NonFinite(what),
            DeferredError::InvalidContent(what) => GlbError::InvalidContent(what),
        }
    }
}

fn pad_to_four(bytes: &mut Vec<u8>, fill: u8) {
    let padded = bytes.len().next_multiple_of(4);
    bytes.resize(padded, fill);
}

#[cfg(test)]
mod tests {
    use super::*;
    use gltf::animation::util::ReadOutputs;

    /// Two joints (a root and a child 1 m up), one skinned triangle and a two-channel animation.
    fn tiny_skinned_scene() -> GlbBuilder {
        let mut glb = GlbBuilder::new();
        let positions = glb.add_vec3s(&[Vec3::ZERO, Vec3::X, Vec3::new(0.0, 2.0, 0.0)]);
        let normals = glb.add_vec3s(&[Vec3::Z; 3]);
        let joints = glb.add_u8_joints(&[[0, 0, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0]]);
        let weights = glb.add_f32x4s(&[[1.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]);
        let indices = glb.add_u16_indices(&[0, 1, 2]);
        let material = glb.add_material(Material::new("clay", [0.8, 0.5, 0.3], 0.7));
        let primitive = Primitive::new(positions)
            .with_normals(normals)
            .with_skinning(joints, weights)
            .with_indices(indices)
            .with_material(material);
        let mesh = glb.add_mesh("triangle", vec![primitive]);

        let root_joint = glb.add_node(Node::named("root_joint").with_translation(Vec3::ZERO));
        let child_joint = glb.add_node(Node::named("child_joint").with_translation(Vec3::Y));
        glb.add_child(root_joint, child_joint);
        let skin = glb.add_skin(Skin {
            name: Some("rig".into()),
            joints: vec![root_joint, child_joint],
            inverse_bind_matrices: vec![Mat4::IDENTITY, Mat4::from_translation(-Vec3::Y)],
            skeleton: Some(root_joint),
        });
        let mesh_node = glb.add_node(Node::named("triangle_mesh").with_mesh(mesh).with_skin(skin));
        let scene_root = glb.add_node(Node::named("scene_root").with_children(vec![mesh_node, root_joint]));
        glb.set_scene_roots(vec![scene_root]);

        let times = vec![0.0, 0.5, 1.0];
        glb.add_animation(
            "wave",
            vec![
                AnimationChannel::rotation(
                    child_joint,
                    times.clone(),
                    vec![Quat::IDENTITY, Quat::from_rotation_z(0.5), Quat::from_rotation_z(1.0)],
                ),
                AnimationChannel::translation(
                    root_joint,
                    times,
                    vec![Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, 2.0)],
                ),
            ],
        );
        glb
    }

    #[test]
    fn glb_layout_follows_the_spec() {
        let bytes = tiny_skinned_scene().to_bytes().unwrap();
        let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
        assert_eq!(&bytes[0..4], b"glTF");
        assert_eq!(word(4), 2);
        assert_eq!(word(8) as usize, bytes.len());
        let json_length = word(12) as usize;
        assert_eq!(json_length % 4, 0);
        assert_eq!(&bytes[16..20], b"JSON");
        let bin_header = 20 + json_length;
        let bin_length = word(bin_header) as usize;
        assert_eq!(bin_length % 4, 0);
        assert_eq!(&bytes[bin_header + 4..bin_header + 8], b"BIN\0");
        assert_eq!(bin_header + 8 + bin_length, bytes.len());
        let json: serde_json::Value = serde_json::from_slice(&bytes[20..bin_header]).unwrap();
        assert_eq!(json["asset"]["version"], "2.0");
        // POSITION needs bounds.
        let position = json["meshes"][0]["primitives"][0]["attributes"]["POSITION"].as_u64().unwrap();
        let accessor = &json["accessors"][position as usize];
        assert_eq!(accessor["min"], serde_json::json!([0.0, 0.0, 0.0]));
        assert_eq!(accessor["max"], serde_json::json!([1.0, 2.0, 0.0]));
        // Both channels are keyed at the same times and share one input accessor.
        let samplers = &json["animations"][0]["samplers"];
        assert_eq!(samplers[0]["input"], samplers[1]["input"]);
        assert_eq!(samplers[0]["interpolation"], "LINEAR");
    }

    #[test]
    fn written_file_reads_back_with_the_gltf_crate() {
        let bytes = tiny_skinned_scene().to_bytes().unwrap();
        gltf::Gltf::from_slice(&bytes).expect("validates");
        let (document, buffers, _images) = gltf::import_slice(&bytes).expect("imports");
        let data = |buffer: gltf::Buffer| Some(&*buffers[buffer.index()]);

        assert_eq!(document.meshes().count(), 1);
        assert_eq!(document.nodes().count(), 4);
        assert_eq!(document.skins().count(), 1);
        assert_eq!(document.animations().count(), 1);
        assert_eq!(document.materials().count(), 1);

        let scene = document.default_scene().unwrap();
        let roots: Vec<_> = scene.nodes().map(|n| n.name().unwrap().to_string()).collect();
        assert_eq!(roots, ["scene_root"]);
        let root = scene.nodes().next().unwrap();
        let children: Vec<_> = root.children().map(|n| n.name().unwrap().to_string()).collect();
        assert_eq!(children, ["triangle_mesh", "root_joint"]);

        let material = document.materials().next().unwrap();
        assert_eq!(material.name(), Some("clay"));
        let pbr = material.pbr_metallic_roughness();
        assert_eq!(pbr.base_color_factor(), [0.8, 0.5, 0.3, 1.0]);
        assert_eq!(pbr.roughness_factor(), 0.7);
        assert_eq!(pbr.metallic_factor(), 0.0);

        let mesh = document.meshes().next().unwrap();
        assert_eq!(mesh.name(), Some("triangle"));
        let primitive = mesh.primitives().next().unwrap();
        assert_eq!(primitive.material().name(), Some("clay"));
        let reader = primitive.reader(data);
        let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
        assert_eq!(positions, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]);
        let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
        assert_eq!(normals, [[0.0, 0.0, 1.0]; 3]);
        let indices: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
        assert_eq!(indices, [0, 1, 2]);
        let joints: Vec<[u16; 4]> = reader.read_joints(0).unwrap().into_u16().collect();
        assert_eq!(joints[1], [0, 1, 0, 0]);
        let weights: Vec<[f32; 4]> = reader.read_weights(0).unwrap().into_f32().collect();
        assert_eq!(weights[1], [0.5, 0.5, 0.0, 0.0]);

        let skin = document.skins().next().unwrap();
        assert_eq!(skin.name(), Some("rig"));
        let joint_names: Vec<_> = skin.joints().map(|j| j.name().unwrap().to_string()).collect();
        assert_eq!(joint_names, ["root_joint", "child_joint"]);
        assert_eq!(skin.skeleton().and_then(|s| s.name().map(str::to_string)).as_deref(), Some("root_joint"));
        let matrices: Vec<[[f32; 4]; 4]> = skin.reader(data).read_inverse_bind_matrices().unwrap().collect();
        assert_eq!(Mat4::from_cols_array_2d(&matrices[1]), Mat4::from_translation(-Vec3::Y));

        let child = document.nodes().find(|n| n.name() == Some("child_joint")).unwrap();
        let (translation, rotation, scale) = child.transform().decomposed();
        assert_eq!((translation, rotation, scale), ([0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [1.0; 3]));

        let animation = document.animations().next().unwrap();
        assert_eq!(animation.name(), Some("wave"));
        let channels: Vec<_> = animation.channels().collect();
        assert_eq!(channels.len(), 2);
        assert_eq!(channels[0].target().node().name(), Some("child_joint"));
        assert_eq!(channels[0].target().property(), gltf::animation::Property::Rotation);
        assert_eq!(channels[0].sampler().interpolation(), gltf::animation::Interpolation::Linear);
        let input = channels[0].sampler().input();
        assert_eq!(input.min(), Some(serde_json::json!([0.0])));
        assert_eq!(input.max(), Some(serde_json::json!([1.0])));
        let reader = channels[0].reader(data);
        let times: Vec<f32> = reader.read_inputs().unwrap().collect();
        assert_eq!(times, [0.0, 0.5, 1.0]);
        let Some(ReadOutputs::Rotations(rotations)) = reader.read_outputs() else {
            panic!("rotation outputs expected")
        };
        let rotations: Vec<[f32; 4]> = rotations.into_f32().collect();
        assert_eq!(Quat::from_array(rotations[2]), Quat::from_rotation_z(1.0));
        let reader = channels[1].reader(data);
        let Some(ReadOutputs::Translations(translations)) = reader.read_outputs() else {
            panic!("translation outputs expected")
        };
        let translations: Vec<[f32; 3]> = translations.collect();
        assert_eq!(translations[2], [0.0, 0.0, 2.0]);
    }

    #[test]
    fn write_puts_the_bytes_in_a_file() {
        let path = std::env::temp_dir().join(format!("bevy_hosig_gltf_write_{}.glb", std::process::id()));
        let glb = tiny_skinned_scene();
        glb.write(&path).unwrap();
        let on_disk = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(on_disk, glb.to_bytes().unwrap());
    }

    #[test]
    fn default_scene_holds_the_parentless_nodes() {
        let mut glb = GlbBuilder::new();
        let a = glb.add_node(Node::named("a"));
        let b = glb.add_node(Node::named("b"));
        let c = glb.add_node(Node::named("c"));
        glb.add_child(a, b);
        let bytes = glb.to_bytes().unwrap();
        let document = gltf::Gltf::from_slice(&bytes).unwrap();
        let roots: Vec<_> = document.default_scene().unwrap().nodes().map(|n| n.index()).collect();
        assert_eq!(roots, [a, c]);
        assert!(document.blob.is_none(), "no binary data, no BIN chunk");
    }

    #[test]
    fn invalid_content_is_refused() {
        // A dangling child.
        let mut glb = GlbBuilder::new();
        glb.add_node(Node::named("a").with_children(vec![5]));
        assert!(matches!(glb.to_bytes(), Err(GlbError::InvalidReference { index: 5, .. })));

        // A cycle.
        let mut glb = GlbBuilder::new();
        let a = glb.add_node(Node::named("a"));
        let b = glb.add_node(Node::named("b"));
        glb.add_child(a, b);
        glb.add_child(b, a);
        assert!(matches!(glb.to_bytes(), Err(GlbError::InvalidContent(_))));

        // Unsorted keyframe times and a count mismatch.
        let mut glb = GlbBuilder::new();
        let a = glb.add_node(Node::named("a"));
        glb.add_animation("bad", vec![AnimationChannel::translation(a, vec![1.0, 0.5], vec![Vec3::ZERO; 2])]);
        assert!(matches!(glb.to_bytes(), Err(GlbError::InvalidContent(_))));
        let mut glb = GlbBuilder::new();
        let a = glb.add_node(Node::named("a"));
        glb.add_animation("bad", vec![AnimationChannel::translation(a, vec![0.0, 0.5], vec![Vec3::ZERO; 3])]);
        assert!(matches!(glb.to_bytes(), Err(GlbError::InvalidContent(_))));

        // NaN data.
        let mut glb = GlbBuilder::new();
        glb.add_vec3s(&[Vec3::new(f32::NAN, 0.0, 0.0)]);
        assert!(matches!(glb.to_bytes(), Err(GlbError::NonFinite(_))));

        // Indices past the vertex count, and joints past the skin's joint list.
        let mut glb = GlbBuilder::new();
        let positions = glb.add_vec3s(&[Vec3::ZERO, Vec3::X, Vec3::Y]);
        let indices = glb.add_u32_indices(&[0, 1, 3]);
        glb.add_mesh("m", vec![Primitive::new(positions).with_indices(indices)]);
        assert!(matches!(glb.to_bytes(), Err(GlbError::InvalidReference { index: 3, .. })));
        let mut glb = GlbBuilder::new();
        let positions = glb.add_vec3s(&[Vec3::ZERO, Vec3::X, Vec3::Y]);
        let joints = glb.add_u16_joints(&[[0, 0, 0, 0], [0, 0, 0, 0], [2, 0, 0, 0]]);
        let weights = glb.add_f32x4s(&[[1.0, 0.0, 0.0, 0.0]; 3]);
        let mesh = glb.add_mesh("m", vec![Primitive::new(positions).with_skinning(joints, weights)]);
        let joint = glb.add_node(Node::named("j"));
        let skin = glb.add_skin(Skin { joints: vec![joint], ..Skin::default() });
        glb.add_node(Node::named("skinned").with_mesh(mesh).with_skin(skin));
        assert!(matches!(glb.to_bytes(), Err(GlbError::InvalidReference { index: 2, .. })));
    }
}
