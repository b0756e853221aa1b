//! SIGKILL interruption of `lasesom-train` (marker AE) and `--resume`.
//!
//! Design: a reference run trains uninterrupted. A second run into another folder
//! is killed with SIGKILL (`Child::kill`) after seeded random delays, and restarted
//! with `--resume` on its own folder each time, until it completes. After every
//! kill the test checks that
//! * every file under its final name is complete: `model.json`,
//!   `train_state.json`, `report.json` parse, `train_log.csv` parses with epochs
//!   `1..=n` in order, `latent.npy` reads, and the folder loads with the library
//!   loader ([`lasesom_models::LatentModel::load`]) as soon as it holds weights;
//!   only temporaries of the atomic writes (`.NAME.XXXXXX.tmp`) may be extra, and
//!   the next run removes them;
//! * the log never rewrites or loses history: the lines of the previous kill are
//!   a prefix of the current ones (epoch count non-decreasing);
//! * the restarted run reports `resuming at epoch e+1` with `e` the number of
//!   epochs in the log at the kill, or one more (a kill between the commit of
//!   `resume.bin` and the rewrite of `train_log.csv`).
//!
//! At the end: the log holds epochs `1..=E` once each with train/validation losses
//! bit-identical to the reference run's, and `weights.bpk`, `weights.safetensors`
//! (every weight and batch-norm statistic), `latent.npy`, `check_codes.npy` and
//! `decoded.npy` are byte-identical to the reference's (burn parameter ids are
//! drawn from the model seed). `optimizer.bpk` and `resume.bin` are not compared
//! byte for byte: burn writes the Adam moments in hash-map order, so even two
//! uninterrupted runs place the same tensors at different offsets.
//! This holds because a
//! checkpoint is committed after each epoch as one atomic file (`resume.bin`:
//! weights, Adam moments, epoch counter and loss history), the batch order is a
//! function of `(seed, epoch)` only, and resuming restarts at an epoch boundary
//! with exactly the committed state (the work of a killed partial epoch is
//! redone identically).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use lasesom_data::npy;

const EPOCHS: usize = 30;

fn train(data: &Path, out: &Path, resume: bool) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lasesom-train"));
    c.arg("--data").arg(data).args([
        "--model=marker-ae",
        "--features=markers",
        "--epochs",
        &EPOCHS.to_string(),
        "--batch=16",
        "--seed=11",
        "--out",
    ]);
    c.arg(out);
    if resume {
        c.arg("--resume").arg(out);
    }
    c
}

/// A third of the bundled bar set (every third shape, labels kept).
fn subset(dir: &Path) -> PathBuf {
    let bar = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/bar");
    let s = npy::read_f64(&bar.join("shapes.npy")).unwrap();
    let (p, q) = (s.shape[0], s.shape[1]);
    let (_, labels) = npy::read_i64(&bar.join("labels.npy")).unwrap();
    let keep: Vec<usize> = (0..p).step_by(3).collect();
    let mut x = Vec::with_capacity(keep.len() * q * 3);
    for &i in &keep {
        x.extend_from_slice(&s.data[i * q * 3..(i + 1) * q * 3]);
    }
    let l: Vec<i64> = keep.iter().map(|&i| labels[i]).collect();
    let d = dir.join("bar_third");
    std::fs::create_dir_all(&d).unwrap();
    npy::write_f64(&d.join("shapes.npy"), &[keep.len(), q, 3], &x).unwrap();
    npy::write_i64(&d.join("labels.npy"), &[l.len()], &l).unwrap();
    std::fs::copy(bar.join("classes.txt"), d.join("classes.txt")).unwrap();
    d
}

/// `(epoch, train_loss, val_loss)` text fields of `train_log.csv`.
fn log_lines(dir: &Path) -> Vec<(usize, String, String)> {
    let Ok(t) = std::fs::read_to_string(dir.join("train_log.csv")) else {
        return Vec::new();
    };
    let mut lines = t.lines();
    assert_eq!(lines.next(), Some("epoch,train_loss,val_loss,seconds"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 4, "train_log.csv line {l:?}");
            let e: usize = f[0].parse().unwrap();
            f[1].parse::<f64>().unwrap();
            f[2].parse::<f64>().unwrap();
            f[3].parse::<f64>().unwrap();
            (e, f[1].to_string(), f[2].to_string())
        })
        .collect()
}

const FINAL_NAMES: &[&str] = &[
    "model.json",
    "weights.bpk",
    "optimizer.bpk",
    "resume.bin",
    "train_state.json",
    "train_log.csv",
    "weights.safetensors",
    "latent.npy",
    "check_codes.npy",
    "decoded.npy",
    "report.json",
    "loss_curves.png",
];

fn is_temporary(name: &str) -> bool {
    name.ends_with(".tmp")
        && FINAL_NAMES
            .iter()
            .any(|f| name.starts_with(&format!(".{f}.")))
}

/// Checks that every file of `dir` is complete; returns the number of temporaries.
fn check_folder(dir: &Path) -> usize {
    let mut temps = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if is_temporary(&name) {
            temps += 1;
        } else {
            assert!(
                FINAL_NAMES.contains(&name.as_str()),
                "unexpected file {name} in {}",
                dir.display()
            );
        }
    }
    for f in ["model.json", "train_state.json", "report.json"] {
        let p = dir.join(f);
        if p.exists() {
            let _: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap())
                .unwrap_or_else(|e| panic!("{} incomplete: {e}", p.display()));
        }
    }
    let log = log_lines(dir);
    for (i, (e, ..)) in log.iter().enumerate() {
        assert_eq!(*e, i + 1, "train_log.csv epochs must be 1, 2, … in order");
    }
    if dir.join("latent.npy").exists() {
        npy::read_f64(&dir.join("latent.npy")).unwrap();
    }
    if dir.join("weights.bpk").exists() {
        let m = lasesom_models::LatentModel::load(dir)
            .unwrap_or_else(|e| panic!("checkpoint after a kill does not load: {e}"));
        assert_eq!(m.meta().latent_dim, 4);
    }
    temps
}

/// splitmix64: the seeded kill times.
fn next(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[test]
fn sigkill_and_resume_reproduce_an_uninterrupted_run() {
    let t = tempfile::tempdir().unwrap();
    let data = subset(t.path());
    let reference = t.path().join("reference");
    let t0 = Instant::now();
    let o = train(&data, &reference, false).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let full = t0.elapsed().as_secs_f64();
    let ref_log = log_lines(&reference);
    assert_eq!(ref_log.len(), EPOCHS);

    let run = t.path().join("run");
    let mut seed = 0x51_6B11_u64;
    let mut kills = 0;
    let mut prev: Vec<(usize, String, String)> = Vec::new();
    let mut resumed_at = Vec::new();
    for attempt in 0.. {
        assert!(attempt < 40, "training never completed");
        let resume = run.join("resume.bin").exists();
        let mut child = train(&data, &run, resume)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // kill after 0.1 s + 3–12 % of a full run's time, up to 10 times
        let delay = 0.1 + (0.03 + 0.09 * (next(&mut seed) % 1000) as f64 / 1000.0) * full;
        let deadline = Instant::now() + Duration::from_secs_f64(delay);
        let mut finished = None;
        while Instant::now() < deadline {
            if let Some(s) = child.try_wait().unwrap() {
                finished = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let status = match finished {
            Some(s) => s,
            None if kills < 10 => {
                child.kill().unwrap(); // SIGKILL
                kills += 1;
                child.wait().unwrap()
            }
            None => child.wait().unwrap(),
        };
        let stderr = {
            use std::io::Read;
            let mut s = String::new();
            child.stderr.take().unwrap().read_to_string(&mut s).unwrap();
            s
        };
        assert!(!stderr.contains("panicked at"), "{stderr}");
        if resume {
            if let Some(l) = stderr.lines().find(|l| l.starts_with("resuming at epoch")) {
                let e: usize = l.split_whitespace().nth(3).unwrap().parse().unwrap();
                assert!(
                    e == prev.len() + 1 || e == prev.len() + 2,
                    "resumed at epoch {e}, the log had {} epochs at the kill",
                    prev.len()
                );
                resumed_at.push(e);
            }
        }
        if status.success() {
            break;
        }
        assert!(status.code().is_none(), "failed on its own:\n{stderr}");
        check_folder(&run);
        let log = log_lines(&run);
        assert!(
            log.len() >= prev.len() && log[..prev.len()] == prev[..],
            "the log lost or rewrote history"
        );
        prev = log;
    }
    assert!(
        kills >= 3,
        "only {kills} kills: the run is too short to test"
    );
    assert!(!resumed_at.is_empty(), "no run resumed from a checkpoint");
    assert_eq!(check_folder(&run), 0, "temporaries left after completion");
    let log = log_lines(&run);
    assert_eq!(
        log, ref_log,
        "loss history differs from the uninterrupted run"
    );
    // optimizer.bpk / resume.bin hold the Adam moments in burn's hash-map order
    // (same tensors, other offsets): not compared byte for byte; weights.bpk is
    // (parameter ids come from the model seed)
    for f in [
        "weights.bpk",
        "latent.npy",
        "weights.safetensors",
        "decoded.npy",
        "check_codes.npy",
    ] {
        assert!(
            std::fs::read(run.join(f)).unwrap() == std::fs::read(reference.join(f)).unwrap(),
            "{f} differs from the uninterrupted run"
        );
    }
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["epochs_done"], EPOCHS);
    assert_eq!(rep["interrupted"], false);
    eprintln!("{kills} kills, resumed at epochs {resumed_at:?}; uninterrupted run {full:.1} s");
}
