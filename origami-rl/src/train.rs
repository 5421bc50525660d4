//! The training entry point: a SAC run in a run directory, from a caller-built environment.
//!
//! Run directory layout:
//! ```text
//! RUN_DIR/
//!   config.toml          the SacConfig of the run
//!   run.json             git revision(s), origami-rl version, shapes, the caller's extras
//!   progress.csv         every log_interval env steps: losses, temperature, episode statistics
//!   eval.csv             every eval_interval env steps and at the end: deterministic evaluation
//!   tb/events.out.tfevents.origami-rl   TensorBoard scalars (CleanRL's names)
//!   checkpoint/          meta.json, arrays.bin, replay.bin (see `checkpoint`)
//!   summary.json         at the end: success_rate, return, steps, wall_s, steps_per_s, config
//! ```

use crate::checkpoint::{self, Checkpoint, Meta, Progress};
use crate::collector::Collector;
use crate::config::SacConfig;
use crate::evaluate::{EvalResult, evaluate};
use crate::replay::ReplayBuffer;
use crate::runlog::{Csv, Keep, cell, git_revision};
use crate::sac::{Batch, Sac, UpdateStats};
use crate::tboard::EventWriter;
use origami_core::env::Env;
use origami_core::error::{OrigamiError, Result};
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::time::Instant;

/// Header of `progress.csv`.
pub const PROGRESS_HEADER: &str = "step,updates,episodes,episodic_return,success_rate,qf1_loss,qf2_loss,actor_loss,alpha,alpha_loss";
/// Header of `eval.csv`.
pub const EVAL_HEADER: &str = "step,episodes,success_rate,return,return_std,final";
/// Episodes in the training statistics windows (CleanRL's and SB3's 100).
const WINDOW: usize = 100;
/// Salt of the evaluation environment's construction seed.
const EVAL_ENV_SALT: u64 = 0x0e7a_1e7a_1e7a_1e7a;

/// How to run, beside the config.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Continue the run in the directory from its checkpoint; the saved config is used, except
    /// `total_steps`, which the caller's config sets (raised to run on, lowered to stop
    /// earlier; at or below the checkpoint's step the run only evaluates and saves), and a
    /// success-paced roll-in cap's rate `guide_success` (a paced run stays paced, a linear one
    /// linear). The saved `config.toml` is rewritten with them.
    pub resume: bool,
    /// Draw a progress bar on stderr (never when stderr is not a terminal).
    pub progress_bar: bool,
    /// Stop without a final checkpoint or summary once this many steps are done, leaving the
    /// directory as a killed run would (what the resume tests use).
    pub stop_after_steps: Option<u64>,
    /// Extra keys for `run.json` and `summary.json` (e.g. task, observation mode).
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// The result of a run, written as `summary.json` (FORMATS.md: `success_rate`, `return`,
/// `steps`, `wall_s`, `steps_per_s`, the config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Success rate of the final deterministic evaluation.
    pub success_rate: f64,
    /// Mean return of the final evaluation.
    #[serde(rename = "return")]
    pub return_mean: f64,
    /// Standard deviation of the final evaluation's returns.
    pub return_std: f64,
    /// Episodes of the final evaluation.
    pub eval_episodes: usize,
    /// Environment steps trained.
    pub steps: u64,
    /// SAC updates taken.
    pub updates: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// Wall time of training and evaluation over every session of the run (s).
    pub wall_s: f64,
    /// `steps / wall_s`.
    pub steps_per_s: f64,
    /// False when the run stopped early (`stop_after_steps`): no final evaluation then.
    pub completed: bool,
    /// Revision of the code that finished the run.
    pub git_revision: String,
    /// The run's config.
    pub config: SacConfig,
    /// The caller's extra keys.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

struct Logs {
    progress: Csv,
    eval: Csv,
    tb: EventWriter,
}

impl Logs {
    /// What each log holds now, for [`Progress::log_lengths`].
    fn lengths(&self) -> [u64; 3] {
        [self.progress.rows(), self.eval.rows(), self.tb.records()]
    }
}

/// An expert that acts from an environment's own state (e.g. a scripted policy reading the
/// simulator's ground truth), for the first [`SacConfig::demo_steps`] steps of a run, and
/// labels the states of the next [`SacConfig::dagger_steps`].
pub trait Demonstrator<E> {
    /// The action for environment `env_index` in its current state; `first_step` is true on
    /// an episode's first step (forget the last episode then). Actions outside the action
    /// space are clamped into it; wrong lengths and non-finite values are errors.
    fn act(&mut self, env_index: usize, env: &E, first_step: bool) -> Result<Vec<f32>>;
}

/// Trains SAC on environments built by `make_env` (called with `seed + i` for training
/// environment `i` and with a salted seed for the evaluation environment) into `run_dir`.
pub fn run<E: Env, F: Fn(u64) -> Result<E>>(
    make_env: F,
    cfg: &SacConfig,
    run_dir: &Path,
    opts: &RunOptions,
) -> Result<Summary> {
    run_with_demonstrator(make_env, cfg, run_dir, opts, None)
}

/// [`run`], with `demonstrator` acting for the first `cfg.demo_steps` environment steps and
/// labelling the next `cfg.dagger_steps` (required when either is not 0). A run resumed inside the demonstration phase hands the
/// episodes in progress to a demonstrator that did not see their start (a scripted policy
/// picks up from the state it finds), so it can differ from an uninterrupted run.
pub fn run_with_demonstrator<E: Env, F: Fn(u64) -> Result<E>>(
    make_env: F,
    cfg: &SacConfig,
    run_dir: &Path,
    opts: &RunOptions,
    demonstrator: Option<&mut dyn Demonstrator<E>>,
) -> Result<Summary> {
    run_with_envs(&make_env, &make_env, cfg, run_dir, opts, demonstrator)
}

/// [`run_with_demonstrator`] with the evaluation environment (periodic and final
/// evaluations) built by `make_eval_env` instead: for training environments that depart
/// from the task evaluated, such as a curriculum of easier goals.
pub fn run_with_envs<E: Env>(
    make_env: &dyn Fn(u64) -> Result<E>,
    make_eval_env: &dyn Fn(u64) -> Result<E>,
    cfg: &SacConfig,
    run_dir: &Path,
    opts: &RunOptions,
    mut demonstrator: Option<&mut dyn Demonstrator<E>>,
) -> Result<Summary> {
    let needs_demonstrator = |c: &SacConfig| {
        if (c.demo_steps > 0 || c.dagger_steps > 0 || c.guide_horizon > 0) && demonstrator.is_none()
        {
            Err(OrigamiError::invalid(format!(
                "config demo_steps = {}, dagger_steps = {}, guide_horizon = {}: this run has no demonstrator to act or label for them (set them to 0)",
                c.demo_steps, c.dagger_steps, c.guide_horizon
            )))
        } else {
            Ok(())
        }
    };
    needs_demonstrator(cfg)?;
    // A resumed run's settings are its folder's, read under its lock. A new run's folder is
    // made once its device and environments are built, so that a run refused for them (no
    // device, hindsight goals its observation cannot relabel) leaves nothing behind.
    let mut lock = None;
    let (cfg, write_config) = if opts.resume {
        lock = lock_run_dir(run_dir)?;
        settle_config(cfg, run_dir, true)?
    } else {
        cfg.validate()?;
        // Also checked under the lock below; here so that a folder already used is refused
        // before the environments are built.
        refuse_used_folder(run_dir)?;
        (cfg.clone(), true)
    };
    needs_demonstrator(&cfg)?;
    let device = cfg.backend.device()?;
    let envs = (0..cfg.num_envs)
        .map(|i| make_env(cfg.seed.wrapping_add(i as u64)))
        .collect::<Result<Vec<E>>>()?;
    let mut eval_env = make_eval_env(cfg.seed ^ EVAL_ENV_SALT)?;
    let mut collector = Collector::new(envs, cfg.seed)?;
    collector.enable_hindsight(cfg.her_future_goals)?;
    collector.enable_n_step(cfg.n_step, cfg.gamma)?;
    if !opts.resume {
        // Locked before settle_config looks inside: two new runs into one folder would both
        // find it empty, and the second overwrite the first's logs once it had ended.
        std::fs::create_dir_all(run_dir).map_err(|e| OrigamiError::io(run_dir, e))?;
        lock = lock_run_dir(run_dir)?;
        settle_config(&cfg, run_dir, false)?;
    }
    let _lock = lock;
    let space = collector.env().action_space().clone();
    let (obs_dim, act_dim) = (collector.obs_dim(), space.dim());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut sac = Sac::new(&cfg, obs_dim, &space, &device, &mut rng)?;
    if let Some(b) = collector.env().observation_space().as_box() {
        sac.set_obs_bounds(b.low(), b.high())?;
    }
    let mut replay = ReplayBuffer::new(cfg.buffer_size, obs_dim, act_dim)?;
    let mut progress = Progress {
        next_log: cfg.log_interval,
        next_eval: interval_start(cfg.eval_interval),
        next_checkpoint: interval_start(cfg.checkpoint_interval),
        ..Progress::default()
    };
    let keep = if opts.resume {
        let dir = checkpoint::find(run_dir).ok_or_else(|| {
            OrigamiError::invalid(format!(
                "{}: no checkpoint to resume from",
                run_dir.display()
            ))
        })?;
        let ck = Checkpoint::read(&dir, true)?;
        // A setting edited into config.toml forks the run (a larger buffer, roll-in cloning
        // switched on: documented uses), which it should say; a checkpoint of another task or
        // observation mode has nothing to go on from.
        let changed = cfg.differences(
            &ck.meta.config,
            &SacConfig::RESUMABLE_KEYS,
            "the checkpoint's",
        )?;
        if !changed.is_empty() {
            eprintln!(
                "resume: config.toml differs from the checkpoint's config in {}: the run goes on as a fork with the edited settings",
                changed.join(", ")
            );
        }
        // The task and observation mode are what the networks and buffer were made for; the
        // caller's other keys (a reward's shaping edited into run.json) fork the run.
        let (mut other, mut forked) = (Vec::new(), Vec::new());
        for (k, v) in &opts.extra {
            match ck.meta.extra.get(k) {
                Some(saved) if saved != v => {
                    let d = format!("{k} = {v} (the checkpoint's: {saved})");
                    if RUN_IDENTITY_KEYS.contains(&k.as_str()) {
                        other.push(d);
                    } else {
                        forked.push(d);
                    }
                }
                _ => {}
            }
        }
        if !other.is_empty() {
            return Err(OrigamiError::invalid(format!(
                "{}: the checkpoint was trained for something else than this resume: {}",
                dir.display(),
                other.join(", ")
            )));
        }
        if !forked.is_empty() {
            eprintln!(
                "resume: the run's settings differ from the checkpoint's in {}: the run goes on as a fork with them",
                forked.join(", ")
            );
        }
        if (ck.meta.obs_dim, ck.meta.act_dim) != (obs_dim, act_dim)
            || ck.meta.action_low != space.low()
            || ck.meta.action_high != space.high()
        {
            return Err(OrigamiError::invalid(format!(
                "{}: the checkpoint's policy ({} -> {}) does not fit this environment ({obs_dim} -> {act_dim})",
                dir.display(),
                ck.meta.obs_dim,
                ck.meta.act_dim
            )));
        }
        // The policy normalises as it was trained to: by the bounds its checkpoint kept, or
        // not at all for a run from before normalisation.
        if ck.meta.obs_low.is_empty() {
            sac.clear_obs_bounds();
        } else {
            sac.set_obs_bounds(&ck.meta.obs_low, &ck.meta.obs_high)?;
        }
        sac.load_state(&ck.sac)?;
        collector.restore(ck.collector)?;
        match (ck.meta.replay, ck.replay) {
            (Some((len, pos)), Some(mut arrays)) => {
                let path = dir.join("replay.bin");
                // Checkpoints from before expert labels have none (their demonstration rows
                // are labelled by their own actions), those from before roll-in marks none
                // (their rows read as unmarked), and those from before n-step rows no
                // horizons (their rows are one step each).
                // Checkpoints since labels were stored carry the array, empty or not.
                let mut legacy = true;
                let grown = replay.restore(len, pos, |k| match k {
                    "labels" => {
                        let v = arrays.take_optional(k);
                        legacy = v.is_none();
                        Ok(v)
                    }
                    "guided" | "horizons" => Ok(arrays.take_optional(k)),
                    _ => arrays.take(k, &path).map(Some),
                })?;
                if grown {
                    eprintln!(
                        "resume: the replay buffer grows from {len} to {} rows (buffer_size): this run is now a fork of the one saved",
                        replay.capacity()
                    );
                }
                // A checkpoint from before labels were stored: its demonstrations are its
                // first rows, unless it had wrapped over them; a wrapped buffer that grew is
                // unrolled oldest first, so its first rows are then no demonstrations.
                if legacy && cfg.her_future_goals == 0 {
                    if grown && ck.meta.progress.demo_transitions > 0 {
                        eprintln!(
                            "resume: the checkpoint stores no demonstration labels and its buffer had wrapped over its demonstrations: none are marked"
                        );
                    }
                    replay.label_with_actions(ck.meta.progress.demo_transitions as usize)?;
                }
            }
            _ => eprintln!(
                "resume: the checkpoint has no replay buffer (save_replay_buffer = false); the run continues with an empty one and will not match an uninterrupted run"
            ),
        }
        let pos: u128 = ck.meta.rng_word_pos.parse().map_err(|_| {
            OrigamiError::bad_file(dir.join("meta.json"), Some("rng_word_pos"), "not a number")
        })?;
        rng.set_word_pos(pos);
        progress = ck.meta.progress;
        // A completed run's last checkpoint says "no more"; continued, it checkpoints on.
        progress.next_checkpoint = next_boundary(progress.step, cfg.checkpoint_interval);
        match progress.log_lengths {
            Some(n) => n.map(Keep::First),
            None => [Keep::UpToStep(progress.step); 3],
        }
    } else {
        [Keep::Nothing; 3]
    };
    // Every log is read and checked before any file changes: a resume refused on a corrupt
    // one leaves the run as it was.
    let (progress_csv, eval_csv, tb_dir) = (
        run_dir.join("progress.csv"),
        run_dir.join("eval.csv"),
        run_dir.join("tb"),
    );
    let progress_text = Csv::start_text(&progress_csv, PROGRESS_HEADER, keep[0])?;
    let eval_text = Csv::start_text(&eval_csv, EVAL_HEADER, keep[1])?;
    let tb_kept = EventWriter::kept_records(&tb_dir, keep[2])?;
    if write_config {
        origami_core::fsutil::write_atomic(
            &run_dir.join("config.toml"),
            cfg.to_toml()?.as_bytes(),
        )?;
    }
    write_run_json(run_dir, &cfg, obs_dim, act_dim, opts)?;
    let mut logs = Logs {
        progress: Csv::create(&progress_csv, &progress_text)?,
        eval: Csv::create(&eval_csv, &eval_text)?,
        tb: EventWriter::create(&tb_dir, tb_kept)?,
    };
    let mut windows = (
        VecDeque::from(progress.recent_returns.clone()),
        VecDeque::from(progress.recent_successes.clone()),
    );
    let bar = progress_bar(opts.progress_bar, cfg.total_steps, progress.step);
    let session = Instant::now();
    let (session_start_step, wall_before) = (progress.step, progress.wall_s);
    let n = collector.num_envs();
    let mut batch = Batch::default();
    let mut noise = Vec::new();
    let mut guided = Vec::with_capacity(n);
    let demo_rows = (cfg.demo_ratio * cfg.batch_size as f64).round() as usize;
    while progress.step < cfg.total_steps {
        if opts.stop_after_steps.is_some_and(|s| progress.step >= s) {
            logs.tb.flush()?;
            bar.abandon();
            return Ok(summary(&cfg, &progress, &sac, None, false, opts));
        }
        let demo_phase = progress.step < cfg.demo_steps;
        let dagger_phase =
            !demo_phase && progress.step < cfg.demo_steps.saturating_add(cfg.dagger_steps);
        let mut labels = None;
        let mut actions = if let Some(d) = demonstrator.as_deref_mut().filter(|_| demo_phase) {
            demo_actions(d, &collector, &space)?
        } else if let Some(d) = demonstrator.as_deref_mut().filter(|_| dagger_phase) {
            labels = Some(demo_actions(d, &collector, &space)?);
            sac.act(collector.obs(), n, None)?
        } else if progress.step < cfg.learning_starts {
            (0..n)
                .flat_map(|_| space.sample(&mut rng))
                .collect::<Vec<f32>>()
        } else {
            normals(&mut rng, n * act_dim, &mut noise);
            sac.act(collector.obs(), n, Some(&noise))?
        };
        // Jump-start roll-ins: the demonstrator takes over each episode's first steps.
        guided.clear();
        guided.resize(n, false);
        if let Some(d) = demonstrator.as_deref_mut().filter(|_| !demo_phase) {
            for i in 0..n {
                let h = guide_len(&cfg, &progress, collector.episode_seed(i));
                if collector.episode_len(i) < h {
                    guided[i] = true;
                    demo_action(
                        d,
                        &collector,
                        i,
                        &space,
                        &mut actions[i * act_dim..][..act_dim],
                    )?;
                }
            }
        }
        // A demonstration is labelled by its own action, stored only while the labels can
        // stay the buffer's first rows (a checkpoint from before labels has none; the
        // sampler then falls back to the actions taken, the same thing).
        let labels = if demo_phase {
            (cfg.her_future_goals == 0
                && cfg.n_step == 1
                && replay.labelled() == replay.len()
                && replay.len() + n <= replay.capacity())
            .then_some(&actions[..])
        } else {
            labels.as_deref()
        };
        let finished = collector.step_labelled(&actions, labels, &guided, &mut replay)?;
        if demo_phase || dagger_phase {
            progress.demo_transitions = replay.len() as u64;
        }
        progress.step += n as u64;
        for f in finished {
            progress.episodes += 1;
            push_window(&mut windows.0, f.episode_return);
            push_window(&mut windows.1, f.success);
            pace_guide(&cfg, &mut progress, &windows.1);
            logs.tb
                .scalar("charts/episodic_return", f.episode_return, progress.step)?;
            logs.tb
                .scalar("charts/episodic_length", f.length as f64, progress.step)?;
        }
        if progress.step >= cfg.learning_starts {
            let due = (progress.step - cfg.learning_starts) / cfg.env_steps_per_update;
            // n-step rows arrive when their episode ends: no update before the first.
            while sac.updates() < due && !replay.is_empty() {
                replay.sample_mixed_into(
                    cfg.batch_size,
                    progress.demo_transitions as usize,
                    demo_rows,
                    &mut rng,
                    &mut batch,
                )?;
                normals(&mut rng, 2 * cfg.batch_size * act_dim, &mut noise);
                progress.last_update = Some(sac.update(&batch, &noise)?);
            }
        }
        progress.recent_returns = windows.0.iter().copied().collect();
        progress.recent_successes = windows.1.iter().copied().collect();
        let sps =
            (progress.step - session_start_step) as f64 / session.elapsed().as_secs_f64().max(1e-9);
        if progress.step >= progress.next_log {
            if cfg.guide_horizon > 0 {
                let cap = guide_cap(&cfg, &progress) as f64;
                logs.tb.scalar("charts/guide_cap", cap, progress.step)?;
            }
            log_progress(&mut logs, &progress, sac.updates(), sps)?;
            progress.next_log = next_boundary(progress.step, cfg.log_interval);
        }
        if progress.step >= progress.next_eval {
            let r = evaluate(
                &sac,
                &mut eval_env,
                cfg.eval_episodes,
                cfg.seed,
                cfg.eval_max_episode_steps,
            )?;
            log_eval(&mut logs, progress.step, &r, false)?;
            progress.next_eval = next_boundary(progress.step, cfg.eval_interval);
        }
        if progress.step >= progress.next_checkpoint {
            progress.next_checkpoint = next_boundary(progress.step, cfg.checkpoint_interval);
            progress.wall_s = wall_before + session.elapsed().as_secs_f64();
            progress.log_lengths = Some(logs.lengths());
            logs.tb.flush()?;
            save(
                run_dir, &cfg, &progress, &sac, &collector, &replay, &rng, &space, opts,
            )?;
        }
        bar.set_position(progress.step.min(cfg.total_steps));
        bar.set_message(bar_message(&progress, &windows.1));
    }
    let final_eval = evaluate(
        &sac,
        &mut eval_env,
        cfg.final_eval_episodes,
        cfg.seed,
        cfg.eval_max_episode_steps,
    )?;
    // The final checkpoint's logs end before the final evaluation: resumed, the run
    // evaluates again (or trains on) and logs it once.
    progress.log_lengths = Some(logs.lengths());
    log_eval(&mut logs, progress.step, &final_eval, true)?;
    logs.tb.flush()?;
    progress.wall_s = wall_before + session.elapsed().as_secs_f64();
    progress.next_checkpoint = u64::MAX;
    save(
        run_dir, &cfg, &progress, &sac, &collector, &replay, &rng, &space, opts,
    )?;
    bar.finish_and_clear();
    let s = summary(&cfg, &progress, &sac, Some(&final_eval), true, opts);
    origami_core::fsutil::write_json_atomic(&run_dir.join("summary.json"), &s)?;
    origami_core::fsutil::write_json_atomic(&run_dir.join("final_eval.json"), &final_eval)?;
    Ok(s)
}

/// One action per environment from `d`, flat, clamped into `space`.
fn demo_actions<E: Env>(
    d: &mut dyn Demonstrator<E>,
    collector: &Collector<E>,
    space: &origami_core::env::BoxSpace,
) -> Result<Vec<f32>> {
    let dim = space.dim();
    let mut out = vec![0.0; collector.num_envs() * dim];
    for (i, row) in out.chunks_mut(dim.max(1)).enumerate() {
        demo_action(d, collector, i, space, row)?;
    }
    Ok(out)
}

/// Writes the demonstrator's action for environment `i`, clamped into the action space, to
/// `out`.
fn demo_action<E: Env>(
    d: &mut dyn Demonstrator<E>,
    collector: &Collector<E>,
    i: usize,
    space: &origami_core::env::BoxSpace,
    out: &mut [f32],
) -> Result<()> {
    let (low, high) = (space.low(), space.high());
    let a = d.act(i, &collector.envs()[i], collector.episode_len(i) == 0)?;
    if a.len() != space.dim() || a.iter().any(|v| !v.is_finite()) {
        return Err(OrigamiError::Env(format!(
            "demonstrator gave environment {i} the action {a:?}: expected {} finite values",
            space.dim()
        )));
    }
    for (k, (o, v)) in out.iter_mut().zip(&a).enumerate() {
        *o = v.clamp(low[k], high[k]);
    }
    Ok(())
}

/// Mixed into an episode's seed for its jump-start draw, so that the roll-in length is a
/// function of the episode and the run's progress alone (nothing more for a checkpoint to
/// keep).
const GUIDE_SALT: u64 = 0x4a53_524c_5f68_6f72;

/// The jump-start roll-in cap at the run's step: [`SacConfig::guide_horizon`] at 0,
/// falling linearly to 0 at [`SacConfig::guide_steps`], or with
/// [`SacConfig::guide_success`] the success-paced cap, until `guide_steps`.
fn guide_cap(cfg: &SacConfig, progress: &Progress) -> usize {
    if progress.step >= cfg.guide_steps {
        return 0;
    }
    if cfg.guide_success > 0.0 {
        return progress.guide_cap.unwrap_or(cfg.guide_horizon);
    }
    let left = u128::from(cfg.guide_steps - progress.step);
    (cfg.guide_horizon as u128 * left / u128::from(cfg.guide_steps)) as usize
}

/// Counts a finished training episode toward the success-paced cap and lowers the cap by a
/// tenth of the horizon once a full window of episodes since it last fell met
/// [`SacConfig::guide_success`].
fn pace_guide(cfg: &SacConfig, progress: &mut Progress, successes: &VecDeque<bool>) {
    if cfg.guide_success <= 0.0 || cfg.guide_horizon == 0 {
        return;
    }
    progress.guide_episodes += 1;
    let rate = mean(successes.iter().map(|&s| f64::from(u8::from(s)))).unwrap_or(0.0);
    if progress.guide_episodes >= WINDOW as u64 && rate >= cfg.guide_success {
        let cap = progress.guide_cap.unwrap_or(cfg.guide_horizon);
        progress.guide_cap = Some(cap.saturating_sub(cfg.guide_horizon.div_ceil(10)));
        progress.guide_episodes = 0;
    }
}

/// How many first steps of the episode reset with `episode_seed` the demonstrator acts, asked
/// at the run's step: a uniform draw from 0 to [`guide_cap`] fixed by the episode's seed.
/// It never grows as the cap falls, so the roll-in stays one unbroken prefix of the episode.
fn guide_len(cfg: &SacConfig, progress: &Progress, episode_seed: u64) -> usize {
    let cap = guide_cap(cfg, progress) as u128;
    if cap == 0 {
        return 0;
    }
    let u = u128::from(crate::collector::splitmix64(episode_seed ^ GUIDE_SALT));
    ((u * (cap + 1)) >> 64) as usize
}

/// The config of the run: the caller's for a new run (into an empty or new folder), the saved
/// one for a resume, with the caller's `total_steps` and `guide_success` (written back when
/// they changed). The success-paced cap's rate may change mid-run (e.g. lowered where the cap
/// stalled: the cap and its episode count carry on), not whether the cap is paced at all,
/// which would restart a linear run's cap at the horizon.
/// The run's config, and whether `config.toml` must be written with it (a new run, or a
/// resume's new budget or pace), which the caller does only once everything else checked.
fn settle_config(cfg: &SacConfig, run_dir: &Path, resume: bool) -> Result<(SacConfig, bool)> {
    cfg.validate()?;
    let path = run_dir.join("config.toml");
    if resume {
        let mut saved = SacConfig::from_toml_file(&path)?;
        if (saved.guide_success > 0.0) != (cfg.guide_success > 0.0) {
            return Err(OrigamiError::invalid(format!(
                "guide_success = {} cannot resume {}: its roll-in cap is {} (guide_success = {}); \
                 a resumed run may change a paced rate, not the schedule",
                cfg.guide_success,
                run_dir.display(),
                if saved.guide_success > 0.0 {
                    "paced by success"
                } else {
                    "linear"
                },
                saved.guide_success
            )));
        }
        let changed =
            (saved.total_steps, saved.guide_success) != (cfg.total_steps, cfg.guide_success);
        if changed {
            saved.total_steps = cfg.total_steps;
            saved.guide_success = cfg.guide_success;
            saved.validate()?;
        }
        return Ok((saved, changed));
    }
    // The caller made the folder, to lock it before this looks inside.
    refuse_used_folder(run_dir)?;
    // config.toml is written with the logs.
    Ok((cfg.clone(), true))
}

/// Refuses a new run's folder that holds anything (a folder not made yet is fine).
fn refuse_used_folder(run_dir: &Path) -> Result<()> {
    let used = match std::fs::read_dir(run_dir) {
        Ok(mut entries) => entries.next().is_some(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => false,
        Err(e) => return Err(OrigamiError::io(run_dir, e)),
    };
    if used {
        return Err(OrigamiError::invalid(format!(
            "{} is not empty: choose a new run directory, or resume this one",
            run_dir.display()
        )));
    }
    Ok(())
}

/// The caller's extra keys a checkpoint cannot be resumed without: what its networks and
/// replay buffer were made for.
const RUN_IDENTITY_KEYS: [&str; 2] = ["task", "obs"];

/// Holds `run_dir` for this process: a second process training in it (a job requeued while
/// the first still runs) would interleave its logs and race its checkpoint renames. The lock
/// is the directory's own (flock), released when the returned handle drops or the process
/// ends; where the file system has no locks the run goes on unguarded.
fn lock_run_dir(run_dir: &Path) -> Result<Option<std::fs::File>> {
    let Ok(dir) = std::fs::File::open(run_dir) else {
        return Ok(None);
    };
    // A child process forked by another thread (git, a test's binary) holds a copy of every
    // open file until its exec, the lock of a run that just ended included: a few tries
    // outlast that, while a run that trains holds the lock for good.
    for _ in 0..60 {
        match dir.try_lock() {
            Ok(()) => return Ok(Some(dir)),
            Err(std::fs::TryLockError::WouldBlock) => {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            Err(std::fs::TryLockError::Error(_)) => return Ok(None),
        }
    }
    Err(OrigamiError::invalid(format!(
        "{}: another process is training in this run directory (wait for it to end, or stop it)",
        run_dir.display()
    )))
}

fn write_run_json(
    run_dir: &Path,
    cfg: &SacConfig,
    obs_dim: usize,
    act_dim: usize,
    opts: &RunOptions,
) -> Result<()> {
    let path = run_dir.join("run.json");
    let mut revisions: Vec<String> = if opts.resume && path.exists() {
        let v: serde_json::Value = origami_core::fsutil::read_json(&path)?;
        v.get("git_revisions")
            .and_then(|r| serde_json::from_value(r.clone()).ok())
            .unwrap_or_default()
    } else {
        Vec::new()
    };
    revisions.push(git_revision());
    let json = serde_json::json!({
        "format": "origami-sac-run/1",
        "git_revision": revisions[0],
        "git_revisions": revisions,
        "origami_rl_version": env!("CARGO_PKG_VERSION"),
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "backend": cfg.backend,
        "extra": opts.extra,
    });
    origami_core::fsutil::write_json_atomic(&path, &json)
}

fn interval_start(interval: u64) -> u64 {
    if interval == 0 { u64::MAX } else { interval }
}

/// The first multiple of `interval` after `step` (never, for interval 0).
fn next_boundary(step: u64, interval: u64) -> u64 {
    match interval {
        0 => u64::MAX,
        _ => (step / interval + 1) * interval,
    }
}

fn normals<R: rand::Rng>(rng: &mut R, n: usize, out: &mut Vec<f32>) {
    out.clear();
    out.extend((0..n).map(|_| rng.sample::<f32, _>(StandardNormal)));
}

fn push_window<T>(w: &mut VecDeque<T>, v: T) {
    if w.len() == WINDOW {
        w.pop_front();
    }
    w.push_back(v);
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

fn log_progress(logs: &mut Logs, p: &Progress, updates: u64, sps: f64) -> Result<()> {
    let ret = mean(p.recent_returns.iter().copied());
    let succ = mean(p.recent_successes.iter().map(|&s| f64::from(u8::from(s))));
    let u = p.last_update;
    let pick = |f: fn(&UpdateStats) -> f64| u.as_ref().map(f);
    logs.progress.row(&[
        p.step.to_string(),
        updates.to_string(),
        p.episodes.to_string(),
        cell(ret),
        cell(succ),
        cell(pick(|u| u.qf1_loss)),
        cell(pick(|u| u.qf2_loss)),
        cell(pick(|u| u.actor_loss)),
        cell(pick(|u| u.alpha)),
        cell(pick(|u| u.alpha_loss)),
    ])?;
    let tb = &mut logs.tb;
    if let Some(s) = succ {
        tb.scalar("charts/success_rate", s, p.step)?;
    }
    tb.scalar("charts/SPS", sps, p.step)?;
    if let Some(u) = u {
        tb.scalar("losses/qf1_loss", u.qf1_loss, p.step)?;
        tb.scalar("losses/qf2_loss", u.qf2_loss, p.step)?;
        tb.scalar("losses/actor_loss", u.actor_loss, p.step)?;
        tb.scalar("losses/alpha", u.alpha, p.step)?;
        tb.scalar("losses/alpha_loss", u.alpha_loss, p.step)?;
    }
    tb.flush()
}

fn log_eval(logs: &mut Logs, step: u64, r: &EvalResult, is_final: bool) -> Result<()> {
    logs.eval.row(&[
        step.to_string(),
        r.episodes.len().to_string(),
        cell(Some(r.success_rate)),
        cell(Some(r.return_mean)),
        cell(Some(r.return_std)),
        u8::from(is_final).to_string(),
    ])?;
    logs.tb.scalar("eval/success_rate", r.success_rate, step)?;
    logs.tb.scalar("eval/return", r.return_mean, step)?;
    logs.tb.flush()
}

#[allow(clippy::too_many_arguments)]
fn save<E: Env>(
    run_dir: &Path,
    cfg: &SacConfig,
    progress: &Progress,
    sac: &Sac,
    collector: &Collector<E>,
    replay: &ReplayBuffer,
    rng: &rand_chacha::ChaCha8Rng,
    space: &origami_core::env::BoxSpace,
    opts: &RunOptions,
) -> Result<()> {
    let state = sac.state()?;
    let col = collector.state();
    let replay_arrays = cfg.save_replay_buffer.then(|| {
        let mut a = crate::arrays::Arrays::new();
        for (k, v) in replay.arrays() {
            a.insert(k, v.to_vec());
        }
        a
    });
    let meta = Meta {
        format: checkpoint::FORMAT.into(),
        obs_dim: sac.obs_dim(),
        act_dim: sac.act_dim(),
        action_low: space.low().to_vec(),
        action_high: space.high().to_vec(),
        obs_low: sac.obs_bounds().0.to_vec(),
        obs_high: sac.obs_bounds().1.to_vec(),
        config: cfg.clone(),
        progress: progress.clone(),
        rng_word_pos: rng.get_word_pos().to_string(),
        log_alpha: state.log_alpha,
        alpha_adam: state.alpha_adam,
        updates: state.updates,
        adam_steps: [state.actor_opt.t, state.critic_opt.t],
        episodes_started: col.episodes_started.clone(),
        episode_returns: col.returns.clone(),
        episode_successes: col.successes.clone(),
        episode_guided_steps: col.guided_steps.clone(),
        replay: cfg
            .save_replay_buffer
            .then(|| (replay.len(), replay.position())),
        extra: opts.extra.clone(),
    };
    Checkpoint {
        meta,
        sac: state,
        collector: col,
        replay: replay_arrays,
    }
    .write(run_dir)
}

fn summary(
    cfg: &SacConfig,
    p: &Progress,
    sac: &Sac,
    eval: Option<&EvalResult>,
    completed: bool,
    opts: &RunOptions,
) -> Summary {
    Summary {
        success_rate: eval.map_or(f64::NAN, |e| e.success_rate),
        return_mean: eval.map_or(f64::NAN, |e| e.return_mean),
        return_std: eval.map_or(f64::NAN, |e| e.return_std),
        eval_episodes: eval.map_or(0, |e| e.episodes.len()),
        steps: p.step,
        updates: sac.updates(),
        episodes: p.episodes,
        wall_s: p.wall_s,
        steps_per_s: if p.wall_s > 0.0 {
            p.step as f64 / p.wall_s
        } else {
            0.0
        },
        completed,
        git_revision: git_revision(),
        config: cfg.clone(),
        extra: opts.extra.clone(),
    }
}

fn progress_bar(show: bool, total: u64, pos: u64) -> indicatif::ProgressBar {
    let target = if show {
        indicatif::ProgressDrawTarget::stderr()
    } else {
        indicatif::ProgressDrawTarget::hidden()
    };
    let bar = indicatif::ProgressBar::with_draw_target(Some(total), target);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} steps, {per_sec}, eta {eta} {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_position(pos);
    bar
}

fn bar_message(p: &Progress, successes: &VecDeque<bool>) -> String {
    let rate = mean(successes.iter().map(|&s| f64::from(u8::from(s))));
    format!(
        "{} episodes, success {}",
        p.episodes,
        rate.map_or("-".into(), |r| format!("{:.0}%", 100.0 * r))
    )
}

/// Loads the policy of a checkpoint folder (or of the run directory holding it), for
/// evaluation; the replay buffer is not read.
pub fn load_policy(path: &Path) -> Result<(Sac, Meta)> {
    let dir = if path.join("meta.json").is_file() {
        path.to_path_buf()
    } else {
        checkpoint::find(path).ok_or_else(|| {
            OrigamiError::invalid(format!(
                "{}: neither a checkpoint nor a run directory with one",
                path.display()
            ))
        })?
    };
    let ck = Checkpoint::read(&dir, false)?;
    let space =
        origami_core::env::BoxSpace::new(ck.meta.action_low.clone(), ck.meta.action_high.clone())?;
    let device = ck.meta.config.backend.device()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut sac = Sac::new(&ck.meta.config, ck.meta.obs_dim, &space, &device, &mut rng)?;
    if !ck.meta.obs_low.is_empty() {
        sac.set_obs_bounds(&ck.meta.obs_low, &ck.meta.obs_high)?;
    }
    sac.load_state(&ck.sac)?;
    Ok((sac, ck.meta))
}

#[cfg(test)]
#[path = "train_tests.rs"]
mod tests;
