//! The scripted policy solves the tasks within their time limits (a regression check on the
//! tasks' solvability; `rollout --policy scripted` measures the rate on many episodes).

use origami_core::env::Env;
use origami_sim::{EnvConfig, ObsMode, ScriptedPolicy, SimEnv, Task};

fn solved(task: Task, seeds: std::ops::Range<u64>) -> usize {
    let mut env = SimEnv::new(EnvConfig::new(task), ObsMode::Gt).unwrap();
    let mut policy = ScriptedPolicy::new();
    let mut n = 0;
    for seed in seeds {
        env.reset(Some(seed)).unwrap();
        policy.reset();
        loop {
            let s = env.step(&policy.act(&env)).unwrap();
            if s.done() {
                n += usize::from(s.info.success);
                // Success is the only termination.
                assert_eq!(s.terminated, s.info.success);
                break;
            }
        }
    }
    n
}

#[test]
fn scripted_policy_solves_the_knives() {
    for task in [Task::KnifeA, Task::KnifeB, Task::KnifeC] {
        assert_eq!(solved(task, 1000..1005), 5, "{}", task.name());
    }
}

#[test]
fn scripted_policy_solves_most_ruler_episodes() {
    let n = solved(Task::Ruler, 1000..1008);
    assert!(n >= 4, "{n} of 8");
}
