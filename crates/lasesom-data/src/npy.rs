//! Reading and writing numpy `.npy` files (format versions 1.0, 2.0 and 3.0)
//! and reading arrays out of `.npz` archives.
//!
//! The reader is written for untrusted input: it never panics, never allocates
//! more than the file's size, checks that the data length matches the header
//! before decoding, and names the file and the problem in every error.
//!
//! Accepted element types:
//! * [`read_f64`]: `float32` and `float64` (`<f4`, `<f8`, `>f4`, `>f8`), converted
//!   to `f64`; every value must be finite.
//! * [`read_i64`]: `int8`..`int64` and `uint8`..`uint32`, either byte order,
//!   converted to `i64`.
//!
//! Fortran-ordered arrays are converted to C order on reading. Writers always
//! produce little-endian, C-ordered, version-1.0 files (2.0 for huge headers),
//! padded to 64 bytes as numpy does, through [`crate::write_atomic`].
//!
//! # Why our own reader and not npyz
//! The design card names `npyz`; lasesom reads untrusted `.npy`/`.npz` input
//! with this module instead, because fuzzing found that npyz 0.8 allocates the
//! header length a file announces before reading it (`vec![0; header_len]` in
//! `npyz::header`, a `u32`, so up to 4 GiB): the 1,588-byte archive
//! `fuzz/regressions/npz/npyz_header_length_alloc.npz` makes npyz allocate
//! ≈630 MiB, where this reader checks the header length against the bytes it
//! has and fails with a message naming the file (see `fuzz/README.md`,
//! finding 6). The finding still holds for the npyz in `Cargo.lock`: the fuzz
//! replay test `npyz_still_allocates_an_announced_header` (crate
//! `lasesom-fuzz`, run by `cargo test --workspace`) asserts npyz's allocation
//! above 256 MiB and ours below 1 MiB on that input, and fails once npyz
//! fixes it, so this choice gets revisited. npyz stays a test oracle (the
//! anchors' fixtures are read with it in the features, geometry and planning
//! tests).
//!
//! # Example
//! ```
//! use lasesom_data::npy;
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("a.npy");
//! npy::write_f32(&path, &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.5]).unwrap();
//! let a = npy::read_f64(&path).unwrap();
//! assert_eq!(a.shape, vec![2, 3]);
//! assert_eq!(a.get(&[1, 2]), Some(6.5));
//! ```

use std::path::{Path, PathBuf};

use crate::atomic::{check_file, read_file, write_atomic};
use crate::DataError;

const MAGIC: &[u8; 6] = b"\x93NUMPY";

/// An n-d array read from `.npy`, converted to `f64`, in C (row-major) order,
/// validated finite.
#[derive(Clone, Debug, PartialEq)]
pub struct ArrayF64 {
    /// The shape; `[]` for a 0-d (scalar) array.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values in C order.
    pub data: Vec<f64>,
}

impl ArrayF64 {
    /// Number of axes.
    pub fn ndim(&self) -> usize {
        self.shape.len()
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the array holds no values.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The value at a multi-index, `None` when the index has the wrong length or
    /// is out of bounds.
    pub fn get(&self, index: &[usize]) -> Option<f64> {
        if index.len() != self.shape.len() {
            return None;
        }
        let mut flat = 0usize;
        for (&i, &d) in index.iter().zip(&self.shape) {
            if i >= d {
                return None;
            }
            flat = flat * d + i;
        }
        self.data.get(flat).copied()
    }

    /// The single value of a 0-d array or of an array with one element.
    pub fn scalar(&self) -> Option<f64> {
        (self.data.len() == 1).then(|| self.data[0])
    }
}

/// The parsed header of a `.npy` file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NpyHeader {
    /// The numpy type string as written, e.g. `<f8`.
    pub dtype: String,
    /// True for Fortran (column-major) order.
    pub fortran_order: bool,
    /// The shape.
    pub shape: Vec<usize>,
    /// Byte offset of the data in the file.
    pub data_offset: usize,
}

/// Element type of a plain (non-structured) dtype.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Elem {
    F32,
    F64,
    I8,
    I16,
    I32,
    I64,
    U8,
    U16,
    U32,
}

impl Elem {
    fn size(self) -> usize {
        match self {
            Elem::I8 | Elem::U8 => 1,
            Elem::I16 | Elem::U16 => 2,
            Elem::F32 | Elem::I32 | Elem::U32 => 4,
            Elem::F64 | Elem::I64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Elem::F32 | Elem::F64)
    }
}

/// A decoded type string: byte order and element, or the words describing an
/// unsupported type.
struct Dtype {
    big_endian: bool,
    elem: Result<Elem, String>,
}

/// Parses a numpy type string such as `<f8`, `|u1`, `>i4`.
fn parse_dtype(s: &str) -> Dtype {
    let (order, rest) = match s.chars().next() {
        Some(c @ ('<' | '>' | '|' | '=')) => (c, &s[1..]),
        _ => ('=', s),
    };
    let big_endian = order == '>' || (order == '=' && cfg!(target_endian = "big"));
    let mut chars = rest.chars();
    let kind = chars.next();
    let size: Option<usize> = chars.as_str().parse().ok();
    let elem = match (kind, size) {
        (Some('f'), Some(4)) => Ok(Elem::F32),
        (Some('f'), Some(8)) => Ok(Elem::F64),
        (Some('i'), Some(1)) => Ok(Elem::I8),
        (Some('i'), Some(2)) => Ok(Elem::I16),
        (Some('i'), Some(4)) => Ok(Elem::I32),
        (Some('i'), Some(8)) => Ok(Elem::I64),
        (Some('u'), Some(1)) => Ok(Elem::U8),
        (Some('u'), Some(2)) => Ok(Elem::U16),
        (Some('u'), Some(4)) => Ok(Elem::U32),
        (Some('u'), Some(8)) => Err("uint64".into()),
        (Some('f'), Some(n)) => Err(n
            .checked_mul(8)
            .map_or_else(|| format!("float of {n} bytes"), |b| format!("float{b}"))),
        (Some('c'), Some(n)) => Err(n.checked_mul(8).map_or_else(
            || format!("complex of {n} bytes"),
            |b| format!("complex{b}"),
        )),
        (Some('b'), _) => Err("bool".into()),
        (Some('U'), _) => Err("unicode string".into()),
        (Some('S' | 'a'), _) => Err("byte string".into()),
        (Some('O'), _) => Err("Python object".into()),
        (Some('M'), _) => Err("datetime64".into()),
        (Some('m'), _) => Err("timedelta64".into()),
        (Some('V'), _) => Err("raw void".into()),
        _ => Err("unknown type".into()),
    };
    Dtype { big_endian, elem }
}

// ---------------------------------------------------------------------------
// The header: a Python dict literal.

#[derive(Debug)]
enum Lit {
    Str(String),
    Bool(bool),
    Int(u64),
    None,
    Seq(Vec<Lit>),
    Dict(Vec<(Lit, Lit)>),
}

struct LitParser<'a> {
    s: &'a [u8],
    pos: usize,
    depth: usize,
}

impl LitParser<'_> {
    fn ws(&mut self) {
        while self.pos < self.s.len() && self.s[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.get(self.pos).copied()
    }

    fn err<T>(&self, what: &str) -> Result<T, String> {
        Err(format!("{what} at byte {} of the header", self.pos))
    }

    fn value(&mut self) -> Result<Lit, String> {
        self.depth += 1;
        if self.depth > 32 {
            return self.err("nesting too deep");
        }
        let v = match self.peek() {
            None => self.err("unexpected end"),
            Some(b'{') => self.seq(b'}', true),
            Some(b'(') => self.seq(b')', false),
            Some(b'[') => self.seq(b']', false),
            Some(q @ (b'\'' | b'"')) => {
                self.pos += 1;
                let start = self.pos;
                while self.pos < self.s.len() && self.s[self.pos] != q {
                    if self.s[self.pos] == b'\\' {
                        self.pos += 1;
                    }
                    self.pos += 1;
                }
                if self.pos >= self.s.len() {
                    return self.err("unterminated string");
                }
                let text = String::from_utf8_lossy(&self.s[start..self.pos]).into_owned();
                self.pos += 1;
                Ok(Lit::Str(text))
            }
            Some(c) if c.is_ascii_digit() => {
                let start = self.pos;
                while self.pos < self.s.len() && self.s[self.pos].is_ascii_digit() {
                    self.pos += 1;
                }
                let text = std::str::from_utf8(&self.s[start..self.pos]).unwrap_or("");
                let n: u64 = match text.parse() {
                    Ok(n) => n,
                    Err(_) => return self.err("integer too large"),
                };
                // Python 2 long suffix, as in `(3L, 4L)`.
                if self.s.get(self.pos) == Some(&b'L') {
                    self.pos += 1;
                }
                Ok(Lit::Int(n))
            }
            Some(_) => {
                let start = self.pos;
                while self.pos < self.s.len() && self.s[self.pos].is_ascii_alphabetic() {
                    self.pos += 1;
                }
                match &self.s[start..self.pos] {
                    b"True" => Ok(Lit::Bool(true)),
                    b"False" => Ok(Lit::Bool(false)),
                    b"None" => Ok(Lit::None),
                    _ => {
                        self.pos = start;
                        self.err("unexpected character")
                    }
                }
            }
        };
        self.depth -= 1;
        v
    }

    fn seq(&mut self, close: u8, dict: bool) -> Result<Lit, String> {
        self.pos += 1; // opening bracket
        let mut items = Vec::new();
        let mut pairs = Vec::new();
        loop {
            if self.peek() == Some(close) {
                self.pos += 1;
                break;
            }
            let v = self.value()?;
            if dict {
                if self.peek() != Some(b':') {
                    return self.err("expected ':'");
                }
                self.pos += 1;
                let w = self.value()?;
                pairs.push((v, w));
            } else {
                items.push(v);
            }
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(c) if c == close => {}
                None => return self.err("unexpected end"),
                Some(_) => return self.err("expected ',' or a closing bracket"),
            }
        }
        Ok(if dict {
            Lit::Dict(pairs)
        } else {
            Lit::Seq(items)
        })
    }
}

fn bad_header(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::BadHeader {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn escape_bytes(b: &[u8]) -> String {
    b.iter()
        .flat_map(|c| std::ascii::escape_default(*c))
        .map(char::from)
        .collect()
}

/// Parses the header of an in-memory `.npy` file.
///
/// # Errors
/// [`DataError::EmptyFile`], [`DataError::BadMagic`], [`DataError::BadHeader`].
pub fn parse_header(bytes: &[u8], path: &Path) -> Result<NpyHeader, DataError> {
    let (major, start, end) = header_span(bytes, path)?;
    let pairs = header_dict(&bytes[start..end], major, path)?;
    let (descr, fortran, shape) = header_entries(pairs, path)?;
    Ok(NpyHeader {
        dtype: header_dtype(descr, path)?,
        fortran_order: header_fortran(fortran, path)?,
        shape: header_shape(shape, path)?,
        data_offset: end,
    })
}

/// Checks the magic and preamble; returns the format's major version and the
/// byte range of the header text.
fn header_span(bytes: &[u8], path: &Path) -> Result<(u8, usize, usize), DataError> {
    if bytes.is_empty() {
        return Err(DataError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        let n = bytes.len().min(MAGIC.len());
        return Err(DataError::BadMagic {
            path: path.to_path_buf(),
            found: escape_bytes(&bytes[..n]),
        });
    }
    if bytes.len() < 10 {
        return Err(bad_header(
            path,
            format!("file ends after {} bytes, inside the preamble", bytes.len()),
        ));
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (len, start): (usize, usize) = match major {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad_header(path, "file ends inside the header length"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        _ => {
            return Err(bad_header(
                path,
                format!("unsupported format version {major}.{minor} (expected 1.0, 2.0 or 3.0)"),
            ))
        }
    };
    let end = start
        .checked_add(len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            bad_header(
                path,
                format!(
                    "header length {len} runs past the end of the file ({} bytes)",
                    bytes.len()
                ),
            )
        })?;
    Ok((major, start, end))
}

/// Parses the header text as one Python dictionary literal.
fn header_dict(text: &[u8], major: u8, path: &Path) -> Result<Vec<(Lit, Lit)>, DataError> {
    if major < 3 && !text.is_ascii() {
        return Err(bad_header(path, "header is not ASCII"));
    }
    let mut p = LitParser {
        s: text,
        pos: 0,
        depth: 0,
    };
    let lit = p.value().map_err(|r| bad_header(path, r))?;
    if p.peek().is_some() {
        return Err(bad_header(
            path,
            format!(
                "unexpected text after the header dictionary at byte {}",
                p.pos
            ),
        ));
    }
    let Lit::Dict(pairs) = lit else {
        return Err(bad_header(path, "header is not a dictionary"));
    };
    Ok(pairs)
}

/// The header dictionary's `descr`, `fortran_order` and `shape` values.
type HeaderEntries = (Option<Lit>, Option<Lit>, Option<Lit>);

/// Sorts the dictionary's pairs into its three known keys.
fn header_entries(pairs: Vec<(Lit, Lit)>, path: &Path) -> Result<HeaderEntries, DataError> {
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    for (k, v) in pairs {
        let Lit::Str(k) = k else {
            return Err(bad_header(path, "header dictionary key is not a string"));
        };
        match k.as_str() {
            "descr" => descr = Some(v),
            "fortran_order" => fortran = Some(v),
            "shape" => shape = Some(v),
            other => return Err(bad_header(path, format!("unexpected key '{other}'"))),
        }
    }
    Ok((descr, fortran, shape))
}

fn header_dtype(descr: Option<Lit>, path: &Path) -> Result<String, DataError> {
    match descr {
        Some(Lit::Str(s)) => Ok(s),
        Some(Lit::Seq(_)) => Err(DataError::UnsupportedDtype {
            path: path.to_path_buf(),
            dtype: "[...]".into(),
            meaning: "structured record".into(),
            expected: "a plain numeric array",
        }),
        Some(_) => Err(bad_header(path, "'descr' is not a string")),
        None => Err(bad_header(path, "missing key 'descr'")),
    }
}

fn header_fortran(fortran: Option<Lit>, path: &Path) -> Result<bool, DataError> {
    match fortran {
        Some(Lit::Bool(b)) => Ok(b),
        Some(_) => Err(bad_header(path, "'fortran_order' is not True or False")),
        None => Err(bad_header(path, "missing key 'fortran_order'")),
    }
}

fn header_shape(shape: Option<Lit>, path: &Path) -> Result<Vec<usize>, DataError> {
    match shape {
        Some(Lit::Seq(items)) => {
            let mut out = Vec::with_capacity(items.len());
            for it in items {
                match it {
                    Lit::Int(n) => out.push(
                        usize::try_from(n)
                            .map_err(|_| bad_header(path, "shape entry too large"))?,
                    ),
                    _ => return Err(bad_header(path, "'shape' holds a non-integer")),
                }
            }
            Ok(out)
        }
        Some(_) => Err(bad_header(path, "'shape' is not a tuple")),
        None => Err(bad_header(path, "missing key 'shape'")),
    }
}

/// Reads only the header of a `.npy` file (dtype, order and shape).
///
/// # Errors
/// As [`parse_header`], plus [`DataError::NotFound`] and [`DataError::Io`].
pub fn read_header(path: &Path) -> Result<NpyHeader, DataError> {
    parse_header(&read_file(path)?, path)
}

/// Header, element type and the exact data bytes, after all checks.
fn checked<'b>(
    bytes: &'b [u8],
    path: &Path,
    accept: fn(Elem) -> bool,
    expected: &'static str,
) -> Result<(NpyHeader, Elem, bool, &'b [u8]), DataError> {
    let h = parse_header(bytes, path)?;
    let dt = parse_dtype(&h.dtype);
    let elem = match dt.elem {
        Ok(e) if accept(e) => e,
        Ok(e) => {
            let meaning = match e {
                Elem::F32 => "float32",
                Elem::F64 => "float64",
                Elem::I8 => "int8",
                Elem::I16 => "int16",
                Elem::I32 => "int32",
                Elem::I64 => "int64",
                Elem::U8 => "uint8",
                Elem::U16 => "uint16",
                Elem::U32 => "uint32",
            };
            return Err(DataError::UnsupportedDtype {
                path: path.to_path_buf(),
                dtype: h.dtype,
                meaning: meaning.into(),
                expected,
            });
        }
        Err(meaning) => {
            return Err(DataError::UnsupportedDtype {
                path: path.to_path_buf(),
                dtype: h.dtype,
                meaning,
                expected,
            })
        }
    };
    let count = h.shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let nbytes = count.and_then(|c| c.checked_mul(elem.size()));
    let found = (bytes.len() - h.data_offset) as u64;
    let Some(nbytes) = nbytes else {
        return Err(bad_header(
            path,
            format!("shape {} is too large", crate::error::fmt_shape(&h.shape)),
        ));
    };
    if (nbytes as u64) > found {
        return Err(DataError::Truncated {
            path: path.to_path_buf(),
            shape: h.shape,
            dtype: h.dtype,
            expected: nbytes as u64,
            found,
        });
    }
    if (nbytes as u64) < found {
        return Err(DataError::TrailingData {
            path: path.to_path_buf(),
            shape: h.shape,
            extra: found - nbytes as u64,
        });
    }
    let data = &bytes[h.data_offset..];
    Ok((h, elem, dt.big_endian, data))
}

macro_rules! decode {
    ($data:expr, $t:ty, $big:expr, $out:ty) => {{
        const N: usize = std::mem::size_of::<$t>();
        $data
            .chunks_exact(N)
            .map(|c| {
                let mut b = [0u8; N];
                b.copy_from_slice(c);
                (if $big {
                    <$t>::from_be_bytes(b)
                } else {
                    <$t>::from_le_bytes(b)
                }) as $out
            })
            .collect::<Vec<$out>>()
    }};
}

/// Reorders Fortran-ordered data to C order.
fn fortran_to_c<T: Copy>(data: Vec<T>, shape: &[usize]) -> Vec<T> {
    let nd = shape.len();
    let n = data.len();
    if nd < 2 || n == 0 {
        return data;
    }
    let mut stride = vec![1usize; nd];
    for k in 1..nd {
        stride[k] = stride[k - 1] * shape[k - 1];
    }
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; nd];
    let mut f = 0usize;
    for _ in 0..n {
        out.push(data[f]);
        let mut k = nd;
        while k > 0 {
            k -= 1;
            idx[k] += 1;
            f += stride[k];
            if idx[k] < shape[k] {
                break;
            }
            f -= stride[k] * shape[k];
            idx[k] = 0;
        }
    }
    out
}

/// The C-order multi-index of a flat position.
pub(crate) fn unravel(mut flat: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for k in (0..shape.len()).rev() {
        let d = shape[k].max(1);
        idx[k] = flat % d;
        flat /= d;
    }
    idx
}

/// Fails on the first NaN or infinity (C order).
pub(crate) fn check_finite(path: &Path, shape: &[usize], data: &[f64]) -> Result<(), DataError> {
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(DataError::NonFinite {
            path: path.to_path_buf(),
            index: unravel(i, shape),
            value: data[i],
        });
    }
    Ok(())
}

/// Decodes an in-memory `.npy` file as `f64` (see [`read_f64`]); `path` is only
/// used in error messages. Meant for fuzzing and for archive members.
///
/// # Errors
/// As [`read_f64`].
pub fn parse_f64(bytes: &[u8], path: &Path) -> Result<ArrayF64, DataError> {
    parse_f64_opts(bytes, path, false)
}

/// Fails on the first infinity (C order); NaN passes (it marks a missing value).
fn check_no_inf(path: &Path, shape: &[usize], data: &[f64]) -> Result<(), DataError> {
    if let Some(i) = data.iter().position(|v| v.is_infinite()) {
        return Err(DataError::NonFinite {
            path: path.to_path_buf(),
            index: unravel(i, shape),
            value: data[i],
        });
    }
    Ok(())
}

/// Reads a float `.npy` file like [`read_f64`], but lets NaN through: NaN marks
/// a missing value (a marker lost to occlusion). Infinities are still rejected.
///
/// # Shapes
/// As [`read_f64`].
///
/// # Errors
/// As [`read_f64`], with [`DataError::NonFinite`] for infinities only.
pub fn read_f64_with_missing(path: &Path) -> Result<ArrayF64, DataError> {
    parse_f64_opts(&read_file(path)?, path, true)
}

fn parse_f64_opts(bytes: &[u8], path: &Path, allow_nan: bool) -> Result<ArrayF64, DataError> {
    let (h, elem, big, data) = checked(
        bytes,
        path,
        Elem::is_float,
        "a float array (float32 or float64)",
    )?;
    let values = match elem {
        Elem::F32 => decode!(data, f32, big, f64),
        _ => decode!(data, f64, big, f64),
    };
    let values = if h.fortran_order {
        fortran_to_c(values, &h.shape)
    } else {
        values
    };
    if allow_nan {
        check_no_inf(path, &h.shape, &values)?;
    } else {
        check_finite(path, &h.shape, &values)?;
    }
    Ok(ArrayF64 {
        shape: h.shape,
        data: values,
    })
}

/// Decodes an in-memory `.npy` file as `i64` (see [`read_i64`]).
///
/// # Errors
/// As [`read_i64`].
pub fn parse_i64(bytes: &[u8], path: &Path) -> Result<(Vec<usize>, Vec<i64>), DataError> {
    let (h, elem, big, data) = checked(
        bytes,
        path,
        |e| !e.is_float(),
        "an integer array (int8, int16, int32, int64, uint8, uint16 or uint32)",
    )?;
    let values = match elem {
        Elem::I8 => decode!(data, i8, big, i64),
        Elem::I16 => decode!(data, i16, big, i64),
        Elem::I32 => decode!(data, i32, big, i64),
        Elem::U8 => decode!(data, u8, big, i64),
        Elem::U16 => decode!(data, u16, big, i64),
        Elem::U32 => decode!(data, u32, big, i64),
        _ => decode!(data, i64, big, i64),
    };
    let values = if h.fortran_order {
        fortran_to_c(values, &h.shape)
    } else {
        values
    };
    Ok((h.shape, values))
}

/// Reads a float `.npy` file into `f64`, C order.
///
/// # Shapes
/// Any shape, including 0-d; the result's `data.len()` is the product of `shape`.
///
/// # Errors
/// [`DataError::NotFound`], [`DataError::NotAFile`], [`DataError::EmptyFile`],
/// [`DataError::BadMagic`], [`DataError::BadHeader`] (broken or unparsable header),
/// [`DataError::UnsupportedDtype`] for integers, bools, complex, float16, strings
/// and structured types (naming the dtype), [`DataError::Truncated`] /
/// [`DataError::TrailingData`] when the data length disagrees with the header, and
/// [`DataError::NonFinite`] with the first offending multi-index.
pub fn read_f64(path: &Path) -> Result<ArrayF64, DataError> {
    parse_f64(&read_file(path)?, path)
}

/// Reads an integer `.npy` file into `i64`, C order; returns `(shape, data)`.
///
/// # Shapes
/// Any shape; `data.len()` is the product of `shape`.
///
/// # Errors
/// As [`read_f64`], except that floats are rejected with
/// [`DataError::UnsupportedDtype`] and there is no finiteness check; `uint64`
/// is rejected too (values could exceed `i64`).
pub fn read_i64(path: &Path) -> Result<(Vec<usize>, Vec<i64>), DataError> {
    parse_i64(&read_file(path)?, path)
}

/// The `.npy` header bytes (magic, version, length, padded dictionary).
fn header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    let shape_txt = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Version 1.0 has a 2-byte length; fall back to 2.0 for enormous headers.
    let (version, prefix) = if dict.len() + 11 + 64 <= usize::from(u16::MAX) {
        (1u8, 10usize)
    } else {
        (2u8, 12usize)
    };
    let unpadded = prefix + dict.len() + 1; // + '\n'
    let pad = (64 - unpadded % 64) % 64;
    let hlen = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(prefix + hlen);
    out.extend_from_slice(MAGIC);
    out.push(version);
    out.push(0);
    if version == 1 {
        out.extend_from_slice(&(hlen as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(hlen as u32).to_le_bytes());
    }
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    out
}

fn check_len(path: &Path, shape: &[usize], got: usize) -> Result<(), DataError> {
    let expected = shape.iter().product::<usize>();
    if expected != got {
        return Err(DataError::WriteShape {
            path: path.to_path_buf(),
            shape: shape.to_vec(),
            expected,
            got,
        });
    }
    Ok(())
}

/// Encodes an `f64` array as `.npy` bytes (`<f8`, C order).
///
/// # Errors
/// [`DataError::WriteShape`] when `data.len()` is not the product of `shape`
/// (`path` only names the target in the message).
pub fn encode_f64(path: &Path, shape: &[usize], data: &[f64]) -> Result<Vec<u8>, DataError> {
    check_len(path, shape, data.len())?;
    let mut out = header("<f8", shape);
    out.reserve(data.len() * 8);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// Writes an `f64` array as `.npy` (`<f8`, C order), atomically.
///
/// # Shapes
/// `data.len()` must equal the product of `shape`.
///
/// # Errors
/// [`DataError::WriteShape`] on a length mismatch, or as [`crate::write_atomic`].
pub fn write_f64(path: &Path, shape: &[usize], data: &[f64]) -> Result<(), DataError> {
    write_atomic(path, &encode_f64(path, shape, data)?)
}

/// Encodes an `f32` array as `.npy` bytes (little-endian, C order).
///
/// # Errors
/// [`DataError::WriteShape`] when `data.len()` is not the product of `shape`.
pub fn encode_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<Vec<u8>, DataError> {
    check_len(path, shape, data.len())?;
    let mut out = header("<f4", shape);
    out.reserve(data.len() * 4);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// Writes an `f32` array as `.npy` (`<f4`, C order), atomically.
///
/// # Shapes
/// `data.len()` must equal the product of `shape`.
///
/// # Errors
/// [`DataError::WriteShape`] on a length mismatch, or as [`crate::write_atomic`].
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), DataError> {
    check_len(path, shape, data.len())?;
    let mut out = header("<f4", shape);
    out.reserve(data.len() * 4);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    write_atomic(path, &out)
}

/// Encodes an `i64` array as `.npy` bytes (`<i8`, C order).
///
/// # Errors
/// [`DataError::WriteShape`] when `data.len()` is not the product of `shape`.
pub fn encode_i64(path: &Path, shape: &[usize], data: &[i64]) -> Result<Vec<u8>, DataError> {
    check_len(path, shape, data.len())?;
    let mut out = header("<i8", shape);
    out.reserve(data.len() * 8);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// Writes an `i64` array as `.npy` (`<i8`, C order), atomically.
///
/// # Shapes
/// `data.len()` must equal the product of `shape`.
///
/// # Errors
/// [`DataError::WriteShape`] on a length mismatch, or as [`crate::write_atomic`].
pub fn write_i64(path: &Path, shape: &[usize], data: &[i64]) -> Result<(), DataError> {
    write_atomic(path, &encode_i64(path, shape, data)?)
}

// ---------------------------------------------------------------------------
// .npz archives

fn npz_err(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::Npz {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn open_npz(path: &Path) -> Result<zip::ZipArchive<std::fs::File>, DataError> {
    check_file(path)?;
    let f = std::fs::File::open(path).map_err(|e| DataError::io(path, "read", e))?;
    zip::ZipArchive::new(f)
        .map_err(|e| npz_err(path, format!("not a readable .npz (zip) archive: {e}")))
}

/// The names of the arrays in an `.npz` archive (member names without `.npy`),
/// in archive order.
///
/// # Errors
/// [`DataError::NotFound`], [`DataError::EmptyFile`], [`DataError::Npz`] when
/// the file is not a zip archive.
pub fn npz_names(path: &Path) -> Result<Vec<String>, DataError> {
    let mut zip = open_npz(path)?;
    member_names(&mut zip, path)
}

/// Member names in archive order, without `.npy`.
fn member_names(
    zip: &mut zip::ZipArchive<std::fs::File>,
    path: &Path,
) -> Result<Vec<String>, DataError> {
    let mut names = Vec::with_capacity(zip.len());
    for i in 0..zip.len() {
        let f = zip
            .by_index_raw(i)
            .map_err(|e| npz_err(path, format!("corrupt archive entry {i}: {e}")))?;
        let n = f.name();
        names.push(n.strip_suffix(".npy").unwrap_or(n).to_string());
    }
    Ok(names)
}

/// The raw `.npy` bytes of one member and the path used in messages
/// (`archive.npz:name.npy`).
fn npz_member(path: &Path, name: &str) -> Result<(Vec<u8>, PathBuf), DataError> {
    use std::io::Read;
    let mut zip = open_npz(path)?;
    let member = if name.ends_with(".npy") {
        name.to_string()
    } else {
        format!("{name}.npy")
    };
    let shown = PathBuf::from(format!("{}:{member}", path.display()));
    if !zip.file_names().any(|n| n == member) {
        let names = member_names(&mut zip, path)?;
        return Err(npz_err(
            path,
            format!(
                "no array named '{name}' (archive holds: {})",
                names.join(", ")
            ),
        ));
    }
    let mut f = zip
        .by_name(&member)
        .map_err(|e| npz_err(&shown, format!("cannot open member: {e}")))?;
    // Reserve at most 16 MiB up front: the declared size is untrusted (the read
    // below grows the buffer only by the bytes that really arrive).
    let mut bytes = Vec::with_capacity(f.size().min(1 << 24) as usize);
    f.read_to_end(&mut bytes).map_err(|e| {
        npz_err(
            &shown,
            format!("cannot read member (corrupt archive?): {e}"),
        )
    })?;
    Ok((bytes, shown))
}

/// Reads one float array from an `.npz` archive (as written by `numpy.savez` or
/// `numpy.savez_compressed`); `name` may be given with or without `.npy`.
///
/// # Shapes
/// As [`read_f64`].
///
/// # Errors
/// [`DataError::Npz`] when the archive cannot be read or holds no such array
/// (listing the names it holds); otherwise as [`read_f64`], with the member
/// named `archive.npz:name.npy`.
pub fn read_npz_f64(path: &Path, name: &str) -> Result<ArrayF64, DataError> {
    let (bytes, shown) = npz_member(path, name)?;
    parse_f64(&bytes, &shown)
}

/// Reads one integer array from an `.npz` archive; returns `(shape, data)`.
///
/// # Errors
/// As [`read_npz_f64`] and [`read_i64`].
pub fn read_npz_i64(path: &Path, name: &str) -> Result<(Vec<usize>, Vec<i64>), DataError> {
    let (bytes, shown) = npz_member(path, name)?;
    parse_i64(&bytes, &shown)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::fmt_index;

    #[test]
    fn fortran_reorder_matches_definition() {
        // C-order array a[i][j][k] = 100 i + 10 j + k of shape (2, 3, 4); its
        // Fortran layout lists i fastest.
        let shape = [2usize, 3, 4];
        let mut f = Vec::new();
        for k in 0..4 {
            for j in 0..3 {
                for i in 0..2 {
                    f.push((100 * i + 10 * j + k) as i64);
                }
            }
        }
        let c = fortran_to_c(f, &shape);
        let mut expect = Vec::new();
        for i in 0..2 {
            for j in 0..3 {
                for k in 0..4 {
                    expect.push((100 * i + 10 * j + k) as i64);
                }
            }
        }
        assert_eq!(c, expect);
    }

    #[test]
    fn unravel_is_c_order() {
        assert_eq!(unravel(0, &[2, 3, 4]), vec![0, 0, 0]);
        assert_eq!(unravel(23, &[2, 3, 4]), vec![1, 2, 3]);
        assert_eq!(unravel(13, &[2, 3, 4]), vec![1, 0, 1]);
        assert_eq!(fmt_index(&unravel(13, &[2, 3, 4])), "[1, 0, 1]");
    }

    #[test]
    fn header_is_64_aligned_and_parses_back() {
        for shape in [
            vec![],
            vec![5],
            vec![2, 3],
            vec![7, 8, 3],
            vec![123456789, 3],
        ] {
            let h = header("<f8", &shape);
            assert_eq!(h.len() % 64, 0, "{shape:?}");
            assert_eq!(*h.last().unwrap(), b'\n');
            let p = parse_header(&h, Path::new("x.npy")).unwrap();
            assert_eq!(p.shape, shape);
            assert_eq!(p.dtype, "<f8");
            assert!(!p.fortran_order);
            assert_eq!(p.data_offset, h.len());
        }
    }

    #[test]
    fn dtype_words() {
        assert_eq!(parse_dtype("<c16").elem.unwrap_err(), "complex128");
        assert_eq!(parse_dtype("|b1").elem.unwrap_err(), "bool");
        assert_eq!(parse_dtype("<f2").elem.unwrap_err(), "float16");
        assert_eq!(parse_dtype(">f8").elem.unwrap(), Elem::F64);
        assert!(parse_dtype(">f8").big_endian);
        assert!(!parse_dtype("|u1").big_endian);
    }
}
