//! `REPORT.md`, rendered from the [`Summary`] alone: every number and every verdict
//! comes from this run's measurements (the explanations cite the pose ablation the
//! demo ran, not fixed sentences).

use super::summary::{CvBest, KnnRow, NestedRow, PlanRow, Summary};
use super::DemoConfig;
use std::fmt::Write as _;

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

fn mm(v: f64) -> String {
    format!("{:.2} mm", 1e3 * v)
}

fn opt<T>(v: Option<T>, f: impl Fn(T) -> String) -> String {
    v.map_or_else(|| "n/a".into(), f)
}

/// A few lines for the terminal.
pub(super) fn summary_text(s: &Summary, total: f64) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "LaSeSOM demo finished in {total:.0} s: {} bar shapes, {} sheet clouds, {} trajectory frames", s.bar_shapes, s.sheet_clouds, s.trajectory_frames);
    if let Some(p) = &s.pca {
        let _ = writeln!(
            t,
            "  PCA: first 4 components explain {} (k at 95 %: {})",
            pct(p.evr_first4),
            p.k95
        );
    }
    for k in &s.knn {
        let h = k.headline();
        let _ = writeln!(
            t,
            "  kNN {} ({}): feature space {:.3} (k = {}), latent space {:.3} (k = {})",
            k.model,
            protocol(k),
            h.feature.best_accuracy,
            h.feature.best_k,
            h.latent.best_accuracy,
            h.latent.best_k
        );
    }
    for n in &s.nested {
        let r = &n.report;
        let _ = writeln!(
            t,
            "  nested {} ({}): latent {:.3} ± {:.3}, feature space {:.3} ± {:.3}, k per fold {:?}, held-out RMS {}",
            n.model,
            r.protocol,
            r.latent.mean,
            r.latent.se,
            r.feature.mean,
            r.feature.se,
            r.chosen_k(),
            mm(r.held_out.rms_m)
        );
    }
    for p in &s.pairs {
        let _ = writeln!(
            t,
            "  geodesic ≤ linear for {}/{} random pairs ({}, line start), mean length ratio {:.4}",
            p.geodesic_not_longer, p.pairs, p.model, p.mean_length_ratio
        );
    }
    t
}

fn protocol(k: &KnnRow) -> &'static str {
    if k.grouped.is_some() {
        "group folds"
    } else {
        "random folds"
    }
}

/// The whole report.
pub(super) fn report_md(cfg: &DemoConfig, s: &Summary, total: f64) -> String {
    let mut w = String::new();
    header(&mut w, cfg, s, total);
    claims(&mut w, s);
    nested_section(&mut w, s);
    cv_section(&mut w, s);
    pose_section(&mut w, s);
    shifted_section(&mut w, s);
    transfer_section(&mut w, s);
    sealed_section(&mut w, s);
    figures_models(&mut w, s);
    figures_planning(&mut w, s);
    footer(&mut w, s);
    w
}

fn header(w: &mut String, cfg: &DemoConfig, s: &Summary, total: f64) {
    let _ = writeln!(w, "# LaSeSOM demo report\n");
    let groups = opt(s.bar_groups, |g| {
        format!("{g} chains/episodes (`groups.npy`)")
    });
    let _ = writeln!(
        w,
        "Run `{}` with seed {} in {:.0} s on this machine. Data: {} simulated foam-bar shapes (7 classes; groups: {}), {} trajectory frames, {} simulated depth-camera clouds of the foam sheet (9 classes). Everything below was measured in this run; `summary.json` holds the numbers, every folder its arrays (`.npy`) and JSON.\n",
        if cfg.quick { "lasesom-train demo --quick" } else { "lasesom-train demo" },
        s.seed, total, s.bar_shapes, groups, s.trajectory_frames, s.sheet_clouds
    );
    if cfg.quick {
        let _ = writeln!(w, "> **Quick mode**: fewer samples, harmonics and epochs than the full run. The models are under-trained; compare claims with the full `lasesom-train demo`.\n");
    }
}

/// The rule of the "best k ≈ 12" verdict, stated beside it.
const K_RULE: &str = "rule: agrees when the nested held-out accuracy at k = 12 is within one fold standard error of the best k's";

/// The verdict on "best k ≈ 12" for the nested held-out accuracy curve.
fn k_verdict(n: &NestedRow) -> String {
    let c = &n.report.latent_curve;
    if c.saturated() {
        return format!(
            "cannot tell: every k scores {:.3} ({K_RULE})",
            c.best_accuracy
        );
    }
    let se = n.report.curve_se(c.best_k).unwrap_or(0.0);
    match n.at_k12() {
        Some((a, _)) if c.best_accuracy - a <= se => format!(
            "agrees: k = 12 is {:.3} below the best, within its standard error {se:.3} ({K_RULE})",
            c.best_accuracy - a
        ),
        Some((a, _)) => format!(
            "differs: k = 12 is {:.3} below the best, more than its standard error {se:.3} ({K_RULE})",
            c.best_accuracy - a
        ),
        None => format!("not measured: k = 12 is not among the k values ({K_RULE})"),
    }
}

fn plan_verdict(p: &PlanRow) -> String {
    if !p.refined {
        return format!("equal by construction: {}", p.refine_note);
    }
    if p.geodesic_not_longer_than_linear && p.linear_not_longer_than_graph {
        return "agrees".into();
    }
    format!(
        "differs: geodesic ≤ linear {}, linear ≤ shortest path {}",
        p.geodesic_not_longer_than_linear, p.linear_not_longer_than_graph
    )
}

/// "with pose none / translation / rigid / ends: a / b / c / d" from the ablation.
fn ablation_phrase(s: &Summary, f: impl Fn(&super::summary::PoseRow) -> String) -> String {
    let names: Vec<&str> = s.pose_ablation.iter().map(|r| r.pose.as_str()).collect();
    let vals: Vec<String> = s.pose_ablation.iter().map(f).collect();
    format!("pose {}: {}", names.join(" / "), vals.join(" / "))
}

fn claims(w: &mut String, s: &Summary) {
    let _ = writeln!(w, "## The paper's claims beside ours\n");
    let _ = writeln!(w, "| paper | ours | verdict |\n|---|---|---|");
    if let Some(p) = &s.pca {
        let why = ablation_phrase(s, |r| {
            format!("{} (k = {})", pct(r.pca_evr_first4), r.pca_k95)
        });
        let verdict = if p.evr_first4 >= 0.95 {
            "agrees".to_string()
        } else {
            format!("differs; this run's pose ablation, first four components: {why}")
        };
        let _ = writeln!(w, "| PCA: k = 4 components explain ≥ 95 % of the variance of the Fourier coefficients | first 4 explain {}; k reaching 95 % = {} | {verdict} |", pct(p.evr_first4), p.k95);
    }
    for n in &s.nested {
        let c = &n.report.latent_curve;
        let _ = writeln!(w, "| best kNN k ≈ 12 ({}, nested {}) | held-out latent accuracy: best k = {} ({:.3}), k = 12: {}; k chosen by the inner CV per fold: {} | {} |", n.model, n.report.protocol, c.best_k, c.best_accuracy, opt(n.at_k12(), |(a, se)| format!("{a:.3} ± {se:.3}")), join(&n.report.chosen_k()), k_verdict(n));
    }
    for p in &s.plans {
        let len = |name: &str| {
            opt(p.methods.iter().find(|m| m.0 == name).map(|m| m.1), |v| {
                format!("{v:.4} m")
            })
        };
        let _ = writeln!(w, "| geodesic shorter than linear and shortest path ({}: {} → {}) | geodesic (line start) {}, geodesic (graph start) {}, linear {}, shortest path {} | {} (rule: agrees when the line-initialised geodesic is not longer than the line and the line not longer than the shortest graph path) |", p.name, p.from_class, p.to_class, len("geodesic"), len("geodesic-from-graph"), len("linear"), len("shortest-path"), plan_verdict(p));
    }
    for p in &s.pairs {
        let drift = p.drift_geodesic_below_linear.map_or(String::new(), |d| {
            format!(
                "; bar-length drift of the geodesic ≤ linear's in {d}/{}",
                p.pairs
            )
        });
        let verdict = if p.geodesic_not_longer == p.pairs {
            "agrees"
        } else {
            "differs"
        };
        let _ = writeln!(w, "| geodesic shorter than linear ({}, {} random pairs) | initialised on the {}: geodesic ≤ linear in {}/{} pairs ({} solver failures), mean length ratio {:.4}, worst {:.4}{drift}. Initialised on the shortest kNN-graph path (k = {}): {}/{} solved, ≤ linear in {}, mean length ratio to the line {:.4}, to the line-initialised geodesic {:.4}; the graph path itself {:.4} × the line | {verdict} (rule: agrees when every pair solved and its line-initialised geodesic is not longer than the line; a failed pair counts against. From a line start the optimiser never raises the energy, so this nearly holds by construction: the informative numbers are the length ratios) |", p.model, p.pairs, p.init, p.geodesic_not_longer, p.pairs, p.failures, p.mean_length_ratio, p.max_length_ratio, p.graph_k, p.graph_init_solved, p.pairs, p.graph_init_not_longer, p.graph_init_mean_length_ratio, p.graph_over_line_init_mean_ratio, p.graph_path_mean_length_ratio);
    }
    r2_claim(w, s);
    let _ = writeln!(w);
}

/// Line and arch against S and helix at N = 2, every pair compared.
fn r2_claim(w: &mut String, s: &Summary) {
    let at = |prefixes: &[&str]| -> Vec<(&str, f64)> {
        s.r2.iter()
            .filter(|r| prefixes.iter().any(|p| r.class.starts_with(p)))
            .filter_map(|r| {
                let i = r.harmonics.iter().position(|&n| n == 2)?;
                Some((r.class.as_str(), r.r2_holdout[i]))
            })
            .collect()
    };
    let (simple, complex) = (at(&["Line", "Arch"]), at(&["S ", "Helix"]));
    if simple.is_empty() || complex.is_empty() {
        return;
    }
    let list = |v: &[(&str, f64)]| {
        v.iter()
            .map(|(c, r)| format!("{c} {r:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let worst_simple = simple.iter().map(|x| x.1).fold(f64::INFINITY, f64::min);
    let best_complex = complex
        .iter()
        .map(|x| x.1)
        .fold(f64::NEG_INFINITY, f64::max);
    let beaten: usize = simple
        .iter()
        .map(|a| complex.iter().filter(|b| a.1 > b.1).count())
        .sum();
    let pairs = simple.len() * complex.len();
    let verdict = if beaten == pairs {
        "agrees".to_string()
    } else {
        format!("differs in {} of {pairs} pairs", pairs - beaten)
    };
    let _ = writeln!(w, "| line/arch fit better than S/helix at few harmonics | held-out R² at N = 2: {}; against {} (lowest line/arch {worst_simple:.4}, highest S/helix {best_complex:.4}) | {verdict} (rule: agrees when every line and arch class has a higher held-out R² than every S and helix class; {beaten} of {pairs} pairs do) |", list(&simple), list(&complex));
}

fn join(v: &[usize]) -> String {
    v.iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The headline: nested grouped evaluation beside the in-sample figures.
fn nested_section(w: &mut String, s: &Summary) {
    if s.nested.is_empty() {
        return;
    }
    let _ = writeln!(
        w,
        "## Nested evaluation: every fold's model fitted on its training chains (headline)\n"
    );
    let _ = writeln!(w, "Per outer fold ({} outer folds; group folds keep each chain in one fold), the pose normaliser and the model are fitted on the training chains only; the held-out chains are encoded with that fold's model and classified by a kNN fitted on the training codes, with k chosen by an inner {}-fold grouped cross-validation on the training chains' codes. The feature space goes through the same fold's pose normaliser. *In-sample* is the former protocol: one model fitted on all shapes, its fixed codes re-split into group folds (the best k picked on the test folds themselves), and that model's reconstruction of the shapes it was fitted on. Accuracies are means over the outer folds ± their standard error.\n", s.nested[0].report.config.folds, s.nested[0].report.config.inner_folds);
    let _ = writeln!(w, "| model | protocol | latent kNN, nested | feature kNN, nested | k per fold (latent) | latent kNN in-sample, k = 12 (best) | RMS held out | RMS fold models, own training chains | RMS in-sample, model on all shapes |\n|---|---|---|---|---|---|---|---|---|");
    for n in &s.nested {
        let r = &n.report;
        let ins = s
            .knn
            .iter()
            .find(|k| k.model == n.model)
            .map(|k| &k.headline().latent);
        let _ = writeln!(
            w,
            "| {} | {} | {:.3} ± {:.3} | {:.3} ± {:.3} | {} | {} | {} | {} | {} |",
            n.model,
            r.protocol,
            r.latent.mean,
            r.latent.se,
            r.feature.mean,
            r.feature.se,
            join(&r.chosen_k()),
            opt(ins, |b| format!(
                "{} ({:.3}, k = {})",
                opt(b.at_k12, |a| format!("{a:.3}")),
                b.best_accuracy,
                b.best_k
            )),
            recon(&r.held_out),
            recon(&r.train),
            recon(&n.all_data)
        );
    }
    let epochs: Vec<String> = s
        .nested
        .iter()
        .filter_map(|n| {
            Some(format!(
                "{} {} per fold ({} for the model on all shapes)",
                n.model, n.fold_epochs?, n.all_data_epochs?
            ))
        })
        .collect();
    let _ = writeln!(w, "\nEpochs: {}. Reconstruction: ordered markers as the RMS coordinate error; clouds as the per-point RMS distance to the nearest point of the other cloud (both ways) with the summed Chamfer distance (Eq. 3) beside it. Folds, chosen k and held-out accuracy at every k: `nested/<model>/nested.json`; the fold checkpoints beside it.\n", epochs.join(", "));
}

/// A reconstruction error in millimetres (clouds: with the summed Chamfer).
fn recon(e: &crate::nested::ReconError) -> String {
    match e.chamfer_m2 {
        Some(c) => format!("{} per point (Chamfer {c:.3e} m²)", mm(e.rms_m)),
        None => mm(e.rms_m),
    }
}

fn cv_cells(b: &CvBest) -> String {
    let sat = if b.saturated { " (saturated)" } else { "" };
    format!("{:.3} (k = {}){sat}", b.best_accuracy, b.best_k)
}

fn cv_section(w: &mut String, s: &Summary) {
    let _ = writeln!(
        w,
        "## kNN cross-validation in-sample: codes of the models fitted on all shapes, group folds beside random folds\n"
    );
    if s.bar_groups.is_none() {
        let _ = writeln!(w, "The data sets carry no `groups.npy`, so only random stratified folds ran: correlated samples of one chain can sit in train and test, which flatters every number below.\n");
    } else {
        let _ = writeln!(w, "Group folds keep every chain or episode in one fold (stratified like scikit-learn's `StratifiedGroupKFold`); random folds split chains across train and test. 5 folds, k = 1…30.\n");
    }
    let _ = writeln!(w, "| model | feature space | feature, group folds | latent, group folds | feature, random folds | latent, random folds |\n|---|---|---|---|---|---|");
    for k in &s.knn {
        let g =
            |f: fn(&super::summary::CvRow) -> &CvBest| opt(k.grouped.as_ref(), |r| cv_cells(f(r)));
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {} | {} |",
            k.model,
            k.feature_space,
            g(|r| &r.feature),
            g(|r| &r.latent),
            cv_cells(&k.ungrouped.feature),
            cv_cells(&k.ungrouped.latent)
        );
    }
    let _ = writeln!(w, "\nn/a under group folds: the data set has no groups, or one of its classes lives in a single group (then group folds would hold that class out of its own training set).\n");
}

fn pose_section(w: &mut String, s: &Summary) {
    if s.pose_ablation.is_empty() {
        return;
    }
    let _ = writeln!(w, "## Pose ablation (run by this demo)\n\nThe same fits on the same bar shapes with each pose normalisation (`--pose`, and `+ length` for `--pose-scale length`): PCA on the Fourier coefficients, a 4-component PCA's reconstruction, kNN at k = 12 on the marker coordinates, and the 4-d marker AE. The *dev* columns take the model fitted on the main set and the kNN classifier fitted on its main-set codes to the development set `bar-dev` (other bar lengths, stiffness, poses and noise). The default `--pose-scale length` was chosen on these columns: they are development numbers, not a check.\n");
    let _ = writeln!(w, "| pose | PCA: first 4 explain | PCA: k for 95 % | 4-component PCA RMS | 4-component PCA kNN, dev | marker-coordinate kNN (k = 12) | marker AE RMS | marker AE latent kNN (k = 12) | marker AE kNN, dev |\n|---|---|---|---|---|---|---|---|---|");
    let acc = |a: f64| format!("{a:.3}");
    for r in &s.pose_ablation {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {} | {:.3} | {} | {} | {} |",
            r.pose,
            pct(r.pca_evr_first4),
            r.pca_k95,
            mm(r.pca4_rms_m),
            opt(r.pca4_shifted_knn_k12, acc),
            r.markers_knn_k12,
            opt(r.marker_ae_rms_m, mm),
            opt(r.marker_ae_knn_k12, acc),
            opt(r.marker_ae_shifted_knn_k12, acc)
        );
    }
    let best_by = |f: &dyn Fn(&super::summary::PoseRow) -> Option<f64>| -> String {
        s.pose_ablation
            .iter()
            .filter_map(|r| f(r).map(|v| (v, r.pose.as_str())))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or("n/a".into(), |x| x.1.to_string())
    };
    let _ = writeln!(
        w,
        "\nFewest PCA components for 95 %: **{}**; smallest marker-AE reconstruction error: **{}**; best marker-AE latent kNN: **{}**; on the development set, best 4-component PCA kNN: **{}**, best marker-AE kNN: **{}**. The models above use the default, {} for markers.\n",
        best_by(&|r| Some(r.pca_k95 as f64 - r.pca_evr_first4 * 1e-3)),
        best_by(&|r| r.marker_ae_rms_m),
        best_by(&|r| r.marker_ae_knn_k12.map(|a| -a)),
        best_by(&|r| r.pca4_shifted_knn_k12.map(|a| -a)),
        best_by(&|r| r.marker_ae_shifted_knn_k12.map(|a| -a)),
        super::stages::PoseSetting::default_for(lasesom_core::ShapeKind::Markers),
    );
}

fn shifted_section(w: &mut String, s: &Summary) {
    let _ = writeln!(
        w,
        "## Development set (other seed and physics; defaults were chosen on it; models trained on the main set)\n"
    );
    let _ = writeln!(w, "Two defaults were chosen on this set (the marker pose's length scale, `--pose-scale length`, and the missing-marker fill's rank), so its numbers are development numbers; the sealed check set below is the check.\n");
    match &s.shifted {
        Some(sh) => transfer_table(w, sh, "RMS dev"),
        None => {
            let _ = writeln!(
                w,
                "Not measured: {}.\n",
                s.shifted_note.as_deref().unwrap_or("no development set")
            );
        }
    }
    if let Some(sh) = &s.shifted {
        retrained_table(w, sh);
    }
}

/// The transfer curve: fine-tuned against from scratch on shares of the
/// development set's chains.
fn transfer_section(w: &mut String, s: &Summary) {
    let _ = writeln!(w, "## Transfer learning (development set)\n");
    let Some(t) = &s.transfer else {
        let _ = writeln!(
            w,
            "Not measured: {}.\n",
            s.transfer_note.as_deref().unwrap_or("no development set")
        );
        return;
    };
    let _ = writeln!(w, "{}\n", crate::transfer::TRANSFER_RULE);
    let _ = writeln!(
        w,
        "{}\n\n![transfer kNN](transfer_knn.png) ![transfer RMS](transfer_rms.png)\n",
        crate::transfer::table_md(t)
    );
}

/// The sealed check set: reported once, for the models trained on the main set.
fn sealed_section(w: &mut String, s: &Summary) {
    let _ = writeln!(
        w,
        "## Sealed check set (other seeds and physics again; nothing was chosen on it; models trained on the main set)\n"
    );
    match &s.sealed {
        Some(sh) => transfer_table(w, sh, "RMS sealed"),
        None => {
            let _ = writeln!(
                w,
                "Not measured: {}.\n",
                s.sealed_note.as_deref().unwrap_or("no sealed set")
            );
        }
    }
}

/// Models trained on the main set, measured on another set.
fn transfer_table(w: &mut String, sh: &super::summary::ShiftedSummary, rms: &str) {
    let _ = writeln!(w, "`{}`: {} shapes, {} trajectory frames. kNN and traces use the classifier fitted on the main set's codes (k = 12).\n", sh.data, sh.shapes, sh.trajectory_frames);
    let _ = writeln!(w, "| model | RMS main (in-sample) | {rms} | latent kNN | feature-space kNN | trace agreement |\n|---|---|---|---|---|---|");
    for r in &sh.models {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {} | {} |",
            r.model,
            mm(r.main_rms_m),
            mm(r.shifted_rms_m),
            opt(r.knn_accuracy, |a| format!("{a:.3}")),
            opt(r.feature_knn_accuracy, |a| format!("{a:.3}")),
            opt(r.trace_agreement, pct)
        );
    }
    let _ = writeln!(w);
}

/// The models trained afresh on the shifted set (the method on other data).
fn retrained_table(w: &mut String, sh: &super::summary::ShiftedSummary) {
    let rows: Vec<_> = sh
        .models
        .iter()
        .filter_map(|r| r.retrained.as_ref().map(|t| (&r.model, t)))
        .collect();
    if rows.is_empty() {
        return;
    }
    let folds = if rows.iter().all(|r| r.1.grouped) {
        "group folds"
    } else {
        "random folds (no groups)"
    };
    let _ = writeln!(w, "The same settings trained afresh on the development set (is the method, not the trained model, valid on data made differently?); 5-fold {folds} on the codes of the model fitted on all of the set's shapes (in-sample), k = 12 and the best k:\n");
    let _ = writeln!(w, "| model | latent dims | RMS | feature kNN (k = 12; best) | latent kNN (k = 12; best) | trace agreement |\n|---|---|---|---|---|---|");
    let cv = |b: &super::summary::CvBest| {
        format!(
            "{} ({:.3}, k = {})",
            opt(b.at_k12, |a| format!("{a:.3}")),
            b.best_accuracy,
            b.best_k
        )
    };
    for (name, t) in rows {
        let _ = writeln!(
            w,
            "| {name} | {} | {} | {} | {} | {} |",
            t.latent_dim,
            mm(t.rms_m),
            cv(&t.cv.feature),
            cv(&t.cv.latent),
            opt(t.trace_agreement, pct)
        );
    }
    let _ = writeln!(w);
}

fn fig(w: &mut String, title: &str, file: &str, text: &str) {
    let _ = writeln!(w, "### {title}\n\n{text}\n\n![{title}]({file})\n");
}

fn figures_models(w: &mut String, s: &Summary) {
    let _ = writeln!(w, "## Figures in the paper's order\n");
    for (name, text) in [("pca", "Each panel traverses one latent dimension from the central shape (raw shape in the third colour); the two colours are the increasing and decreasing directions. Shapes are in the model frame (pose removed)."), ("marker-ae", "The same for the marker autoencoder; traversals are geodesic updates of the straight latent steps (Alg. 2)."), ("pointnet-ae", "The same for the PointNet autoencoder on the sheet clouds.")] {
        fig(w, &format!("Fig. 6 analogue: semantic feature analysis ({name})"), &format!("fig6_semantic_{name}.png"), text);
    }
    let r2txt: Vec<String> =
        s.r2.iter()
            .map(|r| {
                format!(
                    "{}: {}",
                    r.class,
                    r.r2_holdout
                        .iter()
                        .map(|v| format!("{v:.3}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
            .collect();
    fig(w, "Fig. 7a analogue: Fourier R² vs harmonics", "fig7a_fourier_r2.png", &format!("R² = 1 − Σ(y−f)²/Σ(y−ȳ)² at the markers (fit) and for each marker left out of the fit (held-out). With 8 markers the fit interpolates once the descriptor has as many coefficients as markers, so only the held-out curve measures the descriptor. Held-out R² for N = 1…: {}.", r2txt.join("; ")));
    if let Some(p) = &s.pca {
        let evr: Vec<String> = p.evr.iter().map(|v| format!("{v:.4}")).collect();
        fig(
            w,
            "PCA explained variance",
            "pca_explained_variance.png",
            &format!("Explained-variance ratios: {}.", evr.join(", ")),
        );
    }
    let loss = |v: Option<f64>| opt(v, |v| format!("{v:.3e}"));
    if let Some(r) = &s.marker_ae {
        fig(w, "Fig. 7b analogue: marker AE loss", "fig7b_marker_ae_loss.png", &format!("{} epochs; final train/validation loss {} / {}; reconstruction {} = {:.3e} (RMS {}).", r.epochs_done, loss(r.final_train_loss), loss(r.final_val_loss), r.reconstruction.metric, r.reconstruction.all, opt(r.reconstruction.rms_m, mm)));
    }
    if let Some(r) = &s.pointnet_ae {
        fig(
            w,
            "Fig. 7c analogue: PointNet AE loss",
            "fig7c_pointnet_ae_loss.png",
            &format!(
                "{} epochs; final train/validation loss {} / {}; reconstruction {} = {:.3e} m² (summed over both clouds' points), {} per point RMS.",
                r.epochs_done,
                loss(r.final_train_loss),
                loss(r.final_val_loss),
                r.reconstruction.metric,
                r.reconstruction.all,
                opt(s.nested.iter().find(|n| n.model == "pointnet-ae"), |n| mm(n.all_data.rms_m))
            ),
        );
    }
    for (name, file) in [
        ("pca", "fig7d_knn_accuracy_pca.png"),
        ("marker-ae", "fig7d_knn_accuracy_marker_ae.png"),
    ] {
        let Some(k) = s.knn.iter().find(|k| k.model == name) else {
            continue;
        };
        let h = k.headline();
        fig(w, &format!("Fig. 7d analogue: kNN accuracy vs k ({name})"), file, &format!("5-fold {} cross-validation, {} against the latent codes: feature space {:.3} (k = {}), latent {:.3} (k = {}).", protocol(k), k.feature_space, h.feature.best_accuracy, h.feature.best_k, h.latent.best_accuracy, h.latent.best_k));
    }
    for t in &s.trace {
        fig(w, &format!("Fig. 11a analogue: semantic deformation trace ({})", t.model), &format!("fig11a_trace_{}.png", t.model), &format!("{} frames classified into {} segments; agreement with the trajectory's gripper-phase labels {}.", t.frames, t.segments, opt(t.agreement, pct)));
    }
}

fn figures_planning(w: &mut String, s: &Summary) {
    for p in &s.plans {
        let file = match p.name.as_str() {
            "bar_marker-ae" => "fig12_plan_bar_marker_ae.png",
            "bar_pca" => "fig12_plan_bar_pca.png",
            _ => "fig13_plan_sheet_pointnet_ae.png",
        };
        let mut text = format!("{} → {} (samples {} → {}), model {}, kNN graph k = {}; refined by the geodesic optimiser: {} ({}). Shapes are placed in the world between the start and target poses.\n\n| method | manifold arc length (m) | energy | largest step (m) | feasibility |\n|---|---|---|---|---|\n", p.from_class, p.to_class, p.from, p.to, p.model, p.k, p.refined, p.refine_note);
        for (name, len, e, step, f) in &p.methods {
            let _ = writeln!(text, "| {name} | {len:.4} | {e:.4e} | {step:.4} | {f} |");
        }
        let n = if p.name.starts_with("sheet") { 13 } else { 12 };
        fig(
            w,
            &format!("Fig. {n} analogue: latent shape planning ({})", p.name),
            file,
            &text,
        );
    }
}

fn footer(w: &mut String, s: &Summary) {
    let _ = writeln!(w, "## Stage times\n\n| stage | seconds |\n|---|---|");
    for (n, t) in &s.stages {
        let _ = writeln!(w, "| {n} | {t:.1} |");
    }
    let _ = writeln!(w, "\n## Files\n\n`models/{{pca,marker-ae,pointnet-ae}}/`: checkpoints (`model.json` with the pose normaliser, weights, `latent.npy`, `report.json`, `train_log.csv`). `ablation/`: the pose-ablation fits. `plan_*/`: `plan.json` (with the start and target poses) and `<method>_{{codes,shapes}}.npy` (shapes in the world frame). `semantic_*/`: `semantic_shapes.npy` `[dims, 2, T, points, 3]` (steps t = 1…T, model frame). `trace_*/`: `trace.json`, `trace_projected.npy`. `classify_*/classify.json` (random and group folds). `data_bar/`, `data_sheet/`: the exact data the models saw. `summary.json`: every number of this report.");
}
