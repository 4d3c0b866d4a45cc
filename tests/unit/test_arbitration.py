"""Who flies a step, per modality: a table over the states of the person's hands."""

import numpy as np
import pytest

from app.control import InputSample
from app.sim import arbitrate
from col_core.vocab import Modality

EPISODE_SINCE = 10.0
AXES = (0.1, -0.2, 0.3, -0.4)
PROPOSAL = np.array([0.5, 0.5, -0.5, 0.0], dtype=np.float32)


def sample(takeover: bool, sampled: float) -> InputSample:
    return InputSample(axes=AXES, takeover=takeover, source="gamepad", seq=1, received=sampled, sampled=sampled)


#: The hands: (newest sample, fresh by the dead-man rule).
HANDS = {
    "no input": (None, False),
    "released (stale trigger)": (sample(True, 10.5), False),
    "axes, no trigger": (sample(False, 10.5), True),
    "trigger held": (sample(True, 10.5), True),
    "trigger held since the episode began": (sample(True, EPISODE_SINCE), True),
    "trigger held from before the episode": (sample(True, 9.5), True),
    "axes from before the episode": (sample(False, 9.5), True),
}

#: Per modality and hands: (who flies, whether the input counts as fresh for the HUD).
SUPERVISED = {
    "no input": ("agent", False),
    "released (stale trigger)": ("agent", False),
    "axes, no trigger": ("agent", True),
    "trigger held": ("human", True),
    "trigger held since the episode began": ("human", True),
    "trigger held from before the episode": ("agent", False),
    "axes from before the episode": ("agent", False),
}
TABLES = {
    Modality.DEMONSTRATION: {
        "no input": ("agent", False),  # the agent holds the drone
        "released (stale trigger)": ("agent", False),
        "axes, no trigger": ("human", True),  # fresh sticks are enough
        "trigger held": ("human", True),
        "trigger held since the episode began": ("human", True),
        "trigger held from before the episode": ("human", True),  # no carry-over rule here
        "axes from before the episode": ("human", True),
    },
    Modality.INTERVENTION: SUPERVISED,
    Modality.AUTONOMOUS: SUPERVISED,
    Modality.EVALUATION: SUPERVISED,
    Modality.RL: SUPERVISED,
    Modality.REQUESTED_INTERVENTION: SUPERVISED,  # a request asks; only the trigger takes over
}


def test_every_modality_and_every_hand_state_has_a_row():
    assert set(TABLES) == set(Modality)
    assert all(set(table) == set(HANDS) for table in TABLES.values())


@pytest.mark.parametrize("mode", list(Modality), ids=lambda m: m.value)
def test_table(mode):
    for hands, (controller, fresh) in TABLES[mode].items():
        s, is_fresh = HANDS[hands]
        d = arbitrate(mode, s, is_fresh, EPISODE_SINCE, PROPOSAL)
        assert (d.controller, d.fresh) == (controller, fresh), hands
        assert d.human == (controller == "human")
        if d.human:
            assert d.action.dtype == np.float32 and d.action.tolist() == list(np.float32(AXES))
        else:
            assert d.action is PROPOSAL, hands  # the proposal itself is flown (and stored as the action)
