//! The model-input layout SCoMoGen was trained with, shared by the sampler (runtime) and the trainer:
//! the control hints' columns and mask bits, their window frame, the hint encoder's input and the
//! per-token labels. Changing anything here changes what the shipped weights mean.
//!
//! Each window frame carries the control hints the control branch learns to follow, in the window's
//! own frame (origin at the pelvis' floor projection in the window's first frame, heading 0 = +Z):
//!
//! | range | what |
//! |---|---|
//! | `CONTROL_PELVIS` 0..3 | pelvis position |
//! | `CONTROL_LEFT_WRIST` 3..6 | left wrist position |
//! | `CONTROL_LEFT_ROT` 6..12 | left wrist rotation, 6D, relative to the window frame |
//! | `CONTROL_RIGHT_WRIST` 12..15 | right wrist position |
//! | `CONTROL_RIGHT_ROT` 15..21 | right wrist rotation, 6D |
//!
//! and a mask per frame with one bit per group ([`MASK_PELVIS`], [`MASK_LEFT`], [`MASK_RIGHT`]).

use bevy::math::{Quat, Vec3};

use crate::diffusion::config::{HINT_GROUPS, HintEntry, ScoMoGenConfig};
use crate::motion::{MotionClip, RootState};
use crate::skeleton::rotation::{heading_of, quat_to_6d};
use crate::skeleton::{Hand, JOINT_COUNT, PELVIS, Skeleton};

/// The model name recorded in the shipped file.
pub const MODEL_NAME: &str = "scomogen";

/// Control values per window frame: pelvis position, then each wrist's position and 6D rotation.
pub const CONTROL_DIM: usize = 21;
/// Control columns of the pelvis position (m, window frame).
pub const CONTROL_PELVIS: std::ops::Range<usize> = 0..3;
/// Control columns of the left wrist position (m, window frame).
pub const CONTROL_LEFT_WRIST: std::ops::Range<usize> = 3..6;
/// Control columns of the left wrist rotation (6D, relative to the window frame).
pub const CONTROL_LEFT_ROT: std::ops::Range<usize> = 6..12;
/// Control columns of the right wrist position (m, window frame).
pub const CONTROL_RIGHT_WRIST: std::ops::Range<usize> = 12..15;
/// Control columns of the right wrist rotation (6D, relative to the window frame).
pub const CONTROL_RIGHT_ROT: std::ops::Range<usize> = 15..21;
/// Mask bit: the frame's pelvis position is a hint.
pub const MASK_PELVIS: u8 = 1;
/// Mask bit: the frame's left wrist position and rotation are a hint.
pub const MASK_LEFT: u8 = 2;
/// Mask bit: the frame's right wrist position and rotation are a hint.
pub const MASK_RIGHT: u8 = 4;

/// The mask bit of a hand.
pub fn hand_mask(hand: Hand) -> u8 {
    match hand {
        Hand::Left => MASK_LEFT,
        Hand::Right => MASK_RIGHT,
    }
}

/// The control columns (wrist position, wrist rotation) of a hand.
pub fn hand_control(hand: Hand) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
    match hand {
        Hand::Left => (CONTROL_LEFT_WRIST, CONTROL_LEFT_ROT),
        Hand::Right => (CONTROL_RIGHT_WRIST, CONTROL_RIGHT_ROT),
    }
}

/// World-frame controls of every frame of a clip (`frames x CONTROL_DIM`).
pub fn clip_controls(clip: &MotionClip, skeleton: &Skeleton) -> Vec<f32> {
    let n = clip.frame_count();
    let mut out = Vec::with_capacity(n * CONTROL_DIM);
    let mut pos = vec![Vec3::ZERO; JOINT_COUNT];
    let mut rot = vec![Quat::IDENTITY; JOINT_COUNT];
    for f in 0..n {
        skeleton.forward_kinematics_into(&clip.pose(f), &mut pos, &mut rot);
        out.extend_from_slice(&pos[PELVIS].to_array());
        for hand in Hand::BOTH {
            out.extend_from_slice(&pos[hand.wrist()].to_array());
            out.extend_from_slice(&quat_to_6d(rot[hand.wrist()]));
        }
    }
    out
}

/// The root state (pelvis floor position and heading) of a clip frame.
pub fn root_state_at(clip: &MotionClip, f: usize) -> RootState {
    let t = clip.root_translations[f];
    RootState { position: [t.x, t.z], heading: heading_of(clip.rotations(f)[PELVIS]) }
}

/// Moves world-frame controls into the frame of `root` (in place, any number of frames).
pub fn controls_to_window_frame(controls: &mut [f32], root: RootState) {
    let inv = Quat::from_rotation_y(-root.heading);
    let origin = Vec3::new(root.position[0], 0.0, root.position[1]);
    for c in controls.chunks_exact_mut(CONTROL_DIM) {
        for range in [CONTROL_PELVIS, CONTROL_LEFT_WRIST, CONTROL_RIGHT_WRIST] {
            let p = inv * (Vec3::from_slice(&c[range.clone()]) - origin);
            c[range].copy_from_slice(&p.to_array());
        }
        for range in [CONTROL_LEFT_ROT, CONTROL_RIGHT_ROT] {
            let q = inv * crate::skeleton::rotation::quat_from_6d(&c[range.clone()]);
            c[range].copy_from_slice(&quat_to_6d(q));
        }
    }
}

/// Moves window-frame positions/rotations back to the world (the inverse of [`controls_to_window_frame`]).
pub fn window_to_world(root: RootState) -> (Quat, Vec3) {
    (Quat::from_rotation_y(root.heading), Vec3::new(root.position[0], 0.0, root.position[1]))
}

/// Values per frame of the dense pelvis path ([`pelvis_path`]): position x, z (scaled), velocity
/// x, z (m/s), and 1 where the path is known.
pub const PELVIS_PATH_DIM: usize = 5;

/// The pelvis path between the hinted pelvis positions, at every frame: the position interpolated
/// linearly, the velocity of the leg it lies on, frames before the first hint on the first leg
/// extended back. Why: a waypoint says where the pelvis is at one frame, and the pace it implies is
/// the difference of two waypoints some 15 frames apart; measured, a denoiser fed sparse waypoints
/// ignored them (scaling them by 0 or 2 moved the predicted end of the pelvis 1-4 cm). Each token here reads
/// its own position and pace. Frames after the last hint, or every frame with fewer than two
/// hints, are unknown (zeros).
pub fn pelvis_path(cfg: &ScoMoGenConfig, controls: &[f32], mask: &[u8]) -> Vec<f32> {
    let mut out = vec![0.0f32; mask.len() * PELVIS_PATH_DIM];
    let hinted: Vec<usize> = (0..mask.len()).filter(|&f| mask[f] & MASK_PELVIS != 0).collect();
    let at = |f: usize| {
        [controls[f * CONTROL_DIM + CONTROL_PELVIS.start], controls[f * CONTROL_DIM + CONTROL_PELVIS.start + 2]]
    };
    for (k, leg) in hinted.windows(2).enumerate() {
        let (fa, fb) = (leg[0], leg[1]);
        let (a, b) = (at(fa), at(fb));
        let span = (fb - fa) as f32;
        let v = [(b[0] - a[0]) / span, (b[1] - a[1]) / span];
        let from = if k == 0 { 0 } else { fa + 1 };
        for f in from..=fb {
            let d = f as f32 - fa as f32;
            let row = &mut out[f * PELVIS_PATH_DIM..(f + 1) * PELVIS_PATH_DIM];
            row[0] = (a[0] + v[0] * d) / cfg.hint_position_scale;
            row[1] = (a[1] + v[1] * d) / cfg.hint_position_scale;
            row[2] = v[0] * crate::motion::FPS;
            row[3] = v[1] * crate::motion::FPS;
            row[4] = 1.0;
        }
    }
    out
}

/// Turns window controls and masks into the hint encoder's input: masked groups only, positions
/// scaled, and with [`HintEntry::Main`] the dense [`pelvis_path`] after them.
pub fn hint_input(cfg: &ScoMoGenConfig, controls: &[f32], mask: &[u8]) -> Vec<f32> {
    let mut out = Vec::with_capacity(mask.len() * cfg.hint_input());
    let path = (cfg.hint_entry == HintEntry::Main).then(|| pelvis_path(cfg, controls, mask));
    for (f, m) in mask.iter().enumerate() {
        let c = &controls[f * CONTROL_DIM..(f + 1) * CONTROL_DIM];
        let mut row = [0.0f32; CONTROL_DIM + HINT_GROUPS];
        let groups = [
            (MASK_PELVIS, CONTROL_PELVIS, None),
            (MASK_LEFT, CONTROL_LEFT_WRIST, Some(CONTROL_LEFT_ROT)),
            (MASK_RIGHT, CONTROL_RIGHT_WRIST, Some(CONTROL_RIGHT_ROT)),
        ];
        for (g, (bit, pos, rot)) in groups.into_iter().enumerate() {
            if m & bit != 0 {
                for i in pos {
                    row[i] = c[i] / cfg.hint_position_scale;
                }
                if let Some(rot) = rot {
                    row[rot.clone()].copy_from_slice(&c[rot]);
                }
                row[CONTROL_DIM + g] = 1.0;
            }
        }
        out.extend_from_slice(&row);
        if let Some(path) = &path {
            out.extend_from_slice(&path[f * PELVIS_PATH_DIM..(f + 1) * PELVIS_PATH_DIM]);
        }
    }
    out
}

/// Per-token labels: the label of each token's middle frame.
pub fn token_labels(cfg: &ScoMoGenConfig, frame_labels: &[u8]) -> Vec<u32> {
    (0..cfg.tokens()).map(|t| frame_labels[t * cfg.frames_per_token + cfg.frames_per_token / 2] as u32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::config::HintEntry;

    #[test]
    fn the_pelvis_path_reads_position_and_pace_at_every_frame_between_hints() {
        let cfg = ScoMoGenConfig { prefix: 5, frames: 15, hint_entry: HintEntry::Main, ..Default::default() };
        let l = cfg.window();
        let mut controls = vec![0.0f32; l * CONTROL_DIM];
        let mut mask = vec![0u8; l];
        // Hints at frames 8 (z = 1) and 18 (z = 2): 0.1 m per frame, 3 m/s.
        for (f, z) in [(8usize, 1.0f32), (18, 2.0)] {
            controls[f * CONTROL_DIM + 2] = z;
            mask[f] = MASK_PELVIS;
        }
        let path = pelvis_path(&cfg, &controls, &mask);
        let row = |f: usize| &path[f * PELVIS_PATH_DIM..(f + 1) * PELVIS_PATH_DIM];
        // Before the first hint the first leg goes on backwards; between hints, interpolated.
        assert!((row(4)[1] * cfg.hint_position_scale - 0.6).abs() < 1e-5);
        assert!((row(13)[1] * cfg.hint_position_scale - 1.5).abs() < 1e-5);
        assert!((row(13)[3] - 3.0).abs() < 1e-4 && row(13)[2].abs() < 1e-6 && row(13)[4] == 1.0);
        // After the last hint, unknown.
        assert_eq!(row(19), &[0.0; PELVIS_PATH_DIM]);
        let input = hint_input(&cfg, &controls, &mask);
        assert_eq!(input.len(), l * cfg.hint_input());
        assert_eq!(&input[13 * cfg.hint_input() + CONTROL_DIM + HINT_GROUPS..][..PELVIS_PATH_DIM], row(13));
        // One hint gives no pace: nothing is known.
        mask[18] = 0;
        assert!(pelvis_path(&cfg, &controls, &mask).iter().all(|v| *v == 0.0));
        // The control-branch layout has no path columns.
        let old = ScoMoGenConfig { hint_entry: HintEntry::ControlBranch, ..cfg };
        assert_eq!(hint_input(&old, &controls, &mask).len(), l * (CONTROL_DIM + HINT_GROUPS));
    }
}
