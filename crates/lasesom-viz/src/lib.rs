//! Figures of the lasesom workspace, as PNG or SVG files.
#![warn(missing_docs)]

mod chart;
mod latent;
mod error;
mod output;
mod shapes;
mod style;

pub use chart::{line_chart, loss_curves, LineChart, Series, CHART_SIZE};
pub use error::VizError;
pub use latent::{latent_map, LatentMap, LATENT_SIZE_2D, LATENT_SIZE_3D};
pub use output::{FigureInfo, Format};
pub use shapes::{contact_sheet, semantic_grid, shape_sequences, SemanticDim, ShapeRow, ShapeSequences, ShapeStyle, View};
pub use lasesom_core::{Shape, ShapeKind};
