//! Contract tests of `Env`, `TimeLimit` and `SyncVecEnv` against a tiny deterministic env.

use super::*;
use crate::error::OrigamiError;
use rand::RngExt;

/// Position at or past which the point has reached its goal.
const GOAL: f32 = 1.0;

/// A point on a line: starts uniformly in [-0.5, 0), each action (clipped to [-1, 1]) moves it
/// by that much, reaching `GOAL` terminates, and the reward is the new position. From any start
/// two steps of +1 terminate and one does not, which the tests rely on.
struct PointEnv {
    obs_space: Space,
    act_space: BoxSpace,
    rng: EnvRng,
    x: f32,
    guard: EpisodeGuard,
}

impl PointEnv {
    fn new() -> Self {
        Self {
            obs_space: Space::Box(BoxSpace::cube(1, -3.0, 3.0).unwrap()),
            act_space: BoxSpace::cube(1, -1.0, 1.0).unwrap(),
            rng: env_rng(0),
            x: 0.0,
            guard: EpisodeGuard::new(),
        }
    }

    fn limited(max_steps: usize) -> TimeLimit<PointEnv> {
        TimeLimit::new(PointEnv::new(), max_steps).unwrap()
    }

    fn info(&self) -> Info {
        Info {
            true_q: Some(vec![f64::from(self.x)]),
            ..Info::default()
        }
    }
}

impl Env for PointEnv {
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }

    fn reset(&mut self, seed: Option<u64>) -> crate::Result<(Observation, Info)> {
        if let Some(seed) = seed {
            self.rng = env_rng(seed);
        }
        self.x = self.rng.random_range(-0.5..0.0);
        self.guard.start();
        Ok((Observation::Vector(vec![self.x]), self.info()))
    }

    fn step(&mut self, action: &[f32]) -> crate::Result<Step> {
        self.guard.check_step(&self.act_space, action)?;
        self.x += self.act_space.clip(action)[0];
        let terminated = self.x >= GOAL;
        self.guard.record(terminated, false);
        let mut info = self.info().with_extra("dist", f64::from(GOAL - self.x));
        info.success = terminated;
        Ok(Step {
            obs: Observation::Vector(vec![self.x]),
            reward: f64::from(self.x),
            terminated,
            truncated: false,
            info,
        })
    }
}

fn x_of(obs: &Observation) -> f32 {
    obs.as_vector().unwrap()[0]
}

fn is_env_error(r: crate::Result<impl std::fmt::Debug>) -> bool {
    matches!(r, Err(OrigamiError::Env(_)))
}

fn is_invalid(r: crate::Result<impl std::fmt::Debug>) -> bool {
    matches!(r, Err(OrigamiError::InvalidInput(_)))
}

#[test]
fn reaching_the_goal_terminates_and_then_step_is_refused() {
    let mut env = PointEnv::new();
    let (obs, info) = env.reset(Some(5)).unwrap();
    let x0 = x_of(&obs);
    assert!((-0.5..0.0).contains(&x0));
    assert!(env.observation_space().contains(&obs));
    assert_eq!(info.true_q, Some(vec![f64::from(x0)]));

    let s1 = env.step(&[1.0]).unwrap();
    assert!(!s1.done() && !s1.info.success);
    // An action past the bounds is clipped, not refused.
    let s2 = env.step(&[7.0]).unwrap();
    assert_eq!(x_of(&s2.obs), x0 + 1.0 + 1.0);
    assert!(s2.terminated && !s2.truncated && s2.info.success);
    assert_eq!(
        s2.info.extra("dist"),
        Some(f64::from(GOAL - (x0 + 1.0 + 1.0)))
    );
    assert!(is_env_error(env.step(&[0.0])));
    env.reset(None).unwrap();
    assert!(env.step(&[0.0]).is_ok());
}

#[test]
fn time_limit_truncates_without_terminating() {
    let mut env = PointEnv::limited(3);
    env.reset(Some(1)).unwrap();
    for t in 1..=2 {
        let s = env.step(&[0.0]).unwrap();
        assert!(!s.done(), "step {t}");
        assert_eq!(env.elapsed_steps(), t);
    }
    let last = env.step(&[0.0]).unwrap();
    assert!(last.truncated && !last.terminated);
    assert!(is_env_error(env.step(&[0.0])));
    env.reset(None).unwrap();
    assert_eq!(env.elapsed_steps(), 0);
    assert!(!env.step(&[0.0]).unwrap().done());
}

#[test]
fn goal_on_the_last_allowed_step_is_both_terminated_and_truncated() {
    let mut env = PointEnv::limited(2);
    env.reset(Some(2)).unwrap();
    env.step(&[1.0]).unwrap();
    let last = env.step(&[1.0]).unwrap();
    assert!(last.terminated && last.truncated);
}

#[test]
fn misuse_is_an_error_and_leaves_the_env_usable() {
    let mut bare = PointEnv::new();
    assert!(is_env_error(bare.step(&[0.0])));
    let mut env = PointEnv::limited(3);
    assert!(is_env_error(env.step(&[0.0])));

    let x0 = x_of(&env.reset(Some(9)).unwrap().0);
    assert!(is_invalid(env.step(&[])));
    assert!(is_invalid(env.step(&[0.5, 0.5])));
    assert!(is_invalid(env.step(&[f32::NAN])));
    assert!(is_invalid(env.step(&[f32::NEG_INFINITY])));
    // Refused steps neither moved the point nor used up the time limit.
    assert_eq!(env.elapsed_steps(), 0);
    let s = env.step(&[0.5]).unwrap();
    assert_eq!(x_of(&s.obs), x0 + 0.5);
}

/// Positions of a full episode driven by actions drawn from `action_seed`.
fn rollout(env: &mut impl Env, seed: Option<u64>, action_seed: u64) -> Vec<f32> {
    let mut actions = env_rng(action_seed);
    let (obs, _) = env.reset(seed).unwrap();
    let mut xs = vec![x_of(&obs)];
    loop {
        let a = env.action_space().sample(&mut actions);
        let s = env.step(&a).unwrap();
        xs.push(x_of(&s.obs));
        if s.done() {
            return xs;
        }
    }
}

#[test]
fn same_seed_same_episode_other_seed_other_episode() {
    let a = rollout(&mut PointEnv::limited(6), Some(42), 7);
    let b = rollout(&mut PointEnv::limited(6), Some(42), 7);
    assert_eq!(a, b);
    assert!(a.len() > 2);
    let c = rollout(&mut PointEnv::limited(6), Some(43), 7);
    assert_ne!(a[0], c[0]);

    // A reseed in the middle of a stream restarts it exactly.
    let mut env = PointEnv::limited(6);
    rollout(&mut env, Some(1), 0);
    assert_eq!(rollout(&mut env, Some(42), 7), a);
}

#[test]
fn reset_without_seed_continues_the_stream() {
    let mut env = PointEnv::new();
    let first = x_of(&env.reset(Some(3)).unwrap().0);
    let second = x_of(&env.reset(None).unwrap().0);
    assert_ne!(first, second);
    let mut again = PointEnv::new();
    assert_eq!(x_of(&again.reset(Some(3)).unwrap().0), first);
    assert_eq!(x_of(&again.reset(None).unwrap().0), second);
}

#[test]
fn vec_reset_gives_env_i_seed_plus_i() {
    let mut venv =
        SyncVecEnv::new(vec![PointEnv::new(), PointEnv::new(), PointEnv::new()]).unwrap();
    let reset = venv.reset(Some(100)).unwrap();
    for (i, obs) in reset.obs.iter().enumerate() {
        let (alone, _) = PointEnv::new().reset(Some(100 + i as u64)).unwrap();
        assert_eq!(obs, &alone, "env {i}");
    }
    assert_eq!(reset.flat_obs().unwrap().len(), 3);
    assert_eq!(reset.infos.len(), 3);
}

#[test]
fn vec_auto_reset_hands_back_final_and_first_observations() {
    let mut venv = SyncVecEnv::new(vec![PointEnv::limited(3), PointEnv::limited(3)]).unwrap();
    let reset = venv.reset(Some(7)).unwrap();
    let (x0, y0) = (x_of(&reset.obs[0]), x_of(&reset.obs[1]));
    // What each env's next episode must start at: its own stream, continued.
    let next_start = |seed| {
        let mut e = PointEnv::new();
        e.reset(Some(seed)).unwrap();
        x_of(&e.reset(None).unwrap().0)
    };

    // Env 0 pushes right (terminates on step 2); env 1 stays put (truncated after step 3).
    let s1 = venv.step(&[1.0, 0.0]).unwrap();
    assert!(
        s1.envs
            .iter()
            .all(|e| !e.done() && e.final_observation.is_none())
    );
    assert_eq!(s1.finished_episodes().count(), 0);
    assert_eq!(s1.flat_next_obs().unwrap(), s1.flat_obs().unwrap());

    let s2 = venv.step(&[1.0, 0.0]).unwrap();
    let e0 = &s2.envs[0];
    assert!(e0.terminated && !e0.truncated);
    assert_eq!(
        e0.final_observation,
        Some(Observation::Vector(vec![x0 + 1.0 + 1.0]))
    );
    assert_eq!(e0.next_obs(), &Observation::Vector(vec![x0 + 1.0 + 1.0]));
    let final_info = e0.final_info.as_ref().unwrap();
    assert!(final_info.success);
    assert_eq!(final_info.true_q, Some(vec![f64::from(x0 + 1.0 + 1.0)]));
    assert_eq!(x_of(&e0.obs), next_start(7));
    assert!(!e0.info.success, "info is the new episode's reset info");
    assert_eq!(e0.reward, f64::from(x0 + 1.0 + 1.0));
    let stats = e0.episode.unwrap();
    assert_eq!(stats.length, 2);
    assert!((stats.episode_return - f64::from((x0 + 1.0) + (x0 + 1.0 + 1.0))).abs() < 1e-6);
    assert!(!s2.envs[1].done());

    let s3 = venv.step(&[0.0, 0.0]).unwrap();
    assert!(!s3.envs[0].done(), "env 0's new episode runs on");
    let e1 = &s3.envs[1];
    assert!(e1.truncated && !e1.terminated);
    assert_eq!(e1.final_observation, Some(Observation::Vector(vec![y0])));
    assert_eq!(x_of(&e1.obs), next_start(8));
    let stats = e1.episode.unwrap();
    assert_eq!(stats.length, 3);
    assert!((stats.episode_return - 3.0 * f64::from(y0)).abs() < 1e-6);
    assert_eq!(s3.finished_episodes().count(), 1);
}

#[test]
fn vec_episode_stats_restart_with_each_episode() {
    let mut venv = SyncVecEnv::new(vec![PointEnv::limited(2)]).unwrap();
    venv.reset(Some(0)).unwrap();
    let mut lengths = Vec::new();
    for _ in 0..6 {
        lengths.extend(
            venv.step(&[0.0])
                .unwrap()
                .finished_episodes()
                .map(|e| e.length),
        );
    }
    assert_eq!(lengths, [2, 2, 2]);
}

#[test]
fn vec_misuse_is_an_error() {
    let mut venv = SyncVecEnv::new(vec![PointEnv::limited(3), PointEnv::limited(3)]).unwrap();
    assert!(is_env_error(venv.step(&[0.0, 0.0])));
    venv.reset(None).unwrap();
    assert!(is_invalid(venv.step(&[0.0])));
    assert!(is_invalid(venv.step(&[0.0, 0.0, 0.0])));
    assert!(is_invalid(venv.step(&[0.0, f32::NAN])));
    // A refused batch stepped no env, so a whole episode still has three steps.
    for _ in 0..2 {
        assert!(
            venv.step(&[0.0, 0.0])
                .unwrap()
                .finished_episodes()
                .next()
                .is_none()
        );
    }
    assert_eq!(
        venv.step(&[0.0, 0.0]).unwrap().finished_episodes().count(),
        2
    );

    assert!(SyncVecEnv::<PointEnv>::new(vec![]).is_err());
    let mut other = PointEnv::new();
    other.act_space = BoxSpace::cube(1, -2.0, 2.0).unwrap();
    assert!(SyncVecEnv::new(vec![PointEnv::new(), other]).is_err());
}

#[test]
fn boxed_envs_vectorise() {
    let envs: Vec<Box<dyn Env>> = vec![Box::new(PointEnv::new()), Box::new(PointEnv::limited(2))];
    let mut venv = SyncVecEnv::new(envs).unwrap();
    assert_eq!(venv.num_envs(), 2);
    assert_eq!(venv.action_space().dim(), 1);
    venv.reset(Some(1)).unwrap();
    venv.step(&[0.0, 0.0]).unwrap();
    let s = venv.step(&[0.0, 0.0]).unwrap();
    assert!(!s.envs[0].done() && s.envs[1].truncated);
}
