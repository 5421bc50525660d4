//! A wrapper that ends episodes after a fixed number of steps, as truncation.

use super::api::{Env, Step};
use super::info::Info;
use super::observation::Observation;
use super::space::{BoxSpace, Space};
use crate::error::{OrigamiError, Result};

/// Truncates episodes of the wrapped environment after `max_episode_steps` steps (Gymnasium's
/// `TimeLimit`): the last step has `truncated = true`, and keeps `terminated` as the task set
/// it, so a goal reached on the last step is still a termination.
#[derive(Clone, Debug)]
pub struct TimeLimit<E> {
    env: E,
    max_episode_steps: usize,
    elapsed: usize,
    running: bool,
}

impl<E: Env> TimeLimit<E> {
    /// Wraps `env`; fails when `max_episode_steps` is 0, which would allow no step at all.
    pub fn new(env: E, max_episode_steps: usize) -> Result<Self> {
        if max_episode_steps == 0 {
            return Err(OrigamiError::invalid(
                "time limit: max_episode_steps must be at least 1",
            ));
        }
        Ok(Self {
            env,
            max_episode_steps,
            elapsed: 0,
            running: false,
        })
    }

    /// The step limit.
    pub fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }

    /// Steps taken in the current episode.
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    /// The wrapped environment.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// The wrapped environment, mutably; resetting it directly leaves this wrapper's count stale.
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.env
    }

    /// Unwraps the environment.
    pub fn into_inner(self) -> E {
        self.env
    }
}

impl<E: Env> Env for TimeLimit<E> {
    fn observation_space(&self) -> &Space {
        self.env.observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        self.env.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, Info)> {
        let out = self.env.reset(seed)?;
        self.elapsed = 0;
        self.running = true;
        Ok(out)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        // The inner env does not know it was truncated, so only this wrapper can refuse here.
        if !self.running {
            return Err(OrigamiError::Env(format!(
                "step called with no episode running (limit {} steps): call reset first",
                self.max_episode_steps
            )));
        }
        let mut step = self.env.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_episode_steps {
            step.truncated = true;
        }
        if step.done() {
            self.running = false;
        }
        Ok(step)
    }

    fn goal_relabel(&self) -> Option<std::sync::Arc<dyn super::GoalRelabel>> {
        self.env.goal_relabel()
    }
}
