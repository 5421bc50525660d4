#!/usr/bin/env python3
"""Control steps per second of Gymnasium-Robotics FetchPush-v4 `env.step` on one core, the
yardstick of origami-sim's speed target (issue 3: the ruler with `gt` observations at least 5x
FetchPush). Not part of the tests.

Setup (a venv of its own; newer mujoco breaks gymnasium-robotics):
    python3 -m venv /tmp/fetchvenv
    /tmp/fetchvenv/bin/pip install mujoco==3.5.0 gymnasium-robotics
Run:
    OMP_NUM_THREADS=1 /tmp/fetchvenv/bin/python scripts/fetchpush_bench.py --steps 5000 \
        --rollout target/release/rollout
With --rollout, it also runs `rollout --task ruler --obs gt --policy random` and prints the ratio.
"""

import argparse
import json
import subprocess
import time


def fetchpush_steps_per_s(steps: int, seed: int) -> float:
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPush-v4")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    # Warm up caches and the first episode's setup.
    for _ in range(100):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt


def ours_steps_per_s(rollout: str, episodes: int) -> float:
    out = subprocess.run(
        [rollout, "--task", "ruler", "--obs", "gt", "--policy", "random",
         "--episodes", str(episodes), "--seed", "0", "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out)["steps_per_s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rollout", help="path to origami-sim's rollout binary")
    ap.add_argument("--episodes", type=int, default=20, help="ruler episodes of 300 steps")
    args = ap.parse_args()
    fetch = fetchpush_steps_per_s(args.steps, args.seed)
    report = {"fetchpush_v4_steps_per_s": fetch}
    if args.rollout:
        ours = ours_steps_per_s(args.rollout, args.episodes)
        report["ruler_gt_steps_per_s"] = ours
        report["ratio"] = ours / fetch
    print(json.dumps(report))


if __name__ == "__main__":
    main()
