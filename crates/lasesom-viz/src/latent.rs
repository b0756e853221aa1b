//! Latent-space maps: codes coloured by class, an optional trajectory trace
//! and optional planned paths (the analogue of the paper's Fig. 11a).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::chart::min_max;
use crate::output::{render, DrawResult, Figure, FigureInfo};
use crate::style::{self, LegendEntry, Swatch};
use crate::VizError;

/// Size of a map of 2-D codes.
pub const LATENT_SIZE_2D: (u32, u32) = (1200, 900);
/// Size of a map of 3-D codes (three panels side by side).
pub const LATENT_SIZE_3D: (u32, u32) = (1950, 720);

/// A map of latent codes.
///
/// Codes are 2-D or 3-D (every point, trace point and path point of one map
/// has the same dimension). 2-D codes are drawn as one scatter plot; 3-D codes
/// as three panels, the projections on (z1, z2), (z1, z3) and (z2, z3), so that
/// no depth is hidden. Project higher-dimensional codes (PCA, t-SNE) first.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LatentMap {
    /// Figure title.
    pub title: String,
    /// One code per shape, `p × d` with `d` 2 or 3.
    pub points: Vec<Vec<f64>>,
    /// Class of each code, `p` values, each `< class_names.len()`.
    pub labels: Vec<usize>,
    /// Legend names of the classes.
    pub class_names: Vec<String>,
    /// A trajectory (e.g. a recorded deformation), drawn as a dark red line with
    /// a triangle at its start and a square at its end.
    pub trace: Option<Vec<Vec<f64>>>,
    /// Predicted class of each trace point (same length as `trace`), drawn as
    /// class-coloured dots along the trace.
    pub trace_labels: Option<Vec<usize>>,
    /// Planned paths (name, codes in order), drawn as thick lines with their nodes.
    pub paths: Vec<(String, Vec<Vec<f64>>)>,
}

/// Draws a latent map.
///
/// # Shapes
/// `points`: `p × d`, `labels`: `p`, `trace`: `t × d`, `trace_labels`: `t`,
/// every path: `m × d`, with `d ∈ {2, 3}`.
///
/// # Errors
/// [`VizError::InvalidInput`] when there are no points, dimensions differ or
/// are not 2 or 3, lengths disagree, a label has no class name, a value is not
/// finite, or the trace / a path is empty; output errors as in [`VizError`].
pub fn latent_map(path: impl AsRef<Path>, map: &LatentMap) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    let dim = validate(map).map_err(|reason| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    })?;
    let size = if dim == 2 {
        LATENT_SIZE_2D
    } else {
        LATENT_SIZE_3D
    };
    render(path, size, &MapFigure { map, dim })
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

fn validate(m: &LatentMap) -> Result<usize, String> {
    let first = m.points.first().ok_or("no latent points to draw")?;
    let dim = first.len();
    if dim != 2 && dim != 3 {
        return Err(format!(
            "latent codes must be 2-D or 3-D (project them first), got {dim}-D"
        ));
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
        }
        (None, None) => {}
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
            entries.push(LegendEntry {
                label: "trace".into(),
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

        let pairs: &[(usize, usize)] = if self.dim == 2 {
            &[(0, 1)]
        } else {
            &[(0, 1), (0, 2), (1, 2)]
        };
        let panels = plots.split_evenly((1, pairs.len()));
        for (panel, &(a, b)) in panels.iter().zip(pairs) {
            self.panel(panel, a, b)?;
        }
        Ok(())
    }
}

impl MapFigure<'_> {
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
            .x_desc(format!("z{}", a + 1))
            .y_desc(format!("z{}", b + 1))
            .axis_desc_style(style::text(22.0))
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
            chart.draw_series(LineSeries::new(xy.iter().copied(), WHITE.stroke_width(7)))?;
            chart.draw_series(LineSeries::new(xy.iter().copied(), col.stroke_width(3)))?;
            chart.draw_series(xy.iter().map(|&q| Circle::new(q, 4, col.filled())))?;
        }

        if let Some(t) = &m.trace {
            let xy: Vec<(f64, f64)> = t.iter().map(|q| (q[a], q[b])).collect();
            chart.draw_series(LineSeries::new(xy.iter().copied(), WHITE.stroke_width(6)))?;
            chart.draw_series(LineSeries::new(xy.iter().copied(), TRACE.stroke_width(3)))?;
            if let Some(tl) = &m.trace_labels {
                let step = (xy.len() / 150).max(1);
                chart.draw_series(xy.iter().zip(tl).step_by(step).map(|(&q, &l)| {
                    EmptyElement::at(q)
                        + Circle::new((0, 0), 5, style::category(l).filled())
                        + Circle::new((0, 0), 5, TRACE.stroke_width(1))
                }))?;
            }
            let plot = chart.plotting_area();
            let s = plot.map_coordinate(&xy[0]);
            let e = plot.map_coordinate(&xy[xy.len() - 1]);
            // `map_coordinate` gives backend pixels; `area` draws in its own pixels.
            let (ax, ay) = area.get_base_pixel();
            let shift = |p: (i32, i32)| (p.0 - ax, p.1 - ay);
            style::draw_end_square(area, shift(e), 8, TRACE)?;
            style::draw_triangle(area, shift(s), 11, TRACE)?;
        }
        Ok(())
    }
}
