//! What the SAC binaries (`ruler_sac`, `knife_sac`, `evaluate`) share: the FORMATS.md §6
//! flags, the config they resolve to, the final table, and the evaluation command's core.
//! The binaries only build their environment and call [`train_main`] / [`evaluate_main`].

pub mod plot;

use crate::tasks::{EnvOptions, Shaping};
use clap::{Args, ValueEnum};
use origami_core::env::Env;
use origami_core::error::{OrigamiError, Result};
use origami_rl::{Backend, Demonstrator, EvalResult, RunOptions, SacConfig, Summary};
use origami_sim::{PlacementKind, Task, TrainingReward};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What the policy observes (FORMATS.md §6 `--obs`; `pixels` comes with the image baselines).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ObsMode {
    /// Ground-truth joint displacements (the oracle).
    Gt,
    /// Displacements estimated by the ORIGAMI estimator.
    Origami,
    /// Raw keypoint coordinates.
    Keypoints,
}

impl ObsMode {
    /// The flag's spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gt => "gt",
            Self::Origami => "origami",
            Self::Keypoints => "keypoints",
        }
    }
}

/// The training flags of `ruler_sac` and `knife_sac`; a flag given overrides the config file,
/// which overrides the binary's defaults.
#[derive(Args, Clone, Debug)]
pub struct TrainArgs {
    /// Observation mode [default: origami; with --resume, the run's own].
    #[arg(long, value_enum)]
    pub obs: Option<ObsMode>,
    /// Environment steps to train for; with --resume the run's new total, higher to run on
    /// or lower to stop earlier [default there: the run's own].
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed of the run.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory (default runs/TASK-OBS-sSEED).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Environments stepped together.
    #[arg(long)]
    pub num_envs: Option<usize>,
    /// SacConfig as TOML (keys left out keep the defaults).
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Continue the run in DIR from its checkpoint.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// Burn backend.
    #[arg(long, value_parser = parse_backend)]
    pub backend: Option<Backend>,
    /// Weight of the approach shaping of the training reward, per metre (origami-sim's
    /// `EnvConfig::approach_shaping`) [default: 0, the paper's reward; with --resume, the
    /// run's own]. `evaluate` always scores with the paper's reward.
    #[arg(long, value_name = "W")]
    pub shaping: Option<f64>,
    /// γ_s of the approach shaping, the discount of its potential difference (origami-sim's
    /// `EnvConfig::shaping_gamma`) [default: 0.99, SAC's γ, which leaves the optimal policies
    /// unchanged; 1 rewards plain progress toward the contact point, which a learner with
    /// γ < 1 values as a standing preference for being near it; with --resume, the run's own].
    #[arg(long, value_name = "G")]
    pub shaping_gamma: Option<f64>,
    /// Observe the root's planar displacement (dx, dy, dyaw) from its target besides the
    /// paper's observation (origami-sim's `EnvConfig::root_pose_obs`; ours); `--root-pose=false`
    /// turns it off [default: the binary's (ruler_sac: on, knife_sac: off); with --resume, the
    /// run's own].
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    pub root_pose: Option<bool>,
    /// Observe every link's centre of mass relative to the fingertip and its heading
    /// (origami-sim's `EnvConfig::link_obs`; ours; gt and origami, not keypoints) [default: off;
    /// with --resume, the run's own].
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    pub link_obs: Option<bool>,
    /// Hindsight goals ask for a later step's joint positions with the root kept at the
    /// episode's own target, the task's form, instead of the root where it then lay
    /// (origami-sim's `EnvConfig::hindsight_keep_root`; ours; needs `her_future_goals` > 0
    /// to matter); `=false` turns it off [default: the binary's (ruler_sac: on, knife_sac:
    /// off); with --resume, the run's own].
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    pub hindsight_keep_root: Option<bool>,
    /// The reward learnt from: `paper` (§IV-A-c), `links` (ours: minus the sum of every
    /// link's centre-of-mass distance from its target, plus the success bonus; the knives'
    /// paper reward, for the ruler too) or `sparse` (ours: -1 per unsolved step, 0 solved)
    /// [default: the binary's (ruler_sac: sparse, knife_sac: paper); with --resume, the run's
    /// own]. Evaluations always score the paper's reward.
    #[arg(long, value_name = "paper|links|sparse", value_parser = parse_reward)]
    pub reward: Option<TrainingReward>,
    /// Share of training episodes whose goal lies near their start, each joint within 0.05
    /// of its range (origami-sim's `Placement::near_goal_fraction`: a curriculum of goals
    /// that random pushes can reach; ours) [default: 0; with --resume, the run's own].
    /// Periodic and final evaluations, and `evaluate`, keep the paper's goals.
    #[arg(long, value_name = "P")]
    pub near_goals: Option<f64>,
    /// Where the object's root lies on each reset: `random` (anywhere in reach, any heading;
    /// ours) or `fixed` (always one pose, the paper's setting, whose observation has no
    /// object location to find it by) [default: the binary's (ruler_sac: fixed, knife_sac:
    /// random); with --resume, the run's own].
    /// Evaluations, and `evaluate`, keep the run's.
    #[arg(long, value_name = "random|fixed")]
    pub placement: Option<PlacementKind>,
    /// Environment steps at the start whose actions come from the scripted expert
    /// (`SacConfig::demo_steps`; ours, not the paper's) [default: 0].
    #[arg(long, value_name = "N")]
    pub demo_steps: Option<u64>,
    /// Environment steps after the demonstrations in which the policy acts and the scripted
    /// expert labels its states for behaviour cloning (`SacConfig::dagger_steps`, DAgger;
    /// ours) [default: 0].
    #[arg(long, value_name = "N")]
    pub dagger_steps: Option<u64>,
    /// Jump-start roll-ins (`SacConfig::guide_horizon`, JSRL; ours): each training episode's
    /// first h steps are acted by the scripted expert, h uniform from 0 to a cap that falls
    /// linearly from H to 0 over `--guide-steps` [default: the binary's (ruler_sac: 250,
    /// knife_sac: 0, none)]. Evaluations never have them.
    #[arg(long, value_name = "H")]
    pub guide_horizon: Option<usize>,
    /// Environment steps over which the roll-in cap of `--guide-horizon` falls to 0
    /// (`SacConfig::guide_steps`) [default: the binary's (ruler_sac: 5000000, knife_sac: 0)].
    #[arg(long, value_name = "N")]
    pub guide_steps: Option<u64>,
    /// Pace the roll-in cap by success (`SacConfig::guide_success`, JSRL's curriculum): it
    /// falls by a tenth of H each time 100 training episodes since it last fell succeeded at
    /// least this often [default: the binary's (ruler_sac: 0.33, knife_sac: 0, the linear
    /// schedule); with --resume, the run's own, and a paced run's new rate when given (the
    /// cap carries on)].
    #[arg(long, value_name = "RATE")]
    pub guide_success: Option<f64>,
    /// Behaviour cloning of the roll-in rows where the critics prefer the expert's action
    /// (`SacConfig::guide_bc_weight`, the Q-filter of Nair et al. 2018; ours) [default: 0].
    #[arg(long, value_name = "W")]
    pub guide_bc_weight: Option<f64>,
    /// The scripted expert of `--demo-steps`, `--dagger-steps` and `--guide-horizon`:
    /// memoryless (imitable: its action is a function of the state), smooth (memoryless with
    /// a continuous approach) or scripted (phased, with timers; the runs before this flag)
    /// [default: memoryless; with --resume, the run's own].
    #[arg(long, value_enum)]
    pub demo_policy: Option<crate::tasks::DemoPolicy>,
}

fn parse_backend(s: &str) -> std::result::Result<Backend, String> {
    s.parse::<Backend>().map_err(|e| e.to_string())
}

fn parse_reward(s: &str) -> std::result::Result<TrainingReward, String> {
    TrainingReward::parse(s).map_err(|e| e.to_string())
}

/// What a new run of one binary takes where its flags and `--config` file are silent: the
/// binary's recipe. A resumed run keeps its own instead.
#[derive(Clone, Debug, PartialEq)]
pub struct RunDefaults {
    /// The SAC config under the `--config` file.
    pub sac: SacConfig,
    /// `--reward`.
    pub reward: TrainingReward,
    /// `--placement`.
    pub placement: PlacementKind,
    /// `--root-pose`.
    pub root_pose: bool,
    /// `--hindsight-keep-root`.
    pub hindsight_keep_root: bool,
}

impl RunDefaults {
    /// The paper's environment (its reward, the root anywhere in reach, no added
    /// observations) under `sac`.
    pub fn paper(sac: SacConfig) -> Self {
        Self {
            sac,
            reward: TrainingReward::Paper,
            placement: PlacementKind::Random,
            root_pose: false,
            hindsight_keep_root: false,
        }
    }
}

impl TrainArgs {
    /// These flags with `d`'s values where a new run's flags are silent; a resumed run's
    /// flags are left as given, since it keeps its own.
    pub fn with_defaults(&self, d: &RunDefaults) -> Self {
        let mut a = self.clone();
        if a.resume.is_none() {
            a.reward = a.reward.or(Some(d.reward));
            a.placement = a.placement.or(Some(d.placement));
            a.root_pose = a.root_pose.or(Some(d.root_pose));
            a.hindsight_keep_root = a.hindsight_keep_root.or(Some(d.hindsight_keep_root));
        }
        a
    }

    /// The run's config: `defaults`, then the `--config` file, then the flags.
    pub fn resolve_config(&self, defaults: SacConfig) -> Result<SacConfig> {
        let mut cfg = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| OrigamiError::bad_file(path, None, format!("cannot read: {e}")))?;
                // Keys the file leaves out keep the binary's defaults, not SacConfig's.
                let mut table: toml::Table = toml::from_str(&defaults.to_toml()?)
                    .map_err(|e| OrigamiError::Numerical(format!("defaults as TOML: {e}")))?;
                let file: toml::Table = toml::from_str(&text).map_err(|e| {
                    OrigamiError::bad_file(
                        path,
                        None,
                        format!(
                            "invalid TOML: {}",
                            origami_rl::config::toml_error_line(&text, &e)
                        ),
                    )
                })?;
                table.extend(file);
                let cfg: SacConfig = table.try_into().map_err(|e: toml::de::Error| {
                    OrigamiError::bad_file(
                        path,
                        None,
                        format!(
                            "invalid config: {}",
                            origami_rl::config::toml_error_line("", &e)
                        ),
                    )
                })?;
                cfg
            }
            None => defaults,
        };
        if let Some(v) = self.steps {
            cfg.total_steps = v;
        }
        if let Some(v) = self.seed {
            cfg.seed = v;
        }
        if let Some(v) = self.num_envs {
            cfg.num_envs = v;
        }
        if let Some(v) = self.backend {
            cfg.backend = v;
        }
        if let Some(v) = self.demo_steps {
            cfg.demo_steps = v;
        }
        if let Some(v) = self.dagger_steps {
            cfg.dagger_steps = v;
        }
        if let Some(v) = self.guide_horizon {
            cfg.guide_horizon = v;
        }
        if let Some(v) = self.guide_steps {
            cfg.guide_steps = v;
        }
        if let Some(v) = self.guide_success {
            cfg.guide_success = v;
        }
        if let Some(v) = self.guide_bc_weight {
            cfg.guide_bc_weight = v;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// The config to train with: [`Self::resolve_config`] for a new run; for `--resume` the
    /// run's saved config with `--steps` (else its own budget) and `--guide-success` (a
    /// paced cap's new rate) applied. Any other flag or `--config` key that would change the
    /// saved config is refused: the run would go on with its own and ignore it.
    pub fn run_config(&self, defaults: SacConfig) -> Result<SacConfig> {
        let Some(dir) = &self.resume else {
            return self.resolve_config(defaults);
        };
        let path = dir.join("config.toml");
        if !path.exists() {
            // The run itself refuses a folder with no run, with its own message.
            return self.resolve_config(defaults);
        }
        let saved = SacConfig::from_toml_file(&path)?;
        let asked = self.resolve_config(saved.clone())?;
        let kept = SacConfig {
            total_steps: asked.total_steps,
            guide_success: asked.guide_success,
            ..saved.clone()
        };
        if asked != kept {
            let changed = asked.differences(&saved, &SacConfig::RESUMABLE_KEYS, "the run's")?;
            return Err(OrigamiError::invalid(format!(
                "--resume {} keeps the run's config ({}); only --steps and --guide-success change it on resume, not {}",
                dir.display(),
                path.display(),
                changed.join(", ")
            )));
        }
        Ok(kept)
    }

    /// The observation mode of the run: `--obs`, else (with `--resume`) the mode the run was
    /// started with, else `origami`. A resumed run must keep its mode: the checkpoint's
    /// networks and replay buffer were made for it.
    pub fn obs_mode(&self) -> Result<ObsMode> {
        let Some(run) = self.resumed_run()? else {
            return Ok(self.obs.unwrap_or(ObsMode::Origami));
        };
        let saved = run
            .named("obs", |name| <ObsMode as ValueEnum>::from_str(name, false))?
            .ok_or_else(|| {
                OrigamiError::bad_file(
                    &run.path,
                    Some("extra.obs"),
                    "the run does not name its observation mode",
                )
            })?;
        run.keep(
            self.obs,
            saved,
            "--obs",
            |m| m.name().to_owned(),
            |n| format!("that run observes {n}"),
        )
    }

    /// The approach shaping of the run: `--shaping` (with the current default discount),
    /// else (with `--resume`) the run's own, else none. A resumed run must keep it: its replay
    /// buffer holds shaped rewards. Runs from before the discount was saved used
    /// [`Shaping::LEGACY_GAMMA`].
    pub fn shaping(&self) -> Result<Shaping> {
        if let Some(w) = self.shaping
            && !(w.is_finite() && w >= 0.0)
        {
            return Err(OrigamiError::invalid(format!(
                "--shaping {w}: a weight >= 0 per metre"
            )));
        }
        if let Some(g) = self.shaping_gamma
            && !(0.0..=1.0).contains(&g)
        {
            return Err(OrigamiError::invalid(format!(
                "--shaping-gamma {g}: a discount in [0, 1]"
            )));
        }
        let Some(run) = self.resumed_run()? else {
            return Ok(Shaping {
                weight: self.shaping.unwrap_or(0.0),
                gamma: self.shaping_gamma.unwrap_or(Shaping::OFF.gamma),
            });
        };
        let saved = Shaping {
            weight: run.number("approach_shaping", 0.0)?,
            gamma: run.number("shaping_gamma", Shaping::LEGACY_GAMMA)?,
        };
        match (self.shaping, self.shaping_gamma) {
            (Some(given), _) if given != saved.weight => Err(OrigamiError::invalid(format!(
                "--shaping {given} cannot resume {}: that run was shaped with {}",
                run.dir.display(),
                saved.weight
            ))),
            (_, Some(given)) if given != saved.gamma => Err(OrigamiError::invalid(format!(
                "--shaping-gamma {given} cannot resume {}: that run's shaping discount is {}",
                run.dir.display(),
                saved.gamma
            ))),
            _ => Ok(saved),
        }
    }

    /// Whether the run observes the root's displacement: `--root-pose`, else (with
    /// `--resume`) the run's own (off for runs from before the flag). A resumed run must keep
    /// it: its networks take the observation's width.
    pub fn root_pose(&self) -> Result<bool> {
        self.kept_switch(
            self.root_pose,
            "root_pose_obs",
            "--root-pose",
            "does not observe the root's displacement",
        )
    }

    /// Whether the run observes every link relative to the fingertip: `--link-obs`, else
    /// (with `--resume`) the run's own (off for runs from before the flag). A resumed run
    /// must keep it, as [`Self::root_pose`].
    pub fn link_obs(&self) -> Result<bool> {
        self.kept_switch(
            self.link_obs,
            "link_obs",
            "--link-obs",
            "does not observe its links relative to the fingertip",
        )
    }

    /// Whether the run's hindsight goals keep the root at its target:
    /// `--hindsight-keep-root`, else (with `--resume`) the run's own (off for runs from before
    /// the flag). A resumed run must keep it: its replay buffer holds those goals.
    pub fn hindsight_keep_root(&self) -> Result<bool> {
        self.kept_switch(
            self.hindsight_keep_root,
            "hindsight_keep_root",
            "--hindsight-keep-root",
            "relabels the root's target too",
        )
    }

    /// A part of the environment switched on by `flag` (`given`): the flag for a new run
    /// (off when not given); the run's `extra.KEY` on resume, which the flag may repeat but
    /// not change (the run `lacks`, said of it, why it cannot be added).
    fn kept_switch(&self, given: Option<bool>, key: &str, flag: &str, lacks: &str) -> Result<bool> {
        let Some(run) = self.resumed_run()? else {
            return Ok(given.unwrap_or(false));
        };
        let saved = run.flag(key)?;
        match given {
            Some(true) if !saved => Err(OrigamiError::invalid(format!(
                "{flag} cannot resume {}: that run {lacks}",
                run.dir.display()
            ))),
            Some(false) if saved => Err(OrigamiError::invalid(format!(
                "{flag}=false cannot resume {}: that run was trained with {flag}",
                run.dir.display()
            ))),
            _ => Ok(saved),
        }
    }

    /// The training reward of the run: `--reward`, else (with `--resume`) the run's own
    /// (the paper's for runs from before the flag). A resumed run must keep it: its replay
    /// buffer holds those rewards.
    pub fn reward(&self) -> Result<TrainingReward> {
        let Some(run) = self.resumed_run()? else {
            return Ok(self.reward.unwrap_or_default());
        };
        let saved = run
            .named("training_reward", TrainingReward::parse)?
            .unwrap_or(TrainingReward::Paper);
        run.keep(
            self.reward,
            saved,
            "--reward",
            |r| r.name().to_owned(),
            |n| format!("that run learns from the {n} reward"),
        )
    }

    /// The run's scripted expert: `--demo-policy`, else (with `--resume`) the run's own, else
    /// the memoryless one (also for runs from before it was saved). A resumed run must keep
    /// it: its roll-ins and labels came from it.
    pub fn demo_policy(&self) -> Result<crate::tasks::DemoPolicy> {
        use clap::ValueEnum;
        let name = |p: crate::tasks::DemoPolicy| {
            p.to_possible_value()
                .map_or_else(String::new, |v| v.get_name().to_owned())
        };
        let Some(run) = self.resumed_run()? else {
            return Ok(self.demo_policy.unwrap_or_default());
        };
        let saved = run
            .named("demo_policy", |s| {
                crate::tasks::DemoPolicy::from_str(s, false)
            })?
            .unwrap_or_default();
        run.keep(self.demo_policy, saved, "--demo-policy", name, |n| {
            format!("that run's expert is {n}")
        })
    }

    /// The share of near goals of the run: `--near-goals`, else (with `--resume`) the
    /// run's own, else none. A resumed run must keep it, as its curve was made with it.
    pub fn near_goals(&self) -> Result<f64> {
        if let Some(p) = self.near_goals
            && !(0.0..=1.0).contains(&p)
        {
            return Err(OrigamiError::invalid(format!(
                "--near-goals {p}: a share of episodes in [0, 1]"
            )));
        }
        let Some(run) = self.resumed_run()? else {
            return Ok(self.near_goals.unwrap_or(0.0));
        };
        let saved = run.number("near_goal_fraction", 0.0)?;
        run.keep(
            self.near_goals,
            saved,
            "--near-goals",
            |p| p.to_string(),
            |n| format!("that run has {n}"),
        )
    }

    /// The root placement of the run: `--placement`, else (with `--resume`) the run's own
    /// (random for runs from before the flag). A resumed run must keep it: its replay buffer
    /// and curve were made on that task.
    pub fn placement(&self) -> Result<PlacementKind> {
        let Some(run) = self.resumed_run()? else {
            return Ok(self.placement.unwrap_or_default());
        };
        let saved = run
            .named("placement", PlacementKind::parse)?
            .unwrap_or_default();
        run.keep(
            self.placement,
            saved,
            "--placement",
            |p| p.name().to_owned(),
            |n| format!("that run's root placement is {n}"),
        )
    }

    /// The run's departures from the paper's environment: [`Self::shaping`],
    /// [`Self::root_pose`], [`Self::reward`] and [`Self::near_goals`].
    pub fn env_options(&self) -> Result<EnvOptions> {
        Ok(EnvOptions {
            shaping: self.shaping()?,
            root_pose_obs: self.root_pose()?,
            link_obs: self.link_obs()?,
            hindsight_keep_root: self.hindsight_keep_root()?,
            reward: self.reward()?,
            near_goals: self.near_goals()?,
            placement: self.placement()?,
        })
    }

    /// The task of the run, for a binary that trains the tasks `own` (the first its default):
    /// `given` (its task flag, spelt as typed by `flag`, as `--knife c`), else (with
    /// `--resume`) the run's own `extra.task`. A resumed run must keep its task, and be one
    /// of `own`: its checkpoint, replay buffer and determinism check were made on that
    /// task's environment, and any other fails only after the run has loaded, with a
    /// message that does not say why.
    pub fn task(
        &self,
        binary: &str,
        own: &[Task],
        given: Option<Task>,
        flag: impl Fn(Task) -> String,
    ) -> Result<Task> {
        let Some(run) = self.resumed_run()? else {
            return given
                .or_else(|| own.first().copied())
                .ok_or_else(|| OrigamiError::invalid(format!("{binary} trains no task")));
        };
        let saved = run.named("task", Task::parse)?.ok_or_else(|| {
            OrigamiError::bad_file(
                &run.path,
                Some("extra.task"),
                "the run does not name its task",
            )
        })?;
        if !own.contains(&saved) {
            let trainer = if saved == Task::Ruler {
                "ruler_sac"
            } else {
                "knife_sac"
            };
            return Err(OrigamiError::invalid(format!(
                "{binary} cannot resume {}: that run is {}, which {binary} does not train; resume it with {trainer}",
                run.dir.display(),
                saved.name()
            )));
        }
        match given {
            Some(g) if g != saved => Err(OrigamiError::invalid(format!(
                "{} cannot resume {}: that run is {}",
                flag(g),
                run.dir.display(),
                saved.name()
            ))),
            _ => Ok(saved),
        }
    }

    /// Refuses `--out` beside `--resume` when they name different folders: a resumed run
    /// goes on in its own directory, and would otherwise ignore `--out` without a word.
    pub fn check_out(&self) -> Result<()> {
        match (&self.resume, &self.out) {
            (Some(dir), Some(out)) if dir != out => Err(OrigamiError::invalid(format!(
                "--out {} cannot go with --resume {}: a resumed run goes on in its own directory; leave out --out",
                out.display(),
                dir.display()
            ))),
            _ => Ok(()),
        }
    }

    fn resumed_run(&self) -> Result<Option<SavedRun>> {
        let Some(dir) = &self.resume else {
            return Ok(None);
        };
        let path = dir.join("run.json");
        let json = origami_core::fsutil::read_json(&path)?;
        Ok(Some(SavedRun {
            dir: dir.clone(),
            path,
            json,
        }))
    }

    /// The run directory: `--resume DIR`, else `--out`, else `runs/TASK-OBS-sSEED`.
    pub fn run_dir(&self, task: &str, obs: ObsMode, seed: u64) -> PathBuf {
        self.resume
            .clone()
            .or_else(|| self.out.clone())
            .unwrap_or_else(|| PathBuf::from(format!("runs/{task}-{}-s{seed}", obs.name())))
    }
}

/// A run's `extra.KEY` flag read from `file` (its `run.json` or checkpoint): off when absent
/// (runs from before the key), a bad-file error naming the key when not a boolean (null too).
pub fn extra_flag(value: Option<&serde_json::Value>, file: &Path, key: &str) -> Result<bool> {
    match value {
        None => Ok(false),
        Some(v) => v.as_bool().ok_or_else(|| {
            OrigamiError::bad_file(file, Some(&format!("extra.{key}")), "not true or false")
        }),
    }
}

/// The `run.json` of a run being resumed.
struct SavedRun {
    dir: PathBuf,
    path: PathBuf,
    json: serde_json::Value,
}

impl SavedRun {
    /// `extra.KEY` as a number, `absent` when the run has no such key.
    fn number(&self, key: &str, absent: f64) -> Result<f64> {
        match &self.json["extra"][key] {
            serde_json::Value::Null => Ok(absent),
            v => v.as_f64().ok_or_else(|| {
                OrigamiError::bad_file(&self.path, Some(&format!("extra.{key}")), "not a number")
            }),
        }
    }

    /// `extra.KEY` as a name read by `parse`, None when the run has no such key.
    fn named<T, D: std::fmt::Display>(
        &self,
        key: &str,
        parse: impl FnOnce(&str) -> std::result::Result<T, D>,
    ) -> Result<Option<T>> {
        let at = format!("extra.{key}");
        match &self.json["extra"][key] {
            serde_json::Value::Null => Ok(None),
            v => {
                let name = v
                    .as_str()
                    .ok_or_else(|| OrigamiError::bad_file(&self.path, Some(&at), "not a name"))?;
                parse(name).map(Some).map_err(|e| {
                    OrigamiError::bad_file(
                        &self.path,
                        Some(&at),
                        format!("unknown name {name:?}: {e}"),
                    )
                })
            }
        }
    }

    /// What a resumed run keeps: its `saved` value, which `given` (the flag `flag`) may
    /// repeat; another value is refused as "FLAG V cannot resume DIR: " followed by what
    /// `says` makes of the saved value's name ("that run observes gt").
    fn keep<T: PartialEq + Copy>(
        &self,
        given: Option<T>,
        saved: T,
        flag: &str,
        name: impl Fn(T) -> String,
        says: impl Fn(&str) -> String,
    ) -> Result<T> {
        match given {
            Some(g) if g != saved => Err(OrigamiError::invalid(format!(
                "{flag} {} cannot resume {}: {}",
                name(g),
                self.dir.display(),
                says(&name(saved))
            ))),
            _ => Ok(saved),
        }
    }

    /// `extra.KEY` as a flag, off when the run has no such key.
    fn flag(&self, key: &str) -> Result<bool> {
        extra_flag(self.json["extra"].get(key), &self.path, key)
    }
}

/// Trains on `task` with environments from `make_env`, given the run's
/// [`TrainArgs::env_options`] (flags left out take `defaults`) for the training environments and their
/// [`EnvOptions::evaluated`] for the evaluation one (see [`origami_rl::run_with_envs`]),
/// printing the final table on stdout; `summary.json` lands in the run directory.
pub fn train_main<E: Env, F: Fn(EnvOptions) -> Result<E>>(
    args: &TrainArgs,
    task: &str,
    defaults: &RunDefaults,
    make_env: F,
    demonstrator: Option<&mut dyn Demonstrator<E>>,
) -> Result<Summary> {
    args.check_out()?;
    let args = &args.with_defaults(defaults);
    let cfg = args.run_config(defaults.sac.clone())?;
    let obs = args.obs_mode()?;
    let dir = args.run_dir(task, obs, cfg.seed);
    if args.resume.is_none() {
        // Before the environments are built and the run's first file is written, so that a
        // plain file in the way is bad input with nothing written.
        origami_core::fsutil::check_output_dir(&dir)?;
    }
    let env = args.env_options()?;
    if env.shaping.weight > 0.0 && cfg.her_future_goals > 0 {
        // The potential is the tool's distance to the contact point of the episode's own goal;
        // a hindsight copy keeps those shaping terms under a goal it does not see, so they are
        // no longer a potential difference of its state (Ng et al.'s invariance is lost).
        eprintln!(
            "warning: approach shaping (--shaping {}) with hindsight goals (her_future_goals = {}): relabelled transitions keep the shaping of the episode's own goal, which is not potential-based for the relabelled one",
            env.shaping.weight, cfg.her_future_goals
        );
    }
    let mut extra = env.extras();
    extra.insert("task".to_owned(), serde_json::json!(task));
    extra.insert("obs".to_owned(), serde_json::json!(obs.name()));
    if demonstrator.is_some()
        && (cfg.demo_steps > 0 || cfg.dagger_steps > 0 || cfg.guide_horizon > 0)
    {
        use clap::ValueEnum;
        let kind = args.demo_policy()?;
        if let Some(v) = kind.to_possible_value() {
            extra.insert("demo_policy".to_owned(), serde_json::json!(v.get_name()));
        }
    }
    let opts = RunOptions {
        resume: args.resume.is_some(),
        progress_bar: true,
        stop_after_steps: None,
        extra,
    };
    let summary = origami_rl::run_with_envs(
        &|_| make_env(env),
        &|_| make_env(env.evaluated()),
        &cfg,
        &dir,
        &opts,
        demonstrator,
    )?;
    print!("{}", final_table(task, obs.name(), &summary, &dir));
    Ok(summary)
}

/// The table printed at the end of a run.
pub fn final_table(task: &str, obs: &str, s: &Summary, dir: &Path) -> String {
    let rows = [
        ("task", task.to_owned()),
        ("observations", obs.to_owned()),
        (
            "success rate",
            format!(
                "{:.1}% ({} episodes)",
                100.0 * s.success_rate,
                s.eval_episodes
            ),
        ),
        (
            "mean return",
            format!("{:.2} +- {:.2}", s.return_mean, s.return_std),
        ),
        ("steps", s.steps.to_string()),
        ("updates", s.updates.to_string()),
        ("wall time", format!("{:.1} s", s.wall_s)),
        ("steps/s", format!("{:.0}", s.steps_per_s)),
        ("run directory", dir.display().to_string()),
    ];
    let mut out = String::new();
    for (k, v) in rows {
        out.push_str(&format!("{k:<14} {v}\n"));
    }
    out
}

/// The flags of `evaluate` (FORMATS.md §6).
#[derive(Args, Clone, Debug)]
pub struct EvaluateArgs {
    /// A checkpoint folder or a run directory holding one.
    pub checkpoint: PathBuf,
    /// Episodes to run.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seed of the evaluation episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the result as JSON (`{"episodes": [..], "success_rate": .., "return": ..}`).
    #[arg(long)]
    pub json: bool,
}

/// Loads the checkpoint's policy, builds its environment with `make_env` from the run's
/// extra keys (`task`, `obs`), runs the deterministic policy and prints JSON or a line.
pub fn evaluate_main<E: Env>(
    args: &EvaluateArgs,
    make_env: impl FnOnce(&BTreeMap<String, serde_json::Value>) -> Result<E>,
) -> Result<EvalResult> {
    let (policy, meta) = origami_rl::load_policy(&args.checkpoint)?;
    let mut env = make_env(&meta.extra)?;
    let r = origami_rl::evaluate(
        &policy,
        &mut env,
        args.episodes,
        args.seed,
        meta.config.eval_max_episode_steps,
    )?;
    if args.json {
        let text = serde_json::to_string(&r)
            .map_err(|e| OrigamiError::Numerical(format!("cannot write JSON: {e}")))?;
        println!("{text}");
    } else {
        println!(
            "success rate {:.1}% over {} episodes, mean return {:.2} +- {:.2}",
            100.0 * r.success_rate,
            r.episodes.len(),
            r.return_mean,
            r.return_std
        );
    }
    Ok(r)
}

/// The exit status of a command (FORMATS.md §6): 0 done, 2 bad input, 1 anything else, with
/// the error on stderr.
pub fn exit_code<T>(result: &Result<T>) -> i32 {
    match result {
        Ok(_) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            if e.is_bad_input() { 2 } else { 1 }
        }
    }
}

#[cfg(test)]
mod tests;
