//! The ground floor of lasesom's numeric kernels, shared by `lasesom-nn`,
//! `lasesom-features`, `lasesom-planning` and `lasesom-models` (which depend on it
//! and not on each other for these):
//!
//! * [`simd`]: the run-time SIMD dispatch. Kernels are written once against
//!   [`pulp::Simd`] and run at the best level the CPU has (AVX-512, AVX2+FMA,
//!   NEON or scalar), capped by `LASESOM_SIMD` or [`simd::set_level_cap`].
//! * [`gemm`]: safe, bounds-checked wrappers around the `gemm` crate's f32/f64
//!   matrix products on strided views.
//! * [`prefetch`] and [`advise_huge_pages`]: memory hints for the kernels that
//!   stream large arrays (graph searches, batch coefficient matrices).
//!
//! Everything `unsafe` of that kind lives here, behind safe functions whose
//! contracts are checked or harmless.

#![warn(missing_docs)]

pub mod gemm;
mod memory;
pub mod simd;

pub use memory::{advise_huge_pages, prefetch, Prefetch};
