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

#[test]
#[ignore]
fn explore_sheet() {
    use lasesom_sim::sheet::*;
    let mut cfg = SheetConfig::default();
    cfg.counts = vec![10; 9];
    cfg.frames_per_chain = 5;
    let t = std::time::Instant::now();
    let set = generate_sheet(&cfg, &|_| {}).unwrap();
    println!("{:?} {:?}", t.elapsed(), set.report);
    for c in 0..9 {
        let idx: Vec<usize> = (0..set.labels.len()).filter(|&i| set.labels[i] == c).collect();
        let npts: Vec<usize> = idx.iter().map(|&i| set.clouds[i].len()).collect();
        let m = &set.meshes[idx[0]];
        let zc = m[9 * 13 + 6][2];
        let zmax = m.iter().map(|p| p[2]).fold(f64::MIN, f64::max);
        let zmin = m.iter().map(|p| p[2]).fold(f64::MAX, f64::min);
        println!("{} pts {:?} zc {:.3} zmin {:.3} zmax {:.3} grip {:?}", SHEET_CLASSES[c], npts, zc, zmin, zmax, set.grip[idx[0]]);
    }
}

#[test]
#[ignore]
fn explore_sheet_trace() {
    use lasesom_sim::sheet::*;
    let cfg = SheetConfig::default();
    let mut sh = Sheet::new(&cfg);
    let regs = default_sheet_regions();
    for k in [1usize, 5] {
        let r = regs[k];
        let mut from = SheetGrip { kind: r.kind, compression: 0.0, tilt: 0.0, fold: 0.0, pull: 0.0 };
        sh.set_grip(&from);
        let to = SheetGrip { kind: r.kind, compression: r.compression[1], tilt: r.tilt[1], fold: r.fold[1], pull: r.pull[1] };
        for step in 0..4 {
            let t = (step + 1) as f64 / 4.0;
            let g = SheetGrip { kind: r.kind, compression: to.compression * t, tilt: to.tilt * t, fold: to.fold * t, pull: to.pull * t };
            let res = continue_sheet(&mut sh, &from, &g, &cfg.newton);
            eprintln!("class {k} step {step}: {:?}", res.map(|(r, i)| (r.converged, r.iterations, i)));
            from = g;
        }
    }
}

#[test]
#[ignore]
fn explore_bending_ratio() {
    use lasesom_sim::sheet::*;
    for nodes in [[19usize, 13usize], [37, 25], [25, 13], [13, 13]] {
        for axis in 0..2 {
            let cfg = SheetConfig { nodes, ..SheetConfig::default() };
            let mut sheet = Sheet::new(&cfg);
            let r = 0.2;
            let rest = sheet.rest.clone();
            for (x, p) in sheet.x.iter_mut().zip(&rest) {
                let u = p[axis];
                let t = u / r;
                *x = if axis == 0 { [r * t.sin(), p[1], r * (1.0 - t.cos())] } else { [p[0], r * t.sin(), r * (1.0 - t.cos())] };
            }
            let d = cfg.youngs_modulus * cfg.thickness.powi(3) / (12.0 * (1.0 - cfg.poisson_ratio.powi(2)));
            let expect = 0.5 * d / (r * r) * cfg.size[0] * cfg.size[1];
            println!("nodes {nodes:?} axis {axis}: ratio {}", sheet.bending_energy() / expect);
        }
    }
}
