"""Requested interventions in the live loop: when the agent asks the person to take over."""

from __future__ import annotations

from collections.abc import Callable

from col_core.cycle import Modality
from col_core.learn.uncertainty import RequestRule
from col_core.vocab import Controller

REQUEST_SHOW_S = 3.0
"""How long the HUD asks the person to take over after a request (unless they take over sooner)."""


class HelpRequests:
    """The agent's requests for help (requested-intervention mode): the ``RequestRule`` on its
    uncertainty (its recent values and the trainer's target rate), the standing request of the
    open episode and that episode's count."""

    def __init__(self, rate: float):
        self.rule = RequestRule(rate)
        self.uncertainty: float | None = None
        """The agent's uncertainty at the last step it flew in requested-intervention mode."""
        self.asked_at: int | None = None
        """The episode step of the standing request (None: none, or the person answered it)."""
        self.episode_requests = 0

    @property
    def rate(self) -> float:
        """The target share of agent steps with a request (the trainer changes it live)."""
        return self.rule.rate

    @rate.setter
    def rate(self, value: float) -> None:
        self.rule.rate = value

    def new_policy(self) -> None:
        """A new policy (a new run): its own uncertainties, the same target rate."""
        self.rule = RequestRule(self.rule.rate)

    def new_episode(self) -> None:
        self.asked_at, self.episode_requests = None, 0

    def ask(self, mode: Modality, controller: str, stalled: bool, step: int,
            uncertainty: Callable[[], float]) -> bool:
        """Whether the agent asks for help at episode step ``step`` (its ``uncertainty()`` at the
        state about to be acted on tops the rule's threshold); the person flying answers a
        standing request."""
        if mode is not Modality.REQUESTED_INTERVENTION:
            return False
        if controller == Controller.HUMAN.value:
            self.asked_at = None
            return False
        if stalled:
            return False
        self.uncertainty = uncertainty()
        if not self.rule.update(self.uncertainty):
            return False
        self.asked_at = step
        self.episode_requests += 1
        return True

    def shown(self, step: int, control_hz: float) -> bool:
        """Whether the HUD asks the person to take over at episode step ``step`` (a request of the
        last ``REQUEST_SHOW_S``)."""
        return self.asked_at is not None and step - self.asked_at < REQUEST_SHOW_S * control_hz
