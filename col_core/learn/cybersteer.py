"""CyberSteer (SPEC §6): an intrinsic reward learned from human demonstrations drives DDPG.

The seed's two hypotheses, both an "intrinsic reward module" in place of the task's reward:

- **#1, human-likeness** (``HumanLikeness``): a classifier ``p(human | s, a)`` trained on the
  human's (s, a) (label 1) against the robot's "magnitude-controlled random actions" (label 0,
  flown while the human could intervene); reward ``r = r_max (2 p - 1)`` (the seed's Eq.
  prob_human), in [-r_max, r_max].
- **#2, suggestion** (``ActionSuggester``): a behaviour-cloning network suggests the human's
  action ``a_BC``; reward ``r = r_max (1 - sqrt(a_MSE))``, ``a_MSE = mean((a_BC - a)^2)``: r_max
  at the suggestion and -r_max at the far end of the stick range (sqrt(a_MSE) = 2). The seed
  prints ``-r_max (1 - sqrt(a_MSE))``, which contradicts its own stated bounds (that form is
  -r_max at a_MSE = 0); we use the sign its text describes.

Both networks are the seed's: per frame two 3x3 convolutions (32 then 16 filters, stride 1, no
padding, ReLU, 2x2 max-pool after each), then 8 LSTM units over the three stacked frames (our
reading of "three frames stacked" with an LSTM: the sequence is the stack, oldest first), then
#1: the action joins the LSTM's last output, two FC x 64 (ReLU) and a sigmoid output, BCE;
#2: one FC x 64 (ReLU) and a sigmoid output per action axis (``a = 2 sigmoid - 1``), trained
by BCE against ``(a_H + 1) / 2`` as the seed says ("sigmoid ... binary cross-entropy"). Adam.

The learning stack sees the depth stack **min-pooled in blocks of 3 rows x 4 columns** (3 x 12
x 16, flattened to 576; ``DepthFeatures``), blocks of about 5 x 5.6 degrees: DDPG's networks
are the repo's MLPs (no conv encoder), and the reward networks score DDPG's minibatches, so a
12x smaller image keeps a run on one CPU core within minutes; 12 x 16 is also about the
smallest image on which the seed's two unpadded conv + pool stages still fit. Min (not mean)
pooling keeps the nearest obstacle in each block.

During RL the (simulated) human may take over (``HumanSupervisor``, the trainer's intervener);
each time ``refit_every`` new human samples have arrived, they join the reward network's human
data and it gets ``refit_steps`` minibatch updates (the seed's "batch update CyberSteer
network"). Rewards reach DDPG through ``col_core.learn.reward``'s hook: ``human_reward`` +
``RelabelledSampler`` relabel every sampled batch with the current network, so DDPG's update is
unchanged and a refit takes effect at once (``CyberSteerTrainer``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from col_core.envs.quadrotor.avoidance import IMAGE_H, IMAGE_W, N_FRAMES
from col_core.learn.reward import RelabelledSampler, human_reward
from col_core.learn.trainer import OffPolicyTrainer
from col_core.learn.types import Batch

POOL = (3, 4)  # rows, columns: blocks of about 4.9 x 5.6 degrees
FEATURE_SHAPE = (N_FRAMES, IMAGE_H // POOL[0], IMAGE_W // POOL[1])  # (3, 12, 16)
FEATURE_DIM = int(np.prod(FEATURE_SHAPE))  # 576


# ----------------------------------------------------------------------------- observations
def pool_depth(obs: np.ndarray) -> np.ndarray:
    """Min-pool the depth stack ``[..., 3, 36, 64]`` by 3x4 and flatten: ``[..., 576]`` float32."""
    o = np.asarray(obs, dtype=np.float32)
    lead = o.shape[:-3]
    (pr, pc), (_, h, w) = POOL, FEATURE_SHAPE
    o = o.reshape(*lead, N_FRAMES, h, pr, w, pc).min(axis=(-3, -1))
    return o.reshape(*lead, FEATURE_DIM)


class DepthFeatures(gym.ObservationWrapper):
    """The learning stack's observation: ``pool_depth`` of the env's depth stack.

    ``raw`` keeps the newest full observation: the simulated human looks at the full image.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (FEATURE_DIM,), np.float32)
        self.raw: np.ndarray | None = None

    def observation(self, observation):
        self.raw = observation
        return pool_depth(observation)


# ----------------------------------------------------------------------------- networks
class DepthEncoder(nn.Module):
    """Seed's conv stack per frame, then 8 LSTM units over the 3 frames: ``[B, 576] -> [B, 8]``.

    Per 12 x 16 frame: conv 3x3 -> 10 x 14 x 32, pool -> 5 x 7, conv 3x3 -> 3 x 5 x 16, pool ->
    1 x 2 x 16 = 32 features, the LSTM's input at each of the 3 steps.
    """

    def __init__(self, lstm_units: int = 8, shape: tuple[int, int, int] = FEATURE_SHAPE):
        super().__init__()
        self.shape = shape
        self.conv = nn.Sequential(
            nn.Conv2d(1, 32, 3), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(32, 16, 3), nn.ReLU(), nn.MaxPool2d(2), nn.Flatten(),
        )
        with torch.no_grad():
            n_flat = self.conv(torch.zeros(1, 1, *shape[1:])).shape[1]
        self.lstm = nn.LSTM(n_flat, lstm_units, batch_first=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        t, h, w = self.shape
        b = obs.shape[0]
        per_frame = self.conv(obs.reshape(b * t, 1, h, w)).reshape(b, t, -1)
        out, _ = self.lstm(per_frame)
        return out[:, -1]


class HumanClassifierNet(nn.Module):
    """CyberSteer #1: logit of ``p(human | s, a)``."""

    def __init__(self, act_dim: int, lstm_units: int = 8, hidden: int = 64):
        super().__init__()
        self.encoder = DepthEncoder(lstm_units)
        self.head = nn.Sequential(nn.Linear(lstm_units + act_dim, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.encoder(obs), action], dim=-1)).squeeze(-1)


class SuggestionNet(nn.Module):
    """CyberSteer #2: logits whose sigmoid, mapped to [-1, 1], is the suggested action."""

    def __init__(self, act_dim: int, lstm_units: int = 8, hidden: int = 64):
        super().__init__()
        self.encoder = DepthEncoder(lstm_units)
        self.head = nn.Sequential(nn.Linear(lstm_units, hidden), nn.ReLU(), nn.Linear(hidden, act_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))


# ----------------------------------------------------------------------------- pure rewards and losses
def classifier_reward(p_human: torch.Tensor, r_max: float = 1.0) -> torch.Tensor:
    """The seed's Eq. prob_human: ``r_max (2 p - 1)``, in [-r_max, r_max]."""
    return r_max * (2.0 * p_human - 1.0)


def suggestion_reward(action: torch.Tensor, suggested: torch.Tensor, r_max: float = 1.0) -> torch.Tensor:
    """``r_max (1 - sqrt(mean((a_BC - a)^2)))`` over the action axes, clamped to [-r_max, r_max]
    (for actions in [-1, 1] the clamp never bites: sqrt(MSE) <= 2)."""
    rmse = torch.sqrt(((suggested - action) ** 2).mean(dim=-1))
    return torch.clamp(r_max * (1.0 - rmse), -r_max, r_max)


def classifier_loss(net: HumanClassifierNet, obs, action, human) -> tuple[torch.Tensor, dict]:
    """BCE of ``p(human | s, a)`` against labels 1 (human) / 0 (non-human)."""
    logits = net(obs, action)
    loss = nn.functional.binary_cross_entropy_with_logits(logits, human)
    acc = ((logits > 0).float() == human).float().mean()
    return loss, {"loss": loss.detach(), "accuracy": acc}


def suggestion_loss(net: SuggestionNet, obs, action) -> tuple[torch.Tensor, dict]:
    """The seed's BC loss: BCE between ``sigmoid`` and ``(a_H + 1) / 2``; MSE reported."""
    logits = net(obs)
    loss = nn.functional.binary_cross_entropy_with_logits(logits, (action + 1.0) / 2.0)
    mse = ((2.0 * torch.sigmoid(logits) - 1.0 - action) ** 2).mean()
    return loss, {"loss": loss.detach(), "mse": mse.detach()}


# ----------------------------------------------------------------------------- the two reward modules
@dataclass(frozen=True)
class CyberSteerConfig:
    """The intrinsic reward module's networks, data use and update schedule."""

    variant: int = 1
    """1: human-likeness classifier; 2: BC suggestion."""
    r_max: float = 1.0
    """Rewards lie in [-r_max, r_max]."""
    lr: float = 1e-3
    """Adam's learning rate."""
    batch_size: int = 64
    fit_steps: int = 1500
    """Minibatch updates of the first fit, on the demonstrations (and random flight for #1)."""
    refit_steps: int = 100
    """Minibatch updates of each batch update on new intervention data."""
    refit_every: int = 100
    """New human (intervention) samples that trigger a batch update."""
    lstm_units: int = 8
    hidden: int = 64

    def __post_init__(self) -> None:
        if self.variant not in (1, 2):
            raise ValueError("variant must be 1 (classifier) or 2 (BC suggestion)")
        if self.r_max <= 0 or self.lr <= 0 or self.batch_size < 2:
            raise ValueError("r_max > 0, lr > 0 and batch_size >= 2 required")
        if min(self.fit_steps, self.refit_steps) < 0 or self.refit_every < 1:
            raise ValueError("fit_steps, refit_steps >= 0 and refit_every >= 1 required")


class _Module:
    """Shared by both modules: the human data, seeded minibatches, the update loop, checkpoints."""

    def __init__(self, act_dim: int, config: CyberSteerConfig, seed: int):
        self.config, self.act_dim = config, int(act_dim)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.net = self._make_net()
        self.opt = torch.optim.Adam(self.net.parameters(), lr=config.lr)
        self.human_obs = np.zeros((0, FEATURE_DIM), np.float32)
        self.human_act = np.zeros((0, act_dim), np.float32)
        self.updates = 0

    def _make_net(self) -> nn.Module:
        raise NotImplementedError

    def _loss(self) -> tuple[torch.Tensor, dict]:
        raise NotImplementedError

    def add_human(self, obs, actions) -> None:
        """Append human (s, a): demonstrations, or the samples of an intervention."""
        o, a = _check(obs, actions, self.act_dim)
        self.human_obs = np.concatenate([self.human_obs, o])
        self.human_act = np.concatenate([self.human_act, a])

    def fit(self, steps: int | None = None) -> dict[str, float]:
        """``steps`` Adam updates (default ``fit_steps``) on minibatches of the current data."""
        if not len(self.human_obs):
            raise ValueError("no human data to learn from")
        steps = self.config.fit_steps if steps is None else int(steps)
        metrics: dict = {}
        self.net.train()
        for _ in range(steps):
            loss, metrics = self._loss()
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.updates += 1
        self.net.eval()
        return {k: float(v) for k, v in metrics.items()}

    def _draw(self, obs: np.ndarray, act: np.ndarray, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        idx = self.rng.integers(0, len(obs), n)
        return torch.as_tensor(obs[idx]), torch.as_tensor(act[idx])

    def __call__(self, obs, actions) -> np.ndarray:
        """Reward of a batch of (s, a); numpy in, float32 numpy out."""
        o, a = _check(obs, actions, self.act_dim)
        return self.reward_tensor(torch.as_tensor(o), torch.as_tensor(a)).numpy()

    def state_dict(self) -> dict:
        return {"algo": type(self).__name__, "config": asdict(self.config), "act_dim": self.act_dim,
                "updates": self.updates, "net": self.net.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        if state["act_dim"] != self.act_dim or state["algo"] != type(self).__name__:
            raise ValueError("checkpoint was made for another module or action size")
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
        self.updates = int(state["updates"])


class HumanLikeness(_Module):
    """CyberSteer #1: ``r = r_max (2 p(human | s, a) - 1)``; balanced human / non-human batches."""

    def __init__(self, act_dim: int, config: CyberSteerConfig | None = None, seed: int = 0):
        super().__init__(act_dim, config or CyberSteerConfig(variant=1), seed)
        self.other_obs = np.zeros((0, FEATURE_DIM), np.float32)
        self.other_act = np.zeros((0, act_dim), np.float32)

    def _make_net(self) -> nn.Module:
        return HumanClassifierNet(self.act_dim, self.config.lstm_units, self.config.hidden)

    def add_nonhuman(self, obs, actions) -> None:
        """Append non-human (s, a): the robot's random actions (D_NH)."""
        o, a = _check(obs, actions, self.act_dim)
        self.other_obs = np.concatenate([self.other_obs, o])
        self.other_act = np.concatenate([self.other_act, a])

    def _loss(self):
        if not len(self.other_obs):
            raise ValueError("the classifier needs non-human data too")
        half = self.config.batch_size // 2
        ho, ha = self._draw(self.human_obs, self.human_act, half)
        oo, oa = self._draw(self.other_obs, self.other_act, self.config.batch_size - half)
        label = torch.cat([torch.ones(half), torch.zeros(self.config.batch_size - half)])
        return classifier_loss(self.net, torch.cat([ho, oo]), torch.cat([ha, oa]), label)

    @torch.no_grad()
    def p_human(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(obs, action))

    @torch.no_grad()
    def reward_tensor(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """[B, 576], [B, act_dim] -> [B] (no gradient): the ``RewardModel`` interface."""
        return classifier_reward(self.p_human(obs, action), self.config.r_max)


class ActionSuggester(_Module):
    """CyberSteer #2: ``r = r_max (1 - sqrt(MSE(a, a_BC(s))))``; also usable as a policy (``act``)."""

    def __init__(self, act_dim: int, config: CyberSteerConfig | None = None, seed: int = 0):
        super().__init__(act_dim, config or CyberSteerConfig(variant=2), seed)

    def _make_net(self) -> nn.Module:
        return SuggestionNet(self.act_dim, self.config.lstm_units, self.config.hidden)

    def _loss(self):
        o, a = self._draw(self.human_obs, self.human_act, self.config.batch_size)
        return suggestion_loss(self.net, o, a)

    @torch.no_grad()
    def suggest(self, obs: torch.Tensor) -> torch.Tensor:
        return 2.0 * torch.sigmoid(self.net(obs)) - 1.0

    @torch.no_grad()
    def reward_tensor(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return suggestion_reward(action, self.suggest(obs), self.config.r_max)

    def act(self, obs) -> np.ndarray:
        """The suggestion for one pooled observation (the BC policy on its own)."""
        o = torch.as_tensor(np.asarray(obs, np.float32)).reshape(1, FEATURE_DIM)
        return self.suggest(o)[0].numpy()


def make_module(act_dim: int, config: CyberSteerConfig, seed: int = 0) -> HumanLikeness | ActionSuggester:
    return (HumanLikeness if config.variant == 1 else ActionSuggester)(act_dim, config, seed)


def _check(obs, actions, act_dim: int) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(obs, dtype=np.float32).reshape(-1, FEATURE_DIM)
    a = np.asarray(actions, dtype=np.float32).reshape(-1, act_dim)
    if len(o) != len(a) or not (np.isfinite(o).all() and np.isfinite(a).all()):
        raise ValueError(f"obs [n, {FEATURE_DIM}] and actions [n, act_dim], finite, required")
    return o, a


# ----------------------------------------------------------------------------- data and interventions
class HumanSupervisor:
    """The trainer's intervener: a ``SimulatedHuman`` watching the full depth image.

    It resets the person at each episode's first step (the trainer does not announce resets).
    """

    def __init__(self, env: DepthFeatures, human):
        self.env, self.human = env, human

    def __call__(self, obs: np.ndarray, agent_action: np.ndarray) -> tuple[np.ndarray, bool]:
        if self.env.unwrapped.step_count == 0:
            self.human.reset()
        return self.human.supervise(self.env.raw, agent_action)


@dataclass
class CyberSteerData:
    """D_H (human-flown pooled obs and actions) and D_NH (the robot's random actions)."""

    human_obs: np.ndarray
    human_act: np.ndarray
    other_obs: np.ndarray
    other_act: np.ndarray
    demo_completion: float
    """Mean completion of the demonstration episodes."""


def collect_data(env: DepthFeatures, human, demo_episodes: int, random_episodes: int,
                 seed: int = 0, random_magnitude: float = 1.0) -> CyberSteerData:
    """The seed's data: ``demo_episodes`` flown by the human (D_H), then ``random_episodes`` of
    uniform random roll commands in [-m, m] while the human may take over (the robot's steps
    are D_NH, the human's join D_H). Episode i is seeded ``seed + i``."""
    rng = np.random.default_rng(seed)
    h_o, h_a, o_o, o_a, completions = [], [], [], [], []
    for ep in range(demo_episodes + random_episodes):
        human.reset()
        obs, _ = env.reset(seed=seed + ep)
        demo = ep < demo_episodes
        while True:
            if demo:
                action, by_human = human.act(env.raw), True
            else:
                proposal = rng.uniform(-random_magnitude, random_magnitude, 1).astype(np.float32)
                action, by_human = human.supervise(env.raw, proposal)
            (h_o if by_human else o_o).append(obs)
            (h_a if by_human else o_a).append(np.asarray(action, np.float32))
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        if demo:
            completions.append(info["completion"])
    as_arr = lambda rows, d: np.asarray(rows, np.float32).reshape(-1, d)  # noqa: E731
    return CyberSteerData(as_arr(h_o, FEATURE_DIM), as_arr(h_a, 1), as_arr(o_o, FEATURE_DIM),
                          as_arr(o_a, 1), float(np.mean(completions)) if completions else math.nan)


def init_module(data: CyberSteerData, config: CyberSteerConfig, seed: int = 0) -> tuple:
    """A CyberSteer module fitted on ``data``; returns ``(module, fit metrics)``."""
    module = make_module(1, config, seed)
    module.add_human(data.human_obs, data.human_act)
    if isinstance(module, HumanLikeness):
        module.add_nonhuman(data.other_obs, data.other_act)
    return module, module.fit()


# ----------------------------------------------------------------------------- the trainer
class _FnSampler:
    def __init__(self, fn):
        self.sample = fn


class CachedReward:
    """A ``RewardFn`` for ``RelabelledSampler``: the module's reward of each agent-buffer slot,
    memoised until the module is refitted or the slot overwritten.

    It returns exactly what relabelling every batch with the current module would (the module
    is deterministic in eval mode), but each transition goes through the conv-LSTM once per
    module version instead of once per draw: on one CPU core that is the difference between
    ~35 ms and ~1 ms of reward per DDPG update. Needs batches whose ``indices`` are agent
    buffer slots (DDPG: ``expert_fraction`` 0, no prioritized replay).
    """

    def __init__(self, module, capacity: int):
        self.module = module
        self.values = np.zeros(capacity, np.float32)
        self.valid = np.zeros(capacity, bool)
        self.computed = 0

    def invalidate(self, slots=None) -> None:
        """Forget the slots (all of them by default: the module has changed)."""
        if slots is None:
            self.valid[:] = False
        else:
            self.valid[slots] = False

    def __call__(self, batch: Batch) -> torch.Tensor:
        idx = batch.indices.numpy()
        if (idx < 0).any():
            raise ValueError("CachedReward needs batches that carry their buffer slots")
        todo = np.flatnonzero(~self.valid[idx])
        if len(todo):
            sel = torch.as_tensor(todo)
            self.values[idx[todo]] = self.module.reward_tensor(batch.obs[sel], batch.action[sel]).numpy()
            self.valid[idx[todo]] = True
            self.computed += len(todo)
        return torch.as_tensor(self.values[idx])


class CyberSteerTrainer(OffPolicyTrainer):
    """``OffPolicyTrainer`` whose batches are relabelled by a CyberSteer module, which is
    batch-updated on the human's interventions (every ``refit_every`` new human samples).

    ``cache=False`` relabels every batch through ``human_reward(module, stored_weight=0)``;
    ``cache=True`` (default) gives the same rewards through ``CachedReward``. Either way the
    env's hand-made reward stays in the buffer unused.
    """

    def __init__(self, env, eval_env, algo, config, module, intervener=None, log=None, cache: bool = True):
        ac = algo.config
        if cache and (ac.prioritized or ac.expert_fraction != 0.0 or ac.pretrain_steps):
            raise ValueError("the reward cache needs agent-buffer batches only (DDPG's settings)")
        super().__init__(env, eval_env, algo, config, log=log, intervener=intervener)
        self.module = module
        self.cache = CachedReward(module, ac.buffer_size) if cache else None
        self.reward_fn = self.cache or human_reward(module, stored_weight=0.0)
        self.sampler = RelabelledSampler(_FnSampler(lambda n: OffPolicyTrainer._sample(self, False)),
                                         self.reward_fn)
        self.module_updates = 0
        self._fed = 0  # expert-buffer rows (interventions) already given to the module

    def _sample(self, pretraining: bool) -> Batch:
        return self.sampler.sample(self.algo.config.batch_size)

    def _collect(self, obs: np.ndarray) -> np.ndarray:
        slot = self.env_steps % self.algo.config.buffer_size  # where this step's transition goes
        nxt = super()._collect(obs)
        if self.cache is not None:
            self.cache.invalidate(slot)
        if len(self.expert_buffer) - self._fed >= self.module.config.refit_every:
            self._refit()
        return nxt

    def _refit(self) -> None:
        """The seed's "batch update CyberSteer network" with the new intervention samples."""
        batch = self.expert_buffer.sample_indices(np.arange(self._fed, len(self.expert_buffer)))
        self.module.add_human(batch.obs.numpy(), batch.action.numpy())
        metrics = self.module.fit(self.module.config.refit_steps)
        self._fed = len(self.expert_buffer)
        self.module_updates += 1
        if self.cache is not None:
            self.cache.invalidate()
        self.log({"phase": "reward_update", "env_steps": self.env_steps,
                  "human_samples": len(self.module.human_obs), **metrics})
