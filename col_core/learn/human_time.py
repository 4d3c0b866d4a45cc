"""Human time: what a run costs the person, in seconds of flying, watching and labeling.

The one definition of human cost that the store, the API, the dashboard and every ``col bench``
table use (docs/learning.md, "Human time"). It is keyed on the product's words
(``col_core.vocab``): every ``Modality`` has an attention rule in ``WATCHED`` and every
``LabelSource`` a labeling rule in ``LABELING``, so a new mode or label kind fails loudly here
(``ValueError``) until someone decides what it costs.

The rules:
- **flying**: every human-controlled step costs one control period, ``1 / control_hz`` s, in any
  modality (a take-over in an autonomous or RL episode is flying too).
- **watching**: the agent's steps cost one control period each in the modalities where the person
  must watch to do their job (``WATCHED``): an intervention episode (they watch to take over), an
  evaluation episode (they watch to press good / bad) and a demonstration (they are at the
  controls; agent steps there are stalls). Autonomous and RL episodes need nobody.
- **labeling**: a live label is given while watching an evaluation episode, already paid as
  watching: nothing extra. A replay label (``/label``) costs its labeler the episode's duration at
  real speed, once per labeler and episode, however many ranges they mark (the replay plays at
  x1 by default; a labeler at x2 / x4 spends less, so this is an upper bound). A simulated label
  stands in for a person's and is charged as a replay label.

What is *not* human time: the benchmarks' measuring evaluations (the seeded landings after
training) are the experimenter's measurement, not something a person does to train.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from col_core.vocab import LabelSource, Modality

#: Whether the person must watch the agent's steps in a modality (flying is always counted).
WATCHED: dict[Modality, bool] = {
    Modality.DEMONSTRATION: True,
    Modality.INTERVENTION: True,
    # the person may still take over unasked, so the live mode is counted as watched in full (an
    # upper bound: one who only answers the agent's requests watches less)
    Modality.REQUESTED_INTERVENTION: True,
    Modality.AUTONOMOUS: False,
    Modality.EVALUATION: True,
    Modality.RL: False,
}
#: What a stored label costs beyond the watching of its episode: "none" or "clip" (the episode's
#: duration, once per labeler and episode).
LABELING: dict[LabelSource, str] = {
    LabelSource.LIVE: "none",
    LabelSource.REPLAY: "clip",
    LabelSource.SIMULATED: "clip",
}
#: The success levels the tables report minutes of human time to.
THRESHOLDS = (0.5, 0.8, 0.9)
#: A curve's success rate is over this many of the newest agent-only episodes (the dashboard's).
SUCCESS_WINDOW = 10


@dataclass(frozen=True)
class HumanTime:
    """Seconds of a person's time, by activity."""

    flying_s: float = 0.0
    watching_s: float = 0.0
    labeling_s: float = 0.0

    @property
    def total_s(self) -> float:
        return self.flying_s + self.watching_s + self.labeling_s

    @property
    def minutes(self) -> float:
        return self.total_s / 60.0

    def __add__(self, other: HumanTime) -> HumanTime:
        return HumanTime(self.flying_s + other.flying_s, self.watching_s + other.watching_s,
                         self.labeling_s + other.labeling_s)


def _hz(control_hz: float) -> float:
    hz = float(control_hz)
    if not (math.isfinite(hz) and hz > 0):
        raise ValueError(f"control_hz must be finite and > 0, got {control_hz!r}")
    return hz


def _modality(mode: Modality | str) -> Modality:
    try:
        m = mode if isinstance(mode, Modality) else Modality(mode)
    except ValueError:
        raise ValueError(f"unknown modality {mode!r}") from None
    if m not in WATCHED:
        raise ValueError(f"modality {m.value!r} has no attention rule: add it to human_time.WATCHED")
    return m


def episode_time(mode: Modality | str, n_steps: int, human_steps: int, control_hz: float) -> HumanTime:
    """An episode's flying and watching: its human steps flown, its agent steps watched where
    ``WATCHED[mode]``, each ``1 / control_hz`` s."""
    hz, m = _hz(control_hz), _modality(mode)
    n, h = int(n_steps), int(human_steps)
    if not 0 <= h <= n:
        raise ValueError(f"need 0 <= human_steps <= n_steps, got {h} of {n}")
    return HumanTime(flying_s=h / hz, watching_s=(n - h) / hz if WATCHED[m] else 0.0)


def charges_clip(source: LabelSource | str) -> bool:
    """Whether a label of this source costs its labeler the episode's duration (``LABELING``)."""
    try:
        s = source if isinstance(source, LabelSource) else LabelSource(source)
    except ValueError:
        raise ValueError(f"unknown label source {source!r}") from None
    if s not in LABELING:
        raise ValueError(f"label source {s.value!r} has no labeling rule: add it to human_time.LABELING")
    return LABELING[s] == "clip"


def label_time(source: LabelSource | str, n_steps: int, control_hz: float) -> HumanTime:
    """What one labeler's labels of one episode of ``n_steps`` cost (``LABELING``)."""
    hz, clip = _hz(control_hz), charges_clip(source)
    if int(n_steps) < 0:
        raise ValueError(f"n_steps must be >= 0, got {n_steps}")
    return HumanTime(labeling_s=int(n_steps) / hz if clip else 0.0)


def offline_time(demo_steps: int, env_steps: int, human_steps: int, supervised: bool,
                 control_hz: float) -> HumanTime:
    """An offline training run's human time, by the same rules: its demonstrations flown
    (``demo_steps``), then its ``env_steps`` of roll-outs, watched when a person supervises them
    (HG-DAgger, RLIF: an intervention stage; their ``human_steps`` flown) and free otherwise (an RL
    stage)."""
    roll_outs = Modality.INTERVENTION if supervised else Modality.RL
    return (episode_time(Modality.DEMONSTRATION, demo_steps, demo_steps, control_hz)
            + episode_time(roll_outs, env_steps, human_steps, control_hz))


def step_hz(env) -> float:
    """The real-time rate of an env's steps: ``1 / dt`` of its unwrapped env when it has one (our
    quadrotor tasks' ``CONTROL_HZ``, the pendulums), else its ``metadata["render_fps"]`` (Lunar: 50,
    one frame a step)."""
    dt = getattr(getattr(env, "unwrapped", env), "dt", None)
    if dt is not None:
        return _hz(1.0 / float(dt))
    fps = (getattr(env, "metadata", None) or {}).get("render_fps")
    if fps is None:
        raise ValueError(f"{env!r} has neither dt nor metadata['render_fps']: its real-time rate is unknown")
    return _hz(fps)


@dataclass(frozen=True)
class Event:
    """Something that cost human time, at wall ``time``; ``success`` is set on an episode the agent
    flew alone (its outcome measures the policy), None otherwise."""

    time: float
    cost: HumanTime
    success: bool | None = None


@dataclass(frozen=True)
class CurvePoint:
    """Success rate of the newest ``SUCCESS_WINDOW`` agent-only episodes after ``minutes`` of human time."""

    minutes: float
    success: float


def success_curve(events: Iterable[Event], window: int = SUCCESS_WINDOW) -> list[CurvePoint]:
    """Cumulative human minutes against the agent's success rate: one point per agent-only
    episode, at the human time spent up to it (everything at or before its time counts)."""
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    total, recent, out = HumanTime(), [], []
    for e in sorted(events, key=lambda e: e.time):
        total = total + e.cost
        if e.success is not None:
            recent = (recent + [bool(e.success)])[-window:]
            out.append(CurvePoint(total.minutes, sum(recent) / len(recent)))
    return out


def minutes_to(curve: Sequence[tuple[float, float]], threshold: float) -> float | None:
    """The fewest human minutes at which success >= ``threshold`` on a curve of (minutes, success
    in [0, 1]); None: not reached."""
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    for minutes, success in curve:
        if not (math.isfinite(minutes) and minutes >= 0 and 0.0 <= success <= 1.0):
            raise ValueError(f"a curve point needs minutes >= 0 and success in [0, 1], got ({minutes}, {success})")
    reached = [m for m, s in curve if s >= threshold]
    return min(reached) if reached else None


def milestones(curve: Sequence[tuple[float, float]], thresholds=THRESHOLDS) -> dict[float, float | None]:
    """``minutes_to`` each threshold."""
    return {t: minutes_to(curve, t) for t in thresholds}


def fmt_minutes(minutes: float | None, digits: int = 1) -> str:
    """A table cell: the minutes, or "not reached"."""
    return "not reached" if minutes is None else f"{minutes:.{digits}f}"
