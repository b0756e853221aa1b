//! Benchmarks of the data generators, one JSON line per workload:
//! `cargo bench -p lasesom-sim --bench sim [-- bar|traj|sheet ...]`.
//! Reports wall time, rayon threads, the 1-minute load average before and after,
//! and the generator's report. With `LASESOM_SIM_OUT=<dir>` the full sets are also
//! saved there as data-set folders (`bar/`, `sheet/`), and class-mean summaries of
//! the bar are printed (centred clean markers: z profile, out-of-plane RMS, handedness).

use lasesom_sim::bar::{generate_bar, handedness, out_of_plane_rms, BarConfig, BarSet};
use lasesom_sim::sheet::{generate_sheet, SheetConfig};
use lasesom_sim::trajectory::{generate_trajectories, TrajectoryConfig};
use std::time::Instant;

fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

fn class_means(set: &BarSet) -> Vec<Vec<[f64; 3]>> {
    let q = set.clean[0].len();
    (0..set.classes.len())
        .map(|c| {
            let mut m = vec![[0.0f64; 3]; q];
            let mut n = 0.0;
            for (s, &l) in set.clean.iter().zip(&set.labels) {
                if l != c {
                    continue;
                }
                n += 1.0;
                let cen: [f64; 3] =
                    std::array::from_fn(|k| s.iter().map(|p| p[k]).sum::<f64>() / q as f64);
                for (mi, p) in m.iter_mut().zip(s) {
                    for k in 0..3 {
                        mi[k] += p[k] - cen[k];
                    }
                }
            }
            m.iter()
                .map(|p| std::array::from_fn(|k| p[k] / n))
                .collect()
        })
        .collect()
}

fn main() {
    let out = std::env::var_os("LASESOM_SIM_OUT").map(std::path::PathBuf::from);
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let want = |w: &str| args.is_empty() || args.iter().any(|a| a == w);
    let threads = rayon::current_num_threads();
    if want("bar") {
        let cfg = BarConfig::default();
        let l0 = loadavg();
        let t = Instant::now();
        let set = generate_bar(&cfg, &|_| {}).expect("bar generation");
        let secs = t.elapsed().as_secs_f64();
        println!(
            "{}",
            serde_json::json!({"workload": "bar_full", "samples": set.shapes.len(), "seconds": secs, "threads": threads,
                "loadavg_1m_before": l0, "loadavg_1m_after": loadavg(), "report": set.report})
        );
        if let Some(dir) = &out {
            for (c, m) in class_means(&set).iter().enumerate() {
                let r = |v: f64| (v * 1000.0).round() / 1000.0;
                println!(
                    "{}",
                    serde_json::json!({"class": set.classes[c], "mean_z_mm": m.iter().map(|p| r(p[2] * 1000.0)).collect::<Vec<_>>(),
                        "mean_y_mm": m.iter().map(|p| r(p[1] * 1000.0)).collect::<Vec<_>>(),
                        "out_of_plane_rms_mm": r(out_of_plane_rms(m) * 1000.0), "handedness": handedness(m)})
                );
            }
            let traj =
                generate_trajectories(&TrajectoryConfig::default(), &|_| {}).expect("trajectories");
            set.to_dataset(Some(&traj))
                .save(&dir.join("bar"))
                .expect("save bar");
        }
    }
    if want("traj") {
        let cfg = TrajectoryConfig::default();
        let l0 = loadavg();
        let t = Instant::now();
        let set = generate_trajectories(&cfg, &|_| {}).expect("trajectory generation");
        let secs = t.elapsed().as_secs_f64();
        println!(
            "{}",
            serde_json::json!({"workload": "trajectories_full", "frames": set.shapes.len(), "seconds": secs, "threads": threads,
                "loadavg_1m_before": l0, "loadavg_1m_after": loadavg(), "report": set.report})
        );
    }
    for (name, per_class) in [("sheet_small", 30usize), ("sheet", 250)] {
        if !want(name) {
            continue;
        }
        let cfg = SheetConfig {
            counts: vec![per_class; 9],
            ..SheetConfig::default()
        };
        let l0 = loadavg();
        let t = Instant::now();
        let set = generate_sheet(&cfg, &|_| {}).expect("sheet generation");
        let secs = t.elapsed().as_secs_f64();
        let mut pts: Vec<usize> = set.clouds.iter().map(Vec::len).collect();
        pts.sort_unstable();
        println!(
            "{}",
            serde_json::json!({"workload": format!("{name}_{}x9", per_class), "frames": set.clouds.len(), "seconds": secs, "threads": threads,
                "points_min": pts[0], "points_median": pts[pts.len() / 2], "points_max": pts[pts.len() - 1],
                "loadavg_1m_before": l0, "loadavg_1m_after": loadavg(), "report": set.report})
        );
        if let (Some(dir), "sheet") = (&out, name) {
            set.to_dataset()
                .save(&dir.join("sheet"))
                .expect("save sheet");
        }
    }
}
