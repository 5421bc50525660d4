//! The scripted policy solves the tasks within their time limits (a regression check on the
//! tasks' solvability; `rollout --policy scripted` measures the rate on many episodes).

use origami_core::env::Env;
use origami_sim::{EnvConfig, ObsMode, ScriptedPolicy, SimEnv, Task};

fn solved(task: Task, seeds: std::ops::Range<u64>) -> usize {
    solved_by(task, seeds, ScriptedPolicy::new())
}

fn solved_by(task: Task, seeds: std::ops::Range<u64>, mut policy: ScriptedPolicy) -> usize {
    let mut env = SimEnv::new(EnvConfig::new(task), ObsMode::Gt).unwrap();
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

/// A named constructor of a scripted policy.
type Make = (&'static str, fn() -> ScriptedPolicy);

/// The memoryless policy and its smooth variant, whose actions are functions of the state.
const MEMORYLESS: [Make; 2] = [
    ("memoryless", ScriptedPolicy::memoryless),
    ("smooth", ScriptedPolicy::smooth),
];

#[test]
fn memoryless_policies_solve_the_knives_and_most_ruler_episodes() {
    for (name, make) in MEMORYLESS {
        for task in [Task::KnifeA, Task::KnifeB, Task::KnifeC] {
            assert_eq!(
                solved_by(task, 1000..1005, make()),
                5,
                "{name}: {}",
                task.name()
            );
        }
        let n = solved_by(Task::Ruler, 1000..1008, make());
        assert!(n >= 4, "{name}: {n} of 8");
    }
}

#[test]
fn memoryless_policies_act_on_the_state_alone() {
    // Along an episode it drives, a fresh copy asked at every step answers the same action:
    // nothing it did before enters (what lets a policy without memory imitate it).
    for (name, make) in MEMORYLESS {
        let mut env = SimEnv::new(EnvConfig::new(Task::Ruler), ObsMode::Gt).unwrap();
        env.reset(Some(1001)).unwrap();
        let mut policy = make();
        let mut moved = 0.0f32;
        for _ in 0..150 {
            let a = policy.act(&env);
            assert_eq!(a, make().act(&env), "{name}");
            moved += a.iter().map(|v| v.abs()).sum::<f32>();
            if env.step(&a).unwrap().done() {
                break;
            }
        }
        assert!(moved > 10.0, "{name} hardly moved: {moved}");
    }
}
