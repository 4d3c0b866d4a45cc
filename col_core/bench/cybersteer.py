"""``col bench cybersteer``: CyberSteer #1 and #2 against DDPG on the hand-made reward (SPEC §6).

Per seed: the simulated human flies ``demo_episodes`` demonstrations (D_H) and supervises
``random_episodes`` of random roll commands (D_NH, its take-overs join D_H); CyberSteer #1's
classifier and #2's BC network are fitted on that data. Then three DDPG runs of ``env_steps``
steps each, identical but for the reward: the env's task-completion progress (the seed's
"human-engineered" baseline), #1's ``r_max (2 p - 1)``, #2's ``r_max (1 - sqrt(MSE))``. The
same simulated human may take over during all three runs (``--no-interventions``: never);
in #1 and #2 its samples batch-update the reward network. Each final policy flies
``eval_episodes`` seeded courses (the same for every method) with no one intervening.

References on the same evaluation courses: the scripted pilot, the simulated human, flying
straight (zero action), and #2's BC network flown as a policy (after the demonstrations,
before RL). Completion is the fraction of the 50 m course flown (the sum of the hand-made
rewards of an episode).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Annotated

import numpy as np
import torch

from col_core.bench.runner import mean_se
from col_core.cli import Opt, flat, parse
from col_core.envs.quadrotor.avoidance import QuadrotorAvoidanceEnv
from col_core.evaluate import evaluate
from col_core.learn.cybersteer import (
    FEATURE_DIM,
    CyberSteerConfig,
    CyberSteerTrainer,
    DepthFeatures,
    HumanSupervisor,
    collect_data,
    init_module,
)
from col_core.learn.ddpg import DDPG, DDPGConfig
from col_core.learn.trainer import OffPolicyTrainer, TrainConfig
from col_core.pilots import AvoidancePilot, avoidance_human

METHODS = ("ddpg", "cybersteer1", "cybersteer2")
LABELS = {"ddpg": "DDPG, hand-made reward (progress)", "cybersteer1": "DDPG + CyberSteer #1 (classifier)",
          "cybersteer2": "DDPG + CyberSteer #2 (BC suggestion)"}


@dataclass(frozen=True)
class CyberSteerBenchConfig:
    """Budget of the benchmark (the defaults are the budget the docs report)."""

    seeds: tuple[int, ...] = (0, 1)
    """Seeds of the runs (each: its own data, networks and courses)."""
    methods: tuple[str, ...] = METHODS
    """DDPG with the hand-made reward, with CyberSteer #1 and with CyberSteer #2."""
    env_steps: int = 3000
    """DDPG environment steps per run (~15 courses; what two shared CPU cores allowed here)."""
    learning_starts: int = 300
    """Environment steps of random actions before DDPG's first update."""
    demo_episodes: int = 10
    """Demonstrations by the simulated human (~2,000 steps; the seed had ~12,000)."""
    random_episodes: int = 5
    """Courses of random roll commands with the human supervising (D_NH)."""
    eval_episodes: int = 20
    """Courses of the final evaluation (with ``--env-only``: of the references, from seed 0)."""
    eval_seed: int = 10_000
    """The final evaluation's courses are seeds eval_seed, eval_seed + 1, ..."""
    interventions: bool = True
    """The simulated human supervises DDPG's runs and takes over (``--no-interventions``: never)."""
    hidden: tuple[int, ...] = (256, 256)
    """DDPG's hidden layers (the seed's DDPG: 400-300; smaller to fit the CPU budget)."""
    module: CyberSteerConfig = field(default_factory=lambda: CyberSteerConfig(fit_steps=600))
    """Networks and update schedule of the CyberSteer module (``variant`` is set per method)."""

    def __post_init__(self) -> None:
        if not self.seeds or any(m not in METHODS for m in self.methods):
            raise ValueError(f"need seeds and methods from {METHODS}")
        if self.env_steps < 1 or self.learning_starts < 0 or self.eval_episodes < 2:
            raise ValueError("env_steps >= 1, learning_starts >= 0 and eval_episodes >= 2 required")
        if self.demo_episodes < 1 or self.random_episodes < 0:
            raise ValueError("demo_episodes >= 1 and random_episodes >= 0 required")


def _env() -> DepthFeatures:
    return DepthFeatures(QuadrotorAvoidanceEnv())


def _evaluate(env, policy, config: CyberSteerBenchConfig) -> dict:
    r = evaluate(env, policy, config.eval_episodes, seed=config.eval_seed)
    return {"completion": r["mean_return"], "se": r["se_return"], "success": r["success_rate"]}


def _references(config: CyberSteerBenchConfig, seed: int | None = None) -> dict[str, dict]:
    """The stand-ins for people and flying straight, on the evaluation courses (or on courses
    ``seed``, ``seed + 1``, ... when given)."""
    raw = QuadrotorAvoidanceEnv()
    rng = np.random.default_rng(0)
    flyers = {"scripted pilot (depth image)": AvoidancePilot(),
              "simulated human (0.3 s delay, noisy hands)": avoidance_human(seed=0),
              "fly straight (zero action)": lambda obs: np.zeros(1, np.float32),
              "uniform random roll": lambda obs: rng.uniform(-1, 1, 1).astype(np.float32)}
    start = config.eval_seed if seed is None else seed
    out = {}
    for name, flyer in flyers.items():
        r = evaluate(raw, flyer, config.eval_episodes, seed=start)
        out[name] = {"completion": r["mean_return"], "se": r["se_return"], "success": r["success_rate"]}
    return out


def _train(method: str, seed: int, data, config: CyberSteerBenchConfig, log) -> dict:
    torch.manual_seed(seed)
    env, eval_env = _env(), _env()
    algo = DDPG(FEATURE_DIM, 1, DDPGConfig(hidden=config.hidden, buffer_size=config.env_steps + 1), seed=seed)
    tc = TrainConfig(env_steps=config.env_steps, learning_starts=config.learning_starts,
                     eval_every=config.env_steps, eval_episodes=1,
                     final_eval_episodes=config.eval_episodes, eval_seed=config.eval_seed, seed=seed)
    intervener = HumanSupervisor(env, avoidance_human(seed=seed + 1000)) if config.interventions else None
    extra: dict = {}
    t0 = time.perf_counter()
    if method == "ddpg":
        trainer = OffPolicyTrainer(env, eval_env, algo, tc, log=log, intervener=intervener)
    else:
        variant = 1 if method == "cybersteer1" else 2
        module, fit = init_module(data, CyberSteerConfig(**{**asdict(config.module), "variant": variant}), seed)
        extra["fit"] = fit
        if variant == 2:
            extra["bc_alone"] = _evaluate(eval_env, module, config)
        trainer = CyberSteerTrainer(env, eval_env, algo, tc, module, intervener=intervener, log=log)
    final = trainer.run()
    out = {"completion": final["eval_return"], "se": final["eval_se"], "success": final["eval_success"],
           "human_samples": trainer.human_samples, "wall_s": round(time.perf_counter() - t0, 1), **extra}
    if method != "ddpg":
        out["module_updates"] = trainer.module_updates
    return out


def run(config: CyberSteerBenchConfig | None = None, log=None) -> dict:
    """Every (method, seed) run and the references; returns a JSON-friendly dict."""
    config = config or CyberSteerBenchConfig()
    log = log or (lambda row: None)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    result: dict = {"config": asdict(config), "runs": {m: {} for m in config.methods}, "data": {}}
    result["references"] = _references(config)
    for seed in config.seeds:
        data = collect_data(_env(), avoidance_human(seed=seed), config.demo_episodes,
                            config.random_episodes, seed=1000 * (seed + 1))
        result["data"][seed] = {"human_samples": len(data.human_obs), "nonhuman_samples": len(data.other_obs),
                                "demo_completion": data.demo_completion}
        for method in config.methods:
            row = _train(method, seed, data, config, log)
            result["runs"][method][seed] = row
            log({"phase": "run_done", "method": method, "seed": seed, **{k: v for k, v in row.items() if k != "fit"}})
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    return result


def env_speed(steps: int = 3000, seed: int = 0) -> dict[str, float]:
    """Control steps per second of the raw env (ray casts included) under the scripted pilot,
    in wall-clock and in this process's CPU time (the CPU figure is what one free core would
    give on a shared machine), and the ray casts' share of the step."""
    env, pilot = QuadrotorAvoidanceEnv(), AvoidancePilot()
    obs, _ = env.reset(seed=seed)
    wall, cpu, n = 0.0, 0.0, 0
    while n < steps:
        action = pilot.act(obs)
        w0, c0 = time.perf_counter(), time.process_time()
        obs, _, term, trunc, _ = env.step(action)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        n += 1
        if term or trunc:
            obs, _ = env.reset()
    c0 = time.process_time()
    for _ in range(steps):
        env.depth_frame()
    ray_cpu = time.process_time() - c0
    return {"steps": n, "steps_per_s_wall": n / wall, "steps_per_s_cpu": n / cpu,
            "ray_share": ray_cpu / cpu, "real_time_factor_cpu": n / cpu / 20.0}


def report(result: dict, command: str) -> str:
    """The table: per-seed completion (mean +- s.e. over the evaluation episodes), the mean +-
    s.e. over seeds, and the human samples each run took."""
    c = result["config"]
    lines = [f"col bench cybersteer  (command: {command})",
             f"  budget: {c['env_steps']} DDPG env steps per run, seeds {list(c['seeds'])}, "
             f"{c['demo_episodes']} demonstrations + {c['random_episodes']} random-action courses per seed, "
             f"interventions {'on' if c['interventions'] else 'off'}, final evaluation {c['eval_episodes']} courses "
             f"(seeds {c['eval_seed']}..), total wall {result.get('wall_s', 0):.0f} s",
             "  task completion (fraction of the 50 m course), mean +- s.e."]
    width = 50
    lines.append(f"  {'method':<{width}}  {'over seeds':>15}  per seed (over episodes)          human samples")
    for method, runs in result["runs"].items():
        seeds = sorted(runs, key=int)
        m, se = mean_se(runs[s]["completion"] for s in seeds)
        per = "  ".join(f"{runs[s]['completion']:.3f}+-{runs[s]['se']:.3f}" for s in seeds)
        hs = "/".join(str(runs[s]["human_samples"]) for s in seeds)
        lines.append(f"  {LABELS[method]:<{width}}  {m:7.3f} +- {se:.3f}  {per:<32}  {hs}")
    bc = result["runs"].get("cybersteer2", {})
    if bc:
        seeds = sorted(bc, key=int)
        m, se = mean_se(bc[s]["bc_alone"]["completion"] for s in seeds)
        per = "  ".join(f"{bc[s]['bc_alone']['completion']:.3f}+-{bc[s]['bc_alone']['se']:.3f}" for s in seeds)
        lines.append(f"  {'ref: #2 BC network alone (before RL)':<{width}}  {m:7.3f} +- {se:.3f}  {per}")
    for name, r in result["references"].items():
        lines.append(f"  {'ref: ' + name:<{width}}  {r['completion']:7.3f} +- {r['se']:.3f}  "
                     f"(over episodes; success {100 * r['success']:.0f}%)")
    for seed, d in result["data"].items():
        lines.append(f"  data seed {seed}: D_H {d['human_samples']} samples, D_NH {d['nonhuman_samples']}, "
                     f"demonstrations' completion {d['demo_completion']:.3f}")
    cs1 = result["runs"].get("cybersteer1", {})
    for seed in sorted(cs1, key=int):
        fit = cs1[seed].get("fit", {})
        lines.append(f"  #1 classifier seed {seed}: last batch loss {fit.get('loss', float('nan')):.3f}, "
                     f"accuracy {fit.get('accuracy', float('nan')):.2f}; "
                     f"{cs1[seed].get('module_updates', 0)} batch updates on interventions")
    return "\n".join(lines)


@dataclass(frozen=True)
class CyberSteerBench:
    """CyberSteer #1 / #2 vs DDPG on the avoidance task."""

    bench: Annotated[CyberSteerBenchConfig, flat] = CyberSteerBenchConfig()
    json: str | None = None
    """Also write the raw result here."""
    verbose: bool = False
    """Print training log rows."""
    env_only: bool = False
    """Only the env's steps per second and the references over --eval-episodes courses from seed 0."""


#: The options of ``col bench cybersteer`` among the config's fields (``--fit-steps``: the module's).
SHOWN = {CyberSteerBenchConfig: {"seeds": Opt(), "methods": Opt(choices=METHODS), "env_steps": Opt(),
                                 "learning_starts": Opt(), "demo_episodes": Opt(), "random_episodes": Opt(),
                                 "eval_episodes": Opt(), "interventions": Opt(), "module": Opt(name="")},
         CyberSteerConfig: {"fit_steps": Opt()},
         CyberSteerBench: {"json": Opt(metavar="FILE"), "verbose": Opt(), "env_only": Opt(), "bench": Opt()}}


def options(argv: list[str] | None = None) -> CyberSteerBench:
    """``col bench cybersteer``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(CyberSteerBench, argv, prog="col bench cybersteer", description=__doc__.splitlines()[0], shown=SHOWN)


def _env_only(episodes: int) -> int:
    r = env_speed()
    print(f"col/QuadrotorAvoidance-v0: {r['steps_per_s_cpu']:.0f} steps/s per CPU-second "
          f"({r['real_time_factor_cpu']:.0f}x real time at 20 Hz), {r['steps_per_s_wall']:.0f} steps/s "
          f"wall-clock on this machine now; ray casts {100 * r['ray_share']:.0f}% of a step "
          f"({r['steps']} steps, scripted pilot)")
    refs = _references(CyberSteerBenchConfig(eval_episodes=episodes), seed=0)
    for name, v in refs.items():
        print(f"  {name:<44} completion {v['completion']:.3f} +- {v['se']:.3f} (s.e., {episodes} courses "
              f"from seed 0), success {100 * v['success']:.0f}%")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = options(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if args.env_only:
        return _env_only(args.bench.eval_episodes)
    config = args.bench
    wanted = {"run_done"} | ({"final", "training", "reward_update"} if args.verbose else set())
    log = lambda row: print(row, flush=True) if row.get("phase") in wanted else None  # noqa: E731
    result = run(config, log)
    argv_str = " ".join(sys.argv[1:] if argv is None else argv)
    print(report(result, f"python -m col_core.bench.cybersteer {argv_str}".strip()))
    if args.json:
        import json
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
