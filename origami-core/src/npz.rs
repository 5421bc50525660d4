//! Keypoint tracks as NumPy `.npz` archives (FORMATS.md §1), read and written with `npyz`.
//!
//! Reading is liberal where NumPy users differ in habit (float32 or float64 points, bool or
//! uint8 masks, `np.savez` or `np.savez_compressed`, C or Fortran order, either byte order) and
//! strict where a wrong guess would corrupt the data (shapes, dtypes outside those, NaN where a
//! point is marked visible, truncated or corrupt members): every failure is a
//! [`OrigamiError::BadFile`] that names the file and the key. Writing produces what
//! `numpy.savez` would: stored members, float64 points with NaN where invisible, a bool mask.

use crate::error::{OrigamiError, Result};
use crate::fsutil;
use crate::tracks::Tracks;
use crate::tracks2d::Tracks2d;
use npyz::npz::{NpzArchive, NpzWriter};
use npyz::{DType, NpyFile, Order, TypeChar, WriterBuilder};
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Seek, Write};
use std::path::Path;
use zip::result::ZipError;
use zip::write::FileOptions;

type Archive = NpzArchive<BufReader<File>>;

/// The element types the formats allow, as read.
enum Data {
    F32(Vec<f32>),
    F64(Vec<f64>),
    Bool(Vec<bool>),
    U8(Vec<u8>),
}

/// One array of an archive, in C order whatever the file's order was.
struct Array {
    shape: Vec<usize>,
    dtype: String,
    data: Data,
}

/// Reads 3D keypoint tracks (`points`, `visible`, optional `timestamps`) from an `.npz` file.
pub fn read_tracks(path: &Path) -> Result<Tracks> {
    let mut ar = open(path)?;
    let (t, n, flat) = read_points_like(&mut ar, path, "points", 3)?;
    let visible = read_visible(&mut ar, path, t, n)?;
    let timestamps = read_timestamps(&mut ar, path, t)?;
    let points: Vec<[f64; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    check_visible_finite(path, "points", n, &flat, 3, &visible)?;
    let mut tracks = Tracks::new(t, n, points, visible)
        .map_err(|e| OrigamiError::bad_file(path, Some("points"), e.to_string()))?;
    tracks.timestamps = timestamps;
    Ok(tracks)
}

/// Reads 2D pixel tracks (`tracks` (T, N, 2), `visible`, optional `timestamps`) from an `.npz`.
pub fn read_tracks2d(path: &Path) -> Result<Tracks2d> {
    let mut ar = open(path)?;
    let (t, n, flat) = read_points_like(&mut ar, path, "tracks", 2)?;
    let visible = read_visible(&mut ar, path, t, n)?;
    let timestamps = read_timestamps(&mut ar, path, t)?;
    check_visible_finite(path, "tracks", n, &flat, 2, &visible)?;
    let uv: Vec<[f64; 2]> = flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
    let mut tracks = Tracks2d::new(t, n, uv, visible)
        .map_err(|e| OrigamiError::bad_file(path, Some("tracks"), e.to_string()))?;
    tracks.timestamps = timestamps;
    Ok(tracks)
}

/// Writes 3D tracks as `numpy.savez` would: float64 `points` (NaN where invisible), bool
/// `visible`, float64 `timestamps` when present. Atomic: the file is whole or untouched.
pub fn write_tracks(path: &Path, tracks: &Tracks) -> Result<()> {
    check_timestamps_len(tracks.timestamps.as_deref(), tracks.num_frames())?;
    write_archive(path, |npz| tracks_members(npz, tracks))
}

/// The members of a 3D tracks archive ([`write_tracks`]).
fn tracks_members<W: Write + Seek>(npz: &mut NpzWriter<W>, tracks: &Tracks) -> io::Result<()> {
    let (t, n) = (tracks.num_frames(), tracks.num_points());
    let points = tracks
        .points()
        .iter()
        .zip(tracks.visible())
        .flat_map(|(p, &v)| if v { *p } else { [f64::NAN; 3] });
    write_array(npz, "points", &[t, n, 3], points)?;
    write_array(npz, "visible", &[t, n], tracks.visible().iter().copied())?;
    if let Some(ts) = &tracks.timestamps {
        write_array(npz, "timestamps", &[t], ts.iter().copied())?;
    }
    Ok(())
}

/// Writes 2D pixel tracks (`tracks` float64 (T, N, 2) with NaN where invisible, bool `visible`,
/// `timestamps` when present), atomically; [`read_tracks2d`] and `numpy.load` read it back.
pub fn write_tracks2d(path: &Path, tracks: &Tracks2d) -> Result<()> {
    let (t, n) = (tracks.num_frames(), tracks.num_points());
    check_timestamps_len(tracks.timestamps.as_deref(), t)?;
    let uv = tracks
        .all_uv()
        .iter()
        .zip(tracks.visible())
        .flat_map(|(p, &v)| if v { *p } else { [f64::NAN; 2] });
    write_archive(path, |npz| {
        write_array(npz, "tracks", &[t, n, 2], uv)?;
        write_array(npz, "visible", &[t, n], tracks.visible().iter().copied())?;
        if let Some(ts) = &tracks.timestamps {
            write_array(npz, "timestamps", &[t], ts.iter().copied())?;
        }
        Ok(())
    })
}

fn check_timestamps_len(ts: Option<&[f64]>, t: usize) -> Result<()> {
    match ts {
        Some(ts) if ts.len() != t => Err(OrigamiError::invalid(format!(
            "timestamps has {} entries for {t} frames",
            ts.len()
        ))),
        _ => Ok(()),
    }
}

fn write_archive(
    path: &Path,
    fill: impl FnOnce(&mut NpzWriter<BufWriter<&mut File>>) -> io::Result<()>,
) -> Result<()> {
    fsutil::write_atomic_with(path, |f| write_npz(BufWriter::new(f), fill)?.flush())
}

/// Writes an archive of the members `fill` adds into `sink` and returns the sink. On an error
/// the zip writer is forgotten, not dropped: its `Drop` would try the central directory again
/// on the failed sink and print `ZipWriter drop failed` on stderr, a second message beside the
/// one error returned. What that leaks (the member list, the sink's buffer) is small.
fn write_npz<W: Write + Seek>(
    sink: W,
    fill: impl FnOnce(&mut NpzWriter<W>) -> io::Result<()>,
) -> io::Result<W> {
    let mut npz = NpzWriter::new(sink);
    // finish() writes the central directory; dropping would swallow its errors.
    let result = fill(&mut npz).and_then(|()| Ok(npz.zip_writer().finish()?));
    if result.is_err() {
        std::mem::forget(npz);
    }
    result
}

fn write_array<T: npyz::AutoSerialize, W: Write + Seek>(
    npz: &mut NpzWriter<W>,
    name: &str,
    shape: &[usize],
    items: impl IntoIterator<Item = T>,
) -> io::Result<()> {
    let count: usize = shape.iter().product();
    // Members past 4 GiB need zip64 headers, which zip refuses to add unless asked up front.
    let large = count.saturating_mul(std::mem::size_of::<T>()) > (u32::MAX / 2) as usize;
    // A fixed member time (zip's epoch, 1980-01-01): another crate turns on zip's clock,
    // and the same tracks should give the same bytes.
    let options = FileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .last_modified_time(zip::DateTime::default())
        .large_file(large);
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut w = npz
        .array::<T>(name, options)?
        .default_dtype()
        .shape(&shape)
        .begin_nd()?;
    w.extend(items)?;
    w.finish()
}

fn open(path: &Path) -> Result<Archive> {
    NpzArchive::open(path).map_err(|e| {
        let what = if e.kind() == io::ErrorKind::InvalidData {
            format!("not a readable .npz archive (truncated, corrupt or not a zip file): {e}")
        } else {
            format!("cannot open: {e}")
        };
        OrigamiError::bad_file(path, None, what)
    })
}

/// Reads a required (T, N, `dim`) float array; returns T, N and the values, C order.
fn read_points_like(
    ar: &mut Archive,
    path: &Path,
    key: &str,
    dim: usize,
) -> Result<(usize, usize, Vec<f64>)> {
    let a = read_array(ar, path, key)?.ok_or_else(|| missing(ar, path, key))?;
    if a.shape.len() != 3 || a.shape[2] != dim {
        return Err(bad_shape(path, key, &a.shape, &format!("(T, N, {dim})")));
    }
    let (t, n) = (a.shape[0], a.shape[1]);
    Ok((t, n, floats(a, path, key)?))
}

fn read_visible(ar: &mut Archive, path: &Path, t: usize, n: usize) -> Result<Vec<bool>> {
    let key = "visible";
    let a = read_array(ar, path, key)?.ok_or_else(|| missing(ar, path, key))?;
    if a.shape != [t, n] {
        return Err(bad_shape(
            path,
            key,
            &a.shape,
            &format!("(T, N) = ({t}, {n})"),
        ));
    }
    match a.data {
        Data::Bool(v) => Ok(v),
        // Masks saved from images often hold 255 for true; NumPy's astype(bool) agrees.
        Data::U8(v) => Ok(v.into_iter().map(|x| x != 0).collect()),
        _ => Err(bad_dtype(path, key, &a.dtype, "bool or uint8")),
    }
}

fn read_timestamps(ar: &mut Archive, path: &Path, t: usize) -> Result<Option<Vec<f64>>> {
    let key = "timestamps";
    let Some(a) = read_array(ar, path, key)? else {
        return Ok(None);
    };
    if a.shape != [t] {
        return Err(bad_shape(path, key, &a.shape, &format!("(T,) = ({t},)")));
    }
    let ts = floats(a, path, key)?;
    if let Some(k) = ts.iter().position(|x| !x.is_finite()) {
        return Err(OrigamiError::bad_file(
            path,
            Some(key),
            format!("entry {k} is {}, expected a finite time in seconds", ts[k]),
        ));
    }
    Ok(Some(ts))
}

/// Rejects NaN or infinite coordinates where the mask says the point was seen: such a point
/// would poison every fit downstream, and the file is the place to say so.
fn check_visible_finite(
    path: &Path,
    key: &str,
    n: usize,
    flat: &[f64],
    dim: usize,
    visible: &[bool],
) -> Result<()> {
    let bad = (0..visible.len())
        .find(|&k| visible[k] && !flat[k * dim..(k + 1) * dim].iter().all(|c| c.is_finite()));
    match bad {
        Some(k) => Err(OrigamiError::bad_file(
            path,
            Some(key),
            format!(
                "point {} at frame {} is marked visible but has a non-finite coordinate {:?}",
                k % n,
                k / n,
                &flat[k * dim..(k + 1) * dim]
            ),
        )),
        None => Ok(()),
    }
}

fn floats(a: Array, path: &Path, key: &str) -> Result<Vec<f64>> {
    match a.data {
        Data::F64(v) => Ok(v),
        Data::F32(v) => Ok(v.into_iter().map(f64::from).collect()),
        _ => Err(bad_dtype(path, key, &a.dtype, "float32 or float64")),
    }
}

fn missing(ar: &Archive, path: &Path, key: &str) -> OrigamiError {
    let names: Vec<&str> = ar.array_names().collect();
    OrigamiError::bad_file(
        path,
        Some(key),
        format!(
            "missing array (the archive holds: {})",
            if names.is_empty() {
                "nothing".to_owned()
            } else {
                names.join(", ")
            }
        ),
    )
}

fn bad_shape(path: &Path, key: &str, shape: &[usize], expected: &str) -> OrigamiError {
    OrigamiError::bad_file(
        path,
        Some(key),
        format!("has shape {}, expected {expected}", shape_str(shape)),
    )
}

fn bad_dtype(path: &Path, key: &str, dtype: &str, expected: &str) -> OrigamiError {
    OrigamiError::bad_file(
        path,
        Some(key),
        format!("has dtype {dtype}, expected {expected}"),
    )
}

fn shape_str(shape: &[usize]) -> String {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    }
}

/// Reads one member, or None when the archive has no such key.
fn read_array(ar: &mut Archive, path: &Path, key: &str) -> Result<Option<Array>> {
    let bad = |msg: String| OrigamiError::bad_file(path, Some(key), msg);
    let name = npyz::npz::file_name_from_array_name(key);
    let mut bytes = Vec::new();
    match ar.zip_archive().by_name(&name) {
        // Reading to the end makes zip check the member's CRC, so corruption shows up here.
        Ok(mut f) => f.read_to_end(&mut bytes).map_err(|e| {
            bad(format!(
                "cannot read member {name} (corrupt or truncated): {e}"
            ))
        })?,
        Err(ZipError::FileNotFound) => return Ok(None),
        Err(e) => return Err(bad(format!("cannot open member {name}: {e}"))),
    };
    let npy = NpyFile::new(&bytes[..]).map_err(|e| bad(format!("not a .npy array: {e}")))?;
    let header = npy.header().clone();
    let dtype = header.dtype();
    let descr = dtype.descr();
    let shape: Vec<usize> = header.shape().iter().map(|&d| d as usize).collect();
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| bad(format!("shape {} is too large", shape_str(&shape))))?;
    let (type_char, size) = match &dtype {
        DType::Plain(ts) => (ts.type_char(), ts.size_field()),
        _ => {
            return Err(bad(format!(
                "has structured dtype {descr}, expected a plain one"
            )));
        }
    };
    let data_bytes = npy.into_inner();
    let need = count.saturating_mul(size as usize);
    if data_bytes.len() < need {
        return Err(bad(format!(
            "truncated: shape {} of dtype {descr} needs {need} data bytes, the member holds {}",
            shape_str(&shape),
            data_bytes.len()
        )));
    }
    let npy = NpyFile::with_header(header.clone(), data_bytes);
    let read_err = |e: io::Error| bad(format!("cannot decode the data: {e}"));
    let data = match (type_char, size) {
        (TypeChar::Float, 4) => Data::F32(npy.into_vec().map_err(read_err)?),
        (TypeChar::Float, 8) => Data::F64(npy.into_vec().map_err(read_err)?),
        (TypeChar::Bool, 1) => Data::Bool(npy.into_vec().map_err(read_err)?),
        (TypeChar::Uint, 1) => Data::U8(npy.into_vec().map_err(read_err)?),
        _ => {
            return Err(bad(format!(
                "has dtype {descr}, expected one of float32, float64, bool, uint8"
            )));
        }
    };
    let data = if header.order() == Order::Fortran && shape.len() > 1 {
        match data {
            Data::F32(v) => Data::F32(to_c_order(&v, &shape, header.strides())),
            Data::F64(v) => Data::F64(to_c_order(&v, &shape, header.strides())),
            Data::Bool(v) => Data::Bool(to_c_order(&v, &shape, header.strides())),
            Data::U8(v) => Data::U8(to_c_order(&v, &shape, header.strides())),
        }
    } else {
        data
    };
    Ok(Some(Array {
        shape,
        dtype: descr,
        data,
    }))
}

/// Reorders values stored with the given per-axis strides (in items) into C order.
fn to_c_order<T: Copy>(stored: &[T], shape: &[usize], strides: &[u64]) -> Vec<T> {
    let count: usize = shape.iter().product();
    let mut out = Vec::with_capacity(count);
    let mut index = vec![0usize; shape.len()];
    for _ in 0..count {
        let src: u64 = index.iter().zip(strides).map(|(&i, &s)| i as u64 * s).sum();
        out.push(stored[src as usize]);
        // Advance the multi-index like an odometer, last axis fastest.
        for axis in (0..shape.len()).rev() {
            index[axis] += 1;
            if index[axis] < shape[axis] {
                break;
            }
            index[axis] = 0;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Tracks {
        let (t, n) = (3, 4);
        let points: Vec<[f64; 3]> = (0..t * n)
            .map(|k| [k as f64 * 0.1, -(k as f64) / 7.0, 0.5 + k as f64 * 1e-3])
            .collect();
        let visible: Vec<bool> = (0..t * n).map(|k| k % 5 != 2).collect();
        let mut tr = Tracks::new(t, n, points, visible).unwrap();
        tr.timestamps = Some(vec![0.0, 1.0 / 30.0, 2.0 / 30.0]);
        tr
    }

    /// A sink that takes `budget` bytes and then fails like a full disk.
    #[derive(Debug)]
    struct FailAfter {
        inner: io::Cursor<Vec<u8>>,
        budget: usize,
    }

    impl Write for FailAfter {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            if self.budget == 0 {
                return Err(io::Error::other("disk full"));
            }
            let k = buf.len().min(self.budget);
            self.budget -= k;
            self.inner.write(&buf[..k])
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Seek for FailAfter {
        fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
            self.inner.seek(pos)
        }
    }

    /// The child half of the next test: writes archives into sinks that fail part-way.
    #[test]
    fn failing_sink_child() {
        if std::env::var_os("ORIGAMI_NPZ_FAILING_SINK_CHILD").is_none() {
            return;
        }
        let tr = sample();
        let whole = write_npz(io::Cursor::new(Vec::new()), |npz| tracks_members(npz, &tr))
            .unwrap()
            .into_inner()
            .len();
        // In a member's header, its data, the central directory.
        for budget in [10, whole / 2, whole - 20] {
            let sink = FailAfter {
                inner: io::Cursor::new(Vec::new()),
                budget,
            };
            let e = write_npz(sink, |npz| tracks_members(npz, &tr)).unwrap_err();
            assert!(e.to_string().contains("disk full"), "{budget}: {e}");
        }
    }

    /// A write that fails part-way is the one error returned, with nothing more on stderr
    /// (zip's writer printed "ZipWriter drop failed" when dropped after one). Run in a child
    /// process, since that message bypasses the test harness's capture.
    #[test]
    fn a_failing_write_prints_nothing_on_stderr() {
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "npz::tests::failing_sink_child", "--nocapture"])
            .env("ORIGAMI_NPZ_FAILING_SINK_CHILD", "1")
            .output()
            .unwrap();
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert!(out.status.success(), "{stdout}{stderr}");
        assert!(stdout.contains("1 passed"), "{stdout}");
        assert!(!stderr.contains("ZipWriter"), "{stderr}");
    }

    #[test]
    fn round_trip_keeps_visible_points_and_timestamps() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("demo.npz");
        let tr = sample();
        write_tracks(&p, &tr).unwrap();
        let back = read_tracks(&p).unwrap();
        assert_eq!(back.num_frames(), 3);
        assert_eq!(back.num_points(), 4);
        assert_eq!(back.visible(), tr.visible());
        assert_eq!(back.timestamps, tr.timestamps);
        for t in 0..3 {
            for i in 0..4 {
                if tr.is_visible(t, i) {
                    assert_eq!(back.point(t, i), tr.point(t, i));
                } else {
                    assert!(back.point(t, i).iter().all(|c| c.is_nan()));
                }
            }
        }
        // The temporary file of the atomic write is gone.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn round_trip_2d_and_empty() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t2d.npz");
        let uv = vec![[1.5, 2.25], [100.0, 3.0], [7.0, 8.0], [0.0, 0.0]];
        let tr = Tracks2d::new(2, 2, uv, vec![true, true, false, true]).unwrap();
        write_tracks2d(&p, &tr).unwrap();
        let back = read_tracks2d(&p).unwrap();
        assert_eq!(back.uv(0, 1), [100.0, 3.0]);
        assert_eq!(back.visible(), tr.visible());
        assert!(back.timestamps.is_none());
        let empty = Tracks::new(0, 5, vec![], vec![]).unwrap();
        write_tracks(&p, &empty).unwrap();
        let back = read_tracks(&p).unwrap();
        assert_eq!((back.num_frames(), back.num_points()), (0, 5));
    }

    #[test]
    fn write_rejects_wrong_timestamp_count_and_keeps_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("demo.npz");
        write_tracks(&p, &sample()).unwrap();
        let before = std::fs::read(&p).unwrap();
        let mut tr = sample();
        tr.timestamps = Some(vec![0.0]);
        assert!(write_tracks(&p, &tr).unwrap_err().is_bad_input());
        assert_eq!(std::fs::read(&p).unwrap(), before);
    }

    #[test]
    fn fortran_order_is_reordered() {
        // shape (2, 3): C order [[0, 1, 2], [3, 4, 5]] stored column-major is 0 3 1 4 2 5.
        let stored = [0, 3, 1, 4, 2, 5];
        assert_eq!(
            to_c_order(&stored, &[2, 3], &[1, 2]),
            vec![0, 1, 2, 3, 4, 5]
        );
    }
}
