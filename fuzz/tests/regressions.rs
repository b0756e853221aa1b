//! Replays the committed seed corpora and the minimised crash inputs through the
//! fuzz checks with plain `cargo test` (stable Rust, no libFuzzer). Built as the
//! test `regressions` of the root workspace's member `lasesom-fuzz`
//! (`fuzz/checks/Cargo.toml`), so `cargo test --workspace` runs it, and still
//! by `cargo test` in `fuzz/` (its own workspace, with the fuzz profile).
//!
//! [`every_input_replays`] walks every folder under `corpus/` and
//! `regressions/`, so a new target's inputs are replayed once its check is in
//! `lasesom_fuzz::TARGETS`; the named tests below document each crash.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};

/// The system allocator, recording the largest single request of each thread,
/// so that a parser which allocates by an announced size (instead of by the
/// bytes it has) fails here as it fails under libFuzzer's `-malloc_limit_mb`.
struct Tracking;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = LARGEST.try_with(|m| m.set(m.get().max(layout.size())));
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let _ = LARGEST.try_with(|m| m.set(m.get().max(layout.size())));
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = LARGEST.try_with(|m| m.set(m.get().max(new_size)));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Tracking = Tracking;

/// Same bound as the fuzz runs' `-malloc_limit_mb=256`, far above anything a
/// few-kB input can legitimately need.
const MAX_ALLOC: usize = 256 << 20;

/// Runs `check` on `bytes`, then asserts that no single allocation exceeded
/// [`MAX_ALLOC`].
fn run_one(what: &str, bytes: &[u8], check: fn(&[u8])) {
    LARGEST.with(|m| m.set(0));
    check(bytes);
    let largest = LARGEST.with(Cell::get);
    assert!(
        largest <= MAX_ALLOC,
        "{what}: one allocation of {largest} bytes for a {}-byte input",
        bytes.len()
    );
}

/// Files directly inside `dir`, sorted (none when it does not exist).
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect(),
        Err(_) => Vec::new(),
    };
    v.sort();
    v
}

/// The `fuzz/` folder (this file is built from `fuzz/` and from `fuzz/checks/`).
fn fuzz_dir() -> PathBuf {
    let m = Path::new(env!("CARGO_MANIFEST_DIR"));
    if m.join("regressions").is_dir() {
        m.to_path_buf()
    } else {
        m.join("..")
    }
}

/// Folders directly inside `dir`, sorted.
fn subdirs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    v
}

fn replay(target: &str, check: fn(&[u8])) -> usize {
    let root = fuzz_dir();
    let mut n = 0;
    for f in files(&root.join("corpus").join(target)) {
        let bytes = std::fs::read(&f).unwrap();
        run_one(&f.display().to_string(), &bytes, check);
        n += 1;
    }
    n
}

/// Replays one minimised crash input from `regressions/`.
fn regression(target: &str, name: &str, check: fn(&[u8])) {
    let f = fuzz_dir().join("regressions").join(target).join(name);
    let bytes = std::fs::read(&f).unwrap();
    run_one(&f.display().to_string(), &bytes, check);
}

/// Every file under `corpus/<target>/` and `regressions/<target>/`, for every
/// target folder there is, through its check; a folder without a check in
/// `lasesom_fuzz::TARGETS` fails the test.
#[test]
fn every_input_replays() {
    let root = fuzz_dir();
    let mut per_target = Vec::new();
    for kind in ["corpus", "regressions"] {
        for dir in subdirs(&root.join(kind)) {
            let name = dir.file_name().unwrap().to_string_lossy().into_owned();
            let check = lasesom_fuzz::check_for(&name).unwrap_or_else(|| {
                panic!(
                    "{}: no fuzz check for target `{name}`: add it to TARGETS in fuzz/src/lib.rs",
                    dir.display()
                )
            });
            let mut n = 0;
            for f in files(&dir) {
                let bytes = std::fs::read(&f).unwrap();
                run_one(&f.display().to_string(), &bytes, check);
                n += 1;
            }
            assert!(n > 0, "{}: empty folder", dir.display());
            per_target.push(format!("{kind}/{name}: {n}"));
        }
    }
    eprintln!("replayed {}", per_target.join(", "));
    for (name, _) in lasesom_fuzz::TARGETS {
        assert!(
            root.join("corpus").join(name).is_dir(),
            "target `{name}` has no seed corpus"
        );
    }
}

#[test]
fn npy_corpus() {
    assert!(replay("npy", lasesom_fuzz::check_npy) >= 10);
}

#[test]
fn ply_corpus() {
    assert!(replay("ply", lasesom_fuzz::check_ply) >= 5);
}

#[test]
fn mlp_json_corpus() {
    assert!(replay("mlp_json", lasesom_fuzz::check_mlp_json) >= 5);
}

#[test]
fn npz_corpus() {
    assert!(replay("npz", lasesom_fuzz::check_npz) >= 4);
}

/// The seeds named `valid_*` must actually be accepted (otherwise they seed
/// nothing past the error paths).
#[test]
fn valid_json_seeds_parse() {
    let dir = fuzz_dir().join("corpus/mlp_json");
    for f in files(&dir) {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        if !name.starts_with("valid_") {
            continue;
        }
        let b = std::fs::read(&f).unwrap();
        let ok = serde_json::from_slice::<lasesom_nn::Mlp>(&b).is_ok()
            || serde_json::from_slice::<lasesom_nn::MlpDecoder>(&b).is_ok()
            || serde_json::from_slice::<lasesom_nn::MlpEncoder>(&b).is_ok()
            || serde_json::from_slice::<lasesom_nn::PointNetEncoder>(&b).is_ok();
        assert!(ok, "{name} does not deserialise");
    }
}

// ---------------------------------------------------------------------------
// Crashes found by fuzzing (and by reading the code the fuzzer pointed at),
// minimised; all fixed in the owning crates (commit 2125318, see
// fuzz/README.md). These keep them fixed.

/// `'descr': '<f2305843009213693952'`: `parse_dtype` computes `n * 8` for the
/// error message and overflows (panic under overflow checks, as in the dev
/// profile).
#[test]
fn npy_dtype_float_size_overflow() {
    regression(
        "npy",
        "dtype_float_size_overflow.npy",
        lasesom_fuzz::check_npy,
    );
}

/// What the fuzzer found on its own after ≈4 minutes (`'<f003395002415244640255'`,
/// 164 bytes), the same overflow.
#[test]
fn npy_fuzzer_found_dtype_size_overflow() {
    regression(
        "npy",
        "fuzzer_found_dtype_size_overflow.npy",
        lasesom_fuzz::check_npy,
    );
}

/// The same with `'<c2305843009213693952'` (complex).
#[test]
fn npy_dtype_complex_size_overflow() {
    regression(
        "npy",
        "dtype_complex_size_overflow.npy",
        lasesom_fuzz::check_npy,
    );
}

/// A `Linear` layer with `rows = cols = 2^32`: `Layer::validate` computes
/// `w.rows * w.cols` and overflows.
#[test]
fn mlp_json_linear_rows_times_cols_overflow() {
    regression(
        "mlp_json",
        "linear_rows_times_cols_overflow.json",
        lasesom_fuzz::check_mlp_json,
    );
}

/// `input_dim = 2^61` and one `Relu`: `Mlp::compile` computes `8 * width`
/// (work estimate) and overflows.
#[test]
fn mlp_json_activation_work_overflow() {
    regression(
        "mlp_json",
        "activation_work_overflow.json",
        lasesom_fuzz::check_mlp_json,
    );
}

/// A member `0.weight.npy` whose header says shape `(2^32, 2^32)` with no data:
/// npyz's element count wraps to 0 (no overflow checks in dependencies), and
/// `read_npz_array` returns `shape [4294967296, 4294967296]` with 0 values.
#[test]
fn npz_npyz_shape_product_wraps() {
    regression(
        "npz",
        "npyz_shape_product_wraps.npz",
        lasesom_fuzz::check_npz,
    );
}

/// A 184-byte archive whose central directory declares a 1 GiB member:
/// `npz_member` reserves `min(size, 1 GiB)` bytes before reading.
#[test]
fn npz_declared_member_size_1gib() {
    regression(
        "npz",
        "declared_member_size_1gib.npz",
        lasesom_fuzz::check_npz,
    );
}

/// Found by the fuzzer: an archive member whose `.npy` preamble announces a
/// header of ≈630 MiB. npyz (used by `lasesom_nn::read_npz_array` and
/// `mlp_from_torch_npz`) allocates `vec![0; header_len]` before reading it.
/// A third-party issue; fixed by reading `.npz` in lasesom-nn through
/// lasesom-data's parser, which checks the header length against the bytes.
#[test]
fn npz_npyz_header_length_alloc() {
    regression(
        "npz",
        "npyz_header_length_alloc.npz",
        lasesom_fuzz::check_npz,
    );
}

/// The fuzzing finding behind lasesom-data's own `.npy` reader (instead of
/// npyz): npyz still allocates the header length a file announces before
/// reading it. `regressions/npz/npyz_header_length_alloc.npz` (1,588 bytes)
/// makes npyz allocate ≈630 MiB; lasesom-data's reader rejects it within the
/// allocation bound. When this test fails, npyz has fixed it: see
/// `lasesom_data::npy`'s crate docs, which give this as the reason.
#[test]
fn npyz_still_allocates_an_announced_header() {
    let f = fuzz_dir().join("regressions/npz/npyz_header_length_alloc.npz");
    let file = std::fs::File::open(&f).unwrap();
    let mut npz = npyz::npz::NpzArchive::new(std::io::BufReader::new(file)).unwrap();
    let names: Vec<String> = npz.array_names().map(str::to_owned).collect();
    assert!(!names.is_empty());
    LARGEST.with(|m| m.set(0));
    for name in &names {
        let _ = npz.by_name(name);
    }
    let npyz_largest = LARGEST.with(Cell::get);
    assert!(
        npyz_largest > MAX_ALLOC,
        "npyz allocated at most {npyz_largest} bytes for {}: the finding no longer holds",
        f.display()
    );
    LARGEST.with(|m| m.set(0));
    for name in &names {
        let r = lasesom_data::npy::read_npz_f64(&f, name.trim_end_matches(".npy"));
        assert!(r.is_err(), "lasesom-data accepted {name}");
    }
    let ours = LARGEST.with(Cell::get);
    assert!(ours <= 1 << 20, "lasesom-data allocated {ours} bytes");
    eprintln!("npyz: largest allocation {npyz_largest} bytes; lasesom-data: {ours} bytes");
}
