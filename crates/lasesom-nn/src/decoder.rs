//! [`MlpDecoder`]: an [`Mlp`] plus an optional output affine map, as a
//! [`lasesom_core::Decoder`].

use lasesom_core::{Decoder, Mat};
use serde::{Deserialize, Serialize};

use crate::{ForwardCache, Mlp, NnError};

/// A decoder `g(z) = scale ⊙ mlp(z) + offset` (the affine map is optional).
///
/// The affine map lets the models crate fold a de-normalisation (e.g. min-max:
/// `scale = max − min`, `offset = min`) into the decoder so that decoded rows are
/// in metres; a fixed *linear* post-map (a PCA basis, say) is appended to the
/// [`Mlp`] as one more [`Layer::Linear`](crate::Layer::Linear) instead.
///
/// All derivatives are exact (closed form, `f64`): the Jacobian by forward-mode
/// propagation ([`Mlp::jacobian`]), the pullback by one backward sweep
/// ([`Mlp::vjp`]); [`Decoder::decode_and_pullback`] reuses the forward cache.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "DecoderSpec", into = "DecoderSpec")]
pub struct MlpDecoder {
    mlp: Mlp,
    output_affine: Option<(Vec<f64>, Vec<f64>)>,
}

#[derive(Clone, Serialize, Deserialize)]
struct DecoderSpec {
    mlp: Mlp,
    output_affine: Option<(Vec<f64>, Vec<f64>)>,
}

impl TryFrom<DecoderSpec> for MlpDecoder {
    type Error = NnError;
    fn try_from(s: DecoderSpec) -> Result<Self, NnError> {
        MlpDecoder::new(s.mlp, s.output_affine)
    }
}

impl From<MlpDecoder> for DecoderSpec {
    fn from(d: MlpDecoder) -> Self {
        DecoderSpec {
            mlp: d.mlp,
            output_affine: d.output_affine,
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
        Ok(Self { mlp, output_affine })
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
        self.mlp.jacobian_into(cache, out);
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
        let mut y = self.mlp.forward(z);
        self.apply_affine(&mut y);
        y
    }

    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        let cache = self.mlp.forward_with_cache(z);
        self.pullback_cached(&cache, v)
    }

    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        let cache = self.mlp.forward_with_cache(z);
        let mut out = Vec::new();
        self.jacobian_into(&cache, &mut out);
        out
    }

    fn decode_and_pullback(&self, z: &Mat, cotangent: &mut dyn FnMut(&Mat) -> Mat) -> (Mat, Mat) {
        let (x, cache) = self.decode_with_cache(z);
        let v = cotangent(&x);
        let g = self.pullback_cached(&cache, &v);
        (x, g)
    }
}
