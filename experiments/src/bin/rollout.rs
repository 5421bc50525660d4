//! `rollout`: runs a random or the scripted policy in the simulator and reports returns,
//! successes and throughput (FORMATS.md §6).
//!
//! `rollout --task ruler --obs gt --policy scripted --episodes 100 --seed 0 --json`

use clap::Parser;
use origami_core::OrigamiError;
use origami_core::env::Env;
use origami_sim::{EnvConfig, ScriptedPolicy, Task};
use rand::{RngExt, SeedableRng};
use serde_json::json;
use std::process::ExitCode;
use std::time::Instant;

/// Runs episodes of a simulated task with a random or the scripted policy.
#[derive(Parser)]
#[command(about = "Roll out a random or scripted policy in origami-sim")]
struct Args {
    /// Task: ruler, knife-a, knife-b, knife-c.
    #[arg(long)]
    task: String,
    /// Observation mode: gt, origami or keypoints.
    #[arg(long, default_value = "gt")]
    obs: String,
    /// Policy: random or scripted.
    #[arg(long, default_value = "scripted")]
    policy: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the first episode (episode i gets seed + i) and of the random policy.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Append the root's planar displacement to the observation.
    #[arg(long)]
    root_pose: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

enum Policy {
    Random(Box<rand_chacha::ChaCha8Rng>),
    Scripted(ScriptedPolicy),
}

fn run(args: &Args) -> Result<serde_json::Value, OrigamiError> {
    let task = Task::parse(&args.task)?;
    let mut policy = match args.policy.as_str() {
        "random" => Policy::Random(Box::new(rand_chacha::ChaCha8Rng::seed_from_u64(args.seed))),
        "scripted" => Policy::Scripted(ScriptedPolicy::new()),
        other => {
            return Err(OrigamiError::invalid(format!(
                "--policy {other:?}: expected random or scripted"
            )));
        }
    };
    if args.episodes == 0 {
        return Err(OrigamiError::invalid("--episodes must be at least 1"));
    }
    let mut cfg = EnvConfig::new(task);
    cfg.root_pose_obs = args.root_pose;
    let mut env = origami_sim::perception::make_env(cfg, &args.obs, experiments::tasks::DEMO_SEED)?;
    let mut episodes = Vec::with_capacity(args.episodes);
    let (mut total_steps, mut successes, mut blow_ups) = (0usize, 0usize, 0usize);
    let t0 = Instant::now();
    for e in 0..args.episodes {
        env.reset(Some(args.seed.wrapping_add(e as u64)))?;
        if let Policy::Scripted(p) = &mut policy {
            p.reset();
        }
        let (mut ret, mut steps) = (0.0, 0usize);
        let last = loop {
            let action = match &mut policy {
                Policy::Random(rng) => [0; 3].map(|_| rng.random_range(-1.0f32..=1.0)),
                Policy::Scripted(p) => p.act(&env),
            };
            let s = env.step(&action)?;
            ret += s.reward;
            steps += 1;
            if s.done() {
                break s;
            }
        };
        total_steps += steps;
        successes += usize::from(last.info.success);
        blow_ups += usize::from(last.info.blow_up);
        episodes.push(json!({
            "return": ret,
            "success": last.info.success,
            "steps": steps,
            "blow_up": last.info.blow_up,
            "max_link_error_m": last.info.extra("max_link_error_m"),
        }));
    }
    let secs = t0.elapsed().as_secs_f64();
    Ok(json!({
        "task": task.name(),
        "obs": args.obs,
        "policy": args.policy,
        "seed": args.seed,
        "episodes": episodes,
        "success_rate": successes as f64 / args.episodes as f64,
        "blow_ups": blow_ups,
        "steps_per_s": total_steps as f64 / secs,
        "max_episode_steps": env.config().max_episode_steps,
    }))
}

fn main() -> ExitCode {
    experiments::process_setup();
    let args = Args::parse();
    match run(&args) {
        Ok(report) => {
            if args.json {
                println!("{report}");
            } else {
                println!(
                    "{} / {} / {}: success rate {:.3} over {} episodes, {:.0} control steps/s",
                    report["task"],
                    report["obs"],
                    report["policy"],
                    report["success_rate"].as_f64().unwrap_or(f64::NAN),
                    args.episodes,
                    report["steps_per_s"].as_f64().unwrap_or(f64::NAN),
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("rollout: {e}");
            ExitCode::from(if e.is_bad_input() { 2 } else { 1 })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(task: &str, obs: &str, policy: &str) -> Args {
        Args {
            task: task.into(),
            obs: obs.into(),
            policy: policy.into(),
            episodes: 2,
            seed: 3,
            root_pose: false,
            json: true,
        }
    }

    #[test]
    fn report_has_the_formats_keys_and_one_entry_per_episode() {
        let r = run(&args("knife-b", "gt", "scripted")).unwrap();
        let eps = r["episodes"].as_array().unwrap();
        assert_eq!(eps.len(), 2);
        for e in eps {
            assert!(e["return"].is_f64() && e["success"].is_boolean() && e["steps"].is_u64());
        }
        let rate = r["success_rate"].as_f64().unwrap();
        let solved = eps.iter().filter(|e| e["success"] == true).count();
        assert_eq!(rate, solved as f64 / 2.0);
        assert!(r["steps_per_s"].as_f64().unwrap() > 0.0);
        // Same seed, same episodes.
        let again = run(&args("knife-b", "gt", "scripted")).unwrap();
        assert_eq!(again["episodes"], r["episodes"]);
    }

    #[test]
    fn bad_names_are_bad_input() {
        for a in [
            args("lamp", "gt", "random"),
            args("ruler", "pixels", "random"),
            args("ruler", "gt", "greedy"),
        ] {
            assert!(run(&a).unwrap_err().is_bad_input());
        }
    }
}
