//! The single-frame online estimate allocates nothing (counted by a wrapping global allocator;
//! this test binary holds only this test so nothing else allocates meanwhile).

mod common;
use common::{model, pose_points};
use origami_core::estimator::OnlineEstimator;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn single_frame_estimate_does_not_allocate() {
    let mut est = OnlineEstimator::new(&model()).unwrap();
    let frames: Vec<Vec<[f64; 3]>> = (0..20)
        .map(|k| pose_points(0.1 * k as f64, 0.001 * k as f64, 0.05 * k as f64))
        .collect();
    let mut vis = vec![true; frames[0].len()];
    vis[3] = false;
    let (mut q, mut v) = ([0.0; 2], [false; 2]);
    // Warm-up call, then count.
    est.estimate(&frames[0], &vis, &mut q, &mut v).unwrap();
    let before = ALLOCS.load(Ordering::SeqCst);
    for f in &frames {
        est.estimate(f, &vis, &mut q, &mut v).unwrap();
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(
        after - before,
        0,
        "the online estimate allocated {} times",
        after - before
    );
    assert!((q[0] - 1.9).abs() < 1e-9);
}
