//! Differentiable feature-to-joint decoding in candle: the same integration as
//! `motion::features::decode_positions` (root heading and displacement summed frame after frame, local
//! joint positions rotated by the heading), written in tensor operations so that the control loss in
//! training and the guidance in sampling can take gradients through it.
//!
//! Everything is in the window frame: frame 0's pelvis floor position is the origin and its heading is 0;
//! frame 0's own velocities are ignored, as in the CPU decoder.

use candle_core::{Result, Tensor};

use bevy::math::Vec3;

use crate::motion::{LOCAL_POS, ROOT_ANG_VEL, ROOT_HEIGHT, ROOT_LIN_VEL, ROT6D, hand_range};
use crate::skeleton::{
    BODY_JOINTS, Hand, LEFT_ANKLE, LEFT_FOOT, LEFT_HIP, LEFT_KNEE, PELVIS, RIGHT_ANKLE, RIGHT_FOOT, RIGHT_HIP,
    RIGHT_KNEE, Skeleton,
};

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

/// The integrated root of a window: per frame the heading's cosine and sine and the pelvis floor
/// position (x, z), each `[batch, frames]`, in the window frame.
struct WindowRoot {
    cos: Tensor,
    sin: Tensor,
    x: Tensor,
    z: Tensor,
}

fn integrate_root(x: &Tensor) -> Result<WindowRoot> {
    let (_, l, _) = x.dims3()?;
    let keep: Vec<f32> = (0..l).map(|f| if f == 0 { 0.0 } else { 1.0 }).collect();
    let keep = Tensor::from_vec(keep, (1, l), x.device())?;
    let heading = column(x, ROOT_ANG_VEL)?.broadcast_mul(&keep)?.cumsum(1)?;
    let (c, s) = (heading.cos()?, heading.sin()?);
    let vx = column(x, ROOT_LIN_VEL.start)?.broadcast_mul(&keep)?;
    let vz = column(x, ROOT_LIN_VEL.start + 1)?.broadcast_mul(&keep)?;
    let [wx, _, wz] = rotate_y(&vx, &vx, &vz, &c, &s)?;
    Ok(WindowRoot { cos: c, sin: s, x: wx.cumsum(1)?, z: wz.cumsum(1)? })
}

/// Heading-frame positions `[batch, frames, joints, 3]` (relative to the pelvis' floor projection)
/// into the window frame, with the root that `x`'s features integrate to.
fn heading_to_window(root: &WindowRoot, local: &Tensor) -> Result<Tensor> {
    let part = |i: usize| local.narrow(3, i, 1)?.squeeze(3);
    let (c3, s3) = (root.cos.unsqueeze(2)?, root.sin.unsqueeze(2)?);
    let [jx, jy, jz] = rotate_y(&part(0)?, &part(1)?, &part(2)?, &c3, &s3)?;
    let jx = jx.broadcast_add(&root.x.unsqueeze(2)?)?;
    let jz = jz.broadcast_add(&root.z.unsqueeze(2)?)?;
    Tensor::stack(&[jx, jy, jz], 3)
}

/// Decodes denormalized features `[batch, frames, FEATURE_DIM]`.
pub fn decode_window(x: &Tensor) -> Result<DecodedWindow> {
    let (b, l, _) = x.dims3()?;
    let root = integrate_root(x)?;
    let (c, s) = (&root.cos, &root.sin);
    let py = column(x, ROOT_HEIGHT)?;

    let n = BODY_JOINTS - 1;
    let local = x.narrow(2, LOCAL_POS.start, n * 3)?.reshape((b, l, n, 3))?;
    let body = heading_to_window(&root, &local)?;
    let pelvis = Tensor::stack(&[root.x.clone(), py, root.z.clone()], 2)?.unsqueeze(2)?;
    let joints = Tensor::cat(&[pelvis, body], 2)?;

    let mut wrists = Vec::with_capacity(2);
    for hand in Hand::BOTH {
        let start = hand_range(hand).start;
        let mut cols = Vec::with_capacity(6);
        for k in 0..2 {
            let v = |i: usize| column(x, start + 3 * k + i);
            cols.extend(rotate_y(&v(0)?, &v(1)?, &v(2)?, c, s)?);
        }
        wrists.push(Tensor::stack(&cols, 2)?);
    }
    Ok(DecodedWindow { joints, wrist_rotations: Tensor::stack(&wrists, 2)? })
}

/// The leg joints [`leg_positions`] returns, in its order: hips, knees, ankles, balls of the feet.
pub const LEG_JOINTS: [usize; 8] =
    [LEFT_HIP, RIGHT_HIP, LEFT_KNEE, RIGHT_KNEE, LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT];

/// A 6D rotation (`[.., 6]`, the matrix' first two columns) as its three orthonormal columns
/// (Gram-Schmidt, as `skeleton::rotation::matrix_from_6d`), each `[.., 3]`.
fn columns_from_6d(v: &Tensor) -> Result<[Tensor; 3]> {
    let last = v.rank() - 1;
    let normalize = |a: &Tensor| -> Result<Tensor> {
        let n = (a.sqr()?.sum_keepdim(last)? + 1e-8)?.sqrt()?;
        a.broadcast_div(&n)
    };
    let x = normalize(&v.narrow(last, 0, 3)?)?;
    let b = v.narrow(last, 3, 3)?;
    let y = normalize(&(&b - x.broadcast_mul(&(&x * &b)?.sum_keepdim(last)?)?)?)?;
    let c = |t: &Tensor, i: usize| t.narrow(last, i, 1);
    let z = Tensor::cat(
        &[
            ((c(&x, 1)? * c(&y, 2)?)? - (c(&x, 2)? * c(&y, 1)?)?)?,
            ((c(&x, 2)? * c(&y, 0)?)? - (c(&x, 0)? * c(&y, 2)?)?)?,
            ((c(&x, 0)? * c(&y, 1)?)? - (c(&x, 1)? * c(&y, 0)?)?)?,
        ],
        last,
    )?;
    Ok([x, y, z])
}

/// `R v` for a rotation given by its columns and a constant vector.
fn rotate_const(r: &[Tensor; 3], v: Vec3) -> Result<Tensor> {
    ((&r[0] * v.x as f64)? + (&r[1] * v.y as f64)?)? + (&r[2] * v.z as f64)?
}

/// The product `A B` of two rotations given by their columns.
fn compose(a: &[Tensor; 3], b: &[Tensor; 3]) -> Result<[Tensor; 3]> {
    let apply = |v: &Tensor| -> Result<Tensor> {
        let c = |i: usize| v.narrow(v.rank() - 1, i, 1);
        (a[0].broadcast_mul(&c(0)?)? + a[1].broadcast_mul(&c(1)?)?)? + a[2].broadcast_mul(&c(2)?)?
    };
    Ok([apply(&b[0])?, apply(&b[1])?, apply(&b[2])?])
}

/// Forward kinematics of the legs from the rotation block of denormalized features
/// `[batch, frames, FEATURE_DIM]`: the [`LEG_JOINTS`] as `[batch, frames, 8, 3]`, in each frame's
/// heading frame relative to the pelvis' floor projection (the frame of the `LOCAL_POS` block), and
/// in the window frame. Why: a character plays the rotations, not the position block, so a loss on
/// the feet must reach the rotations through the skeleton.
pub fn leg_positions(x: &Tensor, skeleton: &Skeleton) -> Result<(Tensor, Tensor)> {
    let rot = |j: usize| columns_from_6d(&x.narrow(2, ROT6D.start + 6 * j, 6)?);
    let height = x.narrow(2, ROOT_HEIGHT, 1)?;
    let zeros = height.zeros_like()?;
    let pelvis_pos = Tensor::cat(&[&zeros, &height, &zeros], 2)?;
    let pelvis_rot = rot(PELVIS)?;
    let mut by_joint: Vec<(usize, Tensor)> = Vec::with_capacity(8);
    for (hip, knee, ankle, foot) in
        [(LEFT_HIP, LEFT_KNEE, LEFT_ANKLE, LEFT_FOOT), (RIGHT_HIP, RIGHT_KNEE, RIGHT_ANKLE, RIGHT_FOOT)]
    {
        let mut world = pelvis_rot.clone();
        let mut pos = pelvis_pos.clone();
        for j in [hip, knee, ankle, foot] {
            pos = (pos + rotate_const(&world, skeleton.offsets[j])?)?;
            by_joint.push((j, pos.clone()));
            if j != foot {
                world = compose(&world, &rot(j)?)?;
            }
        }
    }
    let ordered: Vec<Tensor> = LEG_JOINTS
        .iter()
        .map(|j| by_joint.iter().find(|(k, _)| k == j).map(|(_, p)| p.clone()).expect("every leg joint"))
        .collect();
    let local = Tensor::stack(&ordered, 2)?;
    let window = heading_to_window(&integrate_root(x)?, &local)?;
    Ok((local, window))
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
    fn leg_kinematics_from_rotations_match_the_position_block_and_the_window_decoding() {
        let sk = Skeleton::canonical();
        let curve = curving_clip();
        let poses: Vec<Pose> = (0..curve.frame_count())
            .map(|f| {
                let t = f as f32 / 30.0;
                let mut pose = curve.pose(f);
                pose.local_rotations[LEFT_HIP] = Quat::from_rotation_x(-0.6 * t) * Quat::from_rotation_z(0.2);
                pose.local_rotations[RIGHT_KNEE] = Quat::from_rotation_x(0.9 * t);
                pose.local_rotations[LEFT_ANKLE] = Quat::from_rotation_y(0.3) * Quat::from_rotation_x(0.4 * t);
                pose
            })
            .collect();
        let clip = MotionClip::from_poses("legs", &poses, ActionLabel::Walk);
        let features = encode_clip(&clip, &sk);
        let l = clip.frame_count();
        let x = Tensor::from_vec(features.data.clone(), (1, l, FEATURE_DIM), &Device::Cpu).unwrap();
        let (local, window) = leg_positions(&x, &sk).unwrap();
        let local = local.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let window = window.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let joints = decode_window(&x).unwrap().joints.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for f in 0..l {
            for (k, &j) in LEG_JOINTS.iter().enumerate() {
                let fk = Vec3::from_slice(&local[(f * 8 + k) * 3..]);
                let block = Vec3::from_slice(&features.frame(f)[LOCAL_POS.start + (j - 1) * 3..]);
                assert!(fk.distance(block) < 1e-4, "frame {f} joint {j}: {fk} vs {block}");
                let w = Vec3::from_slice(&window[(f * 8 + k) * 3..]);
                let d = Vec3::from_slice(&joints[(f * 22 + j) * 3..]);
                assert!(w.distance(d) < 1e-4, "frame {f} joint {j}: {w} vs {d}");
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
