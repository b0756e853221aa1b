//! The anchors' correctness fixtures (tests/fixtures/anchors, from /work/shared/anchors).

mod common;
use common::*;
use lasesom_features::*;

#[test]
fn fps_matches_fpsample_reference_f32_and_numpy_f64() {
    let (shape, data) = read_npy_f64("fps_cloud.npy");
    assert_eq!(shape, vec![20000, 3]);
    let cloud = to_points(&data);
    let ref32: Vec<usize> = read_npy_i64("fps_ref_indices.npy")
        .into_iter()
        .map(|v| v as usize)
        .collect();
    let ref64: Vec<usize> = read_npy_i64("fps_ref_indices_f64.npy")
        .into_iter()
        .map(|v| v as usize)
        .collect();
    assert_eq!(ref32.len(), 512);
    assert_ne!(
        ref32, ref64,
        "the fixture's f32 and f64 references differ at near-ties"
    );
    assert_eq!(
        farthest_point_sampling::<f32>(&cloud, 512, 0).unwrap(),
        ref32
    );
    assert_eq!(
        farthest_point_sampling::<f64>(&cloud, 512, 0).unwrap(),
        ref64
    );
    assert_eq!(
        farthest_point_sampling_naive::<f32>(&cloud, 512, 0).unwrap(),
        ref32
    );
    assert_eq!(
        farthest_point_sampling_naive::<f64>(&cloud, 512, 0).unwrap(),
        ref64
    );
}

#[test]
fn chamfer_matches_fixture_value() {
    let (_, a) = read_npz_f64("chamfer_fixture.npz", "a");
    let (_, b) = read_npz_f64("chamfer_fixture.npz", "b");
    let (_, v) = read_npz_f64("chamfer_fixture.npz", "value");
    let (a, b, want) = (to_points(&a), to_points(&b), v[0]);
    assert_eq!(want, 6.143397588650215);
    for method in [
        ChamferMethod::Auto,
        ChamferMethod::BruteForce,
        ChamferMethod::KdTree,
    ] {
        let r = chamfer(
            &a,
            &b,
            ChamferOptions {
                method,
                reduction: Reduction::Sum,
            },
        )
        .unwrap();
        assert!(
            ((r.value - want) / want).abs() < 1e-9,
            "{method:?}: {} vs {want}",
            r.value
        );
        let m = chamfer(
            &a,
            &b,
            ChamferOptions {
                method,
                reduction: Reduction::Mean,
            },
        )
        .unwrap();
        assert!(
            (m.value - want / 512.0).abs() < 1e-9 * want,
            "{method:?} mean"
        );
    }
}

/// `bench_fourier.py`'s closed-curve convention, reproduced by `FourierConfig::closed`:
/// RMS residual over all curves, markers and axes, for N = 1..10, both parameterisations.
#[test]
fn fourier_closed_convention_reproduces_anchor_rms_residuals() {
    let (shape, data) = read_npz_f64("fourier_fixture.npz", "curves");
    assert_eq!(shape, vec![8248, 8, 3]);
    let curves: Vec<Vec<[f64; 3]>> = data.chunks_exact(24).map(to_points).collect();
    let (_, rms_u) = read_npz_f64("fourier_fixture.npz", "rms_uniform_by_N");
    let (_, rms_c) = read_npz_f64("fourier_fixture.npz", "rms_chord_by_N");
    for (param, want) in [
        (Parametrisation::Uniform, &rms_u),
        (Parametrisation::ChordLength, &rms_c),
    ] {
        for n in 1..=10usize {
            let cfg = FourierConfig::closed(n, param);
            let batch = cfg.fit_batch(&curves).unwrap();
            let mut ss = 0.0;
            for (s, c) in curves.iter().enumerate() {
                for (p, f) in c.iter().zip(batch.reconstruct_markers(s)) {
                    ss += (0..3).map(|k| (p[k] - f[k]).powi(2)).sum::<f64>();
                }
            }
            let rms = (ss / (8248.0 * 24.0)).sqrt();
            let w = want[n - 1];
            if n <= 3 {
                assert!(
                    ((rms - w) / w).abs() < 1e-9,
                    "{param:?} N={n}: {rms} vs {w}"
                );
            } else {
                // under-determined: the minimum-norm solution interpolates (numpy: ~1e-15)
                assert!(rms < 1e-12 && w < 1e-12, "{param:?} N={n}: {rms} vs {w}");
            }
        }
    }
}
