//! Bad-input catalogue: the real `lasesom-train` and `lasesom-plan` binaries on
//! malformed inputs. Every case asserts a non-zero exit, a message on stderr that
//! names the offending file (or flag) and the problem, no panic (`panicked at`),
//! and no partial output: the `--out` folder is not created, or (when it existed)
//! holds exactly the same files with the same bytes as before.
//!
//! Fixtures (built once per test binary): a synthetic bar set (70 shapes of 8
//! markers, 7 classes), a PCA checkpoint and two marker-AE checkpoints (latent 3
//! and 2) trained on it, a PointNet-AE checkpoint (1 epoch on the bundled sheet
//! set), and a two-cluster set with its PCA checkpoint. Each case copies what it
//! breaks into its own temporary folder.
//!
//! | case | input | expected message (substrings) |
//! |---|---|---|
//! | `npy_wrong_magic` | `shapes.npy` starting `XXNUMPY` | `shapes.npy`, `wrong magic bytes` |
//! | `npy_broken_header` | header dict replaced by garbage | `shapes.npy`, `broken .npy header` |
//! | `npy_complex_dtype` | `<c16` shapes | `shapes.npy`, `unsupported dtype '<c16'`, `complex` |
//! | `npy_string_dtype` | `<U1` shapes | `shapes.npy`, `unicode string` |
//! | `npy_integer_shapes` | `<i4` shapes | `shapes.npy`, `expected a float array` |
//! | `npy_wrong_rank` | `(p, 24)` shapes | `shapes.npy`, `wrong rank` |
//! | `npy_last_axis_not_3` | `(p, 8, 4)` | `shapes.npy`, `last axis must have length 3` |
//! | `npy_nan` | NaN at `[3, 2, 1]` | `shapes.npy`, `non-finite value NaN at index [3, 2, 1]` |
//! | `npy_inf` | +inf at `[5, 0, 0]` | `shapes.npy`, `inf at index [5, 0, 0]` |
//! | `npy_zero_shapes` | `(0, 8, 3)` | `shapes.npy`, `contains zero shapes` |
//! | `npy_zero_points` | `(5, 0, 3)` | `shapes.npy`, `zero points` |
//! | `npy_truncated` | last 100 data bytes cut | `shapes.npy`, `truncated data` |
//! | `npy_trailing_bytes` | 16 bytes appended | `shapes.npy`, `unexpected bytes after the data` |
//! | `npy_empty_file` | 0-byte `shapes.npy` | `shapes.npy`, `file is empty` |
//! | `labels_wrong_length` | 67 labels for 70 shapes | `labels.npy`, `has 67 labels`, `70 shapes` |
//! | `label_out_of_range` | label 9 with 7 classes | `labels.npy`, `label 9 at index 7 is out of range` |
//! | `label_negative` | label −1 | `labels.npy`, `label -1 at index 7 is negative` |
//! | `labels_float_dtype` | `<f8` labels | `labels.npy`, `expected an integer array` |
//! | `classes_missing_line` | 6 lines in `classes.txt` for 7 classes | `classes.txt`, `names only 6 classes` |
//! | `ply_missing_property` | PLY frame without `z` | `000.ply`, `has no property 'z'` |
//! | `ply_truncated` | 5 vertices announced, 2 present | `000.ply`, `truncated PLY` |
//! | `data_folder_empty` | empty folder | folder, `no shape file` |
//! | `data_folder_ambiguous` | `shapes.npy` and `clouds.npy` | `ambiguous data set` |
//! | `data_missing` | non-existent `--data` | path, `does not exist` |
//! | `data_is_a_file` | `--data` names a file | path, `expected a folder` |
//! | `train_out_is_a_file` | `--out` names a file | path, `not a folder` |
//! | `train_out_parent_is_a_file` | `--out FILE/sub` | path, `cannot create output folder` |
//! | `train_bad_number_flag` | `--epochs abc` | `--epochs`, `invalid value 'abc'` |
//! | `train_zero_epochs` | `--epochs 0` | `--epochs must be at least 1` |
//! | `train_bad_lr` | `--lr -1` | `--lr must be positive` |
//! | `train_bad_batch` | `--batch 1` | `--batch must be at least 2` |
//! | `train_bad_val_fraction` | `--val-fraction 1.5` | `--val-fraction must be in [0, 1)` |
//! | `train_bad_harmonics` | `--harmonics 0` | `--harmonics must be in 1..=64` |
//! | `train_zero_latent` | `--latent 0` | `--latent`, `expected a positive integer K` |
//! | `train_auto_latent_for_ae` | `--latent auto:0.9` with marker-ae | `auto:F`, `only applies to --model pca` |
//! | `train_unknown_model` | `--model vae` | `--model`, `vae` |
//! | `pointnet_on_marker_data` | `--model pointnet-ae` on bars | `pointnet-ae needs point clouds` |
//! | `marker_ae_on_cloud_data` | `--model marker-ae` on clouds | `needs ordered markers` |
//! | `length_scale_without_pose` | `--pose none --pose-scale length` | `pose scale length needs ordered markers and a pose` |
//! | `length_scale_on_cloud_data` | `--pose-scale length` on clouds | `pose scale length needs`, `unordered clouds`, `sheet` |
//! | `unknown_pose_scale` | `--pose-scale huge` | `--pose-scale`, `expected none or length` |
//! | `resume_other_kind` | marker-ae `--resume` a PCA folder | `model.json`, `holds a pca model, cannot resume marker-ae` |
//! | `resume_other_seed` | `--resume` with another `--seed` | `model.json`, `trained with seed 3` |
//! | `resume_corrupt_record` | `resume.bin` with a flipped byte | `resume.bin`, `checksum mismatch` |
//! | `model_json_not_json` | `model.json` = `{not json` | `model.json`, `malformed` |
//! | `checkpoint_wrong_kind` | PCA `model.json` with `"kind": "marker-ae"` | `model.json`, `does not match its architecture` |
//! | `checkpoint_input_dim_edited` | `input_dim` 24 → 30 | `model.json`, `input_dim 30 disagrees` |
//! | `checkpoint_mismatched_weights` | latent-2 `weights.bpk` in a latent-3 folder | `weights.bpk`, `does not fit the architecture`, `encoder` |
//! | `weights_truncated` | `weights.bpk` cut to 3000 bytes | `weights.bpk`, `truncated` |
//! | `weights_bytes_flipped` | one flipped byte in the tensor data | `weights.bpk`, `checksum`, `report.json` |
//! | `pca_json_edited` | a number in `pca.json` changed | `pca.json`, `checksum` |
//! | `weights_missing` | `weights.bpk` deleted | `weights.bpk`, `cannot read` |
//! | `model_missing` | non-existent `--model` | path, `model.json` |
//! | `pointnet_checkpoint_on_bar_data` | PointNet AE used with bar data | `model.json`, `handles Cloud shapes, the data are Markers` |
//! | `marker_checkpoint_on_sheet_data` | marker AE used with sheet data | `model.json`, `handles Markers shapes, the data are Cloud` |
//! | `plan_index_out_of_range` | `--to 999999` | `--to 999999`, `index out of range` |
//! | `plan_start_equals_target` | `--from 3 --to 3` | `--from 3 and --to 3`, `same latent code` |
//! | `plan_disconnected_components` | two far clusters, `--k 2` | `not connected in the k=2 kNN graph` |
//! | `plan_shape_file_wrong_size` | 5-marker `.npy` for an 8-marker model | `bad5.npy`, `needs 8 points per shape, the data have 5` |
//! | `plan_shape_file_wrong_rank` | `(2, 8, 3)` `.npy` | `two.npy`, `expected a (points, 3) array` |
//! | `plan_shape_file_nan` | NaN in a shape file | `nan.npy`, `non-finite` |
//! | `plan_shape_file_unknown_type` | `.txt` shape file | `shape.txt`, `unknown shape file type` |
//! | `plan_endpoint_neither` | `--from nowhere` | `--from nowhere`, `neither a data-set index nor an existing shape file` |
//! | `plan_out_is_a_file` | `--out` names a file | path, `not a folder` |
//! | `plan_bad_steps` | `--steps 1` | `--steps must be at least 2` |
//! | `plan_bad_k` | `--k 0` | `--k 0: expected auto or a whole number ≥ 1` |
//! | `plan_existing_out_unchanged` | index out of range into a folder holding a file | folder unchanged |
//! | `classify_bad_k_values` | `--k-values 5..2` | `--k-values 5..2`, `expected 1 <= start <= end` |
//! | `classify_without_labels` | data set without `labels.npy` | `has no labels.npy` |
//! | `trace_without_trajectory` | data set without `traj_shapes.npy` | `has no trajectory` |
//! | `semantic_bad_delta` | `--delta -1` | `--delta must be positive and finite` |
//! | `simulate_bad_bar_scale` | `simulate --bar-scale 0` | `--bar-scale must be in (0, 10]` |
//! | `simulate_bad_traj_frames` | `simulate --traj-frames 2` | `--traj-frames must be at least 5` |
//! | `simulate_out_is_a_file` | `simulate --out FILE` | path, `not a folder` |
//! | `simulate_existing_set` | `simulate` onto a folder holding `bar/` | `bar already holds a data set`, `--force` |
//! | `pcd_missing_field` | PCD frame without `z` | `000.pcd`, `no field 'z'` |
//! | `pcd_binary_truncated` | 5 points announced, 2 present | `000.pcd`, `truncated PCD data` |
//! | `pcd_binary_compressed` | `DATA binary_compressed` | `000.pcd`, `unsupported PCD`, `binary_compressed` |
//! | `pcd_integer_coordinates` | `x` of `TYPE I` | `000.pcd`, `field 'x' must be TYPE F` |
//! | `pcd_points_not_width_times_height` | `POINTS 7`, `WIDTH 4`, `HEIGHT 2` | `000.pcd`, `POINTS 7 is not WIDTH 4 × HEIGHT 2` |
//! | `pcd_not_a_number` | ASCII value `one` | `000.pcd`, `field 'y' is not a number` |
//! | `pcd_mixed_with_ply_frames` | `frames/` with a `.pcd` and a `.ply` | `frames`, `mixes 1 .ply and 1 .pcd frames` |
//! | `plan_pcd_shape_file_truncated` | `--from cloud.pcd` cut short | `cloud.pcd`, `truncated PCD data` |
//! | `plan_shape_file_millimetres` | `--from` shape ×1000 | `mm.npy`, `bar length 50…`, `looks like millimetres; the model was trained in metres` |
//! | `plan_data_set_in_centimetres` | `--data` shapes ×100 | `shapes.npy shape 0`, `looks like centimetres` |
//! | `trace_frames_in_millimetres` | `traj_shapes.npy` ×1000 | `traj_shapes.npy frame 0`, `millimetres` |
//! | `missing_markers_default_error_suggests_policies` | a NaN marker, default `--missing error` | `shapes.npy`, `NaN at index [5, 2, 0]`, `--missing fill` |
//! | `missing_fill_too_few_markers` | 6 of 8 markers missing, `--missing fill` | `shapes.npy`, `filling shape 9`, `need at least 3 markers` |
//! | `missing_partly_nan_marker` | one axis NaN, `--missing fill` | `shapes.npy`, `marker 3 of shape 4 is partly NaN (y)` |
//! | `missing_drop_leaves_nothing` | every shape holed, `--missing drop` | `shapes.npy`, `every shape has a missing marker` |
//! | `missing_unknown_policy` | `--missing guess` | `--missing`, `guess` |
//! | `plan_shape_file_nan_under_drop` | NaN marker in `--from` with `--missing drop` | `hole.npy`, `--missing fill` |
//! | `batch_pairs_file_problems` | bad header, short row, no rows, empty value, missing file | `pairs.csv` / `none.csv`, the line and problem |
//! | `decode_codes_wrong_width` | 5-column codes for a 3-d model | `wide.npy`, `5 columns`, `3-d codes` |
//! | `decode_nan_codes` | a NaN code | `nan.npy`, `non-finite value NaN at row 1, column 2` |
//! | `decode_poses_other_length` | 3 poses for 2 codes | `3 poses for 2 codes` |
//! | `decode_poses_not_unit` | a quaternion of norm 2 | `badq.npy`, `row 0`, `unit quaternion` |
//! | `decode_codes_rank3` | codes of shape (1, 2, 3) | `rank3.npy`, `(codes, k) or (k,)` |
//! | `encode_missing_marker_file` | a NaN marker in `--shapes`, default `--missing error` | `hole.npy`, `NaN` |
//! | `predict_unlabelled_training_data` | `--train-data` without `labels.npy` | `labels.npy`, `predict needs labelled training shapes` |

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use lasesom_data::npy;

fn train_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lasesom-train"))
}

fn plan_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Every file under `p` with its bytes (`None` when `p` does not exist).
fn tree(p: &Path) -> Option<BTreeMap<PathBuf, Vec<u8>>> {
    if !p.exists() {
        return None;
    }
    let mut m = BTreeMap::new();
    if p.is_file() {
        m.insert(PathBuf::new(), std::fs::read(p).unwrap());
        return Some(m);
    }
    let mut stack = vec![p.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let e = e.unwrap().path();
            if e.is_dir() {
                m.insert(e.strip_prefix(p).unwrap().to_path_buf(), Vec::new());
                stack.push(e);
            } else {
                m.insert(
                    e.strip_prefix(p).unwrap().to_path_buf(),
                    std::fs::read(&e).unwrap(),
                );
            }
        }
    }
    Some(m)
}

/// Runs `c`, which writes to `out`, and checks the failure contract.
fn fails(mut c: Command, out: &Path, needles: &[&str]) -> String {
    let before = tree(out);
    let o = c.output().expect("spawn binary");
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(
        !stderr.contains("panicked at"),
        "binary panicked:\n{stderr}"
    );
    assert!(
        !o.status.success(),
        "command should have failed:\nstdout: {}\nstderr: {stderr}",
        String::from_utf8_lossy(&o.stdout)
    );
    // 1: our errors; 2: clap's argument errors
    assert!(
        matches!(o.status.code(), Some(1 | 2)),
        "exit status {:?}",
        o.status
    );
    for n in needles {
        assert!(stderr.contains(n), "stderr should mention {n:?}:\n{stderr}");
    }
    let after = tree(out);
    assert!(
        before == after,
        "{} changed: before {:?}, after {:?}\nstderr: {stderr}",
        out.display(),
        before.as_ref().map(|m| m.keys().collect::<Vec<_>>()),
        after.as_ref().map(|m| m.keys().collect::<Vec<_>>())
    );
    stderr
}

fn ok(mut c: Command) {
    let o = c.output().expect("spawn binary");
    assert!(
        o.status.success(),
        "command failed:\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

const P: usize = 70;
const Q: usize = 8;
const CLASSES: &str = "Line\nArch\nS\nHelix\nTwist\nWave\nHook\n";

/// 70 bars of 8 markers, class `i % 7`, smooth bends that grow with `i / 7`.
fn good_shapes() -> Vec<f64> {
    let mut v = Vec::with_capacity(P * Q * 3);
    for i in 0..P {
        let (c, a) = ((i % 7) as f64, 0.02 + 0.01 * (i / 7) as f64);
        for j in 0..Q {
            let t = j as f64 / (Q - 1) as f64;
            let w = std::f64::consts::PI * t * (1.0 + c % 3.0);
            v.push(0.5 * t);
            v.push(a * w.sin() + 0.001 * ((i * 7 + j) % 5) as f64);
            v.push(0.01 * c * t * t + a * 0.3 * (2.0 * w).cos());
        }
    }
    v
}

fn good_labels() -> Vec<i64> {
    (0..P as i64).map(|i| i % 7).collect()
}

/// Writes a data-set folder: `shapes.npy` bytes, optional labels and classes.
fn data_set(dir: &Path, shapes: &[u8], labels: Option<&[i64]>, classes: Option<&str>) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("shapes.npy"), shapes).unwrap();
    if let Some(l) = labels {
        npy::write_i64(&dir.join("labels.npy"), &[l.len()], l).unwrap();
    }
    if let Some(c) = classes {
        std::fs::write(dir.join("classes.txt"), c).unwrap();
    }
}

fn f64_npy(shape: &[usize], data: &[f64]) -> Vec<u8> {
    npy::encode_f64(Path::new("x.npy"), shape, data).unwrap()
}

fn good_npy() -> Vec<u8> {
    f64_npy(&[P, Q, 3], &good_shapes())
}

/// A `.npy` file with any `descr` (header padded to 64 bytes, version 1.0).
fn raw_npy(descr: &str, shape: &[usize], payload: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {tuple}, }}");
    while (10 + h.len() + 1) % 64 != 0 {
        h.push(' ');
    }
    h.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(h.len() as u16).to_le_bytes());
    b.extend_from_slice(h.as_bytes());
    b.extend_from_slice(payload);
    b
}

struct Fx {
    /// The synthetic bar set.
    data: PathBuf,
    pca: PathBuf,
    /// Marker AE, latent 3, seed 3.
    mae: PathBuf,
    /// Marker AE, latent 2.
    mae2: PathBuf,
    /// PointNet AE (1 epoch on the bundled sheet set).
    pn: PathBuf,
    /// Two far-apart clusters and its PCA model.
    clusters: PathBuf,
    clusters_pca: PathBuf,
}

fn fx() -> &'static Fx {
    static FX: OnceLock<Fx> = OnceLock::new();
    FX.get_or_init(|| {
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        remove_dead_fixtures(tmp);
        let root = tmp.join(format!("bad_inputs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let data = root.join("bar");
        data_set(&data, &good_npy(), Some(&good_labels()), Some(CLASSES));
        // two clusters 5 m apart
        let mut two = good_shapes()[..40 * Q * 3].to_vec();
        for s in 20..40 {
            for j in 0..Q {
                two[(s * Q + j) * 3] += 5.0;
            }
        }
        let clusters = root.join("clusters");
        data_set(&clusters, &f64_npy(&[40, Q, 3], &two), None, None);
        let f = Fx {
            pca: root.join("pca"),
            mae: root.join("mae"),
            mae2: root.join("mae2"),
            pn: root.join("pn"),
            clusters_pca: root.join("clusters_pca"),
            data,
            clusters,
        };
        let mut jobs: Vec<Command> = Vec::new();
        let mut c = train_bin();
        c.arg("--data")
            .arg(&f.data)
            .arg("--model=pca")
            .arg("--out")
            .arg(&f.pca);
        jobs.push(c);
        for (out, k) in [(&f.mae, "3"), (&f.mae2, "2")] {
            let mut c = train_bin();
            c.arg("--data").arg(&f.data).args([
                "--model=marker-ae",
                "--features=markers",
                "--epochs=2",
                "--batch=16",
                "--seed=3",
                "--latent",
                k,
                "--out",
            ]);
            c.arg(out);
            jobs.push(c);
        }
        let mut c = train_bin();
        c.arg("--data").arg(repo().join("datasets/sheet")).args([
            "--model=pointnet-ae",
            "--epochs=1",
            "--out",
        ]);
        c.arg(&f.pn);
        jobs.push(c);
        let mut c = train_bin();
        c.arg("--data")
            .arg(&f.clusters)
            // no pose normalisation: the clusters differ by a translation only,
            // which the default rigid pose would remove (one cluster)
            .args(["--model=pca", "--latent=3", "--pose=none", "--out"])
            .arg(&f.clusters_pca);
        jobs.push(c);
        std::thread::scope(|s| {
            for c in jobs {
                s.spawn(move || ok(c));
            }
        });
        f
    })
}

/// Removes the fixture folders of earlier runs whose process is gone (Linux).
fn remove_dead_fixtures(tmp: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    for e in std::fs::read_dir(tmp).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(pid) = name.strip_prefix("bad_inputs-") {
            if !Path::new("/proc").join(pid).exists() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// `lasesom-train --model pca` on `data`, writing `out`.
fn train_pca(data: &Path, out: &Path) -> Command {
    let mut c = train_bin();
    c.arg("--data")
        .arg(data)
        .arg("--model=pca")
        .arg("--out")
        .arg(out);
    c
}

/// A broken data set `t/d` with the given shapes bytes (good labels, classes):
/// PCA training must fail naming `shapes.npy` and `problem`.
fn bad_shapes(shapes: &[u8], problem: &[&str]) {
    let t = tmp();
    let d = t.path().join("d");
    data_set(&d, shapes, Some(&good_labels()), Some(CLASSES));
    let out = t.path().join("out");
    let mut needles = vec!["shapes.npy"];
    needles.extend_from_slice(problem);
    fails(train_pca(&d, &out), &out, &needles);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// `lasesom-plan classify` with `model` on the fixture bar set.
fn classify(model: &Path, data: &Path, out: &Path) -> Command {
    let mut c = plan_bin();
    c.arg("classify")
        .arg("--model")
        .arg(model)
        .arg("--data")
        .arg(data)
        .args(["--k-values", "1..3", "--out"])
        .arg(out);
    c
}

fn plan(model: &Path, data: &Path, from: &str, to: &str, out: &Path) -> Command {
    let mut c = plan_bin();
    c.arg("plan")
        .arg("--model")
        .arg(model)
        .arg("--data")
        .arg(data)
        .args(["--from", from, "--to", to, "--out"])
        .arg(out);
    c
}

// ---------------------------------------------------------------- npy files

#[test]
fn npy_wrong_magic() {
    let mut b = good_npy();
    b[..2].copy_from_slice(b"XX");
    bad_shapes(&b, &["wrong magic bytes"]);
}

#[test]
fn npy_broken_header() {
    let mut b = good_npy();
    b[10..18].copy_from_slice(b"{garbage");
    bad_shapes(&b, &["broken .npy header"]);
}

#[test]
fn npy_complex_dtype() {
    bad_shapes(
        &raw_npy("<c16", &[P, Q, 3], &vec![0u8; P * Q * 3 * 16]),
        &["unsupported dtype '<c16'", "complex"],
    );
}

#[test]
fn npy_string_dtype() {
    bad_shapes(
        &raw_npy("<U1", &[P, Q, 3], &vec![0u8; P * Q * 3 * 4]),
        &["unicode string"],
    );
}

#[test]
fn npy_integer_shapes() {
    bad_shapes(
        &raw_npy("<i4", &[P, Q, 3], &vec![0u8; P * Q * 3 * 4]),
        &["'<i4'", "expected a float array"],
    );
}

#[test]
fn npy_wrong_rank() {
    bad_shapes(&f64_npy(&[P, Q * 3], &good_shapes()), &["wrong rank"]);
}

#[test]
fn npy_last_axis_not_3() {
    bad_shapes(
        &f64_npy(&[P, 6, 4], &good_shapes()),
        &["last axis must have length 3"],
    );
}

#[test]
fn npy_nan() {
    let mut v = good_shapes();
    v[(3 * Q + 2) * 3 + 1] = f64::NAN;
    bad_shapes(
        &f64_npy(&[P, Q, 3], &v),
        &["non-finite value NaN at index [3, 2, 1]"],
    );
}

#[test]
fn npy_inf() {
    let mut v = good_shapes();
    v[5 * Q * 3] = f64::INFINITY;
    bad_shapes(&f64_npy(&[P, Q, 3], &v), &["inf at index [5, 0, 0]"]);
}

#[test]
fn npy_zero_shapes() {
    bad_shapes(&f64_npy(&[0, Q, 3], &[]), &["contains zero shapes"]);
}

#[test]
fn npy_zero_points() {
    bad_shapes(&f64_npy(&[5, 0, 3], &[]), &["zero points"]);
}

#[test]
fn npy_truncated() {
    let b = good_npy();
    bad_shapes(&b[..b.len() - 100], &["truncated data"]);
}

#[test]
fn npy_trailing_bytes() {
    let mut b = good_npy();
    b.extend_from_slice(&[0u8; 16]);
    bad_shapes(&b, &["unexpected bytes after the data"]);
}

#[test]
fn npy_empty_file() {
    bad_shapes(&[], &["file is empty"]);
}

// ---------------------------------------------------------------- labels, classes

fn bad_labels(labels: &[u8], classes: &str, needles: &[&str]) {
    let t = tmp();
    let d = t.path().join("d");
    data_set(&d, &good_npy(), None, Some(classes));
    std::fs::write(d.join("labels.npy"), labels).unwrap();
    let out = t.path().join("out");
    fails(train_pca(&d, &out), &out, needles);
}

fn i64_npy(v: &[i64]) -> Vec<u8> {
    npy::encode_i64(Path::new("l.npy"), &[v.len()], v).unwrap()
}

#[test]
fn labels_wrong_length() {
    bad_labels(
        &i64_npy(&good_labels()[..67]),
        CLASSES,
        &["labels.npy", "has 67 labels", "70 shapes"],
    );
}

#[test]
fn label_out_of_range() {
    let mut l = good_labels();
    l[7] = 9;
    bad_labels(
        &i64_npy(&l),
        CLASSES,
        &[
            "labels.npy",
            "label 9 at index 7 is out of range",
            "classes.txt",
        ],
    );
}

#[test]
fn label_negative() {
    let mut l = good_labels();
    l[7] = -1;
    bad_labels(
        &i64_npy(&l),
        CLASSES,
        &["labels.npy", "label -1 at index 7 is negative"],
    );
}

#[test]
fn labels_float_dtype() {
    let l: Vec<f64> = good_labels().iter().map(|&v| v as f64).collect();
    bad_labels(
        &f64_npy(&[P], &l),
        CLASSES,
        &["labels.npy", "'<f8'", "expected an integer array"],
    );
}

#[test]
fn classes_missing_line() {
    let six: String = CLASSES.lines().take(6).map(|l| format!("{l}\n")).collect();
    bad_labels(
        &i64_npy(&good_labels()),
        &six,
        &["classes.txt", "names only 6 classes", "label 6"],
    );
}

// ---------------------------------------------------------------- PLY, folders

fn ply_set(text: &str) -> (tempfile::TempDir, PathBuf) {
    let t = tmp();
    let d = t.path().join("d");
    std::fs::create_dir_all(d.join("frames")).unwrap();
    std::fs::write(d.join("frames/000.ply"), text).unwrap();
    (t, d)
}

fn train_pn(data: &Path, out: &Path) -> Command {
    let mut c = train_bin();
    c.arg("--data")
        .arg(data)
        .args(["--model=pointnet-ae", "--epochs=1", "--out"])
        .arg(out);
    c
}

#[test]
fn ply_missing_property() {
    let (t, d) = ply_set(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nend_header\n0 0\n1 1\n2 2\n",
    );
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["000.ply", "has no property 'z'"],
    );
}

#[test]
fn ply_truncated() {
    let (t, d) = ply_set(
        "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 1 1\n",
    );
    let out = t.path().join("out");
    fails(train_pn(&d, &out), &out, &["000.ply", "truncated PLY"]);
}

#[test]
fn data_folder_empty() {
    let t = tmp();
    let d = t.path().join("empty");
    std::fs::create_dir(&d).unwrap();
    let out = t.path().join("out");
    fails(train_pca(&d, &out), &out, &["empty", "no shape file"]);
}

#[test]
fn data_folder_ambiguous() {
    let t = tmp();
    let d = t.path().join("d");
    data_set(&d, &good_npy(), None, None);
    npy::write_f64(&d.join("clouds.npy"), &[2, 4, 3], &[0.0; 24]).unwrap();
    let out = t.path().join("out");
    fails(
        train_pca(&d, &out),
        &out,
        &["ambiguous data set", "shapes.npy", "clouds.npy"],
    );
}

#[test]
fn data_missing() {
    let t = tmp();
    let d = t.path().join("no_such_data");
    let out = t.path().join("out");
    fails(
        train_pca(&d, &out),
        &out,
        &["no_such_data", "does not exist"],
    );
}

#[test]
fn data_is_a_file() {
    let t = tmp();
    let d = t.path().join("shapes_file");
    std::fs::write(&d, good_npy()).unwrap();
    let out = t.path().join("out");
    fails(
        train_pca(&d, &out),
        &out,
        &["shapes_file", "expected a folder"],
    );
}

// ---------------------------------------------------------------- training flags and outputs

#[test]
fn train_out_is_a_file() {
    let t = tmp();
    let out = t.path().join("out_file");
    std::fs::write(&out, b"keep me").unwrap();
    fails(
        train_pca(&fx().data, &out),
        &out,
        &["out_file", "not a folder"],
    );
}

#[test]
fn train_out_parent_is_a_file() {
    let t = tmp();
    let file = t.path().join("plain");
    std::fs::write(&file, b"keep me").unwrap();
    let out = file.join("sub");
    fails(
        train_pca(&fx().data, &out),
        &file,
        &["plain/sub", "cannot create output folder"],
    );
}

fn train_flags(flags: &[&str], needles: &[&str]) {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = train_bin();
    c.arg("--data")
        .arg(&fx().data)
        .args(flags)
        .arg("--out")
        .arg(&out);
    fails(c, &out, needles);
}

#[test]
fn train_bad_number_flag() {
    train_flags(
        &["--model=marker-ae", "--epochs", "abc"],
        &["--epochs", "invalid value 'abc'"],
    );
}

#[test]
fn train_zero_epochs() {
    train_flags(
        &["--model=marker-ae", "--epochs", "0"],
        &["--epochs must be at least 1"],
    );
}

#[test]
fn train_bad_lr() {
    train_flags(
        &["--model=marker-ae", "--lr=-1"],
        &["--lr must be positive and finite"],
    );
}

#[test]
fn train_bad_batch() {
    train_flags(
        &["--model=marker-ae", "--batch", "1"],
        &["--batch must be at least 2"],
    );
}

#[test]
fn train_bad_val_fraction() {
    train_flags(
        &["--model=marker-ae", "--val-fraction", "1.5"],
        &["--val-fraction must be in [0, 1)", "1.5"],
    );
}

#[test]
fn train_bad_harmonics() {
    train_flags(&["--harmonics", "0"], &["--harmonics must be in 1..=64"]);
}

#[test]
fn train_zero_latent() {
    train_flags(
        &["--latent", "0"],
        &["--latent", "expected a positive integer K"],
    );
}

#[test]
fn train_auto_latent_for_ae() {
    train_flags(
        &["--model=marker-ae", "--latent", "auto:0.9"],
        &["auto:F", "only applies to --model pca"],
    );
}

#[test]
fn train_unknown_model() {
    train_flags(&["--model", "vae"], &["--model", "vae"]);
}

#[test]
fn pointnet_on_marker_data() {
    train_flags(
        &["--model=pointnet-ae", "--epochs=1"],
        &["pointnet-ae needs point clouds", "bar"],
    );
}

#[test]
fn marker_ae_on_cloud_data() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = train_bin();
    c.arg("--data")
        .arg(repo().join("datasets/sheet"))
        .args(["--model=marker-ae", "--epochs=1", "--out"])
        .arg(&out);
    fails(c, &out, &["needs ordered markers", "sheet"]);
}

#[test]
fn length_scale_without_pose() {
    train_flags(
        &["--model=pca", "--pose=none", "--pose-scale=length"],
        &["pose scale length needs ordered markers and a pose"],
    );
}

#[test]
fn length_scale_on_cloud_data() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = train_bin();
    c.arg("--data")
        .arg(repo().join("datasets/sheet"))
        .args([
            "--model=pointnet-ae",
            "--epochs=1",
            "--pose-scale=length",
            "--out",
        ])
        .arg(&out);
    fails(
        c,
        &out,
        &["pose scale length needs", "unordered clouds", "sheet"],
    );
}

#[test]
fn unknown_pose_scale() {
    train_flags(
        &["--model=pca", "--pose-scale=huge"],
        &["--pose-scale", "expected none or length"],
    );
}

fn resume_cmd(from: &Path, out: &Path, seed: &str) -> Command {
    let mut c = train_bin();
    c.arg("--data")
        .arg(&fx().data)
        .args([
            "--model=marker-ae",
            "--features=markers",
            "--epochs=3",
            "--batch=16",
            "--latent=3",
            "--seed",
            seed,
            "--resume",
        ])
        .arg(from)
        .arg("--out")
        .arg(out);
    c
}

#[test]
fn resume_other_kind() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        resume_cmd(&fx().pca, &out, "3"),
        &out,
        &[
            "pca/model.json",
            "holds a pca model, cannot resume marker-ae",
        ],
    );
}

#[test]
fn resume_other_seed() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        resume_cmd(&fx().mae, &out, "4"),
        &out,
        &["mae/model.json", "trained with seed 3, this run has seed 4"],
    );
}

#[test]
fn resume_corrupt_record() {
    let t = tmp();
    let ck = t.path().join("ck");
    copy_dir(&fx().mae, &ck);
    let mut b = std::fs::read(ck.join("resume.bin")).unwrap();
    let i = b.len() / 2;
    b[i] ^= 0x10;
    std::fs::write(ck.join("resume.bin"), b).unwrap();
    fails(
        resume_cmd(&ck, &ck, "3"),
        &ck,
        &["resume.bin", "checksum mismatch"],
    );
}

// ---------------------------------------------------------------- checkpoints

/// A copy of `src` in a fresh folder, changed by `edit`, used by `classify`.
fn bad_checkpoint(src: &Path, edit: impl FnOnce(&Path), needles: &[&str]) {
    let t = tmp();
    let ck = t.path().join("ck");
    copy_dir(src, &ck);
    edit(&ck);
    let out = t.path().join("out");
    fails(classify(&ck, &fx().data, &out), &out, needles);
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

#[test]
fn model_json_not_json() {
    bad_checkpoint(
        &fx().mae,
        |ck| std::fs::write(ck.join("model.json"), "{not json").unwrap(),
        &["ck/model.json", "malformed"],
    );
}

#[test]
fn checkpoint_wrong_kind() {
    bad_checkpoint(
        &fx().pca,
        |ck| edit_json(&ck.join("model.json"), |v| v["kind"] = "marker-ae".into()),
        &[
            "ck/model.json",
            "kind marker-ae does not match its architecture",
        ],
    );
}

#[test]
fn checkpoint_input_dim_edited() {
    bad_checkpoint(
        &fx().mae,
        |ck| edit_json(&ck.join("model.json"), |v| v["input_dim"] = 30.into()),
        &["ck/model.json", "input_dim 30 disagrees"],
    );
}

#[test]
fn checkpoint_mismatched_weights() {
    bad_checkpoint(
        &fx().mae,
        |ck| {
            std::fs::copy(fx().mae2.join("weights.bpk"), ck.join("weights.bpk")).unwrap();
            std::fs::remove_file(ck.join("report.json")).unwrap();
        },
        &["ck/weights.bpk", "does not fit the architecture", "encoder"],
    );
}

#[test]
fn weights_truncated() {
    bad_checkpoint(
        &fx().mae,
        |ck| {
            let b = std::fs::read(ck.join("weights.bpk")).unwrap();
            std::fs::write(ck.join("weights.bpk"), &b[..3000]).unwrap();
            std::fs::remove_file(ck.join("report.json")).unwrap();
        },
        &["ck/weights.bpk", "truncated"],
    );
}

#[test]
fn weights_bytes_flipped() {
    bad_checkpoint(
        &fx().mae,
        |ck| {
            let mut b = std::fs::read(ck.join("weights.bpk")).unwrap();
            let i = b.len() - 9; // inside the last tensor's data
            b[i] ^= 0x01;
            std::fs::write(ck.join("weights.bpk"), b).unwrap();
        },
        &["ck/weights.bpk", "corrupt", "checksum", "report.json"],
    );
}

#[test]
fn pca_json_edited() {
    bad_checkpoint(
        &fx().pca,
        |ck| {
            edit_json(&ck.join("pca.json"), |v| {
                let m = v["mean"][0].as_f64().unwrap();
                v["mean"][0] = (m + 0.25).into();
            })
        },
        &["ck/pca.json", "checksum"],
    );
}

#[test]
fn weights_missing() {
    bad_checkpoint(
        &fx().mae,
        |ck| std::fs::remove_file(ck.join("weights.bpk")).unwrap(),
        &["ck/weights.bpk", "cannot read"],
    );
}

#[test]
fn model_missing() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        classify(&t.path().join("no_model"), &fx().data, &out),
        &out,
        &["no_model/model.json", "cannot read"],
    );
}

#[test]
fn pointnet_checkpoint_on_bar_data() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        classify(&fx().pn, &fx().data, &out),
        &out,
        &[
            "pn/model.json",
            "handles Cloud shapes, the data are Markers",
        ],
    );
}

#[test]
fn marker_checkpoint_on_sheet_data() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &repo().join("datasets/sheet"), "0", "1", &out),
        &out,
        &[
            "mae/model.json",
            "handles Markers shapes, the data are Cloud",
        ],
    );
}

// ---------------------------------------------------------------- planning

#[test]
fn plan_index_out_of_range() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, "0", "999999", &out),
        &out,
        &["--to 999999", "index out of range", "70 shapes"],
    );
}

#[test]
fn plan_start_equals_target() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, "3", "3", &out),
        &out,
        &["--from 3 and --to 3", "same latent code"],
    );
}

#[test]
fn plan_disconnected_components() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = plan(&fx().clusters_pca, &fx().clusters, "0", "30", &out);
    c.args(["--k", "2", "--edge", "euclidean"]);
    fails(
        c,
        &out,
        &["start node 0 and target node 30 are not connected in the k=2 kNN graph"],
    );
}

fn shape_file(t: &Path, name: &str, bytes: &[u8]) -> String {
    let p = t.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn plan_shape_file_wrong_size() {
    let t = tmp();
    let f = shape_file(
        t.path(),
        "bad5.npy",
        &f64_npy(&[5, 3], &good_shapes()[..15]),
    );
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, &f, "4", &out),
        &out,
        &["bad5.npy", "needs 8 points per shape, the data have 5"],
    );
}

#[test]
fn plan_shape_file_wrong_rank() {
    let t = tmp();
    let f = shape_file(
        t.path(),
        "two.npy",
        &f64_npy(&[2, Q, 3], &good_shapes()[..2 * Q * 3]),
    );
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, "4", &f, &out),
        &out,
        &["two.npy", "expected a (points, 3) array"],
    );
}

#[test]
fn plan_shape_file_nan() {
    let t = tmp();
    let mut v = good_shapes()[..Q * 3].to_vec();
    v[4] = f64::NAN;
    let f = shape_file(t.path(), "nan.npy", &f64_npy(&[Q, 3], &v));
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, &f, "4", &out),
        &out,
        &["nan.npy", "non-finite"],
    );
}

#[test]
fn plan_shape_file_unknown_type() {
    let t = tmp();
    let f = shape_file(t.path(), "shape.txt", b"0 0 0\n");
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, &f, "4", &out),
        &out,
        &["shape.txt", "unknown shape file type"],
    );
}

#[test]
fn plan_endpoint_neither() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, "nowhere", "4", &out),
        &out,
        &[
            "--from nowhere",
            "neither a data-set index nor an existing shape file",
        ],
    );
}

#[test]
fn plan_out_is_a_file() {
    let t = tmp();
    let out = t.path().join("out_file");
    std::fs::write(&out, b"keep me").unwrap();
    fails(
        plan(&fx().mae, &fx().data, "0", "4", &out),
        &out,
        &["out_file", "not a folder"],
    );
}

#[test]
fn plan_bad_steps() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = plan(&fx().mae, &fx().data, "0", "4", &out);
    c.args(["--steps", "1"]);
    fails(c, &out, &["--steps must be at least 2"]);
}

#[test]
fn plan_bad_k() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = plan(&fx().mae, &fx().data, "0", "4", &out);
    c.args(["--k", "0"]);
    fails(c, &out, &["--k 0: expected auto or a whole number ≥ 1"]);
}

#[test]
fn plan_existing_out_unchanged() {
    let t = tmp();
    let out = t.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    fails(
        plan(&fx().mae, &fx().data, "0", "999999", &out),
        &out,
        &["index out of range"],
    );
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"mine");
}

#[test]
fn classify_bad_k_values() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = plan_bin();
    c.arg("classify")
        .arg("--model")
        .arg(&fx().pca)
        .arg("--data")
        .arg(&fx().data)
        .args(["--k-values", "5..2", "--out"])
        .arg(&out);
    fails(c, &out, &["--k-values 5..2", "expected 1 <= start <= end"]);
}

#[test]
fn classify_without_labels() {
    let t = tmp();
    let d = t.path().join("nolabels");
    data_set(&d, &good_npy(), None, None);
    let out = t.path().join("out");
    fails(
        classify(&fx().pca, &d, &out),
        &out,
        &["nolabels", "has no labels.npy"],
    );
}

#[test]
fn trace_without_trajectory() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = plan_bin();
    c.arg("trace")
        .arg("--model")
        .arg(&fx().pca)
        .arg("--data")
        .arg(&fx().data)
        .arg("--out")
        .arg(&out);
    fails(c, &out, &["has no trajectory", "traj_shapes.npy"]);
}

#[test]
fn semantic_bad_delta() {
    let t = tmp();
    let out = t.path().join("out");
    let mut c = plan_bin();
    c.arg("semantic")
        .arg("--model")
        .arg(&fx().pca)
        .arg("--data")
        .arg(&fx().data)
        .args(["--delta=-1", "--out"])
        .arg(&out);
    fails(c, &out, &["--delta must be positive and finite"]);
}

// ---------------------------------------------------------------- simulate

fn simulate(out: &Path, extra: &[&str]) -> Command {
    let mut c = train_bin();
    c.args(["simulate", "--set", "bar", "--out"])
        .arg(out)
        .args(extra);
    if !extra.contains(&"--bar-scale") {
        c.args(["--bar-scale", "0.01"]);
    }
    c
}

#[test]
fn simulate_bad_bar_scale() {
    let t = tmp();
    let out = t.path().join("sim");
    fails(
        simulate(&out, &["--bar-scale", "0"]),
        &out,
        &["--bar-scale must be in (0, 10]"],
    );
}

#[test]
fn simulate_bad_traj_frames() {
    let t = tmp();
    let out = t.path().join("sim");
    fails(
        simulate(&out, &["--traj-frames", "2"]),
        &out,
        &["--traj-frames must be at least 5", "got 2"],
    );
}

#[test]
fn simulate_out_is_a_file() {
    let t = tmp();
    let out = t.path().join("sim_file");
    std::fs::write(&out, b"keep me").unwrap();
    fails(simulate(&out, &[]), &out, &["sim_file", "not a folder"]);
}

#[test]
fn simulate_existing_set() {
    let t = tmp();
    let out = t.path().join("sim");
    std::fs::create_dir_all(out.join("bar")).unwrap();
    std::fs::write(out.join("bar/mine.txt"), b"mine").unwrap();
    fails(
        simulate(&out, &["--traj-frames", "10"]),
        &out,
        &["bar already holds a data set", "--force"],
    );
}

// ------------------------------------------- inputs from real rigs (issue 16)

fn pcd_set(name: &str, bytes: &[u8]) -> (tempfile::TempDir, PathBuf) {
    let t = tmp();
    let d = t.path().join("d");
    std::fs::create_dir_all(d.join("frames")).unwrap();
    std::fs::write(d.join("frames").join(name), bytes).unwrap();
    (t, d)
}

fn pcd_header(fields: &str, types: &str, n: usize, data: &str) -> String {
    let k = fields.split_whitespace().count();
    let four = vec!["4"; k].join(" ");
    let one = vec!["1"; k].join(" ");
    format!(
        "VERSION 0.7\nFIELDS {fields}\nSIZE {four}\nTYPE {types}\nCOUNT {one}\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {data}\n"
    )
}

#[test]
fn pcd_missing_field() {
    let (t, d) = pcd_set(
        "000.pcd",
        format!("{}0 0\n1 1\n", pcd_header("x y", "F F", 2, "ascii")).as_bytes(),
    );
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["000.pcd", "invalid PCD", "no field 'z'"],
    );
}

#[test]
fn pcd_binary_truncated() {
    let mut b = pcd_header("x y z", "F F F", 5, "binary").into_bytes();
    b.extend_from_slice(&[0u8; 24]);
    let (t, d) = pcd_set("000.pcd", &b);
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["000.pcd", "truncated PCD data", "announces 5 points"],
    );
}

#[test]
fn pcd_binary_compressed() {
    let (t, d) = pcd_set(
        "000.pcd",
        pcd_header("x y z", "F F F", 1, "binary_compressed").as_bytes(),
    );
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["000.pcd", "unsupported PCD", "binary_compressed"],
    );
}

#[test]
fn pcd_integer_coordinates() {
    let (t, d) = pcd_set(
        "000.pcd",
        format!("{}1 2 3\n", pcd_header("x y z", "I F F", 1, "ascii")).as_bytes(),
    );
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["000.pcd", "field 'x' must be TYPE F"],
    );
}

#[test]
fn pcd_points_not_width_times_height() {
    let (t, d) = pcd_set(
        "000.pcd",
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 4\nHEIGHT 2\nPOINTS 7\nDATA ascii\n",
    );
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["000.pcd", "POINTS 7 is not WIDTH 4 × HEIGHT 2"],
    );
}

#[test]
fn pcd_not_a_number() {
    let (t, d) = pcd_set(
        "000.pcd",
        format!(
            "{}0 0 0\n1 one 1\n",
            pcd_header("x y z", "F F F", 2, "ascii")
        )
        .as_bytes(),
    );
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["000.pcd", "point 1: field 'y' is not a number: 'one'"],
    );
}

#[test]
fn pcd_mixed_with_ply_frames() {
    let (t, d) = pcd_set(
        "000.pcd",
        format!("{}0 0 0\n", pcd_header("x y z", "F F F", 1, "ascii")).as_bytes(),
    );
    std::fs::write(
        d.join("frames/001.ply"),
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
    )
    .unwrap();
    let out = t.path().join("out");
    fails(
        train_pn(&d, &out),
        &out,
        &["frames", "mixes 1 .ply and 1 .pcd frames"],
    );
}

#[test]
fn plan_pcd_shape_file_truncated() {
    let t = tmp();
    let f = shape_file(
        t.path(),
        "cloud.pcd",
        format!("{}0 0 0\n", pcd_header("x y z", "F F F", 3, "ascii")).as_bytes(),
    );
    let out = t.path().join("out");
    fails(
        plan(&fx().pn, &repo().join("datasets/sheet"), &f, "4", &out),
        &out,
        &["cloud.pcd", "truncated PCD data"],
    );
}

/// The first fixture shape scaled by `f`, as a `(8, 3)` shape file.
fn scaled_shape(t: &Path, name: &str, f: f64) -> String {
    let v: Vec<f64> = good_shapes()[..Q * 3].iter().map(|x| x * f).collect();
    shape_file(t, name, &f64_npy(&[Q, 3], &v))
}

#[test]
fn plan_shape_file_millimetres() {
    let t = tmp();
    let f = scaled_shape(t.path(), "mm.npy", 1000.0);
    let out = t.path().join("out");
    fails(
        plan(&fx().mae, &fx().data, &f, "4", &out),
        &out,
        &[
            "mm.npy",
            "bar length 50",
            "above the model's range",
            "training shapes measure",
            "looks like millimetres; the model was trained in metres",
        ],
    );
}

#[test]
fn plan_data_set_in_centimetres() {
    let t = tmp();
    let d = t.path().join("cm");
    let v: Vec<f64> = good_shapes().iter().map(|x| x * 100.0).collect();
    data_set(
        &d,
        &f64_npy(&[P, Q, 3], &v),
        Some(&good_labels()),
        Some(CLASSES),
    );
    let out = t.path().join("out");
    fails(
        plan(&fx().pca, &d, "1", "4", &out),
        &out,
        &["shapes.npy shape 0", "bar length", "looks like centimetres"],
    );
}

#[test]
fn trace_frames_in_millimetres() {
    let t = tmp();
    let d = t.path().join("d");
    copy_dir(&fx().data, &d);
    let v: Vec<f64> = good_shapes()[..10 * Q * 3]
        .iter()
        .map(|x| x * 1000.0)
        .collect();
    npy::write_f64(&d.join("traj_shapes.npy"), &[10, Q, 3], &v).unwrap();
    let out = t.path().join("out");
    let mut c = plan_bin();
    c.arg("trace")
        .arg("--model")
        .arg(&fx().mae)
        .arg("--data")
        .arg(&d)
        .arg("--out")
        .arg(&out);
    fails(c, &out, &["traj_shapes.npy frame 0", "millimetres"]);
}

/// The fixture bar set with whole markers set to NaN at `(shape, marker)`.
fn holed_set(dir: &Path, holes: &[(usize, usize)]) {
    let mut v = good_shapes();
    for &(i, j) in holes {
        for c in 0..3 {
            v[(i * Q + j) * 3 + c] = f64::NAN;
        }
    }
    data_set(
        dir,
        &f64_npy(&[P, Q, 3], &v),
        Some(&good_labels()),
        Some(CLASSES),
    );
}

fn train_pca_missing(data: &Path, out: &Path, policy: &str) -> Command {
    let mut c = train_pca(data, out);
    c.args(["--missing", policy]);
    c
}

#[test]
fn missing_markers_default_error_suggests_policies() {
    let t = tmp();
    let d = t.path().join("d");
    holed_set(&d, &[(5, 2)]);
    let out = t.path().join("out");
    fails(
        train_pca(&d, &out),
        &out,
        &[
            "shapes.npy",
            "non-finite value NaN at index [5, 2, 0]",
            "--missing drop",
            "--missing fill",
        ],
    );
}

#[test]
fn missing_fill_too_few_markers() {
    let t = tmp();
    let d = t.path().join("d");
    let holes: Vec<(usize, usize)> = (0..6).map(|j| (9, j)).collect();
    holed_set(&d, &holes);
    let out = t.path().join("out");
    fails(
        train_pca_missing(&d, &out, "fill"),
        &out,
        &[
            "shapes.npy",
            "filling shape 9",
            "need at least 3 markers, got 2",
        ],
    );
}

#[test]
fn missing_partly_nan_marker() {
    let t = tmp();
    let d = t.path().join("d");
    let mut v = good_shapes();
    v[(4 * Q + 3) * 3 + 1] = f64::NAN;
    data_set(
        &d,
        &f64_npy(&[P, Q, 3], &v),
        Some(&good_labels()),
        Some(CLASSES),
    );
    let out = t.path().join("out");
    fails(
        train_pca_missing(&d, &out, "fill"),
        &out,
        &["shapes.npy", "marker 3 of shape 4 is partly NaN (y)"],
    );
}

#[test]
fn missing_drop_leaves_nothing() {
    let t = tmp();
    let d = t.path().join("d");
    let holes: Vec<(usize, usize)> = (0..P).map(|i| (i, i % Q)).collect();
    holed_set(&d, &holes);
    let out = t.path().join("out");
    fails(
        train_pca_missing(&d, &out, "drop"),
        &out,
        &["shapes.npy", "every shape has a missing marker"],
    );
}

#[test]
fn missing_unknown_policy() {
    let t = tmp();
    let out = t.path().join("out");
    fails(
        train_pca_missing(&fx().data, &out, "guess"),
        &out,
        &["--missing", "guess"],
    );
}

#[test]
fn plan_shape_file_nan_under_drop() {
    let t = tmp();
    let mut v = good_shapes()[..Q * 3].to_vec();
    for c in 0..3 {
        v[6 + c] = f64::NAN;
    }
    let f = shape_file(t.path(), "hole.npy", &f64_npy(&[Q, 3], &v));
    let out = t.path().join("out");
    let mut c = plan(&fx().mae, &fx().data, &f, "4", &out);
    c.args(["--missing", "drop"]);
    fails(
        c,
        &out,
        &[
            "hole.npy",
            "non-finite value NaN at index [2, 0]",
            "--missing fill",
        ],
    );
}

fn batch(model: &Path, data: &Path, pairs: &Path, out: &Path) -> Command {
    let mut c = plan_bin();
    c.arg("batch")
        .arg("--model")
        .arg(model)
        .arg("--data")
        .arg(data)
        .arg("--pairs")
        .arg(pairs)
        .arg("--out")
        .arg(out);
    c
}

#[test]
fn batch_pairs_file_problems() {
    for (text, needle) in [
        ("1,2\n", "line 1: expected the header 'from,to'"),
        (
            "from,to\n1,2\n3\n",
            "line 3: expected 2 values 'from,to', got 1",
        ),
        ("from,to\n", "holds a header but no pairs"),
        ("from,to\n1, \n", "line 2: empty value"),
    ] {
        let t = tmp();
        let p = t.path().join("pairs.csv");
        std::fs::write(&p, text).unwrap();
        let out = t.path().join("out");
        fails(
            batch(&fx().pca, &fx().data, &p, &out),
            &out,
            &["pairs.csv", needle],
        );
    }
    let t = tmp();
    let out = t.path().join("out");
    fails(
        batch(&fx().pca, &fx().data, &t.path().join("none.csv"), &out),
        &out,
        &["none.csv", "cannot read"],
    );
}

/// `lasesom-plan decode --model MODEL --codes CODES [--poses POSES]` into `out`.
fn decode(model: &Path, codes: &Path, poses: Option<&Path>, out: &Path) -> Command {
    let mut c = plan_bin();
    c.arg("decode")
        .arg("--model")
        .arg(model)
        .arg("--codes")
        .arg(codes);
    if let Some(p) = poses {
        c.arg("--poses").arg(p);
    }
    c.arg("--out").arg(out);
    c
}

fn write_npy(dir: &Path, name: &str, shape: &[usize], data: &[f64]) -> PathBuf {
    let p = dir.join(name);
    lasesom_data::npy::write_f64(&p, shape, data).unwrap();
    p
}

const IDENTITY_POSE: [f64; 8] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

#[test]
fn decode_codes_wrong_width() {
    let t = tmp();
    let out = t.path().join("out");
    let codes = write_npy(t.path(), "wide.npy", &[2, 5], &[0.1; 10]);
    fails(
        decode(&fx().mae, &codes, None, &out),
        &out,
        &["wide.npy", "5 columns", "3-d codes"],
    );
}

#[test]
fn decode_nan_codes() {
    let t = tmp();
    let out = t.path().join("out");
    let mut v = vec![0.1; 6];
    v[5] = f64::NAN;
    let codes = write_npy(t.path(), "nan.npy", &[2, 3], &v);
    fails(
        decode(&fx().mae, &codes, None, &out),
        &out,
        &["nan.npy", "non-finite value NaN at row 1, column 2"],
    );
}

#[test]
fn decode_poses_other_length() {
    let t = tmp();
    let out = t.path().join("out");
    let codes = write_npy(t.path(), "codes.npy", &[2, 3], &[0.1; 6]);
    let poses = write_npy(t.path(), "poses.npy", &[3, 8], &IDENTITY_POSE.repeat(3));
    fails(
        decode(&fx().mae, &codes, Some(&poses), &out),
        &out,
        &["3 poses for 2 codes"],
    );
}

#[test]
fn decode_poses_not_unit() {
    let t = tmp();
    let out = t.path().join("out");
    let codes = write_npy(t.path(), "codes.npy", &[2, 3], &[0.1; 6]);
    let mut q = IDENTITY_POSE.repeat(2);
    q[3] = 2.0;
    let poses = write_npy(t.path(), "badq.npy", &[2, 8], &q);
    fails(
        decode(&fx().mae, &codes, Some(&poses), &out),
        &out,
        &["badq.npy", "row 0", "unit quaternion"],
    );
}

#[test]
fn decode_codes_rank3() {
    let t = tmp();
    let out = t.path().join("out");
    let codes = write_npy(t.path(), "rank3.npy", &[1, 2, 3], &[0.1; 6]);
    fails(
        decode(&fx().mae, &codes, None, &out),
        &out,
        &["rank3.npy", "(codes, k) or (k,)"],
    );
}

#[test]
fn encode_missing_marker_file() {
    let t = tmp();
    let out = t.path().join("out");
    let mut one = good_shapes()[..Q * 3].to_vec();
    one[4] = f64::NAN;
    let hole = write_npy(t.path(), "hole.npy", &[Q, 3], &one);
    let mut c = plan_bin();
    c.arg("encode")
        .arg("--model")
        .arg(&fx().mae)
        .arg("--shapes")
        .arg(&hole)
        .arg("--out")
        .arg(&out);
    fails(c, &out, &["hole.npy", "NaN"]);
}

#[test]
fn predict_unlabelled_training_data() {
    let t = tmp();
    let out = t.path().join("out");
    let unlabelled = t.path().join("unlabelled");
    data_set(&unlabelled, &good_npy(), None, None);
    let mut c = plan_bin();
    c.arg("predict")
        .arg("--model")
        .arg(&fx().mae)
        .arg("--data")
        .arg(&fx().data)
        .arg("--train-data")
        .arg(&unlabelled)
        .arg("--out")
        .arg(&out);
    fails(
        c,
        &out,
        &["labels.npy", "predict needs labelled training shapes"],
    );
}
