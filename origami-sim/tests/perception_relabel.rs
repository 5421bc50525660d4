//! Hindsight relabelling of the `origami` mode with the root's displacement observed: asking
//! step t for the state seen at a later step t' rewrites Δq̂ and the root's (dx, dy, dyaw) as
//! the change between the two frames' estimates, which must follow what truly moved (the
//! joints' change, the root's centre of mass and heading) within the camera's errors.

use origami_core::env::{Env, Observation, relabel_observation};
use origami_sim::perception::make_env;
use origami_sim::{EnvConfig, ScriptedPolicy, Task};

fn vector(o: &Observation) -> Vec<f32> {
    o.as_vector().unwrap().to_vec()
}

#[test]
fn origami_relabels_follow_the_true_motion_between_the_frames() {
    let mut cfg = EnvConfig::new(Task::Ruler);
    cfg.root_pose_obs = true;
    let mut e = make_env(cfg, "origami", 0).unwrap();
    let goal = e.goal_relabel().expect("Δq̂ and the root's displacement");
    let dof = Task::Ruler.object().dof();
    let (start, len) = goal.goal_slot();
    assert_eq!((len, goal.goal_angles()), (dof + 3, &[dof + 2][..]));
    let heading = |p: &nalgebra::Isometry3<f64>| {
        let m = p.rotation.to_rotation_matrix();
        m[(1, 0)].atan2(m[(0, 0)])
    };
    // (observation, true q, root centre of mass, root heading) along an episode in which
    // the expert's pushes move the root by more than 5 mm (tests/env.rs, the same seed).
    // Measured: off by at most 0.005 rad, 0.4 mm and 0.001 rad; the bounds leave room for
    // the camera's noise, not for a sign or a frame.
    let mut policy = ScriptedPolicy::memoryless();
    let mut states = Vec::new();
    let (mut obs, _) = e.reset(Some(1)).unwrap();
    for _ in 0..200 {
        let scene = e.scene().unwrap();
        let root = scene.object().root;
        states.push((
            vector(&obs),
            scene.object_configuration(),
            scene.object_link_com(root),
            heading(&scene.object_link_pose(root)),
        ));
        let s = e.step(&policy.act(&e)).unwrap();
        if s.done() {
            break;
        }
        obs = s.obs;
    }
    let (mut worst_q, mut worst_m, mut worst_rad, mut moved) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for t in (0..states.len()).step_by(5) {
        for f in (t..states.len()).step_by(9) {
            let (obs_t, q_t, c_t, y_t) = &states[t];
            let (obs_f, q_f, c_f, y_f) = &states[f];
            let mut relabelled = obs_t.clone();
            relabel_observation(&mut relabelled, obs_f, (start, len), goal.goal_angles());
            let slot: Vec<f64> = relabelled[start..start + len]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            for j in 0..dof {
                worst_q = worst_q.max((slot[j] - (q_f[j] - q_t[j])).abs());
            }
            let d = c_f - c_t;
            worst_m = worst_m.max((slot[dof] - d.x).hypot(slot[dof + 1] - d.y));
            let turn = (y_f - y_t + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            worst_rad = worst_rad.max((slot[dof + 2] - turn).abs());
            moved = moved.max(d.xy().norm());
        }
    }
    assert!(moved > 5e-3, "the root hardly moved: {moved} m");
    assert!(worst_q < 0.02, "Δq̂ off the joints' change by {worst_q} rad");
    assert!(
        worst_m < 0.002,
        "root displacement off the centre of mass's motion by {worst_m} m"
    );
    assert!(worst_rad < 0.01, "heading change off by {worst_rad} rad");
}
