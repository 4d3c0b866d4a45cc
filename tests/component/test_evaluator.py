"""The simulated evaluator (``col_core.pilots.evaluator``): rule, timing, noise, determinism,
and that its labels follow the true outcome."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.pilots import EvaluatorConfig, QuadrotorPilot, SimulatedEvaluator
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


def _fly(policy, episodes=6, seed=0, config=C):
    env = QuadrotorLandingEnv(gusts=False)
    ev = SimulatedEvaluator(config)
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        ev.reset(seed + i)
        if hasattr(policy, "reset"):
            policy.reset()
        steps = 0
        while True:
            pressed = ev.watch(obs)
            assert all(label in (GOOD, BAD) for label in pressed)
            obs, _, term, trunc, info = env.step(policy.act(obs) if hasattr(policy, "act") else policy(obs))
            steps += 1
            if term or trunc:
                break
        out.append((ev.finish(obs, info), info["success"], steps))
    return out


def test_labels_follow_the_true_outcome():
    pilot = _fly(QuadrotorPilot())
    rng = np.random.default_rng(0)
    random = _fly(lambda obs: rng.uniform(-1, 1, 4).astype(np.float32))
    good = lambda runs: np.mean([label == GOOD for lab, _, _ in runs for _, label in lab.live])
    assert good(pilot) > 0.7 and good(random) < 0.3
    assert all(lab.episode == (GOOD if success else BAD) for lab, success, _ in pilot + random)
    assert all(success for _, success, _ in pilot) and not any(success for _, success, _ in random)


def test_presses_are_late_sparse_and_stamped_in_order():
    runs = _fly(QuadrotorPilot(), episodes=3)
    min_gap = C.steps(C.press_interval)
    for lab, _, steps in runs:
        stamps = [k for k, _ in lab.live]
        assert stamps == sorted(stamps) and len(stamps) >= 3
        assert np.all(np.diff(stamps) >= min_gap - C.steps(C.delay_max - C.delay_min))
        assert stamps[0] >= C.steps(C.judge_window) + round(C.delay_min * C.control_hz)
        assert max(stamps) <= steps + round(C.delay_max * C.control_hz)


def test_deterministic_given_the_seed_and_noisy_across_seeds():
    first = _fly(QuadrotorPilot(), episodes=2)
    again = _fly(QuadrotorPilot(), episodes=2)
    assert [r[0].live for r in first] == [r[0].live for r in again]
    other = _fly(QuadrotorPilot(), episodes=2, seed=50)
    assert [r[0].live for r in first] != [r[0].live for r in other]


def test_flip_probability_one_inverts_every_label():
    clean = _fly(QuadrotorPilot(), episodes=2, config=replace(C, flip_prob=0.0, outcome_flip_prob=0.0))
    flipped = _fly(QuadrotorPilot(), episodes=2, config=replace(C, flip_prob=1.0, outcome_flip_prob=1.0))
    for (a, _, _), (b, _, _) in zip(clean, flipped):
        assert [k for k, _ in a.live] == [k for k, _ in b.live]
        assert [-label for _, label in a.live] == [label for _, label in b.live]
        assert a.episode == -b.episode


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
