//! The Gymnasium-style environment of §IV-A on the scene: end-effector delta-position control
//! of the SO-101 through origami-core's IK, the ruler and knife tasks, `gt` observations, and a
//! vector environment on a thread pool.
//!
//! Action: a in [-1, 1]^3, the tool point's displacement over one 20 Hz control step in units
//! of [`EnvConfig::max_step_m`] (1 cm) per axis, shortened by the IK to at most 1 cm; the
//! gripper's orientation is held at the home pose's (pointing down) and the gripper closed.
//! Observation (`gt`): arm joint positions (6, rad), velocities (6, rad/s), the tool point
//! (3, m, world), then the [`ObservationSource`]'s part: Δq (and the root's planar
//! displacement when switched on).

pub mod observation;
pub mod task;
pub mod vector;

pub use observation::{GoalDisplacement, GtSource, ObservationSource};
pub use task::{
    Episode, ObjectGoal, ObjectState, Placement, PlacementKind, SUCCESS_RADIUS_M, Score,
    TrainingReward, score_state,
};
pub use vector::ParVecEnv;

use crate::config::SceneConfig;
use crate::objects::Task;
use crate::randomise::randomise;
use crate::scene::{BlowUp, Scene};
use nalgebra::{Point3, Vector3};
use origami_core::arm::{IkConfig, IkSolver, NUM_JOINTS, So101};
use origami_core::env::{
    BoxSpace, Env, EnvRng, EpisodeGuard, GoalRelabel, GoalState, Info, Observation, Space, Step,
    env_rng, so101,
};
use origami_core::{OrigamiError, Result};
use std::sync::{Arc, OnceLock};

/// Observation modes by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObsMode {
    /// Ground truth Δq from the simulator (§IV-A's GT State).
    Gt,
}

impl ObsMode {
    /// The mode called `name`. Modes built on the simulated camera (`origami`, `keypoints`)
    /// come as [`ObservationSource`]s given to [`SimEnv::with_source`]
    /// ([`crate::perception::make_env`] builds all three by name), so the error names every
    /// mode a vector environment has, and where `pixels` lives.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "gt" => Ok(Self::Gt),
            "origami" | "keypoints" => Err(OrigamiError::invalid(format!(
                "observation mode {name:?} is built on the simulated camera, not into the simulator: origami_sim::perception::make_env builds it"
            ))),
            "pixels" => Err(OrigamiError::invalid(
                "observation mode \"pixels\": pixel observations are served by origami-sim's PixelVecEnv (origami_sim::pixels), not by the vector environments of these tools (modes: gt, origami, keypoints)",
            )),
            other => Err(OrigamiError::invalid(format!(
                "unknown observation mode {other:?} (known: gt, origami, keypoints)"
            ))),
        }
    }
}

/// Settings of one environment.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvConfig {
    /// The task.
    pub task: Task,
    /// Physics, table, camera, randomisation.
    pub scene: SceneConfig,
    /// Append the root's planar displacement to the observation (off: the paper's).
    pub root_pose_obs: bool,
    /// Append where the object is: its root's planar pose in the arm base frame, `[x, y,
    /// cos yaw, sin yaw]` (on by default). The paper's observation (off) has no object
    /// location at all, which a policy can only do without when the object always lies in
    /// the same place; here its root is placed at random on every reset.
    pub object_pose_obs: bool,
    /// Append every link's centre of mass relative to the tool point and its heading (ours,
    /// off by default; [`observation::link_features`]); `gt` and `origami`.
    pub link_obs: bool,
    /// Hindsight goals ask for the later step's joint positions with the root at the
    /// episode's own target ([`task::ObjectGoal::keep_root`]; ours, off by default), the
    /// task's form, so that no relabelled success has the root dragged off; the goal slot is
    /// then Δq alone. Off: they ask for the root where it lay at the later step, as for every
    /// other link.
    pub hindsight_keep_root: bool,
    /// Control steps after which an episode is truncated.
    pub max_episode_steps: usize,
    /// End the episode (terminated) when the task is solved.
    pub terminate_on_success: bool,
    /// Largest tool displacement per axis and control step, m.
    pub max_step_m: f64,
    /// Lowest tool-point height, m: the fingertip envelope's centre, so its lower half may
    /// dip into the table (arm-table contact is not modelled; the real jaw tips are thin).
    pub tool_z_min_m: f64,
    /// Box the tool point is kept in, m: [x_lo, y_lo, z_lo] .. [x_hi, y_hi, z_hi] (z_lo is
    /// raised to `tool_z_min_m`).
    pub workspace_m: [[f64; 3]; 2],
    /// The tool point keeps at least this far from the base's vertical axis, m (the base's
    /// foot: arm-to-arm contact is not modelled).
    pub min_tool_radius_m: f64,
    /// Where objects are placed and how far goals are.
    pub placement: Placement,
    /// Weight of the approach shaping, per metre (0: off, the paper's reward): a potential
    /// Φ = -w |tool - c| with c the point where the fingertip would touch the part to push
    /// next (the scripted policy's choice, [`crate::ScriptedPolicy::contact_point`]: behind
    /// the knife's slider knob, beside a ruler segment on the side it must turn away from;
    /// the centre of mass of the link farthest from its target once nothing is left to push),
    /// added as γ_s Φ(s') - Φ(s) with γ_s = `shaping_gamma`. It tells an exploring policy
    /// where and from which side to push, which the paper's reward only says once something
    /// moves. The unshaped reward stays in `info` as `task_reward` (what evaluations score).
    pub approach_shaping: f64,
    /// γ_s of the approach shaping: [`SHAPING_GAMMA`] (SAC's γ = 0.99) by default, with which
    /// the shaping provably leaves the optimal policies unchanged (Ng, Harada and Russell
    /// 1999). It then also pays (1 - γ) w |tool - c| per step for staying away, which in the
    /// long run cancels the pull toward c (a few knife-a policies back off and park); 1 gives
    /// the plain progress toward c, which a learner with γ < 1 values as a standing cost of
    /// (1 - γ) w per metre and step, at the price of the invariance. On knife-a at w = 50 the
    /// two did not differ at 100k steps (docs/results/knife-a-w50/).
    pub shaping_gamma: f64,
    /// The reward the environment returns ([`TrainingReward::Paper`] by default); when it
    /// is not the paper's, the paper's stays in `info` as `task_reward` (what evaluations
    /// score), as with the approach shaping, which is added to it.
    pub training_reward: TrainingReward,
    /// QP solves per IK step (origami-core's `IkConfig::iterations`): 2 by default, not the
    /// core's 3; the second solve already brings a 1 cm step within 0.05 mm of its command.
    pub ik_iterations: usize,
}

impl EnvConfig {
    /// The end-effector control of these settings (origami-core's, shared with `deploy`).
    pub fn tool_control(&self) -> so101::ToolControl {
        so101::ToolControl {
            max_step_m: self.max_step_m,
            tool_z_min_m: self.tool_z_min_m,
            workspace_m: self.workspace_m,
            min_tool_radius_m: self.min_tool_radius_m,
        }
    }

    /// The defaults for `task`: 20 Hz, 10 physics substeps, episodes of 300 control steps
    /// (15 s) for the ruler and 100 (5 s) for the knives.
    pub fn new(task: Task) -> Self {
        Self {
            task,
            scene: SceneConfig::default(),
            root_pose_obs: false,
            object_pose_obs: true,
            link_obs: false,
            hindsight_keep_root: false,
            max_episode_steps: if task.is_knife() { 100 } else { 300 },
            terminate_on_success: true,
            max_step_m: 0.01,
            tool_z_min_m: 0.003,
            workspace_m: [[-0.10, -0.36, 0.0], [0.40, 0.36, 0.25]],
            min_tool_radius_m: 0.09,
            placement: Placement::for_task(task),
            ik_iterations: 2,
            approach_shaping: 0.0,
            shaping_gamma: SHAPING_GAMMA,
            training_reward: TrainingReward::Paper,
        }
    }
}

/// The arm's home: gripper pointing down, tool point 8 cm above the table in front of the base.
pub fn home_q() -> [f64; NUM_JOINTS] {
    static HOME: OnceLock<[f64; NUM_JOINTS]> = OnceLock::new();
    *HOME.get_or_init(|| {
        let arm = So101::new();
        // Wrist flexed a quarter turn points the gripper straight down at q = 0; the IK then
        // brings the tool point to the home position holding that orientation.
        let seed = [0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0];
        let mut q = seed;
        if let Ok(mut ik) = IkSolver::new(arm, IkConfig::default()) {
            let _ = ik.reach(&seed, &HOME_TOOL_M.into(), 1e-5, 200, &mut q);
        }
        q
    })
}

/// The default `EnvConfig::shaping_gamma`: SAC's default discount, which the
/// policy-invariance argument needs the learner to share.
pub const SHAPING_GAMMA: f64 = 0.99;

/// The tool point at [`home_q`], m.
pub const HOME_TOOL_M: [f64; 3] = [0.2, 0.0, 0.08];

/// The ruler or knife task on a Rapier scene, with the SO-101 under delta-position control.
pub struct SimEnv {
    cfg: EnvConfig,
    source: Box<dyn ObservationSource>,
    obs_space: Space,
    action_space: BoxSpace,
    obs_low: Vec<f32>,
    obs_high: Vec<f32>,
    ik: IkSolver,
    rng: EnvRng,
    guard: EpisodeGuard,
    scene: Option<Scene>,
    episode: Option<Episode>,
    last_obs: Vec<f32>,
    steps: usize,
    potential: f64,
    goal: Option<Arc<dyn GoalRelabel>>,
}

impl std::fmt::Debug for SimEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimEnv")
            .field("task", &self.cfg.task)
            .field("source", &self.source.name())
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl SimEnv {
    /// An environment with a built-in observation mode.
    pub fn new(cfg: EnvConfig, mode: ObsMode) -> Result<Self> {
        let source: Box<dyn ObservationSource> = match mode {
            ObsMode::Gt => Box::new(GtSource {
                root_pose: cfg.root_pose_obs,
                object_pose: cfg.object_pose_obs,
                links: cfg.link_obs,
            }),
        };
        Self::with_source(cfg, source)
    }

    /// An environment whose object observation comes from `source` (the extension point for
    /// camera-based modes).
    pub fn with_source(cfg: EnvConfig, source: Box<dyn ObservationSource>) -> Result<Self> {
        cfg.scene.validate()?;
        if cfg.max_episode_steps == 0 {
            return Err(OrigamiError::invalid(
                "env: max_episode_steps must be at least 1",
            ));
        }
        if !(cfg.max_step_m.is_finite() && cfg.max_step_m > 0.0) {
            return Err(OrigamiError::invalid(format!(
                "env: max_step_m = {}",
                cfg.max_step_m
            )));
        }
        if !(cfg.approach_shaping.is_finite() && cfg.approach_shaping >= 0.0) {
            return Err(OrigamiError::invalid(format!(
                "env: approach_shaping = {} (a weight >= 0 per metre)",
                cfg.approach_shaping
            )));
        }
        if !(0.0..=1.0).contains(&cfg.shaping_gamma) {
            return Err(OrigamiError::invalid(format!(
                "env: shaping_gamma = {} (a discount in [0, 1])",
                cfg.shaping_gamma
            )));
        }
        cfg.placement.validate()?;
        let object = cfg.task.object();
        let arm = So101::new();
        let (mut low, mut high) = so101::arm_bounds(&cfg.workspace_m);
        let (slo, shi) = source.bounds(&object);
        low.extend(slo);
        high.extend(shi);
        let obs_space = Space::Box(BoxSpace::new(low.clone(), high.clone())?);
        let goal = source.goal_displacement(&object).map(|slot| {
            // Kept at its target, the root's displacement (after Δq) is no part of the slot.
            let len = if cfg.hindsight_keep_root {
                object.dof()
            } else {
                slot.len
            };
            Arc::new(task::ObjectGoal {
                task: cfg.task,
                reward: cfg.training_reward,
                root: object.root,
                dof: object.dof(),
                links: object.links.len(),
                slot: (so101::ARM_OBS_LEN, len),
                angles: slot.angles.into_iter().filter(|&k| k < len).collect(),
                terminates: cfg.terminate_on_success,
                keep_root: cfg.hindsight_keep_root,
            }) as Arc<dyn GoalRelabel>
        });
        let ik_cfg = IkConfig {
            max_step_m: cfg.max_step_m,
            iterations: cfg.ik_iterations,
            ..IkConfig::default()
        };
        Ok(Self {
            action_space: BoxSpace::cube(3, -1.0, 1.0)?,
            obs_space,
            obs_low: low,
            obs_high: high,
            ik: IkSolver::new(arm, ik_cfg)?,
            rng: env_rng(0),
            guard: EpisodeGuard::new(),
            scene: None,
            episode: None,
            last_obs: Vec::new(),
            steps: 0,
            potential: 0.0,
            goal,
            source,
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The scene of the current episode (None before the first reset).
    pub fn scene(&self) -> Option<&Scene> {
        self.scene.as_ref()
    }

    /// The current episode's start and goal (None before the first reset).
    pub fn episode(&self) -> Option<&Episode> {
        self.episode.as_ref()
    }

    /// Steps taken in the current episode.
    pub fn elapsed_steps(&self) -> usize {
        self.steps
    }

    fn observe(&mut self) -> Result<Vec<f32>> {
        let (Some(scene), Some(episode)) = (&self.scene, &self.episode) else {
            return Err(OrigamiError::Env("observe before reset".into()));
        };
        let mut out = Vec::with_capacity(self.obs_low.len());
        let tool = scene.tool_pose().translation.vector;
        so101::push_arm(scene.arm_q(), scene.arm_qvel(), &tool, &mut out);
        self.source
            .observe(scene, episode, &mut self.rng, &mut out)?;
        if out.len() != self.obs_low.len() {
            return Err(OrigamiError::Env(format!(
                "observation source {} wrote {} values, its bounds say {}",
                self.source.name(),
                out.len() - so101::ARM_OBS_LEN,
                self.obs_low.len() - so101::ARM_OBS_LEN
            )));
        }
        // Bounds are a contract: a value outside (a link pushed off the table) is clipped.
        so101::clip_observation(&mut out, &self.obs_low, &self.obs_high);
        Ok(out)
    }

    /// The approach shaping's potential of the current state (0 when shaping is off).
    fn potential_of(&self) -> f64 {
        let (Some(scene), Some(episode)) = (&self.scene, &self.episode) else {
            return 0.0;
        };
        if self.cfg.approach_shaping <= 0.0 {
            return 0.0;
        }
        let target = crate::ScriptedPolicy::contact_point(self).unwrap_or_else(|| {
            let coms = scene.object_link_coms();
            let worst = coms
                .iter()
                .zip(&episode.goal_link_coms)
                .map(|(a, b)| (a - b).norm())
                .enumerate()
                .fold(
                    (0, f64::MIN),
                    |best, (i, e)| if e > best.1 { (i, e) } else { best },
                )
                .0;
            coms[worst]
        });
        let tool = scene.tool_pose().translation.vector;
        -self.cfg.approach_shaping * (tool - target.coords).norm()
    }

    fn info(&self, score: &Score, scene: &Scene, episode: &Episode) -> Info {
        let root = scene.object().root;
        let q = scene.object_configuration();
        let coms = scene.object_link_coms();
        let goal = self.goal.is_some().then(|| GoalState {
            achieved: task::ObjectState {
                q: &q,
                coms: &coms,
                root_rotation: &scene.object_link_pose(root).rotation,
            }
            .to_goal_vector(),
            desired: task::ObjectState {
                q: &episode.goal_q,
                coms: &episode.goal_link_coms,
                root_rotation: &episode.goal_link_poses[root].rotation,
            }
            .to_goal_vector(),
        });
        let mut info = Info {
            success: score.success,
            true_q: Some(q),
            goal,
            ..Info::default()
        };
        info.set_extra("max_link_error_m", score.max_link_error_m);
        info.set_extra("root_position_error_m", score.root_position_error_m);
        info.set_extra("root_angle_error_rad", score.root_angle_error_rad);
        info.set_extra("joint_error", score.joint_error);
        for (l, c) in coms.iter().enumerate() {
            info.set_extra(format!("link{l}_x_m"), c.x);
            info.set_extra(format!("link{l}_y_m"), c.y);
            info.set_extra(format!("link{l}_z_m"), c.z);
        }
        info
    }

    /// The tool displacement for a clipped action, kept inside the workspace box.
    fn command(&self, scene: &Scene, action: &[f32]) -> Vector3<f64> {
        let p = scene.tool_pose().translation.vector;
        let mut want = self.cfg.tool_control().target(&p, action);
        // Over an object the fingertip may press on it (1 mm) but not through it: a kinematic
        // arm would crush the object into the table, a real one stalls.
        if let Some(floor) = scene.fingertip_floor_m(want.x, want.y) {
            let floor = floor - 0.001;
            if p.z >= floor - 0.002 {
                want.z = want.z.max(floor);
            }
        }
        want - p
    }
}

impl Env for SimEnv {
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Observation, Info)> {
        // A reset that fails below leaves no episode to step: the old one's scene may already
        // be half replaced (a camera source takes the new goal first).
        self.guard = EpisodeGuard::new();
        if let Some(s) = seed {
            self.rng = env_rng(s);
        }
        let (object, scene_cfg) =
            randomise(&self.cfg.task.object(), &self.cfg.scene, &mut self.rng);
        let home = home_q();
        // Build at the goal, let the source see it, then pose the start.
        let origin = nalgebra::Isometry3::identity();
        let zeros = vec![0.0; object.dof()];
        let probe = Scene::new(&object, &scene_cfg, &origin, &zeros, &home)?;
        let local_coms: Vec<Point3<f64>> = (0..object.links.len())
            .map(|l| probe.object_link_local_com(l))
            .collect();
        drop(probe);
        let episode = task::sample_episode(
            self.cfg.task,
            &object,
            &local_coms,
            &self.cfg.placement,
            &mut self.rng,
        )?;
        let mut scene = Scene::new(
            &object,
            &scene_cfg,
            &episode.root_pose,
            &episode.goal_q,
            &home,
        )?;
        self.source.reset(&mut scene, &episode, &mut self.rng)?;
        scene.set_object_state(&episode.root_pose, &episode.start_q)?;
        scene.set_arm_q(&home)?;
        self.ik.hold_orientation(scene.tool_pose().rotation);
        let score = task::score(&scene, &episode);
        let info = self.info(&score, &scene, &episode);
        self.scene = Some(scene);
        self.episode = Some(episode);
        self.steps = 0;
        self.potential = self.potential_of();
        let obs = self.observe()?;
        self.last_obs = obs.clone();
        self.guard.start();
        Ok((Observation::Vector(obs), info))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        self.guard.check_step(&self.action_space, action)?;
        let a = self.action_space.clip(action);
        let (Some(scene), Some(_)) = (&self.scene, &self.episode) else {
            return Err(OrigamiError::Env("step before reset".into()));
        };
        let delta = self.command(scene, &a);
        let q = *scene.arm_q();
        let mut q_next = [0.0; NUM_JOINTS];
        self.ik.step(&q, &delta, &mut q_next)?;
        let scene = self.scene.as_mut().expect("checked above");
        let blow_up = scene.step(&q_next)?;
        self.steps += 1;
        let episode = self.episode.as_ref().expect("checked above");
        let scene = self.scene.as_ref().expect("checked above");
        let truncated_by_time = self.steps >= self.cfg.max_episode_steps;
        // A link pushed off the table is a real state, not a broken one: the episode is
        // truncated there with its true observation and reward (a termination would make
        // pushing the object off pay, against the knives' negative rewards).
        let off_table = matches!(blow_up, Some(BlowUp::OffTable(_)));
        let step = if let Some(b) = blow_up.filter(|_| !off_table) {
            // The state is not to be trusted: the last good observation, no reward, truncated.
            let mut info = Info {
                blow_up: true,
                ..Info::default()
            };
            info.set_extra(format!("blow_up_{}", b.name()), 1.0);
            Step {
                obs: Observation::Vector(self.last_obs.clone()),
                reward: 0.0,
                terminated: false,
                truncated: true,
                info,
            }
        } else {
            let score = task::score(scene, episode);
            let mut info = self.info(&score, scene, episode);
            let terminated = score.success && self.cfg.terminate_on_success;
            let mut reward = score.reward_of(self.cfg.training_reward);
            if self.cfg.approach_shaping > 0.0 {
                // A terminal state's potential is zero, so success is not taxed; hindsight
                // copies that end elsewhere need the potential all the same.
                let reached = self.potential_of();
                let next = if terminated { 0.0 } else { reached };
                reward += self.cfg.shaping_gamma * next - self.potential;
                self.potential = next;
                info.set_extra(
                    origami_core::env::SHAPING_NEXT,
                    self.cfg.shaping_gamma * reached,
                );
            }
            if self.cfg.approach_shaping > 0.0 || self.cfg.training_reward != TrainingReward::Paper
            {
                info.set_extra(origami_core::env::TASK_REWARD, score.reward);
            }
            if off_table {
                info.set_extra(origami_core::env::OFF_TABLE, 1.0);
            }
            let obs = self.observe()?;
            self.last_obs.clone_from(&obs);
            Step {
                obs: Observation::Vector(obs),
                reward,
                terminated,
                truncated: truncated_by_time || off_table,
                info,
            }
        };
        self.guard.record(step.terminated, step.truncated);
        Ok(step)
    }

    fn goal_relabel(&self) -> Option<Arc<dyn GoalRelabel>> {
        self.goal.clone()
    }
}
