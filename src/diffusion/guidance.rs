//! Guidance on the CPU: the window decoding of [`super::decode`] and its exact gradient, written out
//! by hand. The candle graph of the same decoding costs about 12 ms per backward pass here (dozens of
//! narrow/stack nodes, each back-propagating a full window); this costs a few microseconds per
//! frame, so guidance can iterate inside the per-segment budget. A test checks it against candle's
//! autograd.

use bevy::math::Vec3;

use crate::diffusion::layout::{
    CONTROL_DIM, CONTROL_LEFT_ROT, CONTROL_LEFT_WRIST, CONTROL_PELVIS, CONTROL_RIGHT_ROT, CONTROL_RIGHT_WRIST,
    MASK_LEFT, MASK_PELVIS, MASK_RIGHT,
};
use crate::motion::{FEATURE_DIM, LOCAL_POS, ROOT_ANG_VEL, ROOT_HEIGHT, ROOT_LIN_VEL, hand_range};
use crate::skeleton::{BODY_JOINTS, Hand, LEFT_WRIST, RIGHT_WRIST};

/// Weight of a 6D rotation error relative to a position error (a 6D error of 0.1 is about 6 degrees,
/// a position error of 0.1 is 10 cm); the same as the training control loss.
pub const ROTATION_WEIGHT: f32 = 0.1;

/// Weight of the pelvis anchors' height error relative to their horizontal error.
pub const PELVIS_HEIGHT_WEIGHT: f32 = 0.05;

/// A decoded window: what the gradient pass needs from the forward pass.
pub struct WindowDecode {
    frames: usize,
    cos: Vec<f32>,
    sin: Vec<f32>,
    /// Per-frame root displacement rotated into the window frame.
    world_vel: Vec<[f32; 2]>,
    /// Per-frame heading (rad, window frame, unwrapped: the running sum of the heading rates).
    pub headings: Vec<f32>,
    /// `frames x 22` joint positions (pelvis first), window frame.
    pub joints: Vec<Vec3>,
    /// `frames x 2 hands x 2 columns` wrist rotation columns, window frame.
    pub wrist_columns: Vec<Vec3>,
}

fn rot(c: f32, s: f32, v: Vec3) -> Vec3 {
    Vec3::new(v.x * c + v.z * s, v.y, v.z * c - v.x * s)
}

fn rot_t(c: f32, s: f32, g: Vec3) -> Vec3 {
    Vec3::new(g.x * c - g.z * s, g.y, g.x * s + g.z * c)
}

/// Decodes denormalized window features (`frames x FEATURE_DIM`).
pub fn decode(x: &[f32]) -> WindowDecode {
    let frames = x.len() / FEATURE_DIM;
    let mut cos = Vec::with_capacity(frames);
    let mut sin = Vec::with_capacity(frames);
    let mut world_vel = Vec::with_capacity(frames);
    let mut headings = Vec::with_capacity(frames);
    let mut joints = Vec::with_capacity(frames * BODY_JOINTS);
    let mut wrist_columns = Vec::with_capacity(frames * 4);
    let (mut h, mut px, mut pz) = (0.0f32, 0.0f32, 0.0f32);
    for f in 0..frames {
        let row = &x[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
        if f > 0 {
            h += row[ROOT_ANG_VEL];
        }
        let (c, s) = (h.cos(), h.sin());
        let w = if f > 0 {
            let (vx, vz) = (row[ROOT_LIN_VEL.start], row[ROOT_LIN_VEL.start + 1]);
            [vx * c + vz * s, vz * c - vx * s]
        } else {
            [0.0, 0.0]
        };
        px += w[0];
        pz += w[1];
        joints.push(Vec3::new(px, row[ROOT_HEIGHT], pz));
        for j in 1..BODY_JOINTS {
            let l = Vec3::from_slice(&row[LOCAL_POS.start + (j - 1) * 3..]);
            joints.push(rot(c, s, l) + Vec3::new(px, 0.0, pz));
        }
        for hand in Hand::BOTH {
            let r = hand_range(hand).start;
            for k in 0..2 {
                wrist_columns.push(rot(c, s, Vec3::from_slice(&row[r + 3 * k..])));
            }
        }
        cos.push(c);
        sin.push(s);
        world_vel.push(w);
        headings.push(h);
    }
    WindowDecode { frames, cos, sin, world_vel, headings, joints, wrist_columns }
}

/// A Gauss-Newton step for the root's horizontal velocities towards the pelvis anchors: changes to
/// the root velocity features (`frames x 2`, each frame's heading frame) that move every pelvis
/// anchor at or after frame `first` by `fraction` of its horizontal error, spread evenly over the
/// frames since the anchor before it (the headings held). Why: the root position is a running sum
/// of velocities, so plain gradient steps on them must be tiny to stay stable with many waypoints
/// and then barely move; this step is exact for that running sum.
pub fn pelvis_velocity_step(
    d: &WindowDecode,
    controls: &[f32],
    mask: &[u8],
    first: usize,
    fraction: f32,
) -> Vec<[f32; 2]> {
    let n = d.frames;
    let mut out = vec![[0.0f32; 2]; n];
    let first = first.max(1);
    let (mut last_frame, mut last_shift) = (first - 1, [0.0f32; 2]);
    for f in first..n.min(mask.len()) {
        if mask[f] & MASK_PELVIS == 0 {
            continue;
        }
        let c = &controls[f * CONTROL_DIM + CONTROL_PELVIS.start..][..3];
        let p = d.joints[f * BODY_JOINTS];
        let shift = [fraction * (c[0] - p.x), fraction * (c[2] - p.z)];
        let len = (f - last_frame) as f32;
        let dw = [(shift[0] - last_shift[0]) / len, (shift[1] - last_shift[1]) / len];
        for (k, o) in out.iter_mut().enumerate().take(f + 1).skip(last_frame + 1) {
            // World displacement back into the frame's heading frame (the inverse of `decode`).
            let (cs, sn) = (d.cos[k], d.sin[k]);
            *o = [dw[0] * cs - dw[1] * sn, dw[0] * sn + dw[1] * cs];
        }
        (last_frame, last_shift) = (f, shift);
    }
    out
}

/// A Gauss-Newton step for the heading rates towards the heading anchors (`(frame, heading)`, window
/// frame, frame order): changes to the per-frame heading rate that turn the body at every anchor at or
/// after frame `first` by `fraction` of its error (wrapped, so it turns the short way), spread evenly
/// over the frames since the anchor before it. The heading is a running sum of the rates, so this is
/// exact, and frames after the last anchor keep its heading.
pub fn heading_step(d: &WindowDecode, anchors: &[(usize, f32)], first: usize, fraction: f32) -> Vec<f32> {
    let n = d.frames;
    let mut out = vec![0.0f32; n];
    let first = first.max(1);
    let (mut last_frame, mut last_shift) = (first - 1, 0.0f32);
    for &(f, target) in anchors.iter().filter(|(f, _)| *f >= first && *f < n) {
        let shift = fraction * crate::skeleton::rotation::wrap_angle(target - d.headings[f]);
        let rate = (shift - last_shift) / (f - last_frame) as f32;
        out[last_frame + 1..=f].iter_mut().for_each(|o| *o = rate);
        (last_frame, last_shift) = (f, shift);
    }
    out
}

/// Width (frames, one standard deviation) of the temporal kernel that spreads a per-frame guidance
/// correction over its neighbours ([`spread_over_time`]); 0.2 s.
pub const SPREAD_SIGMA: f32 = 6.0;
/// Frames after the prefix over which corrections fade in, so the first generated frames continue
/// the prefix.
pub const SPREAD_RAMP: usize = 10;

/// Spreads the gradient of the per-frame feature columns `columns` over time: each frame's value
/// becomes a Gaussian-weighted sum of the values of frames near it, divided by the summed weight of
/// the frames that had a value (at least 1), so an isolated anchor frame keeps its own step and its
/// neighbours take a share that falls off over [`SPREAD_SIGMA`] frames. Frames before `first` get
/// nothing, and the first [`SPREAD_RAMP`] after it fade in. Why: a hinted frame's local positions,
/// pelvis height and hand rotation enter only that frame's terms, so unspread guidance moves that
/// one frame alone, and the motion pops (an 11 cm pelvis jump at each waypoint, before this).
pub fn spread_over_time(grad: &mut [f32], frames: usize, first: usize, columns: &[std::ops::Range<usize>]) {
    let radius = (3.0 * SPREAD_SIGMA).ceil() as usize;
    let kernel: Vec<f32> = (0..=radius).map(|d| (-0.5 * (d as f32 / SPREAD_SIGMA).powi(2)).exp()).collect();
    let mut num = vec![0.0f32; frames];
    let mut den = vec![0.0f32; frames];
    for range in columns {
        for c in range.clone() {
            num.iter_mut().for_each(|v| *v = 0.0);
            den.iter_mut().for_each(|v| *v = 0.0);
            let mut any = false;
            for a in 0..frames {
                let g = grad[a * FEATURE_DIM + c];
                if g == 0.0 {
                    continue;
                }
                any = true;
                for f in a.saturating_sub(radius)..(a + radius + 1).min(frames) {
                    let k = kernel[f.abs_diff(a)];
                    num[f] += k * g;
                    den[f] += k;
                }
            }
            if !any {
                continue;
            }
            for f in 0..frames {
                let ramp = if f < first {
                    0.0
                } else if f < first + SPREAD_RAMP {
                    let t = (f + 1 - first) as f32 / (SPREAD_RAMP + 1) as f32;
                    t * t * (3.0 - 2.0 * t)
                } else {
                    1.0
                };
                grad[f * FEATURE_DIM + c] = ramp * num[f] / den[f].max(1.0);
            }
        }
    }
}

/// Gradient with respect to the features `x`, given gradients on the decoded joints and wrist
/// columns (same layouts as [`WindowDecode`]).
pub fn backward(x: &[f32], d: &WindowDecode, g_joints: &[Vec3], g_columns: &[Vec3]) -> Vec<f32> {
    let n = d.frames;
    let mut grad = vec![0.0f32; x.len()];
    // Direct terms, and per frame the total pull on the root position and on the heading.
    let mut g_root = vec![[0.0f32; 2]; n];
    let mut g_heading = vec![0.0f32; n];
    for f in 0..n {
        let row = &x[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
        let out = &mut grad[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
        let (c, s) = (d.cos[f], d.sin[f]);
        let root = d.joints[f * BODY_JOINTS];
        for j in 0..BODY_JOINTS {
            let g = g_joints[f * BODY_JOINTS + j];
            g_root[f][0] += g.x;
            g_root[f][1] += g.z;
            if j == 0 {
                out[ROOT_HEIGHT] += g.y;
            } else {
                let l = rot_t(c, s, g);
                out[LOCAL_POS.start + (j - 1) * 3..][..3].iter_mut().zip(l.to_array()).for_each(|(o, v)| *o += v);
                // d(rotated local)/dh = (r.z, 0, -r.x).
                let r = d.joints[f * BODY_JOINTS + j] - Vec3::new(root.x, 0.0, root.z);
                g_heading[f] += g.x * r.z - g.z * r.x;
            }
        }
        for (hi, hand) in Hand::BOTH.into_iter().enumerate() {
            let r0 = hand_range(hand).start;
            for k in 0..2 {
                let g = g_columns[(f * 2 + hi) * 2 + k];
                let col = d.wrist_columns[(f * 2 + hi) * 2 + k];
                let l = rot_t(c, s, g);
                out[r0 + 3 * k..][..3].iter_mut().zip(l.to_array()).for_each(|(o, v)| *o += v);
                g_heading[f] += g.x * col.z - g.z * col.x;
            }
        }
        let _ = row;
    }
    // Positions are prefix sums of the rotated displacements: suffix sums carry the pulls back.
    let (mut sx, mut sz) = (0.0f32, 0.0f32);
    let mut suffix_heading = 0.0f32;
    for f in (1..n).rev() {
        sx += g_root[f][0];
        sz += g_root[f][1];
        let (c, s) = (d.cos[f], d.sin[f]);
        let out = &mut grad[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
        out[ROOT_LIN_VEL.start] += sx * c - sz * s;
        out[ROOT_LIN_VEL.start + 1] += sx * s + sz * c;
        let w = d.world_vel[f];
        // d(wx)/dh = wz, d(wz)/dh = -wx.
        suffix_heading += g_heading[f] + sx * w[1] - sz * w[0];
        out[ROOT_ANG_VEL] += suffix_heading;
    }
    grad
}

/// The guidance energy of hints (pelvis, wrists, wrist rotations at masked frames, `weights` per
/// group) on a decoded window, and its gradients on joints and wrist columns.
pub fn hint_energy(
    d: &WindowDecode,
    controls: &[f32],
    mask: &[u8],
    weights: [f32; 3],
    g_joints: &mut [Vec3],
    g_columns: &mut [Vec3],
) -> f32 {
    let mut e = 0.0;
    for (f, m) in mask.iter().enumerate().take(d.frames) {
        let c = &controls[f * CONTROL_DIM..(f + 1) * CONTROL_DIM];
        let groups = [
            (MASK_PELVIS, 0usize, CONTROL_PELVIS, None, weights[0]),
            (MASK_LEFT, LEFT_WRIST, CONTROL_LEFT_WRIST, Some((0usize, CONTROL_LEFT_ROT)), weights[1]),
            (MASK_RIGHT, RIGHT_WRIST, CONTROL_RIGHT_WRIST, Some((1usize, CONTROL_RIGHT_ROT)), weights[2]),
        ];
        for (bit, joint, pos, rot, w) in groups {
            if m & bit == 0 || w == 0.0 {
                continue;
            }
            let mut diff = d.joints[f * BODY_JOINTS + joint] - Vec3::from_slice(&c[pos]);
            if bit == MASK_PELVIS {
                // The height of a waypoint is a planner's guess: pulled hard, it lifts the pelvis
                // (and with it the whole body, feet included) off the network's own gait.
                diff.y *= PELVIS_HEIGHT_WEIGHT.sqrt();
            }
            e += w * diff.length_squared();
            g_joints[f * BODY_JOINTS + joint] += 2.0 * w * diff;
            if let Some((hand, range)) = rot {
                for k in 0..2 {
                    let i = (f * 2 + hand) * 2 + k;
                    let diff = d.wrist_columns[i] - Vec3::from_slice(&c[range.start + 3 * k..]);
                    e += w * ROTATION_WEIGHT * diff.length_squared();
                    g_columns[i] += 2.0 * w * ROTATION_WEIGHT * diff;
                }
            }
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::decode::decode_window;
    use candle_core::{Device, Tensor, Var};

    #[test]
    fn one_full_root_step_puts_the_pelvis_on_every_anchor() {
        // A turning window (random features), three pelvis anchors after a 5-frame prefix.
        let frames = 40;
        let mut x = random_window(frames);
        let mut controls = vec![0.0f32; frames * CONTROL_DIM];
        let mut mask = vec![0u8; frames];
        let anchors = [(12usize, [0.5f32, 0.9, 0.2]), (25, [1.0, 0.9, -0.3]), (39, [1.2, 0.9, 0.8])];
        for (f, a) in anchors {
            mask[f] = MASK_PELVIS;
            controls[f * CONTROL_DIM..][..3].copy_from_slice(&a);
        }
        let before = decode(&x);
        let step = pelvis_velocity_step(&before, &controls, &mask, 5, 1.0);
        assert!(step[..5].iter().all(|v| *v == [0.0, 0.0]), "the prefix (frames 0-4) keeps its velocities");
        for (f, v) in step.iter().enumerate() {
            x[f * FEATURE_DIM + ROOT_LIN_VEL.start] += v[0];
            x[f * FEATURE_DIM + ROOT_LIN_VEL.start + 1] += v[1];
        }
        let after = decode(&x);
        for (f, a) in anchors {
            let p = after.joints[f * BODY_JOINTS];
            assert!(Vec3::new(p.x - a[0], 0.0, p.z - a[2]).length() < 1e-4, "frame {f}: {p}");
        }
        // Frames of the prefix stay where they were.
        assert!(after.joints[4 * BODY_JOINTS].distance(before.joints[4 * BODY_JOINTS]) < 1e-6);
    }

    #[test]
    fn one_full_heading_step_faces_every_heading_anchor_the_short_way() {
        let frames = 40;
        let mut x = random_window(frames);
        let before = decode(&x);
        // From the window's own headings: a quarter turn left by frame 15, then three quarters right
        // of the start by frame 35 (wrapped: the short way, a quarter turn further on).
        let anchors = [(15usize, before.headings[15] + 1.5), (35, before.headings[35] + 4.0)];
        let step = heading_step(&before, &anchors, 5, 1.0);
        assert!(step[..5].iter().all(|v| *v == 0.0), "the prefix keeps its rates");
        // Spread evenly between anchors: one rate per stretch.
        assert!(step[5..=15].windows(2).all(|w| (w[0] - w[1]).abs() < 1e-6));
        assert!(step[16..=35].windows(2).all(|w| (w[0] - w[1]).abs() < 1e-6));
        assert!(step[36..].iter().all(|v| *v == 0.0), "after the last anchor the heading is kept");
        for (f, v) in step.iter().enumerate() {
            x[f * FEATURE_DIM + ROOT_ANG_VEL] += v;
        }
        let after = decode(&x);
        let wrapped = |a: f32| crate::skeleton::rotation::wrap_angle(a);
        assert!(wrapped(after.headings[15] - anchors[0].1).abs() < 1e-4);
        assert!(wrapped(after.headings[35] - anchors[1].1).abs() < 1e-4);
        let turned = after.headings[35] - before.headings[35];
        assert!((turned - (4.0 - std::f32::consts::TAU)).abs() < 1e-4, "the short way: {turned}");
    }

    #[test]
    fn spread_keeps_an_isolated_step_and_shares_it_smoothly_with_neighbours() {
        let frames = 60;
        let mut grad = vec![0.0f32; frames * FEATURE_DIM];
        grad[30 * FEATURE_DIM + ROOT_HEIGHT] = 1.0;
        grad[2 * FEATURE_DIM + ROOT_HEIGHT] = 1.0;
        spread_over_time(&mut grad, frames, 5, std::slice::from_ref(&(ROOT_HEIGHT..ROOT_HEIGHT + 1)));
        let g = |f: usize| grad[f * FEATURE_DIM + ROOT_HEIGHT];
        assert!((g(30) - 1.0).abs() < 1e-6, "the anchor frame keeps its step");
        assert!(g(24) > 0.5 && g(24) < 0.7, "one sigma away: exp(-1/2) = {}", g(24));
        // Neighbouring frames differ by little: no frame moves alone.
        assert!((29..=31).all(|f| (g(f) - g(f - 1)).abs() < 0.05));
        assert!((0..5).all(|f| g(f) == 0.0), "the prefix never moves");
        assert!(g(5) < 0.1, "corrections fade in after the prefix");
        assert!(grad.iter().enumerate().all(|(i, v)| i % FEATURE_DIM == ROOT_HEIGHT || *v == 0.0));
    }

    fn random_window(frames: usize) -> Vec<f32> {
        (0..frames * FEATURE_DIM)
            .map(|i| {
                let t = i as f32;
                let v = (t * 12.9898).sin() * 43758.547;
                (v - v.floor() - 0.5) * 0.2
            })
            .collect()
    }

    #[test]
    fn cpu_decoding_and_gradient_match_candle_autograd() {
        let frames = 12;
        let x = random_window(frames);
        let d = decode(&x);
        let var = Var::from_vec(x.clone(), (1, frames, FEATURE_DIM), &Device::Cpu).unwrap();
        let t = decode_window(var.as_tensor()).unwrap();
        let joints = t.joints.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for (a, b) in d.joints.iter().zip(joints.chunks(3)) {
            assert!(a.distance(Vec3::from_slice(b)) < 1e-4);
        }
        // An arbitrary linear energy on joints and columns: compare gradients.
        let gj: Vec<Vec3> =
            (0..frames * BODY_JOINTS).map(|i| Vec3::new((i % 7) as f32, (i % 3) as f32, -((i % 5) as f32))).collect();
        let gc: Vec<Vec3> = (0..frames * 4).map(|i| Vec3::new(-((i % 4) as f32), 1.0, (i % 2) as f32)).collect();
        let ours = backward(&x, &d, &gj, &gc);
        let flat = |v: &[Vec3]| v.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>();
        let gjt = Tensor::from_vec(flat(&gj), t.joints.shape(), &Device::Cpu).unwrap();
        let gct = Tensor::from_vec(flat(&gc), t.wrist_rotations.shape(), &Device::Cpu).unwrap();
        let loss = ((&t.joints * gjt).unwrap().sum_all().unwrap()
            + (&t.wrist_rotations * gct).unwrap().sum_all().unwrap())
        .unwrap();
        let theirs =
            loss.backward().unwrap().get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            assert!(
                (a - b).abs() < 1e-3 * (1.0 + b.abs()),
                "feature {} of frame {}: {a} vs {b}",
                i % FEATURE_DIM,
                i / FEATURE_DIM
            );
        }
    }
}
