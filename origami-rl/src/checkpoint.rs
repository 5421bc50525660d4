//! Checkpoints: everything a run needs to continue exactly, written atomically.
//!
//! A checkpoint is a folder `checkpoint/` in the run directory:
//! - `meta.json`: format tag, shapes, the config, step counters, the generator's position,
//!   temperature and its optimiser, the collector's episode bookkeeping, the training
//!   statistics windows (f64 values round-trip exactly: serde_json's `float_roundtrip`);
//! - `arrays.bin`: networks, Adam moments, the actions of the episodes in progress
//!   ([`Arrays`] format);
//! - `replay.bin`: the replay buffer, when `save_replay_buffer` is set.
//!
//! It is written whole into `checkpoint.tmp/`, then the old one is renamed to
//! `checkpoint.old/`, the new one to `checkpoint/`, and the old one removed: at every instant
//! one complete checkpoint exists under one of the two names, and [`find`] picks it.

use crate::adam::AdamState;
use crate::arrays::Arrays;
use crate::collector::CollectorState;
use crate::config::SacConfig;
use crate::sac::{SacState, ScalarAdam, UpdateStats};
use origami_core::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Format tag of `meta.json`.
pub const FORMAT: &str = "origami-sac-checkpoint/1";

/// The training loop's counters and statistics windows.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Environment steps taken.
    pub step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Wall time spent training so far, over every session of the run (s).
    pub wall_s: f64,
    /// Returns of the latest episodes (up to 100), oldest first.
    pub recent_returns: Vec<f64>,
    /// Success of the latest episodes (up to 100), oldest first.
    pub recent_successes: Vec<bool>,
    /// Statistics of the latest update.
    pub last_update: Option<UpdateStats>,
    /// Next step at which to log, evaluate and checkpoint.
    pub next_log: u64,
    /// Next periodic evaluation step.
    pub next_eval: u64,
    /// Next checkpoint step.
    pub next_checkpoint: u64,
    /// Transitions the demonstration phase stored: the first rows of the replay buffer
    /// (`SacConfig::demo_steps`; 0 in checkpoints from before it).
    #[serde(default)]
    pub demo_transitions: u64,
    /// The jump-start roll-in cap of a success-paced schedule (`SacConfig::guide_success`),
    /// None before it first falls (it starts at `guide_horizon`).
    #[serde(default)]
    pub guide_cap: Option<usize>,
    /// Training episodes finished since the success-paced cap last fell (or the run began).
    #[serde(default)]
    pub guide_episodes: u64,
    /// Entries each log held when the checkpoint was saved, [progress.csv rows, eval.csv
    /// rows, event records], which a resume cuts them back to (a final evaluation logged at
    /// the checkpoint's own step comes after it); None in checkpoints from before them, whose
    /// logs are cut by step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_lengths: Option<[u64; 3]>,
}

/// The part of a checkpoint that is JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// Always [`FORMAT`].
    pub format: String,
    /// Observation width of the policy.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Action space bounds, to rebuild the policy's scaling.
    pub action_low: Vec<f32>,
    /// Upper action bounds.
    pub action_high: Vec<f32>,
    /// Observation space bounds the policy normalises by (empty: none, e.g. a dict space or
    /// a checkpoint from before normalisation).
    #[serde(default)]
    pub obs_low: Vec<f32>,
    /// Upper observation bounds.
    #[serde(default)]
    pub obs_high: Vec<f32>,
    /// The run's config.
    pub config: SacConfig,
    /// Loop counters and statistics.
    pub progress: Progress,
    /// Word position of the run's ChaCha8 generator (seeded with the config's seed), as a
    /// decimal string because JSON numbers stop at 2^53.
    pub rng_word_pos: String,
    /// Log-temperature.
    pub log_alpha: f64,
    /// Temperature optimiser.
    pub alpha_adam: ScalarAdam,
    /// SAC updates taken.
    pub updates: u64,
    /// Steps of the actor's and critics' Adam.
    pub adam_steps: [u64; 2],
    /// Episodes started per environment.
    pub episodes_started: Vec<u64>,
    /// Returns so far of the episodes in progress.
    pub episode_returns: Vec<f64>,
    /// Success so far of the episodes in progress.
    pub episode_successes: Vec<bool>,
    /// Roll-in steps of the episodes in progress (none in checkpoints from before them).
    #[serde(default)]
    pub episode_guided_steps: Vec<usize>,
    /// Replay length and write position, when the buffer was saved.
    pub replay: Option<(usize, usize)>,
    /// The caller's extra keys (task, observation mode), so a checkpoint says what it is for.
    #[serde(default)]
    pub extra: std::collections::BTreeMap<String, serde_json::Value>,
}

/// Everything a checkpoint holds, in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// The JSON part.
    pub meta: Meta,
    /// Networks and optimiser moments.
    pub sac: SacState,
    /// Collector state.
    pub collector: CollectorState,
    /// Replay arrays (name, values), when saved.
    pub replay: Option<Arrays>,
}

/// The folder of the complete checkpoint in `run_dir`, if there is one (see the module notes).
pub fn find(run_dir: &Path) -> Option<PathBuf> {
    ["checkpoint", "checkpoint.old"]
        .iter()
        .map(|n| run_dir.join(n))
        .find(|p| p.join("meta.json").is_file() && p.join("arrays.bin").is_file())
}

impl Checkpoint {
    /// Writes the checkpoint into `run_dir/checkpoint/` atomically.
    pub fn write(&self, run_dir: &Path) -> Result<()> {
        let tmp = run_dir.join("checkpoint.tmp");
        let cur = run_dir.join("checkpoint");
        let old = run_dir.join("checkpoint.old");
        let io = |p: &Path, e| OrigamiError::io(p, e);
        // A save killed between its two renames left the only complete checkpoint as
        // `checkpoint.old`: back under its own name first, or removing it below would leave
        // none until this save's last rename.
        if !cur.exists() && old.exists() {
            std::fs::rename(&old, &cur).map_err(|e| io(&old, e))?;
        }
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        let mut arrays = Arrays::new();
        let s = &self.sac;
        arrays.insert_list("actor", &s.actor);
        arrays.insert_list("critic", &s.critic);
        arrays.insert_list("critic_target", &s.critic_target);
        for (name, st) in [("actor_opt", &s.actor_opt), ("critic_opt", &s.critic_opt)] {
            arrays.insert_list(&format!("{name}/m"), &st.m);
            arrays.insert_list(&format!("{name}/v"), &st.v);
        }
        arrays.insert_list("episode_actions", &self.collector.episode_actions);
        arrays.insert("obs", self.collector.obs.clone());
        arrays.write(&tmp.join("arrays.bin"))?;
        if let Some(r) = &self.replay {
            r.write(&tmp.join("replay.bin"))?;
        }
        origami_core::fsutil::write_json_atomic(&tmp.join("meta.json"), &self.meta)?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
        }
        if cur.exists() {
            std::fs::rename(&cur, &old).map_err(|e| io(&cur, e))?;
        }
        std::fs::rename(&tmp, &cur).map_err(|e| io(&tmp, e))?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
        }
        Ok(())
    }

    /// Reads a checkpoint folder; `with_replay` also loads `replay.bin` when present.
    pub fn read(dir: &Path, with_replay: bool) -> Result<Self> {
        let meta_path = dir.join("meta.json");
        let meta: Meta = origami_core::fsutil::read_json(&meta_path)?;
        if meta.format != FORMAT {
            return Err(OrigamiError::bad_file(
                &meta_path,
                Some("format"),
                format!("expected {FORMAT:?}, found {:?}", meta.format),
            ));
        }
        let arrays_path = dir.join("arrays.bin");
        let mut a = Arrays::read(&arrays_path)?;
        let adam = |a: &mut Arrays, name: &str, t: u64| AdamState {
            m: a.take_list(&format!("{name}/m")),
            v: a.take_list(&format!("{name}/v")),
            t,
        };
        let sac = SacState {
            actor: a.take_list("actor"),
            critic: a.take_list("critic"),
            critic_target: a.take_list("critic_target"),
            actor_opt: adam(&mut a, "actor_opt", meta.adam_steps[0]),
            critic_opt: adam(&mut a, "critic_opt", meta.adam_steps[1]),
            log_alpha: meta.log_alpha,
            alpha_adam: meta.alpha_adam,
            updates: meta.updates,
        };
        let n = meta.episodes_started.len();
        let mut episode_actions = a.take_list("episode_actions");
        episode_actions.resize(n, Vec::new());
        let collector = CollectorState {
            episodes_started: meta.episodes_started.clone(),
            episode_actions,
            returns: meta.episode_returns.clone(),
            successes: meta.episode_successes.clone(),
            guided_steps: {
                let mut g = meta.episode_guided_steps.clone();
                g.resize(n, 0);
                g
            },
            obs: a.take("obs", &arrays_path)?,
        };
        let replay_path = dir.join("replay.bin");
        let replay = if with_replay && meta.replay.is_some() {
            Some(Arrays::read(&replay_path)?)
        } else {
            None
        };
        Ok(Self {
            meta,
            sac,
            collector,
            replay,
        })
    }
}
