//! Differential IK of the tool point as a QP solved with clarabel.
//!
//! Each QP linearises the arm at the current q and solves, over the arm-joint step dq (5):
//!
//! ```text
//! minimise   w_p |J_p dq - e_p|^2 + w_r |K (J_w F N dq - e_r)|^2 + lambda |dq|^2
//! subject to max(lower, q0 - v dt) - q <= dq <= min(upper, q0 + v dt) - q
//! ```
//!
//! e_p is what is left of the commanded displacement (at most [`IkConfig::max_step_m`]), e_r
//! the rotation from the current to the held gripper orientation (sin(angle) times axis,
//! rate-limited), N the projector onto the null space of J_p F, F the selection of joints off
//! their position limits, K the projector onto the orientation directions those motions turn
//! by at least [`IkConfig::orientation_min_gain`], and the bounds the joint position limits and
//! the velocity box around the step's start q0. The arm has 5 joints for 6 task coordinates:
//! orientation acts only through motions that keep the tool point still, so position has
//! strict priority (the yaw that the pan joint ties to the position cannot be held). A step
//! runs [`IkConfig::iterations`] such QPs, each re-linearised where the last ended.
//!
//! The clarabel solver is built once; each QP overwrites P, q and b in place
//! (`update_P`/`update_q`/`update_b`, same sparsity, presolve off) and re-solves. Clarabel is an
//! interior-point method and restarts its iterate every solve (it has no warm start of the
//! iterate); what carries over is the setup: equilibration, the KKT pattern and its symbolic
//! factorisation, all buffers.

use super::chain::{ARM_DOF, JOINTS, NUM_JOINTS, So101};
use super::kinematics::{check_q, jacobian_of};
use crate::error::{OrigamiError, Result};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Point3, SMatrix, SVector, UnitQuaternion, Vector3};

/// Weights, limits and tolerances of the IK.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkConfig {
    /// Control period, s: a step moves joint j by at most `max_velocity_rad_s * dt_s`.
    pub dt_s: f64,
    /// Longest commanded displacement per step, m; longer commands are shortened to it.
    pub max_step_m: f64,
    /// Weight of the position error, per m^2.
    pub position_weight: f64,
    /// Weight of the orientation error, per rad^2.
    pub orientation_weight: f64,
    /// Orientation directions that the free joint motions turn by less than this (rad per
    /// rad) are not held.
    pub orientation_min_gain: f64,
    /// Largest orientation correction aimed for per QP solve, rad.
    pub max_orientation_step_rad: f64,
    /// Weight of the joint step, per rad^2 (bounds steps near singularities).
    pub damping: f64,
    /// A step whose tool point misses its command by at most this much is `Tracked`, m.
    pub track_tol_m: f64,
    /// QP solves per step, each re-linearised where the last one ended (1 = plain
    /// differential IK; 2 removes most of the linearisation error).
    pub iterations: usize,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            dt_s: 0.05,
            max_step_m: 0.01,
            // 1 per cm^2: position errors dominate, see the module notes.
            position_weight: 1e4,
            // Acts in the null space of the position task only, so it competes with damping.
            orientation_weight: 0.1,
            // 0.3 let the pitch go near a stretched arm (1.85 deg drift over 8 steps in
            // ik_tests, 0.01 with 0.1) and no more chatter was found at 0.1 (README).
            orientation_min_gain: 0.1,
            max_orientation_step_rad: 0.05,
            damping: 1e-4,
            track_tol_m: 2e-4,
            // One solve misses a 1 cm step by up to ~0.7 mm; a second brings it to ~0.05 mm.
            iterations: 3,
        }
    }
}

impl IkConfig {
    fn validate(&self) -> Result<()> {
        let fields = [
            ("dt_s", self.dt_s),
            ("max_step_m", self.max_step_m),
            ("position_weight", self.position_weight),
            ("orientation_weight", self.orientation_weight),
            ("damping", self.damping),
            ("max_orientation_step_rad", self.max_orientation_step_rad),
            ("orientation_min_gain", self.orientation_min_gain),
            ("track_tol_m", self.track_tol_m),
        ];
        for (name, v) in fields {
            // Weights may be 0 (P stays PSD under the box); the rest must be positive.
            let may_be_zero = matches!(name, "orientation_weight" | "damping");
            if !(v.is_finite() && (v > 0.0 || (may_be_zero && v == 0.0))) {
                return Err(OrigamiError::invalid(format!("IK config: {name} = {v}")));
            }
        }
        if self.iterations == 0 || self.iterations > 10 {
            return Err(OrigamiError::invalid(format!(
                "IK config: iterations = {} (1..=10)",
                self.iterations
            )));
        }
        Ok(())
    }
}

/// How a step ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IkStatus {
    /// The tool point reached the command within [`IkConfig::track_tol_m`].
    Tracked,
    /// Short of the command because a joint's position or velocity limit is active.
    JointLimited,
    /// Short of the command with no limit active: the workspace edge or a singularity.
    Unreachable,
}

/// The outcome of one IK step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkStep {
    /// How the step ended.
    pub status: IkStatus,
    /// True when the command was longer than [`IkConfig::max_step_m`] and was shortened.
    pub command_clamped: bool,
    /// The displacement the step aimed for (after shortening), m.
    pub commanded_m: Vector3<f64>,
    /// The displacement of the tool point the new q gives (exact FK), m.
    pub achieved_m: Vector3<f64>,
    /// Distance between the new tool point and the commanded one, m.
    pub position_error_m: f64,
    /// Angle between the new gripper orientation and the held one, rad.
    pub orientation_error_rad: f64,
    /// Arm joints whose position or velocity bound is active.
    pub at_limit: [bool; ARM_DOF],
    /// Interior-point iterations of the solve.
    pub solver_iterations: u32,
}

/// How [`IkSolver::reach`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReachStatus {
    /// Within the tolerance of the target.
    Reached,
    /// Stopped making progress: the closest point the limits and the workspace allow.
    ClosestFeasible,
    /// Still making progress when the step budget ran out.
    MaxSteps,
}

/// The outcome of [`IkSolver::reach`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkReach {
    /// How it ended.
    pub status: ReachStatus,
    /// Steps taken.
    pub steps: usize,
    /// Final distance to the target, m.
    pub distance_m: f64,
    /// The last step's outcome (why it stopped short, when it did).
    pub last: Option<IkStep>,
}

const NNZ_P: usize = ARM_DOF * (ARM_DOF + 1) / 2;
const ROWS: usize = 2 * ARM_DOF;

/// A reusable differential-IK solver for the SO-101 tool point.
pub struct IkSolver {
    arm: So101,
    cfg: IkConfig,
    solver: DefaultSolver<f64>,
    held: Option<UnitQuaternion<f64>>,
    // Buffers handed to clarabel's update functions (they take &Vec), sized at setup.
    p_vals: Vec<f64>,
    q_vals: Vec<f64>,
    b_vals: Vec<f64>,
    lo: [f64; ARM_DOF],
    hi: [f64; ARM_DOF],
}

impl std::fmt::Debug for IkSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IkSolver")
            .field("cfg", &self.cfg)
            .field("held", &self.held)
            .finish_non_exhaustive()
    }
}

/// Upper triangle of a symmetric 5x5 matrix, column by column (clarabel's P layout).
fn upper_triangle(h: &SMatrix<f64, ARM_DOF, ARM_DOF>, out: &mut [f64]) {
    let mut k = 0;
    for c in 0..ARM_DOF {
        for r in 0..=c {
            out[k] = h[(r, c)];
            k += 1;
        }
    }
}

fn sparsity_p(vals: Vec<f64>) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let mut rowval = Vec::with_capacity(NNZ_P);
    for c in 0..ARM_DOF {
        rowval.extend(0..=c);
        colptr.push(rowval.len());
    }
    CscMatrix::new(ARM_DOF, ARM_DOF, colptr, rowval, vals)
}

/// A = [I; -I]: rows 0..5 are dq <= hi, rows 5..10 are -dq <= -lo.
fn box_constraints() -> CscMatrix<f64> {
    let colptr = (0..=ARM_DOF).map(|c| 2 * c).collect();
    let rowval = (0..ARM_DOF).flat_map(|c| [c, ARM_DOF + c]).collect();
    let nzval = (0..ARM_DOF).flat_map(|_| [1.0, -1.0]).collect();
    CscMatrix::new(ROWS, ARM_DOF, colptr, rowval, nzval)
}

/// The QP of one linearisation: P = H, q = g, bounds from `a` and `b` (absolute joint angles).
struct Linearised {
    h: SMatrix<f64, ARM_DOF, ARM_DOF>,
    g: SVector<f64, ARM_DOF>,
}

/// Projector onto the joint motions that leave the tool point still (null space of J_p).
fn null_projector(jp: &SMatrix<f64, 3, ARM_DOF>) -> SMatrix<f64, ARM_DOF, ARM_DOF> {
    let eig = (jp.transpose() * jp).symmetric_eigen();
    let mut proj = SMatrix::<f64, ARM_DOF, ARM_DOF>::identity();
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        // sigma > 0.1 mm per rad: a direction that moves the tool point belongs to position.
        if l > 1e-8 {
            let v = eig.eigenvectors.column(i);
            proj -= v * v.transpose();
        }
    }
    proj
}

/// The QP of one linearisation at `q_rad`; `e_p` and `e_r` are the position and orientation
/// errors left.
fn linearise(
    cfg: &IkConfig,
    jac: &super::ToolJacobian,
    q_rad: &[f64],
    e_p: &Vector3<f64>,
    e_r: &Vector3<f64>,
) -> Linearised {
    let jp: SMatrix<f64, 3, ARM_DOF> = jac.fixed_rows::<3>(0).into_owned();
    // Orientation acts only through motions of the joints off their limits that keep the tool
    // point still, so the held orientation never pulls the tool point off its command (strict
    // priority, no bias), not even by pushing a joint into a stop that then deflects it.
    let mut free = SMatrix::<f64, ARM_DOF, ARM_DOF>::identity();
    for (j, spec) in JOINTS.iter().take(ARM_DOF).enumerate() {
        if q_rad[j] <= spec.lower_rad + 1e-9 || q_rad[j] >= spec.upper_rad - 1e-9 {
            free[(j, j)] = 0.0;
        }
    }
    let jw = jac.fixed_rows::<3>(3) * free * null_projector(&(jp * free));
    // Keep only the orientation directions those motions turn by at least `min_gain` rad per
    // rad: a weak direction needs large joint swings whose second-order effect on the tool
    // point the next step undoes, and the two chatter (seen without this cut).
    let eig = (jw * jw.transpose()).symmetric_eigen();
    let mut keep = SMatrix::<f64, 3, 3>::zeros();
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        if l >= cfg.orientation_min_gain * cfg.orientation_min_gain {
            let u = eig.eigenvectors.column(i);
            keep += u * u.transpose();
        }
    }
    let jw = keep * jw;
    let e_r = keep * e_r;
    let mut h =
        jp.transpose() * jp * cfg.position_weight + jw.transpose() * jw * cfg.orientation_weight;
    for i in 0..ARM_DOF {
        h[(i, i)] += cfg.damping;
    }
    let g = -(jp.transpose() * e_p * cfg.position_weight
        + jw.transpose() * e_r * cfg.orientation_weight);
    debug_assert!(g.iter().all(|v| v.is_finite()));
    Linearised { h, g }
}

/// Rotation error from `current` to `held`, base frame: sin(angle) times the axis (the vee of
/// the skew part of R_held R^T). Equal to angle times axis for small angles, and continuous
/// everywhere: the rotation vector flips sign at 180 degrees, which made an unreachable
/// orientation chatter and knock the tool point about.
fn orientation_error(held: &UnitQuaternion<f64>, current: &UnitQuaternion<f64>) -> Vector3<f64> {
    let r = (held * current.inverse()).to_rotation_matrix();
    let m = r.matrix();
    0.5 * Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    )
}

impl IkSolver {
    /// Sets up the solver for `arm` (allocates; steps do not).
    pub fn new(arm: So101, cfg: IkConfig) -> Result<Self> {
        cfg.validate()?;
        let mut s = Self {
            solver: Self::setup_solver(&arm, &cfg)?,
            arm,
            cfg,
            held: None,
            p_vals: vec![0.0; NNZ_P],
            q_vals: vec![0.0; ARM_DOF],
            b_vals: vec![0.0; ROWS],
            lo: [0.0; ARM_DOF],
            hi: [0.0; ARM_DOF],
        };
        // One solve at setup so that any lazily built state exists before the first step.
        let q0 = [0.0; NUM_JOINTS];
        s.step(&q0, &Vector3::new(1e-3, 0.0, 0.0), &mut [0.0; NUM_JOINTS])?;
        s.held = None;
        Ok(s)
    }

    fn setup_solver(arm: &So101, cfg: &IkConfig) -> Result<DefaultSolver<f64>> {
        // Representative data (q = 0) so that equilibration sees realistic magnitudes.
        let jac = arm.tool_jacobian(&[0.0; NUM_JOINTS])?;
        let q0 = [0.0; NUM_JOINTS];
        let lin = linearise(cfg, &jac, &q0, &Vector3::zeros(), &Vector3::zeros());
        let mut vals = vec![0.0; NNZ_P];
        upper_triangle(&lin.h, &mut vals);
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            // Presolve would drop rows and forbid the in-place updates.
            .presolve_enable(false)
            .max_iter(50)
            .build()
            .map_err(|e| OrigamiError::Numerical(format!("clarabel settings: {e}")))?;
        let cones = [SupportedConeT::NonnegativeConeT(ROWS)];
        DefaultSolver::new(
            &sparsity_p(vals),
            &[0.0; ARM_DOF],
            &box_constraints(),
            &[0.1; ROWS],
            &cones,
            settings,
        )
        .map_err(|e| OrigamiError::Numerical(format!("clarabel setup: {e}")))
    }

    /// The configuration in use.
    pub fn config(&self) -> &IkConfig {
        &self.cfg
    }

    /// Holds the gripper at `orientation` (base frame) from now on.
    pub fn hold_orientation(&mut self, orientation: UnitQuaternion<f64>) {
        self.held = Some(orientation);
    }

    /// Forgets the held orientation; the next step holds the orientation it starts from.
    pub fn release_orientation(&mut self) {
        self.held = None;
    }

    /// The orientation being held, if any.
    pub fn held_orientation(&self) -> Option<UnitQuaternion<f64>> {
        self.held
    }

    /// One step: moves the tool point from its place at `q_rad` by `delta_m` (shortened to
    /// [`IkConfig::max_step_m`]) and writes the new joint angles to `q_out`. The gripper joint
    /// is copied through.
    pub fn step(
        &mut self,
        q_rad: &[f64],
        delta_m: &Vector3<f64>,
        q_out: &mut [f64],
    ) -> Result<IkStep> {
        check_q(q_rad)?;
        if q_out.len() != NUM_JOINTS {
            return Err(OrigamiError::invalid(format!(
                "IK output has {} entries, expected {NUM_JOINTS}",
                q_out.len()
            )));
        }
        let (dp, command_clamped) = self.shorten(delta_m)?;
        let start = self.arm.forward_unchecked(q_rad);
        let held = *self.held.get_or_insert(start.tool.rotation);
        let p_cmd = start.tool.translation.vector + dp;
        // Absolute joint window of this step: position limits and the velocity box around q.
        let mut window = [(0.0, 0.0); ARM_DOF];
        for (j, w) in window.iter_mut().enumerate() {
            let spec = &JOINTS[j];
            let v = spec.max_velocity_rad_s * self.cfg.dt_s;
            let (vlo, vhi) = (q_rad[j] - v, q_rad[j] + v);
            // Clamping each end into the velocity box keeps the window non-empty when q is
            // already outside its limits: the step then heads back at full speed.
            *w = (
                spec.lower_rad.max(vlo).min(vhi),
                spec.upper_rad.min(vhi).max(vlo),
            );
        }
        q_out.copy_from_slice(q_rad);
        let mut frames = start;
        let mut solver_iterations = 0;
        for _ in 0..self.cfg.iterations {
            let e_p = p_cmd - frames.tool.translation.vector;
            let mut e_r = orientation_error(&held, &frames.tool.rotation);
            // Rate-limit the correction: large null-space swings move the tool point at second
            // order, which the next linearisation then has to undo.
            let n = e_r.norm();
            if n > self.cfg.max_orientation_step_rad {
                e_r *= self.cfg.max_orientation_step_rad / n;
            }
            let lin = linearise(&self.cfg, &jacobian_of(&frames), q_out, &e_p, &e_r);
            self.load_qp(&lin, q_out, &window)?;
            solver_iterations += self.solve_into(q_out)?;
            frames = self.arm.forward_unchecked(q_out);
        }
        let achieved_m = frames.tool.translation.vector - start.tool.translation.vector;
        let position_error_m = (achieved_m - dp).norm();
        let mut at_limit = [false; ARM_DOF];
        for (j, lim) in at_limit.iter_mut().enumerate() {
            *lim = q_out[j] >= window[j].1 - 1e-7 || q_out[j] <= window[j].0 + 1e-7;
        }
        let status = if position_error_m <= self.cfg.track_tol_m {
            IkStatus::Tracked
        } else if at_limit.iter().any(|&l| l) {
            IkStatus::JointLimited
        } else {
            IkStatus::Unreachable
        };
        Ok(IkStep {
            status,
            command_clamped,
            commanded_m: dp,
            achieved_m,
            position_error_m,
            orientation_error_rad: held.angle_to(&frames.tool.rotation),
            at_limit,
            solver_iterations,
        })
    }

    /// The command shortened to [`IkConfig::max_step_m`], and whether it was.
    fn shorten(&self, delta_m: &Vector3<f64>) -> Result<(Vector3<f64>, bool)> {
        if !delta_m.iter().all(|v| v.is_finite()) {
            return Err(OrigamiError::invalid(format!(
                "IK displacement is not finite: {delta_m:?}"
            )));
        }
        // Scale by the largest entry first so that huge finite commands keep their direction.
        let big = delta_m.amax();
        if big == 0.0 {
            return Ok((Vector3::zeros(), false));
        }
        let unit_len = (delta_m / big).norm();
        if big * unit_len > self.cfg.max_step_m {
            Ok((delta_m / big * (self.cfg.max_step_m / unit_len), true))
        } else {
            Ok((*delta_m, false))
        }
    }

    /// Writes one linearisation's P, q and b (bounds of dq = window - q) into the solver.
    fn load_qp(
        &mut self,
        lin: &Linearised,
        q: &[f64],
        window: &[(f64, f64); ARM_DOF],
    ) -> Result<()> {
        upper_triangle(&lin.h, &mut self.p_vals);
        self.q_vals.copy_from_slice(lin.g.as_slice());
        for (j, &(a, b)) in window.iter().enumerate() {
            // A q outside the window (a start beyond a limit) gets lo = hi: forced back.
            self.lo[j] = a - q[j];
            self.hi[j] = (b - q[j]).max(self.lo[j]);
            self.b_vals[j] = self.hi[j];
            self.b_vals[ARM_DOF + j] = -self.lo[j];
        }
        let fail = |e: clarabel::solver::DataUpdateError| {
            OrigamiError::Numerical(format!("clarabel update: {e}"))
        };
        self.solver.update_P(&self.p_vals).map_err(fail)?;
        self.solver.update_q(&self.q_vals).map_err(fail)?;
        self.solver.update_b(&self.b_vals).map_err(fail)
    }

    /// Solves the loaded QP and adds dq (clamped to its bounds) to the arm joints of `q`.
    fn solve_into(&mut self, q: &mut [f64]) -> Result<u32> {
        self.solver.solve();
        let sol = &self.solver.solution;
        if !matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) || !sol.x.iter().all(|v| v.is_finite())
        {
            return Err(OrigamiError::Numerical(format!(
                "IK QP not solved: {:?} after {} iterations",
                sol.status, sol.iterations
            )));
        }
        let bounds = self.lo.iter().zip(&self.hi);
        for ((qj, x), (lo, hi)) in q.iter_mut().zip(&sol.x).zip(bounds) {
            // Interior-point solutions sit within tolerance of a bound; never pass one.
            *qj += x.clamp(*lo, *hi);
        }
        Ok(sol.iterations)
    }

    /// Steps toward `target_m` (base frame) from `q_rad` until within `tol_m`, stalled (no
    /// 1 um gain in 10 steps), or `max_steps` taken; the closest joint angles found go to
    /// `q_out`.
    pub fn reach(
        &mut self,
        q_rad: &[f64],
        target_m: &Point3<f64>,
        tol_m: f64,
        max_steps: usize,
        q_out: &mut [f64],
    ) -> Result<IkReach> {
        check_q(q_rad)?;
        if !(target_m.iter().all(|v| v.is_finite()) && tol_m.is_finite() && tol_m > 0.0) {
            return Err(OrigamiError::invalid(format!(
                "IK target {target_m:?} or tolerance {tol_m} is not finite and positive"
            )));
        }
        if q_out.len() != NUM_JOINTS {
            return Err(OrigamiError::invalid("IK output must have 6 entries"));
        }
        let dist_of =
            |arm: &So101, q: &[f64]| (target_m - arm.forward_unchecked(q).tool_position_m()).norm();
        let (mut q, mut next) = ([0.0; NUM_JOINTS], [0.0; NUM_JOINTS]);
        q.copy_from_slice(q_rad);
        q_out.copy_from_slice(q_rad);
        let mut best = dist_of(&self.arm, &q);
        let (mut last, mut since_best, mut steps) = (None, 0, 0);
        let status = loop {
            if best <= tol_m {
                break ReachStatus::Reached;
            }
            if since_best >= 10 {
                break ReachStatus::ClosestFeasible;
            }
            if steps == max_steps {
                break ReachStatus::MaxSteps;
            }
            let delta = target_m - self.arm.forward_unchecked(&q).tool_position_m();
            last = Some(self.step(&q, &delta, &mut next)?);
            steps += 1;
            q = next;
            let d = dist_of(&self.arm, &q);
            since_best += 1;
            if d < best {
                // Small gains still count as the best point, but only 1 um resets the clock.
                if d < best - 1e-6 {
                    since_best = 0;
                }
                best = d;
                q_out.copy_from_slice(&q);
            }
        };
        Ok(IkReach {
            status,
            steps,
            distance_m: best,
            last,
        })
    }
}

#[cfg(test)]
#[path = "ik_tests.rs"]
mod tests;
