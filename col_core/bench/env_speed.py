"""``col bench env``: how fast the quadrotor task runs, and what our Python costs over MuJoCo.

Figures (all on one core, single-threaded):
- control steps per second of ``QuadrotorLandingEnv.step`` (gusts on, a moving stick), and the
  real-time factor (control steps per second / 10.5 Hz);
- our physics rate (24 physics steps per control step) against bare ``mujoco.mj_step`` on the
  same model from the very states our run visited: for each control step, its start state is
  restored (not timed) and ``mj_step(m, d, nstep=24)`` runs with that step's last rotor
  command held (timed). Same model, same states, same contacts: the ratio is what the
  autopilot, gusts, contact checks and observations cost;
- for reference, bare ``mj_step(m, d)`` called once per physics step from Python.

Rounds alternate ours and bare so that the machine's background load hits both alike; the
medians over rounds and the median of the per-round ratios are reported.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from col_core.envs.quadrotor.landing import CONTROL_HZ, PHYSICS_PER_CONTROL, QuadrotorLandingEnv


@dataclass(frozen=True)
class EnvBenchConfig:
    """Size of the benchmark."""

    steps: int = 3000
    """Control steps per round for our env (the bare loop runs as many physics steps x 24)."""
    rounds: int = 5
    """Alternating rounds of ours and bare."""
    seed: int = 0
    """Seed of the stick's motion and of the episodes."""

    def __post_init__(self) -> None:
        if self.steps < 10 or self.rounds < 1:
            raise ValueError("steps >= 10 and rounds >= 1 required")


def _actions(n: int, seed: int) -> np.ndarray:
    """A slowly moving stick (so the autopilot works), kept near hover so episodes last."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None]
    phase = rng.uniform(0, 2 * np.pi, size=(1, 4))
    return (0.4 * np.sin(0.05 * t + phase)).astype(np.float32)


def _time_env(env: QuadrotorLandingEnv, actions: np.ndarray, seed: int) -> float:
    """Seconds spent inside ``step`` for ``len(actions)`` control steps (resets not counted)."""
    env.reset(seed=seed)
    total = 0.0
    for a in actions:
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        total += time.perf_counter() - t0
        if term or trunc:
            env.reset()
    return total


def _visited_states(env: QuadrotorLandingEnv, actions: np.ndarray, seed: int) -> list[np.ndarray]:
    """Replay the timed run (deterministic) and keep each control step's start state and ctrl."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    size = mujoco.mj_stateSize(env.model, spec)
    states = []
    env.reset(seed=seed)
    for a in actions:
        state = np.empty(size)
        mujoco.mj_getState(env.model, env.data, state, spec)
        _, _, term, trunc, _ = env.step(a)
        states.append((state, list(env.autopilot.last_thrusts)))
        if term or trunc:
            env.reset()
    return states


def _time_bare(model: mujoco.MjModel, states, nstep: int, calls: int = 1) -> float:
    """Seconds spent in ``mj_step`` advancing each recorded state by ``nstep * calls`` steps."""
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    total = 0.0
    for state, ctrl in states:
        mujoco.mj_setState(model, data, state, spec)
        data.ctrl[:] = ctrl
        t0 = time.perf_counter()
        for _ in range(calls):
            mujoco.mj_step(model, data, nstep)
        total += time.perf_counter() - t0
    return total


def run(config: EnvBenchConfig = EnvBenchConfig()) -> dict[str, float]:
    env = QuadrotorLandingEnv()
    actions = _actions(config.steps, config.seed)
    ours, bare, single, ratios = [], [], [], []
    _time_env(env, actions[:200], config.seed)  # warm-up
    for r in range(config.rounds):
        t_ours = _time_env(env, actions, config.seed + r)
        states = _visited_states(env, actions, config.seed + r)
        t_bare = _time_bare(env.model, states, PHYSICS_PER_CONTROL)
        t_single = _time_bare(env.model, states, 1, calls=PHYSICS_PER_CONTROL)
        ours.append(config.steps / t_ours)
        bare.append(config.steps * PHYSICS_PER_CONTROL / t_bare)
        single.append(config.steps * PHYSICS_PER_CONTROL / t_single)
        ratios.append((config.steps * PHYSICS_PER_CONTROL / t_ours) / bare[-1])
    ctrl = statistics.median(ours)
    return {
        "control_steps_per_s": ctrl,
        "real_time_factor": ctrl / CONTROL_HZ,
        "physics_steps_per_s": ctrl * PHYSICS_PER_CONTROL,
        "bare_mj_step_nstep24_per_s": statistics.median(bare),
        "bare_mj_step_single_per_s": statistics.median(single),
        "ratio_ours_to_bare": statistics.median(ratios),
        "rounds": config.rounds,
        "steps_per_round": config.steps,
    }


def report(result: dict[str, float], command: str) -> str:
    lines = [
        f"col bench env  (command: {command}; pid {os.getpid()}, 1 thread)",
        f"  quadrotor control steps/s     {result['control_steps_per_s']:10.0f}",
        f"  real-time factor (10.5 Hz)    {result['real_time_factor']:10.0f} x   (goal >= 100 x)",
        f"  our physics steps/s           {result['physics_steps_per_s']:10.0f}",
        f"  bare mj_step(nstep=24) /s     {result['bare_mj_step_nstep24_per_s']:10.0f}",
        f"  bare mj_step() per call /s    {result['bare_mj_step_single_per_s']:10.0f}",
        f"  ours / bare (median ratio)    {result['ratio_ours_to_bare']:10.2f}     (goal >= 0.5)",
        f"  medians over {result['rounds']} alternating rounds of {result['steps_per_round']} control steps",
    ]
    return "\n".join(lines)


def options(argv: list[str] | None = None) -> EnvBenchConfig:
    """``col bench env``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    from col_core.cli import parse

    return parse(EnvBenchConfig, argv, prog="col bench env", description="simulation speed of the quadrotor task")


def main(argv: list[str] | None = None) -> int:
    import torch

    from col_core.bench.runner import command_line

    config = options(argv)
    torch.set_num_threads(1)
    print(report(run(config), command_line("env", argv)))
    return 0
