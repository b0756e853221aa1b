//! The foam sheet: a triangulated mass-spring membrane (stretch and shear springs)
//! with the isometric quadratic bending energy of Bergou et al. (2006) / Wardetzky
//! et al. (2007), gravity, and two grippers holding opposite edges or opposite
//! corners. Equilibria by the damped Newton solver.
//!
//! Driving motions of the nine classes (sheet in the x–y plane, `x` along the long side):
//! * **Plane** — short edges gripped, pulled taut (slight tension), tiny tilts.
//! * **Blend #1 Pos./Neg.** — short edges gripped and pushed together (8–35 % of the
//!   length); the jaws tilt up (Pos.) or down (Neg.) so the sheet bends about the
//!   y axis upward or downward.
//! * **Blend #2 Pos./Neg.** — the same with the long edges: bending about the x axis.
//! * **Fold #1 Pos./Neg.** — the two corners off diagonal #1 (from (−a/2, −b/2) to
//!   (a/2, b/2)) are gripped and each rotated about that diagonal by half the fold
//!   angle, lifting them (Pos., a valley fold opening upwards) or lowering them
//!   (Neg., a ridge), and drawn slightly towards the diagonal for slack.
//! * **Fold #2 Pos./Neg.** — the same about diagonal #2 (from (−a/2, b/2) to (a/2, −b/2)).

use crate::banded::BandedSym;
use crate::camera::{capture, CameraConfig, CameraPose, Jaw};
use crate::geom::{self, qaxis, qrot, Quat};
use crate::newton::{minimize, NewtonOptions, NewtonResult, Problem};
use crate::walk;
use crate::{seed_for, GenerationReport, SimError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Names of the sheet classes; the index is the label (Table I order).
pub const SHEET_CLASSES: [&str; 9] = [
    "Plane",
    "Blend #1 Pos.",
    "Blend #1 Neg.",
    "Blend #2 Pos.",
    "Blend #2 Neg.",
    "Fold #1 Pos.",
    "Fold #1 Neg.",
    "Fold #2 Pos.",
    "Fold #2 Neg.",
];

const DEG: f64 = PI / 180.0;

/// Where the two grippers hold the sheet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GripKind {
    /// The two short edges (x = ±a/2).
    ShortEdges,
    /// The two long edges (y = ±b/2).
    LongEdges,
    /// Corners (−a/2, b/2) and (a/2, −b/2), off diagonal #1.
    CornersOffDiagonal1,
    /// Corners (−a/2, −b/2) and (a/2, b/2), off diagonal #2.
    CornersOffDiagonal2,
}

/// The state of the two grippers (angles in radians).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SheetGrip {
    /// Which edges or corners are held.
    pub kind: GripKind,
    /// Edges: fraction by which they are pushed together (negative: pulled apart).
    pub compression: f64,
    /// Edges: symmetric jaw tilt, positive lifting the sheet where it leaves the jaws.
    pub tilt: f64,
    /// Corners: fold angle (each corner turns by half of it about the diagonal); the
    /// sign sets the sense (positive lifts the corners).
    pub fold: f64,
    /// Corners: fraction by which the corners are drawn towards the diagonal.
    pub pull: f64,
}

impl SheetGrip {
    fn neutral(kind: GripKind) -> Self {
        Self {
            kind,
            compression: 0.0,
            tilt: 0.0,
            fold: 0.0,
            pull: 0.0,
        }
    }
    fn lerp(&self, o: &SheetGrip, t: f64) -> SheetGrip {
        SheetGrip {
            kind: self.kind,
            compression: self.compression + t * (o.compression - self.compression),
            tilt: self.tilt + t * (o.tilt - self.tilt),
            fold: self.fold + t * (o.fold - self.fold),
            pull: self.pull + t * (o.pull - self.pull),
        }
    }
    fn steps_to(&self, o: &SheetGrip) -> usize {
        let s = ((o.compression - self.compression).abs() / 0.02)
            .max((o.tilt - self.tilt).abs() / (3.0 * DEG))
            .max((o.fold - self.fold).abs() / (6.0 * DEG))
            .max((o.pull - self.pull).abs() / 0.02);
        (s.ceil() as usize).max(1)
    }
}

/// A box of gripper states for one class.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SheetRegion {
    /// Grip.
    pub kind: GripKind,
    /// Compression range.
    pub compression: [f64; 2],
    /// Tilt range (rad).
    pub tilt: [f64; 2],
    /// Fold angle range (rad).
    pub fold: [f64; 2],
    /// Pull range.
    pub pull: [f64; 2],
}

impl SheetRegion {
    fn lo(&self) -> [f64; 4] {
        [
            self.compression[0],
            self.tilt[0],
            self.fold[0],
            self.pull[0],
        ]
    }
    fn hi(&self) -> [f64; 4] {
        [
            self.compression[1],
            self.tilt[1],
            self.fold[1],
            self.pull[1],
        ]
    }
    fn make(&self, v: [f64; 4]) -> SheetGrip {
        SheetGrip {
            kind: self.kind,
            compression: v[0],
            tilt: v[1],
            fold: v[2],
            pull: v[3],
        }
    }
    fn sample(&self, rng: &mut ChaCha8Rng) -> SheetGrip {
        self.make(walk::uniform(&self.lo(), &self.hi(), rng))
    }
    fn walk(&self, s: &SheetGrip, step: f64, rng: &mut ChaCha8Rng) -> SheetGrip {
        let cur = [s.compression, s.tilt, s.fold, s.pull];
        self.make(walk::reflected_step(
            &cur,
            &self.lo(),
            &self.hi(),
            step,
            rng,
        ))
    }
}

/// Default class boxes, in [`SHEET_CLASSES`] order.
pub fn default_sheet_regions() -> Vec<SheetRegion> {
    let edge = |kind, c: [f64; 2], t: [f64; 2]| SheetRegion {
        kind,
        compression: c,
        tilt: [t[0] * DEG, t[1] * DEG],
        fold: [0.0, 0.0],
        pull: [0.0, 0.0],
    };
    let fold = |kind, f: [f64; 2]| SheetRegion {
        kind,
        compression: [0.0, 0.0],
        tilt: [0.0, 0.0],
        fold: [f[0] * DEG, f[1] * DEG],
        pull: [0.03, 0.15],
    };
    use GripKind::*;
    vec![
        edge(ShortEdges, [-0.004, 0.0], [-1.5, 1.5]),
        edge(ShortEdges, [0.08, 0.35], [5.0, 15.0]),
        edge(ShortEdges, [0.08, 0.35], [-15.0, -5.0]),
        edge(LongEdges, [0.08, 0.35], [5.0, 15.0]),
        edge(LongEdges, [0.08, 0.35], [-15.0, -5.0]),
        fold(CornersOffDiagonal1, [40.0, 110.0]),
        fold(CornersOffDiagonal1, [-110.0, -40.0]),
        fold(CornersOffDiagonal2, [40.0, 110.0]),
        fold(CornersOffDiagonal2, [-110.0, -40.0]),
    ]
}

/// The frame of the exported clouds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CloudFrame {
    /// The depth camera's frame (x right, y down in the image, z along the view),
    /// as a depth sensor delivers it; every frame has its own camera pose, so the
    /// sheet has a rigid pose per frame.
    #[default]
    Camera,
    /// The rig frame (sheet centred at the origin, z up).
    World,
}

/// A point of the rig frame in the camera frame of `pose`.
pub fn to_camera(pose: &CameraPose, p: [f64; 3]) -> [f64; 3] {
    let d = geom::sub(p, pose.center);
    [
        geom::dot(d, pose.x_axis),
        geom::dot(d, pose.y_axis),
        geom::dot(d, pose.z_axis),
    ]
}

/// Settings of the sheet data set.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct SheetConfig {
    /// Size (m): long side along x, short side along y.
    pub size: [f64; 2],
    /// Grid nodes along x and y.
    pub nodes: [usize; 2],
    /// Thickness (m) (bending stiffness, mass, self-contact distance).
    pub thickness: f64,
    /// Young's modulus (Pa).
    pub youngs_modulus: f64,
    /// Poisson ratio (bending stiffness D = E t³ / 12(1 − ν²)).
    pub poisson_ratio: f64,
    /// Density (kg/m³).
    pub density: f64,
    /// Gravity (m/s²).
    pub gravity: [f64; 3],
    /// Frames per class, in [`SHEET_CLASSES`] order.
    pub counts: Vec<usize>,
    /// Frames per continuation chain.
    pub frames_per_chain: usize,
    /// Random-walk step between consecutive frames of a chain (fraction of each range).
    pub walk_step: f64,
    /// Gripper-state box of each class.
    pub regions: Vec<SheetRegion>,
    /// Depth camera.
    pub camera: CameraConfig,
    /// The frame the clouds are given in.
    pub cloud_frame: CloudFrame,
    /// Equilibrium solver.
    pub newton: NewtonOptions,
    /// Redraws in a row after which a chain restarts from the flat sheet.
    pub max_redraws: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for SheetConfig {
    /// A 0.3 m × 0.2 m × 10 mm foam sheet (E = 0.5 MPa, ν = 0.3, 35 kg/m³) on a 19 × 13
    /// grid, 250 frames per class.
    fn default() -> Self {
        Self {
            size: [0.3, 0.2],
            nodes: [19, 13],
            thickness: 0.01,
            youngs_modulus: 0.5e6,
            poisson_ratio: 0.3,
            density: 35.0,
            gravity: [0.0, 0.0, -9.81],
            counts: vec![250; 9],
            frames_per_chain: 25,
            walk_step: 0.12,
            regions: default_sheet_regions(),
            camera: CameraConfig::default(),
            cloud_frame: CloudFrame::Camera,
            newton: NewtonOptions {
                tol: 1e-5,
                max_iter: 60,
                record_energy: false,
            },
            max_redraws: 30,
            seed: 3,
        }
    }
}

impl SheetConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        let e = |m: String| Err(SimError::Config(m));
        if !(self.size[0] > 0.0 && self.size[1] > 0.0) {
            return e(format!("sheet.size must be positive, got {:?}", self.size));
        }
        if self.nodes[0] < 5 || self.nodes[1] < 5 {
            return e(format!(
                "sheet.nodes must be at least 5 × 5, got {:?}",
                self.nodes
            ));
        }
        if !(self.thickness > 0.0 && self.youngs_modulus > 0.0 && self.density >= 0.0) {
            return e(
                "sheet.thickness and youngs_modulus must be positive, density non-negative".into(),
            );
        }
        if !(self.poisson_ratio > -1.0 && self.poisson_ratio < 0.5) {
            return e(format!(
                "sheet.poisson_ratio must lie in (-1, 0.5), got {}",
                self.poisson_ratio
            ));
        }
        if self.counts.len() != SHEET_CLASSES.len() || self.regions.len() != SHEET_CLASSES.len() {
            return e(format!(
                "sheet.counts and sheet.regions need {} entries, got {} and {}",
                SHEET_CLASSES.len(),
                self.counts.len(),
                self.regions.len()
            ));
        }
        if self.frames_per_chain == 0 {
            return e("sheet.frames_per_chain must be positive".into());
        }
        let hx = self.size[0] / (self.nodes[0] - 1) as f64;
        let hy = self.size[1] / (self.nodes[1] - 1) as f64;
        let w = StripWidths::new(hx, hy, self.poisson_ratio);
        if !(w.x > 0.0 && w.y > 0.0) {
            return e(format!(
                "sheet cells of {:.1} mm × {:.1} mm are too elongated for the membrane springs (aspect at most about 1.7); change sheet.nodes {:?}",
                hx * 1e3,
                hy * 1e3,
                self.nodes
            ));
        }
        for (k, r) in self.regions.iter().enumerate() {
            if (0..4).any(|i| !(r.lo()[i] <= r.hi()[i])) {
                return e(format!(
                    "sheet.regions[{k}] ({}) has a low bound above its high bound",
                    SHEET_CLASSES[k]
                ));
            }
        }
        self.camera.validate()
    }
}

/// Strip widths (m) of the membrane springs: a spring of rest length `l` and strip
/// width `w` has axial stiffness `E t w / l`, so the whole spring set is a
/// discretised plate of membrane stiffness `E t` per unit width.
///
/// Each grid cell `hx × hy` carries an x spring (its share: half of the springs
/// above and below), a y spring and both diagonals (length `l_d`, direction
/// cosines `c = hx²/l_d²`, `s = hy²/l_d²`). Under a uniform strain the cell
/// stores `½ E t [w_x hx ε_xx² + w_y hy ε_yy² + w_d l_d (2 (c ε_xx + s ε_yy)² + 8 c s ε_xy²)]`.
/// The widths are chosen so that this is the plane-stress energy with shear
/// modulus `G = E / 2(1 + ν)` and uniaxial moduli `E` along x and y:
/// `w_d = A / (4 (1 + ν) l_d c s)`, and with `m = 1 / 2(1 + ν)`,
/// `X = (1 + √(1 + 4 m²)) / 2`: `w_x = (X − m c/s) hy`, `w_y = (X − m s/c) hx`.
/// Springs on the boundary rows/columns get half the axis width. (A spring
/// network obeys the Cauchy relation, so its Poisson ratio is `m / X` (0.34 for
/// ν = 0.3 on square cells), not ν.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StripWidths {
    /// Interior x springs (m).
    pub x: f64,
    /// Interior y springs (m).
    pub y: f64,
    /// Diagonal springs (m).
    pub diagonal: f64,
    /// The network's Poisson ratio under uniaxial stress.
    pub poisson: f64,
}

impl StripWidths {
    /// The widths for cells `hx × hy` and a target Poisson ratio `nu` (which sets
    /// the shear modulus). Negative axis widths (cells more elongated than about
    /// 1.7 : 1) are refused by [`SheetConfig::validate`].
    pub fn new(hx: f64, hy: f64, nu: f64) -> Self {
        let ld2 = hx * hx + hy * hy;
        let (c, s) = (hx * hx / ld2, hy * hy / ld2);
        let m = 1.0 / (2.0 * (1.0 + nu));
        let big_x = 0.5 * (1.0 + (1.0 + 4.0 * m * m).sqrt());
        let area = hx * hy;
        Self {
            x: (big_x - m * c / s) * hy,
            y: (big_x - m * s / c) * hx,
            diagonal: area / (4.0 * (1.0 + nu) * ld2.sqrt() * c * s),
            poisson: m / big_x,
        }
    }

    /// The width of the spring between grid nodes `(i, j)` and `(k, l)` of a
    /// `[nx, ny]` grid.
    pub fn of_edge(&self, a: (usize, usize), b: (usize, usize), grid: [usize; 2]) -> f64 {
        let [nx, ny] = grid;
        if a.1 == b.1 {
            let edge = a.1 == 0 || a.1 == ny - 1;
            self.x * if edge { 0.5 } else { 1.0 }
        } else if a.0 == b.0 {
            let edge = a.0 == 0 || a.0 == nx - 1;
            self.y * if edge { 0.5 } else { 1.0 }
        } else {
            self.diagonal
        }
    }
}

/// The sheet model and its state.
#[derive(Clone, Debug)]
pub struct Sheet {
    nx: usize,
    ny: usize,
    /// Rest positions.
    pub rest: Vec<[f64; 3]>,
    /// Current positions.
    pub x: Vec<[f64; 3]>,
    /// Triangles.
    pub faces: Vec<[usize; 3]>,
    springs: Vec<(usize, usize, f64, f64)>, // i, j, rest length, stiffness
    bend: BandedSym,                        // per-node scalar bending matrix ⊗ I3 at DOF level
    mass: Vec<f64>,
    gravity: [f64; 3],
    fixed: Vec<bool>,
    thickness: f64,
    spacing: f64,
    /// Current grip.
    pub grip: SheetGrip,
    size: [f64; 2],
}

/// Bergou et al.'s per-edge bending stencil for edge (x0, x1) with opposite vertices
/// x2 (triangle 0) and x3 (triangle 1): weights `K` and the combined area.
fn bend_stencil(p: [[f64; 3]; 4]) -> ([f64; 4], f64) {
    let cot = |a: [f64; 3], b: [f64; 3]| {
        let c = geom::dot(a, b);
        let s = geom::norm(geom::cross(a, b));
        c / s
    };
    let e0 = geom::sub(p[1], p[0]);
    let e1 = geom::sub(p[2], p[0]);
    let e2 = geom::sub(p[3], p[0]);
    let e3 = geom::sub(p[2], p[1]);
    let e4 = geom::sub(p[3], p[1]);
    let c01 = cot(e0, e1);
    let c02 = cot(e0, e2);
    let c03 = cot(geom::scale(e0, -1.0), e3);
    let c04 = cot(geom::scale(e0, -1.0), e4);
    let k = [c03 + c04, c01 + c02, -c01 - c03, -c02 - c04];
    let a0 = 0.5 * geom::norm(geom::cross(e0, e1));
    let a1 = 0.5 * geom::norm(geom::cross(e0, e2));
    (k, a0 + a1)
}

/// The triangles of an `nx × ny` node grid (two per cell, diagonals alternating
/// in a checkerboard) and each cell's other diagonal (a shear spring).
fn grid_triangles(nx: usize, ny: usize) -> (Vec<[usize; 3]>, Vec<(usize, usize)>) {
    let id = |i: usize, j: usize| i * ny + j;
    let mut faces = Vec::new();
    let mut shear = Vec::new();
    for i in 0..nx - 1 {
        for j in 0..ny - 1 {
            let (v00, v10, v01, v11) = (id(i, j), id(i + 1, j), id(i, j + 1), id(i + 1, j + 1));
            if (i + j) % 2 == 0 {
                faces.push([v00, v10, v11]);
                faces.push([v00, v11, v01]);
                shear.push((v10, v01));
            } else {
                faces.push([v00, v10, v01]);
                faces.push([v10, v11, v01]);
                shear.push((v00, v11));
            }
        }
    }
    (faces, shear)
}

/// Each mesh edge `(lower, higher node)` with the triangles it borders.
type EdgeTriangles = std::collections::BTreeMap<(usize, usize), Vec<usize>>;

fn edge_triangles(faces: &[[usize; 3]]) -> EdgeTriangles {
    let mut edge_tris = EdgeTriangles::new();
    for (f, t) in faces.iter().enumerate() {
        for k in 0..3 {
            let (u, v) = (t[k], t[(k + 1) % 3]);
            edge_tris.entry((u.min(v), u.max(v))).or_default().push(f);
        }
    }
    edge_tris
}

/// The constant bending Hessian.
///
/// Bending: D/2 Σ_e |Σ K_i x_i|² / A_e  (Hessian D Σ_e K Kᵀ / A_e ⊗ I3), A_e the
/// area of the edge's two triangles. With this weight a cylinder of radius R
/// gets D/(2R²) per unit area as the mesh is refined (tested).
fn bending_hessian(
    cfg: &SheetConfig,
    [nx, ny]: [usize; 2],
    rest: &[[f64; 3]],
    faces: &[[usize; 3]],
    edge_tris: &EdgeTriangles,
) -> BandedSym {
    let d = cfg.youngs_modulus * cfg.thickness.powi(3)
        / (12.0 * (1.0 - cfg.poisson_ratio * cfg.poisson_ratio));
    let ndof = 3 * nx * ny;
    let bw = 3 * (2 * ny + 1) + 2;
    let mut bend = BandedSym::zeros(ndof, bw);
    for (&(u, v), tris) in edge_tris {
        if tris.len() != 2 {
            continue;
        }
        let opp = |f: usize| {
            faces[f]
                .iter()
                .copied()
                .find(|&w| w != u && w != v)
                .expect("triangle vertex")
        };
        let verts = [u, v, opp(tris[0]), opp(tris[1])];
        let (k, area) = bend_stencil([
            rest[verts[0]],
            rest[verts[1]],
            rest[verts[2]],
            rest[verts[3]],
        ]);
        let w = d / area;
        for r in 0..4 {
            for c in 0..4 {
                let (gi, gj) = (verts[r], verts[c]);
                if gi >= gj {
                    for dim in 0..3 {
                        bend.add_lower(3 * gi + dim, 3 * gj + dim, w * k[r] * k[c]);
                    }
                }
            }
        }
    }
    bend
}

impl Sheet {
    /// A flat sheet in the plane z = 0 centred at the origin.
    pub fn new(cfg: &SheetConfig) -> Self {
        let [nx, ny] = cfg.nodes;
        let [a, b] = cfg.size;
        let (hx, hy) = (a / (nx - 1) as f64, b / (ny - 1) as f64);
        let rest: Vec<[f64; 3]> = (0..nx)
            .flat_map(|i| {
                (0..ny).map(move |j| [-0.5 * a + i as f64 * hx, -0.5 * b + j as f64 * hy, 0.0])
            })
            .collect();
        let (faces, shear) = grid_triangles(nx, ny);
        let strips = StripWidths::new(hx, hy, cfg.poisson_ratio);
        let et = cfg.youngs_modulus * cfg.thickness;
        let mut springs = Vec::new();
        let edge_tris = edge_triangles(&faces);
        for &(u, v) in edge_tris.keys().chain(shear.iter()) {
            let w = strips.of_edge((u / ny, u % ny), (v / ny, v % ny), [nx, ny]);
            springs.push((u, v, geom::dist(rest[u], rest[v]), et * w));
        }
        let bend = bending_hessian(cfg, [nx, ny], &rest, &faces, &edge_tris);
        let mut mass = vec![0.0; nx * ny];
        for t in &faces {
            let ar = 0.5
                * geom::norm(geom::cross(
                    geom::sub(rest[t[1]], rest[t[0]]),
                    geom::sub(rest[t[2]], rest[t[0]]),
                ));
            for &v in t {
                mass[v] += cfg.density * cfg.thickness * ar / 3.0;
            }
        }
        Self {
            nx,
            ny,
            x: rest.clone(),
            rest,
            faces,
            springs,
            bend,
            mass,
            gravity: cfg.gravity,
            fixed: vec![false; nx * ny],
            thickness: cfg.thickness,
            spacing: hx.min(hy),
            grip: SheetGrip::neutral(GripKind::ShortEdges),
            size: cfg.size,
        }
    }

    /// Grid size `[nx, ny]`; node `(i, j)` has index `i * ny + j`.
    pub fn grid(&self) -> [usize; 2] {
        [self.nx, self.ny]
    }

    /// The two jaws of a grip: held nodes, the jaw origin at rest and the jaw pose.
    pub fn jaws(&self, g: &SheetGrip) -> [Jaw; 2] {
        match g.kind {
            GripKind::ShortEdges | GripKind::LongEdges => self.edge_jaws(g),
            GripKind::CornersOffDiagonal1 | GripKind::CornersOffDiagonal2 => self.corner_jaws(g),
        }
    }

    /// The nodes `(i, j)` for `i` in `is`, `j` in `js`.
    fn block(&self, is: &[usize], js: &[usize]) -> Vec<usize> {
        let ny = self.ny;
        is.iter()
            .flat_map(|&i| js.iter().map(move |&j| i * ny + j))
            .collect()
    }

    /// A jaw holding `nodes`, its extent measured from `origin` at rest.
    fn jaw(&self, nodes: Vec<usize>, origin: [f64; 3], position: [f64; 3], rotation: Quat) -> Jaw {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &v in &nodes {
            let d = geom::sub(self.rest[v], origin);
            for k in 0..3 {
                lo[k] = lo[k].min(d[k]);
                hi[k] = hi[k].max(d[k]);
            }
        }
        Jaw {
            nodes,
            origin,
            position,
            rotation,
            extent: [lo, hi],
        }
    }

    /// Jaws along two opposite edges (the short or the long ones).
    fn edge_jaws(&self, g: &SheetGrip) -> [Jaw; 2] {
        let (nx, ny) = (self.nx, self.ny);
        let [a, b] = self.size;
        let all_j: Vec<usize> = (0..ny).collect();
        let all_i: Vec<usize> = (0..nx).collect();
        let short = g.kind == GripKind::ShortEdges;
        let half = if short { 0.5 * a } else { 0.5 * b };
        let (axis, dir) = if short {
            ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
        } else {
            ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        };
        // jaw A at -half along dir, tilting so the sheet rises towards the middle
        let sa = if short { -1.0 } else { 1.0 };
        let ra = qaxis(axis, sa * g.tilt);
        let rb = qaxis(axis, -sa * g.tilt);
        let o_a = geom::scale(dir, -half);
        let o_b = geom::scale(dir, half);
        let p_a = geom::scale(dir, -half * (1.0 - g.compression));
        let p_b = geom::scale(dir, half * (1.0 - g.compression));
        let (na, nb) = if short {
            (
                self.block(&[0, 1], &all_j),
                self.block(&[nx - 2, nx - 1], &all_j),
            )
        } else {
            (
                self.block(&all_i, &[0, 1]),
                self.block(&all_i, &[ny - 2, ny - 1]),
            )
        };
        [self.jaw(na, o_a, p_a, ra), self.jaw(nb, o_b, p_b, rb)]
    }

    /// Jaws at two opposite corners (off either diagonal).
    fn corner_jaws(&self, g: &SheetGrip) -> [Jaw; 2] {
        let (nx, ny) = (self.nx, self.ny);
        let [a, b] = self.size;
        let d1 = g.kind == GripKind::CornersOffDiagonal1;
        let u = {
            let v = if d1 { [a, b, 0.0] } else { [a, -b, 0.0] };
            geom::scale(v, 1.0 / geom::norm(v))
        };
        let corners = if d1 {
            [(0usize, ny - 1), (nx - 1, 0usize)]
        } else {
            [(0, 0), (nx - 1, ny - 1)]
        };
        corners.map(|(ci, cj)| {
            let is = if ci == 0 { [0, 1] } else { [nx - 2, nx - 1] };
            let js = if cj == 0 { [0, 1] } else { [ny - 2, ny - 1] };
            let origin = self.rest[ci * ny + cj];
            let side = geom::cross(u, origin)[2].signum();
            let rot = qaxis(u, 0.5 * g.fold * side);
            let par = geom::scale(u, geom::dot(u, origin));
            let perp = geom::sub(origin, par);
            let pulled = geom::add(par, geom::scale(perp, 1.0 - g.pull));
            self.jaw(self.block(&is, &js), origin, qrot(rot, pulled), rot)
        })
    }

    /// Holds the sheet in `g`: clamps the jaw nodes at their gripped positions and
    /// moves the free nodes by a smooth predictor (their rest offset transported by
    /// the nearer jaw's motion, blended across the sheet).
    pub fn set_grip(&mut self, g: &SheetGrip) {
        let old = self.jaws(&self.grip);
        let new = self.jaws(g);
        let kind_changed = g.kind != self.grip.kind;
        self.fixed.iter_mut().for_each(|f| *f = false);
        if !kind_changed {
            // predictor: blend of the two jaws' rigid increments, weighted by distance
            let inc = |jo: &Jaw, jn: &Jaw, p: [f64; 3]| -> [f64; 3] {
                let rel = geom::sub(p, jo.position);
                let back = qrot(geom::qconj(jo.rotation), rel);
                geom::sub(geom::add(jn.position, qrot(jn.rotation, back)), p)
            };
            for v in 0..self.x.len() {
                let da = geom::dist(self.rest[v], old[0].origin);
                let db = geom::dist(self.rest[v], old[1].origin);
                let w = da / (da + db + 1e-12);
                let ia = inc(&old[0], &new[0], self.x[v]);
                let ib = inc(&old[1], &new[1], self.x[v]);
                self.x[v] = geom::add(
                    self.x[v],
                    geom::add(geom::scale(ia, 1.0 - w), geom::scale(ib, w)),
                );
            }
        }
        for jaw in &new {
            for &v in &jaw.nodes {
                self.x[v] = jaw.hold(self.rest[v]);
                self.fixed[v] = true;
            }
        }
        self.grip = *g;
    }

    /// Smallest distance between two nodes more than three grid spacings apart at
    /// rest (the self-contact check: it must exceed the thickness).
    pub fn min_self_distance(&self) -> f64 {
        let r = 3.0 * self.spacing;
        let mut best = f64::INFINITY;
        for i in 0..self.x.len() {
            for j in i + 1..self.x.len() {
                if geom::dist(self.rest[i], self.rest[j]) > r {
                    best = best.min(geom::dist(self.x[i], self.x[j]));
                }
            }
        }
        best
    }

    /// Bending energy of the current state (J).
    pub fn bending_energy(&self) -> f64 {
        let flat: Vec<f64> = self.x.iter().flat_map(|p| p.iter().copied()).collect();
        let y = self.bend.mul_vec(&flat);
        0.5 * flat.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>()
    }

    /// Gradient and Hessian; `psd` projects each spring's Hessian onto the positive
    /// semi-definite cone (the Newton matrix), otherwise exact.
    fn assemble_with(&self, g: &mut [f64], h: &mut BandedSym, psd: bool) {
        *h = self.bend.clone();
        let xs: Vec<f64> = self.x.iter().flat_map(|p| p.iter().copied()).collect();
        let y = self.bend.mul_vec(&xs);
        g.copy_from_slice(&y);
        for &(i, j, l0, k) in &self.springs {
            let d = geom::sub(self.x[j], self.x[i]);
            let l = geom::norm(d);
            let n = geom::scale(d, 1.0 / l);
            let kk = k / l0;
            let f = kk * (l - l0);
            for a in 0..3 {
                g[3 * j + a] += f * n[a];
                g[3 * i + a] -= f * n[a];
            }
            // K = kk [ n nᵀ + (1 - l0/l)(I - n nᵀ) ]
            // the transverse term is dropped under compression in the Newton
            // (projected, positive semi-definite) Hessian
            let c = if psd {
                (1.0 - l0 / l).max(0.0)
            } else {
                1.0 - l0 / l
            };
            let (hi, lo) = if i > j { (i, j) } else { (j, i) };
            for a in 0..3 {
                for b in 0..3 {
                    let kab = kk * (n[a] * n[b] + c * (f64::from(u8::from(a == b)) - n[a] * n[b]));
                    if a >= b {
                        h.add_lower(3 * i + a, 3 * i + b, kab);
                        h.add_lower(3 * j + a, 3 * j + b, kab);
                    }
                    h.add_lower(3 * hi + a, 3 * lo + b, -kab);
                }
            }
        }
        for v in 0..self.x.len() {
            for k in 0..3 {
                g[3 * v + k] -= self.mass[v] * self.gravity[k];
            }
        }
    }

    /// Node `(i, j)`'s index.
    pub fn node(&self, i: usize, j: usize) -> usize {
        i * self.ny + j
    }
}

impl Problem for Sheet {
    fn ndof(&self) -> usize {
        3 * self.x.len()
    }
    fn half_bandwidth(&self) -> usize {
        self.bend.bandwidth()
    }
    fn energy(&self, u: &[f64]) -> f64 {
        let xs: Vec<f64> = self
            .x
            .iter()
            .enumerate()
            .flat_map(|(v, p)| (0..3).map(move |k| p[k] + u[3 * v + k]))
            .collect();
        let at = |v: usize| [xs[3 * v], xs[3 * v + 1], xs[3 * v + 2]];
        let mut e = 0.0;
        for &(i, j, l0, k) in &self.springs {
            let l = geom::dist(at(i), at(j));
            e += 0.5 * k * (l - l0) * (l - l0) / l0;
        }
        let y = self.bend.mul_vec(&xs);
        e += 0.5 * xs.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>();
        for v in 0..self.x.len() {
            e -= self.mass[v] * geom::dot(self.gravity, at(v));
        }
        e
    }
    fn assemble(&self, g: &mut [f64], h: &mut BandedSym) {
        self.assemble_with(g, h, true);
    }
    fn assemble_exact(&self, g: &mut [f64], h: &mut BandedSym) {
        self.assemble_with(g, h, false);
    }
    fn approximate_hessian(&self) -> bool {
        true
    }
    fn is_fixed(&self, i: usize) -> bool {
        self.fixed[i / 3]
    }
    fn residual_scale(&self, _i: usize) -> f64 {
        1.0
    }
    fn step_cap(&self, p: &[f64]) -> f64 {
        let m = p.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if m > 0.03 {
            0.03 / m
        } else {
            1.0
        }
    }
    fn commit(&mut self, u: &[f64]) {
        for (v, p) in self.x.iter_mut().enumerate() {
            for k in 0..3 {
                p[k] += u[3 * v + k];
            }
        }
    }
}

/// Moves the grippers from `from` to `to` in sub-steps (halving a failing one up
/// to 4 times). `None` when it gives up.
pub fn continue_sheet(
    sheet: &mut Sheet,
    from: &SheetGrip,
    to: &SheetGrip,
    opt: &NewtonOptions,
) -> Option<(NewtonResult, usize)> {
    let n = from.steps_to(to);
    let (mut t0, mut dt, mut halvings, mut its) = (0.0, 1.0 / n as f64, 0, 0);
    let mut last = NewtonResult::default();
    while t0 < 1.0 - 1e-12 {
        let t1 = (t0 + dt).min(1.0);
        let backup = sheet.clone();
        sheet.set_grip(&from.lerp(to, t1));
        let r = minimize(sheet, opt);
        its += r.iterations;
        if r.converged {
            last = r;
            t0 = t1;
        } else {
            *sheet = backup;
            halvings += 1;
            if halvings > 4 {
                return None;
            }
            dt *= 0.5;
        }
    }
    Some((last, its))
}

/// Geometric test of a sheet's mode (see the module docs): plane within 1 cm of flat;
/// blends: the centre at least 2 cm above (Pos.) or below (Neg.) the jaws; folds: the
/// gripped corners at least 2 cm above (Pos.) or below (Neg.) the centre.
pub fn sheet_mode_matches(sheet: &Sheet, class: usize) -> bool {
    let [nx, ny] = sheet.grid();
    let c = sheet.x[sheet.node(nx / 2, ny / 2)][2];
    let jaws = sheet.jaws(&sheet.grip);
    let jz: f64 = jaws.iter().map(|j| j.position[2]).sum::<f64>() / 2.0;
    let zs = sheet.x.iter().map(|p| p[2]);
    let spread = zs.clone().fold(f64::NEG_INFINITY, f64::max) - zs.fold(f64::INFINITY, f64::min);
    match class {
        0 => spread < 0.01,
        1 | 3 => c - jz > 0.02,
        2 | 4 => c - jz < -0.02,
        5 | 7 => jz - c > 0.02,
        6 | 8 => jz - c < -0.02,
        _ => false,
    }
}

/// One depth frame of the sheet data set.
#[derive(Clone, Debug)]
struct SheetFrame {
    cloud: Vec<[f64; 3]>,
    mesh: Vec<[f64; 3]>,
    grip: SheetGrip,
    camera: CameraPose,
    ambiguous: bool,
}

/// The generated sheet data set (rig frame: sheet centred at the origin, z up;
/// the clouds in [`SheetConfig::cloud_frame`]).
#[derive(Clone, Debug)]
pub struct SheetSet {
    /// Depth-camera point clouds, one per frame (varying size).
    pub clouds: Vec<Vec<[f64; 3]>>,
    /// Chain of each frame (0, 1, …; one continuous manipulation).
    pub groups: Vec<usize>,
    /// True where the sheet does not show its class's mode
    /// ([`sheet_mode_matches`]); such frames are kept and counted.
    pub ambiguous: Vec<bool>,
    /// Class of each frame.
    pub labels: Vec<usize>,
    /// Class names ([`SHEET_CLASSES`]).
    pub classes: Vec<String>,
    /// Clean mesh node positions per frame.
    pub meshes: Vec<Vec<[f64; 3]>>,
    /// Triangles of the mesh.
    pub faces: Vec<[usize; 3]>,
    /// Gripper state per frame.
    pub grip: Vec<SheetGrip>,
    /// Camera pose per frame.
    pub cameras: Vec<CameraPose>,
    /// What the generator did.
    pub report: GenerationReport,
}

/// Whether a continuation `res` ending in `trial` gives a valid frame (counting
/// its Newton iterations into `rep`).
fn judge_sheet(
    res: &Option<(NewtonResult, usize)>,
    trial: &Sheet,
    rep: &mut GenerationReport,
) -> Result<(), crate::bar::Rejection> {
    use crate::bar::Rejection;
    match res {
        None => Err(Rejection::NotConverged),
        Some((r, it)) => {
            rep.newton_iterations += *it as u64;
            if !r.stable {
                Err(Rejection::Unstable)
            } else if trial.min_self_distance() <= trial.thickness {
                Err(Rejection::SelfContact)
            } else {
                Ok(())
            }
        }
    }
}

/// The frame of an accepted equilibrium `trial` held in `target` (solved with
/// result `r`): captured by a freshly drawn camera pose, recorded into `rep`.
fn accept_sheet(
    cfg: &SheetConfig,
    trial: &Sheet,
    target: SheetGrip,
    class: usize,
    r: &NewtonResult,
    rep: &mut GenerationReport,
    rng: &mut ChaCha8Rng,
) -> SheetFrame {
    rep.samples += 1;
    rep.max_residual = rep.max_residual.max(r.residual);
    rep.min_clearance = rep
        .min_clearance
        .min(trial.min_self_distance() / trial.thickness);
    let jaws = trial.jaws(&target);
    let shot = capture(
        &trial.x,
        &trial.faces,
        &jaws,
        cfg.camera.sample_pose(rng),
        &cfg.camera,
        trial.thickness,
        rng,
    );
    rep.camera_reframes += (shot.shots - 1) as u64;
    let cam = shot.pose;
    let cloud = match cfg.cloud_frame {
        CloudFrame::World => shot.cloud,
        CloudFrame::Camera => shot.cloud.iter().map(|&p| to_camera(&cam, p)).collect(),
    };
    let ambiguous = !sheet_mode_matches(trial, class);
    rep.ambiguous += u64::from(ambiguous);
    SheetFrame {
        cloud,
        mesh: trial.x.clone(),
        grip: target,
        camera: cam,
        ambiguous,
    }
}

fn run_sheet_chain(
    cfg: &SheetConfig,
    template: &Sheet,
    class: usize,
    n: usize,
    seed: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(Vec<SheetFrame>, GenerationReport), SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let region = cfg.regions[class];
    let mut rep = GenerationReport::new();
    let mut out = Vec::with_capacity(n);
    let mut sheet = template.clone();
    sheet.set_grip(&SheetGrip::neutral(region.kind));
    let flat = sheet.clone();
    let mut state = SheetGrip::neutral(region.kind);
    let (mut started, mut fails, mut restarts) = (false, 0usize, 0usize);
    while out.len() < n {
        rep.attempts += 1;
        let (target, mut trial, from) = if started {
            (
                region.walk(&state, cfg.walk_step, &mut rng),
                sheet.clone(),
                state,
            )
        } else {
            (
                region.sample(&mut rng),
                flat.clone(),
                SheetGrip::neutral(region.kind),
            )
        };
        let res = continue_sheet(&mut trial, &from, &target, &cfg.newton);
        let verdict = judge_sheet(&res, &trial, &mut rep);
        match verdict {
            Ok(()) => {
                let (r, _) = res.expect("checked");
                out.push(accept_sheet(
                    cfg, &trial, target, class, &r, &mut rep, &mut rng,
                ));
                sheet = trial;
                state = target;
                started = true;
                fails = 0;
                progress(1);
            }
            Err(why) => {
                crate::bar::count(&mut rep, why);
                fails += 1;
                if fails >= cfg.max_redraws {
                    started = false;
                    fails = 0;
                    restarts += 1;
                    rep.chain_restarts += 1;
                    if restarts > 20 {
                        return Err(SimError::Generation(format!("sheet class {} keeps failing (last reason {why:?}); check sheet.regions[{class}]", SHEET_CLASSES[class])));
                    }
                }
            }
        }
    }
    Ok((out, rep))
}

/// Generates the sheet data set: per class, chains of continuous manipulation in the
/// class's gripper box, each frame an equilibrium (residual, stability and
/// self-contact checked, else re-drawn and counted) rendered by the depth camera;
/// frames whose sheet does not show the class's mode are kept and counted as
/// ambiguous ([`SheetSet::ambiguous`]).
/// Chains run in parallel, seeded from `(seed, class, chain)`.
///
/// `progress` receives one increment per accepted frame.
///
/// # Errors
/// [`SimError::Config`] for bad settings, [`SimError::Generation`] when a class keeps failing.
pub fn generate_sheet(
    cfg: &SheetConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<SheetSet, SimError> {
    cfg.validate()?;
    let t0 = std::time::Instant::now();
    let template = Sheet::new(cfg);
    let mut jobs = Vec::new();
    for (class, &cnt) in cfg.counts.iter().enumerate() {
        for c in 0..cnt.div_ceil(cfg.frames_per_chain) {
            jobs.push((
                class,
                c,
                cfg.frames_per_chain.min(cnt - c * cfg.frames_per_chain),
            ));
        }
    }
    let results: Vec<_> = jobs
        .par_iter()
        .map(|&(class, c, n)| {
            run_sheet_chain(
                cfg,
                &template,
                class,
                n,
                seed_for(cfg.seed, &[3, class as u64, c as u64]),
                progress,
            )
        })
        .collect();
    let mut set = SheetSet {
        clouds: Vec::new(),
        groups: Vec::new(),
        ambiguous: Vec::new(),
        labels: Vec::new(),
        classes: SHEET_CLASSES.iter().map(|s| s.to_string()).collect(),
        meshes: Vec::new(),
        faces: template.faces.clone(),
        grip: Vec::new(),
        cameras: Vec::new(),
        report: GenerationReport::new(),
    };
    for (chain, (res, &(class, _, _))) in results.into_iter().zip(&jobs).enumerate() {
        let (frames, rep) = res?;
        set.report.merge(&rep);
        for f in frames {
            set.clouds.push(f.cloud);
            set.groups.push(chain);
            set.ambiguous.push(f.ambiguous);
            set.meshes.push(f.mesh);
            set.labels.push(class);
            set.grip.push(f.grip);
            set.cameras.push(f.camera);
        }
    }
    set.report.elapsed_s = t0.elapsed().as_secs_f64();
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniaxial stretch by `eps` along x: both short edges held at the affine
    /// uniaxial-stress positions (x stretched, y contracted by the network's
    /// Poisson ratio), the rest solved; returns the pull on the edge x = +a/2 (N)
    /// and the largest deviation of a node from the affine field (m).
    fn stretch(nodes: [usize; 2], eps: f64) -> (f64, f64, SheetConfig) {
        let cfg = SheetConfig {
            nodes,
            gravity: [0.0; 3],
            ..SheetConfig::default()
        };
        cfg.validate().unwrap();
        let mut sheet = Sheet::new(&cfg);
        let [nx, ny] = nodes;
        let [a, b] = cfg.size;
        let w = StripWidths::new(a / (nx - 1) as f64, b / (ny - 1) as f64, cfg.poisson_ratio);
        let affine = |r: [f64; 3]| [r[0] * (1.0 + eps), r[1] * (1.0 - w.poisson * eps), 0.0];
        for i in 0..nx {
            for j in 0..ny {
                let v = sheet.node(i, j);
                sheet.fixed[v] = i == 0 || i == nx - 1;
                // start the free nodes off the solution, so the solver does the work
                let r = sheet.rest[v];
                sheet.x[v] = if sheet.fixed[v] { affine(r) } else { r };
            }
        }
        let opt = NewtonOptions {
            tol: 1e-9,
            max_iter: 100,
            record_energy: false,
        };
        let r = minimize(&mut sheet, &opt);
        assert!(r.converged, "{r:?}");
        let mut g = vec![0.0; sheet.ndof()];
        let mut h = BandedSym::zeros(sheet.ndof(), sheet.half_bandwidth());
        sheet.assemble_with(&mut g, &mut h, false);
        let pull: f64 = (0..ny).map(|j| g[3 * sheet.node(nx - 1, j)]).sum();
        let dev = (0..nx * ny)
            .map(|v| geom::dist(sheet.x[v], affine(sheet.rest[v])))
            .fold(0.0, f64::max);
        (pull, dev, cfg)
    }

    /// Membrane stiffness: a uniaxial stretch ε of a sheet of width w pulls with
    /// E·t·w·ε, on any mesh (the springs carry their strip widths), and the
    /// strain field is uniform.
    #[test]
    fn uniaxial_stretch_pulls_with_e_t_w_eps() {
        let eps = 1e-4;
        for nodes in [[19, 13], [7, 5], [25, 13]] {
            let (pull, dev, cfg) = stretch(nodes, eps);
            let expect = cfg.youngs_modulus * cfg.thickness * cfg.size[1] * eps;
            eprintln!(
                "{nodes:?}: pull {pull:.6e} N, E t w eps {expect:.6e} N, {dev:.1e} m off affine"
            );
            assert!(
                ((pull - expect) / expect).abs() < 1e-3,
                "{nodes:?}: pull {pull} N vs E t w eps {expect} N"
            );
            assert!(dev < 1e-9, "{nodes:?}: strain not uniform, {dev} m off");
        }
    }

    /// Shear: the network's shear modulus is E / 2(1 + ν) (energy of a uniform
    /// simple shear γ, G t A γ² / 2).
    #[test]
    fn simple_shear_energy_matches_g() {
        let cfg = SheetConfig {
            gravity: [0.0; 3],
            ..SheetConfig::default()
        };
        let mut sheet = Sheet::new(&cfg);
        let gamma = 1e-4;
        for v in 0..sheet.x.len() {
            let r = sheet.rest[v];
            // pure shear ε_xy = γ/2 without rotation
            sheet.x[v] = [r[0] + 0.5 * gamma * r[1], r[1] + 0.5 * gamma * r[0], 0.0];
        }
        let e = sheet.energy(&vec![0.0; sheet.ndof()]);
        let g = cfg.youngs_modulus / (2.0 * (1.0 + cfg.poisson_ratio));
        let expect = 0.5 * g * cfg.thickness * cfg.size[0] * cfg.size[1] * gamma * gamma;
        assert!(
            ((e - expect) / expect).abs() < 1e-3,
            "energy {e} vs G t A γ²/2 {expect}"
        );
    }

    #[test]
    fn elongated_cells_are_refused() {
        let cfg = SheetConfig {
            nodes: [61, 7],
            ..SheetConfig::default()
        };
        let m = cfg.validate().unwrap_err().to_string();
        assert!(
            m.contains("too elongated") && m.contains("sheet.nodes"),
            "{m}"
        );
    }
}
