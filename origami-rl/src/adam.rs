//! Adam (Kingma & Ba 2015) over a list of parameter tensors, with its state as plain tensors so
//! that a checkpoint stores it exactly and a resumed run takes the same steps.

use crate::nets::{tensor_to_vec, tensors_from_vecs};
use burn::tensor::{Device, Tensor};
use origami_core::error::Result;
use serde::{Deserialize, Serialize};

/// Adam's moment estimates and step count for one parameter list.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment (PyTorch's default 0.9).
    pub beta1: f64,
    /// Decay of the second moment (PyTorch's default 0.999).
    pub beta2: f64,
    /// Added to the root of the second moment (PyTorch's default 1e-8).
    pub eps: f64,
    m: Vec<Tensor<3>>,
    v: Vec<Tensor<3>>,
    t: u64,
}

/// Adam's state as flat vectors, for checkpoints.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct AdamState {
    /// First moments, one vector per parameter tensor.
    pub m: Vec<Vec<f32>>,
    /// Second moments.
    pub v: Vec<Vec<f32>>,
    /// Steps taken.
    pub t: u64,
}

impl Adam {
    /// Zero moments shaped like `params`, with PyTorch's default betas and epsilon.
    pub fn new(params: &[Tensor<3>], lr: f64) -> Self {
        let zeros: Vec<Tensor<3>> = params.iter().map(|p| p.zeros_like()).collect();
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: zeros.clone(),
            v: zeros,
            t: 0,
        }
    }

    /// One step: `params[i] -= lr * m_hat / (sqrt(v_hat) + eps)` for the gradients `grads`.
    pub fn step(&mut self, params: &mut [Tensor<3>], grads: Vec<Tensor<3>>) {
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let bias1 = 1.0 - b1.powi(self.t as i32);
        let bias2 = 1.0 - b2.powi(self.t as i32);
        // PyTorch's form: p -= (lr / bias1) * m / (sqrt(v) / sqrt(bias2) + eps).
        let step_size = self.lr / bias1;
        let inv_sqrt_bias2 = 1.0 / bias2.sqrt();
        for (i, g) in grads.into_iter().enumerate() {
            let m = self.m[i].clone().mul_scalar(b1) + g.clone().mul_scalar(1.0 - b1);
            let v = self.v[i].clone().mul_scalar(b2) + g.square().mul_scalar(1.0 - b2);
            let denom = v
                .clone()
                .sqrt()
                .mul_scalar(inv_sqrt_bias2)
                .add_scalar(self.eps);
            params[i] = params[i].clone() - (m.clone() / denom).mul_scalar(step_size);
            self.m[i] = m;
            self.v[i] = v;
        }
    }

    /// The state as flat vectors.
    pub fn state(&self) -> Result<AdamState> {
        Ok(AdamState {
            m: self.m.iter().map(tensor_to_vec).collect::<Result<_>>()?,
            v: self.v.iter().map(tensor_to_vec).collect::<Result<_>>()?,
            t: self.t,
        })
    }

    /// Restores a state written by [`state`](Self::state); fails on shape mismatches.
    pub fn load_state(&mut self, state: &AdamState, device: &Device) -> Result<()> {
        let m = tensors_from_vecs(&self.m, &state.m, device)?;
        let v = tensors_from_vecs(&self.v, &state.v, device)?;
        self.m = m;
        self.v = v;
        self.t = state.t;
        Ok(())
    }
}
