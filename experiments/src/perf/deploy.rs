//! The deploy loop's figure: policy steps per second of a dry run (`deploy_steps_per_s`): the
//! loop that drives the arm (stream parse, telemetry and goals through the bus code on the
//! in-memory emulator, observation, a 3 x 256 SAC actor, IK, safety) plus the simulated world
//! it is closed through (servos, physics, camera, tracker), on the ruler, one thread.

use super::{PerfOptions, Report, Section};
use crate::deploy::control::{Controller, Goal, LoopConfig, ObjectParts, SacPolicy, run_loop};
use crate::deploy::dry_run::{BusClock, DryRunWorld};
use crate::deploy::log::StepLog;
use crate::deploy::task_interface;
use origami_core::arm::ArmCalibration;
use origami_core::env::BoxSpace;
use origami_hw::arm::So101Arm;
use origami_hw::emulator::MemoryTransport;
use origami_hw::safety::{SafeArm, SafetyConfig};
use origami_hw::{Bus, BusConfig};
use origami_sim::perception::model_for;
use origami_sim::{EnvConfig, Task};
use rand::SeedableRng;
use serde_json::json;
use std::time::Instant;

/// Dry-run throughput of `deploy`.
pub struct DeployDryRun;

fn steps_per_s(steps: u64) -> Result<f64, String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let m = model_for(&EnvConfig::new(Task::Ruler), crate::tasks::DEMO_SEED).map_err(|x| e(&x))?;
    let cal = ArmCalibration::nominal();
    let mut world = DryRunWorld::nominal_ruler(0).map_err(|x| e(&x))?;
    let (gp, gv) = world.goal_view();
    let (gp, gv) = (gp.to_vec(), gv.to_vec());
    let iface = task_interface(Task::Ruler);
    let cfg = origami_rl::SacConfig::default();
    let space = BoxSpace::cube(3, -1.0, 1.0).map_err(|x| e(&x))?;
    let device = cfg.backend.device().map_err(|x| e(&x))?;
    let obs_dim = origami_core::env::so101::ARM_OBS_LEN + m.model.joints.len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let sac = origami_rl::Sac::new(&cfg, obs_dim, &space, &device, &mut rng).map_err(|x| e(&x))?;
    let mut ctl = Controller::new(
        &m.model,
        Goal::View {
            points: &gp,
            visible: &gv,
            source: "the simulated goal view",
        },
        ObjectParts::default(),
        &iface,
        Box::new(SacPolicy(sac)),
    )
    .map_err(|x| e(&x))?;
    let mut transport = MemoryTransport::new(world.bus());
    transport.step_s = 0.0;
    let mut arm =
        So101Arm::connect(Bus::new(transport, BusConfig::default()), cal).map_err(|x| e(&x))?;
    arm.configure().map_err(|x| e(&x))?;
    let mut safe = SafeArm::start(
        arm,
        SafetyConfig::default(),
        Box::new(BusClock(world.bus())),
    )
    .map_err(|x| e(&x))?;
    let loop_cfg = LoopConfig {
        steps: Some(steps),
        pace: false,
        ..LoopConfig::default()
    };
    let clock = BusClock(world.bus());
    let t0 = Instant::now();
    let out = run_loop(
        &mut safe,
        &mut world,
        &mut ctl,
        &mut StepLog::discard(),
        &loop_cfg,
        &clock,
    )
    .map_err(|x| e(&x))?;
    Ok(out.steps as f64 / t0.elapsed().as_secs_f64())
}

impl Section for DeployDryRun {
    fn name(&self) -> &'static str {
        "deploy"
    }

    fn run(&self, opts: &PerfOptions, report: &mut Report) -> Result<(), String> {
        let rate = steps_per_s(if opts.quick { 50 } else { 1000 })?;
        report.set("deploy_steps_per_s", json!(rate));
        report.row(
            "deploy",
            "deploy dry run (ruler, 3 x 256 SAC actor, simulated world), 1 thread".to_owned(),
            format!("{rate:.0} steps/s"),
        );
        Ok(())
    }
}
