"""Inverse RL case study (SPEC §7): GAIL and Guided Cost Learning, usable as the cycle's R_H.

Both expose the reward interface of ``col_core.learn.reward.RewardModel``: ``reward_tensor(obs,
action) -> [B]`` (what ``human_reward`` / ``RelabelledSampler`` call to relabel CoL's batches),
``__call__(obs, actions) -> numpy`` (what ``onpolicy.LearnedReward`` calls at each env step),
``set_obs_scaling``, ``state_dict`` / ``load_state_dict`` / ``from_state_dict`` and ``updates``.
``GAILDiscriminator.fit`` also takes RewardModel's arguments ``(obs, actions, labels, weights,
steps)`` (label > 0: expert, < 0: policy), so the cycle can refit it in place of R_H.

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

GCL (Finn, Levine & Abbeel 2016): a cost network ``c(s, a)``, trajectory cost
``c(tau) = sum_t c(s_t, a_t)``, and the importance-sampled MaxEnt IRL loss

    L(theta) = 1/N sum_{tau in D_demo} c(tau) + log 1/M sum_{tau_j in D_samp} z_j,
    z_j = exp(-c(tau_j)) / (f p~(tau_j) + (1 - f) q(tau_j)),

where ``D_samp`` holds the policy's recent trajectories *and* the demonstrations (the paper's
"background distribution" that includes the demos), ``q`` is the density of the sampling
policy (each sample's own log-probability when it was drawn; the current policy for the demos)
and ``p~`` a density estimate of the demonstrations (here a linear-Gaussian policy fitted to
them by least squares: cheap, and a proper density, which is all the estimator needs).
Dynamics cancel in the ratio. The paper's f is 1/2; by default f is the demos' share of the
pooled samples (the balance heuristic: the density a sample drawn from the pool has).

``GCLConfig.weights`` picks the estimator's unit. ``"trajectory"`` is the equation above; its
weights are products of T = 200 per-step ratios, and with ~25 policy trajectories per update
their effective sample size was 1-10 (measured on Pendulum): the log Z estimate is then a few
trajectories', and the cost's gradient mostly noise. ``"step"`` (default) applies the same
estimator to state-action pairs: ``L = mean_{demo steps} c(s, a) + log mean_{background
steps} exp(-c(s, a)) / (f p~(a|s) + (1 - f) q(a|s))``, the MaxEnt problem for a per-step
Boltzmann distribution over the background's states (the state-action form Fu et al. 2018 use
in AIRL for the same variance reason; its optimum is ``exp(-c) ~ d_demo(s, a) / d_bg(s)``, a
density ratio as in GAIL, not the trajectory-level cost). Cost forms (``cost_form``): an MLP
on ``[s, a]``, or the paper's ``||A y(s) + b||^2 + w_u ||a||^2`` on the state.

The sampler (``q``) is SB3's PPO on the reward ``-c(s, a)``: PPO maximises reward, and its
Gaussian's log-likelihood ratio keeps it near the previous sampler, standing in for the
paper's guided policy search / entropy-regularised step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch.nn import functional as F

from col_core.learn.networks import PairNet, _Scaled, mlp
from col_core.learn.onpolicy import LearnedReward, OnPolicyConfig, OnPolicyResult, train
from col_core.learn.reward import LearnedRewardBase

REWARD_FORMS = ("logit", "gail", "log_d", "bounded")
GCL_WEIGHTS = ("step", "trajectory")
GCL_COST_FORMS = ("mlp", "quadratic")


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


def mixture_log_density(log_p_demo, log_q, demo_fraction: float = 0.5):
    """``log(f p~ + (1 - f) q)`` from the two log-densities, ``f = demo_fraction`` (the paper's
    background distribution has f = 1/2; the balance heuristic of multiple importance sampling
    takes f = the demos' share of the background samples)."""
    if not 0 < demo_fraction < 1:
        raise ValueError("demo_fraction must lie in (0, 1)")
    lp, lq = torch.as_tensor(log_p_demo, dtype=torch.float64), torch.as_tensor(log_q, dtype=torch.float64)
    return torch.logaddexp(lp + math.log(demo_fraction), lq + math.log1p(-demo_fraction))


def importance_weights(costs, log_density) -> torch.Tensor:
    """Self-normalised importance weights ``z_j / sum_k z_k``, ``z_j = exp(-c_j) / density_j``."""
    c, ld = torch.as_tensor(costs), torch.as_tensor(log_density, dtype=torch.as_tensor(costs).dtype)
    return torch.softmax(-c - ld, dim=0)


def gcl_loss(demo_costs: torch.Tensor, bg_costs: torch.Tensor,
             bg_log_density: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """``mean(c(demo)) + log mean_j exp(-c_j - log density_j)`` (importance-sampled log Z)."""
    ld = bg_log_density.to(bg_costs.dtype)
    log_z = torch.logsumexp(-bg_costs - ld, dim=0) - math.log(len(bg_costs))
    loss = demo_costs.mean() + log_z
    with torch.no_grad():
        w = importance_weights(bg_costs, ld)
        metrics = {"loss": float(loss), "log_z": float(log_z), "demo_cost": float(demo_costs.mean()),
                   "ess": float(1.0 / (w ** 2).sum())}
    return loss, metrics


# ----------------------------------------------------------------------------- shared network
class _QuadraticCostNet(_Scaled):
    """``c(s, a) = ||A y(s) + b||^2 + w_u ||a||^2`` (``y``: an MLP on the scaled state)."""

    def __init__(self, obs_dim: int, hidden, activation: str, feature_dim: int, action_weight: float):
        super().__init__(obs_dim)
        self.net = mlp([obs_dim, *hidden, feature_dim], activation)
        self.action_weight = float(action_weight)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return (self.net(self.scale(obs)) ** 2).sum(-1) + self.action_weight * (action ** 2).sum(-1)


# ----------------------------------------------------------------------------- GAIL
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


def _learned_reward_env(model) -> LearnedReward:
    """The ``LearnedReward`` wrapper inside an SB3 model's (vectorised, maybe normalised) env."""
    venv = model.get_env()
    while hasattr(venv, "venv"):
        venv = venv.venv
    env = venv.envs[0]
    while not isinstance(env, LearnedReward):
        env = env.env
    return env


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
        obs, act, _ = _learned_reward_env(model).take()
        fits.append({"step": model.num_timesteps, **disc.fit_pairs(expert.obs, expert.action, obs, act)})

    result = train(algo, env_id, policy_cfg, seed, reward_fn=disc, eval_fn=eval_fn, eval_every=eval_every,
                   on_rollout=refit, out=out)
    return disc, result, fits


# ----------------------------------------------------------------------------- GCL
@dataclass(frozen=True)
class GCLConfig:
    """The cost network and its schedule."""

    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    lr: float = 1e-3
    cost_steps: int = 10
    """Cost updates after each roll-out (each on all demos and the whole background set)."""
    history: int = 5
    """Roll-outs of policy samples kept in the background set (plus the demonstrations)."""
    weight_decay: float = 1e-4
    demo_std_floor: float = 0.05
    """Lower bound of the demo density's std, as a fraction of the action range."""
    cost_form: str = "mlp"
    """``"mlp"``: ``c(s, a)`` the MLP's scalar output on ``[s, a]``; ``"quadratic"``: Finn et
    al.'s form ``c = ||A y(s) + b||^2 + action_weight ||a||^2``, ``y(s)`` the MLP's last hidden
    layer on the state alone and ``A, b`` its output layer (``feature_dim`` outputs): a cost
    that is >= 0, so it cannot drift without bound, and that depends on the state, not on how
    the demonstrator happened to move."""
    feature_dim: int = 16
    """``"quadratic"``: rows of ``A``."""
    action_weight: float = 0.0
    """``"quadratic"``: the fixed (not learned) torque penalty ``w_u``."""
    mixture: str = "counts"
    """Mixture weights of the background density ``f p~ + (1 - f) q``: ``"counts"`` (default):
    f = the demos' share of the background's samples (steps or trajectories), the balance
    heuristic, which is the density a sample drawn uniformly from the pooled set actually has;
    ``"half"``: the paper's f = 1/2 (the same when demos and policy samples are equally many)."""
    weights: str = "step"
    """Importance-sampling unit: ``"step"`` (default): every (s, a) of the background set is one
    sample with weight ``exp(-c(s, a)) / (f p~(a|s) + (1 - f) q(a|s))`` (the state-action form
    of Fu et al. 2018's AIRL); ``"trajectory"``: the paper's whole-trajectory weights
    ``exp(-c(tau)) / (f p~(tau) + (1 - f) q(tau))`` (products of T per-step ratios; on Pendulum
    their effective sample size was 1-10 trajectories, see the module docstring)."""

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.cost_steps < 0 or self.history < 1 or self.weight_decay < 0 or self.demo_std_floor <= 0:
            raise ValueError("lr > 0, cost_steps >= 0, history >= 1, weight_decay >= 0, demo_std_floor > 0 required")
        if self.mixture not in ("counts", "half"):
            raise ValueError('mixture must be "counts" or "half"')
        if self.weights not in GCL_WEIGHTS:
            raise ValueError(f"weights must be one of {GCL_WEIGHTS}")
        if self.cost_form not in GCL_COST_FORMS or self.feature_dim < 1 or self.action_weight < 0:
            raise ValueError(f"cost_form one of {GCL_COST_FORMS}, feature_dim >= 1, action_weight >= 0 required")


@dataclass
class Trajectory:
    obs: np.ndarray
    act: np.ndarray
    log_q: float | np.ndarray
    """log-density of the actions under the policy that drew them: per step ``[T]`` (what both
    weightings can use), or a scalar, the sum over steps (trajectory weights, or T = 1)."""


def per_step(values, lengths) -> np.ndarray:
    """Concatenate per-trajectory, per-step values (each ``[T_j]``, or a scalar where T_j = 1)."""
    out = []
    for v, n in zip(values, lengths):
        v = np.atleast_1d(np.asarray(v, np.float64))
        if len(v) != n:
            raise ValueError(f"need {n} per-step values, got {len(v)} (a scalar is a whole trajectory's sum)")
        out.append(v)
    return np.concatenate(out)


def per_trajectory(values) -> np.ndarray:
    """Sum per-step values over each trajectory (scalars pass through)."""
    return np.array([float(np.sum(v)) for v in values])


class LinearGaussianDensity:
    """``p~(a | s) = N(W [s, 1], diag(sigma^2))`` fitted to the demonstrations by least squares."""

    def __init__(self, obs: np.ndarray, act: np.ndarray, std_floor: float):
        x = np.hstack([obs, np.ones((len(obs), 1))]).astype(np.float64)
        self.w, *_ = np.linalg.lstsq(x, act.astype(np.float64), rcond=None)
        self.std = np.maximum((act - x @ self.w).std(0), std_floor)

    def log_prob_steps(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """``log p~(a_t | s_t)`` for each step, ``[T]``."""
        x = np.hstack([obs, np.ones((len(obs), 1))])
        z = (act - x @ self.w) / self.std
        return (-0.5 * z ** 2 - np.log(self.std) - 0.5 * math.log(2 * math.pi)).sum(-1)

    def log_prob(self, obs: np.ndarray, act: np.ndarray) -> float:
        """Sum over steps of ``log p~(a_t | s_t)``."""
        return float(self.log_prob_steps(obs, act).sum())


class GCLCost(LearnedRewardBase):
    """The cost ``c(s, a)`` (an MLP); the reward (R_H) is ``-c(s, a)``."""

    config_cls = GCLConfig

    def __init__(self, obs_dim: int, act_dim: int, config: GCLConfig | None = None, seed: int = 0):
        self.config = c = config or GCLConfig()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        torch.manual_seed(seed)
        if c.cost_form == "quadratic":
            self.net = _QuadraticCostNet(obs_dim, c.hidden, c.activation, c.feature_dim, c.action_weight)
        else:
            self.net = PairNet(obs_dim, act_dim, c.hidden, c.activation)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        self.updates = 0

    @torch.no_grad()
    def reward_tensor(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return -self.net(obs, action)

    def step_costs(self, trajs: list[Trajectory]) -> torch.Tensor:
        """``c(s_t, a_t)`` of every step of ``trajs``, concatenated, ``[sum_j T_j]`` (float64)."""
        o = torch.as_tensor(np.concatenate([t.obs for t in trajs]), dtype=torch.float32)
        a = torch.as_tensor(np.concatenate([t.act for t in trajs]), dtype=torch.float32)
        return self.net(o, a).double()

    def trajectory_costs(self, trajs: list[Trajectory]) -> torch.Tensor:
        """``c(tau_j) = sum_t c(s_t, a_t)`` of each trajectory, ``[len(trajs)]`` (float64)."""
        per_step_costs = self.step_costs(trajs)
        idx = torch.as_tensor(np.repeat(np.arange(len(trajs)), [len(t.obs) for t in trajs]))
        return torch.zeros(len(trajs), dtype=per_step_costs.dtype).index_add(0, idx, per_step_costs)

    def fit_trajectories(self, demos: list[Trajectory], background: list[Trajectory],
                         log_p_demo, steps: int | None = None) -> dict[str, float]:
        """``steps`` Adam steps of ``gcl_loss``; ``background`` must already include the demos;
        ``log_p_demo[j]``: log p~ of background trajectory j, per step ``[T_j]`` (or its sum for
        trajectory weights / T_j = 1). With ``config.weights == "step"`` the loss's samples are
        the background's steps, otherwise its trajectories (see ``GCLConfig.weights``)."""
        lengths = [len(t.obs) for t in background]
        step = self.config.weights == "step"
        if self.config.mixture == "half":
            frac = 0.5
        elif step:
            frac = sum(len(t.obs) for t in demos) / sum(lengths)
        else:
            frac = len(demos) / len(background)
        if step:
            log_density = mixture_log_density(per_step(log_p_demo, lengths),
                                              per_step([t.log_q for t in background], lengths), frac)
            costs = self.step_costs
        else:
            log_density = mixture_log_density(per_trajectory(log_p_demo),
                                              per_trajectory([t.log_q for t in background]), frac)
            costs = self.trajectory_costs
        steps = self.config.cost_steps if steps is None else int(steps)
        metrics = {}
        for _ in range(steps):
            loss, metrics = gcl_loss(costs(demos), costs(background), log_density)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.updates += 1
        if metrics:
            metrics["ess_fraction"] = metrics["ess"] / len(log_density)
        return metrics


class _GCLLoop:
    """Turns each roll-out into trajectories with their log q, and refits the cost."""

    def __init__(self, cost: GCLCost, demos: list[Trajectory], density: LinearGaussianDensity):
        self.cost, self.demos, self.density = cost, demos, density
        self.recent: list[list[Trajectory]] = []
        self._carry_obs, self._carry_act, self._carry_lq = [], [], []
        self.fits: list[dict] = []

    def _policy_log_prob(self, model, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        norm = model.get_vec_normalize_env()
        o = norm.normalize_obs(obs) if norm is not None else obs
        with torch.no_grad():
            _, lp, _ = model.policy.evaluate_actions(torch.as_tensor(o, dtype=torch.float32),
                                                     torch.as_tensor(act, dtype=torch.float32))
        return lp.numpy()

    def __call__(self, model) -> None:
        obs, act, end = _learned_reward_env(model).take()
        log_q = model.rollout_buffer.log_probs.reshape(-1)[-len(obs):]  # unclipped samples' log pi
        trajs, start = [], 0
        for i in np.flatnonzero(end):
            o = np.concatenate(self._carry_obs + [obs[start : i + 1]])
            a = np.concatenate(self._carry_act + [act[start : i + 1]])
            lq = np.concatenate(self._carry_lq + [log_q[start : i + 1]]).astype(np.float64)
            trajs.append(Trajectory(o, a, lq))
            self._carry_obs, self._carry_act, self._carry_lq, start = [], [], [], i + 1
        if start < len(obs):
            self._carry_obs.append(obs[start:])
            self._carry_act.append(act[start:])
            self._carry_lq.append(log_q[start:])
        if trajs:
            self.recent = (self.recent + [trajs])[-self.cost.config.history:]
        samples = [t for ts in self.recent for t in ts]
        if not samples:
            return
        demos = [Trajectory(d.obs, d.act, self._policy_log_prob(model, d.obs, d.act).astype(np.float64))
                 for d in self.demos]
        background = samples + demos
        log_p = [self.density.log_prob_steps(t.obs, t.act) for t in background]
        self.fits.append({"step": model.num_timesteps, **self.cost.fit_trajectories(demos, background, log_p)})


def demo_trajectories(transitions) -> list[Trajectory]:
    """Split ``Transitions`` into per-episode ``Trajectory`` objects (log_q filled in later)."""
    out = []
    for ep in np.unique(transitions.episode):
        m = transitions.episode == ep
        out.append(Trajectory(transitions.obs[m], transitions.action[m], 0.0))
    return out


def train_gcl(env_id: str, expert, config: GCLConfig | None = None, policy_cfg: OnPolicyConfig | None = None,
              seed: int = 0, algo: str = "ppo", eval_fn=None, eval_every: int = 0,
              out=None) -> tuple[GCLCost, OnPolicyResult, list[dict]]:
    """Guided Cost Learning from ``expert`` (``Transitions``), the sampler SB3's PPO on ``-c``."""
    import gymnasium as gym

    env = gym.make(env_id)
    config = config or GCLConfig()
    cost = GCLCost(env.observation_space.shape[0], env.action_space.shape[0], config, seed)
    cost.set_obs_scaling(expert.obs.mean(0), expert.obs.std(0))
    span = env.action_space.high - env.action_space.low
    density = LinearGaussianDensity(expert.obs, expert.action, config.demo_std_floor * float(np.min(span)))
    loop = _GCLLoop(cost, demo_trajectories(expert), density)
    result = train(algo, env_id, policy_cfg, seed, reward_fn=cost, eval_fn=eval_fn, eval_every=eval_every,
                   on_rollout=loop, out=out)
    return cost, result, loop.fits


def pendulum_expert():
    """A near-optimal Pendulum-v1 controller: energy-shaping swing-up, then LQR-like PD near the top."""
    return PendulumSwingUp()


class PendulumSwingUp:
    """Pendulum-v1 (theta = 0 upright; ``thdot' = thdot + (3 g / 2 l sin th + 3 u / m l^2) dt``, g 10).

    Away from the top: pump energy, ``u = k (E* - E) thdot`` clipped to +-2, with
    ``E = thdot^2 / 6 + g / 2l (cos th - 1)`` (zero at rest upright). Within ``capture`` rad of the
    top: the linearised stabiliser ``u = -(kp th + kd thdot)``.
    """

    def __init__(self, k_energy: float = 2.0, kp: float = 12.0, kd: float = 2.5, capture: float = 0.6):
        self.k_energy, self.kp, self.kd, self.capture = k_energy, kp, kd, capture

    def act(self, obs) -> np.ndarray:
        c, s, thdot = (float(x) for x in np.asarray(obs).reshape(-1))
        th = math.atan2(s, c)
        if abs(th) < self.capture:
            u = -(self.kp * th + self.kd * thdot)
        else:
            energy = thdot ** 2 / 6.0 + 5.0 * (c - 1.0)
            u = self.k_energy * (0.0 - energy) * thdot
            if abs(thdot) < 1e-3:
                u = 1.0
        return np.array([max(-2.0, min(2.0, u))], dtype=np.float32)

    __call__ = act


def gail_policy_config(**overrides) -> OnPolicyConfig:
    return replace(OnPolicyConfig(), **overrides)
