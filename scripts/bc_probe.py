# Can a memoryless MLP predict the scripted policy's action from the observation? Reads the
# demonstration rows (the head) of an origami-rl run's replay buffer (a run with --demo-steps,
# and --dagger-steps: then the head also holds the states the policy visited, with the
# expert's labels) and fits ridge and an MLP on the earlier 80%, scoring R^2 on the later
# episodes; with labels, also the policy's own actions against them on the DAgger rows.
# Usage: .venv/bin/python scripts/bc_probe.py RUN_DIR   (the venv of scripts/test.sh)
import json, struct, sys, numpy as np
from sklearn.neural_network import MLPRegressor
from sklearn.linear_model import Ridge
from sklearn.metrics import r2_score
run = sys.argv[1]
meta = json.load(open(f"{run}/checkpoint/meta.json"))
n_demo = meta["progress"]["demo_transitions"]; od = meta["obs_dim"]
b = open(f"{run}/checkpoint/replay.bin", "rb").read()
assert b[:8] == b"ORIGF32\x01"
hl = struct.unpack("<Q", b[8:16])[0]
index = json.loads(b[16:16 + hl]); off = 16 + hl; arr = {}
for name, length in index:
    arr[name] = np.frombuffer(b, dtype="<f4", count=length, offset=off); off += 4 * length
obs = arr["obs"].reshape(-1, od)[:n_demo]; taken = arr["actions"].reshape(-1, 3)[:n_demo]
labels = arr.get("labels", np.zeros(0, dtype="<f4")).reshape(-1, 3)
act = labels[:n_demo] if len(labels) >= n_demo else taken
dagger = meta["config"].get("dagger_steps", 0) > 0
if dagger:
    d0 = meta["config"]["demo_steps"]
    gap = ((taken[d0:] - act[d0:]) ** 2).mean(0)
    print(f"DAgger rows {d0}..{n_demo}: mean squared gap of the policy's actions to the labels {gap.round(3)}")
lo, hi = np.array(meta["obs_low"]), np.array(meta["obs_high"])
fin = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
x = obs.copy(); x[:, fin] = 2 * (obs[:, fin] - lo[fin]) / (hi[fin] - lo[fin]) - 1
cut = int(0.8 * n_demo)  # later episodes held out (8 envs interleaved in time)
print(f"{n_demo} demo rows, obs dim {od}; action std {act.std(0).round(3)}")
lin = Ridge(1e-3).fit(x[:cut], act[:cut])
print("ridge  held-out R2 per dim", r2_score(act[cut:], lin.predict(x[cut:]), multioutput="raw_values").round(3))
mlp = MLPRegressor((256, 256, 256), max_iter=60, random_state=0, early_stopping=False).fit(x[:cut], act[:cut])
print("mlp    train R2", r2_score(act[:cut], mlp.predict(x[:cut]), multioutput="raw_values").round(3))
print("mlp    held-out R2", r2_score(act[cut:], mlp.predict(x[cut:]), multioutput="raw_values").round(3))
