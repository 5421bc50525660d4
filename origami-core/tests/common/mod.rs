//! A hand-built three-link mechanism (a revolute and a prismatic joint off one root) with its
//! exact model, shared by the online-estimator tests.

use nalgebra::{Matrix3, Rotation3, Vector3};
use origami_core::{Joint, JointType, KinematicModel, Link};

pub const PIVOT: [f64; 3] = [0.1, 0.0, 0.6];
pub const SLIDE: [f64; 3] = [0.0, 1.0, 0.0];

/// The k-th of the 20 points of a 5 x 2 x 2 block with its corner at the origin, `dx_m` apart
/// along x, 15 mm along y and 5 mm along z.
pub fn block_point(k: usize, dx_m: f64) -> [f64; 3] {
    [
        (k % 5) as f64 * dx_m,
        (k / 5 % 2) as f64 * 0.015,
        (k / 10) as f64 * 0.005,
    ]
}

/// Reference points: link 0 at x in [0, 0.08], link 1 beyond the pivot, link 2 below.
pub fn reference() -> (Vec<[f64; 3]>, Vec<i64>) {
    let mut pts = Vec::new();
    let mut labels = Vec::new();
    for l in 0..3 {
        for k in 0..20 {
            let [u, v, w] = block_point(k, 0.02);
            let p = match l {
                0 => [u, v, 0.6 + w],
                1 => [0.11 + u, v, 0.6 + w],
                _ => [u, -0.05 + v, 0.6 + w],
            };
            pts.push(p);
            labels.push(l);
        }
    }
    (pts, labels)
}

pub fn model() -> KinematicModel {
    let (pts, labels) = reference();
    KinematicModel {
        format: "origami-model/1".into(),
        num_keypoints: pts.len(),
        labels,
        root: 0,
        links: (0..3)
            .map(|id| Link {
                id,
                num_keypoints: 20,
            })
            .collect(),
        joints: vec![
            Joint {
                parent: 0,
                child: 1,
                joint_type: JointType::Revolute,
                axis: [0.0, 0.0, -1.0],
                origin: Some(PIVOT),
                reference_vector: Some([1.0, 0.0, 0.0]),
                residual: 0.0,
                q_range: [-1.0, 1.0],
                warning: None,
            },
            Joint {
                parent: 0,
                child: 2,
                joint_type: JointType::Prismatic,
                axis: SLIDE,
                origin: None,
                reference_vector: None,
                residual: 0.0,
                q_range: [0.0, 0.03],
                warning: None,
            },
        ],
        reference_frame: 0,
        reference_points: pts.into_iter().map(Some).collect(),
        warnings: Vec::new(),
        diagnostics: None,
    }
}

/// The mechanism at (q_rev, q_pri), with the whole object moved by a root rotation.
pub fn pose_points(q_rev: f64, q_pri: f64, root_angle: f64) -> Vec<[f64; 3]> {
    let (pts, labels) = reference();
    let root = Rotation3::from_axis_angle(&Vector3::x_axis(), root_angle);
    let centre = Vector3::new(0.05, 0.0, 0.6);
    let r_joint: Matrix3<f64> = *Rotation3::from_axis_angle(&-Vector3::z_axis(), q_rev).matrix();
    let pivot = Vector3::from(PIVOT);
    pts.iter()
        .zip(&labels)
        .map(|(p, &l)| {
            let x = Vector3::from(*p);
            let y = match l {
                0 => x,
                1 => r_joint * (x - pivot) + pivot,
                _ => x + Vector3::from(SLIDE) * q_pri,
            };
            let z = root * (y - centre) + centre + Vector3::new(0.01, 0.02, 0.03);
            [z.x, z.y, z.z]
        })
        .collect()
}
