"""The simulated evaluator (``col_core.pilots.evaluator``) watching flown episodes: timing, noise,
determinism, and that its labels follow the true outcome (its rule on hand-made motions is
tests/unit/test_evaluator.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.pilots import EvaluatorConfig, QuadrotorPilot, SimulatedEvaluator
from col_core.pilots.evaluator import BAD, GOOD

C = EvaluatorConfig()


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
