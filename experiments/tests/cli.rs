//! The `origami` and `perf` command lines, run as a user would (through CARGO_BIN_EXE_*), on
//! files the generator writes.

mod common;

use common::run_within;
use std::path::Path;
use std::process::{Command, Output};

fn origami(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_origami"))
        .args(args)
        .output()
        .expect("run origami")
}

/// Fails the test with the command's stderr unless it exited 0.
fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn generate(dir: &Path, kind: &str) {
    let out = origami(&[
        "generate",
        "--kind",
        kind,
        "--seed",
        "3",
        "--n",
        "128",
        "--m",
        "20",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_ok(&out);
}

#[test]
fn generate_discover_estimate_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    generate(d, "ruler");
    let truth = json(&d.join("truth.json"));
    assert_eq!(truth["N"], 128);
    assert_eq!(truth["T"], 250);
    assert_eq!(truth["M"], 20);
    assert_eq!(truth["joints"].as_array().unwrap().len(), 2);

    let model = d.join("model.json");
    let urdf = d.join("ruler.urdf");
    let out = origami(&[
        "discover",
        d.join("demo.npz").to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--urdf",
        urdf.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert_ok(&out);
    let m = json(&model);
    assert_eq!(m["format"], "origami-model/1");
    assert_eq!(m["links"].as_array().unwrap().len(), 3, "{m}");
    assert!(
        m["joints"]
            .as_array()
            .unwrap()
            .iter()
            .all(|j| j["type"] == "revolute")
    );
    let robot = urdf_rs::read_file(&urdf).unwrap();
    assert_eq!(robot.links.len(), 3);
    assert_eq!(robot.joints.len(), 2);
    assert!(
        robot
            .joints
            .iter()
            .all(|j| matches!(j.joint_type, urdf_rs::JointType::Revolute))
    );

    let q = d.join("q.json");
    let out = origami(&[
        "estimate",
        model.to_str().unwrap(),
        d.join("test.npz").to_str().unwrap(),
        "--out",
        q.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let q = json(&q);
    assert_eq!(q["format"], "origami-q/1");
    let rows = q["q"].as_array().unwrap();
    let valid = q["valid"].as_array().unwrap();
    assert_eq!(rows.len(), 20);
    assert_eq!(valid.len(), 20);
    // A joint left out is null exactly where valid_joints says so, and valid[t] is their and.
    let valid_joints = q["valid_joints"].as_array();
    for (t, row) in rows.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 2);
        let ok: Vec<bool> = match valid_joints {
            Some(v) => v[t]
                .as_array()
                .unwrap()
                .iter()
                .map(|b| b.as_bool().unwrap())
                .collect(),
            None => vec![valid[t].as_bool().unwrap(); 2],
        };
        for (x, ok) in row.iter().zip(&ok) {
            assert_eq!(x.is_null(), !ok, "frame {t}: {row:?}");
        }
        assert_eq!(valid[t].as_bool().unwrap(), ok.iter().all(|&b| b));
    }
    // The values: each model joint follows one true hinge of test.npz, up to a sign and an
    // offset (FORMATS.md §4), within 3 degrees RMS.
    let true_q: Vec<Vec<f64>> = truth["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| {
            j["q_test"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    for j in 0..2 {
        let pairs: Vec<(f64, usize)> = rows
            .iter()
            .enumerate()
            .filter_map(|(t, r)| r[j].as_f64().map(|x| (x, t)))
            .collect();
        assert!(
            pairs.len() >= 15,
            "joint {j}: {} frames estimated",
            pairs.len()
        );
        let centred = |v: Vec<f64>| -> Vec<f64> {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            v.into_iter().map(|x| x - m).collect()
        };
        let est = centred(pairs.iter().map(|p| p.0).collect());
        let best = true_q
            .iter()
            .flat_map(|tq| {
                let tru = centred(pairs.iter().map(|p| tq[p.1]).collect());
                [1.0, -1.0].map(|sign| {
                    let sq: f64 = est
                        .iter()
                        .zip(&tru)
                        .map(|(e, t)| (e - sign * t).powi(2))
                        .sum();
                    (sq / est.len() as f64).sqrt()
                })
            })
            .fold(f64::INFINITY, f64::min);
        assert!(best < 3f64.to_radians(), "joint {j}: {best} rad RMS");
    }
}

#[test]
fn bad_input_exits_2_names_the_file_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.npz");
    std::fs::write(&bad, b"PK\x03\x04 not really a zip").unwrap();
    let model = dir.path().join("model.json");
    let out = origami(&[
        "discover",
        bad.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.npz"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!model.exists());

    let out = origami(&[
        "estimate",
        dir.path().join("missing.json").to_str().unwrap(),
        bad.to_str().unwrap(),
        "--out",
        "q.json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let out = origami(&[
        "generate",
        "--kind",
        "teapot",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let out = origami(&[
        "generate",
        "--kind",
        "ruler",
        "--n",
        "3",
        "--out",
        dir.path().join("g").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(!dir.path().join("g").join("demo.npz").exists());
}

#[test]
fn estimate_rejects_frames_of_another_mechanism() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    generate(&a, "knife");
    let model = dir.path().join("m.json");
    assert!(
        origami(&[
            "discover",
            a.join("demo.npz").to_str().unwrap(),
            "--out",
            model.to_str().unwrap()
        ])
        .status
        .success()
    );
    let b = dir.path().join("b");
    let out = origami(&[
        "generate",
        "--kind",
        "knife",
        "--n",
        "64",
        "--m",
        "5",
        "--out",
        b.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let q = dir.path().join("q.json");
    let out = origami(&[
        "estimate",
        model.to_str().unwrap(),
        b.join("test.npz").to_str().unwrap(),
        "--out",
        q.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("keypoints"));
    assert!(!q.exists());
}

#[test]
fn demo_prints_table_one_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let js = dir.path().join("demo.json");
    let out = origami(&[
        "demo",
        "--kind",
        "knife",
        "--seeds",
        "2",
        "--n",
        "128",
        "--json",
        js.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Segmentation ARI"), "{text}");
    assert!(text.contains("topology right: 2/2"), "{text}");
    let v = json(&js);
    assert_eq!(v[0]["kind"], "knife");
    assert_eq!(v[0]["scores"].as_array().unwrap().len(), 2);
}

#[test]
fn demo_fault_sweep_prints_one_scored_line_per_rate() {
    let out = origami(&[
        "demo", "--kind", "knife", "--seeds", "1", "--n", "96", "--fault", "swap", "--rates",
        "0,0.1",
    ]);
    assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    // rate | ARI | links right | topology right | axis dir rev | disp RMSE rev | pri (mm) | failed
    let rows: Vec<Vec<&str>> = text
        .lines()
        .filter(|l| !l.starts_with("=="))
        .map(|l| l.split('|').map(str::trim).collect())
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    for (row, rate) in rows.iter().zip(["0.00", "0.10"]) {
        assert_eq!(row.len(), 8, "{text}");
        assert_eq!(row[0], rate, "{text}");
        // The knife's one prismatic joint is found at both rates, its travel within 1 mm.
        assert_eq!((row[2], row[3], row[7]), ("1/1", "1/1", "0"), "{text}");
        assert!(row[6].parse::<f64>().unwrap() < 1.0, "{text}");
    }
    // Clean tracks segment exactly; swapped identities mix keypoints of the two links.
    let ari: Vec<f64> = rows.iter().map(|r| r[1].parse().unwrap()).collect();
    assert_eq!(ari[0], 1.0, "{text}");
    assert!(ari[1] < 0.95, "{text}");
}

#[test]
fn perf_json_has_the_core_keys() {
    let out = Command::new(env!("CARGO_BIN_EXE_perf"))
        .args(["--json", "--quick"])
        .output()
        .unwrap();
    assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["discovery_ms", "discovery_ms_all"] {
        assert!(v[key]["256"].as_f64().unwrap() > 0.0, "{key}");
        assert!(v[key]["1024"].as_f64().unwrap() > 0.0, "{key}");
    }
    assert!(v["online_us"].as_f64().unwrap() > 0.0);
    assert!(v["ik_us"].as_f64().unwrap() > 0.0);
    assert!(v["machine"]["cores"].as_u64().unwrap() >= 1);
}

#[test]
fn lift_back_projects_tracks_with_depth() {
    use origami_core::depth::DepthImage;
    use origami_core::tracks2d::Tracks2d;
    use origami_core::{Intrinsics, npz};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let k = Intrinsics::default_256();
    origami_core::fsutil::write_json_atomic(&d.join("K.json"), &k).unwrap();
    std::fs::create_dir_all(d.join("depth")).unwrap();
    let (nt, n) = (12, 10);
    for t in 0..nt {
        // A plane at 0.5 m, with the frame number in millimetres added so frames differ.
        let img = DepthImage::new(256, 256, vec![500 + t as u16; 256 * 256]).unwrap();
        img.write(&d.join("depth").join(format!("{t:04}.png")))
            .unwrap();
    }
    let uv: Vec<[f64; 2]> = (0..nt * n)
        .map(|k| [40.0 + 15.0 * (k % n) as f64, 60.0 + (k / n) as f64])
        .collect();
    let mut vis = vec![true; nt * n];
    vis[3] = false;
    npz::write_tracks2d(
        &d.join("t2.npz"),
        &Tracks2d::new(nt, n, uv.clone(), vis).unwrap(),
    )
    .unwrap();
    let out = d.join("demo.npz");
    let status = origami(&[
        "lift",
        d.join("t2.npz").to_str().unwrap(),
        "--depth",
        d.join("depth").to_str().unwrap(),
        "--intrinsics",
        d.join("K.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let tracks = npz::read_tracks(&out).unwrap();
    assert_eq!((tracks.num_frames(), tracks.num_points()), (nt, n));
    assert!(!tracks.is_visible(0, 3));
    for t in 0..nt {
        let z = 0.5 + t as f64 * 0.001;
        // The pinhole model of FORMATS.md's OpenCV camera frame.
        let [u, v] = uv[t * n + 5];
        let want = [(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z];
        let got = tracks.point(t, 5);
        for a in 0..3 {
            assert!(
                (want[a] - got[a]).abs() < 1e-9,
                "frame {t}: {got:?} vs {want:?}"
            );
        }
    }
    // A depth folder with a frame missing is bad input: exit 2, nothing written.
    std::fs::remove_file(d.join("depth").join("0003.png")).unwrap();
    let out2 = d.join("demo2.npz");
    let r = origami(&[
        "lift",
        d.join("t2.npz").to_str().unwrap(),
        "--depth",
        d.join("depth").to_str().unwrap(),
        "--intrinsics",
        d.join("K.json").to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    assert_eq!(
        r.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(!out2.exists());
}

#[test]
fn discover_writes_the_figures_and_a_bad_intrinsics_file_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    generate(d, "ruler");
    let demo = d.join("demo.npz");
    let figs = d.join("figs");
    let out = origami(&[
        "discover",
        demo.to_str().unwrap(),
        "--out",
        d.join("model.json").to_str().unwrap(),
        "--figures",
        figs.to_str().unwrap(),
    ]);
    assert_ok(&out);
    // 128 keypoints at 4 px a cell: the matrix is 512 px; the figures decode as RGB PNGs.
    for name in ["mad.png", "affinity.png", "keypoints.png"] {
        let img = origami_core::image::RgbImage::read_png(&figs.join(name)).unwrap();
        assert!(
            img.width >= 512 && img.height >= 512,
            "{name}: {}x{}",
            img.width,
            img.height
        );
    }

    let bad = d.join("bad_k.json");
    std::fs::write(&bad, "{\"width\": 0}").unwrap();
    let model2 = d.join("model2.json");
    let out = origami(&[
        "discover",
        demo.to_str().unwrap(),
        "--out",
        model2.to_str().unwrap(),
        "--figures",
        d.join("figs2").to_str().unwrap(),
        "--intrinsics",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad_k.json"), "{err}");
    assert!(!model2.exists() && !d.join("figs2").exists());
}

#[test]
fn demo_and_discover_refuse_a_bad_output_path_or_thread_count_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_origami");
    // 100000 seeds take hours: a scores file that cannot be written is refused first.
    let missing = dir.path().join("no-such-folder").join("s.json");
    let out = run_within(
        bin,
        &[
            "demo",
            "--seeds",
            "100000",
            "--json",
            missing.to_str().unwrap(),
        ],
        120,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("s.json"), "{err}");

    // One thread too many for the limit: refused by name, with the limit, for both commands.
    generate(dir.path(), "ruler");
    let model = dir.path().join("model.json");
    let demo = dir.path().join("demo.npz");
    for args in [
        vec![
            "demo",
            "--seeds",
            "1",
            "--n",
            "32",
            "--t",
            "40",
            "--threads",
            "1025",
        ],
        vec![
            "discover",
            demo.to_str().unwrap(),
            "--out",
            model.to_str().unwrap(),
            "--threads",
            "1025",
        ],
    ] {
        let out = run_within(bin, &args, 120);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("--threads") && err.contains("1024"),
            "{args:?}: {err}"
        );
    }
    assert!(!model.exists());
    // The limit itself is taken.
    let out = origami(&[
        "discover",
        demo.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--threads",
        "1024",
    ]);
    assert_ok(&out);
}

/// `score` of the files the pipeline writes (generate, discover, estimate) gives what `demo`
/// scores for that seed in memory, field for field; files that do not belong together, and
/// an output path that cannot be written, are bad input with nothing written.
#[test]
fn score_of_the_pipelines_files_equals_demos_score_of_that_seed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = |p: &str| d.join(p).to_str().unwrap().to_owned();
    let ok = |out: Output| {
        assert_ok(&out);
        out
    };
    // Seed 1 of knife at 128 keypoints, as `demo --kind knife --n 128` makes it, with `extra`.
    let generate = |out: &str, extra: &[&str]| {
        let base = ["generate", "--kind", "knife", "--seed", "1", "--n", "128"];
        let out = s(out);
        ok(origami(&[&base[..], extra, &["--out", &out]].concat()))
    };
    generate("g", &[]);
    ok(origami(&[
        "discover",
        &s("g/demo.npz"),
        "--out",
        &s("m.json"),
        "--seed",
        "1",
    ]));
    ok(origami(&[
        "estimate",
        &s("m.json"),
        &s("g/test.npz"),
        "--out",
        &s("q.json"),
    ]));
    let out = ok(origami(&[
        "score",
        &s("m.json"),
        &s("q.json"),
        "--truth",
        &s("g/truth.json"),
        "--seed",
        "1",
        "--json",
        &s("s.json"),
    ]));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("Segmentation ARI") && text.contains("links right: 1/1"),
        "{text}"
    );
    ok(origami(&[
        "demo",
        "--kind",
        "knife",
        "--seeds",
        "2",
        "--n",
        "128",
        "--json",
        &s("d.json"),
    ]));
    assert_eq!(
        json(&d.join("s.json")),
        json(&d.join("d.json"))[0]["scores"][1]
    );

    // Estimates of another model (a joint's type changed), a truth of another test set, an
    // output folder that does not exist.
    let mut q = json(&d.join("q.json"));
    let t = q["joints"][0]["type"].as_str().unwrap().to_owned();
    q["joints"][0]["type"] = if t == "revolute" {
        "prismatic"
    } else {
        "revolute"
    }
    .into();
    std::fs::write(d.join("q_other.json"), q.to_string()).unwrap();
    generate("g20", &["--m", "20"]);
    for (q, truth, json_out, names) in [
        ("q_other.json", "g/truth.json", "s2.json", "q_other.json"),
        ("q.json", "g20/truth.json", "s2.json", "M = 20"),
        ("q.json", "g/truth.json", "no/s2.json", "no"),
    ] {
        let out = origami(&[
            "score",
            &s("m.json"),
            &s(q),
            "--truth",
            &s(truth),
            "--json",
            &s(json_out),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{q} {truth}: {err}");
        assert!(err.contains(names) && err.lines().count() == 1, "{err}");
        assert!(!d.join("s2.json").exists());
    }
}

#[test]
fn a_bad_command_line_is_one_line_exit_2_and_help_is_exit_0() {
    for (args, names) in [
        (vec!["discover"], vec!["--out", "<DEMO>"]),
        (
            vec!["discover", "d.npz", "--out", "m.json", "--bogus"],
            vec!["--bogus"],
        ),
        (
            vec!["generate", "--kind", "ruler", "--seed", "x"],
            vec!["--seed", "x"],
        ),
        (vec!["frob"], vec!["frob"]),
    ] {
        let out = origami(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.starts_with("origami: ") && err.contains("--help"),
            "{err}"
        );
        for n in names {
            assert!(err.contains(n), "{args:?}: {err}");
        }
        assert!(out.stdout.is_empty());
    }
    let out = origami(&["discover", "--help"]);
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("Usage"));
}

/// The names in `dir`, sorted (hidden scratch files included).
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// The bytes of every file in `dir` (not its subfolders), by name.
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    listing(dir)
        .into_iter()
        .filter(|n| dir.join(n).is_file())
        .map(|n| {
            let bytes = std::fs::read(dir.join(&n)).unwrap();
            (n, bytes)
        })
        .collect()
}

/// `discover --urdf --figures` writes its outputs all or nothing: a figure path taken by a
/// folder is refused before anything is written (the model used to be replaced and two
/// figures written first), and so is one file named for two outputs (the URDF used to
/// overwrite the model it was exported from).
#[test]
fn discover_refuses_an_unwritable_output_with_the_old_model_and_figures_kept() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    generate(d, "ruler");
    let demo = d.join("demo.npz");
    let model = d.join("model.json");
    let figs = d.join("figs");
    std::fs::create_dir(&figs).unwrap();
    std::fs::write(&model, "old model").unwrap();
    std::fs::write(figs.join("mad.png"), "old figure").unwrap();
    std::fs::create_dir(figs.join("keypoints.png")).unwrap();
    let (before, figs_before) = (contents(d), contents(&figs));
    let out = origami(&[
        "discover",
        demo.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--urdf",
        d.join("ruler.urdf").to_str().unwrap(),
        "--figures",
        figs.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("keypoints.png") && err.lines().count() == 1,
        "{err}"
    );
    assert_eq!(contents(d), before);
    assert_eq!(contents(&figs), figs_before);
    assert_eq!(listing(&figs), ["keypoints.png", "mad.png"]);

    // The model and its URDF given one path: refused, the old model kept, nothing new.
    let same = d.join(".").join("model.json");
    let out = origami(&[
        "discover",
        demo.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--urdf",
        same.to_str().unwrap(),
        "--figures",
        d.join("figs2").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("model.json") && err.lines().count() == 1,
        "{err}"
    );
    assert_eq!(contents(d), before);
    assert!(!d.join("figs2").exists(), "{:?}", listing(d));
}

/// `generate`'s four files go out together: a set that fails part-way (here one more file
/// staged with them that cannot be written, as a full disk would) leaves the old files whole,
/// never a new demo.npz beside an old truth.json; and a target taken by a folder is refused
/// with nothing written.
#[test]
fn generated_files_are_written_all_or_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    generate(d, "ruler");
    let before = contents(d);
    let g = origami_core::synth::generate(&origami_core::synth::GenerateConfig::new(
        origami_core::synth::MechanismKind::Knife,
        9,
    ))
    .unwrap();
    let mut outputs = origami_core::fsutil::OutputSet::new();
    experiments::cli::stage_generated(&mut outputs, d, &g.demo, &g.test, &g.truth, &g.intrinsics)
        .unwrap();
    let e = outputs
        .add_with(&d.join("extra.bin"), |_| {
            Err(std::io::Error::other("No space left on device"))
        })
        .unwrap_err();
    assert!(e.to_string().contains("extra.bin"), "{e}");
    drop(outputs);
    assert_eq!(contents(d), before, "the old files, and nothing else");

    let fresh = d.join("fresh");
    std::fs::create_dir(&fresh).unwrap();
    std::fs::create_dir(fresh.join("truth.json")).unwrap();
    let out = origami(&[
        "generate",
        "--kind",
        "ruler",
        "--n",
        "64",
        "--out",
        fresh.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("truth.json") && err.lines().count() == 1,
        "{err}"
    );
    assert_eq!(listing(&fresh), ["truth.json"]);
}

#[test]
fn one_file_for_two_outputs_and_an_empty_frames_file_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    generate(d, "ruler");
    let demo = d.join("demo.npz");
    let figs = d.join("figs");
    std::fs::create_dir(&figs).unwrap();
    // The model named as one of the figures: refused before discovery, nothing written.
    let clash = figs.join("mad.png");
    let out = origami(&[
        "discover",
        demo.to_str().unwrap(),
        "--out",
        clash.to_str().unwrap(),
        "--figures",
        figs.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("mad.png") && err.contains("two outputs") && err.lines().count() == 1,
        "{err}"
    );
    assert_eq!(std::fs::read_dir(&figs).unwrap().count(), 0);
    // A frames file of no frame: an error naming it, no q file.
    let model = d.join("model.json");
    assert_ok(&origami(&[
        "discover",
        demo.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ]));
    let n = origami_core::npz::read_tracks(&demo).unwrap().num_points();
    let empty = d.join("empty.npz");
    origami_core::npz::write_tracks(
        &empty,
        &origami_core::Tracks::new(0, n, vec![], vec![]).unwrap(),
    )
    .unwrap();
    let q = d.join("q.json");
    let out = origami(&[
        "estimate",
        model.to_str().unwrap(),
        empty.to_str().unwrap(),
        "--out",
        q.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("empty.npz") && err.contains("T = 0"), "{err}");
    assert!(!q.exists());
}
