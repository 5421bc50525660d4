//! `record_demo`: records a simulated demonstration of a task's object (paper §IV-A-d) with
//! the simulated camera and tracker, and writes demo.npz, test.npz, truth.json and
//! intrinsics.json (FORMATS.md §1, §4); with `--raw` also depth/NNNNNN.png (16-bit mm) and
//! tracks2d.npz, for `origami lift`.
//!
//! `record_demo --task knife-a --seed 3 --out runs/knife-a-3 [--raw]`
//!
//! Exit status: 0 done; 2 bad input; 1 any other failure (FORMATS.md §6).

use clap::Parser;
use experiments::cli::{GENERATED_FILES, stage_generated};
use origami_core::OrigamiError;
use origami_core::fsutil::{OutputSet, check_output_files_in};
use origami_sim::perception::recorder::depth_frame_name;
use origami_sim::perception::{RecordConfig, record, remove_stale_depth_frames, stage_raw};
use origami_sim::{SceneConfig, Task};
use std::path::PathBuf;
use std::process::ExitCode;

/// Records a demonstration of a simulated task's object.
#[derive(Parser, Debug)]
#[command(about = "Record a simulated demonstration (demo.npz, test.npz, truth.json)")]
struct Args {
    /// Task: ruler, knife-a, knife-b, knife-c.
    #[arg(long)]
    task: String,
    /// Seed of placement, motion, test set and sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also write depth PNGs (depth/) and the 2D tracks (tracks2d.npz).
    #[arg(long)]
    raw: bool,
    /// Number of keypoints N.
    #[arg(long, default_value_t = 256)]
    n: usize,
    /// Number of demo frames T.
    #[arg(long, default_value_t = 250)]
    t: usize,
    /// Number of test configurations M.
    #[arg(long, default_value_t = 100)]
    m: usize,
    /// Scene config JSON (camera, sensor noise); the default scene otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
}

fn run(args: &Args) -> Result<(), OrigamiError> {
    let task = Task::parse(&args.task)?;
    let mut cfg = RecordConfig::new(task, args.seed);
    cfg.sample.num_points = args.n;
    cfg.num_frames = args.t;
    cfg.num_test = args.m;
    cfg.raw = args.raw;
    if let Some(path) = &args.config {
        cfg.scene = SceneConfig::load(path)?;
    }
    // The recording takes seconds: an output that cannot be written fails before it.
    check_output_files_in(&args.out, GENERATED_FILES)?;
    if args.raw {
        check_output_files_in(&args.out, ["tracks2d.npz"])?;
        check_output_files_in(
            &args.out.join("depth"),
            (0..cfg.num_frames).map(depth_frame_name),
        )?;
    }
    let rec = record(&cfg)?;
    // All the files go out together: a failure part-way leaves the old recording whole, not
    // a new demo.npz beside an old truth.json or old depth frames.
    let mut outputs = OutputSet::new();
    stage_generated(
        &mut outputs,
        &args.out,
        &rec.demo,
        &rec.test,
        &rec.truth,
        &rec.intrinsics,
    )?;
    if let Some(raw) = &rec.raw {
        stage_raw(&mut outputs, &args.out, raw)?;
    }
    outputs.commit()?;
    if let Some(raw) = &rec.raw {
        remove_stale_depth_frames(&args.out, raw.depth.len())?;
    }
    let visible = rec.demo.visible().iter().filter(|v| **v).count();
    eprintln!(
        "record_demo: {} keypoints, {} frames ({:.1}% visible), {} test configurations -> {}",
        rec.demo.num_points(),
        rec.demo.num_frames(),
        100.0 * visible as f64 / rec.demo.visible().len().max(1) as f64,
        rec.test.num_frames(),
        args.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    experiments::process_setup();
    let args: Args = experiments::parse_args("record_demo");
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("record_demo: {e}");
            ExitCode::from(if e.is_bad_input() { 2 } else { 1 })
        }
    }
}
