//! Experience collection from several environments stepped together, with seeded auto-reset
//! that a checkpoint can restore exactly.
//!
//! Why not `SyncVecEnv`: its auto-reset continues each environment's own random stream
//! (`reset(None)`), a state the `Env` trait cannot save, so a resumed run could not continue
//! the same episodes. Here every episode is reset with a seed derived from the run's seed, the
//! environment's index and the episode's number, and a checkpoint keeps the actions of the
//! episodes in progress: restoring resets each environment with its episode's seed and replays
//! those actions (the `Env` contract: same seed and actions, same episode).

use crate::replay::ReplayBuffer;
use origami_core::env::{Env, Observation};
use origami_core::error::{OrigamiError, Result};

/// SplitMix64's finaliser: a bijective mix, so distinct inputs give distinct seeds.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The reset seed of episode `k` of environment `i` in a run seeded `base`.
pub fn episode_seed(base: u64, i: usize, k: u64) -> u64 {
    splitmix64(splitmix64(splitmix64(base) ^ i as u64) ^ k)
}

/// One finished episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Finished {
    /// Undiscounted return.
    pub episode_return: f64,
    /// Steps.
    pub length: usize,
    /// The task reported success at some step of the episode.
    pub success: bool,
}

/// What a checkpoint needs to put the collector back where it was.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectorState {
    /// Episodes started per environment (the current one included).
    pub episodes_started: Vec<u64>,
    /// Actions of each environment's current episode, flat.
    pub episode_actions: Vec<Vec<f32>>,
    /// Return so far of each current episode.
    pub returns: Vec<f64>,
    /// Success seen so far in each current episode.
    pub successes: Vec<bool>,
    /// Current observations, flat, to check the replay against.
    pub obs: Vec<f32>,
}

/// Steps `envs` in lockstep and writes every transition to a replay buffer.
pub struct Collector<E> {
    envs: Vec<E>,
    obs_dim: usize,
    act_dim: usize,
    base_seed: u64,
    obs: Vec<f32>,
    scratch: Vec<f32>,
    state: CollectorState,
}

fn flat(obs: &Observation, dim: usize, out: &mut Vec<f32>) -> Result<()> {
    let before = out.len();
    obs.flatten_into(out)?;
    if out.len() - before != dim {
        return Err(OrigamiError::Env(format!(
            "observation of {} values where the space has {dim}",
            out.len() - before
        )));
    }
    Ok(())
}

impl<E: Env> Collector<E> {
    /// Wraps `envs` (at least one, all with the same spaces) and starts their first episodes.
    pub fn new(mut envs: Vec<E>, base_seed: u64) -> Result<Self> {
        let first = envs
            .first()
            .ok_or_else(|| OrigamiError::invalid("collector of no environments"))?;
        let obs_dim = first.observation_space().flat_dim().ok_or_else(|| {
            OrigamiError::invalid("SAC's MLP needs vector observations (the space holds an image)")
        })?;
        let act_dim = first.action_space().dim();
        if let Some(i) = envs.iter().position(|e| {
            e.observation_space() != first.observation_space()
                || e.action_space() != first.action_space()
        }) {
            return Err(OrigamiError::invalid(format!(
                "environment {i} has other spaces than environment 0"
            )));
        }
        let n = envs.len();
        let mut obs = Vec::with_capacity(n * obs_dim);
        for (i, env) in envs.iter_mut().enumerate() {
            let (o, _) = env.reset(Some(episode_seed(base_seed, i, 0)))?;
            flat(&o, obs_dim, &mut obs)?;
        }
        Ok(Self {
            envs,
            obs_dim,
            act_dim,
            base_seed,
            obs,
            scratch: Vec::with_capacity(obs_dim),
            state: CollectorState {
                episodes_started: vec![1; n],
                episode_actions: vec![Vec::new(); n],
                returns: vec![0.0; n],
                successes: vec![false; n],
                obs: Vec::new(),
            },
        })
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The current observations, `num_envs x obs_dim`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// The first environment, for its spaces.
    pub fn env(&self) -> &E {
        &self.envs[0]
    }

    /// Every environment, in order (what a demonstrator reads its state from).
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// Steps taken so far in environment `i`'s current episode (0 right after a reset).
    pub fn episode_len(&self, i: usize) -> usize {
        self.state.episode_actions[i].len() / self.act_dim.max(1)
    }

    /// Steps every environment with its row of `actions`, stores the transitions (truncation
    /// bootstraps: only `terminated` is stored as terminal) and resets finished episodes.
    pub fn step(&mut self, actions: &[f32], replay: &mut ReplayBuffer) -> Result<Vec<Finished>> {
        self.step_labelled(actions, None, replay)
    }

    /// [`Self::step`], storing `labels` (the expert's actions, one row per environment) with
    /// the transitions when given (see [`ReplayBuffer::push_labelled`]).
    pub fn step_labelled(
        &mut self,
        actions: &[f32],
        labels: Option<&[f32]>,
        replay: &mut ReplayBuffer,
    ) -> Result<Vec<Finished>> {
        let (o, a) = (self.obs_dim, self.act_dim);
        let n = self.envs.len() * a;
        if actions.len() != n || labels.is_some_and(|l| l.len() != n) {
            return Err(OrigamiError::invalid(format!(
                "collector: expected {n} action (and label) values, got {} ({})",
                actions.len(),
                labels.map_or(0, <[f32]>::len)
            )));
        }
        let mut finished = Vec::new();
        for i in 0..self.envs.len() {
            let act = &actions[i * a..(i + 1) * a];
            let step = self.envs[i].step(act)?;
            self.scratch.clear();
            flat(&step.obs, o, &mut self.scratch)?;
            // A physics blow-up ends the episode as truncated; its transition says nothing
            // about the task, so it is left out of the buffer rather than ending the run.
            if !step.info.blow_up {
                replay.push_labelled(
                    &self.obs[i * o..(i + 1) * o],
                    act,
                    labels.map(|l| &l[i * a..(i + 1) * a]),
                    step.reward as f32,
                    &self.scratch,
                    step.terminated,
                )?;
            }
            let st = &mut self.state;
            st.returns[i] += step.reward;
            st.successes[i] |= step.info.success;
            st.episode_actions[i].extend_from_slice(act);
            if step.done() {
                finished.push(Finished {
                    episode_return: st.returns[i],
                    length: st.episode_actions[i].len() / a.max(1),
                    success: st.successes[i],
                });
                let k = st.episodes_started[i];
                st.episodes_started[i] += 1;
                st.returns[i] = 0.0;
                st.successes[i] = false;
                st.episode_actions[i].clear();
                let (next, _) = self.envs[i].reset(Some(episode_seed(self.base_seed, i, k)))?;
                self.scratch.clear();
                flat(&next, o, &mut self.scratch)?;
            }
            self.obs[i * o..(i + 1) * o].copy_from_slice(&self.scratch);
        }
        Ok(finished)
    }

    /// The state a checkpoint stores.
    pub fn state(&self) -> CollectorState {
        CollectorState {
            obs: self.obs.clone(),
            ..self.state.clone()
        }
    }

    /// Puts every environment back into the episode `state` describes by resetting it with the
    /// episode's seed and replaying its actions; fails when the observations then differ (an
    /// environment that is not deterministic under seed and actions cannot be resumed exactly).
    pub fn restore(&mut self, state: CollectorState) -> Result<()> {
        let n = self.envs.len();
        let (o, a) = (self.obs_dim, self.act_dim);
        if [
            state.episodes_started.len(),
            state.episode_actions.len(),
            state.returns.len(),
            state.successes.len(),
        ]
        .iter()
        .any(|&l| l != n)
            || state.obs.len() != n * o
        {
            return Err(OrigamiError::invalid(format!(
                "checkpoint holds the state of another number of environments (expected {n})"
            )));
        }
        let mut obs = Vec::with_capacity(n * o);
        for i in 0..n {
            let k = state.episodes_started[i].checked_sub(1).ok_or_else(|| {
                OrigamiError::invalid("checkpoint: an environment with no episode started")
            })?;
            let (mut cur, _) = self.envs[i].reset(Some(episode_seed(self.base_seed, i, k)))?;
            for act in state.episode_actions[i].chunks(a.max(1)) {
                let s = self.envs[i].step(act)?;
                if s.done() {
                    return Err(OrigamiError::Env(format!(
                        "environment {i} ended its episode while replaying the checkpoint's actions: it is not deterministic under seed and actions"
                    )));
                }
                cur = s.obs;
            }
            flat(&cur, o, &mut obs)?;
        }
        if obs != state.obs {
            return Err(OrigamiError::Env(
                "replaying the checkpoint's actions gave other observations: the environment is not deterministic under seed and actions, so the run cannot be resumed exactly".into(),
            ));
        }
        self.obs = obs;
        self.state = CollectorState {
            obs: Vec::new(),
            ..state
        };
        Ok(())
    }
}
