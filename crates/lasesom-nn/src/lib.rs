//! Burn-free, exact `f64` inference of lasesom's autoencoder networks, with
//! closed-form derivatives.
//!
//! The geometry layer needs, at every iteration, a decoder's values, the
//! pullback `J(z)ᵀv` for a batch and full Jacobians `J(z)`. burn only has reverse
//! mode, so its Jacobian costs one backward pass per output (≈270 ms per code for
//! the PointNet decoder). This crate evaluates the trained layers directly:
//!
//! * [`Mlp`]: `Linear` / eval-mode `BatchNorm` / `Relu`, `Sigmoid`, `Tanh`,
//!   `LeakyRelu`, `Identity` layers ([`Layer`], PyTorch layout), batched forward
//!   pass by GEMM, a [`ForwardCache`] of activation derivatives, one-sweep
//!   pullback ([`Mlp::vjp`]), forward-mode tangents ([`Mlp::jvp`],
//!   [`Mlp::jvp_block`]) and full Jacobians ([`Mlp::jacobian`]: `input_dim`
//!   tangents pushed forward, `J = D_L W_L ⋯ D_1 W_1`), parallel over the batch.
//! * [`MlpDecoder`]: an `Mlp` plus an optional output affine map (de-normalisation),
//!   implementing [`lasesom_core::Decoder`]. Its `decode`, `pullback` and
//!   `decode_and_pullback` (the geodesic solver's hot path) run on weights packed
//!   once for register-tiled small-batch kernels (one `pulp` source for AVX-512,
//!   AVX2+FMA, NEON and scalar code, chosen at run time: [`lasesom_kernels::simd`]),
//!   split across the rayon pool (by output columns for a few rows; from 24 rows
//!   decode and pullback run in one fork-join: up to 128 rows every layer split
//!   by output columns among the team with a barrier per layer, bigger batches
//!   in one row block per thread), with reused buffers; in
//!   `f64` by default or in `f32` ([`Precision`], [`MlpDecoder::with_precision`]:
//!   ≈2× faster, relative error ≈1e-7 in values and ≈1e-6 in pullbacks). The
//!   Jacobian is always `f64`.
//! * [`MlpEncoder`] (markers) and [`PointNetEncoder`] (per-point MLP + max-pool),
//!   implementing [`lasesom_core::Encoder`].
//! * Runtime-dispatched SIMD kernels, one source for AVX-512, AVX2+FMA, NEON and
//!   scalar code (the levels, the `LASESOM_SIMD` cap and the measurements are
//!   [`lasesom_kernels::simd`]'s).
//!
//! Test support (not API): with the non-default feature `fixtures`, loaders of
//! PyTorch `state_dict`s saved as `.npz` (`mlp_from_torch_npz`, `read_npz_array`)
//! and of the anchors' fixed decoders (`anchor_marker_decoder`,
//! `anchor_pointnet_decoder`), used by tests, benches and `fuzz/` only (they
//! enable the feature as a dev-dependency).
//!
//! # Example
//! ```
//! use lasesom_core::{Decoder, Mat};
//! use lasesom_nn::{Layer, Mlp, MlpDecoder};
//!
//! // g(z) = 2 ⊙ sigmoid(W z + b) + 1, a 2 → 3 decoder
//! let w = Mat::from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0], vec![1.0, -1.0]]);
//! let mlp = Mlp::new(2, vec![Layer::linear(w, vec![0.0; 3])?, Layer::Sigmoid])?;
//! let dec = MlpDecoder::new(mlp, Some((vec![2.0; 3], vec![1.0; 3])))?;
//!
//! let z = Mat::from_rows(&[vec![0.0, 0.0], vec![0.5, -0.5]]);
//! let x = dec.decode(&z);
//! assert_eq!(x.row(0), &[2.0, 2.0, 2.0]); // 2·σ(0) + 1
//!
//! // Jacobian at z = 0: 2 · σ'(0) · W = 0.5 · W
//! let j = dec.jacobian(&z);
//! assert_eq!(j[0].data, vec![0.5, 0.0, 0.0, 0.5, 0.5, -0.5]);
//!
//! // pullback Jᵀv for each row, in one backward sweep
//! let v = Mat::from_rows(&[vec![1.0, 0.0, 0.0], vec![0.0, 0.0, 1.0]]);
//! let g = dec.pullback(&z, &v);
//! assert_eq!(g.row(0), &[0.5, 0.0]);
//! let jt_v: Vec<f64> = (0..2).map(|c| (0..3).map(|r| j[1].get(r, c) * v.get(1, r)).sum()).collect();
//! assert!((g.get(1, 0) - jt_v[0]).abs() < 1e-15 && (g.get(1, 1) - jt_v[1]).abs() < 1e-15);
//! # Ok::<(), lasesom_nn::NnError>(())
//! ```

#![warn(missing_docs)]

mod decoder;
mod encoder;
mod error;
mod jacobian;
mod layer;
mod mlp;
#[cfg(feature = "fixtures")]
mod npz;
mod packed;

/// Serialises the crate's unit tests that change the process-wide SIMD cap.
#[cfg(test)]
pub(crate) fn tests_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

pub use decoder::{MlpDecoder, Precision};
pub use encoder::{MlpEncoder, PointNetEncoder};
pub use error::NnError;
pub use layer::Layer;
pub use mlp::{ForwardCache, Mlp};
#[cfg(feature = "fixtures")]
#[doc(hidden)]
pub use npz::{
    anchor_marker_decoder, anchor_pointnet_decoder, mlp_from_torch_npz, read_npz_array, NpzArray,
    TorchModule, TORCH_BN_EPS,
};
