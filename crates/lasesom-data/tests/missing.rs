//! NaN as "missing marker": rejected by `Dataset::load`, accepted by
//! `Dataset::load_with_missing` (whole markers only), listed and dropped.

use lasesom_data::{npy, DataError, Dataset};

fn bars(p: usize) -> Vec<f64> {
    (0..p * 4 * 3)
        .map(|i| (i % 12) as f64 * 0.01 + (i / 12) as f64 * 1e-3)
        .collect()
}

fn write(dir: &std::path::Path, data: &[f64], p: usize) {
    std::fs::create_dir_all(dir).unwrap();
    npy::write_f64(&dir.join("shapes.npy"), &[p, 4, 3], data).unwrap();
    npy::write_i64(
        &dir.join("labels.npy"),
        &[p],
        &(0..p as i64).collect::<Vec<_>>(),
    )
    .unwrap();
}

#[test]
fn whole_nan_markers_are_missing_partial_ones_are_errors() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("d");
    let mut v = bars(5);
    for c in 0..3 {
        v[(4 + 2) * 3 + c] = f64::NAN; // shape 1 (4 markers a shape), marker 2
        v[(3 * 4) * 3 + c] = f64::NAN; // shape 3, marker 0
        v[(3 * 4 + 3) * 3 + c] = f64::NAN; // shape 3, marker 3
    }
    write(&d, &v, 5);
    let e = Dataset::load(&d).unwrap_err();
    assert!(
        matches!(&e, DataError::NonFinite { index, .. } if index == &vec![1, 2, 0]),
        "{e}"
    );
    let mut ds = Dataset::load_with_missing(&d).unwrap();
    assert_eq!(ds.missing_markers(), vec![(1, vec![2]), (3, vec![0, 3])]);
    assert_eq!(ds.drop_missing(), vec![1, 3]);
    assert_eq!(ds.shapes.len(), 3);
    assert_eq!(ds.labels, Some(vec![0, 2, 4]));
    assert_eq!(ds.shapes[1][0][0], v[2 * 12]);
    ds.validate().unwrap();

    // one axis NaN only: refused, naming shape, marker and axis
    let mut w = bars(5);
    w[(2 * 4 + 1) * 3 + 2] = f64::NAN;
    write(&d, &w, 5);
    let e = Dataset::load_with_missing(&d).unwrap_err().to_string();
    assert!(
        e.contains("shapes.npy") && e.contains("marker 1 of shape 2 is partly NaN (z)"),
        "{e}"
    );
    // infinities are never "missing"
    let mut w = bars(5);
    w[7] = f64::INFINITY;
    write(&d, &w, 5);
    let e = Dataset::load_with_missing(&d).unwrap_err().to_string();
    assert!(
        e.contains("shapes.npy") && e.contains("inf at index [0, 2, 1]"),
        "{e}"
    );
}
