//! The `pixels` observation mode: shapes, the goal view against a scene built at the goal,
//! frame stacking order and determinism.
//!
//! Without any graphics adapter a test prints why and returns, unless ORIGAMI_REQUIRE_GPU is
//! set (scripts/test.sh sets it where lavapipe is installed).

use origami_core::env::{Env, ImageObs, Observation};
use origami_sim::perception::PARKED_ARM_Q;
use origami_sim::pixels::{
    FRAME_CHANNELS, PixelConfig, PixelEnv, SceneRenderer, SceneView, frame_to_image,
};
use origami_sim::render::is_no_adapter;
use origami_sim::{EnvConfig, Scene, ScriptedPolicy, Task};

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
