//! `deploy`: a trained ORIGAMI policy on the SO-101 (FORMATS.md §6).
//!
//! - [`feed`]: the live keypoint stream (stdin, a Unix socket, or the dry run's simulator) and
//!   its one parser.
//! - [`control`]: the loop that runs on the arm (observation, policy, IK, safety, log).
//! - [`dry_run`]: the simulated world a dry run closes the loop through.
//! - [`log`]: the JSON-lines step log.

pub mod control;
pub mod dry_run;
pub mod feed;
pub mod log;

use clap::Parser;
use control::{Controller, Goal, LoopConfig, ObjectParts, SacPolicy, TaskInterface, run_loop};
use dry_run::{BusClock, DryRunWorld, Injection};
use feed::{KeypointFeed, ReaderFeed};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};
use origami_core::arm::ArmCalibration;
use origami_core::model::KinematicModel;
use origami_core::{OrigamiError, Tracks};
use origami_hw::arm::So101Arm;
use origami_hw::emulator::MemoryTransport;
use origami_hw::hand_eye::HandEye;
use origami_hw::safety::{Clock, MonotonicClock, SafeArm, SafetyConfig, StopAction, WorkspaceBox};
use origami_hw::{Bus, BusConfig, DEFAULT_BAUD, HwError, SerialTransport, Transport};
use origami_sim::perception::observe::CACHE_FORMAT;
use origami_sim::perception::{Keypoint, PerceptionModel, model_for};
use origami_sim::{EnvConfig, Task};
use serde_json::json;
use std::path::{Path, PathBuf};

/// An error of `deploy`: bad input (exit 2) or another failure (exit 1).
#[derive(Debug, Clone, PartialEq)]
pub struct DeployError {
    /// True for bad input.
    pub bad_input: bool,
    /// One line naming the file, key or device and the problem.
    pub msg: String,
}

impl DeployError {
    /// A bad-input error.
    pub fn bad(msg: impl Into<String>) -> Self {
        Self {
            bad_input: true,
            msg: msg.into(),
        }
    }

    /// Any other failure.
    pub fn other(msg: impl Into<String>) -> Self {
        Self {
            bad_input: false,
            msg: msg.into(),
        }
    }

    /// The exit status: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        if self.bad_input { 2 } else { 1 }
    }
}

impl std::fmt::Display for DeployError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.msg)
    }
}

impl From<OrigamiError> for DeployError {
    fn from(e: OrigamiError) -> Self {
        Self {
            bad_input: e.is_bad_input(),
            msg: e.to_string(),
        }
    }
}

impl From<HwError> for DeployError {
    fn from(e: HwError) -> Self {
        Self {
            bad_input: e.is_bad_input(),
            msg: e.to_string(),
        }
    }
}

/// What the arm does when it stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StopArg {
    /// Torque on, goal = present position.
    Hold,
    /// Torque off (the arm goes limp).
    TorqueOff,
}

impl From<StopArg> for StopAction {
    fn from(s: StopArg) -> Self {
        match s {
            StopArg::Hold => StopAction::Hold,
            StopArg::TorqueOff => StopAction::TorqueOff,
        }
    }
}

/// Command-line arguments of `deploy`.
#[derive(Parser, Debug, Clone)]
#[command(
    name = "deploy",
    about = "Run a trained ORIGAMI policy on the SO-101 (or a dry run in simulation)"
)]
pub struct Args {
    /// Serial port of the arm's bus (not opened in a dry run, whose bus is in memory).
    #[arg(long, required_unless_present = "dry_run")]
    pub port: Option<String>,
    /// LeRobot calibration JSON of the arm.
    #[arg(long)]
    pub calibration: PathBuf,
    /// The discovered model (origami-model/1, or an origami-sim perception cache file).
    #[arg(long)]
    pub model: PathBuf,
    /// SAC checkpoint (or run directory) trained with `--obs origami`.
    #[arg(long)]
    pub policy: PathBuf,
    /// Goal view: keypoint tracks (.npz) of the goal configuration, one or more frames.
    #[arg(long, required_unless_present_any = ["goal_q", "write_goal"], conflicts_with = "goal_q")]
    pub goal: Option<PathBuf>,
    /// Goal joint values instead of a goal view, one per model joint (comma-separated).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub goal_q: Option<Vec<f64>>,
    /// Hand-eye calibration (origami-hand-eye/1); needed when the policy observes the root pose.
    #[arg(long)]
    pub hand_eye: Option<PathBuf>,
    /// Read the keypoint stream from this Unix socket (the tracker listens) instead of stdin.
    #[arg(long)]
    pub keypoints_socket: Option<PathBuf>,
    /// Close the loop in simulation: emulated servos, simulated arm, object, camera, tracker.
    #[arg(long)]
    pub dry_run: bool,
    /// Write the calibration file and LeRobot's settings into the servos where they differ
    /// (the torque goes off first: support the arm). Without it deploy writes no setting to
    /// an arm whose calibration registers differ from the file (another arm's file?) or whose
    /// torque is on; it refuses, naming the difference.
    #[arg(long)]
    pub configure: bool,
    /// Step log, JSON lines (default `deploy-<unix seconds>.jsonl`).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Control rate, Hz (a dry run steps its simulator at 20).
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    /// Policy steps before stopping (default: until the keypoint stream ends).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Baud rate of the bus.
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
    /// Safe state after a servo or bus fault (fault bits, overheat, voltage, a servo or the
    /// port lost). Hold by default: torque-off drops the arm (no brakes); a silent servo keeps
    /// its last goal, and each servo's overload protection cuts its own torque.
    #[arg(long, value_enum, default_value_t = StopArg::Hold)]
    pub on_fault: StopArg,
    /// Safe state after an error of the loop with the servos well (a bad or stale keypoint
    /// stream, the policy, the IK, home not reached, a joint far from its goal). The SO-101 has
    /// no brakes: torque-off drops the arm.
    #[arg(long, value_enum, default_value_t = StopArg::Hold)]
    pub on_loop_error: StopArg,
    /// Safe state after Ctrl-C (and at the end of a run).
    #[arg(long, value_enum, default_value_t = StopArg::Hold)]
    pub on_interrupt: StopArg,
    /// Give up when no keypoint frame came for this long, s.
    #[arg(long, default_value_t = 1.0)]
    pub frame_timeout_s: f64,
    /// Dry run: seed of the simulated episode (object start and goal).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Dry run: write the simulated episode's goal view as tracks (.npz) and exit.
    #[arg(long)]
    pub write_goal: Option<PathBuf>,
    /// Dry run: inject a fault at a frame, KIND@FRAME (silent:ID, hot:ID, vanish, nan, short, sigint).
    #[arg(long)]
    pub inject: Vec<String>,
    /// Dry run: pace the loop in wall-clock time as on the arm (default: as fast as it runs).
    #[arg(long)]
    pub realtime: bool,
}

/// A checked model with the simulator's keypoints when the file carries them.
struct LoadedModel {
    model: KinematicModel,
    keypoints: Option<Vec<Keypoint>>,
    /// The task a perception model was recorded on (a plain model names none).
    task: Option<String>,
}

fn load_model(path: &Path) -> Result<LoadedModel, DeployError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| DeployError::bad(format!("{}: cannot read the model: {e}", path.display())))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| DeployError::bad(format!("{}: not JSON: {e}", path.display())))?;
    if v.get("format").and_then(|f| f.as_str()) == Some(CACHE_FORMAT) {
        let m: PerceptionModel = serde_json::from_value(v)
            .map_err(|e| DeployError::bad(format!("{}: {e}", path.display())))?;
        m.model
            .validate()
            .map_err(|e| DeployError::bad(format!("{}: key \"model\": {e}", path.display())))?;
        return Ok(LoadedModel {
            model: m.model,
            keypoints: Some(m.keypoints),
            task: Some(m.task),
        });
    }
    Ok(LoadedModel {
        model: KinematicModel::load(path)?,
        keypoints: None,
        task: None,
    })
}

/// The goal view of `tracks`: per keypoint the median of its visible positions over the frames
/// (one frame: that frame), visible where any frame saw it.
pub fn goal_view(tracks: &Tracks) -> (Vec<[f64; 3]>, Vec<bool>) {
    let n = tracks.num_points();
    let mut points = vec![[f64::NAN; 3]; n];
    let mut visible = vec![false; n];
    for i in 0..n {
        let seen: Vec<[f64; 3]> = (0..tracks.num_frames())
            .filter(|&t| tracks.is_visible(t, i))
            .map(|t| tracks.point(t, i))
            .collect();
        if seen.is_empty() {
            continue;
        }
        for (c, p) in points[i].iter_mut().enumerate() {
            let mut v: Vec<f64> = seen.iter().map(|s| s[c]).collect();
            v.sort_by(f64::total_cmp);
            let m = v.len() / 2;
            *p = if v.len() % 2 == 1 {
                v[m]
            } else {
                0.5 * (v[m - 1] + v[m])
            };
        }
        visible[i] = true;
    }
    (points, visible)
}

fn isometry_of(he: &HandEye) -> Isometry3<f64> {
    let inv = he.camera_from_base.inverse();
    Isometry3::from_parts(
        Translation3::from(inv.t),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(inv.r)),
    )
}

/// The task interface the policy was trained with (origami-sim's defaults for its task).
pub fn task_interface(task: Task) -> TaskInterface {
    let cfg = EnvConfig::new(task);
    TaskInterface {
        tool: cfg.tool_control(),
        ik_iterations: cfg.ik_iterations,
        q_limits: task.object().q_limits(),
        home: origami_sim::env::home_q(),
    }
}

/// The safety settings of a deploy: the policy's workspace box with 2 cm to spare (its floor
/// 2 mm under the lowest tool height it was trained with), LeRobot-like defaults otherwise.
pub fn safety_config(task: &TaskInterface, args: &Args) -> SafetyConfig {
    let w = task.tool.workspace_m;
    let step = SafetyConfig::default().max_step_rad;
    SafetyConfig {
        // A bound on joint speed, not only on each command: the default step at 20 Hz
        // (3 rad/s), smaller at higher rates, never larger at lower ones.
        max_step_rad: step.min(MAX_JOINT_SPEED_RAD_S / args.rate_hz),
        workspace: WorkspaceBox {
            min_m: [
                w[0][0] - 0.02,
                w[0][1] - 0.02,
                task.tool.tool_z_min_m - 0.002,
            ],
            max_m: [w[1][0] + 0.02, w[1][1] + 0.02, w[1][2] + 0.02],
        },
        on_fault: args.on_fault.into(),
        on_interrupt: args.on_interrupt.into(),
        ..SafetyConfig::default()
    }
}

/// Fastest a goal moves a joint on the arm, rad/s: the safety layer's default step (0.15 rad)
/// per period at the default 20 Hz.
pub const MAX_JOINT_SPEED_RAD_S: f64 = 3.0;

/// Everything read and checked before the arm is touched.
struct Inputs {
    calibration: ArmCalibration,
    model: LoadedModel,
    policy: origami_rl::Sac,
    task: Task,
    root_pose: bool,
    object_pose: bool,
    /// Where the policy was trained to find the object's root (the dry run's episodes).
    placement: origami_sim::PlacementKind,
    goal_tracks: Option<Tracks>,
    hand_eye: Option<HandEye>,
    injections: Vec<(Injection, u64)>,
}

fn read_inputs(args: &Args) -> Result<Inputs, DeployError> {
    if !(args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= 200.0) {
        return Err(DeployError::bad(format!(
            "--rate-hz {}: expected 0 < rate <= 200",
            args.rate_hz
        )));
    }
    if args.dry_run && (args.rate_hz - 1.0 / origami_sim::CONTROL_DT_S).abs() > 1e-9 {
        return Err(DeployError::bad(format!(
            "--rate-hz {}: a dry run steps the simulator at its control rate, {} Hz",
            args.rate_hz,
            1.0 / origami_sim::CONTROL_DT_S
        )));
    }
    if !(args.frame_timeout_s.is_finite() && args.frame_timeout_s > 0.0) {
        return Err(DeployError::bad(format!(
            "--frame-timeout-s {}: expected > 0",
            args.frame_timeout_s
        )));
    }
    if !args.dry_run {
        for (flag, used) in [
            ("--inject", !args.inject.is_empty()),
            ("--write-goal", args.write_goal.is_some()),
            ("--realtime", args.realtime),
        ] {
            if used {
                return Err(DeployError::bad(format!(
                    "{flag} is for dry runs only (add --dry-run)"
                )));
            }
        }
    }
    let injections = args
        .inject
        .iter()
        .map(|s| Injection::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    let calibration = ArmCalibration::read(&args.calibration)?;
    let model = load_model(&args.model)?;
    let (policy, meta) = origami_rl::load_policy(&args.policy)?;
    let field = |k: &str| {
        meta.extra.get(k).and_then(|v| v.as_str()).ok_or_else(|| {
            DeployError::bad(format!(
                "{}: the checkpoint does not name its {k} (key \"extra.{k}\")",
                args.policy.display()
            ))
        })
    };
    let obs = field("obs")?;
    if obs != "origami" {
        return Err(DeployError::bad(format!(
            "{}: key \"extra.obs\": the policy observes {obs}; deploy feeds origami observations",
            args.policy.display()
        )));
    }
    let task = Task::parse(field("task")?).map_err(|e| {
        DeployError::bad(format!(
            "{}: key \"extra.task\": {e}",
            args.policy.display()
        ))
    })?;
    if let Some(t) = model.task.as_deref().filter(|&t| t != task.name()) {
        return Err(DeployError::bad(format!(
            "{}: key \"task\": the model was recorded on {t}, the policy trained on {}",
            args.model.display(),
            task.name()
        )));
    }
    let j = model.model.joints.len();
    let base = origami_core::env::so101::ARM_OBS_LEN + j;
    // The optional parts have different widths (3, and 4 + j), so the width names them.
    let with = |root, pose| {
        origami_core::env::so101::ARM_OBS_LEN
            + origami_core::env::so101::object_part_len(j, root, pose)
    };
    if crate::train_cli::extra_flag(meta.extra.get("link_obs"), &args.policy, "link_obs")? {
        return Err(DeployError::bad(format!(
            "{}: key \"extra.link_obs\": the policy observes every link relative to the fingertip (--link-obs), which deploy does not compute yet",
            args.policy.display()
        )));
    }
    let Some((root_pose, object_pose)) =
        [(false, false), (true, false), (false, true), (true, true)]
            .into_iter()
            .find(|&(r, p)| with(r, p) == meta.obs_dim)
    else {
        return Err(DeployError::bad(format!(
            "{}: key \"obs_dim\": the policy takes {} values, a model of {j} joints gives {base} (+3 with the root displacement, +{} with the object pose and q)",
            args.policy.display(),
            meta.obs_dim,
            origami_core::env::so101::OBJECT_POSE_DIM + j
        )));
    };
    if meta.act_dim != 3 {
        return Err(DeployError::bad(format!(
            "{}: key \"act_dim\" is {}, the arm takes 3 (tool dx, dy, dz)",
            args.policy.display(),
            meta.act_dim
        )));
    }
    let goal_tracks = match &args.goal {
        Some(p) => {
            let t = origami_core::npz::read_tracks(p)?;
            if t.num_points() != model.model.num_keypoints {
                return Err(DeployError::bad(format!(
                    "{}: key \"points\": {} keypoints, the model has {}",
                    p.display(),
                    t.num_points(),
                    model.model.num_keypoints
                )));
            }
            Some(t)
        }
        None => None,
    };
    if let Some(q) = &args.goal_q {
        if q.len() != j {
            return Err(DeployError::bad(format!(
                "--goal-q has {} values, the model has {j} joints",
                q.len()
            )));
        }
        // A goal far outside what the demonstration showed the joint doing is a typo (or
        // degrees for radians), not a configuration the policy can reach.
        for (k, (&v, joint)) in q.iter().zip(&model.model.joints).enumerate() {
            let [lo, hi] = joint.q_range;
            // A floor on the slack: a joint barely moved in the demonstration still takes a
            // goal near its range.
            let slack = (hi - lo).max(0.1);
            if !(v.is_finite() && v >= lo - slack && v <= hi + slack) {
                let v = if v.abs() < 1e6 {
                    v.to_string()
                } else {
                    format!("{v:e}")
                };
                return Err(DeployError::bad(format!(
                    "--goal-q: joint {k}'s goal {v} lies far outside the range {lo:.4}..{hi:.4} the demonstration showed (at most its width, or 0.1, beyond it)"
                )));
            }
        }
    }
    let hand_eye = args.hand_eye.as_deref().map(HandEye::read).transpose()?;
    if (root_pose || object_pose) && hand_eye.is_none() && !args.dry_run {
        return Err(DeployError::bad(
            "--hand-eye is needed: the policy observes the object's pose in the arm's base frame",
        ));
    }
    if let Some(s) = &args.keypoints_socket
        && !s.exists()
    {
        return Err(DeployError::bad(format!(
            "{}: no such socket (is the tracker running?)",
            s.display()
        )));
    }
    let placement = crate::tasks::saved_placement(&meta.extra, &args.policy)?;
    if placement == origami_sim::PlacementKind::Fixed && !args.dry_run {
        let [x, y, yaw] = origami_sim::env::task::fixed_root_pose(task);
        eprintln!(
            "deploy: the policy was trained with the {} always at ({x:.3}, {y:.3}) m, heading {:.0} degrees in the arm's base frame: place it there",
            task.name(),
            yaw.to_degrees()
        );
    }
    Ok(Inputs {
        calibration,
        model,
        policy,
        task,
        root_pose,
        object_pose,
        placement,
        goal_tracks,
        hand_eye,
        injections,
    })
}

/// Runs `deploy` as the command line asks.
pub fn main_with(args: &Args) -> Result<(), DeployError> {
    let inputs = read_inputs(args)?;
    let iface = task_interface(inputs.task);
    let mut world = if args.dry_run {
        let keypoints = match &inputs.model.keypoints {
            Some(k) => k.clone(),
            None => {
                let m = model_for(&EnvConfig::new(inputs.task), crate::tasks::DEMO_SEED)?;
                if m.keypoints.len() != inputs.model.model.num_keypoints {
                    return Err(DeployError::bad(format!(
                        "{}: {} keypoints, but the simulated tracker of {} follows the {} of its own demo's model (give that model, {})",
                        args.model.display(),
                        inputs.model.model.num_keypoints,
                        inputs.task.name(),
                        m.keypoints.len(),
                        origami_sim::perception::cache_dir().display()
                    )));
                }
                m.keypoints.clone()
            }
        };
        Some(DryRunWorld::new(
            inputs.task,
            inputs.placement,
            args.seed,
            &inputs.calibration,
            keypoints,
            inputs.injections.clone(),
        )?)
    } else {
        None
    };
    if let (Some(path), Some(w)) = (&args.write_goal, &world) {
        let (p, v) = w.goal_view();
        let tracks = Tracks::new(1, p.len(), p.to_vec(), v.to_vec())?;
        origami_core::npz::write_tracks(path, &tracks)?;
        eprintln!(
            "deploy: goal view of the {} episode of seed {} written to {}",
            inputs.task.name(),
            args.seed,
            path.display()
        );
        return Ok(());
    }
    let goal_view = inputs.goal_tracks.as_ref().map(goal_view);
    let goal_source = args
        .goal
        .as_ref()
        .map_or_else(String::new, |p| p.display().to_string());
    let goal = match (&goal_view, &args.goal_q) {
        (Some((points, visible)), _) => Goal::View {
            points,
            visible,
            source: &goal_source,
        },
        (None, Some(q)) => Goal::Q(q),
        (None, None) => return Err(DeployError::bad("give --goal GOAL.npz or --goal-q")),
    };
    let base_from_camera = match (&inputs.hand_eye, &world) {
        (Some(he), _) => Some(isometry_of(he)),
        (None, Some(w)) => Some(w.base_from_camera()),
        (None, None) => None,
    };
    let parts = ObjectParts {
        root_pose: inputs.root_pose,
        object_pose: inputs.object_pose,
        base_from_camera,
    };
    let mut ctl = Controller::new(
        &inputs.model.model,
        goal,
        parts,
        &iface,
        Box::new(SacPolicy(inputs.policy)),
    )?;
    let log_path = args.log.clone().unwrap_or_else(|| {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        PathBuf::from(format!("deploy-{secs}.jsonl"))
    });
    let mut log = log::StepLog::create(&log_path)?;
    origami_hw::signal::install()
        .map_err(|e| DeployError::other(format!("installing the SIGINT handler: {e}")))?;
    let cfg = LoopConfig {
        rate_hz: args.rate_hz,
        steps: args.steps,
        pace: !args.dry_run || args.realtime,
        frame_timeout_s: args.frame_timeout_s,
        on_loop_error: args.on_loop_error.into(),
        on_fault: args.on_fault.into(),
        on_interrupt: args.on_interrupt.into(),
        on_end: args.on_interrupt.into(),
        ..LoopConfig::default()
    };
    let safety = safety_config(&iface, args);
    log.write(&json!({
        "event": "start",
        "dry_run": args.dry_run,
        "port": args.port,
        "task": inputs.task.name(),
        "policy": args.policy,
        "model": args.model,
        "obs_dim": ctl.obs_dim(),
        "root_pose": inputs.root_pose,
        "object_pose": inputs.object_pose,
        "goal_q_hat": ctl.delta_q().goal_q(),
        "goal_q_hat_valid": ctl.delta_q().goal_valid(),
        "rate_hz": args.rate_hz,
        "max_step_rad": safety.max_step_rad,
        "workspace_min_m": safety.workspace.min_m,
        "workspace_max_m": safety.workspace.max_m,
        "body_floor_m": safety.body_floor_m,
        "on_fault": format!("{:?}", args.on_fault),
        "on_loop_error": format!("{:?}", args.on_loop_error),
        "on_interrupt": format!("{:?}", args.on_interrupt),
    }))?;
    let result = match &mut world {
        Some(w) => {
            let mut transport = MemoryTransport::new(w.bus());
            // Time moves with the world, one control period per frame.
            transport.step_s = 0.0;
            let clock = BusClock(w.bus());
            let r = run_on(
                transport,
                Box::new(BusClock(w.bus())),
                &clock,
                w,
                &mut ctl,
                &mut log,
                &cfg,
                &inputs.calibration,
                safety,
                // The dry run's emulated servos start unconfigured.
                true,
            );
            log.write(&w.report())?;
            r
        }
        None => {
            let port = args.port.as_deref().unwrap_or_default();
            let transport = SerialTransport::open(port, args.baud);
            let mut feed: Box<dyn KeypointFeed> = match &args.keypoints_socket {
                Some(s) => {
                    let stream = std::os::unix::net::UnixStream::connect(s).map_err(|e| {
                        DeployError::bad(format!("{}: cannot connect: {e}", s.display()))
                    });
                    match stream {
                        Ok(st) => Box::new(ReaderFeed::new(
                            std::io::BufReader::new(st),
                            s.display().to_string(),
                        )),
                        Err(e) => {
                            log_error(&mut log, &e)?;
                            return Err(e);
                        }
                    }
                }
                None => Box::new(ReaderFeed::new(
                    std::io::BufReader::new(std::io::stdin()),
                    "stdin".into(),
                )),
            };
            match transport {
                Ok(t) => {
                    let clock = MonotonicClock::default();
                    run_on(
                        t,
                        Box::new(MonotonicClock::default()),
                        &clock,
                        feed.as_mut(),
                        &mut ctl,
                        &mut log,
                        &cfg,
                        &inputs.calibration,
                        safety,
                        args.configure,
                    )
                }
                Err(e) => Err(e.into()),
            }
        }
    };
    if let Err(e) = &result {
        log_error(&mut log, e)?;
    }
    result.map(|_| ())
}

/// Leaves an arm configured as [`So101Arm::configure`] would, writing only where needed: a
/// configured arm is left as it is (its torque too: a raised arm holding its pose is not
/// dropped); a calibration that differs from the servos', or settings to write while the
/// torque is on, are refused unless `force` (`--configure`).
pub fn configure_arm<T: Transport>(arm: &mut So101Arm<T>, force: bool) -> Result<(), DeployError> {
    let check = arm.check_configuration()?;
    if check.matches() {
        arm.write_ram_settings()?;
        return Ok(());
    }
    if !force {
        if let Some(d) = &check.calibration {
            return Err(DeployError::bad(format!(
                "the arm is not calibrated as the calibration file says ({d}): another arm's file, or this arm recalibrated since? Run calibrate on this arm, or pass --configure to write the file into it (the torque goes off first: support the arm)"
            )));
        }
        if check.torque_on {
            return Err(DeployError::bad(format!(
                "the arm's settings differ from deploy's ({}) and its torque is on: writing them turns the torque off, and a raised arm falls; support the arm and pass --configure",
                check.settings.as_deref().unwrap_or_default()
            )));
        }
    }
    // Asked for with --configure on a holding arm: stdin may be the keypoint stream, so no
    // prompt, but time to take hold of the arm, and Ctrl-C to call it off.
    let wait = std::time::Duration::from_secs(if check.torque_on {
        CONFIGURE_WARNING_S
    } else {
        0
    });
    if check.torque_on {
        eprintln!(
            "deploy: --configure: the torque goes off in {CONFIGURE_WARNING_S} s to write the settings; support the arm (Ctrl-C stops)"
        );
    }
    let until = std::time::Instant::now() + wait;
    loop {
        if origami_hw::signal::stop_requested() {
            return Err(DeployError::from(HwError::SafetyStop(
                "interrupted (SIGINT/SIGTERM) before configuring: nothing written".into(),
            )));
        }
        if std::time::Instant::now() >= until {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    arm.configure()?;
    Ok(())
}

/// Seconds between `--configure`'s warning and the torque going off on a holding arm.
pub const CONFIGURE_WARNING_S: u64 = 3;

fn log_error(log: &mut log::StepLog, e: &DeployError) -> Result<(), DeployError> {
    log.write(&json!({"event": "error", "error": e.msg, "bad_input": e.bad_input}))
}

/// Connects, configures (see [`configure_arm`]), starts the safety layer and runs the loop on
/// one transport.
#[allow(clippy::too_many_arguments)]
pub fn run_on<T: Transport, F: KeypointFeed + ?Sized>(
    transport: T,
    safety_clock: Box<dyn Clock>,
    clock: &dyn Clock,
    feed: &mut F,
    ctl: &mut Controller,
    log: &mut log::StepLog,
    cfg: &LoopConfig,
    calibration: &ArmCalibration,
    safety: SafetyConfig,
    configure: bool,
) -> Result<control::Outcome, DeployError> {
    let bus = Bus::new(transport, BusConfig::default());
    let mut arm = So101Arm::connect(bus, *calibration)?;
    configure_arm(&mut arm, configure)?;
    let mut safe = SafeArm::start(arm, safety, safety_clock)?;
    let out = run_loop(&mut safe, feed, ctl, log, cfg, clock)?;
    eprintln!(
        "deploy: {} ({} policy steps, {} approach steps, {} frames skipped)",
        out.reason, out.steps, out.home_steps, out.skipped_frames
    );
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use origami_core::estimator::rigid::{Pose, axis_angle};

    #[test]
    fn the_hand_eye_file_maps_camera_points_as_its_own_inverse_does() {
        let he = HandEye {
            camera_from_base: Pose {
                r: axis_angle(&Vector3::new(0.3, -1.0, 0.4).normalize(), 2.1),
                t: Vector3::new(0.1, -0.2, 0.7),
            },
            rms_m: 0.0,
            max_m: 0.0,
            num_poses: 3,
        };
        let w = isometry_of(&he);
        let p = [0.05, -0.1, 0.6];
        let want = he.base_from_camera_point(&p);
        let got = w * nalgebra::Point3::from(p);
        for k in 0..3 {
            assert!((got[k] - want[k]).abs() < 1e-12, "{got} vs {want:?}");
        }
    }

    #[test]
    fn the_goal_view_is_the_per_point_median_of_the_visible_frames() {
        let nan = [f64::NAN; 3];
        let points = vec![
            [0.0, 0.0, 1.0],
            nan,
            [0.2, 0.0, 1.0],
            [9.0, 9.0, 9.0],
            [0.1, 0.3, 1.2],
            nan,
        ];
        let visible = vec![true, false, true, false, true, false];
        let tracks = Tracks::new(3, 2, points, visible).unwrap();
        let (p, v) = goal_view(&tracks);
        assert_eq!(v, vec![true, false]);
        assert_eq!(p[0], [0.1, 0.0, 1.0]);
        assert!(p[1][0].is_nan());
    }

    struct Still;

    impl control::Policy for Still {
        fn act(&mut self, _obs: &[f32]) -> Result<Vec<f32>, DeployError> {
            Ok(vec![0.0; 3])
        }
    }

    #[test]
    fn with_the_root_pose_the_observation_ends_with_the_roots_displacement() {
        let m = model_for(&EnvConfig::new(Task::Ruler), crate::tasks::DEMO_SEED).unwrap();
        let world = DryRunWorld::nominal_ruler(0).unwrap();
        let (gp, gv) = world.goal_view();
        let w = world.base_from_camera();
        let iface = task_interface(Task::Ruler);
        let parts = ObjectParts {
            root_pose: true,
            object_pose: true,
            base_from_camera: Some(w),
        };
        let mut ctl = Controller::new(
            &m.model,
            Goal::View {
                points: gp,
                visible: gv,
                source: "the simulated goal view",
            },
            parts,
            &iface,
            Box::new(Still),
        )
        .unwrap();
        assert_eq!(ctl.obs_dim(), 26);
        let at_goal = ctl
            .observation(
                &origami_sim::env::home_q(),
                &[0.0; 6],
                &feed::Frame {
                    t_s: 0.0,
                    points: gp.to_vec(),
                    visible: gv.to_vec(),
                },
            )
            .unwrap();
        // The whole object slid 2 cm along x and -1 cm along y of the base frame: the root's
        // displacement toward its goal is the opposite, with no turn; Δq̂ stays 0.
        let d = Vector3::new(0.02, -0.01, 0.0);
        let moved: Vec<[f64; 3]> = gp
            .iter()
            .map(|p| {
                let q = w.inverse() * (w * nalgebra::Point3::from(*p) + d);
                [q.x, q.y, q.z]
            })
            .collect();
        let frame = feed::Frame {
            t_s: 0.0,
            points: moved,
            visible: gv.to_vec(),
        };
        let home = origami_sim::env::home_q();
        let obs = ctl.observation(&home, &[0.0; 6], &frame).unwrap();
        assert_eq!(obs.len(), 26);
        assert!(obs[15].abs() < 1e-4 && obs[16].abs() < 1e-4, "{obs:?}");
        assert!((obs[17] + 0.02).abs() < 1e-6, "{obs:?}");
        assert!((obs[18] - 0.01).abs() < 1e-6, "{obs:?}");
        assert!(obs[19].abs() < 1e-6, "{obs:?}");
        // Where the object is moved with it, heading unchanged.
        assert!((obs[20] - at_goal[20] - 0.02).abs() < 1e-5, "{obs:?}");
        assert!((obs[21] - at_goal[21] + 0.01).abs() < 1e-5, "{obs:?}");
        assert!((obs[22] - at_goal[22]).abs() < 1e-5 && (obs[23] - at_goal[23]).abs() < 1e-5);
        // A rigid slide leaves q̂ where it was.
        assert!((obs[24] - at_goal[24]).abs() < 1e-4 && (obs[25] - at_goal[25]).abs() < 1e-4);
        // A goal given as joint values has no root keypoints to aim at.
        let e = Controller::new(
            &m.model,
            Goal::Q(&[0.0, 0.0]),
            parts,
            &iface,
            Box::new(Still),
        );
        assert!(e.is_err_and(|e| e.bad_input && e.msg.contains("--goal-q")));
        // Without the camera's pose there is no object pose in the base frame.
        let blind = ObjectParts {
            base_from_camera: None,
            ..parts
        };
        let e = Controller::new(
            &m.model,
            Goal::View {
                points: gp,
                visible: gv,
                source: "the simulated goal view",
            },
            blind,
            &iface,
            Box::new(Still),
        );
        assert!(e.is_err_and(|e| e.bad_input && e.msg.contains("--hand-eye")));
    }
}
