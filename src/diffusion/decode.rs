//! Differentiable feature-to-joint decoding in candle: the same integration as
//! `motion::features::decode_positions` (root heading and displacement summed frame after frame, local
//! joint positions rotated by the heading), written in tensor operations so that the control loss in
//! training and the guidance in sampling can take gradients through it.
//!
//! Everything is in the window frame: frame 0's pelvis floor position is the origin and its heading is 0;
//! frame 0's own velocities are ignored, as in the CPU decoder.

use candle_core::{Result, Tensor};

use crate::motion::{LOCAL_POS, ROOT_ANG_VEL, ROOT_HEIGHT, ROOT_LIN_VEL, hand_range};
use crate::skeleton::{BODY_JOINTS, Hand};

/// Decoded tensors of a batch of windows.
pub struct DecodedWindow {
    /// `[batch, frames, 22, 3]`: pelvis then body joints 1..21, window frame.
    pub joints: Tensor,
    /// `[batch, frames, 2, 6]`: left and right wrist rotation (6D), window frame.
    pub wrist_rotations: Tensor,
}

/// Rotates `[.., 3]`-split components (x, y, z) about +Y by the per-frame heading (cos, sin).
fn rotate_y(x: &Tensor, y: &Tensor, z: &Tensor, c: &Tensor, s: &Tensor) -> Result<[Tensor; 3]> {
    let rx = (x.broadcast_mul(c)? + z.broadcast_mul(s)?)?;
    let rz = (z.broadcast_mul(c)? - x.broadcast_mul(s)?)?;
    Ok([rx, y.clone(), rz])
}

fn column(x: &Tensor, i: usize) -> Result<Tensor> {
    x.narrow(2, i, 1)?.squeeze(2)
}

/// Decodes denormalized features `[batch, frames, FEATURE_DIM]`.
pub fn decode_window(x: &Tensor) -> Result<DecodedWindow> {
    let (b, l, _) = x.dims3()?;
    let keep: Vec<f32> = (0..l).map(|f| if f == 0 { 0.0 } else { 1.0 }).collect();
    let keep = Tensor::from_vec(keep, (1, l), x.device())?;
    let heading = column(x, ROOT_ANG_VEL)?.broadcast_mul(&keep)?.cumsum(1)?;
    let (c, s) = (heading.cos()?, heading.sin()?);
    let vx = column(x, ROOT_LIN_VEL.start)?.broadcast_mul(&keep)?;
    let vz = column(x, ROOT_LIN_VEL.start + 1)?.broadcast_mul(&keep)?;
    let [wx, _, wz] = rotate_y(&vx, &vx, &vz, &c, &s)?;
    let (px, pz) = (wx.cumsum(1)?, wz.cumsum(1)?);
    let py = column(x, ROOT_HEIGHT)?;

    let n = BODY_JOINTS - 1;
    let local = x.narrow(2, LOCAL_POS.start, n * 3)?.reshape((b, l, n, 3))?;
    let part = |i: usize| local.narrow(3, i, 1)?.squeeze(3);
    let (c3, s3) = (c.unsqueeze(2)?, s.unsqueeze(2)?);
    let [jx, jy, jz] = rotate_y(&part(0)?, &part(1)?, &part(2)?, &c3, &s3)?;
    let jx = jx.broadcast_add(&px.unsqueeze(2)?)?;
    let jz = jz.broadcast_add(&pz.unsqueeze(2)?)?;
    let body = Tensor::stack(&[jx, jy, jz], 3)?;
    let pelvis = Tensor::stack(&[px, py, pz], 2)?.unsqueeze(2)?;
    let joints = Tensor::cat(&[pelvis, body], 2)?;

    let mut wrists = Vec::with_capacity(2);
    for hand in Hand::BOTH {
        let start = hand_range(hand).start;
        let mut cols = Vec::with_capacity(6);
        for k in 0..2 {
            let v = |i: usize| column(x, start + 3 * k + i);
            cols.extend(rotate_y(&v(0)?, &v(1)?, &v(2)?, &c, &s)?);
        }
        wrists.push(Tensor::stack(&cols, 2)?);
    }
    Ok(DecodedWindow { joints, wrist_rotations: Tensor::stack(&wrists, 2)? })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::layout::{CONTROL_DIM, clip_controls, controls_to_window_frame, root_state_at};
    use crate::motion::{ActionLabel, FEATURE_DIM, MotionClip, encode_clip};
    use crate::skeleton::{PELVIS, Pose, Skeleton};
    use bevy::math::{Quat, Vec3};
    use candle_core::Device;

    /// A curving walk with the arms moving, so headings, displacements and wrists all vary.
    fn curving_clip() -> MotionClip {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..40)
            .map(|f| {
                let t = f as f32 / 30.0;
                let mut p = Pose::rest(&sk);
                let heading = 0.4 + 0.8 * t;
                p.local_rotations[PELVIS] = Quat::from_rotation_y(heading) * Quat::from_rotation_x(0.1 * t);
                p.root_translation = Vec3::new(2.0 + t.sin(), 0.9 + 0.02 * t, -1.0 + 1.2 * t);
                p.local_rotations[crate::skeleton::LEFT_SHOULDER] = Quat::from_rotation_z(-1.0 + t);
                p.local_rotations[crate::skeleton::RIGHT_ELBOW] = Quat::from_rotation_y(0.5 * t);
                p
            })
            .collect();
        MotionClip::from_poses("curve", &poses, ActionLabel::Walk)
    }

    #[test]
    fn tensor_decoding_matches_the_window_frame_controls() {
        let sk = Skeleton::canonical();
        let clip = curving_clip().slice(5..40);
        let features = encode_clip(&clip, &sk);
        let x = Tensor::from_vec(features.data.clone(), (1, clip.frame_count(), FEATURE_DIM), &Device::Cpu).unwrap();
        let d = decode_window(&x).unwrap();
        let joints = d.joints.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let wrists = d.wrist_rotations.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let mut controls = clip_controls(&clip, &sk);
        controls_to_window_frame(&mut controls, root_state_at(&clip, 0));
        for f in 0..clip.frame_count() {
            let c = &controls[f * CONTROL_DIM..];
            let pelvis = Vec3::from_slice(&joints[f * 66..]);
            assert!(pelvis.distance(Vec3::from_slice(&c[0..3])) < 1e-3, "frame {f}: {pelvis}");
            let left_wrist = Vec3::from_slice(&joints[f * 66 + crate::skeleton::LEFT_WRIST * 3..]);
            assert!(left_wrist.distance(Vec3::from_slice(&c[3..6])) < 1e-3, "frame {f}: {left_wrist}");
            for k in 0..6 {
                assert!((wrists[f * 12 + 6 + k] - c[15 + k]).abs() < 1e-3, "right wrist rotation, frame {f}");
            }
        }
    }

    #[test]
    fn gradients_reach_the_velocities_of_earlier_frames() {
        let sk = Skeleton::canonical();
        let features = encode_clip(&curving_clip(), &sk);
        let var = candle_core::Var::from_vec(features.data, (1, 40, FEATURE_DIM), &Device::Cpu).unwrap();
        let d = decode_window(var.as_tensor()).unwrap();
        // Pull the last pelvis position: every earlier frame's displacement must feel it.
        let loss = d.joints.narrow(1, 39, 1).unwrap().narrow(2, 0, 1).unwrap().sum_all().unwrap();
        let g = loss.backward().unwrap().get(var.as_tensor()).unwrap().squeeze(0).unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(g[0][ROOT_LIN_VEL.start], 0.0, "frame 0's velocity is not integrated");
        assert!(g[10][ROOT_LIN_VEL.start].abs() + g[10][ROOT_LIN_VEL.start + 1].abs() > 0.5);
        assert!(g[10][ROOT_ANG_VEL].abs() > 1e-3, "headings steer later displacements");
    }
}
