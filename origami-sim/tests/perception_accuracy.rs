//! Discovery on recorded demonstrations meets origami-core's accuracy table, scored against the
//! recorder's truth.json by origami-core's scorer (as `origami demo` scores): links and
//! topology right, ARI >= 0.95, axis direction within 2 degrees, pivot within 5 mm, joint types
//! right.

use origami_core::estimator::{DiscoveryConfig, OnlineEstimator, discover};
use origami_core::metrics::{ScoreConfig, score};
use origami_sim::Task;
use origami_sim::perception::{RecordConfig, record};

fn check(task: Task, seed: u64) {
    let rec = record(&RecordConfig::new(task, seed)).unwrap();
    let d = discover(&rec.demo, &DiscoveryConfig::default()).unwrap();
    let (q, valid) = OnlineEstimator::new(&d.model)
        .unwrap()
        .estimate_tracks(&rec.test)
        .unwrap();
    let s = score(&d.model, &rec.truth, &q, &valid, &ScoreConfig::default()).unwrap();
    let name = task.name();
    assert!(
        s.links_right && s.topology_right,
        "{name}: {} links, topology {}",
        s.links_est,
        s.topology_right
    );
    assert!(s.ari >= 0.95, "{name}: ARI {}", s.ari);
    for j in &s.joints {
        assert!(j.type_correct, "{name}: joint {} type", j.true_joint);
        let dir = j.axis_dir_err_deg.unwrap();
        assert!(dir <= 2.0, "{name}: joint {} axis {dir} deg", j.true_joint);
        if let Some(mm) = j.axis_pos_err_mm {
            assert!(mm <= 5.0, "{name}: joint {} pivot {mm} mm", j.true_joint);
        }
    }
}

#[test]
fn ruler_demo_discovers_the_true_chain() {
    check(Task::Ruler, 0);
}

#[test]
fn knife_a_demo_discovers_the_true_slide() {
    check(Task::KnifeA, 0);
}
