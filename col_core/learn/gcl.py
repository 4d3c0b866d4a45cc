"""Guided Cost Learning (Finn, Levine & Abbeel 2016) as the cycle's R_H: the cost, its
importance-sampled loss and the sampler's loop.

Both inverse-RL rewards of the case study (SPEC §7; GCL here, GAIL in ``col_core.learn.gail``)
expose the reward interface of ``col_core.learn.reward.RewardModel``:
``reward_tensor(obs, action) -> [B]`` (what ``human_reward`` / ``RelabelledSampler`` call to
relabel CoL's batches), ``__call__(obs, actions) -> numpy`` (what ``onpolicy.LearnedReward``
calls at each env step), ``set_obs_scaling``, ``state_dict`` / ``load_state_dict`` /
``from_state_dict`` and ``updates``.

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
from dataclasses import dataclass

import numpy as np
import torch

from col_core.learn.networks import PairNet, _Scaled, mlp
from col_core.learn.onpolicy import OnPolicyConfig, OnPolicyResult, learned_reward_of, train
from col_core.learn.reward import LearnedRewardBase

GCL_WEIGHTS = ("step", "trajectory")
GCL_COST_FORMS = ("mlp", "quadratic")


# ----------------------------------------------------------------------------- pure losses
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


# ----------------------------------------------------------------------------- the cost
class _QuadraticCostNet(_Scaled):
    """``c(s, a) = ||A y(s) + b||^2 + w_u ||a||^2`` (``y``: an MLP on the scaled state)."""

    def __init__(self, obs_dim: int, hidden, activation: str, feature_dim: int, action_weight: float):
        super().__init__(obs_dim)
        self.net = mlp([obs_dim, *hidden, feature_dim], activation)
        self.action_weight = float(action_weight)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return (self.net(self.scale(obs)) ** 2).sum(-1) + self.action_weight * (action ** 2).sum(-1)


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
        obs, act, end = learned_reward_of(model).take()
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
