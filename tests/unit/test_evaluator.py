"""The simulated evaluator's pure parts (``col_core.pilots.evaluator``): its rule on hand-made
motions, a hovering drone's labels, and its settings' validation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from col_core.pilots import EvaluatorConfig, SimulatedEvaluator
from col_core.pilots.evaluator import BAD, GOOD, NONE, judge_motion
from col_core.pilots.quadrotor import PAD_TOP

C = EvaluatorConfig()


def _obs(x=0.0, y=0.0, h=5.0, vx=0.0, vy=0.0, vz=0.0, roll=0.0):
    o = np.zeros(15, np.float32)
    o[[0, 1, 2, 3, 6, 7, 8]] = x, y, PAD_TOP + h, roll, vx, vy, vz
    return o


def _window(x0, x1, h0, h1, **kw):
    """Six observations (0.5 s at 10.5 Hz) moving linearly from (x0, h0) to (x1, h1)."""
    return [_obs(x=x, h=h, **kw) for x, h in zip(np.linspace(x0, x1, 6), np.linspace(h0, h1, 6))]


def test_rule_on_hand_made_motions():
    assert judge_motion(_window(3.0, 2.7, 6.0, 5.7, vx=-0.6, vz=-0.6), C) == GOOD  # closing, coming down
    assert judge_motion(_window(3.0, 3.3, 6.0, 5.7, vx=0.6, vz=-0.6), C) == BAD  # drifting away
    assert judge_motion(_window(3.0, 2.7, 6.0, 6.0, vx=-0.6), C) == NONE  # closing, but not coming down
    assert judge_motion(_window(0.1, 0.1, 2.0, 1.7, vz=-0.6), C) == GOOD  # centred, descending
    assert judge_motion(_window(0.1, 0.1, 6.0, 6.5, vz=1.0), C) == BAD  # climbing away high up
    assert judge_motion(_window(0.1, 0.1, 6.0, 5.0, vz=-2.0), C) == BAD  # dropping too fast
    assert judge_motion(_window(0.1, 0.1, 6.0, 5.7, vz=-0.6, roll=0.8), C) == BAD  # tilted hard
    # low, descending towards a touchdown 1 m off the pad
    assert judge_motion(_window(1.0, 1.0, 1.3, 1.0, vz=-0.6), C) == BAD


def test_a_hovering_drone_is_judged_bad():
    ev = SimulatedEvaluator(replace(C, flip_prob=0.0), seed=0)
    hover = [_obs(x=0.1, h=3.0)] * 80
    labels = ev.label_episode(np.stack(hover), infos=[{"success": False}] * 79)
    assert labels.live and all(label == BAD for _, label in labels.live)
    assert labels.episode == BAD and labels.good_rate == 0.0


def test_bad_config_is_rejected():
    with pytest.raises(ValueError):
        EvaluatorConfig(delay_min=1.0, delay_max=0.5)
    with pytest.raises(ValueError):
        EvaluatorConfig(flip_prob=1.5)
