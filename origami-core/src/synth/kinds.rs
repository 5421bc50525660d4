//! The four synthetic mechanisms: folding ruler, utility knife, spatial lamp, branching tree.
//!
//! Every link's local frame has z up when the object rests on the table (z = 0 is the table
//! plane for the root); x runs along the object's length. Sizes are those of real objects so
//! that depth noise and quantisation (1 mm) have their real relative weight.

use super::mechanism::{Cuboid, JointSpec, LinkGeometry, Mechanism};
use crate::error::OrigamiError;
use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

/// Which synthetic mechanism to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MechanismKind {
    /// Folding ruler: 3 links in a chain, 2 revolute joints with parallel axes normal to the table.
    Ruler,
    /// Utility knife: handle and blade carrier, 1 prismatic joint along the handle.
    Knife,
    /// Spatial desk lamp: base, lower arm, upper arm, head; 3 revolute joints, no two consecutive
    /// axes parallel.
    Lamp,
    /// Branching tree of 5 links: the root carries a swinging arm (with a folding tip) and a
    /// slider (with a lid); 3 revolute and 1 prismatic joint with tilted axes.
    Tree,
}

impl MechanismKind {
    /// All kinds, in the order the command lines list them.
    pub const ALL: [Self; 4] = [Self::Ruler, Self::Knife, Self::Lamp, Self::Tree];

    /// The lowercase name used on command lines and in `truth.json`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ruler => "ruler",
            Self::Knife => "knife",
            Self::Lamp => "lamp",
            Self::Tree => "tree",
        }
    }

    /// Builds the mechanism (links, joints, limits) in its own frames.
    pub fn mechanism(self) -> Mechanism {
        match self {
            Self::Ruler => ruler(),
            Self::Knife => knife(),
            Self::Lamp => lamp(),
            Self::Tree => tree(),
        }
    }

    /// The configuration a demonstration starts near: links spread out so that every link is
    /// well visible in frame 0, where the keypoints are chosen (as a person would lay the
    /// object out before recording).
    pub fn rest_configuration(self) -> Vec<f64> {
        match self {
            Self::Ruler => vec![0.9, 0.9],
            Self::Knife => vec![0.02],
            Self::Lamp => vec![0.0, -0.1, 0.0],
            Self::Tree => vec![0.0, 0.025, 0.4, 0.4],
        }
    }

    /// Yaw of the object on the table (about the world's vertical) before the per-seed jitter,
    /// chosen so that the camera sees the object's long side.
    pub(crate) fn base_yaw(self) -> f64 {
        match self {
            Self::Knife => 0.25,
            Self::Ruler | Self::Lamp | Self::Tree => 0.0,
        }
    }
}

impl fmt::Display for MechanismKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MechanismKind {
    type Err = OrigamiError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s.trim().to_ascii_lowercase())
            .ok_or_else(|| {
                OrigamiError::invalid(format!(
                    "unknown mechanism kind {s:?}: expected ruler, knife, lamp or tree"
                ))
            })
    }
}

/// Folding-ruler segment: hinge-to-hinge pitch of a standard 2 m wooden folding rule
/// (10 segments of 200 mm), 16 mm wide, 4 mm thick.
pub const RULER_PITCH: f64 = 0.200;
/// Width of a ruler segment (m).
pub const RULER_WIDTH: f64 = 0.016;
/// Thickness of a ruler segment (m).
pub const RULER_THICKNESS: f64 = 0.004;

/// Three stacked segments. Each segment's frame sits at its proximal hinge (the root's at its
/// free end), on the segment's bottom face; the box reaches half a width past each hinge, as the
/// rounded, riveted ends of a real ruler overlap. The child lies on top of its parent (4 mm
/// higher), so folding never interpenetrates. The joints fold in a zigzag, like a real ruler:
/// joint 1 turns about +z, joint 2 about -z, each from straight (0) to nearly folded (0.9 pi).
fn ruler() -> Mechanism {
    let (w, h) = (RULER_WIDTH, RULER_THICKNESS);
    let segment = |name: &str| {
        let b = Cuboid::new(
            [RULER_PITCH / 2.0, 0.0, h / 2.0],
            [RULER_PITCH / 2.0 + w / 2.0, w / 2.0, h / 2.0],
        );
        LinkGeometry::new(name, vec![b])
    };
    let hinge = [RULER_PITCH, 0.0, h];
    Mechanism {
        links: vec![
            segment("segment 1"),
            segment("segment 2"),
            segment("segment 3"),
        ],
        joints: vec![
            JointSpec::revolute(0, 1, hinge, [0.0, 0.0, 1.0], [0.0, 0.9 * PI]),
            JointSpec::revolute(1, 2, hinge, [0.0, 0.0, -1.0], [0.0, 0.9 * PI]),
        ],
        root: 0,
    }
}

/// Travel of the knife's blade carrier (m): from 10 mm of blade showing to 50 mm.
pub const KNIFE_TRAVEL: f64 = 0.040;

/// An 18 mm snap-off utility knife lying on its side: handle 150 x 25 x 18 mm; the carrier is the
/// 18 mm blade (0.6 mm thick, 100 mm long, 10 mm of it past the handle's nose at q = 0) plus the
/// thumb knob (25 x 16 x 7 mm) riding on the handle's top. The knob is always in view and the
/// blade tip never fully retracts, so the carrier stays observable in every configuration;
/// blade points inside the handle are occluded by it.
fn knife() -> Mechanism {
    let handle = Cuboid::new([0.075, 0.0, 0.009], [0.075, 0.0125, 0.009]);
    let blade = Cuboid::new([0.110, 0.0, 0.009], [0.050, 0.009, 0.0003]);
    let knob = Cuboid::new([0.0575, 0.0, 0.0215], [0.0125, 0.008, 0.0035]);
    Mechanism {
        links: vec![
            LinkGeometry::new("handle", vec![handle]),
            LinkGeometry::new("blade carrier", vec![blade, knob]),
        ],
        joints: vec![JointSpec::prismatic(
            0,
            1,
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, KNIFE_TRAVEL],
        )],
        root: 0,
    }
}

/// Lean of the lamp's lower arm from the vertical (rad).
const LAMP_LEAN: f64 = 25.0 * PI / 180.0;
/// Droop of the upper arm below the horizontal at q = 0 (rad).
const LAMP_DROOP: f64 = 20.0 * PI / 180.0;
/// Length of each lamp arm (m).
pub const LAMP_ARM: f64 = 0.22;

/// A desk lamp: base plate 130 x 130 x 25 mm; the lower arm (20 x 20 x 220 mm, leaning 25
/// degrees forward) yaws about the vertical through the base's centre; the upper arm (220 mm,
/// drooping 20 degrees) pitches at the elbow about the horizontal normal to the arms' plane; the
/// head (shade 90 x 70 x 50 mm) swivels about the axis perpendicular to the upper arm within the
/// arms' plane. Consecutive axes: z, y, then (sin 20deg, 0, cos 20deg) — none parallel.
fn lamp() -> Mechanism {
    let (sa, ca) = LAMP_LEAN.sin_cos();
    let (sb, cb) = LAMP_DROOP.sin_cos();
    let d1 = [sa, 0.0, ca];
    let d2 = [cb, 0.0, -sb];
    let along = |d: [f64; 3], s: f64| [d[0] * s, d[1] * s, d[2] * s];
    let y = [0.0, 1.0, 0.0];
    let base = Cuboid::new([0.0, 0.0, 0.0125], [0.065, 0.065, 0.0125]);
    let lower =
        Cuboid::new(along(d1, LAMP_ARM / 2.0), [0.01, 0.01, LAMP_ARM / 2.0]).rotated(y, LAMP_LEAN);
    let upper =
        Cuboid::new(along(d2, LAMP_ARM / 2.0), [LAMP_ARM / 2.0, 0.01, 0.01]).rotated(y, LAMP_DROOP);
    let head_axis = [sb, 0.0, cb];
    let head_centre = [0.045 * cb - 0.02 * sb, 0.0, -0.045 * sb - 0.02 * cb];
    let head = Cuboid::new(head_centre, [0.045, 0.035, 0.025]).rotated(y, LAMP_DROOP);
    Mechanism {
        links: vec![
            LinkGeometry::new("base", vec![base]),
            LinkGeometry::new("lower arm", vec![lower]),
            LinkGeometry::new("upper arm", vec![upper]),
            LinkGeometry::new("head", vec![head]),
        ],
        joints: vec![
            JointSpec::revolute(0, 1, [0.0, 0.0, 0.025], [0.0, 0.0, 1.0], [-1.0, 1.0]),
            JointSpec::revolute(1, 2, along(d1, LAMP_ARM), y, [-0.7, 0.4]),
            JointSpec::revolute(2, 3, along(d2, LAMP_ARM), head_axis, [-1.0, 1.0]),
        ],
        root: 0,
    }
}

/// Direction of the tree's slider in the root's frame: 20 degrees off the plate's long side.
const TREE_SLIDE_YAW: f64 = 20.0 * PI / 180.0;
/// Travel of the tree's slider (m).
pub const TREE_TRAVEL: f64 = 0.050;
/// The tree's block: length along the slide, depth (front to back) and height (m). Its lid has
/// the same length and depth.
pub const TREE_BLOCK: [f64; 3] = [0.100, 0.050, 0.040];
/// Thickness of the block's lid (m).
const TREE_LID_THICKNESS: f64 = 0.005;
/// Where the block's centre starts along the slide, from the slide's origin (m).
const TREE_BLOCK_START: f64 = 0.015;

/// A 5-link tree on a 240 x 120 x 20 mm plate (link 0). Branch A: an arm (100 x 28 x 16 mm, link 1)
/// swings about a tilted near-vertical axis at the plate's left end and carries a folding tip
/// (80 x 24 x 12 mm, link 3) hinged about a tilted cross axis. Branch B: a block (a case,
/// 100 x 50 x 40 mm, link 2) slides 50 mm along a direction 20 degrees off the plate's long side
/// and carries a flip lid (100 x 50 x 5 mm, link 4) hinged along the block's left top edge (the
/// end towards the arm), opening up to 80 degrees.
///
/// The lid's hinge runs front to back, normal to the block's front face: that face (100 x 40
/// mm, turned towards the camera) is never covered by the lid, and its points lie up to 108 mm
/// from the hinge, so the block keeps a well spread set of points that move unlike the lid's. (A
/// hinge along the front top edge would lie in the plane of the front face, the one face of the
/// block the camera sees well, and leave every block point within the block's height of the
/// hinge, moving almost as the lid does.)
fn tree() -> Mechanism {
    let z = [0.0, 0.0, 1.0];
    let (s, c) = TREE_SLIDE_YAW.sin_cos();
    let u = [c, s, 0.0];
    // `v` points from the block's front (towards the camera) to its back.
    let v = [-s, c, 0.0];
    let [len, depth, height] = TREE_BLOCK;
    let plate = Cuboid::new([0.0, 0.0, 0.01], [0.12, 0.06, 0.01]);
    let arm = Cuboid::new([-0.05, 0.0, 0.008], [0.05, 0.014, 0.008]);
    let tip = Cuboid::new([-0.04, 0.0, 0.0], [0.04, 0.012, 0.006]);
    // The block's frame sits on the plate's top, where the slide starts; the block stands on it.
    let (cx, cy) = (TREE_BLOCK_START * u[0], TREE_BLOCK_START * u[1]);
    let block = Cuboid::new(
        [cx, cy, height / 2.0],
        [len / 2.0, depth / 2.0, height / 2.0],
    )
    .rotated(z, TREE_SLIDE_YAW);
    // The lid's frame sits on the hinge, the middle of the block's left top edge; the lid lies
    // on the block's top.
    let hinge = [cx - len / 2.0 * u[0], cy - len / 2.0 * u[1], height];
    let lid = Cuboid::new(
        [len / 2.0 * u[0], len / 2.0 * u[1], TREE_LID_THICKNESS / 2.0],
        [len / 2.0, depth / 2.0, TREE_LID_THICKNESS / 2.0],
    )
    .rotated(z, TREE_SLIDE_YAW);
    Mechanism {
        links: vec![
            LinkGeometry::new("plate", vec![plate]),
            LinkGeometry::new("arm", vec![arm]),
            LinkGeometry::new("block", vec![block]),
            LinkGeometry::new("tip", vec![tip]),
            LinkGeometry::new("lid", vec![lid]),
        ],
        joints: vec![
            JointSpec::revolute(0, 1, [-0.10, 0.0, 0.02], [0.25, -0.2, 1.0], [-0.9, 0.9]),
            JointSpec::prismatic(0, 2, [0.0, -0.015, 0.02], u, [0.0, TREE_TRAVEL]),
            JointSpec::revolute(1, 3, [-0.10, 0.0, 0.008], [0.15, 1.0, 0.25], [-0.3, 1.2]),
            // About -v, so that positive q lifts the lid's right end off the block; its top then
            // turns left and a little towards the camera, and stays in view up to the stop.
            JointSpec::revolute(2, 4, hinge, [-v[0], -v[1], 0.0], [0.0, 1.4]),
        ],
        root: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::JointType;
    use nalgebra::{Isometry3, Point3, Vector3};

    #[test]
    fn names_round_trip_and_unknown_is_rejected() {
        for k in MechanismKind::ALL {
            assert_eq!(k.to_string().parse::<MechanismKind>().unwrap(), k);
        }
        assert_eq!(
            " Lamp ".parse::<MechanismKind>().unwrap(),
            MechanismKind::Lamp
        );
        let err = "pliers".parse::<MechanismKind>().unwrap_err();
        assert!(
            err.is_bad_input() && err.to_string().contains("pliers"),
            "{err}"
        );
    }

    #[test]
    fn mechanisms_have_the_required_structure() {
        let count =
            |m: &Mechanism, t: JointType| m.joints.iter().filter(|j| j.joint_type == t).count();
        for k in MechanismKind::ALL {
            let m = k.mechanism();
            m.validate().unwrap();
            let rest = k.rest_configuration();
            assert_eq!(rest.len(), m.num_joints());
            assert!(
                m.joints
                    .iter()
                    .zip(&rest)
                    .all(|(j, &q)| q >= j.limits[0] && q <= j.limits[1]),
                "{k}"
            );
        }
        let ruler = MechanismKind::Ruler.mechanism();
        assert_eq!(
            (ruler.num_links(), count(&ruler, JointType::Revolute)),
            (3, 2)
        );
        assert!(ruler.joints.iter().all(|j| j.axis_local.z.abs() > 0.999));
        let knife = MechanismKind::Knife.mechanism();
        assert_eq!(
            (knife.num_links(), count(&knife, JointType::Prismatic)),
            (2, 1)
        );
        let lamp = MechanismKind::Lamp.mechanism();
        assert_eq!(
            (lamp.num_links(), count(&lamp, JointType::Revolute)),
            (4, 3)
        );
        for w in lamp.joints.windows(2) {
            assert!(
                w[0].axis_local.dot(&w[1].axis_local).abs() < 0.95,
                "consecutive lamp axes parallel"
            );
        }
        let tree = MechanismKind::Tree.mechanism();
        assert_eq!(tree.num_links(), 5);
        assert!(count(&tree, JointType::Prismatic) >= 1 && count(&tree, JointType::Revolute) >= 2);
        let root_children = tree.joints.iter().filter(|j| j.parent == tree.root).count();
        let grandchildren = tree.joints.iter().filter(|j| j.parent != tree.root).count();
        assert!(root_children == 2 && grandchildren >= 1);
    }

    #[test]
    fn tree_block_stays_on_the_plate_and_the_lid_on_top_of_it() {
        let m = MechanismKind::Tree.mechanism();
        let block = &m.links[2].boxes[0];
        let height = TREE_BLOCK[2];
        for slide in [0.0, TREE_TRAVEL] {
            for lid in [0.0, 0.7, 1.4] {
                let poses = m.forward(&Isometry3::identity(), &[0.0, slide, 0.0, lid]);
                for c in block.corners() {
                    let p = poses[2] * c;
                    assert!(
                        p.x.abs() <= 0.12 && p.y.abs() <= 0.06 && (p.z - 0.02).abs() < 0.041,
                        "block corner {p} off the plate at slide {slide}"
                    );
                    assert!(p.z >= 0.02 - 1e-12, "block below the plate's top");
                }
                // In the block's frame, the lid never dips below the block's top.
                let lid_in_block = poses[2].inverse() * poses[4];
                for c in m.links[4].boxes[0].corners() {
                    let p = lid_in_block * c;
                    assert!(
                        p.z >= height - 1e-12,
                        "lid corner {p} inside the block at {lid}"
                    );
                }
            }
        }
        // The hinge is normal to the block's front face, so the lid swings beside that face and
        // never covers it.
        let front = block.pose.rotation * -Vector3::y();
        assert!(m.joints[3].axis_local.dot(&front).abs() > 1.0 - 1e-12);
        assert!(front.y < -0.9, "the front faces -y, towards the camera");
    }

    #[test]
    fn knife_knob_stays_on_the_handle_and_blade_tip_outside() {
        let m = MechanismKind::Knife.mechanism();
        for q in [0.0, KNIFE_TRAVEL] {
            let poses = m.forward(&Isometry3::identity(), &[q]);
            let knob = &m.links[1].boxes[1];
            let xs: Vec<f64> = knob.corners().iter().map(|p| (poses[1] * p).x).collect();
            assert!(
                xs.iter().all(|&x| (0.0..=0.15).contains(&x)),
                "knob leaves the slot at q = {q}"
            );
            let tip = poses[1] * Point3::new(0.16, 0.0, 0.009);
            assert!(tip.x >= 0.16 - 1e-12, "blade tip hidden at q = {q}");
        }
    }
}
