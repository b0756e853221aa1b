//! Physically based data for lasesom (work in progress).
#![allow(missing_docs)]
pub mod banded;
pub mod geom;
pub mod jet;
pub mod newton;
pub mod rod;
