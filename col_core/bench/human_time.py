"""Human minutes to 50 / 80 / 90 % success, the columns every ``col bench`` table with human data
reports (``col_core.learn.human_time``'s rules; docs/learning.md, "Human time").

A method's result is one curve per seed or participant, of (human minutes, success in [0, 1]);
each curve's minutes to a threshold is ``human_time.minutes_to`` (the fewest minutes at which the
measured success reached it). A cell is the mean +- s.e. over the curves that reached it, with how
many did: "4.2 +- 0.3 (3/4)"; "not reached (0/4)" when none did. Where a seed never reaches the
threshold its minutes are unknown (more than it spent), so the mean of the others is a lower bound.
"""

from __future__ import annotations

from collections.abc import Sequence

from col_core.bench.runner import mean_se
from col_core.learn.human_time import THRESHOLDS, minutes_to

Curve = Sequence[tuple[float, float]]


def reached(curves: Sequence[Curve], threshold: float) -> list[float]:
    """Minutes to ``threshold`` of each curve that reached it."""
    return [m for m in (minutes_to(c, threshold) for c in curves) if m is not None]


def cell(curves: Sequence[Curve], threshold: float) -> str:
    """"mean +- s.e. (k/n)" over the curves that reached ``threshold``, or "not reached (0/n)"."""
    got = reached(curves, threshold)
    if not got:
        return f"not reached (0/{len(curves)})"
    mean, se = mean_se(got)
    return f"{mean:.1f} +- {se:.1f} ({len(got)}/{len(curves)})"


def _ms(values: Sequence[float], scale: float = 1.0, digits: int = 1) -> str:
    if not len(values):
        return "-"
    mean, se = mean_se([scale * v for v in values])
    return f"{mean:.{digits}f} +- {se:.{digits}f}"


def table(rows: Sequence[dict], title: str, command: str | None = None, thresholds=THRESHOLDS) -> str:
    """One line per method: curves, human minutes spent in all, final success, minutes to each threshold.

    Each row: ``{"method": str, "curves": [curve per seed], "spent": [minutes per seed],
    "final": [success in [0, 1] per seed]}``.
    """
    heads = [f"to {round(100 * t)} %" for t in thresholds]
    lines = [title] + ([f"  command: {command}"] if command else [])
    lines.append(f"  {'method':<22} {'n':>2} {'human min spent':>16} {'final success %':>16}  "
                 + "  ".join(f"{h:>20}" for h in heads))
    for r in rows:
        lines.append(f"  {r['method']:<22} {len(r['curves']):>2} {_ms(r['spent']):>16} {_ms(r['final'], 100):>16}  "
                     + "  ".join(f"{cell(r['curves'], t):>20}" for t in thresholds))
    lines.append("  (minutes to a success level: mean +- s.e. over the seeds / participants that reached it, "
                 "with how many did)")
    return "\n".join(lines)
