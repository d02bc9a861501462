//! Characters walk around each other and around [`HosigObstacle`]s (the player, say), as far as
//! [`Avoidance`] says.
//!
//! - **Standing bodies** (idle characters, characters grasping, placing or sitting, obstacles) are
//!   planned around (`PlanAround`, the default): a task's route is planned with them as discs on a
//!   copy of the obstacle map ([`crate::nav::NavScene::plan_avoiding`]; when no route goes around
//!   them it is planned without them: only the scene makes a task unreachable).
//! - **Moving bodies** (`Replan`): every frame, each walking character's next [`HORIZON_S`]
//!   seconds (its generated frames, then its plan's walk) are compared with every other body's (a
//!   walking character's the same way, a standing body where it is). When two would come closer
//!   than [`CONTACT`], one of them yields: the one walking into a standing body, or of two walking
//!   ones the one with the larger entity id. It re-plans from a few frames ahead (the route-closure
//!   re-plan), around the other's path for that horizon: one re-plan at a time, at most once per
//!   [`YIELD_COOLDOWN_S`] per character.
//!
//! This is planning, not steering: the motion model generates the detour as it generates any walk,
//! so the body never slides sideways. What it cannot do is react faster than a re-plan (one
//! planning job, a fraction of a second), or avoid a body that moves in ways nobody planned
//! (the player): an obstacle is taken as standing where it is, and checked again every frame. Each
//! re-plan also throws away sampled frames, which in a crowd starves the sampler (docs/RESULTS.md).

use bevy::ecs::system::SystemParam;
use bevy::prelude::*;

use super::HosigStats;
use super::TaskSettings;
use super::active::ActiveTask;
use super::api::HosigCharacter;
use super::routes::{ReplanJob, start_replan, walking};
use crate::plugin::scene::SceneNav;
use crate::plugin::{HosigModels, HosigWorkers};
use crate::task::TaskPlanner;

/// How characters keep out of each other's way ([`super::HosigTasksPlugin::avoidance`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Reflect)]
#[reflect(Default, Debug, PartialEq)]
pub enum Avoidance {
    /// Characters walk through each other.
    Off,
    /// Routes are planned around the bodies standing when a task starts (no extra re-plans).
    #[default]
    PlanAround,
    /// Also: walkers about to meet re-plan around each other. Each such re-plan throws away
    /// sampled frames; in a crowd on 2 cores it starves the sampler (docs/RESULTS.md), so it is
    /// for a few characters.
    Replan,
}

/// Radius of a character's body for avoidance (m).
pub const BODY_RADIUS: f32 = 0.3;
/// Two bodies closer than this (centre to centre, m) are in each other's way.
pub const CONTACT: f32 = 0.7;
/// How far ahead walks are compared (s).
pub const HORIZON_S: f32 = 1.5;
/// How far ahead of the other body a detour keeps clear (s): longer than the horizon, so a body
/// that stands now and walks soon (turning on the spot before its walk) is gone round where it
/// will walk, not only where it stands.
pub const DETOUR_HORIZON_S: f32 = 3.0;
/// A character re-plans around another body at most this often (s of its playback).
pub const YIELD_COOLDOWN_S: f32 = 4.0;
/// Radius of the discs a re-plan walks around (m): the other body and some room.
const AVOID_RADIUS: f32 = 0.6;
/// Frames between compared positions (0.1 s at 30 fps).
const STEP_FRAMES: usize = 3;
/// A body whose planned path moves less than this over the horizon counts as standing (m).
const MOVING_M: f32 = 0.3;

/// An entity characters walk around (the player, a cart): its `Transform` is its centre on the
/// floor. Characters are bodies already; this is for everything else.
#[derive(Component, Clone, Copy, Debug, PartialEq, Reflect)]
#[reflect(Component, Default, Debug)]
pub struct HosigObstacle {
    /// Its radius on the floor (m).
    pub radius: f32,
}

impl Default for HosigObstacle {
    fn default() -> Self {
        Self { radius: BODY_RADIUS }
    }
}

fn floor(t: &Transform) -> Vec2 {
    Vec2::new(t.translation.x, t.translation.z)
}

/// A body's floor positions over `horizon_s`, every [`STEP_FRAMES`] frames from now: a walking
/// character's generated frames and, past them, its plan's walk (moved to where its `Transform`
/// actually is), or where it stands. Also whether it moves over that time.
fn future_positions(active: Option<&ActiveTask>, transform: &Transform, horizon_s: f32) -> (Vec<Vec2>, bool) {
    let steps = (horizon_s * 30.0) as usize / STEP_FRAMES + 1;
    let here = floor(transform);
    let Some(a) = active else { return (vec![here; steps], false) };
    let frames = &a.timeline.frames;
    let now = a.current_frame();
    if now >= frames.len() || !walking(a.timeline.phase_at(now)) {
        return (vec![here; steps], false);
    }
    // Generated frames where there are any, the plan's walk beyond them (the sampler runs a
    // segment or two ahead of playback, the horizon can reach further).
    let plan = a.timeline.plan.as_deref();
    let last = frames.len() - 1;
    let at = |f: usize| {
        let generated = |f: usize| frames[f.min(last)].root_translation.xz();
        match plan {
            Some(p) if f > last => {
                let local = |f: usize| f.checked_sub(a.timeline.plan_offset).and_then(|f| p.planned_floor_at(f));
                // Continuous at the last generated frame: the plan's move from there on.
                match (local(f), local(last)) {
                    (Some(there), Some(then)) => generated(last) + there - then,
                    _ => generated(last),
                }
            }
            _ => generated(f),
        }
    };
    let offset = here - at(now);
    let path: Vec<Vec2> = (0..steps).map(|k| at(now + k * STEP_FRAMES) + offset).collect();
    // A walk that will hardly move over the horizon (its frames end at a re-plan's switch, say)
    // stands in the way like a standing body: others yield to it.
    let moving = path[0].distance(path[steps - 1]) > MOVING_M;
    (path, moving)
}

/// One body as avoidance sees it.
struct Body {
    entity: Entity,
    /// Over [`HORIZON_S`].
    path: Vec<Vec2>,
    /// Over [`DETOUR_HORIZON_S`], for the discs of a detour around it.
    ahead: Vec<Vec2>,
    walking: bool,
    /// Re-planning already (around someone): nobody yields to it meanwhile, or two would turn away
    /// from each other at once.
    replanning: bool,
    radius: f32,
}

/// Where the bodies other than `me` stand, as discs for planning (idle characters, characters not
/// walking, obstacles).
pub(super) fn standing_bodies<'a>(
    me: Entity,
    characters: impl Iterator<Item = (Entity, &'a Transform, Option<&'a ActiveTask>)>,
    obstacles: impl Iterator<Item = (&'a Transform, &'a HosigObstacle)>,
) -> Vec<(Vec2, f32)> {
    let mut out: Vec<(Vec2, f32)> = characters
        .filter(|(e, _, _)| *e != me)
        .filter(|(_, t, a)| !future_positions(*a, t, HORIZON_S).1)
        .map(|(_, t, _)| (floor(t), AVOID_RADIUS))
        .collect();
    out.extend(obstacles.map(|(t, o)| (floor(t), o.radius + AVOID_RADIUS - BODY_RADIUS)));
    out
}

type Walkers<'a> = (Entity, &'a mut ActiveTask, &'a Transform);
type Obstacles<'a> = (Entity, &'a Transform, &'a HosigObstacle);
type Idle = (With<HosigCharacter>, Without<ActiveTask>);

/// What a re-plan around a body reads.
#[derive(SystemParam)]
pub(super) struct AvoidInputs<'w, 's> {
    settings: Res<'w, TaskSettings>,
    workers: Res<'w, HosigWorkers>,
    models: Res<'w, HosigModels>,
    stats: ResMut<'w, HosigStats>,
    scenes: Query<'w, 's, &'static SceneNav>,
}

/// Finds walks about to run into another body and re-plans the one that yields (see the module
/// docs).
pub(super) fn avoid_bodies(
    inputs: AvoidInputs,
    mut tasks: Query<Walkers>,
    idle: Query<(Entity, &Transform), Idle>,
    obstacles: Query<Obstacles, Without<HosigCharacter>>,
) {
    let AvoidInputs { settings, workers, models, mut stats, scenes } = inputs;
    if settings.avoidance != Avoidance::Replan {
        return;
    }
    let (Some(scene), Some(model)) = (scenes.iter().next(), models.motion.ready()) else { return };
    let mut bodies: Vec<Body> = tasks
        .iter()
        .map(|(e, a, t)| {
            let (path, walking) = future_positions(Some(a), t, HORIZON_S);
            let ahead = future_positions(Some(a), t, DETOUR_HORIZON_S).0;
            Body { entity: e, path, ahead, walking, replanning: a.is_replanning(), radius: BODY_RADIUS }
        })
        .collect();
    // Standing bodies: where they stand is all of their path, over either horizon.
    let standing = |entity: Entity, t: &Transform, radius: f32| {
        let path = future_positions(None, t, HORIZON_S).0;
        Body { entity, ahead: path.clone(), path, walking: false, replanning: false, radius }
    };
    bodies.extend(idle.iter().map(|(e, t)| standing(e, t, BODY_RADIUS)));
    bodies.extend(obstacles.iter().map(|(e, t, o)| standing(e, t, o.radius)));
    // One re-plan at a time: each throws away sampled frames and plans again on the workers, and
    // a crowd re-planning at once starves the sampler (measured: `cargo bench --bench crowd`).
    if bodies.iter().any(|b| b.replanning) {
        return;
    }
    let mut yields: Vec<(Entity, Vec<(Vec2, f32)>)> = Vec::new();
    for me in bodies.iter().filter(|b| b.walking) {
        let Ok((_, active, _)) = tasks.get(me.entity) else { continue };
        if active.is_replanning() || active.timeline.time_s < active.avoid_after_s {
            continue;
        }
        let goal = Vec2::new(active.timeline.planned_pelvis.x, active.timeline.planned_pelvis.z);
        let in_the_way = |other: &Body| {
            let contact = CONTACT + other.radius - BODY_RADIUS;
            me.path.iter().zip(&other.path).any(|(a, b)| a.distance(*b) < contact && a.distance(goal) > contact)
        };
        let Some(other) = bodies.iter().find(|o| {
            o.entity != me.entity
                && !o.replanning
                && (!o.walking || me.entity.to_bits() > o.entity.to_bits())
                && in_the_way(o)
        }) else {
            continue;
        };
        // Around the other's path over the detour horizon, and around everything standing nearby.
        let here = me.path[0];
        let mut discs: Vec<(Vec2, f32)> =
            other.ahead.iter().map(|p| (*p, other.radius + AVOID_RADIUS - BODY_RADIUS)).collect();
        discs.extend(
            bodies
                .iter()
                .filter(|b| b.entity != me.entity && b.entity != other.entity && !b.walking)
                .filter(|b| b.path[0].distance(here) < 4.0)
                .map(|b| (b.path[0], b.radius + AVOID_RADIUS - BODY_RADIUS)),
        );
        yields.push((me.entity, discs));
        break;
    }
    for (e, discs) in yields {
        let Ok((_, mut active, _)) = tasks.get_mut(e) else { continue };
        let active = &mut *active;
        let (Some(old), Some(after)) =
            (active.timeline.plan.clone(), active.timeline.replan_frame(settings.replan_lead_frames))
        else {
            continue;
        };
        debug!("bevy_hosig: {e} re-plans around another body from frame {after}");
        let planner = TaskPlanner { config: active.config.clone(), sgap: models.sgap.ready(), avoid: discs };
        let job = ReplanJob { after, revision: scene.revision, planner, model: model.clone(), old, put_back: false };
        start_replan(active, scene, job, &workers);
        active.avoid_after_s = active.timeline.time_s + YIELD_COOLDOWN_S;
        stats.avoidance_replans += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standing_bodies_leave_out_the_asker() {
        let t = |x: f32| Transform::from_xyz(x, 0.0, 1.0);
        let (a, b) = (Entity::from_raw_u32(1).unwrap(), Entity::from_raw_u32(2).unwrap());
        let (ta, tb, to) = (t(0.0), t(2.0), t(5.0));
        let obstacle = HosigObstacle { radius: 0.5 };
        let discs = standing_bodies(a, [(a, &ta, None), (b, &tb, None)].into_iter(), [(&to, &obstacle)].into_iter());
        assert_eq!(
            discs,
            vec![(Vec2::new(2.0, 1.0), AVOID_RADIUS), (Vec2::new(5.0, 1.0), 0.5 + AVOID_RADIUS - BODY_RADIUS)]
        );
    }
}
