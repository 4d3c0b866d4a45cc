"""``col bench pendulum``: the seed's DDPG validation on Pendulum-v1 and its three variants.

The morphing-wing chapter ("Validation of the Learning Algorithm", Fig. val_ddpg) trains one
DDPG with one set of hyper-parameters (``DDPGConfig.morphing_wing``: tau 0.001, lrs 1e-4 / 1e-3,
buffer 1e5, batch 64, gamma 0.99) on the pendulum upswing with unit mass, double mass, double
length and half gravity, and calls more than -200 per 200-step episode satisfactory (Pendulum's
own reward, the seed's Eq. cost_ddpg). This bench does the same at a budget given in training
episodes (200 steps each) and prints, per env: the final mean return of the deterministic actor
(mean +- s.e. over seeds), the last training episodes' return, the first evaluation above -200
and the learning curve (evaluation return against training episodes, mean over seeds).

``Pendulum-v1`` is wrapped in ``RescaleAction(-1, 1)``, the variants' own action scaling
(``col_core/envs/pendulum.py``), so the four envs differ only in their physics.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from col_core.cli import Opt, every, flat, parse

ENVS = ("Pendulum-v1", "col/PendulumHeavy-v0", "col/PendulumLong-v0", "col/PendulumLowGravity-v0")
SATISFACTORY = -200.0  # the seed's mark per episode
EPISODE_STEPS = 200


@dataclass(frozen=True)
class PendulumBenchConfig:
    """Budget of ``col bench pendulum`` (training episodes of 200 steps)."""

    episodes: int = 100
    """Training episodes (200 steps each) per run."""
    seeds: int = 2
    """Runs per env (seeds 0 .. N-1)."""
    eval_every: int = 10
    """Training episodes between evaluations of the deterministic actor."""
    eval_episodes: int = 5
    """Episodes of each evaluation during training."""
    final_episodes: int = 20
    """Episodes of the final evaluation."""
    learning_starts: int = 1_000
    """Random-policy-free warm-up: env steps before the first update (not in the seed)."""
    workers: int = 1
    """Parallel runs (processes)."""
    envs: tuple[str, ...] = ENVS
    """The envs to train on."""

    def __post_init__(self) -> None:
        if min(self.episodes, self.seeds, self.eval_every, self.eval_episodes, self.final_episodes, self.workers) < 1:
            raise ValueError("budgets must be >= 1")
        if not set(self.envs) <= set(ENVS):
            raise ValueError(f"envs must be among {ENVS}")


SHOWN = every(PendulumBenchConfig, envs=Opt(choices=ENVS))
"""``col bench pendulum``'s options: every field of the config."""


def make_env(env_id: str):
    """The env ``env_id`` with actions in [-1, 1] (``Pendulum-v1`` rescaled, the variants as they are)."""
    import gymnasium as gym
    from gymnasium.wrappers import RescaleAction

    import col_core  # noqa: F401  (registers the variants)

    env = gym.make(env_id)
    return RescaleAction(env, np.float32(-1.0), np.float32(1.0)) if env_id == "Pendulum-v1" else env


def run_one(args) -> dict:
    """One DDPG run on one env and seed (one process, one torch thread)."""
    env_id, seed, cfg = args
    import torch
    from gymnasium.wrappers import RecordEpisodeStatistics

    from col_core.learn.ddpg import DDPG, DDPGConfig
    from col_core.learn.trainer import OffPolicyTrainer, TrainConfig

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    env = RecordEpisodeStatistics(make_env(env_id), buffer_length=cfg.episodes + 1)
    algo = DDPG(3, 1, DDPGConfig.morphing_wing(), seed=seed)
    tc = TrainConfig(env_steps=cfg.episodes * EPISODE_STEPS, learning_starts=cfg.learning_starts,
                     eval_every=cfg.eval_every * EPISODE_STEPS, eval_episodes=cfg.eval_episodes,
                     final_eval_episodes=cfg.final_episodes, seed=seed)
    trainer = OffPolicyTrainer(env, make_env(env_id), algo, tc)
    final = trainer.run()
    curve = [(r["env_steps"] // EPISODE_STEPS, r["eval_return"]) for r in trainer.history if r["phase"] == "training"]
    returns = [float(r) for r in env.return_queue]
    start = trainer.history[0]["eval_return"]  # the untrained actor
    # algo / demonstrator / start: the keys bench.learn's progress line prints
    return {"env": env_id, "algo": "ddpg", "demonstrator": env_id, "seed": seed, "start": start,
            "final": final["eval_return"], "curve": curve, "train_returns": returns,
            "wall_s": round(time.perf_counter() - t0, 1)}


def first_satisfactory(curve: list[tuple[int, float]]) -> int | None:
    """The training episode of the first evaluation above the seed's -200 mark (None: never)."""
    return next((ep for ep, ret in curve if ret > SATISFACTORY), None)


def render(results: list[dict], command: str, cfg: PendulumBenchConfig) -> str:
    """The table: one row per env, then the mean learning curve of each env."""
    from col_core.bench.runner import mean_se

    lines = [f"DDPG (seed's morphing-wing settings) on the pendulum variants: {cfg.episodes} training episodes "
             f"x {EPISODE_STEPS} steps, {cfg.seeds} seeds, final = {cfg.final_episodes} deterministic episodes",
             f"  command: {command}",
             f"  {'env':<28} {'n':>2} {'final return':>17} {'last 10 train ep':>17} {'> -200 at ep':>13} {'>-200':>6}"]
    for env_id in dict.fromkeys(r["env"] for r in results):
        rs = [r for r in results if r["env"] == env_id]
        fm, fs = mean_se(r["final"] for r in rs)
        tm, ts = mean_se(np.mean(r["train_returns"][-10:]) for r in rs)
        firsts = [first_satisfactory(r["curve"]) for r in rs]
        first = "/".join("-" if f is None else str(f) for f in firsts)
        ok = sum(r["final"] > SATISFACTORY for r in rs)
        lines.append(f"  {env_id:<28} {len(rs):>2} {fm:>9.1f} +- {fs:<5.1f} {tm:>9.1f} +- {ts:<5.1f} {first:>13} "
                     f"{ok:>3}/{len(rs)}")
    lines.append("  learning curves (evaluation return at training episode, mean over seeds):")
    for env_id in dict.fromkeys(r["env"] for r in results):
        rs = [r for r in results if r["env"] == env_id]
        points = sorted({ep for r in rs for ep, _ in r["curve"]})
        row = [f"{ep}:{np.mean([v for r in rs for e, v in r['curve'] if e == ep]):.0f}" for ep in points]
        lines.append(f"    {env_id:<28} " + " ".join(row))
    return "\n".join(lines)


@dataclass(frozen=True)
class PendulumBench:
    """DDPG with the seed's settings on Pendulum-v1 and its three variants."""

    bench: Annotated[PendulumBenchConfig, flat] = PendulumBenchConfig()
    save: bool = True
    """Write the results as JSON under data/bench (``--no-save``: print only)."""


def options(argv: list[str] | None = None) -> PendulumBench:
    """``col bench pendulum``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(PendulumBench, argv, prog="col bench pendulum", shown={PendulumBenchConfig: SHOWN})


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.learn import _map, save
    from col_core.bench.runner import command_line

    a = options(argv)
    cfg = a.bench
    t0 = time.perf_counter()
    results = _map(run_one, [(e, s, cfg) for e in cfg.envs for s in range(cfg.seeds)], cfg.workers)
    print(render(results, command_line("pendulum", argv), cfg))
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    if a.save:
        print(f"  saved {save(results, 'pendulum')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
