//! Where the object is, seen through the camera (`origami`, `keypoints`) against the
//! simulator's truth: the camera modes locate the root from its keypoints, so their pose differs
//! from the truth's (centre of mass, link heading) by a fixed offset in the root's own frame,
//! the same on every episode, whatever the root's random placement.

use nalgebra::{Rotation2, Vector2};
use origami_core::env::{Env, Observation};
use origami_sim::perception::make_env;
use origami_sim::{EnvConfig, SimEnv, Task};

fn vector(o: &Observation) -> Vec<f32> {
    o.as_vector().unwrap().to_vec()
}

/// The planar-pose part of an observation whose last `after` values follow it (the `origami`
/// mode's q̂).
fn pose_part(v: &[f32], after: usize) -> &[f32] {
    &v[v.len() - 4 - after..v.len() - after]
}

/// (offset of the seen point from the centre of mass in the root's frame, m; heading offset,
/// rad) on one reset.
fn offsets(e: &mut SimEnv, seed: u64, after: usize) -> (Vector2<f64>, f64) {
    let (obs, _) = e.reset(Some(seed)).unwrap();
    let v = vector(&obs);
    let seen = pose_part(&v, after);
    let scene = e.scene().unwrap();
    let root = scene.object().root;
    let com = scene.object_link_com(root);
    let x_axis = scene.object_link_pose(root).rotation * nalgebra::Vector3::x();
    let yaw = x_axis.y.atan2(x_axis.x);
    let seen_yaw = f64::from(seen[3]).atan2(f64::from(seen[2]));
    assert!(
        (f64::from(seen[2]).hypot(f64::from(seen[3])) - 1.0).abs() < 1e-5,
        "heading is a unit vector"
    );
    let d = Vector2::new(f64::from(seen[0]) - com.x, f64::from(seen[1]) - com.y);
    let in_root = Rotation2::new(-yaw) * d;
    let dyaw = Rotation2::new(seen_yaw - yaw).angle();
    (in_root, dyaw)
}

fn check(task: Task, obs: &str) {
    let mut e = make_env(EnvConfig::new(task), obs, 0).unwrap();
    let after = if obs == "origami" {
        task.object().joints.len()
    } else {
        0
    };
    let all: Vec<_> = (0..8).map(|s| offsets(&mut e, 40 + s, after)).collect();
    let (p0, y0) = all[0];
    for (k, (p, y)) in all.iter().enumerate() {
        // The camera's depth noise and 1 mm quantisation: a few mm, a degree.
        assert!(
            (p - p0).norm() < 0.004,
            "{obs} {task:?} seed {k}: {p} vs {p0}"
        );
        assert!(
            Rotation2::new(y - y0).angle().abs() < 1.5_f64.to_radians(),
            "{obs} {task:?} seed {k}: heading offset {y} vs {y0}"
        );
    }
    if obs == "origami" {
        // The q̂ after the pose: the truth up to the model's reference and axis sign, so
        // q̂_k - q̂_0 = ±(q_k - q_0) over the episodes' random starts. One knife start of the
        // eight has a goal view in which the blade cannot be estimated (q̂ held at 0).
        let pairs: Vec<(Vec<f64>, Vec<f64>)> = (0..8)
            .map(|s| {
                let (obs, info) = e.reset(Some(40 + s)).unwrap();
                let v = vector(&obs);
                let seen = v[v.len() - after..].iter().map(|&x| f64::from(x)).collect();
                (seen, info.true_q.unwrap())
            })
            .collect();
        let tol = if task.is_knife() {
            0.002
        } else {
            2f64.to_radians()
        };
        for j in 0..after {
            let fits = |sign: f64| {
                let near = pairs.iter().filter(|(seen, truth)| {
                    let d = (seen[j] - pairs[0].0[j]) - sign * (truth[j] - pairs[0].1[j]);
                    d.abs() < tol
                });
                near.count() >= pairs.len() - 1
            };
            let moved = pairs
                .iter()
                .any(|(_, t)| (t[j] - pairs[0].1[j]).abs() > 10.0 * tol);
            assert!(
                moved && (fits(1.0) || fits(-1.0)),
                "{task:?} joint {j}: {pairs:?}"
            );
        }
    }
    // The root's placements differ, so agreement is no accident of one pose.
    let spread = (0..8)
        .map(|s| {
            let (obs, _) = e.reset(Some(40 + s)).unwrap();
            let v = vector(&obs);
            f64::from(pose_part(&v, after)[0])
        })
        .fold((f64::MAX, f64::MIN), |(lo, hi), x| (lo.min(x), hi.max(x)));
    assert!(
        spread.1 - spread.0 > 0.03,
        "placements hardly differ: {spread:?}"
    );
}

#[test]
fn origami_locates_the_ruler_root_up_to_a_fixed_offset() {
    check(Task::Ruler, "origami");
}

#[test]
fn origami_and_keypoints_locate_the_knife_handle_up_to_a_fixed_offset() {
    check(Task::KnifeA, "origami");
    check(Task::KnifeA, "keypoints");
}

/// With `link_obs` the `origami` mode ends its observation with every discovered link
/// relative to the fingertip; each discovered link is one of the simulator's, located up to
/// a fixed offset in that link's frame (its keypoints' centroid against the centre of mass),
/// the same on every episode.
#[test]
fn origami_locates_every_ruler_link_relative_to_the_fingertip_up_to_a_fixed_offset() {
    let task = Task::Ruler;
    let mut cfg = EnvConfig::new(task);
    cfg.link_obs = true;
    let mut e = make_env(cfg, "origami", 0).unwrap();
    let n = task.object().links.len();
    // Per episode, per discovered link k, per true link l: (offset in l's frame, heading offset).
    let mut seen = Vec::new();
    for s in 0..8 {
        e.reset(Some(40 + s)).unwrap();
        // Move the fingertip up and aside, a different way each episode, so that the
        // offsets from it are checked where it is, not only at home.
        let a = [
            -0.3 * (s % 3) as f32,
            if s % 2 == 0 { 0.4 } else { -0.4 },
            0.5,
        ];
        let mut obs = None;
        for _ in 0..8 {
            obs = Some(e.step(&a).unwrap().obs);
        }
        let v = vector(&obs.unwrap());
        let part = &v[v.len() - 4 * n..];
        let scene = e.scene().unwrap();
        let tool = scene.tool_pose().translation.vector;
        let per_link: Vec<Vec<(Vector2<f64>, f64)>> = (0..n)
            .map(|k| {
                let f = &part[4 * k..4 * k + 4];
                let at = Vector2::new(f64::from(f[0]) + tool.x, f64::from(f[1]) + tool.y);
                let heading = f64::from(f[3]).atan2(f64::from(f[2]));
                (0..n)
                    .map(|l| {
                        let com = scene.object_link_com(l);
                        let x = scene.object_link_pose(l).rotation * nalgebra::Vector3::x();
                        let yaw = x.y.atan2(x.x);
                        let d = at - Vector2::new(com.x, com.y);
                        (
                            Rotation2::new(-yaw) * d,
                            Rotation2::new(heading - yaw).angle(),
                        )
                    })
                    .collect()
            })
            .collect();
        seen.push(per_link);
    }
    let mut matched = Vec::new();
    for k in 0..n {
        let consistent: Vec<usize> = (0..n)
            .filter(|&l| {
                let (p0, y0) = seen[0][k][l];
                seen.iter().all(|ep| {
                    let (p, y) = ep[k][l];
                    (p - p0).norm() < 0.004
                        && Rotation2::new(y - y0).angle().abs() < 2f64.to_radians()
                })
            })
            .collect();
        assert_eq!(consistent.len(), 1, "discovered link {k}: {consistent:?}");
        matched.push(consistent[0]);
    }
    matched.sort();
    assert_eq!(matched, (0..n).collect::<Vec<_>>(), "one true link each");
    // Keypoints mode has no estimator to go with it: refused by name.
    let mut cfg = EnvConfig::new(task);
    cfg.link_obs = true;
    let err = make_env(cfg, "keypoints", 0).unwrap_err();
    assert!(
        err.is_bad_input() && err.to_string().contains("link_obs"),
        "{err}"
    );
}
