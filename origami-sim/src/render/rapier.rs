//! Glue from any Rapier world: instances for the colliders of a `ColliderSet`, at their world
//! poses, with meshes made once per shape and cached.

use super::{Instance, MeshData, MeshId, Pose, Renderer};
use origami_core::error::{OrigamiError, Result};
use rapier3d::geometry::{Collider, ColliderHandle, ColliderSet, SharedShape, TypedShape};
use rapier3d::glamx::{Quat, Vec3};
use rapier3d::parry::shape::Shape;
use std::collections::HashMap;
use std::sync::{Arc, Weak};

/// A mesh's exact content (f32 bits), the key under which it is uploaded once.
#[derive(PartialEq, Eq, Hash)]
struct MeshKey {
    positions: Vec<[u32; 3]>,
    normals: Vec<[u32; 3]>,
    indices: Vec<u32>,
    two_sided: bool,
}

impl MeshKey {
    fn of(m: &MeshData) -> Self {
        let bits = |v: &Vec<[f32; 3]>| v.iter().map(|p| p.map(f32::to_bits)).collect();
        Self {
            positions: bits(&m.positions),
            normals: bits(&m.normals),
            indices: m.indices.clone(),
            two_sided: m.two_sided,
        }
    }
}

/// Makes instances of colliders; uploads the meshes of triangle meshes, convex polyhedra,
/// height fields and triangles once per distinct content.
///
/// Why by content: every reset (and every goal view) builds a new scene whose colliders are
/// new shapes of the same geometry; a cache keyed by shape would upload each of them again
/// and never free any. Shapes already seen are also remembered by allocation, through weak
/// references (not keeping dropped shapes alive), so a shape drawn every frame skips
/// rebuilding its mesh. Meshes whose shapes were all dropped leave the device at
/// [`Self::release_unused`] (origami-sim's `SceneRenderer` calls it after each batch).
#[derive(Default)]
pub struct ColliderDrawer {
    /// Uploaded meshes by content.
    by_content: HashMap<MeshKey, MeshId>,
    /// Shapes seen, by the address of their allocation. The weak reference keeps the
    /// allocation (not the shape) alive, so no other shape can take the address while the
    /// entry exists; entries of dropped shapes are pruned once they are half the map.
    by_shape: HashMap<usize, (Weak<dyn Shape>, MeshId)>,
    /// Size of `by_shape` that triggers the next pruning.
    prune_at: usize,
    /// Number of meshes uploaded above which [`Self::release_unused`] looks for meshes to free.
    release_at: usize,
}

impl ColliderDrawer {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of distinct meshes this drawer has on the device.
    pub fn num_cached_meshes(&self) -> usize {
        self.by_content.len()
    }

    /// Removes from the device the meshes that no live shape has (their shapes were all
    /// dropped, e.g. the objects of earlier episodes), once the drawer holds more than twice
    /// the meshes it kept at the last release (plus 16): amortised, so that a stream of new
    /// shapes keeps the device's meshes within about twice those in use, and geometry that
    /// comes back every episode is not uploaded again each time. Call it between frames,
    /// when no instances made earlier are still to be drawn: those of dropped shapes would
    /// name removed meshes. Returns how many meshes were removed.
    pub fn release_unused(&mut self, renderer: &mut Renderer) -> Result<usize> {
        if self.by_content.len() <= self.release_at {
            return Ok(0);
        }
        self.release_all_unused(renderer)
    }

    /// [`Self::release_unused`] now, whatever the number of meshes.
    pub fn release_all_unused(&mut self, renderer: &mut Renderer) -> Result<usize> {
        self.by_shape.retain(|_, (seen, _)| seen.strong_count() > 0);
        self.prune_at = 2 * self.by_shape.len() + 64;
        let live: std::collections::HashSet<MeshId> =
            self.by_shape.values().map(|(_, id)| *id).collect();
        let mut unused: Vec<MeshId> = self
            .by_content
            .values()
            .filter(|id| !live.contains(id))
            .copied()
            .collect();
        // In slot order, not the hash map's (seeded per process): the order slots are freed
        // in decides which later meshes reuse them, hence the draw order, which settles ties
        // at equal depth; the same run must give the same pixels in every process.
        unused.sort_unstable();
        self.by_content.retain(|_, id| live.contains(id));
        self.release_at = 2 * self.by_content.len() + 16;
        // Every unused mesh is tried (none is left on the device untracked); the first
        // failure (a mesh removed behind the drawer's back) is reported.
        let mut first_error = None;
        for &id in &unused {
            if let Err(e) = renderer.remove_mesh(id) {
                first_error.get_or_insert(e);
            }
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(unused.len()),
        }
    }

    /// Number of shapes remembered by allocation (live ones and not yet pruned dropped ones).
    #[doc(hidden)]
    pub fn num_tracked_shapes(&self) -> usize {
        self.by_shape.len()
    }

    /// Appends to `out` the instances of every enabled collider that `colour_of` gives a
    /// colour (None hides it: sensors, helpers), in the set's order. Cuboids, balls,
    /// cylinders, cones, capsules, triangle meshes, convex polyhedra, height fields,
    /// triangles and compounds of these are drawn; round shapes as their outer envelope's
    /// unrounded counterpart; any other shape with a colour is an error naming the collider.
    pub fn instances(
        &mut self,
        renderer: &mut Renderer,
        colliders: &ColliderSet,
        mut colour_of: impl FnMut(ColliderHandle, &Collider) -> Option<[f32; 3]>,
        out: &mut Vec<Instance>,
    ) -> Result<()> {
        for (handle, collider) in colliders.iter() {
            if !collider.is_enabled() {
                continue;
            }
            let Some(colour) = colour_of(handle, collider) else {
                continue;
            };
            self.push_shape(
                renderer,
                collider.shared_shape(),
                *collider.position(),
                colour,
                out,
            )
            .map_err(|e| match e {
                OrigamiError::InvalidInput(m) => {
                    OrigamiError::invalid(format!("collider {handle:?}: {m}"))
                }
                other => other,
            })?;
        }
        Ok(())
    }

    fn cached(
        &mut self,
        renderer: &mut Renderer,
        shape: &SharedShape,
        make: impl FnOnce() -> Result<MeshData>,
    ) -> Result<MeshId> {
        let key = Arc::as_ptr(&shape.0) as *const u8 as usize;
        if let Some((seen, id)) = self.by_shape.get(&key)
            && seen.strong_count() > 0
        {
            return Ok(*id);
        }
        let mesh = make()?;
        let content = MeshKey::of(&mesh);
        let id = match self.by_content.get(&content) {
            Some(&id) => id,
            None => {
                let id = renderer.add_mesh(&mesh)?;
                self.by_content.insert(content, id);
                id
            }
        };
        self.by_shape.insert(key, (Arc::downgrade(&shape.0), id));
        if self.by_shape.len() > self.prune_at {
            self.by_shape.retain(|_, (seen, _)| seen.strong_count() > 0);
            // Amortised: a pruning at most every (live shapes + 64) new shapes.
            self.prune_at = 2 * self.by_shape.len() + 64;
        }
        Ok(id)
    }

    fn push_shape(
        &mut self,
        renderer: &mut Renderer,
        shape: &SharedShape,
        pose: Pose,
        colour: [f32; 3],
        out: &mut Vec<Instance>,
    ) -> Result<()> {
        let mesh_instance = |mesh| Instance {
            mesh,
            world_from_mesh: pose,
            scale: [1.0; 3],
            colour,
        };
        let inst = match shape.as_typed_shape() {
            TypedShape::Ball(b) => renderer.ball(pose, b.radius, colour),
            TypedShape::Cuboid(c) => renderer.cuboid(pose, c.half_extents.to_array(), colour),
            TypedShape::RoundCuboid(c) => renderer.cuboid(
                pose,
                (c.inner_shape.half_extents + Vec3::splat(c.border_radius)).to_array(),
                colour,
            ),
            TypedShape::Cylinder(c) => renderer.cylinder(pose, c.radius, c.half_height, colour),
            TypedShape::RoundCylinder(c) => {
                let b = c.border_radius;
                let s = &c.inner_shape;
                renderer.cylinder(pose, s.radius + b, s.half_height + b, colour)
            }
            TypedShape::Cone(c) => renderer.cone(pose, c.radius, c.half_height, colour),
            TypedShape::RoundCone(c) => {
                let b = c.border_radius;
                let s = &c.inner_shape;
                renderer.cone(pose, s.radius + b, s.half_height + b, colour)
            }
            TypedShape::Capsule(c) => {
                let (a, b) = (c.segment.a, c.segment.b);
                let axis = b - a;
                let half_height = 0.5 * axis.length();
                let centre = Pose::from_parts(0.5 * (a + b), Quat::IDENTITY);
                if half_height <= 1e-7 {
                    renderer.ball(pose * centre, c.radius, colour)
                } else {
                    // The mesh's capsule runs along y; turn y onto the segment.
                    let rot = Quat::from_rotation_arc(Vec3::Y, axis / (2.0 * half_height));
                    let local = Pose::from_parts(centre.translation, rot);
                    renderer.capsule(pose * local, c.radius, half_height, colour)?
                }
            }
            TypedShape::TriMesh(t) => mesh_instance(self.cached(renderer, shape, || {
                let v: Vec<[f32; 3]> = t.vertices().iter().map(|p| p.to_array()).collect();
                MeshData::from_triangles(&v, t.indices())
            })?),
            TypedShape::ConvexPolyhedron(p) => {
                mesh_instance(self.cached(renderer, shape, || {
                    let (v, i) = p.to_trimesh();
                    let v: Vec<[f32; 3]> = v.iter().map(|p| p.to_array()).collect();
                    MeshData::from_triangles(&v, &i)
                })?)
            }
            TypedShape::HeightField(h) => mesh_instance(self.cached(renderer, shape, || {
                let (v, i) = h.to_trimesh();
                let v: Vec<[f32; 3]> = v.iter().map(|p| p.to_array()).collect();
                MeshData::from_triangles(&v, &i)
            })?),
            TypedShape::Triangle(t) => mesh_instance(self.cached(renderer, shape, || {
                MeshData::from_triangles(&[t.a, t.b, t.c].map(|p| p.to_array()), &[[0, 1, 2]])
            })?),
            TypedShape::Compound(c) => {
                for (sub_pose, sub) in c.shapes() {
                    self.push_shape(renderer, sub, pose * *sub_pose, colour, out)?;
                }
                return Ok(());
            }
            _ => {
                return Err(OrigamiError::invalid(format!(
                    "shape {:?} cannot be drawn (give it no colour to hide it)",
                    shape.shape_type()
                )));
            }
        };
        out.push(inst);
        Ok(())
    }
}

/// Copies of `instances` with their colours moved a fraction `amount` (0..=1) towards
/// `colour`: with [`super::FrameSpec::ghosts`], how a target configuration is drawn.
pub fn tint(instances: &[Instance], colour: [f32; 3], amount: f32) -> Vec<Instance> {
    let t = amount.clamp(0.0, 1.0);
    instances
        .iter()
        .map(|i| Instance {
            colour: [0, 1, 2].map(|c| i.colour[c] + t * (colour[c] - i.colour[c])),
            ..*i
        })
        .collect()
}
