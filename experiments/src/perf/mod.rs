//! The throughput report (`perf`): a registry of sections, one small module per issue, each
//! adding its keys to one JSON object (FORMATS.md §5). A new issue adds a module and one line
//! to [`sections`]; no section edits another.

mod arm;
mod core;
mod deploy;
mod machine;
mod render;
mod rl;
mod sim;

use serde_json::{Map, Value};

/// Options every section sees.
#[derive(Clone, Debug)]
pub struct PerfOptions {
    /// Fewer repetitions (for smoke tests of the report itself).
    pub quick: bool,
}

/// One part of the report.
pub trait Section {
    /// Short name shown in the table and in errors.
    fn name(&self) -> &'static str;
    /// Measures and adds keys to `report`; a figure that cannot be measured is left out.
    fn run(&self, opts: &PerfOptions, report: &mut Report) -> Result<(), String>;
}

/// The report being built: JSON values plus the readable rows of the table.
#[derive(Default)]
pub struct Report {
    json: Map<String, Value>,
    rows: Vec<(String, String, String)>,
}

impl Report {
    /// Sets a top-level key.
    pub fn set(&mut self, key: &str, value: Value) {
        self.json.insert(key.to_owned(), value);
    }

    /// Adds a line to the readable table: section, figure, value with unit.
    pub fn row(&mut self, section: &str, figure: impl Into<String>, value: impl Into<String>) {
        self.rows
            .push((section.to_owned(), figure.into(), value.into()));
    }

    /// The JSON object.
    pub fn json(&self) -> Value {
        Value::Object(self.json.clone())
    }

    /// The readable table.
    pub fn table(&self) -> String {
        let w0 = self
            .rows
            .iter()
            .map(|r| r.0.len())
            .max()
            .unwrap_or(0)
            .max(7);
        let w1 = self
            .rows
            .iter()
            .map(|r| r.1.len())
            .max()
            .unwrap_or(0)
            .max(6);
        let mut out = format!("{:<w0$}  {:<w1$}  value\n", "section", "figure");
        for (s, f, v) in &self.rows {
            out.push_str(&format!("{s:<w0$}  {f:<w1$}  {v}\n"));
        }
        out
    }
}

/// Every section of the report, in order.
pub fn sections() -> Vec<Box<dyn Section>> {
    vec![
        Box::new(machine::Machine),
        Box::new(core::CoreEstimator),
        Box::new(arm::ArmIk),
        Box::new(rl::SacUpdates),
        Box::new(sim::SimEnvSteps),
        Box::new(render::Render),
        Box::new(deploy::DeployDryRun),
    ]
}

/// Runs every section; a failing section is reported on stderr and leaves its keys out.
pub fn run_all(opts: &PerfOptions) -> Report {
    let mut report = Report::default();
    for s in sections() {
        if let Err(e) = s.run(opts, &mut report) {
            eprintln!("perf: section {} could not be measured: {e}", s.name());
        }
    }
    report
}

/// Median of a sample (sorts it).
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
