//! `REPORT.html`: one self-contained page to explore a latent space in a
//! browser. The data are embedded as JSON, the page is drawn by a small
//! plain-JavaScript program of this crate (`assets/explore.js`) into SVG; it
//! needs no server and no network.
//!
//! What the page offers: the latent map coloured by class (hover a point: its
//! decoded shape and sample index); pick two points: the planned paths of the
//! nearest precomputed pair with their lengths, drawn on the map and as shape
//! strips; the semantic traversal of each latent dimension (a slider over the
//! steps); a player for the recorded trajectory (its frames moving over the
//! map, the shape and the predicted class of each frame).

use std::path::{Path, PathBuf};

use lasesom_core::{Shape, ShapeKind};
use serde::{Deserialize, Serialize};

use crate::VizError;

/// Everything the page shows. Coordinates of the map (`xy`) are in one 2-D
/// projection of the latent codes, named by `axes`; shapes are `n × 3` in the
/// data's units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExploreData {
    /// Page title.
    pub title: String,
    /// Provenance lines shown under the title (model, data set, seed, …).
    pub notes: Vec<String>,
    /// How shapes are drawn: ordered markers or clouds.
    pub shape_kind: ShapeKind,
    /// Names of the two map coordinates (e.g. `PC 1 of the 4-D codes (61 %)`).
    pub axes: [String; 2],
    /// Class names; every label indexes them.
    pub class_names: Vec<String>,
    /// The points of the map, each with its decoded shape.
    pub points: Vec<ExplorePoint>,
    /// Precomputed plans between pairs of points.
    pub plans: Vec<ExplorePlan>,
    /// Semantic traversals, one per latent dimension.
    pub semantic: Vec<ExploreTraversal>,
    /// A recorded trajectory, if the data set has one.
    pub trace: Option<ExploreTrace>,
}

/// One point of the map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExplorePoint {
    /// Position on the map.
    pub xy: [f64; 2],
    /// Class (index into `class_names`).
    pub label: usize,
    /// Index of the sample in its data set.
    pub index: usize,
    /// The decoded shape of the sample's code.
    pub shape: Shape,
}

/// The planned paths between two points of the map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExplorePlan {
    /// Start: index into `points`.
    pub from: usize,
    /// Target: index into `points`.
    pub to: usize,
    /// One entry per planning method.
    pub paths: Vec<ExplorePath>,
}

/// One planned path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExplorePath {
    /// Method name (`geodesic`, `linear`, `shortest-path`, …).
    pub method: String,
    /// Its length on the manifold (data units).
    pub length: f64,
    /// The path on the map, start to target.
    pub xy: Vec<[f64; 2]>,
    /// A few decoded shapes along it, start to target.
    pub shapes: Vec<Shape>,
}

/// The traversal of one latent dimension: decoded shapes at codes
/// `z₀ + offsets[i] · e_dim`, in increasing order of offset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExploreTraversal {
    /// Heading, e.g. `dim 0`.
    pub label: String,
    /// Offset of each shape from the start code, increasing.
    pub offsets: Vec<f64>,
    /// The decoded shapes, one per offset.
    pub shapes: Vec<Shape>,
    /// Index of the start shape (offset 0) in `shapes`.
    pub raw: usize,
}

/// A recorded trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExploreTrace {
    /// Position of each frame on the map.
    pub xy: Vec<[f64; 2]>,
    /// Episode id of each frame (frames of one episode are consecutive).
    pub episode: Vec<usize>,
    /// Predicted class of each frame.
    pub class: Vec<usize>,
    /// Recorded class of each frame, if known.
    pub truth: Option<Vec<usize>>,
    /// The recorded shape of each frame.
    pub shapes: Vec<Shape>,
    /// Frames per second of the recording (the player's speed).
    pub fps: f64,
}

/// The page that was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PageInfo {
    /// The file.
    pub path: PathBuf,
    /// Its size in bytes.
    pub bytes: usize,
}

const CSS: &str = include_str!("../assets/explore.css");
const JS: &str = include_str!("../assets/explore.js");

/// Writes the explorer page for `data` to `path` (atomically: temporary file
/// and rename). Shape and map coordinates are rounded to 1e-5 of their
/// overall extent to keep the page small.
///
/// # Errors
/// [`VizError::BadPath`] when `path` does not end in `.html` or its folder is
/// missing; [`VizError::InvalidInput`] when there are no points, a label has
/// no class name, an index is out of range, lengths disagree, a shape is
/// empty or a value is not finite; [`VizError::Write`] when writing fails.
pub fn explore_page(path: impl AsRef<Path>, data: &ExploreData) -> Result<PageInfo, VizError> {
    let path = path.as_ref();
    check_html_target(path)?;
    validate(data).map_err(|reason| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    })?;
    let html = page_html(data).map_err(|message| VizError::Draw {
        path: path.to_path_buf(),
        message,
    })?;
    lasesom_data::write_atomic(path, html.as_bytes()).map_err(|source| VizError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(PageInfo {
        path: path.to_path_buf(),
        bytes: html.len(),
    })
}

fn check_html_target(path: &Path) -> Result<(), VizError> {
    let bad = |reason: String| VizError::BadPath {
        path: path.to_path_buf(),
        reason,
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if ext.as_deref() != Some("html") {
        return Err(bad("expected a .html file name".into()));
    }
    if path.is_dir() {
        return Err(bad("it is a directory".into()));
    }
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(bad(format!(
            "the directory {} does not exist",
            dir.display()
        )));
    }
    Ok(())
}

/// The HTML text of the page.
fn page_html(data: &ExploreData) -> Result<String, String> {
    let rounded = rounded(data);
    let json = serde_json::to_string(&rounded).map_err(|e| format!("encoding the data: {e}"))?;
    // `</` cannot end the script element early: JSON allows `<\/` for it.
    let json = json.replace("</", "<\\/");
    let title = escape_html(&data.title);
    Ok(format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{title}</title>\n<style>\n{CSS}</style>\n</head>\n<body>\n\
         <noscript>This page draws its figures with JavaScript.</noscript>\n\
         <div id=\"app\"></div>\n\
         <script id=\"explore-data\" type=\"application/json\">{json}</script>\n\
         <script>\n{JS}</script>\n</body>\n</html>\n"
    ))
}

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Rounds `v` to `decimals` decimal places (the result prints short).
fn round_to(v: f64, decimals: i32) -> f64 {
    let s = 10f64.powi(decimals);
    let r = (v * s).round() / s;
    if r.is_finite() {
        r
    } else {
        v
    }
}

/// Decimal places that keep 1e-5 of `extent`.
fn decimals_for(extent: f64) -> i32 {
    if extent <= 0.0 || !extent.is_finite() {
        return 6;
    }
    ((-(extent * 1e-5).log10()).ceil() as i32).clamp(0, 12)
}

fn extent<'a>(it: impl Iterator<Item = &'a f64>) -> f64 {
    it.fold(0.0f64, |m, v| m.max(v.abs()))
}

/// A copy of `d` with shape and map coordinates rounded.
fn rounded(d: &ExploreData) -> ExploreData {
    let mut d = d.clone();
    let shapes_extent = {
        let mut m = 0.0f64;
        let mut see = |s: &Shape| m = m.max(extent(s.iter().flatten()));
        d.points.iter().for_each(|p| see(&p.shape));
        d.plans
            .iter()
            .flat_map(|p| &p.paths)
            .flat_map(|p| &p.shapes)
            .for_each(&mut see);
        d.semantic.iter().flat_map(|t| &t.shapes).for_each(&mut see);
        d.trace.iter().flat_map(|t| &t.shapes).for_each(&mut see);
        m
    };
    let xy_extent = extent(d.points.iter().flat_map(|p| p.xy.iter()));
    let (ds, dx) = (decimals_for(shapes_extent), decimals_for(xy_extent));
    let shape = |s: &mut Shape| {
        s.iter_mut().flatten().for_each(|v| *v = round_to(*v, ds));
    };
    let xy = |p: &mut [f64; 2]| p.iter_mut().for_each(|v| *v = round_to(*v, dx));
    for p in &mut d.points {
        xy(&mut p.xy);
        shape(&mut p.shape);
    }
    for path in d.plans.iter_mut().flat_map(|p| &mut p.paths) {
        path.xy.iter_mut().for_each(xy);
        path.shapes.iter_mut().for_each(shape);
    }
    for t in &mut d.semantic {
        t.shapes.iter_mut().for_each(shape);
    }
    if let Some(t) = &mut d.trace {
        t.xy.iter_mut().for_each(xy);
        t.shapes.iter_mut().for_each(shape);
    }
    d
}

fn check_shape(what: &str, s: &Shape) -> Result<(), String> {
    if s.is_empty() {
        return Err(format!("{what} has no points"));
    }
    if s.iter().flatten().any(|v| !v.is_finite()) {
        return Err(format!("{what} has a coordinate that is not finite"));
    }
    Ok(())
}

fn check_xy(what: &str, p: &[f64; 2]) -> Result<(), String> {
    if p.iter().any(|v| !v.is_finite()) {
        return Err(format!(
            "{what} has a map coordinate that is not finite: {p:?}"
        ));
    }
    Ok(())
}

fn validate(d: &ExploreData) -> Result<(), String> {
    if d.points.is_empty() {
        return Err("no points to show".into());
    }
    let nc = d.class_names.len();
    for (i, p) in d.points.iter().enumerate() {
        if p.label >= nc {
            return Err(format!(
                "point {i} has label {} but there are {nc} class names",
                p.label
            ));
        }
        check_xy(&format!("point {i}"), &p.xy)?;
        check_shape(&format!("the shape of point {i}"), &p.shape)?;
    }
    for (k, plan) in d.plans.iter().enumerate() {
        validate_plan(k, plan, d.points.len())?;
    }
    for (k, t) in d.semantic.iter().enumerate() {
        if t.shapes.is_empty() || t.offsets.len() != t.shapes.len() || t.raw >= t.shapes.len() {
            return Err(format!(
                "traversal {k} ('{}'): {} offsets, {} shapes, raw index {}",
                t.label,
                t.offsets.len(),
                t.shapes.len(),
                t.raw
            ));
        }
        for (i, s) in t.shapes.iter().enumerate() {
            check_shape(&format!("traversal {k} shape {i}"), s)?;
        }
        if t.offsets.iter().any(|v| !v.is_finite()) {
            return Err(format!("traversal {k} has an offset that is not finite"));
        }
    }
    if let Some(t) = &d.trace {
        validate_trace(t, nc)?;
    }
    Ok(())
}

fn validate_plan(k: usize, plan: &ExplorePlan, n: usize) -> Result<(), String> {
    if plan.from >= n || plan.to >= n {
        return Err(format!(
            "plan {k} goes from point {} to point {} but there are {n} points",
            plan.from, plan.to
        ));
    }
    if plan.paths.is_empty() {
        return Err(format!("plan {k} has no paths"));
    }
    for path in &plan.paths {
        let what = format!("plan {k} path '{}'", path.method);
        if path.xy.is_empty() || path.shapes.is_empty() {
            return Err(format!("{what} has no points or no shapes"));
        }
        if !path.length.is_finite() {
            return Err(format!("{what} has a length that is not finite"));
        }
        for p in &path.xy {
            check_xy(&what, p)?;
        }
        for (i, s) in path.shapes.iter().enumerate() {
            check_shape(&format!("{what} shape {i}"), s)?;
        }
    }
    Ok(())
}

fn validate_trace(t: &ExploreTrace, nc: usize) -> Result<(), String> {
    let n = t.xy.len();
    if n == 0 {
        return Err("the trace has no frames".into());
    }
    let truth = t.truth.as_ref().map_or(n, Vec::len);
    if t.episode.len() != n || t.class.len() != n || t.shapes.len() != n || truth != n {
        return Err(format!(
            "the trace has {n} positions but {} episode ids, {} classes, {truth} recorded classes and {} shapes",
            t.episode.len(),
            t.class.len(),
            t.shapes.len()
        ));
    }
    if let Some(c) = t
        .class
        .iter()
        .chain(t.truth.iter().flatten())
        .find(|&&c| c >= nc)
    {
        return Err(format!(
            "a trace frame has class {c} but there are {nc} class names"
        ));
    }
    if !(t.fps > 0.0 && t.fps.is_finite()) {
        return Err(format!("trace fps must be positive, got {}", t.fps));
    }
    for (i, p) in t.xy.iter().enumerate() {
        check_xy(&format!("trace frame {i}"), p)?;
        check_shape(&format!("trace frame {i} shape"), &t.shapes[i])?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_keeps_short_decimals() {
        assert_eq!(decimals_for(0.5), 6);
        assert_eq!(decimals_for(120.0), 3);
        assert_eq!(round_to(0.123_456_789, 4).to_string(), "0.1235");
        assert_eq!(round_to(-3.0e-7, 6), -0.0);
    }

    #[test]
    fn script_end_tags_in_names_are_escaped() {
        let d = ExploreData {
            title: "a </script> b".into(),
            notes: vec![],
            shape_kind: ShapeKind::Markers,
            axes: ["x".into(), "y".into()],
            class_names: vec!["</script><b>".into()],
            points: vec![ExplorePoint {
                xy: [0.0, 1.0],
                label: 0,
                index: 3,
                shape: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
            }],
            plans: vec![],
            semantic: vec![],
            trace: None,
        };
        let html = page_html(&d).unwrap();
        assert_eq!(
            html.matches("</script>").count(),
            2,
            "only the two real end tags"
        );
        assert!(html.contains("<title>a &lt;/script&gt; b</title>"));
        let start = html.find("application/json\">").unwrap() + "application/json\">".len();
        let end = start + html[start..].find("</script>").unwrap();
        let back: ExploreData = serde_json::from_str(&html[start..end]).unwrap();
        assert_eq!(back, d);
    }
}
