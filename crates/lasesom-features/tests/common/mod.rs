#![allow(dead_code)]
use lasesom_core::{Point, Shape};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors");

pub fn read_npy_f64(name: &str) -> (Vec<u64>, Vec<f64>) {
    let f = std::fs::File::open(format!("{FIX}/{name}")).unwrap_or_else(|e| panic!("{name}: {e}"));
    let npy = npyz::NpyFile::new(std::io::BufReader::new(f)).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f64>().unwrap())
}

pub fn read_npy_i64(name: &str) -> Vec<i64> {
    let f = std::fs::File::open(format!("{FIX}/{name}")).unwrap_or_else(|e| panic!("{name}: {e}"));
    npyz::NpyFile::new(std::io::BufReader::new(f))
        .unwrap()
        .into_vec::<i64>()
        .unwrap()
}

pub fn read_npz_f64(file: &str, name: &str) -> (Vec<u64>, Vec<f64>) {
    let mut z = npyz::npz::NpzArchive::open(format!("{FIX}/{file}"))
        .unwrap_or_else(|e| panic!("{file}: {e}"));
    let npy = z
        .by_name(name)
        .unwrap()
        .unwrap_or_else(|| panic!("{file}: no array {name}"));
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f64>().unwrap())
}

pub fn to_points(v: &[f64]) -> Vec<Point> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

pub fn uniform_cloud(n: usize, seed: u64) -> Shape {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            [
                rng.random::<f64>(),
                rng.random::<f64>(),
                rng.random::<f64>(),
            ]
        })
        .collect()
}

/// A clustered, anisotropic cloud with exact duplicates (ties) to stress FPS pruning.
pub fn clustered_cloud(n: usize, seed: u64) -> Shape {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<Point> = (0..5)
        .map(|_| {
            [
                rng.random::<f64>() * 10.0,
                rng.random::<f64>(),
                rng.random::<f64>() * 0.1,
            ]
        })
        .collect();
    let mut out: Shape = (0..n)
        .map(|_| {
            let c = centres[rng.random_range(0..5)];
            [
                c[0] + rng.random::<f64>() * 0.3,
                c[1] + rng.random::<f64>() * 0.3,
                c[2] + rng.random::<f64>() * 0.01,
            ]
        })
        .collect();
    for i in (0..n).step_by(17) {
        let j = rng.random_range(0..n);
        out[i] = out[j];
    }
    out
}
