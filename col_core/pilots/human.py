"""The simulated human: a pilot seen through a person's delay, unsteady hands and judgement.

It stands in for the seed's participants (SPEC §2) in tests and in reproductions of the human
studies. A person cannot react in 0 ms or fly perfectly, so this wrapper adds to any ``Pilot``:

- **reaction delay**: it decides from the observation ``reaction_delay`` seconds old (visuomotor
  delay of about 0.2-0.3 s, plus the seed's video latency);
- **unsteady hands**: slowly wandering stick error (an AR(1) process with correlation time
  ``noise_tau``) plus tremor (white noise), clipped to the stick range;
- **take-over rule** (intervention sessions): grabs the stick when a ``TakeoverRule`` says the
  agent heads for failure, flies a correction, and hands back only after the rule has said
  "recovered" for ``handback_hold`` seconds (hysteresis: a person does not flicker the trigger);
- **answering requests** (requested-intervention sessions): when the agent asks for help
  (``request``), the person takes over ``reaction_delay`` later and hands back by the same rule;
  with ``watches`` off they take over only when asked.

Like the pilots, it is a function of what a person sees (observations, and time counted in
control steps), so it can fly through the web app's input channel too.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from col_core.envs.quadrotor.landing import CONTROL_HZ
from col_core.pilots.base import Pilot, TakeoverRule


@dataclass(frozen=True)
class HumanConfig:
    """How far from ideal the simulated person is."""

    control_hz: float = CONTROL_HZ
    """Rate at which the person is asked for an action (the task's control rate), Hz."""
    reaction_delay: float = 0.3
    """Age of the observation the person acts on, s (rounded to whole control steps)."""
    noise_std: float = 0.08
    """Stationary standard deviation of the slow stick error, stick units."""
    noise_tau: float = 0.6
    """Correlation time of the slow stick error, s."""
    tremor_std: float = 0.03
    """Standard deviation of the white tremor, stick units."""
    handback_hold: float = 1.0
    """How long the situation must look recovered before handing back, s."""
    watches: bool = True
    """Whether the person takes over unasked when the take-over rule sees danger (False: only
    when the agent requests help)."""

    def __post_init__(self) -> None:
        if self.control_hz <= 0 or self.noise_tau <= 0:
            raise ValueError("control_hz and noise_tau must be > 0")
        if min(self.reaction_delay, self.noise_std, self.tremor_std, self.handback_hold) < 0:
            raise ValueError("delays and noise levels must be >= 0")

    @property
    def delay_steps(self) -> int:
        return int(round(self.reaction_delay * self.control_hz))

    @property
    def hold_steps(self) -> int:
        return max(1, int(round(self.handback_hold * self.control_hz)))


class SimulatedHuman:
    """A ``Pilot`` flown by a simulated person.

    Use ``act(obs)`` when the person flies the whole episode (demonstration) and
    ``supervise(obs, agent_action)`` when the agent flies and the person may take over
    (intervention). Call one of them once per control step, with the newest observation.
    """

    def __init__(
        self,
        pilot: Pilot,
        action_dim: int,
        config: HumanConfig | None = None,
        takeover: TakeoverRule | None = None,
        seed: int | None = None,
    ):
        self.pilot = pilot
        self.action_dim = int(action_dim)
        self.config = config or HumanConfig()
        self.takeover = takeover
        dt = 1.0 / self.config.control_hz
        self._rho = math.exp(-dt / self.config.noise_tau)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """New episode (and, with ``seed``, a new random stream)."""
        if seed is not None or not hasattr(self, "rng"):
            self.rng = np.random.default_rng(seed)
        self.pilot.reset(seed)
        if self.takeover is not None:
            self.takeover.reset()
        self._seen: deque = deque(maxlen=self.config.delay_steps + 1)
        self._wander = np.zeros(self.action_dim)
        self._last_executed = np.zeros(self.action_dim, dtype=np.float32)
        self.step = 0
        self.in_control = False
        self._recovered_for = 0
        self.takeovers = 0
        self.requested_takeovers = 0
        """Take-overs that answered a request (a subset of ``takeovers``)."""
        self._answer_in: int | None = None
        """Steps until the person answers a pending request (None: no request pending)."""

    # ------------------------------------------------------------------ API
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Demonstration: the person flies this step. Returns the executed action."""
        delayed_obs, delayed_prev = self._perceive(obs)
        action = self._hands(self.pilot.act(delayed_obs, delayed_prev))
        self.in_control = True
        self._executed(action)
        return action

    def supervise(self, obs: np.ndarray, agent_action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Intervention: the agent proposes ``agent_action``; the person may override it.

        Returns ``(executed_action, human_in_control)``.
        """
        if self.takeover is None:
            raise RuntimeError("supervise() needs a TakeoverRule")
        delayed_obs, delayed_prev = self._perceive(obs)
        seen_step = self.step - len(self._seen)  # the control step of the observation reacted to
        self._judge(delayed_obs, seen_step)
        # The pilot keeps watching (its drift estimate follows what was executed) either way.
        human_action = self.pilot.act(delayed_obs, delayed_prev)
        if self.in_control:
            action = self._hands(human_action)
        else:
            action = np.clip(np.asarray(agent_action, dtype=np.float32).reshape(-1), -1.0, 1.0)
        self._executed(action)
        return action, self.in_control

    def request(self) -> bool:
        """The agent asks for help: the person takes over ``reaction_delay`` from now (at the
        ``supervise`` call that many steps later). False (ignored) while in control or while
        an earlier request is pending."""
        if self.in_control or self._answer_in is not None:
            return False
        self._answer_in = self.config.delay_steps
        return True

    # ------------------------------------------------------------------ internals
    def _perceive(self, obs):
        """Record what is on screen now; return what the person is reacting to."""
        self._seen.append((np.asarray(obs, dtype=np.float32).copy(), self._last_executed.copy()))
        self.step += 1
        return self._seen[0]

    def _judge(self, seen_obs, seen_step: int) -> None:
        if not self.in_control:
            answered = self._answer_in is not None and self._answer_in <= 0
            if self._answer_in is not None:
                self._answer_in -= 1
            if answered or (self.config.watches and self.takeover.in_danger(seen_obs, seen_step)):
                self.in_control = True
                self.takeovers += 1
                self.requested_takeovers += int(answered)
                self._answer_in = None
                self._recovered_for = 0
            return
        if self.takeover.recovered(seen_obs, seen_step):
            self._recovered_for += 1
            if self._recovered_for >= self.config.hold_steps:
                self.in_control = False
                self._recovered_for = 0
        else:
            self._recovered_for = 0

    def _hands(self, action: np.ndarray) -> np.ndarray:
        c = self.config
        eps = self.rng.standard_normal((2, self.action_dim))
        self._wander = self._rho * self._wander + math.sqrt(1.0 - self._rho**2) * c.noise_std * eps[0]
        noisy = np.asarray(action, dtype=np.float64) + self._wander + c.tremor_std * eps[1]
        return np.clip(noisy, -1.0, 1.0).astype(np.float32)

    def _executed(self, action: np.ndarray) -> None:
        self._last_executed = np.asarray(action, dtype=np.float32).copy()
