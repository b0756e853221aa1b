//! Every SIMD level the CPU has (plus the scalar one) against the general path
//! (`Mlp::forward`, `Mlp::vjp`, `Mlp::jacobian`: the `gemm` crate) — decode,
//! pullback, fused decode + pullback and the packed Jacobian kernels — on the
//! anchors' PointNet (64 → 1536) and marker (4 → 24) decoders and a seeded
//! small network with every layer kind, at the batch sizes of the hot path
//! (1, 10, 12, 50, 52 rows: the panel split and the team sweep), in `f64` and
//! `f32`. The level is capped in process with `lasesom_kernels::simd::set_level_cap`
//! (one test in this binary, so no other test sees the cap change); CI also runs
//! the whole suite under `LASESOM_SIMD=scalar`.

use lasesom_core::{Decoder, Mat};
use lasesom_kernels::simd::{self, SimdLevel};
use lasesom_nn::{
    anchor_marker_decoder, anchor_pointnet_decoder, Layer, Mlp, MlpDecoder, Precision,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors/");

fn rand_mat(rng: &mut ChaCha8Rng, rows: usize, cols: usize, lo: f64, hi: f64) -> Mat {
    Mat {
        rows,
        cols,
        data: (0..rows * cols).map(|_| rng.random_range(lo..hi)).collect(),
    }
}

/// A seeded 5 → 40 network with Tanh, LeakyRelu, Sigmoid and Relu layers whose
/// widths are not multiples of any vector width (ragged panels and tiles).
fn small_net() -> Mlp {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut lin = |out: usize, inp: usize| {
        let s = 1.5 / (inp as f64).sqrt();
        let w = rand_mat(&mut rng, out, inp, -s, s);
        let b = (0..out).map(|_| rng.random_range(-0.3..0.3)).collect();
        Layer::linear(w, b).unwrap()
    };
    let layers = vec![
        lin(37, 5),
        Layer::Tanh,
        lin(70, 37),
        Layer::LeakyRelu(0.1),
        lin(33, 70),
        Layer::Sigmoid,
        lin(40, 33),
        Layer::Relu,
    ];
    Mlp::new(5, layers).unwrap()
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

struct Reference {
    y: Mat,
    g: Mat,
    j: Vec<Mat>,
}

fn reference(mlp: &Mlp, z: &Mat, v: &Mat) -> Reference {
    let cache = mlp.forward_with_cache(z);
    Reference {
        y: cache.output().clone(),
        g: mlp.vjp(&cache, v),
        j: mlp.jacobian(z),
    }
}

/// Decode, pullback, fused decode + pullback and Jacobian of `dec` at the
/// active level against the reference: f64 within 1e-12 relative to the
/// largest entry, f32 within `tol32`.
fn check(dec: &MlpDecoder, z: &Mat, v: &Mat, want: &Reference, tol32: f64, what: &str) {
    let level = simd::active_level();
    for prec in [Precision::F64, Precision::F32] {
        let d = dec.clone().with_precision(prec);
        let tol = if prec == Precision::F64 { 1e-12 } else { tol32 };
        let y = d.decode(z);
        let e = max_rel(&y.data, &want.y.data);
        assert!(
            e < tol,
            "{what} {level} {prec:?} n={}: decode {e:e}",
            z.rows
        );
        let g = d.pullback(z, v);
        let e = max_rel(&g.data, &want.g.data);
        assert!(
            e < tol,
            "{what} {level} {prec:?} n={}: pullback {e:e}",
            z.rows
        );
        let (y2, g2) = d.decode_and_pullback(z, &mut |_| v.clone());
        assert!(
            max_rel(&y2.data, &want.y.data) < tol && max_rel(&g2.data, &want.g.data) < tol,
            "{what} {level} {prec:?} n={}: decode_and_pullback",
            z.rows
        );
        // the packed Jacobian kernels, in the decoder's precision
        let j = d.jacobian(z);
        assert_eq!(j.len(), want.j.len());
        for (a, b) in j.iter().zip(&want.j) {
            assert_eq!((a.rows, a.cols), (b.rows, b.cols));
            let e = max_rel(&a.data, &b.data);
            assert!(
                e < tol,
                "{what} {level} {prec:?} n={}: jacobian {e:e}",
                z.rows
            );
        }
    }
}

#[test]
fn every_level_matches_the_general_path() {
    let nets = [
        (
            "pointnet",
            anchor_pointnet_decoder(format!("{FIX}pointnet_decoder.npz")).unwrap(),
            2e-5,
        ),
        (
            "marker",
            anchor_marker_decoder(format!("{FIX}marker_decoder.npz")).unwrap(),
            2e-5,
        ),
        ("small", small_net(), 2e-5),
    ];
    let levels = simd::available_levels();
    assert_eq!(levels[0], SimdLevel::Scalar);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (name, mlp, tol32) in nets {
        let dec = MlpDecoder::new(mlp.clone(), None).unwrap();
        for n in [1usize, 10, 12, 50, 52] {
            let z = rand_mat(&mut rng, n, mlp.input_dim(), -1.0, 1.0);
            let v = rand_mat(&mut rng, n, mlp.output_dim(), -1.0, 1.0);
            let want = reference(&mlp, &z, &v);
            for &level in &levels {
                assert_eq!(simd::set_level_cap(Some(level)), level);
                // in a 2-thread pool too, so that the team sweep and the
                // panel split run at this level
                check(&dec, &z, &v, &want, tol32, name);
                rayon::ThreadPoolBuilder::new()
                    .num_threads(2)
                    .build()
                    .unwrap()
                    .install(|| check(&dec, &z, &v, &want, tol32, name));
            }
        }
    }
    simd::set_level_cap(None);
}
