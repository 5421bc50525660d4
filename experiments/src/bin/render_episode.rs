//! `render_episode`: one episode of a simulated task drawn from the scene camera, with the
//! target configuration as a green ghost: `DIR/frame_NNNN.png` (step 0 = after reset),
//! `DIR/goal.png` (the scene at the goal), `DIR/episode.gif` and `DIR/episode.json`; frames
//! of a longer episode drawn into DIR before are removed.
//!
//! `render_episode --task ruler --policy random|scripted|CHECKPOINT --out DIR [--size 256] [--seed S]`;
//! a checkpoint acts on the observation mode, root displacement, link observation and root
//! placement it was trained with unless `--obs`, `--root-pose`, `--link-obs` or `--placement`
//! say otherwise.

use clap::Parser;
use experiments::train_cli::exit_code;
use origami_core::env::Env;
use origami_core::fsutil::OutputSet;
use origami_core::image::RgbImage;
use origami_core::{OrigamiError, Result};
use origami_sim::env::home_q;
use origami_sim::perception::recorder::remove_numbered_from;
use origami_sim::pixels::SceneRenderer;
use origami_sim::render::{RgbdFrame, write_gif};
use origami_sim::{Scene, ScriptedPolicy, Task};
use rand::{RngExt, SeedableRng};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Draws one episode of a random, the scripted or a trained SAC policy.
#[derive(Parser)]
#[command(about = "Render one episode of origami-sim as PNG frames and an animated GIF")]
struct Args {
    /// Task: ruler, knife-a, knife-b, knife-c.
    #[arg(long)]
    task: String,
    /// Policy: random, scripted, or a SAC checkpoint (or run) directory.
    #[arg(long)]
    policy: String,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Image width and height, pixels.
    #[arg(long, default_value_t = 256)]
    size: u32,
    /// Episode seed (and the random policy's).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Stop after this many steps (default: the task's episode length).
    #[arg(long)]
    max_steps: Option<usize>,
    #[command(flatten)]
    env: experiments::tasks::ReplayEnvArgs,
    /// GIF frame rate, frames/s (20: real time at the 20 Hz control rate).
    #[arg(long, default_value_t = 20.0)]
    fps: f64,
}

enum Policy {
    Random(Box<rand_chacha::ChaCha8Rng>),
    Scripted(ScriptedPolicy),
    Sac(Box<experiments::tasks::TaskPolicy>),
}

fn policy(args: &Args, task: Task) -> Result<Policy> {
    Ok(match args.policy.as_str() {
        "random" => Policy::Random(Box::new(rand_chacha::ChaCha8Rng::seed_from_u64(args.seed))),
        "scripted" => Policy::Scripted(ScriptedPolicy::new()),
        path => Policy::Sac(Box::new(experiments::tasks::load_task_policy(
            Path::new(path),
            task,
        )?)),
    })
}

fn rgb(frame: &RgbdFrame) -> Result<RgbImage> {
    frame.to_rgb_image()
}

fn run(args: &Args) -> Result<serde_json::Value> {
    let task = Task::parse(&args.task)?;
    if !(16..=1024).contains(&args.size) {
        return Err(OrigamiError::invalid(format!(
            "--size must be 16..=1024 pixels, got {}",
            args.size
        )));
    }
    if args.max_steps == Some(0) {
        return Err(OrigamiError::invalid("--max-steps must be at least 1"));
    }
    if !(args.fps.is_finite() && args.fps > 0.0 && args.fps <= 100.0) {
        return Err(OrigamiError::invalid(format!(
            "--fps must be in (0, 100], got {}",
            args.fps
        )));
    }
    // Rendering takes seconds to minutes: an output that cannot be written fails first (the
    // frames, whose number is not known yet, as they are staged, before any is renamed).
    origami_core::fsutil::check_output_files_in(&args.out, FIXED_FILES)?;
    let mut policy = policy(args, task)?;
    let saved = match &policy {
        Policy::Sac(p) => Some(p.as_ref()),
        _ => None,
    };
    let replay = args.env.make_env(task, saved)?;
    let report_keys = replay.report_keys();
    let mut env = replay.env;
    let mut view = SceneRenderer::new(args.size)?;
    let (mut obs, _) = env.reset(Some(args.seed))?;
    let scene = env.scene().expect("reset made a scene");
    let episode = env.episode().expect("reset made an episode").clone();
    // The goal as the source sees it: the object at its goal configuration, the arm at home.
    let at_goal = Scene::new(
        scene.object(),
        scene.config(),
        &episode.root_pose,
        &episode.goal_q,
        &home_q(),
    )?;
    let goal_poses = at_goal.object_link_poses();
    let goal = rgb(&view.render(&at_goal, None, None)?)?;
    let mut frames = vec![rgb(&view.render(scene, None, Some(&goal_poses))?)?];
    let limit = args.max_steps.unwrap_or(usize::MAX);
    let (mut ret, mut steps, mut success, mut blow_up) = (0.0, 0usize, false, false);
    let mut off_table = false;
    while steps < limit {
        let action: Vec<f32> = match &mut policy {
            Policy::Random(rng) => (0..3).map(|_| rng.random_range(-1.0f32..=1.0)).collect(),
            Policy::Scripted(p) => p.act(&env).to_vec(),
            Policy::Sac(p) => p.sac.act(&obs.flatten()?, 1, None)?,
        };
        let s = env.step(&action)?;
        ret += s.reward;
        steps += 1;
        success = s.info.success;
        blow_up = s.info.blow_up;
        off_table = s.info.off_table();
        let scene = env.scene().expect("stepping keeps the scene");
        frames.push(rgb(&view.render(scene, None, Some(&goal_poses))?)?);
        if s.done() {
            break;
        }
        obs = s.obs;
    }
    let mut report = json!({
        "task": task.name(),
        "policy": args.policy,
        "seed": args.seed,
        "size": args.size,
        "steps": steps,
        "frames": frames.len(),
        "return": ret,
        "success": success,
        "blow_up": blow_up,
        "off_table": off_table,
        "adapter": view.renderer().adapter().name,
    });
    if let Some(m) = report.as_object_mut() {
        m.extend(report_keys);
    }
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| OrigamiError::Numerical(format!("cannot write JSON: {e}")))?;
    // The frames, the goal, the GIF and the summary go out together: a failure part-way
    // leaves the folder as it was, not new frames beside an old GIF.
    let mut outputs = OutputSet::new();
    outputs.create_dir_all(&args.out)?;
    for (i, f) in frames.iter().enumerate() {
        outputs.add(&args.out.join(frame_name(i)), &f.encode_png()?)?;
    }
    let [goal_png, gif, summary] = FIXED_FILES.map(|name| args.out.join(name));
    outputs.add(&goal_png, &goal.encode_png()?)?;
    outputs.add_written(&gif, |p| write_gif(p, &frames, args.fps))?;
    outputs.add(&summary, text.as_bytes())?;
    // Only a folder this command wrote (its episode.json) is cleared, never numbered
    // pictures of someone else's.
    let ours = summary.is_file();
    outputs.commit()?;
    // A longer episode drawn into this folder before would otherwise leave its last frames
    // beside this one's, as if they followed it.
    if ours {
        remove_numbered_from(&args.out, frames.len(), frame_name)?;
    }
    Ok(report)
}

/// The outputs besides the frames: the goal view, the GIF and the summary.
const FIXED_FILES: [&str; 3] = ["goal.png", "episode.gif", "episode.json"];

/// The name of frame `i` (step 0 = after reset).
fn frame_name(i: usize) -> String {
    format!("frame_{i:04}.png")
}

fn main() -> ExitCode {
    experiments::process_setup();
    let args = experiments::parse_args::<Args>("render_episode");
    let result = run(&args);
    if let Ok(r) = &result {
        println!(
            "{}: {} steps, return {:.2}, success {} -> {}",
            r["task"],
            r["steps"],
            r["return"].as_f64().unwrap_or(f64::NAN),
            r["success"],
            args.out.display()
        );
    }
    ExitCode::from(exit_code(&result) as u8)
}
