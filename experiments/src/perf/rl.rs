//! SAC figures: full updates (critics, actor, temperature, targets) per second at batch 256,
//! observation dim 20, action dim 3, 3 x 256 networks, on Burn's flex CPU backend:
//! `sac_updates_per_s` on one thread, `sac_updates_per_s_all` on all cores (host kernels), and
//! `sac_updates_per_s_burn`, one thread in Burn's autodiff form, the baseline of the ratio.

use super::{PerfOptions, Report, Section};
use origami_rl::bench::{flex_burn_updates_per_s, flex_updates_per_s, flops_per_update};
use serde_json::json;

/// SAC update throughput.
pub struct SacUpdates;

impl Section for SacUpdates {
    fn name(&self) -> &'static str {
        "rl"
    }

    fn run(&self, opts: &PerfOptions, report: &mut Report) -> Result<(), String> {
        let (warmup, n) = if opts.quick { (1, 3) } else { (5, 60) };
        let one = flex_updates_per_s(Some(1), warmup, n).map_err(|e| e.to_string())?;
        let all = flex_updates_per_s(None, warmup, n).map_err(|e| e.to_string())?;
        let burn = flex_burn_updates_per_s(Some(1), warmup, n).map_err(|e| e.to_string())?;
        let gflop = flops_per_update(256) / 1e9;
        report.set("sac_updates_per_s", json!(one));
        report.set("sac_updates_per_s_all", json!(all));
        report.set("sac_updates_per_s_burn", json!(burn));
        report.row(
            "rl",
            format!("SAC update (batch 256, 20 -> 3, {gflop:.2} GFLOP), 1 thread"),
            format!("{one:.1} /s ({:.0} GFLOP/s)", one * gflop),
        );
        report.row(
            "rl",
            "SAC update in Burn's autodiff form, 1 thread",
            format!("{burn:.1} /s (host kernels {:.2}x)", one / burn),
        );
        report.row(
            "rl",
            format!("SAC update, {} threads", rayon::current_num_threads()),
            format!("{all:.1} /s"),
        );
        Ok(())
    }
}
