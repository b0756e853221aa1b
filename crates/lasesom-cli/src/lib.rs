//! The library behind the `lasesom-train` and `lasesom-plan` binaries: each
//! subcommand validates its arguments into a typed config and calls the crates
//! below (data → features → models → geometry → planning → viz).

pub mod demo;
pub mod output;
pub mod plan;
pub mod progress;
pub mod simulate;
pub mod train;

use std::path::PathBuf;

/// Where the bundled data sets live: `$LASESOM_DATASETS`, else `./datasets` when it
/// holds `bar/`, else the `datasets/` folder of the source tree this binary was
/// built from.
pub fn data_dir_default() -> PathBuf {
    if let Some(p) = std::env::var_os("LASESOM_DATASETS") {
        return PathBuf::from(p);
    }
    let local = PathBuf::from("datasets");
    if local.join("bar").is_dir() {
        return local;
    }
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../datasets"))
}
