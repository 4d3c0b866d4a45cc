"""Rewards from people: credit assignment, the human reward model R_H, the intervention reward R_I.

The last two CoL stages (SPEC §1: learning from evaluation, then RL) drive the critic with
rewards that come from the person, not from the task:

- ``credit_weights``: a live "good"/"bad" press at step k refers to what the person saw some
  time before it. Like TAMER (Knox & Stone 2009; Deep TAMER, Warnell et al. 2018), the press is
  credited to the steps in a window before it, each step weighted by the probability that the
  person's delay covers that step: w_i = P(delay in [(k - i - 1) dt, (k - i) dt]) for a delay
  density over [delay_min, delay_max]. TAMER's reasoning: people react to events with a delay
  of a few hundred milliseconds to about a second, and the reward is meant for what they were
  looking at, not for the step at which the button happens to register. Deep TAMER uses a
  uniform density over [0.2, 4] s (Atari Bowling is slow); Knox's TAMER a gamma-shaped one. Our
  default is **uniform over [0.3, 1.5] s** (3 to 16 steps at 10.5 Hz): the simulated evaluator
  presses 0.3-0.8 s after the state it judges and judges the motion of the 0.5 s before that,
  and the autopilot turns a stick into velocity with a ~0.4 s lag, so the actions responsible
  for what was judged lie about 0.3-1.7 s before the press; 1.5 s trims the least likely tail.
- ``RewardModel`` (R_H): a small MLP classifier p(good | s, a), reward ``r_max (2 p - 1)`` in
  [-r_max, r_max] (the form of CyberSteer's reward, SPEC §6). Trained by weighted binary
  cross-entropy from evaluation labels (good = +1, bad = -1, weighted by credit), and from
  demonstrations vs agent behaviour like an inverse-RL discriminator: human-flown (s, a) good,
  the agent's proposals the human overrode bad, optionally random actions at human states bad
  (CyberSteer #1's "non-human behaviour").
- ``intervention_reward`` (R_I): negative on the steps of a take-over and on the window before
  it, scaled by how far the agent's proposal was from the human's action; zero elsewhere.
- ``RelabelledSampler`` and ``human_reward``: the hook that gives the CoL actor-critic these
  rewards without a second copy of the algorithm: batches are relabelled at sampling time, so
  ``CoL.update`` / ``col_loss`` run unchanged and a refitted R_H takes effect at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from col_core.envs.quadrotor.landing import CONTROL_HZ  # the live task's (the default credit window)
from col_core.learn.networks import PairNet
from col_core.learn.types import Batch



# ----------------------------------------------------------------------------- credit assignment
@dataclass(frozen=True)
class CreditConfig:
    """The delay window over which a live label is credited (seconds)."""

    delay_min: float = 0.3
    delay_max: float = 1.5
    shape: str = "uniform"
    """"uniform" over [delay_min, delay_max], or "gamma": a gamma density (shape ``gamma_k``,
    scale ``gamma_theta``) truncated to the window (TAMER's gamma-shaped credit)."""
    gamma_k: int = 2
    gamma_theta: float = 0.28
    control_hz: float = CONTROL_HZ

    def __post_init__(self) -> None:
        if not 0.0 <= self.delay_min < self.delay_max:
            raise ValueError("need 0 <= delay_min < delay_max")
        if self.shape not in ("uniform", "gamma"):
            raise ValueError('shape must be "uniform" or "gamma"')
        if self.gamma_k < 1 or self.gamma_theta <= 0 or self.control_hz <= 0:
            raise ValueError("gamma_k >= 1, gamma_theta > 0 and control_hz > 0 required")


def _gamma_cdf(x: np.ndarray, k: int, theta: float) -> np.ndarray:
    """CDF of the gamma distribution with integer shape ``k`` (Erlang): closed form."""
    z = np.maximum(x, 0.0) / theta
    total = np.zeros_like(z)
    term = np.ones_like(z)
    for m in range(k):
        if m:
            term = term * z / m
        total = total + term
    return 1.0 - np.exp(-z) * total


def _window_cdf(x: np.ndarray, c: CreditConfig) -> np.ndarray:
    """CDF of the delay density restricted (and renormalised) to [delay_min, delay_max]."""
    x = np.clip(x, c.delay_min, c.delay_max)
    if c.shape == "uniform":
        return (x - c.delay_min) / (c.delay_max - c.delay_min)
    lo, hi = _gamma_cdf(np.array([c.delay_min, c.delay_max]), c.gamma_k, c.gamma_theta)
    return (_gamma_cdf(x, c.gamma_k, c.gamma_theta) - lo) / (hi - lo)


def credit_weights(press_step: int, n_steps: int, config: CreditConfig | None = None) -> np.ndarray:
    """Credit of one press over the ``n_steps`` steps of an episode.

    Step ``i`` is on screen over ``[i dt, (i + 1) dt)``; a press stamped ``k`` happens at
    ``k dt``. Step i gets ``P(delay in [(k - i - 1) dt, (k - i) dt])``: zero for steps at or
    after the press and outside the window. The weights sum to 1 unless part of the window
    falls before step 0 (a press early in the episode); ``k`` may be >= ``n_steps`` (a press
    after the episode ended).
    """
    c = config or CreditConfig()
    if n_steps < 0:
        raise ValueError("n_steps must be >= 0")
    dt = 1.0 / c.control_hz
    i = np.arange(n_steps, dtype=np.float64)
    hi = (press_step - i) * dt
    lo = hi - dt
    return np.maximum(_window_cdf(hi, c) - _window_cdf(lo, c), 0.0)


def label_credit(labels, n_steps: int, config: CreditConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-step training targets from several live labels ``[(step, label), ...]``.

    Returns ``(target, weight)``, each ``[n_steps]``: ``weight[i]`` is the total credit step i
    received and ``target[i]`` the credit-weighted mean label (in [-1, 1]; 0 where no credit).
    Cross-entropy is linear in the target, so one sample per step with these values is exactly
    one sample per (press, step) pair with that pair's weight, TAMER's training set.
    """
    weight = np.zeros(n_steps)
    weighted = np.zeros(n_steps)
    for step, label in labels:
        w = credit_weights(int(step), n_steps, config)
        weight += w
        weighted += w * float(label)
    target = np.divide(weighted, weight, out=np.zeros(n_steps), where=weight > 0)
    return target, weight


def stored_label_credit(labels, n_steps: int, replay_weight: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Per-step training targets from labels as the store holds them (a range of steps each).

    ``labels`` is ``[(t_start, t_end, label, source), ...]`` with the range inclusive and label
    +1 / -1. A "live" press's range is already its credit window (the sim stores the steps
    0.3-1.5 s before it), so its credit is spread uniformly and sums to 1, as one press does in
    ``credit_weights``; any other source (a range or a whole episode marked on a replay, a
    deliberate judgement of each step) gives ``replay_weight`` to every step of its range.
    Ranges are clipped to the episode. Returns ``(target, weight)`` like ``label_credit``.
    """
    if n_steps < 0 or replay_weight < 0:
        raise ValueError("n_steps and replay_weight must be >= 0")
    weight, weighted = np.zeros(n_steps), np.zeros(n_steps)
    for t_start, t_end, label, source in labels:
        lo, hi = max(0, int(t_start)), min(n_steps - 1, int(t_end))
        if hi < lo:
            continue
        w = 1.0 / (int(t_end) - int(t_start) + 1) if source == "live" else replay_weight
        weight[lo:hi + 1] += w
        weighted[lo:hi + 1] += w * float(label)
    target = np.divide(weighted, weight, out=np.zeros(n_steps), where=weight > 0)
    return target, weight


def episode_credit(n_steps: int, last_s: float | None = 2.0, weight: float = 0.5,
                   control_hz: float = CONTROL_HZ) -> np.ndarray:
    """Per-step weight of the whole-episode label: ``weight`` on each of the last ``last_s``
    seconds of steps (the final approach and touchdown decide the outcome); every step if
    ``last_s`` is None."""
    out = np.zeros(n_steps)
    if n_steps == 0:
        return out
    k = n_steps if last_s is None else min(n_steps, max(1, round(last_s * control_hz)))
    out[n_steps - k:] = weight
    return out


# ----------------------------------------------------------------------------- intervention reward
def intervention_reward(agent_actions, human_actions, human, window_s: float = 1.0,
                        control_hz: float = CONTROL_HZ) -> np.ndarray:
    """R_I of one intervention episode: the reward of the *agent's* action at each step.

    With ``d_t = ||a_agent,t - a_human,t|| / (2 sqrt(act_dim))`` (the stick box's diagonal, so
    d is in [0, 1]): on a take-over step ``R_I = -d_t`` (the proposal the human overrode); on
    the agent's own steps in the ``window_s`` seconds before a take-over starts at step s,
    ``R_I = -d_s`` (the actions that led there, scaled by the size of the correction the human
    had to make); 0 elsewhere. Where windows overlap, the larger penalty wins; a window never
    changes the R_I of an earlier take-over's steps.

    Args:
        agent_actions: [n, act_dim] the agent's proposals (finite on take-over steps).
        human_actions: [n, act_dim] the human's actions (read on take-over steps only).
        human: [n] bool, True where the human was in control.
        window_s: length of the window before each take-over, s.
        control_hz: steps per second.
    """
    a = np.asarray(agent_actions, dtype=np.float64)
    h = np.asarray(human_actions, dtype=np.float64)
    mask = np.asarray(human, dtype=bool).reshape(-1)
    if a.ndim != 2 or a.shape != h.shape or len(mask) != len(a):
        raise ValueError("agent_actions and human_actions [n, act_dim] and human [n] required")
    if window_s < 0:
        raise ValueError("window_s must be >= 0")
    r = np.zeros(len(a))
    if not mask.any():
        return r
    if not np.isfinite(a[mask]).all() or not np.isfinite(h[mask]).all():
        raise ValueError("actions must be finite on take-over steps")
    d = np.zeros(len(a))
    d[mask] = np.linalg.norm(a[mask] - h[mask], axis=1) / (2.0 * math.sqrt(a.shape[1]))
    r[mask] = -d[mask]
    w = round(window_s * control_hz)
    starts = np.flatnonzero(mask & ~np.r_[False, mask[:-1]])
    for s in starts:
        before = np.arange(max(0, s - w), s)
        before = before[~mask[before]]  # the agent's own steps only
        r[before] = np.minimum(r[before], -d[s])
    return r


# ----------------------------------------------------------------------------- reward model
@dataclass(frozen=True)
class RewardModelConfig:
    """The human reward model R_H and what it learns from."""

    hidden: tuple[int, ...] = (64, 64)
    activation: str = "elu"
    lr: float = 1e-3
    batch_size: int = 256
    fit_steps: int = 500
    """Minibatch updates per ``fit`` call (warm-started: a refit continues from the last fit)."""
    r_max: float = 1.0
    """Rewards lie in [-r_max, r_max]: ``r_max (2 p(good | s, a) - 1)``."""
    demo_weight: float = 1.0
    """Weight of each human-flown (s, a) as a "good" sample."""
    override_weight: float = 1.0
    """Weight of each agent proposal the human overrode as a "bad" sample."""
    random_weight: float = 0.25
    """Weight of a uniformly random action at each human state as a "bad" sample (0: none)."""
    weight_decay: float = 1e-4

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.batch_size < 1 or self.fit_steps < 0 or self.r_max <= 0:
            raise ValueError("lr > 0, batch_size >= 1, fit_steps >= 0 and r_max > 0 required")
        if min(self.demo_weight, self.override_weight, self.random_weight, self.weight_decay) < 0:
            raise ValueError("weights must be >= 0")


class LearnedRewardBase:
    """What the cycle needs of a learned reward R(s, a) around ``self.net`` (a scaled network):
    ``reward_tensor`` (subclasses), ``__call__``, ``set_obs_scaling`` and checkpoints. Shared by
    ``RewardModel`` and the inverse-RL rewards (``gail.py``: GAIL's discriminator, ``gcl.py``: GCL's cost)."""

    config_cls: type
    obs_dim: int
    act_dim: int

    def set_obs_scaling(self, mean, std) -> None:
        self.net.set_obs_scaling(mean, std)

    def reward_tensor(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def __call__(self, obs, actions) -> np.ndarray:
        """The reward for one (s, a) or a batch; numpy in, numpy float32 out."""
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        single = o.ndim == 1
        r = self.reward_tensor(o.reshape(-1, self.obs_dim), a.reshape(-1, self.act_dim)).numpy()
        return r[0] if single else r

    def state_dict(self) -> dict:
        return {"algo": type(self).__name__, "config": asdict(self.config), "obs_dim": self.obs_dim,
                "act_dim": self.act_dim, "updates": self.updates,
                "net": self.net.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        if (state["obs_dim"], state["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError("checkpoint was made for other observation/action sizes")
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
        self.updates = int(state["updates"])

    @classmethod
    def from_state_dict(cls, state: dict):
        model = cls(state["obs_dim"], state["act_dim"], cls.config_cls(**_tuples(state["config"])))
        model.load_state_dict(state)
        return model


class RewardModel(LearnedRewardBase):
    """R_H(s, a) = r_max (2 sigmoid(f(s, a)) - 1), f an MLP; ``fit``, ``__call__``, checkpoints."""

    config_cls = RewardModelConfig

    def __init__(self, obs_dim: int, act_dim: int, config: RewardModelConfig | None = None, seed: int = 0):
        self.config = config or RewardModelConfig()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        c = self.config
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.net = PairNet(obs_dim, act_dim, c.hidden, c.activation)  # logits
        self.opt = torch.optim.Adam(self.net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        self.updates = 0

    def fit(self, obs, actions, labels, weights, steps: int | None = None,
            progress: Callable[[int, int], None] | None = None) -> dict[str, float]:
        """Weighted cross-entropy on labels in [-1, 1] (target p = (label + 1) / 2).

        Minibatches are drawn with probability proportional to ``weights`` (samples of zero
        weight are never drawn), which is the weighted loss in expectation. ``progress(done,
        total)`` is called after each update (the worker's progress bar).
        """
        o, a, y, w = _fit_arrays(obs, actions, labels, weights, self.obs_dim, self.act_dim)
        steps = self.config.fit_steps if steps is None else int(steps)
        prob = w / w.sum()
        target = torch.as_tensor((y + 1.0) / 2.0, dtype=torch.float32)
        ot, at = torch.as_tensor(o), torch.as_tensor(a)
        loss = torch.zeros(())
        for i in range(steps):
            idx = torch.as_tensor(self.rng.choice(len(o), size=self.config.batch_size, p=prob))
            logits = self.net(ot[idx], at[idx])
            loss = nn.functional.binary_cross_entropy_with_logits(logits, target[idx])
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.updates += 1
            if progress is not None:
                progress(i + 1, steps)
        with torch.no_grad():
            p = torch.sigmoid(self.net(ot, at)).numpy()
        agree = ((p > 0.5) == (y > 0)) | (y == 0)
        return {"loss": float(loss.detach()), "accuracy": float(np.sum(w * agree) / w.sum()), "samples": float(len(o))}

    @torch.no_grad()
    def reward_tensor(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """R_H on tensors [B, obs_dim], [B, act_dim] -> [B] (no gradient)."""
        return self.config.r_max * torch.tanh(0.5 * self.net(obs, action))  # = r_max (2 sigmoid - 1)


def _tuples(config: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}


def _fit_arrays(obs, actions, labels, weights, obs_dim: int, act_dim: int):
    o = np.asarray(obs, dtype=np.float32)
    a = np.asarray(actions, dtype=np.float32)
    y = np.asarray(labels, dtype=np.float64).reshape(-1)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    n = len(y)
    if o.shape != (n, obs_dim) or a.shape != (n, act_dim) or w.shape != (n,) or n == 0:
        raise ValueError(f"need obs [n, {obs_dim}], actions [n, {act_dim}], labels and weights [n], n > 0")
    if not (np.isfinite(o).all() and np.isfinite(a).all() and np.isfinite(y).all() and np.isfinite(w).all()):
        raise ValueError("reward data contains NaN or inf")
    if (np.abs(y) > 1).any() or (w < 0).any() or w.sum() <= 0:
        raise ValueError("labels must lie in [-1, 1] and weights be >= 0 with a positive sum")
    return o, a, y, w


class RewardData:
    """The growing training set of R_H: (s, a, label in [-1, 1], weight), with its source."""

    SOURCES = ("demonstration", "override", "random", "evaluation", "outcome")

    def __init__(self, obs_dim: int, act_dim: int):
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self._parts: list[tuple[np.ndarray, ...]] = []

    def add(self, obs, actions, labels, weights, source: str) -> None:
        """Append samples (``labels`` and ``weights`` scalars or one per sample); those of zero
        weight are dropped."""
        if source not in self.SOURCES:
            raise ValueError(f"unknown source {source!r}")
        n = len(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim))
        if n == 0:
            return
        y = np.broadcast_to(np.asarray(labels, dtype=np.float64), (n,))
        w = np.broadcast_to(np.asarray(weights, dtype=np.float64), (n,))
        keep = w > 0
        o = np.asarray(obs, dtype=np.float32).reshape(n, self.obs_dim)[keep]
        a = np.asarray(actions, dtype=np.float32).reshape(n, self.act_dim)[keep]
        self._parts.append((o, a, y[keep].copy(), w[keep].copy(), np.full(int(keep.sum()), source)))

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(obs, actions, labels, weights, sources), concatenated."""
        if not self._parts:
            return (np.zeros((0, self.obs_dim), np.float32), np.zeros((0, self.act_dim), np.float32),
                    np.zeros(0), np.zeros(0), np.zeros(0, dtype="<U13"))
        return tuple(np.concatenate(cols) for cols in zip(*self._parts))

    def __len__(self) -> int:
        return sum(len(p[2]) for p in self._parts)

    def count(self, source: str) -> int:
        return sum(len(p[2]) for p in self._parts if len(p[4]) and p[4][0] == source)


def add_demonstrations(data: RewardData, obs, actions, config: RewardModelConfig,
                       rng: np.random.Generator) -> None:
    """Human-flown (s, a) as good; with ``random_weight``, a random action at each as bad."""
    data.add(obs, actions, 1.0, config.demo_weight, "demonstration")
    if config.random_weight > 0 and len(obs):
        random = rng.uniform(-1.0, 1.0, size=np.shape(actions)).astype(np.float32)
        data.add(obs, random, -1.0, config.random_weight, "random")


def add_overrides(data: RewardData, obs, agent_actions, config: RewardModelConfig) -> None:
    """The agent's proposals that the human overrode, as bad (inverse-RL discriminator's negatives)."""
    data.add(obs, agent_actions, -1.0, config.override_weight, "override")


def add_evaluations(data: RewardData, obs, actions, live, episode_label: int,
                    credit: CreditConfig | None = None, episode_last_s: float | None = 2.0,
                    episode_weight: float = 0.5) -> None:
    """One evaluated episode: its live labels with TAMER credit, and its whole-episode label
    on the final ``episode_last_s`` seconds (``episode_credit``)."""
    n = len(obs)
    target, weight = label_credit(live, n, credit)
    data.add(obs, actions, target, weight, "evaluation")
    if episode_label:
        hz = (credit or CreditConfig()).control_hz
        data.add(obs, actions, float(episode_label), episode_credit(n, episode_last_s, episode_weight, hz), "outcome")


# ----------------------------------------------------------------------------- the reward hook
RewardFn = Callable[[Batch], torch.Tensor]


def human_reward(model: RewardModel, stored_weight: float = 1.0) -> RewardFn:
    """``r = R_H(s, a) + stored_weight * stored reward``.

    The stored reward of a transition holds what is not a function of (s, a) alone: R_I on the
    steps of and before take-overs, and (an RL option) the env's sparse reward.
    """
    def reward(batch: Batch) -> torch.Tensor:
        return model.reward_tensor(batch.obs, batch.action) + stored_weight * batch.reward
    return reward


class RelabelledSampler:
    """Any sampler (``sample(n) -> Batch``) whose batches get ``reward_fn(batch)`` as reward.

    The hook through which the CoL actor-critic learns from human rewards: ``CoL.update`` and
    ``col_loss`` are unchanged (TD target ``r + gamma Q'(s', pi'(s'))`` with the new r).
    """

    def __init__(self, sampler, reward_fn: RewardFn):
        self.sampler, self.reward_fn = sampler, reward_fn

    def sample(self, n: int) -> Batch:
        batch = self.sampler.sample(n)
        return batch._replace(reward=self.reward_fn(batch).detach().to(torch.float32).reshape(-1))
