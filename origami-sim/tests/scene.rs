//! The scene against independent expectations: the core's forward kinematics, joint limits,
//! resting objects, the object's own kinematics.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use origami_core::arm::{JOINTS, NUM_JOINTS, So101};
use origami_sim::{Scene, SceneBody, SceneConfig, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{QueryFilter, Ray, Vector};

fn across(x: f64, y: f64) -> Isometry3<f64> {
    // The ruler lying across the arm's front.
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    )
}

/// The arm far from the table, so that it touches nothing.
fn parked() -> [f64; NUM_JOINTS] {
    [0.0, -1.2, 1.2, 0.0, 0.0, 0.0]
}

#[test]
fn rapier_arm_links_follow_the_core_forward_kinematics() {
    let arm = So101::new();
    let mut scene = Scene::new(
        &Task::Ruler.object(),
        &SceneConfig::default(),
        &across(0.45, 0.0),
        &[0.0, 0.0],
        &parked(),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..10 {
        let q = JOINTS.map(|j| rng.random_range(j.lower_rad..j.upper_rad));
        // Small steps toward q, as control would (big jumps are fine too: links are kinematic).
        scene.step(&q).unwrap();
        let frames = arm.forward(&q).unwrap();
        for (i, h) in scene.arm_link_bodies().iter().enumerate() {
            let got = origami_sim::convert::pose_from_rapier(scene.world().bodies[*h].position());
            let want = frames.links[i];
            let dp = (got.translation.vector - want.translation.vector).norm();
            let da = got.rotation.angle_to(&want.rotation);
            assert!(dp < 1e-5 && da < 1e-5, "link {i}: {dp} m, {da} rad");
        }
        assert_eq!(scene.arm_q(), &q);
    }
}

#[test]
fn object_poses_match_its_own_kinematics_and_rest_on_the_table() {
    for task in Task::ALL {
        let obj = task.object();
        let root = across(0.25, 0.02);
        let q: Vec<f64> = obj
            .q_limits()
            .iter()
            .map(|[lo, hi]| 0.3 * lo + 0.7 * hi)
            .collect();
        let mut scene = Scene::new(&obj, &SceneConfig::default(), &root, &q, &parked()).unwrap();
        let want = obj.link_poses(&root, &q).unwrap();
        for (l, w) in want.iter().enumerate() {
            let got = scene.object_link_pose(l);
            assert!((got.translation.vector - w.translation.vector).norm() < 1e-6);
        }
        // Two seconds at rest: nothing moves more than a millimetre, q stays.
        let before = scene.object_link_coms();
        assert!(scene.settle(40).unwrap().is_none());
        for (a, b) in before.iter().zip(scene.object_link_coms()) {
            assert!(
                (a - b).norm() < 1e-3,
                "{}: moved {} m",
                task.name(),
                (a - b).norm()
            );
        }
        for (a, b) in q.iter().zip(scene.object_configuration()) {
            assert!((a - b).abs() < 5e-3, "{}: q {a} -> {b}", task.name());
        }
    }
}

#[test]
fn ruler_hinges_stop_at_their_limits_under_pushing() {
    let obj = Task::Ruler.object();
    let limit = obj.q_limits()[0][1];
    let root = across(0.25, 0.0);
    for sign in [1.0, -1.0] {
        let mut scene =
            Scene::new(&obj, &SceneConfig::default(), &root, &[0.0, 0.0], &parked()).unwrap();
        // Both hinges twisted toward the same stop, 20 mN m each for three seconds, as a hand
        // folding both would (the bodies' pair of equal and opposite torques per hinge).
        for _ in 0..60 {
            let tau = Vector3::new(0.0, 0.0, sign * 1e-3);
            for (parent, child) in [(0usize, 1usize), (1, 2)] {
                scene.twist_object_link(child, &tau);
                scene.twist_object_link(parent, &-tau);
            }
            assert!(scene.step(&parked()).unwrap().is_none());
            for q in scene.object_configuration() {
                assert!(q.abs() <= limit + 0.03, "sign {sign}: q {q}");
            }
        }
        for q in scene.object_configuration() {
            assert!(
                (q - sign * limit).abs() < 0.05,
                "sign {sign}: stopped at {q}"
            );
        }
    }
}

#[test]
fn rays_hit_the_object_from_the_camera_and_say_which_link() {
    let obj = Task::Ruler.object();
    let root = across(0.22, 0.0);
    let mut scene =
        Scene::new(&obj, &SceneConfig::default(), &root, &[0.0, 0.0], &parked()).unwrap();
    scene.settle(1).unwrap();
    let cam = scene.world_from_camera();
    let eye = Point3::from(cam.translation.vector);
    let target = scene.object_link_com(0);
    let dir = (target - eye).normalize();
    let ray = Ray::new(
        Vector::new(eye.x as f32, eye.y as f32, eye.z as f32),
        Vector::new(dir.x as f32, dir.y as f32, dir.z as f32),
    );
    let (c, toi) = scene
        .world()
        .cast_ray(&ray, 5.0, true, QueryFilter::default())
        .unwrap();
    assert_eq!(scene.body_of_collider(c), Some(SceneBody::Object(0)));
    // The hit is the ruler's top face, 2 mm above its centre of mass.
    let expected = (target - eye).norm() - 0.002 / dir.z.abs();
    assert!((toi as f64 - expected).abs() < 1e-3, "{toi} vs {expected}");
}

#[test]
fn posing_the_object_right_after_building_keeps_queries_and_physics_sound() {
    let obj = Task::KnifeB.object();
    let mut scene = Scene::new(
        &obj,
        &SceneConfig::default(),
        &across(0.25, 0.0),
        &[0.0],
        &parked(),
    )
    .unwrap();
    let root = across(0.2, 0.05);
    scene.set_object_state(&root, &[0.02]).unwrap();
    let q = scene.object_configuration();
    assert!((q[0] - 0.02).abs() < 1e-6, "{q:?}");
    scene.set_object_configuration(&[0.03]).unwrap();
    assert!((scene.object_configuration()[0] - 0.03).abs() < 1e-6);
    assert!(
        scene
            .set_object_configuration(&[0.0, 1.0])
            .unwrap_err()
            .is_bad_input()
    );
    // A NaN root pose is refused (it gave NaN link poses), and the object stays where it was.
    let bad = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(
        scene
            .set_object_state(&bad, &[0.02])
            .unwrap_err()
            .is_bad_input()
    );
    assert!(Scene::new(&obj, &SceneConfig::default(), &bad, &[0.0], &parked()).is_err());
    assert!((scene.object_configuration()[0] - 0.03).abs() < 1e-6);
    scene.set_object_configuration(&[0.02]).unwrap();
    assert!(scene.settle(5).unwrap().is_none());
    let got = scene.object_link_pose(0);
    assert!((got.translation.vector - root.translation.vector).norm() < 1e-3);
    // The axis of the slide is the handle's x axis, through the handle's frame origin.
    let (origin, axis) = scene.joint_axes_world()[0];
    let handle = scene.object_link_pose(0);
    assert!((axis.into_inner() - handle.rotation * Vector3::x()).norm() < 1e-5);
    assert!((origin - Point3::from(handle.translation.vector)).norm() < 1e-5);
}

#[test]
fn quiet_steps_hold_a_resting_object_and_move_the_arm() {
    let obj = Task::Ruler.object();
    let root = across(0.5, -0.2);
    let mut scene = Scene::new(
        &obj,
        &SceneConfig::default(),
        &root,
        &[0.4, -0.4],
        &parked(),
    )
    .unwrap();
    // Contacts settle first (full steps until the links are at rest).
    assert!(scene.settle(20).unwrap().is_none());
    let before = scene.object_link_poses();
    let mut q = parked();
    for k in 0..20 {
        q[0] = -0.02 * k as f64;
        assert!(scene.step(&q).unwrap().is_none());
    }
    // The arm far above: every step quiet, the ruler exactly where it was.
    assert_eq!(scene.object_link_poses(), before);
    let want = So101::new().forward(&q).unwrap().links[5];
    let got = origami_sim::convert::pose_from_rapier(
        scene.world().bodies[scene.arm_link_bodies()[5]].position(),
    );
    assert!((got.translation.vector - want.translation.vector).norm() < 1e-5);
    // A push wakes it: not at rest, so the next step simulates.
    scene.push_object_link(1, &Vector3::new(0.0, 2e-3, 0.0), &scene.object_link_com(1));
    scene.step(&q).unwrap();
    assert_ne!(scene.object_link_poses(), before);
}
