//! Every hyperparameter of a SAC run in one [`SacConfig`], read from and written to TOML.

use crate::device::Backend;
use origami_core::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A TOML error as one line: where in `text` (line and column; nothing for an empty `text`,
/// e.g. an error converting a parsed table) and what (the parser's own message spans several
/// lines, with a picture of the spot).
pub fn toml_error_line(text: &str, e: &toml::de::Error) -> String {
    let what = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
    let Some(before) = e
        .span()
        .filter(|_| !text.is_empty())
        .and_then(|s| text.get(..s.start))
    else {
        return what;
    };
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    format!("line {line}, column {column}: {what}")
}

/// Most environments one run steps in lockstep (each is a physics world; beyond this a typo,
/// not a plan, and memory runs out first).
pub const MAX_NUM_ENVS: usize = 1024;

/// All settings of a SAC training run. Defaults (see the crate README for sources): the
/// paper's network (3 x 256), CleanRL's `sac_continuous_action.py` learning rates and
/// `learning_starts`, SB3's clamped log-std and every-update actor step, and an
/// update-to-data ratio of one update per 8 environment steps for CPU budgets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Seed of everything random in the run (networks, sampling, exploration, env seeds).
    pub seed: u64,
    /// Environment steps to train for, summed over the vector env's sub-environments.
    pub total_steps: u64,
    /// Sub-environments stepped together.
    pub num_envs: usize,
    /// Hidden layer widths of the actor and of each critic (paper: 3 x 256).
    pub hidden: Vec<usize>,
    /// Discount factor (CleanRL, SB3: 0.99).
    pub gamma: f64,
    /// Steps of the return each stored row sums before it bootstraps (n-step returns, as in
    /// Rainbow, D4PG and MHER's n-step HER): a row holds `sum_{j<m} gamma^j r_{t+j}` and the
    /// observation m steps on, `m = n_step` or fewer where the episode ends first, and its
    /// target bootstraps with `gamma^m`. Faster credit assignment over long sparse-reward
    /// episodes at the cost of an off-policy bias (the rows' later actions are the behaviour
    /// policy's), and the target leaves out the entropy bonuses of the m - 1 inner steps, as
    /// n-step SAC implementations do. Hindsight copies are summed under their relabelled
    /// goal. Rows are stored when their episode ends. Ours; 1 (the default): one-step SAC.
    pub n_step: usize,
    /// Polyak coefficient of the target critics (CleanRL, SB3: 0.005).
    pub tau: f64,
    /// Transitions per gradient step (CleanRL, SB3: 256).
    pub batch_size: usize,
    /// Replay capacity in transitions (CleanRL, SB3: 1e6).
    pub buffer_size: usize,
    /// Environment steps before learning starts, of uniformly random actions where no
    /// demonstration is running (CleanRL: 5e3).
    pub learning_starts: u64,
    /// Environment steps at the start of the run whose actions come from the run's
    /// demonstrator (a scripted expert, [`crate::train::Demonstrator`]) instead of random or
    /// policy ones; they enter the replay buffer like any others. Ours; 0 (the default) is
    /// the paper's plain SAC. Learning still starts at `learning_starts`.
    pub demo_steps: u64,
    /// Environment steps after the demonstration phase in which the policy acts
    /// (deterministically, as it is evaluated) and the demonstrator labels every state it
    /// visits with its own action: DAgger (Ross, Gordon and Bagnell 2011), so that
    /// behaviour cloning (`bc_weight`) also sees the states the policy drives itself into.
    /// The labelled rows join the demonstration rows of `demo_ratio`. Needs a demonstrator
    /// whose action is a function of the state (origami-sim's memoryless policy). Ours; 0
    /// (the default): none.
    pub dagger_steps: u64,
    /// Fraction of every batch drawn from the demonstration transitions, the first rows of
    /// the replay buffer, while the buffer has not wrapped over them; the rest is drawn
    /// uniformly from the whole buffer (RLPD's symmetric sampling, Ball et al. 2023: 0.5).
    /// 0 (the default): every row uniform.
    pub demo_ratio: f64,
    /// Weight of a behaviour-cloning term in the actor loss: the mean squared distance of the
    /// policy's deterministic action from the demonstrated one over the batch's
    /// demonstration rows (`demo_ratio`), as TD3+BC adds to its actor (Fujimoto and Gu 2021,
    /// there scaled by the critic's size). Ours; 0 (the default): plain SAC.
    pub bc_weight: f64,
    /// Hindsight goal relabelling (HER, Andrychowicz et al. 2017, the "future" strategy with
    /// its k): each finished episode's transitions are stored this many more times, each
    /// asking for a state the episode reached later, scored by the environment's
    /// `GoalRelabel`. Ours; 0 (the default): plain SAC. Needs a goal-relabelling environment;
    /// demonstrations are relabelled like any episode, but then they can be neither sampled
    /// apart (`demo_ratio`) nor cloned (`bc_weight`), and DAgger is refused: those need the
    /// demonstration rows first in the buffer.
    pub her_future_goals: usize,
    /// Jump-start roll-ins (JSRL, Uchendu et al. 2023, its "random" switching with a
    /// linearly shrinking horizon): a training episode's first h steps are acted by the
    /// run's demonstrator and the rest by the learner, with h drawn uniformly from 0 to a
    /// cap that falls linearly from `guide_horizon` at step 0 to 0 at `guide_steps`, so the
    /// learner first acts in states the expert has brought near success and then from ever
    /// earlier ones. The roll-in steps enter the replay buffer like any others (unlabelled).
    /// Evaluations never have them. Ours; 0 (the default): none.
    pub guide_horizon: usize,
    /// Environment steps over which the roll-in cap of `guide_horizon` falls to 0; episodes
    /// reset after it are the learner's alone. Needs `guide_horizon > 0` and a demonstrator.
    pub guide_steps: u64,
    /// Pace the roll-in cap by success instead (JSRL's curriculum): it starts at
    /// `guide_horizon` and falls by a tenth of it (rounded up) whenever the last 100 training
    /// episodes, all finished since it last fell, succeeded at least this often; it is 0 from
    /// `guide_steps` on all the same. Ours; 0 (the default): the linear schedule.
    pub guide_success: f64,
    /// Weight of a behaviour-cloning term on the roll-in rows (the expert's own actions in
    /// the replay buffer, `guide_horizon`), kept only where both critics' minimum values the
    /// expert's action above the policy's deterministic one: the Q-filter of Nair et al.
    /// 2018, whose demonstrations, hindsight goals and resets to demonstration states this
    /// completes. The learner then imitates the expert's early moves where its own critic
    /// agrees they lead further, which the roll-ins alone teach only as far back as its own
    /// competence reaches. The term is the mean squared distance over the rows kept. Ours;
    /// 0 (the default): none.
    pub guide_bc_weight: f64,
    /// Actor learning rate (CleanRL: 3e-4).
    pub policy_lr: f64,
    /// Critic learning rate (CleanRL: 1e-3).
    pub q_lr: f64,
    /// Temperature learning rate (CleanRL uses q_lr: 1e-3).
    pub alpha_lr: f64,
    /// Tune the temperature automatically (CleanRL, SB3: true).
    pub autotune: bool,
    /// Temperature when not tuned; the initial one when tuned (SB3's "auto" starts at 1.0).
    pub alpha: f64,
    /// Target entropy of the temperature loss; None means -|A| (Haarnoja et al. 2018).
    pub target_entropy: Option<f64>,
    /// Lower clamp of the actor's log standard deviation (CleanRL: -5).
    pub log_std_min: f64,
    /// Upper clamp of the actor's log standard deviation (CleanRL, SB3: 2).
    pub log_std_max: f64,
    /// Environment steps per gradient update: the inverse update-to-data ratio (CleanRL,
    /// SB3: 1; 8 here so a CPU run sees enough environment steps).
    pub env_steps_per_update: u64,
    /// Updates between target-network updates (CleanRL: 1).
    pub target_network_frequency: u64,
    /// Environment steps between deterministic evaluations; 0 disables periodic ones.
    pub eval_interval: u64,
    /// Episodes of each periodic evaluation.
    pub eval_episodes: usize,
    /// Episodes of the final evaluation (the paper's tables: 100).
    pub final_eval_episodes: usize,
    /// Step cap of one evaluation episode, a guard against environments without a time limit.
    pub eval_max_episode_steps: usize,
    /// Environment steps between rows of `progress.csv` and training scalars.
    pub log_interval: u64,
    /// Environment steps between checkpoints; 0 writes only the final one.
    pub checkpoint_interval: u64,
    /// Store the replay buffer in checkpoints, which a bit-identical resume needs.
    pub save_replay_buffer: bool,
    /// Scale every observation value into [-1, 1] by its space's bounds before the networks
    /// (values without finite bounds pass unchanged). Ours: task signals such as a knife's
    /// Δq (metres, +-0.04) would otherwise enter 25 times smaller than the joint angles
    /// beside them; the bounds are fixed, so unlike SB3's running `VecNormalize` a
    /// checkpoint needs no normaliser state.
    pub normalize_obs: bool,
    /// Burn device the networks run on.
    pub backend: Backend,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            total_steps: 1_000_000,
            num_envs: 8,
            hidden: vec![256, 256, 256],
            gamma: 0.99,
            n_step: 1,
            tau: 0.005,
            batch_size: 256,
            buffer_size: 1_000_000,
            learning_starts: 5_000,
            demo_steps: 0,
            dagger_steps: 0,
            demo_ratio: 0.0,
            bc_weight: 0.0,
            guide_bc_weight: 0.0,
            her_future_goals: 0,
            guide_horizon: 0,
            guide_steps: 0,
            guide_success: 0.0,
            policy_lr: 3e-4,
            q_lr: 1e-3,
            alpha_lr: 1e-3,
            autotune: true,
            alpha: 1.0,
            target_entropy: None,
            log_std_min: -5.0,
            log_std_max: 2.0,
            env_steps_per_update: 8,
            target_network_frequency: 1,
            eval_interval: 50_000,
            eval_episodes: 10,
            final_eval_episodes: 100,
            eval_max_episode_steps: 10_000,
            log_interval: 2_000,
            checkpoint_interval: 100_000,
            save_replay_buffer: true,
            normalize_obs: true,
            backend: Backend::Flex,
        }
    }
}

impl SacConfig {
    /// The settings a resumed run may change: its budget and a success-paced roll-in rate.
    pub const RESUMABLE_KEYS: [&str; 2] = ["total_steps", "guide_success"];

    /// Reads a TOML file; keys left out keep their defaults, unknown keys are errors.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| OrigamiError::bad_file(path, None, format!("cannot read: {e}")))?;
        let cfg: Self = toml::from_str(&text).map_err(|e| {
            OrigamiError::bad_file(
                path,
                None,
                format!("invalid config: {}", toml_error_line(&text, &e)),
            )
        })?;
        cfg.validate()
            .map_err(|e| OrigamiError::bad_file(path, None, e.to_string()))?;
        Ok(cfg)
    }

    /// The config as TOML text.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self)
            .map_err(|e| OrigamiError::Numerical(format!("cannot write config as TOML: {e}")))
    }

    /// The settings (keys other than those in `ignore`) on which `self` differs from `other`,
    /// each as `key = value (OTHER_NAME: value)`.
    pub fn differences(
        &self,
        other: &Self,
        ignore: &[&str],
        other_name: &str,
    ) -> Result<Vec<String>> {
        let table = |c: &Self| -> Result<toml::Table> {
            toml::from_str(&c.to_toml()?)
                .map_err(|e| OrigamiError::Numerical(format!("config as TOML: {e}")))
        };
        let (mine, theirs) = (table(self)?, table(other)?);
        let keys: std::collections::BTreeSet<&String> = mine.keys().chain(theirs.keys()).collect();
        Ok(keys
            .into_iter()
            .filter(|k| !ignore.contains(&k.as_str()) && mine.get(*k) != theirs.get(*k))
            .map(|k| {
                let show = |t: &toml::Table| t.get(k).map_or("none".to_owned(), |v| v.to_string());
                format!("{k} = {} ({other_name}: {})", show(&mine), show(&theirs))
            })
            .collect())
    }

    /// Fails with a message naming the first setting that cannot work.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(OrigamiError::invalid(format!("config {key}: {why}")));
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        if self.num_envs == 0 || self.num_envs > MAX_NUM_ENVS {
            return bad("num_envs", &format!("must be between 1 and {MAX_NUM_ENVS}"));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", "needs at least one layer, none of width 0");
        }
        if !(self.gamma.is_finite() && (0.0..=1.0).contains(&self.gamma)) {
            return bad("gamma", "must lie in [0, 1]");
        }
        if !(self.tau.is_finite() && self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", "must lie in (0, 1]");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1");
        }
        if self.buffer_size < self.batch_size {
            return bad("buffer_size", "must hold at least one batch");
        }
        for (k, v) in [
            ("policy_lr", self.policy_lr),
            ("q_lr", self.q_lr),
            ("alpha_lr", self.alpha_lr),
            ("alpha", self.alpha),
        ] {
            if !finite_pos(v) {
                return bad(k, "must be a finite positive number");
            }
        }
        if self.target_entropy.is_some_and(|h| !h.is_finite()) {
            return bad("target_entropy", "must be finite");
        }
        if !(self.log_std_min.is_finite()
            && self.log_std_max.is_finite()
            && self.log_std_min < self.log_std_max)
        {
            return bad("log_std_min/log_std_max", "need finite min < max");
        }
        let labels_needed = self.dagger_steps > 0
            || (self.demo_steps > 0 && (self.demo_ratio > 0.0 || self.bc_weight > 0.0));
        if self.her_future_goals > 0 && labels_needed {
            return bad(
                "her_future_goals",
                "cannot be combined with dagger_steps, nor with demo_steps sampled by demo_ratio or cloned by bc_weight (their rows must come first in the buffer, and relabelled copies interleave)",
            );
        }
        if !(1..=64).contains(&self.n_step) {
            return bad("n_step", "must lie in 1..=64 (steps per stored row)");
        }
        if self.n_step > 1 && labels_needed {
            return bad(
                "n_step",
                "above 1 cannot be combined with dagger_steps, nor with demo_steps sampled by demo_ratio or cloned by bc_weight (n-step rows are stored at their episode's end, and labelled rows must come first in the buffer as they are collected)",
            );
        }
        if self.her_future_goals > 64 {
            return bad(
                "her_future_goals",
                "at most 64 relabelled copies per transition",
            );
        }
        if (self.guide_horizon > 0) != (self.guide_steps > 0) {
            return bad(
                "guide_horizon/guide_steps",
                "set both (the roll-in cap and the steps over which it falls to 0) or neither",
            );
        }
        if !(self.guide_success.is_finite() && (0.0..=1.0).contains(&self.guide_success)) {
            return bad("guide_success", "must lie in [0, 1]");
        }
        if self.guide_horizon > 0 && self.dagger_steps > 0 {
            return bad(
                "guide_horizon",
                "cannot be combined with dagger_steps (the DAgger phase's policy acts and the expert only labels)",
            );
        }
        if !(self.demo_ratio.is_finite() && (0.0..=1.0).contains(&self.demo_ratio)) {
            return bad("demo_ratio", "must lie in [0, 1]");
        }
        if self.dagger_steps > 0
            && self
                .demo_steps
                .saturating_add(self.dagger_steps)
                .saturating_add(self.num_envs as u64)
                > self.buffer_size as u64
        {
            return bad(
                "dagger_steps",
                "demo_steps + dagger_steps must fit in buffer_size (the labelled rows are the buffer's first)",
            );
        }
        if !(self.bc_weight.is_finite() && self.bc_weight >= 0.0) {
            return bad("bc_weight", "must be a finite number >= 0");
        }
        if !(self.guide_bc_weight.is_finite() && self.guide_bc_weight >= 0.0) {
            return bad("guide_bc_weight", "must be a finite number >= 0");
        }
        if self.guide_bc_weight > 0.0 && self.guide_horizon == 0 {
            return bad(
                "guide_bc_weight",
                "clones the roll-in rows: needs guide_horizon > 0",
            );
        }
        if self.env_steps_per_update == 0 {
            return bad("env_steps_per_update", "must be at least 1");
        }
        if self.target_network_frequency == 0 {
            return bad("target_network_frequency", "must be at least 1");
        }
        if self.log_interval == 0 {
            return bad("log_interval", "must be at least 1");
        }
        if self.eval_max_episode_steps == 0 {
            return bad("eval_max_episode_steps", "must be at least 1");
        }
        // Checked here, before training: an evaluation of 0 episodes fails, and the final
        // one runs before the final checkpoint is written.
        let max_eval = crate::evaluate::MAX_EVAL_EPISODES;
        if self.final_eval_episodes == 0 || self.final_eval_episodes > max_eval {
            return bad(
                "final_eval_episodes",
                &format!("must be between 1 and {max_eval}"),
            );
        }
        if self.eval_episodes > max_eval {
            return bad("eval_episodes", &format!("must be at most {max_eval}"));
        }
        if self.eval_interval > 0 && self.eval_episodes == 0 {
            return bad(
                "eval_episodes",
                "must be at least 1 (or eval_interval 0 for no periodic evaluations)",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_partial_files_keep_defaults() {
        let cfg = SacConfig {
            seed: 7,
            hidden: vec![64, 64],
            backend: Backend::Flex,
            ..SacConfig::default()
        };
        let back: SacConfig = toml::from_str(&cfg.to_toml().unwrap()).unwrap();
        assert_eq!(back, cfg);
        let partial: SacConfig = toml::from_str("q_lr = 0.0005\n").unwrap();
        assert_eq!(partial.q_lr, 5e-4);
        assert_eq!(partial.batch_size, 256);
    }

    #[test]
    fn bad_files_name_the_file_and_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "gama = 0.9\n").unwrap();
        let e = SacConfig::from_toml_file(&p).unwrap_err().to_string();
        assert!(e.contains("c.toml") && e.contains("gama"), "{e}");
        std::fs::write(&p, "tau = 0.0\n").unwrap();
        let e = SacConfig::from_toml_file(&p).unwrap_err().to_string();
        assert!(e.contains("tau"), "{e}");
        assert!(SacConfig::from_toml_file(&dir.path().join("none.toml")).is_err());
    }

    #[test]
    fn n_step_rows_need_one_step_or_more_and_no_labelled_rows() {
        let with = |edit: fn(&mut SacConfig)| {
            let mut c = SacConfig::default();
            edit(&mut c);
            c.validate()
        };
        for n in [0, 65] {
            let mut c = SacConfig {
                n_step: n,
                ..SacConfig::default()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("n_step"), "{e}");
            c.n_step = 5;
            c.validate().unwrap();
        }
        let e = with(|c| {
            c.n_step = 3;
            c.dagger_steps = 100;
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("n_step") && e.contains("dagger"), "{e}");
        with(|c| c.n_step = 3).unwrap();
        with(|c| c.dagger_steps = 100).unwrap_or_else(|e| panic!("dagger alone: {e}"));
    }

    #[test]
    fn a_bad_config_file_is_one_line_naming_the_spot() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("c.toml");
        std::fs::write(&file, "q_lr = 0.0005\nseed = = 4\n").unwrap();
        let e = SacConfig::from_toml_file(&file).unwrap_err().to_string();
        assert!(e.contains("c.toml") && e.contains("line 2, column"), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
        std::fs::write(&file, "q_lr = \"fast\"\n").unwrap();
        let e = SacConfig::from_toml_file(&file).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.lines().count() == 1, "{e}");
    }

    #[test]
    fn counts_beyond_any_use_are_refused_before_anything_is_allocated() {
        for (c, key) in [
            (
                SacConfig {
                    num_envs: MAX_NUM_ENVS + 1,
                    ..SacConfig::default()
                },
                "num_envs",
            ),
            (
                SacConfig {
                    final_eval_episodes: usize::MAX,
                    ..SacConfig::default()
                },
                "final_eval_episodes",
            ),
            (
                SacConfig {
                    eval_episodes: usize::MAX,
                    ..SacConfig::default()
                },
                "eval_episodes",
            ),
        ] {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        SacConfig {
            num_envs: MAX_NUM_ENVS,
            ..SacConfig::default()
        }
        .validate()
        .unwrap();
    }

    #[test]
    fn evaluations_of_no_episodes_are_refused_before_training() {
        let e = SacConfig {
            final_eval_episodes: 0,
            ..SacConfig::default()
        };
        let e = e.validate().unwrap_err().to_string();
        assert!(e.contains("final_eval_episodes"), "{e}");
        let periodic = SacConfig {
            eval_episodes: 0,
            ..SacConfig::default()
        };
        let e = periodic.validate().unwrap_err().to_string();
        assert!(e.contains("eval_episodes"), "{e}");
        // No periodic evaluations at all: their episode count does not matter.
        SacConfig {
            eval_interval: 0,
            ..periodic
        }
        .validate()
        .unwrap();
    }
}
