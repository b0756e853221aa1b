//! Dev probe (used by `scripts/dev/probe_regions.py`): generate a bar set from a JSON `BarConfig` (serde defaults) and
//! write shapes / labels / groups / ambiguous / grip states as raw `.npy`.
//! Usage: probe_regions CONFIG.json OUT_DIR
use lasesom_sim::bar::{generate_bar, BarConfig};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cfg: BarConfig = serde_json::from_str(&std::fs::read_to_string(&args[1]).unwrap()).unwrap();
    let out = Path::new(&args[2]);
    std::fs::create_dir_all(out).unwrap();
    let set = generate_bar(&cfg, &|_| {}).unwrap();
    let n = set.shapes.len();
    let q = set.shapes[0].len();
    let w = |name: &str, shape: &[usize], v: Vec<f64>| {
        let p = out.join(name);
        let b = lasesom_data::npy::encode_f64(&p, shape, &v).unwrap();
        std::fs::write(p, b).unwrap();
    };
    w(
        "shapes.npy",
        &[n, q, 3],
        set.shapes.iter().flatten().flatten().copied().collect(),
    );
    w(
        "labels.npy",
        &[n],
        set.labels.iter().map(|&l| l as f64).collect(),
    );
    w(
        "groups.npy",
        &[n],
        set.groups.iter().map(|&l| l as f64).collect(),
    );
    w(
        "ambiguous.npy",
        &[n],
        set.ambiguous.iter().map(|&l| l as u8 as f64).collect(),
    );
    w(
        "grip.npy",
        &[n, 7],
        set.grip
            .iter()
            .flat_map(|g| {
                [
                    g.compression,
                    g.arch_tilt,
                    g.s_tilt,
                    g.twist,
                    g.lateral,
                    g.vertical,
                    g.yaw,
                ]
            })
            .collect(),
    );
    eprintln!(
        "{} samples, {} ambiguous ({:.1} %), {:.1} s",
        n,
        set.report.ambiguous,
        100.0 * set.report.ambiguous as f64 / n as f64,
        set.report.elapsed_s
    );
    for c in set.class_counts() {
        eprintln!("  {:12} {:5} {:5}", c.class, c.samples, c.ambiguous);
    }
}
