//! PCA against scikit-learn on data the test generates itself (the anchors'
//! `bench_pca.make(8248, 60)`: 8 latent factors of falling scale, a random
//! mixing to 60 dimensions, noise 0.05), written by numpy and read back with
//! lasesom-data. Needs Python with numpy and scikit-learn
//! (`lasesom_testutil::python_with`: skipped outside CI without it, fails in CI).

use lasesom_core::Mat;
use lasesom_models::{LatentSize, Pca, PcaConfig};

const SCRIPT: &str = r#"
import json, sys
import numpy as np
from sklearn.decomposition import PCA
rng = np.random.default_rng(0)
n, d = 8248, 60
S = rng.standard_normal((n, 8)) * np.array([5, 3, 2, 1.5, 1, 0.5, 0.3, 0.2])
X = S @ rng.standard_normal((8, d)) + 0.05 * rng.standard_normal((n, d))
np.save(sys.argv[1], X)
p = PCA(n_components=4, svd_solver="covariance_eigh").fit(X)
auto = PCA(n_components=0.99, svd_solver="full").fit(X)
print(json.dumps({
    "evr": p.explained_variance_ratio_.tolist(),
    "ev": p.explained_variance_.tolist(),
    "mean": p.mean_.tolist(),
    "components": p.components_.tolist(),
    "n_99": int(auto.n_components_),
}))
"#;

#[test]
fn pca_matches_sklearn_on_generated_data() {
    let Some(python) = lasesom_testutil::python_with(
        "pca_matches_sklearn_on_generated_data",
        &["numpy", "sklearn"],
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let xpath = dir.path().join("x.npy");
    let out = lasesom_testutil::run_python(
        &python,
        [
            std::ffi::OsStr::new("-c"),
            SCRIPT.as_ref(),
            xpath.as_os_str(),
        ],
    );
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let floats = |key: &str| -> Vec<f64> {
        v[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let a = lasesom_data::npy::read_f64(&xpath).unwrap();
    assert_eq!(a.shape, vec![8248, 60]);
    let x = Mat::new(8248, 60, a.data).unwrap();
    let p = Pca::fit(&x, &PcaConfig::default()).unwrap();

    let (evr, ev) = (floats("evr"), floats("ev"));
    assert_eq!(p.explained_variance_ratio.len(), 4);
    for (a, b) in p.explained_variance_ratio.iter().zip(&evr) {
        assert!((a - b).abs() < 1e-9, "EVR {a} vs sklearn {b}");
    }
    for (a, b) in p.explained_variance.iter().zip(&ev) {
        assert!((a - b).abs() < 1e-9 * b, "EV {a} vs sklearn {b}");
    }
    for (a, b) in p.mean.iter().zip(&floats("mean")) {
        assert!((a - b).abs() < 1e-12, "mean {a} vs sklearn {b}");
    }
    // components agree up to sign
    let comps: Vec<Vec<f64>> = v["components"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    for (k, want) in comps.iter().enumerate() {
        let got = p.components.row(k);
        let dot: f64 = got.iter().zip(want).map(|(a, b)| a * b).sum();
        assert!(
            (dot.abs() - 1.0).abs() < 1e-9,
            "component {k}: |cos| = {}",
            dot.abs()
        );
    }
    // the variance threshold picks as many components as sklearn's
    let auto = Pca::fit(
        &x,
        &PcaConfig {
            latent: LatentSize::Auto(0.99),
            whiten: false,
        },
    )
    .unwrap();
    assert_eq!(auto.n_components() as u64, v["n_99"].as_u64().unwrap());
}
