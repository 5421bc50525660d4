//! How far the `origami` observation's Δq̂ is from the simulator's Δq during task episodes:
//! the memoryless scripted policy (which reads the true state, so the episodes are those of
//! the `gt` oracle's expert) acts in the `origami` environment, and every step's Δq̂ is
//! compared with q_goal - q. The model's joint axes may point the other way from the
//! simulator's, so each joint's sign is the one that fits best over all steps. Prints one
//! JSON line: per joint, the sign, the median, 90th and 99th percentiles and largest
//! |Δq̂ - sign Δq| (rad for revolute, m for prismatic joints), and the share of steps off by
//! more than 1 mm or 1 degree. Steps at which the estimator saw too few points
//! and the observation held its last Δq̂ count as they are: the policy acts on that value.
//!
//! `cargo run --release -p experiments --example dq_error -- TASK [EPISODES] [SEED]`

use experiments::tasks::make_env;
use origami_core::env::Env;
use origami_core::env::so101::ARM_OBS_LEN;
use origami_core::{OrigamiError, Result};
use origami_sim::{ScriptedPolicy, Task};

/// The value at quantile `p` (0..=1) of `v`, sorted in place; NaN when empty.
fn quantile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn run(task: &str, episodes: u64, seed: u64) -> Result<serde_json::Value> {
    let task = Task::parse(task)?;
    let mut env = make_env(task, "origami")?;
    let dof = task.object().dof();
    let mut policy = ScriptedPolicy::memoryless();
    // (estimated, true) Δq per joint and step.
    let mut pairs: Vec<Vec<(f64, f64)>> = vec![Vec::new(); dof];
    let (mut steps, mut solved) = (0usize, 0u64);
    for e in 0..episodes {
        let (mut obs, _) = env.reset(Some(seed + e))?;
        policy.reset();
        loop {
            let o = obs.flatten()?;
            let dq_hat = &o[ARM_OBS_LEN..ARM_OBS_LEN + dof];
            let (scene, episode) = env
                .scene()
                .zip(env.episode())
                .ok_or_else(|| OrigamiError::Env("no episode after reset".into()))?;
            let q = scene.object_configuration();
            steps += 1;
            for j in 0..dof {
                pairs[j].push((f64::from(dq_hat[j]), episode.goal_q[j] - q[j]));
            }
            let step = env.step(&policy.act(&env))?;
            if step.info.success {
                solved += 1;
            }
            if step.done() {
                break;
            }
            obs = step.obs;
        }
    }
    let joints: Vec<serde_json::Value> = pairs
        .iter()
        .enumerate()
        .map(|(j, p)| {
            let sign = if p.iter().map(|(a, b)| a * b).sum::<f64>() >= 0.0 {
                1.0
            } else {
                -1.0
            };
            let mut err: Vec<f64> = p.iter().map(|(a, b)| (a - sign * b).abs()).collect();
            let far = match task.object().joints[j].kind {
                origami_sim::JointKind::Prismatic => 1e-3,
                _ => 1f64.to_radians(),
            };
            let off = err.iter().filter(|e| **e > far).count() as f64 / err.len().max(1) as f64;
            serde_json::json!({
                "joint": j,
                "kind": format!("{:?}", task.object().joints[j].kind),
                "sign": sign,
                "median": quantile(&mut err, 0.5),
                "p90": quantile(&mut err, 0.9),
                "p99": quantile(&mut err, 0.99),
                "share_off_by_1mm_or_1deg": off,
                "max": quantile(&mut err, 1.0),
            })
        })
        .collect();
    Ok(serde_json::json!({
        "task": task.name(),
        "episodes": episodes,
        "seed": seed,
        "steps": steps,
        "expert_success_rate": solved as f64 / episodes as f64,
        "joints": joints,
    }))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parsed = match &args[..] {
        [t] => Some((t.clone(), 20, 0)),
        [t, n] => n.parse().ok().map(|n| (t.clone(), n, 0)),
        [t, n, s] => n
            .parse()
            .ok()
            .zip(s.parse().ok())
            .map(|(n, s)| (t.clone(), n, s)),
        _ => None,
    };
    let Some((task, episodes, seed)) = parsed.filter(|p| p.1 > 0) else {
        eprintln!("usage: dq_error TASK [EPISODES >= 1] [SEED]");
        std::process::exit(2);
    };
    match run(&task, episodes, seed) {
        Ok(v) => println!("{v}"),
        Err(e) => {
            eprintln!("dq_error: {e}");
            std::process::exit(if e.is_bad_input() { 2 } else { 1 });
        }
    }
}
