//! Export of a discovered [`KinematicModel`] as URDF, so that simulators and ROS tools can
//! load what ORIGAMI found.
//!
//! Frames: the root link's frame is the camera frame at the model's reference frame. Every
//! other link's frame has the camera's orientation and sits at its joint's origin (revolute)
//! or at the centroid of its keypoints (prismatic, whose axis has no position). Because no
//! frame is rotated, a joint's `<origin xyz>` is the child frame position minus the parent
//! frame position, its `<axis>` is the model axis as is, and q = 0 is the configuration at
//! the reference frame, so the limits are the demonstration's `q_range`.
//!
//! Geometry: each link gets a box (visual and collision) fitted to its keypoints' reference
//! positions, oriented along their principal axes, no thinner than
//! [`UrdfConfig::min_thickness`] so flat or single-point links still give a valid solid; mass
//! and inertia are those of that box at a nominal density, which simulators need but the
//! tracks cannot tell.

use crate::error::{OrigamiError, Result};
use crate::fsutil;
use crate::model::{JointType, KinematicModel};
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// Nominal physical values of the export (the demonstration says nothing about them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UrdfConfig {
    /// Density of the link boxes, kg/m^3 (500: between wood and plastic).
    pub density: f64,
    /// Least box side, metres, so that flat or single-keypoint links are valid solids.
    pub min_thickness: f64,
    /// Joint effort limit (N m or N).
    pub effort: f64,
    /// Joint velocity limit (rad/s or m/s).
    pub velocity: f64,
}

impl Default for UrdfConfig {
    fn default() -> Self {
        Self {
            density: 500.0,
            min_thickness: 0.005,
            effort: 10.0,
            velocity: 2.0,
        }
    }
}

/// An oriented box: `rotation` maps box coordinates to the camera frame.
#[derive(Clone, Debug, PartialEq)]
pub struct OrientedBox {
    /// Centre in the camera frame, metres.
    pub center: [f64; 3],
    /// Box axes as columns, in the camera frame (a proper rotation).
    pub rotation: Matrix3<f64>,
    /// Side lengths along the box axes, metres.
    pub size: [f64; 3],
}

/// Fits a box along the principal axes of `points` (largest spread first), each side at
/// least `min_thickness`; with no points, a `min_thickness` cube at `fallback_center`.
pub fn fit_box(points: &[[f64; 3]], min_thickness: f64, fallback_center: [f64; 3]) -> OrientedBox {
    if points.is_empty() {
        return OrientedBox {
            center: fallback_center,
            rotation: Matrix3::identity(),
            size: [min_thickness; 3],
        };
    }
    let pts: Vec<Vector3<f64>> = points.iter().map(|&p| Vector3::from(p)).collect();
    let mean = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let cov = pts
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix3<f64>>();
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    // Eigenvectors come with arbitrary signs; pointing each along its largest camera-frame
    // component keeps an axis-aligned box at rpy = 0 instead of a half-turn.
    let axis = |k: usize| {
        let v: Vector3<f64> = eig.eigenvectors.column(order[k]).into_owned();
        if v[v.iamax()] < 0.0 { -v } else { v }
    };
    let (x, y) = (axis(0), axis(1));
    // The third axis completes a right-handed frame, as rpy needs.
    let rotation = Matrix3::from_columns(&[x, y, x.cross(&y)]);
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in &pts {
        let local = rotation.transpose() * (p - mean);
        lo = lo.inf(&local);
        hi = hi.sup(&local);
    }
    let center = mean + rotation * ((lo + hi) / 2.0);
    let size = (hi - lo).map(|s| s.max(min_thickness));
    OrientedBox {
        center: center.into(),
        rotation,
        size: size.into(),
    }
}

/// The model as URDF text, with the default nominal values of [`UrdfConfig`].
pub fn export_urdf(model: &KinematicModel, name: &str) -> Result<String> {
    export_urdf_with(model, name, &UrdfConfig::default())
}

/// Writes [`export_urdf`]'s text to `path`, atomically.
pub fn save_urdf(path: &Path, model: &KinematicModel, name: &str) -> Result<()> {
    let text = export_urdf(model, name)?;
    fsutil::write_atomic(path, text.as_bytes())
}

/// The model as URDF text, robot `name`, with the given nominal values.
pub fn export_urdf_with(model: &KinematicModel, name: &str, config: &UrdfConfig) -> Result<String> {
    model.validate()?;
    check_numbers(model, config)?;
    let frames = link_frames(model);
    let mut out = String::new();
    // Writing to a String cannot fail; the results are ignored for that reason only.
    let _ = writeln!(out, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        out,
        "<!-- Exported by origami-core from a discovered {} model. -->",
        model.format
    );
    let _ = writeln!(out, "<robot name=\"{}\">", xml_escape(name));
    for link in &model.links {
        let points: Vec<[f64; 3]> = link_points(model, link.id);
        let b = fit_box(&points, config.min_thickness, frames[link.id]);
        write_link(&mut out, link.id, &b, frames[link.id], config.density);
    }
    for (k, j) in model.joints.iter().enumerate() {
        let xyz = sub(frames[j.child], frames[j.parent]);
        let _ = writeln!(
            out,
            "  <joint name=\"joint_{k}\" type=\"{}\">",
            j.joint_type.name()
        );
        let _ = writeln!(out, "    <parent link=\"link_{}\"/>", j.parent);
        let _ = writeln!(out, "    <child link=\"link_{}\"/>", j.child);
        let _ = writeln!(out, "    <origin xyz=\"{}\" rpy=\"0 0 0\"/>", vec3(xyz));
        let _ = writeln!(out, "    <axis xyz=\"{}\"/>", vec3(j.axis));
        let _ = writeln!(
            out,
            "    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>",
            num(j.q_range[0]),
            num(j.q_range[1]),
            config.effort,
            config.velocity
        );
        let _ = writeln!(out, "  </joint>");
    }
    let _ = writeln!(out, "</robot>");
    Ok(out)
}

/// Reference positions of the keypoints labelled `link` (those with a known position).
fn link_points(model: &KinematicModel, link: usize) -> Vec<[f64; 3]> {
    model
        .labels
        .iter()
        .zip(&model.reference_points)
        .filter(|&(&l, _)| l == link as i64)
        .filter_map(|(_, p)| *p)
        .collect()
}

/// Each link frame's position in the camera frame (all frames have the camera's orientation).
fn link_frames(model: &KinematicModel) -> Vec<[f64; 3]> {
    let l = model.num_links();
    let mut frames: Vec<Option<[f64; 3]>> = vec![None; l];
    frames[model.root] = Some([0.0; 3]);
    // Parents first: a prismatic child without located keypoints falls back to its parent's
    // position, which is as good as any (a prismatic axis is a direction only).
    for _ in 0..l {
        for j in &model.joints {
            if let (Some(parent), None) = (frames[j.parent], frames[j.child]) {
                frames[j.child] = Some(match (j.joint_type, j.origin) {
                    (JointType::Revolute, Some(o)) => o,
                    _ => centroid(&link_points(model, j.child)).unwrap_or(parent),
                });
            }
        }
    }
    // validate() guarantees a tree rooted at `root`, so every frame is set.
    frames.into_iter().map(|f| f.unwrap_or([0.0; 3])).collect()
}

fn write_link(out: &mut String, id: usize, b: &OrientedBox, frame: [f64; 3], density: f64) {
    let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(b.rotation).euler_angles();
    let origin = format!(
        "<origin xyz=\"{}\" rpy=\"{}\"/>",
        vec3(sub(b.center, frame)),
        vec3([roll, pitch, yaw])
    );
    let [x, y, z] = b.size;
    let mass = density * x * y * z;
    // Solid box inertia about its centre, along its own axes (the inertial origin's frame).
    let (ixx, iyy, izz) = (
        mass / 12.0 * (y * y + z * z),
        mass / 12.0 * (x * x + z * z),
        mass / 12.0 * (x * x + y * y),
    );
    let geometry = format!("<geometry><box size=\"{}\"/></geometry>", vec3(b.size));
    let _ = writeln!(out, "  <link name=\"link_{id}\">");
    let _ = writeln!(out, "    <inertial>");
    let _ = writeln!(out, "      {origin}");
    let _ = writeln!(out, "      <mass value=\"{mass}\"/>");
    let _ = writeln!(
        out,
        "      <inertia ixx=\"{ixx}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy}\" iyz=\"0\" izz=\"{izz}\"/>"
    );
    let _ = writeln!(out, "    </inertial>");
    let _ = writeln!(
        out,
        "    <visual>\n      {origin}\n      {geometry}\n    </visual>"
    );
    let _ = writeln!(
        out,
        "    <collision>\n      {origin}\n      {geometry}\n    </collision>"
    );
    let _ = writeln!(out, "  </link>");
}

/// URDF has no way to say NaN or an inverted range; refuse them rather than write a file
/// that loaders reject or, worse, silently misread.
fn check_numbers(model: &KinematicModel, config: &UrdfConfig) -> Result<()> {
    let positive = [
        config.density,
        config.min_thickness,
        config.effort,
        config.velocity,
    ];
    if !positive.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(OrigamiError::invalid(format!(
            "URDF density, min_thickness, effort and velocity must be positive: {config:?}"
        )));
    }
    for (k, j) in model.joints.iter().enumerate() {
        let finite = j
            .axis
            .iter()
            .chain(j.origin.iter().flatten())
            .all(|v| v.is_finite());
        let [lo, hi] = j.q_range;
        if !(finite && lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(OrigamiError::invalid(format!(
                "joint {k}: axis {:?}, origin {:?} and q_range {:?} must be finite, q_range ordered",
                j.axis, j.origin, j.q_range
            )));
        }
    }
    if let Some(i) = model
        .reference_points
        .iter()
        .position(|p| p.is_some_and(|p| !p.iter().all(|c| c.is_finite())))
    {
        return Err(OrigamiError::invalid(format!(
            "reference point of keypoint {i} is not finite: {:?}",
            model.reference_points[i]
        )));
    }
    Ok(())
}

fn centroid(points: &[[f64; 3]]) -> Option<[f64; 3]> {
    if points.is_empty() {
        return None;
    }
    let n = points.len() as f64;
    let s = points
        .iter()
        .fold([0.0; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
    Some([s[0] / n, s[1] / n, s[2] / n])
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Three numbers separated by spaces; Rust's shortest round-trip formatting, so parsing the
/// text gives back the very same f64 values.
fn vec3(v: [f64; 3]) -> String {
    format!("{} {} {}", num(v[0]), num(v[1]), num(v[2]))
}

/// A number as URDF text; adding 0.0 turns -0 into 0, which reads better and means the same.
fn num(x: f64) -> f64 {
    x + 0.0
}

fn xml_escape(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            '&' => "&amp;".to_owned(),
            '<' => "&lt;".to_owned(),
            '>' => "&gt;".to_owned(),
            '"' => "&quot;".to_owned(),
            '\'' => "&apos;".to_owned(),
            c => c.to_string(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Joint, Link, MODEL_FORMAT};

    fn joint(
        parent: usize,
        child: usize,
        axis: [f64; 3],
        origin: Option<[f64; 3]>,
        q: [f64; 2],
    ) -> Joint {
        Joint {
            parent,
            child,
            joint_type: if origin.is_some() {
                JointType::Revolute
            } else {
                JointType::Prismatic
            },
            axis,
            origin,
            reference_vector: origin.map(|_| [1.0, 0.0, 0.0]),
            residual: 1e-7,
            q_range: q,
            warning: None,
        }
    }

    fn model(points: Vec<(i64, Option<[f64; 3]>)>, joints: Vec<Joint>) -> KinematicModel {
        let num_links = joints.len() + 1;
        let links = (0..num_links)
            .map(|id| Link {
                id,
                num_keypoints: points.iter().filter(|p| p.0 == id as i64).count(),
            })
            .collect();
        KinematicModel {
            format: MODEL_FORMAT.into(),
            num_keypoints: points.len(),
            labels: points.iter().map(|p| p.0).collect(),
            root: 0,
            links,
            joints,
            reference_frame: 0,
            reference_points: points.into_iter().map(|p| p.1).collect(),
            warnings: vec![],
            diagnostics: None,
        }
    }

    /// Keypoints along a bar from x0 to x0 + 0.1 at depth 0.6, 2 cm wide and 1 cm thick.
    fn bar(link: i64, x0: f64) -> Vec<(i64, Option<[f64; 3]>)> {
        let mut pts = vec![];
        for k in 0..=10 {
            for (dy, dz) in [
                (-0.01, -0.005),
                (0.01, -0.005),
                (-0.01, 0.005),
                (0.01, 0.005),
            ] {
                pts.push((link, Some([x0 + 0.01 * k as f64, 0.02 + dy, 0.6 + dz])));
            }
        }
        pts
    }

    fn chain() -> KinematicModel {
        let s = 0.5f64.sqrt();
        let points = [bar(0, 0.0), bar(1, 0.1), bar(2, 0.2), vec![(-1, None)]].concat();
        model(
            points,
            vec![
                joint(0, 1, [0.0, s, s], Some([0.1, 0.02, 0.6]), [-0.3, 1.1]),
                joint(1, 2, [0.0, 0.0, 1.0], Some([0.2, 0.03, 0.61]), [-2.0, 0.5]),
            ],
        )
    }

    fn box_of(link: &urdf_rs::Link) -> [f64; 3] {
        match &link.visual[0].geometry {
            urdf_rs::Geometry::Box { size } => size.0,
            g => panic!("not a box: {g:?}"),
        }
    }

    /// Camera-frame points of a link expressed in its box frame, via the parsed URDF poses.
    fn in_box_frame(link: &urdf_rs::Link, frame: [f64; 3], p: [f64; 3]) -> Vector3<f64> {
        let o = &link.visual[0].origin;
        let r = Rotation3::from_euler_angles(o.rpy.0[0], o.rpy.0[1], o.rpy.0[2]);
        let center = Vector3::from(frame) + Vector3::from(o.xyz.0);
        r.inverse() * (Vector3::from(p) - center)
    }

    fn assert_close(a: [f64; 3], b: [f64; 3], tol: f64) {
        assert!((0..3).all(|k| (a[k] - b[k]).abs() <= tol), "{a:?} vs {b:?}");
    }

    #[test]
    fn revolute_chain_round_trips_through_urdf_rs() {
        let m = chain();
        let text = export_urdf(&m, "folding <ruler> & co").unwrap();
        let robot = urdf_rs::read_from_string(&text).unwrap();
        assert_eq!(robot.name, "folding <ruler> & co");
        assert_eq!(robot.joints.len(), 2);
        // Link frames in the camera frame: root at the camera, children at the joint origins.
        let frames = [[0.0; 3], [0.1, 0.02, 0.6], [0.2, 0.03, 0.61]];
        for (k, (j, mj)) in robot.joints.iter().zip(&m.joints).enumerate() {
            assert_eq!(j.name, format!("joint_{k}"));
            assert_eq!(j.joint_type, urdf_rs::JointType::Revolute);
            assert_eq!(j.parent.link, format!("link_{}", mj.parent));
            assert_eq!(j.child.link, format!("link_{}", mj.child));
            assert_eq!(j.axis.xyz.0, mj.axis);
            assert_eq!(j.origin.rpy.0, [0.0; 3]);
            assert_close(
                j.origin.xyz.0,
                sub(frames[mj.child], frames[mj.parent]),
                1e-15,
            );
            assert_eq!([j.limit.lower, j.limit.upper], mj.q_range);
            assert!(j.limit.effort > 0.0 && j.limit.velocity > 0.0);
        }
        // Composing the joint origins from the root gives back the model's axis points.
        let o = |k: usize| Vector3::from(robot.joints[k].origin.xyz.0);
        assert_close((o(0) + o(1)).into(), [0.2, 0.03, 0.61], 1e-15);
        assert_eq!(robot.links.len(), 3);
        for (l, link) in robot.links.iter().enumerate() {
            assert_eq!(link.name, format!("link_{l}"));
            let size = box_of(link);
            // The bar is 0.1 x 0.02 x 0.01, principal axes first.
            assert_close(size, [0.1, 0.02, 0.01], 1e-9);
            assert_close(link.visual[0].origin.rpy.0, [0.0; 3], 1e-9);
            assert!(link.inertial.mass.value > 0.0 && link.inertial.inertia.ixx > 0.0);
            assert_eq!(link.collision.len(), 1);
            assert_eq!(link.collision[0].origin.xyz.0, link.visual[0].origin.xyz.0);
            for p in link_points(&m, l) {
                let local = in_box_frame(link, frames[l], p);
                assert!(
                    (0..3).all(|a| local[a].abs() <= size[a] / 2.0 + 1e-9),
                    "{l}: {local}"
                );
            }
        }
    }

    #[test]
    fn prismatic_flat_and_empty_links() {
        // Link 1: a flat plate (all at z = 0.5); link 2: no located keypoint; link 3: one point.
        let mut points = bar(0, 0.0);
        for (x, y) in [(0.0, 0.0), (0.05, 0.0), (0.0, 0.03), (0.05, 0.03)] {
            points.push((1, Some([0.2 + x, y, 0.5])));
        }
        points.push((2, None));
        points.push((3, Some([0.3, 0.1, 0.7])));
        let m = model(
            points,
            vec![
                joint(0, 1, [1.0, 0.0, 0.0], None, [0.0, 0.04]),
                joint(1, 2, [0.0, 1.0, 0.0], None, [-0.01, 0.02]),
                joint(0, 3, [0.0, 0.0, 1.0], Some([0.25, 0.1, 0.7]), [0.0, 0.0]),
            ],
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.urdf");
        save_urdf(&path, &m, "slider").unwrap();
        let robot = urdf_rs::read_file(&path).unwrap();
        let j = &robot.joints;
        assert_eq!(j[0].joint_type, urdf_rs::JointType::Prismatic);
        assert_eq!(j[0].axis.xyz.0, [1.0, 0.0, 0.0]);
        // The slider frame sits at its keypoints' centroid; the empty link at its parent's.
        let plate = [0.225, 0.015, 0.5];
        assert_close(j[0].origin.xyz.0, plate, 1e-15);
        assert_eq!(j[1].origin.xyz.0, [0.0; 3]);
        assert_eq!((j[1].limit.lower, j[1].limit.upper), (-0.01, 0.02));
        assert_eq!(j[2].joint_type, urdf_rs::JointType::Revolute);
        assert_eq!(j[2].parent.link, "link_0");
        let sizes: Vec<[f64; 3]> = robot.links.iter().map(box_of).collect();
        // A flat plate gets the minimum thickness across it.
        assert_close(sizes[1], [0.05, 0.03, 0.005], 1e-12);
        assert_eq!(sizes[2], [0.005; 3]);
        assert_eq!(sizes[3], [0.005; 3]);
        // The single-point box is centred on its point: frame (0.25, 0.1, 0.7) + offset.
        assert_close(
            robot.links[3].visual[0].origin.xyz.0,
            [0.05, 0.0, 0.0],
            1e-12,
        );
        let plate_link = &robot.links[1];
        for p in link_points(&m, 1) {
            let local = in_box_frame(plate_link, plate, p);
            assert!(
                (0..3).all(|a| local[a].abs() <= sizes[1][a] / 2.0 + 1e-9),
                "{local}"
            );
        }
    }

    #[test]
    fn fit_box_recovers_a_rotated_box() {
        let r = Rotation3::from_euler_angles(0.3, -0.2, 0.5);
        let (size, center) = ([0.1, 0.04, 0.02], Vector3::new(0.1, -0.05, 0.7));
        let mut corners = vec![];
        for k in 0..8 {
            let s = |a: usize| if k >> a & 1 == 1 { 0.5 } else { -0.5 } * size[a];
            corners.push((center + r * Vector3::new(s(0), s(1), s(2))).into());
        }
        let b = fit_box(&corners, 0.005, [0.0; 3]);
        assert_close(b.size, size, 1e-12);
        assert_close(b.center, center.into(), 1e-12);
        for a in 0..3 {
            let cos = b.rotation.column(a).dot(&r.matrix().column(a));
            assert!((cos.abs() - 1.0).abs() < 1e-9, "axis {a}: {cos}");
        }
        assert!((b.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_what_urdf_cannot_say() {
        let mut m = chain();
        m.joints[0].q_range = [1.0, 0.0];
        assert!(export_urdf(&m, "x").unwrap_err().is_bad_input());
        let mut m = chain();
        m.joints[1].origin = Some([f64::NAN, 0.0, 0.0]);
        assert!(export_urdf(&m, "x").unwrap_err().is_bad_input());
        let m = chain();
        let bad = UrdfConfig {
            density: 0.0,
            ..Default::default()
        };
        assert!(export_urdf_with(&m, "x", &bad).is_err());
        let dir = tempfile::tempdir().unwrap();
        let mut m = chain();
        m.root = 7;
        assert!(save_urdf(&dir.path().join("m.urdf"), &m, "x").is_err());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
