//! What the camera-based observation costs: control steps per second of the ruler task with
//! `gt` and `origami` observations (resets included), measured in alternating rounds on one
//! thread, by wall time and by the thread's own CPU time (Linux `/proc/thread-self/schedstat`,
//! which other processes on a busy host do not inflate); prints the cost ratios.
//!
//! `cargo run --release -p origami-sim --example obs_bench [-- STEPS ROUNDS random|scripted]`
//!
//! `random` (the default) takes uniformly random actions, which rarely touch the ruler: its
//! links mostly lie still and the tracker reuses their rays. `scripted` runs the memoryless
//! scripted policy, which pushes the links nearly every step (the costly case).

use origami_core::env::Env;
use origami_sim::perception::make_env;
use origami_sim::{EnvConfig, ScriptedPolicy, SimEnv, Task};
use rand::{RngExt, SeedableRng};

/// Who acts in the timed rollouts.
#[derive(Clone, Copy, PartialEq)]
enum Actor {
    Random,
    Scripted,
}

/// Control steps per second of `steps` steps of `env` from a reset with `seed`, resetting
/// after each episode.
fn steps_per_s(env: &mut SimEnv, actor: Actor, steps: usize, seed: u64) -> f64 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut policy = ScriptedPolicy::memoryless();
    let mut episode = seed;
    env.reset(Some(episode)).expect("reset");
    let t0 = std::time::Instant::now();
    for _ in 0..steps {
        let a: Vec<f32> = match actor {
            Actor::Random => (0..3).map(|_| rng.random_range(-1.0..=1.0)).collect(),
            Actor::Scripted => policy.act(env).to_vec(),
        };
        if env.step(&a).expect("step").done() {
            episode += 1000;
            env.reset(Some(episode)).expect("reset");
            policy.reset();
        }
    }
    steps as f64 / t0.elapsed().as_secs_f64()
}

fn main() {
    let mut args = std::env::args().skip(1);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(3000);
    let rounds: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(5);
    let actor = match args.next().as_deref() {
        None | Some("random") => Actor::Random,
        Some("scripted") => Actor::Scripted,
        Some(other) => {
            eprintln!("obs_bench: actor {other:?}: expected random or scripted");
            std::process::exit(2);
        }
    };
    let mut envs: Vec<(&str, SimEnv)> = ["gt", "origami"]
        .into_iter()
        .map(|obs| {
            let env = make_env(EnvConfig::new(Task::Ruler), obs, 0).expect("ruler env");
            (obs, env)
        })
        .collect();
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for round in 0..rounds {
        let mut rates = Vec::new();
        let mut cpu_us = Vec::new();
        for (_, env) in envs.iter_mut() {
            let c0 = thread_cpu_ns();
            rates.push(steps_per_s(env, actor, steps, round as u64));
            cpu_us.push(
                thread_cpu_ns()
                    .zip(c0)
                    .map(|(a, b)| (a - b) as f64 / 1e3 / steps as f64),
            );
        }
        let ratio = rates[0] / rates[1];
        print!(
            "round {round}: {} {:.0} steps/s, {} {:.0} steps/s: origami costs {ratio:.2}x gt",
            envs[0].0, rates[0], envs[1].0, rates[1]
        );
        wall.push(ratio);
        if let [Some(g), Some(o)] = cpu_us[..] {
            println!(
                "; CPU time per step gt {g:.1} us, origami {o:.1} us: {:.2}x",
                o / g
            );
            cpu.push(o / g);
        } else {
            println!();
        }
    }
    components(&mut envs[0].1, actor, steps);
    for (name, mut r) in [("wall", wall), ("CPU", cpu)] {
        if !r.is_empty() {
            r.sort_by(f64::total_cmp);
            println!("median cost ratio ({name} time) {:.2}x", r[r.len() / 2]);
        }
    }
}

/// The two parts of the `origami` observation timed alone on the scenes of a `gt` rollout:
/// the tracker (projection, noise, one ray per keypoint) and the estimator (Δq̂).
fn components(gt: &mut SimEnv, actor: Actor, steps: usize) {
    use origami_core::env::so101::DeltaQ;
    use origami_sim::perception::{SimCamera, Tracker, TrackerConfig, model_for};
    let model = model_for(&EnvConfig::new(Task::Ruler), 0).expect("ruler model");
    let mut tracker =
        Tracker::new(model.keypoints.clone(), TrackerConfig::default()).expect("tracker");
    let mut delta_q = DeltaQ::new(&model.model).expect("estimator");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut policy = ScriptedPolicy::memoryless();
    gt.reset(Some(7)).expect("reset");
    let (mut t_track, mut t_est, mut n) = (0.0, 0.0, 0usize);
    let mut out = Vec::new();
    for _ in 0..steps {
        let a: Vec<f32> = match actor {
            Actor::Random => (0..3).map(|_| rng.random_range(-1.0..=1.0)).collect(),
            Actor::Scripted => policy.act(gt).to_vec(),
        };
        if gt.step(&a).expect("step").done() {
            gt.reset(Some(7 + n as u64)).expect("reset");
            policy.reset();
            tracker.reset();
        }
        let scene = gt.scene().expect("scene");
        let camera = SimCamera::of_scene(scene).expect("camera");
        let t0 = std::time::Instant::now();
        tracker.observe(scene, &camera, &mut rng).expect("track");
        let t1 = std::time::Instant::now();
        out.clear();
        delta_q
            .push(tracker.points(), tracker.visible(), &mut out)
            .expect("estimate");
        t_track += (t1 - t0).as_secs_f64();
        t_est += t1.elapsed().as_secs_f64();
        n += 1;
    }
    let k = model.keypoints.len() as f64;
    println!(
        "alone: tracker {:.1} us per frame ({:.0} ns per keypoint), estimator {:.1} us ({:.0} ns per keypoint), {} keypoints",
        t_track / n as f64 * 1e6,
        t_track / n as f64 / k * 1e9,
        t_est / n as f64 * 1e6,
        t_est / n as f64 / k * 1e9,
        k
    );
}

/// CPU time this thread has run, ns (None where the kernel does not say).
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}
