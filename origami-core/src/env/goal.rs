//! Goal relabelling for goal-conditioned tasks (hindsight experience replay, Andrychowicz et
//! al. 2017), in the spirit of Gymnasium-Robotics' `GoalEnv`: an environment that reports the
//! state it reached and the state it was asked for ([`GoalState`], in every [`Info`]) and can
//! score any reached state against any goal ([`GoalRelabel::compute_reward`]) lets a learner
//! reuse an episode as if a state it did reach had been its goal.
//!
//! [`Info`]: super::Info

use serde::{Deserialize, Serialize};

/// The goal-space state of one reset or step: what the task compares, in the environment's
/// own layout (the same for both vectors).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GoalState {
    /// The state reached.
    pub achieved: Vec<f64>,
    /// The state the episode asks for.
    pub desired: Vec<f64>,
}

/// What a learner needs to relabel an environment's transitions with another goal.
///
/// The observation must carry the goal only as a displacement `g_obs - x_obs` in the values
/// `goal_slot()` names (Δq in the SO-101 tasks), so that asking for the state observed at a
/// later step `t'` rewrites step `t`'s slot as `slot_t - slot_t'` (the goal term cancels:
/// `(g - x_t) - (g - x_t') = x_t' - x_t`). Everything else in the observation must not depend
/// on the goal.
pub trait GoalRelabel: Send + Sync {
    /// First index and length of the goal displacement in the flat observation.
    fn goal_slot(&self) -> (usize, usize);

    /// The reward and success of reaching `achieved` when `desired` was asked for (both in
    /// [`GoalState`]'s layout): the task's reward without any training-only term.
    fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> (f64, bool);

    /// Whether reaching the goal ends the episode (a relabelled success is then terminal).
    fn terminates_on_success(&self) -> bool;
}

/// Rewrites `obs`'s goal slot to ask for the state observed in `future_obs`:
/// `obs[slot] -= future_obs[slot]`. Both must be full flat observations.
pub fn relabel_observation(obs: &mut [f32], future_obs: &[f32], slot: (usize, usize)) {
    let (start, len) = slot;
    for (o, f) in obs[start..start + len]
        .iter_mut()
        .zip(&future_obs[start..start + len])
    {
        *o -= f;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_relabelled_slot_asks_for_the_future_state() {
        // x_t = (1, 2), x_t' = (4, -1), goal g = (10, 10): slots hold g - x.
        let (g, x_t, x_f) = ([10.0f32, 10.0], [1.0f32, 2.0], [4.0f32, -1.0]);
        let mut obs = vec![7.0, g[0] - x_t[0], g[1] - x_t[1], 5.0];
        let future = vec![8.0, g[0] - x_f[0], g[1] - x_f[1], 6.0];
        relabel_observation(&mut obs, &future, (1, 2));
        assert_eq!(obs, [7.0, x_f[0] - x_t[0], x_f[1] - x_t[1], 5.0]);
    }
}
