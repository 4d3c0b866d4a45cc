"""``col bench cycle``: the whole Cycle-of-Learning offline with simulated people (demonstrations,
interventions, evaluations, RL), success after each stage over seeded landings, per participant
and mean ± s.e. (``col_core.cycle.run_full_cycles``; docs/learning.md)."""

from __future__ import annotations

import argparse
import time

from col_core.bench.runner import command_line, mean_se
from col_core.cycle import FULL_PROGRESSION, FullCycleConfig, run_full_cycles
from col_core.learn.history import DEFAULT_HISTORY


def report(rows: list[dict], command: str, gusts: bool, history: int, eval_episodes: int, wall_s: float) -> str:
    stages = tuple(m.value for m in FULL_PROGRESSION)

    def ms(values) -> str:
        m, se = mean_se([100 * x for x in values])
        return f"{m:5.1f} +- {se:4.1f}"

    lines = [f"$ {command}",
             f"full Cycle-of-Learning with simulated people, gusts {'on' if gusts else 'off'}, history k={history}: "
             f"success % over {eval_episodes} landings after each stage ({wall_s:.0f} s)",
             "  participant  " + "  ".join(f"{s:>13}" for s in stages) + "  rl - intervention"]
    for r in rows:
        s = r["success"]
        lines.append(f"  {r['participant']:>11}  " + "  ".join(f"{100 * s[k]:13.1f}" for k in stages)
                     + f"  {100 * (s['rl'] - s['intervention']):+17.1f}")
    lines.append("  mean +- s.e. " + "  ".join(f"{ms([r['success'][k] for r in rows]):>13}" for k in stages)
                 + f"  {ms([r['success']['rl'] - r['success']['intervention'] for r in rows]):>17}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    d = FullCycleConfig()  # the defaults live in the config
    p = argparse.ArgumentParser(prog="col bench cycle", description=__doc__.splitlines()[0])
    p.add_argument("--participants", type=int, default=5)
    p.add_argument("--gusts", action="store_true")
    p.add_argument("--demo-episodes", type=int, default=d.demo_episodes)
    p.add_argument("--intervention-episodes", type=int, default=d.intervention_episodes)
    p.add_argument("--evaluation-episodes", type=int, default=d.evaluation_episodes)
    p.add_argument("--rl-episodes", type=int, default=d.rl_episodes)
    p.add_argument("--eval-episodes", type=int, default=100,
                   help="landings evaluated after each stage (the seed's 100; the config's own default is "
                        f"{d.eval_episodes}, for tests)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--history", type=int, default=DEFAULT_HISTORY, metavar="K", help="observation history k")
    a = p.parse_args(argv)
    try:
        cfgs = [FullCycleConfig(participant=i, gusts=a.gusts, demo_episodes=a.demo_episodes,
                                intervention_episodes=a.intervention_episodes,
                                evaluation_episodes=a.evaluation_episodes, rl_episodes=a.rl_episodes,
                                eval_episodes=a.eval_episodes, history=a.history) for i in range(a.participants)]
    except ValueError as e:
        p.error(str(e))
    t0 = time.perf_counter()
    rows = run_full_cycles(cfgs, workers=a.workers)
    print(report(rows, command_line("cycle", argv), a.gusts, a.history, a.eval_episodes, time.perf_counter() - t0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
