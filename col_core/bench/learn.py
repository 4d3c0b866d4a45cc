"""``col bench learn``: the seed's learning comparisons, reproduced at budgets that run here.

Tables (each printed with the command that produced it, and written as JSON under ``data/bench``):
- ``lunar``: LunarLanderContinuous dense or sparse, 20 demonstrations, BC / DDPG / CoL and the
  ablations over several seeds, for the clean heuristic and the simulated human as
  demonstrator; mean +- s.e. across seeds of the return right after pre-training ("start"),
  averaged over the training evaluations ("during", the seed's table metric) and at the end
  (100 episodes, "final"). Stable-Baselines3's TD3 at the same budget as an outside reference.
- ``quadrotor``: CoL from 5 pilot demonstrations against BC and DDPG on the sparse landing task
  (success rate and reward).
- ``throughput``: CoL updates per second against a bare torch loop (``throughput.py``).
- ``human-time``: the quadrotor in gusts by human minutes to 50 / 80 / 90 % success: the
  protocol's Demo-only, Int-only and CoL sessions beside the actor-critic learners that use human
  data (CoL, HG-DAgger, RLIF, RLPD; ``--methods``) in one table (``human_time.py``).

Every run's human time follows ``col_core.learn.human_time`` (``offline_time``): its
demonstrations flown, and its roll-outs watched when a person supervises them (HG-DAgger, RLIF);
each evaluation of a run is a point (human minutes so far, success) of its curve.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from col_core.bench import human_time
from col_core.bench.runner import check_ray_address, mean_se, parallel, require_ray
from col_core.cli import Opt, error, every, flat, parse
from col_core.learn.run import RunConfig, run
from col_core.learn.trainer import TrainConfig

LUNAR_METHODS = ("bc", "ddpg", "col", "col+qnorm", "col-pt", "col-bc", "bc+ddpg", "col+per")
SEED_TABLE = {  # SPEC §4, Lunar dense, mean +- s.e. over training, 3 seeds
    "col": "261.80 +- 22.53", "col-pt": "253.24 +- 46.50", "col+per": "245.24 +- 37.66",
    "ddpg": "152.98 +- 69.45", "bc": "-48.83 +- 27.68", "bc+ddpg": "-57.38 +- 50.11",
    "col-bc": "-105.65 +- 196.85",
}
#: The methods of the ``human-time`` table: CoL and the intervention baselines.
HUMAN_TIME_METHODS = ("col", "hg-dagger", "rlif", "rlpd")


@dataclass(frozen=True)
class LearnBenchConfig:
    """Budget of one table."""

    env_steps: int = 20_000
    """Env steps per run after pre-training."""
    pretrain_steps: int = 5_000
    """Pre-training updates of the methods that pre-train."""
    seeds: int = 3
    """Runs per (method, demonstrator) (seeds 0 .. N-1)."""
    eval_every: int = 5_000
    """Env steps between evaluations during training."""
    eval_episodes: int = 20
    """Episodes of each evaluation during training."""
    final_eval_episodes: int = 100
    """Episodes of the final evaluation (the protocol table: its evaluation landings)."""
    workers: int = 2
    """Parallel runs (processes, one torch thread each)."""
    demos: int = 20
    """Demonstration episodes of each run (Lunar)."""
    history: int | None = None
    """Observation history k of every learner (None: each env's default, ``run.default_history``)."""
    ray: str | None = None
    """Run as Ray tasks (extra col[ray]): ``--ray`` alone, a local Ray of --workers CPUs; with
    ADDRESS (auto, HOST:PORT, ray://HOST:10001) that cluster; after the positional arguments.
    None: ``workers`` processes (``bench.runner.parallel``)."""

    def __post_init__(self) -> None:
        if min(self.env_steps, self.seeds, self.eval_every, self.workers, self.demos) < 1:
            raise ValueError("env_steps, seeds, eval_every, workers and demos must be >= 1")
        if self.ray is not None:
            check_ray_address(self.ray)


def _job(args) -> dict:
    """One run in a worker process (one torch thread)."""
    env_id, algo, demonstrator, seed, cfg, overrides = args
    t0 = time.perf_counter()
    from col_core.learn.registry import ALGORITHMS

    train = TrainConfig(env_steps=cfg.env_steps, eval_every=cfg.eval_every, eval_episodes=cfg.eval_episodes,
                        final_eval_episodes=cfg.final_eval_episodes, seed=seed,
                        updates_per_step=ALGORITHMS[algo].updates_per_step)  # the recipe's (rlpd: 4)
    rc = RunConfig(env_id=env_id, algo=algo, demos=cfg.demos, demonstrator=demonstrator, train=train,
                   algo_overrides=overrides, history=cfg.history)
    history: list[dict] = []
    final = run(rc, progress=lambda row: history.append(row) if "eval_return" in row else None)
    start = next((h for h in history if h["phase"] == "after_pretraining"), final)
    during = [h["eval_return"] for h in history if h["phase"] == "training"]
    curve = human_curve(env_id, algo, history or [final], final.get("demo_samples", 0))
    return {"env": env_id, "algo": algo, "demonstrator": demonstrator, "seed": seed,
            "start": start["eval_return"], "during": float(np.mean(during)) if during else final["eval_return"],
            "final": final["eval_return"], "final_success": final["eval_success"],
            "curve": [(h["env_steps"], h["eval_return"]) for h in history],
            "demo_return": final.get("demo_return"), "history": final.get("history"),
            "human_samples": final.get("human_samples", 0),
            "human_curve": curve, "human_min": curve[-1][0] if curve else 0.0,
            "wall_s": round(time.perf_counter() - t0, 1)}


def human_curve(env_id: str, algo: str, rows: list[dict], demo_steps: int) -> list[tuple[float, float]]:
    """(human minutes so far, success) at each evaluation row of a run (``human_time.offline_time``
    at the env's real-time rate)."""
    import gymnasium as gym

    from col_core.learn.human_time import offline_time, step_hz
    from col_core.learn.registry import ALGORITHMS

    hz, supervised = step_hz(gym.make(env_id)), ALGORITHMS[algo].supervised is not None
    return [(offline_time(demo_steps or 0, int(r.get("env_steps", 0)), int(r.get("human_samples", 0)), supervised,
                          hz).minutes, float(r["eval_success"])) for r in rows]


def human_rows(results: list[dict], label=lambda r: f"{r['algo']} ({r['demonstrator']})") -> list[dict]:
    """Runs grouped by method for ``bench.human_time.table`` (runs without human data left out)."""
    groups: dict[str, list[dict]] = {}
    for r in results:
        if r.get("human_curve"):
            groups.setdefault(label(r), []).append(r)
    return [{"method": name, "curves": [r["human_curve"] for r in rs], "spent": [r["human_min"] for r in rs],
             "final": [r["final_success"] for r in rs]} for name, rs in groups.items()]


def _td3_job(args) -> dict:
    """Stable-Baselines3's TD3 with its defaults, evaluated like ours."""
    env_id, seed, cfg = args
    import gymnasium as gym
    import torch

    from col_core.evaluate import evaluate

    from stable_baselines3 import TD3
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model = TD3("MlpPolicy", gym.make(env_id), seed=seed, verbose=0, device="cpu")
    model.learn(total_timesteps=cfg.env_steps)
    policy = lambda obs: model.predict(obs, deterministic=True)[0]  # noqa: E731
    res = evaluate(gym.make(env_id), policy, cfg.final_eval_episodes, seed=TrainConfig().eval_seed)
    return {"env": env_id, "algo": "td3 (sb3)", "demonstrator": "-", "seed": seed, "start": math.nan,
            "during": math.nan, "final": res["mean_return"], "final_success": res["success_rate"],
            "curve": [], "demo_return": None, "wall_s": round(time.perf_counter() - t0, 1)}


def _done(k: int, n: int, r: dict) -> None:
    print(f"  [{k}/{n}] {r['algo']} {r['demonstrator']} seed {r['seed']}: start {r['start']:.1f}, "
          f"final {r['final']:.1f} ({r['wall_s']:.0f} s)", flush=True)


def _map(fn, jobs, workers: int, ray: str | None = None) -> list[dict]:
    """Run ``fn`` over ``jobs`` (results in order of ``jobs``) in this process, a process pool
    or Ray (``bench.runner.parallel``), printing a line as each finishes."""
    return parallel(fn, jobs, workers, ray, on_done=_done)


def _pretrained(algo: str) -> bool:
    """Whether ``algo`` has a pre-training phase (``--pretrain-steps`` applies to it)."""
    from col_core.learn.registry import ALGORITHMS, algo_config

    return ALGORITHMS[algo].config is not None and algo_config(algo).pretrain_steps > 0


def lunar_jobs(cfg: LearnBenchConfig, reward: str, methods, demonstrators):
    env_id = "LunarLanderContinuous-v3" if reward == "dense" else "col/LunarLanderContinuousSparse-v0"
    jobs = []
    for algo in methods:
        for dem in (demonstrators if algo != "ddpg" else ("-",)):
            for seed in range(cfg.seeds):
                overrides = {"pretrain_steps": cfg.pretrain_steps} if _pretrained(algo) else {}
                jobs.append((env_id, algo, dem if dem != "-" else "clean", seed, cfg, overrides))
    return env_id, jobs


def run_lunar(cfg: LearnBenchConfig, reward: str = "dense", methods=LUNAR_METHODS,
              demonstrators=("clean", "human"), td3: bool = True) -> list[dict]:
    env_id, jobs = lunar_jobs(cfg, reward, methods, demonstrators)
    results = _map(_job, jobs, cfg.workers, cfg.ray)
    for r in results:
        if r["algo"] == "ddpg":
            r["demonstrator"] = "-"
    if td3:
        results += _map(_td3_job, [(env_id, s, cfg) for s in range(cfg.seeds)], cfg.workers, cfg.ray)
    return results


def run_quadrotor(cfg: LearnBenchConfig, methods=("bc", "ddpg", "col", "col+qnorm")) -> list[dict]:
    qcfg = replace(cfg, demos=5)
    jobs = [("col/QuadrotorLanding-v0", algo, "clean", seed, qcfg,
             {"pretrain_steps": cfg.pretrain_steps} if _pretrained(algo) else {})
            for algo in methods for seed in range(cfg.seeds)]
    return _map(_job, jobs, cfg.workers, cfg.ray)


def _ms(values) -> str:
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    if not len(v):
        return "      -        "
    mean, se = mean_se(v)
    return f"{mean:8.1f} +- {se:5.1f}"


def table(results: list[dict], command: str, title: str, final_episodes: int = 100, success: bool = False,
          reference: dict | None = None) -> str:
    """The seed-shaped table; ``reference`` is the seed's column (default: its Lunar dense table)."""
    reference = SEED_TABLE if reference is None else reference
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["algo"], r["demonstrator"]), []).append(r)
    lines = [f"{title}", f"  command: {command}",
             f"  {'method':<10} {'demos':<6} {'n':>2} {'start (after PT)':>17} {'during training':>17} "
             f"{f'final ({final_episodes} ep)':>17} {'success' if success else '':>8}  seed's table"]
    for (algo, dem), rs in groups.items():
        succ = f"{100 * np.mean([r['final_success'] for r in rs]):7.1f}%" if success else " " * 8
        lines.append(f"  {algo:<10} {dem:<6} {len(rs):>2} {_ms(r['start'] for r in rs):>17} "
                     f"{_ms(r['during'] for r in rs):>17} {_ms(r['final'] for r in rs):>17} {succ}  "
                     f"{reference.get(algo, reference.get(algo.removesuffix('+qnorm'), ''))}")
    return "\n".join(lines)


def save(results: list[dict], name: str, root: Path = Path("data/bench")) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}.json"
    path.write_text(json.dumps(results, indent=1, default=str))
    return path


TABLES = ("lunar", "quadrotor", "protocol", "throughput", "human-time", "all")


@dataclass(frozen=True)
class LearnBench:
    """The seed's learning comparisons, reproduced at budgets that run here."""

    table: Annotated[str, tyro.conf.Positional]
    """The table: lunar, quadrotor, protocol, throughput, human-time or all."""
    budget: Annotated[LearnBenchConfig, flat] = LearnBenchConfig()
    reward: tuple[str, ...] = ("dense",)
    """Lunar's reward(s): dense, sparse."""
    methods: tuple[str, ...] = ()
    """The algorithms (default: every one on Lunar, each table's own on the quadrotor and human-time)."""
    demonstrators: tuple[str, ...] = ("clean", "human")
    """Lunar's demonstrators."""
    td3: bool = True
    """Stable-Baselines3's TD3 as the outside reference (``--no-td3``: skip it)."""
    participants: int = 4
    """Simulated participants (protocol and human-time tables)."""
    episode_counts: tuple[int, ...] = (4, 8, 12, 20)
    """Episodes per session (protocol and human-time tables)."""
    calm: bool = False
    """Protocol table in calm air, like the seed's demonstrations + interventions study."""


def options(argv: list[str] | None = None) -> LearnBench:
    """``col bench learn``'s command line, parsed (``--help``: the options; exit 2 on a bad one).

    ``--ray`` alone means a local Ray (``runner.LOCAL``), as ``--ray local``."""
    from col_core.bench.runner import ray_alone
    from col_core.learn.registry import ALGORITHMS

    args = ray_alone(sys.argv[1:] if argv is None else argv)  # --ray without its ADDRESS: a local Ray
    shown = {LearnBench: {"table": Opt(choices=TABLES), "budget": Opt(name=""), "reward": Opt(choices=("dense", "sparse")),
                          "methods": Opt(choices=tuple(ALGORITHMS)), "demonstrators": Opt(choices=("clean", "human")),
                          "td3": Opt(), "participants": Opt(), "episode_counts": Opt(), "calm": Opt()},
             LearnBenchConfig: every(LearnBenchConfig, history=Opt(metavar="K"), ray=Opt(metavar="ADDRESS"))}
    shown[LearnBenchConfig].pop("demos")  # 20, as the seed's Lunar study
    return parse(LearnBench, args, prog="col bench learn", shown=shown)


def main(argv: list[str] | None = None) -> int:
    """``col bench learn TABLE``: parse, run the table(s), print each with its command."""
    from col_core.bench import protocol, throughput
    from col_core.bench.runner import command_line
    from col_core.learn.history import DEFAULT_HISTORY
    from col_core.learn.registry import ALGORITHMS

    a = options(argv)
    cfg = a.budget
    if cfg.ray is not None:
        try:
            require_ray()
        except ImportError as e:
            error("col bench learn", str(e))
    cmd = command_line("learn", argv)
    if a.table in ("throughput", "all"):
        print(throughput.report(throughput.run()), flush=True)
    if a.table in ("lunar", "all"):
        for reward in a.reward:
            res = run_lunar(cfg, reward, a.methods or tuple(ALGORITHMS), a.demonstrators, td3=a.td3)
            title = (f"LunarLanderContinuous {reward}, {cfg.demos} demonstrations, {cfg.env_steps} env steps, "
                     f"{cfg.pretrain_steps} pre-training updates, {cfg.seeds} seeds (mean +- s.e. across seeds)")
            print(table(res, cmd, title, cfg.final_eval_episodes), flush=True)
            print(human_time.table(human_rows(res), "  human minutes to success (demonstrations flown, supervised "
                                                    "roll-outs watched)"), flush=True)
            print(f"  results: {save(res, f'lunar-{reward}')}", flush=True)
    if a.table in ("quadrotor", "all"):
        res = run_quadrotor(cfg, **({"methods": a.methods} if a.methods else {}))  # else: the table's own
        k = DEFAULT_HISTORY if cfg.history is None else cfg.history
        title = (f"Quadrotor landing (sparse, gusts), 5 pilot demonstrations, history k={k}, {cfg.env_steps} env "
                 f"steps, {cfg.pretrain_steps} pre-training updates, {cfg.seeds} seeds")
        # the seed reports no such table for its quadrotor task: no reference column
        print(table(res, cmd, title, cfg.final_eval_episodes, success=True, reference={}), flush=True)
        print(human_time.table(human_rows(res), "  human minutes to success (demonstrations flown, supervised "
                                                "roll-outs watched)"), flush=True)
        print(f"  results: {save(res, 'quadrotor')}", flush=True)
    if a.table in ("protocol", "all"):
        t0 = time.perf_counter()
        k = DEFAULT_HISTORY if cfg.history is None else cfg.history
        rows = protocol.run(participants=a.participants, episode_counts=a.episode_counts, workers=cfg.workers,
                            eval_episodes=cfg.final_eval_episodes, gusts=not a.calm, history=k, ray=cfg.ray)
        print(protocol.report(rows, cmd, time.perf_counter() - t0, history=k), flush=True)
    if a.table == "human-time":
        print(human_time_table(cfg, a.methods or HUMAN_TIME_METHODS, a.participants, a.episode_counts, cmd),
              flush=True)
    return 0


def human_time_table(cfg: LearnBenchConfig, methods, participants: int, episode_counts, command: str) -> str:
    """``human-time``: the protocol's conditions and the quadrotor runs of ``methods``, by human minutes."""
    from col_core.bench import protocol
    from col_core.learn.history import DEFAULT_HISTORY

    t0 = time.perf_counter()
    k = DEFAULT_HISTORY if cfg.history is None else cfg.history
    rows = protocol.run(participants=participants, episode_counts=episode_counts, workers=cfg.workers,
                        eval_episodes=cfg.final_eval_episodes, gusts=True, history=k, ray=cfg.ray)
    res = run_quadrotor(cfg, methods)
    print(f"  results: {save(res, 'human-time')}", flush=True)
    title = (f"Quadrotor landing in gusts, history k={k}, by human minutes ({time.perf_counter() - t0:.0f} s): "
             f"protocol {participants} participants x N = {'/'.join(map(str, episode_counts))} episodes, "
             f"{cfg.final_eval_episodes} evaluation landings; learners from 5 pilot demonstrations, {cfg.env_steps} env "
             f"steps, evaluated every {cfg.eval_every} over {cfg.eval_episodes}, {cfg.seeds} seeds")
    learners = human_rows(res, label=lambda r: f"{r['algo']} (actor-critic)" if r["algo"] != "hg-dagger"
                          else "hg-dagger (BC)")
    return human_time.table(protocol.human_rows(rows) + learners, title, command)
