//! Animated glTF export: our humanoid playing a clip, the handled objects following their tracks, and
//! optionally the scene's geometry, in one GLB that any glTF viewer plays.

use bevy::math::{Quat, Vec3};

use crate::gltf_write::{AnimationChannel, GlbBuilder, GlbError, Material, Node, Primitive};
use crate::humanoid::humanoid_glb_builder;
use crate::motion::MotionClip;
use crate::motion::ObjectTrack;
use crate::scene::TriangleScene;
use crate::scene::objects::object_mesh;
use crate::skeleton::{JOINT_COUNT, PELVIS, Skeleton};

fn add_mesh_node(
    glb: &mut GlbBuilder,
    name: &str,
    positions: &[Vec3],
    normals: Option<&[Vec3]>,
    triangles: &[[u32; 3]],
    material: Material,
) -> usize {
    let material = glb.add_material(material);
    let p = glb.add_vec3s(positions);
    let indices: Vec<u32> = triangles.iter().flatten().copied().collect();
    let i = glb.add_u32_indices(&indices);
    let mut prim = Primitive::new(p).with_indices(i).with_material(material);
    if let Some(n) = normals {
        prim = prim.with_normals(glb.add_vec3s(n));
    }
    let mesh = glb.add_mesh(name, vec![prim]);
    glb.add_node(Node::named(name).with_mesh(mesh))
}

/// Builds the GLB. The animation is named after the clip; every track is sampled at the clip's rate.
pub fn animated_glb(
    clip: &MotionClip,
    objects: &[ObjectTrack],
    scene: Option<&TriangleScene>,
) -> Result<Vec<u8>, GlbError> {
    let skeleton = Skeleton::canonical();
    let mut glb = humanoid_glb_builder(&skeleton);
    let n = clip.frame_count();
    let times: Vec<f32> = (0..n).map(|f| f as f32 / clip.fps).collect();
    let mut channels = Vec::with_capacity(JOINT_COUNT + 1 + 2 * objects.len());
    channels.push(AnimationChannel::translation(PELVIS, times.clone(), clip.root_translations.clone()));
    for j in 0..JOINT_COUNT {
        let values: Vec<Quat> = (0..n).map(|f| clip.rotations(f)[j]).collect();
        channels.push(AnimationChannel::rotation(j, times.clone(), values));
    }
    let mut roots = Vec::new();
    for (i, object) in objects.iter().enumerate() {
        let name = format!("object:{}:{i}", object.kind);
        let parts = object_mesh(&object.kind).map(|(parts, _)| parts).unwrap_or_default();
        let node = glb.add_node(Node::named(&name));
        for (k, (finish, mesh)) in parts.iter().enumerate() {
            let child = add_mesh_node(
                &mut glb,
                &format!("{name}:{k}"),
                &mesh.positions,
                Some(&mesh.normals),
                &mesh.triangles,
                finish.material(),
            );
            glb.add_child(node, child);
        }
        let len = object.positions.len().min(n);
        channels.push(AnimationChannel::translation(node, times[..len].to_vec(), object.positions[..len].to_vec()));
        channels.push(AnimationChannel::rotation(node, times[..len].to_vec(), object.rotations[..len].to_vec()));
        roots.push(node);
    }
    if let Some(scene) = scene {
        let node = add_mesh_node(
            &mut glb,
            "scene",
            scene.positions(),
            None,
            scene.triangles(),
            Material::new("scene", [0.75, 0.74, 0.72], 0.8).with_double_sided(true),
        );
        roots.push(node);
    }
    glb.add_animation(if clip.name.is_empty() { "motion".to_string() } else { clip.name.clone() }, channels);
    for root in roots {
        glb.add_scene_root(root);
    }
    glb.to_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::ActionLabel;
    use crate::skeleton::Pose;

    #[test]
    fn exported_animation_loads_back_with_the_gltf_crate() {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..10)
            .map(|f| {
                let mut p = Pose::rest(&sk);
                p.root_translation.z += 0.04 * f as f32;
                p
            })
            .collect();
        let clip = MotionClip::from_poses("walk", &poses, ActionLabel::Walk);
        let track = ObjectTrack {
            kind: "cup".into(),
            size: Vec3::new(0.146, 0.095, 0.08),
            positions: (0..10).map(|f| Vec3::new(0.3, 0.8, 0.04 * f as f32)).collect(),
            rotations: vec![Quat::IDENTITY; 10],
        };
        let scene = TriangleScene::from_triangles(vec![Vec3::ZERO, Vec3::X, Vec3::Z], vec![[0, 1, 2]]).unwrap();
        let bytes = animated_glb(&clip, &[track], Some(&scene)).unwrap();
        let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
        let anim = doc.animations().next().unwrap();
        assert_eq!(anim.channels().count(), 1 + JOINT_COUNT + 2);
        let cup = doc.nodes().find(|n| n.name() == Some("object:cup:0")).unwrap();
        let ch = anim.channels().find(|c| c.target().node().index() == cup.index()).unwrap();
        let reader = ch.reader(|b| Some(&buffers[b.index()]));
        assert_eq!(reader.read_inputs().unwrap().count(), 10);
        assert!(doc.nodes().any(|n| n.name() == Some("scene")));
    }
}
