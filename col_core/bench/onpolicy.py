"""``python -m col_core.bench.onpolicy TABLE``: the seed's on-policy and inverse-RL comparisons.

Tables (each printed with its command, in ``col_core.bench.learn.table``'s row format, and
saved as JSON under ``data/bench``):
- ``dapg``: DAPG on LunarLanderContinuous dense from 20 demonstrations of the clean heuristic
  and of the simulated human (the same demonstrations as ``col bench learn lunar``), so its
  rows sit in the Lunar table (seed: DAPG 127.99 +- 37.28).
- ``ppo-quad``: SB3's PPO on the 2-, 3- and 4-action landing task with binary task-completion
  reward (the seed's PPO baseline); success %.
- ``gcl``: Guided Cost Learning on Pendulum-v1 from 5/10/15/20 near-optimal demonstrations
  (energy-shaping swing-up + PD catch, ``col_core.pilots.pendulum.PendulumSwingUp``), with PPO on the true reward at
  the same budget as a reference and uniform random actions as the floor (default 1e5 steps,
  where PPO on the true reward solves Pendulum).
- ``gail``: GAIL on Lunar (clean heuristic, 25 demos, the seed's best count) and on the landing
  task (simulated human, 25 demos) against sb3-contrib's TRPO on the env's reward, same budget.

Every run is one process with one torch thread; ``--workers`` > 1 uses a spawn pool.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace
from typing import Annotated

import numpy as np
import tyro

from col_core.cli import Opt, every, flat, parse

TABLES = ("dapg", "ppo-quad", "gcl", "gail")
QUAD_IDS = {2: "col/QuadrotorLanding2Action-v0", 3: "col/QuadrotorLanding3Action-v0", 4: "col/QuadrotorLanding-v0"}
SEED = {
    "dapg": "127.99 +- 37.28",
    "ppo-2a": "100% after ~500 ep", "ppo-3a": "<5% after 1000 ep", "ppo-4a": "0% after 1000 ep",
    "gcl": "10 demos best (fig.)", "ppo-env-r": "-", "random": "-",
    "gail": "beats TRPO (iters)", "trpo": "slower than GAIL",
}
EVAL_SEED = 10_000  # TrainConfig.eval_seed: the same start states as col bench learn
#: Env steps per run of each table unless ``--env-steps`` says otherwise (gcl: where PPO on the
#: true reward solves Pendulum).
TABLE_STEPS = {"dapg": 30_000, "ppo-quad": 100_000, "gcl": 100_000, "gail": 30_000}


@dataclass(frozen=True)
class OnPolicyBenchConfig:
    """Budget of one table (env steps per run; evaluations of the deterministic policy)."""

    env_steps: int = 30_000
    """Env steps per run (the bench: ``TABLE_STEPS`` of its table, or ``--env-steps``)."""
    seeds: int = 2
    """Seeds 0 .. N-1 of each method."""
    evals: int = 3
    """Evaluations during training (every env_steps / evals steps)."""
    eval_episodes: int = 10
    """Episodes of each evaluation during training."""
    final_eval_episodes: int = 100
    """Episodes of the final evaluation (the return reported)."""
    workers: int = 1
    """Processes the runs go to (> 1: a spawn pool)."""
    demos: int | None = None
    """Demonstrations (default per table: dapg 20, gail 25)."""
    actions: tuple[int, ...] = (2, 3, 4)
    """ppo-quad: which action variants."""
    gail_envs: tuple[str, ...] = ("lunar", "quad")
    """gail: which tasks (Lunar, the 4-action quadrotor)."""
    gusts: bool = False
    """ppo-quad: the gusty task (the later CoL chapter's) instead of the seed's PPO study's calm air."""
    calm: bool = False
    """gail: the quadrotor in calm air (the seed's IRL study, like its PPO study, predates the
    gust model); demonstrations, training and evaluation alike."""

    def __post_init__(self) -> None:
        if min(self.env_steps, self.seeds, self.evals, self.eval_episodes, self.final_eval_episodes, self.workers) < 1:
            raise ValueError("budgets must be >= 1")
        if not self.actions or not self.gail_envs:
            raise ValueError("--actions and --gail-envs need at least one value each")


def _setup() -> None:
    import torch

    import col_core  # noqa: F401

    torch.set_num_threads(1)


def _demos(env_id: str, kind: str, n: int, seed: int, env_kwargs: dict | None = None):
    """The demonstrations ``col_core.learn.run.run`` records for the same env, kind and seed."""
    import gymnasium as gym

    from col_core.learn.demos import collect
    from col_core.learn.registry import demonstrator

    env = gym.make(env_id, **(env_kwargs or {}))
    pilot = demonstrator(env_id, kind, env.action_space.shape[0], seed=seed)
    return collect(gym.make(env_id, **(env_kwargs or {})), pilot, n, seed=50_000 + seed)


def _evaluator(env_id: str, episodes: int, env_kwargs: dict | None = None):
    """Seeded evaluation on ``env_id`` built with the training env's ``env_kwargs`` (the same air)."""
    import gymnasium as gym

    from col_core.evaluate import evaluate

    env = gym.make(env_id, **(env_kwargs or {}))
    return lambda policy: evaluate(env, policy, episodes, seed=EVAL_SEED)


def _row(env_id, algo, dem, seed, start, curve, final, t0, **extra) -> dict:
    during = [c["mean_return"] for _, c in curve]
    return {"env": env_id, "algo": algo, "demonstrator": dem, "seed": seed, "start": start,
            "during": float(np.mean(during)) if during else final["mean_return"], "final": final["mean_return"],
            "final_success": final["success_rate"],
            "during_success": float(np.mean([c["success_rate"] for _, c in curve])) if curve else math.nan,
            "curve": [(s, c["mean_return"]) for s, c in curve], "wall_s": round(time.perf_counter() - t0, 1), **extra}


def _strip(res: dict) -> dict:
    return {k: v for k, v in res.items() if k != "returns"}


# ----------------------------------------------------------------------------- jobs (one process each)
def _dapg_job(args) -> dict:
    dem, seed, cfg = args
    _setup()
    from col_core.learn.dapg import DAPGConfig, train_dapg

    t0 = time.perf_counter()
    env_id = "LunarLanderContinuous-v3"
    demos, summary = _demos(env_id, dem, cfg.demos or 20, seed)
    ev = _evaluator(env_id, cfg.eval_episodes)
    algo, hist = train_dapg(env_id, demos, DAPGConfig(), seed, cfg.env_steps, eval_fn=ev,
                            eval_every=max(1, cfg.env_steps // cfg.evals))
    start = next(h["eval_return"] for h in hist if h["phase"] == "after_pretraining")
    curve = [(h["env_steps"], {"mean_return": h["eval_return"], "success_rate": h["eval_success"]})
             for h in hist if h["phase"] == "training"]
    final = _evaluator(env_id, cfg.final_eval_episodes)(algo)
    iters = [h for h in hist if h["phase"] == "iteration"]
    return _row(env_id, "dapg", dem, seed, start, curve, final, t0,
                demo_return=float(np.mean([s["return"] for s in summary])),
                mean_kl=float(np.mean([h["kl"] for h in iters])), iterations=len(iters))


def _ppo_quad_job(args) -> dict:
    n_actions, seed, cfg = args
    _setup()
    from col_core.learn.onpolicy import quadrotor_ppo_config, train_ppo

    t0 = time.perf_counter()
    env_id = QUAD_IDS[n_actions]
    pcfg = quadrotor_ppo_config(gusts=cfg.gusts, total_timesteps=cfg.env_steps, n_steps=min(2048, cfg.env_steps))
    res = train_ppo(env_id, pcfg, seed, eval_fn=_evaluator(env_id, cfg.eval_episodes, pcfg.env_kwargs),
                    eval_every=max(1, cfg.env_steps // cfg.evals))
    final = _evaluator(env_id, cfg.final_eval_episodes, pcfg.env_kwargs)(res.policy)
    # the seed's axis is training episodes: success per block of 100
    ok = [bool(e.get("success")) for e in res.episodes]
    per100 = [round(100.0 * float(np.mean(ok[i:i + 100])), 1) for i in range(0, len(ok), 100)]
    return _row(env_id, f"ppo-{n_actions}a", "-", seed, math.nan, res.curve, final, t0,
                training_episodes=len(ok), success_per_100_episodes=per100)


PENDULUM_PPO = dict(n_steps=1000, batch_size=250, gamma=0.9, gae_lambda=0.95, learning_rate=1e-3, normalize_obs=False)
"""PPO on Pendulum-v1: rl-zoo's tuned settings (gamma 0.9, GAE 0.95, lr 1e-3, 10 epochs, clip
0.2, ent 0) except one env instead of 4, 1000-step roll-outs instead of 4 x 1024, minibatch 250
instead of 64 and no gSDE. Why: ``onpolicy.train`` drives one env, and GCL needs whole
trajectories with per-step Gaussian log-densities (gSDE's noise, held for 4 steps, makes the
steps of a trajectory dependent, so its per-step log-probabilities are not the trajectory's
density); 1000-step roll-outs hold five whole 200-step episodes. Measured on the true reward
(seed 0, 10 evaluation episodes): these settings -1051, -725, -429, -219 at 25k/50k/75k/100k
steps; rl-zoo's exact settings (4 envs, gSDE) reach -150 at 25k. Both solve it by 1e5."""

PENDULUM_GCL = {"cost_form": "quadratic", "cost_steps": 3}
"""GCL's settings for Pendulum (``gcl.GCLConfig``, the rest its defaults: per-step weights,
balance-heuristic mixture, 5 roll-outs of history): Finn et al.'s cost form ``||A y(s) + b||^2``
on the state, and 3 cost updates per 1000-step roll-out (docs/onpolicy_irl.md, section (c))."""


class _RandomPolicy:
    """Uniform random actions in the box (the table's floor)."""

    def __init__(self, space, seed: int):
        self.low, self.high, self.rng = space.low, space.high, np.random.default_rng(seed)

    def act(self, obs) -> np.ndarray:
        return self.rng.uniform(self.low, self.high).astype(np.float32)

    __call__ = act


def _gcl_job(args) -> dict:
    n_demos, seed, cfg = args
    _setup()
    import gymnasium as gym

    from col_core.learn.demos import collect
    from col_core.learn.gcl import GCLConfig, train_gcl
    from col_core.learn.onpolicy import OnPolicyConfig, train_ppo
    from col_core.pilots.pendulum import PendulumSwingUp

    t0 = time.perf_counter()
    env_id = "Pendulum-v1"
    pcfg = OnPolicyConfig(total_timesteps=cfg.env_steps, **PENDULUM_PPO)
    ev, every = _evaluator(env_id, cfg.eval_episodes), max(1, cfg.env_steps // cfg.evals)
    if n_demos == -1:  # the floor: uniform random actions
        final = _evaluator(env_id, cfg.final_eval_episodes)(_RandomPolicy(gym.make(env_id).action_space, seed))
        return _row(env_id, "random", "-", seed, math.nan, [], final, t0)
    if n_demos == 0:  # the reference: PPO on the true reward
        res = train_ppo(env_id, pcfg, seed, eval_fn=ev, eval_every=every)
        final = _evaluator(env_id, cfg.final_eval_episodes)(res.policy)
        return _row(env_id, "ppo-env-r", "-", seed, math.nan, res.curve, final, t0)
    expert, summary = collect(gym.make(env_id), PendulumSwingUp(), n_demos, seed=50_000 + seed)
    cost, res, fits = train_gcl(env_id, expert, GCLConfig(**PENDULUM_GCL), pcfg, seed, eval_fn=ev, eval_every=every)
    final = _evaluator(env_id, cfg.final_eval_episodes)(res.policy)
    return _row(env_id, "gcl", str(n_demos), seed, math.nan, res.curve, final, t0,
                demo_return=float(np.mean([s["return"] for s in summary])),
                final_ess=fits[-1]["ess"] if fits else math.nan,
                final_ess_fraction=fits[-1]["ess_fraction"] if fits else math.nan,
                ess_fraction_mean=float(np.mean([f["ess_fraction"] for f in fits])) if fits else math.nan)


def _gail_job(args) -> dict:
    env_id, method, seed, cfg = args
    _setup()
    from col_core.learn.gail import train_gail
    from col_core.learn.onpolicy import OnPolicyConfig, train_trpo

    t0 = time.perf_counter()
    kw = {"gusts": False} if cfg.calm and "Quadrotor" in env_id else {}
    pcfg = OnPolicyConfig(total_timesteps=cfg.env_steps, n_steps=min(2048, cfg.env_steps), env_kwargs=kw)
    ev, every = _evaluator(env_id, cfg.eval_episodes, kw), max(1, cfg.env_steps // cfg.evals)
    dem = "clean" if "Lunar" in env_id else "human"
    if method == "trpo":
        res = train_trpo(env_id, pcfg, seed, eval_fn=ev, eval_every=every)
        final = _evaluator(env_id, cfg.final_eval_episodes, kw)(res.policy)
        return _row(env_id, "trpo", "-", seed, math.nan, res.curve, final, t0)
    expert, summary = _demos(env_id, dem, cfg.demos or 25, seed, kw)
    disc, res, fits = train_gail(env_id, expert, None, pcfg, seed, eval_fn=ev, eval_every=every)
    final = _evaluator(env_id, cfg.final_eval_episodes, kw)(res.policy)
    return _row(env_id, "gail", dem, seed, math.nan, res.curve, final, t0,
                demo_return=float(np.mean([s["return"] for s in summary])),
                demo_success=float(np.mean([s["success"] for s in summary])),
                disc_acc=(fits[-1]["acc_expert"], fits[-1]["acc_policy"]) if fits else None)


# ----------------------------------------------------------------------------- tables
def jobs(name: str, cfg: OnPolicyBenchConfig):
    seeds = range(cfg.seeds)
    if name == "dapg":
        return _dapg_job, [(d, s, cfg) for d in ("clean", "human") for s in seeds]
    if name == "ppo-quad":
        return _ppo_quad_job, [(n, s, cfg) for n in cfg.actions for s in seeds]
    if name == "gcl":
        return _gcl_job, [(n, s, cfg) for n in (5, 10, 15, 20, 0, -1) for s in seeds]
    if name == "gail":
        envs = {"lunar": "LunarLanderContinuous-v3", "quad": QUAD_IDS[4]}
        return _gail_job, [(envs[e], m, s, cfg) for e in cfg.gail_envs for m in ("gail", "trpo") for s in seeds]
    raise ValueError(f"unknown table {name!r}; choose from {', '.join(TABLES)}")


def run_table(name: str, cfg: OnPolicyBenchConfig) -> list[dict]:
    from col_core.bench.learn import _map

    fn, js = jobs(name, cfg)
    return _map(fn, js, cfg.workers)


def render(name: str, results: list[dict], command: str, cfg: OnPolicyBenchConfig) -> str:
    from col_core.bench.learn import table

    budget = (f"{cfg.env_steps} env steps per run, {cfg.seeds} seeds, {cfg.evals} evaluations x "
              f"{cfg.eval_episodes} episodes during training")
    titles = {"dapg": "DAPG, LunarLanderContinuous-v3 dense, 20 demonstrations",
              "ppo-quad": f"PPO (SB3), quadrotor landing in {'gusts' if cfg.gusts else 'calm air'}, "
                          "binary task-completion reward",
              "gcl": "GCL, Pendulum-v1, near-optimal demonstrations (demos column: how many)",
              "gail": "GAIL vs TRPO (sb3-contrib) on the env reward" + (" (quadrotor in calm air)" if cfg.calm else "")}
    if name == "gail":
        parts = []
        for env_id in dict.fromkeys(r["env"] for r in results):
            rs = [r for r in results if r["env"] == env_id]
            parts.append(table(rs, command, f"{titles[name]}: {env_id} ({budget})", cfg.final_eval_episodes,
                               success="Quadrotor" in env_id, reference=SEED))
        return "\n\n".join(parts)
    return table(results, command, f"{titles[name]} ({budget})", cfg.final_eval_episodes,
                 success=name == "ppo-quad", reference=SEED)


@dataclass(frozen=True)
class OnPolicyBench:
    """The seed's on-policy and inverse-RL comparisons, one table per run."""

    table: Annotated[str, tyro.conf.Positional]
    """The table: dapg, ppo-quad, gcl or gail."""
    bench: Annotated[OnPolicyBenchConfig, flat] = OnPolicyBenchConfig()
    env_steps: int | None = None
    """Env steps per run (default per table: dapg 30000, ppo-quad 100000, gcl 100000, gail 30000)."""
    save: bool = True
    """Write the results as JSON under data/bench (``--no-save``: print only)."""

    def __post_init__(self) -> None:
        if self.env_steps is not None and self.env_steps < 1:
            raise ValueError("--env-steps must be >= 1")

    def config(self) -> OnPolicyBenchConfig:
        """The table's budget: the options, with its env steps."""
        return replace(self.bench, env_steps=self.env_steps or TABLE_STEPS[self.table])


def options(argv: list[str] | None = None) -> OnPolicyBench:
    """``col bench onpolicy``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    shown = {OnPolicyBench: every(OnPolicyBench, table=Opt(choices=TABLES)),
             OnPolicyBenchConfig: every(OnPolicyBenchConfig, final_eval_episodes=Opt(name="final-episodes"),
                                        actions=Opt(choices=tuple(QUAD_IDS)), gail_envs=Opt(choices=("lunar", "quad")))}
    shown[OnPolicyBenchConfig].pop("env_steps")  # OnPolicyBench's: its default is the table's
    return parse(OnPolicyBench, argv, prog="col bench onpolicy", description=__doc__.splitlines()[0], shown=shown)


def main(argv: list[str] | None = None) -> int:
    a = options(argv)
    cfg = a.config()
    command = "python -m col_core.bench.onpolicy " + " ".join(argv if argv is not None else sys.argv[1:])
    t0 = time.perf_counter()
    results = run_table(a.table, cfg)
    print(render(a.table, results, command, cfg))
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    if a.save:
        from col_core.bench.learn import save

        print(f"  saved {save(results, f'onpolicy-{a.table}')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
