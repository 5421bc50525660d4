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
/// `goal_slot()` names (Δq in the SO-101 tasks, and the root's displacement where observed), so that asking for the state observed at a
/// later step `t'` rewrites step `t`'s slot as `slot_t - slot_t'` (the goal term cancels:
/// `(g - x_t) - (g - x_t') = x_t' - x_t`). Everything else in the observation must not depend
/// on the goal.
pub trait GoalRelabel: Send + Sync {
    /// First index and length of the goal displacement in the flat observation.
    fn goal_slot(&self) -> (usize, usize);

    /// Offsets within the goal slot of the values that are angle displacements, rad, kept in
    /// (-pi, pi] by the environment: a relabelled one is wrapped back into that range (the
    /// difference of two wrapped displacements can leave it). None by default.
    fn goal_angles(&self) -> &[usize] {
        &[]
    }

    /// The reward and success of reaching `achieved` when `desired` was asked for (both in
    /// [`GoalState`]'s layout): the task's reward without any training-only term.
    fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> (f64, bool);

    /// Whether reaching the goal ends the episode (a relabelled success is then terminal).
    fn terminates_on_success(&self) -> bool;

    /// Writes into `out` the goal a relabelled copy asks for, when its episode asked for
    /// `desired` and `future` is the state reached at the later step (both in
    /// [`GoalState`]'s layout): `future` itself by default. An environment may relabel only
    /// part of its goal and keep the rest of `desired`, provided [`Self::goal_slot`] then
    /// covers only the displacements of the part relabelled (the rest of the observation
    /// already asks for `desired`'s).
    fn relabel_goal(&self, desired: &[f64], future: &[f64], out: &mut Vec<f64>) {
        let _ = desired;
        out.clear();
        out.extend_from_slice(future);
    }
}

/// Rewrites `obs`'s goal slot to ask for the state observed in `future_obs`:
/// `obs[slot] -= future_obs[slot]`, the values at offsets `angles` of the slot wrapped into
/// (-pi, pi]. Both must be full flat observations.
pub fn relabel_observation(
    obs: &mut [f32],
    future_obs: &[f32],
    slot: (usize, usize),
    angles: &[usize],
) {
    let (start, len) = slot;
    for (o, f) in obs[start..start + len]
        .iter_mut()
        .zip(&future_obs[start..start + len])
    {
        *o -= f;
    }
    for &k in angles.iter().filter(|&&k| k < len) {
        obs[start + k] = crate::wrap_angle(obs[start + k]);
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
        relabel_observation(&mut obs, &future, (1, 2), &[]);
        assert_eq!(obs, [7.0, x_f[0] - x_t[0], x_f[1] - x_t[1], 5.0]);
    }

    #[test]
    fn a_relabelled_heading_is_wrapped_back_into_its_range() {
        // Goal heading 0, heading -3.0 rad now and 3.0 later: the slots hold 3.0 and -3.0,
        // whose difference 6.0 is the turn from now to later the long way round.
        let pi = std::f32::consts::PI;
        let (g, x_t, x_f) = (0.0f32, -3.0f32, 3.0f32);
        let mut obs = vec![0.5, g - x_t];
        let future = vec![0.25, g - x_f];
        relabel_observation(&mut obs, &future, (0, 2), &[1]);
        assert_eq!(obs[0], 0.25);
        // The short way from -3.0 to 3.0 rad: 6.0 - 2 pi.
        assert!((obs[1] - (6.0 - 2.0 * pi)).abs() < 1e-5, "{obs:?}");
        assert!(obs[1] > -pi && obs[1] <= pi);
        // Unwrapped, the same numbers leave the range.
        let mut raw = vec![0.5, g - x_t];
        relabel_observation(&mut raw, &future, (0, 2), &[]);
        assert!(raw[1] > pi, "{raw:?}");
    }
}
