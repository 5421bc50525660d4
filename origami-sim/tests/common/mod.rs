//! What the renderer's depth tests share: where rasterised and ray-cast depth must agree.

use origami_sim::render::Camera;
use rapier3d::glamx::Vec3;

/// A ray cast through a pixel: (depth, surface normal, collider index), None on a miss.
pub type Hit = Option<(f32, Vec3, usize)>;

/// Whether pixel (u, v) lies away from edges: it and its 8 neighbours hit the same face of one
/// collider (depths within 1 cm, normals within 25 degrees, so no crease such as a cylinder's
/// rim), or all miss.
pub fn away_from_edges(at: impl Fn(i64, i64) -> Hit, u: i64, v: i64) -> bool {
    let centre = at(u, v);
    (-1..=1).all(|dv| {
        (-1..=1).all(|du| match (at(u + du, v + dv), centre) {
            (Some((a, na, i)), Some((b, nb, j))) => {
                i == j && (a - b).abs() < 0.01 && na.dot(nb) > 0.9
            }
            (None, None) => true,
            _ => false,
        })
    })
}

/// The unit direction, in the world, of the ray through pixel (u, v).
pub fn pixel_ray(cam: &Camera, u: f64, v: f64) -> Vec3 {
    let k = &cam.intrinsics;
    (cam.world_from_camera.rotation
        * Vec3::new(((u - k.cx) / k.fx) as f32, ((v - k.cy) / k.fy) as f32, 1.0))
    .normalize()
}
