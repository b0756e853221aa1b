//! Figures of the lasesom workspace, written as PNG or SVG files.
//!
//! Every function takes plain data and a path, draws one figure and returns a
//! [`FigureInfo`] (path and size). The format follows the extension (`.png`
//! or `.svg`). Figures are written atomically: drawn in memory, written to a
//! temporary file in the target folder, then renamed over the target, so a
//! crashed run never leaves half a figure. Text uses the bundled DejaVu Sans
//! font (no system fonts needed); its licence is in `assets/DejaVu-LICENSE.txt`.
//!
//! | function | figure | paper analogue |
//! |---|---|---|
//! | [`loss_curves`] | train / validation loss per epoch, optional log axis | Fig. 7b, 7c |
//! | [`line_chart`] | general curves (R² vs harmonics, kNN accuracy vs k) | Fig. 7a, 7d |
//! | [`latent_map`] | codes coloured by class, trajectory trace, planned paths | Fig. 11a, 11b |
//! | [`shape_sequences`] | rows of shapes along paths, same scale | Fig. 11c–e, 12, 13 |
//! | [`contact_sheet`] | a few samples per class | Fig. 5 |
//! | [`semantic_grid`] | traversal of each latent dimension | Fig. 6 |
//! | [`confusion_matrix`], [`bar_chart`] | classification results | Table 3 |
//! | [`cv_chart`] | cross-validated curves: mean over folds with the fold range as a band | Fig. 7d |
//! | [`explore_page`] | `REPORT.html`: a self-contained page to explore a latent space | — |
//!
//! Bad input (nothing to draw, mismatched lengths, non-finite values, labels
//! without a class name) is reported as [`VizError::InvalidInput`] before any
//! file is touched; an output folder that does not exist or a path that is a
//! folder is [`VizError::BadPath`].
//!
//! # Example
//! ```
//! use lasesom_viz::{loss_curves, shape_sequences, Series, ShapeKind, ShapeRow, ShapeSequences};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let train = Series::from_values("train", 1.0, &[0.9, 0.5, 0.3, 0.2, 0.15]);
//! let val = Series::from_values("validation", 1.0, &[1.0, 0.6, 0.4, 0.3, 0.28]);
//! let info = loss_curves(dir.path().join("loss.png"), "Training", &[train, val], true).unwrap();
//! assert_eq!((info.width, info.height), (1200, 800));
//!
//! // A bar with 10 markers bending into an arch, as one row of panels.
//! let bar = |a: f64| -> Vec<[f64; 3]> {
//!     (0..10).map(|i| { let t = i as f64 / 9.0; [t, 0.0, a * (std::f64::consts::PI * t).sin()] }).collect()
//! };
//! let seq = ShapeSequences {
//!     title: "Line to arch".into(),
//!     rows: vec![ShapeRow { label: "linear".into(), subtitle: "L = 0.42".into(), shapes: (0..5).map(|k| bar(0.1 * k as f64)).collect() }],
//!     style: ShapeKind::Markers.into(),
//! };
//! shape_sequences(dir.path().join("seq.svg"), &seq).unwrap();
//! assert!(std::fs::read_to_string(dir.path().join("seq.svg")).unwrap().contains("Line to arch"));
//!
//! // Empty input is an error, not a panic.
//! assert!(loss_curves(dir.path().join("x.png"), "t", &[], false).is_err());
//! ```
#![warn(missing_docs)]

mod chart;
mod classify;
mod error;
mod explore;
mod latent;
mod output;
mod shapes;
mod style;

pub use chart::{
    cv_chart, line_chart, loss_curves, CvChart, CvCurve, LineChart, Series, CHART_SIZE,
};
pub use classify::{bar_chart, confusion_matrix, BarChart, ConfusionMatrix, BAR_SIZE};
pub use error::VizError;
pub use explore::{
    explore_page, ExploreData, ExplorePath, ExplorePlan, ExplorePoint, ExploreTrace,
    ExploreTraversal, PageInfo,
};
pub use lasesom_core::{Point, Shape, ShapeKind};
pub use latent::{latent_map, LatentMap, LATENT_MAX_DIM, LATENT_SIZE_2D, LATENT_SIZE_3D};
pub use output::{FigureInfo, Format};
pub use shapes::{
    contact_sheet, semantic_grid, shape_sequences, SemanticDim, ShapeRow, ShapeSequences,
    ShapeStyle, View,
};
