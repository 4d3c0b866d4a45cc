"""DAPG: demonstration-augmented natural policy gradient (Rajeswaran et al., RSS 2018).

The CoL chapter's DAPG baseline (SPEC §4): a Gaussian policy with a 3x128 mean network,
behaviour-cloned on the demonstrations (100 epochs, minibatch 32, Adam lr 1e-3), then trained
by natural policy gradient on the augmented objective

    g_aug = sum_{(s,a) in rho_pi} grad log pi(a|s) A(s,a) + sum_{(s,a) in D} grad log pi(a|s) w_k,
    w_k   = lambda0 * lambda1**k * max_{(s,a) in rho_pi} A(s,a)      (paper eq. 6; 0.01, 0.99)

averaged over the agent's and the demonstrations' samples together (as the authors' hand_dapg
code does). The step is ``theta += sqrt(2 delta / g^T F^-1 g) F^-1 g``: F^-1 g by conjugate
gradient on Fisher-vector products (the Hessian of the mean KL on the agent's states), the
step normalised so that the quadratic model of the KL equals ``delta``. Advantages come from
GAE (onpolicy.gae) with a learned value baseline and are standardised before use.

Our choices where neither the seed nor the paper fixes them (docs/onpolicy_irl.md): the mean
network is 3x128 ELU (the BC baseline's) with a *linear* output, as in the authors' mjrl code
(see ``GaussianMean``), on observations scaled by the demonstrations' mean and std; a
state-independent log-std starting at -1 (std 0.37),
delta = 0.05, 10 CG iterations, damping 1e-4, gamma 0.99, GAE lambda 0.97, a 2x128 value MLP
fitted to the lambda-returns (2 epochs, minibatch 64, Adam 1e-3) after each policy step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from col_core.learn.bc import mse
from col_core.learn.networks import Actor, _Scaled, mlp
from col_core.learn.onpolicy import gae


@dataclass(frozen=True)
class DAPGConfig:
    """DAPG hyper-parameters (SPEC §4 where it gives them)."""

    hidden: tuple[int, ...] = (128, 128, 128)
    activation: str = "elu"
    bc_epochs: int = 100
    bc_batch_size: int = 32
    bc_lr: float = 1e-3
    lambda0: float = 0.01
    lambda1: float = 0.99
    init_log_std: float = -1.0
    min_log_std: float = -3.0
    kl_delta: float = 0.05
    """Normalised NPG step size: the KL bound of each step (quadratic model)."""
    cg_iters: int = 10
    cg_damping: float = 1e-4
    steps_per_iter: int = 2000
    """Agent env steps per NPG iteration."""
    gamma: float = 0.99
    gae_lambda: float = 0.97
    vf_hidden: tuple[int, ...] = (128, 128)
    vf_lr: float = 1e-3
    vf_epochs: int = 2
    vf_batch_size: int = 64

    def __post_init__(self) -> None:
        if min(self.bc_epochs, self.bc_batch_size, self.cg_iters, self.steps_per_iter, self.vf_batch_size) < 1:
            raise ValueError("bc_epochs, batch sizes, cg_iters and steps_per_iter must be >= 1")
        if self.kl_delta <= 0 or self.bc_lr <= 0 or self.vf_lr <= 0 or self.cg_damping < 0:
            raise ValueError("kl_delta, learning rates > 0 and cg_damping >= 0 required")
        if self.lambda0 < 0 or not 0 <= self.lambda1 <= 1:
            raise ValueError("lambda0 >= 0 and lambda1 in [0, 1] required")


# ----------------------------------------------------------------------------- pure pieces
def demo_weight(iteration: int, max_advantage: float, lambda0: float = 0.01, lambda1: float = 0.99) -> float:
    """The weight of each demonstration sample at NPG iteration k: ``lambda0 lambda1^k max A``."""
    if iteration < 0:
        raise ValueError("iteration must be >= 0")
    return float(lambda0 * lambda1 ** iteration * max_advantage)


def conjugate_gradient(avp: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor, iters: int = 10,
                       tol: float = 1e-10) -> torch.Tensor:
    """Solve ``A x = b`` for symmetric positive-definite A given only ``v -> A v``."""
    x = torch.zeros_like(b)
    r, p = b.clone(), b.clone()
    rr = r @ r
    for _ in range(iters):
        if rr < tol:
            break
        ap = avp(p)
        alpha = rr / (p @ ap)
        x = x + alpha * p
        r = r - alpha * ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


class GaussianMean(Actor):
    """``mu(s)``: an MLP with a linear output on scaled observations (mjrl's Gaussian MLP).

    Not the project's tanh-bounded Actor: behaviour cloning the heuristic's many +-1 actions
    drives a tanh output into saturation, where the policy gradient through the mean vanishes
    and NPG can then only move the log-std. The env clips actions to its box.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=(128, 128, 128), activation: str = "elu"):
        super().__init__(obs_dim, act_dim, hidden, activation, bounded=False)


class GaussianPolicy(nn.Module):
    """``pi(a|s) = N(mu(s), diag(exp(log_std))^2)`` with a state-independent log-std."""

    def __init__(self, obs_dim: int, act_dim: int, hidden=(128, 128, 128), activation: str = "elu",
                 init_log_std: float = -1.0):
        super().__init__()
        self.mean = GaussianMean(obs_dim, act_dim, hidden, activation)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mu = self.mean(obs)
        return torch.distributions.Normal(mu, self.log_std.exp().expand_as(mu))

    def log_prob(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.dist(obs).log_prob(act).sum(-1)

    @torch.no_grad()
    def act(self, obs) -> np.ndarray:
        """The deterministic (mean) action: what evaluations fly."""
        return self.mean.act(obs)


def gaussian_kl(mu_old, log_std_old, mu, log_std) -> torch.Tensor:
    """Mean over states of KL(old || new) between diagonal Gaussians."""
    var_old, var = (2 * log_std_old).exp(), (2 * log_std).exp()
    kl = log_std - log_std_old + (var_old + (mu_old - mu) ** 2) / (2 * var) - 0.5
    return kl.sum(-1).mean()


def _flat(params) -> torch.Tensor:
    return torch.cat([p.reshape(-1) for p in params])


def set_flat_params(module: nn.Module, flat: torch.Tensor) -> None:
    i = 0
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(flat[i : i + p.numel()].view_as(p))
            i += p.numel()


def npg_step(policy: GaussianPolicy, obs, act, weights, fisher_obs, delta: float = 0.05, cg_iters: int = 10,
             damping: float = 1e-4) -> tuple[torch.Tensor, dict[str, float]]:
    """One normalised natural-gradient step; returns the new flat parameters (policy unchanged).

    ``g = grad mean_i(log pi(a_i|s_i) w_i)`` (w: advantages, or the demo weight on demo rows);
    ``F v`` = Hessian-vector product of the mean KL(pi_old || pi) over ``fisher_obs`` at pi_old,
    plus ``damping v``; ``x = CG(F, g)``; step ``sqrt(2 delta / g.x) x``.
    """
    params = [p for p in policy.parameters()]
    theta = _flat(params).detach()
    surrogate = (policy.log_prob(obs, act) * weights).mean()
    g = _flat(torch.autograd.grad(surrogate, params)).detach()
    with torch.no_grad():
        mu_old = policy.mean(fisher_obs)
        log_std_old = policy.log_std.detach().clone()
    kl = gaussian_kl(mu_old, log_std_old, policy.mean(fisher_obs), policy.log_std.expand_as(mu_old))
    grad_kl = _flat(torch.autograd.grad(kl, params, create_graph=True))

    def fvp(v: torch.Tensor) -> torch.Tensor:
        return _flat(torch.autograd.grad(grad_kl @ v, params, retain_graph=True)).detach() + damping * v

    x = conjugate_gradient(fvp, g, cg_iters)
    shs = float(g @ x)
    alpha = math.sqrt(2 * delta / shs) if shs > 0 else 0.0
    return theta + alpha * x, {"surrogate": float(surrogate.detach()), "grad_norm": float(g.norm()), "step_size": alpha,
                               "predicted_kl": 0.5 * alpha ** 2 * float(x @ fvp(x))}


def policy_kl(policy: GaussianPolicy, old_params: torch.Tensor, new_params: torch.Tensor, obs) -> float:
    """KL(pi_old || pi_new) on ``obs`` (mean over states), leaving ``policy`` at ``new_params``."""
    set_flat_params(policy, old_params)
    with torch.no_grad():
        mu_old, ls_old = policy.mean(obs), policy.log_std.clone()
        set_flat_params(policy, new_params)
        return float(gaussian_kl(mu_old, ls_old.expand_as(mu_old), policy.mean(obs),
                                 policy.log_std.expand_as(mu_old)))


# ----------------------------------------------------------------------------- the algorithm
class _Value(_Scaled):
    def __init__(self, obs_dim: int, hidden):
        super().__init__(obs_dim)
        self.net = mlp([obs_dim, *hidden, 1], "tanh")

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.scale(obs)).squeeze(-1)


class DAPG:
    """BC pre-training (``pretrain``) then augmented NPG iterations (``iterate``)."""

    def __init__(self, obs_dim: int, act_dim: int, config: DAPGConfig | None = None, seed: int = 0):
        self.config = c = config or DAPGConfig()
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.policy = GaussianPolicy(obs_dim, act_dim, c.hidden, c.activation, c.init_log_std)
        self.value = _Value(obs_dim, c.vf_hidden)
        self.vf_opt = torch.optim.Adam(self.value.parameters(), lr=c.vf_lr)
        self.iteration = 0
        self._obs = None

    def act(self, obs) -> np.ndarray:
        return self.policy.act(obs)

    def set_obs_scaling(self, mean, std) -> None:
        self.policy.mean.set_obs_scaling(mean, std)
        self.value.set_obs_scaling(mean, std)

    def pretrain(self, obs, actions) -> dict[str, float]:
        """BC of the mean: MSE, ``bc_epochs`` shuffled passes, minibatch ``bc_batch_size``, Adam."""
        c = self.config
        o, a = torch.as_tensor(np.asarray(obs, np.float32)), torch.as_tensor(np.asarray(actions, np.float32))
        opt = torch.optim.Adam(self.policy.mean.parameters(), lr=c.bc_lr)
        for _ in range(c.bc_epochs):
            perm = torch.as_tensor(self.rng.permutation(len(o)))
            for s in range(0, len(o), c.bc_batch_size):
                idx = perm[s : s + c.bc_batch_size]
                loss = mse(self.policy.mean(o[idx]), a[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
        with torch.no_grad():
            return {"loss_bc": float(mse(self.policy.mean(o), a))}

    def collect(self, env: gym.Env, steps: int) -> dict[str, np.ndarray]:
        """``steps`` transitions of the stochastic policy; episodes continue across calls."""
        c = self.config
        rows = {k: [] for k in ("obs", "act", "rew", "done")}
        returns, ep_ret = [], getattr(self, "_ep_ret", 0.0)
        for _ in range(steps):
            if self._obs is None:
                self._obs, _ = env.reset(seed=int(self.rng.integers(2**31)))
                ep_ret = 0.0
            o = torch.as_tensor(np.asarray(self._obs, np.float32)).reshape(1, -1)
            with torch.no_grad():
                a = self.policy.dist(o).sample()[0].numpy()
            nxt, r, term, trunc, _ = env.step(a)
            ep_ret += float(r)
            if trunc and not term:  # time limit: bootstrap, as SB3 does
                with torch.no_grad():
                    r = float(r) + c.gamma * self._v(nxt)
            for k, v in zip(rows, (self._obs, a, r, float(term or trunc))):
                rows[k].append(v)
            self._obs = nxt
            if term or trunc:
                self._obs = None
                returns.append(ep_ret)
        self._ep_ret = ep_ret
        out = {k: np.asarray(v, np.float32) for k, v in rows.items()}
        with torch.no_grad():
            last = 0.0 if self._obs is None else self._v(self._obs)
            values = self.value(torch.as_tensor(out["obs"])).numpy()
        out["adv"], out["ret"] = (x.astype(np.float32) for x in gae(out["rew"], values, out["done"], last,
                                                                    c.gamma, c.gae_lambda))
        out["episode_returns"] = np.asarray(returns)
        return out

    def _v(self, obs) -> float:
        return float(self.value(torch.as_tensor(np.asarray(obs, np.float32))[None]))

    def iterate(self, batch: dict[str, np.ndarray], demo_obs, demo_act) -> dict[str, float]:
        """One augmented NPG step on ``batch`` (from ``collect``) and the demos, then the value fit."""
        c = self.config
        adv = (batch["adv"] - batch["adv"].mean()) / (batch["adv"].std() + 1e-8)
        w = demo_weight(self.iteration, float(adv.max()), c.lambda0, c.lambda1)
        obs = torch.as_tensor(np.concatenate([batch["obs"], np.asarray(demo_obs, np.float32)]))
        act = torch.as_tensor(np.concatenate([batch["act"], np.asarray(demo_act, np.float32)]))
        weights = torch.as_tensor(np.concatenate([adv, np.full(len(demo_obs), w, np.float32)]))
        agent_obs = torch.as_tensor(batch["obs"])
        old = _flat(self.policy.parameters()).detach()
        new, info = npg_step(self.policy, obs, act, weights, agent_obs, c.kl_delta, c.cg_iters, c.cg_damping)
        kl = policy_kl(self.policy, old, new, agent_obs)
        with torch.no_grad():
            self.policy.log_std.clamp_(min=c.min_log_std)
        vf = self._fit_value(batch["obs"], batch["ret"])
        self.iteration += 1
        return {**info, "kl": kl, "demo_weight": w, "vf_loss": vf,
                "log_std": float(self.policy.log_std.detach().mean())}

    def _fit_value(self, obs, ret) -> float:
        c = self.config
        o, y = torch.as_tensor(obs), torch.as_tensor(ret)
        loss = torch.zeros(())
        for _ in range(c.vf_epochs):
            perm = torch.as_tensor(self.rng.permutation(len(o)))
            for s in range(0, len(o), c.vf_batch_size):
                idx = perm[s : s + c.vf_batch_size]
                loss = ((self.value(o[idx]) - y[idx]) ** 2).mean()
                self.vf_opt.zero_grad(set_to_none=True)
                loss.backward()
                self.vf_opt.step()
        return float(loss.detach())

    def state_dict(self) -> dict:
        return {"algo": "DAPG", "config": asdict(self.config), "iteration": self.iteration,
                "policy": self.policy.state_dict(), "value": self.value.state_dict()}


def train_dapg(env_id: str, demos, config: DAPGConfig | None = None, seed: int = 0, env_steps: int = 50_000,
               eval_fn: Callable[[DAPG], dict] | None = None, eval_every: int = 10_000,
               log: Callable[[dict], None] | None = None) -> tuple[DAPG, list[dict]]:
    """BC pre-training on ``demos`` (a ``Transitions``), then NPG iterations up to ``env_steps``.

    Returns the algorithm and its history rows (``phase`` "after_pretraining" / "training" with
    ``eval_return`` when ``eval_fn`` is given, and one "iteration" row per NPG step).
    """
    torch.set_num_threads(1)
    env = gym.make(env_id)
    algo = DAPG(env.observation_space.shape[0], env.action_space.shape[0], config, seed)
    algo.set_obs_scaling(demos.obs.mean(0), demos.obs.std(0))
    history: list[dict] = []

    def emit(row: dict) -> None:
        history.append(row)
        if log is not None:
            log(row)

    emit({"phase": "pretrain", **algo.pretrain(demos.obs, demos.action)})
    if eval_fn is not None:
        emit({"phase": "after_pretraining", "env_steps": 0, **_eval_row(eval_fn(algo))})
    steps, next_eval = 0, eval_every
    while steps < env_steps:
        n = min(algo.config.steps_per_iter, env_steps - steps)
        batch = algo.collect(env, n)
        steps += n
        info = algo.iterate(batch, demos.obs, demos.action)
        er = batch["episode_returns"]
        emit({"phase": "iteration", "env_steps": steps,
              "train_return": float(er.mean()) if len(er) else math.nan, **info})
        if eval_fn is not None and eval_every and steps >= next_eval:
            emit({"phase": "training", "env_steps": steps, **_eval_row(eval_fn(algo))})
            next_eval += eval_every
    return algo, history


def _eval_row(res: dict) -> dict:
    return {"eval_return": res["mean_return"], "eval_success": res["success_rate"]}
