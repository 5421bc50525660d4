//! origami-core figures: discovery time (N = 256 and 1024, T = 250, one thread and all cores,
//! with the time of each stage) and the online estimate of one frame.

use super::{PerfOptions, Report, Section, median};
use origami_core::estimator::{DiscoveryConfig, OnlineEstimator, StageTimings, discover};
use origami_core::synth::{GenerateConfig, MechanismKind, generate};
use serde_json::json;
use std::time::Instant;

/// Discovery and online-estimation timings.
pub struct CoreEstimator;

fn discovery_ms(n: usize, threads: usize, reps: usize) -> Result<(f64, StageTimings), String> {
    let mut cfg = GenerateConfig::new(MechanismKind::Ruler, 7);
    cfg.num_points = n;
    let data = generate(&cfg).map_err(|e| e.to_string())?;
    let dcfg = DiscoveryConfig {
        threads,
        ..DiscoveryConfig::default()
    };
    let mut times = Vec::with_capacity(reps);
    let mut stages = StageTimings::default();
    for _ in 0..reps {
        let t0 = Instant::now();
        let d = discover(&data.demo, &dcfg).map_err(|e| e.to_string())?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        stages = d.timings;
    }
    Ok((median(&mut times), stages))
}

/// Median microseconds of one online estimate: over 100 different test frames per rep
/// (`moving`: every link moved since the frame before), and of one frame repeated
/// (`unchanged`: the estimator reuses the poses of links whose keypoints did not change, as
/// in a simulator where the object rests).
fn online_us(reps: usize) -> Result<(f64, f64), String> {
    let data =
        generate(&GenerateConfig::new(MechanismKind::Ruler, 7)).map_err(|e| e.to_string())?;
    let model = discover(&data.demo, &DiscoveryConfig::default())
        .map_err(|e| e.to_string())?
        .model;
    let mut est = OnlineEstimator::new(&model).map_err(|e| e.to_string())?;
    let j = est.num_joints();
    let (mut q, mut v) = (vec![0.0; j], vec![false; j]);
    let frames = data.test.num_frames();
    let (mut moving, mut unchanged) = (Vec::with_capacity(reps), Vec::with_capacity(reps));
    let mut time = |frame_of: &dyn Fn(usize) -> usize, out: &mut Vec<f64>| {
        let t0 = Instant::now();
        for i in 0..100 {
            let t = frame_of(i) % frames;
            let (p, vis) = (data.test.frame_points(t), data.test.frame_visible(t));
            est.estimate(std::hint::black_box(p), vis, &mut q, &mut v)
                .map_err(|e| e.to_string())?;
        }
        out.push(t0.elapsed().as_secs_f64() * 1e6 / 100.0);
        Ok::<(), String>(())
    };
    for r in 0..reps {
        time(&|i| r * 100 + i, &mut moving)?;
        time(&|_| r, &mut unchanged)?;
    }
    Ok((median(&mut moving), median(&mut unchanged)))
}

impl Section for CoreEstimator {
    fn name(&self) -> &'static str {
        "core"
    }

    fn run(&self, opts: &PerfOptions, report: &mut Report) -> Result<(), String> {
        let reps = if opts.quick { 1 } else { 5 };
        let mut one = serde_json::Map::new();
        let mut all = serde_json::Map::new();
        let mut stages = serde_json::Map::new();
        for n in [256usize, 1024] {
            let r = if n > 256 { reps.min(3) } else { reps };
            let (t1, st) = discovery_ms(n, 1, r)?;
            let (ta, _) = discovery_ms(n, 0, r)?;
            one.insert(n.to_string(), json!(t1));
            all.insert(n.to_string(), json!(ta));
            stages.insert(n.to_string(), json!(st));
            report.row(
                "core",
                format!("discovery N={n}, 1 thread"),
                format!("{t1:.1} ms"),
            );
            report.row(
                "core",
                format!("discovery N={n}, all cores"),
                format!("{ta:.1} ms ({:.2}x)", t1 / ta),
            );
            report.row(
                "core",
                format!("  stages N={n} (ms)"),
                format!(
                    "smooth {:.1}, affinity {:.1}, segment {:.1}, motion {:.1}, joints {:.1}, ranges {:.1}",
                    st.smooth_ms, st.affinity_ms, st.segment_ms, st.motion_ms, st.joints_ms, st.ranges_ms
                ),
            );
        }
        report.set("discovery_ms", one.into());
        report.set("discovery_ms_all", all.into());
        report.set("discovery_stages_ms", stages.into());
        let (us, still_us) = online_us(if opts.quick { 50 } else { 500 })?;
        report.set("online_us", json!(us));
        report.set("online_us_unchanged", json!(still_us));
        report.row(
            "core",
            "online estimate, N=256, 3 links",
            format!("{us:.2} us (a frame whose links all rest: {still_us:.2} us)"),
        );
        Ok(())
    }
}
