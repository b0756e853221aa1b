//! Every figure written as PNG and SVG: the PNG decodes with the promised size,
//! is not blank and contains the expected colours; the SVG carries the title;
//! bad input and bad paths are errors, not panics.

use std::collections::HashSet;
use std::f64::consts::PI;
use std::path::Path;

use lasesom_viz::*;

fn rgb_image(path: &Path) -> image::RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{} does not decode: {e}", path.display()))
        .to_rgb8()
}

/// Decodes the PNG, checks its size and that it is a real drawing.
fn check_png(info: &FigureInfo, size: Option<(u32, u32)>) -> image::RgbImage {
    let img = rgb_image(&info.path);
    assert_eq!((img.width(), img.height()), (info.width, info.height));
    if let Some(s) = size {
        assert_eq!((img.width(), img.height()), s);
    }
    let colours: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert!(
        colours.len() >= 8,
        "only {} distinct colours",
        colours.len()
    );
    let ink = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(
        ink as f64 > 0.005 * (img.width() * img.height()) as f64,
        "almost blank: {ink} pixels"
    );
    // The title is drawn (bundled font works): dark pixels in the top 60 rows.
    let dark_top = (0..60.min(img.height()))
        .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100))
        .count();
    assert!(
        dark_top > 30,
        "no title text found ({dark_top} dark pixels)"
    );
    img
}

fn has_colour(img: &image::RgbImage, c: [u8; 3]) -> bool {
    img.pixels().any(|p| p.0 == c)
}

fn check_svg(path: &Path, title: &str) {
    let s = std::fs::read_to_string(path).unwrap();
    assert!(
        s.starts_with("<svg"),
        "not an svg: {}",
        &s[..s.len().min(40)]
    );
    assert!(s.contains(title), "title '{title}' missing from svg");
}

fn no_temp_files(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".lasesom-viz-"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

fn invalid(r: Result<FigureInfo, VizError>) -> String {
    match r {
        Err(e @ VizError::InvalidInput { .. }) => e.to_string(),
        other => panic!("expected InvalidInput, got {other:?}"),
    }
}

fn bar(arch: f64, s: f64) -> Shape {
    (0..15)
        .map(|i| {
            let t = i as f64 / 14.0;
            [
                0.5 * t,
                0.02 * t,
                arch * 0.1 * (PI * t).sin() + s * 0.08 * (2.0 * PI * t).sin(),
            ]
        })
        .collect()
}

fn sheet(bend: f64) -> Shape {
    (0..200)
        .map(|i| {
            let (a, b) = ((i % 20) as f64 / 19.0 - 0.5, (i / 20) as f64 / 9.0 - 0.5);
            [0.3 * a, 0.2 * b, bend * 0.08 * (PI * a).cos()]
        })
        .collect()
}

const TAB_BLUE: [u8; 3] = [31, 119, 180];
const TAB_ORANGE: [u8; 3] = [255, 127, 14];

#[test]
fn loss_curves_png_svg_and_log_axis() {
    let dir = tempfile::tempdir().unwrap();
    let train = Series::from_values(
        "train",
        1.0,
        &(0..50)
            .map(|e| (-(e as f64) / 10.0).exp())
            .collect::<Vec<_>>(),
    );
    let val = Series::from_values(
        "validation",
        1.0,
        &(0..50)
            .map(|e| 1.2 * (-(e as f64) / 12.0).exp())
            .collect::<Vec<_>>(),
    );
    for log in [false, true] {
        let png = loss_curves(
            dir.path().join(format!("loss{log}.png")),
            "Loss curves",
            &[train.clone(), val.clone()],
            log,
        )
        .unwrap();
        let img = check_png(&png, Some(CHART_SIZE));
        assert!(has_colour(&img, TAB_BLUE) && has_colour(&img, TAB_ORANGE));
        let svg = dir.path().join(format!("loss{log}.svg"));
        let info = loss_curves(&svg, "Loss curves", &[train.clone(), val.clone()], log).unwrap();
        assert_eq!((info.width, info.height), CHART_SIZE);
        check_svg(&svg, "Loss curves");
        let s = std::fs::read_to_string(&svg).unwrap();
        assert!(s.contains("validation") && s.contains("epoch"));
        if log {
            assert!(s.contains("loss (log scale)"));
        }
    }
    no_temp_files(dir.path());
}

#[test]
fn line_chart_bad_input_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.png");
    let ok = Series::new("a", vec![(1.0, 0.5), (2.0, 0.7)]);
    let chart = |series: Vec<Series>| LineChart {
        title: "t".into(),
        series,
        ..Default::default()
    };
    assert!(invalid(line_chart(&p, &chart(vec![]))).contains("no series"));
    assert!(
        invalid(line_chart(&p, &chart(vec![Series::new("e", vec![])])))
            .contains("'e' has no points")
    );
    let nan = Series::new("n", vec![(1.0, f64::NAN)]);
    assert!(invalid(line_chart(&p, &chart(vec![ok.clone(), nan]))).contains("not finite"));
    let inf = Series::new("i", vec![(f64::INFINITY, 1.0)]);
    invalid(line_chart(&p, &chart(vec![inf])));
    let zero = Series::new("z", vec![(1.0, 0.0)]);
    assert!(invalid(loss_curves(&p, "t", &[zero], true)).contains("log axis"));
    let mut c = chart(vec![ok.clone()]);
    c.y_range = Some((1.0, 1.0));
    invalid(line_chart(&p, &c));
    c.y_range = Some((-1.0, 1.0));
    c.log_y = true;
    invalid(line_chart(&p, &c));
    // A fixed range and a single point are fine.
    c.log_y = false;
    c.y_range = Some((0.0, 1.0));
    check_png(&line_chart(&p, &c).unwrap(), Some(CHART_SIZE));
    let single = chart(vec![Series::new("one", vec![(3.0, 3.0)])]);
    line_chart(dir.path().join("one.png"), &single).unwrap();
    assert!(!dir.path().join("x.png").exists());
}

#[test]
fn line_chart_general_svg_has_labels() {
    let dir = tempfile::tempdir().unwrap();
    let series = (0..3)
        .map(|c| {
            Series::new(
                format!("class {c}"),
                (1..=10)
                    .map(|h| (h as f64, 1.0 - 0.5 / (h + c) as f64))
                    .collect(),
            )
        })
        .collect();
    let chart = LineChart {
        title: "R2 against harmonics".into(),
        x_label: "harmonics".into(),
        y_label: "R2".into(),
        series,
        y_range: Some((0.0, 1.0)),
        log_y: false,
    };
    let svg = dir.path().join("r2.svg");
    line_chart(&svg, &chart).unwrap();
    check_svg(&svg, "R2 against harmonics");
    let s = std::fs::read_to_string(&svg).unwrap();
    assert!(s.contains("harmonics") && s.contains("class 2"));
    check_png(
        &line_chart(dir.path().join("r2.png"), &chart).unwrap(),
        Some(CHART_SIZE),
    );
}

fn blobs(dim: usize) -> LatentMap {
    let mut points = Vec::new();
    let mut labels = Vec::new();
    for i in 0..300 {
        let c = i % 3;
        let a = 2.0 * PI * c as f64 / 3.0 + 0.01 * i as f64;
        let mut p = vec![2.0 * a.cos(), 2.0 * a.sin()];
        if dim == 3 {
            p.push(c as f64);
        }
        points.push(p);
        labels.push(c);
    }
    let trace: Vec<Vec<f64>> = (0..40)
        .map(|t| {
            let u = t as f64 / 39.0;
            let mut p = vec![2.0 * u - 1.0, u * u];
            if dim == 3 {
                p.push(u);
            }
            p
        })
        .collect();
    let path: Vec<Vec<f64>> = (0..8)
        .map(|t| {
            let u = t as f64 / 7.0;
            let mut p = vec![-1.0 + u, 1.0];
            if dim == 3 {
                p.push(0.5);
            }
            p
        })
        .collect();
    LatentMap {
        title: "Latent map test".into(),
        points,
        labels,
        axes: vec![],
        class_names: vec!["line".into(), "arch".into(), "helix".into()],
        trace_labels: Some((0..40).map(|t| t % 3).collect()),
        trace: Some(trace),
        trace_episodes: None,
        paths: vec![("geodesic".into(), path)],
    }
}

#[test]
fn latent_map_2d_and_3d() {
    let dir = tempfile::tempdir().unwrap();
    for (dim, size) in [(2, LATENT_SIZE_2D), (3, LATENT_SIZE_3D)] {
        let m = blobs(dim);
        let img = check_png(
            &latent_map(dir.path().join(format!("m{dim}.png")), &m).unwrap(),
            Some(size),
        );
        // Legend swatches are drawn in the full class colours.
        assert!(has_colour(&img, TAB_BLUE) && has_colour(&img, TAB_ORANGE));
        let svg = dir.path().join(format!("m{dim}.svg"));
        latent_map(&svg, &m).unwrap();
        check_svg(&svg, "Latent map test");
        let s = std::fs::read_to_string(&svg).unwrap();
        assert!(s.contains("geodesic") && s.contains("trace start") && s.contains("helix"));
        if dim == 3 {
            assert!(s.contains("z3"));
        }
    }
    // Without trace and paths.
    let mut m = blobs(2);
    m.trace = None;
    m.trace_labels = None;
    m.paths.clear();
    check_png(
        &latent_map(dir.path().join("plain.png"), &m).unwrap(),
        Some(LATENT_SIZE_2D),
    );
}

#[test]
fn latent_map_bad_input_is_an_error() {
    let p = tempfile::tempdir().unwrap().path().join("m.png");
    let mut m = blobs(2);
    m.labels.pop();
    assert!(invalid(latent_map(&p, &m)).contains("labels for"));
    let mut m = blobs(2);
    m.labels[5] = 3;
    assert!(invalid(latent_map(&p, &m)).contains("class names"));
    let mut m = blobs(2);
    m.points[7] = vec![1.0, 2.0, 3.0];
    assert!(invalid(latent_map(&p, &m)).contains("dimension"));
    let mut m = blobs(2);
    m.points[7][1] = f64::NAN;
    invalid(latent_map(&p, &m));
    let mut m = blobs(2);
    (m.trace, m.trace_labels) = (None, None);
    m.paths.clear();
    m.points = m
        .points
        .iter()
        .map(|q| vec![q[0], q[1], 0.0, 0.0])
        .collect();
    let live = tempfile::tempdir().unwrap();
    let info = latent_map(live.path().join("pairs.png"), &m).expect("4-D codes: a pairs panel");
    check_png(&info, None);
    m.points = m.points.iter().map(|q| vec![q[0]; 7]).collect();
    assert!(invalid(latent_map(&p, &m)).contains("2 to 6 coordinates"));
    let mut m = blobs(2);
    m.axes = vec!["only one".into()];
    assert!(invalid(latent_map(&p, &m)).contains("axis names"));
    let mut m = blobs(2);
    m.trace_episodes = Some(vec![0; 39]);
    assert!(invalid(latent_map(&p, &m)).contains("episode ids"));
    let mut m = blobs(2);
    m.trace_episodes = Some((0..40).map(|t| usize::from(t % 20 >= 10)).collect());
    assert!(invalid(latent_map(&p, &m)).contains("comes back"));
    let mut m = blobs(2);
    m.trace = None;
    m.trace_labels = None;
    m.trace_episodes = Some(vec![0; 40]);
    invalid(latent_map(&p, &m));
    let mut m = blobs(2);
    m.points.clear();
    m.labels.clear();
    invalid(latent_map(&p, &m));
    let mut m = blobs(2);
    m.trace_labels.as_mut().unwrap().pop();
    invalid(latent_map(&p, &m));
    let mut m = blobs(2);
    m.trace = Some(vec![]);
    invalid(latent_map(&p, &m));
    let mut m = blobs(2);
    m.trace = None;
    invalid(latent_map(&p, &m));
    let mut m = blobs(2);
    m.paths[0].1.clear();
    invalid(latent_map(&p, &m));
    let mut m = blobs(2);
    m.paths[0].1[0] = vec![f64::INFINITY, 0.0];
    invalid(latent_map(&p, &m));
}

fn rows_markers() -> Vec<ShapeRow> {
    vec![
        ShapeRow {
            label: "shortest path".into(),
            subtitle: "L = 0.5".into(),
            shapes: (0..4).map(|k| bar(0.3 * k as f64, 0.0)).collect(),
        },
        ShapeRow {
            label: "geodesic".into(),
            subtitle: "L = 0.4".into(),
            shapes: (0..6)
                .map(|k| bar(0.2 * k as f64, 0.1 * k as f64))
                .collect(),
        },
    ]
}

#[test]
fn shape_sequences_markers_and_clouds() {
    let dir = tempfile::tempdir().unwrap();
    let seq = ShapeSequences {
        title: "Planned sequences".into(),
        rows: rows_markers(),
        style: ShapeKind::Markers.into(),
    };
    let info = shape_sequences(dir.path().join("s.png"), &seq).unwrap();
    let img = check_png(&info, None);
    // Viridis start colour of the ramp (first panel of each row).
    assert!(has_colour(&img, [68, 1, 84]));
    let svg = dir.path().join("s.svg");
    let info_svg = shape_sequences(&svg, &seq).unwrap();
    assert_eq!((info.width, info.height), (info_svg.width, info_svg.height));
    check_svg(&svg, "Planned sequences");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("L = 0.4"));

    let clouds = ShapeSequences {
        title: "Cloud sequences".into(),
        rows: vec![ShapeRow {
            label: "linear".into(),
            subtitle: String::new(),
            shapes: (0..5).map(|k| sheet(0.25 * k as f64)).collect(),
        }],
        style: ShapeStyle {
            kind: ShapeKind::Cloud,
            view: View {
                azimuth_deg: -45.0,
                elevation_deg: 40.0,
            },
            center_each: false,
        },
    };
    check_png(
        &shape_sequences(dir.path().join("c.png"), &clouds).unwrap(),
        None,
    );
    shape_sequences(dir.path().join("c.svg"), &clouds).unwrap();
    check_svg(&dir.path().join("c.svg"), "Cloud sequences");
    // Degenerate shapes (one point, a segment seen end-on) are drawn, not rejected.
    let degenerate = ShapeSequences {
        title: "Degenerate".into(),
        rows: vec![ShapeRow {
            label: "dots".into(),
            subtitle: String::new(),
            shapes: vec![vec![[0.0, 0.0, 0.0]], vec![[1.0, 1.0, 1.0]]],
        }],
        style: ShapeKind::Markers.into(),
    };
    check_png(
        &shape_sequences(dir.path().join("d.png"), &degenerate).unwrap(),
        None,
    );
    no_temp_files(dir.path());
}

#[test]
fn shape_figures_bad_input_is_an_error() {
    let p = tempfile::tempdir().unwrap().path().join("s.png");
    let mk = |rows: Vec<ShapeRow>| ShapeSequences {
        title: "t".into(),
        rows,
        style: ShapeKind::Markers.into(),
    };
    assert!(invalid(shape_sequences(&p, &mk(vec![]))).contains("no rows"));
    let empty_row = ShapeRow {
        label: "r".into(),
        subtitle: String::new(),
        shapes: vec![],
    };
    assert!(invalid(shape_sequences(&p, &mk(vec![empty_row]))).contains("('r') has no shapes"));
    let empty_shape = ShapeRow {
        label: "r".into(),
        subtitle: String::new(),
        shapes: vec![bar(0.0, 0.0), vec![]],
    };
    assert!(invalid(shape_sequences(&p, &mk(vec![empty_shape]))).contains("shape 1: no points"));
    let mut bad = bar(0.0, 0.0);
    bad[3][2] = f64::NAN;
    let nan = ShapeRow {
        label: "r".into(),
        subtitle: String::new(),
        shapes: vec![bad.clone()],
    };
    assert!(invalid(shape_sequences(&p, &mk(vec![nan]))).contains("point 3 is not finite"));

    invalid(contact_sheet(&p, "t", &[], ShapeKind::Markers));
    invalid(contact_sheet(
        &p,
        "t",
        &[("a".into(), vec![])],
        ShapeKind::Markers,
    ));
    invalid(contact_sheet(
        &p,
        "t",
        &[("a".into(), vec![bad.clone()])],
        ShapeKind::Cloud,
    ));

    invalid(semantic_grid(&p, "t", &[], ShapeKind::Markers));
    let dim = |raw: Shape, inc: Vec<Shape>| SemanticDim {
        label: "z1".into(),
        increasing: inc,
        decreasing: vec![],
        raw,
    };
    assert!(invalid(semantic_grid(
        &p,
        "t",
        &[dim(vec![], vec![])],
        ShapeKind::Markers
    ))
    .contains("raw shape"));
    assert!(invalid(semantic_grid(
        &p,
        "t",
        &[dim(bar(0.0, 0.0), vec![bad])],
        ShapeKind::Markers
    ))
    .contains("increasing shape 0"));
    assert!(!p.exists());
}

#[test]
fn contact_sheet_uses_class_colours() {
    let dir = tempfile::tempdir().unwrap();
    let classes: Vec<(String, Vec<Shape>)> = vec![
        (
            "line".into(),
            (0..3).map(|k| bar(0.02 * k as f64, 0.0)).collect(),
        ),
        (
            "arch".into(),
            (0..3).map(|k| bar(0.8 + 0.1 * k as f64, 0.0)).collect(),
        ),
        (
            "S-shape".into(),
            (0..2).map(|k| bar(0.0, 0.8 + 0.1 * k as f64)).collect(),
        ),
    ];
    let img = check_png(
        &contact_sheet(
            dir.path().join("cs.png"),
            "Contact sheet",
            &classes,
            ShapeKind::Markers,
        )
        .unwrap(),
        None,
    );
    assert!(
        has_colour(&img, TAB_BLUE)
            && has_colour(&img, TAB_ORANGE)
            && has_colour(&img, [44, 160, 44])
    );
    let svg = dir.path().join("cs.svg");
    contact_sheet(&svg, "Contact sheet", &classes, ShapeKind::Markers).unwrap();
    check_svg(&svg, "Contact sheet");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("S-shape"));
    let clouds: Vec<(String, Vec<Shape>)> = vec![
        ("flat".into(), vec![sheet(0.0), sheet(0.1)]),
        ("bent".into(), vec![sheet(1.0)]),
    ];
    check_png(
        &contact_sheet(
            dir.path().join("cc.png"),
            "Cloud sheet",
            &clouds,
            ShapeKind::Cloud,
        )
        .unwrap(),
        None,
    );
}

#[test]
fn semantic_grid_raw_increasing_decreasing_colours() {
    let dir = tempfile::tempdir().unwrap();
    let dims: Vec<SemanticDim> = (0..5)
        .map(|d| {
            let at = |t: f64| if d % 2 == 0 { bar(t, 0.0) } else { bar(0.0, t) };
            SemanticDim {
                label: format!("z{}", d + 1),
                raw: at(0.0),
                increasing: (1..=4).map(|k| at(0.25 * k as f64)).collect(),
                decreasing: (1..=4).map(|k| at(-0.25 * k as f64)).collect(),
            }
        })
        .collect();
    let img = check_png(
        &semantic_grid(
            dir.path().join("g.png"),
            "Semantic grid",
            &dims,
            ShapeKind::Markers,
        )
        .unwrap(),
        None,
    );
    // Far ends in full red / blue, raw in black.
    assert!(
        has_colour(&img, [210, 30, 30])
            && has_colour(&img, [30, 80, 210])
            && has_colour(&img, [0, 0, 0])
    );
    let svg = dir.path().join("g.svg");
    semantic_grid(&svg, "Semantic grid", &dims, ShapeKind::Markers).unwrap();
    check_svg(&svg, "Semantic grid");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("z5"));
    // Clouds, and a dimension without traversal shapes.
    let cd = vec![
        SemanticDim {
            label: "d1".into(),
            raw: sheet(0.0),
            increasing: vec![sheet(0.5)],
            decreasing: vec![sheet(-0.5)],
        },
        SemanticDim {
            label: "d2".into(),
            raw: sheet(0.2),
            increasing: vec![],
            decreasing: vec![],
        },
    ];
    check_png(
        &semantic_grid(
            dir.path().join("gc.png"),
            "Cloud grid",
            &cd,
            ShapeKind::Cloud,
        )
        .unwrap(),
        None,
    );
}

#[test]
fn confusion_matrix_and_bar_chart() {
    let dir = tempfile::tempdir().unwrap();
    let cm = ConfusionMatrix {
        title: "Confusion matrix".into(),
        class_names: vec!["line".into(), "arch".into(), "helix".into()],
        counts: vec![vec![50, 2, 0], vec![1, 40, 3], vec![0, 0, 47]],
    };
    check_png(
        &confusion_matrix(dir.path().join("cm.png"), &cm).unwrap(),
        None,
    );
    let svg = dir.path().join("cm.svg");
    confusion_matrix(&svg, &cm).unwrap();
    check_svg(&svg, "Confusion matrix");
    let s = std::fs::read_to_string(&svg).unwrap();
    // 137 of 143 correct.
    assert!(
        s.contains("accuracy 95.8 % (137 of 143)"),
        "accuracy line missing"
    );
    let mut bad = cm.clone();
    bad.counts[1].pop();
    invalid(confusion_matrix(dir.path().join("b.png"), &bad));
    bad.counts = vec![vec![0; 3]; 3];
    invalid(confusion_matrix(dir.path().join("b.png"), &bad));
    bad.counts = vec![vec![1; 3]; 2];
    invalid(confusion_matrix(dir.path().join("b.png"), &bad));

    let bars = BarChart {
        title: "Accuracy per data set".into(),
        y_label: "accuracy".into(),
        categories: vec!["bar".into(), "sheet".into()],
        series: vec![
            ("features".into(), vec![0.9, 0.8]),
            ("latent".into(), vec![0.95, 0.85]),
        ],
        y_range: None,
    };
    let img = check_png(
        &bar_chart(dir.path().join("bars.png"), &bars).unwrap(),
        Some(BAR_SIZE),
    );
    assert!(has_colour(&img, TAB_BLUE) && has_colour(&img, TAB_ORANGE));
    let svg = dir.path().join("bars.svg");
    bar_chart(&svg, &bars).unwrap();
    check_svg(&svg, "Accuracy per data set");
    let mut b = bars.clone();
    b.series[1].1.push(1.0);
    invalid(bar_chart(dir.path().join("b.png"), &b));
    let mut b = bars.clone();
    b.series[0].1[0] = f64::NAN;
    invalid(bar_chart(dir.path().join("b.png"), &b));
    let mut b = bars.clone();
    b.categories.clear();
    invalid(bar_chart(dir.path().join("b.png"), &b));
    let mut b = bars;
    b.series.clear();
    invalid(bar_chart(dir.path().join("b.png"), &b));
    assert!(!dir.path().join("b.png").exists());
}

#[test]
fn bad_output_paths_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let s = [Series::new("a", vec![(0.0, 1.0), (1.0, 2.0)])];
    let missing = dir.path().join("no/such/dir/f.png");
    match loss_curves(&missing, "t", &s, false) {
        Err(e @ VizError::BadPath { .. }) => assert!(
            e.to_string().contains("no/such/dir/f.png") && e.to_string().contains("does not exist")
        ),
        other => panic!("{other:?}"),
    }
    let as_dir = dir.path().join("taken.png");
    std::fs::create_dir(&as_dir).unwrap();
    match loss_curves(&as_dir, "t", &s, false) {
        Err(e @ VizError::BadPath { .. }) => {
            assert!(e.to_string().contains("taken.png") && e.to_string().contains("directory"))
        }
        other => panic!("{other:?}"),
    }
    match loss_curves(dir.path().join("f.jpg"), "t", &s, false) {
        Err(e @ VizError::UnsupportedFormat { .. }) => assert!(e.to_string().contains("f.jpg")),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        loss_curves(dir.path().join("noext"), "t", &s, false),
        Err(VizError::UnsupportedFormat { .. })
    ));
    // Upper-case extensions work; an existing figure is replaced.
    let p = dir.path().join("F.PNG");
    std::fs::write(&p, b"old").unwrap();
    check_png(
        &loss_curves(&p, "Replaced", &s, false).unwrap(),
        Some(CHART_SIZE),
    );
    assert_eq!(
        Format::from_path(Path::new("a/b.Svg")).unwrap(),
        Format::Svg
    );
    no_temp_files(dir.path());
}

#[test]
fn extreme_line_chart_values_do_not_hang() {
    let dir = tempfile::tempdir().unwrap();
    let huge = vec![Series::new("huge", vec![(-1e300, -1e300), (1e300, 1e300)])];
    let chart = LineChart {
        title: "Huge".into(),
        series: huge,
        ..Default::default()
    };
    check_png(
        &line_chart(dir.path().join("h.png"), &chart).unwrap(),
        Some(CHART_SIZE),
    );
    let tiny = [Series::new("tiny", vec![(0.0, 1e-300), (1e-300, 2e-300)])];
    loss_curves(dir.path().join("t.png"), "Tiny", &tiny, true).unwrap();
    loss_curves(dir.path().join("t2.svg"), "Tiny", &tiny, false).unwrap();
    let offset = [Series::new(
        "offset",
        vec![(1e15, 1e200), (1e15 + 1.0, 1e200 * (1.0 + 1e-15))],
    )];
    loss_curves(dir.path().join("o.png"), "Offset", &offset, false).unwrap();
    let narrow = LineChart {
        title: "Narrow".into(),
        series: tiny.to_vec(),
        y_range: Some((1.0, 1.0 + 1e-15)),
        log_y: true,
        ..Default::default()
    };
    line_chart(dir.path().join("n.png"), &narrow).unwrap();
    let narrow = LineChart {
        log_y: false,
        ..narrow
    };
    line_chart(dir.path().join("n2.png"), &narrow).unwrap();
    // Beyond the limit: an error, not an endless tick loop.
    let over = vec![Series::new("over", vec![(-1e308, 0.0), (1e308, 1.0)])];
    let chart = LineChart {
        title: "Over".into(),
        series: over,
        ..Default::default()
    };
    assert!(invalid(line_chart(dir.path().join("x.png"), &chart)).contains("1e300"));
}

#[test]
fn extreme_latent_map_values_do_not_hang() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = LatentMap {
        title: "Huge map".into(),
        points: vec![vec![-1e300, 0.0], vec![1e300, 1e-300]],
        labels: vec![0, 0],
        class_names: vec!["a".into()],
        ..Default::default()
    };
    latent_map(dir.path().join("m.png"), &m).unwrap();
    m.points[0][0] = -1e308;
    invalid(latent_map(dir.path().join("o.png"), &m));
}

#[test]
fn extreme_shapes_do_not_hang() {
    let dir = tempfile::tempdir().unwrap();
    let seq = ShapeSequences {
        title: "Huge shapes".into(),
        rows: vec![ShapeRow {
            label: "r".into(),
            subtitle: String::new(),
            shapes: vec![vec![[1e308, -1e308, 1e308], [-1e308, 1e308, 0.0]]],
        }],
        style: ShapeStyle {
            center_each: false,
            ..ShapeKind::Cloud.into()
        },
    };
    shape_sequences(dir.path().join("s.png"), &seq).unwrap();
}

#[test]
fn extreme_bars_do_not_hang() {
    let dir = tempfile::tempdir().unwrap();
    let bars = BarChart {
        title: "Huge bars".into(),
        categories: vec!["a".into(), "b".into()],
        series: vec![("s".into(), vec![-1e300, 1e300])],
        ..Default::default()
    };
    bar_chart(dir.path().join("b.png"), &bars).unwrap();
    let mut over = bars;
    over.series[0].1[0] = 1e308;
    assert!(invalid(bar_chart(dir.path().join("o.png"), &over)).contains("1e300"));
}
