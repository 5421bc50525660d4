//! `ruler_sac`, `knife_sac` and `evaluate` run as a user would, on a tiny budget (small
//! networks, a few thousand steps): the files of the run directory, the summary's keys, a
//! resumed run that ends where asked, and the evaluation of the saved policy.

mod common;

use common::run_within;
use std::path::Path;
use std::process::{Command, Output};

const SMALL: &str = "hidden = [32, 32]\nlearning_starts = 300\nbatch_size = 32\nnum_envs = 2\n\
eval_interval = 1000\neval_episodes = 2\nfinal_eval_episodes = 3\nlog_interval = 500\n\
checkpoint_interval = 500\nbuffer_size = 5000\n";

fn run(bin: &str, args: &[&str]) -> Output {
    let out = Command::new(bin).args(args).output().expect("run binary");
    assert!(
        out.status.success(),
        "{bin} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A scratch folder holding the tiny config as `small.toml`.
fn small_config() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    (dir, cfg)
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn ruler_sac_trains_resumes_and_its_policy_evaluates() {
    let (dir, cfg) = small_config();
    let run_dir = dir.path().join("run");
    let (c, r) = (cfg.to_str().unwrap(), run_dir.to_str().unwrap());
    let bin = env!("CARGO_BIN_EXE_ruler_sac");
    let out = run(
        bin,
        &[
            "--obs",
            "gt",
            "--steps",
            "1000",
            "--config",
            c,
            "--out",
            r,
            "--seed",
            "3",
            "--link-obs",
        ],
    );
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("success rate") && table.contains("steps/s"),
        "{table}"
    );
    let s = json(&run_dir.join("summary.json"));
    for key in [
        "success_rate",
        "return",
        "steps",
        "wall_s",
        "steps_per_s",
        "config",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}: {s}");
    }
    assert_eq!(s["steps"], 1000);
    assert_eq!(s["task"], "ruler");
    assert_eq!(s["config"]["seed"], 3);

    // The main job's recipe by default: the sparse reward, the root at one pose and its
    // displacement observed, hindsight goals that keep it at its target, 5-step returns,
    // one update per 4 environment steps.
    let run_json = json(&run_dir.join("run.json"));
    for (key, want) in [
        ("training_reward", serde_json::json!("sparse")),
        ("placement", serde_json::json!("fixed")),
        ("root_pose_obs", serde_json::json!(true)),
        ("hindsight_keep_root", serde_json::json!(true)),
    ] {
        assert_eq!(run_json["extra"][key], want, "extra.{key}");
    }
    assert_eq!(s["config"]["n_step"], 5);
    assert_eq!(s["config"]["env_steps_per_update"], 4);
    assert_eq!(s["config"]["her_future_goals"], 4);

    // Raise the budget and continue the same run from its checkpoint; evaluate rebuilds
    // the observation it was trained on (23 values of the paper's, 3 of the root's
    // displacement, 12 of the links).
    run(bin, &["--steps", "2000", "--resume", r]);
    assert_eq!(json(&run_dir.join("summary.json"))["steps"], 2000);
    assert_eq!(json(&run_dir.join("run.json"))["obs_dim"], 38);

    // With the run's seed and final_eval_episodes, evaluate replays the run's own final
    // evaluation, episode for episode: the same observation, environment and policy.
    let out = run(
        env!("CARGO_BIN_EXE_evaluate"),
        &[r, "--episodes", "3", "--seed", "3", "--json"],
    );
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let final_eval = json(&run_dir.join("final_eval.json"));
    assert_eq!(e["episodes"].as_array().unwrap().len(), 3);
    assert_eq!(e["episodes"], final_eval["episodes"]);
    let s = json(&run_dir.join("summary.json"));
    assert_eq!(e["success_rate"], s["success_rate"]);
    assert_eq!(e["return"], s["return"]);
}

#[test]
fn knife_sac_runs_and_bad_input_exits_2() {
    let (dir, cfg) = small_config();
    let run_dir = dir.path().join("knife");
    let bin = env!("CARGO_BIN_EXE_knife_sac");
    let (c, r) = (cfg.to_str().unwrap(), run_dir.to_str().unwrap());
    run(
        bin,
        &[
            "--knife",
            "b",
            "--obs",
            "gt",
            "--steps",
            "600",
            "--config",
            c,
            "--out",
            r,
            "--placement",
            "fixed",
        ],
    );
    assert_eq!(json(&run_dir.join("summary.json"))["task"], "knife-b");
    assert_eq!(
        json(&run_dir.join("run.json"))["extra"]["placement"],
        "fixed"
    );

    // rollout plays the trained policy, with what it did per episode, on the placement it was
    // trained on; a policy of another task, observation mode or placement is refused with
    // exit 2.
    let rollout = env!("CARGO_BIN_EXE_rollout");
    let out = run(
        rollout,
        &[
            "--task",
            "knife-b",
            "--obs",
            "gt",
            "--policy",
            r,
            "--episodes",
            "2",
            "--placement",
            "fixed",
            "--json",
        ],
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let eps = report["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 2);
    // Episode i is the environment's episode of seed i (--seed 0): its start error is the
    // largest |goal - start| of that episode's joints.
    let mut env = experiments::tasks::make_env_with(
        origami_sim::Task::KnifeB,
        "gt",
        experiments::tasks::EnvOptions {
            placement: origami_sim::PlacementKind::Fixed,
            ..experiments::tasks::EnvOptions::PAPER
        }
        .evaluated(),
    )
    .unwrap();
    for (i, e) in eps.iter().enumerate() {
        use origami_core::env::Env;
        env.reset(Some(i as u64)).unwrap();
        let ep = env.episode().unwrap();
        let want = ep
            .goal_q
            .iter()
            .zip(&ep.start_q)
            .map(|(g, s)| (g - s).abs())
            .fold(0.0, f64::max);
        let start = e["joint_error_start"].as_f64().unwrap();
        assert!(
            (start - want).abs() < 1e-3,
            "episode {i}: {start} vs {want}: {e}"
        );
        let closest = e["closest_contact_m"].as_f64().unwrap();
        assert!((0.0..1.0).contains(&closest), "{e}");
        assert!(e["joint_error_end"].as_f64().unwrap() >= 0.0, "{e}");
    }
    for (task, obs, placement) in [
        ("knife-a", "gt", "fixed"),
        ("knife-b", "origami", "fixed"),
        ("knife-b", "gt", "random"),
    ] {
        let out = Command::new(rollout)
            .args([
                "--task",
                task,
                "--obs",
                obs,
                "--policy",
                r,
                "--episodes",
                "1",
                "--placement",
                placement,
            ])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{task} {obs} {placement}");
        if placement == "random" {
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.contains("--placement fixed"), "{err}");
        }
    }
    // Left out, the observation mode and placement are the run's own; a bare --root-pose
    // asks for the root's displacement, which this run was trained without.
    let out = run(
        rollout,
        &[
            "--task",
            "knife-b",
            "--policy",
            r,
            "--episodes",
            "1",
            "--json",
        ],
    );
    let own: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (&own["obs"], &own["placement"]),
        (&"gt".into(), &"fixed".into())
    );
    let out = Command::new(rollout)
        .args([
            "--task",
            "knife-b",
            "--policy",
            r,
            "--root-pose",
            "--episodes",
            "1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--root-pose=false"), "{err}");

    let missing = dir.path().join("nothing-here");
    let out = Command::new(env!("CARGO_BIN_EXE_evaluate"))
        .args([missing.to_str().unwrap(), "--episodes", "1"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    std::fs::write(&cfg, "no_such_key = 1\n").unwrap();
    let out = Command::new(bin)
        .args([
            "--obs",
            "gt",
            "--config",
            c,
            "--out",
            dir.path().join("x").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("small.toml"));
}

#[test]
fn a_resumed_run_keeps_its_observation_mode() {
    let (dir, cfg) = small_config();
    let run_dir = dir.path().join("run");
    let (c, r) = (cfg.to_str().unwrap(), run_dir.to_str().unwrap());
    let bin = env!("CARGO_BIN_EXE_ruler_sac");
    run(
        bin,
        &["--obs", "gt", "--steps", "600", "--config", c, "--out", r],
    );
    let out = Command::new(bin)
        .args(["--obs", "keypoints", "--steps", "1200", "--resume", r])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("observes gt"), "{err}");
    let run_json = json(&run_dir.join("run.json"));
    assert_eq!(run_json["extra"]["obs"], "gt");
    assert_ne!(run_json["git_revision"], "unknown");
}

#[test]
fn a_resumed_knife_run_keeps_its_knife_and_its_directory() {
    let (dir, cfg) = small_config();
    let run_dir = dir.path().join("knife");
    let (c, r) = (cfg.to_str().unwrap(), run_dir.to_str().unwrap());
    let bin = env!("CARGO_BIN_EXE_knife_sac");
    run(
        bin,
        &[
            "--knife", "b", "--obs", "gt", "--steps", "600", "--config", c, "--out", r,
        ],
    );
    // Without --knife the run goes on with its own knife-b (it was rebuilt as knife-a, whose
    // episodes differ, and refused as "not deterministic").
    run(bin, &["--steps", "900", "--resume", r]);
    let s = json(&run_dir.join("summary.json"));
    assert_eq!((&s["task"], &s["steps"]), (&"knife-b".into(), &900.into()));
    run(bin, &["--knife", "b", "--steps", "1000", "--resume", r]);

    let refused = |bin: &str, args: &[&str], want: &str| {
        let out = Command::new(bin).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    };
    refused(
        bin,
        &["--knife", "c", "--steps", "1200", "--resume", r],
        &format!("--knife c cannot resume {r}: that run is knife-b"),
    );
    refused(
        env!("CARGO_BIN_EXE_ruler_sac"),
        &["--steps", "1200", "--resume", r],
        "resume it with knife_sac",
    );
    // --out beside --resume would be ignored: the run trains in its own directory.
    let other = dir.path().join("other");
    refused(
        bin,
        &[
            "--steps",
            "1200",
            "--resume",
            r,
            "--out",
            other.to_str().unwrap(),
        ],
        "leave out --out",
    );
    assert!(!other.exists());
    assert_eq!(json(&run_dir.join("summary.json"))["steps"], 1000);
}

#[test]
fn output_paths_and_a_keypoint_run_with_hindsight_goals_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("afile");
    std::fs::write(&file, "mine").unwrap();
    let f = file.to_str().unwrap();
    let ruler = env!("CARGO_BIN_EXE_ruler_sac");
    let out = run_within(ruler, &["--obs", "gt", "--out", f], 120);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("afile") && err.contains("is a file"), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");

    // The keypoint observation has no goal displacement to relabel, and ruler_sac's
    // defaults ask for 4 hindsight goals per step: refused with the setting to change, and
    // nothing written.
    let run_dir = dir.path().join("kp");
    let out = run_within(
        ruler,
        &["--obs", "keypoints", "--out", run_dir.to_str().unwrap()],
        300,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("hindsight") && err.contains("her_future_goals = 0"),
        "{err}"
    );
    assert!(!run_dir.exists());

    // 100000 episodes take hours; a trace file that cannot be written is refused first.
    let missing = dir.path().join("no-such-folder").join("t.csv");
    let out = run_within(
        env!("CARGO_BIN_EXE_rollout"),
        &[
            "--task",
            "ruler",
            "--policy",
            "random",
            "--episodes",
            "100000",
            "--trace",
            missing.to_str().unwrap(),
        ],
        120,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("t.csv"), "{err}");
}

#[test]
fn an_unknown_observation_mode_lists_the_modes_there_are() {
    let rollout = env!("CARGO_BIN_EXE_rollout");
    for (obs, want) in [
        ("foo", "(known: gt, origami, keypoints)"),
        ("pixels", "PixelVecEnv"),
    ] {
        let out = Command::new(rollout)
            .args([
                "--task",
                "ruler",
                "--obs",
                obs,
                "--policy",
                "random",
                "--episodes",
                "1",
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{obs}: {err}");
        assert!(err.contains(want) && err.contains(obs), "{obs}: {err}");
    }
}
