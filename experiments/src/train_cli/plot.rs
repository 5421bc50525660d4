//! Learning curves from run directories (`plot_curves`): success rate and return of the
//! deterministic evaluations against environment steps, mean and one standard deviation over
//! the seeds of each group (task and observation mode), as the paper's Fig. 3.

use origami_core::error::{OrigamiError, Result};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One group's curve, at the evaluation steps every run of the group has.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// `task obs` from the runs' `run.json`, or the folder name.
    pub label: String,
    /// Runs (seeds) in the group.
    pub runs: usize,
    /// Environment steps.
    pub steps: Vec<u64>,
    /// Mean and standard deviation over runs of the success rate, per step.
    pub success: Vec<(f64, f64)>,
    /// Mean and standard deviation over runs of the mean return, per step.
    pub ret: Vec<(f64, f64)>,
}

/// One run's evaluations: step -> (success rate, mean return).
type EvalRows = BTreeMap<u64, (f64, f64)>;

/// Evaluation rows of one run; a final evaluation replaces a periodic one at the same step.
fn read_eval(dir: &Path) -> Result<EvalRows> {
    let path = dir.join("eval.csv");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| OrigamiError::bad_file(&path, None, format!("cannot read: {e}")))?;
    let mut rows = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |k: usize| -> Result<f64> {
            f.get(k)
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    OrigamiError::bad_file(&path, Some(&format!("line {}", i + 1)), "not a number")
                })
        };
        let step = parse(0)? as u64;
        rows.insert(step, (parse(2)?, parse(3)?));
    }
    if rows.is_empty() {
        return Err(OrigamiError::bad_file(
            &path,
            None,
            "no evaluation rows yet",
        ));
    }
    Ok(rows)
}

fn label(dir: &Path) -> String {
    let from_json = origami_core::fsutil::read_json::<serde_json::Value>(&dir.join("run.json"))
        .ok()
        .and_then(|v| {
            let extra = v.get("extra")?;
            let part = |k: &str| extra.get(k).and_then(|x| x.as_str()).map(str::to_owned);
            match (part("task"), part("obs")) {
                (Some(t), Some(o)) => Some(format!("{t} {o}")),
                (t, o) => t.or(o),
            }
        });
    from_json.unwrap_or_else(|| {
        dir.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into())
    })
}

/// Groups the runs by label and averages each group at the steps all its runs have.
pub fn load_curves(run_dirs: &[PathBuf]) -> Result<Vec<Curve>> {
    if run_dirs.is_empty() {
        return Err(OrigamiError::invalid(
            "plot_curves: no run directories given",
        ));
    }
    let mut groups: BTreeMap<String, Vec<EvalRows>> = BTreeMap::new();
    for d in run_dirs {
        groups.entry(label(d)).or_default().push(read_eval(d)?);
    }
    groups
        .into_iter()
        .map(|(label, runs)| {
            let steps: Vec<u64> = runs[0]
                .keys()
                .copied()
                .filter(|s| runs.iter().all(|r| r.contains_key(s)))
                .collect();
            if steps.is_empty() {
                return Err(OrigamiError::invalid(format!(
                    "plot_curves: the runs of {label:?} share no evaluation step"
                )));
            }
            let stat = |pick: fn(&(f64, f64)) -> f64| {
                steps
                    .iter()
                    .map(|s| {
                        origami_rl::evaluate::mean_std(
                            &runs.iter().map(|r| pick(&r[s])).collect::<Vec<_>>(),
                        )
                    })
                    .collect()
            };
            Ok(Curve {
                runs: runs.len(),
                success: stat(|v| v.0),
                ret: stat(|v| v.1),
                steps,
                label,
            })
        })
        .collect()
}

fn plot_err(e: impl std::fmt::Display) -> OrigamiError {
    OrigamiError::Numerical(format!("plot_curves: drawing failed: {e}"))
}

/// Draws the curves side by side (success rate, return) into a PNG of `size` pixels, written
/// atomically.
pub fn plot(curves: &[Curve], out: &Path, size: (u32, u32)) -> Result<()> {
    // The repository's own font (plotters' `ttf` feature would need fontconfig).
    crate::figures::ensure_font();
    let name = out
        .file_name()
        .ok_or_else(|| OrigamiError::invalid(format!("{} is not a file path", out.display())))?;
    let tmp = out.with_file_name(format!(".{}.tmp.png", name.to_string_lossy()));
    let result = draw(curves, &tmp, size)
        .and_then(|_| std::fs::rename(&tmp, out).map_err(|e| OrigamiError::io(out, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn draw(curves: &[Curve], path: &Path, size: (u32, u32)) -> Result<()> {
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let panels = root.split_evenly((1, 2));
    let max_step = curves
        .iter()
        .flat_map(|c| c.steps.last().copied())
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let ret_range = curves
        .iter()
        .flat_map(|c| c.ret.iter().flat_map(|(m, s)| [m - s, m + s]))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    let pad = ((ret_range.1 - ret_range.0) * 0.05).max(1e-3);
    let specs = [
        ("success rate", (0.0, 1.0), true),
        ("return", (ret_range.0 - pad, ret_range.1 + pad), false),
    ];
    for (panel, (title, (y0, y1), is_success)) in panels.iter().zip(specs) {
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..max_step, y0..y1)
            .map_err(plot_err)?;
        // Steps in thousands (or millions): plain floats ("10000.0") overlap at this width.
        let step_label = |x: &f64| {
            if max_step >= 2e6 {
                format!("{:.1}M", x / 1e6)
            } else {
                format!("{:.0}k", x / 1e3)
            }
        };
        chart
            .configure_mesh()
            .x_labels(6)
            .x_label_formatter(&step_label)
            .x_desc("environment steps")
            .y_desc(title)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(plot_err)?;
        for (i, c) in curves.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let stats = if is_success { &c.success } else { &c.ret };
            let xs: Vec<f64> = c.steps.iter().map(|&s| s as f64).collect();
            let mut band: Vec<(f64, f64)> = xs
                .iter()
                .zip(stats)
                .map(|(&x, (m, s))| (x, m + s))
                .collect();
            band.extend(xs.iter().zip(stats).rev().map(|(&x, (m, s))| (x, m - s)));
            chart
                .draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled())))
                .map_err(plot_err)?;
            chart
                .draw_series(LineSeries::new(
                    xs.iter().zip(stats).map(|(&x, (m, _))| (x, *m)),
                    color.stroke_width(2),
                ))
                .map_err(plot_err)?
                .label(format!(
                    "{} ({} seed{})",
                    c.label,
                    c.runs,
                    if c.runs == 1 { "" } else { "s" }
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(plot_err)?;
    }
    root.present().map_err(plot_err)
}
