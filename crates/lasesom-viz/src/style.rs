//! Colours, text styles, legends and small helpers shared by the figures.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontStyle;

use crate::output::{DrawResult, FONT};

/// Categorical palette (Tableau 10), for classes and series.
const TAB10: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Extra categorical colours (Tableau 20 light shades) after the first ten.
const TAB10_LIGHT: [RGBColor; 10] = [
    RGBColor(174, 199, 232),
    RGBColor(255, 187, 120),
    RGBColor(152, 223, 138),
    RGBColor(255, 152, 150),
    RGBColor(197, 176, 213),
    RGBColor(196, 156, 148),
    RGBColor(247, 182, 210),
    RGBColor(199, 199, 199),
    RGBColor(219, 219, 141),
    RGBColor(158, 218, 229),
];

/// Colour number `i` of the categorical palette (cycles after 20).
pub(crate) fn category(i: usize) -> RGBColor {
    let i = i % 20;
    if i < 10 {
        TAB10[i]
    } else {
        TAB10_LIGHT[i - 10]
    }
}

/// Colours for planned paths drawn over a latent map: dark and saturated so
/// they stand out from the pale class clouds.
pub(crate) fn path_colour(i: usize) -> RGBColor {
    // No red: the trajectory trace is dark red.
    const P: [RGBColor; 6] = [
        RGBColor(0, 0, 0),
        RGBColor(0, 70, 220),
        RGBColor(240, 140, 0),
        RGBColor(130, 0, 170),
        RGBColor(0, 150, 110),
        RGBColor(110, 110, 110),
    ];
    P[i % P.len()]
}

/// Viridis, sampled at 9 points and linearly interpolated; `t` in `[0, 1]`.
pub(crate) fn viridis(t: f64) -> RGBColor {
    const V: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (71.0, 44.0, 122.0),
        (59.0, 81.0, 139.0),
        (44.0, 113.0, 142.0),
        (33.0, 144.0, 141.0),
        (39.0, 173.0, 129.0),
        (92.0, 200.0, 99.0),
        (170.0, 220.0, 50.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (V.len() - 1) as f64;
    let i = (x.floor() as usize).min(V.len() - 2);
    let f = x - i as f64;
    let (a, b) = (V[i], V[i + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * f).round().clamp(0.0, 255.0) as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Blend `c` towards white by `amount` in `[0, 1]` (0: unchanged, 1: white).
pub(crate) fn lighten(c: RGBColor, amount: f64) -> RGBColor {
    let a = amount.clamp(0.0, 1.0);
    let m = |v: u8| (v as f64 + (255.0 - v as f64) * a).round() as u8;
    RGBColor(m(c.0), m(c.1), m(c.2))
}

/// Text colour used for labels.
pub(crate) const TEXT: RGBColor = RGBColor(30, 30, 30);
/// Secondary text colour.
pub(crate) const TEXT_DIM: RGBColor = RGBColor(90, 90, 90);

/// Regular text of `size` pixels.
pub(crate) fn text(size: f64) -> TextStyle<'static> {
    (FONT, size).into_font().color(&TEXT)
}

/// Bold text of `size` pixels.
pub(crate) fn bold(size: f64) -> TextStyle<'static> {
    // `FontDesc::style` keeps the old glyph data in plotters 0.3.7, so the bold
    // face must be chosen when the font is created.
    (FONT, size, FontStyle::Bold).into_font().color(&TEXT)
}

/// Draws `title` centred in the top `height` pixels of `root` and returns the rest.
pub(crate) fn title_area<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    height: u32,
) -> Result<DrawingArea<DB, Shift>, crate::output::DrawError> {
    let (top, rest) = root.split_vertically(height);
    let (w, h) = top.dim_in_pixel();
    let style = bold(28.0).pos(Pos::new(HPos::Center, VPos::Center));
    top.draw_text(&fit(title, 110), &style, (w as i32 / 2, h as i32 / 2 + 2))?;
    Ok(rest)
}

/// Shortens `s` to at most `max` characters with an ellipsis.
pub(crate) fn fit(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(max.saturating_sub(1)).collect();
        t.push('…');
        t
    }
}

/// How a legend entry is drawn.
#[derive(Clone, Copy)]
pub(crate) enum Swatch {
    /// A line segment with a dot.
    Line(RGBColor),
    /// A filled dot.
    Dot(RGBColor),
    /// A filled square (heat maps, bars).
    Square(RGBColor),
    /// An upward triangle with a dark edge.
    Triangle(RGBColor),
    /// A square with a dark edge.
    EndSquare(RGBColor),
}

/// One legend entry.
pub(crate) struct LegendEntry {
    pub(crate) label: String,
    pub(crate) swatch: Swatch,
}

/// Width in pixels a legend of `entries` needs (clamped to `[120, max]`).
pub(crate) fn legend_width<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    max: u32,
) -> u32 {
    let style = text(18.0);
    let widest = entries
        .iter()
        .map(|e| {
            area.estimate_text_size(&fit(&e.label, 40), &style)
                .map(|s| s.0)
                .unwrap_or(100)
        })
        .max()
        .unwrap_or(0);
    (widest + 70).clamp(120, max)
}

/// Draws a vertical legend in `area`, starting near the top.
pub(crate) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    top: i32,
) -> DrawResult {
    let style = text(18.0).pos(Pos::new(HPos::Left, VPos::Center));
    let (_, h) = area.dim_in_pixel();
    let step = 28;
    let max_rows = ((h as i32 - top - 10) / step).max(1) as usize;
    for (i, e) in entries.iter().enumerate() {
        let y = top + (i as i32) * step;
        if i + 1 == max_rows && entries.len() > max_rows {
            area.draw_text(&format!("… {} more", entries.len() - i), &style, (14, y))?;
            break;
        }
        draw_swatch(area, e.swatch, (26, y))?;
        area.draw_text(&fit(&e.label, 40), &style, (50, y))?;
    }
    Ok(())
}

/// Draws one swatch centred at `c`.
pub(crate) fn draw_swatch<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    swatch: Swatch,
    c: (i32, i32),
) -> DrawResult {
    let (x, y) = c;
    match swatch {
        Swatch::Line(col) => {
            area.draw(&PathElement::new(
                vec![(x - 14, y), (x + 14, y)],
                col.stroke_width(3),
            ))?;
            area.draw(&Circle::new((x, y), 4, col.filled()))?;
        }
        Swatch::Dot(col) => area.draw(&Circle::new((x, y), 6, col.filled()))?,
        Swatch::Square(col) => {
            area.draw(&Rectangle::new(
                [(x - 8, y - 8), (x + 8, y + 8)],
                col.filled(),
            ))?;
        }
        Swatch::Triangle(col) => draw_triangle(area, (x, y), 9, col)?,
        Swatch::EndSquare(col) => draw_end_square(area, (x, y), 7, col)?,
    }
    Ok(())
}

/// A filled upward triangle of half-size `r` with a black edge.
pub(crate) fn draw_triangle<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    c: (i32, i32),
    r: i32,
    col: RGBColor,
) -> DrawResult {
    let (x, y) = c;
    let pts = vec![(x, y - r), (x - r, y + r * 3 / 4), (x + r, y + r * 3 / 4)];
    area.draw(&Polygon::new(pts.clone(), col.filled()))?;
    let mut closed = pts;
    closed.push(closed[0]);
    area.draw(&PathElement::new(closed, BLACK.stroke_width(2)))?;
    Ok(())
}

/// A filled square of half-size `r` with a black edge.
pub(crate) fn draw_end_square<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    c: (i32, i32),
    r: i32,
    col: RGBColor,
) -> DrawResult {
    let (x, y) = c;
    area.draw(&Rectangle::new(
        [(x - r, y - r), (x + r, y + r)],
        col.filled(),
    ))?;
    area.draw(&Rectangle::new(
        [(x - r, y - r), (x + r, y + r)],
        BLACK.stroke_width(2),
    ))?;
    Ok(())
}

/// Formats a tick value compactly: `0.25`, `1200`, `1e-3`, `2.5e-5`.
pub(crate) fn tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v.is_finite() {
            "0".into()
        } else {
            format!("{v}")
        };
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        // 1.0e-3 -> 1e-3
        return s.replace(".0e", "e");
    }
    let mut s = format!("{v:.4}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    s
}

/// `lo..hi` widened by `frac` of its span on both sides, then made safe for
/// plotters with [`safe_range`].
pub(crate) fn padded(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    let span = hi - lo;
    let (a, b) = (lo - frac * span, hi + frac * span);
    if a.is_finite() && b.is_finite() {
        safe_range(a, b)
    } else {
        safe_range(lo, hi)
    }
}

/// Widens `lo..hi` so that its span is at least `1e-10` of its magnitude (and
/// not zero). The tick generator of plotters 0.3.7 never returns for a range
/// whose span is near the rounding error of its end points, so every linear
/// axis range goes through here.
pub(crate) fn safe_range(lo: f64, hi: f64) -> (f64, f64) {
    let mag = lo.abs().max(hi.abs());
    let min_span = if mag > 0.0 { 1e-10 * mag } else { 1.0 };
    if hi - lo >= min_span {
        (lo, hi)
    } else {
        let m = 0.5 * lo + 0.5 * hi;
        // A constant series: show a range of ±10 % around it (±0.5 around 0).
        let d = if mag > 0.0 { 0.1 * mag } else { 0.5 };
        (m - d, m + d)
    }
}

/// `lo..hi` for a log axis, widened by a small factor; both must be positive.
pub(crate) fn padded_log(lo: f64, hi: f64) -> (f64, f64) {
    let (a, b) = (lo.log10(), hi.log10());
    let (a, b) = if b - a < 1e-9 {
        (a - 0.3, b + 0.3)
    } else {
        (a - 0.04 * (b - a), b + 0.04 * (b - a))
    };
    (10f64.powf(a), 10f64.powf(b))
}

/// Largest magnitude a plotted coordinate may have: beyond it the axis span
/// overflows and the tick generator of plotters never returns.
pub(crate) const LIMIT: f64 = 1e300;

/// Finite and within [`LIMIT`].
pub(crate) fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() <= LIMIT
}
