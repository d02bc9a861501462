//! Inference: 10 candidates from the cVAE, a short refinement, automatic collision-aware selection,
//! anchors for the motion generator.
//!
//! Refinement of a candidate (analytic, microseconds): the feet are put back on the floor, the
//! hand target is computed exactly from the object's surface for the approach the candidate's
//! forearm shows ([`super::optimizer::hand_target`]; when the hand does not fit there, or the grip
//! fails, the nearest free approaches, up to three per candidate) and the arm re-solved to it within
//! the joint limits. Selection: the candidates are ranked by scene penetration (summed interior depth of
//! 1200 body vertices, depths under 1 mm ignored), and in that order the fingers are closed until
//! contact; the first that holds the object is chosen (so penetration comes first, contact second,
//! and fingers are closed only for as few candidates as needed).

use std::time::Instant;

use bevy::math::{Quat, Vec2, Vec3};
use candle_core::{Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use super::body::{BodyModel, penetration};
use super::cvae::{MODEL_NAME, SgapConfig, SgapDecoder, SgapStats};
use super::features::{CanonicalFrame, GraspCondition, pose_from_vector};
use super::hand::{FingerReport, close_fingers, rest_frame};
use super::object::{GraspObject, ObjectPose};
use super::optimizer::{GraspSetup, OptimizerConfig, SceneField, StandingArea, hand_target, synthesize_grasp};
use super::{GraspError, bps};
use crate::nn::{ModelFile, NoiseRng};
use crate::skeleton::ik::{TwoBoneChain, set_world_rotation, solve_two_bone};
use crate::skeleton::limits::clamp_pose;
use crate::skeleton::rotation::{heading_of, quat_to_6d, wrap_angle};
use crate::skeleton::{Hand, LEFT_ANKLE, PELVIS, Pose, RIGHT_ANKLE};

/// A trained SGAP decoder, ready for inference.
pub struct SgapModel {
    /// The configuration the decoder was trained with.
    pub config: SgapConfig,
    decoder: SgapDecoder,
    device: Device,
}

impl std::fmt::Debug for SgapModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SgapModel").field("config", &self.config).finish()
    }
}

impl SgapModel {
    /// Loads `sgap.safetensors` with its `sgap.json` config and `sgap.stats.json` statistics.
    /// Reads the files and hands them to [`SgapModel::from_bytes`].
    pub fn load(path: &std::path::Path) -> Result<Self, GraspError> {
        Self::from_bytes(path, crate::nn::model_file::ModelFileContents::read(path)?.bytes())
    }

    /// A model from the contents of its three files (read by an asset loader, or by
    /// [`SgapModel::load`]). `path` names the weights file in errors; the config and statistics
    /// files are named after it.
    pub fn from_bytes(
        path: &std::path::Path,
        bytes: crate::nn::model_file::ModelFileBytes<'_>,
    ) -> Result<Self, GraspError> {
        Self::build(path, bytes, None)
    }

    /// The random-weights ablation (`--model random`): the model at `path` (config and statistics)
    /// with every tensor replaced by Gaussian noise of its own mean and standard deviation.
    pub fn load_random(path: &std::path::Path, seed: u64) -> Result<Self, GraspError> {
        Self::build(path, crate::nn::model_file::ModelFileContents::read(path)?.bytes(), Some(seed))
    }

    fn build(
        path: &std::path::Path,
        bytes: crate::nn::model_file::ModelFileBytes<'_>,
        randomize: Option<u64>,
    ) -> Result<Self, GraspError> {
        let device = Device::Cpu;
        let file = ModelFile::<SgapConfig>::from_bytes(path, bytes, MODEL_NAME, &device)?;
        let stats: SgapStats = file
            .extra_as()?
            .ok_or_else(|| crate::nn::ModelFileError::Missing { path: crate::nn::model_file::extra_path_for(path) })?;
        if stats.input_mean.len() != super::features::ENCODER_DIM || stats.input_std.len() != stats.input_mean.len() {
            return Err(file.config_mismatch(format!("statistics of {} columns", stats.input_mean.len())).into());
        }
        let varmap = VarMap::new();
        let decoder =
            SgapDecoder::new(&file.config, &stats, VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &device))?;
        file.load_into(&varmap)?;
        if let Some(seed) = randomize {
            crate::nn::noise::randomize_like(&varmap, &mut crate::nn::NoiseRng::new(seed))?;
        }
        Ok(Self { config: file.config, decoder, device })
    }

    /// A model from a trained decoder (tests, freshly trained models).
    pub fn from_decoder(decoder: SgapDecoder) -> Self {
        Self { config: decoder.config.clone(), decoder, device: Device::Cpu }
    }

    /// `count` canonical poses for a condition, from latents drawn with `seed`.
    pub fn sample(&self, condition: &GraspCondition, count: usize, seed: u64) -> Result<Vec<Pose>, GraspError> {
        let c = condition.vector();
        let rows: Vec<f32> = (0..count).flat_map(|_| c.iter().copied()).collect();
        let cond = Tensor::from_vec(rows, (count, c.len()), &self.device)?;
        let z = NoiseRng::new(seed).normal((count, self.config.latent), &self.device)?;
        let poses: Vec<Vec<f32>> = self.decoder.decode(&cond, &z)?.to_vec2()?;
        let skeleton = &BodyModel::canonical().skeleton;
        Ok(poses.iter().map(|v| pose_from_vector(skeleton, v)).collect())
    }
}

/// One grasp problem.
pub struct GraspRequest<'a> {
    /// The object to grasp.
    pub object: &'a GraspObject,
    /// Where the object stands (world).
    pub pose: ObjectPose,
    /// The scene without the object.
    pub scene: &'a dyn SceneField,
    /// The scene's volumetric point sample without the object (world); only the context box is used.
    pub scene_points: &'a [Vec3],
    /// Height of the floor the body stands on (world y, metres).
    pub floor: f32,
    /// `None`: try the right hand, then the left.
    pub hand: Option<Hand>,
    /// cVAE candidates sampled per hand (at least 1; the optimizer path ignores it).
    pub candidates: usize,
    /// Seed of the candidates' latent draws.
    pub seed: u64,
    /// Where the pelvis may stand ([`super::optimizer::AnyFloor`] leaves it to the body check).
    pub standing: &'a dyn StandingArea,
}

/// What the motion generator needs of a grasp.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspAnchors {
    /// The grasping hand.
    pub hand: Hand,
    /// The pelvis (root) position, world metres.
    pub pelvis: [f32; 3],
    /// Heading of the pelvis, degrees about +Y (0 faces +Z).
    pub heading_deg: f32,
    /// The grasping wrist's world position (metres).
    pub wrist: [f32; 3],
    /// The wrist's world rotation, 6D.
    pub wrist_6d: [f32; 6],
    /// The 15 finger joints of the grasping hand, local rotations in 6D.
    pub fingers_6d: Vec<[f32; 6]>,
}

impl GraspAnchors {
    /// The anchors of a world `pose` grasping with `hand`.
    pub fn from_pose(body: &BodyModel, pose: &Pose, hand: Hand) -> Self {
        let world = body.skeleton.forward_kinematics(pose);
        let w = hand.wrist();
        Self {
            hand,
            pelvis: pose.root_translation.to_array(),
            heading_deg: heading_of(pose.local_rotations[PELVIS]).to_degrees(),
            wrist: world.positions[w].to_array(),
            wrist_6d: quat_to_6d(world.rotations[w]),
            fingers_6d: hand.fingers().map(|j| quat_to_6d(pose.local_rotations[j])).collect(),
        }
    }
}

/// How one candidate fared.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateScore {
    /// Summed interior depth of the 1200 checked body vertices in the scene after refinement (metres).
    pub scene_penetration: f32,
    /// Checked body vertices deeper than 1 mm inside the scene.
    pub penetrating_vertices: usize,
    /// `None` when its fingers were not closed (a better candidate held first).
    pub contact: Option<bool>,
    /// Distance of the refined wrist from its target (metres); above 30 mm the candidate is not gripped.
    pub wrist_error: f32,
}

/// The chosen grasp.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspOutcome {
    /// What the motion generator needs of the chosen pose.
    pub anchors: GraspAnchors,
    /// The chosen full-body world pose, fingers closed.
    pub pose: Pose,
    /// The grasping hand.
    pub hand: Hand,
    /// Candidates considered: cVAE samples for the hand, or the optimizer's attempts (approaches times hands).
    pub candidates: usize,
    /// Index of the chosen candidate in `scores` (0 on the optimizer path).
    pub chosen: usize,
    /// Summed interior depth of the chosen pose's checked body vertices in the scene (metres).
    pub scene_penetration: f32,
    /// Whether the fingers hold the object.
    pub contact: bool,
    /// What closing the fingers achieved for the chosen pose.
    pub fingers: FingerReport,
    /// Distance of the chosen wrist from its target (metres): the refined candidate's, or the optimizer's.
    pub wrist_error: f32,
    /// How each cVAE candidate fared, in sampling order (empty on the optimizer path).
    pub scores: Vec<CandidateScore>,
    /// Wall-clock time of the grasp call (milliseconds).
    pub grasp_ms: f64,
}

/// Depth sums under this are numerical contact, not penetration.
const PENETRATION_FLOOR: f32 = 1e-3;
/// A chosen candidate may not penetrate more than this (summed depth, m; the optimizer's bound).
const MAX_PENETRATION: f32 = 0.01;

/// Checks that apply before any candidate: height, and room for a hand at the object.
pub fn precheck(req: &GraspRequest) -> Result<(), GraspError> {
    let height = req.pose.position.y - req.floor;
    if !req.pose.position.is_finite() || !(0.15..=1.75).contains(&height) {
        return Err(GraspError::OutOfReach(format!(
            "the object stands {height:.2} m above the floor (0.15-1.75 m reachable)"
        )));
    }
    let free = (0..16).any(|k| {
        let yaw = k as f32 * std::f32::consts::TAU / 16.0;
        let (w, r) = hand_target(req.object, &req.pose, Hand::Right, yaw, 0.003);
        let (_, _, palm) = rest_frame(Hand::Right);
        req.scene.signed_distance(w + r * palm).min(req.scene.signed_distance(w)) >= 0.01
    });
    if !free {
        return Err(GraspError::Enclosed(
            "no side of the object leaves room for a hand (behind glass, inside a closed piece)".into(),
        ));
    }
    Ok(())
}

/// The approach (horizontal direction of the fingers, yaw about +Y) that a pose's forearm shows.
fn forearm_approach(body: &BodyModel, pose: &Pose, hand: Hand) -> f32 {
    let world = body.skeleton.forward_kinematics(pose);
    let (f0, _, _) = rest_frame(hand);
    let fingers = world.rotations[hand.wrist()] * f0;
    fingers.x.atan2(fingers.z)
}

/// Approaches to try for a candidate, best first: the forearm's own when the hand fits there, then
/// the free ones of 16 directions closest to it (at most [`APPROACHES_PER_CANDIDATE`]). A network
/// pose whose forearm points into the shelf wall is still a good stance for a nearby free approach.
fn approaches_for(req: &GraspRequest, hand: Hand, forearm: f32) -> Vec<f32> {
    let fits = |yaw: f32| {
        let (w, r) = hand_target(req.object, &req.pose, hand, yaw, 0.003);
        let (_, _, palm) = rest_frame(hand);
        req.scene.signed_distance(w + r * palm).min(req.scene.signed_distance(w)) >= 0.01
    };
    let mut out = Vec::with_capacity(APPROACHES_PER_CANDIDATE);
    if fits(forearm) {
        out.push(forearm);
    }
    let mut others: Vec<f32> = (0..16).map(|k| k as f32 * std::f32::consts::TAU / 16.0).filter(|y| fits(*y)).collect();
    others.sort_by(|a, b| wrap_angle(a - forearm).abs().total_cmp(&wrap_angle(b - forearm).abs()));
    out.extend(others.into_iter().filter(|y| wrap_angle(y - forearm).abs() > 0.05));
    out.truncate(APPROACHES_PER_CANDIDATE);
    if out.is_empty() {
        out.push(forearm);
    }
    out
}

/// How far a candidate's stance is stepped back from the object when it touches the scene (m).
const STANCE_STEPS_BACK: [f32; 2] = [0.04, 0.08];
/// A refined candidate whose wrist misses its target by more than this is not gripped (m).
const MAX_WRIST_ERROR: f32 = 0.03;

/// Approaches refined and gripped per candidate before it is given up.
const APPROACHES_PER_CANDIDATE: usize = 3;

/// The wrist position and rotation that refinement moves a candidate to for an approach (3 mm
/// between palm and object); the raw evaluation measures the network's wrist against the same target.
fn refine_target(req: &GraspRequest, hand: Hand, approach: f32) -> (Vec3, Quat) {
    hand_target(req.object, &req.pose, hand, approach, 0.003)
}

/// Refines a candidate world pose in place for an approach; returns the wrist error.
fn refine(body: &BodyModel, req: &GraspRequest, pose: &mut Pose, hand: Hand, approach: f32) -> f32 {
    let sk = &body.skeleton;
    let world = sk.forward_kinematics(pose);
    let heading = heading_of(pose.local_rotations[PELVIS]);
    // Feet flat on the floor where they are.
    let rest = sk.rest_positions();
    for (side, ankle) in [(Hand::Left, LEFT_ANKLE), (Hand::Right, RIGHT_ANKLE)] {
        let p = world.positions[ankle];
        let target = Vec3::new(p.x, req.floor + rest[ankle].y, p.z);
        let forward = Quat::from_rotation_y(heading) * Vec3::Z;
        solve_two_bone(sk, pose, TwoBoneChain::leg(side), target, target + forward + Vec3::Y * 0.45);
        let w = sk.forward_kinematics(pose);
        set_world_rotation(pose, &w.rotations, ankle, Quat::from_rotation_y(heading));
    }
    let (wrist, rotation) = refine_target(req, hand, approach);
    let chain = TwoBoneChain::arm(hand);
    let mut error = f32::INFINITY;
    for _ in 0..3 {
        let w = sk.forward_kinematics(pose);
        let elbow = w.positions[chain.mid];
        // Keep the elbow on the side the network put it.
        solve_two_bone(sk, pose, chain, wrist, elbow + Vec3::NEG_Y * 0.05);
        let w = sk.forward_kinematics(pose);
        set_world_rotation(pose, &w.rotations, hand.wrist(), rotation);
        clamp_pose(pose);
        let w = sk.forward_kinematics(pose);
        error = w.positions[hand.wrist()].distance(wrist);
        if error < 2e-3 {
            break;
        }
    }
    error
}

fn scene_penetration(body: &BodyModel, req: &GraspRequest, pose: &Pose) -> (usize, f32) {
    let world = body.skeleton.forward_kinematics(pose);
    let points = body.posed(&body.transforms(&world), &body.check);
    penetration(&points, |p| req.scene.signed_distance(p))
}

/// Closes the fingers of `pose` on the object; the report.
fn grip(body: &BodyModel, req: &GraspRequest, pose: &mut Pose, hand: Hand) -> FingerReport {
    let object_sd = |p: Vec3| req.object.signed_distance(&req.pose, p);
    let scene_sd = |p: Vec3| req.scene.signed_distance(p);
    close_fingers(&body.skeleton, pose, hand, &object_sd, &scene_sd)
}

/// One cVAE candidate before refinement.
struct NetworkCandidate {
    /// The decoded pose in the world.
    pose: Pose,
    /// Approaches to refine it for, best first ([`approaches_for`]; never empty).
    approaches: Vec<f32>,
}

/// The cVAE's candidates for a prepared condition (its frame says the hand), before any
/// refinement: each one's world pose as decoded, and the approaches to try for it, best first.
/// Selection and both evaluations start from this, so they judge the same candidates.
fn network_candidates(
    model: &SgapModel,
    body: &BodyModel,
    req: &GraspRequest,
    condition: &GraspCondition,
) -> Result<(Hand, Vec<NetworkCandidate>), GraspError> {
    let hand = if condition.frame.mirrored { Hand::Left } else { Hand::Right };
    let frame: CanonicalFrame = condition.frame;
    let canonical = model.sample(condition, req.candidates.max(1), req.seed)?;
    let raw = canonical
        .iter()
        .map(|c| {
            let pose = frame.pose_from_canonical(c);
            let approaches = approaches_for(req, hand, forearm_approach(body, &pose, hand));
            NetworkCandidate { pose, approaches }
        })
        .collect();
    Ok((hand, raw))
}

/// The cVAE path: candidates, refinement, selection. See the [module docs](self).
pub fn grasp_with_model(model: &SgapModel, body: &BodyModel, req: &GraspRequest) -> Result<GraspOutcome, GraspError> {
    let started = Instant::now();
    precheck(req)?;
    let hands: Vec<Hand> = req.hand.map_or(vec![Hand::Right, Hand::Left], |h| vec![h]);
    let mut last_error = GraspError::Invalid("no hand to try".into());
    for hand in hands {
        let condition = GraspCondition::new(req.object, &req.pose, req.scene_points, req.floor, hand);
        match select_candidates(model, body, req, &condition) {
            Ok(mut outcome) => {
                outcome.grasp_ms = started.elapsed().as_secs_f64() * 1e3;
                return Ok(outcome);
            }
            Err(e) => last_error = e,
        }
    }
    Err(last_error)
}

/// Candidates for a prepared condition (its frame says the hand), refined, ranked and gripped
/// until one holds. `grasp_ms` covers this call only.
pub fn select_candidates(
    model: &SgapModel,
    body: &BodyModel,
    req: &GraspRequest,
    condition: &GraspCondition,
) -> Result<GraspOutcome, GraspError> {
    let started = Instant::now();
    let (hand, raw) = network_candidates(model, body, req, condition)?;
    // A stance that touches the furniture is stepped back from the object (the arm has slack),
    // keeping the first that is free or the least penetrating; each step stays on standing floor.
    let refined = |k: usize, approach: f32| {
        let object = req.pose.position;
        let root = raw[k].pose.root_translation;
        let away = Vec3::new(root.x - object.x, 0.0, root.z - object.z).normalize_or(Vec3::Z);
        let at = |step: f32| {
            let mut pose = raw[k].pose.clone();
            pose.root_translation += away * step;
            let wrist_error = refine(body, req, &mut pose, hand, approach);
            let (count, depth) = scene_penetration(body, req, &pose);
            (pose, CandidateScore { scene_penetration: depth, penetrating_vertices: count, contact: None, wrist_error })
        };
        let free = |s: &CandidateScore| s.scene_penetration < PENETRATION_FLOOR && s.wrist_error <= MAX_WRIST_ERROR;
        let mut best = at(0.0);
        for step in STANCE_STEPS_BACK {
            if free(&best.1) {
                break;
            }
            let stepped = root + away * step;
            if !req.standing.can_stand(Vec2::new(stepped.x, stepped.z)) {
                break;
            }
            // A free stance wins; otherwise a shallower one whose arm still reaches.
            let next = at(step);
            let better = free(&next.1) || next.1.scene_penetration < best.1.scene_penetration;
            if better && next.1.wrist_error <= MAX_WRIST_ERROR {
                best = next;
            }
        }
        best
    };
    let mut candidates: Vec<(Pose, CandidateScore)> =
        (0..raw.len()).map(|k| refined(k, raw[k].approaches[0])).collect();
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    let key = |s: &CandidateScore| {
        let pen = if s.scene_penetration < PENETRATION_FLOOR { 0.0 } else { s.scene_penetration };
        (pen, s.wrist_error)
    };
    order.sort_by(|&a, &b| {
        key(&candidates[a].1).partial_cmp(&key(&candidates[b].1)).unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut gripped = 0;
    // Refinement keeps the root, so a candidate's stance is known before any grip.
    let stands = |i: usize| {
        let root = raw[i].pose.root_translation;
        req.standing.can_stand(Vec2::new(root.x, root.z))
    };
    for &i in order.iter().filter(|&&i| stands(i)) {
        for (n, &approach) in raw[i].approaches.iter().enumerate() {
            if n > 0 {
                candidates[i] = refined(i, approach);
            }
            if candidates[i].1.scene_penetration > MAX_PENETRATION || candidates[i].1.wrist_error > MAX_WRIST_ERROR {
                continue;
            }
            gripped += 1;
            let fingers = grip(body, req, &mut candidates[i].0, hand);
            candidates[i].1.contact = Some(fingers.holds());
            if fingers.holds() {
                let (count, depth) = scene_penetration(body, req, &candidates[i].0);
                candidates[i].1.scene_penetration = depth;
                candidates[i].1.penetrating_vertices = count;
                let pose = candidates[i].0.clone();
                return Ok(GraspOutcome {
                    anchors: GraspAnchors::from_pose(body, &pose, hand),
                    pose,
                    hand,
                    candidates: candidates.len(),
                    chosen: i,
                    scene_penetration: depth,
                    contact: true,
                    fingers,
                    wrist_error: candidates[i].1.wrist_error,
                    scores: candidates.into_iter().map(|c| c.1).collect(),
                    grasp_ms: started.elapsed().as_secs_f64() * 1e3,
                });
            }
        }
    }
    let least = candidates.iter().map(|c| c.1.scene_penetration).fold(f32::INFINITY, f32::min);
    Err(if !(0..raw.len()).any(stands) {
        GraspError::NoStandingRoom(format!(
            "none of {} candidates for the {hand:?} hand stands on the floor",
            raw.len()
        ))
    } else if gripped == 0 && least > MAX_PENETRATION {
        GraspError::Collides { penetration: least }
    } else if gripped == 0 {
        GraspError::OutOfReach(format!(
            "no candidate for the {hand:?} hand brings the wrist within 30 mm of the object"
        ))
    } else {
        GraspError::NoContact(format!(
            "none of {gripped} collision-free candidates for the {hand:?} hand holds the object"
        ))
    })
}

/// The optimizer path (exact, slower): the best of several approaches around the object.
pub fn grasp_with_optimizer(
    body: &BodyModel,
    req: &GraspRequest,
    config: &OptimizerConfig,
) -> Result<GraspOutcome, GraspError> {
    let started = Instant::now();
    precheck(req)?;
    let hands: Vec<Hand> = req.hand.map_or(vec![Hand::Right, Hand::Left], |h| vec![h]);
    let mut best: Option<super::optimizer::SolvedGrasp> = None;
    let mut last_error = None;
    let mut tried = 0;
    for hand in hands {
        for k in 0..12 {
            let yaw = k as f32 * std::f32::consts::TAU / 12.0 - std::f32::consts::PI;
            let setup = GraspSetup {
                object: req.object,
                pose: req.pose,
                scene: req.scene,
                floor: req.floor,
                standing: req.standing,
            };
            tried += 1;
            match synthesize_grasp(body, &setup, hand, yaw, config) {
                Ok(s) => {
                    if best.as_ref().is_none_or(|b| s.scene_penetration < b.scene_penetration) {
                        best = Some(s);
                    }
                }
                Err(e) => last_error = Some(e),
            }
        }
    }
    let solved = best.ok_or_else(|| last_error.unwrap_or_else(|| GraspError::Invalid("nothing tried".into())))?;
    Ok(GraspOutcome {
        anchors: GraspAnchors::from_pose(body, &solved.pose, solved.hand),
        hand: solved.hand,
        candidates: tried,
        chosen: 0,
        scene_penetration: solved.scene_penetration,
        contact: solved.contact(),
        fingers: solved.fingers,
        wrist_error: solved.wrist_error,
        scores: vec![],
        pose: solved.pose,
        grasp_ms: started.elapsed().as_secs_f64() * 1e3,
    })
}

/// The scene points for a request: the cloud without the object, cropped to the context box.
pub fn context_points(cloud: &[Vec3], object_base: Vec3, floor: f32) -> Vec<Vec3> {
    bps::scene_box_points(cloud, object_base, floor)
}

/// A GLB of our humanoid holding the object: the pose as a one-keyframe animation `grasp` on the
/// skinned mannequin, and the object as a mesh node at its pose.
pub fn grasp_glb(
    pose: &Pose,
    object: &GraspObject,
    object_pose: &ObjectPose,
) -> Result<Vec<u8>, crate::gltf_write::GlbError> {
    use crate::gltf_write::{AnimationChannel, Material, Node, Primitive};
    let skeleton = &BodyModel::canonical().skeleton;
    let mut glb = crate::humanoid::humanoid_glb_builder(skeleton);
    let mut channels =
        vec![AnimationChannel::translation(crate::skeleton::PELVIS, vec![0.0], vec![pose.root_translation])];
    for (j, q) in pose.local_rotations.iter().enumerate() {
        channels.push(AnimationChannel::rotation(j, vec![0.0], vec![*q]));
    }
    glb.add_animation("grasp", channels);
    let (positions, triangles) = &object.mesh;
    let flat: Vec<u32> = triangles.iter().flatten().copied().collect();
    let normals: Vec<Vec3> = positions.iter().map(|p| Vec3::new(p.x, 0.0, p.z).normalize_or(Vec3::Y)).collect();
    let material = glb.add_material(Material::new(object.kind.clone(), [0.2, 0.5, 0.8], 0.4));
    let p = glb.add_vec3s(positions);
    let n = glb.add_vec3s(&normals);
    let i = glb.add_u32_indices(&flat);
    let mesh = glb
        .add_mesh(object.kind.clone(), vec![Primitive::new(p).with_normals(n).with_indices(i).with_material(material)]);
    let node = glb.add_node(
        Node::named(format!("object:{}", object.kind))
            .with_mesh(mesh)
            .with_translation(object_pose.position)
            .with_rotation(Quat::from_rotation_y(object_pose.yaw)),
    );
    glb.add_scene_root(node);
    glb.to_bytes()
}

/// One candidate, for evaluation: as the network decoded it, and refined and gripped.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CandidateEval {
    /// Summed interior depth of the checked body vertices in the scene after refinement (metres).
    pub scene_penetration: f32,
    /// Whether the closed fingers of the refined pose hold the object.
    pub contact: bool,
    /// Depth of the deepest finger or palm point inside the object after refinement (metres; 0 when none).
    pub object_penetration: f32,
    /// Distance of the refined wrist from its target (metres).
    pub wrist_error: f32,
    /// The same candidate before refinement.
    pub raw: RawCandidate,
}

/// One candidate as the network decoded it (no refinement), for evaluation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RawCandidate {
    /// Distance of the decoded wrist from the target that refinement moves it to (metres): the hand
    /// target of the first approach selection tries for this candidate.
    pub wrist_distance: f32,
    /// Summed interior depth of the checked body vertices in the scene (metres), feet where the network put them.
    pub scene_penetration: f32,
    /// Checked body vertices deeper than 1 mm inside the scene.
    pub penetrating_vertices: usize,
    /// Whether the fingers, closed where the decoded wrist is, hold the object.
    pub contact: bool,
    /// Depth of the deepest finger or palm point inside the object (metres; 0 when none).
    pub object_penetration: f32,
}

/// Every candidate for one hand (or `req.hand` when the request names one), sampled as selection
/// samples them, measured twice, without selection (the all-candidates statistics):
/// - as decoded: what the cVAE contributes before refinement corrects it. Contact is the same test
///   as for the refined pose: the grip step closes the fingers from open until they touch; it moves
///   no other joint, so the wrist and feet stay where the network put them;
/// - refined for the first approach selection would try, then gripped.
pub fn evaluate_candidates(
    model: &SgapModel,
    body: &BodyModel,
    req: &GraspRequest,
    hand: Hand,
) -> Result<Vec<CandidateEval>, GraspError> {
    let hand = req.hand.unwrap_or(hand);
    let condition = GraspCondition::new(req.object, &req.pose, req.scene_points, req.floor, hand);
    let (hand, candidates) = network_candidates(model, body, req, &condition)?;
    Ok(candidates
        .into_iter()
        .map(|NetworkCandidate { pose, approaches }| {
            let approach = approaches[0];
            let mut decoded = pose.clone();
            let (target, _) = refine_target(req, hand, approach);
            let wrist = body.skeleton.forward_kinematics(&decoded).positions[hand.wrist()];
            let fingers = grip(body, req, &mut decoded, hand);
            let (count, depth) = scene_penetration(body, req, &decoded);
            let raw = RawCandidate {
                wrist_distance: wrist.distance(target),
                scene_penetration: depth,
                penetrating_vertices: count,
                contact: fingers.holds(),
                object_penetration: fingers.object_penetration,
            };
            let mut refined = pose;
            let wrist_error = refine(body, req, &mut refined, hand, approach);
            let fingers = grip(body, req, &mut refined, hand);
            let (_, depth) = scene_penetration(body, req, &refined);
            CandidateEval {
                scene_penetration: depth,
                contact: fingers.holds(),
                object_penetration: fingers.object_penetration,
                wrist_error,
                raw,
            }
        })
        .collect())
}

/// Which path produced a grasp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspMethod {
    /// The cVAE's candidates, refined and selected.
    Sgap,
    /// The grasp synthesis optimizer (no model, or the model found no grasp).
    Optimizer,
}

/// The model's grasp when it finds one, else the optimizer's (the exact fallback); without a model,
/// the optimizer's. The error is the optimizer's, which names the reason exactly.
pub fn grasp_pose(
    model: Option<&SgapModel>,
    body: &BodyModel,
    req: &GraspRequest,
) -> Result<(GraspOutcome, GraspMethod), GraspError> {
    let started = Instant::now();
    if let Some(model) = model {
        match grasp_with_model(model, body, req) {
            Ok(o) => return Ok((o, GraspMethod::Sgap)),
            // Checks before any candidate are final.
            Err(e @ (GraspError::Enclosed(_) | GraspError::Invalid(_))) => return Err(e),
            Err(GraspError::OutOfReach(m)) if m.contains("above the floor") => return Err(GraspError::OutOfReach(m)),
            Err(_) => {}
        }
    }
    let mut outcome = grasp_with_optimizer(body, req, &OptimizerConfig::default())?;
    outcome.grasp_ms = started.elapsed().as_secs_f64() * 1e3;
    Ok((outcome, GraspMethod::Optimizer))
}
