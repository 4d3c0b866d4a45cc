"""The seed's demonstrations + interventions study with simulated participants (SPEC §2).

``run`` trains a BC policy from scratch for every (participant, condition, episode count) and
evaluates each final model over ``eval_episodes`` gusty landings; ``report`` prints the seed's
two figures as a table (task completion and human samples, mean ± s.e. across participants)
with the seed's numbers beside ours, then the seed's CoL-vs-Demo summary.

The seed's summary numbers are percentage points of completion (20 episodes: 90.25 - 76.25 =
"14.00%") and per-sample ratios ``(completion_CoL / samples_CoL) / (completion_Demo /
samples_Demo)`` (20 episodes: 1.90, which puts Demo at about 1574.5 / (1 - 0.3779) = 2531
samples). "Averaged over all conditions" we read as the mean ± s.e. over the episode counts.
"""

from __future__ import annotations

import math

from col_core.bench import human_time
from col_core.bench.runner import mean_se
from col_core.cycle import CONDITIONS, ProtocolRow, run_protocol

#: The seed's task completion %, (mean, s.e.) over 4 participants.
SEED_COMPLETION = {("col", 20): (90.25, 5.63), ("demo", 20): (76.25, 2.72),
                   ("col", 8): (74.75, 9.38), ("demo", 8): (54.00, 8.95)}
#: The seed's human samples, (mean, s.e.); Demo at 20 is implied by "37.79% fewer".
SEED_SAMPLES = {("col", 20): (1574.5, 54.22), ("demo", 20): (1574.5 / (1 - 0.3779), None)}
#: CoL vs Demo at 20 episodes and averaged over episode counts (mean, s.e.).
SEED_AT_20 = {"gain": (14.00, None), "fewer": (37.79, None), "ratio": (1.90, None)}
SEED_MEAN = {"gain": (12.81, 3.61), "fewer": (32.05, 3.25), "ratio": (1.84, None)}
LABELS = {"demo": "Demo", "int": "Int", "col": "CoL"}


def run(participants: int = 4, episode_counts=(4, 8, 12, 20), conditions=CONDITIONS,
        eval_episodes: int = 100, workers: int = 1, **kw) -> list[ProtocolRow]:
    """``run_protocol`` with the seed's defaults (4 participants, 4/8/12/20 episodes, 100 runs)."""
    return run_protocol(participants, episode_counts, conditions, eval_episodes, workers, **kw)


def compare(rows: list[ProtocolRow]) -> dict:
    """CoL vs Demo at each episode count: completion gain (points), % fewer samples, ratio."""
    by = {(r.condition, r.episodes): r for r in rows}
    out = {}
    for (c, n), col in sorted(by.items(), key=lambda kv: kv[0][1]):
        demo = by.get(("demo", n))
        if c != "col" or demo is None:
            continue
        ratio = _per_sample(col) / _per_sample(demo) if _per_sample(demo) > 0 else math.nan
        out[n] = {"gain": col.completion_mean - demo.completion_mean,
                  "fewer": 100.0 * (1.0 - col.samples_mean / demo.samples_mean), "ratio": ratio}
    return out


def _per_sample(row: ProtocolRow) -> float:
    return row.completion_mean / row.samples_mean if row.samples_mean > 0 else math.nan


def _by_episodes(rows: list[ProtocolRow]) -> list[ProtocolRow]:
    """Grouped by episode count like the seed's figure panels (A: 4, B: 8, ...)."""
    order = {c: i for i, c in enumerate(CONDITIONS)}
    return sorted(rows, key=lambda r: (r.episodes, order.get(r.condition, len(order))))


def _pm(mean: float | None, se: float | None, fmt: str = ".2f") -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    return f"{mean:{fmt}}" + ("" if se is None else f" ± {se:{fmt}}")


def _table(rows: list[ProtocolRow]) -> list[str]:
    head = (f"  {'condition':<9} {'N':>3}  {'completion %':>16} {'seed':>16}   {'human samples':>17} {'seed':>17}"
            f"  {'human min':>12}")
    lines = [head]
    for r in _by_episodes(rows):
        ref_c, ref_s = SEED_COMPLETION.get((r.condition, r.episodes)), SEED_SAMPLES.get((r.condition, r.episodes))
        minutes = _pm(*mean_se([s / 60 for s in r.human_s])) if r.human_s else "-"
        lines.append(f"  {LABELS.get(r.condition, r.condition):<9} {r.episodes:>3}  "
                     f"{_pm(r.completion_mean, r.completion_se):>16} {_pm(*(ref_c or (None, None))):>16}   "
                     f"{_pm(r.samples_mean, r.samples_se, '.1f'):>17} {_pm(*(ref_s or (None, None)), '.1f'):>17}"
                     f"  {minutes:>12}")
    return lines


def human_rows(rows: list[ProtocolRow]) -> list[dict]:
    """Each condition's curves for ``bench.human_time.table``: per participant, (human minutes,
    completion) of the final model after each episode count N (a session per N, from scratch)."""
    out = []
    for c in dict.fromkeys(r.condition for r in rows):
        mine = sorted((r for r in rows if r.condition == c and r.human_s), key=lambda r: r.episodes)
        if not mine:
            continue
        n = len(mine[0].human_s)
        curves = [[(r.human_s[p] / 60, r.completion[p] / 100) for r in mine] for p in range(n)]
        out.append({"method": f"{LABELS.get(c, c)} (BC, protocol)", "curves": curves,
                    "spent": [mine[-1].human_s[p] / 60 for p in range(n)],
                    "final": [mine[-1].completion[p] / 100 for p in range(n)]})
    return out


def _summary(rows: list[ProtocolRow]) -> list[str]:
    per_n = compare(rows)
    if not per_n:
        return ["  (CoL vs Demo needs both conditions)"]
    lines = [f"  CoL vs Demo  {'completion gain, points':>24} {'fewer samples %':>16} {'completion/sample':>18}"]
    for n, v in per_n.items():
        lines.append(f"  N = {n:<8} {v['gain']:>24.2f} {v['fewer']:>16.2f} {v['ratio']:>17.2f}x")
    mean = {k: mean_se([v[k] for v in per_n.values()]) for k in ("gain", "fewer", "ratio")}
    lines.append(f"  mean over N  {_pm(*mean['gain']):>24} {_pm(*mean['fewer']):>16} {_pm(*mean['ratio']):>17}x")
    if 20 in per_n:
        lines.append(f"  seed, N = 20 {_pm(*SEED_AT_20['gain']):>24} {_pm(*SEED_AT_20['fewer']):>16} "
                     f"{_pm(*SEED_AT_20['ratio']):>17}x")
    lines.append(f"  seed, mean   {_pm(*SEED_MEAN['gain']):>24} {_pm(*SEED_MEAN['fewer']):>16} "
                 f"{_pm(*SEED_MEAN['ratio']):>17}x")
    return lines


def report(rows: list[ProtocolRow], command: str, seconds: float | None = None, history: int | None = None) -> str:
    """The table as text (the caller prints it): ours beside the seed's, then CoL vs Demo."""
    n = len(rows[0].completion) if rows else 0
    timing = "" if seconds is None else f", {seconds:.0f} s"
    k = "" if history is None else f", history k={history}"
    lines = [f"{command}  ({n} simulated participants{k}{timing}; mean ± s.e. across participants)"]
    lines += _table(rows)
    if any(r.condition == "demo" and r.episodes == 20 for r in rows):
        lines.append("  (the seed's Demo 20 samples are implied by CoL's \"37.79% fewer\")")
    lines += [""] + _summary(rows)
    if any(r.human_s for r in rows):
        counts = "/".join(str(n) for n in sorted({r.episodes for r in rows}))
        lines += ["", human_time.table(human_rows(rows), f"  human minutes (flown + watched) to task completion, "
                                                          f"over N = {counts} episodes; spent and final at the largest N")]
    per = [f"  {LABELS.get(r.condition, r.condition):<4} {r.episodes:>3}: completion "
           f"{', '.join(f'{c:.0f}' for c in r.completion)}; samples {', '.join(str(int(x)) for x in r.samples)}"
           for r in _by_episodes(rows)]
    return "\n".join(lines + ["", "  per participant:"] + per)
