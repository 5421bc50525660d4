//! Heap allocations of one warm IK step (its own test binary: it installs a counting global
//! allocator). Our code allocates nothing per step; what is counted comes from clarabel: the
//! step's count equals its QP solves times what a bare clarabel solve of the same shape,
//! updated in place the same way, allocates.

use nalgebra::Vector3;
use origami_core::arm::{IkConfig, IkSolver, NUM_JOINTS, So101};
mod counting;

#[test]
fn warm_ik_step_allocations_are_bounded() {
    let cfg = IkConfig::default();
    let mut ik = IkSolver::new(So101::new(), cfg).unwrap();
    let mut q = [0.0, 0.3, -0.4, 0.2, 0.1, 0.0];
    let mut next = [0.0; NUM_JOINTS];
    let d = Vector3::new(0.002, 0.001, -0.001);
    for _ in 0..10 {
        ik.step(&q, &d, &mut next).unwrap();
        q = next;
    }
    let steps = 100;
    // The counter is process-wide: the fewest of three runs, so that a stray allocation of the
    // test harness's own thread (seen once on a loaded machine: 4 in 100 steps) is not taken
    // for the step's, while an allocation of every step shows in every run.
    let per_step = (0..3)
        .map(|_| {
            let before = counting::allocations();
            for k in 0..steps {
                let dk = if k % 2 == 0 { d } else { -d };
                ik.step(&q, &dk, &mut next).unwrap();
                q = next;
            }
            (counting::allocations() - before) as f64 / steps as f64
        })
        .fold(f64::INFINITY, f64::min);
    let per_solve = per_step / cfg.iterations as f64;
    println!("allocations per warm IK step: {per_step} ({per_solve} per clarabel solve)");
    // clarabel's solve timers rebuild their nested maps on every solve (timers/timers.rs:
    // reset clears the sub-timer maps), which is what remains; nothing grows with time.
    assert!(per_solve <= 16.0, "{per_solve} allocations per solve");
    let bare = bare_clarabel_allocations_per_solve();
    println!("a bare clarabel solve of the same shape allocates {bare} times");
    assert_eq!(
        per_step,
        bare * cfg.iterations as f64,
        "the IK step allocates beyond its clarabel solves"
    );
}

/// Allocations per solve of a clarabel QP shaped as the IK's (5 variables, dense upper P,
/// A = [I; -I] in one nonnegative cone, presolve off), with P, q and b overwritten in place
/// before each solve.
fn bare_clarabel_allocations_per_solve() -> f64 {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};
    let n = 5;
    let mut colptr = vec![0];
    let mut rowval = vec![];
    let mut p_vals = vec![];
    for c in 0..n {
        for r in 0..=c {
            rowval.push(r);
            p_vals.push(if r == c { 2.0 } else { 0.1 });
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(n, n, colptr, rowval, p_vals.clone());
    let a = CscMatrix::new(
        2 * n,
        n,
        (0..=n).map(|c| 2 * c).collect(),
        (0..n).flat_map(|c| [c, n + c]).collect(),
        (0..n).flat_map(|_| [1.0, -1.0]).collect(),
    );
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .max_iter(50)
        .build()
        .unwrap();
    let cones = [SupportedConeT::NonnegativeConeT(2 * n)];
    let mut solver =
        DefaultSolver::new(&p, &vec![0.0; n], &a, &vec![0.1; 2 * n], &cones, settings).unwrap();
    let mut q = vec![0.0; n];
    let mut b = vec![0.05; 2 * n];
    let mut run = |k: usize, solver: &mut DefaultSolver<f64>| {
        for (i, v) in q.iter_mut().enumerate() {
            *v = 0.01 * ((k + i) % 3) as f64 - 0.01;
        }
        for (i, v) in b.iter_mut().enumerate() {
            *v = 0.02 + 0.001 * ((k + i) % 5) as f64;
        }
        p_vals[0] = 2.0 + 0.1 * (k % 2) as f64;
        solver.update_P(&p_vals).unwrap();
        solver.update_q(&q).unwrap();
        solver.update_b(&b).unwrap();
        solver.solve();
    };
    for k in 0..10 {
        run(k, &mut solver);
    }
    let solves = 100;
    // The fewest of three runs, as for the IK step.
    (0..3)
        .map(|_| {
            let before = counting::allocations();
            for k in 0..solves {
                run(k, &mut solver);
            }
            (counting::allocations() - before) as f64 / solves as f64
        })
        .fold(f64::INFINITY, f64::min)
}
