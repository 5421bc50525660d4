//! End-to-end runs on the point-mass task: SAC learns it, deterministically, and a run stopped
//! after a checkpoint and resumed writes the same curves as one never stopped.

use super::*;
use crate::evaluate::eval_episode_seed;
use crate::point_mass::{PointMass, point_mass};

/// A budget the point mass is learnt in, a few seconds in release.
pub(crate) fn point_mass_config() -> SacConfig {
    SacConfig {
        seed: 3,
        total_steps: 8_000,
        num_envs: 4,
        hidden: vec![64, 64],
        batch_size: 64,
        buffer_size: 20_000,
        learning_starts: 500,
        env_steps_per_update: 1,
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
fn sac_learns_the_point_mass_within_8000_steps() {
    let cfg = point_mass_config();
    let dir = tempfile::tempdir().unwrap();
    let s = run(|_| point_mass(50), &cfg, dir.path(), &RunOptions::default()).unwrap();
    let expert = expert_return(cfg.seed, cfg.final_eval_episodes);
    eprintln!(
        "point mass: success {} return {} (expert {expert}), {} updates, {:.1} s\n{}",
        s.success_rate,
        s.return_mean,
        s.updates,
        s.wall_s,
        read(dir.path(), "eval.csv")
    );
    assert!(s.completed && s.steps == cfg.total_steps);
    assert!(s.success_rate >= 0.9, "success rate {}", s.success_rate);
    assert!(
        s.return_mean >= expert - 1.0,
        "return {} vs expert {expert}",
        s.return_mean
    );
    // Random actions: the starting point of the curve.
    let first: f64 = read(dir.path(), "eval.csv")
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(3)
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        first < expert - 5.0,
        "first evaluation {first} already near the expert"
    );
}

#[test]
fn a_run_stopped_and_resumed_writes_the_same_curves_as_one_never_stopped() {
    stopped_and_resumed_runs_match(0, 50);
}

#[test]
fn a_run_with_hindsight_goals_resumes_as_if_never_stopped() {
    // The episodes in progress at the checkpoint are rebuilt by replay, so their relabelled
    // copies enter the buffer at their end exactly as in the run that never stopped. Episodes
    // of 45 steps are under way at the checkpoint (250 steps per environment).
    stopped_and_resumed_runs_match(2, 45);
}

#[test]
fn a_run_of_n_step_rows_resumes_as_if_never_stopped() {
    // n-step rows are stored when their episode ends, so the rows of the episodes under way
    // at the checkpoint come from the replayed episode, alone and with hindsight copies.
    for her_future_goals in [0, 2] {
        check_resume(
            SacConfig {
                n_step: 3,
                her_future_goals,
                ..resume_config()
            },
            45,
        );
    }
}

#[test]
fn a_run_with_jump_start_roll_ins_resumes_as_if_never_stopped() {
    // Roll-in lengths follow from the episode's seed and the run's step, and the
    // demonstrator is memoryless, so nothing beyond the usual checkpoint is needed.
    check_resume(
        SacConfig {
            guide_horizon: 30,
            guide_steps: 2_000,
            ..resume_config()
        },
        45,
    );
}

#[test]
fn a_run_cloning_its_roll_ins_with_hindsight_goals_resumes_as_if_never_stopped() {
    // Episodes of 45 steps with roll-ins of up to 30 are under way at the checkpoint: their
    // hindsight copies, made after the resume, must be marked as in the run that never
    // stopped, or the cloning term sees other rows and the curves part.
    check_resume(
        SacConfig {
            guide_horizon: 30,
            guide_steps: 2_000,
            guide_bc_weight: 1.0,
            her_future_goals: 2,
            ..resume_config()
        },
        45,
    );
}

#[test]
fn a_run_with_a_success_paced_roll_in_cap_resumes_as_if_never_stopped() {
    // Episodes of at most 8 steps: the 100th ends before the checkpoint at 1000 steps and
    // lowers the cap (as the 200th does after it), so the checkpoint must carry the cap and
    // the count of episodes since it fell.
    let cfg = SacConfig {
        guide_horizon: 20,
        guide_steps: 1_000_000,
        guide_success: 0.01,
        ..resume_config()
    };
    let meta = check_resume(cfg, 8);
    let cap = meta.progress.guide_cap.unwrap();
    assert!(cap <= 16, "the cap fell twice at least: {cap}");
}

/// Runs `cfg` with the point mass's expert (episodes of at most 8 steps) into a new folder,
/// stopped after its checkpoint at 1000 steps; the folder lives as long as the guard.
fn stopped_guided_run(cfg: &SacConfig) -> (tempfile::TempDir, std::path::PathBuf) {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    let stop = RunOptions {
        stop_after_steps: Some(1_500),
        ..RunOptions::default()
    };
    let mut expert = Expert { first_steps: 0 };
    run_with_demonstrator(|_| point_mass(8), cfg, &dir, &stop, Some(&mut expert)).unwrap();
    (root, dir)
}

/// Resumes the run in `dir` with `cfg` to its end.
fn resume_guided_run(cfg: &SacConfig, dir: &Path) -> Result<Summary> {
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    let mut expert = Expert { first_steps: 0 };
    run_with_demonstrator(|_| point_mass(8), cfg, dir, &resume, Some(&mut expert))
}

#[test]
fn a_resumed_run_may_change_its_paced_rate_but_not_its_schedule() {
    let cfg = SacConfig {
        guide_horizon: 20,
        guide_steps: 1_000_000,
        guide_success: 0.01,
        ..resume_config()
    };
    let (_root, dir) = stopped_guided_run(&cfg);
    let (_, at_stop) = load_policy(&dir).unwrap();
    let cap = at_stop.progress.guide_cap.unwrap();
    assert!(cap < 20, "the cap fell before the checkpoint: {cap}");
    // A linear schedule instead would restart the cap at the horizon: refused, nothing run.
    let linear = SacConfig {
        guide_success: 0.0,
        ..cfg.clone()
    };
    let e = resume_guided_run(&linear, &dir).unwrap_err();
    assert!(e.to_string().contains("not the schedule"), "{e}");
    assert!(read(&dir, "config.toml").contains("guide_success = 0.01"));
    // A rate no window of these episodes reaches: the cap carries on from the checkpoint
    // and falls no further, and the saved config says so.
    let strict = SacConfig {
        guide_success: 0.99,
        ..cfg.clone()
    };
    resume_guided_run(&strict, &dir).unwrap();
    let (_, end) = load_policy(&dir).unwrap();
    assert_eq!(end.progress.guide_cap, Some(cap));
    assert!(read(&dir, "config.toml").contains("guide_success = 0.99"));
    assert_eq!(end.config.guide_success, 0.99);
}

#[test]
fn a_checkpoint_without_roll_in_marks_resumes_with_its_rows_unmarked() {
    // A run from before the marks: its replay.bin has no `guided` array. It resumes (with
    // cloning of the roll-ins switched on, as one would) and marks the roll-ins from then.
    let cfg = SacConfig {
        guide_horizon: 20,
        guide_steps: 1_000_000,
        ..resume_config()
    };
    let (_root, dir) = stopped_guided_run(&cfg);
    let ck_dir = checkpoint::find(&dir).unwrap();
    let replay = ck_dir.join("replay.bin");
    let mut arrays = crate::arrays::Arrays::read(&replay).unwrap();
    let marks = arrays.take("guided", &replay).unwrap();
    assert!(marks.contains(&1.0) && marks.contains(&0.0));
    arrays.write(&replay).unwrap();
    let saved = dir.join("config.toml");
    let mut on = SacConfig::from_toml_file(&saved).unwrap();
    on.guide_bc_weight = 1.0;
    std::fs::write(&saved, on.to_toml().unwrap()).unwrap();
    let s = resume_guided_run(&on, &dir).unwrap();
    assert!(s.completed);
    let ck = Checkpoint::read(&checkpoint::find(&dir).unwrap(), true).unwrap();
    let mut arrays = ck.replay.unwrap();
    let marks = arrays.take("guided", &replay).unwrap();
    assert!(marks.contains(&1.0), "roll-ins after the resume are marked");
}

#[test]
fn a_resume_may_grow_the_replay_buffer_and_keeps_the_old_rows_oldest_first() {
    // 600 rows: full and wrapped by the checkpoint at 1000 steps. Resumed with 5000, the
    // 2000 steps to the end all find room behind the 600 kept.
    let cfg = SacConfig {
        buffer_size: 600,
        ..resume_config()
    };
    let (_root, dir) = stopped_guided_run(&cfg);
    let ck = Checkpoint::read(&checkpoint::find(&dir).unwrap(), true).unwrap();
    let (len, pos) = ck.meta.replay.unwrap();
    assert!(len == 600 && pos > 0, "({len}, {pos})");
    let path = dir.join("replay.bin");
    let old = ck.replay.unwrap().take("obs", &path).unwrap();
    let o = old.len() / len;
    let saved = dir.join("config.toml");
    let mut grown = SacConfig::from_toml_file(&saved).unwrap();
    grown.buffer_size = 5_000;
    std::fs::write(&saved, grown.to_toml().unwrap()).unwrap();
    assert!(resume_guided_run(&grown, &dir).unwrap().completed);
    let end = Checkpoint::read(&checkpoint::find(&dir).unwrap(), true).unwrap();
    assert_eq!(end.meta.replay, Some((2_600, 2_600)));
    let obs = end.replay.unwrap().take("obs", &path).unwrap();
    assert_eq!(&obs[..(len - pos) * o], &old[pos * o..]);
    assert_eq!(&obs[(len - pos) * o..len * o], &old[..pos * o]);
    // Shrinking is refused with a message that says so.
    let mut small = grown.clone();
    small.buffer_size = 1_000;
    std::fs::write(&saved, small.to_toml().unwrap()).unwrap();
    let e = resume_guided_run(&small, &dir).unwrap_err();
    assert!(e.to_string().contains("buffer_size"), "{e}");
}

/// The run the resume tests stop after its checkpoint at 1000 steps and continue.
fn resume_config() -> SacConfig {
    SacConfig {
        total_steps: 3_000,
        env_steps_per_update: 4,
        eval_interval: 500,
        checkpoint_interval: 1_000,
        log_interval: 250,
        ..point_mass_config()
    }
}

fn stopped_and_resumed_runs_match(her_future_goals: usize, max_steps: usize) {
    check_resume(
        SacConfig {
            her_future_goals,
            ..resume_config()
        },
        max_steps,
    );
}

/// Runs `cfg` on point masses of `max_steps` once straight through and once stopped at 1500
/// steps and resumed, checks that they wrote the same, and returns the final checkpoint's
/// metadata.
fn check_resume(cfg: SacConfig, max_steps: usize) -> Meta {
    let guide_horizon = cfg.guide_horizon;
    let make = |_seed: u64| point_mass(max_steps);
    let mut expert = Expert { first_steps: 0 };
    let mut run = |make, cfg: &SacConfig, dir: &Path, opts: &RunOptions| {
        let d: Option<&mut dyn Demonstrator<_>> = (guide_horizon > 0).then_some(&mut expert);
        run_with_demonstrator(make, cfg, dir, opts, d)
    };
    let root = tempfile::tempdir().unwrap();
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let opts = RunOptions::default();
    let full = run(make, &cfg, &a, &opts).unwrap();
    // Stop after the checkpoint at 1000 steps (rows up to 1500 written), then resume.
    let stopped = run(
        make,
        &cfg,
        &b,
        &RunOptions {
            stop_after_steps: Some(1_500),
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(!stopped.completed && stopped.steps == 1_500);
    assert!(!b.join("summary.json").exists());
    assert!(
        read(&b, "progress.csv")
            .lines()
            .any(|l| l.starts_with("1500,"))
    );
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
        (
            resumed.success_rate,
            resumed.return_mean,
            resumed.updates,
            resumed.episodes
        ),
        (
            full.success_rate,
            full.return_mean,
            full.updates,
            full.episodes
        )
    );
    // The final checkpoint's policy evaluates as the run did.
    let (policy, meta) = load_policy(&a).unwrap();
    assert_eq!(meta.progress.step, cfg.total_steps);
    let mut env = point_mass(max_steps).unwrap();
    let again = evaluate(&policy, &mut env, cfg.final_eval_episodes, cfg.seed, 1_000).unwrap();
    assert_eq!(again.success_rate, full.success_rate);
    assert_eq!(again.return_mean, full.return_mean);
    // A used directory is refused unless resumed; resuming a directory with no run fails.
    assert!(run(make, &cfg, &a, &opts).is_err());
    let none = RunOptions {
        resume: true,
        ..opts
    };
    assert!(run(make, &cfg, &root.path().join("c"), &none).is_err());
    meta
}

/// The point mass's closed-form expert as a demonstrator, counting the episodes it starts.
struct Expert {
    first_steps: u64,
}

impl Demonstrator<origami_core::env::TimeLimit<PointMass>> for Expert {
    fn act(
        &mut self,
        _env_index: usize,
        env: &origami_core::env::TimeLimit<PointMass>,
        first_step: bool,
    ) -> Result<Vec<f32>> {
        self.first_steps += u64::from(first_step);
        // Saturated components pushed out of the box: the run must clamp them back.
        let out = |v: f32| if v.abs() >= 1.0 { 3.0 * v } else { v };
        Ok(env.inner().expert().into_iter().map(out).collect())
    }
}

/// A run of `cfg` in a fresh directory with [`Expert`] as its demonstrator: its summary, the
/// expert, and its final checkpoint with the replay buffer.
fn run_with_expert(cfg: &SacConfig) -> (Summary, Expert, Checkpoint) {
    let dir = tempfile::tempdir().unwrap();
    let mut expert = Expert { first_steps: 0 };
    let s = run_with_demonstrator(
        |_| point_mass(50),
        cfg,
        dir.path(),
        &RunOptions::default(),
        Some(&mut expert),
    )
    .unwrap();
    let ck = Checkpoint::read(&checkpoint::find(dir.path()).unwrap(), true).unwrap();
    (s, expert, ck)
}

#[test]
fn demonstration_steps_fill_the_buffer_with_the_demonstrators_clamped_actions() {
    let cfg = SacConfig {
        total_steps: 1_200,
        demo_steps: 1_200,
        learning_starts: 1_200,
        ..point_mass_config()
    };
    let (s, expert, ck) = run_with_expert(&cfg);
    assert_eq!(s.updates, 0);
    assert_eq!(ck.meta.progress.demo_transitions, 1_200);
    let mut arrays = ck.replay.unwrap();
    let path = Path::new("replay.bin");
    let obs = arrays.take("obs", path).unwrap();
    let actions = arrays.take("actions", path).unwrap();
    let terminated = arrays.take("terminated", path).unwrap();
    assert_eq!(actions.len(), 2 * 1_200);
    for (o, a) in obs.chunks(4).zip(actions.chunks(2)) {
        assert_eq!(a, &PointMass::expert_action(o)[..], "obs {o:?}");
    }
    // The expert reaches every goal well within the 50-step limit (at most 2 sqrt 2 m / 0.1
    // m = 29 steps), so every finished episode ends terminated, and each was started once.
    let ends = terminated.iter().filter(|&&t| t > 0.5).count() as u64;
    assert!(
        ends == s.episodes && ends > 1_200 / 29,
        "{ends} of {}",
        s.episodes
    );
    assert!(
        (s.episodes..=s.episodes + cfg.num_envs as u64).contains(&expert.first_steps),
        "{} first steps for {} episodes",
        expert.first_steps,
        s.episodes
    );
}

#[test]
fn dagger_steps_act_with_the_policy_and_store_the_demonstrators_labels() {
    let cfg = SacConfig {
        total_steps: 1_000,
        demo_steps: 400,
        dagger_steps: 600,
        learning_starts: 400,
        env_steps_per_update: 4,
        demo_ratio: 0.5,
        bc_weight: 10.0,
        ..point_mass_config()
    };
    let (_, _, ck) = run_with_expert(&cfg);
    assert_eq!(ck.meta.progress.demo_transitions, 1_000);
    let mut arrays = ck.replay.unwrap();
    let path = Path::new("replay.bin");
    let obs = arrays.take("obs", path).unwrap();
    let actions = arrays.take("actions", path).unwrap();
    let labels = arrays.take("labels", path).unwrap();
    assert_eq!(
        labels.len(),
        2 * 1_000,
        "every row of both phases is labelled"
    );
    let mut differ = 0;
    for (row, ((o, a), l)) in obs
        .chunks(4)
        .zip(actions.chunks(2))
        .zip(labels.chunks(2))
        .enumerate()
    {
        assert_eq!(l, &PointMass::expert_action(o)[..], "row {row}, obs {o:?}");
        if row < 400 {
            assert_eq!(a, l, "a demonstration row acts as labelled");
        } else if a.iter().zip(l).any(|(x, y)| (x - y).abs() > 1e-3) {
            differ += 1;
        }
    }
    // The policy, not the expert, acted in the DAgger phase (after 150 updates it is not yet
    // the expert).
    assert!(
        differ > 300,
        "{differ} of 600 DAgger rows acted otherwise than labelled"
    );
}

#[test]
fn demonstration_steps_without_a_demonstrator_are_refused_before_anything_is_written() {
    let cfg = SacConfig {
        demo_steps: 100,
        ..point_mass_config()
    };
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    let e = run(|_| point_mass(50), &cfg, &dir, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("demo_steps"), "{e}");
    assert!(!dir.exists());
    let cfg = SacConfig {
        dagger_steps: 100,
        ..point_mass_config()
    };
    let e = run(|_| point_mass(50), &cfg, &dir, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("dagger_steps"), "{e}");
    assert!(!dir.exists());
    let cfg = SacConfig {
        guide_horizon: 10,
        guide_steps: 1_000,
        ..point_mass_config()
    };
    let e = run(|_| point_mass(50), &cfg, &dir, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("guide_horizon"), "{e}");
    assert!(!dir.exists());
    // A horizon with no steps to shrink over, and roll-ins in a DAgger phase, cannot work.
    for bad in [
        SacConfig {
            guide_horizon: 10,
            ..point_mass_config()
        },
        SacConfig {
            guide_horizon: 10,
            guide_steps: 1_000,
            dagger_steps: 100,
            ..point_mass_config()
        },
        SacConfig {
            guide_bc_weight: 1.0,
            ..point_mass_config()
        },
    ] {
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("guide_horizon"), "{e}");
    }
}

#[test]
fn jump_start_roll_ins_act_with_the_demonstrator_for_a_prefix_that_shrinks_to_nothing() {
    // One environment, random learner actions (learning never starts), so row r of the
    // buffer is run step r, and a row acted by the expert is one whose action is the
    // expert's for its observation (a uniform action is that with probability 0).
    let (horizon, guide_steps) = (20usize, 2_000u64);
    let cfg = SacConfig {
        total_steps: 3_000,
        num_envs: 1,
        learning_starts: 3_000,
        guide_horizon: horizon,
        guide_steps,
        eval_interval: 0,
        final_eval_episodes: 1,
        ..point_mass_config()
    };
    let (s, expert, ck) = run_with_expert(&cfg);
    assert_eq!(s.updates, 0);
    let mut arrays = ck.replay.unwrap();
    let path = Path::new("replay.bin");
    let obs = arrays.take("obs", path).unwrap();
    let next = arrays.take("next_obs", path).unwrap();
    let actions = arrays.take("actions", path).unwrap();
    assert_eq!(actions.len(), 2 * 3_000);
    let guided: Vec<bool> = obs
        .chunks(4)
        .zip(actions.chunks(2))
        .map(|(o, a)| a == &PointMass::expert_action(o)[..])
        .collect();
    // The buffer marks exactly those rows as the demonstrator's (what guide_bc_weight clones).
    let flags = arrays.take("guided", path).unwrap();
    let marked: Vec<bool> = flags.iter().map(|&f| f == 1.0).collect();
    assert_eq!(marked, guided);
    assert!(guided.iter().any(|&g| g) && guided.iter().any(|&g| !g));
    // Episodes start where a row does not continue the one before it.
    let mut starts = vec![0];
    starts.extend((1..3_000).filter(|&r| obs[4 * r..4 * r + 4] != next[4 * (r - 1)..4 * r]));
    starts.push(3_000);
    let mut prefixes = Vec::new();
    for w in starts.windows(2) {
        let (t0, t1) = (w[0], w[1]);
        let g = guided[t0..t1].iter().take_while(|&&g| g).count();
        assert!(
            guided[t0 + g..t1].iter().all(|&g| !g),
            "episode at step {t0}: the expert acted again after the learner"
        );
        // The cap at the episode's first step: the horizon, shrinking linearly to 0.
        let cap = horizon as f64 * (1.0 - t0 as f64 / guide_steps as f64);
        assert!(
            g as f64 <= cap.max(0.0),
            "episode at step {t0}: {g} roll-in steps, cap {cap}"
        );
        prefixes.push((t0, g));
    }
    let early: Vec<usize> = prefixes
        .iter()
        .filter(|p| p.0 < 1_000)
        .map(|p| p.1)
        .collect();
    assert!(
        early.contains(&0) && early.iter().any(|&g| g >= 8),
        "roll-ins of the first 1000 steps are not spread over 0..cap: {early:?}"
    );
    // The expert's first steps are the guided episodes' first steps.
    let with_roll_in = prefixes.iter().filter(|p| p.1 > 0).count() as u64;
    assert_eq!(expert.first_steps, with_roll_in);
}

#[test]
fn a_resume_sets_the_budget_up_or_down() {
    let cfg = SacConfig {
        total_steps: 1_000,
        learning_starts: 200,
        env_steps_per_update: 8,
        eval_interval: 0,
        checkpoint_interval: 500,
        final_eval_episodes: 2,
        ..point_mass_config()
    };
    let make = |_seed: u64| point_mass(50);
    let dir = tempfile::tempdir().unwrap();
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    let saved_total = |d: &Path| {
        SacConfig::from_toml_file(&d.join("config.toml"))
            .unwrap()
            .total_steps
    };
    run(make, &cfg, dir.path(), &RunOptions::default()).unwrap();
    // Raised: it trains on to the new total, and config.toml says so.
    let more = SacConfig {
        total_steps: 1_500,
        ..cfg.clone()
    };
    let s = run(make, &more, dir.path(), &resume).unwrap();
    assert_eq!((s.steps, saved_total(dir.path())), (1_500, 1_500));
    // A completed run continued keeps checkpointing on its interval (its last checkpoint
    // had said "no more"): killed at 2200, it has the one of 2000 to resume from.
    let longer = SacConfig {
        total_steps: 2_500,
        ..cfg.clone()
    };
    let killed = RunOptions {
        stop_after_steps: Some(2_200),
        ..resume.clone()
    };
    run(make, &longer, dir.path(), &killed).unwrap();
    let ck = Checkpoint::read(&checkpoint::find(dir.path()).unwrap(), false).unwrap();
    assert_eq!(ck.meta.progress.step, 2_000);
    // Lowered below the checkpoint: nothing more is trained, the run evaluates and ends.
    let rows = read(dir.path(), "progress.csv").lines().count();
    let less = SacConfig {
        total_steps: 600,
        ..cfg.clone()
    };
    let s = run(make, &less, dir.path(), &resume).unwrap();
    assert!(s.completed);
    assert_eq!((s.steps, saved_total(dir.path())), (2_000, 600));
    assert_eq!(read(dir.path(), "progress.csv").lines().count(), rows);
}

#[test]
fn demonstrations_are_relabelled_like_any_episode_unless_they_must_stay_apart() {
    let cfg = SacConfig {
        total_steps: 1_200,
        demo_steps: 1_200,
        learning_starts: 1_200,
        her_future_goals: 2,
        ..point_mass_config()
    };
    let (s, _, ck) = run_with_expert(&cfg);
    let (len, _) = ck.meta.replay.unwrap();
    let mut arrays = ck.replay.unwrap();
    let terminated = arrays.take("terminated", Path::new("replay.bin")).unwrap();
    // Every finished episode's steps come back twice more; the episodes still under way at
    // the end have not been relabelled yet.
    assert!(len > 1_200 + 2 * 900 && len <= 3 * 1_200, "{len} rows");
    assert!(terminated.iter().filter(|&&t| t > 0.5).count() as u64 > s.episodes);
    assert!(arrays.take_optional("labels").is_none_or(|l| l.is_empty()));
    for bad in [
        SacConfig {
            demo_ratio: 0.5,
            ..cfg.clone()
        },
        SacConfig {
            bc_weight: 1.0,
            ..cfg.clone()
        },
        SacConfig {
            dagger_steps: 100,
            ..cfg.clone()
        },
    ] {
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("her_future_goals")
        );
    }
}

#[test]
fn roll_in_lengths_are_uniform_up_to_the_cap_and_never_grow_within_an_episode() {
    let cfg = SacConfig {
        guide_horizon: 9,
        guide_steps: 1_000,
        ..point_mass_config()
    };
    let at = |step: u64| Progress {
        step,
        ..Progress::default()
    };
    assert_eq!(guide_cap(&cfg, &at(0)), 9);
    assert_eq!(guide_cap(&cfg, &at(500)), 4);
    assert_eq!(guide_cap(&cfg, &at(1_000)), 0);
    let mut counts = [0usize; 10];
    for seed in 0..10_000u64 {
        let h0 = guide_len(&cfg, &at(0), seed);
        counts[h0] += 1;
        let mut last = h0;
        for step in (0..=1_000).step_by(10) {
            let h = guide_len(&cfg, &at(step), seed);
            assert!(
                h <= last && h <= guide_cap(&cfg, &at(step)),
                "seed {seed} step {step}"
            );
            last = h;
        }
        assert_eq!(last, 0);
    }
    // 1000 expected per value; 4 standard deviations is about 120.
    assert!(
        counts.iter().all(|&c| (880..=1_120).contains(&c)),
        "{counts:?}"
    );
}

#[test]
fn a_success_paced_cap_falls_a_tenth_per_full_window_that_met_the_rate() {
    let cfg = SacConfig {
        guide_horizon: 25,
        guide_steps: 1_000_000,
        guide_success: 0.6,
        ..point_mass_config()
    };
    let mut p = Progress::default();
    assert_eq!(guide_cap(&cfg, &p), 25);
    let mut window = VecDeque::new();
    // 99 successes: the window is not yet full of episodes since the start.
    for _ in 0..99 {
        push_window(&mut window, true);
        pace_guide(&cfg, &mut p, &window);
    }
    assert_eq!(guide_cap(&cfg, &p), 25);
    push_window(&mut window, true);
    pace_guide(&cfg, &mut p, &window);
    assert_eq!(guide_cap(&cfg, &p), 22, "down by ceil(25 / 10) = 3");
    // 59 of the next 100 succeed: below 0.6, the cap holds; 60 of the 100 after: it falls.
    for k in 0..100 {
        push_window(&mut window, k < 59);
        pace_guide(&cfg, &mut p, &window);
    }
    assert_eq!(guide_cap(&cfg, &p), 22);
    for k in 0..100 {
        push_window(&mut window, k < 60);
        pace_guide(&cfg, &mut p, &window);
    }
    assert_eq!(guide_cap(&cfg, &p), 19);
    // Past guide_steps the cap is 0 whatever the pace.
    p.step = cfg.guide_steps;
    assert_eq!(guide_cap(&cfg, &p), 0);
    assert!(
        SacConfig {
            guide_success: 1.5,
            ..cfg
        }
        .validate()
        .is_err()
    );
}

#[test]
fn a_resume_refused_on_a_corrupt_log_leaves_the_run_as_it_was() {
    let cfg = resume_config();
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("r");
    let make = |_seed: u64| point_mass(50);
    let stop = RunOptions {
        stop_after_steps: Some(1_500),
        ..RunOptions::default()
    };
    run(make, &cfg, &dir, &stop).unwrap();
    // The event file's first record length overwritten: its length checksum no longer holds.
    let events = dir.join("tb").join(crate::tboard::EVENT_FILE);
    let mut bytes = std::fs::read(&events).unwrap();
    bytes[0] ^= 0x40;
    std::fs::write(&events, &bytes).unwrap();
    let files = ["config.toml", "run.json", "progress.csv", "eval.csv"];
    let before: Vec<String> = files.iter().map(|f| read(&dir, f)).collect();
    // A longer budget, as `--resume DIR --steps N` asks: config.toml would be rewritten.
    let longer = SacConfig {
        total_steps: 4_000,
        ..cfg
    };
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    let e = run(make, &longer, &dir, &resume).unwrap_err();
    assert!(
        e.is_bad_input() && e.to_string().contains("length checksum"),
        "{e}"
    );
    let after: Vec<String> = files.iter().map(|f| read(&dir, f)).collect();
    assert_eq!(before, after, "a refused resume changed the run");
    assert_eq!(std::fs::read(&events).unwrap(), bytes);
}

/// A short run that checkpoints and evaluates every 500 steps, finishing with a final
/// evaluation of 2 episodes.
fn short_config(total_steps: u64) -> SacConfig {
    SacConfig {
        total_steps,
        learning_starts: 200,
        env_steps_per_update: 8,
        eval_interval: 500,
        eval_episodes: 2,
        checkpoint_interval: 500,
        final_eval_episodes: 2,
        ..point_mass_config()
    }
}

#[test]
fn a_finished_run_resumed_logs_its_final_evaluation_once() {
    let make = |_seed: u64| point_mass(50);
    let root = tempfile::tempdir().unwrap();
    let (straight, grown) = (root.path().join("straight"), root.path().join("grown"));
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    run(
        make,
        &short_config(1_000),
        &straight,
        &RunOptions::default(),
    )
    .unwrap();
    // Finished at 500 (its final evaluation logged at the last checkpoint's step), then
    // continued to 1000: the curves are those of the run never stopped, no final row mid-way.
    run(make, &short_config(500), &grown, &RunOptions::default()).unwrap();
    run(make, &short_config(1_000), &grown, &resume).unwrap();
    for f in ["progress.csv", "eval.csv", "final_eval.json"] {
        assert_eq!(read(&straight, f), read(&grown, f), "{f} differs");
    }
    let finals = |d: &Path| {
        read(d, "eval.csv")
            .lines()
            .filter(|l| l.ends_with(",1"))
            .count()
    };
    assert_eq!(finals(&grown), 1);
    // Resumed once more with nothing left to train: it evaluates again and logs it once, in
    // the event file too.
    let events = |d: &Path| {
        crate::tboard::read_records(&d.join("tb").join(crate::tboard::EVENT_FILE))
            .unwrap()
            .len()
    };
    let (rows, records) = (read(&grown, "eval.csv"), events(&grown));
    run(make, &short_config(1_000), &grown, &resume).unwrap();
    assert_eq!(read(&grown, "eval.csv"), rows);
    assert_eq!(events(&grown), records);
}

#[test]
fn a_resume_refuses_a_task_the_checkpoint_was_not_trained_for() {
    let make = |_seed: u64| point_mass(50);
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("r");
    let task = |name: &str| RunOptions {
        stop_after_steps: Some(700),
        extra: [
            ("task".to_owned(), serde_json::json!(name)),
            ("shaping".to_owned(), serde_json::json!(0.0)),
        ]
        .into(),
        ..RunOptions::default()
    };
    let cfg = short_config(1_000);
    run(make, &cfg, &dir, &task("a")).unwrap();
    let resume = |name: &str| RunOptions {
        resume: true,
        stop_after_steps: None,
        ..task(name)
    };
    let before = read(&dir, "eval.csv");
    let e = run(make, &cfg, &dir, &resume("b")).unwrap_err();
    assert!(
        e.is_bad_input()
            && e.to_string()
                .contains(r#"task = "b" (the checkpoint's: "a")"#),
        "{e}"
    );
    assert_eq!(read(&dir, "eval.csv"), before);
    // Its own task goes on, a setting of the caller's other than task and obs (a shaping
    // edited into run.json) forking it.
    let mut forked = resume("a");
    forked
        .extra
        .insert("shaping".into(), serde_json::json!(50.0));
    assert_eq!(run(make, &cfg, &dir, &forked).unwrap().steps, 1_000);
}

#[test]
fn a_run_directory_in_use_by_another_process_is_refused() {
    let make = |_seed: u64| point_mass(50);
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("r");
    let cfg = short_config(500);
    run(make, &cfg, &dir, &RunOptions::default()).unwrap();
    let before = read(&dir, "eval.csv");
    // Another training process holds the directory (flock conflicts between open files, in
    // one process as between two).
    let other = std::fs::File::open(&dir).unwrap();
    other.try_lock().unwrap();
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    let e = run(make, &cfg, &dir, &resume).unwrap_err();
    assert!(e.to_string().contains("another process is training"), "{e}");
    assert_eq!(read(&dir, "eval.csv"), before);
    other.unlock().unwrap();
    run(make, &cfg, &dir, &resume).unwrap();
}

#[test]
fn a_save_after_one_killed_between_its_renames_keeps_a_complete_checkpoint() {
    let make = |_seed: u64| point_mass(50);
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("r");
    run(make, &short_config(500), &dir, &RunOptions::default()).unwrap();
    let (cur, old) = (dir.join("checkpoint"), dir.join("checkpoint.old"));
    let ck = Checkpoint::read(&cur, true).unwrap();
    // Killed after its first rename: the complete checkpoint is the old one alone.
    std::fs::rename(&cur, &old).unwrap();
    // The next save fails part way (its scratch folder cannot be cleared): the complete
    // checkpoint is back under its own name, and read whole.
    let tmp = dir.join("checkpoint.tmp");
    std::fs::write(&tmp, b"not a folder").unwrap();
    assert!(ck.write(&dir).is_err());
    assert_eq!(checkpoint::find(&dir), Some(cur.clone()));
    assert_eq!(Checkpoint::read(&cur, true).unwrap(), ck);
    std::fs::remove_file(&tmp).unwrap();
    ck.write(&dir).unwrap();
    assert!(cur.is_dir() && !old.exists() && !tmp.exists());
    assert_eq!(Checkpoint::read(&cur, true).unwrap(), ck);
}

#[test]
fn a_new_run_refused_before_training_leaves_its_folder_free() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("r");
    let cfg = short_config(500);
    let broken =
        |_seed: u64| -> Result<PointMass> { Err(OrigamiError::invalid("no environment here")) };
    let e = run(broken, &cfg, &dir, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no environment here"), "{e}");
    assert!(!dir.exists(), "the refused run made its folder");
    // An empty folder made beforehand is left as it was, and takes the run.
    std::fs::create_dir(&dir).unwrap();
    let e = run(broken, &cfg, &dir, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no environment here"), "{e}");
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "the refused run wrote files"
    );
    // The same folder takes the run, not "not empty: resume this one".
    run(
        |_seed: u64| point_mass(50),
        &cfg,
        &dir,
        &RunOptions::default(),
    )
    .unwrap();
    // A used folder is refused before the environments are built.
    let e = run(broken, &cfg, &dir, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("is not empty"), "{e}");
}

#[test]
fn hindsight_goals_on_an_environment_that_cannot_relabel_are_refused_with_the_fix_and_no_folder() {
    /// The point mass with its goal relabelling hidden, as an observation without the goal
    /// displacement would be.
    struct NoRelabel(origami_core::env::TimeLimit<PointMass>);
    impl Env for NoRelabel {
        fn observation_space(&self) -> &origami_core::env::Space {
            self.0.observation_space()
        }
        fn action_space(&self) -> &origami_core::env::BoxSpace {
            self.0.action_space()
        }
        fn reset(
            &mut self,
            seed: Option<u64>,
        ) -> Result<(origami_core::env::Observation, origami_core::env::Info)> {
            self.0.reset(seed)
        }
        fn step(&mut self, action: &[f32]) -> Result<origami_core::env::Step> {
            self.0.step(action)
        }
    }
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("r");
    let cfg = SacConfig {
        her_future_goals: 4,
        ..short_config(500)
    };
    let make = |_seed: u64| point_mass(50).map(NoRelabel);
    let e = run(make, &cfg, &dir, &RunOptions::default()).unwrap_err();
    assert!(
        matches!(e, OrigamiError::InvalidInput(_))
            && e.to_string().contains("her_future_goals = 0"),
        "{e}"
    );
    assert!(!dir.exists(), "the refused run made its folder");
    // The same run without hindsight goals trains there.
    let cfg = SacConfig {
        her_future_goals: 0,
        ..cfg
    };
    run(make, &cfg, &dir, &RunOptions::default()).unwrap();
    assert!(dir.join("checkpoint").is_dir());
}
