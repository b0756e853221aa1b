//! Riemannian geometry of a decoder's latent space (paper: "Latent Shape Space",
//! "Geodesic Path on Manifolds", Algorithm 1).
//!
//! Everything works through [`lasesom_core::Decoder`] (decode, pull-back `Jᵀv`,
//! Jacobian), so the same code runs on the analytic decoders of [`analytic`], on
//! PCA and on both autoencoders; burn is not a dependency.
//!
//! * [`metric`] / [`magnification`]: `G(z) = JᵀJ` and `√det G`.
//! * [`curve_measures`]: manifold length, metric length, the paper's discrete
//!   energy and step sizes of a discrete curve; [`energy_gradient`]: `E` and
//!   `∇_{z_i}E` of all interior points from one decode and one pull-back.
//! * [`solve_geodesic`] / [`solve_geodesics`]: Algorithm 1 with a step-size rule
//!   (gradient descent + Armijo) and a faster preconditioned L-BFGS, scale-free
//!   stopping (see [`geodesic`] for the rule and its derivation), optional
//!   reparametrisation to equal manifold spacing. The batch solver advances
//!   chunks of pairs in lock-step, one shared decoder batch per round, chunks on
//!   rayon threads. [`solve_geodesic_refined`]: most iterations on a cheap decoder
//!   (e.g. the same network in `f32`), then a polish on the accurate one.
//! * [`resample_polyline`]: turn a kNN-graph path into an initial curve.
//!
//! # Example
//! ```
//! use lasesom_geometry::analytic::SphereDecoder;
//! use lasesom_geometry::{solve_geodesic, GeodesicConfig, Init, Termination};
//!
//! // On the unit sphere in spherical coordinates (θ, φ) a straight latent line is
//! // not a geodesic; the optimiser bends it onto the great circle.
//! let sphere = SphereDecoder::unit();
//! let (a, b) = ([1.0, 0.0], [1.2, 1.5]);
//! let cfg = GeodesicConfig { n_interior: 30, ..GeodesicConfig::default() };
//! let geo = solve_geodesic(&sphere, &a, &b, &Init::Linear, &cfg).unwrap();
//! assert_eq!(geo.reason, Termination::GradientRelative);
//! let exact = sphere.distance(&a, &b);
//! assert!(geo.length < geo.length_line);
//! assert!((geo.length - exact).abs() < 1e-3 * exact);
//! // the energy never went up
//! assert!(geo.energy_history.windows(2).all(|w| w[1] <= w[0]));
//! ```

pub mod analytic;
mod error;
pub mod geodesic;
pub mod metric;

pub use error::GeometryError;
pub use geodesic::{
    solve_geodesic, solve_geodesic_refined, solve_geodesics, Geodesic, GeodesicConfig,
    GeodesicProblem, Init, Method, Preconditioner, RefinedGeodesic, Termination,
};
pub use metric::{
    curve_measures, energy_gradient, magnification, metric, reparametrize_equal_spacing,
    resample_polyline, straight_line, CurveMeasures, EnergyGradient,
};
