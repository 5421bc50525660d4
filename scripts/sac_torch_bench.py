#!/usr/bin/env python3
"""PyTorch reference for `perf`'s `sac_updates_per_s`: the same full SAC update in CleanRL's
style (sac_continuous_action.py), timed on one CPU thread.

Same sizes as origami-rl's benchmark: batch 256, observation dim 20, action dim 3, actor and
twin critics with 3 hidden layers of 256 units; one update = soft TD target, critic step (both
critics, one Adam), actor step, temperature step, Polyak update of the target critics. Like
origami-rl (and SB3) the temperature loss reuses the actor step's log-probabilities; CleanRL
draws a third actor sample for it, which would only slow PyTorch down.

Outside the test suite (needs torch: `pip install torch numpy` into a scratch venv):
    python scripts/sac_torch_bench.py [--threads 1] [--updates 60]
prints one JSON object.
"""

import argparse
import json
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

OBS, ACT, BATCH, H = 20, 3, 256, 256
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def mlp(inp, out):
    return nn.Sequential(
        nn.Linear(inp, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU(),
        nn.Linear(H, H), nn.ReLU(), nn.Linear(H, out),
    )


class Actor(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = mlp(OBS, 2 * ACT)

    def get_action(self, x):
        mean, log_std = self.net(x).chunk(2, dim=-1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        normal = torch.distributions.Normal(mean, log_std.exp())
        u = normal.rsample()
        y = torch.tanh(u)
        # Exact log(1 - tanh(u)^2), as origami-rl computes it.
        log_prob = normal.log_prob(u) - 2.0 * (torch.log(torch.tensor(2.0)) - u - F.softplus(-2.0 * u))
        return y, log_prob.sum(-1, keepdim=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    actor = Actor()
    qf1, qf2 = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)
    qf1_t, qf2_t = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)
    qf1_t.load_state_dict(qf1.state_dict())
    qf2_t.load_state_dict(qf2.state_dict())
    q_opt = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=1e-3)
    a_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
    log_alpha = torch.zeros(1, requires_grad=True)
    al_opt = torch.optim.Adam([log_alpha], lr=1e-3)
    target_entropy = -float(ACT)
    gamma, tau = 0.99, 0.005

    obs = torch.randn(BATCH, OBS)
    nxt = torch.randn(BATCH, OBS)
    act = torch.tanh(torch.randn(BATCH, ACT))
    rew = torch.randn(BATCH, 1)
    done = (torch.arange(BATCH) % 50 == 0).float().unsqueeze(1)

    def update():
        alpha = log_alpha.exp().item()
        with torch.no_grad():
            na, nlp = actor.get_action(nxt)
            x = torch.cat([nxt, na], 1)
            min_q = torch.min(qf1_t(x), qf2_t(x)) - alpha * nlp
            y = rew + gamma * (1 - done) * min_q
        x = torch.cat([obs, act], 1)
        qf_loss = F.mse_loss(qf1(x), y) + F.mse_loss(qf2(x), y)
        q_opt.zero_grad()
        qf_loss.backward()
        q_opt.step()

        pi, log_pi = actor.get_action(obs)
        x = torch.cat([obs, pi], 1)
        actor_loss = (alpha * log_pi - torch.min(qf1(x), qf2(x))).mean()
        a_opt.zero_grad()
        actor_loss.backward()
        a_opt.step()

        alpha_loss = (-log_alpha.exp() * (log_pi.detach() + target_entropy)).mean()
        al_opt.zero_grad()
        alpha_loss.backward()
        al_opt.step()

        with torch.no_grad():
            for net, tgt in ((qf1, qf1_t), (qf2, qf2_t)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.data.copy_(tau * p.data + (1 - tau) * tp.data)

    for _ in range(args.warmup):
        update()
    t0 = time.perf_counter()
    for _ in range(args.updates):
        update()
    rate = args.updates / (time.perf_counter() - t0)
    print(json.dumps({"torch": torch.__version__, "threads": args.threads, "updates_per_s": rate}))


if __name__ == "__main__":
    main()
