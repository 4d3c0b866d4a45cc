"""RLIF's take-over rewards and the supervisor, on hand values (``col_core/learn/interventions.py``)."""

import numpy as np

from col_core.learn.history import History
from col_core.learn.interventions import Supervisor, TakeoverRelabel, takeover_rewards


def _t(i: float):
    """A transition whose obs is [i] (reward 5, which RLIF must never keep)."""
    return (np.array([[i]], np.float32), np.array([[0.0]], np.float32), np.array([5.0]),
            np.array([[i + 1]], np.float32), np.array([0.0]))


def test_takeover_rewards_mark_the_agents_step_into_each_takeover():
    human = [False, False, True, True, False, True, False]
    assert takeover_rewards(human).tolist() == [0, -1, 0, 0, -1, 0, 0]
    assert takeover_rewards([True, True]).tolist() == [0, 0]  # the person flew from the start
    assert takeover_rewards([]).tolist() == [] and takeover_rewards([False]).tolist() == [0]


def test_the_relabel_holds_the_agents_step_until_the_next_says_who_flew():
    relabel, stored = TakeoverRelabel(), []
    human = [False, False, True, True, False, True, False]
    for i, h in enumerate(human):
        stored += relabel.step(_t(i), h)
    assert [t[0][0, 0] for t, _ in stored] == [0, 1, 2, 3, 4, 5]  # step 6 is held back
    stored += relabel.end()
    assert [t[0][0, 0] for t, _ in stored] == [0, 1, 2, 3, 4, 5, 6]  # in order, none lost
    assert [float(t[2][0]) for t, _ in stored] == takeover_rewards(human).tolist()
    assert [h for _, h in stored] == human
    assert relabel.end() == []  # nothing held after an end


class _Person:
    """Takes over when the observation is negative, hands back when it is positive."""

    def __init__(self):
        self.resets = []

    def reset(self, seed=None):
        self.resets.append(seed)

    def supervise(self, obs, proposal):
        human = float(obs[0]) < 0
        return (np.array([9.0]) if human else proposal), human


def test_the_supervisor_counts_takeovers_and_resets_the_person():
    person = _Person()
    sup = Supervisor(person, History(0, 1, 1))
    seen = [sup(np.array([x], np.float32), np.array([0.5], np.float32)) for x in (1, -1, -2, 1, -1)]
    assert [h for _, h in seen] == [False, True, True, False, True] and sup.takeovers == 2
    assert seen[0][0].tolist() == [0.5] and seen[1][0].tolist() == [9.0] and seen[0][0].dtype == np.float32
    sup.reset(7)
    sup(np.array([-1.0], np.float32), np.array([0.0], np.float32))  # a new episode starting in danger
    assert sup.takeovers == 3 and person.resets == [7]
