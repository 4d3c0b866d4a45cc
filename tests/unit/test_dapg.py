"""DAPG: the demo-weight schedule, conjugate gradient, the NPG step's KL, one iteration on a toy batch
(the smoke run on the lander is tests/component/test_dapg.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from col_core.learn.dapg import (
    DAPG,
    DAPGConfig,
    GaussianPolicy,
    _flat,
    conjugate_gradient,
    demo_weight,
    npg_step,
    policy_kl,
)


def test_demo_weight_schedule_hand_values():
    assert demo_weight(0, 2.0) == pytest.approx(0.02)                  # 0.01 * 1 * 2
    assert demo_weight(1, 2.0) == pytest.approx(0.0198)                # 0.01 * 0.99 * 2
    assert demo_weight(10, 3.0) == pytest.approx(0.01 * 0.99 ** 10 * 3.0)
    assert demo_weight(100, 1.0) == pytest.approx(0.01 * 0.36603234127322950)
    assert demo_weight(5, 1.0, lambda0=0.1, lambda1=0.5) == pytest.approx(0.1 / 32)
    with pytest.raises(ValueError):
        demo_weight(-1, 1.0)


def test_conjugate_gradient_solves_spd_system():
    a = torch.tensor([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]], dtype=torch.float64)
    b = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    x = conjugate_gradient(lambda v: a @ v, b, iters=10)
    np.testing.assert_allclose(x.numpy(), np.linalg.solve(a.numpy(), b.numpy()), rtol=1e-8, atol=1e-10)


def _tiny_problem(seed=0):
    # float64: the Fisher of a small net is near-singular and float32 Hessian-vector products
    # are too noisy for a KL check at 1e-3
    torch.manual_seed(seed)
    pol = GaussianPolicy(3, 2, hidden=(8,), init_log_std=-0.5).double()
    obs = torch.randn(256, 3, dtype=torch.float64)
    with torch.no_grad():
        act = pol.dist(obs).sample()
    adv = torch.randn(256, dtype=torch.float64)
    return pol, obs, act, adv


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_npg_step_kl_within_target(seed):
    delta = 1e-3
    pol, obs, act, adv = _tiny_problem(seed)
    old = _flat(pol.parameters()).detach()
    new, info = npg_step(pol, obs, act, adv, obs, delta=delta, cg_iters=10, damping=1e-3)
    assert info["predicted_kl"] == pytest.approx(delta, rel=0.02)  # the normalised step hits the model's bound
    kl = policy_kl(pol, old, new, obs)  # measured after the step: the quadratic model holds
    assert 0.5 * delta < kl < 1.5 * delta


def test_npg_step_improves_surrogate():
    pol, obs, act, adv = _tiny_problem(1)
    with torch.no_grad():
        before = float((pol.log_prob(obs, act) * adv).mean())
    old = _flat(pol.parameters()).detach()
    new, _ = npg_step(pol, obs, act, adv, obs, delta=0.01)
    policy_kl(pol, old, new, obs)  # leaves the policy at the new parameters
    with torch.no_grad():
        assert float((pol.log_prob(obs, act) * adv).mean()) > before


def test_iterate_puts_demo_weight_and_steps():
    algo = DAPG(3, 2, DAPGConfig(hidden=(8,), vf_hidden=(8,), vf_epochs=1), seed=0)
    rng = np.random.default_rng(0)
    batch = {"obs": rng.normal(size=(64, 3)).astype(np.float32), "act": rng.normal(size=(64, 2)).astype(np.float32),
             "adv": rng.normal(size=64).astype(np.float32), "ret": rng.normal(size=64).astype(np.float32)}
    before = _flat(algo.policy.parameters()).detach().clone()
    info = algo.iterate(batch, rng.normal(size=(10, 3)), rng.normal(size=(10, 2)))
    adv = (batch["adv"] - batch["adv"].mean()) / (batch["adv"].std() + 1e-8)
    assert info["demo_weight"] == pytest.approx(0.01 * adv.max(), rel=1e-5)
    assert 0 < info["kl"] < 1.0 and info["predicted_kl"] == pytest.approx(0.05, rel=0.05)
    assert not torch.equal(before, _flat(algo.policy.parameters()).detach())
    assert algo.iteration == 1
    assert algo.iterate(batch, rng.normal(size=(10, 3)), rng.normal(size=(10, 2)))["demo_weight"] == \
        pytest.approx(0.01 * 0.99 * adv.max(), rel=1e-5)
