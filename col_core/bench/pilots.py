"""``col bench pilots``: how well the stand-ins for people fly (100 seeded episodes each)."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from col_core.envs.lunar import DENSE_ID, make_sparse_lunar
from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.pilots import LunarHeuristicPilot, QuadrotorPilot, lunar_human, quadrotor_human


@dataclass(frozen=True)
class PilotsBenchConfig:
    """How many seeded episodes each pilot flies."""

    episodes: int = 100
    """Seeded episodes of each pilot on each task variant."""
    seed: int = 0
    """Seed of the first episode (episode i: seed + i) and of the simulated humans."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError("--episodes must be >= 1")


def _random(n_actions: int, seed: int):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1, 1, n_actions).astype(np.float32)


def run(config: PilotsBenchConfig = PilotsBenchConfig()) -> list[tuple[str, str]]:
    episodes, seed = config.episodes, config.seed
    rows = []
    for n in (4, 3, 2):
        for gusts in (True, False):
            env = QuadrotorLandingEnv(gusts=gusts, n_actions=n)
            for name, flyer in (("scripted pilot", QuadrotorPilot(n_actions=n)),
                                ("simulated human", quadrotor_human(n_actions=n, seed=seed)),
                                ("random policy", _random(n, seed))):
                r = evaluate(env, flyer, episodes, seed)
                rows.append((f"quadrotor {n} actions, gusts {'on ' if gusts else 'off'}, {name}",
                             f"success {100 * r['success_rate']:5.1f}%  mean length {r['mean_length']:5.1f}"))
    dense, sparse = gym.make(DENSE_ID), make_sparse_lunar()
    for name, flyer in (("heuristic", LunarHeuristicPilot()), ("simulated human", lunar_human(seed=seed))):
        for label, env in (("dense ", dense), ("sparse", sparse)):
            r = evaluate(env, flyer, episodes, seed)
            rows.append((f"lunar {label} {name}", f"return {r['mean_return']:7.1f} +- {r['se_return']:.1f} (s.e.)"))
    return rows


def report(rows, command: str) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join([f"col bench pilots  (command: {command})"] + [f"  {k:<{width}}  {v}" for k, v in rows])


def options(argv: list[str] | None = None) -> PilotsBenchConfig:
    """``col bench pilots``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    from col_core.cli import parse

    return parse(PilotsBenchConfig, argv, prog="col bench pilots", description=__doc__.splitlines()[0])


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.runner import command_line

    print(report(run(options(argv)), command_line("pilots", argv)))
    return 0
