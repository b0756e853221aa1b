//! The bundled data sets are what the README's `simulate` command writes: their
//! recorded configs are the command's, the first chain of every class box is
//! regenerated here and compared bit for bit, and their counts (classes,
//! ambiguous shapes, groups) are those recorded in `simulation.json`.

use lasesom::{sheet_config, BarPreset, SimSet, SimulateConfig, SimulateOptions};
use lasesom_data::{npy, Dataset};
use lasesom_sim::bar::generate_bar;
use lasesom_sim::sheet::generate_sheet;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The settings of the README's command
/// `lasesom-train simulate --set all --out datasets --seed 0 --force`.
fn readme_cfg() -> SimulateConfig {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    assert!(
        readme.contains("lasesom-train -- simulate --set all --out datasets --seed 0 --force"),
        "the README's simulate command changed; update this test"
    );
    SimulateConfig {
        set: SimSet::All,
        out: "datasets".into(),
        seed: 0,
        bar_scale: 1.0,
        traj_frames: 1300,
        sheet_per_class: 40,
        force: true,
    }
}

const COMMAND: &str = "lasesom-train simulate --set all --out datasets --seed 0 --bar-scale 1 --traj-frames 1300 --sheet-per-class 40";

/// Regenerates the first chain of every class box of a bundled bar set and
/// compares it bit for bit; checks the recorded config and counts.
fn check_bar_set(preset: &BarPreset) {
    let dir = repo().join("datasets").join(preset.dir);
    let sim = json(&dir.join("simulation.json"));
    assert_eq!(sim["command"], COMMAND);
    assert_eq!(
        sim["config"]["bar"],
        serde_json::to_value(&preset.bar).unwrap()
    );
    assert_eq!(
        sim["config"]["trajectory"],
        serde_json::to_value(&preset.trajectory).unwrap()
    );
    let ds = Dataset::load(&dir).unwrap();
    let counts = &preset.bar.counts;
    assert_eq!(ds.len(), counts.iter().sum::<usize>());
    let groups = ds.groups.as_ref().expect("groups.npy");
    let labels = ds.labels.as_ref().unwrap();
    // recorded counts match the files
    let rec = &sim["report"]["counts"];
    assert_eq!(rec["samples"], ds.len());
    assert_eq!(rec["groups"], (groups.iter().max().unwrap() + 1) as u64);
    for (c, pc) in rec["per_class"].as_array().unwrap().iter().enumerate() {
        let n = labels.iter().filter(|&&l| l == c).count();
        assert_eq!(pc["samples"], n as u64, "class {c}");
    }
    // the first chain of each box, regenerated
    let spc = preset.bar.samples_per_chain;
    let mut cfg = preset.bar.clone();
    cfg.counts = counts.iter().map(|&n| n.min(spc)).collect();
    let part = generate_bar(&cfg, &|_| {}).unwrap();
    let (mut offset, mut chain, mut k) = (0usize, 0i64, 0usize);
    for &n in counts {
        let m = n.min(spc);
        for i in 0..m {
            let (a, b) = (&part.shapes[k + i], &ds.shapes[offset + i]);
            for (p, q) in a.iter().zip(b) {
                for d in 0..3 {
                    assert_eq!(
                        p[d].to_bits(),
                        q[d].to_bits(),
                        "{}: shape {}",
                        preset.dir,
                        offset + i
                    );
                }
            }
            assert_eq!(part.labels[k + i], labels[offset + i]);
            assert_eq!(groups[offset + i], chain);
        }
        k += m;
        offset += n;
        chain += n.div_ceil(spc) as i64;
    }
}

#[test]
fn bundled_bar_is_the_readme_command_output() {
    check_bar_set(&BarPreset::main(&readme_cfg(), &SimulateOptions::default()));
}

#[test]
fn bundled_dev_set_is_the_readme_command_output() {
    let cfg = readme_cfg();
    let dev = BarPreset::dev(&cfg, &SimulateOptions::default());
    check_bar_set(&dev);
    // other seed, other physics
    let main = BarPreset::main(&cfg, &SimulateOptions::default());
    assert_ne!(dev.bar.seed, main.bar.seed);
    assert_eq!(
        dev.bar.rod.youngs_modulus,
        2.0 * main.bar.rod.youngs_modulus
    );
    assert!(dev.bar.length_jitter >= 0.15);
    assert!(dev.bar.rig_rotation > main.bar.rig_rotation);
    assert!(dev.bar.rig_translation > main.bar.rig_translation);
    assert!(dev.bar.noise_std > main.bar.noise_std);
    let sim = json(&repo().join("datasets/bar-dev/simulation.json"));
    assert_eq!(sim["role"], lasesom::DEV_ROLE);
}

/// The sealed check set: the README command's output, with physics unlike both
/// other bar sets, and its role (nothing chosen on it) recorded.
#[test]
fn bundled_sealed_set_is_the_readme_command_output() {
    let cfg = readme_cfg();
    let opts = SimulateOptions::default();
    let sealed = BarPreset::sealed(&cfg, &opts);
    check_bar_set(&sealed);
    let (main, dev) = (BarPreset::main(&cfg, &opts), BarPreset::dev(&cfg, &opts));
    for other in [&main, &dev] {
        assert_ne!(sealed.bar.seed, other.bar.seed);
        assert_ne!(sealed.trajectory.seed, other.trajectory.seed);
        assert_ne!(sealed.bar.rod.youngs_modulus, other.bar.rod.youngs_modulus);
        assert_ne!(sealed.bar.marker_face, other.bar.marker_face);
        assert_ne!(sealed.bar.noise_std, other.bar.noise_std);
        assert!(sealed.bar.length_jitter > other.bar.length_jitter);
        assert!(sealed.bar.rig_rotation > other.bar.rig_rotation);
    }
    let sim = json(&repo().join("datasets/bar-sealed/simulation.json"));
    assert_eq!(sim["role"], lasesom::SEALED_ROLE);
    assert_eq!(sim["config"]["bar"]["marker_face"], "side");
    // the main set records no role and no marker face (its bytes are unchanged)
    let main_sim = json(&repo().join("datasets/bar/simulation.json"));
    assert!(main_sim.get("role").is_none());
    assert!(main_sim["config"]["bar"].get("marker_face").is_none());
}

#[test]
fn bundled_sheet_is_the_readme_command_output() {
    let cfg = sheet_config(&readme_cfg());
    let dir = repo().join("datasets/sheet");
    let sim = json(&dir.join("simulation.json"));
    assert_eq!(sim["command"], COMMAND);
    assert_eq!(sim["config"], serde_json::to_value(&cfg).unwrap());
    let ds = Dataset::load(&dir).unwrap();
    assert_eq!(ds.len(), 9 * 40);
    assert!(ds.groups.is_some());
    // the first chain of the first class, against the float32 frames
    let part = generate_sheet(
        &lasesom_sim::SheetConfig {
            counts: vec![cfg.frames_per_chain, 0, 0, 0, 0, 0, 0, 0, 0],
            ..cfg.clone()
        },
        &|_| {},
    )
    .unwrap();
    for (i, c) in part.clouds.iter().enumerate() {
        let a = npy::read_f64(&dir.join("frames").join(format!("{i:06}.npy"))).unwrap();
        let want: Vec<f64> = c.iter().flatten().map(|&v| f64::from(v as f32)).collect();
        assert_eq!(a.data, want, "frame {i}");
    }
}

/// kNN (k = 12) fitted on `train` codes, accuracy on `test`.
fn transfer(
    train: &lasesom_core::Mat,
    labels: &[usize],
    test: &lasesom_core::Mat,
    truth: &[usize],
) -> f64 {
    let pred = lasesom_planning::KnnClassifier::fit(train, labels, 12)
        .unwrap()
        .predict(test)
        .unwrap();
    pred.iter().zip(truth).filter(|(a, b)| a == b).count() as f64 / truth.len() as f64
}

/// What one shipped model (trained on the bundled bar set) scores on the
/// shifted check set: latent kNN, feature-space kNN, reconstruction RMS (m),
/// trace agreement.
struct Transfer {
    latent: f64,
    feature: f64,
    rms: f64,
    trace: f64,
}

fn shipped_on_shifted(model: &str, main: &Dataset, shifted: &Dataset) -> Transfer {
    let m = lasesom_models::LatentModel::load(&repo().join("models").join(model)).unwrap();
    let (labels, truth) = (
        main.labels.as_ref().unwrap(),
        shifted.labels.as_ref().unwrap(),
    );
    let codes = m.encode_shapes(&main.shapes).unwrap();
    let latent = transfer(
        &codes,
        labels,
        &m.encode_shapes(&shifted.shapes).unwrap(),
        truth,
    );
    let feature = transfer(
        &m.features_of(&main.shapes).unwrap(),
        labels,
        &m.features_of(&shifted.shapes).unwrap(),
        truth,
    );
    let tr = shifted.trajectory.as_ref().unwrap();
    let z = m.encode_shapes(&tr.shapes).unwrap();
    let trace = lasesom_planning::semantic_trace(&z, &codes, labels, 12, tr.labels.as_deref())
        .unwrap()
        .agreement
        .unwrap()
        .accuracy;
    Transfer {
        latent,
        feature,
        rms: m.reconstruction_rms(&shifted.shapes).unwrap(),
        trace,
    }
}

/// Issue 13's targets on data made differently: the shipped PCA and marker AE,
/// trained on the bundled bar set, on the shifted check set (other seed, bar
/// lengths ±15 %, stiffness ×2, wider poses, more noise; never tuned on).
/// Measured: PCA latent 0.925 / feature 0.965 / 8.85 mm / trace 84.3 %; marker AE
/// 0.961 / 0.967 / 3.74 mm / 85.4 %.
#[test]
fn shipped_models_transfer_to_the_dev_set() {
    let main = Dataset::load(&repo().join("datasets/bar")).unwrap();
    let shifted = Dataset::load(&repo().join("datasets/bar-dev")).unwrap();
    let pca = shipped_on_shifted("pca", &main, &shifted);
    let mae = shipped_on_shifted("marker-ae", &main, &shifted);
    assert!(mae.latent >= 0.95, "marker-AE latent kNN {}", mae.latent);
    assert!(
        mae.feature - mae.latent <= 0.03,
        "marker AE: latent {} vs feature space {}",
        mae.latent,
        mae.feature
    );
    assert!(
        mae.rms < pca.rms,
        "marker AE {} m vs PCA {} m",
        mae.rms,
        pca.rms
    );
    for (name, t) in [("pca", &pca), ("marker-ae", &mae)] {
        assert!(t.trace >= 0.80, "{name}: trace agreement {}", t.trace);
    }
    assert!(pca.latent >= 0.90, "PCA latent kNN {}", pca.latent);
}
