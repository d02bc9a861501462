//! Reading a rig's skeleton from a skinned glTF file with the `gltf` crate (engine-free; the Bevy
//! layer builds the same [`RigSkeleton`] from spawned joint entities instead).

use bevy::math::{Affine3A, Quat, Vec3};

use super::{RigError, RigSkeleton};

fn node_local(node: &gltf::Node) -> Affine3A {
    let (t, r, s) = node.transform().decomposed();
    Affine3A::from_scale_rotation_translation(Vec3::from(s), Quat::from_array(r), Vec3::from(t))
}

/// Loads the skeleton of the first skin in a glTF/GLB file. Joints are ordered parents-first;
/// transforms of the nodes above the skeleton (armature, scene root) become `root_parent`.
pub fn rig_from_gltf(path: &std::path::Path) -> Result<RigSkeleton, RigError> {
    let err = |message: String| RigError::Gltf { path: path.display().to_string(), message };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let doc = gltf::Gltf::from_slice(&bytes).map_err(|e| err(e.to_string()))?;
    rig_from_document(&doc.document).map_err(err)
}

/// See [`rig_from_gltf`].
pub fn rig_from_document(doc: &gltf::Document) -> Result<RigSkeleton, String> {
    let skin = doc.skins().next().ok_or("the file has no skin")?;
    let node_count = doc.nodes().len();
    let mut parent_of = vec![None; node_count];
    for n in doc.nodes() {
        for c in n.children() {
            parent_of[c.index()] = Some(n.index());
        }
    }
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let world = |mut i: usize| {
        let mut m = node_local(&nodes[i]);
        let mut guard = 0;
        while let Some(p) = parent_of[i] {
            m = node_local(&nodes[p]) * m;
            i = p;
            guard += 1;
            if guard > node_count {
                break; // a cycle: malformed file, stop rather than loop forever
            }
        }
        m
    };
    let joint_nodes: Vec<usize> = skin.joints().map(|j| j.index()).collect();
    let is_joint = |i: usize| joint_nodes.contains(&i);
    let depth = |mut i: usize| {
        let mut d = 0;
        while let Some(p) = parent_of[i] {
            if d > node_count {
                break;
            }
            d += 1;
            i = p;
        }
        d
    };
    let mut order = joint_nodes.clone();
    order.sort_by_key(|&i| depth(i));
    let top = order[0];
    let root_parent = parent_of[top].map_or(Affine3A::IDENTITY, world);
    let inv_root_parent = root_parent.inverse();
    let mut names = Vec::new();
    let mut parents = Vec::new();
    let mut rest_local = Vec::new();
    for &i in &order {
        names.push(nodes[i].name().unwrap_or("").to_string());
        let parent_joint = parent_of[i].filter(|p| is_joint(*p));
        match parent_joint {
            Some(p) => {
                parents.push(Some(order.iter().position(|&o| o == p).expect("joints are all in order")));
                let (s, r, t) = node_local(&nodes[i]).to_scale_rotation_translation();
                rest_local.push((t, r, s));
            }
            None => {
                parents.push(None);
                let local = inv_root_parent * world(i);
                let (s, r, t) = local.to_scale_rotation_translation();
                rest_local.push((t, r, s));
            }
        }
    }
    Ok(RigSkeleton { names, parents, rest_local, root_parent })
}
