//! Property checks behind lasesom's `cargo fuzz` targets.
//!
//! Each `check_*` function takes arbitrary bytes, feeds them to one of the
//! parsers that read untrusted files, and panics (which libFuzzer reports as a
//! crash) when the parser panics, returns a result that breaks its documented
//! invariants, or fails with a message that does not name the file. The fuzz
//! targets in `fuzz_targets/` are one-line wrappers around these functions, and
//! `tests/regressions.rs` replays the committed corpus and the minimised crash
//! inputs through them with plain `cargo test` (no nightly, no libFuzzer): this
//! crate (`checks/Cargo.toml`) is a member of the root workspace, so the root's
//! `cargo test --workspace` (and CI) runs the replays. [`TARGETS`] maps every
//! `corpus/<target>/` and `regressions/<target>/` folder to its check.
//!
//! Memory is bounded by libFuzzer's `-malloc_limit_mb` / `-rss_limit_mb`
//! options (see `README.md`): a parser that allocates according to an announced
//! size instead of the bytes it actually has is reported as an out-of-memory
//! crash.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use lasesom_core::{Decoder, Encoder, Mat};
use lasesom_data::npy;
use lasesom_data::{pcd, ply};
use lasesom_nn::{Mlp, MlpDecoder, MlpEncoder, PointNetEncoder};

/// A fuzz target: its name and the check it runs on one input.
pub type Target = (&'static str, fn(&[u8]));

/// Every fuzz target's name (= its folder under `corpus/` and `regressions/`)
/// and the check it runs. The replay test fails for a folder that has no entry
/// here, so a new target's inputs cannot be left out of CI.
pub const TARGETS: &[Target] = &[
    ("npy", check_npy),
    ("ply", check_ply),
    ("pcd", check_pcd),
    ("mlp_json", check_mlp_json),
    ("npz", check_npz),
];

/// The check of the fuzz target `name`, if there is one.
pub fn check_for(name: &str) -> Option<fn(&[u8])> {
    TARGETS.iter().find(|(n, _)| *n == name).map(|&(_, c)| c)
}

/// The product of a shape, `None` on overflow.
fn product(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d))
}

/// Asserts that an error message names the file it is about.
fn names_file(msg: &str, path: &Path) {
    let p = path.display().to_string();
    assert!(
        msg.contains(&p),
        "error message does not name the file {p}: {msg}"
    );
}

/// `.npy` parsing: [`npy::parse_header`], [`npy::parse_f64`], [`npy::parse_i64`].
///
/// Checks: no panic; errors name the file; a parsed header's data offset lies
/// inside the input; a parsed array holds exactly `product(shape)` values, no
/// more than the input has bytes for, all finite (floats); floats and integers
/// are never both accepted; the result agrees with the header; and encoding the
/// result with the crate's own writer and parsing it again gives it back
/// unchanged.
pub fn check_npy(data: &[u8]) {
    let path = Path::new("fuzz.npy");
    let header = npy::parse_header(data, path);
    match &header {
        Ok(h) => {
            assert!(h.data_offset <= data.len(), "data offset past the end");
            assert!(h.data_offset >= 10, "data offset inside the preamble");
        }
        Err(e) => names_file(&e.to_string(), path),
    }
    let f = npy::parse_f64(data, path);
    match &f {
        Ok(a) => {
            let h = header.as_ref().expect("parse_f64 accepted a bad header");
            assert_eq!(h.shape, a.shape, "shape differs from the header");
            let n = product(&a.shape).expect("accepted a shape whose size overflows");
            assert_eq!(a.data.len(), n, "value count is not the shape's product");
            // float32 is the smallest accepted float: 4 bytes a value
            assert!(a.data.len() <= (data.len() - h.data_offset) / 4);
            assert!(
                a.data.iter().all(|v| v.is_finite()),
                "non-finite value accepted"
            );
            let bytes = npy::encode_f64(path, &a.shape, &a.data).expect("encode_f64");
            let back = npy::parse_f64(&bytes, path).expect("re-parsing our own f64 output");
            assert_eq!(&back, a, "f64 round trip changed the array");
        }
        Err(e) => names_file(&e.to_string(), path),
    }
    let i = npy::parse_i64(data, path);
    match &i {
        Ok((shape, v)) => {
            assert!(
                f.is_err(),
                "both float and integer parsers accepted the input"
            );
            let h = header.as_ref().expect("parse_i64 accepted a bad header");
            assert_eq!(&h.shape, shape, "shape differs from the header");
            let n = product(shape).expect("accepted a shape whose size overflows");
            assert_eq!(v.len(), n, "value count is not the shape's product");
            assert!(v.len() <= data.len() - h.data_offset);
            let bytes = npy::encode_i64(path, shape, v).expect("encode_i64");
            let back = npy::parse_i64(&bytes, path).expect("re-parsing our own i64 output");
            assert_eq!(
                &back,
                &(shape.clone(), v.clone()),
                "i64 round trip changed the array"
            );
        }
        Err(e) => names_file(&e.to_string(), path),
    }
}

/// A binary little-endian PLY with `double` x, y, z (what
/// [`ply::write_ply_binary`] writes), built in memory.
fn ply_binary(pts: &[[f64; 3]]) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\n\
         property double x\nproperty double y\nproperty double z\nend_header\n",
        pts.len()
    )
    .into_bytes();
    for p in pts {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// An ASCII PLY with shortest round-trip decimals (what [`ply::write_ply_ascii`]
/// writes), built in memory.
fn ply_ascii(pts: &[[f64; 3]]) -> Vec<u8> {
    use std::fmt::Write as _;
    let mut out = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\n\
         property double x\nproperty double y\nproperty double z\nend_header\n",
        pts.len()
    );
    for p in pts {
        let _ = writeln!(out, "{:?} {:?} {:?}", p[0], p[1], p[2]);
    }
    out.into_bytes()
}

/// PLY parsing: [`ply::parse_ply`].
///
/// Checks: no panic; errors name the file; every accepted point is finite; the
/// point count is bounded by the input size (≥ 3 bytes a vertex); and the
/// points survive a round trip through both the binary and the ASCII layout.
pub fn check_ply(data: &[u8]) {
    let path = Path::new("fuzz.ply");
    match ply::parse_ply(data, path) {
        Ok(pts) => {
            check_cloud_bounds(&pts, data);
            let bin = ply::parse_ply(&ply_binary(&pts), path).expect("re-parsing binary PLY");
            assert_eq!(bin, pts, "binary round trip changed the points");
            let asc = ply::parse_ply(&ply_ascii(&pts), path).expect("re-parsing ASCII PLY");
            assert_eq!(asc, pts, "ASCII round trip changed the points");
        }
        Err(e) => names_file(&e.to_string(), path),
    }
}

/// The invariants of every accepted point cloud: all coordinates finite, and
/// no more points than the input has bytes for (at least 3 bytes a point).
fn check_cloud_bounds(pts: &[[f64; 3]], data: &[u8]) {
    assert!(
        pts.iter().flatten().all(|v| v.is_finite()),
        "non-finite coordinate accepted"
    );
    assert!(
        pts.len().saturating_mul(3) <= data.len(),
        "more points than bytes"
    );
}

/// PCD parsing: [`pcd::parse_pcd`].
///
/// Checks: no panic; errors name the file; every accepted point is finite (NaN
/// points are dropped, infinities refused); the point count is bounded by the
/// input size (≥ 3 bytes a point); and the points survive a round trip through
/// both the binary and the ASCII layout.
pub fn check_pcd(data: &[u8]) {
    let path = Path::new("fuzz.pcd");
    match pcd::parse_pcd(data, path) {
        Ok(pts) => {
            check_cloud_bounds(&pts, data);
            let bin =
                pcd::parse_pcd(&pcd::encode_pcd_binary(&pts), path).expect("re-parsing binary PCD");
            assert_eq!(bin, pts, "binary round trip changed the points");
            let asc =
                pcd::parse_pcd(&pcd::encode_pcd_ascii(&pts), path).expect("re-parsing ASCII PCD");
            assert_eq!(asc, pts, "ASCII round trip changed the points");
        }
        Err(e) => names_file(&e.to_string(), path),
    }
}

/// Largest network the MLP check evaluates (the JSON is at most a few kB, so
/// only an activation-only network with an absurd declared `input_dim` can be
/// larger).
const MAX_EVAL_WIDTH: usize = 512;

/// A deterministic `rows × cols` batch with values in `[-1.5, 1.5]`.
fn batch(rows: usize, cols: usize) -> Mat {
    let data = (0..rows * cols)
        .map(|i| ((i * 7919 % 31) as f64) / 10.0 - 1.5)
        .collect();
    Mat { rows, cols, data }
}

/// True when `a` and `b` are equal, or both NaN.
fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// The largest width the network ever holds (input, each `Linear` output).
fn max_width(m: &Mlp) -> usize {
    m.layers()
        .iter()
        .filter_map(|l| match l {
            lasesom_nn::Layer::Linear { w, .. } => Some(w.rows),
            _ => None,
        })
        .chain([m.input_dim(), m.output_dim()])
        .max()
        .unwrap_or(0)
}

/// Checks a deserialised network: it can be rebuilt from its layers, it
/// serialises back to JSON that deserialises to the same network, and (when
/// small) its forward pass, cached forward pass, pullback and Jacobians have
/// the documented shapes and agree with each other.
fn check_valid_mlp(m: &Mlp) {
    assert!(m.input_dim() > 0);
    let again = Mlp::new(m.input_dim(), m.layers().to_vec()).expect("rebuilding from layers");
    assert_eq!(&again, m);
    assert_eq!(again.output_dim(), m.output_dim());
    let json = serde_json::to_vec(m).expect("serialising a valid MLP");
    let back: Mlp = serde_json::from_slice(&json).expect("re-parsing our own MLP JSON");
    assert_eq!(&back, m, "JSON round trip changed the MLP");
    if max_width(m) > MAX_EVAL_WIDTH {
        return;
    }
    let (k, d) = (m.input_dim(), m.output_dim());
    let z = batch(3, k);
    let y = m.forward(&z);
    assert_eq!((y.rows, y.cols, y.data.len()), (3, d, 3 * d));
    let cache = m.forward_with_cache(&z);
    assert_eq!(cache.rows(), 3);
    let yc = cache.output();
    assert_eq!((yc.rows, yc.cols), (3, d));
    for (a, b) in y.data.iter().zip(&yc.data) {
        assert!(
            same(*a, *b),
            "forward and forward_with_cache differ: {a} vs {b}"
        );
    }
    let v = batch(3, d);
    let g = m.vjp(&cache, &v);
    assert_eq!((g.rows, g.cols, g.data.len()), (3, k, 3 * k));
    let j = m.jacobian(&z);
    assert_eq!(j.len(), 3);
    for ji in &j {
        assert_eq!((ji.rows, ji.cols, ji.data.len()), (d, k, d * k));
    }
    let t = batch(3, k);
    let jt = m.jvp(&z, &t);
    assert_eq!((jt.rows, jt.cols), (3, d));
}

/// Checkpoint-style JSON: `serde_json` deserialisation of [`Mlp`],
/// [`MlpDecoder`], [`MlpEncoder`] and [`PointNetEncoder`] from the same bytes.
///
/// Checks: no panic whatever the JSON says (sizes that overflow, widths that do
/// not chain, non-finite numbers, wrong affine lengths must all be errors); a
/// value that deserialises is valid ([`check_valid_mlp`]), and the decoder and
/// encoders evaluate with the documented shapes.
pub fn check_mlp_json(data: &[u8]) {
    if let Ok(m) = serde_json::from_slice::<Mlp>(data) {
        check_valid_mlp(&m);
    }
    if let Ok(dec) = serde_json::from_slice::<MlpDecoder>(data) {
        check_valid_mlp(dec.mlp());
        let back: MlpDecoder =
            serde_json::from_slice(&serde_json::to_vec(&dec).unwrap()).expect("decoder round trip");
        assert_eq!(back, dec);
        if max_width(dec.mlp()) <= MAX_EVAL_WIDTH {
            let (k, d) = (dec.latent_dim(), dec.output_dim());
            let z = batch(2, k);
            let x = dec.decode(&z);
            assert_eq!((x.rows, x.cols), (2, d));
            let g = dec.pullback(&z, &batch(2, d));
            assert_eq!((g.rows, g.cols), (2, k));
            let j = dec.jacobian(&z);
            assert_eq!(j.len(), 2);
            assert!(j.iter().all(|m| (m.rows, m.cols) == (d, k)));
        }
    }
    if let Ok(enc) = serde_json::from_slice::<MlpEncoder>(data) {
        check_valid_mlp(enc.mlp());
        let back: MlpEncoder =
            serde_json::from_slice(&serde_json::to_vec(&enc).unwrap()).expect("encoder round trip");
        assert_eq!(back, enc);
        if max_width(enc.mlp()) <= MAX_EVAL_WIDTH {
            let q = enc.points_per_shape();
            let x = batch(2, 3 * q);
            let c = enc.encode_flat(&x).expect("encode_flat of the right width");
            assert_eq!((c.rows, c.cols), (2, enc.latent_dim()));
            assert!(enc.encode_flat(&batch(1, 3 * q + 1)).is_err());
        }
    }
    if let Ok(enc) = serde_json::from_slice::<PointNetEncoder>(data) {
        check_valid_mlp(enc.point_mlp());
        let back: PointNetEncoder = serde_json::from_slice(&serde_json::to_vec(&enc).unwrap())
            .expect("PointNet encoder round trip");
        assert_eq!(back, enc);
        if max_width(enc.point_mlp()) <= MAX_EVAL_WIDTH {
            let code = enc
                .encode_cloud(&[[0.1, -0.2, 0.3], [1.0, 0.5, -1.0]])
                .expect("encode_cloud of two points");
            assert_eq!(code.len(), enc.latent_dim());
            assert!(enc.encode_cloud(&[]).is_err());
        }
    }
}

/// The file the `.npz` check writes its input to: one per thread of a process
/// (the replay tests run in parallel threads), in `/dev/shm` when it exists (the
/// readers only take paths); removed again at the end of each check.
fn npz_path() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let dir = Path::new("/dev/shm");
        if dir.is_dir() {
            dir.to_path_buf()
        } else {
            std::env::temp_dir()
        }
    });
    let thread = format!("{:?}", std::thread::current().id());
    let thread: String = thread.chars().filter(char::is_ascii_digit).collect();
    dir.join(format!("lasesom-fuzz-{}-{thread}.npz", std::process::id()))
}

/// Array names every `.npz` input is also asked for (the anchors' decoder keys
/// and a typical data-set key), besides the names the archive lists.
const NPZ_NAMES: &[&str] = &["0.weight", "net.0.weight", "x"];

/// `.npz` reading: [`lasesom_nn::read_npz_array`] (npyz + zip, the weight
/// loader of [`lasesom_nn::mlp_from_torch_npz`]), and
/// [`npy::npz_names`] / [`npy::read_npz_f64`] / [`npy::read_npz_i64`] (zip +
/// this crate's `.npy` parser), on arbitrary bytes written to a file.
///
/// Checks: no panic; errors name the file; an accepted array holds exactly
/// `product(shape)` values (a shape whose product overflows must be an
/// error); and the two readers agree on the shape and values of a float array
/// that both accept.
pub fn check_npz(data: &[u8]) {
    let path_buf = npz_path();
    let path = path_buf.as_path();
    std::fs::write(path, data).expect("writing the fuzz input to a file");
    let mut names: Vec<String> = NPZ_NAMES.iter().map(|s| s.to_string()).collect();
    match npy::npz_names(path) {
        Ok(n) => names.extend(n.into_iter().take(4)),
        Err(e) => names_file(&e.to_string(), path),
    }
    for name in &names {
        let nn = lasesom_nn::read_npz_array(path, name);
        match &nn {
            Ok(a) => {
                let n = product(&a.shape).expect("accepted a shape whose size overflows");
                assert_eq!(a.data.len(), n, "value count is not the shape's product");
            }
            Err(e) => names_file(&e.to_string(), path),
        }
        let f = npy::read_npz_f64(path, name);
        match &f {
            Ok(a) => {
                let n = product(&a.shape).expect("accepted a shape whose size overflows");
                assert_eq!(a.data.len(), n, "value count is not the shape's product");
                assert!(a.data.iter().all(|v| v.is_finite()));
                // (a name ending in `.npy` means another member to npyz, which
                // always appends `.npy`, than to lasesom-data)
                if let (Ok(b), false) = (&nn, name.ends_with(".npy")) {
                    // lasesom-nn rejects Fortran order with several axes > 1,
                    // lasesom-data converts it; where both accept, they agree.
                    assert_eq!(
                        a.shape, b.shape,
                        "the two npz readers disagree on the shape"
                    );
                    for (x, y) in a.data.iter().zip(&b.data) {
                        assert!(same(*x, *y), "the two npz readers disagree: {x} vs {y}");
                    }
                }
            }
            Err(e) => names_file(&e.to_string(), path),
        }
        match npy::read_npz_i64(path, name) {
            Ok((shape, v)) => {
                assert!(
                    f.is_err(),
                    "both float and integer readers accepted the member"
                );
                let n = product(&shape).expect("accepted a shape whose size overflows");
                assert_eq!(v.len(), n, "value count is not the shape's product");
            }
            Err(e) => names_file(&e.to_string(), path),
        }
    }
    // (not reached after a crash, which leaves the input for inspection)
    let _ = std::fs::remove_file(path);
}
