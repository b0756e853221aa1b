//! Benchmarks of the data generators, one JSON line per workload:
//! `cargo bench -p lasesom-sim --bench sim [-- bar|traj|sheet ...]`.
//! Reports wall time, rayon threads, the 1-minute load average before and after,
//! and the generator's report.

use lasesom_sim::bar::{generate_bar, BarConfig};
use lasesom_sim::sheet::{generate_sheet, SheetConfig};
use lasesom_sim::trajectory::{generate_trajectories, TrajectoryConfig};
use std::time::Instant;

fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg").ok().and_then(|s| s.split_whitespace().next()?.parse().ok()).unwrap_or(f64::NAN)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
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
        let cfg = SheetConfig { counts: vec![per_class; 9], ..SheetConfig::default() };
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
    }
}
