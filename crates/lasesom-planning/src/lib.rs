//! Semantic analysis and latent shape planning for lasesom.
pub mod classify;
pub mod error;
pub mod graph;
pub mod knn;

pub use classify::{compare_spaces, cross_validate, cross_validate_with, stratified_folds, CvConfig, CvReport, KnnClassifier, SpaceComparison};
pub use error::{PlanningError, Result};
pub use graph::{smallest_connecting_k, Components, EdgeKind, GraphConfig, GraphPath, KnnGraph, ShortestPathTree, UnionFind};
pub use knn::{KnnBackend, KnnIndex, Neighbors};
