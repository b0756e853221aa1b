//! [`MlpDecoder`]: an [`Mlp`] plus an optional output affine map, as a
//! [`lasesom_core::Decoder`].

use std::sync::{Arc, OnceLock};

use lasesom_core::{Decoder, Mat};
use serde::{Deserialize, Serialize};

use crate::jacobian::JacobianPlan;
use crate::packed::{MaxRows, PackedMlp, Real};
use crate::{ForwardCache, Mlp, NnError};
use lasesom_kernels::simd::Isa;

/// The arithmetic of an [`MlpDecoder`]'s value and pullback evaluations
/// ([`Decoder::decode`], [`Decoder::pullback`], [`Decoder::decode_and_pullback`]).
///
/// * [`Precision::F64`] (default): `f64` throughout — the accuracy-critical
///   choice (the Jacobian tests hold it to finite differences and burn).
/// * [`Precision::F32`]: weights, activations and derivatives in `f32`, with
///   `f32` accumulation (inputs, outputs and the cotangent callback stay `f64`).
///   About twice as fast on the anchors' PointNet decoder; relative error of the
///   decoded values ≈1e-7 and of pullbacks ≈1e-6. Meant for the bulk iterations of
///   an optimiser followed by an `f64` polish (see
///   `lasesom_geometry::solve_geodesic_refined`).
///
/// [`Decoder::jacobian`] and [`MlpDecoder::jacobian_into`] are always `f64`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Precision {
    /// Double precision (default).
    #[default]
    F64,
    /// Single precision with single-precision accumulation.
    F32,
}

/// Rows from which an `f64` evaluation of a wide network uses the general path.
const GENERAL_MIN_ROWS: usize = 256;
/// A network is wide when one `Linear` layer has at least this many weights.
const GENERAL_MIN_WEIGHTS: usize = 1 << 16;

/// Lazily packed weights, shared by clones of a decoder.
#[derive(Default)]
struct Packs {
    f64: OnceLock<PackedMlp<f64>>,
    f32: OnceLock<PackedMlp<f32>>,
    /// `f32` Jacobian plans by tile height (index 0: the 16-register files' 6
    /// rows, 1: the 32-register files' 14 rows).
    jac32: [OnceLock<JacobianPlan<f32>>; 2],
}

impl std::fmt::Debug for Packs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Packs")
            .field("f64", &self.f64.get().is_some())
            .field("f32", &self.f32.get().is_some())
            .field(
                "jac32",
                &self
                    .jac32
                    .iter()
                    .map(|p| p.get().is_some())
                    .collect::<Vec<_>>(),
            )
            .finish()
    }
}

/// A decoder `g(z) = scale ⊙ mlp(z) + offset` (the affine map is optional).
///
/// The affine map lets the models crate fold a de-normalisation (e.g. min-max:
/// `scale = max − min`, `offset = min`) into the decoder so that decoded rows are
/// in metres; a fixed *linear* post-map (a PCA basis, say) is appended to the
/// [`Mlp`] as one more [`Layer::Linear`](crate::Layer::Linear) instead.
///
/// All derivatives are exact (closed form, in the decoder's [`Precision`]; the
/// Jacobian always `f64`): the Jacobian by forward-mode propagation
/// ([`Mlp::jacobian`]), the pullback by one backward sweep (as [`Mlp::vjp`]);
/// [`Decoder::decode_and_pullback`] reuses the forward sweep.
///
/// # Fast path
/// [`Decoder::decode`], [`Decoder::pullback`] and [`Decoder::decode_and_pullback`]
/// run on a copy of the weights packed once (on first use, shared by clones) for
/// register-tiled SIMD kernels ([`lasesom_kernels::simd`]) that suit small batches (10–50 codes: a
/// geodesic), in the decoder's [`Precision`] (`f64` by default; see
/// [`MlpDecoder::with_precision`]). Buffers are reused between calls. In `f64`,
/// batches of ≥ 256 rows through a network with a big layer (≥ 65,536 weights)
/// take the general path instead (as fast there, and tuned for big batches).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "DecoderSpec", into = "DecoderSpec")]
pub struct MlpDecoder {
    mlp: Mlp,
    output_affine: Option<(Vec<f64>, Vec<f64>)>,
    precision: Precision,
    packs: Arc<Packs>,
}

impl PartialEq for MlpDecoder {
    fn eq(&self, other: &Self) -> bool {
        self.mlp == other.mlp
            && self.output_affine == other.output_affine
            && self.precision == other.precision
    }
}

#[derive(Clone, Serialize, Deserialize)]
struct DecoderSpec {
    mlp: Mlp,
    output_affine: Option<(Vec<f64>, Vec<f64>)>,
    #[serde(default)]
    precision: Precision,
}

impl TryFrom<DecoderSpec> for MlpDecoder {
    type Error = NnError;
    fn try_from(s: DecoderSpec) -> Result<Self, NnError> {
        Ok(MlpDecoder::new(s.mlp, s.output_affine)?.with_precision(s.precision))
    }
}

impl From<MlpDecoder> for DecoderSpec {
    fn from(d: MlpDecoder) -> Self {
        DecoderSpec {
            mlp: d.mlp,
            output_affine: d.output_affine,
            precision: d.precision,
        }
    }
}

impl MlpDecoder {
    /// Wraps a network; `output_affine = Some((scale, offset))` maps each output
    /// row `y` to `scale ⊙ y + offset`.
    ///
    /// # Errors
    /// [`NnError::Affine`] when `scale` or `offset` does not have `mlp.output_dim()`
    /// entries or holds a non-finite value.
    pub fn new(mlp: Mlp, output_affine: Option<(Vec<f64>, Vec<f64>)>) -> Result<Self, NnError> {
        if let Some((scale, offset)) = &output_affine {
            check_affine("output", scale, offset, mlp.output_dim())?;
        }
        Ok(Self {
            mlp,
            output_affine,
            precision: Precision::F64,
            packs: Arc::default(),
        })
    }

    /// The same decoder evaluating values and pullbacks in `precision` (packed
    /// weights are shared with `self`). The Jacobian stays `f64`.
    ///
    /// ```
    /// use lasesom_core::{Decoder, Mat};
    /// use lasesom_nn::{Layer, Mlp, MlpDecoder, Precision};
    ///
    /// let w = Mat::from_rows(&[vec![1.0, 2.0], vec![-1.0, 0.5], vec![0.3, 0.0]]);
    /// let mlp = Mlp::new(2, vec![Layer::linear(w, vec![0.1; 3])?, Layer::Sigmoid])?;
    /// let exact = MlpDecoder::new(mlp, None)?;
    /// let fast = exact.clone().with_precision(Precision::F32);
    /// let z = Mat::from_rows(&[vec![0.2, -0.4]]);
    /// let (a, b) = (exact.decode(&z), fast.decode(&z));
    /// assert!(a.data.iter().zip(&b.data).all(|(x, y)| (x - y).abs() < 1e-6));
    /// # Ok::<(), lasesom_nn::NnError>(())
    /// ```
    pub fn with_precision(mut self, precision: Precision) -> Self {
        self.precision = precision;
        self
    }

    /// The precision of value and pullback evaluations.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// `f64` batches of many rows through a wide network go through the general
    /// path ([`Mlp::forward`], [`Mlp::vjp`]: the `gemm` crate); smaller batches
    /// and `f32` use the packed kernels: on the PointNet decoder the packed path
    /// measured faster at 128 rows and the two tie at 256 (`docs/benchmarks.md`,
    /// "lasesom-nn: thresholds").
    fn general_path(&self, rows: usize) -> bool {
        self.precision == Precision::F64
            && rows >= GENERAL_MIN_ROWS
            && self.mlp.layers().iter().any(|l| match l {
                crate::Layer::Linear { w, .. } => w.rows * w.cols >= GENERAL_MIN_WEIGHTS,
                _ => false,
            })
    }

    fn packed_f64(&self) -> &PackedMlp<f64> {
        self.packs.f64.get_or_init(|| self.mlp.pack())
    }

    fn packed_f32(&self) -> &PackedMlp<f32> {
        self.packs.f32.get_or_init(|| self.mlp.pack())
    }

    /// Jacobians from a cache on the packed Jacobian kernels in precision `T`
    /// (plans by tile height in `plans`).
    fn jacobians_packed<T: Real>(
        &self,
        plans: &[OnceLock<JacobianPlan<T>>; 2],
        cache: &ForwardCache,
        out: &mut Vec<Mat>,
    ) {
        let isa = Isa::current();
        let slot = usize::from(isa.dispatch(MaxRows) > 6);
        let plan = plans[slot].get_or_init(|| self.mlp.jacobian_plan(isa));
        plan.jacobians(isa, cache, out);
    }

    /// Fast-path decode before the affine map.
    fn forward_fast(&self, z: &Mat) -> Mat {
        let mut y = Mat::zeros(z.rows, self.mlp.output_dim());
        match self.precision {
            Precision::F64 => self.packed_f64().forward(&z.data, z.rows, &mut y.data),
            Precision::F32 => self.packed_f32().forward(&z.data, z.rows, &mut y.data),
        }
        y
    }

    /// Fast-path decode (affine map applied) and pullback of `cotangent(decoded)`.
    fn decode_and_pullback_fast(
        &self,
        z: &Mat,
        cotangent: &mut dyn FnMut(&Mat) -> Mat,
    ) -> (Mat, Mat) {
        match self.precision {
            Precision::F64 => self.decode_and_pullback_packed(self.packed_f64(), z, cotangent),
            Precision::F32 => self.decode_and_pullback_packed(self.packed_f32(), z, cotangent),
        }
    }

    fn decode_and_pullback_packed<T: Real>(
        &self,
        packed: &PackedMlp<T>,
        z: &Mat,
        cotangent: &mut dyn FnMut(&Mat) -> Mat,
    ) -> (Mat, Mat) {
        let (n, d, k) = (z.rows, self.mlp.output_dim(), self.mlp.input_dim());
        let mut mid = |y: Vec<f64>| -> (Vec<f64>, Vec<f64>) {
            let mut y = Mat {
                rows: n,
                cols: d,
                data: y,
            };
            self.apply_affine(&mut y);
            let v = cotangent(&y);
            assert!(
                v.rows == n && v.cols == d && v.data.len() == n * d,
                "lasesom-nn: cotangent must be {n} × {d}, got {} × {}",
                v.rows,
                v.cols
            );
            let v = self.scale_cotangent(&v).unwrap_or(v);
            (y.data, v.data)
        };
        let (y, g) = packed.sweep(&z.data, n, &mut mid);
        let y = Mat {
            rows: n,
            cols: d,
            data: y,
        };
        let g = Mat {
            rows: n,
            cols: k,
            data: g,
        };
        (y, g)
    }

    /// The network.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// The output affine map `(scale, offset)`, if any.
    pub fn output_affine(&self) -> Option<(&[f64], &[f64])> {
        self.output_affine
            .as_ref()
            .map(|(s, o)| (s.as_slice(), o.as_slice()))
    }

    fn check_batch(&self, z: &Mat) {
        let k = self.mlp.input_dim();
        assert!(
            z.cols == k && z.data.len() == z.rows * k,
            "lasesom-nn: forward input must be n × {k}, got {} × {} ({} values)",
            z.rows,
            z.cols,
            z.data.len()
        );
    }

    fn apply_affine(&self, y: &mut Mat) {
        if let Some((scale, offset)) = &self.output_affine {
            for row in y.data.chunks_exact_mut(scale.len()) {
                for ((x, s), o) in row.iter_mut().zip(scale).zip(offset) {
                    *x = *x * s + o;
                }
            }
        }
    }

    /// `v ⊙ scale` per row (the pullback through the affine map).
    fn scale_cotangent(&self, v: &Mat) -> Option<Mat> {
        let (scale, _) = self.output_affine.as_ref()?;
        let mut w = v.clone();
        for row in w.data.chunks_exact_mut(scale.len()) {
            row.iter_mut().zip(scale).for_each(|(x, s)| *x *= s);
        }
        Some(w)
    }

    /// Decodes and keeps the forward cache (output *before* the affine map).
    ///
    /// # Shapes
    /// `z`: `n × k` → (`n × D` decoded rows, cache).
    ///
    /// # Panics
    /// If `z` has the wrong width.
    pub fn decode_with_cache(&self, z: &Mat) -> (Mat, ForwardCache) {
        let cache = self.mlp.forward_with_cache(z);
        let mut x = cache.output().clone();
        self.apply_affine(&mut x);
        (x, cache)
    }

    /// Pulls back `v` (`n × D`) with a cache from [`MlpDecoder::decode_with_cache`].
    ///
    /// # Shapes
    /// `v`: `n × D` → `n × k`.
    ///
    /// # Panics
    /// If `v` does not match the cache.
    pub fn pullback_cached(&self, cache: &ForwardCache, v: &Mat) -> Mat {
        match self.scale_cotangent(v) {
            Some(w) => self.mlp.vjp(cache, &w),
            None => self.mlp.vjp(cache, v),
        }
    }

    /// Jacobians from a cache into reusable buffers (see [`Mlp::jacobian_into`]).
    ///
    /// # Shapes
    /// `cache` for `n` rows → `out`: `n` matrices `D × k`.
    pub fn jacobian_into(&self, cache: &ForwardCache, out: &mut Vec<Mat>) {
        match self.precision {
            Precision::F64 => self.mlp.jacobian_into(cache, out),
            Precision::F32 => self.jacobians_packed(&self.packs.jac32, cache, out),
        }
        if let Some((scale, _)) = &self.output_affine {
            let k = self.mlp.input_dim();
            for j in out.iter_mut() {
                for (row, s) in j.data.chunks_exact_mut(k).zip(scale) {
                    row.iter_mut().for_each(|x| *x *= s);
                }
            }
        }
    }
}

pub(crate) fn check_affine(
    which: &'static str,
    scale: &[f64],
    offset: &[f64],
    dim: usize,
) -> Result<(), NnError> {
    for (name, v) in [("scale", scale), ("offset", offset)] {
        if v.len() != dim {
            return Err(NnError::Affine {
                which,
                what: format!("{name} has length {}, expected {dim}", v.len()),
            });
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(NnError::Affine {
                which,
                what: format!("{name}[{i}] is not finite ({})", v[i]),
            });
        }
    }
    Ok(())
}

impl Decoder for MlpDecoder {
    fn latent_dim(&self) -> usize {
        self.mlp.input_dim()
    }

    fn output_dim(&self) -> usize {
        self.mlp.output_dim()
    }

    fn decode(&self, z: &Mat) -> Mat {
        self.check_batch(z);
        let mut y = if self.general_path(z.rows) {
            self.mlp.forward(z)
        } else {
            self.forward_fast(z)
        };
        self.apply_affine(&mut y);
        y
    }

    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        self.check_batch(z);
        if self.general_path(z.rows) {
            let cache = self.mlp.forward_with_cache(z);
            return self.pullback_cached(&cache, v);
        }
        self.decode_and_pullback_fast(z, &mut |_| v.clone()).1
    }

    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        let cache = self.mlp.forward_with_cache(z);
        let mut out = Vec::new();
        self.jacobian_into(&cache, &mut out);
        out
    }

    fn decode_and_pullback(&self, z: &Mat, cotangent: &mut dyn FnMut(&Mat) -> Mat) -> (Mat, Mat) {
        self.check_batch(z);
        if self.general_path(z.rows) {
            let (x, cache) = self.decode_with_cache(z);
            let v = cotangent(&x);
            let g = self.pullback_cached(&cache, &v);
            return (x, g);
        }
        self.decode_and_pullback_fast(z, cotangent)
    }
}
