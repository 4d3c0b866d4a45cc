"""Names of algorithms (the seed's method table) and of each env's demonstrators.

| name      | pre-training loss        | training loss            | buffer        |
|-----------|--------------------------|--------------------------|---------------|
| col       | L_Q1 + L_A + L_BC        | L_Q1 + L_A + L_BC        | fixed 25/75   |
| col-pt    | none                     | L_Q1 + L_A + L_BC        | fixed 25/75   |
| col+per   | L_Q1 + L_A + L_BC        | L_Q1 + L_A + L_BC        | prioritized   |
| col-bc    | L_Q1 + L_A               | L_Q1 + L_A               | fixed 25/75   |
| bc+ddpg   | L_BC                     | L_Q1 + L_A               | uniform       |
| ddpg      | none                     | L_Q1 + L_A (DDPG nets)   | uniform       |
| bc        | L_BC (3x128 ELU)         | none                     | none          |
| col+qnorm | as col, L_A / mean|Q|    | as col, L_A / mean|Q|    | fixed 25/75   |
| col+cons  | as col+qnorm, l_A 0.01   | as col+qnorm, l_A 0.01, actor lr 1e-5 | fixed 25/75 |
| X+qnorm   | the ablation X (col-pt, col+per, col-bc, bc+ddpg) with col+qnorm's remedies  |  |
| col+auto  | col+cons if D_E is small and its reward is paid only at the episodes' ends, else col+qnorm (``auto_recipe``) | | |
| rlpd      | none                     | L_Q1 + L_A, 10 LayerNorm critics, target min of 2, 4 updates per step | 50/50 |
| rlif      | as rlpd, rewards only from the person's take-overs (-1), the person watching | | 50/50 |
| hg-dagger | L_BC (3x128 ELU)         | L_BC refitted on the person's steps after each supervised episode | none |

``rlpd`` is not CoL: it is RLPD's recipe (Ball et al. 2023, the replay of HIL-SERL) on our
deterministic actor, as a baseline for the intervention learners: no pre-training and no BC term,
each batch half expert and half agent data, an ensemble of 10 critics with LayerNorm whose TD
target is the minimum of 2 random target members, and several updates per environment step
(``AlgoSpec.updates_per_step``). RLPD uses 20 updates per step and SAC's entropy; on two CPU
cores we use 4, and the exploration noise is Gaussian as in col+qnorm.

``col+qnorm`` is not in the seed: it is CoL with the documented remedies ``q_scale="mean_abs"``
(the actor's Q term normalised by its mean magnitude) and Gaussian exploration noise (sigma 0.2)
instead of the seed's OU process, whose stationary std (~0.37) made one of three human-demo
seeds collapse late in training (docs/learning.md). The ablations of ``col+qnorm`` are the seed's
ablations with the same two remedies (``col-pt+qnorm`` and so on), so each differs from
``col+qnorm`` in the ablated component only. ``col+cons`` ("conservative") adds the settings
that kept the BC policy in the full offline cycle (cycle/full.py): the actor's Q term at weight 0.01
and an actor learning rate of 1e-5, for small-data tasks whose critic has seen little.

BC+DDPG keeps CoL's networks and learning rates so that only the losses and the buffer differ
from CoL (the seed does not say which it used); its uniform buffer starts with the expert data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from col_core.learn.col import CoL, CoLConfig
from col_core.learn.ddpg import DDPG, DDPGConfig
from col_core.learn.losses import LossWeights


@dataclass(frozen=True)
class AlgoSpec:
    cls: type
    config: Callable[[], object]
    needs_demos: bool
    off_policy: bool = True
    updates_per_step: int = 1
    """Gradient updates per environment step the recipe is meant with (``TrainConfig``'s unless
    the caller says otherwise; ``col train --updates-per-step``)."""
    supervised: str | None = None
    """A person watches the roll-outs and takes over (``interventions.py``): "hg-dagger" (BC
    refitted on their steps) or "rlif" (RL from the take-overs alone); None: nobody watches."""
    auto: Callable[[object], str] | None = None
    """Chooses, from the demonstrations D_E, the registered recipe a run actually trains
    (``col+auto``: ``auto_recipe``); None: the spec's own config."""


ALGORITHMS: dict[str, AlgoSpec] = {
    "col": AlgoSpec(CoL, CoLConfig, True),
    "col-pt": AlgoSpec(CoL, lambda: CoLConfig(pretrain_steps=0), True),
    "col+per": AlgoSpec(CoL, lambda: CoLConfig(prioritized=True), True),
    "col+qnorm": AlgoSpec(CoL, lambda: CoLConfig(q_scale="mean_abs", noise="gaussian"), True),
    "col+cons": AlgoSpec(CoL, lambda: CoLConfig(q_scale="mean_abs", noise="gaussian", actor_lr=1e-5,
                                                weights=LossWeights(actor=0.01)), True),
    "col-bc": AlgoSpec(CoL, lambda: CoLConfig(weights=LossWeights(bc=0.0)), True),
    "bc+ddpg": AlgoSpec(CoL, lambda: CoLConfig(pretrain_loss="bc", weights=LossWeights(bc=0.0),
                                               expert_fraction=0.0), True),
    "ddpg": AlgoSpec(DDPG, DDPGConfig, False),
    "bc": AlgoSpec(None, None, True, off_policy=False),
    "rlpd": AlgoSpec(CoL, lambda: CoLConfig(pretrain_steps=0, weights=LossWeights(bc=0.0), expert_fraction=0.5,
                                            critic_ensemble=10, critic_layer_norm=True, target_subset=2,
                                            noise="gaussian"), True, updates_per_step=4),
    "hg-dagger": AlgoSpec(None, None, True, off_policy=False, supervised="hg-dagger"),
}
ALGORITHMS["rlif"] = replace(ALGORITHMS["rlpd"], supervised="rlif")

#: Below this fraction of non-final demonstration steps with a non-zero reward, D_E's task is
#: "sparse" for ``auto_recipe`` (the quadrotor and sparse Lunar: 0; dense Lunar: ~1).
SPARSE_DENSITY = 0.01
#: Below this many demonstration transitions, D_E is "small" for ``auto_recipe`` (5 pilot
#: landings: ~600; 20 Lunar demonstrations: 4,100-5,300).
SMALL_DEMOS = 2000


def reward_density(reward: np.ndarray, episode: np.ndarray) -> float:
    """The fraction of steps, among those that are not their episode's last, whose reward is not
    0: how much a critic learns from the reward before the episode's end (1.0 if none such)."""
    reward, episode = np.asarray(reward, np.float64).ravel(), np.asarray(episode).ravel()
    if reward.shape != episode.shape:
        raise ValueError(f"reward {reward.shape} and episode {episode.shape} differ in shape")
    last = np.ones(len(episode), bool)
    if len(episode):
        last[:-1] = episode[1:] != episode[:-1]
    inner = ~last
    return float(np.mean(reward[inner] != 0.0)) if inner.any() else 1.0


def auto_recipe(expert) -> str:
    """``col+auto``'s rule: ``col+cons`` where the critic will have seen little, i.e. D_E's reward
    is paid only at the episodes' ends (``reward_density`` below ``SPARSE_DENSITY``) *and* D_E is
    small (fewer than ``SMALL_DEMOS`` transitions): there CoL's bold actor collapsed after
    pre-training (the quadrotor from 5 landings). ``col+qnorm`` otherwise (dense Lunar, and sparse
    Lunar's 20 demonstrations, where the conservative actor ends lower). docs/learning.md,
    "One default"."""
    sparse = reward_density(expert.reward, expert.episode) < SPARSE_DENSITY
    return "col+cons" if sparse and len(expert.reward) < SMALL_DEMOS else "col+qnorm"


ALGORITHMS["col+auto"] = replace(ALGORITHMS["col+qnorm"], auto=auto_recipe)

#: col+qnorm's remedies, applied to each of the seed's ablations of CoL.
REMEDIES = {"q_scale": "mean_abs", "noise": "gaussian"}
for _name in ("col-pt", "col+per", "col-bc", "bc+ddpg"):
    ALGORITHMS[f"{_name}+qnorm"] = AlgoSpec(
        CoL, (lambda base: lambda: replace(base(), **REMEDIES))(ALGORITHMS[_name].config), True)


def algo_config(name: str, **overrides):
    """The named algorithm's config with ``overrides`` applied (``ValueError`` if unknown)."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose from {', '.join(ALGORITHMS)}")
    spec = ALGORITHMS[name]
    if spec.config is None:
        raise ValueError(f"{name} has no actor-critic config")
    return replace(spec.config(), **overrides) if overrides else spec.config()


def supervisor_person(env_id: str, n_actions: int, seed: int = 0):
    """The simulated participant who watches the roll-outs of a supervised algorithm (hg-dagger,
    rlif) and takes over by their take-over rule."""
    from col_core.pilots import lunar_human, quadrotor_human

    if env_id.startswith("col/QuadrotorLanding"):
        return quadrotor_human(n_actions=n_actions, seed=seed)
    if "LunarLander" in env_id:
        return lunar_human(seed=seed)
    raise ValueError(f"no simulated person who takes over is known for {env_id!r}")


def demonstrator(env_id: str, kind: str, n_actions: int | None = None, seed: int = 0):
    """The pilot ("clean") or simulated human ("human") that demonstrates ``env_id``."""
    from col_core.pilots import LunarHeuristicPilot, QuadrotorPilot, lunar_human, quadrotor_human

    if kind not in ("clean", "human"):
        raise ValueError('demonstrator kind must be "clean" or "human"')
    if env_id.startswith("col/QuadrotorLanding"):
        n = n_actions or {"col/QuadrotorLanding2Action-v0": 2, "col/QuadrotorLanding3Action-v0": 3}.get(env_id, 4)
        return QuadrotorPilot(n_actions=n) if kind == "clean" else quadrotor_human(n_actions=n, seed=seed)
    if "LunarLander" in env_id:
        return LunarHeuristicPilot() if kind == "clean" else lunar_human(seed=seed)
    raise ValueError(f"no demonstrator known for {env_id!r}")
