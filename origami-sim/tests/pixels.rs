//! The `pixels` observation mode: shapes, the goal view against a scene built at the goal,
//! frame stacking order and determinism.
//!
//! Without any graphics adapter a test prints why and returns, unless ORIGAMI_REQUIRE_GPU is
//! set (scripts/test.sh sets it where lavapipe is installed).

mod common;

use common::{away_from_edges, pixel_ray};
use origami_core::env::{Env, ImageObs, Observation};
use origami_sim::perception::{PARKED_ARM_Q, goal_view};
use origami_sim::pixels::{
    FRAME_CHANNELS, PixelConfig, PixelDtype, PixelEnv, SceneRenderer, SceneView, frame_to_image,
};
use origami_sim::render::{Camera, is_no_adapter};
use origami_sim::{EnvConfig, Scene, ScriptedPolicy, Task};
use rapier3d::glamx::Vec3;
use rapier3d::parry::query::Ray;

fn env(task: Task, cfg: PixelConfig) -> Option<PixelEnv> {
    match PixelEnv::new(EnvConfig::new(task), cfg) {
        Ok(e) => Some(e),
        Err(e) if is_no_adapter(&e) && std::env::var_os("ORIGAMI_REQUIRE_GPU").is_none() => {
            eprintln!("skipping the pixels test: {e} (set ORIGAMI_REQUIRE_GPU=1 to fail instead)");
            None
        }
        Err(e) => panic!("cannot create the pixel env: {e}"),
    }
}

fn image<'a>(obs: &'a Observation, part: &str) -> &'a ImageObs {
    obs.get(part).and_then(|o| o.as_image()).unwrap()
}

/// Channel block `k` (frame `k` of a stack) of an image.
fn frame_of(img: &ImageObs, k: usize) -> &[u8] {
    let n = FRAME_CHANNELS * img.height() * img.width();
    &img.data()[k * n..(k + 1) * n]
}

/// Pixels (of h*w) where any channel differs by more than `tol`.
fn differing(a: &[u8], b: &[u8], hw: usize, tol: u8) -> usize {
    (0..hw)
        .filter(|&i| (0..FRAME_CHANNELS).any(|c| a[c * hw + i].abs_diff(b[c * hw + i]) > tol))
        .count()
}

#[test]
fn shapes_match_the_space_at_84_and_256() {
    for (size, stack) in [(84u32, 3usize), (256, 2)] {
        let cfg = PixelConfig {
            size,
            frame_stack: stack,
            ..PixelConfig::default()
        };
        let Some(mut e) = env(Task::Ruler, cfg) else {
            return;
        };
        let (obs, _) = e.reset(Some(1)).unwrap();
        e.observation_space().check(&obs).unwrap();
        let s = size as usize;
        assert_eq!(image(&obs, "goal").shape(), [4, s, s]);
        assert_eq!(image(&obs, "pixels").shape(), [4 * stack, s, s]);
        assert_eq!(obs.get("proprio").unwrap().as_vector().unwrap().len(), 15);
        let st = e.step(&[0.5, 0.0, -0.2]).unwrap();
        e.observation_space().check(&st.obs).unwrap();
        // The table fills the image centre: colour and a depth code inside the range.
        let px = image(&st.obs, "pixels");
        let d = px.get(4 * stack - 1, s / 2, s / 2).unwrap();
        assert!((2..255).contains(&d), "depth code {d} at the centre");
    }
}

#[test]
fn goal_frame_is_the_scene_built_at_the_goal_and_differs_from_the_start() {
    let cfg = PixelConfig::default();
    let Some(mut e) = env(Task::Ruler, cfg) else {
        return;
    };
    let (obs, _) = e.reset(Some(3)).unwrap();
    let goal = image(&obs, "goal");
    let current = image(&obs, "pixels");
    let hw = 84 * 84;
    // Independently: a fresh scene built at the goal configuration, the arm parked.
    let scene = e.inner().scene().unwrap();
    let episode = e.inner().episode().unwrap();
    let at_goal = Scene::new(
        scene.object(),
        scene.config(),
        &episode.root_pose,
        &episode.goal_q,
        &PARKED_ARM_Q,
    )
    .unwrap();
    let mut view = SceneRenderer::new(84).unwrap();
    let f = view.render(&at_goal, None, None).unwrap();
    let expected = frame_to_image(&f, &cfg).unwrap();
    let off = differing(goal.data(), expected.data(), hw, 6);
    assert!(off <= hw / 200, "goal frame differs at {off} pixels");
    // The start configuration is elsewhere: the ruler's links moved in the picture.
    let newest = frame_of(current, cfg.frame_stack - 1);
    let moved = differing(goal.data(), newest, hw, 20);
    assert!(moved > 40, "start and goal differ at only {moved} pixels");
    // The object's links are where the goal puts them: the current scene drawn with its links
    // at the goal poses differs from the goal frame only where the arm (at home after reset,
    // parked in the goal view) is.
    let poses = e.goal_link_poses();
    let f = view.render(scene, Some(&poses), None).unwrap();
    let with_arm = frame_to_image(&f, &cfg).unwrap();
    let arm_px = differing(goal.data(), with_arm.data(), hw, 20);
    assert!(arm_px > 20, "the arm at home covers only {arm_px} pixels");
    let mut parked_view = SceneRenderer::new(84).unwrap();
    let parked = Scene::new(
        scene.object(),
        scene.config(),
        &episode.root_pose,
        &episode.start_q,
        &PARKED_ARM_Q,
    )
    .unwrap();
    let f = parked_view.render(&parked, Some(&poses), None).unwrap();
    let off = differing(goal.data(), frame_to_image(&f, &cfg).unwrap().data(), hw, 6);
    assert!(
        off <= hw / 200,
        "goal poses drawn in a parked scene differ at {off} pixels"
    );
    // The goal frame is constant over the episode.
    let st = e.step(&[1.0, 0.0, 0.0]).unwrap();
    assert_eq!(image(&st.obs, "goal"), goal);
}

#[test]
fn frames_stack_oldest_first() {
    let Some(mut e) = env(Task::Ruler, PixelConfig::default()) else {
        return;
    };
    let (obs, _) = e.reset(Some(5)).unwrap();
    let s0 = image(&obs, "pixels").clone();
    // Reset fills the stack with its frame.
    assert_eq!(frame_of(&s0, 0), frame_of(&s0, 1));
    assert_eq!(frame_of(&s0, 1), frame_of(&s0, 2));
    let hw = 84 * 84;
    let mut stacks = vec![s0];
    for a in [[1.0, 0.0, 1.0], [1.0, 0.5, 1.0], [0.0, 1.0, 1.0]] {
        let st = e.step(&a).unwrap();
        stacks.push(image(&st.obs, "pixels").clone());
    }
    for t in 1..stacks.len() {
        let (prev, now) = (&stacks[t - 1], &stacks[t]);
        assert_eq!(frame_of(now, 0), frame_of(prev, 1), "step {t}");
        assert_eq!(frame_of(now, 1), frame_of(prev, 2), "step {t}");
        // The arm moved 1 cm and more: the newest frame is new.
        let d = differing(frame_of(now, 2), frame_of(prev, 2), hw, 10);
        assert!(d > 5, "step {t}: newest frame differs at only {d} pixels");
    }
}

#[test]
fn same_seed_same_pixels() {
    let run = || -> Option<Vec<Observation>> {
        let mut e = env(Task::KnifeA, PixelConfig::default())?;
        let mut policy = ScriptedPolicy::new();
        let (obs, _) = e.reset(Some(11)).unwrap();
        let mut out = vec![obs];
        for _ in 0..4 {
            let a = policy.act(e.inner());
            out.push(e.step(&a).unwrap().obs);
        }
        Some(out)
    };
    let Some(a) = run() else {
        return;
    };
    let b = run().unwrap();
    assert_eq!(a, b);
    // A different seed places the knife elsewhere.
    let mut e = env(Task::KnifeA, PixelConfig::default()).unwrap();
    let (other, _) = e.reset(Some(12)).unwrap();
    assert_ne!(image(&other, "goal"), image(&a[0], "goal"));
}

#[test]
fn bad_settings_are_errors() {
    for cfg in [
        PixelConfig {
            size: 0,
            ..PixelConfig::default()
        },
        PixelConfig {
            frame_stack: 0,
            ..PixelConfig::default()
        },
        PixelConfig {
            depth_near_m: 1.0,
            depth_far_m: 0.5,
            ..PixelConfig::default()
        },
    ] {
        let e = PixelEnv::new(EnvConfig::new(Task::Ruler), cfg).unwrap_err();
        assert!(e.is_bad_input(), "{e}");
    }
}

#[test]
fn depth_codes_follow_their_closed_form() {
    let c = PixelConfig::default();
    assert_eq!(c.depth_code(0.0), 0);
    assert_eq!(c.depth_code(f32::NAN), 0);
    assert_eq!(c.depth_code(0.1), 1);
    assert_eq!(c.depth_code(0.3), 1);
    assert_eq!(c.depth_code(0.8), 128);
    assert_eq!(c.depth_code(1.3), 255);
    assert_eq!(c.depth_code(7.0), 255);
}

#[test]
fn scenes_of_several_envs_render_in_one_batch_as_alone() {
    let cfg = PixelConfig::default();
    let mut envs = Vec::new();
    for seed in 0..3 {
        let Some(mut e) = env(Task::Ruler, cfg) else {
            return;
        };
        e.reset(Some(seed)).unwrap();
        let st = e.step(&[0.3 * seed as f32 - 0.3, 0.2, 0.0]).unwrap();
        envs.push((e, st.obs));
    }
    let ghosts: Vec<_> = envs.iter().map(|(e, _)| e.goal_link_poses()).collect();
    let views: Vec<SceneView> = envs
        .iter()
        .enumerate()
        .map(|(i, (e, _))| SceneView {
            scene: e.inner().scene().unwrap(),
            object_link_poses: None,
            ghost_link_poses: (i == 1).then_some(ghosts[i].as_slice()),
        })
        .collect();
    let mut view = SceneRenderer::new(cfg.size).unwrap();
    let batch = view.render_batch(&views).unwrap();
    assert_eq!(batch.len(), 3);
    for (i, v) in views.iter().enumerate() {
        let alone = view
            .render(v.scene, v.object_link_poses, v.ghost_link_poses)
            .unwrap();
        assert!(alone == batch[i], "view {i} differs from its single render");
        if i != 1 {
            // Without ghosts it is the env's own newest observed frame.
            let img = frame_to_image(&batch[i], &cfg).unwrap();
            let newest = frame_of(image(&envs[i].1, "pixels"), cfg.frame_stack - 1);
            assert_eq!(img.data(), newest, "view {i} is not env {i}'s frame");
        }
    }
    assert_ne!(batch[0].rgb, batch[2].rgb);
    // A wrong number of link poses names the view.
    let bad = [
        views[0],
        SceneView {
            ghost_link_poses: Some(&ghosts[0][..1]),
            ..views[2]
        },
    ];
    let e = view.render_batch(&bad).unwrap_err().to_string();
    assert!(e.contains("view 1") && e.contains("link poses"), "{e}");
}

#[test]
fn a_pixel_vector_env_renders_in_batches_what_single_pixel_envs_render() {
    use origami_core::env::{SyncVecEnv, VecEnv};
    use origami_sim::pixels::PixelVecEnv;
    let mut cfg = EnvConfig::new(Task::KnifeB);
    // Short episodes, so that auto-resets (and their batched goal frames) happen.
    cfg.max_episode_steps = 4;
    let pixels = PixelConfig::default();
    let mut batched = match PixelVecEnv::new(cfg.clone(), pixels, 3) {
        Ok(v) => v,
        Err(e) if is_no_adapter(&e) && std::env::var_os("ORIGAMI_REQUIRE_GPU").is_none() => {
            eprintln!("skipping the pixels test: {e}");
            return;
        }
        Err(e) => panic!("cannot create the pixel vector env: {e}"),
    };
    let singles = (0..3)
        .map(|_| PixelEnv::new(cfg.clone(), pixels).unwrap())
        .collect();
    let mut one_by_one = SyncVecEnv::new(singles).unwrap();
    assert_eq!(batched.observation_space(), one_by_one.observation_space());
    assert!(batched.step(&[0.0; 9]).is_err(), "step before reset");
    assert_eq!(
        batched.reset(Some(5)).unwrap(),
        one_by_one.reset(Some(5)).unwrap()
    );
    let mut ends = 0;
    for t in 0..9 {
        let a: Vec<f32> = (0..9).map(|k| ((t * 9 + k) as f32 * 0.37).sin()).collect();
        let (b, s) = (batched.step(&a).unwrap(), one_by_one.step(&a).unwrap());
        assert_eq!(b, s, "step {t}");
        ends += b.envs.iter().filter(|e| e.done()).count();
    }
    assert_eq!(ends, 6, "two time limits for each of the three copies");
    let mut bad = vec![0.0; 9];
    bad[2] = f32::NAN;
    assert!(batched.step(&bad).unwrap_err().is_bad_input());
    assert!(
        batched.step(&[0.0; 9]).is_ok(),
        "a refused batch leaves it usable"
    );
}

/// Ray-cast depth (camera z), normal and collider of the drawn colliders (table, arm, object)
/// through pixel centre (u, v).
fn cast(scene: &Scene, cam: &Camera, u: usize, v: usize) -> Option<(f32, Vec3, usize)> {
    let k = &cam.intrinsics;
    let d = Vec3::new(
        ((u as f64 - k.cx) / k.fx) as f32,
        ((v as f64 - k.cy) / k.fy) as f32,
        1.0,
    );
    // Unit camera z: the time of impact is the depth along the optical axis.
    let ray = Ray::new(
        cam.world_from_camera.translation,
        cam.world_from_camera.rotation * d,
    );
    scene
        .world()
        .colliders
        .iter()
        .enumerate()
        .filter(|(_, (h, _))| scene.body_of_collider(*h).is_some())
        .filter_map(|(i, (_, c))| {
            c.shape()
                .cast_ray_and_get_normal(c.position(), &ray, 100.0, true)
                .map(|hit| (hit.time_of_impact, hit.normal, i))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

/// Checks the depth channel of an f32 frame (CHW, 4 channels) against ray casts of `scene`
/// at pixels away from edges and grazing views; returns (surface, background) pixels compared.
fn check_metric_depth(
    frame: &[f32],
    scene: &Scene,
    view: &SceneRenderer,
    s: usize,
) -> (usize, usize) {
    let cam = view.camera(scene.camera(), &scene.world_from_camera());
    let truth: Vec<_> = (0..s * s)
        .map(|i| cast(scene, &cam, i % s, i / s))
        .collect();
    let depth = &frame[3 * s * s..4 * s * s];
    let (mut surface, mut background) = (0, 0);
    for v in 1..s - 1 {
        for u in 1..s - 1 {
            let centre = truth[v * s + u];
            if !away_from_edges(
                |x, y| truth[y as usize * s + x as usize],
                u as i64,
                v as i64,
            ) {
                continue;
            }
            let got = depth[v * s + u];
            match centre {
                None => {
                    assert_eq!(got, 0.0, "pixel ({u}, {v}) sees nothing");
                    background += 1;
                }
                Some((z, n, _)) => {
                    let dir = pixel_ray(&cam, u as f64, v as f64);
                    if n.dot(dir).abs() < 0.7 {
                        continue;
                    }
                    assert!(
                        (got - z).abs() < 1e-3,
                        "pixel ({u}, {v}): f32 depth {got} m, ray cast {z} m"
                    );
                    surface += 1;
                }
            }
        }
    }
    (surface, background)
}

fn vector<'a>(obs: &'a Observation, part: &str) -> &'a [f32] {
    obs.get(part).and_then(|o| o.as_vector()).unwrap()
}

/// f32 storage: the same layout and stacking as u8, RGB = u8 / 255 exactly, depth the metric
/// depth (within 1 mm of Rapier ray casts away from edges, 0 where nothing is hit, finer than
/// the 8-bit code, whose code it gives back), for the current and the goal frames.
#[test]
fn f32_pixels_are_rgb_over_255_and_metric_depth() {
    let f32_cfg = PixelConfig {
        dtype: PixelDtype::F32,
        ..PixelConfig::default()
    };
    let (Some(mut bytes), Some(mut floats)) = (
        env(Task::Ruler, PixelConfig::default()),
        env(Task::Ruler, f32_cfg),
    ) else {
        return;
    };
    let s = 84;
    let hw = s * s;
    let stack = f32_cfg.frame_stack;
    let space = floats.observation_space().as_dict().unwrap();
    let shape = |part| space.get(part).unwrap().as_box().unwrap().shape().to_vec();
    assert_eq!(shape("goal"), [4, s, s]);
    assert_eq!(shape("pixels"), [4 * stack, s, s]);
    let view = SceneRenderer::new(s as u32).unwrap();
    let (ob, _) = bytes.reset(Some(3)).unwrap();
    let (of, _) = floats.reset(Some(3)).unwrap();
    let mut steps = vec![(ob, of)];
    for a in [[1.0, 0.0, 1.0], [0.3, 0.5, -1.0]] {
        let sb = bytes.step(&a).unwrap().obs;
        let sf = floats.step(&a).unwrap().obs;
        steps.push((sb, sf));
    }
    for (t, (ob, of)) in steps.iter().enumerate() {
        floats.observation_space().check(of).unwrap();
        for part in ["goal", "pixels"] {
            let (b, f) = (image(ob, part).data(), vector(of, part));
            assert_eq!(b.len(), f.len(), "{part}");
            for (k, (bk, fk)) in b.chunks(4 * hw).zip(f.chunks(4 * hw)).enumerate() {
                for i in 0..3 * hw {
                    assert_eq!(
                        fk[i],
                        bk[i] as f32 / 255.0,
                        "step {t} {part} frame {k} value {i}"
                    );
                }
                for i in 0..hw {
                    let z = fk[3 * hw + i];
                    assert_eq!(
                        f32_cfg.depth_code(z),
                        bk[3 * hw + i],
                        "step {t} {part} frame {k} pixel {i}: {z} m"
                    );
                }
            }
        }
        if t > 0 {
            // Oldest first: the stack moved by one frame.
            let (prev, now) = (vector(&steps[t - 1].1, "pixels"), vector(of, "pixels"));
            assert_eq!(now[..4 * hw * (stack - 1)], prev[4 * hw..]);
        }
        assert_eq!(vector(of, "goal"), floats.goal_frame_f32().unwrap());
    }
    assert!(floats.goal_frame().is_none() && bytes.goal_frame_f32().is_none());
    // Metric depth against ray casts: the newest frame and the goal frame.
    let scene = floats.inner().scene().unwrap();
    let newest = &vector(&steps[2].1, "pixels")[4 * hw * (stack - 1)..];
    let (surface, background) = check_metric_depth(newest, scene, &view, s);
    assert!(
        surface > hw / 4 && background > 20,
        "{surface} {background}"
    );
    let goal_scene = goal_view(scene, floats.inner().episode().unwrap()).unwrap();
    let (surface, _) = check_metric_depth(vector(&steps[2].1, "goal"), &goal_scene, &view, s);
    assert!(surface > hw / 4, "{surface}");
    // Finer than the code: depths that share one code differ by more than a millimetre.
    let depths = &newest[3 * hw..];
    let mut by_code = std::collections::HashMap::<u8, (f32, f32)>::new();
    for &z in depths.iter().filter(|z| **z > 0.0) {
        let e = by_code.entry(f32_cfg.depth_code(z)).or_insert((z, z));
        *e = (e.0.min(z), e.1.max(z));
    }
    let spread = by_code.values().map(|(a, b)| b - a).fold(0.0, f32::max);
    assert!(spread > 1e-3, "{spread}");
}

/// The vector env's f32 observations equal those of single f32 pixel envs.
#[test]
fn an_f32_pixel_vector_env_equals_single_f32_pixel_envs() {
    use origami_core::env::{SyncVecEnv, VecEnv};
    use origami_sim::pixels::PixelVecEnv;
    let cfg = EnvConfig::new(Task::KnifeB);
    let pixels = PixelConfig {
        dtype: PixelDtype::F32,
        frame_stack: 2,
        ..PixelConfig::default()
    };
    let mut batched = match PixelVecEnv::new(cfg.clone(), pixels, 2) {
        Ok(v) => v,
        Err(e) if is_no_adapter(&e) && std::env::var_os("ORIGAMI_REQUIRE_GPU").is_none() => {
            eprintln!("skipping the pixels test: {e}");
            return;
        }
        Err(e) => panic!("cannot create the pixel vector env: {e}"),
    };
    let singles = (0..2)
        .map(|_| PixelEnv::new(cfg.clone(), pixels).unwrap())
        .collect();
    let mut one_by_one = SyncVecEnv::new(singles).unwrap();
    assert_eq!(batched.observation_space(), one_by_one.observation_space());
    let r = batched.reset(Some(7)).unwrap();
    assert_eq!(r, one_by_one.reset(Some(7)).unwrap());
    batched.observation_space().check(&r.obs[0]).unwrap();
    for t in 0..2 {
        let a: Vec<f32> = (0..6).map(|k| ((t * 6 + k) as f32 * 0.41).cos()).collect();
        assert_eq!(
            batched.step(&a).unwrap(),
            one_by_one.step(&a).unwrap(),
            "step {t}"
        );
    }
}
