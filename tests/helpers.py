"""Helpers shared by test files of more than one module (no tests here).

Test modules import these from ``tests.helpers``, never from one another.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import msgspec
import numpy as np
import torch
import zstandard

from app.actor_critic import ActorCriticSettings, EpisodeData
from app.control import parse_message
from app.store import StepRecord, Store
from app.store.rows import EpisodeRow, LabelRow, MetricRow, StepRow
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
                            select_block=0, delay_compensation=0.0)  # the seed's pairs: tests count buffer rows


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


def episode_row(id: int, mode: str, **fields) -> EpisodeRow:
    """A store row of an ended episode for pure tests (``fields`` override the defaults)."""
    return EpisodeRow(**{"id": id, "run_id": 1, "index": 0, "mode": mode, "seed": 0, "model_hash": "test",
                         "policy_version": None, "started_at": 0.0, "ended_at": 1.0, "outcome": None, "success": None,
                         "ret": None, "n_steps": 0, "human_steps": 0, "interventions": 0, "stalled_steps": 0,
                         "label": None} | fields)  # fmt: skip


def step_row(t: int, obs, action, agent_action, controller: str, terminated: bool = False, episode_id: int = 1) -> StepRow:
    """A store row of a recorded step for pure tests."""
    return StepRow(id=t + 1, episode_id=episode_id, run_id=1, t=t, wall_time=1000.0 + t, obs=obs, action=action,
                   agent_action=agent_action, controller=controller, reward=0.0, terminated=terminated,
                   truncated=False, handover=False, stalled=False, requested=False, mj_state=np.zeros(3), gust=None)


def label_row(id: int, episode_id: int, label: str, t_start: int, t_end: int, source: str) -> LabelRow:
    """A store row of a stored label for pure tests."""
    return LabelRow(id=id, episode_id=episode_id, user_id=None, label=label, t_start=t_start, t_end=t_end,
                    source=source, window_s=None, created_at=0.0, client_id=f"key-{id}")


def metric_row(name: str, value: float, version: int | None = None) -> MetricRow:
    """A store row of a metric for pure tests."""
    return MetricRow(id=1, run_id=1, time=0.0, version=version, name=name, value=value)



def fly_episode(store: Store, run_id: int, index: int, seed: int = 0, max_steps: int = 60,
                human: range = range(10, 25)) -> int:  # fmt: skip
    """Record one ended episode flown by the scripted pilot (steps in ``human`` marked as the human's)."""
    env, pilot = QuadrotorLandingEnv(gusts=False), QuadrotorPilot()
    obs, _ = env.reset(seed=seed)
    ep = store.start_episode(run_id=run_id, index=index, mode="intervention", seed=seed, model_hash="test")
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
    store.add_steps(episode_id=ep, steps=steps)
    outcome = ("landed" if info.get("success") else "missed") if terminated else "timeout"
    store.end_episode(episode_id=ep, outcome=outcome, success=bool(info.get("success")), ret=ret, n_steps=len(steps),
                      human_steps=sum(s.controller == "human" for s in steps), interventions=1)  # fmt: skip
    return ep


# ----------------------------------------------------------------------------- the browser tests

CHROMIUM = "/usr/bin/chromium"  # Debian's package (apt-get install -y chromium); .ci/run installs it
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]  # fmt: skip


def fake_pad_script(connected: bool = True) -> str:
    """A Playwright init script: a standard-mapping gamepad behind ``navigator.getGamepads``, driven
    by ``window.__fakePad.set(axes, trigger)``; with ``connected=False`` it is absent (as a real pad
    before its first button press) until ``window.__fakePad.connect()``."""
    return """
(() => {
  const buttons = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
  const state = {axes: [0, 0, 0, 0], buttons, connected: %s};
  const pad = () => ({id: "Fake Gamepad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
                      timestamp: performance.now(), axes: state.axes.slice(),
                      buttons: state.buttons.map(b => ({...b})), vibrationActuator: null});
  const announce = () => { const e = new Event("gamepadconnected"); e.gamepad = pad(); window.dispatchEvent(e); };
  window.__fakePad = {
    set(axes, trigger) {
      state.axes = axes.slice();
      state.buttons[7] = {pressed: trigger, touched: trigger, value: trigger ? 1 : 0};
    },
    connect() { state.connected = true; announce(); },
  };
  Object.defineProperty(Navigator.prototype, "getGamepads", {
    value: () => [state.connected ? pad() : null, null, null, null], configurable: true});
  window.addEventListener("load", () => { if (state.connected) announce(); });
})();
""" % ("true" if connected else "false")


def sign_in(page, url: str, token: str) -> None:
    """Sign in on the page's own form at ``url`` (a server with auth on)."""
    page.goto(url)
    page.fill("#signin-token", token)
    page.click("#signin-form button[type=submit]")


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


# ----------------------------------------------------------------------------- real servers


@contextlib.contextmanager
def signed_server(data: Path, names=("tess", "rex"), role: str = "trainer"):
    """A real `col serve` with sign-in on (no viewer, worker or gusts) and users ``names`` of
    ``role``, for the ``with`` block: ``(server, {name: token})``; it sends the first one's token."""
    from app.bench.serverproc import Server
    from app.store import default_url

    with Store(default_url(data)) as store:
        tokens = {name: store.create_user(name=name, role=role)[1] for name in names}
    srv = Server(data, "--auth", "on", "--no-viewer", "--no-worker", "--no-gusts", token=tokens[names[0]]).start()
    try:
        yield srv, tokens
    finally:
        srv.stop()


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


# ----------------------------------------------------------------------------- loss tests

class LinearActor(torch.nn.Module):
    """pi(s) = w s on a 1-D state, for losses checked by hand."""

    def __init__(self, w: float):
        super().__init__()
        self.lin = torch.nn.Linear(1, 1, bias=False)
        with torch.no_grad():
            self.lin.weight.fill_(w)

    def forward(self, s):
        return self.lin(s)


# ----------------------------------------------------------------------------- exports
_MINARI_READ_BACK = r"""
import json, sys
import numpy as np, minari
from col_core.envs.quadrotor.state import set_mj_state
ds = minari.load_dataset(sys.argv[1])
out = {}
for ep in ds.iterate_episodes():
    i = ep.id
    out[f"{i}/observations"], out[f"{i}/actions"] = ep.observations, ep.actions
    out[f"{i}/rewards"], out[f"{i}/terminations"], out[f"{i}/truncations"] = ep.rewards, ep.terminations, ep.truncations
    for k, v in ep.infos.items():
        out[f"{i}/infos/{k}"] = np.asarray(v)
meta = list(ds.storage.get_episode_metadata(ds.episode_indices))
# replay episode 0 from its stored MuJoCo state in the recovered env
env = ds.recover_environment()
ep = next(ds.iterate_episodes([0]))
env.reset(seed=int(meta[0]["seed"]))
set_mj_state(env, ep.infos["mj_state"][0])
for a in ep.actions:
    obs, *_ = env.step(a)
out["replayed_final_obs"] = obs
out["replayed_position"] = env.unwrapped.drone_position()
np.savez(sys.argv[2], **out)
print(json.dumps({"n": ds.total_episodes, "size_mb": ds.storage.metadata["dataset_size"], "meta": [{k: (v.item() if hasattr(v, "item") else v) for k, v in m.items()}
                  for m in meta], "kwargs": env.spec.kwargs}))
"""


def minari_in_fresh_process(dataset_id: str, tmp_path: Path) -> tuple[dict, dict]:
    """Load Minari dataset ``dataset_id`` in a new Python process (``MINARI_DATASETS_PATH`` from the
    environment): every episode's arrays by ``"<id>/<key>"``, and its summary (episode metadata,
    the recovered env's kwargs); episode 0 replayed in the recovered env from its stored MuJoCo
    state (``replayed_final_obs``, ``replayed_position``)."""
    out = tmp_path / "read.npz"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    r = subprocess.run([sys.executable, "-c", _MINARI_READ_BACK, dataset_id, str(out)], capture_output=True, text=True,
                       env=env, cwd=tmp_path, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1]), dict(np.load(out))


# ----------------------------------------------------------------------------- flying a sim by hand

def fly_with_pilot(sim, control, steps, takeover=lambda t: True):
    """Tick the loop by hand with the scripted pilot's sticks as the 'human' input."""
    pilot = QuadrotorPilot()
    pilot.reset()
    for i in range(steps):
        obs = sim.episode.obs if sim.episode is not None else None
        axes = pilot.act(obs) if obs is not None else np.zeros(4)
        control.submit(human_msg(np.clip(axes, -1, 1), takeover(i), seq=i))
        was = sim.episode
        sim.tick()
        if sim.episode is None or sim.episode is not was:
            pilot.reset()
