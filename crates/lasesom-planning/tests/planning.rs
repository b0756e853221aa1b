//! Planning, semantic analysis and trace against analytic decoders.

use lasesom_core::{Decoder, Mat, ShapeKind};
use lasesom_geometry::analytic::{BumpDecoder, LinearDecoder, SphereDecoder};
use lasesom_planning::*;

/// Two markers: `g(z)` and `g(z) + (0, 0, 0.1)` (a rigid 2-marker "bar" riding on a
/// 3-D decoder), so bar feasibility is defined.
struct TwoMarkers<D>(D);

impl<D: Decoder> Decoder for TwoMarkers<D> {
    fn latent_dim(&self) -> usize {
        self.0.latent_dim()
    }
    fn output_dim(&self) -> usize {
        2 * self.0.output_dim()
    }
    fn decode(&self, z: &Mat) -> Mat {
        let x = self.0.decode(z);
        let d = x.cols;
        let mut out = Mat::zeros(z.rows, 2 * d);
        for i in 0..z.rows {
            out.row_mut(i)[..d].copy_from_slice(x.row(i));
            out.row_mut(i)[d..].copy_from_slice(x.row(i));
            out.row_mut(i)[2 * d - 1] += 0.1;
        }
        out
    }
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        let d = self.0.output_dim();
        let mut s = Mat::zeros(v.rows, d);
        for i in 0..v.rows {
            for j in 0..d {
                s.row_mut(i)[j] = v.get(i, j) + v.get(i, d + j);
            }
        }
        self.0.pullback(z, &s)
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        self.0
            .jacobian(z)
            .into_iter()
            .map(|j| {
                let mut data = j.data.clone();
                data.extend_from_slice(&j.data);
                Mat {
                    rows: 2 * j.rows,
                    cols: j.cols,
                    data,
                }
            })
            .collect()
    }
}

fn grid(n: usize, lo: f64, hi: f64) -> (Mat, Vec<usize>) {
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let (x, y) = (
                lo + (hi - lo) * i as f64 / (n - 1) as f64,
                lo + (hi - lo) * j as f64 / (n - 1) as f64,
            );
            // tiny deterministic jitter: no exact distance ties
            rows.push(vec![
                x + 1e-4 * ((i * 7 + j * 13) % 11) as f64,
                y + 1e-4 * ((i * 5 + j * 3) % 7) as f64,
            ]);
            labels.push(usize::from(x > 0.5 * (lo + hi)) + 2 * usize::from(y > 0.5 * (lo + hi)));
        }
    }
    (Mat::from_rows(&rows), labels)
}

fn linear_bar() -> TwoMarkers<LinearDecoder> {
    TwoMarkers(LinearDecoder::new(Mat::from_rows(&[
        vec![1.0, 0.0],
        vec![0.0, 1.0],
        vec![0.3, -0.2],
    ])))
}

fn assert_endpoints(rep: &PlanReport) {
    for m in &rep.methods {
        let (first, last) = (m.codes.row(0), m.codes.row(m.codes.rows - 1));
        for (a, b) in first.iter().zip(&rep.start) {
            assert!(
                (a - b).abs() < 1e-12,
                "{} does not start at the start code",
                m.method
            );
        }
        for (a, b) in last.iter().zip(&rep.target) {
            assert!(
                (a - b).abs() < 1e-12,
                "{} does not end at the target code",
                m.method
            );
        }
        assert_eq!(m.decoded.rows, m.codes.rows);
        assert_eq!(m.classes.len(), m.codes.rows);
    }
}

/// `plan` without labels, for marker shapes.
fn plan_unlabelled<D: Decoder>(
    dec: &D,
    codes: &Mat,
    start: &Endpoint,
    target: &Endpoint,
    cfg: &PlanConfig,
) -> Result<PlanReport> {
    plan(dec, codes, None, ShapeKind::Markers, start, target, cfg)
}

#[test]
fn flat_decoder_geodesic_is_the_straight_line_and_beats_the_graph() {
    let (codes, labels) = grid(15, 0.0, 1.0);
    let dec = linear_bar();
    for refine in [Refine::Auto, Refine::Always] {
        let cfg = PlanConfig {
            steps: 12,
            k: 6,
            refine,
            ..PlanConfig::default()
        };
        let rep = plan(
            &dec,
            &codes,
            Some(&labels),
            ShapeKind::Markers,
            &Endpoint::Index(3),
            &Endpoint::Index(220),
            &cfg,
        )
        .unwrap();
        assert_eq!(
            rep.methods
                .iter()
                .map(|m| m.method.as_str())
                .collect::<Vec<_>>(),
            ["shortest-path", "linear", "geodesic", "geodesic-from-graph"]
        );
        assert_endpoints(&rep);
        assert_eq!(
            rep.refined,
            refine == Refine::Always,
            "Auto must detect the affine decoder"
        );
        let (line, geo, graph) = (
            rep.method("linear").unwrap(),
            rep.method("geodesic").unwrap(),
            rep.method("shortest-path").unwrap(),
        );
        let exact = dec.0.distance(&rep.start, &rep.target) * 2f64.sqrt();
        assert!((line.manifold_length - exact).abs() < 1e-12 * exact);
        // the geodesic equals the straight line (up to the optimiser's tolerance)
        for i in 0..geo.codes.rows {
            for c in 0..2 {
                assert!(
                    (geo.codes.get(i, c) - line.codes.get(i, c)).abs() < 1e-4,
                    "point {i}"
                );
            }
        }
        assert!(geo.manifold_length <= graph.manifold_length + 1e-12);
        assert!(rep.geodesic_not_longer_than_linear && rep.linear_not_longer_than_graph);
        // a rigid bar: no stretching at all
        match &geo.feasibility {
            Feasibility::Bar(b) => {
                assert!((b.start_length - 0.1).abs() < 1e-12);
                assert!(b.length_change_max < 1e-9 && b.spacing_change_max < 1e-9);
            }
            f => panic!("expected bar feasibility, got {f:?}"),
        }
        // graph path nodes are data indices from start to target, each hop an edge
        let nodes = graph.graph_nodes.as_ref().unwrap();
        assert_eq!((nodes[0], *nodes.last().unwrap()), (3, 220));
        // classes: start in class 0 (x, y small), target class 3
        assert_eq!(line.classes[0], labels[3]);
        assert_eq!(*line.classes.last().unwrap(), labels[220]);
        assert_eq!(line.classes_visited.first(), Some(&labels[3]));
    }
}

#[test]
fn curved_decoder_geodesic_is_shorter_than_the_line() {
    let (codes, labels) = grid(21, -2.0, 2.0);
    let dec = TwoMarkers(BumpDecoder::single(vec![0.0, 0.0], 1.5, 0.6));
    let cfg = PlanConfig {
        steps: 24,
        k: 8,
        ..PlanConfig::default()
    };
    let planner = Planner::new(&dec, &codes, Some(&labels), ShapeKind::Markers, &cfg).unwrap();
    // across the flank of the bump: the geodesic bends away from it
    let rep = planner
        .plan(
            &Endpoint::Code(vec![-1.8, 0.35]),
            &Endpoint::Code(vec![1.8, 0.25]),
        )
        .unwrap();
    assert!(rep.refined);
    assert_endpoints(&rep);
    let (line, geo, gg, graph) = (
        rep.method("linear").unwrap(),
        rep.method("geodesic").unwrap(),
        rep.method("geodesic-from-graph").unwrap(),
        rep.method("shortest-path").unwrap(),
    );
    assert!(
        geo.manifold_length < 0.99 * line.manifold_length,
        "geodesic {} vs line {}",
        geo.manifold_length,
        line.manifold_length
    );
    assert!(
        gg.manifold_length < line.manifold_length,
        "from-graph {} vs line {} (graph {}) {:?}",
        gg.manifold_length,
        line.manifold_length,
        graph.manifold_length,
        gg.optimiser
    );
    assert!(geo.energy < line.energy);
    assert!(geo.optimiser.is_some() && line.optimiser.is_none());
    // the free endpoints are the path's ends, the data nodes lie between
    assert!(graph.codes.rows >= 3);
    assert!(graph.max_step > 0.0 && graph.max_step <= graph.chord_length);
    // plan.json content
    let json = serde_json::to_string(&rep).unwrap();
    assert!(json.contains("\"geodesic-from-graph\"") && json.contains("\"manifold_length\""));
    let back: PlanConfig =
        serde_json::from_str(&serde_json::to_string(&rep.config).unwrap()).unwrap();
    assert_eq!(back, cfg);
}

#[test]
fn riemannian_edges_equal_segment_lengths() {
    let (codes, _) = grid(8, 0.0, 1.0);
    let dec = linear_bar();
    let g = KnnGraph::build(
        &codes,
        &GraphConfig {
            k: 4,
            edge_kind: EdgeKind::Riemannian,
            segment_samples: 3,
        },
        Some(&dec),
    )
    .unwrap();
    assert_eq!(g.edge_kind, EdgeKind::Riemannian);
    for i in 0..g.num_nodes() {
        let (ts, ws) = g.neighbors(i);
        for (&j, &w) in ts.iter().zip(ws) {
            let want = 2f64.sqrt() * dec.0.distance(codes.row(i), codes.row(j as usize));
            assert!((w - want).abs() < 1e-12, "edge {i}-{j}");
        }
    }
    assert!(KnnGraph::build(
        &codes,
        &GraphConfig {
            k: 4,
            edge_kind: EdgeKind::Riemannian,
            segment_samples: 3
        },
        None
    )
    .is_err());
    // a planner with Riemannian costs on a flat decoder finds the Euclidean path's length ratio
    let cfg = PlanConfig {
        k: 4,
        edge: EdgeKind::Riemannian,
        ..PlanConfig::default()
    };
    let rep = plan_unlabelled(
        &dec,
        &codes,
        &Endpoint::Index(0),
        &Endpoint::Index(63),
        &cfg,
    )
    .unwrap();
    let graph = rep.method("shortest-path").unwrap();
    assert!((rep.graph.path_cost - graph.manifold_length).abs() < 1e-9);
    assert!(graph.classes.is_empty());
}

#[test]
fn disconnected_endpoints_name_the_connecting_k() {
    let mut rows = Vec::new();
    for c in 0..2 {
        for i in 0..6 {
            rows.push(vec![
                c as f64 * 50.0 + 0.1 * i as f64,
                0.01 * (i * i) as f64,
            ]);
        }
    }
    let codes = Mat::from_rows(&rows);
    let dec = linear_bar();
    let cfg = PlanConfig {
        k: 3,
        ..PlanConfig::default()
    };
    let err = plan_unlabelled(
        &dec,
        &codes,
        &Endpoint::Index(0),
        &Endpoint::Index(11),
        &cfg,
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            PlanningError::Disconnected {
                connecting_k: Some(6),
                k: 3,
                components: 2,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(msg.contains("k=6 connects them"), "{msg}");
    let cfg = PlanConfig {
        k: 3,
        max_connect_k: 4,
        ..PlanConfig::default()
    };
    let msg = plan_unlabelled(
        &dec,
        &codes,
        &Endpoint::Index(0),
        &Endpoint::Index(11),
        &cfg,
    )
    .unwrap_err()
    .to_string();
    assert!(msg.contains("no k <= 4 connects them"), "{msg}");
    // bad endpoints are errors, not panics
    assert!(matches!(
        plan_unlabelled(
            &dec,
            &codes,
            &Endpoint::Index(12),
            &Endpoint::Index(0),
            &cfg
        ),
        Err(PlanningError::Index { .. })
    ));
    assert!(matches!(
        plan_unlabelled(
            &dec,
            &codes,
            &Endpoint::Code(vec![0.0; 3]),
            &Endpoint::Index(0),
            &cfg
        ),
        Err(PlanningError::Core(lasesom_core::CoreError::Dim { .. }))
    ));
}

#[test]
fn feasibility_of_hand_made_shapes() {
    // a straight 3-marker bar, then the same bar stretched by 50 % in its second gap
    let d = Mat::from_rows(&[
        vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0],
        vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 2.5, 0.0, 0.0],
    ]);
    match feasibility(ShapeKind::Markers, &d).unwrap() {
        Feasibility::Bar(b) => {
            assert_eq!(b.start_length, 2.0);
            assert!((b.length_change_max - 0.25).abs() < 1e-15);
            assert!((b.length_change_mean - 0.125).abs() < 1e-15);
            assert!((b.spacing_change_max - 0.5).abs() < 1e-15);
            assert!((b.spacing_change_mean - 0.125).abs() < 1e-15);
        }
        f => panic!("{f:?}"),
    }
    // a flat uniform 4 × 2 grid of points, then scaled by 2 in x
    let cloud = |sx: f64| -> Vec<f64> {
        (0..400)
            .flat_map(|i| {
                [
                    sx * ((i % 20) as f64 + 0.5) / 20.0 * 4.0,
                    ((i / 20) as f64 + 0.5) / 20.0 * 2.0,
                    0.0,
                ]
            })
            .collect()
    };
    let mut data = cloud(1.0);
    data.extend(cloud(2.0));
    let m = Mat::new(2, 1200, data).unwrap();
    match feasibility(ShapeKind::Cloud, &m).unwrap() {
        Feasibility::Cloud(c) => {
            // principal extents of a 20 × 20 grid: side · sqrt(1 − 1/400)
            let f = (1.0f64 - 1.0 / 400.0).sqrt();
            assert!((c.start_principal_extents[0] - 4.0 * f).abs() < 1e-9);
            assert!((c.start_principal_extents[1] - 2.0 * f).abs() < 1e-9);
            assert!(c.start_principal_extents[2].abs() < 1e-6);
            assert!((c.start_area - 8.0 * f * f).abs() < 1e-9);
            assert!((c.area_change_max - 1.0).abs() < 1e-9);
            assert!((c.principal_change_max - 1.0).abs() < 1e-9);
        }
        f => panic!("{f:?}"),
    }
    assert!(feasibility(ShapeKind::Markers, &Mat::zeros(2, 3)).is_err());
}

#[test]
fn semantic_traversal_on_flat_and_curved_decoders() {
    let dec = linear_bar();
    let cfg = SemanticConfig {
        delta: 0.5,
        steps: 4,
        ..SemanticConfig::default()
    };
    let z0 = [0.2, -0.1];
    let tr = semantic_traversal(&dec, &z0, &cfg).unwrap();
    assert!(!tr.refined);
    assert_eq!(tr.shapes_shape(), [2, 2, 4, 6]);
    assert_eq!(tr.codes.len(), 2 * 2 * 4 * 2);
    for (pi, p) in [0usize, 1].iter().enumerate() {
        for (di, s) in [1.0, -1.0].iter().enumerate() {
            for t in 1..=4 {
                let mut z = z0.to_vec();
                z[*p] += s * 0.5 * t as f64;
                let want = dec.decode(&Mat::new(1, 2, z.clone()).unwrap());
                let off = ((pi * 2 + di) * 4 + (t - 1)) * 6;
                for j in 0..6 {
                    assert!((tr.shapes[off + j] - want.data[j]).abs() < 1e-12);
                }
                let zoff = ((pi * 2 + di) * 4 + (t - 1)) * 2;
                assert!((tr.codes[zoff + p] - z[*p]).abs() < 1e-12);
            }
        }
    }
    assert_eq!(
        tr.raw,
        dec.decode(&Mat::new(1, 2, z0.to_vec()).unwrap()).data
    );
    // on the sphere the update is applied, keeps the endpoints and never lengthens
    let sphere = SphereDecoder::unit();
    let cfg = SemanticConfig {
        delta: 0.15,
        steps: 10,
        ..SemanticConfig::default()
    };
    let tr = semantic_traversal(&sphere, &[1.0, 0.3], &cfg).unwrap();
    assert!(tr.refined);
    for i in &tr.info {
        assert!(i.length <= i.length_line * (1.0 + 1e-9), "{i:?}");
    }
    let last =
        |p: usize, d: usize| &tr.codes[((p * 2 + d) * 10 + 9) * 2..((p * 2 + d) * 10 + 10) * 2];
    assert!((last(1, 0)[1] - 1.8).abs() < 1e-12 && (last(1, 0)[0] - 1.0).abs() < 1e-12);
    assert!(semantic_traversal(&sphere, &[1.0], &cfg).is_err());
    assert!(semantic_traversal(
        &sphere,
        &[1.0, 0.0],
        &SemanticConfig {
            dims: Some(vec![2]),
            ..cfg.clone()
        }
    )
    .is_err());
    assert!(
        semantic_traversal(&sphere, &[1.0, 0.0], &SemanticConfig { delta: 0.0, ..cfg }).is_err()
    );
}

#[test]
fn trace_classifies_projects_and_agrees() {
    // data: two classes along the x axis in 4-D; the trace walks from one to the other
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for i in 0..200 {
        let x = i as f64 / 10.0;
        rows.push(vec![x, 0.01 * (i % 3) as f64, 0.002 * (i % 5) as f64, 0.0]);
        labels.push(usize::from(x >= 10.0));
    }
    let data = Mat::from_rows(&rows);
    let trace = Mat::from_rows(
        &(0..10)
            .map(|t| vec![2.0 * t as f64 + 0.5, 0.0, 0.0, 0.0])
            .collect::<Vec<_>>(),
    );
    let truth = [0, 0, 0, 0, 0, 1, 1, 1, 1, 0];
    let rep = semantic_trace(&trace, &data, &labels, 5, Some(&truth)).unwrap();
    assert_eq!(rep.classes, vec![0, 0, 0, 0, 0, 1, 1, 1, 1, 1]);
    assert_eq!(
        rep.segments,
        vec![
            Segment {
                class: 0,
                start: 0,
                len: 5
            },
            Segment {
                class: 1,
                start: 5,
                len: 5
            }
        ]
    );
    let ag = rep.agreement.as_ref().unwrap();
    assert!((ag.accuracy - 0.9).abs() < 1e-15);
    assert_eq!(ag.confusion, vec![vec![5, 1], vec![0, 4]]);
    // the first principal axis is x (positive), and the projection is centred on the data
    assert!((rep.pca.components.get(0, 0) - 1.0).abs() < 1e-4);
    assert!(rep.pca.explained_variance_ratio[0] > 0.999);
    let mean_x = 199.0 / 20.0;
    for t in 0..10 {
        assert!((rep.projected.get(t, 0) - (2.0 * t as f64 + 0.5 - mean_x)).abs() < 1e-3);
    }
    assert_eq!((rep.data_projected.rows, rep.data_projected.cols), (200, 3));
    assert!(semantic_trace(&Mat::zeros(2, 3), &data, &labels, 5, None).is_err());
    assert!(semantic_trace(&trace, &data, &labels, 5, Some(&truth[..3])).is_err());
}

/// A bar whose middle marker bulges with the bump: its length depends on z.
struct Bulging(BumpDecoder);

impl Decoder for Bulging {
    fn latent_dim(&self) -> usize {
        2
    }
    fn output_dim(&self) -> usize {
        9
    }
    fn decode(&self, z: &Mat) -> Mat {
        let x = self.0.decode(z);
        let mut out = Mat::zeros(z.rows, 9);
        for i in 0..z.rows {
            let (a, b, h) = (x.get(i, 0), x.get(i, 1), x.get(i, 2));
            out.row_mut(i)
                .copy_from_slice(&[a, b, 0.0, a + 0.5, b, h, a + 1.0, b, 0.0]);
        }
        out
    }
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        let mut s = Mat::zeros(v.rows, 3);
        for i in 0..v.rows {
            let r = v.row(i);
            s.row_mut(i)
                .copy_from_slice(&[r[0] + r[3] + r[6], r[1] + r[4] + r[7], r[5]]);
        }
        self.0.pullback(z, &s)
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        self.0
            .jacobian(z)
            .into_iter()
            .map(|j| {
                let (r0, r1, r2) = (j.row(0).to_vec(), j.row(1).to_vec(), j.row(2).to_vec());
                let zero = vec![0.0; 2];
                Mat::from_rows(&[
                    r0.clone(),
                    r1.clone(),
                    zero.clone(),
                    r0.clone(),
                    r1.clone(),
                    r2,
                    r0,
                    r1,
                    zero,
                ])
            })
            .collect()
    }
}

#[test]
fn drift_comparison_counts_every_pair() {
    let (codes, labels) = grid(12, -2.0, 2.0);
    let dec = Bulging(BumpDecoder::single(vec![0.0, 0.0], 1.0, 0.7));
    let cfg = PlanConfig {
        steps: 12,
        k: 6,
        ..PlanConfig::default()
    };
    let planner = Planner::new(&dec, &codes, Some(&labels), ShapeKind::Markers, &cfg).unwrap();
    let pairs = random_pairs(codes.rows, 8, 3).unwrap();
    let d = planner.compare_drift(&pairs);
    assert_eq!(d.pairs + d.skipped.len(), 8);
    assert!(d.geodesic_below_linear + d.ties <= d.pairs);
    assert!(d.linear_mean_drift > 0.0 && d.geodesic_mean_drift >= 0.0);
    assert!(d.geodesic_not_longer >= d.pairs - 1, "{d:?}");
}

#[test]
fn random_pairs_are_seeded_and_distinct() {
    let a = random_pairs(50, 100, 7).unwrap();
    assert_eq!(a, random_pairs(50, 100, 7).unwrap());
    assert_ne!(a, random_pairs(50, 100, 8).unwrap());
    assert!(a.iter().all(|&(x, y)| x != y && x < 50 && y < 50));
    assert!(random_pairs(1, 3, 0).is_err());
}
