//! The evaluation protocol: the deterministic policy (`tanh` of the mean) on seeded episodes.

use crate::collector::splitmix64;
use crate::sac::Sac;
use origami_core::env::Env;
#[cfg(doc)]
use origami_core::env::Info;
use origami_core::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};

/// One evaluation episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Undiscounted return of the task's own reward ([`Info::task_reward`]: without a
    /// training-only shaping term), so that runs shaped differently compare.
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// The task reported success at some step.
    pub success: bool,
    /// Steps taken.
    pub steps: usize,
    /// The episode ended in a physics blow-up (its return stops short there).
    #[serde(default)]
    pub blow_up: bool,
    /// The episode was truncated as an object link left the table (`off_table` extra).
    #[serde(default)]
    pub off_table: bool,
}

/// The result of [`evaluate`]; serialises as the `evaluate --json` output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Every episode, in seed order.
    pub episodes: Vec<EpisodeResult>,
    /// Fraction of successful episodes.
    pub success_rate: f64,
    /// Mean return.
    #[serde(rename = "return")]
    pub return_mean: f64,
    /// Standard deviation of the return (population).
    pub return_std: f64,
    /// Seed the episodes' seeds derive from.
    pub seed: u64,
    /// Episodes that ended in a physics blow-up.
    #[serde(default)]
    pub blow_ups: usize,
    /// Episodes truncated with an object link off the table.
    #[serde(default)]
    pub off_tables: usize,
}

/// Most episodes one evaluation runs (its results are kept per episode; a count beyond any
/// use would only exhaust memory).
pub const MAX_EVAL_EPISODES: usize = 1_000_000;

/// The reset seed of evaluation episode `k` under `seed`: the same episodes for every policy
/// evaluated with the same seed.
pub fn eval_episode_seed(seed: u64, k: usize) -> u64 {
    splitmix64(splitmix64(seed ^ 0x6576_616c_7561_7465) ^ k as u64)
}

/// Runs `episodes` episodes of the deterministic policy of `sac` in `env`; an episode longer
/// than `max_steps` is an error (an environment without a time limit would never end).
pub fn evaluate<E: Env>(
    sac: &Sac,
    env: &mut E,
    episodes: usize,
    seed: u64,
    max_steps: usize,
) -> Result<EvalResult> {
    if episodes == 0 {
        return Err(OrigamiError::invalid("evaluation of 0 episodes"));
    }
    if episodes > MAX_EVAL_EPISODES {
        return Err(OrigamiError::invalid(format!(
            "evaluation of {episodes} episodes: at most {MAX_EVAL_EPISODES}"
        )));
    }
    let dim = env
        .observation_space()
        .flat_dim()
        .ok_or_else(|| OrigamiError::invalid("evaluation needs vector observations"))?;
    if dim != sac.obs_dim() || env.action_space().dim() != sac.act_dim() {
        return Err(OrigamiError::invalid(format!(
            "policy of {} -> {} values cannot act in an environment of {} -> {}",
            sac.obs_dim(),
            sac.act_dim(),
            dim,
            env.action_space().dim()
        )));
    }
    let mut out = Vec::with_capacity(episodes);
    for k in 0..episodes {
        let (mut obs, info) = env.reset(Some(eval_episode_seed(seed, k)))?;
        let mut r = EpisodeResult {
            episode_return: 0.0,
            success: info.success,
            steps: 0,
            blow_up: false,
            off_table: false,
        };
        loop {
            let action = sac.act(&obs.flatten()?, 1, None)?;
            let s = env.step(&action)?;
            r.episode_return += s.info.task_reward(s.reward);
            r.success |= s.info.success;
            r.steps += 1;
            if s.done() {
                r.blow_up = s.info.blow_up;
                r.off_table = s.info.off_table();
                break;
            }
            if r.steps >= max_steps {
                return Err(OrigamiError::Env(format!(
                    "evaluation episode {k} ran {max_steps} steps without ending: wrap the environment in a TimeLimit"
                )));
            }
            obs = s.obs;
        }
        out.push(r);
    }
    let n = out.len() as f64;
    let (mean, std) = mean_std(&out.iter().map(|e| e.episode_return).collect::<Vec<_>>());
    Ok(EvalResult {
        success_rate: out.iter().filter(|e| e.success).count() as f64 / n,
        return_mean: mean,
        return_std: std,
        blow_ups: out.iter().filter(|e| e.blow_up).count(),
        off_tables: out.iter().filter(|e| e.off_table).count(),
        episodes: out,
        seed,
    })
}

/// Mean and population standard deviation of `values` (NaN for none): how returns are
/// summarised over episodes and seeds.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let m = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SacConfig;
    use crate::point_mass::MapStep;
    use crate::point_mass::point_mass;
    use origami_core::env::{OFF_TABLE, Step, TASK_REWARD};
    use rand::SeedableRng;

    /// The point mass with a training-only bonus of 1 per step on top of its reward, which
    /// it reports as the task reward the way a shaped environment does.
    fn shaped(s: &mut Step) {
        s.info.set_extra(TASK_REWARD, s.reward);
        s.reward += 1.0;
    }

    #[test]
    fn mean_std_is_the_population_moments_and_nan_for_nothing() {
        let (m, sd) = mean_std(&[1.0, 3.0, 8.0]);
        assert!((m - 4.0).abs() < 1e-12);
        assert!((sd - (26.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_std(&[2.5]), (2.5, 0.0));
        let (m, sd) = mean_std(&[]);
        assert!(m.is_nan() && sd.is_nan());
    }

    #[test]
    fn evaluation_returns_score_the_task_reward_not_the_shaping() {
        let cfg = SacConfig {
            hidden: vec![16, 16],
            ..SacConfig::default()
        };
        let mut plain = point_mass(30).unwrap();
        let space = plain.action_space().clone();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let dev = cfg.backend.device().unwrap();
        let sac = Sac::new(&cfg, 4, &space, &dev, &mut rng).unwrap();
        let a = evaluate(&sac, &mut plain, 3, 9, 100).unwrap();
        let b = evaluate(
            &sac,
            &mut MapStep(point_mass(30).unwrap(), shaped),
            3,
            9,
            100,
        )
        .unwrap();
        assert_eq!(a, b);
        // Without the extra the bonus would count: +1 for every step taken.
        assert!(a.episodes.iter().all(|e| e.steps > 0));
        assert_eq!((a.blow_ups, a.off_tables), (0, 0));

        // An environment whose every first step pushes the object off: each episode is one
        // step, counted as off the table, not as a blow-up.
        fn falls_off(s: &mut Step) {
            s.info.set_extra(OFF_TABLE, 1.0);
            s.truncated = true;
        }
        let c = evaluate(
            &sac,
            &mut MapStep(point_mass(30).unwrap(), falls_off),
            4,
            9,
            100,
        )
        .unwrap();
        assert!(
            c.episodes
                .iter()
                .all(|e| e.steps == 1 && e.off_table && !e.blow_up)
        );
        assert_eq!((c.blow_ups, c.off_tables), (0, 4));
        // A count beyond any use is refused before anything is allocated.
        let e = evaluate(&sac, &mut plain, usize::MAX, 9, 100).unwrap_err();
        assert!(e.to_string().contains("at most"), "{e}");
    }
}
