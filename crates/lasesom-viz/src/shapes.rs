//! Shapes drawn as small 3-D panels: sequences of shapes (planned deformations,
//! Fig. 12/13 analogue), contact sheets of classes (Fig. 5 analogue) and
//! semantic traversals of latent dimensions (Fig. 6 analogue).
//!
//! Every panel of a figure uses the same fixed oblique projection and the same
//! scale, so sizes can be compared across panels. Ordered markers are drawn as
//! a polyline with a dot per marker (the first marker slightly larger, to show
//! the orientation of the bar); clouds as small dots coloured by height `z`,
//! drawn far to near.

use std::path::Path;

use lasesom_core::{Point, Shape, ShapeKind};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::output::{render, DrawResult, Figure, FigureInfo};
use crate::style::{self, LegendEntry, Swatch};
use crate::VizError;

/// A fixed oblique view: the camera looks at the origin from azimuth
/// `azimuth_deg` (around `z`, from `+x`) and elevation `elevation_deg` (above
/// the `x`-`y` plane); `z` points up on the page. The default (−60°, 30°) is
/// matplotlib's default 3-D view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Azimuth of the camera in degrees.
    pub azimuth_deg: f64,
    /// Elevation of the camera in degrees.
    pub elevation_deg: f64,
}

impl Default for View {
    fn default() -> Self {
        Self {
            azimuth_deg: -60.0,
            elevation_deg: 30.0,
        }
    }
}

/// How shapes are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeStyle {
    /// Ordered markers (polyline + dots) or clouds (dots coloured by height).
    pub kind: ShapeKind,
    /// The projection.
    pub view: View,
    /// Subtract each shape's centroid before drawing (a contact sheet or
    /// sequence then shows the form, not where the object was held). In
    /// [`semantic_grid`] the raw shape's centroid is subtracted from every
    /// shape of its panel instead, so that motion relative to it stays visible.
    pub center_each: bool,
}

impl ShapeStyle {
    /// The default view, centred shapes.
    pub fn new(kind: ShapeKind) -> Self {
        Self {
            kind,
            view: View::default(),
            center_each: true,
        }
    }
}

impl From<ShapeKind> for ShapeStyle {
    fn from(kind: ShapeKind) -> Self {
        Self::new(kind)
    }
}

/// One row of a [`ShapeSequences`] figure.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ShapeRow {
    /// Row name, e.g. `geodesic`.
    pub label: String,
    /// Second line under the name, e.g. `L = 0.412 m`.
    pub subtitle: String,
    /// The shapes, drawn left to right.
    pub shapes: Vec<Shape>,
}

/// Rows of shape sequences, e.g. the shapes along a shortest path, a linear
/// interpolation and a geodesic between the same two shapes.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeSequences {
    /// Figure title.
    pub title: String,
    /// The rows, top to bottom.
    pub rows: Vec<ShapeRow>,
    /// How shapes are drawn.
    pub style: ShapeStyle,
}

/// One latent dimension of a semantic analysis: shapes decoded while the
/// dimension is increased and decreased from a raw code.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SemanticDim {
    /// Panel heading, e.g. `z1`.
    pub label: String,
    /// Shapes for increasing values, nearest to the raw shape first.
    pub increasing: Vec<Shape>,
    /// Shapes for decreasing values, nearest to the raw shape first.
    pub decreasing: Vec<Shape>,
    /// The shape at the raw code.
    pub raw: Shape,
}

/// Draws rows of shape sequences (one panel per shape, the same projection and
/// scale everywhere). Markers are coloured along each sequence (dark blue at
/// the start to green-yellow at the end); clouds by height.
///
/// # Shapes
/// Every shape is `n × 3`, `n ≥ 1`; rows may have different lengths.
///
/// # Errors
/// [`VizError::InvalidInput`] when there is no row, a row has no shape, a
/// shape has no point or a coordinate is not finite; output errors as in
/// [`VizError`].
pub fn shape_sequences(
    path: impl AsRef<Path>,
    seq: &ShapeSequences,
) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    let invalid = |reason: String| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    };
    if seq.rows.is_empty() {
        return Err(invalid("no rows to draw".into()));
    }
    for (r, row) in seq.rows.iter().enumerate() {
        if row.shapes.is_empty() {
            return Err(invalid(format!("row {r} ('{}') has no shapes", row.label)));
        }
        for (i, s) in row.shapes.iter().enumerate() {
            check_shape(s)
                .map_err(|e| invalid(format!("row {r} ('{}') shape {i}: {e}", row.label)))?;
        }
    }
    let fig = GridFigure::new(&seq.title, &seq.rows, seq.style, Colouring::Sequence);
    let size = fig.size();
    render(path, size, &fig)
}

/// Draws a contact sheet: one row per class (name, shapes), the shapes of a
/// class left to right. Markers take the class colour; clouds are coloured by
/// height.
///
/// # Shapes
/// Every shape is `n × 3`, `n ≥ 1`.
///
/// # Errors
/// As [`shape_sequences`].
pub fn contact_sheet(
    path: impl AsRef<Path>,
    title: &str,
    classes: &[(String, Vec<Shape>)],
    style: impl Into<ShapeStyle>,
) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    let invalid = |reason: String| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    };
    if classes.is_empty() {
        return Err(invalid("no classes to draw".into()));
    }
    let rows: Vec<ShapeRow> = classes
        .iter()
        .map(|(name, shapes)| ShapeRow {
            label: name.clone(),
            subtitle: format!(
                "{} sample{}",
                shapes.len(),
                if shapes.len() == 1 { "" } else { "s" }
            ),
            shapes: shapes.clone(),
        })
        .collect();
    for (r, row) in rows.iter().enumerate() {
        if row.shapes.is_empty() {
            return Err(invalid(format!(
                "class {r} ('{}') has no shapes",
                row.label
            )));
        }
        for (i, s) in row.shapes.iter().enumerate() {
            check_shape(s)
                .map_err(|e| invalid(format!("class {r} ('{}') shape {i}: {e}", row.label)))?;
        }
    }
    let fig = GridFigure::new(title, &rows, style.into(), Colouring::PerRow);
    let size = fig.size();
    render(path, size, &fig)
}

/// Draws a semantic traversal grid: one panel per latent dimension with the
/// raw shape in black, the increasing traversal in red and the decreasing one
/// in blue, pale near the raw shape and strong at the far end.
///
/// # Shapes
/// Every shape is `n × 3`, `n ≥ 1`; `increasing` and `decreasing` may be empty.
///
/// # Errors
/// [`VizError::InvalidInput`] when `dims` is empty, a shape has no point or a
/// coordinate is not finite; output errors as in [`VizError`].
pub fn semantic_grid(
    path: impl AsRef<Path>,
    title: &str,
    dims: &[SemanticDim],
    style: impl Into<ShapeStyle>,
) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    let invalid = |reason: String| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    };
    if dims.is_empty() {
        return Err(invalid("no latent dimensions to draw".into()));
    }
    for (d, dim) in dims.iter().enumerate() {
        check_shape(&dim.raw)
            .map_err(|e| invalid(format!("dimension {d} ('{}') raw shape: {e}", dim.label)))?;
        for (what, list) in [
            ("increasing", &dim.increasing),
            ("decreasing", &dim.decreasing),
        ] {
            for (i, s) in list.iter().enumerate() {
                check_shape(s).map_err(|e| {
                    invalid(format!(
                        "dimension {d} ('{}') {what} shape {i}: {e}",
                        dim.label
                    ))
                })?;
            }
        }
    }
    let fig = SemanticFigure::new(title, dims, style.into());
    let size = fig.size();
    render(path, size, &fig)
}

fn check_shape(s: &[Point]) -> Result<(), String> {
    if s.is_empty() {
        return Err("no points".into());
    }
    if let Some((i, p)) = s
        .iter()
        .enumerate()
        .find(|(_, p)| p.iter().any(|v| !v.is_finite()))
    {
        return Err(format!("point {i} is not finite: {p:?}"));
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Projection and panel geometry

/// A projected point: screen `u` (right), `v` (up), `depth` (towards the
/// viewer) and world height `z`.
#[derive(Clone, Copy, Debug)]
struct Proj {
    u: f64,
    v: f64,
    depth: f64,
    z: f64,
}

#[derive(Clone, Copy, Debug)]
struct Projector {
    right: [f64; 3],
    up: [f64; 3],
    toward: [f64; 3],
}

impl Projector {
    fn new(view: View) -> Self {
        let (a, e) = (
            view.azimuth_deg.to_radians(),
            view.elevation_deg.to_radians(),
        );
        Self {
            right: [-a.sin(), a.cos(), 0.0],
            up: [-e.sin() * a.cos(), -e.sin() * a.sin(), e.cos()],
            toward: [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()],
        }
    }

    fn project(&self, p: &Point) -> Proj {
        let dot = |w: &[f64; 3]| w[0] * p[0] + w[1] * p[1] + w[2] * p[2];
        Proj {
            u: dot(&self.right),
            v: dot(&self.up),
            depth: dot(&self.toward),
            z: p[2],
        }
    }
}

fn centroid(s: &[Point]) -> Point {
    let n = s.len() as f64;
    let mut c = [0.0; 3];
    for p in s {
        for k in 0..3 {
            c[k] += p[k] / n;
        }
    }
    c
}

fn shifted(s: &[Point], c: Point) -> Vec<Point> {
    s.iter()
        .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        .collect()
}

/// Bounds of all projected points of a figure: the common scale.
#[derive(Clone, Copy, Debug)]
struct Bounds {
    u0: f64,
    u1: f64,
    v0: f64,
    v1: f64,
    z0: f64,
    z1: f64,
}

impl Bounds {
    fn of<'a>(it: impl Iterator<Item = &'a Proj>) -> Self {
        let mut b = Bounds {
            u0: f64::INFINITY,
            u1: f64::NEG_INFINITY,
            v0: f64::INFINITY,
            v1: f64::NEG_INFINITY,
            z0: f64::INFINITY,
            z1: f64::NEG_INFINITY,
        };
        for p in it {
            b.u0 = b.u0.min(p.u);
            b.u1 = b.u1.max(p.u);
            b.v0 = b.v0.min(p.v);
            b.v1 = b.v1.max(p.v);
            b.z0 = b.z0.min(p.z);
            b.z1 = b.z1.max(p.z);
        }
        // A single point or a straight line seen end-on: give it some extent.
        let span = (b.u1 - b.u0).max(b.v1 - b.v0).max(1e-12);
        let min_span = 0.05 * span;
        for (lo, hi) in [(&mut b.u0, &mut b.u1), (&mut b.v0, &mut b.v1)] {
            if *hi - *lo < min_span {
                let m = 0.5 * (*lo + *hi);
                *lo = m - 0.5 * min_span;
                *hi = m + 0.5 * min_span;
            }
        }
        b
    }

    /// Height / width of the projected extent.
    fn aspect(&self) -> f64 {
        (self.v1 - self.v0) / (self.u1 - self.u0)
    }

    /// Maps projected points into a `w × h` pixel box with `pad` pixels of
    /// margin, same scale on both axes, centred.
    fn mapper(&self, w: i32, h: i32, pad: i32) -> impl Fn(&Proj) -> (i32, i32) {
        let (iw, ih) = ((w - 2 * pad).max(1) as f64, (h - 2 * pad).max(1) as f64);
        let s = (iw / (self.u1 - self.u0)).min(ih / (self.v1 - self.v0));
        let (uc, vc) = (0.5 * (self.u0 + self.u1), 0.5 * (self.v0 + self.v1));
        let (xc, yc) = (w as f64 / 2.0, h as f64 / 2.0);
        move |p| {
            (
                (xc + s * (p.u - uc)).round() as i32,
                (yc - s * (p.v - vc)).round() as i32,
            )
        }
    }

    fn height01(&self, z: f64) -> f64 {
        if self.z1 - self.z0 < 1e-12 {
            0.5
        } else {
            (z - self.z0) / (self.z1 - self.z0)
        }
    }
}

/// Draws one projected shape into `area` (pixel coordinates of the area).
fn draw_shape<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    pts: &[Proj],
    map: &impl Fn(&Proj) -> (i32, i32),
    kind: ShapeKind,
    colour: ShapeColour,
    bounds: &Bounds,
    big: bool,
) -> DrawResult {
    match kind {
        ShapeKind::Markers => {
            let col = match colour {
                ShapeColour::Solid(c) => c,
                ShapeColour::ByHeight => style::viridis(0.3),
            };
            let px: Vec<(i32, i32)> = pts.iter().map(map).collect();
            let (lw, r) = if big { (3, 3) } else { (2, 2) };
            if px.len() > 1 {
                style::draw_polyline(area, &px, &col, lw)?;
            }
            for &p in &px[1..] {
                area.draw(&Circle::new(p, r, col.filled()))?;
            }
            area.draw(&Circle::new(px[0], r + 2, col.filled()))?;
        }
        ShapeKind::Cloud => {
            let mut order: Vec<usize> = (0..pts.len()).collect();
            order.sort_by(|&a, &b| pts[a].depth.total_cmp(&pts[b].depth));
            let r = if big && pts.len() <= 1500 { 2 } else { 1 };
            for i in order {
                let col = match colour {
                    ShapeColour::Solid(c) => c,
                    ShapeColour::ByHeight => style::viridis(0.05 + 0.9 * bounds.height01(pts[i].z)),
                };
                area.draw(&Circle::new(map(&pts[i]), r, col.filled()))?;
            }
        }
    }
    Ok(())
}

#[derive(Clone, Copy)]
enum ShapeColour {
    Solid(RGBColor),
    ByHeight,
}

/// Draws the projected x, y, z axes as a small triad centred at `c`.
fn draw_triad<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    proj: &Projector,
    c: (i32, i32),
) -> DrawResult {
    let len = 32.0;
    let style = style::text(15.0).pos(Pos::new(HPos::Center, VPos::Center));
    for (k, name) in ["x", "y", "z"].iter().enumerate() {
        let mut e = [0.0; 3];
        e[k] = 1.0;
        let p = proj.project(&e);
        let tip = (
            c.0 + (len * p.u).round() as i32,
            c.1 - (len * p.v).round() as i32,
        );
        let lab = (
            c.0 + (1.45 * len * p.u).round() as i32,
            c.1 - (1.45 * len * p.v).round() as i32,
        );
        area.draw(&PathElement::new(
            vec![c, tip],
            RGBColor(90, 90, 90).stroke_width(2),
        ))?;
        area.draw_text(name, &style, lab)?;
    }
    Ok(())
}

/// A horizontal colour ramp with a caption, left edge at `(x, y)`.
fn draw_ramp<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x, y): (i32, i32),
    width: i32,
    lo: f64,
    hi: f64,
    left: &str,
    right: &str,
) -> DrawResult {
    let steps = 48;
    for i in 0..steps {
        let t = i as f64 / (steps - 1) as f64;
        let x0 = x + i * width / steps;
        let x1 = x + (i + 1) * width / steps;
        area.draw(&Rectangle::new(
            [(x0, y - 7), (x1, y + 7)],
            style::viridis(lo + (hi - lo) * t).filled(),
        ))?;
    }
    let st = style::text(15.0).color(&style::TEXT_DIM);
    area.draw_text(
        left,
        &st.pos(Pos::new(HPos::Right, VPos::Center)),
        (x - 8, y),
    )?;
    area.draw_text(
        right,
        &st.pos(Pos::new(HPos::Left, VPos::Center)),
        (x + width + 8, y),
    )?;
    Ok(())
}

// ---------------------------------------------------------------------------
// Grid of rows (sequences, contact sheets)

#[derive(Clone, Copy, PartialEq)]
enum Colouring {
    /// Markers coloured along the sequence (column).
    Sequence,
    /// Markers coloured by row (class).
    PerRow,
}

const TITLE_H: u32 = 60;
/// Space left and right of the row labels.
const LABEL_PAD: u32 = 12;
/// Height of one line of a row label.
const ROW_LINE_H: u32 = 22;

fn row_label_style() -> TextStyle<'static> {
    style::bold(18.0)
}

fn row_sub_style() -> TextStyle<'static> {
    style::text(15.0).color(&style::TEXT_DIM)
}

/// The lines of a row's label (bold) and subtitle, wrapped to the label
/// column; `(text, bold)`.
fn row_label_lines(row: &ShapeRow, label_w: u32) -> Vec<(String, bool)> {
    let max_w = label_w.saturating_sub(2 * LABEL_PAD).max(40);
    let mut out: Vec<(String, bool)> = style::wrap_text(&row.label, &row_label_style(), max_w)
        .into_iter()
        .map(|l| (l, true))
        .collect();
    if !row.subtitle.is_empty() {
        out.extend(
            style::wrap_text(&row.subtitle, &row_sub_style(), max_w)
                .into_iter()
                .map(|l| (l, false)),
        );
    }
    out
}
const FOOTER_H: u32 = 70;

struct GridFigure<'a> {
    title: &'a str,
    rows: &'a [ShapeRow],
    style: ShapeStyle,
    colouring: Colouring,
    proj: Vec<Vec<Vec<Proj>>>,
    bounds: Bounds,
    projector: Projector,
    cols: usize,
    label_w: u32,
    cell_w: u32,
    cell_h: u32,
}

impl<'a> GridFigure<'a> {
    fn new(title: &'a str, rows: &'a [ShapeRow], style: ShapeStyle, colouring: Colouring) -> Self {
        let projector = Projector::new(style.view);
        let proj: Vec<Vec<Vec<Proj>>> = rows
            .iter()
            .map(|r| {
                r.shapes
                    .iter()
                    .map(|s| {
                        let s = if style.center_each {
                            shifted(s, centroid(s))
                        } else {
                            s.clone()
                        };
                        s.iter().map(|p| projector.project(p)).collect()
                    })
                    .collect()
            })
            .collect();
        let bounds = Bounds::of(proj.iter().flatten().flatten());
        let cols = rows.iter().map(|r| r.shapes.len()).max().unwrap_or(1);
        // The label column is as wide as its widest line (within 140..=420
        // px); longer labels are wrapped, and rows grow to hold their lines.
        let widest = rows
            .iter()
            .map(|r| {
                style::text_width(&r.label, &row_label_style())
                    .max(style::text_width(&r.subtitle, &row_sub_style()))
            })
            .max()
            .unwrap_or(0);
        let label_w = (widest + 2 * LABEL_PAD).clamp(140, 420);
        let cell_w = ((2000 - label_w) / cols as u32).clamp(90, 230);
        let aspect = bounds.aspect().clamp(0.35, 1.2);
        let lines = rows
            .iter()
            .map(|r| row_label_lines(r, label_w).len() as u32)
            .max()
            .unwrap_or(1);
        let cell_h = ((cell_w as f64 * aspect) as u32 + 16)
            .max(80)
            .max(lines * ROW_LINE_H + 16);
        Self {
            title,
            rows,
            style,
            colouring,
            proj,
            bounds,
            projector,
            cols,
            label_w,
            cell_w,
            cell_h,
        }
    }

    fn size(&self) -> (u32, u32) {
        let w = (self.label_w + self.cols as u32 * self.cell_w + 20).max(900);
        let h = TITLE_H + self.rows.len() as u32 * self.cell_h + FOOTER_H;
        (w, h)
    }
}

impl Figure for GridFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let body = style::title_area(root, self.title, TITLE_H)?;
        let (w, _) = body.dim_in_pixel();
        let big = self.cell_w >= 150;
        let label_style = row_label_style().pos(Pos::new(HPos::Left, VPos::Center));
        let sub_style = row_sub_style().pos(Pos::new(HPos::Left, VPos::Center));
        let idx_style = style::text(12.0)
            .color(&RGBColor(150, 150, 150))
            .pos(Pos::new(HPos::Left, VPos::Top));
        // Centre the grid horizontally when the figure is wider than it.
        let grid_w = self.label_w + self.cols as u32 * self.cell_w;
        let x0 = ((w.saturating_sub(grid_w)) / 2) as i32;
        for (r, row) in self.rows.iter().enumerate() {
            let y = (r as u32 * self.cell_h) as i32;
            let yc = y + self.cell_h as i32 / 2;
            let lines = row_label_lines(row, self.label_w);
            let top = yc - (ROW_LINE_H as i32 * (lines.len() as i32 - 1)) / 2;
            for (i, (line, bold)) in lines.iter().enumerate() {
                let st = if *bold { &label_style } else { &sub_style };
                body.draw_text(
                    line,
                    st,
                    (x0 + LABEL_PAD as i32, top + i as i32 * ROW_LINE_H as i32),
                )?;
            }
            for (j, pts) in self.proj[r].iter().enumerate() {
                let cx = x0 + self.label_w as i32 + (j as u32 * self.cell_w) as i32;
                let cell = body
                    .clone()
                    .shrink((cx + 3, y + 3), (self.cell_w - 6, self.cell_h - 6));
                self.draw_cell(&cell, (r, j, row.shapes.len()), pts, big, &idx_style)?;
            }
        }
        self.draw_footer(&body, x0)
    }
}

impl GridFigure<'_> {
    /// One panel: frame, sequence number and the shape `(row, column, columns)`.
    fn draw_cell<DB: DrawingBackend>(
        &self,
        cell: &DrawingArea<DB, Shift>,
        (r, j, n): (usize, usize, usize),
        pts: &[Proj],
        big: bool,
        idx_style: &TextStyle,
    ) -> DrawResult {
        let (cw, ch) = cell.dim_in_pixel();
        cell.fill(&RGBColor(250, 250, 250))?;
        cell.draw(&Rectangle::new(
            [(0, 0), (cw as i32 - 1, ch as i32 - 1)],
            RGBColor(225, 225, 225),
        ))?;
        if self.colouring == Colouring::Sequence {
            cell.draw_text(&format!("{}", j + 1), idx_style, (4, 3))?;
        }
        let map = self.bounds.mapper(cw as i32, ch as i32, 8);
        let colour = match (self.style.kind, self.colouring) {
            (ShapeKind::Cloud, _) => ShapeColour::ByHeight,
            (ShapeKind::Markers, Colouring::PerRow) => ShapeColour::Solid(style::category(r)),
            (ShapeKind::Markers, Colouring::Sequence) => {
                let t = if n > 1 {
                    j as f64 / (n - 1) as f64
                } else {
                    0.0
                };
                ShapeColour::Solid(style::viridis(0.85 * t))
            }
        };
        draw_shape(cell, pts, &map, self.style.kind, colour, &self.bounds, big)
    }

    /// The footer: view triad and colour key.
    fn draw_footer<DB: DrawingBackend>(
        &self,
        body: &DrawingArea<DB, Shift>,
        x0: i32,
    ) -> DrawResult {
        let (_, bh) = body.dim_in_pixel();
        let fy = bh as i32 - FOOTER_H as i32 / 2;
        draw_triad(body, &self.projector, (x0 + 45, fy))?;
        let note = style::text(15.0)
            .color(&style::TEXT_DIM)
            .pos(Pos::new(HPos::Left, VPos::Center));
        body.draw_text("same scale in all panels", &note, (x0 + 100, fy))?;
        let rx = x0 + 100 + 260;
        match (self.style.kind, self.colouring) {
            (ShapeKind::Cloud, _) => draw_ramp(
                body,
                (rx + 90, fy),
                200,
                0.05,
                0.95,
                "height z: low",
                "high",
            )?,
            (ShapeKind::Markers, Colouring::Sequence) => {
                draw_ramp(body, (rx + 50, fy), 200, 0.0, 0.85, "first", "last")?
            }
            (ShapeKind::Markers, Colouring::PerRow) => {
                body.draw_text("large dot: first marker", &note, (rx, fy))?;
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// Semantic traversal grid

const INC: RGBColor = RGBColor(210, 30, 30);
const DEC: RGBColor = RGBColor(30, 80, 210);
const RAW: RGBColor = RGBColor(0, 0, 0);
const LEGEND_H: u32 = 40;

struct SemanticPanel {
    raw: Vec<Proj>,
    inc: Vec<Vec<Proj>>,
    dec: Vec<Vec<Proj>>,
}

struct SemanticFigure<'a> {
    title: &'a str,
    dims: &'a [SemanticDim],
    style: ShapeStyle,
    panels: Vec<SemanticPanel>,
    bounds: Bounds,
    projector: Projector,
    rows: usize,
    cols: usize,
    cell_w: u32,
    cell_h: u32,
}

impl<'a> SemanticFigure<'a> {
    fn new(title: &'a str, dims: &'a [SemanticDim], style: ShapeStyle) -> Self {
        let projector = Projector::new(style.view);
        let panels: Vec<SemanticPanel> = dims
            .iter()
            .map(|d| {
                let c = if style.center_each {
                    centroid(&d.raw)
                } else {
                    [0.0; 3]
                };
                let pr = |s: &Shape| -> Vec<Proj> {
                    shifted(s, c).iter().map(|p| projector.project(p)).collect()
                };
                SemanticPanel {
                    raw: pr(&d.raw),
                    inc: d.increasing.iter().map(pr).collect(),
                    dec: d.decreasing.iter().map(pr).collect(),
                }
            })
            .collect();
        let bounds = Bounds::of(panels.iter().flat_map(|p| {
            p.raw
                .iter()
                .chain(p.inc.iter().flatten())
                .chain(p.dec.iter().flatten())
        }));
        let n = dims.len();
        let rows = n.div_ceil(4);
        let cols = n.div_ceil(rows);
        let cell_w = (1700 / cols as u32).clamp(260, 440);
        let aspect = bounds.aspect().clamp(0.5, 1.1);
        let cell_h = (cell_w as f64 * aspect) as u32 + 40;
        Self {
            title,
            dims,
            style,
            panels,
            bounds,
            projector,
            rows,
            cols,
            cell_w,
            cell_h,
        }
    }

    fn size(&self) -> (u32, u32) {
        let w = (self.cols as u32 * self.cell_w + 40).max(900);
        let h = TITLE_H + LEGEND_H + self.rows as u32 * self.cell_h + FOOTER_H;
        (w, h)
    }
}

impl Figure for SemanticFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let body = style::title_area(root, self.title, TITLE_H)?;
        let (w, bh) = body.dim_in_pixel();
        self.draw_legend(&body, w)?;
        let grid_w = self.cols as u32 * self.cell_w;
        let x0 = (w.saturating_sub(grid_w) / 2) as i32;
        let head = style::bold(18.0).pos(Pos::new(HPos::Center, VPos::Center));
        for (i, (panel, dim)) in self.panels.iter().zip(self.dims).enumerate() {
            let (r, c) = (i / self.cols, i % self.cols);
            let cx = x0 + (c as u32 * self.cell_w) as i32;
            let cy = (LEGEND_H + r as u32 * self.cell_h) as i32;
            body.draw_text(
                &style::fit(&dim.label, 40),
                &head,
                (cx + self.cell_w as i32 / 2, cy + 18),
            )?;
            let cell = body
                .clone()
                .shrink((cx + 4, cy + 36), (self.cell_w - 8, self.cell_h - 40));
            self.draw_panel(&cell, panel)?;
        }
        let fy = bh as i32 - FOOTER_H as i32 / 2;
        draw_triad(&body, &self.projector, (x0 + 45, fy))?;
        let note = style::text(15.0)
            .color(&style::TEXT_DIM)
            .pos(Pos::new(HPos::Left, VPos::Center));
        body.draw_text("same scale in all panels", &note, (x0 + 100, fy))?;
        Ok(())
    }
}

impl SemanticFigure<'_> {
    /// The legend strip above the panels.
    fn draw_legend<DB: DrawingBackend>(&self, body: &DrawingArea<DB, Shift>, w: u32) -> DrawResult {
        let entries = [
            LegendEntry {
                label: "raw shape".into(),
                swatch: Swatch::Line(RAW),
            },
            LegendEntry {
                label: "increasing (pale: near raw)".into(),
                swatch: Swatch::Line(INC),
            },
            LegendEntry {
                label: "decreasing (pale: near raw)".into(),
                swatch: Swatch::Line(DEC),
            },
        ];
        let lst = style::text(17.0).pos(Pos::new(HPos::Left, VPos::Center));
        let mut x = (w as i32 - 820).max(20) / 2;
        for e in &entries {
            style::draw_swatch(body, e.swatch, (x + 16, LEGEND_H as i32 / 2))?;
            body.draw_text(&e.label, &lst, (x + 40, LEGEND_H as i32 / 2))?;
            x += 60
                + body
                    .estimate_text_size(&e.label, &style::text(17.0))
                    .map(|s| s.0 as i32)
                    .unwrap_or(200);
        }
        Ok(())
    }

    /// One latent dimension: the decreasing and increasing traversals, pale near
    /// the raw shape, then the raw shape on top.
    fn draw_panel<DB: DrawingBackend>(
        &self,
        cell: &DrawingArea<DB, Shift>,
        panel: &SemanticPanel,
    ) -> DrawResult {
        let (cw, ch) = cell.dim_in_pixel();
        cell.fill(&RGBColor(250, 250, 250))?;
        cell.draw(&Rectangle::new(
            [(0, 0), (cw as i32 - 1, ch as i32 - 1)],
            RGBColor(225, 225, 225),
        ))?;
        let map = self.bounds.mapper(cw as i32, ch as i32, 10);
        let kind = self.style.kind;
        for (list, col) in [(&panel.dec, DEC), (&panel.inc, INC)] {
            let n = list.len();
            for (k, pts) in list.iter().enumerate() {
                let fade = 0.75 * (1.0 - (k + 1) as f64 / n as f64);
                let colour = ShapeColour::Solid(style::lighten(col, fade));
                draw_shape(cell, pts, &map, kind, colour, &self.bounds, false)?;
            }
        }
        let big = self.cell_w >= 300;
        let raw = ShapeColour::Solid(RAW);
        draw_shape(cell, &panel.raw, &map, kind, raw, &self.bounds, big)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_is_orthonormal_and_z_points_up() {
        let p = Projector::new(View {
            azimuth_deg: -37.0,
            elevation_deg: 21.0,
        });
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        for (a, b, want) in [
            (p.right, p.right, 1.0),
            (p.up, p.up, 1.0),
            (p.toward, p.toward, 1.0),
            (p.right, p.up, 0.0),
            (p.right, p.toward, 0.0),
            (p.up, p.toward, 0.0),
        ] {
            assert!((dot(a, b) - want).abs() < 1e-12);
        }
        // z is drawn upwards, never sideways.
        let z = p.project(&[0.0, 0.0, 1.0]);
        assert!(z.u.abs() < 1e-12 && z.v > 0.0);
        // Top view: x right, y up.
        let top = Projector::new(View {
            azimuth_deg: -90.0,
            elevation_deg: 90.0,
        });
        let x = top.project(&[1.0, 0.0, 0.0]);
        let y = top.project(&[0.0, 1.0, 0.0]);
        assert!((x.u - 1.0).abs() < 1e-12 && x.v.abs() < 1e-12);
        assert!(y.u.abs() < 1e-12 && (y.v - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mapper_uses_one_scale_and_centres() {
        let pts = [
            Proj {
                u: 0.0,
                v: 0.0,
                depth: 0.0,
                z: 0.0,
            },
            Proj {
                u: 2.0,
                v: 1.0,
                depth: 0.0,
                z: 1.0,
            },
        ];
        let b = Bounds::of(pts.iter());
        let m = b.mapper(220, 120, 10);
        // Scale = min(200/2, 100/1) = 100 px per unit; centre (1, 0.5) -> (110, 60).
        assert_eq!(m(&pts[0]), (10, 110));
        assert_eq!(m(&pts[1]), (210, 10));
        assert_eq!(b.height01(0.25), 0.25);
    }
}
