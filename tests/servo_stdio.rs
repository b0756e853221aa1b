//! The `lasesom-plan servo --rig stdio` protocol end to end: this test process is
//! the rig (our rod simulator behind the JSON Lines protocol) and drives the
//! real binary over its stdin and stdout, with the shipped marker AE and the
//! bundled bar set.

use lasesom_control::protocol::observation_line;
use lasesom_control::{Answer, Observation, Rig, SimRig, SimRigConfig, Status};
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Servo {
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: BufReader<ChildStdout>,
    out: tempfile::TempDir,
}

fn spawn(to: &str, extra: &[&str]) -> Servo {
    let out = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
        .args(["servo", "--rig", "stdio", "--to", to, "--max-steps", "120"])
        .arg("--model")
        .arg(repo().join("models/marker-ae"))
        .arg("--data")
        .arg(repo().join("datasets/bar"))
        .arg("--out")
        .arg(out.path().join("servo"))
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn lasesom-plan");
    let stdin = child.stdin.take();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    Servo {
        child,
        stdin,
        stdout,
        out,
    }
}

impl Servo {
    fn send(&mut self, line: &str) -> Answer {
        let w = self.stdin.as_mut().expect("open stdin");
        writeln!(w, "{line}").unwrap();
        w.flush().unwrap();
        self.answer()
    }
    fn answer(&mut self) -> Answer {
        let mut l = String::new();
        let n = self.stdout.read_line(&mut l).unwrap();
        assert!(n > 0, "the servo closed stdout without an answer");
        serde_json::from_str(&l).unwrap_or_else(|e| panic!("answer {l:?} is not an answer: {e}"))
    }
    /// Closes stdin and waits: (exit code, stderr, servo.json).
    fn finish(mut self) -> (i32, String, Value) {
        drop(self.stdin.take());
        let mut rest = String::new();
        std::io::Read::read_to_string(&mut self.stdout, &mut rest).unwrap();
        // a run still going when stdin closes answers one last `fail`
        let extra: Vec<&str> = rest.lines().filter(|l| !l.trim().is_empty()).collect();
        assert!(extra.len() <= 1, "output after the final answer: {rest:?}");
        for l in extra {
            let a: Answer = serde_json::from_str(l).unwrap();
            assert_eq!(a.status, Status::Fail, "{l}");
        }
        let o = self.child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!err.contains("panicked"), "{err}");
        let p = self.out.path().join("servo/servo.json");
        let j = serde_json::from_str(
            &std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}\n{err}", p.display())),
        )
        .unwrap();
        (o.status.code().unwrap_or(-1), err, j)
    }
}

/// The simulated rig started from a bundled sample's replayed gripper state.
fn sim_rig(index: usize) -> SimRig {
    let data = lasesom_data::Dataset::load(&repo().join("datasets/bar")).unwrap();
    let cfg = lasesom::bar_config_of(&repo().join("datasets/bar")).unwrap();
    lasesom::sim_sample(
        &cfg,
        &data,
        index,
        SimRigConfig {
            seed: 5,
            ..SimRigConfig::default()
        },
    )
    .unwrap()
    .rig
}

fn obs_line(rig: &mut SimRig) -> (Observation, String) {
    let o = rig.observe().unwrap();
    let l = observation_line(&o);
    (o, l)
}

#[test]
fn a_normal_run_reaches_a_nearby_target() {
    // samples 100 and 104 lie on one chain (40 samples per chain, Arch Pos. box)
    let mut rig = sim_rig(100);
    let mut s = spawn("104", &["--waypoints", "geodesic"]);
    let (_, mut line) = obs_line(&mut rig);
    let mut last;
    loop {
        last = s.send(&line);
        assert!(last.grippers.iter().flatten().all(|v| v.is_finite()));
        if last.status != Status::Move {
            break;
        }
        rig.send(&last).unwrap();
        line = obs_line(&mut rig).1;
    }
    assert_eq!(last.status, Status::Done, "{last:?}");
    let (code, err, j) = s.finish();
    assert_eq!(code, 0, "{err}");
    assert_eq!(j["status"], "done");
    assert_eq!(j["steps"].as_u64().unwrap() as usize, last.step);
}

#[test]
fn a_malformed_observation_is_answered_by_fail() {
    let mut s = spawn("104", &[]);
    let a = s.send("{\"markers\": [[0, 0, 0]], \"grippers\": oops");
    assert_eq!(a.status, Status::Fail);
    assert!(
        a.reason
            .contains("malformed observation: not a JSON object"),
        "{}",
        a.reason
    );
    let (code, _, j) = s.finish();
    assert_eq!(code, 3);
    assert_eq!(j["status"], "fail");

    let mut s = spawn("104", &[]);
    let a = s.send("{\"markers\": [[0, 0, 0]], \"grippers\": [[0,0,0,1,0,0,0],[0,0,0,1,0,0,0]]}");
    assert_eq!(a.status, Status::Fail);
    assert!(a.reason.contains("the model needs 8"), "{}", a.reason);
    assert_eq!(s.finish().0, 3);
}

#[test]
fn a_rig_that_closes_early_ends_the_run_with_fail() {
    let mut rig = sim_rig(100);
    let mut s = spawn("104", &[]);
    let a = s.send(&obs_line(&mut rig).1);
    assert_eq!(a.status, Status::Move);
    // close the stream instead of the next observation
    drop(s.stdin.take());
    let a = s.answer();
    assert_eq!(a.status, Status::Fail);
    assert!(
        a.reason.contains("closed its stream after 1 observations"),
        "{}",
        a.reason
    );
    let (code, _, j) = s.finish();
    assert_eq!(code, 3);
    assert!(j["reason"].as_str().unwrap().contains("closed"));
}

#[test]
fn nan_markers_follow_the_missing_policy() {
    let mut rig = sim_rig(100);
    let (o, _) = obs_line(&mut rig);
    let mut holed = o.clone();
    holed.markers[3] = [f64::NAN; 3];
    // --missing error: the first observation already fails
    let mut s = spawn("104", &[]);
    let a = s.send(&observation_line(&holed));
    assert_eq!(a.status, Status::Fail);
    assert!(a.reason.contains("lost"), "{}", a.reason);
    assert_eq!(s.finish().0, 3);
    // --missing hold: a later holed observation keeps the grippers where they are
    let mut s = spawn("104", &["--missing", "hold"]);
    let a = s.send(&observation_line(&o));
    assert_eq!(a.status, Status::Move);
    rig.send(&a).unwrap();
    let (o2, _) = obs_line(&mut rig);
    let mut holed = o2.clone();
    holed.markers[5] = [f64::NAN; 3];
    let h = s.send(&observation_line(&holed));
    assert_eq!((h.status, h.reason.as_str()), (Status::Move, "hold"));
    assert_eq!(h.grippers, o2.grippers);
    // --missing fill: reconstructed, the servo moves on
    let mut s2 = spawn("104", &["--missing", "fill"]);
    let f = s2.send(&observation_line(&holed));
    assert_eq!(f.status, Status::Move, "{f:?}");
    assert_ne!(f.reason, "hold");
    drop(s2.finish());
    drop(s.finish());
}

#[test]
fn an_unreachable_target_stops_with_a_reason() {
    // a straight bar 30 % longer than the simulated one (within the model's
    // accepted extents): the servo may not stretch the bar, so it cannot get
    // there
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("long.npy");
    let pts: Vec<f64> = (0..8)
        .flat_map(|j| [0.65 * j as f64 / 7.0 - 0.325, 0.0, 0.0])
        .collect();
    lasesom_data::npy::write_f64(&target, &[8, 3], &pts).unwrap();
    let mut rig = sim_rig(100);
    let mut s = spawn(target.to_str().unwrap(), &["--waypoints", "none"]);
    let (_, mut line) = obs_line(&mut rig);
    let last = loop {
        let a = s.send(&line);
        if a.status != Status::Move {
            break a;
        }
        rig.send(&a).unwrap();
        line = obs_line(&mut rig).1;
    };
    assert_eq!(last.status, Status::Fail, "{last:?}");
    assert!(
        ["stalled", "not within", "lost"]
            .iter()
            .any(|w| last.reason.contains(w)),
        "{}",
        last.reason
    );
    let (code, _, _) = s.finish();
    assert_eq!(code, 3);
    // the grippers never pulled the 0.5 m bar apart beyond the span limit
    // (the observed bar length: at most the 1 % stretch of the bundled
    // samples plus 2 mm of marker noise over the true 0.5 m)
    let g = rig.grippers();
    let span = lasesom_control::pose::span(&g);
    assert!(span <= 0.5 * 1.01 + 0.002, "span {span}");
}
