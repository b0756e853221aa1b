//! Figures a reader can trust at a glance: no label cut or hidden, no spikes
//! off wide lines, one line per trace episode, fold spread on CV curves.
//!
//! Most checks read the SVG output, where every label is a `<text>` element
//! and every filled shape a `<rect>` / `<polygon>`: label extents are measured
//! with the same bundled font the figures use.

use std::collections::HashMap;
use std::path::Path;

use lasesom_viz::*;
use plotters::style::{FontStyle, IntoFont};

/// One SVG element: its tag, attributes and text content.
#[derive(Debug)]
struct El {
    tag: String,
    attrs: HashMap<String, String>,
    text: String,
}

impl El {
    fn num(&self, k: &str) -> f64 {
        self.attrs
            .get(k)
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{} has no numeric {k}: {:?}", self.tag, self.attrs))
    }
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

/// The `<text>`, `<rect>` and `<polygon>` elements of an SVG file.
fn svg_elements(path: &Path) -> (f64, f64, Vec<El>) {
    let s = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    let mut rest = s.as_str();
    let mut size = (0.0, 0.0);
    while let Some(i) = rest.find('<') {
        rest = &rest[i + 1..];
        let end = rest.find('>').unwrap();
        let head = &rest[..end];
        let tag: String = head.chars().take_while(|c| c.is_alphanumeric()).collect();
        let mut attrs = HashMap::new();
        let mut a = &head[tag.len()..];
        while let Some(eq) = a.find("=\"") {
            let key = a[..eq].trim().to_string();
            let close = a[eq + 2..].find('"').unwrap();
            attrs.insert(key, unescape(&a[eq + 2..eq + 2 + close]));
            a = &a[eq + 2 + close + 1..];
        }
        rest = &rest[end + 1..];
        let mut text = String::new();
        if tag == "text" {
            let close = rest.find("</text>").unwrap();
            text = unescape(rest[..close].trim());
        }
        if tag == "svg" {
            size = (
                attrs["width"].parse().unwrap(),
                attrs["height"].parse().unwrap(),
            );
        }
        if ["text", "rect", "polygon"].contains(&tag.as_str()) {
            out.push(El { tag, attrs, text });
        }
    }
    (size.0, size.1, out)
}

/// The horizontal extent `[x0, x1]` and vertical centre of a text element,
/// measured with the bundled font (registered by the figure that was drawn).
fn text_box(e: &El) -> (f64, f64, f64, f64) {
    // plotters writes the font size divided by 1.24.
    let size = e.num("font-size") * 1.24;
    let style = if e.attrs.get("font-weight").map(String::as_str) == Some("bold") {
        FontStyle::Bold
    } else {
        FontStyle::Normal
    };
    let font = ("sans-serif", size, style).into_font();
    let (w, h) = font.box_size(&e.text).expect("the bundled font measures");
    let (w, h) = (w as f64, h as f64);
    let x = e.num("x");
    let x0 = match e.attrs["text-anchor"].as_str() {
        "start" => x,
        "middle" => x - w / 2.0,
        _ => x - w,
    };
    (x0, x0 + w, e.num("y"), h)
}

/// Every text lies inside the figure and no text says it was shortened.
fn assert_texts_fit(path: &Path) -> Vec<El> {
    let (w, h, els) = svg_elements(path);
    assert!(w > 0.0 && h > 0.0);
    for e in els.iter().filter(|e| e.tag == "text") {
        assert!(
            !e.text.contains('…'),
            "{}: a label was shortened: {:?}",
            path.display(),
            e.text
        );
        if e.attrs.contains_key("transform") {
            continue; // rotated axis titles: checked by their own test
        }
        let (x0, x1, y, _) = text_box(e);
        assert!(
            x0 >= -0.5 && x1 <= w + 0.5 && (0.0..=h).contains(&y),
            "{}: {:?} spans x {x0:.0}..{x1:.0} (figure width {w}), y {y}",
            path.display(),
            e.text
        );
    }
    els
}

/// Every word of `label` is drawn in some text element.
fn assert_words_drawn(els: &[El], label: &str) {
    let all: Vec<&str> = els
        .iter()
        .filter(|e| e.tag == "text")
        .flat_map(|e| e.text.split_whitespace())
        .collect();
    for w in label.split_whitespace() {
        assert!(all.contains(&w), "word {w:?} of {label:?} is not drawn");
    }
}

fn bar(arch: f64) -> Shape {
    (0..12)
        .map(|i| {
            let t = i as f64 / 11.0;
            [0.4 * t, 0.0, arch * (std::f64::consts::PI * t).sin()]
        })
        .collect()
}

#[test]
fn plan_row_labels_are_not_cut_or_hidden() {
    let dir = tempfile::tempdir().unwrap();
    let labels = [
        (
            "shortest path (S_high)",
            "arc length 0.1234 m · length change max 12.3 %",
        ),
        (
            "linear (G_high before refinement)",
            "arc length 0.0881 m · length change max 1.2 %",
        ),
        (
            "geodesic (Alg. 1 from the line)",
            "arc length 0.0879 m · length change max 1.1 %",
        ),
        (
            "geodesic from the graph path",
            "arc length 0.0879 m · extent change max 0.4 %",
        ),
    ];
    let rows: Vec<ShapeRow> = labels
        .iter()
        .map(|(l, s)| ShapeRow {
            label: l.to_string(),
            subtitle: s.to_string(),
            shapes: (0..8).map(|k| bar(0.02 * k as f64)).collect(),
        })
        .collect();
    let seq = ShapeSequences {
        title: "Latent shape planning (marker-ae): decoded shape sequences".into(),
        rows,
        style: ShapeKind::Markers.into(),
    };
    let svg = dir.path().join("plan.svg");
    shape_sequences(&svg, &seq).unwrap();
    let els = assert_texts_fit(&svg);
    for (l, s) in labels {
        assert_words_drawn(&els, l);
        assert_words_drawn(&els, s);
    }
    // No label runs into a shape panel (the panels are filled #FAFAFA).
    let cells: Vec<&El> = els
        .iter()
        .filter(|e| e.tag == "rect" && e.attrs.get("fill").map(String::as_str) == Some("#FAFAFA"))
        .collect();
    assert_eq!(cells.len(), 32);
    for t in els.iter().filter(|e| e.tag == "text") {
        let (x0, x1, y, _) = text_box(t);
        for c in &cells {
            let (cx, cy) = (c.num("x"), c.num("y"));
            let (cw, ch) = (c.num("width"), c.num("height"));
            let inside_y = y >= cy && y <= cy + ch;
            let overlap_x = x1 > cx && x0 < cx + cw;
            // panel numbers are drawn inside their panel on purpose
            let own_number = t.text.parse::<usize>().is_ok() && x0 >= cx;
            assert!(
                !(inside_y && overlap_x) || own_number,
                "label {:?} ({x0:.0}..{x1:.0}, y {y}) runs into a panel at x {cx}..{}",
                t.text,
                cx + cw
            );
        }
    }
}

#[test]
fn legends_and_titles_are_not_cut() {
    let dir = tempfile::tempdir().unwrap();
    let names = [
        "Fourier coefficients, N = 3 (pose ends + length; group folds)",
        "latent space (marker-ae, k = 4; pose ends + length; group folds)",
    ];
    let chart = CvChart {
        title: "kNN cross-validated accuracy vs k, a title long enough to need a smaller font or two lines of text".into(),
        x_label: "k (neighbours)".into(),
        y_label: "accuracy".into(),
        curves: names
            .iter()
            .enumerate()
            .map(|(c, n)| CvCurve {
                name: n.to_string(),
                x: (1..=30).map(f64::from).collect(),
                fold_scores: (0..30)
                    .map(|k| (0..5).map(|f| 0.96 + 0.001 * (k + f + c) as f64).collect())
                    .collect(),
            })
            .collect(),
    };
    let svg = dir.path().join("cv.svg");
    cv_chart(&svg, &chart).unwrap();
    let els = assert_texts_fit(&svg);
    for n in names {
        assert_words_drawn(&els, n);
    }
    assert_words_drawn(&els, &chart.title);

    let line = LineChart {
        title: "R2".into(),
        x_label: "x".into(),
        y_label: "y".into(),
        series: names
            .iter()
            .map(|n| Series::from_values(*n, 1.0, &[0.1, 0.2, 0.3]))
            .collect(),
        ..LineChart::default()
    };
    let svg = dir.path().join("line.svg");
    line_chart(&svg, &line).unwrap();
    let els = assert_texts_fit(&svg);
    for n in names {
        assert_words_drawn(&els, n);
    }
}

#[test]
fn cv_chart_draws_the_fold_range_as_a_band() {
    let dir = tempfile::tempdir().unwrap();
    // Fold scores 0.90 .. 0.98 around a mean of 0.94 at every k.
    let chart = CvChart {
        title: "CV".into(),
        x_label: "k".into(),
        y_label: "accuracy".into(),
        curves: vec![CvCurve {
            name: "latent".into(),
            x: (1..=10).map(f64::from).collect(),
            fold_scores: (0..10)
                .map(|_| vec![0.90, 0.92, 0.94, 0.96, 0.98])
                .collect(),
        }],
    };
    let svg = dir.path().join("cv.svg");
    cv_chart(&svg, &chart).unwrap();
    let (_, _, els) = svg_elements(&svg);
    // The band: one polygon of 2 × 10 vertices, pale blue.
    let band: Vec<&El> = els
        .iter()
        .filter(|e| e.tag == "polygon" && e.attrs["points"].split_whitespace().count() == 20)
        .collect();
    assert_eq!(band.len(), 1, "one band polygon");
    let ys: Vec<f64> = band[0].attrs["points"]
        .split_whitespace()
        .map(|p| p.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    let (top, bottom) = ys
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &y| (a.min(y), b.max(y)));
    // Its height is the fold range: (0.98 − 0.90) of the axis span, which
    // (5 % padding each side) is 0.08 × 1.1: ≈ 91 % of the plot height.
    let axis_ticks: Vec<f64> = els
        .iter()
        .filter(|e| e.tag == "text" && e.text.starts_with("0.9"))
        .map(|e| e.num("y"))
        .collect();
    assert!(axis_ticks.len() >= 3, "y tick labels: {axis_ticks:?}");
    assert!(bottom - top > 300.0, "band spans {top}..{bottom}");
    let info = cv_chart(dir.path().join("cv.png"), &chart).unwrap();
    assert_eq!((info.width, info.height), CHART_SIZE);

    let mut bad = chart.clone();
    bad.curves[0].fold_scores[3].pop();
    assert!(matches!(
        cv_chart(dir.path().join("b.png"), &bad),
        Err(VizError::InvalidInput { .. })
    ));
    bad.curves[0].fold_scores.pop();
    assert!(cv_chart(dir.path().join("b.png"), &bad).is_err());
    let mut bad = chart;
    bad.curves[0].fold_scores[0][0] = f64::NAN;
    assert!(cv_chart(dir.path().join("b.png"), &bad).is_err());
}

fn trace_map(episodes: bool) -> LatentMap {
    // Two episodes far apart: x in -1..-0.6 and 0.6..1, short steps.
    let mut trace = Vec::new();
    let mut ep = Vec::new();
    for (e, x0) in [(0usize, -1.0), (1, 0.6)] {
        for i in 0..=40 {
            let x = x0 + 0.01 * i as f64;
            trace.push(vec![x, 0.3 * (20.0 * x).sin()]);
            ep.push(e);
        }
    }
    let n = trace.len();
    LatentMap {
        title: "Trace".into(),
        points: (0..50)
            .map(|i| vec![-1.2 + 0.05 * i as f64, -0.5])
            .collect(),
        labels: vec![0; 50],
        class_names: vec!["line".into()],
        axes: vec![
            "PC 1 of the 4-D codes (70 %)".into(),
            "PC 2 of the 4-D codes (20 %)".into(),
        ],
        trace: Some(trace),
        trace_labels: Some(vec![0; n]),
        trace_episodes: episodes.then_some(ep),
        paths: vec![],
    }
}

#[test]
fn each_trace_episode_is_its_own_line_with_its_own_ends() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("t.svg");
    latent_map(&svg, &trace_map(true)).unwrap();
    let els = assert_texts_fit(&svg);
    let trace_fill = |e: &&El| e.attrs.get("fill").map(String::as_str) == Some("#AA0014");
    // Start triangles and end squares: one per episode plus the legend's.
    let triangles = els
        .iter()
        .filter(|e| e.tag == "polygon" && trace_fill(e))
        .filter(|e| e.attrs["points"].split_whitespace().count() == 3)
        .count();
    let squares = els
        .iter()
        .filter(|e| e.tag == "rect" && trace_fill(e))
        .count();
    assert_eq!((triangles, squares), (3, 3));
    assert!(
        els.iter().any(|e| e.tag == "text" && e.text == "2"),
        "episode numbers"
    );
    // No segment joins the end of one episode to the start of the next: the
    // line's quads are all short compared with the gap between the episodes.
    let spans: Vec<(f64, f64)> = els
        .iter()
        .filter(|e| e.tag == "polygon" && trace_fill(e))
        .filter(|e| e.attrs["points"].split_whitespace().count() == 4)
        .map(|e| {
            let xs: Vec<f64> = e.attrs["points"]
                .split_whitespace()
                .map(|p| p.split(',').next().unwrap().parse().unwrap())
                .collect();
            xs.iter()
                .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)))
        })
        .collect();
    assert!(spans.len() >= 70, "{} trace segments", spans.len());
    let (lo, hi) = spans
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), s| (a.min(s.0), b.max(s.1)));
    let widest = spans.iter().map(|s| s.1 - s.0).fold(0.0, f64::max);
    assert!(
        widest < 0.1 * (hi - lo),
        "a trace segment spans {widest} of {}",
        hi - lo
    );
    // The axes say which coordinates are shown.
    assert!(els.iter().any(|e| e.text == "PC 1 of the 4-D codes (70 %)"));

    // Without episode ids: one line (the joining segment is there) and one start.
    let svg = dir.path().join("one.svg");
    latent_map(&svg, &trace_map(false)).unwrap();
    let (_, _, els) = svg_elements(&svg);
    let squares = els
        .iter()
        .filter(|e| e.tag == "rect" && trace_fill(e))
        .count();
    assert_eq!(squares, 2);
}

/// A zig-zag drawn as a line chart: the series' pixels stay within the line
/// width of the data. plotters' own wide strokes threw spikes far beyond the
/// turning points of such a line.
#[test]
fn line_chart_zigzag_has_no_spikes() {
    let dir = tempfile::tempdir().unwrap();
    let pts: Vec<(f64, f64)> = (0..120)
        .map(|i| (i as f64, if i % 2 == 0 { 0.4 } else { 0.6 }))
        .collect();
    let chart = LineChart {
        title: "zig-zag".into(),
        x_label: "x".into(),
        y_label: "y".into(),
        series: vec![Series::new("zig-zag", pts)],
        y_range: Some((0.0, 1.0)),
        log_y: false,
    };
    let info = line_chart(dir.path().join("z.png"), &chart).unwrap();
    let img = image::open(&info.path).unwrap().to_rgb8();
    // The plot's vertical extent: the longest run of the axis colour (80, 80, 80).
    let axis = [80u8, 80, 80];
    let (mut top, mut bottom) = (u32::MAX, 0);
    let col_x = (0..img.width())
        .max_by_key(|&x| {
            (0..img.height())
                .filter(|&y| img.get_pixel(x, y).0 == axis)
                .count()
        })
        .unwrap();
    for y in 0..img.height() {
        if img.get_pixel(col_x, y).0 == axis {
            top = top.min(y);
            bottom = bottom.max(y);
        }
    }
    let plot_h = (bottom - top) as f64;
    assert!(plot_h > 400.0, "plot height {plot_h}");
    // Series colour (Tableau blue); the legend swatch is right of the plot.
    let blue = [31u8, 119, 180];
    let ys: Vec<u32> = (0..img.height())
        .flat_map(|y| (0..col_x + 900.min(img.width() - col_x - 1)).map(move |x| (x, y)))
        .filter(|&(x, y)| x > col_x && x < img.width() - 300 && img.get_pixel(x, y).0 == blue)
        .map(|(_, y)| y)
        .collect();
    let (ymin, ymax) = (*ys.iter().min().unwrap(), *ys.iter().max().unwrap());
    let want = 0.2 * plot_h; // 0.4 .. 0.6 of the axis span
    let spread = (ymax - ymin) as f64;
    assert!(
        spread <= want + 2.0 * 3.0 + 2.0,
        "the line spans {spread} px, the data {want:.0} px (+ line width)"
    );
    assert!(
        spread >= want - 2.0,
        "the line spans {spread} px < data {want:.0} px"
    );
}
