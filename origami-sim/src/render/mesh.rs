//! Triangle meshes on the CPU: the primitives Rapier's shapes need, generated with outward
//! counter-clockwise winding (the renderer culls back faces of closed primitives), and
//! arbitrary triangle soups (URDF/OBJ meshes) with flat normals, drawn two-sided.

use origami_core::error::{OrigamiError, Result};

/// Vertices (positions and unit normals, metres in the mesh frame) and triangle indices.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshData {
    /// Vertex positions in the mesh frame, metres.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals, one per position.
    pub normals: Vec<[f32; 3]>,
    /// Three indices per triangle, counter-clockwise seen from outside.
    pub indices: Vec<u32>,
    /// Drawn without back-face culling and lit on both sides (meshes of unknown winding).
    pub two_sided: bool,
}

/// One ring of a surface of revolution about the mesh's y axis: radius, height, and the
/// normal's radial and axial parts.
#[derive(Clone, Copy)]
struct ProfilePoint {
    r: f32,
    y: f32,
    nr: f32,
    ny: f32,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn positive_finite(name: &str, v: f32) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(OrigamiError::invalid(format!(
            "mesh {name} must be positive and finite, got {v}"
        )))
    }
}

impl MeshData {
    /// Number of triangles.
    pub fn num_triangles(&self) -> usize {
        self.indices.len() / 3
    }

    /// Checks sizes, index range and finiteness.
    pub fn validate(&self) -> Result<()> {
        if self.positions.is_empty() || self.indices.is_empty() {
            return Err(OrigamiError::invalid(
                "mesh has no vertices or no triangles",
            ));
        }
        if self.normals.len() != self.positions.len() {
            return Err(OrigamiError::invalid(format!(
                "mesh has {} positions but {} normals",
                self.positions.len(),
                self.normals.len()
            )));
        }
        if !self.indices.len().is_multiple_of(3) {
            return Err(OrigamiError::invalid(format!(
                "mesh index count {} is not a multiple of 3",
                self.indices.len()
            )));
        }
        let n = self.positions.len();
        if let Some(i) = self.indices.iter().find(|&&i| i as usize >= n) {
            return Err(OrigamiError::invalid(format!(
                "mesh index {i} out of range for {n} vertices"
            )));
        }
        let finite = |v: &[f32; 3]| v.iter().all(|c| c.is_finite());
        if !self.positions.iter().all(finite) || !self.normals.iter().all(finite) {
            return Err(OrigamiError::invalid(
                "mesh has a non-finite position or normal",
            ));
        }
        Ok(())
    }

    /// A box with the given half-extents (metres), centred at the origin.
    pub fn cuboid(half_extents: [f32; 3]) -> Result<Self> {
        for (a, h) in half_extents.iter().enumerate() {
            positive_finite(&format!("cuboid half-extent {a}"), *h)?;
        }
        let mut m = Self::empty(false);
        for axis in 0..3 {
            for sign in [1.0f32, -1.0] {
                let mut n = [0.0; 3];
                n[axis] = sign;
                // u x v = n keeps the quad counter-clockwise seen from outside.
                let (mut ua, mut va) = ((axis + 1) % 3, (axis + 2) % 3);
                if sign < 0.0 {
                    std::mem::swap(&mut ua, &mut va);
                }
                let base = m.positions.len() as u32;
                for (su, sv) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let mut p = [0.0; 3];
                    p[axis] = sign * half_extents[axis];
                    p[ua] = su * half_extents[ua];
                    p[va] = sv * half_extents[va];
                    m.positions.push(p);
                    m.normals.push(n);
                }
                m.indices
                    .extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
            }
        }
        Ok(m)
    }

    /// A sphere of the given radius: `segments` around, `segments / 2` from pole to pole.
    pub fn ball(radius: f32, segments: u32) -> Result<Self> {
        Self::capsule_impl(radius, 0.0, segments)
    }

    /// A capsule along y: a cylinder of half-height `half_height` capped by hemispheres.
    pub fn capsule(radius: f32, half_height: f32, segments: u32) -> Result<Self> {
        positive_finite("capsule half-height", half_height)?;
        Self::capsule_impl(radius, half_height, segments)
    }

    fn capsule_impl(radius: f32, half_height: f32, segments: u32) -> Result<Self> {
        positive_finite("radius", radius)?;
        let segments = check_segments(segments)?;
        // An even number of stacks puts a ring on the equator, where a capsule's halves meet.
        let half = segments.div_ceil(2);
        let stacks = half + (half & 1);
        let mut profile = Vec::with_capacity(stacks as usize + 2);
        for i in 0..=stacks {
            let theta = std::f32::consts::PI * i as f32 / stacks as f32;
            let (s, c) = theta.sin_cos();
            let (s, c) = if i == 0 || i == stacks {
                (0.0, c.signum())
            } else {
                (s, c)
            };
            let point = |y0: f32| ProfilePoint {
                r: radius * s,
                y: y0 + radius * c,
                nr: s,
                ny: c,
            };
            if 2 * i == stacks && half_height > 0.0 {
                profile.push(point(half_height));
                profile.push(point(-half_height));
            } else {
                profile.push(point(if 2 * i < stacks {
                    half_height
                } else {
                    -half_height
                }));
            }
        }
        let mut m = Self::empty(false);
        m.lathe(&profile, segments);
        Ok(m)
    }

    /// A cylinder along y with flat caps.
    pub fn cylinder(radius: f32, half_height: f32, segments: u32) -> Result<Self> {
        positive_finite("cylinder radius", radius)?;
        positive_finite("cylinder half-height", half_height)?;
        let segments = check_segments(segments)?;
        let p = |r, y, nr, ny| ProfilePoint { r, y, nr, ny };
        let (r, h) = (radius, half_height);
        let mut m = Self::empty(false);
        m.lathe(&[p(0.0, h, 0.0, 1.0), p(r, h, 0.0, 1.0)], segments);
        m.lathe(&[p(r, h, 1.0, 0.0), p(r, -h, 1.0, 0.0)], segments);
        m.lathe(&[p(r, -h, 0.0, -1.0), p(0.0, -h, 0.0, -1.0)], segments);
        Ok(m)
    }

    /// A cone along y: apex at +half_height, base of the given radius at -half_height.
    pub fn cone(radius: f32, half_height: f32, segments: u32) -> Result<Self> {
        positive_finite("cone radius", radius)?;
        positive_finite("cone half-height", half_height)?;
        let segments = check_segments(segments)?;
        let (r, h) = (radius, half_height);
        let len = (4.0 * h * h + r * r).sqrt();
        let (nr, ny) = (2.0 * h / len, r / len);
        let p = |r, y, nr, ny| ProfilePoint { r, y, nr, ny };
        let mut m = Self::empty(false);
        m.lathe(&[p(0.0, h, nr, ny), p(r, -h, nr, ny)], segments);
        m.lathe(&[p(r, -h, 0.0, -1.0), p(0.0, -h, 0.0, -1.0)], segments);
        Ok(m)
    }

    /// A triangle soup (e.g. an OBJ mesh of a URDF link): flat normals, two-sided, any
    /// winding; triangles of zero area are dropped.
    pub fn from_triangles(vertices: &[[f32; 3]], triangles: &[[u32; 3]]) -> Result<Self> {
        if vertices.is_empty() || triangles.is_empty() {
            return Err(OrigamiError::invalid(
                "triangle mesh has no vertices or no triangles",
            ));
        }
        if let Some(v) = vertices.iter().find(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(OrigamiError::invalid(format!(
                "triangle mesh has a non-finite vertex {v:?}"
            )));
        }
        let n = vertices.len();
        let mut m = Self::empty(true);
        for t in triangles {
            if let Some(i) = t.iter().find(|&&i| i as usize >= n) {
                return Err(OrigamiError::invalid(format!(
                    "triangle mesh index {i} out of range for {n} vertices"
                )));
            }
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            let g = cross(sub(b, a), sub(c, a));
            let len = dot(g, g).sqrt();
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            let normal = g.map(|x| x / len);
            let base = m.positions.len() as u32;
            m.positions.extend_from_slice(&[a, b, c]);
            m.normals.extend_from_slice(&[normal; 3]);
            m.indices.extend_from_slice(&[base, base + 1, base + 2]);
        }
        if m.indices.is_empty() {
            return Err(OrigamiError::invalid(
                "triangle mesh has only triangles of zero area",
            ));
        }
        Ok(m)
    }

    fn empty(two_sided: bool) -> Self {
        Self {
            positions: Vec::new(),
            normals: Vec::new(),
            indices: Vec::new(),
            two_sided,
        }
    }

    /// Revolves a profile about y, one ring per profile point (a single vertex where the
    /// radius is zero), joining consecutive rings; each triangle is turned to face along its
    /// vertices' normals, so the profile's direction does not matter.
    fn lathe(&mut self, profile: &[ProfilePoint], segments: u32) {
        let seg = segments as usize;
        let mut rings: Vec<Vec<u32>> = Vec::with_capacity(profile.len());
        for p in profile {
            let start = self.positions.len() as u32;
            if p.r == 0.0 {
                self.positions.push([0.0, p.y, 0.0]);
                self.normals.push([0.0, p.ny.signum(), 0.0]);
                rings.push(vec![start; seg]);
            } else {
                for k in 0..seg {
                    let phi = std::f32::consts::TAU * k as f32 / seg as f32;
                    let (s, c) = phi.sin_cos();
                    self.positions.push([p.r * c, p.y, p.r * s]);
                    self.normals.push([p.nr * c, p.ny, p.nr * s]);
                }
                rings.push((start..start + seg as u32).collect());
            }
        }
        for w in rings.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            for k in 0..seg {
                let k1 = (k + 1) % seg;
                self.push_facing(a[k], a[k1], b[k1]);
                self.push_facing(a[k], b[k1], b[k]);
            }
        }
    }

    /// Adds a triangle unless degenerate, wound counter-clockwise about its vertex normals.
    fn push_facing(&mut self, i: u32, j: u32, k: u32) {
        if i == j || j == k || i == k {
            return;
        }
        let [a, b, c] = [i, j, k].map(|x| self.positions[x as usize]);
        let g = cross(sub(b, a), sub(c, a));
        let n = [i, j, k]
            .map(|x| self.normals[x as usize])
            .iter()
            .fold([0.0; 3], |s, v| [s[0] + v[0], s[1] + v[1], s[2] + v[2]]);
        if dot(g, g) == 0.0 {
            return;
        }
        if dot(g, n) >= 0.0 {
            self.indices.extend_from_slice(&[i, j, k]);
        } else {
            self.indices.extend_from_slice(&[i, k, j]);
        }
    }
}

fn check_segments(segments: u32) -> Result<u32> {
    if (3..=1024).contains(&segments) {
        Ok(segments)
    } else {
        Err(OrigamiError::invalid(format!(
            "mesh segments must be in 3..=1024, got {segments}"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every triangle of a convex mesh around the origin faces away from it, and its vertex
    /// normals agree with its geometric normal.
    fn assert_outward(m: &MeshData) {
        m.validate().unwrap();
        for t in m.indices.chunks(3) {
            let [a, b, c] = [0, 1, 2].map(|i| m.positions[t[i] as usize]);
            let g = cross(sub(b, a), sub(c, a));
            let centroid = [0, 1, 2].map(|i| (a[i] + b[i] + c[i]) / 3.0);
            assert!(dot(g, centroid) > 0.0, "inward triangle {t:?}");
            for &i in t {
                assert!(dot(g, m.normals[i as usize]) > 0.0);
            }
        }
        for n in &m.normals {
            assert!((dot(*n, *n) - 1.0).abs() < 1e-5);
        }
    }

    fn area(m: &MeshData) -> f32 {
        m.indices
            .chunks(3)
            .map(|t| {
                let [a, b, c] = [0, 1, 2].map(|i| m.positions[t[i] as usize]);
                let g = cross(sub(b, a), sub(c, a));
                0.5 * dot(g, g).sqrt()
            })
            .sum()
    }

    #[test]
    fn cuboid_is_closed_outward_and_has_the_box_area() {
        let m = MeshData::cuboid([0.1, 0.2, 0.3]).unwrap();
        assert_eq!(m.num_triangles(), 12);
        assert_outward(&m);
        let want = 8.0 * (0.1 * 0.2 + 0.2 * 0.3 + 0.3 * 0.1);
        assert!((area(&m) - want).abs() < 1e-6);
    }

    #[test]
    fn round_primitives_face_outward_and_lie_on_their_surfaces() {
        let r = 0.05;
        let ball = MeshData::ball(r, 32).unwrap();
        assert_outward(&ball);
        for p in &ball.positions {
            assert!((dot(*p, *p).sqrt() - r).abs() < 1e-6);
        }
        // Inscribed: the area approaches 4 pi r^2 from below.
        let a = area(&ball);
        let sphere = 4.0 * std::f32::consts::PI * r * r;
        assert!(a < sphere && a > 0.98 * sphere, "{a} vs {sphere}");

        let cap = MeshData::capsule(r, 0.1, 32).unwrap();
        assert_outward(&cap);
        for p in &cap.positions {
            // Distance to the core segment from (0,-h,0) to (0,h,0) is the radius.
            let y = p[1].clamp(-0.1, 0.1);
            let d = sub(*p, [0.0, y, 0.0]);
            assert!((dot(d, d).sqrt() - r).abs() < 1e-6);
        }
        let want = sphere + 2.0 * std::f32::consts::PI * r * 0.2;
        assert!((area(&cap) - want).abs() < 0.02 * want);

        let cyl = MeshData::cylinder(r, 0.1, 32).unwrap();
        assert_outward(&cyl);
        let cone = MeshData::cone(r, 0.1, 32).unwrap();
        assert_outward(&cone);
    }

    #[test]
    fn triangle_soup_gets_flat_normals_and_drops_degenerate_triangles() {
        let v = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [2.0, 0.0, 0.0],
        ];
        let m = MeshData::from_triangles(&v, &[[0, 1, 2], [0, 1, 3]]).unwrap();
        assert_eq!(m.num_triangles(), 1);
        assert!(m.two_sided);
        assert_eq!(m.normals, vec![[0.0, 0.0, 1.0]; 3]);
        assert!(MeshData::from_triangles(&v, &[[0, 1, 4]]).is_err());
        assert!(MeshData::from_triangles(&v, &[[0, 1, 3]]).is_err());
        assert!(MeshData::from_triangles(&[[f32::NAN, 0.0, 0.0]], &[[0, 0, 0]]).is_err());
    }

    #[test]
    fn bad_sizes_are_errors() {
        assert!(MeshData::cuboid([0.1, 0.0, 0.1]).is_err());
        assert!(MeshData::ball(f32::NAN, 16).is_err());
        assert!(MeshData::ball(0.1, 2).is_err());
        assert!(MeshData::capsule(0.1, -1.0, 16).is_err());
    }
}
