"""The Cycle-of-Learning session with simulated people (demonstrations + interventions, SPEC §2).

Sessions here use the seed's network and optimiser but cap ``train_until`` at a few updates, so
each test runs in about a second; how well the policy learns is a benchmark
(``col_core.bench.protocol``), not a test.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

import col_core.cycle as cycle
from col_core.learn.checkpoint import history_of, read_checkpoint
from col_core.cycle import session as cycle_session
from col_core.learn.history import History
from col_core.cycle import Modality, SessionConfig, evaluate_model, load_policy, run_protocol, run_session
from col_core.learn.bc import BCConfig

FAST_BC = replace(BCConfig.realtime(), max_updates=10)


def _session(**kw) -> SessionConfig:
    return SessionConfig(**{"episodes": 2, "bc": FAST_BC, **kw})


def _weights(state: dict) -> torch.Tensor:
    return torch.cat([v.flatten() for k, v in state["actor"].items() if k.startswith("net.")])


@pytest.fixture(scope="module")
def intervention():
    """An intervention session whose person is watched: every (obs, action) they control."""
    taken = []
    real = cycle_session.quadrotor_human  # the name session._new_session builds the person with

    def spied(**kw):
        human = real(**kw)
        supervise = human.supervise

        def watched(obs, agent_action):
            action, in_control = supervise(obs, agent_action)
            if in_control:
                taken.append((np.array(obs, dtype=np.float32), action.copy()))
            return action, in_control

        human.supervise = watched
        return human

    cycle_session.quadrotor_human = spied
    try:
        result = run_session(_session(condition="int", delay_compensation=0.0))
    finally:
        cycle_session.quadrotor_human = real
    return result, taken


def test_demonstration_counts_every_step():
    result = run_session(_session(condition="demo", delay_compensation=0.0))
    total = sum(r.steps for r in result.records)
    assert all(r.human_steps == r.steps and r.takeovers == 0 for r in result.records)
    assert result.human_samples == total == len(result.actions)
    assert [r.human_samples for r in result.records] == list(np.cumsum([r.steps for r in result.records]))


def test_intervention_counts_only_human_controlled_steps(intervention):
    result, taken = intervention
    total = sum(r.steps for r in result.records)
    assert 0 < result.human_samples < total
    assert result.human_samples == sum(r.human_steps for r in result.records) == len(result.actions)
    assert sum(r.takeovers for r in result.records) >= 1
    # D_H holds exactly the pairs of the steps the person controlled, in order; its inputs are
    # history features whose current part is what the person saw.
    assert len(taken) == result.human_samples
    assert result.obs.shape[1] == History(result.config.history, 15, 4).feature_dim
    np.testing.assert_array_equal(result.obs[:, :15], np.stack([o for o, _ in taken]))
    np.testing.assert_array_equal(result.actions, np.stack([a for _, a in taken]))


@pytest.mark.parametrize("condition", ["demo", "int"])
def test_delay_compensation_pairs_each_step_with_the_persons_answer_d_steps_later(condition):
    """D_H = the features of step t and the person's action of step t + 3 (0.3 s at 10.5 Hz),
    within the person's stretches (learn/delay.py); the cost still counts every human step."""
    from col_core.learn.delay import shifted_pairs

    result = run_session(_session(condition=condition, delay_compensation=0.3))
    traj = result.trajectory
    src, dst = shifted_pairs(traj.episode, traj.human, 3)
    assert len(src) > 0
    np.testing.assert_array_equal(result.obs, traj.obs[src])
    np.testing.assert_array_equal(result.actions, traj.action[dst])
    assert result.human_samples == int(traj.human.sum()) == sum(r.human_steps for r in result.records)
    assert len(result.actions) < result.human_samples  # the last 3 steps of each stretch wait for an answer
    with pytest.raises(ValueError):
        SessionConfig(delay_compensation=-0.1)


def test_col_demonstrates_then_intervenes():
    assert cycle.schedule("col", 5) == [Modality.DEMONSTRATION] * 2 + [Modality.INTERVENTION] * 3
    result = run_session(_session(condition="col", episodes=4))
    assert [r.modality for r in result.records] == [Modality.DEMONSTRATION] * 2 + [Modality.INTERVENTION] * 2
    assert all(r.human_steps == r.steps for r in result.records[:2])
    assert all(r.human_steps <= r.steps for r in result.records[2:])


def test_a_model_is_saved_per_episode(tmp_path):
    result = run_session(_session(condition="demo", episodes=3, save_dir=str(tmp_path)))
    assert len(result.models) == 3
    files = sorted(p.name for p in tmp_path.glob("episode_*.pt"))
    assert files == ["episode_000.pt", "episode_001.pt", "episode_002.pt"]
    loaded = read_checkpoint(tmp_path / "episode_002.pt")  # the one format, weights only
    torch.testing.assert_close(_weights(loaded), _weights(result.final_model))
    assert history_of(loaded).k == result.config.history
    with np.load(tmp_path / "human_data.npz") as data:
        assert data["obs"].shape == (len(result.actions), History(result.config.history, 15, 4).feature_dim)


def test_policy_changes_after_each_update():
    result = run_session(_session(condition="demo", episodes=2))
    first, second = result.models
    assert 0 < first["updates"] < second["updates"]
    assert not torch.equal(_weights(first), _weights(second))  # snapshots are copies, not views
    # Scaling is fixed from the first data on (obs has pixel values near 160, metres near 4).
    torch.testing.assert_close(first["actor"]["obs_mean"], second["actor"]["obs_mean"])
    assert first["actor"]["obs_mean"][12] > 10
    obs = result.obs[:5]
    a0 = np.stack([load_policy(first).act(o) for o in obs])
    a1 = np.stack([load_policy(second).act(o) for o in obs])
    assert not np.allclose(a0, a1)


def test_session_is_deterministic_for_a_seed(intervention):
    result, _ = intervention
    again = run_session(_session(condition="int", delay_compensation=0.0))
    assert again.records == result.records
    torch.testing.assert_close(_weights(again.final_model), _weights(result.final_model), rtol=0, atol=0)
    other = run_session(_session(condition="int", participant=1, delay_compensation=0.0))
    assert other.records != result.records


def test_episode_rule_updates_once_per_episode():
    result = run_session(_session(condition="int", episodes=2, update_rule="episode"))
    assert all(r.updates == (1 if r.human_steps else 0) for r in result.records)


def test_evaluate_model_reports_completion():
    model = run_session(_session(condition="demo", episodes=1)).final_model
    first, again = evaluate_model(model, episodes=3), evaluate_model(model, episodes=3)
    assert 0.0 <= first["completion"] <= 100.0 and first["episodes"] == 3
    assert first["completion"] == again["completion"]
    np.testing.assert_array_equal(first["returns"], again["returns"])


def test_tiny_protocol_runs_end_to_end():
    rows = run_protocol(participants=1, episode_counts=(2,), eval_episodes=5, bc=FAST_BC)
    assert [(r.condition, r.episodes) for r in rows] == [("demo", 2), ("int", 2), ("col", 2)]
    for r in rows:
        assert len(r.completion) == len(r.samples) == 1
        assert 0.0 <= r.completion_mean <= 100.0 and r.completion_se == 0.0
        assert r.samples_mean == r.samples[0] > 0


def test_later_modalities_are_seams():
    s = cycle._new_session(_session())
    obs, _ = s.env.reset(seed=0)
    for modality in (Modality.EVALUATION, Modality.RL):
        with pytest.raises(NotImplementedError, match="later CoL stages"):
            cycle._control(s, modality, obs)


def test_protocol_in_worker_processes_matches_one_process():
    kw = dict(participants=1, episode_counts=(1,), conditions=("demo", "int"), eval_episodes=2, bc=FAST_BC)
    assert run_protocol(workers=2, **kw) == run_protocol(workers=1, **kw)
