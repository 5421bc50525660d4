//! A vector environment that steps its copies on worker threads, with the auto-reset and
//! episode statistics of origami-core's [`SyncVecEnv`] (each copy is a one-env `SyncVecEnv`,
//! so the semantics are that type's, not a second implementation of them).
//!
//! Why not a rayon pool: a control step takes about 80 us, and handing two of them to a pool
//! and waiting for it cost about as much again on the project's VMs (thread wake-ups through
//! the kernel): 2 envs on 2 threads ran at 0.78x one env on one thread, where two independent
//! threads reach 1.46x (`cargo run --release -p origami-sim --example vec_bench`). Here the
//! calling thread and persistent workers take the copies one at a time from a shared counter
//! (a fixed share per thread left the faster thread waiting: steps vary from 60 to 170 us and
//! the VM's two cores do not run equally fast); a worker spins for [`SPIN`] after its share before it parks, so back-to-back steps never
//! go through the kernel, and a long pause between steps (a learner's update) costs one
//! wake-up that overlaps the caller's own share.

use origami_core::env::{
    BoxSpace, Env, Space, SyncVecEnv, VecEnv, VecReset, VecStep, check_batch_actions,
};
use origami_core::{OrigamiError, Result};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a worker waits for the next batch by spinning before it parks.
pub const SPIN: Duration = Duration::from_micros(300);

/// What the copies are asked to do.
enum Job {
    Reset(Option<u64>),
    Step(Vec<f32>),
}

/// One copy and its answer to the current batch.
struct Slot<E> {
    env: SyncVecEnv<E>,
    reset: Option<Result<VecReset>>,
    step: Option<Result<VecStep>>,
}

/// State shared by the caller and the workers.
struct Shared<E> {
    slots: Vec<Mutex<Slot<E>>>,
    job: RwLock<Job>,
    /// Bumped once per batch; a worker joins in when it sees a new value.
    generation: AtomicU64,
    /// The next copy of the current batch that no thread has taken yet.
    next: AtomicUsize,
    /// Workers still busy with the current batch.
    pending: AtomicUsize,
    shutdown: AtomicBool,
    threads: usize,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic inside an env is caught and reported below, so a poisoned lock only means that
    // copy's answer is an error already; its data are still there.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl<E: Env> Shared<E> {
    /// Runs the current job on copies taken one at a time from the batch's shared counter
    /// until none is left, so a thread that is slowed (a noisy core, a costly contact step)
    /// takes fewer copies instead of holding up the batch.
    fn run_share(&self) {
        let job = self.job.read().unwrap_or_else(|e| e.into_inner());
        loop {
            let i = self.next.fetch_add(1, Ordering::AcqRel);
            let Some(slot) = self.slots.get(i) else {
                return;
            };
            let mut slot = lock(slot);
            let panicked = || OrigamiError::Env(format!("vector env: env {i} panicked"));
            match &*job {
                Job::Reset(seed) => {
                    let seed = seed.map(|s| s.wrapping_add(i as u64));
                    let r = catch_unwind(AssertUnwindSafe(|| slot.env.reset(seed)));
                    slot.reset = Some(r.unwrap_or_else(|_| Err(panicked())));
                }
                Job::Step(actions) => {
                    let dim = actions.len() / self.slots.len();
                    let a = &actions[i * dim..(i + 1) * dim];
                    let r = catch_unwind(AssertUnwindSafe(|| slot.env.step(a)));
                    slot.step = Some(r.unwrap_or_else(|_| Err(panicked())));
                }
            }
        }
    }

    fn worker(&self) {
        let mut seen = 0;
        loop {
            let since = Instant::now();
            let mut spins = 0u32;
            loop {
                if self.shutdown.load(Ordering::Acquire) {
                    return;
                }
                let g = self.generation.load(Ordering::Acquire);
                if g != seen {
                    seen = g;
                    break;
                }
                spins = spins.wrapping_add(1);
                if !spins.is_multiple_of(64) || since.elapsed() < SPIN {
                    std::hint::spin_loop();
                } else {
                    // The caller unparks every worker after each new batch, so a wake-up
                    // is never lost (an unpark before the park makes the park return).
                    std::thread::park();
                }
            }
            self.run_share();
            self.pending.fetch_sub(1, Ordering::AcqRel);
        }
    }
}

/// K environments stepped in parallel by the calling thread and `threads - 1` workers, each
/// taking the next copy not yet taken; every copy keeps its index, seed and answer slot, so
/// which thread stepped it changes nothing in the results.
pub struct ParVecEnv<E: Env + Send + 'static> {
    shared: Arc<Shared<E>>,
    workers: Vec<JoinHandle<()>>,
    observation_space: Space,
    action_space: BoxSpace,
    running: bool,
    /// Whether `reset` has been called (see `vec_reset_seed`).
    reset_before: bool,
}

impl<E: Env + Send + 'static> ParVecEnv<E> {
    /// Vectorises `envs` on `threads` threads, the caller's included (0: one per core, at
    /// most one per env); fails when there are no envs or their spaces differ.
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
        let observation_space = first.observation_space().clone();
        let action_space = first.action_space().clone();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = if threads == 0 { cores } else { threads }.clamp(1, envs.len());
        let slots = envs
            .into_iter()
            .map(|e| {
                Ok(Mutex::new(Slot {
                    env: SyncVecEnv::new(vec![e])?,
                    reset: None,
                    step: None,
                }))
            })
            .collect::<Result<Vec<_>>>()?;
        let shared = Arc::new(Shared {
            slots,
            job: RwLock::new(Job::Reset(None)),
            generation: AtomicU64::new(0),
            next: AtomicUsize::new(0),
            pending: AtomicUsize::new(0),
            shutdown: AtomicBool::new(false),
            threads,
        });
        let mut workers = Vec::with_capacity(threads - 1);
        for w in 1..threads {
            let s = Arc::clone(&shared);
            let handle = std::thread::Builder::new()
                .name(format!("vec-env-{w}"))
                .spawn(move || s.worker())
                .map_err(|e| OrigamiError::Env(format!("vector env worker thread: {e}")));
            match handle {
                Ok(h) => workers.push(h),
                Err(e) => {
                    stop(&shared, &mut workers);
                    return Err(e);
                }
            }
        }
        Ok(Self {
            shared,
            workers,
            observation_space,
            action_space,
            running: false,
            reset_before: false,
        })
    }

    /// Calls `f` on sub-environment `i` (None when there is no such copy).
    pub fn with_env<R>(&self, i: usize, f: impl FnOnce(&E) -> R) -> Option<R> {
        self.shared.slots.get(i).map(|s| f(&lock(s).env.envs()[0]))
    }

    /// Threads that step the copies, the caller's included.
    pub fn threads(&self) -> usize {
        self.shared.threads
    }

    /// Runs `job` on every copy; their answers are left in the slots.
    fn run(&mut self, job: Job) {
        let shared = &self.shared;
        *shared.job.write().unwrap_or_else(|e| e.into_inner()) = job;
        shared.next.store(0, Ordering::Release);
        shared.pending.store(self.workers.len(), Ordering::Release);
        shared.generation.fetch_add(1, Ordering::AcqRel);
        for w in &self.workers {
            w.thread().unpark();
        }
        shared.run_share();
        let mut spins = 0u32;
        while shared.pending.load(Ordering::Acquire) != 0 {
            spins = spins.wrapping_add(1);
            if spins < 1 << 16 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }

    /// Takes every copy's answer in copy order (`pick` chooses the field of the batch run).
    fn answers<T>(&self, pick: impl Fn(&mut Slot<E>) -> Option<Result<T>>) -> Vec<Result<T>> {
        let missing = |i| {
            Err(OrigamiError::Env(format!(
                "vector env: env {i} did not answer"
            )))
        };
        (0..self.shared.slots.len())
            .map(|i| pick(&mut lock(&self.shared.slots[i])).unwrap_or_else(|| missing(i)))
            .collect()
    }

    /// Hands the reused action buffer back to the job slot's owner (the next step).
    fn take_actions_buffer(&self) -> Vec<f32> {
        match &mut *self.shared.job.write().unwrap_or_else(|e| e.into_inner()) {
            Job::Step(a) => std::mem::take(a),
            Job::Reset(_) => Vec::new(),
        }
    }
}

/// Stops and joins the workers.
fn stop<E>(shared: &Shared<E>, workers: &mut Vec<JoinHandle<()>>) {
    shared.shutdown.store(true, Ordering::Release);
    for w in workers.iter() {
        w.thread().unpark();
    }
    for w in workers.drain(..) {
        // A worker catches its envs' panics, so a join error is not expected; there is
        // nothing left to clean up either way.
        let _ = w.join();
    }
}

impl<E: Env + Send + 'static> Drop for ParVecEnv<E> {
    fn drop(&mut self) {
        stop(&self.shared, &mut self.workers);
    }
}

impl<E: Env + Send + 'static> VecEnv for ParVecEnv<E> {
    fn num_envs(&self) -> usize {
        self.shared.slots.len()
    }

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<VecReset> {
        self.running = false;
        let n = self.num_envs();
        let mut out = VecReset {
            obs: Vec::with_capacity(n),
            infos: Vec::with_capacity(n),
        };
        let seed = origami_core::env::vec_reset_seed(seed, self.reset_before);
        self.run(Job::Reset(seed));
        for r in self.answers(|s| s.reset.take()) {
            let r = r?;
            out.obs.extend(r.obs);
            out.infos.extend(r.infos);
        }
        self.reset_before = true;
        self.running = true;
        Ok(out)
    }

    fn step(&mut self, actions: &[f32]) -> Result<VecStep> {
        let n = self.num_envs();
        check_batch_actions(self.running, &self.action_space, n, actions)?;
        let mut buf = self.take_actions_buffer();
        buf.clear();
        buf.extend_from_slice(actions);
        let mut envs = Vec::with_capacity(n);
        let mut failed = None;
        self.run(Job::Step(buf));
        for r in self.answers(|s| s.step.take()) {
            match r {
                Ok(s) => envs.extend(s.envs),
                Err(e) => {
                    failed.get_or_insert(e);
                }
            }
        }
        if let Some(e) = failed {
            self.running = false;
            return Err(e);
        }
        Ok(VecStep { envs })
    }
}
