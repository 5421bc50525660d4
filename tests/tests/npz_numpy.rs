//! Cross-check of the `.npz` tracks format (FORMATS.md §1) against NumPy itself: archives
//! NumPy writes (every dtype, order, byte order and compression the contract allows) read
//! back as NumPy says they hold, archives origami writes load in NumPy with the same values,
//! and broken archives give a BadFile error that names the key.

use origami_core::npz::{read_tracks, read_tracks2d, write_tracks, write_tracks2d};
use origami_core::{OrigamiError, Tracks, tracks2d::Tracks2d};
use serde_json::Value;
use std::path::Path;
use tests::python::run_json_args;

/// Writes the fixtures into argv[1] and prints, for the good ones, what they hold.
const WRITE_FIXTURES: &str = r#"
import sys, json, zipfile, io, struct
import numpy as np
d = sys.argv[1]

def bits(x):
    # The f64 bit pattern: JSON readers need not round decimals back to the same double.
    return struct.unpack("<Q", struct.pack("<d", float(x)))[0]

T, N = 4, 5
pts = (np.arange(T * N * 3) * 0.01 - 0.3).reshape(T, N, 3)
vis = (np.arange(T * N) % 3 != 0).reshape(T, N)
ts = np.arange(T) / 30.0 + 100.0

def report(p, v, t):
    p = np.asarray(p, dtype=np.float64)
    v = np.asarray(v).astype(bool)
    rows = [[[bits(c) for c in p[f, i]] if v[f, i] else None for i in range(p.shape[1])]
            for f in range(p.shape[0])]
    return {"points": rows, "visible": v.tolist(),
            "timestamps": None if t is None else [bits(x) for x in t]}

out = {}
# float32 + uint8, compressed, NaN where invisible.
a = pts.astype(np.float32); a[~vis] = np.nan
np.savez_compressed(f"{d}/a.npz", points=a, visible=vis.astype(np.uint8), timestamps=ts)
out["a"] = report(a, vis, ts)
# float64 + bool, stored, Fortran order, garbage where invisible.
b = np.asfortranarray(pts.copy()); b[~vis] = 1e30
assert np.isfortran(b)
np.savez(f"{d}/b.npz", points=b, visible=np.asfortranarray(vis), timestamps=ts)
out["b"] = report(b, vis, ts)
# big-endian float32, a 0/255 uint8 mask, no timestamps.
c = pts.astype(">f4")
np.savez(f"{d}/c.npz", points=c, visible=(vis * 255).astype(np.uint8))
out["c"] = report(c, vis, None)
# 2D tracks as a point tracker writes them.
uv = (np.arange(T * N * 2).reshape(T, N, 2) * 1.25 + 3.0).astype(np.float32)
np.savez_compressed(f"{d}/t2d.npz", tracks=uv, visible=vis)
out["t2d"] = {"tracks": [[[bits(x) for x in uv[f, i]] for i in range(N)] for f in range(T)],
              "visible": vis.tolist()}

# Broken ones.
np.savez(f"{d}/missing.npz", points=pts)
np.savez(f"{d}/shape.npz", points=pts[:, :, :2], visible=vis)
np.savez(f"{d}/dtype.npz", points=np.zeros((T, N, 3), dtype=np.int64), visible=vis)
np.savez(f"{d}/vdtype.npz", points=pts, visible=vis.astype(np.float64))
np.savez(f"{d}/vshape.npz", points=pts, visible=np.ones((T, N + 1), dtype=bool))
np.savez(f"{d}/tshape.npz", points=pts, visible=vis, timestamps=np.zeros(T + 1))
nan = pts.copy(); nan[2, 3, 1] = np.nan
vis_all = np.ones((T, N), dtype=bool)
np.savez(f"{d}/nan.npz", points=nan, visible=vis_all)
buf = io.BytesIO(); np.save(buf, pts)
with zipfile.ZipFile(f"{d}/short_member.npz", "w") as z:
    z.writestr("points.npy", buf.getvalue()[:300])
    vb = io.BytesIO(); np.save(vb, vis); z.writestr("visible.npy", vb.getvalue())
print(json.dumps(out))
"#;

/// Loads the archive written by origami and reports what NumPy sees.
const LOAD: &str = r#"
import sys, json, struct
import numpy as np
z = np.load(sys.argv[1])

def value(x):
    # NaN as null, floats as their f64 bit pattern (exact through JSON), bools as they are.
    if isinstance(x, float):
        return None if x != x else struct.unpack("<Q", struct.pack("<d", x))[0]
    return x

out = {"keys": sorted(z.files)}
for k in z.files:
    a = z[k]
    out[k] = {"dtype": a.dtype.str, "shape": list(a.shape),
              "values": [value(x) for x in a.ravel().tolist()]}
if "visible" in z.files and "points" in z.files:
    out["invisible_all_nan"] = bool(np.isnan(z["points"][~z["visible"]]).all())
print(json.dumps(out))
"#;

/// Decodes a list of f64 bit patterns (how the scripts pass floats exactly through JSON).
fn f64s(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(f64_bits).collect()
}

fn f64_bits(v: &Value) -> f64 {
    f64::from_bits(v.as_u64().unwrap_or_else(|| panic!("not f64 bits: {v}")))
}

/// Checks that `tracks` holds what NumPy reported (points where visible, the mask, times).
fn assert_matches(tracks: &Tracks, expected: &Value, name: &str) {
    let rows = expected["points"].as_array().unwrap();
    assert_eq!(tracks.num_frames(), rows.len(), "{name}");
    for (t, row) in rows.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(tracks.num_points(), row.len(), "{name}");
        for (i, p) in row.iter().enumerate() {
            let seen = expected["visible"][t][i].as_bool().unwrap();
            assert_eq!(tracks.is_visible(t, i), seen, "{name} visible[{t}][{i}]");
            if seen {
                assert_eq!(
                    tracks.point(t, i).to_vec(),
                    f64s(p),
                    "{name} points[{t}][{i}]"
                );
            }
        }
    }
    match &expected["timestamps"] {
        Value::Null => assert!(tracks.timestamps.is_none(), "{name}"),
        ts => assert_eq!(tracks.timestamps.as_deref(), Some(&f64s(ts)[..]), "{name}"),
    }
}

/// The error of reading `file` must be a BadFile naming the file and `key`, saying `what`.
fn assert_bad(dir: &Path, file: &str, key: Option<&str>, what: &str) {
    let path = dir.join(file);
    let err = read_tracks(&path).expect_err(file);
    let text = err.to_string();
    match &err {
        OrigamiError::BadFile {
            path: p, key: k, ..
        } => {
            assert_eq!(p, &path, "{text}");
            assert_eq!(k.as_deref(), key, "{text}");
        }
        other => panic!("{file}: expected BadFile, got {other:?}"),
    }
    assert!(text.contains(file) && text.contains(what), "{file}: {text}");
}

#[test]
fn numpy_archives_read_as_numpy_sees_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let Some(expected) = run_json_args(WRITE_FIXTURES, &[d]) else {
        return;
    };
    for name in ["a", "b", "c"] {
        let tracks = read_tracks(&dir.path().join(format!("{name}.npz"))).unwrap();
        assert_matches(&tracks, &expected[name], name);
    }
    let t2d = read_tracks2d(&dir.path().join("t2d.npz")).unwrap();
    let e = &expected["t2d"];
    for t in 0..4 {
        for i in 0..5 {
            assert_eq!(t2d.uv(t, i).to_vec(), f64s(&e["tracks"][t][i]));
            assert_eq!(t2d.is_visible(t, i), e["visible"][t][i].as_bool().unwrap());
        }
    }

    assert_bad(dir.path(), "missing.npz", Some("visible"), "missing array");
    assert_bad(dir.path(), "shape.npz", Some("points"), "shape (4, 5, 2)");
    assert_bad(dir.path(), "dtype.npz", Some("points"), "'<i8'");
    assert_bad(dir.path(), "vdtype.npz", Some("visible"), "'<f8'");
    assert_bad(dir.path(), "vshape.npz", Some("visible"), "(4, 6)");
    assert_bad(dir.path(), "tshape.npz", Some("timestamps"), "(5,)");
    assert_bad(dir.path(), "nan.npz", Some("points"), "point 3 at frame 2");
    assert_bad(dir.path(), "short_member.npz", Some("points"), "truncated");

    // A byte flipped inside the stored points data: the member's CRC no longer matches.
    let mut bytes = std::fs::read(dir.path().join("b.npz")).unwrap();
    let magic = bytes.windows(6).position(|w| w == b"\x93NUMPY").unwrap();
    bytes[magic + 200] ^= 0x55;
    std::fs::write(dir.path().join("corrupt.npz"), &bytes).unwrap();
    assert_bad(dir.path(), "corrupt.npz", Some("points"), "corrupt");
    // Cut short, the archive loses its central directory: no key can be named, the file is.
    let bytes = std::fs::read(dir.path().join("a.npz")).unwrap();
    std::fs::write(dir.path().join("cut.npz"), &bytes[..bytes.len() / 2]).unwrap();
    assert_bad(dir.path(), "cut.npz", None, "truncated");
    std::fs::write(dir.path().join("text.npz"), "points = [1, 2, 3]").unwrap();
    assert_bad(dir.path(), "text.npz", None, "not a readable .npz");
    assert_bad(dir.path(), "absent.npz", None, "cannot open");
}

#[test]
fn origami_archives_load_in_numpy() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.npz");
    let (t, n) = (3, 4);
    let points: Vec<[f64; 3]> = (0..t * n)
        .map(|k| [k as f64 / 3.0, -0.1 * k as f64, 0.5 + 1e-9 * k as f64])
        .collect();
    let visible: Vec<bool> = (0..t * n).map(|k| k % 4 != 1).collect();
    let mut tracks = Tracks::new(t, n, points.clone(), visible.clone()).unwrap();
    tracks.timestamps = Some(vec![0.0, 0.5, 1.25]);
    write_tracks(&path, &tracks).unwrap();
    let Some(got) = run_json_args(LOAD, &[path.to_str().unwrap()]) else {
        return;
    };
    assert_eq!(
        got["keys"],
        serde_json::json!(["points", "timestamps", "visible"])
    );
    assert_eq!(got["points"]["dtype"], "<f8");
    assert_eq!(got["points"]["shape"], serde_json::json!([3, 4, 3]));
    assert_eq!(got["visible"]["dtype"], "|b1");
    assert_eq!(got["visible"]["shape"], serde_json::json!([3, 4]));
    assert_eq!(got["timestamps"]["dtype"], "<f8");
    assert_eq!(f64s(&got["timestamps"]["values"]), vec![0.0, 0.5, 1.25]);
    assert_eq!(got["invisible_all_nan"], true);
    let values = got["points"]["values"].as_array().unwrap();
    for (k, (p, &v)) in points.iter().zip(&visible).enumerate() {
        assert_eq!(got["visible"]["values"][k], v);
        for a in 0..3 {
            let x = &values[k * 3 + a];
            if v {
                assert_eq!(f64_bits(x), p[a], "points.ravel()[{}]", k * 3 + a);
            } else {
                assert!(x.is_null(), "invisible entries are NaN");
            }
        }
    }

    let path2d = dir.path().join("t2d.npz");
    let uv: Vec<[f64; 2]> = (0..t * n)
        .map(|k| [k as f64 + 0.25, 2.0 * k as f64])
        .collect();
    write_tracks2d(
        &path2d,
        &Tracks2d::new(t, n, uv.clone(), visible.clone()).unwrap(),
    )
    .unwrap();
    let got = run_json_args(LOAD, &[path2d.to_str().unwrap()]).unwrap();
    assert_eq!(got["keys"], serde_json::json!(["tracks", "visible"]));
    assert_eq!(got["tracks"]["shape"], serde_json::json!([3, 4, 2]));
    let values = got["tracks"]["values"].as_array().unwrap();
    for (k, &v) in visible.iter().enumerate() {
        if v {
            assert_eq!(f64_bits(&values[2 * k]), uv[k][0]);
            assert_eq!(f64_bits(&values[2 * k + 1]), uv[k][1]);
        } else {
            assert!(values[2 * k].is_null() && values[2 * k + 1].is_null());
        }
    }
}
