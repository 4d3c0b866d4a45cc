"""What every scripted pilot and take-over rule looks like.

Pilots are functions of what a person sees: the observation, and time (the step count, which
they keep themselves). They never read the simulator's hidden state, so the same pilot can fly
through the web app's input channel exactly as a browser does.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Pilot(Protocol):
    """A demonstrator: observation in, stick axes in [-1, 1] out."""

    def reset(self, seed: int | None = None) -> None:
        """Forget everything about the previous episode."""

    def act(self, obs: np.ndarray, prev_action: np.ndarray | None = None) -> np.ndarray:
        """The action for ``obs``.

        ``prev_action`` is the action that was executed just before ``obs`` was observed (by
        this pilot or by someone else, e.g. the agent during an intervention session); ``None``
        means "what I commanded last". Pilots that estimate disturbances from the difference
        between command and response need it.
        """


@runtime_checkable
class TakeoverRule(Protocol):
    """When a person watching the agent would grab the stick, and when they would let go."""

    def reset(self) -> None:
        """Start of an episode."""

    def in_danger(self, obs: np.ndarray, step: int) -> bool:
        """True when the agent is heading for failure (the person takes over)."""

    def recovered(self, obs: np.ndarray, step: int) -> bool:
        """True when the situation is safe again (the person may hand back)."""
