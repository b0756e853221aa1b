//! Writes one of each figure, as PNG and SVG, into the folder given as first
//! argument (default `gallery/`): `cargo run -p lasesom-viz --example gallery -- /tmp/g`.

use std::f64::consts::PI;
use std::path::PathBuf;

use lasesom_viz::*;
use lasesom_viz::{Shape, ShapeKind};

fn main() -> Result<(), VizError> {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "gallery".into()));
    std::fs::create_dir_all(&dir).expect("create output folder");
    for ext in ["png", "svg"] {
        let out = |name: &str| dir.join(format!("{name}.{ext}"));

        let train = Series::from_values(
            "train",
            1.0,
            &(0..120)
                .map(|e| 0.5 * (-(e as f64) / 25.0).exp() + 2e-3)
                .collect::<Vec<_>>(),
        );
        let val = Series::from_values(
            "validation",
            1.0,
            &(0..120)
                .map(|e| {
                    0.55 * (-(e as f64) / 22.0).exp() + 4e-3 + 1e-3 * (e as f64 * 0.7).sin().abs()
                })
                .collect::<Vec<_>>(),
        );
        loss_curves(
            out("loss_log"),
            "Marker autoencoder: training and validation loss",
            &[train.clone(), val.clone()],
            true,
        )?;
        loss_curves(
            out("loss_lin"),
            "Marker autoencoder: training and validation loss",
            &[train, val],
            false,
        )?;

        let classes = ["line", "arch", "S-shape", "helix"];
        let series = classes
            .iter()
            .enumerate()
            .map(|(c, n)| {
                Series::new(
                    *n,
                    (1..=12)
                        .map(|h| (h as f64, 1.0 - 0.9 * (-(h as f64) / (1.0 + c as f64)).exp()))
                        .collect(),
                )
            })
            .collect();
        line_chart(
            out("r2"),
            &LineChart {
                title: "Fourier descriptor fit: R² against harmonics".into(),
                x_label: "harmonics".into(),
                y_label: "R²".into(),
                series,
                y_range: Some((0.0, 1.02)),
                log_y: false,
            },
        )?;

        // Latent map: 7 Gaussian blobs in 2-D and 3-D, a trace and two paths.
        let names: Vec<String> = [
            "line",
            "arch +",
            "arch −",
            "S +",
            "S −",
            "helix +",
            "helix −",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut pts2 = Vec::new();
        let mut pts3 = Vec::new();
        let mut labels = Vec::new();
        let mut s = 1u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for i in 0..1400 {
            let c = i % 7;
            let a = 2.0 * PI * c as f64 / 7.0;
            pts2.push(vec![3.0 * a.cos() + rnd(), 3.0 * a.sin() + rnd()]);
            pts3.push(vec![
                3.0 * a.cos() + rnd(),
                3.0 * a.sin() + rnd(),
                (c as f64 - 3.0) * 0.5 + rnd(),
            ]);
            labels.push(c);
        }
        let trace2: Vec<Vec<f64>> = (0..200)
            .map(|t| {
                let u = t as f64 / 199.0 * 2.0 * PI;
                vec![3.0 * u.cos() * (0.5 + 0.5 * u.sin()), 2.5 * (2.0 * u).sin()]
            })
            .collect();
        let trace_labels: Vec<usize> = (0..200).map(|t| (t / 30) % 7).collect();
        let lin: Vec<Vec<f64>> = (0..10)
            .map(|i| {
                let t = i as f64 / 9.0;
                vec![3.0 * (1.0 - t) - 1.5 * t, 2.6 * t]
            })
            .collect();
        let geo: Vec<Vec<f64>> = (0..10)
            .map(|i| {
                let t = i as f64 / 9.0;
                vec![
                    3.0 * (1.0 - t) - 1.5 * t + 0.8 * (PI * t).sin(),
                    2.6 * t + 0.6 * (PI * t).sin(),
                ]
            })
            .collect();
        latent_map(
            out("latent2d"),
            &LatentMap {
                title: "Latent shape space (AE, foam bar)".into(),
                points: pts2,
                labels: labels.clone(),
                class_names: names.clone(),
                axes: vec![],
                trace: Some(trace2),
                trace_labels: Some(trace_labels),
                trace_episodes: None,
                paths: vec![("linear".into(), lin), ("geodesic".into(), geo)],
            },
        )?;
        let trace3: Vec<Vec<f64>> = (0..100)
            .map(|t| {
                let u = t as f64 / 99.0 * 2.0 * PI;
                vec![3.0 * u.cos(), 3.0 * u.sin(), u.sin()]
            })
            .collect();
        latent_map(
            out("latent3d"),
            &LatentMap {
                title: "Latent shape space, 3-D codes".into(),
                points: pts3,
                labels,
                class_names: names,
                axes: vec![],
                trace: Some(trace3),
                trace_labels: None,
                trace_episodes: None,
                paths: vec![],
            },
        )?;

        // Shapes: a 0.5 m bar with 20 markers bent between a line and an S / helix.
        let bar = |arch: f64, s_amp: f64, helix: f64| -> Shape {
            (0..20)
                .map(|i| {
                    let t = i as f64 / 19.0;
                    [
                        0.5 * t,
                        helix * 0.05 * (2.0 * PI * t).sin(),
                        arch * 0.12 * (PI * t).sin()
                            + s_amp * 0.08 * (2.0 * PI * t).sin()
                            + helix * 0.05 * (2.0 * PI * t).cos(),
                    ]
                })
                .collect()
        };
        let sheet = |bend: f64, twist: f64| -> Shape {
            (0..512)
                .map(|i| {
                    let (a, b) = ((i % 32) as f64 / 31.0 - 0.5, (i / 32) as f64 / 15.0 - 0.5);
                    [
                        0.3 * a,
                        0.2 * b,
                        bend * 0.08 * (PI * a).cos() + twist * 0.1 * a * b,
                    ]
                })
                .collect()
        };
        let n = 9;
        let lerp = |k: usize| k as f64 / (n - 1) as f64;
        let rows = vec![
            ShapeRow {
                label: "shortest path".into(),
                subtitle: "L = 0.412 m".into(),
                shapes: (0..7)
                    .map(|k| bar(0.6 * (k as f64 / 6.0 * 3.0).sin(), k as f64 / 6.0, 0.0))
                    .collect(),
            },
            ShapeRow {
                label: "linear".into(),
                subtitle: "L = 0.377 m".into(),
                shapes: (0..n).map(|k| bar(0.0, lerp(k), 0.0)).collect(),
            },
            ShapeRow {
                label: "geodesic".into(),
                subtitle: "L = 0.351 m".into(),
                shapes: (0..n)
                    .map(|k| bar(0.2 * (PI * lerp(k)).sin(), lerp(k), 0.0))
                    .collect(),
            },
        ];
        shape_sequences(
            out("sequences_markers"),
            &ShapeSequences {
                title: "Foam bar: planned deformations from line to S-shape".into(),
                rows,
                style: ShapeKind::Markers.into(),
            },
        )?;
        let rows = vec![
            ShapeRow {
                label: "shortest path".into(),
                subtitle: "L = 0.93".into(),
                shapes: (0..6)
                    .map(|k| sheet(k as f64 / 5.0, 0.3 * (k % 2) as f64))
                    .collect(),
            },
            ShapeRow {
                label: "linear".into(),
                subtitle: "L = 0.81".into(),
                shapes: (0..n).map(|k| sheet(lerp(k), 0.0)).collect(),
            },
            ShapeRow {
                label: "geodesic".into(),
                subtitle: "L = 0.77".into(),
                shapes: (0..n)
                    .map(|k| sheet(lerp(k), 0.5 * (PI * lerp(k)).sin()))
                    .collect(),
            },
        ];
        shape_sequences(
            out("sequences_cloud"),
            &ShapeSequences {
                title: "Foam sheet: planned deformations".into(),
                rows,
                style: ShapeKind::Cloud.into(),
            },
        )?;
        let classes: Vec<(String, Vec<Shape>)> = vec![
            (
                "line".into(),
                (0..5).map(|k| bar(0.05 * k as f64, 0.0, 0.0)).collect(),
            ),
            (
                "arch".into(),
                (0..5)
                    .map(|k| bar(0.6 + 0.1 * k as f64, 0.0, 0.0))
                    .collect(),
            ),
            (
                "S-shape".into(),
                (0..5)
                    .map(|k| bar(0.0, 0.7 + 0.1 * k as f64, 0.0))
                    .collect(),
            ),
            (
                "helix".into(),
                (0..5)
                    .map(|k| bar(0.0, 0.0, 0.6 + 0.1 * k as f64))
                    .collect(),
            ),
        ];
        contact_sheet(
            out("contact_markers"),
            "Simulated foam bar: samples per class",
            &classes,
            ShapeKind::Markers,
        )?;
        let classes: Vec<(String, Vec<Shape>)> = vec![
            (
                "flat".into(),
                (0..4).map(|k| sheet(0.05 * k as f64, 0.0)).collect(),
            ),
            (
                "bent".into(),
                (0..4).map(|k| sheet(0.7 + 0.1 * k as f64, 0.0)).collect(),
            ),
            (
                "twisted".into(),
                (0..4).map(|k| sheet(0.0, 0.6 + 0.2 * k as f64)).collect(),
            ),
        ];
        contact_sheet(
            out("contact_cloud"),
            "Simulated foam sheet: samples per class",
            &classes,
            ShapeKind::Cloud,
        )?;
        let dims: Vec<SemanticDim> = (0..4)
            .map(|d| {
                let at = |t: f64| match d {
                    0 => bar(t, 0.0, 0.0),
                    1 => bar(0.3, t, 0.0),
                    2 => bar(0.0, 0.2, t),
                    _ => bar(0.3 * t, 0.3 * t, 0.2),
                };
                SemanticDim {
                    label: format!("z{}", d + 1),
                    raw: at(0.1),
                    increasing: (1..=5).map(|k| at(0.1 + 0.2 * k as f64)).collect(),
                    decreasing: (1..=5).map(|k| at(0.1 - 0.2 * k as f64)).collect(),
                }
            })
            .collect();
        semantic_grid(
            out("semantic_markers"),
            "Semantic features of the PCA latent space (foam bar)",
            &dims,
            ShapeKind::Markers,
        )?;
        let dims: Vec<SemanticDim> = (0..3)
            .map(|d| {
                let at = |t: f64| match d {
                    0 => sheet(t, 0.0),
                    1 => sheet(0.0, t),
                    _ => sheet(t, t),
                };
                SemanticDim {
                    label: format!("dimension {}", d + 1),
                    raw: at(0.0),
                    increasing: (1..=3).map(|k| at(0.4 * k as f64)).collect(),
                    decreasing: (1..=3).map(|k| at(-0.4 * k as f64)).collect(),
                }
            })
            .collect();
        semantic_grid(
            out("semantic_cloud"),
            "Semantic features of the PointNet AE (foam sheet)",
            &dims,
            ShapeKind::Cloud,
        )?;

        let names: Vec<String> = [
            "line",
            "arch +",
            "arch −",
            "S +",
            "S −",
            "helix +",
            "helix −",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let counts: Vec<Vec<u64>> = (0..7)
            .map(|t| {
                (0..7)
                    .map(|p| {
                        if t == p {
                            180 + 7 * t as u64
                        } else if (t + 1) % 7 == p {
                            12
                        } else if t == 3 && p == 0 {
                            3
                        } else {
                            0
                        }
                    })
                    .collect()
            })
            .collect();
        confusion_matrix(
            out("confusion"),
            &ConfusionMatrix {
                title: "kNN (k = 5) on AE codes, 10-fold CV".into(),
                class_names: names,
                counts,
            },
        )?;
        bar_chart(
            out("bars"),
            &BarChart {
                title: "kNN accuracy: feature space vs latent space".into(),
                y_label: "accuracy".into(),
                categories: vec![
                    "foam bar".into(),
                    "simulated rod".into(),
                    "simulated sheet".into(),
                ],
                series: vec![
                    ("Fourier features".into(), vec![0.972, 0.991, 0.962]),
                    ("PCA codes".into(), vec![0.964, 0.985, 0.951]),
                    ("AE codes".into(), vec![0.981, 0.934, 0.993]),
                ],
                y_range: Some((0.0, 1.05)),
            },
        )?;
    }
    println!("figures written to {}", dir.display());
    Ok(())
}
