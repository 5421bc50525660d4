//! Cross-check of origami-rl's TensorBoard event files with TensorBoard's own reader
//! (`EventAccumulator`): a short point-mass run, read back; the scalar names are CleanRL's and
//! the steps and values are those of the run's CSV files.

use origami_rl::point_mass::point_mass;
use origami_rl::{RunOptions, SacConfig};
use std::collections::BTreeMap;

const SCRIPT: &str = r#"
import json, sys
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
acc = EventAccumulator(sys.argv[1], size_guidance={"scalars": 0})
acc.Reload()
out = {t: [[e.step, e.value] for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}
print(json.dumps(out))
"#;

fn csv(path: &std::path::Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

fn series(tb: &serde_json::Value, tag: &str) -> Vec<(u64, f32)> {
    tb[tag]
        .as_array()
        .unwrap_or_else(|| panic!("no scalar {tag} in the event file"))
        .iter()
        .map(|e| (e[0].as_u64().unwrap(), e[1].as_f64().unwrap() as f32))
        .collect()
}

#[test]
fn tensorboard_reads_cleanrl_scalars_with_the_runs_steps_and_values() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cfg = SacConfig {
        seed: 2,
        total_steps: 800,
        num_envs: 2,
        hidden: vec![16, 16],
        batch_size: 32,
        buffer_size: 2_000,
        learning_starts: 200,
        env_steps_per_update: 4,
        eval_interval: 400,
        eval_episodes: 3,
        final_eval_episodes: 5,
        log_interval: 100,
        checkpoint_interval: 0,
        ..SacConfig::default()
    };
    let summary =
        origami_rl::run(|_| point_mass(30), &cfg, &run_dir, &RunOptions::default()).unwrap();
    let tb_dir = run_dir.join("tb");
    let Some(tb) = tests::python::run_json_args(SCRIPT, &[tb_dir.to_str().unwrap()]) else {
        return;
    };
    let names = [
        "charts/episodic_return",
        "charts/success_rate",
        "charts/SPS",
        "losses/qf1_loss",
        "losses/qf2_loss",
        "losses/actor_loss",
        "losses/alpha",
        "losses/alpha_loss",
        "eval/success_rate",
        "eval/return",
    ];
    for n in names {
        assert!(tb.get(n).is_some(), "TensorBoard does not see {n}: {tb}");
    }
    // Training rows: every log step with losses appears with the CSV's values (f32 in events).
    let progress = csv(&run_dir.join("progress.csv"));
    let logged: Vec<&BTreeMap<String, String>> = progress
        .iter()
        .filter(|r| !r["qf1_loss"].is_empty())
        .collect();
    assert!(!logged.is_empty());
    for (tag, col) in [
        ("losses/qf1_loss", "qf1_loss"),
        ("losses/qf2_loss", "qf2_loss"),
        ("losses/actor_loss", "actor_loss"),
        ("losses/alpha", "alpha"),
        ("losses/alpha_loss", "alpha_loss"),
    ] {
        let expected: Vec<(u64, f32)> = logged
            .iter()
            .map(|r| {
                (
                    r["step"].parse().unwrap(),
                    r[col].parse::<f64>().unwrap() as f32,
                )
            })
            .collect();
        assert_eq!(series(&tb, tag), expected, "{tag}");
    }
    let sps_steps: Vec<u64> = series(&tb, "charts/SPS").iter().map(|e| e.0).collect();
    let csv_steps: Vec<u64> = progress
        .iter()
        .map(|r| r["step"].parse().unwrap())
        .collect();
    assert_eq!(sps_steps, csv_steps);
    assert!(series(&tb, "charts/SPS").iter().all(|e| e.1 > 0.0));
    // One episodic return per finished training episode.
    assert_eq!(
        series(&tb, "charts/episodic_return").len() as u64,
        summary.episodes
    );
    // Evaluations: periodic ones and the final one, as eval.csv has them.
    let eval = csv(&run_dir.join("eval.csv"));
    for (tag, col) in [
        ("eval/success_rate", "success_rate"),
        ("eval/return", "return"),
    ] {
        let expected: Vec<(u64, f32)> = eval
            .iter()
            .map(|r| {
                (
                    r["step"].parse().unwrap(),
                    r[col].parse::<f64>().unwrap() as f32,
                )
            })
            .collect();
        assert_eq!(series(&tb, tag), expected, "{tag}");
    }
    assert_eq!(eval.last().unwrap()["final"], "1");
    assert_eq!(
        series(&tb, "eval/return").last().unwrap().1,
        summary.return_mean as f32
    );
}
