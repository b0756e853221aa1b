//! The epoch loop of the autoencoders (custom, not burn's `Learner`), run by
//! [`crate::train()`].
//!
//! Adam on mini-batches of a seeded shuffled training split; per-epoch training
//! and validation loss; a progress callback; a stop flag checked before every
//! batch; exact resume (weights, Adam moments, position inside the epoch and the
//! loss accumulated so far — the shuffles are derived from `(seed, epoch)`, so no
//! generator state needs saving).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::chamfer::chamfer_gathered;
use crate::config::OptimConfig;
use crate::nets::{MarkerAe, PointNetAe};
use crate::ModelError;

/// What the training loop reports while it runs.
#[derive(Clone, Debug, PartialEq)]
pub enum Progress {
    /// Training starts (or resumes) at `start_epoch` (1-based).
    Started {
        /// First epoch to run.
        start_epoch: usize,
        /// Last epoch.
        epochs: usize,
        /// Optimiser steps per epoch.
        batches_per_epoch: usize,
    },
    /// One optimiser step is done.
    Batch {
        /// Current epoch (1-based).
        epoch: usize,
        /// Steps done in this epoch.
        batch: usize,
        /// Steps per epoch.
        batches: usize,
        /// Loss of this batch.
        loss: f64,
    },
    /// An epoch is done.
    Epoch(EpochLog),
}

/// One line of `train_log.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's batches (weighted by batch size).
    pub train_loss: f64,
    /// Validation loss after the epoch (eval mode), if there is a validation split.
    pub val_loss: Option<f64>,
    /// Wall time of the epoch in seconds.
    pub seconds: f64,
}

/// Where training stands; saved as `train_state.json` for resuming.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Completed epochs.
    pub epochs_done: usize,
    /// Steps already done in epoch `epochs_done + 1` (non-zero after an interrupt).
    pub next_batch: usize,
    /// Loss sum (× batch size) of those steps.
    pub partial_loss_sum: f64,
    /// Samples of those steps.
    pub partial_samples: usize,
    /// Optimiser steps done in total.
    pub steps: u64,
    /// One entry per completed epoch.
    pub history: Vec<EpochLog>,
}

/// A network the loop can train: a loss on a batch of normalised feature rows.
pub trait AeNet: Module + Sized {
    /// Reconstruction loss of a batch `[B, D]` (a scalar tensor).
    fn loss(&self, x: Tensor<2>) -> Tensor<1>;
}

impl AeNet for MarkerAe {
    /// Mean squared error over all entries (PyTorch's `mse_loss`).
    fn loss(&self, x: Tensor<2>) -> Tensor<1> {
        (self.forward(x.clone()) - x).square().mean()
    }
}

impl AeNet for PointNetAe {
    /// Chamfer distance (sum both ways), mean over the batch.
    fn loss(&self, x: Tensor<2>) -> Tensor<1> {
        let b = x.dims()[0];
        let pts = x.reshape([b, self.n_points, 3]);
        chamfer_gathered(self.forward(pts.clone()), pts)
    }
}

/// Normalised training data: `n × d` rows in `f32`, and the split.
pub struct AeData {
    /// Row-major values.
    pub x: Vec<f32>,
    /// Row width.
    pub d: usize,
    /// Training rows.
    pub train: Vec<usize>,
    /// Validation rows.
    pub val: Vec<usize>,
}

impl AeData {
    /// Wraps rows and draws the seeded split: a permutation of all rows, the
    /// first `round(n · val_fraction)` are validation rows.
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] when fewer than two training rows remain.
    pub fn new(x: Vec<f32>, d: usize, val_fraction: f64, seed: u64) -> Result<Self, ModelError> {
        let n = x.len() / d.max(1);
        let mut idx: Vec<usize> = (0..n).collect();
        idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_5B17));
        let n_val = ((n as f64) * val_fraction).round() as usize;
        let val = idx[..n_val].to_vec();
        let train = idx[n_val..].to_vec();
        if train.len() < 2 {
            return Err(ModelError::InvalidData(format!(
                "{n} samples leave {} for training (validation fraction {val_fraction}); at least 2 are needed",
                train.len()
            )));
        }
        Ok(Self { x, d, train, val })
    }

    fn batch(&self, rows: &[usize], device: &Device) -> Tensor<2> {
        let mut v = Vec::with_capacity(rows.len() * self.d);
        for &r in rows {
            v.extend_from_slice(&self.x[r * self.d..(r + 1) * self.d]);
        }
        Tensor::from_data(TensorData::new(v, [rows.len(), self.d]), device)
    }
}

/// The batches of epoch `epoch` (1-based): the training rows shuffled by a
/// generator seeded from `(seed, epoch)`, cut into chunks of `batch`; a last
/// chunk of a single row is dropped (batch norm needs two samples).
pub fn epoch_batches(train: &[usize], batch: usize, seed: u64, epoch: usize) -> Vec<Vec<usize>> {
    let mut order = train.to_vec();
    let s = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(epoch as u64);
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(s));
    order
        .chunks(batch)
        .filter(|c| c.len() >= 2)
        .map(<[usize]>::to_vec)
        .collect()
}

/// The optimiser used throughout: Adam with PyTorch's defaults (β = 0.9, 0.999, ε = 1e-8).
pub fn adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}

/// Mean loss of `model` (eval mode) over `rows`, in chunks, weighted by chunk size.
pub fn eval_loss<M: AeNet>(model: &M, data: &AeData, rows: &[usize]) -> Option<f64> {
    if rows.is_empty() {
        return None;
    }
    let plain = Device::default();
    let m = model.valid();
    let mut sum = 0.0;
    for c in rows.chunks(256) {
        let x = data.batch(c, &plain);
        sum += m.loss(x).into_scalar::<f32>() as f64 * c.len() as f64;
    }
    Some(sum / rows.len() as f64)
}

/// Outcome of [`fit`].
pub struct FitOutcome<M> {
    /// The trained network (autodiff device, training mode).
    pub model: M,
    /// The optimiser with its moments.
    pub optim: ModuleOptimizer,
    /// Where training stands.
    pub state: TrainState,
    /// True when the stop flag ended training early.
    pub interrupted: bool,
}

/// Runs epochs `state.epochs_done + 1 ..= cfg.epochs` (continuing inside an
/// interrupted epoch), calling `on_epoch` after each completed epoch (to save a
/// checkpoint).
///
/// # Errors
/// [`ModelError::Diverged`] when a batch loss is not finite; errors of `on_epoch`.
#[allow(clippy::too_many_arguments)]
pub fn fit<M: AeNet>(
    mut model: M,
    mut optim: ModuleOptimizer,
    mut state: TrainState,
    data: &AeData,
    cfg: &OptimConfig,
    progress: &mut dyn FnMut(&Progress),
    stop: &AtomicBool,
    on_epoch: &mut dyn FnMut(&M, &ModuleOptimizer, &TrainState) -> Result<(), ModelError>,
) -> Result<FitOutcome<M>, ModelError> {
    let device = Device::default().autodiff();
    let batches_per_epoch = epoch_batches(&data.train, cfg.batch, cfg.seed, 1).len();
    progress(&Progress::Started {
        start_epoch: state.epochs_done + 1,
        epochs: cfg.epochs,
        batches_per_epoch,
    });
    while state.epochs_done < cfg.epochs {
        let epoch = state.epochs_done + 1;
        let t0 = Instant::now();
        let batches = epoch_batches(&data.train, cfg.batch, cfg.seed, epoch);
        for (bi, rows) in batches.iter().enumerate().skip(state.next_batch) {
            if stop.load(Ordering::Relaxed) {
                return Ok(FitOutcome {
                    model,
                    optim,
                    state,
                    interrupted: true,
                });
            }
            let x = data.batch(rows, &device);
            let loss = model.loss(x);
            let value = loss.clone().into_scalar::<f32>() as f64;
            if !value.is_finite() {
                return Err(ModelError::Diverged {
                    epoch,
                    batch: Some(bi + 1),
                    batches: batches.len(),
                    value,
                });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(cfg.lr, model, grads);
            state.next_batch = bi + 1;
            state.partial_loss_sum += value * rows.len() as f64;
            state.partial_samples += rows.len();
            state.steps += 1;
            progress(&Progress::Batch {
                epoch,
                batch: bi + 1,
                batches: batches.len(),
                loss: value,
            });
        }
        let log = end_epoch(&model, data, &mut state, epoch, batches.len(), t0)?;
        on_epoch(&model, &optim, &state)?;
        progress(&Progress::Epoch(log));
    }
    Ok(FitOutcome {
        model,
        optim,
        state,
        interrupted: false,
    })
}

/// Closes epoch `epoch` (of `batches` batches, begun at `t0`): the validation
/// loss, the epoch's log entry appended to `state.history`, and the partial-epoch
/// counters reset.
///
/// # Errors
/// [`ModelError::Diverged`] when the validation loss is not finite.
fn end_epoch<M: AeNet>(
    model: &M,
    data: &AeData,
    state: &mut TrainState,
    epoch: usize,
    batches: usize,
    t0: Instant,
) -> Result<EpochLog, ModelError> {
    let val_loss = eval_loss(model, data, &data.val);
    if let Some(v) = val_loss {
        if !v.is_finite() {
            return Err(ModelError::Diverged {
                epoch,
                batch: None,
                batches,
                value: v,
            });
        }
    }
    let log = EpochLog {
        epoch,
        train_loss: state.partial_loss_sum / state.partial_samples.max(1) as f64,
        val_loss,
        seconds: t0.elapsed().as_secs_f64(),
    };
    state.history.push(log.clone());
    state.epochs_done = epoch;
    state.next_batch = 0;
    state.partial_loss_sum = 0.0;
    state.partial_samples = 0;
    Ok(log)
}

/// `train_log.csv`: `epoch,train_loss,val_loss,seconds` (empty `val_loss` without a split).
pub fn log_csv(history: &[EpochLog]) -> String {
    let mut s = String::from("epoch,train_loss,val_loss,seconds\n");
    for h in history {
        let v = h.val_loss.map(|v| format!("{v:.9e}")).unwrap_or_default();
        s.push_str(&format!(
            "{},{:.9e},{},{:.4}\n",
            h.epoch, h.train_loss, v, h.seconds
        ));
    }
    s
}
