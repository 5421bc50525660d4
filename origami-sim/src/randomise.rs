//! Domain randomisation: draws one episode's physics and camera from [`Randomisation`].

use crate::config::{Randomisation, Range, SceneConfig};
use crate::object::ObjectSpec;
use origami_core::env::EnvRng;
use rand::RngExt;

fn draw(range: &Range, rng: &mut EnvRng) -> f64 {
    // A point range draws nothing, so turning one entry on leaves the others' streams alone.
    if range.lo < range.hi {
        rng.random_range(range.lo..=range.hi)
    } else {
        range.lo
    }
}

/// The object and scene config of one episode: friction, masses, joint damping and the
/// camera perturbed as `cfg.randomisation` says (unchanged with the default, all-neutral
/// ranges). Sensor noise and tracker settings are left for the camera and tracker to apply.
pub fn randomise(
    object: &ObjectSpec,
    cfg: &SceneConfig,
    rng: &mut EnvRng,
) -> (ObjectSpec, SceneConfig) {
    let r: &Randomisation = &cfg.randomisation;
    let mut obj = object.clone();
    let mut out = *cfg;
    let f = draw(&r.friction_scale, rng);
    out.table.friction *= f;
    for l in &mut obj.links {
        l.friction *= f;
        l.mass_kg *= draw(&r.mass_scale, rng);
    }
    for j in &mut obj.joints {
        j.friction *= f;
        j.damping += draw(&r.joint_damping, rng);
    }
    let cam = &mut out.camera;
    for k in 0..3 {
        cam.eye_m[k] += draw(&r.camera_eye_offset_m, rng);
        cam.target_m[k] += draw(&r.camera_target_offset_m, rng);
    }
    let s = draw(&r.focal_scale, rng);
    cam.intrinsics.fx *= s;
    cam.intrinsics.fy *= s;
    cam.intrinsics.cx += draw(&r.principal_offset_px, rng);
    cam.intrinsics.cy += draw(&r.principal_offset_px, rng);
    (obj, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::Task;
    use origami_core::env::env_rng;

    #[test]
    fn neutral_ranges_change_nothing_and_draw_nothing() {
        let obj = Task::Ruler.object();
        let cfg = SceneConfig::default();
        let mut rng = env_rng(1);
        let (o, c) = randomise(&obj, &cfg, &mut rng);
        assert_eq!(o, obj);
        assert_eq!(c, cfg);
        let mut fresh = env_rng(1);
        assert_eq!(rng.random::<u64>(), fresh.random::<u64>());
    }

    #[test]
    fn moderate_ranges_stay_inside_their_bounds() {
        let obj = Task::KnifeA.object();
        let cfg = SceneConfig {
            randomisation: Randomisation::moderate(),
            ..Default::default()
        };
        let mut rng = env_rng(2);
        for _ in 0..50 {
            let (o, c) = randomise(&obj, &cfg, &mut rng);
            let f = c.table.friction / cfg.table.friction;
            assert!((0.7..=1.3).contains(&f));
            assert!((o.links[0].friction / obj.links[0].friction - f).abs() < 1e-12);
            for (a, b) in o.links.iter().zip(&obj.links) {
                assert!((0.8..=1.2).contains(&(a.mass_kg / b.mass_kg)));
            }
            assert!((c.camera.eye_m[2] - cfg.camera.eye_m[2]).abs() <= 0.02);
            let s = c.camera.intrinsics.fx / cfg.camera.intrinsics.fx;
            assert!((0.97..=1.03).contains(&s));
            c.validate().unwrap();
        }
    }
}
