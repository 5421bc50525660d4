//! The shared pieces of the SAC binaries, exercised on the point-mass task (the simulator's
//! tasks are wired by the binaries themselves).

use super::*;
use clap::Parser;
use origami_rl::point_mass::point_mass;

#[derive(Parser)]
struct TrainCmd {
    #[command(flatten)]
    args: TrainArgs,
}

#[derive(Parser)]
struct EvalCmd {
    #[command(flatten)]
    args: EvaluateArgs,
}

const SMALL: &str = "hidden = [32, 32]\nbatch_size = 32\nbuffer_size = 5000\nlearning_starts = 200\n\
eval_interval = 400\neval_episodes = 5\nfinal_eval_episodes = 10\nlog_interval = 200\n\
checkpoint_interval = 400\nenv_steps_per_update = 4\n";

fn parse(argv: &[&str]) -> TrainArgs {
    TrainCmd::try_parse_from(std::iter::once("x").chain(argv.iter().copied()))
        .unwrap()
        .args
}

/// A temporary run directory for the resume tests, whose `run.json` each test rewrites.
struct RunDir {
    _tmp: tempfile::TempDir,
    path: PathBuf,
}

impl RunDir {
    fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("run");
        std::fs::create_dir(&path).unwrap();
        Self { _tmp: tmp, path }
    }

    /// The directory as `--resume` takes it.
    fn arg(&self) -> &str {
        self.path.to_str().unwrap()
    }

    /// Writes `json` as the run's `run.json`.
    fn save(&self, json: &str) {
        std::fs::write(self.path.join("run.json"), json).unwrap();
    }
}

#[test]
fn flags_override_the_config_file_which_overrides_the_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("c.toml");
    std::fs::write(&file, "q_lr = 0.0005\nseed = 4\nnum_envs = 3\n").unwrap();
    let defaults = SacConfig {
        total_steps: 777,
        ..SacConfig::default()
    };
    let a = parse(&[
        "--config",
        file.to_str().unwrap(),
        "--seed",
        "9",
        "--obs",
        "gt",
        "--backend",
        "flex",
    ]);
    let cfg = a.resolve_config(defaults.clone()).unwrap();
    assert_eq!(
        (cfg.q_lr, cfg.seed, cfg.num_envs, cfg.total_steps),
        (5e-4, 9, 3, 777)
    );
    assert_eq!(a.obs_mode().unwrap(), ObsMode::Gt);
    assert_eq!(
        a.run_dir("ruler", ObsMode::Gt, cfg.seed),
        PathBuf::from("runs/ruler-gt-s9")
    );
    let guided = parse(&[
        "--guide-horizon",
        "200",
        "--guide-steps",
        "300000",
        "--guide-success",
        "0.5",
        "--guide-bc-weight",
        "2.5",
    ]);
    let cfg = guided.resolve_config(defaults.clone()).unwrap();
    assert_eq!(
        (
            cfg.guide_horizon,
            cfg.guide_steps,
            cfg.guide_success,
            cfg.guide_bc_weight
        ),
        (200, 300_000, 0.5, 2.5)
    );
    let e = parse(&["--guide-horizon", "200"]).resolve_config(defaults.clone());
    assert!(e.unwrap_err().to_string().contains("guide_steps"));
    let e = parse(&["--guide-bc-weight", "1"]).resolve_config(defaults.clone());
    assert!(e.unwrap_err().to_string().contains("guide_horizon"));
    let none = parse(&[]);
    assert_eq!(none.obs_mode().unwrap(), ObsMode::Origami);
    assert_eq!(none.resolve_config(defaults.clone()).unwrap(), defaults);
    // Bad values are refused at parse time or with the key named.
    assert!(TrainCmd::try_parse_from(["x", "--backend", "tpu"]).is_err());
    assert!(TrainCmd::try_parse_from(["x", "--obs", "pixels"]).is_err());
    std::fs::write(&file, "tau = 2.0\n").unwrap();
    let e = parse(&["--config", file.to_str().unwrap()]).resolve_config(defaults.clone());
    assert!(e.unwrap_err().to_string().contains("tau"));
    std::fs::write(&file, "taux = 0.1\n").unwrap();
    let e = parse(&["--config", file.to_str().unwrap()]).resolve_config(defaults);
    let e = e.unwrap_err();
    assert!(e.is_bad_input() && e.to_string().contains("c.toml"), "{e}");
    assert_eq!(exit_code::<()>(&Err(e)), 2);
}

#[test]
fn train_main_writes_a_run_that_evaluate_and_plot_curves_read() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_file = dir.path().join("small.toml");
    std::fs::write(&cfg_file, SMALL).unwrap();
    let mut runs = Vec::new();
    for (obs, seed) in [("gt", "1"), ("gt", "2"), ("origami", "1")] {
        let out = dir.path().join(format!("{obs}-{seed}"));
        let args = parse(&[
            "--obs",
            obs,
            "--steps",
            "1200",
            "--seed",
            seed,
            "--num-envs",
            "2",
            "--config",
            cfg_file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let s = train_main(
            &args,
            "point-mass",
            &RunDefaults::paper(SacConfig::default()),
            |_| point_mass(40),
            None,
        )
        .unwrap();
        assert_eq!(s.steps, 1200);
        assert_eq!(s.extra["obs"], serde_json::json!(obs));
        let table = final_table("point-mass", obs, &s, &out);
        assert!(table.contains("success rate") && table.contains("steps/s"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        for k in [
            "success_rate",
            "return",
            "steps",
            "wall_s",
            "steps_per_s",
            "config",
        ] {
            assert!(json.get(k).is_some(), "summary.json lacks {k}");
        }
        runs.push(out);
    }
    // evaluate: same protocol as the run's final evaluation when given the run's seed.
    let ev = EvalCmd::try_parse_from([
        "x",
        runs[0].to_str().unwrap(),
        "--episodes",
        "10",
        "--seed",
        "1",
        "--json",
    ])
    .unwrap()
    .args;
    let r = evaluate_main(&ev, |extra| {
        assert_eq!(extra["task"], serde_json::json!("point-mass"));
        point_mass(40)
    })
    .unwrap();
    let summary: Summary =
        serde_json::from_str(&std::fs::read_to_string(runs[0].join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(r.episodes.len(), 10);
    assert_eq!(
        (r.success_rate, r.return_mean),
        (summary.success_rate, summary.return_mean)
    );

    // plot_curves: two groups, the gt one over two seeds.
    let curves = plot::load_curves(&runs).unwrap();
    assert_eq!(curves.len(), 2);
    let gt = curves.iter().find(|c| c.label == "point-mass gt").unwrap();
    assert_eq!(gt.runs, 2);
    assert_eq!(gt.steps, vec![400, 800, 1200]);
    let png = dir.path().join("curves.png");
    plot::plot(&curves, &png, (900, 360)).unwrap();
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (900, 360));
    assert!(plot::load_curves(&[dir.path().join("missing")]).is_err());
    assert!(plot::load_curves(&[]).is_err());
}

#[test]
fn a_resumed_run_keeps_its_shaping_and_bad_weights_are_refused() {
    let run = RunDir::new();
    let r = run.arg();
    let weight = |args: &[&str]| parse(args).shaping().unwrap().weight;
    run.save(r#"{"extra": {"obs": "gt", "approach_shaping": 1.5, "shaping_gamma": 0.9}}"#);
    let saved = parse(&["--resume", r]).shaping().unwrap();
    assert_eq!((saved.weight, saved.gamma), (1.5, 0.9));
    assert_eq!(weight(&["--resume", r, "--shaping", "1.5"]), 1.5);
    let e = parse(&["--resume", r, "--shaping", "2"])
        .shaping()
        .unwrap_err();
    assert!(e.is_bad_input() && e.to_string().contains("1.5"), "{e}");
    // Shaped runs from before the discount was saved used SAC's.
    run.save(r#"{"extra": {"obs": "gt", "approach_shaping": 50}}"#);
    let legacy = parse(&["--resume", r]).shaping().unwrap();
    assert_eq!((legacy.weight, legacy.gamma), (50.0, Shaping::LEGACY_GAMMA));
    // Runs from before the flag existed were not shaped.
    run.save(r#"{"extra": {"obs": "gt"}}"#);
    assert_eq!(weight(&["--resume", r]), 0.0);
    assert_eq!(parse(&[]).shaping().unwrap(), Shaping::OFF);
    let new = parse(&["--shaping", "50"]).shaping().unwrap();
    assert_eq!(
        (new.weight, new.gamma),
        (50.0, origami_sim::env::SHAPING_GAMMA)
    );
    assert!(
        parse(&["--shaping=-1"])
            .shaping()
            .unwrap_err()
            .is_bad_input()
    );
    assert!(
        parse(&["--shaping", "NaN"])
            .shaping()
            .unwrap_err()
            .is_bad_input()
    );
    // The discount: given, kept by a resume, refused when it would change or is no discount.
    let plain = parse(&["--shaping", "50", "--shaping-gamma", "1"])
        .shaping()
        .unwrap();
    assert_eq!((plain.weight, plain.gamma), (50.0, 1.0));
    run.save(r#"{"extra": {"obs": "gt", "approach_shaping": 50, "shaping_gamma": 1.0}}"#);
    assert_eq!(parse(&["--resume", r]).shaping().unwrap(), plain);
    assert_eq!(
        parse(&["--resume", r, "--shaping-gamma", "1"])
            .shaping()
            .unwrap(),
        plain
    );
    let e = parse(&["--resume", r, "--shaping-gamma", "0.99"])
        .shaping()
        .unwrap_err();
    assert!(
        e.is_bad_input() && e.to_string().contains("discount is 1"),
        "{e}"
    );
    for bad in ["1.5", "-0.1", "NaN"] {
        let flag = format!("--shaping-gamma={bad}");
        let e = parse(&[&flag]).shaping().unwrap_err();
        assert!(e.is_bad_input(), "{bad}: {e}");
    }
}

#[test]
fn a_resumed_run_keeps_its_root_pose_link_observations_and_hindsight_root() {
    let run = RunDir::new();
    let r = run.arg();
    type Switch = fn(&TrainArgs) -> origami_core::Result<bool>;
    let switches: [(&str, &str, Switch); 3] = [
        ("--root-pose", "root_pose_obs", TrainArgs::root_pose),
        ("--link-obs", "link_obs", TrainArgs::link_obs),
        (
            "--hindsight-keep-root",
            "hindsight_keep_root",
            TrainArgs::hindsight_keep_root,
        ),
    ];
    for (flag, key, switch) in switches {
        let on = |args: &[&str]| switch(&parse(args));
        assert!(!on(&[]).unwrap());
        assert!(on(&[flag]).unwrap());
        assert!(on(&[&format!("{flag}=true")]).unwrap());
        assert!(!on(&[&format!("{flag}=false")]).unwrap());
        assert!(TrainCmd::try_parse_from(["x", &format!("{flag}=maybe")]).is_err());
        // Runs from before the flag did not observe it; a flag cannot widen their networks.
        run.save(r#"{"extra": {"obs": "gt"}}"#);
        assert!(!on(&["--resume", r]).unwrap());
        let e = on(&["--resume", r, flag]).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains(flag), "{e}");
        run.save(&format!(
            r#"{{"extra": {{"obs": "gt", "{key}": true, "approach_shaping": 50}}}}"#
        ));
        let opts = parse(&["--resume", r]).env_options().unwrap();
        assert_eq!(
            (opts.root_pose_obs, opts.link_obs, opts.hindsight_keep_root),
            (
                key == "root_pose_obs",
                key == "link_obs",
                key == "hindsight_keep_root"
            )
        );
        assert_eq!(opts.shaping.weight, 50.0);
        assert!(on(&["--resume", r, flag]).unwrap());
        // Nor can `=false` take it out of a run trained with it.
        let off = format!("{flag}=false");
        let e = on(&["--resume", r, &off]).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains(&off), "{e}");
        run.save(&format!(r#"{{"extra": {{"obs": "gt", "{key}": "yes"}}}}"#));
        let e = on(&["--resume", r]).unwrap_err();
        assert!(e.to_string().contains(&format!("extra.{key}")), "{e}");
    }
}

#[test]
fn a_resumed_run_keeps_its_training_reward() {
    use origami_sim::TrainingReward;
    let run = RunDir::new();
    let r = run.arg();
    let reward = |args: &[&str]| parse(args).reward();
    assert_eq!(reward(&[]).unwrap(), TrainingReward::Paper);
    assert_eq!(
        reward(&["--reward", "links"]).unwrap(),
        TrainingReward::LinkDistance
    );
    let Err(e) = TrainCmd::try_parse_from(["x", "--reward", "shaped"]) else {
        panic!("--reward shaped was accepted");
    };
    assert!(e.to_string().contains("paper, links"), "{e}");
    // Runs from before the flag learnt from the paper's reward.
    run.save(r#"{"extra": {"obs": "gt"}}"#);
    assert_eq!(reward(&["--resume", r]).unwrap(), TrainingReward::Paper);
    let e = reward(&["--resume", r, "--reward", "links"]).unwrap_err();
    assert!(e.is_bad_input() && e.to_string().contains("paper"), "{e}");
    run.save(r#"{"extra": {"obs": "gt", "training_reward": "links"}}"#);
    let opts = parse(&["--resume", r]).env_options().unwrap();
    assert_eq!(opts.reward, TrainingReward::LinkDistance);
    run.save(r#"{"extra": {"obs": "gt", "training_reward": "fast"}}"#);
    let e = reward(&["--resume", r]).unwrap_err();
    assert!(e.to_string().contains("extra.training_reward"), "{e}");
    // The observation mode is read the same way, and a run must name it.
    for (json, says) in [
        (r#"{"extra": {"obs": "lidar"}}"#, "unknown name \"lidar\""),
        (r#"{"extra": {"obs": 3}}"#, "not a name"),
        (r#"{"extra": {}}"#, "does not name its observation mode"),
    ] {
        run.save(json);
        let e = parse(&["--resume", r]).obs_mode().unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("extra.obs") && e.to_string().contains(says),
            "{json}: {e}"
        );
    }
}

#[test]
fn a_resumed_run_keeps_its_near_goals_and_evaluations_drop_them() {
    let run = RunDir::new();
    let r = run.arg();
    let near = |args: &[&str]| parse(args).near_goals();
    assert_eq!(near(&[]).unwrap(), 0.0);
    assert_eq!(near(&["--near-goals", "0.5"]).unwrap(), 0.5);
    for bad in ["1.5", "-0.1", "NaN"] {
        let flag = format!("--near-goals={bad}");
        assert!(near(&[flag.as_str()]).unwrap_err().is_bad_input());
    }
    run.save(r#"{"extra": {"obs": "gt", "near_goal_fraction": 0.5}}"#);
    let opts = parse(&["--resume", r]).env_options().unwrap();
    assert_eq!(opts.near_goals, 0.5);
    assert_eq!(opts.evaluated().near_goals, 0.0);
    assert_eq!(opts.evaluated().reward, opts.reward);
    let e = near(&["--resume", r, "--near-goals", "0.2"]).unwrap_err();
    assert!(e.is_bad_input() && e.to_string().contains("0.5"), "{e}");
    // Runs from before the flag had none.
    run.save(r#"{"extra": {"obs": "gt"}}"#);
    assert_eq!(near(&["--resume", r]).unwrap(), 0.0);
}

#[test]
fn a_resumed_run_keeps_its_placement_and_evaluations_keep_it_too() {
    use origami_sim::PlacementKind;
    let run = RunDir::new();
    let r = run.arg();
    let placement = |args: &[&str]| parse(args).placement();
    assert_eq!(placement(&[]).unwrap(), PlacementKind::Random);
    assert_eq!(
        placement(&["--placement", "fixed"]).unwrap(),
        PlacementKind::Fixed
    );
    let Err(e) = TrainCmd::try_parse_from(["x", "--placement", "anywhere"]) else {
        panic!("--placement anywhere was accepted");
    };
    assert!(e.to_string().contains("random, fixed"), "{e}");
    run.save(r#"{"extra": {"obs": "gt", "placement": "fixed"}}"#);
    let opts = parse(&["--resume", r]).env_options().unwrap();
    assert_eq!(opts.placement, PlacementKind::Fixed);
    // Unlike near goals, the placement is the task: evaluations are on the same one.
    assert_eq!(opts.evaluated().placement, PlacementKind::Fixed);
    let e = placement(&["--resume", r, "--placement", "random"]).unwrap_err();
    assert!(e.is_bad_input() && e.to_string().contains("fixed"), "{e}");
    run.save(r#"{"extra": {"obs": "gt", "placement": true}}"#);
    let e = placement(&["--resume", r]).unwrap_err();
    assert!(e.to_string().contains("extra.placement"), "{e}");
    // Runs from before the flag placed their roots at random.
    run.save(r#"{"extra": {"obs": "gt"}}"#);
    assert_eq!(placement(&["--resume", r]).unwrap(), PlacementKind::Random);
}

#[test]
fn a_resumed_run_keeps_its_config_except_the_budget_and_the_paced_rate() {
    let run = RunDir::new();
    let r = run.arg();
    let saved = SacConfig {
        total_steps: 400_000,
        num_envs: 4,
        guide_horizon: 250,
        guide_steps: 5_000_000,
        guide_success: 0.5,
        ..SacConfig::default()
    };
    std::fs::write(run.path.join("config.toml"), saved.to_toml().unwrap()).unwrap();
    // The binary's defaults differ from the saved run's; a resume keeps the run's.
    let defaults = SacConfig {
        num_envs: 8,
        ..SacConfig::default()
    };
    let plain = parse(&["--resume", r])
        .run_config(defaults.clone())
        .unwrap();
    assert_eq!(plain, saved);
    let changed = parse(&["--resume", r, "--steps", "900000", "--guide-success", "0.3"])
        .run_config(defaults.clone())
        .unwrap();
    assert_eq!(
        changed,
        SacConfig {
            total_steps: 900_000,
            guide_success: 0.3,
            ..saved.clone()
        }
    );
    // Flags equal to the run's own are no change.
    let same =
        parse(&["--resume", r, "--num-envs", "4", "--seed", "1"]).run_config(defaults.clone());
    assert_eq!(same.unwrap(), saved);
    // Anything else would be ignored by the run: refused, naming what and where.
    for (argv, key) in [
        (vec!["--num-envs", "8"], "num_envs = 8"),
        (vec!["--seed", "2"], "seed = 2"),
        (vec!["--guide-horizon", "100"], "guide_horizon = 100"),
    ] {
        let mut all = vec!["--resume", r];
        all.extend(argv);
        let e = parse(&all)
            .run_config(defaults.clone())
            .unwrap_err()
            .to_string();
        assert!(e.contains(key) && e.contains("config.toml"), "{e}");
    }
    let file = run.path.join("other.toml");
    std::fs::write(&file, "batch_size = 64\n").unwrap();
    let e = parse(&["--resume", r, "--config", file.to_str().unwrap()])
        .run_config(defaults.clone())
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch_size = 64"), "{e}");
    // A new run resolves as before.
    let fresh = parse(&["--num-envs", "2"]).run_config(defaults).unwrap();
    assert_eq!(fresh.num_envs, 2);
}

#[test]
fn a_resumed_run_keeps_its_scripted_expert() {
    use crate::tasks::DemoPolicy;
    let run = RunDir::new();
    let r = run.arg();
    assert_eq!(parse(&[]).demo_policy().unwrap(), DemoPolicy::Memoryless);
    let given = parse(&["--demo-policy", "smooth"]).demo_policy().unwrap();
    assert_eq!(given, DemoPolicy::Smooth);
    run.save(r#"{"extra": {"obs": "gt", "demo_policy": "smooth"}}"#);
    assert_eq!(
        parse(&["--resume", r]).demo_policy().unwrap(),
        DemoPolicy::Smooth
    );
    let e = parse(&["--resume", r, "--demo-policy", "scripted"])
        .demo_policy()
        .unwrap_err()
        .to_string();
    assert!(e.contains("that run's expert is smooth"), "{e}");
    // Runs from before the key was saved: the memoryless expert, the flag's default then.
    run.save(r#"{"extra": {"obs": "gt"}}"#);
    assert_eq!(
        parse(&["--resume", r]).demo_policy().unwrap(),
        DemoPolicy::Memoryless
    );
    run.save(r#"{"extra": {"obs": "gt", "demo_policy": "oracle"}}"#);
    let e = parse(&["--resume", r])
        .demo_policy()
        .unwrap_err()
        .to_string();
    assert!(e.contains("extra.demo_policy"), "{e}");
}

#[test]
fn the_main_jobs_defaults_are_the_readmes_ruler_recipe_and_flags_still_override_them() {
    use crate::tasks::{knife_defaults, ruler_defaults, sac_defaults};
    use origami_sim::{PlacementKind, TrainingReward};
    let ruler = ruler_defaults();
    // The recipe file of the README's ruler runs (5-step returns), under the main job's
    // budget: one update per 4 environment steps instead of 2.
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/results");
    let recipe = results.join("ruler-guide/ruler-her-paced33-b5m-n5.toml");
    let file = parse(&["--config", recipe.to_str().unwrap()])
        .resolve_config(sac_defaults())
        .unwrap();
    assert_eq!(
        ruler.sac,
        SacConfig {
            env_steps_per_update: 4,
            buffer_size: 5 * sac_defaults().total_steps as usize,
            eval_interval: 50_000,
            ..file
        }
    );
    ruler.sac.validate().unwrap();
    // The README's way back to the paper's SAC under the main job's budget.
    let paper_toml = results.join("ruler-main/paper.toml");
    let paper_sac = parse(&["--config", paper_toml.to_str().unwrap()])
        .resolve_config(ruler.sac.clone())
        .unwrap();
    assert_eq!(paper_sac, sac_defaults());
    let opts = parse(&[]).with_defaults(&ruler).env_options().unwrap();
    assert_eq!(
        (
            opts.reward,
            opts.placement,
            opts.root_pose_obs,
            opts.hindsight_keep_root,
            opts.link_obs
        ),
        (
            TrainingReward::Sparse,
            PlacementKind::Fixed,
            true,
            true,
            false
        )
    );
    // Each can be set back to the paper's environment.
    let paper = parse(&[
        "--reward",
        "paper",
        "--placement",
        "random",
        "--root-pose=false",
        "--hindsight-keep-root=false",
    ])
    .with_defaults(&ruler)
    .env_options()
    .unwrap();
    let knife = parse(&[])
        .with_defaults(&knife_defaults())
        .env_options()
        .unwrap();
    assert_eq!(paper, knife);
    assert_eq!(knife.reward, TrainingReward::Paper);
    assert_eq!(knife_defaults().sac, sac_defaults());
    // A resumed run keeps its own, not the binary's: one from before the flags had none.
    let run = RunDir::new();
    run.save(r#"{"extra": {"obs": "gt"}}"#);
    let resumed = parse(&["--resume", run.arg()])
        .with_defaults(&ruler)
        .env_options()
        .unwrap();
    assert_eq!(resumed, knife);
}
