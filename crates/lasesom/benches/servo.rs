//! One control step of the shape servo on the shipped marker AE, as a JSON line:
//! encode the observed markers, decode and place them, the far-off-code check,
//! the Broyden update, the damped least-squares solve, the waypoint logic and
//! the step limits (`Servo::step`, the rig excluded).
//!
//! `cargo bench --profile dev -p lasesom --bench servo`
//!
//! The observations are a bundled shape moved by small seeded gripper-like
//! perturbations (the step's cost does not depend on the physics); 12
//! exploratory steps first, then 2,000 timed servo steps; median and minimum.

use lasesom_control::{LatentFeedback, Observation, Servo, ServoConfig};
use lasesom_core::Shape;
use lasesom_models::LatentModel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let model = LatentModel::load(&root.join("models/marker-ae")).expect("models/marker-ae");
    let data = lasesom_data::Dataset::load(&root.join("datasets/bar")).expect("datasets/bar");
    let stats = model.input_stats().cloned().expect("input statistics");
    let codes = model.training_codes().expect("latent.npy");
    let fb = LatentFeedback {
        encoder: &model,
        decoder: &model,
        pose: model.meta().pose.clone(),
        guard: Some(Box::new(move |z: &[f64]| stats.check_code(&codes, z).ratio)),
    };
    let (start, target) = (&data.shapes[100], &data.shapes[104]);
    let cfg = ServoConfig {
        max_steps: usize::MAX,
        stall_steps: usize::MAX,
        max_span: 1.0,
        ..ServoConfig::default()
    };
    let mut servo = Servo::new(cfg, &fb, vec![lasesom_core::flatten(target)], None, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let g0 = [
        [-0.25, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        [0.25, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
    ];
    let obs = |rng: &mut ChaCha8Rng| -> Observation {
        let d: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.002..0.002));
        let markers: Shape = start
            .iter()
            .enumerate()
            .map(|(j, p)| std::array::from_fn(|k| p[k] + d[k] * j as f64 / 7.0))
            .collect();
        let mut g = g0;
        g[1][0] += d[0];
        g[1][1] += d[1];
        Observation {
            markers,
            grippers: g,
        }
    };
    for _ in 0..12 {
        servo.step(&obs(&mut rng));
    }
    let mut t = Vec::with_capacity(2000);
    for _ in 0..2000 {
        let o = obs(&mut rng);
        let s = Instant::now();
        let a = servo.step(&o);
        t.push(s.elapsed().as_secs_f64());
        assert!(a.grippers.iter().flatten().all(|v| v.is_finite()));
    }
    t.sort_by(f64::total_cmp);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "{{\"bench\":\"servo_step\",\"model\":\"models/marker-ae\",\"unit\":\"one control step\",\"median_s\":{:.3e},\"min_s\":{:.3e},\"p99_s\":{:.3e},\"runs\":{},\"loadavg_1m\":{}}}",
        t[t.len() / 2],
        t[0],
        t[t.len() * 99 / 100],
        t.len(),
        load.split_whitespace().next().unwrap_or("null")
    );
}
