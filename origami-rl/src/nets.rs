//! Ensembles of MLPs whose members share one batched matmul per layer.
//!
//! A layer of `E` members stores its weights as one `[E, in, out]` tensor and its biases as
//! `[E, 1, out]`, so the twin critics of SAC run as a single batched network: one matmul per
//! layer for both critics instead of two, and one autodiff node instead of two. The actor is an
//! ensemble of one. Parameters are plain (non-autodiff) tensors; an update lifts the ones it
//! trains onto the autodiff graph (`autodiff().require_grad()`) and leaves the others as
//! constants, so no gradient is computed for weights that are not stepped.

use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use origami_core::error::{OrigamiError, Result};
use rand::RngExt;

/// An ensemble of `members` MLPs with ReLU hidden layers and a linear output.
#[derive(Clone, Debug)]
pub struct EnsembleMlp {
    /// `[w0, b0, w1, b1, ...]`: weights `[E, in, out]`, biases `[E, 1, out]`.
    pub params: Vec<Tensor<3>>,
    /// Layer widths, input first.
    pub sizes: Vec<usize>,
    /// Number of members.
    pub members: usize,
}

impl EnsembleMlp {
    /// PyTorch's default `nn.Linear` initialisation (weights and biases uniform in
    /// `±1/sqrt(fan_in)`), the one CleanRL's and SB3's SAC use, drawn from `rng` so that a seed
    /// names the same network on every backend.
    pub fn new<R: rand::Rng>(
        sizes: &[usize],
        members: usize,
        rng: &mut R,
        device: &Device,
    ) -> Result<Self> {
        if sizes.len() < 2 || sizes.contains(&0) || members == 0 {
            return Err(OrigamiError::invalid(format!(
                "MLP sizes {sizes:?} with {members} members: need at least an input and an output width, none zero"
            )));
        }
        let mut params = Vec::with_capacity(2 * (sizes.len() - 1));
        for w in sizes.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw = |n: usize| -> Vec<f32> {
                (0..n)
                    .map(|_| rng.random_range(-bound..bound))
                    .collect::<Vec<f32>>()
            };
            let weights = draw(members * fan_in * fan_out);
            let biases = draw(members * fan_out);
            params.push(Tensor::from_data(
                TensorData::new(weights, [members, fan_in, fan_out]),
                device,
            ));
            params.push(Tensor::from_data(
                TensorData::new(biases, [members, 1, fan_out]),
                device,
            ));
        }
        Ok(Self {
            params,
            sizes: sizes.to_vec(),
            members,
        })
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        *self.sizes.last().expect("validated in new")
    }

    /// Runs `x` (`[E, B, in]`, or `[1, B, in]` broadcast over members) through the layers
    /// given in `params` (this network's own, or tracked copies of them).
    pub fn forward_with(params: &[Tensor<3>], x: Tensor<3>) -> Tensor<3> {
        let layers = params.len() / 2;
        let mut h = x;
        for l in 0..layers {
            h = h.matmul(params[2 * l].clone()) + params[2 * l + 1].clone();
            if l + 1 < layers {
                h = relu(h);
            }
        }
        h
    }

    /// Runs `x` through this network's own parameters.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        Self::forward_with(&self.params, x)
    }

    /// Copies of the parameters on the autodiff graph, each requiring its gradient.
    pub fn tracked(&self) -> Vec<Tensor<3>> {
        self.params
            .iter()
            .map(|p| p.clone().autodiff().require_grad())
            .collect()
    }

    /// Moves `params` towards `source` by Polyak averaging: `p <- tau * s + (1 - tau) * p`.
    pub fn polyak_from(&mut self, source: &Self, tau: f64) {
        for (p, s) in self.params.iter_mut().zip(&source.params) {
            *p = p.clone().mul_scalar(1.0 - tau) + s.clone().mul_scalar(tau);
        }
    }

    /// The parameters as flat f32 vectors, in `params` order (for checkpoints).
    pub fn to_vecs(&self) -> Result<Vec<Vec<f32>>> {
        self.params.iter().map(tensor_to_vec).collect()
    }

    /// Replaces the parameters with `values` (as [`to_vecs`](Self::to_vecs) wrote them).
    pub fn load_vecs(&mut self, values: &[Vec<f32>], device: &Device) -> Result<()> {
        self.params = tensors_from_vecs(&self.params, values, device)?;
        Ok(())
    }
}

/// A tensor's values as a flat f32 vector.
pub fn tensor_to_vec<const D: usize>(t: &Tensor<D>) -> Result<Vec<f32>> {
    t.to_data()
        .try_into_vec::<f32>()
        .map_err(|e| OrigamiError::Numerical(format!("cannot read tensor values: {e:?}")))
}

/// Tensors of the shapes of `like` filled with `values`; fails on a count or length mismatch.
pub fn tensors_from_vecs(
    like: &[Tensor<3>],
    values: &[Vec<f32>],
    device: &Device,
) -> Result<Vec<Tensor<3>>> {
    if like.len() != values.len() {
        return Err(OrigamiError::invalid(format!(
            "expected {} parameter tensors, got {}",
            like.len(),
            values.len()
        )));
    }
    like.iter()
        .zip(values)
        .enumerate()
        .map(|(i, (t, v))| {
            let dims = t.dims();
            let n: usize = dims.iter().product();
            if v.len() != n {
                return Err(OrigamiError::invalid(format!(
                    "parameter tensor {i}: expected {n} values (shape {dims:?}), got {}",
                    v.len()
                )));
            }
            Ok(Tensor::from_data(TensorData::new(v.clone(), dims), device))
        })
        .collect()
}
