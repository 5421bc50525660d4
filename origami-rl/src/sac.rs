//! Soft Actor-Critic (Haarnoja et al. 2018, with automatic temperature): twin critics fused into
//! one batched network, Polyak-averaged target critics, a tanh-squashed Gaussian actor with
//! clamped log-std and the exact change-of-variables log-probability, and Adam everywhere.
//!
//! One [`Sac::update`], in the order SB3 uses:
//! 1. `y = r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s'))`,
//!    `a' ~ pi(.|s')`; truncated transitions bootstrap, terminated ones do not;
//! 2. critic step on `sum_i mean (Q_i(s, a) - y)^2`;
//! 3. actor step on `mean (alpha log pi(a~|s) - min_i Q_i(s, a~))` with the updated critics
//!    as constants (no gradient is computed for their weights);
//! 4. temperature step on CleanRL's `mean(-alpha (log pi + H))`, `H = -|A|` by default;
//! 5. every `target_network_frequency` updates, `Q' <- tau Q + (1 - tau) Q'`.
//!
//! This file is the update in Burn's autodiff, the form every device can run. On the flex CPU
//! device the same update runs in host kernels (`sac_host.rs`, over `hostmlp.rs`), 1.3x
//! faster at the benchmark's size; a test holds the two forms to the same steps.

use crate::adam::{Adam, AdamState};
use crate::config::SacConfig;
use crate::nets::{EnsembleMlp, tensor_to_vec};
use burn::tensor::{Device, Tensor, TensorData};
use origami_core::env::BoxSpace;
use origami_core::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_8;

/// A batch of transitions, row-major, as the replay buffer samples them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Rows in the batch.
    pub len: usize,
    /// Observations, `len x obs_dim`.
    pub obs: Vec<f32>,
    /// Actions taken, `len x act_dim`, in the environment's units.
    pub actions: Vec<f32>,
    /// Rewards, `len`.
    pub rewards: Vec<f32>,
    /// Observations the actions led to (the final observation at an episode's end).
    pub next_obs: Vec<f32>,
    /// 1 where the transition reached a terminal state (no bootstrap), 0 otherwise, truncation
    /// included.
    pub terminated: Vec<f32>,
    /// The first rows that are demonstrations (`SacConfig::bc_weight` clones their labels).
    pub demo_rows: usize,
    /// The expert's actions for the first `demo_rows` rows, `demo_rows x act_dim`: the
    /// actions taken for demonstrations, the expert's answer for DAgger's relabelled states.
    pub labels: Vec<f32>,
    /// Per row, 1 where the run's demonstrator acted (a roll-in step), else 0; empty means
    /// none.
    pub guided: Vec<f32>,
    /// Per row, the environment steps it spans (`SacConfig::n_step`): its bootstrap is
    /// discounted by `gamma^steps`; empty means one step each.
    pub horizons: Vec<f32>,
}

/// The scalars of one update, with CleanRL's meaning.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Mean squared TD error of the first critic.
    pub qf1_loss: f64,
    /// Mean squared TD error of the second critic.
    pub qf2_loss: f64,
    /// Actor loss.
    pub actor_loss: f64,
    /// Temperature used in this update.
    pub alpha: f64,
    /// Temperature loss (0 when the temperature is fixed).
    pub alpha_loss: f64,
}

/// Gaussian noise for one update: `2 x batch x act_dim` standard normals, the first half for
/// the target's next actions, the second for the actor's actions.
pub type UpdateNoise = Vec<f32>;

/// CleanRL's temperature loss `mean(-exp(log_alpha) (log_pi + H))` and its derivative in
/// `log_alpha`, from the batch mean of `log_pi`.
pub fn alpha_loss_and_grad(log_alpha: f64, mean_log_pi: f64, target_entropy: f64) -> (f64, f64) {
    let alpha = log_alpha.exp();
    let loss = -alpha * (mean_log_pi + target_entropy);
    (loss, loss)
}

/// The soft TD target `r + discount (1 - terminated) (min(q1', q2') - alpha log pi')`,
/// elementwise on `[1, B, 1]` tensors (`discount` is `gamma^m` for a row spanning m steps);
/// `next_q` is `[2, B, 1]`.
pub fn soft_td_target(
    rewards: Tensor<3>,
    terminated: Tensor<3>,
    next_q: Tensor<3>,
    next_log_pi: Tensor<3>,
    alpha: f64,
    discount: Tensor<3>,
) -> Tensor<3> {
    let min_q = twin_min(next_q);
    let soft_v = min_q - next_log_pi.mul_scalar(alpha);
    let not_done = terminated.neg().add_scalar(1.0);
    rewards + not_done * soft_v * discount
}

/// Numerically stable `log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))`.
fn log_one_minus_tanh_sq(u: Tensor<3>) -> Tensor<3> {
    let x = u.clone().mul_scalar(-2.0);
    // softplus(x) = max(x, 0) + log1p(exp(-|x|)), finite for every x.
    let softplus = x.clone().clamp_min(0.0) + x.abs().neg().exp().log1p();
    (u.neg().add_scalar(std::f64::consts::LN_2) - softplus).mul_scalar(2.0)
}

/// The smaller of the twin critics' values, `[1, B, 1]` from their `[2, B, 1]`.
fn twin_min(q: Tensor<3>) -> Tensor<3> {
    q.clone().narrow(0, 0, 1).min_pair(q.narrow(0, 1, 1))
}

/// The action box's point for pre-squash values `u`: `tanh(u) * scale + bias` (the
/// deterministic action when `u` is the policy's mean).
fn squash(u: Tensor<3>, scale: &Tensor<3>, bias: &Tensor<3>) -> Tensor<3> {
    u.tanh() * scale.clone() + bias.clone()
}

/// The squashed Gaussian policy's actions and log-probabilities.
///
/// `mean` and `log_std` (already clamped) are `[1, B, A]`, `noise` standard normals of the same
/// shape; the action is `tanh(mean + std * noise) * scale + bias` and the log-probability is
/// the Gaussian's minus `sum log |d action / d u|` (change of variables), `[1, B, 1]`.
pub fn squashed_sample(
    mean: Tensor<3>,
    log_std: Tensor<3>,
    noise: Tensor<3>,
    scale: &Tensor<3>,
    bias: &Tensor<3>,
    log_scale_sum: f64,
) -> (Tensor<3>, Tensor<3>) {
    let u = mean + log_std.clone().exp() * noise.clone();
    let action = squash(u.clone(), scale, bias);
    let gauss = noise.square().mul_scalar(-0.5) - log_std;
    let log_pi = (gauss - log_one_minus_tanh_sq(u)).sum_dim(2);
    let a = action.dims()[2] as f64;
    let log_pi = log_pi.sub_scalar(a * HALF_LOG_2PI + log_scale_sum);
    (action, log_pi)
}

/// Everything a SAC agent learns, with its optimiser states.
#[derive(Clone, Debug)]
pub struct Sac {
    device: Device,
    obs_dim: usize,
    act_dim: usize,
    scale: Tensor<3>,
    bias: Tensor<3>,
    scale_host: Vec<f32>,
    bias_host: Vec<f32>,
    log_scale_sum: f64,
    /// Observation normalisation `(x - centre) * inv_half` per value; empty: none.
    obs_centre: Vec<f32>,
    obs_inv_half: Vec<f32>,
    /// The bounds they came from (for checkpoints).
    obs_bounds: (Vec<f32>, Vec<f32>),
    actor: EnsembleMlp,
    critic: EnsembleMlp,
    critic_target: EnsembleMlp,
    actor_opt: Adam,
    critic_opt: Adam,
    log_alpha: f64,
    alpha_adam: ScalarAdam,
    target_entropy: f64,
    cfg: SacConfig,
    updates: u64,
    /// The host update's buffers; `Some` where updates run in host kernels (flex).
    host_work: Option<host::HostWork>,
}

/// Adam on one scalar (the log-temperature), with the same formula as [`Adam`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScalarAdam {
    /// First moment.
    pub m: f64,
    /// Second moment.
    pub v: f64,
    /// Steps taken.
    pub t: u64,
}

impl ScalarAdam {
    /// The change of the parameter for gradient `g` at learning rate `lr`.
    pub fn delta(&mut self, g: f64, lr: f64) -> f64 {
        self.t += 1;
        self.m = 0.9 * self.m + 0.1 * g;
        self.v = 0.999 * self.v + 0.001 * g * g;
        let b1 = 1.0 - 0.9f64.powi(self.t as i32);
        let b2 = 1.0 - 0.999f64.powi(self.t as i32);
        -(lr / b1) * self.m / (self.v.sqrt() / b2.sqrt() + 1e-8)
    }
}

/// The learnable state of a [`Sac`] as plain vectors, for checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacState {
    /// Actor parameters.
    pub actor: Vec<Vec<f32>>,
    /// Critic parameters (both critics, member-major).
    pub critic: Vec<Vec<f32>>,
    /// Target critic parameters.
    pub critic_target: Vec<Vec<f32>>,
    /// Actor optimiser.
    pub actor_opt: AdamState,
    /// Critic optimiser.
    pub critic_opt: AdamState,
    /// Log-temperature.
    pub log_alpha: f64,
    /// Temperature optimiser.
    pub alpha_adam: ScalarAdam,
    /// Updates taken.
    pub updates: u64,
}

impl Sac {
    /// A fresh agent for observations of `obs_dim` values and actions in `action_space`
    /// (bounded), its networks drawn from `rng`.
    pub fn new<R: rand::Rng>(
        cfg: &SacConfig,
        obs_dim: usize,
        action_space: &BoxSpace,
        device: &Device,
        rng: &mut R,
    ) -> Result<Self> {
        cfg.validate()?;
        let act_dim = action_space.dim();
        if obs_dim == 0 || act_dim == 0 {
            return Err(OrigamiError::invalid(format!(
                "SAC needs observations and actions of at least one value (got {obs_dim} and {act_dim})"
            )));
        }
        if !action_space.is_bounded() {
            return Err(OrigamiError::invalid(
                "SAC's tanh-squashed policy needs a bounded action space",
            ));
        }
        let scale_host: Vec<f32> = action_space
            .low()
            .iter()
            .zip(action_space.high())
            .map(|(l, h)| 0.5 * (h - l))
            .collect();
        if scale_host.iter().any(|&s| s <= 0.0 || !s.is_finite()) {
            return Err(OrigamiError::invalid(
                "SAC needs an action space of positive finite width in every dimension",
            ));
        }
        let bias_host: Vec<f32> = action_space
            .low()
            .iter()
            .zip(action_space.high())
            .map(|(l, h)| 0.5 * (h + l))
            .collect();
        let row =
            |v: &[f32]| Tensor::from_data(TensorData::new(v.to_vec(), [1, 1, act_dim]), device);
        let mut sizes = vec![obs_dim];
        sizes.extend(&cfg.hidden);
        sizes.push(2 * act_dim);
        let actor = EnsembleMlp::new(&sizes, 1, rng, device)?;
        let mut csizes = vec![obs_dim + act_dim];
        csizes.extend(&cfg.hidden);
        csizes.push(1);
        let critic = EnsembleMlp::new(&csizes, 2, rng, device)?;
        Ok(Self {
            device: device.clone(),
            obs_dim,
            act_dim,
            scale: row(&scale_host),
            bias: row(&bias_host),
            log_scale_sum: scale_host.iter().map(|s| f64::from(*s).ln()).sum(),
            scale_host,
            bias_host,
            obs_centre: Vec::new(),
            obs_inv_half: Vec::new(),
            obs_bounds: (Vec::new(), Vec::new()),
            actor_opt: Adam::new(&actor.params, cfg.policy_lr),
            critic_opt: Adam::new(&critic.params, cfg.q_lr),
            critic_target: critic.clone(),
            actor,
            critic,
            log_alpha: cfg.alpha.ln(),
            alpha_adam: ScalarAdam::default(),
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f64)),
            cfg: cfg.clone(),
            updates: 0,
            host_work: (*device == Device::flex()).then(host::HostWork::default),
        })
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The current temperature.
    pub fn alpha(&self) -> f64 {
        self.log_alpha.exp()
    }

    /// The target entropy of the temperature loss.
    pub fn target_entropy(&self) -> f64 {
        self.target_entropy
    }

    /// Updates taken so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The device the networks live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Normalises observations by the bounds `low`, `high` of their space from now on, when
    /// the config's `normalize_obs` is on (values whose bounds are not finite, or equal,
    /// pass unchanged); part of the policy, so a checkpoint's meta keeps the bounds.
    pub fn set_obs_bounds(&mut self, low: &[f32], high: &[f32]) -> Result<()> {
        if low.len() != self.obs_dim || high.len() != self.obs_dim {
            return Err(OrigamiError::invalid(format!(
                "SAC: observation bounds of {} and {} values for observations of {}",
                low.len(),
                high.len(),
                self.obs_dim
            )));
        }
        if !self.cfg.normalize_obs {
            self.clear_obs_bounds();
            return Ok(());
        }
        self.obs_bounds = (low.to_vec(), high.to_vec());
        let usable = |l: f32, h: f32| l.is_finite() && h.is_finite() && h > l;
        self.obs_centre = low
            .iter()
            .zip(high)
            .map(|(&l, &h)| if usable(l, h) { 0.5 * (l + h) } else { 0.0 })
            .collect();
        self.obs_inv_half = low
            .iter()
            .zip(high)
            .map(|(&l, &h)| if usable(l, h) { 2.0 / (h - l) } else { 1.0 })
            .collect();
        Ok(())
    }

    /// Stops normalising observations.
    pub fn clear_obs_bounds(&mut self) {
        self.obs_centre.clear();
        self.obs_inv_half.clear();
        self.obs_bounds = (Vec::new(), Vec::new());
    }

    /// The observation bounds in use (both empty: no normalisation).
    pub fn obs_bounds(&self) -> (&[f32], &[f32]) {
        (&self.obs_bounds.0, &self.obs_bounds.1)
    }

    /// `rows` observations as the networks' input (normalised when bounds are set).
    fn obs_tensor(&self, data: &[f32], rows: usize) -> Tensor<3> {
        let mut x = Vec::with_capacity(data.len());
        self.normalise_into(data, &mut x);
        Tensor::from_data(TensorData::new(x, [1, rows, self.obs_dim]), &self.device)
    }

    fn tensor(&self, data: &[f32], rows: usize, cols: usize) -> Tensor<3> {
        Tensor::from_data(
            TensorData::new(data.to_vec(), [1, rows, cols]),
            &self.device,
        )
    }

    /// Mean and clamped log-std of the actor for `obs` (`[1, B, O]`), run with `params`.
    fn actor_head(&self, params: &[Tensor<3>], obs: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let out = EnsembleMlp::forward_with(params, obs);
        let a = self.act_dim;
        let mean = out.clone().narrow(2, 0, a);
        let log_std = out
            .narrow(2, a, a)
            .clamp(self.cfg.log_std_min, self.cfg.log_std_max);
        (mean, log_std)
    }

    /// Actions for `rows` observations: sampled with `noise` (`rows x act_dim` standard
    /// normals), or the deterministic `tanh(mean)` when `noise` is None.
    pub fn act(&self, obs: &[f32], rows: usize, noise: Option<&[f32]>) -> Result<Vec<f32>> {
        self.check_rows(obs, rows, self.obs_dim, "observation")?;
        let x = self.obs_tensor(obs, rows);
        let (mean, log_std) = self.actor_head(&self.actor.params, x);
        let action = match noise {
            Some(n) => {
                self.check_rows(n, rows, self.act_dim, "noise")?;
                let noise = self.tensor(n, rows, self.act_dim);
                squashed_sample(mean, log_std, noise, &self.scale, &self.bias, 0.0).0
            }
            None => squash(mean, &self.scale, &self.bias),
        };
        let mut out = tensor_to_vec(&action)?;
        // tanh can reach +-1 in f32, so clamp what scale and bias make of it into the box.
        for (i, v) in out.iter_mut().enumerate() {
            let d = i % self.act_dim;
            let (lo, hi) = (
                self.bias_host[d] - self.scale_host[d],
                self.bias_host[d] + self.scale_host[d],
            );
            *v = v.clamp(lo, hi);
        }
        Ok(out)
    }

    fn check_rows(&self, v: &[f32], rows: usize, cols: usize, what: &str) -> Result<()> {
        if v.len() != rows * cols || rows == 0 {
            return Err(OrigamiError::invalid(format!(
                "SAC: expected {rows} x {cols} {what} values, got {}",
                v.len()
            )));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(OrigamiError::invalid(format!(
                "SAC: {what} values must be finite"
            )));
        }
        Ok(())
    }

    /// The Q-filtered cloning term of the batch's roll-in rows (`SacConfig::guide_bc_weight`):
    /// `w * sum_i m_i |mu_i - a_i|^2 / (act_dim * sum_i m_i)`, mu the policy's deterministic
    /// action, a the expert's, m_i = 1 for a roll-in row whose expert action the updated
    /// critics' minimum values above mu (no gradient through the filter). None when off or
    /// no row is kept.
    fn guided_bc(
        &self,
        batch: &Batch,
        obs: &Tensor<3>,
        mean: &Tensor<3>,
        scale: &Tensor<3>,
        bias: &Tensor<3>,
    ) -> Result<Option<Tensor<1>>> {
        let w = self.cfg.guide_bc_weight;
        if w <= 0.0 || !batch.guided.iter().any(|&g| g > 0.0) {
            return Ok(None);
        }
        let (n, a_dim) = (batch.len, self.act_dim);
        let det = squash(mean.clone(), scale, bias);
        let obs = obs.clone().inner();
        let expert = self.tensor(&batch.actions, n, a_dim);
        let min_q = |act: Tensor<3>| -> Result<Vec<f32>> {
            let q = self.critic.forward(Tensor::cat(vec![obs.clone(), act], 2));
            tensor_to_vec(&twin_min(q))
        };
        let (q_expert, q_policy) = (min_q(expert.clone())?, min_q(det.clone().inner())?);
        let keep: Vec<f32> = (0..n)
            .map(|i| f32::from(u8::from(batch.guided[i] > 0.0 && q_expert[i] > q_policy[i])))
            .collect();
        let kept: f32 = keep.iter().sum();
        if kept == 0.0 {
            return Ok(None);
        }
        let mask: Vec<f32> = keep
            .iter()
            .flat_map(|&k| std::iter::repeat_n(k, a_dim))
            .collect();
        let mask = self.tensor(&mask, n, a_dim).autodiff();
        let sq = (det - expert.autodiff()).square() * mask;
        Ok(Some(
            sq.sum().mul_scalar(w / (f64::from(kept) * a_dim as f64)),
        ))
    }

    fn check_batch(&self, b: &Batch, noise: &[f32]) -> Result<()> {
        let n = b.len;
        self.check_rows(&b.obs, n, self.obs_dim, "batch observation")?;
        self.check_rows(&b.next_obs, n, self.obs_dim, "batch next-observation")?;
        self.check_rows(&b.actions, n, self.act_dim, "batch action")?;
        self.check_rows(&b.rewards, n, 1, "batch reward")?;
        self.check_rows(&b.terminated, n, 1, "batch terminated")?;
        if !b.guided.is_empty() {
            self.check_rows(&b.guided, n, 1, "batch guided flag")?;
        }
        if b.demo_rows > 0 {
            let k = b.demo_rows.min(n);
            if b.labels.len() < k * self.act_dim {
                return Err(OrigamiError::invalid(format!(
                    "batch labels: {} values for {k} demonstration rows of {} actions",
                    b.labels.len(),
                    self.act_dim
                )));
            }
        }
        if !b.horizons.is_empty() {
            self.check_rows(&b.horizons, n, 1, "batch horizon")?;
            if let Some(h) = b.horizons.iter().find(|&&h| h < 1.0) {
                return Err(OrigamiError::invalid(format!(
                    "batch horizon {h}: a row spans at least one environment step"
                )));
            }
        }
        self.check_rows(noise, 2 * n, self.act_dim, "update noise")
    }

    /// Soft TD targets `[1, B, 1]` for `batch`, the next actions drawn with `noise`
    /// (`B x act_dim` standard normals).
    pub fn critic_target(&self, batch: &Batch, noise: &[f32]) -> Result<Vec<f32>> {
        self.check_rows(noise, batch.len, self.act_dim, "target noise")?;
        tensor_to_vec(&self.target_tensor(batch, noise, self.alpha()))
    }

    fn target_tensor(&self, b: &Batch, noise: &[f32], alpha: f64) -> Tensor<3> {
        let n = b.len;
        let next_obs = self.obs_tensor(&b.next_obs, n);
        let (mean, log_std) = self.actor_head(&self.actor.params, next_obs.clone());
        let noise = self.tensor(noise, n, self.act_dim);
        let (next_a, next_log_pi) = squashed_sample(
            mean,
            log_std,
            noise,
            &self.scale,
            &self.bias,
            self.log_scale_sum,
        );
        let next_q = self
            .critic_target
            .forward(Tensor::cat(vec![next_obs, next_a], 2));
        soft_td_target(
            self.tensor(&b.rewards, n, 1),
            self.tensor(&b.terminated, n, 1),
            next_q,
            next_log_pi,
            alpha,
            self.tensor(&self.discounts(b), n, 1),
        )
    }

    /// `gamma^m` for each row spanning m environment steps (`gamma` where the batch has no
    /// horizons).
    fn discounts(&self, b: &Batch) -> Vec<f32> {
        let gamma = self.cfg.gamma;
        if b.horizons.is_empty() {
            return vec![gamma as f32; b.len];
        }
        b.horizons
            .iter()
            .map(|&m| gamma.powf(f64::from(m)) as f32)
            .collect()
    }

    /// Runs updates in host kernels (`on`, the default on flex) or in Burn's autodiff form,
    /// the reference the host kernels are tested against; host kernels need the flex device.
    pub(crate) fn set_host_update(&mut self, on: bool) -> Result<()> {
        if on && self.device != Device::flex() {
            return Err(OrigamiError::invalid(
                "SAC: host-kernel updates need the flex CPU device",
            ));
        }
        self.host_work = on.then(host::HostWork::default);
        Ok(())
    }

    /// One full SAC update (critics, actor, temperature, targets) on `batch`, with `noise`
    /// (`2 x B x act_dim` standard normals, see [`UpdateNoise`]).
    pub fn update(&mut self, batch: &Batch, noise: &[f32]) -> Result<UpdateStats> {
        self.check_batch(batch, noise)?;
        let alpha = self.alpha();
        let polyak = (self.updates + 1).is_multiple_of(self.cfg.target_network_frequency);
        let out = if self.host_update_enabled() {
            self.update_host(batch, noise, alpha, polyak)?
        } else {
            self.update_burn(batch, noise, alpha, polyak)?
        };
        let (qf, actor_loss, mean_log_pi) = (
            out.qf,
            f64::from(out.actor_loss),
            f64::from(out.mean_log_pi),
        );
        let mut alpha_loss = 0.0;
        if self.cfg.autotune {
            let (l, g) = alpha_loss_and_grad(self.log_alpha, mean_log_pi, self.target_entropy);
            alpha_loss = l;
            self.log_alpha += self.alpha_adam.delta(g, self.cfg.alpha_lr);
        }

        self.updates += 1;
        let stats = UpdateStats {
            qf1_loss: f64::from(qf[0]),
            qf2_loss: f64::from(qf[1]),
            actor_loss,
            alpha,
            alpha_loss,
        };
        if [
            stats.qf1_loss,
            stats.qf2_loss,
            stats.actor_loss,
            self.log_alpha,
        ]
        .iter()
        .any(|v| !v.is_finite())
        {
            return Err(OrigamiError::Numerical(format!(
                "SAC update {} diverged (losses {stats:?}, log_alpha {})",
                self.updates, self.log_alpha
            )));
        }
        Ok(stats)
    }

    /// The critics, actor and target steps of one update in Burn's autodiff (the form GPU
    /// devices run; the shared start and end are in [`update`](Self::update)).
    fn update_burn(
        &mut self,
        batch: &Batch,
        noise: &[f32],
        alpha: f64,
        polyak: bool,
    ) -> Result<host::PassOut> {
        let n = batch.len;
        let half = n * self.act_dim;
        let y = self.target_tensor(batch, &noise[..half], alpha).autodiff();

        // Critics: both in one batched pass; gradients only for the critic weights.
        let obs = self.obs_tensor(&batch.obs, n).autodiff();
        let act = self.tensor(&batch.actions, n, self.act_dim).autodiff();
        let tracked = self.critic.tracked();
        let q = EnsembleMlp::forward_with(&tracked, Tensor::cat(vec![obs.clone(), act], 2));
        let sq = (q - y).square();
        let per_critic = sq.clone().sum_dim(1).div_scalar(n as f64);
        let loss = per_critic.clone().sum();
        let grads = loss.backward();
        let critic_grads = grad_list(&tracked, &grads)?;
        self.critic_opt
            .step(&mut self.critic.params, critic_grads)?;
        let qf = tensor_to_vec(&per_critic)?;

        // Actor: the updated critics enter as constants.
        let tracked = self.actor.tracked();
        let (mean, log_std) = self.actor_head(&tracked, obs.clone());
        let (scale, bias) = (self.scale.clone().autodiff(), self.bias.clone().autodiff());
        let bc = (self.cfg.bc_weight > 0.0 && batch.demo_rows > 0).then(|| {
            // Behaviour cloning of the demonstration rows: the squared distance of the
            // policy's deterministic action from the expert's, per row and axis.
            let k = batch.demo_rows.min(n);
            let det = squash(mean.clone().narrow(1, 0, k), &scale, &bias);
            let demo = self
                .tensor(&batch.labels[..k * self.act_dim], k, self.act_dim)
                .autodiff();
            (det - demo).square().mean().mul_scalar(self.cfg.bc_weight)
        });
        let guided_bc = self.guided_bc(batch, &obs, &mean, &scale, &bias)?;
        let noise = self.tensor(&noise[half..], n, self.act_dim).autodiff();
        let (a, log_pi) = squashed_sample(mean, log_std, noise, &scale, &bias, self.log_scale_sum);
        let consts: Vec<Tensor<3>> = self
            .critic
            .params
            .iter()
            .map(|p| p.clone().autodiff())
            .collect();
        let q = EnsembleMlp::forward_with(&consts, Tensor::cat(vec![obs, a], 2));
        let min_q = twin_min(q);
        let mut actor_loss = (log_pi.clone().mul_scalar(alpha) - min_q).mean();
        if let Some(bc) = bc {
            actor_loss = actor_loss + bc;
        }
        if let Some(bc) = guided_bc {
            actor_loss = actor_loss + bc;
        }
        let grads = actor_loss.backward();
        let actor_grads = grad_list(&tracked, &grads)?;
        self.actor_opt.step(&mut self.actor.params, actor_grads)?;
        let actor_loss = tensor_to_vec(&actor_loss.inner())?[0];
        let mean_log_pi = tensor_to_vec(&log_pi.inner().mean())?[0];
        if polyak {
            self.critic_target.polyak_from(&self.critic, self.cfg.tau);
        }
        Ok(host::PassOut {
            qf: [qf[0], qf[1]],
            actor_loss,
            mean_log_pi,
        })
    }

    /// The learnable state, for checkpoints.
    pub fn state(&self) -> Result<SacState> {
        Ok(SacState {
            actor: self.actor.to_vecs()?,
            critic: self.critic.to_vecs()?,
            critic_target: self.critic_target.to_vecs()?,
            actor_opt: self.actor_opt.state()?,
            critic_opt: self.critic_opt.state()?,
            log_alpha: self.log_alpha,
            alpha_adam: self.alpha_adam,
            updates: self.updates,
        })
    }

    /// Restores a state written by [`state`](Self::state) for an agent of the same shapes.
    pub fn load_state(&mut self, s: &SacState) -> Result<()> {
        let dev = self.device.clone();
        let mut next = self.clone();
        next.actor.load_vecs(&s.actor, &dev)?;
        next.critic.load_vecs(&s.critic, &dev)?;
        next.critic_target.load_vecs(&s.critic_target, &dev)?;
        next.actor_opt.load_state(&s.actor_opt, &dev)?;
        next.critic_opt.load_state(&s.critic_opt, &dev)?;
        if !s.log_alpha.is_finite() {
            return Err(OrigamiError::invalid("SAC state: log_alpha is not finite"));
        }
        next.log_alpha = s.log_alpha;
        next.alpha_adam = s.alpha_adam;
        next.updates = s.updates;
        *self = next;
        Ok(())
    }
}

/// The gradients of `tracked` (plain tensors), in order; a missing one is a bug in the graph.
fn grad_list(tracked: &[Tensor<3>], grads: &burn::tensor::Gradients) -> Result<Vec<Tensor<3>>> {
    tracked
        .iter()
        .enumerate()
        .map(|(i, p)| {
            p.grad(grads).map(|g| g.inner()).ok_or_else(|| {
                OrigamiError::Numerical(format!("SAC: no gradient for parameter tensor {i}"))
            })
        })
        .collect()
}

#[path = "sac_host.rs"]
mod host;

#[cfg(test)]
#[path = "sac_tests.rs"]
mod tests;
