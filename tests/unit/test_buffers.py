"""Replay buffers (SPEC §4): FIFO agent buffer, permanent expert buffer, the 25/75 mixer and PER."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from col_core.learn.buffers import ExpertBuffer, MixedSampler, ReplayBuffer
from col_core.learn.prioritized import PrioritizedReplay, SumTree
from col_core.learn.types import Batch

OBS, ACT = 3, 2


def _transitions(n, start=0, obs_dim=OBS, act_dim=ACT):
    """n transitions whose every field encodes its sequence number k = start..start+n-1."""
    k = np.arange(start, start + n, dtype=np.float32)
    obs = np.repeat(k[:, None], obs_dim, axis=1)
    return obs, np.repeat(-k[:, None], act_dim, axis=1), k * 10, obs + 0.5, (k % 2 == 0).astype(np.float32)


def _ids(buf):
    """Sequence numbers stored in the filled slots, in slot order."""
    return buf.sample_indices(np.arange(len(buf))).obs[:, 0].numpy()


# ----------------------------------------------------------------------------- ReplayBuffer


def test_fifo_wraparound_keeps_the_newest_exactly():
    buf = ReplayBuffer(5, OBS, ACT, seed=0)
    buf.add_batch(*_transitions(3))
    assert len(buf) == 3 and list(_ids(buf)) == [0, 1, 2]
    buf.add_batch(*_transitions(4, start=3))  # 7 added to a ring of 5: slots hold 5, 6, 2, 3, 4
    assert len(buf) == 5
    assert list(_ids(buf)) == [5, 6, 2, 3, 4]
    b = buf.sample_indices([0, 1])
    np.testing.assert_array_equal(b.action.numpy(), [[-5, -5], [-6, -6]])
    np.testing.assert_array_equal(b.reward.numpy(), [50, 60])
    np.testing.assert_array_equal(b.next_obs.numpy(), np.full((2, OBS), [[5.5], [6.5]]))
    np.testing.assert_array_equal(b.done.numpy(), [0, 1])
    np.testing.assert_array_equal(b.indices.numpy(), [0, 1])
    assert not b.is_expert.any() and torch.all(b.weights == 1)


def test_add_batch_larger_than_capacity_keeps_the_newest():
    buf = ReplayBuffer(4, OBS, ACT)
    buf.add_batch(*_transitions(1))
    buf.add_batch(*_transitions(10, start=1))  # 1..10, the newest four are 7..10
    assert len(buf) == 4 and sorted(_ids(buf)) == [7, 8, 9, 10]
    buf.add(*(x[0] for x in _transitions(1, start=11)))  # 11 replaces the oldest (7)
    assert sorted(_ids(buf)) == [8, 9, 10, 11]


def test_add_batch_equals_repeated_add():
    a, b = ReplayBuffer(7, OBS, ACT), ReplayBuffer(7, OBS, ACT)
    data = _transitions(17)
    for chunk in (slice(0, 5), slice(5, 6), slice(6, 17)):
        a.add_batch(*(x[chunk] for x in data))
    for i in range(17):
        b.add(*(x[i] for x in data))
    assert len(a) == len(b) == 7
    for fa, fb in zip(a.sample_indices(np.arange(7)), b.sample_indices(np.arange(7))):
        assert torch.equal(fa, fb)
    assert a.state_dict()["ptr"] == b.state_dict()["ptr"] == 17 % 7


def test_capacity_respected_and_sampling_stays_in_range():
    buf = ReplayBuffer(50, OBS, ACT, seed=1)
    for start in range(0, 300, 37):
        buf.add_batch(*_transitions(37, start=start))
        assert len(buf) <= 50 and buf.capacity == 50
    batch = buf.sample(1000)
    assert isinstance(batch, Batch) and batch.obs.shape == (1000, OBS)
    assert set(batch.obs[:, 0].tolist()) <= set(range(333 - 50, 333))
    assert batch.indices.min() >= 0 and batch.indices.max() < 50


def test_expert_flag_on_replay_buffer():
    buf = ReplayBuffer(8, OBS, ACT, expert=True)
    buf.add_batch(*_transitions(3))
    assert buf.sample(16).is_expert.all()


def test_sampling_is_deterministic_for_a_seed():
    def draw(seed):
        buf = ReplayBuffer(100, OBS, ACT, seed=seed)
        buf.add_batch(*_transitions(100))
        return buf.sample(64).indices

    assert torch.equal(draw(3), draw(3))
    assert not torch.equal(draw(3), draw(4))


def test_state_dict_round_trip_resumes_the_same_stream():
    buf = ReplayBuffer(6, OBS, ACT, seed=5)
    buf.add_batch(*_transitions(9))
    buf.sample(3)
    state = buf.state_dict()
    other = ReplayBuffer(6, OBS, ACT, seed=99)
    other.load_state_dict(state)
    assert len(other) == 6 and list(_ids(other)) == list(_ids(buf))
    assert torch.equal(other.sample(20).indices, buf.sample(20).indices)
    other.add_batch(*_transitions(1, start=9))
    buf.add_batch(*_transitions(1, start=9))
    assert list(_ids(other)) == list(_ids(buf))
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(7, OBS, ACT).load_state_dict(state)


@pytest.mark.parametrize("bad", [
    dict(obs=np.zeros((2, OBS + 1))),
    dict(action=np.zeros((2, ACT + 1))),
    dict(reward=np.zeros(3)),
    dict(next_obs=np.zeros((3, OBS))),
    dict(obs=np.array([[np.nan] * OBS] * 2)),
    dict(action=np.array([[0.0, np.inf]] * 2)),
    dict(done=np.array([0.0, 0.5])),
])
def test_bad_input_is_rejected(bad):
    data = dict(zip(("obs", "action", "reward", "next_obs", "done"), _transitions(2)))
    data.update(bad)
    for buf in (ReplayBuffer(4, OBS, ACT), ExpertBuffer(OBS, ACT), PrioritizedReplay(4, OBS, ACT)):
        with pytest.raises(ValueError):
            buf.add_batch(**data)
        assert len(buf) == 0


def test_bad_construction_and_empty_sampling_are_rejected():
    for cap in (0, -3, 2.5, True, "10"):
        with pytest.raises(ValueError, match="capacity"):
            ReplayBuffer(cap, OBS, ACT)
    assert ReplayBuffer(5e5, OBS, ACT).capacity == 500_000  # a config's float literal is fine
    with pytest.raises(ValueError, match="capacity"):
        PrioritizedReplay(0, OBS, ACT)
    with pytest.raises(ValueError, match="obs_dim"):
        ExpertBuffer(0, ACT)
    for buf in (ReplayBuffer(4, OBS, ACT), ExpertBuffer(OBS, ACT), PrioritizedReplay(4, OBS, ACT)):
        with pytest.raises(ValueError, match="empty"):
            buf.sample(1)
        buf.add_batch(*_transitions(2))
        with pytest.raises(ValueError, match="n must"):
            buf.sample(0)
        with pytest.raises(ValueError, match="indices"):
            buf.sample_indices([2])
    with pytest.raises(ValueError, match="obs must have shape"):
        ReplayBuffer(4, OBS, ACT).add(np.zeros(OBS + 1), np.zeros(ACT), 0.0, np.zeros(OBS), False)


# ----------------------------------------------------------------------------- ExpertBuffer


def test_expert_buffer_never_evicts_and_grows():
    buf = ExpertBuffer(OBS, ACT, seed=0, initial_capacity=4)
    buf.add_batch(*_transitions(3))
    for i in range(3, 10):
        buf.add(*(x[0] for x in _transitions(1, start=i)))
    buf.add_batch(*_transitions(90, start=10))
    assert len(buf) == 100 and buf.capacity == 128  # 4 doubled five times
    assert list(_ids(buf)) == list(range(100))
    assert buf.sample(256).is_expert.all()


def test_expert_buffer_state_dict_round_trip():
    buf = ExpertBuffer(OBS, ACT, seed=2, initial_capacity=2)
    buf.add_batch(*_transitions(13))
    other = ExpertBuffer(OBS, ACT, initial_capacity=2)
    other.load_state_dict(buf.state_dict())
    assert len(other) == 13 and list(_ids(other)) == list(range(13))
    assert torch.equal(other.sample(32).obs, buf.sample(32).obs)


# ----------------------------------------------------------------------------- MixedSampler


def _filled(n_expert, n_agent):
    expert, agent = ExpertBuffer(OBS, ACT, seed=0), ReplayBuffer(1000, OBS, ACT, seed=1)
    if n_expert:
        expert.add_batch(*_transitions(n_expert, start=1))  # obs > 0 marks expert origin
    if n_agent:
        agent.add_batch(*_transitions(n_agent, start=-n_agent))  # obs < 0 marks agent origin
    return expert, agent


def test_mixed_sampler_exact_counts_and_flags():
    batch = MixedSampler(*_filled(50, 500), expert_fraction=0.25).sample(512)
    assert batch.obs.shape == (512, OBS)
    assert int(batch.is_expert.sum()) == 128 and int((~batch.is_expert).sum()) == 384
    assert torch.equal(batch.is_expert, batch.obs[:, 0] > 0)  # flags match origin
    assert all(f.shape[0] == 512 for f in batch)


def test_mixed_sampler_extreme_fractions():
    expert, agent = _filled(10, 10)
    assert MixedSampler(expert, agent, 1.0).sample(64).is_expert.all()
    assert not MixedSampler(expert, agent, 0.0).sample(64).is_expert.any()
    assert not MixedSampler(ExpertBuffer(OBS, ACT), agent, 0.0).sample(8).is_expert.any()  # empty R_E unused


@pytest.mark.parametrize("fraction", [-0.01, 1.01, float("nan")])
def test_mixed_sampler_rejects_bad_fraction(fraction):
    with pytest.raises(ValueError, match="expert_fraction"):
        MixedSampler(*_filled(1, 1), expert_fraction=fraction)


def test_mixed_sampler_pretraining_fallback_and_empty_buffers():
    expert, agent = _filled(20, 0)
    batch = MixedSampler(expert, agent).sample(512)  # pre-training: R_E only
    assert batch.obs.shape[0] == 512 and batch.is_expert.all()
    with pytest.raises(ValueError, match="empty ReplayBuffer"):
        MixedSampler(expert, agent, fallback_to_expert=False).sample(512)
    with pytest.raises(ValueError, match="empty ExpertBuffer"):
        MixedSampler(*_filled(0, 20)).sample(512)


def test_mixed_sampler_is_deterministic_for_seeds():
    a, b = MixedSampler(*_filled(30, 300)).sample(100), MixedSampler(*_filled(30, 300)).sample(100)
    assert all(torch.equal(x, y) for x, y in zip(a, b))


# ----------------------------------------------------------------------------- SumTree / PER


def test_sum_tree_total_and_nodes_after_random_updates():
    rng = np.random.default_rng(0)
    tree = SumTree(37)  # not a power of two: padding leaves must stay zero
    ref = np.zeros(37)
    for _ in range(200):
        idx = rng.integers(0, 37, rng.integers(1, 20))  # repeats included: the last value wins
        vals = rng.random(idx.size) * 10
        tree.update(idx, vals)
        for i, v in zip(idx, vals):
            ref[i] = v
    np.testing.assert_allclose(tree.leaves(), ref)
    assert tree.total == pytest.approx(ref.sum(), rel=1e-12)
    t, p = tree._tree, tree._n_leaves
    np.testing.assert_allclose(t[1:p], t[2:2 * p:2] + t[3:2 * p:2], rtol=1e-12)  # every parent = its children
    rebuilt = SumTree(37)
    rebuilt.set_all(ref)
    np.testing.assert_allclose(rebuilt._tree, t, rtol=1e-12)


def test_sum_tree_find_never_lands_on_empty_leaves():
    tree = SumTree(10)
    tree.update([0, 3, 5], [1.0, 2.0, 3.0])
    u = np.array([0.0, 0.999, 1.0, 2.5, 3.0, 5.99, 6.0, 7.0])  # including the total and beyond
    np.testing.assert_array_equal(tree.find(u), [0, 0, 3, 3, 5, 5, 5, 5])


def _per(capacity=8, seed=0, **kw):
    return PrioritizedReplay(capacity, OBS, ACT, seed=seed, **kw)


def test_per_frequencies_proportional_to_priority_alpha():
    per = _per(8)
    per.add_batch(*_transitions(8))
    td = np.array([0.1, 0.5, 1.0, 2.0, 4.0, 0.0, 3.0, 8.0])
    per.update_priorities(np.arange(8), td)
    expected = (np.abs(td) + per.eps) ** 0.6
    expected /= expected.sum()
    counts = np.zeros(8)
    n_batches = 400
    for _ in range(n_batches):  # 204,800 samples, drawn as the trainer draws them
        counts += np.bincount(per.sample(512).indices.numpy(), minlength=8)
    total = counts.sum()
    chi2 = ((counts - total * expected) ** 2 / (total * expected)).sum()
    assert chi2 < 24.3  # chi-square, 7 dof, p = 0.001 (stratification only lowers the spread)
    np.testing.assert_allclose(counts / total, expected, atol=3e-3)


def test_per_importance_weights_match_formula():
    per = _per(4, beta0=0.5)
    per.add_batch(*_transitions(4))
    td = np.array([1.0, 2.0, 3.0, 6.0])
    per.update_priorities([0, 1, 2, 3], td)
    p = (td + 1e-6) ** 0.6
    prob = p / p.sum()
    for beta in (0.5, 1.0):
        per.beta = beta
        batch = per.sample(64)
        idx = batch.indices.numpy()
        w = (4 * prob[idx]) ** -beta
        np.testing.assert_allclose(batch.weights.numpy(), w / w.max(), rtol=1e-5)
        assert batch.weights.max() == 1.0
    # slot 0 (lowest priority) gets the largest weight when drawn
    full = (4 * prob) ** -1.0
    assert np.argmax(full) == 0
    per.anneal(0.5)
    assert per.beta == pytest.approx(0.75)
    per.anneal(2.0)
    assert per.beta == 1.0
    with pytest.raises(ValueError, match="beta"):
        per.beta = 1.5


def test_per_expert_slots_survive_agent_wraparound():
    per = _per(10)
    per.add_batch(*_transitions(3, start=100), expert=True)
    for start in range(0, 25, 4):  # 28 agent transitions through a 7-slot ring
        per.add_batch(*_transitions(4, start=start))
    assert len(per) == 10 and per.n_expert == 3
    ids = _ids(per)
    assert list(ids[:3]) == [100, 101, 102]
    assert sorted(ids[3:]) == list(range(21, 28))  # the newest 7 agent transitions
    batch = per.sample(500)
    assert torch.equal(batch.is_expert, batch.obs[:, 0] >= 100)
    assert batch.is_expert.any() and (~batch.is_expert).any()


def test_per_add_batch_equals_repeated_add():
    a, b = _per(9), _per(9)
    for per in (a, b):
        per.add_batch(*_transitions(2, start=100), expert=True)
    data = _transitions(20)
    a.add_batch(*(x[:3] for x in data))
    a.add_batch(*(x[3:] for x in data))  # 17 through a 7-slot ring at once
    for i in range(20):
        b.add(*(x[i] for x in data))
    assert list(_ids(a)) == list(_ids(b))
    assert torch.equal(a.sample(50).indices, b.sample(50).indices)


def test_per_interventions_extend_the_expert_region():
    per = _per(10)
    per.add_batch(*_transitions(2, start=100), expert=True)
    per.add_batch(*_transitions(10))  # ring of 8 holds 2..9, slot 2 holds 8 (newest), slot 4 holds 2 (oldest)
    per.add(*(x[0] for x in _transitions(1, start=102)), expert=True)  # takes slot 2, displacing agent 8
    assert per.n_expert == 3 and len(per) == 10
    assert list(_ids(per)[:3]) == [100, 101, 102]
    per.add_batch(*_transitions(1, start=10))  # FIFO continues: replaces the oldest (2, slot 4)
    ids = list(_ids(per))
    assert ids[:3] == [100, 101, 102] and sorted(ids[3:]) == [3, 4, 5, 6, 7, 9, 10]
    with pytest.raises(ValueError, match="no room"):
        per.add_batch(*_transitions(7, start=200), expert=True)


def test_per_expert_bonus_and_new_transitions_get_max_priority():
    per = _per(8, alpha=1.0)
    per.add_batch(*_transitions(2), expert=True)
    per.add_batch(*_transitions(2, start=2))
    np.testing.assert_allclose(per.priorities(), 1.0)  # initial max priority
    per.update_priorities([0, 2], [0.5, -3.0])
    np.testing.assert_allclose(per.priorities(), [0.5 + 1e-6 + 1.0, 1.0, 3.0 + 1e-6, 1.0])
    per.add_batch(*_transitions(1, start=4))
    assert per.priorities()[-1] == pytest.approx(3.0 + 1e-6)


def test_update_priorities_changes_subsequent_sampling():
    per = _per(6)
    per.add_batch(*_transitions(6))
    before = np.bincount(per.sample(6000).indices.numpy(), minlength=6)
    assert before.min() > 800  # all at max priority: near uniform
    per.update_priorities(torch.arange(6), torch.tensor([[0.01]] * 5 + [[100.0]]))  # critic-shaped [B, 1]
    after = np.bincount(per.sample(6000).indices.numpy(), minlength=6)
    assert after[5] > 0.85 * 6000
    with pytest.raises(ValueError, match="td_errors"):
        per.update_priorities([0, 1], [1.0])
    with pytest.raises(ValueError, match="NaN"):
        per.update_priorities([0], [np.nan])
    with pytest.raises(ValueError, match="indices"):
        per.update_priorities([6], [1.0])


def test_per_determinism_and_state_dict_round_trip():
    def build(seed):
        per = _per(12, seed=seed)
        per.add_batch(*_transitions(2, start=100), expert=True)
        per.add_batch(*_transitions(15))
        per.update_priorities(np.arange(12), np.linspace(0, 3, 12))
        return per

    a, b = build(7), build(7)
    assert torch.equal(a.sample(64).indices, b.sample(64).indices)
    assert not torch.equal(build(8).sample(64).indices, a.sample(64).indices)
    a.anneal(0.3)
    restored = _per(12, seed=0)
    restored.load_state_dict(a.state_dict())
    assert restored.beta == a.beta and restored.n_expert == 2 and len(restored) == 12
    np.testing.assert_allclose(restored.priorities(), a.priorities())
    for x, y in zip(restored.sample(64), a.sample(64)):
        assert torch.equal(x, y)
    restored.add_batch(*_transitions(1, start=50))
    a.add_batch(*_transitions(1, start=50))
    assert list(_ids(restored)) == list(_ids(a))


# ----------------------------------------------------------------------------- timing (reported, not asserted)


def _median_ms(fn, reps=50):
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def test_sampling_timing_batch_512_from_5e5(capsys):
    n, obs_dim, act_dim = 500_000, 8, 2  # Lunar sizes, SPEC memory 5e5, batch 512
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((n, obs_dim), dtype=np.float32)
    data = (obs, rng.standard_normal((n, act_dim), dtype=np.float32), rng.standard_normal(n, dtype=np.float32),
            obs, np.zeros(n, np.float32))
    uni = ReplayBuffer(n, obs_dim, act_dim, seed=0)
    uni.add_batch(*data)
    per = PrioritizedReplay(n, obs_dim, act_dim, seed=0)
    per.add_batch(*(x[:5000] for x in data), expert=True)
    per.add_batch(*(x[5000:] for x in data))
    per.update_priorities(np.arange(n), rng.exponential(size=n))
    td = rng.exponential(size=512)
    t_uni = _median_ms(lambda: uni.sample(512))
    t_per = _median_ms(lambda: per.sample(512))
    t_upd = _median_ms(lambda: per.update_priorities(per.sample(512).indices, td)) - t_per
    with capsys.disabled():
        print(f"\n[timing] batch 512 from 5e5: uniform {t_uni:.3f} ms, PER sample {t_per:.3f} ms, "
              f"PER update_priorities {t_upd:.3f} ms")
    assert len(uni) == len(per) == n
