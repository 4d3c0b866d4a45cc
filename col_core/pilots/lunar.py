"""The lunar lander's demonstrator and take-over rule (SPEC §5).

The seed lets "any other pre-trained policy" demonstrate; gymnasium ships a heuristic lander
controller, so ``LunarHeuristicPilot`` calls it rather than re-implementing it.
``LunarTakeoverRule`` is when a person watching the agent would grab the stick.

Observation (gymnasium's ``LunarLander``): ``x, y`` position (0, 0 = the pad's centre at
touchdown height; the pad spans ``|x| <= 0.2``; the env ends the episode at ``|x| >= 1``),
``vx, vy`` velocity, ``angle`` (rad), ``angular rate`` (``20 * omega / FPS``), two leg-contact
flags. Positions and velocities are each scaled by the viewport, so one step of 1/50 s moves
``x`` by ``0.01 * vx`` and ``y`` by ``0.0225 * vy``, and turns ``angle`` by
``angular_rate / 20``; the constants below come from that scaling.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from gymnasium.envs.box2d import lunar_lander

# One env step in observation units (see the module docstring), from gymnasium's constants.
_HALF_W = lunar_lander.VIEWPORT_W / lunar_lander.SCALE / 2
_HALF_H = lunar_lander.VIEWPORT_H / lunar_lander.SCALE / 2
_X_PER_STEP = 1.0 / _HALF_W**2  # dx per step per unit of obs vx
_Y_PER_STEP = 1.0 / _HALF_H**2  # dy per step per unit of obs vy
_ANGLE_PER_STEP = 1.0 / 20.0  # d(angle) per step per unit of obs angular rate

# ``heuristic(env, s)`` only reads ``env.unwrapped.continuous``; this stands in for the env so
# the pilot sees nothing but the observation (base.py: pilots never read simulator state).
_CONTINUOUS_ENV = SimpleNamespace(unwrapped=SimpleNamespace(continuous=True))


class LunarHeuristicPilot:
    """gymnasium's heuristic lander controller as a ``Pilot``.

    Stateless: the controller is a function of the observation alone, so ``prev_action`` and
    the reset seed are accepted and ignored.
    """

    def reset(self, seed: int | None = None) -> None:
        """Nothing to forget: the controller has no state."""

    def act(self, obs: np.ndarray, prev_action: np.ndarray | None = None) -> np.ndarray:
        """Main and lateral engine commands in [-1, 1], float32, shape (2,)."""
        action = lunar_lander.heuristic(_CONTINUOUS_ENV, obs)
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)


@dataclass(frozen=True)
class LunarTakeoverConfig:
    """Thresholds of ``LunarTakeoverRule``, in observation units (module docstring).

    The defaults were tuned against gymnasium's heuristic on seeds 0..99 and 30 seeds each of
    five failing agents (no thrust, random, spinning, drifting up, drifting sideways) handing
    over at the first danger: the heuristic's own flights raise danger in 10 of its 99 landings,
    and after taking over it lands 113 of the 150 failing flights. A first guess
    without look-ahead (|angle| > 0.5, |x| > 0.6, or ``y < 0.4`` and ``vy < -0.5``) fires in 49
    of the heuristic's landings and hands over so late that it lands only 28 of the 150.
    """

    max_tilt: float = 0.5
    """Danger when the predicted |angle| exceeds this, rad (the heuristic stays under 0.35)."""
    tilt_lookahead_steps: int = 10
    """Steps (1/50 s each) the angle is extrapolated with the angular rate: a spin is caught
    while the side engines can still stop it."""
    max_offset: float = 0.6
    """Danger when the predicted |x| exceeds this (the pad ends at 0.2, the world at 1.0)."""
    offset_lookahead_steps: int = 50
    """Steps the horizontal position is extrapolated with the horizontal velocity."""
    brake_decel: float = 0.021
    """Upward change of obs ``vy`` per step with the main engine full and the lander upright
    (measured in ``LunarLanderContinuous-v3``); sets the braking distance."""
    brake_safety: float = 1.5
    """Danger when ``brake_safety`` times the height needed to slow to ``touchdown_speed``
    exceeds the height ``y`` left: a pilot does not brake at full thrust from the first step."""
    touchdown_speed: float = 0.5
    """Descent speed |vy| the legs absorb at touchdown (the heuristic lands at up to 0.65)."""
    recover_tilt: float = 0.25
    """Recovered when the predicted |angle| is under this, rad (< ``max_tilt``: hysteresis)."""
    recover_offset: float = 0.3
    """Recovered when the predicted |x| is under this (< ``max_offset``): near the pad."""
    recover_speed: float = 0.3
    """Recovered when |vx| and |vy| are both under this (< ``touchdown_speed``)."""

    def __post_init__(self) -> None:
        if min(self.tilt_lookahead_steps, self.offset_lookahead_steps) < 0:
            raise ValueError("look-ahead steps must be >= 0")
        if self.brake_decel <= 0 or self.brake_safety <= 0:
            raise ValueError("brake_decel and brake_safety must be > 0")
        # Recovered must be strictly inside "not in danger", or the rule would hand back into
        # a state that triggers a take-over at the next step.
        if not 0 < self.recover_tilt < self.max_tilt:
            raise ValueError("0 < recover_tilt < max_tilt required")
        if not 0 < self.recover_offset < self.max_offset:
            raise ValueError("0 < recover_offset < max_offset required")
        if not 0 < self.recover_speed < self.touchdown_speed:
            raise ValueError("0 < recover_speed < touchdown_speed required")


class LunarTakeoverRule:
    """A ``TakeoverRule`` for the lander: danger is a crash, a spin or a drift off the world.

    Memoryless (``step`` is unused): the hysteresis lies in the gap between the danger and the
    recovered thresholds, and the caller keeps who holds the stick.
    """

    def __init__(self, config: LunarTakeoverConfig | None = None) -> None:
        """Uses ``config``, or the defaults."""
        self.config = config or LunarTakeoverConfig()

    def reset(self) -> None:
        """Nothing to reset: the rule has no state."""

    def in_danger(self, obs: np.ndarray, step: int) -> bool:
        """Predicted tilt or offset too large, or descending too fast to stop before the pad."""
        c = self.config
        brake = self._brake_height(float(obs[3]))
        return (
            abs(self._tilt(obs)) > c.max_tilt
            or abs(self._offset(obs)) > c.max_offset
            or (brake > 0.0 and c.brake_safety * brake > float(obs[1]))
        )

    def recovered(self, obs: np.ndarray, step: int) -> bool:
        """Upright, slow and near the pad, by margins inside the danger thresholds."""
        c = self.config
        vx, vy = float(obs[2]), float(obs[3])
        return (
            abs(self._tilt(obs)) < c.recover_tilt
            and abs(self._offset(obs)) < c.recover_offset
            and max(abs(vx), abs(vy)) < c.recover_speed
        )

    def _brake_height(self, vy: float) -> float:
        # Height to slow from vy to touchdown speed at constant deceleration a: (vy^2 - v^2)/(2a)
        # in steps times obs speed, each such unit _Y_PER_STEP high. 0 when already slow enough
        # (a lander at rest, y slightly below 0 on compressed legs, is not in danger).
        v_td = self.config.touchdown_speed
        if vy >= -v_td:
            return 0.0
        return _Y_PER_STEP * (vy * vy - v_td * v_td) / (2.0 * self.config.brake_decel)

    def _tilt(self, obs: np.ndarray) -> float:
        lead = self.config.tilt_lookahead_steps * _ANGLE_PER_STEP
        return float(obs[4]) + lead * float(obs[5])

    def _offset(self, obs: np.ndarray) -> float:
        lead = self.config.offset_lookahead_steps * _X_PER_STEP
        return float(obs[0]) + lead * float(obs[2])
