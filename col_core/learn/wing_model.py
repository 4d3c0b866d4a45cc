"""The seed's learned dynamics model of the morphing wing, fitted on the SMA plant's data.

The morphing-wing chapter fits "three fully connected layers ... with 220, 160, and 130
neurons", ReLU, "followed by dropout connections (... 20% ...)", Adam on the mean squared error
of the predicted temperature and displacement, on wind-tunnel data; here on data of
``col/MorphingWing-v0`` (``col_core/envs/morphing.py``), the physics plant standing in for the
tunnel.

Input: the measured state (deflection over its maximum, (T - T_amb) / 100 K) and the voltage
over 8 V; output: the change of the state over the 1 s step (a residual: the state changes
little per step, so predicting the change keeps the targets' scale near the signal's). The
plant's martensite fraction and the branch it is on are hidden from both the seed's model and
this one, so the same (deflection, T, V) can be followed by different changes near a reversal:
an error floor no model of these inputs can beat.

``plant_data`` drives the plant with voltages held for a random 5-30 steps (a per-step random
voltage would keep the slow wire near one temperature and never show the transformation);
``rollout_error`` feeds the model its own predictions for a whole 200-step episode with the
recorded voltages, the seed's use of the model as a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from col_core.envs.morphing import DEFLECTION_MAX_DEG, EPISODE_STEPS, V_MAX, MorphingWingEnv

HIDDEN = (220, 160, 130)
DROPOUT = 0.2


@dataclass(frozen=True)
class PlantData:
    """Episodes of the plant: ``states[e, t]`` (2,), ``voltages[e, t]`` for t < 200 and the state after."""

    states: np.ndarray
    """[episodes, 201, 2]: normalised deflection and temperature."""
    voltages: np.ndarray
    """[episodes, 200]: normalised voltage (V / 8)."""

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(inputs [N, 3], state changes [N, 2]) of every step."""
        x = np.concatenate([self.states[:, :-1], self.voltages[..., None]], axis=-1).reshape(-1, 3)
        return x.astype(np.float32), (self.states[:, 1:] - self.states[:, :-1]).reshape(-1, 2).astype(np.float32)


def plant_data(episodes: int, seed: int) -> PlantData:
    """``episodes`` 200-step episodes of the plant under held random voltages."""
    env, rng = MorphingWingEnv(), np.random.default_rng(seed)
    states, volts = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed * 100_003 + e)
        s, v, hold, action = [obs[[0, 2]]], [], 0, 0.0
        for _ in range(EPISODE_STEPS):
            if hold == 0:
                action, hold = rng.uniform(-1.0, 1.0), int(rng.integers(5, 31))
            obs, *_, info = env.step(np.array([action], np.float32))
            hold -= 1
            s.append(obs[[0, 2]])
            v.append(info["voltage"] / V_MAX)
        states.append(s)
        volts.append(v)
    return PlantData(np.asarray(states, np.float64), np.asarray(volts, np.float64))


class WingModel(nn.Module):
    """MLP 220-160-130 (ReLU, dropout 0.2 after each layer): (state, voltage) -> state change."""

    def __init__(self, hidden: tuple[int, ...] = HIDDEN, dropout: float = DROPOUT):
        super().__init__()
        layers, width = [], 3
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU(), nn.Dropout(dropout)]
            width = h
        self.net = nn.Sequential(*layers, nn.Linear(width, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    @torch.no_grad()
    def step(self, state: np.ndarray, voltage: np.ndarray) -> np.ndarray:
        """Next states [n, 2] of states [n, 2] under normalised voltages [n] (eval mode: no dropout)."""
        self.eval()
        x = torch.as_tensor(np.concatenate([state, voltage[:, None]], axis=1), dtype=torch.float32)
        return state + self(x).numpy()


def fit(model: WingModel, data: PlantData, steps: int = 2000, batch: int = 128, lr: float = 1e-3, seed: int = 0) -> list[float]:
    """Adam on the MSE of the predicted state changes; returns the loss every 100 steps."""
    x, y = (torch.as_tensor(a) for a in data.pairs())
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    losses = []
    for i in range(steps):
        idx = torch.randint(len(x), (batch,), generator=gen)
        loss = ((model(x[idx]) - y[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i % 100 == 99:
            losses.append(float(loss.detach()))
    return losses


def _scale() -> np.ndarray:
    """Normalised units -> (deflection deg, temperature K)."""
    return np.array([DEFLECTION_MAX_DEG, 100.0])


def one_step_error(model: WingModel, data: PlantData) -> np.ndarray:
    """RMS error of the next state, (deflection deg, temperature K), over every step of ``data``."""
    n = data.voltages.shape[0]
    pred = model.step(data.states[:, :-1].reshape(-1, 2), data.voltages.reshape(-1)).reshape(n, -1, 2)
    return np.sqrt(((pred - data.states[:, 1:]) ** 2).mean(axis=(0, 1))) * _scale()


def rollout_error(model: WingModel, data: PlantData, horizon: int = EPISODE_STEPS) -> np.ndarray:
    """RMS error over ``horizon`` steps of the model fed its own predictions from each episode's start."""
    state, errors = data.states[:, 0].copy(), []
    for t in range(horizon):
        state = model.step(state, data.voltages[:, t])
        errors.append((state - data.states[:, t + 1]) ** 2)
    return np.sqrt(np.mean(errors, axis=(0, 1))) * _scale()


def persistence_error(data: PlantData) -> np.ndarray:
    """The one-step error of predicting no change (the floor a model must beat)."""
    return np.sqrt(((data.states[:, 1:] - data.states[:, :-1]) ** 2).mean(axis=(0, 1))) * _scale()



class LearnedWingEnv(MorphingWingEnv):
    """The wing task stepped by a learned ``WingModel`` instead of the plant (the seed's
    simulation model): the same observation, action, reward and 200-step episode; starts and
    set-points drawn from the plant's reset."""

    def __init__(self, model: WingModel):
        super().__init__()
        self.model = model
        self.state = np.zeros(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        self.state = obs[[0, 2]].astype(np.float64)
        return obs, info

    def step(self, action):
        a = float(np.clip(np.asarray(action, dtype=np.float64).reshape(1)[0], -1.0, 1.0))
        voltage = V_MAX / 2.0 * (a + 1.0)
        nxt = self.model.step(self.state[None], np.array([voltage / V_MAX]))[0]
        self.state = np.clip(nxt, [0.0, -1.0], [1.0, 2.0])
        self.steps += 1
        error = self.setpoint - self.state[0]
        obs = np.array([self.state[0], self.setpoint, self.state[1]], np.float32)
        info = {"deflection_deg": self.state[0] * DEFLECTION_MAX_DEG, "voltage": voltage, "error": error}
        return obs, float(np.exp(-error ** 2 - voltage / V_MAX)), False, self.steps >= EPISODE_STEPS, info


def tracking_error(env, policy, episodes: int, seed: int, tail: int = 50) -> float:
    """Mean |set-point - deflection| (deg) over the last ``tail`` steps of seeded episodes."""
    errs = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        last = []
        for _ in range(EPISODE_STEPS):
            obs, _, _, truncated, info = env.step(policy.act(obs))
            last.append(abs(info["error"]) * DEFLECTION_MAX_DEG)
            if truncated:
                break
        errs.append(np.mean(last[-tail:]))
    return float(np.mean(errs))
