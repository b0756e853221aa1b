//! Classification results: confusion-matrix heat maps and grouped bar charts.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::output::{render, DrawResult, Figure, FigureInfo};
use crate::style::{self, LegendEntry, Swatch};
use crate::VizError;

/// A confusion matrix: `counts[t][p]` shapes of true class `t` predicted as `p`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ConfusionMatrix {
    /// Figure title.
    pub title: String,
    /// Class names, `c` of them.
    pub class_names: Vec<String>,
    /// `c × c` counts, rows = true class, columns = predicted class.
    pub counts: Vec<Vec<u64>>,
}

/// Draws a confusion matrix as a heat map. Cells are coloured by the row-wise
/// fraction (recall of the true class) and show the count and that
/// percentage; the subtitle gives the overall accuracy.
///
/// # Shapes
/// `counts`: `c × c` with `c = class_names.len() ≥ 1`.
///
/// # Errors
/// [`VizError::InvalidInput`] when there is no class, `counts` is not
/// `c × c`, or all counts are zero; output errors as in [`VizError`].
pub fn confusion_matrix(
    path: impl AsRef<Path>,
    cm: &ConfusionMatrix,
) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    let invalid = |reason: String| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    };
    let c = cm.class_names.len();
    if c == 0 {
        return Err(invalid("no classes".into()));
    }
    if cm.counts.len() != c {
        return Err(invalid(format!(
            "{} rows of counts for {c} classes",
            cm.counts.len()
        )));
    }
    if let Some((i, r)) = cm.counts.iter().enumerate().find(|(_, r)| r.len() != c) {
        return Err(invalid(format!(
            "row {i} of counts has {} entries, expected {c}",
            r.len()
        )));
    }
    if cm.counts.iter().flatten().all(|&v| v == 0) {
        return Err(invalid("all counts are zero".into()));
    }
    let cell = (640 / c as u32).clamp(36, 120);
    let longest = cm
        .class_names
        .iter()
        .map(|n| n.chars().count())
        .max()
        .unwrap_or(1)
        .min(28) as u32;
    let label_w = longest * 10 + 30;
    let w = (label_w + c as u32 * cell + 260).max(900);
    let h = (60 + 50 + c as u32 * cell + label_w + 60).max(700);
    render(path, (w, h), &CmFigure { cm, cell, label_w })
}

struct CmFigure<'a> {
    cm: &'a ConfusionMatrix,
    cell: u32,
    label_w: u32,
}

const BLUE_HI: RGBColor = RGBColor(8, 48, 107);

fn blues(t: f64) -> RGBColor {
    // White to dark blue.
    style::lighten(BLUE_HI, 1.0 - t.clamp(0.0, 1.0))
}

impl Figure for CmFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let cm = self.cm;
        let c = cm.class_names.len();
        let body = style::title_area(root, &cm.title, 60)?;
        let total: u64 = cm.counts.iter().flatten().sum();
        let correct: u64 = (0..c).map(|i| cm.counts[i][i]).sum();
        let sub = style::text(18.0)
            .color(&style::TEXT_DIM)
            .pos(Pos::new(HPos::Center, VPos::Center));
        let (w, _) = body.dim_in_pixel();
        body.draw_text(
            &format!(
                "accuracy {:.1} % ({correct} of {total})",
                100.0 * correct as f64 / total as f64
            ),
            &sub,
            (w as i32 / 2, 8),
        )?;
        let cell = self.cell as i32;
        let grid = c as i32 * cell;
        let x0 = self.label_w as i32
            + 40
            + ((w as i32 - 260 - self.label_w as i32 - 40 - grid).max(0)) / 2;
        let y0 = 50;
        for (t, row) in cm.counts.iter().enumerate() {
            let row_sum: u64 = row.iter().sum();
            for (p, &v) in row.iter().enumerate() {
                let frac = if row_sum > 0 {
                    v as f64 / row_sum as f64
                } else {
                    0.0
                };
                let at = (x0 + p as i32 * cell, y0 + t as i32 * cell);
                self.draw_cell(&body, at, v, frac)?;
            }
        }
        self.draw_labels(&body, (x0, y0), grid)?;
        draw_colour_bar(&body, (x0 + grid + 40, y0), grid.clamp(120, 400))
    }
}

impl CmFigure<'_> {
    /// One cell at `(x, y)`: its shade by the row fraction, the count and (large
    /// cells) the percentage.
    fn draw_cell<DB: DrawingBackend>(
        &self,
        body: &DrawingArea<DB, Shift>,
        (x, y): (i32, i32),
        v: u64,
        frac: f64,
    ) -> DrawResult {
        let cell = self.cell as i32;
        let big = cell >= 60;
        let num = style::text(if big { 17.0 } else { 12.0 });
        body.draw(&Rectangle::new(
            [(x, y), (x + cell, y + cell)],
            blues(frac).filled(),
        ))?;
        body.draw(&Rectangle::new(
            [(x, y), (x + cell, y + cell)],
            WHITE.stroke_width(1),
        ))?;
        let col = if frac > 0.5 { WHITE } else { style::TEXT };
        let centre = (x + cell / 2, y + cell / 2);
        let at_centre = Pos::new(HPos::Center, VPos::Center);
        if v == 0 {
            let st = num.color(&RGBColor(185, 185, 185)).pos(at_centre);
            body.draw_text("0", &st, centre)?;
        } else if big {
            let st = num.color(&col).pos(at_centre);
            body.draw_text(&v.to_string(), &st, (centre.0, centre.1 - 10))?;
            let st2 = style::text(13.0).color(&col).pos(at_centre);
            body.draw_text(
                &format!("{:.0} %", 100.0 * frac),
                &st2,
                (centre.0, centre.1 + 11),
            )?;
        } else {
            let st = num.color(&col).pos(at_centre);
            body.draw_text(&v.to_string(), &st, centre)?;
        }
        Ok(())
    }

    /// Class names (rows on the left, columns below, vertical) and the axis titles.
    fn draw_labels<DB: DrawingBackend>(
        &self,
        body: &DrawingArea<DB, Shift>,
        (x0, y0): (i32, i32),
        grid: i32,
    ) -> DrawResult {
        let cm = self.cm;
        let cell = self.cell as i32;
        let lab = style::text(16.0);
        let max_chars = 28;
        for (i, name) in cm.class_names.iter().enumerate() {
            let y = y0 + i as i32 * cell + cell / 2;
            let st = lab.clone().pos(Pos::new(HPos::Right, VPos::Center));
            body.draw_text(&style::fit(name, max_chars), &st, (x0 - 8, y))?;
            let x = x0 + i as i32 * cell + cell / 2;
            let st = lab
                .clone()
                .transform(FontTransform::Rotate270)
                .pos(Pos::new(HPos::Right, VPos::Center));
            body.draw_text(&style::fit(name, max_chars), &st, (x, y0 + grid + 8))?;
        }
        let widest = cm
            .class_names
            .iter()
            .map(|n| {
                body.estimate_text_size(&style::fit(n, max_chars), &lab)
                    .map(|s| s.0 as i32)
                    .unwrap_or(100)
            })
            .max()
            .unwrap_or(100);
        let axis = style::bold(18.0);
        body.draw_text(
            "true class",
            &axis
                .clone()
                .transform(FontTransform::Rotate270)
                .pos(Pos::new(HPos::Center, VPos::Center)),
            (16, y0 + grid / 2),
        )?;
        body.draw_text(
            "predicted class",
            &axis.pos(Pos::new(HPos::Center, VPos::Bottom)),
            (
                x0 + grid / 2,
                y0 + grid + widest.min(self.label_w as i32) + 44,
            ),
        )?;
        Ok(())
    }
}

/// The colour bar (`bh` pixels high, top left at `(bx, y0)`) with its ticks.
fn draw_colour_bar<DB: DrawingBackend>(
    body: &DrawingArea<DB, Shift>,
    (bx, y0): (i32, i32),
    bh: i32,
) -> DrawResult {
    for k in 0..bh {
        let t = 1.0 - k as f64 / (bh - 1) as f64;
        body.draw(&Rectangle::new(
            [(bx, y0 + k), (bx + 22, y0 + k + 1)],
            blues(t).filled(),
        ))?;
    }
    body.draw(&Rectangle::new(
        [(bx, y0), (bx + 22, y0 + bh)],
        RGBColor(150, 150, 150),
    ))?;
    let st = style::text(15.0).pos(Pos::new(HPos::Left, VPos::Center));
    for (t, s) in [(1.0, "100 %"), (0.5, "50 %"), (0.0, "0 %")] {
        body.draw_text(s, &st, (bx + 30, y0 + ((1.0 - t) * (bh - 1) as f64) as i32))?;
    }
    let st = style::text(15.0)
        .color(&style::TEXT_DIM)
        .pos(Pos::new(HPos::Left, VPos::Center));
    body.draw_text("of true class", &st, (bx, y0 + bh + 20))?;
    Ok(())
}

/// A grouped bar chart: for each category one bar per series.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct BarChart {
    /// Figure title.
    pub title: String,
    /// Label of the value axis.
    pub y_label: String,
    /// Category names along the horizontal axis.
    pub categories: Vec<String>,
    /// `(series name, one value per category)`.
    pub series: Vec<(String, Vec<f64>)>,
    /// Fixed value range; `None` spans zero and the data.
    pub y_range: Option<(f64, f64)>,
}

/// Size of a bar chart.
pub const BAR_SIZE: (u32, u32) = (1200, 800);

/// Draws a grouped bar chart (e.g. kNN accuracy per feature space and data
/// set), with the value printed above each bar when there is room.
///
/// # Shapes
/// Every series has `categories.len()` values.
///
/// # Errors
/// [`VizError::InvalidInput`] when there is no category or series, a series
/// has the wrong length, a value is not finite or `y_range` is empty; output
/// errors as in [`VizError`].
pub fn bar_chart(path: impl AsRef<Path>, bars: &BarChart) -> Result<FigureInfo, VizError> {
    let path = path.as_ref();
    let invalid = |reason: String| VizError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    };
    if bars.categories.is_empty() {
        return Err(invalid("no categories".into()));
    }
    if bars.series.is_empty() {
        return Err(invalid("no series".into()));
    }
    for (name, v) in &bars.series {
        if v.len() != bars.categories.len() {
            return Err(invalid(format!(
                "series '{name}' has {} values for {} categories",
                v.len(),
                bars.categories.len()
            )));
        }
        if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !style::plottable(**x)) {
            return Err(invalid(format!(
                "series '{name}' value {i} is not finite or beyond ±1e300: {x}"
            )));
        }
    }
    if let Some((lo, hi)) = bars.y_range {
        if !style::plottable(lo) || !style::plottable(hi) || lo >= hi {
            return Err(invalid(format!(
                "y_range ({lo}, {hi}) must be finite with lo < hi"
            )));
        }
    }
    render(path, BAR_SIZE, &BarFigure(bars))
}

struct BarFigure<'a>(&'a BarChart);

/// The chart's value range: the given one, else the data's with zero included
/// and a margin above (and below, for negative values).
fn y_range(b: &BarChart) -> (f64, f64) {
    match b.y_range {
        Some((a, b)) => style::safe_range(a, b),
        None => {
            let (mn, mx) = crate::chart::min_max(b.series.iter().flat_map(|s| s.1.iter().copied()));
            let (mn, mx) = (mn.min(0.0), mx.max(0.0));
            let span = mx - mn;
            let lo = if mn < 0.0 { mn - 0.05 * span } else { 0.0 };
            let hi = mx + 0.08 * span;
            if lo.is_finite() && hi.is_finite() {
                style::safe_range(lo, hi)
            } else {
                style::safe_range(mn, mx)
            }
        }
    }
}

impl Figure for BarFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let b = self.0;
        let body = style::title_area(root, &b.title, 60)?;
        let entries: Vec<LegendEntry> = b
            .series
            .iter()
            .enumerate()
            .map(|(i, (n, _))| LegendEntry {
                label: n.clone(),
                swatch: Swatch::Square(style::category(i)),
            })
            .collect();
        let lw = style::legend_width(&body, &entries, 340);
        let (plot, legend) = body.split_horizontally(body.dim_in_pixel().0 - lw);
        style::draw_legend(&legend, &entries, 40)?;

        let (lo, hi) = y_range(b);
        let nc = b.categories.len();
        let mut chart = ChartBuilder::on(&plot)
            .margin_left(10)
            .margin_right(20)
            .margin_top(10)
            .margin_bottom(10)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d(0.0..nc as f64, lo..hi)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .y_desc(b.y_label.as_str())
            .axis_desc_style(style::text(22.0))
            .label_style(style::text(17.0))
            .y_label_formatter(&|v| style::tick(*v))
            .y_labels(10)
            .max_light_lines(4)
            .light_line_style(RGBColor(240, 240, 240))
            .bold_line_style(RGBColor(215, 215, 215))
            .axis_style(RGBColor(80, 80, 80))
            .draw()?;
        let ns = b.series.len();
        let group = 0.8;
        let bw = group / ns as f64;
        let base = 0.0f64.clamp(lo, hi);
        let value_style = style::text(if nc * ns <= 24 { 14.0 } else { 11.0 })
            .pos(Pos::new(HPos::Center, VPos::Bottom));
        let show_values = nc * ns <= 40;
        for (s, (_, vals)) in b.series.iter().enumerate() {
            let col = style::category(s);
            for (i, &v) in vals.iter().enumerate() {
                let x0 = i as f64 + 0.1 + s as f64 * bw;
                let x1 = x0 + bw * 0.92;
                let v_c = v.clamp(lo, hi);
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x0, base), (x1, v_c)],
                    col.filled(),
                )))?;
                if show_values {
                    chart.draw_series(std::iter::once(Text::new(
                        style::tick((v * 1000.0).round() / 1000.0),
                        (0.5 * (x0 + x1), v_c.max(base)),
                        value_style.clone(),
                    )))?;
                }
            }
        }
        // Category names under the groups.
        let plot_area = chart.plotting_area();
        let (ax, ay) = plot.get_base_pixel();
        let cat = style::text(17.0).pos(Pos::new(HPos::Center, VPos::Top));
        for (i, name) in b.categories.iter().enumerate() {
            let (px, py) = plot_area.map_coordinate(&(i as f64 + 0.5, lo));
            let max_chars = (80 / nc).max(6);
            plot.draw_text(&style::fit(name, max_chars), &cat, (px - ax, py - ay + 10))?;
        }
        Ok(())
    }
}
