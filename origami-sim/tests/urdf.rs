//! Loading a PartNet-Mobility style URDF with OBJ meshes that the test writes: joint kinds,
//! limits, a round trip of q through the scene, and errors that name the file and element.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use origami_sim::urdf::load_urdf;
use origami_sim::{JointKind, Scene, SceneConfig};
use std::path::Path;

/// An OBJ box of the given size centred on `c` (8 vertices, 12 triangles).
fn obj_box(c: [f64; 3], size: [f64; 3]) -> String {
    let mut s = String::from("# box\n");
    for i in 0..8 {
        let sx = if i & 1 == 0 { -0.5 } else { 0.5 };
        let sy = if i & 2 == 0 { -0.5 } else { 0.5 };
        let sz = if i & 4 == 0 { -0.5 } else { 0.5 };
        s += &format!(
            "v {} {} {}\n",
            c[0] + sx * size[0],
            c[1] + sy * size[1],
            c[2] + sz * size[2]
        );
    }
    for f in [
        "1 2 4", "1 4 3", "5 7 8", "5 8 6", "1 5 6", "1 6 2", "3 4 8", "3 8 7", "1 3 7", "1 7 5",
        "2 6 8", "2 8 4",
    ] {
        s += &format!("f {f}\n");
    }
    s
}

const URDF: &str = r#"<?xml version="1.0"?>
<robot name="cabinet">
  <link name="base"/>
  <link name="body">
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="textured_objs/body.obj"/></geometry></collision>
  </link>
  <link name="lid">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="textured_objs/lid.obj"/></geometry></visual>
  </link>
  <link name="drawer">
    <collision><origin xyz="0.04 0 0" rpy="0 0 0"/><geometry><box size="0.08 0.06 0.02"/></geometry></collision>
  </link>
  <link name="knob">
    <collision><geometry><cylinder radius="0.01" length="0.01"/></geometry></collision>
  </link>
  <joint name="joint_fixed" type="fixed">
    <origin xyz="0 0 0.04" rpy="0 0 0"/><parent link="base"/><child link="body"/>
  </joint>
  <joint name="joint_lid" type="revolute">
    <origin xyz="-0.05 0 0.04" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <parent link="body"/><child link="lid"/>
    <limit lower="-1.2" upper="0" effort="1" velocity="1"/>
    <dynamics damping="0.001" friction="0.002"/>
  </joint>
  <joint name="joint_drawer" type="prismatic">
    <origin xyz="0.05 0 -0.01" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <parent link="body"/><child link="drawer"/>
    <limit lower="0" upper="0.05" effort="1" velocity="1"/>
  </joint>
  <joint name="joint_knob" type="continuous">
    <origin xyz="0 0.05 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
    <parent link="body"/><child link="knob"/>
  </joint>
</robot>
"#;

fn write_object(dir: &Path, urdf: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(dir.join("textured_objs")).unwrap();
    std::fs::write(
        dir.join("textured_objs/body.obj"),
        obj_box([0.0; 3], [0.1, 0.1, 0.08]),
    )
    .unwrap();
    std::fs::write(
        dir.join("textured_objs/lid.obj"),
        obj_box([0.05, 0.0, 0.005], [0.1, 0.1, 0.01]),
    )
    .unwrap();
    let p = dir.join("mobility.urdf");
    std::fs::write(&p, urdf).unwrap();
    p
}

#[test]
fn mobility_urdf_loads_with_every_joint_kind_and_round_trips_q() {
    let dir = tempfile::tempdir().unwrap();
    let obj = load_urdf(&write_object(dir.path(), URDF)).unwrap();
    assert_eq!(obj.links.len(), 5);
    assert_eq!(obj.links[obj.root].name, "base");
    let kinds: Vec<JointKind> = obj.joints.iter().map(|j| j.kind).collect();
    assert_eq!(
        kinds,
        [
            JointKind::Fixed,
            JointKind::Revolute,
            JointKind::Prismatic,
            JointKind::Revolute
        ]
    );
    assert_eq!(obj.dof(), 3);
    assert_eq!(obj.q_limits()[0], [-1.2, 0.0]);
    assert_eq!(obj.q_limits()[1], [0.0, 0.05]);
    assert!(
        obj.joints[3].limits.is_none(),
        "continuous joints have no limits"
    );
    assert_eq!(obj.joints[1].friction, 0.002);
    assert_eq!(obj.links[2].mass_kg, 0.05);
    // The lid's hull is its OBJ box: 8 points, 10 cm long.
    let origami_sim::ShapeSpec::ConvexHull { points_m } = &obj.links[2].shapes[0] else {
        panic!("lid should be a hull")
    };
    assert_eq!(points_m.len(), 8);
    let root = Isometry3::from_parts(
        Translation3::new(0.25, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3),
    );
    let q = [-0.5, 0.02, 1.0];
    let scene = Scene::new(
        &obj,
        &SceneConfig::default(),
        &root,
        &q,
        &[0.0, -1.2, 1.2, 0.0, 0.0, 0.0],
    )
    .unwrap();
    let back = scene.object_configuration();
    for (a, b) in q.iter().zip(&back) {
        assert!((a - b).abs() < 1e-5, "{q:?} -> {back:?}");
    }
    // The lid's hinge axis in the world is the body's y turned by the root's yaw.
    let (_, axis) = scene.joint_axes_world()[0];
    let want = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3) * Vector3::y();
    assert!((axis.into_inner() - want).norm() < 1e-6);
}

#[test]
fn bad_urdf_files_name_the_file_and_the_element() {
    let dir = tempfile::tempdir().unwrap();
    let msg = |urdf: &str| {
        let p = write_object(dir.path(), urdf);
        load_urdf(&p).unwrap_err().to_string()
    };
    let m = msg("<robot name='x'><link name='a'>");
    assert!(
        m.contains("mobility.urdf") && m.contains("not a URDF"),
        "{m}"
    );
    let m = msg(&URDF.replace("lid.obj", "missing.obj"));
    assert!(m.contains("missing.obj") && m.contains("link lid"), "{m}");
    let m = msg(&URDF.replace("type=\"prismatic\"", "type=\"floating\""));
    assert!(
        m.contains("joint joint_drawer") && m.contains("not supported"),
        "{m}"
    );
    let m = msg(&URDF.replace("<axis xyz=\"1 0 0\"/>", "<axis xyz=\"0 0 0\"/>"));
    assert!(
        m.contains("joint joint_drawer") && m.contains("axis"),
        "{m}"
    );
    let m = msg(&URDF.replace("body.obj", "body.stl"));
    assert!(m.contains("link body") && m.contains("only OBJ"), "{m}");
    let m = msg(&URDF.replace(
        "<parent link=\"body\"/><child link=\"knob\"/>",
        "<parent link=\"nowhere\"/><child link=\"knob\"/>",
    ));
    assert!(
        m.contains("joint joint_knob") && m.contains("nowhere"),
        "{m}"
    );
    // Sizes and origins the physics cannot use: a zero box (its mass share 0/0) and a NaN
    // origin (Rust parses "nan").
    let m = msg(
        &URDF.replace("size=\"0.08 0.06 0.02\"", "size=\"0 0 0\"").replace(
            "<link name=\"drawer\">",
            "<link name=\"drawer\"><inertial><mass value=\"0.02\"/><inertia ixx=\"1e-6\" ixy=\"0\" ixz=\"0\" iyy=\"1e-6\" iyz=\"0\" izz=\"1e-6\"/></inertial>",
        ),
    );
    assert!(
        m.contains("link drawer") && m.contains("half extents"),
        "{m}"
    );
    let m = msg(&URDF.replace("xyz=\"0.05 0 -0.01\"", "xyz=\"nan 0 -0.01\""));
    assert!(
        m.contains("joint joint_drawer") && m.contains("not finite"),
        "{m}"
    );
    std::fs::write(
        dir.path().join("textured_objs/lid.obj"),
        "v 0 0 0\nv 1 x 0\n",
    )
    .unwrap();
    let m = load_urdf(&dir.path().join("mobility.urdf"))
        .unwrap_err()
        .to_string();
    assert!(m.contains("lid.obj") && m.contains("line 2"), "{m}");
    assert!(load_urdf(&dir.path().join("absent.urdf")).is_err());
}
