//! Burn-free f64 inference of lasesom's MLPs (work in progress).
