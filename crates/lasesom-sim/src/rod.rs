//! A discretised geometrically exact (Cosserat / Simo–Reissner) rod: node
//! positions plus one material frame (a quaternion) per edge, with
//! stretching, shearing, bending and twisting energies, gravity, clamped ends
//! and an optional tip force. Equilibria are found by [`crate::newton::minimize`].
//!
//! Energy (edge `j` of rest length `l`, frames `R_j = [d1 d2 d3]`):
//! * stretch/shear: `½ l (κGA (Γ₁² + Γ₂²) + EA Γ₃²)` with `Γ = R_jᵀ (x_{j+1} − x_j)/l − e₃`;
//! * bend/twist between consecutive frames: `½ l (EI₁ Ω₁² + EI₂ Ω₂² + GJ Ω₃²)` where
//!   `Ω = 2 Im(q)/(l Re(q))`, `q = q_{j-1}⁻¹ q_j` (the Gibbs vector of the relative
//!   rotation: `2 tan(θ/2)/l ≈ θ/l`);
//! * clamps: a half cell (length `l/2`) of bend/twist energy between the gripper
//!   frame and the end edge's frame, and the end node held at the gripper point;
//! * gravity `Σ mᵢ g·xᵢ` with lumped masses; a tip force `−F·x_N`.
//!
//! Rotations are updated multiplicatively: the unknowns of a Newton step are
//! position increments and rotation increments `φ` with `q ← q ⊗ (1, φ/2)/‖·‖`.

use crate::banded::BandedSym;
use crate::geom::{self, qconj, qmul, qnormalize, Quat};
use crate::jet::{Jet, Real};
use crate::newton::Problem;
use serde::{Deserialize, Serialize};

/// The face of the bar the markers are glued to.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum MarkerFace {
    /// The `+d1` face (the bundled sets, as in the paper's rig).
    #[default]
    Top,
    /// The `+d2` face: the markers see the bar's in-plane bending as motion along
    /// the face, its out-of-plane bending as motion out of it.
    Side,
}

impl MarkerFace {
    /// The default face (kept out of `simulation.json` when chosen).
    pub fn is_top(&self) -> bool {
        *self == MarkerFace::Top
    }
}

/// Geometry and material of a rectangular elastic rod.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct RodParams {
    /// Free length between the grippers (m).
    pub length: f64,
    /// Number of segments (edges).
    pub segments: usize,
    /// Cross-section side along the material normal `d1` (m); markers sit on the `+d1` face.
    pub thickness: f64,
    /// Cross-section side along `d2` (m).
    pub width: f64,
    /// Young's modulus (Pa).
    pub youngs_modulus: f64,
    /// Poisson ratio.
    pub poisson_ratio: f64,
    /// Density (kg/m³).
    pub density: f64,
    /// Gravity (m/s²), world frame.
    pub gravity: [f64; 3],
    /// Timoshenko shear correction factor.
    pub shear_correction: f64,
}

impl Default for RodParams {
    /// A polyurethane foam bar: 0.5 m long, 20 mm thick (vertical at rest, markers on
    /// top) × 30 mm wide, E = 0.8 MPa, ν = 0.3, 35 kg/m³.
    fn default() -> Self {
        Self {
            length: 0.5,
            segments: 40,
            thickness: 0.020,
            width: 0.030,
            youngs_modulus: 0.8e6,
            poisson_ratio: 0.3,
            density: 35.0,
            gravity: [0.0, 0.0, -9.81],
            shear_correction: 5.0 / 6.0,
        }
    }
}

/// Section stiffnesses derived from [`RodParams`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stiffness {
    /// Axial stiffness EA (N).
    pub ea: f64,
    /// Shear stiffness κGA (N).
    pub ga: f64,
    /// Bending stiffness about `d1` (N m²).
    pub ei1: f64,
    /// Bending stiffness about `d2` (N m²).
    pub ei2: f64,
    /// Torsional stiffness GJ (N m²).
    pub gj: f64,
    /// Mass per length (kg/m).
    pub line_mass: f64,
}

impl RodParams {
    /// Section stiffnesses.
    pub fn stiffness(&self) -> Stiffness {
        let (h, w) = (self.thickness, self.width);
        let e = self.youngs_modulus;
        let g = e / (2.0 * (1.0 + self.poisson_ratio));
        let a = h * w;
        // I about d1: extent along d2 (= width) cubed.
        let ei1 = e * h * w.powi(3) / 12.0;
        let ei2 = e * w * h.powi(3) / 12.0;
        let (big, small) = if h >= w { (h, w) } else { (w, h) };
        let r = small / big;
        let j = big * small.powi(3) * (1.0 / 3.0 - 0.21 * r * (1.0 - r.powi(4) / 12.0));
        Stiffness {
            ea: e * a,
            ga: self.shear_correction * g * a,
            ei1,
            ei2,
            gj: g * j,
            line_mass: self.density * a,
        }
    }

    /// Checks the parameters.
    ///
    /// # Errors
    /// A message naming the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = [
            ("length", self.length),
            ("thickness", self.thickness),
            ("width", self.width),
            ("youngs_modulus", self.youngs_modulus),
            ("shear_correction", self.shear_correction),
        ];
        for (n, v) in pos {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("rod.{n} must be positive and finite, got {v}"));
            }
        }
        if !(self.density >= 0.0) {
            return Err(format!(
                "rod.density must be non-negative, got {}",
                self.density
            ));
        }
        if !(self.poisson_ratio > -1.0 && self.poisson_ratio < 0.5) {
            return Err(format!(
                "rod.poisson_ratio must lie in (-1, 0.5), got {}",
                self.poisson_ratio
            ));
        }
        if self.segments < 4 {
            return Err(format!(
                "rod.segments must be at least 4, got {}",
                self.segments
            ));
        }
        Ok(())
    }
}

/// A rigid pose: a point and the material frame there (`d_k` = column `k` of the rotation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: [f64; 3],
    /// Orientation (unit quaternion `[w, x, y, z]`).
    pub rotation: Quat,
}

/// The rod state and boundary conditions.
#[derive(Clone, Debug)]
pub struct Rod {
    /// Parameters.
    pub params: RodParams,
    stiff: Stiffness,
    /// Rest edge length.
    pub l0: f64,
    /// Node positions (`segments + 1`).
    pub x: Vec<[f64; 3]>,
    /// Edge frames (`segments`).
    pub q: Vec<Quat>,
    /// Gripper A (holds node 0).
    pub clamp_a: Pose,
    /// Gripper B (holds the last node), or a free end.
    pub clamp_b: Option<Pose>,
    /// Force on the last node (N).
    pub tip_force: [f64; 3],
    mass: Vec<f64>,
}

/// `(1, φ/2)`: the unnormalised rotation increment.
fn incr<T: Real>(phi: [T; 3]) -> [T; 4] {
    [T::cst(1.0), phi[0] * 0.5, phi[1] * 0.5, phi[2] * 0.5]
}

/// Stretch/shear energy of one edge.
fn stretch_energy<T: Real>(dx: [T; 3], phi: [T; 3], qref: Quat, l0: f64, s: &Stiffness) -> T {
    // w = R_refᵀ dx, then rotate by conj(p): v = ((1-u·u) w + 2 (u·w) u - 2 u×w) / (1+u·u)
    let w = geom::qrot_c(qconj(qref), dx);
    let u = [phi[0] * 0.5, phi[1] * 0.5, phi[2] * 0.5];
    let uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    let uw = u[0] * w[0] + u[1] * w[1] + u[2] * w[2];
    let c = [
        u[1] * w[2] - u[2] * w[1],
        u[2] * w[0] - u[0] * w[2],
        u[0] * w[1] - u[1] * w[0],
    ];
    let inv = (uu + 1.0).recip_generic();
    let a = (-uu + 1.0) * inv;
    let gam: [T; 3] =
        std::array::from_fn(|k| ((w[k] * a) + (u[k] * uw * 2.0 - c[k] * 2.0) * inv) * (1.0 / l0));
    let g3 = gam[2] - 1.0;
    (gam[0] * gam[0] * s.ga + gam[1] * gam[1] * s.ga + g3 * g3 * s.ea) * (0.5 * l0)
}

/// Bend/twist energy between frames `a` and `b` over length `len`.
fn bend_energy<T: Real>(phi_a: [T; 3], phi_b: [T; 3], c: Quat, len: f64, s: &Stiffness) -> T {
    let pa = incr(phi_a);
    let pb = incr(phi_b);
    let pa_c = [pa[0], -pa[1], -pa[2], -pa[3]];
    let q = geom::qmul_vv(pa_c, geom::qmul_cv(c, pb));
    let inv = q[0].recip_generic() * (2.0 / len);
    let k1 = q[1] * inv;
    let k2 = q[2] * inv;
    let k3 = q[3] * inv;
    (k1 * k1 * s.ei1 + k2 * k2 * s.ei2 + k3 * k3 * s.gj) * (0.5 * len)
}

/// Reciprocal for the generic scalar.
trait Recip {
    fn recip_generic(self) -> Self;
}
impl<T: Real> Recip for T {
    fn recip_generic(self) -> Self {
        T::cst(1.0) / self
    }
}

impl Rod {
    /// A straight, unstressed rod leaving gripper A along its `d3`, with gripper B
    /// (if any) placed at the far end with A's orientation.
    pub fn straight(params: RodParams, clamp_a: Pose, clamped_b: bool) -> Self {
        let n = params.segments;
        let l0 = params.length / n as f64;
        let t = geom::qcol(clamp_a.rotation, 2);
        let x: Vec<[f64; 3]> = (0..=n)
            .map(|i| geom::add(clamp_a.position, geom::scale(t, i as f64 * l0)))
            .collect();
        let q = vec![clamp_a.rotation; n];
        let stiff = params.stiffness();
        let mut mass = vec![stiff.line_mass * l0; n + 1];
        mass[0] *= 0.5;
        mass[n] *= 0.5;
        let clamp_b = clamped_b.then(|| Pose {
            position: x[n],
            rotation: clamp_a.rotation,
        });
        Self {
            params,
            stiff,
            l0,
            x,
            q,
            clamp_a,
            clamp_b,
            tip_force: [0.0; 3],
            mass,
        }
    }

    /// Number of segments.
    pub fn segments(&self) -> usize {
        self.q.len()
    }

    /// Section stiffnesses.
    pub fn stiffness(&self) -> Stiffness {
        self.stiff
    }

    /// Moves the grippers to new poses and predicts the rod: node displacements and
    /// frame rotations are interpolated linearly in arc length between the two
    /// grippers' increments (a continuation predictor; Newton does the rest).
    pub fn move_grippers(&mut self, a: Pose, b: Option<Pose>) {
        let n = self.segments();
        let da = geom::sub(a.position, self.clamp_a.position);
        let ra = geom::qlog(qmul(a.rotation, qconj(self.clamp_a.rotation)));
        let (db, rb) = match (b, self.clamp_b) {
            (Some(b), Some(old)) => (
                geom::sub(b.position, old.position),
                geom::qlog(qmul(b.rotation, qconj(old.rotation))),
            ),
            _ => (da, ra),
        };
        for i in 0..=n {
            let s = i as f64 / n as f64;
            self.x[i] = geom::add(
                self.x[i],
                geom::add(geom::scale(da, 1.0 - s), geom::scale(db, s)),
            );
        }
        for j in 0..n {
            let s = (j as f64 + 0.5) / n as f64;
            let r = geom::add(geom::scale(ra, 1.0 - s), geom::scale(rb, s));
            self.q[j] = qnormalize(qmul(geom::qexp(r), self.q[j]));
        }
        self.x[0] = a.position;
        self.clamp_a = a;
        if let Some(b) = b {
            self.x[n] = b.position;
            self.clamp_b = Some(b);
        }
    }

    /// Total energy of the current state.
    pub fn total_energy(&self) -> f64 {
        self.energy(&vec![0.0; self.ndof()])
    }

    /// Gradient of the energy at the current state, fixed degrees of freedom
    /// included: at a clamped node it is minus the force the gripper applies.
    pub fn gradient(&self) -> Vec<f64> {
        let mut g = vec![0.0; self.ndof()];
        let mut h = BandedSym::zeros(self.ndof(), self.half_bandwidth());
        self.assemble(&mut g, &mut h);
        g
    }

    /// Hessian at the current state with fixed rows replaced by identity rows.
    pub fn hessian(&self) -> BandedSym {
        let mut g = vec![0.0; self.ndof()];
        let mut h = BandedSym::zeros(self.ndof(), self.half_bandwidth());
        self.assemble(&mut g, &mut h);
        for i in 0..self.ndof() {
            if self.is_fixed(i) {
                h.fix(i);
            }
        }
        h
    }

    /// Centre-line length.
    pub fn centerline_length(&self) -> f64 {
        self.x.windows(2).map(|w| geom::dist(w[0], w[1])).sum()
    }

    /// Material normal `d1` at rest arc length `s ∈ [0, L]` (clamp frames at the ends,
    /// linear blend of neighbouring edge frames in between) and the centre-line point.
    pub fn point_and_normal(&self, s: f64) -> ([f64; 3], [f64; 3]) {
        self.point_and_director(s, 0)
    }

    /// Director `d1` (`col = 0`) or `d2` (`col = 1`) at rest arc length `s`, blended as
    /// in [`Rod::point_and_normal`], and the centre-line point.
    fn point_and_director(&self, s: f64, col: usize) -> ([f64; 3], [f64; 3]) {
        let n = self.segments();
        let t = (s / self.l0).clamp(0.0, n as f64);
        let i = (t.floor() as usize).min(n - 1);
        let f = t - i as f64;
        let p = geom::add(
            geom::scale(self.x[i], 1.0 - f),
            geom::scale(self.x[i + 1], f),
        );
        // frames live at edge midpoints (j + 0.5); the clamps at 0 and n
        let frame_at = |k: f64| -> [f64; 3] {
            let ka = (k - 0.5).floor();
            let w = k - 0.5 - ka;
            let get = |j: i64| -> [f64; 3] {
                if j < 0 {
                    geom::qcol(self.clamp_a.rotation, col)
                } else if j as usize >= n {
                    match self.clamp_b {
                        Some(b) => geom::qcol(b.rotation, col),
                        None => geom::qcol(self.q[n - 1], col),
                    }
                } else {
                    geom::qcol(self.q[j as usize], col)
                }
            };
            let (a, b) = (get(ka as i64), get(ka as i64 + 1));
            // near the ends the "frames" of index -1 / n sit at 0 / n, not at -0.5 / n+0.5
            let d = geom::add(geom::scale(a, 1.0 - w), geom::scale(b, w));
            let nn = geom::norm(d);
            geom::scale(d, 1.0 / nn)
        };
        let tt = t.clamp(0.5, n as f64 - 0.5);
        let d1 = if t < 0.5 {
            // between the clamp (0) and edge 0 (0.5)
            let a = geom::qcol(self.clamp_a.rotation, col);
            let b = geom::qcol(self.q[0], col);
            let w = t / 0.5;
            let d = geom::add(geom::scale(a, 1.0 - w), geom::scale(b, w));
            geom::scale(d, 1.0 / geom::norm(d))
        } else if t > n as f64 - 0.5 {
            let a = geom::qcol(self.q[n - 1], col);
            let b = match self.clamp_b {
                Some(c) => geom::qcol(c.rotation, col),
                None => a,
            };
            let w = (t - (n as f64 - 0.5)) / 0.5;
            let d = geom::add(geom::scale(a, 1.0 - w), geom::scale(b, w));
            geom::scale(d, 1.0 / geom::norm(d))
        } else {
            frame_at(tt)
        };
        (p, d1)
    }

    /// `q` surface markers equally spaced in rest arc length from end to end, on the
    /// top face: offset by half the thickness along the material normal `d1`.
    ///
    /// # Shapes
    /// Returns `q × 3` (m).
    pub fn markers(&self, q: usize) -> Vec<[f64; 3]> {
        self.markers_on(q, MarkerFace::Top)
    }

    /// `q` surface markers as [`Rod::markers`], on the given face: the top face
    /// (`+d1`, half the thickness out) or a side face (`+d2`, half the width out).
    pub fn markers_on(&self, q: usize, face: MarkerFace) -> Vec<[f64; 3]> {
        let l = self.params.length;
        let (col, offset) = match face {
            MarkerFace::Top => (0, 0.5 * self.params.thickness),
            MarkerFace::Side => (1, 0.5 * self.params.width),
        };
        (0..q)
            .map(|k| {
                let s = if q == 1 {
                    0.5 * l
                } else {
                    l * k as f64 / (q - 1) as f64
                };
                let (p, d) = self.point_and_director(s, col);
                geom::add(p, geom::scale(d, offset))
            })
            .collect()
    }

    /// Smallest distance between two centre-line segments whose arc-length
    /// separation exceeds twice the larger section side (the self-contact check):
    /// it must exceed the thickness for a physically admissible shape.
    pub fn min_self_distance(&self) -> f64 {
        let n = self.segments();
        let side = self.params.thickness.max(self.params.width);
        let skip = ((2.0 * side) / self.l0).ceil() as usize + 1;
        let mut best = f64::INFINITY;
        for i in 0..n {
            for j in i + skip..n {
                let d = segment_distance(self.x[i], self.x[i + 1], self.x[j], self.x[j + 1]);
                best = best.min(d);
            }
        }
        best
    }
}

/// Distance between segments `[p0, p1]` and `[q0, q1]`.
pub fn segment_distance(p0: [f64; 3], p1: [f64; 3], q0: [f64; 3], q1: [f64; 3]) -> f64 {
    let d1 = geom::sub(p1, p0);
    let d2 = geom::sub(q1, q0);
    let r = geom::sub(p0, q0);
    let a = geom::dot(d1, d1);
    let e = geom::dot(d2, d2);
    let f = geom::dot(d2, r);
    let c = geom::dot(d1, r);
    let b = geom::dot(d1, d2);
    let denom = a * e - b * b;
    let mut s = if denom > 1e-300 {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    geom::dist(
        geom::add(p0, geom::scale(d1, s)),
        geom::add(q0, geom::scale(d2, t)),
    )
}

fn scatter6(
    jet: &Jet<6>,
    map: &[(usize, f64); 9],
    nloc: &[usize; 6],
    g: &mut [f64],
    h: &mut BandedSym,
) {
    // map: flattened list; nloc[k] = how many (global, sign) pairs local k has; pairs follow in order
    let mut starts = [0usize; 7];
    for k in 0..6 {
        starts[k + 1] = starts[k] + nloc[k];
    }
    for k in 0..6 {
        for &(gi, si) in &map[starts[k]..starts[k + 1]] {
            g[gi] += si * jet.g[k];
            for l in 0..6 {
                for &(gj, sj) in &map[starts[l]..starts[l + 1]] {
                    if gi >= gj {
                        h.add_lower(gi, gj, si * sj * jet.h[k][l]);
                    }
                }
            }
        }
    }
}

impl Problem for Rod {
    fn ndof(&self) -> usize {
        6 * self.segments() + 3
    }

    fn half_bandwidth(&self) -> usize {
        8
    }

    fn energy(&self, u: &[f64]) -> f64 {
        let n = self.segments();
        let s = &self.stiff;
        let xi =
            |i: usize| -> [f64; 3] { geom::add(self.x[i], [u[6 * i], u[6 * i + 1], u[6 * i + 2]]) };
        let phi = |j: usize| -> [f64; 3] { [u[6 * j + 3], u[6 * j + 4], u[6 * j + 5]] };
        let mut e = 0.0;
        for j in 0..n {
            e += stretch_energy(geom::sub(xi(j + 1), xi(j)), phi(j), self.q[j], self.l0, s);
        }
        for j in 1..n {
            let c = qmul(qconj(self.q[j - 1]), self.q[j]);
            e += bend_energy(phi(j - 1), phi(j), c, self.l0, s);
        }
        let c = qmul(qconj(self.clamp_a.rotation), self.q[0]);
        e += bend_energy([0.0; 3], phi(0), c, 0.5 * self.l0, s);
        if let Some(b) = self.clamp_b {
            let c = qmul(qconj(self.q[n - 1]), b.rotation);
            e += bend_energy(phi(n - 1), [0.0; 3], c, 0.5 * self.l0, s);
        }
        let gv = self.params.gravity;
        for i in 0..=n {
            e -= self.mass[i] * geom::dot(gv, xi(i));
        }
        e -= geom::dot(self.tip_force, xi(n));
        e
    }

    fn assemble(&self, g: &mut [f64], h: &mut BandedSym) {
        let n = self.segments();
        let s = &self.stiff;
        let v = |val: f64, i: usize| Jet::<6>::var(val, i);
        let zero3 = [Jet::<6>::cst(0.0); 3];
        let phi_a = [v(0.0, 0), v(0.0, 1), v(0.0, 2)];
        let phi_b = [v(0.0, 3), v(0.0, 4), v(0.0, 5)];
        for j in 0..n {
            let d = geom::sub(self.x[j + 1], self.x[j]);
            let dx = [v(d[0], 0), v(d[1], 1), v(d[2], 2)];
            let jet = stretch_energy(dx, phi_b, self.q[j], self.l0, s);
            let (a, f, b) = (6 * j, 6 * j + 3, 6 * j + 6);
            let map = [
                (a, -1.0),
                (b, 1.0),
                (a + 1, -1.0),
                (b + 1, 1.0),
                (a + 2, -1.0),
                (b + 2, 1.0),
                (f, 1.0),
                (f + 1, 1.0),
                (f + 2, 1.0),
            ];
            scatter6(&jet, &map, &[2, 2, 2, 1, 1, 1], g, h);
        }
        let bend_map = |ja: Option<usize>, jb: Option<usize>| -> ([(usize, f64); 9], [usize; 6]) {
            let mut map = [(0usize, 0.0f64); 9];
            let mut nloc = [0usize; 6];
            let mut m = 0;
            for (k, nl) in nloc.iter_mut().enumerate() {
                let j = if k < 3 { ja } else { jb };
                if let Some(j) = j {
                    map[m] = (6 * j + 3 + k % 3, 1.0);
                    m += 1;
                    *nl = 1;
                }
            }
            (map, nloc)
        };
        for j in 1..n {
            let c = qmul(qconj(self.q[j - 1]), self.q[j]);
            let jet = bend_energy(phi_a, phi_b, c, self.l0, s);
            let (map, nloc) = bend_map(Some(j - 1), Some(j));
            scatter6(&jet, &map, &nloc, g, h);
        }
        {
            let c = qmul(qconj(self.clamp_a.rotation), self.q[0]);
            let jet = bend_energy(zero3, phi_b, c, 0.5 * self.l0, s);
            let (map, nloc) = bend_map(None, Some(0));
            scatter6(&jet, &map, &nloc, g, h);
        }
        if let Some(b) = self.clamp_b {
            let c = qmul(qconj(self.q[n - 1]), b.rotation);
            let jet = bend_energy(phi_a, zero3, c, 0.5 * self.l0, s);
            let (map, nloc) = bend_map(Some(n - 1), None);
            scatter6(&jet, &map, &nloc, g, h);
        }
        let gv = self.params.gravity;
        for i in 0..=n {
            for k in 0..3 {
                g[6 * i + k] -= self.mass[i] * gv[k];
            }
        }
        for k in 0..3 {
            g[6 * n + k] -= self.tip_force[k];
        }
    }

    fn is_fixed(&self, i: usize) -> bool {
        let n = self.segments();
        i < 3 || (self.clamp_b.is_some() && i >= 6 * n)
    }

    fn residual_scale(&self, i: usize) -> f64 {
        if i % 6 < 3 {
            1.0
        } else {
            1.0 / self.l0
        }
    }

    fn step_cap(&self, p: &[f64]) -> f64 {
        let mut mx_x: f64 = 0.0;
        let mut mx_r: f64 = 0.0;
        for (i, v) in p.iter().enumerate() {
            if i % 6 < 3 {
                mx_x = mx_x.max(v.abs());
            } else {
                mx_r = mx_r.max(v.abs());
            }
        }
        let cx = if mx_x > 0.05 { 0.05 / mx_x } else { 1.0 };
        let cr = if mx_r > 0.5 { 0.5 / mx_r } else { 1.0 };
        cx.min(cr)
    }

    fn commit(&mut self, u: &[f64]) {
        let n = self.segments();
        for i in 0..=n {
            for k in 0..3 {
                self.x[i][k] += u[6 * i + k];
            }
        }
        for j in 0..n {
            let p = [
                1.0,
                0.5 * u[6 * j + 3],
                0.5 * u[6 * j + 4],
                0.5 * u[6 * j + 5],
            ];
            self.q[j] = qnormalize(qmul(self.q[j], p));
        }
    }
}
