//! [`Sac::update`] on the flex CPU device in host kernels (`hostmlp`): the same update as the
//! Burn form in `sac.rs`, term by term, with its gradients written out by hand. The Burn form
//! stays for GPU devices and is the reference this one is tested against (`sac_tests.rs`).
//!
//! The parameters stay in their Burn tensors: each update takes the flex tensors out (a
//! reference count, no copy), steps their storage in place and puts them back, so acting,
//! checkpoints and the Burn form see the same values.

use super::{Batch, HALF_LOG_2PI, Sac};
use crate::hostmlp::Net;
use burn::tensor::{DType, Tensor};
use burn_flex::{Flex, FlexTensor};
use origami_core::error::{OrigamiError, Result};

/// Buffers of the host update, kept between updates so that none of the batch-sized ones is
/// allocated again once they have grown to the batch.
#[derive(Clone, Debug, Default)]
pub(crate) struct HostWork {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    /// Critic input `[obs | action]`, `rows x (obs_dim + act_dim)`.
    input: Vec<f32>,
    actor_acts: Vec<Vec<f32>>,
    critic_acts: [Vec<Vec<f32>>; 2],
    q: [Vec<f32>; 2],
    y: Vec<f32>,
    /// Sampled action, its tanh, exp(log_std), log-probability, clamped log-std.
    action: Vec<f32>,
    tanh: Vec<f32>,
    std: Vec<f32>,
    log_pi: Vec<f32>,
    log_std: Vec<f32>,
    d_mean: Vec<f32>,
    d_action: Vec<f32>,
    delta: Vec<f32>,
    d_x: Vec<f32>,
    scratch: Vec<f32>,
    /// Rows whose minimum one critic gave, and their hidden activations.
    rows: Vec<usize>,
    sub_acts: Vec<Vec<f32>>,
    actor_grads: Vec<Vec<f32>>,
    critic_grads: Vec<Vec<f32>>,
}

/// What the host pass returns to the shared end of [`Sac::update`].
pub(super) struct PassOut {
    pub qf: [f32; 2],
    pub actor_loss: f32,
    pub mean_log_pi: f32,
}

/// Flex tensors sharing the storage of `params` (which keep theirs until dropped).
fn flex_tensors(params: &[Tensor<3>]) -> Result<Vec<FlexTensor>> {
    params
        .iter()
        .map(|p| {
            let n = p.shape().num_elements();
            let t = p.clone().try_into_primitive::<Flex>().map_err(|e| {
                OrigamiError::Numerical(format!("host SAC update: not a flex tensor ({e:?})"))
            })?;
            if t.dtype() != DType::F32 {
                return Err(OrigamiError::Numerical(format!(
                    "host SAC update: parameters of dtype {:?}, expected f32",
                    t.dtype()
                )));
            }
            let whole = t.is_contiguous()
                && t.layout().contiguous_offsets() == Some((0, n))
                && t.bytes().len() == 4 * n;
            Ok(if whole { t } else { t.to_contiguous() })
        })
        .collect()
}

/// Burn tensors of flex tensors (the inverse of [`flex_tensors`]).
fn tensors(flex: Vec<FlexTensor>) -> Vec<Tensor<3>> {
    flex.into_iter()
        .map(Tensor::from_primitive::<Flex>)
        .collect()
}

/// The storage of each tensor, writable (copied first where another tensor shares it).
fn storage(flex: &mut [FlexTensor]) -> Vec<&mut [f32]> {
    flex.iter_mut().map(|t| t.storage_mut::<f32>()).collect()
}

/// Gradient buffers shaped like `params`.
fn grads_like(grads: &mut Vec<Vec<f32>>, params: &[&mut [f32]]) {
    grads.resize_with(params.len(), Vec::new);
    for (g, p) in grads.iter_mut().zip(params) {
        g.resize(p.len(), 0.0);
    }
}

/// Read-only views of writable slices.
fn views<'a>(params: &'a [&mut [f32]]) -> Vec<&'a [f32]> {
    params.iter().map(|p| &**p).collect()
}

/// `log(1 - tanh(u)^2)` as the Burn form computes it: `2 (log 2 - u - softplus(-2u))`.
fn log_one_minus_tanh_sq(u: f32) -> f32 {
    let x = -2.0 * u;
    let softplus = x.max(0.0) + (-x.abs()).exp().ln_1p();
    (-u + std::f32::consts::LN_2 - softplus) * 2.0
}

impl Sac {
    /// Whether updates run in host kernels (the flex device) rather than Burn's autodiff.
    pub(super) fn host_update_enabled(&self) -> bool {
        self.host_work.is_some()
    }

    /// Observations as the networks see them (normalised when bounds are set), into `out`.
    pub(super) fn normalise_into(&self, data: &[f32], out: &mut Vec<f32>) {
        out.clear();
        if self.obs_centre.is_empty() {
            out.extend_from_slice(data);
            return;
        }
        let d = self.obs_dim;
        out.extend(
            data.iter()
                .enumerate()
                .map(|(i, &v)| (v - self.obs_centre[i % d]) * self.obs_inv_half[i % d]),
        );
    }

    /// The critics, actor and target steps of one update (the shared start and end are in
    /// [`Sac::update`]); `polyak` says whether the targets move this time.
    pub(super) fn update_host(
        &mut self,
        batch: &Batch,
        noise: &[f32],
        alpha: f64,
        polyak: bool,
    ) -> Result<PassOut> {
        let mut actor = flex_tensors(&self.actor.params)?;
        let mut critic = flex_tensors(&self.critic.params)?;
        let mut target = flex_tensors(&self.critic_target.params)?;
        // Dropping the Burn handles leaves each storage with one owner, written in place.
        self.actor.params.clear();
        self.critic.params.clear();
        self.critic_target.params.clear();
        let mut work = self.host_work.take().unwrap_or_default();
        let out = {
            let mut a = storage(&mut actor);
            let mut c = storage(&mut critic);
            let mut t = storage(&mut target);
            self.host_pass(
                &mut work, &mut a, &mut c, &mut t, batch, noise, alpha, polyak,
            )
        };
        self.actor.params = tensors(actor);
        self.critic.params = tensors(critic);
        self.critic_target.params = tensors(target);
        self.host_work = Some(work);
        out
    }

    /// Draws the policy's actions for the actor output `out` (`rows x 2A`: mean, raw log-std)
    /// with `noise`, as `squashed_sample` does: fills `w.action`, `w.tanh`, `w.std`,
    /// `w.log_std` and `w.log_pi`.
    fn sample_into(&self, w: &mut HostWork, out: &[f32], noise: &[f32], rows: usize) {
        let a = self.act_dim;
        let (lo, hi) = (self.cfg.log_std_min as f32, self.cfg.log_std_max as f32);
        let offset = (a as f64 * HALF_LOG_2PI + self.log_scale_sum) as f32;
        for buf in [&mut w.action, &mut w.tanh, &mut w.std, &mut w.log_std] {
            buf.resize(rows * a, 0.0);
        }
        w.log_pi.resize(rows, 0.0);
        for i in 0..rows {
            let mut sum = 0.0f32;
            for d in 0..a {
                let k = i * a + d;
                let mean = out[i * 2 * a + d];
                // Clamped as Burn clamps: a NaN stays NaN.
                let raw = out[i * 2 * a + a + d];
                let ls = if raw > hi {
                    hi
                } else if raw < lo {
                    lo
                } else {
                    raw
                };
                let std = ls.exp();
                let e = noise[k];
                let u = mean + std * e;
                let t = u.tanh();
                w.action[k] = t * self.scale_host[d] + self.bias_host[d];
                w.tanh[k] = t;
                w.std[k] = std;
                w.log_std[k] = ls;
                let gauss = e * e * -0.5 - ls;
                sum += gauss - log_one_minus_tanh_sq(u);
            }
            w.log_pi[i] = sum - offset;
        }
    }

    /// Fills `input` with the critics' rows `[obs | action]`.
    fn critic_input(&self, input: &mut Vec<f32>, obs: &[f32], action: &[f32], rows: usize) {
        let (o, a) = (self.obs_dim, self.act_dim);
        input.clear();
        for i in 0..rows {
            input.extend_from_slice(&obs[i * o..(i + 1) * o]);
            input.extend_from_slice(&action[i * a..(i + 1) * a]);
        }
    }

    /// Steps 1-3 and 5 of the update on the networks' storage (`actor`, `critic`, `target`,
    /// as `EnsembleMlp::params` orders them), with `w`'s buffers.
    #[allow(clippy::too_many_arguments)]
    fn host_pass(
        &mut self,
        w: &mut HostWork,
        actor: &mut [&mut [f32]],
        critic: &mut [&mut [f32]],
        target: &mut [&mut [f32]],
        batch: &Batch,
        noise: &[f32],
        alpha: f64,
        polyak: bool,
    ) -> Result<PassOut> {
        let n = batch.len;
        let (a, af) = (self.act_dim, alpha as f32);
        let inv_n = 1.0 / n as f32;
        let (half_noise, actor_noise) = noise.split_at(n * a);
        let actor_sizes = self.actor.sizes.clone();
        let critic_sizes = self.critic.sizes.clone();

        // 1. Soft TD targets.
        let mut next_obs = std::mem::take(&mut w.next_obs);
        self.normalise_into(&batch.next_obs, &mut next_obs);
        {
            let av = views(actor);
            let net = Net {
                sizes: &actor_sizes,
                params: &av,
            };
            net.forward(0, &next_obs, n, &mut w.actor_acts);
        }
        let out = std::mem::take(&mut w.actor_acts);
        self.sample_into(w, out.last().map_or(&[], Vec::as_slice), half_noise, n);
        w.actor_acts = out;
        let mut input = std::mem::take(&mut w.input);
        self.critic_input(&mut input, &next_obs, &w.action, n);
        {
            let tv = views(target);
            let net = Net {
                sizes: &critic_sizes,
                params: &tv,
            };
            for e in 0..2 {
                net.forward(e, &input, n, &mut w.critic_acts[e]);
                w.q[e].clear();
                w.q[e].extend_from_slice(&w.critic_acts[e][critic_sizes.len() - 2]);
            }
        }
        let discounts = self.discounts(batch);
        w.y.resize(n, 0.0);
        for (i, (y, &discount)) in w.y.iter_mut().zip(&discounts).enumerate() {
            let (q0, q1) = (w.q[0][i], w.q[1][i]);
            let min_q = if q1 < q0 { q1 } else { q0 };
            let soft_v = min_q - w.log_pi[i] * af;
            let not_done = -batch.terminated[i] + 1.0;
            *y = batch.rewards[i] + not_done * soft_v * discount;
        }
        w.next_obs = next_obs;

        // 2. Critics on `sum_e mean_i (Q_e - y)^2`.
        let mut obs = std::mem::take(&mut w.obs);
        self.normalise_into(&batch.obs, &mut obs);
        self.critic_input(&mut input, &obs, &batch.actions, n);
        grads_like(&mut w.critic_grads, critic);
        let mut qf = [0.0f32; 2];
        {
            let cv = views(critic);
            let net = Net {
                sizes: &critic_sizes,
                params: &cv,
            };
            for (e, qf_e) in qf.iter_mut().enumerate() {
                net.forward(e, &input, n, &mut w.critic_acts[e]);
                let q = &w.critic_acts[e][critic_sizes.len() - 2];
                w.delta.clear();
                let mut sum = 0.0f32;
                for (qi, yi) in q.iter().zip(&w.y) {
                    let r = qi - yi;
                    sum += r * r;
                    w.delta.push(inv_n * 2.0 * r);
                }
                *qf_e = sum / n as f32;
                net.backward(
                    e,
                    &input,
                    n,
                    &w.critic_acts[e],
                    &mut w.delta,
                    Some(&mut w.critic_grads),
                    None,
                    &mut w.scratch,
                );
            }
        }
        self.critic_opt.step_host(critic, &w.critic_grads)?;

        // 3. Actor on `mean(alpha log pi - min_e Q_e) (+ cloning terms)`, critics as constants.
        {
            let av = views(actor);
            let net = Net {
                sizes: &actor_sizes,
                params: &av,
            };
            net.forward(0, &obs, n, &mut w.actor_acts);
        }
        let out = std::mem::take(&mut w.actor_acts);
        let head = out.last().map_or(&[][..], Vec::as_slice);
        w.d_mean.clear();
        w.d_mean.resize(n * a, 0.0);
        let mut extra_loss = Vec::new();
        // The deterministic action's point and its derivative in the mean.
        let det = |i: usize, d: usize| -> (f32, f32) {
            let t = head[i * 2 * a + d].tanh();
            (
                t * self.scale_host[d] + self.bias_host[d],
                self.scale_host[d] * (1.0 - t * t),
            )
        };
        if self.cfg.bc_weight > 0.0 && batch.demo_rows > 0 {
            let k = batch.demo_rows.min(n);
            let wt = self.cfg.bc_weight as f32;
            let inv = 1.0 / (k * a) as f32;
            let mut sum = 0.0f32;
            for i in 0..k {
                for d in 0..a {
                    let (p, dp) = det(i, d);
                    let r = p - batch.labels[i * a + d];
                    sum += r * r;
                    w.d_mean[i * a + d] += wt * inv * 2.0 * r * dp;
                }
            }
            extra_loss.push(sum * inv * wt);
        }
        if self.cfg.guide_bc_weight > 0.0 && batch.guided.iter().any(|&g| g > 0.0) {
            let mut det_a = vec![0.0f32; n * a];
            for i in 0..n {
                for d in 0..a {
                    det_a[i * a + d] = det(i, d).0;
                }
            }
            let cv = views(critic);
            let net = Net {
                sizes: &critic_sizes,
                params: &cv,
            };
            let mut min_q = |act: &[f32], w: &mut HostWork| -> Vec<f32> {
                self.critic_input(&mut input, &obs, act, n);
                for e in 0..2 {
                    net.forward(e, &input, n, &mut w.critic_acts[e]);
                }
                let (q0, q1) = (
                    &w.critic_acts[0][critic_sizes.len() - 2],
                    &w.critic_acts[1][critic_sizes.len() - 2],
                );
                q0.iter()
                    .zip(q1)
                    .map(|(&x, &y)| if y < x { y } else { x })
                    .collect()
            };
            let q_expert = min_q(&batch.actions, w);
            let q_policy = min_q(&det_a, w);
            let keep: Vec<bool> = (0..n)
                .map(|i| batch.guided[i] > 0.0 && q_expert[i] > q_policy[i])
                .collect();
            let kept = keep.iter().filter(|&&k| k).count();
            if kept > 0 {
                let scale = (self.cfg.guide_bc_weight / (kept as f64 * a as f64)) as f32;
                let mut sum = 0.0f32;
                for i in (0..n).filter(|&i| keep[i]) {
                    for d in 0..a {
                        let (p, dp) = det(i, d);
                        let r = p - batch.actions[i * a + d];
                        sum += r * r;
                        w.d_mean[i * a + d] += scale * 2.0 * r * dp;
                    }
                }
                extra_loss.push(sum * scale);
            }
        }
        self.sample_into(w, head, actor_noise, n);
        self.critic_input(&mut input, &obs, &w.action, n);
        let mut actor_loss_sum = 0.0f32;
        w.d_action.clear();
        w.d_action.resize(n * a, 0.0);
        {
            let cv = views(critic);
            let net = Net {
                sizes: &critic_sizes,
                params: &cv,
            };
            for e in 0..2 {
                net.forward(e, &input, n, &mut w.critic_acts[e]);
            }
            let last = critic_sizes.len() - 2;
            // The smaller critic per row takes the gradient (the first one on ties).
            let take_second: Vec<bool> = (0..n)
                .map(|i| w.critic_acts[1][last][i] < w.critic_acts[0][last][i])
                .collect();
            for (i, &second) in take_second.iter().enumerate() {
                let min_q = w.critic_acts[usize::from(second)][last][i];
                actor_loss_sum += w.log_pi[i] * af - min_q;
            }
            // A row's loss reaches only the critic that gave its minimum, and with no weight
            // gradients each row back-propagates on its own: so each critic runs backward on
            // its own rows alone, half the batch on average, where PyTorch runs both on all.
            let o = self.obs_dim;
            let hidden = critic_sizes.len() - 2;
            for e in 0..2 {
                w.rows.clear();
                w.rows
                    .extend((0..n).filter(|&i| usize::from(take_second[i]) == e));
                let k = w.rows.len();
                if k == 0 {
                    continue;
                }
                w.sub_acts.resize_with(hidden, Vec::new);
                for (l, sub) in w.sub_acts.iter_mut().enumerate() {
                    let width = critic_sizes[l + 1];
                    let full = &w.critic_acts[e][l];
                    sub.clear();
                    for &i in &w.rows {
                        sub.extend_from_slice(&full[i * width..(i + 1) * width]);
                    }
                }
                w.delta.clear();
                w.delta.resize(k, -inv_n);
                // The input itself is not read without weight gradients.
                net.backward(
                    e,
                    &[],
                    k,
                    &w.sub_acts,
                    &mut w.delta,
                    None,
                    Some(&mut w.d_x),
                    &mut w.scratch,
                );
                for (j, &i) in w.rows.iter().enumerate() {
                    for d in 0..a {
                        w.d_action[i * a + d] += w.d_x[j * (o + a) + o + d];
                    }
                }
            }
        }
        let mut actor_loss = actor_loss_sum / n as f32;
        for l in extra_loss {
            actor_loss += l;
        }
        // Gradient at the actor's output: mean, then raw log-std (zero where it was clamped).
        let (lo, hi) = (self.cfg.log_std_min as f32, self.cfg.log_std_max as f32);
        let d_log_pi = af * inv_n;
        w.delta.clear();
        w.delta.resize(n * 2 * a, 0.0);
        for i in 0..n {
            for d in 0..a {
                let k = i * a + d;
                let t = w.tanh[k];
                let d_u = w.d_action[k] * self.scale_host[d] * (1.0 - t * t) + d_log_pi * 2.0 * t;
                w.delta[i * 2 * a + d] = w.d_mean[k] + d_u;
                let raw = head[i * 2 * a + a + d];
                w.delta[i * 2 * a + a + d] = if raw < lo || raw > hi {
                    0.0
                } else {
                    d_u * w.std[k] * actor_noise[k] - d_log_pi
                };
            }
        }
        grads_like(&mut w.actor_grads, actor);
        {
            let av = views(actor);
            let net = Net {
                sizes: &actor_sizes,
                params: &av,
            };
            net.backward(
                0,
                &obs,
                n,
                &out,
                &mut w.delta,
                Some(&mut w.actor_grads),
                None,
                &mut w.scratch,
            );
        }
        w.actor_acts = out;
        w.obs = obs;
        w.input = input;
        self.actor_opt.step_host(actor, &w.actor_grads)?;
        let mean_log_pi = w.log_pi.iter().sum::<f32>() / n as f32;

        // 5. Targets (the temperature, step 4, is the shared end's).
        if polyak {
            let (keep, mix) = ((1.0 - self.cfg.tau) as f32, self.cfg.tau as f32);
            for (t, c) in target.iter_mut().zip(critic.iter()) {
                for (tv, &cv) in t.iter_mut().zip(c.iter()) {
                    *tv = *tv * keep + cv * mix;
                }
            }
        }
        Ok(PassOut {
            qf,
            actor_loss,
            mean_log_pi,
        })
    }
}
