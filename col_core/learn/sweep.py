"""``col sweep``: hyper-parameter search over a training run's configs with Ray Tune and ASHA.

Each trial is one ``learn.run.run`` (the run ``col train`` makes, without files) on one CPU
(one torch thread). Its search space is ``learn.space`` (``--param NAME=SPEC`` or a YAML file);
the trainer's evaluations (after pre-training, every ``train.eval_every`` env steps, the final
one) are reported to Tune as they happen (``run``'s ``progress`` callback), and ASHA
(asynchronous successive halving) stops the trials whose evaluation metric is in the bottom
1/``reduction_factor`` at a rung of ``grace`` * ``reduction_factor``^k evaluations. Results:
a table on stdout (best first) and a CSV under ``data/sweeps/``; the best trial's parameters
are printed in ``--param`` form.

YAML file (``--config``; the command line's ``--param`` and options win)::

    samples: 4                     # trials (each grid value gets this many)
    metric: eval_return            # or eval_success
    params:
      run.algo: col+qnorm
      train.env_steps: 20000       # a plain value: the same in every trial
      algo.actor_lr: loguniform:1e-4:1e-2
      algo.batch_size: [64, 128]   # a list: choice

Ray comes from the optional extra ``col[ray]`` (imported only here, at run time).
"""

from __future__ import annotations

import csv
import itertools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from col_core.bench.runner import LOCAL, check_ray_address
from col_core.cli import Opt, every, parse
from col_core.learn import space as sp

METRICS = ("eval_return", "eval_success")
SAMPLES, METRIC = 4, METRICS[0]
"""Trials and the metric of a sweep that neither its command line nor its YAML file names."""


@dataclass(frozen=True)
class SweepConfig:
    """``col sweep``'s options (a YAML file's ``samples`` and ``metric`` come between these and
    the defaults ``SAMPLES``, ``METRIC``)."""

    param: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """A dimension or a fixed value, e.g. algo.actor_lr=loguniform:1e-4:1e-2 (the syntax above)."""
    config: str | None = None
    """Parameters (and samples, metric) from a YAML file."""
    samples: int | None = None
    """Trials (default: the YAML file's, else 4; each grid value this many)."""
    metric: str | None = None
    """What ASHA and the ranking maximise (default: the YAML file's, else eval_return)."""
    workers: int = 2
    """Trials at once (CPUs of the local Ray)."""
    ray: str = LOCAL
    """Where the trials run (the extra col[ray]): local (also --ray alone), a local Ray of --workers
    CPUs; an ADDRESS (auto, HOST:PORT, ray://HOST:10001), that cluster."""
    grace: int = 2
    """ASHA: evaluations before a trial can be stopped."""
    reduction_factor: float = 2.0
    """ASHA: keep the top 1/R at each rung."""
    seed: int = 0
    """The search's random state (the sampled configs)."""
    out: str = "data/sweeps"
    """Folder of the CSV (Tune's own files under OUT/ray)."""

    def __post_init__(self) -> None:
        check_ray_address(self.ray)
        if (self.samples is not None and self.samples < 1) or self.grace < 1 or self.reduction_factor <= 1:
            raise ValueError("samples >= 1, grace >= 1 and reduction factor > 1 required")
        if self.workers < 1:
            raise ValueError("--workers must be >= 1")


def options(argv: list[str] | None = None) -> SweepConfig:
    """``col sweep``'s command line, parsed (``--help``: the options; exit 2 on a bad one).
    ``--ray`` alone means a local Ray, as ``--ray local``."""
    import sys

    from col_core.bench.runner import ray_alone

    shown = {SweepConfig: every(SweepConfig, param=Opt(metavar="NAME=SPEC"), config=Opt(metavar="YAML"),
                                metric=Opt(choices=METRICS), ray=Opt(metavar="ADDRESS"), reduction_factor=Opt(metavar="R"),
                                out=Opt(metavar="OUT"))}
    return parse(SweepConfig, ray_alone(sys.argv[1:] if argv is None else argv), prog="col sweep",
                 description=__doc__.splitlines()[0] + "\n\n" + sp.__doc__.split("\n", 2)[2], shown=shown)


def _trial(config: dict) -> None:
    """One Tune trial: the run of ``config`` ({name: value}), its evaluations reported as they come."""
    from ray import tune

    from col_core.bench.runner import worker_init
    from col_core.learn.run import run

    worker_init()
    reported = []

    def progress(row: dict) -> None:
        if "eval_return" in row:
            reported.append(row)
            tune.report({"eval_return": float(row["eval_return"]), "eval_success": float(row["eval_success"]),
                         "env_steps": int(row["env_steps"]), "final": row["phase"] == "final"})

    final = run(sp.config(config), progress=progress)
    if not reported:  # BC: one evaluation at the end, outside the trainer
        progress(final)


def evaluations(params: list[sp.Param]) -> int:
    """The most evaluations a trial reports (ASHA's ``max_t``): after pre-training, every
    ``eval_every`` env steps, and the final one (the largest env_steps and smallest eval_every)."""
    from col_core.learn.trainer import TrainConfig

    by = {p.name: p.values for p in params}
    steps = by.get("train.env_steps", (TrainConfig().env_steps,))
    every = by.get("train.eval_every", (TrainConfig().eval_every,))
    return max(2 + s // e for s, e in itertools.product(steps, every))


def tune_space(params: list[sp.Param]) -> dict:
    """``params`` as Tune's ``param_space`` (``int:A:B`` includes B)."""
    from ray import tune

    make = {"fixed": lambda v: v[0], "uniform": lambda v: tune.uniform(*v),
            "loguniform": lambda v: tune.loguniform(*v), "int": lambda v: tune.randint(v[0], v[1] + 1),
            "logint": lambda v: tune.lograndint(v[0], v[1] + 1), "choice": lambda v: tune.choice(list(v)),
            "grid": lambda v: tune.grid_search(list(v))}
    return {p.name: make[p.kind](p.values) for p in params}


def sweep(params: list[sp.Param], samples: int = 4, metric: str = "eval_return", workers: int = 2,
          ray: str = "local", grace: int = 2, reduction_factor: float = 2.0, seed: int = 0,
          storage: Path = Path("data/sweeps/ray"), name: str | None = None) -> list[dict]:
    """Run the sweep; one row per trial ({name: value} of its parameters, the metric's last
    value, evaluations reported, env steps, whether ASHA stopped it, error), best first."""
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.basic_variant import BasicVariantGenerator

    from col_core.bench.runner import ray_init, require_ray

    if metric not in METRICS or samples < 1 or workers < 1:
        raise ValueError(f"metric in {METRICS}, samples >= 1 and workers >= 1 required")
    max_t = evaluations(params)
    started = ray_init(workers, ray)
    try:
        asha = ASHAScheduler(time_attr="training_iteration", max_t=max_t, grace_period=min(grace, max_t),
                             reduction_factor=reduction_factor)
        tuner = tune.Tuner(
            tune.with_resources(_trial, {"cpu": 1}), param_space=tune_space(params),
            tune_config=tune.TuneConfig(metric=metric, mode="max", num_samples=samples, scheduler=asha,
                                        search_alg=BasicVariantGenerator(random_state=seed),
                                        trial_dirname_creator=lambda t: t.trial_id),
            run_config=tune.RunConfig(name=name or f"sweep-{time.strftime('%Y%m%d-%H%M%S')}",
                                      storage_path=str(storage.resolve()), verbose=0))
        grid = tuner.fit()
    finally:
        if started:
            require_ray().shutdown()
    rows = [_row(r, params, metric, max_t) for r in grid]
    return sorted(rows, key=lambda r: (r[metric] is None, -(r[metric] or 0.0)))


def _row(result, params: list[sp.Param], metric: str, max_t: int) -> dict:
    m = result.metrics or {}
    evals = int(m.get("training_iteration", 0))
    return {**{p.name: result.config.get(p.name) for p in params if p.kind != "fixed"},
            metric: m.get(metric), "evaluations": evals, "env_steps": m.get("env_steps"),
            "stopped_early": bool(m) and not m.get("final", False) and result.error is None,
            "error": "" if result.error is None else type(result.error).__name__}


def table(rows: list[dict], metric: str, command: str, seconds: float, max_t: int) -> str:
    """The rows as text, best first, then the best trial in ``--param`` form."""
    names = [k for k in rows[0] if k not in (metric, "evaluations", "env_steps", "stopped_early", "error")]
    head = ["#"] + names + [metric, "evals", "env_steps", "stopped", "error"]
    body = [[str(i)] + [_fmt(r[n]) for n in names] + [_fmt(r[metric]), f"{r['evaluations']}/{max_t}",
                                                     _fmt(r["env_steps"]), "ASHA" if r["stopped_early"] else "-",
                                                     r["error"] or "-"] for i, r in enumerate(rows, 1)]
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    line = lambda cells: "  " + "  ".join(c.rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    best = rows[0]
    out = [f"{command}  ({len(rows)} trials, ASHA on {metric} per evaluation, {seconds:.0f} s)", line(head)]
    out += [line(b) for b in body]
    out.append(f"  best: {sp.describe({n: best[n] for n in names}) or '(no swept parameter)'}"
               f"  ({metric} {_fmt(best[metric])})")
    return "\n".join(out)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, (tuple, list)):
        return "x".join(str(x) for x in v)
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def write_csv(rows: list[dict], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows({k: _fmt(v) if isinstance(v, (tuple, list)) else v for k, v in r.items()} for r in rows)
    return path


def specs_from(config: str | None, params: list[str]) -> tuple[dict, dict]:
    """({name: spec} of the YAML file ``config`` updated by the ``--param`` texts, the file's
    other settings: samples, metric); ``SpaceError`` for a file of another shape."""
    settings: dict = {}
    if config:
        import yaml

        settings = yaml.safe_load(Path(config).read_text()) or {}
        if not isinstance(settings, dict) or not isinstance(settings.get("params", {}), dict):
            raise sp.SpaceError(f"{config}: expected a mapping with a 'params' mapping")
        unknown = set(settings) - {"params", "samples", "metric"}
        if unknown:
            raise sp.SpaceError(f"{config}: unknown keys {', '.join(sorted(unknown))} (params, samples, metric)")
    specs = dict(settings.pop("params", {}) or {})
    specs.update(sp.parse(t) for t in params)
    return specs, settings


def main(argv: list[str] | None = None) -> int:
    """``col sweep``: parse, check the space, run the sweep, print the table, write the CSV."""
    import shlex
    import sys

    from col_core.bench.runner import require_ray
    from col_core.cli import error

    a = options(argv)
    command = "col sweep " + shlex.join(sys.argv[2:] if argv is None else list(argv))
    try:
        require_ray()
        specs, settings = specs_from(a.config, list(a.param))
        params = sp.space(specs)
        samples = a.samples or int(settings.get("samples", SAMPLES))
        metric = a.metric or settings.get("metric", METRIC)
        if metric not in METRICS or samples < 1:
            raise ValueError(f"metric in {METRICS} and samples >= 1 required")
    except (ImportError, ValueError, OSError) as e:
        error("col sweep", str(e))
    name = f"sweep-{time.strftime('%Y%m%d-%H%M%S')}"
    t0 = time.perf_counter()
    rows = sweep(params, samples, metric, a.workers, a.ray, a.grace, a.reduction_factor, a.seed,
                 Path(a.out) / "ray", name)
    print(table(rows, metric, command, time.perf_counter() - t0, evaluations(params)), flush=True)
    print(f"  results: {write_csv(rows, Path(a.out) / f'{name}.csv')}", flush=True)
    return 0 if all(not r["error"] for r in rows) else 1
