//! The checkpoint folder: file names, atomic writes, and burn weight (de)serialisation.
//!
//! | file | content |
//! |---|---|
//! | `model.json` | [`crate::ModelMeta`]: everything needed to rebuild and use the model |
//! | `pca.json` | the fitted [`crate::Pca`] (PCA only) |
//! | `weights.bpk` | burnpack weights incl. batch-norm running statistics (autoencoders) |
//! | `optimizer.bpk` | Adam moments, keyed by parameter id (autoencoders, for resuming) |
//! | `train_state.json` | [`crate::epochs::TrainState`]: epoch, position, loss history |
//! | `resume.bin` | weights, Adam state and training state of one epoch in one file (what `--resume` reads; written first, so that a kill between the files above never mixes epochs) |
//! | `train_log.csv` | `epoch,train_loss,val_loss,seconds` |
//! | `weights.safetensors` | the same weights for other tools (burn names, burn layouts) |
//! | `check_codes.npy`, `decoded.npy` | up to 16 codes and the network's raw decoder output, for `scripts/check_safetensors.py` |
//! | `latent.npy` | `p × k` codes of the whole data set (float64) |
//! | `report.json` | [`crate::TrainReport`], written last; its `weights_checksum` (FNV-1a-64 of `weights.bpk` or `pca.json`) is checked by [`crate::LatentModel::load`] |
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
/// `resume.bin`: the resume record (see [`write_resume`]).
pub const RESUME: &str = "resume.bin";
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

/// The checksum recorded in `report.json` for the file `dir/name`.
pub(crate) fn file_checksum(dir: &Path, name: &str) -> Result<String, ModelError> {
    Ok(checksum_hex(&read_bytes(dir, name)?))
}

/// The checksum of `bytes` as `report.json` records it (16 hex digits).
pub(crate) fn checksum_hex(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a64(bytes))
}

/// Writes `bytes` to `dir/name` atomically.
pub(crate) fn write_bytes(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), ModelError> {
    let path = dir.join(name);
    lasesom_data::write_atomic(&path, bytes).map_err(|e| ModelError::data(&path, e))
}

/// Writes pretty JSON atomically.
pub(crate) fn write_json<T: Serialize>(
    dir: &Path,
    name: &str,
    value: &T,
) -> Result<(), ModelError> {
    let s = serde_json::to_string_pretty(value)
        .map_err(|e| ModelError::json(dir.join(name), "cannot serialise", e))?;
    write_bytes(dir, name, s.as_bytes())
}

/// Reads and parses JSON, naming the file in every error.
pub(crate) fn read_json<T: DeserializeOwned>(dir: &Path, name: &str) -> Result<T, ModelError> {
    let path = dir.join(name);
    let s = std::fs::read_to_string(&path).map_err(|e| read_failed(&path, e))?;
    parse_json(s.as_bytes(), &path)
}

/// A checkpoint file that cannot be read: [`ModelError::Io`] (the cause keeps
/// its `io::ErrorKind`, so front ends can tell a missing file from a bad one),
/// except for text that is not UTF-8, which is a malformed file.
fn read_failed(path: &Path, e: std::io::Error) -> ModelError {
    if e.kind() == std::io::ErrorKind::InvalidData {
        return ModelError::ckpt(path, format!("cannot read: {e}"));
    }
    ModelError::io(
        path,
        std::io::Error::new(e.kind(), format!("cannot read: {e}")),
    )
}

/// Parses JSON read from `path` (named in the error).
pub(crate) fn parse_json<T: DeserializeOwned>(bytes: &[u8], path: &Path) -> Result<T, ModelError> {
    serde_json::from_slice(bytes).map_err(|e| ModelError::json(path, "malformed", e))
}

/// Reads `dir/name`, naming the file in the error.
pub(crate) fn read_bytes(dir: &Path, name: &str) -> Result<Vec<u8>, ModelError> {
    let path = dir.join(name);
    std::fs::read(&path).map_err(|e| read_failed(&path, e))
}

/// Writes an `f64` `.npy` atomically.
pub(crate) fn write_npy(
    dir: &Path,
    name: &str,
    shape: &[usize],
    data: &[f64],
) -> Result<(), ModelError> {
    let path = dir.join(name);
    lasesom_data::npy::write_f64(&path, shape, data).map_err(|e| ModelError::data(&path, e))
}

/// Serialises a module's weights to burnpack bytes.
pub(crate) fn module_bytes<M: Module>(m: &M, dir: &Path) -> Result<Vec<u8>, ModelError> {
    let mut store = BurnpackStore::from_bytes(None).metadata("producer", "lasesom-models");
    m.save_into(&mut store)
        .map_err(|e| ModelError::record(dir.join(WEIGHTS), "cannot record the weights", e))?;
    let b = store
        .get_bytes()
        .map_err(|e| ModelError::record(dir.join(WEIGHTS), "cannot record the weights", e))?;
    Ok(b.to_vec())
}

/// Saves weights as safetensors (burn parameter names and layouts).
pub(crate) fn save_safetensors<M: Module>(m: &M, dir: &Path) -> Result<(), ModelError> {
    let path = dir.join(SAFETENSORS);
    let mut store = SafetensorsStore::from_bytes(None).metadata("producer", "lasesom-models");
    m.save_into(&mut store)
        .map_err(|e| ModelError::record(&path, "cannot record the weights", e))?;
    let b = store
        .get_bytes()
        .map_err(|e| ModelError::record(&path, "cannot record the weights", e))?;
    let b = canonical_safetensors(&b).ok_or_else(|| {
        ModelError::ckpt(&path, "the safetensors writer produced a malformed header")
    })?;
    write_bytes(dir, SAFETENSORS, &b)
}

/// The same safetensors file with its JSON header's keys sorted (burn keeps the
/// `__metadata__` entries in a hash map, whose order changes from process to
/// process), padded with spaces to the original header length: the same
/// weights give the same bytes.
fn canonical_safetensors(b: &[u8]) -> Option<Vec<u8>> {
    fn sorted(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(m) => {
                let mut kv: Vec<(String, serde_json::Value)> =
                    m.into_iter().map(|(k, v)| (k, sorted(v))).collect();
                kv.sort_by(|a, b| a.0.cmp(&b.0));
                serde_json::Value::Object(kv.into_iter().collect())
            }
            serde_json::Value::Array(a) => {
                serde_json::Value::Array(a.into_iter().map(sorted).collect())
            }
            v => v,
        }
    }
    let n = usize::try_from(u64::from_le_bytes(b.get(..8)?.try_into().ok()?)).ok()?;
    let header = b.get(8..8usize.checked_add(n)?)?;
    let v: serde_json::Value = serde_json::from_slice(header).ok()?;
    let mut h = serde_json::to_vec(&sorted(v)).ok()?;
    if h.len() > n {
        return None;
    }
    h.resize(n, b' ');
    let mut out = Vec::with_capacity(b.len());
    out.extend_from_slice(&b[..8]);
    out.extend_from_slice(&h);
    out.extend_from_slice(&b[8 + n..]);
    Some(out)
}

/// Loads `dir/weights.bpk` into `m` (built from `model.json`'s architecture);
/// every tensor must be present with the expected shape.
///
/// # Errors
/// [`ModelError::Checkpoint`] naming `weights.bpk` and the first mismatching tensor.
pub(crate) fn load_weights<M: Module>(m: M, dir: &Path) -> Result<M, ModelError> {
    load_weights_bytes(m, read_bytes(dir, WEIGHTS)?, &dir.join(WEIGHTS))
}

/// As [`load_weights`], from burnpack bytes; `path` names the source in errors.
pub(crate) fn load_weights_bytes<M: Module>(
    mut m: M,
    bytes: Vec<u8>,
    path: &Path,
) -> Result<M, ModelError> {
    let path = path.to_path_buf();
    // the store's own validation would report shape mismatches as a broken file;
    // the checks below name the first tensor that does not fit
    let mut store = BurnpackStore::from_bytes(Some(Bytes::from_bytes_vec(bytes)))
        .validate(false)
        .allow_partial(true);
    let res = m
        .load_from(&mut store)
        .map_err(|e| ModelError::record(&path, "not a burnpack file", e))?;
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
    load_optimizer_bytes(read_bytes(dir, OPTIMIZER)?, &dir.join(OPTIMIZER))
}

/// As [`load_optimizer`], from bytes; `path` names the source in errors.
pub(crate) fn load_optimizer_bytes(
    bytes: Vec<u8>,
    path: &Path,
) -> Result<burn::optim::ModuleOptimizer, ModelError> {
    crate::epochs::adam()
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| ModelError::record(path, "malformed optimiser state", e))
}

/// Magic line of `resume.bin`.
const RESUME_MAGIC: &[u8] = b"lasesom-resume/1\n";

/// The three parts of a resume record.
pub(crate) struct ResumeRecord {
    /// Burnpack weights.
    pub weights: Vec<u8>,
    /// Adam state bytes.
    pub optimizer: Vec<u8>,
    /// `train_state.json` text.
    pub state: Vec<u8>,
}

/// Writes `dir/resume.bin` in one atomic write: the magic line, then for each of
/// weights, optimiser and state a `u64` little-endian length and the bytes, then
/// an FNV-1a-64 checksum of everything before it. Training state is committed
/// by this single rename: a run killed at any moment leaves either the previous
/// or the new record, never a mix of two epochs.
pub(crate) fn write_resume(dir: &Path, rec: &ResumeRecord) -> Result<(), ModelError> {
    let mut b = Vec::with_capacity(
        RESUME_MAGIC.len() + 32 + rec.weights.len() + rec.optimizer.len() + rec.state.len(),
    );
    b.extend_from_slice(RESUME_MAGIC);
    for part in [&rec.weights, &rec.optimizer, &rec.state] {
        b.extend_from_slice(&(part.len() as u64).to_le_bytes());
        b.extend_from_slice(part);
    }
    let sum = fnv1a64(&b);
    b.extend_from_slice(&sum.to_le_bytes());
    write_bytes(dir, RESUME, &b)
}

/// Reads `dir/resume.bin`; `Ok(None)` when there is none.
///
/// # Errors
/// [`ModelError::Checkpoint`] naming `resume.bin` when it is truncated or corrupt.
pub(crate) fn read_resume(dir: &Path) -> Result<Option<ResumeRecord>, ModelError> {
    let path = dir.join(RESUME);
    let b = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(read_failed(&path, e)),
    };
    let bad = |what: &str| ModelError::ckpt(&path, format!("corrupt resume record: {what}"));
    if !b.starts_with(RESUME_MAGIC) {
        return Err(bad("wrong magic line"));
    }
    if b.len() < RESUME_MAGIC.len() + 8 {
        return Err(bad("truncated"));
    }
    let (body, tail) = b.split_at(b.len() - 8);
    let sum = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
    if fnv1a64(body) != sum {
        return Err(bad("checksum mismatch (truncated or modified)"));
    }
    let mut at = RESUME_MAGIC.len();
    let mut parts = Vec::with_capacity(3);
    for _ in 0..3 {
        let len = body
            .get(at..at + 8)
            .map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
            .ok_or_else(|| bad("truncated"))?;
        at += 8;
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| at.checked_add(l))
            .filter(|&e| e <= body.len())
            .ok_or_else(|| bad("truncated"))?;
        parts.push(body[at..end].to_vec());
        at = end;
    }
    if at != body.len() {
        return Err(bad("trailing bytes"));
    }
    let state = parts.pop().expect("3 parts");
    let optimizer = parts.pop().expect("3 parts");
    let weights = parts.pop().expect("3 parts");
    Ok(Some(ResumeRecord {
        weights,
        optimizer,
        state,
    }))
}

/// FNV-1a, 64 bit: a corruption check (not a cryptographic digest).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}
