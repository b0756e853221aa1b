use lasesom_core::{Decoder, Mat};
use std::time::Instant;
fn main() {
    let p = lasesom_nn::MlpDecoder::new(
        lasesom_nn::anchor_pointnet_decoder(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/fixtures/anchors/pointnet_decoder.npz"
        ))
        .unwrap(),
        None,
    )
    .unwrap();
    for n in [10usize, 50] {
        let z = Mat {
            rows: n,
            cols: 64,
            data: (0..n * 64).map(|i| (i % 7) as f64 * 0.1).collect(),
        };
        let v = Mat {
            rows: n,
            cols: 1536,
            data: vec![0.01; n * 1536],
        };
        let reps = 50;
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(p.decode(&z));
        }
        let td = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(p.pullback(&z, &v));
        }
        let tp = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(p.decode_and_pullback(&z, &mut |_y: &Mat| v.clone()));
        }
        let tdp = t.elapsed().as_secs_f64() / reps as f64;
        println!("n={n} decode {:.3} ms, pullback(incl fwd) {:.3} ms, decode_and_pullback {:.3} ms; fwd GFLOP/s {:.2}", td*1e3, tp*1e3, tdp*1e3, 2.0*n as f64*(64.0*256.0+256.0*512.0+512.0*1536.0)/td/1e9);
    }
}
