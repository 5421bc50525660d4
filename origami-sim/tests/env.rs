//! The environment's contract: determinism, bad actions, clipping, rewards and success against
//! the closed form, the vector env against origami-core's SyncVecEnv.

use origami_core::env::{Env, Observation, SyncVecEnv, VecEnv};
use origami_sim::env::task::{Placement, sample_episode, score};
use origami_sim::objects::knife::KnifeParams;
use origami_sim::objects::ruler::RulerParams;
use origami_sim::scene::arm::fingertip_radius_m;
use origami_sim::{EnvConfig, ObsMode, ParVecEnv, Scene, ScriptedPolicy, SimEnv, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn env(task: Task) -> SimEnv {
    SimEnv::new(EnvConfig::new(task), ObsMode::Gt).unwrap()
}

fn actions(seed: u64, n: usize) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| [0; 3].map(|_| rng.random_range(-1.0..1.0)))
        .collect()
}

fn vector(o: &Observation) -> Vec<f32> {
    o.as_vector().unwrap().to_vec()
}

#[test]
fn same_seed_same_actions_give_bit_identical_episodes() {
    for task in [Task::Ruler, Task::KnifeC] {
        let run = || {
            let mut e = env(task);
            let mut trace = Vec::new();
            for ep in 0..2 {
                let (obs, _) = e.reset(if ep == 0 { Some(42) } else { None }).unwrap();
                trace.push(
                    vector(&obs)
                        .iter()
                        .map(|v| v.to_bits() as u64)
                        .collect::<Vec<_>>(),
                );
                for a in actions(ep, 30) {
                    let s = e.step(&a).unwrap();
                    let mut row: Vec<u64> =
                        vector(&s.obs).iter().map(|v| v.to_bits() as u64).collect();
                    row.push(s.reward.to_bits());
                    trace.push(row);
                    if s.done() {
                        break;
                    }
                }
            }
            trace
        };
        let (a, b) = (run(), run());
        assert_eq!(a, b, "{}", task.name());
        // A different seed is a different episode.
        let mut e = env(task);
        let (o1, _) = e.reset(Some(42)).unwrap();
        let (o2, _) = e.reset(Some(43)).unwrap();
        assert_ne!(vector(&o1), vector(&o2));
    }
}

#[test]
fn nan_actions_are_errors_and_leave_the_episode_usable() {
    let mut e = env(Task::Ruler);
    assert!(e.step(&[0.0, 0.0, 0.0]).is_err(), "step before reset");
    e.reset(Some(1)).unwrap();
    let q0 = e.scene().unwrap().arm_q().to_vec();
    let err = e.step(&[0.0, f32::NAN, 0.0]).unwrap_err();
    assert!(err.is_bad_input(), "{err}");
    assert!(e.step(&[0.0, 0.0]).unwrap_err().is_bad_input());
    assert_eq!(
        e.scene().unwrap().arm_q().to_vec(),
        q0,
        "a refused action moved the arm"
    );
    assert!(e.step(&[0.0, 0.0, 0.5]).is_ok());
}

#[test]
fn out_of_bounds_actions_are_clipped() {
    let mut a = env(Task::KnifeA);
    let mut b = env(Task::KnifeA);
    a.reset(Some(7)).unwrap();
    b.reset(Some(7)).unwrap();
    for _ in 0..5 {
        let sa = a.step(&[5.0, -7.0, 0.25]).unwrap();
        let sb = b.step(&[1.0, -1.0, 0.25]).unwrap();
        assert_eq!(sa.obs, sb.obs);
        assert_eq!(sa.reward, sb.reward);
    }
    // A full-scale command moves the tool point at most 1 cm per step (the IK shortens it).
    let p0 = a.scene().unwrap().tool_pose().translation.vector;
    a.step(&[1.0, 1.0, 1.0]).unwrap();
    let p1 = a.scene().unwrap().tool_pose().translation.vector;
    assert!((p1 - p0).norm() <= 0.01 + 1e-6, "{}", (p1 - p0).norm());
}

#[test]
fn rewards_at_the_goal_are_the_closed_form_maxima_and_succeed() {
    for task in Task::ALL {
        let e = {
            let mut e = env(task);
            e.reset(Some(11)).unwrap();
            e
        };
        let episode = e.episode().unwrap().clone();
        let scene = e.scene().unwrap();
        // The start is not a success: the minimum displacement keeps a link > 1 cm away.
        let start = score(scene, &episode);
        assert!(
            !start.success && start.max_link_error_m > 0.01,
            "{task:?}: {start:?}"
        );
        assert!(start.reward < 0.0);
        let goal_scene = Scene::new(
            scene.object(),
            scene.config(),
            &episode.root_pose,
            &episode.goal_q,
            scene.arm_q(),
        )
        .unwrap();
        let at_goal = score(&goal_scene, &episode);
        assert!(at_goal.success, "{task:?}: {at_goal:?}");
        // Maximum: 10 (success bonus) minus nothing; f32 poses leave micrometres.
        assert!(
            (at_goal.reward - 10.0).abs() < 1e-4,
            "{task:?}: {}",
            at_goal.reward
        );
        // The ruler's reward weighs the root 10 to 1 against the joints: move the goal's
        // joints by 0.1 rad each and the reward drops by exactly their sum (0.2), plus the
        // success bonus once the far link leaves the 1 cm ball.
        if task == Task::Ruler {
            let mut off = episode.goal_q.clone();
            for q in &mut off {
                *q = (*q + 0.1).min(1.5);
            }
            let moved = Scene::new(
                scene.object(),
                scene.config(),
                &episode.root_pose,
                &off,
                scene.arm_q(),
            )
            .unwrap();
            let s = score(&moved, &episode);
            let dq: f64 = off
                .iter()
                .zip(&episode.goal_q)
                .map(|(a, b)| (a - b).abs())
                .sum();
            let bonus = if s.success { 10.0 } else { 0.0 };
            assert!((s.reward - (bonus - dq)).abs() < 1e-4, "{s:?} vs {dq}");
            assert!(!s.success);
        }
    }
}

#[test]
fn observations_lie_in_the_space_and_root_pose_is_switchable() {
    let mut e = env(Task::Ruler);
    let space = e.observation_space().clone();
    // Proprioception 15, Δq 2, where the object is: planar pose 4 and q 2.
    assert_eq!(space.flat_dim(), Some(15 + 2 + 4 + 2));
    let (obs, info) = e.reset(Some(3)).unwrap();
    assert!(space.contains(&obs));
    let q = info.true_q.clone().unwrap();
    let goal = e.episode().unwrap().goal_q.clone();
    let v = vector(&obs);
    for j in 0..2 {
        assert!((v[15 + j] as f64 - (goal[j] - q[j])).abs() < 1e-5);
    }
    let check_pose = |e: &SimEnv, v: &[f32]| {
        let scene = e.scene().unwrap();
        let root = scene.object().root;
        let com = scene.object_link_com(root);
        let x_axis = scene.object_link_pose(root).rotation * nalgebra::Vector3::x();
        let heading = nalgebra::Vector2::new(x_axis.x, x_axis.y).normalize();
        let want = [com.x, com.y, heading.x, heading.y];
        for (k, w) in want.iter().enumerate() {
            assert!(
                (v[17 + k] as f64 - w).abs() < 1e-5,
                "{k}: {} vs {w}",
                v[17 + k]
            );
        }
        // Then the joint positions themselves.
        let q = scene.object_configuration();
        for j in 0..2 {
            assert!((v[21 + j] as f64 - q[j]).abs() < 1e-5, "q{j}");
        }
    };
    check_pose(&e, &v);
    for a in actions(5, 40) {
        let s = e.step(&a).unwrap();
        assert!(space.contains(&s.obs));
        check_pose(&e, &vector(&s.obs));
        if s.done() {
            break;
        }
    }
    let mut cfg = EnvConfig::new(Task::Ruler);
    cfg.root_pose_obs = true;
    cfg.object_pose_obs = false;
    let mut e = SimEnv::new(cfg.clone(), ObsMode::Gt).unwrap();
    assert_eq!(e.observation_space().flat_dim(), Some(15 + 2 + 3));
    let (obs, _) = e.reset(Some(3)).unwrap();
    // At the start the root is at its target: zero planar displacement.
    let v = vector(&obs);
    assert!(v[17..].iter().all(|d| d.abs() < 1e-4), "{:?}", &v[17..]);
    // Both off: the paper's observation.
    cfg.root_pose_obs = false;
    let e = SimEnv::new(cfg, ObsMode::Gt).unwrap();
    assert_eq!(e.observation_space().flat_dim(), Some(15 + 2));
    assert!(ObsMode::parse("origami").unwrap_err().is_bad_input());
}

/// A vector env's first reset without a seed is its reset with seed 0: copies get seeds 0, 1,
/// 2 (every fresh env starts from seed 0's stream, so they had the same episodes), and later
/// unseeded resets continue each copy's stream.
#[test]
fn a_first_unseeded_vector_reset_gives_each_copy_its_own_episodes() {
    let make = || SimEnv::new(EnvConfig::new(Task::KnifeB), ObsMode::Gt).unwrap();
    let mut par = ParVecEnv::new((0..3).map(|_| make()).collect(), 2).unwrap();
    let mut sync = SyncVecEnv::new((0..3).map(|_| make()).collect()).unwrap();
    let mut seeded = SyncVecEnv::new((0..3).map(|_| make()).collect()).unwrap();
    let (rp, rs, r0) = (
        par.reset(None).unwrap(),
        sync.reset(None).unwrap(),
        seeded.reset(Some(0)).unwrap(),
    );
    assert_eq!(rs, r0);
    assert_eq!(rp, r0);
    assert!(rs.obs[0] != rs.obs[1] && rs.obs[1] != rs.obs[2]);
    let (next_s, next_0) = (sync.reset(None).unwrap(), seeded.reset(None).unwrap());
    assert_eq!(next_s, next_0);
    assert!(next_s.obs[0] != rs.obs[0]);
}

#[test]
fn time_limit_truncates_and_the_vector_env_matches_sync_vec_env() {
    let make = || {
        let mut cfg = EnvConfig::new(Task::KnifeB);
        cfg.max_episode_steps = 4;
        SimEnv::new(cfg, ObsMode::Gt).unwrap()
    };
    let mut par = ParVecEnv::new((0..3).map(|_| make()).collect(), 2).unwrap();
    let mut sync = SyncVecEnv::new((0..3).map(|_| make()).collect()).unwrap();
    assert!(par.step(&[0.0; 9]).is_err(), "step before reset");
    let (rp, rs) = (
        par.reset(Some(100)).unwrap(),
        sync.reset(Some(100)).unwrap(),
    );
    assert_eq!(rp, rs);
    let acts = actions(9, 10);
    for t in 0..10 {
        let a: Vec<f32> = (0..3).flat_map(|i| acts[(t + i) % 10]).collect();
        let (sp, ss) = (par.step(&a).unwrap(), sync.step(&a).unwrap());
        assert_eq!(sp, ss, "step {t}");
        for e in &sp.envs {
            if e.done() {
                // Auto-reset: the final observation differs from the new episode's first.
                assert!(e.final_observation.is_some() && e.episode.is_some());
                assert_ne!(e.final_observation.as_ref(), Some(&e.obs));
            }
        }
        if t == 3 {
            assert!(
                sp.envs
                    .iter()
                    .all(|e| e.truncated && e.episode.unwrap().length == 4)
            );
        }
    }
    let mut bad = vec![0.0; 9];
    bad[4] = f32::NAN;
    assert!(par.step(&bad).unwrap_err().is_bad_input());
    assert!(
        par.step(&[0.0; 9]).is_ok(),
        "a refused batch leaves the vector env usable"
    );
}

/// The links' centres of mass, local: the centres of their single boxes (the ruler's).
fn box_centres(obj: &origami_sim::ObjectSpec) -> Vec<nalgebra::Point3<f64>> {
    obj.links
        .iter()
        .map(|l| match &l.shapes[0] {
            origami_sim::ShapeSpec::Cuboid { pose, .. } => {
                nalgebra::Point3::from(pose.translation.vector)
            }
            _ => unreachable!(),
        })
        .collect()
}

/// The largest |goal - start| over the joints of `ep`, rad.
fn largest_joint_step(ep: &origami_sim::env::Episode) -> f64 {
    ep.start_q
        .iter()
        .zip(&ep.goal_q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn episodes_respect_the_minimum_displacement_and_placement() {
    let task = Task::Ruler;
    let obj = task.object();
    let placement = origami_sim::env::Placement::for_task(task);
    let coms = box_centres(&obj);
    let mut rng = origami_core::env::env_rng(5);
    for _ in 0..50 {
        let ep = sample_episode(task, &obj, &coms, &placement, &mut rng).unwrap();
        let d = largest_joint_step(&ep);
        assert!(d >= placement.min_displacement * std::f64::consts::PI - 1e-12);
        for c in &ep.goal_link_coms {
            let r = c.x.hypot(c.y);
            assert!(r >= placement.min_radius_m && r <= placement.max_radius_m);
        }
    }
}

#[test]
fn a_fixed_placement_keeps_the_root_at_its_pose_and_draws_the_configurations() {
    use origami_sim::PlacementKind;
    use origami_sim::env::Placement;
    use origami_sim::env::task::fixed_root_pose;
    for task in [Task::Ruler, Task::KnifeA] {
        let obj = task.object();
        let coms = box_centres(&obj);
        let placement = Placement::of_kind(task, PlacementKind::Fixed);
        assert_eq!(placement, Placement::fixed_root(task));
        assert_eq!(
            Placement::of_kind(task, PlacementKind::Random),
            Placement::for_task(task)
        );
        let [x, y, yaw] = fixed_root_pose(task);
        let mut rng = origami_core::env::env_rng(3);
        let mut starts = Vec::new();
        for _ in 0..20 {
            let ep = sample_episode(task, &obj, &coms, &placement, &mut rng).unwrap();
            let t = ep.root_pose.translation.vector;
            assert_eq!([t.x, t.y, t.z], [x, y, 0.0], "{task:?}");
            let (_, _, heading) = ep.root_pose.rotation.euler_angles();
            assert!(
                (heading - yaw).abs() < 1e-12,
                "{task:?}: {heading} vs {yaw}"
            );
            let d = (ep.start_q.iter().zip(&ep.goal_q).zip(obj.q_limits()))
                .map(|((s, g), [lo, hi])| (s - g).abs() / (hi - lo))
                .fold(0.0, f64::max);
            assert!(d >= placement.min_displacement - 1e-12, "{task:?}: {d}");
            for c in &ep.goal_link_coms {
                let r = c.x.hypot(c.y);
                assert!(r >= placement.min_radius_m && r <= placement.max_radius_m);
            }
            starts.push(ep.start_q[0]);
        }
        starts.sort_by(f64::total_cmp);
        starts.dedup();
        assert_eq!(starts.len(), 20, "{task:?}: start configurations repeat");
    }
    for name in ["random", "fixed"] {
        assert_eq!(PlacementKind::parse(name).unwrap().name(), name);
    }
    assert!(PlacementKind::parse("anywhere").unwrap_err().is_bad_input());
}

/// `link_obs` ends the observation with every link's centre of mass relative to the
/// fingertip and its heading: at reset, the episode's start configuration posed by the
/// object's own kinematics (box centres, the root's yaw plus the hinge angles) against the
/// home tool point, and after steps the same from the scene's tool pose.
#[test]
fn link_features_place_every_link_relative_to_the_fingertip() {
    let task = Task::Ruler;
    let plain = env(task);
    let mut cfg = EnvConfig::new(task);
    cfg.link_obs = true;
    let mut e = SimEnv::new(cfg.clone(), ObsMode::Gt).unwrap();
    let base = plain.observation_space().flat_dim().unwrap();
    assert_eq!(e.observation_space().flat_dim().unwrap(), base + 12);
    let obj = task.object();
    let coms = box_centres(&obj);
    let (obs, _) = e.reset(Some(4)).unwrap();
    let ep = e.episode().unwrap().clone();
    let poses = obj.link_poses(&ep.root_pose, &ep.start_q).unwrap();
    let root_yaw = ep.root_pose.rotation.euler_angles().2;
    let tool = origami_sim::env::HOME_TOOL_M;
    let o = vector(&obs);
    for (l, (pose, c)) in poses.iter().zip(&coms).enumerate() {
        let p = pose * c;
        let yaw = root_yaw + ep.start_q[..l].iter().sum::<f64>();
        let f = &o[base + 4 * l..base + 4 * l + 4];
        for (got, want) in f
            .iter()
            .zip([p.x - tool[0], p.y - tool[1], yaw.cos(), yaw.sin()])
        {
            // The scene settles the object for a moment at reset: well under a millimetre.
            assert!((f64::from(*got) - want).abs() < 2e-3, "link {l}: {f:?}");
        }
    }
    for a in actions(2, 5) {
        let step = e.step(&a).unwrap();
        let o = vector(&step.obs);
        let scene = e.scene().unwrap();
        // The links posed from the root's frame and the joint positions now, against the
        // fingertip from the arm's joint angles through the kinematic model.
        let root = scene.object_link_pose(0);
        let q = scene.object_configuration();
        let poses = obj.link_poses(&root, &q).unwrap();
        let arm_q: [f64; 6] = std::array::from_fn(|j| f64::from(o[j]));
        let tool = origami_core::arm::So101::new()
            .tool_pose(&arm_q)
            .unwrap()
            .translation
            .vector;
        let root_yaw = root.rotation.euler_angles().2;
        for (l, (pose, c)) in poses.iter().zip(&coms).enumerate() {
            let p = pose * c;
            let yaw = root_yaw + q[..l].iter().sum::<f64>();
            let f = &o[base + 4 * l..base + 4 * l + 4];
            for (got, want) in f
                .iter()
                .zip([p.x - tool.x, p.y - tool.y, yaw.cos(), yaw.sin()])
            {
                // f32 joint angles in the observation: well under a millimetre.
                assert!((f64::from(*got) - want).abs() < 1e-4, "link {l}: {f:?}");
            }
        }
        // The link part ends the observation.
        assert_eq!(o.len(), base + 12);
    }
}

#[test]
fn near_goals_lie_within_their_displacement_unsolved_and_only_in_their_share() {
    let task = Task::Ruler;
    let obj = task.object();
    let coms = box_centres(&obj);
    let paper = origami_sim::env::Placement::for_task(task);
    let mut near = paper;
    near.near_goal_fraction = 0.5;
    let range = std::f64::consts::PI;
    let mut rng = origami_core::env::env_rng(9);
    let mut num_near = 0;
    for _ in 0..200 {
        let ep = sample_episode(task, &obj, &coms, &near, &mut rng).unwrap();
        let d = largest_joint_step(&ep);
        if d < paper.min_displacement * range {
            num_near += 1;
            assert!(d <= near.near_goal_displacement * range + 1e-12, "{d}");
            // Unsolved at the start: some link's centre of mass beyond 2 cm of its target.
            let start = obj.link_poses(&ep.root_pose, &ep.start_q).unwrap();
            let worst = start
                .iter()
                .zip(&coms)
                .zip(&ep.goal_link_coms)
                .map(|((p, c), g)| (p * c - g).norm())
                .fold(0.0, f64::max);
            assert!(worst > 0.02, "{worst}");
        }
    }
    // Far goals at 0.2 of the range or more are near ones at 0.05 at most: the count is the
    // share's, within 4 standard deviations of 100.
    assert!((72..=128).contains(&num_near), "{num_near} of 200 near");
    let mut cfg = EnvConfig::new(task);
    cfg.placement.near_goal_fraction = 1.5;
    assert!(SimEnv::new(cfg, ObsMode::Gt).unwrap_err().is_bad_input());
}

/// A reversed or NaN placement range is refused when the env is built (rand panicked on it at
/// the first reset), and by `sample_episode` itself.
#[test]
fn bad_placement_ranges_are_refused_not_panicked_on() {
    let task = Task::Ruler;
    for bad in [
        |p: &mut Placement| p.x_m = [0.3, 0.1],
        |p: &mut Placement| p.y_m = [f64::NAN, 0.1],
        |p: &mut Placement| p.yaw_rad = [0.0, f64::INFINITY],
        |p: &mut Placement| p.max_radius_m = f64::NAN,
        |p: &mut Placement| p.min_displacement = -0.1,
    ] {
        let mut cfg = EnvConfig::new(task);
        bad(&mut cfg.placement);
        let err = SimEnv::new(cfg.clone(), ObsMode::Gt).unwrap_err();
        assert!(
            err.is_bad_input() && err.to_string().contains("placement"),
            "{err}"
        );
        let object = task.object();
        let coms = vec![nalgebra::Point3::origin(); object.links.len()];
        let mut rng = origami_core::env::env_rng(0);
        let err = sample_episode(task, &object, &coms, &cfg.placement, &mut rng).unwrap_err();
        assert!(err.is_bad_input(), "{err}");
    }
}

/// `reset(Some(seed))` names one episode whatever ran before it in the same environment: what
/// a resumed training run relies on when it rebuilds environments and replays an episode.
#[test]
fn a_seeded_episode_does_not_depend_on_the_episodes_before_it() {
    for task in [Task::Ruler, Task::KnifeA] {
        let trace = |e: &mut SimEnv| {
            let (obs, _) = e.reset(Some(7)).unwrap();
            let mut t = vec![vector(&obs)];
            for a in actions(3, 40) {
                let s = e.step(&a).unwrap();
                t.push(vector(&s.obs));
                if s.done() {
                    break;
                }
            }
            t
        };
        let mut fresh = env(task);
        let want = trace(&mut fresh);
        let mut used = env(task);
        used.reset(Some(1)).unwrap();
        for a in actions(9, 25) {
            if used.step(&a).unwrap().done() {
                break;
            }
        }
        assert_eq!(trace(&mut used), want, "{}", task.name());
    }
}

#[test]
fn approach_shaping_is_the_potential_difference_of_the_tool_to_the_contact_point() {
    // The default discount (the learner's: Ng et al.'s form) and the plain progress.
    for gamma in [origami_sim::env::SHAPING_GAMMA, 1.0] {
        check_shaping(2.0, gamma);
    }
    let mut cfg = EnvConfig::new(Task::KnifeA);
    cfg.approach_shaping = f64::NAN;
    assert!(
        SimEnv::new(cfg.clone(), ObsMode::Gt)
            .unwrap_err()
            .is_bad_input()
    );
    cfg.approach_shaping = 2.0;
    for gamma in [1.5, -0.1, f64::NAN] {
        cfg.shaping_gamma = gamma;
        assert!(
            SimEnv::new(cfg.clone(), ObsMode::Gt)
                .unwrap_err()
                .is_bad_input()
        );
    }
}

fn check_shaping(w: f64, gamma: f64) {
    let mut cfg = EnvConfig::new(Task::KnifeA);
    cfg.approach_shaping = w;
    cfg.shaping_gamma = gamma;
    let mut shaped = SimEnv::new(cfg.clone(), ObsMode::Gt).unwrap();
    let mut plain = env(Task::KnifeA);
    let potential = |e: &SimEnv| {
        let scene = e.scene().unwrap();
        let c = ScriptedPolicy::contact_point(e).unwrap();
        -w * (scene.tool_pose().translation.vector - c.coords).norm()
    };
    shaped.reset(Some(11)).unwrap();
    plain.reset(Some(11)).unwrap();
    let mut before = potential(&shaped);
    assert!(
        before < -0.01,
        "the tool starts away from the knife: {before}"
    );
    for a in actions(12, 30) {
        let (s, p) = (shaped.step(&a).unwrap(), plain.step(&a).unwrap());
        // Shaping changes the reward only: the same physics, the same observations.
        assert_eq!(s.obs, p.obs);
        let task = s.info.extra("task_reward").unwrap();
        assert!((task - p.reward).abs() < 1e-12);
        let reached = potential(&shaped);
        // Reported whether or not the step ended the episode, for hindsight copies.
        let next = s.info.extra(origami_core::env::SHAPING_NEXT).unwrap();
        assert!(
            (next - gamma * reached).abs() < 1e-12,
            "{next} vs {reached}"
        );
        let after = if s.terminated { 0.0 } else { reached };
        let want = gamma * after - before;
        assert!(
            (s.reward - p.reward - want).abs() < 1e-9,
            "{} vs {want}",
            s.reward - p.reward
        );
        before = after;
        if s.done() {
            break;
        }
    }
}

#[test]
fn the_shaping_contact_point_lies_behind_the_knob_and_beside_the_segment_to_turn() {
    let r = fingertip_radius_m();
    let knife = KnifeParams::variant_a();
    let mut e = env(Task::KnifeA);
    for seed in 0..6 {
        e.reset(Some(seed)).unwrap();
        let scene = e.scene().unwrap();
        let blade = scene.object_link_pose(1);
        let knob = blade
            * nalgebra::Point3::new(
                knife.knob_x_m(),
                0.0,
                knife.handle_height_m + KnifeParams::KNOB_HEIGHT_M / 2.0,
            );
        let goal = e.episode().unwrap().goal_link_coms[1];
        let to_goal = (goal - scene.object_link_com(1)).xy().normalize();
        let c = ScriptedPolicy::contact_point(&e).unwrap();
        let off = (c - knob).xy();
        // Touching the knob's back face (half its length plus the fingertip's radius away),
        // on the side away from where the blade must go, with the fingertip above the handle.
        assert!(
            (off.norm() - (KnifeParams::KNOB_LENGTH_M / 2.0 + r)).abs() < 1e-9,
            "seed {seed}: {off:?}"
        );
        assert!(off.normalize().dot(&to_goal) < -0.999, "seed {seed}");
        assert!(c.z > knife.handle_height_m + r, "seed {seed}: z {}", c.z);
    }
    let mut e = env(Task::Ruler);
    for seed in 0..6 {
        e.reset(Some(seed)).unwrap();
        let c = ScriptedPolicy::contact_point(&e).unwrap();
        let scene = e.scene().unwrap();
        let ep = e.episode().unwrap();
        let q = scene.object_configuration();
        let side = RulerParams::default().width_m / 2.0 + r;
        // Beside a hinge's child segment (a segment's half width plus the fingertip's radius
        // from its centre line), on the side away from the way the hinge must turn: a turn by
        // +e about z moves the segment's points along z x u.
        let hinge = scene
            .joint_axes_world()
            .iter()
            .enumerate()
            .find_map(|(j, (pivot, _))| {
                let u = scene
                    .object_link_pose(scene.object().joints[j].child)
                    .rotation
                    * nalgebra::Vector3::x();
                let across = (c - pivot).dot(&nalgebra::Vector3::z().cross(&u));
                let along = (c - pivot).dot(&u);
                ((across.abs() - side).abs() < 1e-6 && (0.0..0.2).contains(&along))
                    .then_some((j, across))
            });
        match hinge {
            Some((j, across)) => {
                assert!(
                    across * (ep.goal_q[j] - q[j]) < 0.0,
                    "seed {seed}: hinge {j}"
                );
            }
            None => {
                // Else a push of the root, from the side opposite its error.
                let root = scene.object().root;
                let com = scene.object_link_com(root);
                let err = (ep.goal_link_coms[root] - com).xy();
                assert!((com - c).xy().dot(&err) > 0.0, "seed {seed}: root push");
            }
        }
    }
}

/// A one-dimensional env that panics on a chosen step (a bug in someone's env).
struct Fragile {
    obs: origami_core::env::Space,
    act: origami_core::env::BoxSpace,
    t: usize,
    panic_at: Option<usize>,
}

impl Env for Fragile {
    fn observation_space(&self) -> &origami_core::env::Space {
        &self.obs
    }

    fn action_space(&self) -> &origami_core::env::BoxSpace {
        &self.act
    }

    fn reset(
        &mut self,
        _seed: Option<u64>,
    ) -> origami_core::Result<(Observation, origami_core::env::Info)> {
        self.t = 0;
        Ok((Observation::Vector(vec![0.0]), Default::default()))
    }

    fn step(&mut self, action: &[f32]) -> origami_core::Result<origami_core::env::Step> {
        self.t += 1;
        if self.panic_at == Some(self.t) {
            panic!("fragile env: step {}", self.t);
        }
        Ok(origami_core::env::Step {
            obs: Observation::Vector(vec![action[0] * self.t as f32]),
            reward: 0.0,
            terminated: false,
            truncated: false,
            info: Default::default(),
        })
    }
}

#[test]
fn the_vector_env_survives_parked_workers_and_reports_a_panicking_copy() {
    let make = |panic_at| Fragile {
        obs: origami_core::env::Space::Box(
            origami_core::env::BoxSpace::cube(1, -1e3, 1e3).unwrap(),
        ),
        act: origami_core::env::BoxSpace::cube(1, -1.0, 1.0).unwrap(),
        t: 0,
        panic_at,
    };
    let mut v = ParVecEnv::new((0..5).map(|i| make((i == 4).then_some(4))).collect(), 3).unwrap();
    assert_eq!(v.threads(), 3);
    v.reset(Some(0)).unwrap();
    for t in 1..=3 {
        if t == 2 {
            // Long enough for the workers to park: the next batch must wake them.
            std::thread::sleep(origami_sim::env::vector::SPIN * 20);
        }
        let a: Vec<f32> = (0..5).map(|i| 0.1 * i as f32).collect();
        let s = v.step(&a).unwrap();
        for (i, e) in s.envs.iter().enumerate() {
            assert_eq!(vector(&e.obs), vec![a[i] * t as f32], "step {t} env {i}");
        }
    }
    // Copy 4 (worker 1's: it steps the copies i % 3 == 1) panics on its 4th step: an error
    // naming it, not a panic or a hang.
    let e = v.step(&[0.0; 5]).unwrap_err();
    assert!(e.to_string().contains("env 4 panicked"), "{e}");
    assert!(v.step(&[0.0; 5]).is_err(), "a failed batch needs a reset");
    drop(v); // joins the workers
}

#[test]
fn the_link_distance_reward_sums_the_links_distances_and_keeps_the_papers_in_info() {
    use origami_sim::TrainingReward;
    let mut cfg = EnvConfig::new(Task::Ruler);
    cfg.training_reward = TrainingReward::LinkDistance;
    let mut links = SimEnv::new(cfg, ObsMode::Gt).unwrap();
    let mut paper = env(Task::Ruler);
    links.reset(Some(3)).unwrap();
    paper.reset(Some(3)).unwrap();
    let goal = links.episode().unwrap().goal_link_coms.clone();
    let mut expert = ScriptedPolicy::memoryless();
    let mut rewards = Vec::new();
    for _ in 0..300 {
        let a = expert.act(&links);
        let (s, p) = (links.step(&a).unwrap(), paper.step(&a).unwrap());
        // The reward alone differs: the same physics, observations and success.
        assert_eq!(s.obs, p.obs);
        assert_eq!(s.info.success, p.info.success);
        assert!((s.info.extra("task_reward").unwrap() - p.reward).abs() < 1e-12);
        let sum: f64 = goal
            .iter()
            .enumerate()
            .map(|(l, g)| {
                let c = ["x", "y", "z"].map(|k| s.info.extra(&format!("link{l}_{k}_m")).unwrap());
                ((c[0] - g.x).powi(2) + (c[1] - g.y).powi(2) + (c[2] - g.z).powi(2)).sqrt()
            })
            .sum();
        let want = -sum + if s.info.success { 10.0 } else { 0.0 };
        assert!((s.reward - want).abs() < 1e-9, "{} vs {want}", s.reward);
        rewards.push(s.reward);
        if s.done() {
            break;
        }
    }
    // The expert pushed the ruler: the links' distances changed by centimetres.
    let (lo, hi) = rewards
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &r| (a.min(r), b.max(r)));
    assert!(hi - lo > 0.02, "rewards {lo}..{hi}");
    for (name, kind) in [
        ("paper", TrainingReward::Paper),
        ("links", TrainingReward::LinkDistance),
    ] {
        assert_eq!(TrainingReward::parse(name).unwrap(), kind);
        assert_eq!(kind.name(), name);
    }
    assert!(TrainingReward::parse("shaped").unwrap_err().is_bad_input());
}

#[test]
fn goal_states_score_as_the_steps_did_and_relabel_by_the_links_distances() {
    use origami_sim::TrainingReward;
    for task in [Task::Ruler, Task::KnifeA] {
        let mut cfg = EnvConfig::new(task);
        cfg.training_reward = TrainingReward::LinkDistance;
        let mut e = SimEnv::new(cfg, ObsMode::Gt).unwrap();
        let goal = e
            .goal_relabel()
            .expect("gt observations carry the goal as Δq");
        let (start, len) = goal.goal_slot();
        let dof = task.object().dof();
        assert_eq!(len, dof);
        let mut policy = ScriptedPolicy::memoryless();
        let (_, info) = e.reset(Some(5)).unwrap();
        let mut reached = vec![info.goal.unwrap().achieved];
        for _ in 0..120 {
            let a = policy.act(&e);
            let s = e.step(&a).unwrap();
            let g = s.info.goal.clone().unwrap();
            let (r, success) = goal.compute_reward(&g.achieved, &g.desired);
            assert!(
                (r - s.reward).abs() < 1e-12,
                "{task:?}: {r} vs {}",
                s.reward
            );
            assert_eq!(success, s.info.success);
            let obs = vector(&s.obs);
            for j in 0..dof {
                let dq = (g.desired[j] - g.achieved[j]) as f32;
                assert!((obs[start + j] - dq).abs() < 1e-6, "Δq slot {j}");
            }
            // Asked for where it is, every state is solved: the bonus and nothing to pay.
            assert_eq!(goal.compute_reward(&g.achieved, &g.achieved), (10.0, true));
            reached.push(g.achieved);
            if s.done() {
                break;
            }
        }
        // Any reached state as the goal of any other: the links' distances, by hand.
        let links = task.object().links.len();
        let com = |v: &[f64], l: usize| {
            nalgebra::Point3::new(v[dof + 3 * l], v[dof + 3 * l + 1], v[dof + 3 * l + 2])
        };
        let mut moved = 0;
        for (a, b) in reached
            .iter()
            .zip(reached.iter().skip(1))
            .chain(reached.iter().skip(1).map(|b| (&reached[0], b)))
        {
            let d: Vec<f64> = (0..links).map(|l| (com(a, l) - com(b, l)).norm()).collect();
            let success = d.iter().all(|&x| x <= 0.01);
            let want = -d.iter().sum::<f64>() + if success { 10.0 } else { 0.0 };
            let (r, s) = goal.compute_reward(a, b);
            assert!(
                (r - want).abs() < 1e-12 && s == success,
                "{task:?}: {r} vs {want}"
            );
            moved += usize::from(!success);
        }
        assert!(moved > 0, "{task:?}: the scripted pushes moved the object");
        assert!(
            goal.compute_reward(&reached[0][1..], &reached[0])
                .0
                .is_infinite()
        );
    }
}

/// How far relabelled goal slots stray from the true motion between two steps, with the
/// root's displacement observed: along the memoryless expert's ruler episode 1 (its pushes
/// move the root by more than 5 mm), each step t asked for the state of later steps t' has
/// its slot rewritten; the largest gaps to q_t' - q_t (rad), to the motion of the root's
/// point `at` in the table plane (m) and to its heading change the short way round (rad),
/// and how far that point moved (m).
fn relabel_gaps(e: &mut SimEnv, at: fn(&Scene, usize) -> nalgebra::Point3<f64>) -> [f64; 4] {
    let goal = e.goal_relabel().expect("Δq and the root's displacement");
    let dof = Task::Ruler.object().dof();
    let (start, len) = goal.goal_slot();
    assert_eq!((len, goal.goal_angles()), (dof + 3, &[dof + 2][..]));
    let mut policy = ScriptedPolicy::memoryless();
    let mut states = Vec::new();
    let (mut obs, _) = e.reset(Some(1)).unwrap();
    for _ in 0..200 {
        let scene = e.scene().unwrap();
        let root = scene.object().root;
        let m = scene.object_link_pose(root).rotation.to_rotation_matrix();
        let heading = m[(1, 0)].atan2(m[(0, 0)]);
        states.push((
            vector(&obs),
            scene.object_configuration(),
            at(scene, root),
            heading,
        ));
        let s = e.step(&policy.act(e)).unwrap();
        if s.done() {
            break;
        }
        obs = s.obs;
    }
    let mut gaps = [0.0f64; 4];
    for t in (0..states.len()).step_by(5) {
        for f in (t..states.len()).step_by(9) {
            let (obs_t, q_t, p_t, y_t) = &states[t];
            let (obs_f, q_f, p_f, y_f) = &states[f];
            let mut relabelled = obs_t.clone();
            origami_core::env::relabel_observation(
                &mut relabelled,
                obs_f,
                (start, len),
                goal.goal_angles(),
            );
            // Everything outside the slot is the step's own.
            assert_eq!(relabelled[..start], obs_t[..start]);
            assert_eq!(relabelled[start + len..], obs_t[start + len..]);
            let slot: Vec<f64> = relabelled[start..start + len]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            for j in 0..dof {
                gaps[0] = gaps[0].max((slot[j] - (q_f[j] - q_t[j])).abs());
            }
            let d = p_f - p_t;
            gaps[1] = gaps[1].max((slot[dof] - d.x).hypot(slot[dof + 1] - d.y));
            let turn = (y_f - y_t + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            gaps[2] = gaps[2].max((slot[dof + 2] - turn).abs());
            gaps[3] = gaps[3].max(d.xy().norm());
        }
    }
    gaps
}

#[test]
fn an_observed_root_displacement_relabels_as_the_roots_motion_between_the_steps() {
    // `gt`: the slot holds Δq and the root pose's target - now (translation, heading), so a
    // relabelled one is exactly what the environment would observe had t' been the goal.
    let mut cfg = EnvConfig::new(Task::Ruler);
    cfg.root_pose_obs = true;
    let mut e = SimEnv::new(cfg, ObsMode::Gt).unwrap();
    let [q, m, rad, moved] = relabel_gaps(&mut e, |scene, root| {
        scene.object_link_pose(root).translation.vector.into()
    });
    assert!(moved > 5e-3, "the root hardly moved: {moved} m");
    assert!(
        q < 1e-5 && m < 1e-5 && rad < 1e-5,
        "{q} rad, {m} m, {rad} rad"
    );
}

#[test]
fn origami_relabels_follow_the_true_motion_between_the_frames() {
    // `origami`: Δq̂ and the root keypoints' fit onto the goal's, so a relabelled slot is the
    // change between two frames' estimates. Measured: off by at most 0.005 rad, 0.4 mm (the
    // centre of mass's motion) and 0.001 rad; the bounds leave room for the camera's noise,
    // not for a sign or a frame.
    let mut cfg = EnvConfig::new(Task::Ruler);
    cfg.root_pose_obs = true;
    let mut e = origami_sim::perception::make_env(cfg, "origami", 0).unwrap();
    let [q, m, rad, moved] = relabel_gaps(&mut e, |scene, root| scene.object_link_com(root));
    assert!(moved > 5e-3, "the root hardly moved: {moved} m");
    assert!(q < 0.02, "Δq̂ off the joints' change by {q} rad");
    assert!(
        m < 0.002,
        "root displacement off the centre of mass's motion by {m} m"
    );
    assert!(rad < 0.01, "heading change off by {rad} rad");
}

#[test]
fn a_hindsight_goal_that_keeps_the_root_is_the_later_configuration_at_the_roots_target() {
    // hindsight_keep_root: the slot is Δq alone (the root's displacement stays the episode's)
    // and a relabelled goal is the later step's q laid out from the episode's root target,
    // which forward kinematics gives independently.
    let mut cfg = EnvConfig::new(Task::Ruler);
    cfg.root_pose_obs = true;
    cfg.hindsight_keep_root = true;
    let mut e = SimEnv::new(cfg, ObsMode::Gt).unwrap();
    let goal = e.goal_relabel().unwrap();
    let dof = Task::Ruler.object().dof();
    assert_eq!(goal.goal_slot().1, dof);
    assert!(goal.goal_angles().is_empty());
    let mut policy = ScriptedPolicy::memoryless();
    let (_, info) = e.reset(Some(1)).unwrap();
    let desired = info.goal.unwrap().desired;
    let mut reached = Vec::new();
    for _ in 0..200 {
        let s = e.step(&policy.act(&e)).unwrap();
        let scene = e.scene().unwrap();
        let done = s.done();
        reached.push((s.info.goal.unwrap().achieved, scene.object_configuration()));
        if done {
            break;
        }
    }
    let scene = e.scene().unwrap();
    let root_pose = e.episode().unwrap().root_pose;
    let links = scene.object().links.len();
    let (root, first) = (scene.object().root, &reached[0].0);
    let root_com = |v: &[f64]| {
        nalgebra::Point3::new(
            v[dof + 3 * root],
            v[dof + 3 * root + 1],
            v[dof + 3 * root + 2],
        )
    };
    let root_moved = reached
        .iter()
        .map(|(a, _)| (root_com(a) - root_com(first)).norm())
        .fold(0.0, f64::max);
    assert!(root_moved > 5e-3, "the root hardly moved: {root_moved} m");
    let (mut worst_m, mut out) = (0.0f64, Vec::new());
    for (achieved, q) in reached.iter().step_by(7) {
        goal.relabel_goal(&desired, achieved, &mut out);
        assert_eq!(out.len(), desired.len());
        assert_eq!(out[..dof], achieved[..dof], "q is the later step's");
        assert_eq!(
            out[dof + 3 * links..],
            desired[dof + 3 * links..],
            "the root's target turn"
        );
        let poses = scene.object().link_poses(&root_pose, q).unwrap();
        for (l, pose) in poses.iter().enumerate() {
            let want = pose * scene.object_link_local_com(l);
            let got =
                nalgebra::Point3::new(out[dof + 3 * l], out[dof + 3 * l + 1], out[dof + 3 * l + 2]);
            worst_m = worst_m.max((got - want).norm());
        }
        // Reached with its root in place, a configuration solves its own relabelled goal.
        assert!(goal.compute_reward(&out, &out).1);
    }
    assert!(worst_m < 1e-3, "{worst_m} m from forward kinematics");
}

#[test]
fn an_object_pushed_off_the_table_truncates_with_its_true_observation_and_reward() {
    // The table moved away from under the object: it falls at once.
    let mut cfg = EnvConfig::new(Task::KnifeA);
    cfg.scene.table.top_center_m = [-1.0, 0.0, 0.0];
    cfg.scene.table.half_size_m = [0.2, 0.2];
    let mut e = SimEnv::new(cfg, ObsMode::Gt).unwrap();
    let (first, _) = e.reset(Some(3)).unwrap();
    let mut prev = vector(&first);
    // Physics runs once the tool comes near the object (a far arm leaves it still): the
    // scripted policy brings it there.
    let mut policy = ScriptedPolicy::new();
    let mut steps = 0;
    let last = loop {
        let a = policy.act(&e);
        let s = e.step(&a).unwrap();
        steps += 1;
        if s.done() {
            break s;
        }
        prev = vector(&s.obs);
        assert!(steps < 100, "the object never left the table");
    };
    assert!(last.truncated && !last.terminated && steps < 100, "{steps}");
    assert!(!last.info.blow_up, "a fall is not a broken state");
    assert_eq!(last.info.extra("off_table"), Some(1.0));
    // The true state: the observation moved on, and the reward is the task's own there,
    // the negative distances of the links from their targets (no 0 for a free exit).
    let obs = vector(&last.obs);
    assert!(obs.iter().all(|v| v.is_finite()) && obs != prev);
    let truth = score(e.scene().unwrap(), e.episode().unwrap());
    assert_eq!(last.reward, truth.reward);
    assert!(last.reward < -0.1, "{}", last.reward);
    // The episode is over: stepping on is refused.
    assert!(e.step(&[0.0; 3]).is_err());
}
