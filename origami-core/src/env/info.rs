//! What an environment reports beside the observation: success, ground truth, failures.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Typed side information of a reset or step; `Default` is "nothing to report".
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Info {
    /// The task's success condition holds now.
    pub success: bool,
    /// True joint positions, where a simulator knows them (never on hardware), to score the
    /// estimator's q against.
    pub true_q: Option<Vec<f64>>,
    /// The physics blew up (NaN or runaway state); the episode should be discarded, not learned
    /// from.
    pub blow_up: bool,
    /// Named scalars such as reward terms, logged as they are; sorted by name.
    pub extras: BTreeMap<String, f64>,
    /// The goal-space state reached and asked for, where the task is goal-conditioned and
    /// its environment offers [`GoalRelabel`](super::GoalRelabel).
    #[serde(default)]
    pub goal: Option<super::GoalState>,
}

/// The extra under which an environment whose training reward carries a training-only term
/// (reward shaping) reports the task's own reward, so that evaluations score the task.
pub const TASK_REWARD: &str = "task_reward";

/// The extra under which an environment with potential-based reward shaping reports
/// γ_s Φ(s'), the next state's discounted potential, also on a step that ended the episode
/// (whose reward counted 0 for it). A hindsight copy that ends where the episode went on
/// takes it out of that step's reward, and one that goes on where the episode ended puts it
/// in, so that the copy's shaping is the one its own episode would have had.
pub const SHAPING_NEXT: &str = "shaping_next";

/// The extra (1) of a step that truncated its episode as an object link left the table: a
/// real state, unlike a blow-up, with its true observation and reward.
pub const OFF_TABLE: &str = "off_table";

impl Info {
    /// The task's own reward of a step whose reward was `reward`: the [`TASK_REWARD`] extra
    /// when the environment set one, else `reward` itself.
    pub fn task_reward(&self, reward: f64) -> f64 {
        self.extra(TASK_REWARD).unwrap_or(reward)
    }

    /// This info with `name` set to `value`, for building infos in one expression.
    pub fn with_extra(mut self, name: impl Into<String>, value: f64) -> Self {
        self.set_extra(name, value);
        self
    }

    /// Sets (or replaces) the extra called `name`.
    pub fn set_extra(&mut self, name: impl Into<String>, value: f64) {
        self.extras.insert(name.into(), value);
    }

    /// The extra called `name`.
    pub fn extra(&self, name: &str) -> Option<f64> {
        self.extras.get(name).copied()
    }

    /// Whether this step truncated its episode with an object link off the table
    /// ([`OFF_TABLE`]).
    pub fn off_table(&self) -> bool {
        self.extra(OFF_TABLE).is_some_and(|v| v > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extras_are_set_and_read_by_name() {
        let mut info = Info::default().with_extra("reward/dist", -0.5);
        info.set_extra("reward/dist", -0.25);
        info.set_extra("reward/ctrl", -0.01);
        assert_eq!(info.extra("reward/dist"), Some(-0.25));
        assert_eq!(info.extra("missing"), None);
        let names: Vec<&str> = info.extras.keys().map(String::as_str).collect();
        assert_eq!(names, ["reward/ctrl", "reward/dist"]);
        assert!(!info.success && !info.blow_up && info.true_q.is_none() && info.goal.is_none());
    }

    #[test]
    fn the_task_reward_is_the_reward_unless_an_extra_says_otherwise() {
        let mut info = Info::default();
        assert_eq!(info.task_reward(-0.5), -0.5);
        info.set_extra(TASK_REWARD, -0.25);
        assert_eq!(info.task_reward(-0.5), -0.25);
    }
}
