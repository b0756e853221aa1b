//! No code: this crate only pins the features of third-party crates, so that the
//! binaries (`cargo run --bin ...`) and the test suite (`cargo test --workspace`)
//! resolve the same features and share one build of the dependencies. See its
//! `Cargo.toml`.
