"""The simulated evaluator: a person who watches the agent land and presses "good" or "bad".

It stands in for the seed's Learning-from-Evaluation supervisor (SPEC §1, modality 3: "human
only judges (good / bad)"), as ``SimulatedHuman`` stands in for the pilot. Like a person it

- **judges motion, not sticks**: from what is on screen (the observation), over the last
  ``judge_window`` seconds: "good" when the drone closes on the pad in a controlled way (the
  horizontal distance shrinking while it comes down, or centred over the pad and descending at
  a sane rate), "bad" when it drifts away, climbs high above the pad, tilts hard, drops too
  fast, heads for a touchdown off the pad, or makes no progress for ``stall_time`` seconds;
  otherwise it does not press;
- **is late**: a press arrives ``U(delay_min, delay_max)`` seconds after the state it judges
  (visuomotor delay plus a moment of judgement), which is why learning from its labels needs
  credit assignment (``col_core.learn.reward.credit_weights``);
- **presses sparingly**: after a press it waits ``press_interval`` seconds before judging again;
- **errs**: each live label is flipped with probability ``flip_prob``;
- **sees the outcome**: at the end of the episode it labels the whole episode from the true
  outcome (good on a landing within the success radius, bad otherwise), flipped with
  probability ``outcome_flip_prob``.

Timing. ``watch(obs)`` is called at every control step ``k = 0, 1, ...`` with the observation
on screen at that step (the one the agent acts on); ``finish(final_obs, info)`` shows the last
observation (step ``n``, the number of steps) and the outcome. A press is stamped with the step
at which it arrives; presses still on their way when the episode ends keep their stamps (>= n),
since a person presses when they press. Everything is a function of the observations and the
evaluator's own seeded random stream, so a run is deterministic given the seed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from col_core.envs.quadrotor.landing import CONTROL_HZ
from col_core.pilots.quadrotor import (
    OBS_VX,
    OBS_VY,
    OBS_VZ,
    OBS_X,
    OBS_Y,
    OBS_Z,
    PAD_TOP,
)

GOOD, BAD, NONE = 1, -1, 0


@dataclass(frozen=True)
class EvaluatorConfig:
    """How the simulated evaluator judges and presses (seconds, metres, m/s, radians)."""

    control_hz: float = CONTROL_HZ
    """Rate at which it is shown the task (the control rate), Hz."""
    delay_min: float = 0.3
    """Shortest time from the judged state to the press, s."""
    delay_max: float = 0.8
    """Longest time from the judged state to the press, s (uniform in between, per press)."""
    judge_window: float = 0.5
    """A judgement is about the motion over the last this many seconds."""
    press_interval: float = 1.0
    """After a press, it waits this long before judging again, s."""
    flip_prob: float = 0.1
    """Probability that a live label is the opposite of the judgement (slips, misjudgements)."""
    outcome_flip_prob: float = 0.0
    """Probability that the end-of-episode label is the opposite of the true outcome."""
    closing_speed: float = 0.15
    """Horizontal approach faster than this counts as progress, m/s."""
    away_speed: float = 0.2
    """Moving away from above the pad faster than this (while off-centre) is bad, m/s."""
    near_radius: float = 0.4
    """Within this horizontal distance the drone counts as centred over the pad, m."""
    descent_min: float = 0.15
    """Centred, descending faster than this counts as progress, m/s."""
    max_descent: float = 1.8
    """Descending faster than this is bad, m/s."""
    max_tilt: float = 0.6
    """Roll or pitch beyond this is bad, rad."""
    predict_below: float = 3.0
    """Below this height above the pad it extrapolates the touchdown point, m..."""
    miss_radius: float = 0.5
    """...and a predicted touchdown further than this from the pad centre is bad, m."""
    stall_time: float = 3.0
    """No progress for this long is bad ("it is just hovering"), s."""
    approach_height: float = 1.5
    """Above this height over the pad, progress also needs the drone to come down..."""
    max_climb: float = 0.3
    """...and climbing faster than this there is bad, m/s."""

    def __post_init__(self) -> None:
        if self.control_hz <= 0 or self.judge_window <= 0 or self.press_interval <= 0 or self.stall_time <= 0:
            raise ValueError("control_hz, judge_window, press_interval and stall_time must be > 0")
        if not 0 <= self.delay_min <= self.delay_max:
            raise ValueError("need 0 <= delay_min <= delay_max")
        if not (0.0 <= self.flip_prob <= 1.0 and 0.0 <= self.outcome_flip_prob <= 1.0):
            raise ValueError("flip probabilities must lie in [0, 1]")

    def steps(self, seconds: float) -> int:
        """``seconds`` in whole control steps (at least 1)."""
        return max(1, round(seconds * self.control_hz))


@dataclass
class EpisodeLabels:
    """What the evaluator said about one episode."""

    live: list[tuple[int, int]] = field(default_factory=list)
    """``(step, label)`` for every press, label +1 (good) or -1 (bad), step = arrival step."""
    episode: int = NONE
    """The whole-episode label from the outcome: +1 or -1 (0 until the episode has ended)."""

    @property
    def good_rate(self) -> float:
        """Share of live presses that were "good" (nan without presses)."""
        if not self.live:
            return float("nan")
        return sum(label == GOOD for _, label in self.live) / len(self.live)


def judge_motion(window: list[np.ndarray], config: EvaluatorConfig) -> int:
    """The judgement of the motion shown by ``window`` (oldest to newest observation).

    Returns GOOD, BAD or NONE (nothing worth a press). Pure: a function of the observations.
    """
    c = config
    o, first = np.asarray(window[-1], dtype=np.float64), np.asarray(window[0], dtype=np.float64)
    span = max(len(window) - 1, 1) / c.control_hz
    height = o[OBS_Z] - PAD_TOP
    dist, dist0 = math.hypot(o[OBS_X], o[OBS_Y]), math.hypot(first[OBS_X], first[OBS_Y])
    closing = (dist0 - dist) / span  # > 0: getting closer over the window
    descent = (first[OBS_Z] - o[OBS_Z]) / span  # > 0: going down over the window
    if max(abs(o[3]), abs(o[4])) > c.max_tilt or -o[OBS_VZ] > c.max_descent:
        return BAD
    if dist > c.near_radius and closing < -c.away_speed:
        return BAD
    if height < c.predict_below and o[OBS_VZ] < -0.05:
        t = max(height, 0.0) / -o[OBS_VZ]
        if math.hypot(o[OBS_X] + o[OBS_VX] * t, o[OBS_Y] + o[OBS_VY] * t) > c.miss_radius:
            return BAD
    if height > c.approach_height and descent < -c.max_climb:
        return BAD
    coming_down = height <= c.approach_height or descent > c.descent_min
    if dist > c.near_radius and closing > c.closing_speed and coming_down:
        return GOOD
    if dist <= c.near_radius and descent > c.descent_min:
        return GOOD
    return NONE


class SimulatedEvaluator:
    """Watches an episode and presses good / bad like a (simulated) person.

    ``watch(obs)`` once per control step returns the labels whose presses arrive at this step
    (usually none); ``finish(final_obs, info)`` returns the whole ``EpisodeLabels``.
    ``label_episode`` does both for a recorded episode.
    """

    def __init__(self, config: EvaluatorConfig | None = None, seed: int | None = None):
        self.config = config or EvaluatorConfig()
        c = self.config
        self._window_steps = c.steps(c.judge_window)
        self._interval_steps = c.steps(c.press_interval)
        self._stall_steps = c.steps(c.stall_time)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """New episode (and, with ``seed``, a new random stream)."""
        if seed is not None or not hasattr(self, "rng"):
            self.rng = np.random.default_rng(seed)
        self._seen: deque = deque(maxlen=self._window_steps + 1)
        self._pending: list[tuple[int, int]] = []
        self._labels = EpisodeLabels()
        self.step = 0
        self._next_judgement = self._window_steps  # needs a full window of motion first
        self._last_progress = 0

    # ------------------------------------------------------------------ API
    def watch(self, obs: np.ndarray, action: np.ndarray | None = None, info: dict | None = None) -> list[int]:
        """Show the observation of the current step; returns the labels pressed at this step.

        ``action`` and ``info`` are accepted for a uniform interface; the judgement uses only
        what is on screen (the observation), as a person watching the drone does.
        """
        self._seen.append(np.asarray(obs, dtype=np.float64).copy())
        k = self.step
        if k >= self._next_judgement:
            self._judge(k)
        arrived = [label for step, label in self._pending if step == k]
        self._deliver(k)
        self.step += 1
        return arrived

    def finish(self, final_obs: np.ndarray | None, info: dict) -> EpisodeLabels:
        """The episode is over: show the last observation and the outcome (``info["success"]``)."""
        if final_obs is not None:
            self._seen.append(np.asarray(final_obs, dtype=np.float64).copy())
            if self.step >= self._next_judgement:
                self._judge(self.step)
        self._labels.live.extend(sorted(self._pending))  # presses still on their way
        self._pending = []
        outcome = GOOD if info.get("success", False) else BAD
        if self.rng.random() < self.config.outcome_flip_prob:
            outcome = -outcome
        self._labels.episode = outcome
        return self._labels

    def label_episode(self, observations, infos=None, actions=None, seed: int | None = None) -> EpisodeLabels:
        """Labels of a recorded episode: ``observations`` [n + 1, 15] (the last one after the
        final step), ``infos`` one per step (the last one's ``success`` is the outcome)."""
        self.reset(seed)
        obs = np.asarray(observations)
        for k in range(len(obs) - 1):
            self.watch(obs[k], None if actions is None else actions[k], None if infos is None else infos[k])
        final_info = infos[-1] if infos else {}
        return self.finish(obs[-1], final_info)

    # ------------------------------------------------------------------ internals
    def _judge(self, k: int) -> None:
        c = self.config
        verdict = judge_motion(list(self._seen), c)
        if verdict == GOOD:
            self._last_progress = k
        elif verdict == NONE and k - self._last_progress >= self._stall_steps:
            verdict = BAD  # no progress for too long: "it is just hovering"
            self._last_progress = k  # a person complains once per stall, not every step
        if verdict == NONE:
            self._next_judgement = k + 1
            return
        if self.rng.random() < c.flip_prob:
            verdict = -verdict
        delay = self.rng.uniform(c.delay_min, c.delay_max)
        self._pending.append((k + round(delay * c.control_hz), verdict))
        self._next_judgement = k + self._interval_steps

    def _deliver(self, k: int) -> None:
        now = [p for p in self._pending if p[0] <= k]
        self._labels.live.extend(sorted(now))
        self._pending = [p for p in self._pending if p[0] > k]


__all__ = ["BAD", "GOOD", "NONE", "EpisodeLabels", "EvaluatorConfig", "SimulatedEvaluator", "judge_motion"]
