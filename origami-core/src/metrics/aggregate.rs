//! Aggregation of per-seed [`Scores`] into the demo's Table I, with the paper's values beside.

use super::score::{Scores, TypeSummary};
use serde::{Deserialize, Serialize};
use std::fmt::{self, Write as _};

/// Mean and spread of one metric over the seeds that produced it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricStat {
    /// Row name, as in Table I (with the joint type where the units differ).
    pub metric: String,
    /// Unit of mean and sd ("" for the ARI).
    pub unit: String,
    /// Seeds that produced a value (a seed whose model missed every joint of a type has none).
    pub n: usize,
    /// Mean over those seeds.
    pub mean: f64,
    /// Sample standard deviation (n - 1 in the denominator); None for fewer than two seeds.
    pub sd: Option<f64>,
    /// The paper's value on the folding ruler (Table I), where it reports one.
    pub paper_ruler: Option<f64>,
    /// The paper's value on Knife 101057 (Table I), where it reports one.
    pub paper_knife: Option<f64>,
}

/// Table I over a set of seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    /// The truth kind shared by the seeds ("mixed" when they differ).
    pub kind: String,
    /// Number of seeds (scored models).
    pub seeds: usize,
    /// Seeds whose model found the true number of links.
    pub links_right: usize,
    /// Seeds whose model found the true topology.
    pub topology_right: usize,
    /// One row per metric that at least one seed produced.
    pub metrics: Vec<MetricStat>,
}

type Extract = fn(&Scores) -> Option<f64>;

fn rev(s: &Scores) -> Option<&TypeSummary> {
    s.revolute.as_ref()
}

fn pri(s: &Scores) -> Option<&TypeSummary> {
    s.prismatic.as_ref()
}

/// One row of the table: name, unit, the value of one seed, and the paper's ruler and knife
/// values with the number of decimals the paper prints them with.
struct Row {
    metric: &'static str,
    unit: &'static str,
    get: Extract,
    paper: (Option<f64>, Option<f64>),
    decimals: usize,
}

const fn row(
    metric: &'static str,
    unit: &'static str,
    get: Extract,
    paper: (Option<f64>, Option<f64>),
    decimals: usize,
) -> Row {
    Row {
        metric,
        unit,
        get,
        paper,
        decimals,
    }
}

/// Revolute rows are in degrees and prismatic rows in millimetres, so a kind with both types
/// gets both rows.
const ROWS: &[Row] = &[
    row(
        "Segmentation ARI",
        "",
        |s| Some(s.ari),
        (Some(0.874), Some(0.792)),
        3,
    ),
    row(
        "Axis direction error (rev.)",
        "deg",
        |s| rev(s)?.axis_dir_err_deg,
        (Some(1.71), None),
        2,
    ),
    row(
        "Axis direction error (pris.)",
        "deg",
        |s| pri(s)?.axis_dir_err_deg,
        (None, Some(0.63)),
        2,
    ),
    row(
        "Axis position error (rev.)",
        "mm",
        |s| rev(s)?.axis_pos_err_mm,
        (Some(0.62), None),
        2,
    ),
    row(
        "Joint type accuracy",
        "%",
        |s| s.type_accuracy.map(|a| 100.0 * a),
        (Some(100.0), Some(100.0)),
        0,
    ),
    row(
        "Range error (rev.)",
        "deg",
        |s| rev(s)?.range_err,
        (Some(3.9), None),
        1,
    ),
    row(
        "Range error (pris.)",
        "mm",
        |s| pri(s)?.range_err,
        (None, Some(4.2)),
        1,
    ),
    row(
        "Displacement RMSE (rev.)",
        "deg",
        |s| rev(s)?.disp_rmse,
        (Some(4.20), None),
        2,
    ),
    row(
        "Displacement RMSE (pris.)",
        "mm",
        |s| pri(s)?.disp_rmse,
        (None, Some(3.7)),
        1,
    ),
    row(
        "Max |bias| over q* (rev.)",
        "deg",
        |s| rev(s)?.max_abs_bias,
        (None, None),
        0,
    ),
    row(
        "Max |bias| over q* (pris.)",
        "mm",
        |s| pri(s)?.max_abs_bias,
        (None, None),
        0,
    ),
    row(
        "Abs. error after offset (rev.)",
        "deg",
        |s| rev(s)?.abs_rms,
        (None, None),
        0,
    ),
    row(
        "Abs. error after offset (pris.)",
        "mm",
        |s| pri(s)?.abs_rms,
        (None, None),
        0,
    ),
];

/// Mean and sample standard deviation (divided by n - 1) of `values`: the spread over seeds
/// that the tables give. The deviation is `None` below two values (nothing to estimate it
/// from); the mean of no values is NaN.
pub fn mean_sd(values: &[f64]) -> (f64, Option<f64>) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.len() > 1)
        .then(|| (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    (mean, sd)
}

/// Mean and standard deviation of every metric over the seeds, plus the counts of seeds with
/// the links and the topology right.
pub fn aggregate(scores: &[Scores]) -> Aggregate {
    let kind = match scores.first() {
        Some(f) if scores.iter().all(|s| s.kind == f.kind) => f.kind.clone(),
        Some(_) => "mixed".into(),
        None => String::new(),
    };
    let metrics = ROWS
        .iter()
        .filter_map(|r| {
            let values: Vec<f64> = scores.iter().filter_map(r.get).collect();
            if values.is_empty() {
                return None;
            }
            let (mean, sd) = mean_sd(&values);
            Some(MetricStat {
                metric: r.metric.into(),
                unit: r.unit.into(),
                n: values.len(),
                mean,
                sd,
                paper_ruler: r.paper.0,
                paper_knife: r.paper.1,
            })
        })
        .collect();
    Aggregate {
        kind,
        seeds: scores.len(),
        links_right: scores.iter().filter(|s| s.links_right).count(),
        topology_right: scores.iter().filter(|s| s.topology_right).count(),
        metrics,
    }
}

impl Aggregate {
    /// The plain-text table: metric, unit, mean, sd, seeds, and the paper's ruler and knife
    /// values for reference ("-" where there is none).
    pub fn table(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        // The paper's values with the digits it prints (4.20 degrees, but 4.2 mm).
        let paper = |v: Option<f64>, metric: &str| {
            let d = ROWS
                .iter()
                .find(|r| r.metric == metric)
                .map_or(3, |r| r.decimals);
            v.map_or("-".to_string(), |v| format!("{v:.d$}"))
        };
        let mut out = format!(
            "Structure discovery accuracy: {} ({} seeds)\n",
            self.kind, self.seeds
        );
        let _ = writeln!(
            out,
            "{:<32} {:>4} {:>10} {:>10} {:>5} {:>12} {:>12}",
            "metric", "unit", "mean", "sd", "n", "paper ruler", "paper knife"
        );
        for m in &self.metrics {
            let _ = writeln!(
                out,
                "{:<32} {:>4} {:>10.3} {:>10} {:>5} {:>12} {:>12}",
                m.metric,
                m.unit,
                m.mean,
                opt(m.sd),
                m.n,
                paper(m.paper_ruler, &m.metric),
                paper(m.paper_knife, &m.metric)
            );
        }
        let _ = writeln!(
            out,
            "links right: {}/{} seeds; topology right: {}/{} seeds",
            self.links_right, self.seeds, self.topology_right, self.seeds
        );
        out
    }
}

impl fmt::Display for Aggregate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.table())
    }
}
