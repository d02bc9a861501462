//! Motion quality metrics shared by the corpus checks, the model reports and the evaluation.

use bevy::math::Vec3;

use crate::skeleton::{JOINT_COUNT, LEFT_FOOT, RIGHT_FOOT};

/// A foot joint (the ball of the foot) counts as on the ground below this height (m)...
pub const SKATING_HEIGHT: f32 = 0.05;
/// ... and as skating when it moves faster than this horizontally (m/s)...
pub const SKATING_SPEED: f32 = 0.5;
/// ... measured over a window of this many frames (centred), as in GMD and OmniControl.
pub const SKATING_WINDOW: usize = 5;

/// Share of frames in which a grounded foot skates. `positions` is `frames x JOINT_COUNT` world joint
/// positions (frame-major, as from forward kinematics), with the floor at `floor_y`.
pub fn foot_skating_ratio(positions: &[Vec3], fps: f32, floor_y: f32) -> f32 {
    let frames = positions.len() / JOINT_COUNT;
    if frames < SKATING_WINDOW {
        return 0.0;
    }
    let half = SKATING_WINDOW / 2;
    let at = |f: usize, j: usize| positions[f * JOINT_COUNT + j];
    let mut skating = 0usize;
    let mut counted = 0usize;
    for f in half..frames - half {
        counted += 1;
        let dt = (2 * half) as f32 / fps;
        let skates = [LEFT_FOOT, RIGHT_FOOT].iter().any(|&j| {
            let p = at(f, j);
            if p.y - floor_y >= SKATING_HEIGHT {
                return false;
            }
            let d = at(f + half, j) - at(f - half, j);
            (d.x * d.x + d.z * d.z).sqrt() / dt > SKATING_SPEED
        });
        skating += skates as usize;
    }
    skating as f32 / counted.max(1) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{Pose, Skeleton};

    fn positions_of(poses: &[Pose]) -> Vec<Vec3> {
        let sk = Skeleton::canonical();
        poses.iter().flat_map(|p| sk.forward_kinematics(p).positions).collect()
    }

    #[test]
    fn a_sliding_standing_body_skates_and_a_still_one_does_not() {
        let sk = Skeleton::canonical();
        let still: Vec<Pose> = (0..30).map(|_| Pose::rest(&sk)).collect();
        assert_eq!(foot_skating_ratio(&positions_of(&still), 30.0, 0.0), 0.0);
        let sliding: Vec<Pose> = (0..30)
            .map(|f| {
                let mut p = Pose::rest(&sk);
                p.root_translation.x += f as f32 * 0.05; // 1.5 m/s with feet on the floor
                p
            })
            .collect();
        assert!(foot_skating_ratio(&positions_of(&sliding), 30.0, 0.0) > 0.99);
        // Lifted 10 cm, the same slide is a flight, not skating.
        let flying: Vec<Pose> = sliding
            .iter()
            .map(|p| Pose { root_translation: p.root_translation + Vec3::Y * 0.1, ..p.clone() })
            .collect();
        assert_eq!(foot_skating_ratio(&positions_of(&flying), 30.0, 0.0), 0.0);
    }
}
