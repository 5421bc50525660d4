//! Learning curves from run directories (`plot_curves`): success rate and return of the
//! periodic deterministic evaluations against environment steps, mean and one sample standard
//! deviation over the seeds of each group (task and observation mode, and any setting the runs
//! given do not share, so that an ablation's arms are curves of their own), as the paper's
//! Fig. 3.

use origami_core::error::{OrigamiError, Result};
use origami_core::metrics::mean_sd;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One group's curve, at the evaluation steps every run of the group has.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// `task obs` from the runs' `run.json` (or the folder name), then `key=value` for each
    /// setting of `config.toml` or `run.json`'s `extra` on which the runs given differ.
    pub label: String,
    /// Runs (seeds) in the group.
    pub runs: usize,
    /// Environment steps.
    pub steps: Vec<u64>,
    /// Mean and sample standard deviation over runs of the success rate, per step (see
    /// [`mean_sample_sd`]).
    pub success: Vec<(f64, f64)>,
    /// Mean and sample standard deviation over runs of the mean return, per step.
    pub ret: Vec<(f64, f64)>,
}

/// One run's evaluations: step -> (success rate, mean return).
type EvalRows = BTreeMap<u64, (f64, f64)>;

/// `eval.csv`'s column that tells a run's final evaluation (1) from a periodic one (0).
const FINAL_COLUMN: usize = 5;

/// The periodic evaluation rows of one run. Its final evaluation (`final` = 1: more episodes,
/// another seed) is left out: at the run's last step it would stand in for the periodic one
/// and change the protocol of the curve's last point.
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
        let is_final = match f.get(FINAL_COLUMN).map(|s| s.trim()) {
            Some("0") => false,
            Some("1") => true,
            _ => {
                return Err(OrigamiError::bad_file(
                    &path,
                    Some(&format!("line {}", i + 1)),
                    "the final column is not 0 or 1",
                ));
            }
        };
        let at = format!("line {}", i + 1);
        let step = f
            .first()
            .and_then(|s| s.trim().parse::<u64>().ok())
            .ok_or_else(|| {
                OrigamiError::bad_file(&path, Some(&at), "the step is not a whole number >= 0")
            })?;
        let success = parse(2)?;
        if !(0.0..=1.0).contains(&success) {
            return Err(OrigamiError::bad_file(
                &path,
                Some(&at),
                format!("success_rate {success} is not in [0, 1]"),
            ));
        }
        if !is_final && rows.insert(step, (success, parse(3)?)).is_some() {
            return Err(OrigamiError::bad_file(
                &path,
                Some(&at),
                format!("a second evaluation at step {step}"),
            ));
        }
    }
    if rows.is_empty() {
        return Err(OrigamiError::bad_file(
            &path,
            None,
            "no periodic evaluation rows yet",
        ));
    }
    Ok(rows)
}

/// The `extra` object of a run's `run.json` (None without the file, or without the key);
/// the label and the settings both come from it, so it is read once per run. A `run.json`
/// that exists but does not read as JSON is an error, not a run without settings.
fn run_extra(dir: &Path) -> Result<Option<serde_json::Map<String, serde_json::Value>>> {
    let path = dir.join("run.json");
    if !path.exists() {
        return Ok(None);
    }
    let run = origami_core::fsutil::read_json::<serde_json::Value>(&path)?;
    Ok(run.get("extra").and_then(|x| x.as_object()).cloned())
}

fn base_label(dir: &Path, extra: Option<&serde_json::Map<String, serde_json::Value>>) -> String {
    let from_json = extra.and_then(|extra| {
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

/// Settings that tell one seed of an arm from another, or only how far it ran: never a
/// group of their own.
const SEED_KEYS: [&str; 4] = ["seed", "total_steps", "task", "obs"];

/// A run's settings as text: its `config.toml` (the SAC config) and its `run.json` `extra`
/// (environment options), both optional; unreadable ones count as absent, as in the label.
fn settings(
    dir: &Path,
    extra: Option<&serde_json::Map<String, serde_json::Value>>,
) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    if let Some(table) = std::fs::read_to_string(dir.join("config.toml"))
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
    {
        for (k, v) in table {
            out.insert(k, v.to_string());
        }
    }
    if let Some(extra) = extra {
        for (k, v) in extra {
            let text = v.as_str().map_or_else(|| v.to_string(), str::to_owned);
            out.insert(k.clone(), text);
        }
    }
    for k in SEED_KEYS {
        out.remove(k);
    }
    out
}

/// Each run's label: its task and observation, then the settings on which the runs differ
/// (a setting a run lacks shows as `key=-`).
fn labels(run_dirs: &[PathBuf]) -> Result<Vec<String>> {
    let extras: Vec<_> = run_dirs
        .iter()
        .map(|d| run_extra(d))
        .collect::<Result<_>>()?;
    let all: Vec<BTreeMap<String, String>> = run_dirs
        .iter()
        .zip(&extras)
        .map(|(d, e)| settings(d, e.as_ref()))
        .collect();
    let keys: std::collections::BTreeSet<&String> = all.iter().flat_map(|s| s.keys()).collect();
    let differing: Vec<&String> = keys
        .into_iter()
        .filter(|k| all.iter().any(|s| s.get(*k) != all[0].get(*k)))
        .collect();
    Ok(run_dirs
        .iter()
        .zip(all.iter().zip(&extras))
        .map(|(d, (s, e))| {
            let mut label = base_label(d, e.as_ref());
            for k in &differing {
                let v = s.get(*k).map_or("-", String::as_str);
                label.push_str(&format!(" {k}={v}"));
            }
            label
        })
        .collect())
}

/// Groups the runs by label (task, observation and the settings they differ on) and averages
/// each group at the steps all its runs have.
pub fn load_curves(run_dirs: &[PathBuf]) -> Result<Vec<Curve>> {
    if run_dirs.is_empty() {
        return Err(OrigamiError::invalid(
            "plot_curves: no run directories given",
        ));
    }
    let mut groups: BTreeMap<String, Vec<EvalRows>> = BTreeMap::new();
    for (d, label) in run_dirs.iter().zip(labels(run_dirs)?) {
        groups.entry(label).or_default().push(read_eval(d)?);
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
                    .map(|s| mean_sample_sd(&runs.iter().map(|r| pick(&r[s])).collect::<Vec<_>>()))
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

/// Mean and sample standard deviation over seeds ([`mean_sd`]); a single seed has no spread
/// to estimate and is drawn without a band (deviation 0).
pub fn mean_sample_sd(values: &[f64]) -> (f64, f64) {
    let (mean, sd) = mean_sd(values);
    (mean, sd.unwrap_or(0.0))
}

fn plot_err(e: impl std::fmt::Display) -> OrigamiError {
    OrigamiError::Numerical(format!("plot_curves: drawing failed: {e}"))
}

/// Image sizes `plot` accepts, per side, in pixels.
pub const PLOT_SIZE_PX: std::ops::RangeInclusive<u32> = 64..=8192;

/// Draws the curves side by side (success rate, return) into a PNG of `size` pixels, written
/// atomically.
pub fn plot(curves: &[Curve], out: &Path, size: (u32, u32)) -> Result<()> {
    origami_core::fsutil::check_output_file(out)?;
    // plotters indexes its bitmap with u32 arithmetic and draws nothing legible below a few
    // dozen pixels: sizes outside this range are refused rather than left to panic.
    if !(PLOT_SIZE_PX.contains(&size.0) && PLOT_SIZE_PX.contains(&size.1)) {
        return Err(OrigamiError::invalid(format!(
            "plot_curves: --width {} --height {}: each must lie in {}..={} pixels",
            size.0,
            size.1,
            PLOT_SIZE_PX.start(),
            PLOT_SIZE_PX.end()
        )));
    }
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
    // Finite returns can still span more than an f64 holds (1e308 and -1e308), on which
    // plotters' tick search never ends.
    if !(ret_range.0 - pad).is_finite() || !(ret_range.1 + pad).is_finite() {
        return Err(OrigamiError::invalid(format!(
            "plot_curves: the mean returns span {:e}..{:e}, more than a chart can draw",
            ret_range.0, ret_range.1
        )));
    }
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
                .label(if c.runs == 1 {
                    format!("{} (1 seed)", c.label)
                } else {
                    format!("{} ({} seeds, ± 1 sample s.d.)", c.label, c.runs)
                })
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A run directory as `ruler_sac` leaves it, with the given config lines and eval rows
    /// `(step, success, return)`.
    fn run(root: &Path, name: &str, config: &str, rows: &[(u64, f64, f64)]) -> PathBuf {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("config.toml"), config).unwrap();
        let extra =
            serde_json::json!({"extra": {"task": "ruler", "obs": "gt", "placement": "fixed"}});
        std::fs::write(dir.join("run.json"), extra.to_string()).unwrap();
        let mut csv = String::from("step,episodes,success_rate,return,return_std,final\n");
        for (s, ok, ret) in rows {
            csv.push_str(&format!("{s},20,{ok},{ret},1.0,0\n"));
        }
        std::fs::write(dir.join("eval.csv"), csv).unwrap();
        dir
    }

    #[test]
    fn curves_are_the_periodic_evaluations_with_the_sample_sd_over_seeds() {
        let tmp = tempfile::tempdir().unwrap();
        let (a, b, c) = (
            run(
                tmp.path(),
                "s1",
                "seed = 1\n",
                &[(100, 0.2, -5.0), (200, 0.4, -3.0)],
            ),
            run(
                tmp.path(),
                "s2",
                "seed = 2\n",
                &[(100, 0.4, -7.0), (200, 0.6, -1.0)],
            ),
            run(
                tmp.path(),
                "s3",
                "seed = 3\n",
                &[(100, 0.9, -3.0), (200, 0.8, -2.0)],
            ),
        );
        // Each run's final evaluation at its last step, 100 episodes of other seeds: not a
        // point of the periodic curve.
        for (dir, ok) in [(&a, 0.0), (&b, 1.0), (&c, 0.5)] {
            let mut csv = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
            csv.push_str(&format!("200,100,{ok},-50.0,1.0,1\n"));
            std::fs::write(dir.join("eval.csv"), csv).unwrap();
        }
        let curves = load_curves(&[a, b, c]).unwrap();
        assert_eq!(curves.len(), 1);
        let k = &curves[0];
        assert_eq!((k.runs, k.steps.as_slice()), (3, &[100, 200][..]));
        // Step 200: success 0.4, 0.6, 0.8 (mean 0.6, squared deviations 0.04 + 0 + 0.04,
        // over n - 1 = 2: sd 0.2); return -3, -1, -2 (mean -2, sd 1).
        let (m, sd) = k.success[1];
        assert!(
            (m - 0.6).abs() < 1e-12 && (sd - 0.2).abs() < 1e-12,
            "{m} +- {sd}"
        );
        let (m, sd) = k.ret[1];
        assert!(
            (m + 2.0).abs() < 1e-12 && (sd - 1.0).abs() < 1e-12,
            "{m} +- {sd}"
        );
        // One seed has no spread to estimate.
        assert_eq!(mean_sample_sd(&[0.7]), (0.7, 0.0));
    }

    #[test]
    fn unreadable_run_files_and_impossible_rows_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let bad_row = |name: &str, row: &str, want: &str| {
            let dir = run(tmp.path(), name, "seed = 1\n", &[(100, 0.5, -2.0)]);
            let mut csv = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
            csv.push_str(row);
            std::fs::write(dir.join("eval.csv"), csv).unwrap();
            let e = load_curves(&[dir]).unwrap_err();
            assert!(
                e.is_bad_input()
                    && e.to_string().contains("line 3")
                    && e.to_string().contains(want),
                "{row}: {e}"
            );
        };
        bad_row("rate", "200,20,7.5,-1.0,1.0,0\n", "not in [0, 1]");
        bad_row("neg", "-200,20,0.5,-1.0,1.0,0\n", "whole number");
        bad_row(
            "twice",
            "100,20,0.5,-1.0,1.0,0\n",
            "second evaluation at step 100",
        );
        // A run.json that is there but cut short is an error; none at all labels by folder.
        let cut = run(tmp.path(), "cut", "seed = 1\n", &[(100, 0.5, -2.0)]);
        std::fs::write(cut.join("run.json"), "{").unwrap();
        let e = load_curves(std::slice::from_ref(&cut)).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("run.json"),
            "{e}"
        );
        std::fs::remove_file(cut.join("run.json")).unwrap();
        assert_eq!(load_curves(&[cut]).unwrap()[0].label, "cut");
    }

    #[test]
    fn sizes_out_of_range_and_returns_no_chart_can_span_are_refused_and_leave_no_file() {
        let tmp = tempfile::tempdir().unwrap();
        let ok = run(tmp.path(), "ok", "seed = 1\n", &[(100, 0.5, -2.0)]);
        let huge = run(
            tmp.path(),
            "huge",
            "seed = 1\n",
            &[(100, 0.5, 1e308), (200, 0.5, -1e308)],
        );
        let out = tmp.path().join("c.png");
        let curves = load_curves(&[ok]).unwrap();
        for size in [(100_000, 100_000), (0, 480), (1200, 63)] {
            let e = plot(&curves, &out, size).unwrap_err();
            assert!(e.is_bad_input() && e.to_string().contains("--width"), "{e}");
        }
        let e = plot(&load_curves(&[huge]).unwrap(), &out, (320, 240)).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("span"), "{e}");
        assert_eq!(
            std::fs::read_dir(tmp.path()).unwrap().count(),
            2,
            "only the two runs"
        );
        plot(&curves, &out, (320, 240)).unwrap();
        assert!(out.is_file());
    }

    #[test]
    fn an_ablation_groups_by_the_setting_its_runs_differ_on_and_not_by_seed() {
        let tmp = tempfile::tempdir().unwrap();
        let r = tmp.path();
        let runs = [
            run(
                r,
                "a1",
                "seed = 1\ntotal_steps = 800\nn_step = 3\n",
                &[(100, 0.2, -5.0), (200, 0.4, -3.0)],
            ),
            // Resumed further: its budget differs, and its step 300 is not shared by the arm.
            run(
                r,
                "a2",
                "seed = 2\ntotal_steps = 900\nn_step = 3\n",
                &[(100, 0.4, -7.0), (200, 0.6, -1.0), (300, 0.9, 0.0)],
            ),
            run(
                r,
                "b1",
                "seed = 1\ntotal_steps = 800\nn_step = 5\n",
                &[(100, 0.5, -2.0), (200, 1.0, 0.0)],
            ),
        ];
        let curves = load_curves(&runs).unwrap();
        let labels: Vec<&str> = curves.iter().map(|c| c.label.as_str()).collect();
        assert_eq!(labels, ["ruler gt n_step=3", "ruler gt n_step=5"]);
        let a = &curves[0];
        assert_eq!((a.runs, a.steps.as_slice()), (2, &[100, 200][..]));
        // Mean and sample standard deviation of (0.2, 0.4) and of (-5, -7): the deviations
        // from the mean are +-0.1 and +-1, so the sd is sqrt(2 * 0.1^2 / 1) and sqrt(2).
        let close = |(m, sd): (f64, f64), want: (f64, f64)| {
            assert!(
                (m - want.0).abs() < 1e-12 && (sd - want.1).abs() < 1e-12,
                "{m} +- {sd}, want {want:?}"
            );
        };
        close(a.success[0], (0.3, 0.02f64.sqrt()));
        close(a.ret[0], (-6.0, 2f64.sqrt()));
        assert_eq!((curves[1].runs, curves[1].success[1].0), (1, 1.0));

        // Seeds of one arm alone: no setting differs, so the label is the task and observation.
        let one = load_curves(&runs[..2]).unwrap();
        assert_eq!((one.len(), one[0].label.as_str()), (1, "ruler gt"));

        // A setting only one run names shows as absent on the others.
        let c = run(
            r,
            "c1",
            "seed = 3\nn_step = 3\nbatch_size = 64\n",
            &[(100, 0.1, -9.0)],
        );
        let curves = load_curves(&[runs[0].clone(), c]).unwrap();
        let labels: Vec<&str> = curves.iter().map(|c| c.label.as_str()).collect();
        assert_eq!(labels, ["ruler gt batch_size=-", "ruler gt batch_size=64"]);
    }
}
