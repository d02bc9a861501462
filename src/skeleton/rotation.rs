//! Rotation representations: the continuous 6D representation (Zhou et al. 2019) that the motion
//! features and the models use, and its conversions to and from quaternions and matrices.
//!
//! The 6D vector is the first two columns of the rotation matrix, `[c0.x, c0.y, c0.z, c1.x, c1.y,
//! c1.z]`. Decoding re-orthonormalises with Gram-Schmidt, so any network output maps to a valid
//! rotation. Degenerate inputs (zero or parallel columns, NaN) decode to the closest sensible rotation
//! instead of NaN: a model that emits garbage must not poison the skeleton.

use bevy::math::{Mat3, Quat, Vec3};

/// Number of values in the 6D rotation representation.
pub const ROT6D_LEN: usize = 6;

/// Encodes a rotation as its first two matrix columns.
pub fn quat_to_6d(q: Quat) -> [f32; 6] {
    let m = Mat3::from_quat(q.normalize());
    [m.x_axis.x, m.x_axis.y, m.x_axis.z, m.y_axis.x, m.y_axis.y, m.y_axis.z]
}

/// Decodes a 6D vector with Gram-Schmidt into a rotation matrix.
///
/// Degenerate cases: a (near) zero or non-finite first column falls back to the X axis; a second
/// column (near) parallel to the first falls back to the world axis least aligned with the first.
pub fn matrix_from_6d(v: &[f32]) -> Mat3 {
    debug_assert!(v.len() >= 6);
    let a = Vec3::new(v[0], v[1], v[2]);
    let b = Vec3::new(v[3], v[4], v[5]);
    let x = if a.is_finite() && a.length_squared() > 1e-12 { a.normalize() } else { Vec3::X };
    let b = if b.is_finite() { b } else { Vec3::ZERO };
    let mut y = b - x * x.dot(b);
    if y.length_squared() < 1e-12 {
        y = least_aligned_axis(x);
        y -= x * x.dot(y);
    }
    let y = y.normalize();
    let z = x.cross(y);
    Mat3::from_cols(x, y, z)
}

/// Decodes a 6D vector into a unit quaternion (see [`matrix_from_6d`] for degenerate inputs).
pub fn quat_from_6d(v: &[f32]) -> Quat {
    Quat::from_mat3(&matrix_from_6d(v)).normalize()
}

fn least_aligned_axis(x: Vec3) -> Vec3 {
    let a = x.abs();
    if a.x <= a.y && a.x <= a.z {
        Vec3::X
    } else if a.y <= a.z {
        Vec3::Y
    } else {
        Vec3::Z
    }
}

/// Angle in radians between two rotations (0 ..= pi), insensitive to quaternion sign.
pub fn rotation_angle_between(a: Quat, b: Quat) -> f32 {
    let d = a.normalize().dot(b.normalize()).abs().min(1.0);
    2.0 * d.acos()
}

/// The shortest rotation taking direction `from` to direction `to` (both need not be unit length).
/// Zero-length inputs give the identity.
pub fn rotation_between(from: Vec3, to: Vec3) -> Quat {
    let (Some(f), Some(t)) = (from.try_normalize(), to.try_normalize()) else {
        return Quat::IDENTITY;
    };
    Quat::from_rotation_arc(f, t)
}

/// Yaw (rotation about +Y) of a rotation's forward (+Z) axis, in radians; 0 faces +Z.
pub fn heading_of(q: Quat) -> f32 {
    let f = q * Vec3::Z;
    if f.x.abs() < 1e-9 && f.z.abs() < 1e-9 {
        // Forward points straight up or down: use the up axis bent forward instead.
        let u = q * Vec3::Y;
        return (-u.x).atan2(-u.z);
    }
    f.x.atan2(f.z)
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f32) -> f32 {
    let mut a = a % std::f32::consts::TAU;
    if a <= -std::f32::consts::PI {
        a += std::f32::consts::TAU;
    } else if a > std::f32::consts::PI {
        a -= std::f32::consts::TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_quat(rng: &mut ChaCha8Rng) -> Quat {
        // Uniform on SO(3) (Shoemake).
        let (u1, u2, u3): (f32, f32, f32) = (rng.random(), rng.random(), rng.random());
        let (s1, s2) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (t1, t2) = (std::f32::consts::TAU * u2, std::f32::consts::TAU * u3);
        Quat::from_xyzw(s1 * t1.sin(), s1 * t1.cos(), s2 * t2.sin(), s2 * t2.cos())
    }

    #[test]
    fn round_trip_random_rotations() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..100_000 {
            let q = random_quat(&mut rng);
            let back = quat_from_6d(&quat_to_6d(q));
            assert!(rotation_angle_between(q, back) < 1e-3, "{q:?} -> {back:?}");
            assert!((Mat3::from_quat(q) - matrix_from_6d(&quat_to_6d(q))).abs_diff_eq(Mat3::ZERO, 1e-5));
        }
    }

    #[test]
    fn round_trip_axis_aligned_and_half_turns() {
        let axes = [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, Vec3::new(1.0, 1.0, 1.0).normalize()];
        for axis in axes {
            for k in 0..=16 {
                let q = Quat::from_axis_angle(axis, k as f32 * std::f32::consts::PI / 8.0);
                let back = quat_from_6d(&quat_to_6d(q));
                assert!(rotation_angle_between(q, back) < 1e-3, "axis {axis} k {k}");
            }
        }
    }

    #[test]
    fn decode_is_scale_invariant_and_orthonormalises() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..10_000 {
            let q = random_quat(&mut rng);
            let mut v = quat_to_6d(q);
            let s: f32 = rng.random_range(0.01..100.0);
            for x in v.iter_mut() {
                *x *= s;
            }
            // Perturb the second column along the first: Gram-Schmidt must remove it.
            let k: f32 = rng.random_range(-0.5..0.5);
            for i in 0..3 {
                v[3 + i] += k * v[i];
            }
            let m = matrix_from_6d(&v);
            assert!((m.determinant() - 1.0).abs() < 1e-4);
            assert!((m.transpose() * m).abs_diff_eq(Mat3::IDENTITY, 1e-4));
            assert!(rotation_angle_between(Quat::from_mat3(&m), q) < 2e-3);
        }
    }

    #[test]
    fn degenerate_inputs_give_valid_rotations() {
        let cases: [[f32; 6]; 7] = [
            [0.0; 6],
            [1.0, 0.0, 0.0, 2.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            [f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0, f32::INFINITY, 0.0, 0.0],
            [0.0, 1e-20, 0.0, 0.0, 0.0, 1e-20],
            [0.0, 0.0, 3.0, 0.0, 0.0, -3.0],
        ];
        for v in cases {
            let m = matrix_from_6d(&v);
            assert!(m.is_finite(), "{v:?}");
            assert!((m.determinant() - 1.0).abs() < 1e-4, "{v:?}");
            assert!((m.transpose() * m).abs_diff_eq(Mat3::IDENTITY, 1e-4), "{v:?}");
            assert!(quat_from_6d(&v).is_normalized());
        }
        // The first column keeps its direction whenever it is usable.
        let m = matrix_from_6d(&[0.0, 0.0, 3.0, 0.0, 0.0, -3.0]);
        assert!(m.x_axis.abs_diff_eq(Vec3::Z, 1e-6));
    }

    #[test]
    fn heading_and_wrap() {
        for k in -7..=7 {
            let a = k as f32 * 0.4;
            assert!((wrap_angle(heading_of(Quat::from_rotation_y(a))) - wrap_angle(a)).abs() < 1e-5);
        }
        assert!((wrap_angle(3.0 * std::f32::consts::PI) - std::f32::consts::PI).abs() < 1e-5);
        assert!(wrap_angle(-std::f32::consts::PI) > 0.0);
        let q = rotation_between(Vec3::X, Vec3::Y);
        assert!((q * Vec3::X).abs_diff_eq(Vec3::Y, 1e-6));
        assert_eq!(rotation_between(Vec3::ZERO, Vec3::Y), Quat::IDENTITY);
        let q = rotation_between(Vec3::X, -Vec3::X);
        assert!((q * Vec3::X).abs_diff_eq(-Vec3::X, 1e-5));
    }
}
