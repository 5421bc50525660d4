//! The deploy loop: the code that drives the real arm, and the same code in a dry run. It is
//! generic over the keypoint source ([`KeypointFeed`]) and the bus ([`Transport`]); the
//! observation and the end-effector control are origami-core's `env::so101`, the very
//! functions the simulator's `origami` mode and control use.

use super::DeployError;
use super::feed::{FeedItem, Frame, FrameClock, FrameError, FrameTime, KeypointFeed, parse_frame};
use super::log::StepLog;
use nalgebra::{Isometry3, Vector3};
use origami_core::arm::{GRIPPER, IkConfig, IkSolver, JOINTS, NUM_JOINTS, So101};
use origami_core::env::so101::{self, DeltaQ, ObjectPose, RootDisplacement, ToolControl};
use origami_core::model::KinematicModel;
use origami_hw::Transport;
use origami_hw::safety::{ClampKind, Clock, SafeArm, SafetyState, StopAction};
use serde_json::json;
use std::time::{Duration, Instant};

/// A policy: observation in, action in [-1, 1]^3 out.
pub trait Policy {
    /// The action for `obs`.
    fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>, DeployError>;
}

/// origami-rl's SAC actor, deterministic (tanh of the mean).
pub struct SacPolicy(pub origami_rl::Sac);

impl Policy for SacPolicy {
    fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>, DeployError> {
        Ok(self.0.act(obs, 1, None)?)
    }
}

/// The root-pose part of the observation: goal keypoints and the camera's pose in the base.
pub struct RootObs {
    root: RootDisplacement,
    goal_points: Vec<[f64; 3]>,
    goal_visible: Vec<bool>,
    base_from_camera: Isometry3<f64>,
}

/// The object-pose part of the observation: where the root is, and the camera's pose in the
/// base.
pub struct ObjectObs {
    pose: ObjectPose,
    base_from_camera: Isometry3<f64>,
}

/// Which optional parts the policy's observation has (what it was trained with), and the
/// camera's pose in the arm base frame that they need.
#[derive(Clone, Copy, Debug, Default)]
pub struct ObjectParts {
    /// The root's planar displacement toward its goal pose.
    pub root_pose: bool,
    /// Where the object is (the root's planar pose in the base frame).
    pub object_pose: bool,
    /// The camera in the base frame; needed when either part is on.
    pub base_from_camera: Option<Isometry3<f64>>,
}

/// Where the policy's goal comes from.
pub enum Goal<'a> {
    /// A goal view.
    View {
        /// Keypoints in the camera frame.
        points: &'a [[f64; 3]],
        /// Which keypoints the view sees.
        visible: &'a [bool],
        /// Where the view came from (a file's name), for the messages that refuse it.
        source: &'a str,
    },
    /// Goal joint values, one per model joint.
    Q(&'a [f64]),
}

/// Observation building and control for one model, policy and task.
pub struct Controller {
    delta_q: DeltaQ,
    root: Option<RootObs>,
    object: Option<ObjectObs>,
    num_keypoints: usize,
    model: So101,
    ik: IkSolver,
    tool: ToolControl,
    obs_lo: Vec<f32>,
    obs_hi: Vec<f32>,
    home: [f64; NUM_JOINTS],
    policy: Box<dyn Policy>,
}

/// The settings a [`Controller`] copies from the task the policy was trained on.
#[derive(Clone, Debug)]
pub struct TaskInterface {
    /// End-effector control (origami-sim's `EnvConfig::tool_control`).
    pub tool: ToolControl,
    /// QP solves per IK step.
    pub ik_iterations: usize,
    /// The object's joint limits (for the Δq bounds).
    pub q_limits: Vec<[f64; 2]>,
    /// The arm's home pose (the gripper is held at its value; the IK holds its orientation).
    pub home: [f64; NUM_JOINTS],
}

impl Controller {
    /// A controller; the camera's pose is needed when `parts` has the root or the object pose
    /// on (and the root pose needs a goal view, for its root keypoints).
    pub fn new(
        model: &KinematicModel,
        goal: Goal<'_>,
        parts: ObjectParts,
        task: &TaskInterface,
        policy: Box<dyn Policy>,
    ) -> Result<Self, DeployError> {
        if (parts.root_pose || parts.object_pose) && parts.base_from_camera.is_none() {
            return Err(DeployError::bad(
                "the policy observes the object's pose in the arm's base frame: give --hand-eye",
            ));
        }
        let root_pose = parts.base_from_camera.filter(|_| parts.root_pose);
        let mut object = match (parts.object_pose, parts.base_from_camera) {
            (true, Some(w)) => Some(ObjectObs {
                pose: ObjectPose::new(model)?,
                base_from_camera: w,
            }),
            _ => None,
        };
        let mut delta_q = DeltaQ::new(model)?;
        if delta_q.num_joints() != task.q_limits.len() {
            return Err(DeployError::bad(format!(
                "the model has {} joints, the policy's task object has {}",
                delta_q.num_joints(),
                task.q_limits.len()
            )));
        }
        // As in the simulator: the goal view locates the object until the first frame does.
        if let (
            Some(o),
            Goal::View {
                points, visible, ..
            },
        ) = (&mut object, &goal)
        {
            o.pose.compute(points, visible, &o.base_from_camera);
        }
        let root = match (goal, root_pose) {
            (
                Goal::View {
                    points: p,
                    visible: v,
                    source,
                },
                base_from_camera,
            ) => {
                delta_q.set_goal(p, v)?;
                // The simulator scores a hidden goal joint as never solved; on the arm a goal
                // of q = 0 in its place would be chased for real, so the goal is refused.
                let unseen: Vec<usize> = (0..delta_q.num_joints())
                    .filter(|&k| !delta_q.goal_valid()[k])
                    .collect();
                if !unseen.is_empty() {
                    let seen = v.iter().filter(|&&x| x).count();
                    return Err(DeployError::bad(format!(
                        "{source}: key \"points\": joint(s) {unseen:?} of the model cannot be estimated from the goal view ({seen} of {} keypoints visible): give a goal view where both links of each joint are seen, or --goal-q",
                        v.len()
                    )));
                }
                base_from_camera.map(|w| RootObs {
                    root: RootDisplacement::new(model),
                    goal_points: p.to_vec(),
                    goal_visible: v.to_vec(),
                    base_from_camera: w,
                })
            }
            (Goal::Q(q), None) => {
                delta_q.set_goal_q(q)?;
                None
            }
            (Goal::Q(_), Some(_)) => {
                return Err(DeployError::bad(
                    "--goal-q: the policy observes the root's pose, which needs a goal view (--goal GOAL.npz)",
                ));
            }
        };
        let (mut obs_lo, mut obs_hi) = so101::arm_bounds(&task.tool.workspace_m);
        let (dlo, dhi) =
            so101::displacement_bounds(&task.q_limits, root.is_some(), object.is_some());
        obs_lo.extend(dlo);
        obs_hi.extend(dhi);
        let arm = So101::new();
        let mut ik = IkSolver::new(
            So101::new(),
            IkConfig {
                max_step_m: task.tool.max_step_m,
                iterations: task.ik_iterations,
                ..IkConfig::default()
            },
        )?;
        ik.hold_orientation(arm.tool_pose(&task.home)?.rotation);
        Ok(Self {
            delta_q,
            root,
            object,
            num_keypoints: model.num_keypoints,
            model: arm,
            ik,
            tool: task.tool,
            obs_lo,
            obs_hi,
            home: task.home,
            policy,
        })
    }

    /// Length of the observation vector.
    pub fn obs_dim(&self) -> usize {
        self.obs_lo.len()
    }

    /// Keypoints per frame.
    pub fn num_keypoints(&self) -> usize {
        self.num_keypoints
    }

    /// The estimator's state (goal, held q̂, validity).
    pub fn delta_q(&self) -> &DeltaQ {
        &self.delta_q
    }

    /// The observation for arm state (q, qvel) and keypoint frame `frame`: the layout of
    /// origami-sim's `origami` mode, built by the same functions.
    pub fn observation(
        &mut self,
        q_rad: &[f64; NUM_JOINTS],
        qvel_rad_s: &[f64; NUM_JOINTS],
        frame: &Frame,
    ) -> Result<Vec<f32>, DeployError> {
        let mut out = Vec::with_capacity(self.obs_lo.len());
        let tool = self.model.tool_pose(q_rad)?.translation.vector;
        so101::push_arm(q_rad, qvel_rad_s, &tool, &mut out);
        self.delta_q.push(&frame.points, &frame.visible, &mut out)?;
        if let Some(r) = &mut self.root {
            let d = r.root.compute(
                &frame.points,
                &frame.visible,
                &r.goal_points,
                &r.goal_visible,
                &r.base_from_camera,
            );
            out.extend(d.map(|v| v as f32));
        }
        if let Some(o) = &mut self.object {
            out.extend(
                o.pose
                    .compute(&frame.points, &frame.visible, &o.base_from_camera),
            );
            self.delta_q.push_q(&mut out);
        }
        so101::clip_observation(&mut out, &self.obs_lo, &self.obs_hi);
        Ok(out)
    }

    /// The policy's action for `obs` (clipped to [-1, 1]) and the joint goal the IK makes of
    /// it from `q_rad` (the gripper held at its home value, as in the simulator). `q_rad` is
    /// the last goal the arm was sent, as the simulator steps its IK from the arm's last
    /// commanded q: a position servo under load settles short of its goal, and an IK from the
    /// measured q would make every step's shortfall the next goal (the arm sinking step by
    /// step with the action at zero). The measured q is the observation's.
    pub fn act(
        &mut self,
        q_rad: &[f64; NUM_JOINTS],
        obs: &[f32],
    ) -> Result<([f32; 3], [f64; NUM_JOINTS]), DeployError> {
        let a = self.policy.act(obs)?;
        if a.len() != 3 {
            return Err(DeployError::bad(format!(
                "the policy gives {} action values, the arm takes 3 (tool dx, dy, dz)",
                a.len()
            )));
        }
        if a.iter().any(|v| !v.is_finite()) {
            return Err(DeployError::other(format!(
                "the policy gave a non-finite action {a:?}"
            )));
        }
        let a = [a[0], a[1], a[2]].map(|v| v.clamp(-1.0, 1.0));
        let p = self.model.tool_pose(q_rad)?.translation.vector;
        let want: Vector3<f64> = self.tool.target(&p, &a);
        let mut q_next = [0.0; NUM_JOINTS];
        self.ik.step(q_rad, &(want - p), &mut q_next)?;
        q_next[GRIPPER] = self.home[GRIPPER];
        Ok((a, q_next))
    }

    /// The home pose.
    pub fn home(&self) -> [f64; NUM_JOINTS] {
        self.home
    }
}

/// Settings of the loop.
#[derive(Clone, Debug)]
pub struct LoopConfig {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Stop after this many policy steps (None: until the stream ends).
    pub steps: Option<u64>,
    /// Sleep to keep the rate in wall-clock time (off in a lock-step dry run).
    pub pace: bool,
    /// Give up when no frame came for this long, s.
    pub frame_timeout_s: f64,
    /// Give up after this many unusable frames in a row.
    pub max_skipped_frames: usize,
    /// What the arm does at the end of a run that went well.
    pub on_end: StopAction,
    /// What the arm does after an error of the loop itself, with the bus and the servos
    /// well: a bad stream line, too many skipped frames, a frozen or silent tracker, a
    /// non-finite action, an IK failure, home not reached, a joint far from its goal. Hold by
    /// default: the SO-101 has no brakes, so torque off drops it.
    pub on_loop_error: StopAction,
    /// The safety layer's fault action (servo fault bits, overheat, voltage, a servo or the
    /// port lost), which the safety layer carries out itself; here for the log.
    pub on_fault: StopAction,
    /// The safety layer's interrupt action (for the log).
    pub on_interrupt: StopAction,
    /// Before the policy runs, the arm is brought to the home pose at this joint speed, rad/s.
    pub home_speed_rad_s: f64,
    /// Home counts as reached when every joint's goal is within this of home, rad ...
    pub home_tolerance_rad: f64,
    /// ... and every joint's measured position within this (looser: a joint under load
    /// settles short of its goal), rad.
    pub home_settle_rad: f64,
    /// A joint measured further than this from its last goal, rad ...
    pub max_goal_error_rad: f64,
    /// ... for longer than this, s, stops the run: the joint is blocked, stalled or sags under
    /// a load its torque limit cannot carry.
    pub max_goal_error_s: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            steps: None,
            pace: true,
            frame_timeout_s: 1.0,
            max_skipped_frames: 10,
            on_end: StopAction::Hold,
            on_loop_error: StopAction::Hold,
            on_fault: StopAction::Hold,
            on_interrupt: StopAction::Hold,
            home_speed_rad_s: 0.4,
            home_tolerance_rad: 0.03,
            home_settle_rad: 0.1,
            max_goal_error_rad: 0.3,
            max_goal_error_s: 0.5,
        }
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Policy steps taken.
    pub steps: u64,
    /// Steps of the approach to home.
    pub home_steps: u64,
    /// Frames skipped (non-finite points).
    pub skipped_frames: u64,
    /// Why it ended.
    pub reason: String,
}

fn stop_name(a: StopAction) -> &'static str {
    match a {
        StopAction::Hold => "hold",
        StopAction::TorqueOff => "torque_off",
    }
}

fn clamp_name(k: ClampKind) -> &'static str {
    match k {
        ClampKind::JointLimit => "joint_limit",
        ClampKind::StepBound => "step_bound",
        ClampKind::Workspace => "workspace",
        ClampKind::BodyFloor => "body_floor",
    }
}

/// Runs the loop until `cfg.steps`, the end of the stream, a fault or an interrupt. Every
/// step is one line of `log`; on any error the arm is brought to its safe state (the safety
/// layer's for servo and bus faults and interrupts, `cfg.on_loop_error` for the loop's own
/// errors) and a `stop` line names the reason.
pub fn run_loop<T: Transport, F: KeypointFeed + ?Sized>(
    safe: &mut SafeArm<T>,
    feed: &mut F,
    ctl: &mut Controller,
    log: &mut StepLog,
    cfg: &LoopConfig,
    clock: &dyn Clock,
) -> Result<Outcome, DeployError> {
    let mut st = LoopState::default();
    let result = drive(safe, feed, ctl, log, cfg, clock, &mut st);
    let (action, reason, err) = match &result {
        Ok(reason) => {
            let mut err = None;
            if !matches!(safe.state(), SafetyState::Stopped(_))
                && let Err(e) = safe.stop(cfg.on_end, reason)
            {
                err = Some(DeployError::from(e));
            }
            (cfg.on_end, reason.clone(), err)
        }
        Err(e) => {
            // The safety layer stops the arm itself on what it watches (servo faults, bus);
            // what is left is the loop's own error, with the servos well.
            let action = match safe.state() {
                SafetyState::Stopped(_) => None,
                _ => Some(cfg.on_loop_error),
            };
            let mut msg = e.msg.clone();
            if let Some(a) = action
                && let Err(se) = safe.stop(a, &e.msg)
            {
                msg = format!("{msg}; safe stop failed too: {se}");
            }
            // A stop the safety layer made itself used its own setting for that cause.
            let a = action.unwrap_or(if msg.contains("interrupted") {
                cfg.on_interrupt
            } else {
                cfg.on_fault
            });
            (a, msg, None)
        }
    };
    log.write(&json!({
        "event": "stop",
        "t": clock.now_s(),
        "steps": st.steps,
        "home_steps": st.home_steps,
        "skipped_frames": st.skipped,
        "reason": reason,
        "error": result.is_err(),
        "safe_state": stop_name(action),
    }))?;
    if let Some(e) = err {
        return Err(e);
    }
    let reason = result?;
    Ok(Outcome {
        steps: st.steps,
        home_steps: st.home_steps,
        skipped_frames: st.skipped,
        reason,
    })
}

#[derive(Default)]
struct LoopState {
    steps: u64,
    home_steps: u64,
    skipped: u64,
    skipped_in_row: usize,
    prev: Option<(f64, [f64; NUM_JOINTS])>,
    /// The tracker's clock (frames' `t`).
    frame_clock: FrameClock,
    /// Loop time since which a joint has been further than `max_goal_error_rad` from its goal.
    diverged_since: Option<f64>,
}

/// Waits for the next frame line, keeping the watchdog fed with telemetry reads meanwhile.
fn next_line<T: Transport, F: KeypointFeed + ?Sized>(
    safe: &mut SafeArm<T>,
    feed: &mut F,
    cfg: &LoopConfig,
) -> Result<Option<(String, usize)>, DeployError> {
    let start = Instant::now();
    loop {
        match feed
            .next(Duration::from_millis(50))
            .map_err(DeployError::other)?
        {
            FeedItem::Line { text, dropped } => return Ok(Some((text, dropped))),
            FeedItem::End => return Ok(None),
            FeedItem::Pending => {
                safe.tick()?;
                if start.elapsed().as_secs_f64() > cfg.frame_timeout_s {
                    return Err(DeployError::other(format!(
                        "keypoint stream: no frame for {} s",
                        cfg.frame_timeout_s
                    )));
                }
            }
        }
    }
}

fn drive<T: Transport, F: KeypointFeed + ?Sized>(
    safe: &mut SafeArm<T>,
    feed: &mut F,
    ctl: &mut Controller,
    log: &mut StepLog,
    cfg: &LoopConfig,
    clock: &dyn Clock,
    st: &mut LoopState,
) -> Result<String, DeployError> {
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    let home = ctl.home();
    let home_step = cfg.home_speed_rad_s / cfg.rate_hz;
    let mut next_tick = Instant::now();
    loop {
        if cfg.steps.is_some_and(|n| st.steps >= n) {
            return Ok(format!("{} steps done", st.steps));
        }
        let Some((line, dropped)) = next_line(safe, feed, cfg)? else {
            return Ok(format!("keypoint stream ended after {} steps", st.steps));
        };
        let busy = Instant::now();
        // A stale frame (its t not past the last one's) is the frame clock's to judge: it
        // calls the tracker frozen after the frame timeout (exit 1), whereas the bad-input
        // limit on unusable frames in a row would have ended the run first, as bad input.
        let mut stale = false;
        let parsed = match parse_frame(&line, ctl.num_keypoints()) {
            Ok(f) => match st
                .frame_clock
                .check(f.t_s, clock.now_s(), cfg.frame_timeout_s)
            {
                FrameTime::Fresh => Ok(f),
                FrameTime::Stale(m) => {
                    stale = true;
                    Err(FrameError::Skip(m))
                }
                // A tracker whose clock stands still sees nothing new: as if no frame came.
                FrameTime::Frozen(m) => {
                    return Err(DeployError::other(format!("keypoint stream: {m}")));
                }
            },
            Err(e) => Err(e),
        };
        let frame = match parsed {
            Ok(f) => Some(f),
            Err(FrameError::Fatal(m)) => {
                return Err(DeployError::bad(format!(
                    "keypoint stream, frame {}: {m}",
                    st.steps + st.home_steps + st.skipped
                )));
            }
            Err(FrameError::Skip(m)) => {
                st.skipped += 1;
                st.skipped_in_row += usize::from(!stale);
                if st.skipped_in_row > cfg.max_skipped_frames {
                    return Err(DeployError::bad(format!(
                        "keypoint stream: {} unusable frames in a row (last: {m})",
                        st.skipped_in_row
                    )));
                }
                let tel = safe.tick()?;
                log.write(&json!({
                    "t": clock.now_s(),
                    "step": st.steps,
                    "skipped": m,
                    "q": tel.q_rad,
                    "faults": [format!("frame skipped: {m}; goal held")],
                }))?;
                None
            }
        };
        if let Some(frame) = frame {
            st.skipped_in_row = 0;
            let tel = safe.tick()?;
            let t = clock.now_s();
            let q = tel.q_rad;
            let qvel: [f64; NUM_JOINTS] = match st.prev {
                Some((t0, q0)) if t - t0 > 1e-6 => {
                    std::array::from_fn(|k| (q[k] - q0[k]) / (t - t0))
                }
                _ => [0.0; NUM_JOINTS],
            };
            st.prev = Some((t, q));
            let mut faults: Vec<String> = Vec::new();
            if *safe.state() == SafetyState::Holding {
                faults.push("watchdog fired: position was held".into());
            }
            let last = safe.last_goal_rad();
            let diverged = check_goal_error(&q, &last, t, cfg, &mut st.diverged_since)?;
            let held = diverged.is_some();
            faults.extend(diverged);
            // Home is reached when the goal is there and the arm has settled near it (a joint
            // under load stays short of its goal, so the measured q gets the looser bound).
            let at_home = (0..NUM_JOINTS).all(|k| {
                (last[k] - home[k]).abs() <= cfg.home_tolerance_rad
                    && (q[k] - home[k]).abs() <= cfg.home_settle_rad
            });
            if st.steps == 0 && !at_home {
                // Approach: the policy was trained from the home pose.
                let goal: [f64; NUM_JOINTS] = std::array::from_fn(|k| {
                    last[k] + (home[k] - last[k]).clamp(-home_step, home_step)
                });
                let report = safe.command(&goal)?;
                st.home_steps += 1;
                if st.home_steps as f64 > 30.0 * cfg.rate_hz {
                    let (k, d) = worst_joint(&q, &home);
                    return Err(DeployError::other(format!(
                        "the arm did not reach its home pose within 30 s ({} still {d:.3} rad from it; the goal is within {} rad, the measured position must come within {} rad)",
                        JOINTS[k].name, cfg.home_tolerance_rad, cfg.home_settle_rad
                    )));
                }
                log.write(&json!({
                    "t": t,
                    "phase": "home",
                    "home_step": st.home_steps,
                    "q": q,
                    "goal_rad": report.written_rad,
                    "goal_counts": report.written_raw,
                    "clamps": clamps_json(&report.clamps),
                    "faults": faults,
                }))?;
            } else {
                let obs = ctl.observation(&q, &qvel, &frame)?;
                // The IK steps from the last goal, as the simulator's from its commanded q. A
                // joint already beyond max_goal_error_rad of its goal (blocked, or sagging past
                // it) keeps the last goal instead, until it comes back or the run stops: a goal
                // stepped on would wind up against a block (the simulator's arm goes where it is
                // told), and one reset toward the measured q would sink with the sag.
                let (action, q_goal) = ctl.act(&last, &obs)?;
                let report = safe.command(if held { &last } else { &q_goal })?;
                let dq = ctl.delta_q();
                let mut line = json!({
                    "t": t,
                    "step": st.steps,
                    "frame_t": frame.t_s,
                    "dropped_frames": dropped,
                    "visible": frame.visible.iter().filter(|v| **v).count(),
                    "q": q,
                    "qvel": qvel,
                    "q_hat": dq.held_q(),
                    "q_hat_valid": dq.valid(),
                    "goal_q_hat": dq.goal_q(),
                    "obs": obs,
                    "action": action,
                    "ik_goal_rad": q_goal,
                    "goal_rad": report.written_rad,
                    "goal_counts": report.written_raw,
                    "clamps": clamps_json(&report.clamps),
                    "temperature_c": tel.temperature_c,
                    "voltage_v": tel.voltage_v,
                    "load": tel.load,
                    "faults": faults,
                    "busy_s": busy.elapsed().as_secs_f64(),
                });
                if let Some(extra) = feed.annotate() {
                    line["sim"] = extra;
                }
                log.write(&line)?;
                st.steps += 1;
            }
        }
        if cfg.pace {
            next_tick += period;
            let now = Instant::now();
            if next_tick > now {
                std::thread::sleep(next_tick - now);
            } else {
                next_tick = now;
            }
        }
    }
}

/// The joint furthest from `to`, and how far, rad.
fn worst_joint(q: &[f64; NUM_JOINTS], to: &[f64; NUM_JOINTS]) -> (usize, f64) {
    (0..NUM_JOINTS)
        .map(|k| (k, (q[k] - to[k]).abs()))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
}

/// The stall and sag watch: a joint measured further than `cfg.max_goal_error_rad` from its
/// last goal is reported (the fault text), and stops the run once that lasted longer than
/// `cfg.max_goal_error_s`. `since` keeps when it began.
fn check_goal_error(
    q: &[f64; NUM_JOINTS],
    goal: &[f64; NUM_JOINTS],
    t: f64,
    cfg: &LoopConfig,
    since: &mut Option<f64>,
) -> Result<Option<String>, DeployError> {
    let (k, d) = worst_joint(q, goal);
    if d <= cfg.max_goal_error_rad {
        *since = None;
        return Ok(None);
    }
    let start = *since.get_or_insert(t);
    let what = format!(
        "{} is {d:.3} rad from its goal (measured {:.3} rad, goal {:.3} rad)",
        JOINTS[k].name, q[k], goal[k]
    );
    if t - start > cfg.max_goal_error_s {
        return Err(DeployError::other(format!(
            "{what} for {:.2} s (limit {} rad for {} s): the joint is blocked, stalled or sags under a load it cannot carry",
            t - start,
            cfg.max_goal_error_rad,
            cfg.max_goal_error_s
        )));
    }
    Ok(Some(what))
}

fn clamps_json(clamps: &[origami_hw::safety::Clamp]) -> serde_json::Value {
    clamps
        .iter()
        .map(|c| {
            json!({
                "joint": JOINTS[c.joint].name,
                "kind": clamp_name(c.kind),
                "requested_rad": c.requested_rad,
                "written_rad": c.written_rad,
            })
        })
        .collect()
}
