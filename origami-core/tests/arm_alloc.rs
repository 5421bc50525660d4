//! Heap allocations of one warm IK step (its own test binary: it installs a counting global
//! allocator). Our code allocates nothing per step; what is counted comes from clarabel.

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
    let before = counting::allocations();
    for k in 0..steps {
        let dk = if k % 2 == 0 { d } else { -d };
        ik.step(&q, &dk, &mut next).unwrap();
        q = next;
    }
    let per_step = (counting::allocations() - before) as f64 / steps as f64;
    let per_solve = per_step / cfg.iterations as f64;
    println!("allocations per warm IK step: {per_step} ({per_solve} per clarabel solve)");
    // clarabel's solve timers rebuild their nested maps on every solve (timers/timers.rs:
    // reset clears the sub-timer maps), which is what remains; nothing grows with time.
    assert!(per_solve <= 16.0, "{per_solve} allocations per solve");
}
