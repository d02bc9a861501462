//! Character tasks without an engine: go to a point, relocate an object, sit on a chair, stand up.
//!
//! [`TaskPlanner`] turns a task, the scene ([`NavScene`](crate::nav::NavScene)) and the character's current pose into a
//! [`TaskPlan`]: a route through key points (start -> pick-up stance -> place stance, or the chair's
//! front), grasp anchors at pick-up and place (SGAP when a model is given, the grasp optimizer
//! otherwise), one [`MotionPlan`](crate::diffusion::plan::MotionPlan) for the whole task (labels per frame, pelvis anchors along the
//! route, hand anchors at grasp and release, finger holds) and the object's track rules.
//!
//! [`TaskRunner`] is the state machine that runs a plan: it steps the [`MotionGenerator`](crate::diffusion::autoregress::MotionGenerator) (within a
//! time budget when asked), finalizes the frames that are ready (root correction to the planned
//! pelvis anchors, finger holds, the object attached to the hand between grasp and release with
//! blends at both ends) and exposes them for playback. The Bevy layer (`crate::plugin`) only moves
//! data between the ECS and it; `hosig generate` runs it to the end.
//!
//! Files: `plan.rs` ([`TaskPlanner`], one method per task kind), `runner.rs` ([`TaskRunner`]),
//! `timeline.rs` ([`TaskTimeline`]: the frames as playback sees them, re-plan splices, interpolated
//! playback, earliest-deadline order, held objects), `track.rs` (the object's track rules and the
//! root correction), `route_check.rs` (is the rest of a route still open?), `tests.rs`.
//!
//! A failed or cancelled task leaves the object resting where it was (when it had not yet been
//! taken) or at its target (when it had been put down), see [`TaskRunner::resting_object_pose`];
//! one that ends with the object in the hand leaves it there, and the next task is planned from
//! the hand ([`HeldGrip`], [`TaskPlanner::plan_holding`]).

mod plan;
mod route_check;
mod runner;
mod timeline;
mod track;

pub use plan::{
    FrameSpan, MIN_TURN_FRAMES, TURN_ANCHOR_EVERY, TaskPlan, TaskPlanner, TaskPlannerConfig, WalkLeg, resolve_object,
};
pub use route_check::{ROUTE_MIN_CLEARANCE, RouteSample, first_blocked, route_samples};
pub use runner::{RunnerState, TaskRunner};
pub use timeline::{HeldObject, PlaybackFrame, TaskTimeline, earliest_deadline_first, playback_position};
pub use track::{HeldGrip, ObjectTrackRule, RootCorrection, finger_hold_weight};

use bevy::math::{Vec2, Vec3};

use crate::grasp::ObjectPose;
use crate::scene::ObjectId;

#[cfg(test)]
mod tests;

/// Which object of the scene a task moves.
#[derive(Clone, Debug, PartialEq)]
pub enum ObjectRef {
    /// The object with this id in the scene the task is planned in.
    Id(ObjectId),
    /// The scene object's name (`object:bottle:3`) or, when no name matches, its label (`bottle`,
    /// the first movable one).
    Name(String),
}

/// Which seat a sitting task uses.
#[derive(Clone, Debug, PartialEq)]
pub enum ChairRef {
    /// A chair of the scene's metadata (`SceneMetadata::chairs`).
    Id(String),
    /// An explicit seat: the centre of the seat's top (world) and the direction a seated person
    /// faces (degrees about +Y, 0 faces +Z).
    Seat {
        /// Centre of the seat's top (world, metres).
        position: Vec3,
        /// Direction a seated person faces (degrees about +Y, 0 faces +Z).
        facing_deg: f32,
    },
}

/// What a character is asked to do. `O` names the object a relocation moves: an [`ObjectRef`] into
/// the scene here, an entity in the Bevy layer ([`crate::plugin::HosigTask`]).
#[derive(Clone, Debug, PartialEq)]
pub enum Task<O = ObjectRef> {
    /// Walk to a floor position (world x, z).
    GoTo {
        /// The floor position (world x, z, metres).
        target: Vec2,
    },
    /// Take an object and put it down at `target` (its base centre and yaw).
    Relocate {
        /// The object to move.
        object: O,
        /// Where it is put down: base centre (world) and yaw.
        target: ObjectPose,
    },
    /// Walk to the front of a seat, sit down and stay seated.
    SitOn {
        /// The seat to sit on.
        chair: ChairRef,
    },
    /// Stand up (from sitting) with a step forward, then stand.
    StandUp,
}

impl<O> Task<O> {
    /// The same task with its object named another way (`f` may fail: the object is unknown).
    pub fn try_map_object<P, E>(self, f: impl FnOnce(O) -> Result<P, E>) -> Result<Task<P>, E> {
        Ok(match self {
            Task::GoTo { target } => Task::GoTo { target },
            Task::Relocate { object, target } => Task::Relocate { object: f(object)?, target },
            Task::SitOn { chair } => Task::SitOn { chair },
            Task::StandUp => Task::StandUp,
        })
    }
}

/// Where a task is; reported as progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, bevy::reflect::Reflect)]
pub enum TaskPhase {
    /// The plan is not made yet.
    Planning,
    /// Walking to the goal, the pick-up stance or the chair (and, for a go-to, standing there).
    Approaching,
    /// Reaching for the object and closing the hand on it.
    Grasping,
    /// Walking to the place stance with the object in the hand.
    Carrying,
    /// Putting the object down, letting go and standing after.
    Placing,
    /// Sitting down and staying seated.
    Sitting,
    /// Standing up and standing after.
    StandingUp,
    /// Past the task's last frame.
    Done,
    /// The task failed or was cancelled.
    Failed,
}

/// Why a task failed. Every failure is one of these; none is a panic.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TaskFailure {
    /// No route to the goal, or none left after the map changed (or invalid navigation settings).
    #[error("the goal cannot be reached: {0}")]
    Unreachable(String),
    /// A relocation's target pose would put part of the object inside the scene.
    #[error("the target lies inside furniture: {0}")]
    TargetInsideFurniture(String),
    /// No grasp of the object was found at its pick-up or place pose (or its kind cannot be grasped).
    #[error("no grasp: {0}")]
    NoGrasp(String),
    /// The object is not in the scene, or was removed or despawned.
    #[error("the object is missing: {0}")]
    ObjectMissing(String),
    /// The character entity is not a character, or was despawned (Bevy layer).
    #[error("the character is missing: {0}")]
    CharacterMissing(String),
    /// The chair id is not in the scene's metadata, or the scene has no metadata.
    #[error("the chair is missing: {0}")]
    ChairMissing(String),
    /// No scene has been built, or a scene field needed for planning could not be made.
    #[error("no scene to plan in: {0}")]
    NoScene(String),
    /// The motion model is unavailable or failed, or the runner was used out of order.
    #[error("motion model error: {0}")]
    ModelError(String),
    /// The task was cancelled.
    #[error("the task was cancelled")]
    Cancelled,
    /// An input (pose, goal, target, seat) or a generated frame holds NaN or infinite values.
    #[error("non-finite values: {0}")]
    NonFinite(String),
    /// A planner setting is out of range (a walking speed outside `TaskPlannerConfig::SPEED_RANGE`).
    #[error("invalid settings: {0}")]
    InvalidSettings(String),
    /// The object is being carried by another character's task.
    #[error("the object is in use: {0}")]
    ObjectInUse(String),
    /// Putting an object back needs it in the hand, and the task holds none at that frame.
    #[error("nothing in the hand: {0}")]
    NothingInHand(String),
    /// The character's rig could not be bound (its joints match no humanoid: see the
    /// `RigBindError` on it), so nothing would show the task (Bevy layer).
    #[error("the character's rig cannot be driven: {0}")]
    RigUnusable(String),
    /// The character holds an object, and the task needs a free hand (sitting, standing up,
    /// taking another object): relocate the held one first.
    #[error("the hands are full: {0}")]
    HandsFull(String),
}

/// The object's resting pose before a task, after it, or where a failed task left it.
pub type RestingPose = ObjectPose;

/// Small fixtures for tests and benchmarks of the task pipeline (and of code built on it).
pub mod testing {
    use std::sync::Arc;

    use bevy::math::{Affine3A, Vec2, Vec3};

    use crate::diffusion::sampler::ScoMoGen;
    use crate::nav::{FloorHeight, MapConfig, NavScene};
    use crate::scene::objects::object_mesh;
    use crate::scene::points::PointCloudConfig;
    use crate::scene::shapes::cuboid;
    use crate::scene::{SceneError, TriangleScene};

    use super::TaskFailure;

    /// A SCoMoGen with random weights and a tiny configuration (5-frame prefix, 15-frame segments,
    /// 4 denoising steps): fast, and its motion is noise. For behaviour tests that must not depend
    /// on motion quality.
    pub fn tiny_random_model() -> Result<Arc<ScoMoGen>, TaskFailure> {
        ScoMoGen::tiny_random(true).map(Arc::new).map_err(|e| TaskFailure::ModelError(e.to_string()))
    }

    fn add_box(scene: &mut TriangleScene, name: &str, min: Vec3, max: Vec3) -> Result<(), SceneError> {
        let m = cuboid(min, max);
        scene.add_object(name, &m.positions, &m.triangles, Affine3A::IDENTITY).map(|_| ())
    }

    /// Where the test room's bottle stands (base centre) and the free spot on the other table.
    pub const TEST_BOTTLE: Vec3 = Vec3::new(1.12, 0.75, 0.0);
    /// The free spot on the second table (base centre) that tests move the bottle to.
    pub const TEST_PLACE: Vec3 = Vec3::new(-1.12, 0.75, 0.0);
    /// A point inside the closed box of the test room (unreachable) and the centre of its first table.
    pub const TEST_CLOSED: Vec2 = Vec2::new(3.0, 3.0);
    /// The centre of the first table's solid box: inside furniture, an invalid relocation target.
    pub const TEST_TABLE_CENTRE: Vec3 = Vec3::new(1.4, 0.375, 0.0);

    /// The test room as a triangle scene: an 8 x 8 m floor, two solid tables (tops at 0.75 m, centred at
    /// x = +-1.4; the object spots are near their inner edges, within reach), a closed 1 m box of walls around (3, 3), and (with `bottle`) a bottle on the first
    /// table at [`TEST_BOTTLE`].
    pub fn test_scene(bottle: bool) -> Result<TriangleScene, SceneError> {
        let mut s = TriangleScene::new();
        add_box(&mut s, "structure:floor:0", Vec3::new(-4.0, -0.05, -4.0), Vec3::new(4.0, 0.0, 4.0))?;
        add_box(&mut s, "furniture:table:0", Vec3::new(1.0, 0.0, -0.4), Vec3::new(1.8, 0.75, 0.4))?;
        add_box(&mut s, "furniture:table:1", Vec3::new(-1.8, 0.0, -0.4), Vec3::new(-1.0, 0.75, 0.4))?;
        let (c, h) = (TEST_CLOSED, 2.0);
        add_box(&mut s, "structure:wall:0", Vec3::new(c.x - 0.6, 0.0, c.y - 0.6), Vec3::new(c.x + 0.6, h, c.y - 0.5))?;
        add_box(&mut s, "structure:wall:1", Vec3::new(c.x - 0.6, 0.0, c.y + 0.5), Vec3::new(c.x + 0.6, h, c.y + 0.6))?;
        add_box(&mut s, "structure:wall:2", Vec3::new(c.x - 0.6, 0.0, c.y - 0.6), Vec3::new(c.x - 0.5, h, c.y + 0.6))?;
        add_box(&mut s, "structure:wall:3", Vec3::new(c.x + 0.5, 0.0, c.y - 0.6), Vec3::new(c.x + 0.6, h, c.y + 0.6))?;
        if bottle {
            let (meshes, _) = object_mesh("bottle").ok_or_else(|| SceneError::InvalidMesh {
                object: "bottle".into(),
                message: "no procedural bottle".into(),
            })?;
            let (positions, triangles) = merge(&meshes.iter().map(|(_, m)| m).collect::<Vec<_>>());
            s.add_object("object:bottle:0", &positions, &triangles, Affine3A::from_translation(TEST_BOTTLE))?;
        }
        Ok(s)
    }

    /// One mesh from several (positions, triangles).
    pub fn merge(meshes: &[&crate::scene::shapes::MeshData]) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for m in meshes {
            let base = positions.len() as u32;
            positions.extend_from_slice(&m.positions);
            triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
        }
        (positions, triangles)
    }

    /// The map settings of the test room (floor at 0, bounds of the floor).
    pub fn test_map_config() -> MapConfig {
        MapConfig {
            floor: FloorHeight::At(0.0),
            bounds: Some([Vec2::splat(-4.0), Vec2::splat(4.0)]),
            ..MapConfig::default()
        }
    }

    /// The test room as a navigation scene.
    pub fn test_nav_scene(bottle: bool) -> Result<NavScene, TaskFailure> {
        let scene = test_scene(bottle).map_err(|e| TaskFailure::NoScene(e.to_string()))?;
        NavScene::new(scene, PointCloudConfig::default(), test_map_config())
            .map_err(|e| TaskFailure::NoScene(e.to_string()))
    }
}
