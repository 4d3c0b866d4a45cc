"""``col bench export``: export speed (rows/s) of an hour of flying in every format.

An hour at the task's 10.5 Hz is 37,800 steps. They are flown by the scripted pilot in gusts,
every other 40 steps handed to an "agent" (the same pilot, so both controllers and the agent's
proposals are in the data), written through ``Store.add_steps`` into a fresh SQLite store in a
temporary folder, episodes ended with their final state. Each format is then exported
``--repeats`` times into that folder; the report gives rows/s (mean +- s.e.) and the size on disk.
"""

from __future__ import annotations

import io
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.sim.env import ENV_ID, model_hash
from app.store import StepRecord, Store
from col_core.bench.runner import command_line, mean_se
from col_core.cli import parse
from col_core.envs.quadrotor.landing import CONTROL_HZ, QuadrotorLandingEnv
from col_core.envs.quadrotor.state import mj_state
from col_core.pilots import QuadrotorPilot


def fly_hour(store: Store, steps: int, seed: int = 0) -> int:
    """A run of ``steps`` recorded steps (whole episodes; the last one cut at ``steps``); its id."""
    run = store.create_run(name="bench-export", env_id=ENV_ID, config={"gusts": True, "history": 1})
    env, pilot, done, index, h = QuadrotorLandingEnv(gusts=True), QuadrotorPilot(), 0, 0, model_hash()
    while done < steps:
        pilot.reset()
        obs, _ = env.reset(seed=seed + index)
        ep = store.start_episode(run_id=run, index=index, mode="intervention", seed=seed + index, model_hash=h)
        records, ret, human = [], 0.0, 0
        while True:
            action = np.clip(np.asarray(pilot.act(obs), np.float32), -1, 1)
            who = "human" if (len(records) // 40) % 2 == 0 else "agent"
            state = mj_state(env)
            nxt, reward, term, trunc, info = env.step(action)
            records.append(StepRecord(len(records), time.time(), obs, action, action, who, reward, term, trunc,
                                      len(records) % 40 == 0 and len(records) > 0, state, info["gust"]))  # fmt: skip
            ret, human, obs = ret + reward, human + (who == "human"), nxt
            if term or trunc or done + len(records) >= steps:
                break
        store.add_steps(episode_id=ep, steps=records)
        outcome = ("landed" if info["success"] else "missed") if term else "timeout"
        store.end_episode(episode_id=ep, outcome=outcome, success=bool(info["success"]), ret=ret,
                          n_steps=len(records), human_steps=human, interventions=0, final_obs=obs,
                          final_mj_state=mj_state(env))  # fmt: skip
        done, index = done + len(records), index + 1
    return run


def _size(path: Path) -> int:
    return path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


@dataclass(frozen=True)
class ExportBenchConfig:
    """How much flying is exported, how often."""

    hours: float = 1.0
    """Flying time recorded (default 1 h = 37,800 steps)."""
    repeats: int = 3
    """Exports of each format (mean +- s.e.)."""

    def __post_init__(self) -> None:
        if not self.hours > 0 or self.repeats < 1:
            raise ValueError("--hours must be > 0 and --repeats >= 1")


def options(argv: list[str] | None = None) -> ExportBenchConfig:
    """``col bench export``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(ExportBenchConfig, argv, prog="col bench export", description=__doc__.split("\n\n")[0])


def main(argv: list[str] | None = None) -> int:
    args = options(argv)
    steps = int(round(args.hours * 3600 * CONTROL_HZ))
    with tempfile.TemporaryDirectory(prefix="col-bench-export-") as tmp:
        root = Path(tmp)
        os.environ["MINARI_DATASETS_PATH"] = str(root / "minari")
        store = Store(f"sqlite:///{root / 'col.db'}")
        t0 = time.perf_counter()
        run = fly_hour(store, steps)
        print(f"recorded {steps} steps ({args.hours:g} h at {CONTROL_HZ} Hz) in {time.perf_counter() - t0:.1f} s; "
              f"store {sum(_size(f) for f in root.glob('col.db*')) / 2**20:.1f} MiB", flush=True)  # fmt: skip
        print(f"{'format':<22} {'rows/s':>18} {'seconds':>8} {'MiB':>7}")
        for name, export in _formats(store, run, root).items():
            rates, secs, out = [], [], None
            for _ in range(args.repeats):
                t = time.perf_counter()
                out, rows = export()
                secs.append(time.perf_counter() - t)
                rates.append(rows / secs[-1])
            m, se = mean_se(rates)
            print(f"{name:<22} {m:>10,.0f} +- {se:>5,.0f} {np.mean(secs):>8.2f} {_size(out) / 2**20:>7.1f}", flush=True)
        store.close()
    print(f"command: {command_line('export', argv)}")
    return 0


def _formats(store: Store, run: int, root: Path) -> dict:
    from app.export.lerobot import export_lerobot
    from app.export.minari import export_minari
    from app.export.tables import export_tables

    def csv_route():
        path = root / "route.csv"
        buf = io.StringIO()
        n = store.export_steps_csv(run, buf)
        path.write_text(buf.getvalue())
        return path, n

    def tables(fmt):
        def go():
            out = export_tables(store, run, root / fmt, fmt)
            return root / fmt, out["steps"]["rows"]
        return go

    def minari(fmt):
        def go():
            out = export_minari(store, run, f"col/bench-{fmt}-v0", data_format=fmt, overwrite=True)
            return Path(out["path"]), out["steps"]
        return go

    def lerobot():
        out = export_lerobot(store, run, root / "lerobot", overwrite=True)
        return Path(out["path"]), out["frames"]

    return {"csv (GET export.csv)": csv_route, "csv tables": tables("csv"), "parquet tables": tables("parquet"),
            "minari hdf5": minari("hdf5"), "minari arrow": minari("arrow"), "lerobot v3": lerobot}  # fmt: skip
