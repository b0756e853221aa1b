//! Replays the committed seed corpora and the minimised crash inputs through the
//! fuzz checks with plain `cargo test` (stable Rust, no libFuzzer).

use std::path::{Path, PathBuf};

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

fn replay(target: &str, check: fn(&[u8])) -> usize {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for sub in ["corpus", "regressions"] {
        for f in files(&root.join(sub).join(target)) {
            let bytes = std::fs::read(&f).unwrap();
            eprintln!("{target}: {}", f.display());
            check(&bytes);
            n += 1;
        }
    }
    n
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
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/mlp_json");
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
