"""How unsure the live policy is, and when it asks the person for help (robot-gated interventions).

The agent asks for help when its uncertainty at the state it is about to act on is high among
the uncertainties it has seen lately (ThriftyDAgger, AIM). The pieces, each a pure function or
a small object over plain numbers, so the live sim, the offline session and ``col bench requests``
share them:

- **Estimators** (``ESTIMATORS``), each ``[B]`` non-negative values for a batch of states:
  ``ensemble`` the disagreement of a BC ensemble's members (``BCConfig.ensemble``: the std of the
  members' actions, averaged over action dimensions); ``critic`` the spread of a critic
  ensemble's members at the policy's action (``CriticEnsemble``: the std of ``Q_i(s, pi(s))``);
  ``sensitivity`` how far the action moves when the observation is nudged by a few hundredths of
  its scale (any network, one member is enough); ``novelty`` the distance from the state to the
  nearest state the policy learnt from (in the actor's input scale; the policy is not
  consulted); ``classifier`` a learned "will need help" probability (``HelpClassifier``, fitted on
  earlier steps labelled by ``takeover_ahead``). ``policy_uncertainty`` picks the ensemble's
  disagreement for an ``EnsembleActor`` and the sensitivity for one network.
- **Scoring** an estimator against the person's take-overs: ``takeover_ahead`` labels each
  agent-flown step by whether the person takes over within the next ``horizon`` steps, and
  ``rank_auc`` is the area under the ROC curve from ranks (Mann-Whitney; ties count a half).
- **The request rule**: ``request_threshold`` is the ``1 - rate`` quantile of recent
  uncertainties, and ``RequestRule`` fires when the newest one is above the threshold of those
  before it, so on a steady stream it fires at the ``rate`` the trainer sets whatever the
  estimator's units.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import torch

from col_core.learn.networks import CriticEnsemble, EnsembleActor

ESTIMATORS = ("ensemble", "critic", "sensitivity", "novelty", "classifier")
SENSITIVITY_SCALE = 0.05
"""Std of the observation nudge of ``sensitivity``, in units of the actor's input scale."""
SENSITIVITY_SAMPLES = 8


def member_spread(values: torch.Tensor) -> torch.Tensor:
    """The members' disagreement: the std over the first (member) axis, averaged over every axis
    after the batch's. ``[n, B]`` or ``[n, B, ...]`` in, ``[B]`` out."""
    v = torch.as_tensor(values, dtype=torch.float32)
    if v.ndim < 2 or v.shape[0] < 2:
        raise ValueError(f"need [members >= 2, batch, ...] values, got shape {tuple(v.shape)}")
    spread = v.std(dim=0, unbiased=False)
    return spread.reshape(spread.shape[0], -1).mean(dim=1)


def _batch(obs) -> torch.Tensor:
    o = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    return o.reshape(1, -1) if o.ndim == 1 else o


@torch.no_grad()
def action_disagreement(actor: EnsembleActor, obs) -> torch.Tensor:
    """``[B]``: the std of the ensemble members' actions, averaged over action dimensions."""
    if not isinstance(actor, EnsembleActor):
        raise TypeError("action_disagreement needs an EnsembleActor (BCConfig.ensemble >= 2)")
    return member_spread(actor.member_outputs(_batch(obs)))


@torch.no_grad()
def critic_disagreement(critic: CriticEnsemble, actor, obs) -> torch.Tensor:
    """``[B]``: the std of the critic members' ``Q_i(s, pi(s))``."""
    if not isinstance(critic, CriticEnsemble):
        raise TypeError("critic_disagreement needs a CriticEnsemble (critic_ensemble >= 2)")
    o = _batch(obs)
    return member_spread(critic.member_values(o, actor(o)))


def _input_std(actor) -> torch.Tensor:
    net = actor.members[0] if isinstance(actor, EnsembleActor) else actor
    return net.obs_std


@torch.no_grad()
def sensitivity(actor, obs, scale: float = SENSITIVITY_SCALE, samples: int = SENSITIVITY_SAMPLES,
                seed: int = 0) -> torch.Tensor:
    """``[B]``: the mean distance ``||pi(s + e) - pi(s)||`` over ``samples`` nudges ``e`` of std
    ``scale`` times the actor's input scale (its ``obs_std``); the same nudges for every call
    with the same ``seed``, so a value depends on the state alone."""
    if not scale > 0 or samples < 1:
        raise ValueError("scale > 0 and samples >= 1 required")
    o = _batch(obs)
    g = torch.Generator().manual_seed(int(seed))
    noise = torch.randn((samples, *o.shape), generator=g) * (scale * _input_std(actor))
    base = actor(o)
    moved = actor((o[None] + noise).reshape(-1, o.shape[-1])).reshape(samples, *base.shape)
    return (moved - base[None]).norm(dim=-1).mean(dim=0)


def novelty(reference, obs, scale=None) -> torch.Tensor:
    """``[B]``: the Euclidean distance from each state to its nearest row of ``reference``
    (``[N, obs_dim]``: the states the policy learnt from), each dimension divided by ``scale``
    (e.g. the actor's ``obs_std``; None: unscaled)."""
    ref = torch.as_tensor(np.asarray(reference, dtype=np.float32))
    o = _batch(obs)
    if ref.ndim != 2 or len(ref) == 0 or ref.shape[1] != o.shape[1]:
        raise ValueError("reference must be a non-empty [N, obs_dim] array of the states' width")
    if scale is not None:
        s = torch.as_tensor(np.asarray(scale, dtype=np.float32)).reshape(1, -1)
        ref, o = ref / s, o / s
    return torch.cdist(o, ref).min(dim=1).values


class HelpClassifier:
    """"Will the person take over soon?": a small MLP on the (standardised) state, fitted by
    class-balanced cross-entropy on agent-flown steps labelled by ``takeover_ahead``;
    ``__call__`` gives the probability per state."""

    def __init__(self, obs_dim: int, hidden: int = 64, seed: int = 0):
        torch.manual_seed(seed)
        self.net = torch.nn.Sequential(torch.nn.Linear(obs_dim, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, 1))
        self.mean, self.std = torch.zeros(obs_dim), torch.ones(obs_dim)

    def fit(self, obs, label, updates: int = 300, lr: float = 3e-3) -> HelpClassifier:
        x = _batch(obs)
        y = torch.as_tensor(np.asarray(label, dtype=np.float32)).reshape(-1)
        if len(x) != len(y) or len(y) == 0:
            raise ValueError("need as many labels as states, at least one")
        self.mean, self.std = x.mean(0), x.std(0).clamp(min=1e-3)
        pos = float(y.sum())
        weight = torch.tensor((len(y) - pos) / pos if pos > 0 else 1.0)
        opt = torch.optim.Adam(self.net.parameters(), lr=lr, weight_decay=1e-4)
        for _ in range(updates):
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                self.net((x - self.mean) / self.std).squeeze(-1), y, pos_weight=weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return self

    @torch.no_grad()
    def __call__(self, obs) -> torch.Tensor:
        return torch.sigmoid(self.net((_batch(obs) - self.mean) / self.std).squeeze(-1))


POLICY_ESTIMATORS = ("auto", "ensemble", "sensitivity")
REQUEST_ESTIMATORS = (*POLICY_ESTIMATORS, "classifier")
"""What the offline session's request rule may read: a policy-only estimator, or ``HelpClassifier``
refitted after each supervised episode on the person's unasked take-overs (the policy's
estimator until a take-over has been seen)."""
"""What ``policy_uncertainty`` computes: "auto" an ensemble's disagreement, else the sensitivity."""


def policy_uncertainty(actor, features, estimator: str = "auto") -> float:
    """One state's uncertainty of a policy alone (the live sim, the offline session)."""
    if estimator not in POLICY_ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r}; choose from {POLICY_ESTIMATORS}")
    if estimator == "ensemble" or (estimator == "auto" and isinstance(actor, EnsembleActor)):
        return float(action_disagreement(actor, features)[0])
    return float(sensitivity(actor, features)[0])


def rank_auc(scores, labels) -> float:
    """Area under the ROC curve of ``scores`` for the binary ``labels``: the chance that a
    positive outscores a negative, ties counting a half (from average ranks). NaN when one
    class is missing."""
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    y = np.asarray(labels, dtype=bool).reshape(-1)
    if len(s) != len(y):
        raise ValueError("scores and labels must have the same length")
    if not np.isfinite(s).all():
        raise ValueError("scores must be finite")
    pos, neg = int(y.sum()), int((~y).sum())
    if pos == 0 or neg == 0:
        return float("nan")
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    i = 0
    while i < len(s):  # average ranks (1-based) over runs of equal scores
        j = i
        while j + 1 < len(s) and sorted_s[j + 1] == sorted_s[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return float((ranks[y].sum() - pos * (pos + 1) / 2.0) / (pos * neg))


def takeover_ahead(human, episode, horizon: int, asked=None) -> tuple[np.ndarray, np.ndarray]:
    """Labels for scoring an estimator: ``(label, scored)`` per step. A step is ``scored`` when
    the agent flew it; its ``label`` is whether the person takes over (a human step after an
    agent step of the same episode) within the next ``horizon`` steps of that episode. A
    take-over whose first step is marked in ``asked`` (it answered a request) labels nothing."""
    h = np.asarray(human, dtype=bool).reshape(-1)
    ep = np.asarray(episode).reshape(-1)
    if len(h) != len(ep):
        raise ValueError("human and episode must have the same length")
    if horizon < 1:
        raise ValueError("horizon must be >= 1")
    n = len(h)
    onset = np.zeros(n, dtype=bool)
    onset[1:] = h[1:] & ~h[:-1] & (ep[1:] == ep[:-1])
    if asked is not None:
        onset &= ~np.asarray(asked, dtype=bool).reshape(-1)
    label = np.zeros(n, dtype=bool)
    for t in np.flatnonzero(onset):
        lo = t - horizon
        span = np.arange(max(lo, 0), t)
        label[span[ep[span] == ep[t]]] = True
    return label, ~h


def request_threshold(recent, rate: float) -> float:
    """The uncertainty above which a fraction ``rate`` of ``recent`` lies (its ``1 - rate`` quantile)."""
    if not 0.0 < rate < 1.0:
        raise ValueError("rate must be in (0, 1)")
    r = np.asarray(recent, dtype=np.float64).reshape(-1)
    if len(r) == 0:
        raise ValueError("need at least one recent uncertainty")
    return float(np.quantile(r, 1.0 - rate))


class RequestRule:
    """Ask for help when the newest uncertainty tops the ``1 - rate`` quantile of the ``window``
    before it; silent until ``warmup`` values are seen. ``rate`` is the trainer's target share of
    agent steps with a request; ``update`` is called once per agent-flown step."""

    def __init__(self, rate: float = 0.05, window: int = 300, warmup: int = 30):
        if not 0.0 < rate < 1.0:
            raise ValueError("rate must be in (0, 1)")
        if window < 2 or not 1 <= warmup <= window:
            raise ValueError("window >= 2 and 1 <= warmup <= window required")
        self.rate, self.warmup = float(rate), int(warmup)
        self.recent: deque[float] = deque(maxlen=int(window))
        self.fired = 0
        self.seen = 0

    def threshold(self) -> float | None:
        return request_threshold(self.recent, self.rate) if len(self.recent) >= self.warmup else None

    def update(self, uncertainty: float) -> bool:
        u = float(uncertainty)
        if not math.isfinite(u):
            raise ValueError("uncertainty must be finite")
        thr = self.threshold()
        fire = thr is not None and u > thr
        self.recent.append(u)
        self.seen += 1
        self.fired += int(fire)
        return fire
