"""The live advantage switching function (SPEC §1 (c)), fed by the worker's estimate."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from col_core.cycle import PROGRESSION, BudgetSwitching, Modality

if TYPE_CHECKING:
    from app.store.rows import MetricRow


@dataclass(frozen=True)
class LiveAdvantageSwitching:
    """SPEC §1 (c) live: leave demonstrations, then interventions, once the critic values the
    agent's actions above the human's on recent human states (``col_core.cycle.AdvantageSwitching``'s
    rule), with the estimate computed by the worker (``--advantage``: it trains a critic beside
    BC from the first demonstration and publishes ``human_advantage`` = mean A_H over the last
    500 human states after each pass of the BC rule). Evaluation moves on to RL after
    ``evaluation_episodes`` (A_H needs the human's own actions, which evaluations do not have).
    An estimate older than the episode that just ended is not used.
    """

    read: Callable[[], MetricRow | None]
    """The newest ``human_advantage`` metric row (``Store.latest_metric``), or None."""
    margin: float = 0.0
    evaluation_episodes: int = 10
    kind: str = "advantage"

    def _estimate(self) -> MetricRow | None:
        row = self.read()
        return row if row is not None and math.isfinite(row.value) else None

    def next_modality(self, current: Modality, history) -> Modality:
        if current is Modality.EVALUATION:
            return BudgetSwitching(0, 0, self.evaluation_episodes).next_modality(current, history)
        if current not in (Modality.DEMONSTRATION, Modality.INTERVENTION):
            return current
        row = self._estimate()
        if row is None or not row.value < -self.margin:
            return current
        return PROGRESSION[PROGRESSION.index(current) + 1]

    def reason(self, current: Modality, history) -> str:
        if current is Modality.EVALUATION:
            return f"advantage: budget of {self.evaluation_episodes} evaluation episodes"
        row = self._estimate()
        value = "none" if row is None else f"{row.value:.3f}"
        return f"advantage: mean A_H = {value} < -{self.margin:g} (critic prefers the agent)"

