//! Colours, text styles, legends and small helpers shared by the figures.

use plotters::coord::{CoordTranslate, Shift};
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
///
/// A title wider than the figure is set smaller (down to 18 px) and, when
/// still too wide, wrapped onto two lines; it is never cut.
pub(crate) fn title_area<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    height: u32,
) -> Result<DrawingArea<DB, Shift>, crate::output::DrawError> {
    let (top, rest) = root.split_vertically(height);
    let (w, h) = top.dim_in_pixel();
    let max_w = w.saturating_sub(24).max(50);
    let mut size = 28.0;
    while size > 18.0 && text_width(title, &bold(size)) > max_w {
        size -= 1.0;
    }
    let lines = wrap_text(title, &bold(size), max_w);
    let line_h = (size * 1.2) as i32;
    let style = bold(size).pos(Pos::new(HPos::Center, VPos::Center));
    let y0 = h as i32 / 2 + 2 - line_h * (lines.len() as i32 - 1) / 2;
    for (i, line) in lines.iter().enumerate() {
        top.draw_text(line, &style, (w as i32 / 2, y0 + i as i32 * line_h))?;
    }
    Ok(rest)
}

/// Width in pixels of `s` set in `style` (the bundled font; an estimate of
/// 0.6 em per character if the font cannot be measured).
pub(crate) fn text_width(s: &str, style: &TextStyle<'_>) -> u32 {
    crate::output::fonts_ready();
    style
        .font
        .box_size(s)
        .map(|b| b.0)
        .unwrap_or_else(|_| (s.chars().count() as f64 * 0.6 * style.font.get_size()) as u32)
}

/// Breaks `s` into lines no wider than `max_w` pixels in `style`: at spaces
/// where it can, inside a word only when the word alone is too wide. The
/// lines, joined with spaces, give `s` back (runs of spaces collapsed); no
/// character is dropped.
pub(crate) fn wrap_text(s: &str, style: &TextStyle<'_>, max_w: u32) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut cur = String::new();
    for word in s.split_whitespace() {
        let joined = if cur.is_empty() {
            word.to_string()
        } else {
            format!("{cur} {word}")
        };
        if text_width(&joined, style) <= max_w {
            cur = joined;
            continue;
        }
        if !cur.is_empty() {
            lines.push(std::mem::take(&mut cur));
        }
        // The word alone: split it by characters when it does not fit.
        for ch in word.chars() {
            let mut t = cur.clone();
            t.push(ch);
            if !cur.is_empty() && text_width(&t, style) > max_w {
                lines.push(std::mem::take(&mut cur));
                cur.push(ch);
            } else {
                cur = t;
            }
        }
    }
    if !cur.is_empty() || lines.is_empty() {
        lines.push(cur);
    }
    lines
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

/// Font size of legend text.
const LEGEND_FONT: f64 = 18.0;
/// Left edge of legend text, right of the swatch.
const LEGEND_TEXT_X: i32 = 50;
/// Distance between legend entries and between the lines of one entry.
const LEGEND_STEP: i32 = 28;
const LEGEND_LINE: i32 = 21;

/// Width in pixels a legend of `entries` needs: the widest label plus the
/// swatch, clamped to `[120, max]`. Labels wider than that are wrapped by
/// [`draw_legend`], never cut.
pub(crate) fn legend_width<DB: DrawingBackend>(
    _area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    max: u32,
) -> u32 {
    let style = text(LEGEND_FONT);
    let widest = entries
        .iter()
        .map(|e| text_width(&e.label, &style))
        .max()
        .unwrap_or(0);
    (widest + LEGEND_TEXT_X as u32 + 16).clamp(120, max)
}

/// The lines of each legend entry in an area `width` pixels wide.
pub(crate) fn legend_lines(entries: &[LegendEntry], width: u32) -> Vec<Vec<String>> {
    let max_w = width.saturating_sub(LEGEND_TEXT_X as u32 + 10).max(40);
    entries
        .iter()
        .map(|e| wrap_text(&e.label, &text(LEGEND_FONT), max_w))
        .collect()
}

/// Draws a vertical legend in `area`, starting near the top; long labels are
/// wrapped onto several lines.
pub(crate) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    top: i32,
) -> DrawResult {
    let style = text(LEGEND_FONT).pos(Pos::new(HPos::Left, VPos::Center));
    let (w, h) = area.dim_in_pixel();
    let lines = legend_lines(entries, w);
    let mut y = top;
    for (i, (e, lines)) in entries.iter().zip(&lines).enumerate() {
        let need = LEGEND_LINE * (lines.len() as i32 - 1);
        let rest = entries.len() - i;
        // Room for this entry, and for a "… more" line if others follow.
        let room = h as i32 - 10 - if rest > 1 { LEGEND_STEP } else { 0 };
        if y + need > room && rest > 1 {
            area.draw_text(&format!("… {rest} more"), &style, (14, y))?;
            break;
        }
        draw_swatch(area, e.swatch, (26, y))?;
        for (j, line) in lines.iter().enumerate() {
            area.draw_text(line, &style, (LEGEND_TEXT_X, y + j as i32 * LEGEND_LINE))?;
        }
        y += need + LEGEND_STEP;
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
            draw_polyline(area, &[(x - 14, y), (x + 14, y)], &col, 3)?;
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
    draw_polyline(area, &closed, &BLACK, 2)?;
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

/// Draws a polyline through the pixel points `pts` of `area`, `width` pixels
/// wide, as one filled quad per segment and a filled disc at every vertex
/// (round joins and caps).
///
/// plotters strokes wide paths by offsetting the polyline with mitred joins:
/// at sharp turns between short segments the offset corners land far beyond
/// the segments' ends, which drew long spikes off the data. Here every drawn
/// pixel lies within `width / 2` (plus rounding) of the polyline.
pub(crate) fn draw_polyline<DB: DrawingBackend, C: Color>(
    area: &DrawingArea<DB, Shift>,
    pts: &[(i32, i32)],
    colour: &C,
    width: u32,
) -> DrawResult {
    if pts.is_empty() {
        return Ok(());
    }
    if width <= 1 {
        if pts.len() > 1 {
            area.draw(&PathElement::new(pts.to_vec(), colour.stroke_width(1)))?;
        }
        return Ok(());
    }
    let half = width as f64 / 2.0;
    let fill = colour.filled();
    for seg in pts.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let (dx, dy) = ((b.0 - a.0) as f64, (b.1 - a.1) as f64);
        let len = (dx * dx + dy * dy).sqrt();
        if len == 0.0 {
            continue;
        }
        let (nx, ny) = (-dy / len * half, dx / len * half);
        let off = |p: (i32, i32), s: f64| {
            (
                (p.0 as f64 + s * nx).round() as i32,
                (p.1 as f64 + s * ny).round() as i32,
            )
        };
        area.draw(&Polygon::new(
            vec![off(a, 1.0), off(b, 1.0), off(b, -1.0), off(a, -1.0)],
            fill,
        ))?;
    }
    let r = (half.floor() as u32).max(1);
    for &p in pts {
        area.draw(&Circle::new(p, r, fill))?;
    }
    Ok(())
}

/// [`draw_polyline`] through points in the coordinates of a chart's
/// plotting area.
pub(crate) fn polyline_in<DB: DrawingBackend, CT: CoordTranslate, C: Color>(
    area: &DrawingArea<DB, CT>,
    pts: &[CT::From],
    colour: &C,
    width: u32,
) -> DrawResult {
    let (bx, by) = area.get_base_pixel();
    let px: Vec<(i32, i32)> = pts
        .iter()
        .map(|p| {
            let q = area.map_coordinate(p);
            (q.0 - bx, q.1 - by)
        })
        .collect();
    draw_polyline(&area.strip_coord_spec(), &px, colour, width)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance from `p` to the segment `a`–`b`.
    fn seg_dist(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let l2 = dx * dx + dy * dy;
        let t = if l2 == 0.0 {
            0.0
        } else {
            (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / l2).clamp(0.0, 1.0)
        };
        let (x, y) = (a.0 + t * dx - p.0, a.1 + t * dy - p.1);
        (x * x + y * y).sqrt()
    }

    /// A zig-zag with sharp turns and short segments, the worst case for
    /// mitred joins.
    fn zigzag() -> Vec<(i32, i32)> {
        // Long sharp teeth, then short jittery steps like a noisy trace.
        let mut p: Vec<(i32, i32)> = (0..20)
            .map(|i| (30 + 9 * i, if i % 2 == 0 { 60 } else { 140 + (i % 5) * 7 }))
            .collect();
        p.extend((0..60).map(|i| (210 + 3 * i, 180 + [0, 9, 1, 8, 2, 11][i as usize % 6])));
        p
    }

    /// Largest distance of a non-white pixel from the polyline `pts`.
    fn farthest_ink(draw: impl Fn(&DrawingArea<BitMapBackend<'_>, Shift>)) -> f64 {
        let pts = zigzag();
        let (w, h) = (420u32, 260u32);
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw(&root);
            root.present().unwrap();
        }
        let mut worst: f64 = 0.0;
        for y in 0..h {
            for x in 0..w {
                let o = ((y * w + x) * 3) as usize;
                if buf[o..o + 3] == [255, 255, 255] {
                    continue;
                }
                let p = (x as f64, y as f64);
                let d = pts
                    .windows(2)
                    .map(|s| {
                        let f = |q: (i32, i32)| (q.0 as f64, q.1 as f64);
                        seg_dist(p, f(s[0]), f(s[1]))
                    })
                    .fold(f64::INFINITY, f64::min);
                worst = worst.max(d);
            }
        }
        worst
    }

    #[test]
    fn wide_polyline_has_no_spikes() {
        for width in [2u32, 3, 6, 9] {
            let ours = farthest_ink(|a| draw_polyline(a, &zigzag(), &BLACK, width).unwrap());
            assert!(
                ours <= width as f64,
                "width {width}: a drawn pixel lies {ours:.1} px from the polyline"
            );
            // Not vacuous: something was drawn around the line.
            assert!(ours >= width as f64 / 2.0 - 1.0, "width {width}: {ours}");
        }
        // The check sees the defect it guards against: plotters' own wide
        // stroke of the same zig-zag throws pixels far beyond the line.
        let plotters = farthest_ink(|a| {
            a.draw(&PathElement::new(zigzag(), BLACK.stroke_width(9)))
                .unwrap();
        });
        assert!(plotters > 9.0, "plotters' stroke stayed within {plotters}");
    }

    #[test]
    fn wrapped_text_keeps_every_character_and_fits() {
        let style = text(18.0);
        let s = "latent space (marker-ae, k = 4; pose ends + length; group folds) \
                 supercalifragilisticexpialidocious-without-spaces";
        for max_w in [60u32, 120, 240, 2000] {
            let lines = wrap_text(s, &style, max_w);
            for l in &lines {
                let w = text_width(l, &style);
                // A single character wider than the box is the only excuse.
                assert!(
                    w <= max_w || l.chars().count() == 1,
                    "{l:?} is {w} px > {max_w}"
                );
            }
            let joined: String = lines
                .concat()
                .chars()
                .filter(|c| !c.is_whitespace())
                .collect();
            let want: String = s.chars().filter(|c| !c.is_whitespace()).collect();
            assert_eq!(joined, want, "max_w {max_w}");
        }
        assert_eq!(wrap_text("short", &style, 2000), vec!["short".to_string()]);
        assert_eq!(wrap_text("", &style, 100), vec![String::new()]);
    }
}
