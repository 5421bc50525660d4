//! origami-sim figures: control steps per second of the simulated tasks with `gt` and
//! `origami` observations and random actions (resets included), on one thread (`env_steps_per_s`) and as
//! a vector env of four copies per core on all cores (`env_steps_per_s_all`; eight on the
//! project's 2-core machines, the training runs' default `num_envs`).

use super::{PerfOptions, Report, Section};
use origami_core::env::{SyncVecEnv, random_steps_per_s};
use origami_sim::{ParVecEnv, SimEnv, Task};
use serde_json::{Map, Value, json};

/// Simulator throughput.
pub struct SimEnvSteps;

fn env(task: Task, obs: &str) -> Result<SimEnv, String> {
    crate::tasks::make_env(task, obs).map_err(|e| e.to_string())
}

/// Control steps per second of one env on the calling thread.
fn single(task: Task, obs: &str, steps: usize) -> Result<f64, String> {
    let mut v = SyncVecEnv::new(vec![env(task, obs)?]).map_err(|e| e.to_string())?;
    random_steps_per_s(&mut v, steps, 0).map_err(|e| e.to_string())
}

/// Copies per core of the vector env: a batch of steps waits for its slowest thread, and
/// with one copy per core that wait is a whole step's spread (60 to 170 us); with four it is
/// about an eighth of the batch.
const ENVS_PER_CORE: usize = 4;

/// Control steps per second (all copies together, about `steps` of them) of a vector env of
/// [`ENVS_PER_CORE`] copies per core, and the copies and cores.
fn vectorised(task: Task, obs: &str, steps: usize) -> Result<(f64, usize, usize), String> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let k = ENVS_PER_CORE * cores;
    let steps_per_env = (steps / k).max(1);
    let envs = (0..k)
        .map(|_| env(task, obs))
        .collect::<Result<Vec<_>, _>>()?;
    let mut v = ParVecEnv::new(envs, cores).map_err(|e| e.to_string())?;
    let s = random_steps_per_s(&mut v, steps_per_env, 0).map_err(|e| e.to_string())?;
    Ok((s, k, cores))
}

impl Section for SimEnvSteps {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn run(&self, opts: &PerfOptions, report: &mut Report) -> Result<(), String> {
        let steps = if opts.quick { 300 } else { 6000 };
        let (mut one, mut all) = (Map::new(), Map::new());
        // The origami env's model is recorded and discovered once (or read from the cache)
        // when it is built, outside the timed loop.
        for (key, task, obs) in [
            ("ruler_gt", Task::Ruler, "gt"),
            ("ruler_origami", Task::Ruler, "origami"),
            ("knife_gt", Task::KnifeA, "gt"),
        ] {
            let s = single(task, obs, steps)?;
            report.row(
                "sim",
                format!("{key} control steps, 1 thread"),
                format!("{s:.0} /s"),
            );
            one.insert(key.into(), json!(s));
            let (s, k, cores) = vectorised(task, obs, steps)?;
            report.row(
                "sim",
                format!("{key} control steps, {k} envs on {cores} threads"),
                format!("{s:.0} /s"),
            );
            all.insert(key.into(), json!(s));
        }
        report.set("env_steps_per_s", Value::Object(one));
        report.set("env_steps_per_s_all", Value::Object(all));
        Ok(())
    }
}
