//! The simulated world: a table, the SO-101 arm and one articulated object in a Rapier
//! [`PhysicsWorld`], with the camera of the scene config.
//!
//! # Public API (stable: the camera, tracker and demo recorder build on it)
//! - [`Scene::new`] builds the world with the object at a given state and the arm at a given q.
//! - Object: [`Scene::object`] (the [`ObjectSpec`] with the values in use), its link bodies
//!   [`Scene::object_link_bodies`], link frames [`Scene::object_link_pose`] /
//!   [`Scene::object_link_poses`], centres of mass [`Scene::object_link_com`], the true joint
//!   positions [`Scene::object_configuration`], the joint axes in the world
//!   [`Scene::joint_axes_world`], and [`Scene::set_object_state`] to pose the links directly
//!   (the demo recorder; velocities are zeroed and scene queries refreshed), or
//!   [`Scene::set_object_configuration`] to change q only.
//! - Arm: [`Scene::arm_link_bodies`], [`Scene::arm_q`], [`Scene::arm_qvel`],
//!   [`Scene::tool_pose`], [`Scene::set_arm_q`] (teleport, e.g. to park it out of view), and
//!   [`Scene::step`], which drives the arm to a new q over one control step of physics.
//! - Camera: [`Scene::camera`] (eye, target, intrinsics) and [`Scene::world_from_camera`].
//! - Queries: [`Scene::world`] for Rapier's ray casts and [`Scene::body_of_collider`] to tell
//!   what a ray hit (table, arm link i, object link i).
//!
//! World frame: the arm's base frame, z up; the table's top is the plane z = 0. Object link
//! frames are those of [`ObjectSpec`]; poses are `Isometry3<f64>` (link frame to world).

pub mod arm;

use crate::config::{CONTROL_DT_S, CameraConfig, SceneConfig};
use crate::convert;
use crate::object::{JointKind, ObjectSpec, ShapeSpec};
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use origami_core::arm::{NUM_JOINTS, NUM_LINKS, So101};
use origami_core::{OrigamiError, Result};
use rapier3d::prelude::*;

/// Collision group of the arm's links.
pub const GROUP_ARM: Group = Group::GROUP_1;
/// Collision group of the table.
pub const GROUP_TABLE: Group = Group::GROUP_2;
/// Collision group of the object's links.
pub const GROUP_OBJECT: Group = Group::GROUP_3;

/// What a collider belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneBody {
    /// The table.
    Table,
    /// Arm link `i` (the order of `origami_core::arm::LINKS`).
    Arm(usize),
    /// Object link `i` (the order of [`ObjectSpec::links`]).
    Object(usize),
}

impl SceneBody {
    fn user_data(self) -> u128 {
        match self {
            Self::Table => 1 << 64,
            Self::Arm(i) => (2 << 64) | i as u128,
            Self::Object(i) => (3 << 64) | i as u128,
        }
    }

    pub(crate) fn from_user_data(d: u128) -> Option<Self> {
        let i = (d & 0xffff_ffff) as usize;
        match d >> 64 {
            1 => Some(Self::Table),
            2 => Some(Self::Arm(i)),
            3 => Some(Self::Object(i)),
            _ => None,
        }
    }
}

/// Why the physics state cannot be trusted any more.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BlowUp {
    /// A position or velocity became NaN or infinite.
    NonFinite,
    /// An object link moved faster than the bound, m/s.
    Speed(f64),
    /// An object link turned faster than the bound, rad/s.
    Spin(f64),
    /// A contact deeper than the bound, m.
    Penetration(f64),
    /// An object link left the table (fell below it), m.
    OffTable(f64),
}

impl BlowUp {
    /// A short name for logs and info extras.
    pub fn name(&self) -> &'static str {
        match self {
            Self::NonFinite => "non_finite",
            Self::Speed(_) => "speed",
            Self::Spin(_) => "spin",
            Self::Penetration(_) => "penetration",
            Self::OffTable(_) => "off_table",
        }
    }
}

/// The table, the arm and one object in a Rapier world.
pub struct Scene {
    world: PhysicsWorld,
    cfg: SceneConfig,
    object: ObjectSpec,
    object_bodies: Vec<RigidBodyHandle>,
    object_colliders: Vec<ColliderHandle>,
    arm_bodies: [RigidBodyHandle; NUM_LINKS],
    table_body: RigidBodyHandle,
    arm_model: So101,
    arm_q: [f64; NUM_JOINTS],
    arm_qvel: [f64; NUM_JOINTS],
    time_s: f64,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("object", &self.object.name)
            .field("arm_q", &self.arm_q)
            .field("time_s", &self.time_s)
            .finish_non_exhaustive()
    }
}

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

fn shape_collider(shape: &ShapeSpec) -> Result<ColliderBuilder> {
    Ok(match shape {
        ShapeSpec::Cuboid {
            pose,
            half_extents_m: h,
        } => ColliderBuilder::cuboid(h[0] as f32, h[1] as f32, h[2] as f32)
            .position(convert::pose_to_rapier(pose)),
        ShapeSpec::Capsule { a_m, b_m, radius_m } => ColliderBuilder::capsule_from_endpoints(
            convert::vec_to_rapier(&Vector3::from(*a_m)),
            convert::vec_to_rapier(&Vector3::from(*b_m)),
            *radius_m as f32,
        ),
        ShapeSpec::ConvexHull { points_m } => {
            let pts: Vec<Vector> = points_m
                .iter()
                .map(|p| convert::vec_to_rapier(&Vector3::from(*p)))
                .collect();
            ColliderBuilder::convex_hull(&pts).ok_or_else(|| {
                OrigamiError::invalid(format!(
                    "convex hull of {} points is degenerate (flat or too few points)",
                    pts.len()
                ))
            })?
        }
    })
}

/// A frame whose x axis is `axis` (Rapier's joints move along or about their frames' x).
fn align_x(axis: &Unit<Vector3<f64>>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
        // Opposite to x: any half turn about an axis normal to x.
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}

/// A joint's Rapier frames on its parent and child (x along the motion axis) and its free axis.
fn joint_frames(j: &crate::object::JointSpec) -> (Isometry3<f64>, Isometry3<f64>, JointAxis) {
    let align = Isometry3::from_parts(Default::default(), align_x(&j.axis));
    let axis = match j.kind {
        JointKind::Prismatic => JointAxis::LinX,
        _ => JointAxis::AngX,
    };
    (j.origin * align, align, axis)
}

impl Scene {
    /// Builds the world with the object's root at `root_pose` and joint positions `q`, and the
    /// arm at joint angles `arm_q` (radians, six).
    pub fn new(
        object: &ObjectSpec,
        cfg: &SceneConfig,
        root_pose: &Isometry3<f64>,
        q: &[f64],
        arm_q: &[f64; NUM_JOINTS],
    ) -> Result<Self> {
        object.validate()?;
        cfg.validate()?;
        let poses = object.link_poses(root_pose, q)?;
        let arm_model = So101::new();
        let frames = arm_model.forward(arm_q)?;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -cfg.physics.gravity_m_s2 as f32);
        let ip = &mut world.integration_parameters;
        ip.dt = cfg.physics.dt_s() as f32;
        ip.num_solver_iterations = cfg.physics.solver_iterations;
        // The objects are centimetre-sized: Rapier's tolerances scale with the length unit.
        ip.length_unit = 0.1;

        let t = &cfg.table;
        let table_body = world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(
            t.top_center_m[0] as f32,
            t.top_center_m[1] as f32,
            -0.025,
        )));
        let table_collider =
            ColliderBuilder::cuboid(t.half_size_m[0] as f32, t.half_size_m[1] as f32, 0.025)
                .friction(t.friction as f32)
                .collision_groups(groups(GROUP_TABLE, GROUP_OBJECT))
                .user_data(SceneBody::Table.user_data());
        world.insert_collider(table_collider, Some(table_body));

        let mut arm_bodies = [RigidBodyHandle::invalid(); NUM_LINKS];
        for (i, pose) in arm::link_poses(&Isometry3::identity(), &frames)
            .iter()
            .enumerate()
        {
            let body = world.insert_body(
                RigidBodyBuilder::kinematic_position_based()
                    .pose(convert::pose_to_rapier(pose))
                    .can_sleep(false),
            );
            for c in arm::link_colliders(i) {
                let c = c
                    .collision_groups(groups(GROUP_ARM, GROUP_OBJECT))
                    .friction(0.5)
                    .user_data(SceneBody::Arm(i).user_data());
                world.insert_collider(c, Some(body));
            }
            arm_bodies[i] = body;
        }

        let mut object_bodies = Vec::with_capacity(object.links.len());
        let mut object_colliders = Vec::new();
        for (i, (link, pose)) in object.links.iter().zip(&poses).enumerate() {
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(convert::pose_to_rapier(pose))
                    .can_sleep(false),
            );
            let total: f64 = link.shapes.iter().map(ShapeSpec::volume_m3).sum();
            for shape in &link.shapes {
                let share = link.mass_kg * shape.volume_m3() / total;
                let c = shape_collider(shape)
                    .map_err(|e| {
                        OrigamiError::invalid(format!(
                            "object {} link {}: {e}",
                            object.name, link.name
                        ))
                    })?
                    .mass(share as f32)
                    .friction(link.friction as f32)
                    .collision_groups(groups(GROUP_OBJECT, GROUP_ARM | GROUP_TABLE))
                    .user_data(SceneBody::Object(i).user_data());
                object_colliders.push(world.insert_collider(c, Some(body)));
            }
            object_bodies.push(body);
        }
        for j in &object.joints {
            let (frame1, frame2, axis) = joint_frames(j);
            let locked = match j.kind {
                JointKind::Revolute => JointAxesMask::LOCKED_REVOLUTE_AXES,
                JointKind::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
                JointKind::Fixed => JointAxesMask::LOCKED_FIXED_AXES,
            };
            let mut b = GenericJointBuilder::new(locked)
                .local_frame1(convert::pose_to_rapier(&frame1))
                .local_frame2(convert::pose_to_rapier(&frame2))
                .contacts_enabled(false);
            if let (Some([lo, hi]), true) = (j.limits, j.kind != JointKind::Fixed) {
                b = b.limits(axis, [lo as f32, hi as f32]);
            }
            if j.kind != JointKind::Fixed && (j.friction > 0.0 || j.damping > 0.0) {
                // A velocity motor toward rest whose force is capped at the friction:
                // Coulomb friction (stiff below the cap), plus viscous damping.
                let factor = if j.friction > 0.0 { 1e3 } else { j.damping };
                let cap = if j.friction > 0.0 {
                    j.friction
                } else {
                    f64::MAX
                };
                b = b
                    .motor_model(axis, MotorModel::ForceBased)
                    .motor_velocity(axis, 0.0, factor as f32)
                    .motor_max_force(axis, cap as f32);
            }
            world.impulse_joints.insert(
                object_bodies[j.parent],
                object_bodies[j.child],
                b.build(),
                true,
            );
        }
        // Every limit again, on a joint of its own after all the others: Rapier 0.36.1 loses the
        // limit row of the first of several limit-active impulse joints in an island (the
        // hinge test of tests/scene.rs: both ruler hinges at their stops, the first one passed
        // its stop at 0.2 rad/s). With the copies every stop holds; a copy costs one row.
        for j in &object.joints {
            if let (Some([lo, hi]), true) = (j.limits, j.kind != JointKind::Fixed) {
                let (frame1, frame2, axis) = joint_frames(j);
                let b = GenericJointBuilder::new(JointAxesMask::empty())
                    .local_frame1(convert::pose_to_rapier(&frame1))
                    .local_frame2(convert::pose_to_rapier(&frame2))
                    .contacts_enabled(false)
                    .limits(axis, [lo as f32, hi as f32]);
                world.impulse_joints.insert(
                    object_bodies[j.parent],
                    object_bodies[j.child],
                    b.build(),
                    true,
                );
            }
        }
        // One physics step of a microsecond before anything else: Rapier 0.36.1 panics in its
        // joint colouring when collisions are detected (`detect_collisions`, which pose edits
        // need for fresh queries) before the first step of a world with joints.
        world.integration_parameters.dt = 1e-6;
        world.step();
        world.integration_parameters.dt = cfg.physics.dt_s() as f32;
        let scene = Self {
            world,
            cfg: *cfg,
            object: object.clone(),
            object_bodies,
            object_colliders,
            arm_bodies,
            table_body,
            arm_model,
            arm_q: *arm_q,
            arm_qvel: [0.0; NUM_JOINTS],
            time_s: 0.0,
        };
        Ok(scene)
    }

    /// Brings colliders, the broad phase and contacts up to date with edited poses.
    fn refresh_queries(&mut self) {
        self.world.detect_collisions(&(), &());
    }

    /// The Rapier world (for ray casts: `world().cast_ray(..)`, `query_pipeline()`).
    pub fn world(&self) -> &PhysicsWorld {
        &self.world
    }

    /// The scene config in use.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// The object, with the masses and frictions in use.
    pub fn object(&self) -> &ObjectSpec {
        &self.object
    }

    /// The camera of the scene config (eye, target, up, intrinsics).
    pub fn camera(&self) -> &CameraConfig {
        &self.cfg.camera
    }

    /// The camera frame (OpenCV: x right, y down, z forward) in the world.
    pub fn world_from_camera(&self) -> Isometry3<f64> {
        // Validated when the scene was built.
        self.cfg
            .camera
            .world_from_camera()
            .unwrap_or_else(|_| Isometry3::identity())
    }

    /// Simulated time since the scene was built, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The rigid body of each object link, in [`ObjectSpec::links`] order.
    pub fn object_link_bodies(&self) -> &[RigidBodyHandle] {
        &self.object_bodies
    }

    /// The colliders of the object's links (every shape of every link).
    pub fn object_colliders(&self) -> &[ColliderHandle] {
        &self.object_colliders
    }

    /// The rigid body of each arm link, in `origami_core::arm::LINKS` order.
    pub fn arm_link_bodies(&self) -> &[RigidBodyHandle; NUM_LINKS] {
        &self.arm_bodies
    }

    /// The table's body.
    pub fn table_body(&self) -> RigidBodyHandle {
        self.table_body
    }

    /// What the collider `c` belongs to (e.g. the collider a ray hit).
    pub fn body_of_collider(&self, c: ColliderHandle) -> Option<SceneBody> {
        self.world
            .colliders
            .get(c)
            .and_then(|c| SceneBody::from_user_data(c.user_data))
    }

    /// The frame of object link `l` in the world.
    /// Panics when `l` is not a link of the object, as slice indexing does.
    pub fn object_link_pose(&self, l: usize) -> Isometry3<f64> {
        convert::pose_from_rapier(self.world.bodies[self.object_bodies[l]].position())
    }

    /// The exact bits of object link `l`'s pose as the physics holds it (f32 translation and
    /// rotation), for telling whether the link moved at all between two frames.
    pub(crate) fn object_link_pose_bits(&self, l: usize) -> [u32; 7] {
        convert::pose_bits(self.world.bodies[self.object_bodies[l]].position())
    }

    /// The frames of all object links in the world.
    pub fn object_link_poses(&self) -> Vec<Isometry3<f64>> {
        (0..self.object_bodies.len())
            .map(|l| self.object_link_pose(l))
            .collect()
    }

    /// The centre of mass of object link `l` in the world (the link's position in the rewards).
    /// Panics when `l` is not a link of the object, as slice indexing does.
    pub fn object_link_com(&self, l: usize) -> Point3<f64> {
        convert::point_from_rapier(self.world.bodies[self.object_bodies[l]].center_of_mass())
    }

    /// The centre of mass of object link `l` in its own frame.
    /// Panics when `l` is not a link of the object, as slice indexing does.
    pub fn object_link_local_com(&self, l: usize) -> Point3<f64> {
        convert::point_from_rapier(self.world.bodies[self.object_bodies[l]].local_center_of_mass())
    }

    /// Centres of mass of all object links.
    pub fn object_link_coms(&self) -> Vec<Point3<f64>> {
        (0..self.object_bodies.len())
            .map(|l| self.object_link_com(l))
            .collect()
    }

    /// True joint positions of the object (rad, m), moving joints in [`ObjectSpec`] order.
    pub fn object_configuration(&self) -> Vec<f64> {
        self.object.configuration_of(&self.object_link_poses())
    }

    /// Each moving joint's axis in the world now: a point on it (the joint frame's origin) and
    /// its direction, with the sign of q.
    pub fn joint_axes_world(&self) -> Vec<(Point3<f64>, Unit<Vector3<f64>>)> {
        self.object
            .moving_joints()
            .into_iter()
            .map(|j| {
                let parent = self.object_link_pose(self.object.joints[j].parent);
                self.object.joint_axis_world(j, &parent)
            })
            .collect()
    }

    /// Puts the object's root at `root_pose` and its joints at `q`, at rest; scene queries see
    /// the new poses at once. The demo recorder poses the object this way, frame by frame.
    pub fn set_object_state(&mut self, root_pose: &Isometry3<f64>, q: &[f64]) -> Result<()> {
        let poses = self.object.link_poses(root_pose, q)?;
        for (h, pose) in self.object_bodies.iter().zip(&poses) {
            let b = &mut self.world.bodies[*h];
            b.set_position(convert::pose_to_rapier(pose), true);
            b.set_linvel(Vector::ZERO, true);
            b.set_angvel(Vector::ZERO, true);
        }
        self.refresh_queries();
        Ok(())
    }

    /// Applies `impulse_n_s` at the world point `point_m` of object link `l` (a disturbance or a
    /// test's push).
    /// Panics when `l` is not a link of the object, as slice indexing does.
    pub fn push_object_link(
        &mut self,
        l: usize,
        impulse_n_s: &Vector3<f64>,
        point_m: &Point3<f64>,
    ) {
        let b = &mut self.world.bodies[self.object_bodies[l]];
        b.apply_impulse_at_point(
            convert::vec_to_rapier(impulse_n_s),
            convert::point_to_rapier(point_m),
            true,
        );
    }

    /// Applies the angular impulse `impulse_n_m_s` (world frame) to object link `l`.
    /// Panics when `l` is not a link of the object, as slice indexing does.
    pub fn twist_object_link(&mut self, l: usize, impulse_n_m_s: &Vector3<f64>) {
        let b = &mut self.world.bodies[self.object_bodies[l]];
        b.apply_torque_impulse(convert::vec_to_rapier(impulse_n_m_s), true);
    }

    /// The lowest height the fingertip's centre can take at (x, y) without entering an object
    /// from above: where a ball of the fingertip's radius dropped from 30 cm first touches an
    /// object link; None when nothing is below. (The env keeps the arm from pressing an object
    /// into the table: the real servos stall there, a kinematic arm would not.)
    pub fn fingertip_floor_m(&self, x: f64, y: f64) -> Option<f64> {
        let start = 0.3f32;
        let ball = Ball::new(arm::fingertip_radius_m() as f32);
        let pose = Pose::from_translation(Vector::new(x as f32, y as f32, start));
        let filter = QueryFilter::new().groups(groups(GROUP_ARM, GROUP_OBJECT));
        let opts = rapier3d::parry::query::ShapeCastOptions::with_max_time_of_impact(start);
        self.world
            .query_pipeline_with_filter(filter)
            .cast_shape(&pose, Vector::new(0.0, 0.0, -1.0), &ball, opts)
            .map(|(_, hit)| (start - hit.time_of_impact) as f64)
    }

    /// Puts the joints at `q` with the root where it is now, at rest (see
    /// [`set_object_state`](Self::set_object_state)).
    pub fn set_object_configuration(&mut self, q: &[f64]) -> Result<()> {
        let root = self.object_link_pose(self.object.root);
        self.set_object_state(&root, q)
    }

    /// Arm joint angles, rad.
    pub fn arm_q(&self) -> &[f64; NUM_JOINTS] {
        &self.arm_q
    }

    /// Arm joint velocities over the last control step, rad/s.
    pub fn arm_qvel(&self) -> &[f64; NUM_JOINTS] {
        &self.arm_qvel
    }

    /// The arm model the scene's arm is built from.
    pub fn arm_model(&self) -> &So101 {
        &self.arm_model
    }

    /// The tool-point frame in the world.
    pub fn tool_pose(&self) -> Isometry3<f64> {
        // arm_q is always a checked, finite 6-vector.
        self.arm_model
            .tool_pose(&self.arm_q)
            .unwrap_or_else(|_| Isometry3::identity())
    }

    /// Moves the arm to `q` at once (no sweep through the objects), at rest.
    pub fn set_arm_q(&mut self, q: &[f64; NUM_JOINTS]) -> Result<()> {
        self.place_arm(q)?;
        self.arm_q = *q;
        self.arm_qvel = [0.0; NUM_JOINTS];
        self.refresh_queries();
        Ok(())
    }

    /// One control step ([`CONTROL_DT_S`]) of physics: the arm moves from its q to `q_target`
    /// along the straight joint-space line, the kinematic links following it substep by
    /// substep; a quiet step (see [`PhysicsConfig::quiet_substeps`](crate::PhysicsConfig))
    /// takes fewer substeps or none. Returns the blow-up seen at its end, if any: the state is
    /// then not to be trusted, but for [`BlowUp::OffTable`] alone, a real state (see
    /// [`Scene::blow_up`]).
    pub fn step(&mut self, q_target: &[f64; NUM_JOINTS]) -> Result<Option<BlowUp>> {
        let end = self.arm_model.tool_pose(q_target)?;
        let q0 = self.arm_q;
        let quiet = self.is_quiet(&Point3::from(end.translation.vector));
        let n = if quiet {
            self.cfg.physics.quiet_substeps
        } else {
            self.cfg.physics.substeps
        };
        if n == 0 {
            // Nothing can touch the resting object: hold it and move the arm.
            for h in &self.object_bodies {
                let b = &mut self.world.bodies[*h];
                b.set_linvel(Vector::ZERO, false);
                b.set_angvel(Vector::ZERO, false);
            }
            self.place_arm(q_target)?;
            self.refresh_queries();
        } else {
            self.world.integration_parameters.dt = (CONTROL_DT_S / n as f64) as f32;
            let mut q = [0.0; NUM_JOINTS];
            for s in 1..=n {
                let f = s as f64 / n as f64;
                for k in 0..NUM_JOINTS {
                    q[k] = q0[k] + (q_target[k] - q0[k]) * f;
                }
                let frames = self.arm_model.forward(&q)?;
                for (h, pose) in self
                    .arm_bodies
                    .iter()
                    .zip(arm::link_poses(&Isometry3::identity(), &frames))
                {
                    self.world.bodies[*h]
                        .set_next_kinematic_position(convert::pose_to_rapier(&pose));
                }
                self.world.step();
            }
        }
        for k in 0..NUM_JOINTS {
            self.arm_qvel[k] = (q_target[k] - q0[k]) / CONTROL_DT_S;
        }
        self.arm_q = *q_target;
        self.time_s += CONTROL_DT_S;
        Ok(self.blow_up())
    }

    /// Puts the arm's link bodies at `q` at once.
    fn place_arm(&mut self, q: &[f64; NUM_JOINTS]) -> Result<()> {
        let frames = self.arm_model.forward(q)?;
        for (h, pose) in self
            .arm_bodies
            .iter()
            .zip(arm::link_poses(&Isometry3::identity(), &frames))
        {
            self.world.bodies[*h].set_position(convert::pose_to_rapier(&pose), false);
        }
        Ok(())
    }

    /// True when neither the tool point now nor at `tool_end` comes within the quiet distance
    /// of an object link's bounding box and every object link is at rest (below 5 mm/s and
    /// 0.05 rad/s: resting contact jitters below that): a step that only the resting contacts take part in.
    fn is_quiet(&self, tool_end: &Point3<f64>) -> bool {
        let p = &self.cfg.physics;
        if p.quiet_substeps == p.substeps {
            return false;
        }
        let now = Point3::from(self.tool_pose().translation.vector);
        let at_rest = self.object_bodies.iter().all(|h| {
            let b = &self.world.bodies[*h];
            b.linvel().length() < 5e-3 && b.angvel().length() < 5e-2
        });
        at_rest
            && self.object_colliders.iter().all(|c| {
                let aabb = self.world.colliders[*c].compute_aabb();
                [now, *tool_end].iter().all(|t| {
                    let d = aabb.distance_to_local_point(convert::point_to_rapier(t), true);
                    d as f64 > p.quiet_distance_m
                })
            })
    }

    /// Lets the object settle for `steps` control steps with the arm still.
    pub fn settle(&mut self, steps: usize) -> Result<Option<BlowUp>> {
        let q = self.arm_q;
        for _ in 0..steps {
            if let Some(b) = self.step(&q)? {
                return Ok(Some(b));
            }
        }
        self.arm_qvel = [0.0; NUM_JOINTS];
        Ok(None)
    }

    /// Checks the object's state against the blow-up bounds of the config. A link off the
    /// table is reported only when nothing else is wrong: the environment treats it as a
    /// real outcome, which a NaN or an explosion elsewhere in the object is not.
    pub fn blow_up(&self) -> Option<BlowUp> {
        let p = &self.cfg.physics;
        if !self.world.quarantine().bodies().is_empty() {
            return Some(BlowUp::NonFinite);
        }
        let mut off_table = None;
        for h in &self.object_bodies {
            let b = &self.world.bodies[*h];
            let (pos, v, w) = (b.translation(), b.linvel(), b.angvel());
            let finite = convert::is_finite(pos)
                && convert::is_finite(v)
                && convert::is_finite(w)
                && b.rotation().is_finite();
            if !finite {
                return Some(BlowUp::NonFinite);
            }
            let speed = v.length() as f64;
            if speed > p.max_link_speed_m_s {
                return Some(BlowUp::Speed(speed));
            }
            let spin = w.length() as f64;
            if spin > p.max_link_spin_rad_s {
                return Some(BlowUp::Spin(spin));
            }
            let z = b.center_of_mass().z as f64;
            if z < -0.02 && off_table.is_none() {
                off_table = Some(BlowUp::OffTable(z));
            }
        }
        for c in &self.object_colliders {
            for pair in self.world.narrow_phase.contact_pairs_with(*c) {
                if let Some((_, contact)) = pair.find_deepest_contact() {
                    let depth = -contact.dist as f64;
                    if depth > p.max_penetration_m {
                        return Some(BlowUp::Penetration(depth));
                    }
                }
            }
        }
        off_table
    }
}
