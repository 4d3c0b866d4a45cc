"""``col bench tracking``: the seed's policy-gradient study on the strap-down camera task.

The tracking chapter (section "Numerical Results", Table hyperparameters_tt) trains PPO with GAE
(gamma 0.995, lambda 0.98, KL target 0.003) with 20, 60 or 100 episodes per training batch and
finds batch 60 learns fastest; its best agent keeps a randomly moving target in frame for the
whole minute after ~23,000 episodes. Here: SB3's PPO through ``col_core.learn.onpolicy`` with
``episodes_per_batch`` (``EpisodeBatchPPO``: roll-outs of whole episodes) and SB3's
``target_kl`` = 0.003 (its early stop of an update's epochs), rewards scaled by VecNormalize
(``tracking_ppo_config``), on each target motion, at a budget in training episodes. The measure
is the fraction of the simulated minute the target stayed in frame: per block of training
episodes (the learning curve), over the last block, and for the deterministic policy after
training (``--final-episodes`` seeded episodes), each mean +- s.e. over seeds.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from col_core.cli import Opt, every, flat, parse

IDS = {"static": "col/TargetTracking-v0", "linear": "col/TargetTrackingLinear-v0",
       "random": "col/TargetTrackingRandom-v0"}
BATCHES = (20, 60, 100)
SEED_SHAPE = "seed: batch 60 fastest of 20/60/100; the whole minute in frame after ~23,000 episodes (random target)"


@dataclass(frozen=True)
class TrackingBenchConfig:
    """Budget of ``col bench tracking``."""

    episodes: int = 300
    """Training episodes per run (the seed: 20,000 per agent, 50,000 for the best)."""
    seeds: int = 2
    """Runs per (motion, batch) (seeds 0 .. N-1)."""
    batches: tuple[int, ...] = BATCHES
    """Episodes per PPO update, one run each."""
    motions: tuple[str, ...] = tuple(IDS)
    """The target's motions to train on."""
    block: int = 100
    """Training episodes per point of the learning curve."""
    final_episodes: int = 20
    """Episodes of the final evaluation."""
    workers: int = 1
    """Parallel runs (processes)."""

    def __post_init__(self) -> None:
        if min(self.episodes, self.seeds, self.block, self.final_episodes, self.workers, *self.batches) < 1:
            raise ValueError("budgets must be >= 1")
        if not set(self.motions) <= set(IDS):
            raise ValueError(f"motions must be among {tuple(IDS)}")


def tracking_ppo_config(episodes_per_batch: int, total_episodes: int):
    """The seed's PPO settings for the tracking task (SB3's defaults otherwise, 64-64 networks).

    Rewards are scaled (VecNormalize's running std of the discounted return): with gamma 0.995 a
    minute in frame is worth about 100, and SB3's unscaled value loss on that is slow to fit.
    """
    from col_core.learn.onpolicy import OnPolicyConfig

    return OnPolicyConfig(gamma=0.995, gae_lambda=0.98, ppo_target_kl=0.003, episodes_per_batch=episodes_per_batch,
                          total_episodes=total_episodes, normalize_obs=True, normalize_reward=True)


def fraction_in_frame(length: int, success: bool, max_steps: int) -> float:
    """The share of the minute the target was seen in an episode of ``length`` steps: the last
    step of an episode that did not last the minute is the one it left the frame (or the limits)."""
    return min(length if success else length - 1, max_steps) / max_steps


def run_one(args) -> dict:
    """One PPO run (batch size, motion, seed): training curve and the final deterministic fractions."""
    batch, motion, seed, cfg = args
    import gymnasium as gym
    import torch

    from col_core.evaluate import evaluate
    from col_core.learn.onpolicy import train_ppo

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    env_id = IDS[motion]
    res = train_ppo(env_id, tracking_ppo_config(batch, cfg.episodes), seed)
    max_steps = gym.make(env_id).unwrapped.max_steps
    train = [fraction_in_frame(e["length"], e["success"], max_steps) for e in res.episodes]
    finals: list[float] = []
    evaluate(gym.make(env_id), res.policy, cfg.final_episodes, seed=10_000,
             on_episode=lambda i, info, n: finals.append(float(info["fraction_in_frame"])))
    return {"env": env_id, "motion": motion, "batch": batch, "seed": seed, "train_fraction": train,
            "final_fraction": float(np.mean(finals)), "final_full_minute": float(np.mean([f >= 1.0 for f in finals])),
            "env_steps": int(res.policy.model.num_timesteps), "wall_s": round(time.perf_counter() - t0, 1)}


def _blocks(values: list[float], block: int) -> list[float]:
    return [float(np.mean(values[i:i + block])) for i in range(0, len(values), block)]


def render(results: list[dict], command: str, cfg: TrackingBenchConfig) -> str:
    """One row per (motion, batch): mean +- s.e. over seeds of the fractions; then the curves."""
    from col_core.bench.runner import mean_se

    lines = [f"PPO+GAE (gamma 0.995, lambda 0.98, target_kl 0.003) on the strap-down camera tracking task: "
             f"{cfg.episodes} training episodes per run, {cfg.seeds} seeds",
             f"  command: {command}", f"  {SEED_SHAPE}",
             f"  {'target':<7} {'batch':>5} {'n':>2} {'in frame, last ' + str(cfg.block) + ' train ep':>27} "
             f"{'final (deterministic)':>22} {'whole minute':>13} {'env steps':>10}"]
    keys = list(dict.fromkeys((r["motion"], r["batch"]) for r in results))
    for motion, batch in keys:
        rs = [r for r in results if (r["motion"], r["batch"]) == (motion, batch)]
        lm, ls = mean_se(np.mean(r["train_fraction"][-cfg.block:]) for r in rs)
        fm, fs = mean_se(r["final_fraction"] for r in rs)
        wm, _ = mean_se(r["final_full_minute"] for r in rs)
        lines.append(f"  {motion:<7} {batch:>5} {len(rs):>2} {100 * lm:>19.1f} +- {100 * ls:<4.1f}% "
                     f"{100 * fm:>13.1f} +- {100 * fs:<4.1f}% {100 * wm:>12.0f}% {np.mean([r['env_steps'] for r in rs]):>10.0f}")
    lines.append(f"  learning curves (% of the minute in frame per block of {cfg.block} training episodes, mean over seeds):")
    for motion, batch in keys:
        rs = [r for r in results if (r["motion"], r["batch"]) == (motion, batch)]
        curves = [_blocks(r["train_fraction"], cfg.block) for r in rs]
        n = min(len(c) for c in curves)
        lines.append(f"    {motion:<7} batch {batch:>3}: " + " ".join(f"{100 * np.mean([c[i] for c in curves]):.1f}"
                                                                   for i in range(n)))
    return "\n".join(lines)


@dataclass(frozen=True)
class TrackingBench:
    """PPO+GAE with 20/60/100-episode batches on the strap-down camera tracking task."""

    bench: Annotated[TrackingBenchConfig, flat] = TrackingBenchConfig()
    save: bool = True
    """Write the results as JSON under data/bench (``--no-save``: print only)."""


def options(argv: list[str] | None = None) -> TrackingBench:
    """``col bench tracking``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(TrackingBench, argv, prog="col bench tracking",
                 shown={TrackingBenchConfig: every(TrackingBenchConfig, motions=Opt(choices=tuple(IDS)))})


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.learn import save
    from col_core.bench.runner import command_line, process_pool

    a = options(argv)
    cfg = a.bench
    jobs = [(b, m, s, cfg) for m in cfg.motions for b in cfg.batches for s in range(cfg.seeds)]
    t0 = time.perf_counter()
    results = []
    with process_pool(cfg.workers) as pool:
        for r in pool.map(run_one, jobs):  # in order; a line as each run ends
            results.append(r)
            print(f"  [{len(results)}/{len(jobs)}] {r['motion']} batch {r['batch']} seed {r['seed']}: "
                  f"final {100 * r['final_fraction']:.1f}% of the minute ({r['wall_s']:.0f} s)", flush=True)
    print(render(results, command_line("tracking", argv), cfg))
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    if a.save:
        print(f"  saved {save(results, 'tracking')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
