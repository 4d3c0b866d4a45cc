"""Who flies one control step, the human or the agent, and which action is applied (SPEC §1).

- Demonstration: the human, whenever their input is fresh (dead-man, ``control.py``), trigger or
  not; with no fresh input the agent holds the drone (recorded as agent steps, never as human
  samples). A demonstration starts only once the person acts (``acts``: a stick beyond
  ``DEAD_ZONE`` or the trigger); until then the loop does not step it, so an idle page with
  neutral sticks records nothing.
- Intervention, Requested intervention, Autonomous, Evaluation and RL: the agent, unless the human holds the take-over
  trigger with fresh input; releasing hands back. Input sampled before the episode began never
  takes it over: a trigger held through a reset or a switch of modality does not carry over
  into the next episode, whose first state the person has not seen yet.

A step the agent flies only because the person's input went stale while they held control (the
dead-man after a page stall or a dropped connection, in this episode) is ``stalled``: the safety
is kept, but the step is flagged in the store and the person's return is not a new intervention.

A pure function of what the loop reads at the step, so each modality's rule is a table
(``tests/unit/test_arbitration.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.control import InputSample
from col_core.vocab import Controller, Modality


DEAD_ZONE = 0.05
"""A stick axis within this of centre is at rest (gamepads drift by a few hundredths)."""


def acts(sample: InputSample | None) -> bool:
    """Whether a sample shows a person acting: the take-over trigger, or a stick beyond ``DEAD_ZONE``."""
    return sample is not None and (bool(sample.takeover) or float(np.max(np.abs(sample.axes))) > DEAD_ZONE)


@dataclass(frozen=True)
class Decision:
    controller: str
    """``Controller.HUMAN.value`` or ``Controller.AGENT.value`` (the stored word)."""
    action: np.ndarray
    """The action applied: the human's axes (float32) or the agent's proposal itself."""
    fresh: bool
    """Whether the human's input counts at this step (fresh, and from this episode outside
    Demonstration): what the HUD shows."""
    stalled: bool = False
    """The agent flies only because the person's held input went stale in this episode."""

    @property
    def human(self) -> bool:
        return self.controller == Controller.HUMAN.value


def arbitrate(mode: Modality, sample: InputSample | None, fresh: bool, episode_since: float,
              proposal: np.ndarray) -> Decision:
    """The step's controller and action, given the modality, the newest human ``sample`` and
    whether it is ``fresh`` (``ControlState.current``), when the episode began on the control
    clock (``episode_since``) and the agent's ``proposal``."""
    demonstration = mode is Modality.DEMONSTRATION
    if fresh and sample.sampled < episode_since and not demonstration:
        fresh = False  # a take-over read before this episode began: the person has not seen it yet
    if fresh and (demonstration or sample.takeover):
        return Decision(Controller.HUMAN.value, np.asarray(sample.axes, dtype=np.float32), fresh)
    held = sample is not None and sample.sampled >= episode_since and (demonstration or bool(sample.takeover))
    return Decision(Controller.AGENT.value, proposal, fresh, stalled=held and not fresh)
