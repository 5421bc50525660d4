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
use origami_core::env::{Env, GoalRelabel, Observation, Step, relabel_observation};
use origami_core::error::{OrigamiError, Result};
use rand::{RngExt, SeedableRng};
use std::sync::Arc;

/// Mixed into an episode's seed for the generator that picks its hindsight goals, so that
/// they are a function of the episode alone (nothing for a checkpoint to keep).
const HINDSIGHT_SALT: u64 = 0x4845_525f_6675_7475;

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
    /// Steps of each current episode that the run's demonstrator acted (a roll-in prefix),
    /// so that a resume marks their hindsight copies as the run that never stopped does.
    pub guided_steps: Vec<usize>,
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
    hindsight: Option<Hindsight>,
    /// Steps each stored row spans (1: one-step rows, stored as they happen).
    n_step: usize,
    /// The discount n-step rows sum their rewards with.
    gamma: f64,
    /// Each environment's episode in progress, kept while rows are stored at episode end
    /// (hindsight copies, n-step rows); empty otherwise.
    episodes: Vec<EpisodeRows>,
}

/// Hindsight experience replay (Andrychowicz et al. 2017), the "future" strategy: when an
/// episode ends, each of its transitions is stored `k` more times, each asking for the state
/// reached at a step drawn uniformly from that transition's own to the episode's last (or
/// the part of it [`GoalRelabel::relabel_goal`] relabels), with
/// the reward the environment's [`GoalRelabel::compute_reward`] gives it plus whatever the
/// stored reward had beside the task's goal term (reward shaping).
struct Hindsight {
    k: usize,
    goal: Arc<dyn GoalRelabel>,
}

/// The transitions of one episode in progress, kept for the rows stored at its end.
#[derive(Clone, Debug, Default)]
struct EpisodeRows {
    obs: Vec<f32>,
    actions: Vec<f32>,
    next_obs: Vec<f32>,
    /// The environment's reward for each transition.
    rewards: Vec<f64>,
    /// The task's terminal flag of each transition.
    terminated: Vec<bool>,
    /// Hindsight only: the stored reward less the task's reward for the episode's own goal.
    rest: Vec<f64>,
    /// Hindsight only: each transition's discounted next potential of reward shaping
    /// ([`SHAPING_NEXT`](origami_core::env::SHAPING_NEXT), 0 without shaping).
    shaping_next: Vec<f64>,
    /// The goal-space state each transition reached, rows of `goal_dim`.
    achieved: Vec<f64>,
    /// The goal each transition was asked for, rows of `goal_dim`.
    desired: Vec<f64>,
    goal_dim: usize,
    /// Which transitions the run's demonstrator acted: their copies are marked too (the
    /// expert's action did lead to the later state asked for).
    guided: Vec<bool>,
}

/// The n-step row starting at step `t` of an episode of `len` steps: the `gamma`-discounted
/// sum of `reward(j)` over the steps `j = t..t + m`, where m is `n` or fewer when the episode
/// ends first or `reward(j)` says step j terminated; answers (sum, m, terminated).
fn n_step_window(
    t: usize,
    len: usize,
    n: usize,
    gamma: f64,
    mut reward: impl FnMut(usize) -> (f64, bool),
) -> (f64, usize, bool) {
    let (mut sum, mut discount) = (0.0, 1.0);
    for j in t..(t + n).min(len) {
        let (r, terminated) = reward(j);
        sum += discount * r;
        discount *= gamma;
        if terminated {
            return (sum, j + 1 - t, true);
        }
    }
    (sum, (t + n).min(len) - t, false)
}

impl EpisodeRows {
    /// Keeps one transition; `goal` is the relabeller when hindsight copies are made (the
    /// step's goal states are then kept too).
    fn remember(
        &mut self,
        obs: &[f32],
        action: &[f32],
        next_obs: &[f32],
        step: &Step,
        guided: bool,
        goal: Option<&dyn GoalRelabel>,
    ) -> Result<()> {
        // The goal states are checked before anything is kept, so a refused step leaves
        // the episode as it was.
        if let Some(relabel) = goal {
            let goal = step.info.goal.as_ref().ok_or_else(|| {
                OrigamiError::Env(
                    "hindsight relabelling: a step's info has no goal state (the environment offers relabelling but did not report one)".into(),
                )
            })?;
            if self.rest.is_empty() {
                self.goal_dim = goal.achieved.len();
            }
            if goal.achieved.len() != self.goal_dim || goal.desired.len() != self.goal_dim {
                return Err(OrigamiError::Env(format!(
                    "hindsight relabelling: goal states of {} / {} values where the episode began with {}",
                    goal.achieved.len(),
                    goal.desired.len(),
                    self.goal_dim
                )));
            }
            let (task, _) = relabel.compute_reward(&goal.achieved, &goal.desired);
            self.rest.push(step.reward - task);
            self.shaping_next.push(
                step.info
                    .extra(origami_core::env::SHAPING_NEXT)
                    .unwrap_or(0.0),
            );
            self.achieved.extend_from_slice(&goal.achieved);
            self.desired.extend_from_slice(&goal.desired);
        }
        self.obs.extend_from_slice(obs);
        self.actions.extend_from_slice(action);
        self.next_obs.extend_from_slice(next_obs);
        self.rewards.push(step.reward);
        self.terminated.push(step.terminated);
        self.guided.push(guided);
        Ok(())
    }

    /// Stores the episode's own transitions as rows of up to `n` steps each (see
    /// [`n_step_window`]).
    fn store_n_step(&self, n: usize, gamma: f64, replay: &mut ReplayBuffer) -> Result<()> {
        let len = self.rewards.len();
        let o = self.obs.len() / len.max(1);
        for t in 0..len {
            let window = n_step_window(t, len, n, gamma, |j| (self.rewards[j], self.terminated[j]));
            let last = t + window.1 - 1;
            let (obs, next) = (
                &self.obs[t * o..(t + 1) * o],
                &self.next_obs[last * o..(last + 1) * o],
            );
            self.store_row(t, obs, window, next, replay)?;
        }
        Ok(())
    }

    /// Stores transition `t`'s action as a row from `obs` to `next` with the (reward, steps,
    /// terminated) of its [`n_step_window`], marked guided where step t was.
    fn store_row(
        &self,
        t: usize,
        obs: &[f32],
        (reward, steps, terminated): (f64, usize, bool),
        next: &[f32],
        replay: &mut ReplayBuffer,
    ) -> Result<()> {
        let a = self.actions.len() / self.guided.len().max(1);
        let action = &self.actions[t * a..(t + 1) * a];
        replay.push(obs, action, reward as f32, next, terminated)?;
        replay.set_last_horizon(steps)?;
        if self.guided[t] {
            replay.mark_last_guided();
        }
        Ok(())
    }
}

impl Hindsight {
    /// Stores `k` relabelled copies of every transition of an episode, whose reset seed was
    /// `seed`, each a row of up to `n` steps summed under its relabelled goal.
    fn relabel(
        &self,
        rows: &EpisodeRows,
        seed: u64,
        n: usize,
        gamma: f64,
        replay: &mut ReplayBuffer,
    ) -> Result<()> {
        let len = rows.rest.len();
        let (o, g) = (rows.obs.len() / len.max(1), rows.goal_dim);
        let slot = self.goal.goal_slot();
        if len > 0 && slot.0 + slot.1 > o {
            return Err(OrigamiError::invalid(format!(
                "hindsight relabelling: goal slot {slot:?} does not fit {o}-value observations"
            )));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(splitmix64(seed ^ HINDSIGHT_SALT));
        let (mut obs, mut next) = (Vec::with_capacity(o), Vec::with_capacity(o));
        let mut asked = Vec::with_capacity(g);
        for t in 0..len {
            for _ in 0..self.k {
                let f = rng.random_range(t..len);
                let future = &rows.next_obs[f * o..(f + 1) * o];
                self.goal.relabel_goal(
                    &rows.desired[t * g..(t + 1) * g],
                    &rows.achieved[f * g..(f + 1) * g],
                    &mut asked,
                );
                let window = n_step_window(t, len, n, gamma, |j| {
                    let (task, success) = self
                        .goal
                        .compute_reward(&rows.achieved[j * g..(j + 1) * g], &asked);
                    let done = success && self.goal.terminates_on_success();
                    // Shaping's next potential counts 0 where an episode ends: a copy that
                    // ends where its episode went on drops it, one that goes on adds it.
                    let shaping = match (done, rows.terminated[j]) {
                        (true, false) => -rows.shaping_next[j],
                        (false, true) => rows.shaping_next[j],
                        _ => 0.0,
                    };
                    (task + rows.rest[j] + shaping, done)
                });
                let last = t + window.1 - 1;
                obs.clear();
                obs.extend_from_slice(&rows.obs[t * o..(t + 1) * o]);
                relabel_observation(&mut obs, future, slot, self.goal.goal_angles());
                next.clear();
                next.extend_from_slice(&rows.next_obs[last * o..(last + 1) * o]);
                relabel_observation(&mut next, future, slot, self.goal.goal_angles());
                rows.store_row(t, &obs, window, &next, replay)?;
            }
        }
        Ok(())
    }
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
                guided_steps: vec![0; n],
                obs: Vec::new(),
            },
            hindsight: None,
            n_step: 1,
            gamma: 1.0,
            episodes: Vec::new(),
        })
    }

    /// Turns on hindsight relabelling with `k` relabelled copies of every transition (HER's
    /// "future" strategy, Andrychowicz et al. 2017: each copy asks for the state of a later
    /// step of the same episode); the environments must offer [`Env::goal_relabel`]. Call it
    /// before the first step or [`Self::restore`].
    pub fn enable_hindsight(&mut self, k: usize) -> Result<()> {
        if k == 0 {
            self.hindsight = None;
            self.keep_episodes();
            return Ok(());
        }
        let goal = self.envs[0].goal_relabel().ok_or_else(|| {
            OrigamiError::invalid(format!(
                "hindsight relabelling (her_future_goals = {k}) needs an environment that can relabel its goals; this one cannot (its observation does not carry the goal as a displacement): give the run a config with `her_future_goals = 0` (on the command line, --config FILE.toml)"
            ))
        })?;
        self.hindsight = Some(Hindsight { k, goal });
        self.keep_episodes();
        Ok(())
    }

    /// Stores rows of `n` steps (n-step returns, `SacConfig::n_step`): each transition's row
    /// sums the `gamma`-discounted rewards of up to `n` steps from it and ends at the
    /// observation there, and says how many steps it spans
    /// ([`ReplayBuffer::set_last_horizon`]); rows are stored when their episode ends. 1: one
    /// step, stored at once. Call it before the first step or [`Self::restore`].
    pub fn enable_n_step(&mut self, n: usize, gamma: f64) -> Result<()> {
        if n == 0 || !(gamma.is_finite() && (0.0..=1.0).contains(&gamma)) {
            return Err(OrigamiError::invalid(format!(
                "n-step rows of {n} steps discounted by {gamma}: need n >= 1 and gamma in [0, 1]"
            )));
        }
        self.n_step = n;
        self.gamma = gamma;
        self.keep_episodes();
        Ok(())
    }

    /// Keeps each episode in progress when its rows are stored at its end.
    fn keep_episodes(&mut self) {
        let keep = self.hindsight.is_some() || self.n_step > 1;
        self.episodes = if keep {
            vec![EpisodeRows::default(); self.envs.len()]
        } else {
            Vec::new()
        };
    }

    /// Stores the rows of environment `i`'s finished episode, whose reset seed was `seed`,
    /// and forgets it.
    fn store_episode(&mut self, i: usize, seed: u64, replay: &mut ReplayBuffer) -> Result<()> {
        let Some(rows) = self.episodes.get_mut(i).map(std::mem::take) else {
            return Ok(());
        };
        if self.n_step > 1 {
            rows.store_n_step(self.n_step, self.gamma, replay)?;
        }
        if let Some(h) = &self.hindsight {
            h.relabel(&rows, seed, self.n_step, self.gamma, replay)?;
        }
        Ok(())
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

    /// The reset seed of environment `i`'s current episode.
    pub fn episode_seed(&self, i: usize) -> u64 {
        episode_seed(self.base_seed, i, self.state.episodes_started[i] - 1)
    }

    /// Steps taken so far in environment `i`'s current episode (0 right after a reset).
    pub fn episode_len(&self, i: usize) -> usize {
        self.state.episode_actions[i].len() / self.act_dim.max(1)
    }

    /// Steps every environment with its row of `actions`, stores the transitions (truncation
    /// bootstraps: only `terminated` is stored as terminal) and resets finished episodes.
    pub fn step(&mut self, actions: &[f32], replay: &mut ReplayBuffer) -> Result<Vec<Finished>> {
        self.step_labelled(actions, None, &[], replay)
    }

    /// [`Self::step`], storing `labels` (the expert's actions, one row per environment) with
    /// the transitions when given (see [`ReplayBuffer::push_labelled`]), and marking as
    /// guided the transitions of the environments `guided` flags (the demonstrator acted
    /// them; [`ReplayBuffer::mark_last_guided`]; empty: none).
    pub fn step_labelled(
        &mut self,
        actions: &[f32],
        labels: Option<&[f32]>,
        guided: &[bool],
        replay: &mut ReplayBuffer,
    ) -> Result<Vec<Finished>> {
        let (o, a) = (self.obs_dim, self.act_dim);
        let n = self.envs.len() * a;
        if labels.is_some() && self.n_step > 1 {
            return Err(OrigamiError::invalid(
                "collector: expert labels cannot be stored with n-step rows (labelled rows must be the buffer's first as they are collected; n-step rows are stored at episode end)",
            ));
        }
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
            let guided_now = guided.get(i).copied().unwrap_or(false);
            if !step.info.blow_up {
                let obs = &self.obs[i * o..(i + 1) * o];
                if self.n_step == 1 {
                    replay.push_labelled(
                        obs,
                        act,
                        labels.map(|l| &l[i * a..(i + 1) * a]),
                        step.reward as f32,
                        &self.scratch,
                        step.terminated,
                    )?;
                    if guided_now {
                        replay.mark_last_guided();
                    }
                }
                if let Some(rows) = self.episodes.get_mut(i) {
                    let goal = self.hindsight.as_ref().map(|h| &*h.goal);
                    rows.remember(obs, act, &self.scratch, &step, guided_now, goal)?;
                }
            }
            let st = &mut self.state;
            st.returns[i] += step.reward;
            st.successes[i] |= step.info.success;
            st.episode_actions[i].extend_from_slice(act);
            st.guided_steps[i] += usize::from(guided_now);
            if step.done() {
                finished.push(Finished {
                    episode_return: st.returns[i],
                    length: st.episode_actions[i].len() / a.max(1),
                    success: st.successes[i],
                });
                let k = st.episodes_started[i];
                self.store_episode(i, episode_seed(self.base_seed, i, k - 1), replay)?;
                let st = &mut self.state;
                st.episodes_started[i] += 1;
                st.returns[i] = 0.0;
                st.successes[i] = false;
                st.guided_steps[i] = 0;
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
            state.guided_steps.len(),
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
            let (first, _) = self.envs[i].reset(Some(episode_seed(self.base_seed, i, k)))?;
            let mut cur = Vec::with_capacity(o);
            flat(&first, o, &mut cur)?;
            if let Some(rows) = self.episodes.get_mut(i) {
                *rows = EpisodeRows::default();
            }
            for (t, act) in state.episode_actions[i].chunks(a.max(1)).enumerate() {
                let s = self.envs[i].step(act)?;
                if s.done() {
                    return Err(OrigamiError::Env(format!(
                        "environment {i} ended its episode while replaying the checkpoint's actions: it is not deterministic under seed and actions"
                    )));
                }
                let mut next = Vec::with_capacity(o);
                flat(&s.obs, o, &mut next)?;
                // The episode's transitions so far, for the rows stored at its end as if the
                // run had never stopped (a blow-up ends an episode, so none is replayed).
                if let Some(rows) = self.episodes.get_mut(i) {
                    let goal = self.hindsight.as_ref().map(|h| &*h.goal);
                    rows.remember(&cur, act, &next, &s, t < state.guided_steps[i], goal)?;
                }
                cur = next;
            }
            obs.extend_from_slice(&cur);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::point_mass::{GOAL_RADIUS_M, SUCCESS_BONUS, point_mass};

    /// Rows of the replay array called `name`, `width` values each.
    fn rows(replay: &ReplayBuffer, name: &str, width: usize) -> Vec<Vec<f32>> {
        let (_, v) = replay
            .arrays()
            .into_iter()
            .find(|(k, _)| *k == name)
            .unwrap();
        v.chunks(width).map(<[f32]>::to_vec).collect()
    }

    /// The step f >= t whose reached position `reached[f]` copy row `r` of transition t asks
    /// for: its goal slot holds g' - p_t with p_t the transition's own position.
    fn asked_step(obs: &[Vec<f32>], r: usize, t: usize, reached: &[[f32; 2]]) -> usize {
        let p_t = [obs[t][2], obs[t][3]];
        (t..reached.len())
            .find(|&f| {
                (obs[r][0] - (reached[f][0] - p_t[0])).abs() < 1e-6
                    && (obs[r][1] - (reached[f][1] - p_t[1])).abs() < 1e-6
            })
            .unwrap_or_else(|| panic!("row {r}: goal {:?} is no later position", &obs[r][..2]))
    }

    fn one_episode(k: usize) -> ReplayBuffer {
        let mut c = Collector::new(vec![point_mass(8).unwrap()], 11).unwrap();
        c.enable_hindsight(k).unwrap();
        let mut replay = ReplayBuffer::new(1000, 4, 2).unwrap();
        for _ in 0..8 {
            c.step(&[0.3, -0.2], &mut replay).unwrap();
        }
        replay
    }

    #[test]
    fn hindsight_copies_of_roll_in_steps_are_marked_as_theirs_are() {
        // Steps 0..3 of the 8-step episode acted by the demonstrator: those rows and their
        // k copies each are marked, no other.
        let k = 2;
        let mut c = Collector::new(vec![point_mass(8).unwrap()], 11).unwrap();
        c.enable_hindsight(k).unwrap();
        let mut replay = ReplayBuffer::new(1000, 4, 2).unwrap();
        for t in 0..8 {
            c.step_labelled(&[0.3, -0.2], None, &[t < 3], &mut replay)
                .unwrap();
            if t < 7 {
                assert_eq!(c.state().guided_steps, vec![(t + 1).min(3)]);
            }
        }
        assert_eq!(
            c.state().guided_steps,
            vec![0],
            "a new episode has no roll-in yet"
        );
        let marks: Vec<bool> = rows(&replay, "guided", 1)
            .iter()
            .map(|g| g[0] == 1.0)
            .collect();
        assert_eq!(marks.len(), 8 + 8 * k);
        for (r, &m) in marks.iter().enumerate() {
            let t = if r < 8 { r } else { (r - 8) / k };
            assert_eq!(m, t < 3, "row {r} (step {t})");
        }
    }

    #[test]
    fn hindsight_copies_that_end_early_drop_the_shaping_of_the_state_after() {
        // Shaping by the distance to the episode's own goal: γ Φ(s') with Φ = -|g - p| is
        // added on every step that does not end the episode (the -Φ(s) half is the same for
        // a copy and its transition, so it is left out here), and reported.
        const GAMMA_S: f64 = 0.9;
        struct Shaped(origami_core::env::TimeLimit<crate::point_mass::PointMass>);
        impl Env for Shaped {
            fn observation_space(&self) -> &origami_core::env::Space {
                self.0.observation_space()
            }
            fn action_space(&self) -> &origami_core::env::BoxSpace {
                self.0.action_space()
            }
            fn reset(
                &mut self,
                seed: Option<u64>,
            ) -> Result<(Observation, origami_core::env::Info)> {
                self.0.reset(seed)
            }
            fn step(&mut self, action: &[f32]) -> Result<Step> {
                let mut s = self.0.step(action)?;
                let o = s.obs.as_vector().unwrap();
                let next = GAMMA_S * -f64::from(o[0].hypot(o[1]));
                s.info.set_extra(origami_core::env::SHAPING_NEXT, next);
                if !s.terminated {
                    s.reward += next;
                }
                Ok(s)
            }
            fn goal_relabel(&self) -> Option<Arc<dyn GoalRelabel>> {
                self.0.goal_relabel()
            }
        }
        let k = 3;
        let env = Shaped(point_mass(8).unwrap());
        let mut c = Collector::new(vec![env], 11).unwrap();
        c.enable_hindsight(k).unwrap();
        let mut replay = ReplayBuffer::new(1000, 4, 2).unwrap();
        for _ in 0..8 {
            c.step(&[0.3, -0.2], &mut replay).unwrap();
        }
        let (obs, next) = (rows(&replay, "obs", 4), rows(&replay, "next_obs", 4));
        let (rewards, term) = (rows(&replay, "rewards", 1), rows(&replay, "terminated", 1));
        assert!(term[..8].iter().all(|t| t[0] == 0.0));
        let reached: Vec<[f32; 2]> = next[..8].iter().map(|o| [o[2], o[3]]).collect();
        let mut ended = 0;
        for r in 8..replay.len() {
            let t = (r - 8) / k;
            let g = reached[asked_step(&obs, r, t, &reached)];
            let p = reached[t];
            let dist = (g[0] - p[0]).hypot(g[1] - p[1]);
            let success = dist < GOAL_RADIUS_M;
            // The episode's own shaping of step t, where the copy goes on from it.
            let own = GAMMA_S * -f64::from(next[t][0].hypot(next[t][1]));
            let want = -f64::from(dist) + if success { SUCCESS_BONUS } else { own };
            assert!(
                (f64::from(rewards[r][0]) - want).abs() < 1e-5,
                "row {r}: {} vs {want}",
                rewards[r][0]
            );
            ended += success as usize;
        }
        assert!(ended >= k, "{ended} copies end at the goal they ask for");
    }

    #[test]
    fn hindsight_copies_ask_for_a_later_position_and_are_scored_there() {
        let k = 3;
        let replay = one_episode(k);
        assert_eq!(
            replay.len(),
            8 + 8 * k,
            "8 transitions and k copies of each"
        );
        let (obs, next) = (rows(&replay, "obs", 4), rows(&replay, "next_obs", 4));
        let (rewards, term) = (rows(&replay, "rewards", 1), rows(&replay, "terminated", 1));
        let actions = rows(&replay, "actions", 2);
        assert!(
            term[..8].iter().all(|t| t[0] == 0.0),
            "the episode ran its 8 steps"
        );
        // Positions p_1..p_8 after each step, from the stored rows (obs = [g - p, p]).
        let reached: Vec<[f32; 2]> = next[..8].iter().map(|o| [o[2], o[3]]).collect();
        let mut last_step_copies = 0;
        for r in 8..replay.len() {
            let t = (r - 8) / k;
            assert_eq!(actions[r], actions[t]);
            assert_eq!(
                obs[r][2..],
                obs[t][2..],
                "the position part is the transition's own"
            );
            assert_eq!(next[r][2..], next[t][2..]);
            // The goal slot asks for some p_f with f >= t + 1: g' - p_t.
            let f = asked_step(&obs, r, t, &reached);
            let g = reached[f];
            let p = reached[t];
            assert!((next[r][0] - (g[0] - p[0])).abs() < 1e-6);
            let dist = (g[0] - p[0]).hypot(g[1] - p[1]);
            let success = dist < GOAL_RADIUS_M;
            let want = -f64::from(dist) + if success { SUCCESS_BONUS } else { 0.0 };
            assert!((f64::from(rewards[r][0]) - want).abs() < 1e-5, "row {r}");
            assert_eq!(term[r][0], if success { 1.0 } else { 0.0 });
            if t == 7 {
                // The last transition can only ask for its own end: reached, terminal.
                assert!(success && f == 7);
                last_step_copies += 1;
            }
        }
        assert_eq!(last_step_copies, k);
        // The same seed draws the same goals; no relabelling stores the episode once.
        assert_eq!(one_episode(k), replay);
        assert_eq!(one_episode(0).len(), 8);
    }

    /// Rows of a collector with `n`-step rows (discount 0.9) and `k` hindsight copies after
    /// `steps` steps of the expert on point masses of `max_steps`, one environment.
    fn expert_rows(n: usize, k: usize, max_steps: usize, steps: usize) -> ReplayBuffer {
        let mut c = Collector::new(vec![point_mass(max_steps).unwrap()], 5).unwrap();
        c.enable_hindsight(k).unwrap();
        c.enable_n_step(n, 0.9).unwrap();
        let mut replay = ReplayBuffer::new(10_000, 4, 2).unwrap();
        for _ in 0..steps {
            let a = crate::point_mass::PointMass::expert_action(c.obs());
            c.step(&a, &mut replay).unwrap();
        }
        replay
    }

    #[test]
    fn n_step_rows_sum_the_discounted_rewards_up_to_n_steps_or_the_episodes_end() {
        // The expert reaches the goal (terminal) within 30 steps or is cut off by the time
        // limit of 12 (truncated): both ends occur among these episodes.
        let one = expert_rows(1, 0, 12, 200);
        let three = expert_rows(3, 0, 12, 200);
        let rows1 = |name, w| rows(&one, name, w);
        let rows3 = |name, w| rows(&three, name, w);
        let (r1, t1, n1) = (
            rows1("rewards", 1),
            rows1("terminated", 1),
            rows1("next_obs", 4),
        );
        let (r3, t3, n3) = (
            rows3("rewards", 1),
            rows3("terminated", 1),
            rows3("next_obs", 4),
        );
        let h3 = rows3("horizons", 1);
        assert!(rows1("horizons", 1).iter().all(|h| h[0] == 1.0));
        // Only finished episodes are stored with n-step rows: a prefix of the one-step rows.
        let len = three.len();
        assert!(len > 100 && len <= one.len(), "{len} of {}", one.len());
        assert_eq!(rows3("obs", 4), rows1("obs", 4)[..len]);
        assert_eq!(rows3("actions", 2), rows1("actions", 2)[..len]);
        // Episode ends: terminated, or a 12th step (the expert's episodes here are all
        // shorter than 12 steps or truncated at 12).
        let mut ends = Vec::new();
        let mut start = 0;
        for (t, term) in t1.iter().enumerate().take(len) {
            if term[0] == 1.0 || t + 1 - start == 12 {
                ends.push(t + 1);
                start = t + 1;
            }
        }
        assert_eq!(ends.last(), Some(&len), "stored rows end with an episode");
        let (mut terminal, mut truncated) = (0, 0);
        let mut start = 0;
        for &end in &ends {
            if t1[end - 1][0] == 1.0 {
                terminal += 1;
            } else {
                truncated += 1;
            }
            for t in start..end {
                let m = 3.min(end - t);
                let want: f64 = (0..m)
                    .map(|j| 0.9f64.powi(j as i32) * f64::from(r1[t + j][0]))
                    .sum();
                assert!(
                    (f64::from(r3[t][0]) - want).abs() < 1e-5,
                    "row {t}: {} vs {want}",
                    r3[t][0]
                );
                assert_eq!(h3[t][0], m as f32, "row {t}");
                assert_eq!(n3[t], n1[t + m - 1], "row {t} ends {m} steps on");
                assert_eq!(
                    t3[t][0],
                    t1[t + m - 1][0],
                    "row {t}: terminal where its last step is"
                );
            }
            start = end;
        }
        assert!(
            terminal > 0 && truncated > 0,
            "{terminal} terminal, {truncated} truncated episodes"
        );
    }

    #[test]
    fn n_step_hindsight_copies_sum_their_rewards_under_the_relabelled_goal() {
        let (k, n) = (3, 3);
        let mut c = Collector::new(vec![point_mass(8).unwrap()], 11).unwrap();
        c.enable_hindsight(k).unwrap();
        c.enable_n_step(n, 0.9).unwrap();
        let mut replay = ReplayBuffer::new(1000, 4, 2).unwrap();
        for _ in 0..8 {
            c.step(&[0.3, -0.2], &mut replay).unwrap();
        }
        // The live episode's rows come first (compared with one-step rows above), then k
        // copies of each transition.
        assert_eq!(replay.len(), 8 + 8 * k);
        let one = one_episode(0);
        let (obs, next) = (rows(&replay, "obs", 4), rows(&replay, "next_obs", 4));
        let (rewards, term) = (rows(&replay, "rewards", 1), rows(&replay, "terminated", 1));
        let horizons = rows(&replay, "horizons", 1);
        let reached: Vec<[f32; 2]> = rows(&one, "next_obs", 4)
            .iter()
            .map(|o| [o[2], o[3]])
            .collect();
        let mut short = 0;
        for r in 8..replay.len() {
            let t = (r - 8) / k;
            let f = asked_step(&obs, r, t, &reached);
            let g = reached[f];
            // Scored at each step j from t against g, until success (terminal) or n steps.
            let (mut want, mut m, mut success) = (0.0, 0, false);
            for (j, p) in reached.iter().enumerate().take((t + n).min(8)).skip(t) {
                let dist = (g[0] - p[0]).hypot(g[1] - p[1]);
                success = dist < GOAL_RADIUS_M;
                want += 0.9f64.powi((j - t) as i32)
                    * (-f64::from(dist) + if success { SUCCESS_BONUS } else { 0.0 });
                m += 1;
                if success {
                    break;
                }
            }
            short += usize::from(m < n);
            assert!(
                (f64::from(rewards[r][0]) - want).abs() < 1e-5,
                "row {r}: {} vs {want}",
                rewards[r][0]
            );
            assert_eq!(horizons[r][0], m as f32, "row {r}");
            assert_eq!(term[r][0], if success { 1.0 } else { 0.0 }, "row {r}");
            let last = reached[t + m - 1];
            assert_eq!(next[r][2..], last, "row {r}: next observation {m} steps on");
            assert!(
                (next[r][0] - (g[0] - last[0])).abs() < 1e-6,
                "row {r}: asks for g there"
            );
        }
        assert!(
            short > 0,
            "some copies end early, at their goal or the episode's end"
        );
    }

    /// The point mass with a hindsight goal of x alone: y stays the episode's own.
    struct XOnly(origami_core::env::TimeLimit<crate::point_mass::PointMass>);

    struct XGoal;

    impl GoalRelabel for XGoal {
        fn goal_slot(&self) -> (usize, usize) {
            (0, 1)
        }
        fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> (f64, bool) {
            crate::point_mass::PointGoal.compute_reward(achieved, desired)
        }
        fn terminates_on_success(&self) -> bool {
            true
        }
        fn relabel_goal(&self, desired: &[f64], future: &[f64], out: &mut Vec<f64>) {
            *out = vec![future[0], desired[1]];
        }
    }

    impl Env for XOnly {
        fn observation_space(&self) -> &origami_core::env::Space {
            self.0.observation_space()
        }
        fn action_space(&self) -> &origami_core::env::BoxSpace {
            self.0.action_space()
        }
        fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, origami_core::env::Info)> {
            self.0.reset(seed)
        }
        fn step(&mut self, action: &[f32]) -> Result<Step> {
            self.0.step(action)
        }
        fn goal_relabel(&self) -> Option<Arc<dyn GoalRelabel>> {
            Some(Arc::new(XGoal))
        }
    }

    #[test]
    fn a_partial_hindsight_goal_keeps_the_rest_of_the_episodes_goal() {
        let k = 2;
        let env = XOnly(point_mass(8).unwrap());
        let mut c = Collector::new(vec![env], 11).unwrap();
        c.enable_hindsight(k).unwrap();
        let mut replay = ReplayBuffer::new(1000, 4, 2).unwrap();
        for _ in 0..8 {
            c.step(&[0.3, -0.2], &mut replay).unwrap();
        }
        assert_eq!(replay.len(), 8 + 8 * k);
        let (obs, next) = (rows(&replay, "obs", 4), rows(&replay, "next_obs", 4));
        let rewards = rows(&replay, "rewards", 1);
        let reached: Vec<[f32; 2]> = next[..8].iter().map(|o| [o[2], o[3]]).collect();
        // The goal g = (g - p) + p of the episode, from its first row.
        let gy = obs[0][1] + obs[0][3];
        for r in 8..replay.len() {
            let t = (r - 8) / k;
            assert_eq!(obs[r][1..], obs[t][1..], "row {r}: y still asks for g_y");
            assert_eq!(next[r][1..], next[t][1..]);
            let p_t = [obs[t][2], obs[t][3]];
            let f = (t..8)
                .find(|&f| (obs[r][0] - (reached[f][0] - p_t[0])).abs() < 1e-6)
                .unwrap_or_else(|| panic!("row {r}: x goal {} is no later x", obs[r][0]));
            let (p, g) = (reached[t], [reached[f][0], gy]);
            let dist = (g[0] - p[0]).hypot(g[1] - p[1]);
            let want = -f64::from(dist)
                + if dist < GOAL_RADIUS_M {
                    SUCCESS_BONUS
                } else {
                    0.0
                };
            assert!(
                (f64::from(rewards[r][0]) - want).abs() < 1e-5,
                "row {r}: scored against (x_f, g_y)"
            );
        }
    }

    #[test]
    fn hindsight_needs_an_environment_that_relabels() {
        let no_goal = crate::point_mass::MapStep(point_mass(8).unwrap(), |_| {});
        let mut c = Collector::new(vec![no_goal], 1).unwrap();
        let e = c.enable_hindsight(2).unwrap_err().to_string();
        assert!(e.contains("relabel"), "{e}");
        c.enable_hindsight(0).unwrap();
    }
}
