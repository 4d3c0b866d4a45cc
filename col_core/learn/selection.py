"""Is a new policy version worse than the kept one? A sequential test on per-episode scores.

The live actor-critic keeps a version only if it flies at least as well as the kept one
(``app/actor_critic.py``, ``VersionSelection``). Judging on one block of 5 episodes erred where
it mattered: a 26 % policy was kept over a 99 % one (two 5-episode blocks of the same weights
scored 0.860 and 0.634). ``SequentialTest`` looks after every block and decides only when the
difference of the means is clear against its standard error, flying more blocks when it is
small, up to ``max_episodes``:

- ``d = mean(candidate) - mean(champion) + tolerance``, ``se = sqrt(s_c^2 / n_c + s_h^2 / n_h)``
  with each sample s.d. floored at ``min_sd`` (five equal scores are not certainty);
- ``d - z se > 0``: kept (clearly not worse); ``d + z se < 0``: rejected (clearly worse);
- otherwise another block; after ``max_episodes`` the sign of ``d`` decides (the versions
  are then equal within what that many episodes can tell).

``z`` = 1.645 is a one-sided 5 % level at each look. ``error_rates`` measures on simulated
scores how often the test keeps the worse version and how many episodes it flies
(``col bench selection``); the old rule is ``SequentialTest(block=5, max_episodes=5)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

KEPT, REJECTED = "kept", "rejected"


@dataclass(frozen=True)
class SequentialTest:
    block: int = 5
    """Episodes between two looks (and the fewest a version flies)."""
    max_episodes: int = 20
    """Episodes after which the sign of the difference decides."""
    z: float = 1.645
    """Standard errors the difference must clear at a look."""
    tolerance: float = 0.0
    """A candidate this much below the champion's mean counts as not worse."""
    min_sd: float = 0.1
    """Floor of each sample's per-episode s.d. (scores lie in [0, 1])."""

    def __post_init__(self) -> None:
        if self.block < 1 or self.max_episodes < self.block:
            raise ValueError("block >= 1 and max_episodes >= block required")
        if not (math.isfinite(self.z) and self.z >= 0 and math.isfinite(self.tolerance) and self.tolerance >= 0
                and math.isfinite(self.min_sd) and self.min_sd >= 0):
            raise ValueError("z, tolerance and min_sd must be finite and >= 0")

    def decide(self, candidate: Sequence[float], champion: Sequence[float]) -> str | None:
        """``"kept"``, ``"rejected"`` or None (fly another episode) after the candidate's scores."""
        n = len(candidate)
        if n < self.block or (n % self.block and n < self.max_episodes):
            return None
        if not len(champion):
            return KEPT
        d, se = self.difference(candidate, champion)
        if n >= self.max_episodes:
            return KEPT if d >= 0 else REJECTED
        if d - self.z * se > 0:
            return KEPT
        if d + self.z * se < 0:
            return REJECTED
        return None

    def difference(self, candidate: Sequence[float], champion: Sequence[float]) -> tuple[float, float]:
        """``(d, se)``: the candidate's mean minus the champion's (plus the tolerance), and its
        standard error."""
        c, h = np.asarray(candidate, np.float64), np.asarray(champion, np.float64)
        var = [max(x.var(ddof=1) if len(x) > 1 else 0.0, self.min_sd ** 2) / len(x) for x in (c, h)]
        return float(c.mean() - h.mean() + self.tolerance), math.sqrt(sum(var))


def error_rates(test: SequentialTest, worse: Callable[[np.random.Generator], float],
                better: Callable[[np.random.Generator], float], champion_episodes: int = 5,
                trials: int = 2000, seed: int = 0) -> dict[str, float]:
    """How ``test`` judges a candidate against a champion whose record is ``champion_episodes``
    scores, on simulated episode scores: both orders, ``trials`` times each.

    Returns the rate of keeping the worse version when it is the candidate, the rate of
    rejecting the better one when it is the candidate, and the mean episodes flown per decision.
    """
    rng = np.random.default_rng(seed)
    out = {}
    for name, cand, champ in (("keeps_worse", worse, better), ("rejects_better", better, worse)):
        wrong, flown = 0, 0
        for _ in range(trials):
            record = [champ(rng) for _ in range(champion_episodes)]
            scores: list[float] = []
            decision = None
            while decision is None:
                scores.append(cand(rng))
                decision = test.decide(scores, record)
            flown += len(scores)
            wrong += (decision == KEPT) if name == "keeps_worse" else (decision == REJECTED)
        out[name] = wrong / trials
        out[f"episodes_{name}"] = flown / trials
    return out


def landing_scores(success_rate: float, hit: float = 0.93, miss: float = 0.15, spread: float = 0.05
                   ) -> Callable[[np.random.Generator], float]:
    """A simulated version's episode score: a landing scores about ``hit`` (the return
    1/(1 + r^2) at touchdown), a miss or take-over about ``miss``, each with some spread."""
    def draw(rng: np.random.Generator) -> float:
        centre = hit if rng.random() < success_rate else miss
        return float(np.clip(centre + spread * rng.standard_normal(), 0.0, 1.0))
    return draw
