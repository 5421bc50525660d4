//! Vectorised environments: several copies stepped together, reset automatically.

use super::api::{Env, Step};
use super::info::Info;
use super::observation::Observation;
use super::space::{BoxSpace, Space};
use super::strip_invalid;
use crate::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};

/// Return and length of one finished episode, what training loops log as
/// `charts/episodic_return` and `charts/episodic_length`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Undiscounted sum of the episode's rewards.
    pub episode_return: f64,
    /// Number of steps in the episode.
    pub length: usize,
}

/// One sub-environment's share of a [`VecStep`].
#[derive(Clone, Debug, PartialEq)]
pub struct EnvStep {
    /// The observation to act on next: when the episode just ended, the first observation of
    /// the new episode, not the one the action led to.
    pub obs: Observation,
    /// The reward for the transition.
    pub reward: f64,
    /// The episode reached a terminal state of the task.
    pub terminated: bool,
    /// The episode was cut short (time limit).
    pub truncated: bool,
    /// The step's info, or the new episode's reset info when the episode just ended.
    pub info: Info,
    /// When the episode just ended, the observation the action led to.
    pub final_observation: Option<Observation>,
    /// When the episode just ended, the info of its last step.
    pub final_info: Option<Info>,
    /// When the episode just ended, its return and length.
    pub episode: Option<EpisodeStats>,
}

impl EnvStep {
    /// True when this step ended an episode.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    /// The observation the action led to, what a replay buffer stores as `next_obs`: the final
    /// observation when the episode ended, so truncated episodes bootstrap from the right state.
    pub fn next_obs(&self) -> &Observation {
        self.final_observation.as_ref().unwrap_or(&self.obs)
    }
}

/// The result of one [`VecEnv::step`], one entry per sub-environment in order.
#[derive(Clone, Debug, PartialEq)]
pub struct VecStep {
    /// Per-environment results; `envs[i]` belongs to sub-environment `i`.
    pub envs: Vec<EnvStep>,
}

impl VecStep {
    /// Observations to act on next, flattened row-major `[num_envs, flat_dim]`.
    pub fn flat_obs(&self) -> Result<Vec<f32>> {
        Observation::flatten_batch(self.envs.iter().map(|e| &e.obs))
    }

    /// Observations the actions led to (see [`EnvStep::next_obs`]), flattened row-major.
    pub fn flat_next_obs(&self) -> Result<Vec<f32>> {
        Observation::flatten_batch(self.envs.iter().map(EnvStep::next_obs))
    }

    /// Statistics of the episodes that ended on this step.
    pub fn finished_episodes(&self) -> impl Iterator<Item = &EpisodeStats> {
        self.envs.iter().filter_map(|e| e.episode.as_ref())
    }
}

/// The result of one [`VecEnv::reset`], one entry per sub-environment in order.
#[derive(Clone, Debug, PartialEq)]
pub struct VecReset {
    /// First observations.
    pub obs: Vec<Observation>,
    /// Reset infos.
    pub infos: Vec<Info>,
}

impl VecReset {
    /// First observations flattened row-major `[num_envs, flat_dim]`.
    pub fn flat_obs(&self) -> Result<Vec<f32>> {
        Observation::flatten_batch(&self.obs)
    }
}

/// Several copies of one environment stepped together with auto-reset (Gymnasium's
/// "same-step" mode): an episode that ends is reset inside the same `step`, its last
/// observation and info handed back as `final_observation` and `final_info`.
pub trait VecEnv {
    /// Number of sub-environments.
    fn num_envs(&self) -> usize;

    /// The observation space of one sub-environment.
    fn observation_space(&self) -> &Space;

    /// The action space of one sub-environment.
    fn action_space(&self) -> &BoxSpace;

    /// Resets every sub-environment; with `Some(seed)`, sub-environment `i` gets `seed + i`
    /// (wrapping), with `None` each continues its own stream, and a first reset with `None`
    /// is one with `Some(0)` ([`vec_reset_seed`]).
    fn reset(&mut self, seed: Option<u64>) -> Result<VecReset>;

    /// Steps every sub-environment; `actions` is `num_envs x action_dim`, row-major.
    fn step(&mut self, actions: &[f32]) -> Result<VecStep>;
}

/// The seed a vector env's `reset` hands on, copy i getting it plus i: `seed`, or 0 at a first
/// reset without one. Every copy starts from `env_rng(0)` until seeded, so a first
/// `reset(None)` would give all of them the same episodes; this one gives them the streams of
/// seeds 0, 1, 2, ... (deterministic, where Gymnasium draws from OS entropy).
pub fn vec_reset_seed(seed: Option<u64>, reset_before: bool) -> Option<u64> {
    seed.or((!reset_before).then_some(0))
}

/// Checks a `n x action_dim` batch of actions against `space` before any environment steps,
/// so a bad action leaves every environment untouched and the batch usable; `running` is
/// false before the first reset and after a failed step, which a vector env refuses to step
/// on from. The shared check of every [`VecEnv`].
pub fn check_batch_actions(
    running: bool,
    space: &BoxSpace,
    n: usize,
    actions: &[f32],
) -> Result<()> {
    if !running {
        return Err(OrigamiError::Env(
            "vector env: step called before reset (or after a failed step)".into(),
        ));
    }
    let dim = space.dim();
    if actions.len() != n * dim {
        return Err(OrigamiError::invalid(format!(
            "vector env: expected {n} x {dim} = {} action values, got {}",
            n * dim,
            actions.len()
        )));
    }
    for (i, row) in actions.chunks(dim.max(1)).enumerate().take(n) {
        space.check_action(row).map_err(|e| {
            OrigamiError::invalid(format!("vector env: env {i}: {}", strip_invalid(&e)))
        })?;
    }
    Ok(())
}

/// The auto-reset bookkeeping of a vector env: each copy's running return and length, and
/// the [`EnvStep`] a step makes (shared by [`SyncVecEnv`] and vector envs that take their
/// steps in phases, such as origami-sim's batched pixel env).
#[derive(Clone, Debug)]
pub struct EpisodeTally {
    returns: Vec<f64>,
    lengths: Vec<usize>,
}

impl EpisodeTally {
    /// For `n` copies, every episode just started.
    pub fn new(n: usize) -> Self {
        Self {
            returns: vec![0.0; n],
            lengths: vec![0; n],
        }
    }

    /// Every copy starts a new episode.
    pub fn reset(&mut self) {
        self.returns.fill(0.0);
        self.lengths.fill(0);
    }

    /// Counts copy `i`'s step; a step that does not end the episode is its [`EnvStep`].
    /// Otherwise the step comes back, with the episode's statistics, for the caller to reset
    /// the copy and hand the new episode's first observation to [`Self::ended`].
    pub fn record(&mut self, i: usize, step: Step) -> Recorded {
        self.returns[i] += step.reward;
        self.lengths[i] += 1;
        if !step.done() {
            return Recorded::Continues(Box::new(EnvStep {
                obs: step.obs,
                reward: step.reward,
                terminated: step.terminated,
                truncated: step.truncated,
                info: step.info,
                final_observation: None,
                final_info: None,
                episode: None,
            }));
        }
        let episode = EpisodeStats {
            episode_return: self.returns[i],
            length: self.lengths[i],
        };
        self.returns[i] = 0.0;
        self.lengths[i] = 0;
        Recorded::Ended(Box::new(step), episode)
    }

    /// The [`EnvStep`] of a step that ended an episode, after the copy's reset gave `obs`
    /// and `info`.
    pub fn ended(step: Step, episode: EpisodeStats, obs: Observation, info: Info) -> EnvStep {
        EnvStep {
            obs,
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
            info,
            final_observation: Some(step.obs),
            final_info: Some(step.info),
            episode: Some(episode),
        }
    }
}

/// What [`EpisodeTally::record`] made of a step.
#[derive(Debug)]
pub enum Recorded {
    /// The episode goes on: the step as the vector env hands it back.
    Continues(Box<EnvStep>),
    /// The episode ended: the step and the episode's statistics; the copy needs a reset.
    Ended(Box<Step>, EpisodeStats),
}

/// A [`VecEnv`] that steps its environments one after another on the calling thread.
#[derive(Clone, Debug)]
pub struct SyncVecEnv<E> {
    envs: Vec<E>,
    tally: EpisodeTally,
    running: bool,
    /// Whether `reset` has been called (see [`vec_reset_seed`]).
    reset_before: bool,
}

impl<E: Env> SyncVecEnv<E> {
    /// Vectorises `envs`; fails when there are none or their spaces differ, since one policy
    /// must fit all of them.
    pub fn new(envs: Vec<E>) -> Result<Self> {
        let first = envs
            .first()
            .ok_or_else(|| OrigamiError::invalid("vector env of no envs"))?;
        if let Some(i) = envs.iter().position(|e| {
            e.observation_space() != first.observation_space()
                || e.action_space() != first.action_space()
        }) {
            return Err(OrigamiError::invalid(format!(
                "vector env: env {i} has other spaces than env 0"
            )));
        }
        let n = envs.len();
        Ok(Self {
            envs,
            tally: EpisodeTally::new(n),
            running: false,
            reset_before: false,
        })
    }

    /// The sub-environments.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// The sub-environments, mutably; resetting one directly leaves episode statistics stale.
    pub fn envs_mut(&mut self) -> &mut [E] {
        &mut self.envs
    }

    /// Unwraps the sub-environments.
    pub fn into_inner(self) -> Vec<E> {
        self.envs
    }

    /// Steps sub-environment `i`, resetting it when its episode ends.
    fn step_one(&mut self, i: usize, action: &[f32]) -> Result<EnvStep> {
        let step = self.envs[i].step(action)?;
        match self.tally.record(i, step) {
            Recorded::Continues(s) => Ok(*s),
            Recorded::Ended(step, episode) => {
                let (obs, info) = self.envs[i].reset(None)?;
                Ok(EpisodeTally::ended(*step, episode, obs, info))
            }
        }
    }
}

impl<E: Env> VecEnv for SyncVecEnv<E> {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn observation_space(&self) -> &Space {
        self.envs[0].observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        self.envs[0].action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<VecReset> {
        self.running = false;
        let seed = vec_reset_seed(seed, self.reset_before);
        let mut out = VecReset {
            obs: Vec::new(),
            infos: Vec::new(),
        };
        for (i, env) in self.envs.iter_mut().enumerate() {
            let (obs, info) = env.reset(seed.map(|s| s.wrapping_add(i as u64)))?;
            out.obs.push(obs);
            out.infos.push(info);
        }
        self.tally.reset();
        self.reset_before = true;
        self.running = true;
        Ok(out)
    }

    /// Fails before the first reset, on a wrong `actions` length or a non-finite action (leaving
    /// every env as it was), or when a sub-environment fails; after that, some envs may have
    /// stepped and others not, so the vector env refuses to step again until `reset`.
    fn step(&mut self, actions: &[f32]) -> Result<VecStep> {
        let dim = self.action_space().dim();
        let n = self.envs.len();
        check_batch_actions(self.running, self.action_space(), n, actions)?;
        let mut envs = Vec::with_capacity(n);
        for i in 0..n {
            match self.step_one(i, &actions[i * dim..(i + 1) * dim]) {
                Ok(s) => envs.push(s),
                Err(e) => {
                    self.running = false;
                    return Err(e);
                }
            }
        }
        Ok(VecStep { envs })
    }
}

/// Control steps per second (all copies together) of `v` driven by uniform random actions
/// for `steps` batches after a reset with `seed` (resets inside count): the throughput figure
/// of `perf` and the vector-env benchmarks, measured the same way everywhere.
pub fn random_steps_per_s(v: &mut dyn VecEnv, steps: usize, seed: u64) -> Result<f64> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = (
        v.action_space().low().to_vec(),
        v.action_space().high().to_vec(),
    );
    let n = v.num_envs();
    v.reset(Some(seed))?;
    let mut a = vec![0.0f32; n * lo.len()];
    let t0 = std::time::Instant::now();
    for _ in 0..steps {
        for (k, x) in a.iter_mut().enumerate() {
            let d = k % lo.len();
            *x = rng.random_range(lo[d]..=hi[d]);
        }
        v.step(&a)?;
    }
    Ok((steps * n) as f64 / t0.elapsed().as_secs_f64())
}
