//! What the apartment generator knows about a scene, as JSON.
//!
//! This is what `hosig make-scene --json` prints, and it is stored in the GLB itself (the `extras`
//! of the scene's root node, under the key [`EXTRAS_KEY`]), so that every later command can take
//! `--scene SCENE.glb` alone. Y up, metres; 2D points are `[x, z]` on the floor.

use serde::{Deserialize, Serialize};

use super::SceneError;

/// Key of the metadata object inside the root node's glTF `extras`.
pub const EXTRAS_KEY: &str = "hosig_scene";

/// Version of the metadata layout.
pub const METADATA_VERSION: u32 = 1;

/// An axis-aligned box, world coordinates (metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// The corner with the smallest x, y and z.
    pub min: [f32; 3],
    /// The corner with the largest x, y and z.
    pub max: [f32; 3],
}

/// A room of the apartment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// Unique id, `room_N`.
    pub id: String,
    /// living, kitchen, bedroom, study, storage, ...
    pub kind: String,
    /// Inner floor rectangle (wall faces), `[x, z]`.
    pub min: [f32; 2],
    /// The floor rectangle's corner with the largest x and z, `[x, z]`.
    pub max: [f32; 2],
}

/// A doorway between two rooms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Door {
    /// Unique id, `door_N`.
    pub id: String,
    /// Centre of the opening on the floor, `[x, z]`.
    pub center: [f32; 2],
    /// Clear width of the opening.
    pub width: f32,
    /// `"x"` when the wall runs along X (people pass along Z), `"z"` otherwise.
    pub wall_axis: String,
    /// The two rooms it joins.
    pub rooms: [String; 2],
}

/// A horizontal surface objects can be put on (a table top, a counter, a shelf board).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// Unique id, `surf_N`.
    pub id: String,
    /// The furniture node it belongs to.
    pub furniture: String,
    /// Height of the surface (world Y).
    pub height: f32,
    /// Extent on the floor plane, `[x, z]`.
    pub min: [f32; 2],
    /// The extent's corner with the largest x and z, `[x, z]`.
    pub max: [f32; 2],
    /// Free height above the surface (to the next shelf board, or up to 1 m).
    pub clear_height: f32,
    /// The room it stands in.
    pub room: String,
}

/// Something to sit on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Chair {
    /// Unique id: `chair_N` for a chair, `furn_N_seat_K` for the K-th seat of a sofa or armchair.
    pub id: String,
    /// chair, armchair or sofa.
    pub kind: String,
    /// Height of the seat's top above the floor (metres).
    pub seat_height: f32,
    /// Centre of the seat's top, world coordinates.
    pub position: [f32; 3],
    /// Direction a seated person faces, degrees about +Y: 0 faces +Z, 90 faces +X.
    pub facing_deg: f32,
    /// Id of the room it stands in.
    pub room: String,
}

/// A small movable object resting on a surface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectPlacement {
    /// Unique id, `obj_N`.
    pub id: String,
    /// bottle, cup, mouse, book, bowl, can.
    pub kind: String,
    /// Centre of the object's base (resting on the surface), world coordinates.
    pub position: [f32; 3],
    /// Rotation about +Y, degrees.
    pub yaw_deg: f32,
    /// Bounding size in its own frame (x, y, z).
    pub size: [f32; 3],
    /// The surface it rests on.
    pub surface: String,
    /// Its node name in the GLB (`object:KIND:ID`).
    pub node: String,
}

/// Everything the generator knows about one scene. See the [module docs](self).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneMetadata {
    /// Layout version, [`METADATA_VERSION`] when written by this crate.
    pub version: u32,
    /// The generator's name and version (`hosig-apartment-1`).
    pub generator: String,
    /// The generator seed the scene was made from.
    pub seed: u64,
    /// True for seeds reserved for evaluation (>= 100,000).
    pub evaluation: bool,
    /// World bounds of all the scene's triangles (structure, furniture and objects).
    pub bounds: Bounds,
    /// World Y of the floor surface (metres).
    pub floor_height: f32,
    /// Height of the walls above the floor (metres).
    pub wall_height: f32,
    /// Every room.
    pub rooms: Vec<Room>,
    /// Every doorway.
    pub doors: Vec<Door>,
    /// Standing points on the floor with at least 0.4 m to any obstacle, in every room, `[x, z]`.
    pub free_points: Vec<[f32; 2]>,
    /// The room of each free point.
    pub free_point_rooms: Vec<String>,
    /// Every surface objects can be put on.
    pub surfaces: Vec<Surface>,
    /// Every seat: one per chair, one per seat of a sofa or armchair.
    pub chairs: Vec<Chair>,
    /// Every small movable object, where the generator placed it.
    pub objects: Vec<ObjectPlacement>,
}

impl SceneMetadata {
    /// The metadata as a JSON value (what is stored under [`EXTRAS_KEY`] in the GLB).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// Reads metadata from the root node's `extras` (either `{"hosig_scene": {...}}` or the metadata
    /// object itself).
    pub fn from_extras(extras: &str) -> Result<Self, SceneError> {
        let value: serde_json::Value =
            serde_json::from_str(extras).map_err(|e| SceneError::Metadata(format!("extras are not JSON: {e}")))?;
        let inner = value.get(EXTRAS_KEY).cloned().unwrap_or(value);
        serde_json::from_value(inner).map_err(|e| SceneError::Metadata(e.to_string()))
    }

    /// The surface with this id.
    pub fn surface(&self, id: &str) -> Option<&Surface> {
        self.surfaces.iter().find(|s| s.id == id)
    }

    /// The object with this id.
    pub fn object(&self, id: &str) -> Option<&ObjectPlacement> {
        self.objects.iter().find(|o| o.id == id)
    }

    /// The room whose floor rectangle holds `[x, z]`.
    pub fn room_at(&self, p: [f32; 2]) -> Option<&Room> {
        self.rooms.iter().find(|r| p[0] >= r.min[0] && p[0] <= r.max[0] && p[1] >= r.min[1] && p[1] <= r.max[1])
    }
}
