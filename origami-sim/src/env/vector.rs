//! A vector environment that steps its copies on a thread pool, with the auto-reset and
//! episode statistics of origami-core's [`SyncVecEnv`] (each copy is a one-env `SyncVecEnv`,
//! so the semantics are that type's, not a second implementation of them).

use origami_core::env::{
    BoxSpace, Env, Space, SyncVecEnv, VecEnv, VecReset, VecStep, check_batch_actions,
};
use origami_core::{OrigamiError, Result};
use rayon::prelude::*;

/// K environments stepped in parallel on a rayon pool.
pub struct ParVecEnv<E> {
    envs: Vec<SyncVecEnv<E>>,
    pool: rayon::ThreadPool,
    running: bool,
}

impl<E: Env + Send> ParVecEnv<E> {
    /// Vectorises `envs` on a pool of `threads` threads (0: one per core); fails when there are
    /// no envs or their spaces differ.
    pub fn new(envs: Vec<E>, threads: usize) -> Result<Self> {
        let first = envs
            .first()
            .ok_or_else(|| OrigamiError::invalid("vector env of no envs"))?;
        if let Some(i) = envs.iter().position(|e| {
            e.observation_space() != first.observation_space()
                || e.action_space() != first.action_space()
        }) {
            return Err(OrigamiError::invalid(format!(
                "vector env: env {i} has other spaces than env 0"
            )));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| OrigamiError::Env(format!("vector env thread pool: {e}")))?;
        let envs = envs
            .into_iter()
            .map(|e| SyncVecEnv::new(vec![e]))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            envs,
            pool,
            running: false,
        })
    }

    /// Sub-environment `i`.
    pub fn env(&self, i: usize) -> Option<&E> {
        self.envs.get(i).map(|v| &v.envs()[0])
    }

    /// Threads of the pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }
}

impl<E: Env + Send> VecEnv for ParVecEnv<E> {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn observation_space(&self) -> &Space {
        self.envs[0].observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        self.envs[0].action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<VecReset> {
        self.running = false;
        let results: Vec<Result<VecReset>> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .enumerate()
                .map(|(i, e)| e.reset(seed.map(|s| s.wrapping_add(i as u64))))
                .collect()
        });
        let mut out = VecReset {
            obs: Vec::with_capacity(self.envs.len()),
            infos: Vec::with_capacity(self.envs.len()),
        };
        for r in results {
            let r = r?;
            out.obs.extend(r.obs);
            out.infos.extend(r.infos);
        }
        self.running = true;
        Ok(out)
    }

    /// As [`SyncVecEnv::step`]: fails before the first reset, on a wrong `actions` length or a
    /// non-finite action (every env left as it was), or when a sub-environment fails, after
    /// which it refuses to step until `reset`.
    fn step(&mut self, actions: &[f32]) -> Result<VecStep> {
        let dim = self.action_space().dim();
        let n = self.envs.len();
        check_batch_actions(self.running, self.action_space(), n, actions)?;
        let results: Vec<Result<VecStep>> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .enumerate()
                .map(|(i, e)| e.step(&actions[i * dim..(i + 1) * dim]))
                .collect()
        });
        let mut envs = Vec::with_capacity(n);
        for r in results {
            match r {
                Ok(s) => envs.extend(s.envs),
                Err(e) => {
                    self.running = false;
                    return Err(e);
                }
            }
        }
        Ok(VecStep { envs })
    }
}
