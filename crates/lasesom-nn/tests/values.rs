//! Value tests: forward pass against a naive layer-by-layer evaluator, Jacobians
//! against central differences, VJP/JVP against the Jacobian, batch-row
//! independence, and the anchors' closed-form Jacobian fixture.

use lasesom_core::{Decoder, Encoder, Mat};
use lasesom_nn::{
    anchor_marker_decoder, anchor_pointnet_decoder, read_npz_array, Layer, Mlp, MlpDecoder,
    MlpEncoder, PointNetEncoder, Precision,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors/");

fn fixture(name: &str) -> String {
    format!("{FIX}{name}")
}

fn rand_vec(rng: &mut ChaCha8Rng, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

fn rand_mat(rng: &mut ChaCha8Rng, rows: usize, cols: usize, lo: f64, hi: f64) -> Mat {
    Mat {
        rows,
        cols,
        data: rand_vec(rng, rows * cols, lo, hi),
    }
}

fn linear(rng: &mut ChaCha8Rng, out: usize, inp: usize) -> Layer {
    let s = 1.5 / (inp as f64).sqrt();
    Layer::linear(
        rand_mat(rng, out, inp, -s, s),
        rand_vec(rng, out, -0.3, 0.3),
    )
    .unwrap()
}

fn bn(rng: &mut ChaCha8Rng, c: usize) -> Layer {
    Layer::batch_norm(
        rand_vec(rng, c, 0.5, 1.5),
        rand_vec(rng, c, -0.2, 0.2),
        rand_vec(rng, c, -0.3, 0.3),
        rand_vec(rng, c, 0.2, 2.0),
        1e-5,
    )
    .unwrap()
}

/// A seeded network with every layer kind, a leading BatchNorm (folded into the
/// next Linear), a trailing BatchNorm after the last Linear, and an Identity.
fn mixed_net(seed: u64) -> Mlp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let layers = vec![
        bn(&mut rng, 5),
        linear(&mut rng, 7, 5),
        Layer::Tanh,
        linear(&mut rng, 6, 7),
        bn(&mut rng, 6),
        Layer::LeakyRelu(0.1),
        linear(&mut rng, 9, 6),
        Layer::Sigmoid,
        Layer::Identity,
        linear(&mut rng, 8, 9),
        Layer::Relu,
        linear(&mut rng, 4, 8),
        bn(&mut rng, 4),
    ];
    Mlp::new(5, layers).unwrap()
}

/// The obvious implementation: layer by layer on one row, straight from `layers()`.
fn naive_forward(mlp: &Mlp, z: &[f64]) -> Vec<f64> {
    let mut x = z.to_vec();
    for l in mlp.layers() {
        x = match l {
            Layer::Linear { w, b } => (0..w.rows)
                .map(|i| b[i] + (0..w.cols).map(|j| w.get(i, j) * x[j]).sum::<f64>())
                .collect(),
            Layer::BatchNorm {
                gamma,
                beta,
                running_mean,
                running_var,
                eps,
            } => (0..x.len())
                .map(|i| {
                    gamma[i] * (x[i] - running_mean[i]) / (running_var[i] + eps).sqrt() + beta[i]
                })
                .collect(),
            Layer::Relu => x.iter().map(|v| v.max(0.0)).collect(),
            Layer::Sigmoid => x.iter().map(|v| 1.0 / (1.0 + (-v).exp())).collect(),
            Layer::Tanh => x.iter().map(|v| v.tanh()).collect(),
            Layer::LeakyRelu(s) => x.iter().map(|&v| if v > 0.0 { v } else { s * v }).collect(),
            Layer::Identity => x,
        };
    }
    x
}

/// Central-difference Jacobian (`D × k`) of the naive evaluator.
fn fd_jacobian(mlp: &Mlp, z: &[f64], h: f64) -> Mat {
    let (k, d) = (mlp.input_dim(), mlp.output_dim());
    let mut j = Mat::zeros(d, k);
    for c in 0..k {
        let mut zp = z.to_vec();
        let mut zm = z.to_vec();
        zp[c] += h;
        zm[c] -= h;
        let (yp, ym) = (naive_forward(mlp, &zp), naive_forward(mlp, &zm));
        for r in 0..d {
            j.data[r * k + c] = (yp[r] - ym[r]) / (2.0 * h);
        }
    }
    j
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// max |a − b| / max |b|.
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    diff / max_abs(b).max(1e-300)
}

fn pointnet() -> Mlp {
    anchor_pointnet_decoder(fixture("pointnet_decoder.npz")).unwrap()
}

fn marker() -> Mlp {
    anchor_marker_decoder(fixture("marker_decoder.npz")).unwrap()
}

#[test]
fn forward_matches_naive_evaluator() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for mlp in [mixed_net(7), marker(), pointnet()] {
        let z = rand_mat(&mut rng, 5, mlp.input_dim(), -1.0, 1.0);
        let y = mlp.forward(&z);
        assert_eq!((y.rows, y.cols), (5, mlp.output_dim()));
        for i in 0..5 {
            let want = naive_forward(&mlp, z.row(i));
            assert!(
                rel_err(y.row(i), &want) < 1e-13,
                "row {i}: {}",
                rel_err(y.row(i), &want)
            );
        }
        // forward_with_cache gives the same output bit for bit
        assert_eq!(mlp.forward_with_cache(&z).output(), &y);
    }
}

#[test]
fn jacobian_matches_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for (name, mlp) in [
        ("mixed", mixed_net(8)),
        ("marker", marker()),
        ("pointnet", pointnet()),
    ] {
        let z = rand_mat(&mut rng, 3, mlp.input_dim(), -1.0, 1.0);
        let j = mlp.jacobian(&z);
        assert_eq!(j.len(), 3);
        for (i, ji) in j.iter().enumerate() {
            assert_eq!((ji.rows, ji.cols), (mlp.output_dim(), mlp.input_dim()));
            let fd = fd_jacobian(&mlp, z.row(i), 1e-5);
            let e = rel_err(&ji.data, &fd.data);
            assert!(e < 1e-6, "{name} code {i}: rel err {e:e}");
        }
    }
}

#[test]
fn vjp_and_jvp_match_the_jacobian() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for mlp in [mixed_net(9), marker(), pointnet()] {
        let (n, k, d) = (4, mlp.input_dim(), mlp.output_dim());
        let z = rand_mat(&mut rng, n, k, -1.0, 1.0);
        let v = rand_mat(&mut rng, n, d, -1.0, 1.0);
        let t = rand_mat(&mut rng, n, k, -1.0, 1.0);
        let cache = mlp.forward_with_cache(&z);
        let j = mlp.jacobian(&z);
        let g = mlp.vjp(&cache, &v);
        let u = mlp.jvp(&z, &t);
        assert_eq!(mlp.jvp_cached(&cache, &t), u);
        let m = 3;
        let blocks: Vec<Mat> = (0..n)
            .map(|_| rand_mat(&mut rng, k, m, -1.0, 1.0))
            .collect();
        let jb = mlp.jvp_block(&cache, &blocks);
        for i in 0..n {
            let vt_j: Vec<f64> = (0..k)
                .map(|c| (0..d).map(|r| v.get(i, r) * j[i].get(r, c)).sum())
                .collect();
            assert!(rel_err(g.row(i), &vt_j) < 1e-12, "vjp row {i}");
            let j_t: Vec<f64> = (0..d)
                .map(|r| (0..k).map(|c| j[i].get(r, c) * t.get(i, c)).sum())
                .collect();
            assert!(rel_err(u.row(i), &j_t) < 1e-12, "jvp row {i}");
            let jt = j[i].matmul(&blocks[i]);
            assert!(rel_err(&jb[i].data, &jt.data) < 1e-12, "jvp_block row {i}");
        }
    }
}

#[test]
fn batch_rows_are_independent() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    // big enough batches to take the parallel block path in every method
    for (mlp, n) in [(mixed_net(10), 3000), (pointnet(), 40)] {
        let (k, d) = (mlp.input_dim(), mlp.output_dim());
        let z = rand_mat(&mut rng, n, k, -1.0, 1.0);
        let v = rand_mat(&mut rng, n, d, -1.0, 1.0);
        let t = rand_mat(&mut rng, n, k, -1.0, 1.0);
        let y = mlp.forward(&z);
        let cache = mlp.forward_with_cache(&z);
        let g = mlp.vjp(&cache, &v);
        let u = mlp.jvp_cached(&cache, &t);
        let j = if n < 100 {
            mlp.jacobian(&z)
        } else {
            Vec::new()
        };
        for i in (0..n).step_by(n / 7) {
            let one = |m: &Mat, w: usize| Mat {
                rows: 1,
                cols: w,
                data: m.row(i).to_vec(),
            };
            let (zi, vi, ti) = (one(&z, k), one(&v, d), one(&t, k));
            let ci = mlp.forward_with_cache(&zi);
            assert!(rel_err(y.row(i), mlp.forward(&zi).row(0)) < 1e-14);
            assert!(rel_err(g.row(i), mlp.vjp(&ci, &vi).row(0)) < 1e-13);
            assert!(rel_err(u.row(i), mlp.jvp_cached(&ci, &ti).row(0)) < 1e-13);
            if !j.is_empty() {
                assert!(rel_err(&j[i].data, &mlp.jacobian(&zi)[0].data) < 1e-13);
            }
        }
    }
}

#[test]
fn pointnet_jacobian_matches_anchor_fixture() {
    let path = fixture("jacobian_fixture.npz");
    let z0 = read_npz_array(&path, "z0").unwrap();
    let j0 = read_npz_array(&path, "J0").unwrap();
    let zs = read_npz_array(&path, "Z").unwrap();
    let jz = read_npz_array(&path, "JZ_first2").unwrap();
    assert_eq!(
        (z0.shape.clone(), j0.shape.clone()),
        (vec![64], vec![1536, 64])
    );
    assert_eq!(
        (zs.shape.clone(), jz.shape.clone()),
        (vec![32, 64], vec![2, 1536, 64])
    );
    let dec = MlpDecoder::new(pointnet(), None).unwrap();
    let j = dec.jacobian(&Mat::new(1, 64, z0.data).unwrap());
    let e0 = rel_err(&j[0].data, &j0.data);
    assert!(e0 < 1e-5, "J0 rel err {e0:e}");
    let jb = dec.jacobian(&Mat::new(32, 64, zs.data).unwrap());
    assert_eq!(jb.len(), 32);
    for (i, (ji, want)) in jb.iter().zip(jz.data.chunks_exact(1536 * 64)).enumerate() {
        let e = rel_err(&ji.data, want);
        assert!(e < 1e-5, "JZ[{i}] rel err {e:e}");
    }
}

#[test]
fn decoder_affine_map_and_fused_pullback() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mlp = mixed_net(11);
    let (k, d) = (mlp.input_dim(), mlp.output_dim());
    let scale = rand_vec(&mut rng, d, 0.5, 2.0);
    let offset = rand_vec(&mut rng, d, -1.0, 1.0);
    let dec = MlpDecoder::new(mlp.clone(), Some((scale.clone(), offset.clone()))).unwrap();
    assert_eq!((dec.latent_dim(), dec.output_dim()), (k, d));
    let z = rand_mat(&mut rng, 6, k, -1.0, 1.0);
    let v = rand_mat(&mut rng, 6, d, -1.0, 1.0);
    let y = mlp.forward(&z);
    let x = dec.decode(&z);
    let j_raw = mlp.jacobian(&z);
    let j = dec.jacobian(&z);
    for i in 0..6 {
        for r in 0..d {
            assert!((x.get(i, r) - (scale[r] * y.get(i, r) + offset[r])).abs() < 1e-14);
            for c in 0..k {
                assert!((j[i].get(r, c) - scale[r] * j_raw[i].get(r, c)).abs() < 1e-14);
            }
        }
    }
    let g = dec.pullback(&z, &v);
    for (i, ji) in j.iter().enumerate() {
        let want: Vec<f64> = (0..k)
            .map(|c| (0..d).map(|r| v.get(i, r) * ji.get(r, c)).sum())
            .collect();
        assert!(rel_err(g.row(i), &want) < 1e-12);
    }
    // decode_and_pullback: cotangent of ½‖x − x*‖² computed from the decoded batch
    let target = rand_mat(&mut rng, 6, d, -1.0, 1.0);
    let mut calls = 0;
    let (x2, g2) = dec.decode_and_pullback(&z, &mut |xb: &Mat| {
        calls += 1;
        let data = xb
            .data
            .iter()
            .zip(&target.data)
            .map(|(a, b)| a - b)
            .collect();
        Mat {
            rows: xb.rows,
            cols: xb.cols,
            data,
        }
    });
    assert_eq!(calls, 1);
    assert_eq!(x2, x);
    let resid = Mat {
        rows: 6,
        cols: d,
        data: x
            .data
            .iter()
            .zip(&target.data)
            .map(|(a, b)| a - b)
            .collect(),
    };
    assert!(rel_err(&g2.data, &dec.pullback(&z, &resid).data) < 1e-14);
}

#[test]
fn elementwise_only_networks_have_diagonal_jacobians() {
    let mlp = Mlp::new(3, vec![Layer::Tanh]).unwrap();
    let z = Mat::from_rows(&[vec![0.1, -0.5, 2.0]]);
    let j = mlp.jacobian(&z);
    for r in 0..3 {
        for c in 0..3 {
            let want = if r == c {
                1.0 - z.get(0, r).tanh().powi(2)
            } else {
                0.0
            };
            assert!((j[0].get(r, c) - want).abs() < 1e-15);
        }
    }
    let id = Mlp::new(2, vec![Layer::Identity]).unwrap();
    assert_eq!(
        id.jacobian(&Mat::from_rows(&[vec![3.0, 4.0]]))[0].data,
        vec![1.0, 0.0, 0.0, 1.0]
    );
    // sigmoid far in the tails: derivative is tiny but exact, never NaN
    let s = Mlp::new(1, vec![Layer::Sigmoid]).unwrap();
    let j = s.jacobian(&Mat::from_rows(&[vec![-800.0], vec![40.0]]));
    assert_eq!(j[0].data[0], 0.0);
    assert!((j[1].data[0] - (-40.0f64).exp()).abs() < 1e-30);
}

#[test]
fn jacobian_into_reuses_buffers() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mlp = marker();
    let z1 = rand_mat(&mut rng, 5, 4, -1.0, 1.0);
    let z2 = rand_mat(&mut rng, 3, 4, -1.0, 1.0);
    let mut out = Vec::new();
    mlp.jacobian_into(&mlp.forward_with_cache(&z1), &mut out);
    assert_eq!(out, mlp.jacobian(&z1));
    mlp.jacobian_into(&mlp.forward_with_cache(&z2), &mut out);
    assert_eq!(out, mlp.jacobian(&z2));
}

#[test]
fn serde_round_trip_keeps_the_function() {
    let mlp = mixed_net(12);
    let dec = MlpDecoder::new(mlp.clone(), Some((vec![2.0; 4], vec![0.5; 4]))).unwrap();
    let json = serde_json::to_string(&dec).unwrap();
    let back: MlpDecoder = serde_json::from_str(&json).unwrap();
    assert_eq!(back, dec);
    let z = Mat::from_rows(&[vec![0.1, 0.2, -0.3, 0.4, 0.5]]);
    assert_eq!(back.decode(&z), dec.decode(&z));
    assert_eq!(back.jacobian(&z), dec.jacobian(&z));
    // the precision travels with the decoder; files without it read as f64
    let dec32 = dec.clone().with_precision(Precision::F32);
    let json32 = serde_json::to_string(&dec32).unwrap();
    let back32: MlpDecoder = serde_json::from_str(&json32).unwrap();
    assert_eq!(back32.precision(), Precision::F32);
    assert_eq!(back32.decode(&z), dec32.decode(&z));
    let old = json.replacen(",\"precision\":\"F64\"", "", 1);
    assert_ne!(old, json);
    let back_old: MlpDecoder = serde_json::from_str(&old).unwrap();
    assert_eq!(back_old, dec);
    // a tampered file is rejected with a clear error, not accepted or a panic
    let bad = json.replacen("\"output_dim\":4", "\"output_dim\":5", 1);
    let err = serde_json::from_str::<MlpDecoder>(&bad)
        .unwrap_err()
        .to_string();
    assert!(err.contains("output_dim 5"), "{err}");
}

#[test]
fn marker_encoder_and_pointnet_encoder_values() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    // marker encoder 6 → 3 on 2 markers, with an input normalisation
    let mlp = Mlp::new(6, vec![linear(&mut rng, 3, 6), Layer::Relu]).unwrap();
    let (s, o) = (
        rand_vec(&mut rng, 6, 0.5, 2.0),
        rand_vec(&mut rng, 6, -1.0, 1.0),
    );
    let enc = MlpEncoder::new(mlp.clone(), Some((s.clone(), o.clone()))).unwrap();
    assert_eq!((enc.points_per_shape(), enc.latent_dim()), (2, 3));
    let shape = vec![[0.1, 0.2, 0.3], [0.4, -0.5, 0.6]];
    let flat: Vec<f64> = shape
        .iter()
        .flatten()
        .zip(&s)
        .zip(&o)
        .map(|((x, s), o)| x * s + o)
        .collect();
    let code = enc.encode(std::slice::from_ref(&shape)).unwrap();
    assert!(rel_err(code.row(0), &naive_forward(&mlp, &flat)) < 1e-14);
    assert!(enc
        .encode(&[vec![[0.0; 3]]])
        .unwrap_err()
        .to_string()
        .contains("1 markers"));

    // PointNet: max over points of the per-point network
    let pm = Mlp::new(
        3,
        vec![
            linear(&mut rng, 8, 3),
            bn(&mut rng, 8),
            Layer::Relu,
            linear(&mut rng, 5, 8),
        ],
    )
    .unwrap();
    let pn = PointNetEncoder::new(pm.clone(), 4, None).unwrap();
    let cloud: Vec<[f64; 3]> = (0..4)
        .map(|_| [rng.random(), rng.random(), rng.random()])
        .collect();
    let code = pn.encode(std::slice::from_ref(&cloud)).unwrap();
    let feats: Vec<Vec<f64>> = cloud.iter().map(|p| naive_forward(&pm, p)).collect();
    for c in 0..5 {
        let want = feats.iter().map(|f| f[c]).fold(f64::NEG_INFINITY, f64::max);
        assert!((code.get(0, c) - want).abs() < 1e-14);
    }
    assert!(pn
        .encode(&[cloud[..3].to_vec()])
        .unwrap_err()
        .to_string()
        .contains("3 points"));
    assert!(pn.encode_cloud(&[]).is_err());
}

/// The packed fast path (`decode`, `pullback`, `decode_and_pullback` of an
/// `MlpDecoder`) against the general path (`Mlp::forward_with_cache` + `Mlp::vjp`,
/// itself checked against the naive evaluator and finite differences above), on
/// seeded batches of 1, 10, 13, 52 and 300 rows (≥ 256: decoded in parallel row
/// blocks; the PointNet decoder's `f64` rows from 96 on take the general path
/// itself, so there only `f32` covers the row blocks): `f64` within 1e-12 relative (only
/// the summation order differs), `f32` within 2e-5 relative (values) and 1e-4
/// (pullbacks), for the mixed network (every layer kind, BatchNorms folded,
/// output affine map) and the anchors' PointNet and marker decoders.
#[test]
fn packed_fast_path_matches_the_general_path() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mixed = mixed_net(5);
    let nets = [(mixed, true), (pointnet(), false), (marker(), false)];
    for (mlp, affine) in nets {
        let (k, d) = (mlp.input_dim(), mlp.output_dim());
        let aff = affine.then(|| {
            (
                rand_vec(&mut rng, d, 0.5, 2.0),
                rand_vec(&mut rng, d, -1.0, 1.0),
            )
        });
        let dec = MlpDecoder::new(mlp.clone(), aff.clone()).unwrap();
        let dec32 = dec.clone().with_precision(Precision::F32);
        assert_eq!(dec32.precision(), Precision::F32);
        for n in [1usize, 10, 13, 52, 300] {
            let z = rand_mat(&mut rng, n, k, 0.0, 1.0);
            let v = rand_mat(&mut rng, n, d, -1.0, 1.0);
            // general path, with the affine map applied by hand
            let cache = mlp.forward_with_cache(&z);
            let mut want_y = cache.output().clone();
            let mut vs = v.clone();
            if let Some((scale, offset)) = &aff {
                for (row, vrow) in want_y
                    .data
                    .chunks_exact_mut(d)
                    .zip(vs.data.chunks_exact_mut(d))
                {
                    for j in 0..d {
                        row[j] = row[j] * scale[j] + offset[j];
                        vrow[j] *= scale[j];
                    }
                }
            }
            let want_g = mlp.vjp(&cache, &vs);
            for (dd, tol_y, tol_g) in [(&dec, 1e-12, 1e-12), (&dec32, 2e-5, 1e-4)] {
                let y = dd.decode(&z);
                assert!(
                    rel_err(&y.data, &want_y.data) < tol_y,
                    "decode {:?} n={n}: {}",
                    dd.precision(),
                    rel_err(&y.data, &want_y.data)
                );
                let g = dd.pullback(&z, &v);
                assert!(
                    rel_err(&g.data, &want_g.data) < tol_g,
                    "pullback {:?} n={n}: {}",
                    dd.precision(),
                    rel_err(&g.data, &want_g.data)
                );
                let mut seen = None;
                let (y2, g2) = dd.decode_and_pullback(&z, &mut |yb: &Mat| {
                    seen = Some(yb.clone());
                    v.clone()
                });
                assert_eq!(seen.as_ref(), Some(&y2));
                assert_eq!(y2, y);
                assert_eq!(g2, g);
            }
        }
    }
}

/// A row's decode and pullback do not depend on the batch it is in: the packed
/// kernels sum every output in the same order whether a batch runs as one block
/// with products split by panels (12 rows), as a team splitting every layer by
/// columns (50 rows, on 2 or more threads), in one row block per thread (160
/// rows), or a row alone — bit for bit, in `f64` and `f32`.
#[test]
fn packed_rows_are_bitwise_independent_of_the_batch() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let dec = MlpDecoder::new(pointnet(), None).unwrap();
    let (k, d) = (dec.latent_dim(), dec.output_dim());
    for dd in [dec.clone(), dec.with_precision(Precision::F32)] {
        let z = rand_mat(&mut rng, 50, k, 0.0, 1.0);
        let v = rand_mat(&mut rng, 50, d, -1.0, 1.0);
        let (y50, g50) = dd.decode_and_pullback(&z, &mut |_| v.clone());
        assert_eq!(dd.decode(&z), y50);
        let rows = |m: &Mat, r: std::ops::Range<usize>| Mat {
            rows: r.len(),
            cols: m.cols,
            data: m.data[r.start * m.cols..r.end * m.cols].to_vec(),
        };
        let (z12, v12) = (rows(&z, 20..32), rows(&v, 20..32));
        let (y12, g12) = dd.decode_and_pullback(&z12, &mut |_| v12.clone());
        assert_eq!(y12, rows(&y50, 20..32), "{:?}", dd.precision());
        assert_eq!(g12, rows(&g50, 20..32), "{:?}", dd.precision());
        // 160 rows: rows 40..90 are the 50 above
        let mut z160 = rand_mat(&mut rng, 160, k, 0.0, 1.0);
        let mut v160 = rand_mat(&mut rng, 160, d, -1.0, 1.0);
        z160.data[40 * k..90 * k].copy_from_slice(&z.data);
        v160.data[40 * d..90 * d].copy_from_slice(&v.data);
        let (y160, g160) = dd.decode_and_pullback(&z160, &mut |_| v160.clone());
        assert_eq!(rows(&y160, 40..90), y50, "{:?} 160 rows", dd.precision());
        assert_eq!(rows(&g160, 40..90), g50, "{:?} 160 rows", dd.precision());
        for i in [0, 24, 25, 49] {
            let (zi, vi) = (rows(&z, i..i + 1), rows(&v, i..i + 1));
            let (yi, gi) = dd.decode_and_pullback(&zi, &mut |_| vi.clone());
            assert_eq!(yi.data, y50.row(i), "{:?} row {i}", dd.precision());
            assert_eq!(gi.data, g50.row(i), "{:?} row {i}", dd.precision());
        }
    }
}

/// The one-fork-join team behind `decode_and_pullback` of big batches: called
/// from inside parallel loops (nested, as a batch of geodesic solves does) and
/// with a cotangent that runs its own parallel loop, it gives the serial result
/// bit for bit; a panicking cotangent propagates its panic instead of leaving
/// the helpers waiting, and the decoder works normally afterwards.
#[test]
fn packed_team_sweeps_nest_and_survive_a_panicking_cotangent() {
    use rayon::prelude::*;
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let dec = MlpDecoder::new(pointnet(), None)
        .unwrap()
        .with_precision(Precision::F32);
    let (k, d) = (dec.latent_dim(), dec.output_dim());
    let zs: Vec<Mat> = (0..6)
        .map(|_| rand_mat(&mut rng, 40, k, 0.0, 1.0))
        .collect();
    let cot = |y: &Mat| {
        let mut v = y.clone();
        v.data.par_chunks_mut(1000).for_each(|c| {
            c.iter_mut().for_each(|x| *x = 0.5 - *x);
        });
        v
    };
    let serial: Vec<(Mat, Mat)> = zs
        .iter()
        .map(|z| dec.decode_and_pullback(z, &mut |y| cot(y)))
        .collect();
    for _ in 0..3 {
        let nested: Vec<(Mat, Mat)> = zs
            .par_iter()
            .map(|z| dec.decode_and_pullback(z, &mut |y| cot(y)))
            .collect();
        assert_eq!(nested, serial);
    }
    let boom = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        dec.decode_and_pullback(&zs[0], &mut |_y: &Mat| -> Mat {
            panic!("cotangent failed")
        })
    }));
    assert!(boom.is_err());
    let wrong = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        dec.decode_and_pullback(&zs[0], &mut |_y: &Mat| Mat::zeros(3, d))
    }));
    assert!(wrong.is_err());
    assert_eq!(dec.decode_and_pullback(&zs[1], &mut |y| cot(y)), serial[1]);
}
