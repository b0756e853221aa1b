//! Output plumbing shared by all figures: format by extension, bundled font,
//! rendering into memory and atomic replacement of the target file.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::VizError;

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVu-LICENSE.txt`).
static FONT_REGULAR: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// DejaVu Sans Bold, used for titles.
static FONT_BOLD: &[u8] = include_bytes!("../assets/DejaVuSans-Bold.ttf");

/// The family name every text style of this crate uses.
pub(crate) const FONT: &str = "sans-serif";

/// Size and location of a figure that was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FigureInfo {
    /// The file that was written.
    pub path: PathBuf,
    /// Width in pixels (SVG: user units).
    pub width: u32,
    /// Height in pixels (SVG: user units).
    pub height: u32,
}

/// The file format of a figure, chosen by the extension of its path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Raster image, 8-bit RGB.
    Png,
    /// Vector image; text is kept as text.
    Svg,
}

impl Format {
    /// The format for `path` (`.png` or `.svg`, case-insensitive).
    ///
    /// # Errors
    /// [`VizError::UnsupportedFormat`] for any other extension.
    pub fn from_path(path: &Path) -> Result<Self, VizError> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
        {
            Some(e) if e == "png" => Ok(Format::Png),
            Some(e) if e == "svg" => Ok(Format::Svg),
            _ => Err(VizError::UnsupportedFormat {
                path: path.to_path_buf(),
            }),
        }
    }
}

/// A drawing error with the backend type erased.
#[derive(Debug)]
pub(crate) struct DrawError(pub(crate) String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        DrawError(e.to_string())
    }
}

pub(crate) type DrawResult = Result<(), DrawError>;

/// A figure that can be drawn on any plotters backend.
pub(crate) trait Figure {
    /// Draws onto `root`, which is already filled white.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult;
}

pub(crate) fn fonts_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let a = plotters::style::register_font(FONT, FontStyle::Normal, FONT_REGULAR).is_ok();
        let b = plotters::style::register_font(FONT, FontStyle::Bold, FONT_BOLD).is_ok();
        a && b
    })
}

/// Checks that `path` names a file that can be created: its folder exists and
/// it is not itself a folder.
pub(crate) fn check_target(path: &Path) -> Result<Format, VizError> {
    let format = Format::from_path(path)?;
    let bad = |reason: String| VizError::BadPath {
        path: path.to_path_buf(),
        reason,
    };
    if path.is_dir() {
        return Err(bad("it is a directory".into()));
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(bad(format!(
            "the directory {} does not exist",
            dir.display()
        )));
    }
    Ok(format)
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Renders `fig` at `size` into the format chosen by `path`'s extension and
/// replaces `path` atomically ([`lasesom_data::write_atomic`]: temporary file
/// in the same folder, fsync, then rename).
pub(crate) fn render(
    path: &Path,
    size: (u32, u32),
    fig: &impl Figure,
) -> Result<FigureInfo, VizError> {
    let format = check_target(path)?;
    if !fonts_ready() {
        return Err(VizError::Font {
            path: path.to_path_buf(),
        });
    }
    let draw_err = |m: String| VizError::Draw {
        path: path.to_path_buf(),
        message: m,
    };
    let (w, h) = size;
    let bytes = match format {
        Format::Png => {
            let mut buf = vec![255u8; w as usize * h as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
                root.fill(&WHITE).map_err(|e| draw_err(e.to_string()))?;
                fig.draw(&root).map_err(|e| draw_err(e.0))?;
                root.present().map_err(|e| draw_err(e.to_string()))?;
            }
            let mut out = Vec::new();
            let enc = image::codecs::png::PngEncoder::new(&mut out);
            image::ImageEncoder::write_image(enc, &buf, w, h, image::ColorType::Rgb8)
                .map_err(|e| draw_err(format!("png encoding: {e}")))?;
            out
        }
        Format::Svg => {
            let mut s = String::new();
            {
                let root = SVGBackend::with_string(&mut s, size).into_drawing_area();
                root.fill(&WHITE).map_err(|e| draw_err(e.to_string()))?;
                fig.draw(&root).map_err(|e| draw_err(e.0))?;
                root.present().map_err(|e| draw_err(e.to_string()))?;
            }
            s.into_bytes()
        }
    };
    write_atomic(path, &bytes)?;
    Ok(FigureInfo {
        path: path.to_path_buf(),
        width: w,
        height: h,
    })
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), VizError> {
    lasesom_data::write_atomic(path, bytes).map_err(|source| VizError::Write {
        path: path.to_path_buf(),
        source,
    })
}
