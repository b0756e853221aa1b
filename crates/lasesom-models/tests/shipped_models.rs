//! The checkpoints shipped in `models/` (written by `scripts/make-models`): each
//! loads and its checksum holds, reproduces its `latent.npy` from the bundled
//! data, and retraining with its recorded configuration reproduces it; both
//! engines plan the same geodesics on them.
//!
//! Every expectation is read from the shipped files (`model.json`, `report.json`,
//! `latent.npy`, `train_log.csv`, `MANIFEST.json`), so the tests follow the data:
//! regenerate `datasets/`, rerun `scripts/make-models`, and they hold again.
//!
//! **Tolerances.** On a CPU with the SIMD features recorded in
//! `models/MANIFEST.json` (where the models were made) codes, weights and losses
//! must be bit-identical. Elsewhere FMA and vector widths change the rounding:
//! codes must then agree to 1e-9 (relative to their largest magnitude), PCA
//! refits to 1e-9 and retrained losses to 1e-3 relative.
//!
//! **Cost.** PCA is refitted and the marker AE retrained in full (its whole
//! recorded run); the PointNet AE retrains its first [`POINTNET_EPOCHS`] epochs
//! and compares their losses with the first rows of the full run's
//! `train_log.csv` (a full 40-epoch retrain is too slow for a 2-core CI).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use lasesom_data::Dataset;
use lasesom_geometry::{solve_geodesic, GeodesicConfig, Init};
use lasesom_models::checkpoint::fnv1a64;
use lasesom_models::{train, Engine, LatentModel, ModelKind, Progress};

const MODELS: [&str; 3] = ["pca", "marker-ae", "pointnet-ae"];
/// Epochs of the PointNet retrain check.
const POINTNET_EPOCHS: usize = 2;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn model_dir(name: &str) -> PathBuf {
    repo().join("models").join(name)
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e} (run scripts/make-models)", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The SIMD features of this CPU, as `scripts/make-models` records them.
fn simd_here() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let Some(line) = info.lines().find(|l| l.starts_with("flags")) else {
        return "unknown".into();
    };
    let keep = ["avx2", "fma", "avx512f", "avx512vl", "neon", "asimd"];
    let mut f: Vec<&str> = line
        .split_whitespace()
        .filter(|w| keep.contains(w))
        .collect();
    f.sort_unstable();
    f.join(" ")
}

/// True when this CPU has the SIMD features of the one that made the models.
fn same_cpu() -> bool {
    let m = json(&repo().join("models/MANIFEST.json"));
    m["simd"].as_str() == Some(simd_here().as_str())
}

/// The bundled data set the model was trained on; fails with the fix when the
/// data changed since.
fn training_data(model: &LatentModel) -> Dataset {
    let name = match model.kind() {
        ModelKind::PointnetAe => "sheet",
        _ => "bar",
    };
    let dir = repo().join("datasets").join(name);
    let data = Dataset::load(&dir).unwrap();
    assert_eq!(
        data.fingerprint(),
        model.meta().data_fingerprint,
        "{} changed since models/{} was made: rerun scripts/make-models",
        dir.display(),
        model.kind()
    );
    data
}

fn read_latent(dir: &Path) -> lasesom_core::Mat {
    let a = lasesom_data::npy::read_f64(&dir.join("latent.npy")).unwrap();
    lasesom_core::Mat::new(a.shape[0], a.shape[1], a.data).unwrap()
}

/// `max |a − b| / max |a|`.
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    diff / scale
}

fn assert_close(what: &str, want: &[f64], got: &[f64], tol_other_cpu: f64) {
    let e = rel_err(want, got);
    if same_cpu() {
        assert!(
            e == 0.0,
            "{what}: not bit-identical on the CPU that made it ({e:e})"
        );
    } else {
        assert!(
            e <= tol_other_cpu,
            "{what}: relative error {e:e} > {tol_other_cpu:e}"
        );
    }
}

#[test]
fn shipped_models_load_and_their_checksums_hold() {
    for name in MODELS {
        let dir = model_dir(name);
        let model = LatentModel::load(&dir).unwrap();
        assert_eq!(model.kind().to_string(), name);
        let params = if name == "pca" {
            "pca.json"
        } else {
            "weights.bpk"
        };
        let bytes = std::fs::read(dir.join(params)).unwrap();
        let want = json(&dir.join("report.json"))["weights_checksum"]
            .as_str()
            .unwrap_or_else(|| panic!("models/{name}/report.json has no weights_checksum"))
            .to_string();
        assert_eq!(
            format!("{:016x}", fnv1a64(&bytes)),
            want,
            "models/{name}/{params}"
        );
        // the optimiser / resume state is not shipped: loading does not need it
        for f in ["optimizer.bpk", "resume.bin", "train_state.json"] {
            assert!(!dir.join(f).exists(), "models/{name}/{f} should not ship");
        }
    }
}

#[test]
fn shipped_models_reproduce_their_latent_codes() {
    for name in MODELS {
        let dir = model_dir(name);
        let model = LatentModel::load(&dir).unwrap();
        let data = training_data(&model);
        let z = model.encode_shapes(&data.shapes).unwrap();
        let want = read_latent(&dir);
        assert_eq!((z.rows, z.cols), (want.rows, want.cols), "models/{name}");
        assert_close(
            &format!("models/{name}/latent.npy"),
            &want.data,
            &z.data,
            1e-9,
        );
    }
}

#[test]
fn shipped_pca_refits_from_its_recorded_config() {
    let dir = model_dir("pca");
    let model = LatentModel::load(&dir).unwrap();
    let data = training_data(&model);
    let tmp = tempfile::tempdir().unwrap();
    train(
        &model.meta().train,
        &data,
        tmp.path(),
        &mut |_| {},
        &AtomicBool::new(false),
    )
    .unwrap();
    let refit = LatentModel::load(tmp.path()).unwrap();
    let (a, b) = (model.pca().unwrap(), refit.pca().unwrap());
    assert_close("PCA mean", &a.mean, &b.mean, 1e-9);
    assert_close(
        "PCA components",
        &a.scaled_components().data,
        &b.scaled_components().data,
        1e-9,
    );
    assert_close(
        "PCA codes",
        &read_latent(&dir).data,
        &read_latent(tmp.path()).data,
        1e-9,
    );
}

/// `(train_loss, val_loss)` per epoch from a `train_log.csv`.
fn logged_losses(dir: &Path) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(dir.join("train_log.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[1].parse().unwrap(), c[2].parse().unwrap())
        })
        .collect()
}

/// Retrains `epochs` epochs of the shipped model's recorded configuration and
/// returns the checkpoint folder and the per-epoch losses.
fn retrain(model: &LatentModel, epochs: usize) -> (tempfile::TempDir, Vec<(f64, f64)>) {
    let data = training_data(model);
    let mut cfg = model.meta().train.clone();
    cfg.optim.epochs = epochs;
    let tmp = tempfile::tempdir().unwrap();
    let mut losses = Vec::new();
    train(
        &cfg,
        &data,
        tmp.path(),
        &mut |p| {
            if let Progress::Epoch(l) = p {
                losses.push((l.train_loss, l.val_loss.unwrap_or(f64::NAN)));
            }
        },
        &AtomicBool::new(false),
    )
    .unwrap();
    (tmp, losses)
}

/// Losses as `train_log.csv` prints them (10 significant digits).
fn printed(v: &[(f64, f64)]) -> Vec<f64> {
    v.iter()
        .flat_map(|(a, b)| [format!("{a:.9e}"), format!("{b:.9e}")])
        .map(|s| s.parse().unwrap())
        .collect()
}

#[test]
fn shipped_marker_ae_retrains_to_the_same_weights() {
    let dir = model_dir("marker-ae");
    let model = LatentModel::load(&dir).unwrap();
    let epochs = model.meta().train.optim.epochs;
    let (tmp, losses) = retrain(&model, epochs);
    let logged = logged_losses(&dir);
    assert_eq!(losses.len(), logged.len());
    assert_close(
        "marker-AE losses",
        &printed(&logged),
        &printed(&losses),
        1e-3,
    );
    if same_cpu() {
        let want = json(&dir.join("report.json"))["weights_checksum"].clone();
        let got = json(&tmp.path().join("report.json"))["weights_checksum"].clone();
        assert_eq!(
            got, want,
            "retrained weights.bpk differs from models/marker-ae"
        );
    }
}

#[test]
fn shipped_pointnet_ae_retrains_its_first_epochs_as_logged() {
    let dir = model_dir("pointnet-ae");
    let model = LatentModel::load(&dir).unwrap();
    let (_tmp, losses) = retrain(&model, POINTNET_EPOCHS);
    let logged = logged_losses(&dir);
    assert_close(
        "PointNet-AE losses of the first epochs",
        &printed(&logged[..POINTNET_EPOCHS]),
        &printed(&losses),
        1e-3,
    );
}

/// Both engines find geodesics of the same length on the shipped autoencoders.
#[test]
fn shipped_autoencoders_plan_the_same_geodesic_with_both_engines() {
    for (name, from, to) in [("marker-ae", 12, 4000), ("pointnet-ae", 0, 300)] {
        let dir = model_dir(name);
        let native = LatentModel::load(&dir).unwrap().with_engine(Engine::Native);
        let burn = LatentModel::load(&dir).unwrap().with_engine(Engine::Burn);
        let z = read_latent(&dir);
        let cfg = GeodesicConfig {
            n_interior: 19,
            grad_tol_rel: 1e-9,
            ..GeodesicConfig::default()
        };
        let (a, b) = (z.row(from), z.row(to));
        let gn = solve_geodesic(&native, a, b, &Init::Linear, &cfg).unwrap();
        let gb = solve_geodesic(&burn, a, b, &Init::Linear, &cfg).unwrap();
        let e = (gn.length - gb.length).abs() / gn.length;
        assert!(
            e < 1e-6,
            "models/{name}: {} vs {} ({e:e})",
            gn.length,
            gb.length
        );
        // (the interior points themselves may slide along the curve: the length is
        // what the optimiser pins down, not the parametrisation)
        assert!(
            gn.length < gn.length_line,
            "models/{name}: the geodesic bent"
        );
    }
}
