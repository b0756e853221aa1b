//! The library behind the `lasesom-train` and `lasesom-plan` binaries: each
//! subcommand validates its arguments into a typed config and calls the crates
//! below (data → features → models → geometry → planning → viz).

pub mod batch;
pub mod classify;
pub mod demo;
pub mod inputs;
pub mod missing;
pub mod output;
pub mod plan;
pub mod progress;
pub mod servo;
pub mod simulate;
pub mod train;

use std::path::PathBuf;

/// Sets up the process-wide rayon pool with the calling (main) thread as
/// worker 0, and returns the number of threads.
///
/// burn-ndarray sends every matmul through rayon. Called from a thread
/// outside the pool, each of those calls is injected into the pool and the
/// caller blocks on a latch until a sleeping worker wakes up: with the marker
/// AE's small tensors that round trip cost more than the arithmetic (perf:
/// most of an epoch in futex wake-ups and `sched_yield`). With the main
/// thread inside the pool, calls that do not split run inline and only real
/// parallel work is handed to the other workers.
///
/// `threads`: `None` or `Some(0)` = rayon's default (`RAYON_NUM_THREADS`, else
/// one per core). Call once, before anything else uses rayon; a second call
/// (or a pool set up earlier) leaves the existing pool in place.
pub fn init_thread_pool(threads: Option<usize>) -> usize {
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .use_current_thread()
        .build_global();
    rayon::current_num_threads()
}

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
