//! Built-in checks of the generators on small sets: equilibrium residuals, no
//! self-penetration, bar length, classes that differ, shapes of the modes,
//! determinism across thread counts, the depth camera.

#![allow(clippy::field_reassign_with_default)]

use lasesom_sim::bar::{
    classify_grip, default_regions, generate_bar, handedness, out_of_plane_rms, BarConfig, BarSet,
    ClassThresholds, GripState, BAR_CLASSES,
};
use lasesom_sim::camera::{capture, render_depth, CameraConfig, CameraPose};
use lasesom_sim::geom::qcol;
use lasesom_sim::sheet::{generate_sheet, GripKind, Sheet, SheetConfig, SheetGrip, SHEET_CLASSES};
use lasesom_sim::trajectory::{generate_trajectories, TrajectoryConfig};
use rand::SeedableRng;
use std::sync::OnceLock;

fn small_bar_cfg() -> BarConfig {
    BarConfig {
        counts: vec![12; 7],
        samples_per_chain: 6,
        ..BarConfig::default()
    }
}

fn small_bar() -> &'static BarSet {
    static SET: OnceLock<BarSet> = OnceLock::new();
    SET.get_or_init(|| generate_bar(&small_bar_cfg(), &|_| {}).expect("bar set"))
}

fn centred(s: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let n = s.len() as f64;
    let c: [f64; 3] = std::array::from_fn(|k| s.iter().map(|p| p[k]).sum::<f64>() / n);
    s.iter()
        .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        .collect()
}

fn class_means(shapes: &[Vec<[f64; 3]>], labels: &[usize], k: usize) -> Vec<Vec<[f64; 3]>> {
    let q = shapes[0].len();
    (0..k)
        .map(|c| {
            let members: Vec<Vec<[f64; 3]>> = shapes
                .iter()
                .zip(labels)
                .filter(|(_, &l)| l == c)
                .map(|(s, _)| centred(s))
                .collect();
            let n = members.len() as f64;
            (0..q)
                .map(|i| std::array::from_fn(|d| members.iter().map(|m| m[i][d]).sum::<f64>() / n))
                .collect()
        })
        .collect()
}

#[test]
fn bar_samples_pass_the_physical_checks() {
    let cfg = small_bar_cfg();
    let set = small_bar();
    assert_eq!(set.shapes.len(), 84);
    assert_eq!(
        set.classes,
        BAR_CLASSES
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
    );
    // 12 samples drawn from each class's box, in chains of 6
    for c in 0..7 {
        assert_eq!(set.chain_class.iter().filter(|&&l| l == c).count(), 12);
    }
    let groups: Vec<usize> = (0..84).map(|i| i / 6).collect();
    assert_eq!(set.groups, groups);
    assert_eq!(
        set.to_dataset(None).groups,
        Some(groups.iter().map(|&g| g as i64).collect())
    );
    // the boxes reach across their class borders: every box holds gripper states
    // of another class (moving one parameter of its centre to an edge of the box
    // crosses a border), and a sample is labelled by its gripper state, not by its
    // box; shapes not showing their label's mode are kept and counted, none is
    // re-drawn for its mode
    let th = ClassThresholds::default();
    for (c, r) in default_regions().iter().enumerate() {
        let centre = r.centre();
        assert_eq!(
            classify_grip(&centre, &th),
            c,
            "box {c} centred in its class"
        );
        let edges = [
            GripState {
                compression: r.compression[0],
                ..centre
            },
            GripState {
                compression: r.compression[1],
                ..centre
            },
            GripState {
                arch_tilt: r.arch_tilt[0],
                ..centre
            },
            GripState {
                s_tilt: r.s_tilt[0],
                ..centre
            },
            GripState {
                s_tilt: r.s_tilt[1],
                ..centre
            },
            GripState {
                twist: r.twist[0],
                ..centre
            },
            GripState {
                twist: r.twist[1],
                ..centre
            },
        ];
        assert!(
            edges.iter().any(|e| classify_grip(e, &th) != c),
            "box {c} does not reach across a class border"
        );
    }
    for (l, g) in set.labels.iter().zip(&set.grip) {
        assert_eq!(*l, classify_grip(g, &th));
    }
    let ambiguous = set.ambiguous.iter().filter(|&&a| a).count() as u64;
    assert_eq!(ambiguous, set.report.ambiguous);
    assert_eq!(set.report.redrawn_wrong_mode, 0);
    let counts = set.class_counts();
    assert_eq!(counts.iter().map(|c| c.samples).sum::<usize>(), 84);
    assert_eq!(
        counts.iter().map(|c| c.ambiguous as u64).sum::<u64>(),
        ambiguous
    );
    for (c, cc) in counts.iter().enumerate() {
        assert_eq!(cc.samples, set.labels.iter().filter(|&&l| l == c).count());
    }
    assert!(
        set.residuals.iter().all(|&r| r < cfg.newton.tol),
        "residual above tolerance"
    );
    assert!(set.report.max_residual < cfg.newton.tol);
    assert!(
        set.report.min_clearance > 1.0,
        "self-penetration: clearance {}",
        set.report.min_clearance
    );
    assert!(
        set.report.max_length_error < 0.01,
        "length drift {}",
        set.report.max_length_error
    );
    assert_eq!(set.report.samples, 84);
    assert_eq!(set.report.attempts, 84 + set.report.redrawn_total());
    // every sample is labelled by its gripper state
    for (g, &l) in set.grip.iter().zip(&set.labels) {
        assert_eq!(classify_grip(g, &cfg.thresholds), l);
    }
    // gripper B is offset and yawed within the box's spread, and not always the same
    let r = &cfg.regions[0];
    for g in &set.grip {
        assert!(g.lateral.abs() <= r.lateral[1] && g.vertical.abs() <= r.vertical[1]);
        assert!(g.yaw.abs() <= r.yaw[1]);
    }
    assert!(set
        .grip
        .iter()
        .any(|g| g.lateral.abs() > 0.005 && g.vertical.abs() > 0.005));
    // markers sit on the surface: consecutive clean markers about L/(q-1) apart
    for s in &set.clean {
        for w in s.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2)
                + (w[1][1] - w[0][1]).powi(2)
                + (w[1][2] - w[0][2]).powi(2))
            .sqrt();
            assert!(d < 0.5 / 7.0 * 1.15, "markers too far apart: {d}");
        }
    }
}

#[test]
fn bar_class_means_differ_by_more_than_the_noise() {
    let set = small_bar();
    let means = class_means(&set.shapes, &set.labels, 7);
    let noise = small_bar_cfg().noise_std;
    for a in 0..7 {
        for b in a + 1..7 {
            let rms = (means[a]
                .iter()
                .zip(&means[b])
                .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>())
                .sum::<f64>()
                / means[a].len() as f64)
                .sqrt();
            assert!(
                rms > noise,
                "{} and {} means only {rms} m apart",
                BAR_CLASSES[a],
                BAR_CLASSES[b]
            );
        }
    }
}

#[test]
fn bar_modes_have_their_shapes() {
    let set = small_bar();
    let means = class_means(&set.clean, &set.labels, 7);
    // S: the centred z profile changes sign (an inflection), in opposite senses
    let z = |c: usize| means[c].iter().map(|p| p[2]).collect::<Vec<f64>>();
    let (sp, sn) = (z(3), z(4));
    assert!(
        sp[1] > 0.0 && sp[6] < 0.0 && sn[1] < 0.0 && sn[6] > 0.0,
        "S profiles {sp:?} {sn:?}"
    );
    // arches: the middle above / below the ends
    let (ap, an) = (z(1), z(2));
    assert!(ap[3] - ap[0] > 0.02 && an[3] - an[0] < -0.02);
    // helices are out of plane, planar classes are not, chirality opposite
    for c in [5, 6] {
        assert!(
            out_of_plane_rms(&means[c]) > 0.005,
            "{} mean is planar",
            BAR_CLASSES[c]
        );
    }
    for c in [0, 1, 2, 3, 4] {
        assert!(
            out_of_plane_rms(&means[c]) < 0.004,
            "{} mean is not planar",
            BAR_CLASSES[c]
        );
    }
    assert!(handedness(&means[5]) > 0.0 && handedness(&means[6]) < 0.0);
}

#[test]
fn bar_generation_is_deterministic_across_thread_counts() {
    let cfg = BarConfig {
        counts: vec![3, 0, 0, 2, 0, 0, 2],
        samples_per_chain: 2,
        ..BarConfig::default()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| generate_bar(&cfg, &|_| {}).unwrap());
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| generate_bar(&cfg, &|_| {}).unwrap());
    assert_eq!(one.shapes, two.shapes);
    assert_eq!(one.labels, two.labels);
    let other = generate_bar(
        &BarConfig {
            seed: 99,
            ..cfg.clone()
        },
        &|_| {},
    )
    .unwrap();
    assert_ne!(one.shapes, other.shapes);
}

#[test]
fn bad_bar_config_is_refused() {
    let mut cfg = BarConfig::default();
    cfg.counts = vec![1; 3];
    assert!(generate_bar(&cfg, &|_| {}).is_err());
    let mut cfg = BarConfig::default();
    cfg.regions[1].compression = [-0.01, 0.02]; // centred in "Line"
    let e = generate_bar(&cfg, &|_| {}).unwrap_err().to_string();
    assert!(
        e.contains("Arch Pos.") && e.contains("centred in class Line"),
        "{e}"
    );
    let mut cfg = BarConfig::default();
    cfg.dropout = 1.0;
    assert!(generate_bar(&cfg, &|_| {})
        .unwrap_err()
        .to_string()
        .contains("bar.dropout"));
    let mut cfg = BarConfig::default();
    cfg.length_jitter = -0.1;
    assert!(generate_bar(&cfg, &|_| {})
        .unwrap_err()
        .to_string()
        .contains("bar.length_jitter"));
    let mut cfg = BarConfig::default();
    cfg.rod.youngs_modulus = -1.0;
    assert!(generate_bar(&cfg, &|_| {})
        .unwrap_err()
        .to_string()
        .contains("youngs_modulus"));
}

#[test]
fn trajectories_are_continuous_and_labelled_by_gripper_state() {
    let cfg = TrajectoryConfig {
        frames: 300,
        episodes: 2,
        ..TrajectoryConfig::default()
    };
    let set = generate_trajectories(&cfg, &|_| {}).unwrap();
    assert_eq!(set.shapes.len(), 300);
    assert_eq!(set.episode.iter().filter(|&&e| e == 0).count(), 150);
    assert!(set.episode.windows(2).all(|w| w[1] >= w[0]));
    for (g, &l) in set.grip.iter().zip(&set.labels) {
        assert_eq!(classify_grip(g, &cfg.bar.thresholds), l);
    }
    // template 0 visits line, arch pos. and S neg.
    let ep0: Vec<usize> = set
        .labels
        .iter()
        .zip(&set.episode)
        .filter(|(_, &e)| e == 0)
        .map(|(&l, _)| l)
        .collect();
    for c in [0, 1, 4] {
        assert!(ep0.contains(&c), "episode 0 never in {}", BAR_CLASSES[c]);
    }
    // continuity: clean markers move less than 2 cm between frames of an episode,
    // except at the rare snap-throughs of a quasi-static path
    let mut jumps = 0;
    for i in 1..set.clean.len() {
        if set.episode[i] == set.episode[i - 1] {
            let d = set.clean[i]
                .iter()
                .zip(&set.clean[i - 1])
                .map(|(a, b)| {
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                })
                .fold(0.0, f64::max);
            if d > 0.02 {
                jumps += 1;
            }
        }
    }
    assert!(jumps <= 8, "{jumps} of 300 frames jump by more than 2 cm");
    assert!(set.report.max_residual < cfg.bar.newton.tol);
    assert!(set.report.min_clearance > 1.0 && set.report.max_length_error < 0.01);
    assert!((set.time[1] - 1.0 / 30.0).abs() < 1e-12);
}

#[test]
fn flat_sheet_bending_energy_vanishes_and_cylinder_matches_plate_theory() {
    let cfg = SheetConfig::default();
    let mut sheet = Sheet::new(&cfg);
    assert!(sheet.bending_energy().abs() < 1e-10);
    // wrap onto a cylinder of radius R about the y axis: energy D/2 κ² × area
    let r = 0.2;
    let rest = sheet.rest.clone();
    for (x, p) in sheet.x.iter_mut().zip(&rest) {
        let t = p[0] / r;
        *x = [r * t.sin(), p[1], r * (1.0 - t.cos())];
    }
    let d = cfg.youngs_modulus * cfg.thickness.powi(3) / (12.0 * (1.0 - cfg.poisson_ratio.powi(2)));
    let expect = 0.5 * d / (r * r) * cfg.size[0] * cfg.size[1];
    let got = sheet.bending_energy();
    // boundary edges carry no bending term: the interior covers (1 - 1/(nx-1)) of the length
    let ratio = got / expect;
    assert!(
        ratio > 0.85 && ratio < 1.02,
        "cylinder bending energy ratio {ratio}"
    );
}

/// The default sheet held flat by its short edges.
fn flat_sheet(cfg: &SheetConfig) -> Sheet {
    let mut sheet = Sheet::new(cfg);
    sheet.set_grip(&SheetGrip {
        kind: GripKind::ShortEdges,
        compression: 0.0,
        tilt: 0.0,
        fold: 0.0,
        pull: 0.0,
    });
    sheet
}

/// A camera `h` above the origin looking straight down.
fn camera_above(h: f64) -> CameraPose {
    CameraPose {
        center: [0.0, 0.0, h],
        x_axis: [1.0, 0.0, 0.0],
        y_axis: [0.0, -1.0, 0.0],
        z_axis: [0.0, 0.0, -1.0],
    }
}

#[test]
fn depth_camera_sees_a_flat_sheet_as_expected() {
    let cfg = SheetConfig::default();
    let sheet = flat_sheet(&cfg);
    let cam_cfg = CameraConfig {
        noise_std: 0.0,
        ..CameraConfig::default()
    };
    let h = 0.6;
    let cam = camera_above(h);
    let jaws = sheet.jaws(&sheet.grip);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let pts = render_depth(
        &sheet.x,
        &sheet.faces,
        &jaws,
        &cam,
        &cam_cfg,
        cfg.thickness,
        &mut rng,
    );
    // points lie on the plane, inside the sheet, outside the jaws
    let jaw_x = 0.15 - 0.3 / 18.0 - cam_cfg.jaw_margin;
    for p in &pts {
        assert!(
            p[2].abs() < 1e-9 && p[0].abs() <= jaw_x + 1e-9 && p[1].abs() <= 0.1 + 1e-9,
            "{p:?}"
        );
    }
    // count: visible area × f² / h²
    let area = 2.0 * jaw_x * 0.2;
    let expect = area * cam_cfg.focal_px.powi(2) / (h * h);
    let n = pts.len() as f64;
    assert!(
        (n - expect).abs() / expect < 0.05,
        "{n} points, expected about {expect}"
    );
    // a second sheet layer below is hidden (z-buffer): duplicate the mesh 5 cm lower
    let mut x2 = sheet.x.clone();
    x2.extend(sheet.x.iter().map(|p| [p[0], p[1], p[2] - 0.05]));
    let nn = sheet.x.len();
    let mut f2 = sheet.faces.clone();
    f2.extend(
        sheet
            .faces
            .iter()
            .map(|t| [t[0] + nn, t[1] + nn, t[2] + nn]),
    );
    let pts2 = render_depth(&x2, &f2, &jaws, &cam, &cam_cfg, cfg.thickness, &mut rng);
    assert!(
        pts2.iter()
            .all(|p| p[2].abs() < 1e-9 || (p[0].abs() > jaw_x - 1e-9)),
        "hidden layer visible"
    );
}

/// `capture` moves the camera along its axis until the flat sheet's cloud is in
/// range: points scale like 1/distance², so from 0.6 m a range that needs twice
/// the points is met after moving to about 0.6/√2 m, and a range above the first
/// shot's count moves it away.
#[test]
fn capture_reframes_along_the_viewing_axis_into_the_point_range() {
    let cfg = SheetConfig::default();
    let sheet = flat_sheet(&cfg);
    let jaws = sheet.jaws(&sheet.grip);
    let cam = camera_above(0.6);
    let base = CameraConfig {
        noise_std: 0.0,
        point_range: None,
        ..CameraConfig::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let first = capture(
        &sheet.x,
        &sheet.faces,
        &jaws,
        cam,
        &base,
        cfg.thickness,
        &mut rng,
    );
    assert_eq!(first.shots, 1);
    assert_eq!(first.pose, cam);
    let n0 = first.cloud.len();
    // in range at once: the first shot is kept
    let keep = CameraConfig {
        point_range: Some([n0 / 2, n0 * 2]),
        ..base.clone()
    };
    let c = capture(
        &sheet.x,
        &sheet.faces,
        &jaws,
        cam,
        &keep,
        cfg.thickness,
        &mut rng,
    );
    assert_eq!((c.shots, c.cloud.len()), (1, n0));
    // twice the points wanted: closer, by about 1/√2
    let more = CameraConfig {
        point_range: Some([2 * n0, 3 * n0]),
        ..base.clone()
    };
    let c = capture(
        &sheet.x,
        &sheet.faces,
        &jaws,
        cam,
        &more,
        cfg.thickness,
        &mut rng,
    );
    let n = c.cloud.len();
    assert!(n >= 2 * n0 && n <= 3 * n0, "{n} points from {n0}");
    assert!(c.shots >= 2);
    let h = c.pose.center[2];
    let expect = 0.6 / (n as f64 / n0 as f64).sqrt();
    assert!(
        (h - expect).abs() / expect < 0.03,
        "camera at {h}, expected about {expect}"
    );
    assert_eq!(&c.pose.center[..2], &[0.0, 0.0]);
    // fewer wanted: farther
    let fewer = CameraConfig {
        point_range: Some([n0 / 4, n0 / 2]),
        ..base.clone()
    };
    let c = capture(
        &sheet.x,
        &sheet.faces,
        &jaws,
        cam,
        &fewer,
        cfg.thickness,
        &mut rng,
    );
    assert!(c.cloud.len() >= n0 / 4 && c.cloud.len() <= n0 / 2);
    assert!(c.pose.center[2] > 0.6);
    // a bad range is a configuration error
    let bad = CameraConfig {
        point_range: Some([3000, 1500]),
        ..base
    };
    assert!(bad.validate().is_err());
}

#[test]
fn sheet_frames_pass_the_checks_and_classes_differ() {
    let cfg = SheetConfig {
        counts: vec![3; 9],
        frames_per_chain: 3,
        ..SheetConfig::default()
    };
    let set = generate_sheet(&cfg, &|_| {}).unwrap();
    assert_eq!(set.clouds.len(), 27);
    assert_eq!(set.classes.len(), SHEET_CLASSES.len());
    assert!(set.report.max_residual < cfg.newton.tol);
    assert!(set.report.min_clearance > 1.0);
    // every cloud is framed into the configured point range (issue 3: 1,500–3,000)
    let [lo, hi] = cfg.camera.point_range.unwrap();
    assert_eq!([lo, hi], [1500, 3000]);
    for c in &set.clouds {
        assert!(
            c.len() >= lo && c.len() <= hi,
            "cloud of {} points",
            c.len()
        );
    }
    // class means of the clean meshes (ordered nodes) differ by more than the noise
    let means = class_means(&set.meshes, &set.labels, 9);
    for a in 0..9 {
        for b in a + 1..9 {
            let rms = (means[a]
                .iter()
                .zip(&means[b])
                .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>())
                .sum::<f64>()
                / means[a].len() as f64)
                .sqrt();
            assert!(
                rms > cfg.camera.noise_std,
                "{} and {} differ by {rms}",
                SHEET_CLASSES[a],
                SHEET_CLASSES[b]
            );
        }
    }
    let again = generate_sheet(&cfg, &|_| {}).unwrap();
    assert_eq!(again.clouds, set.clouds);
}

/// Gripper B's offsets and yaw move that gripper alone: its position and its
/// rotation about z; A does not move.
#[test]
fn offset_and_yawed_gripper_poses() {
    let base = GripState {
        compression: 0.1,
        ..GripState::default()
    };
    let moved = GripState {
        lateral: 0.01,
        vertical: -0.02,
        yaw: 0.1,
        ..base
    };
    let (a0, b0) = base.poses(0.5);
    let (a1, b1) = moved.poses(0.5);
    assert_eq!(a0, a1);
    assert!((b1.position[0] - 0.225).abs() < 1e-12); // d/2 = L (1 - 0.1) / 2
    assert!((b1.position[1] - 0.01).abs() < 1e-12 && (b1.position[2] + 0.02).abs() < 1e-12);
    // the bar's tangent at B (d3) turned by the yaw about z
    let (t0, t1) = (qcol(b0.rotation, 2), qcol(b1.rotation, 2));
    let ang = (t0[0] * t1[1] - t0[1] * t1[0]).atan2(t0[0] * t1[0] + t0[1] * t1[1]);
    assert!((ang - 0.1).abs() < 1e-12, "yaw {ang}");
    assert!((t1[2] - t0[2]).abs() < 1e-12);
}

/// Dropouts: lost markers are NaN at about the configured rate; the rate does not
/// change anything else (its own random stream).
#[test]
fn dropouts_are_nan_at_the_rate_and_change_nothing_else() {
    let cfg = BarConfig {
        counts: vec![8, 8, 0, 8, 0, 0, 0],
        samples_per_chain: 8,
        ..BarConfig::default()
    };
    let clean = generate_bar(&cfg, &|_| {}).unwrap();
    assert!(clean
        .shapes
        .iter()
        .flatten()
        .flatten()
        .all(|v| v.is_finite()));
    let lossy = generate_bar(
        &BarConfig {
            dropout: 0.25,
            ..cfg.clone()
        },
        &|_| {},
    )
    .unwrap();
    let (mut lost, mut total) = (0, 0);
    for (a, b) in lossy.shapes.iter().zip(&clean.shapes) {
        for (p, q) in a.iter().zip(b) {
            total += 1;
            if p[0].is_nan() {
                assert!(p[1].is_nan() && p[2].is_nan());
                lost += 1;
            } else {
                assert_eq!(p, q);
            }
        }
    }
    let rate = lost as f64 / total as f64;
    // 192 markers: 3 sigma of a binomial(192, 0.25) is ±0.094
    assert!((rate - 0.25).abs() < 0.094, "dropout rate {rate}");
    assert_eq!(lossy.labels, clean.labels);
}

/// Bar length jitter: each chain has its own length within ±jitter, the markers
/// span it (on the surface, so the end-to-end marker polyline is at most the
/// length plus the offsets).
#[test]
fn chains_get_their_own_bar_length() {
    let cfg = BarConfig {
        counts: vec![4, 0, 0, 0, 0, 0, 0],
        samples_per_chain: 1,
        length_jitter: 0.15,
        regions: {
            let mut r = lasesom_sim::bar::default_regions();
            r[0].compression = [0.0, 0.0];
            r[0].twist = [0.0, 0.0];
            r[0].arch_tilt = [0.0, 0.0];
            r[0].s_tilt = [0.0, 0.0];
            r[0].lateral = [0.0, 0.0];
            r[0].vertical = [0.0, 0.0];
            r[0].yaw = [0.0, 0.0];
            r
        },
        ..BarConfig::default()
    };
    let set = generate_bar(&cfg, &|_| {}).unwrap();
    let l0 = cfg.rod.length;
    for (l, m) in set.lengths.iter().zip(&set.clean) {
        assert!((l / l0 - 1.0).abs() <= 0.15, "length {l}");
        // a straight, untwisted bar held without compression: the end markers
        // are one length apart (gravity sag changes it by well under a mm)
        let d = ((m[7][0] - m[0][0]).powi(2)
            + (m[7][1] - m[0][1]).powi(2)
            + (m[7][2] - m[0][2]).powi(2))
        .sqrt();
        assert!(
            (d - l).abs() < 1e-3,
            "end markers {d} m apart on a bar of {l} m"
        );
    }
    let spread = set
        .lengths
        .iter()
        .fold(0.0f64, |a, &l| a.max((l - set.lengths[0]).abs()));
    assert!(spread > 0.01, "lengths {:?}", set.lengths);
}

#[test]
fn replay_sample_reproduces_the_generator_bit_for_bit() {
    use lasesom_sim::bar::replay_sample;
    let cfg = BarConfig {
        counts: vec![3, 2, 0, 2, 0, 0, 1],
        samples_per_chain: 2,
        ..BarConfig::default()
    };
    let set = generate_bar(&cfg, &|_| {}).unwrap();
    for i in 0..set.shapes.len() {
        let r = replay_sample(&cfg, i).unwrap();
        assert_eq!(r.observed, set.shapes[i], "sample {i}");
        assert_eq!(r.clean, set.clean[i], "sample {i}");
        assert_eq!(r.grip, set.grip[i], "sample {i}");
        assert_eq!(r.chain, set.groups[i], "sample {i}");
        assert_eq!(r.rod.markers(cfg.markers), set.clean[i], "sample {i}");
    }
    assert!(replay_sample(&cfg, set.shapes.len()).is_err());
}
