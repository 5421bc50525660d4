//! A 2-D point mass that must reach a goal: a small continuous-control task with a known
//! solution, for testing SAC and the run machinery without a simulator.
//!
//! State: position `p` in the square `[-1, 1]^2` m, goal `g` in the same square, both drawn
//! uniformly at reset. Action: a velocity command in `[-1, 1]^2`, moving `p` by
//! `STEP_M * a` (clipped to the square). Observation: `[g - p, p]` (4 values, m). Reward per
//! step: `-|g - p|` after the move, plus `SUCCESS_BONUS` when the goal is reached, which
//! terminates the episode. [`point_mass`] adds a time limit (truncation).
//!
//! The optimal policy closes each coordinate's gap as fast as the box of actions allows (the
//! distance after every step is then the smallest reachable): [`PointMass::expert_action`].

use origami_core::env::{BoxSpace, Env, EnvRng, EpisodeGuard, Info, Observation, Space, Step};
use origami_core::env::{GoalRelabel, GoalState, TimeLimit, env_rng};
use origami_core::error::Result;
use rand::RngExt;
use std::sync::Arc;

/// Distance moved by a full-scale action in one step (m).
pub const STEP_M: f32 = 0.1;
/// Distance under which the goal counts as reached (m).
pub const GOAL_RADIUS_M: f32 = 0.05;
/// Reward added on the step that reaches the goal.
pub const SUCCESS_BONUS: f64 = 1.0;

/// The point-mass task without a time limit.
#[derive(Clone, Debug)]
pub struct PointMass {
    obs_space: Space,
    act_space: BoxSpace,
    pos: [f32; 2],
    goal: [f32; 2],
    rng: EnvRng,
    guard: EpisodeGuard,
}

/// The point-mass task truncated after `max_steps` steps.
pub fn point_mass(max_steps: usize) -> Result<TimeLimit<PointMass>> {
    TimeLimit::new(PointMass::new()?, max_steps)
}

impl PointMass {
    /// A point mass with no episode running; call `reset`.
    pub fn new() -> Result<Self> {
        Ok(Self {
            obs_space: Space::Box(BoxSpace::new(
                vec![-2.0, -2.0, -1.0, -1.0],
                vec![2.0, 2.0, 1.0, 1.0],
            )?),
            act_space: BoxSpace::cube(2, -1.0, 1.0)?,
            pos: [0.0; 2],
            goal: [0.0; 2],
            rng: env_rng(0),
            guard: EpisodeGuard::new(),
        })
    }

    fn obs(&self) -> Observation {
        Observation::Vector(vec![
            self.goal[0] - self.pos[0],
            self.goal[1] - self.pos[1],
            self.pos[0],
            self.pos[1],
        ])
    }

    fn dist(&self) -> f32 {
        PointGoal::distance(&self.pos, &self.goal)
    }

    fn info(&self, success: bool) -> Info {
        Info {
            success,
            goal: Some(GoalState {
                achieved: self.pos.iter().map(|&v| f64::from(v)).collect(),
                desired: self.goal.iter().map(|&v| f64::from(v)).collect(),
            }),
            ..Info::default()
        }
    }

    /// The optimal action for observation `obs` (`[g - p, p]`): each coordinate moves by its
    /// whole gap, or by the most one step allows.
    pub fn expert_action(obs: &[f32]) -> Vec<f32> {
        vec![
            (obs[0] / STEP_M).clamp(-1.0, 1.0),
            (obs[1] / STEP_M).clamp(-1.0, 1.0),
        ]
    }

    /// [`Self::expert_action`] in the current state (what a demonstrator reads).
    pub fn expert(&self) -> Vec<f32> {
        let gap = [self.goal[0] - self.pos[0], self.goal[1] - self.pos[1]];
        Self::expert_action(&gap)
    }
}

impl Env for PointMass {
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, Info)> {
        if let Some(s) = seed {
            self.rng = env_rng(s);
        }
        let mut draw = || {
            [
                self.rng.random_range(-1.0..1.0),
                self.rng.random_range(-1.0..1.0),
            ]
        };
        self.pos = draw();
        self.goal = draw();
        self.guard.start();
        Ok((self.obs(), self.info(self.dist() < GOAL_RADIUS_M)))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        self.guard.check_step(&self.act_space, action)?;
        let a = self.act_space.clip(action);
        for (p, a) in self.pos.iter_mut().zip(&a) {
            *p = (*p + STEP_M * a).clamp(-1.0, 1.0);
        }
        let (reward, success) = PointGoal::score(&self.pos, &self.goal);
        self.guard.record(success, false);
        Ok(Step {
            obs: self.obs(),
            reward,
            terminated: success,
            truncated: false,
            info: self.info(success),
        })
    }

    fn goal_relabel(&self) -> Option<Arc<dyn GoalRelabel>> {
        Some(Arc::new(PointGoal))
    }
}

/// The point mass's goal: its position; the observation's first two values are `g - p`.
#[derive(Clone, Copy, Debug)]
pub struct PointGoal;

impl PointGoal {
    /// |g - p| in the environment's own f32 arithmetic.
    fn distance(p: &[f32; 2], g: &[f32; 2]) -> f32 {
        (g[0] - p[0]).hypot(g[1] - p[1])
    }

    /// The reward and success of being at `p` with goal `g`.
    fn score(p: &[f32; 2], g: &[f32; 2]) -> (f64, bool) {
        let dist = Self::distance(p, g);
        let success = dist < GOAL_RADIUS_M;
        (
            -f64::from(dist) + if success { SUCCESS_BONUS } else { 0.0 },
            success,
        )
    }
}

impl GoalRelabel for PointGoal {
    fn goal_slot(&self) -> (usize, usize) {
        (0, 2)
    }

    fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> (f64, bool) {
        let p = [achieved[0] as f32, achieved[1] as f32];
        let g = [desired[0] as f32, desired[1] as f32];
        Self::score(&p, &g)
    }

    fn terminates_on_success(&self) -> bool {
        true
    }
}

/// A test environment: `E` with every step passed through a function, and no goal
/// relabelling whatever `E` offers.
#[cfg(test)]
pub(crate) struct MapStep<E>(pub E, pub fn(&mut Step));

#[cfg(test)]
impl<E: Env> Env for MapStep<E> {
    fn observation_space(&self) -> &Space {
        self.0.observation_space()
    }
    fn action_space(&self) -> &BoxSpace {
        self.0.action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, Info)> {
        self.0.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step> {
        let mut s = self.0.step(action)?;
        (self.1)(&mut s);
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expert_reaches_every_goal_and_episodes_repeat_by_seed() {
        let mut env = point_mass(50).unwrap();
        for seed in 0..50 {
            let (obs, _) = env.reset(Some(seed)).unwrap();
            let mut o = obs.as_vector().unwrap().to_vec();
            let start_gap = o[0].abs().max(o[1].abs());
            let mut steps = 0;
            loop {
                let s = env.step(&PointMass::expert_action(&o)).unwrap();
                steps += 1;
                assert!(env.observation_space().contains(&s.obs));
                o = s.obs.as_vector().unwrap().to_vec();
                if s.done() {
                    assert!(s.terminated && s.info.success, "seed {seed} not reached");
                    break;
                }
            }
            // Both coordinates at full speed: the larger gap sets the number of steps.
            assert!(steps as f32 <= (start_gap / STEP_M).ceil());
        }
        let first = env.reset(Some(9)).unwrap().0;
        env.reset(Some(3)).unwrap();
        assert_eq!(env.reset(Some(9)).unwrap().0, first);
    }

    #[test]
    fn misuse_is_an_error_not_a_panic() {
        let mut env = point_mass(5).unwrap();
        assert!(env.step(&[0.0, 0.0]).is_err());
        env.reset(Some(1)).unwrap();
        assert!(env.step(&[f32::NAN, 0.0]).is_err());
        assert!(env.step(&[0.0]).is_err());
        for _ in 0..5 {
            assert!(env.step(&[0.0, 0.0]).is_ok());
        }
        assert!(
            env.step(&[0.0, 0.0]).is_err(),
            "truncated episode must be reset"
        );
    }
}
