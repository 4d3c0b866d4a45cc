"""GAIL (Ho & Ermon 2016) as the cycle's R_H: the discriminator, its loss and its reward forms.

Both inverse-RL rewards of the case study (SPEC §7; GAIL here, Guided Cost Learning in
``col_core.learn.gcl``) expose the reward interface of ``col_core.learn.reward.RewardModel``:
``reward_tensor(obs, action) -> [B]`` (what ``human_reward`` / ``RelabelledSampler`` call to
relabel CoL's batches), ``__call__(obs, actions) -> numpy`` (what ``onpolicy.LearnedReward``
calls at each env step), ``set_obs_scaling``, ``state_dict`` / ``load_state_dict`` /
``from_state_dict`` and ``updates``. ``GAILDiscriminator.fit`` also takes RewardModel's
arguments ``(obs, actions, labels, weights, steps)`` (label > 0: expert, < 0: policy), so the
cycle can refit it in place of R_H.

GAIL (Ho & Ermon 2016): a discriminator ``D(s, a) = sigmoid(f(s, a))``, expert -> 1, trained on
the seed's ``L(D) = E_expert[-log D] + E_policy[-log(1 - D)]``; the policy is sb3-contrib's TRPO
(or SB3's PPO) on the env whose reward is replaced by the discriminator (``LearnedReward``).
Reward forms (``GAILConfig.reward_form``):
  - ``"logit"`` (default): ``log D - log(1 - D) = f(s, a)``, the seed's generator loss
    ``L(G) = E_G[-log D] + E_G[log(1 - D)]`` read as a reward; no sign bias, so it neither pays
    for surviving nor for ending an episode early;
  - ``"gail"``: ``-log(1 - D)`` (Ho & Ermon's cost log D, with their D -> 1 on the policy; always
    positive: favours long episodes);
  - ``"log_d"``: ``log D`` (always negative: favours ending early);
  - ``"bounded"``: ``r_max (2 D - 1)``, RewardModel's own form, for the CoL critic.
The discriminator is refitted after each roll-out, before the policy update; the rewards of
that roll-out were paid by the discriminator as it was when they were collected (as in the
OpenAI baselines implementation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from col_core.learn.networks import PairNet
from col_core.learn.onpolicy import OnPolicyConfig, OnPolicyResult, learned_reward_of, train
from col_core.learn.reward import LearnedRewardBase

REWARD_FORMS = ("logit", "gail", "log_d", "bounded")


# ----------------------------------------------------------------------------- pure losses
def discriminator_loss(logits_expert: torch.Tensor, logits_policy: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """``E_expert[-log D] + E_policy[-log(1 - D)]`` with ``D = sigmoid(logit)`` (the seed's L(D))."""
    loss_e = F.softplus(-logits_expert).mean()   # -log sigmoid(x) = softplus(-x)
    loss_p = F.softplus(logits_policy).mean()    # -log(1 - sigmoid(x)) = softplus(x)
    loss = loss_e + loss_p
    with torch.no_grad():
        metrics = {"loss": float(loss), "acc_expert": float((logits_expert > 0).float().mean()),
                   "acc_policy": float((logits_policy < 0).float().mean())}
    return loss, metrics


def gail_reward(logits: torch.Tensor, form: str = "logit", r_max: float = 1.0) -> torch.Tensor:
    """The policy's reward from the discriminator's logits (see the module docstring)."""
    if form == "logit":
        return logits
    if form == "gail":
        return F.softplus(logits)            # -log(1 - D)
    if form == "log_d":
        return -F.softplus(-logits)          # log D
    if form == "bounded":
        return r_max * torch.tanh(0.5 * logits)  # r_max (2 D - 1)
    raise ValueError(f"reward form must be one of {REWARD_FORMS}")


# ----------------------------------------------------------------------------- the discriminator
@dataclass(frozen=True)
class GAILConfig:
    """The discriminator and its schedule."""

    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    lr: float = 3e-4
    batch_size: int = 256
    """Expert and policy samples per discriminator step (each)."""
    disc_steps: int = 100
    """Discriminator updates after each roll-out (the seed's "Discrim. Iters" 100)."""
    reward_form: str = "logit"
    r_max: float = 1.0
    """Scale of the ``"bounded"`` form."""
    weight_decay: float = 1e-4

    def __post_init__(self) -> None:
        if self.reward_form not in REWARD_FORMS:
            raise ValueError(f"reward_form must be one of {REWARD_FORMS}")
        if self.lr <= 0 or self.batch_size < 1 or self.disc_steps < 0 or self.r_max <= 0 or self.weight_decay < 0:
            raise ValueError("lr > 0, batch_size >= 1, disc_steps >= 0, r_max > 0, weight_decay >= 0 required")


class GAILDiscriminator(LearnedRewardBase):
    """D(s, a) = sigmoid(f(s, a)); reward ``gail_reward(f, form)``; an R_H for the cycle."""

    config_cls = GAILConfig

    def __init__(self, obs_dim: int, act_dim: int, config: GAILConfig | None = None, seed: int = 0):
        self.config = c = config or GAILConfig()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.net = PairNet(obs_dim, act_dim, c.hidden, c.activation)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        self.updates = 0

    @torch.no_grad()
    def reward_tensor(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The reward on tensors [B, obs_dim], [B, act_dim] -> [B] (no gradient)."""
        return gail_reward(self.net(obs, action), self.config.reward_form, self.config.r_max)

    def fit_pairs(self, expert_obs, expert_act, policy_obs, policy_act, steps: int | None = None,
                  expert_p=None, policy_p=None) -> dict[str, float]:
        """``steps`` minibatch updates of ``discriminator_loss`` (``*_p``: sampling probabilities)."""
        eo, ea = (torch.as_tensor(np.asarray(x, np.float32)) for x in (expert_obs, expert_act))
        po, pa = (torch.as_tensor(np.asarray(x, np.float32)) for x in (policy_obs, policy_act))
        if len(eo) == 0 or len(po) == 0:
            raise ValueError("need expert and policy samples")
        steps = self.config.disc_steps if steps is None else int(steps)
        metrics = {"loss": math.nan}
        b = self.config.batch_size
        for _ in range(steps):
            ie = torch.as_tensor(self.rng.choice(len(eo), size=b, p=expert_p))
            ip = torch.as_tensor(self.rng.choice(len(po), size=b, p=policy_p))
            loss, metrics = discriminator_loss(self.net(eo[ie], ea[ie]), self.net(po[ip], pa[ip]))
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.updates += 1
        with torch.no_grad():
            _, full = discriminator_loss(self.net(eo, ea), self.net(po, pa))
        return {**full, "minibatch_loss": metrics["loss"]}

    def fit(self, obs, actions, labels, weights, steps: int | None = None) -> dict[str, float]:
        """RewardModel's signature: label > 0 expert ("good"), < 0 policy ("bad"), weights as
        sampling probabilities within each side."""
        o, a = np.asarray(obs, np.float32), np.asarray(actions, np.float32)
        y, w = np.asarray(labels, np.float64).reshape(-1), np.asarray(weights, np.float64).reshape(-1)
        e, p = (y > 0) & (w > 0), (y < 0) & (w > 0)
        if not e.any() or not p.any():
            raise ValueError("need samples with positive and with negative labels")
        return self.fit_pairs(o[e], a[e], o[p], a[p], steps, w[e] / w[e].sum(), w[p] / w[p].sum())


def train_gail(env_id: str, expert, config: GAILConfig | None = None, policy_cfg: OnPolicyConfig | None = None,
               seed: int = 0, algo: str = "trpo", eval_fn=None, eval_every: int = 0,
               out=None) -> tuple[GAILDiscriminator, OnPolicyResult, list[dict]]:
    """GAIL on ``env_id`` from ``expert`` transitions (``Transitions``: ``obs``, ``action``).

    Returns the discriminator, the policy result (``policy``, ``curve``) and one row per
    discriminator fit.
    """
    import gymnasium as gym

    env = gym.make(env_id)
    disc = GAILDiscriminator(env.observation_space.shape[0], env.action_space.shape[0], config, seed)
    disc.set_obs_scaling(expert.obs.mean(0), expert.obs.std(0))
    fits: list[dict] = []

    def refit(model) -> None:
        obs, act, _ = learned_reward_of(model).take()
        fits.append({"step": model.num_timesteps, **disc.fit_pairs(expert.obs, expert.action, obs, act)})

    result = train(algo, env_id, policy_cfg, seed, reward_fn=disc, eval_fn=eval_fn, eval_every=eval_every,
                   on_rollout=refit, out=out)
    return disc, result, fits
