//! `render_episode` run as a user would: a short episode writes its PNG frames, the goal view,
//! a GIF of one frame per step (plus the reset frame) and a summary; bad input exits 2.
//!
//! Without any graphics adapter the episode test prints why and returns, unless
//! ORIGAMI_REQUIRE_GPU is set (scripts/test.sh sets it where lavapipe is installed).

use std::path::Path;
use std::process::{Command, Output};

fn render_episode(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_render_episode"))
        .args(args)
        .output()
        .expect("render_episode runs")
}

/// Whether the run failed for want of any graphics adapter (and ORIGAMI_REQUIRE_GPU is not
/// set): the test is then skipped, saying why.
fn no_adapter(r: &Output) -> bool {
    let stderr = String::from_utf8_lossy(&r.stderr);
    let skip = !r.status.success()
        && stderr.contains("no graphics adapter")
        && std::env::var_os("ORIGAMI_REQUIRE_GPU").is_none();
    if skip {
        eprintln!("skipping: {stderr}");
    }
    skip
}

fn gif_frames(path: &Path) -> (u16, u16, usize) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (dec.width(), dec.height());
    let mut n = 0;
    while dec.read_next_frame().unwrap().is_some() {
        n += 1;
    }
    (w, h, n)
}

#[test]
fn a_short_episode_writes_frames_goal_and_gif() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ep");
    let o = out.to_str().unwrap();
    let r = render_episode(&[
        "--task",
        "ruler",
        "--policy",
        "scripted",
        "--out",
        o,
        "--size",
        "64",
        "--max-steps",
        "5",
        "--seed",
        "2",
    ]);
    let stderr = String::from_utf8_lossy(&r.stderr);
    if no_adapter(&r) {
        return;
    }
    assert!(r.status.success(), "{stderr}");
    for i in 0..6 {
        let p = out.join(format!("frame_{i:04}.png"));
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let info = dec.read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height), (64, 64), "{}", p.display());
    }
    assert!(!out.join("frame_0006.png").exists());
    assert!(out.join("goal.png").is_file());
    assert_eq!(gif_frames(&out.join("episode.gif")), (64, 64, 6));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("episode.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 5);
    assert_eq!(summary["frames"], 6);
    assert_eq!(summary["task"], "ruler");
    // The scripted policy moves the arm: the last frame is not the first.
    let a = std::fs::read(out.join("frame_0000.png")).unwrap();
    let b = std::fs::read(out.join("frame_0005.png")).unwrap();
    assert_ne!(a, b);
}

#[test]
fn bad_input_exits_2_with_one_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ep");
    let o = out.to_str().unwrap();
    let missing = dir.path().join("no-such-checkpoint");
    for args in [
        vec!["--task", "spoon", "--policy", "random", "--out", o],
        vec![
            "--task",
            "ruler",
            "--policy",
            missing.to_str().unwrap(),
            "--out",
            o,
        ],
        vec![
            "--task", "ruler", "--policy", "random", "--out", o, "--size", "0",
        ],
        vec![
            "--task",
            "ruler",
            "--policy",
            "random",
            "--out",
            o,
            "--max-steps",
            "0",
        ],
    ] {
        let r = render_episode(&args);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(!out.exists());
    }
}

#[test]
fn a_sac_checkpoint_drives_the_episode_and_must_match_the_task() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    // A tiny SAC run on knife-a (gt): enough for a checkpoint, not for skill.
    experiments::tasks::tiny_sac_run(origami_sim::Task::KnifeA, "gt", &run).unwrap();
    let r = run.to_str().unwrap();
    // The checkpoint says knife-a: another task is bad input, refused before any adapter is
    // looked for (so this holds on a machine without one).
    let other = dir.path().join("other");
    let res = render_episode(&[
        "--task",
        "ruler",
        "--policy",
        r,
        "--out",
        other.to_str().unwrap(),
    ]);
    assert_eq!(res.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&res.stderr).contains("knife-a"));
    assert!(!other.exists());
    let out = dir.path().join("ep");
    let res = render_episode(&[
        "--task",
        "knife-a",
        "--policy",
        r,
        "--out",
        out.to_str().unwrap(),
        "--size",
        "32",
        "--max-steps",
        "3",
    ]);
    let stderr = String::from_utf8_lossy(&res.stderr);
    if no_adapter(&res) {
        return;
    }
    assert!(res.status.success(), "{stderr}");
    assert_eq!(gif_frames(&out.join("episode.gif")), (32, 32, 4));
}

#[test]
fn a_link_obs_checkpoint_drives_the_episode_on_its_own_observation() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let opts = experiments::tasks::EnvOptions {
        link_obs: true,
        ..experiments::tasks::EnvOptions::PAPER
    };
    experiments::tasks::tiny_sac_run_with(origami_sim::Task::KnifeA, "gt", opts, &run).unwrap();
    let r = run.to_str().unwrap();
    // Told to leave the links out, the observation is 8 values short (two links, four each):
    // refused by name, with the flag the run was trained with, before anything is drawn.
    let plain = dir.path().join("plain");
    let res = render_episode(&[
        "--task",
        "knife-a",
        "--policy",
        r,
        "--link-obs=false",
        "--out",
        plain.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--link-obs=true"), "{stderr}");
    assert!(!plain.exists());
    // Left to the checkpoint, it observes the links it was trained on.
    let out = dir.path().join("ep");
    let res = render_episode(&[
        "--task",
        "knife-a",
        "--policy",
        r,
        "--out",
        out.to_str().unwrap(),
        "--size",
        "32",
        "--max-steps",
        "2",
    ]);
    let stderr = String::from_utf8_lossy(&res.stderr);
    if no_adapter(&res) {
        return;
    }
    assert!(res.status.success(), "{stderr}");
    assert_eq!(gif_frames(&out.join("episode.gif")), (32, 32, 3));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("episode.json")).unwrap()).unwrap();
    assert_eq!(summary["obs"], "gt");
}

#[test]
fn a_shorter_episode_drawn_over_a_longer_one_leaves_only_its_own_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ep");
    let o = out.to_str().unwrap();
    let episode = |steps: &str| {
        render_episode(&[
            "--task",
            "ruler",
            "--policy",
            "scripted",
            "--out",
            o,
            "--size",
            "32",
            "--max-steps",
            steps,
        ])
    };
    let r = episode("6");
    if no_adapter(&r) {
        return;
    }
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // The user's own files in the folder, one of them named like a frame but not one.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    std::fs::write(out.join("frame_12.png"), "mine").unwrap();
    let r = episode("2");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "episode.gif",
            "episode.json",
            "frame_0000.png",
            "frame_0001.png",
            "frame_0002.png",
            "frame_12.png",
            "goal.png",
            "notes.txt"
        ]
    );
    assert_eq!(
        std::fs::read_to_string(out.join("frame_12.png")).unwrap(),
        "mine"
    );
    // A folder of someone else's numbered pictures (no episode.json of ours) keeps them all;
    // the episode's own frames overwrite theirs of the same name.
    std::fs::remove_file(out.join("episode.json")).unwrap();
    for i in 3..6 {
        std::fs::write(out.join(format!("frame_{i:04}.png")), "theirs").unwrap();
    }
    let r = episode("2");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for i in 3..6 {
        assert_eq!(
            std::fs::read_to_string(out.join(format!("frame_{i:04}.png"))).unwrap(),
            "theirs"
        );
    }
}

#[test]
fn an_output_path_that_is_a_file_is_refused_before_the_episode_is_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("afile");
    std::fs::write(&file, "mine").unwrap();
    let r = render_episode(&[
        "--task",
        "ruler",
        "--policy",
        "scripted",
        "--out",
        file.to_str().unwrap(),
        "--size",
        "32",
    ]);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("afile") && stderr.contains("is a file"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
}

/// The names and contents (None for a folder) of everything in `dir`, scratch files included.
fn snapshot(dir: &Path) -> Vec<(String, Option<Vec<u8>>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            let bytes = std::fs::read(dir.join(&name)).ok();
            (name, bytes)
        })
        .collect();
    v.sort();
    v
}

/// The frames, goal view, GIF and summary go out together: a frame's path taken by a folder
/// leaves the folder as it was, in a new folder (frame_0000 and frame_0001 used to be left)
/// and over an earlier episode (whose frames, GIF and summary stay as they were); a fixed
/// output taken by a folder is refused before the episode is drawn.
#[test]
fn an_episode_that_cannot_write_a_frame_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let episode = |out: &Path, seed: &str| {
        render_episode(&[
            "--task",
            "ruler",
            "--policy",
            "random",
            "--out",
            out.to_str().unwrap(),
            "--size",
            "32",
            "--max-steps",
            "4",
            "--seed",
            seed,
        ])
    };
    let fresh = dir.path().join("fresh");
    std::fs::create_dir_all(fresh.join("frame_0002.png")).unwrap();
    let r = episode(&fresh, "1");
    if no_adapter(&r) {
        return;
    }
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{stderr}");
    // The graphics stack may warn on its own (lavapipe without XDG_RUNTIME_DIR).
    let ours = stderr.lines().filter(|l| !l.contains("XDG_RUNTIME_DIR"));
    assert!(
        stderr.contains("frame_0002.png") && ours.count() == 1,
        "{stderr}"
    );
    assert_eq!(snapshot(&fresh), [("frame_0002.png".to_string(), None)]);

    let old = dir.path().join("old");
    let r = episode(&old, "1");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    std::fs::remove_file(old.join("frame_0003.png")).unwrap();
    std::fs::create_dir(old.join("frame_0003.png")).unwrap();
    let before = snapshot(&old);
    let r = episode(&old, "2");
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{stderr}");
    assert!(snapshot(&old) == before, "{stderr}");

    std::fs::create_dir(fresh.join("episode.gif")).unwrap();
    let t0 = std::time::Instant::now();
    let r = render_episode(&[
        "--task",
        "ruler",
        "--policy",
        "random",
        "--out",
        fresh.to_str().unwrap(),
        "--size",
        "32",
    ]);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("episode.gif"), "{stderr}");
    assert!(
        t0.elapsed().as_secs() < 30,
        "refused only after drawing the episode"
    );
    assert_eq!(snapshot(&fresh).len(), 2);
}
