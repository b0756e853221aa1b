//! The checkpoint folder: file names, atomic writes, and burn weight (de)serialisation.
//!
//! | file | content |
//! |---|---|
//! | `model.json` | [`crate::ModelMeta`]: everything needed to rebuild and use the model |
//! | `pca.json` | the fitted [`crate::Pca`] (PCA only) |
//! | `weights.bpk` | burnpack weights incl. batch-norm running statistics (autoencoders) |
//! | `optimizer.bpk` | Adam moments, keyed by parameter id (autoencoders, for resuming) |
//! | `train_state.json` | [`crate::train::TrainState`]: epoch, position, loss history |
//! | `train_log.csv` | `epoch,train_loss,val_loss,seconds` |
//! | `weights.safetensors` | the same weights for other tools (burn names, burn layouts) |
//! | `check_codes.npy`, `decoded.npy` | up to 16 codes and the network's raw decoder output, for `scripts/check_safetensors.py` |
//! | `latent.npy` | `p × k` codes of the whole data set (float64) |
//! | `report.json` | [`crate::TrainReport`] |
//!
//! Every file is written to a temporary name in the same folder and renamed into
//! place ([`lasesom_data::write_atomic`]).

use std::path::Path;

use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use burn::tensor::Bytes;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::ModelError;

/// `model.json`.
pub const MODEL_JSON: &str = "model.json";
/// `pca.json`.
pub const PCA_JSON: &str = "pca.json";
/// `weights.bpk`.
pub const WEIGHTS: &str = "weights.bpk";
/// `optimizer.bpk`.
pub const OPTIMIZER: &str = "optimizer.bpk";
/// `train_state.json`.
pub const TRAIN_STATE: &str = "train_state.json";
/// `train_log.csv`.
pub const TRAIN_LOG: &str = "train_log.csv";
/// `weights.safetensors`.
pub const SAFETENSORS: &str = "weights.safetensors";
/// `latent.npy`.
pub const LATENT: &str = "latent.npy";
/// `report.json`.
pub const REPORT: &str = "report.json";
/// `check_codes.npy`.
pub const CHECK_CODES: &str = "check_codes.npy";
/// `decoded.npy`.
pub const DECODED: &str = "decoded.npy";

/// Writes `bytes` to `dir/name` atomically.
pub(crate) fn write_bytes(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), ModelError> {
    let path = dir.join(name);
    lasesom_data::write_atomic(&path, bytes).map_err(|e| ModelError::ckpt(&path, e.to_string()))
}

/// Writes pretty JSON atomically.
pub(crate) fn write_json<T: Serialize>(
    dir: &Path,
    name: &str,
    value: &T,
) -> Result<(), ModelError> {
    let s = serde_json::to_string_pretty(value)
        .map_err(|e| ModelError::ckpt(dir.join(name), e.to_string()))?;
    write_bytes(dir, name, s.as_bytes())
}

/// Reads and parses JSON, naming the file in every error.
pub(crate) fn read_json<T: DeserializeOwned>(dir: &Path, name: &str) -> Result<T, ModelError> {
    let path = dir.join(name);
    let s = std::fs::read_to_string(&path)
        .map_err(|e| ModelError::ckpt(&path, format!("cannot read: {e}")))?;
    serde_json::from_str(&s).map_err(|e| ModelError::ckpt(&path, format!("malformed: {e}")))
}

/// Writes an `f64` `.npy` atomically.
pub(crate) fn write_npy(
    dir: &Path,
    name: &str,
    shape: &[usize],
    data: &[f64],
) -> Result<(), ModelError> {
    let path = dir.join(name);
    lasesom_data::npy::write_f64(&path, shape, data)
        .map_err(|e| ModelError::ckpt(&path, e.to_string()))
}

/// Serialises a module's weights to burnpack bytes.
pub(crate) fn module_bytes<M: Module>(m: &M, dir: &Path) -> Result<Vec<u8>, ModelError> {
    let mut store = BurnpackStore::from_bytes(None).metadata("producer", "lasesom-models");
    m.save_into(&mut store)
        .map_err(|e| ModelError::ckpt(dir.join(WEIGHTS), e.to_string()))?;
    let b = store
        .get_bytes()
        .map_err(|e| ModelError::ckpt(dir.join(WEIGHTS), e.to_string()))?;
    Ok(b.to_vec())
}

/// Saves weights (burnpack) and Adam state atomically. The module is saved
/// through `valid()`, which synchronises batch-norm running statistics (a plain
/// visit would read a stale value); parameter ids are kept, so the Adam state
/// still matches on resume.
pub(crate) fn save_weights<M: Module>(
    m: &M,
    optim: Option<&burn::optim::ModuleOptimizer>,
    dir: &Path,
) -> Result<(), ModelError> {
    write_bytes(dir, WEIGHTS, &module_bytes(&m.valid(), dir)?)?;
    if let Some(o) = optim {
        let b = o
            .into_bytes()
            .map_err(|e| ModelError::ckpt(dir.join(OPTIMIZER), e.to_string()))?;
        write_bytes(dir, OPTIMIZER, &b)?;
    }
    Ok(())
}

/// Saves weights as safetensors (burn parameter names and layouts).
pub(crate) fn save_safetensors<M: Module>(m: &M, dir: &Path) -> Result<(), ModelError> {
    let path = dir.join(SAFETENSORS);
    let mut store = SafetensorsStore::from_bytes(None).metadata("producer", "lasesom-models");
    m.save_into(&mut store)
        .map_err(|e| ModelError::ckpt(&path, e.to_string()))?;
    let b = store
        .get_bytes()
        .map_err(|e| ModelError::ckpt(&path, e.to_string()))?;
    write_bytes(dir, SAFETENSORS, &b)
}

/// Loads `dir/weights.bpk` into `m` (built from `model.json`'s architecture);
/// every tensor must be present with the expected shape.
///
/// # Errors
/// [`ModelError::Checkpoint`] naming `weights.bpk` and the first mismatching tensor.
pub(crate) fn load_weights<M: Module>(mut m: M, dir: &Path) -> Result<M, ModelError> {
    let path = dir.join(WEIGHTS);
    let bytes =
        std::fs::read(&path).map_err(|e| ModelError::ckpt(&path, format!("cannot read: {e}")))?;
    let mut store = BurnpackStore::from_bytes(Some(Bytes::from_bytes_vec(bytes)));
    let res = m
        .load_from(&mut store)
        .map_err(|e| ModelError::ckpt(&path, format!("not a burnpack file: {e}")))?;
    if let Some(e) = res.errors.first() {
        return Err(ModelError::ckpt(
            &path,
            format!("does not fit the architecture in model.json: {e}"),
        ));
    }
    if let Some((p, _)) = res.missing.first() {
        return Err(ModelError::ckpt(
            &path,
            format!("tensor {p} required by the architecture in model.json is missing"),
        ));
    }
    if let Some(p) = res.unused.first() {
        return Err(ModelError::ckpt(
            &path,
            format!("tensor {p} is not part of the architecture in model.json"),
        ));
    }
    Ok(m)
}

/// Loads the Adam state saved next to the weights.
pub(crate) fn load_optimizer(dir: &Path) -> Result<burn::optim::ModuleOptimizer, ModelError> {
    let path = dir.join(OPTIMIZER);
    let bytes =
        std::fs::read(&path).map_err(|e| ModelError::ckpt(&path, format!("cannot read: {e}")))?;
    crate::train::adam()
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| ModelError::ckpt(&path, format!("malformed optimiser state: {e}")))
}
