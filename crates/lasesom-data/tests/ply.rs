//! PLY reading and writing: round trips, skipped properties and elements, and
//! every rejection.

use std::path::{Path, PathBuf};

use lasesom_data::{ply, DataError};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn pts() -> Vec<[f64; 3]> {
    vec![
        [0.0, 0.0, 0.0],
        [1.5, -2.25, 3.0],
        [0.1, 0.2, 0.3],
        [1e-7, 123456.789, -0.0],
    ]
}

#[test]
fn binary_and_ascii_writers_round_trip_exactly() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("b.ply");
    ply::write_ply_binary(&p, &pts()).unwrap();
    assert_eq!(ply::read_ply(&p).unwrap(), pts());
    let bytes = std::fs::read(&p).unwrap();
    assert!(bytes.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    let p = t.path().join("a.ply");
    ply::write_ply_ascii(&p, &pts()).unwrap();
    assert_eq!(ply::read_ply(&p).unwrap(), pts());
    // Zero vertices is a valid PLY file (the data-set loader rejects it).
    ply::write_ply_binary(&p, &[]).unwrap();
    assert_eq!(ply::read_ply(&p).unwrap(), Vec::<[f64; 3]>::new());
}

const ASCII_RICH: &str = "ply\r\nformat ascii 1.0\r\ncomment made by hand\r\nobj_info test\r\n\
element camera 1\r\nproperty list uchar float params\r\nproperty int id\r\n\
element vertex 3\r\nproperty float nx\r\nproperty float y\r\nproperty uchar red\r\nproperty double x\r\n\
property list uchar int tags\r\nproperty float z\r\nproperty float ny\r\n\
element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
3 0.5 0.25 0.125 7\r\n\
0 1 255 2 2 0 3 1e-1 9\r\n\
0 4 0 5 2 1 2 6 9\r\n\
0 7 10 8.5 1 5 -9 9\r\n\
3 0 1 2\r\n";

#[test]
fn ascii_with_extra_properties_lists_and_other_elements() {
    let t = tempfile::tempdir().unwrap();
    let p = write(t.path(), "rich.ply", ASCII_RICH.as_bytes());
    assert_eq!(
        ply::read_ply(&p).unwrap(),
        vec![[2.0, 1.0, 0.1], [5.0, 4.0, 6.0], [8.5, 7.0, -9.0]]
    );
}

/// The same content as binary little endian, with a face element after the
/// vertices and a camera element with a list before them.
fn binary_rich(truncate_vertices: bool) -> Vec<u8> {
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement camera 2\nproperty list uchar float params\n\
property short id\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
property float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\n\
property uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        .to_vec();
    // camera 0: 2 params, id; camera 1: 0 params, id.
    b.push(2);
    b.extend_from_slice(&1.0f32.to_le_bytes());
    b.extend_from_slice(&2.0f32.to_le_bytes());
    b.extend_from_slice(&5i16.to_le_bytes());
    b.push(0);
    b.extend_from_slice(&6i16.to_le_bytes());
    for v in 0..3 {
        for c in 0..3 {
            b.extend_from_slice(&((v * 3 + c) as f32 * 0.5).to_le_bytes());
        }
        for _ in 0..3 {
            b.extend_from_slice(&9.0f32.to_le_bytes());
        }
        b.extend_from_slice(&[255, 128, 0]);
    }
    if truncate_vertices {
        b.truncate(b.len() - 5);
        return b;
    }
    b.push(3);
    for i in 0..3i32 {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b
}

#[test]
fn binary_with_normals_colours_and_faces() {
    let t = tempfile::tempdir().unwrap();
    let p = write(t.path(), "rich.ply", &binary_rich(false));
    assert_eq!(
        ply::read_ply(&p).unwrap(),
        vec![[0.0, 0.5, 1.0], [1.5, 2.0, 2.5], [3.0, 3.5, 4.0]]
    );
}

#[test]
fn binary_vertex_with_list_property_and_int_coordinates() {
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty int x\nproperty list uchar ushort n\n\
property short y\nproperty double z\nend_header\n"
        .to_vec();
    for (x, n, y, z) in [(1i32, 2u8, -3i16, 0.5f64), (-7, 0, 8, 1e9)] {
        b.extend_from_slice(&x.to_le_bytes());
        b.push(n);
        for k in 0..n {
            b.extend_from_slice(&u16::from(k).to_le_bytes());
        }
        b.extend_from_slice(&y.to_le_bytes());
        b.extend_from_slice(&z.to_le_bytes());
    }
    let t = tempfile::tempdir().unwrap();
    let p = write(t.path(), "l.ply", &b);
    assert_eq!(
        ply::read_ply(&p).unwrap(),
        vec![[1.0, -3.0, 0.5], [-7.0, 8.0, 1e9]]
    );
    // Cut inside the second vertex.
    let p = write(t.path(), "lt.ply", &b[..b.len() - 3]);
    let msg = ply::read_ply(&p).unwrap_err().to_string();
    assert_eq!(
        msg,
        format!(
            "{}: truncated PLY data: file ends in vertex 1 of 2",
            p.display()
        )
    );
}

#[test]
fn missing_coordinate_property() {
    let t = tempfile::tempdir().unwrap();
    let p = write(
        t.path(),
        "noz.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float nz\nend_header\n1 2 3\n",
    );
    let err = ply::read_ply(&p).unwrap_err();
    assert!(matches!(err, DataError::Ply { .. }));
    assert_eq!(
        err.to_string(),
        format!(
            "{}: invalid PLY: element 'vertex' has no property 'z' (it has: x, y, nz)",
            p.display()
        )
    );
    let p = write(
        t.path(),
        "nov.ply",
        b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int i\nend_header\n",
    );
    assert_eq!(
        ply::read_ply(&p).unwrap_err().to_string(),
        format!(
            "{}: invalid PLY: header declares no 'vertex' element",
            p.display()
        )
    );
    let p = write(
        t.path(),
        "listx.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\nproperty float y\nproperty float z\nend_header\n1 0 2 3\n",
    );
    assert!(ply::read_ply(&p)
        .unwrap_err()
        .to_string()
        .contains("vertex property 'x' is a list"));
}

#[test]
fn truncated_files() {
    let t = tempfile::tempdir().unwrap();
    let p = write(t.path(), "t.ply", &binary_rich(true));
    let err = ply::read_ply(&p).unwrap_err();
    assert!(matches!(err, DataError::PlyTruncated { .. }));
    assert_eq!(
        err.to_string(),
        format!(
            "{}: truncated PLY data: header announces 3 vertices of 27 bytes (81 bytes) but the file ends after vertex 2 (76 bytes)",
            p.display()
        )
    );
    let p = write(t.path(), "ta.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n7 8\n");
    assert_eq!(
        ply::read_ply(&p).unwrap_err().to_string(),
        format!(
            "{}: truncated PLY data: header announces 3 vertices but the file ends in vertex 2",
            p.display()
        )
    );
    // Truncated inside an element before the vertices.
    let full = binary_rich(false);
    let body = full.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let p = write(t.path(), "tc.ply", &full[..body + 5]);
    assert_eq!(
        ply::read_ply(&p).unwrap_err().to_string(),
        format!(
            "{}: truncated PLY data: file ends in element 'camera' 0 of 2",
            p.display()
        )
    );
    // Elements without properties take no space, whatever their count.
    for fmt in ["ascii", "binary_little_endian"] {
        let mut b = format!("ply\nformat {fmt} 1.0\nelement nothing 18446744073709551615\nelement vertex 1\nproperty uchar x\nproperty uchar y\nproperty uchar z\nend_header\n").into_bytes();
        b.extend_from_slice(if fmt == "ascii" {
            b"1 2 3\n"
        } else {
            &[1, 2, 3]
        });
        let p = write(t.path(), "nothing.ply", &b);
        assert_eq!(ply::read_ply(&p).unwrap(), vec![[1.0, 2.0, 3.0]]);
    }
    // A huge vertex count must not allocate, just report truncation.
    let p = write(t.path(), "huge.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 18446744073709551615\nproperty float x\nproperty float y\nproperty float z\nend_header\n");
    assert!(matches!(
        ply::read_ply(&p).unwrap_err(),
        DataError::PlyTruncated { .. }
    ));
    let p = write(t.path(), "hugea.ply", b"ply\nformat ascii 1.0\nelement vertex 18446744073709551615\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n");
    assert!(matches!(
        ply::read_ply(&p).unwrap_err(),
        DataError::PlyTruncated { .. }
    ));
}

#[test]
fn big_endian_is_unsupported() {
    let t = tempfile::tempdir().unwrap();
    let p = write(
        t.path(),
        "be.ply",
        b"ply\nformat binary_big_endian 1.0\nelement vertex 0\nproperty float x\nend_header\n",
    );
    let err = ply::read_ply(&p).unwrap_err();
    assert!(matches!(err, DataError::PlyUnsupported { .. }));
    assert_eq!(
        err.to_string(),
        format!("{}: unsupported PLY: format binary_big_endian (convert to binary_little_endian or ascii)", p.display())
    );
}

#[test]
fn malformed_headers_and_values() {
    let t = tempfile::tempdir().unwrap();
    let xyz = "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n";
    let cases: Vec<(String, &str)> = vec![
        ("plx\n".into(), "file does not start with the line 'ply'"),
        (
            format!("ply\n{xyz}end_header\n1 2 3\n"),
            "header has no 'format' line",
        ),
        (
            format!("ply\nformat ascii 1.0\n{xyz}"),
            "header has no 'end_header' line",
        ),
        (
            "ply\nformat utf8 1.0\nend_header\n".into(),
            "unknown format 'utf8' on line 2",
        ),
        (
            "ply\nformat ascii 1.0\nproperty float x\nend_header\n".into(),
            "property before any element on line 3",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n".into(),
            "unknown type 'quad' on line 4",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex -1\nend_header\n".into(),
            "element 'vertex' has an invalid count '-1' on line 3",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty list float int x\nend_header\n"
                .into(),
            "list count type 'float' is not an integer type",
        ),
        (
            "ply\nformat ascii 1.0\nbogus line\nend_header\n".into(),
            "unrecognised header line 3: 'bogus line'",
        ),
        (
            format!("ply\nformat ascii 1.0\n{xyz}end_header\n1 abc 3\n"),
            "vertex 0: property 'y' is not a number: 'abc'",
        ),
    ];
    for (text, needle) in cases {
        let p = write(t.path(), "m.ply", text.as_bytes());
        let msg = ply::read_ply(&p).unwrap_err().to_string();
        assert!(msg.starts_with(&format!("{}: ", p.display())), "{msg}");
        assert!(msg.contains(needle), "expected '{needle}' in '{msg}'");
    }
    let p = write(t.path(), "nan.ply", "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 nan 6\n".as_bytes());
    assert_eq!(
        ply::read_ply(&p).unwrap_err().to_string(),
        format!("{}: non-finite value NaN at index [1, 1]", p.display())
    );
    let p = write(t.path(), "empty.ply", b"");
    assert_eq!(
        ply::read_ply(&p).unwrap_err().to_string(),
        format!("{}: file is empty (0 bytes)", p.display())
    );
}

#[test]
fn parser_never_panics_on_prefixes_and_corruptions() {
    for good in [binary_rich(false), ASCII_RICH.as_bytes().to_vec()] {
        for n in 0..good.len() {
            let _ = ply::parse_ply(&good[..n], Path::new("x.ply"));
        }
        for i in 0..good.len() {
            for b in [0u8, b' ', b'9', 0xff, b'\n'] {
                let mut bad = good.clone();
                bad[i] = b;
                let _ = ply::parse_ply(&bad, Path::new("x.ply"));
            }
        }
    }
}
