//! The small objects characters handle: their kinds, meshes (base centred at the origin) and the
//! surface finishes (glTF materials) scenes and objects are drawn with.

use bevy::math::Vec3;

use crate::gltf_write::Material;
use crate::scene::shapes::{MeshData, cuboid, lathe};

/// Surface finishes (one glTF material each).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Finish {
    /// Warm brown floor.
    Floor,
    /// Matte off-white walls.
    Wall,
    /// Light wood (tables, chairs, shelves, bed frames).
    Wood,
    /// Dark wood (coffee table, TV stand, sideboard).
    DarkWood,
    /// Matte blue-grey upholstery (sofas, armchairs, pillows).
    Fabric,
    /// Smooth grey kitchen worktop.
    Counter,
    /// White paint (cabinets, mattress, lamp shade).
    White,
    /// Light grey metal (fridge, handles, lamp stand); metallic.
    Metal,
    /// Brown cardboard (boxes).
    Cardboard,
    /// Green plant foliage.
    Leaves,
    /// Orange-brown terracotta (plant pots).
    Terracotta,
    /// Glossy green glass (bottles).
    Glass,
    /// Glazed cream ceramic (cups, bowls).
    Ceramic,
    /// Near-black plastic (the computer mouse, the TV).
    Plastic,
    /// Red paper (books).
    Paper,
    /// Red-painted tin (cans); metallic.
    Tin,
}

impl Finish {
    /// The glTF material: a named base colour and roughness, metallic 0.8 for [`Finish::Metal`] and
    /// [`Finish::Tin`] (0 otherwise).
    pub fn material(self) -> Material {
        let (name, rgb, rough) = match self {
            Finish::Floor => ("floor", [0.55, 0.42, 0.30], 0.7),
            Finish::Wall => ("wall", [0.86, 0.85, 0.82], 0.9),
            Finish::Wood => ("wood", [0.62, 0.45, 0.28], 0.6),
            Finish::DarkWood => ("dark_wood", [0.30, 0.20, 0.13], 0.6),
            Finish::Fabric => ("fabric", [0.30, 0.38, 0.50], 0.95),
            Finish::Counter => ("counter", [0.55, 0.56, 0.58], 0.3),
            Finish::White => ("white", [0.92, 0.92, 0.90], 0.5),
            Finish::Metal => ("metal", [0.70, 0.71, 0.73], 0.35),
            Finish::Cardboard => ("cardboard", [0.66, 0.50, 0.32], 0.9),
            Finish::Leaves => ("leaves", [0.18, 0.45, 0.20], 0.8),
            Finish::Terracotta => ("terracotta", [0.70, 0.36, 0.22], 0.8),
            Finish::Glass => ("glass", [0.20, 0.55, 0.35], 0.1),
            Finish::Ceramic => ("ceramic", [0.93, 0.90, 0.84], 0.25),
            Finish::Plastic => ("plastic", [0.12, 0.12, 0.13], 0.4),
            Finish::Paper => ("paper", [0.70, 0.15, 0.15], 0.8),
            Finish::Tin => ("tin", [0.80, 0.12, 0.10], 0.3),
        };
        let m = Material::new(name, rgb, rough);
        if matches!(self, Finish::Metal | Finish::Tin) { m.with_metallic(0.8) } else { m }
    }
}

/// The kinds of small objects and their meshes (base at y = 0), with their bounding size.
pub const OBJECT_KINDS: [&str; 6] = ["bottle", "cup", "mouse", "book", "bowl", "can"];

/// Mesh of a small object by kind, base centred at the origin; `None` for an unknown kind.
pub fn object_mesh(kind: &str) -> Option<(Vec<(Finish, MeshData)>, Vec3)> {
    Some(match kind {
        "bottle" => {
            let profile = [
                (0.03, 0.0),
                (0.034, 0.006),
                (0.034, 0.17),
                (0.028, 0.19),
                (0.014, 0.215),
                (0.013, 0.242),
                (0.015, 0.25),
            ];
            (vec![(Finish::Glass, lathe(&profile, 16))], Vec3::new(0.068, 0.25, 0.068))
        }
        "cup" => {
            let mut m = lathe(&[(0.032, 0.0), (0.04, 0.095)], 16);
            // A C-shaped handle on +X.
            m.append(&cuboid(Vec3::new(0.036, 0.066, -0.006), Vec3::new(0.066, 0.076, 0.006)));
            m.append(&cuboid(Vec3::new(0.034, 0.02, -0.006), Vec3::new(0.066, 0.03, 0.006)));
            m.append(&cuboid(Vec3::new(0.056, 0.02, -0.006), Vec3::new(0.066, 0.076, 0.006)));
            (vec![(Finish::Ceramic, m)], Vec3::new(0.146, 0.095, 0.08))
        }
        "mouse" => {
            // A dome of revolution stretched into an oval: 6.2 cm wide, 11.5 cm long, 3.8 cm high.
            let mut m =
                lathe(&[(0.027, 0.0), (0.031, 0.006), (0.031, 0.018), (0.026, 0.03), (0.015, 0.036), (0.0, 0.038)], 16);
            let stretch = 0.115 / 0.062;
            for p in &mut m.positions {
                p.z *= stretch;
            }
            for n in &mut m.normals {
                *n = Vec3::new(n.x, n.y, n.z / stretch).normalize_or(Vec3::Y);
            }
            (vec![(Finish::Plastic, m)], Vec3::new(0.062, 0.038, 0.115))
        }
        "book" => {
            let m = cuboid(Vec3::new(-0.085, 0.0, -0.12), Vec3::new(0.085, 0.03, 0.12));
            (vec![(Finish::Paper, m)], Vec3::new(0.17, 0.03, 0.24))
        }
        "bowl" => {
            let profile =
                [(0.04, 0.0), (0.066, 0.025), (0.08, 0.06), (0.072, 0.06), (0.056, 0.03), (0.03, 0.016), (0.0, 0.013)];
            (vec![(Finish::Ceramic, lathe(&profile, 20))], Vec3::new(0.16, 0.06, 0.16))
        }
        "can" => {
            let profile = [(0.029, 0.0), (0.033, 0.008), (0.033, 0.113), (0.029, 0.122)];
            (vec![(Finish::Tin, lathe(&profile, 16))], Vec3::new(0.066, 0.122, 0.066))
        }
        _ => return None,
    })
}
