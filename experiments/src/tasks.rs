//! The simulated tasks as the training, evaluation and rendering binaries build them: one
//! place that turns a task name and an observation mode into an environment.

use crate::train_cli::{RunDefaults, extra_flag};
use origami_core::env::Env;
use origami_core::{OrigamiError, Result};
use origami_rl::{Demonstrator, Sac, SacConfig};
use origami_sim::env::Placement;
use origami_sim::{EnvConfig, PlacementKind, ScriptedPolicy, SimEnv, Task, TrainingReward};
use std::path::{Path, PathBuf};

/// Seed of the demonstration every camera-based model is discovered from: one recording per
/// object (cached on disk by origami-sim), whatever the run's seed, as a user would record
/// one demonstration of an object and reuse it.
pub const DEMO_SEED: u64 = 0;

/// The environment of `task` observed through `obs` (`gt`, `origami`, `keypoints`), with the
/// paper's reward and observation.
pub fn make_env(task: Task, obs: &str) -> Result<SimEnv> {
    make_env_with(task, obs, EnvOptions::PAPER)
}

/// The approach shaping of a training run (origami-sim's `EnvConfig::approach_shaping` and
/// `shaping_gamma`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaping {
    /// Weight per metre; 0 is the paper's reward.
    pub weight: f64,
    /// Discount of the potential difference.
    pub gamma: f64,
}

impl Shaping {
    /// No shaping: the paper's reward.
    pub const OFF: Shaping = Shaping {
        weight: 0.0,
        gamma: origami_sim::env::SHAPING_GAMMA,
    };
    /// The discount of shaped runs saved before `shaping_gamma` existed (SAC's γ, the
    /// default then and now).
    pub const LEGACY_GAMMA: f64 = 0.99;
}

/// Where a run's environment departs from the paper's: the training reward, its approach
/// shaping and the root's displacement from its target in the observation (all saved in the
/// run's `run.json`, so that resuming and `evaluate` rebuild the same environment).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvOptions {
    /// Approach shaping of the training reward.
    pub shaping: Shaping,
    /// origami-sim's `EnvConfig::root_pose_obs`: the root's planar displacement (dx, dy,
    /// dyaw) from its target in the observation.
    pub root_pose_obs: bool,
    /// origami-sim's `EnvConfig::link_obs`: every link relative to the fingertip in the
    /// observation.
    pub link_obs: bool,
    /// origami-sim's `EnvConfig::hindsight_keep_root`: hindsight goals keep the root at the
    /// episode's target.
    pub hindsight_keep_root: bool,
    /// origami-sim's `EnvConfig::training_reward`: the reward learnt from, before shaping.
    pub reward: TrainingReward,
    /// origami-sim's `Placement::near_goal_fraction`: the share of training episodes with a
    /// goal near their start (a curriculum; evaluations never have it).
    pub near_goals: f64,
    /// Where the object's root lies on each reset (origami-sim's [`PlacementKind`]): random
    /// (ours, the default) or fixed (the paper's setting). Evaluations keep it: it is the
    /// task, not a curriculum.
    pub placement: PlacementKind,
}

impl EnvOptions {
    /// The paper's reward and observation, on our random placement (the default).
    pub const PAPER: EnvOptions = EnvOptions {
        shaping: Shaping::OFF,
        root_pose_obs: false,
        link_obs: false,
        hindsight_keep_root: false,
        reward: TrainingReward::Paper,
        near_goals: 0.0,
        placement: PlacementKind::Random,
    };

    /// These options as a run saves them in `run.json`'s extras (the keys `evaluate`,
    /// `--resume` and the policy loaders read back).
    pub fn extras(&self) -> std::collections::BTreeMap<String, serde_json::Value> {
        [
            ("approach_shaping", serde_json::json!(self.shaping.weight)),
            ("shaping_gamma", serde_json::json!(self.shaping.gamma)),
            ("root_pose_obs", serde_json::json!(self.root_pose_obs)),
            ("link_obs", serde_json::json!(self.link_obs)),
            (
                "hindsight_keep_root",
                serde_json::json!(self.hindsight_keep_root),
            ),
            ("training_reward", serde_json::json!(self.reward.name())),
            ("near_goal_fraction", serde_json::json!(self.near_goals)),
            ("placement", serde_json::json!(self.placement.name())),
        ]
        .map(|(k, v)| (k.to_owned(), v))
        .into()
    }

    /// The environment a run with these options is evaluated on: the same observation, the
    /// paper's task distribution (no near goals). The reward stays: evaluations sum the
    /// paper's `task_reward` whatever the training reward.
    pub fn evaluated(self) -> EnvOptions {
        EnvOptions {
            near_goals: 0.0,
            ..self
        }
    }
}

/// [`make_env`] with the departures `opts`.
pub fn make_env_with(task: Task, obs: &str, opts: EnvOptions) -> Result<SimEnv> {
    let mut cfg = EnvConfig::new(task);
    cfg.approach_shaping = opts.shaping.weight;
    cfg.shaping_gamma = opts.shaping.gamma;
    cfg.root_pose_obs = opts.root_pose_obs;
    cfg.link_obs = opts.link_obs;
    cfg.hindsight_keep_root = opts.hindsight_keep_root;
    cfg.training_reward = opts.reward;
    cfg.placement = Placement::of_kind(task, opts.placement);
    cfg.placement.near_goal_fraction = opts.near_goals;
    origami_sim::perception::make_env(cfg, obs, DEMO_SEED)
}

/// Which of origami-sim's scripted policies demonstrates (`--demo-policy`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoPolicy {
    /// `ScriptedPolicy::memoryless`: the same pushes as a function of the state alone, which
    /// a policy without memory can imitate (ruler 71% on seeds 0..99 and 100..199).
    #[default]
    Memoryless,
    /// `ScriptedPolicy::new`: the phased policy with timers and held choices (ruler 62%); the
    /// demonstrator of the runs before `--demo-policy` existed.
    Scripted,
    /// `ScriptedPolicy::smooth`: the memoryless pushes with an approach continuous in the
    /// state, so a regression does not blur phase switches into opposing actions.
    Smooth,
}

/// origami-sim's scripted policy (ground truth and IK) as the demonstrator of a SAC run's
/// first `demo_steps` steps: one policy per training environment, each reading its own
/// environment's true state whatever the observation mode.
#[derive(Debug, Default)]
pub struct ScriptedDemonstrator {
    kind: DemoPolicy,
    policies: Vec<ScriptedPolicy>,
}

impl ScriptedDemonstrator {
    /// A demonstrator acting with `kind`.
    pub fn new(kind: DemoPolicy) -> Self {
        Self {
            kind,
            policies: Vec::new(),
        }
    }
}

impl Demonstrator<SimEnv> for ScriptedDemonstrator {
    fn act(&mut self, env_index: usize, env: &SimEnv, first_step: bool) -> Result<Vec<f32>> {
        let make = match self.kind {
            DemoPolicy::Memoryless => ScriptedPolicy::memoryless,
            DemoPolicy::Scripted => ScriptedPolicy::new,
            DemoPolicy::Smooth => ScriptedPolicy::smooth,
        };
        if self.policies.len() <= env_index {
            self.policies.resize_with(env_index + 1, make);
        }
        let policy = &mut self.policies[env_index];
        if first_step {
            policy.reset();
        }
        Ok(policy.act(env).to_vec())
    }
}

/// The SAC budget of `knife_sac` (and the base of `ruler_sac`'s): within 30 minutes on a
/// 2-core laptop. The update is the bottleneck (88 per second on one quiet core here, about
/// 50 under load): 500k environment steps at one update per 8 steps are 62.5k updates, 12 to
/// 21 minutes, plus the environment steps and the evaluations.
pub fn sac_defaults() -> SacConfig {
    SacConfig {
        total_steps: 500_000,
        env_steps_per_update: 8,
        ..SacConfig::default()
    }
}

/// `knife_sac`'s defaults: the paper's environment on [`sac_defaults`].
pub fn knife_defaults() -> RunDefaults {
    RunDefaults::paper(sac_defaults())
}

/// `ruler_sac`'s defaults, the project's main job: the ruler recipe of the README ("The
/// ruler"), on which the paper's environment never solves an episode within this budget.
/// The sparse reward (-1 per unsolved step) with 4 hindsight goals per step that keep the
/// root at its target, 5-step returns, the root's displacement observed, the root at one
/// pose, and jump-start roll-ins by the memoryless expert paced by success (a cap of 250
/// steps that falls by 25 whenever a third of 100 training episodes succeed). One update
/// per 4 environment steps, not the README runs' 2 nor [`sac_defaults`]' 8: at 8 the run
/// solved 0.24-0.30 of its final episodes, at 4 0.72 (seed 1, docs/RESULTS.md session 24);
/// the buffer holds all of its rows (5 per environment step); 20-episode evaluations every
/// 50k steps (every 25k in the README runs).
pub fn ruler_defaults() -> RunDefaults {
    let sac = SacConfig {
        env_steps_per_update: 4,
        eval_interval: 50_000,
        eval_episodes: 20,
        checkpoint_interval: 50_000,
        guide_horizon: 250,
        guide_steps: 5_000_000,
        guide_success: 0.33,
        her_future_goals: 4,
        buffer_size: 2_500_000,
        n_step: 5,
        ..sac_defaults()
    };
    RunDefaults {
        sac,
        reward: TrainingReward::Sparse,
        placement: PlacementKind::Fixed,
        root_pose: true,
        hindsight_keep_root: true,
    }
}

/// A saved SAC policy with what it observes and where its object lies, as the tools that
/// replay a checkpoint (`rollout`, `render_episode`) rebuild its environment.
pub struct TaskPolicy {
    /// The deterministic policy.
    pub sac: Sac,
    /// The observation mode it was trained on (`gt`, `origami`, `keypoints`).
    pub obs: String,
    /// Its observation and root placement over the paper's environment (the training reward
    /// and its shaping are left out: replays score the paper's reward).
    pub opts: EnvOptions,
    path: PathBuf,
}

/// The observation and root placement saved in a run's `run.json` or checkpoint extras
/// (`file` names it in errors), over the paper's environment: what `evaluate` and the
/// replaying tools rebuild. Absent keys are runs from before them (off, random).
pub fn saved_env_options(
    extra: &std::collections::BTreeMap<String, serde_json::Value>,
    file: &Path,
) -> Result<EnvOptions> {
    Ok(EnvOptions {
        root_pose_obs: extra_flag(extra.get("root_pose_obs"), file, "root_pose_obs")?,
        link_obs: extra_flag(extra.get("link_obs"), file, "link_obs")?,
        placement: saved_placement(extra, file)?,
        ..EnvOptions::PAPER
    })
}

/// The SAC policy of the checkpoint or run directory `path`, checked to have been trained on
/// `task` (a bad input error naming the path and the task it was trained on otherwise).
pub fn load_task_policy(path: &Path, task: Task) -> Result<TaskPolicy> {
    if !path.exists() {
        return Err(OrigamiError::invalid(format!(
            "--policy {}: not random, scripted or an existing checkpoint directory",
            path.display()
        )));
    }
    let (sac, meta) = origami_rl::load_policy(path)?;
    let field = |k: &str| meta.extra.get(k).and_then(|v| v.as_str()).unwrap_or("");
    if field("task") != task.name() {
        return Err(OrigamiError::invalid(format!(
            "checkpoint {} was trained on task {:?}, not {:?}",
            path.display(),
            field("task"),
            task.name()
        )));
    }
    if field("obs").is_empty() {
        return Err(OrigamiError::bad_file(
            path,
            Some("extra.obs"),
            "the checkpoint does not name its observation mode",
        ));
    }
    Ok(TaskPolicy {
        obs: field("obs").to_owned(),
        opts: saved_env_options(&meta.extra, path)?,
        sac,
        path: path.to_path_buf(),
    })
}

impl TaskPolicy {
    /// Checks that `obs` is the observation mode the policy was trained on.
    fn check_obs(&self, obs: &str) -> Result<()> {
        if self.obs == obs {
            return Ok(());
        }
        Err(OrigamiError::invalid(format!(
            "checkpoint {} observes {:?}, not {obs:?}: pass --obs {}",
            self.path.display(),
            self.obs,
            self.obs
        )))
    }

    /// Checks that the policy can act in `env`, observed through `obs`: its own observation
    /// mode, root placement and observation width (each a bad input error naming the
    /// checkpoint, what differs and the flag that fixes it).
    pub fn check_fits(&self, obs: &str, env: &SimEnv) -> Result<()> {
        self.check_obs(obs)?;
        let path = self.path.display();
        let task = env.config().task;
        let placement = self.opts.placement;
        let (have, want) = (&env.config().placement, Placement::of_kind(task, placement));
        if (have.x_m, have.y_m, have.yaw_rad) != (want.x_m, want.y_m, want.yaw_rad) {
            return Err(OrigamiError::invalid(format!(
                "checkpoint {path} was trained with its object's root placed {}: pass --placement {}",
                placement.name(),
                placement.name()
            )));
        }
        let dim = env.observation_space().flat_dim().unwrap_or(0);
        let act = env.action_space().dim();
        if dim != self.sac.obs_dim() || self.sac.act_dim() != act {
            let cfg = env.config();
            let (root, links) = (self.opts.root_pose_obs, self.opts.link_obs);
            let why = if (cfg.root_pose_obs, cfg.link_obs) != (root, links) {
                format!("it was trained with --root-pose={root} --link-obs={links}")
            } else {
                "saved before the observation changed?".to_owned()
            };
            return Err(OrigamiError::invalid(format!(
                "checkpoint {path}: a policy of {} -> {} values cannot act in {} {obs} ({dim} -> {act} values; {why})",
                self.sac.obs_dim(),
                self.sac.act_dim(),
                task.name(),
            )));
        }
        Ok(())
    }
}

/// The environment flags of the tools that replay a policy (`rollout`, `render_episode`):
/// each left out is taken from a checkpoint's saved run, or is the paper's for the built-in
/// policies.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ReplayEnvArgs {
    /// Observation mode: gt, origami or keypoints [default: a checkpoint's own; gt otherwise].
    #[arg(long)]
    pub obs: Option<String>,
    /// Append the root's planar displacement to the observation; `--root-pose=false` leaves
    /// it out [default: as a checkpoint was trained; off otherwise].
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    pub root_pose: Option<bool>,
    /// Append every link relative to the fingertip to the observation (`gt`, `origami`)
    /// [default: as a checkpoint was trained; off otherwise].
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    pub link_obs: Option<bool>,
    /// Where the object's root lies: random (anywhere, any heading) or fixed (one pose, the
    /// paper's setting) [default: a checkpoint's own; random otherwise]; a checkpoint is
    /// refused on any but its own.
    #[arg(long)]
    pub placement: Option<PlacementKind>,
}

impl ReplayEnvArgs {
    /// The environment of `task` these flags ask for, with what they leave out from
    /// `policy`'s saved run; checked to fit `policy` (its observation mode before anything is
    /// built, since `origami` and `keypoints` record and discover a model first).
    pub fn make_env(&self, task: Task, policy: Option<&TaskPolicy>) -> Result<ReplayEnv> {
        let saved = policy.map_or(EnvOptions::PAPER, |p| p.opts);
        let obs = self
            .obs
            .clone()
            .or_else(|| policy.map(|p| p.obs.clone()))
            .unwrap_or_else(|| "gt".to_owned());
        if let Some(p) = policy {
            p.check_obs(&obs)?;
        }
        let opts = EnvOptions {
            root_pose_obs: self.root_pose.unwrap_or(saved.root_pose_obs),
            link_obs: self.link_obs.unwrap_or(saved.link_obs),
            placement: self.placement.unwrap_or(saved.placement),
            ..EnvOptions::PAPER
        };
        let env = make_env_with(task, &obs, opts)?;
        if let Some(p) = policy {
            p.check_fits(&obs, &env)?;
        }
        Ok(ReplayEnv { env, obs, opts })
    }
}

/// The environment a replaying tool built, and what it was built with (for its report).
pub struct ReplayEnv {
    /// The environment.
    pub env: SimEnv,
    /// Its observation mode.
    pub obs: String,
    /// Its observation and root placement over the paper's environment.
    pub opts: EnvOptions,
}

impl ReplayEnv {
    /// The observation mode, root displacement, link observation and placement as report
    /// keys (`obs`, `root_pose_obs`, `link_obs`, `placement`), as a run's extras name them.
    pub fn report_keys(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut m = serde_json::Map::new();
        m.insert("obs".into(), self.obs.clone().into());
        m.insert("root_pose_obs".into(), self.opts.root_pose_obs.into());
        m.insert("link_obs".into(), self.opts.link_obs.into());
        m.insert("placement".into(), self.opts.placement.name().into());
        m
    }
}

/// The root placement a run was trained with, from its `run.json` or checkpoint extras
/// (`file` names it in errors): random when absent (runs from before the key).
pub fn saved_placement(
    extra: &std::collections::BTreeMap<String, serde_json::Value>,
    file: &Path,
) -> Result<PlacementKind> {
    // Absent and null alike mean a run from before the key, as on resume.
    match extra.get("placement") {
        None | Some(serde_json::Value::Null) => Ok(PlacementKind::Random),
        Some(v) => {
            let name = v.as_str().ok_or_else(|| {
                OrigamiError::bad_file(file, Some("extra.placement"), "not a name")
            })?;
            PlacementKind::parse(name)
                .map_err(|e| OrigamiError::bad_file(file, Some("extra.placement"), e.to_string()))
        }
    }
}

/// A few hundred steps of SAC on `task` observed through `obs` (unshaped), written to `dir`:
/// a checkpoint that loads like a real run's, for tests and smoke runs of the tools that take
/// `--policy RUN_DIR`; it has no skill.
pub fn tiny_sac_run(task: Task, obs: &str, dir: &Path) -> Result<origami_rl::Summary> {
    tiny_sac_run_with(task, obs, EnvOptions::PAPER, dir)
}

/// [`tiny_sac_run`] on the environment departing from the paper's by `opts`, saved in the
/// run's extras under the keys `ruler_sac` writes (so that the tools check them alike).
pub fn tiny_sac_run_with(
    task: Task,
    obs: &str,
    opts: EnvOptions,
    dir: &Path,
) -> Result<origami_rl::Summary> {
    let cfg = SacConfig {
        seed: 3,
        total_steps: 200,
        num_envs: 1,
        hidden: vec![16, 16],
        batch_size: 16,
        buffer_size: 1000,
        learning_starts: 100,
        env_steps_per_update: 4,
        eval_interval: 200,
        eval_episodes: 1,
        final_eval_episodes: 1,
        log_interval: 100,
        checkpoint_interval: 200,
        ..SacConfig::default()
    };
    let mut extra = opts.extras();
    extra.insert("task".to_owned(), serde_json::json!(task.name()));
    extra.insert("obs".to_owned(), serde_json::json!(obs));
    let run_opts = origami_rl::RunOptions {
        resume: false,
        progress_bar: false,
        stop_after_steps: None,
        extra,
    };
    origami_rl::run(|_| make_env_with(task, obs, opts), &cfg, dir, &run_opts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use origami_rl::checkpoint::{self, Checkpoint};

    #[test]
    fn scripted_demonstrations_reach_the_knife_goal_inside_the_replay_buffer() {
        // Scripted knife-a episodes succeed (rollout --policy scripted: 1.00 on 100 seeds), so
        // a demonstration-only run must store terminal transitions carrying the +10 bonus.
        let cfg = SacConfig {
            seed: 5,
            total_steps: 300,
            demo_steps: 300,
            learning_starts: 300,
            num_envs: 2,
            hidden: vec![16],
            batch_size: 16,
            buffer_size: 1000,
            eval_interval: 0,
            final_eval_episodes: 1,
            ..SacConfig::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let mut expert = ScriptedDemonstrator::default();
        let s = origami_rl::run_with_demonstrator(
            |_| make_env(Task::KnifeA, "gt"),
            &cfg,
            dir.path(),
            &origami_rl::RunOptions::default(),
            Some(&mut expert),
        )
        .unwrap();
        let ck = Checkpoint::read(&checkpoint::find(dir.path()).unwrap(), true).unwrap();
        let mut arrays = ck.replay.unwrap();
        let path = dir.path().join("replay.bin");
        let terminated = arrays.take("terminated", &path).unwrap();
        let rewards = arrays.take("rewards", &path).unwrap();
        let ends: Vec<usize> = (0..terminated.len())
            .filter(|&k| terminated[k] > 0.5)
            .collect();
        assert!(
            !ends.is_empty() && s.episodes >= 1,
            "no demonstration succeeded"
        );
        assert!(ends.iter().all(|&k| rewards[k] > 9.0), "{rewards:?}");
        assert_eq!(expert.policies.len(), 2);
    }
}
