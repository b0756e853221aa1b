//! Small 3-D vector and quaternion helpers (quaternions are `[w, x, y, z]`).

use crate::jet::Real;

/// A unit quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];

/// Quaternion identity.
pub const QUAT_ID: Quat = [1.0, 0.0, 0.0, 0.0];

pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
pub(crate) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm(sub(a, b))
}

/// Hamilton product.
pub fn qmul(a: Quat, b: Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Conjugate.
pub fn qconj(a: Quat) -> Quat {
    [a[0], -a[1], -a[2], -a[3]]
}

/// Normalised copy.
pub fn qnormalize(a: Quat) -> Quat {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3]).sqrt();
    [a[0] / n, a[1] / n, a[2] / n, a[3] / n]
}

/// Rotation by angle `|r|` about `r / |r|`.
pub fn qexp(r: [f64; 3]) -> Quat {
    let th = norm(r);
    if th < 1e-12 {
        return qnormalize([1.0, 0.5 * r[0], 0.5 * r[1], 0.5 * r[2]]);
    }
    let s = (0.5 * th).sin() / th;
    [(0.5 * th).cos(), r[0] * s, r[1] * s, r[2] * s]
}

/// Rotation vector of a unit quaternion (inverse of [`qexp`], angle in `[0, π]`).
pub fn qlog(q: Quat) -> [f64; 3] {
    let q = if q[0] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    };
    let v = [q[1], q[2], q[3]];
    let s = norm(v);
    if s < 1e-12 {
        return scale(v, 2.0);
    }
    let th = 2.0 * s.atan2(q[0]);
    scale(v, th / s)
}

/// Rotation about axis `a` (unit) by angle `t`.
pub fn qaxis(a: [f64; 3], t: f64) -> Quat {
    qexp(scale(a, t))
}

/// Rotates `v` by unit quaternion `q`.
pub fn qrot(q: Quat, v: [f64; 3]) -> [f64; 3] {
    let u = [q[1], q[2], q[3]];
    let w = q[0];
    let t = scale(cross(u, v), 2.0);
    add(add(v, scale(t, w)), cross(u, t))
}

/// Column `k` of the rotation matrix of `q` (the material direction `d_{k+1}`).
pub fn qcol(q: Quat, k: usize) -> [f64; 3] {
    let mut e = [0.0; 3];
    e[k] = 1.0;
    qrot(q, e)
}

/// Generic Hamilton product of a constant and a variable quaternion.
pub(crate) fn qmul_cv<T: Real>(a: Quat, b: [T; 4]) -> [T; 4] {
    [
        b[0] * a[0] - b[1] * a[1] - b[2] * a[2] - b[3] * a[3],
        b[1] * a[0] + b[0] * a[1] + b[3] * a[2] - b[2] * a[3],
        b[2] * a[0] - b[3] * a[1] + b[0] * a[2] + b[1] * a[3],
        b[3] * a[0] + b[2] * a[1] - b[1] * a[2] + b[0] * a[3],
    ]
}

/// Generic Hamilton product.
pub(crate) fn qmul_vv<T: Real>(a: [T; 4], b: [T; 4]) -> [T; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Rotates `v` by a constant unit quaternion (generic `v`).
pub(crate) fn qrot_c<T: Real>(q: Quat, v: [T; 3]) -> [T; 3] {
    // rotation matrix rows
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let m = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    [
        v[0] * m[0][0] + v[1] * m[0][1] + v[2] * m[0][2],
        v[0] * m[1][0] + v[1] * m[1][1] + v[2] * m[1][2],
        v[0] * m[2][0] + v[1] * m[2][1] + v[2] * m[2][2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_helpers_agree() {
        let q = qexp([0.3, -0.2, 0.9]);
        let v = [0.4, 1.0, -0.5];
        let a = qrot(q, v);
        let b = qrot_c::<f64>(q, v);
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-14);
        }
        let r = qlog(q);
        assert!(
            (r[0] - 0.3).abs() < 1e-12 && (r[1] + 0.2).abs() < 1e-12 && (r[2] - 0.9).abs() < 1e-12
        );
        // rotating x about z by 90 degrees gives y
        let y = qrot(
            qaxis([0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2),
            [1.0, 0.0, 0.0],
        );
        assert!((y[1] - 1.0).abs() < 1e-14 && y[0].abs() < 1e-14);
        let p = qmul(q, qconj(q));
        assert!((p[0] - 1.0).abs() < 1e-14);
        let c = qmul_cv::<f64>(q, [0.1, 0.2, 0.3, 0.4]);
        let d = qmul(q, [0.1, 0.2, 0.3, 0.4]);
        let e = qmul_vv::<f64>(q, [0.1, 0.2, 0.3, 0.4]);
        for k in 0..4 {
            assert!((c[k] - d[k]).abs() < 1e-14 && (e[k] - d[k]).abs() < 1e-14);
        }
    }
}
