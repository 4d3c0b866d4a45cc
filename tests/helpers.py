"""Helpers shared by test files of more than one module (no tests here).

Test modules import these from ``tests.helpers``, never from one another.
"""

from __future__ import annotations

import io
import json
import socket
import time
from dataclasses import replace
from pathlib import Path

import msgspec
import numpy as np
import zstandard

from app.actor_critic import ActorCriticSettings, EpisodeData
from app.control import parse_message
from app.store import StepRecord, Store
from col_core.envs.quadrotor.landing import CONTROL_HZ, QuadrotorLandingEnv
from col_core.learn.bc import BC, BCConfig
from col_core.pilots import QuadrotorPilot

REPO_ROOT = Path(__file__).resolve().parents[1]

# ----------------------------------------------------------------------------- the sim's input


def human_msg(axes, takeover=False, seq=0):
    """A parsed gamepad sample of the input websocket, as the sim's ``ControlState`` takes it."""
    return parse_message(json.dumps({"type": "input", "seq": seq, "axes": [float(a) for a in axes], "takeover": takeover,
                                     "source": "gamepad", "age_ms": 0}))


# ----------------------------------------------------------------------------- the actor-critic phase

#: The worker's actor-critic settings at toy sizes (a phase learns in seconds; no version selection).
TINY_ACTOR_CRITIC = ActorCriticSettings(refit_steps=20, updates_per_step=0.2,
                                        reward=replace(ActorCriticSettings().reward, fit_steps=30))
TINY_ACTOR_CRITIC = replace(TINY_ACTOR_CRITIC, col=replace(TINY_ACTOR_CRITIC.col, pretrain_steps=30, batch_size=32),
                            select_block=0)


def scored_episode(mode="rl", version=1, ret=0.8, human=False, outcome="landed", n=3) -> EpisodeData:
    """An episode of ``n`` zero steps flown by ``version`` with return ``ret`` (what the version selection scores)."""
    z = np.zeros((n, 15), np.float32)
    a = np.zeros((n, 4), np.float32)
    return EpisodeData(1, mode, z, a, a, np.full(n, human), z, np.zeros(n, np.float32), np.ones(n, bool),
                       version, ret, outcome)


def worker_checkpoint(obs_dim=15, act_dim=4, **meta) -> dict:
    """The state of a checkpoint as the worker publishes it (a fresh real-time BC learner, version 3)."""
    bc = BC(obs_dim, act_dim, BCConfig.realtime())
    return {**bc.state_dict(), "version": 3, "run_id": 1, "n_samples": 10, "last_step_id": 10,
            "data_time": 0.0, "time": 0.0, **meta}


# ----------------------------------------------------------------------------- recorded episodes


def fly_episode(store: Store, run_id: int, index: int, seed: int = 0, max_steps: int = 60,
                human: range = range(10, 25)) -> int:  # fmt: skip
    """Record one ended episode flown by the scripted pilot (steps in ``human`` marked as the human's)."""
    env, pilot = QuadrotorLandingEnv(gusts=False), QuadrotorPilot()
    obs, _ = env.reset(seed=seed)
    ep = store.start_episode(run_id, index, "intervention", seed=seed, model_hash="test")
    steps, ret, terminated, info = [], 0.0, False, {}
    for t in range(max_steps):
        action = pilot.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        who = "human" if t in human else "agent"
        steps.append(StepRecord(t, 1000.0 + t / CONTROL_HZ, obs, action, action, who, float(reward), terminated,
                                truncated, t in (human.start, human.stop), np.zeros(3), None))  # fmt: skip
        ret += float(reward)
        obs = next_obs
        if terminated or truncated:
            break
    store.add_steps(ep, steps)
    outcome = ("landed" if info.get("success") else "missed") if terminated else "timeout"
    store.end_episode(ep, outcome, bool(info.get("success")), ret, len(steps),
                      sum(s.controller == "human" for s in steps), 1)  # fmt: skip
    return ep


# ----------------------------------------------------------------------------- the browser tests

CHROMIUM = "/usr/bin/chromium"  # Debian's package (apt-get install -y chromium); .ci/run installs it


def not_blank(png: bytes) -> float:
    """The grey-level standard deviation of a screenshot (a blank one is ~0)."""
    from PIL import Image, ImageStat

    img = Image.open(io.BytesIO(png)).convert("L")
    return ImageStat.Stat(img).stddev[0]


def wait_for(pred, timeout, what):
    """``pred()``'s first true value, polled every 0.2 s; AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


# ----------------------------------------------------------------------------- sockets and viser
def free_port() -> int:
    """A loopback port nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_is_free(port: int) -> bool:
    """Whether a loopback port can be bound now."""
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def viser_messages(raw: bytes) -> list[dict]:
    """viser's wire format: two little-endian sizes, zstd-compressed msgpack, raw array buffers."""
    size = int.from_bytes(raw[0:8], "little")
    compressed = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + compressed], max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]
