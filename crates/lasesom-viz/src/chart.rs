//! Line charts: loss curves (train / validation loss per epoch), R² against
//! the number of harmonics, kNN accuracy against k, …

use std::path::Path;

use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::output::{render, DrawResult, Figure, FigureInfo};
use crate::style::{self, LegendEntry, Swatch};
use crate::VizError;

/// Width and height of the line charts, in pixels.
pub const CHART_SIZE: (u32, u32) = (1200, 800);

/// One named curve: `(x, y)` points drawn in the given order.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// The points, in drawing order.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series from a name and points.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
        }
    }

    /// A series `y[i]` against `x = start + i` (e.g. losses per epoch from 1).
    pub fn from_values(name: impl Into<String>, start: f64, ys: &[f64]) -> Self {
        let points = ys
            .iter()
            .enumerate()
            .map(|(i, &y)| (start + i as f64, y))
            .collect();
        Self {
            name: name.into(),
            points,
        }
    }
}

/// A general line chart.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LineChart {
    /// Figure title.
    pub title: String,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// The curves; one legend entry and one colour each.
    pub series: Vec<Series>,
    /// Fixed vertical range; `None` fits the data with a small margin.
    pub y_range: Option<(f64, f64)>,
    /// Logarithmic vertical axis (every `y` must then be positive).
    pub log_y: bool,
}

/// Draws a line chart (one coloured line per series, dots at the points when a
/// series has at most 60 of them, legend on the right).
///
/// # Errors
/// [`VizError::InvalidInput`] when there is no series, a series has no point,
/// a value is not finite, `y_range` is empty or not finite, or `log_y` is set
/// and a `y` (or the range) is not positive; output errors as in
/// [`VizError`].
pub fn line_chart(path: impl AsRef<Path>, chart: &LineChart) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    validate(chart).map_err(|reason| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    })?;
    render(path, CHART_SIZE, &LineFigure(chart))
}

/// Draws training curves (loss per epoch), e.g. `train` and `validation`.
///
/// The x axis is labelled `epoch`, the y axis `loss`; `log_y` selects a
/// logarithmic loss axis.
///
/// # Errors
/// As [`line_chart`].
pub fn loss_curves(
    path: impl AsRef<Path>,
    title: &str,
    series: &[Series],
    log_y: bool,
) -> Result<FigureInfo, VizError> {
    let chart = LineChart {
        title: title.to_string(),
        x_label: "epoch".into(),
        y_label: if log_y {
            "loss (log scale)".into()
        } else {
            "loss".into()
        },
        series: series.to_vec(),
        y_range: None,
        log_y,
    };
    line_chart(path, &chart)
}

fn validate(c: &LineChart) -> Result<(), String> {
    if c.series.is_empty() {
        return Err("no series to draw".into());
    }
    for s in &c.series {
        if s.points.is_empty() {
            return Err(format!("series '{}' has no points", s.name));
        }
        if let Some((i, p)) = s
            .points
            .iter()
            .enumerate()
            .find(|(_, p)| !style::plottable(p.0) || !style::plottable(p.1))
        {
            return Err(format!(
                "series '{}' point {i} is not finite or beyond ±1e300: ({}, {})",
                s.name, p.0, p.1
            ));
        }
        if c.log_y {
            if let Some((i, p)) = s.points.iter().enumerate().find(|(_, p)| p.1 <= 0.0) {
                return Err(format!(
                    "series '{}' point {i} has y = {} but the log axis needs y > 0",
                    s.name, p.1
                ));
            }
        }
    }
    if let Some((lo, hi)) = c.y_range {
        if !style::plottable(lo) || !style::plottable(hi) || lo >= hi {
            return Err(format!("y_range ({lo}, {hi}) must be finite with lo < hi"));
        }
        if c.log_y && lo <= 0.0 {
            return Err(format!(
                "y_range ({lo}, {hi}) must be positive on a log axis"
            ));
        }
    }
    Ok(())
}

struct LineFigure<'a>(&'a LineChart);

impl Figure for LineFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let c = self.0;
        let body = style::title_area(root, &c.title, 60)?;
        let entries: Vec<LegendEntry> = c
            .series
            .iter()
            .enumerate()
            .map(|(i, s)| LegendEntry {
                label: s.name.clone(),
                swatch: Swatch::Line(style::category(i)),
            })
            .collect();
        let lw = style::legend_width(&body, &entries, 360);
        let (plot, legend) = body.split_horizontally(body.dim_in_pixel().0 - lw);
        style::draw_legend(&legend, &entries, 40)?;

        let all = || c.series.iter().flat_map(|s| s.points.iter());
        let (xmin, xmax) = min_max(all().map(|p| p.0));
        let (xlo, xhi) = style::padded(xmin, xmax, 0.02);
        let (ymin, ymax) = min_max(all().map(|p| p.1));
        let mut builder = ChartBuilder::on(&plot);
        builder
            .margin_left(10)
            .margin_right(20)
            .margin_top(10)
            .margin_bottom(10);
        builder.x_label_area_size(60).y_label_area_size(90);
        if c.log_y {
            let (lo, hi) = match c.y_range {
                // A user range narrower than the rounding error would hang the tick generator.
                Some((a, b)) if b / a > 1.0 + 1e-9 => (a, b),
                Some((a, b)) => style::padded_log(a, b),
                None => style::padded_log(ymin, ymax),
            };
            let mut chart = builder.build_cartesian_2d(xlo..xhi, (lo..hi).log_scale())?;
            mesh(&mut chart, c)?;
            lines(&mut chart, c)
        } else {
            let (lo, hi) = c.y_range.map_or_else(
                || style::padded(ymin, ymax, 0.05),
                |(a, b)| style::safe_range(a, b),
            );
            let mut chart = builder.build_cartesian_2d(xlo..xhi, lo..hi)?;
            mesh(&mut chart, c)?;
            lines(&mut chart, c)
        }
    }
}

fn mesh<DB: DrawingBackend, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, Y>>,
    c: &LineChart,
) -> DrawResult
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(c.x_label.as_str())
        .y_desc(c.y_label.as_str())
        .axis_desc_style(style::text(22.0))
        .label_style(style::text(17.0))
        .x_label_formatter(&|v| style::tick(*v))
        .y_label_formatter(&|v| style::tick(*v))
        .x_labels(10)
        .y_labels(10)
        .max_light_lines(4)
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .axis_style(RGBColor(80, 80, 80))
        .draw()?;
    Ok(())
}

fn lines<DB: DrawingBackend, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, Y>>,
    c: &LineChart,
) -> DrawResult
where
    Y: Ranged<ValueType = f64>,
{
    for (i, s) in c.series.iter().enumerate() {
        let col = style::category(i);
        style::polyline_in(chart.plotting_area(), &s.points, &col, 3)?;
        if s.points.len() <= 60 {
            chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 4, col.filled())))?;
        }
    }
    Ok(())
}

/// Minimum and maximum of finite values (the caller guarantees at least one).
pub(crate) fn min_max(it: impl Iterator<Item = f64>) -> (f64, f64) {
    it.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    })
}

/// One cross-validated curve: the score of every fold at every `x` (e.g. kNN
/// accuracy per test fold at each k).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct CvCurve {
    /// Legend text.
    pub name: String,
    /// The `x` values (e.g. k), in drawing order.
    pub x: Vec<f64>,
    /// `fold_scores[i][f]`: the score at `x[i]` on fold `f`; every `x` has
    /// the same number of folds (at least one).
    pub fold_scores: Vec<Vec<f64>>,
}

/// Cross-validated curves: the mean over folds as a line, the range over
/// folds (lowest to highest fold) as a shaded band around it.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct CvChart {
    /// Figure title.
    pub title: String,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// The curves; one legend entry and one colour each.
    pub curves: Vec<CvCurve>,
}

impl CvCurve {
    /// Mean, lowest and highest fold score at each `x`.
    fn summary(&self) -> Vec<(f64, f64, f64, f64)> {
        self.x
            .iter()
            .zip(&self.fold_scores)
            .map(|(&x, f)| {
                let mean = f.iter().sum::<f64>() / f.len() as f64;
                let (lo, hi) = min_max(f.iter().copied());
                (x, mean, lo, hi)
            })
            .collect()
    }
}

/// Draws cross-validated curves: per curve the mean over folds (line and
/// dots) and a band from the lowest to the highest fold score, so that a
/// difference between curves can be read against the spread of the folds.
///
/// # Shapes
/// Every curve: `fold_scores` is `x.len() × folds`, `folds ≥ 1`, the same for
/// every `x` of the curve.
///
/// # Errors
/// [`VizError::InvalidInput`] when there is no curve, a curve has no point,
/// `x` and `fold_scores` differ in length, a point has no fold or another
/// number of folds than the first, or a value is not finite; output errors as
/// in [`VizError`].
pub fn cv_chart(path: impl AsRef<Path>, chart: &CvChart) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    validate_cv(chart).map_err(|reason| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    })?;
    render(path, CHART_SIZE, &CvFigure(chart))
}

fn validate_cv(c: &CvChart) -> Result<(), String> {
    if c.curves.is_empty() {
        return Err("no curves to draw".into());
    }
    for cv in &c.curves {
        let n = &cv.name;
        if cv.x.is_empty() {
            return Err(format!("curve '{n}' has no points"));
        }
        if cv.x.len() != cv.fold_scores.len() {
            return Err(format!(
                "curve '{n}' has {} x values but {} rows of fold scores",
                cv.x.len(),
                cv.fold_scores.len()
            ));
        }
        let folds = cv.fold_scores[0].len();
        if folds == 0 {
            return Err(format!("curve '{n}' point 0 has no fold scores"));
        }
        for (i, (x, f)) in cv.x.iter().zip(&cv.fold_scores).enumerate() {
            if f.len() != folds {
                return Err(format!(
                    "curve '{n}' point {i} has {} fold scores, point 0 has {folds}",
                    f.len()
                ));
            }
            if !style::plottable(*x) || f.iter().any(|v| !style::plottable(*v)) {
                return Err(format!(
                    "curve '{n}' point {i} has a value that is not finite or beyond ±1e300"
                ));
            }
        }
    }
    Ok(())
}

struct CvFigure<'a>(&'a CvChart);

impl Figure for CvFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let c = self.0;
        let body = style::title_area(root, &c.title, 60)?;
        let folds = c.curves[0].fold_scores[0].len();
        let mut entries: Vec<LegendEntry> = c
            .curves
            .iter()
            .enumerate()
            .map(|(i, s)| LegendEntry {
                label: s.name.clone(),
                swatch: Swatch::Line(style::category(i)),
            })
            .collect();
        entries.push(LegendEntry {
            label: format!("line: mean of {folds} folds; band: lowest to highest fold"),
            swatch: Swatch::Square(RGBColor(200, 200, 200)),
        });
        let lw = style::legend_width(&body, &entries, 380);
        let (plot, legend) = body.split_horizontally(body.dim_in_pixel().0 - lw);
        style::draw_legend(&legend, &entries, 40)?;

        let sums: Vec<Vec<(f64, f64, f64, f64)>> = c.curves.iter().map(CvCurve::summary).collect();
        let all = || sums.iter().flatten();
        let (xmin, xmax) = min_max(all().map(|p| p.0));
        let (ymin, _) = min_max(all().map(|p| p.2));
        let (_, ymax) = min_max(all().map(|p| p.3));
        let (xlo, xhi) = style::padded(xmin, xmax, 0.02);
        let (ylo, yhi) = style::padded(ymin, ymax, 0.05);
        let mut chart = ChartBuilder::on(&plot)
            .margin_left(10)
            .margin_right(20)
            .margin_top(10)
            .margin_bottom(10)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d(xlo..xhi, ylo..yhi)?;
        let line = LineChart {
            title: String::new(),
            x_label: c.x_label.clone(),
            y_label: c.y_label.clone(),
            ..LineChart::default()
        };
        mesh(&mut chart, &line)?;
        for (i, s) in sums.iter().enumerate() {
            let col = style::category(i);
            let mut band: Vec<(f64, f64)> = s.iter().map(|p| (p.0, p.3)).collect();
            band.extend(s.iter().rev().map(|p| (p.0, p.2)));
            chart.draw_series(std::iter::once(Polygon::new(band, col.mix(0.18).filled())))?;
            let lo: Vec<(f64, f64)> = s.iter().map(|p| (p.0, p.2)).collect();
            let hi: Vec<(f64, f64)> = s.iter().map(|p| (p.0, p.3)).collect();
            style::polyline_in(chart.plotting_area(), &lo, &col.mix(0.5), 1)?;
            style::polyline_in(chart.plotting_area(), &hi, &col.mix(0.5), 1)?;
        }
        for (i, s) in sums.iter().enumerate() {
            let col = style::category(i);
            let mean: Vec<(f64, f64)> = s.iter().map(|p| (p.0, p.1)).collect();
            style::polyline_in(chart.plotting_area(), &mean, &col, 3)?;
            if mean.len() <= 60 {
                chart.draw_series(mean.iter().map(|&p| Circle::new(p, 4, col.filled())))?;
            }
        }
        Ok(())
    }
}
