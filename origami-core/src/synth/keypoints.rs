//! Choosing the keypoints in frame 0, as a grid on a SAM mask would: rays through a jittered
//! pixel grid over the object, the first surface each ray meets, N of those at random.

use super::observe::{BoxTable, FrameGeometry, SurfacePoint};
use crate::camera::Intrinsics;
use nalgebra::{Point3, Vector3};
use rand::RngExt;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Every link gets at least this many keypoints (fewer only when N < 12 L: then N / L each),
/// taken from the links with the most, so that every link can be segmented and aligned.
pub const MIN_POINTS_PER_LINK: usize = 12;
/// The grid aims at this many visible candidates per keypoint before choosing.
const CANDIDATES_PER_POINT: f64 = 8.0;
/// The finest grid step (pixels) tried when the object is small in the image.
const MIN_STEP_PX: f64 = 1.0 / 16.0;

/// A keypoint: a point fixed on a link's surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// The link it lies on (its true label).
    pub link: usize,
    /// Which of the link's boxes it lies on.
    pub cuboid: usize,
    /// Position in the link's local frame (m).
    pub local: Point3<f64>,
    /// Outward unit normal of its face, link frame.
    pub normal: Vector3<f64>,
}

impl Keypoint {
    /// The keypoint as a surface point of `table`.
    pub(crate) fn surface(&self, table: &BoxTable) -> SurfacePoint {
        SurfacePoint {
            link: self.link,
            cuboid: table.index(self.link, self.cuboid),
            local: self.local,
            normal: self.normal,
        }
    }
}

/// The least number of keypoints per link for N points on L links.
pub fn min_points_per_link(num_points: usize, num_links: usize) -> usize {
    MIN_POINTS_PER_LINK.min(num_points / num_links.max(1))
}

/// Visible surface points under a jittered grid of step `step` pixels over `area` (u0, v0, u1, v1).
fn grid_hits(
    geom: &FrameGeometry,
    table: &BoxTable,
    k: &Intrinsics,
    area: [f64; 4],
    step: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<Keypoint> {
    let cols = ((area[2] - area[0]) / step).ceil() as usize;
    let rows = ((area[3] - area[1]) / step).ceil() as usize;
    let mut out = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let u = area[0] + (c as f64 + rng.random_range(0.0..1.0)) * step;
            let v = area[1] + (r as f64 + rng.random_range(0.0..1.0)) * step;
            let dir = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
            let Some(hit) = geom.cast(&dir) else { continue };
            // The same test every later frame applies, so frame 0 shows every chosen point.
            if !geom.visible(&hit.point, &hit.normal, hit.cuboid, k) {
                continue;
            }
            let link = table.boxes[hit.cuboid].link;
            let inv = geom.link_poses[link].inverse();
            out.push(Keypoint {
                link,
                cuboid: table.local_index(hit.cuboid),
                local: inv * hit.point,
                normal: (inv.rotation * hit.normal).normalize(),
            });
        }
    }
    out
}

/// The image rectangle covered by the projections of all box corners, clipped to the image.
fn object_area(geom: &FrameGeometry, table: &BoxTable, k: &Intrinsics) -> [f64; 4] {
    let mut a = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for b in &table.boxes {
        let cuboid = super::mechanism::Cuboid {
            pose: b.pose,
            half_extents: b.half,
        };
        for c in cuboid.corners() {
            if let Some([u, v]) = k.project((geom.link_poses[b.link] * c).coords.into()) {
                a = [a[0].min(u), a[1].min(v), a[2].max(u), a[3].max(v)];
            }
        }
    }
    [
        a[0].max(0.0),
        a[1].max(0.0),
        a[2].min(k.width as f64),
        a[3].min(k.height as f64),
    ]
}

/// Chooses `num_points` keypoints visible at the frame `geom` shows, spread over the links in
/// proportion to their visible image area, with at least [`min_points_per_link`] per link.
/// Errs with a reason when a link shows too little surface (the caller tries another start).
pub(crate) fn sample_keypoints(
    geom: &FrameGeometry,
    table: &BoxTable,
    num_links: usize,
    num_points: usize,
    k: &Intrinsics,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Keypoint>, String> {
    let area = object_area(geom, table, k);
    if !(area[2] > area[0] && area[3] > area[1]) {
        return Err("the object is outside the image".into());
    }
    let want = CANDIDATES_PER_POINT * num_points as f64;
    let mut hits = grid_hits(geom, table, k, area, 1.0, rng);
    if (hits.len() as f64) < want {
        // Each hit at step 1 stands for about one pixel of visible area; refine to reach `want`.
        let step = (hits.len().max(1) as f64 / want).sqrt().max(MIN_STEP_PX);
        hits = grid_hits(geom, table, k, area, step, rng);
    }
    if hits.len() < num_points {
        return Err(format!(
            "only {} visible surface points for {num_points} keypoints",
            hits.len()
        ));
    }
    let min = min_points_per_link(num_points, num_links);
    let mut order: Vec<usize> = (0..hits.len()).collect();
    order.shuffle(rng);
    let mut chosen: Vec<Vec<usize>> = vec![Vec::new(); num_links];
    let mut spare: Vec<Vec<usize>> = vec![Vec::new(); num_links];
    for (rank, &h) in order.iter().enumerate() {
        let bucket = if rank < num_points {
            &mut chosen
        } else {
            &mut spare
        };
        bucket[hits[h].link].push(h);
    }
    for l in 0..num_links {
        while chosen[l].len() < min {
            let Some(extra) = spare[l].pop() else {
                let shown = chosen[l].len();
                return Err(format!(
                    "link {l} shows only {shown} surface points, fewer than {min}"
                ));
            };
            // The link with the most points gives one up; it keeps more than `min` (pigeonhole).
            let donor = (0..num_links)
                .max_by_key(|&d| (chosen[d].len(), std::cmp::Reverse(d)))
                .unwrap_or(l);
            chosen[donor].pop();
            chosen[l].push(extra);
        }
    }
    let mut picked: Vec<Keypoint> = chosen.into_iter().flatten().map(|h| hits[h]).collect();
    // Keypoint order carries no information about the links.
    picked.shuffle(rng);
    Ok(picked)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::mechanism::{Cuboid, JointSpec, LinkGeometry, Mechanism};
    use nalgebra::Isometry3;
    use rand::SeedableRng;

    /// A large plate and a small tab beside it, 0.5 m in front of the camera, facing it.
    fn plate_and_tab() -> Mechanism {
        Mechanism {
            links: vec![
                LinkGeometry::new(
                    "plate",
                    vec![Cuboid::new([-0.02, 0.0, 0.5], [0.1, 0.1, 0.005])],
                ),
                LinkGeometry::new(
                    "tab",
                    vec![Cuboid::new([0.1, 0.0, 0.5], [0.005, 0.005, 0.005])],
                ),
            ],
            joints: vec![JointSpec::revolute(
                0,
                1,
                [0.1, 0.0, 0.5],
                [0.0, 1.0, 0.0],
                [-1.0, 1.0],
            )],
            root: 0,
        }
    }

    #[test]
    fn points_follow_area_and_every_link_gets_its_minimum() {
        let m = plate_and_tab();
        let table = BoxTable::new(&m);
        let poses = vec![Isometry3::identity(); 2];
        let g = FrameGeometry::new(&table, &poses);
        let k = Intrinsics::default_256();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let kps = sample_keypoints(&g, &table, 2, 200, &k, &mut rng).unwrap();
        assert_eq!(kps.len(), 200);
        // The tab's front face is 1 cm x 1 cm against the plate's 20 x 20 cm (minus its overlap):
        // by area it would get one point or none; the rule gives it 12.
        let tab = kps.iter().filter(|p| p.link == 1).count();
        assert_eq!(tab, MIN_POINTS_PER_LINK);
        for p in &kps {
            let (pos, n) = g.place(&p.surface(&table));
            assert!(g.visible(&pos, &n, table.index(p.link, p.cuboid), &k));
            let b = &m.links[p.link].boxes[p.cuboid];
            let in_box = b.pose.inverse() * p.local;
            assert!(b.contains_local(&in_box, 1e-9), "point off its box");
            assert!((n.norm() - 1.0).abs() < 1e-12);
        }
        // Mostly the plate's front face, seen face-on (normal towards the camera).
        let facing = kps.iter().filter(|p| p.normal.z < -0.99).count();
        assert!(facing > 150, "{facing}");
    }

    #[test]
    fn too_few_points_on_a_link_is_reported() {
        let m = plate_and_tab();
        let table = BoxTable::new(&m);
        // Hide the tab behind the plate.
        let poses = vec![
            Isometry3::identity(),
            Isometry3::translation(-0.12, 0.0, 0.1),
        ];
        let g = FrameGeometry::new(&table, &poses);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let err =
            sample_keypoints(&g, &table, 2, 100, &Intrinsics::default_256(), &mut rng).unwrap_err();
        assert!(err.contains("link 1"), "{err}");
    }
}
