//! The single-environment contract (Gymnasium's `Env`) and helpers to keep it.

use super::goal::GoalRelabel;
use super::info::Info;
use super::observation::Observation;
use super::space::{BoxSpace, Space};
use crate::error::{OrigamiError, Result};
use rand::SeedableRng;
use std::sync::Arc;

/// The random generator environments draw from: ChaCha8 is portable and its algorithm is fixed,
/// unlike `StdRng`, whose algorithm rand may change, so a seed keeps naming the same episode.
pub type EnvRng = rand_chacha::ChaCha8Rng;

/// The generator for `seed`; what `reset(Some(seed))` should install.
pub fn env_rng(seed: u64) -> EnvRng {
    EnvRng::seed_from_u64(seed)
}

/// The result of one [`Env::step`].
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The observation after the action.
    pub obs: Observation,
    /// The reward for the transition.
    pub reward: f64,
    /// The episode reached a terminal state of the task (goal reached, arm fell): no future
    /// reward, so value targets must not bootstrap.
    pub terminated: bool,
    /// The episode was cut short from outside the task (a time limit): value targets still
    /// bootstrap from `obs`.
    pub truncated: bool,
    /// Side information of this step.
    pub info: Info,
}

impl Step {
    /// True when the episode is over either way and the next call must be `reset`.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An episodic environment with Gymnasium's semantics.
///
/// Contract for implementors (use [`EpisodeGuard`] to keep it):
/// - `reset(Some(seed))` reseeds the environment's generator ([`env_rng`]); `reset(None)`
///   continues the current stream, so the same seed followed by the same actions gives the same
///   episode, and following resets with `None` give the same sequence of episodes.
/// - `step` before the first `reset`, or after a step that returned `terminated` or
///   `truncated`, returns [`OrigamiError::Env`]; an action of the wrong length or with a NaN or
///   infinite value returns [`OrigamiError::InvalidInput`]. Neither panics, and neither changes
///   the environment's state. Finite out-of-bounds actions are clipped to the action space.
/// - Every observation lies in `observation_space()`.
pub trait Env {
    /// The space every observation of this environment lies in.
    fn observation_space(&self) -> &Space;

    /// The actions this environment accepts.
    fn action_space(&self) -> &BoxSpace;

    /// Starts a new episode; see the trait's notes on seeding.
    fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, Info)>;

    /// Applies one action of `action_space().dim()` values.
    fn step(&mut self, action: &[f32]) -> Result<Step>;

    /// How to relabel this environment's transitions with other goals, for a goal-conditioned
    /// task whose infos carry [`Info::goal`]; None (the default) for any other.
    fn goal_relabel(&self) -> Option<Arc<dyn GoalRelabel>> {
        None
    }
}

/// Boxed environments are environments, so heterogeneous ones can share one vector env.
impl<E: Env + ?Sized> Env for Box<E> {
    fn observation_space(&self) -> &Space {
        (**self).observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        (**self).action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, Info)> {
        (**self).reset(seed)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        (**self).step(action)
    }

    fn goal_relabel(&self) -> Option<Arc<dyn GoalRelabel>> {
        (**self).goal_relabel()
    }
}

/// Tracks whether an episode is running, so every environment rejects misuse the same way.
///
/// Call [`start`](Self::start) in `reset`, [`check_step`](Self::check_step) first thing in
/// `step`, and [`record`](Self::record) with the step's flags before returning it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EpisodeGuard {
    running: bool,
}

impl EpisodeGuard {
    /// A guard with no episode running: `step` is refused until `reset`.
    pub fn new() -> Self {
        Self::default()
    }

    /// Marks a new episode as running.
    pub fn start(&mut self) {
        self.running = true;
    }

    /// Fails when no episode is running or `action` does not fit `space`
    /// (see [`BoxSpace::check_action`]).
    pub fn check_step(&self, space: &BoxSpace, action: &[f32]) -> Result<()> {
        if !self.running {
            return Err(OrigamiError::Env(
                "step called with no episode running: call reset first (after the first \
                 episode, after every terminated or truncated step)"
                    .into(),
            ));
        }
        space.check_action(action)
    }

    /// Ends the episode when the step that was just taken ended it.
    pub fn record(&mut self, terminated: bool, truncated: bool) {
        if terminated || truncated {
            self.running = false;
        }
    }

    /// True between a `reset` and the step that ends its episode.
    pub fn is_running(&self) -> bool {
        self.running
    }
}
