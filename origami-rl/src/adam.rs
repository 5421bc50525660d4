//! Adam (Kingma & Ba 2015) over a list of parameter tensors, with its state exact in
//! checkpoints so that a resumed run takes the same steps.
//!
//! On the flex CPU backend the step is one fused pass over host memory, and moments or squared
//! gradients that would fall below f32's smallest normal value are set to zero. Without that, a
//! long run slows to half speed: weights whose gradients have died away leave their moments
//! decaying into the subnormal range, and every x86 operation on a subnormal takes a microcode
//! assist about a hundred times slower than a normal one. Half the critic's moments of a 300k-update
//! ruler run were subnormal, and its updates ran at 26 a second instead of 48. The flushed values
//! are far below what can move a weight: the denominator is at least `eps` = 1e-8, so a
//! flushed moment changed a step by less than 1e-33, under half a unit in the last place of any
//! weight above 1e-26. GPU backends keep the tensor form, whose hardware has no such penalty.

use crate::nets::{tensor_to_vec, tensors_from_vecs};
use burn::tensor::{Device, Tensor, TensorData};
use origami_core::error::{OrigamiError, Result};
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
    moments: Moments,
    t: u64,
}

/// Where the moments live: beside the parameters on the device, or in host memory for the
/// fused CPU step.
#[derive(Clone, Debug)]
enum Moments {
    Device {
        m: Vec<Tensor<3>>,
        v: Vec<Tensor<3>>,
    },
    Host {
        m: Vec<Vec<f32>>,
        v: Vec<Vec<f32>>,
    },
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

/// The f32 constants of one step, computed once in f64 as the tensor form's scalars are.
#[derive(Clone, Copy)]
struct StepScalars {
    b1: f32,
    one_minus_b1: f32,
    b2: f32,
    one_minus_b2: f32,
    inv_sqrt_bias2: f32,
    eps: f32,
    step_size: f32,
}

impl Adam {
    /// Zero moments shaped like `params`, with PyTorch's default betas and epsilon; the fused
    /// host step where the parameters live on the flex CPU device.
    pub fn new(params: &[Tensor<3>], lr: f64) -> Self {
        let host = params.first().is_some_and(|p| p.device() == Device::flex());
        Self::with_host_step(params, lr, host)
    }

    /// [`new`](Self::new) with the step's form chosen by the caller (`host`: the fused host
    /// pass, which needs parameters that can be read back cheaply).
    pub(crate) fn with_host_step(params: &[Tensor<3>], lr: f64, host: bool) -> Self {
        let moments = if host {
            let zeros: Vec<Vec<f32>> = params
                .iter()
                .map(|p| vec![0.0; p.shape().num_elements()])
                .collect();
            Moments::Host {
                m: zeros.clone(),
                v: zeros,
            }
        } else {
            let zeros: Vec<Tensor<3>> = params.iter().map(|p| p.zeros_like()).collect();
            Moments::Device {
                m: zeros.clone(),
                v: zeros,
            }
        };
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            moments,
            t: 0,
        }
    }

    /// One step: `params[i] -= lr * m_hat / (sqrt(v_hat) + eps)` for the gradients `grads`.
    pub fn step(&mut self, params: &mut [Tensor<3>], grads: Vec<Tensor<3>>) -> Result<()> {
        // Every size is checked before anything moves, so a mismatch leaves the state whole.
        self.check_sizes(
            &params
                .iter()
                .map(|p| p.shape().num_elements())
                .collect::<Vec<_>>(),
            &grads
                .iter()
                .map(|g| g.shape().num_elements())
                .collect::<Vec<_>>(),
        )?;
        let s = self.next_scalars();
        match &mut self.moments {
            Moments::Device { m, v } => {
                for (i, g) in grads.into_iter().enumerate() {
                    let mi = m[i].clone().mul_scalar(s.b1) + g.clone().mul_scalar(s.one_minus_b1);
                    let vi = v[i].clone().mul_scalar(s.b2) + g.square().mul_scalar(s.one_minus_b2);
                    let denom = vi
                        .clone()
                        .sqrt()
                        .mul_scalar(s.inv_sqrt_bias2)
                        .add_scalar(s.eps);
                    params[i] = params[i].clone() - (mi.clone() / denom).mul_scalar(s.step_size);
                    m[i] = mi;
                    v[i] = vi;
                }
            }
            Moments::Host { m, v } => {
                for (i, g) in grads.into_iter().enumerate() {
                    let device = params[i].device();
                    let dims = params[i].dims();
                    let mut p = tensor_to_vec(&params[i])?;
                    let g = tensor_to_vec(&g)?;
                    host_step(&mut p, &g, &mut m[i], &mut v[i], s);
                    params[i] = Tensor::from_data(TensorData::new(p, dims), &device);
                }
            }
        }
        Ok(())
    }

    /// Refuses parameters and gradients (given by their sizes) that do not match the moments.
    fn check_sizes(&self, params: &[usize], grads: &[usize]) -> Result<()> {
        let sizes: Vec<usize> = match &self.moments {
            Moments::Device { m, .. } => m.iter().map(|t| t.shape().num_elements()).collect(),
            Moments::Host { m, .. } => m.iter().map(Vec::len).collect(),
        };
        let count = sizes.len();
        if params.len() != count || grads.len() != count {
            return Err(OrigamiError::invalid(format!(
                "Adam over {count} tensors was given {} parameters and {} gradients",
                params.len(),
                grads.len()
            )));
        }
        for (i, ((&np, &ng), &n)) in params.iter().zip(grads).zip(&sizes).enumerate() {
            if np != n || ng != n {
                return Err(OrigamiError::invalid(format!(
                    "Adam tensor {i}: {np} parameters, {ng} gradients, {n} moments"
                )));
            }
        }
        Ok(())
    }

    /// Counts a step and returns its constants, computed in f64 and rounded once to f32 (as
    /// Burn rounds a tensor op's f64 scalar).
    fn next_scalars(&mut self) -> StepScalars {
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let bias1 = 1.0 - b1.powi(self.t as i32);
        let bias2 = 1.0 - b2.powi(self.t as i32);
        // PyTorch's form: p -= (lr / bias1) * m / (sqrt(v) / sqrt(bias2) + eps).
        StepScalars {
            b1: b1 as f32,
            one_minus_b1: (1.0 - b1) as f32,
            b2: b2 as f32,
            one_minus_b2: (1.0 - b2) as f32,
            inv_sqrt_bias2: (1.0 / bias2.sqrt()) as f32,
            eps: self.eps as f32,
            step_size: (self.lr / bias1) as f32,
        }
    }

    /// [`step`](Self::step) on parameters and gradients in host memory (the host SAC update's
    /// form, with host moments only): the same arithmetic as the fused host pass.
    pub(crate) fn step_host(
        &mut self,
        params: &mut [&mut [f32]],
        grads: &[Vec<f32>],
    ) -> Result<()> {
        if matches!(self.moments, Moments::Device { .. }) {
            return Err(OrigamiError::invalid(
                "Adam: a host step needs the moments in host memory (flex device)",
            ));
        }
        self.check_sizes(
            &params.iter().map(|p| p.len()).collect::<Vec<_>>(),
            &grads.iter().map(Vec::len).collect::<Vec<_>>(),
        )?;
        let s = self.next_scalars();
        if let Moments::Host { m, v } = &mut self.moments {
            crate::simd::wide(
                #[inline(always)]
                || {
                    for (i, (p, g)) in params.iter_mut().zip(grads).enumerate() {
                        host_step(p, g, &mut m[i], &mut v[i], s);
                    }
                },
            );
        }
        Ok(())
    }

    /// The state as flat vectors.
    pub fn state(&self) -> Result<AdamState> {
        let (m, v) = match &self.moments {
            Moments::Device { m, v } => (
                m.iter().map(tensor_to_vec).collect::<Result<_>>()?,
                v.iter().map(tensor_to_vec).collect::<Result<_>>()?,
            ),
            Moments::Host { m, v } => (m.clone(), v.clone()),
        };
        Ok(AdamState { m, v, t: self.t })
    }

    /// Restores a state written by [`state`](Self::state); fails on shape mismatches.
    pub fn load_state(&mut self, state: &AdamState, device: &Device) -> Result<()> {
        match &mut self.moments {
            Moments::Device { m, v } => {
                let new_m = tensors_from_vecs(m, &state.m, device)?;
                let new_v = tensors_from_vecs(v, &state.v, device)?;
                *m = new_m;
                *v = new_v;
            }
            Moments::Host { m, v } => {
                for (name, have, given) in [("first", &*m, &state.m), ("second", &*v, &state.v)] {
                    let want: Vec<usize> = have.iter().map(Vec::len).collect();
                    let got: Vec<usize> = given.iter().map(Vec::len).collect();
                    if want != got {
                        return Err(OrigamiError::invalid(format!(
                            "Adam state: {name} moments of sizes {got:?}, expected {want:?}"
                        )));
                    }
                }
                *m = state.m.clone();
                *v = state.v.clone();
            }
        }
        self.t = state.t;
        Ok(())
    }
}

/// The tensor form's arithmetic, element by element in the same order (so the same f32
/// results), with every term that would be subnormal taken as zero before it is computed
/// (see the module notes).
#[inline(always)]
fn host_step(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], s: StepScalars) {
    let tiny = f32::MIN_POSITIVE;
    // Below these magnitudes the product with the factor beside it is subnormal.
    let (m_floor, v_floor) = (tiny / s.b1, tiny / s.b2);
    let g1_floor = tiny / s.one_minus_b1;
    let g2_floor = (tiny / s.one_minus_b2).sqrt();
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let decayed_m = if m.abs() < m_floor { 0.0 } else { *m * s.b1 };
        let new_m = if g.abs() < g1_floor {
            0.0
        } else {
            g * s.one_minus_b1
        };
        let mi = flush(decayed_m + new_m);
        let decayed_v = if *v < v_floor { 0.0 } else { *v * s.b2 };
        let new_v = if g.abs() < g2_floor {
            0.0
        } else {
            g * g * s.one_minus_b2
        };
        let vi = decayed_v + new_v;
        let denom = vi.sqrt() * s.inv_sqrt_bias2 + s.eps;
        *p -= mi / denom * s.step_size;
        *m = mi;
        *v = vi;
    }
}

/// Zero for a subnormal value (the difference of two close normal ones); the value otherwise.
fn flush(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn dev() -> Device {
        Device::flex()
    }

    fn tensors(values: &[Vec<f32>], dims: &[[usize; 3]]) -> Vec<Tensor<3>> {
        values
            .iter()
            .zip(dims)
            .map(|(v, d)| Tensor::from_data(TensorData::new(v.clone(), *d), &dev()))
            .collect()
    }

    fn vecs(ts: &[Tensor<3>]) -> Vec<Vec<f32>> {
        ts.iter().map(|t| tensor_to_vec(t).unwrap()).collect()
    }

    const DIMS: [[usize; 3]; 2] = [[2, 3, 4], [1, 1, 5]];

    fn random(rng: &mut rand_chacha::ChaCha8Rng, scale: f32) -> Vec<Vec<f32>> {
        DIMS.iter()
            .map(|d| {
                (0..d.iter().product::<usize>())
                    .map(|_| scale * rng.random_range(-1.0f32..1.0))
                    .collect()
            })
            .collect()
    }

    #[test]
    fn the_fused_step_is_textbook_adam() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let p0 = random(&mut rng, 1.0);
        let grads: Vec<Vec<Vec<f32>>> = (0..6).map(|_| random(&mut rng, 0.5)).collect();
        let mut params = tensors(&p0, &DIMS);
        let lr = 1e-2;
        let mut adam = Adam::with_host_step(&params, lr, true);
        for g in &grads {
            adam.step(&mut params, tensors(g, &DIMS)).unwrap();
        }
        // Kingma & Ba's Algorithm 1 in f64 with the bias-corrected moments.
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        for (k, got) in vecs(&params).iter().enumerate() {
            for (j, &got) in got.iter().enumerate() {
                let (mut p, mut m, mut v) = (f64::from(p0[k][j]), 0.0, 0.0);
                for (t, g) in grads.iter().enumerate() {
                    let g = f64::from(g[k][j]);
                    m = b1 * m + (1.0 - b1) * g;
                    v = b2 * v + (1.0 - b2) * g * g;
                    let t = (t + 1) as i32;
                    let (m_hat, v_hat) = (m / (1.0 - b1.powi(t)), v / (1.0 - b2.powi(t)));
                    p -= lr * m_hat / (v_hat.sqrt() + eps);
                }
                assert!(
                    (f64::from(got) - p).abs() < 1e-6,
                    "tensor {k} value {j}: {got} vs {p}"
                );
            }
        }
    }

    #[test]
    fn the_fused_and_tensor_forms_take_bit_identical_steps() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let p0 = random(&mut rng, 1.0);
        let (mut host_p, mut dev_p) = (tensors(&p0, &DIMS), tensors(&p0, &DIMS));
        let mut host = Adam::with_host_step(&host_p, 3e-4, true);
        let mut device = Adam::with_host_step(&dev_p, 3e-4, false);
        for step in 0..10 {
            let g = random(&mut rng, 10f32.powi(-(step % 4)));
            host.step(&mut host_p, tensors(&g, &DIMS)).unwrap();
            device.step(&mut dev_p, tensors(&g, &DIMS)).unwrap();
        }
        assert_eq!(vecs(&host_p), vecs(&dev_p));
        assert_eq!(host.state().unwrap(), device.state().unwrap());
    }

    #[test]
    fn the_host_slice_step_is_the_fused_step_and_refuses_what_does_not_fit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let p0 = random(&mut rng, 1.0);
        let mut tensor_p = tensors(&p0, &DIMS);
        let mut slice_p = p0.clone();
        let mut by_tensor = Adam::with_host_step(&tensor_p, 1e-3, true);
        let mut by_slice = by_tensor.clone();
        for _ in 0..4 {
            let g = random(&mut rng, 0.5);
            by_tensor.step(&mut tensor_p, tensors(&g, &DIMS)).unwrap();
            let mut views: Vec<&mut [f32]> = slice_p.iter_mut().map(Vec::as_mut_slice).collect();
            by_slice.step_host(&mut views, &g).unwrap();
        }
        assert_eq!(vecs(&tensor_p), slice_p);
        assert_eq!(by_tensor.state().unwrap(), by_slice.state().unwrap());
        // A gradient of the wrong size, or one tensor short, moves nothing and counts no step.
        let before = (slice_p.clone(), by_slice.state().unwrap());
        let mut short = random(&mut rng, 0.5);
        short[1].pop();
        let mut views: Vec<&mut [f32]> = slice_p.iter_mut().map(Vec::as_mut_slice).collect();
        assert!(by_slice.step_host(&mut views, &short).is_err());
        assert!(by_slice.step_host(&mut views[..1], &short[..1]).is_err());
        assert_eq!((slice_p, by_slice.state().unwrap()), before);
        // Moments kept on the device have no host form.
        let mut device = Adam::with_host_step(&tensor_p, 1e-3, false);
        let mut p = p0.clone();
        let mut views: Vec<&mut [f32]> = p.iter_mut().map(Vec::as_mut_slice).collect();
        assert!(device.step_host(&mut views, &p0).is_err());
    }

    #[test]
    fn subnormal_moments_and_gradients_become_zero_without_moving_a_weight_differently() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let p0 = random(&mut rng, 1.0);
        let n: Vec<usize> = DIMS.iter().map(|d| d.iter().product()).collect();
        // Moments of weights whose gradients died away long ago, from a checkpoint: subnormal,
        // just above the smallest normal value, or ordinary; gradients zero, tiny or ordinary.
        let fill = |choices: &[f32]| -> Vec<Vec<f32>> {
            n.iter()
                .map(|&n| (0..n).map(|i| choices[i % choices.len()]).collect())
                .collect()
        };
        let m = fill(&[1e-40, -3e-39, 1.2e-38, 0.02, -1e-3]);
        let v = fill(&[2e-40, 1.2e-38, 5e-39, 1e-4]);
        let g = fill(&[0.0, 1e-20, -2e-39, 0.3, -1e-18, 1e-2]);
        let state = AdamState { m, v, t: 1000 };
        let (mut host_p, mut dev_p) = (tensors(&p0, &DIMS), tensors(&p0, &DIMS));
        let mut host = Adam::with_host_step(&host_p, 1e-3, true);
        let mut device = Adam::with_host_step(&dev_p, 1e-3, false);
        host.load_state(&state, &dev()).unwrap();
        device.load_state(&state, &dev()).unwrap();
        host.step(&mut host_p, tensors(&g, &DIMS)).unwrap();
        device.step(&mut dev_p, tensors(&g, &DIMS)).unwrap();
        let (hs, ds) = (host.state().unwrap(), device.state().unwrap());
        let all = |s: &AdamState| {
            s.m.iter()
                .chain(&s.v)
                .flatten()
                .copied()
                .collect::<Vec<f32>>()
        };
        assert!(
            all(&hs).iter().all(|x| !x.is_subnormal()),
            "the fused step left a subnormal"
        );
        assert!(
            all(&ds).iter().any(|x| x.is_subnormal()),
            "the case has no subnormal to flush"
        );
        // The moments differ by subnormal amounts at most, and the weights come out identical:
        // what was flushed was below their last place.
        for (h, d) in all(&hs).iter().zip(all(&ds)) {
            assert!(*h == d || (h - d).abs() < 1e-37, "{h} vs {d}");
        }
        assert_eq!(vecs(&host_p), vecs(&dev_p));
    }

    #[test]
    fn the_state_round_trips_and_a_wrong_one_is_refused() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let p0 = random(&mut rng, 1.0);
        let grads: Vec<Vec<Vec<f32>>> = (0..4).map(|_| random(&mut rng, 1.0)).collect();
        let mut a_p = tensors(&p0, &DIMS);
        let mut a = Adam::new(&a_p, 1e-3);
        for g in &grads[..2] {
            a.step(&mut a_p, tensors(g, &DIMS)).unwrap();
        }
        let mut b_p = tensors(&vecs(&a_p), &DIMS);
        let mut b = Adam::new(&b_p, 1e-3);
        b.load_state(&a.state().unwrap(), &dev()).unwrap();
        for g in &grads[2..] {
            a.step(&mut a_p, tensors(g, &DIMS)).unwrap();
            b.step(&mut b_p, tensors(g, &DIMS)).unwrap();
        }
        assert_eq!(vecs(&a_p), vecs(&b_p));

        for host in [true, false] {
            let mut c = Adam::with_host_step(&b_p, 1e-3, host);
            let mut short = a.state().unwrap();
            short.v[1].pop();
            assert!(c.load_state(&short, &dev()).is_err(), "host {host}");
            let err = c
                .step(&mut b_p, tensors(&grads[0][..1], &DIMS[..1]))
                .unwrap_err();
            assert!(err.to_string().contains("1 gradients"), "{err}");
            // The first tensor's gradient fits, the second's does not: nothing may move.
            let before = (vecs(&b_p), c.state().unwrap());
            let mut wrong = grads[0].clone();
            wrong[1].pop();
            let wrong_dims = [DIMS[0], [1, 1, 4]];
            let err = c.step(&mut b_p, tensors(&wrong, &wrong_dims)).unwrap_err();
            assert!(
                err.to_string()
                    .contains("tensor 1: 5 parameters, 4 gradients"),
                "{err}"
            );
            assert_eq!((vecs(&b_p), c.state().unwrap()), before, "host {host}");
        }
    }
}
