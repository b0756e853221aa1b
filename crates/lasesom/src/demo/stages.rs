//! The demo's stages, each a method of [`Run`] that fills the [`Summary`].

use super::summary::{
    CvRow, KnnRow, NestedRow, PairStats, PcaSummary, PlanRow, PoseRow, R2Row, RetrainedRow,
    ShiftedRow, ShiftedSummary, Summary, TraceRow,
};
use super::{class_name, load_or_simulate, per_class, save_subset, subsample, DemoConfig, Stage};
use crate::classify::{classify_loaded, ClassifyJob};
use crate::error::bail;
use crate::error::{Context, Result};
use crate::inputs::InputOptions;
use crate::load::{self, Loaded};
use crate::nested::{nested_evaluate, reconstruction_error, FoldContext, NestedConfig};
use crate::output::prepare_out_dir;
use crate::plan::{self, PlanJob};
use crate::semantic::{self, SemanticJob};
use crate::trace::{self, TraceJob};
use lasesom_core::{flatten, Decoder, Mat};
use lasesom_data::Dataset;
use lasesom_features::fourier::FourierConfig;
use lasesom_features::{pose::DEFAULT_UP, PoseMode, PoseNormalizer, ScaleMode};
use lasesom_geometry::{solve_geodesics, GeodesicConfig, GeodesicProblem, Init};
use lasesom_models::{FeatureKind, LatentModel, LatentSize, ModelKind, TrainConfig, TrainReport};
use lasesom_planning::{
    compare_on_folds, random_pairs, semantic_trace, stratified_folds, stratified_group_folds,
    FeatureSpace, GraphConfig, KnnClassifier, KnnGraph, PlanConfig, PlanReport,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// One demo run in progress.
pub(super) struct Run<'a> {
    pub cfg: &'a DemoConfig,
    pub out: PathBuf,
    pub stop: Arc<AtomicBool>,
    pub stages: Vec<Stage>,
    pub s: Summary,
}

/// The three trained models with the data they were trained on.
struct Models {
    pca: Loaded,
    mae: Loaded,
    pn: Loaded,
}

impl Models {
    fn named(&self) -> [(&'static str, &Loaded); 3] {
        [
            ("pca", &self.pca),
            ("marker-ae", &self.mae),
            ("pointnet-ae", &self.pn),
        ]
    }
}

impl Run<'_> {
    /// Runs `f` as the named stage: announces it, times it, names it in errors.
    fn stage<T>(
        &mut self,
        name: &'static str,
        f: impl FnOnce(&mut Self) -> Result<T>,
    ) -> Result<T> {
        eprintln!("── {name}");
        let t0 = Instant::now();
        let r = f(self).with_context(|| format!("demo stage `{name}`"))?;
        let seconds = t0.elapsed().as_secs_f64();
        eprintln!("   done in {seconds:.1} s");
        self.stages.push(Stage { name, seconds });
        if self.stop.load(Ordering::SeqCst) {
            bail!("interrupted after stage `{name}`");
        }
        Ok(r)
    }

    /// Every stage in order.
    pub fn all(&mut self) -> Result<()> {
        let (bar, sheet) = self.stage("data", Self::data)?;
        self.stage("fourier-r2", |r| r.fourier_r2(&bar))?;
        self.stage("pca", |r| r.pca(&bar))?;
        self.stage("marker-ae", |r| r.marker_ae(&bar))?;
        self.stage("pointnet-ae", |r| r.pointnet_ae(&sheet))?;
        let m = Models {
            pca: load::load(
                &self.out.join("models/pca"),
                &bar.dir,
                &InputOptions::default(),
            )?,
            mae: load::load(
                &self.out.join("models/marker-ae"),
                &bar.dir,
                &InputOptions::default(),
            )?,
            pn: load::load(
                &self.out.join("models/pointnet-ae"),
                &sheet.dir,
                &InputOptions::default(),
            )?,
        };
        self.stage("pose-ablation", |r| r.pose_ablation(&bar, &m))?;
        self.stage("knn-cv", |r| r.knn(&m))?;
        self.stage("nested", |r| r.nested(&bar, &sheet, &m))?;
        self.stage("semantic", |r| r.semantic(&m))?;
        self.stage("trace", |r| r.trace(&m))?;
        self.stage("planning", |r| r.planning(&m))?;
        self.stage("pairs", |r| r.pairs(&m))?;
        self.stage("explore", |r| {
            crate::explore::demo_page(&r.out, &m.mae, r.cfg.seed).map(drop)
        })?;
        self.stage("servo", |r| {
            r.s.servo = crate::servo::demo_suite(&r.cfg.datasets, r.cfg.quick, r.cfg.seed)?;
            Ok(())
        })?;
        self.stage("shifted", |r| r.shifted(&m))?;
        self.stage("transfer", |r| r.transfer(&m))?;
        // last, and once: nothing may be chosen after looking at it
        self.stage("sealed", |r| r.sealed(&m))
    }

    fn data(&mut self) -> Result<(Dataset, Dataset)> {
        let bar = load_or_simulate(self.cfg, "bar")?;
        let sheet = load_or_simulate(self.cfg, "sheet")?;
        let bar = match self.cfg.bar_limit {
            Some(n) => subsample(&bar, n),
            None => bar,
        };
        let sheet = match self.cfg.sheet_per_class {
            Some(n) => per_class(&sheet, n),
            None => sheet,
        };
        let bar = save_subset(&bar, &self.out.join("data_bar"))?;
        let sheet = save_subset(&sheet, &self.out.join("data_sheet"))?;
        if bar.labels.is_none() {
            bail!("the bar data set {} has no labels", bar.dir.display());
        }
        self.s.bar_shapes = bar.len();
        self.s.sheet_clouds = sheet.len();
        self.s.trajectory_frames = bar.trajectory.as_ref().map_or(0, |t| t.shapes.len());
        self.s.bar_groups = group_count(&bar);
        self.s.sheet_groups = group_count(&sheet);
        Ok((bar, sheet))
    }

    fn fourier_r2(&mut self, bar: &Dataset) -> Result<()> {
        let labels = bar.labels.as_ref().expect("checked in data");
        let harmonics: Vec<usize> = (1..=self.cfg.max_harmonics).collect();
        let curves = lasesom_features::r2::r2_curves(
            &FourierConfig::new(1),
            &harmonics,
            &bar.shapes,
            labels,
            None,
        )?;
        self.s.r2 = curves
            .iter()
            .map(|c| R2Row {
                class: class_name(bar, c.class),
                harmonics: c.harmonics.clone(),
                r2_fit: c.r2_fit.clone(),
                r2_holdout: c.r2_holdout.clone(),
            })
            .collect();
        crate::output::write_json(&self.out.join("fourier_r2.json"), &self.s.r2)?;
        r2_chart(&self.s.r2, &self.out.join("fig7a_fourier_r2.png"))
    }

    fn pca(&mut self, bar: &Dataset) -> Result<()> {
        let dir = self.out.join("models/pca");
        let tc = pca_config(self.cfg.harmonics, LatentSize::Auto(0.95), None);
        let report = train_model(tc, bar, &dir, &self.stop)?;
        let evr = pca_spectrum(self.cfg, bar, None, &self.out, &self.stop)?;
        evr_chart(
            &evr,
            self.cfg.harmonics,
            &self.out.join("pca_explained_variance.png"),
        )?;
        self.s.pca = Some(PcaSummary {
            k95: report.latent_dim,
            evr_first4: evr.iter().take(4).sum(),
            evr,
            report,
        });
        Ok(())
    }

    fn marker_ae(&mut self, bar: &Dataset) -> Result<()> {
        let dir = self.out.join("models/marker-ae");
        let r = train_marker_ae(self.cfg, bar, &dir, None, &self.stop)?;
        std::fs::copy(
            dir.join("loss_curves.png"),
            self.out.join("fig7b_marker_ae_loss.png"),
        )
        .context("copying the marker AE loss curve")?;
        self.s.marker_ae = Some(r);
        Ok(())
    }

    fn pointnet_ae(&mut self, sheet: &Dataset) -> Result<()> {
        let dir = self.out.join("models/pointnet-ae");
        let tc = pointnet_config(self.cfg, self.cfg.pointnet_epochs);
        let r = train_model(tc, sheet, &dir, &self.stop)?;
        std::fs::copy(
            dir.join("loss_curves.png"),
            self.out.join("fig7c_pointnet_ae_loss.png"),
        )
        .context("copying the PointNet AE loss curve")?;
        self.s.pointnet_ae = Some(r);
        Ok(())
    }

    /// The same fits with each pose normalisation: PCA spectrum and 4-component
    /// reconstruction, marker-coordinate kNN, and (full demo) the marker AE.
    fn pose_ablation(&mut self, bar: &Dataset, m: &Models) -> Result<()> {
        let labels = bar.labels.as_ref().expect("checked in data");
        let folds = headline_folds(bar, self.cfg.seed)?;
        let default = PoseSetting::default_for(bar.kind);
        let shifted = self.shifted_set()?;
        let on_shifted = |model: &LatentModel| -> Result<Option<f64>> {
            let Some(sh) = &shifted else { return Ok(None) };
            let truth = sh.labels.as_ref().context("shifted set without labels")?;
            let train = model.encode_shapes(&bar.shapes)?;
            let test = model.encode_shapes(&sh.shapes)?;
            Ok(Some(transfer_accuracy(&train, labels, &test, truth)?))
        };
        for mode in PoseSetting::ABLATION {
            let evr = pca_spectrum(self.cfg, bar, Some(mode), &self.out, &self.stop)?;
            let dir = self.out.join(format!("ablation/pca4_{}", mode.slug()));
            let tc = pca_config(self.cfg.harmonics, LatentSize::Fixed(4), Some(mode));
            train_model(tc, bar, &dir, &self.stop)?;
            let pca4_model = LatentModel::load(&dir)?;
            let pca4 = pca4_model.reconstruction_rms(&bar.shapes)?;
            let pca4_shifted = on_shifted(&pca4_model)?;
            let markers = pose_markers(bar, mode)?;
            let knn = |codes: &Mat| -> Result<f64> {
                let c =
                    compare_on_folds(FeatureSpace::Points(&markers), codes, labels, &folds, &[12])?;
                Ok(c.latent.best_accuracy)
            };
            let markers_knn = knn(&markers)?;
            let mae = if mode == default {
                Some(&m.mae.model)
            } else {
                None
            };
            let trained;
            let mae = match (mae, self.cfg.ablate_marker_ae) {
                (Some(x), _) => Some(x),
                (None, true) => {
                    let dir = self.out.join(format!("ablation/marker-ae_{}", mode.slug()));
                    train_marker_ae(self.cfg, bar, &dir, Some(mode), &self.stop)?;
                    trained = LatentModel::load(&dir)?;
                    Some(&trained)
                }
                (None, false) => None,
            };
            let (mae_rms, mae_knn, mae_shifted) = match mae {
                Some(x) => (
                    Some(x.reconstruction_rms(&bar.shapes)?),
                    Some(knn(&x.encode_shapes(&bar.shapes)?)?),
                    on_shifted(x)?,
                ),
                None => (None, None, None),
            };
            self.s.pose_ablation.push(PoseRow {
                pose: mode.to_string(),
                pca_k95: evr
                    .iter()
                    .scan(0.0, |c, v| {
                        *c += v;
                        Some(*c)
                    })
                    .take_while(|&c| c < 0.95)
                    .count()
                    + 1,
                pca_evr_first4: evr.iter().take(4).sum(),
                pca4_rms_m: pca4,
                pca4_shifted_knn_k12: pca4_shifted,
                marker_ae_rms_m: mae_rms,
                marker_ae_knn_k12: mae_knn,
                marker_ae_shifted_knn_k12: mae_shifted,
                markers_knn_k12: markers_knn,
            });
        }
        Ok(())
    }

    fn knn(&mut self, m: &Models) -> Result<()> {
        for (name, l) in m.named() {
            let job = ClassifyJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                folds: 5,
                k_values: (1..=30).collect(),
                seed: self.cfg.seed,
                out: self.out.join(format!("classify_{name}")),
                inputs: InputOptions::default(),
            };
            let d = prepare_out_dir(&job.out)?;
            let c = classify_loaded(l, &job, &d)?;
            let row = |x: &lasesom_planning::SpaceComparison| CvRow {
                feature: (&x.feature).into(),
                latent: (&x.latent).into(),
            };
            self.s.knn.push(KnnRow {
                model: name.into(),
                feature_space: c.feature_space.clone(),
                ungrouped: row(&c.ungrouped),
                grouped: c.grouped.as_ref().map(row),
            });
            if name != "pointnet-ae" {
                std::fs::copy(
                    d.join("knn_accuracy.png"),
                    self.out
                        .join(format!("fig7d_knn_accuracy_{}.png", name.replace('-', "_"))),
                )?;
            }
        }
        Ok(())
    }

    /// The nested grouped evaluation of the three models (the headline): every
    /// fold's model fitted on its training chains with the settings of the model
    /// fitted on all shapes (PointNet: `nested_pointnet_epochs`).
    fn nested(&mut self, bar: &Dataset, sheet: &Dataset, m: &Models) -> Result<()> {
        let c = self.cfg;
        let stop: &AtomicBool = &self.stop;
        let ncfg = NestedConfig {
            seed: c.seed,
            ..NestedConfig::default()
        };
        let pca = pca_config(c.harmonics, LatentSize::Auto(0.95), None);
        let mae = marker_ae_config(c, None);
        let pn = pointnet_config(c, c.nested_pointnet_epochs);
        let runs: [(&str, &Dataset, &Loaded, &TrainConfig, Option<usize>); 3] = [
            ("pca", bar, &m.pca, &pca, None),
            ("marker-ae", bar, &m.mae, &mae, Some(c.marker_epochs)),
            ("pointnet-ae", sheet, &m.pn, &pn, Some(c.pointnet_epochs)),
        ];
        for (name, data, l, tc, all_epochs) in runs {
            let fit = |d: &Dataset, ctx: &FoldContext| fit_quiet(tc, d, &ctx.dir, stop);
            let dir = self.out.join("nested").join(name);
            let report = nested_evaluate(data, &ncfg, &fit, &dir)
                .with_context(|| format!("nested evaluation of {name}"))?;
            crate::output::write_json(&dir.join("nested.json"), &report)?;
            let feature_space = (self.s.knn.iter())
                .find(|k| k.model == name)
                .map_or_else(|| "features".into(), |k| k.feature_space.clone());
            self.s.nested.push(NestedRow {
                model: name.into(),
                feature_space,
                fold_epochs: all_epochs.map(|_| tc.optim.epochs),
                all_data_epochs: all_epochs,
                all_data: reconstruction_error(&l.model, &l.data.shapes)?,
                report,
            });
        }
        Ok(())
    }

    fn semantic(&mut self, m: &Models) -> Result<()> {
        for (name, l) in m.named() {
            let job = SemanticJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                from: None,
                delta: None,
                steps: if self.cfg.quick { 4 } else { 6 },
                out: self.out.join(format!("semantic_{name}")),
                seed: self.cfg.seed,
                inputs: InputOptions::default(),
            };
            let d = prepare_out_dir(&job.out)?;
            semantic::semantic_loaded(l, &job, &d)?;
            std::fs::copy(
                d.join("semantic.png"),
                self.out.join(format!("fig6_semantic_{name}.png")),
            )?;
        }
        Ok(())
    }

    fn trace(&mut self, m: &Models) -> Result<()> {
        for (name, l) in [("pca", &m.pca), ("marker-ae", &m.mae)] {
            if l.data.trajectory.is_none() {
                continue;
            }
            let job = TraceJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                k: 12,
                out: self.out.join(format!("trace_{name}")),
                inputs: InputOptions::default(),
            };
            let d = prepare_out_dir(&job.out)?;
            let r = trace::trace_loaded(l, &job, &d)?;
            std::fs::copy(
                d.join("trace.png"),
                self.out.join(format!("fig11a_trace_{name}.png")),
            )?;
            self.s.trace.push(TraceRow {
                model: name.into(),
                frames: r.classes.len(),
                segments: r.segments.len(),
                agreement: r.agreement.as_ref().map(|a| a.accuracy),
            });
        }
        Ok(())
    }

    /// Line → S on the bar (marker AE, PCA) and plane → fold on the sheet.
    fn planning(&mut self, m: &Models) -> Result<()> {
        let pc = PlanConfig {
            steps: self.cfg.steps,
            k: 12,
            seed: self.cfg.seed,
            ..PlanConfig::default()
        };
        for (name, l, fig) in [
            ("bar_marker-ae", &m.mae, "fig12_plan_bar_marker_ae.png"),
            ("bar_pca", &m.pca, "fig12_plan_bar_pca.png"),
            (
                "sheet_pointnet-ae",
                &m.pn,
                "fig13_plan_sheet_pointnet_ae.png",
            ),
        ] {
            let (a, b) = if name.starts_with("bar") {
                (class_index(l, "Line", 0)?, class_index(l, "S ", 3)?)
            } else {
                let last = l.data.num_classes().unwrap_or(1).saturating_sub(1);
                (class_index(l, "Plane", 0)?, class_index(l, "Fold", last)?)
            };
            let job = PlanJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                from: a.to_string(),
                to: b.to_string(),
                out: self.out.join(format!("plan_{name}")),
                config: pc.clone(),
                auto_k: true,
                inputs: InputOptions::default(),
            };
            let d = prepare_out_dir(&job.out)?;
            let (r, k) = plan::plan_loaded(l, &job, &d)?;
            std::fs::copy(d.join("plan_shapes.png"), self.out.join(fig))?;
            self.s.plans.push(plan_row(name, l, a, b, &r, k));
        }
        Ok(())
    }

    fn pairs(&mut self, m: &Models) -> Result<()> {
        let c = self.cfg;
        self.s.pairs.push(pair_stats(
            "marker-ae",
            &m.mae,
            c.pairs,
            c.steps,
            c.seed,
            true,
        )?);
        let n = (c.pairs / 5).max(5);
        self.s
            .pairs
            .push(pair_stats("pointnet-ae", &m.pn, n, c.steps, c.seed, false)?);
        Ok(())
    }

    /// The shifted check set, when the data folder has one.
    fn shifted_set(&self) -> Result<Option<Dataset>> {
        let dir = self.cfg.datasets.join(crate::simulate::dirs::DEV);
        if !dir.is_dir() {
            return Ok(None);
        }
        Dataset::load(&dir)
            .map(Some)
            .with_context(|| format!("cannot load the shifted set {}", dir.display()))
    }

    /// Trained on the main set, measured on the shifted one (never tuned on).
    fn shifted(&mut self, m: &Models) -> Result<()> {
        let Some(data) = self.shifted_set()? else {
            let dir = self.cfg.datasets.join(crate::simulate::dirs::DEV);
            self.s.shifted_note = Some(format!("no shifted check set at {}", dir.display()));
            return Ok(());
        };
        let dir = data.dir.clone();
        let mut models = Vec::new();
        for (name, l) in [("pca", &m.pca), ("marker-ae", &m.mae)] {
            let mut row = shifted_row(name, l, &data)?;
            if !self.cfg.quick {
                row.retrained = Some(self.retrain_shifted(name, &data)?);
            }
            models.push(row);
        }
        self.s.shifted = Some(ShiftedSummary {
            data: dir.display().to_string(),
            shapes: data.len(),
            trajectory_frames: data.trajectory.as_ref().map_or(0, |t| t.shapes.len()),
            models,
        });
        Ok(())
    }
}

impl Run<'_> {
    /// The transfer curve on the development set: the main set's marker AE
    /// fine-tuned (and with its encoder frozen) against the same recipe from
    /// scratch, on shares of the chains, through the nested evaluation.
    fn transfer(&mut self, m: &Models) -> Result<()> {
        let Some(data) = self.shifted_set()? else {
            self.s.transfer_note = Some("no development set".into());
            return Ok(());
        };
        let cfg = crate::transfer::TransferConfig {
            init: m.mae.model_dir.clone(),
            fractions: self.cfg.transfer_fractions.clone(),
            epochs: self.cfg.transfer_epochs,
            frozen: !self.cfg.quick,
            nested: crate::nested::NestedConfig {
                seed: self.cfg.seed,
                ..crate::nested::NestedConfig::default()
            },
        };
        let dir = self.out.join("transfer");
        let report = crate::transfer::transfer_curve(&data, &cfg, &dir)?;
        crate::output::write_json(&dir.join("transfer.json"), &report)?;
        crate::transfer::draw_transfer(&report, &self.out)?;
        self.s.transfer = Some(report);
        Ok(())
    }

    /// The sealed check set, reported once for the models trained on the main set.
    fn sealed(&mut self, m: &Models) -> Result<()> {
        let dir = self.cfg.datasets.join(crate::simulate::dirs::SEALED);
        if !dir.is_dir() {
            self.s.sealed_note = Some(format!("no sealed check set at {}", dir.display()));
            return Ok(());
        }
        let data = Dataset::load(&dir)
            .with_context(|| format!("cannot load the sealed set {}", dir.display()))?;
        let models = [("pca", &m.pca), ("marker-ae", &m.mae)]
            .into_iter()
            .map(|(name, l)| shifted_row(name, l, &data))
            .collect::<Result<Vec<_>>>()?;
        self.s.sealed = Some(ShiftedSummary {
            data: dir.display().to_string(),
            shapes: data.len(),
            trajectory_frames: data.trajectory.as_ref().map_or(0, |t| t.shapes.len()),
            models,
        });
        Ok(())
    }

    /// Trains model `name` on the shifted set with the main set's settings, then
    /// cross-validates kNN and traces its trajectory there.
    fn retrain_shifted(&self, name: &str, data: &Dataset) -> Result<RetrainedRow> {
        let dir = self.out.join("shifted").join(name);
        let report = match name {
            "pca" => {
                let tc = pca_config(self.cfg.harmonics, LatentSize::Auto(0.95), None);
                train_model(tc, data, &dir.join("model"), &self.stop)?
            }
            _ => train_marker_ae(self.cfg, data, &dir.join("model"), None, &self.stop)?,
        };
        let l = load::load(&dir.join("model"), &data.dir, &InputOptions::default())?;
        let job = ClassifyJob {
            model: l.model_dir.clone(),
            data: data.dir.clone(),
            folds: 5,
            k_values: (1..=30).collect(),
            seed: self.cfg.seed,
            out: dir.join("classify"),
            inputs: InputOptions::default(),
        };
        let d = prepare_out_dir(&job.out)?;
        let c = classify_loaded(&l, &job, &d)?;
        let cmp = c.grouped.as_ref().unwrap_or(&c.ungrouped);
        let labels = data.labels.as_ref().context("shifted set without labels")?;
        let trace = match &data.trajectory {
            Some(tr) => semantic_trace(
                &l.model.encode_shapes(&tr.shapes)?,
                &l.codes,
                labels,
                12,
                tr.labels.as_deref(),
            )?
            .agreement
            .map(|a| a.accuracy),
            None => None,
        };
        Ok(RetrainedRow {
            latent_dim: report.latent_dim,
            rms_m: l.model.reconstruction_rms(&data.shapes)?,
            cv: CvRow {
                feature: (&cmp.feature).into(),
                latent: (&cmp.latent).into(),
            },
            grouped: c.grouped.is_some(),
            trace_agreement: trace,
        })
    }
}

fn group_count(ds: &Dataset) -> Option<usize> {
    crate::classify::dataset_groups(ds).map(|g| {
        let mut v = g.to_vec();
        v.sort_unstable();
        v.dedup();
        v.len()
    })
}

/// The folds of the headline protocol: group folds when the data have groups.
fn headline_folds(ds: &Dataset, seed: u64) -> Result<Vec<usize>> {
    let labels = ds.labels.as_ref().context("no labels")?;
    Ok(match crate::classify::dataset_groups(ds) {
        Some(g) => stratified_group_folds(labels, g, 5, true, seed)?,
        None => stratified_folds(labels, 5, true, seed)?,
    })
}

/// One pose normalisation of the ablation: `--pose` and `--pose-scale`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct PoseSetting {
    pub mode: PoseMode,
    pub scale: ScaleMode,
}

impl PoseSetting {
    /// The settings the ablation compares, in report order.
    const ABLATION: [PoseSetting; 5] = [
        Self::unscaled(PoseMode::None),
        Self::unscaled(PoseMode::Translation),
        Self::unscaled(PoseMode::Rigid),
        Self::unscaled(PoseMode::Ends),
        PoseSetting {
            mode: PoseMode::Ends,
            scale: ScaleMode::Length,
        },
    ];

    const fn unscaled(mode: PoseMode) -> Self {
        Self {
            mode,
            scale: ScaleMode::None,
        }
    }

    /// The training default for `kind` shapes.
    pub fn default_for(kind: lasesom_core::ShapeKind) -> Self {
        let tc = TrainConfig::default();
        Self {
            mode: tc.pose_for(kind),
            scale: tc.scale_for(kind),
        }
    }

    /// A folder-name form: `ends`, `ends-length`.
    fn slug(&self) -> String {
        match self.scale {
            ScaleMode::None => self.mode.to_string(),
            s => format!("{}-{s}", self.mode),
        }
    }
}

impl std::fmt::Display for PoseSetting {
    /// `ends`, `ends + length`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.scale {
            ScaleMode::None => write!(f, "{}", self.mode),
            s => write!(f, "{} + {s}", self.mode),
        }
    }
}

/// Flattened marker coordinates after the pose normalisation `mode`.
fn pose_markers(ds: &Dataset, mode: PoseSetting) -> Result<Mat> {
    let n = PoseNormalizer::fit_scaled(mode.mode, mode.scale, &ds.shapes, true, DEFAULT_UP)?;
    let (canon, _) = n.canonical_batch(&ds.shapes)?;
    let rows: Vec<Vec<f64>> = canon.iter().map(|s| flatten(s)).collect();
    Ok(Mat::from_rows(&rows))
}

fn pca_config(harmonics: usize, latent: LatentSize, pose: Option<PoseSetting>) -> TrainConfig {
    TrainConfig {
        model: ModelKind::Pca,
        features: FeatureKind::Fourier,
        harmonics,
        latent: Some(latent),
        pose: pose.map(|p| p.mode),
        pose_scale: pose.map(|p| p.scale),
        ..TrainConfig::default()
    }
}

/// Explained-variance ratios of PCA on the Fourier coefficients (all components,
/// at most 12), pose `mode` (`None`: the default).
fn pca_spectrum(
    cfg: &DemoConfig,
    bar: &Dataset,
    mode: Option<PoseSetting>,
    out: &Path,
    stop: &AtomicBool,
) -> Result<Vec<f64>> {
    let dims = 3 * (cfg.harmonics + 1);
    let name = mode.map_or("default".to_string(), |m| m.slug());
    let dir = out.join(format!("ablation/pca_full_{name}"));
    let tc = pca_config(cfg.harmonics, LatentSize::Fixed(dims.min(12)), mode);
    let r = train_model(tc, bar, &dir, stop)?;
    r.explained_variance_ratio
        .context("PCA report without explained variance")
}

fn train_model(
    cfg: TrainConfig,
    data: &Dataset,
    out: &Path,
    stop: &AtomicBool,
) -> Result<TrainReport> {
    let r = crate::train::train_with_progress(&cfg, data, out, stop)?;
    if r.interrupted {
        bail!(
            "interrupted: the checkpoint in {} can be resumed with --resume",
            out.display()
        );
    }
    Ok(r)
}

fn train_marker_ae(
    cfg: &DemoConfig,
    bar: &Dataset,
    dir: &Path,
    pose: Option<PoseSetting>,
    stop: &AtomicBool,
) -> Result<TrainReport> {
    train_model(marker_ae_config(cfg, pose), bar, dir, stop)
}

/// Trains without progress output (the nested folds run side by side) and
/// loads the checkpoint.
fn fit_quiet(
    tc: &TrainConfig,
    data: &Dataset,
    dir: &Path,
    stop: &AtomicBool,
) -> Result<LatentModel> {
    let r = lasesom_models::train(tc, data, dir, &mut |_| {}, stop)
        .with_context(|| format!("training {} in {}", tc.model, dir.display()))?;
    if r.interrupted {
        bail!("interrupted while training {}", dir.display());
    }
    Ok(LatentModel::load(dir)?)
}

/// The demo's PointNet AE settings with `epochs` epochs.
fn pointnet_config(cfg: &DemoConfig, epochs: usize) -> TrainConfig {
    let mut tc = TrainConfig {
        model: ModelKind::PointnetAe,
        ..TrainConfig::default()
    };
    tc.optim.epochs = epochs;
    tc.optim.batch = 32;
    tc.optim.lr = 1e-3;
    tc.optim.seed = cfg.seed;
    tc
}

/// The demo's marker AE settings (4-d codes), pose `pose` (`None`: the default).
fn marker_ae_config(cfg: &DemoConfig, pose: Option<PoseSetting>) -> TrainConfig {
    let mut tc = TrainConfig {
        model: ModelKind::MarkerAe,
        features: FeatureKind::Markers,
        latent: Some(LatentSize::Fixed(4)),
        pose: pose.map(|p| p.mode),
        pose_scale: pose.map(|p| p.scale),
        ..TrainConfig::default()
    };
    tc.optim.epochs = cfg.marker_epochs;
    tc.optim.batch = 64;
    tc.optim.lr = 5e-3;
    tc.optim.seed = cfg.seed;
    tc
}

fn r2_chart(rows: &[R2Row], path: &Path) -> Result<()> {
    let mut series = Vec::new();
    for r in rows {
        for (what, v) in [("fit", &r.r2_fit), ("held-out marker", &r.r2_holdout)] {
            series.push(lasesom_viz::Series {
                name: format!("{} ({what})", r.class),
                points: r
                    .harmonics
                    .iter()
                    .zip(v)
                    .map(|(&n, &x)| (n as f64, x))
                    .collect(),
            });
        }
    }
    let lo = rows
        .iter()
        .flat_map(|r| r.r2_holdout.iter().chain(&r.r2_fit))
        .copied()
        .filter(|v| v.is_finite())
        .fold(1.0, f64::min)
        .max(0.0);
    lasesom_viz::line_chart(
        path,
        &lasesom_viz::LineChart {
            title: "Fourier descriptor R² vs harmonics per class (fit at the markers, and leave-one-marker-out)".into(),
            x_label: "harmonics N".into(),
            y_label: "R²".into(),
            series,
            y_range: Some((lo, 1.0)),
            log_y: false,
        },
    )?;
    Ok(())
}

fn evr_chart(evr: &[f64], harmonics: usize, path: &Path) -> Result<()> {
    let mut cum = 0.0;
    let pts: Vec<(f64, f64)> = evr
        .iter()
        .enumerate()
        .map(|(i, v)| {
            cum += v;
            ((i + 1) as f64, cum)
        })
        .collect();
    lasesom_viz::line_chart(
        path,
        &lasesom_viz::LineChart {
            title: format!(
                "PCA on Fourier coefficients (N = {harmonics}): cumulative explained variance"
            ),
            x_label: "components k".into(),
            y_label: "explained variance".into(),
            series: vec![
                lasesom_viz::Series {
                    name: "cumulative".into(),
                    points: pts,
                },
                lasesom_viz::Series {
                    name: "95 %".into(),
                    points: vec![(1.0, 0.95), (evr.len() as f64, 0.95)],
                },
            ],
            y_range: Some((0.0, 1.0)),
            log_y: false,
        },
    )?;
    Ok(())
}

/// The representative of the first class whose name starts with `prefix` (else
/// class `fallback`): the sample nearest its class-mean code.
fn class_index(l: &Loaded, prefix: &str, fallback: usize) -> Result<usize> {
    let c = l
        .data
        .classes
        .as_ref()
        .and_then(|c| c.iter().position(|n| n.starts_with(prefix)))
        .unwrap_or(fallback);
    class_representative(l, c).with_context(|| format!("no shape of class {c} in the data"))
}

/// The sample of class `c` nearest its class-mean code.
fn class_representative(l: &Loaded, c: usize) -> Option<usize> {
    let labels = l.data.labels.as_ref()?;
    let idx: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == c).collect();
    let k = l.codes.cols;
    let mut mean = vec![0.0; k];
    for &i in &idx {
        for (m, v) in mean.iter_mut().zip(l.codes.row(i)) {
            *m += v / idx.len() as f64;
        }
    }
    let d = |i: usize| -> f64 {
        l.codes
            .row(i)
            .iter()
            .zip(&mean)
            .map(|(x, y)| (x - y) * (x - y))
            .sum()
    };
    idx.into_iter().min_by(|&a, &b| d(a).total_cmp(&d(b)))
}

/// The polyline length of a flattened bar (`[x0, y0, z0, x1, …]`).
pub(super) fn bar_length(row: &[f64]) -> f64 {
    let shape: Vec<[f64; 3]> = row.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    lasesom_features::polyline_length(&shape)
}

/// Largest relative bar-length change along a decoded path, relative to its first shape.
fn max_length_drift(dec: &dyn Decoder, path: &Mat) -> f64 {
    let x = dec.decode(path);
    let l0 = bar_length(x.row(0));
    (0..x.rows)
        .map(|i| (bar_length(x.row(i)) / l0 - 1.0).abs())
        .fold(0.0, f64::max)
}

fn pair_stats(
    name: &str,
    l: &Loaded,
    count: usize,
    steps: usize,
    seed: u64,
    markers: bool,
) -> Result<PairStats> {
    let pairs = random_pairs(l.codes.rows, count, seed)?;
    let problems: Vec<GeodesicProblem> = pairs
        .iter()
        .map(|&(a, b)| GeodesicProblem {
            start: l.codes.row(a).to_vec(),
            end: l.codes.row(b).to_vec(),
            init: Init::Linear,
        })
        .collect();
    let gcfg = GeodesicConfig {
        n_interior: steps - 1,
        ..GeodesicConfig::default()
    };
    let pb = crate::progress::bar(problems.len() as u64, "geodesics");
    let res = solve_geodesics(&l.model, &problems, &gcfg);
    pb.finish_and_clear();
    let mut st = PairStats {
        model: name.into(),
        pairs: problems.len(),
        init: "straight line".into(),
        geodesic_not_longer: 0,
        mean_length_ratio: 0.0,
        max_length_ratio: 0.0,
        drift_geodesic_below_linear: markers.then_some(0),
        mean_iterations: 0.0,
        failures: 0,
        graph_k: 0,
        graph_init_solved: 0,
        graph_init_not_longer: 0,
        graph_init_mean_length_ratio: 0.0,
        graph_over_line_init_mean_ratio: 0.0,
        graph_path_mean_length_ratio: 0.0,
    };
    let mut ok = 0usize;
    for (r, p) in res.iter().zip(&problems) {
        let Ok(g) = r else {
            st.failures += 1;
            continue;
        };
        ok += 1;
        let ratio = g.length / g.length_line.max(1e-300);
        st.geodesic_not_longer += usize::from(g.length <= g.length_line * (1.0 + 1e-9));
        st.mean_length_ratio += ratio;
        st.max_length_ratio = st.max_length_ratio.max(ratio);
        st.mean_iterations += g.iterations as f64;
        if markers {
            let line = lasesom_geometry::straight_line(&p.start, &p.end, steps - 1);
            if max_length_drift(&l.model, &g.path) <= max_length_drift(&l.model, &line) {
                *st.drift_geodesic_below_linear.as_mut().expect("markers") += 1;
            }
        }
    }
    if ok > 0 {
        st.mean_length_ratio /= ok as f64;
        st.mean_iterations /= ok as f64;
    }
    graph_initialised(&mut st, l, &pairs, &res, &gcfg)?;
    Ok(st)
}

/// The same pairs with the shortest kNN-graph path as the starting curve: the
/// informative comparison (a line start can only shorten the line).
fn graph_initialised(
    st: &mut PairStats,
    l: &Loaded,
    pairs: &[(usize, usize)],
    line_init: &[std::result::Result<
        lasesom_geometry::Geodesic,
        lasesom_geometry::GeometryError,
    >],
    gcfg: &GeodesicConfig,
) -> Result<()> {
    let mut k = 12;
    let graph = loop {
        let gc = GraphConfig {
            k,
            ..GraphConfig::default()
        };
        let g = KnnGraph::build(&l.codes, &gc, None)?;
        if g.components().count == 1 || k >= 64 || k + 1 >= l.codes.rows {
            break g;
        }
        k += 4;
    };
    st.graph_k = k;
    let mut problems = Vec::new();
    let mut used = Vec::new();
    for (i, &(a, b)) in pairs.iter().enumerate() {
        let Ok(path) = graph.shortest_path(a, b) else {
            continue;
        };
        let rows: Vec<Vec<f64>> = path
            .nodes
            .iter()
            .map(|&n| l.codes.row(n).to_vec())
            .collect();
        problems.push(GeodesicProblem {
            start: l.codes.row(a).to_vec(),
            end: l.codes.row(b).to_vec(),
            init: Init::Path(Mat::from_rows(&rows)),
        });
        used.push((i, path.nodes));
    }
    let pb = crate::progress::bar(problems.len() as u64, "graph-initialised geodesics");
    let res = solve_geodesics(&l.model, &problems, gcfg);
    pb.finish_and_clear();
    let (mut n, mut r_line, mut r_geo, mut r_path) = (0usize, 0.0, 0.0, 0.0);
    for (r, (i, nodes)) in res.iter().zip(&used) {
        let (Ok(g), Ok(lin)) = (r, &line_init[*i]) else {
            continue;
        };
        n += 1;
        st.graph_init_not_longer += usize::from(g.length <= g.length_line * (1.0 + 1e-9));
        r_line += g.length / g.length_line.max(1e-300);
        r_geo += g.length / lin.length.max(1e-300);
        let rows: Vec<Vec<f64>> = nodes.iter().map(|&n| l.codes.row(n).to_vec()).collect();
        r_path += chord_length(&l.model, &Mat::from_rows(&rows)) / g.length_line.max(1e-300);
    }
    st.graph_init_solved = n;
    if n > 0 {
        let n = n as f64;
        st.graph_init_mean_length_ratio = r_line / n;
        st.graph_over_line_init_mean_ratio = r_geo / n;
        st.graph_path_mean_length_ratio = r_path / n;
    }
    Ok(())
}

/// `Σ ‖g(z_{i+1}) − g(z_i)‖` through the points of a latent polyline (as
/// [`lasesom_geometry::Geodesic::length`]).
fn chord_length(dec: &dyn Decoder, path: &Mat) -> f64 {
    let y = dec.decode(path);
    (1..y.rows)
        .map(|i| {
            y.row(i)
                .iter()
                .zip(y.row(i - 1))
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt()
        })
        .sum()
}

fn plan_row(name: &str, l: &Loaded, from: usize, to: usize, r: &PlanReport, k: usize) -> PlanRow {
    let labels = l.data.labels.as_ref();
    let cls = |i: usize| labels.map_or_else(|| "?".into(), |lb| class_name(&l.data, lb[i]));
    let feasibility = |f: &lasesom_planning::Feasibility| match f {
        lasesom_planning::Feasibility::Bar(b) => format!(
            "bar length change max {:.2} % / mean {:.2} %",
            100.0 * b.length_change_max,
            100.0 * b.length_change_mean
        ),
        lasesom_planning::Feasibility::Cloud(c) => format!(
            "extent change max {:.2} %, area change max {:.2} %",
            100.0 * c.extent_change_max,
            100.0 * c.area_change_max
        ),
    };
    PlanRow {
        name: name.into(),
        model: l.model.kind().to_string(),
        from,
        to,
        k,
        from_class: cls(from),
        to_class: cls(to),
        refined: r.refined,
        refine_note: r.refine_note.clone(),
        methods: r
            .methods
            .iter()
            .map(|m| {
                let f = feasibility(&m.feasibility);
                (m.method.clone(), m.manifold_length, m.energy, m.max_step, f)
            })
            .collect(),
        geodesic_not_longer_than_linear: r.geodesic_not_longer_than_linear,
        linear_not_longer_than_graph: r.linear_not_longer_than_graph,
    }
}

/// kNN (k = 12) fitted on `train`, accuracy on `test`.
fn transfer_accuracy(train: &Mat, labels: &[usize], test: &Mat, truth: &[usize]) -> Result<f64> {
    let pred = KnnClassifier::fit(train, labels, 12)?.predict(test)?;
    let ok = pred.iter().zip(truth).filter(|(a, b)| a == b).count();
    Ok(ok as f64 / truth.len().max(1) as f64)
}

fn shifted_row(name: &str, l: &Loaded, data: &Dataset) -> Result<ShiftedRow> {
    let main_labels = l.data.labels.as_ref().context("main set without labels")?;
    let (knn, feat) = match &data.labels {
        Some(t) => {
            let z = l.model.encode_shapes(&data.shapes)?;
            let f_main = l.model.features_of(&l.data.shapes)?;
            let f = l.model.features_of(&data.shapes)?;
            (
                Some(transfer_accuracy(&l.codes, main_labels, &z, t)?),
                Some(transfer_accuracy(&f_main, main_labels, &f, t)?),
            )
        }
        None => (None, None),
    };
    let trace = match &data.trajectory {
        Some(tr) => {
            let z = l.model.encode_shapes(&tr.shapes)?;
            semantic_trace(&z, &l.codes, main_labels, 12, tr.labels.as_deref())?
                .agreement
                .map(|a| a.accuracy)
        }
        None => None,
    };
    Ok(ShiftedRow {
        model: name.into(),
        main_rms_m: l.model.reconstruction_rms(&l.data.shapes)?,
        shifted_rms_m: l.model.reconstruction_rms(&data.shapes)?,
        knn_accuracy: knn,
        feature_knn_accuracy: feat,
        trace_agreement: trace,
        retrained: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bar_length_of_a_polyline() {
        assert!((bar_length(&[0.0, 0.0, 0.0, 3.0, 4.0, 0.0, 3.0, 4.0, 1.0]) - 6.0).abs() < 1e-12);
    }
}
