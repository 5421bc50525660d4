//! Tests of the differential IK.

use super::*;
use crate::arm::chain::GRIPPER;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn solver() -> IkSolver {
    IkSolver::new(So101::new(), IkConfig::default()).unwrap()
}

fn random_q(rng: &mut ChaCha8Rng) -> [f64; NUM_JOINTS] {
    JOINTS.map(|j| rng.random_range(j.lower_rad..j.upper_rad))
}

fn within_limits(q: &[f64]) -> bool {
    q.iter()
        .zip(JOINTS.iter())
        .all(|(v, j)| v.is_finite() && *v >= j.lower_rad - 1e-12 && *v <= j.upper_rad + 1e-12)
}

/// Smallest distance to `target` over many random configurations (an upper bound on the true
/// closest distance the limits allow), by plain sampling: independent of the IK.
fn sampled_closest_m(target: &Point3<f64>, samples: usize) -> f64 {
    let arm = So101::new();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut best = f64::INFINITY;
    for _ in 0..samples {
        let q = random_q(&mut rng);
        let p = arm.forward(&q).unwrap().tool_position_m();
        best = best.min((p - target).norm());
    }
    best
}

/// A start near `qt`: each arm joint moved by up to 0.5 rad (the tool point by up to ~25 cm),
/// inside the limits. Differential IK is local: from far starts it can stop in a local
/// minimum of the distance that the joint limits create (see the README).
fn start_near(qt: &[f64; NUM_JOINTS], rng: &mut ChaCha8Rng) -> [f64; NUM_JOINTS] {
    let mut s = *qt;
    for (j, spec) in JOINTS.iter().take(ARM_DOF).enumerate() {
        s[j] = (qt[j] + rng.random_range(-0.5..0.5)).clamp(spec.lower_rad, spec.upper_rad);
    }
    s
}

#[test]
fn random_reachable_targets_are_reached_in_bounded_steps() {
    let arm = So101::new();
    let mut ik = solver();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let v_step: Vec<f64> = JOINTS.iter().map(|j| j.max_velocity_rad_s * 0.05).collect();
    let (mut worst_steps, mut missed, trials) = (0, 0, 200);
    for _ in 0..trials {
        let qt = random_q(&mut rng);
        let target = arm.forward(&qt).unwrap().tool_position_m();
        let mut q = start_near(&qt, &mut rng);
        let mut next = [0.0; NUM_JOINTS];
        ik.release_orientation();
        let mut steps = 0;
        while (arm.forward(&q).unwrap().tool_position_m() - target).norm() > 5e-4 && steps < 100 {
            let delta = target - arm.forward(&q).unwrap().tool_position_m();
            let s = ik.step(&q, &delta, &mut next).unwrap();
            assert!(s.commanded_m.norm() <= 0.01 + 1e-12);
            assert!(within_limits(&next), "{next:?}");
            for j in 0..ARM_DOF {
                assert!(
                    (next[j] - q[j]).abs() <= v_step[j] + 1e-12,
                    "velocity limit"
                );
            }
            q = next;
            steps += 1;
        }
        if steps == 100 {
            missed += 1;
        } else {
            worst_steps = worst_steps.max(steps);
        }
    }
    // Measured: none missed (0 of 300 with the same seed, worst 33 steps); the margin is for
    // local minima, which exist (see the README).
    assert!(
        missed <= trials / 100,
        "{missed} of {trials} targets missed"
    );
    assert!(worst_steps <= 60, "worst case {worst_steps} steps");
}

#[test]
fn reach_reports_reached_and_matches_fk() {
    let arm = So101::new();
    let mut ik = solver();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut reached = 0;
    for _ in 0..50 {
        let qt = random_q(&mut rng);
        let start = start_near(&qt, &mut rng);
        let target = arm.forward(&qt).unwrap().tool_position_m();
        let mut q = [0.0; NUM_JOINTS];
        ik.release_orientation();
        let r = ik.reach(&start, &target, 1e-4, 300, &mut q).unwrap();
        let d = (arm.forward(&q).unwrap().tool_position_m() - target).norm();
        assert!((d - r.distance_m).abs() < 1e-12 && within_limits(&q));
        assert_eq!(q[GRIPPER], start[GRIPPER]);
        if r.status == ReachStatus::Reached {
            assert!(d <= 1e-4);
            reached += 1;
        } else {
            assert_eq!(r.status, ReachStatus::ClosestFeasible, "{r:?}");
        }
    }
    assert!(reached >= 49, "{reached} of 50");
}

#[test]
fn unreachable_targets_end_at_the_closest_feasible_point() {
    let arm = So101::new();
    let mut ik = solver();
    let targets = [
        Point3::new(0.8, 0.1, 0.3),  // far beyond the reach in front
        Point3::new(0.05, 0.0, 0.9), // far above
        Point3::new(0.3, 0.0, -0.4), // far below the base
        Point3::new(-0.5, 0.6, 0.1), // behind and to the side, far
    ];
    for target in targets {
        let mut q = [0.0; NUM_JOINTS];
        ik.release_orientation();
        let r = ik
            .reach(&[0.0; NUM_JOINTS], &target, 5e-4, 400, &mut q)
            .unwrap();
        assert_eq!(r.status, ReachStatus::ClosestFeasible, "{target}: {r:?}");
        assert!(within_limits(&q) && r.distance_m.is_finite());
        let last = r.last.unwrap();
        assert_ne!(last.status, IkStatus::Tracked);
        let best = sampled_closest_m(&target, 200_000);
        assert!(
            r.distance_m <= best + 2e-3,
            "{target}: IK ends {} m away, sampling finds {best} m",
            r.distance_m
        );
        let d = (arm.forward(&q).unwrap().tool_position_m() - target).norm();
        assert!((d - r.distance_m).abs() < 1e-12);
    }
}

#[test]
fn target_beyond_the_pan_limit_stops_at_the_limit() {
    let arm = So101::new();
    let mut ik = solver();
    // Sideways at the pan limit: further sideways motion needs pan beyond +limit.
    let mut q = [0.0; NUM_JOINTS];
    q[0] = JOINTS[0].upper_rad;
    let lateral = arm
        .tool_jacobian(&q)
        .unwrap()
        .fixed_view::<3, 1>(0, 0)
        .normalize();
    let mut out = [0.0; NUM_JOINTS];
    let s = ik.step(&q, &(lateral * 0.01), &mut out).unwrap();
    assert_eq!(s.status, IkStatus::JointLimited, "{s:?}");
    assert!(s.at_limit[0]);
    assert!(out[0] <= JOINTS[0].upper_rad);
    assert!(s.position_error_m > 5e-3);
}

#[test]
fn long_commands_are_shortened_and_orientation_is_held_softly_in_plane() {
    let arm = So101::new();
    let mut ik = solver();
    let mut q = [0.0; NUM_JOINTS];
    q[1] = 0.3;
    q[2] = -0.4;
    let r0 = arm.tool_pose(&q).unwrap().rotation;
    let mut next = [0.0; NUM_JOINTS];
    let s = ik
        .step(&q, &Vector3::new(0.05, 0.0, 0.0), &mut next)
        .unwrap();
    assert!(s.command_clamped);
    assert!((s.commanded_m - Vector3::new(0.01, 0.0, 0.0)).norm() < 1e-15);
    assert_eq!(ik.held_orientation(), Some(r0));
    // Motion in the arm's vertical plane leaves the orientation free: it must stay held.
    // (Near a stretched arm the pitch turns weakly: orientation_min_gain must keep it.)
    q = [0.0, 0.3, -0.4, 0.0, 0.0, 0.0];
    ik.release_orientation();
    for k in 0..8 {
        let d = if k < 4 {
            Vector3::new(0.005, 0.0, 0.0)
        } else {
            Vector3::new(-0.005, 0.0, 0.005)
        };
        let s = ik.step(&q, &d, &mut next).unwrap();
        q = next;
        assert_eq!(s.status, IkStatus::Tracked, "{s:?}");
        assert!(s.position_error_m < 1e-5, "{s:?}");
        // Measured: at most 0.16 deg on the way, 0.01 after 8 steps (0.3 rad/rad for
        // orientation_min_gain let the pitch go here: 1.85 deg after 8).
        assert!(s.orientation_error_rad < 0.3f64.to_radians(), "{s:?}");
        if k == 7 {
            assert!(s.orientation_error_rad < 0.05f64.to_radians(), "{s:?}");
        }
    }
}

#[test]
fn velocity_limits_bind_with_a_short_period() {
    let cfg = IkConfig {
        dt_s: 0.002,
        ..IkConfig::default()
    };
    let mut ik = IkSolver::new(So101::new(), cfg).unwrap();
    let q = [0.1, 0.2, -0.3, 0.4, 0.0, 0.5];
    let mut out = [0.0; NUM_JOINTS];
    let s = ik
        .step(&q, &Vector3::new(0.0, 0.01, 0.0), &mut out)
        .unwrap();
    let v = JOINTS[0].max_velocity_rad_s * 0.002;
    assert!((0..ARM_DOF).all(|j| (out[j] - q[j]).abs() <= v + 1e-12));
    assert!(s.at_limit.iter().any(|&l| l));
    assert_eq!(s.status, IkStatus::JointLimited);
}

#[test]
fn start_outside_the_limits_heads_back() {
    let mut ik = solver();
    let mut q = [0.0; NUM_JOINTS];
    q[0] = JOINTS[0].upper_rad + 0.5;
    let mut out = [0.0; NUM_JOINTS];
    ik.step(&q, &Vector3::zeros(), &mut out).unwrap();
    let v = JOINTS[0].max_velocity_rad_s * 0.05;
    assert!((out[0] - (q[0] - v)).abs() < 1e-9, "{}", out[0]);
    assert!(out.iter().all(|v| v.is_finite()));
}

#[test]
fn bad_input_is_a_typed_error_never_nan() {
    let mut ik = solver();
    let mut out = [0.0; NUM_JOINTS];
    let q = [0.0; NUM_JOINTS];
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    assert!(ik.step(&q, &nan, &mut out).unwrap_err().is_bad_input());
    assert!(
        ik.step(&q[..5], &Vector3::zeros(), &mut out)
            .unwrap_err()
            .is_bad_input()
    );
    assert!(
        ik.step(&q, &Vector3::zeros(), &mut out[..4])
            .unwrap_err()
            .is_bad_input()
    );
    let mut qn = q;
    qn[3] = f64::NAN;
    assert!(
        ik.step(&qn, &Vector3::zeros(), &mut out)
            .unwrap_err()
            .is_bad_input()
    );
    let t = Point3::new(f64::INFINITY, 0.0, 0.0);
    assert!(
        ik.reach(&q, &t, 1e-3, 10, &mut out)
            .unwrap_err()
            .is_bad_input()
    );
    let bad = IkConfig {
        dt_s: -1.0,
        ..IkConfig::default()
    };
    assert!(IkSolver::new(So101::new(), bad).unwrap_err().is_bad_input());
    // A huge but finite command is shortened, not propagated.
    let s = ik
        .step(&q, &Vector3::new(1e300, -1e300, 0.0), &mut out)
        .unwrap();
    assert!(s.command_clamped && out.iter().all(|v| v.is_finite()));
}

#[test]
fn solver_can_move_to_another_thread() {
    // Vectorised environments step arms on worker threads.
    fn send<T: Send>() {}
    send::<IkSolver>();
}
