use lasesom_sim::bar::*;
use lasesom_sim::newton::NewtonOptions;
use lasesom_sim::rod::RodParams;

#[test]
#[ignore]
fn explore_modes() {
    let p = RodParams::default();
    let regs = default_regions();
    let opt = NewtonOptions::default();
    for (k, r) in regs.iter().enumerate() {
        for corner in 0..3 {
            let pick = |v: [f64; 2]| match corner { 0 => v[0], 1 => 0.5 * (v[0] + v[1]), _ => v[1] };
            let s = GripState { compression: pick(r.compression), arch_tilt: pick(r.arch_tilt), s_tilt: pick(r.s_tilt), twist: pick(r.twist) };
            let mut rod = neutral_bar(&p);
            let t = std::time::Instant::now();
            let it = ramp_from_straight(&mut rod, &s, &opt);
            let r = lasesom_sim::newton::minimize(&mut rod, &opt);
            let chk = check_bar(&rod, &r, Some(k));
            println!("{} {:?} it={:?} {:?} res={:.2e} stable={} chk={:?} hand={:.3e} oop={:.4}", BAR_CLASSES[k], s, it, t.elapsed(), r.residual, r.stable, chk, handedness(&rod.x), out_of_plane_rms(&rod.x));
            let m = rod.markers(8);
            println!("   {}", m.iter().map(|x| format!("({:.3},{:.3},{:.3})", x[0], x[1], x[2])).collect::<Vec<_>>().join(" "));
        }
    }
}

#[test]
#[ignore]
fn explore_s_grid() {
    let p = RodParams::default();
    let opt = NewtonOptions::default();
    for c in [0.0, 0.02, 0.04, 0.06, 0.08, 0.12] {
        let mut line = String::new();
        for a in [10.0f64, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0] {
            let s = GripState { compression: c, arch_tilt: 0.0, s_tilt: a.to_radians(), twist: 0.0 };
            let mut rod = neutral_bar(&p);
            let _ = ramp_from_straight(&mut rod, &s, &opt);
            let r = lasesom_sim::newton::minimize(&mut rod, &opt);
            let chk = check_bar(&rod, &r, Some(3));
            line += &format!(" {}", match chk { Ok(_) => "ok".to_string(), Err(e) => format!("{e:?}") });
        }
        println!("c={c}: {line}");
    }
    for c in [0.1, 0.2, 0.3, 0.4] {
        let mut line = String::new();
        for a in [4.0f64, 8.0, 12.0] {
            let s = GripState { compression: c, arch_tilt: a.to_radians(), s_tilt: 0.0, twist: 0.0 };
            let mut rod = neutral_bar(&p);
            let _ = ramp_from_straight(&mut rod, &s, &opt);
            let r = lasesom_sim::newton::minimize(&mut rod, &opt);
            let chk = check_bar(&rod, &r, Some(1));
            line += &format!(" {}", match chk { Ok(_) => "ok".to_string(), Err(e) => format!("{e:?}") });
        }
        println!("arch c={c}: {line}");
    }
}

#[test]
#[ignore]
fn explore_traj() {
    use lasesom_sim::trajectory::*;
    let cfg = TrajectoryConfig::default();
    let t = std::time::Instant::now();
    let set = generate_trajectories(&cfg, &|_| {}).unwrap();
    println!("{:?} {:?}", t.elapsed(), set.report);
    let mut hist = vec![0; 7];
    for &l in &set.labels { hist[l] += 1; }
    println!("labels {hist:?}");
}
