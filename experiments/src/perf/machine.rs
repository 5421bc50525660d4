//! The `"machine"` key: cores and CPU model, so figures can be compared across machines.

use super::{PerfOptions, Report, Section};
use serde_json::json;

/// Describes the machine the figures were measured on.
pub struct Machine;

fn cpu_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    text.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_owned())
}

impl Section for Machine {
    fn name(&self) -> &'static str {
        "machine"
    }

    fn run(&self, _opts: &PerfOptions, report: &mut Report) -> Result<(), String> {
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        let cpu = cpu_model().unwrap_or_else(|| std::env::consts::ARCH.to_owned());
        // The graphics adapter the renderer's figures come from (null where none).
        let adapter = origami_sim::render::probe_adapter().ok().map(|a| a.name);
        report.set(
            "machine",
            json!({"cores": cores, "cpu": cpu, "os": std::env::consts::OS, "adapter": adapter}),
        );
        report.row(
            "machine",
            "adapter",
            adapter.unwrap_or_else(|| "none".to_owned()),
        );
        report.row("machine", "cores", cores.to_string());
        report.row("machine", "cpu", cpu);
        Ok(())
    }
}
