"""Reaction-delay compensation (learn/delay.py): the pairs on hand values, both forms equal."""

import numpy as np
import pytest

from col_core.learn.delay import ReactionShift, reaction_steps, shifted_pairs


def test_reaction_steps_rounds_to_control_steps_and_refuses_bad_delays():
    assert reaction_steps(0.3, 10.5) == 3
    assert reaction_steps(0.0, 10.5) == 0
    assert reaction_steps(0.2, 10.5) == 2
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            reaction_steps(bad, 10.5)
    with pytest.raises(ValueError):
        reaction_steps(0.3, 0.0)


def test_pairs_stay_in_the_episode_and_end_at_hand_backs():
    #          episode 0 (all human)   | episode 1: agent, agent, human x3, agent, human
    episode = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1])
    human = np.array([1, 1, 1, 1, 1, 0, 0, 1, 1, 1, 0, 1], bool)
    src, dst = shifted_pairs(episode, human, 2)
    # ep 0: (0,2) (1,3) (2,4); ep 1: targets 8 (from 6: steps 7, 8 human) and 9 (from 7);
    # 11 is human but 10 was the agent's; nothing crosses the episode boundary (3 -> 5 etc.)
    assert src.tolist() == [0, 1, 2, 6, 7]
    assert dst.tolist() == [2, 3, 4, 8, 9]
    assert np.array_equal(dst - src, np.full(5, 2))
    s0, d0 = shifted_pairs(episode, human, 0)
    assert s0.tolist() == d0.tolist() == np.flatnonzero(human).tolist()
    s1, d1 = shifted_pairs(episode, human, 1)
    assert list(zip(s1.tolist(), d1.tolist())) == [(0, 1), (1, 2), (2, 3), (3, 4), (6, 7), (7, 8), (8, 9), (10, 11)]
    with pytest.raises(ValueError):
        shifted_pairs(episode, human, -1)
    with pytest.raises(ValueError):
        shifted_pairs(episode, human[:-1], 1)
    assert shifted_pairs(np.array([0]), np.array([True]), 3)[0].size == 0
    assert shifted_pairs(np.zeros(0, int), np.zeros(0, bool), 3)[0].size == 0  # an episode with no steps


@pytest.mark.parametrize("d", [0, 1, 3])
def test_step_by_step_gives_the_whole_episode_pairs(d):
    rng = np.random.default_rng(d)
    episode = np.repeat([0, 1, 2], [9, 7, 12])
    human = rng.random(len(episode)) < 0.7
    feats = rng.normal(size=(len(episode), 5)).astype(np.float32)
    acts = rng.normal(size=(len(episode), 2)).astype(np.float32)
    src, dst = shifted_pairs(episode, human, d)
    shift, got = ReactionShift(d), []
    # interleave episodes 1 and 2 as the worker's feed may: each keeps its own past
    order = list(range(9)) + [i for pair in zip(range(9, 16), range(16, 23)) for i in pair] + list(range(23, 28))
    for i in order:
        out = shift.push(int(episode[i]), feats[i], acts[i], bool(human[i]))
        if out is not None:
            got.append((out[0].tobytes(), out[1].tobytes()))
    want = [(feats[s].tobytes(), acts[t].tobytes()) for s, t in zip(src, dst)]
    assert sorted(got) == sorted(want) and len(got) == len(want)
    shift.end(0)


def test_col_train_compensates_peoples_demos_on_the_quadrotor_only_by_default():
    from col_core.learn.run import RunConfig

    quad = "col/QuadrotorLanding-v0"
    assert RunConfig(env_id=quad, algo="bc", demonstrator="human").delay_s == 0.3
    assert RunConfig(env_id=quad, algo="bc", demos_from="minari:x/y-v0").delay_s == 0.3
    assert RunConfig(env_id=quad, algo="bc", demonstrator="clean").delay_s == 0.0  # pilots have no delay
    assert RunConfig(env_id="LunarLanderContinuous-v3", algo="bc", demonstrator="human").delay_s == 0.0
    assert RunConfig(env_id=quad, algo="bc", demonstrator="clean", delay_compensation=0.2).delay_s == 0.2
    with pytest.raises(ValueError):
        RunConfig(env_id=quad, algo="bc", delay_compensation=-1.0)
