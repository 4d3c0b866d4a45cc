"""``col bench learn --only throughput``: CoL updates per second against a bare torch loop.

Ours: ``MixedSampler`` (25 % expert, 75 % agent) from real buffers plus ``CoL.update`` (the
combined loss, two Adam steps, Polyak update, metrics). Bare: the same maths written as one
plain function on plain ``nn.Sequential`` networks, drawing the batch by indexing tensors that
already hold the data. Both use 3x128 ELU nets, batch 512, one torch thread. Rounds alternate.
"""

from __future__ import annotations

import copy
import statistics
import time

import numpy as np
import torch
from torch import nn

from col_core.learn.buffers import ExpertBuffer, MixedSampler, ReplayBuffer
from col_core.learn.col import CoL, CoLConfig


def _mlp(n_in: int, n_out: int, tanh: bool) -> nn.Sequential:
    layers = [nn.Linear(n_in, 128), nn.ELU(), nn.Linear(128, 128), nn.ELU(), nn.Linear(128, 128), nn.ELU(),
              nn.Linear(128, n_out)]
    return nn.Sequential(*layers, nn.Tanh()) if tanh else nn.Sequential(*layers)


def _bare_loop(data: dict[str, torch.Tensor], n_updates: int, obs_dim: int, act_dim: int) -> float:
    actor, critic = _mlp(obs_dim, act_dim, True), _mlp(obs_dim + act_dim, 1, False)
    actor_t, critic_t = copy.deepcopy(actor), copy.deepcopy(critic)
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-3)
    opt_c = torch.optim.Adam(critic.parameters(), lr=1e-4)
    n = len(data["obs"])
    gen = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    for _ in range(n_updates):
        idx = torch.randint(0, n, (512,), generator=gen)
        s, a, r, s2, d, e = (data[k][idx] for k in ("obs", "action", "reward", "next_obs", "done", "expert"))
        with torch.no_grad():
            target = r + 0.99 * (1 - d) * critic_t(torch.cat([s2, actor_t(s2)], -1)).squeeze(-1)
        q = critic(torch.cat([s, a], -1)).squeeze(-1)
        loss_q = 0.5 * ((target - q) ** 2).mean()
        pi = actor(s)
        for p in critic.parameters():
            p.requires_grad_(False)
        loss_a = -critic(torch.cat([s, pi], -1)).mean()
        for p in critic.parameters():
            p.requires_grad_(True)
        loss_bc = (0.5 * ((pi - a) ** 2).sum(-1) * e).sum() / e.sum().clamp(min=1)
        l2 = sum((m.weight**2).sum() for m in critic if isinstance(m, nn.Linear)) + sum(
            (m.weight**2).sum() for m in actor if isinstance(m, nn.Linear))
        loss = loss_q + loss_a + loss_bc + 1e-5 * l2
        opt_a.zero_grad()
        opt_c.zero_grad()
        loss.backward()
        opt_a.step()
        opt_c.step()
        with torch.no_grad():
            for net, tgt in ((actor, actor_t), (critic, critic_t)):
                for p, pt in zip(net.parameters(), tgt.parameters()):
                    pt.mul_(0.995).add_(p, alpha=0.005)
    return n_updates / (time.perf_counter() - t0)


def _ours(sampler: MixedSampler, algo: CoL, n_updates: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n_updates):
        algo.update(sampler.sample(512))
    return n_updates / (time.perf_counter() - t0)


def run(updates: int = 300, rounds: int = 3, obs_dim: int = 8, act_dim: int = 2) -> dict[str, float]:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    n_exp, n_agent = 5_000, 50_000
    expert, agent = ExpertBuffer(obs_dim, act_dim, seed=0), ReplayBuffer(500_000, obs_dim, act_dim, seed=1)
    for buf, n in ((expert, n_exp), (agent, n_agent)):
        buf.add_batch(rng.standard_normal((n, obs_dim)), rng.uniform(-1, 1, (n, act_dim)),
                      rng.standard_normal(n), rng.standard_normal((n, obs_dim)), np.zeros(n))
    sampler = MixedSampler(expert, agent, 0.25)
    algo = CoL(obs_dim, act_dim, CoLConfig(), seed=0)
    data = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in {
        "obs": rng.standard_normal((n_agent, obs_dim)), "action": rng.uniform(-1, 1, (n_agent, act_dim)),
        "reward": rng.standard_normal(n_agent), "next_obs": rng.standard_normal((n_agent, obs_dim)),
        "done": np.zeros(n_agent), "expert": (rng.random(n_agent) < 0.25).astype(np.float32)}.items()}
    _ours(sampler, algo, 20), _bare_loop(data, 20, obs_dim, act_dim)  # warm-up
    ours, bare = [], []
    for _ in range(rounds):
        ours.append(_ours(sampler, algo, updates))
        bare.append(_bare_loop(data, updates, obs_dim, act_dim))
    return {"ours_updates_per_s": statistics.median(ours), "bare_updates_per_s": statistics.median(bare),
            "ratio": statistics.median(o / b for o, b in zip(ours, bare)), "rounds": rounds, "updates": updates}


def report(r: dict[str, float]) -> str:
    return "\n".join([
        "  CoL update throughput (batch 512, 3x128 ELU, 1 torch thread)",
        f"    ours (sampler + CoL.update)   {r['ours_updates_per_s']:8.1f} updates/s",
        f"    bare torch loop, same maths   {r['bare_updates_per_s']:8.1f} updates/s",
        f"    ours / bare (median ratio)    {r['ratio']:8.2f}   (goal >= 0.8)",
        f"    medians over {r['rounds']} alternating rounds of {r['updates']} updates",
    ])
