"""The CoL actor-critic (SPEC §4): combined BC + RL loss, pre-training, soft target updates.

``CoL.update(batch)`` is one gradient step of the combined loss on both networks (separate
Adam optimisers, actor lr 1e-3 and critic lr 1e-4 by default) followed by the Polyak update of
the target networks. Which batch it gets (expert-only during pre-training, the 25/75 mix after)
is the trainer's business (``col_core.learn.trainer``), as are roll-outs and buffers.

Deviations and choices, each a documented option:
- ``tau`` is not given in the seed: 0.005.
- ``q_scale="mean_abs"`` (off by default): divides the actor's Q term by its mean magnitude, a
  remedy for the -Q term swamping the BC term (see docs/learning.md).
- ``obs_scaling`` (on by default): inputs scaled by the expert data's mean and std.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from col_core.learn.algorithm import Metrics, from_state_dict
from col_core.learn.losses import LossWeights, col_loss
from col_core.learn.networks import Actor, make_critic
from col_core.learn.types import Batch


@dataclass(frozen=True)
class CoLConfig:
    """Hyper-parameters of the CoL actor-critic (SPEC §4 defaults)."""

    weights: LossWeights = field(default_factory=LossWeights)
    """The five loss weights; all 1.0 / 1e-5 as in the seed."""
    batch_size: int = 512
    actor_lr: float = 1e-3
    critic_lr: float = 1e-4
    gamma: float = 0.99
    tau: float = 0.005
    """Polyak factor of the soft target updates (not in the seed; our choice)."""
    hidden: tuple[int, ...] = (128, 128, 128)
    activation: str = "elu"
    buffer_size: int = 500_000
    """Capacity of the FIFO agent buffer."""
    expert_fraction: float = 0.25
    """Share of each batch drawn from the permanent expert buffer after pre-training."""
    pretrain_steps: int = 20_000
    """Updates on expert data only before the first roll-out (0 = CoL-PT)."""
    prioritized: bool = False
    """One prioritized replay buffer for expert and agent data instead of the fixed ratio (CoL+PER)."""
    q_scale: str = "none"
    """"none" (the seed's loss) or "mean_abs" (actor Q term normalised by its mean |Q|)."""
    obs_scaling: bool = True
    """Scale network inputs by the expert data's mean and standard deviation."""
    pretrain_loss: str = "col"
    """"col": the combined loss in pre-training (the seed's CoL); "bc": BC regression only
    (BC+DDPG); "bc+q1": the actor learns by BC only while the critic learns L_Q1 (a remedy: the
    actor does not chase a critic that has only seen expert actions)."""
    noise: str = "ou"
    """Exploration noise on roll-outs: "ou" (theta 0.15, sigma 0.2), "gaussian" or "none"."""
    noise_sigma: float = 0.2
    grad_clip: float | None = None
    """Clip the global gradient norm (None: no clipping, as in the seed)."""
    critic_ensemble: int = 1
    """Critics learning side by side (1: the seed's one critic). With more, the TD target is the
    minimum over ``target_subset`` random target members and the actor follows their mean: RLPD
    / REDQ, which keeps Q from over-estimating when each sample is used for many updates."""
    critic_layer_norm: bool = False
    """LayerNorm on the critic's hidden layers (RLPD)."""
    target_subset: int = 2
    """Target members the TD target takes the minimum over (only with ``critic_ensemble`` > 1)."""

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.buffer_size < 1 or self.pretrain_steps < 0:
            raise ValueError("batch_size and buffer_size must be >= 1, pretrain_steps >= 0")
        if not 0.0 <= self.expert_fraction <= 1.0:
            raise ValueError("expert_fraction must be in [0, 1]")
        if not 0.0 < self.tau <= 1.0 or not 0.0 <= self.gamma <= 1.0:
            raise ValueError("tau in (0, 1] and gamma in [0, 1] required")
        if self.actor_lr <= 0 or self.critic_lr <= 0:
            raise ValueError("learning rates must be > 0")
        if self.q_scale not in ("none", "mean_abs") or self.pretrain_loss not in ("col", "bc", "bc+q1"):
            raise ValueError('q_scale must be "none" or "mean_abs"; pretrain_loss "col", "bc" or "bc+q1"')
        if self.noise not in ("ou", "gaussian", "none"):
            raise ValueError('noise must be "ou", "gaussian" or "none"')
        if self.critic_ensemble < 1 or self.target_subset < 1 or (
                self.critic_ensemble > 1 and self.target_subset > self.critic_ensemble):
            raise ValueError("critic_ensemble >= 1 and 1 <= target_subset <= critic_ensemble required")


class CoL:
    """Actor, critic, their targets and optimisers; ``update(batch) -> metrics``."""

    config_cls = CoLConfig

    def __init__(self, obs_dim: int, act_dim: int, config: CoLConfig | None = None, seed: int = 0):
        self.config = config or self.config_cls()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        torch.manual_seed(seed)
        c = self.config
        self.actor = Actor(obs_dim, act_dim, c.hidden, c.activation)
        self.critic = make_critic(obs_dim, act_dim, c.hidden, c.activation, c.critic_ensemble, c.critic_layer_norm,
                                  c.target_subset)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr)
        self.updates = 0
        w = c.weights
        self._pretrain_weights = {
            "col": w,
            "bc": LossWeights(bc=w.bc or 1.0, actor=0.0, q1=0.0, l2_critic=0.0, l2_actor=w.l2_actor),
            "bc+q1": LossWeights(bc=w.bc or 1.0, actor=0.0, q1=w.q1, l2_critic=w.l2_critic, l2_actor=w.l2_actor),
        }[c.pretrain_loss]

    # ------------------------------------------------------------------ acting
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action for one observation (float32, in [-1, 1])."""
        return self.actor.act(obs)

    def set_obs_scaling(self, mean, std) -> None:
        """Fix the input scaling of all four networks (from the expert data)."""
        if self.config.obs_scaling:
            for net in (self.actor, self.critic, self.actor_target, self.critic_target):
                net.set_obs_scaling(mean, std)

    # ------------------------------------------------------------------ learning
    def update(self, batch: Batch, pretraining: bool = False) -> Metrics:
        """One gradient step on ``batch`` and a soft target update; returns the float metrics,
        with the batch's per-sample TD errors (``Metrics.td_errors``, for prioritised replay)."""
        c = self.config
        weights = self._pretrain_weights if pretraining else c.weights
        loss, metrics, td = col_loss(self.actor, self.critic, self.actor_target, self.critic_target,
                                     batch, weights, c.gamma, c.q_scale)
        self.actor_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        if c.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), c.grad_clip)
            torch.nn.utils.clip_grad_norm_(self.critic.parameters(), c.grad_clip)
        self.actor_opt.step()
        self.critic_opt.step()
        self._soft_update()
        self.updates += 1
        keys = list(metrics)
        return Metrics(dict(zip(keys, torch.stack([metrics[k] for k in keys]).tolist())), td_errors=td.detach())

    @torch.no_grad()
    def _soft_update(self) -> None:
        tau = self.config.tau
        for net, target in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
            t_params = list(target.parameters())
            torch._foreach_mul_(t_params, 1.0 - tau)
            torch._foreach_add_(t_params, list(net.parameters()), alpha=tau)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "algo": type(self).__name__, "config": asdict(self.config), "obs_dim": self.obs_dim,
            "act_dim": self.act_dim, "updates": self.updates,
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(), "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
        }

    @classmethod
    def from_state_dict(cls, state: dict) -> CoL:
        return from_state_dict(cls, state, cls.config_cls)

    def load_state_dict(self, state: dict) -> None:
        if (state["obs_dim"], state["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError("checkpoint was made for other observation/action sizes")
        for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.updates = int(state["updates"])
