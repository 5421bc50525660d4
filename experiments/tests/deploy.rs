//! `deploy` end to end: dry runs of a tiny SAC checkpoint (trained here by `ruler_sac`) on the
//! ruler's model from the simulator's cached demo discovery, fault injection through the
//! emulator, bad input, and the observation it builds against the simulator's own.

use experiments::deploy::control::{Controller, Goal, LoopConfig, ObjectParts, Outcome, Policy};
use experiments::deploy::dry_run::{BusClock, DryRunWorld};
use experiments::deploy::feed::{FeedItem, KeypointFeed, format_frame, parse_frame};
use experiments::deploy::log::StepLog;
use experiments::deploy::{DeployError, run_on, safety_config, task_interface};
use experiments::tasks::DEMO_SEED;
use origami_core::arm::{ArmCalibration, JOINTS, NUM_JOINTS};
use origami_core::env::{Env, Observation};
use origami_hw::emulator::MemoryTransport;
use origami_sim::perception::{SimCamera, Tracker, TrackerConfig, model_for};
use origami_sim::{EnvConfig, Scene, Task};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SMALL: &str = "hidden = [32, 32]\nlearning_starts = 300\nbatch_size = 32\nnum_envs = 2\n\
eval_interval = 1000\neval_episodes = 1\nfinal_eval_episodes = 1\nlog_interval = 500\n\
checkpoint_interval = 500\nbuffer_size = 5000\nsave_replay_buffer = false\n";

/// A scratch folder with a nominal calibration, the ruler's cached model and a tiny policy.
struct Setup {
    dir: tempfile::TempDir,
    cal: PathBuf,
    model: PathBuf,
    policy: PathBuf,
}

fn setup(obs: &str) -> Setup {
    setup_with(&["--obs", obs])
}

/// [`setup`] with a policy trained with these `ruler_sac` flags.
fn setup_with(flags: &[&str]) -> Setup {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("calibration.json");
    ArmCalibration::nominal().write(&cal).unwrap();
    let m = model_for(&EnvConfig::new(Task::Ruler), DEMO_SEED).unwrap();
    let model = dir.path().join("ruler-model.json");
    std::fs::write(&model, serde_json::to_string(&*m).unwrap()).unwrap();
    let cfg = dir.path().join("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    let policy = dir.path().join("run");
    // The paper's environment, not the main job's recipe, whose root displacement needs a
    // hand-eye calibration on the real arm path.
    let out = Command::new(env!("CARGO_BIN_EXE_ruler_sac"))
        .args(flags)
        .args(["--root-pose=false", "--hindsight-keep-root=false"])
        .args(["--reward", "paper", "--placement", "random"])
        .args(["--steps", "400", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&policy)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Setup {
        dir,
        cal,
        model,
        policy,
    }
}

impl Setup {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// `deploy --dry-run` with the files of the setup (unless `extra` gives its own) and
    /// `extra` arguments.
    fn deploy(&self, extra: &[&str]) -> Output {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_deploy"));
        cmd.arg("--dry-run");
        for (flag, path) in [
            ("--calibration", &self.cal),
            ("--model", &self.model),
            ("--policy", &self.policy),
        ] {
            if !extra.contains(&flag) {
                cmd.arg(flag).arg(path);
            }
        }
        cmd.args(extra).output().unwrap()
    }

    /// `deploy` without `--dry-run`, stdin closed.
    fn deploy_real(&self, extra: &[&str]) -> Output {
        Command::new(env!("CARGO_BIN_EXE_deploy"))
            .arg("--calibration")
            .arg(&self.cal)
            .arg("--model")
            .arg(&self.model)
            .arg("--policy")
            .arg(&self.policy)
            .arg("--log")
            .arg(self.path("real.jsonl"))
            .args(extra)
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap()
    }

    /// A dry run toward `goal` for `steps` steps with the fault `inject` (and `extra` flags),
    /// logging to a file of its own: the output and the log's lines.
    fn injected(
        &self,
        goal: &Path,
        steps: &str,
        inject: &str,
        extra: &[&str],
    ) -> (Output, Vec<Value>) {
        let log = self.path(&format!("{}.jsonl", inject.replace([':', '@'], "-")));
        let mut args = vec![
            "--goal",
            goal.to_str().unwrap(),
            "--steps",
            steps,
            "--inject",
            inject,
            "--log",
            log.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let out = self.deploy(&args);
        (out, read_log(&log))
    }

    fn goal(&self, seed: &str) -> PathBuf {
        let goal = self.path(&format!("goal-{seed}.npz"));
        let out = self.deploy(&["--seed", seed, "--write-goal", goal.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        goal
    }
}

fn read_log(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A log entry's array of numbers.
fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_dry_run_logs_every_step_within_the_calibrated_limits() {
    let s = setup("origami");
    let goal = s.goal("1");
    // Seed 1, 60 steps, logging to `log`.
    let dry_run = |log: &Path| {
        s.deploy(&[
            "--seed",
            "1",
            "--goal",
            goal.to_str().unwrap(),
            "--steps",
            "60",
            "--log",
            log.to_str().unwrap(),
        ])
    };
    let log = s.path("log.jsonl");
    let out = dry_run(&log);
    assert!(out.status.success(), "{}", stderr(&out));
    let lines = read_log(&log);
    assert_eq!(lines[0]["event"], "start");
    // Arm 15, Δq̂ 2, where the object is: planar pose 4 and q̂ 2 (the simulator's default).
    assert_eq!(lines[0]["obs_dim"], 23);
    let steps: Vec<&Value> = lines.iter().filter(|l| l.get("step").is_some()).collect();
    assert_eq!(steps.len(), 60);
    let cal = ArmCalibration::nominal();
    for (k, st) in steps.iter().enumerate() {
        assert_eq!(st["step"], k);
        let counts = st["goal_counts"].as_array().unwrap();
        for (j, c) in counts.iter().enumerate() {
            let c = c.as_u64().unwrap();
            let m = &cal.motors[j];
            assert!(
                (u64::from(m.range_min)..=u64::from(m.range_max)).contains(&c),
                "step {k}: {} goal {c} outside {}..{}",
                JOINTS[j].name,
                m.range_min,
                m.range_max
            );
        }
        assert_eq!(st["obs"].as_array().unwrap().len(), 23);
        let a = st["action"].as_array().unwrap();
        assert!(a.iter().all(|v| v.as_f64().unwrap().abs() <= 1.0));
        // Lock-step emulated time: one 50 ms control period per step.
        let t = st["t"].as_f64().unwrap();
        assert!((t - 0.05 * k as f64).abs() < 1e-6, "{t}");
    }
    // Each goal reaches the servos as the count of LeRobot's convention (ROBOT.md): angle 0
    // (the gripper's: 45 degrees, mid-way in -10..100) at the middle of the calibrated
    // range, 4096 counts a turn.
    let count_per_rad = 4096.0 / std::f64::consts::TAU;
    let mut largest_move = 0.0f64;
    for (k, st) in steps.iter().enumerate() {
        let goal = floats(&st["goal_rad"]);
        let counts = floats(&st["goal_counts"]);
        for j in 0..NUM_JOINTS {
            let m = &cal.motors[j];
            let mid = 0.5 * (f64::from(m.range_min) + f64::from(m.range_max));
            let zero = if JOINTS[j].name == "gripper" {
                45f64.to_radians()
            } else {
                0.0
            };
            let want = mid + (goal[j] - zero) * count_per_rad;
            assert!(
                (counts[j] - want).abs() <= 0.5 + 1e-6,
                "step {k}: {} goal {} rad written as {} counts, {want} expected",
                JOINTS[j].name,
                goal[j],
                counts[j]
            );
        }
        // The arm follows its goals: one 50 ms period later every joint is at the goal it
        // was sent, to the count the encoder resolves.
        if let Some(next) = steps.get(k + 1) {
            let q_next = floats(&next["q"]);
            let q = floats(&st["q"]);
            for j in 0..NUM_JOINTS {
                largest_move = largest_move.max((goal[j] - q[j]).abs());
                assert!(
                    (q_next[j] - goal[j]).abs() < 1.5 / count_per_rad,
                    "step {k}: {} at {} rad, sent to {} rad",
                    JOINTS[j].name,
                    q_next[j],
                    goal[j]
                );
            }
        }
    }
    // The policy moved the arm by more than the tolerance, so a still arm would fail.
    assert!(
        largest_move > 5.0 / count_per_rad,
        "largest step {largest_move} rad"
    );
    let stop = lines.iter().find(|l| l["event"] == "stop").unwrap();
    assert_eq!(stop["error"], false);
    assert_eq!(stop["safe_state"], "hold");
    let end = lines.last().unwrap();
    assert_eq!(end["event"], "dry_run_end");
    assert_eq!(end["torque_enable"], Value::from(vec![true; 6]));

    // The same seed gives the same run, line for line.
    let log2 = s.path("log2.jsonl");
    let out = dry_run(&log2);
    assert!(out.status.success());
    let strip = |v: Vec<Value>| -> Vec<Value> {
        v.into_iter()
            .map(|mut l| {
                if let Some(o) = l.as_object_mut() {
                    o.remove("busy_s");
                }
                l
            })
            .collect()
    };
    assert_eq!(strip(read_log(&log)), strip(read_log(&log2)));
}

/// Pushes the tool to a point beyond a link, down to the table, then through the link toward
/// the base: a policy that must move the object if the loop really closes through the
/// simulator.
struct PushThrough {
    target: [f64; 2],
    phase: usize,
}

impl Policy for PushThrough {
    fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>, DeployError> {
        let p = [f64::from(obs[12]), f64::from(obs[13]), f64::from(obs[14])];
        let r = self.target[0].hypot(self.target[1]);
        let u = [self.target[0] / r, self.target[1] / r];
        let beyond = [self.target[0] + 0.06 * u[0], self.target[1] + 0.06 * u[1]];
        let inside = [self.target[0] - 0.06 * u[0], self.target[1] - 0.06 * u[1]];
        let (goal, z) = match self.phase {
            0 => (beyond, 0.08),
            1 => (beyond, 0.01),
            _ => (inside, 0.01),
        };
        let d = [goal[0] - p[0], goal[1] - p[1], z - p[2]];
        if d.iter().all(|v| v.abs() < 0.004) {
            self.phase += 1;
        }
        Ok(d.iter()
            .map(|v| (v / 0.01).clamp(-1.0, 1.0) as f32)
            .collect())
    }
}

#[test]
fn the_simulated_object_responds_to_the_arm_the_loop_drives() {
    let m = model_for(&EnvConfig::new(Task::Ruler), DEMO_SEED).unwrap();
    let cal = ArmCalibration::nominal();
    let mut world = DryRunWorld::nominal_ruler(2).unwrap();
    let coms = world.scene().object_link_coms();
    // Pushing the middle link through turns its hinges as well as sliding the ruler.
    let target = [coms[1].x, coms[1].y];
    let (gp, gv) = world.goal_view();
    let (gp, gv) = (gp.to_vec(), gv.to_vec());
    let iface = task_interface(Task::Ruler);
    let mut ctl = Controller::new(
        &m.model,
        Goal::View {
            points: &gp,
            visible: &gv,
            source: "the simulated goal view",
        },
        ObjectParts::default(),
        &iface,
        Box::new(PushThrough { target, phase: 0 }),
    )
    .unwrap();
    let mut transport = MemoryTransport::new(world.bus());
    transport.step_s = 0.0;
    let cfg = LoopConfig {
        steps: Some(150),
        pace: false,
        ..LoopConfig::default()
    };
    let args = dry_run_args();
    let clock = BusClock(world.bus());
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("log.jsonl");
    let mut log = StepLog::create(&log_path).unwrap();
    let out = run_on(
        transport,
        Box::new(BusClock(world.bus())),
        &clock,
        &mut world,
        &mut ctl,
        &mut log,
        &cfg,
        &cal,
        safety_config(&iface, &args),
        true,
    )
    .unwrap();
    assert_eq!(out.steps, 150);
    let moved = world
        .scene()
        .object_link_coms()
        .iter()
        .zip(&coms)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(moved > 0.01, "the object moved {moved} m");
    drop(log);
    // The estimator saw it: at every step q̂ has changed from its first value by what the
    // simulator's true hinge angles changed by (q̂'s zero is the demo's reference frame, not
    // the simulator's, so changes are compared).
    let steps: Vec<Value> = read_log(&log_path)
        .into_iter()
        .filter(|l| l.get("q_hat").is_some())
        .collect();
    assert_eq!(steps.len(), 150);
    let (q_hat0, q_true0) = (
        floats(&steps[0]["q_hat"]),
        floats(&steps[0]["sim"]["true_q"]),
    );
    let mut largest_true_change = 0.0f64;
    for (i, l) in steps.iter().enumerate() {
        let (q_hat, q_true) = (floats(&l["q_hat"]), floats(&l["sim"]["true_q"]));
        for k in 0..q_hat.len() {
            let (d_hat, d_true) = (q_hat[k] - q_hat0[k], q_true[k] - q_true0[k]);
            largest_true_change = largest_true_change.max(d_true.abs());
            assert!(
                (d_hat - d_true).abs() < 0.01,
                "step {i} joint {k}: q̂ changed by {d_hat} rad, the hinge by {d_true} rad"
            );
        }
    }
    // Far more than the tolerance: a q̂ that stood still would fail.
    assert!(
        largest_true_change > 0.05,
        "the hinges turned by {largest_true_change} rad at most"
    );
}

#[test]
fn a_silent_servo_stops_the_arm_and_keeps_the_log() {
    let s = setup("origami");
    let goal = s.goal("0");
    let (out, lines) = s.injected(&goal, "40", "silent:3@10", &[]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("servo 3 does not answer"), "{err}");
    let steps = lines.iter().filter(|l| l.get("step").is_some()).count();
    assert!((9..=10).contains(&steps), "{steps} steps logged");
    let stop = lines.iter().find(|l| l["event"] == "stop").unwrap();
    assert_eq!(stop["error"], true);
    // Held by default (no brakes: torque off would drop the arm): torque stays on all six.
    assert_eq!(stop["safe_state"], "hold");
    let end = lines.iter().find(|l| l["event"] == "dry_run_end").unwrap();
    assert_eq!(end["torque_enable"], Value::from(vec![true; 6]));

    // --on-fault torque-off asks for the limp arm instead: the broadcast reaches all six.
    let (out, lines) = s.injected(&goal, "40", "hot:2@5", &["--on-fault", "torque-off"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("shoulder_lift at 80 C"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        lines.iter().find(|l| l["event"] == "stop").unwrap()["safe_state"],
        "torque_off"
    );
    let end = lines.iter().find(|l| l["event"] == "dry_run_end").unwrap();
    assert_eq!(end["torque_enable"], Value::from(vec![false; 6]));

    // The port vanishing mid-run: exit 1, the log says the safe stop could not be made.
    let (out, lines) = s.injected(&goal, "40", "vanish@7", &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("vanished"), "{}", stderr(&out));
    assert!(lines.iter().filter(|l| l.get("step").is_some()).count() >= 6);

    // Ctrl-C: the safety layer holds (its interrupt action), exit 1, log kept.
    let (out, lines) = s.injected(&goal, "40", "sigint@4", &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("interrupted"), "{}", stderr(&out));
    assert_stopped(&lines, "hold", true);
}

#[test]
fn bad_frames_are_skipped_or_stop_the_run_and_bad_input_exits_2() {
    let s = setup("origami");
    let goal = s.goal("0");
    let g = goal.to_str().unwrap();
    // A NaN coordinate: that frame is skipped and reported, the run goes on.
    let (out, lines) = s.injected(&goal, "20", "nan@5", &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let skipped: Vec<&Value> = lines
        .iter()
        .filter(|l| l.get("skipped").is_some())
        .collect();
    assert_eq!(skipped.len(), 1);
    assert!(skipped[0]["faults"][0].as_str().unwrap().contains("NaN"));
    assert_eq!(lines.iter().filter(|l| l.get("obs").is_some()).count(), 20);
    // A frame with a point missing: bad input, exit 2, the log kept, and the arm held with
    // torque on (the SO-101 has no brakes: a bad stream line must not drop it).
    let (out, lines) = s.injected(&goal, "20", "short@3", &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("keypoints"), "{}", stderr(&out));
    assert_stopped(&lines, "hold", true);
    // --on-loop-error torque-off asks for the limp arm instead.
    let (out, lines) = s.injected(&goal, "20", "short@3", &["--on-loop-error", "torque-off"]);
    assert_eq!(out.status.code(), Some(2));
    assert_stopped(&lines, "torque_off", false);

    // Bad command lines and files: exit 2, one line naming the problem, no log written.
    let bad_cal = s.path("bad-cal.json");
    let mut text = std::fs::read_to_string(&s.cal).unwrap();
    text = text.replacen("\"gripper\"", "\"grabber\"", 1);
    std::fs::write(&bad_cal, &text).unwrap();
    // An impossible range: the elbow's maximum past the encoder's 4095.
    let bad_range = s.path("bad-range.json");
    let mut cal: Value = serde_json::from_str(&std::fs::read_to_string(&s.cal).unwrap()).unwrap();
    cal["elbow_flex"]["range_max"] = Value::from(5000);
    std::fs::write(&bad_range, cal.to_string()).unwrap();
    let npz = s.path("not.npz");
    std::fs::write(&npz, b"nope").unwrap();
    // A goal view in which no keypoint is seen: no goal joint can be estimated.
    let blind = s.path("blind.npz");
    let t = origami_core::npz::read_tracks(&goal).unwrap();
    let hidden = origami_core::Tracks::new(
        t.num_frames(),
        t.num_points(),
        (0..t.num_frames() * t.num_points())
            .map(|k| t.point(k / t.num_points(), k % t.num_points()))
            .collect(),
        vec![false; t.num_frames() * t.num_points()],
    )
    .unwrap();
    origami_core::npz::write_tracks(&blind, &hidden).unwrap();
    let gt = setup("gt");
    let linked = setup_with(&["--obs", "origami", "--link-obs"]);
    // The ruler's model relabelled as the knife's: a model of another task.
    let mut other: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&s.model).unwrap()).unwrap();
    other["task"] = "knife-a".into();
    let other_model = s.path("knife-model.json");
    std::fs::write(&other_model, other.to_string()).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--goal".into(), npz.display().to_string()], "not.npz"),
        (
            vec!["--goal".into(), s.path("missing.npz").display().to_string()],
            "missing.npz",
        ),
        (vec!["--goal-q".into(), "0.1".into()], "--goal-q"),
        (
            vec!["--goal-q".into(), "1e300,0".into()],
            "joint 0's goal 1e300 lies far outside",
        ),
        (
            vec!["--goal".into(), blind.display().to_string()],
            "blind.npz: key \"points\": joint(s) [0, 1] of the model cannot be estimated from the goal view (0 of",
        ),
        (
            vec!["--goal".into(), g.into(), "--rate-hz".into(), "30".into()],
            "rate",
        ),
        (
            vec![
                "--goal".into(),
                g.into(),
                "--inject".into(),
                "boom@3".into(),
            ],
            "--inject",
        ),
        (
            vec![
                "--goal".into(),
                g.into(),
                "--calibration".into(),
                bad_cal.display().to_string(),
            ],
            "bad-cal.json",
        ),
        (
            vec![
                "--goal".into(),
                g.into(),
                "--policy".into(),
                gt.policy.display().to_string(),
            ],
            "observes gt",
        ),
        (
            vec![
                "--goal".into(),
                g.into(),
                "--policy".into(),
                linked.policy.display().to_string(),
            ],
            "extra.link_obs",
        ),
        (
            vec![
                "--goal".into(),
                g.into(),
                "--calibration".into(),
                bad_range.display().to_string(),
            ],
            "5000",
        ),
        (
            vec![
                "--goal".into(),
                g.into(),
                "--model".into(),
                npz.display().to_string(),
            ],
            "not.npz",
        ),
        (
            vec![
                "--goal".into(),
                g.into(),
                "--model".into(),
                other_model.display().to_string(),
            ],
            "the model was recorded on knife-a, the policy trained on ruler",
        ),
    ];
    for (i, (args, needle)) in cases.iter().enumerate() {
        let log = s.path(&format!("bad{i}.jsonl"));
        let mut a: Vec<&str> = args.iter().map(String::as_str).collect();
        a.extend(["--log", log.to_str().unwrap()]);
        let out = s.deploy(&a);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!log.exists(), "{args:?} left a log");
    }
}

#[test]
fn the_deploy_observation_is_the_simulators() {
    let cfg = EnvConfig::new(Task::Ruler);
    let m = model_for(&cfg, DEMO_SEED).unwrap();
    let mut env = origami_sim::perception::make_env(cfg.clone(), "origami", DEMO_SEED).unwrap();
    let (obs, _) = env.reset(Some(5)).unwrap();
    let Observation::Vector(sim_obs) = obs else {
        panic!("vector observation")
    };
    let n = m.model.num_keypoints;
    let home = origami_sim::env::home_q();
    let episode = env.episode().unwrap().clone();
    // The camera's views as the simulator's tracker sees them, through the stream format: the
    // goal view of a scene built at the goal (as the simulator builds it), then the start.
    let scene = env.scene().unwrap();
    let camera = SimCamera::of_scene(scene).unwrap();
    let mut tracker = Tracker::new(m.keypoints.clone(), TrackerConfig::default()).unwrap();
    let mut rng = origami_core::env::env_rng(0);
    let object = scene.object().clone();
    let goal_scene = Scene::new(
        &object,
        scene.config(),
        &episode.root_pose,
        &episode.goal_q,
        &home,
    )
    .unwrap();
    tracker.observe(&goal_scene, &camera, &mut rng).unwrap();
    let (gp, gv) = (tracker.points().to_vec(), tracker.visible().to_vec());
    tracker.reset();
    tracker.observe(scene, &camera, &mut rng).unwrap();
    let f0 = parse_frame(&format_frame(0.0, tracker.points(), tracker.visible()), n).unwrap();
    let step = env.step(&[0.5, -0.3, -0.2]).unwrap();
    let Observation::Vector(sim_obs1) = step.obs else {
        panic!("vector observation")
    };
    let scene = env.scene().unwrap();
    tracker.observe(scene, &camera, &mut rng).unwrap();
    let f1 = parse_frame(&format_frame(0.05, tracker.points(), tracker.visible()), n).unwrap();

    let iface = task_interface(Task::Ruler);
    struct Fixed;
    impl Policy for Fixed {
        fn act(&mut self, _: &[f32]) -> Result<Vec<f32>, DeployError> {
            Ok(vec![0.5, -0.3, -0.2])
        }
    }
    // The simulator's default observation says where the object is (from the keypoints, in
    // the base frame): the camera's pose is what a hand-eye file gives on the real arm.
    let parts = ObjectParts {
        object_pose: true,
        base_from_camera: Some(*camera.world_from_camera()),
        ..ObjectParts::default()
    };
    let mut ctl = Controller::new(
        &m.model,
        Goal::View {
            points: &gp,
            visible: &gv,
            source: "the simulated goal view",
        },
        parts,
        &iface,
        Box::new(Fixed),
    )
    .unwrap();
    let obs0 = ctl.observation(&home, &[0.0; NUM_JOINTS], &f0).unwrap();
    assert_eq!(obs0, sim_obs);
    let obs1 = ctl
        .observation(scene.arm_q(), scene.arm_qvel(), &f1)
        .unwrap();
    assert_eq!(obs1, sim_obs1);
    // By hand: the home tool point, and Δq̂ near the true goal - start of each hinge.
    assert!(
        (obs0[12] - 0.2).abs() < 1e-4 && obs0[13].abs() < 1e-4 && (obs0[14] - 0.08).abs() < 1e-4,
        "{obs0:?}"
    );
    for k in 0..2 {
        let truth = episode.goal_q[k] - episode.start_q[k];
        assert!(
            (f64::from(obs0[15 + k]) - truth).abs() < 0.05,
            "joint {k}: {} vs {truth}",
            obs0[15 + k]
        );
    }
    // And the action means the same motion: the IK goal from home is the joint position the
    // simulator's arm reached with that action.
    let (a, q_goal) = ctl.act(&home, &obs0).unwrap();
    assert_eq!(a, [0.5, -0.3, -0.2]);
    for (k, (g, q)) in q_goal.iter().zip(scene.arm_q()).enumerate() {
        assert!((g - q).abs() < 1e-9, "joint {k}: {g} vs {q}");
    }
}

/// The real arm's path: the serial port (the emulator on a pty), the keypoint stream from a
/// Unix socket and from stdin, wall-clock pacing; the stream's end ends the run (exit 0).
/// Writes `lines` to `child`'s stdin, one every 30 ms, until it stops reading; its output.
fn feed_and_wait(mut child: std::process::Child, lines: &[String]) -> Output {
    use std::io::Write;
    let mut stdin = child.stdin.take().unwrap();
    for l in lines {
        if writeln!(stdin, "{l}").is_err() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(30));
    }
    drop(stdin);
    child.wait_with_output().unwrap()
}

#[test]
fn the_arm_path_runs_over_a_pty_with_keypoints_from_a_socket_and_stdin() {
    use origami_hw::emulator::{PtyServer, VirtualBus, lock};
    use origami_hw::protocol::registers as reg;
    use std::io::Write;
    let s = setup("origami");
    let goal = s.goal("0");
    // The goal view itself as the live stream: Δq̂ = 0 every frame.
    let world = DryRunWorld::nominal_ruler(0).unwrap();
    let (gp, gv) = world.goal_view();
    let frames: Vec<String> = (0..30)
        .map(|k| format_frame(0.05 * f64::from(k), gp, gv))
        .collect();
    // An arm at home, as the dry run's world builds it.
    let bus = world.bus();
    let vb: VirtualBus = lock(&bus).clone();
    let shared = std::sync::Arc::new(std::sync::Mutex::new(vb));
    let server = PtyServer::start(shared.clone(), None).unwrap();
    let port = server.path().to_str().unwrap().to_owned();

    // The policy observes where the object is in the base frame, which on the arm's path
    // needs the hand-eye file: here the simulated camera's true pose.
    let cam = world.base_from_camera().inverse();
    let hand_eye_file = s.path("hand_eye.json");
    origami_hw::hand_eye::HandEye {
        camera_from_base: origami_core::estimator::rigid::Pose {
            r: *cam.rotation.to_rotation_matrix().matrix(),
            t: cam.translation.vector,
        },
        rms_m: 0.0,
        max_m: 0.0,
        num_poses: 3,
    }
    .write(&hand_eye_file)
    .unwrap();
    let sock = s.path("kp.sock");
    let listener = std::os::unix::net::UnixListener::bind(&sock).unwrap();
    let lines = frames.clone();
    let feeder = std::thread::spawn(move || {
        // Polled, so that a deploy that exits before connecting fails the test, not hangs it.
        listener.set_nonblocking(true).unwrap();
        let start = std::time::Instant::now();
        let mut conn = loop {
            match listener.accept() {
                Ok((c, _)) => break c,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    assert!(
                        start.elapsed() < std::time::Duration::from_secs(60),
                        "deploy never connected to the keypoint socket"
                    );
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
                Err(e) => panic!("accept: {e}"),
            }
        };
        conn.set_nonblocking(false).unwrap();
        for l in &lines {
            writeln!(conn, "{l}").unwrap();
            std::thread::sleep(std::time::Duration::from_millis(40));
        }
    });
    let log = s.path("socket.jsonl");
    let out = Command::new(env!("CARGO_BIN_EXE_deploy"))
        .args([
            "--port",
            &port,
            "--goal",
            goal.to_str().unwrap(),
            // The emulated servos start unconfigured.
            "--configure",
            "--keypoints-socket",
        ])
        .arg(&sock)
        .arg("--calibration")
        .arg(&s.cal)
        .arg("--model")
        .arg(&s.model)
        .arg("--policy")
        .arg(&s.policy)
        .arg("--hand-eye")
        .arg(&hand_eye_file)
        .arg("--log")
        .arg(&log)
        .output()
        .unwrap();
    feeder.join().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("keypoint stream ended"),
        "{}",
        stderr(&out)
    );
    let lines = read_log(&log);
    let steps: Vec<&Value> = lines.iter().filter(|l| l.get("step").is_some()).collect();
    let dropped: u64 = steps
        .iter()
        .map(|l| l["dropped_frames"].as_u64().unwrap())
        .sum();
    assert_eq!(
        steps.len() as u64 + dropped,
        30,
        "every frame used or counted as dropped"
    );
    for st in &steps {
        // The goal view as the frame: the estimate equals its goal.
        let dq = &st["obs"].as_array().unwrap()[15..17];
        assert!(
            dq.iter().all(|v| v.as_f64().unwrap().abs() < 1e-6),
            "{dq:?}"
        );
    }
    // What the log says went out is what the servos hold as their goals.
    let last = steps.last().unwrap()["goal_counts"]
        .as_array()
        .unwrap()
        .clone();
    let b = lock(&shared);
    for (k, j) in JOINTS.iter().enumerate() {
        let g = b.servo(j.motor_id).unwrap().get(&reg::GOAL_POSITION);
        // The end of the run holds the present position; it is within the last step's motion.
        assert!(
            (i64::from(g) - last[k].as_i64().unwrap()).abs() < 40,
            "{}: {g} vs {}",
            j.name,
            last[k]
        );
    }
    drop(b);

    // deploy on the pty with `cal`, `steps` policy steps, logging to `log`; stdin and stderr
    // piped.
    let real = |cal: &Path, steps: &str, log: &Path| {
        Command::new(env!("CARGO_BIN_EXE_deploy"))
            .args([
                "--port",
                &port,
                "--goal",
                goal.to_str().unwrap(),
                "--steps",
                steps,
            ])
            .arg("--calibration")
            .arg(cal)
            .arg("--model")
            .arg(&s.model)
            .arg("--policy")
            .arg(&s.policy)
            .arg("--hand-eye")
            .arg(&hand_eye_file)
            .arg("--log")
            .arg(log)
            .stdin(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    // stdin: the same frames piped in.
    let log = s.path("stdin.jsonl");
    let child = real(&s.cal, "5", &log);
    // The arm first goes back home from where the last run left it (one frame per step), then
    // takes 5 policy steps; the pipe breaks when it exits. The tracker's clock runs on (a t
    // that goes back is a stale frame).
    let more: Vec<String> = (0..400)
        .map(|k| format_frame(0.05 * f64::from(k), gp, gv))
        .collect();
    let out = feed_and_wait(child, &more);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        read_log(&log)
            .iter()
            .filter(|l| l.get("step").is_some())
            .count(),
        5
    );

    // That run found the arm configured and holding (torque on), and wrote no setting. A
    // calibration file of another arm is refused, naming the register, and the arm keeps
    // holding: nothing turned its torque off.
    let mut other: Value = serde_json::from_str(&std::fs::read_to_string(&s.cal).unwrap()).unwrap();
    let first = other.as_object().unwrap().keys().next().unwrap().clone();
    let off = other[&first]["homing_offset"].as_i64().unwrap();
    other[&first]["homing_offset"] = (off + if off > 0 { -5 } else { 5 }).into();
    let other_cal = s.path("other_arm.json");
    std::fs::write(&other_cal, other.to_string()).unwrap();
    // A deploy refused with exit 2 and a message naming `needles`, the arm left holding.
    let refused = |cal: &Path, log: &str, needles: &[&str]| {
        let out = real(cal, "3", &s.path(log)).wait_with_output().unwrap();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(needles.iter().all(|n| err.contains(n)), "{err}");
        let b = lock(&shared);
        for j in JOINTS.iter() {
            let on = b.servo(j.motor_id).unwrap().get(&reg::TORQUE_ENABLE);
            assert_eq!(on, 1, "{}: torque turned off by a refused deploy", j.name);
        }
    };
    refused(&other_cal, "other.jsonl", &["Homing_Offset", "--configure"]);

    // A setting of this arm changed while it holds (torque on): refused without --configure,
    // which would have to switch the torque off, and the arm keeps holding.
    lock(&shared)
        .servo_mut(2)
        .unwrap()
        .set(&reg::P_COEFFICIENT, 32);
    refused(
        &s.cal,
        "p_changed.jsonl",
        &["P_Coefficient", "torque is on"],
    );

    // After a power cycle (torque off, RAM settings back to the factory's, EEPROM kept) the
    // changed setting is written without --configure, and the run goes on.
    {
        let mut b = lock(&shared);
        for j in JOINTS.iter() {
            b.servo_mut(j.motor_id).unwrap().power_cycle();
        }
    }
    let child = real(&s.cal, "3", &s.path("power_cycled.jsonl"));
    let out = feed_and_wait(child, &more);
    assert!(out.status.success(), "{}", stderr(&out));
    let b = lock(&shared);
    assert_eq!(b.servo(2).unwrap().get(&reg::P_COEFFICIENT), 16);
    assert_eq!(b.servo(2).unwrap().get(&reg::ACCELERATION), 254);
    drop(b);

    // A port with no arm behind it: exit 1 (not bad input), one line, naming the port.
    let out = s.deploy_real(&[
        "--port",
        "/nonexistent/ttyACM9",
        "--goal",
        goal.to_str().unwrap(),
        "--hand-eye",
        hand_eye_file.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("/nonexistent/ttyACM9"),
        "{}",
        stderr(&out)
    );
}

/// The policy that never moves the tool (or, with `nan`, gives a non-finite action).
struct Constant(Vec<f32>);

impl Policy for Constant {
    fn act(&mut self, _obs: &[f32]) -> Result<Vec<f32>, DeployError> {
        Ok(self.0.clone())
    }
}

/// Runs the deploy loop in process on `world`'s emulated bus with keypoints from `feed`
/// (the world itself, or a wrapper around it), the goal q̂ = 0 and `policy`: the outcome,
/// the log's lines and each servo's Torque_Enable at the end.
fn run_in_process<F: KeypointFeed>(
    world_bus: origami_hw::emulator::SharedBus,
    feed: &mut F,
    policy: Box<dyn Policy>,
    cfg: &LoopConfig,
) -> (Result<Outcome, DeployError>, Vec<Value>, Vec<bool>) {
    let m = model_for(&EnvConfig::new(Task::Ruler), DEMO_SEED).unwrap();
    let iface = task_interface(Task::Ruler);
    let mut ctl = Controller::new(
        &m.model,
        Goal::Q(&[0.0, 0.0]),
        ObjectParts::default(),
        &iface,
        policy,
    )
    .unwrap();
    let mut transport = MemoryTransport::new(world_bus.clone());
    transport.step_s = 0.0;
    let args = dry_run_args();
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("log.jsonl");
    let mut log = StepLog::create(&log_path).unwrap();
    let clock = BusClock(world_bus.clone());
    let out = run_on(
        transport,
        Box::new(BusClock(world_bus.clone())),
        &clock,
        feed,
        &mut ctl,
        &mut log,
        cfg,
        &ArmCalibration::nominal(),
        safety_config(&iface, &args),
        true,
    );
    drop(log);
    let b = origami_hw::emulator::lock(&world_bus);
    let torque = JOINTS
        .iter()
        .map(|j| {
            b.servo(j.motor_id)
                .unwrap()
                .get(&origami_hw::protocol::registers::TORQUE_ENABLE)
                == 1
        })
        .collect();
    (out, read_log(&log_path), torque)
}

fn unpaced(steps: u64) -> LoopConfig {
    LoopConfig {
        steps: Some(steps),
        pace: false,
        ..LoopConfig::default()
    }
}

#[test]
fn an_error_of_the_loop_holds_the_arm_with_torque_on() {
    let mut world = DryRunWorld::nominal_ruler(0).unwrap();
    let bus = world.bus();
    let nan = Box::new(Constant(vec![f32::NAN, 0.0, 0.0]));
    let (out, lines, torque) = run_in_process(bus, &mut world, nan, &unpaced(20));
    let e = out.unwrap_err();
    assert!(!e.bad_input && e.msg.contains("non-finite action"), "{e}");
    let stop = lines.iter().find(|l| l["event"] == "stop").unwrap();
    assert_eq!(stop["safe_state"], "hold");
    // The SO-101 has no brakes: the software's error must not drop it.
    assert_eq!(torque, vec![true; NUM_JOINTS]);
}

/// The servos at `ids` settle `droop` counts short of every goal, as position servos under
/// gravity do.
fn sag(bus: &origami_hw::emulator::SharedBus, ids: &[u8], droop: f64) {
    let mut b = origami_hw::emulator::lock(bus);
    for &id in ids {
        b.servo_mut(id).unwrap().surroundings.droop_steps = droop;
    }
}

#[test]
fn a_sagging_arm_holds_its_pose_under_a_zero_action() {
    let mut world = DryRunWorld::nominal_ruler(0).unwrap();
    let bus = world.bus();
    // Shoulder and elbow 40 counts (0.061 rad) short: more than the goal's home tolerance,
    // less than the measured position's.
    sag(&bus, &[2, 3], -40.0);
    {
        // The gripper (which does not move the tool) starts 60 counts open, so the run begins
        // with an approach to home.
        let mut b = origami_hw::emulator::lock(&bus);
        let s = b.servo_mut(6).unwrap();
        let e = s.encoder();
        s.place_encoder(e + 60.0);
    }
    let still = Box::new(Constant(vec![0.0; 3]));
    let (out, lines, torque) = run_in_process(bus, &mut world, still, &unpaced(60));
    let out = out.unwrap();
    assert_eq!(out.steps, 60);
    assert!(
        (1..10).contains(&out.home_steps),
        "{} approach steps",
        out.home_steps
    );
    assert_eq!(torque, vec![true; NUM_JOINTS]);
    let home = origami_sim::env::home_q();
    let count = std::f64::consts::TAU / 4096.0;
    let steps: Vec<&Value> = lines.iter().filter(|l| l.get("step").is_some()).collect();
    assert_eq!(steps.len(), 60);
    for st in &steps {
        // The IK starts from the last goal, so a zero action keeps the goal at home...
        let goal = floats(&st["goal_rad"]);
        let q = floats(&st["q"]);
        for k in 0..NUM_JOINTS {
            assert!(
                (goal[k] - home[k]).abs() < 1e-3,
                "step {}: {} goal {} rad, home {}",
                st["step"],
                JOINTS[k].name,
                goal[k],
                home[k]
            );
            // ... and the arm stays where its droop leaves it, instead of sinking a droop
            // further every step.
            assert!(
                (q[k] - home[k]).abs() < 41.0 * count,
                "step {}: {} at {} rad, home {}",
                st["step"],
                JOINTS[k].name,
                q[k],
                home[k]
            );
        }
    }
}

#[test]
fn a_joint_that_cannot_reach_its_goal_stops_the_run_holding() {
    let mut world = DryRunWorld::nominal_ruler(0).unwrap();
    let bus = world.bus();
    // The elbow 250 counts (0.38 rad) short: past the 0.3 rad bound on the distance from the
    // goal.
    sag(&bus, &[3], -250.0);
    let still = Box::new(Constant(vec![0.0; 3]));
    let (out, lines, torque) = run_in_process(bus, &mut world, still, &unpaced(60));
    let e = out.unwrap_err();
    assert!(!e.bad_input, "{e}");
    assert!(
        e.msg.contains("elbow_flex is 0.38") && e.msg.contains("rad from its goal"),
        "{e}"
    );
    let stop = lines.iter().find(|l| l["event"] == "stop").unwrap();
    assert_eq!(stop["safe_state"], "hold");
    assert_eq!(torque, vec![true; NUM_JOINTS]);
    // It was reported at each frame before the run stopped, about 0.5 s of them.
    let reported = lines
        .iter()
        .filter(|l| {
            l["faults"].as_array().is_some_and(|f| {
                f.iter()
                    .any(|x| x.as_str().unwrap().contains("from its goal"))
            })
        })
        .count();
    assert!(
        (9..=12).contains(&reported),
        "{reported} frames reported it"
    );
}

/// The dry run's keypoints, with the elbow made to settle `droop` steps off its goal from
/// frame `from` on: an arm that is blocked (or gives way) in the middle of a run.
struct BlockedFrom {
    world: DryRunWorld,
    bus: origami_hw::emulator::SharedBus,
    from: u64,
    frames: u64,
    droop: f64,
}

impl KeypointFeed for BlockedFrom {
    fn next(&mut self, wait: std::time::Duration) -> Result<FeedItem, String> {
        if self.frames == self.from {
            sag(&self.bus, &[3], self.droop);
        }
        self.frames += 1;
        self.world.next(wait)
    }
}

#[test]
fn a_blocked_joint_keeps_its_goal_instead_of_winding_up() {
    let world = DryRunWorld::nominal_ruler(0).unwrap();
    let bus = world.bus();
    let mut feed = BlockedFrom {
        world,
        bus: bus.clone(),
        from: 20,
        frames: 0,
        droop: -250.0,
    };
    // The policy pushes the tool along +x every step, so every goal differs from the last
    // until the elbow falls 0.38 rad behind its goal.
    let push = Box::new(Constant(vec![1.0, 0.0, 0.0]));
    let (out, lines, torque) = run_in_process(bus, &mut feed, push, &unpaced(200));
    let e = out.unwrap_err();
    assert!(
        e.msg.contains("elbow_flex") && e.msg.contains("rad from its goal"),
        "{e}"
    );
    assert_eq!(torque, vec![true; NUM_JOINTS]);
    let steps: Vec<&Value> = lines.iter().filter(|l| l.get("step").is_some()).collect();
    let far = |l: &Value| {
        l["faults"].as_array().is_some_and(|f| {
            f.iter()
                .any(|x| x.as_str().unwrap().contains("from its goal"))
        })
    };
    let first = steps
        .iter()
        .position(|l| far(l))
        .expect("the block is reported");
    assert!(
        first > 5,
        "the push moved the goal before the block ({first} steps)"
    );
    // Before the block the goal moved with the push; from its report on, it is held.
    let goal = |i: usize| floats(&steps[i]["goal_rad"]);
    assert_ne!(goal(first - 2), goal(first - 1));
    let held = goal(first - 1);
    for (i, l) in steps.iter().enumerate().skip(first) {
        assert!(far(l), "step {i} is still reported");
        assert_eq!(goal(i), held, "step {i}: the goal moved on");
    }
}

/// The dry run's keypoints with the tracker's clock stopped from frame `from` on: the same `t`
/// on every later line, the points still moving.
struct FrozenClock {
    world: DryRunWorld,
    from: u64,
    frames: u64,
    frozen_t: f64,
}

impl KeypointFeed for FrozenClock {
    fn next(&mut self, wait: std::time::Duration) -> Result<FeedItem, String> {
        let item = self.world.next(wait)?;
        let FeedItem::Line { text, dropped } = item else {
            return Ok(item);
        };
        let mut v: Value = serde_json::from_str(&text).unwrap();
        if self.frames == self.from {
            self.frozen_t = v["t"].as_f64().unwrap();
        }
        if self.frames >= self.from {
            v["t"] = Value::from(self.frozen_t);
        }
        self.frames += 1;
        Ok(FeedItem::Line {
            text: v.to_string(),
            dropped,
        })
    }
}

#[test]
fn a_tracker_whose_clock_stands_still_is_stale_then_frozen() {
    let world = DryRunWorld::nominal_ruler(0).unwrap();
    let bus = world.bus();
    let mut feed = FrozenClock {
        world,
        from: 5,
        frames: 0,
        frozen_t: 0.0,
    };
    // The default limit of 10 unusable frames in a row: stale frames do not count toward it
    // (it would end the run as bad input after 0.55 s); the frame clock does.
    let cfg = unpaced(60);
    let still = Box::new(Constant(vec![0.0; 3]));
    let (out, lines, torque) = run_in_process(bus, &mut feed, still, &cfg);
    // Every frame after frame 5 repeats its t (0.25 s): each is skipped as stale, and t
    // standing still for the frame timeout (1 s, 20 frames at 20 Hz) ends the run as a
    // failure, not bad input, the arm held; frames 0 to 5 were used.
    let e = out.unwrap_err();
    assert!(!e.bad_input, "{e}");
    assert!(e.msg.contains("the tracker is frozen"), "{e}");
    let skipped: Vec<_> = lines
        .iter()
        .filter(|l| l.get("skipped").is_some())
        .collect();
    assert!(
        (19..=21).contains(&skipped.len()),
        "{} frames skipped",
        skipped.len()
    );
    assert!(
        skipped[0]["skipped"]
            .as_str()
            .unwrap()
            .contains("stale frame: t = 0.25 s repeats")
    );
    assert_eq!(lines.iter().filter(|l| l.get("obs").is_some()).count(), 6);
    assert_eq!(torque, vec![true; NUM_JOINTS]);
}

/// Deploy's command line for a dry run with placeholder files: what the loop tests need of it
/// (its defaults), nothing being read.
fn dry_run_args() -> experiments::deploy::Args {
    <experiments::deploy::Args as clap::Parser>::parse_from([
        "deploy",
        "--dry-run",
        "--calibration",
        "c",
        "--model",
        "m",
        "--policy",
        "p",
        "--goal-q",
        "0,0",
    ])
}

/// Checks a dry run's log: its stop line's safe state and, at its end, every servo's torque.
fn assert_stopped(lines: &[Value], safe_state: &str, torque_on: bool) {
    let stop = lines.iter().find(|l| l["event"] == "stop").unwrap();
    assert_eq!(stop["safe_state"], safe_state, "{stop}");
    let end = lines.iter().find(|l| l["event"] == "dry_run_end").unwrap();
    assert_eq!(
        end["torque_enable"],
        Value::from(vec![torque_on; 6]),
        "{end}"
    );
}

/// The safety layer's step bound is a joint speed: 0.15 rad a step at 20 Hz (3 rad/s), a tenth
/// of that at 200 Hz, and no larger step at a slower rate.
#[test]
fn the_step_bound_follows_the_control_rate() {
    let iface = task_interface(Task::Ruler);
    let mut args = dry_run_args();
    for (rate_hz, step_rad) in [(20.0, 0.15), (200.0, 0.015), (5.0, 0.15)] {
        args.rate_hz = rate_hz;
        let s = safety_config(&iface, &args);
        assert!(
            (s.max_step_rad - step_rad).abs() < 1e-12,
            "{rate_hz} Hz: {}",
            s.max_step_rad
        );
    }
}
