//! End-to-end runs on the point-mass task: SAC learns it, deterministically, and a run stopped
//! after a checkpoint and resumed writes the same curves as one never stopped.

use super::*;
use crate::evaluate::eval_episode_seed;
use crate::point_mass::{PointMass, point_mass};

/// A budget the point mass is learnt in, a few seconds in release.
pub(crate) fn point_mass_config() -> SacConfig {
    SacConfig {
        seed: 3,
        total_steps: 6_000,
        num_envs: 4,
        hidden: vec![64, 64],
        batch_size: 64,
        buffer_size: 20_000,
        learning_starts: 500,
        env_steps_per_update: 2,
        eval_interval: 2_000,
        eval_episodes: 10,
        final_eval_episodes: 50,
        log_interval: 500,
        checkpoint_interval: 2_000,
        ..SacConfig::default()
    }
}

/// The expert's mean return on the evaluation episodes of `seed`.
fn expert_return(seed: u64, episodes: usize) -> f64 {
    let mut env = point_mass(50).unwrap();
    let mut total = 0.0;
    for k in 0..episodes {
        let (obs, _) = env.reset(Some(eval_episode_seed(seed, k))).unwrap();
        let mut o = obs.flatten().unwrap();
        loop {
            let s = env.step(&PointMass::expert_action(&o)).unwrap();
            total += s.reward;
            if s.done() {
                break;
            }
            o = s.obs.flatten().unwrap();
        }
    }
    total / episodes as f64
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap()
}

#[test]
fn sac_learns_the_point_mass_and_a_resumed_run_matches_an_uninterrupted_one() {
    let cfg = point_mass_config();
    let make = |_seed: u64| point_mass(50);
    let root = tempfile::tempdir().unwrap();
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let opts = RunOptions::default();
    let full = run(make, &cfg, &a, &opts).unwrap();

    let expert = expert_return(cfg.seed, cfg.final_eval_episodes);
    eprintln!(
        "point mass: success {} return {} (expert {expert}), {} updates, {:.1} s",
        full.success_rate, full.return_mean, full.updates, full.wall_s
    );
    assert!(full.completed && full.steps == cfg.total_steps);
    assert!(full.success_rate >= 0.9, "success rate {}", full.success_rate);
    assert!(full.return_mean >= expert - 1.0, "return {} vs expert {expert}", full.return_mean);

    // Stop after the checkpoint at 2000 steps (rows up to 3000 written), then resume.
    let stopped = run(
        make,
        &cfg,
        &b,
        &RunOptions {
            stop_after_steps: Some(3_000),
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(!stopped.completed && stopped.steps == 3_000);
    assert!(!b.join("summary.json").exists());
    let resumed = run(
        make,
        &cfg,
        &b,
        &RunOptions {
            resume: true,
            ..RunOptions::default()
        },
    )
    .unwrap();
    for f in ["progress.csv", "eval.csv", "final_eval.json", "config.toml"] {
        assert_eq!(read(&a, f), read(&b, f), "{f} differs after resume");
    }
    assert_eq!(
        (resumed.success_rate, resumed.return_mean, resumed.updates, resumed.episodes),
        (full.success_rate, full.return_mean, full.updates, full.episodes)
    );
    // The final checkpoint's policy evaluates as the run did.
    let (policy, meta) = load_policy(&a).unwrap();
    assert_eq!(meta.progress.step, cfg.total_steps);
    let mut env = point_mass(50).unwrap();
    let again = evaluate(&policy, &mut env, cfg.final_eval_episodes, cfg.seed, 1_000).unwrap();
    assert_eq!(again.success_rate, full.success_rate);
    assert_eq!(again.return_mean, full.return_mean);
    // A used directory is refused unless resumed; a resume of an empty one names the problem.
    assert!(run(make, &cfg, &a, &opts).is_err());
    let e = run(make, &cfg, &root.path().join("c"), &RunOptions { resume: true, ..opts.clone() });
    assert!(e.is_err());
}
