//! PCD v0.7 reader: values of hand-built ASCII and binary files (fields in any
//! order, extra fields, F4/F8, NaN points), writer round trips, `frames/*.pcd`
//! data sets, and the error of every malformed-file class.

use std::path::Path;

use lasesom_core::ShapeKind;
use lasesom_data::{npy, pcd, DataError, Dataset};

fn header(fields: &str, sizes: &str, types: &str, counts: &str, n: usize, data: &str) -> Vec<u8> {
    format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {sizes}\n\
         TYPE {types}\nCOUNT {counts}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
    .into_bytes()
}

fn parse(b: &[u8]) -> Result<Vec<[f64; 3]>, DataError> {
    pcd::parse_pcd(b, Path::new("c.pcd"))
}

#[test]
fn ascii_with_reordered_and_extra_fields() {
    let mut b = header(
        "rgb z normal x y",
        "4 8 4 4 4",
        "U F F F F",
        "1 1 3 1 1",
        3,
        "ascii",
    );
    b.extend_from_slice(b"255 3 0 0 1 1 2\n7 -6.5 1 0 0 4 5\r\n0 nan 0 0 0 nan nan\n");
    assert_eq!(
        parse(&b).unwrap(),
        vec![[1.0, 2.0, 3.0], [4.0, 5.0, -6.5]],
        "NaN point dropped, fields reordered to x y z"
    );
}

#[test]
fn binary_f4_and_f8_with_padding_fields() {
    // x as F4, y, z as F8, an I2 field between them and a U1 count-2 field last
    let mut b = header(
        "x intensity y z label",
        "4 2 8 8 1",
        "F I F F U",
        "1 1 1 1 2",
        2,
        "binary",
    );
    for (x, i, y, z) in [(0.25f32, -3i16, 1.5f64, -2.0f64), (f32::NAN, 1, 0.0, 0.0)] {
        b.extend_from_slice(&x.to_le_bytes());
        b.extend_from_slice(&i.to_le_bytes());
        b.extend_from_slice(&y.to_le_bytes());
        b.extend_from_slice(&z.to_le_bytes());
        b.extend_from_slice(&[9, 9]);
    }
    assert_eq!(parse(&b).unwrap(), vec![[0.25, 1.5, -2.0]]);
}

#[test]
fn writers_round_trip_exactly() {
    let pts = vec![[0.1, -2.5e-7, 3.0], [1.0 / 3.0, 1e10, -0.0]];
    let dir = tempfile::tempdir().unwrap();
    for (name, w) in [
        (
            "a.pcd",
            pcd::write_pcd_ascii as fn(&Path, &[[f64; 3]]) -> Result<(), DataError>,
        ),
        ("b.pcd", pcd::write_pcd_binary),
    ] {
        let p = dir.path().join(name);
        w(&p, &pts).unwrap();
        assert_eq!(pcd::read_pcd(&p).unwrap(), pts, "{name}");
    }
}

#[test]
fn organised_cloud_without_count_line() {
    let b = b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 2\nPOINTS 4\nDATA ascii\n\
0 0 0\n1 0 0\nnan nan nan\n1 1 0\n";
    assert_eq!(
        parse(b).unwrap(),
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]
    );
}

/// Every malformed class gives its own message.
#[test]
fn malformed_files_are_named_and_explained() {
    let ok_ascii = |body: &str| {
        let mut b = header("x y z", "4 4 4", "F F F", "1 1 1", 2, "ascii");
        b.extend_from_slice(body.as_bytes());
        b
    };
    let mut bin_short = header("x y z", "4 4 4", "F F F", "1 1 1", 3, "binary");
    bin_short.extend_from_slice(&[0u8; 20]);
    let mut bin_long = header("x y z", "4 4 4", "F F F", "1 1 1", 1, "binary");
    bin_long.extend_from_slice(&[0u8; 13]);
    let mut inf = header("x y z", "8 8 8", "F F F", "1 1 1", 1, "binary");
    for v in [0.0f64, f64::INFINITY, 0.0] {
        inf.extend_from_slice(&v.to_le_bytes());
    }
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (Vec::new(), "file is empty"),
        (b"VERSION 0.7\nFIELDS x y z\n".to_vec(), "header has no DATA line"),
        (b"VERSION 0.6\nDATA ascii\n".to_vec(), "unsupported PCD: VERSION '0.6'"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 0\nDATA ascii\n".to_vec(), "no VERSION line"),
        (header("x y z", "4 4 4", "F F F", "1 1 1", 1, "binary_compressed"), "binary_compressed"),
        (header("x y", "4 4", "F F", "1 1", 1, "ascii"), "no field 'z' (FIELDS: x y)"),
        (header("x y z", "4 4", "F F F", "1 1 1", 1, "ascii"), "SIZE has 2 entries but FIELDS names 3"),
        (header("x y z", "4 4 4", "U F F", "1 1 1", 1, "ascii"), "field 'x' must be TYPE F"),
        (header("x y z", "2 4 4", "F F F", "1 1 1", 1, "ascii"), "field 'x': SIZE 2 is not valid for TYPE F"),
        (header("x y z", "4 4 4", "F F F", "1 2 1", 1, "ascii"), "field 'y' must be TYPE F"),
        (header("x y z", "4 4 4", "F F Q", "1 1 1", 1, "ascii"), "TYPE 'Q'"),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 3\nHEIGHT 2\nPOINTS 5\nDATA ascii\n".to_vec(), "POINTS 5 is not WIDTH 3 × HEIGHT 2"),
        (b"VERSION 0.7\nWIDTH x\nDATA ascii\n".to_vec(), "WIDTH on line 2: 'x' is not a non-negative integer"),
        (b"VERSION 0.7\nCOLOUR red\nDATA ascii\n".to_vec(), "unknown header keyword 'COLOUR' on line 2"),
        (b"VERSION 0.7\nVERSION 0.7\nDATA ascii\n".to_vec(), "VERSION appears twice"),
        (ok_ascii("0 0 0\n"), "truncated PCD data: header announces 2 points but the data ends in point 1"),
        (ok_ascii("0 0 0\n1 1\n"), "point 1: 2 values on its line, the fields need 3"),
        (ok_ascii("0 0 0\n1 a 1\n"), "point 1: field 'y' is not a number: 'a'"),
        (ok_ascii("0 0 0\n1 1 1\n2 2 2\n"), "data continue after the 2 points announced"),
        (bin_short, "truncated PCD data: header announces 3 points of 12 bytes (36 bytes) but the data has 20 bytes"),
        (bin_long, "1 bytes after the last of the 1 points announced"),
        (inf, "non-finite value inf at index [0, 1]"),
    ];
    for (bytes, needle) in cases {
        let e = parse(&bytes).unwrap_err().to_string();
        assert!(e.starts_with("c.pcd: "), "names the file: {e}");
        assert!(e.contains(needle), "expected {needle:?} in {e:?}");
    }
}

#[test]
fn frames_folder_of_pcd_files_loads_in_natural_order() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("frames");
    std::fs::create_dir_all(&f).unwrap();
    pcd::write_pcd_binary(&f.join("frame10.pcd"), &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]).unwrap();
    pcd::write_pcd_ascii(&f.join("frame2.pcd"), &[[2.0, 0.0, 0.0]]).unwrap();
    let ds = Dataset::load(dir.path()).unwrap();
    assert_eq!(ds.kind, ShapeKind::Cloud);
    assert_eq!(
        ds.frame_names.as_deref(),
        Some(&["frame2.pcd".to_string(), "frame10.pcd".to_string()][..])
    );
    assert_eq!(ds.shapes[0], vec![[2.0, 0.0, 0.0]]);
    assert_eq!(ds.shapes[1][1], [0.0, 1.0, 0.0]);
    // mixing formats is refused, naming both
    npy::write_f64(&f.join("frame3.npy"), &[1, 3], &[0.0, 0.0, 0.0]).unwrap();
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("frames") && e.contains("mixes 1 .npy and 2 .pcd frames"),
        "{e}"
    );
    // a frame that is all NaN has no points left
    std::fs::remove_file(f.join("frame3.npy")).unwrap();
    std::fs::write(
        f.join("frame4.pcd"),
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\nnan nan nan\n",
    )
    .unwrap();
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("frame4.pcd") && e.contains("zero points"), "{e}");
}
