//! The dry run's world: origami-hw's STS3215 emulator (in memory, through the same bus code)
//! drives the simulated SO-101 of origami-sim, whose object reacts, and origami-sim's camera
//! and tracker write the keypoint stream, line by line in the stream format, for the same
//! parser the real tracker's lines go through. The loop itself is [`super::control`],
//! unchanged.
//!
//! Lock-step time: each frame the world advances the emulated servos and the physics by one
//! control period of the simulator (50 ms): the servos' positions after that period are the
//! simulated arm's joint angles (a kinematic arm), the object is stepped with them, and the
//! camera sees the result. The deploy loop's clocks read the emulated time.

use super::DeployError;
use super::feed::{FeedItem, KeypointFeed, format_frame};
use nalgebra::{Isometry3, Point3};
use origami_core::arm::{ArmCalibration, JOINTS, NUM_JOINTS, RawMapping};
use origami_core::env::{EnvRng, env_rng};
use origami_hw::emulator::{SharedBus, VirtualBus, lock};
use origami_hw::protocol::registers as reg;
use origami_hw::safety::Clock;
use origami_sim::env::{Episode, home_q, task};
use origami_sim::perception::{Keypoint, SimCamera, Tracker, TrackerConfig};
use origami_sim::{CONTROL_DT_S, EnvConfig, Scene, Task};
use serde_json::json;
use std::time::Duration;

/// A fault the dry run puts into the world at a frame (`--inject KIND@FRAME`).
#[derive(Clone, Debug, PartialEq)]
pub enum Injection {
    /// Servo `id` stops answering.
    Silent(u8),
    /// The port vanishes.
    Vanish,
    /// Servo `id` reads 80 C.
    Hot(u8),
    /// The frame's first point gets a NaN coordinate (as Python's json.dumps writes it).
    Nan,
    /// The frame lacks its last point.
    Short,
    /// SIGINT arrives (the stop flag is raised).
    Interrupt,
}

impl Injection {
    /// Parses `KIND@FRAME`: `silent:ID`, `vanish`, `hot:ID`, `nan`, `short`, `sigint`.
    pub fn parse(text: &str) -> Result<(Self, u64), DeployError> {
        let bad = || {
            DeployError::bad(format!(
                "--inject {text:?}: expected KIND@FRAME with KIND silent:ID, hot:ID, vanish, nan, short or sigint"
            ))
        };
        let (kind, at) = text.split_once('@').ok_or_else(bad)?;
        let at: u64 = at.parse().map_err(|_| bad())?;
        let id = |s: &str| -> Result<u8, DeployError> {
            let id: u8 = s.parse().map_err(|_| bad())?;
            if JOINTS.iter().any(|j| j.motor_id == id) {
                Ok(id)
            } else {
                Err(bad())
            }
        };
        let inj = match kind.split_once(':') {
            Some(("silent", n)) => Self::Silent(id(n)?),
            Some(("hot", n)) => Self::Hot(id(n)?),
            None if kind == "vanish" => Self::Vanish,
            None if kind == "nan" => Self::Nan,
            None if kind == "short" => Self::Short,
            None if kind == "sigint" => Self::Interrupt,
            _ => return Err(bad()),
        };
        Ok((inj, at))
    }
}

/// The emulated time of a virtual bus, as the loop's and the safety layer's clock.
pub struct BusClock(pub SharedBus);

impl Clock for BusClock {
    fn now_s(&self) -> f64 {
        lock(&self.0).time_s()
    }
}

/// The simulated world of a dry run.
pub struct DryRunWorld {
    bus: SharedBus,
    scene: Scene,
    camera: SimCamera,
    tracker: Tracker,
    rng: EnvRng,
    mapping: RawMapping,
    episode: Episode,
    goal_points: Vec<[f64; 3]>,
    goal_visible: Vec<bool>,
    start_coms: Vec<Point3<f64>>,
    frames: u64,
    injections: Vec<(Injection, u64)>,
    blow_up: Option<String>,
}

impl DryRunWorld {
    /// The ruler's episode `seed`, its root placed at random, on a nominally calibrated arm,
    /// tracked at the keypoints of the ruler's own demonstration model: the world the tests
    /// and `perf` drive.
    pub fn nominal_ruler(seed: u64) -> Result<Self, DeployError> {
        let model = origami_sim::perception::model_for(
            &EnvConfig::new(Task::Ruler),
            crate::tasks::DEMO_SEED,
        )?;
        Self::new(
            Task::Ruler,
            origami_sim::PlacementKind::Random,
            seed,
            &ArmCalibration::nominal(),
            model.keypoints.clone(),
            vec![],
        )
    }

    /// The episode of `task` drawn with `seed` (as `SimEnv::reset` draws it, default scene,
    /// the root placed as `placement`), tracked at `keypoints`, and six emulated servos
    /// configured like an arm calibrated with `calibration`, standing at the simulator's home
    /// pose.
    pub fn new(
        task: Task,
        placement: origami_sim::PlacementKind,
        seed: u64,
        calibration: &ArmCalibration,
        keypoints: Vec<Keypoint>,
        injections: Vec<(Injection, u64)>,
    ) -> Result<Self, DeployError> {
        let mut cfg = EnvConfig::new(task);
        cfg.placement = origami_sim::env::Placement::of_kind(task, placement);
        let object = task.object();
        let mut rng = env_rng(seed);
        let home = home_q();
        let zeros = vec![0.0; object.dof()];
        let probe = Scene::new(&object, &cfg.scene, &Isometry3::identity(), &zeros, &home)?;
        let local_coms: Vec<Point3<f64>> = (0..object.links.len())
            .map(|l| probe.object_link_local_com(l))
            .collect();
        drop(probe);
        let episode = task::sample_episode(task, &object, &local_coms, &cfg.placement, &mut rng)?;
        let mut scene = Scene::new(
            &object,
            &cfg.scene,
            &episode.root_pose,
            &episode.goal_q,
            &home,
        )?;
        let camera = SimCamera::of_scene(&scene)?;
        let mut tracker = Tracker::new(keypoints, TrackerConfig::default())?;
        // The simulator's goal view: the goal configuration with the arm parked out of view
        // (at home it can hide a whole link, whose goal joint deploy then refuses).
        let goal_scene = origami_sim::perception::goal_view(&scene, &episode)?;
        tracker.observe(&goal_scene, &camera, &mut rng)?;
        drop(goal_scene);
        let goal_points = tracker.points().to_vec();
        let goal_visible = tracker.visible().to_vec();
        tracker.reset();
        scene.set_object_state(&episode.root_pose, &episode.start_q)?;

        let mapping = RawMapping::new(calibration)?;
        let ids: Vec<u8> = JOINTS.iter().map(|j| j.motor_id).collect();
        let mut vb = VirtualBus::new(&ids)?;
        let mut raw = [0u16; NUM_JOINTS];
        mapping.raw_from_q(&home, &mut raw)?;
        for (k, j) in JOINTS.iter().enumerate() {
            let m = &calibration.motors[k];
            let s = vb.servo_mut(j.motor_id).expect("servo just added");
            // The arm as its calibration left it: offsets and limits in EEPROM, at home.
            s.set(&reg::HOMING_OFFSET, m.homing_offset);
            s.set(&reg::MIN_POSITION_LIMIT, i32::from(m.range_min));
            s.set(&reg::MAX_POSITION_LIMIT, i32::from(m.range_max));
            s.place_encoder(f64::from(raw[k]) + f64::from(m.homing_offset));
        }
        let bus: SharedBus = std::sync::Arc::new(std::sync::Mutex::new(vb));
        let mut world = Self {
            bus,
            scene,
            camera,
            tracker,
            rng,
            mapping,
            start_coms: Vec::new(),
            episode,
            goal_points,
            goal_visible,
            frames: 0,
            injections,
            blow_up: None,
        };
        let q = world.arm_q()?;
        world.scene.set_arm_q(&q)?;
        world.start_coms = world.scene.object_link_coms();
        Ok(world)
    }

    /// The virtual bus (for a memory transport and test scripts).
    pub fn bus(&self) -> SharedBus {
        self.bus.clone()
    }

    /// The goal view the episode's goal configuration gives the camera (camera frame).
    pub fn goal_view(&self) -> (&[[f64; 3]], &[bool]) {
        (&self.goal_points, &self.goal_visible)
    }

    /// The simulated camera's pose in the arm's base frame (the world): the dry run's exact
    /// hand-eye calibration.
    pub fn base_from_camera(&self) -> Isometry3<f64> {
        *self.camera.world_from_camera()
    }

    /// The episode (start, goal).
    pub fn episode(&self) -> &Episode {
        &self.episode
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The arm's joint angles now: the emulated servos' positions through the calibration.
    fn arm_q(&self) -> Result<[f64; NUM_JOINTS], DeployError> {
        let bus = lock(&self.bus);
        let raw: [i32; NUM_JOINTS] = std::array::from_fn(|k| {
            bus.servo(JOINTS[k].motor_id)
                .map_or(0, |s| s.get(&reg::PRESENT_POSITION))
        });
        let mut q = [0.0; NUM_JOINTS];
        self.mapping.q_from_raw(&raw, &mut q)?;
        Ok(q)
    }

    fn inject(&mut self, inj: &Injection) {
        let mut bus = lock(&self.bus);
        match inj {
            Injection::Silent(id) => {
                bus.faults.silent.insert(*id);
            }
            Injection::Vanish => bus.faults.vanished = true,
            Injection::Hot(id) => {
                if let Some(s) = bus.servo_mut(*id) {
                    s.set_temperature_c(80.0);
                }
            }
            Injection::Interrupt => origami_hw::signal::request_stop(),
            Injection::Nan | Injection::Short => {}
        }
    }

    /// The end-of-run facts: torque state of the servos, object start, goal and now.
    pub fn report(&self) -> serde_json::Value {
        let bus = lock(&self.bus);
        let torque: Vec<bool> = JOINTS
            .iter()
            .map(|j| {
                bus.servo(j.motor_id)
                    .is_some_and(|s| s.get(&reg::TORQUE_ENABLE) == 1)
            })
            .collect();
        drop(bus);
        let mut v = self.annotate().unwrap_or_default();
        v["event"] = json!("dry_run_end");
        v["torque_enable"] = json!(torque);
        v["start_q"] = json!(self.episode.start_q);
        v["goal_q"] = json!(self.episode.goal_q);
        v["blow_up"] = json!(self.blow_up);
        v
    }

    fn step_world(&mut self) -> Result<(), String> {
        lock(&self.bus).advance(CONTROL_DT_S);
        let q = self.arm_q().map_err(|e| e.msg)?;
        if let Some(b) = self.scene.step(&q).map_err(|e| e.to_string())? {
            self.blow_up = Some(b.name().to_owned());
            return Err(format!("dry run: the simulation blew up ({})", b.name()));
        }
        Ok(())
    }
}

impl KeypointFeed for DryRunWorld {
    fn next(&mut self, _wait: Duration) -> Result<FeedItem, String> {
        let due: Vec<Injection> = self
            .injections
            .iter()
            .filter(|(_, at)| *at == self.frames)
            .map(|(i, _)| i.clone())
            .collect();
        for inj in &due {
            self.inject(inj);
        }
        if self.frames > 0 {
            self.step_world()?;
        }
        self.tracker
            .observe(&self.scene, &self.camera, &mut self.rng)
            .map_err(|e| e.to_string())?;
        let t = self.scene.time_s();
        let (pts, vis) = (self.tracker.points(), self.tracker.visible());
        let mut text = format_frame(t, pts, vis);
        if due.contains(&Injection::Short) {
            text = format_frame(t, &pts[..pts.len() - 1], &vis[..vis.len() - 1]);
        }
        if due.contains(&Injection::Nan) {
            let rest = format_frame(t, &pts[1..], &vis[1..]);
            text = rest.replacen("\"points\":[", "\"points\":[[NaN,0.0,0.5],", 1);
        }
        self.frames += 1;
        Ok(FeedItem::Line { text, dropped: 0 })
    }

    fn annotate(&self) -> Option<serde_json::Value> {
        let coms = self.scene.object_link_coms();
        let err = coms
            .iter()
            .zip(&self.episode.goal_link_coms)
            .map(|(c, g)| (c - g).norm())
            .fold(0.0, f64::max);
        let moved = coms
            .iter()
            .zip(&self.start_coms)
            .map(|(c, s)| (c - s).norm())
            .fold(0.0, f64::max);
        Some(json!({
            "time_s": self.scene.time_s(),
            "true_q": self.scene.object_configuration(),
            "max_link_error_m": err,
            "max_link_moved_m": moved,
            "tool_m": self.scene.tool_pose().translation.vector.as_slice(),
        }))
    }
}
