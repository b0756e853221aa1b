//! Reading and writing PCD point clouds (the Point Cloud Library's format, v0.7).
//!
//! [`read_pcd`] reads the `x`, `y`, `z` fields of a `DATA ascii` or `DATA binary`
//! (little-endian, packed rows) file. The fields may come in any order and other
//! fields (`rgb`, `normal_x`, `intensity`, …, of any type and count) are
//! skipped. `x`, `y` and `z` must be `TYPE F` of `SIZE 4` or `8` with `COUNT 1`.
//! Points with a NaN coordinate are **dropped**: PCL writes invalid points of an
//! organised (`HEIGHT > 1`) cloud as NaN, so NaN means "missing" as in the rest
//! of lasesom. An infinite coordinate is an error. `DATA binary_compressed` is
//! rejected with [`DataError::PcdUnsupported`].
//!
//! The header keywords may come in any order, except that `DATA` ends the
//! header; `#` lines are comments. `COUNT` is optional (1 for every field), as
//! are `VIEWPOINT` and `HEIGHT` (1). `POINTS` must equal `WIDTH · HEIGHT` when
//! both are given. Binary data must be exactly `POINTS` rows long; ASCII data
//! must hold `POINTS` non-blank lines of one row each.
//!
//! # Example
//! ```
//! use lasesom_data::pcd;
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("cloud.pcd");
//! std::fs::write(&path, "# .PCD v0.7\nVERSION 0.7\nFIELDS z rgb x y\nSIZE 4 4 4 4\n\
//!     TYPE F U F F\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n\
//!     POINTS 3\nDATA ascii\n3 255 1 2\nnan 0 nan nan\n6 7 4 5\n").unwrap();
//! // fields reordered to x, y, z; the NaN (invalid) point is dropped
//! assert_eq!(pcd::read_pcd(&path).unwrap(), vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
//! ```

use std::path::Path;

use crate::atomic::{read_file, write_atomic};
use crate::DataError;

fn pcd_err(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::Pcd {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn unsupported(path: &Path, what: impl Into<String>) -> DataError {
    DataError::PcdUnsupported {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

fn truncated(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::PcdTruncated {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Data {
    Ascii,
    Binary,
}

/// One field of a row: its name, byte size, type letter and count.
#[derive(Debug)]
struct Field {
    name: String,
    size: usize,
    ty: u8,
    count: usize,
}

/// The parsed header: fields, number of points, data format and where the body starts.
struct Header {
    fields: Vec<Field>,
    points: usize,
    data: Data,
    body_at: usize,
}

/// Parses the whitespace-separated numbers of a header line.
fn numbers(path: &Path, key: &str, vals: &[&str], line_no: usize) -> Result<Vec<usize>, DataError> {
    vals.iter()
        .map(|v| {
            v.parse::<usize>().map_err(|_| {
                pcd_err(
                    path,
                    format!("{key} on line {line_no}: '{v}' is not a non-negative integer"),
                )
            })
        })
        .collect()
}

fn one_number(path: &Path, key: &str, vals: &[&str], line_no: usize) -> Result<usize, DataError> {
    match numbers(path, key, vals, line_no)?.as_slice() {
        [n] => Ok(*n),
        _ => Err(pcd_err(
            path,
            format!("{key} on line {line_no} needs exactly one number"),
        )),
    }
}

/// The raw header entries, keyed by their keyword.
#[derive(Default)]
struct RawHeader<'a> {
    version: Option<&'a str>,
    fields: Option<Vec<&'a str>>,
    size: Option<Vec<usize>>,
    ty: Option<Vec<&'a str>>,
    count: Option<Vec<usize>>,
    width: Option<usize>,
    height: Option<usize>,
    points: Option<usize>,
    data: Option<Data>,
}

fn parse_line<'a>(
    raw: &mut RawHeader<'a>,
    words: &[&'a str],
    line_no: usize,
    path: &Path,
) -> Result<(), DataError> {
    let (key, vals) = (words[0], &words[1..]);
    let dup = || pcd_err(path, format!("{key} appears twice (line {line_no})"));
    match key {
        "VERSION" => {
            let v = vals.first().copied().unwrap_or("");
            if !matches!(v, "0.7" | ".7") {
                return Err(unsupported(
                    path,
                    format!("VERSION '{v}' (only PCD v0.7 is read)"),
                ));
            }
            raw.version.replace(v).map_or(Ok(()), |_| Err(dup()))
        }
        "FIELDS" => raw
            .fields
            .replace(vals.to_vec())
            .map_or(Ok(()), |_| Err(dup())),
        "SIZE" => raw
            .size
            .replace(numbers(path, key, vals, line_no)?)
            .map_or(Ok(()), |_| Err(dup())),
        "TYPE" => raw.ty.replace(vals.to_vec()).map_or(Ok(()), |_| Err(dup())),
        "COUNT" => raw
            .count
            .replace(numbers(path, key, vals, line_no)?)
            .map_or(Ok(()), |_| Err(dup())),
        "WIDTH" => raw
            .width
            .replace(one_number(path, key, vals, line_no)?)
            .map_or(Ok(()), |_| Err(dup())),
        "HEIGHT" => raw
            .height
            .replace(one_number(path, key, vals, line_no)?)
            .map_or(Ok(()), |_| Err(dup())),
        "POINTS" => raw
            .points
            .replace(one_number(path, key, vals, line_no)?)
            .map_or(Ok(()), |_| Err(dup())),
        "VIEWPOINT" => Ok(()),
        "DATA" => {
            raw.data = Some(match vals {
                ["ascii"] => Data::Ascii,
                ["binary"] => Data::Binary,
                ["binary_compressed"] => {
                    return Err(unsupported(
                        path,
                        "DATA binary_compressed (re-save as binary or ascii, e.g. pcl_convert_pcd_ascii_binary)",
                    ))
                }
                _ => {
                    return Err(pcd_err(
                        path,
                        format!(
                            "DATA on line {line_no} must be 'ascii', 'binary' or 'binary_compressed', got '{}'",
                            vals.join(" ")
                        ),
                    ))
                }
            });
            Ok(())
        }
        other => Err(pcd_err(
            path,
            format!("unknown header keyword '{other}' on line {line_no}"),
        )),
    }
}

/// Builds the field list from the raw header and checks it.
fn fields_of(raw: &RawHeader<'_>, path: &Path) -> Result<Vec<Field>, DataError> {
    let names = raw
        .fields
        .as_ref()
        .ok_or_else(|| pcd_err(path, "header has no FIELDS line"))?;
    let sizes = raw
        .size
        .as_ref()
        .ok_or_else(|| pcd_err(path, "header has no SIZE line"))?;
    let types = raw
        .ty
        .as_ref()
        .ok_or_else(|| pcd_err(path, "header has no TYPE line"))?;
    let counts = raw.count.clone().unwrap_or_else(|| vec![1; names.len()]);
    if names.is_empty() {
        return Err(pcd_err(path, "FIELDS names no field"));
    }
    for (what, n) in [
        ("SIZE", sizes.len()),
        ("TYPE", types.len()),
        ("COUNT", counts.len()),
    ] {
        if n != names.len() {
            return Err(pcd_err(
                path,
                format!("{what} has {n} entries but FIELDS names {}", names.len()),
            ));
        }
    }
    let mut fields = Vec::with_capacity(names.len());
    for (((name, &size), ty), &count) in names.iter().zip(sizes).zip(types).zip(&counts) {
        let t = match *ty {
            "F" | "I" | "U" => ty.as_bytes()[0],
            other => {
                return Err(pcd_err(
                    path,
                    format!("field '{name}' has TYPE '{other}' (expected F, I or U)"),
                ))
            }
        };
        let ok = match t {
            b'F' => matches!(size, 4 | 8),
            _ => matches!(size, 1 | 2 | 4 | 8),
        };
        if !ok {
            return Err(pcd_err(
                path,
                format!("field '{name}': SIZE {size} is not valid for TYPE {ty}"),
            ));
        }
        if count == 0 {
            return Err(pcd_err(path, format!("field '{name}' has COUNT 0")));
        }
        fields.push(Field {
            name: (*name).to_string(),
            size,
            ty: t,
            count,
        });
    }
    Ok(fields)
}

/// Parses the header up to and including the `DATA` line.
fn parse_header(bytes: &[u8], path: &Path) -> Result<Header, DataError> {
    let mut raw = RawHeader::default();
    let mut pos = 0usize;
    let mut line_no = 0usize;
    while raw.data.is_none() {
        if pos >= bytes.len() {
            return Err(pcd_err(path, "header has no DATA line"));
        }
        let rest = &bytes[pos..];
        let (line, adv) = match rest.iter().position(|&c| c == b'\n') {
            Some(i) => (&rest[..i], i + 1),
            None => (rest, rest.len()),
        };
        pos += adv;
        line_no += 1;
        let line = std::str::from_utf8(line)
            .map_err(|_| pcd_err(path, format!("header line {line_no} is not text")))?;
        let line = line.split('#').next().unwrap_or("");
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.is_empty() {
            continue;
        }
        parse_line(&mut raw, &words, line_no, path)?;
    }
    if raw.version.is_none() {
        return Err(pcd_err(path, "header has no VERSION line"));
    }
    let fields = fields_of(&raw, path)?;
    let height = raw.height.unwrap_or(1);
    let points = match (raw.points, raw.width) {
        (Some(p), Some(w)) => {
            if w.checked_mul(height) != Some(p) {
                return Err(pcd_err(
                    path,
                    format!("POINTS {p} is not WIDTH {w} × HEIGHT {height}"),
                ));
            }
            p
        }
        (Some(p), None) => p,
        (None, Some(w)) => w
            .checked_mul(height)
            .ok_or_else(|| pcd_err(path, "WIDTH × HEIGHT overflows"))?,
        (None, None) => return Err(pcd_err(path, "header has neither POINTS nor WIDTH")),
    };
    Ok(Header {
        fields,
        points,
        data: raw.data.expect("loop ends on DATA"),
        body_at: pos,
    })
}

/// Where `x`, `y`, `z` sit in a row: value index (ASCII) and byte offset, byte size.
#[derive(Clone, Copy, Debug)]
struct Column {
    value: usize,
    offset: usize,
    size: usize,
}

fn xyz_columns(fields: &[Field], path: &Path) -> Result<[Column; 3], DataError> {
    let mut out = [Column {
        value: 0,
        offset: 0,
        size: 0,
    }; 3];
    for (c, axis) in out.iter_mut().zip(["x", "y", "z"]) {
        let (mut value, mut offset) = (0usize, 0usize);
        let mut found = false;
        for f in fields {
            if f.name == axis {
                if f.ty != b'F' || f.count != 1 {
                    return Err(pcd_err(
                        path,
                        format!(
                            "field '{axis}' must be TYPE F (SIZE 4 or 8) with COUNT 1, got TYPE {} SIZE {} COUNT {}",
                            f.ty as char, f.size, f.count
                        ),
                    ));
                }
                *c = Column {
                    value,
                    offset,
                    size: f.size,
                };
                found = true;
                break;
            }
            value += f.count;
            offset += f.size * f.count;
        }
        if !found {
            let names: Vec<&str> = fields.iter().map(|f| f.name.as_str()).collect();
            return Err(pcd_err(
                path,
                format!("no field '{axis}' (FIELDS: {})", names.join(" ")),
            ));
        }
    }
    Ok(out)
}

/// Keeps a point unless it has a NaN coordinate; rejects infinities.
fn push_point(
    out: &mut Vec<[f64; 3]>,
    p: [f64; 3],
    i: usize,
    path: &Path,
) -> Result<(), DataError> {
    if p.iter().any(|v| v.is_nan()) {
        return Ok(());
    }
    if let Some(a) = p.iter().position(|v| v.is_infinite()) {
        return Err(DataError::NonFinite {
            path: path.to_path_buf(),
            index: vec![i, a],
            value: p[a],
        });
    }
    out.push(p);
    Ok(())
}

fn read_binary(
    body: &[u8],
    h: &Header,
    cols: &[Column; 3],
    path: &Path,
) -> Result<Vec<[f64; 3]>, DataError> {
    let row: usize = h.fields.iter().map(|f| f.size * f.count).sum();
    let need = row
        .checked_mul(h.points)
        .ok_or_else(|| pcd_err(path, "POINTS × row size overflows"))?;
    if body.len() < need {
        return Err(truncated(
            path,
            format!(
                "header announces {} points of {row} bytes ({need} bytes) but the data has {} bytes (ends in point {})",
                h.points,
                body.len(),
                body.len() / row.max(1)
            ),
        ));
    }
    if body.len() > need {
        return Err(pcd_err(
            path,
            format!(
                "{} bytes after the last of the {} points announced",
                body.len() - need,
                h.points
            ),
        ));
    }
    let mut out = Vec::with_capacity(h.points);
    for (i, r) in body.chunks_exact(row.max(1)).take(h.points).enumerate() {
        let v = |c: &Column| -> f64 {
            let b = &r[c.offset..c.offset + c.size];
            if c.size == 4 {
                f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            } else {
                f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
            }
        };
        push_point(&mut out, [v(&cols[0]), v(&cols[1]), v(&cols[2])], i, path)?;
    }
    Ok(out)
}

fn read_ascii(
    body: &[u8],
    h: &Header,
    cols: &[Column; 3],
    path: &Path,
) -> Result<Vec<[f64; 3]>, DataError> {
    let per_row: usize = h.fields.iter().map(|f| f.count).sum();
    let mut lines = body
        .split(|&c| c == b'\n')
        .map(|l| l.strip_suffix(b"\r").unwrap_or(l))
        .filter(|l| l.iter().any(|c| !c.is_ascii_whitespace()));
    let mut out = Vec::with_capacity(h.points.min(body.len() / 2));
    for i in 0..h.points {
        let line = lines.next().ok_or_else(|| {
            truncated(
                path,
                format!(
                    "header announces {} points but the data ends in point {i}",
                    h.points
                ),
            )
        })?;
        let text = std::str::from_utf8(line)
            .map_err(|_| pcd_err(path, format!("point {i}: data line is not text")))?;
        let words: Vec<&str> = text.split_whitespace().collect();
        if words.len() != per_row {
            return Err(pcd_err(
                path,
                format!(
                    "point {i}: {} values on its line, the fields need {per_row}",
                    words.len()
                ),
            ));
        }
        let mut p = [0.0; 3];
        for (v, (c, axis)) in p.iter_mut().zip(cols.iter().zip(["x", "y", "z"])) {
            let w = words[c.value];
            *v = w.parse::<f64>().map_err(|_| {
                pcd_err(
                    path,
                    format!("point {i}: field '{axis}' is not a number: '{w}'"),
                )
            })?;
        }
        push_point(&mut out, p, i, path)?;
    }
    if let Some(extra) = lines.next() {
        return Err(pcd_err(
            path,
            format!(
                "data continue after the {} points announced: '{}'",
                h.points,
                String::from_utf8_lossy(&extra[..extra.len().min(40)])
            ),
        ));
    }
    Ok(out)
}

/// Parses an in-memory PCD file (see [`read_pcd`]); `path` is only used in
/// error messages. Meant for fuzzing.
///
/// # Errors
/// As [`read_pcd`].
pub fn parse_pcd(bytes: &[u8], path: &Path) -> Result<Vec<[f64; 3]>, DataError> {
    if bytes.is_empty() {
        return Err(DataError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    let h = parse_header(bytes, path)?;
    let cols = xyz_columns(&h.fields, path)?;
    let body = &bytes[h.body_at..];
    match h.data {
        Data::Ascii => read_ascii(body, &h, &cols, path),
        Data::Binary => read_binary(body, &h, &cols, path),
    }
}

/// Reads the point positions of a PCD v0.7 file.
///
/// # Shapes
/// Returns one `[x, y, z]` per valid point (NaN points dropped), in file order;
/// possibly empty.
///
/// # Errors
/// [`DataError::NotFound`], [`DataError::EmptyFile`]; [`DataError::Pcd`] for a
/// malformed header (unknown keyword, missing FIELDS/SIZE/TYPE/DATA, entry
/// counts that disagree, invalid SIZE for a TYPE, `POINTS ≠ WIDTH·HEIGHT`), a
/// missing or non-float `x`/`y`/`z` field, a non-numeric ASCII value, a row of
/// the wrong length or data after the last point; [`DataError::PcdUnsupported`]
/// for another VERSION or `binary_compressed`; [`DataError::PcdTruncated`] when
/// the data end before the last point; [`DataError::NonFinite`] with
/// `[point, axis]` for an infinite coordinate.
pub fn read_pcd(path: &Path) -> Result<Vec<[f64; 3]>, DataError> {
    parse_pcd(&read_file(path)?, path)
}

fn header_text(data: &str, n: usize) -> String {
    format!(
        "# .PCD v0.7 - Point Cloud Data file format (written by lasesom-data)\nVERSION 0.7\n\
         FIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n\
         VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
}

/// The bytes of a `DATA binary` PCD file with `F8` x, y, z.
pub fn encode_pcd_binary(pts: &[[f64; 3]]) -> Vec<u8> {
    let mut out = header_text("binary", pts.len()).into_bytes();
    out.reserve(pts.len() * 24);
    for v in pts.iter().flatten() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The bytes of a `DATA ascii` PCD file with `F8` x, y, z (shortest
/// round-trip decimals, so reading it back is exact).
pub fn encode_pcd_ascii(pts: &[[f64; 3]]) -> Vec<u8> {
    use std::fmt::Write as _;
    let mut out = header_text("ascii", pts.len());
    for p in pts {
        let _ = writeln!(out, "{:?} {:?} {:?}", p[0], p[1], p[2]);
    }
    out.into_bytes()
}

/// Writes points as a `DATA binary` PCD file with `F8` x, y, z, atomically.
///
/// # Errors
/// As [`crate::write_atomic`].
pub fn write_pcd_binary(path: &Path, pts: &[[f64; 3]]) -> Result<(), DataError> {
    write_atomic(path, &encode_pcd_binary(pts))
}

/// Writes points as a `DATA ascii` PCD file ([`encode_pcd_ascii`]), atomically.
///
/// # Errors
/// As [`crate::write_atomic`].
pub fn write_pcd_ascii(path: &Path, pts: &[[f64; 3]]) -> Result<(), DataError> {
    write_atomic(path, &encode_pcd_ascii(pts))
}
