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
