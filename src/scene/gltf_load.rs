//! Loading any glTF 2.0 file (`.gltf` with its buffers, or `.glb`) into a [`TriangleScene`].
//!
//! Every node of the default scene (or of the first scene, or every root when the file has no
//! scene) that has a mesh becomes one object, named after the node (`mesh_N` when unnamed), with
//! the node's world transform applied to its vertices. Triangle lists, strips and fans are read;
//! points and lines are skipped. Skinned meshes are taken in their bind pose. Images are never
//! decoded. Metadata written by the apartment generator is recovered from the root node's `extras`
//! (see [`super::metadata`]).

use std::path::Path;

use bevy::math::{Affine3A, Quat, Vec3};
use gltf::mesh::Mode;

use super::{SceneError, SceneMetadata, TriangleScene};

fn node_local(node: &gltf::Node) -> Affine3A {
    let (t, r, s) = node.transform().decomposed();
    Affine3A::from_scale_rotation_translation(Vec3::from(s), Quat::from_array(r).normalize(), Vec3::from(t))
}

/// Loads a `.gltf` or `.glb` file. External buffers of a `.gltf` are read from beside it.
pub fn load_gltf(path: &Path) -> Result<TriangleScene, SceneError> {
    let err = |message: String| SceneError::Gltf { path: path.display().to_string(), message };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    load_gltf_bytes(&bytes, Some(base)).map_err(|e| match e {
        SceneError::Gltf { message, .. } => err(message),
        other => other,
    })
}

/// Loads glTF or GLB bytes; `base_dir` is where external buffers are looked for (none: only the GLB
/// binary chunk and data URIs can be used).
pub fn load_gltf_bytes(bytes: &[u8], base_dir: Option<&Path>) -> Result<TriangleScene, SceneError> {
    let err = |message: String| SceneError::Gltf { path: "<bytes>".into(), message };
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| err(e.to_string()))?;
    let buffers = load_buffers(&gltf, base_dir).map_err(err)?;
    let doc = &gltf.document;

    let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        None => {
            let mut has_parent = vec![false; doc.nodes().len()];
            for n in doc.nodes() {
                for c in n.children() {
                    has_parent[c.index()] = true;
                }
            }
            doc.nodes().filter(|n| !has_parent[n.index()]).collect()
        }
    };

    let mut scene = TriangleScene::new();
    let mut visited = vec![false; doc.nodes().len()];
    let mut stack: Vec<(gltf::Node, Affine3A)> = roots.into_iter().rev().map(|n| (n, Affine3A::IDENTITY)).collect();
    while let Some((node, parent)) = stack.pop() {
        if std::mem::replace(&mut visited[node.index()], true) {
            continue; // a node reached twice: malformed hierarchy, take it once
        }
        let world = parent * node_local(&node);
        if scene.metadata.is_none()
            && let Some(extras) = node.extras()
            && extras.get().contains(super::metadata::EXTRAS_KEY)
        {
            scene.metadata = Some(SceneMetadata::from_extras(extras.get())?);
        }
        if let Some(mesh) = node.mesh() {
            let mut positions: Vec<Vec3> = Vec::new();
            let mut triangles: Vec<[u32; 3]> = Vec::new();
            for primitive in mesh.primitives() {
                read_primitive(&primitive, &buffers, &mut positions, &mut triangles).map_err(|m| {
                    err(format!("node {} mesh {} primitive {}: {m}", node.index(), mesh.index(), primitive.index()))
                })?;
            }
            if !triangles.is_empty() {
                let name = node.name().map(str::to_string).unwrap_or_else(|| format!("mesh_{}", node.index()));
                scene.add_object(&name, &positions, &triangles, world)?;
            }
        }
        let children: Vec<gltf::Node> = node.children().collect();
        for child in children.into_iter().rev() {
            stack.push((child, world));
        }
    }
    if scene.triangle_count() == 0 {
        return Err(SceneError::Empty);
    }
    Ok(scene)
}

fn load_buffers(gltf: &gltf::Gltf, base_dir: Option<&Path>) -> Result<Vec<Vec<u8>>, String> {
    let mut out = Vec::new();
    for buffer in gltf.document.buffers() {
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => gltf.blob.clone().ok_or("the file refers to a missing GLB binary chunk")?,
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let (_, payload) = rest.split_once(";base64,").ok_or("unsupported data URI")?;
                    decode_base64(payload).ok_or("malformed base64 data URI")?
                } else {
                    let dir = base_dir.ok_or("external buffers cannot be read without a base folder")?;
                    let file = dir.join(percent_decode(uri));
                    std::fs::read(&file).map_err(|e| format!("buffer {}: {e}", file.display()))?
                }
            }
        };
        if data.len() < buffer.length() {
            return Err(format!("buffer {} holds {} bytes, {} declared", buffer.index(), data.len(), buffer.length()));
        }
        out.push(data);
    }
    Ok(out)
}

fn percent_decode(uri: &str) -> String {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%'
            && i + 2 < bytes.len()
            && let Ok(v) = u8::from_str_radix(&uri[i + 1..i + 3], 16)
        {
            out.push(v);
            i += 3;
            continue;
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn decode_base64(s: &str) -> Option<Vec<u8>> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a' + 26) as u32,
            b'0'..=b'9' => (c - b'0' + 52) as u32,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => return None,
        })
    };
    let clean: Vec<u8> = s.bytes().filter(|c| !c.is_ascii_whitespace() && *c != b'=').collect();
    let mut out = Vec::with_capacity(clean.len() * 3 / 4);
    for chunk in clean.chunks(4) {
        let mut acc = 0u32;
        for (k, &c) in chunk.iter().enumerate() {
            acc |= value(c)? << (18 - 6 * k);
        }
        let n = match chunk.len() {
            4 => 3,
            3 => 2,
            2 => 1,
            _ => return None,
        };
        for k in 0..n {
            out.push((acc >> (16 - 8 * k)) as u8);
        }
    }
    Some(out)
}

fn read_primitive(
    primitive: &gltf::Primitive,
    buffers: &[Vec<u8>],
    positions: &mut Vec<Vec3>,
    triangles: &mut Vec<[u32; 3]>,
) -> Result<(), String> {
    let mode = primitive.mode();
    if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
        return Ok(());
    }
    let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
    let Some(read) = reader.read_positions() else {
        return Err("no POSITION attribute".into());
    };
    let base = positions.len() as u32;
    let before = positions.len();
    positions.extend(read.map(Vec3::from));
    let count = (positions.len() - before) as u32;
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..count).collect(),
    };
    if let Some(bad) = indices.iter().find(|&&i| i >= count) {
        return Err(format!("index {bad} is beyond the {count} vertices"));
    }
    let tri = |a: u32, b: u32, c: u32| [a + base, b + base, c + base];
    match mode {
        Mode::Triangles => triangles.extend(indices.chunks_exact(3).map(|t| tri(t[0], t[1], t[2]))),
        Mode::TriangleStrip => {
            for k in 2..indices.len() {
                let (a, b, c) = (indices[k - 2], indices[k - 1], indices[k]);
                triangles.push(if k % 2 == 0 { tri(a, b, c) } else { tri(b, a, c) });
            }
        }
        Mode::TriangleFan => {
            for k in 2..indices.len() {
                triangles.push(tri(indices[0], indices[k - 1], indices[k]));
            }
        }
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gltf_write::{GlbBuilder, Node, Primitive};
    use crate::scene::shapes::cuboid;

    #[test]
    fn node_transforms_are_applied_through_the_hierarchy() {
        let mut b = GlbBuilder::new();
        let m = cuboid(Vec3::ZERO, Vec3::ONE);
        let pos = b.add_vec3s(&m.positions);
        let idx: Vec<u32> = m.triangles.iter().flatten().copied().collect();
        let ind = b.add_u32_indices(&idx);
        let mesh = b.add_mesh("box", vec![Primitive::new(pos).with_indices(ind)]);
        let child = b.add_node(Node::named("object:cup:c1").with_mesh(mesh).with_translation(Vec3::new(0.0, 0.0, 2.0)));
        let root = b.add_node(
            Node::named("root")
                .with_translation(Vec3::new(10.0, 0.0, 0.0))
                .with_scale(Vec3::splat(2.0))
                .with_children(vec![child]),
        );
        b.set_scene_roots(vec![root]);
        let scene = load_gltf_bytes(&b.to_bytes().unwrap(), None).unwrap();
        assert_eq!(scene.triangle_count(), 12);
        let id = scene.find_object("object:cup:c1").unwrap();
        let bb = scene.object_bounds(id).unwrap();
        assert!((bb.min - Vec3::new(10.0, 0.0, 4.0)).length() < 1e-5, "{bb:?}");
        assert!((bb.max - Vec3::new(12.0, 2.0, 6.0)).length() < 1e-5, "{bb:?}");
        assert!(scene.object(id).unwrap().movable);
    }

    #[test]
    fn garbage_is_an_error() {
        assert!(load_gltf_bytes(b"not a gltf file", None).is_err());
        assert!(load_gltf(Path::new("/nonexistent/file.glb")).is_err());
    }

    #[test]
    fn base64_decodes() {
        assert_eq!(decode_base64("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(decode_base64("aGVsbG8h").unwrap(), b"hello!");
    }
}
