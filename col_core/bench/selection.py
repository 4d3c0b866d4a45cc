"""``col bench selection``: how often version selection keeps the worse version.

Simulated episode scores (``selection.landing_scores``: a landing scores ~0.93, a miss or
take-over ~0.15) for pairs of success rates; each rule judges a candidate against a champion
whose record is one block, in both orders. Prints the rate of keeping the worse version, of
rejecting the better one, and the episodes flown per decision, with the command.
"""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass, field
from typing import Annotated

from col_core.cli import Opt, flat, parse
from col_core.learn.selection import SequentialTest, error_rates, landing_scores

PAIRS = ((0.26, 0.99), (0.5, 0.9), (0.7, 0.9), (0.8, 0.9), (0.45, 0.55))


def rules(sequential: SequentialTest) -> dict[str, SequentialTest]:
    return {"one block of 5 (before)": SequentialTest(block=5, max_episodes=5, z=0.0),
            f"sequential, blocks of {sequential.block} up to {sequential.max_episodes}": sequential}


@dataclass(frozen=True)
class SelectionBench:
    """How often each rule keeps the worse version, over simulated trials."""

    sequential: Annotated[SequentialTest, flat] = field(default_factory=SequentialTest)
    """The sequential rule judged against one block of 5 (the live worker's ``SequentialTest``)."""
    trials: int = 2000
    """Simulated decisions per pair of success rates and order."""
    seed: int = 0
    """Seed of the simulated episode scores."""

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError("--trials must be >= 1")


def options(argv: list[str] | None = None) -> SelectionBench:
    """``col bench selection``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(SelectionBench, argv, prog="col bench selection", description=__doc__.splitlines()[0],
                 shown={SequentialTest: {"max_episodes": Opt()}})


def main(argv: list[str] | None = None) -> int:
    a = options(argv)
    print(f"$ col bench selection {shlex.join(sys.argv[3:] if argv is None else argv)}")
    print(f"  {'rule':<34} {'worse vs better':>16} {'keeps worse':>12} {'episodes':>9} {'rejects better':>15} {'episodes':>9}")
    for name, test in rules(a.sequential).items():
        for w, b in PAIRS:
            r = error_rates(test, landing_scores(w), landing_scores(b), trials=a.trials, seed=a.seed)
            print(f"  {name:<34} {w:>7.2f} vs {b:.2f} {r['keeps_worse']:>12.3f} {r['episodes_keeps_worse']:>9.1f} "
                  f"{r['rejects_better']:>15.3f} {r['episodes_rejects_better']:>9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
