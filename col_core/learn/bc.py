"""Behaviour cloning: the seed's real-time BC and the BC baseline of the CoL chapter.

Two presets of one algorithm:
- ``BCConfig.realtime()`` (demonstrations + interventions chapter, SPEC §2): MLP 130-72-40,
  weights ~ normal, RMSProp lr 1e-4, minibatches of 64; whenever new human samples arrive it
  trains until the minibatch loss drops below 0.005 or 2000 updates have run
  (``train_until``). The seed does not name the activation; we use ReLU. The seed says
  "epochs" for the 2000; its algorithm box counts one sampled minibatch per iteration, so an
  "epoch" here is one minibatch update.
- ``BCConfig.baseline()`` (CoL chapter, SPEC §4): 3x128 ELU, MSE; Adam lr 1e-3, minibatch 64,
  ``epochs`` passes over the data (the seed does not give the optimiser or the length).

The loss is the seed's ``1/N sum_i ||pi(s_i) - a_i||^2`` (squared error summed over action
dimensions, averaged over the minibatch).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from col_core.learn.algorithm import Metrics, from_state_dict
from col_core.learn.networks import make_actor
from col_core.learn.types import Batch


@dataclass(frozen=True)
class BCConfig:
    """Behaviour cloning hyper-parameters (defaults: the seed's real-time BC)."""

    hidden: tuple[int, ...] = (130, 72, 40)
    activation: str = "relu"
    init_std: float | None = 0.1
    """Std of the normal weight initialisation (None: PyTorch's default)."""
    optimizer: str = "rmsprop"
    lr: float = 1e-4
    batch_size: int = 64
    loss_threshold: float = 0.005
    """``train_until`` stops once the minibatch loss is below this..."""
    max_updates: int = 2000
    """...or after this many minibatch updates."""
    epochs: int = 100
    """Passes over the data for ``fit`` (the baseline's offline training)."""
    obs_scaling: bool = True
    """Scale inputs by the data's mean and std (see networks.py)."""
    ensemble: int = 1
    """Networks trained independently (own initialisation, own minibatches) whose mean action
    is the policy (``EnsembleActor``); 1: one network, the seed's BC."""

    def __post_init__(self) -> None:
        if self.optimizer not in ("rmsprop", "adam"):
            raise ValueError('optimizer must be "rmsprop" or "adam"')
        if self.lr <= 0 or self.batch_size < 1 or self.max_updates < 1 or self.epochs < 1 or self.ensemble < 1:
            raise ValueError("lr > 0, batch_size, max_updates, epochs and ensemble >= 1 required")

    @classmethod
    def realtime(cls) -> BCConfig:
        return cls()

    @classmethod
    def baseline(cls) -> BCConfig:
        return cls(hidden=(128, 128, 128), activation="elu", init_std=None, optimizer="adam", lr=1e-3)


def mse(pred: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """``1/N sum_i ||pred_i - a_i||^2``."""
    return ((pred - action) ** 2).sum(dim=-1).mean()


class BC:
    """A behaviour-cloned policy: ``update(batch)``, ``train_until(sample)``, ``fit(obs, act)``."""

    def __init__(self, obs_dim: int, act_dim: int, config: BCConfig | None = None, seed: int = 0):
        self.config = config or BCConfig()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        c = self.config
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.actor = make_actor(obs_dim, act_dim, c.hidden, c.activation, c.init_std, c.ensemble)
        opt = torch.optim.RMSprop if c.optimizer == "rmsprop" else torch.optim.Adam
        self.opt = opt(self.actor.parameters(), lr=c.lr)
        self.updates = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action for one observation (float32, in [-1, 1])."""
        return self.actor.act(obs)

    def set_obs_scaling(self, mean, std) -> None:
        if self.config.obs_scaling:
            self.actor.set_obs_scaling(mean, std)

    def update(self, batch: Batch) -> Metrics:
        """One minibatch step of the MSE loss (every sample is a demonstration)."""
        loss, report = self._loss(batch.obs, batch.action)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.updates += 1
        return Metrics({"loss_bc": float(report.detach())})

    def _loss(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(the loss to step on, the loss to report): the policy's MSE; for an ensemble the
        members' own MSEs summed (each member's gradient is its own loss's), reported as their
        mean."""
        if self.config.ensemble == 1:
            loss = mse(self.actor(obs), action)
            return loss, loss
        per = ((self.actor.member_outputs(obs) - action) ** 2).sum(-1).mean(-1)
        return per.sum(), per.mean()

    def _minibatch(self, obs: torch.Tensor, act: torch.Tensor) -> Batch:
        idx = torch.as_tensor(self.rng.integers(0, len(obs), size=self.config.batch_size))
        n = len(idx)
        return Batch(obs[idx], act[idx], torch.zeros(n), obs[idx], torch.zeros(n),
                     torch.ones(n, dtype=torch.bool), torch.ones(n), idx)

    def train_until(self, obs, actions) -> dict[str, float]:
        """The seed's real-time rule: minibatches until loss < threshold or max_updates."""
        o, a = _tensors(obs, actions)
        loss, n = float("inf"), 0
        while loss >= self.config.loss_threshold and n < self.config.max_updates:
            loss = self.update(self._minibatch(o, a))["loss_bc"]
            n += 1
        return {"loss_bc": loss, "updates": n}

    def fit(self, obs, actions) -> dict[str, float]:
        """Offline training: ``epochs`` shuffled passes over the data (the BC baseline); each
        member of an ensemble takes its own shuffle."""
        o, a = _tensors(obs, actions)
        c = self.config
        members = [self.actor] if c.ensemble == 1 else list(self.actor.members)
        for _ in range(c.epochs):
            perms = [torch.as_tensor(self.rng.permutation(len(o))) for _ in members]
            for start in range(0, len(o), c.batch_size):
                loss = sum(mse(m(o[p[start : start + c.batch_size]]), a[p[start : start + c.batch_size]])
                           for m, p in zip(members, perms))
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                self.updates += 1
        with torch.no_grad():
            full = float(self._loss(o, a)[1])
        return {"loss_bc": full, "updates": self.updates}

    def state_dict(self) -> dict:
        return {"algo": "BC", "config": asdict(self.config), "obs_dim": self.obs_dim,
                "act_dim": self.act_dim, "updates": self.updates,
                "actor": self.actor.state_dict(), "opt": self.opt.state_dict()}

    @classmethod
    def from_state_dict(cls, state: dict) -> BC:
        return from_state_dict(cls, state, BCConfig)

    def load_state_dict(self, state: dict) -> None:
        if (state["obs_dim"], state["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError("checkpoint was made for other observation/action sizes")
        self.actor.load_state_dict(state["actor"])
        self.opt.load_state_dict(state["opt"])
        self.updates = int(state["updates"])


def _tensors(obs, actions):
    o = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
    if o.ndim != 2 or a.ndim != 2 or len(o) != len(a) or len(o) == 0:
        raise ValueError("need non-empty obs [N, obs_dim] and actions [N, act_dim] of equal length")
    return o, a
