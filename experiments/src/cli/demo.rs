//! `origami demo`: generate synthetic demonstrations, discover, estimate the test set and score
//! against the truth (the paper's Table I), mean and spread over seeds; optionally sweep a
//! tracker fault's rate to show where each stage breaks.

use super::Noise;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use origami_core::estimator::{DiscoveryConfig, OnlineEstimator, discover};
use origami_core::metrics::{Aggregate, ScoreConfig, Scores, aggregate, score};
use origami_core::synth::{FaultConfig, GenerateConfig, MechanismKind, generate};
use origami_core::{OrigamiError, fsutil};
use serde_json::json;
use std::path::PathBuf;

/// Tracker faults the demo can sweep.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
pub enum Fault {
    /// A share of tracks jumps to a nearby point of another link.
    Swap,
    /// A share of tracks slides across its link's surface (0.5 mm per frame).
    Drift,
    /// A share of tracks is lost for 30-60% of the demonstration.
    Occlusion,
}

/// Options of `origami demo`.
#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Mechanism kinds, comma-separated, or `all`.
    #[arg(long, default_value = "ruler")]
    pub kind: String,
    /// Number of seeds (0..seeds).
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// Number of keypoints.
    #[arg(long, default_value_t = 256)]
    pub n: usize,
    /// Number of demo frames.
    #[arg(long, default_value_t = 250)]
    pub t: usize,
    /// Noise preset.
    #[arg(long, value_enum, default_value_t = Noise::Default)]
    pub noise: Noise,
    /// Use the paper's literal estimator rules.
    #[arg(long)]
    pub paper_rules: bool,
    /// Sweep the rate of this tracker fault.
    #[arg(long, value_enum)]
    pub fault: Option<Fault>,
    /// Fault rates of the sweep (shares of tracks).
    #[arg(long, value_delimiter = ',', default_value = "0,0.05,0.1,0.2,0.3")]
    pub rates: Vec<f64>,
    /// Worker threads of discovery (0 = all cores; at most 1024).
    #[arg(long, default_value_t = 0, value_parser = super::parse_threads)]
    pub threads: usize,
    /// Also write every score as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn kinds(spec: &str) -> Result<Vec<MechanismKind>, OrigamiError> {
    if spec == "all" {
        return Ok(vec![
            MechanismKind::Ruler,
            MechanismKind::Knife,
            MechanismKind::Lamp,
            MechanismKind::Tree,
        ]);
    }
    spec.split(',')
        .map(|s| s.trim().parse::<MechanismKind>())
        .collect()
}

/// Scores one seed; a discovery that fails counts as a seed with nothing right.
pub fn run_seed(
    kind: MechanismKind,
    seed: u64,
    args: &DemoArgs,
    faults: FaultConfig,
) -> Result<Option<Scores>, OrigamiError> {
    let mut g = GenerateConfig::new(kind, seed);
    g.num_points = args.n;
    g.num_frames = args.t;
    g.noise = args.noise.level().config();
    g.faults = faults;
    let data = generate(&g)?;
    let mut cfg = if args.paper_rules {
        DiscoveryConfig::paper()
    } else {
        DiscoveryConfig::default()
    };
    cfg.threads = args.threads;
    cfg.seed = seed;
    let Ok(d) = discover(&data.demo, &cfg) else {
        return Ok(None);
    };
    let (q, valid) = if d.model.joints.is_empty() {
        (
            vec![Vec::new(); data.test.num_frames()],
            vec![Vec::new(); data.test.num_frames()],
        )
    } else {
        OnlineEstimator::new(&d.model)?.estimate_tracks(&data.test)?
    };
    score(
        &d.model,
        &data.truth,
        &q,
        &valid,
        &ScoreConfig {
            seed,
            ..ScoreConfig::default()
        },
    )
    .map(Some)
}

fn fault_config(fault: Fault, rate: f64) -> FaultConfig {
    match fault {
        Fault::Swap => FaultConfig {
            swap_fraction: rate,
            ..FaultConfig::default()
        },
        Fault::Drift => FaultConfig {
            drift_fraction: rate,
            drift_speed: 0.0005,
            ..FaultConfig::default()
        },
        Fault::Occlusion => FaultConfig {
            long_occlusion_fraction: rate,
            ..FaultConfig::default()
        },
    }
}

fn progress(len: u64) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} seeds, {elapsed}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// Runs the demo and prints its tables.
pub fn run(args: &DemoArgs) -> Result<(), OrigamiError> {
    let kinds = kinds(&args.kind)?;
    if args.seeds == 0 {
        return Err(OrigamiError::invalid("--seeds must be at least 1"));
    }
    // The scores are written after every seed has run: a path they cannot take fails first.
    if let Some(path) = &args.json {
        fsutil::check_output_file(path)?;
    }
    let rates: Vec<f64> = if args.fault.is_some() {
        args.rates.clone()
    } else {
        vec![0.0]
    };
    let mut all_json = Vec::new();
    let rules = if args.paper_rules {
        "paper rules"
    } else {
        "robust rules"
    };
    for kind in kinds {
        for &rate in &rates {
            let faults = args
                .fault
                .map(|f| fault_config(f, rate))
                .unwrap_or_default();
            faults.validate()?;
            let bar = progress(args.seeds);
            bar.set_prefix(format!("{kind}"));
            let mut scores = Vec::new();
            let mut failed = 0;
            for seed in 0..args.seeds {
                match run_seed(kind, seed, args, faults)? {
                    Some(s) => scores.push(s),
                    None => failed += 1,
                }
                bar.inc(1);
            }
            bar.finish_and_clear();
            let agg = aggregate(&scores);
            match args.fault {
                None => {
                    println!(
                        "== {kind}: {} seeds, N = {}, T = {}, {:?} noise, {rules}",
                        args.seeds, args.n, args.t, args.noise
                    );
                    print!("{}", agg.table());
                    if failed > 0 {
                        println!(
                            "discovery failed on {failed} of {} seeds (counted as wrong)",
                            args.seeds
                        );
                    }
                    print!("{}", consistency_table(&scores));
                    println!();
                }
                Some(f) => {
                    print_sweep_line(kind, f, rate, rate == rates[0], &agg, failed, args.seeds)
                }
            }
            all_json.push(json!({"kind": kind.to_string(), "fault": args.fault.map(|f| format!("{f:?}")), "rate": rate,
                "failed": failed, "aggregate": agg, "scores": scores}));
        }
    }
    if let Some(path) = &args.json {
        fsutil::write_json_atomic(path, &all_json)?;
    }
    Ok(())
}

fn stat(agg: &Aggregate, name: &str) -> String {
    agg.metrics
        .iter()
        .find(|m| m.metric.starts_with(name))
        .map(|m| format!("{:.3}", m.mean))
        .unwrap_or_else(|| "-".into())
}

fn print_sweep_line(
    kind: MechanismKind,
    fault: Fault,
    rate: f64,
    first: bool,
    agg: &Aggregate,
    failed: usize,
    seeds: u64,
) {
    if first {
        println!(
            "== {kind}, {fault:?} sweep: rate | ARI | links right | topology right | axis dir rev (deg) | disp RMSE rev (deg) | disp RMSE pri (mm) | failed"
        );
    }
    println!(
        "{rate:>5.2} | {} | {}/{seeds} | {}/{seeds} | {} | {} | {} | {failed}",
        stat(agg, "Segmentation ARI"),
        agg.links_right,
        agg.topology_right,
        stat(agg, "Axis direction error (rev"),
        stat(agg, "Displacement RMSE (rev"),
        stat(agg, "Displacement RMSE (pri"),
    );
}

/// The §III-F check: absolute bias of q-hat over each joint's range against the error of the
/// displacement, binned by |Δq*|, averaged over seeds and joints of each type.
fn consistency_table(scores: &[Scores]) -> String {
    let mut out = String::from("consistency (Eq. 11): bias of q-hat vs error of Δq-hat\n");
    for (label, unit, scale) in [("revolute", "deg", 1.0), ("prismatic", "mm", 1.0)] {
        let qs: Vec<_> = scores
            .iter()
            .flat_map(|s| s.joints.iter())
            .filter(|j| j.joint_type.name() == label)
            .filter_map(|j| j.q.as_ref())
            .collect();
        if qs.is_empty() {
            continue;
        }
        let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let max_bias = mean(qs.iter().map(|q| q.max_abs_bias * scale).collect());
        let abs_rms = mean(qs.iter().map(|q| q.abs_rms * scale).collect());
        let nb = qs.iter().map(|q| q.disp_error.len()).min().unwrap_or(0);
        let bins: Vec<String> = (0..nb)
            .map(|b| {
                let hi = mean(qs.iter().map(|q| q.disp_error[b].hi).collect());
                let e = mean(qs.iter().map(|q| q.disp_error[b].mean_abs_err).collect());
                format!("|Δq*| <= {hi:.1}: {e:.3}")
            })
            .collect();
        out.push_str(&format!(
            "  {label}: max |bias| {max_bias:.3} {unit}, RMS after offset {abs_rms:.3} {unit}; mean |Δq-hat - Δq*| by bin ({unit}): {}\n",
            bins.join(", ")
        ));
    }
    out
}
