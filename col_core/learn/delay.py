"""Reaction-delay compensation: learn what a person did *about* an observation, not at it.

A person acts on an old picture (visuomotor delay of about 0.2-0.3 s plus the video's latency):
the action they take at step ``t + d`` is their answer to the observation of step ``t``. Behaviour
cloning on the pairs ``(o_t, a_t)`` copies that delay into a policy that has none to excuse it,
and in gusts the late answers miss (docs/learning.md, "Reaction-delay compensation"). The
learner therefore imitates on the pairs ``(features_t, a_{t+d})``: ``d = reaction_steps(delay)``
steps later, in the same episode, where step ``t + d`` was flown by the person. Step ``t`` itself
may be the agent's (the person who takes over at ``t + d`` answers what they saw at ``t``); the
last ``d`` steps of each stretch have no answer yet and are left out until it comes (or for
good, at the episode's end or a hand-back).

Only imitation targets move: a critic's transitions ``(o_t, a_t, r_t, o_{t+1})`` stay what
happened. Scripted pilots have no delay (``d = 0``: the pairs are the steps themselves).

``shifted_pairs`` is the pure whole-episode form (demonstrations, the store's steps);
``ReactionShift`` the step-by-step one (a session, the live worker's feed); they are tested equal.
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: The delay a person's data is compensated for unless told, s: the simulated person's
#: (``HumanConfig.reaction_delay``), itself the literature's visuomotor delay plus video
#: latency. Measured: 1 step too many costs nothing, 1 too few a few points, none 45 points
#: (docs/learning.md).
DEFAULT_DELAY_S = 0.3


def reaction_steps(delay_s: float, control_hz: float) -> int:
    """The delay in whole control steps (rounded); ``ValueError`` if negative or not finite."""
    delay_s, control_hz = float(delay_s), float(control_hz)
    if not np.isfinite(delay_s) or delay_s < 0:
        raise ValueError(f"reaction delay must be a finite number of seconds >= 0, not {delay_s}")
    if not np.isfinite(control_hz) or control_hz <= 0:
        raise ValueError(f"control rate must be > 0 Hz, not {control_hz}")
    return int(round(delay_s * control_hz))


def shifted_pairs(episode: np.ndarray, human: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices ``(src, dst)``: imitate ``action[dst]`` from ``features[src]``, ``dst = src + d``.

    Rows are the steps of whole episodes, each contiguous and in order; a pair is kept where row
    ``src + d`` is in the same episode as ``src``, was flown by the person (``human``), and so was
    every step between (a hand-back in between ends the stretch: the agent's steps are not the
    person's answer). With ``d = 0``, ``src = dst`` = the human rows.
    """
    episode, human = np.asarray(episode).ravel(), np.asarray(human, bool).ravel()
    if episode.shape != human.shape:
        raise ValueError(f"episode {episode.shape} and human {human.shape} differ in shape")
    if int(d) != d or d < 0:
        raise ValueError(f"d must be a whole number of steps >= 0, not {d}")
    d, n = int(d), len(episode)
    if n == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty
    if d == 0:
        rows = np.flatnonzero(human)
        return rows, rows
    src = np.arange(max(n - d, 0))
    ok = episode[src] == episode[src + d]
    # the target and the d - 1 steps before it were the person's: src + 1 .. src + d all human
    run = np.convolve(human.astype(np.int64), np.ones(d, np.int64), mode="full")[:n]  # run[i] = human[i-d+1..i].sum()
    ok &= run[src + d] == d
    src = src[ok]
    return src, src + d


class ReactionShift:
    """``shifted_pairs`` one step at a time, for learners fed while an episode is flown.

    ``push(episode_id, features, action, human)`` per step, in each episode's order; it returns
    the pairs ``(features_src, action_dst)`` that became complete with this step (zero or one).
    Episodes may interleave (the worker's feed); each keeps only its last ``d`` steps.
    """

    def __init__(self, d: int):
        if int(d) != d or d < 0:
            raise ValueError(f"d must be a whole number of steps >= 0, not {d}")
        self.d = int(d)
        self._past: dict[int, deque] = {}  # per episode, the features of its last d steps
        self._run: dict[int, int] = {}  # per episode, how many steps the person has flown in a row

    def push(self, episode_id: int, features: np.ndarray, action: np.ndarray, human: bool):
        """The pair completed by this step, as ``(features, action)``, or None."""
        eid, d = int(episode_id), self.d
        run = self._run.get(eid, 0) + 1 if human else 0
        self._run[eid] = run
        if d == 0:
            return (features, action) if human else None
        past = self._past.setdefault(eid, deque(maxlen=d))
        out = past[0] if len(past) == d and run >= d else None
        past.append(features)
        return None if out is None else (out, action)

    def end(self, episode_id: int) -> None:
        """Forget an ended episode (its last ``d`` steps never get an answer)."""
        self._past.pop(int(episode_id), None)
        self._run.pop(int(episode_id), None)
