"""The worker's checkpoints and input scaling: a published file loads or is refused with a clear
error, and rescaling the actor's inputs keeps its policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.worker import CheckpointError, load_checkpoint, rescale_inputs
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import save_checkpoint
from col_core.learn.history import History, HistoryMismatch
from col_core.learn.networks import Actor
from tests.helpers import worker_checkpoint


def test_load_checkpoint_refuses_bad_files(tmp_path):
    good = tmp_path / "v3.pt"
    save_checkpoint(good, worker_checkpoint())
    actor, meta = load_checkpoint(good)
    assert isinstance(actor, Actor) and meta["version"] == 3 and "opt" not in meta
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(garbage)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(truncated)
    other = tmp_path / "other.pt"
    save_checkpoint(other, worker_checkpoint(obs_dim=8, act_dim=2))
    with pytest.raises(HistoryMismatch, match="obs 8, actions 2"):
        load_checkpoint(other, History(0, 15, 4))
    assert load_checkpoint(good, History(0, 15, 4))[1]["history"] == History(0, 15, 4)
    with pytest.raises(HistoryMismatch, match="k=0"):
        load_checkpoint(good, History(1, 15, 4))
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_rescaling_the_inputs_keeps_the_policy():
    actor = BC(15, 4, BCConfig.realtime()).actor
    rng = np.random.default_rng(0)
    actor.set_obs_scaling(rng.normal(size=15), rng.uniform(0.5, 2, 15))
    obs = torch.as_tensor(rng.normal(size=(32, 15)) * 3, dtype=torch.float32)
    with torch.no_grad():
        before = actor(obs)
        rescale_inputs(actor, rng.normal(size=15), rng.uniform(0.1, 5, 15))
        after = actor(obs)
    assert torch.allclose(before, after, atol=1e-5)
    assert not torch.allclose(actor.obs_std, torch.ones(15))
