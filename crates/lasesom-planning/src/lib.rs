//! Semantic analysis and latent shape planning (the top layer of lasesom; paper:
//! "Semantic Analysis", Algorithms 2 and 3, Figs 6, 7d, 11–13).
//!
//! Models are seen only through [`lasesom_core::Decoder`] (and codes produced by an
//! [`lasesom_core::Encoder`]), so everything here is tested with the analytic
//! decoders of [`lasesom_geometry::analytic`].
//!
//! * [`knn`]: exact k-nearest neighbours ([`KnnIndex`]: a balanced KD-tree for
//!   `d ≤ 16` (kiddo as an alternative backend), brute force with an `f32`
//!   pre-selection — an AVX-512 symmetric-half kernel or `gemm` — and exact `f64`
//!   re-ranking above).
//! * [`classify`]: [`KnnClassifier`] (uniform votes, scikit-learn tie rules),
//!   [`stratified_folds`] (= scikit-learn's `StratifiedKFold`), [`cross_validate`]
//!   over a range of k, feature vs latent space ([`compare_spaces`], Fig 7d).
//! * [`graph`]: the symmetrised kNN graph ([`KnnGraph`], Euclidean or Riemannian
//!   edge costs), components, Dijkstra / A*, [`smallest_connecting_k`].
//! * [`planning`]: Algorithm 3 ([`Planner`], [`plan`]) with shortest path, linear,
//!   geodesic and graph-initialised geodesic paths, each measured
//!   ([`MethodReport`]: manifold length, energy, classes visited, largest step,
//!   physical [`Feasibility`]).
//! * [`semantic`]: Algorithm 2 ([`semantic_traversal`]) and the semantic
//!   deformation trace of a trajectory ([`semantic_trace`], PCA to 3-D).
//!
//! # Example
//! ```
//! use lasesom_core::{Mat, ShapeKind};
//! use lasesom_geometry::analytic::LinearDecoder;
//! use lasesom_planning::{plan, Endpoint, PlanConfig};
//!
//! // 2-D codes on a grid, decoded linearly to two 3-D markers (a 2-marker "bar").
//! let codes = Mat::from_rows(&(0..100).map(|i| vec![(i % 10) as f64, (i / 10) as f64]).collect::<Vec<_>>());
//! let labels: Vec<usize> = (0..100).map(|i| usize::from(i % 10 >= 5)).collect();
//! let a = Mat::from_rows(&[
//!     vec![1.0, 0.0], vec![0.0, 1.0], vec![0.0, 0.0],
//!     vec![1.0, 0.5], vec![0.0, 1.0], vec![0.2, 0.0],
//! ]);
//! let dec = LinearDecoder::new(a);
//! let cfg = PlanConfig { steps: 10, k: 4, ..PlanConfig::default() };
//! let rep = plan(&dec, &codes, Some(&labels), ShapeKind::Markers, &Endpoint::Index(0), &Endpoint::Index(99), &cfg).unwrap();
//! let graph = rep.method("shortest-path").unwrap();
//! let line = rep.method("linear").unwrap();
//! // a flat decoder: no refinement, the line is the geodesic and beats the graph path
//! assert!(!rep.refined);
//! assert!(line.manifold_length <= graph.manifold_length + 1e-12);
//! assert_eq!(graph.graph_nodes.as_ref().unwrap().first(), Some(&0));
//! assert_eq!(line.classes_visited, vec![0, 1]);
//! ```

// index loops over several parallel arrays read clearer than zipped iterators here
#![allow(clippy::needless_range_loop)]

pub mod classify;
pub mod error;
pub mod graph;
mod kdtree;
pub mod knn;
pub mod planning;
mod self_knn;
pub mod semantic;

pub use classify::{
    compare_on_folds, compare_spaces, cross_validate, cross_validate_distances,
    cross_validate_with, stratified_folds, stratified_group_folds, CvConfig, CvReport,
    FeatureSpace, KnnClassifier, SpaceComparison, Votes,
};
pub use error::{PlanningError, Result};
pub use graph::{
    smallest_connecting_k, Components, EdgeKind, GraphConfig, GraphPath, KnnGraph,
    ShortestPathTree, UnionFind,
};
pub use knn::{KnnBackend, KnnIndex, Neighbors};
pub use planning::{
    decoder_is_affine, feasibility, plan, random_pairs, BarFeasibility, CloudFeasibility,
    DriftComparison, Endpoint, Feasibility, GraphSummary, MethodReport, OptimiserInfo, PlanConfig,
    PlanReport, Planner, Refine,
};
pub use semantic::{
    segments, semantic_trace, semantic_traversal, Agreement, Pca3, Segment, SemanticConfig,
    SemanticTraversal, TraceReport, TraversalInfo,
};
