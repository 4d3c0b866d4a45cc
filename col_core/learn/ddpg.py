"""DDPG baseline (SPEC §4): the CoL actor-critic without BC, with the original DDPG settings.

Lillicrap et al.'s hyper-parameters as the seed used them: 400-300 units (ReLU), Adam with
actor lr 1e-4 and critic lr 1e-3, batch 64, buffer 1e6, gamma 0.99, OU exploration noise
(theta 0.15, sigma 0.2; the seed writes "mean 0.15", which we read as theta). No expert data,
no pre-training. The loss is CoL's with ``l_BC = 0`` (the seed's Eq. for L_DDPG).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from col_core.learn.col import CoL, CoLConfig
from col_core.learn.losses import LossWeights


@dataclass(frozen=True)
class DDPGConfig(CoLConfig):
    """CoL's config with DDPG's defaults."""

    weights: LossWeights = field(default_factory=lambda: LossWeights(bc=0.0))
    batch_size: int = 64
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    hidden: tuple[int, ...] = (400, 300)
    activation: str = "relu"
    buffer_size: int = 1_000_000
    expert_fraction: float = 0.0
    pretrain_steps: int = 0
    obs_scaling: bool = False
    """No expert data to take statistics from."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.weights.bc != 0.0:
            raise ValueError("DDPG has no BC term: weights.bc must be 0")

    @classmethod
    def morphing_wing(cls) -> DDPGConfig:
        """The seed's morphing-wing chapter (Table "Hyperparameter values used for DDPG
        algorithm"): tau 0.001, actor lr 1e-4, critic lr 1e-3, buffer 1e5, batch 64, gamma 0.99;
        used there on the pendulum variants and on the wing alike (SPEC §8).

        The table's "Target Update Rate (Episodes) 100" is not kept: the seed's own description
        of tau ("a relaxation factor for the copied network parameters") is DDPG's soft update,
        which ``CoL.update`` applies after every gradient step, as Lillicrap et al. do. The
        network sizes are not in the chapter's text (its figure is lost): DDPG's 400-300.
        """
        return cls(tau=0.001, actor_lr=1e-4, critic_lr=1e-3, buffer_size=100_000, batch_size=64, gamma=0.99)


class DDPG(CoL):
    """DDPG: ``update(batch)`` is CoL's with the BC weight at zero."""

    config_cls = DDPGConfig
