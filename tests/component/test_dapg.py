"""DAPG learning on the lander: a smoke run of pre-training and two NPG iterations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from col_core.learn.dapg import DAPGConfig, train_dapg
from col_core.learn.demos import collect
from col_core.learn.registry import demonstrator


def test_smoke_dapg_on_lunar():
    env_id = "LunarLanderContinuous-v3"
    demos, _ = collect(gym.make(env_id), demonstrator(env_id, "clean"), 1, seed=0)
    cfg = DAPGConfig(bc_epochs=2, steps_per_iter=200, hidden=(32, 32, 32))
    rows = []
    algo, history = train_dapg(env_id, demos, cfg, seed=0, env_steps=400, eval_every=200,
                               eval_fn=lambda a: {"mean_return": 0.0, "success_rate": 0.0}, log=rows.append)
    phases = [h["phase"] for h in history]
    assert phases[:2] == ["pretrain", "after_pretraining"] and phases.count("iteration") == 2
    assert phases.count("training") == 2 and rows == history
    assert algo.act(demos.obs[0]).shape == (2,)
    assert all(np.isfinite(h["kl"]) for h in history if h["phase"] == "iteration")
