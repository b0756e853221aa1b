//! Oracles and invariants of farthest-point sampling and the Chamfer distance.

mod common;
use common::*;
use lasesom_core::Point;
use lasesom_features::*;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn d2(a: &Point, b: &Point) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

#[test]
fn fast_fps_equals_naive_loop_on_seeded_clouds() {
    for seed in 0..4u64 {
        for (cloud, k, start) in [
            (uniform_cloud(3000, seed), 300, seed as usize * 7),
            (clustered_cloud(2500, seed), 400, 11),
            (uniform_cloud(40, seed), 40, 39),
            (clustered_cloud(1, seed), 1, 0),
        ] {
            assert_eq!(
                farthest_point_sampling::<f32>(&cloud, k, start).unwrap(),
                farthest_point_sampling_naive::<f32>(&cloud, k, start).unwrap(),
                "f32 seed {seed} n {}",
                cloud.len()
            );
            assert_eq!(
                farthest_point_sampling::<f64>(&cloud, k, start).unwrap(),
                farthest_point_sampling_naive::<f64>(&cloud, k, start).unwrap(),
                "f64 seed {seed} n {}",
                cloud.len()
            );
        }
    }
}

#[test]
fn fast_fps_equals_naive_loop_100k_to_2048() {
    let cloud = uniform_cloud(100_000, 42);
    let tree = FpsTree::<f32>::new(&cloud).unwrap();
    assert_eq!(
        tree.sample(2048, 0).unwrap(),
        farthest_point_sampling_naive::<f32>(&cloud, 2048, 0).unwrap()
    );
    let tree = FpsTree::<f64>::new(&cloud).unwrap();
    assert_eq!(
        tree.sample(2048, 99_999).unwrap(),
        farthest_point_sampling_naive::<f64>(&cloud, 2048, 99_999).unwrap()
    );
}

#[test]
fn fast_fps_equals_naive_above_the_parallel_build_threshold() {
    // > 250,000 points: the tree build splits on two threads
    let cloud = clustered_cloud(300_000, 8);
    let want = farthest_point_sampling_naive::<f32>(&cloud, 40, 17).unwrap();
    assert_eq!(
        farthest_point_sampling::<f32>(&cloud, 40, 17).unwrap(),
        want
    );
    let want = farthest_point_sampling_naive::<f64>(&cloud, 40, 299_999).unwrap();
    assert_eq!(
        farthest_point_sampling::<f64>(&cloud, 40, 299_999).unwrap(),
        want
    );
}

#[test]
fn fps_on_the_fixture_cloud_from_other_starts_equals_naive() {
    let (_, data) = read_npy_f64("fps_cloud.npy");
    let cloud = to_points(&data);
    let tree = FpsTree::<f32>::new(&cloud).unwrap();
    for start in [1usize, 12345, 19_999] {
        assert_eq!(
            tree.sample(700, start).unwrap(),
            farthest_point_sampling_naive::<f32>(&cloud, 700, start).unwrap()
        );
    }
}

/// Each pick is the point farthest from those already picked (lowest index on ties).
#[test]
fn each_fps_pick_is_the_farthest_point_from_the_picked_set() {
    let cloud = clustered_cloud(1500, 3);
    let idx = farthest_point_sampling::<f64>(&cloud, 200, 5).unwrap();
    assert_eq!(idx[0], 5);
    for i in 1..idx.len() {
        let dmin = |p: &Point| {
            idx[..i]
                .iter()
                .map(|&s| d2(p, &cloud[s]))
                .fold(f64::INFINITY, f64::min)
        };
        let (mut best, mut arg) = (-1.0, 0);
        for (j, p) in cloud.iter().enumerate() {
            let v = dmin(p);
            if v > best {
                best = v;
                arg = j;
            }
        }
        assert_eq!(idx[i], arg, "pick {i}");
    }
}

#[test]
fn fps_takes_all_points_and_handles_duplicates_like_the_reference() {
    let cloud = uniform_cloud(100, 9);
    let mut all = farthest_point_sampling::<f64>(&cloud, 100, 0).unwrap();
    all.sort_unstable();
    assert_eq!(all, (0..100).collect::<Vec<_>>());
    // 3 distinct points, 5 picks: remaining distances are 0, lowest index repeats
    let dup = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.5, 0.0, 0.0],
        [1.0, 0.0, 0.0],
    ];
    let want = farthest_point_sampling_naive::<f32>(&dup, 5, 0).unwrap();
    assert_eq!(want, vec![0, 1, 3, 0, 0]);
    assert_eq!(farthest_point_sampling::<f32>(&dup, 5, 0).unwrap(), want);
    assert_eq!(
        farthest_point_sampling::<f32>(&dup, 0, 0).unwrap(),
        Vec::<usize>::new()
    );
}

#[test]
fn fps_bad_input_is_a_clear_error() {
    let cloud = uniform_cloud(10, 0);
    let e = farthest_point_sampling::<f32>(&cloud, 11, 0).unwrap_err();
    assert_eq!(
        e,
        FeatureError::TooManySamples {
            requested: 11,
            available: 10
        }
    );
    assert!(
        e.to_string()
            .contains("asked for 11 points but the cloud has only 10"),
        "{e}"
    );
    let e = farthest_point_sampling::<f64>(&[], 1, 0).unwrap_err();
    assert!(e.to_string().contains("empty point set"), "{e}");
    let e = farthest_point_sampling_naive::<f64>(&[], 0, 0).unwrap_err();
    assert!(matches!(e, FeatureError::Empty { .. }));
    let e = farthest_point_sampling::<f64>(&cloud, 3, 10).unwrap_err();
    assert!(
        e.to_string().contains("start index 10 is out of range"),
        "{e}"
    );
    let mut bad = cloud.clone();
    bad[4][2] = f64::INFINITY;
    let e = farthest_point_sampling::<f32>(&bad, 3, 0).unwrap_err();
    assert!(
        e.to_string()
            .contains("non-finite coordinate at point 4 (axis 2)"),
        "{e}"
    );
}

fn chamfer_double_loop(a: &[Point], b: &[Point]) -> (f64, Vec<usize>, Vec<usize>) {
    let mut s = 0.0;
    let mut ab = vec![0; a.len()];
    let mut ba = vec![0; b.len()];
    for (i, p) in a.iter().enumerate() {
        let mut best = f64::INFINITY;
        for (j, q) in b.iter().enumerate() {
            if d2(p, q) < best {
                best = d2(p, q);
                ab[i] = j;
            }
        }
        s += best;
    }
    for (j, q) in b.iter().enumerate() {
        let mut best = f64::INFINITY;
        for (i, p) in a.iter().enumerate() {
            if d2(p, q) < best {
                best = d2(p, q);
                ba[j] = i;
            }
        }
        s += best;
    }
    (s, ab, ba)
}

const METHODS: [ChamferMethod; 3] = [
    ChamferMethod::Auto,
    ChamferMethod::BruteForce,
    ChamferMethod::KdTree,
];

fn opts(method: ChamferMethod) -> ChamferOptions {
    ChamferOptions {
        method,
        reduction: Reduction::Sum,
    }
}

#[test]
fn chamfer_equals_double_loop_with_nn_indices() {
    for (na, nb, seed) in [
        (1usize, 1usize, 0u64),
        (7, 300, 1),
        (513, 2100, 2),
        (2500, 2049, 3),
    ] {
        let a = uniform_cloud(na, seed);
        let b = clustered_cloud(nb, seed + 100);
        let (want, ab, ba) = chamfer_double_loop(&a, &b);
        let brute = chamfer(&a, &b, opts(ChamferMethod::BruteForce)).unwrap();
        for m in METHODS {
            let r = chamfer(&a, &b, opts(m)).unwrap();
            // both engines: the same rounded distances, summed in index order
            for (x, y) in [
                (r.value, brute.value),
                (r.sum_a_to_b, brute.sum_a_to_b),
                (r.sum_b_to_a, brute.sum_b_to_a),
            ] {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "{m:?} {na}x{nb}: bit-identical values"
                );
            }
            assert!(
                (r.value - want).abs() <= 1e-12 * want.max(1.0),
                "{m:?} {na}x{nb}: {} vs {want}",
                r.value
            );
            assert!((r.sum_a_to_b + r.sum_b_to_a - r.value).abs() <= 1e-12 * want.max(1.0));
            if m == ChamferMethod::BruteForce {
                assert_eq!(r.a_to_b, ab, "brute force ties go to the lowest index");
                assert_eq!(r.b_to_a, ba);
            } else {
                // the tree may break exact ties differently: check the distances
                for (i, &j) in r.a_to_b.iter().enumerate() {
                    assert_eq!(d2(&a[i], &b[j]), d2(&a[i], &b[ab[i]]));
                }
                for (j, &i) in r.b_to_a.iter().enumerate() {
                    assert_eq!(d2(&a[i], &b[j]), d2(&a[ba[j]], &b[j]));
                }
            }
            let mean = chamfer(
                &a,
                &b,
                ChamferOptions {
                    method: m,
                    reduction: Reduction::Mean,
                },
            )
            .unwrap();
            assert!(
                (mean.value - (r.sum_a_to_b / na as f64 + r.sum_b_to_a / nb as f64)).abs() < 1e-12
            );
        }
    }
}

#[test]
fn chamfer_is_symmetric_zero_on_identical_sets_and_permutation_invariant() {
    let a = uniform_cloud(800, 5);
    let b = uniform_cloud(650, 6);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for m in METHODS {
        let ab = chamfer(&a, &b, opts(m)).unwrap();
        let ba = chamfer(&b, &a, opts(m)).unwrap();
        assert!(
            (ab.value - ba.value).abs() < 1e-12 * ab.value,
            "{m:?} symmetric"
        );
        assert_eq!(
            chamfer(&a, &a, opts(m)).unwrap().value,
            0.0,
            "{m:?} identical"
        );
        let mut pa = a.clone();
        pa.shuffle(&mut rng);
        let mut pb = b.clone();
        pb.shuffle(&mut rng);
        let p = chamfer(&pa, &pb, opts(m)).unwrap();
        assert!(
            (p.value - ab.value).abs() < 1e-12 * ab.value,
            "{m:?} permutation"
        );
    }
}

#[test]
fn chamfer_batch_equals_single_pairs() {
    let a: Vec<_> = (0..9)
        .map(|s| uniform_cloud(100 + 37 * s as usize, s))
        .collect();
    let b: Vec<_> = (0..9)
        .map(|s| clustered_cloud(90 + 11 * s as usize, 50 + s))
        .collect();
    let batch = chamfer_batch(&a, &b, ChamferOptions::default()).unwrap();
    for i in 0..9 {
        assert_eq!(
            batch[i],
            chamfer(&a[i], &b[i], ChamferOptions::default()).unwrap()
        );
    }
}

#[test]
fn chamfer_bad_input_is_a_clear_error() {
    let a = uniform_cloud(5, 0);
    let e = chamfer(&a, &[], ChamferOptions::default()).unwrap_err();
    assert!(e.to_string().contains("cloud B: empty"), "{e}");
    let mut bad = a.clone();
    bad[3][1] = f64::NAN;
    let e = chamfer(&bad, &a, ChamferOptions::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("cloud A: non-finite coordinate at point 3 (axis 1)"),
        "{e}"
    );
    let e = chamfer_batch(
        &[a.clone(), a.clone()],
        std::slice::from_ref(&a),
        ChamferOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("expected 2, got 1"), "{e}");
    let e = chamfer_batch(
        &[a.clone(), bad],
        &[a.clone(), a.clone()],
        ChamferOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("cloud A[1]"), "{e}");
}
