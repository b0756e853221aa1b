//! Reading and writing PLY point clouds.
//!
//! [`read_ply`] reads the `x`, `y`, `z` properties of the `vertex` element of an
//! ASCII or `binary_little_endian` PLY file. Other vertex properties (normals,
//! colours, ...) and other elements (faces, edges, ...) are skipped, including
//! list properties, whether they come before or after the vertices. The
//! coordinates may be of any scalar PLY type (`float`/`double` as usual, or an
//! integer type), and are returned as `f64`. Elements after `vertex` are not
//! read at all, so damage there goes unnoticed. `binary_big_endian` files are
//! rejected with [`DataError::PlyUnsupported`].
//!
//! # Example
//! ```
//! use lasesom_data::ply;
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("cloud.ply");
//! std::fs::write(&path, "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n\
//!     property float y\nproperty float z\nproperty uchar red\nend_header\n\
//!     0 0 0 255\n1.5 2 3 7\n").unwrap();
//! assert_eq!(ply::read_ply(&path).unwrap(), vec![[0.0, 0.0, 0.0], [1.5, 2.0, 3.0]]);
//! ```

use std::path::Path;

use crate::atomic::{read_file, write_atomic};
use crate::DataError;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// Decodes a little-endian value; `b` has exactly `self.size()` bytes.
    fn decode_le(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

#[derive(Debug)]
enum Prop {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

impl Prop {
    fn name(&self) -> &str {
        match self {
            Prop::Scalar { name, .. } | Prop::List { name, .. } => name,
        }
    }
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Format {
    Ascii,
    BinaryLe,
}

fn ply_err(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::Ply {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn truncated(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::PlyTruncated {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Parses the header; returns format, elements and the offset of the body.
fn parse_header(bytes: &[u8], path: &Path) -> Result<(Format, Vec<Element>, usize), DataError> {
    let mut pos = 0usize;
    match next_line(bytes, &mut pos) {
        Some(b"ply") => {}
        _ => return Err(ply_err(path, "file does not start with the line 'ply'")),
    }
    let mut header = HeaderState {
        format: None,
        elements: Vec::new(),
    };
    let mut line_no = 1usize;
    loop {
        let Some(raw) = next_line(bytes, &mut pos) else {
            return Err(ply_err(path, "header has no 'end_header' line"));
        };
        line_no += 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| ply_err(path, format!("header line {line_no} is not text")))?;
        if header.line(line, line_no, path)? {
            break;
        }
    }
    let format = header
        .format
        .ok_or_else(|| ply_err(path, "header has no 'format' line"))?;
    Ok((format, header.elements, pos))
}

/// The next line of `bytes` from `*pos` (without its `\n` or `\r\n`), moving
/// `*pos` past it; `None` at the end.
fn next_line<'a>(bytes: &'a [u8], pos: &mut usize) -> Option<&'a [u8]> {
    if *pos >= bytes.len() {
        return None;
    }
    let rest = &bytes[*pos..];
    let (line, adv) = match rest.iter().position(|&c| c == b'\n') {
        Some(i) => (&rest[..i], i + 1),
        None => (rest, rest.len()),
    };
    *pos += adv;
    Some(line.strip_suffix(b"\r").unwrap_or(line))
}

/// What the header lines read so far declare.
struct HeaderState {
    format: Option<Format>,
    elements: Vec<Element>,
}

impl HeaderState {
    /// Takes one header line; returns true at `end_header`.
    fn line(&mut self, line: &str, line_no: usize, path: &Path) -> Result<bool, DataError> {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] | ["comment" | "obj_info", ..] => {}
            ["end_header"] => return Ok(true),
            ["format", f, _version] => self.format = Some(parse_format(f, line_no, path)?),
            ["element", name, count] => {
                let count: usize = count.parse().map_err(|_| {
                    ply_err(
                        path,
                        format!(
                            "element '{name}' has an invalid count '{count}' on line {line_no}"
                        ),
                    )
                })?;
                self.elements.push(Element {
                    name: (*name).to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            ["property", "list", ct, it, name] => {
                let el = self.last_element(line_no, path)?;
                let count = parse_scalar(ct, line_no, path)?;
                let item = parse_scalar(it, line_no, path)?;
                if matches!(count, Scalar::F32 | Scalar::F64) {
                    return Err(ply_err(
                        path,
                        format!("list count type '{ct}' is not an integer type on line {line_no}"),
                    ));
                }
                el.props.push(Prop::List {
                    name: (*name).to_string(),
                    count,
                    item,
                });
            }
            ["property", ty, name] => {
                let el = self.last_element(line_no, path)?;
                let ty = parse_scalar(ty, line_no, path)?;
                el.props.push(Prop::Scalar {
                    name: (*name).to_string(),
                    ty,
                });
            }
            _ => {
                return Err(ply_err(
                    path,
                    format!("unrecognised header line {line_no}: '{line}'"),
                ))
            }
        }
        Ok(false)
    }

    /// The element a `property` line belongs to.
    fn last_element(&mut self, line_no: usize, path: &Path) -> Result<&mut Element, DataError> {
        self.elements.last_mut().ok_or_else(|| {
            ply_err(
                path,
                format!("property before any element on line {line_no}"),
            )
        })
    }
}

fn parse_format(f: &str, line_no: usize, path: &Path) -> Result<Format, DataError> {
    match f {
        "ascii" => Ok(Format::Ascii),
        "binary_little_endian" => Ok(Format::BinaryLe),
        "binary_big_endian" => Err(DataError::PlyUnsupported {
            path: path.to_path_buf(),
            what: "format binary_big_endian (convert to binary_little_endian or ascii)".into(),
        }),
        other => Err(ply_err(
            path,
            format!("unknown format '{other}' on line {line_no}"),
        )),
    }
}

fn parse_scalar(ty: &str, line_no: usize, path: &Path) -> Result<Scalar, DataError> {
    Scalar::parse(ty).ok_or_else(|| ply_err(path, format!("unknown type '{ty}' on line {line_no}")))
}

/// Positions of x, y, z among the vertex properties.
fn xyz_columns(el: &Element, path: &Path) -> Result<[usize; 3], DataError> {
    let mut cols = [0usize; 3];
    for (c, axis) in cols.iter_mut().zip(["x", "y", "z"]) {
        let i = el
            .props
            .iter()
            .position(|p| p.name() == axis)
            .ok_or_else(|| {
                let names: Vec<&str> = el.props.iter().map(Prop::name).collect();
                ply_err(
                    path,
                    format!(
                        "element 'vertex' has no property '{axis}' (it has: {})",
                        names.join(", ")
                    ),
                )
            })?;
        if matches!(el.props[i], Prop::List { .. }) {
            return Err(ply_err(
                path,
                format!("vertex property '{axis}' is a list, expected a number"),
            ));
        }
        *c = i;
    }
    Ok(cols)
}

fn check_point(path: &Path, i: usize, p: &[f64; 3]) -> Result<(), DataError> {
    if let Some(a) = p.iter().position(|v| !v.is_finite()) {
        return Err(DataError::NonFinite {
            path: path.to_path_buf(),
            index: vec![i, a],
            value: p[a],
        });
    }
    Ok(())
}

/// A read position in a binary body; every step checks the bytes are there.
struct BinCursor<'a> {
    body: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl BinCursor<'_> {
    /// The next `n` bytes' range; `what` names the record for the error.
    fn take(
        &mut self,
        n: usize,
        what: &dyn Fn() -> String,
    ) -> Result<std::ops::Range<usize>, DataError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.body.len())
            .ok_or_else(|| truncated(self.path, format!("file ends in {}", what())))?;
        let r = self.pos..end;
        self.pos = end;
        Ok(r)
    }

    /// Steps over one list property: its count, then its items.
    fn skip_list(
        &mut self,
        count: Scalar,
        item: Scalar,
        what: &dyn Fn() -> String,
    ) -> Result<(), DataError> {
        let r = self.take(count.size(), what)?;
        let n = count.decode_le(&self.body[r]);
        if n < 0.0 {
            return Err(ply_err(
                self.path,
                format!("negative list length in {}", what()),
            ));
        }
        let n = (n as usize).saturating_mul(item.size());
        self.take(n, what)?;
        Ok(())
    }

    /// Steps over every record of the elements before the vertices (an
    /// element without properties occupies no bytes, whatever its count).
    fn skip_elements(&mut self, elements: &[Element]) -> Result<(), DataError> {
        for el in elements.iter().filter(|e| !e.props.is_empty()) {
            for k in 0..el.count {
                let what = || format!("element '{}' {k} of {}", el.name, el.count);
                for p in &el.props {
                    match p {
                        Prop::Scalar { ty, .. } => {
                            self.take(ty.size(), &what)?;
                        }
                        Prop::List { count, item, .. } => self.skip_list(*count, *item, &what)?,
                    }
                }
            }
        }
        Ok(())
    }
}

fn read_binary(
    body: &[u8],
    elements: &[Element],
    vi: usize,
    path: &Path,
) -> Result<Vec<[f64; 3]>, DataError> {
    let mut cur = BinCursor { body, pos: 0, path };
    cur.skip_elements(&elements[..vi])?;
    let el = &elements[vi];
    let cols = xyz_columns(el, path)?;
    if el.props.iter().all(|p| matches!(p, Prop::Scalar { .. })) {
        read_binary_fixed(&body[cur.pos..], el, cols, path)
    } else {
        read_binary_varying(&mut cur, el, cols)
    }
}

/// Fast path: vertices in fixed-size records (no list properties).
fn read_binary_fixed(
    rest: &[u8],
    el: &Element,
    cols: [usize; 3],
    path: &Path,
) -> Result<Vec<[f64; 3]>, DataError> {
    let mut offsets = Vec::with_capacity(el.props.len());
    let mut rec = 0usize;
    for p in &el.props {
        offsets.push(rec);
        if let Prop::Scalar { ty, .. } = p {
            rec += ty.size();
        }
    }
    let need = el.count.saturating_mul(rec);
    let have = rest.len();
    if need > have {
        let done = have.checked_div(rec).unwrap_or(0);
        return Err(truncated(
            path,
            format!("header announces {} vertices of {rec} bytes ({need} bytes) but the file ends after vertex {done} ({have} bytes)", el.count),
        ));
    }
    let tys: Vec<Scalar> = cols
        .iter()
        .map(|&c| match el.props[c] {
            Prop::Scalar { ty, .. } => ty,
            Prop::List { .. } => Scalar::F64, // excluded by xyz_columns
        })
        .collect();
    let mut out = Vec::with_capacity(el.count);
    for (i, r) in rest[..need]
        .chunks_exact(rec.max(1))
        .take(el.count)
        .enumerate()
    {
        let mut p = [0.0; 3];
        for a in 0..3 {
            let o = offsets[cols[a]];
            p[a] = tys[a].decode_le(&r[o..o + tys[a].size()]);
        }
        check_point(path, i, &p)?;
        out.push(p);
    }
    Ok(out)
}

/// Vertices whose records hold list properties, read one property at a time.
fn read_binary_varying(
    cur: &mut BinCursor<'_>,
    el: &Element,
    cols: [usize; 3],
) -> Result<Vec<[f64; 3]>, DataError> {
    let mut out = Vec::with_capacity(el.count.min(cur.body.len() - cur.pos));
    for i in 0..el.count {
        let what = || format!("vertex {i} of {}", el.count);
        let mut p = [0.0; 3];
        for (j, prop) in el.props.iter().enumerate() {
            match prop {
                Prop::Scalar { ty, .. } => {
                    let r = cur.take(ty.size(), &what)?;
                    if let Some(a) = cols.iter().position(|&c| c == j) {
                        p[a] = ty.decode_le(&cur.body[r]);
                    }
                }
                Prop::List { count, item, .. } => cur.skip_list(*count, *item, &what)?,
            }
        }
        check_point(cur.path, i, &p)?;
        out.push(p);
    }
    Ok(out)
}

fn read_ascii(
    body: &[u8],
    elements: &[Element],
    vi: usize,
    path: &Path,
) -> Result<Vec<[f64; 3]>, DataError> {
    let mut tokens = body
        .split(|c| c.is_ascii_whitespace())
        .filter(|t| !t.is_empty());
    let text = |t: &[u8]| String::from_utf8_lossy(t).into_owned();
    let list_len = |t: &[u8], what: &str| -> Result<usize, DataError> {
        std::str::from_utf8(t)
            .ok()
            .and_then(|s| s.parse::<usize>().ok())
            .ok_or_else(|| ply_err(path, format!("invalid list length '{}' in {what}", text(t))))
    };
    for el in elements[..vi].iter().filter(|e| !e.props.is_empty()) {
        for k in 0..el.count {
            let what = format!("element '{}' {k} of {}", el.name, el.count);
            for p in &el.props {
                let t = tokens
                    .next()
                    .ok_or_else(|| truncated(path, format!("file ends in {what}")))?;
                if let Prop::List { .. } = p {
                    for _ in 0..list_len(t, &what)? {
                        tokens
                            .next()
                            .ok_or_else(|| truncated(path, format!("file ends in {what}")))?;
                    }
                }
            }
        }
    }
    let el = &elements[vi];
    let cols = xyz_columns(el, path)?;
    let mut out = Vec::with_capacity(el.count.min(body.len() / 2));
    for i in 0..el.count {
        let mut p = [0.0; 3];
        for (j, prop) in el.props.iter().enumerate() {
            let t = tokens.next().ok_or_else(|| {
                truncated(
                    path,
                    format!(
                        "header announces {} vertices but the file ends in vertex {i}",
                        el.count
                    ),
                )
            })?;
            match prop {
                Prop::List { .. } => {
                    for _ in 0..list_len(t, &format!("vertex {i}"))? {
                        tokens.next().ok_or_else(|| {
                            truncated(path, format!("file ends in vertex {i} of {}", el.count))
                        })?;
                    }
                }
                Prop::Scalar { name, .. } => {
                    if let Some(a) = cols.iter().position(|&c| c == j) {
                        p[a] = std::str::from_utf8(t)
                            .ok()
                            .and_then(|s| s.parse::<f64>().ok())
                            .ok_or_else(|| {
                                ply_err(
                                    path,
                                    format!(
                                        "vertex {i}: property '{name}' is not a number: '{}'",
                                        text(t)
                                    ),
                                )
                            })?;
                    }
                }
            }
        }
        check_point(path, i, &p)?;
        out.push(p);
    }
    Ok(out)
}

/// Parses an in-memory PLY file (see [`read_ply`]); `path` is only used in
/// error messages. Meant for fuzzing.
///
/// # Errors
/// As [`read_ply`].
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<Vec<[f64; 3]>, DataError> {
    if bytes.is_empty() {
        return Err(DataError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    let (format, elements, body_at) = parse_header(bytes, path)?;
    let vi = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| ply_err(path, "header declares no 'vertex' element"))?;
    let body = &bytes[body_at..];
    match format {
        Format::Ascii => read_ascii(body, &elements, vi, path),
        Format::BinaryLe => read_binary(body, &elements, vi, path),
    }
}

/// Reads the vertex positions of a PLY file.
///
/// # Shapes
/// Returns one `[x, y, z]` per vertex, in file order; possibly empty when the
/// file declares zero vertices.
///
/// # Errors
/// [`DataError::NotFound`], [`DataError::EmptyFile`]; [`DataError::Ply`] for a
/// malformed header, a missing `vertex` element, a missing `x`/`y`/`z`
/// property, or a non-numeric coordinate; [`DataError::PlyUnsupported`] for
/// big-endian files; [`DataError::PlyTruncated`] when the data ends before the
/// last vertex; [`DataError::NonFinite`] with `[vertex, axis]`.
pub fn read_ply(path: &Path) -> Result<Vec<[f64; 3]>, DataError> {
    parse_ply(&read_file(path)?, path)
}

fn header_text(format: &str, n: usize) -> String {
    format!(
        "ply\nformat {format} 1.0\ncomment written by lasesom-data\nelement vertex {n}\n\
         property double x\nproperty double y\nproperty double z\nend_header\n"
    )
}

/// Writes points as a `binary_little_endian` PLY file with `double` x, y, z,
/// atomically.
///
/// # Errors
/// As [`crate::write_atomic`].
pub fn write_ply_binary(path: &Path, pts: &[[f64; 3]]) -> Result<(), DataError> {
    let mut out = header_text("binary_little_endian", pts.len()).into_bytes();
    out.reserve(pts.len() * 24);
    for p in pts {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &out)
}

/// Writes points as an ASCII PLY file with `double` x, y, z (shortest
/// round-trip decimal representation, so reading it back is exact), atomically.
///
/// # Errors
/// As [`crate::write_atomic`].
pub fn write_ply_ascii(path: &Path, pts: &[[f64; 3]]) -> Result<(), DataError> {
    use std::fmt::Write as _;
    let mut out = header_text("ascii", pts.len());
    for p in pts {
        let _ = writeln!(out, "{:?} {:?} {:?}", p[0], p[1], p[2]);
    }
    write_atomic(path, out.as_bytes())
}
