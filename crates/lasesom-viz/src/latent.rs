//! Latent-space maps: codes coloured by class, an optional trajectory trace
//! and optional planned paths (the analogue of the paper's Fig. 11a).

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::chart::min_max;
use crate::output::{render, DrawResult, Figure, FigureInfo};
use crate::style::{self, LegendEntry, Swatch};
use crate::VizError;

/// Size of a map of 2-D codes.
pub const LATENT_SIZE_2D: (u32, u32) = (1200, 900);
/// Size of a map of 3-D codes (three panels side by side).
pub const LATENT_SIZE_3D: (u32, u32) = (1950, 720);
/// Largest code width drawn as a pairs panel.
pub const LATENT_MAX_DIM: usize = 6;

/// A map of latent codes.
///
/// Codes have 2 to [`LATENT_MAX_DIM`] coordinates (every point, trace point
/// and path point of one map has the same number). 2-D codes are drawn as one
/// scatter plot; wider codes as a pairs panel, one scatter plot per pair of
/// coordinates ((1, 2), (1, 3), (2, 3), … three to a row), so that no
/// coordinate is hidden. Each axis is named by [`LatentMap::axes`]: say there
/// what the coordinates are (latent dimensions, or principal components of
/// the codes with their share of the variance).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LatentMap {
    /// Figure title.
    pub title: String,
    /// One code per shape, `p × d` with `2 ≤ d ≤ 6`.
    pub points: Vec<Vec<f64>>,
    /// Names of the `d` coordinates, used as axis labels (e.g. `z1` or
    /// `PC 1 of the 4-D codes (61 %)`); empty: `z1`, `z2`, ….
    pub axes: Vec<String>,
    /// Class of each code, `p` values, each `< class_names.len()`.
    pub labels: Vec<usize>,
    /// Legend names of the classes.
    pub class_names: Vec<String>,
    /// A trajectory (e.g. a recorded deformation), drawn as a dark red line with
    /// a triangle at its start and a square at its end.
    pub trace: Option<Vec<Vec<f64>>>,
    /// Episode id of each trace point (same length as `trace`; the points of
    /// one episode are consecutive): each episode is drawn as its own line
    /// with its own start and end marker, numbered. `None`: one episode.
    pub trace_episodes: Option<Vec<usize>>,
    /// Predicted class of each trace point (same length as `trace`), drawn as
    /// class-coloured dots along the trace.
    pub trace_labels: Option<Vec<usize>>,
    /// Planned paths (name, codes in order), drawn as thick lines with their nodes.
    pub paths: Vec<(String, Vec<Vec<f64>>)>,
}

/// Draws a latent map.
///
/// # Shapes
/// `points`: `p × d`, `labels`: `p`, `axes`: `d` or empty, `trace`: `t × d`,
/// `trace_labels`, `trace_episodes`: `t`, every path: `m × d`, with
/// `2 ≤ d ≤ 6`.
///
/// # Errors
/// [`VizError::InvalidInput`] when there are no points, dimensions differ or
/// are outside 2…6, lengths disagree, a label has no class name, a value is
/// not finite, the trace / a path is empty, or an episode comes back after
/// another one; output errors as in [`VizError`].
pub fn latent_map(path: impl AsRef<Path>, map: &LatentMap) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    let dim = validate(map).map_err(|reason| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    })?;
    render(path, map_size(dim), &MapFigure { map, dim })
}

/// The pairs of coordinates drawn for `dim`-D codes.
fn coordinate_pairs(dim: usize) -> Vec<(usize, usize)> {
    (0..dim)
        .flat_map(|a| (a + 1..dim).map(move |b| (a, b)))
        .collect()
}

/// Figure size for `dim`-D codes: one panel per pair, three to a row.
fn map_size(dim: usize) -> (u32, u32) {
    match dim {
        2 => LATENT_SIZE_2D,
        3 => LATENT_SIZE_3D,
        _ => {
            let rows = coordinate_pairs(dim).len().div_ceil(3) as u32;
            (1950, 60 + rows * 560)
        }
    }
}

/// Splits the trace into runs of one episode: `(start, end)` index ranges.
fn episode_runs(m: &LatentMap) -> Vec<(usize, usize)> {
    let n = m.trace.as_ref().map_or(0, Vec::len);
    let Some(ep) = &m.trace_episodes else {
        return if n > 0 { vec![(0, n)] } else { Vec::new() };
    };
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..=n {
        if i == n || ep[i] != ep[start] {
            runs.push((start, i));
            start = i;
        }
    }
    runs
}

fn check_codes(what: &str, pts: &[Vec<f64>], dim: usize) -> Result<(), String> {
    for (i, p) in pts.iter().enumerate() {
        if p.len() != dim {
            return Err(format!(
                "{what} {i} has dimension {}, expected {dim}",
                p.len()
            ));
        }
        if let Some(v) = p.iter().find(|v| !style::plottable(**v)) {
            return Err(format!(
                "{what} {i} has a coordinate that is not finite or beyond ±1e300: {v}"
            ));
        }
    }
    Ok(())
}

fn check_labels(what: &str, labels: &[usize], n_classes: usize) -> Result<(), String> {
    if let Some((i, &l)) = labels.iter().enumerate().find(|(_, &l)| l >= n_classes) {
        return Err(format!(
            "{what} {i} is {l} but there are only {n_classes} class names"
        ));
    }
    Ok(())
}

fn check_episodes(ep: &[usize], n: usize) -> Result<(), String> {
    if ep.len() != n {
        return Err(format!(
            "{} trace episode ids for {n} trace points",
            ep.len()
        ));
    }
    let mut seen = std::collections::HashSet::new();
    for (i, w) in ep.windows(2).enumerate() {
        if w[0] != w[1] {
            seen.insert(w[0]);
            if seen.contains(&w[1]) {
                return Err(format!(
                    "trace point {}: episode {} comes back after episode {} (the points of an episode must be consecutive)",
                    i + 1,
                    w[1],
                    w[0]
                ));
            }
        }
    }
    Ok(())
}

fn validate(m: &LatentMap) -> Result<usize, String> {
    let first = m.points.first().ok_or("no latent points to draw")?;
    let dim = first.len();
    if !(2..=LATENT_MAX_DIM).contains(&dim) {
        return Err(format!(
            "latent codes must have 2 to {LATENT_MAX_DIM} coordinates (project them first), got {dim}"
        ));
    }
    if !m.axes.is_empty() && m.axes.len() != dim {
        return Err(format!("{} axis names for {dim}-D codes", m.axes.len()));
    }
    check_codes("point", &m.points, dim)?;
    if m.labels.len() != m.points.len() {
        return Err(format!(
            "{} labels for {} points",
            m.labels.len(),
            m.points.len()
        ));
    }
    check_labels("label of point", &m.labels, m.class_names.len())?;
    match (&m.trace, &m.trace_labels) {
        (None, Some(_)) => return Err("trace_labels given without a trace".into()),
        (Some(t), tl) => {
            if t.is_empty() {
                return Err("the trace has no points".into());
            }
            check_codes("trace point", t, dim)?;
            if let Some(tl) = tl {
                if tl.len() != t.len() {
                    return Err(format!(
                        "{} trace labels for {} trace points",
                        tl.len(),
                        t.len()
                    ));
                }
                check_labels("label of trace point", tl, m.class_names.len())?;
            }
            if let Some(ep) = &m.trace_episodes {
                check_episodes(ep, t.len())?;
            }
        }
        (None, None) => {}
    }
    if m.trace.is_none() && m.trace_episodes.is_some() {
        return Err("trace_episodes given without a trace".into());
    }
    for (name, p) in &m.paths {
        if p.is_empty() {
            return Err(format!("path '{name}' has no points"));
        }
        check_codes(&format!("path '{name}' point"), p, dim)?;
    }
    Ok(dim)
}

struct MapFigure<'a> {
    map: &'a LatentMap,
    dim: usize,
}

const TRACE: RGBColor = RGBColor(170, 0, 20);

impl Figure for MapFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let m = self.map;
        let body = style::title_area(root, &m.title, 60)?;

        // Legend: classes present, then trace, then paths.
        let mut present = vec![0usize; m.class_names.len()];
        for &l in m.labels.iter().chain(m.trace_labels.iter().flatten()) {
            present[l] += 1;
        }
        let mut entries: Vec<LegendEntry> = m
            .class_names
            .iter()
            .enumerate()
            .filter(|(i, _)| present[*i] > 0)
            .map(|(i, n)| LegendEntry {
                label: n.clone(),
                swatch: Swatch::Dot(style::category(i)),
            })
            .collect();
        if m.trace.is_some() {
            let runs = episode_runs(m).len();
            entries.push(LegendEntry {
                label: if runs > 1 {
                    format!("trace: {runs} episodes, each its own line, numbered at its start")
                } else {
                    "trace".into()
                },
                swatch: Swatch::Line(TRACE),
            });
            entries.push(LegendEntry {
                label: "trace start".into(),
                swatch: Swatch::Triangle(TRACE),
            });
            entries.push(LegendEntry {
                label: "trace end".into(),
                swatch: Swatch::EndSquare(TRACE),
            });
        }
        for (i, (name, _)) in m.paths.iter().enumerate() {
            entries.push(LegendEntry {
                label: name.clone(),
                swatch: Swatch::Line(style::path_colour(i)),
            });
        }
        let lw = style::legend_width(&body, &entries, 340);
        let (plots, legend) = body.split_horizontally(body.dim_in_pixel().0 - lw);
        style::draw_legend(&legend, &entries, 50)?;

        let pairs = coordinate_pairs(self.dim);
        let cols = pairs.len().min(3);
        let panels = plots.split_evenly((pairs.len().div_ceil(cols), cols));
        for (panel, &(a, b)) in panels.iter().zip(&pairs) {
            self.panel(panel, a, b)?;
        }
        Ok(())
    }
}

impl MapFigure<'_> {
    /// The name of coordinate `a` (`z1`, … when none is given).
    fn axis_name(&self, a: usize) -> String {
        self.map
            .axes
            .get(a)
            .cloned()
            .unwrap_or_else(|| format!("z{}", a + 1))
    }

    /// Axis-title font size: 22 px, smaller when a name would not fit the
    /// panel (down to 13 px).
    fn axis_font<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> f64 {
        let (w, h) = area.dim_in_pixel();
        let room = w.min(h).saturating_sub(110);
        let widest = |size: f64| {
            (0..self.dim)
                .map(|a| style::text_width(&self.axis_name(a), &style::text(size)))
                .max()
                .unwrap_or(0)
        };
        let mut size = 22.0;
        while size > 13.0 && widest(size) > room {
            size -= 1.0;
        }
        size
    }

    fn all_codes(&self) -> impl Iterator<Item = &Vec<f64>> {
        let m = self.map;
        m.points
            .iter()
            .chain(m.trace.iter().flatten())
            .chain(m.paths.iter().flat_map(|p| p.1.iter()))
    }

    fn panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        a: usize,
        b: usize,
    ) -> DrawResult {
        let m = self.map;
        let (x0, x1) = min_max(self.all_codes().map(|p| p[a]));
        let (y0, y1) = min_max(self.all_codes().map(|p| p[b]));
        let (x0, x1) = style::padded(x0, x1, 0.04);
        let (y0, y1) = style::padded(y0, y1, 0.04);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(55)
            .y_label_area_size(75)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(self.axis_name(a))
            .y_desc(self.axis_name(b))
            .axis_desc_style(style::text(self.axis_font(area)))
            .label_style(style::text(16.0))
            .x_label_formatter(&|v| style::tick(*v))
            .y_label_formatter(&|v| style::tick(*v))
            .x_labels(8)
            .y_labels(8)
            .max_light_lines(4)
            .light_line_style(RGBColor(242, 242, 242))
            .bold_line_style(RGBColor(222, 222, 222))
            .axis_style(RGBColor(80, 80, 80))
            .draw()?;

        // Scatter, class by class; small points for big data sets.
        let r = if m.points.len() > 3000 {
            2
        } else if m.points.len() > 500 {
            3
        } else {
            4
        };
        for class in 0..m.class_names.len() {
            let col = style::category(class).mix(0.6);
            chart.draw_series(
                m.points
                    .iter()
                    .zip(&m.labels)
                    .filter(|(_, &l)| l == class)
                    .map(|(p, _)| Circle::new((p[a], p[b]), r, col.filled())),
            )?;
        }

        // Planned paths with a white halo so that they read over the scatter.
        for (i, (_, p)) in m.paths.iter().enumerate() {
            let col = style::path_colour(i);
            let xy: Vec<(f64, f64)> = p.iter().map(|q| (q[a], q[b])).collect();
            let plot = chart.plotting_area();
            style::polyline_in(plot, &xy, &WHITE, 7)?;
            style::polyline_in(plot, &xy, &col, 3)?;
            for &q in &xy {
                plot.draw(&Circle::new(q, 4, col.filled()))?;
            }
        }
        if let Some(t) = &m.trace {
            let xy: Vec<(f64, f64)> = t.iter().map(|q| (q[a], q[b])).collect();
            self.trace(&chart, area, &xy)?;
        }
        Ok(())
    }
}

impl MapFigure<'_> {
    /// The trace: one line per episode, class-coloured dots along it, and per
    /// episode a numbered start triangle and an end square.
    fn trace<DB: DrawingBackend>(
        &self,
        chart: &ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
        area: &DrawingArea<DB, Shift>,
        xy: &[(f64, f64)],
    ) -> DrawResult {
        let m = self.map;
        let plot = chart.plotting_area();
        let runs = episode_runs(m);
        for &(s, e) in &runs {
            style::polyline_in(plot, &xy[s..e], &WHITE, 6)?;
            style::polyline_in(plot, &xy[s..e], &TRACE, 3)?;
        }
        if let Some(tl) = &m.trace_labels {
            let step = (xy.len() / 150).max(1);
            for (&q, &l) in xy.iter().zip(tl).step_by(step) {
                plot.draw(
                    &(EmptyElement::at(q)
                        + Circle::new((0, 0), 5, style::category(l).filled())
                        + Circle::new((0, 0), 5, TRACE.stroke_width(1))),
                )?;
            }
        }
        // `map_coordinate` gives backend pixels; `area` draws in its own pixels.
        let (ax, ay) = area.get_base_pixel();
        let px = |q: &(f64, f64)| {
            let p = plot.map_coordinate(q);
            (p.0 - ax, p.1 - ay)
        };
        let number = style::bold(14.0).pos(Pos::new(HPos::Left, VPos::Bottom));
        for (n, &(s, e)) in runs.iter().enumerate() {
            style::draw_end_square(area, px(&xy[e - 1]), 8, TRACE)?;
            let start = px(&xy[s]);
            style::draw_triangle(area, start, 11, TRACE)?;
            if runs.len() > 1 {
                area.draw_text(&(n + 1).to_string(), &number, (start.0 + 9, start.1 - 6))?;
            }
        }
        Ok(())
    }
}
