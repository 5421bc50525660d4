//! Loading a PartNet-Mobility style `mobility.urdf` (links with OBJ meshes; revolute,
//! continuous, prismatic and fixed joints with limits) as an [`ObjectSpec`].
//!
//! Parsed with `urdf-rs` (the workspace's URDF parser) rather than `rapier3d-urdf`: the scene
//! needs the joints as data (forward kinematics, the true q, axes for `truth.json`), which
//! `rapier3d-urdf` hands over only as finished Rapier joints. Meshes become convex hulls of
//! their vertices (PartNet-Mobility parts are small and mostly convex; contact with a single
//! fingertip needs no more). URDF has no friction coefficient for surfaces: links get
//! [`DEFAULT_FRICTION`]; a link without `<inertial>` mass gets its shapes' volume times
//! [`DEFAULT_DENSITY_KG_M3`]. A link with no geometry (PartNet's empty `base`) gets a 5 mm,
//! 1 g placeholder cube so it can be a body.

use crate::object::{JointKind, JointSpec, LinkSpec, ObjectSpec, ShapeSpec};
use nalgebra::{Isometry3, Point3, Unit, Vector3};
use origami_core::arm::chain::origin_isometry;
use origami_core::{OrigamiError, Result};
use std::path::{Path, PathBuf};

/// Friction of every loaded surface.
pub const DEFAULT_FRICTION: f64 = 0.5;
/// Density for links without a mass, kg/m^3 (between wood and plastic).
pub const DEFAULT_DENSITY_KG_M3: f64 = 500.0;

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    origin_isometry(*p.xyz, *p.rpy)
}

/// Vertices of an OBJ file (`v x y z` lines), scaled.
fn obj_vertices(path: &Path, scale: [f64; 3], element: &str) -> Result<Vec<[f64; 3]>> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        OrigamiError::bad_file(path, Some(element), format!("cannot read mesh: {e}"))
    })?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut parts = line.split_whitespace();
        if parts.next() != Some("v") {
            continue;
        }
        let v: Vec<f64> = parts
            .take(3)
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|e| {
                OrigamiError::bad_file(path, Some(element), format!("line {}: {e}", n + 1))
            })?;
        if v.len() != 3 || !v.iter().all(|x| x.is_finite()) {
            return Err(OrigamiError::bad_file(
                path,
                Some(element),
                format!("line {}: a vertex needs three finite numbers", n + 1),
            ));
        }
        out.push([v[0] * scale[0], v[1] * scale[1], v[2] * scale[2]]);
    }
    if out.len() < 4 {
        return Err(OrigamiError::bad_file(
            path,
            Some(element),
            format!("{} vertices: a solid needs at least 4", out.len()),
        ));
    }
    Ok(out)
}

fn mesh_path(urdf: &Path, filename: &str) -> PathBuf {
    let rel = filename
        .strip_prefix("package://")
        .or_else(|| filename.strip_prefix("file://"))
        .unwrap_or(filename);
    urdf.parent().unwrap_or(Path::new(".")).join(rel)
}

fn shape_of(
    urdf: &Path,
    g: &urdf_rs::Geometry,
    at: &Isometry3<f64>,
    element: &str,
) -> Result<ShapeSpec> {
    let hull = |pts: Vec<[f64; 3]>| ShapeSpec::ConvexHull {
        points_m: pts
            .into_iter()
            .map(|p| (at * Point3::from(p)).coords.into())
            .collect(),
    };
    Ok(match g {
        urdf_rs::Geometry::Box { size } => ShapeSpec::Cuboid {
            pose: *at,
            half_extents_m: size.map(|s| s / 2.0),
        },
        urdf_rs::Geometry::Sphere { radius } => {
            let c: [f64; 3] = at.translation.vector.into();
            ShapeSpec::Capsule {
                a_m: c,
                b_m: c,
                radius_m: *radius,
            }
        }
        urdf_rs::Geometry::Capsule { radius, length } => ShapeSpec::Capsule {
            a_m: (at * Point3::new(0.0, 0.0, -length / 2.0)).coords.into(),
            b_m: (at * Point3::new(0.0, 0.0, length / 2.0)).coords.into(),
            radius_m: *radius,
        },
        urdf_rs::Geometry::Cylinder { radius, length } => {
            // A 24-sided prism, the cylinder's convex hull to 1%.
            let pts = (0..24)
                .flat_map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 24.0;
                    let (x, y) = (radius * a.cos(), radius * a.sin());
                    [[x, y, -length / 2.0], [x, y, length / 2.0]]
                })
                .collect();
            hull(pts)
        }
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let path = mesh_path(urdf, filename);
            let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
            if !ext.eq_ignore_ascii_case("obj") {
                return Err(OrigamiError::bad_file(
                    urdf,
                    Some(element),
                    format!("mesh {filename:?}: only OBJ meshes are supported"),
                ));
            }
            let scale = scale.as_ref().map(|s| **s).unwrap_or([1.0; 3]);
            hull(obj_vertices(&path, scale, element)?)
        }
    })
}

/// Loads `path` (a URDF whose meshes are OBJ files next to it or below it) as an object.
/// Errors name the file and the element (`link NAME`, `joint NAME`).
pub fn load_urdf(path: &Path) -> Result<ObjectSpec> {
    let text = origami_core::fsutil::read_input_text(path)?;
    let robot = urdf_rs::read_from_string(&text)
        .map_err(|e| OrigamiError::bad_file(path, None, format!("not a URDF: {e}")))?;
    let index = |name: &str, element: &str| {
        robot
            .links
            .iter()
            .position(|l| l.name == name)
            .ok_or_else(|| {
                OrigamiError::bad_file(path, Some(element), format!("no link called {name:?}"))
            })
    };
    let mut links = Vec::with_capacity(robot.links.len());
    for l in &robot.links {
        let element = format!("link {}", l.name);
        let mut shapes = Vec::new();
        let geoms: Vec<(&urdf_rs::Geometry, &urdf_rs::Pose)> = if l.collision.is_empty() {
            l.visual.iter().map(|v| (&v.geometry, &v.origin)).collect()
        } else {
            l.collision
                .iter()
                .map(|c| (&c.geometry, &c.origin))
                .collect()
        };
        for (g, o) in geoms {
            shapes.push(shape_of(path, g, &pose(o), &element)?);
        }
        let mass_kg = if shapes.is_empty() {
            shapes.push(ShapeSpec::cuboid([0.0; 3], [0.0025; 3]));
            0.001
        } else if l.inertial.mass.value > 0.0 {
            l.inertial.mass.value
        } else {
            shapes.iter().map(ShapeSpec::volume_m3).sum::<f64>() * DEFAULT_DENSITY_KG_M3
        };
        if !mass_kg.is_finite() || mass_kg <= 0.0 {
            return Err(OrigamiError::bad_file(
                path,
                Some(&element),
                format!("mass {mass_kg} kg"),
            ));
        }
        links.push(LinkSpec {
            name: l.name.clone(),
            mass_kg,
            friction: DEFAULT_FRICTION,
            shapes,
        });
    }
    let mut joints = Vec::with_capacity(robot.joints.len());
    for j in &robot.joints {
        let element = format!("joint {}", j.name);
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => JointKind::Revolute,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            ref other => {
                return Err(OrigamiError::bad_file(
                    path,
                    Some(&element),
                    format!(
                        "joint type {other:?} is not supported (revolute, continuous, prismatic, fixed)"
                    ),
                ));
            }
        };
        let axis = Vector3::from(*j.axis.xyz);
        let axis = Unit::try_new(axis, 1e-9).ok_or_else(|| {
            OrigamiError::bad_file(
                path,
                Some(&element),
                format!("axis {:?} has no direction", *j.axis.xyz),
            )
        })?;
        let limits = match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Prismatic => {
                let (lo, hi) = (j.limit.lower, j.limit.upper);
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(OrigamiError::bad_file(
                        path,
                        Some(&element),
                        format!(
                            "limit lower {lo} upper {hi}: a {kind:?} joint needs finite limits"
                        ),
                    ));
                }
                Some([lo, hi])
            }
            _ => None,
        };
        let (friction, damping) = j
            .dynamics
            .as_ref()
            .map_or((0.0, 0.0), |d| (d.friction, d.damping));
        joints.push(JointSpec {
            name: j.name.clone(),
            parent: index(&j.parent.link, &element)?,
            child: index(&j.child.link, &element)?,
            kind,
            origin: pose(&j.origin),
            axis,
            limits,
            friction,
            damping,
        });
    }
    let is_child: Vec<bool> = (0..links.len())
        .map(|l| joints.iter().any(|j| j.child == l))
        .collect();
    let roots: Vec<usize> = (0..links.len()).filter(|&l| !is_child[l]).collect();
    let [root] = roots[..] else {
        return Err(OrigamiError::bad_file(
            path,
            Some("robot"),
            format!(
                "{} links without a parent joint (a tree has one root)",
                roots.len()
            ),
        ));
    };
    // Parents before children, as ObjectSpec needs (URDF allows any order).
    let mut ordered = Vec::with_capacity(joints.len());
    let mut reached = vec![false; links.len()];
    reached[root] = true;
    while !joints.is_empty() {
        let Some(i) = joints.iter().position(|j| reached[j.parent]) else {
            return Err(OrigamiError::bad_file(
                path,
                Some(&format!("joint {}", joints[0].name)),
                "not connected to the root (a cycle or a second tree)",
            ));
        };
        let j = joints.remove(i);
        reached[j.child] = true;
        ordered.push(j);
    }
    let name = if robot.name.is_empty() {
        path.display().to_string()
    } else {
        robot.name.clone()
    };
    let spec = ObjectSpec {
        name,
        links,
        joints: ordered,
        root,
    };
    spec.validate()
        .map_err(|e| OrigamiError::bad_file(path, None, e.to_string()))?;
    Ok(spec)
}
