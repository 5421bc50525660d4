//! Retractable utility knives: a handle (the root) and a blade carrier sliding along the
//! handle's axis on one prismatic joint, with a slider knob on top that the gripper pushes.
//!
//! The three variants stand in for PartNet-Mobility 101057, 101062 and 101085 (whose meshes are
//! not shipped): handles of 150, 130 and 170 mm with 40, 30 and 50 mm of blade travel, sized
//! like common 18 mm snap-off and trapezoid-blade knives. Handle: ABS/zinc body about 90 to
//! 120 g; blade carrier and blade about 15 g. The knob stands 12 mm above the handle so the
//! gripper's 8 mm fingertip envelope can push it without riding on the handle. The slide's
//! friction (0.08 N) is well below what the handle's own table friction resists
//! (0.4 x 0.1 kg x g = 0.4 N), so pushing the knob moves the blade, not the knife.
//!
//! Frames: the handle's frame at its rear end on the table, +x toward the blade; the blade's
//! frame is the joint frame, at the handle's rear end at q = 0, sliding along +x. q = 0 is the
//! blade fully retracted, q = travel fully out.

use crate::object::{JointKind, JointSpec, LinkSpec, ObjectSpec, ShapeSpec};
use nalgebra::{Isometry3, Vector3};

/// Dimensions of one knife.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KnifeParams {
    /// Handle length, m.
    pub handle_length_m: f64,
    /// Handle width, m.
    pub handle_width_m: f64,
    /// Handle height, m.
    pub handle_height_m: f64,
    /// Handle mass, kg.
    pub handle_mass_kg: f64,
    /// Blade (carrier + blade + knob) mass, kg.
    pub blade_mass_kg: f64,
    /// Blade travel, m.
    pub travel_m: f64,
    /// Friction coefficient of the handle on the table.
    pub friction: f64,
    /// Slide friction force, N.
    pub slide_friction_n: f64,
}

impl KnifeParams {
    /// Knife a (101057): 150 mm handle, 40 mm travel.
    pub fn variant_a() -> Self {
        Self::sized(0.15, 0.04, 0.10)
    }

    /// Knife b (101062): 130 mm handle, 30 mm travel.
    pub fn variant_b() -> Self {
        Self::sized(0.13, 0.03, 0.09)
    }

    /// Knife c (101085): 170 mm handle, 50 mm travel.
    pub fn variant_c() -> Self {
        Self::sized(0.17, 0.05, 0.12)
    }

    fn sized(length_m: f64, travel_m: f64, handle_mass_kg: f64) -> Self {
        Self {
            handle_length_m: length_m,
            handle_width_m: 0.025,
            handle_height_m: 0.018,
            handle_mass_kg,
            blade_mass_kg: 0.015,
            travel_m,
            friction: 0.4,
            slide_friction_n: 0.08,
        }
    }

    /// Knob height above the handle's top, m.
    pub const KNOB_HEIGHT_M: f64 = 0.012;
    /// Knob length along the handle, m.
    pub const KNOB_LENGTH_M: f64 = 0.012;

    /// Position of the knob's centre along the blade frame's x, m.
    pub fn knob_x_m(&self) -> f64 {
        // The knob starts 30% along the handle, so that full travel keeps it on the handle.
        0.3 * self.handle_length_m
    }

    /// The knife as an object called `name`.
    pub fn object(&self, name: &str) -> ObjectSpec {
        let (l, w, h) = (
            self.handle_length_m,
            self.handle_width_m,
            self.handle_height_m,
        );
        let handle = LinkSpec {
            name: "handle".into(),
            mass_kg: self.handle_mass_kg,
            friction: self.friction,
            shapes: vec![ShapeSpec::cuboid(
                [l / 2.0, 0.0, h / 2.0],
                [l / 2.0, w / 2.0, h / 2.0],
            )],
        };
        // The carrier runs inside the handle (no contact with it: they never collide) and the
        // blade sticks out of the front by the travel when fully extended; 1 mm above the table.
        let blade_len = 0.8 * l;
        let blade = LinkSpec {
            name: "blade".into(),
            mass_kg: self.blade_mass_kg,
            friction: self.friction,
            shapes: vec![
                ShapeSpec::cuboid(
                    [0.2 * l + blade_len / 2.0, 0.0, h / 2.0],
                    [blade_len / 2.0, 0.0045, 0.0045],
                ),
                ShapeSpec::cuboid(
                    [self.knob_x_m(), 0.0, h + Self::KNOB_HEIGHT_M / 2.0],
                    [Self::KNOB_LENGTH_M / 2.0, 0.005, Self::KNOB_HEIGHT_M / 2.0],
                ),
            ],
        };
        ObjectSpec {
            name: name.into(),
            links: vec![handle, blade],
            joints: vec![JointSpec {
                name: "slide".into(),
                parent: 0,
                child: 1,
                kind: JointKind::Prismatic,
                origin: Isometry3::identity(),
                axis: Vector3::x_axis(),
                limits: Some([0.0, self.travel_m]),
                friction: self.slide_friction_n,
                damping: 0.0,
            }],
            root: 0,
        }
    }
}
