//! `.npy` / `.npz` reading and writing: values, fixtures and every rejection.

use std::path::{Path, PathBuf};

use lasesom_data::npy::{self, ArrayF64};
use lasesom_data::DataError;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors");

fn fixture(name: &str) -> PathBuf {
    Path::new(FIXTURES).join(name)
}

/// A hand-made `.npy` file: version-1.0 preamble, header text, raw data.
fn npy_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.to_string();
    let unpadded = 10 + h.len() + 1;
    h.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(data);
    out
}

fn dict(descr: &str, fortran: bool, shape: &str) -> String {
    format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    )
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn f64s(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[test]
fn fixture_fps_cloud_matches_numpy_values() {
    let a = npy::read_f64(&fixture("fps_cloud.npy")).unwrap();
    assert_eq!(a.shape, vec![20000, 3]);
    // Values printed once by numpy (float64, exact repr).
    assert_eq!(
        &a.data[..3],
        &[0.6369616873214543, 0.2697867137638703, 0.04097352393619469]
    );
    assert_eq!(a.get(&[19999, 0]), Some(0.6072999831033407));
    assert_eq!(a.get(&[19999, 1]), Some(0.16964026394914988));
    assert_eq!(a.get(&[19999, 2]), Some(0.03827289588641236));
    let sum: f64 = a.data.iter().sum();
    assert!((sum - 30045.235663927633).abs() < 1e-8, "{sum}");
    let (shape, idx) = npy::read_i64(&fixture("fps_ref_indices.npy")).unwrap();
    assert_eq!(shape, vec![512]);
    assert_eq!(&idx[..5], &[0, 1141, 17856, 18144, 14582]);
}

#[test]
fn fixture_npz_members() {
    let p = fixture("chamfer_fixture.npz");
    let names = npy::npz_names(&p).unwrap();
    assert_eq!(names, vec!["a", "b", "value", "value_f32_torch"]);
    let a = npy::read_npz_f64(&p, "a").unwrap();
    assert_eq!(a.shape, vec![512, 3]);
    assert_eq!(
        &a.data[..3],
        &[0.2616121342493164, 0.2984911434141233, 0.8142257405942803]
    );
    let v = npy::read_npz_f64(&p, "value.npy").unwrap();
    assert_eq!(v.shape, Vec::<usize>::new());
    assert_eq!(v.scalar(), Some(6.143397588650215));
    let err = npy::read_npz_f64(&p, "nope").unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("chamfer_fixture.npz")
            && msg.contains("no array named 'nope'")
            && msg.contains("a, b, value"),
        "{msg}"
    );
}

#[test]
fn npz_member_errors_name_archive_and_member() {
    // `value` is float; reading it as integers names the member.
    let err = npy::read_npz_i64(&fixture("chamfer_fixture.npz"), "value").unwrap_err();
    assert!(
        err.to_string()
            .contains("chamfer_fixture.npz:value.npy: unsupported dtype '<f8' (float64)"),
        "{err}"
    );
    let t = tempfile::tempdir().unwrap();
    let p = write(t.path(), "bad.npz", b"not a zip at all");
    let err = npy::read_npz_f64(&p, "a").unwrap_err();
    assert!(matches!(err, DataError::Npz { .. }));
    assert!(
        err.to_string()
            .contains("bad.npz: not a readable .npz (zip) archive"),
        "{err}"
    );
}

#[test]
fn round_trip_f64_f32_i64() {
    let t = tempfile::tempdir().unwrap();
    let vals: Vec<f64> = (0..24)
        .map(|i| (i as f64 - 7.5) * 0.1 + 1e-13 * i as f64)
        .collect();
    let p = t.path().join("a.npy");
    npy::write_f64(&p, &[2, 4, 3], &vals).unwrap();
    let a = npy::read_f64(&p).unwrap();
    assert_eq!(
        a,
        ArrayF64 {
            shape: vec![2, 4, 3],
            data: vals.clone()
        }
    );
    assert_eq!(a.get(&[1, 3, 2]), Some(vals[23]));
    assert_eq!(a.get(&[2, 0, 0]), None);
    assert_eq!(std::fs::read(&p).unwrap().len() % 16, 0); // 64-byte header + 24·8 bytes

    let f: Vec<f32> = vals.iter().map(|&v| v as f32).collect();
    let p = t.path().join("b.npy");
    npy::write_f32(&p, &[24], &f).unwrap();
    let b = npy::read_f64(&p).unwrap();
    assert_eq!(b.shape, vec![24]);
    assert_eq!(b.data, f.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());

    let ints = vec![i64::MIN, -1, 0, 1, i64::MAX, 42];
    let p = t.path().join("c.npy");
    npy::write_i64(&p, &[3, 2], &ints).unwrap();
    assert_eq!(npy::read_i64(&p).unwrap(), (vec![3, 2], ints));

    // 0-d and empty arrays.
    let p = t.path().join("d.npy");
    npy::write_f64(&p, &[], &[3.25]).unwrap();
    assert_eq!(npy::read_f64(&p).unwrap().scalar(), Some(3.25));
    npy::write_f64(&p, &[0, 3], &[]).unwrap();
    assert_eq!(
        npy::read_f64(&p).unwrap(),
        ArrayF64 {
            shape: vec![0, 3],
            data: vec![]
        }
    );
}

#[test]
fn writer_checks_length() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("a.npy");
    let err = npy::write_f64(&p, &[2, 3], &[1.0; 5]).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "{}: cannot write: shape (2, 3) needs 6 values, got 5",
            p.display()
        )
    );
    assert!(!p.exists());
}

#[test]
fn reads_other_integer_types_and_big_endian() {
    let t = tempfile::tempdir().unwrap();
    let p = write(
        t.path(),
        "i4.npy",
        &npy_bytes(
            &dict("<i4", false, "(3,)"),
            &[1, 0, 0, 0, 255, 255, 255, 255, 7, 0, 0, 0],
        ),
    );
    assert_eq!(npy::read_i64(&p).unwrap(), (vec![3], vec![1, -1, 7]));
    let p = write(
        t.path(),
        "u1.npy",
        &npy_bytes(&dict("|u1", false, "(2,)"), &[200, 3]),
    );
    assert_eq!(npy::read_i64(&p).unwrap(), (vec![2], vec![200, 3]));
    let p = write(
        t.path(),
        "u2be.npy",
        &npy_bytes(&dict(">u2", false, "(1,)"), &[1, 2]),
    );
    assert_eq!(npy::read_i64(&p).unwrap(), (vec![1], vec![258]));
    let be: Vec<u8> = [1.5f64, -2.0]
        .iter()
        .flat_map(|x| x.to_be_bytes())
        .collect();
    let p = write(
        t.path(),
        "f8be.npy",
        &npy_bytes(&dict(">f8", false, "(2,)"), &be),
    );
    assert_eq!(npy::read_f64(&p).unwrap().data, vec![1.5, -2.0]);
    let be: Vec<u8> = [0.25f32].iter().flat_map(|x| x.to_be_bytes()).collect();
    let p = write(
        t.path(),
        "f4be.npy",
        &npy_bytes(&dict(">f4", false, "(1, 1)"), &be),
    );
    assert_eq!(npy::read_f64(&p).unwrap().data, vec![0.25]);
    // Python-2 style header with long suffixes and double quotes.
    let p = write(
        t.path(),
        "py2.npy",
        &npy_bytes(
            "{\"descr\": \"<f8\", \"fortran_order\": False, \"shape\": (1L, 2L)}",
            &f64s(&[1.0, 2.0]),
        ),
    );
    assert_eq!(npy::read_f64(&p).unwrap().shape, vec![1, 2]);
}

#[test]
fn fortran_order_is_converted() {
    // a = [[0, 1, 2], [3, 4, 5]] stored column-major: 0 3 1 4 2 5.
    let t = tempfile::tempdir().unwrap();
    let p = write(
        t.path(),
        "f.npy",
        &npy_bytes(
            &dict("<f8", true, "(2, 3)"),
            &f64s(&[0.0, 3.0, 1.0, 4.0, 2.0, 5.0]),
        ),
    );
    let a = npy::read_f64(&p).unwrap();
    assert_eq!(a.shape, vec![2, 3]);
    assert_eq!(a.data, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    let p = write(
        t.path(),
        "fi.npy",
        &npy_bytes(
            &dict("<i8", true, "(2, 2)"),
            &[1i64, 3, 2, 4]
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect::<Vec<_>>(),
        ),
    );
    assert_eq!(npy::read_i64(&p).unwrap(), (vec![2, 2], vec![1, 2, 3, 4]));
}

#[test]
fn rejects_non_float_dtypes_by_name() {
    let t = tempfile::tempdir().unwrap();
    let cases = [
        ("<i4", "int32", 4),
        ("|b1", "bool", 1),
        ("<c16", "complex128", 16),
        ("<f2", "float16", 2),
        ("<U3", "unicode string", 12),
    ];
    for (descr, word, size) in cases {
        let p = write(
            t.path(),
            "x.npy",
            &npy_bytes(&dict(descr, false, "(2,)"), &vec![0u8; 2 * size]),
        );
        let err = npy::read_f64(&p).unwrap_err();
        assert!(
            matches!(err, DataError::UnsupportedDtype { .. }),
            "{descr}: {err:?}"
        );
        assert_eq!(
            err.to_string(),
            format!("{}: unsupported dtype '{descr}' ({word}); expected a float array (float32 or float64)", p.display())
        );
    }
    let p = write(
        t.path(),
        "s.npy",
        &npy_bytes(
            "{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,), }",
            &[0u8; 8],
        ),
    );
    assert!(npy::read_f64(&p)
        .unwrap_err()
        .to_string()
        .contains("'[...]' (structured record)"));
}

#[test]
fn integer_reader_rejects_floats_and_uint64() {
    let t = tempfile::tempdir().unwrap();
    let p = write(
        t.path(),
        "l.npy",
        &npy_bytes(&dict("<f8", false, "(1,)"), &f64s(&[1.0])),
    );
    let msg = npy::read_i64(&p).unwrap_err().to_string();
    assert!(
        msg.contains("l.npy: unsupported dtype '<f8' (float64); expected an integer array"),
        "{msg}"
    );
    let p = write(
        t.path(),
        "u8.npy",
        &npy_bytes(&dict("<u8", false, "(1,)"), &[0u8; 8]),
    );
    assert!(npy::read_i64(&p)
        .unwrap_err()
        .to_string()
        .contains("'<u8' (uint64)"));
}

#[test]
fn rejects_nan_and_inf_with_first_index() {
    let t = tempfile::tempdir().unwrap();
    let mut v = vec![0.0; 12];
    v[7] = f64::INFINITY;
    v[9] = f64::NAN;
    let p = t.path().join("n.npy");
    npy::write_f64(&p, &[2, 2, 3], &v).unwrap();
    let err = npy::read_f64(&p).unwrap_err();
    match &err {
        DataError::NonFinite { index, value, .. } => {
            assert_eq!(index, &vec![1, 0, 1]);
            assert_eq!(*value, f64::INFINITY);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        err.to_string(),
        format!("{}: non-finite value inf at index [1, 0, 1]", p.display())
    );
    let f = [0.0f32, f32::NAN, 1.0];
    npy::write_f32(&p, &[3], &f).unwrap();
    assert_eq!(
        npy::read_f64(&p).unwrap_err().to_string(),
        format!("{}: non-finite value NaN at index [1]", p.display())
    );
    // In a Fortran-ordered file the index is still the C-order multi-index:
    // element (0, 1) of [[0, NaN], [1, 2]] is stored third.
    let p = write(
        t.path(),
        "fn.npy",
        &npy_bytes(
            &dict("<f8", true, "(2, 2)"),
            &f64s(&[0.0, 1.0, f64::NAN, 2.0]),
        ),
    );
    assert!(npy::read_f64(&p)
        .unwrap_err()
        .to_string()
        .ends_with("non-finite value NaN at index [0, 1]"));
}

#[test]
fn truncated_and_trailing_data() {
    let t = tempfile::tempdir().unwrap();
    let p = write(
        t.path(),
        "t.npy",
        &npy_bytes(&dict("<f8", false, "(4, 3)"), &f64s(&[1.0; 11])),
    );
    let err = npy::read_f64(&p).unwrap_err();
    assert!(
        matches!(
            err,
            DataError::Truncated {
                expected: 96,
                found: 88,
                ..
            }
        ),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        format!("{}: truncated data: header announces shape (4, 3) of <f8 = 96 bytes, but only 88 bytes follow the header", p.display())
    );
    let p = write(
        t.path(),
        "x.npy",
        &npy_bytes(&dict("<f8", false, "(1,)"), &f64s(&[1.0, 2.0])),
    );
    assert_eq!(
        npy::read_f64(&p).unwrap_err().to_string(),
        format!(
            "{}: 8 unexpected bytes after the data of shape (1,) (corrupt file?)",
            p.display()
        )
    );
    // A huge announced shape must not allocate: it is just truncated.
    let p = write(
        t.path(),
        "h.npy",
        &npy_bytes(&dict("<f8", false, "(1000000000000, 3)"), &[]),
    );
    assert!(matches!(
        npy::read_f64(&p).unwrap_err(),
        DataError::Truncated { .. }
    ));
    let p = write(
        t.path(),
        "o.npy",
        &npy_bytes(&dict("<f8", false, "(18446744073709551615, 3)"), &[]),
    );
    assert!(npy::read_f64(&p)
        .unwrap_err()
        .to_string()
        .contains("is too large"));
}

#[test]
fn wrong_magic_broken_header_empty_missing() {
    let t = tempfile::tempdir().unwrap();
    let p = write(t.path(), "m.npy", b"PK\x03\x04 this is a zip");
    let err = npy::read_f64(&p).unwrap_err();
    assert!(matches!(err, DataError::BadMagic { .. }));
    assert_eq!(
        err.to_string(),
        format!(
            "{}: not a .npy file (wrong magic bytes: expected \\x93NUMPY, found PK\\x03\\x04 t)",
            p.display()
        )
    );

    let p = write(t.path(), "e.npy", b"");
    assert_eq!(
        npy::read_f64(&p).unwrap_err().to_string(),
        format!("{}: file is empty (0 bytes)", p.display())
    );

    let missing = t.path().join("missing.npy");
    assert_eq!(
        npy::read_f64(&missing).unwrap_err().to_string(),
        format!("{}: does not exist", missing.display())
    );
    assert!(matches!(
        npy::read_f64(t.path()).unwrap_err(),
        DataError::NotAFile { .. }
    ));

    let broken: Vec<(Vec<u8>, &str)> = vec![
        (b"\x93NUMPY\x01".to_vec(), "inside the preamble"),
        (
            b"\x93NUMPY\x09\x00\x10\x00".to_vec(),
            "unsupported format version 9.0",
        ),
        (
            b"\x93NUMPY\x01\x00\xff\x00{'descr'".to_vec(),
            "header length 255 runs past the end of the file",
        ),
        (
            npy_bytes("{'descr': '<f8', 'fortran_order': False}", &[]),
            "missing key 'shape'",
        ),
        (
            npy_bytes("{'descr': '<f8', 'shape': (1,)}", &[]),
            "missing key 'fortran_order'",
        ),
        (
            npy_bytes("{'fortran_order': False, 'shape': (1,)}", &[]),
            "missing key 'descr'",
        ),
        (
            npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (1,", &[]),
            "unexpected end",
        ),
        (
            npy_bytes(
                "{'descr': '<f8', 'fortran_order': Nope, 'shape': (1,)}",
                &[],
            ),
            "unexpected character",
        ),
        (
            npy_bytes("{'descr': '<f8', 'fortran_order': 0, 'shape': (1,)}", &[]),
            "'fortran_order' is not True or False",
        ),
        (
            npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': ('a',)}",
                &[],
            ),
            "'shape' holds a non-integer",
        ),
        (
            npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': 3}", &[]),
            "'shape' is not a tuple",
        ),
        (
            npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'x': 1}",
                &[],
            ),
            "unexpected key 'x'",
        ),
        (
            npy_bytes("('descr', '<f8')", &[]),
            "header is not a dictionary",
        ),
        (
            npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (1,)} junk",
                &[],
            ),
            "unexpected text after the header",
        ),
        (
            npy_bytes(
                "{'descr': '<f8, 'fortran_order': False, 'shape': (1,)}",
                &[],
            ),
            "expected ',' or a closing bracket at byte 17",
        ),
        (
            npy_bytes(
                "{'descr' '<f8', 'fortran_order': False, 'shape': (1,)}",
                &[],
            ),
            "expected ':' at byte 9",
        ),
        (
            npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999999999999999,)}",
                &[],
            ),
            "integer too large",
        ),
        (
            npy_bytes(&format!("{}1{}", "(".repeat(40), ")".repeat(40)), &[]),
            "nesting too deep",
        ),
    ];
    for (bytes, needle) in broken {
        let p = write(t.path(), "b.npy", &bytes);
        let err = npy::read_f64(&p).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, DataError::BadHeader { .. }),
            "{needle}: {err:?}"
        );
        assert!(
            msg.starts_with(&format!("{}: broken .npy header: ", p.display())),
            "{msg}"
        );
        assert!(msg.contains(needle), "expected '{needle}' in '{msg}'");
    }
}

#[test]
fn parser_never_panics_on_prefixes_and_bit_flips() {
    // Every prefix and every single-byte corruption of a valid file is either
    // read or rejected with an error, never a panic.
    let good =
        npy::encode_f64(Path::new("g.npy"), &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
    for n in 0..good.len() {
        let _ = npy::parse_f64(&good[..n], Path::new("g.npy")).unwrap_err();
        let _ = npy::parse_i64(&good[..n], Path::new("g.npy"));
    }
    for i in 0..good.len() {
        for b in [0u8, b'(', b'\'', b'9', 0xff] {
            let mut bad = good.clone();
            bad[i] = b;
            let _ = npy::parse_f64(&bad, Path::new("g.npy"));
            let _ = npy::parse_i64(&bad, Path::new("g.npy"));
        }
    }
}

#[test]
fn header_inspection() {
    let h = npy::read_header(&fixture("fps_cloud.npy")).unwrap();
    assert_eq!(h.dtype, "<f8");
    assert_eq!(h.shape, vec![20000, 3]);
    assert!(!h.fortran_order);
    assert_eq!(h.data_offset, 128);
}

/// numpy reads what we write and we read what numpy writes (Fortran order,
/// big-endian, float32 included). Needs Python with numpy (see
/// `lasesom_testutil::python_with`: skipped outside CI without it, fails in CI).
#[test]
fn numpy_interoperability() {
    let Some(python) = lasesom_testutil::python_with("numpy_interoperability", &["numpy"]) else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    npy::write_f64(
        &d.join("a.npy"),
        &[2, 3],
        &[0.1, 0.2, 0.3, -1e300, 5e-324, 6.0],
    )
    .unwrap();
    npy::write_f32(&d.join("b.npy"), &[3], &[0.1, 1.5, -2.25]).unwrap();
    npy::write_i64(&d.join("c.npy"), &[2, 1], &[-5, i64::MAX]).unwrap();
    let script = r#"
import sys, numpy as np
d = sys.argv[1]
a = np.load(d + '/a.npy'); b = np.load(d + '/b.npy'); c = np.load(d + '/c.npy')
assert a.dtype == np.float64 and a.shape == (2, 3), (a.dtype, a.shape)
assert a.tolist() == [[0.1, 0.2, 0.3], [-1e300, 5e-324, 6.0]], a
assert b.dtype == np.float32 and b.tolist() == [np.float32(0.1).item(), 1.5, -2.25], b
assert c.dtype == np.int64 and c.tolist() == [[-5], [2**63 - 1]], c
x = np.arange(24, dtype=np.float64).reshape(2, 3, 4) / 7
np.save(d + '/fort.npy', np.asfortranarray(x))
np.save(d + '/be.npy', x.astype('>f4'))
np.save(d + '/i32.npy', np.array([3, -1, 2], dtype=np.int32))
print('ok')
"#;
    let stdout = lasesom_testutil::run_python(
        &python,
        [std::ffi::OsStr::new("-c"), script.as_ref(), d.as_os_str()],
    );
    assert_eq!(stdout.trim(), "ok");
    let expect: Vec<f64> = (0..24).map(|i| f64::from(i) / 7.0).collect();
    let f = npy::read_f64(&d.join("fort.npy")).unwrap();
    assert!(npy::read_header(&d.join("fort.npy")).unwrap().fortran_order);
    assert_eq!(f.shape, vec![2, 3, 4]);
    assert_eq!(f.data, expect);
    let be = npy::read_f64(&d.join("be.npy")).unwrap();
    assert_eq!(
        be.data,
        expect
            .iter()
            .map(|&v| f64::from(v as f32))
            .collect::<Vec<_>>()
    );
    assert_eq!(
        npy::read_i64(&d.join("i32.npy")).unwrap(),
        (vec![3], vec![3, -1, 2])
    );
}
