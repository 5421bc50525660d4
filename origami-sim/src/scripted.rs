//! A scripted policy from ground truth: it reads the true joint positions and link poses and
//! pushes one joint at a time toward its goal with the fingertip, steering the tool point
//! through the env's own delta-position actions (so through the same IK as any policy). It
//! proves the tasks solvable within their time limits; `rollout --policy scripted` reports
//! its success rate.
//!
//! A push: pick the joint furthest from its goal; lift; move above a point beside the child
//! link (ruler: at a fixed distance from the hinge, on the side the link must turn away from;
//! knife: behind the slider knob); go down; sweep the fingertip along the link's arc (or the
//! slide) with a small lead until the joint is within tolerance; back off; repeat.

use crate::SimEnv;
use crate::objects::Task;
use crate::objects::knife::KnifeParams;
use crate::objects::ruler::RulerParams;
use crate::scene::arm::fingertip_radius_m;
use nalgebra::{Point3, Vector3};

/// Phases of one push.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Pick,
    Lift,
    Approach,
    Descend,
    Push,
    Retreat,
}

/// The scripted policy's state.
#[derive(Clone, Debug)]
pub struct ScriptedPolicy {
    phase: Phase,
    joint: usize,
    sign: f64,
    timer: usize,
    /// The root's centre of mass when the current push began.
    root_at_push: Point3<f64>,
    /// Pushes so far (varies the contact point from one try to the next).
    attempts: usize,
    /// Memoryless: the phase re-derived from the state at every step ([`Self::memoryless`]).
    memoryless: bool,
    /// Memoryless with a continuous approach ([`Self::smooth`]).
    smooth: bool,
}

impl Default for ScriptedPolicy {
    fn default() -> Self {
        Self::new()
    }
}

/// How close a joint is brought: the links it carries move their centres of mass by at most
/// this much more, m (the task's tolerance is 10 mm for every link).
const TOL_M: f64 = 0.003;
/// The root is pushed back when its centre of mass is further than this from its target, m.
const ROOT_TOL_M: f64 = 0.005;
/// Fraction of full speed the fingertip pushes at near the goal.
const PUSH_SPEED: f32 = 0.2;
/// Fraction of full speed the fingertip pushes at far from the goal.
const FAST_PUSH_SPEED: f32 = 0.4;
/// The push speed is the carried links' remaining travel over this, clamped to
/// [`PUSH_SPEED`]..[`FAST_PUSH_SPEED`], m (measured on 100 ruler episodes: 58 solved at a
/// constant 0.2, 65 with this schedule, 61 with 0.1 m here, 64 with a 0.6 top speed).
const FAST_PUSH_FROM_M: f32 = 0.25;
/// `joint` value of a push of the ruler's root.
const ROOT: usize = usize::MAX;
/// Height the fingertip travels at between pushes, m.
const SAFE_Z_M: f64 = 0.05;

/// Where the fingertip should be for one push.
struct Plan {
    /// Touching the part to push, on the side it must move away from, at push height.
    contact: Point3<f64>,
    /// Beside the contact, before touching, at push height.
    pre: Point3<f64>,
    /// The point to steer toward while pushing.
    push: Point3<f64>,
    /// The direction the fingertip pushes in.
    dir: Vector3<f64>,
}

impl ScriptedPolicy {
    /// A policy at the start of an episode.
    pub fn new() -> Self {
        Self {
            phase: Phase::Pick,
            joint: 0,
            sign: 1.0,
            timer: 0,
            root_at_push: Point3::origin(),
            attempts: 0,
            memoryless: false,
            smooth: false,
        }
    }

    /// The same pushes with no state of its own: every step re-picks the joint and derives the
    /// phase from where the fingertip is (pushing when low beside the contact point, going
    /// down when above the start of the push, else up and over), so its action is a function
    /// of the simulator's state alone. A policy without memory can then imitate it, which
    /// the phased policy's timers and held choices rule out (behaviour cloning of those
    /// reached 3% on the ruler, README); it loses the retries from other spots that the
    /// phased policy's attempt counter gives.
    pub fn memoryless() -> Self {
        Self {
            memoryless: true,
            ..Self::new()
        }
    }

    /// The memoryless pushes with an approach that is continuous in the state: the fingertip
    /// heads for the point beside the contact while it rises to a height that grows with its
    /// horizontal distance from there (a funnel), and moves sideways only as fast as it has
    /// risen to that height. The memoryless policy's three approach phases (straight up,
    /// across at 5 cm, straight down within 3 mm) switch on thresholds that a regression
    /// blurs into opposing actions: a clone trained on them parked where "down" and "up"
    /// labels meet (README, DAgger). Here the only switch left is the push itself.
    pub fn smooth() -> Self {
        Self {
            memoryless: true,
            smooth: true,
            ..Self::new()
        }
    }

    /// Forgets the current push (call at every reset).
    pub fn reset(&mut self) {
        *self = Self {
            memoryless: self.memoryless,
            smooth: self.smooth,
            ..Self::new()
        };
    }

    fn plan(&self, env: &SimEnv) -> Option<Plan> {
        plan_for(env, self.joint, self.sign, self.attempts)
    }

    /// The joint to push next (or [`ROOT`]) and the sign of its error, as a fresh pick would
    /// choose; None when every joint and the root are within tolerance.
    fn pick(env: &SimEnv) -> Option<(usize, f64)> {
        let (scene, episode) = (env.scene()?, env.episode()?);
        let q = scene.object_configuration();
        let (j, e) = q
            .iter()
            .zip(&episode.goal_q)
            .map(|(a, b)| b - a)
            .enumerate()
            .map(|(j, e)| (j, e, e.abs() * lever(env, j, false)))
            .max_by(|a, b| a.2.total_cmp(&b.2))
            .map(|(j, e, _)| (j, e))
            .unwrap_or((0, 0.0));
        let moved_m = e.abs() * lever(env, j, false);
        let root_err = root_error(env).norm();
        if !episode.task.is_knife() && root_err > ROOT_TOL_M && root_err >= moved_m {
            return Some((ROOT, 1.0));
        }
        (moved_m >= TOL_M).then_some((j, e.signum()))
    }

    /// Where the fingertip touches the part a fresh pick would push next (the target of
    /// `EnvConfig::approach_shaping`); None when nothing is left to push.
    pub fn contact_point(env: &SimEnv) -> Option<Point3<f64>> {
        let (j, s) = Self::pick(env)?;
        plan_for(env, j, s, 0).map(|p| p.contact)
    }
}

/// The push of joint `j` (or the root) in direction `s`, the `attempts`-th try.
fn plan_for(env: &SimEnv, j: usize, s: f64, attempts: usize) -> Option<Plan> {
    let scene = env.scene()?;
    let episode = env.episode()?;
    let q = scene.object_configuration();
    let r = fingertip_radius_m();
    if j == ROOT {
        return root_plan(env);
    }
    let e = episode.goal_q[j] - q[j];
    match episode.task {
        Task::Ruler => {
            let ruler = RulerParams::default();
            let child = scene.object().joints[j].child;
            let (pivot, _) = scene.joint_axes_world()[j];
            let pose = scene.object_link_pose(child);
            // Where a push leaves the hinge with no force to pass on to the links behind
            // it: at the mean distance of the links it turns (their table friction is
            // spread along them), just past the middle for the last link.
            // Every third try elsewhere along the link, in case the first spot is blocked.
            let shift = [0.0, 0.03, -0.03, 0.05][attempts % 4];
            let d = (lever(env, j, true) + 0.03 + shift).clamp(0.06, 0.19);
            let side = ruler.width_m / 2.0 + r;
            let z = env.config().tool_z_min_m;
            let at = |lead: f64, gap: f64| {
                let rot = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), lead);
                let u = rot * (pose.rotation * Vector3::x());
                let n = Vector3::z().cross(&u);
                let p = pivot + u * d - n * s * (side + gap);
                Point3::new(p.x, p.y, z)
            };
            // The lead shrinks with the error, so the link does not overshoot.
            let lead = s * (0.3 * e.abs() + 0.005).min(0.15);
            let u = pose.rotation * Vector3::x();
            Some(Plan {
                contact: at(0.0, 0.0),
                pre: at(0.0, 0.012),
                push: at(lead, -0.002),
                dir: Vector3::z().cross(&u) * s,
            })
        }
        _ => {
            let knife = match episode.task {
                Task::KnifeB => KnifeParams::variant_b(),
                Task::KnifeC => KnifeParams::variant_c(),
                _ => KnifeParams::variant_a(),
            };
            let blade = scene.object_link_pose(1);
            let axis = blade.rotation * Vector3::x();
            let knob = blade
                * Point3::new(
                    knife.knob_x_m(),
                    0.0,
                    knife.handle_height_m + KnifeParams::KNOB_HEIGHT_M / 2.0,
                );
            let z = knife.handle_height_m + r + 0.0005;
            let back = KnifeParams::KNOB_LENGTH_M / 2.0 + r;
            let lead = s * (e.abs() + 0.002).min(0.01);
            let contact = knob - axis * s * back;
            let pre = knob - axis * s * (back + 0.01);
            let push = knob - axis * s * (back - 0.002) + axis * lead;
            Some(Plan {
                contact: Point3::new(contact.x, contact.y, z),
                pre: Point3::new(pre.x, pre.y, z),
                push: Point3::new(push.x, push.y, z),
                dir: axis * s,
            })
        }
    }
}

/// The root's position error (target minus now), m, in the table plane.
fn root_error(env: &SimEnv) -> Vector3<f64> {
    let (Some(scene), Some(episode)) = (env.scene(), env.episode()) else {
        return Vector3::zeros();
    };
    let root = scene.object().root;
    let d = episode.goal_link_coms[root] - scene.object_link_com(root);
    Vector3::new(d.x, d.y, 0.0)
}

/// A push of the root toward its target: on its side when the error is mostly across it,
/// on an end when along it.
fn root_plan(env: &SimEnv) -> Option<Plan> {
    let scene = env.scene()?;
    let root = scene.object().root;
    let pose = scene.object_link_pose(root);
    let com = scene.object_link_com(root);
    let u = pose.rotation * Vector3::x();
    let n = Vector3::z().cross(&u);
    let err = root_error(env);
    let r = fingertip_radius_m();
    let z = env.config().tool_z_min_m;
    let (half, axis) = if err.dot(&n).abs() >= err.dot(&u).abs() {
        (
            RulerParams::default().width_m / 2.0,
            n * err.dot(&n).signum(),
        )
    } else {
        (
            RulerParams::default().segment_length_m / 2.0,
            u * err.dot(&u).signum(),
        )
    };
    let goal = com + err;
    let contact = com - axis * (half + r);
    let pre = com - axis * (half + r + 0.012);
    let push = goal - axis * (half + r - 0.002);
    Some(Plan {
        contact: Point3::new(contact.x, contact.y, z),
        pre: Point3::new(pre.x, pre.y, z),
        push: Point3::new(push.x, push.y, z),
        dir: axis,
    })
}

/// The action that moves the tool point from `tool` to `p`, in units of `step` (the largest
/// displacement per control step, m), clamped per axis to [-1, 1].
fn toward(tool: &Point3<f64>, step: f64, p: Point3<f64>) -> [f32; 3] {
    let d = (p - tool) / step;
    [d.x as f32, d.y as f32, d.z as f32].map(|v| v.clamp(-1.0, 1.0))
}

/// Fraction of full speed a push goes at with `left_m` of link travel still to go.
fn push_speed(left_m: f64) -> f32 {
    (left_m as f32 / FAST_PUSH_FROM_M).clamp(PUSH_SPEED, FAST_PUSH_SPEED)
}

/// Within this of the contact point (in the table plane) and low, the fingertip pushes, m:
/// the gap it descends beside the part plus slack for the part moving away.
const PUSHING_WITHIN_M: f64 = 0.016;

/// Height gained per metre of horizontal distance from the approach point in
/// [`ScriptedPolicy::smooth`]'s funnel: 1 crosses a segment (a 12 mm gap plus half its width
/// and the fingertip's radius away) about 2 cm above it.
const FUNNEL_SLOPE: f64 = 1.0;
/// Within this of the approach point horizontally the funnel's height is the push height, m.
const FUNNEL_FLOOR_M: f64 = 0.003;

/// [`ScriptedPolicy::smooth`]'s approach toward `pre` (the point beside the contact at push
/// height) from `tool`: continuous in both.
fn funnel(tool: &Point3<f64>, step: f64, pre: &Point3<f64>) -> [f32; 3] {
    let d_xy = (pre.xy() - tool.xy()).norm();
    let rise = (FUNNEL_SLOPE * (d_xy - FUNNEL_FLOOR_M).max(0.0)).min(SAFE_Z_M - pre.z);
    let target = Point3::new(pre.x, pre.y, pre.z + rise.max(0.0));
    // Sideways at the fraction of the funnel's height already gained, so a fingertip low
    // beside a segment rises before it crosses it.
    let gained = ((tool.z - pre.z + FUNNEL_FLOOR_M) / (rise.max(0.0) + FUNNEL_FLOOR_M))
        .clamp(0.0, 1.0) as f32;
    let a = toward(tool, step, target);
    [a[0] * gained, a[1] * gained, a[2]]
}

/// [`ScriptedPolicy::memoryless`]'s action (with [`ScriptedPolicy::smooth`]'s approach when
/// `smooth`).
fn memoryless_act(env: &SimEnv, smooth: bool) -> [f32; 3] {
    let (Some(scene), Some(episode)) = (env.scene(), env.episode()) else {
        return [0.0; 3];
    };
    let tool = Point3::from(scene.tool_pose().translation.vector);
    let step = env.config().max_step_m;
    let toward = |p: Point3<f64>| toward(&tool, step, p);
    let Some((j, plan)) = memoryless_pick(env, &tool) else {
        return toward(Point3::new(tool.x, tool.y, SAFE_Z_M));
    };
    // Near push height (or resting on a segment folded under the part) and beside the
    // contact on the side it is pushed from, not riding on the part.
    let low = tool.z <= plan.pre.z + 0.005;
    let behind = (plan.contact - tool).dot(&plan.dir) >= -0.002;
    if low && behind && (plan.contact.xy() - tool.xy()).norm() < PUSHING_WITHIN_M {
        if j == ROOT {
            return toward(plan.push);
        }
        let e = episode.goal_q[j] - scene.object_configuration()[j];
        let speed = push_speed(e.abs() * lever(env, j, false));
        return toward(plan.push).map(|v| v * speed);
    }
    if smooth {
        return funnel(&tool, step, &plan.pre);
    }
    if (plan.pre.xy() - tool.xy()).norm() < 0.003 {
        return toward(plan.pre);
    }
    if tool.z < SAFE_Z_M - 0.003 {
        return toward(Point3::new(tool.x, tool.y, SAFE_Z_M));
    }
    toward(Point3::new(plan.pre.x, plan.pre.y, SAFE_Z_M))
}

/// Range of the nearness weight of [`memoryless_pick`], m.
const NEAR_M: f64 = 0.1;

/// The push a memoryless policy makes next: of the joints (and the ruler's root) out of
/// tolerance, the one whose error (m of link travel) weighted by exp(-d / [`NEAR_M`]) is
/// largest, d the fingertip's distance from its contact point. The weight stands in for the
/// phased policy's held choice: a push under way is not dropped for a rival of about the
/// same error across the table, which a plain largest-error pick flips to and from.
fn memoryless_pick(env: &SimEnv, tool: &Point3<f64>) -> Option<(usize, Plan)> {
    let (scene, episode) = (env.scene()?, env.episode()?);
    let q = scene.object_configuration();
    let mut candidates: Vec<(usize, f64, f64)> = q
        .iter()
        .zip(&episode.goal_q)
        .enumerate()
        .map(|(j, (a, b))| (j, b - a))
        .map(|(j, e)| (j, e.signum(), e.abs() * lever(env, j, false)))
        .filter(|c| c.2 >= TOL_M)
        .collect();
    let root_err = root_error(env).norm();
    if !episode.task.is_knife() && root_err > ROOT_TOL_M {
        candidates.push((ROOT, 1.0, root_err));
    }
    candidates
        .into_iter()
        .filter_map(|(j, sign, err)| {
            let plan = plan_for(env, j, sign, 0)?;
            let d = (plan.contact.xy() - tool.xy()).norm();
            Some((err * (-d / NEAR_M).exp(), j, plan))
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, j, plan)| (j, plan))
}

/// Distances from joint `j`'s axis to the centres of mass of the links it carries: the
/// mean when `mean`, else the largest (m); 1 for a prismatic joint (q is a length).
fn lever(env: &SimEnv, j: usize, mean: bool) -> f64 {
    let Some(scene) = env.scene() else { return 1.0 };
    let obj = scene.object();
    if obj.joints[j].kind != crate::JointKind::Revolute {
        return 1.0;
    }
    let (pivot, _) = scene.joint_axes_world()[j];
    // Links downstream of the joint: the child and every link whose chain passes it.
    let mut carried = vec![false; obj.links.len()];
    carried[obj.joints[j].child] = true;
    for jj in &obj.joints {
        if carried[jj.parent] {
            carried[jj.child] = true;
        }
    }
    let d: Vec<f64> = (0..obj.links.len())
        .filter(|&l| carried[l])
        .map(|l| (scene.object_link_com(l) - pivot).xy().norm())
        .collect();
    if mean {
        d.iter().sum::<f64>() / d.len().max(1) as f64
    } else {
        d.iter().copied().fold(0.0, f64::max)
    }
}

impl ScriptedPolicy {
    /// The action for the env's current state: a tool displacement in units of 1 cm.
    pub fn act(&mut self, env: &SimEnv) -> [f32; 3] {
        if self.memoryless {
            return memoryless_act(env, self.smooth);
        }
        let (Some(scene), Some(episode)) = (env.scene(), env.episode()) else {
            return [0.0; 3];
        };
        let tool = Point3::from(scene.tool_pose().translation.vector);
        let q = scene.object_configuration();
        let levers: Vec<f64> = (0..q.len()).map(|j| lever(env, j, false)).collect();
        let step = env.config().max_step_m;
        let toward = |p: Point3<f64>| toward(&tool, step, p);
        self.timer += 1;
        for _ in 0..4 {
            match self.phase {
                Phase::Pick => {
                    // The joint whose error moves its links furthest from their goals.
                    let Some((j, sign)) = Self::pick(env) else {
                        return toward(Point3::new(tool.x, tool.y, SAFE_Z_M));
                    };
                    self.joint = j;
                    self.sign = sign;
                    self.enter(Phase::Lift);
                }
                Phase::Lift => {
                    if tool.z >= SAFE_Z_M - 0.003 {
                        self.enter(Phase::Approach);
                        continue;
                    }
                    return toward(Point3::new(tool.x, tool.y, SAFE_Z_M));
                }
                Phase::Approach => {
                    let Some(plan) = self.plan(env) else {
                        return [0.0; 3];
                    };
                    let above = Point3::new(plan.pre.x, plan.pre.y, SAFE_Z_M);
                    if (above.xy() - tool.xy()).norm() < 0.003 {
                        self.enter(Phase::Descend);
                        continue;
                    }
                    if self.timer > 30 {
                        // Out of reach (or outside the workspace box): another spot next time.
                        self.attempts += 1;
                        self.enter(Phase::Pick);
                        continue;
                    }
                    return toward(above);
                }
                Phase::Descend => {
                    let Some(plan) = self.plan(env) else {
                        return [0.0; 3];
                    };
                    if tool.z <= plan.pre.z + 0.002 || self.timer > 12 {
                        self.root_at_push = scene.object_link_com(scene.object().root);
                        self.enter(Phase::Push);
                        continue;
                    }
                    return toward(plan.pre);
                }
                Phase::Push if self.joint == ROOT => {
                    let Some(plan) = self.plan(env) else {
                        return [0.0; 3];
                    };
                    let left = root_error(env).dot(&plan.dir);
                    if left < 0.0015 || self.timer > 40 {
                        self.enter(Phase::Retreat);
                        continue;
                    }
                    return toward(plan.push);
                }
                Phase::Push => {
                    let e = episode.goal_q[self.joint] - q[self.joint];
                    // Stop when done, past the goal, or when the push drags the root along
                    // (the joint is stuck: try again from elsewhere).
                    let dragged = (scene.object_link_com(scene.object().root) - self.root_at_push)
                        .norm()
                        > 1.0;
                    if dragged || self.timer > 60 {
                        self.attempts += 1;
                    }
                    if e.abs() * levers[self.joint] < 0.5 * TOL_M
                        || e * self.sign < 0.0
                        || dragged
                        || self.timer > 60
                    {
                        self.enter(Phase::Retreat);
                        continue;
                    }
                    let Some(plan) = self.plan(env) else {
                        return [0.0; 3];
                    };
                    // Slow pushes: a 9 g segment shoved at 20 cm/s slides on and drags the
                    // rest (measured: 20 of 40 ruler episodes solved at full speed, 28 of 40 at
                    // a fifth); faster while far from the goal, to finish in time.
                    let speed = push_speed(e.abs() * levers[self.joint]);
                    return toward(plan.push).map(|v| v * speed);
                }
                Phase::Retreat => {
                    if self.timer > 2 {
                        self.enter(Phase::Pick);
                        continue;
                    }
                    let Some(plan) = self.plan(env) else {
                        return [0.0; 3];
                    };
                    let back = tool - plan.dir * 0.02;
                    return toward(Point3::new(back.x, back.y, tool.z + 0.01));
                }
            }
        }
        [0.0; 3]
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEP_M: f64 = 0.01;

    #[test]
    fn funnel_rests_at_its_point_and_rises_before_it_crosses() {
        let pre = Point3::new(0.2, 0.0, 0.003);
        assert_eq!(funnel(&pre, STEP_M, &pre), [0.0; 3]);
        // Low and 4 cm away: straight up at full speed, sideways at a tenth of it at most.
        let low = Point3::new(0.24, 0.0, 0.003);
        let a = funnel(&low, STEP_M, &pre);
        assert_eq!(a[2], 1.0);
        assert!(a[0] < 0.0 && a[0] > -0.1 && a[1] == 0.0, "{a:?}");
        // At the travel height far away: across at full speed, no change of height.
        let high = Point3::new(0.35, 0.0, SAFE_Z_M);
        assert_eq!(funnel(&high, STEP_M, &pre), [-1.0, 0.0, 0.0]);
        // On the funnel's surface the fingertip heads down and in together.
        let on = Point3::new(0.22, 0.0, pre.z + FUNNEL_SLOPE * (0.02 - FUNNEL_FLOOR_M));
        let a = funnel(&on, STEP_M, &pre);
        assert!(a[0] == -1.0 && a[2].abs() < 1e-6, "{a:?}");
        let inside = Point3::new(0.21, 0.0, 0.01);
        let a = funnel(&inside, STEP_M, &pre);
        assert!(a[0] < -0.5 && a[2] < 0.0, "{a:?}");
    }

    #[test]
    fn funnel_is_continuous_where_the_memoryless_approach_jumps() {
        // Half a millimetre anywhere within 10 cm of the approach point moves no action
        // component by more than 0.2 (a tool gain of 100 per metre gives 0.05; the
        // sideways fraction near the point adds the rest). The memoryless policy's approach
        // flips from straight up to straight down across its 3 mm circle.
        let pre = Point3::new(0.2, 0.05, 0.003);
        let mut worst = 0.0f32;
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..20_000 {
            let p = pre
                + Vector3::new(
                    (uniform() - 0.5) * 0.2,
                    (uniform() - 0.5) * 0.2,
                    uniform() * 0.06 - 0.002,
                );
            let dir = Vector3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5).normalize();
            let (a, b) = (
                funnel(&p, STEP_M, &pre),
                funnel(&(p + dir * 5e-4), STEP_M, &pre),
            );
            for k in 0..3 {
                worst = worst.max((a[k] - b[k]).abs());
            }
        }
        assert!(worst <= 0.2, "largest change {worst}");
        assert!(worst > 0.0);
    }
}
