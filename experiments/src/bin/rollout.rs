//! `rollout`: runs a random, the scripted or a trained SAC policy in the simulator and reports
//! returns, successes and throughput (FORMATS.md §6), with per-episode diagnostics of what
//! the policy did: how close the fingertip came to the part to push and how much of the
//! joint error it removed.
//!
//! `rollout --task ruler --obs gt --policy scripted|random|RUN_DIR --episodes 100 --seed 0 --json`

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
    /// Policy: random, scripted, or a SAC checkpoint / run directory trained on this task and
    /// observation mode (its deterministic action).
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
    Sac(Box<origami_rl::Sac>),
}

/// The largest joint error |q_goal - q| of the object, unweighted: m for a prismatic joint,
/// rad for a revolute one (as the env's Δq).
fn joint_error(env: &origami_sim::SimEnv) -> f64 {
    match (env.scene(), env.episode()) {
        (Some(s), Some(e)) => s
            .object_configuration()
            .iter()
            .zip(&e.goal_q)
            .map(|(q, g)| (g - q).abs())
            .fold(0.0, f64::max),
        _ => f64::NAN,
    }
}

/// Distance from the fingertip to where it would touch the part to push next, m (NaN when
/// nothing is left to push).
fn contact_distance_m(env: &origami_sim::SimEnv) -> f64 {
    match (env.scene(), ScriptedPolicy::contact_point(env)) {
        (Some(s), Some(c)) => (s.tool_pose().translation.vector - c.coords).norm(),
        _ => f64::NAN,
    }
}

fn run(args: &Args) -> Result<serde_json::Value, OrigamiError> {
    let task = Task::parse(&args.task)?;
    if args.episodes == 0 {
        return Err(OrigamiError::invalid("--episodes must be at least 1"));
    }
    let mut cfg = EnvConfig::new(task);
    cfg.root_pose_obs = args.root_pose;
    let mut env = origami_sim::perception::make_env(cfg, &args.obs, experiments::tasks::DEMO_SEED)?;
    let mut policy = match args.policy.as_str() {
        "random" => Policy::Random(Box::new(rand_chacha::ChaCha8Rng::seed_from_u64(args.seed))),
        "scripted" => Policy::Scripted(ScriptedPolicy::new()),
        path => Policy::Sac(Box::new(experiments::tasks::load_task_policy(
            std::path::Path::new(path),
            task,
            &args.obs,
            &env,
        )?)),
    };
    let mut episodes = Vec::with_capacity(args.episodes);
    let (mut total_steps, mut successes, mut blow_ups) = (0usize, 0usize, 0usize);
    let t0 = Instant::now();
    for e in 0..args.episodes {
        let (mut obs, _) = env.reset(Some(args.seed.wrapping_add(e as u64)))?;
        if let Policy::Scripted(p) = &mut policy {
            p.reset();
        }
        let (mut ret, mut steps) = (0.0, 0usize);
        let start_error = joint_error(&env);
        let mut closest_m = contact_distance_m(&env);
        let last = loop {
            let action: Vec<f32> = match &mut policy {
                Policy::Random(rng) => (0..3).map(|_| rng.random_range(-1.0f32..=1.0)).collect(),
                Policy::Scripted(p) => p.act(&env).to_vec(),
                Policy::Sac(sac) => sac.act(&obs.flatten()?, 1, None)?,
            };
            let s = env.step(&action)?;
            ret += s.reward;
            steps += 1;
            closest_m = closest_m.min(contact_distance_m(&env));
            if s.done() {
                break s;
            }
            obs = s.obs;
        };
        let end_error = joint_error(&env);
        total_steps += steps;
        successes += usize::from(last.info.success);
        blow_ups += usize::from(last.info.blow_up);
        episodes.push(json!({
            "return": ret,
            "success": last.info.success,
            "steps": steps,
            "blow_up": last.info.blow_up,
            "max_link_error_m": last.info.extra("max_link_error_m"),
            "closest_contact_m": closest_m,
            "joint_error_start": start_error,
            "joint_error_end": end_error,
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
