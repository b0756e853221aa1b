//! Data-set folders: loading each format, every validation error with its
//! message, save/load round trips, atomicity and the fingerprint.

use std::fs;
use std::path::{Path, PathBuf};

use lasesom_core::ShapeKind;

use lasesom_data::{npy, ply, write_atomic, write_atomic_with, DataError, Dataset, Trajectory};

/// `p` shapes of `q` markers with distinct, exactly representable coordinates.
fn markers(p: usize, q: usize) -> Vec<f64> {
    (0..p * q * 3).map(|i| i as f64 * 0.25 - 3.0).collect()
}

fn new_dir(root: &Path, name: &str) -> PathBuf {
    let d = root.join(name);
    fs::create_dir_all(&d).unwrap();
    d
}

fn markers_dir(root: &Path, name: &str, p: usize, q: usize) -> PathBuf {
    let d = new_dir(root, name);
    npy::write_f64(&d.join("shapes.npy"), &[p, q, 3], &markers(p, q)).unwrap();
    d
}

/// Replaces the first occurrence of `from` by `to` (same length) in place.
fn replace_bytes(bytes: &mut [u8], from: &[u8], to: &[u8]) {
    assert_eq!(from.len(), to.len());
    let i = bytes
        .windows(from.len())
        .position(|w| w == from)
        .expect("pattern present");
    bytes[i..i + to.len()].copy_from_slice(to);
}

fn err_of(dir: &Path) -> (DataError, String) {
    let e = Dataset::load(dir).unwrap_err();
    let m = e.to_string();
    (e, m)
}

/// The entries of a folder, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn loads_markers_f32_and_f64() {
    let t = tempfile::tempdir().unwrap();
    let d = markers_dir(t.path(), "m64", 3, 4);
    let ds = Dataset::load(&d).unwrap();
    assert_eq!(ds.kind, ShapeKind::Markers);
    assert_eq!(ds.len(), 3);
    assert_eq!(ds.markers_per_shape(), Some(4));
    assert_eq!(ds.shapes[0][0], [-3.0, -2.75, -2.5]);
    assert_eq!(ds.shapes[2][3], [5.25, 5.5, 5.75]);
    assert_eq!(
        (
            ds.labels.clone(),
            ds.classes.clone(),
            ds.trajectory.clone(),
            ds.frame_names.clone()
        ),
        (None, None, None, None)
    );
    assert_eq!(ds.num_classes(), None);
    assert_eq!(ds.dir, d);

    let d32 = new_dir(t.path(), "m32");
    let f: Vec<f32> = markers(3, 4).iter().map(|&v| v as f32).collect();
    npy::write_f32(&d32.join("shapes.npy"), &[3, 4, 3], &f).unwrap();
    assert_eq!(Dataset::load(&d32).unwrap().shapes, ds.shapes);
}

#[test]
fn loads_labels_classes_and_trajectory() {
    let t = tempfile::tempdir().unwrap();
    let d = markers_dir(t.path(), "d", 4, 2);
    // int32 labels, as many tools write them.
    let l32: Vec<u8> = [0i32, 2, 1, 2]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let mut bytes = npy::encode_i64(Path::new("x"), &[4], &[0; 4]).unwrap();
    bytes.truncate(bytes.len() - 32);
    replace_bytes(&mut bytes, b"<i8", b"<i4");
    bytes.extend_from_slice(&l32);
    fs::write(d.join("labels.npy"), bytes).unwrap();
    fs::write(d.join("classes.txt"), "flat\r\n bent \nfolded\n\n\n").unwrap();
    npy::write_f64(&d.join("traj_shapes.npy"), &[5, 2, 3], &markers(5, 2)).unwrap();
    npy::write_i64(&d.join("traj_labels.npy"), &[5], &[0, 0, 1, 1, 2]).unwrap();
    npy::write_i64(&d.join("traj_episode.npy"), &[5], &[0, 0, 0, 1, 1]).unwrap();
    let ds = Dataset::load(&d).unwrap();
    assert_eq!(ds.labels, Some(vec![0, 2, 1, 2]));
    assert_eq!(
        ds.classes,
        Some(vec![
            "flat".to_string(),
            "bent".to_string(),
            "folded".to_string()
        ])
    );
    assert_eq!(ds.num_classes(), Some(3));
    assert_eq!(ds.class_name(1), Some("folded"));
    let tr = ds.trajectory.unwrap();
    assert_eq!(tr.shapes.len(), 5);
    assert_eq!(tr.shapes[4][1], [3.75, 4.0, 4.25]);
    assert_eq!(tr.labels, Some(vec![0, 0, 1, 1, 2]));
    assert_eq!(tr.episode, Some(vec![0, 0, 0, 1, 1]));

    // Without classes.txt, the number of classes is max label + 1.
    fs::remove_file(d.join("classes.txt")).unwrap();
    assert_eq!(Dataset::load(&d).unwrap().num_classes(), Some(3));
}

#[test]
fn loads_clouds_npy_frames_npy_and_frames_ply() {
    let t = tempfile::tempdir().unwrap();
    let d = new_dir(t.path(), "c");
    npy::write_f64(&d.join("clouds.npy"), &[2, 5, 3], &markers(2, 5)).unwrap();
    let ds = Dataset::load(&d).unwrap();
    assert_eq!(ds.kind, ShapeKind::Cloud);
    assert_eq!(ds.shapes[1][0], [0.75, 1.0, 1.25]);
    assert_eq!(ds.markers_per_shape(), None);

    // frames/*.npy of varying size, natural order (f2 before f10), other files ignored.
    let d = new_dir(t.path(), "fn");
    let fr = new_dir(&d, "frames");
    for (name, n) in [("f10.npy", 3usize), ("f2.npy", 1), ("f1.npy", 2)] {
        let v: Vec<f32> = (0..n * 3).map(|i| i as f32 + n as f32 * 100.0).collect();
        npy::write_f32(&fr.join(name), &[n, 3], &v).unwrap();
    }
    fs::write(fr.join("README.txt"), "notes").unwrap();
    fs::write(fr.join(".hidden.npy"), "junk").unwrap();
    let ds = Dataset::load(&d).unwrap();
    assert_eq!(
        ds.frame_names,
        Some(vec![
            "f1.npy".to_string(),
            "f2.npy".to_string(),
            "f10.npy".to_string()
        ])
    );
    assert_eq!(
        ds.shapes.iter().map(Vec::len).collect::<Vec<_>>(),
        vec![2, 1, 3]
    );
    assert_eq!(ds.shapes[1][0], [100.0, 101.0, 102.0]);

    // frames/*.ply, ascii and binary mixed within the PLY format.
    let d = new_dir(t.path(), "fp");
    let fr = new_dir(&d, "frames");
    ply::write_ply_binary(&fr.join("000.ply"), &[[1.0, 2.0, 3.0]]).unwrap();
    ply::write_ply_ascii(&fr.join("001.ply"), &[[4.0, 5.0, 6.0], [7.0, 8.0, 9.5]]).unwrap();
    let ds = Dataset::load(&d).unwrap();
    assert_eq!(ds.kind, ShapeKind::Cloud);
    assert_eq!(
        ds.shapes,
        vec![
            vec![[1.0, 2.0, 3.0]],
            vec![[4.0, 5.0, 6.0], [7.0, 8.0, 9.5]]
        ]
    );
}

#[test]
fn fortran_ordered_shapes_are_converted() {
    // shapes[0] = [[0,1,2],[3,4,5]] stored column-major for shape (1, 2, 3).
    let t = tempfile::tempdir().unwrap();
    let d = new_dir(t.path(), "f");
    let mut bytes =
        npy::encode_f64(Path::new("x"), &[1, 2, 3], &[0.0, 3.0, 1.0, 4.0, 2.0, 5.0]).unwrap();
    replace_bytes(
        &mut bytes,
        b"'fortran_order': False",
        b"'fortran_order': True ",
    );
    fs::write(d.join("shapes.npy"), bytes).unwrap();
    assert_eq!(
        Dataset::load(&d).unwrap().shapes,
        vec![vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]]
    );
}

#[test]
fn folder_errors() {
    let t = tempfile::tempdir().unwrap();
    let missing = t.path().join("nope");
    assert_eq!(
        err_of(&missing).1,
        format!("{}: does not exist", missing.display())
    );
    let file = t.path().join("file");
    fs::write(&file, "x").unwrap();
    assert_eq!(
        err_of(&file).1,
        format!("{}: is a file, expected a folder", file.display())
    );
    let empty = new_dir(t.path(), "empty");
    let (e, m) = err_of(&empty);
    assert!(matches!(e, DataError::NoShapeFile { .. }));
    assert_eq!(
        m,
        format!("{}: no shape file: expected shapes.npy (p, q, 3), clouds.npy (p, n, 3) or frames/*.npy | frames/*.ply | frames/*.pcd", empty.display())
    );
    let amb = markers_dir(t.path(), "amb", 1, 1);
    new_dir(&amb, "frames");
    let (e, m) = err_of(&amb);
    assert!(matches!(e, DataError::Ambiguous { .. }));
    assert_eq!(m, format!("{}: ambiguous data set: found both shapes.npy and frames/; keep exactly one shape source", amb.display()));
    npy::write_f64(&amb.join("clouds.npy"), &[1, 1, 3], &[0.0; 3]).unwrap();
    assert!(err_of(&amb)
        .1
        .contains("found both shapes.npy and clouds.npy and frames/"));
}

#[test]
fn shape_file_errors() {
    let t = tempfile::tempdir().unwrap();
    let d = new_dir(t.path(), "d");
    let sp = d.join("shapes.npy");
    let check = |needle: String| {
        let (_, m) = err_of(&d);
        assert_eq!(m, needle);
    };
    npy::write_f64(&sp, &[2, 3], &[0.0; 6]).unwrap();
    check(format!(
        "{}: wrong rank: expected a 3-d array of shape (p, q, 3), got shape (2, 3)",
        sp.display()
    ));
    npy::write_f64(&sp, &[2, 3, 2], &[0.0; 12]).unwrap();
    check(format!(
        "{}: last axis must have length 3 (x, y, z), got shape (2, 3, 2)",
        sp.display()
    ));
    npy::write_f64(&sp, &[0, 3, 3], &[]).unwrap();
    check(format!(
        "{}: contains zero shapes (shape (0, 3, 3))",
        sp.display()
    ));
    npy::write_f64(&sp, &[2, 0, 3], &[]).unwrap();
    check(format!("{}: shape 0 has zero points", sp.display()));
    npy::write_i64(&sp, &[1, 1, 3], &[1, 2, 3]).unwrap();
    check(format!(
        "{}: unsupported dtype '<i8' (int64); expected a float array (float32 or float64)",
        sp.display()
    ));
    let mut v = markers(2, 2);
    v[10] = f64::NEG_INFINITY;
    npy::write_f64(&sp, &[2, 2, 3], &v).unwrap();
    check(format!(
        "{}: non-finite value -inf at index [1, 1, 1]",
        sp.display()
    ));
    let full = npy::encode_f64(&sp, &[2, 2, 3], &markers(2, 2)).unwrap();
    fs::write(&sp, &full[..full.len() - 1]).unwrap();
    check(format!("{}: truncated data: header announces shape (2, 2, 3) of <f8 = 96 bytes, but only 95 bytes follow the header", sp.display()));
    fs::write(&sp, b"").unwrap();
    check(format!("{}: file is empty (0 bytes)", sp.display()));
    fs::write(&sp, b"hello world").unwrap();
    assert!(matches!(err_of(&d).0, DataError::BadMagic { .. }));
    fs::remove_file(&sp).unwrap();
    fs::create_dir(&sp).unwrap();
    check(format!("{}: is a folder, expected a file", sp.display()));
}

#[test]
fn clouds_and_frames_errors() {
    let t = tempfile::tempdir().unwrap();
    let d = new_dir(t.path(), "c");
    let cp = d.join("clouds.npy");
    npy::write_f64(&cp, &[2, 4], &[0.0; 8]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: wrong rank: expected a 3-d array of shape (p, n, 3), got shape (2, 4)",
            cp.display()
        )
    );
    fs::remove_file(&cp).unwrap();

    let fr = new_dir(&d, "frames");
    assert_eq!(
        err_of(&d).1,
        format!("{}: holds no *.npy, *.ply or *.pcd frames", fr.display())
    );
    npy::write_f64(&fr.join("0.npy"), &[2, 3], &[0.0; 6]).unwrap();
    ply::write_ply_binary(&fr.join("1.ply"), &[[0.0; 3]]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: mixes 1 .npy and 1 .ply frames; use one format",
            fr.display()
        )
    );
    fs::remove_file(fr.join("1.ply")).unwrap();
    let f1 = fr.join("1.npy");
    npy::write_f64(&f1, &[0, 3], &[]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: shape 0 has zero points", f1.display())
    );
    npy::write_f64(&f1, &[2, 3, 1], &[0.0; 6]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: wrong rank: expected a 2-d array of shape (n, 3), got shape (2, 3, 1)",
            f1.display()
        )
    );
    npy::write_f64(&f1, &[3, 2], &[0.0; 6]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: last axis must have length 3 (x, y, z), got shape (3, 2)",
            f1.display()
        )
    );
    fs::write(&f1, b"").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: file is empty (0 bytes)", f1.display())
    );
    fs::remove_file(&f1).unwrap();
    assert!(Dataset::load(&d).is_ok());

    // PLY frames: missing z, empty cloud.
    let d = new_dir(t.path(), "p");
    let fr = new_dir(&d, "frames");
    let p0 = fr.join("0.ply");
    fs::write(&p0, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: invalid PLY: element 'vertex' has no property 'z' (it has: x, y)",
            p0.display()
        )
    );
    ply::write_ply_ascii(&p0, &[]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: shape 0 has zero points", p0.display())
    );
}

#[test]
fn label_errors() {
    let t = tempfile::tempdir().unwrap();
    let d = markers_dir(t.path(), "d", 3, 2);
    let lp = d.join("labels.npy");
    let cp = d.join("classes.txt");
    let sp = d.join("shapes.npy");
    npy::write_i64(&lp, &[2], &[0, 1]).unwrap();
    let (e, m) = err_of(&d);
    assert!(matches!(
        e,
        DataError::LabelCount {
            labels: 2,
            shapes: 3,
            ..
        }
    ));
    assert_eq!(
        m,
        format!(
            "{}: has 2 labels, but {} has 3 shapes; there must be one label per shape",
            lp.display(),
            sp.display()
        )
    );
    npy::write_i64(&lp, &[3], &[0, -4, 1]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: label -4 at index 1 is negative; labels must be 0, 1, 2, ...",
            lp.display()
        )
    );
    npy::write_i64(&lp, &[3, 1], &[0, 1, 2]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: wrong rank: expected a 1-d array of shape (p,), got shape (3, 1)",
            lp.display()
        )
    );
    npy::write_f64(&lp, &[3], &[0.0, 1.0, 2.0]).unwrap();
    assert!(err_of(&d).1.starts_with(&format!(
        "{}: unsupported dtype '<f8' (float64); expected an integer array",
        lp.display()
    )));
    fs::write(&lp, b"").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: file is empty (0 bytes)", lp.display())
    );

    // classes.txt with fewer lines than max label + 1.
    npy::write_i64(&lp, &[3], &[0, 2, 1]).unwrap();
    fs::write(&cp, "a\nb\n").unwrap();
    let (e, m) = err_of(&d);
    assert!(matches!(
        e,
        DataError::LabelOutOfRange {
            label: 2,
            index: 1,
            num_classes: 2,
            ..
        }
    ));
    assert_eq!(
        m,
        format!(
            "{}: label 2 at index 1 is out of range: {} names only 2 classes (labels 0..=1), it needs at least 3 lines",
            lp.display(),
            cp.display()
        )
    );
    fs::write(&cp, "a\n\nc\n").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: line 2 is blank; every line up to the last must name a class (line i names label i-1)", cp.display())
    );
    fs::write(&cp, "a\nb\na\n").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: class name 'a' appears twice (lines 1 and 3)",
            cp.display()
        )
    );
    fs::write(&cp, "\n\n").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: holds no class names", cp.display())
    );
    fs::write(&cp, b"").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: file is empty (0 bytes)", cp.display())
    );
    fs::write(&cp, b"a\n\xff\xfe\n").unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: not UTF-8 text (invalid byte at offset 2)",
            cp.display()
        )
    );
    fs::write(&cp, "a\nb\nc").unwrap();
    assert_eq!(Dataset::load(&d).unwrap().num_classes(), Some(3));
}

#[test]
fn trajectory_errors() {
    let t = tempfile::tempdir().unwrap();
    let d = markers_dir(t.path(), "d", 2, 4);
    let tp = d.join("traj_shapes.npy");
    let tl = d.join("traj_labels.npy");
    let te = d.join("traj_episode.npy");
    npy::write_i64(&tl, &[3], &[0, 0, 1]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!("{}: present without traj_shapes.npy", tl.display())
    );
    npy::write_f64(&tp, &[3, 5, 3], &markers(3, 5)).unwrap();
    let (e, m) = err_of(&d);
    assert!(matches!(
        e,
        DataError::TrajMarkerCount {
            got: 5,
            expected: 4,
            ..
        }
    ));
    assert_eq!(
        m,
        format!(
            "{}: trajectory shapes have 5 markers, but {} has 4 markers per shape",
            tp.display(),
            d.join("shapes.npy").display()
        )
    );
    npy::write_f64(&tp, &[3, 4, 3], &markers(3, 4)).unwrap();
    npy::write_i64(&te, &[2], &[0, 1]).unwrap();
    let (e, m) = err_of(&d);
    assert!(matches!(e, DataError::Trajectory { .. }));
    assert_eq!(
        m,
        format!(
            "{}: has 2 entries, but traj_shapes.npy has 3 steps; lengths must match",
            te.display()
        )
    );
    npy::write_i64(&te, &[3], &[0, 1, 1]).unwrap();
    npy::write_i64(&tl, &[4], &[0, 0, 1, 1]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: has 4 entries, but traj_shapes.npy has 3 steps; lengths must match",
            tl.display()
        )
    );
    npy::write_i64(&tl, &[3], &[0, 0, 5]).unwrap();
    fs::write(d.join("classes.txt"), "a\nb\n").unwrap();
    assert!(matches!(
        err_of(&d).0,
        DataError::LabelOutOfRange {
            label: 5,
            index: 2,
            ..
        }
    ));
    assert!(err_of(&d).1.starts_with(&format!(
        "{}: label 5 at index 2 is out of range",
        tl.display()
    )));
    npy::write_i64(&tl, &[3], &[0, 0, 1]).unwrap();
    npy::write_f64(&tp, &[3, 4], &[0.0; 12]).unwrap();
    assert!(err_of(&d)
        .1
        .contains("expected a 3-d array of shape (t, q, 3)"));
    npy::write_f64(&tp, &[3, 4, 3], &markers(3, 4)).unwrap();
    npy::write_i64(&te, &[3], &[0, -1, 1]).unwrap();
    assert_eq!(
        err_of(&d).1,
        format!(
            "{}: label -1 at index 1 is negative; labels must be 0, 1, 2, ...",
            te.display()
        )
    );
    npy::write_i64(&te, &[3], &[0, 1, 1]).unwrap();
    assert!(Dataset::load(&d).is_ok());
}

fn full_markers_dataset() -> Dataset {
    let shapes: Vec<Vec<[f64; 3]>> = (0..4)
        .map(|i| {
            (0..3)
                .map(|j| [i as f64 + 0.1, j as f64 / 3.0, -1e-9 * (i * j) as f64])
                .collect()
        })
        .collect();
    Dataset {
        dir: PathBuf::new(),
        kind: ShapeKind::Markers,
        shapes: shapes.clone(),
        labels: Some(vec![1, 0, 1, 2]),
        classes: Some(vec!["a".into(), "b b".into(), "c".into()]),
        frame_names: None,
        trajectory: Some(Trajectory {
            shapes: shapes[..2].to_vec(),
            labels: Some(vec![1, 1]),
            episode: Some(vec![0, 3]),
        }),
        groups: Some(vec![7, 7, -1, 3]),
    }
}

#[test]
fn save_load_round_trip_markers() {
    let t = tempfile::tempdir().unwrap();
    let ds = full_markers_dataset();
    let out = t.path().join("saved");
    ds.save(&out).unwrap();
    assert_eq!(
        entries(&out),
        vec![
            "classes.txt",
            "groups.npy",
            "labels.npy",
            "shapes.npy",
            "traj_episode.npy",
            "traj_labels.npy",
            "traj_shapes.npy"
        ]
    );
    assert_eq!(entries(t.path()), vec!["saved"]); // no temporary folder left
    let back = Dataset::load(&out).unwrap();
    assert_eq!(
        back,
        Dataset {
            dir: out.clone(),
            ..ds.clone()
        }
    );
    assert_eq!(back.fingerprint(), ds.fingerprint());
    assert_eq!(
        npy::read_header(&out.join("shapes.npy")).unwrap().dtype,
        "<f8"
    );
    assert_eq!(
        npy::read_header(&out.join("labels.npy")).unwrap().dtype,
        "<i8"
    );
    assert_eq!(
        fs::read_to_string(out.join("classes.txt")).unwrap(),
        "a\nb b\nc\n"
    );

    // An existing empty folder is fine; a non-empty one is refused untouched.
    let empty = new_dir(t.path(), "empty");
    ds.save(&empty).unwrap();
    assert_eq!(Dataset::load(&empty).unwrap().shapes, ds.shapes);
    let err = ds.save(&out).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "{}: output folder already exists and is not empty; refusing to overwrite it",
            out.display()
        )
    );
    assert_eq!(entries(t.path()), vec!["empty", "saved"]);
}

#[test]
fn save_load_round_trip_clouds() {
    let t = tempfile::tempdir().unwrap();
    let shapes = vec![
        vec![[0.1, 0.2, 0.3]],
        vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.000000000000001]],
        vec![[7.0, 8.0, 9.0]; 5],
    ];
    let mut ds = Dataset::from_shapes(ShapeKind::Cloud, shapes);
    ds.labels = Some(vec![0, 0, 1]);
    let out = t.path().join("clouds");
    ds.save(&out).unwrap();
    assert_eq!(
        entries(&out.join("frames")),
        vec!["000000.npy", "000001.npy", "000002.npy"]
    );
    let back = Dataset::load(&out).unwrap();
    assert_eq!(back.shapes, ds.shapes);
    assert_eq!(back.labels, ds.labels);
    assert_eq!(back.kind, ShapeKind::Cloud);
    assert_eq!(back.frame_names, Some(lasesom_data::frame_file_names(3)));
    assert_eq!(back.fingerprint(), ds.fingerprint());
    assert_eq!(
        lasesom_data::frame_file_names(1_000_001)[1_000_000],
        "1000000.npy"
    );
}

#[test]
fn save_rejects_invalid_data_and_leaves_nothing() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("bad");
    let mut ds = full_markers_dataset();
    ds.shapes[2].pop();
    let err = ds.save(&out).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("{}: shape 2 has 2 markers, but shape 0 has 3; ordered markers must all have the same count", out.join("shapes.npy").display())
    );
    let mut ds = full_markers_dataset();
    ds.labels = Some(vec![0, 1, 3, 0]);
    assert!(matches!(
        ds.save(&out).unwrap_err(),
        DataError::LabelOutOfRange {
            label: 3,
            index: 2,
            ..
        }
    ));
    let mut ds = full_markers_dataset();
    ds.shapes[1][1][2] = f64::NAN;
    assert_eq!(
        ds.save(&out).unwrap_err().to_string(),
        format!(
            "{}: non-finite value NaN at index [1, 1, 2]",
            out.join("shapes.npy").display()
        )
    );
    let mut ds = full_markers_dataset();
    ds.trajectory.as_mut().unwrap().episode = Some(vec![0]);
    assert!(matches!(
        ds.save(&out).unwrap_err(),
        DataError::Trajectory { .. }
    ));
    let ds = Dataset::from_shapes(ShapeKind::Cloud, vec![]);
    assert!(matches!(
        ds.save(&out).unwrap_err(),
        DataError::NoShapes { .. }
    ));
    let ds = Dataset::from_shapes(ShapeKind::Cloud, vec![vec![[0.0; 3]], vec![]]);
    assert!(matches!(
        ds.save(&out).unwrap_err(),
        DataError::NoPoints { shape_index: 1, .. }
    ));
    assert!(entries(t.path()).is_empty());

    // Output path is a file; parent missing.
    let file = t.path().join("file");
    fs::write(&file, "x").unwrap();
    let ds = full_markers_dataset();
    assert_eq!(
        ds.save(&file).unwrap_err().to_string(),
        format!("{}: is a file, expected a folder", file.display())
    );
    let deep = t.path().join("no/such/parent/ds");
    assert_eq!(
        ds.save(&deep).unwrap_err().to_string(),
        format!(
            "{}: does not exist",
            t.path().join("no/such/parent").display()
        )
    );
    assert_eq!(entries(t.path()), vec!["file"]);
}

#[test]
fn atomic_write_replaces_and_leaves_no_temp_file_on_error() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("out.bin");
    write_atomic(&p, b"first").unwrap();
    write_atomic(&p, b"second").unwrap();
    assert_eq!(fs::read(&p).unwrap(), b"second");
    assert_eq!(entries(t.path()), vec!["out.bin"]);
    // The target is a non-empty folder: refused before anything is written.
    let d = new_dir(t.path(), "taken");
    fs::write(d.join("keep"), "k").unwrap();
    let err = write_atomic(&d, b"x").unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("{}: is a folder, expected a file", d.display())
    );
    // Failing after the temporary file exists and holds data: it is removed
    // and the previous content stays.
    let err = write_atomic_with(&p, |w| {
        w.write_all(&[7u8; 100_000])?;
        Err(std::io::Error::other("disk on fire"))
    })
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("{}: cannot write: disk on fire", p.display())
    );
    assert_eq!(fs::read(&p).unwrap(), b"second");
    write_atomic_with(&p, |w| w.write_all(b"third")).unwrap();
    assert_eq!(fs::read(&p).unwrap(), b"third");
    // A missing parent folder.
    let err = npy::write_f64(&t.path().join("missing/a.npy"), &[1], &[1.0]).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("{}: does not exist", t.path().join("missing").display())
    );
    assert_eq!(entries(t.path()), vec!["out.bin", "taken"]);
    assert_eq!(entries(&d), vec!["keep"]);
}

#[test]
fn fingerprint_is_stable_and_sensitive() {
    let shapes = vec![
        vec![[0.0, 0.0, 0.0], [1.0, 0.5, -0.25]],
        vec![[0.1, 0.2, 0.3], [4.0, 5.0, 6.0]],
    ];
    let mut ds = Dataset::from_shapes(ShapeKind::Markers, shapes);
    ds.labels = Some(vec![1, 0]);
    // Computed independently with Python's hashlib from the byte layout
    // documented on `Dataset::fingerprint`.
    assert_eq!(
        ds.fingerprint(),
        "2375ea74e177d6b63d03907c82d7bf798ba9f0b57f00a53298145f2d1563518e"
    );
    let base = ds.fingerprint();
    let mut other = ds.clone();
    other.classes = Some(vec!["x".into(), "y".into()]);
    other.dir = PathBuf::from("/elsewhere");
    assert_eq!(other.fingerprint(), base, "names and folder are not hashed");
    other.labels = Some(vec![0, 1]);
    assert_ne!(other.fingerprint(), base);
    let mut other = ds.clone();
    other.labels = None;
    assert_ne!(other.fingerprint(), base);
    let mut other = ds.clone();
    other.shapes[1][1][2] = 6.000000000000001;
    assert_ne!(other.fingerprint(), base);
    let mut other = ds.clone();
    other.kind = ShapeKind::Cloud;
    assert_ne!(other.fingerprint(), base);
}

/// `groups.npy`: int32 and int64 load (negative ids too), a wrong length or
/// rank is an error naming the file, absence is `None`.
#[test]
fn groups_load_and_validate() {
    let t = tempfile::tempdir().unwrap();
    let d = markers_dir(t.path(), "g", 3, 2);
    assert_eq!(Dataset::load(&d).unwrap().groups, None);
    let gp = d.join("groups.npy");
    let g32: Vec<u8> = [5i32, -2, 5].iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut bytes = npy::encode_i64(Path::new("x"), &[3], &[0; 3]).unwrap();
    bytes.truncate(bytes.len() - 24);
    replace_bytes(&mut bytes, b"<i8", b"<i4");
    bytes.extend_from_slice(&g32);
    fs::write(&gp, bytes).unwrap();
    assert_eq!(Dataset::load(&d).unwrap().groups, Some(vec![5, -2, 5]));
    npy::write_i64(&gp, &[3], &[0, 1, 1]).unwrap();
    assert_eq!(Dataset::load(&d).unwrap().groups, Some(vec![0, 1, 1]));

    npy::write_i64(&gp, &[4], &[0, 1, 1, 2]).unwrap();
    let (e, m) = err_of(&d);
    assert!(matches!(
        e,
        DataError::GroupCount {
            groups: 4,
            shapes: 3,
            ..
        }
    ));
    assert_eq!(e.path(), gp.as_path());
    assert_eq!(
        m,
        format!(
            "{}: has 4 group ids, but {} has 3 shapes; there must be one group id per shape",
            gp.display(),
            d.join("shapes.npy").display()
        )
    );
    npy::write_i64(&gp, &[3, 1], &[0, 1, 1]).unwrap();
    let (e, _) = err_of(&d);
    assert!(matches!(
        e,
        DataError::WrongRank {
            expected_rank: 1,
            ..
        }
    ));
    assert_eq!(e.path(), gp.as_path());
    npy::write_f64(&gp, &[3], &[0.0, 1.0, 1.0]).unwrap();
    let (e, _) = err_of(&d);
    assert_eq!(e.path(), gp.as_path());

    // Saving refuses a data set whose groups do not match, and writes nothing.
    let mut ds = Dataset::load(&markers_dir(t.path(), "h", 3, 2)).unwrap();
    ds.groups = Some(vec![1, 2]);
    let out = t.path().join("out");
    assert!(matches!(
        ds.save(&out).unwrap_err(),
        DataError::GroupCount {
            groups: 2,
            shapes: 3,
            ..
        }
    ));
    assert!(!out.exists());
}
