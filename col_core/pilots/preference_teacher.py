"""The simulated preference teacher: a person who answers "A or B?" between two clips.

It stands in for the remote labeler of ``/label``'s "A or B?" panel, as ``SimulatedEvaluator``
stands in for the person pressing good / bad. Its knobs are B-Pref's (Lee, Smith, Dragan &
Abbeel 2021, "B-Pref: benchmarking preference-based RL"; their ``get_label``), applied in their
order to the true per-step rewards ``r_a``, ``r_b`` of the two clips:

1. **skip** (``skip_rate``): if both clips' returns are below ``skip_rate * scale``, the teacher
   answers "skip" (neither clip shows anything worth judging);
2. **myopia** (``gamma``): the teacher weighs late steps more, judging by
   ``R^gamma = sum_t gamma^(H - 1 - t) r_t`` over a clip's ``H`` steps (``t = 0..H-1``: the
   last step has weight 1; B-Pref's ``teacher_gamma``);
3. **rationality** (``beta``): Bradley-Terry choice ``P(A) = sigmoid(beta (R^gamma_a - R^gamma_b) / scale)``;
   ``beta = inf`` is the oracle (the larger return always wins; an exact tie is "same");
4. **mistake** (``mistake_rate``): the a / b answer is flipped with this probability;
5. **equal** (``equal_rate``): if the undiscounted returns differ by less than
   ``equal_rate * scale``, the answer is "same" whatever 3-4 said.

``scale`` is the unit of returns: B-Pref sets its skip and equal thresholds as rates times the
average return of a segment, and so do we (``segment_scale``); unlike B-Pref, ``beta`` acts on
returns divided by ``scale`` too, so a preset means the same on tasks whose rewards have other
units (``beta = 1``: a difference of one typical segment return is chosen right 73 % of the time).

Everything is a function of the rewards and the teacher's own seeded generator.

``landing_rewards`` is the quadrotor's dense "true" reward the teacher judges by: the task's
sparse reward plus the progress towards the pad (potential-based shaping with ``Phi = -distance``,
Ng, Harada & Russell 1999, which leaves the optimal policies unchanged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from col_core.pilots.quadrotor import OBS_X, OBS_Y, OBS_Z, PAD_TOP
from col_core.vocab import Preference

A, B, SAME, SKIP = (p.value for p in Preference)


@dataclass(frozen=True)
class TeacherConfig:
    """B-Pref's five knobs (``beta`` inf and the rest 0 / 1: the oracle)."""

    beta: float = math.inf
    """Rationality: Bradley-Terry inverse temperature on returns in units of ``scale`` (inf: oracle)."""
    gamma: float = 1.0
    """Myopia: weight ``gamma^(H-1-t)`` of step t of an H-step clip (1: all steps alike)."""
    mistake_rate: float = 0.0
    """Probability that an a / b answer is flipped."""
    skip_rate: float = 0.0
    """Skip when both returns are below ``skip_rate * scale`` (0: never, for non-negative scales)."""
    equal_rate: float = 0.0
    """Answer "same" when the returns differ by less than ``equal_rate * scale``."""

    def __post_init__(self) -> None:
        if not (self.beta > 0):  # also refuses NaN
            raise ValueError(f"beta must be > 0 (inf: the oracle), got {self.beta}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")
        for name in ("mistake_rate", "skip_rate", "equal_rate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must lie in [0, 1], got {v}")


#: The teachers of the measurement (docs/learning.md, "Preference labels"): B-Pref's "oracle",
#: its "stoc" (here beta 2 on returns in units of the mean segment return), and "mistake" (10 %).
TEACHERS: dict[str, TeacherConfig] = {
    "oracle": TeacherConfig(),
    "noisy": TeacherConfig(beta=2.0),
    "mistaken": TeacherConfig(mistake_rate=0.1),
}


def discounted_return(rewards, gamma: float) -> float:
    """``sum_t gamma^(H-1-t) r_t``: the myopic teacher's return of one clip (last step weight 1)."""
    r = _rewards(rewards)
    return float(np.sum(r * gamma ** np.arange(len(r) - 1, -1, -1, dtype=np.float64)))


def preference_probability(rewards_a, rewards_b, beta: float, gamma: float = 1.0, scale: float = 1.0) -> float:
    """P(the teacher prefers A) before mistakes: Bradley-Terry on the myopic returns (1, 0 or
    0.5 for the oracle, ``beta`` inf)."""
    diff = (discounted_return(rewards_a, gamma) - discounted_return(rewards_b, gamma)) / _scale(scale)
    if math.isinf(beta):
        return 1.0 if diff > 0 else 0.0 if diff < 0 else 0.5
    return 1.0 / (1.0 + math.exp(-max(-700.0, min(700.0, beta * diff))))


def teacher_answer(rewards_a, rewards_b, config: TeacherConfig, rng: np.random.Generator, scale: float = 1.0) -> str:
    """One answer ("a", "b", "same" or "skip") to "A or B?" between clips with these true rewards.

    The random draws are always the same two (choice, mistake), so answers of different teachers
    with one seed stay paired."""
    c, s = config, _scale(scale)
    ra, rb = _rewards(rewards_a), _rewards(rewards_b)
    u_choice, u_mistake = rng.random(), rng.random()
    sum_a, sum_b = float(ra.sum()), float(rb.sum())
    if c.skip_rate > 0 and max(sum_a, sum_b) < c.skip_rate * s:
        return SKIP
    if abs(sum_a - sum_b) < c.equal_rate * s:
        return SAME
    p = preference_probability(ra, rb, c.beta, c.gamma, s)
    if math.isinf(c.beta) and p == 0.5:
        return SAME  # an exact tie: the oracle cannot prefer either
    answer = A if u_choice < p else B
    if u_mistake < c.mistake_rate:
        answer = B if answer == A else A
    return answer


class PreferenceTeacher:
    """``teacher_answer`` with its own seeded generator and return unit: ``answer(r_a, r_b)``."""

    def __init__(self, config: TeacherConfig | str = "oracle", seed: int = 0, scale: float = 1.0):
        self.config = TEACHERS[config] if isinstance(config, str) else config
        self.scale = _scale(scale)
        self.rng = np.random.default_rng(seed)

    def answer(self, rewards_a, rewards_b) -> str:
        return teacher_answer(rewards_a, rewards_b, self.config, self.rng, self.scale)


def segment_scale(returns) -> float:
    """The unit of returns for the thresholds: the mean absolute return of a set of segments."""
    r = np.abs(np.asarray(returns, dtype=np.float64).reshape(-1))
    if not len(r) or not np.isfinite(r).all():
        raise ValueError("segment_scale needs finite returns of at least one segment")
    return float(r.mean()) if r.mean() > 0 else 1.0


def landing_rewards(obs, env_rewards) -> np.ndarray:
    """The quadrotor's dense true reward of each step of an episode: its sparse reward plus the
    distance to the pad's centre it made up, ``d(o_t) - d(o_{t+1})`` (m).

    Args:
        obs: ``[n + 1, obs_dim]`` the episode's observations, the final one included
            (``obs[:, 0:3]`` = x, y relative to the pad, z above the ground).
        env_rewards: ``[n]`` the env's rewards (``1 / (1 + r^2)`` at the last step, else 0).
    """
    o = np.asarray(obs, dtype=np.float64)
    r = np.asarray(env_rewards, dtype=np.float64).reshape(-1)
    if o.ndim != 2 or len(o) != len(r) + 1:
        raise ValueError("landing_rewards needs obs [n + 1, obs_dim] and env_rewards [n]")
    d = np.sqrt(o[:, OBS_X] ** 2 + o[:, OBS_Y] ** 2 + (o[:, OBS_Z] - PAD_TOP) ** 2)
    return r + d[:-1] - d[1:]


def _rewards(rewards) -> np.ndarray:
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    if not len(r) or not np.isfinite(r).all():
        raise ValueError("a clip needs at least one step of finite rewards")
    return r


def _scale(scale: float) -> float:
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be finite and > 0, got {scale}")
    return float(scale)
