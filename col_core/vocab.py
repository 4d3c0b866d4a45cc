"""The product's words, each defined once: the learning core, the store, the server, its request
models and the page (``/api/config``) all take them from here.

Each is an ``Enum`` whose values are the strings stored in the database, sent over the wire and
written in exports; ``values(E)`` gives them as a tuple (for ``choices=``, ``Literal[...]`` and
checks of untrusted input).
"""

from __future__ import annotations

from enum import Enum


class Modality(Enum):
    """How the person interacts in one episode (the CoL's four modalities, SPEC §1)."""

    DEMONSTRATION = "demonstration"
    INTERVENTION = "intervention"
    AUTONOMOUS = "autonomous"
    """The agent flies alone; a take-over is still possible and recorded as an intervention."""
    EVALUATION = "evaluation"
    RL = "rl"
    REQUESTED_INTERVENTION = "requested-intervention"
    """The agent flies and asks the person to take over when it is unsure
    (``col_core.learn.uncertainty``); the person may still take over unasked. Take-overs are
    learnt from as in Intervention."""


class Controller(Enum):
    """Who flew a step."""

    HUMAN = "human"
    AGENT = "agent"


class Label(Enum):
    """An evaluator's judgement of the agent (a live press or a replay range)."""

    GOOD = "good"
    BAD = "bad"

    @property
    def sign(self) -> float:
        """+1 for good, -1 for bad: the label's target for the human reward model R_H."""
        return 1.0 if self is Label.GOOD else -1.0


class LabelSource(Enum):
    """Where a stored label came from."""

    LIVE = "live"
    REPLAY = "replay"
    SIMULATED = "simulated"


class Outcome(Enum):
    """How a stored episode ended."""

    LANDED = "landed"
    MISSED = "missed"
    TIMEOUT = "timeout"
    INTERRUPTED = "interrupted"
    """The server stopped (or crashed) mid-episode; found open at the next start."""
    ABORTED = "aborted"
    """Reset by the trainer before it ended."""


class Switching(Enum):
    """The switching functions that move a run along the cycle (``col_core.cycle.switching``)."""

    MANUAL = "manual"
    BUDGET = "budget"
    PERFORMANCE = "performance"
    ADVANTAGE = "advantage"


class Preference(Enum):
    """A labeler's answer to "A or B?" between two clips (``/api/preferences``)."""

    A = "a"
    B = "b"
    SAME = "same"
    """Equally good (the Bradley-Terry target 0.5)."""
    SKIP = "skip"
    """Cannot tell (stored, never learnt from)."""


class RewardSource(Enum):
    """What the actor-critic's human reward model R_H learns from."""

    GOOD_BAD = "good-bad"
    """Good / bad labels, demonstrations and overridden proposals (``RewardModel``)."""
    PREFERENCES = "preferences"
    """A-or-B answers between clips (the Bradley-Terry ``PreferenceRewardModel``)."""


#: Modalities flown by the CoL actor-critic (the cycle's last two stages).
ACTOR_CRITIC_MODALITIES = (Modality.EVALUATION, Modality.RL)


def values(enum: type[Enum]) -> tuple[str, ...]:
    """The string values of an enum, in its order."""
    return tuple(m.value for m in enum)


def vocabularies() -> dict[str, list[str]]:
    """Every vocabulary by name, as the page reads it from ``/api/config``."""
    return {"modes": list(values(Modality)), "controllers": list(values(Controller)), "labels": list(values(Label)),
            "label_sources": list(values(LabelSource)), "outcomes": list(values(Outcome)),
            "switching": list(values(Switching)), "preferences": list(values(Preference)),
            "reward_sources": list(values(RewardSource))}
