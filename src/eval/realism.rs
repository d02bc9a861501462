//! The realism distance: a Fréchet distance between the distribution of generated frames and that of
//! real motion capture, in one fixed feature space (defined here, documented in docs/MODELS.md).
//!
//! **Feature space** (70 numbers per frame, in the frame's heading frame: the facing direction is
//! found from the hips, so no model internals are involved and any pose stream can be measured):
//! the pelvis height (m); the positions of 11 joints (head, elbows, wrists, knees, ankles, balls of
//! the feet) relative to the pelvis horizontally and above the floor vertically (m); and the
//! velocities of those 11 joints and the pelvis (m/s, the difference to the frame before times fps).
//! Only frames labelled walk or turn are compared: locomotion is what both sides have plenty of.
//!
//! **Reference**: the real CMU capture of the corpus (both conversions, mirrored copies included),
//! split by take into two halves (the two conversions of one take fall in the same half). The
//! distance of generated frames is to half A; the **floor** is half B's distance to half A, what
//! real capture scores against other real capture. The corpus trains on every usable take (only 8 %
//! of its minutes are real; the rest is synthesized from those takes), so this is a distance to real
//! motion of the same kind, not to takes the model never saw (docs/DEVIATIONS.md).
//!
//! FD = |mu_a - mu_b|^2 + tr(S_a + S_b - 2 (S_a^1/2 S_b S_a^1/2)^1/2), from symmetric
//! eigendecompositions (cyclic Jacobi, in f64).

use bevy::math::{Quat, Vec3};

use crate::corpus::real::{RealCorpusError, default_cmu_root, load_real_clips};
use crate::motion::{ActionLabel, MotionClip};
use crate::skeleton::{
    HEAD, JOINT_COUNT, LEFT_ANKLE, LEFT_ELBOW, LEFT_FOOT, LEFT_HIP, LEFT_KNEE, LEFT_WRIST, PELVIS, RIGHT_ANKLE,
    RIGHT_ELBOW, RIGHT_FOOT, RIGHT_HIP, RIGHT_KNEE, RIGHT_WRIST, Skeleton,
};

/// Joints whose positions (and velocities) enter the features, besides the pelvis.
pub const REALISM_JOINTS: [usize; 11] = [
    HEAD,
    LEFT_ELBOW,
    RIGHT_ELBOW,
    LEFT_WRIST,
    RIGHT_WRIST,
    LEFT_KNEE,
    RIGHT_KNEE,
    LEFT_ANKLE,
    RIGHT_ANKLE,
    LEFT_FOOT,
    RIGHT_FOOT,
];
/// Numbers per frame: pelvis height, 11 positions, 12 velocities.
pub const REALISM_DIM: usize = 1 + 3 * REALISM_JOINTS.len() + 3 * (REALISM_JOINTS.len() + 1);
/// Fewer frames than this give no distance (the covariance would be mostly noise).
pub const MIN_FRAMES: usize = 150;

/// Features of the kept frames of a pose stream (`positions`: `frames x JOINT_COUNT` world positions;
/// frame 0 has no velocity and is never used).
pub fn realism_features(positions: &[Vec3], fps: f32, keep: &[bool]) -> Vec<Vec<f32>> {
    let n = positions.len() / JOINT_COUNT;
    let at = |f: usize, j: usize| positions[f * JOINT_COUNT + j];
    (1..n)
        .filter(|&f| keep.get(f).copied().unwrap_or(false))
        .map(|f| {
            let across = at(f, RIGHT_HIP) - at(f, LEFT_HIP);
            let forward = Vec3::Y.cross(across).with_y(0.0).normalize_or(Vec3::Z);
            let to_local = Quat::from_rotation_arc(forward, Vec3::Z);
            let pelvis = at(f, PELVIS);
            let mut out = Vec::with_capacity(REALISM_DIM);
            out.push(pelvis.y);
            for &j in &REALISM_JOINTS {
                let p = at(f, j);
                let l = to_local * (p - pelvis).with_y(0.0);
                out.extend([l.x, p.y, l.z]);
            }
            for j in std::iter::once(PELVIS).chain(REALISM_JOINTS) {
                out.extend((to_local * ((at(f, j) - at(f - 1, j)) * fps)).to_array());
            }
            out
        })
        .collect()
}

/// Mean and covariance (unbiased) of feature rows.
fn moments(rows: &[Vec<f32>]) -> (Vec<f64>, Vec<f64>) {
    let d = REALISM_DIM;
    let n = rows.len().max(2) as f64;
    let mut mean = vec![0.0f64; d];
    for r in rows {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += *v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= rows.len().max(1) as f64);
    let mut cov = vec![0.0f64; d * d];
    for r in rows {
        let c: Vec<f64> = r.iter().zip(&mean).map(|(v, m)| *v as f64 - m).collect();
        for i in 0..d {
            for j in i..d {
                cov[i * d + j] += c[i] * c[j];
            }
        }
    }
    for i in 0..d {
        for j in i..d {
            cov[i * d + j] /= n - 1.0;
            cov[j * d + i] = cov[i * d + j];
        }
    }
    (mean, cov)
}

/// Eigenvalues and eigenvectors (columns of the returned `d x d` matrix) of a symmetric matrix.
fn symmetric_eigen(a: &[f64], d: usize) -> (Vec<f64>, Vec<f64>) {
    let mut a = a.to_vec();
    let mut v = vec![0.0f64; d * d];
    for i in 0..d {
        v[i * d + i] = 1.0;
    }
    for _sweep in 0..60 {
        let off: f64 = (0..d)
            .flat_map(|i| (0..d).filter(move |j| *j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * d + j].powi(2))
            .sum();
        let scale: f64 = (0..d).map(|i| a[i * d + i].powi(2)).sum::<f64>().max(1e-300);
        if off <= 1e-22 * scale {
            break;
        }
        for p in 0..d {
            for q in p + 1..d {
                let apq = a[p * d + q];
                if apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q * d + q] - a[p * d + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..d {
                    let (akp, akq) = (a[k * d + p], a[k * d + q]);
                    a[k * d + p] = c * akp - s * akq;
                    a[k * d + q] = s * akp + c * akq;
                }
                for k in 0..d {
                    let (apk, aqk) = (a[p * d + k], a[q * d + k]);
                    a[p * d + k] = c * apk - s * aqk;
                    a[q * d + k] = s * apk + c * aqk;
                }
                for k in 0..d {
                    let (vkp, vkq) = (v[k * d + p], v[k * d + q]);
                    v[k * d + p] = c * vkp - s * vkq;
                    v[k * d + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..d).map(|i| a[i * d + i]).collect(), v)
}

/// The symmetric square root of a positive semi-definite matrix.
fn sqrt_psd(a: &[f64], d: usize) -> Vec<f64> {
    let (w, v) = symmetric_eigen(a, d);
    let mut out = vec![0.0f64; d * d];
    for k in 0..d {
        let s = w[k].max(0.0).sqrt();
        for i in 0..d {
            let vik = v[i * d + k] * s;
            for j in 0..d {
                out[i * d + j] += vik * v[j * d + k];
            }
        }
    }
    out
}

fn matmul(a: &[f64], b: &[f64], d: usize) -> Vec<f64> {
    let mut out = vec![0.0f64; d * d];
    for i in 0..d {
        for k in 0..d {
            let aik = a[i * d + k];
            for j in 0..d {
                out[i * d + j] += aik * b[k * d + j];
            }
        }
    }
    out
}

/// Half A of the real capture, ready to measure against, and the floor.
pub struct RealismReference {
    mean: Vec<f64>,
    cov: Vec<f64>,
    sqrt_cov: Vec<f64>,
    /// Half B's distance to half A.
    pub floor: f64,
    /// Frames in half A and half B.
    pub frames: [usize; 2],
}

/// Which half a take belongs to (a stable hash of its take id, so both conversions agree).
fn half_of(take: &str) -> usize {
    take.bytes().fold(0u32, |h, b| h.wrapping_mul(31).wrapping_add(b as u32)) as usize % 2
}

/// The take id of a corpus clip name (`conversion/take` or `conversion/take_mirror`).
fn take_of(name: &str) -> &str {
    let take = name.rsplit('/').next().unwrap_or(name);
    take.strip_suffix("_mirror").unwrap_or(take)
}

impl RealismReference {
    /// From named real clips (`conversion/take[_mirror]`), labelled per frame.
    pub fn from_clips(clips: &[MotionClip]) -> Option<Self> {
        let skeleton = Skeleton::canonical();
        let mut halves: [Vec<Vec<f32>>; 2] = [Vec::new(), Vec::new()];
        for clip in clips {
            let poses: Vec<_> = (0..clip.frame_count()).map(|f| clip.pose(f)).collect();
            let positions = super::motion_quality::world_positions(&skeleton, &poses);
            let keep: Vec<bool> =
                clip.labels.iter().map(|l| matches!(l, ActionLabel::Walk | ActionLabel::Turn)).collect();
            halves[half_of(take_of(&clip.name))].extend(realism_features(&positions, clip.fps, &keep));
        }
        if halves.iter().any(|h| h.len() < MIN_FRAMES) {
            return None;
        }
        let (mean, cov) = moments(&halves[0]);
        let sqrt_cov = sqrt_psd(&cov, REALISM_DIM);
        let mut r = Self { mean, cov, sqrt_cov, floor: 0.0, frames: [halves[0].len(), halves[1].len()] };
        r.floor = r.distance(&halves[1]);
        Some(r)
    }

    /// From the CMU capture under [`default_cmu_root`] (`$HOSIG_CMU_DIR` or `../shared/data/cmu-mocap`).
    pub fn load_cmu() -> Result<Self, RealCorpusError> {
        let root = default_cmu_root();
        let clips: Vec<MotionClip> = load_real_clips(&root)?.into_iter().map(|c| c.clip).collect();
        Self::from_clips(&clips).ok_or(RealCorpusError::Empty(root))
    }

    /// The Fréchet distance of these feature rows to half A.
    pub fn distance(&self, rows: &[Vec<f32>]) -> f64 {
        let d = REALISM_DIM;
        let (mean, cov) = moments(rows);
        let mu: f64 = mean.iter().zip(&self.mean).map(|(a, b)| (a - b).powi(2)).sum();
        let trace = |m: &[f64]| (0..d).map(|i| m[i * d + i]).sum::<f64>();
        let inner = matmul(&matmul(&self.sqrt_cov, &cov, d), &self.sqrt_cov, d);
        // Symmetrize against round-off before the eigendecomposition.
        let inner: Vec<f64> = (0..d * d).map(|k| 0.5 * (inner[k] + inner[(k % d) * d + k / d])).collect();
        let (w, _) = symmetric_eigen(&inner, d);
        let cross: f64 = w.iter().map(|x| x.max(0.0).sqrt()).sum();
        (mu + trace(&self.cov) + trace(&cov) - 2.0 * cross).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_root_and_eigenvalues_of_a_known_matrix() {
        // [[4, 1], [1, 3]] squared back from its root; eigenvalues (7 +- sqrt 5) / 2.
        let a = [4.0, 1.0, 1.0, 3.0];
        let (mut w, _) = symmetric_eigen(&a, 2);
        w.sort_by(f64::total_cmp);
        assert!((w[0] - (7.0 - 5f64.sqrt()) / 2.0).abs() < 1e-9 && (w[1] - (7.0 + 5f64.sqrt()) / 2.0).abs() < 1e-9);
        let r = sqrt_psd(&a, 2);
        let back = matmul(&r, &r, 2);
        for (x, y) in back.iter().zip(a) {
            assert!((x - y).abs() < 1e-9);
        }
    }

    fn rows(shift: f32, scale: f32, n: usize) -> Vec<Vec<f32>> {
        (0..n)
            .map(|i| {
                (0..REALISM_DIM)
                    .map(|k| {
                        let v = ((i * 7919 + k * 104729) as f32 * 0.618).sin() * 43758.55;
                        shift + scale * (v - v.floor() - 0.5)
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn the_distance_is_near_zero_for_the_same_rows_and_grows_with_a_shift() {
        let a = rows(0.0, 1.0, 600);
        let (mean, cov) = moments(&a);
        let sqrt_cov = sqrt_psd(&cov, REALISM_DIM);
        let r = RealismReference { mean, cov, sqrt_cov, floor: 0.0, frames: [600, 0] };
        let same = r.distance(&a);
        assert!(same < 1e-6, "{same}");
        // Shifting every feature by 0.5 adds 70 x 0.25 to the mean term.
        let shifted = r.distance(&rows(0.5, 1.0, 600));
        assert!((shifted - 17.5).abs() < 0.05, "{shifted}");
        assert!(r.distance(&rows(0.0, 2.0, 600)) > 1.0);
    }

    #[test]
    fn real_capture_gives_a_floor_well_below_a_frozen_glide() {
        let root = default_cmu_root();
        if !root.exists() {
            eprintln!("skipped: no CMU capture at {} (set HOSIG_CMU_DIR)", root.display());
            return;
        }
        let r = RealismReference::load_cmu().unwrap();
        assert!(r.frames[0] > 1000 && r.frames[1] > 1000, "{:?}", r.frames);
        // A standing pose glided forward at walking speed: no steps, no swing.
        let sk = Skeleton::canonical();
        let poses: Vec<_> = (0..300)
            .map(|f| {
                let mut p = crate::skeleton::standing_pose(&sk);
                p.root_translation.z += f as f32 * 0.04;
                p
            })
            .collect();
        let pos = super::super::motion_quality::world_positions(&sk, &poses);
        let glide = r.distance(&realism_features(&pos, 30.0, &[true; 300]));
        assert!(r.floor < 0.5 * glide, "floor {} vs glide {glide}", r.floor);
    }
}
