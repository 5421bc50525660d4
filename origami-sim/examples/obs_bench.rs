//! What the camera-based observation costs: control steps per second of the ruler task with
//! `gt` and `origami` observations (random actions, resets included), measured in alternating
//! rounds on one thread, by wall time and by the thread's own CPU time (Linux
//! `/proc/thread-self/schedstat`, which other processes on a busy host do not inflate); prints
//! the cost ratios.
//!
//! `cargo run --release -p origami-sim --example obs_bench [-- STEPS ROUNDS]`

use origami_core::env::{SyncVecEnv, random_steps_per_s};
use origami_sim::perception::make_env;
use origami_sim::{EnvConfig, Task};

fn main() {
    let mut args = std::env::args().skip(1);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(3000);
    let rounds: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(5);
    let mut envs: Vec<(&str, SyncVecEnv<_>)> = ["gt", "origami"]
        .into_iter()
        .map(|obs| {
            let env = make_env(EnvConfig::new(Task::Ruler), obs, 0).expect("ruler env");
            (obs, SyncVecEnv::new(vec![env]).expect("vector env of one"))
        })
        .collect();
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for round in 0..rounds {
        let mut rates = Vec::new();
        let mut cpu_us = Vec::new();
        for (_, v) in envs.iter_mut() {
            let c0 = thread_cpu_ns();
            rates.push(random_steps_per_s(v, steps, round as u64).expect("rollout"));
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
    components(&mut envs[0].1, steps);
    for (name, mut r) in [("wall", wall), ("CPU", cpu)] {
        if !r.is_empty() {
            r.sort_by(f64::total_cmp);
            println!("median cost ratio ({name} time) {:.2}x", r[r.len() / 2]);
        }
    }
}

/// The two parts of the `origami` observation timed alone on the scenes of a `gt` rollout:
/// the tracker (projection, noise, one ray per keypoint) and the estimator (Δq̂).
fn components(gt: &mut SyncVecEnv<origami_sim::SimEnv>, steps: usize) {
    use origami_core::env::VecEnv;
    use origami_core::env::so101::DeltaQ;
    use origami_sim::perception::{SimCamera, Tracker, TrackerConfig, model_for};
    use rand::SeedableRng;
    let model = model_for(&EnvConfig::new(Task::Ruler), 0).expect("ruler model");
    let mut tracker =
        Tracker::new(model.keypoints.clone(), TrackerConfig::default()).expect("tracker");
    let mut delta_q = DeltaQ::new(&model.model).expect("estimator");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (lo, hi) = (
        gt.action_space().low().to_vec(),
        gt.action_space().high().to_vec(),
    );
    gt.reset(Some(7)).expect("reset");
    let (mut t_track, mut t_est, mut n) = (0.0, 0.0, 0usize);
    let mut out = Vec::new();
    let mut a = vec![0.0f32; lo.len()];
    for _ in 0..steps {
        for (d, x) in a.iter_mut().enumerate() {
            *x = rand::RngExt::random_range(&mut rng, lo[d]..=hi[d]);
        }
        gt.step(&a).expect("step");
        let scene = gt.envs()[0].scene().expect("scene");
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
