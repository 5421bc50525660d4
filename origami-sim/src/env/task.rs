//! The task of §IV-A: episode sampling, rewards and success.

use crate::objects::Task;
use crate::scene::Scene;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use origami_core::env::{EnvRng, GoalRelabel};
use origami_core::{OrigamiError, Result};
use rand::RngExt;

/// Success radius: every link's centre of mass within this of its target, m (§IV-A).
pub const SUCCESS_RADIUS_M: f64 = 0.01;

/// One episode's start and goal.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// The task.
    pub task: Task,
    /// The root's pose, at the start and as the target (the same: §IV-A).
    pub root_pose: Isometry3<f64>,
    /// Joint positions at the start.
    pub start_q: Vec<f64>,
    /// Goal joint positions.
    pub goal_q: Vec<f64>,
    /// Link frames at the goal, world.
    pub goal_link_poses: Vec<Isometry3<f64>>,
    /// Link centres of mass at the goal, world.
    pub goal_link_coms: Vec<Point3<f64>>,
}

/// Where objects are placed: every link's centre of mass at the start and the goal must lie in
/// this annulus around the arm's base axis, in front of the base, so that the fingertip can
/// reach round it with the gripper pointing down; the links' ends must clear the base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Range of the root's x, m.
    pub x_m: [f64; 2],
    /// Range of the root's y, m.
    pub y_m: [f64; 2],
    /// Range of the root's yaw, rad.
    pub yaw_rad: [f64; 2],
    /// Innermost reach, m (the base and the arm's own links).
    pub min_radius_m: f64,
    /// Outermost reach, m.
    pub max_radius_m: f64,
    /// Largest |y|, m.
    pub max_abs_y_m: f64,
    /// Smallest |Δq|_inf between start and goal, in units of each joint's range.
    pub min_displacement: f64,
    /// Share of episodes whose goal is near the start instead (ours, a curriculum for
    /// training environments; 0, the default, is the paper's sampling): each joint's goal
    /// within `near_goal_displacement` of its start (units of its range), the
    /// `min_displacement` waived, and unsolved at the start (some link's centre of mass more
    /// than twice the success radius from its target). Evaluations never use it.
    pub near_goal_fraction: f64,
    /// Largest |Δq| per joint of a near goal, in units of its range.
    pub near_goal_displacement: f64,
}

impl Placement {
    /// The placement of `task`'s object.
    pub fn for_task(task: Task) -> Self {
        match task {
            Task::Ruler => Self {
                x_m: [0.12, 0.32],
                y_m: [-0.25, 0.25],
                yaw_rad: [-std::f64::consts::PI, std::f64::consts::PI],
                min_radius_m: 0.12,
                max_radius_m: 0.34,
                max_abs_y_m: 0.28,
                // 0.2 of pi: 0.63 rad, a link's centre 6 cm from its goal.
                min_displacement: 0.2,
                near_goal_fraction: 0.0,
                // 0.05 of pi: 0.16 rad, the middle segment's centre 1.6 cm per joint.
                near_goal_displacement: 0.05,
            },
            _ => Self {
                x_m: [0.16, 0.26],
                y_m: [-0.12, 0.12],
                yaw_rad: [-std::f64::consts::PI, std::f64::consts::PI],
                min_radius_m: 0.12,
                max_radius_m: 0.31,
                max_abs_y_m: 0.22,
                // Half the travel: 15 to 25 mm.
                min_displacement: 0.5,
                near_goal_fraction: 0.0,
                near_goal_displacement: 0.1,
            },
        }
    }

    /// `task`'s placement with the root always at one pose, [`fixed_root_pose`]: the
    /// paper's setting as its observation implies (§IV-A-b: proprioception and Δq, nothing
    /// that says where the object lies, so a policy can only find an object that stays put);
    /// start and goal configurations are still drawn as [`Self::for_task`]'s.
    pub fn fixed_root(task: Task) -> Self {
        let [x, y, yaw] = fixed_root_pose(task);
        Self {
            x_m: [x, x],
            y_m: [y, y],
            yaw_rad: [yaw, yaw],
            ..Self::for_task(task)
        }
    }

    /// `task`'s placement of `kind`.
    pub fn of_kind(task: Task, kind: PlacementKind) -> Self {
        match kind {
            PlacementKind::Random => Self::for_task(task),
            PlacementKind::Fixed => Self::fixed_root(task),
        }
    }

    /// Checks that every range is finite and ordered and every share within its bounds: rand
    /// panics on a reversed or NaN range, and a NaN radius rejects every draw.
    pub fn validate(&self) -> Result<()> {
        for (name, [lo, hi]) in [
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("yaw_rad", self.yaw_rad),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(OrigamiError::invalid(format!(
                    "placement: {name} = [{lo}, {hi}] (a finite range, low <= high)"
                )));
            }
        }
        let radii_ok = self.min_radius_m.is_finite()
            && self.max_radius_m.is_finite()
            && 0.0 <= self.min_radius_m
            && self.min_radius_m <= self.max_radius_m;
        if !(radii_ok && self.max_abs_y_m.is_finite() && self.max_abs_y_m >= 0.0) {
            return Err(OrigamiError::invalid(format!(
                "placement: min_radius_m = {}, max_radius_m = {}, max_abs_y_m = {} (finite, \
                 0 <= min <= max, |y| bound >= 0)",
                self.min_radius_m, self.max_radius_m, self.max_abs_y_m
            )));
        }
        if !(0.0..=1.0).contains(&self.min_displacement) {
            return Err(OrigamiError::invalid(format!(
                "placement: min_displacement = {} (a share of each joint's range in [0, 1])",
                self.min_displacement
            )));
        }
        let share_ok = (0.0..=1.0).contains(&self.near_goal_fraction);
        let displacement_ok =
            self.near_goal_displacement > 0.0 && self.near_goal_displacement <= 1.0;
        if !(share_ok && displacement_ok) {
            return Err(OrigamiError::invalid(format!(
                "placement: near_goal_fraction = {}, near_goal_displacement = {} (a share in \
                 [0, 1] and a share of each joint's range in (0, 1])",
                self.near_goal_fraction, self.near_goal_displacement
            )));
        }
        Ok(())
    }

    fn reachable(&self, p: &Point3<f64>) -> bool {
        let r = p.x.hypot(p.y);
        p.x > 0.05
            && r >= self.min_radius_m
            && r <= self.max_radius_m
            && p.y.abs() <= self.max_abs_y_m
    }

    /// Clear of the arm's base (its 9 cm foot) with a margin, and over the table.
    fn clear(p: &Point3<f64>) -> bool {
        p.x.hypot(p.y) >= 0.1 && p.x > -0.15 && p.y.abs() < 0.45
    }
}

/// Where the root of [`Placement::fixed_root`] lies: (x m, y m, yaw rad) in the arm base
/// frame. For the ruler the pose that lets the most joint configurations be reached (31% of
/// uniform draws have every centre of mass in the annulus and every end clear of the base,
/// against at most 30% at the other poses of a 2 cm, 15 degree grid): the root to the right
/// of the base, the chain running across in front of it (the scripted expert solves 65 of
/// the 100 episodes of seeds 0..99 there, 71 with random placement). The knife lies in the
/// middle of its range, across in front of the base (the expert solves every one of 30).
pub fn fixed_root_pose(task: Task) -> [f64; 3] {
    match task {
        Task::Ruler => [0.16, -0.24, 7.0 * std::f64::consts::PI / 12.0],
        _ => [0.21, 0.0, std::f64::consts::FRAC_PI_2],
    }
}

/// How the root is placed on each reset (a run's `--placement`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PlacementKind {
    /// Anywhere in [`Placement::for_task`]'s ranges, any heading (ours, the default; the
    /// observation then carries the object's pose).
    #[default]
    Random,
    /// Always at [`fixed_root_pose`] ([`Placement::fixed_root`], the paper's setting).
    Fixed,
}

impl PlacementKind {
    /// The name used on command lines and in run files: `random` or `fixed`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Random => "random",
            Self::Fixed => "fixed",
        }
    }

    /// The kind called `name` ([`Self::name`]).
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "random" => Ok(Self::Random),
            "fixed" => Ok(Self::Fixed),
            other => Err(OrigamiError::invalid(format!(
                "placement {other:?} is not known (known: random, fixed)"
            ))),
        }
    }
}

impl std::str::FromStr for PlacementKind {
    type Err = OrigamiError;

    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

/// Samples an episode for `scene`'s object: the root pose, and start and goal configurations
/// uniformly within the limits, at least `min_displacement` apart, all links reachable.
pub fn sample_episode(
    task: Task,
    object: &crate::object::ObjectSpec,
    local_coms: &[Point3<f64>],
    placement: &Placement,
    rng: &mut EnvRng,
) -> Result<Episode> {
    placement.validate()?;
    let limits = object.q_limits();
    let ends: Vec<[Point3<f64>; 2]> = object.links.iter().map(link_ends).collect();
    // Drawn once, before the draws that placement rejects (far goals more often than near
    // ones), so that near goals are their share of episodes; and only for a curriculum, so
    // that the paper's sampling keeps its random stream.
    let near =
        placement.near_goal_fraction > 0.0 && rng.random::<f64>() < placement.near_goal_fraction;
    for _ in 0..10_000 {
        let root_pose = Isometry3::from_parts(
            Translation3::new(
                rng.random_range(placement.x_m[0]..=placement.x_m[1]),
                rng.random_range(placement.y_m[0]..=placement.y_m[1]),
                0.0,
            ),
            UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                rng.random_range(placement.yaw_rad[0]..=placement.yaw_rad[1]),
            ),
        );
        let start_q: Vec<f64> = limits
            .iter()
            .map(|[a, b]| rng.random_range(*a..=*b))
            .collect();
        let goal_q: Vec<f64> = if near {
            let d = placement.near_goal_displacement;
            start_q
                .iter()
                .zip(&limits)
                .map(|(s, [a, b])| (s + (b - a) * rng.random_range(-d..=d)).clamp(*a, *b))
                .collect()
        } else {
            limits
                .iter()
                .map(|[a, b]| rng.random_range(*a..=*b))
                .collect()
        };
        let disp = start_q
            .iter()
            .zip(&goal_q)
            .zip(&limits)
            .map(|((s, g), [a, b])| (s - g).abs() / (b - a))
            .fold(0.0, f64::max);
        if !near && disp < placement.min_displacement {
            continue;
        }
        let start = object.link_poses(&root_pose, &start_q)?;
        let goal = object.link_poses(&root_pose, &goal_q)?;
        if near {
            let worst = start
                .iter()
                .zip(&goal)
                .zip(local_coms)
                .map(|((s, g), c)| ((s * c) - (g * c)).norm())
                .fold(0.0, f64::max);
            if worst <= 2.0 * SUCCESS_RADIUS_M {
                continue;
            }
        }
        let ok = [&start, &goal].iter().all(|poses| {
            poses
                .iter()
                .zip(&ends)
                .zip(local_coms)
                .all(|((pose, e), c)| {
                    placement.reachable(&(pose * c))
                        && Placement::clear(&(pose * e[0]))
                        && Placement::clear(&(pose * e[1]))
                })
        });
        if !ok {
            continue;
        }
        let goal_link_coms = goal.iter().zip(local_coms).map(|(p, c)| p * c).collect();
        return Ok(Episode {
            task,
            root_pose,
            start_q,
            goal_q,
            goal_link_poses: goal,
            goal_link_coms,
        });
    }
    Err(OrigamiError::Env(format!(
        "no reachable start and goal for {} in 10000 draws: the placement is too tight",
        object.name
    )))
}

/// The two ends of a link along its longest box (for the reach test).
fn link_ends(link: &crate::object::LinkSpec) -> [Point3<f64>; 2] {
    use crate::object::ShapeSpec;
    let mut best = (0.0, [Point3::origin(); 2]);
    for s in &link.shapes {
        if let ShapeSpec::Cuboid {
            pose,
            half_extents_m,
        } = s
        {
            let h = half_extents_m[0];
            if h > best.0 {
                best = (
                    h,
                    [
                        pose * Point3::new(-h, 0.0, 0.0),
                        pose * Point3::new(h, 0.0, 0.0),
                    ],
                );
            }
        }
    }
    best.1
}

/// Geodesic angle between two orientations, 2 acos(|<q1, q2>|), rad.
pub fn quaternion_distance(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let dot = a.coords.dot(&b.coords).abs().min(1.0);
    2.0 * dot.acos()
}

/// The planar displacement of `pose` toward `target`: (dx, dy, dyaw) in the world, yaw
/// wrapped to (-pi, pi].
pub fn planar_displacement(pose: &Isometry3<f64>, target: &Isometry3<f64>) -> [f64; 3] {
    let yaw = |p: &Isometry3<f64>| {
        origami_core::env::so101::yaw_of(p.rotation.to_rotation_matrix().matrix())
    };
    let d = target.translation.vector - pose.translation.vector;
    [d.x, d.y, origami_core::wrap_angle(yaw(target) - yaw(pose))]
}

/// The reward terms and success of one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    /// The reward of §IV-A-c.
    pub reward: f64,
    /// Every link's centre of mass within [`SUCCESS_RADIUS_M`] of its target.
    pub success: bool,
    /// The largest distance of a link's centre of mass from its target, m.
    pub max_link_error_m: f64,
    /// Root position error, m.
    pub root_position_error_m: f64,
    /// Root orientation error (geodesic), rad.
    pub root_angle_error_rad: f64,
    /// Sum of |q - q_goal| (rad or m).
    pub joint_error: f64,
    /// Sum over the links of their centres of mass's distances from their targets, m.
    pub link_error_sum_m: f64,
}

impl Score {
    /// The reward `kind` gives this state: the paper's ([`Score::reward`]) or the links'
    /// distances with the success bonus.
    pub fn reward_of(&self, kind: TrainingReward) -> f64 {
        match kind {
            TrainingReward::Paper => self.reward,
            TrainingReward::LinkDistance => {
                -self.link_error_sum_m + if self.success { SUCCESS_BONUS } else { 0.0 }
            }
            TrainingReward::Sparse => {
                if self.success {
                    0.0
                } else {
                    -1.0
                }
            }
        }
    }
}

/// The reward a training run learns from; evaluations always score the paper's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TrainingReward {
    /// §IV-A-c for the task (the default).
    #[default]
    Paper,
    /// Ours, for the ruler: `-sum_i |p_i - p_i*|` over every link's centre of mass
    /// `+ 10 [success]`, the knife's reward of §IV-A-c applied to the ruler's three links (for the
    /// knives it is their paper reward). Every term is a distance the success test bounds, so
    /// a root turned by a push costs what it moves the links, not 10 times its angle in
    /// radians, which dwarfs the joint terms and makes touching the ruler a loss.
    LinkDistance,
    /// Ours: -1 for every step not solved, 0 for a solved one (the success test alone, as
    /// Gymnasium-Robotics' Fetch tasks reward, for learning with hindsight goals). A push that
    /// moves the object the wrong way then costs nothing more than staying away does, where
    /// the dense rewards charge for it and make leaving the object alone the safest policy.
    Sparse,
}

impl TrainingReward {
    /// The name used on command lines and in run files: `paper`, `links` or `sparse`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::LinkDistance => "links",
            Self::Sparse => "sparse",
        }
    }

    /// The reward called `name` ([`Self::name`]).
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::Paper),
            "links" => Ok(Self::LinkDistance),
            "sparse" => Ok(Self::Sparse),
            other => Err(OrigamiError::invalid(format!(
                "training reward {other:?} is not known (known: paper, links, sparse)"
            ))),
        }
    }
}

/// The per-step reward of a solved state (§IV-A-c).
pub const SUCCESS_BONUS: f64 = 10.0;

/// Scores the scene's state against the episode (§IV-A-c): for the ruler
/// `-10 (|p_root - p*| + d_q) - sum |theta_i - theta_i*| + 10 [success]`; for the knives
/// `-(|p_blade - p*| + |p_handle - p*|) + 10 [success]`. Link positions are centres of mass.
pub fn score(scene: &Scene, episode: &Episode) -> Score {
    let root = scene.object().root;
    score_state(
        episode.task,
        root,
        &ObjectState {
            q: &scene.object_configuration(),
            coms: &scene.object_link_coms(),
            root_rotation: &scene.object_link_pose(root).rotation,
        },
        &ObjectState {
            q: &episode.goal_q,
            coms: &episode.goal_link_coms,
            root_rotation: &episode.goal_link_poses[root].rotation,
        },
    )
}

/// What the score compares of an object: its joints, its links' centres of mass and its
/// root's orientation, at a state or at a goal.
#[derive(Clone, Copy, Debug)]
pub struct ObjectState<'a> {
    /// Joint positions (rad or m).
    pub q: &'a [f64],
    /// Every link's centre of mass, world, m.
    pub coms: &'a [Point3<f64>],
    /// The root link's orientation, world.
    pub root_rotation: &'a UnitQuaternion<f64>,
}

impl ObjectState<'_> {
    /// The state as one goal vector: q, then each centre of mass (x, y, z), then the root's
    /// quaternion (i, j, k, w); [`ObjectGoal`]'s layout.
    pub fn to_goal_vector(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.q.len() + 3 * self.coms.len() + 4);
        v.extend_from_slice(self.q);
        for c in self.coms {
            v.extend_from_slice(&[c.x, c.y, c.z]);
        }
        v.extend(self.root_rotation.coords.iter());
        v
    }
}

/// Scores an object's `state` against its `goal` (see [`score`]); `root` is the root link's
/// index.
pub fn score_state(task: Task, root: usize, state: &ObjectState, goal: &ObjectState) -> Score {
    let errors: Vec<f64> = state
        .coms
        .iter()
        .zip(goal.coms)
        .map(|(a, b)| (a - b).norm())
        .collect();
    let max_link_error_m = errors.iter().copied().fold(0.0, f64::max);
    let success = max_link_error_m <= SUCCESS_RADIUS_M;
    let root_angle_error_rad = quaternion_distance(state.root_rotation, goal.root_rotation);
    let joint_error: f64 = state.q.iter().zip(goal.q).map(|(a, b)| (a - b).abs()).sum();
    let bonus = if success { SUCCESS_BONUS } else { 0.0 };
    let reward = if task.is_knife() {
        -errors.iter().sum::<f64>() + bonus
    } else {
        -10.0 * (errors[root] + root_angle_error_rad) - joint_error + bonus
    };
    Score {
        reward,
        success,
        max_link_error_m,
        root_position_error_m: errors[root],
        root_angle_error_rad,
        joint_error,
        link_error_sum_m: errors.iter().sum(),
    }
}

/// Goal relabelling for the SO-101 tasks (origami-core's [`GoalRelabel`]): the goal is the
/// whole object state of [`ObjectState::to_goal_vector`], and the observation carries it as Δq
/// right after the arm's values. A relabelled goal asks for every link where it was at a
/// later step, root included (or, with `keep_root`, the later step's configuration moved
/// rigidly onto the episode's root target), so its success is the same test as the task's.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectGoal {
    /// The task (which reward of §IV-A-c).
    pub task: Task,
    /// The reward trained on.
    pub reward: TrainingReward,
    /// Index of the root link.
    pub root: usize,
    /// Joints.
    pub dof: usize,
    /// Links.
    pub links: usize,
    /// Where Δq (and the root's displacement, when observed) sits in the observation and
    /// how many values it has.
    pub slot: (usize, usize),
    /// Offsets in the slot that are angles (the root's heading change).
    pub angles: Vec<usize>,
    /// Success ends the episode.
    pub terminates: bool,
    /// A relabelled goal keeps the episode's root target and asks for the later step's joint
    /// positions: that step's links moved by the rigid motion that takes its root onto the
    /// target. The slot must then hold Δq alone.
    pub keep_root: bool,
}

impl ObjectGoal {
    /// Splits a goal vector into q (borrowed), the centres of mass (into `coms`) and the
    /// root's orientation; None when it is not of this object's length.
    fn decode<'v>(
        &self,
        v: &'v [f64],
        coms: &mut Vec<Point3<f64>>,
    ) -> Option<(&'v [f64], UnitQuaternion<f64>)> {
        let (n, l) = (self.dof, self.links);
        if v.len() != n + 3 * l + 4 {
            return None;
        }
        coms.clear();
        coms.extend(
            v[n..n + 3 * l]
                .chunks(3)
                .map(|c| Point3::new(c[0], c[1], c[2])),
        );
        let r = &v[n + 3 * l..];
        let rotation =
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r[3], r[0], r[1], r[2]));
        Some((&v[..n], rotation))
    }
}

impl GoalRelabel for ObjectGoal {
    fn goal_slot(&self) -> (usize, usize) {
        self.slot
    }

    fn goal_angles(&self) -> &[usize] {
        &self.angles
    }

    fn compute_reward(&self, achieved: &[f64], desired: &[f64]) -> (f64, bool) {
        let (mut a_coms, mut d_coms) = (Vec::new(), Vec::new());
        let (Some((aq, ar)), Some((dq, dr))) = (
            self.decode(achieved, &mut a_coms),
            self.decode(desired, &mut d_coms),
        ) else {
            // Not a goal vector of this object: no success, and a reward no state earns.
            return (f64::NEG_INFINITY, false);
        };
        let s = score_state(
            self.task,
            self.root,
            &ObjectState {
                q: aq,
                coms: &a_coms,
                root_rotation: &ar,
            },
            &ObjectState {
                q: dq,
                coms: &d_coms,
                root_rotation: &dr,
            },
        );
        (s.reward_of(self.reward), s.success)
    }

    fn terminates_on_success(&self) -> bool {
        self.terminates
    }

    fn relabel_goal(&self, desired: &[f64], future: &[f64], out: &mut Vec<f64>) {
        out.clear();
        let (mut d_coms, mut f_coms) = (Vec::new(), Vec::new());
        let decoded = self.keep_root.then(|| {
            (
                self.decode(desired, &mut d_coms),
                self.decode(future, &mut f_coms),
            )
        });
        let Some((Some((_, d_rot)), Some((f_q, f_rot)))) = decoded else {
            // The whole later state (or, not being this object's, a goal no state reaches).
            out.extend_from_slice(future);
            return;
        };
        // Link centres of mass relative to the root's are functions of q alone, so the
        // configuration with the root at its target is the later one moved rigidly.
        let turn = d_rot * f_rot.inverse();
        let (d_root, f_root) = (d_coms[self.root], f_coms[self.root]);
        out.extend_from_slice(f_q);
        for c in &f_coms {
            let p = d_root + turn * (c - f_root);
            out.extend_from_slice(&[p.x, p.y, p.z]);
        }
        out.extend(d_rot.coords.iter());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn quaternion_distance_is_the_rotation_angle_for_either_sign() {
        let a = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.7);
        let b = turn * a;
        assert!((quaternion_distance(&a, &b) - 0.7).abs() < 1e-9);
        let neg = UnitQuaternion::new_unchecked(-b.into_inner());
        assert!((quaternion_distance(&a, &neg) - 0.7).abs() < 1e-9);
        assert_eq!(quaternion_distance(&a, &a), 0.0);
    }

    #[test]
    fn the_sparse_reward_is_the_success_test_alone_and_names_round_trip() {
        let unsolved = Score {
            reward: -3.0,
            success: false,
            max_link_error_m: 0.05,
            root_position_error_m: 0.01,
            root_angle_error_rad: 0.1,
            joint_error: 1.0,
            link_error_sum_m: 0.08,
        };
        let solved = Score {
            success: true,
            max_link_error_m: 0.005,
            link_error_sum_m: 0.012,
            ..unsolved
        };
        assert_eq!(unsolved.reward_of(TrainingReward::Sparse), -1.0);
        assert_eq!(solved.reward_of(TrainingReward::Sparse), 0.0);
        assert_eq!(unsolved.reward_of(TrainingReward::LinkDistance), -0.08);
        assert_eq!(
            solved.reward_of(TrainingReward::LinkDistance),
            -0.012 + 10.0
        );
        assert_eq!(solved.reward_of(TrainingReward::Paper), -3.0);
        for r in [
            TrainingReward::Paper,
            TrainingReward::LinkDistance,
            TrainingReward::Sparse,
        ] {
            assert_eq!(TrainingReward::parse(r.name()).unwrap(), r);
        }
        assert!(TrainingReward::parse("dense").is_err());
    }

    #[test]
    fn a_goal_that_keeps_the_root_moves_the_later_links_onto_its_target() {
        // One joint, two links: the root and a link 5 cm along the root's x. Asked for: the
        // root at (0.2, 0, 0), heading 0, q 0.1. Reached later: q 0.4, the root at
        // (0.3, 0.1, 0) turned 90 degrees, so the link lies at (0.3, 0.15, 0).
        let goal = ObjectGoal {
            task: Task::Ruler,
            reward: TrainingReward::Sparse,
            root: 0,
            dof: 1,
            links: 2,
            slot: (0, 1),
            angles: Vec::new(),
            terminates: true,
            keep_root: true,
        };
        let vector = |q: f64, coms: [[f64; 3]; 2], yaw: f64| {
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            let mut v = vec![q];
            v.extend(coms.iter().flatten());
            v.extend(r.coords.iter());
            v
        };
        let desired = vector(0.1, [[0.2, 0.0, 0.0], [0.25, 0.0, 0.0]], 0.0);
        let future = vector(0.4, [[0.3, 0.1, 0.0], [0.3, 0.15, 0.0]], FRAC_PI_2);
        let mut out = Vec::new();
        goal.relabel_goal(&desired, &future, &mut out);
        // Turned back by 90 degrees about the root: the link 5 cm along x from (0.2, 0, 0).
        let want = vector(0.4, [[0.2, 0.0, 0.0], [0.25, 0.0, 0.0]], 0.0);
        assert_eq!(out.len(), want.len());
        for (a, b) in out.iter().zip(&want) {
            assert!((a - b).abs() < 1e-12, "{out:?} vs {want:?}");
        }
        // The root where the episode wants it and its links placed by q: solved when reached.
        assert!(goal.compute_reward(&want, &out).1);
        // Relabelling everything (the default) asks for the later state itself.
        let whole = ObjectGoal {
            keep_root: false,
            ..goal
        };
        whole.relabel_goal(&desired, &future, &mut out);
        assert_eq!(out, future);
    }

    #[test]
    fn planar_displacement_wraps_yaw() {
        let at = |x: f64, yaw: f64| {
            Isometry3::from_parts(
                Translation3::new(x, 0.0, 0.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            )
        };
        let d = planar_displacement(&at(0.1, 3.0), &at(0.3, -3.0));
        assert!((d[0] - 0.2).abs() < 1e-12);
        assert!((d[2] - (std::f64::consts::TAU - 6.0)).abs() < 1e-9, "{d:?}");
    }
}
