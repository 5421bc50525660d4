//! `record_demo --raw` end to end: the depth PNGs and 2D tracks it writes go through
//! `origami lift` and `origami discover`, and the recorded demo through `origami discover`;
//! bad input exits 2 with one line naming the problem and leaves no output.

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
    // The lifted demo (5 x 5 depth windows on a 4 mm thin ruler) must discover a
    // model (it over-segments today: 6 joints, see PERCEPTION.md); the recorder's own lifting
    // must find the true two hinges.
    for (input, model, joints) in [
        (&lifted, "m1.json", 1..=10),
        (&out.join("demo.npz"), "m2.json", 2..=2),
    ] {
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
        assert!(
            joints.contains(&model.joints.len()),
            "{input:?}: {} joints",
            model.joints.len()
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
