//! `rollout`: runs a random, the scripted or a trained SAC policy in the simulator and reports
//! returns, successes and throughput (FORMATS.md §6), with per-episode diagnostics of what
//! the policy did: how close the fingertip came to the part to push, how much of the joint
//! error it removed, and whether a failure ended at a standstill (the fingertip still for its
//! last 100 steps, counted as `standstill_failures`); `--trace FILE.csv` writes every step
//! (action, fingertip, contact point, errors) for plotting, and `--stochastic` samples a SAC
//! policy's actions as training did instead of taking their mean.
//!
//! `rollout --task ruler --obs gt --policy scripted|memoryless|random|RUN_DIR --episodes 100 --seed 0 --json`;
//! a checkpoint replays on the observation mode, root displacement, link observation and root
//! placement it was trained with unless `--obs`, `--root-pose`, `--link-obs` or `--placement`
//! say otherwise (and then it is refused if they do not fit).

use clap::Parser;
use origami_core::OrigamiError;
use origami_core::env::Env;
use origami_sim::{ScriptedPolicy, Task};
use rand::{RngExt, SeedableRng};
use serde_json::json;
use std::process::ExitCode;
use std::time::Instant;

/// Runs episodes of a simulated task with a random, a scripted or a trained SAC policy.
#[derive(Parser, Clone)]
#[command(about = "Roll out a random, scripted or trained SAC policy in origami-sim")]
struct Args {
    /// Task: ruler, knife-a, knife-b, knife-c.
    #[arg(long)]
    task: String,
    /// Policy: random, scripted, memoryless (the scripted pushes without a state of their own),
    /// smooth (memoryless with a continuous approach),
    /// or a SAC checkpoint / run directory trained on this task (its deterministic action, on
    /// the observation and placement it was trained with unless the flags below differ).
    #[arg(long, default_value = "scripted")]
    policy: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the first episode (episode i gets seed + i) and of the random policy.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    env: experiments::tasks::ReplayEnvArgs,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Write every step of every episode to this CSV file (columns in [`TRACE_HEADER`]).
    #[arg(long, value_name = "FILE.csv")]
    trace: Option<std::path::PathBuf>,
    /// Sample a SAC policy's actions (seeded by --seed) instead of the deterministic mean.
    #[arg(long)]
    stochastic: bool,
    /// The memoryless scripted expert acts the first N steps of every episode, then the
    /// policy (what a jump-start roll-in hands a learner; `guide_horizon` in a SAC config).
    #[arg(long, value_name = "N", default_value_t = 0)]
    roll_in: usize,
}

/// Steps at the end of an episode over which the fingertip's travel is measured.
const STILL_WINDOW: usize = 100;
/// A failed episode whose fingertip's x plus y range over its last [`STILL_WINDOW`] steps is
/// below this ends at a standstill, m: the deterministic policy stuck at a fixed point of its
/// own (an action near 0, or one pressing against the object, the table or the ceiling).
const STILL_M: f64 = 0.005;

/// (max x - min x) + (max y - min y) of fingertip positions, m (0 for none).
fn xy_range_m<'a>(positions: impl IntoIterator<Item = &'a [f64; 3]>) -> f64 {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in positions {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if lo[0] > hi[0] {
        return 0.0;
    }
    (hi[0] - lo[0]) + (hi[1] - lo[1])
}

/// A stricter success than the paper's, also reported: solved with the root turned no more
/// than this from its target (rad). The paper's test bounds only the links' centres of mass,
/// and a knife's two lie about 1 cm apart, so a knife turned far about them still passes
/// (at goal q = 0 any heading does).
const HEADING_TOL_RAD: f64 = 0.1;

/// Columns of `--trace`: positions in the arm base frame, m; `contact_*` is NaN when nothing
/// is left to push; `joint_error` as [`joint_error`].
const TRACE_HEADER: &str = "episode,step,action_x,action_y,action_z,tool_x_m,tool_y_m,tool_z_m,contact_x_m,contact_y_m,contact_z_m,contact_distance_m,joint_error,max_link_error_m,reward,task_reward,success";

enum Policy {
    Random(Box<rand_chacha::ChaCha8Rng>),
    Scripted(ScriptedPolicy),
    /// The policy, and the noise generator when its actions are sampled.
    Sac(
        Box<experiments::tasks::TaskPolicy>,
        Option<Box<rand_chacha::ChaCha8Rng>>,
    ),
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

/// Where the fingertip is now, m (NaN before the first reset).
fn tool_position(env: &origami_sim::SimEnv) -> [f64; 3] {
    env.scene()
        .map_or([f64::NAN; 3], |sc| sc.tool_pose().translation.vector.into())
}

/// Where the fingertip and the contact point are now, and their distance: the state part of
/// a `--trace` row, taken before the step.
fn trace_state(env: &origami_sim::SimEnv) -> [f64; 7] {
    let tool = tool_position(env);
    let c: [f64; 3] = ScriptedPolicy::contact_point(env).map_or([f64::NAN; 3], |c| c.coords.into());
    let d = tool
        .iter()
        .zip(&c)
        .map(|(t, c)| (t - c).powi(2))
        .sum::<f64>()
        .sqrt();
    [tool[0], tool[1], tool[2], c[0], c[1], c[2], d]
}

/// Appends one `--trace` row: the state before the step, the action taken, what it led to.
fn trace_row(
    out: &mut String,
    (episode, step): (usize, usize),
    action: &[f32],
    state: &[f64; 7],
    env: &origami_sim::SimEnv,
    s: &origami_core::env::Step,
) {
    use std::fmt::Write;
    let _ = write!(out, "{episode},{step}");
    for v in action {
        let _ = write!(out, ",{v}");
    }
    for v in state {
        let _ = write!(out, ",{v}");
    }
    let _ = writeln!(
        out,
        ",{},{},{},{},{}",
        joint_error(env),
        s.info.extra("max_link_error_m").unwrap_or(f64::NAN),
        s.reward,
        s.info.task_reward(s.reward),
        u8::from(s.info.success)
    );
}

fn run(args: &Args) -> Result<serde_json::Value, OrigamiError> {
    let task = Task::parse(&args.task)?;
    let max = origami_rl::evaluate::MAX_EVAL_EPISODES;
    if args.episodes == 0 || args.episodes > max {
        return Err(OrigamiError::invalid(format!(
            "--episodes {}: must be between 1 and {max}",
            args.episodes
        )));
    }
    // The trace is written after every episode has run: a path it cannot take fails first.
    if let Some(path) = &args.trace {
        origami_core::fsutil::check_output_file(path)?;
    }
    if args.stochastic
        && matches!(
            args.policy.as_str(),
            "random" | "scripted" | "memoryless" | "smooth"
        )
    {
        return Err(OrigamiError::invalid(format!(
            "--stochastic samples a SAC policy; --policy {} has nothing to sample",
            args.policy
        )));
    }
    let mut policy = match args.policy.as_str() {
        "random" => Policy::Random(Box::new(rand_chacha::ChaCha8Rng::seed_from_u64(args.seed))),
        "scripted" => Policy::Scripted(ScriptedPolicy::new()),
        "memoryless" => Policy::Scripted(ScriptedPolicy::memoryless()),
        "smooth" => Policy::Scripted(ScriptedPolicy::smooth()),
        path => Policy::Sac(
            Box::new(experiments::tasks::load_task_policy(
                std::path::Path::new(path),
                task,
            )?),
            args.stochastic
                .then(|| Box::new(rand_chacha::ChaCha8Rng::seed_from_u64(args.seed))),
        ),
    };
    let saved = match &policy {
        Policy::Sac(p, _) => Some(p.as_ref()),
        _ => None,
    };
    let replay = args.env.make_env(task, saved)?;
    let report_keys = replay.report_keys();
    let mut env = replay.env;
    let mut guide = ScriptedPolicy::memoryless();
    let mut trace = args.trace.as_ref().map(|_| format!("{TRACE_HEADER}\n"));
    let mut episodes = Vec::with_capacity(args.episodes);
    let mut returns = Vec::with_capacity(args.episodes);
    let (mut total_steps, mut successes, mut blow_ups) = (0usize, 0usize, 0usize);
    let mut off_tables = 0usize;
    let mut heading_successes = 0usize;
    let mut standstills = 0usize;
    let mut tool_window = std::collections::VecDeque::with_capacity(STILL_WINDOW);
    let t0 = Instant::now();
    for e in 0..args.episodes {
        let (mut obs, _) = env.reset(Some(args.seed.wrapping_add(e as u64)))?;
        if let Policy::Scripted(p) = &mut policy {
            p.reset();
        }
        let (mut ret, mut steps) = (0.0, 0usize);
        let start_error = joint_error(&env);
        let mut closest_m = contact_distance_m(&env);
        tool_window.clear();
        let last = loop {
            let action: Vec<f32> = match &mut policy {
                _ if steps < args.roll_in => guide.act(&env).to_vec(),
                Policy::Random(rng) => (0..3).map(|_| rng.random_range(-1.0f32..=1.0)).collect(),
                Policy::Scripted(p) => p.act(&env).to_vec(),
                Policy::Sac(p, None) => p.sac.act(&obs.flatten()?, 1, None)?,
                Policy::Sac(p, Some(rng)) => {
                    let noise: Vec<f32> = (0..p.sac.act_dim())
                        .map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))
                        .collect();
                    p.sac.act(&obs.flatten()?, 1, Some(&noise))?
                }
            };
            // The contact point is worked out only for a trace: the window needs the tool alone.
            let state = trace.as_ref().map(|_| trace_state(&env));
            if tool_window.len() == STILL_WINDOW {
                tool_window.pop_front();
            }
            tool_window.push_back(tool_position(&env));
            let s = env.step(&action)?;
            if let (Some(out), Some(state)) = (trace.as_mut(), &state) {
                trace_row(out, (e, steps), &action, state, &env, &s);
            }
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
        let heading_rad = last.info.extra("root_angle_error_rad").unwrap_or(f64::NAN);
        heading_successes += usize::from(last.info.success && heading_rad <= HEADING_TOL_RAD);
        blow_ups += usize::from(last.info.blow_up);
        let off_table = last.info.off_table();
        off_tables += usize::from(off_table);
        let still_m = xy_range_m(&tool_window);
        standstills += usize::from(!last.info.success && !last.info.blow_up && still_m < STILL_M);
        returns.push(ret);
        episodes.push(json!({
            "return": ret,
            "success": last.info.success,
            "steps": steps,
            "blow_up": last.info.blow_up,
            "off_table": off_table,
            "max_link_error_m": last.info.extra("max_link_error_m"),
            "root_position_error_m": last.info.extra("root_position_error_m"),
            "root_angle_error_rad": heading_rad,
            "closest_contact_m": closest_m,
            "joint_error_start": start_error,
            "joint_error_end": end_error,
            "tool_xy_range_last_100_m": still_m,
            // Where the fingertip was as the last action was taken (the last trace row's).
            "tool_z_end_m": tool_window.back().map_or(f64::NAN, |p| p[2]),
        }));
    }
    let secs = t0.elapsed().as_secs_f64();
    let (return_mean, return_std) = origami_rl::evaluate::mean_std(&returns);
    if let (Some(path), Some(rows)) = (&args.trace, &trace) {
        origami_core::fsutil::write_atomic(path, rows.as_bytes())?;
    }
    let mut report = json!({
        "task": task.name(),
        "policy": args.policy,
        "seed": args.seed,
        "roll_in": args.roll_in,
        "episodes": episodes,
        "success_rate": successes as f64 / args.episodes as f64,
        "success_heading_rate": heading_successes as f64 / args.episodes as f64,
        "heading_tolerance_rad": HEADING_TOL_RAD,
        "return_mean": return_mean,
        "return_std": return_std,
        "blow_ups": blow_ups,
        "off_tables": off_tables,
        "standstill_failures": standstills,
        "steps_per_s": total_steps as f64 / secs,
        "max_episode_steps": env.config().max_episode_steps,
    });
    if let Some(m) = report.as_object_mut() {
        m.extend(report_keys);
    }
    Ok(report)
}

fn main() -> ExitCode {
    experiments::process_setup();
    let args = experiments::parse_args::<Args>("rollout");
    match run(&args) {
        Ok(report) => {
            if args.json {
                println!("{report}");
            } else {
                println!(
                    "{} / {} / {}: success rate {:.3} over {} episodes, mean return {:.2} +- {:.2}, {:.0} control steps/s",
                    report["task"],
                    report["obs"],
                    report["policy"],
                    report["success_rate"].as_f64().unwrap_or(f64::NAN),
                    args.episodes,
                    report["return_mean"].as_f64().unwrap_or(f64::NAN),
                    report["return_std"].as_f64().unwrap_or(f64::NAN),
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
            policy: policy.into(),
            episodes: 2,
            seed: 3,
            env: experiments::tasks::ReplayEnvArgs {
                obs: Some(obs.into()),
                ..Default::default()
            },
            json: true,
            trace: None,
            stochastic: false,
            roll_in: 0,
        }
    }

    #[test]
    fn a_roll_in_longer_than_the_episodes_is_the_memoryless_expert_throughout() {
        let expert = run(&args("knife-b", "gt", "memoryless")).unwrap();
        let mut a = args("knife-b", "gt", "random");
        a.roll_in = 1_000;
        let guided = run(&a).unwrap();
        assert_eq!(guided["episodes"], expert["episodes"]);
        assert_eq!(guided["roll_in"], 1_000);
        // After a one-step roll-in the random policy acts: other episodes.
        a.roll_in = 1;
        assert_ne!(run(&a).unwrap()["episodes"], expert["episodes"]);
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
        let square = eps
            .iter()
            .filter(|e| e["success"] == true && e["root_angle_error_rad"].as_f64().unwrap() <= 0.1)
            .count();
        assert_eq!(
            r["success_heading_rate"].as_f64().unwrap(),
            square as f64 / 2.0
        );
        let rets: Vec<f64> = eps.iter().map(|e| e["return"].as_f64().unwrap()).collect();
        let mean = (rets[0] + rets[1]) / 2.0;
        assert!((r["return_mean"].as_f64().unwrap() - mean).abs() < 1e-9);
        let std = (rets[0] - rets[1]).abs() / 2.0;
        assert!((r["return_std"].as_f64().unwrap() - std).abs() < 1e-9);
        assert!(r["steps_per_s"].as_f64().unwrap() > 0.0);
        // Same seed, same episodes.
        let again = run(&args("knife-b", "gt", "scripted")).unwrap();
        assert_eq!(again["episodes"], r["episodes"]);
    }

    #[test]
    fn the_trace_has_one_consistent_row_per_step() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("trace.csv");
        let mut a = args("knife-a", "gt", "scripted");
        a.trace = Some(path.clone());
        let r = run(&a).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(TRACE_HEADER));
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        let eps = r["episodes"].as_array().unwrap();
        let steps: u64 = eps.iter().map(|e| e["steps"].as_u64().unwrap()).sum();
        assert_eq!(rows.len() as u64, steps);
        let width = TRACE_HEADER.split(',').count();
        for row in &rows {
            assert_eq!(row.len(), width);
            // contact_distance_m is the distance of the two points in the same row.
            let d = ((row[5] - row[8]).powi(2)
                + (row[6] - row[9]).powi(2)
                + (row[7] - row[10]).powi(2))
            .sqrt();
            assert!(row[11].is_nan() || (row[11] - d).abs() < 1e-9, "{row:?}");
        }
        // Per episode: steps numbered from 0, the return is the sum of the rewards, the
        // last row's success is the episode's, and the fingertip's travel is that of the
        // last 100 rows.
        for (k, e) in eps.iter().enumerate() {
            let mine: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] == k as f64).collect();
            assert_eq!(mine.len() as u64, e["steps"].as_u64().unwrap());
            assert!(mine.iter().enumerate().all(|(t, r)| r[1] == t as f64));
            let ret: f64 = mine.iter().map(|r| r[14]).sum();
            assert!((ret - e["return"].as_f64().unwrap()).abs() < 1e-6);
            assert_eq!(mine.last().unwrap()[16] == 1.0, e["success"] == true);
            let tail = &mine[mine.len().saturating_sub(100)..];
            let range = |c: usize| {
                let v = tail.iter().map(|r| r[c]);
                v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
            };
            let travel = e["tool_xy_range_last_100_m"].as_f64().unwrap();
            assert!((travel - (range(5) + range(6))).abs() < 1e-12, "{travel}");
            assert_eq!(e["tool_z_end_m"].as_f64(), Some(tail.last().unwrap()[7]));
        }
        let still = eps
            .iter()
            .filter(|e| {
                e["success"] == false
                    && e["blow_up"] == false
                    && e["tool_xy_range_last_100_m"].as_f64().unwrap() < 0.005
            })
            .count();
        assert_eq!(r["standstill_failures"].as_u64(), Some(still as u64));
    }

    #[test]
    fn a_sac_policy_is_deterministic_unless_sampled_and_then_seeded() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("run");
        experiments::tasks::tiny_sac_run(Task::KnifeA, "gt", &run_dir).unwrap();
        let actions = |stochastic: bool, seed: u64| {
            let path = dir.path().join(format!("{stochastic}-{seed}.csv"));
            let a = Args {
                policy: run_dir.to_str().unwrap().into(),
                episodes: 1,
                trace: Some(path.clone()),
                stochastic,
                seed,
                ..args("knife-a", "gt", "")
            };
            run(&a).unwrap();
            let text = std::fs::read_to_string(path).unwrap();
            text.lines()
                .skip(1)
                .map(|l| l.split(',').skip(2).take(3).collect::<Vec<_>>().join(","))
                .collect::<Vec<_>>()
        };
        let mean = actions(false, 4);
        assert_eq!(mean, actions(false, 4));
        let sampled = actions(true, 4);
        assert_eq!(sampled, actions(true, 4));
        assert_ne!(sampled, mean);
        assert_ne!(sampled, actions(true, 5));
    }

    #[test]
    fn a_checkpoint_replays_on_its_own_observation_and_placement_unless_told_otherwise() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("run");
        let opts = experiments::tasks::EnvOptions {
            root_pose_obs: true,
            placement: origami_sim::PlacementKind::Fixed,
            ..experiments::tasks::EnvOptions::PAPER
        };
        experiments::tasks::tiny_sac_run_with(Task::KnifeB, "gt", opts, &run_dir).unwrap();
        let silent = Args {
            policy: run_dir.to_str().unwrap().into(),
            env: Default::default(),
            ..args("knife-b", "", "")
        };
        let r = run(&silent).unwrap();
        assert_eq!(r["obs"], "gt");
        assert_eq!(r["root_pose_obs"], true);
        assert_eq!(r["link_obs"], false);
        assert_eq!(r["placement"], "fixed");
        // The same episodes as with the flags the run was trained with spelt out.
        let spelt = Args {
            env: experiments::tasks::ReplayEnvArgs {
                obs: Some("gt".into()),
                root_pose: Some(true),
                link_obs: Some(false),
                placement: Some(origami_sim::PlacementKind::Fixed),
            },
            ..silent.clone()
        };
        assert_eq!(run(&spelt).unwrap()["episodes"], r["episodes"]);
        // A flag that contradicts the run is refused, naming the flag that fits.
        for (env, says) in [
            (
                experiments::tasks::ReplayEnvArgs {
                    placement: Some(origami_sim::PlacementKind::Random),
                    ..Default::default()
                },
                "--placement fixed",
            ),
            (
                experiments::tasks::ReplayEnvArgs {
                    root_pose: Some(false),
                    ..Default::default()
                },
                "--root-pose=true",
            ),
            (
                experiments::tasks::ReplayEnvArgs {
                    obs: Some("keypoints".into()),
                    ..Default::default()
                },
                "--obs gt",
            ),
        ] {
            let e = run(&Args {
                env,
                ..silent.clone()
            })
            .unwrap_err();
            assert!(e.is_bad_input() && e.to_string().contains(says), "{e}");
        }
    }

    #[test]
    fn the_xy_range_adds_the_x_and_y_spans_and_ignores_z() {
        let pts = [[0.1, -0.2, 5.0], [0.13, -0.19, -3.0], [0.11, -0.25, 0.0]];
        assert!((xy_range_m(&pts) - (0.03 + 0.06)).abs() < 1e-12);
        assert_eq!(xy_range_m(&pts[..1]), 0.0);
        assert_eq!(xy_range_m(&[]), 0.0);
    }

    #[test]
    fn bad_names_are_bad_input() {
        for a in [
            args("lamp", "gt", "random"),
            args("ruler", "pixels", "random"),
            args("ruler", "gt", "greedy"),
            Args {
                stochastic: true,
                ..args("ruler", "gt", "scripted")
            },
        ] {
            assert!(run(&a).unwrap_err().is_bad_input());
        }
    }
}
