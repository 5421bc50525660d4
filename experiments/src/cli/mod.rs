//! The `origami` command line: discover, estimate, lift, generate, demo (FORMATS.md §6), and
//! score (a model and its estimates against a generated ground truth).
//!
//! Exit status: 0 done; 2 bad input (one line on stderr naming the file, key and problem);
//! 1 any other failure. Outputs are written to a temporary file and renamed, so a failed run
//! never leaves a partial file behind.

pub mod demo;

use clap::{Parser, Subcommand, ValueEnum};
use origami_core::estimator::{DiscoveryConfig, OnlineEstimator, discover};
use origami_core::fsutil::OutputSet;
use origami_core::synth::{FaultConfig, GenerateConfig, MechanismKind, NoiseLevel, generate};
use origami_core::{Intrinsics, KinematicModel, OrigamiError, QEstimates, npz, urdf};
use std::path::{Path, PathBuf};

/// Command-line arguments of `origami`.
#[derive(Parser, Debug)]
#[command(
    name = "origami",
    about = "Kinematic structure discovery from keypoint tracks (the ORIGAMI estimator)"
)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Noise presets of the generator.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Noise {
    /// sigma_px 0.5, sigma_z 1 mm, 5% dropout.
    Default,
    /// sigma_px 1.5, sigma_z 2 mm, 15% dropout.
    Hard,
    /// Exact points (visibility only).
    None,
}

impl Noise {
    /// The generator's preset.
    pub fn level(self) -> NoiseLevel {
        match self {
            Self::Default => NoiseLevel::Default,
            Self::Hard => NoiseLevel::Hard,
            Self::None => NoiseLevel::None,
        }
    }
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Discover links, joints and the kinematic tree from a demonstration's tracks.
    Discover {
        /// Keypoint tracks (.npz, FORMATS.md §1).
        demo: PathBuf,
        /// Output model (origami-model/1 JSON).
        #[arg(long)]
        out: PathBuf,
        /// Use the paper's literal rules instead of the robust ones.
        #[arg(long)]
        paper_rules: bool,
        /// Worker threads (0 = all cores; at most 1024).
        #[arg(long, default_value_t = 0, value_parser = parse_threads)]
        threads: usize,
        /// Seed of k-means and RANSAC.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also export the mechanism as URDF to this file.
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// Also write the paper's Fig. 2 into this folder: mad.png, affinity.png, keypoints.png.
        #[arg(long)]
        figures: Option<PathBuf>,
        /// Camera intrinsics for the keypoint figure (default: intrinsics.json beside the demo
        /// if there is one, else the standard 256 x 256 camera).
        #[arg(long)]
        intrinsics: Option<PathBuf>,
    },
    /// Estimate q for every frame of a tracks file with a discovered model.
    Estimate {
        /// The model (origami-model/1).
        model: PathBuf,
        /// Frames to estimate (.npz, same keypoints as the model).
        frames: PathBuf,
        /// Output (origami-q/1 JSON).
        #[arg(long)]
        out: PathBuf,
    },
    /// Lift 2D tracks to 3D with 16-bit depth PNGs and intrinsics.
    Lift {
        /// 2D tracks (.npz with `tracks` and `visible`).
        tracks: PathBuf,
        /// Folder of depth PNGs (mm), lexical order = frame order.
        #[arg(long)]
        depth: PathBuf,
        /// Intrinsics JSON.
        #[arg(long)]
        intrinsics: PathBuf,
        /// Output 3D tracks (.npz).
        #[arg(long)]
        out: PathBuf,
    },
    /// Generate a synthetic demonstration, test set and ground truth.
    Generate {
        /// Mechanism kind.
        #[arg(long, value_parser = parse_kind)]
        kind: MechanismKind,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of keypoints.
        #[arg(long, default_value_t = 256)]
        n: usize,
        /// Number of demo frames.
        #[arg(long, default_value_t = 250)]
        t: usize,
        /// Number of test configurations.
        #[arg(long, default_value_t = 100)]
        m: usize,
        /// Noise preset.
        #[arg(long, value_enum, default_value_t = Noise::Default)]
        noise: Noise,
        /// Share of demo tracks that jump to a nearby point of another link (identity swaps).
        #[arg(long, default_value_t = 0.0)]
        swap: f64,
        /// Share of demo tracks that slide across their link (0.5 mm per frame).
        #[arg(long, default_value_t = 0.0)]
        drift: f64,
        /// Share of demo tracks lost for 30-60% of the demonstration.
        #[arg(long, default_value_t = 0.0)]
        occlusion: f64,
        /// Output folder (demo.npz, test.npz, truth.json, intrinsics.json).
        #[arg(long)]
        out: PathBuf,
    },
    /// Generate, discover and score: the paper's Table I over seeds, per kind.
    Demo(demo::DemoArgs),
    /// Score a discovered model and its estimates of the test frames against the ground
    /// truth of `generate` or `record_demo`: the metrics of `demo`, for one run.
    Score {
        /// The model (origami-model/1), discovered from the truth's demo.npz.
        model: PathBuf,
        /// Its estimates of the test frames (origami-q/1, `estimate MODEL test.npz`).
        q: PathBuf,
        /// The ground truth (truth.json).
        #[arg(long)]
        truth: PathBuf,
        /// Seed of the random (start, goal) test pairs of the displacement errors (`demo`
        /// scores seed S with S).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also write the scores as JSON (origami-core's `Scores`).
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// The most worker threads `--threads` takes: each is an OS thread with its own stack, and
/// a typo such as 100000 would start that many before any work, where no machine this runs
/// on has a tenth as many cores.
pub const MAX_THREADS: usize = 1024;

/// Parses `--threads`: a count of worker threads, 0 (all cores) to [`MAX_THREADS`].
pub fn parse_threads(s: &str) -> Result<usize, String> {
    let n: usize = s
        .parse()
        .map_err(|e| format!("{s:?} is not a count of threads: {e}"))?;
    if n > MAX_THREADS {
        return Err(format!(
            "at most {MAX_THREADS} worker threads (0 = all cores), got {n}"
        ));
    }
    Ok(n)
}

/// Parses a mechanism kind, listing the valid names on error.
pub fn parse_kind(s: &str) -> Result<MechanismKind, String> {
    s.parse::<MechanismKind>().map_err(|e| e.to_string())
}

/// Runs the command line and returns the exit status.
pub fn main_with(cli: Cli) -> i32 {
    match run(cli) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("origami: {e}");
            if e.is_bad_input() { 2 } else { 1 }
        }
    }
}

fn run(cli: Cli) -> Result<(), OrigamiError> {
    match cli.command {
        Command::Discover {
            demo,
            out,
            paper_rules,
            threads,
            seed,
            urdf: urdf_out,
            figures,
            intrinsics,
        } => {
            let tracks = npz::read_tracks(&demo)?;
            // Every output is checked before the slow part and the first write: a wrong path
            // is bad input with nothing written.
            origami_core::fsutil::check_output_file(&out)?;
            if let Some(u) = &urdf_out {
                origami_core::fsutil::check_output_file(u)?;
            }
            if let Some(dir) = &figures {
                origami_core::fsutil::check_output_files_in(
                    dir,
                    crate::figures::DISCOVERY_FIGURES,
                )?;
            }
            let figure_files: Vec<PathBuf> = figures
                .iter()
                .flat_map(|dir| {
                    crate::figures::DISCOVERY_FIGURES
                        .iter()
                        .map(|n| dir.join(n))
                })
                .collect();
            let mut all: Vec<&Path> = vec![&out];
            all.extend(urdf_out.as_deref());
            all.extend(figure_files.iter().map(PathBuf::as_path));
            origami_core::fsutil::check_distinct_outputs(&all)?;
            // Read before the slow part, so a bad intrinsics file fails at once.
            let figure_k = match &figures {
                Some(_) => Some(figure_intrinsics(&demo, intrinsics.as_deref())?),
                None => None,
            };
            let mut cfg = if paper_rules {
                DiscoveryConfig::paper()
            } else {
                DiscoveryConfig::default()
            };
            cfg.threads = threads;
            cfg.seed = seed;
            let d = discover(&tracks, &cfg).map_err(|e| name_file(e, &demo))?;
            for w in &d.model.warnings {
                eprintln!("origami: warning: {w}");
            }
            // The model, its URDF and the figures go out together or not at all: a failure
            // part-way must not leave a new model beside old figures, or replace the model
            // and then refuse.
            let mut outputs = OutputSet::new();
            outputs.add_written(&out, |p| d.model.save(p))?;
            if let Some(u) = &urdf_out {
                let name = out
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "mechanism".into());
                outputs.add(u, urdf::export_urdf(&d.model, &name)?.as_bytes())?;
            }
            let mut figure_paths = Vec::new();
            if let (Some(dir), Some(k)) = (&figures, &figure_k) {
                let images = crate::figures::discovery_figures(&d, k)?;
                outputs.create_dir_all(dir)?;
                for (name, img) in images {
                    let p = dir.join(name);
                    outputs.add(&p, &img.encode_png()?)?;
                    figure_paths.push(p);
                }
            }
            outputs.commit()?;
            for p in figure_paths {
                eprintln!("origami: wrote {}", p.display());
            }
            eprintln!(
                "origami: {} links, {} joints ({}) in {:.0} ms -> {}",
                d.model.num_links(),
                d.model.joints.len(),
                d.model
                    .joints
                    .iter()
                    .map(|j| j.joint_type.name())
                    .collect::<Vec<_>>()
                    .join(", "),
                d.timings.total_ms,
                out.display()
            );
            Ok(())
        }
        Command::Estimate { model, frames, out } => {
            let m = KinematicModel::load(&model)?;
            let tracks = npz::read_tracks(&frames)?;
            if tracks.num_points() != m.num_keypoints {
                return Err(OrigamiError::bad_file(
                    &frames,
                    Some("points"),
                    format!(
                        "has {} keypoints but the model {} has {}",
                        tracks.num_points(),
                        model.display(),
                        m.num_keypoints
                    ),
                ));
            }
            let mut est = OnlineEstimator::new(&m).map_err(|e| name_file(e, &model))?;
            for w in est.warnings() {
                eprintln!("origami: warning: {}: {w}", model.display());
            }
            let (q, valid) = est
                .estimate_tracks(&tracks)
                .map_err(|e| name_file(e, &frames))?;
            QEstimates::new(&m, &q, &valid).save(&out)
        }
        Command::Lift {
            tracks,
            depth,
            intrinsics,
            out,
        } => {
            let t2 = npz::read_tracks2d(&tracks)?;
            let k = Intrinsics::load(&intrinsics)?;
            let frames = origami_core::depth::load_depth_dir(&depth)?;
            let lifted = origami_core::lift::lift(&t2, &frames, &k, &Default::default())
                .map_err(|e| name_file(e, &depth))?;
            npz::write_tracks(&out, &lifted)
        }
        Command::Generate {
            kind,
            seed,
            n,
            t,
            m,
            noise,
            swap,
            drift,
            occlusion,
            out,
        } => {
            let cfg = GenerateConfig {
                kind,
                seed,
                num_points: n,
                num_frames: t,
                num_test: m,
                noise: noise.level().config(),
                faults: FaultConfig {
                    swap_fraction: swap,
                    drift_fraction: drift,
                    drift_speed: 0.0005,
                    long_occlusion_fraction: occlusion,
                },
            };
            let g = generate(&cfg)?;
            write_generated(&out, &g.demo, &g.test, &g.truth, &g.intrinsics)
        }
        Command::Demo(args) => demo::run(&args),
        Command::Score {
            model,
            q,
            truth,
            seed,
            json,
        } => {
            if let Some(path) = &json {
                origami_core::fsutil::check_output_file(path)?;
            }
            let m = KinematicModel::load(&model)?;
            let est = QEstimates::load(&q)?;
            let t = origami_core::Truth::load(&truth)?;
            let scores = score_files(&m, &est, &t, seed, (&model, &q, &truth))?;
            println!(
                "== {}: {} -> {} links, {} joints, {} test frames",
                t.kind,
                model.display(),
                m.num_links(),
                m.joints.len(),
                est.q.len()
            );
            print!(
                "{}",
                origami_core::metrics::aggregate(std::slice::from_ref(&scores)).table()
            );
            if let Some(path) = json {
                origami_core::fsutil::write_json_atomic(&path, &scores)?;
            }
            Ok(())
        }
    }
}

/// The intrinsics of the keypoint figure: the given file, else `intrinsics.json` beside the
/// demonstration (what `generate` and `record_demo` write), else the standard camera.
fn figure_intrinsics(demo: &Path, given: Option<&Path>) -> Result<Intrinsics, OrigamiError> {
    if let Some(p) = given {
        return Intrinsics::load(p);
    }
    let beside = demo
        .parent()
        .map(|d| d.join("intrinsics.json"))
        .filter(|p| p.is_file());
    match beside {
        Some(p) => Intrinsics::load(&p),
        None => Ok(Intrinsics::default_256()),
    }
}

/// Puts the input file's name in front of an in-memory validation error.
/// Scores `model` and its estimates `est` against `truth`; `files` (model, q, truth) name the
/// file at fault when they do not belong together.
fn score_files(
    model: &KinematicModel,
    est: &QEstimates,
    truth: &origami_core::Truth,
    seed: u64,
    files: (&Path, &Path, &Path),
) -> Result<origami_core::metrics::Scores, OrigamiError> {
    let (model_path, q_path, truth_path) = files;
    let mine: Vec<_> = model
        .joints
        .iter()
        .map(|j| (j.parent, j.child, j.joint_type))
        .collect();
    let theirs: Vec<_> = est
        .joints
        .iter()
        .map(|j| (j.parent, j.child, j.joint_type))
        .collect();
    if mine != theirs {
        return Err(OrigamiError::bad_file(
            q_path,
            Some("joints"),
            format!(
                "are not the joints of {} (estimates of another model?)",
                model_path.display()
            ),
        ));
    }
    if est.q.len() != truth.m {
        return Err(OrigamiError::bad_file(
            q_path,
            Some("q"),
            format!(
                "has {} frames, the test set of {} has M = {}",
                est.q.len(),
                truth_path.display(),
                truth.m
            ),
        ));
    }
    if model.num_keypoints != truth.n {
        return Err(OrigamiError::bad_file(
            model_path,
            Some("num_keypoints"),
            format!(
                "is {}, the truth {} has N = {}",
                model.num_keypoints,
                truth_path.display(),
                truth.n
            ),
        ));
    }
    // Values the estimator could not give are not scored (validity false); NaN keeps them
    // out of anything that would read them anyway.
    let q: Vec<Vec<f64>> = est
        .q
        .iter()
        .map(|row| row.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
        .collect();
    origami_core::metrics::score(
        model,
        truth,
        &q,
        &est.valid_joints,
        &origami_core::metrics::ScoreConfig {
            seed,
            ..origami_core::metrics::ScoreConfig::default()
        },
    )
    .map_err(|e| name_file(e, truth_path))
}

fn name_file(e: OrigamiError, path: &Path) -> OrigamiError {
    match e {
        OrigamiError::InvalidInput(msg) => OrigamiError::bad_file(path, None, msg),
        other => other,
    }
}

/// The files [`write_generated`] writes, in its order.
pub const GENERATED_FILES: [&str; 4] = ["demo.npz", "test.npz", "truth.json", "intrinsics.json"];

/// Writes demo.npz, test.npz, truth.json and intrinsics.json into `dir`, all or nothing.
pub fn write_generated(
    dir: &Path,
    demo: &origami_core::Tracks,
    test: &origami_core::Tracks,
    truth: &origami_core::Truth,
    k: &Intrinsics,
) -> Result<(), OrigamiError> {
    let mut outputs = OutputSet::new();
    stage_generated(&mut outputs, dir, demo, test, truth, k)?;
    outputs.commit().map(drop)
}

/// Stages [`write_generated`]'s files in `outputs` (creating `dir`), for a caller with more
/// files that must go out with them.
pub fn stage_generated(
    outputs: &mut OutputSet,
    dir: &Path,
    demo: &origami_core::Tracks,
    test: &origami_core::Tracks,
    truth: &origami_core::Truth,
    k: &Intrinsics,
) -> Result<(), OrigamiError> {
    // Every target is checked before the first is written, so a refusal leaves nothing new.
    origami_core::fsutil::check_output_files_in(dir, GENERATED_FILES)?;
    outputs.create_dir_all(dir)?;
    let [d, t, tr, ki] = GENERATED_FILES.map(|name| dir.join(name));
    outputs.add_written(&d, |p| npz::write_tracks(p, demo))?;
    outputs.add_written(&t, |p| npz::write_tracks(p, test))?;
    outputs.add_written(&tr, |p| truth.save(p))?;
    outputs.add_written(&ki, |p| origami_core::fsutil::write_json_atomic(p, k))
}
