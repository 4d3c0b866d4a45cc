"""``col train``: one algorithm on one env from demonstrations (checkpoints, ``metrics.csv``).

Its command line is generated from ``RunConfig`` and ``TrainConfig`` (``col_core/cli.py``): each
option's default and help are the field's; the algorithm's own settings that it may change
(``--pretrain-steps``, ``--ensemble``, ...) default to None, the algorithm's."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Annotated, Literal

from tyro.conf import arg

from col_core.cli import Opt, error, flat, parse
from col_core.learn.run import RunConfig, run
from col_core.learn.trainer import TrainConfig


@dataclass(frozen=True)
class AlgoOverrides:
    """Settings of the algorithm's own config that ``col train`` may change (None: the algorithm's)."""

    pretrain_steps: int | None = None
    """Updates on expert data only before the first roll-out (default: the algorithm's, 2e4 for CoL)."""
    q_scale: Literal["none", "mean_abs"] | None = None
    """The actor's Q term: "none" (the seed's loss) or "mean_abs" (normalised by its mean |Q|)."""
    noise: Literal["ou", "gaussian", "none"] | None = None
    """Exploration noise on roll-outs."""
    pretrain_loss: Literal["col", "bc", "bc+q1"] | None = None
    """The pre-training loss: "col" (the combined loss), "bc" (BC only), "bc+q1" (BC actor, L_Q1 critic)."""
    ensemble: Annotated[int | None, arg(metavar="N")] = None
    """BC only: the mean action of N networks trained independently (default 1)."""
    critic_ensemble: Annotated[int | None, arg(metavar="N")] = None
    """Actor-critics: N critics, TD target the minimum of 2 random ones (default: the algorithm's)."""

    def given(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True)
class TrainCommand:
    """Train one algorithm on one env from demonstrations (checkpoints, metrics.csv under --out)."""

    run: Annotated[RunConfig, flat] = RunConfig()
    train: Annotated[TrainConfig, flat] = TrainConfig()
    algo_overrides: Annotated[AlgoOverrides, flat] = AlgoOverrides()
    updates_per_step: Annotated[int | None, arg(metavar="U")] = None
    """Gradient updates per environment step (default: the algorithm's, 1 but for rlpd's 4)."""
    out: str = "data/runs"
    """Parent directory of the run directory."""
    name: str | None = None
    """Run directory name (default: algo-env-seed-time)."""

    def __post_init__(self) -> None:
        from col_core.learn.registry import ALGORITHMS

        off_policy = ALGORITHMS[self.run.algo].off_policy
        if self.algo_overrides.ensemble is not None and off_policy:
            raise ValueError("--ensemble is a BC setting (--algo bc or hg-dagger)")
        if self.algo_overrides.critic_ensemble is not None and not off_policy:
            raise ValueError("--critic-ensemble is an actor-critic setting (not --algo bc or hg-dagger)")

    def config(self) -> RunConfig:
        """The run: ``run`` with this budget, the algorithm's update ratio unless given, and the overrides."""
        from col_core.learn.registry import ALGORITHMS

        utd = ALGORITHMS[self.run.algo].updates_per_step if self.updates_per_step is None else self.updates_per_step
        return replace(self.run, train=replace(self.train, updates_per_step=utd),
                       algo_overrides=self.algo_overrides.given())


def train_options(argv: list[str] | None = None) -> TrainCommand:
    """``col train``'s command line, parsed: the options are ``RunConfig``'s and ``TrainConfig``'s
    fields (``--env`` is ``env_id``), defaults and help from there; exit 2 on a bad value."""
    from col_core.learn.registry import ALGORITHMS

    shown = {RunConfig: {"env_id": Opt(name="env"), "algo": Opt(choices=tuple(ALGORITHMS)), "demos": Opt(),
                         "demonstrator": Opt(choices=("clean", "human")), "history": Opt(metavar="K"),
                         "delay_compensation": Opt(metavar="S"), "demos_from": Opt(metavar="minari:ID")},
             TrainConfig: {"env_steps": Opt(), "eval_every": Opt(), "eval_episodes": Opt(),
                           "final_eval_episodes": Opt(), "seed": Opt()}}
    return parse(TrainCommand, argv, prog="col train", shown=shown)


def main(argv: list[str] | None = None) -> int:
    """``col train ARGS``: parse, train, print the final evaluation; exit 2 on a bad argument."""
    a = train_options(argv)
    try:
        return _train(a)
    except ValueError as exc:  # e.g. an algorithm's config refusing an override
        error("col train", str(exc))


def _train(a: TrainCommand) -> int:
    config = a.config()
    algo, env, train = config.algo, config.env_id, config.train
    name = a.name or f"{algo}-{env.replace('/', '_')}-s{train.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(a.out) / name
    bar = _Bar(train.env_steps)
    final = run(config, out=out, progress=bar)
    bar.close()
    if "recipe" in final:
        print(f"{algo} chose {final['recipe']} from the demonstrations' reward (docs/learning.md, 'One default')")
    print(f"final ({train.final_eval_episodes} episodes, history k={final['history']}): return {final['eval_return']:.2f} "
          f"+- {final['eval_se']:.2f}, success {100 * final['eval_success']:.1f}%")
    print(f"run directory: {out}  (metrics.csv, checkpoints/)")
    return 0


class _Bar:
    """tqdm over environment steps, fed by the trainer's log rows."""

    def __init__(self, total: int):
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="step", dynamic_ncols=True)

    def __call__(self, row: dict) -> None:
        steps = int(row.get("env_steps", 0))
        self.bar.update(max(0, steps - self.bar.n))
        if "eval_return" in row:
            self.bar.set_postfix(phase=row["phase"], eval=f"{row['eval_return']:.1f}")
        elif "loss" in row:
            self.bar.set_postfix(phase=row["phase"], updates=row["updates"], loss=f"{row['loss']:.3f}")

    def close(self) -> None:
        self.bar.close()


