//! The SO-101 arm in Rapier, built from `origami_core::arm`: one position-based kinematic body
//! per link, posed by the core's forward kinematics, with the core's capsule and box envelopes.
//!
//! Kinematic links follow the joint trajectory exactly, so contacts with the objects are stiff
//! and the step costs no articulated solve (STACK.md measured a 3-body multibody at a quarter
//! of the speed of the same bodies on impulse joints, and motor-driven links would sag under
//! contact). The STS3215's effort limit (3.35 N m) is then not modelled: the objects weigh 10
//! to 135 g and pushing them takes well under 0.1 N m at any joint.

use crate::convert;
use nalgebra::{Isometry3, Vector3};
use origami_core::arm::{ArmFrames, CollisionShape, LINKS, NUM_LINKS};
use rapier3d::prelude::*;

/// Length of the gripper's fingertip, m: the last part of the gripper-link envelope, which gets
/// the jaw's radius instead of the motor's (see [`link_colliders`]).
pub const FINGERTIP_LENGTH_M: f64 = 0.03;

/// Radius of the fingertip envelope around the tool point, m (the moving jaw's radius).
pub fn fingertip_radius_m() -> f64 {
    match LINKS[6].shape {
        CollisionShape::Capsule { radius_m, .. } => radius_m,
        CollisionShape::Cuboid { half_extents_m, .. } => half_extents_m[0],
    }
}

fn capsule(a: [f64; 3], b: [f64; 3], r: f64) -> ColliderBuilder {
    ColliderBuilder::capsule_from_endpoints(
        convert::vec_to_rapier(&Vector3::from(a)),
        convert::vec_to_rapier(&Vector3::from(b)),
        r as f32,
    )
}

/// The collider builders of link `i`, in its frame, with the link's mass shared between them.
///
/// The core's gripper-link capsule has the wrist-roll motor's radius (16 mm) all the way to the
/// tool point, which makes a 16 mm ball of the fingertips; the real fixed jaw is a plate about
/// as wide as the moving jaw. So its last [`FINGERTIP_LENGTH_M`] gets the moving jaw's radius.
pub fn link_colliders(i: usize) -> Vec<ColliderBuilder> {
    let spec = &LINKS[i];
    let parts = match spec.shape {
        CollisionShape::Cuboid {
            center_m,
            half_extents_m,
        } => vec![
            ColliderBuilder::cuboid(
                half_extents_m[0] as f32,
                half_extents_m[1] as f32,
                half_extents_m[2] as f32,
            )
            .translation(convert::vec_to_rapier(&Vector3::from(center_m))),
        ],
        CollisionShape::Capsule { a_m, b_m, radius_m } if i == 5 => {
            let (a, b) = (Vector3::from(a_m), Vector3::from(b_m));
            let s = b - (b - a).normalize() * FINGERTIP_LENGTH_M;
            vec![
                capsule(a_m, s.into(), radius_m),
                capsule(s.into(), b_m, fingertip_radius_m()),
            ]
        }
        CollisionShape::Capsule { a_m, b_m, radius_m } => vec![capsule(a_m, b_m, radius_m)],
    };
    let share = (spec.mass_kg / parts.len() as f64) as f32;
    parts.into_iter().map(|c| c.mass(share)).collect()
}

/// World poses of the arm's links from frames in the base frame, with the base at `base`.
pub fn link_poses(base: &Isometry3<f64>, frames: &ArmFrames) -> [Isometry3<f64>; NUM_LINKS] {
    frames.links.map(|l| base * l)
}
