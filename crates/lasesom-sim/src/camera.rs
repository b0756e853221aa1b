//! A pinhole depth camera above the sheet: ray casting against the triangulated
//! sheet with a z-buffer (only the visible side), dropout at grazing incidence,
//! gripper jaws removed, Gaussian noise.
//!
//! The default intrinsics mimic an Azure Kinect NFOV depth image binned 4 × 4
//! (160 × 144 pixels, focal length ≈ 126 px); with the camera 0.52–0.60 m above the
//! sheet a flat 0.3 × 0.2 m sheet gives about 2,100–2,800 points after the jaws are
//! removed, fewer when it is bent (foreshortened) or held by the long edges (longer
//! jaws), more when folded corners rise towards the camera.
//!
//! [`capture`] frames the shot as an operator would: when a cloud falls outside
//! [`CameraConfig::point_range`] (default 1,500–3,000 points) the camera moves
//! along its viewing axis (closer for a small, foreshortened sheet, farther for
//! one that rises towards it) and takes the frame again, so the count still varies
//! with the view but stays in the range.

use crate::geom::{self, Quat};
use crate::SimError;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// A gripper jaw holding part of the sheet.
#[derive(Clone, Debug, PartialEq)]
pub struct Jaw {
    /// Held nodes.
    pub nodes: Vec<usize>,
    /// The jaw origin on the flat sheet at rest.
    pub origin: [f64; 3],
    /// The jaw origin now.
    pub position: [f64; 3],
    /// The jaw orientation now (relative to rest).
    pub rotation: Quat,
    /// Bounding box of the held nodes in jaw coordinates (`[low, high]`).
    pub extent: [[f64; 3]; 2],
}

impl Jaw {
    /// Where the jaw holds a point that was at `rest` on the flat sheet.
    pub fn hold(&self, rest: [f64; 3]) -> [f64; 3] {
        geom::add(
            self.position,
            geom::qrot(self.rotation, geom::sub(rest, self.origin)),
        )
    }

    /// Whether `p` lies in the jaw's box: the held region grown by `margin` in the
    /// sheet plane and by `depth` either side of it.
    pub fn contains(&self, p: [f64; 3], margin: f64, depth: f64) -> bool {
        let l = geom::qrot(geom::qconj(self.rotation), geom::sub(p, self.position));
        let [lo, hi] = self.extent;
        (0..2).all(|k| l[k] >= lo[k] - margin && l[k] <= hi[k] + margin) && l[2].abs() <= depth
    }
}

/// Depth camera settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct CameraConfig {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Focal length (px).
    pub focal_px: f64,
    /// Range of the camera height above the sheet centre (m).
    pub height_range: [f64; 2],
    /// Largest lateral offset of the camera per axis (m).
    pub lateral_jitter: f64,
    /// Largest offset of the aim point per axis (m).
    pub aim_jitter: f64,
    /// Pixels whose ray meets the surface more obliquely than this are dropped (rad).
    pub max_incidence: f64,
    /// Gaussian noise per coordinate (m).
    pub noise_std: f64,
    /// Margin around the held region removed with the jaws (m).
    pub jaw_margin: f64,
    /// Half-depth of the jaw boxes normal to the sheet (m).
    pub jaw_depth: f64,
    /// Wanted number of points per cloud `[low, high]`: [`capture`] re-frames the
    /// shot (moves the camera along its axis) when a cloud falls outside it;
    /// `None` keeps every first shot.
    pub point_range: Option<[usize; 2]>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 160,
            height: 144,
            focal_px: 126.0,
            height_range: [0.52, 0.60],
            lateral_jitter: 0.05,
            aim_jitter: 0.02,
            max_incidence: 80f64.to_radians(),
            noise_std: 0.0015,
            jaw_margin: 0.005,
            jaw_depth: 0.03,
            point_range: Some([1500, 3000]),
        }
    }
}

/// A camera pose: centre and orthonormal axes (`x` right, `y` down, `z` forward).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraPose {
    /// Optical centre (m).
    pub center: [f64; 3],
    /// Image x axis.
    pub x_axis: [f64; 3],
    /// Image y axis.
    pub y_axis: [f64; 3],
    /// Viewing direction.
    pub z_axis: [f64; 3],
}

impl CameraConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.width == 0 || self.height == 0 || !(self.focal_px > 0.0) {
            return Err(SimError::Config(
                "camera.width, height and focal_px must be positive".into(),
            ));
        }
        if !(self.height_range[0] > 0.0 && self.height_range[0] <= self.height_range[1]) {
            return Err(SimError::Config(format!(
                "camera.height_range must be positive and ordered, got {:?}",
                self.height_range
            )));
        }
        if !(self.noise_std >= 0.0
            && self.lateral_jitter >= 0.0
            && self.aim_jitter >= 0.0
            && self.jaw_margin >= 0.0
            && self.jaw_depth >= 0.0)
        {
            return Err(SimError::Config(
                "camera noise, jitters and jaw sizes must be non-negative".into(),
            ));
        }
        if let Some([lo, hi]) = self.point_range {
            if lo == 0 || lo >= hi {
                return Err(SimError::Config(format!(
                    "camera.point_range must be [low, high] with 0 < low < high, got [{lo}, {hi}]"
                )));
            }
        }
        Ok(())
    }

    /// A random camera above the origin looking down at a jittered aim point.
    pub fn sample_pose(&self, rng: &mut ChaCha8Rng) -> CameraPose {
        let j = |r: f64, rng: &mut ChaCha8Rng| {
            if r > 0.0 {
                rng.random_range(-r..=r)
            } else {
                0.0
            }
        };
        let h = if self.height_range[1] > self.height_range[0] {
            rng.random_range(self.height_range[0]..=self.height_range[1])
        } else {
            self.height_range[0]
        };
        let center = [j(self.lateral_jitter, rng), j(self.lateral_jitter, rng), h];
        let aim = [j(self.aim_jitter, rng), j(self.aim_jitter, rng), 0.0];
        let z = geom::sub(aim, center);
        let z = geom::scale(z, 1.0 / geom::norm(z));
        let x = geom::cross(z, [0.0, 1.0, 0.0]);
        let x = geom::scale(x, 1.0 / geom::norm(x));
        let y = geom::cross(z, x);
        CameraPose {
            center,
            x_axis: x,
            y_axis: y,
            z_axis: z,
        }
    }
}

/// Ray–triangle intersection (Möller–Trumbore): the ray parameter, if hit.
fn ray_triangle(o: [f64; 3], d: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<f64> {
    let e1 = geom::sub(b, a);
    let e2 = geom::sub(c, a);
    let p = geom::cross(d, e2);
    let det = geom::dot(e1, p);
    if det.abs() < 1e-14 {
        return None;
    }
    let inv = 1.0 / det;
    let s = geom::sub(o, a);
    let u = geom::dot(s, p) * inv;
    if !(-1e-12..=1.0 + 1e-12).contains(&u) {
        return None;
    }
    let q = geom::cross(s, e1);
    let v = geom::dot(d, q) * inv;
    if v < -1e-12 || u + v > 1.0 + 1e-12 {
        return None;
    }
    let t = geom::dot(e2, q) * inv;
    (t > 0.0).then_some(t)
}

/// Renders the visible side of a triangle mesh as a depth camera would and returns
/// the back-projected points in the world frame, without the jaw regions, with noise.
///
/// # Shapes
/// `x`: mesh nodes (`n × 3`); `faces`: triangles; the result is `m × 3`, `m` varying.
pub fn render_depth(
    x: &[[f64; 3]],
    faces: &[[usize; 3]],
    jaws: &[Jaw],
    cam: &CameraPose,
    cfg: &CameraConfig,
    thickness: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; 3]> {
    let (w, h) = (cfg.width, cfg.height);
    let pin = Pinhole {
        cam,
        cx: 0.5 * w as f64,
        cy: 0.5 * h as f64,
        f: cfg.focal_px,
    };
    let (depth, tri) = rasterise(x, faces, &pin, w, h);
    let noise = Normal::new(0.0, 1.0).expect("unit normal");
    let cos_max = cfg.max_incidence.cos();
    let mut out = Vec::new();
    for v in 0..h {
        for u in 0..w {
            let k = v * w + u;
            if tri[k] == usize::MAX {
                continue;
            }
            let d = pin.ray(u, v);
            let t = faces[tri[k]];
            let nrm = geom::cross(geom::sub(x[t[1]], x[t[0]]), geom::sub(x[t[2]], x[t[0]]));
            let cosi = geom::dot(nrm, d).abs() / geom::norm(nrm);
            if cosi < cos_max {
                continue;
            }
            let p = geom::add(cam.center, geom::scale(d, depth[k]));
            if jaws
                .iter()
                .any(|j| j.contains(p, cfg.jaw_margin, cfg.jaw_depth + 0.5 * thickness))
            {
                continue;
            }
            out.push(std::array::from_fn(|c| {
                p[c] + cfg.noise_std * noise.sample(rng)
            }));
        }
    }
    out
}

/// A pinhole camera: its pose, principal point `(cx, cy)` and focal length (px).
struct Pinhole<'a> {
    cam: &'a CameraPose,
    cx: f64,
    cy: f64,
    f: f64,
}

impl Pinhole<'_> {
    /// The image position of world point `p`, `None` behind the camera.
    #[inline]
    fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        let cam = self.cam;
        let r = geom::sub(p, cam.center);
        let z = geom::dot(r, cam.z_axis);
        (z > 1e-6).then(|| {
            (
                self.cx + self.f * geom::dot(r, cam.x_axis) / z,
                self.cy + self.f * geom::dot(r, cam.y_axis) / z,
            )
        })
    }

    /// The unit world direction of the ray through the centre of pixel `(u, v)`.
    #[inline]
    fn ray(&self, u: usize, v: usize) -> [f64; 3] {
        let cam = self.cam;
        let a = (u as f64 + 0.5 - self.cx) / self.f;
        let b = (v as f64 + 0.5 - self.cy) / self.f;
        let d = geom::add(
            geom::add(geom::scale(cam.x_axis, a), geom::scale(cam.y_axis, b)),
            cam.z_axis,
        );
        geom::scale(d, 1.0 / geom::norm(d))
    }
}

/// The depth buffer of a `w × h` image (ray distance of the nearest hit, `∞`
/// for none) and the triangle seen at each pixel (`usize::MAX` for none).
fn rasterise(
    x: &[[f64; 3]],
    faces: &[[usize; 3]],
    pin: &Pinhole,
    w: usize,
    h: usize,
) -> (Vec<f64>, Vec<usize>) {
    let mut depth = vec![f64::INFINITY; w * h];
    let mut tri = vec![usize::MAX; w * h];
    for (ti, t) in faces.iter().enumerate() {
        let (Some(p0), Some(p1), Some(p2)) = (
            pin.project(x[t[0]]),
            pin.project(x[t[1]]),
            pin.project(x[t[2]]),
        ) else {
            continue;
        };
        let umin = p0.0.min(p1.0).min(p2.0).floor().max(0.0) as usize;
        let umax = (p0.0.max(p1.0).max(p2.0).ceil().min(w as f64 - 1.0)).max(0.0) as usize;
        let vmin = p0.1.min(p1.1).min(p2.1).floor().max(0.0) as usize;
        let vmax = (p0.1.max(p1.1).max(p2.1).ceil().min(h as f64 - 1.0)).max(0.0) as usize;
        for v in vmin..=vmax {
            for u in umin..=umax {
                let d = pin.ray(u, v);
                if let Some(s) = ray_triangle(pin.cam.center, d, x[t[0]], x[t[1]], x[t[2]]) {
                    let k = v * w + u;
                    if s < depth[k] {
                        depth[k] = s;
                        tri[k] = ti;
                    }
                }
            }
        }
    }
    (depth, tri)
}

/// One captured frame: the cloud and the pose it was taken from.
#[derive(Clone, Debug, PartialEq)]
pub struct Capture {
    /// Back-projected visible points (`m × 3`).
    pub cloud: Vec<[f64; 3]>,
    /// The camera pose of the kept shot.
    pub pose: CameraPose,
    /// Shots taken (1 when the first one was in range).
    pub shots: usize,
}

/// Most shots [`capture`] takes before keeping the one closest to the range.
pub const MAX_SHOTS: usize = 6;

/// Renders a frame from `pose` ([`render_depth`]) and, when the cloud size falls
/// outside `cfg.point_range`, moves the camera along its viewing axis and shoots
/// again: the point count of a surface scales like 1/distance², so the distance
/// is scaled by √(n / n_target) with `n_target` 10 % inside the violated bound.
/// Keeps the first shot in range, else (after [`MAX_SHOTS`]) the closest one;
/// [`Capture::shots`] counts every shot taken.
///
/// # Shapes
/// As [`render_depth`].
pub fn capture(
    x: &[[f64; 3]],
    faces: &[[usize; 3]],
    jaws: &[Jaw],
    pose: CameraPose,
    cfg: &CameraConfig,
    thickness: f64,
    rng: &mut ChaCha8Rng,
) -> Capture {
    let mut pose = pose;
    let mut shots = 0;
    // the shot closest to the range so far: (points missing or in excess, cloud, pose)
    let mut best: Option<(usize, Vec<[f64; 3]>, CameraPose)> = None;
    while shots < MAX_SHOTS {
        shots += 1;
        let cloud = render_depth(x, faces, jaws, &pose, cfg, thickness, rng);
        let n = cloud.len();
        let Some([lo, hi]) = cfg.point_range else {
            return Capture { cloud, pose, shots };
        };
        let miss = if n < lo { lo - n } else { n.saturating_sub(hi) };
        if best.as_ref().is_none_or(|(m, ..)| miss < *m) {
            best = Some((miss, cloud, pose));
        }
        if miss == 0 || n == 0 {
            break;
        }
        let target = if n < lo {
            lo as f64 + 0.1 * (hi - lo) as f64
        } else {
            hi as f64 - 0.1 * (hi - lo) as f64
        };
        let scale = (n as f64 / target).sqrt();
        // distance along the axis to the plane z = 0 the camera aims at
        let d = if pose.z_axis[2] < -1e-9 {
            -pose.center[2] / pose.z_axis[2]
        } else {
            geom::norm(pose.center)
        };
        // new distance d·scale: move forward (along the viewing axis) by d·(1 − scale)
        pose.center = geom::add(pose.center, geom::scale(pose.z_axis, d * (1.0 - scale)));
    }
    let (_, cloud, pose) = best.expect("at least one shot");
    Capture { cloud, pose, shots }
}
