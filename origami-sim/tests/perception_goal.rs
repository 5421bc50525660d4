//! The camera modes' goal view is taken with the arm parked out of view (as the demonstration
//! was), so a link that the arm at home would hide still has a goal estimate.

use origami_core::env::Env;
use origami_core::env::so101::ARM_OBS_LEN;
use origami_sim::{EnvConfig, Task};

#[test]
fn the_arm_at_home_does_not_hide_the_goal() {
    // knife-a seeds 12, 42 and 96 place the knife where the arm at home hides the whole blade:
    // with the goal seen from there, the blade had no goal estimate and Δq̂ stayed 0 all
    // episode (found by `experiments --example dq_error`).
    let mut env =
        origami_sim::perception::make_env(EnvConfig::new(Task::KnifeA), "origami", 0).unwrap();
    for seed in [12, 42, 96] {
        let (obs, _) = env.reset(Some(seed)).unwrap();
        let dq_hat = f64::from(obs.flatten().unwrap()[ARM_OBS_LEN]);
        let episode = env.episode().unwrap();
        let dq = episode.goal_q[0] - env.scene().unwrap().object_configuration()[0];
        // The model's slide axis may point either way; the magnitude is the simulator's.
        assert!(dq.abs() > 0.015, "seed {seed}: Δq {dq}");
        assert!(
            (dq_hat.abs() - dq.abs()).abs() < 1e-3,
            "seed {seed}: Δq̂ {dq_hat} m against the true Δq {dq} m"
        );
    }
}
