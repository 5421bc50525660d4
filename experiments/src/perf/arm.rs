//! SO-101 arm figures: the median time of one warm IK step (`ik_us`).

use super::{PerfOptions, Report, Section, median};
use nalgebra::Vector3;
use origami_core::arm::{IkConfig, IkSolver, NUM_JOINTS, So101};
use serde_json::json;
use std::time::Instant;

/// Differential-IK timings.
pub struct ArmIk;

/// Median microseconds of one warm IK step (default config: 3 clarabel solves), 1 cm commands
/// alternating direction so that the arm stays in the same region.
fn ik_us(reps: usize) -> Result<(f64, usize), String> {
    let cfg = IkConfig::default();
    let mut ik = IkSolver::new(So101::new(), cfg).map_err(|e| e.to_string())?;
    let mut q = [0.0, 0.3, -0.4, 0.2, 0.1, 0.0];
    let mut next = [0.0; NUM_JOINTS];
    let d = Vector3::new(0.006, 0.005, -0.006);
    let mut times = Vec::with_capacity(reps);
    for r in 0..reps + 20 {
        let dk = if r % 2 == 0 { d } else { -d };
        let t0 = Instant::now();
        ik.step(std::hint::black_box(&q), &dk, &mut next)
            .map_err(|e| e.to_string())?;
        let dt = t0.elapsed().as_secs_f64() * 1e6;
        // The first steps warm caches and the solver; they are not "warm".
        if r >= 20 {
            times.push(dt);
        }
        q = next;
    }
    Ok((median(&mut times), cfg.iterations))
}

impl Section for ArmIk {
    fn name(&self) -> &'static str {
        "arm"
    }

    fn run(&self, opts: &PerfOptions, report: &mut Report) -> Result<(), String> {
        let (us, solves) = ik_us(if opts.quick { 50 } else { 2000 })?;
        report.set("ik_us", json!(us));
        report.row(
            "arm",
            format!("SO-101 IK step ({solves} QP solves)"),
            format!("{us:.1} us"),
        );
        Ok(())
    }
}
