//! Checks of the SAC math against independent expectations: finite differences, closed forms,
//! a hand-computed batch and an f64 re-implementation of the networks.

use super::*;
use burn::tensor::{Device, Tensor, TensorData};
use origami_core::env::BoxSpace;
use rand::SeedableRng;

fn dev() -> Device {
    Device::flex()
}

fn t3(v: &[f32], rows: usize, cols: usize) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v.to_vec(), [1, rows, cols]), &dev())
}

fn vals(t: &Tensor<3>) -> Vec<f32> {
    tensor_to_vec(t).unwrap()
}

/// log N(u; mu, sigma) in f64.
fn log_normal(u: f64, mu: f64, sigma: f64) -> f64 {
    let z = (u - mu) / sigma;
    -0.5 * z * z - sigma.ln() - HALF_LOG_2PI
}

#[test]
fn squashed_log_prob_is_the_change_of_variables_density() {
    // Per dimension: mean, log-std, noise, scale, bias; |u| up to 6, where tanh saturates in f32.
    let cases: [[f64; 5]; 6] = [
        [0.0, 0.0, 0.3, 1.0, 0.0],
        [0.5, -1.0, -1.2, 2.0, 0.5],
        [-2.0, 0.5, 1.5, 0.25, -1.0],
        [3.0, -3.0, 2.0, 1.0, 0.0],
        [-5.5, -2.0, -0.5, 3.0, 2.0],
        [1.0, 1.5, 1.8, 0.5, 0.0],
    ];
    let a = cases.len();
    let col = |k: usize| cases.iter().map(|c| c[k] as f32).collect::<Vec<f32>>();
    let scale = col(3);
    let log_scale_sum: f64 = cases.iter().map(|c| c[3].ln()).sum();
    let (action, log_pi) = squashed_sample(
        t3(&col(0), 1, a),
        t3(&col(1), 1, a),
        t3(&col(2), 1, a),
        &t3(&scale, 1, a),
        &t3(&col(4), 1, a),
        log_scale_sum,
    );
    let mut expected = 0.0;
    for (i, c) in cases.iter().enumerate() {
        let [mu, ls, eps, s, b] = *c;
        let sigma = ls.exp();
        let u = mu + sigma * eps;
        let f = |u: f64| u.tanh() * s + b;
        assert!((f64::from(vals(&action)[i]) - f(u)).abs() < 1e-5);
        // |da/du| by central finite differences: the density of a is p_u(u) / |da/du|.
        let h = 1e-5;
        let jac = (f(u + h) - f(u - h)) / (2.0 * h);
        expected += log_normal(u, mu, sigma) - jac.ln();
    }
    let got = f64::from(vals(&log_pi)[0]);
    assert!((got - expected).abs() < 2e-3, "log pi {got} vs {expected}");
}

#[test]
fn squashed_density_integrates_to_one_and_stays_exact_when_saturated() {
    // 1-D: integrate exp(log pi(a)) over the action interval on a fine grid of u.
    let (mu, ls, s, b) = (0.7f32, -0.3f32, 2.0f32, 0.5f32);
    let n = 4001;
    let eps: Vec<f32> = (0..n)
        .map(|k| -8.0 + 16.0 * k as f32 / (n - 1) as f32)
        .collect();
    let (act, lp) = squashed_sample(
        t3(&vec![mu; n], n, 1),
        t3(&vec![ls; n], n, 1),
        t3(&eps, n, 1),
        &t3(&[s], 1, 1),
        &t3(&[b], 1, 1),
        f64::from(s).ln(),
    );
    let (act, lp) = (vals(&act), vals(&lp));
    let mut integral = 0.0;
    for k in 1..n {
        let da = f64::from(act[k] - act[k - 1]);
        integral += 0.5 * da * (f64::from(lp[k]).exp() + f64::from(lp[k - 1]).exp());
    }
    assert!(
        (integral - 1.0).abs() < 2e-3,
        "density integrates to {integral}"
    );
    // At u = 10 the naive f32 form log(1 - tanh^2 u + 1e-6) is off by 4.8 nats; this one is not.
    let (_, lp) = squashed_sample(
        t3(&[10.0], 1, 1),
        t3(&[0.0], 1, 1),
        t3(&[0.0], 1, 1),
        &t3(&[1.0], 1, 1),
        &t3(&[0.0], 1, 1),
        0.0,
    );
    let exact = log_normal(10.0, 10.0, 1.0) - (1.0 / 10f64.cosh().powi(2)).ln();
    assert!((f64::from(vals(&lp)[0]) - exact).abs() < 1e-3);
}

#[test]
fn temperature_gradient_matches_finite_differences() {
    for (log_alpha, mean_log_pi, h_target) in
        [(0.0, 1.2, -3.0), (-2.3, -4.5, -3.0), (0.7, 0.0, -1.0)]
    {
        let (loss, grad) = alpha_loss_and_grad(log_alpha, mean_log_pi, h_target);
        assert!((loss + f64::exp(log_alpha) * (mean_log_pi + h_target)).abs() < 1e-12);
        let h = 1e-6;
        let fd = (alpha_loss_and_grad(log_alpha + h, mean_log_pi, h_target).0
            - alpha_loss_and_grad(log_alpha - h, mean_log_pi, h_target).0)
            / (2.0 * h);
        assert!(
            (grad - fd).abs() < 1e-6 * (1.0 + fd.abs()),
            "{grad} vs {fd}"
        );
        // Descent raises alpha when the policy's entropy (-mean log pi) is below the target.
        assert_eq!(grad < 0.0, -mean_log_pi < h_target);
    }
}

#[test]
fn td_target_on_a_hand_computed_batch() {
    // Rows: plain, terminated (no bootstrap), truncated (stored as not terminated: bootstraps).
    let r = t3(&[1.0, 2.0, -1.0], 3, 1);
    let term = t3(&[0.0, 1.0, 0.0], 3, 1);
    let next_q = Tensor::from_data(
        TensorData::new(vec![5.0f32, 3.0, 4.0, 6.0, 1.0, 2.0], [2, 3, 1]),
        &dev(),
    );
    let logp = t3(&[-1.0, 0.5, 2.0], 3, 1);
    let y = vals(&soft_td_target(
        r.clone(),
        term.clone(),
        next_q.clone(),
        logp.clone(),
        0.5,
        t3(&[0.9; 3], 3, 1),
    ));
    // min(5, 6) - 0.5 * -1 = 5.5 -> 1 + 0.9 * 5.5; row 2 -> 2; min(4, 2) - 0.5 * 2 = 1 -> -1 + 0.9.
    let expected = [5.95f32, 2.0, -0.1];
    for (a, b) in y.iter().zip(expected) {
        assert!((a - b).abs() < 1e-6, "{y:?} vs {expected:?}");
    }
    // n-step rows of 2, 3 and 1 steps: bootstraps discounted by 0.9^2, (none), 0.9.
    let y = vals(&soft_td_target(
        r,
        term,
        next_q,
        logp,
        0.5,
        t3(&[0.81, 0.729, 0.9], 3, 1),
    ));
    let expected = [1.0 + 0.81 * 5.5, 2.0, -0.1];
    for (a, b) in y.iter().zip(expected) {
        assert!((a - b).abs() < 1e-6, "{y:?} vs {expected:?}");
    }
}

/// The f64 forward of member `e` of an ensemble stored as `SacState` vectors.
fn mlp_f64(params: &[Vec<f32>], sizes: &[usize], members: usize, e: usize, x: &[f64]) -> Vec<f64> {
    let mut h = x.to_vec();
    let layers = sizes.len() - 1;
    for l in 0..layers {
        let (fi, fo) = (sizes[l], sizes[l + 1]);
        assert_eq!(params[2 * l].len(), members * fi * fo);
        let w = &params[2 * l][e * fi * fo..(e + 1) * fi * fo];
        let b = &params[2 * l + 1][e * fo..(e + 1) * fo];
        let mut out: Vec<f64> = b.iter().map(|&v| f64::from(v)).collect();
        for (i, hi) in h.iter().enumerate() {
            for (j, o) in out.iter_mut().enumerate() {
                *o += hi * f64::from(w[i * fo + j]);
            }
        }
        if l + 1 < layers {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        h = out;
    }
    h
}

fn small_sac(seed: u64) -> (Sac, SacConfig) {
    small_sac_with(seed, |_| {})
}

fn small_sac_with(seed: u64, edit: impl FnOnce(&mut SacConfig)) -> (Sac, SacConfig) {
    let mut cfg = SacConfig {
        hidden: vec![16, 8],
        ..SacConfig::default()
    };
    edit(&mut cfg);
    let space = BoxSpace::new(vec![-1.0, 0.0], vec![1.0, 4.0]).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (Sac::new(&cfg, 3, &space, &dev(), &mut rng).unwrap(), cfg)
}

fn small_batch() -> (Batch, Vec<f32>) {
    let batch = Batch {
        len: 2,
        obs: vec![0.1, -0.2, 0.3, 1.0, 0.5, -0.5],
        actions: vec![0.5, 1.0, -0.3, 3.5],
        rewards: vec![0.25, -1.0],
        next_obs: vec![0.2, -0.1, 0.0, -0.7, 0.9, 0.4],
        terminated: vec![0.0, 1.0],
        demo_rows: 0,
        labels: Vec::new(),
        guided: Vec::new(),
        horizons: Vec::new(),
    };
    (batch, vec![0.3, -1.1, 0.8, 0.05, -0.4, 1.3, 0.2, -0.9])
}

/// Largest gap between the deterministic actions for the batch's observations and `target`.
fn demo_gap(sac: &Sac, batch: &Batch, target: &[f32]) -> f32 {
    let a = sac.act(&batch.obs, batch.len, None).unwrap();
    a.iter()
        .zip(target)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn behaviour_cloning_pulls_the_policy_onto_the_expert_labels_only_when_asked() {
    let (batch, noise) = small_batch();
    // Demonstrations: the labels are the actions taken.
    let demo = Batch {
        demo_rows: 2,
        labels: batch.actions.clone(),
        ..batch.clone()
    };
    // DAgger rows: the expert would have done otherwise than the action taken.
    let relabelled = Batch {
        labels: vec![-0.5, 3.0, 0.4, 1.0],
        ..demo.clone()
    };
    let run = |bc_weight: f64, b: &Batch| {
        let (mut sac, _) = small_sac_with(8, |c| {
            c.bc_weight = bc_weight;
            c.policy_lr = 3e-3;
        });
        let target = if b.labels.is_empty() {
            &b.actions
        } else {
            &b.labels
        };
        let before = demo_gap(&sac, b, target);
        for _ in 0..300 {
            sac.update(b, &noise).unwrap();
        }
        (before, demo_gap(&sac, b, target), sac)
    };
    let (before, after, _) = run(100.0, &demo);
    assert!(after < 0.05 && after < before / 5.0, "{before} -> {after}");
    let (before, after, sac) = run(100.0, &relabelled);
    assert!(after < 0.05 && after < before / 5.0, "{before} -> {after}");
    assert!(
        demo_gap(&sac, &relabelled, &relabelled.actions) > 0.5,
        "followed the actions taken"
    );
    // Without demonstration rows, or with weight 0, the same updates are plain SAC's.
    let (_, _, plain) = run(0.0, &demo);
    let (_, _, no_rows) = run(100.0, &batch);
    let (_, _, reference) = run(0.0, &batch);
    for s in [&plain, &no_rows] {
        assert_eq!(s.state().unwrap(), reference.state().unwrap());
    }
}

#[test]
fn critic_target_matches_an_independent_f64_forward() {
    let (sac, cfg) = small_sac(5);
    let (one_step, noise) = small_batch();
    // The same rows as n-step rows of 3 and 2 steps: bootstraps discounted by gamma^3, gamma^2.
    let n_step = Batch {
        horizons: vec![3.0, 2.0],
        ..one_step.clone()
    };
    for (batch, steps) in [(one_step, [1, 1]), (n_step, [3, 2])] {
        critic_target_row_check(&sac, &cfg, &batch, &noise, steps);
    }
}

fn critic_target_row_check(
    sac: &Sac,
    cfg: &SacConfig,
    batch: &Batch,
    noise: &[f32],
    steps: [i32; 2],
) {
    let got = sac.critic_target(batch, &noise[..4]).unwrap();
    let st = sac.state().unwrap();
    let (scale, bias) = ([1.0, 2.0], [0.0, 2.0]);
    let alpha = cfg.alpha;
    for row in 0..2 {
        let s: Vec<f64> = batch.next_obs[3 * row..3 * row + 3]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let out = mlp_f64(&st.actor, &[3, 16, 8, 4], 1, 0, &s);
        let mut input = s.clone();
        let mut log_pi = 0.0;
        for d in 0..2 {
            let ls = out[2 + d].clamp(cfg.log_std_min, cfg.log_std_max);
            let eps = f64::from(noise[2 * row + d]);
            let u = out[d] + ls.exp() * eps;
            input.push(u.tanh() * scale[d] + bias[d]);
            log_pi += log_normal(u, out[d], ls.exp()) - (scale[d] * (1.0 - u.tanh().powi(2))).ln();
        }
        let q: Vec<f64> = (0..2)
            .map(|e| mlp_f64(&st.critic_target, &[5, 16, 8, 1], 2, e, &input)[0])
            .collect();
        let bootstrap = 1.0 - f64::from(batch.terminated[row]);
        let y = f64::from(batch.rewards[row])
            + cfg.gamma.powi(steps[row]) * bootstrap * (q[0].min(q[1]) - alpha * log_pi);
        assert!(
            (f64::from(got[row]) - y).abs() < 1e-4,
            "row {row}: {} vs {y}",
            got[row]
        );
    }
}

#[test]
fn updates_are_deterministic_and_state_round_trips() {
    let (mut a, _) = small_sac(9);
    let (mut b, _) = small_sac(9);
    let (batch, noise) = small_batch();
    let before = a.state().unwrap();
    let sa: Vec<UpdateStats> = (0..3).map(|_| a.update(&batch, &noise).unwrap()).collect();
    let sb: Vec<UpdateStats> = (0..3).map(|_| b.update(&batch, &noise).unwrap()).collect();
    assert_eq!(sa, sb);
    let after = a.state().unwrap();
    assert_eq!(after, b.state().unwrap());
    assert_ne!(after.actor, before.actor, "the actor learns");
    assert_ne!(after.critic, before.critic, "the critics learn");
    assert_ne!(after.critic_target, before.critic_target, "targets follow");
    assert_ne!(
        after.log_alpha, before.log_alpha,
        "the temperature is tuned"
    );
    // A restored agent continues exactly like the original.
    let (mut c, _) = small_sac(1);
    c.load_state(&after).unwrap();
    assert_eq!(
        a.update(&batch, &noise).unwrap(),
        c.update(&batch, &noise).unwrap()
    );
    assert_eq!(a.state().unwrap(), c.state().unwrap());
    // Bad input is refused with an error.
    let mut bad = batch.clone();
    bad.rewards[0] = f32::NAN;
    assert!(a.update(&bad, &noise).is_err());
    assert!(a.update(&batch, &noise[..3]).is_err());
    assert!(a.act(&[0.0; 2], 1, None).is_err());
    let mut wrong = after.clone();
    wrong.actor.pop();
    assert!(c.load_state(&wrong).is_err());
}

#[test]
fn actions_stay_inside_the_box() {
    let (sac, _) = small_sac(2);
    let obs = [100.0f32, -100.0, 50.0];
    for noise in [[8.0f32, -8.0], [-8.0, 8.0]] {
        let a = sac.act(&obs, 1, Some(&noise)).unwrap();
        assert!(
            (-1.0..=1.0).contains(&a[0]) && (0.0..=4.0).contains(&a[1]),
            "{a:?}"
        );
    }
    let det = sac.act(&obs, 1, None).unwrap();
    assert_eq!(det, sac.act(&obs, 1, None).unwrap());
}

#[test]
fn observations_are_normalised_by_their_bounds_and_only_when_asked() {
    let (lo, hi) = (vec![-2.0f32, 0.0, 5.0], vec![2.0f32, 0.04, f32::INFINITY]);
    let raw = [1.0f32, 0.03, 7.0, -2.0, 0.0, 9.0];
    // The closed form: (x - centre) / half-width, the unbounded third value as it is.
    let scaled = [0.5f32, 0.5, 7.0, -1.0, -1.0, 9.0];
    let (mut with, _) = small_sac(4);
    with.set_obs_bounds(&lo, &hi).unwrap();
    let (plain, _) = small_sac(4);
    let a = with.act(&raw, 2, None).unwrap();
    let b = plain.act(&scaled, 2, None).unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-6, "{a:?} vs {b:?}");
    }
    assert_eq!(with.obs_bounds(), (&lo[..], &hi[..]));
    assert!(
        with.set_obs_bounds(&lo[..2], &hi)
            .unwrap_err()
            .is_bad_input()
    );
    // normalize_obs = false: the bounds are ignored.
    let (mut off, _) = small_sac_with(4, |c| c.normalize_obs = false);
    off.set_obs_bounds(&lo, &hi).unwrap();
    assert_eq!(
        off.act(&raw, 2, None).unwrap(),
        plain.act(&raw, 2, None).unwrap()
    );
    assert!(off.obs_bounds().0.is_empty());
}

/// `k` draws uniform in `lo..hi`.
fn uniform_draws(rng: &mut rand_chacha::ChaCha8Rng, lo: f32, hi: f32, k: usize) -> Vec<f32> {
    (0..k)
        .map(|_| rand::RngExt::random_range(rng, lo..hi))
        .collect()
}

/// Pairs of draws in [-1, 1] mapped into `small_sac`'s action box, [-1, 1] x [0, 4].
fn box_actions(draws: Vec<f32>) -> Vec<f32> {
    draws
        .chunks(2)
        .flat_map(|c| [c[0], 2.0 + 2.0 * c[1]])
        .collect()
}

#[test]
fn roll_in_rows_are_cloned_only_where_the_critics_prefer_the_expert() {
    // 16 rows, the first 10 the demonstrator's; two learners alike but for
    // guide_bc_weight take the same update, so their actor losses differ by the filtered
    // cloning term alone, recomputed here from the policy's actions before the update and
    // the updated critics' values of both actions.
    let n = 16;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let mut uniform = |lo: f32, hi: f32, k: usize| uniform_draws(&mut rng, lo, hi, k);
    let actions = box_actions(uniform(-1.0, 1.0, 2 * n));
    let batch = Batch {
        len: n,
        obs: uniform(-1.0, 1.0, 3 * n),
        actions,
        rewards: uniform(-1.0, 0.0, n),
        next_obs: uniform(-1.0, 1.0, 3 * n),
        terminated: vec![0.0; n],
        demo_rows: 0,
        labels: Vec::new(),
        guided: (0..n).map(|i| if i < 10 { 1.0 } else { 0.0 }).collect(),
        horizons: Vec::new(),
    };
    let noise = uniform(-1.5, 1.5, 2 * n * 2);
    let w = 5.0;
    let make = |weight: f64| {
        small_sac_with(4, |c| {
            c.guide_horizon = 10;
            c.guide_steps = 1_000;
            c.guide_bc_weight = weight;
        })
        .0
    };
    let (mut plain, mut cloning) = (make(0.0), make(w));
    let det = plain.act(&batch.obs, n, None).unwrap();
    let base = plain.update(&batch, &noise).unwrap().actor_loss;
    let with = cloning.update(&batch, &noise).unwrap().actor_loss;
    let min_q = |acts: &[f32]| -> Vec<f32> {
        let x = Tensor::cat(
            vec![plain.obs_tensor(&batch.obs, n), plain.tensor(acts, n, 2)],
            2,
        );
        let q = tensor_to_vec(&plain.critic.forward(x)).unwrap();
        (0..n).map(|i| q[i].min(q[n + i])).collect()
    };
    let (q_expert, q_policy) = (min_q(&batch.actions), min_q(&det));
    let keep: Vec<bool> = (0..n)
        .map(|i| batch.guided[i] > 0.0 && q_expert[i] > q_policy[i])
        .collect();
    let kept = keep.iter().filter(|&&k| k).count();
    assert!(
        kept > 0 && kept < 10,
        "the filter should keep some roll-in rows and drop others: {kept}"
    );
    let sq: f64 = (0..n)
        .filter(|&i| keep[i])
        .flat_map(|i| (0..2).map(move |d| (i, d)))
        .map(|(i, d)| f64::from(det[2 * i + d] - batch.actions[2 * i + d]).powi(2))
        .sum();
    let want = w * sq / (kept as f64 * 2.0);
    assert!(
        ((with - base) - want).abs() < 1e-4 * want.max(1.0),
        "cloning term {} vs {want}",
        with - base
    );
    // The critics are the same in both: only the actor's step differs.
    let (a, b) = (plain.state().unwrap(), cloning.state().unwrap());
    assert_eq!(a.critic, b.critic);
    assert_ne!(a.actor, b.actor);
    // No roll-in rows: the term is absent, the update plain SAC's.
    let unguided = Batch {
        guided: vec![0.0; n],
        ..batch.clone()
    };
    let (mut p2, mut c2) = (make(0.0), make(w));
    p2.update(&unguided, &noise).unwrap();
    c2.update(&unguided, &noise).unwrap();
    assert_eq!(p2.state().unwrap(), c2.state().unwrap());
}

/// Largest difference between two lists of vectors, relative to `1 + |b|`.
fn worst_gap(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| (x - y).abs() / (1.0 + y.abs()))
        .fold(0.0, f32::max)
}

#[test]
fn host_kernel_updates_take_the_steps_of_the_burn_form() {
    // Every term of the update at once: normalised observations, demonstration rows with
    // labels, roll-in rows under the Q filter, n-step horizons, terminations and a log-std
    // clamp narrow enough to cut some gradients; five updates, targets moving each time.
    let n = 24;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
    let mut uniform = |lo: f32, hi: f32, k: usize| uniform_draws(&mut rng, lo, hi, k);
    let actions = box_actions(uniform(-1.0, 1.0, 2 * n));
    let labels = box_actions(uniform(-1.0, 1.0, 2 * 6));
    let batch = Batch {
        len: n,
        obs: uniform(-3.0, 3.0, 3 * n),
        actions,
        rewards: uniform(-1.0, 0.0, n),
        next_obs: uniform(-3.0, 3.0, 3 * n),
        terminated: (0..n).map(|i| f32::from(u8::from(i % 5 == 0))).collect(),
        demo_rows: 6,
        labels,
        guided: (0..n).map(|i| f32::from(u8::from(i < 14))).collect(),
        horizons: (0..n).map(|i| (1 + i % 3) as f32).collect(),
    };
    let noises: Vec<Vec<f32>> = (0..5).map(|_| uniform(-2.0, 2.0, 2 * n * 2)).collect();
    // The same with three hidden layers, targets every other update and a fixed temperature.
    for (case, edit) in [
        (
            "all terms",
            Box::new(|c: &mut SacConfig| {
                c.bc_weight = 0.7;
                c.guide_horizon = 10;
                c.guide_steps = 1_000;
                c.guide_bc_weight = 3.0;
                c.log_std_min = -0.02;
                c.log_std_max = 0.02;
                c.target_network_frequency = 1;
                c.tau = 0.2;
            }) as Box<dyn Fn(&mut SacConfig)>,
        ),
        (
            "3 layers, fixed alpha",
            Box::new(|c: &mut SacConfig| {
                c.hidden = vec![12, 10, 8];
                c.target_network_frequency = 2;
                c.tau = 0.3;
                c.autotune = false;
                c.alpha = 0.3;
            }),
        ),
    ] {
        check_host_form(case, &batch, &noises, &*edit);
    }
}

/// Five updates of the host and Burn forms from one agent (config `edit`) on `batch`: the
/// same losses, weights, targets and Adam moments.
fn check_host_form(case: &str, batch: &Batch, noises: &[Vec<f32>], edit: &dyn Fn(&mut SacConfig)) {
    let (mut host, _) = small_sac_with(12, edit);
    host.set_obs_bounds(&[-3.0, -2.0, -1.0], &[3.0, 4.0, 1.0])
        .unwrap();
    let mut burn = host.clone();
    burn.set_host_update(false).unwrap();
    assert!(host.host_update_enabled() && !burn.host_update_enabled());
    for noise in noises {
        let (sh, sb) = (
            host.update(batch, noise).unwrap(),
            burn.update(batch, noise).unwrap(),
        );
        for (x, y) in [
            (sh.qf1_loss, sb.qf1_loss),
            (sh.qf2_loss, sb.qf2_loss),
            (sh.actor_loss, sb.actor_loss),
            (sh.alpha, sb.alpha),
            (sh.alpha_loss, sb.alpha_loss),
        ] {
            assert!(
                (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                "{case}: {sh:?} vs {sb:?}"
            );
        }
    }
    let (h, b) = (host.state().unwrap(), burn.state().unwrap());
    let before = small_sac_with(12, edit).0.state().unwrap();
    for (name, x, y, start) in [
        ("actor", &h.actor, &b.actor, &before.actor),
        ("critic", &h.critic, &b.critic, &before.critic),
        (
            "target",
            &h.critic_target,
            &b.critic_target,
            &before.critic_target,
        ),
        ("actor m", &h.actor_opt.m, &b.actor_opt.m, &b.actor_opt.m),
        ("actor v", &h.actor_opt.v, &b.actor_opt.v, &b.actor_opt.v),
        (
            "critic m",
            &h.critic_opt.m,
            &b.critic_opt.m,
            &b.critic_opt.m,
        ),
        (
            "critic v",
            &h.critic_opt.v,
            &b.critic_opt.v,
            &b.critic_opt.v,
        ),
    ] {
        let gap = worst_gap(x, y);
        assert!(
            gap <= 2e-5,
            "{case}, {name}: host and Burn forms differ by {gap}"
        );
        if !std::ptr::eq(start, y) {
            // Five steps moved the weights by far more than the forms differ.
            assert!(
                worst_gap(y, start) > 100.0 * gap.max(1e-7),
                "{case}, {name} moved"
            );
        }
    }
    assert!((h.log_alpha - b.log_alpha).abs() < 1e-6, "{case}");
    assert!(host.set_host_update(true).is_ok());
}

#[test]
fn a_nan_weight_is_reported_as_divergence_by_both_forms() {
    // A NaN inside a hidden layer must reach the losses (ReLU, its gradient and the log-std
    // clamp pass NaN on, as Burn's do), so that the update says it diverged instead of
    // training on with a silently dead unit.
    let (batch, noise) = small_batch();
    for (tensor, host_form) in [(2, true), (2, false), (4, true)] {
        let (mut sac, _) = small_sac(13);
        let mut state = sac.state().unwrap();
        state.critic[tensor][3] = f32::NAN;
        sac.load_state(&state).unwrap();
        sac.set_host_update(host_form).unwrap();
        let err = sac.update(&batch, &noise).unwrap_err().to_string();
        assert!(err.contains("diverged"), "{err}");
    }
    // Demonstration rows without their labels are refused before anything runs.
    let (mut sac, _) = small_sac(13);
    let short = Batch {
        demo_rows: 2,
        labels: vec![0.1; 3],
        ..batch
    };
    assert!(sac.update(&short, &noise).is_err());
    assert_eq!(sac.updates(), 0);
}
