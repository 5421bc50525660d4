//! The wooden folding ruler: three segments in a chain, hinged about axes normal to the table.
//!
//! Real numbers (a 2 m beech "Zollstock", DIN 6403 style): segments about 0.2 m between hinge
//! pins, 16 mm wide, 3 to 4 mm thick; beech about 700 kg/m^3, so a segment weighs
//! 0.2 x 0.016 x 0.004 x 700 = 9.0 g. Lacquered wood on a wooden or laminate table: Coulomb
//! friction about 0.3 to 0.5 (0.4 here). A real ruler's rivet hinges hold a segment
//! horizontally (at least m g L / 2 = 9 mN m); here they are looser, 0.3 mN m: lying on the
//! table the segments' own friction (4.4 mN m for a segment turning about its end) keeps them
//! where they are pushed, and with stiff hinges a one-finger push on a segment turns the root
//! with it (measured: the scripted policy solves 0 of 40 episodes at 3 mN m, 28 of 40 at
//! 0.3 mN m, 20 of 40 at 1 mN m).
//!
//! Links form a chain: 0 the first segment (the root, frame at its centre on the table), 1 the
//! middle one and 2 the last, each with its frame on the hinge it hangs from and its body along
//! its local +x. Joint 0 (0 -> 1) is at the root's +x end, joint 1 (1 -> 2) at the middle
//! segment's far end, both about +z. In the sim the segments lie side by side in one plane (a
//! real ruler stacks them), so they do not collide with each other, and the hinges stop at
//! +-90 degrees. (A chain, not the middle segment as the root with both hinges on it: Rapier
//! 0.36 loses the limit of the first of two limited impulse joints on one parent body when both
//! are at their stops; a chain keeps both, see `tests/scene.rs`.)

use crate::object::{JointKind, JointSpec, LinkSpec, ObjectSpec, ShapeSpec};
use nalgebra::{Isometry3, Vector3};

/// Dimensions and materials of the ruler.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RulerParams {
    /// Segment length, hinge to hinge (and hinge to tip), m.
    pub segment_length_m: f64,
    /// Segment width, m.
    pub width_m: f64,
    /// Segment thickness, m.
    pub thickness_m: f64,
    /// Wood density, kg/m^3.
    pub density_kg_m3: f64,
    /// Friction coefficient of the wood.
    pub friction: f64,
    /// Hinge friction torque, N m.
    pub hinge_friction_n_m: f64,
    /// Hinge limit, rad (symmetric).
    pub hinge_limit_rad: f64,
}

impl Default for RulerParams {
    fn default() -> Self {
        Self {
            segment_length_m: 0.2,
            width_m: 0.016,
            thickness_m: 0.004,
            density_kg_m3: 700.0,
            friction: 0.4,
            hinge_friction_n_m: 3e-4,
            hinge_limit_rad: std::f64::consts::FRAC_PI_2,
        }
    }
}

impl RulerParams {
    /// Mass of one segment, kg.
    pub fn segment_mass_kg(&self) -> f64 {
        self.segment_length_m * self.width_m * self.thickness_m * self.density_kg_m3
    }

    /// The ruler as an object.
    pub fn object(&self) -> ObjectSpec {
        let (l, w, t) = (self.segment_length_m, self.width_m, self.thickness_m);
        let half = [l / 2.0, w / 2.0, t / 2.0];
        let link = |name: &str, cx: f64| LinkSpec {
            name: name.into(),
            mass_kg: self.segment_mass_kg(),
            friction: self.friction,
            shapes: vec![ShapeSpec::cuboid([cx, 0.0, t / 2.0], half)],
        };
        let hinge = |name: &str, parent: usize, x: f64| JointSpec {
            name: name.into(),
            parent,
            child: parent + 1,
            kind: JointKind::Revolute,
            origin: Isometry3::translation(x, 0.0, 0.0),
            axis: Vector3::z_axis(),
            limits: Some([-self.hinge_limit_rad, self.hinge_limit_rad]),
            friction: self.hinge_friction_n_m,
            damping: 0.0,
        };
        ObjectSpec {
            name: "ruler".into(),
            links: vec![
                link("first", 0.0),
                link("middle", l / 2.0),
                link("last", l / 2.0),
            ],
            joints: vec![hinge("hinge_1", 0, l / 2.0), hinge("hinge_2", 1, l)],
            root: 0,
        }
    }
}
