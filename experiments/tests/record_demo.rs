//! `record_demo --raw` end to end: the depth PNGs and 2D tracks it writes go through
//! `origami lift` and `origami discover`, and the recorded demo through `origami discover`;
//! the models are scored against the simulator's truth.json: the ruler's two hinges and the
//! knife's slide, ARI >= 0.8 (lifted ruler demos, seeds 0-4: 0.84-1.00; the outline points
//! that the pixel grid puts on the table in some frames are left unassigned), axes within 2
//! degrees and pivots within 5 mm (PERCEPTION.md's bounds for a moderate sensor; measured at
//! most 1.2 degrees and 1.2 mm). Bad input exits 2 with one line naming the problem and leaves
//! no output.

use std::process::Command;

fn run(bin: &str, args: &[&str]) -> std::process::Output {
    Command::new(bin).args(args).output().unwrap()
}

#[test]
fn raw_recording_lifts_and_discovers_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let o = out.to_str().unwrap();
    let rec = env!("CARGO_BIN_EXE_record_demo");
    let origami = env!("CARGO_BIN_EXE_origami");
    let r = run(
        rec,
        &[
            "--task", "ruler", "--seed", "1", "--out", o, "--raw", "--t", "250", "--m", "10",
        ],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for f in [
        "demo.npz",
        "test.npz",
        "truth.json",
        "intrinsics.json",
        "tracks2d.npz",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert_eq!(std::fs::read_dir(out.join("depth")).unwrap().count(), 250);
    let lifted = lift(origami, &out);
    let lifted_tracks = origami_core::npz::read_tracks(&lifted).unwrap();
    let demo = origami_core::npz::read_tracks(&out.join("demo.npz")).unwrap();
    assert_eq!(lifted_tracks.num_points(), demo.num_points());
    // The lifted points agree with the recorder's own lifting where both see them.
    let mut close = 0;
    let mut both = 0;
    for k in 0..demo.visible().len() {
        if demo.visible()[k] && lifted_tracks.visible()[k] {
            both += 1;
            let (a, b) = (demo.points()[k], lifted_tracks.points()[k]);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            if d < 0.005 {
                close += 1;
            }
        }
    }
    assert!(
        both > demo.visible().len() / 2 && close as f64 > 0.9 * both as f64,
        "{close} of {both}"
    );
    // Both the lifted demo and the recorder's own lifting must find the ruler's two hinges,
    // scored against truth.json.
    for (input, model) in [(&lifted, "m1.json"), (&out.join("demo.npz"), "m2.json")] {
        let s = discover_and_score(origami, &out, input, model);
        check_scores(&s, "revolute", 2, 0.8, &format!("{input:?}"));
    }
}

/// `origami lift` on a `record_demo --raw` directory: the path of the lifted tracks.
fn lift(origami: &str, out: &std::path::Path) -> std::path::PathBuf {
    let lifted = out.join("lifted.npz");
    let r = run(
        origami,
        &[
            "lift",
            out.join("tracks2d.npz").to_str().unwrap(),
            "--depth",
            out.join("depth").to_str().unwrap(),
            "--intrinsics",
            out.join("intrinsics.json").to_str().unwrap(),
            "--out",
            lifted.to_str().unwrap(),
        ],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    lifted
}

/// `origami discover` on `input`, the model scored against the recording's truth.json with
/// q estimated on its test.npz (as `origami demo` scores).
fn discover_and_score(
    origami: &str,
    out: &std::path::Path,
    input: &std::path::Path,
    model: &str,
) -> origami_core::metrics::Scores {
    let m = out.join(model);
    let r = run(
        origami,
        &[
            "discover",
            input.to_str().unwrap(),
            "--out",
            m.to_str().unwrap(),
        ],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let model = origami_core::KinematicModel::load(&m).unwrap();
    let truth = origami_core::truth::Truth::load(&out.join("truth.json")).unwrap();
    let test = origami_core::npz::read_tracks(&out.join("test.npz")).unwrap();
    let (q, valid) = origami_core::estimator::OnlineEstimator::new(&model)
        .unwrap()
        .estimate_tracks(&test)
        .unwrap();
    origami_core::metrics::score(&model, &truth, &q, &valid, &Default::default()).unwrap()
}

/// Right links, topology and joint types, ARI >= `min_ari`, axes within 2 degrees and
/// pivots within 5 mm (PERCEPTION.md's bounds for a moderate sensor).
fn check_scores(
    s: &origami_core::metrics::Scores,
    kind: &str,
    joints: usize,
    min_ari: f64,
    what: &str,
) {
    assert!(
        s.links_right && s.topology_right && s.joints.len() == joints,
        "{what}: {} links, topology {}",
        s.links_est,
        s.topology_right
    );
    assert!(s.ari >= min_ari, "{what}: ARI {}", s.ari);
    for j in &s.joints {
        assert!(
            j.type_correct,
            "{what}: joint {} is not {kind}",
            j.true_joint
        );
        let dir = j.axis_dir_err_deg.unwrap();
        assert!(
            dir <= 2.0,
            "{what}: joint {} axis off by {dir} deg",
            j.true_joint
        );
        if let Some(mm) = j.axis_pos_err_mm {
            assert!(
                mm <= 5.0,
                "{what}: joint {} pivot off by {mm} mm",
                j.true_joint
            );
        }
    }
}

#[test]
fn raw_knife_recording_lifts_to_one_slide() {
    // Seed 1 split into a second, depth-only "slide" of the blade's outline points before
    // merging learnt that motion along the viewing rays alone is a lifting error.
    for seed in ["0", "1"] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("rec");
        let o = out.to_str().unwrap();
        let (rec, origami) = (
            env!("CARGO_BIN_EXE_record_demo"),
            env!("CARGO_BIN_EXE_origami"),
        );
        let r = run(
            rec,
            &[
                "--task", "knife-a", "--seed", seed, "--out", o, "--raw", "--m", "20",
            ],
        );
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let lifted = lift(origami, &out);
        let s = discover_and_score(origami, &out, &lifted, "m.json");
        check_scores(
            &s,
            "prismatic",
            1,
            0.8,
            &format!("lifted knife-a seed {seed}"),
        );
    }
}

#[test]
fn bad_input_exits_2_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let rec = env!("CARGO_BIN_EXE_record_demo");
    let r = run(rec, &["--task", "spoon", "--out", out.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("spoon") && err.lines().count() == 1, "{err}");
    assert!(!out.exists());
    let cfg = dir.path().join("scene.json");
    std::fs::write(
        &cfg,
        r#"{"camera": {"eye_m": [0.2, 0.0, 0.0], "target_m": [0.2, 0.0, 0.0]}}"#,
    )
    .unwrap();
    let r = run(
        rec,
        &[
            "--task",
            "ruler",
            "--out",
            out.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    assert_eq!(
        r.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(String::from_utf8_lossy(&r.stderr).contains("scene.json"));
    assert!(!out.exists());
}

#[test]
fn a_shorter_raw_recording_over_a_longer_one_still_lifts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let o = out.to_str().unwrap();
    let rec = env!("CARGO_BIN_EXE_record_demo");
    let record = |t: &str| {
        let r = run(
            rec,
            &[
                "--task", "ruler", "--seed", "2", "--out", o, "--raw", "--t", t, "--n", "128",
                "--m", "3",
            ],
        );
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    };
    record("40");
    std::fs::write(out.join("depth").join("notes.txt"), "mine").unwrap();
    record("30");
    let mut pngs: Vec<String> = std::fs::read_dir(out.join("depth"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    pngs.sort();
    let want: Vec<String> = (0..30).map(|t| format!("{t:06}.png")).collect();
    assert_eq!(pngs, want);
    assert_eq!(
        std::fs::read_to_string(out.join("depth").join("notes.txt")).unwrap(),
        "mine"
    );
    // The 30 depth frames fit the new 2D tracks: lift takes them.
    let lifted =
        origami_core::npz::read_tracks(&lift(env!("CARGO_BIN_EXE_origami"), &out)).unwrap();
    assert_eq!(lifted.num_frames(), 30);
}

/// The names in `dir`, sorted (hidden scratch files included).
fn listing(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A recording that fails part-way through its files (here a depth frame's path taken by a
/// folder, found once the recording is done) leaves the old recording whole: the same
/// demo.npz, test.npz, truth.json, tracks2d.npz and depth frames, and no scratch files. It
/// used to replace the first four and then fail in depth/.
#[test]
fn a_recording_that_fails_part_way_keeps_the_old_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let o = out.to_str().unwrap();
    let rec = env!("CARGO_BIN_EXE_record_demo");
    let record = |seed: &str| {
        run(
            rec,
            &[
                "--task", "ruler", "--seed", seed, "--out", o, "--raw", "--t", "30", "--n", "128",
                "--m", "3",
            ],
        )
    };
    let r = record("1");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let depth = out.join("depth");
    std::fs::remove_file(depth.join("000005.png")).unwrap();
    std::fs::create_dir(depth.join("000005.png")).unwrap();
    let snapshot = |d: &std::path::Path| -> Vec<(String, Option<Vec<u8>>)> {
        listing(d)
            .into_iter()
            .map(|n| {
                let bytes = std::fs::read(d.join(&n)).ok();
                (n, bytes)
            })
            .collect()
    };
    let (top, frames) = (snapshot(&out), snapshot(&depth));
    let r = record("2");
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("000005.png") && err.lines().count() == 1,
        "{err}"
    );
    assert!(snapshot(&out) == top, "{:?}", listing(&out));
    assert!(snapshot(&depth) == frames, "{:?}", listing(&depth));
}
