"""``col bench cycle``: the whole Cycle-of-Learning offline with simulated people (demonstrations,
interventions, evaluations, RL), success after each stage over seeded landings, per participant
and mean ± s.e. (``col_core.cycle.run_full_cycles``; docs/learning.md)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Annotated

from col_core.bench.runner import command_line, mean_se
from col_core.cli import Opt, flat, parse
from col_core.cycle import FULL_PROGRESSION, FullCycleConfig, run_full_cycles


#: How a stage of size 0 (``--intervention-episodes 0``, ...) shows: it was not run, so it has no
#: success rate (``FullCycleResult.success()`` leaves it out).
ABSENT = "–"


def _gain(success: dict) -> float | None:
    """RL's gain over the interventions, None when either stage was not run."""
    if "rl" in success and "intervention" in success:
        return success["rl"] - success["intervention"]
    return None


def report(rows: list[dict], command: str, gusts: bool, history: int, eval_episodes: int, wall_s: float) -> str:
    """The bench's table: success % after each stage per participant, then mean ± s.e. over the
    participants; a stage that was not run (0 episodes) shows as ``ABSENT``."""
    stages = tuple(m.value for m in FULL_PROGRESSION)

    def pct(x: float | None, fmt: str, width: int) -> str:
        return f"{ABSENT:>{width}}" if x is None else format(100 * x, fmt)

    def ms(values) -> str:
        values = [x for x in values if x is not None]
        if not values:
            return ABSENT
        m, se = mean_se([100 * x for x in values])
        return f"{m:5.1f} +- {se:4.1f}"

    lines = [f"$ {command}",
             f"full Cycle-of-Learning with simulated people, gusts {'on' if gusts else 'off'}, history k={history}: "
             f"success % over {eval_episodes} landings after each stage ({wall_s:.0f} s)",
             "  participant  " + "  ".join(f"{s:>13}" for s in stages) + "  rl - intervention"]
    for r in rows:
        s = r["success"]
        lines.append(f"  {r['participant']:>11}  " + "  ".join(pct(s.get(k), "13.1f", 13) for k in stages)
                     + "  " + pct(_gain(s), "+17.1f", 17))
    lines.append("  mean +- s.e. " + "  ".join(f"{ms([r['success'].get(k) for r in rows]):>13}" for k in stages)
                 + f"  {ms([_gain(r['success']) for r in rows]):>17}")
    return "\n".join(lines)


#: The bench evaluates the seed's 100 landings after each stage; ``FullCycleConfig``'s own
#: default (50) keeps the tests short. This instance is where the bench's defaults differ.
DEFAULTS = FullCycleConfig(eval_episodes=100)


@dataclass(frozen=True)
class CycleBench:
    """The whole Cycle-of-Learning offline with simulated people: success after each stage."""

    cycle: Annotated[FullCycleConfig, flat] = DEFAULTS
    """One participant's cycle (``participant`` is set per participant: 0 .. N-1)."""
    participants: int = 5
    """Simulated participants (seeds 0 .. N-1), one cycle each."""
    workers: int = 2
    """Processes the participants' cycles run in."""

    def __post_init__(self) -> None:
        if self.participants < 1 or self.workers < 1:
            raise ValueError("--participants and --workers must be >= 1")


#: The options of ``col bench cycle`` among ``FullCycleConfig``'s fields.
SHOWN = {FullCycleConfig: {"gusts": Opt(), "demo_episodes": Opt(), "intervention_episodes": Opt(),
                           "evaluation_episodes": Opt(), "rl_episodes": Opt(), "eval_episodes": Opt(),
                           "history": Opt(metavar="K")}}


def options(argv: list[str] | None = None) -> CycleBench:
    """``col bench cycle``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(CycleBench, argv, prog="col bench cycle", shown=SHOWN)


def main(argv: list[str] | None = None) -> int:
    a = options(argv)
    cfgs = [replace(a.cycle, participant=i) for i in range(a.participants)]
    t0 = time.perf_counter()
    rows = run_full_cycles(cfgs, workers=a.workers)
    c = a.cycle
    print(report(rows, command_line("cycle", argv), c.gusts, c.history, c.eval_episodes, time.perf_counter() - t0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
