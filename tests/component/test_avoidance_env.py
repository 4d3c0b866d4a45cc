"""Component tests of col/QuadrotorAvoidance-v0 (its rules; the env checker, finite observations
and seeded determinism are test_envs.py's, for every registered id), its scripted pilot and
take-over rule."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import col_core  # noqa: F401  (registers the envs)
from col_core.envs.quadrotor.avoidance import (
    AvoidanceConfig,
    QuadrotorAvoidanceEnv,
    place_trees,
    ray_directions,
)
from col_core.evaluate import evaluate
from col_core.pilots import AvoidancePilot, AvoidanceTakeoverRule, avoidance_human

ENV_ID = "col/QuadrotorAvoidance-v0"
ZERO = np.zeros(1, np.float32)


@pytest.fixture(scope="module")
def env():
    return QuadrotorAvoidanceEnv()


def _fly(env, action, seed=0, **options):
    obs, info = env.reset(seed=seed, options=options or None)
    rewards, infos = [], []
    while True:
        obs, r, term, trunc, info = env.step(np.asarray(action, np.float32))
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            return obs, np.array(rewards), infos, term, trunc


def test_flying_straight_pays_the_progress_and_reports_it(env):
    _, info = env.reset(seed=3)
    assert info["completion"] == 0.0 and not info["collision"]
    for _ in range(20):
        _, reward, _, _, info = env.step(ZERO)
        assert reward == pytest.approx(info["progress"]) and reward > 0
    assert {"completion", "progress", "collision", "hit", "success", "x", "y"} <= set(info)


def test_a_seed_places_the_same_trees_and_another_seed_others():
    a, b, c = QuadrotorAvoidanceEnv(), QuadrotorAvoidanceEnv(), QuadrotorAvoidanceEnv()
    for env, seed in ((a, 11), (b, 11), (c, 12)):
        env.reset(seed=seed)
    np.testing.assert_array_equal(a.trees, b.trees)
    assert not np.array_equal(a.trees, c.trees)


def test_frames_are_stacked_oldest_first(env):
    obs0, _ = env.reset(seed=0)
    assert np.array_equal(obs0[0], obs0[2])  # the first frame, repeated
    obs1, *_ = env.step(ZERO)
    np.testing.assert_array_equal(obs1[:2], obs0[1:])
    np.testing.assert_array_equal(obs1[2], env.depth_frame())


def test_tree_layouts_keep_the_gap_and_the_corridor():
    c = AvoidanceConfig()
    env = QuadrotorAvoidanceEnv(c)
    for seed in range(20):
        trees = place_trees(np.random.default_rng(seed), c, env.course_length, env.half_width)
        assert len(trees) == c.n_trees
        assert np.all(trees[:, 0] >= c.first_tree_x) and np.all(trees[:, 0] <= env.course_length)
        assert np.all(np.abs(trees[:, 1]) + trees[:, 2] + c.min_gap <= env.half_width + 1e-9)
        for (x1, y1, r1), (x2, y2, r2) in itertools.combinations(trees, 2):
            assert math.hypot(x1 - x2, y1 - y2) - r1 - r2 >= c.min_gap - 1e-9


def test_depth_image_reads_a_tree_ahead_the_sky_and_the_ground(env):
    env.reset(seed=0, options={"trees": [[10.0, 0.0, 0.5]], "start_y": 0.0})
    frame = env.depth_frame()
    # Planar depth to the tree's front from the ray origin 0.2 m ahead of the body's centre.
    assert frame[17:19, 31:33] == pytest.approx((10.0 - 0.5 - 0.2) / 20.0, abs=0.01)
    assert np.all(frame[0, 31:33] == 1.0)  # straight up over the tree top: nothing in range
    # The left wall's face 6 m away, in the leftmost column (lateral slope 31.5 / 32).
    assert frame[5, 0] == pytest.approx(6.0 / (31.5 / 32) / 20.0, abs=0.005)
    ground = frame[-1, 0]  # bottom row looks ~28 degrees down: the ground 2 m below
    assert 0.1 < ground < 0.5
    assert ray_directions().shape == (36 * 64, 3)


def test_flying_straight_through_an_empty_course_completes_it(env):
    _, rewards, infos, term, trunc = _fly(env, ZERO, trees=[], start_y=0.0)
    completion = [i["completion"] for i in infos]
    assert term and not trunc and infos[-1]["success"] and not infos[-1]["collision"]
    assert np.all(np.diff(completion) > 0) and completion[-1] == 1.0
    assert rewards.sum() == pytest.approx(1.0)  # the hand-made reward sums to the completion
    assert abs(infos[-1]["y"]) < 0.05 and abs(infos[-1]["z"] - 2.0) < 0.05
    assert 190 <= len(rewards) <= 220  # 50 m at about 5 m/s and 20 Hz


def test_collision_with_a_tree_ends_the_episode(env):
    _, rewards, infos, term, trunc = _fly(env, ZERO, trees=[[10.0, 0.0, 0.5]], start_y=0.0)
    last = infos[-1]
    assert term and not trunc and last["collision"] and last["hit"] == "tree" and not last["success"]
    # The front rotors (0.27 m ahead of the centre) touch the trunk's face at x = 9.5.
    assert last["x"] == pytest.approx(9.5 - 0.27, abs=0.1)
    assert rewards.sum() == pytest.approx(last["completion"])
    with pytest.raises(RuntimeError):
        env.step(ZERO)


def test_full_roll_right_flies_into_the_right_wall(env):
    _, _, infos, term, _ = _fly(env, [1.0], trees=[], start_y=0.0)
    assert term and infos[-1]["hit"] == "wall" and infos[-1]["y"] < -5.0
    vy = [b["y"] - a["y"] for a, b in zip(infos, infos[1:])]
    assert min(vy) * 20 == pytest.approx(-3.0, abs=0.15)  # the documented 3 m/s at full stick


def test_time_limit_truncates():
    env = QuadrotorAvoidanceEnv(max_steps=5)
    env.reset(seed=0, options={"trees": []})
    for _ in range(5):
        *_, term, trunc, info = env.step(ZERO)
    assert trunc and not term and not info["collision"]


@pytest.mark.parametrize("bad", [[np.nan], [np.inf], [0.0, 0.0], "a"])
def test_bad_actions_are_refused_with_a_clear_error(env, bad):
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(bad)
    env.step(ZERO)  # still usable afterwards


def test_out_of_range_actions_are_clipped():
    a, b = QuadrotorAvoidanceEnv(), QuadrotorAvoidanceEnv()
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    for _ in range(5):
        oa, *_ = a.step(np.array([7.0], np.float32))
        ob, *_ = b.step(np.array([1.0], np.float32))
    np.testing.assert_array_equal(oa, ob)


def test_config_is_validated():
    with pytest.raises(ValueError):
        AvoidanceConfig(inner_updates=5)
    with pytest.raises(ValueError):
        AvoidanceConfig(tree_radius=(0.5, 0.3))
    with pytest.raises(TypeError):
        QuadrotorAvoidanceEnv(AvoidanceConfig(), n_trees=3)


def test_scripted_pilot_and_simulated_human_beat_flying_straight(env):
    seeds = dict(episodes=6, seed=500)
    straight = evaluate(env, lambda obs: ZERO, **seeds)["mean_return"]
    pilot = evaluate(env, AvoidancePilot(), **seeds)["mean_return"]
    human = evaluate(env, avoidance_human(seed=0), **seeds)["mean_return"]
    assert pilot > straight + 0.2 and pilot > 0.8
    assert human > straight + 0.1


def test_takeover_rule_sees_an_obstacle_in_the_lane(env):
    rule = AvoidanceTakeoverRule()
    obs, _ = env.reset(seed=0, options={"trees": [[7.0, 0.0, 0.4]], "start_y": 0.0})
    assert not rule.in_danger(obs, 0) and not rule.recovered(obs, 0)  # 6.4 m: inside 8, outside 5
    for _ in range(8):  # 2 m closer
        obs, *_ = env.step(ZERO)
    assert rule.in_danger(obs, 8)
    empty, _ = env.reset(seed=0, options={"trees": [], "start_y": 0.0})
    assert rule.recovered(empty, 0) and not rule.in_danger(empty, 0)
