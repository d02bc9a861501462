//! Training SGAP: differentiable forward kinematics and skinning of decoded poses, the cVAE's losses
//! (pose, body vertices, KL, scene distance; see [`super::cvae`]) and the resumable training loop.

use std::path::PathBuf;
use std::time::Instant;

use candle_core::{D, DType, Device, IndexOp, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::Serialize;

use super::GraspError;
use super::body::{BODY_SAMPLES, BodyModel};
use super::cvae::{MODEL_NAME, SgapConfig, SgapDecoder, SgapEncoder, SgapStats};
use super::dataset::GraspDataset;
use super::features::{
    CONDITION, CONDITION_DIM, ENCODER_DIM, POSE, POSE_DIM, RECORD_LEN, SCENE_POINT_COUNT, SCENE_POINTS, VERTICES,
};
use crate::learn::LearnError;
use crate::learn::{AdamW, AdamWParams, CheckpointMeta, LossLog, Progress, resume_or_start, save_checkpoint};
use crate::nn::{NoiseRng, reinit_varmap, save_model_file};
use crate::skeleton::{BODY_JOINTS, Hand, JOINT_COUNT, LEFT_HAND_FIRST, PARENTS, RELAXED_CURL, finger_curl_rotations};

// Training failures (a checkpoint, the loss log) reach the grasp commands as grasp errors; the
// conversion lives here so the runtime error type never names a training module.
impl From<LearnError> for GraspError {
    fn from(e: LearnError) -> Self {
        GraspError::Training(e.to_string())
    }
}

/// Differentiable forward kinematics and skinning of decoded poses (B, 225).
pub struct BodyTensors {
    offsets: Vec<Tensor>,
    left_fingers: Vec<Tensor>,
    skin_joints: Tensor,
    skin_locals: Tensor,
    skin_weights: Tensor,
}

fn mat3_tensor(m: bevy::math::Mat3, device: &Device) -> candle_core::Result<Tensor> {
    // Row-major 3 x 3.
    let r = m.transpose().to_cols_array();
    Tensor::from_slice(&r, (3, 3), device)
}

impl BodyTensors {
    /// Constant tensors of `body` on `device`: skeleton offsets, the relaxed left-hand finger rotations and
    /// the skinning of the 400 sampled vertices.
    pub fn new(body: &BodyModel, device: &Device) -> candle_core::Result<Self> {
        let sk = &body.skeleton;
        let offsets =
            sk.offsets.iter().map(|o| Tensor::from_slice(&o.to_array(), (3, 1), device)).collect::<Result<_, _>>()?;
        let relaxed = finger_curl_rotations(sk, Hand::Left, RELAXED_CURL);
        let left_fingers = relaxed
            .iter()
            .map(|q| mat3_tensor(bevy::math::Mat3::from_quat(*q), device))
            .collect::<candle_core::Result<_>>()?;
        let rest = sk.rest_positions();
        let mut joints = Vec::with_capacity(BODY_SAMPLES * 4);
        let mut locals = Vec::with_capacity(BODY_SAMPLES * 12);
        let mut weights = Vec::with_capacity(BODY_SAMPLES * 4);
        for &v in &body.samples {
            let p = body.mesh.positions[v];
            for k in 0..4 {
                let j = body.mesh.joint_indices[v][k] as usize;
                joints.push(j as u32);
                locals.extend_from_slice(&(p - rest[j]).to_array());
                weights.push(body.mesh.joint_weights[v][k]);
            }
        }
        Ok(Self {
            offsets,
            left_fingers,
            skin_joints: Tensor::from_vec(joints, BODY_SAMPLES * 4, device)?,
            skin_locals: Tensor::from_vec(locals, (BODY_SAMPLES * 4, 3, 1), device)?,
            skin_weights: Tensor::from_vec(weights, (BODY_SAMPLES, 4, 1), device)?,
        })
    }

    /// Gram-Schmidt 6D -> rotation matrices: (B, N, 6) -> (B, N, 3, 3).
    fn matrices(six: &Tensor) -> candle_core::Result<Tensor> {
        let a = six.narrow(D::Minus1, 0, 3)?;
        let b = six.narrow(D::Minus1, 3, 3)?;
        let x = a.broadcast_div(&(a.sqr()?.sum_keepdim(D::Minus1)? + 1e-8)?.sqrt()?)?;
        let d = (&x * &b)?.sum_keepdim(D::Minus1)?;
        let y = (&b - x.broadcast_mul(&d)?)?;
        let y = y.broadcast_div(&(y.sqr()?.sum_keepdim(D::Minus1)? + 1e-8)?.sqrt()?)?;
        let c = |t: &Tensor, i: usize| t.narrow(D::Minus1, i, 1);
        let (x0, x1, x2) = (c(&x, 0)?, c(&x, 1)?, c(&x, 2)?);
        let (y0, y1, y2) = (c(&y, 0)?, c(&y, 1)?, c(&y, 2)?);
        let z = Tensor::cat(
            &[((&x1 * &y2)? - (&x2 * &y1)?)?, ((&x2 * &y0)? - (&x0 * &y2)?)?, ((&x0 * &y1)? - (&x1 * &y0)?)?],
            D::Minus1,
        )?;
        Tensor::stack(&[&x, &y, &z], D::Minus1)
    }

    /// Joint positions (B, 52, 3) and the 400 sampled vertices (B, 400, 3) of raw pose values.
    pub fn forward(&self, pose: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let batch = pose.dim(0)?;
        let root = pose.narrow(1, 0, 3)?;
        let rotations = Self::matrices(&pose.narrow(1, 3, POSE_DIM - 3)?.reshape((batch, BODY_JOINTS + 15, 6))?)?;
        let mut world_r: Vec<Tensor> = Vec::with_capacity(JOINT_COUNT);
        let mut world_p: Vec<Tensor> = Vec::with_capacity(JOINT_COUNT);
        for j in 0..JOINT_COUNT {
            let local = if j < BODY_JOINTS {
                Some(rotations.i((.., j))?)
            } else if j < LEFT_HAND_FIRST + 15 {
                None
            } else {
                Some(rotations.i((.., BODY_JOINTS + j - (LEFT_HAND_FIRST + 15)))?)
            };
            match PARENTS[j] {
                None => {
                    world_r.push(local.unwrap_or(rotations.i((.., 0))?));
                    world_p.push(root.clone());
                }
                Some(p) => {
                    let r = match local {
                        Some(l) => world_r[p].matmul(&l)?,
                        None => world_r[p].broadcast_matmul(&self.left_fingers[j - LEFT_HAND_FIRST])?,
                    };
                    let step = world_r[p].broadcast_matmul(&self.offsets[j])?.squeeze(2)?;
                    world_p.push((&world_p[p] + step)?);
                    world_r.push(r);
                }
            }
        }
        let r = Tensor::stack(&world_r, 1)?.contiguous()?;
        let p = Tensor::stack(&world_p, 1)?.contiguous()?;
        let r_sel = r.index_select(&self.skin_joints, 1)?;
        let moved = r_sel.broadcast_matmul(&self.skin_locals)?.squeeze(3)?;
        let moved = (moved + p.index_select(&self.skin_joints, 1)?)?;
        let vertices = moved.reshape((batch, BODY_SAMPLES, 4, 3))?.broadcast_mul(&self.skin_weights)?.sum(2)?;
        Ok((p, vertices))
    }
}

/// The full model for training.
pub struct SgapTrainer {
    /// The configuration being trained.
    pub config: SgapConfig,
    /// Normalization statistics of the training rows (shipped with the model).
    pub stats: SgapStats,
    /// All trainable variables, encoder (`enc.`) and decoder (`dec.`).
    pub varmap: VarMap,
    encoder: SgapEncoder,
    /// The decoder, whose variables are what ships.
    pub decoder: SgapDecoder,
    body: BodyTensors,
    device: Device,
}

/// One step's loss terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossTerms {
    /// The weighted sum that is minimized.
    pub total: f64,
    /// Mean absolute error of the decoded raw pose values.
    pub pose: f64,
    /// Mean absolute error of the decoded pose's 400 sampled vertices (metres).
    pub vertices: f64,
    /// KL divergence of the latent from a standard normal (summed over the latent, mean over the batch).
    pub kl: f64,
    /// `L_sd`: mean squared distance (m²) of the 22 body joints to the scene points within 0.3 m; 0 when the
    /// model is not scene-aware or its weight is 0.
    pub scene: f64,
}

impl SgapTrainer {
    /// A freshly initialized model (weights seeded from `config.seed`) on `device`.
    pub fn new(config: &SgapConfig, stats: SgapStats, device: &Device) -> candle_core::Result<Self> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let encoder = SgapEncoder::new(config, &stats, vb.clone())?;
        let decoder = SgapDecoder::new(config, &stats, vb)?;
        let body = BodyTensors::new(BodyModel::canonical(), device)?;
        reinit_varmap(&varmap, &mut NoiseRng::with_stream(config.seed, 7))?;
        Ok(Self { config: config.clone(), stats, varmap, encoder, decoder, body, device: device.clone() })
    }

    /// Losses of a batch of records (B, RECORD_LEN); `noise`: standard normal (B, latent).
    pub fn losses(&self, batch: &Tensor, noise: &Tensor) -> candle_core::Result<(Tensor, LossTerms)> {
        let w = self.config.weights;
        let gt_pose = batch.narrow(1, POSE.start, POSE_DIM)?;
        let gt_vertices = batch.narrow(1, VERTICES.start, VERTICES.len())?.reshape(((), BODY_SAMPLES, 3))?;
        let (mu, logvar) = self.encoder.encode(&batch.narrow(1, 0, ENCODER_DIM)?)?;
        let z = (&mu + (noise * (&logvar * 0.5)?.exp()?)?)?;
        let condition = batch.narrow(1, CONDITION.start, CONDITION_DIM)?;
        let pose = self.decoder.decode(&condition, &z)?;
        let (joints, vertices) = self.body.forward(&pose)?;
        let pose_loss = (&pose - &gt_pose)?.abs()?.mean_all()?;
        let vertex_loss = (&vertices - &gt_vertices)?.abs()?.mean_all()?;
        let kl = ((mu.sqr()? + logvar.exp()? - &logvar)? - 1.0)?.sum(1)?.mean_all()? * 0.5;
        let kl = kl?;
        let mut total = ((&pose_loss * w.pose)? + (&vertex_loss * w.vertices)?)?;
        total = (total + (&kl * w.kl)?)?;
        let mut scene_value = 0.0;
        if self.config.scene_aware && w.scene != 0.0 {
            let points =
                batch.narrow(1, SCENE_POINTS.start, SCENE_POINTS.len())?.reshape(((), SCENE_POINT_COUNT, 3))?;
            let body_joints = joints.narrow(1, 0, BODY_JOINTS)?;
            // Squared distances (B, 22, 256) via |a|^2 + |b|^2 - 2 a.b.
            let a2 = body_joints.sqr()?.sum_keepdim(2)?;
            let b2 = points.sqr()?.sum_keepdim(2)?.transpose(1, 2)?;
            let ab = body_joints.matmul(&points.transpose(1, 2)?.contiguous()?)?;
            let d2 = (a2.broadcast_add(&b2)? - (ab * 2.0)?)?.relu()?;
            let mask = d2.detach().lt(0.09f32)?.to_dtype(DType::F32)?;
            let count = mask.sum_all()?.to_scalar::<f32>()?.max(1.0);
            let scene = ((&d2 * &mask)?.sum_all()? / count as f64)?;
            scene_value = scene.to_scalar::<f32>()? as f64;
            total = (total + (scene * w.scene)?)?;
        }
        let terms = LossTerms {
            total: total.to_scalar::<f32>()? as f64,
            pose: pose_loss.to_scalar::<f32>()? as f64,
            vertices: vertex_loss.to_scalar::<f32>()? as f64,
            kl: kl.to_scalar::<f32>()? as f64,
            scene: scene_value,
        };
        Ok((total, terms))
    }

    /// Records `rows` of the data set as a (B, RECORD_LEN) tensor.
    pub fn batch(&self, records: &[f32], rows: &[usize]) -> candle_core::Result<Tensor> {
        let mut data = Vec::with_capacity(rows.len() * RECORD_LEN);
        for &r in rows {
            data.extend_from_slice(&records[r * RECORD_LEN..(r + 1) * RECORD_LEN]);
        }
        Tensor::from_vec(data, (rows.len(), RECORD_LEN), &self.device)
    }

    /// The decoder's variables only (what ships).
    pub fn decoder_varmap(&self) -> VarMap {
        let shipped = VarMap::new();
        if let (Ok(all), Ok(mut out)) = (self.varmap.data().lock(), shipped.data().lock()) {
            for (name, var) in all.iter().filter(|(n, _)| n.starts_with("dec.")) {
                out.insert(name.clone(), var.clone());
            }
        }
        shipped
    }
}

/// Options of a training run.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Directory of the data set ([`super::dataset::build_dataset`]'s output).
    pub data: PathBuf,
    /// Where the trained model file goes.
    pub out: PathBuf,
    /// Directory for checkpoints, `loss.csv` and `loss.png`.
    pub checkpoints: PathBuf,
    /// Continue from the checkpoint in `checkpoints` (which must exist, made with the same configuration
    /// but for `steps`) instead of starting at step 0.
    pub resume: bool,
    /// Stop after this many seconds (whatever the step count).
    pub max_seconds: f64,
    /// Steps per row of `loss.csv` (each row averages them).
    pub log_every: u64,
    /// Steps between checkpoints and validation evaluations.
    pub checkpoint_every: u64,
    /// Hide the progress display.
    pub quiet: bool,
}

/// What a run did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainReport {
    /// Steps reached (counting those before a resume).
    pub steps: u64,
    /// Wall-clock time of this run (seconds).
    pub seconds: f64,
    /// Total training loss of the last logged row (NaN when none was logged).
    pub train_loss: f64,
    /// Total loss on the validation rows at the end.
    pub validation_loss: f64,
    /// Pose loss on the validation rows at the end.
    pub validation_pose: f64,
    /// Vertex loss on the validation rows at the end (metres).
    pub validation_vertices: f64,
    /// Records trained on.
    pub train_samples: usize,
    /// Records held out for validation (the last 5% of the data set, at least 2).
    pub validation_samples: usize,
    /// Where the model file was written.
    pub out: PathBuf,
}

/// Trains SGAP on a data set built by [`super::dataset::build_dataset`]; writes the model (decoder
/// weights + config + statistics) to `options.out`, checkpoints, `loss.csv` and `loss.png` to
/// `options.checkpoints`.
pub fn train(config: &SgapConfig, options: &TrainOptions) -> Result<TrainReport, GraspError> {
    let started = Instant::now();
    let dataset = GraspDataset::load(&options.data)?;
    if dataset.len() < 10 {
        return Err(GraspError::Dataset {
            path: options.data.clone(),
            reason: format!("{} records; need at least 10", dataset.len()),
        });
    }
    let device = Device::Cpu;
    let validation_count = (dataset.len() / 20).max(2);
    let train_rows: Vec<usize> = (0..dataset.len() - validation_count).collect();
    let validation_rows: Vec<usize> = (dataset.len() - validation_count..dataset.len()).collect();
    let stats = SgapStats::from_records(&dataset.records, &train_rows);
    let mut trainer = SgapTrainer::new(config, stats, &device)?;
    let params = AdamWParams { lr: config.learning_rate, max_grad_norm: Some(10.0), ..AdamWParams::default() };
    let mut optimizer = AdamW::new(&trainer.varmap, params)?;
    let config_json = serde_json::to_value(config).map_err(|e| GraspError::Invalid(e.to_string()))?;
    let resumed = resume_or_start(
        &options.checkpoints,
        options.resume,
        &config_json,
        &["steps"],
        &mut trainer.varmap,
        Some(&mut optimizer),
    )?;
    let start_step = resumed.as_ref().map_or(0, |m| m.step);
    let columns = ["total", "pose", "vertices", "kl", "scene", "validation"];
    std::fs::create_dir_all(&options.checkpoints)
        .map_err(|e| GraspError::Dataset { path: options.checkpoints.clone(), reason: e.to_string() })?;
    let log_path = options.checkpoints.join("loss.csv");
    let mut log = if options.resume {
        LossLog::resume(&log_path, &columns, start_step)?
    } else {
        LossLog::create(&log_path, &columns)?
    };
    let mut progress = Progress::new("train sgap", start_step, config.steps);
    if options.quiet {
        progress = progress.hidden();
    }
    // The noise stream depends on the step, so a resumed run continues the same sequence.
    let mut order: Vec<usize> = Vec::new();
    let mut cursor = usize::MAX;
    let mut epoch = u64::MAX;
    let mut running = LossTerms::default();
    let mut running_n = 0.0f64;
    let mut validation = LossTerms::default();
    let mut step = start_step;
    let evaluate = |trainer: &SgapTrainer| -> Result<LossTerms, GraspError> {
        let mut rng = NoiseRng::new(config.seed ^ 0xFFFF);
        let mut sum = LossTerms::default();
        let mut n = 0.0;
        for chunk in validation_rows.chunks(config.batch) {
            let batch = trainer.batch(&dataset.records, chunk)?;
            let noise = rng.normal((chunk.len(), config.latent), &device)?;
            let (_, t) = trainer.losses(&batch, &noise)?;
            let k = chunk.len() as f64;
            sum.total += t.total * k;
            sum.pose += t.pose * k;
            sum.vertices += t.vertices * k;
            n += k;
        }
        Ok(LossTerms { total: sum.total / n, pose: sum.pose / n, vertices: sum.vertices / n, ..LossTerms::default() })
    };
    while step < config.steps && started.elapsed().as_secs_f64() < options.max_seconds {
        let batch_size = config.batch.min(train_rows.len());
        let this_epoch = step * batch_size as u64 / train_rows.len() as u64;
        if this_epoch != epoch || cursor + batch_size > order.len() {
            epoch = this_epoch;
            order = NoiseRng::with_stream(config.seed, epoch).permutation(train_rows.len());
            cursor = ((step * batch_size as u64) % train_rows.len() as u64) as usize;
            if cursor + batch_size > order.len() {
                cursor = 0;
            }
        }
        let rows: Vec<usize> = order[cursor..cursor + batch_size].iter().map(|&i| train_rows[i]).collect();
        cursor += batch_size;
        let batch = trainer.batch(&dataset.records, &rows)?;
        let noise = NoiseRng::with_stream(config.seed, 1 << 32 | step).normal((batch_size, config.latent), &device)?;
        let (loss, terms) = trainer.losses(&batch, &noise)?;
        optimizer.backward_step(&loss)?;
        step += 1;
        running.total += terms.total;
        running.pose += terms.pose;
        running.vertices += terms.vertices;
        running.kl += terms.kl;
        running.scene += terms.scene;
        running_n += 1.0;
        progress.tick(step, &[("loss", terms.total), ("pose", terms.pose), ("verts", terms.vertices)]);
        let last = step >= config.steps;
        if step % options.log_every == 0 || last {
            if step % options.checkpoint_every == 0 || last {
                validation = evaluate(&trainer)?;
            }
            let n = running_n.max(1.0);
            let v = if step % options.checkpoint_every == 0 || last { validation.total } else { f64::NAN };
            log.append(
                step,
                &[running.total / n, running.pose / n, running.vertices / n, running.kl / n, running.scene / n, v],
            )?;
            running = LossTerms::default();
            running_n = 0.0;
        }
        if step % options.checkpoint_every == 0 {
            let meta = CheckpointMeta {
                step,
                config: config_json.clone(),
                extra: serde_json::json!({"validation": validation.total}),
            };
            save_checkpoint(&options.checkpoints, &trainer.varmap, &meta, Some(&optimizer))?;
        }
    }
    progress.finish();
    validation = evaluate(&trainer)?;
    let meta = CheckpointMeta {
        step,
        config: config_json.clone(),
        extra: serde_json::json!({"validation": validation.total}),
    };
    save_checkpoint(&options.checkpoints, &trainer.varmap, &meta, Some(&optimizer))?;
    if log.rows().last().is_none_or(|r| r.0 != step) {
        log.append(step, &[f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN, validation.total])?;
    }
    log.plot_png(&options.checkpoints.join("loss.png"))?;
    let stats_json = serde_json::to_value(&trainer.stats).map_err(|e| GraspError::Invalid(e.to_string()))?;
    save_model_file(&options.out, MODEL_NAME, &trainer.decoder_varmap(), config, Some(&stats_json))?;
    let train_loss = log.rows().iter().rev().find(|r| r.1[0].is_finite()).map_or(f64::NAN, |r| r.1[0]);
    Ok(TrainReport {
        steps: step,
        seconds: started.elapsed().as_secs_f64(),
        train_loss,
        validation_loss: validation.total,
        validation_pose: validation.pose,
        validation_vertices: validation.vertices,
        train_samples: train_rows.len(),
        validation_samples: validation_rows.len(),
        out: options.out.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::features::pose_vector;
    use crate::skeleton::{LEFT_ELBOW, PELVIS, Pose, RIGHT_HAND_FIRST};
    use bevy::math::{Quat, Vec3};

    #[test]
    fn tensor_kinematics_match_the_skeleton() {
        let body = BodyModel::canonical();
        let tensors = BodyTensors::new(body, &Device::Cpu).unwrap();
        let mut pose = Pose::rest(&body.skeleton);
        pose.root_translation = Vec3::new(0.3, 0.8, -0.5);
        pose.local_rotations[PELVIS] = Quat::from_rotation_y(0.9);
        pose.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(-1.1);
        pose.local_rotations[RIGHT_HAND_FIRST + 4] = Quat::from_rotation_z(0.7);
        let relaxed = finger_curl_rotations(&body.skeleton, Hand::Left, RELAXED_CURL);
        for (k, j) in Hand::Left.fingers().enumerate() {
            pose.local_rotations[j] = relaxed[k];
        }
        let v = pose_vector(&pose);
        let input = Tensor::from_vec(v, (1, POSE_DIM), &Device::Cpu).unwrap();
        let (joints, vertices) = tensors.forward(&input).unwrap();
        let joints: Vec<Vec<f32>> = joints.squeeze(0).unwrap().to_vec2().unwrap();
        let world = body.skeleton.forward_kinematics(&pose);
        for (j, p) in joints.iter().enumerate() {
            assert!(Vec3::new(p[0], p[1], p[2]).distance(world.positions[j]) < 1e-4, "joint {j}");
        }
        let vertices: Vec<Vec<f32>> = vertices.squeeze(0).unwrap().to_vec2().unwrap();
        let expected = body.sample_vertices(&pose);
        for (v, e) in vertices.iter().zip(&expected) {
            assert!(Vec3::new(v[0], v[1], v[2]).distance(*e) < 1e-4);
        }
    }

    #[test]
    fn losses_fall_on_a_tiny_batch() {
        let body = BodyModel::canonical();
        let mut records = Vec::new();
        for k in 0..4 {
            let mut pose = Pose::rest(&body.skeleton);
            pose.local_rotations[PELVIS] = Quat::from_rotation_y(k as f32 * 0.5);
            let mut r = pose_vector(&pose);
            for v in body.sample_vertices(&pose) {
                r.extend_from_slice(&v.to_array());
            }
            r.resize(RECORD_LEN, 0.1 * k as f32);
            records.extend(r);
        }
        let rows: Vec<usize> = (0..4).collect();
        let stats = SgapStats::from_records(&records, &rows);
        let config = SgapConfig { hidden: 32, blocks: 1, ..SgapConfig::default() };
        let trainer = SgapTrainer::new(&config, stats, &Device::Cpu).unwrap();
        let mut opt = AdamW::new(&trainer.varmap, AdamWParams { lr: 1e-3, ..Default::default() }).unwrap();
        let batch = trainer.batch(&records, &rows).unwrap();
        let noise = NoiseRng::new(1).normal((4, config.latent), &Device::Cpu).unwrap();
        let (_, first) = trainer.losses(&batch, &noise).unwrap();
        for _ in 0..60 {
            let (loss, _) = trainer.losses(&batch, &noise).unwrap();
            opt.backward_step(&loss).unwrap();
        }
        let (_, last) = trainer.losses(&batch, &noise).unwrap();
        assert!(last.pose < first.pose * 0.8, "{first:?} -> {last:?}");
        assert!(last.vertices < first.vertices, "{first:?} -> {last:?}");
        assert!(last.total.is_finite() && last.kl.is_finite());
        assert!(trainer.decoder_varmap().data().lock().unwrap().keys().all(|k| k.starts_with("dec.")));
    }
}
