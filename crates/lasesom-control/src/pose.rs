//! Gripper poses `[x, y, z, qw, qx, qy, qz]` and the twelve gripper degrees of
//! freedom: per gripper a translation `δp` and a rotation vector `δθ`, both in
//! the world frame, applied as `p ← p + δp`, `q ← exp(δθ)·q`.

use lasesom_sim::geom::{qconj, qexp, qlog, qmul, qnormalize};

/// A gripper pose: position (m) and unit quaternion, w first.
pub type GripperPose = [f64; 7];

/// Degrees of freedom of the two grippers (2 × (translation + rotation vector)).
pub const DOFS: usize = 12;

/// The position of a pose.
pub fn position(p: &GripperPose) -> [f64; 3] {
    [p[0], p[1], p[2]]
}

/// The quaternion of a pose.
pub fn quaternion(p: &GripperPose) -> [f64; 4] {
    [p[3], p[4], p[5], p[6]]
}

/// A pose from a position and a quaternion (normalised).
pub fn pose(pos: [f64; 3], q: [f64; 4]) -> GripperPose {
    let q = qnormalize(q);
    [pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3]]
}

/// `p` moved by `δp` and turned by `exp(δθ)` on the left (world frame).
pub fn apply_twist(p: &GripperPose, dp: [f64; 3], dth: [f64; 3]) -> GripperPose {
    let q = qmul(qexp(dth), quaternion(p));
    pose([p[0] + dp[0], p[1] + dp[1], p[2] + dp[2]], q)
}

/// The twist that takes `a` to `b`: `(b.p − a.p, log(b.q · a.q⁻¹))`.
pub fn twist_between(a: &GripperPose, b: &GripperPose) -> ([f64; 3], [f64; 3]) {
    let dp = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    (dp, qlog(qmul(quaternion(b), qconj(quaternion(a)))))
}

/// Moves both grippers by a 12-vector of physical DoFs (m, rad):
/// `[δp₀, δθ₀, δp₁, δθ₁]`.
pub fn apply_dofs(g: &[GripperPose; 2], u: &[f64]) -> [GripperPose; 2] {
    std::array::from_fn(|k| {
        let o = 6 * k;
        apply_twist(
            &g[k],
            [u[o], u[o + 1], u[o + 2]],
            [u[o + 3], u[o + 4], u[o + 5]],
        )
    })
}

/// The physical 12-vector that takes `a` to `b` ([`apply_dofs`]'s inverse).
pub fn dofs_between(a: &[GripperPose; 2], b: &[GripperPose; 2]) -> [f64; DOFS] {
    let mut u = [0.0; DOFS];
    for k in 0..2 {
        let (dp, dth) = twist_between(&a[k], &b[k]);
        u[6 * k..6 * k + 3].copy_from_slice(&dp);
        u[6 * k + 3..6 * k + 6].copy_from_slice(&dth);
    }
    u
}

/// Distance between the two grippers' positions (m).
pub fn span(g: &[GripperPose; 2]) -> f64 {
    let d: [f64; 3] = std::array::from_fn(|i| g[1][i] - g[0][i]);
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Per gripper: translation length (m) and rotation angle (rad) of a 12-vector.
pub fn step_sizes(u: &[f64]) -> [(f64, f64); 2] {
    std::array::from_fn(|k| {
        let o = 6 * k;
        let n = |s: &[f64]| s.iter().map(|v| v * v).sum::<f64>().sqrt();
        (n(&u[o..o + 3]), n(&u[o + 3..o + 6]))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_round_trip() {
        let a = pose([0.1, -0.2, 0.3], [0.9, 0.1, -0.3, 0.2]);
        let u = [0.004, -0.002, 0.001, 0.03, -0.02, 0.05];
        let b = apply_twist(&a, [u[0], u[1], u[2]], [u[3], u[4], u[5]]);
        let (dp, dth) = twist_between(&a, &b);
        for i in 0..3 {
            assert!((dp[i] - u[i]).abs() < 1e-12);
            assert!((dth[i] - u[3 + i]).abs() < 1e-12);
        }
    }

    #[test]
    fn rotation_is_applied_in_the_world_frame() {
        // a quarter turn about world z applied to a pose turned about x
        let a = pose([0.0; 3], [0.5f64.sqrt(), 0.5f64.sqrt(), 0.0, 0.0]);
        let b = apply_twist(&a, [0.0; 3], [0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        // exp(θ z) · q: w = c·c, x = c·s, y = s·s, z = s·c with c = s = √½
        let e = [0.5, 0.5, 0.5, 0.5];
        for i in 0..4 {
            assert!((b[3 + i] - e[i]).abs() < 1e-12, "{b:?}");
        }
    }
}
