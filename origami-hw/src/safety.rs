//! The safety layer between a controller and the arm. Every goal passes, in order: joint limits
//! from the calibration, a bound on each step's change, and an end-effector workspace box (FK
//! of origami-core's SO-101 model); a goal outside any of them is clamped, never written, and
//! the clamp is reported. The box also keeps the upper arm, forearm and wrist above a floor
//! (the table), which the tool point alone does not. The Torque_Limit register is written on start. Each [`SafeArm::tick`]
//! watches temperature, voltage and the servos' fault bits, and runs a watchdog: no command for
//! `watchdog_s` holds the present position. Ctrl-C (SIGINT/SIGTERM) or a fault brings the arm
//! to its safe state: hold position or torque off, as configured. Dropping a running
//! [`SafeArm`] does the same.

use crate::arm::{So101Arm, Telemetry};
use crate::error::{HwError, Result};
use crate::transport::Transport;
use origami_core::arm::{JOINTS, NUM_JOINTS, So101};
use std::time::Instant;

/// What "safe" means when stopping.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopAction {
    /// Keep torque on and make the present position the goal.
    Hold,
    /// Switch torque off (the arm goes limp: only where it cannot fall onto something).
    TorqueOff,
}

/// An axis-aligned box for the tool point, metres, in the arm's base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorkspaceBox {
    /// Lowest corner.
    pub min_m: [f64; 3],
    /// Highest corner.
    pub max_m: [f64; 3],
}

impl WorkspaceBox {
    /// True when `p` lies inside (boundary included).
    pub fn contains(&self, p: &[f64; 3]) -> bool {
        self.outside_by_m(p).iter().all(|&e| e == 0.0)
    }

    /// How far `p` lies beyond each face, metres: below min x, y, z, then above max x, y, z
    /// (0 for a face it is within).
    pub fn outside_by_m(&self, p: &[f64; 3]) -> [f64; 6] {
        std::array::from_fn(|f| {
            let i = f % 3;
            if f < 3 {
                (self.min_m[i] - p[i]).max(0.0)
            } else {
                (p[i] - self.max_m[i]).max(0.0)
            }
        })
    }
}

/// The links the floor check keeps up: upper arm, forearm and wrist (indices into
/// [`origami_core::arm::LINKS`]). The gripper and its jaw reach the table on purpose.
pub const FLOOR_LINKS: [usize; 3] = [2, 3, 4];

/// Settings of the safety layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyConfig {
    /// Largest change of any joint's goal in one command, radians.
    pub max_step_rad: f64,
    /// Where the tool point may go.
    pub workspace: WorkspaceBox,
    /// Lowest height, metres in the base frame (0: the table the base stands on), that the
    /// collision envelopes of [`FLOOR_LINKS`] may reach.
    pub body_floor_m: f64,
    /// Torque_Limit written to every servo, 0.1 % of the maximum torque; a motor with a lower
    /// cap (the gripper's Max_Torque_Limit 500) gets its cap instead.
    pub torque_limit_permille: u16,
    /// Stop above this servo temperature, Celsius.
    pub max_temperature_c: f64,
    /// Stop below this supply voltage, volts.
    pub min_voltage_v: f64,
    /// Stop above this supply voltage, volts.
    pub max_voltage_v: f64,
    /// Hold position after this long without a command, seconds.
    pub watchdog_s: f64,
    /// Farthest a joint may be outside its calibrated range at the start, radians (it starts
    /// from the range's end, a move of up to this).
    pub start_tolerance_rad: f64,
    /// What Ctrl-C does.
    pub on_interrupt: StopAction,
    /// What a fault (overheat, voltage, servo fault bits, bus failure) does. Hold by default:
    /// the SO-101 has no brakes, so torque off drops the arm, and a servo that stops
    /// answering keeps holding its last goal; each servo's own overload protection still
    /// cuts its torque on overheat or over-current.
    pub on_fault: StopAction,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            max_step_rad: 0.15,
            // In front of and above the base plate, within the arm's ~0.45 m reach.
            workspace: WorkspaceBox {
                min_m: [-0.10, -0.40, 0.01],
                max_m: [0.45, 0.40, 0.45],
            },
            body_floor_m: 0.0,
            torque_limit_permille: 800,
            max_temperature_c: 60.0,
            min_voltage_v: 6.0,
            max_voltage_v: 13.5,
            watchdog_s: 0.5,
            start_tolerance_rad: 0.15,
            on_interrupt: StopAction::Hold,
            on_fault: StopAction::Hold,
        }
    }
}

impl SafetyConfig {
    /// Checks the settings' ranges.
    pub fn validate(&self) -> Result<()> {
        let w = &self.workspace;
        let ok = self.max_step_rad > 0.0
            && self.max_step_rad.is_finite()
            && self.torque_limit_permille <= 1000
            && self.max_temperature_c.is_finite()
            && self.min_voltage_v < self.max_voltage_v
            && self.watchdog_s > 0.0
            && self.start_tolerance_rad >= 0.0
            && self.start_tolerance_rad.is_finite()
            && self.body_floor_m.is_finite()
            && (0..3).all(|i| {
                w.min_m[i] < w.max_m[i] && w.min_m[i].is_finite() && w.max_m[i].is_finite()
            });
        if ok {
            Ok(())
        } else {
            Err(HwError::invalid(format!(
                "safety settings out of range: {self:?}"
            )))
        }
    }
}

/// Why a goal was changed before it was written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClampKind {
    /// Outside the calibrated joint range.
    JointLimit,
    /// Further from the last goal than `max_step_rad`.
    StepBound,
    /// The tool point would leave the workspace box.
    Workspace,
    /// The upper arm, forearm or wrist would go below `body_floor_m`.
    BodyFloor,
}

/// One clamp of one command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clamp {
    /// Joint index (for [`ClampKind::Workspace`] and [`ClampKind::BodyFloor`]: one clamp
    /// per joint the move along the line changed).
    pub joint: usize,
    /// Which check.
    pub kind: ClampKind,
    /// Asked for, radians.
    pub requested_rad: f64,
    /// Written instead, radians.
    pub written_rad: f64,
}

/// What one command did.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandReport {
    /// The goal written, radians.
    pub written_rad: [f64; NUM_JOINTS],
    /// The goal written, raw Goal_Position counts (what went on the bus).
    pub written_raw: [u16; NUM_JOINTS],
    /// Every clamp applied (empty: the goal went out as asked).
    pub clamps: Vec<Clamp>,
}

/// Where the layer stands.
#[derive(Clone, Debug, PartialEq)]
pub enum SafetyState {
    /// Commands pass.
    Running,
    /// The watchdog fired: holding position until the next command.
    Holding,
    /// Stopped for good (fault or interrupt), with the reason; a new SafeArm is needed.
    Stopped(String),
}

/// Time source for the watchdog (tests drive it by hand).
pub trait Clock: Send {
    /// Seconds since an arbitrary origin.
    fn now_s(&self) -> f64;
}

/// The monotonic wall clock.
pub struct MonotonicClock(Instant);

impl Default for MonotonicClock {
    fn default() -> Self {
        Self(Instant::now())
    }
}

impl Clock for MonotonicClock {
    fn now_s(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// The arm behind its safety layer.
pub struct SafeArm<T: Transport> {
    arm: So101Arm<T>,
    config: SafetyConfig,
    model: So101,
    limits_rad: [(f64, f64); NUM_JOINTS],
    last_goal_rad: [f64; NUM_JOINTS],
    last_command_s: f64,
    clock: Box<dyn Clock>,
    state: SafetyState,
}

impl<T: Transport> SafeArm<T> {
    /// Starts: writes the torque limit (each motor's capped at its own Max_Torque_Limit), takes
    /// the present position as the first goal, and switches torque on (holding where the arm
    /// is). A joint outside its calibrated range by more than `start_tolerance_rad` is refused before
    /// the torque goes on (the first goal, clamped into the range, would be a jump at the
    /// servo's full speed); one within that of its range starts from the nearer end.
    pub fn start(
        mut arm: So101Arm<T>,
        config: SafetyConfig,
        clock: Box<dyn Clock>,
    ) -> Result<Self> {
        config.validate()?;
        let limits_rad = arm.mapping().joints.map(|j| j.range_rad());
        let mut q = arm.positions_rad()?;
        for k in 0..NUM_JOINTS {
            let (lo, hi) = limits_rad[k];
            let out_by = (lo - q[k]).max(q[k] - hi);
            if out_by > config.start_tolerance_rad {
                return Err(HwError::SafetyStop(format!(
                    "{} is at {:.3} rad, {out_by:.3} rad outside its calibrated range {lo:.3}..{hi:.3}: move it into its range (or calibrate again) before starting",
                    JOINTS[k].name, q[k]
                )));
            }
            q[k] = q[k].clamp(lo, hi);
        }
        arm.set_torque_limit(config.torque_limit_permille)?;
        arm.write_goals_rad(&q)?;
        // Ctrl-C during the start-up (connect, configure) must not end in a torque switched on.
        if crate::signal::stop_requested() {
            return Err(HwError::SafetyStop(
                "interrupted (SIGINT/SIGTERM) during the start-up: the torque was not switched on"
                    .into(),
            ));
        }
        arm.set_torque(true)?;
        // Again once the torque is on: a servo may take its present position as its goal
        // when the torque goes on (the emulator does), which for a joint just past its
        // range is outside it.
        arm.write_goals_rad(&q)?;
        let now = clock.now_s();
        Ok(Self {
            arm,
            config,
            model: So101::new(),
            limits_rad,
            last_goal_rad: q,
            last_command_s: now,
            clock,
            state: SafetyState::Running,
        })
    }

    /// The arm (telemetry, direct access).
    pub fn arm(&mut self) -> &mut So101Arm<T> {
        &mut self.arm
    }

    /// The state.
    pub fn state(&self) -> &SafetyState {
        &self.state
    }

    /// The last goal written, radians.
    pub fn last_goal_rad(&self) -> [f64; NUM_JOINTS] {
        self.last_goal_rad
    }

    /// The joint ranges from the calibration, radians.
    pub fn limits_rad(&self) -> [(f64, f64); NUM_JOINTS] {
        self.limits_rad
    }

    /// How far the tool point is beyond each face of the box (six values, as
    /// [`WorkspaceBox::outside_by_m`]) and how far the lowest point of the [`FLOOR_LINKS`]'
    /// envelopes is under the floor (the seventh) at `q`, metres (0 where within).
    fn excess_m(&self, q: &[f64; NUM_JOINTS]) -> Result<[f64; 7]> {
        let frames = self.model.forward(q)?;
        let p = frames.tool.translation.vector;
        let tool = self.config.workspace.outside_by_m(&[p.x, p.y, p.z]);
        let lowest = FLOOR_LINKS
            .iter()
            .map(|&i| lowest_point_z_m(&frames.links[i], &self.model.links()[i].shape))
            .fold(f64::INFINITY, f64::min);
        let floor = (self.config.body_floor_m - lowest).max(0.0);
        Ok(std::array::from_fn(|i| if i < 6 { tool[i] } else { floor }))
    }

    /// The goal that would be written for `q_rad`, with its clamps (nothing is sent).
    pub fn clamp(&self, q_rad: &[f64]) -> Result<CommandReport> {
        if q_rad.len() != NUM_JOINTS {
            return Err(HwError::invalid(format!(
                "goal has {} joints, expected {NUM_JOINTS}",
                q_rad.len()
            )));
        }
        if let Some(k) = q_rad.iter().position(|v| !v.is_finite()) {
            return Err(HwError::invalid(format!(
                "goal of {} is not finite ({})",
                JOINTS[k].name, q_rad[k]
            )));
        }
        let mut clamps = Vec::new();
        let mut q = [0.0; NUM_JOINTS];
        for k in 0..NUM_JOINTS {
            let (lo, hi) = self.limits_rad[k];
            q[k] = q_rad[k].clamp(lo, hi);
            if q[k] != q_rad[k] {
                clamps.push(Clamp {
                    joint: k,
                    kind: ClampKind::JointLimit,
                    requested_rad: q_rad[k],
                    written_rad: q[k],
                });
            }
            let prev = self.last_goal_rad[k];
            let stepped = q[k].clamp(
                prev - self.config.max_step_rad,
                prev + self.config.max_step_rad,
            );
            if stepped != q[k] {
                clamps.push(Clamp {
                    joint: k,
                    kind: ClampKind::StepBound,
                    requested_rad: q[k],
                    written_rad: stepped,
                });
                q[k] = stepped;
            }
        }
        // A goal may not take the tool further beyond any face of the box, nor the body
        // further under the floor, than the last goal was: inside, that is nowhere out; an
        // arm that started outside (raised above the box) may move back in, never out
        // through another face or deeper through its own.
        let from = self.last_goal_rad;
        let allowed_from = self.excess_m(&from)?;
        let allowed = |e: &[f64; 7]| (0..7).all(|i| e[i] <= allowed_from[i]);
        if !allowed(&self.excess_m(&q)?) {
            // Go as far as allowed along the straight joint-space line from the last goal.
            let lerp = |t: f64| std::array::from_fn(|k| from[k] + t * (q[k] - from[k]));
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..30 {
                let mid = 0.5 * (lo + hi);
                if allowed(&self.excess_m(&lerp(mid))?) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            // The limits that stopped the move: those exceeded just past where it stops.
            let past = self.excess_m(&lerp(hi))?;
            let box_hit = (0..6).any(|i| past[i] > allowed_from[i]);
            let floor_hit = past[6] > allowed_from[6];
            let kinds = [
                (box_hit, ClampKind::Workspace),
                (floor_hit, ClampKind::BodyFloor),
            ];
            let moved: [f64; NUM_JOINTS] = lerp(lo);
            for (_, kind) in kinds.iter().filter(|(hit, _)| *hit) {
                for k in 0..NUM_JOINTS {
                    if moved[k] != q[k] {
                        clamps.push(Clamp {
                            joint: k,
                            kind: *kind,
                            requested_rad: q[k],
                            written_rad: moved[k],
                        });
                    }
                }
            }
            q = moved;
        }
        let mut written_raw = [0u16; NUM_JOINTS];
        self.arm.mapping().raw_from_q(&q, &mut written_raw)?;
        Ok(CommandReport {
            written_rad: q,
            written_raw,
            clamps,
        })
    }

    /// Sends a goal through the checks. A goal with NaN or the wrong length is refused (the
    /// arm keeps its last goal); a bus failure or a stop request brings the arm to its safe
    /// state and is returned as the error.
    pub fn command(&mut self, q_rad: &[f64]) -> Result<CommandReport> {
        self.check_running()?;
        let report = self.clamp(q_rad)?;
        if let Err(e) = self.arm.write_goals_raw(&report.written_raw) {
            return Err(self.fault(e));
        }
        self.last_goal_rad = report.written_rad;
        self.last_command_s = self.clock.now_s();
        self.state = SafetyState::Running;
        Ok(report)
    }

    /// One watch cycle: reads telemetry, stops on overheat, bad voltage or servo fault bits,
    /// and holds position when the watchdog expired. Call it every control period.
    pub fn tick(&mut self) -> Result<Telemetry> {
        self.check_running()?;
        let t = match self.arm.telemetry() {
            Ok(t) => t,
            Err(e) => return Err(self.fault(e)),
        };
        for (k, joint) in JOINTS.iter().enumerate() {
            let name = joint.name;
            let problem = if t.temperature_c[k] > self.config.max_temperature_c {
                Some(format!(
                    "{name} at {} C (limit {} C)",
                    t.temperature_c[k], self.config.max_temperature_c
                ))
            } else if t.voltage_v[k] < self.config.min_voltage_v
                || t.voltage_v[k] > self.config.max_voltage_v
            {
                Some(format!(
                    "{name} supply {:.1} V outside {}..{} V",
                    t.voltage_v[k], self.config.min_voltage_v, self.config.max_voltage_v
                ))
            } else if !t.status[k].is_ok() {
                Some(format!(
                    "{name} (id {}) reports {}",
                    joint.motor_id, t.status[k]
                ))
            } else {
                None
            };
            if let Some(p) = problem {
                return Err(self.fault(HwError::SafetyStop(p)));
            }
        }
        if self.state == SafetyState::Running
            && self.clock.now_s() - self.last_command_s > self.config.watchdog_s
        {
            if let Err(e) = self.hold_present(&t) {
                return Err(self.fault(e));
            }
            self.state = SafetyState::Holding;
        }
        Ok(t)
    }

    fn hold_present(&mut self, t: &Telemetry) -> Result<()> {
        let raw = t.position_raw.map(|p| p.clamp(0, 4095) as u16);
        self.arm.write_goals_raw(&raw)?;
        self.last_goal_rad = t.q_rad;
        Ok(())
    }

    fn check_running(&mut self) -> Result<()> {
        if let SafetyState::Stopped(why) = &self.state {
            return Err(HwError::SafetyStop(format!("already stopped: {why}")));
        }
        if crate::signal::stop_requested() {
            let why = "interrupted (SIGINT/SIGTERM)".to_owned();
            let action = self.config.on_interrupt;
            let err = self.stop(action, &why).err();
            return Err(err.unwrap_or(HwError::SafetyStop(why)));
        }
        Ok(())
    }

    /// Brings the arm to the fault action's safe state and returns `cause` (with what the safe
    /// stop could not do, when the bus is gone).
    fn fault(&mut self, cause: HwError) -> HwError {
        let why = cause.to_string();
        match self.stop(self.config.on_fault, &why) {
            Ok(()) => cause,
            Err(e) => HwError::SafetyStop(format!("{why}; safe stop failed too: {e}")),
        }
    }

    /// Stops for good with `action`; later commands fail.
    pub fn stop(&mut self, action: StopAction, why: &str) -> Result<()> {
        self.state = SafetyState::Stopped(why.to_owned());
        match action {
            StopAction::TorqueOff => self.arm.set_torque(false),
            StopAction::Hold => match self.arm.telemetry() {
                Ok(t) => self.hold_present(&t),
                // The bus answers no reads (a servo silent): every servo keeps the last goal,
                // sent again (a SYNC_WRITE needs no reply), with its torque on.
                Err(read) => {
                    let last = self.last_goal_rad;
                    self.arm
                        .write_goals_rad(&last)
                        .map_err(|e| HwError::SafetyStop(format!("{read}; {e}")))?;
                    Ok(())
                }
            },
        }
    }
}

impl<T: Transport> Drop for SafeArm<T> {
    fn drop(&mut self) {
        if !matches!(self.state, SafetyState::Stopped(_)) {
            let _ = self.stop(self.config.on_interrupt, "safety layer dropped");
        }
    }
}

/// Lowest z of a collision envelope posed at `link`, metres.
fn lowest_point_z_m(
    link: &nalgebra::Isometry3<f64>,
    shape: &origami_core::arm::CollisionShape,
) -> f64 {
    use nalgebra::Point3;
    use origami_core::arm::CollisionShape;
    match *shape {
        CollisionShape::Capsule { a_m, b_m, radius_m } => {
            let a = link * Point3::from(a_m);
            let b = link * Point3::from(b_m);
            a.z.min(b.z) - radius_m
        }
        CollisionShape::Cuboid {
            center_m,
            half_extents_m: h,
        } => {
            let c = link * Point3::from(center_m);
            // The box's lowest corner: each half extent along its axis, projected on z.
            let r = link.rotation.to_rotation_matrix();
            let m = r.matrix();
            c.z - (0..3).map(|i| (m[(2, i)] * h[i]).abs()).sum::<f64>()
        }
    }
}
